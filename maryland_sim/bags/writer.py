"""`BagWriter`: a rosbag2 bag written from already-serialized CDR messages, on public APIs only.

- mcap (default): the `mcap` package's `mcap.writer.Writer`, profile `ros2`, uncompressed chunks
  with their CRC32 (`enable_crcs`) and the data-section CRC; one schema per type (its `.msg`
  definition with dependencies, encoding `ros2msg`), one channel per topic whose metadata holds
  `offered_qos_profiles` and `topic_type_hash` (RIHS01), as rosbag2's mcap plugin writes them.
- sqlite3: the stdlib `sqlite3` module and rosbag2's schema version 4 (tables schema, metadata,
  topics, message_definitions, messages), plus a table of its own holding every message's CRC32
  (`bags.sqlite_digests`), which rosbag2 and rosbags ignore and the rig's reader checks.

`flush()` makes everything written so far durable against a killed process (mcap: the writer's
own `flush()`, which ends the chunk in progress with its message indexes; sqlite3: a commit), so
a writer killed with SIGKILL loses at most what came after its last flush. `close()` writes the
mcap summary and footer (or the sqlite3 metadata row) and `metadata.yaml` (rosbag2 version 9,
with `ros_distro` and each topic's type hash).
"""

from __future__ import annotations

import sqlite3
from pathlib import Path
from typing import Any, Literal, Sequence

import yaml
from mcap.writer import CompressionType
from mcap.writer import Writer as McapWriter
from rosbags.interfaces import (
    Qos,
    QosDurability,
    QosHistory,
    QosLiveliness,
    QosReliability,
    QosTime,
)
from rosbags.rosbag2.metadata import dump_qos_v9

from maryland_sim.bags.raw import BagError
from maryland_sim.bags.sqlite_digests import DIGEST_SCHEMA, DIGEST_TABLE, message_digest
from maryland_sim.bags.typestore import ROS_DISTRO, rig_typestore

STORAGES = ("mcap", "sqlite3")
METADATA_VERSION = 9
#: An mcap chunk is ended when it holds this many bytes (and on every flush) [bytes].
CHUNK_SIZE = 1 << 20
LIBRARY = "maryland_sim BagWriter (mcap.writer)"

SQLITE_SCHEMA = """
CREATE TABLE schema(schema_version INTEGER PRIMARY KEY, ros_distro TEXT NOT NULL);
CREATE TABLE metadata(id INTEGER PRIMARY KEY, metadata_version INTEGER NOT NULL,
                      metadata TEXT NOT NULL);
CREATE TABLE topics(id INTEGER PRIMARY KEY, name TEXT NOT NULL, type TEXT NOT NULL,
                    serialization_format TEXT NOT NULL, offered_qos_profiles TEXT NOT NULL,
                    type_description_hash TEXT NOT NULL);
CREATE TABLE message_definitions(id INTEGER PRIMARY KEY, topic_type TEXT NOT NULL,
                                 encoding TEXT NOT NULL, encoded_message_definition TEXT NOT NULL,
                                 type_description_hash TEXT NOT NULL);
CREATE TABLE messages(id INTEGER PRIMARY KEY, topic_id INTEGER NOT NULL,
                      timestamp INTEGER NOT NULL, data BLOB NOT NULL);
CREATE INDEX timestamp_idx ON messages (timestamp ASC);
"""


def qos_profile(depth: int = 1000, reliable: bool = True, transient_local: bool = False) -> Qos:
    """A rosbags Qos record (for the offered_qos_profiles a bag stores per topic)."""
    zero = QosTime(0, 0)
    return Qos(QosHistory.KEEP_LAST, int(depth),
               QosReliability.RELIABLE if reliable else QosReliability.BEST_EFFORT,
               QosDurability.TRANSIENT_LOCAL if transient_local else QosDurability.VOLATILE,
               zero, zero, QosLiveliness.AUTOMATIC, zero, False)


def qos_record(history: str, depth: int, reliability: str, durability: str, deadline_ns: int,
               lifespan_ns: int, liveliness: str, lease_ns: int,
               avoid_ros_namespace_conventions: bool = False) -> Qos:
    """A rosbags Qos record from policy names as ROS 2 names them ('KEEP_LAST', 'RELIABLE',
    'VOLATILE', 'AUTOMATIC', ...) and durations [ns] (an infinite one as rmw's, 2^63 - 1)."""
    def time(ns: int) -> QosTime:
        return QosTime(int(ns) // 1_000_000_000, int(ns) % 1_000_000_000)

    try:
        return Qos(QosHistory[history.upper()], int(depth), QosReliability[reliability.upper()],
                   QosDurability[durability.upper()], time(deadline_ns), time(lifespan_ns),
                   QosLiveliness[liveliness.upper()], time(lease_ns),
                   bool(avoid_ros_namespace_conventions))
    except KeyError as exc:
        raise BagError(f"QoS policy {exc.args[0]!r} is not one rosbag2 stores") from None


class _Topic:
    """One topic being written: its id (mcap channel / sqlite3 topic row) and metadata."""

    def __init__(self, topic_id: int, name: str, msgtype: str, qos: list, digest: str):
        self.id, self.name, self.msgtype, self.qos, self.digest = \
            topic_id, name, msgtype, qos, digest
        self.count = 0


class BagWriter:
    """A rosbag2 bag being written from serialized CDR messages.

    >>> with BagWriter("results/bags/run1") as bag:
    ...     bag.add_topic("/limb1/error", "maryland_msgs/msg/LimbError")
    ...     bag.write("/limb1/error", timestamp_ns, cdr_bytes)

    The folder must not exist yet. Closing (also on leaving the `with` block because of an
    exception) writes the summary/index and metadata.yaml, so what was written stays readable.
    """

    def __init__(self, path: str | Path, storage: str = "mcap", *, typestore=None,
                 chunk_size: int = CHUNK_SIZE):
        if storage not in STORAGES:
            raise BagError(f"storage {storage!r}: expected one of {', '.join(STORAGES)}")
        self.path = Path(path)
        if self.path.exists():
            raise BagError(f"{self.path} exists already; a bag is written into a new folder")
        self.storage = storage
        self.typestore = typestore if typestore is not None else rig_typestore()
        self.file = self.path / f"{self.path.name}.{'mcap' if storage == 'mcap' else 'db3'}"
        self._chunk_size = int(chunk_size)
        self._topics: dict[str, _Topic] = {}
        #: {topic: messages written so far} (kept up to date as messages are written)
        self.counts: dict[str, int] = {}
        self._schemas: dict[str, int] = {}
        # the open storage: mcap's writer over its file, or the sqlite3 connection
        self._mcap: Any = None
        self._stream: Any = None
        self._db: Any = None
        self._open = False
        self.closed = False
        self._dirty = False
        self._t_min: int | None = None
        self._t_max: int | None = None

    # context manager -------------------------------------------------------------------
    def open(self) -> "BagWriter":
        """Create the folder and the storage file (done by the first add_topic if not before)."""
        if self._open:
            return self
        if self.closed:
            raise BagError(f"bag {self.path} is closed")
        try:
            self.path.mkdir(parents=False, exist_ok=False)
            if self.storage == "mcap":
                self._stream = self.file.open("wb")
                self._mcap = McapWriter(self._stream, chunk_size=self._chunk_size,
                                        compression=CompressionType.NONE, enable_crcs=True,
                                        enable_data_crcs=True)
                self._mcap.start(profile="ros2", library=LIBRARY)
            else:
                self._db = sqlite3.connect(str(self.file))
                self._db.executescript(SQLITE_SCHEMA + DIGEST_SCHEMA)
                self._db.execute("INSERT INTO schema(schema_version, ros_distro) VALUES (4, ?)",
                                 (ROS_DISTRO,))
                self._db.commit()
        except FileExistsError:
            raise BagError(f"{self.path} exists already; a bag is written into a new folder") \
                from None
        except (OSError, sqlite3.Error) as exc:
            raise BagError(f"cannot create the bag {self.path}: {exc}") from None
        self._open = True
        return self

    def __enter__(self) -> "BagWriter":
        return self.open()

    def __exit__(self, exc_type, exc, tb) -> Literal[False]:
        self.close()
        return False

    # writing ---------------------------------------------------------------------------
    @property
    def topics(self) -> dict[str, str]:
        """{topic: type} of the topics added so far."""
        return {t.name: t.msgtype for t in self._topics.values()}

    def add_topic(self, topic: str, msgtype: str, qos: Sequence[Qos] | None = None) -> None:
        """Add `topic` of `msgtype` with the QoS profiles its publishers offer (a no-op if it
        exists with that type). The type must be known to the typestore: its definition and
        RIHS01 hash go into the bag."""
        self.open()
        have = self._topics.get(topic)
        if have is not None:
            if have.msgtype != msgtype:
                raise BagError(f"topic {topic} was added as {have.msgtype}, not {msgtype}")
            return
        if msgtype not in self.typestore.fielddefs:
            raise BagError(f"type {msgtype} of topic {topic} is not known to the typestore "
                           f"(ROS 2 standard types and maryland_msgs)")
        msgdef, _ = self.typestore.generate_msgdef(msgtype, ros_version=2)
        digest = self.typestore.hash_rihs01(msgtype)
        profiles = dump_qos_v9(list(qos) if qos is not None else [qos_profile()])
        qos_text = yaml.safe_dump(profiles, sort_keys=False).strip()
        if self.storage == "mcap":
            if msgtype not in self._schemas:
                self._schemas[msgtype] = self._mcap.register_schema(
                    name=msgtype, encoding="ros2msg", data=msgdef.encode())
            topic_id = self._mcap.register_channel(
                topic=topic, message_encoding="cdr", schema_id=self._schemas[msgtype],
                metadata={"offered_qos_profiles": qos_text, "topic_type_hash": digest})
        else:
            topic_id = len(self._topics) + 1
            if msgtype not in self._schemas:
                self._db.execute(
                    "INSERT INTO message_definitions (topic_type, encoding, "
                    "encoded_message_definition, type_description_hash) VALUES (?, ?, ?, ?)",
                    (msgtype, "ros2msg", msgdef, digest))
                self._schemas[msgtype] = len(self._schemas) + 1
            self._db.execute("INSERT INTO topics VALUES (?, ?, ?, ?, ?, ?)",
                             (topic_id, topic, msgtype, "cdr", qos_text, digest))
        self._topics[topic] = _Topic(topic_id, topic, msgtype, profiles, digest)
        self.counts[topic] = 0
        self._dirty = True

    def write(self, topic: str, timestamp_ns: int, data: bytes | memoryview) -> None:
        """Write one serialized message (CDR with its 4-byte encapsulation header)."""
        if self.closed:
            raise BagError(f"bag {self.path} is closed")
        t = self._topics.get(topic)
        if t is None:
            raise BagError(f"topic {topic} has no connection in {self.path}; add_topic() first")
        ns = int(timestamp_ns)
        if self.storage == "mcap":
            self._mcap.add_message(channel_id=t.id, log_time=ns, data=bytes(data),
                                   publish_time=ns, sequence=t.count)
        else:
            row = bytes(data)
            cur = self._db.execute("INSERT INTO messages (topic_id, timestamp, data) "
                                   "VALUES (?, ?, ?)", (t.id, ns, row))
            self._db.execute(f"INSERT INTO {DIGEST_TABLE} VALUES (?, ?)",
                             (cur.lastrowid, message_digest(t.id, ns, row)))
        t.count += 1
        self.counts[topic] = t.count
        self._t_min = ns if self._t_min is None else min(self._t_min, ns)
        self._t_max = ns if self._t_max is None else max(self._t_max, ns)
        self._dirty = True

    def flush(self) -> None:
        """Make every message written so far durable against a killed process (not fsync'd:
        a power cut may still lose what the OS had not written)."""
        if not self._open or self.closed or not self._dirty:
            return
        if self.storage == "mcap":
            self._mcap.flush()
        else:
            self._db.commit()
        self._dirty = False

    def close(self) -> None:
        """Write the summary (mcap) or metadata row (sqlite3) and metadata.yaml; idempotent."""
        if self.closed:
            return
        self.closed = True
        if not self._open:
            return
        info = self._metadata()
        if self.storage == "mcap":
            try:
                self._mcap.finish()
            finally:
                self._stream.close()
        else:
            try:
                self._db.execute("INSERT INTO metadata(metadata_version, metadata) VALUES (?, ?)",
                                 (METADATA_VERSION, yaml.safe_dump(info, sort_keys=False)))
                self._db.commit()
            finally:
                self._db.close()
        tmp = self.path / "metadata.yaml.tmp"
        tmp.write_text(yaml.safe_dump({"rosbag2_bagfile_information": info}, sort_keys=False))
        tmp.replace(self.path / "metadata.yaml")

    def _metadata(self) -> dict:
        """rosbag2_bagfile_information of metadata.yaml (version 9)."""
        start = self._t_min or 0
        duration = (self._t_max - self._t_min) if self._t_min is not None and \
            self._t_max is not None else 0
        count = sum(t.count for t in self._topics.values())
        return {
            "version": METADATA_VERSION,
            "storage_identifier": self.storage,
            "relative_file_paths": [self.file.name],
            "duration": {"nanoseconds": duration},
            "starting_time": {"nanoseconds_since_epoch": start},
            "message_count": count,
            "topics_with_message_count": [
                {"topic_metadata": {"name": t.name, "type": t.msgtype,
                                    "serialization_format": "cdr",
                                    "offered_qos_profiles": t.qos,
                                    "type_description_hash": t.digest},
                 "message_count": t.count}
                for t in self._topics.values()],
            "compression_format": "",
            "compression_mode": "",
            "files": [{"path": self.file.name,
                       "starting_time": {"nanoseconds_since_epoch": start},
                       "duration": {"nanoseconds": duration}, "message_count": count}],
            "custom_data": None,
            "ros_distro": ROS_DISTRO,
        }
