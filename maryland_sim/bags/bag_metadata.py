"""A bag's `metadata.yaml` checked, and compared with what its storage files hold.

rosbag2 writes metadata.yaml when it closes a bag; the storage files (mcap, sqlite3) hold the
messages. The readers here take the topics and counts from the storage itself, so a metadata
file that lies (claims no messages, wrong counts, other topics) cannot make a full bag look
empty: it is one warning (`disagreement`). A metadata file that is no rosbag2 metadata at all
is one line naming the file and what is wrong (`read_metadata`).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml

from maryland_sim.bags.raw import BagError, TopicMeta

#: The newest metadata version the readers know (rosbag2 Kilted writes 9).
NEWEST_VERSION = 9
_WANTED = ("expected a mapping rosbag2_bagfile_information with version (at most "
           f"{NEWEST_VERSION}), storage_identifier, relative_file_paths, message_count and "
           "topics_with_message_count")


def read_metadata(folder: Path) -> dict:
    """rosbag2_bagfile_information of `folder`/metadata.yaml, checked for what the readers
    use; BagError (one line naming the file and what is wrong) when it is not that."""
    file = folder / "metadata.yaml"
    try:
        doc = yaml.safe_load(file.read_bytes())
    except OSError as exc:
        raise BagError(f"{file}: cannot read: {exc.strerror}") from None
    except yaml.YAMLError as exc:
        raise BagError(f"{file}: not valid rosbag2 metadata: not YAML "
                       f"({_yaml_problem(exc)}); {_WANTED}") from None
    what = _problem(doc)
    if what:
        raise BagError(f"{file}: not valid rosbag2 metadata: {what}; {_WANTED}")
    return doc["rosbag2_bagfile_information"]


def _yaml_problem(exc: yaml.YAMLError) -> str:
    """What a YAML parser found and where, on one line."""
    problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
    mark = getattr(exc, "problem_mark", None)
    where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
    return f"{problem}{where}".replace("\n", " ")


def _is_count(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool) and value >= 0


def _problem(doc: Any) -> str:
    """'' when `doc` is rosbag2 metadata as the readers use it, else the first thing wrong."""
    if not isinstance(doc, dict) or not isinstance(doc.get("rosbag2_bagfile_information"),
                                                   dict):
        return f"its top level is {_kind(doc)}, not a mapping with rosbag2_bagfile_information"
    info = doc["rosbag2_bagfile_information"]
    version = info.get("version")
    if not _is_count(version) or version > NEWEST_VERSION:
        return f"version is {version!r}"
    if not isinstance(info.get("storage_identifier"), str):
        return f"storage_identifier is {info.get('storage_identifier')!r}"
    paths = info.get("relative_file_paths")
    if not isinstance(paths, list) or not all(isinstance(p, str) for p in paths):
        return f"relative_file_paths is {_kind(paths)}, not a list of file names"
    if not _is_count(info.get("message_count")):
        return f"message_count is {info.get('message_count')!r}"
    topics = info.get("topics_with_message_count")
    if not isinstance(topics, list):
        return f"topics_with_message_count is {_kind(topics)}, not a list"
    for j, entry in enumerate(topics):
        meta = entry.get("topic_metadata") if isinstance(entry, dict) else None
        if not isinstance(meta, dict) or not isinstance(meta.get("name"), str) or \
                not isinstance(meta.get("type"), str) or not _is_count(entry.get("message_count")):
            return (f"topics_with_message_count entry {j} is not a topic_metadata (name, type) "
                    f"with a message_count")
    return ""


def _kind(value: Any) -> str:
    if value is None:
        return "empty"
    return f"a {type(value).__name__}" if isinstance(value, (dict, list)) else repr(value)[:40]


def reader_paths(path: Path, files: list[Path], meta: dict | None) -> list[Path]:
    """What a reader opens: the storage `files` themselves (their topics and counts are the
    storage's, whatever metadata.yaml says), or the bag folder `path` when metadata says
    rosbag2 compressed the messages (which only a folder reader decompresses)."""
    mode = str((meta or {}).get("compression_mode") or "").lower()
    return [path] if mode not in ("", "none") else files


def metadata_topics(info: dict) -> dict[str, tuple[str, int]]:
    """{topic: (type, message count)} as metadata `info` states them."""
    out: dict[str, tuple[str, int]] = {}
    for entry in info["topics_with_message_count"]:
        meta = entry["topic_metadata"]
        _, count = out.get(meta["name"], ("", 0))
        out[meta["name"]] = (meta["type"], count + entry["message_count"])
    return out


def disagreement(info: dict, storage: str, files: list[Path],
                 topics: dict[str, TopicMeta]) -> list[str]:
    """Where metadata `info` and the storage (kind, files, topics read from them) disagree,
    one phrase each; [] when they agree."""
    found = []
    if info["storage_identifier"] != storage:
        found.append(f"storage {info['storage_identifier']!r} in metadata, {storage} files")
    listed = {Path(p).name for p in info["relative_file_paths"]}
    present = {f.name for f in files}
    if listed - present:
        found.append(f"lists missing file(s) {', '.join(sorted(listed - present))}")
    if present - listed:
        found.append(f"does not list {', '.join(sorted(present - listed))}")
    total = sum(m.count for m in topics.values())
    if info["message_count"] != total:
        found.append(f"{info['message_count']} messages in metadata, {total} in the storage")
    stated = metadata_topics(info)
    for name in sorted(set(stated) | set(topics)):    # a topic absent is one of 0 messages
        if name not in topics:
            if stated[name][1]:
                found.append(f"{name} in metadata only")
        elif name not in stated:
            if topics[name].count:
                found.append(f"{name} in the storage only")
        elif stated[name][0] != topics[name].msgtype:
            found.append(f"{name}: type {stated[name][0]} in metadata, "
                         f"{topics[name].msgtype} in the storage")
        elif stated[name][1] != topics[name].count:
            found.append(f"{name}: {stated[name][1]} messages in metadata, "
                         f"{topics[name].count} in the storage")
    return found
