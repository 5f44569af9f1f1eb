"""maryland_sim.bags.analysis: exact figures from bags of every origin, step bookkeeping, bad
input."""

import csv
import dataclasses
import json

import numpy as np
import pytest

from bag_helpers import (
    PERIOD,
    PERIOD_NS,
    add_series,
    analyze_cli,
    analyze_cli_fails,
    ros2_bag_record_style,
    run_killed_writer,
    series_messages,
    synthetic_series,
    write_series_bag,
)
from maryland_sim.bags import analysis as A
from maryland_sim.bags import bagio
from maryland_sim.loop.metrics import limb_report

STORE = bagio.rig_typestore()
T = STORE.types


def _sse(errors) -> float:
    """Sum of e^2 step by step, in step order: how every figure is defined (loop.step)."""
    sse = 0.0
    for e in errors:
        sse += e * e
    return sse


def _expected(series, v_max=24.0):
    return {i: limb_report(s, PERIOD, v_max) for i, s in series.items()}


def _assert_report_equals(entry, series, v_max=24.0):
    """Every figure of every limb and segment equal to limb_report on the original series."""
    for i, ref in _expected(series, v_max).items():
        limb = entry["limbs"][str(i)]
        assert limb["total"] == A.figure_values(ref["total"])
        assert [(s["controller"], s["epoch"], s["start_step"], s["stop_step"], s["figures"])
                for s in limb["segments"]] == \
            [(seg.controller, seg.epoch, seg.start, seg.stop, A.figure_values(fig))
             for seg, fig in ref["segments"]]
        assert limb["total"]["sse_rad2"] == _sse(series[i].error)


@pytest.mark.parametrize("storage", bagio.STORAGES)
def test_exact_figures_per_limb_and_segment(tmp_path, storage):
    series = synthetic_series(2000, seed=1, switch_at=1234)
    write_series_bag(tmp_path / "bag", series, PERIOD, storage=storage)
    report = A.analyze(tmp_path / "bag")
    entry = report.to_json_dict()["bags"][0]
    assert entry["warnings"] == [] and not entry["recovered"]
    assert entry["period"] == PERIOD and entry["period_source"] == "stamps"
    _assert_report_equals(entry, series)
    seg = report.bags[0].limbs[1].segments
    assert [(s.controller, s.start_step, s.stop_step) for s in seg] == \
        [("pid", 0, 1234), ("llfc", 1234, 2000)]
    got, info = A.load_bag(tmp_path / "bag")
    for i in series:                               # the rebuilt series is the original one
        for name in ("step", "error", "error_rate", "reference", "position", "voltage",
                     "saturated", "controller", "epoch"):
            assert np.array_equal(getattr(got[i], name), getattr(series[i], name)), name
        assert np.allclose(got[i].t, series[i].t, rtol=0, atol=1e-15)


@pytest.mark.parametrize("storage", bagio.STORAGES)
def test_bag_written_like_ros2_bag_record(tmp_path, storage):
    series = synthetic_series(1500, seed=7, switch_at=700)
    path = ros2_bag_record_style(tmp_path / "rosbag2_2025_12_13-10_00_00", series, storage)
    entry = A.analyze(path).to_json_dict()["bags"][0]
    assert entry["warnings"] == []
    assert "/rosout" in entry["topics"]            # listed, not needed
    _assert_report_equals(entry, series)


def test_runner_series_round_trip_through_a_bag(tmp_path):
    """The offline runner's record, written as the graph would record it and analysed, gives
    the runner's own report, bit for bit; a bag does not know the holding voltage, so its
    effort_above_hold is reported as unknown (None)."""
    from maryland_sim.base.config import load_rig, load_run
    from maryland_sim.loop.runner import Runner
    run = dataclasses.replace(load_run(), duration=0.4)
    result = Runner(load_rig(), run).run_one(("pid", "fopid", "llfc"))
    write_series_bag(tmp_path / "bag", result.series, run.period)
    entry = A.analyze(tmp_path / "bag").to_json_dict()["bags"][0]
    for i, rep in result.reports.items():
        from_bag, from_runner = dict(entry["limbs"][str(i)]["total"]), A.figure_values(rep["total"])
        assert from_bag.pop("effort_above_hold") is None
        assert from_runner.pop("effort_above_hold") > 0.0
        assert from_bag == from_runner


def _write_raw(path, storage, rows, extra_topics=()):
    """rows: (topic, msgtype, msg) in bag order, stamped by their header."""
    with bagio.BagWriter(path, storage) as bag:
        for topic, msgtype in extra_topics:
            bag.add_topic(topic, msgtype)
        for topic, msgtype, msg in rows:
            bag.add_topic(topic, msgtype)
            ns = msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec
            bag.write(topic, ns, bagio.serialize(msg, msgtype))


def _rows(series, keep=lambda i, kind, k: True):
    out = []
    for i, s in series.items():
        for k, (ns, err, cmd) in enumerate(series_messages(s, i, PERIOD_NS)):
            if keep(i, "e", k):
                out.append((f"/limb{i}/error", A.ERROR_TYPE, err))
            if keep(i, "c", k):
                out.append((f"/limb{i}/command", A.COMMAND_TYPE, cmd))
    return out


def test_missing_duplicated_and_unpaired_steps(tmp_path):
    n = 400
    series = synthetic_series(n, seed=3, limbs=(1, 2, 3))
    gap = set(range(100, 110))                      # limb 1: steps 100..109 lost entirely
    rows = _rows(series, keep=lambda i, kind, k: not (i == 1 and k in gap)
                 and not (i == 2 and kind == "c" and k == 50)      # limb 2: error without cmd
                 and not (i == 3 and kind == "e" and k == 60))     # limb 3: cmd without error
    # limb 1: step 5 and 6 recorded twice; the second copy has another value and must be ignored
    dup = {}
    for topic, typ, msg in list(rows):
        if topic == "/limb1/error" and msg.step in (5, 6):
            d = dataclasses.replace(msg, error=123.0)
            rows.append((topic, typ, d))
            dup[msg.step] = d
        if topic == "/limb1/command" and msg.step == 6:
            rows.append((topic, typ, msg))
    _write_raw(tmp_path / "bag", "mcap", rows)
    got, info = A.load_bag(tmp_path / "bag")
    s1 = info.limbs[1]
    assert (s1.missing, s1.missing_ranges, s1.duplicate_errors, s1.duplicate_commands) == \
        (10, [[100, 109]], 2, 1)
    assert (s1.conflicting_errors, s1.conflicting_commands) == (2, 0)   # the command: identical
    assert info.limbs[2].errors_without_command == 1 and info.limbs[2].steps == n - 1
    assert info.limbs[3].commands_without_error == 1 and info.limbs[3].steps == n - 1
    assert info.limbs[2].missing == 0 and info.limbs[3].missing == 0
    text = " | ".join(info.warnings)
    assert "limb 1: 10 missing step(s)" in text and "100-109" in text
    assert "limb 1: duplicated steps: 2 error and 1 command message(s) repeat a step, " \
        "2 and 0 of them unlike the first" in text
    assert "limb 2: 1 error(s) without a command (e.g. step 50)" in text
    assert "limb 3: 1 command(s) without an error (e.g. step 60)" in text
    keep1 = np.array([k for k in range(n) if k not in gap])
    assert np.array_equal(got[1].step, keep1)
    assert A.limb_report(got[1], PERIOD, 24.0)["total"].sse_rad2 == \
        _sse(series[1].error[keep1])       # first copies kept, each step once
    keep2 = np.array([k for k in range(n) if k != 50])
    assert float(np.sum(got[2].error ** 2)) == float(np.sum(series[2].error[keep2] ** 2))


def test_identical_repeats_of_a_resent_step_are_a_note_not_a_warning(tmp_path, capsys):
    """A lockstep resend: step 0 and step 7 published again, answered again identically (and
    a NaN repeated is still identical). Counted once, noted, no warning, figures unchanged."""
    n = 60
    series = synthetic_series(n, seed=4, limbs=(1, 2, 3))
    series[2].error[3] = np.nan
    rows = _rows(series)
    again = [r for r in rows if r[2].step in (0, 7) or (r[0] == "/limb2/error" and r[2].step == 3)]
    rows += again
    _write_raw(tmp_path / "bag", "mcap", rows)
    got, info = A.load_bag(tmp_path / "bag")
    s1 = info.limbs[1]
    assert (s1.duplicate_errors, s1.duplicate_commands) == (2, 2)
    assert (s1.conflicting_errors, s1.conflicting_commands) == (0, 0)
    assert info.limbs[2].duplicate_errors == 3 and info.limbs[2].conflicting_errors == 0
    assert not [w for w in info.warnings if "duplicated" in w]
    assert any("limb 1: 2 error and 2 command message(s) repeat a step identically" in note
               for note in info.notes)
    assert np.array_equal(got[1].step, np.arange(n))
    assert float(np.sum(got[1].error ** 2)) == float(np.sum(series[1].error ** 2))
    assert analyze_cli([str(tmp_path / "bag"), "--out", str(tmp_path / "out"), "--no-plots",
                   "--strict"]) != 0                         # the NaN warns; the repeats do not
    assert "note: limb 1: 2 error and 2 command" in capsys.readouterr().out


@pytest.mark.parametrize("field", ["velocity", "reference_rate"])
def test_a_repeat_differing_in_any_field_is_a_conflict(tmp_path, field):
    """Even in a field the figures do not use: the copies are compared byte for byte."""
    series = synthetic_series(30, seed=6, limbs=(1, 2, 3))
    rows = _rows(series)
    first = next(r for r in rows if r[0] == "/limb3/error" and r[2].step == 9)
    rows.append((first[0], first[1], dataclasses.replace(first[2], **{field: 99.0})))
    _write_raw(tmp_path / "bag", "sqlite3", rows)
    _, info = A.load_bag(tmp_path / "bag")
    s3 = info.limbs[3]
    assert (s3.duplicate_errors, s3.conflicting_errors) == (1, 1)
    assert any("limb 3: duplicated steps: 1 error and 0 command message(s) repeat a step, "
               "1 and 0 of them unlike the first" in w for w in info.warnings)
    A.write_outputs(A.analyze(tmp_path / "bag"), tmp_path / "out")
    with open(tmp_path / "out" / "figures.csv") as fh:
        rows = list(csv.DictReader(fh))
    (limb3,) = [r for r in rows if r["limb"] == "3" and r["segment"] == "all"]
    assert limb3["conflicting_errors"] == "1" and limb3["duplicate_errors"] == "1"
    assert all(None not in r for r in rows)        # every row as wide as the header


@pytest.mark.parametrize("storage", bagio.STORAGES)
def test_killed_recorder_bag_is_analysed_with_a_warning(tmp_path, storage, capsys):
    path = tmp_path / "killed"
    run_killed_writer(path, storage, n_flushed=750, n_more=300)
    analyze_cli_fails([str(path), "--out", str(tmp_path / "out"), "--no-plots"], capsys,
               str(path), "no metadata.yaml", "add --recover")
    code = analyze_cli([str(path), "--out", str(tmp_path / "out"), "--no-plots", "--recover"])
    out = capsys.readouterr().out
    assert code == 0
    assert "RECOVERED" in out and "warning:" in out and "no metadata.yaml" in out
    report = json.loads((tmp_path / "out" / "report.json").read_text())
    entry = report["bags"][0]
    assert entry["recovered"]
    full = synthetic_series(1050, seed=5)
    for i in (1, 2, 3):
        assert entry["limbs"][str(i)]["total"]["steps"] == 750
        assert entry["limbs"][str(i)]["total"]["sse_rad2"] == \
            _sse(full[i].error[:750])


def test_bad_input_gives_a_message_and_non_zero_exit(tmp_path, capsys):
    out = ["--out", str(tmp_path / "out"), "--no-plots"]
    (tmp_path / "notes.txt").write_text("not a bag")
    analyze_cli_fails([str(tmp_path / "notes.txt")] + out, capsys, "notes.txt", "not a bag",
                "expected a rosbag2 bag")
    analyze_cli_fails([str(tmp_path / "nothing")] + out, capsys, "no such file or folder")
    (tmp_path / "folder").mkdir()
    analyze_cli_fails([str(tmp_path / "folder")] + out, capsys, "neither metadata.yaml")
    (tmp_path / "zero").mkdir()
    (tmp_path / "zero" / "zero_0.mcap").write_bytes(b"")
    analyze_cli_fails([str(tmp_path / "zero")] + out, capsys, "zero_0.mcap", "empty (0 bytes)")

    # missing topics: name them and list what the bag has
    js = T["sensor_msgs/msg/JointState"](
        header=T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=0, nanosec=0),
                                        frame_id=""),
        name=["theta11"], position=np.zeros(1), velocity=np.zeros(1), effort=np.zeros(1))
    _write_raw(tmp_path / "js", "mcap", [("/joint_states", "sensor_msgs/msg/JointState", js)])
    analyze_cli_fails([str(tmp_path / "js")] + out, capsys, "missing topic(s) /limb1/error",
                "/limb3/command", "the bag has: /joint_states (sensor_msgs/msg/JointState, 1)")

    # empty bags: no topics at all, and the topics without messages
    with bagio.BagWriter(tmp_path / "void", "sqlite3"):
        pass
    analyze_cli_fails([str(tmp_path / "void")] + out, capsys, "the bag is empty (no topics)")
    _write_raw(tmp_path / "empty", "mcap", [], extra_topics=[
        (f"/limb{i}/{w}", A.ERROR_TYPE if w == "error" else A.COMMAND_TYPE)
        for i in (1, 2, 3) for w in ("error", "command")])
    analyze_cli_fails([str(tmp_path / "empty")] + out, capsys, "the bag is empty")

    # a type it cannot decode: wrong type on a topic, and bytes that are not the type
    series = synthetic_series(5, seed=0, limbs=(1,))
    rows = _rows(series)
    with bagio.BagWriter(tmp_path / "wrongtype", "mcap") as bag:
        bag.add_topic("/limb1/error", "std_msgs/msg/String")
        bag.add_topic("/limb1/command", A.COMMAND_TYPE)
        bag.write("/limb1/error", 0, bagio.serialize(T["std_msgs/msg/String"](data="x"),
                                                     "std_msgs/msg/String"))
        for topic, typ, msg in rows:
            if topic == "/limb1/command":
                bag.write(topic, 0, bagio.serialize(msg, typ))
    analyze_cli_fails([str(tmp_path / "wrongtype"), "--limbs", "1"] + out, capsys,
                "cannot decode topic /limb1/error", "std_msgs/msg/String",
                "expected maryland_msgs/msg/LimbError")
    with bagio.BagWriter(tmp_path / "garbage", "sqlite3") as bag:
        bag.add_topic("/limb1/error", A.ERROR_TYPE)
        bag.add_topic("/limb1/command", A.COMMAND_TYPE)
        for topic, typ, msg in rows:
            data = bagio.serialize(msg, typ)
            bag.write(topic, 0, data[:21] if topic == "/limb1/error" else data)
    analyze_cli_fails([str(tmp_path / "garbage"), "--limbs", "1"] + out, capsys,
                "garbage", "/limb1/error", "does not decode as maryland_msgs/msg/LimbError")

    # bad options are messages too
    write_series_bag(tmp_path / "ok", series, PERIOD)
    analyze_cli_fails([str(tmp_path / "ok"), "--error-topic-format", "/limb/error"] + out, capsys,
                "has no {i}")
    analyze_cli_fails([str(tmp_path / "ok"), "--period", "-1"] + out, capsys, "--period")


def test_cli_outputs_tables_json_csv_and_plots(tmp_path, capsys):
    a = synthetic_series(1200, seed=8, switch_at=600)
    b = synthetic_series(1200, seed=9)
    rng = np.random.default_rng(0)
    plat = {"position": rng.normal(0, 0.01, (1200, 3)), "reference": rng.normal(0, 0.01, (1200, 3))}
    write_series_bag(tmp_path / "run_a", a, PERIOD, platform=plat)
    write_series_bag(tmp_path / "run_b", b, PERIOD, storage="sqlite3")
    out = tmp_path / "out"
    code = analyze_cli([str(tmp_path / "run_a"), str(tmp_path / "run_b"), "--out", str(out)])
    text = capsys.readouterr().out
    assert code == 0
    assert "SSE[rad^2]" in text and "SSE[deg^2]" in text and "#1 llfc [600,1200)" in text
    assert "comparison" in text and "run_a" in text and "run_b" in text
    report = json.loads((out / "report.json").read_text())
    assert [x["name"] for x in report["bags"]] == ["run_a", "run_b"]
    _assert_report_equals(report["bags"][0], a)
    _assert_report_equals(report["bags"][1], b)
    rows = list(csv.DictReader((out / "figures.csv").open()))
    assert len(rows) == 2 * 3 + 3 * 2 + 3 * 1          # totals + segments of a and of b
    assert float(rows[0]["sse_rad2"]) == report["bags"][0]["limbs"]["1"]["total"]["sse_rad2"]
    cmp_rows = list(csv.reader((out / "comparison.csv").open()))
    assert cmp_rows[0] == ["limb", "figure", "unit", "run_a", "run_b"]
    for name in ("tracking", "platform", "errors", "voltages", "controllers"):
        assert (out / "plots" / "run_a" / f"{name}.png").stat().st_size > 5000
    assert not (out / "plots" / "run_b" / "platform.png").exists()   # not recorded there

    code = analyze_cli([str(tmp_path / "run_b"), "--out", str(out / "j"), "--no-plots", "--json"])
    printed = json.loads(capsys.readouterr().out)
    assert code == 0 and printed["bags"][0]["limbs"]["2"]["total"]["steps"] == 1200
    assert "comparison" not in printed


def test_period_option_topic_formats_and_stamp_checks(tmp_path):
    series = synthetic_series(300, seed=2, limbs=(2,))
    names = A.TopicNames(error="/arm/{i}/e", command="/arm/{i}/u", limbs=(2,))
    write_series_bag(tmp_path / "bag", series, 0.002, topics=names)
    with pytest.raises(A.AnalysisError, match="missing topic"):
        A.load_bag(tmp_path / "bag")
    got, info = A.load_bag(tmp_path / "bag", names)
    assert info.period == 0.002 and info.warnings == []
    got, info = A.load_bag(tmp_path / "bag", names, period=0.001)
    assert info.period_source == "option" and "differs from the stamps" in info.warnings[0]
    one = {2: synthetic_series(1, seed=2, limbs=(2,))[2]}
    write_series_bag(tmp_path / "one", one, 0.001, topics=names)
    with pytest.raises(A.AnalysisError, match="pass --period"):
        A.load_bag(tmp_path / "one", names)
    assert A.load_bag(tmp_path / "one", names, period=0.001)[1].period == 0.001


def test_register_adds_the_analyze_subcommand():
    import argparse

    from maryland_sim.cli import analyze as analyze_command

    parser = argparse.ArgumentParser(prog="maryland")
    sub = parser.add_subparsers(dest="command")
    analyze_command.register(sub)
    args = parser.parse_args(["analyze", "x", "--no-plots", "--json", "--limbs", "1", "2"])
    assert args.func is analyze_command.run and args.bags == ["x"] and args.limbs == [1, 2]
    assert parser.parse_args(["analyze", "x", "--recover"]).recover
    for gone in (["--v-max", "12"], ["--rig", "rig.yaml"]):    # they changed no figure
        with pytest.raises(SystemExit):
            parser.parse_args(["analyze", "x", *gone])


def _bag_with_limb_error_definition(path, text, n=50):
    """A bag whose LimbError is defined by `text` (commands as ours)."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import get_types_from_msg, get_typestore

    store = get_typestore(bagio.BASE_STORE)
    store.register(get_types_from_msg(text, A.ERROR_TYPE))
    store.register(get_types_from_msg((bagio.REPO_MSG / "LimbCommand.msg").read_text(),
                                      A.COMMAND_TYPE))
    T2 = store.types
    Err, Cmd = T2[A.ERROR_TYPE], T2[A.COMMAND_TYPE]
    names = [f for f in Err.__dataclass_fields__ if f != "__msgtype__"]
    s = synthetic_series(n, seed=12, limbs=(1,))[1]
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        ce = w.add_connection("/limb1/error", A.ERROR_TYPE, typestore=store)
        cc = w.add_connection("/limb1/command", A.COMMAND_TYPE, typestore=store)
        for k in range(n):
            hdr = T2["std_msgs/msg/Header"](stamp=T2["builtin_interfaces/msg/Time"](
                sec=0, nanosec=k * PERIOD_NS), frame_id="limb1")
            values = {"header": hdr, "step": k, "limb": 1, "error": float(s.error[k]),
                      "error_rate": 0.5, "reference": 0.1, "reference_rate": 0.0,
                      "position": 0.2, "velocity": 0.0, "extra_gain": 3.0, "note": "v2"}
            err = Err(**{f: values[f] for f in names})
            cmd = Cmd(header=hdr, step=k, limb=1, voltage=float(s.voltage[k]),
                      saturated=bool(s.saturated[k]), controller_type="llfc",
                      controller_epoch=0)
            w.write(ce, k * PERIOD_NS, bytes(store.serialize_cdr(err, A.ERROR_TYPE)))
            w.write(cc, k * PERIOD_NS, bytes(store.serialize_cdr(cmd, A.COMMAND_TYPE)))
    return s


def test_bag_with_another_version_of_the_message_decodes_as_written(tmp_path):
    """A bag embeds its own LimbError definition (an extra field moves every offset): it is
    decoded with that definition, not with ours; one lacking a needed field is refused."""
    own = (bagio.REPO_MSG / "LimbError.msg").read_text()
    newer = own.replace("uint8 limb", "uint8 limb\nfloat64 extra_gain\nstring note")
    series = _bag_with_limb_error_definition(tmp_path / "newer", newer)
    got, info = A.load_bag(tmp_path / "newer", A.TopicNames(limbs=(1,)))
    assert info.warnings == []
    assert got[1].error.tolist() == series.error.tolist()
    older = "\n".join(line for line in own.splitlines()
                      if not line.startswith("float64 error_rate"))
    _bag_with_limb_error_definition(tmp_path / "older", older)
    with pytest.raises(A.AnalysisError, match="has no field.*error_rate"):
        A.load_bag(tmp_path / "older", A.TopicNames(limbs=(1,)))


def test_a_namespaced_bag_is_found_or_chosen_with_namespace(tmp_path, capsys):
    """A rig in /rig1 records /rig1/limb1/error...: analyze finds the namespace itself; a bag
    of two rigs needs --namespace, and each rig's figures are its own."""
    one, two = synthetic_series(300, seed=3), synthetic_series(300, seed=4)
    write_series_bag(tmp_path / "rig1", one, PERIOD, topics=A.TopicNames(namespace="/rig1"))
    with bagio.open_bag(tmp_path / "rig1") as bag:
        assert "/rig1/limb1/error" in bag.topics and "/limb1/error" not in bag.topics
    _assert_report_equals(A.analyze(tmp_path / "rig1").to_json_dict()["bags"][0], one)
    # both rigs in one bag (a recorder in the root namespace given both rigs' topics)
    both = tmp_path / "both"
    with bagio.BagWriter(both, "mcap") as bag:
        for ns, series in (("/rig1", one), ("/rig2", two)):
            add_series(bag, series, PERIOD_NS, A.TopicNames(namespace=ns).in_bag((), both))
    analyze_cli_fails([both, "--out", tmp_path / "o"], capsys, "several rigs", "/rig1, /rig2",
                      "--namespace")
    for ns, series in (("/rig1", one), ("rig2", two)):
        report = A.analyze(both, A.TopicNames(namespace=ns))
        _assert_report_equals(report.to_json_dict()["bags"][0], series)
    assert analyze_cli([both, "--namespace", "/rig2", "--no-plots", "--out", tmp_path / "o"]) == 0
