"""Messages <-> plain floats, for the 1 kHz loop.

Writers return the serialized message, ready for ``Publisher.publish``: a template serialised once by rclpy with its
numbers overwritten in place (``SerializedTemplate``), which costs a fraction of rclpy's conversion of a message
object. The loop's own subscribers read the bytes too (``JointStateScreen``, ``ReferenceScreen``,
``read_serialized_command``, ``read_clock_ns``; any other layout goes through rclpy's conversion), anyone else gets
ordinary messages. Readers return tuples of floats. Stamps travel as integer
nanoseconds so that equal sim times compare exactly (``stamp_ns``); ``stamp_time`` turns them into the loop's
seconds.

- JointState: read by joint NAME (``JointStateReader``), never by position in the message. ``read_checked`` is
  the controller's strict reading: it refuses (``InvalidMessageError`` with a ``kind`` for the counters) messages
  with none of the joints ('foreign': /joint_states is shared), some of them ('partial'), duplicated or (if not
  allowed) unknown names, sequences whose length is not the number of names, and
  non-finite values of the two joints.
- Reference: trajectory_msgs/MultiDOFJointTrajectory with one point: transforms[0].translation = x_d,
  velocities[0].linear = x_d', accelerations[0].linear = x_d'' (z = 0), header.stamp = t_k.
- Wrench: geometry_msgs/WrenchStamped in frame 'world', the force the arm exerts on the wall.
- Command: std_msgs/Float64MultiArray, one effort per joint in the order of ``joint_names`` (the shape of
  ros2_control's JointGroupEffortController, which reads ``data`` only). The controller's commands carry a layout
  of one dimension (``size`` = ``stride`` = the number of joints) labelled ``effort@stamp_ns:<19 digits>``: the
  stamp of the joint state the command answers (``hold@stamp_ns:`` for the fault injector's zero-order hold of a
  step that got no state). The simulator pairs on it (a command from any other publisher, or for another step, is
  not applied: rclpy Jazzy's MessageInfo has no publisher id); ``read_command_tag``.
"""

import math
import struct

from geometry_msgs.msg import Transform, Twist, WrenchStamped
from rclpy.serialization import deserialize_message, serialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension
from trajectory_msgs.msg import MultiDOFJointTrajectory, MultiDOFJointTrajectoryPoint

from fc_impedance.core.errors import FcImpedanceError, ShapeError

WORLD_FRAME = 'world'
#: The single "joint" of the Cartesian reference trajectory.
REFERENCE_JOINT = 'end_effector'

NS_PER_S = 1_000_000_000


def stamp_ns(stamp) -> int:
    """builtin_interfaces/Time -> integer nanoseconds."""
    return stamp.sec * NS_PER_S + stamp.nanosec


def step_stamp_ns(k: int, rate_hz: float) -> int:
    """Stamp of step k, t_k = k / rate, in integer ns: the one expression every node uses, so stamps agree."""
    return round(k * (1e9 / rate_hz))


def step_index(ns: int, rate_hz: float) -> int:
    """The step whose stamp is nearest to ``ns``."""
    return round(ns * rate_hz / 1e9)


def stamp_time(ns: int, rate_hz: float) -> float:
    """Time (s) of a stamp: k * (1 / rate) for a stamp of step k, the very float the offline runner uses for t_k
    (``ns / 1e9`` may differ in the last bit), else ``ns / 1e9``."""
    k = round(ns * rate_hz / 1e9)
    return k * (1.0 / rate_hz) if round(k * (1e9 / rate_hz)) == ns else ns / 1e9


#: The header stamp (or a Clock's time) of a serialized message: right after the 4-byte encapsulation.
_STAMP_LE, _STAMP_BE = struct.Struct('<iI'), struct.Struct('>iI')


def _serialized_stamp_ns(raw: bytes) -> int:
    sec, nanosec = (_STAMP_LE if raw[1] & 1 else _STAMP_BE).unpack_from(raw, 4)
    return sec * NS_PER_S + nanosec


def _cdr_align(offset: int, size: int) -> int:
    """``offset`` rounded up to a multiple of ``size``, counted from the payload (CDR aligns each field so)."""
    return 4 + -(-(offset - 4) // size) * size


class SerializedTemplate:
    """A message as rclpy serialises it, with its numeric fields then written in place.

    Publishing these bytes (``Publisher.publish`` takes serialized messages) skips rclpy's Python -> C conversion:
    3 to 15 us a message here, the reference's nested sequences the dearest. The layout is rclpy's own: the message
    is serialised once with sentinel values in the fields, and each field group is found where its sentinel went
    (exactly once, or construction fails). Fields: groups of consecutive numbers with a struct format each, e.g.
    ``'iI'`` for a stamp, ``'2d'`` for two doubles; the strings stay what they were at construction.
    """

    def __init__(self, msg, groups):
        """``groups``: [(format, setter)] where ``setter(values)`` writes a tuple of that format into ``msg``."""
        sentinels = []
        for index, (fmt, setter) in enumerate(groups):
            values = tuple(_sentinel(code, index, position) for position, code in enumerate(_codes(fmt)))
            setter(values)
            sentinels.append((fmt, values))
        raw = serialize_message(msg)
        byte_order = '<' if raw[1] & 1 else '>'  # CDR encapsulation: 0x0001 little endian, 0x0000 big endian
        self._raw = bytearray(raw)
        self._packers = []
        self.spans = []  # (start, end) of each group in the serialization, in the order of construction
        for fmt, values in sentinels:
            packer = struct.Struct(byte_order + fmt)
            pattern = packer.pack(*values)
            offset = raw.find(pattern)
            if offset < 0 or raw.find(pattern, offset + 1) >= 0:
                raise ShapeError(f'cannot locate the fields {fmt} of {type(msg).__name__} in its serialization')
            self._packers.append((packer.pack_into, offset))
            self.spans.append((offset, offset + packer.size))

    def __len__(self) -> int:
        return len(self._raw)

    def fill(self, *groups) -> bytes:
        """The serialized message with each group's values (tuples, in the order of construction)."""
        raw = self._raw
        for (pack_into, offset), values in zip(self._packers, groups, strict=True):
            pack_into(raw, offset, *values)
        return bytes(raw)


def _codes(fmt: str):
    if fmt.endswith('s'):  # '19s': one string of 19 bytes, not 19 values
        return [fmt]
    count = ''.join(ch for ch in fmt if ch.isdigit())
    code = fmt.lstrip('0123456789')
    return code * int(count) if count else code


def _sentinel(code: str, group: int, position: int):
    """A value unlikely to occur by chance in a serialized message."""
    if code.endswith('s'):  # a fixed-width ASCII string: digits that no number serialises to
        width = int(code[:-1])
        return (f'{0x5A3C + group:05d}' * width)[:width].encode()
    if code == 'd':
        return -1.2345678901234567e-201 * (1 + group * 16 + position)
    return 0x5A3C0000 + group * 16 + position  # 'i' and 'I'


def _stamp_setter(stamp):
    def set_stamp_values(values):
        stamp.sec, stamp.nanosec = values
    return set_stamp_values


def _setter(obj, attributes: str):
    """A SerializedTemplate setter writing one value to each of ``obj``'s ``attributes`` (e.g. 'xyz')."""
    def set_values(values):
        for attribute, value in zip(attributes, values, strict=True):
            setattr(obj, attribute, value)
    return set_values


class ClockWriter:
    def __init__(self):
        self.msg = Clock()
        self._template = SerializedTemplate(self.msg, [('iI', _stamp_setter(self.msg.clock))])

    def fill(self, ns: int) -> bytes:
        return self._template.fill(divmod(ns, NS_PER_S))


def read_clock_ns(raw: bytes):
    """The stamp (ns) of a serialized rosgraph_msgs/Clock (CDR: the time right after the 4-byte encapsulation), or
    None if the bytes are too short to hold one."""
    return _serialized_stamp_ns(raw) if len(raw) >= 12 else None


class JointStateWriter:
    """Two joints: position, velocity and effort (the torque being applied)."""

    def __init__(self, joint_names):
        self.msg = JointState(name=list(joint_names), position=[0.0, 0.0], velocity=[0.0, 0.0], effort=[0.0, 0.0])
        msg = self.msg

        def setter(field):
            def set_values(values):
                setattr(msg, field, list(values))
            return set_values
        self._template = SerializedTemplate(msg, [('iI', _stamp_setter(msg.header.stamp)), ('2d', setter('position')),
                                                  ('2d', setter('velocity')), ('2d', setter('effort'))])

    def fill(self, ns, q1, q2, dq1, dq2, tau1, tau2) -> bytes:
        return self._template.fill(divmod(ns, NS_PER_S), (q1, q2), (dq1, dq2), (tau1, tau2))


class InvalidMessageError(FcImpedanceError):
    """A message the loop refuses; ``kind`` names the defect (a key of the rejection counters)."""

    def __init__(self, kind: str, message: str):
        super().__init__(message)
        self.kind = kind


class JointStateReader:
    """Reads the two joints named ``joint_names`` out of a JointState, wherever they sit in the message.

    ``allow_extra_joints``: whether ``read_checked`` accepts names other than ``joint_names`` (a /joint_states that
    aggregates more joints, the usual case on a real robot); ``read`` always ignores them. ``read_checked`` tells a
    message with none of the joints (kind 'foreign': another broadcaster's, to be ignored) from one with some of
    them (kind 'partial': a defect to report)."""

    def __init__(self, joint_names, allow_extra_joints: bool = True):
        self.joint_names = tuple(joint_names)
        if not self.joint_names:
            raise ShapeError('joint_names must name the joints, got none')
        self._allow_extra_joints = bool(allow_extra_joints)
        self._names = None
        self._index = None
        self._checked_names = None
        self._checked_index = None

    @property
    def allow_extra_joints(self) -> bool:
        return self._allow_extra_joints

    @allow_extra_joints.setter
    def allow_extra_joints(self, value: bool) -> None:
        self._allow_extra_joints = bool(value)
        self._checked_names = None  # check the names again with the new setting

    def indices(self, names):
        """(i1, i2) of the two joints in ``names``; raises ShapeError naming what is missing. Cached per name list."""
        if names != self._names:
            missing = [n for n in self.joint_names if n not in names]
            if missing:
                raise ShapeError(f"JointState names {list(names)} lack joint(s) {', '.join(missing)}")
            self._index = (names.index(self.joint_names[0]), names.index(self.joint_names[1]))
            self._names = list(names)
        return self._index

    def read(self, msg):
        """(stamp_ns, q1, q2, dq1, dq2) of ``msg``; ShapeError if a joint or a field entry is missing."""
        i1, i2 = self.indices(msg.name)
        position, velocity = msg.position, msg.velocity
        try:
            return stamp_ns(msg.header.stamp), position[i1], position[i2], velocity[i1], velocity[i2]
        except IndexError:
            raise ShapeError(f'JointState has {len(msg.name)} names but {len(position)} positions and '
                             f'{len(velocity)} velocities') from None

    def _check_names(self, names):
        """Indices of the two joints in ``names``; InvalidMessageError('names') unless each is there exactly once
        (and, unless allowed, nothing else is)."""
        problems = []
        missing = [n for n in self.joint_names if n not in names]
        if len(missing) == len(self.joint_names):  # another broadcaster's joints on a shared /joint_states
            raise InvalidMessageError('foreign', f"JointState names {list(names)} hold none of "
                                                 f"{', '.join(self.joint_names)}")
        if missing:
            raise InvalidMessageError('partial', f"JointState names {list(names)} hold only some of the joints: "
                                                 f"{', '.join(missing)} missing")
        repeated = sorted({n for n in names if names.count(n) > 1})
        if repeated:
            problems.append(f"repeat {', '.join(repeated)}")
        unknown = [n for n in names if n not in self.joint_names]
        if unknown and not self.allow_extra_joints:
            problems.append(f"name unknown joint(s) {', '.join(unknown)} (expected {', '.join(self.joint_names)})")
        if problems:
            raise InvalidMessageError('names', f"JointState names {list(names)} {'; '.join(problems)}")
        self._checked_index = tuple(names.index(name) for name in self.joint_names)
        self._checked_names = list(names)
        return self._checked_index

    def read_checked(self, msg):
        """(stamp_ns, q1, q2, dq1, dq2) of a JointState the loop can use, else InvalidMessageError: kind 'names',
        'length' (position or velocity not one entry per name) or 'non_finite' (NaN/inf in a joint's values)."""
        names = msg.name
        i1, i2 = self._checked_index if names == self._checked_names else self._check_names(names)
        position, velocity = msg.position, msg.velocity  # (the 2-joint fast path; read_checked_vectors for n)
        count = len(names)
        if len(position) != count or len(velocity) != count:
            raise InvalidMessageError('length', f'JointState has {count} names but {len(position)} positions and '
                                                f'{len(velocity)} velocities')
        q1, q2, dq1, dq2 = position[i1], position[i2], velocity[i1], velocity[i2]
        if not (math.isfinite(q1) and math.isfinite(q2) and math.isfinite(dq1) and math.isfinite(dq2)):
            raise InvalidMessageError('non_finite', f'JointState holds non-finite values: position [{q1}, {q2}], '
                                                    f'velocity [{dq1}, {dq2}] of {", ".join(self.joint_names)}')
        return stamp_ns(msg.header.stamp), q1, q2, dq1, dq2

    def read_checked_vectors(self, msg):
        """(stamp_ns, q, q') as tuples in ``joint_names`` order, for any number of joints; the same refusals as
        ``read_checked``."""
        names = msg.name
        index = self._checked_index if names == self._checked_names else self._check_names(names)
        position, velocity = msg.position, msg.velocity
        count = len(names)
        if len(position) != count or len(velocity) != count:
            raise InvalidMessageError('length', f'JointState has {count} names but {len(position)} positions and '
                                                f'{len(velocity)} velocities')
        q = tuple(position[i] for i in index)
        dq = tuple(velocity[i] for i in index)
        if not math.isfinite(sum(q) + sum(dq)):
            raise InvalidMessageError('non_finite', f'JointState holds non-finite values: position {list(q)}, '
                                                    f'velocity {list(dq)} of {", ".join(self.joint_names)}')
        return stamp_ns(msg.header.stamp), q, dq

    def read_effort(self, msg):
        """(tau1, tau2) of ``msg``; ShapeError if absent."""
        i1, i2 = self.indices(msg.name)
        try:
            return msg.effort[i1], msg.effort[i2]
        except IndexError:
            raise ShapeError(f'JointState has {len(msg.name)} names but {len(msg.effort)} efforts') from None


class JointStateScreen:
    """What a serialized JointState tells without rclpy's conversion: its stamp, and how many of our joints it names.

    For the controller's refusals at the rate of a flood (issue 12): a state with none of our joints, one stamped
    before the last answer or off the state source's grid needs no message object. The name test looks for each
    name as CDR writes it (length, bytes, NUL), so it can only over-count (a name inside a longer one ends with
    another byte before it: it counts only with its own length word); a state it passes is read in full anyway.
    """

    def __init__(self, joint_names, allow_extra_joints: bool = True):
        self._joint_names = tuple(joint_names)
        self._allow_extra = allow_extra_joints
        self._layout = None
        self.all_names = len(joint_names)
        self._little = [struct.pack('<I', len(name) + 1) + name.encode() + b'\0' for name in joint_names]
        self._big = [struct.pack('>I', len(name) + 1) + name.encode() + b'\0' for name in joint_names]

    def names_present(self, raw: bytes) -> int:
        """How many of our joints the message names (all of them, at once, for the layout ``read`` knows)."""
        layout = self._layout
        if layout is not None and raw[1:2] == b'\x01' and raw[12:layout.names_end] == layout.prefix:
            return self.all_names  # the state source's frame and names, byte for byte
        return sum(name in raw for name in (self._little if raw[1] & 1 else self._big))

    stamp_ns = staticmethod(_serialized_stamp_ns)

    def read(self, raw: bytes):
        """(stamp_ns, q, q') as tuples in ``joint_names`` order straight from the bytes, when the message has the
        frame and names of the last one read this way (one slice compare; a state source keeps them); None when it
        is another layout or holds a non-finite value of our joints: the caller then reads the message in full."""
        layout = self._layout
        if layout is None or raw[12:layout.names_end] != layout.prefix or not raw[1] & 1:
            layout = self._layout = _joint_state_layout(raw, self._joint_names, self._allow_extra)
            if layout is None:
                return None
        for offset, count in layout.counts:  # the same names, but a sequence of another length: read in full
            if len(raw) < offset + 4 or _UINT32_LE.unpack_from(raw, offset)[0] != count:
                return None
        if len(raw) < layout.size:
            return None
        values = layout.unpack(raw)
        q = tuple(values[i] for i in layout.position_index)
        dq = tuple(values[i] for i in layout.velocity_index)
        if not math.isfinite(sum(q) + sum(dq)):
            return None
        return self.stamp_ns(raw), q, dq


_UINT32_LE = struct.Struct('<I')


class _JointStateLayout:
    """Where a little-endian JointState's doubles lie, for one frame_id and list of names (JointStateScreen.read)."""

    def __init__(self, prefix, names_end, unpack, position_index, velocity_index, counts):
        self.prefix, self.names_end, self.unpack = prefix, names_end, unpack
        self.position_index, self.velocity_index = position_index, velocity_index
        self.counts = counts  # [(offset of a sequence's length word, the length it must hold)]
        self.size = 0  # bytes up to the end of the velocities (set by _joint_state_layout)


def _joint_state_layout(raw: bytes, joint_names, allow_extra_joints: bool = True):
    """The layout of ``raw`` (CDR, little endian) if it names every one of ``joint_names`` once with one position
    and one velocity per name, else None. CDR aligns each field to its size, counted from the payload (offset 4)."""
    if len(raw) < 16 or not raw[1] & 1:
        return None
    align = _cdr_align
    try:
        (frame_length,) = struct.unpack_from('<I', raw, 12)
        offset = align(16 + frame_length, 4)
        (count,) = struct.unpack_from('<I', raw, offset)
        offset += 4
        names = []
        for _ in range(count):
            offset = align(offset, 4)
            (length,) = struct.unpack_from('<I', raw, offset)
            names.append(raw[offset + 4:offset + 3 + length].decode())
            offset += 4 + length
        names_end = offset
        fields, counts = [], []
        for _ in range(2):  # position, velocity
            offset = align(offset, 4)
            (values,) = struct.unpack_from('<I', raw, offset)
            counts.append((offset, count))
            offset = align(offset + 4, 8) if values else offset + 4
            if values != count:
                return None
            fields.append(offset)
            offset += 8 * values
    except (struct.error, UnicodeDecodeError):
        return None
    if len(set(names)) != count or any(name not in names for name in joint_names):
        return None
    if not allow_extra_joints and count != len(joint_names):
        return None
    position, velocity = fields
    index = tuple(names.index(name) for name in joint_names)
    unpack = struct.Struct(f'<{count}d').unpack_from
    layout = _JointStateLayout(bytes(raw[12:names_end]), names_end,
                               lambda data: unpack(data, position) + unpack(data, velocity), index,
                               tuple(count + i for i in index), tuple(counts))
    layout.size = velocity + 8 * count
    return layout


class ReferenceWriter:
    def __init__(self):
        self.msg = MultiDOFJointTrajectory(joint_names=[REFERENCE_JOINT], points=[MultiDOFJointTrajectoryPoint(
            transforms=[Transform()], velocities=[Twist()], accelerations=[Twist()])])
        self.msg.header.frame_id = WORLD_FRAME
        point = self.msg.points[0]
        vectors = (point.transforms[0].translation, point.velocities[0].linear, point.accelerations[0].linear)
        self._template = SerializedTemplate(self.msg, [('iI', _stamp_setter(self.msg.header.stamp))]
                                            + [('2d', _setter(vector, 'xy')) for vector in vectors])

    def fill(self, ns, sample) -> bytes:
        """``sample`` is the 6-tuple (x_d, y_d, x_d', y_d', x_d'', y_d'') of ``Reference.sample_scalars``."""
        return self._template.fill(divmod(ns, NS_PER_S), sample[0:2], sample[2:4], sample[4:6])


def read_reference(msg):
    """(stamp_ns, (x_d, y_d, x_d', y_d', x_d'', y_d'')) of a one-point MultiDOFJointTrajectory."""
    try:
        point = msg.points[0]
        p, v, a = point.transforms[0].translation, point.velocities[0].linear, point.accelerations[0].linear
    except IndexError:
        raise ShapeError('reference must hold one point with a transform, a velocity and an acceleration') from None
    return stamp_ns(msg.header.stamp), (p.x, p.y, v.x, v.y, a.x, a.y)


class WrenchWriter:
    def __init__(self):
        self.msg = WrenchStamped()
        self.msg.header.frame_id = WORLD_FRAME
        self._template = SerializedTemplate(self.msg, [('iI', _stamp_setter(self.msg.header.stamp)),
                                                       ('2d', _setter(self.msg.wrench.force, 'xy'))])

    def fill(self, ns, fx, fy) -> bytes:
        return self._template.fill(divmod(ns, NS_PER_S), (fx, fy))


def read_wrench(msg):
    """(stamp_ns, Fx, Fy)."""
    force = msg.wrench.force
    return stamp_ns(msg.header.stamp), force.x, force.y


#: Label of the controller's command layout: the stamp (ns, 19 digits) of the joint state the command answers.
COMMAND_STAMP_LABEL = 'effort@stamp_ns:'
#: The same for a hold: the command applied last, published for a step whose state the controller never got.
HOLD_STAMP_LABEL = 'hold@stamp_ns:'
_STAMP_DIGITS = 19  # int64 nanoseconds
_TAG_KINDS = {COMMAND_STAMP_LABEL: 'answer', HOLD_STAMP_LABEL: 'hold'}


class CommandWriter:
    """n efforts tagged with the stamp of the state they answer (module docstring: Command)."""

    def __init__(self, joints: int = 2, label: str = COMMAND_STAMP_LABEL):
        self.joints = joints
        self.msg = Float64MultiArray(data=[0.0] * joints)
        msg = self.msg
        msg.layout.dim = [MultiArrayDimension(label=label + '0' * _STAMP_DIGITS, size=joints, stride=joints)]

        def set_data(values):
            msg.data = list(values)

        def set_label(values):
            msg.layout.dim[0].label = label + values[0].decode()
        self._template = SerializedTemplate(msg, [(f'{_STAMP_DIGITS}s', set_label), (f'{joints}d', set_data)])

    def fill(self, ns: int, tau) -> bytes:
        """The command ``tau`` (one value per joint) answering the state stamped ``ns``."""
        return self._template.fill((b'%019d' % ns,), tuple(tau))


def read_command_tag(msg):
    """('answer' or 'hold', stamp ns) of a tagged command, or None for one without the tag (any other publisher)."""
    dims = msg.layout.dim
    return _command_tag(dims[0].label) if dims else None


def _command_tag(label: str):
    prefix, _, digits = label.partition('@stamp_ns:')
    kind = _TAG_KINDS.get(prefix + '@stamp_ns:')
    if kind is not None and len(digits) == _STAMP_DIGITS and digits.isdigit():
        return kind, int(digits)
    return None


def read_serialized_command(raw: bytes):
    """(data, tag) of a serialized Float64MultiArray, as ``tuple(msg.data)`` and ``read_command_tag(msg)`` would give
    them, without rclpy's conversion (about 8 us for a 7-joint command here, once per step on the simulator's path).
    ShapeError if the bytes do not hold a whole message."""
    if len(raw) < 4:
        raise ShapeError(f'{len(raw)} bytes cannot hold a Float64MultiArray')
    order = '<' if raw[1] & 1 else '>'
    word = struct.Struct(order + 'I')
    align = _cdr_align
    try:
        offset = 4
        (dims,) = word.unpack_from(raw, offset)
        offset += 4
        label = None
        for index in range(dims):
            offset = align(offset, 4)
            (length,) = word.unpack_from(raw, offset)
            if offset + 4 + length > len(raw):
                raise struct.error('label past the end')
            if index == 0:
                label = raw[offset + 4:offset + 3 + length].decode('utf-8', errors='replace')
            offset = align(offset + 4 + length, 4) + 8  # size, stride
        offset = align(offset, 4) + 4  # data_offset
        (count,) = word.unpack_from(raw, offset)
        offset += 4
        if count:
            offset = align(offset, 8)
        if offset + 8 * count > len(raw):
            raise struct.error('data past the end')
        data = struct.unpack_from(f'{order}{count}d', raw, offset)
    except struct.error as error:
        raise ShapeError(f'not a whole Float64MultiArray ({len(raw)} bytes): {error}') from None
    return data, (None if label is None else _command_tag(label))


def read_command(msg):
    """(tau1, tau2); ShapeError unless the command has exactly 2 entries."""
    data = msg.data
    if len(data) != 2:
        raise ShapeError(f'effort command must hold 2 values (joint order of joint_names), got {len(data)}')
    return data[0], data[1]


# ---- any number of joints, 3-D references and wrenches (issue 9) -------------------------------------------------
class JointStateVectorWriter:
    """n joints: position, velocity and effort (the torque being applied), in ``joint_names`` order."""

    def __init__(self, joint_names):
        count = len(joint_names)
        zeros = [0.0] * count
        self.msg = JointState(name=list(joint_names), position=list(zeros), velocity=list(zeros), effort=list(zeros))
        msg = self.msg

        def setter(field):
            def set_values(values):
                setattr(msg, field, list(values))
            return set_values
        group = f'{count}d'
        self._template = SerializedTemplate(msg, [('iI', _stamp_setter(msg.header.stamp)), (group, setter('position')),
                                                  (group, setter('velocity')), (group, setter('effort'))])

    def fill(self, ns, q, dq, tau) -> bytes:
        return self._template.fill(divmod(ns, NS_PER_S), tuple(q), tuple(dq), tuple(tau))


class PoseReferenceWriter:
    """The 3-D reference: transforms[0] = (x_d, R_d as a quaternion x, y, z, w), velocities[0].linear = x_d',
    accelerations[0].linear = x_d'' (angular parts zero: the orientation is held), in ``frame_id``."""

    def __init__(self, frame_id: str):
        self.msg = MultiDOFJointTrajectory(joint_names=[REFERENCE_JOINT], points=[MultiDOFJointTrajectoryPoint(
            transforms=[Transform()], velocities=[Twist()], accelerations=[Twist()])])
        self.msg.header.frame_id = frame_id
        point = self.msg.points[0]
        transform = point.transforms[0]
        self._template = SerializedTemplate(self.msg, [
            ('iI', _stamp_setter(self.msg.header.stamp)), ('3d', _setter(transform.translation, 'xyz')),
            ('4d', _setter(transform.rotation, 'xyzw')), ('3d', _setter(point.velocities[0].linear, 'xyz')),
            ('3d', _setter(point.accelerations[0].linear, 'xyz'))])

    def fill(self, ns, position, quaternion, velocity, acceleration) -> bytes:
        return self._template.fill(divmod(ns, NS_PER_S), tuple(position), tuple(quaternion), tuple(velocity),
                                   tuple(acceleration))


def read_pose_reference(msg):
    """(stamp_ns, position, quaternion (x, y, z, w), velocity, acceleration) of a one-point MultiDOFJointTrajectory,
    as tuples; the frame is the sender's (header.frame_id)."""
    try:
        point = msg.points[0]
        transform, v, a = point.transforms[0], point.velocities[0].linear, point.accelerations[0].linear
    except IndexError:
        raise ShapeError('reference must hold one point with a transform, a velocity and an acceleration') from None
    p, r = transform.translation, transform.rotation
    return (stamp_ns(msg.header.stamp), (p.x, p.y, p.z), (r.x, r.y, r.z, r.w), (v.x, v.y, v.z), (a.x, a.y, a.z))


class ReferenceScreen:
    """A one-point MultiDOFJointTrajectory's numbers straight from its bytes, without rclpy's conversion.

    rclpy turns that message into nested Python objects at about 29 us here (bench/bench_state_screen.py), more than
    a whole 7-joint control step. A trajectory node keeps its frame, joint name and sequence lengths, so every byte
    but the numbers repeats: ``learn`` notes where the numbers of a message read in full lie, and ``read`` takes a
    message whose other bytes equal that one's (a few slice compares) with one struct call. Anything else (another
    sender's frame or shape, big endian) gives None: the caller reads it in full and may ``learn`` it.
    """

    #: Numeric groups of the point, in message order, and whether ``read`` returns them.
    _GROUPS = (('stamp', 'iI', True), ('translation', '3d', True), ('rotation', '4d', True),
               ('velocity', '3d', True), ('angular_velocity', '3d', False), ('acceleration', '3d', True),
               ('angular_acceleration', '3d', False), ('time_from_start', 'iI', False))

    def __init__(self):
        self._layout = None  # (length, [(start, end, bytes)] that must repeat, struct of the returned groups)
        self.frame_id = ''

    def read(self, raw: bytes):
        """(stamp_ns, position, quaternion (x, y, z, w), velocity, acceleration) as tuples, or None."""
        layout = self._layout
        if layout is None or len(raw) != layout[0]:
            return None
        for start, end, expected in layout[1]:
            if raw[start:end] != expected:
                return None
        sec, nanosec, *values = layout[2](raw, layout[3])
        return (sec * NS_PER_S + nanosec, tuple(values[0:3]), tuple(values[3:7]), tuple(values[7:10]),
                tuple(values[10:13]))

    def learn(self, msg, raw: bytes) -> None:
        """Note the layout of ``raw``, whose rclpy reading is ``msg`` (one point with one transform, velocity and
        acceleration; ShapeError otherwise, and the layout known so far is kept). ``msg`` is left as it was: the
        numbers are located (SerializedTemplate) in a copy read again from ``raw``."""
        read_pose_reference(msg)  # the shape, or ShapeError
        self._layout = None
        if len(raw) < 4 or not raw[1] & 1:
            return
        copy = deserialize_message(raw, MultiDOFJointTrajectory)
        point = copy.points[0]
        transform, velocity, acceleration = point.transforms[0], point.velocities[0], point.accelerations[0]
        fields = {'stamp': _stamp_setter(copy.header.stamp), 'translation': _setter(transform.translation, 'xyz'),
                  'rotation': _setter(transform.rotation, 'xyzw'), 'velocity': _setter(velocity.linear, 'xyz'),
                  'angular_velocity': _setter(velocity.angular, 'xyz'),
                  'acceleration': _setter(acceleration.linear, 'xyz'),
                  'angular_acceleration': _setter(acceleration.angular, 'xyz'),
                  'time_from_start': _stamp_setter(point.time_from_start)}
        try:
            template = SerializedTemplate(copy, [(fmt, fields[name]) for name, fmt, _ in self._GROUPS])
        except ShapeError:
            return
        if len(template) != len(raw):
            return  # another serializer's padding: no fast path for this sender
        spans = template.spans
        constant, start = [], 0
        for begin, end in spans:
            if begin > start:
                constant.append((start, begin, bytes(raw[start:begin])))
            start = end
        if start < len(raw):
            constant.append((start, len(raw), bytes(raw[start:])))
        returned = [(span, fmt) for span, (_, fmt, wanted) in zip(spans, self._GROUPS, strict=True) if wanted]
        first, cursor, fmt = returned[0][0][0], returned[0][0][0], '<'
        for (begin, end), group in returned:
            fmt += (f'{begin - cursor}x' if begin > cursor else '') + group
            cursor = end
        self._layout = (len(raw), constant, struct.Struct(fmt).unpack_from, first)
        self.frame_id = msg.header.frame_id


class WrenchVectorWriter:
    """WrenchStamped with force and torque, in ``frame_id`` (the simulator's base frame)."""

    def __init__(self, frame_id: str):
        self.msg = WrenchStamped()
        self.msg.header.frame_id = frame_id
        wrench = self.msg.wrench
        self._template = SerializedTemplate(self.msg, [('iI', _stamp_setter(self.msg.header.stamp)),
                                                       ('3d', _setter(wrench.force, 'xyz')),
                                                       ('3d', _setter(wrench.torque, 'xyz'))])

    def fill(self, ns, force, torque=(0.0, 0.0, 0.0)) -> bytes:
        return self._template.fill(divmod(ns, NS_PER_S), tuple(force), tuple(torque))


def read_wrench_vector(msg):
    """(stamp_ns, frame_id, (Fx, Fy, Fz, Tx, Ty, Tz))."""
    force, torque = msg.wrench.force, msg.wrench.torque
    return (stamp_ns(msg.header.stamp), msg.header.frame_id,
            (force.x, force.y, force.z, torque.x, torque.y, torque.z))


