"""The fault graphs of test_faults.py and test_node_inputs.py: a scenario's lockstep graph with fault injectors in
front of the controller, its series, the figures printed per fault, and a /diagnostics listener.

The ``fault_injector`` node sits between the simulator and the controller (the controller's /joint_states or
/wall/wrench is remapped onto the injector's output; no node's code changes). Lockstep keeps every run
deterministic: a step whose state the injector withholds is answered by its zero-order hold (the command applied
last), so 'delay d' means the command of step k comes from the state of step k - d.
"""

import json

import numpy as np
from conftest import CONFIG
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.node import Node
from rclpy.parameter import Parameter

from fc_impedance.analysis.metrics import compute_metrics
from fc_impedance.nodes import JOINT_STATES_TOPIC, WRENCH_TOPIC
from fc_impedance.nodes.diagnostics import DIAGNOSTICS_QOS, DIAGNOSTICS_TOPIC
from fc_impedance.nodes.fault_injector_node import FaultInjectorNode
from fc_impedance.tools.bringup import Graph
from fc_sim.core.runner import run_scenario
from fc_sim.core.scenario import load_scenario

SCENARIOS = {'hogan': 'case1_hogan', 'force_cancel': 'case1_force_cancel', 'adaptive': 'case2_adaptive'}
#: Long enough for the contact peak (about 2.47 s).
DURATION_S = 2.6
TOPICS = {'joint_states': JOINT_STATES_TOPIC, 'wrench': WRENCH_TOPIC}
#: hogan's wait for the wrench of a step (wall s): long enough never to run out on a loaded machine, so that a
#: fallback comes only from the wrench fault a test injects (the default, 50 ms, is what a real sensor allows).
WRENCH_TIMEOUT_S = 1.0


def figures(series) -> dict:
    metrics = compute_metrics(series)
    free = (series.t > 0.2) & (series.wrench[:, 0] <= 0.0)
    return {'free_space_rms_error_mm': round(metrics['free_space_rms_error_m'] * 1e3, 4),
            'max_free_space_error_mm': round(float(series.tracking_error[free].max()) * 1e3, 3),
            'peak_contact_force_n': round(metrics['peak_contact_force_n'], 2),
            'max_abs_torque_nm': [round(v, 1) for v in metrics['max_abs_torque_nm']]}


def report(title, values) -> None:
    print(f'[fault] {title}: {json.dumps(values)}')


def fault_graph(mode, duration, state_faults=None, wrench_faults=None, controller=None, trajectory=None,
                simulator=(), name=None):
    """The scenario of ``mode`` with a fault injector on the joint states and/or the wrench, and parameter
    overrides for the controller and the trajectory (``-p node:name:=value``)."""
    ros_args, factories = [], []
    for stream, faults in (('joint_states', state_faults), ('wrench', wrench_faults)):
        if faults is None:
            continue
        ros_args += ['-r', f'impedance_controller:{TOPICS[stream]}:={TOPICS[stream]}_faulty']
        overrides = [Parameter('stream', value=stream)] + [Parameter(k, value=v) for k, v in faults.items()]
        factories.append(lambda context, o=overrides, s=stream: FaultInjectorNode(
            f'fault_injector_{s}', context=context, parameter_overrides=o))
    controller = {'wrench.timeout_s': WRENCH_TIMEOUT_S, **(controller or {})}
    for node, values in (('impedance_controller', controller), ('trajectory', trajectory or {})):
        ros_args += [arg for key, value in values.items() for arg in ('-p', f'{node}:{key}:={json.dumps(value)}')]
    # The collector and, with a state injector, the injector (connected once the controller is) on /joint_states.
    subscribers = 1 + (state_faults is not None)
    return Graph(CONFIG / f'{name or SCENARIOS[mode]}.yaml', duration=duration, extra_node_factories=factories,
                 collect='topics', extra_ros_args=ros_args,
                 simulator_overrides=[('wait_for_subscribers', subscribers), *simulator])


class Run:
    """What a finished graph leaves for the checks (its nodes are destroyed, their counters stay readable)."""

    def __init__(self, graph):
        self.simulator, self.controller = graph.simulator, graph.controller
        self.injectors = {n.stream: n for n in graph.nodes if isinstance(n, FaultInjectorNode)}
        self.steps_per_second = graph.steps_per_second

    def injector(self, stream='joint_states'):
        return self.injectors[stream]


def run_series(mode, duration=DURATION_S, **kwargs):
    with fault_graph(mode, duration, **kwargs) as graph:
        graph.run(timeout_sec=120)
        return graph.time_series(), Run(graph)


def assert_safe_commands(series, limits=(1000.0, 1000.0)):
    assert np.all(np.isfinite(series.torque)) and np.all(np.isfinite(series.q))
    assert np.all(np.abs(series.torque) <= np.asarray(limits) + 1e-12)




def offline(name, duration, **controller):
    """The offline runner's series of a scenario (what the lockstep graph must reproduce)."""
    scenario = load_scenario(CONFIG / f'{name}.yaml')
    scenario.simulator['duration_s'] = duration
    scenario.controller.update(controller)
    return run_scenario(scenario)


class DiagnosticsListener:
    """Latest DiagnosticStatus per node name from /diagnostics."""

    def __init__(self):
        self.latest = {}
        self.earliest = {}

    def first(self, node):
        return self.earliest.get(f'fc_impedance: {node}')

    def attach(self, graph):
        node = Node('test_diagnostics', context=graph.context)
        node.create_subscription(DiagnosticArray, DIAGNOSTICS_TOPIC, self._on_array, DIAGNOSTICS_QOS)
        graph.add_node(node)

    def _on_array(self, msg):
        for status in msg.status:
            self.latest[status.name] = status
            self.earliest.setdefault(status.name, status)

    def _get(self, node):
        return self.latest.get(f'fc_impedance: {node}')

    def level(self, node):
        status = self._get(node)
        return None if status is None else status.level

    def message(self, node):
        status = self._get(node)
        return '' if status is None else status.message
