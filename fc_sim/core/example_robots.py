"""Where the URDFs of ``example-robot-data`` (PyPI, installed under cmeel's prefix) are, found from the running Python.

The package installs them to ``<site-packages>/cmeel.prefix/share/example-robot-data/robots``; no path is hard-coded
beyond that layout.
"""

import site
import sys
from pathlib import Path

from fc_impedance.core.errors import ConfigurationError

_ROBOTS = Path('cmeel.prefix') / 'share' / 'example-robot-data' / 'robots'


def example_robot_urdf(relative_path: str = 'panda_description/urdf/panda.urdf') -> Path:
    """The path of an example-robot-data URDF, e.g. the Franka Panda's (the default)."""
    candidates = [*sys.path, *site.getsitepackages(), sys.prefix]
    for directory in candidates:
        path = Path(directory) / _ROBOTS / relative_path
        if path.is_file():
            return path
    raise ConfigurationError(f'example-robot-data\'s {relative_path} is not installed in this Python '
                             f'({sys.prefix}); pip install example-robot-data')
