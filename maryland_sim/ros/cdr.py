"""The rig's hot-path messages as the CDR bytes that rclpy publishes and raw subscriptions take.

rclpy turns every message it takes into a Python message object (the message, its header, the
header's stamp, each built by its generated `__init__`, then filled field by field) and every
message it publishes back into C: about 60 us of a core per message and hop, measured in one
process (publish and take of a LimbError: 90 us typed, 30 us raw). At 1 kHz with a dozen
messages a step, that is most of the step. The rig's per-step endpoints therefore publish the
serialized bytes (`Publisher.publish` takes `bytes`) and subscribe with `raw=True`, and a
`MessageCodec` of the message type packs and unpacks them with `struct`.

Nothing changes on the wire: the topics keep their types, their QoS and their encoding, which is
what rmw_fastrtps writes, little-endian plain CDR (XCDR1, encapsulation CDR_LE): any ROS 2 node
publishes to or subscribes from these endpoints as before, typed or raw. Bytes in another
encapsulation (big-endian CDR) are read through rclpy's own `deserialize_message`.

A decoded message is a named tuple of the message's fields, flattened: nested fields are joined
by '_' (`header_stamp_sec`, `point_x`); sequences and fixed arrays are tuples.
A string that is not UTF-8 (a C++ publisher may send any bytes) decodes with U+FFFD in place of
the bad bytes instead of raising inside a subscription callback.
"""

from __future__ import annotations

import struct
from collections import namedtuple
from importlib import import_module
from operator import attrgetter

#: The encapsulation header of little-endian plain CDR, as rmw_fastrtps writes it.
CDR_LE = b"\x00\x01"

_BASIC = {"boolean": "?", "octet": "B", "char": "B", "uint8": "B", "int8": "b",
          "uint16": "H", "int16": "h", "uint32": "I", "int32": "i", "uint64": "Q", "int64": "q",
          "float": "f", "double": "d"}
_U32 = struct.Struct("<I")
_PAD = bytes(8)

# kinds of a flattened field
_PRIM, _STRING, _ARRAY, _SEQUENCE, _STRINGS = range(5)


def _message_class(namespaced_type):
    """The Python class of a rosidl NamespacedType (['std_msgs', 'msg'], 'Header')."""
    return getattr(import_module(".".join(namespaced_type.namespaces)), namespaced_type.name)


def _flatten(msg_type, prefix: str, path: tuple, plan: list, root: str) -> None:
    """Append msg_type's fields to `plan` in wire order as (kind, name, path, struct, size);
    `root` names the outermost type (for errors)."""
    from rosidl_parser import definition as d

    for field, slot in zip(msg_type.get_fields_and_field_types(), msg_type.SLOT_TYPES):
        name, where = prefix + field, path + (field,)
        if isinstance(slot, d.NamespacedType):
            _flatten(_message_class(slot), name + "_", where, plan, root)
        elif isinstance(slot, (d.UnboundedString, d.BoundedString)):
            plan.append((_STRING, name, where, None, 4))
        elif isinstance(slot, d.BasicType):
            st = struct.Struct("<" + _BASIC[slot.typename])
            plan.append((_PRIM, name, where, st, st.size))
        elif isinstance(slot, d.AbstractNestedType) and isinstance(slot.value_type, d.BasicType):
            ch = _BASIC[slot.value_type.typename]
            if isinstance(slot, d.Array):
                st = struct.Struct(f"<{slot.size}{ch}")
                plan.append((_ARRAY, name, where, st, struct.calcsize(ch)))
            else:
                plan.append((_SEQUENCE, name, where, ch, struct.calcsize(ch)))
        elif (isinstance(slot, d.AbstractSequence)
              and isinstance(slot.value_type, (d.UnboundedString, d.BoundedString))):
            plan.append((_STRINGS, name, where, None, 4))
        else:
            raise ValueError(f"{root}.{'.'.join(where)}: a {type(slot).__name__} of "
                             f"{type(getattr(slot, 'value_type', slot)).__name__} has no "
                             "codec here (basic types, strings, nested messages and arrays or "
                             "sequences of basic types or strings do)")


class MessageCodec:
    """Encode and decode one message type's CDR bytes (`encode`, `decode`); `fields` names the
    flattened fields, in wire order, of the named tuple `decode` returns and `encode` takes.

    Each run of primitive fields between two variable-length ones is one `struct` call: its
    padding depends only on the run's start offset mod 8, so there is one Struct per run and
    start, made when first needed."""

    def __init__(self, msg_type):
        self.msg_type = msg_type
        plan: list = []
        _flatten(msg_type, "", (), plan, msg_type.__name__)
        self._plan = plan
        self.fields = tuple(name for _, name, _, _, _ in plan)
        self.Fields = namedtuple(msg_type.__name__ + "Fields", self.fields)
        self._getters = [attrgetter(".".join(path)) for _, _, path, _, _ in plan]
        # steps: (_PRIM, first, end, [(char, size)], {start mod 8: Struct}) for a run of
        # primitives, (kind, index, struct, size) for any other field
        self._steps: list = []
        for i, (kind, _, _, st, size) in enumerate(plan):
            if kind == _PRIM:
                if self._steps and self._steps[-1][0] == _PRIM and self._steps[-1][2] == i:
                    run = self._steps[-1]
                    self._steps[-1] = (_PRIM, run[1], i + 1, run[3] + [(st.format[-1], size)], {})
                else:
                    self._steps.append((_PRIM, i, i + 1, [(st.format[-1], size)], {}))
            else:
                self._steps.append((kind, i, st, size))

    @staticmethod
    def _run_struct(step, start: int) -> struct.Struct:
        """The Struct of a run of primitives that starts at a payload offset = start mod 8."""
        fmt, o = "<", start
        for ch, size in step[3]:
            pad = -o % size
            fmt += "x" * pad + ch
            o += pad + size
        st = step[4][start] = struct.Struct(fmt)
        return st

    # ------------------------------------------------------------------------------ decode
    def decode(self, data: bytes):
        """The fields of one serialized message (a raw subscription's bytes)."""
        if data[:2] != CDR_LE:
            from rclpy.serialization import deserialize_message
            return self.from_message(deserialize_message(data, self.msg_type))
        values: list = []
        o = 0                                # offset in the payload, after the 4-byte header
        for step in self._steps:
            kind = step[0]
            if kind == _PRIM:
                st = step[4].get(o & 7) or self._run_struct(step, o & 7)
                values.extend(st.unpack_from(data, 4 + o))
                o += st.size
            elif kind == _STRING:
                o += -o % 4
                n = _U32.unpack_from(data, 4 + o)[0]
                values.append(data[8 + o:7 + o + n].decode(errors="replace"))
                o += 4 + n
            elif kind == _ARRAY:
                st, size = step[2], step[3]
                o += -o % size
                values.append(st.unpack_from(data, 4 + o))
                o += st.size
            elif kind == _SEQUENCE:
                ch, size = step[2], step[3]
                o += -o % 4
                n = _U32.unpack_from(data, 4 + o)[0]
                o += 4
                if n:                        # (an empty one is its count alone, unaligned)
                    o += -o % size
                    values.append(struct.unpack_from(f"<{n}{ch}", data, 4 + o))
                    o += n * size
                else:
                    values.append(())
            else:
                o += -o % 4
                n = _U32.unpack_from(data, 4 + o)[0]
                o += 4
                strings = []
                for _ in range(n):
                    o += -o % 4
                    m = _U32.unpack_from(data, 4 + o)[0]
                    strings.append(data[8 + o:7 + o + m].decode(errors="replace"))
                    o += 4 + m
                values.append(tuple(strings))
        return self.Fields._make(values)

    def from_message(self, msg):
        """The fields of a message object, as `decode` gives them."""
        out = []
        for (kind, _, _, _, _), get in zip(self._plan, self._getters):
            v = get(msg)
            out.append(tuple(v) if kind in (_ARRAY, _SEQUENCE, _STRINGS) else v)
        return self.Fields._make(out)

    # ------------------------------------------------------------------------------ encode
    def encode(self, *values, **named) -> bytes:
        """The serialized message of the given fields, in `fields` order or by name (each one
        given exactly once), ready for `Publisher.publish`."""
        if named:
            values = self.Fields(*values, **named)
        elif len(values) != len(self._plan):
            raise TypeError(f"{self.msg_type.__name__}: {len(values)} values for "
                            f"{len(self._plan)} fields {self.fields}")
        parts = [b"\x00\x01\x00\x00"]
        o = 0
        for step in self._steps:
            kind = step[0]
            if kind == _PRIM:
                st = step[4].get(o & 7) or self._run_struct(step, o & 7)
                parts.append(st.pack(*values[step[1]:step[2]]))
                o += st.size
                continue
            v = values[step[1]]
            if kind == _STRING:
                o = self._string(parts, o, v)
            elif kind == _ARRAY:
                st, size = step[2], step[3]
                p = -o % size
                parts.append(_PAD[:p])
                parts.append(st.pack(*v))
                o += p + st.size
            elif kind == _SEQUENCE:
                ch, size = step[2], step[3]
                p = -o % 4
                parts.append(_PAD[:p])
                parts.append(_U32.pack(len(v)))
                o += p + 4
                if len(v):                   # (an empty one is its count alone, unaligned)
                    p = -o % size
                    parts.append(_PAD[:p])
                    parts.append(struct.pack(f"<{len(v)}{ch}", *v))
                    o += p + len(v) * size
            else:
                p = -o % 4
                parts.append(_PAD[:p])
                parts.append(_U32.pack(len(v)))
                o += p + 4
                for text in v:
                    o = self._string(parts, o, text)
        return b"".join(parts)

    @staticmethod
    def _string(parts: list, o: int, s: str) -> int:
        b = s.encode()
        p = -o % 4
        parts.append(_PAD[:p])
        parts.append(_U32.pack(len(b) + 1))
        parts.append(b)
        parts.append(b"\x00")
        return o + p + 4 + len(b) + 1
