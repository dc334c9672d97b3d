"""The recorder node: every message published is in the bag, and a signal mid-run leaves a complete bag.

The counts are checked with sequence numbers carried in the messages (header stamps, data[0], the clock), read back
with the independent reader (rosbags' AnyReader via fc_impedance.bags.reader). Each test uses a private rclpy
Context; the subprocess tests stop what they start (signal -> wait -> kill).
"""

import os
import random
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.setdefault('ROS_DOMAIN_ID', str(random.SystemRandom().randint(1, 101)))

import rclpy  # noqa: E402
from diagnostic_msgs.msg import DiagnosticStatus  # noqa: E402
from geometry_msgs.msg import WrenchStamped  # noqa: E402
from rclpy.experimental import EventsExecutor  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rclpy.qos import QoSProfile, ReliabilityPolicy  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_msgs.msg import Float64MultiArray  # noqa: E402
from trajectory_msgs.msg import MultiDOFJointTrajectory  # noqa: E402

from fc_impedance.bags import BagExistsError  # noqa: E402
from fc_impedance.bags.reader import read_bag  # noqa: E402
from fc_impedance.core.errors import ConfigurationError  # noqa: E402
from fc_impedance.nodes.recorder_node import STATUS_QOS, Recorder  # noqa: E402

DEADLINE_S = 60.0
RECORDER = Path(sys.executable).with_name('recorder')
#: Publishers keep a deep history so that nothing is dropped on their side either (design of the recorder's QoS).
PUBLISHER_QOS = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
NS = 1_000_000_000


def _stop(executor, *nodes) -> None:
    """Take the nodes off the executor, shut it down, then destroy them (the order the fixtures keep)."""
    for node in nodes:
        executor.remove_node(node)
    executor.shutdown()
    for node in nodes:
        node.destroy_node()


def _set_stamp(msg, k):
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(k * 1_000_000, NS)  # step k at 1 kHz


def _fill(msg, k):
    if isinstance(msg, Float64MultiArray):
        msg.data = [float(k), 0.0]
    elif isinstance(msg, Clock):
        msg.clock.sec, msg.clock.nanosec = divmod(k * 1_000_000, NS)
    elif isinstance(msg, DiagnosticStatus):
        msg.name = str(k)
    else:
        _set_stamp(msg, k)
    return msg


def _sequence(topic, data):
    """The sequence numbers carried by the recorded messages of ``topic``."""
    messages = data[topic]
    if topic == '/effort_controller/commands':
        return messages.field(lambda m: m.data[0], dtype=np.int64)
    if topic == '/clock':
        return messages.field(lambda m: (m.clock.sec * NS + m.clock.nanosec) // 1_000_000, dtype=np.int64)
    if topic == '/impedance_controller/status':
        return messages.field(lambda m: int(m.name), dtype=np.int64)
    return messages.header_stamps_ns() // 1_000_000


SPECS = [(JointState, '/joint_states'), (WrenchStamped, '/wall/wrench'),
         (Float64MultiArray, '/effort_controller/commands'), (MultiDOFJointTrajectory, '/reference'),
         (Clock, '/clock'), (DiagnosticStatus, '/impedance_controller/status')]


class Blaster:
    """Publishes ``count`` messages on each topic of ``specs`` from a 1 kHz timer, seq 0, 1, ... in each."""

    def __init__(self, node, specs, count=None):
        self.node = node
        self.publishers = [(node.create_publisher(cls, topic, PUBLISHER_QOS), cls()) for cls, topic in specs]
        self.count = count
        self.sent = 0
        self.running = False
        self.timer = node.create_timer(0.001, self._tick)

    def matched(self) -> bool:
        return all(p.get_subscription_count() > 0 for p, _ in self.publishers)

    def _tick(self):
        if not self.running or (self.count is not None and self.sent >= self.count):
            return
        for publisher, msg in self.publishers:
            publisher.publish(_fill(msg, self.sent))
        self.sent += 1


@pytest.fixture
def context():
    ctx = rclpy.Context()
    rclpy.init(args=[], context=ctx)
    yield ctx
    ctx.try_shutdown()


def _spin_until(executor, condition, timeout=DEADLINE_S):
    deadline = time.monotonic() + timeout
    while not condition() and time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.05)
    return condition()


def test_every_message_published_at_1khz_on_six_topics_is_in_the_bag(context, tmp_path):
    count = 2000
    output = tmp_path / 'bag'
    executor = EventsExecutor(context=context)
    recorder = Recorder(context=context, parameter_overrides=[Parameter('output', value=str(output))])
    source = rclpy.create_node('blaster', context=context)
    blaster = Blaster(source, SPECS, count)
    status = []
    source.create_subscription(DiagnosticStatus, '/recorder/status', status.append, STATUS_QOS)
    try:
        for node in (recorder, source):
            executor.add_node(node)
        # Matched both ways (the recorder's readers know the writers too) before seq 0 goes out.
        assert _spin_until(executor, lambda: blaster.matched() and recorder.all_matched()), 'discovery did not match'
        assert _spin_until(executor, lambda: status and status[-1].message == 'recording')
        blaster.running = True
        topics = [topic for _, topic in SPECS]
        assert _spin_until(executor, lambda: all(recorder.counts.get(t, 0) >= count for t in topics)), \
            f'recorder got {recorder.counts} of {count} each'
        assert _spin_until(executor, lambda: recorder.quiet_for(0.1))  # drained: nothing more arrives
        graph = {t: source.get_publishers_info_by_topic(t)[0].topic_type_hash for t in topics}
    finally:
        executor.remove_node(source)
        executor.remove_node(recorder)
        executor.shutdown()
        recorder.destroy_node()  # closes the bag
        source.destroy_node()
    assert recorder.lost == {}
    data = read_bag(output)
    for topic in topics:
        np.testing.assert_array_equal(_sequence(topic, data), np.arange(count), err_msg=topic)
    info = yaml.safe_load((output / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert info['version'] == 9 and info['storage_identifier'] == 'mcap'
    for entry in info['topics_with_message_count']:
        meta = entry['topic_metadata']
        assert entry['message_count'] == count
        assert meta['type_description_hash'] == str(graph[meta['name']])  # the hash the graph reports
        assert [q['reliability'] for q in meta['offered_qos_profiles']] == ['reliable']


def test_stamps_are_receive_times_on_the_node_clock_under_sim_time(context, tmp_path):
    output = tmp_path / 'bag'
    executor = EventsExecutor(context=context)
    recorder = Recorder(context=context, parameter_overrides=[
        Parameter('output', value=str(output)), Parameter('use_sim_time', value=True),
        Parameter('topics', value=['/clock', '/joint_states'])])
    source = rclpy.create_node('sim', context=context)
    clock = source.create_publisher(Clock, '/clock', PUBLISHER_QOS)
    states = source.create_publisher(JointState, '/joint_states', PUBLISHER_QOS)
    try:
        for node in (recorder, source):
            executor.add_node(node)
        assert _spin_until(executor, lambda: clock.get_subscription_count() >= 2 and states.get_subscription_count())
        sim_now = 42 * NS
        msg = Clock()
        msg.clock.sec = 42

        def sim_time_reached():
            clock.publish(msg)  # re-sent until the recorder's TimeSource (best effort, depth 1) has taken it
            executor.spin_once(timeout_sec=0.01)
            return recorder.get_clock().now().nanoseconds == sim_now

        assert _spin_until(executor, sim_time_reached)
        states.publish(JointState())
        assert _spin_until(executor, lambda: recorder.counts.get('/joint_states', 0) == 1)
    finally:
        _stop(executor, recorder, source)
    data = read_bag(output)
    assert set(data['/clock'].log_time_ns) <= {0, sim_now}  # ROS time is 0 until the first /clock is taken
    assert list(data['/joint_states'].log_time_ns) == [sim_now]


def test_an_existing_output_or_missing_parameters_are_refused(context, tmp_path):
    existing = tmp_path / 'bag'
    existing.mkdir()
    with pytest.raises(BagExistsError, match='exists already'):
        Recorder(context=context, parameter_overrides=[Parameter('output', value=str(existing))])
    assert list(existing.iterdir()) == []
    with pytest.raises(ConfigurationError, match='output'):
        Recorder(context=context)
    with pytest.raises(ConfigurationError, match='topics'):
        Recorder(context=context, parameter_overrides=[Parameter('output', value=str(tmp_path / 'b')),
                                                       Parameter('topics', value=['/joint_states', ''])])
    assert not (tmp_path / 'b').exists()


# ---- the recorder as a process, stopped by a signal ----------------------------------------------------------------
class LineCollector:
    """Collects the recorder's console output (rclpy logs to stderr) on a thread."""

    def __init__(self, stream):
        self.lines = []
        self._thread = threading.Thread(target=self._read, args=(stream,), daemon=True)
        self._thread.start()

    def _read(self, stream):
        for line in stream:
            self.lines.append(line.rstrip('\n'))

    def text(self) -> str:
        return '\n'.join(self.lines)

    def join(self, timeout=10.0):
        self._thread.join(timeout)


SIGNAL_TOPICS = ['/joint_states', '/wall/wrench', '/effort_controller/commands', '/reference']


@pytest.mark.parametrize('stop_signal', [signal.SIGINT, signal.SIGTERM], ids=['SIGINT', 'SIGTERM'])
def test_a_signal_mid_run_leaves_a_complete_bag_of_everything_received(context, tmp_path, stop_signal):
    output = tmp_path / 'bag'
    topics = '[' + ','.join(SIGNAL_TOPICS) + ']'
    process = subprocess.Popen([str(RECORDER), '--ros-args', '-p', f'output:={output}', '-p', f'topics:={topics}'],
                               stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    console = LineCollector(process.stderr)
    source = rclpy.create_node('blaster', context=context)
    executor = EventsExecutor(context=context)
    executor.add_node(source)
    blaster = Blaster(source, [spec for spec in SPECS if spec[1] in SIGNAL_TOPICS])
    try:
        def matched():  # both directions: our writers see the recorder, the recorder logged each of its readers
            text = console.text()
            return blaster.matched() and all(f'{t}: publisher matched' in text for t in SIGNAL_TOPICS)

        assert _spin_until(executor, matched), f'no match (ours: {blaster.matched()}):\n{console.text()}'
        blaster.running = True
        assert _spin_until(executor, lambda: blaster.sent >= 500)
        process.send_signal(stop_signal)  # mid-run: publishing goes on while the recorder stops
        _spin_until(executor, lambda: process.poll() is not None, timeout=30.0)
        assert process.wait(timeout=30.0) == 0, console.text()
    finally:
        if process.poll() is None:
            process.kill()
            process.wait(timeout=10)
        console.join()
        process.stderr.close()
        executor.remove_node(source)
        executor.shutdown()
        source.destroy_node()
    closing = re.search(r'closed bag .*?: (\d+) messages: (.*?); no loss reported', console.text())
    assert closing, console.text()
    logged = {topic: int(n) for topic, n in re.findall(r'(/[\w/]+)=(\d+)', closing.group(2))}
    data = read_bag(output)
    info = yaml.safe_load((output / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    in_metadata = {t['topic_metadata']['name']: t['message_count'] for t in info['topics_with_message_count']}
    assert set(logged) == set(SIGNAL_TOPICS) and in_metadata == logged
    for topic in SIGNAL_TOPICS:
        sequence = _sequence(topic, data)
        assert 0 < len(sequence) == logged[topic] <= blaster.sent
        np.testing.assert_array_equal(sequence, np.arange(len(sequence)), err_msg=topic)  # contiguous, from 0


def test_a_best_effort_publisher_is_recorded_too(context, tmp_path):
    """/clock is subscribed RELIABLE before its publisher exists; a BEST_EFFORT one is then subscribed again."""
    output = tmp_path / 'bag'
    executor = EventsExecutor(context=context)
    recorder = Recorder(context=context, parameter_overrides=[
        Parameter('output', value=str(output)), Parameter('topics', value=['/clock'])])
    source = rclpy.create_node('sim', context=context)
    clock = source.create_publisher(Clock, '/clock', QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT))
    sent = 0

    def recorded():
        nonlocal sent
        if recorder.publisher_counts().get('/clock'):
            clock.publish(_fill(Clock(), sent))
            sent += 1
        return recorder.counts.get('/clock', 0) >= 3

    try:
        for node in (recorder, source):
            executor.add_node(node)
        assert _spin_until(executor, recorded)
    finally:
        _stop(executor, recorder, source)
    info = yaml.safe_load((output / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    (entry,) = info['topics_with_message_count']
    assert entry['message_count'] >= 3
    assert [q['reliability'] for q in entry['topic_metadata']['offered_qos_profiles']] == ['best_effort']


def test_a_latched_topic_joined_late_is_recorded_from_its_kept_message_and_nothing_is_reported_lost(context,
                                                                                                   tmp_path):
    """A status topic (transient local, depth 1) published three times before the recorder exists: the recorder
    gets the one message kept, then every new one; the two it could never have are not a loss of the recording."""
    output = tmp_path / 'bag'
    executor = EventsExecutor(context=context)
    source = rclpy.create_node('status_source', context=context)
    status = source.create_publisher(DiagnosticStatus, '/impedance_controller/status', STATUS_QOS)
    for k in range(3):
        status.publish(DiagnosticStatus(message=f'before {k}'))
    recorder = Recorder(context=context, parameter_overrides=[
        Parameter('output', value=str(output)), Parameter('topics', value=['/impedance_controller/status'])])
    sent = 0

    def one_at_a_time():  # each new status once the one before it is recorded
        nonlocal sent
        recorded = recorder.counts.get('/impedance_controller/status', 0)
        if recorded > sent and sent < 3:
            status.publish(DiagnosticStatus(message=f'after {sent}'))
            sent += 1
        return recorded >= 4

    try:
        for node in (recorder, source):
            executor.add_node(node)
        assert _spin_until(executor, one_at_a_time)
        executor.spin_once(timeout_sec=0.2)  # a late loss event would come now
    finally:
        _stop(executor, recorder, source)
    assert recorder.lost == {}
    messages = read_bag(output)['/impedance_controller/status']
    assert [m.message for m in messages.messages] == ['before 2', 'after 0', 'after 1', 'after 2']


def test_duration_ends_the_recording_with_a_complete_bag(context, tmp_path):
    output = tmp_path / 'bag'
    executor = EventsExecutor(context=context)
    recorder = Recorder(context=context, parameter_overrides=[
        Parameter('output', value=str(output)), Parameter('duration_s', value=0.3),
        Parameter('topics', value=['/effort_controller/commands'])])
    source = rclpy.create_node('blaster', context=context)
    blaster = Blaster(source, [(Float64MultiArray, '/effort_controller/commands')])
    try:
        for node in (recorder, source):
            executor.add_node(node)
        assert _spin_until(executor, lambda: blaster.matched() and all(recorder.publisher_counts().values()))
        blaster.running = True
        assert _spin_until(executor, lambda: recorder.finished)
    finally:
        _stop(executor, recorder, source)
    data = read_bag(output)['/effort_controller/commands']
    assert 0 < len(data) < blaster.sent
    assert data.log_time_ns[-1] - data.log_time_ns[0] < 0.3e9
    np.testing.assert_array_equal(data.field(lambda m: m.data[0], dtype=np.int64), np.arange(len(data)))


_FAILING_RECORDER = """
import sys
from fc_impedance.nodes import recorder_node

record = recorder_node.Recorder._record


def record_then_fail(self, topic, data):
    record(self, topic, data)
    if sum(self.counts.values()) >= 100:
        raise RuntimeError('injected fault in the recorder')


recorder_node.Recorder._record = record_then_fail
recorder_node.main(sys.argv)
"""


def test_an_exception_in_the_node_still_closes_the_bag(context, tmp_path):
    output = tmp_path / 'bag'
    process = subprocess.Popen([sys.executable, '-c', _FAILING_RECORDER, '--ros-args', '-p', f'output:={output}',
                                '-p', 'topics:=[/effort_controller/commands]'],
                               stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    console = LineCollector(process.stderr)
    source = rclpy.create_node('blaster', context=context)
    executor = EventsExecutor(context=context)
    executor.add_node(source)
    blaster = Blaster(source, [(Float64MultiArray, '/effort_controller/commands')])
    try:
        assert _spin_until(executor, lambda: blaster.matched() and 'publisher matched' in console.text()), \
            console.text()
        blaster.running = True
        assert _spin_until(executor, lambda: process.poll() is not None, timeout=30.0), console.text()
    finally:
        if process.poll() is None:
            process.kill()
        process.wait(timeout=10)
        console.join()
        process.stderr.close()
        executor.remove_node(source)
        executor.shutdown()
        source.destroy_node()
    assert process.returncode != 0 and 'injected fault in the recorder' in console.text()
    assert 'closed bag' in console.text()
    sequence = read_bag(output)['/effort_controller/commands'].field(lambda m: m.data[0], dtype=np.int64)
    np.testing.assert_array_equal(sequence, np.arange(100))


def test_a_topic_outside_the_contract_is_subscribed_when_the_graph_shows_it(context, tmp_path):
    from std_msgs.msg import String

    output = tmp_path / 'bag'
    executor = EventsExecutor(context=context)
    recorder = Recorder(context=context, parameter_overrides=[
        Parameter('output', value=str(output)), Parameter('topics', value=['/chatter', '/joint_states'])])
    source = rclpy.create_node('talker', context=context)
    chatter = source.create_publisher(String, '/chatter', PUBLISHER_QOS)
    try:
        for node in (recorder, source):
            executor.add_node(node)
        assert not recorder.all_matched()
        assert _spin_until(executor, lambda: 'chatter' in str(recorder.publisher_counts()) and
                           recorder.publisher_counts()['/chatter'] > 0)
        for k in range(5):
            chatter.publish(String(data=f'hello {k}'))
        assert _spin_until(executor, lambda: recorder.counts.get('/chatter', 0) == 5)
    finally:
        _stop(executor, recorder, source)
    data = read_bag(output)
    assert [m.data for m in data['/chatter'].messages] == [f'hello {k}' for k in range(5)]
    assert data['/chatter'].msgtype == 'std_msgs/msg/String' and len(data['/joint_states']) == 0
