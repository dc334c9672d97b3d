"""CDR bytes <-> one flat tuple, by a single walk over a message type's schema.

The layout walked, and assumed nowhere else (XCDR1, as rclpy and Fast DDS write it on Jazzy):

- 4 bytes of encapsulation: the representation id big endian in bytes 0-1, 0x0001 = plain CDR, little endian; then
  2 option bytes, ignored (rclpy ignores them too). Nothing else is walked (0x0000 big endian, XCDR2's 0x0006/0x0007,
  parameter lists...): ``walk`` returns None and the codecs hand such bytes to rclpy's ``deserialize_message``.
- Then the payload. Each primitive is aligned to its own size (int32 and uint32 to 4, float64 to 8) counted from
  the payload start (byte 4, not byte 0); the bytes skipped are padding of unspecified content (rclpy leaves them
  uninitialised), so they are never compared nor read.
- A nested message is its fields in declaration order, with no alignment or padding of its own.
- A string is a uint32 length that counts a terminating NUL, then that many bytes; rclpy reads it as the bytes up
  to the first NUL (or all of them), decoded as UTF-8 with replacement characters, and length 0 as ''.
- A sequence is a uint32 count, then the elements, the first aligned to the element's size (nothing is aligned for
  a count of 0).
- Bytes after the message are ignored (rclpy's own serialisation leaves a few).

A walk yields one struct format from byte 0 ('2s2x' for the encapsulation, then the payload with 'x' over each
padding), so ``Struct.unpack_from(raw)`` gives every field as one flat tuple (numbers, string lengths, string bytes,
sequence counts), plus a tree of the message's shape (a dict per message, a list per sequence) whose leaves index
that tuple. Every offset the walk computes follows from the length and count words read before it, so a message
whose encapsulation id and length/count words equal another's has the same layout (the first word that differed
would lie at an offset both walks share). That tuple of words is a layout's key: the codecs keep the layouts of the
last few senders and read their next messages with one ``unpack_from`` and one key compare. Bytes that end before
the message does are refused (``CdrError``): rclpy cannot read them either, except where a count inside a nested
message exceeds the bytes left, which Jazzy's rclpy reads as an empty sequence before carrying on from the wrong
offset (its C type support drops the nested failure): a misreading the walk refuses.
"""

import importlib
import struct
from functools import cache
from operator import itemgetter

from rclpy.serialization import serialize_message
from rosidl_parser.definition import BasicType, NamespacedType, UnboundedSequence, UnboundedString

from fc_impedance.core.errors import FcImpedanceError

#: Encapsulation id of plain little-endian CDR, as the first two bytes of a serialized message.
CDR_LE = b'\x00\x01'
#: The payload (where alignment is counted from) starts after the 4-byte encapsulation.
PAYLOAD_START = 4
STRING = 'string'
_CODES = {'int32': 'i', 'uint32': 'I', 'double': 'd'}
_SIZES = {'i': 4, 'I': 4, 'd': 8}


class CdrError(FcImpedanceError):
    """Bytes that cannot hold the message they are read as (too short for its lengths and counts), or a message
    type the walk does not know."""


@cache
def schema_of(message_class):
    """The walk's schema of a message class: ``'i'``, ``'I'``, ``'d'``, ``STRING``, ``('seq', element)`` or
    ``('msg', class name, ((field, schema), ...))``, from rclpy's own type description (SLOT_TYPES)."""
    fields = tuple((name, _schema_of_type(slot, f'{message_class.__name__}.{name}'))
                   for name, slot in zip(message_class.get_fields_and_field_types(), message_class.SLOT_TYPES,
                                         strict=True))
    return ('msg', message_class.__name__, fields)


def _schema_of_type(slot, where):
    if isinstance(slot, BasicType) and slot.typename in _CODES:
        return _CODES[slot.typename]
    if isinstance(slot, UnboundedString):
        return STRING
    if isinstance(slot, UnboundedSequence):
        return ('seq', _schema_of_type(slot.value_type, where))
    if isinstance(slot, NamespacedType):
        module = importlib.import_module('.'.join(slot.namespaces))
        return schema_of(getattr(module, slot.name))
    raise CdrError(f'{where}: the CDR walk knows int32, uint32, float64, strings, unbounded sequences and nested '
                   f'messages, not {type(slot).__name__} {getattr(slot, "typename", "")}'.rstrip())


class Walk:
    """One message's layout: ``struct`` unpacks the whole message into ``values``; ``tree`` has the message's shape
    with indices into ``values`` as leaves (a string's leaf indexes its length word; its bytes, if any, follow);
    ``words`` are the indices of the length and count words (with index 0, the encapsulation id), ``strings`` those
    of the strings' bytes; ``fmt`` the struct format's pieces."""

    __slots__ = ('struct', 'values', 'tree', 'words', 'strings', 'fmt')


_WORD = struct.Struct('<I').unpack_from
_PADS = [f'{pad}x' for pad in range(8)]


class _Walker:
    """The walk's state: where it is in the bytes, the format so far, how many items it holds."""

    __slots__ = ('raw', 'end', 'offset', 'items', 'fmt', 'words', 'strings')

    def __init__(self, raw):
        self.raw, self.end, self.offset, self.items = raw, len(raw), PAYLOAD_START, 1
        self.fmt, self.words, self.strings = ['2s2x'], [0], []

    def _place(self, code: str, size: int, count: int = 1) -> int:
        """Index of the first of ``count`` items of ``size`` bytes, aligned to their size, placed next."""
        offset = self.offset
        start = offset + (PAYLOAD_START - offset) % size
        stop = start + size * count
        if stop > self.end:
            raise CdrError(f'{count} x {code} at byte {start} run past the end of the {self.end} bytes')
        if start != offset:
            self.fmt.append(_PADS[start - offset])
        self.fmt.append(code if count == 1 else f'{count}{code}')
        self.offset = stop
        first = self.items
        self.items = first + count
        return first

    def word(self):
        """(index, value) of a string length or sequence count."""
        index = self._place('I', 4)
        self.words.append(index)
        return index, _WORD(self.raw, self.offset - 4)[0]

    def strings_of(self, count: int):
        """Leaves of ``count`` strings (each: a length word, then that many bytes unaligned)."""
        raw, end, fmt, words, strings = self.raw, self.end, self.fmt, self.words, self.strings
        offset, items, leaves = self.offset, self.items, []
        for _ in range(count):
            pad = (PAYLOAD_START - offset) % 4
            start = offset + pad
            if start + 4 > end:
                raise CdrError(f'a string length at byte {start} runs past the end of the {end} bytes')
            length = _WORD(raw, start)[0]
            offset = start + 4 + length
            if offset > end:
                raise CdrError(f'a string of {length} bytes at byte {start + 4} runs past the end of the {end} bytes')
            if pad:
                fmt.append(_PADS[pad])
            fmt.append('I')
            words.append(items)
            leaves.append(items)
            if length:
                fmt.append(f'{length}s')
                strings.append(items + 1)
                items += 2
            else:
                items += 1
        self.offset, self.items = offset, items
        return leaves

    def value(self, schema):
        if isinstance(schema, str):
            return self.strings_of(1)[0] if schema == STRING else self._place(schema, _SIZES[schema])
        if schema[0] == 'seq':
            _, count = self.word()
            element = schema[1]
            if element == STRING:
                return self.strings_of(count)
            if element in _SIZES:
                if not count:
                    return []
                first = self._place(element, _SIZES[element], count)
                return list(range(first, first + count))
            return [self.value(element) for _ in range(count)]  # (a bogus count ends at the bytes' end: >= 4 each)
        return {name: self.value(field) for name, field in schema[2]}


def walk(schema, raw: bytes):
    """The layout of ``raw`` read as ``schema``; None unless it is little-endian CDR (module docstring); CdrError if
    the bytes end before the message does."""
    if raw[:2] != CDR_LE or len(raw) < PAYLOAD_START:
        return None
    walker = _Walker(raw)
    result = Walk()
    result.tree = walker.value(schema)
    result.fmt = walker.fmt
    result.struct = struct.Struct('<' + ''.join(walker.fmt))
    result.values = result.struct.unpack_from(raw)
    result.words, result.strings = walker.words, walker.strings
    return result


def _items(fmt):
    """(byte offset, struct code) of each item of a walk's format pieces."""
    offset, items = 0, []
    for piece in ('2s', '2x', *fmt[1:]):
        code, count = piece[-1], int(piece[:-1] or 1)
        if code == 'x':
            offset += count
        elif code == 's':
            items.append((offset, piece))
            offset += count
        else:
            size = _SIZES[code]
            items.extend((offset + size * i, code) for i in range(count))
            offset += size * count
    return items


def text(values, leaf) -> str:
    """The string at ``leaf`` as rclpy reads it: up to the first NUL, UTF-8 with replacement characters."""
    return values[leaf + 1].partition(b'\0')[0].decode('utf-8', 'replace') if values[leaf] else ''


def tuple_getter(indices):
    """A C-level ``values -> tuple(values[i] for i in indices)`` (a slice when the indices are consecutive)."""
    indices = list(indices)
    if not indices or indices == list(range(indices[0], indices[0] + len(indices))):
        start = indices[0] if indices else 0
        return itemgetter(slice(start, start + len(indices)))
    return itemgetter(*indices)


class Layout:
    """A walked message's layout, to recognise the same sender's next messages: ``key`` is the tuple of its length
    and count words (and of the strings the codec holds fixed); ``reading`` is what the codec made of it."""

    __slots__ = ('size', 'unpack', 'key_of', 'key', 'reading')

    def __init__(self, walked: Walk, fixed_strings=True):
        keys = walked.words + walked.strings if fixed_strings else walked.words
        self.size = walked.struct.size
        self.unpack = walked.struct.unpack_from
        self.key_of = tuple_getter(sorted(keys))
        self.key = self.key_of(walked.values)
        self.reading = None


class LayoutCache:
    """The layouts of the last few senders, newest first."""

    def __init__(self, capacity: int = 4):
        self._capacity = capacity
        self._layouts = []

    def find(self, raw: bytes):
        """(layout, values) of bytes laid out as a known layout, else None."""
        size = len(raw)
        for layout in self._layouts:
            if size >= layout.size:
                values = layout.unpack(raw)
                if layout.key_of(values) == layout.key:
                    return layout, values
        return None

    def add(self, layout: Layout) -> None:
        self._layouts.insert(0, layout)
        del self._layouts[self._capacity:]

    def clear(self) -> None:
        self._layouts.clear()


class Template:
    """A message serialised once by rclpy, whose numbers the writers then overwrite in place.

    The walk locates every field; the bytes kept are rclpy's with the padding zeroed and the trailing bytes dropped,
    so equal messages serialise to equal bytes in every process.
    """

    def __init__(self, msg):
        walked = walk(schema_of(type(msg)), serialize_message(msg))
        if walked is None:
            raise CdrError(f'rclpy did not serialise {type(msg).__name__} as little-endian CDR')
        self.tree, self.values = walked.tree, walked.values
        self._offsets, self._codes = zip(*_items(walked.fmt), strict=True)
        self._buffer = bytearray(walked.struct.pack(*walked.values))

    def offset(self, index: int) -> int:
        """Byte offset of the field ``values[index]``."""
        return self._offsets[index]

    def writer(self, groups):
        """``fill(*values) -> bytes`` writing one tuple of values per group, a group being the indices of adjacent
        fields (e.g. a stamp's sec and nanosec, or a sequence of doubles) or an explicit (byte offset, struct code)."""
        packers = []
        for group in groups:
            if isinstance(group, tuple):
                offset, fmt = group
            else:
                offset, fmt = self._offsets[group[0]], ''
                for index in group:
                    if self._offsets[index] != offset + struct.calcsize('<' + fmt):
                        raise CdrError(f'fields {list(group)} are not adjacent in the serialization')
                    fmt += self._codes[index]
            packers.append((struct.Struct('<' + fmt).pack_into, offset))
        buffer = self._buffer

        def fill(*values) -> bytes:
            for (pack_into, offset), group_values in zip(packers, values, strict=True):
                pack_into(buffer, offset, *group_values)
            return bytes(buffer)
        return fill
