"""The nodes as separate processes (the console scripts), in both timing modes.

Lockstep: the three processes close the loop by themselves, the simulator exits 0 when the scenario is done, and
the state it reaches is the offline runner's. Real time: they run the scenario on the wall clock. The controller and
the trajectory node shut down cleanly on SIGINT (exit 0). Every process is ended by the test (SIGINT, then kill).

Parameter overrides name the node (``-p simulator:duration_s:=1.0``): a plain ``-p duration_s:=1.0`` does not beat
the simulator's own section of the parameter file (rcl gives node-specific file entries precedence over global
command-line ones).
"""

import json
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from conftest import CONFIG, DEADLINE_S, spin_until
from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from fc_impedance.core.errors import FcImpedanceError
from fc_impedance.nodes import COMMAND_TOPIC, JOINT_STATES_TOPIC
from fc_impedance.nodes.qos import COMMAND_QOS, STATUS_QOS
from fc_impedance.nodes.wire import CommandCodec, JointStateCodec
from fc_impedance.tools.process_trial import run_flood_trial, stop_processes
from fc_sim.core.runner import run_scenario
from fc_sim.core.scenario import load_scenario

pytestmark = pytest.mark.ros

BIN = Path(sys.executable).parent
EXECUTABLES = ('simulator', 'impedance_controller', 'trajectory')
LISTENER_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=5000, reliability=ReliabilityPolicy.RELIABLE)


@pytest.fixture
def launch(tmp_path):
    """Start console scripts; on teardown SIGINT whatever still runs, wait, then kill."""
    if not all((BIN / name).exists() for name in EXECUTABLES):
        pytest.skip(f'console scripts missing from {BIN}: run `make venv`')
    processes = []

    def start(name, *args):
        log = open(tmp_path / f'{name}.log', 'w')  # noqa: SIM115 (closed at teardown)
        process = subprocess.Popen([str(BIN / name), *args], stdout=log, stderr=subprocess.STDOUT, text=True)
        process.log_path, process.log = tmp_path / f'{name}.log', log
        processes.append(process)
        return process

    yield start
    stop_processes(processes)


class Listener(Node):
    def __init__(self, context):
        super().__init__('test_listener', context=context)
        self.states = {}
        self.commands = {}
        self.status = {}
        self._reader = JointStateCodec(['joint1', 'joint2'])
        # Test equipment must not lose a state when this process falls behind on a loaded machine: a reader queue
        # that holds the whole run (DDS acknowledges what is queued, so the simulator's history never overflows).
        self.create_subscription(JointState, JOINT_STATES_TOPIC, self._on_state, LISTENER_QOS)
        self.create_subscription(DiagnosticStatus, '/simulator/status', self._on_status, STATUS_QOS)
        # The controller's answers, by the stamp they answer: a second witness of the run. After a kill -9 of a
        # reader of /joint_states, Fast DDS may stop delivering that topic to the other readers (shared-memory
        # ports of the dead process), but a topic the dead process only wrote still arrives.
        self.create_subscription(Float64MultiArray, COMMAND_TOPIC, self._on_command, LISTENER_QOS)

    def _on_command(self, msg):
        data, tag = CommandCodec.read_message(msg)
        if tag is not None and tag[0] == 'answer':
            self.commands[tag[1]] = data

    def _on_state(self, msg):
        try:
            ns, q, dq = self._reader.read_message(msg)
            self.states[ns] = (*q, *dq, *msg.effort)
        except FcImpedanceError:
            pass  # not the simulator's (a node of another session on the same domain would be a test-setup error)

    def _on_status(self, msg):
        self.status = {value.key: value.value for value in msg.values}


def _log(process) -> str:
    process.log.flush()
    return process.log_path.read_text()


def _stop_cleanly(processes):
    for process in processes:
        process.send_signal(signal.SIGINT)
    for process in processes:
        assert process.wait(timeout=30) == 0, _log(process)


def _run(launch, ros_nodes, config, *simulator_args):
    """Controller, trajectory and simulator processes; the simulator waits for the test's listener too."""
    listener = ros_nodes.add(Listener(ros_nodes.context))
    ros_args = ['--ros-args', '--params-file', str(config)]
    others = [launch('impedance_controller', *ros_args), launch('trajectory', *ros_args)]
    simulator = launch('simulator', *ros_args, '-p', 'simulator:wait_for_subscribers:=2', *simulator_args)
    assert spin_until(ros_nodes.executor, lambda: simulator.poll() is not None, 120.0), _log(simulator)
    assert simulator.returncode == 0, _log(simulator)
    assert 'finished at t = 1 s after 1000 steps' in _log(simulator)
    # Everything the simulator published reached the listener before it exited (it waits for the acks).
    assert spin_until(ros_nodes.executor, lambda: len(listener.states) == 1001, DEADLINE_S), len(listener.states)
    _stop_cleanly(others)
    return listener


def test_three_processes_close_the_loop_in_lockstep_and_match_the_offline_run(launch, ros_nodes):
    config = CONFIG / 'case1_force_cancel.yaml'
    listener = _run(launch, ros_nodes, config, '-p', 'simulator:duration_s:=1.0')
    scenario = load_scenario(config)
    scenario.simulator['duration_s'] = 1.0
    expected = run_scenario(scenario)
    last = listener.states[999_000_000]  # t = 0.999 s: q, q' of the offline run's last row, bit for bit
    np.testing.assert_array_equal(last[:4], [*expected.q[-1], *expected.dq[-1]])
    final = listener.states[1_000_000_000]  # the final state carries the last torque applied
    np.testing.assert_array_equal(final[4:], expected.torque[-1])


def test_three_processes_run_in_real_time(launch, ros_nodes, tmp_path):
    document = yaml.safe_load((CONFIG / 'case1_force_cancel.yaml').read_text())
    document['impedance_controller']['ros__parameters']['impedance'].update(damping=[20.0, 20.0],
                                                                            stiffness=[200.0, 200.0])
    config = tmp_path / 'soft.yaml'  # tolerant of the delays of a loaded machine
    config.write_text(yaml.safe_dump(document))
    listener = _run(launch, ros_nodes, config, '-p', 'simulator:duration_s:=1.0', '-p', 'simulator:timing:=realtime')
    efforts = np.array([state[4:] for _, state in sorted(listener.states.items())])
    assert np.all(np.isfinite(efforts)) and np.count_nonzero(efforts[1:, 0]) > 500  # the controller's torques


def test_a_bad_parameter_exits_2_with_one_line(launch):
    process = launch('simulator', '--ros-args', '-p', 'timing:=sometimes')
    assert process.wait(timeout=DEADLINE_S) == 2
    lines = [line for line in _log(process).splitlines() if line.strip()]
    assert lines[-1].startswith('simulator:') and 'timing' in lines[-1]


def _kill_and_restart_the_controller(launch, ros_nodes, gap_s, *simulator_args):
    """kill -9 of the controller at about step 300, a new controller process ``gap_s`` (wall) after the kill; the
    simulator must finish the run where the offline run does. Returns the simulator's log."""
    config = CONFIG / 'case1_force_cancel.yaml'
    listener = ros_nodes.add(Listener(ros_nodes.context))
    ros_args = ['--ros-args', '--params-file', str(config)]
    controller = launch('impedance_controller', *ros_args)
    trajectory = launch('trajectory', *ros_args)
    simulator = launch('simulator', *ros_args, '-p', 'simulator:wait_for_subscribers:=2',
                       '-p', 'simulator:duration_s:=1.0', *simulator_args)
    assert spin_until(ros_nodes.executor, lambda: len(listener.states) >= 300, 120.0), _log(simulator)
    controller.kill()
    controller.wait(timeout=30)
    killed_at, killed = len(listener.states), time.monotonic()
    # The gap is the scenario (a user who takes gap_s to restart it), not a wait for something.
    spin_until(ros_nodes.executor, lambda: time.monotonic() - killed >= gap_s, gap_s + 1.0)
    replacement = launch('impedance_controller', *ros_args)
    waiting = {}

    def record_waiting():
        if int(listener.status.get('pending_resends', '0') or 0) > 0 and not waiting:
            waiting.update(listener.status)  # the simulator's status while it waits (WARN, the step)
        return simulator.poll() is not None
    assert spin_until(ros_nodes.executor, record_waiting, 180.0), _log(simulator)
    log = _log(simulator)
    resends = [line for line in log.splitlines() if 'answered after' in line]
    print(f'controller killed after {killed_at} states, restarted {gap_s:g} s later; '
          f'{resends[-1] if resends else "no re-send logged"}; status while waiting: '
          f"{waiting.get('message', waiting.get('state'))}; exit {simulator.returncode}")
    assert simulator.returncode == 0, log
    assert 'finished at t = 1 s after 1000 steps' in log and 're-sending it until a controller answers' in log
    # Where the run ended, from the simulator's own log (no subscriber needed: after a kill -9 of a reader of the
    # loop's topics, Fast DDS may stop delivering them to this process's readers), against the offline run.
    final = re.search(r"final state: q = \[(.*?)\] rad, q' = \[(.*?)\] rad/s", log)
    assert final, log
    scenario = load_scenario(config)
    scenario.simulator['duration_s'] = 1.0
    plant = scenario.plant()
    run_scenario(scenario, plant=plant)  # leaves the plant at t = 1 s, the simulator's final state
    q_end, dq_end, _ = plant.sample()
    q, dq = ([float(value) for value in group.split(',')] for group in final.groups())
    np.testing.assert_allclose([*q, *dq], [*q_end, *dq_end], rtol=0, atol=1e-12)
    if 1_000_000_000 in listener.states:  # and as this process received it, when DDS kept the topic flowing
        np.testing.assert_allclose(listener.states[1_000_000_000][:4], [*q, *dq], rtol=0, atol=0)
    _stop_cleanly([replacement, trajectory])
    return log


def test_a_controller_killed_and_restarted_mid_run_resumes_the_lockstep_run(launch, ros_nodes):
    """kill -9 of the controller at about step 300; a new controller process joins at once: the simulator re-sends
    the pending step (WARN while it waits), the new controller answers it, and the run ends where the offline run
    does (force-cancel is stateless, so the restart changes nothing)."""
    _kill_and_restart_the_controller(launch, ros_nodes, 0.0, '-p', 'simulator:lockstep_timeout_s:=60.0')


def test_the_default_lockstep_timeout_outlasts_a_controller_restarted_5_s_after_its_kill(launch, ros_nodes):
    """As a user restarts it by hand: the new process starts 5 s after the kill -9 and needs seconds to import,
    build and discover; the simulator's default lockstep_timeout_s (no override here) still waits for it."""
    log = _kill_and_restart_the_controller(launch, ros_nodes, 5.0)
    assert 'stopped answering' not in log


def test_a_second_command_publisher_is_reported_and_never_applied(launch, ros_nodes):
    """A rogue node publishes [500, 500] on the command topic (and a command tagged for a step not yet
    published) from about step 300 on; the simulator applies only its paired controller's answers, counts the rest,
    names the publishers in a WARN, and the run ends where the offline run does, bit for bit."""
    config = CONFIG / 'case1_force_cancel.yaml'
    listener = ros_nodes.add(Listener(ros_nodes.context))
    rogue = ros_nodes.add(Node('rogue_commander', context=ros_nodes.context))
    ros_args = ['--ros-args', '--params-file', str(config)]
    others = [launch('impedance_controller', *ros_args), launch('trajectory', *ros_args)]
    simulator = launch('simulator', *ros_args, '-p', 'simulator:wait_for_subscribers:=2',
                       '-p', 'simulator:duration_s:=1.0')
    assert spin_until(ros_nodes.executor, lambda: len(listener.states) >= 300, 120.0), _log(simulator)
    publisher = rogue.create_publisher(Float64MultiArray, COMMAND_TOPIC, COMMAND_QOS)
    sent = 0
    future_step = CommandCodec(2)

    def flood():
        nonlocal sent
        if simulator.poll() is not None:
            return True
        if publisher.get_subscription_count() >= 1:
            publisher.publish(Float64MultiArray(data=[500.0, 500.0]))
            publisher.publish(future_step.write(5_000_000_000, (500.0, 500.0)))  # "the answer to t = 5 s"
            sent += 2
        return False
    assert spin_until(ros_nodes.executor, flood, 120.0), _log(simulator)
    log = _log(simulator)
    assert simulator.returncode == 0, log
    assert spin_until(ros_nodes.executor, lambda: len(listener.states) == 1001, DEADLINE_S), len(listener.states)
    assert spin_until(ros_nodes.executor, lambda: listener.status.get('state') == 'finished', DEADLINE_S)
    status = listener.status
    print(f"\n[foreign commands] rogue commands sent {sent}; simulator: commands applied {status['commands']}, foreign "
          f"{status['foreign_commands']}, stale {status['stale_commands']}; last: {status['last_foreign_command']}")
    assert sent > 0 and int(status['foreign_commands']) > 0 and int(status['commands']) == 1000
    assert 'ignored' in log and 'foreign command(s)' in log and '/impedance_controller' in log
    # The names come from discovery, which can name a new node a moment after its endpoint: the status has them.
    assert '/rogue_commander' in status['last_foreign_command'], status['last_foreign_command']
    scenario = load_scenario(config)
    scenario.simulator['duration_s'] = 1.0
    expected = run_scenario(scenario)
    np.testing.assert_array_equal(listener.states[999_000_000][:4], [*expected.q[-1], *expected.dq[-1]])
    _stop_cleanly(others)


@pytest.mark.parametrize('flood', ['offgrid', 'zero'])
def test_a_flood_of_foreign_states_is_refused_and_the_lockstep_run_is_the_offline_one(flood, tmp_path):
    """A fourth process floods /joint_states at 8 kHz with our joints (stamps off the grid, or 0) from
    about step 200 on: the controller refuses them (from the bytes), the lockstep run finishes and every state is
    the offline runner's, bit for bit. The speed under the flood is a benchmark (bench/bench_flood.py)."""
    figures = run_flood_trial(CONFIG / 'case1_force_cancel.yaml', 1.0, tmp_path, flood)
    print(f'\n[state flood] {flood} flood: ' + json.dumps(figures))
    # The run's end from the simulator itself (its exit code, its last line), not from a status that may not have
    # reached the listener yet.
    assert figures['simulator_exit'] == 0, figures
    assert 'finished at t = 1 s after 1000 steps' in (tmp_path / 'simulator.log').read_text(), figures
    assert figures['flood_sent'] > 0 and figures['max_state_difference_rad'] == 0.0, figures
    refused = figures['second_source_states'] + figures['stamp_back']
    assert refused > 0 and figures['controller_fault'] == '', figures  # the lockstep configs say: ignore


def test_a_second_source_of_our_joints_is_a_fault_where_the_controller_acts_on_its_states(tmp_path):
    """joint_states.second_source: fault (the node's default, a real arm): an off-grid state of our joints puts the
    controller in its safe state with an ERROR naming the topic's publishers, the offender among them; the run goes
    on held. The offender publishes at 1 kHz, as a second driver of the arm would (the 8 kHz flood is the test
    above's). The flood begins before the simulator starts (flood_from_s 0: once it reaches the controller), so the
    fault is there at the first step whatever the speed of the processes: every step is answered by the safe state.
    """
    figures = run_flood_trial(CONFIG / 'case1_force_cancel.yaml', 1.0, tmp_path, 'offgrid', flood_rate=1000.0,
                              flood_from_s=0.0,
                              controller_args=['-p', 'impedance_controller:joint_states.second_source:=fault'])
    print('\n[second source] fault: ' + json.dumps(figures))
    assert figures['simulator_exit'] == 0, figures
    assert 'finished at t = 1 s after 1000 steps' in (tmp_path / 'simulator.log').read_text(), figures
    assert figures['controller_level'] == 2 and figures['second_source_states'] > 0, figures
    assert figures['safe_steps'] == figures['controller_steps'] == 1001, figures  # steps 0..1000, all held
    fault = figures['controller_fault']
    assert fault.startswith('second source of joint1, joint2 on /joint_states'), fault
    assert 'is off the 1000 Hz grid of the state source' in fault and 'safe state (hold)' in fault, fault
    # The offender by name. The list of the topic's publishers is the graph cache's when the text was made: the
    # simulator's entry can reach it seconds after its first state on a loaded machine (seen: only /state_flood).
    assert '/state_flood' in fault and 'publisher(s): ' in fault, fault


class _Exited:
    """A process that has exited with 0 (what ``_wait_for_the_end`` polls)."""

    returncode = 0

    def poll(self):
        return 0


def _status(*values) -> DiagnosticStatus:
    return DiagnosticStatus(values=[KeyValue(key=key, value=value) for key, value in values])


def test_a_trial_reads_the_controllers_count_once_it_answered_the_final_state_however_late_that_arrives(ros_nodes):
    """The trial's listener can be seconds behind the run (a flood in front of the statuses on a loaded machine):
    in lockstep it reads the controller's status once that counts the final state's command, not after a pause.
    The count arrives 1.5 s after the simulator's final status here; a fixed 0.5 s pause read 2000."""
    from fc_impedance.tools.process_trial import TrialListener, _wait_for_the_end

    listener = ros_nodes.add(TrialListener(['joint1', 'joint2'], ros_nodes.context, listen_states=False))
    source = ros_nodes.add(Node('trial_statuses', context=ros_nodes.context))
    simulator = source.create_publisher(DiagnosticStatus, '/simulator/status', STATUS_QOS)
    controller = source.create_publisher(DiagnosticStatus, '/impedance_controller/status', STATUS_QOS)
    assert ros_nodes.spin_until(lambda: simulator.get_subscription_count() and controller.get_subscription_count())
    simulator.publish(_status(('state', 'finished'), ('step', '2000')))
    controller.publish(_status(('steps', '2000')))
    late = []

    def answer_the_final_state():
        late[0].cancel()
        controller.publish(_status(('steps', '2001')))

    late.append(source.create_timer(1.5, answer_the_final_state))
    finished, status = _wait_for_the_end(ros_nodes.executor, listener, _Exited(), ros_nodes.context, 5.0,
                                         final_step=2000)
    assert finished and status['steps'] == '2001', status


def test_the_controller_takes_its_model_from_the_robot_description_topic(launch, ros_nodes):
    """robot_description_topic: true: the URDF comes from /robot_description, latched (transient local) as
    robot_state_publisher publishes it; the controller then runs the URDF (task-space) path with it."""
    from rcl_interfaces.srv import GetParameters
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from std_msgs.msg import String
    urdf = (CONFIG.parent / 'urdf' / 'two_link_arm.urdf').read_text()
    node = Node('test_robot_state_publisher', context=ros_nodes.context)
    ros_nodes.add(node)
    latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
    node.create_publisher(String, '/robot_description', latched).publish(String(data=urdf))
    controller = launch('impedance_controller', '--ros-args', '--params-file', str(CONFIG / 'case1_force_cancel.yaml'),
                        '-p', 'impedance_controller:robot_description_topic:=true')
    # The probe that reads the topic has the controller's name and services too: ask once the controller is up.
    assert spin_until(ros_nodes.executor, lambda: 'model from /robot_description' in _log(controller), DEADLINE_S)
    client = node.create_client(GetParameters, '/impedance_controller/get_parameters')
    assert client.wait_for_service(timeout_sec=DEADLINE_S), _log(controller)
    future = client.call_async(GetParameters.Request(names=['robot_description']))
    assert spin_until(ros_nodes.executor, future.done, DEADLINE_S)
    assert future.result().values[0].string_value == urdf
    _stop_cleanly([controller])


def test_the_controller_without_a_robot_description_message_exits_2_with_the_reason(launch):
    controller = launch('impedance_controller', '--ros-args', '--params-file', str(CONFIG / 'case1_force_cancel.yaml'),
                        '-p', 'impedance_controller:robot_description_topic:=true',
                        '-p', 'impedance_controller:robot_description_timeout_s:=1.0')
    assert controller.wait(timeout=DEADLINE_S) == 2, _log(controller)
    assert 'no URDF on /robot_description within 1 s' in _log(controller).splitlines()[-1]
