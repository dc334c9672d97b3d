"""Bad input to running nodes, and their health: hand-made joint states, references and wrenches for a controller
(FakeSimulator), malformed commands for the simulator, invalid safety parameters, the effort limits, and every node's
status on /diagnostics and on its latched ~/status topic.
"""

import math
import time

import numpy as np
import pytest
from conftest import DEADLINE_S
from diagnostic_msgs.msg import DiagnosticStatus
from fake_simulator import FakeSimulator
from fault_graphs import DURATION_S, DiagnosticsListener, assert_safe_commands, fault_graph, figures, report
from geometry_msgs.msg import WrenchStamped
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import Trigger

from fc_impedance.core.builders import law_from_parameters, model_from_parameters
from fc_impedance.core.parameters import CONTROLLER_SPECS, resolve_parameters
from fc_impedance.nodes import COMMAND_TOPIC, JOINT_STATES_TOPIC
from fc_impedance.nodes.controller_node import ESTIMATE_QOS, ImpedanceControllerNode
from fc_impedance.nodes.qos import (
    COMMAND_QOS,
    JOINT_STATE_QOS,
    STATUS_QOS,
)
from fc_impedance.nodes.wire import WrenchCodec
from fc_sim.nodes.simulator_node import SimulatorNode

pytestmark = pytest.mark.ros


MS = 1_000_000
BAD_STATES = [  # (what, state kwargs, rejection kind)
    ('a missing joint', {'names': ('joint1',), 'position': (0.0,), 'velocity': (0.0,)}, 'partial'),
    ('an unknown joint in place of one', {'names': ('joint1', 'elbow'), 'position': (0.0, 1.5),
                                          'velocity': (0.0, 0.0)}, 'partial'),
    ('a repeated joint', {'names': ('joint1', 'joint2', 'joint1'), 'position': (0.0, 1.5, 0.0),
                          'velocity': (0.0, 0.0, 0.0)}, 'names'),
    ('too few positions', {'names': ('joint1', 'joint2'), 'position': (0.0,), 'velocity': (0.0, 0.0)}, 'length'),
    ('too many velocities', {'velocity': (0.0, 0.0, 0.0), 'names': ('joint1', 'joint2')}, 'length'),
    ('a NaN position', {'position': (math.nan, 1.5)}, 'non_finite'),
    ('an infinite velocity', {'velocity': (0.0, -math.inf)}, 'non_finite'),
]



def test_the_supervisor_ticks_faster_than_a_gap_counts_as_a_stall():
    """The wait for Hogan's wrench counts a gap between two ticks as at most TICK_CREDIT_S (the process was not
    running): the node's own tick period must stay below it, or an idle wait would count short."""
    from fc_impedance.core.supervision import TICK_CREDIT_S
    from fc_impedance.nodes.controller_node import SUPERVISOR_PERIOD_S
    assert SUPERVISOR_PERIOD_S < TICK_CREDIT_S

def test_every_bad_joint_state_is_rejected_and_the_next_valid_one_is_answered(ros_nodes):
    controller = ros_nodes.add(ImpedanceControllerNode(context=ros_nodes.context, parameter_overrides=[
        Parameter('mode', value='force_cancel'), Parameter('use_sim_time', value=True),
        Parameter('effort_limits', value=[40.0, 20.0])]))
    fake = ros_nodes.add(FakeSimulator(ros_nodes.context))
    assert ros_nodes.spin_until(fake.matched)
    fake.reference(0)
    fake.state(0)
    assert ros_nodes.spin_until(lambda: len(fake.commands) == 1)
    k = 1
    cases = [*BAD_STATES, ('a stamp that jumps 1000 s ahead', {'ns': 1000 * 10**9 + MS}, 'stamp_jump')]
    for what, kwargs, kind in cases:
        ns = kwargs.pop('ns', k * MS)
        fake.reference(k * MS)
        fake.state(ns, clock=k * MS, **kwargs)
        before = controller.core.rejections[kind]
        assert ros_nodes.spin_until(lambda kind=kind, n=before: controller.core.rejections[kind] > n), what
        fake.state(k * MS)  # the next valid state is answered as usual
        assert ros_nodes.spin_until(lambda k=k: len(fake.commands) == k + 1), what
        k += 1
    fake.state((k - 3) * MS, clock=k * MS)  # a stamp older than the last answered (not t = 0: that would be a restart)
    assert ros_nodes.spin_until(lambda: controller.core.rejections['stamp_back'] == 1)
    fake.reference(k * MS, (math.nan, 0.8, 0.0, 0.0, 0.0, 0.0))  # a non-finite reference: refused too
    assert ros_nodes.spin_until(lambda: controller.core.rejected_inputs == 1)
    assert len(fake.commands) == k and controller.core.rejected_states == len(cases) + 1
    level, message, values = controller.health()
    assert level == DiagnosticStatus.WARN and 'rejected' in message
    assert values['rejected_names'] == 1 and values['rejected_partial'] == 2
    assert values['rejected_length'] == 2 and values['rejected_non_finite'] == 2
    assert all(math.isfinite(v) and abs(v) <= limit for command in fake.commands
               for v, limit in zip(command, (40.0, 20.0), strict=True))
    # Only invalid states for longer than state_timeout_s: stale, no command; valid ones again: answered.
    assert controller.set_parameters([Parameter('state_timeout_s', value=0.1)])[0].successful
    deadline = time.monotonic() + 0.3
    while time.monotonic() < deadline:
        fake.state(k * MS, position=(math.nan, 0.0))
        ros_nodes.spin_until(lambda: False, 0.02)
    assert controller.core.stale and len(fake.commands) == k
    fake.reference(k * MS)
    fake.state(k * MS)
    assert ros_nodes.spin_until(lambda: len(fake.commands) == k + 1) and not controller.core.stale


def test_a_non_finite_wrench_makes_hogan_fall_back_at_once(ros_nodes):
    controller = ros_nodes.add(ImpedanceControllerNode(context=ros_nodes.context, parameter_overrides=[
        Parameter('use_sim_time', value=True)]))
    fake = ros_nodes.add(FakeSimulator(ros_nodes.context))
    assert ros_nodes.spin_until(lambda: fake.matched(wrench=True))
    for k, fx in enumerate((0.0, math.nan, 0.0)):
        fake.reference(k * MS)
        fake.wrench(k * MS, fx)
        fake.state(k * MS)
        assert ros_nodes.spin_until(lambda k=k: len(fake.commands) == k + 1)
    assert controller.core.wrench_fallback and controller.core.wrench_fallback_since_ns == MS
    assert 'non-finite wrench [nan, 0.0, 0.0' in controller.core.wrench_fallback_reason
    assert all(math.isfinite(v) for command in fake.commands for v in command)
    client = Node('test_reset', context=ros_nodes.context)
    ros_nodes.add(client)
    reset = client.create_client(Trigger, '/impedance_controller/reset_fault')
    assert reset.wait_for_service(timeout_sec=DEADLINE_S)
    response = ros_nodes.wait(reset.call_async(Trigger.Request()))
    assert response.success and 'wrench fallback' in response.message and not controller.core.wrench_fallback


def test_after_stale_states_the_adaptive_law_integrates_one_period_not_the_gap(ros_nodes):
    """In real time a stale stretch is a gap in sim time too: the weights must not take a 2 s Euler step."""
    controller = ros_nodes.add(ImpedanceControllerNode(context=ros_nodes.context, parameter_overrides=[
        Parameter('mode', value='adaptive'), Parameter('use_sim_time', value=True),
        Parameter('state_timeout_s', value=0.1)]))
    fake = ros_nodes.add(FakeSimulator(ros_nodes.context))
    assert ros_nodes.spin_until(fake.matched)
    params = resolve_parameters(CONTROLLER_SPECS, {'mode': 'adaptive'}, 'impedance_controller')
    law = law_from_parameters(params, model_from_parameters(params))
    sample, q, dq = (0.8, 0.8, 0.0, 0.0, 0.0, 0.0), (0.0022, 1.5019), (0.01, -0.02)
    for i, k in enumerate((0, 1, 2000)):
        if i == 2:
            assert ros_nodes.spin_until(lambda: controller.core.stale, DEADLINE_S)
        fake.reference(k * MS, sample)
        fake.state(k * MS, position=q, velocity=dq)
        assert ros_nodes.spin_until(lambda i=i: len(fake.commands) == i + 1)
        law.torque_scalars(k * 1e-3, *q, *dq, sample, 0.0, 0.0)
        law.advance(1e-3)  # one period each time, the first after the gap included
    assert not controller.core.stale and controller.core.stale_episodes == 1 and controller.core.skipped_steps == 0
    np.testing.assert_array_equal(controller.core.weights, law.weights)


def test_effort_limits_and_the_rate_limit_hold_on_every_command_and_saturation_is_reported():
    """The saturation is in the health for HEALTH_MEMORY_S of wall time from the status that first counts it: the
    test waits for that status on ~/status rather than asking the health after the run, however long that took."""
    limits, rate = [100.0, 50.0], 20000.0  # at most 20 N m of change per 1 ms period
    statuses = []
    with fault_graph('force_cancel', 0.5, controller={'effort_limits': limits, 'max_effort_rate': rate}) as graph:
        node = Node('test_status', context=graph.context)
        node.create_subscription(DiagnosticStatus, '/impedance_controller/status', statuses.append, STATUS_QOS)
        graph.add_node(node)
        graph.run(timeout_sec=120)
        series = graph.time_series()
        controller = graph.controller
        values = controller.status_values()
        assert graph.spin_until(lambda: any(s.level == DiagnosticStatus.WARN and 'effort saturated' in s.message
                                            for s in statuses), DEADLINE_S), [s.message for s in statuses]
    steps = np.abs(np.diff(series.torque, axis=0)).max(axis=0)
    report('force_cancel, limits [100, 50] N m and 20000 N m/s', {
        'saturations': values['saturations'], 'largest change per period (N m)': steps.round(3).tolist(),
        **figures(series)})
    assert_safe_commands(series, limits)
    assert np.all(steps <= rate * 1e-3 + 1e-9)
    assert values['saturations'] > 0 and values['effort_limits'] == limits


class FakeController(Node):
    def __init__(self, context):
        super().__init__('fake_controller', context=context)
        self.states = []
        self.publisher = self.create_publisher(Float64MultiArray, COMMAND_TOPIC, COMMAND_QOS)
        self.create_subscription(JointState, JOINT_STATES_TOPIC, lambda msg: self.states.append(msg), JOINT_STATE_QOS)


def test_the_simulator_rejects_malformed_commands_and_steps_on_the_next_valid_one(ros_nodes):
    simulator = ros_nodes.add(SimulatorNode(context=ros_nodes.context))
    fake = ros_nodes.add(FakeController(ros_nodes.context))
    assert ros_nodes.spin_until(lambda: len(fake.states) >= 1)
    fake.publisher.publish(Float64MultiArray(data=[1.0, 0.5]))  # the handshake: running
    assert ros_nodes.spin_until(lambda: simulator.k == 1)
    for bad in ([1.0], [1.0, 2.0, 3.0], [math.nan, 0.0], [0.0, math.inf], []):
        rejected = simulator.rejected_commands
        fake.publisher.publish(Float64MultiArray(data=bad))
        assert ros_nodes.spin_until(lambda r=rejected: simulator.rejected_commands == r + 1), bad
        assert simulator.k == 1 and not simulator.failed  # still waiting for a valid command for step 1
    level, message, _ = simulator.health()
    assert level == DiagnosticStatus.WARN and 'rejected' in message
    fake.publisher.publish(Float64MultiArray(data=[2.0, 1.0]))
    assert ros_nodes.spin_until(lambda: fake.states[-1].header.stamp.nanosec == 2 * MS)
    assert simulator.k == 2 and list(fake.states[-1].effort) == [2.0, 1.0]
    assert np.all(np.isfinite(simulator.plant.state))


@pytest.mark.parametrize('name, value, reason', [
    ('impedance.stiffness', [3000.0, -1.0], 'positive definite'),
    ('impedance.damping', [0.0, 100.0], 'positive definite'),
    ('impedance.inertia', [1e-6, 0.15], 'too slow for the target impedance'),
    ('mode', 'sensorless', 'must be one of'),
    ('state_timeout_s', -1.0, 'state_timeout_s'),
    ('wrench.timeout_s', -0.01, 'wrench.timeout_s'),
    ('effort_limits', [-1.0, 10.0], 'effort limits must be > 0'),
    ('max_effort_rate', -5.0, 'max_effort_rate'),
    ('latency.recover_steps', -1, 'latency.recover_steps'),
    ('safe_state', 'brake', 'must be one of hold, zero'),
    ('wrench_estimate.cutoff_hz', 800.0, 'Nyquist'),
])
def test_invalid_safety_parameters_are_rejected_with_a_reason(ros_nodes, name, value, reason):
    node = ros_nodes.add(ImpedanceControllerNode(context=ros_nodes.context))
    client_node = ros_nodes.add(Node('test_parameters', context=ros_nodes.context))
    client = AsyncParameterClient(client_node, 'impedance_controller')
    assert client.wait_for_services(timeout_sec=DEADLINE_S)
    before = node.get_parameter(name).value
    (result,) = ros_nodes.wait(client.set_parameters([Parameter(name, value=value)])).results
    assert not result.successful and reason in result.reason, result.reason
    assert node.get_parameter(name).value == before


# ---- health on /diagnostics and the sensorless wrench estimate ------------------------------------------------

def test_every_node_reports_its_health_on_diagnostics_and_the_estimate_tracks_the_force():
    listener = DiagnosticsListener()
    estimates = {}

    def on_estimate(msg):
        ns, _, values = WrenchCodec.read_message(msg)
        estimates[ns] = values[0]
    names = ('simulator', 'impedance_controller', 'trajectory', 'fault_injector_joint_states')
    with fault_graph('force_cancel', DURATION_S, state_faults={}, controller={'state_timeout_s': 0.0}) as graph:
        listener.attach(graph)
        node = Node('test_estimate', context=graph.context)
        subscription = node.create_subscription(WrenchStamped, '/impedance_controller/wrench_estimate', on_estimate,
                                                ESTIMATE_QOS)
        graph.add_node(node)
        assert graph.spin_until(lambda: subscription.get_publisher_count() >= 1, DEADLINE_S)
        graph.run(timeout_sec=120)
        series = graph.time_series()
        assert graph.spin_until(lambda: all(listener.first(name) is not None for name in names), 5.0)
    first = {name: (int.from_bytes(listener.first(name).level, 'little'), listener.first(name).message)
             for name in names}
    report('/diagnostics, first status of each node', first)
    for name in names:
        assert listener.first(name).level == DiagnosticStatus.OK, first[name]
        assert listener.first(name).hardware_id and listener.first(name).values
    peak_index = int(np.argmax(series.wrench[:, 0]))
    at_peak = estimates[round(series.t[peak_index] * 1e9)]
    report('sensorless estimate, force_cancel', {'peak force (N)': round(float(series.wrench[peak_index, 0]), 2),
                                                 'estimate at the peak (N)': round(float(at_peak), 2),
                                                 'estimates': len(estimates)})
    assert len(estimates) >= 0.9 * len(series.t)
    assert at_peak == pytest.approx(series.wrench[peak_index, 0], rel=0.05)


def test_the_controller_status_is_latched_on_its_topic(ros_nodes):
    node = ros_nodes.add(ImpedanceControllerNode(context=ros_nodes.context))
    seen = []
    listener = ros_nodes.add(Node('test_status', context=ros_nodes.context))
    listener.create_subscription(DiagnosticStatus, '/impedance_controller/status', seen.append, STATUS_QOS)
    assert ros_nodes.spin_until(lambda: seen)
    values = {kv.key: kv.value for kv in seen[-1].values}
    assert seen[-1].level == DiagnosticStatus.OK and 'waiting for joint states' in seen[-1].message
    for key in ('rejected_names', 'stale', 'state_age_ms', 'tolerated_delay_steps', 'latency_fault',
                'wrench_fallback', 'saturations', 'singular_steps'):
        assert key in values, key
    assert values['tolerated_delay_steps'] == '1' and node.core.tolerated_delay_steps == 1


def test_the_simulator_keeps_every_pacers_word_that_arrives_while_it_is_busy(ros_nodes):
    """Pacers share one keyless topic, and a reader's KEEP_LAST depth counts the samples of all its writers together:
    one pacer's acknowledgements arriving while the simulator is busy must not overwrite another's release (the run
    would then wait for a pacer that has stopped until the pacing timeout)."""
    from rclpy.duration import Duration
    from sensor_msgs.msg import TimeReference

    from fc_impedance.core.stamps import step_stamp_ns
    from fc_impedance.nodes import PROGRESS_TOPIC
    from fc_impedance.nodes.progress import progress_message
    from fc_impedance.nodes.qos import PROGRESS_QOS

    simulator = ros_nodes.add(SimulatorNode(context=ros_nodes.context))
    pacers = {}
    for name in ('/pacer_a', '/pacer_b'):  # not spun: only the simulator takes messages, when the test spins it
        node = Node(name[1:], context=ros_nodes.context)
        ros_nodes.nodes.append(node)  # destroyed with the others
        pacers[name] = node.create_publisher(TimeReference, PROGRESS_TOPIC, PROGRESS_QOS)
    assert ros_nodes.spin_until(lambda: all(p.get_subscription_count() >= 1 for p in pacers.values()))
    for name, publisher in pacers.items():
        publisher.publish(progress_message(name, -1))  # announced, one at a time
        assert ros_nodes.spin_until(lambda n=name: n in simulator.protocol.pacing.pacers), name
    pacers['/pacer_b'].publish(progress_message('/pacer_b', 0, released=True))
    for k in range(1, 21):
        pacers['/pacer_a'].publish(progress_message('/pacer_a', step_stamp_ns(k, 1000.0)))
    for publisher in pacers.values():  # every sample is in the simulator's reader before it takes any
        assert publisher.wait_for_all_acked(Duration(seconds=DEADLINE_S))
    assert ros_nodes.spin_until(lambda: simulator.protocol.pacing.pacers.get('/pacer_a') == 20)
    assert simulator.protocol.pacing.pacers == {'/pacer_a': 20}  # /pacer_b's release was not lost
