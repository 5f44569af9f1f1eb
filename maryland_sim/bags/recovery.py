"""Recovery of cut or damaged rosbag2 storage files, behind an explicit option
(`open_bag(..., recover=True)`, `maryland analyze --recover`).

Each damaged storage file is salvaged into a complete copy in a private folder (the user's files
are never written), which is then read like any other bag; every salvage returns warnings that
say what was found and what was lost:

- mcap: read front to back with the `mcap` package's StreamReader; chunks whose CRC32 does not
  match are dropped (and counted), a record cut off at the end is dropped, everything else is
  written again with mcap's own writer, which adds the summary and footer a killed writer never
  wrote.
- sqlite3: a hot journal (a writer killed inside a transaction) is rolled back on the copy; a
  file sqlite3 reports as malformed (a corrupt page) has its readable rows copied into a fresh
  rosbag2 database, message by message where needed, and the rows that could not be read are
  listed.
"""

from __future__ import annotations

import shutil
import sqlite3
from pathlib import Path

from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.reader import SeekingReader
from mcap.records import Channel, Chunk, Footer, Message, Schema
from mcap.stream_reader import (
    CRCValidationError,
    StreamReader,
    breakup_chunk,
    get_chunk_data_stream,
)
from mcap.writer import CompressionType
from mcap.writer import Writer as McapWriter

from maryland_sim.bags.raw import BagError
from maryland_sim.bags.sqlite_digests import DIGEST_TABLE
from maryland_sim.bags.writer import LIBRARY, SQLITE_SCHEMA

#: Message rows read per query when copying a damaged sqlite3 file.
SQLITE_BATCH = 50_000


class _Truncated(Exception):
    """The file ended inside a record."""


class _StrictFile:
    """A file whose short reads raise, so a record cut off at the end is never half-parsed;
    `pos` is the number of bytes read so far."""

    def __init__(self, f):
        self.f = f
        self.pos = 0

    def read(self, n: int = -1) -> bytes:
        data = self.f.read(n)
        if n is not None and n >= 0 and len(data) < n:
            raise _Truncated(self.pos)
        self.pos += len(data)
        return data


def mcap_chunk_damage(path: Path) -> list[str]:
    """What is wrong with the chunks of a complete mcap file, found through its chunk index:
    a chunk that cannot be read or whose CRC does not match. [] when every chunk checks out."""
    found = []
    with path.open("rb") as f:
        summary = SeekingReader(f).get_summary()
        if summary is None:
            return []
        for ci in sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset):
            f.seek(ci.chunk_start_offset + 9)            # opcode (1) and record length (8)
            try:
                get_chunk_data_stream(Chunk.read(ReadDataStream(f)), validate_crc=True)
            except CRCValidationError:
                found.append(f"the chunk at byte {ci.chunk_start_offset} fails its CRC check")
            except Exception as exc:  # noqa: BLE001 - a damaged record raises many kinds
                found.append(f"the chunk at byte {ci.chunk_start_offset} cannot be read ({exc})")
    return found


def salvage_mcap(src: Path, dst: Path) -> list[str]:
    """Write what can be read of mcap file `src` as a complete mcap file `dst`; returns the
    warnings (what was found, kept and lost). Raises BagError when nothing can be recovered."""
    size = src.stat().st_size
    schema_ids: dict[int, int] = {}
    channel_ids: dict[int, int] = {}
    topics: set[str] = set()
    kept = orphans = chunks = 0
    bad: list[str] = []
    complete, problem, good = False, "", 0
    with src.open("rb") as f, dst.open("wb") as out:
        strict = _StrictFile(f)
        writer = McapWriter(out, compression=CompressionType.NONE, enable_crcs=True)
        writer.start(profile="ros2", library=LIBRARY + ", recovered")

        def take(rec) -> None:
            nonlocal kept, orphans
            if isinstance(rec, Schema) and rec.id not in schema_ids:
                schema_ids[rec.id] = writer.register_schema(rec.name, rec.encoding, rec.data)
            elif isinstance(rec, Channel) and rec.id not in channel_ids:
                channel_ids[rec.id] = writer.register_channel(
                    rec.topic, rec.message_encoding, schema_ids.get(rec.schema_id, 0),
                    rec.metadata)
                topics.add(rec.topic)
            elif isinstance(rec, Message):
                cid = channel_ids.get(rec.channel_id)
                if cid is None:
                    orphans += 1
                else:
                    writer.add_message(cid, rec.log_time, rec.data, rec.publish_time,
                                       rec.sequence)
                    kept += 1

        try:
            reader = StreamReader(strict, emit_chunks=True, record_size_limit=size)  # type: ignore[arg-type]  # a file-like reader
            for rec in reader.records:
                if isinstance(rec, Chunk):
                    try:
                        inner = breakup_chunk(rec, validate_crc=True)
                    except CRCValidationError:
                        bad.append(_lost_chunk(rec, good))
                        good = strict.pos
                        continue
                    chunks += 1
                    for sub in inner:
                        take(sub)
                elif isinstance(rec, Footer):
                    complete = True
                else:
                    take(rec)
                good = strict.pos
        except _Truncated:
            pass
        except (McapError, ValueError, KeyError, EOFError, OSError) as exc:
            problem = f"stopped at a damaged record at byte {good} ({exc})"
        except Exception as exc:  # noqa: BLE001 - struct.error and friends from a bad record
            problem = f"stopped at a damaged record at byte {good} ({type(exc).__name__}: {exc})"
        writer.finish()
    if not channel_ids and not complete and good <= 8:
        raise BagError(f"{src}: an mcap file with no complete record after its 8-byte magic "
                       f"({size} bytes): nothing to recover")
    found = []
    if not complete:
        found.append(f"{src.name}: no summary or footer (its writer did not close it, e.g. it "
                     f"was killed): recovered {kept} messages on {len(topics)} topics from "
                     f"{chunks} complete chunks")
        if size - good:
            found.append(f"{src.name}: the last {size - good} bytes were an incomplete record "
                         f"and were dropped")
    found += [f"{src.name}: {b}" for b in bad]
    if orphans:
        found.append(f"{src.name}: {orphans} messages of channels whose definition was lost "
                     f"were dropped")
    if problem:
        found.append(f"{src.name}: {problem}; recovered {kept} messages before it")
    return found


def _lost_chunk(chunk: Chunk, offset: int) -> str:
    """What a chunk dropped for its CRC held, as far as it can still be parsed."""
    try:
        n = sum(isinstance(r, Message) for r in breakup_chunk(chunk, validate_crc=False))
        what = f"its {n} messages"
    except Exception:  # noqa: BLE001 - a damaged chunk may not parse at all
        what = "its messages"
    return (f"the chunk at byte {offset} (log times {chunk.message_start_time} to "
            f"{chunk.message_end_time} ns) fails its CRC check (the data is damaged): {what} "
            f"were dropped")


def hot_journal(path: Path) -> list[Path]:
    """The journal/WAL files a writer killed inside a transaction left beside a db3."""
    side = [Path(f"{path}{s}") for s in ("-journal", "-wal", "-shm")]
    return [p for p in side if p.exists() and p.stat().st_size > 0]


def sqlite_damage(path: Path) -> str:
    """'' when sqlite3 finds a db3 sound (quick_check), else what it reports."""
    try:
        con = sqlite3.connect(f"file:{path}?mode=ro", uri=True)
        try:
            rows = con.execute("PRAGMA quick_check").fetchall()
        finally:
            con.close()
    except sqlite3.DatabaseError as exc:
        return str(exc)
    return "" if rows == [("ok",)] else "; ".join(str(r[0]) for r in rows[:3])


def salvage_sqlite(src: Path, outdir: Path) -> tuple[Path, list[str]]:
    """A readable copy of db3 `src` in `outdir` (journal rolled back, readable rows of a
    corrupt file copied into a fresh database) and the warnings saying what was lost."""
    found = []
    copy = outdir / src.name
    shutil.copyfile(src, copy)
    side = hot_journal(src)
    for p in side:
        shutil.copyfile(p, outdir / p.name)
    if side:
        kinds = ", ".join(p.name[len(src.name) + 1:] for p in side)
        found.append(f"{src.name}: the writer left an unfinished transaction ({kinds}); read "
                     f"the last committed state (on a copy; the bag is unchanged)")
    con = sqlite3.connect(str(copy))
    try:
        con.execute("SELECT count(*) FROM sqlite_master").fetchone()   # rolls the journal back
    except sqlite3.DatabaseError as exc:
        con.close()
        raise BagError(f"{src}: sqlite3 cannot open it ({exc}): nothing to recover") from None
    con.close()
    damage = sqlite_damage(copy)
    if not damage:
        return copy, found
    fresh = outdir / f"{src.stem}_recovered.db3"
    kept, lost, total = _copy_readable(copy, fresh)
    ranges = ", ".join(f"{a}" if a == b else f"{a}-{b}" for a, b in lost[:5])
    more = ", ..." if len(lost) > 5 else ""
    n_lost = sum(b - a + 1 for a, b in lost)
    found.append(f"{src.name}: sqlite3 reports the file damaged ({damage}); recovered {kept} of "
                 f"{total} message rows, {n_lost} unreadable (rows {ranges}{more}) were lost"
                 if lost else
                 f"{src.name}: sqlite3 reports the file damaged ({damage}); every one of its "
                 f"{kept} message rows was still readable")
    return fresh, found


def _copy_readable(src: Path, dst: Path) -> tuple[int, list[tuple[int, int]], int]:
    """Copy the readable rows of a damaged rosbag2 db3 into a fresh one; returns (rows copied,
    [(first, last)] id ranges that could not be read, highest row id)."""
    old = sqlite3.connect(f"file:{src}?mode=ro", uri=True)
    new = sqlite3.connect(str(dst))
    try:
        try:                                   # the file's own schema (any rosbag2 version)
            schema = [sql for (sql,) in old.execute(
                "SELECT sql FROM sqlite_master WHERE type IN ('table', 'index') AND sql IS NOT "
                "NULL AND name NOT LIKE 'sqlite_%' ORDER BY type DESC")]
            for sql in schema:
                new.execute(sql)
        except sqlite3.DatabaseError:          # its catalogue is damaged: rosbag2's latest
            new.close()
            dst.unlink()
            new = sqlite3.connect(str(dst))
            new.executescript(SQLITE_SCHEMA)
        for table in ("schema", "metadata", "topics", "message_definitions", DIGEST_TABLE):
            try:
                rows = old.execute(f"SELECT * FROM {table}").fetchall()
                if rows:
                    marks = ",".join("?" * len(rows[0]))
                    new.executemany(f"INSERT INTO {table} VALUES ({marks})", rows)
            except sqlite3.DatabaseError:      # lost with its page, or another layout
                continue
        try:
            top = old.execute("SELECT max(id) FROM messages").fetchone()[0] or 0
            todo = [(a, min(a + SQLITE_BATCH - 1, top)) for a in range(1, top + 1, SQLITE_BATCH)]
        except sqlite3.DatabaseError:          # the last page is damaged: bisect from the top
            top = 1 << 40
            todo = [(1, top)]
        kept = 0
        lost: list[tuple[int, int]] = []
        todo.reverse()
        while todo:
            a, b = todo.pop()
            try:
                rows = old.execute("SELECT id, topic_id, timestamp, data FROM messages "
                                   "WHERE id BETWEEN ? AND ?", (a, b)).fetchall()
            except sqlite3.DatabaseError:
                if a == b:
                    if lost and lost[-1][1] == a - 1:
                        lost[-1] = (lost[-1][0], a)
                    else:
                        lost.append((a, a))
                else:
                    m = (a + b) // 2
                    todo += [(m + 1, b), (a, m)]
                continue
            new.executemany("INSERT INTO messages (id, topic_id, timestamp, data) "
                            "VALUES (?, ?, ?, ?)", rows)
            kept += len(rows)
        new.commit()
    finally:
        old.close()
        new.close()
    return kept, lost, top
