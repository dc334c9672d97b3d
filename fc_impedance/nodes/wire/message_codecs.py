"""The loop's messages from and to bytes: one codec per message type, for any number of joints.

Writers return the serialized message, ready for ``Publisher.publish``: rclpy's serialisation of a template with the
numbers written in place (``cdr.Template``), a fraction of rclpy's conversion of a message object. Readers take the
bytes a raw subscription gets (``read``) or the message a plain one gets (``read_message``) and give the same tuples
of floats either way. From the bytes, a sender's layout is walked once (cdr's docstring says which layouts) and its
next messages cost one unpack and one compare; bytes in any other encoding are read by rclpy's
``deserialize_message``, and bytes neither can read are refused with ``InvalidMessageError('unreadable')``. Readers
return the values as sent (NaN included) unless said otherwise. Stamps are integer nanoseconds (core.stamps).

- JointState: read by joint NAME, never by position in the message; extra joints and any order are fine
  (``allow_extra_joints`` False refuses extra names). The refusals, as ``InvalidMessageError.kind``: 'foreign'
  (none of our joints: another broadcaster's on the shared topic), 'partial' (some of them), 'names' (a name
  repeated, or an extra one when not allowed), 'length' (position or velocity not one entry per name),
  'non_finite' (NaN or infinity in our joints' position or velocity), 'unreadable'.
- WrenchStamped: force and torque, in the sender's frame.
- Reference: trajectory_msgs/MultiDOFJointTrajectory of ONE point: transforms[0] = position and orientation
  (quaternion x, y, z, w), velocities[0].linear, accelerations[0].linear (the angular parts are zero when written
  and ignored when read), joint_names [REFERENCE_JOINT]; anything but one point with one transform, velocity and
  acceleration is refused ('shape').
- Command: std_msgs/Float64MultiArray, one effort per joint (the shape of ros2_control's
  JointGroupEffortController, which reads ``data`` only). Ours carry a layout of one dimension (size = stride =
  joints) labelled ``effort@stamp_ns:`` + the 19-digit stamp of the state they answer (``hold@stamp_ns:`` for the
  fault injector's hold of a step that got no state): the simulator pairs commands on it, since rclpy's
  MessageInfo has no publisher id. Anyone else's command reads as its data with no tag.
- Clock: rosgraph_msgs/Clock.
"""

import math
import struct

from geometry_msgs.msg import Transform, Twist, WrenchStamped
from rclpy.serialization import deserialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension
from trajectory_msgs.msg import MultiDOFJointTrajectory, MultiDOFJointTrajectoryPoint

from fc_impedance.core.errors import ConfigurationError, FcImpedanceError
from fc_impedance.core.stamps import NS_PER_S
from fc_impedance.nodes.wire.cdr import (
    CdrError,
    Layout,
    LayoutCache,
    Template,
    schema_of,
    text,
    tuple_getter,
    walk,
)

WORLD_FRAME = 'world'
#: The single "joint" of the Cartesian reference trajectory.
REFERENCE_JOINT = 'end_effector'
#: Label prefix of the controller's commands: the stamp (ns, 19 digits) of the joint state a command answers.
COMMAND_STAMP_LABEL = 'effort@stamp_ns:'
#: The same for a hold: the command applied last, published for a step whose state the controller never got.
HOLD_STAMP_LABEL = 'hold@stamp_ns:'
_STAMP_DIGITS = 19  # int64 nanoseconds
_TAG_LIMIT = 10 ** _STAMP_DIGITS
_TAG_KINDS = {COMMAND_STAMP_LABEL.encode(): 'answer', HOLD_STAMP_LABEL.encode(): 'hold'}
#: Where a message that starts with a std_msgs/Header has its stamp in a walk's values (0 is the encapsulation).
_SEC, _NANOSEC = 1, 2
_STAMP_LE, _STAMP_BE = struct.Struct('<4xiI').unpack_from, struct.Struct('>4xiI').unpack_from


class InvalidMessageError(FcImpedanceError):
    """A message the loop refuses; ``kind`` names the defect (a key of the rejection counters)."""

    def __init__(self, kind: str, message: str):
        super().__init__(message)
        self.kind = kind


class UnwritableError(FcImpedanceError):
    """Values a message cannot carry: not one per field entry, not numbers, or a stamp out of the field's range."""


def time_ns(stamp) -> int:
    """builtin_interfaces/Time -> integer nanoseconds."""
    return stamp.sec * NS_PER_S + stamp.nanosec


def _checked_frame(frame_id) -> str:
    if not isinstance(frame_id, str) or '\0' in frame_id:
        raise ConfigurationError(f'frame_id must be a string without NUL (rclpy would cut it there), got {frame_id!r}')
    return frame_id


class _Codec:
    """What every codec shares: the schema, the cache of senders' layouts, rclpy as the fallback."""

    message_class = None
    #: Whether a layout holds its strings' bytes fixed (else only their lengths: the strings are values).
    fixed_strings = True

    def __init__(self):
        self._schema = schema_of(self.message_class)
        self._layouts = LayoutCache()  # of the messages read
        self._refused = LayoutCache()  # of the messages refused: a flood of those cannot push the others out
        self._last = (None, None)  # (bytes, (layout, values)) of the last call, for a second look at the same bytes

    def _layout_of(self, raw):
        """(layout, values) of ``raw``, walked and cached if its layout is new; None for another encoding;
        InvalidMessageError('unreadable') for bytes that end before the message does."""
        last_raw, found = self._last
        if raw is last_raw:
            return found
        found = self._layouts.find(raw) or self._refused.find(raw) or self._walked(raw)
        if found is not None and type(raw) is bytes:  # immutable: the same object holds the same bytes next time
            self._last = (raw, found)
        return found

    def _walked(self, raw):
        """(layout, values) of bytes of a layout not cached yet (now cached); None for another encoding."""
        try:
            walked = walk(self._schema, raw)
        except CdrError as error:
            raise InvalidMessageError('unreadable', f'{self.message_class.__name__}: {error}') from None
        if walked is None:
            return None
        layout = Layout(walked, self.fixed_strings)
        layout.reading = self._reading(walked.tree, walked.values)
        (self._layouts if self._accepts(layout.reading) else self._refused).add(layout)
        return layout, walked.values

    @staticmethod
    def _accepts(reading) -> bool:
        """Whether messages of a layout that reads so are used (not refused)."""
        return True

    def _deserialize(self, raw):
        try:
            return deserialize_message(bytes(raw), self.message_class)
        except Exception as error:  # noqa: BLE001 - rclpy raises several types for bytes it cannot read
            raise InvalidMessageError('unreadable', f'{len(raw)} bytes that neither the CDR walk nor rclpy read as '
                                                    f'{self.message_class.__name__}: {error}') from None

    def _reading(self, tree, values):
        """What a new layout reads as (per codec)."""
        raise NotImplementedError

    def stamp_ns(self, raw: bytes) -> int:
        """header.stamp of the serialized message (ns), from its first bytes: a pre-check, the rest unread."""
        try:
            if raw[0] == 0 and raw[1] < 2:  # encapsulation 0x0000 (CDR, big endian) or 0x0001 (little endian)
                sec, nanosec = (_STAMP_LE if raw[1] else _STAMP_BE)(raw)
                return sec * NS_PER_S + nanosec
        except (IndexError, struct.error):
            pass
        raise InvalidMessageError('unreadable', f'{len(raw)} bytes hold no CDR {self.message_class.__name__} stamp')


class _StateReading:
    """What a JointState layout reads as: the refusals (kind, message) that hold for all its messages, the getters."""

    __slots__ = ('present', 'names_refusal', 'refusal', 'effort_refusal', 'position', 'velocity', 'effort')


class JointStateCodec(_Codec):
    """sensor_msgs/JointState of the joints ``joint_names``, in that order (module docstring)."""

    message_class = JointState

    def __init__(self, joint_names, allow_extra_joints: bool = True):
        names = tuple(joint_names)
        if not names:
            raise ConfigurationError('joint_names must name the joints, got none')
        odd = [name for name in names if not isinstance(name, str) or '\0' in name or '\ufffd' in name]
        if odd:  # rclpy cuts a name at NUL, and reads bytes that are not UTF-8 as U+FFFD
            raise ConfigurationError(f'joint names must be strings without NUL or U+FFFD, got {odd}')
        if len(set(names)) != len(names):
            raise ConfigurationError(f'joint_names repeat a name: {list(names)}')
        super().__init__()
        self.joint_names = names
        self._ours = frozenset(names)
        self._allow_extra_joints = bool(allow_extra_joints)
        self._encoded = tuple(name.encode() for name in names)
        self._message_names, self._message_index = None, None
        self._foreign_size = None  # length of the last message without our names and of a layout not known
        zeros = [0.0] * len(names)
        template = Template(JointState(name=list(names), position=zeros, velocity=zeros, effort=zeros))
        tree = template.tree
        stamp = tree['header']['stamp']
        self._fill = template.writer([[stamp['sec'], stamp['nanosec']], tree['position'], tree['velocity'],
                                      tree['effort']])

    @property
    def allow_extra_joints(self) -> bool:
        return self._allow_extra_joints

    @allow_extra_joints.setter
    def allow_extra_joints(self, value: bool) -> None:
        self._allow_extra_joints = bool(value)
        self._layouts.clear()  # their readings judged the names with the old setting
        self._refused.clear()
        self._last = (None, None)
        self._message_names = None

    def write(self, ns: int, position, velocity, effort) -> bytes:
        """The serialized state at stamp ``ns``: one position, velocity and effort per joint, in joint_names order."""
        try:
            return self._fill(divmod(ns, NS_PER_S), position, velocity, effort)
        except (struct.error, TypeError, ValueError) as error:
            raise UnwritableError(f'JointState of {len(self.joint_names)} joints at stamp {ns!r}: {error}') from None

    # ---- the names -------------------------------------------------------------------------------------------------
    def _names_index(self, names):
        """Where each of our joints is in ``names``; InvalidMessageError 'foreign', 'partial' or 'names'."""
        ours = self.joint_names
        missing = [name for name in ours if name not in names]
        if missing:
            if len(missing) == len(ours):
                raise InvalidMessageError('foreign', f"JointState names {list(names)} hold none of {', '.join(ours)}")
            raise InvalidMessageError('partial', f"JointState names {list(names)} hold only some of the joints: "
                                                 f"{', '.join(missing)} missing")
        problems = []
        if len(set(names)) != len(names):
            problems.append(f"repeat {', '.join(sorted({name for name in names if names.count(name) > 1}))}")
        unknown = [] if self._allow_extra_joints else [name for name in names if name not in self._ours]
        if unknown:
            problems.append(f"name unknown joint(s) {', '.join(unknown)} (expected {', '.join(ours)})")
        if problems:
            raise InvalidMessageError('names', f"JointState names {list(names)} {'; '.join(problems)}")
        return tuple([names.index(name) for name in ours])

    @staticmethod
    def _check_lengths(names, positions: int, velocities: int) -> None:
        if positions != len(names) or velocities != len(names):
            raise InvalidMessageError('length', f'JointState has {len(names)} names but {positions} positions and '
                                                f'{velocities} velocities')

    @staticmethod
    def _accepts(reading) -> bool:
        return reading.names_refusal is None

    def _reading(self, tree, values):
        names = [text(values, leaf) for leaf in tree['name']]
        reading = _StateReading()
        present = len(self._ours.intersection(names))
        reading.present = 'none' if not present else 'all' if present == len(self.joint_names) else 'some'
        reading.names_refusal = reading.refusal = reading.effort_refusal = None
        try:
            index = self._names_index(names)
        except InvalidMessageError as error:
            reading.names_refusal = reading.refusal = reading.effort_refusal = (error.kind, str(error))
            return reading
        try:
            self._check_lengths(names, len(tree['position']), len(tree['velocity']))
            reading.position = tuple_getter(tree['position'][i] for i in index)
            reading.velocity = tuple_getter(tree['velocity'][i] for i in index)
        except InvalidMessageError as error:
            reading.refusal = (error.kind, str(error))
        effort = tree['effort']
        if len(effort) == len(names):
            reading.effort = tuple_getter(effort[i] for i in index)
        else:
            reading.effort_refusal = ('length', f'JointState has {len(names)} names but {len(effort)} efforts')
        return reading

    def _finite(self, q, dq):
        if not math.isfinite(sum(q) + sum(dq)) and not all(map(math.isfinite, q + dq)):  # (sum: overflow only)
            raise InvalidMessageError('non_finite', f'JointState holds non-finite values: position {list(q)}, '
                                                    f'velocity {list(dq)} of {", ".join(self.joint_names)}')
        return q, dq

    # ---- reading ---------------------------------------------------------------------------------------------------
    def names_present(self, raw: bytes) -> str:
        """How many of our joints the serialized state names: 'none' (certain: it holds no name rclpy would read as
        one of ours), 'all', or 'some' (also: bytes the walk cannot tell about; ``read`` says what is wrong). About
        one unpack once the sender's layout is known, a byte search for others."""
        last_raw, found = self._last
        if raw is not last_raw:
            found = self._layouts.find(raw) or self._refused.find(raw)
            if found is None:  # every name rclpy reads as one of ours has its UTF-8 bytes in the message
                if not any(name in raw for name in self._encoded):
                    if len(raw) == self._foreign_size:  # a second one alike: likely one sender, worth a walk
                        try:
                            self._walked(raw)
                        except InvalidMessageError:
                            pass
                    self._foreign_size = len(raw)
                    return 'none'
                try:
                    found = self._walked(raw)
                except InvalidMessageError:
                    return 'some'
                if found is None:
                    return 'some'
            if type(raw) is bytes:
                self._last = (raw, found)
        return found[0].reading.present

    def read(self, raw: bytes):
        """(stamp_ns, q, q') of the serialized state: tuples in joint_names order; InvalidMessageError otherwise."""
        found = self._layout_of(raw)
        if found is None:
            return self.read_message(self._deserialize(raw))
        layout, values = found
        reading = layout.reading
        if reading.refusal is not None:
            raise InvalidMessageError(*reading.refusal)
        q, dq = self._finite(reading.position(values), reading.velocity(values))
        return values[_SEC] * NS_PER_S + values[_NANOSEC], q, dq

    def read_effort(self, raw: bytes):
        """The efforts of our joints in joint_names order (as sent: not checked for finiteness); the refusals of
        ``read`` for the names, 'length' unless there is one effort per name."""
        found = self._layout_of(raw)
        if found is None:
            return self.read_effort_message(self._deserialize(raw))
        layout, values = found
        reading = layout.reading
        if reading.effort_refusal is not None:
            raise InvalidMessageError(*reading.effort_refusal)
        return reading.effort(values)

    def _message_indices(self, msg):
        names = msg.name
        if names != self._message_names:
            self._message_index = self._names_index(names)
            self._message_names = list(names)
        return self._message_index

    def read_message(self, msg):
        """``read`` for a JointState message (a plain subscription's)."""
        index = self._message_indices(msg)
        position, velocity = msg.position, msg.velocity
        self._check_lengths(msg.name, len(position), len(velocity))
        q, dq = self._finite(tuple([position[i] for i in index]), tuple([velocity[i] for i in index]))
        return time_ns(msg.header.stamp), q, dq

    def read_effort_message(self, msg):
        """``read_effort`` for a JointState message."""
        index = self._message_indices(msg)
        effort = msg.effort
        if len(effort) != len(msg.name):
            raise InvalidMessageError('length', f'JointState has {len(msg.name)} names but {len(effort)} efforts')
        return tuple([effort[i] for i in index])


class WrenchCodec(_Codec):
    """geometry_msgs/WrenchStamped written in ``frame_id``; read in the sender's frame."""

    message_class = WrenchStamped

    def __init__(self, frame_id: str = WORLD_FRAME):
        super().__init__()
        msg = WrenchStamped()
        msg.header.frame_id = self.frame_id = _checked_frame(frame_id)
        template = Template(msg)
        tree = template.tree
        stamp, wrench = tree['header']['stamp'], tree['wrench']
        self._fill = template.writer([[stamp['sec'], stamp['nanosec']], [wrench['force'][axis] for axis in 'xyz'],
                                      [wrench['torque'][axis] for axis in 'xyz']])

    def write(self, ns: int, force, torque=(0.0, 0.0, 0.0)) -> bytes:
        """The serialized wrench at stamp ``ns``: force and torque as 3 values each."""
        try:
            return self._fill(divmod(ns, NS_PER_S), force, torque)
        except (struct.error, TypeError, ValueError) as error:
            raise UnwritableError(f'WrenchStamped at stamp {ns!r} (force and torque 3 values each): {error}') from None

    def _reading(self, tree, values):
        wrench = tree['wrench']
        return (text(values, tree['header']['frame_id']),
                tuple_getter([wrench['force'][axis] for axis in 'xyz'] + [wrench['torque'][axis] for axis in 'xyz']))

    def read(self, raw: bytes):
        """(stamp_ns, frame_id, (fx, fy, fz, tx, ty, tz)) of the serialized wrench."""
        found = self._layout_of(raw)
        if found is None:
            return self.read_message(self._deserialize(raw))
        (frame_id, wrench), values = found[0].reading, found[1]
        return values[_SEC] * NS_PER_S + values[_NANOSEC], frame_id, wrench(values)

    @staticmethod
    def read_message(msg):
        """``read`` for a WrenchStamped message."""
        force, torque = msg.wrench.force, msg.wrench.torque
        return (time_ns(msg.header.stamp), msg.header.frame_id,
                (force.x, force.y, force.z, torque.x, torque.y, torque.z))


class ReferenceCodec(_Codec):
    """The one-point Cartesian reference (module docstring), written in ``frame_id``; read in the sender's frame."""

    message_class = MultiDOFJointTrajectory

    def __init__(self, frame_id: str = WORLD_FRAME):
        super().__init__()
        msg = MultiDOFJointTrajectory(joint_names=[REFERENCE_JOINT], points=[MultiDOFJointTrajectoryPoint(
            transforms=[Transform()], velocities=[Twist()], accelerations=[Twist()])])
        msg.header.frame_id = self.frame_id = _checked_frame(frame_id)
        template = Template(msg)
        stamp = template.tree['header']['stamp']
        self._fill = template.writer([[stamp['sec'], stamp['nanosec']], *self._fields(template.tree['points'][0])])

    @staticmethod
    def _fields(point):
        """Indices of position, quaternion, velocity and acceleration in a point's tree."""
        transform = point['transforms'][0]
        return ([transform['translation'][axis] for axis in 'xyz'], [transform['rotation'][axis] for axis in 'xyzw'],
                [point['velocities'][0]['linear'][axis] for axis in 'xyz'],
                [point['accelerations'][0]['linear'][axis] for axis in 'xyz'])

    def write(self, ns: int, position, quaternion, velocity, acceleration) -> bytes:
        """The serialized reference at stamp ``ns``: 3 values each but the quaternion's 4 (x, y, z, w)."""
        try:
            return self._fill(divmod(ns, NS_PER_S), position, quaternion, velocity, acceleration)
        except (struct.error, TypeError, ValueError) as error:
            raise UnwritableError(f'reference at stamp {ns!r} (position, velocity, acceleration 3 values each, the '
                                  f'quaternion 4): {error}') from None

    @staticmethod
    def _shape_refusal(counts):
        """Why points of these (transforms, velocities, accelerations) counts are not ONE point with one of each."""
        if counts == [(1, 1, 1)]:
            return None
        return ('shape', f'reference must hold one point with one transform, velocity and acceleration; got '
                         f'{len(counts)} point(s) with (transforms, velocities, accelerations) {counts}')

    @staticmethod
    def _accepts(reading) -> bool:
        return reading[0] is None

    def _reading(self, tree, values):
        points = tree['points']
        refusal = self._shape_refusal([(len(p['transforms']), len(p['velocities']), len(p['accelerations']))
                                       for p in points])
        if refusal is not None:
            return refusal, None, None
        return None, text(values, tree['header']['frame_id']), [tuple_getter(f) for f in self._fields(points[0])]

    def read(self, raw: bytes):
        """(stamp_ns, frame_id, position, quaternion (x, y, z, w), velocity, acceleration) of the serialized
        reference, as tuples; InvalidMessageError('shape') unless it is one point (module docstring)."""
        found = self._layout_of(raw)
        if found is None:
            return self.read_message(self._deserialize(raw))
        (refusal, frame_id, getters), values = found[0].reading, found[1]
        if refusal is not None:
            raise InvalidMessageError(*refusal)
        position, quaternion, velocity, acceleration = getters
        return (values[_SEC] * NS_PER_S + values[_NANOSEC], frame_id, position(values), quaternion(values),
                velocity(values), acceleration(values))

    def read_message(self, msg):
        """``read`` for a MultiDOFJointTrajectory message."""
        refusal = self._shape_refusal([(len(p.transforms), len(p.velocities), len(p.accelerations))
                                       for p in msg.points])
        if refusal is not None:
            raise InvalidMessageError(*refusal)
        point = msg.points[0]
        transform, v, a = point.transforms[0], point.velocities[0].linear, point.accelerations[0].linear
        p, r = transform.translation, transform.rotation
        return (time_ns(msg.header.stamp), msg.header.frame_id, (p.x, p.y, p.z), (r.x, r.y, r.z, r.w),
                (v.x, v.y, v.z), (a.x, a.y, a.z))


def _command_tag(label: bytes):
    """('answer' or 'hold', stamp ns) of a label as rclpy reads it (up to its first NUL), or None."""
    label = label.partition(b'\0')[0]
    kind = _TAG_KINDS.get(label[:-_STAMP_DIGITS])
    digits = label[-_STAMP_DIGITS:]
    return (kind, int(digits)) if kind is not None and digits.isdigit() else None  # (bytes: ASCII digits only)


class CommandCodec(_Codec):
    """std_msgs/Float64MultiArray of ``joints`` efforts tagged ``label`` + the stamp they answer (module docstring);
    any Float64MultiArray reads, a third party's as its data with no tag."""

    message_class = Float64MultiArray
    fixed_strings = False  # the label carries the stamp: only its length is the layout's

    def __init__(self, joints: int, label: str = COMMAND_STAMP_LABEL):
        if not isinstance(label, str) or label.encode() not in _TAG_KINDS:
            raise ConfigurationError(f'command label must be {COMMAND_STAMP_LABEL!r} or {HOLD_STAMP_LABEL!r}, '
                                     f'got {label!r}')
        if not isinstance(joints, int) or isinstance(joints, bool) or joints < 1:
            raise ConfigurationError(f'a command holds one effort per joint: joints must be an int >= 1, '
                                     f'got {joints!r}')
        super().__init__()
        self.joints, self.label = joints, label
        msg = Float64MultiArray(data=[0.0] * joints)
        msg.layout.dim = [MultiArrayDimension(label=label + '0' * _STAMP_DIGITS, size=joints, stride=joints)]
        template = Template(msg)
        tree = template.tree
        digits = template.offset(tree['layout']['dim'][0]['label'] + 1) + len(label.encode())
        self._fill = template.writer([(digits, f'{_STAMP_DIGITS}s'), tree['data']])

    def write(self, ns: int, efforts) -> bytes:
        """The serialized command: ``efforts`` (one per joint) answering the state stamped ``ns``."""
        try:
            if not 0 <= ns < _TAG_LIMIT:
                raise ValueError(f'the label holds stamps of 0 to {_STAMP_DIGITS} digits')
            return self._fill((b'%019d' % ns,), efforts)
        except (struct.error, TypeError, ValueError) as error:
            raise UnwritableError(f'command of {self.joints} efforts at stamp {ns!r}: {error}') from None

    def _reading(self, tree, values):
        dims = tree['layout']['dim']
        label = dims[0]['label'] + 1 if dims and values[dims[0]['label']] else None  # its bytes (none when empty)
        return tuple_getter(tree['data']), label

    def read(self, raw: bytes):
        """(data, tag) of the serialized command: data as a tuple, tag ('answer' or 'hold', stamp ns) or None."""
        found = self._layout_of(raw)
        if found is None:
            return self.read_message(self._deserialize(raw))
        (data, label), values = found[0].reading, found[1]
        return data(values), (None if label is None else _command_tag(values[label]))

    @staticmethod
    def read_message(msg):
        """``read`` for a Float64MultiArray message."""
        dims = msg.layout.dim
        return tuple(msg.data), (_command_tag(dims[0].label.encode('utf-8', 'replace')) if dims else None)


class ClockCodec(_Codec):
    """rosgraph_msgs/Clock."""

    message_class = Clock

    def __init__(self):
        super().__init__()
        template = Template(Clock())
        clock = template.tree['clock']
        self._fill = template.writer([[clock['sec'], clock['nanosec']]])

    def write(self, ns: int) -> bytes:
        """The serialized tick at time ``ns``."""
        try:
            return self._fill(divmod(ns, NS_PER_S))
        except (struct.error, TypeError, ValueError) as error:
            raise UnwritableError(f'Clock at {ns!r}: {error}') from None

    def _reading(self, tree, values):
        return None

    def read(self, raw: bytes) -> int:
        """The time of the serialized tick (ns)."""
        found = self._layout_of(raw)
        if found is None:
            return self.read_message(self._deserialize(raw))
        values = found[1]
        return values[_SEC] * NS_PER_S + values[_NANOSEC]

    @staticmethod
    def read_message(msg) -> int:
        """``read`` for a Clock message."""
        return time_ns(msg.clock)
