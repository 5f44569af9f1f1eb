"""Damaged and odd bags: each case names the message it expects. Without
--recover a cut or damaged bag is one line naming the input, what was found and the option;
with it, what can be read is analysed and the warnings say what was lost."""

import re
import sqlite3

import numpy as np
import pytest
from mcap.records import Chunk
from mcap.stream_reader import StreamReader

from bag_helpers import (
    PERIOD,
    PERIOD_NS,
    analyze_cli,
    analyze_cli_fails,
    series_messages,
    synthetic_series,
    write_series_bag,
)
from maryland_sim.bags import analysis as A
from maryland_sim.bags import bagio

N = 1000
CHUNK_STEPS = 100                 # the bags below flush (end a chunk) every 100 steps


def _chunked_bag(path, storage="mcap", n=N, order=None):
    """A bag of limb 1 (error and command) with a flush every CHUNK_STEPS steps, the steps
    written in `order` (default 0..n-1); returns the series."""
    series = synthetic_series(n, seed=21, limbs=(1,))
    msgs = list(series_messages(series[1], 1, PERIOD_NS))
    with bagio.BagWriter(path, storage) as bag:
        bag.add_topic("/limb1/error", A.ERROR_TYPE)
        bag.add_topic("/limb1/command", A.COMMAND_TYPE)
        for j, k in enumerate(range(n) if order is None else order):
            ns, err, cmd = msgs[k]
            bag.write("/limb1/error", ns, bagio.serialize(err, A.ERROR_TYPE))
            bag.write("/limb1/command", ns, bagio.serialize(cmd, A.COMMAND_TYPE))
            if j % CHUNK_STEPS == CHUNK_STEPS - 1:
                bag.flush()
    return series


def _offset_of_error(path, series, step: int) -> int:
    """Byte offset in the storage file of step `step`'s serialized LimbError."""
    ns, err, _ = list(series_messages(series[1], 1, PERIOD_NS))[step]
    data = path.read_bytes()
    at = data.find(bagio.serialize(err, A.ERROR_TYPE))
    assert at > 0
    return at


OUT = ["--no-plots", "--limbs", "1"]


def test_mcap_chunks_carry_crcs(tmp_path):
    _chunked_bag(tmp_path / "bag")
    with (tmp_path / "bag" / "bag.mcap").open("rb") as f:
        chunks = [r for r in StreamReader(f, emit_chunks=True).records if isinstance(r, Chunk)]
    assert len(chunks) == N // CHUNK_STEPS
    assert all(c.uncompressed_crc != 0 for c in chunks)


def test_flipped_bit_in_a_payload_is_an_error_and_recover_drops_its_chunk(tmp_path, capsys):
    """The flip that once moved SSE1 from 0.93879 to 0.93846 silently."""
    path = tmp_path / "bag"
    series = _chunked_bag(path)
    file = path / "bag.mcap"
    at = _offset_of_error(file, series, 550) + 20        # inside the float64 error of step 550
    data = bytearray(file.read_bytes())
    data[at] ^= 0x10
    file.write_bytes(bytes(data))
    out = ["--out", tmp_path / "out"] + OUT
    analyze_cli_fails([path] + out, capsys, str(file), "fails its CRC check", "add --recover")
    assert analyze_cli([path, "--recover", "--json"] + out) == 0
    text = capsys.readouterr().out
    entry = A.analyze(path, A.TopicNames(limbs=(1,)), recover=True).bags[0]
    assert entry.recovered
    assert any("fails its CRC check (the data is damaged): its 200 messages were dropped" in w
               for w in entry.warnings), entry.warnings
    assert any("limb 1: 100 missing step(s)" in w and "500-599" in w for w in entry.warnings)
    keep = np.r_[0:500, 600:N]
    # the figures add up step by step, in step order (loop.step.accumulate_figures)
    assert entry.limbs[1].total.sse_rad2 == sum(float(e) ** 2 for e in series[1].error[keep])
    assert '"recovered": true' in text


def test_mcap_cut_inside_its_first_chunk_says_empty_with_the_recovery_warning(tmp_path, capsys):
    path = tmp_path / "bag"
    series = _chunked_bag(path)
    file = path / "bag.mcap"
    (path / "metadata.yaml").unlink()
    file.write_bytes(file.read_bytes()[:_offset_of_error(file, series, 50)])
    out = ["--out", tmp_path / "out"] + OUT
    analyze_cli_fails([path] + out, capsys, str(path), "no metadata.yaml",
                      "no summary or footer", "recovered 0 messages", "add --recover")
    analyze_cli_fails([path, "--recover"] + out, capsys, str(path), "the bag is empty",
                      "no summary or footer", "recovered 0 messages on 0 topics",
                      "incomplete record and were dropped")


def test_mcap_cut_inside_its_third_chunk_keeps_the_first_two(tmp_path, capsys):
    path = tmp_path / "bag"
    series = _chunked_bag(path)
    file = path / "bag.mcap"
    file.write_bytes(file.read_bytes()[:_offset_of_error(file, series, 250)])
    analyze_cli_fails([file, "--out", tmp_path / "out"] + OUT, capsys, str(file),
                      "does not open as a complete bag", "recovered 400 messages", "add --recover")
    got, info = A.load_bag(file, A.TopicNames(limbs=(1,)), recover=True)
    assert got[1].step.tolist() == list(range(200))
    assert "recovered 400 messages on 2 topics from 2 complete chunks" in " ".join(info.warnings)


@pytest.mark.parametrize("recover", [[], ["--recover"]])
@pytest.mark.parametrize("as_file", [True, False])
def test_mcap_cut_to_its_magic_is_one_line_naming_the_input(tmp_path, capsys, recover, as_file):
    """Once `TypeError: ord() expected a character`."""
    path = tmp_path / "bag"
    _chunked_bag(path, n=10)
    file = path / "bag.mcap"
    file.write_bytes(file.read_bytes()[:8])
    target = file if as_file else path
    analyze_cli_fails([target, "--out", tmp_path / "out"] + OUT + recover, capsys, str(file),
                      "no complete record after its 8-byte magic", "nothing to recover")


def _corrupt_page_holding(file, offset: int) -> int:
    """Overwrite the database page that holds byte `offset` with garbage; returns its number."""
    con = sqlite3.connect(file)
    size = con.execute("PRAGMA page_size").fetchone()[0]
    con.close()
    page = offset // size
    data = bytearray(file.read_bytes())
    data[page * size:(page + 1) * size] = bytes(range(256)) * (size // 256)
    file.write_bytes(bytes(data))
    return page + 1


def test_sqlite3_with_a_corrupt_page_is_an_error_and_recover_keeps_the_other_rows(tmp_path,
                                                                                   capsys):
    path = tmp_path / "bag"
    series = _chunked_bag(path, "sqlite3")
    file = path / "bag.db3"
    _corrupt_page_holding(file, _offset_of_error(file, series, 500))
    out = ["--out", tmp_path / "out"] + OUT
    analyze_cli_fails([path] + out, capsys, str(path), "database disk image is malformed",
                      "unreadable", "were lost", "add --recover")
    got, info = A.load_bag(path, A.TopicNames(limbs=(1,)), recover=True)
    text = " ".join(info.warnings)
    found = re.search(r"sqlite3 reports the file damaged \(.*\); recovered (\d+) of 2000 "
                      r"message rows, (\d+) unreadable \(rows [\d, -]+\) were lost", text)
    assert info.recovered and found, text
    kept, lost = int(found[1]), int(found[2])
    assert kept + lost == 2 * N and lost > 0
    s1 = info.limbs[1]
    assert s1.errors + s1.commands == kept           # every readable row is analysed
    assert 500 not in got[1].step.tolist()           # the page held step 500's error
    assert np.array_equal(got[1].error, series[1].error[got[1].step])   # the rest is exact
    assert any("limb 1: " in w and "missing step(s)" in w for w in info.warnings)


@pytest.mark.parametrize("storage", bagio.STORAGES)
def test_log_times_running_backwards_across_chunks_give_a_correct_analysis(tmp_path, storage):
    """Log times that run backwards across chunks are legal in a bag: chunks written latest
    steps first give the analysis of the steps in order."""
    order = [k for c in reversed(range(N // CHUNK_STEPS))
             for k in range(c * CHUNK_STEPS, (c + 1) * CHUNK_STEPS)]
    path = tmp_path / "bag"
    series = _chunked_bag(path, storage, order=order)
    got, info = A.load_bag(path, A.TopicNames(limbs=(1,)))
    assert info.warnings == [] and not info.recovered
    assert got[1].step.tolist() == list(range(N))
    assert np.array_equal(got[1].error, series[1].error)
    assert np.array_equal(got[1].voltage, series[1].voltage)


def test_repeat_of_a_step_in_an_earlier_chunk_is_compared_with_the_right_message(tmp_path):
    """Log times backwards across chunks and a repeated step: once `IndexError: message 250 of
    301` in RawTopic.message; the repeat is now compared with the right message, identical."""
    path = tmp_path / "bag"
    series = synthetic_series(300, seed=22, limbs=(1,))
    msgs = list(series_messages(series[1], 1, PERIOD_NS))
    with bagio.BagWriter(path) as bag:
        bag.add_topic("/limb1/error", A.ERROR_TYPE)
        bag.add_topic("/limb1/command", A.COMMAND_TYPE)
        for block in (range(200, 300), range(0, 200), range(250, 251)):
            for k in block:
                ns, err, cmd = msgs[k]
                bag.write("/limb1/error", ns, bagio.serialize(err, A.ERROR_TYPE))
                bag.write("/limb1/command", ns, bagio.serialize(cmd, A.COMMAND_TYPE))
            bag.flush()
    got, info = A.load_bag(path, A.TopicNames(limbs=(1,)))
    assert (info.limbs[1].duplicate_errors, info.limbs[1].conflicting_errors) == (1, 0)
    assert info.warnings == [] and len(info.notes) == 1
    assert float(np.sum(got[1].error ** 2)) == float(np.sum(series[1].error ** 2))


def test_a_sound_bag_passes_recover_unchanged(tmp_path):
    series = synthetic_series(200, seed=23, limbs=(1,))
    write_series_bag(tmp_path / "bag", series, PERIOD)
    got, info = A.load_bag(tmp_path / "bag", A.TopicNames(limbs=(1,)), recover=True)
    assert not info.recovered and info.warnings == []
    assert np.array_equal(got[1].error, series[1].error)
