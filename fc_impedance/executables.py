"""The console scripts of the node executables (setup.py's entry points).

Each takes SIGINT and SIGTERM over (fc_impedance.stop) before it imports its node module: those imports (rclpy,
numpy, the message packages) are most of a node's start-up, and a signal during them must end the process (exit 0)
rather than be lost in a KeyboardInterrupt that Python drops. Standard library only, up to the node's own import.
"""

import importlib

from fc_impedance.stop import STOP

#: Executable name -> the module whose ``main()`` it runs.
NODE_MODULES = {
    'simulator': 'fc_sim.nodes.simulator_node',
    'impedance_controller': 'fc_impedance.nodes.controller_node',
    'trajectory': 'fc_impedance.nodes.trajectory_node',
    'recorder': 'fc_impedance.nodes.recorder_node',
    'fault_injector': 'fc_impedance.nodes.fault_injector_node',
    'description': 'fc_impedance.nodes.description_node',
    'visualizer': 'fc_impedance.nodes.visualizer_node',
}


def _run(executable: str) -> int:
    STOP.install()
    return importlib.import_module(NODE_MODULES[executable]).main()


def simulator() -> int:
    return _run('simulator')


def impedance_controller() -> int:
    return _run('impedance_controller')


def trajectory() -> int:
    return _run('trajectory')


def recorder() -> int:
    return _run('recorder')


def fault_injector() -> int:
    return _run('fault_injector')


def description() -> int:
    return _run('description')


def visualizer() -> int:
    return _run('visualizer')
