"""What a bag holds before decoding: its topics (`TopicMeta`) and, per topic, the serialized
messages with their bag timestamps (`RawTopic`); `BagError` for a bag that cannot be used."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np


class BagError(Exception):
    """A bag that cannot be opened, read or decoded; the message says which and why."""


@dataclass
class TopicMeta:
    """One topic of a bag: name, type, message count and the embedded definition (if any)."""

    name: str
    msgtype: str
    count: int = 0
    msgdef: str = ""
    encoding: str = ""        # ros2msg | ros2idl | '' (none embedded)
    digest: str = ""


@dataclass
class RawTopic:
    """The serialized messages of one topic in bag order, with their bag timestamps [ns].

    Messages are held as groups of equal length: (positions in bag order, ascending; uint8 matrix
    with one message per row), which is what the vectorised decoder takes without copying bytes.
    """

    timestamps: np.ndarray
    groups: list

    def __len__(self) -> int:
        return int(self.timestamps.size)

    @classmethod
    def from_list(cls, timestamps: Sequence[int], datas: Sequence[bytes]) -> "RawTopic":
        n = len(datas)
        ts = np.asarray(timestamps, dtype=np.int64)
        if n == 0:
            return cls(ts, [])
        lengths = np.fromiter(map(len, datas), dtype=np.int64, count=n)
        uniq = np.unique(lengths)
        groups = []
        for length in uniq:
            length = int(length)
            if len(uniq) == 1:
                rows, buf = np.arange(n), b"".join(datas)
            else:
                rows = np.nonzero(lengths == length)[0]
                buf = b"".join([datas[int(k)] for k in rows])
            groups.append((rows, np.frombuffer(buf, dtype=np.uint8).reshape(-1, length)))
        return cls(ts, groups)

    def message(self, index: int) -> bytes:
        """Message `index` (in bag order) as bytes."""
        if not 0 <= index < len(self):
            raise IndexError(f"message {index} of {len(self)}")
        for rows, mat in self.groups:
            j = int(np.searchsorted(rows, index))
            if j < rows.size and rows[j] == index:
                return mat[j].tobytes()
        raise IndexError(f"message {index} of {len(self)}: in no group")

    def messages(self) -> list[bytes]:
        """The messages as bytes, in bag order."""
        out: list = [b""] * len(self)
        for rows, mat in self.groups:
            for r, row in zip(rows.tolist(), mat):
                out[r] = row.tobytes()
        return out

    def subset(self, keep: np.ndarray) -> "RawTopic":
        """The messages at the ascending positions `keep`, in the same order."""
        keep = np.asarray(keep, dtype=np.int64)
        position = np.full(len(self), -1, dtype=np.int64)
        position[keep] = np.arange(keep.size)
        groups = []
        for rows, mat in self.groups:
            new_rows = position[rows]
            sel = new_rows >= 0
            if np.any(sel):
                groups.append((new_rows[sel], mat[sel]))
        return RawTopic(self.timestamps[keep], groups)

    def in_time_order(self) -> "RawTopic":
        """The same messages ordered by timestamp (stable: equal stamps keep bag order); a bag
        may hold log times that run backwards (e.g. across chunks or files)."""
        order = np.argsort(self.timestamps, kind="stable")
        if np.array_equal(order, np.arange(order.size)):
            return self
        position = np.empty_like(order)
        position[order] = np.arange(order.size)
        groups = []
        for rows, mat in self.groups:
            new_rows = position[rows]
            sort = np.argsort(new_rows, kind="stable")
            groups.append((new_rows[sort], mat[sort]))
        return RawTopic(self.timestamps[order], groups)


def concat_raw(parts: Sequence[RawTopic]) -> RawTopic:
    """One RawTopic from consecutive parts (files, chunks), equal-length groups merged."""
    if len(parts) == 1:
        return parts[0]
    if not parts:
        return RawTopic(np.zeros(0, dtype=np.int64), [])
    by_len: dict[int, list] = {}
    base = 0
    for p in parts:
        for rows, mat in p.groups:
            by_len.setdefault(mat.shape[1], []).append((rows + base, mat))
        base += len(p)
    groups = [(np.concatenate([r for r, _ in g]), np.concatenate([m for _, m in g]))
              if len(g) > 1 else g[0] for g in by_len.values()]
    return RawTopic(np.concatenate([p.timestamps for p in parts]), groups)
