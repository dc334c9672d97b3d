"""The wrench, reference, command and clock codecs against rclpy's own serialization.

As for JointState (test_wire.py): every reading from bytes equals, bit for bit, what the test reads from rclpy's
``deserialize_message`` of the same bytes (random messages, big endian, other padding, truncated and corrupted
bytes), every write is the CDR of the message it stands for, and messages from a plain subscription read the same.
"""

import random
import re
import struct

import pytest
from cdr_oracle import canon, encode, outcome, random_doubles, random_frame, random_stamp
from geometry_msgs.msg import Transform, Twist, WrenchStamped
from rclpy.serialization import deserialize_message, serialize_message
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Float64MultiArray, MultiArrayDimension
from trajectory_msgs.msg import MultiDOFJointTrajectory, MultiDOFJointTrajectoryPoint

from fc_impedance.core.errors import ConfigurationError
from fc_impedance.nodes.wire import (
    HOLD_STAMP_LABEL,
    REFERENCE_JOINT,
    ClockCodec,
    CommandCodec,
    ReferenceCodec,
    UnwritableError,
    WrenchCodec,
    message_codecs,
)

SEED = 16061606
TAG = re.compile(r'(effort|hold)@stamp_ns:([0-9]{19})')


def stamp(msg_stamp):
    return msg_stamp.sec * 10 ** 9 + msg_stamp.nanosec


def vector(v, axes='xyz'):
    return tuple(getattr(v, axis) for axis in axes)


# ---- what each reading must be, from rclpy's message --------------------------------------------------------------
def expected_wrench(msg):
    return canon((stamp(msg.header.stamp), msg.header.frame_id, vector(msg.wrench.force) + vector(msg.wrench.torque)))


def expected_reference(msg):
    points = msg.points
    if len(points) != 1 or (len(points[0].transforms), len(points[0].velocities), len(points[0].accelerations)) != (
            1, 1, 1):
        return ('refused', 'shape')
    point = points[0]
    transform = point.transforms[0]
    return canon((stamp(msg.header.stamp), msg.header.frame_id, vector(transform.translation),
                  vector(transform.rotation, 'xyzw'), vector(point.velocities[0].linear),
                  vector(point.accelerations[0].linear)))


def expected_command(msg):
    tag = None
    if msg.layout.dim:
        match = TAG.fullmatch(msg.layout.dim[0].label)
        tag = (('answer' if match[1] == 'effort' else 'hold'), int(match[2])) if match else None
    return canon((tuple(msg.data), tag))


def expected_clock(msg):
    return stamp(msg.clock)


def expected_from(raw, message_class, expected, capfd=None):
    """The reading of rclpy's message of ``raw``, or ('refused', 'unreadable') if rclpy cannot read it, or says (on
    stderr) that a sequence count exceeds the bytes left: rclpy then leaves that sequence empty and carries on
    from the wrong offset (Jazzy's rosidl_typesupport_fastrtps_c drops a nested message's failure), a misreading
    the codecs refuse."""
    try:
        msg = deserialize_message(raw, message_class)
    except Exception:  # noqa: BLE001 - whatever rclpy raises for bytes it cannot read
        return ('refused', 'unreadable')
    if capfd is not None and 'sequence size exceeds remaining buffer' in capfd.readouterr().err:
        return ('refused', 'unreadable')
    return expected(msg)


# ---- random messages ------------------------------------------------------------------------------------------------
def set_stamp(header_stamp, rng):
    header_stamp.sec, header_stamp.nanosec = random_stamp(rng)


def random_wrench(rng):
    msg = WrenchStamped()
    set_stamp(msg.header.stamp, rng)
    msg.header.frame_id = random_frame(rng)
    for target, values in ((msg.wrench.force, random_doubles(rng, 3)), (msg.wrench.torque, random_doubles(rng, 3))):
        target.x, target.y, target.z = values
    return msg


def random_twist(rng):
    twist = Twist()
    twist.linear.x, twist.linear.y, twist.linear.z = random_doubles(rng, 3)
    twist.angular.x, twist.angular.y, twist.angular.z = random_doubles(rng, 3)
    return twist


def random_reference(rng):
    shape = [(1, 1, 1)] if rng.random() < 0.7 else [tuple(rng.randint(0, 2) for _ in range(3))
                                                   for _ in range(rng.randint(0, 2))]
    points = []
    for transforms, velocities, accelerations in shape:
        point = MultiDOFJointTrajectoryPoint(velocities=[random_twist(rng) for _ in range(velocities)],
                                             accelerations=[random_twist(rng) for _ in range(accelerations)])
        for _ in range(transforms):
            transform = Transform()
            transform.translation.x, transform.translation.y, transform.translation.z = random_doubles(rng, 3)
            rotation = transform.rotation
            rotation.x, rotation.y, rotation.z, rotation.w = random_doubles(rng, 4)
            point.transforms.append(transform)
        point.time_from_start.sec, point.time_from_start.nanosec = random_stamp(rng)
        points.append(point)
    msg = MultiDOFJointTrajectory(joint_names=rng.choice([[REFERENCE_JOINT], [], ['tool', 'é']]), points=points)
    set_stamp(msg.header.stamp, rng)
    msg.header.frame_id = random_frame(rng)
    return msg


def random_label(rng):
    digits = f'{rng.randint(0, 10 ** 19 - 1):019d}'
    return rng.choice([f'effort@stamp_ns:{digits}', f'hold@stamp_ns:{digits}', 'effort@stamp_ns:12', '', 'x' * 30,
                       f'effort@stamp_ns:{digits}x', f'other@stamp_ns:{digits}', 'effort@stamp_ns:' + '١' * 19])


def random_command(rng):
    data = random_doubles(rng, rng.randint(0, 12))
    dims = [MultiArrayDimension(label=random_label(rng), size=rng.randint(0, 2 ** 32 - 1),
                                stride=rng.randint(0, 2 ** 32 - 1)) for _ in range(rng.choice([0, 1, 1, 1, 2, 3]))]
    msg = Float64MultiArray(data=data)
    msg.layout.dim = dims
    msg.layout.data_offset = rng.choice([0, rng.randint(0, 2 ** 32 - 1)])
    return msg


def random_clock(rng):
    msg = Clock()
    set_stamp(msg.clock, rng)
    return msg


CASES = {  # name: (codec factory, message class, random message, expected reading)
    'wrench': (lambda: WrenchCodec('base'), WrenchStamped, random_wrench, expected_wrench),
    'reference': (lambda: ReferenceCodec('world'), MultiDOFJointTrajectory, random_reference, expected_reference),
    'command': (lambda: CommandCodec(7), Float64MultiArray, random_command, expected_command),
    'clock': (ClockCodec, Clock, random_clock, expected_clock),
}


@pytest.mark.parametrize('name', CASES)
def test_random_messages_read_as_rclpy_reads_them(name):
    make_codec, message_class, random_message, expected = CASES[name]
    rng = random.Random(f'{SEED}{name}')
    codec = make_codec()  # one codec for all: layouts come, go and come back
    for _ in range(400):
        msg = random_message(rng)
        raw = serialize_message(msg)
        want = expected(deserialize_message(raw, message_class))
        assert outcome(codec.read, raw) == want, msg
        assert outcome(codec.read, raw) == want
        assert outcome(codec.read_message, deserialize_message(raw, message_class)) == want
        for other in (encode(msg, little=False), encode(msg, pad=b'\xcd'), raw + b'\0' * 5):
            assert expected_from(other, message_class, expected) == want  # (the oracle's bytes are msg's)
            assert outcome(codec.read, other) == want


@pytest.mark.parametrize('name', CASES)
def test_truncated_and_corrupted_bytes_read_as_rclpy_reads_them_or_are_refused(name, capfd):
    make_codec, message_class, random_message, expected = CASES[name]
    rng = random.Random(f'{SEED}{name}corrupt')
    codec = make_codec()
    kinds = set()
    for _ in range(30):
        raw = encode(random_message(rng))
        outcome(codec.read, raw)
        for end in range(len(raw)):
            assert outcome(codec.read, raw[:end]) == ('refused', 'unreadable')
    for _ in range(800):
        raw = bytearray(serialize_message(random_message(rng)))
        if rng.random() < 0.5:
            outcome(codec.read, bytes(raw))
        for _ in range(rng.randint(1, 3)):
            raw[rng.randrange(len(raw))] = rng.choice([0, 1, 0xFF, 0x80, rng.randrange(256)])
        raw = bytes(raw)
        capfd.readouterr()
        want = expected_from(raw, message_class, expected, capfd)
        assert outcome(codec.read, raw) == want
        kinds.add(want[1] if isinstance(want, tuple) and want[0] == 'refused' else 'read')
    assert {'read', 'unreadable'} <= kinds


def test_a_stream_of_tagged_commands_is_walked_once(monkeypatch):
    """The label carries the stamp: its bytes are values, not layout (only its length is)."""
    walks = []
    real_walk = message_codecs.walk
    monkeypatch.setattr(message_codecs, 'walk', lambda schema, raw: walks.append(1) or real_walk(schema, raw))
    writer, reader = CommandCodec(3), CommandCodec(3)
    for ns in range(0, 10 ** 12, 10 ** 9 + 7):
        assert reader.read(writer.write(ns, (1.0, -0.0, ns * 1e-9))) == ((1.0, -0.0, ns * 1e-9), ('answer', ns))
    assert len(walks) == 1


def test_a_label_read_up_to_its_nul_as_rclpy_does():
    """'effort@stamp_ns:<19 digits>' followed by NUL and more bytes is a tag for rclpy (it cuts at the NUL)."""
    msg = Float64MultiArray(data=[1.0])
    msg.layout.dim = [MultiArrayDimension(label='effort@stamp_ns:0000000000000000042', size=1, stride=1)]
    raw = bytearray(serialize_message(msg))
    label_at = raw.index(b'effort')
    length = struct.unpack_from('<I', raw, label_at - 4)[0]
    raw[label_at - 4:label_at + length] = struct.pack('<I', length) + raw[label_at:label_at + length - 4] + b'\0ab\0'
    raw = bytes(raw)  # same length: the last 4 label bytes are now NUL, 'a', 'b', NUL
    cut = deserialize_message(raw, Float64MultiArray).layout.dim[0].label
    want = expected_from(raw, Float64MultiArray, expected_command)
    assert outcome(CommandCodec(1).read, raw) == want and (want[1] is None) == (TAG.fullmatch(cut) is None)


def test_writes_are_the_messages_they_stand_for():
    rng = random.Random(SEED)
    for _ in range(200):
        sec, nanosec = random_stamp(rng)
        nanosec %= 10 ** 9
        ns = sec * 10 ** 9 + nanosec
        frame = random_frame(rng)
        force, torque = random_doubles(rng, 3), random_doubles(rng, 3)
        msg = WrenchStamped()
        msg.header.stamp.sec, msg.header.stamp.nanosec, msg.header.frame_id = sec, nanosec, frame
        msg.wrench.force.x, msg.wrench.force.y, msg.wrench.force.z = force
        msg.wrench.torque.x, msg.wrench.torque.y, msg.wrench.torque.z = torque
        assert WrenchCodec(frame).write(ns, force, torque) == encode(msg)

        position, quaternion, velocity, acceleration = (random_doubles(rng, n) for n in (3, 4, 3, 3))
        point = MultiDOFJointTrajectoryPoint(transforms=[Transform()], velocities=[Twist()], accelerations=[Twist()])
        translation, rotation = point.transforms[0].translation, point.transforms[0].rotation
        translation.x, translation.y, translation.z = position
        rotation.x, rotation.y, rotation.z, rotation.w = quaternion
        point.velocities[0].linear.x, point.velocities[0].linear.y, point.velocities[0].linear.z = velocity
        linear = point.accelerations[0].linear
        linear.x, linear.y, linear.z = acceleration
        msg = MultiDOFJointTrajectory(joint_names=[REFERENCE_JOINT], points=[point])
        msg.header.stamp.sec, msg.header.stamp.nanosec, msg.header.frame_id = sec, nanosec, frame
        assert ReferenceCodec(frame).write(ns, position, quaternion, velocity, acceleration) == encode(msg)

        joints = rng.randint(1, 12)
        efforts = random_doubles(rng, joints)
        tag_ns = abs(ns)
        for label, codec in (('effort@stamp_ns:', CommandCodec(joints)),
                             (HOLD_STAMP_LABEL, CommandCodec(joints, HOLD_STAMP_LABEL))):
            msg = Float64MultiArray(data=efforts)
            msg.layout.dim = [MultiArrayDimension(label=f'{label}{tag_ns:019d}', size=joints, stride=joints)]
            assert codec.write(tag_ns, efforts) == encode(msg)

        msg = Clock()
        msg.clock.sec, msg.clock.nanosec = sec, nanosec
        assert ClockCodec().write(ns) == encode(msg)


@pytest.mark.parametrize('write', [
    lambda: WrenchCodec().write(0, (1.0, 2.0)), lambda: WrenchCodec().write(0, (1.0, 2.0, 3.0), (1.0,)),
    lambda: WrenchCodec().write(2 ** 31 * 10 ** 9, (1.0, 2.0, 3.0)),
    lambda: ReferenceCodec().write(0, (0.0,) * 3, (0.0,) * 3, (0.0,) * 3, (0.0,) * 3),
    lambda: ReferenceCodec().write(0, (0.0,) * 3, (0.0,) * 4, (0.0,) * 3, ('a', 0.0, 0.0)),
    lambda: CommandCodec(2).write(0, (1.0,)), lambda: CommandCodec(2).write(-1, (1.0, 2.0)),
    lambda: CommandCodec(2).write(10 ** 19, (1.0, 2.0)), lambda: CommandCodec(2).write(None, (1.0, 2.0)),
    lambda: ClockCodec().write(-2 ** 31 * 10 ** 9 - 1), lambda: ClockCodec().write(0.5)])
def test_unwritable_values_are_refused(write):
    with pytest.raises(UnwritableError):
        write()


@pytest.mark.parametrize('make', [lambda: CommandCodec(0), lambda: CommandCodec(True), lambda: CommandCodec(2.0),
                                  lambda: CommandCodec(2, 'effort:'), lambda: CommandCodec(2, None),
                                  lambda: WrenchCodec('a\0b'),
                                  lambda: ReferenceCodec(None)])
def test_codecs_that_cannot_be_made_say_why(make):
    with pytest.raises(ConfigurationError):
        make()


def test_a_reference_reads_its_linear_parts_only_and_refuses_other_shapes():
    codec = ReferenceCodec('world')
    rng = random.Random(SEED + 1)
    msg = random_reference(rng)
    while len(msg.points) != 1 or len(msg.points[0].transforms) != 1:
        msg = random_reference(rng)
    msg.points[0].velocities = [random_twist(rng)]
    msg.points[0].accelerations = [random_twist(rng)]
    got = codec.read(serialize_message(msg))
    assert canon(got[4]) == canon(vector(msg.points[0].velocities[0].linear))
    for shape in ([], [(1, 1, 1), (1, 1, 1)], [(2, 1, 1)], [(1, 0, 1)], [(1, 1, 0)]):
        msg.points = [MultiDOFJointTrajectoryPoint(transforms=[Transform()] * t, velocities=[Twist()] * v,
                                                   accelerations=[Twist()] * a) for t, v, a in shape]
        for read, data in ((codec.read, serialize_message(msg)), (codec.read_message, msg)):
            assert outcome(read, data) == ('refused', 'shape')


@pytest.mark.ros
def test_written_bytes_travel_through_rclpy_to_raw_and_plain_subscribers(ros_nodes):
    """What a node does with the codecs: publish the bytes, read them from a raw subscription and the message from
    a plain one; both read as written."""
    import rclpy
    from sensor_msgs.msg import JointState

    from fc_impedance.nodes.wire import JointStateCodec

    node = ros_nodes.add(rclpy.create_node('wire_round_trip', context=ros_nodes.context))
    joints = ['panda_joint1', 'épaule', 'x']
    cases = [(JointState, JointStateCodec(joints), (5, [0.5, -0.0, 1e-310], [1.0, 2.0, 3.0], [4.0, 5.0, 6.0])),
             (WrenchStamped, WrenchCodec('panda_link0'), (6, (1.0, 2.0, 3.0), (4.0, 5.0, 6.0))),
             (MultiDOFJointTrajectory, ReferenceCodec('panda_link0'),
              (7, (0.5, 0.0, 0.4), (1.0, 0.0, 0.0, 0.0), (0.1, 0.2, 0.3), (0.4, 0.5, 0.6))),
             (Float64MultiArray, CommandCodec(3), (8, (1.0, 2.0, 3.0))), (Clock, ClockCodec(), (9,))]
    received = []
    for index, (message_class, codec, _) in enumerate(cases):
        topic = f'wire_round_trip_{index}'
        node.create_subscription(message_class, topic, lambda raw, codec=codec: received.append(
            ('raw', codec, codec.read(raw))), 10, raw=True)
        node.create_subscription(message_class, topic, lambda msg, codec=codec: received.append(
            ('plain', codec, codec.read_message(msg))), 10)
        node.create_publisher(message_class, topic, 10)
    publishers = {p.topic_name.lstrip('/'): p for p in node.publishers}
    expected = {}
    for index, (_, codec, arguments) in enumerate(cases):
        raw = codec.write(*arguments)
        expected[codec] = canon(codec.read(raw))
        assert ros_nodes.spin_until(lambda index=index: publishers[f'wire_round_trip_{index}'].get_subscription_count()
                                    == 2)
        publishers[f'wire_round_trip_{index}'].publish(raw)
    assert ros_nodes.spin_until(lambda: len(received) == 2 * len(cases))
    for _, codec, reading in received:
        assert canon(reading) == expected[codec]
