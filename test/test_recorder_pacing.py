"""A recorder in its own process paces a lockstep run (fc_sim.core.pacing): nothing is lost however long it does not
run, a killed one holds the run only for the simulator's pacing_timeout_s, and one that stops releases the run.

The graph is the real one, as in test_recorder_faults (recorder, impedance_controller, trajectory and simulator
executables, case1_force_cancel, lockstep, the simulator waiting for two /joint_states subscribers). A machine too
busy to run the recorder is made on purpose: the recorder gets SIGSTOP, so it takes nothing, acknowledges nothing
and its DDS threads stop, until SIGCONT. Without pacing the writers (100 samples each) overwrite what it has not taken;
with it the simulator waits. Every wait is on a condition (the simulator's status, its log) with a deadline.
Only the step streams are paced: the controller's ~/status goes out on the wall clock (5 Hz, latched, depth 1), and
a recorder that does not run for longer than its period loses statuses (reported as lost).
"""

import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import CONFIG, DEADLINE_S, spin_until
from diagnostic_msgs.msg import DiagnosticStatus
from rclpy.node import Node
from sensor_msgs.msg import TimeReference

from fc_impedance.bags.reader import read_bag
from fc_impedance.core.stamps import NS_PER_S
from fc_impedance.nodes import PROGRESS_TOPIC
from fc_impedance.nodes.progress import (
    ProgressWriter,
    progress_message,
    read_header_stamp_ns,
    read_progress,
    read_serialized_command_tag,
)
from fc_impedance.nodes.qos import PROGRESS_QOS, STATUS_QOS
from fc_impedance.nodes.wire import CommandCodec, time_ns
from fc_impedance.tools.process_trial import stop_processes
from fc_sim.core.pacing import NOTHING_TAKEN

pytestmark = pytest.mark.ros

BIN = Path(sys.executable).parent
ROS_ARGS = ['--ros-args', '--params-file', str(CONFIG / 'case1_force_cancel.yaml')]
MS = 1_000_000
STEP_TOPICS = ('/joint_states', '/wall/wrench', '/clock')
#: Start-up deadline of the four processes (wall s): imports and discovery take over a minute on a machine loaded
#: enough (seen: the simulator's default 60 s ran out with the recorder not yet subscribed).
STARTUP_S = 300.0


class StatusListener(Node):
    """The simulator's status; and a pacer of the test's own, ``hold``: announced, it never takes a step, so the run
    stops at step pacing_window until ``release`` (deterministic: a test acts mid-run however fast the run goes and
    however late this process runs; a wait for 'step >= 100' raced the run's end on a fast machine)."""

    HOLD = '/test_hold'

    def __init__(self, context):
        super().__init__('test_pacing_listener', context=context)
        self.status = {}
        self.message = ''
        self.create_subscription(DiagnosticStatus, '/simulator/status', self._on_status, STATUS_QOS)
        self._hold = None

    def _on_status(self, msg):
        self.status = {value.key: value.value for value in msg.values}
        self.message = msg.message

    def hold(self):
        """Latched (transient local): a simulator started later gets it before its first step."""
        self._hold = self.create_publisher(TimeReference, PROGRESS_TOPIC, PROGRESS_QOS)
        self._hold.publish(progress_message(self.HOLD, NOTHING_TAKEN))

    def held(self) -> bool:
        return 'waits for pacer(s)' in self.message and self.HOLD in self.message

    def release(self):
        self._hold.publish(progress_message(self.HOLD, 0, released=True))


@pytest.fixture
def graph(tmp_path):
    """start(name, *args) of console scripts in their own process groups; all stopped (SIGCONT, SIGINT) at the end."""
    processes = {}

    def start(name, *args):
        log = open(tmp_path / f'{name}.log', 'w')  # noqa: SIM115 (closed at teardown)
        process = subprocess.Popen([str(BIN / name), *args], stdout=log, stderr=subprocess.STDOUT, text=True,
                                   start_new_session=True)
        process.log = log
        processes[name] = process
        return process

    yield start
    stop_processes(processes.values(), timeout_s=30.0, group=True, resume=True)  # a test may leave one stopped


def _log(tmp_path, name) -> str:
    return (tmp_path / f'{name}.log').read_text()


def _start_graph(graph, tmp_path, duration_s, *simulator_args):
    recorder = graph('recorder', *ROS_ARGS, '-p', f'output:={tmp_path / "bag"}')
    graph('impedance_controller', *ROS_ARGS)
    graph('trajectory', *ROS_ARGS)
    simulator = graph('simulator', *ROS_ARGS, '-p', f'simulator:duration_s:={duration_s}',
                      '-p', 'simulator:wait_for_subscribers:=2', '-p', f'simulator:startup_timeout_s:={STARTUP_S}',
                      *simulator_args)
    return recorder, simulator


def _wait_for_step(ros_nodes, listener, tmp_path, step=100):
    """Until the simulator's status says it reached ``step`` (the start-up of four processes is given STARTUP_S)."""
    assert ros_nodes.spin_until(lambda: int(listener.status.get('step', '0') or 0) >= step, STARTUP_S), \
        _log(tmp_path, 'simulator')


def _wait_until_held(ros_nodes, listener, tmp_path):
    """Until the run stops at the test's hold (listener.hold before the graph starts; STARTUP_S as above)."""
    assert ros_nodes.spin_until(listener.held, STARTUP_S), (listener.message, _log(tmp_path, 'simulator'))
    return int(listener.status['step'])


def _steps(data, topic):
    series = data[topic]
    if topic == '/clock':
        return series.field(lambda m: (m.clock.sec * 1_000_000_000 + m.clock.nanosec) // MS, dtype=np.int64)
    return series.header_stamps_ns() // MS


def test_the_recorder_reads_each_paced_streams_stamp_from_the_bytes_as_rclpy_reads_the_message():
    from geometry_msgs.msg import WrenchStamped
    from rclpy.serialization import deserialize_message, serialize_message
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray, MultiArrayDimension
    from trajectory_msgs.msg import MultiDOFJointTrajectory

    for message_class in (JointState, WrenchStamped, MultiDOFJointTrajectory):
        message = message_class()
        message.header.stamp.sec, message.header.stamp.nanosec = 12, 345_678_901
        message.header.frame_id = 'world'
        assert read_header_stamp_ns(serialize_message(message)) == time_ns(message.header.stamp)
    assert read_header_stamp_ns(b'\x00\x01\x00\x00') is None
    lookalike = Float64MultiArray(data=[1.0])
    lookalike.layout.dim = [MultiArrayDimension(label='effort@stamp_ns:12x', size=1, stride=1)]
    commands = [CommandCodec(7).write(5 * NS_PER_S + 3, tuple(float(i) for i in range(7))),
                CommandCodec(2, 'hold@stamp_ns:').write(42, (1.0, -2.0)), serialize_message(Float64MultiArray()),
                serialize_message(Float64MultiArray(data=[1.5])), serialize_message(lookalike)]
    for raw in commands:
        tag = CommandCodec.read_message(deserialize_message(raw, Float64MultiArray))[1]
        assert read_serialized_command_tag(raw) == tag
    assert read_serialized_command_tag(commands[0]) == ('answer', 5 * NS_PER_S + 3)
    for cut in (3, 11, 20):
        assert read_serialized_command_tag(commands[0][:cut]) is None  # cut short: no tag, not a misreading
    from sensor_msgs.msg import TimeReference

    writer = ProgressWriter('/recorder')
    for stamp, released in ((-1, False), (0, False), (2_500_000_000, True), (1_234_567_890_123, False)):
        assert read_progress(progress_message('/recorder', stamp, released)) == ('/recorder', stamp, released)
        assert read_progress(deserialize_message(writer.fill(stamp, released), TimeReference)) == (
            '/recorder', stamp, released)


def test_a_recorder_that_does_not_run_for_a_while_loses_nothing_of_a_lockstep_run(graph, ros_nodes, tmp_path):
    listener = ros_nodes.add(StatusListener(ros_nodes.context))
    listener.hold()
    duration_s, steps = 2.0, 2000
    recorder, simulator = _start_graph(graph, tmp_path, duration_s, '-p', 'simulator:pacing_timeout_s:=600.0')
    stopped_at = _wait_until_held(ros_nodes, listener, tmp_path)
    os.killpg(recorder.pid, signal.SIGSTOP)  # mid-run, the run held
    listener.release()
    # The simulator holds the step once the stopped recorder is a window behind: its status says so (WARN).
    assert ros_nodes.spin_until(lambda: 'waits for pacer(s) /recorder' in listener.message), listener.message
    held_at = int(listener.status['step'])
    os.killpg(recorder.pid, signal.SIGCONT)
    assert spin_until(ros_nodes.executor, lambda: simulator.poll() is not None, 240.0), _log(tmp_path, 'simulator')
    assert simulator.returncode == 0, _log(tmp_path, 'simulator')
    os.killpg(recorder.pid, signal.SIGINT)
    assert recorder.wait(timeout=DEADLINE_S) == 0, _log(tmp_path, 'recorder')
    data = read_bag(tmp_path / 'bag')
    recorded = {topic: np.unique(_steps(data, topic)) for topic in STEP_TOPICS}
    print(f'\nrecorder stopped at step {stopped_at}, the run held at step {held_at} until it went on; recorded '
          f'{ {topic: len(steps_) for topic, steps_ in recorded.items()} } distinct steps of {steps + 1}, '
          f"{len(data['/effort_controller/commands'])} commands; {_log(tmp_path, 'simulator').splitlines()[-1]}")
    for topic in STEP_TOPICS:
        np.testing.assert_array_equal(recorded[topic], np.arange(steps + 1), err_msg=topic)
    assert set(range(steps + 1)) <= set(np.unique(_steps(data, '/reference')).tolist())
    assert len(data['/effort_controller/commands']) >= steps
    # The controller's ~/status is published on the wall clock (5 Hz, latched: depth 1), not per step: a recorder that
    # does not run for longer than its period loses some, and says so; no step stream may lose anything.
    losses = [line for line in _log(tmp_path, 'recorder').splitlines() if 'the middleware lost' in line]
    assert all(line.split(': ')[1].startswith('/impedance_controller/status') for line in losses), losses
    assert 'waited for pacers' in _log(tmp_path, 'simulator')


def test_a_killed_recorder_holds_the_run_for_the_pacing_timeout_only(graph, ros_nodes, tmp_path):
    listener = ros_nodes.add(StatusListener(ros_nodes.context))
    recorder, simulator = _start_graph(graph, tmp_path, 2.0, '-p', 'simulator:pacing_timeout_s:=1.0')
    _wait_for_step(ros_nodes, listener, tmp_path)
    os.killpg(recorder.pid, signal.SIGKILL)
    assert spin_until(ros_nodes.executor, lambda: simulator.poll() is not None, 240.0), _log(tmp_path, 'simulator')
    log = _log(tmp_path, 'simulator')
    warnings = [line for line in log.splitlines() if 'going on without it' in line]
    print(f'\n{warnings}; {log.splitlines()[-1]}')
    assert simulator.returncode == 0 and 'finished at t = 2 s after 2000 steps' in log, log
    assert len(warnings) == 1 and 'pacer /recorder took no step for 1 s' in warnings[0], log


def test_a_recorder_that_stops_releases_the_run_at_once(graph, ros_nodes, tmp_path):
    listener = ros_nodes.add(StatusListener(ros_nodes.context))
    listener.hold()
    recorder, simulator = _start_graph(graph, tmp_path, 2.0, '-p', 'simulator:pacing_timeout_s:=600.0')
    _wait_until_held(ros_nodes, listener, tmp_path)
    # SIGINT to a recorder that records (one still importing would end with a KeyboardInterrupt: another test's case)
    assert ros_nodes.spin_until(lambda: re.search(r'recording \d+ topics', _log(tmp_path, 'recorder'))), \
        _log(tmp_path, 'recorder')
    os.killpg(recorder.pid, signal.SIGINT)
    assert recorder.wait(timeout=DEADLINE_S) == 0, _log(tmp_path, 'recorder')
    listener.release()
    stopped = time.monotonic()
    assert spin_until(ros_nodes.executor, lambda: simulator.poll() is not None, 240.0), _log(tmp_path, 'simulator')
    log = _log(tmp_path, 'simulator')
    print(f'\nthe run ended {time.monotonic() - stopped:.2f} s after the recorder; {log.splitlines()[-1]}')
    assert simulator.returncode == 0 and 'finished at t = 2 s after 2000 steps' in log, log
    assert 'going on without it' not in log  # released, not timed out (the timeout is 600 s)


def test_a_recorder_started_mid_run_is_waited_for_from_then_on_and_misses_nothing_after_its_first_step(
        graph, ros_nodes, tmp_path):
    """The run is held mid-run (the test's hold) until the new recorder subscribed to the step streams: its start-up
    (imports, discovery: seconds on a loaded machine) is not raced against the rest of the run."""
    listener = ros_nodes.add(StatusListener(ros_nodes.context))
    listener.hold()
    graph('impedance_controller', *ROS_ARGS)
    graph('trajectory', *ROS_ARGS)
    simulator = graph('simulator', *ROS_ARGS, '-p', 'simulator:duration_s:=4.0', '-p',
                      'simulator:pacing_timeout_s:=600.0')
    held_at = _wait_until_held(ros_nodes, listener, tmp_path)
    recorder = graph('recorder', *ROS_ARGS, '-p', f'output:={tmp_path / "bag"}')

    def recorder_subscribed():
        return all(any(info.node_name == 'recorder' for info in listener.get_subscriptions_info_by_topic(topic))
                   for topic in STEP_TOPICS)
    assert ros_nodes.spin_until(recorder_subscribed), _log(tmp_path, 'recorder')
    listener.release()
    assert spin_until(ros_nodes.executor, lambda: simulator.poll() is not None, 240.0), _log(tmp_path, 'simulator')
    assert simulator.returncode == 0 and 'finished at t = 4 s after 4000 steps' in _log(tmp_path, 'simulator')
    os.killpg(recorder.pid, signal.SIGINT)
    assert recorder.wait(timeout=DEADLINE_S) == 0, _log(tmp_path, 'recorder')
    data = read_bag(tmp_path / 'bag')
    for topic in STEP_TOPICS:
        recorded = np.unique(_steps(data, topic))
        assert 0 < len(recorded) and held_at <= recorded[0] and recorded[-1] == 4000, (topic, recorded[:3], held_at)
        np.testing.assert_array_equal(recorded, np.arange(recorded[0], 4001), err_msg=topic)  # no gap after its first
    print(f"\nthe recorder joined at step {int(np.unique(_steps(data, '/joint_states'))[0])}; "
          f"{_log(tmp_path, 'simulator').splitlines()[-1]}")
