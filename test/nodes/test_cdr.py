"""MessageCodec against rclpy's own serialization: what it encodes, rclpy reads as the same
message; what rclpy serializes, it decodes into the message's fields. Random messages (fixed
seed) of every type the rig's hot path carries, with strings and sequences of every length
mod 8, so every alignment after a variable-length field is crossed."""

import math
import random

import pytest
from builtin_interfaces.msg import Time
from geometry_msgs.msg import PointStamped, Pose
from rclpy.serialization import deserialize_message, serialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool, Float64MultiArray

from maryland_msgs.msg import AppliedCommands, LimbCommand, LimbError, RunStatus
from maryland_sim.ros.cdr import MessageCodec

TYPES = [LimbError, LimbCommand, JointState, Clock, PointStamped, RunStatus, Pose, Bool, Time]


def _random_value(rng: random.Random, kind: str):
    """A random value of a rosidl field type string ('double', 'string', 'sequence<double>')."""
    if kind.startswith("sequence<") or kind.endswith("]"):
        inner = kind[len("sequence<"):-1] if kind.startswith("sequence<") else kind.split("[")[0]
        n = int(kind.split("[")[1][:-1]) if kind.endswith("]") else rng.randrange(0, 9)
        return [_random_value(rng, inner) for _ in range(n)]
    if kind == "string":
        return "".join(rng.choice("abcxyz_0") for _ in range(rng.randrange(0, 9)))
    if kind == "boolean":
        return rng.random() < 0.5
    if kind in ("double", "float"):
        return float(rng.choice([rng.uniform(-1e3, 1e3), 0.0, -0.0, 1e-300, math.pi]))
    if kind.startswith("uint") or kind == "octet":
        bits = 8 if kind == "octet" else int(kind[4:])
        return rng.randrange(0, 2 ** bits)
    if kind.startswith("int"):
        bits = int(kind[3:])
        return rng.randrange(-2 ** (bits - 1), 2 ** (bits - 1))
    raise AssertionError(f"no random value for {kind}")


def _random_message(rng: random.Random, msg_type):
    from importlib import import_module
    msg = msg_type()
    for name, kind in msg_type.get_fields_and_field_types().items():
        if "/" in kind:
            pkg, typ = kind.split("/")
            sub = getattr(import_module(f"{pkg}.msg"), typ)
            if msg_type is JointState or sub is not Time:
                setattr(msg, name, _random_message(rng, sub))
            else:
                setattr(msg, name, Time(sec=rng.randrange(0, 2 ** 31),
                                        nanosec=rng.randrange(0, 10 ** 9)))
        else:
            value = _random_value(rng, kind)
            if kind == "sequence<double>" or (kind.startswith("double[")):
                value = [float(v) for v in value]
            setattr(msg, name, value)
    return msg


def _random_messages(msg_type, seed: int, n: int = 200):
    """n random messages of msg_type, the same for the same seed."""
    rng = random.Random(seed)
    return [_random_message(rng, msg_type) for _ in range(n)]


@pytest.mark.parametrize("msg_type", TYPES, ids=lambda t: t.__name__)
def test_what_it_encodes_rclpy_reads_as_the_same_message(msg_type):
    codec = MessageCodec(msg_type)
    for msg in _random_messages(msg_type, 20261218):
        fields = codec.from_message(msg)
        assert deserialize_message(codec.encode(*fields), msg_type) == msg
        assert deserialize_message(codec.encode(**fields._asdict()), msg_type) == msg


@pytest.mark.parametrize("msg_type", TYPES, ids=lambda t: t.__name__)
def test_what_rclpy_serializes_it_decodes_into_the_fields(msg_type):
    codec = MessageCodec(msg_type)
    for msg in _random_messages(msg_type, 7):
        assert codec.decode(serialize_message(msg)) == codec.from_message(msg)


def test_fields_are_flattened_in_wire_order():
    codec = MessageCodec(LimbCommand)
    assert codec.fields == ("header_stamp_sec", "header_stamp_nanosec", "header_frame_id",
                            "step", "limb", "voltage", "saturated", "controller_type",
                            "controller_epoch")
    msg = LimbCommand(step=12345, limb=2, voltage=-3.5, saturated=True,
                      controller_type="fofp_fopid", controller_epoch=7)
    msg.header.frame_id = "limb2"
    msg.header.stamp.sec, msg.header.stamp.nanosec = 3, 5
    got = codec.decode(serialize_message(msg))
    assert got == (3, 5, "limb2", 12345, 2, -3.5, True, "fofp_fopid", 7)
    assert (got.step, got.voltage, got.header_frame_id) == (12345, -3.5, "limb2")


def test_big_endian_bytes_are_decoded():
    """CDR_BE (encapsulation 00 00) is legal CDR that rmw_fastrtps does not write; it decodes
    with the same layout, read the other way round."""
    codec = MessageCodec(Clock)
    # Clock {sec 1, nanosec 2} in big-endian plain CDR
    data = b"\x00\x00\x00\x00" + (1).to_bytes(4, "big") + (2).to_bytes(4, "big")
    assert codec.decode(data) == (1, 2)


def test_a_type_without_a_codec_is_named_with_what_has_one():
    for msg_type, field in ((AppliedCommands, "publisher"), (Float64MultiArray, r"layout\.dim")):
        with pytest.raises(ValueError, match=rf"{msg_type.__name__}\.{field}: .*basic types, "
                                             "strings, nested messages"):
            MessageCodec(msg_type)


def test_encode_wants_every_field():
    codec = MessageCodec(Clock)
    with pytest.raises(TypeError, match=r"Clock: 1 values for 2 fields"):
        codec.encode(1)
    with pytest.raises(TypeError):
        codec.encode(clock_sec=1)


def test_a_string_that_is_not_utf8_decodes_without_raising():
    """A C++ publisher may put any bytes in a string; the callback must not raise on them."""
    codec = MessageCodec(LimbCommand)
    good = codec.encode(0, 0, "limb1", 7, 1, 2.0, False, "pid", 0)
    bad = good.replace(b"pid\x00", b"p\xffd\x00")
    got = codec.decode(bad)
    assert got.controller_type == "p\ufffdd" and (got.step, got.voltage) == (7, 2.0)
