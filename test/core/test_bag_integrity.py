"""Bags that are damaged where their storage cannot see it, or whose metadata lies: a flipped
bit in an sqlite3 message is found by its digest, a garbage metadata.yaml is one line, a lying
one is a warning over what the storage holds, and a message that does not decode is left out
with a warning naming its topic and index."""

import sqlite3

import numpy as np
import pytest
import yaml

from bag_helpers import (
    PERIOD,
    PERIOD_NS,
    add_run_record,
    add_series,
    analyze_cli,
    analyze_cli_fails,
    ros2_bag_record_style,
    series_messages,
    synthetic_series,
    write_series_bag,
)
from maryland_sim.bags import analysis as A
from maryland_sim.bags import bagio
from maryland_sim.bags.sqlite_digests import DIGEST_TABLE, message_digest

N = 1000
OUT = ["--no-plots", "--limbs", "1"]
LIMB1 = A.TopicNames(limbs=(1,))


def _limb1_bag(path, storage="sqlite3", n=N):
    """A bag of limb 1 (error and command) of n steps; returns the series."""
    series = synthetic_series(n, seed=21, limbs=(1,))
    write_series_bag(path, series, PERIOD, storage=storage)
    return series


def _sse(series, keep=slice(None)) -> float:
    """SSE [rad^2] as the analysis adds it up: step by step, in step order."""
    return sum(float(e) ** 2 for e in series[1].error[keep])


def test_sqlite3_writer_stores_a_digest_per_message_that_rosbags_ignores(tmp_path):
    from rosbags.highlevel import AnyReader

    path = tmp_path / "bag"
    _limb1_bag(path, n=50)
    con = sqlite3.connect(path / "bag.db3")
    rows = con.execute(f"SELECT m.topic_id, m.timestamp, m.data, d.crc32 FROM messages m JOIN "
                       f"{DIGEST_TABLE} d ON d.message_id = m.id").fetchall()
    con.close()
    assert len(rows) == 100
    assert all(message_digest(t, ns, data) == crc for t, ns, data, crc in rows)
    with AnyReader([path]) as reader:            # rosbags reads the bag as before
        assert sum(1 for _ in reader.messages()) == 100
    with AnyReader([path / "bag.db3"]) as reader:
        assert {c.topic: c.msgcount for c in reader.connections} == \
            {"/limb1/error": 50, "/limb1/command": 50}


def test_flipped_bit_in_an_sqlite3_payload_is_an_error_and_recover_leaves_it_out(tmp_path,
                                                                                 capsys):
    """The flip that once moved SSE1 from 0.938788 to 0.938464 silently."""
    path = tmp_path / "bag"
    series = _limb1_bag(path)
    file = path / "bag.db3"
    _, err, _ = list(series_messages(series[1], 1, PERIOD_NS))[550]
    data = bytearray(file.read_bytes())
    at = data.find(bagio.serialize(err, A.ERROR_TYPE)) + 20   # inside step 550's error
    assert at > 20
    data[at] ^= 0x10
    file.write_bytes(bytes(data))
    out = ["--out", tmp_path / "out"] + OUT
    analyze_cli_fails([path] + out, capsys, str(file), "fail their digest check",
                      "/limb1/error message 550", "add --recover")
    assert analyze_cli([path, "--recover"] + out) == 0
    entry = A.analyze(path, LIMB1, recover=True).bags[0]
    assert entry.recovered
    assert any("fail their digest check" in w and "/limb1/error message 550" in w
               for w in entry.warnings), entry.warnings
    keep = np.r_[0:550, 551:N]
    assert entry.limbs[1].total.sse_rad2 == _sse(series, keep)


def test_sqlite3_bag_without_digests_is_analysed_with_a_note(tmp_path):
    series = synthetic_series(200, seed=4, limbs=(1,))
    path = ros2_bag_record_style(tmp_path / "rec", series, "sqlite3")
    entry = A.analyze(path, LIMB1).bags[0]
    assert any("cannot be checked" in n and "mcap" in n for n in entry.notes), entry.notes
    assert entry.limbs[1].total.sse_rad2 == _sse(series)
    mine = tmp_path / "mine"
    _limb1_bag(mine, n=20)
    assert not any("cannot be checked" in n for n in A.analyze(mine, LIMB1).bags[0].notes)


@pytest.mark.parametrize("text", [
    b"\x00\xff\xfe garbage",
    b"rosbag2_bagfile_information: [unclosed\n  - x: {\n",
    b"just a string\n",
    b"rosbag2_bagfile_information:\n  version: 99\n",
    b"rosbag2_bagfile_information:\n  version: 9\n  storage_identifier: sqlite3\n"
    b"  relative_file_paths: [bag.db3]\n  message_count: -1\n",
    b"",
])
def test_garbage_metadata_is_one_line_naming_the_file(tmp_path, capsys, text):
    path = tmp_path / "bag"
    series = _limb1_bag(path, n=100)
    (path / "metadata.yaml").write_bytes(text)
    out = ["--out", tmp_path / "out"] + OUT
    analyze_cli_fails([path] + out, capsys, str(path / "metadata.yaml"),
                      "not valid rosbag2 metadata", "add --recover")
    entry = A.analyze(path, LIMB1, recover=True).bags[0]
    assert any("not valid rosbag2 metadata" in w for w in entry.warnings), entry.warnings
    assert entry.limbs[1].total.sse_rad2 == _sse(series)


def _lie(path, change):
    """Rewrite the bag's metadata.yaml with `change(info)` applied."""
    doc = yaml.safe_load((path / "metadata.yaml").read_text())
    change(doc["rosbag2_bagfile_information"])
    (path / "metadata.yaml").write_text(yaml.safe_dump(doc, sort_keys=False))


def _no_messages(info):
    info["message_count"] = 0
    for entry in info["topics_with_message_count"]:
        entry["message_count"] = 0


def _wrong_counts(info):
    info["message_count"] = 7
    info["topics_with_message_count"][0]["message_count"] = 3


def _wrong_type(info):
    info["topics_with_message_count"][1]["topic_metadata"]["type"] = "std_msgs/msg/String"


def _wrong_topics(info):
    info["topics_with_message_count"][0]["topic_metadata"]["name"] = "/limb9/error"
    info["topics_with_message_count"].pop(1)


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
@pytest.mark.parametrize("change, needle", [
    (_no_messages, "0 messages in metadata, 2000 in the storage"),
    (_wrong_counts, "/limb1/error: 3 messages in metadata, 1000 in the storage"),
    (_wrong_type, "/limb1/command: type std_msgs/msg/String in metadata, maryland_msgs"),
    (_wrong_topics, "/limb9/error in metadata only"),
])
def test_lying_metadata_is_one_warning_and_the_storage_is_read(tmp_path, storage, change,
                                                               needle):
    path = tmp_path / "bag"
    series = _limb1_bag(path, storage)
    _lie(path, change)
    entry = A.analyze(path, LIMB1).bags[0]
    said = [w for w in entry.warnings if "metadata.yaml disagrees with the storage" in w]
    assert len(said) == 1 and needle in said[0], entry.warnings
    assert entry.limbs[1].total.sse_rad2 == _sse(series)
    assert not entry.recovered


def test_truthful_metadata_gives_no_warning(tmp_path):
    path = tmp_path / "bag"
    _limb1_bag(path, n=30)
    assert A.analyze(path, LIMB1).bags[0].warnings == []


def test_malformed_messages_are_left_out_with_a_warning_naming_topic_and_index(tmp_path,
                                                                               capsys):
    """A 12-byte /run/status (and a cut error and applied record) does not stop the analysis,
    with or without --recover."""
    n = 300
    series = synthetic_series(n, seed=5)
    path = tmp_path / "bag"
    applied = {i: [(float(v), f"/limb{i}_controller") for v in series[i].voltage]
               for i in (1, 2, 3)}
    with bagio.BagWriter(path, "mcap") as bag:
        add_series(bag, series, PERIOD_NS, A.TopicNames().in_bag((), path))
        add_run_record(bag, n, PERIOD_NS, applied, f"{n} steps")
        bag.write("/run/status", (n + 1) * PERIOD_NS, b"\x00\x01\x00\x00" + bytes(8))
        bag.write("/run/applied_commands", 5 * PERIOD_NS + 1, b"\x00\x01\x00\x00" + bytes(30))
        good = bagio.serialize(list(series_messages(series[2], 2, PERIOD_NS))[7][1],
                               A.ERROR_TYPE)
        bag.write("/limb2/error", 7 * PERIOD_NS, good[:21])
    for extra in ([], ["--recover"]):
        assert analyze_cli([path, "--out", tmp_path / "out", "--no-plots"] + extra) == 0
        capsys.readouterr()
    entry = A.analyze(path).bags[0]
    for topic, index in (("/run/status", 1), ("/run/applied_commands", 6),
                         ("/limb2/error", 8)):
        assert any(f"topic {topic}: 1 of" in w and f"(messages {index};" in w and
                   "does not decode" in w for w in entry.warnings), (topic, entry.warnings)
    assert entry.status is not None and entry.status.state == "completed"
    assert entry.status.step == n
    for i in (1, 2, 3):
        assert entry.limbs[i].total.sse_rad2 == _sse({1: series[i]})


@pytest.mark.parametrize("final", [True, False], ids=["running-then-completed", "running-only"])
def test_the_running_status_is_no_verdict(tmp_path, final):
    """The simulator latches `running` at step 0 and its final status at the end: the analysis
    reports the final one, also when the run ended at step 0 (both stamped t = 0); a bag that
    holds only `running` is of a run cut before its end: no status."""
    from maryland_sim.bags.analysis.messages import STATUS_TYPE
    from maryland_sim.bags.analysis.reconcile import run_status
    from maryland_sim.bags.typestore import message

    stamp = message("builtin_interfaces/msg/Time", sec=0, nanosec=0)
    header = message("std_msgs/msg/Header", stamp=stamp, frame_id="base")
    path = tmp_path / "bag"
    with bagio.BagWriter(path, "mcap") as bag:
        bag.add_topic("/run/status", STATUS_TYPE)
        for state, reason in [("running", "1000 steps at T = 0.001 s")] + (
                [("interrupted", "interrupted at t = 0.000 s")] if final else []):
            bag.write("/run/status", 0, bagio.serialize(message(
                STATUS_TYPE, header=header, state=state, step=0, limb=0, reason=reason),
                STATUS_TYPE))
    with bagio.open_bag(path) as bag:
        status = run_status(bag, "/run/status", last_step=0)
    if final:
        assert (status.state, status.step) == ("interrupted", 0), status
    else:
        assert status is None
