"""ament_python setup for fc_impedance (layout after ros2/demos demo_nodes_py)."""

from glob import glob

from setuptools import find_packages, setup

package_name = 'fc_impedance'

setup(
    name=package_name,
    version='0.2.0',
    # fc_impedance, fc_sim and their subpackages (each needs an __init__.py).
    # Explicit include so stray dirs (bench/, build/, ...) never get packaged.
    packages=find_packages(
        include=['fc_impedance', 'fc_impedance.*', 'fc_sim', 'fc_sim.*'],
        exclude=['test', 'test.*'],
    ),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', sorted(glob('config/*.yaml'))),
        ('share/' + package_name + '/sweeps', sorted(glob('sweeps/*.yaml'))),
        ('share/' + package_name + '/urdf', sorted(glob('urdf/*.urdf'))),
        ('share/' + package_name + '/rviz', sorted(glob('rviz/*.rviz'))),
        ('share/' + package_name + '/launch', sorted(glob('launch/*.launch.py'))),
    ],
    # ROS convention: runtime Python deps are declared in package.xml (rosdep)
    # and, for the pip/venv workflow, pinned in requirements.txt.
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='fc_impedance maintainers',
    maintainer_email='maintainers@fc-impedance.invalid',
    description=(
        'Force-sensorless impedance control for robot arms by target impedance '
        'modification, after Huang, Lee & Du.'
    ),
    license='Apache-2.0',
    # Test deps as an extra (`pip install -e .[test]`). The older
    # `tests_require=['pytest']` seen in ros2/demos is unknown to setuptools
    # >= 72 and only produces a warning there.
    extras_require={'test': ['pytest']},
    entry_points={
        'console_scripts': [
            # The node executables take SIGINT and SIGTERM over before their heavy imports (fc_impedance.executables).
            'simulator = fc_impedance.executables:simulator',
            'impedance_controller = fc_impedance.executables:impedance_controller',
            'trajectory = fc_impedance.executables:trajectory',
            'recorder = fc_impedance.executables:recorder',
            'fault_injector = fc_impedance.executables:fault_injector',
            'description = fc_impedance.executables:description',
            'visualizer = fc_impedance.executables:visualizer',
            'fc-reproduce = fc_impedance.tools.reproduce:main',
            'fc-bringup = fc_impedance.tools.bringup:main',
            'fc-report = fc_impedance.tools.report:main',
            'fc-tune-inertia = fc_impedance.tools.tune_inertia:main',
            'fc-sweep = fc_impedance.tools.sweep:main',
        ],
    },
)
