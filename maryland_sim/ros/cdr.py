"""The rig's hot-path messages as the CDR bytes that rclpy publishes and raw subscriptions take.

rclpy turns every message it takes into a Python message object (the message, its header, the
header's stamp, each built by its generated `__init__`, then filled field by field) and every
message it publishes back into C, which at 1 kHz with a dozen messages a step is most of the
step (bench/bench_graph.py). The rig's per-step endpoints therefore publish the serialized
bytes (`Publisher.publish` takes `bytes`) and subscribe with `raw=True`, and a `MessageCodec`
of the message type packs and unpacks them with `struct`, over the layout that
`bags/cdr_layout.py` plans from the type's definition (the one the bag decoder reads too).

Nothing changes on the wire: the topics keep their types, their QoS and their encoding, which is
what rmw_fastrtps writes, little-endian plain CDR (XCDR1, encapsulation CDR_LE): any ROS 2 node
publishes to or subscribes from these endpoints as before, typed or raw. Big-endian plain CDR
(CDR_BE) decodes as well; any other encapsulation is refused.

Decoding cannot crash a callback: the bytes are checked before they are unpacked (the
encapsulation, the size, every string and sequence length against the bytes that remain, a
string's NUL, at most `max_items` elements in a sequence, a few bytes of padding after the
last field) and a message that fails raises `MalformedMessage` and nothing else. A sequence
longer than `max_items` is refused when its count is read, before any element is, so a flood
of huge messages costs no more than valid ones.

A decoded message is a named tuple of the message's fields, flattened: nested fields are joined
by '_' (`header_stamp_sec`, `point_x`); sequences and fixed arrays are tuples.
A string that is not UTF-8 (a C++ publisher may send any bytes) decodes with U+FFFD in place of
the bad bytes instead of raising inside a subscription callback; one with a NUL before its end
is read up to it, as rclpy reads it.
"""

from __future__ import annotations

import struct
import time
from collections import namedtuple
from dataclasses import dataclass, field
from operator import attrgetter
from typing import Any, Callable

from maryland_sim.bags.cdr_layout import SUPPORTED, Kind, Layout, LayoutError, plan

#: The encapsulation header of little-endian plain CDR, as rmw_fastrtps writes it.
CDR_LE = b"\x00\x01"
#: The encapsulation header of big-endian plain CDR.
CDR_BE = b"\x00\x00"
#: The most elements a sequence may have by default: the rig's longest is a JointState's three
#: joints, and anything longer is refused before its elements are read.
MAX_ITEMS = 8
#: Padding (bytes) a writer may leave after a message's last field: DDS pads a payload to 4,
#: and rmw_fastrtps sizes an empty sequence as if it held its first element's alignment, so
#: each sequence may add up to its element's size.
MAX_PADDING = 3

_U32 = (struct.Struct("<I"), struct.Struct(">I"))
_RUN, _STRING, _ARRAY = int(Kind.RUN), int(Kind.STRING), int(Kind.ARRAY)
_PAD = bytes(8)
_BYTE_ORDER = ("<", ">")


class MalformedMessage(ValueError):
    """Bytes that are not a message of the codec's type: the one error `decode` raises."""


def _typename(msg_type) -> str:
    """The rosbags name of an rclpy message class ('sensor_msgs/msg/JointState')."""
    return f"{msg_type.__module__.split('.')[0]}/msg/{msg_type.__name__}"


def _run_structs(segment, order: str) -> tuple[struct.Struct, ...]:
    """The Struct of a run of primitives for each start offset mod 8, in byte order `order`."""
    out = []
    for phase in range(8):
        offsets, size = segment.offsets(phase)
        fmt, at = order, 0
        for f, off in zip(segment.fields, offsets):
            fmt += "x" * (off - at) + f.char
            at = off + f.size
        out.append(struct.Struct(fmt))
    return tuple(out)


class MessageCodec:
    """Encode and decode one message type's CDR bytes (`encode`, `decode`); `fields` names the
    flattened fields, in wire order, of the named tuple `decode` returns and `encode` takes.

    Each run of primitive fields between two variable-length ones is one `struct` call, with
    one Struct per start offset mod 8 and byte order. `max_items` bounds every sequence's
    length on decode; `store` is the rosbags Typestore that defines the type (the rig's)."""

    def __init__(self, msg_type, *, max_items: int = MAX_ITEMS, store=None):
        if store is None:
            from maryland_sim.bags.typestore import rig_typestore
            store = rig_typestore()
        self.msg_type = msg_type
        self.typename = _typename(msg_type)
        self.max_items = max_items
        try:
            layout: Layout = plan(store, self.typename)
        except LayoutError as exc:
            raise ValueError(f"{msg_type.__name__}: {exc}") from None
        self._layout = layout
        self.fields = tuple("_".join(f.path) for f in layout.fields)
        # a named tuple type made at run time: its fields are the message's, known only here
        self.Fields: Any = namedtuple(msg_type.__name__ + "Fields", self.fields)  # type: ignore[misc]
        self._getters = [attrgetter(".".join(f.path)) for f in layout.fields]
        self._tuples = [f.count != 0 for f in layout.fields]
        # steps: (kind, first field index, field name, then by kind:
        #   RUN: end index, (LE Structs by phase), (BE Structs by phase)
        #   STRING: bound;  ARRAY: element size, (LE Struct, BE Struct)
        #   SEQUENCE: element char, element size, bound (0: none), is a string sequence)
        self._steps: list[tuple] = []
        self._slack = MAX_PADDING + sum(s.first.size for s in layout.segments
                                        if s.kind == Kind.SEQUENCE)
        i = 0
        for seg in layout.segments:
            f = seg.first
            name = ".".join(f.path)
            if seg.kind == Kind.RUN:
                self._steps.append((_RUN, i, name, i + len(seg.fields),
                                    _run_structs(seg, "<"), _run_structs(seg, ">")))
            elif seg.kind == Kind.STRING:
                self._steps.append((_STRING, i, name, f.string_bound))
            elif seg.kind == Kind.ARRAY:
                if f.is_string:
                    raise ValueError(f"{msg_type.__name__}: {self.typename}.{name}: an array "
                                     f"of strings has no codec here ({SUPPORTED} do, but "
                                     "arrays only of basic types)")
                self._steps.append((_ARRAY, i, name, f.size,
                                    tuple(struct.Struct(f"{o}{f.count}{f.char}")
                                          for o in _BYTE_ORDER)))
            else:
                self._steps.append((int(Kind.SEQUENCE), i, name, f.char, f.size, f.bound,
                                    f.is_string))
            i += len(seg.fields)

    # ------------------------------------------------------------------------------ decode
    def _bad(self, why: str) -> MalformedMessage:
        return MalformedMessage(f"{self.typename}: {why}")

    def decode(self, data: bytes):
        """The fields of one serialized message (a raw subscription's bytes). Raises
        MalformedMessage, naming the type and what is wrong, for bytes that are not one."""
        n = len(data)
        if n < 4:
            raise self._bad(f"{n} bytes, shorter than the 4-byte encapsulation header")
        if data[0] != 0 or data[1] > 1:
            raise self._bad(f"encapsulation 0x{data[0]:02x}{data[1]:02x} is not plain CDR "
                            "(CDR_LE 0x0001 or CDR_BE 0x0000)")
        big = 1 - data[1]
        u32 = _U32[big]
        end = n - 4                      # payload bytes, after the header
        values: list = []
        o = 0                            # offset in the payload
        for step in self._steps:
            kind = step[0]
            if kind == _RUN:
                st = step[4 + big][o & 7]
                if o + st.size > end:
                    raise self._short(step[2], o + st.size, end)
                values.extend(st.unpack_from(data, 4 + o))
                o += st.size
            elif kind == _STRING:
                o += -o % 4
                text, o = self._string(data, o, end, u32, step[2], step[3])
                values.append(text)
            elif kind == _ARRAY:
                o += -o % step[3]
                st = step[4][big]
                if o + st.size > end:
                    raise self._short(step[2], o + st.size, end)
                values.append(st.unpack_from(data, 4 + o))
                o += st.size
            else:
                _, _, name, ch, size, bound, strings = step
                o += -o % 4
                if o + 4 > end:
                    raise self._short(name, o + 4, end)
                count = u32.unpack_from(data, 4 + o)[0]
                o += 4
                if count > self.max_items or (bound and count > bound):
                    limit = min(self.max_items, bound) if bound else self.max_items
                    raise self._bad(f"{name} has {count} elements, more than the {limit} "
                                    "taken")
                if strings:
                    if o + 4 * count > end:
                        raise self._short(name, o + 4 * count, end)
                    items = []
                    for _ in range(count):
                        o += -o % 4
                        text, o = self._string(data, o, end, u32, name, 0)
                        items.append(text)
                    values.append(tuple(items))
                elif count:              # (an empty one is its count alone, unaligned)
                    o += -o % size
                    if o + count * size > end:
                        raise self._short(name, o + count * size, end)
                    values.append(struct.unpack_from(f"{_BYTE_ORDER[big]}{count}{ch}", data,
                                                     4 + o))
                    o += count * size
                else:
                    values.append(())
        if end - o > self._slack:
            raise self._bad(f"{end - o} bytes after the message's last field (at most "
                            f"{self._slack} bytes of padding)")
        return self.Fields._make(values)

    def _short(self, name: str, need: int, have: int) -> MalformedMessage:
        return self._bad(f"the payload ends at {have} bytes, before {name} (needs {need})")

    def _string(self, data: bytes, o: int, end: int, u32: struct.Struct, name: str,
                bound: int) -> tuple[str, int]:
        """The string at aligned payload offset o, and the offset after it."""
        if o + 4 > end:
            raise self._short(name, o + 4, end)
        m = u32.unpack_from(data, 4 + o)[0]
        if o + 4 + m > end:
            raise self._bad(f"{name}: a string of {m} bytes, beyond the {end - o - 4} that "
                            "remain")
        if m and data[7 + o + m]:
            raise self._bad(f"{name}: a string of {m} bytes without its terminating NUL")
        if bound and m > bound + 1:
            raise self._bad(f"{name}: a string of {m - 1} bytes, over its bound {bound}")
        # up to its first NUL, as rclpy reads a string (a C string)
        text = data[8 + o:7 + o + m].partition(b"\x00")[0].decode(errors="replace")
        return text, o + 4 + m

    def from_message(self, msg):
        """The fields of a message object, as `decode` gives them."""
        out = []
        for is_tuple, get in zip(self._tuples, self._getters):
            v = get(msg)
            out.append(tuple(v) if is_tuple else v)
        return self.Fields._make(out)

    # ------------------------------------------------------------------------------ encode
    def encode(self, *values, **named) -> bytes:
        """The serialized message (CDR_LE) of the given fields, in `fields` order or by name
        (each one given exactly once), ready for `Publisher.publish`."""
        if named:
            values = self.Fields(*values, **named)
        elif len(values) != len(self.fields):
            raise TypeError(f"{self.msg_type.__name__}: {len(values)} values for "
                            f"{len(self.fields)} fields {self.fields}")
        parts = [b"\x00\x01\x00\x00"]
        o = 0
        for step in self._steps:
            kind = step[0]
            if kind == _RUN:
                st = step[4][o & 7]
                parts.append(st.pack(*values[step[1]:step[3]]))
                o += st.size
                continue
            v = values[step[1]]
            if kind == _STRING:
                o = self._put_string(parts, o, v)
            elif kind == _ARRAY:
                st = step[4][0]
                p = -o % step[3]
                parts.append(_PAD[:p])
                parts.append(st.pack(*v))
                o += p + st.size
            else:
                _, _, _, ch, size, _, strings = step
                p = -o % 4
                parts.append(_PAD[:p])
                parts.append(_U32[0].pack(len(v)))
                o += p + 4
                if strings:
                    for text in v:
                        o = self._put_string(parts, o, text)
                elif len(v):             # (an empty one is its count alone, unaligned)
                    p = -o % size
                    parts.append(_PAD[:p])
                    parts.append(struct.pack(f"<{len(v)}{ch}", *v))
                    o += p + len(v) * size
        return b"".join(parts)

    @staticmethod
    def _put_string(parts: list, o: int, s: str) -> int:
        b = s.encode()
        p = -o % 4
        parts.append(_PAD[:p])
        parts.append(_U32[0].pack(len(b) + 1))
        parts.append(b)
        parts.append(b"\x00")
        return o + p + 4 + len(b) + 1


@dataclass
class DropCounter:
    """Malformed messages a raw subscription dropped, counted per (topic, publisher), with the
    warning to log for them throttled to one per topic every `warn_every` seconds (`clock`:
    seconds, monotonic)."""

    warn_every: float = 2.0
    clock: Callable[[], float] = time.monotonic
    counts: dict[tuple[str, str], int] = field(default_factory=dict)
    _last_warning: dict[str, float] = field(default_factory=dict, repr=False)
    _unwarned: dict[str, int] = field(default_factory=dict, repr=False)

    def drop(self, topic: str, publisher: str, error: Exception) -> str | None:
        """Count one dropped message of `topic` from `publisher` (a name or gid as text); the
        warning to log now, or None while the topic's warnings are throttled."""
        key = (topic, publisher)
        self.counts[key] = self.counts.get(key, 0) + 1
        self._unwarned[topic] = self._unwarned.get(topic, 0) + 1
        now = self.clock()
        last = self._last_warning.get(topic)
        if last is not None and now - last < self.warn_every:
            return None
        self._last_warning[topic] = now
        more = self._unwarned.pop(topic) - 1
        since = f", and {more} more on {topic} since the last warning" if more else ""
        return (f"{topic}: dropped a malformed message from {publisher} ({error}); "
                f"{self.counts[key]} from this publisher so far{since}")

    def total(self, topic: str | None = None) -> int:
        """Messages dropped on `topic` (every topic: None)."""
        return sum(n for (t, _), n in self.counts.items() if topic is None or t == topic)
