"""The JointState codec and the CDR walk under it, against rclpy's own serialization.

Every reading from bytes is compared, bit for bit, with what rclpy's ``deserialize_message`` makes of the same bytes
(the expected refusals worked out here from rclpy's message, not by the codec): random messages of 0 to 12 joints,
names in any order, unicode and empty names, extra joints, NaN/inf/-0.0/subnormal values, empty sequences; bytes in
another encoding or with other padding; truncated and corrupted bytes; and senders whose layout changes.
"""

import math
import random
import struct

import pytest
from cdr_oracle import NAME_POOL, canon, encode, outcome, random_double, random_doubles, random_frame, random_stamp
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import JointState

from fc_impedance.core.errors import ConfigurationError, FcImpedanceError
from fc_impedance.nodes.wire import InvalidMessageError, JointStateCodec, UnwritableError, message_codecs
from fc_impedance.nodes.wire.cdr import CdrError, schema_of, walk

SEED = 20240616


def expected_state(msg, ours, allow_extra=True, effort=False):
    """What the loop must make of a JointState rclpy read: the reading, or ('refused', kind)."""
    names = list(msg.name)
    present = [name for name in ours if name in names]
    if not present:
        return ('refused', 'foreign')
    if len(present) < len(ours):
        return ('refused', 'partial')
    if len(set(names)) < len(names) or (not allow_extra and set(names) - set(ours)):
        return ('refused', 'names')
    if effort:
        if len(msg.effort) != len(names):
            return ('refused', 'length')
        return canon(tuple(msg.effort[names.index(name)] for name in ours))
    if len(msg.position) != len(names) or len(msg.velocity) != len(names):
        return ('refused', 'length')
    q = tuple(msg.position[names.index(name)] for name in ours)
    dq = tuple(msg.velocity[names.index(name)] for name in ours)
    if not all(math.isfinite(x) for x in q + dq):
        return ('refused', 'non_finite')
    return canon((msg.header.stamp.sec * 10 ** 9 + msg.header.stamp.nanosec, q, dq))


def expected_from_bytes(raw, ours, allow_extra=True, effort=False):
    try:
        msg = deserialize_message(raw, JointState)
    except Exception:  # noqa: BLE001 - whatever rclpy raises for bytes it cannot read
        return ('refused', 'unreadable')
    return expected_state(msg, ours, allow_extra, effort)


def random_state(rng, ours):
    """A JointState holding all, some or none of ``ours`` among other names, of mostly consistent lengths."""
    pick = rng.random()
    names = list(ours) if pick < 0.6 else rng.sample(ours, rng.randint(0, len(ours))) if pick < 0.8 else []
    names += rng.sample([n for n in NAME_POOL if n not in ours], rng.randint(0, 3))
    if rng.random() < 0.05 and names:
        names.append(rng.choice(names))  # a repeated name
    rng.shuffle(names)
    names = names[:12]
    count = len(names)
    lengths = [count, count, rng.choice([count, 0])]
    if rng.random() < 0.1:
        lengths[rng.randrange(3)] = rng.randint(0, 13)
    msg = JointState(name=names, position=random_doubles(rng, lengths[0]), velocity=random_doubles(rng, lengths[1]),
                     effort=random_doubles(rng, lengths[2]))
    msg.header.stamp.sec, msg.header.stamp.nanosec = random_stamp(rng)
    msg.header.frame_id = random_frame(rng)
    return msg


def random_ours(rng):
    return rng.sample([n for n in NAME_POOL if n], rng.randint(1, 7))


def test_random_states_read_as_rclpy_reads_them():
    rng = random.Random(SEED)
    checked = {'refused': 0, 'read': 0}
    for _ in range(60):
        ours = random_ours(rng)
        allow_extra = rng.random() < 0.7
        codec = JointStateCodec(ours, allow_extra_joints=allow_extra)
        for _ in range(10):
            msg = random_state(rng, ours)
            raw = serialize_message(msg)
            want = expected_state(deserialize_message(raw, JointState), ours, allow_extra)
            assert outcome(codec.read, raw) == want, (ours, msg)
            assert outcome(codec.read, raw) == want  # a second time: from the layout now cached
            assert outcome(codec.read_message, deserialize_message(raw, JointState)) == want
            want_effort = expected_state(deserialize_message(raw, JointState), ours, allow_extra, effort=True)
            assert outcome(codec.read_effort, raw) == want_effort
            assert outcome(codec.read_effort_message, deserialize_message(raw, JointState)) == want_effort
            checked['refused' if want[0] == 'refused' else 'read'] += 1
    assert min(checked.values()) > 100  # both outcomes drawn often


def test_other_encodings_and_padding_go_the_right_way():
    """Big endian goes to rclpy; another serializer's padding (here 0xAB, rclpy's own is uninitialised) and bytes
    after the message change nothing; each reads as rclpy reads the same bytes."""
    rng = random.Random(SEED + 1)
    for _ in range(150):
        ours = random_ours(rng)
        codec = JointStateCodec(ours)
        msg = random_state(rng, ours)
        want = expected_state(msg, ours)
        for raw in (encode(msg, little=False), encode(msg, pad=b'\xab'), serialize_message(msg) + b'\xff' * 9):
            assert expected_from_bytes(raw, ours) == want  # the oracle's bytes are what rclpy reads as msg
            assert outcome(codec.read, raw) == want
            assert codec.stamp_ns(raw) == msg.header.stamp.sec * 10 ** 9 + msg.header.stamp.nanosec


def test_big_endian_is_never_walked():
    msg = JointState(name=['a'], position=[1.5], velocity=[2.5])
    assert walk(schema_of(JointState), encode(msg, little=False)) is None
    assert walk(schema_of(JointState), encode(msg)) is not None


def test_truncated_bytes_are_refused_as_rclpy_refuses_them():
    rng = random.Random(SEED + 2)
    for _ in range(40):
        ours = random_ours(rng)
        codec = JointStateCodec(ours)
        msg = random_state(rng, ours)
        raw = encode(msg)
        if rng.random() < 0.5:  # sometimes with its layout cached
            outcome(codec.read, serialize_message(msg))
        for end in range(len(raw)):
            cut = raw[:end]
            assert expected_from_bytes(cut, ours) == ('refused', 'unreadable')
            assert outcome(codec.read, cut) == ('refused', 'unreadable'), end
            assert codec.names_present(cut) in ('none', 'some')


def test_corrupted_bytes_read_as_rclpy_reads_them_or_are_refused():
    """Random bytes overwritten (lengths, counts, strings, numbers, padding, the encapsulation): never a reading
    rclpy would not give."""
    rng = random.Random(SEED + 3)
    kinds = set()
    for _ in range(1500):
        ours = random_ours(rng)
        codec = JointStateCodec(ours)
        msg = random_state(rng, ours)
        raw = bytearray(serialize_message(msg))
        if rng.random() < 0.5:
            outcome(codec.read, bytes(raw))
        for _ in range(rng.randint(1, 3)):
            raw[rng.randrange(len(raw))] = rng.choice([0, 1, 0xFF, 0x80, rng.randrange(256)])
        raw = bytes(raw)
        want = expected_from_bytes(raw, ours)
        assert outcome(codec.read, raw) == want
        kinds.add(want[1] if want[0] == 'refused' else 'read')
    assert {'read', 'unreadable', 'foreign'} <= kinds


def test_strings_are_read_as_rclpy_reads_them():
    """rclpy cuts a string at its first NUL, reads invalid UTF-8 as U+FFFD and a length of 0 as '': so must the
    walk, for the names to match."""
    codec = JointStateCodec(['ab', 'c'])

    def state(names):  # names as raw CDR strings (length word, bytes), then 0, 1, 2... as positions and velocities
        raw = bytearray(b'\x00\x01\x00\x00' + struct.pack('<iII', 1, 2, 1) + b'\0' * 4 + struct.pack('<I', len(names)))
        for length, data in names:
            raw += struct.pack('<I', length) + data + b'\0' * (-len(data) % 4)
        for _ in range(2):
            raw += struct.pack('<I', len(names))
            raw += b'\0' * (-(len(raw) - 4) % 8) + struct.pack(f'<{len(names)}d', *range(len(names)))
        return bytes(raw + struct.pack('<I', 0))
    cases = [[(3, b'ab\0'), (2, b'c\0')], [(5, b'ab\0zz'), (2, b'c\0')], [(2, b'ab'), (1, b'c')],
             [(3, b'a\xff\0'), (2, b'c\0')], [(0, b''), (3, b'ab\0'), (2, b'c\0')], [(4, b'ab\0\0'), (2, b'c\0')]]
    for names in cases:
        raw = state(names)
        read_back = deserialize_message(raw, JointState)  # (the equipment: bytes rclpy reads whole)
        assert len(read_back.name) == len(names) and list(read_back.velocity) == list(range(len(names)))
        assert outcome(codec.read, raw) == expected_from_bytes(raw, ['ab', 'c']), names
        read_names = deserialize_message(raw, JointState).name
        assert codec.names_present(raw) == ('all' if {'ab', 'c'} <= set(read_names) else 'some'), names


def test_the_layout_is_walked_once_per_sender_and_again_when_it_changes(monkeypatch):
    walks = []
    real_walk = message_codecs.walk
    monkeypatch.setattr(message_codecs, 'walk', lambda schema, raw: walks.append(1) or real_walk(schema, raw))
    codec = JointStateCodec(['j1', 'j2'])
    rng = random.Random(SEED + 4)

    def sent(names, frame='base', efforts=None):
        msg = JointState(name=names, position=random_doubles(rng, len(names)),
                         velocity=[rng.uniform(-1, 1) for _ in names], effort=efforts or [])
        msg.header.frame_id = frame
        msg.header.stamp.sec = rng.randint(0, 100)
        return serialize_message(msg)
    for _ in range(50):  # one sender: one walk, whatever its values
        raw = sent(['j1', 'j2', 'x'])
        assert outcome(codec.read, raw) == expected_from_bytes(raw, ['j1', 'j2'])
    assert len(walks) == 1
    # Each change of layout reads right: names swapped (same lengths), a frame of the same length, efforts added,
    # a joint renamed to a name of the same length, the first layout again.
    changes = [sent(['j2', 'j1', 'x']), sent(['j2', 'j1', 'x'], frame='bash'), sent(['j3', 'j1', 'y']),
               sent(['j1', 'j2', 'x']), sent(['j2', 'j1', 'x'], efforts=[1.0]), sent(['j2', 'j1', 'y'])]
    for raw in changes:
        assert outcome(codec.read, raw) == expected_from_bytes(raw, ['j1', 'j2'])
    assert len(walks) == 1 + 5  # the first layout, met again, was still cached


def test_refused_layouts_do_not_push_the_state_source_out(monkeypatch):
    codec = JointStateCodec(['j1', 'j2'])
    ours = serialize_message(JointState(name=['j1', 'j2'], position=[1.0, 2.0], velocity=[3.0, 4.0]))
    codec.read(ours)
    walks = []
    real_walk = message_codecs.walk
    monkeypatch.setattr(message_codecs, 'walk', lambda schema, raw: walks.append(1) or real_walk(schema, raw))
    for count in range(1, 20):  # another broadcaster's many layouts
        raw = serialize_message(JointState(name=[f'g{i}' for i in range(count)], position=[0.0] * count))
        with pytest.raises(InvalidMessageError) as refused:
            codec.read(raw)
        assert refused.value.kind == 'foreign'
    walks.clear()
    assert codec.read(ours) == (0, (1.0, 2.0), (3.0, 4.0)) and not walks


def test_names_present_tells_what_read_will_find():
    rng = random.Random(SEED + 5)
    seen = set()
    for _ in range(400):
        ours = random_ours(rng)
        codec = JointStateCodec(ours)
        msg = random_state(rng, ours)
        raw = serialize_message(msg)
        names = list(deserialize_message(raw, JointState).name)
        count = sum(name in names for name in ours)
        want = 'none' if not count else 'all' if count == len(ours) else 'some'
        for _ in range(3):  # unknown layout, then (for 'none', after a second one alike) a known one
            assert codec.names_present(raw) == want
            # big endian: 'some' (read in full) unless not even the bytes of our names are there
            assert codec.names_present(encode(msg, little=False)) in ({'none', 'some'} if want == 'none' else {'some'})
        seen.add(want)
    assert seen == {'none', 'some', 'all'}
    codec = JointStateCodec(['joint1'])  # a name inside another: the byte search passes it, the walk does not
    assert codec.names_present(serialize_message(JointState(name=['joint10']))) == 'none'


def test_allow_extra_joints_is_judged_anew_when_changed():
    codec = JointStateCodec(['j1', 'j2'])
    raw = serialize_message(JointState(name=['j1', 'x', 'j2'], position=[1.0, 2.0, 3.0], velocity=[4.0, 5.0, 6.0]))
    assert codec.read(raw) == (0, (1.0, 3.0), (4.0, 6.0))
    codec.allow_extra_joints = False
    with pytest.raises(InvalidMessageError) as refused:
        codec.read(raw)
    assert refused.value.kind == 'names' and 'unknown joint(s) x' in str(refused.value)
    with pytest.raises(InvalidMessageError):
        codec.read_message(deserialize_message(raw, JointState))
    codec.allow_extra_joints = True
    assert codec.read(raw) == (0, (1.0, 3.0), (4.0, 6.0))


def test_writes_are_rclpy_messages_bit_for_bit_with_zero_padding():
    rng = random.Random(SEED + 6)
    for _ in range(200):
        names = rng.sample(NAME_POOL, rng.randint(1, 12)) if rng.random() < 0.9 else ['only']
        codec = JointStateCodec(names)
        sec, nanosec = random_stamp(rng)
        nanosec %= 10 ** 9
        q, dq, tau = (random_doubles(rng, len(names)) for _ in range(3))
        raw = codec.write(sec * 10 ** 9 + nanosec, q, dq, tau)
        msg = JointState(name=names, position=q, velocity=dq, effort=tau)
        msg.header.stamp.sec, msg.header.stamp.nanosec = sec, nanosec
        assert raw == encode(msg)  # the CDR of that message, padding zeroed, nothing after it
        back = deserialize_message(raw, JointState)
        assert canon((back.header.stamp.sec, back.header.stamp.nanosec, list(back.name), list(back.position),
                      list(back.velocity), list(back.effort))) == canon((sec, nanosec, names, q, dq, tau))
    assert JointStateCodec(['a', 'b']).write(5, [1, 2], [3, 4], [5, 6]) == JointStateCodec(['a', 'b']).write(
        5, (1.0, 2.0), (3.0, 4.0), (5.0, 6.0))


@pytest.mark.parametrize('arguments', [
    (0, [1.0], [1.0, 2.0], [1.0, 2.0]), (0, [1.0, 2.0], [1.0, 2.0], [1.0, 2.0, 3.0]),
    (0, [1.0, 'x'], [1.0, 2.0], [1, 2]),
    (2 ** 31 * 10 ** 9, [1.0, 2.0], [1.0, 2.0], [1.0, 2.0]), (1.5, [1.0, 2.0], [1.0, 2.0], [1.0, 2.0]),
    (0, None, [1.0, 2.0], [1.0, 2.0])])
def test_unwritable_values_are_refused(arguments):
    codec = JointStateCodec(['a', 'b'])
    good = codec.write(7, [1.0, 2.0], [3.0, 4.0], [5.0, 6.0])
    with pytest.raises(UnwritableError):
        codec.write(*arguments)
    assert isinstance(UnwritableError('x'), FcImpedanceError) and isinstance(UnwritableError('x'), ValueError)
    assert codec.write(7, [1.0, 2.0], [3.0, 4.0], [5.0, 6.0]) == good  # the next write is whole


@pytest.mark.parametrize('names', [[], ['a', 'a'], ['a\0b'], ['a\ufffd'], [3]])
def test_joint_names_the_codec_cannot_carry_are_refused(names):
    with pytest.raises(ConfigurationError):
        JointStateCodec(names)


def test_refusals_say_what_is_wrong():
    codec = JointStateCodec(['j1', 'j2'], allow_extra_joints=False)
    cases = {'foreign': JointState(name=['g']), 'partial': JointState(name=['j1']),
             'names': JointState(name=['j1', 'j2', 'j2']), 'length': JointState(name=['j1', 'j2'], position=[1.0]),
             'non_finite': JointState(name=['j1', 'j2'], position=[1.0, math.nan], velocity=[0.0, 0.0])}
    words = {'foreign': 'none of j1, j2', 'partial': 'j2 missing', 'names': 'repeat j2', 'length': '1 positions',
             'non_finite': 'nan'}
    for kind, msg in cases.items():
        for read, data in ((codec.read, serialize_message(msg)), (codec.read_message, msg)):
            with pytest.raises(InvalidMessageError) as refused:
                read(data)
            assert refused.value.kind == kind and words[kind] in str(refused.value)
            assert kind != 'names' or 'unknown' not in str(refused.value)  # repeated, yet nothing unknown
    with pytest.raises(InvalidMessageError) as refused:
        codec.read(b'\x00\x01\x00\x00' + b'\x01' * 11)
    assert refused.value.kind == 'unreadable'
    with pytest.raises(InvalidMessageError) as refused:
        codec.stamp_ns(b'\x00\x07\x00\x00' + b'\0' * 20)
    assert refused.value.kind == 'unreadable'


def test_finite_values_whose_sum_overflows_are_finite():
    """A deliberate trap for a cheap check: 1e308 + 1e308 is inf, yet every value is finite."""
    codec = JointStateCodec(['a', 'b'])
    raw = codec.write(0, [1.7e308, 1.7e308], [1.7e308, -0.0], [0.0, 0.0])
    assert codec.read(raw) == (0, (1.7e308, 1.7e308), (1.7e308, -0.0))
    assert codec.read_message(deserialize_message(raw, JointState))[1] == (1.7e308, 1.7e308)


def test_the_same_bytes_object_twice_and_a_mutated_buffer():
    """names_present then read on one bytes object reuse the walk's result; a bytearray is never trusted so."""
    codec = JointStateCodec(['a'])
    first = codec.write(1, [1.0], [2.0], [3.0])
    assert codec.names_present(first) == 'all' and codec.read(first) == (1, (1.0,), (2.0,))
    buffer = bytearray(first)
    assert codec.read(buffer) == (1, (1.0,), (2.0,))
    buffer[-24:-16] = struct.pack('<d', 9.0)  # the velocity
    assert codec.read(buffer) == (1, (1.0,), (9.0,))


def test_schema_refuses_types_the_walk_does_not_know():
    from sensor_msgs.msg import Image  # uint8[] data
    with pytest.raises(CdrError, match='Image.height|Image.data|uint8'):
        schema_of(Image)


def test_random_doubles_cover_the_special_values():
    """The equipment itself: the draws include NaN, both infinities, -0.0 and subnormals."""
    rng = random.Random(SEED)
    draws = [random_double(rng) for _ in range(3000)]
    assert any(math.isnan(x) for x in draws) and math.inf in draws and -math.inf in draws
    assert any(x == 0.0 and math.copysign(1, x) < 0 for x in draws) and any(0 < abs(x) < 2.3e-308 for x in draws)
