"""rosbag2 input and output for the rig, through `rosbags` (no rclpy).

- `rig_typestore()`: a rosbags Typestore with the ROS 2 Kilted standard types plus the
  maryland_msgs interfaces, read from their `.msg` files (an installed prefix's
  `share/maryland_msgs/msg` on AMENT_PREFIX_PATH first, this source tree's `maryland_msgs/msg`
  next).
- `BagWriter`: writes already-serialized CDR messages to a rosbag2 bag (mcap by default, sqlite3
  on request) with each type's message definition and RIHS01 hash embedded, so `ros2 bag`, the
  `mcap` tools and any rosbag2 reader decode them; `metadata.yaml` is written on close. `flush()`
  makes everything written so far durable (closes the pending mcap chunk, commits sqlite3), so a
  writer killed with SIGKILL loses at most what came after its last flush.
- `open_bag()`: opens a bag folder, or one `.mcap` / `.db3` file, through rosbags. A bag whose
  writer died (mcap without summary and footer, sqlite3 without metadata.yaml or with a hot
  journal) is read as far as it goes, and `OpenBag.warnings` says what was recovered.
- `decode_columns()`: decodes many messages of one type into numpy columns. Messages made only of
  primitives, strings and nested messages (LimbError, LimbCommand, PointStamped, Clock, ...) are
  decoded straight from their fixed CDR layout, grouped by string lengths, without building one
  Python object per message; anything else goes through the typestore's `deserialize_cdr`.
"""

from __future__ import annotations

import functools
import os
import re
import shutil
import sqlite3
import struct
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable, Sequence

import numpy as np
from rosbags.interfaces import Nodetype, Qos, QosDurability, QosHistory, QosLiveliness, \
    QosReliability, QosTime
from rosbags.rosbag2 import Reader, StoragePlugin, Writer
from rosbags.rosbag2.errors import ReaderError, WriterError
from rosbags.typesys import Stores, get_types_from_idl, get_types_from_msg, get_typestore

from maryland_sim.base import topics as rig_topics

#: Types of the rig's topics (DESIGN.md; names from maryland_sim.base.topics).
RIG_TOPIC_TYPES: dict[str, str] = {
    rig_topics.CLOCK: "rosgraph_msgs/msg/Clock",
    rig_topics.JOINT_STATES: "sensor_msgs/msg/JointState",
    rig_topics.PLATFORM_POSITION: "geometry_msgs/msg/PointStamped",
    rig_topics.PLATFORM_REFERENCE: "geometry_msgs/msg/PointStamped",
    rig_topics.RIG_MARKERS: "visualization_msgs/msg/MarkerArray",
    **{rig_topics.limb_error(i): "maryland_msgs/msg/LimbError" for i in rig_topics.LIMBS},
    **{rig_topics.limb_command(i): "maryland_msgs/msg/LimbCommand" for i in rig_topics.LIMBS},
}
MARYLAND_MSGS = ("LimbError", "LimbCommand")
STORAGES = ("mcap", "sqlite3")
BASE_STORE = Stores.ROS2_KILTED

_MCAP_MAGIC = b"\x89MCAP0\r\n"
_SQLITE_MAGIC = b"SQLite format 3\x00"
_EXPECTED = ("expected a rosbag2 bag: a folder holding metadata.yaml and .mcap or .db3 storage "
             "files, or a single .mcap or .db3 file")


class BagError(Exception):
    """A bag that cannot be opened, read or decoded; the message says which and why."""


# ------------------------------------------------------------------------------------ types
REPO_MSG = Path(__file__).resolve().parents[2] / "maryland_msgs" / "msg"


def msg_dirs() -> list[Path]:
    """Folders searched for maryland_msgs/msg/*.msg, in order of preference."""
    dirs = []
    for prefix in filter(None, os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep)):
        dirs.append(Path(prefix) / "share" / "maryland_msgs" / "msg")
    dirs.append(REPO_MSG)
    return dirs


def maryland_definitions() -> dict[str, str]:
    """{'maryland_msgs/msg/X': .msg text} from the first folder holding all of them."""
    for d in msg_dirs():
        if all((d / f"{n}.msg").is_file() for n in MARYLAND_MSGS):
            return {f"maryland_msgs/msg/{n}": (d / f"{n}.msg").read_text() for n in MARYLAND_MSGS}
    raise BagError("maryland_msgs definitions not found: looked for LimbError.msg and "
                   "LimbCommand.msg in " + ", ".join(str(d) for d in msg_dirs()))


def new_typestore():
    """A fresh Typestore: ROS 2 Kilted's standard types plus maryland_msgs."""
    store = get_typestore(BASE_STORE)
    types: dict = {}
    for name, text in maryland_definitions().items():
        types.update(get_types_from_msg(text, name))
    store.register(types)
    return store


@functools.lru_cache(maxsize=1)
def rig_typestore():
    """The shared Typestore of the rig (do not register more types in it; use new_typestore())."""
    return new_typestore()


def qos_profile(depth: int = 1000, reliable: bool = True, transient_local: bool = False) -> Qos:
    """A rosbags Qos record (for the offered_qos_profiles a bag stores per topic)."""
    zero = QosTime(0, 0)
    return Qos(QosHistory.KEEP_LAST, int(depth),
               QosReliability.RELIABLE if reliable else QosReliability.BEST_EFFORT,
               QosDurability.TRANSIENT_LOCAL if transient_local else QosDurability.VOLATILE,
               zero, zero, QosLiveliness.AUTOMATIC, zero, False)


# ----------------------------------------------------------------------------------- writer
class BagWriter:
    """A rosbag2 bag being written from serialized CDR messages.

    >>> with BagWriter("results/bags/run1") as bag:
    ...     bag.add_topic("/limb1/error", "maryland_msgs/msg/LimbError")
    ...     bag.write("/limb1/error", timestamp_ns, cdr_bytes)

    The folder must not exist yet. Closing (also on leaving the `with` block because of an
    exception) writes the summary/index and metadata.yaml, so what was written stays readable.
    """

    def __init__(self, path: str | Path, storage: str = "mcap", *, typestore=None,
                 version: int = Writer.VERSION_LATEST):
        if storage not in STORAGES:
            raise BagError(f"storage {storage!r}: expected one of {', '.join(STORAGES)}")
        self.path = Path(path)
        self.storage = storage
        self.typestore = typestore if typestore is not None else rig_typestore()
        plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
        try:
            self._writer = Writer(self.path, version=version, storage_plugin=plugin)
        except WriterError as exc:
            raise BagError(str(exc)) from None
        self._conns: dict[str, object] = {}
        self.counts: dict[str, int] = {}
        self._open = False
        self.closed = False
        self._dirty = False

    # context manager -------------------------------------------------------------------
    def open(self) -> "BagWriter":
        if not self._open:
            try:
                self._writer.open()
            except WriterError as exc:
                raise BagError(str(exc)) from None
            self._open = True
        return self

    def __enter__(self) -> "BagWriter":
        return self.open()

    def __exit__(self, exc_type, exc, tb) -> bool:
        self.close()
        return False

    # writing ---------------------------------------------------------------------------
    @property
    def topics(self) -> dict[str, str]:
        """{topic: type} of the connections added so far."""
        return {t: c.msgtype for t, c in self._conns.items()}

    def add_topic(self, topic: str, msgtype: str, qos: Sequence[Qos] | None = None):
        """Add a connection for `topic` of `msgtype` (a no-op if it exists with that type).

        The type must be known to the typestore: its definition and hash go into the bag.
        """
        self.open()
        if topic in self._conns:
            if self._conns[topic].msgtype != msgtype:
                raise BagError(f"topic {topic} was added as {self._conns[topic].msgtype}, "
                               f"not {msgtype}")
            return self._conns[topic]
        if msgtype not in self.typestore.fielddefs:
            raise BagError(f"type {msgtype} of topic {topic} is not known to the typestore "
                           f"(ROS 2 standard types and maryland_msgs)")
        conn = self._writer.add_connection(
            topic, msgtype, typestore=self.typestore,
            offered_qos_profiles=list(qos) if qos is not None else [qos_profile()])
        self._conns[topic] = conn
        self.counts[topic] = 0
        self._dirty = True
        return conn

    def write(self, topic: str, timestamp_ns: int, data: bytes | memoryview) -> None:
        """Write one serialized message (CDR with its 4-byte encapsulation header)."""
        if self.closed:
            raise BagError(f"bag {self.path} is closed")
        conn = self._conns.get(topic)
        if conn is None:
            raise BagError(f"topic {topic} has no connection in {self.path}; add_topic() first")
        self._writer.write(conn, int(timestamp_ns), data)
        self.counts[topic] += 1
        self._dirty = True

    def flush(self) -> None:
        """Make every message written so far durable on disk.

        mcap: closes the pending chunk and flushes the file; sqlite3: commits. A bag whose writer
        is killed afterwards is recoverable up to here (see `open_bag`).
        """
        if not self._open or self.closed or not self._dirty:
            return
        storage = self._writer.storage
        if self.storage == "mcap":
            if storage.chunk.bio.tell():
                storage.close_chunk()
            storage.bio.flush()
        else:
            storage.conn.commit()
        self._dirty = False

    def close(self) -> None:
        """Write the summary and metadata.yaml; idempotent."""
        if self.closed:
            return
        self.closed = True
        if not self._open:
            return
        try:
            self._writer.close()
        except BaseException:
            try:
                self._writer.abort()
            finally:
                raise


# ----------------------------------------------------------------------------------- reader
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

    Messages are held as groups of equal length: (positions in bag order, uint8 matrix with one
    message per row), which is what the vectorised decoder takes without copying bytes around.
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
                buf = b"".join([datas[k] for k in rows])
            groups.append((rows, np.frombuffer(buf, dtype=np.uint8).reshape(-1, length)))
        return cls(ts, groups)

    def message(self, index: int) -> bytes:
        """Message `index` (in bag order) as bytes."""
        for rows, mat in self.groups:
            j = int(np.searchsorted(rows, index))
            if j < rows.size and rows[j] == index:
                return mat[j].tobytes()
        raise IndexError(f"message {index} of {len(self)}")

    def messages(self) -> list[bytes]:
        """The messages as bytes, in bag order."""
        out: list = [b""] * len(self)
        for rows, mat in self.groups:
            for r, row in zip(rows.tolist(), mat):
                out[r] = row.tobytes()
        return out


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
    _sources: list = field(default_factory=list, repr=False)
    _tmp: list = field(default_factory=list, repr=False)

    def __enter__(self) -> "OpenBag":
        return self

    def __exit__(self, *exc) -> bool:
        self.close()
        return False

    def close(self) -> None:
        for src in self._sources:
            src.close()
        self._sources.clear()
        for tmp in self._tmp:
            tmp.cleanup()
        self._tmp.clear()

    def read(self, topics: Iterable[str]) -> dict[str, RawTopic]:
        """{topic: RawTopic} of the given topics (those the bag lacks are left out)."""
        wanted = [t for t in dict.fromkeys(topics) if t in self.topics]
        parts: dict[str, list[RawTopic]] = {t: [] for t in wanted}
        for src in self._sources:
            for topic, raw in src.read(wanted).items():
                parts[topic].append(raw)
        return {t: _concat(parts[t]) for t in wanted}

    def typestore(self, msgtypes: Iterable[str] = ()):
        """A typestore for decoding this bag: the definitions the bag embeds for `msgtypes`
        (so a bag made with another version of a message still decodes as it was written), and
        the rig's own for everything else."""
        types: dict = {}
        for msgtype in msgtypes:
            meta = next((m for m in self.topics.values()
                         if m.msgtype == msgtype and m.msgdef), None)
            if meta is None:
                continue
            try:
                types.update(parse_definition(meta.msgdef, meta.encoding, msgtype))
            except Exception as exc:  # noqa: BLE001 - any parse failure is reported the same way
                raise BagError(f"{self.path}: cannot parse the definition of {msgtype} "
                               f"embedded in the bag: {exc}") from None
        rig = rig_typestore()
        if all(name in rig.fielddefs and rig.fielddefs[name] == fdef
               for name, fdef in _fielddefs(types).items()):
            return rig
        store = get_typestore(BASE_STORE)
        own = {}
        for name, text in maryland_definitions().items():
            own.update(get_types_from_msg(text, name))
        base = set(store.fielddefs)
        try:
            store.register({k: v for k, v in types.items() if k not in base})
            store.register({k: v for k, v in own.items() if k not in store.fielddefs})
        except Exception as exc:  # noqa: BLE001 - TypesysError and parse errors alike
            raise BagError(f"{self.path}: the message definitions embedded in the bag do not "
                           f"fit together: {exc}") from None
        return store


def _fielddefs(types: dict) -> dict:
    """{name: (consts, fields)} of parsed types, in the form Typestore.fielddefs holds."""
    store = get_typestore(Stores.EMPTY)
    store.register(types)
    return dict(store.fielddefs)


def parse_definition(text: str, encoding: str, msgtype: str) -> dict:
    """Types of a definition as embedded in a bag (ros2msg with dependencies, or ros2idl)."""
    if encoding == "ros2idl":
        sep = "=" * 80 + "\n"
        types: dict = {}
        parts = text.split(sep)[1:] if text.startswith(sep + "IDL: ") else [text]
        for part in parts:
            types.update(get_types_from_idl(part.split("\n", 1)[1] if part.startswith("IDL: ")
                                            else part))
        return types
    return get_types_from_msg(text, msgtype)


class _RosbagsSource:
    """Messages of one bag folder or storage file through rosbags' rosbag2 Reader."""

    def __init__(self, reader: Reader):
        self.reader = reader

    def topics(self) -> list[TopicMeta]:
        out = []
        for c in self.reader.connections:
            fmt = "ros2msg" if c.msgdef.format.name == "MSG" else \
                "ros2idl" if c.msgdef.format.name == "IDL" else ""
            out.append(TopicMeta(c.topic, c.msgtype, c.msgcount, c.msgdef.data if fmt else "",
                                 fmt, c.digest))
        return out

    def _mcap_files(self) -> list[Path] | None:
        """The mcap files behind this reader when they can be read through their index."""
        st = self.reader.storage
        if getattr(st, "metadata", None) is not None and st.metadata.compression_mode:
            return None
        subs = getattr(st, "storages", None)
        paths = [x.path for x in subs] if subs is not None else [st.path]
        if all(isinstance(p, Path) and p.suffix == ".mcap" for p in paths):
            return paths
        return None

    def read(self, wanted) -> dict[str, RawTopic]:
        conns = [c for c in self.reader.connections if c.topic in wanted]
        if not conns:
            return {}
        files = self._mcap_files()
        if files:
            parts = [_mcap_indexed_read(p, set(wanted)) for p in files]
            if all(p is not None for p in parts):
                out: dict[str, list] = {}
                for part in parts:
                    for topic, raw in part.items():
                        out.setdefault(topic, []).append(raw)
                return {t: _concat(v) for t, v in out.items()}
        stamps: dict[str, list] = {c.topic: [] for c in conns}
        datas: dict[str, list] = {c.topic: [] for c in conns}
        for conn, ts, data in self.reader.messages(connections=conns):
            stamps[conn.topic].append(ts)
            datas[conn.topic].append(data)
        return {t: RawTopic.from_list(stamps[t], datas[t]) for t in stamps}

    def close(self) -> None:
        self.reader.close()


def _concat(parts: Sequence[RawTopic]) -> RawTopic:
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


def _mcap_indexed_read(path: Path, wanted: set) -> dict[str, RawTopic] | None:
    """Messages of the `wanted` topics of a complete mcap file, located through its chunk and
    message indexes and cut out of each chunk with numpy (no per-message Python work).

    Returns None when the file lacks what this needs (summary, chunk and message indexes) or
    does not look as expected; the caller then reads it through rosbags instead.
    """
    from mcap.reader import SeekingReader

    try:
        with path.open("rb") as f:
            summary = SeekingReader(f).get_summary()
            if summary is None or not summary.chunk_indexes:
                return None
            chans = {cid: ch.topic for cid, ch in summary.channels.items() if ch.topic in wanted}
            if summary.statistics is not None and summary.statistics.message_count and \
                    not summary.chunk_indexes:
                return None
            acc: dict[str, list] = {t: [] for t in set(chans.values())}
            for ci in sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset):
                mine = {cid: off for cid, off in ci.message_index_offsets.items() if cid in chans}
                if not mine:
                    continue
                f.seek(ci.chunk_start_offset)
                rec = f.read(ci.chunk_length)
                if len(rec) != ci.chunk_length or rec[0] != 0x06:
                    return None
                (clen,) = struct.unpack_from("<I", rec, 37)      # compression name length
                start = 49 + clen                                 # the chunk's records
                body = rec[start:start + ci.compressed_size]
                if ci.compression:
                    body = _decompress_chunk(_ChunkView(ci.compression, body,
                                                        ci.uncompressed_size))
                buf = np.frombuffer(body, dtype=np.uint8)
                for cid, off in mine.items():
                    f.seek(off)
                    head = f.read(9)
                    if len(head) != 9 or head[0] != 0x07:
                        return None
                    (mlen,) = struct.unpack_from("<Q", head, 1)
                    idx = f.read(mlen)
                    (n_bytes,) = struct.unpack_from("<I", idx, 2)
                    pairs = np.frombuffer(idx, dtype="<u8", count=n_bytes // 8,
                                          offset=6).reshape(-1, 2)
                    order = np.lexsort((pairs[:, 1], pairs[:, 0]))
                    ts, offs = pairs[order, 0].astype(np.int64), pairs[order, 1].astype(np.int64)
                    if offs.size and (offs.max() + 31 > buf.size):
                        return None
                    ops = buf[offs]
                    lens = (buf[offs[:, None] + np.arange(1, 9)].copy().view("<u8").ravel()
                            .astype(np.int64))
                    chid = buf[offs[:, None] + np.arange(9, 11)].copy().view("<u2").ravel()
                    if np.any(ops != 0x05) or np.any(chid != cid) or np.any(lens < 22) or \
                            np.any(offs + 9 + lens > buf.size):
                        return None
                    dlen = lens - 22
                    groups = []
                    for length in np.unique(dlen):
                        rows = np.nonzero(dlen == length)[0]
                        mat = buf[(offs[rows] + 31)[:, None] + np.arange(int(length))]
                        groups.append((rows, mat))
                    acc[chans[cid]].append(RawTopic(ts, groups))
    except (OSError, ValueError, struct.error, IndexError, KeyError):
        return None
    except Exception:  # noqa: BLE001 - mcap's own errors: let rosbags have a go
        return None
    out = {}
    for topic, parts in acc.items():
        raw = _concat(parts)
        order = np.argsort(raw.timestamps, kind="stable")
        if raw.timestamps.size and np.any(order != np.arange(order.size)):
            inv = np.empty_like(order)
            inv[order] = np.arange(order.size)
            raw = RawTopic(raw.timestamps[order], [(inv[r], m) for r, m in raw.groups])
        out[topic] = raw
    return out


@dataclass
class _ChunkView:
    compression: str
    data: bytes
    uncompressed_size: int
    uncompressed_crc: int = 0


class _Truncated(Exception):
    pass


class _StrictFile:
    """A file whose short reads raise, so a record cut off at the end is never half-parsed."""

    def __init__(self, f):
        self.f = f
        self.pos = 0

    def read(self, n: int = -1) -> bytes:
        data = self.f.read(n)
        if n is not None and n >= 0 and len(data) < n:
            raise _Truncated(self.pos)
        self.pos += len(data)
        return data


class _McapStreamSource:
    """An mcap file without summary or footer (its writer died), read front to back with the
    `mcap` package's stream reader; everything up to the last complete record is kept."""

    def __init__(self, path: Path):
        from mcap.exceptions import McapError
        from mcap.records import Channel, Chunk, Footer, Message, Schema
        from mcap.stream_reader import StreamReader, breakup_chunk

        self.path = path
        self.schemas: dict[int, Schema] = {}
        self.channels: dict[int, Channel] = {}
        self.msgs: dict[int, list] = {}
        self.complete = False
        self.problem = ""
        size = path.stat().st_size
        good = 0

        def take(rec) -> None:
            if isinstance(rec, Schema):
                self.schemas[rec.id] = rec
            elif isinstance(rec, Channel):
                self.channels[rec.id] = rec
                self.msgs.setdefault(rec.id, [])
            elif isinstance(rec, Message):
                self.msgs.setdefault(rec.channel_id, []).append((rec.log_time, rec.data))

        with path.open("rb") as f:
            strict = _StrictFile(f)
            reader = StreamReader(strict, emit_chunks=True)
            try:
                for rec in reader.records:
                    if isinstance(rec, Chunk):
                        inner = _decompress_chunk(rec)
                        for sub in breakup_chunk(Chunk(compression="", data=inner,
                                                       message_end_time=rec.message_end_time,
                                                       message_start_time=rec.message_start_time,
                                                       uncompressed_crc=0,
                                                       uncompressed_size=len(inner))):
                            take(sub)
                    elif isinstance(rec, Footer):
                        self.complete = True
                    else:
                        take(rec)
                    good = strict.pos
            except _Truncated:
                pass
            except (McapError, ValueError, KeyError, EOFError, OSError) as exc:
                self.problem = f"stopped at a damaged record at byte {good}: {exc}"
            except Exception as exc:  # noqa: BLE001 - struct.error and friends from a bad record
                self.problem = f"stopped at a damaged record at byte {good}: {exc}"
        self.dropped = size - good if not self.complete else 0
        if not self.channels and not self.complete and good <= 8:
            raise BagError(f"{path}: an mcap file with no complete record after its header "
                           f"({size} bytes); nothing to recover")
        self.count = sum(len(v) for v in self.msgs.values())

    def topics(self) -> list[TopicMeta]:
        out = []
        for cid, ch in self.channels.items():
            schema = self.schemas.get(ch.schema_id)
            name = schema.name if schema else ""
            text = schema.data.decode() if schema else ""
            enc = schema.encoding if schema else ""
            enc = {"ros2msg": "ros2msg", "ros2idl": "ros2idl", "omgidl": "ros2idl"}.get(enc, "")
            out.append(TopicMeta(ch.topic, name, len(self.msgs.get(cid, ())), text, enc, ""))
        return out

    def read(self, wanted) -> dict[str, RawTopic]:
        stamps: dict[str, list] = {}
        datas: dict[str, list] = {}
        for cid, ch in self.channels.items():
            if ch.topic in wanted:
                msgs = sorted(self.msgs.get(cid, ()), key=lambda m: m[0])
                stamps.setdefault(ch.topic, []).extend(m[0] for m in msgs)
                datas.setdefault(ch.topic, []).extend(m[1] for m in msgs)
        return {t: RawTopic.from_list(stamps[t], datas[t]) for t in stamps}

    def close(self) -> None:
        self.msgs.clear()


def _decompress_chunk(chunk) -> bytes:
    from binascii import crc32

    if chunk.compression == "":
        data = chunk.data
    elif chunk.compression == "zstd":
        import zstandard
        data = zstandard.ZstdDecompressor().decompress(chunk.data,
                                                       max_output_size=chunk.uncompressed_size)
    elif chunk.compression == "lz4":
        import lz4.frame
        data = lz4.frame.decompress(chunk.data)
    else:
        raise ValueError(f"unsupported chunk compression {chunk.compression!r}")
    if len(data) != chunk.uncompressed_size:
        raise ValueError(f"chunk holds {len(data)} bytes, its header says "
                         f"{chunk.uncompressed_size}")
    if chunk.uncompressed_crc and crc32(data) != chunk.uncompressed_crc:
        raise ValueError("chunk checksum mismatch")
    return bytes(data)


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


def _recover_sqlite(path: Path, bag: OpenBag) -> Path:
    """A db3 left with a hot journal or WAL: roll it back / fold it in on a private copy (the
    user's files are never written), return the path to read."""
    side = [Path(f"{path}{s}") for s in ("-journal", "-wal", "-shm")]
    side = [p for p in side if p.exists() and p.stat().st_size > 0]
    if not side:
        return path
    tmp = tempfile.TemporaryDirectory(prefix="maryland-bag-")
    bag._tmp.append(tmp)
    copy = Path(tmp.name) / path.name
    shutil.copyfile(path, copy)
    for p in side:
        shutil.copyfile(p, Path(tmp.name) / p.name)
    con = sqlite3.connect(str(copy))
    try:
        con.execute("SELECT count(*) FROM sqlite_master").fetchone()
    finally:
        con.close()
    kinds = ", ".join(p.name[len(path.name) + 1:] for p in side)
    bag.warnings.append(f"{path.name}: the writer left an unfinished transaction ({kinds}); "
                        f"read the last committed state (on a copy; the bag is unchanged)")
    return copy


class _Sqlite3DirectSource:
    """A db3 read through the stdlib sqlite3 module (topics and messages tables), for files
    rosbags' reader does not take."""

    def __init__(self, path: Path):
        self.con = sqlite3.connect(f"file:{path}?mode=ro", uri=True)
        try:
            rows = self.con.execute("SELECT id, name, type FROM topics ORDER BY id").fetchall()
            counts = dict(self.con.execute(
                "SELECT topic_id, count(*) FROM messages GROUP BY topic_id").fetchall())
            defs = {}
            if self.con.execute("SELECT count(*) FROM sqlite_master WHERE type='table' AND "
                                "name='message_definitions'").fetchone()[0]:
                for name, enc, text in self.con.execute(
                        "SELECT topic_type, encoding, encoded_message_definition "
                        "FROM message_definitions"):
                    defs[name] = (enc, text)
        except sqlite3.Error as exc:
            self.con.close()
            raise BagError(f"{path}: an sqlite3 file without the rosbag2 tables topics and "
                           f"messages ({exc})") from None
        self.ids = {cid: name for cid, name, _ in rows}
        self.metas = [TopicMeta(name, typ, counts.get(cid, 0), defs.get(typ, ("", ""))[1],
                                defs.get(typ, ("", ""))[0], "") for cid, name, typ in rows]
        self.count = sum(counts.values())

    def topics(self) -> list[TopicMeta]:
        return self.metas

    def read(self, wanted) -> dict[str, RawTopic]:
        ids = [cid for cid, name in self.ids.items() if name in wanted]
        if not ids:
            return {}
        stamps: dict[str, list] = {self.ids[c]: [] for c in ids}
        datas: dict[str, list] = {self.ids[c]: [] for c in ids}
        q = (f"SELECT topic_id, timestamp, data FROM messages WHERE topic_id IN "
             f"({','.join('?' * len(ids))}) ORDER BY timestamp, id")
        for cid, ts, data in self.con.execute(q, ids):
            stamps[self.ids[cid]].append(ts)
            datas[self.ids[cid]].append(bytes(data))
        return {t: RawTopic.from_list(stamps[t], datas[t]) for t in stamps}

    def close(self) -> None:
        self.con.close()


def _open_file(path: Path, kind: str, bag: OpenBag) -> object:
    """A source for one storage file, recovering what rosbags cannot open."""
    if kind == "sqlite3":
        readable = _recover_sqlite(path, bag)
        try:
            reader = Reader(readable)
            reader.open()
            return _RosbagsSource(reader)
        except (ReaderError, OSError, KeyError, ValueError) as exc:
            src = _Sqlite3DirectSource(readable)
            bag.warnings.append(f"{path.name}: rosbags could not read it ({exc}); "
                                f"read its topics and messages tables directly")
            return src
    try:
        reader = Reader(path)
        reader.open()
        return _RosbagsSource(reader)
    except (ReaderError, OSError, KeyError, ValueError, AssertionError) as exc:
        reason = str(exc)
    src = _McapStreamSource(path)
    if src.complete and not src.problem:
        what = f"rosbags could not index it ({reason}); read it front to back"
    else:
        what = "no summary or footer (the writer did not close it, e.g. it was killed)"
    tail = (f"; the last {src.dropped} bytes were an incomplete record and were dropped"
            if src.dropped else "")
    prob = f"; {src.problem}" if src.problem else ""
    bag.warnings.append(f"{path.name}: {what}: recovered {src.count} messages on "
                        f"{len(src.channels)} topics{tail}{prob}")
    return src


def open_bag(path: str | Path) -> OpenBag:
    """Open a rosbag2 bag (folder, .mcap or .db3) for reading; raises BagError if it is none."""
    path = Path(path)
    if not path.exists():
        raise BagError(f"{path}: no such file or folder; {_EXPECTED}")
    if path.is_file() and path.name == "metadata.yaml":
        path = path.parent
    if path.is_file():
        kind = _sniff(path)
        if not kind:
            raise BagError(f"{path}: not a bag (neither an mcap nor an sqlite3 file); {_EXPECTED}")
        files, folder_reader = [path], None
    else:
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
        kind = kinds.pop()
        folder_reader = path if (path / "metadata.yaml").exists() else None

    bag = OpenBag(path=path, storage=kind, files=files, topics={}, message_count=0)
    try:
        if folder_reader is not None:
            try:
                reader = Reader(folder_reader)
                reader.open()
                bag._sources.append(_RosbagsSource(reader))
            except (ReaderError, OSError, KeyError, ValueError, AssertionError) as exc:
                bag.recovered = True
                bag.warnings.append(f"{path.name}/metadata.yaml is present but the bag does not "
                                    f"open as a whole ({exc}); read its storage files one by one")
        elif path.is_dir():
            bag.recovered = True
            bag.warnings.append(f"{path}: no metadata.yaml (the recorder did not close the bag, "
                                f"e.g. it was killed); read {len(files)} storage file(s) directly")
        if not bag._sources:
            for f in files:
                n_warn = len(bag.warnings)
                bag._sources.append(_open_file(f, kind, bag))
                bag.recovered = bag.recovered or len(bag.warnings) > n_warn
        for src in bag._sources:
            for meta in src.topics():
                have = bag.topics.get(meta.name)
                if have is None:
                    bag.topics[meta.name] = meta
                elif have.msgtype != meta.msgtype:
                    bag.warnings.append(f"topic {meta.name} has type {meta.msgtype} in one file "
                                        f"and {have.msgtype} in another; kept {have.msgtype}")
                else:
                    have.count += meta.count
                    if not have.msgdef and meta.msgdef:
                        have.msgdef, have.encoding = meta.msgdef, meta.encoding
        bag.message_count = sum(m.count for m in bag.topics.values())
    except BaseException:
        bag.close()
        raise
    return bag


# ----------------------------------------------------------------------------------- decode
_PRIMS = {
    "bool": ("u1", 1), "byte": ("u1", 1), "char": ("u1", 1), "octet": ("u1", 1),
    "int8": ("i1", 1), "uint8": ("u1", 1), "int16": ("<i2", 2), "uint16": ("<u2", 2),
    "int32": ("<i4", 4), "uint32": ("<u4", 4), "int64": ("<i8", 8), "uint64": ("<u8", 8),
    "float32": ("<f4", 4), "float64": ("<f8", 8),
}


def flat_layout(store, msgtype: str, prefix: str = "") -> list[tuple[str, str]] | None:
    """[(dotted field, base type)] of a message made only of primitives, strings and nested
    messages, in CDR order; None when it has arrays, sequences or bounded/wide strings."""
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
            base, bound = detail
            if base == "string" and not bound:
                out.append((prefix + name, "string"))
            elif base in _PRIMS:
                out.append((prefix + name, base))
            else:
                return None
        else:
            return None
    return out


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
        raw = RawTopic.from_list(np.zeros(len(raw), dtype=np.int64), raw)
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
    for part in dotted.split("."):
        obj = getattr(obj, part)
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


def bag_summary(bag: OpenBag) -> str:
    """'topic (type, N msgs), ...' for messages that list what a bag has."""
    if not bag.topics:
        return "no topics"
    return ", ".join(f"{m.name} ({m.msgtype}, {m.count})" for m in
                     sorted(bag.topics.values(), key=lambda m: m.name))


def known_type(msgtype: str) -> bool:
    return msgtype in rig_typestore().fielddefs


def serialize(msg, msgtype: str, store=None) -> bytes:
    """CDR bytes (little-endian, with encapsulation header) of a rosbags message object."""
    store = store if store is not None else rig_typestore()
    return bytes(store.serialize_cdr(msg, msgtype))


def message(msgtype: str, store=None, **fields):
    """A rosbags message object of `msgtype` (for tests and tools that synthesise bags)."""
    store = store if store is not None else rig_typestore()
    return store.types[msgtype](**fields)


__all__ = ["BagError", "BagWriter", "OpenBag", "RawTopic", "TopicMeta", "RIG_TOPIC_TYPES",
           "STORAGES", "bag_summary", "decode_columns", "decode_flat", "flat_layout",
           "known_type", "maryland_definitions", "message", "msg_dirs", "new_typestore",
           "open_bag", "parse_definition", "qos_profile", "rig_typestore", "serialize"]
