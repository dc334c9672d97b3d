"""The ROS graph in one process (real nodes, real executors, no mocks of ROS).

- Case 1 (Hogan, force-cancel) and Case 2 (adaptive) in lockstep give the offline runner's numbers.
- Mode switching through the SetParameters service while the loop runs: the /wall/wrench subscription follows the
  mode, hogan <-> force_cancel in free space changes no torque, the adaptive weights survive a switch away and back.
- Start-up (a controller that comes late, repeated step 0) and a controller that stops answering (a clear error,
  no hang); reset and pause; real-time mode and its command timeout; the fc-bringup command line.
"""

import math
import sys
import time

import numpy as np
import pytest
import rclpy
import yaml
from conftest import CONFIG, DEADLINE_S, PAPER_SCENARIOS, NodeSet
from fake_simulator import FakeSimulator
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import SetBool, Trigger

from fc_impedance.analysis.metrics import compute_metrics
from fc_impedance.core.arm import TwoLinkArm
from fc_impedance.core.supervision import RESEND_AFTER_S
from fc_impedance.nodes import COMMAND_TOPIC, JOINT_STATES_TOPIC, WRENCH_TOPIC
from fc_impedance.nodes.controller_node import ImpedanceControllerNode
from fc_impedance.nodes.qos import COMMAND_QOS, JOINT_STATE_QOS
from fc_impedance.nodes.trajectory_node import TrajectoryNode
from fc_impedance.tools import bringup
from fc_impedance.tools.bringup import Collector, Graph
from fc_sim.core.runner import run_scenario
from fc_sim.core.scenario import load_scenario
from fc_sim.nodes.simulator_node import SimulatorNode

pytestmark = pytest.mark.ros

CASES = PAPER_SCENARIOS
#: The metrics compared between the graph and the offline runner (within 1e-6 relative).
COMPARED = ('peak_contact_force_n', 'peak_tangential_force_n', 'contact_duration_s', 'first_contact_s',
            'tracking_error_at_0p1s_m', 'settling_time_s', 'free_space_rms_error_m', 'max_contact_deviation_m',
            'max_abs_torque_nm')
RTOL = 1e-6


def offline(name, duration=None):
    scenario = load_scenario(CONFIG / f'{name}.yaml')
    if duration is not None:
        scenario.simulator['duration_s'] = duration
    return run_scenario(scenario)


def relative_difference(first, second) -> float:
    first, second = np.atleast_1d(np.asarray(first, float)), np.atleast_1d(np.asarray(second, float))
    scale = np.maximum(np.abs(second), 1e-300)
    return float(np.max(np.abs(first - second) / scale))


# ---- the paper's cases through the graph ----------------------------------------------------------------------

@pytest.fixture(scope='module')
def graph_runs(paper_runs):
    """Each case once, full length, lockstep, in-process (conftest's paper_runs, recorded too): {name: (graph
    series, offline series)}."""
    return {name: (paper_runs['series'][name], offline(name)) for name in CASES}


@pytest.mark.parametrize('name', CASES)
def test_graph_in_lockstep_gives_the_offline_numbers(graph_runs, name):
    graph, reference = graph_runs[name]
    assert graph.t.shape == reference.t.shape == (10000,)
    graph_metrics, offline_metrics = compute_metrics(graph), compute_metrics(reference)
    worst = {key: relative_difference(graph_metrics[key], offline_metrics[key]) for key in COMPARED}
    print(f'{name}: largest relative metric difference graph vs offline {max(worst.values()):.3g} '
          f'({max(worst, key=worst.get)})')
    for key in COMPARED:
        np.testing.assert_allclose(graph_metrics[key], offline_metrics[key], rtol=RTOL, err_msg=key)
    # The whole run, not only its summary: the same sequence of states and commands.
    np.testing.assert_allclose(graph.q, reference.q, rtol=0, atol=1e-9)
    np.testing.assert_allclose(graph.torque, reference.torque, rtol=1e-9, atol=1e-9)
    np.testing.assert_array_equal(graph.x_d, reference.x_d)
    assert graph.mode == reference.mode


def test_paper_claims_hold_through_the_graph(graph_runs):
    hogan, force_cancel = (compute_metrics(graph_runs[name][0]) for name in ('case1_hogan', 'case1_force_cancel'))
    assert 130.0 < hogan['peak_contact_force_n'] < force_cancel['peak_contact_force_n'] < 170.0
    assert hogan['peak_tangential_force_n'] == 0.0
    early = graph_runs['case1_hogan'][0].t < 1.3  # free space: the two laws command the same torques
    np.testing.assert_array_equal(graph_runs['case1_hogan'][0].torque[early],
                                  graph_runs['case1_force_cancel'][0].torque[early])


# ---- switching while running ----------------------------------------------------------------------------------

def _client(graph):
    node = Node('test_switcher', context=graph.context)
    graph.add_node(node)
    client = AsyncParameterClient(node, 'impedance_controller')
    assert client.wait_for_services(timeout_sec=DEADLINE_S)
    return node, client


def _set_mode(graph, client, mode):
    future = client.set_parameters([Parameter('mode', value=mode)])
    assert graph.spin_until(future.done, DEADLINE_S)
    (result,) = future.result().results
    assert result.successful, result.reason


def _wrench_subscriptions(node):
    return sum(info.node_name == 'impedance_controller' for info in node.get_subscriptions_info_by_topic(WRENCH_TOPIC))


def test_hogan_force_cancel_switch_in_free_space_changes_no_torque():
    duration = 1.0  # first contact at 1.35 s
    with Graph(CONFIG / 'case1_hogan.yaml', duration=duration) as graph:
        node, client = _client(graph)
        assert graph.wait_matched()
        switched_at = []
        for after, mode, subscriptions in ((250, 'force_cancel', 0), (600, 'hogan', 1)):
            assert graph.spin_until(lambda n=after: graph.simulator.k >= n, DEADLINE_S)
            _set_mode(graph, client, mode)
            switched_at.append(graph.simulator.k)
            assert graph.controller.mode == mode
            assert graph.spin_until(lambda s=subscriptions: _wrench_subscriptions(node) == s, DEADLINE_S)
        graph.run(timeout_sec=120)
        series = graph.time_series()
    assert 0 < switched_at[0] < switched_at[1] < duration * 1000, switched_at
    for name in ('case1_hogan', 'case1_force_cancel'):
        np.testing.assert_array_equal(series.torque, offline(name, duration).torque)


def test_adaptive_weights_survive_a_switch_away_and_back():
    with Graph(CONFIG / 'case2_adaptive.yaml', duration=1.0, collect='topics') as graph:
        _, client = _client(graph)
        assert graph.wait_matched()
        assert graph.spin_until(lambda: graph.simulator.k >= 200, DEADLINE_S)
        _set_mode(graph, client, 'force_cancel')
        learnt = graph.controller.core.weights
        assert graph.spin_until(lambda: graph.simulator.k >= 500, DEADLINE_S)
        np.testing.assert_array_equal(graph.controller.core.weights, learnt)  # not adapting while inactive
        _set_mode(graph, client, 'adaptive')
        graph.run(timeout_sec=120)
        collector = graph.collector  # it keeps the latest of the controller's ~/status
        assert graph.spin_until(lambda: int(collector.controller_status.get('steps', 0)) >= graph.simulator.k,
                                DEADLINE_S)
        status = collector.controller_status
        assert status['mode'] == 'adaptive' and float(status['max_compute_us']) >= float(status['last_compute_us'])
        assert float(status['weights_norm']) == pytest.approx(np.linalg.norm(graph.controller.core.weights), rel=1e-5)
        assert float(status['max_abs_weight']) == pytest.approx(np.abs(graph.controller.core.weights).max())
    assert not np.array_equal(graph.controller.core.weights, learnt)
    assert np.abs(learnt).max() > 0.0 and not np.array_equal(learnt[:, 0], np.r_[-30.0, np.zeros(20)])


# ---- start-up and failures ------------------------------------------------------------------------------------

def _context_with(config):
    context = rclpy.Context()
    rclpy.init(args=['--ros-args', '--params-file', str(config)], context=context)
    return context


def test_a_controller_that_starts_late_is_waited_for_and_the_numbers_still_match():
    duration = 0.5
    context = _context_with(CONFIG / 'case1_force_cancel.yaml')
    nodes = NodeSet(context)
    try:
        simulator = nodes.add(SimulatorNode(context=context, parameter_overrides=[
            Parameter('duration_s', value=duration)]))
        nodes.add(TrajectoryNode(context=context))
        collector = nodes.add(Collector(['joint1', 'joint2'], context=context))
        nodes.spin_until(lambda: False, 0.3)
        assert simulator.phase == 'waiting' and not collector.commands
        controller = nodes.add(ImpedanceControllerNode(context=context))
        assert nodes.spin_until(lambda: simulator.done, DEADLINE_S)
        assert simulator.finished and simulator.k == 500
        assert controller.core.steps >= 500
    finally:
        nodes.close()
        context.try_shutdown()


def test_step_zero_is_re_sent_until_answered_and_the_run_still_matches():
    """The controller is matched but not spinning while step 0 goes out: the simulator re-sends it until answered,
    and gets one command per step."""
    duration = 0.3
    with Graph(CONFIG / 'case1_force_cancel.yaml', duration=duration) as graph:
        graph.remove_node(graph.controller)
        assert graph.wait_matched()
        assert graph.spin_until(lambda: graph.simulator.resends >= 2, DEADLINE_S)
        graph.executor.add_node(graph.controller)
        graph._detached.remove(graph.controller)  # noqa: SLF001 (back on the executor)
        graph.run(timeout_sec=120)
        series = graph.time_series()
        assert graph.simulator.commands == graph.simulator.k == 300 and graph.simulator.ignored_commands <= 1
    np.testing.assert_array_equal(series.torque, offline('case1_force_cancel', duration).torque)


def test_the_controller_answers_each_stamp_once_and_re_sends_a_lost_answer(ros_nodes):
    controller = ros_nodes.add(ImpedanceControllerNode(context=ros_nodes.context, parameter_overrides=[
        Parameter('mode', value='force_cancel'), Parameter('use_sim_time', value=True)]))
    fake = ros_nodes.add(FakeSimulator(ros_nodes.context))
    assert ros_nodes.spin_until(fake.matched)

    def publish(ns, names=('joint1', 'joint2')):
        fake.reference(ns)
        fake.state(ns, names, (0.0022, 1.5019) if names == ('joint1', 'joint2') else (1.5019, 0.0022))

    publish(0)
    assert ros_nodes.spin_until(lambda: len(fake.commands) == 1)
    publish(0)  # a repeat at once: ignored (the answer is on its way)
    assert ros_nodes.spin_until(lambda: controller.core.ignored_duplicates == 1)
    answered = time.monotonic()
    ros_nodes.spin_until(lambda: time.monotonic() - answered > RESEND_AFTER_S)
    publish(0)  # still repeated after RESEND_AFTER_S: the answer was lost, send it again
    assert ros_nodes.spin_until(lambda: len(fake.commands) == 2)
    assert fake.commands[0] == fake.commands[1] and controller.core.resent_commands == 1
    publish(1_000_000, names=('joint2', 'joint1'))  # next step, joints in the other order: read by name
    assert ros_nodes.spin_until(lambda: len(fake.commands) == 3)
    assert controller.core.steps == 2
    publish(2_000_000, names=('joint1', 'elbow'))  # a state without joint2 is rejected, not answered
    assert ros_nodes.spin_until(lambda: controller.core.rejected_states == 1)
    assert len(fake.commands) == 3


class SilentController(Node):
    """Subscribes to the joint states and advertises commands, but never answers."""

    def __init__(self, context):
        super().__init__('silent_controller', context=context)
        self.states = 0
        self.create_publisher(Float64MultiArray, COMMAND_TOPIC, COMMAND_QOS)
        self.create_subscription(JointState, JOINT_STATES_TOPIC, self._on_state, JOINT_STATE_QOS)

    def _on_state(self, msg):
        self.states += 1


def test_a_controller_that_never_answers_fails_the_run_with_a_clear_error(ros_nodes):
    simulator = ros_nodes.add(SimulatorNode(context=ros_nodes.context, parameter_overrides=[
        Parameter('lockstep_timeout_s', value=1.0)]))
    silent = ros_nodes.add(SilentController(ros_nodes.context))
    assert ros_nodes.spin_until(lambda: simulator.done, DEADLINE_S)
    assert simulator.failed and silent.states >= 1
    assert COMMAND_TOPIC in simulator.error and 'step 0' in simulator.error and '1 s' in simulator.error


def test_a_controller_that_stops_answering_fails_the_run_naming_the_step():
    with Graph(CONFIG / 'case1_force_cancel.yaml', duration=5.0,
               simulator_overrides=[('lockstep_timeout_s', 1.0)]) as graph:
        assert graph.wait_matched()
        assert graph.spin_until(lambda: graph.simulator.k >= 200, DEADLINE_S)
        graph.remove_node(graph.controller)
        stopped_at = graph.simulator.k
        with pytest.raises(bringup.GraphError, match='simulator failed'):
            graph.run(timeout_sec=DEADLINE_S)
        step = graph.simulator.k
        assert stopped_at <= step <= stopped_at + 1
        assert f'step {step} ' in graph.simulator.error and COMMAND_TOPIC in graph.simulator.error


def test_no_controller_at_all_is_a_start_up_timeout(ros_nodes):
    simulator = ros_nodes.add(SimulatorNode(context=ros_nodes.context, parameter_overrides=[
        Parameter('startup_timeout_s', value=0.5)]))
    assert ros_nodes.spin_until(lambda: simulator.done, DEADLINE_S)
    assert simulator.failed and 'no controller matched within 0.5 s' in simulator.error


# ---- reset and pause --------------------------------------------------------------------------------------------

def _call(graph, client, request):
    assert client.wait_for_service(timeout_sec=DEADLINE_S)
    future = client.call_async(request)
    assert graph.spin_until(future.done, DEADLINE_S)
    return future.result()


def test_pause_holds_the_loop_and_reset_starts_the_scenario_again():
    duration = 0.4
    with Graph(CONFIG / 'case2_adaptive.yaml', duration=duration) as graph:
        node = Node('test_services', context=graph.context)
        graph.add_node(node)
        pause = node.create_client(SetBool, '/simulator/pause')
        reset = node.create_client(Trigger, '/simulator/reset')
        reset_controller = node.create_client(Trigger, '/impedance_controller/reset')
        assert graph.wait_matched()
        assert graph.spin_until(lambda: graph.simulator.k >= 100, DEADLINE_S)
        assert _call(graph, pause, SetBool.Request(data=True)).success
        held = graph.simulator.k
        graph.spin_until(lambda: False, 0.2)  # nothing may happen while paused
        assert graph.simulator.k <= held + 1 and graph.simulator.paused
        assert _call(graph, pause, SetBool.Request(data=False)).success
        graph.run(timeout_sec=120)
        first = graph.time_series()
        assert _call(graph, reset, Trigger.Request()).success
        assert graph.simulator.phase == 'waiting' and graph.simulator.k == 0
        # Episodes begin only through the controller's own reset, never from a stamp that went back.
        assert 'new episode 2' in _call(graph, reset_controller, Trigger.Request()).message
        graph.run(timeout_sec=120)
        second = graph.time_series()
        assert graph.controller.core.episodes == 2
    expected = offline('case2_adaptive', duration)
    np.testing.assert_array_equal(first.torque, expected.torque)
    np.testing.assert_array_equal(second.torque, expected.torque)


# ---- real time --------------------------------------------------------------------------------------------------

@pytest.fixture
def soft_config(tmp_path):
    """Case 1 force-cancel with a soft impedance: tolerant of the delays of a loaded machine in real time."""
    document = yaml.safe_load((CONFIG / 'case1_force_cancel.yaml').read_text())
    document['impedance_controller']['ros__parameters']['impedance'].update(damping=[20.0, 20.0],
                                                                            stiffness=[200.0, 200.0])
    path = tmp_path / 'soft.yaml'
    path.write_text(yaml.safe_dump(document))
    return path


def test_realtime_mode_steps_on_the_wall_clock_and_measures_latency(soft_config):
    with Graph(soft_config, duration=0.5, timing='realtime') as graph:
        graph.run(timeout_sec=DEADLINE_S)
        simulator = graph.simulator
        # The first 0.1 s (realtime_warmup_s) step on their commands, the rest on the wall-clock timer.
        assert simulator.finished and simulator.ticks == simulator.k - 100 and simulator.k == 500
        latency = simulator.latency_stats_us()
        assert latency['samples'] > 0 and 0.0 < latency['p50'] <= latency['max']
        series = graph.time_series()
    assert np.all(np.isfinite(series.torque)) and series.t[-1] == pytest.approx(0.499)


class FirstAnswerOnly(Node):
    """Answers the first joint state (the handshake) with ``answer``, then goes quiet."""

    def __init__(self, context, answer):
        super().__init__('first_answer_only', context=context)
        self.efforts, self.answer = [], tuple(answer)
        self._publisher = self.create_publisher(Float64MultiArray, COMMAND_TOPIC, COMMAND_QOS)
        self.create_subscription(JointState, JOINT_STATES_TOPIC, self._on_state, JOINT_STATE_QOS)

    def _on_state(self, msg):
        if not self.efforts:
            self._publisher.publish(Float64MultiArray(data=list(self.answer)))
        self.efforts.append(tuple(msg.effort))


@pytest.mark.parametrize('fallback', ['zero', 'hold', 'position'])
def test_realtime_command_timeout_applies_the_fallback_and_reports_it_once(ros_nodes, fallback):
    # The one answer holds the arm (its gravity torque at the start), so that a timeout long enough for a loaded
    # machine's stalls between the answer's arrival and the next tick (0.25 s) leaves the arm where it was.
    holding = TwoLinkArm().dynamics_scalars(0.0022, 1.5019, 0.0, 0.0)[5:7]
    simulator = ros_nodes.add(SimulatorNode(context=ros_nodes.context, parameter_overrides=[
        Parameter('timing', value='realtime'), Parameter('duration_s', value=0.6),
        Parameter('command_timeout_s', value=0.25), Parameter('realtime_warmup_s', value=0.0),
        Parameter('command_fallback', value=fallback)]))
    quiet = ros_nodes.add(FirstAnswerOnly(ros_nodes.context, holding))
    assert ros_nodes.spin_until(lambda: simulator.done and len(quiet.efforts) >= 601, DEADLINE_S)
    assert simulator.finished and simulator.command_timeouts == 1
    assert holding in quiet.efforts      # the command is held while fresh
    assert simulator.missed_cycles >= 250
    plant = simulator.plant
    if fallback == 'zero':
        assert quiet.efforts[-1] == (0.0, 0.0)  # no torque, on request: the arm falls
        return
    # Held: the last effort is the plant's gravity minus damping, and the arm barely moved (it falls 1.7 m in 0.5 s
    # without it).
    gravity = TwoLinkArm().dynamics_scalars(plant.q1, plant.q2, 0.0, 0.0)[5:7]
    assert abs(quiet.efforts[-1][0] - gravity[0]) < 2.0 * abs(plant.dq1) + 2.0 + 1e-6
    assert abs(plant.dq1) < 0.5 and abs(plant.dq2) < 0.5
    assert abs(plant.q1 - 0.0022) < 0.2 and abs(plant.q2 - 1.5019) < 0.2
    assert 'fallback' in simulator.health()[1] or simulator.finished


# ---- fc-bringup -------------------------------------------------------------------------------------------------

@pytest.mark.parametrize('executor', ['events', 'single'])
def test_bringup_runs_a_scenario_and_prints_one_summary_line(capfd, executor):
    assert bringup.main([str(CONFIG / 'case1_hogan.yaml'), '--duration', '0.5', '--executor', executor]) == 0
    (line,) = [text for text in capfd.readouterr().out.splitlines() if text.strip()]
    assert line.startswith('case1_hogan: lockstep, hogan, 500 steps') and 'peak contact force' in line


@pytest.mark.parametrize('argv, message', [
    (['/nonexistent/scenario.yaml'], 'cannot read parameter file'),
    (['{broken}'], 'not valid YAML'),
    (['{config}', '--duration', '-1'], '--duration must be > 0'),
])
def test_bringup_bad_input_exits_2_with_one_line(tmp_path, capsys, argv, message):
    broken = tmp_path / 'broken.yaml'
    broken.write_text('simulator:\n  ros__parameters: {duration_s: [1, \n')
    argv = [arg.format(broken=broken, config=CONFIG / 'case1_hogan.yaml') for arg in argv]
    assert bringup.main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1


def test_bringup_records_a_bag_with_the_recorder_node(tmp_path, capfd):
    bag = tmp_path / 'bag'
    assert bringup.main([str(CONFIG / 'case1_force_cancel.yaml'), '--duration', '0.2', '--record', str(bag)]) == 0
    assert (bag / 'metadata.yaml').is_file()
    assert '/joint_states' in (bag / 'metadata.yaml').read_text()


def test_bringup_without_the_recorder_says_so(monkeypatch):
    monkeypatch.setitem(sys.modules, 'fc_impedance.nodes.recorder_node', None)  # import fails
    with pytest.raises(bringup.RecorderUnavailableError, match='recording needs the recorder node'):
        bringup.recorder_factory('/tmp/never-written')


def test_bringup_hook_adds_extra_nodes_on_the_same_context():
    made = []

    def factory(context):
        node = Node('extra_node', context=context)
        made.append(node)
        return node
    start = time.monotonic()
    with Graph(CONFIG / 'case1_force_cancel.yaml', duration=0.1, extra_node_factories=[factory]) as graph:
        assert made and made[0] in graph.nodes and made[0].context is graph.context
        graph.run(timeout_sec=DEADLINE_S)
    assert not math.isnan(graph.steps_per_second) and time.monotonic() - start < DEADLINE_S
