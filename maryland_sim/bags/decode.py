"""The vectorised CDR decoder: many messages of one type into numpy columns.

Messages made only of primitives, strings, fixed-size arrays of them and nested messages
(LimbError, LimbCommand, AppliedCommands, PointStamped, Clock, ...) are decoded straight from
their CDR layout, the one `bags/cdr_layout.py` plans for the node codec too (a fixed-size
array is its elements in a row, field `name.0`, `name.1`, ...), grouped by string lengths,
without building one Python object per message; anything else goes through the typestore's
`deserialize_cdr` (the two are tested equal on every padding case).
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from maryland_sim.bags.cdr_layout import LENGTH_ALIGN, PRIMITIVES, Kind, LayoutError, plan
from maryland_sim.bags.raw import BagError, RawTopic


class FlatLayout(list):
    """[(dotted field, base type)] of a flat message in CDR order (a fixed-size array is one
    field per element: `name.0`, `name.1`, ...), with `items`, the same fields as the
    vectorised decoder walks them: ("run", segment, names) for primitives in a row, ("array",
    field, names) for a fixed-size array of primitives, ("string", name) for one string."""

    def __init__(self, pairs, items):
        super().__init__(pairs)
        self.items = items


def flat_layout(store, msgtype: str) -> FlatLayout | None:
    """The flat layout of `msgtype` (planned by `bags.cdr_layout`): a message made only of
    primitives, unbounded strings, fixed-size arrays of those and nested messages; None when
    it has sequences, arrays of messages or bounded/wide strings, or is not in `store`."""
    try:
        layout = plan(store, msgtype)
    except LayoutError:
        return None
    pairs: list[tuple[str, str]] = []
    items: list[tuple] = []
    for seg in layout.segments:
        f = seg.first
        name = ".".join(f.path)
        if seg.kind == Kind.SEQUENCE or f.string_bound:
            return None
        if seg.kind == Kind.RUN:
            names = tuple(".".join(g.path) for g in seg.fields)
            items.append(("run", seg, names))
            pairs += [(n, g.base) for n, g in zip(names, seg.fields)]
        elif seg.kind == Kind.STRING:
            items.append(("string", name))
            pairs.append((name, "string"))
        else:
            names = tuple(f"{name}.{j}" for j in range(f.count))
            pairs += [(n, f.base) for n in names]
            if f.is_string:
                items += [("string", n) for n in names]
            else:
                items.append(("array", f, names))
    return FlatLayout(pairs, items)


class _NotFlat(Exception):
    pass


def _column(mat: np.ndarray, at: int, base: str) -> np.ndarray:
    """The primitive `base` at byte `at` of every row of `mat`, as one column."""
    size = PRIMITIVES[base][1]
    col = np.ascontiguousarray(mat[:, at:at + size])
    if base == "bool":
        return col.view("u1").ravel().astype(bool)
    return col.view(_np_type(base).newbyteorder("<")).ravel()


def _walk(rows: np.ndarray, mat: np.ndarray, pos: int, items, i: int, out: dict) -> None:
    """Fill `out` for the messages `rows` (matrix `mat`, one message per row) from item i on,
    every row having item i at payload offset `pos`."""
    width = mat.shape[1] - 4
    while i < len(items):
        item = items[i]
        if item[0] == "string":
            name = item[1]
            pos += -pos % LENGTH_ALIGN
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
                _walk(rows[sel], sub, pos + 4 + slen, items, i + 1, out)
            return
        if item[0] == "run":
            _, seg, names = item
            offsets, size = seg.offsets(pos % 8)
            if pos + size > width:
                raise _NotFlat
            for name, f, off in zip(names, seg.fields, offsets):
                out[name][rows] = _column(mat, 4 + pos + off, f.base)
        else:
            _, f, names = item
            pos += -pos % f.size
            size = f.count * f.size
            if pos + size > width:
                raise _NotFlat
            for j, name in enumerate(names):
                out[name][rows] = _column(mat, 4 + pos + j * f.size, f.base)
        pos += size
        i += 1


def _np_type(base: str):
    if base == "string":
        return object
    if base == "bool":
        return bool
    return np.dtype("<" + PRIMITIVES[base][0]).newbyteorder("=")


def decode_flat(raw: "RawTopic | Sequence[bytes]", layout: FlatLayout) -> dict | None:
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
            _walk(rows, mat, 0, layout.items, 0, out)
    except _NotFlat:
        return None
    return out


def _getpath(obj, dotted: str):
    """The field `dotted` of a message: nested names, and `name.j` for element j of an array."""
    for part in dotted.split("."):
        obj = obj[int(part)] if part.isdigit() else getattr(obj, part)
    return obj


def decode_columns(store, msgtype: str, raw: "RawTopic | Sequence[bytes]", fields: Sequence[str],
                   topic: str = "", undecodable: list | None = None) -> dict[str, np.ndarray]:
    """{field: array} of the dotted `fields` of serialized messages of `msgtype`.

    Flat types take the vectorised CDR path; others, or messages that do not fit the layout,
    go through `store.deserialize_cdr` one by one. A message that cannot be decoded raises
    BagError naming the topic, the message index and the reason; or, when an `undecodable`
    list is given, is left out of the columns and appended to it as (index, reason).
    """
    where = f"topic {topic} " if topic else ""
    if not isinstance(raw, RawTopic):
        raw = RawTopic.from_list([0] * len(raw), raw)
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
    values = {f: np.empty(len(raw), dtype=object) for f in fields}
    good = np.ones(len(raw), dtype=bool)
    for rows, mat in raw.groups:
        cols = None if layout is None else \
            decode_flat(RawTopic(raw.timestamps[rows], [(np.arange(rows.size), mat)]), layout)
        if cols is not None:
            for f in fields:
                values[f][rows] = cols[f]
            continue
        for k, row in zip(rows.tolist(), mat):
            reason = _decode_one(store, msgtype, row.tobytes(), fields, values, k, where)
            if reason:
                if undecodable is None:
                    raise BagError(f"{where}message {k} {reason}")
                undecodable.append((k, reason))
                good[k] = False
    bases = dict(layout) if layout is not None else {}
    out = {}
    for f in fields:
        v = values[f][good]
        if f in bases:
            out[f] = v.astype(_np_type(bases[f]))
        else:
            out[f] = v if v.size and isinstance(v[0], str) else np.asarray(v.tolist())
    return out


def _decode_one(store, msgtype: str, data: bytes, fields, values: dict, k: int,
                where: str) -> str:
    """Decode message `k` into `values[field][k]`; '' when it decodes, else why it does not."""
    try:
        msg = store.deserialize_cdr(data, msgtype)
        got = [_getpath(msg, f) for f in fields]
    except AttributeError as exc:
        raise BagError(f"{where}type {msgtype} has no field {exc.name}") from None
    except Exception as exc:  # noqa: BLE001 - the deserializer raises many kinds
        why = str(exc).splitlines()[0] if str(exc) else ""
        return f"({len(data)} bytes) does not decode as {msgtype}: {type(exc).__name__}: {why}"
    for f, value in zip(fields, got):
        values[f][k] = value
    return ""
