"""colcon builds the package as an ament_python package: executables in lib/fc_impedance (where `ros2 run` looks)
and the package in the ament index. requirements.txt installs colcon into the venv; the test installs nothing
itself and is skipped where colcon is missing (a venv made without requirements.txt)."""

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
COLCON = shutil.which('colcon', path=str(Path(sys.executable).parent)) or shutil.which('colcon')

pytestmark = pytest.mark.skipif(COLCON is None, reason='colcon is not installed (make venv installs it '
                                'from requirements.txt)')


def test_colcon_build_installs_the_executables_and_the_ament_index_entry(tmp_path):
    source = tmp_path / 'src' / 'fc_impedance'
    shutil.copytree(ROOT, source, ignore=shutil.ignore_patterns(
        '.venv', '.git', 'build', 'install', 'log', 'runs', 'bags', '__pycache__', '*.egg-info', '.pytest_cache',
        '.ruff_cache'))
    result = subprocess.run([COLCON, 'build', '--packages-select', 'fc_impedance'], cwd=tmp_path,
                            capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, result.stdout + result.stderr
    install = tmp_path / 'install' / 'fc_impedance'
    for executable in ('simulator', 'impedance_controller', 'trajectory'):
        assert (install / 'lib' / 'fc_impedance' / executable).is_file(), executable
    assert (install / 'share' / 'ament_index' / 'resource_index' / 'packages' / 'fc_impedance').is_file()
