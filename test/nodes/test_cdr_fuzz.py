"""MessageCodec.decode on hostile bytes: 10,000 random and mutated messages per per-step type
(seeded) raise nothing but MalformedMessage, and whatever decodes equals what rclpy's own
deserializer reads from the same bytes; the limits that keep a flood cheap; the drop counter
the nodes count refused messages with."""

import math
import struct
import time

import numpy as np
import pytest
from builtin_interfaces.msg import Time
from geometry_msgs.msg import PointStamped
from rclpy.serialization import deserialize_message, serialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

from maryland_msgs.msg import LimbCommand, LimbError
from maryland_sim.bags.typestore import rig_typestore
from maryland_sim.ros.cdr import MAX_ITEMS, DropCounter, MalformedMessage, MessageCodec
from test_cdr import _random_messages

PER_STEP = [Clock, JointState, PointStamped, LimbError, LimbCommand]
MESSAGES = 10_000
#: Encapsulations that are not plain CDR (PL_CDR, XCDR2 kinds, byte-swapped, garbage).
OTHER_HEADERS = [b"\x00\x02", b"\x00\x03", b"\x00\x06", b"\x00\x07", b"\x00\x0a", b"\x00\x0b",
                 b"\x01\x00", b"\x01\x00", b"\xff\xff"]


def _mutate(rng: np.random.Generator, data: bytes) -> bytes:
    """One mutation of a valid message: truncation, bit flips, a huge length, another header,
    extra bytes, a length off by a few, or random bytes."""
    b = bytearray(data)
    kind = int(rng.integers(0, 8))
    if kind == 0:
        return bytes(b[:int(rng.integers(0, len(b)))])
    if kind == 1:
        for _ in range(int(rng.integers(1, 9))):
            bit = int(rng.integers(0, 8 * len(b)))
            b[bit // 8] ^= 1 << (bit % 8)
    elif kind in (2, 5) and len(b) >= 8:
        at = 4 + 4 * int(rng.integers(0, (len(b) - 4) // 4))
        old = int.from_bytes(b[at:at + 4], "little")
        new = (int(rng.integers(2**31, 2**32)) if kind == 2
               else max(0, old + int(rng.integers(-3, 4))))
        b[at:at + 4] = (new % 2**32).to_bytes(4, "little")
    elif kind == 3:
        b[:2] = OTHER_HEADERS[int(rng.integers(0, len(OTHER_HEADERS)))] if rng.random() < 0.7 \
            else b"\x00\x00"                 # big-endian: the same bytes read the other way
    elif kind == 4:
        b += rng.integers(0, 256, int(rng.integers(1, 65)), dtype=np.uint8).tobytes()
    elif kind == 6:
        return rng.integers(0, 256, int(rng.integers(0, 200)), dtype=np.uint8).tobytes()
    else:
        b[4:] = rng.integers(0, 256, len(b) - 4, dtype=np.uint8).tobytes()
    return bytes(b)


def _same(a, b) -> bool:
    """Decoded values equal, NaN equal to NaN (a flipped bit makes some)."""
    if isinstance(a, tuple):
        return isinstance(b, tuple) and len(a) == len(b) and all(map(_same, a, b))
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a):
        return math.isnan(b)
    return a == b and type(a) is type(b)


@pytest.mark.parametrize("msg_type", PER_STEP, ids=lambda t: t.__name__)
def test_hostile_bytes_raise_only_malformed_and_what_decodes_is_rclpys_value(msg_type):
    codec = MessageCodec(msg_type)
    rng = np.random.default_rng(20261219)
    valid = [serialize_message(m) for m in _random_messages(msg_type, 5, n=200)]
    for data in valid:                       # every valid message decodes to rclpy's value
        assert _same(codec.decode(data), codec.from_message(deserialize_message(data, msg_type)))
    escaped, differ, decoded = [], [], 0
    for k in range(MESSAGES):
        data = _mutate(rng, valid[k % len(valid)])
        try:
            got = codec.decode(data)
        except MalformedMessage as exc:
            assert str(exc).startswith(codec.typename + ": ")
            continue
        except Exception as exc:  # noqa: BLE001 - the point: nothing else may escape
            escaped.append((k, data, repr(exc)))
            continue
        decoded += 1
        try:
            ref = deserialize_message(data, msg_type)
        except Exception:  # noqa: BLE001 - rclpy refuses some that decode here (no NUL)
            continue
        if not _same(got, codec.from_message(ref)):
            differ.append((k, data, got))
    assert not escaped, escaped[:3]
    assert not differ, differ[:3]
    assert decoded > MESSAGES // 20, "the mutations should leave some messages decodable"


def _joint_state(names: int) -> JointState:
    msg = JointState(name=[f"theta1{j}" for j in range(names)], position=[0.1, 0.2, 0.3],
                     velocity=[1.0, 2.0, 3.0], effort=[0.0, 0.0, 0.0])
    msg.header.stamp = Time(sec=3, nanosec=4)
    return msg


def _best_us(fn, data, number: int = 200, repeat: int = 15) -> float:
    best = math.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        for _ in range(number):
            try:
                fn(data)
            except MalformedMessage:
                pass
        best = min(best, time.perf_counter() - t0)
    return best / number * 1e6


def test_a_joint_state_of_1000_names_is_refused_at_its_count_and_costs_no_more():
    codec = MessageCodec(JointState)
    valid = serialize_message(_joint_state(3))
    flood = serialize_message(_joint_state(1000))
    with pytest.raises(MalformedMessage, match=rf"JointState: name has 1000 elements, more than "
                                               rf"the {MAX_ITEMS} taken"):
        codec.decode(flood)
    # the names are never read: the same error with everything after the count garbage
    at = flood.index(b"theta10")
    with pytest.raises(MalformedMessage, match="name has 1000 elements"):
        codec.decode(flood[:at] + b"\xff" * (len(flood) - at))
    assert _best_us(codec.decode, flood) <= _best_us(codec.decode, valid)
    assert len(codec.decode(serialize_message(_joint_state(MAX_ITEMS))).name) == MAX_ITEMS
    assert len(MessageCodec(JointState, max_items=1000).decode(flood).name) == 1000


@pytest.mark.parametrize("data,why", [
    (b"", "0 bytes, shorter than the 4-byte encapsulation header"),
    (b"\x00\x01\x00", "3 bytes, shorter than the 4-byte encapsulation header"),
    (b"\x00\x01\x00\x00", r"the payload ends at 0 bytes, before clock.sec \(needs 8\)"),
    (b"\x00\x03\x00\x00" + bytes(8), r"encapsulation 0x0003 is not plain CDR \(CDR_LE 0x0001 "
                                     r"or CDR_BE 0x0000\)"),
    (b"\x00\x01\x00\x00" + bytes(16), r"8 bytes after the message's last field \(at most 3"),
])
def test_a_malformed_clock_is_named_with_what_is_wrong(data, why):
    with pytest.raises(MalformedMessage, match=rf"^rosgraph_msgs/msg/Clock: {why}"):
        MessageCodec(Clock).decode(data)


def test_lengths_are_checked_against_the_bytes_that_remain():
    codec = MessageCodec(LimbCommand)
    good = codec.encode(1, 2, "limb1", 7, 1, 2.0, False, "pid", 0)
    at = good.index(b"limb1") - 4            # the frame_id's length
    huge = good[:at] + (2**32 - 1).to_bytes(4, "little") + good[at + 4:]
    with pytest.raises(MalformedMessage, match=r"header.frame_id: a string of 4294967295 bytes, "
                                               r"beyond the \d+ that remain"):
        codec.decode(huge)
    no_nul = good.replace(b"pid\x00", b"pidx")
    with pytest.raises(MalformedMessage, match="controller_type: a string of 4 bytes without "
                                               "its terminating NUL"):
        codec.decode(no_nul)
    unbounded = MessageCodec(JointState, max_items=2**32)
    data = serialize_message(_joint_state(3))
    at = data.index(struct.pack("<d", 0.1)) - 8   # position's count, then 4 bytes of padding
    assert data[at:at + 4] == (3).to_bytes(4, "little")
    with pytest.raises(MalformedMessage, match=r"the payload ends at \d+ bytes, before position "
                                               r"\(needs 17179869\d+\)"):
        unbounded.decode(data[:at] + (2**31).to_bytes(4, "little") + data[at + 4:])


@pytest.mark.parametrize("msg_type", PER_STEP, ids=lambda t: t.__name__)
def test_big_endian_cdr_decodes_to_the_same_fields(msg_type):
    """CDR_BE is legal plain CDR that rmw_fastrtps does not write; it decodes like CDR_LE."""
    store = rig_typestore()
    codec = MessageCodec(msg_type)
    for msg in _random_messages(msg_type, 11, n=50):
        little = serialize_message(msg)
        # rosbags wants the exact size, which rclpy pads: its message, from the codec's bytes
        rb = store.deserialize_cdr(codec.encode(*codec.from_message(msg)), codec.typename)
        big = bytes(store.serialize_cdr(rb, codec.typename, little_endian=False))
        assert big[:2] == b"\x00\x00"
        assert _same(codec.decode(big), codec.decode(little))


def test_the_drop_counter_counts_per_topic_and_publisher_and_throttles_its_warning():
    now = [100.0]
    drops = DropCounter(warn_every=2.0, clock=lambda: now[0])
    err = MalformedMessage("rosgraph_msgs/msg/Clock: 4 bytes after the message's last field")
    first = drops.drop("/clock", "peer_a", err)
    assert first == ("/clock: dropped a malformed message from peer_a (rosgraph_msgs/msg/Clock: "
                     "4 bytes after the message's last field); 1 from this publisher so far")
    assert drops.drop("/clock", "peer_a", err) is None          # throttled
    assert drops.drop("/clock", "peer_b", err) is None
    assert drops.drop("/limb1/error", "peer_a", err) is not None  # throttled per topic
    now[0] += 2.0
    again = drops.drop("/clock", "peer_a", err)
    assert again is not None and again.endswith("3 from this publisher so far, and 2 more on "
                                                "/clock since the last warning")
    assert drops.counts == {("/clock", "peer_a"): 3, ("/clock", "peer_b"): 1,
                            ("/limb1/error", "peer_a"): 1}
    assert (drops.total("/clock"), drops.total("/limb1/error"), drops.total()) == (4, 1, 5)
