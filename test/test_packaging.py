"""What the package imports is declared twice, consistently: in package.xml (the keys rosdep installs for a ROS user)
and in requirements.txt (the pins of the pip/venv workflow)."""

import ast
import re
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]
#: Top-level Python module -> (the PyPI distribution that provides it, its rosdep key).
THIRD_PARTY = {
    'numpy': ('numpy', 'python3-numpy'),
    'scipy': ('scipy', 'python3-scipy'),
    'matplotlib': ('matplotlib', 'python3-matplotlib'),
    'yaml': ('PyYAML', 'python3-yaml'),
    'pinocchio': ('pin', 'pinocchio'),
    'mujoco': ('mujoco', 'python3-mujoco-pip'),
    'rosbags': ('rosbags', 'python3-rosbags-pip'),
    'mcap': ('mcap', 'python3-mcap-pip'),
    'lz4': ('lz4', 'python3-lz4-pip'),
    'zstandard': ('zstandard', 'python3-zstandard-pip'),
    'ray': ('ray', 'python3-ray-pip'),
    'pyarrow': ('pyarrow', 'python3-pyarrow-pip'),
    'tqdm': ('tqdm', 'python3-tqdm'),
}
#: ROS packages imported as Python modules: their rosdep key is their package name; the PyPI wheels of
#: ros-jazzy-rclpy and ros-jazzy-common-interfaces provide them in the venv.
ROS_MODULES = ('rclpy', 'rosidl_parser', 'ament_index_python', 'builtin_interfaces', 'rcl_interfaces', 'std_msgs',
               'std_srvs', 'sensor_msgs', 'geometry_msgs', 'trajectory_msgs', 'rosgraph_msgs', 'diagnostic_msgs',
               'visualization_msgs')
#: Data packages the package reads at run time without importing them (the Panda's URDF).
DATA = {'example-robot-data': 'python3-example-robot-data-pip'}
#: Test-only imports -> (distribution, rosdep key).
TEST_ONLY = {'pytest': ('pytest', 'python3-pytest'), 'urdf_parser_py': ('urdf-parser-py', 'urdfdom_py')}
#: requirements.txt entries that are the venv workflow's own tools, not dependencies of the package: the ROS wheels
#: (a ROS user has ROS), colcon (the build check), ruff, pytest plugins, the CLI wheels' run-time dependencies.
VENV_ONLY = ('ros-jazzy-rclpy', 'ros-jazzy-common-interfaces', 'pytest-rerunfailures', 'pytest-xdist', 'ruff',
             'colcon-common-extensions', 'colcon-core', 'colcon-ros', 'colcon-python-setup-py', 'packaging', 'psutil',
             'osrf-pycommon')


def requirements() -> dict:
    pins = {}
    for line in (ROOT / 'requirements.txt').read_text().splitlines():
        line = line.split('#')[0].strip()
        if line:
            name, _, version = line.partition('==')
            pins[re.sub(r'\[.*\]', '', name).lower()] = version
    return pins


def package_keys():
    root = ET.parse(ROOT / 'package.xml').getroot()
    return ({element.text for element in root.iter('exec_depend')},
            {element.text for element in root.iter('test_depend')})


def imported_modules(folders) -> set:
    modules = set()
    for folder in folders:
        for path in (ROOT / folder).rglob('*.py'):
            for node in ast.walk(ast.parse(path.read_text())):
                if isinstance(node, ast.Import):
                    modules.update(alias.name.split('.')[0] for alias in node.names)
                elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                    modules.add(node.module.split('.')[0])
    return modules - set(sys.stdlib_module_names) - {'fc_impedance', 'fc_sim'}


def test_every_import_of_the_package_is_declared_in_package_xml_and_pinned_in_requirements():
    exec_keys, _ = package_keys()
    pins = requirements()
    unknown = imported_modules(['fc_impedance', 'fc_sim']) - set(THIRD_PARTY) - set(ROS_MODULES)
    assert not unknown, f'imports with no declared dependency: {sorted(unknown)} (add them to THIRD_PARTY)'
    for distribution, key in (*THIRD_PARTY.values(), *DATA.items()):
        assert key in exec_keys, f'package.xml lacks <exec_depend>{key}</exec_depend> ({distribution})'
        assert distribution.lower() in pins, f'requirements.txt does not pin {distribution}'
    for module in ROS_MODULES:
        assert module in exec_keys, f'package.xml lacks <exec_depend>{module}</exec_depend>'


def test_the_tests_dependencies_are_declared_and_pinned():
    _, test_keys = package_keys()
    pins = requirements()
    for distribution, key in TEST_ONLY.values():
        assert key in test_keys and distribution.lower() in pins, (distribution, key)


def test_requirements_hold_nothing_package_xml_does_not_explain():
    explained = {d.lower() for d, _ in (*THIRD_PARTY.values(), *TEST_ONLY.values())} | set(DATA) | set(VENV_ONLY)
    assert set(requirements()) - explained == set()
    exec_keys, test_keys = package_keys()
    declared = {key for _, key in (*THIRD_PARTY.values(), *TEST_ONLY.values())} | set(DATA.values()) | set(ROS_MODULES)
    assert (exec_keys | test_keys) - declared == set(), 'package.xml declares keys nothing here imports'


def test_the_keys_rosdistro_lacks_are_defined_in_the_projects_rosdep_file():
    defined = yaml.safe_load((ROOT / 'rosdep' / 'fc_impedance.yaml').read_text())
    exec_keys, _ = package_keys()
    for key in sorted(k for k in exec_keys if k.endswith('-pip') and k not in ('python3-mujoco-pip',
                                                                                 'python3-rosbags-pip')):
        assert key in defined, f'{key} is neither a rosdistro key nor in rosdep/fc_impedance.yaml'
        distribution = {k: d for d, k in (*THIRD_PARTY.values(), *DATA.items())}[key]
        for platform in ('ubuntu', 'debian'):
            assert defined[key][platform]['pip']['packages'] == [distribution], (key, platform)


def test_setup_py_and_package_xml_give_the_same_version():
    version = ET.parse(ROOT / 'package.xml').getroot().find('version').text
    assert f"version='{version}'" in (ROOT / 'setup.py').read_text()
