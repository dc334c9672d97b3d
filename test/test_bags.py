"""Bags without a ROS graph: the Jazzy format details, reading back independently, TimeSeries, kill -9 recovery.

Messages are serialized with rclpy (the CDR the graph sends); bags are read back with rosbags' AnyReader (through
fc_impedance.bags.reader) and, independently of rosbags altogether, with the mcap library's reader.
"""

import json
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml
from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
from geometry_msgs.msg import Transform, WrenchStamped
from mcap.reader import make_reader
from rclpy.duration import Infinite
from rclpy.qos import DurabilityPolicy, LivelinessPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import serialize_message
from rosbags.typesys import Stores, get_typestore
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from trajectory_msgs.msg import MultiDOFJointTrajectory, MultiDOFJointTrajectoryPoint

from fc_impedance.bags import BagError, BagExistsError
from fc_impedance.bags.reader import answering_commands, bag_summary, read_bag, timeseries_from_bag
from fc_impedance.bags.recover import main as recover_main
from fc_impedance.bags.recover import recover
from fc_impedance.bags.writer import (
    BagWriter,
    interface_share_dirs,
    message_definition,
    qos_from_profile,
    qos_from_yaml,
    type_hash,
)
from fc_impedance.core.arm import TwoLinkArm

CONTRACT_TYPES = ['sensor_msgs/msg/JointState', 'geometry_msgs/msg/WrenchStamped', 'std_msgs/msg/Float64MultiArray',
                  'trajectory_msgs/msg/MultiDOFJointTrajectory', 'rosgraph_msgs/msg/Clock',
                  'diagnostic_msgs/msg/DiagnosticStatus']


def _stamped(msg, ns):
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(int(ns), 1_000_000_000)
    return msg


# Keep the last array of a test message non-empty: rclpy's serialize_message pads an empty trailing float64 sequence
# to 8 bytes, which rosbags' strict CDR reader rejects (payloads on the wire, what the recorder stores, are not padded).
def _joint_state(ns, q, dq, names=('joint1', 'joint2')):
    return _stamped(JointState(name=list(names), position=list(q), velocity=list(dq), effort=[0.0, 0.0]), ns)


def _command(values):
    return Float64MultiArray(data=list(values))


def _reference(ns, x, y):
    msg = MultiDOFJointTrajectory(joint_names=['end_effector'])
    point = MultiDOFJointTrajectoryPoint()
    point.transforms = [_transform(x, y)]
    msg.points = [point]
    return _stamped(msg, ns)


def _transform(x, y):
    transform = Transform()
    transform.translation.x, transform.translation.y = float(x), float(y)
    return transform


def _wrench(ns, fx, fy=0.0):
    msg = WrenchStamped()
    msg.header.frame_id = 'world'
    msg.wrench.force.x, msg.wrench.force.y = float(fx), float(fy)
    return _stamped(msg, ns)


# ---- format ---------------------------------------------------------------------------------------------------------
@pytest.mark.parametrize('msgtype', CONTRACT_TYPES)
def test_message_definition_is_the_installed_msg_text_with_the_graphs_type_hash(msgtype):
    package, _, name = msgtype.split('/')
    share = next(d for d in interface_share_dirs() if (d / package / 'msg' / f'{name}.msg').is_file())
    definition = message_definition(msgtype)
    # Jazzy's rosbag2 stores the .msg file as installed (comments included), then each dependency after a delimiter.
    assert definition.startswith((share / package / 'msg' / f'{name}.msg').read_text())
    for block in definition.split('=' * 80 + '\n')[1:]:
        assert block.startswith('MSG: ') and block.split('\n', 1)[0].count('/') == 1
    # The hash of that text equals the one rosidl generated for the installed interface (what the graph reports),
    # and rosbags' own Jazzy type store agrees.
    generated = json.loads((share / package / 'msg' / f'{name}.json').read_text())['type_hashes'][0]['hash_string']
    assert type_hash(msgtype, definition) == generated == get_typestore(Stores.ROS2_JAZZY).hash_rihs01(msgtype)


def test_qos_profiles_round_trip_through_metadata_text():
    # As the graph reports a publisher's QoS (get_publishers_info_by_topic): unset durations are infinite.
    profile = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL,
                         deadline=Infinite, lifespan=Infinite, liveliness=LivelinessPolicy.AUTOMATIC,
                         liveliness_lease_duration=Infinite)
    qos = qos_from_profile(profile)
    assert qos.reliability.name == 'RELIABLE' and qos.durability.name == 'TRANSIENT_LOCAL' and qos.depth == 10
    assert qos.deadline == (9223372036, 854775807)  # rmw's infinite duration, as Jazzy writes it
    text = yaml.safe_dump([{'history': 'keep_last', 'depth': 10, 'reliability': 'reliable',
                            'durability': 'transient_local', 'deadline': {'sec': 9223372036, 'nsec': 854775807},
                            'lifespan': {'sec': 9223372036, 'nsec': 854775807}, 'liveliness': 'automatic',
                            'liveliness_lease_duration': {'sec': 9223372036, 'nsec': 854775807},
                            'avoid_ros_namespace_conventions': False}])
    assert qos_from_yaml(text) == [qos]
    with pytest.raises(BagError, match='offered_qos_profiles'):
        qos_from_yaml('- {history: keep_last}')


def _write_bag(path, n=50):
    qos = [qos_from_profile(QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE))]
    with BagWriter(path) as writer:
        joints = writer.add_connection('/joint_states', 'sensor_msgs/msg/JointState', offered_qos=qos)
        commands = writer.add_connection('/effort_controller/commands', 'std_msgs/msg/Float64MultiArray')
        for k in range(n):
            writer.write(joints, 1_000 + 10 * k, serialize_message(_joint_state(k * 1_000_000, [k, -k], [0, 1])))
            writer.write(commands, 1_005 + 10 * k, serialize_message(_command([float(k), 0.5])))
    return writer


def test_bag_layout_metadata_and_mcap_as_jazzy_writes_them(tmp_path):
    path = tmp_path / 'run1'
    writer = _write_bag(path)
    assert sorted(p.name for p in path.iterdir()) == ['metadata.yaml', 'run1.mcap']
    info = yaml.safe_load((path / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert info['version'] == 9 and info['storage_identifier'] == 'mcap' and info['message_count'] == 100
    assert info['relative_file_paths'] == ['run1.mcap']
    topics = {t['topic_metadata']['name']: t for t in info['topics_with_message_count']}
    joints = topics['/joint_states']
    assert joints['message_count'] == 50 and joints['topic_metadata']['serialization_format'] == 'cdr'
    assert joints['topic_metadata']['type_description_hash'] == type_hash(
        'sensor_msgs/msg/JointState', message_definition('sensor_msgs/msg/JointState'))
    assert joints['topic_metadata']['offered_qos_profiles'][0]['reliability'] == 'reliable'  # v9: a YAML list
    assert writer.counts == {'/joint_states': 50, '/effort_controller/commands': 50}
    # The mcap library (no rosbags code) reads the summary, schemas and messages.
    with (path / 'run1.mcap').open('rb') as stream:
        reader = make_reader(stream)
        summary = reader.get_summary()
        schemas = {s.name: s for s in summary.schemas.values()}
        assert schemas['sensor_msgs/msg/JointState'].encoding == 'ros2msg'
        assert schemas['sensor_msgs/msg/JointState'].data.decode() == message_definition('sensor_msgs/msg/JointState')
        assert {c.topic: c.message_encoding for c in summary.channels.values()} == {
            '/joint_states': 'cdr', '/effort_controller/commands': 'cdr'}
        assert sum(summary.statistics.channel_message_counts.values()) == 100
        log_times = [message.log_time for _, _, message in reader.iter_messages(log_time_order=False)]
    assert log_times == sorted(1_000 + 10 * k + d for k in range(50) for d in (0, 5))


def test_reader_returns_messages_in_receive_order(tmp_path):
    _write_bag(tmp_path / 'bag')
    data = read_bag(tmp_path / 'bag')
    joints, commands = data['/joint_states'], data['/effort_controller/commands']
    np.testing.assert_array_equal(joints.order, np.arange(0, 100, 2))
    np.testing.assert_array_equal(commands.order, np.arange(1, 100, 2))
    np.testing.assert_array_equal(joints.header_stamps_ns(), np.arange(50) * 1_000_000)
    np.testing.assert_array_equal(commands.field(lambda m: m.data[0]), np.arange(50))
    np.testing.assert_array_equal(joints.log_time_ns, 1_000 + 10 * np.arange(50))
    assert bag_summary(tmp_path / 'bag')['topics']['/joint_states'] == {'type': 'sensor_msgs/msg/JointState',
                                                                      'count': 50}


def test_an_existing_output_is_never_overwritten(tmp_path):
    path = tmp_path / 'bag'
    path.mkdir()
    (path / 'keep.txt').write_text('mine')
    with pytest.raises(BagExistsError, match='exists already'):
        BagWriter(path).open()
    assert sorted(p.name for p in path.iterdir()) == ['keep.txt']
    with pytest.raises(BagError, match='parent directory'):
        BagWriter(tmp_path / 'missing' / 'bag').open()
    with pytest.raises(BagError, match='storage'):
        BagWriter(tmp_path / 'other', storage='rosbag1')


def test_close_is_idempotent_and_an_exception_still_leaves_a_complete_bag(tmp_path):
    path = tmp_path / 'bag'
    with pytest.raises(RuntimeError, match='boom'):
        with BagWriter(path) as writer:
            connection = writer.add_connection('/effort_controller/commands', 'std_msgs/msg/Float64MultiArray')
            for k in range(10):
                writer.write(connection, k, serialize_message(_command([k, 0.0])))
            raise RuntimeError('boom')
    writer.close()
    assert bag_summary(path)['message_count'] == 10
    with pytest.raises(BagError, match='not open'):
        writer.write(connection, 11, b'')


def test_reader_errors_say_what_is_wrong(tmp_path):
    with pytest.raises(BagError, match='no bag at'):
        read_bag(tmp_path / 'nothing')
    _write_bag(tmp_path / 'bag', n=3)
    with pytest.raises(BagError, match='has no topic /wall/wrench'):
        read_bag(tmp_path / 'bag', ['/joint_states', '/wall/wrench'])
    with pytest.raises(BagError, match='expected geometry_msgs/msg/WrenchStamped'):
        read_bag(tmp_path / 'bag', ['/joint_states'], {'/joint_states': 'geometry_msgs/msg/WrenchStamped'})
    with pytest.raises(BagError, match='has no topic /wall/wrench'):
        timeseries_from_bag(tmp_path / 'bag')
    (tmp_path / 'bag' / 'metadata.yaml').unlink()
    with pytest.raises(BagError, match='recover'):
        read_bag(tmp_path / 'bag')
    (tmp_path / 'junk').mkdir()
    (tmp_path / 'junk' / 'metadata.yaml').write_text('not: a bag\n')
    with pytest.raises(BagError, match='cannot read bag'):
        read_bag(tmp_path / 'junk')


# ---- TimeSeries -----------------------------------------------------------------------------------------------------
def test_timeseries_rows_follow_joint_state_stamps_and_the_answering_command(tmp_path):
    """A lockstep run as the recorder receives it: the state of step k (its effort: the torque applied over the step
    before), its wrench and reference, then the controller's command. Step 0's state is re-sent once (start-up
    handshake), the joint order is swapped in one message, and command 7 reaches the recorder only after state 8."""
    arm = TwoLinkArm()
    steps = 20
    period = 1_000_000
    q = np.column_stack([np.linspace(0.0, 0.2, steps), np.linspace(1.5, 1.3, steps)])
    command = np.column_stack([100.0 + np.arange(steps), -100.0 - np.arange(steps)])
    path = tmp_path / 'run'
    with BagWriter(path) as writer:
        c = {topic: writer.add_connection(topic, msgtype) for topic, msgtype in [
            ('/joint_states', 'sensor_msgs/msg/JointState'), ('/wall/wrench', 'geometry_msgs/msg/WrenchStamped'),
            ('/reference', 'trajectory_msgs/msg/MultiDOFJointTrajectory'),
            ('/effort_controller/commands', 'std_msgs/msg/Float64MultiArray'),
            ('/impedance_controller/status', 'diagnostic_msgs/msg/DiagnosticStatus')]}
        log = iter(range(10_000))

        def put(topic, msg):
            writer.write(c[topic], next(log), serialize_message(msg))

        status = DiagnosticStatus(name='impedance_controller', values=[KeyValue(key='mode', value='hogan')])
        put('/impedance_controller/status', status)
        late = None
        for k in range(steps):
            applied = command[k - 1] if k else np.zeros(2)
            state = _joint_state(k * period, q[k], [k, -k])
            state.effort = list(applied)
            if k == 5:
                state.name, state.position, state.velocity = ['joint2', 'joint1'], [q[k][1], q[k][0]], [-k, k]
                state.effort = list(applied[::-1])
            put('/joint_states', state)
            if late is not None:
                put('/effort_controller/commands', late)
                late = None
            if k == 0:
                put('/joint_states', state)  # re-sent before the answer came
            if k % 2 == 0:  # the reference publishes every other step: held in between
                put('/reference', _reference(k * period, 0.8 + k, 1.0))
            put('/wall/wrench', _wrench(k * period, 10.0 * k))
            if k == 7:
                late = _command(command[k])
            elif k < steps - 1:  # the last state is not answered within the recording
                put('/effort_controller/commands', _command(command[k]))
    series = timeseries_from_bag(path, model=arm, wall_position_x=0.95)
    rows = steps - 1
    assert series.name == 'run' and series.mode == 'hogan' and series.wall_position_x == 0.95
    np.testing.assert_allclose(series.t, np.arange(rows) * 1e-3)
    np.testing.assert_allclose(series.q, q[:rows])
    np.testing.assert_allclose(series.dq[:, 0], np.arange(rows))
    np.testing.assert_allclose(series.torque, command[:rows])
    np.testing.assert_allclose(series.wrench, np.column_stack([10.0 * np.arange(rows), np.zeros(rows)]))
    np.testing.assert_allclose(series.x_d[:, 0], 0.8 + (np.arange(rows) // 2) * 2)
    np.testing.assert_allclose(series.x, [arm.forward_kinematics(qk) for qk in q[:rows]])
    assert series.h_hat is None and series.weights is None
    from_effort = timeseries_from_bag(path, mode='force_cancel', name='x', torque_source='effort')
    assert from_effort.mode == 'force_cancel'
    np.testing.assert_allclose(from_effort.torque, command[:rows])
    with pytest.raises(BagError, match='torque_source'):
        timeseries_from_bag(path, torque_source='guess')


def test_answering_commands_in_lockstep_after_a_late_match_and_free_running():
    # Receive positions: states at 0, 10, 20, ...; a command 5 after its state, the one of state 3 after state 4.
    states = np.arange(8) * 10
    commands = np.array([5, 15, 25, 42, 45, 55, 65, 75])
    np.testing.assert_array_equal(answering_commands(states, commands), np.arange(8))
    # A busy recorder took commands 3..6 only after state 6 (its pacing window allows it): still one per state.
    late = np.array([5, 15, 25, 62, 63, 64, 65, 75])
    np.testing.assert_array_equal(answering_commands(states, late), np.arange(8))
    np.testing.assert_array_equal(answering_commands(states, late[:-1]), [0, 1, 2, 3, 4, 5, 6, -1])  # last: none
    # The recorder matched the command stream late: states 0..2 have no answer, state 3 the first command.
    np.testing.assert_array_equal(answering_commands(states, commands[3:]), [-1, -1, -1, 0, 1, 2, 3, 4])
    # Free-running: states 2 and 5 got no command; the simulator held the previous one.
    commands = np.array([5, 15, 35, 45, 65, 75])
    np.testing.assert_array_equal(answering_commands(states, commands), [0, 1, 1, 2, 3, 3, 4, 5])
    assert list(answering_commands(states, np.array([], dtype=np.int64))) == [-1] * 8


# ---- kill -9 and recovery -------------------------------------------------------------------------------------------
_KILLED_WRITER = """
import sys
from rclpy.serialization import serialize_message
from std_msgs.msg import Float64MultiArray
from fc_impedance.bags.writer import BagWriter
writer = BagWriter(sys.argv[1]).open()
connection = writer.add_connection('/effort_controller/commands', 'std_msgs/msg/Float64MultiArray')
message = Float64MultiArray()
k = 0
while True:
    message.data = [float(k), 0.5]
    writer.write(connection, 1_000_000 * k, serialize_message(message))
    k += 1
    if k % 1000 == 0:
        print(k, flush=True)
"""


def test_a_bag_cut_off_by_kill_9_loses_at_most_its_last_chunk_and_is_recovered(tmp_path):
    path = tmp_path / 'killed'
    written_before_kill = 40_000
    process = subprocess.Popen([sys.executable, '-c', _KILLED_WRITER, str(path)], stdout=subprocess.PIPE, text=True)
    try:
        for line in process.stdout:
            if int(line) >= written_before_kill:
                break
        process.send_signal(signal.SIGKILL)
    finally:
        process.kill()
        process.wait(timeout=30)
        process.stdout.close()
    assert not (path / 'metadata.yaml').exists()
    with pytest.raises(BagError, match='python -m fc_impedance.bags.recover'):
        read_bag(path)

    report = recover(path)
    assert report.output == tmp_path / 'killed-recovered'
    record_size = 31 + len(serialize_message(_command([1.0, 0.5])))  # MCAP message record around the CDR bytes
    per_chunk = 2**20 // record_size + 1
    data = read_bag(report.output)['/effort_controller/commands']
    sequence = data.field(lambda m: m.data[0])
    assert written_before_kill - per_chunk <= len(sequence) == report.message_count
    np.testing.assert_array_equal(sequence, np.arange(len(sequence)))  # nothing inside is lost or damaged
    np.testing.assert_array_equal(data.log_time_ns, 1_000_000 * np.arange(len(sequence)))
    info = yaml.safe_load((report.output / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert info['version'] == 9 and info['message_count'] == len(sequence)
    assert 'without summary' in report.summary()

    assert recover_main([str(path)]) == 2  # the recovered bag exists now: never overwritten
    assert recover_main([str(path), '--out', str(tmp_path / 'again')]) == 0
    assert bag_summary(tmp_path / 'again')['message_count'] == len(sequence)


def test_recover_refuses_what_is_not_an_mcap_bag(tmp_path, capsys):
    (tmp_path / 'empty').mkdir()
    assert recover_main([str(tmp_path / 'empty')]) == 2
    (tmp_path / 'fake').mkdir()
    (tmp_path / 'fake' / 'fake.mcap').write_bytes(b'not an mcap file')
    assert recover_main([str(tmp_path / 'fake')]) == 2
    errors = capsys.readouterr().err.strip().splitlines()
    assert len(errors) == 2 and all(e.startswith('recover: error: ') for e in errors)
    assert not (tmp_path / 'fake-recovered').exists()


def test_recovering_an_intact_bag_copies_it(tmp_path):
    _write_bag(tmp_path / 'bag', n=20)
    report = recover(tmp_path / 'bag', tmp_path / 'copy')
    assert report.counts == {'/joint_states': 20, '/effort_controller/commands': 20}
    assert 'complete' in report.summary()
    original, copy = read_bag(tmp_path / 'bag'), read_bag(tmp_path / 'copy')
    for topic in original:
        np.testing.assert_array_equal(original[topic].log_time_ns, copy[topic].log_time_ns)
        np.testing.assert_array_equal(original[topic].order, copy[topic].order)
    info = yaml.safe_load(Path(tmp_path / 'copy' / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    qos = {t['topic_metadata']['name']: t['topic_metadata']['offered_qos_profiles']
           for t in info['topics_with_message_count']}
    assert qos['/joint_states'][0]['depth'] == 10 and qos['/effort_controller/commands'] == []
