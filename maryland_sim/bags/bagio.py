"""rosbag2 input for the rig, on public APIs (no rclpy), and the one place the bags layer is
imported from.

- `open_bag()`: opens a bag folder, or one `.mcap` / `.db3` file, through rosbags' public
  `AnyReader`, whose typestore is built from the definitions the bag embeds (the rig's own types
  serve bags that embed none). A bag its writer did not close (killed), or whose data is damaged
  (an mcap chunk failing its CRC, an sqlite3 file with a corrupt page), is an error naming what
  was found, unless `recover=True` (`maryland analyze --recover`): then `maryland_sim.bags.
  recovery` salvages what can be read and `OpenBag.warnings` says what was lost. The topics
  and counts are the storage's own; metadata.yaml is checked (`bag_metadata`: garbage is one
  line, a disagreement with the storage one warning).
- `OpenBag.read()`: the serialized messages of some topics as `RawTopic`s in time order. Complete
  mcap files are read through their chunk and message indexes with mcap's public record readers
  (every chunk's CRC checked), the messages cut out of each chunk with numpy; anything else goes
  through AnyReader's message loop. Both give the same messages (tested). sqlite3 files are
  read directly, each message's digest checked where the rig's writer stored one
  (`sqlite_digests`); a message failing it is damage, as a chunk failing its CRC is.
- `OpenBag.decode()`: the columns of one topic, a message that does not decode left out with
  a warning naming the topic and its index.
- `decode_columns()` (module `decode`): the vectorised CDR decoder.
- `BagWriter` (module `writer`) and the rig's types (module `typestore`), re-exported here.
"""

from __future__ import annotations

import re
import sqlite3
import struct
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Literal

import numpy as np
from mcap.data_stream import ReadDataStream
from mcap.reader import SeekingReader
from mcap.records import Chunk
from mcap.stream_reader import CRCValidationError, get_chunk_data_stream
from rosbags.highlevel import AnyReader

from maryland_sim.bags import recovery
from maryland_sim.bags.bag_metadata import disagreement, read_metadata, reader_paths
from maryland_sim.bags.decode import decode_columns, decode_flat, flat_layout
from maryland_sim.bags.raw import BagError, RawTopic, TopicMeta, concat_raw
from maryland_sim.bags.sqlite_digests import read_checked, unchecked_note
from maryland_sim.bags.typestore import (
    BASE_STORE,
    MARYLAND_MSGS,
    REPO_MSG,
    RIG_TOPIC_TYPES,
    ROS_DISTRO,
    known_type,
    maryland_definitions,
    message,
    msg_dirs,
    new_typestore,
    rig_typestore,
    serialize,
)
from maryland_sim.bags.writer import STORAGES, BagWriter, qos_profile, qos_record

_MCAP_MAGIC = b"\x89MCAP0\r\n"
_SQLITE_MAGIC = b"SQLite format 3\x00"
_EXPECTED = ("expected a rosbag2 bag: a folder holding metadata.yaml and .mcap or .db3 storage "
             "files, or a single .mcap or .db3 file")
RECOVER_HINT = "add --recover to analyse what can be recovered"
#: How many damaged or undecodable messages a warning names one by one.
_NAMED = 5
#: Message record header in an mcap chunk: opcode, length, channel id, sequence, log and
#: publish time (mcap spec, Message record) [bytes].
_MESSAGE_HEAD = 1 + 8 + 2 + 4 + 8 + 8


@dataclass
class OpenBag:
    """A bag opened for reading; use as a context manager or call close()."""

    path: Path
    storage: str
    files: list[Path]
    topics: dict[str, TopicMeta]
    message_count: int
    recovered: bool = False
    warnings: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)     # normal but worth knowing
    recover: bool = False                               # damage is left out, not an error
    _reader: Any = field(default=None, repr=False)      # the AnyReader while open
    _read_files: list[Path] = field(default_factory=list, repr=False)
    _tmp: tempfile.TemporaryDirectory | None = field(default=None, repr=False)

    def __enter__(self) -> "OpenBag":
        return self

    def __exit__(self, *exc) -> Literal[False]:
        self.close()
        return False

    def close(self) -> None:
        if self._reader is not None:
            self._reader.close()
            self._reader = None
        if self._tmp is not None:
            self._tmp.cleanup()
            self._tmp = None

    def typestore(self, msgtype: str):
        """The typestore to decode `msgtype` with: AnyReader's, built from the definitions the
        bag embeds (so a bag made with another version of a message decodes as it was
        written), or the rig's own when the bag embeds none for it."""
        store = self._reader.typestore
        return store if msgtype in store.fielddefs else rig_typestore()

    def read(self, topics: Iterable[str]) -> dict[str, RawTopic]:
        """{topic: RawTopic in time order} of the given topics (those the bag lacks are left
        out). Raises BagError when the data turns out to be damaged."""
        wanted = [t for t in dict.fromkeys(topics) if t in self.topics]
        if not wanted:
            return {}
        if self.storage == "mcap" and not self._reader_compressed():
            parts: dict[str, list] = {t: [] for t in wanted}
            for f in self._read_files:
                got = read_mcap_indexed(f, set(wanted))
                if got is None:
                    break
                for topic, raw in got.items():
                    parts[topic].append(raw)
            else:                                          # every file had its indexes
                return {t: concat_raw(parts[t]).in_time_order() for t in wanted}
        if self.storage == "sqlite3" and not self._reader_compressed():
            return self._read_sqlite(wanted)
        conns = [c for c in self._reader.connections if c.topic in wanted]
        stamps: dict[str, list] = {t: [] for t in wanted}
        datas: dict[str, list] = {t: [] for t in wanted}
        try:
            for conn, ts, data in self._reader.messages(connections=conns):
                stamps[conn.topic].append(ts)
                datas[conn.topic].append(data)
        except Exception as exc:  # noqa: BLE001 - rosbags, sqlite3 and decompressors alike
            raise BagError(f"{self.path}: reading its messages failed, the storage is damaged "
                           f"({type(exc).__name__}: {exc}); {RECOVER_HINT}") from None
        return {t: RawTopic.from_list(stamps[t], datas[t]).in_time_order() for t in wanted}

    def _read_sqlite(self, wanted: list[str]) -> dict[str, RawTopic]:
        """read() of sqlite3 files, straight from each file with every digest checked."""
        stamps: dict[str, list] = {t: [] for t in wanted}
        datas: dict[str, list] = {t: [] for t in wanted}
        for f in self._read_files:
            try:
                got = read_checked(f, wanted)
            except sqlite3.Error as exc:
                raise BagError(f"{self.path}: reading its messages failed, the storage is "
                               f"damaged (sqlite3: {exc}); {RECOVER_HINT}") from None
            for t in wanted:
                stamps[t] += got.stamps[t]
                datas[t] += got.datas[t]
            if got.damaged:
                self._digest_damage(f, got.damaged)
            if got.unchecked and got.digests:
                self._warn(f"{f.name}: {got.unchecked} message(s) of {', '.join(wanted)} have "
                           f"no digest and could not be checked for damage")
        return {t: RawTopic.from_list(stamps[t], datas[t]).in_time_order() for t in wanted}

    def _digest_damage(self, file: Path, damaged: list) -> None:
        """A BagError for messages failing their digest, or with `recover` a warning (the
        messages are then left out)."""
        named = ", ".join(f"{t} message {k} (row {row})" for t, k, row in damaged[:_NAMED])
        more = ", ..." if len(damaged) > _NAMED else ""
        if not self.recover:
            raise BagError(f"{file}: {len(damaged)} message(s) fail their digest check, the "
                           f"data is damaged: {named}{more}; {RECOVER_HINT} (the damaged "
                           f"messages are then left out)")
        self.recovered = True
        self._warn(f"{file.name}: {len(damaged)} message(s) fail their digest check (the data "
                   f"is damaged) and were left out: {named}{more}")

    def _warn(self, text: str) -> None:
        if text not in self.warnings:
            self.warnings.append(text)

    def decode(self, topic: str, msgtype: str, fields, raw: RawTopic | None = None,
               required: bool = False) -> tuple[dict, RawTopic]:
        """(columns, raw messages) of `topic` (`raw`, or read now) decoded as `msgtype`: a
        message that does not decode is left out, with a warning naming the topic and its
        index (in time order). With `required`, a topic none of whose messages decodes is a
        BagError naming the first."""
        if raw is None:
            raw = self.read([topic])[topic]
        bad: list = []
        cols = decode_columns(self.typestore(msgtype), msgtype, raw, fields, topic=topic,
                              undecodable=bad)
        if not bad:
            return cols, raw
        k, reason = bad[0]
        if required and len(bad) == len(raw):
            raise BagError(f"topic {topic} message {k} {reason}")
        index = [j for j, _ in bad]
        named = ", ".join(map(str, index[:_NAMED])) + (", ..." if len(bad) > _NAMED else "")
        self._warn(f"topic {topic}: {len(bad)} of {len(raw)} message(s) do not decode and "
                   f"were left out (messages {named}; the first {reason})")
        return cols, raw.subset(np.setdiff1d(np.arange(len(raw)), index))

    def _reader_compressed(self) -> bool:
        """Whether rosbag2 compressed the files or messages (not chunks: those mcap decodes)."""
        return any(r.compression_mode for r in self._reader.readers)


def read_mcap_indexed(path: Path, wanted: set) -> dict[str, RawTopic] | None:
    """Messages of the `wanted` topics of a complete mcap file, found through its chunk and
    message indexes (mcap's SeekingReader summary and Chunk records; each chunk decompressed
    and its CRC checked by mcap's get_chunk_data_stream) and cut out of each chunk with numpy
    at the offsets its message index gives, without per-message Python work.

    Returns None when the file lacks the indexes this needs (the caller then takes AnyReader's
    message loop); raises BagError naming the chunk when a chunk fails its CRC check.
    """
    with path.open("rb") as f:
        summary = SeekingReader(f).get_summary()
        if summary is None or not summary.chunk_indexes:
            return None
        chans = {cid: ch.topic for cid, ch in summary.channels.items() if ch.topic in wanted}
        acc: dict[str, list] = {t: [] for t in set(chans.values())}
        for ci in sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset):
            mine = {cid: off for cid, off in ci.message_index_offsets.items() if cid in chans}
            if not mine:
                continue
            f.seek(ci.chunk_start_offset + 9)                # opcode (1) and length (8)
            chunk = Chunk.read(ReadDataStream(f))
            try:
                stream, size = get_chunk_data_stream(chunk, validate_crc=True)
            except CRCValidationError:
                raise BagError(f"{path}: the chunk at byte {ci.chunk_start_offset} (log times "
                               f"{ci.message_start_time} to {ci.message_end_time} ns) fails its "
                               f"CRC check: the data is damaged; {RECOVER_HINT} (the chunk's "
                               f"messages are then left out)") from None
            buf = np.frombuffer(stream.read(size), dtype=np.uint8)
            for cid, off in mine.items():
                raw = _cut_messages(f, off, cid, buf)
                if raw is None:
                    return None
                acc[chans[cid]].append(raw)
    return {topic: concat_raw(parts) for topic, parts in acc.items()}


def _cut_messages(f, index_offset: int, cid: int, buf: np.ndarray) -> RawTopic | None:
    """The messages of channel `cid` in chunk data `buf`, at the (log time, offset) entries of
    the MessageIndex record at `index_offset` (in chunk order, by log time); None if the index
    or the records do not look as the mcap spec lays them out."""
    f.seek(index_offset)
    head = f.read(15)                                  # opcode, length, channel id, entries size
    if len(head) != 15:
        return None
    op, _, chid, n_bytes = struct.unpack("<BQHI", head)
    if op != 0x07 or chid != cid or n_bytes % 16:
        return None
    pairs = np.frombuffer(f.read(n_bytes), dtype="<u8").reshape(-1, 2)
    order = np.lexsort((pairs[:, 1], pairs[:, 0]))
    ts, offs = pairs[order, 0].astype(np.int64), pairs[order, 1].astype(np.int64)
    if offs.size and offs.max() + _MESSAGE_HEAD > buf.size:
        return None
    lens = buf[offs[:, None] + np.arange(1, 9)].copy().view("<u8").ravel().astype(np.int64)
    chans = buf[offs[:, None] + np.arange(9, 11)].copy().view("<u2").ravel()
    if np.any(buf[offs] != 0x05) or np.any(chans != cid) or np.any(lens < 22) or \
            np.any(offs + 9 + lens > buf.size):
        return None
    dlen = lens - 22
    groups = []
    for length in np.unique(dlen):
        rows = np.nonzero(dlen == length)[0]
        groups.append((rows, buf[(offs[rows] + _MESSAGE_HEAD)[:, None] + np.arange(int(length))]))
    return RawTopic(ts, groups)


# ------------------------------------------------------------------------------------ open
def _natural_key(p: Path):
    return [int(s) if s.isdigit() else s for s in re.split(r"(\d+)", p.name)]


def _storage_files(folder: Path) -> list[Path]:
    files = [p for p in folder.iterdir() if p.is_file() and p.suffix in (".mcap", ".db3")]
    return sorted(files, key=_natural_key)


def _sniff(path: Path) -> str:
    """'mcap', 'sqlite3' or '' from a file's first bytes."""
    try:
        with path.open("rb") as f:
            head = f.read(16)
    except OSError as exc:
        raise BagError(f"{path}: cannot read: {exc.strerror}") from None
    if not head and path.suffix in (".mcap", ".db3"):
        raise BagError(f"{path}: the storage file is empty (0 bytes): its writer stopped before "
                       f"writing anything; nothing to recover")
    if head.startswith(_MCAP_MAGIC):
        return "mcap"
    if head.startswith(_SQLITE_MAGIC):
        return "sqlite3"
    return ""


def _locate(path: Path) -> tuple[Path, list[Path], str]:
    """(bag path, storage files, storage kind) of what the user named; BagError if no bag."""
    if not path.exists():
        raise BagError(f"{path}: no such file or folder; {_EXPECTED}")
    if path.is_file() and path.name == "metadata.yaml":
        path = path.parent
    if path.is_file():
        kind = _sniff(path)
        if not kind:
            raise BagError(f"{path}: not a bag (neither an mcap nor an sqlite3 file); {_EXPECTED}")
        return path, [path], kind
    files = _storage_files(path)
    kinds = {_sniff(p) for p in files}
    if "" in kinds:
        bad = [p.name for p in files if not _sniff(p)]
        raise BagError(f"{path}: not a bag: {', '.join(bad)} is neither mcap nor sqlite3; "
                       f"{_EXPECTED}")
    if not files:
        what = ("holds metadata.yaml but none of the storage files it lists"
                if (path / "metadata.yaml").exists() else
                "has neither metadata.yaml nor .mcap/.db3 files")
        raise BagError(f"{path}: not a bag: the folder {what}; {_EXPECTED}")
    if len(kinds) > 1:
        raise BagError(f"{path}: mixes mcap and sqlite3 files; {_EXPECTED}")
    return path, files, kinds.pop()


def _any_reader(paths: list[Path]) -> AnyReader:
    reader = AnyReader(paths, default_typestore=rig_typestore())
    reader.open()
    return reader


def _damage(files: list[Path], kind: str) -> list[str]:
    """What a full check finds wrong in storage files that open (chunk CRCs, sqlite3 pages)."""
    found = []
    for f in files:
        if kind == "mcap":
            found += [f"{f.name}: {d}" for d in recovery.mcap_chunk_damage(f)]
        elif damage := recovery.sqlite_damage(f):
            found.append(f"{f.name}: sqlite3 reports it damaged ({damage})")
    return found


def open_bag(path: str | Path, *, recover: bool = False) -> OpenBag:
    """Open a rosbag2 bag (folder, .mcap or .db3) for reading.

    Raises BagError if it is no bag, or if it is cut or damaged and `recover` is False (the
    message says what was found). With `recover`, damaged storage files are salvaged (see
    `maryland_sim.bags.recovery`) and `warnings` says what was found and lost.
    """
    path, files, kind = _locate(Path(path))
    bag = OpenBag(path=path, storage=kind, files=files, topics={}, message_count=0,
                  recover=recover)
    try:
        closed = path.is_file() or (path / "metadata.yaml").exists()
        reason = "" if closed else ("no metadata.yaml (its writer did not close the bag, e.g. "
                                    "it was killed)")
        meta = _checked_metadata(bag) if closed and path.is_dir() else None
        if closed and not any(recovery.hot_journal(f) for f in files):
            try:
                bag._reader = _any_reader(reader_paths(path, files, meta))
                bag._read_files = files
            except Exception as exc:  # noqa: BLE001 - a damaged file raises many kinds in rosbags
                reason = f"it does not open as a complete bag ({type(exc).__name__}: {exc})"
            if bag._reader is not None and recover:
                damage = _damage(files, kind)
                if damage:
                    bag.close()
                    reason = "; ".join(damage)
        elif closed:
            reason = "an sqlite3 file has a hot journal (its writer was killed in a transaction)"
        if bag._reader is None:
            _recover(bag, reason, recover)
        _list_topics(bag)
        _compare_metadata(bag, meta)
        if bag.storage == "sqlite3" and (note := unchecked_note(bag._read_files)):
            bag.notes.append(note)
    except BaseException:
        bag.close()
        raise
    return bag


def _checked_metadata(bag: OpenBag) -> dict | None:
    """The bag's metadata.yaml (`bag_metadata.read_metadata`); when it is no rosbag2 metadata,
    a BagError, or with `recover` a warning and None (the storage files are read alone)."""
    try:
        return read_metadata(bag.path)
    except BagError as exc:
        if not bag.recover:
            raise BagError(f"{exc}; add --recover to analyse the storage files without it") \
                from None
        bag.warnings.append(f"{exc}; the storage files were read without it (--recover)")
        bag.recovered = True
        return None


def _compare_metadata(bag: OpenBag, meta: dict | None) -> None:
    """One warning when metadata.yaml and the storage read disagree (not for a recovered
    bag, whose losses recovery reports, nor one read through its metadata)."""
    if meta is None or bag.recovered or bag._read_files != bag.files or \
            reader_paths(bag.path, bag.files, meta) != bag.files:
        return
    found = disagreement(meta, bag.storage, bag.files, bag.topics)
    if found:
        more = "; ..." if len(found) > _NAMED else ""
        bag.warnings.append(f"{bag.path / 'metadata.yaml'} disagrees with the storage, which "
                            f"the analysis reads: {'; '.join(found[:_NAMED])}{more}")


def _recover(bag: OpenBag, reason: str, recover: bool) -> None:
    """Salvage every storage file of `bag` into a private folder and open the copies; without
    `recover`, raise BagError saying what the salvage found instead."""
    bag._tmp = tempfile.TemporaryDirectory(prefix="maryland-bag-")
    out = Path(bag._tmp.name)
    found: list[str] = []             # what salvage found amiss, one line each
    copies: list[Path] = []
    for f in bag.files:
        if bag.storage == "mcap":
            copy = out / f.name
            found += recovery.salvage_mcap(f, copy)
        else:
            sub = out / f"{len(copies)}"
            sub.mkdir()
            copy, more = recovery.salvage_sqlite(f, sub)
            found += more
        copies.append(copy)
    if not recover:
        raise BagError(f"{bag.path}: {reason}; found: {'; '.join(found) or 'nothing amiss'}; "
                       f"{RECOVER_HINT}")
    bag.recovered = True
    bag.warnings.append(f"{bag.path.name}: {reason}; read with --recover from a salvaged copy "
                        f"(the bag is unchanged)")
    bag.warnings += found
    try:
        bag._reader = _any_reader(copies)
    except Exception as exc:  # noqa: BLE001 - as in open_bag
        raise BagError(f"{bag.path}: even the salvaged copy does not open "
                       f"({type(exc).__name__}: {exc}); nothing to recover") from None
    bag._read_files = copies


def _list_topics(bag: OpenBag) -> None:
    """Fill bag.topics (one entry per topic, counts summed over files) and message_count."""
    for c in bag._reader.connections:
        fmt = {"MSG": "ros2msg", "IDL": "ros2idl"}.get(c.msgdef.format.name, "")
        have = bag.topics.get(c.topic)
        if have is None:
            bag.topics[c.topic] = TopicMeta(c.topic, c.msgtype, c.msgcount,
                                            c.msgdef.data if fmt else "", fmt, c.digest)
        elif have.msgtype != c.msgtype:
            raise BagError(f"{bag.path}: topic {c.topic} has type {c.msgtype} in one file and "
                           f"{have.msgtype} in another")
        else:
            have.count += c.msgcount
    bag.message_count = sum(m.count for m in bag.topics.values())


def bag_summary(bag: OpenBag) -> str:
    """'topic (type, N msgs), ...' for messages that list what a bag has."""
    if not bag.topics:
        return "no topics"
    return ", ".join(f"{m.name} ({m.msgtype}, {m.count})" for m in
                     sorted(bag.topics.values(), key=lambda m: m.name))


__all__ = ["BASE_STORE", "BagError", "BagWriter", "MARYLAND_MSGS", "OpenBag", "REPO_MSG",
           "RIG_TOPIC_TYPES", "ROS_DISTRO", "RawTopic", "STORAGES", "TopicMeta", "bag_summary",
           "decode_columns", "decode_flat", "flat_layout", "known_type", "maryland_definitions",
           "message", "msg_dirs", "new_typestore", "open_bag", "qos_profile",
           "qos_record", "read_mcap_indexed", "rig_typestore", "serialize"]
