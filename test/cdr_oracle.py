"""Test equipment for the wire codecs, written from the CDR rules and not from the code under test.

``encode`` serialises a ROS message object as XCDR1 from its field types alone (alignment counted from the payload
start, strings with their NUL, sequences as count + elements): little or big endian, with a chosen padding byte,
so a test can make the bytes of "another serializer" (big endian, padding that is not rclpy's). ``canon`` turns
readings into something that compares floats bit for bit (NaN, -0.0 and subnormals included).
"""

import math
import random
import struct

_PRIMITIVES = {'double': ('d', 8), 'int32': ('i', 4), 'uint32': ('I', 4)}

#: Names a random JointState draws from: ASCII, unicode, empty, long, and one name inside another.
NAME_POOL = ['joint1', 'joint2', 'joint10', 'joint1 ', 'panda_joint7', 'épaule', '関節_3', '🦾wrist', '', 'a' * 45,
             'gripper_left', 'gripper_right', 'Ω', 'x']


def encode(msg, little: bool = True, pad: bytes = b'\0') -> bytes:
    order = '<' if little else '>'
    out = bytearray(b'\x00\x01\x00\x00' if little else b'\x00\x00\x00\x00')

    def align(size):
        while (len(out) - 4) % size:
            out.extend(pad)

    def put(type_name, value):
        if type_name in _PRIMITIVES:
            code, size = _PRIMITIVES[type_name]
            align(size)
            out.extend(struct.pack(order + code, value))
        elif type_name == 'string':
            data = value.encode() + b'\0'
            align(4)
            out.extend(struct.pack(order + 'I', len(data)) + data)
        elif type_name.startswith('sequence<'):
            align(4)
            out.extend(struct.pack(order + 'I', len(value)))
            for element in value:
                put(type_name[len('sequence<'):-1], element)
        else:
            for field, field_type in value.get_fields_and_field_types().items():
                put(field_type, getattr(value, field))
    put('message', msg)
    return bytes(out)


def canon(value):
    """A reading with every float replaced by its 8 bytes, to compare bit for bit."""
    if isinstance(value, float):
        return struct.pack('<d', value)
    if isinstance(value, (tuple, list)):
        return tuple(canon(v) for v in value)
    return value


def outcome(function, *args):
    """``function(*args)``'s result, canonical, or ('refused', kind) of the InvalidMessageError it raised."""
    from fc_impedance.nodes.wire import InvalidMessageError
    try:
        return canon(function(*args))
    except InvalidMessageError as error:
        return ('refused', error.kind)


def random_double(rng: random.Random) -> float:
    pick = rng.random()
    if pick < 0.5:
        return rng.uniform(-10.0, 10.0)
    if pick < 0.8:
        return rng.choice([math.nan, math.inf, -math.inf, -0.0, 0.0, 5e-324, 2.2250738585072014e-308 / 3,
                           1.7976931348623157e308, -1.7976931348623157e308])
    return struct.unpack('<d', rng.getrandbits(64).to_bytes(8, 'little'))[0]  # any bit pattern, NaN payloads too


def random_doubles(rng: random.Random, count: int):
    return [random_double(rng) for _ in range(count)]


def random_stamp(rng: random.Random):
    """(sec, nanosec) anywhere in builtin_interfaces/Time (nanosec may exceed 1e9: the field is a uint32)."""
    return rng.randint(-2 ** 31, 2 ** 31 - 1), rng.choice([0, rng.randint(0, 999_999_999), rng.randint(0, 2 ** 32 - 1)])


def random_frame(rng: random.Random) -> str:
    return rng.choice(['', 'world', 'panda_link0', 'ü' * 7, 'frame/' * 60, rng.choice(NAME_POOL)])
