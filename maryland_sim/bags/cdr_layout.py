"""The CDR layout of a message type, planned once from its rosbags field definitions: the one
description of field order, sizes and alignment that the node codec (`ros/cdr.py`) and the bag
decoder (`bags/decode.py`) both read.

Plain CDR (XCDR1) aligns every primitive to its own size (8 at most), counted from the start of
the payload, after the 4-byte encapsulation header; a string is a uint32 length (its bytes and
the terminating NUL) aligned to 4, then the bytes; a sequence is a uint32 count aligned to 4,
then its elements, each aligned to its size (an empty one is its count alone). So a run of
primitives between two variable-length fields has one layout per start offset mod 8, which
`Segment.offsets` gives.
"""

from __future__ import annotations

import weakref
from dataclasses import dataclass, field
from enum import IntEnum

from rosbags.interfaces import Nodetype

#: struct format character and size (bytes) of each primitive of rosbags' type system.
PRIMITIVES: dict[str, tuple[str, int]] = {
    "bool": ("?", 1), "byte": ("B", 1), "char": ("B", 1), "octet": ("B", 1),
    "int8": ("b", 1), "uint8": ("B", 1), "int16": ("h", 2), "uint16": ("H", 2),
    "int32": ("i", 4), "uint32": ("I", 4), "int64": ("q", 8), "uint64": ("Q", 8),
    "float32": ("f", 4), "float64": ("d", 8),
}
#: Alignment (bytes) of a string's length and a sequence's count.
LENGTH_ALIGN = 4
#: What a layout can hold, for the error that names a field it cannot.
SUPPORTED = ("basic types, strings, nested messages and arrays or sequences of basic types or "
             "strings")


class Kind(IntEnum):
    """What a segment of the wire is."""
    RUN = 0        # primitives in a row, one layout per start offset mod 8
    STRING = 1     # one string
    ARRAY = 2      # a fixed-size array of primitives or of strings
    SEQUENCE = 3   # a sequence of primitives or of strings


class LayoutError(ValueError):
    """A message type with a field no CDR layout here can hold."""


@dataclass(frozen=True)
class Field:
    """One field of the flattened message: `path` from the outermost type
    (('header', 'stamp', 'sec')), its element's base type ('float64', 'string'), `count` (the
    size of a fixed array, 0 otherwise) and `bound` (of a bounded string or sequence, 0
    for none)."""
    path: tuple[str, ...]
    base: str
    count: int = 0
    bound: int = 0
    string_bound: int = 0

    @property
    def is_string(self) -> bool:
        return self.base == "string"

    @property
    def char(self) -> str:
        """The struct format character of one element (a string's: its uint32 length)."""
        return "I" if self.is_string else PRIMITIVES[self.base][0]

    @property
    def size(self) -> int:
        """The size and alignment of one element in bytes (a string's: its length's)."""
        return LENGTH_ALIGN if self.is_string else PRIMITIVES[self.base][1]


@dataclass(frozen=True)
class Segment:
    """A piece of the wire: a run of primitives (`fields`, several) or one string, array or
    sequence (`fields`, one)."""
    kind: Kind
    fields: tuple[Field, ...]
    _offsets: dict = field(default_factory=dict, compare=False, repr=False)

    @property
    def first(self) -> Field:
        """The segment's first field (a string's, array's or sequence's only one)."""
        return self.fields[0]

    def offsets(self, phase: int) -> tuple[tuple[int, ...], int]:
        """For a run starting at a payload offset = `phase` mod 8: each field's offset from the
        run's start, and the run's size (its padding included)."""
        got = self._offsets.get(phase)
        if got is None:
            out, o = [], phase
            for f in self.fields:
                o += -o % f.size
                out.append(o - phase)
                o += f.size
            got = self._offsets[phase] = (tuple(out), o - phase)
        return got


@dataclass(frozen=True)
class Layout:
    """The planned wire of one message type: `fields` in wire order and the same fields as
    `segments`."""
    msgtype: str
    fields: tuple[Field, ...]
    segments: tuple[Segment, ...]


def _base_of(detail, where: str) -> tuple[str, int]:
    base, bound = detail
    if base != "string" and base not in PRIMITIVES:
        raise LayoutError(f"{where}: a {base} has no CDR layout here ({SUPPORTED} do)")
    return base, bound


def _flatten(store, msgtype: str, path: tuple, out: list, root: str) -> None:
    try:
        _, fields = store.fielddefs[msgtype]
    except KeyError:
        raise LayoutError(f"{root}: the typestore has no type {msgtype}") from None
    for name, (node, detail) in fields:
        where_path = path + (name,)
        where = f"{root}.{'.'.join(where_path)}"
        if node == Nodetype.NAME:
            _flatten(store, detail, where_path, out, root)
        elif node == Nodetype.BASE:
            base, bound = _base_of(detail, where)
            out.append(Field(where_path, base, string_bound=bound if base == "string" else 0))
        elif node in (Nodetype.ARRAY, Nodetype.SEQUENCE):
            (elem_node, elem), size = detail
            kind = "array" if node == Nodetype.ARRAY else "sequence"
            if elem_node != Nodetype.BASE:
                raise LayoutError(f"{where}: a {kind} of messages has no CDR layout here "
                                  f"({SUPPORTED} do)")
            base, string_bound = _base_of(elem, where)
            if node == Nodetype.ARRAY:
                out.append(Field(where_path, base, count=size, string_bound=string_bound))
            else:
                out.append(Field(where_path, base, count=-1, bound=size,
                                 string_bound=string_bound))
        else:
            raise LayoutError(f"{where}: a {node!r} has no CDR layout here ({SUPPORTED} do)")


def _segments(fields: list[Field]) -> tuple[Segment, ...]:
    out: list[Segment] = []
    run: list[Field] = []
    for f in fields:
        if f.count == 0 and not f.is_string:
            run.append(f)
            continue
        if run:
            out.append(Segment(Kind.RUN, tuple(run)))
            run = []
        kind = Kind.SEQUENCE if f.count < 0 else Kind.ARRAY if f.count else Kind.STRING
        out.append(Segment(kind, (f,)))
    if run:
        out.append(Segment(Kind.RUN, tuple(run)))
    return tuple(out)


#: Layouts planned so far, per typestore (kept no longer than the store).
_PLANNED: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def plan(store, msgtype: str) -> Layout:
    """The CDR layout of `msgtype` ('sensor_msgs/msg/JointState') from `store`'s field
    definitions, planned once per store. Raises LayoutError naming the first field it cannot
    hold."""
    planned = _PLANNED.setdefault(store, {})
    layout = planned.get(msgtype)
    if layout is None:
        fields: list[Field] = []
        _flatten(store, msgtype, (), fields, msgtype)
        layout = planned[msgtype] = Layout(msgtype, tuple(fields), _segments(fields))
    return layout
