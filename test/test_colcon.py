"""colcon builds the package as an ament_python package: executables in lib/fc_impedance (where `ros2 run` looks)
and the package in the ament index. requirements.txt installs colcon into the venv; the test installs nothing
itself and is skipped where colcon is missing (a venv made without requirements.txt). The build is conftest's
colcon_build, which test_ros2_cli.py runs the ros2 CLI on."""

import shutil
import sys
from pathlib import Path

import pytest

COLCON = shutil.which('colcon', path=str(Path(sys.executable).parent)) or shutil.which('colcon')

pytestmark = pytest.mark.skipif(COLCON is None, reason='colcon is not installed (make venv installs it '
                                'from requirements.txt)')


def test_colcon_build_installs_the_executables_and_the_ament_index_entry(colcon_build):
    root, _ = colcon_build  # conftest: the checkout built with colcon build --packages-select fc_impedance
    install = root / 'install' / 'fc_impedance'
    for executable in ('simulator', 'impedance_controller', 'trajectory'):
        assert (install / 'lib' / 'fc_impedance' / executable).is_file(), executable
    assert (install / 'share' / 'ament_index' / 'resource_index' / 'packages' / 'fc_impedance').is_file()
