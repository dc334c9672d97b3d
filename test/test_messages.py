"""The loop's messages to and from their bytes (fc_impedance.nodes.messages) against rclpy's own reading."""

import pytest
from geometry_msgs.msg import WrenchStamped
from rclpy.serialization import deserialize_message, serialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from trajectory_msgs.msg import MultiDOFJointTrajectory

from fc_impedance.core.errors import ShapeError
from fc_impedance.core.stamps import stamp_time, step_index, step_stamp_ns
from fc_impedance.nodes.messages import (
    ClockWriter,
    CommandWriter,
    JointStateReader,
    JointStateWriter,
    PoseReferenceWriter,
    ReferenceScreen,
    ReferenceWriter,
    WrenchWriter,
    read_clock_ns,
    read_command,
    read_command_tag,
    read_pose_reference,
    read_reference,
    read_serialized_command,
    read_wrench,
    stamp_ns,
)


def test_writers_serialize_what_the_readers_read_back():
    ns = 12 * 1_000_000_000 + 345_678_901
    state = deserialize_message(JointStateWriter(['joint1', 'joint2']).fill(ns, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6),
                                JointState)
    assert list(state.name) == ['joint1', 'joint2'] and stamp_ns(state.header.stamp) == ns
    assert JointStateReader(['joint2', 'joint1']).read(state) == (ns, 0.2, 0.1, 0.4, 0.3)
    assert JointStateReader(['joint1', 'joint2']).read_effort(state) == (0.5, 0.6)
    sample = (0.8, 1.0, -0.1, 0.2, -1.5, 2.5)
    writer = ReferenceWriter()
    writer.fill(1, (9.0,) * 6)  # the template is refilled, not appended to
    reference = deserialize_message(writer.fill(ns, sample), MultiDOFJointTrajectory)
    assert read_reference(reference) == (ns, sample) and reference.header.frame_id == 'world'
    assert reference.points[0].transforms[0].rotation.w == 1.0
    wrench = deserialize_message(WrenchWriter().fill(ns, 140.5, 0.0), WrenchStamped)
    assert read_wrench(wrench) == (ns, 140.5, 0.0) and wrench.header.frame_id == 'world'
    command = deserialize_message(CommandWriter().fill(ns, (-3.0, 4.5)), Float64MultiArray)
    assert read_command(command) == (-3.0, 4.5) and read_command_tag(command) == ('answer', ns)
    # The layout says what JointGroupEffortController's readers expect: one dimension of the joints.
    assert (command.layout.dim[0].size, command.layout.dim[0].stride, command.layout.data_offset) == (2, 2, 0)
    assert read_command_tag(Float64MultiArray(data=[1.0, 2.0])) is None  # anyone else's command: no tag
    assert stamp_ns(deserialize_message(ClockWriter().fill(ns), Clock).clock) == ns
    with pytest.raises(ShapeError, match='lack joint'):
        JointStateReader(['joint1', 'joint2']).read(JointState(name=['joint1'], position=[0.0], velocity=[0.0]))


def test_references_and_clock_ticks_read_from_their_bytes_equal_rclpys_reading():
    """ReferenceScreen / read_clock_ns: the controller's and the trajectory node's readings without rclpy's
    conversion give what rclpy reads, and a message of another layout is left to rclpy (None), never misread."""
    ns = 3 * 1_000_000_000 + 7
    screen = ReferenceScreen()
    writer = PoseReferenceWriter('panda_link0')
    first = writer.fill(ns, (0.5, 0.0, 0.4), (1.0, 0.0, 0.0, 0.0), (0.1, 0.0, 0.0), (0.0, 0.0, -0.2))
    assert screen.read(first) is None  # nothing learnt yet
    message = deserialize_message(first, MultiDOFJointTrajectory)
    screen.learn(message, first)
    assert read_pose_reference(message) == read_pose_reference(deserialize_message(first, MultiDOFJointTrajectory))
    for k in range(1, 4):
        raw = writer.fill(ns + k, (0.5 + k, -1e-300, 0.4), (0.0, 1.0, 0.0, 0.0), (k, 2.0, 3.0), (4.0, 5.0, -k))
        assert screen.read(raw) == read_pose_reference(deserialize_message(raw, MultiDOFJointTrajectory))
    assert screen.frame_id == 'panda_link0'
    # Another frame, another joint name, two points, a non-zero angular part: not this layout.
    other_frame = PoseReferenceWriter('world').fill(ns, (1.0, 2.0, 3.0), (0.0, 0.0, 0.0, 1.0), (0.0,) * 3, (0.0,) * 3)
    assert screen.read(other_frame) is None
    renamed = deserialize_message(first, MultiDOFJointTrajectory)
    renamed.joint_names = ['tool']
    assert screen.read(serialize_message(renamed)) is None
    two_points = deserialize_message(first, MultiDOFJointTrajectory)
    two_points.points.append(two_points.points[0])
    assert screen.read(serialize_message(two_points)) is None
    turning = deserialize_message(first, MultiDOFJointTrajectory)
    turning.points[0].velocities[0].angular.z = 1.0
    assert screen.read(serialize_message(turning)) == read_pose_reference(turning)  # angular parts are not read
    with pytest.raises(ShapeError):
        screen.learn(MultiDOFJointTrajectory(), serialize_message(MultiDOFJointTrajectory()))
    assert screen.read(first) is not None  # a malformed message does not cost the trajectory node its layout
    paper = ReferenceWriter().fill(ns, (0.8, 1.0, -0.1, 0.2, -1.5, 2.5))
    screen.learn(deserialize_message(paper, MultiDOFJointTrajectory), paper)
    assert screen.read(paper) == (ns, (0.8, 1.0, 0.0), (0.0, 0.0, 0.0, 1.0), (-0.1, 0.2, 0.0), (-1.5, 2.5, 0.0))
    assert read_clock_ns(ClockWriter().fill(ns)) == ns and read_clock_ns(b'\x00\x01\x00\x00') is None


def test_commands_read_from_their_bytes_equal_rclpys_reading():
    """read_serialized_command (the simulator's reading): rclpy's data and read_command_tag, for tagged, untagged,
    empty and many-dimension commands; a truncated message is a ShapeError, not a misreading."""
    from std_msgs.msg import MultiArrayDimension

    tagged = CommandWriter(7).fill(5 * 10**9 + 3, tuple(float(i) for i in range(7)))
    messages = [deserialize_message(tagged, Float64MultiArray), Float64MultiArray(), Float64MultiArray(data=[1.5]),
                deserialize_message(CommandWriter(2, 'hold@stamp_ns:').fill(42, (1.0, -2.0)), Float64MultiArray)]
    several = Float64MultiArray(data=[3.0, 4.0])
    several.layout.dim = [MultiArrayDimension(label='effort@stamp_ns:0000000000000000007', size=2, stride=2),
                          MultiArrayDimension(label='odd', size=1, stride=1)]
    several.layout.data_offset = 5
    lookalike = Float64MultiArray(data=[1.0])
    lookalike.layout.dim = [MultiArrayDimension(label='effort@stamp_ns:12x', size=1, stride=1)]
    for message in (*messages, several, lookalike):
        raw = serialize_message(message)
        assert read_serialized_command(raw) == (tuple(message.data), read_command_tag(message))
    assert read_serialized_command(tagged)[1] == ('answer', 5 * 10**9 + 3)
    for cut in (3, 8, 30, len(tagged) - 1):
        with pytest.raises(ShapeError):
            read_serialized_command(tagged[:cut])


def test_the_state_screen_counts_our_joints_before_and_after_it_knows_the_sources_layout():
    """JointStateScreen.names_present: the scan of the names, and once ``read`` has learnt the state source's layout,
    one comparison of its frame and names, with the same answers."""
    from fc_impedance.nodes.messages import JointStateScreen, JointStateVectorWriter

    ours = ['a1', 'a2', 'a3']
    screen = JointStateScreen(ours)
    source = JointStateVectorWriter(ours).fill(1, [0.1] * 3, [0.2] * 3, [0.0] * 3)
    others = {'foreign': (JointStateVectorWriter(['g1', 'g2']).fill(1, [0.0] * 2, [0.0] * 2, [0.0] * 2), 0),
              'partial': (JointStateVectorWriter(['a1', 'a3']).fill(1, [0.0] * 2, [0.0] * 2, [0.0] * 2), 2),
              'reordered': (JointStateVectorWriter(['a3', 'a1', 'a2']).fill(1, [0.0] * 3, [0.0] * 3, [0.0] * 3), 3),
              'with extra': (JointStateVectorWriter([*ours, 'g1']).fill(1, [0.0] * 4, [0.0] * 4, [0.0] * 4), 3)}
    for learnt in (False, True):
        assert screen.names_present(source) == 3
        for name, (raw, count) in others.items():
            assert screen.names_present(raw) == count, (name, learnt)
        assert screen.read(source) == (1, (0.1,) * 3, (0.2,) * 3)


def test_stamps_of_steps_and_their_times_are_the_offline_runners():
    for rate in (1000.0, 300.0, 500.0):
        for k in (0, 1, 7, 999, 123_456):
            ns = step_stamp_ns(k, rate)
            assert step_index(ns, rate) == k and stamp_time(ns, rate) == k * (1.0 / rate)
    assert stamp_time(1_234, 1000.0) == 1.234e-6  # off the grid: plain ns / 1e9


