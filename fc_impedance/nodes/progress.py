"""The messages of lockstep pacing (fc_sim.core.pacing): a pacer's acknowledgement, and the stamps a pacer reads from
the loop's serialized messages (the recorder takes them raw and decodes nothing).

Progress: sensor_msgs/TimeReference, ``source`` the pacer's node name, ``time_ref`` the stamp of the latest step every
stream it paces has delivered (-1 ns: nothing yet), ``header.frame_id`` 'taken', or 'released' when the pacer stops
pacing.
"""

import struct

from sensor_msgs.msg import TimeReference

from fc_impedance.nodes.messages import (
    NS_PER_S,
    SerializedTemplate,
    _command_tag,
    _serialized_stamp_ns,
    _stamp_setter,
    stamp_ns,
)

PROGRESS_TAKEN, PROGRESS_RELEASED = 'taken', 'released'


def read_header_stamp_ns(raw: bytes):
    """The header stamp (ns) of a serialized message that begins with a std_msgs/Header (JointState, WrenchStamped,
    MultiDOFJointTrajectory), or None if the bytes are too short to hold one."""
    return _serialized_stamp_ns(raw) if len(raw) >= 12 else None


def progress_message(source: str, stamp: int, released: bool = False) -> TimeReference:
    """A pacer's acknowledgement: ``source`` has taken every paced stream up to ``stamp`` (ns; or stops pacing)."""
    message = TimeReference(source=source)
    message.header.frame_id = PROGRESS_RELEASED if released else PROGRESS_TAKEN
    message.time_ref.sec, message.time_ref.nanosec = divmod(stamp, NS_PER_S)
    return message


class ProgressWriter:
    """``progress_message`` serialized from a template (1.8 against 18 us here: one every few steps, on the
    recorder's path)."""

    def __init__(self, source: str):
        self._templates = {}
        for released in (False, True):
            msg = progress_message(source, 0, released)
            self._templates[released] = SerializedTemplate(msg, [('iI', _stamp_setter(msg.time_ref))])

    def fill(self, stamp: int, released: bool = False) -> bytes:
        return self._templates[released].fill(divmod(stamp, NS_PER_S))


def read_progress(message):
    """(source, stamp ns, released) of a pacer's acknowledgement."""
    return message.source, stamp_ns(message.time_ref), message.header.frame_id == PROGRESS_RELEASED


_TWO_WORDS_LE, _TWO_WORDS_BE = struct.Struct('<II'), struct.Struct('>II')


def read_serialized_command_tag(raw: bytes):
    """The tag of a serialized Float64MultiArray (``read_serialized_command``'s second value) without reading the
    efforts: its first dimension's label, which comes first in the message. None if untagged or cut short."""
    if len(raw) < 12:
        return None
    dims, length = (_TWO_WORDS_LE if raw[1] & 1 else _TWO_WORDS_BE).unpack_from(raw, 4)
    if not dims:
        return None
    if 12 + length > len(raw) or length < 1:
        return None
    return _command_tag(raw[12:11 + length].decode('utf-8', errors='replace'))


