"""The loop's messages from and to CDR bytes: one codec per message type (message_codecs), one mechanism (cdr)."""

from fc_impedance.nodes.wire.message_codecs import (
    COMMAND_STAMP_LABEL,
    HOLD_STAMP_LABEL,
    REFERENCE_JOINT,
    WORLD_FRAME,
    ClockCodec,
    CommandCodec,
    InvalidMessageError,
    JointStateCodec,
    ReferenceCodec,
    UnwritableError,
    WrenchCodec,
    time_ns,
)

__all__ = ['COMMAND_STAMP_LABEL', 'HOLD_STAMP_LABEL', 'REFERENCE_JOINT', 'WORLD_FRAME', 'ClockCodec', 'CommandCodec',
           'InvalidMessageError', 'JointStateCodec', 'ReferenceCodec', 'UnwritableError', 'WrenchCodec', 'time_ns']
