"""The loop's messages to and from their serialized bytes: one codec per message type, any number of joints."""

from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import MultiDOFJointTrajectory

from fc_impedance.core.errors import FcImpedanceError
from fc_impedance.nodes.messages import (
    HOLD_STAMP_LABEL,
    ClockWriter,
    CommandWriter,
    InvalidMessageError,
    JointStateReader,
    JointStateScreen,
    JointStateVectorWriter,
    PoseReferenceWriter,
    ReferenceScreen,
    WrenchVectorWriter,
    read_clock_ns,
    read_pose_reference,
    read_serialized_command,
    read_wrench_vector,
)

__all__ = ['ClockCodec', 'CommandCodec', 'JointStateCodec', 'ReferenceCodec', 'WrenchCodec', 'InvalidMessageError',
           'HOLD_STAMP_LABEL']


class JointStateCodec:
    def __init__(self, joint_names, allow_extra_joints: bool = True):
        self.joint_names = tuple(joint_names)
        self._writer = JointStateVectorWriter(self.joint_names)
        self._screen = JointStateScreen(self.joint_names, allow_extra_joints)
        self._reader = JointStateReader(self.joint_names, allow_extra_joints)

    @property
    def allow_extra_joints(self) -> bool:
        return self._reader.allow_extra_joints

    @allow_extra_joints.setter
    def allow_extra_joints(self, value: bool) -> None:
        self._reader.allow_extra_joints = value
        self._screen = JointStateScreen(self.joint_names, value)

    def write(self, ns, position, velocity, effort) -> bytes:
        return self._writer.fill(ns, position, velocity, effort)

    def names_present(self, raw: bytes) -> str:
        count = self._screen.names_present(raw)
        return 'none' if count == 0 else ('all' if count == self._screen.all_names else 'some')

    def stamp_ns(self, raw: bytes) -> int:
        return self._screen.stamp_ns(raw)

    def read(self, raw: bytes):
        state = self._screen.read(raw)
        if state is not None:
            return state
        try:
            msg = deserialize_message(raw, JointState)
        except Exception as error:  # noqa: BLE001 - rclpy raises several types for bytes it cannot read
            raise InvalidMessageError('unreadable', f'cannot read the joint state: {error}') from None
        return self.read_message(msg)

    def read_message(self, msg):
        return self._reader.read_checked_vectors(msg)


class ReferenceCodec:
    def __init__(self, frame_id: str):
        self._writer = PoseReferenceWriter(frame_id)
        self._screen = ReferenceScreen()

    def write(self, ns, position, quaternion, velocity, acceleration) -> bytes:
        return self._writer.fill(ns, position, quaternion, velocity, acceleration)

    def read(self, raw: bytes):
        values = self._screen.read(raw)
        if values is not None:
            ns, position, quaternion, velocity, acceleration = values
            return ns, self._screen.frame_id, position, quaternion, velocity, acceleration
        try:
            msg = deserialize_message(raw, MultiDOFJointTrajectory)
        except Exception as error:  # noqa: BLE001
            raise InvalidMessageError('unreadable', f'cannot read the reference: {error}') from None
        try:
            self._screen.learn(msg, raw)
        except FcImpedanceError:
            pass  # not a one-point reference: refused below with the reason
        return self.read_message(msg)

    @staticmethod
    def read_message(msg):
        try:
            ns, position, quaternion, velocity, acceleration = read_pose_reference(msg)
        except FcImpedanceError as error:
            raise InvalidMessageError('shape', str(error)) from None
        return ns, msg.header.frame_id, position, quaternion, velocity, acceleration


class WrenchCodec:
    def __init__(self, frame_id: str):
        self._writer = WrenchVectorWriter(frame_id)

    def write(self, ns, force, torque=(0.0, 0.0, 0.0)) -> bytes:
        return self._writer.fill(ns, force, torque)

    @staticmethod
    def read_message(msg):
        return read_wrench_vector(msg)


class CommandCodec:
    def __init__(self, joints: int, label: str | None = None):
        self._writer = CommandWriter(joints) if label is None else CommandWriter(joints, label)

    def write(self, ns, efforts) -> bytes:
        return self._writer.fill(ns, efforts)

    @staticmethod
    def read(raw: bytes):
        return read_serialized_command(raw)


class ClockCodec:
    def __init__(self):
        self._writer = ClockWriter()

    def write(self, ns) -> bytes:
        return self._writer.fill(ns)

    @staticmethod
    def read(raw: bytes):
        return read_clock_ns(raw)
