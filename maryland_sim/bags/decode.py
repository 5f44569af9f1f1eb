"""The vectorised CDR decoder: many messages of one type into numpy columns.

Messages made only of primitives, strings, fixed-size arrays of them and nested messages
(LimbError, LimbCommand, AppliedCommands, PointStamped, Clock, ...) are decoded straight from
their fixed CDR layout (a fixed-size array is its elements in a row, field `name.0`, `name.1`,
...), grouped by string lengths, without building one Python object per message; anything else goes through the
typestore's `deserialize_cdr` (the two are tested equal on every padding case).
"""

from __future__ import annotations

from typing import Sequence

import numpy as np
from rosbags.interfaces import Nodetype

from maryland_sim.bags.raw import BagError, RawTopic

_PRIMS = {
    "bool": ("u1", 1), "byte": ("u1", 1), "char": ("u1", 1), "octet": ("u1", 1),
    "int8": ("i1", 1), "uint8": ("u1", 1), "int16": ("<i2", 2), "uint16": ("<u2", 2),
    "int32": ("<i4", 4), "uint32": ("<u4", 4), "int64": ("<i8", 8), "uint64": ("<u8", 8),
    "float32": ("<f4", 4), "float64": ("<f8", 8),
}


def flat_layout(store, msgtype: str, prefix: str = "") -> list[tuple[str, str]] | None:
    """[(dotted field, base type)] of a message made only of primitives, strings, fixed-size
    arrays of those (one field per element: `name.0`, `name.1`, ...) and nested messages, in
    CDR order; None when it has sequences, arrays of messages or bounded/wide strings."""
    try:
        _, fields = store.fielddefs[msgtype]
    except KeyError:
        return None
    out: list[tuple[str, str]] = []
    for name, (node, detail) in fields:
        if node == Nodetype.NAME:
            sub = flat_layout(store, detail, f"{prefix}{name}.")
            if sub is None:
                return None
            out += sub
        elif node == Nodetype.BASE:
            base = _flat_base(detail)
            if base is None:
                return None
            out.append((prefix + name, base))
        elif node == Nodetype.ARRAY:
            (elem_node, elem), count = detail
            base = _flat_base(elem) if elem_node == Nodetype.BASE else None
            if base is None:
                return None
            out += [(f"{prefix}{name}.{j}", base) for j in range(count)]
        else:
            return None
    return out


def _flat_base(detail) -> str | None:
    """The base type of a field the flat layout can hold (a primitive, an unbounded string)."""
    base, bound = detail
    if base == "string" and not bound:
        return "string"
    return base if base in _PRIMS else None


class _NotFlat(Exception):
    pass


def _walk(rows: np.ndarray, mat: np.ndarray, pos: int, layout, i: int, out: dict) -> None:
    """Fill `out` for the messages `rows` (matrix `mat`, one message per row) from field i on,
    every row having field i at payload offset `pos`."""
    width = mat.shape[1] - 4
    while i < len(layout):
        name, base = layout[i]
        if base == "string":
            pos += -pos % 4
            if pos + 4 > width:
                raise _NotFlat
            lens = np.ascontiguousarray(mat[:, 4 + pos:8 + pos]).view("<u4").ravel()
            for slen in np.unique(lens):
                slen = int(slen)
                sel = np.nonzero(lens == slen)[0]
                if slen == 0 or pos + 4 + slen > width:
                    raise _NotFlat
                sub = mat[sel]
                if slen > 1:
                    raw = np.ascontiguousarray(sub[:, 8 + pos:8 + pos + slen - 1]).view(
                        f"S{slen - 1}").ravel()
                    uniq, inv = np.unique(raw, return_inverse=True)
                    vals = np.array([u.decode("utf-8", "replace") for u in uniq], dtype=object)
                    out[name][rows[sel]] = vals[inv.ravel()]
                else:
                    out[name][rows[sel]] = ""
                _walk(rows[sel], sub, pos + 4 + slen, layout, i + 1, out)
            return
        fmt, size = _PRIMS[base]
        pos += -pos % size
        if pos + size > width:
            raise _NotFlat
        col = np.ascontiguousarray(mat[:, 4 + pos:4 + pos + size]).view(fmt).ravel()
        out[name][rows] = col.astype(bool) if base == "bool" else col
        pos += size
        i += 1


def _np_type(base: str):
    if base == "string":
        return object
    if base == "bool":
        return bool
    return np.dtype(_PRIMS[base][0]).newbyteorder("=")


def decode_flat(raw: "RawTopic | Sequence[bytes]", layout: list[tuple[str, str]]) -> dict | None:
    """Columns {field: array} of little-endian CDR messages of a flat layout, or None when some
    message does not fit it (another encapsulation, or a length that does not add up)."""
    if not isinstance(raw, RawTopic):
        raw = RawTopic.from_list([0] * len(raw), raw)
    n = len(raw)
    out = {name: np.empty(n, dtype=_np_type(base)) for name, base in layout}
    try:
        for rows, mat in raw.groups:
            if mat.shape[1] < 4 or np.any(mat[:, 0] != 0) or np.any(mat[:, 1] != 1):
                return None                     # CDR_LE (0x0001) only
            _walk(rows, mat, 0, layout, 0, out)
    except _NotFlat:
        return None
    return out


def _getpath(obj, dotted: str):
    """The field `dotted` of a message: nested names, and `name.j` for element j of an array."""
    for part in dotted.split("."):
        obj = obj[int(part)] if part.isdigit() else getattr(obj, part)
    return obj


def decode_columns(store, msgtype: str, raw: "RawTopic | Sequence[bytes]", fields: Sequence[str],
                   topic: str = "") -> dict[str, np.ndarray]:
    """{field: array} of the dotted `fields` of serialized messages of `msgtype`.

    Flat types take the vectorised CDR path; others, or messages that do not fit the layout,
    go through `store.deserialize_cdr` one by one. Raises BagError naming the topic, the
    message index and the reason when a message cannot be decoded.
    """
    where = f"topic {topic} " if topic else ""
    layout = flat_layout(store, msgtype)
    if layout is not None:
        names = {name for name, _ in layout}
        missing = [f for f in fields if f not in names]
        if missing:
            raise BagError(f"{where}type {msgtype} has no field(s) {', '.join(missing)}")
        cols = decode_flat(raw, layout)
        if cols is not None:
            return {f: cols[f] for f in fields}
    if msgtype not in store.fielddefs:
        raise BagError(f"{where}cannot decode type {msgtype}: the bag embeds no definition for "
                       f"it and it is not one of the known types")
    datas = raw.messages() if isinstance(raw, RawTopic) else raw
    values: dict[str, list] = {f: [] for f in fields}
    for k, data in enumerate(datas):
        try:
            msg = store.deserialize_cdr(data, msgtype)
            for f in fields:
                values[f].append(_getpath(msg, f))
        except AttributeError as exc:
            raise BagError(f"{where}type {msgtype} has no field {exc.name}") from None
        except Exception as exc:  # noqa: BLE001 - the deserializer raises many kinds
            raise BagError(f"{where}message {k} ({len(data)} bytes) does not decode as "
                           f"{msgtype}: {type(exc).__name__}: {exc}") from None
    out = {}
    for f in fields:
        v = values[f]
        out[f] = np.array(v, dtype=object) if v and isinstance(v[0], str) else np.asarray(v)
    return out


