"""The messages of lockstep pacing (fc_sim.core.pacing): a pacer's acknowledgement, and the stamps a pacer reads from
the loop's serialized messages (the recorder takes them raw and decodes nothing).

Progress: sensor_msgs/TimeReference, ``source`` the pacer's node name, ``time_ref`` the stamp of the latest step every
stream it paces has delivered (-1 ns: nothing yet), ``header.frame_id`` 'taken', or 'released' when the pacer stops
pacing.
"""

import struct

from sensor_msgs.msg import TimeReference

from fc_impedance.core.stamps import NS_PER_S
from fc_impedance.nodes.wire import time_ns
from fc_impedance.nodes.wire.cdr import Template
from fc_impedance.nodes.wire.message_codecs import _command_tag

PROGRESS_TAKEN, PROGRESS_RELEASED = 'taken', 'released'


_STAMP_LE, _STAMP_BE = struct.Struct('<4xiI').unpack_from, struct.Struct('>4xiI').unpack_from


def read_header_stamp_ns(raw: bytes):
    """The time (ns) a serialized message begins with: the header stamp of JointState, WrenchStamped and
    MultiDOFJointTrajectory, the clock of rosgraph_msgs/Clock. None if the bytes are too short to hold one or are not
    CDR."""
    if len(raw) < 12 or raw[0] != 0 or raw[1] > 1:
        return None
    sec, nanosec = (_STAMP_LE if raw[1] else _STAMP_BE)(raw)
    return sec * NS_PER_S + nanosec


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
        self._fills = {}
        for released in (False, True):
            template = Template(progress_message(source, 0, released))
            time_ref = template.tree['time_ref']
            self._fills[released] = template.writer([[time_ref['sec'], time_ref['nanosec']]])

    def fill(self, stamp: int, released: bool = False) -> bytes:
        return self._fills[released](divmod(stamp, NS_PER_S))


def read_progress(message):
    """(source, stamp ns, released) of a pacer's acknowledgement."""
    return message.source, time_ns(message.time_ref), message.header.frame_id == PROGRESS_RELEASED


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
    return _command_tag(bytes(raw[12:11 + length]))


