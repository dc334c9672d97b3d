"""What every command-line tool of the package shares: finding config/, and failing with one readable line."""

import functools
import sys
from pathlib import Path

from fc_impedance.core.errors import FcImpedanceError

PACKAGE = 'fc_impedance'


def default_config_dir() -> Path:
    """config/ of the installed package (colcon: share/fc_impedance/config), else of the source tree (pip -e)."""
    try:
        from ament_index_python.packages import PackageNotFoundError, get_package_share_directory
        try:
            installed = Path(get_package_share_directory(PACKAGE)) / 'config'
            if installed.is_dir():
                return installed
        except (PackageNotFoundError, OSError):  # not installed by colcon, or no AMENT_PREFIX_PATH at all
            pass
    except ImportError:
        pass
    return Path(__file__).resolve().parents[2] / 'config'


#: Scenario files whose stem ends so are long runs (minutes of simulated time, hundreds of MB of series): run when
#: named or asked for (``long_runs``), not with every scenario.
LONG_RUN_SUFFIX = '_long'


def scenario_files(config_dir: Path, names=None, long_runs: bool = False) -> list:
    """The scenario YAML files in ``config_dir`` (sorted; the long runs only with ``long_runs``), or those named (by
    stem)."""
    if not config_dir.is_dir():
        raise FcImpedanceError(f'config directory {config_dir} does not exist')
    available = {path.stem: path for path in sorted(config_dir.glob('*.yaml'))}
    if not names:
        chosen = [path for stem, path in available.items() if long_runs or not stem.endswith(LONG_RUN_SUFFIX)]
        if not chosen:
            raise FcImpedanceError(f'no scenario files (*.yaml) in {config_dir}')
        return chosen
    unknown = [name for name in names if name not in available]
    if unknown:
        raise FcImpedanceError(f"unknown scenario(s) {', '.join(unknown)}; available: {', '.join(available)}")
    return [available[name] for name in names]


class UsageError(FcImpedanceError):
    """Bad command-line input that argparse itself cannot see (exit 2)."""


def exits_cleanly(main):
    """Turn domain errors and Ctrl-C into one line on stderr and exit 2 / 130 instead of a traceback."""
    @functools.wraps(main)
    def wrapper(argv=None):
        try:
            return main(argv)
        except (FcImpedanceError, OSError) as error:
            print(f'{Path(sys.argv[0]).name}: error: {error}', file=sys.stderr)
            return 2
        except KeyboardInterrupt:
            print(f'{Path(sys.argv[0]).name}: interrupted', file=sys.stderr)
            return 130
    return wrapper
