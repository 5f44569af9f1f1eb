"""Per-message digests of rosbag2 sqlite3 storage, and the storage read with them checked.

sqlite3 checks its pages, not the rows in them: a flipped bit in a message's data reads back
without complaint. The rig's sqlite3 writer therefore stores, in a table of its own that rosbag2
and rosbags ignore (`DIGEST_TABLE`), the CRC32 of every message row (its topic id, timestamp
and data), and `read_checked` reads the messages straight from the file with each one that has
a digest checked. A file without the table (e.g. written by `ros2 bag record`) reads unchecked.
"""

from __future__ import annotations

import sqlite3
import struct
import zlib
from dataclasses import dataclass, field
from pathlib import Path

DIGEST_TABLE = "maryland_message_crc32"
DIGEST_SCHEMA = f"""
CREATE TABLE {DIGEST_TABLE}(message_id INTEGER PRIMARY KEY, crc32 INTEGER NOT NULL);
"""


def message_digest(topic_id: int, timestamp_ns: int, data: bytes) -> int:
    """CRC32 of one message row: topic id and timestamp (int64, little-endian), then data."""
    return zlib.crc32(data, zlib.crc32(struct.pack("<qq", int(topic_id), int(timestamp_ns))))


def has_digests(path: Path) -> bool:
    """Whether db3 `path` holds the digest table."""
    con = sqlite3.connect(f"file:{path}?mode=ro", uri=True)
    try:
        return con.execute("SELECT count(*) FROM sqlite_master WHERE type = 'table' AND "
                           "name = ?", (DIGEST_TABLE,)).fetchone()[0] == 1
    finally:
        con.close()


def unchecked_note(files: list[Path]) -> str:
    """A note naming the db3 `files` without digests ('' when every one has them)."""
    try:
        plain = [f.name for f in files if not has_digests(f)]
    except sqlite3.Error:             # a damaged file: its damage is reported where it is read
        return ""
    if not plain:
        return ""
    return (f"{', '.join(plain)}: sqlite3 storage without per-message digests (e.g. written "
            f"by ros2 bag record): its messages cannot be checked for damage; mcap storage "
            f"(the default) checks every chunk's CRC")


@dataclass
class CheckedRead:
    """The messages of some topics of one db3 file, in row order, and what the check found."""

    stamps: dict[str, list] = field(default_factory=dict)
    datas: dict[str, list] = field(default_factory=dict)
    #: (topic, index of the message in the topic's rows, row id) of messages whose digest
    #: does not match (left out of stamps and datas)
    damaged: list[tuple[str, int, int]] = field(default_factory=list)
    unchecked: int = 0                 # messages without a digest
    digests: bool = False              # whether the file holds the digest table


def read_checked(path: Path, topics: list[str]) -> CheckedRead:
    """The messages of `topics` in db3 `path`, each with a digest checked against it."""
    out = CheckedRead({t: [] for t in topics}, {t: [] for t in topics})
    digests = out.digests = has_digests(path)
    join = (f"LEFT JOIN {DIGEST_TABLE} d ON d.message_id = m.id" if digests else "")
    crc = "d.crc32" if digests else "NULL"
    marks = ",".join("?" * len(topics))
    con = sqlite3.connect(f"file:{path}?mode=ro", uri=True)
    try:
        rows = con.execute(
            f"SELECT m.id, t.name, m.topic_id, m.timestamp, m.data, {crc} FROM messages m "
            f"JOIN topics t ON t.id = m.topic_id {join} WHERE t.name IN ({marks}) "
            f"ORDER BY m.id", topics)
        index = dict.fromkeys(topics, 0)
        for row_id, name, topic_id, ts, data, digest in rows:
            k = index[name]
            index[name] = k + 1
            if digest is None:
                out.unchecked += 1
            elif message_digest(topic_id, ts, data) != digest:
                out.damaged.append((name, k, row_id))
                continue
            out.stamps[name].append(ts)
            out.datas[name].append(bytes(data))
    finally:
        con.close()
    return out
