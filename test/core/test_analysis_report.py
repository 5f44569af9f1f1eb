"""The analysis report as JSON (`report.json`, `maryland analyze --json`): its keys, in order and
recursively, are the stored schema's, and its values are those the report's definition gives on
two fixture bags (figures equal to `limb_report` on the series the simulator applied, the step
bookkeeping counted by hand, the run's status as recorded)."""

import json
import math
from dataclasses import asdict, replace
from pathlib import Path

import numpy as np

from bag_helpers import (
    PERIOD,
    PERIOD_NS,
    add_run_record,
    add_series,
    analyze_cli,
    synthetic_series,
    write_series_bag,
)
from maryland_sim.bags import analysis as A
from maryland_sim.bags import bagio
from maryland_sim.loop.metrics import FIGURES, LimbSeries, limb_report

#: The keys of the fixture's report, recursively, with the JSON type of each leaf.
SCHEMA = Path(__file__).resolve().parent / "data" / "analysis_report_keys.json"
N, SWITCH = 300, 120
LOST = range(50, 60)            # run_a: limb 2's steps lost entirely (no error, no command)
INTRUDED = range(200, 210)      # run_a: limb 1's steps the simulator applied a peer's 10 V at
REASON = f"{N} steps"


def _without(series: LimbSeries, steps) -> LimbSeries:
    keep = ~np.isin(series.step, list(steps))
    return LimbSeries(**{k: (v[keep] if isinstance(v, np.ndarray) else v)
                         for k, v in asdict(series).items()})


def fixture_bags(tmp_path):
    """Two bags and the series each one's figures must come from: run_a (mcap, a controller
    switch, the simulator's record naming a peer on limb 1, limb 2's steps LOST, a completed
    run status) and run_b (sqlite3, the error and command topics only)."""
    a = synthetic_series(N, seed=11, switch_at=SWITCH)
    recorded = {**a, 2: _without(a[2], LOST)}
    applied = {i: [(float(v), f"/limb{i}_controller") for v in a[i].voltage] for i in (1, 2, 3)}
    for k in INTRUDED:
        applied[1][k] = (10.0, "/intruder")
    path_a = tmp_path / "run_a"
    with bagio.BagWriter(path_a, "mcap") as bag:
        add_series(bag, recorded, PERIOD_NS, A.TopicNames().in_bag((), path_a))
        add_run_record(bag, N, PERIOD_NS, applied, REASON)
    voltage = a[1].voltage.copy()
    voltage[list(INTRUDED)] = 10.0
    taken_a = {**recorded, 1: replace(a[1], voltage=voltage)}
    b = synthetic_series(N, seed=12)
    path_b = write_series_bag(tmp_path / "run_b", b, PERIOD, storage="sqlite3")
    return (path_a, taken_a), (path_b, b)


def key_schema(obj):
    """The keys of a JSON value, recursively, in order: a dict as {key: schema}, a list as the
    distinct schemas of its items, a leaf as its JSON type."""
    if isinstance(obj, dict):
        return {k: key_schema(v) for k, v in obj.items()}
    if isinstance(obj, list):
        out: list = []
        for v in obj:
            if (s := key_schema(v)) not in out:
                out.append(s)
        return out
    return "null" if obj is None else type(obj).__name__


def in_order(schema):
    """A schema with each dict as its [key, schema] pairs, so that comparing two compares the
    order of the keys too."""
    if isinstance(schema, dict):
        return [[k, in_order(v)] for k, v in schema.items()]
    if isinstance(schema, list):
        return [in_order(v) for v in schema]
    return schema


def _figures(fig) -> dict:
    return {k: (None if isinstance(v, float) and not math.isfinite(v) else v)
            for k, v in asdict(fig).items()}


def _fixture_json(tmp_path):
    (path_a, a), (path_b, b) = fixture_bags(tmp_path)
    return json.loads(A.report_json(A.analyze([path_a, path_b]))), (path_a, a), (path_b, b)


def test_the_report_json_has_the_stored_keys_in_order(tmp_path):
    report, _, _ = _fixture_json(tmp_path)
    assert in_order(key_schema(report)) == in_order(json.loads(SCHEMA.read_text()))


def _steps(errors, commands, missing_ranges=()) -> dict:
    missing = sum(b - a + 1 for a, b in missing_ranges)
    return {"errors": errors, "commands": commands, "steps": errors, "first_step": 0,
            "last_step": N - 1, "missing": missing, "missing_ranges": list(missing_ranges),
            "duplicate_errors": 0, "duplicate_commands": 0, "conflicting_errors": 0,
            "conflicting_commands": 0, "errors_without_command": 0,
            "commands_without_error": 0, "stamp_mismatches": 0}


def test_the_report_json_values(tmp_path):
    report, (path_a, a), (path_b, b) = _fixture_json(tmp_path)
    assert report["tool"] == "maryland analyze" and report["figures"] == FIGURES
    bag_a, bag_b = report["bags"]
    lost = len(LOST)
    for entry, path, storage in ((bag_a, path_a, "mcap"), (bag_b, path_b, "sqlite3")):
        with bagio.open_bag(path) as bag:
            files = [str(f) for f in bag.files]
        assert (entry["path"], entry["name"], entry["storage"], entry["files"]) == \
            (str(path), path.name, storage, files)
        assert (entry["recovered"], entry["notes"], entry["period"], entry["period_source"]) == \
            (False, [], PERIOD, "stamps")
    def topics(count_of_limb_2: int) -> dict:
        return {f"/limb{i}/{w}": {"type": A.ERROR_TYPE if w == "error" else A.COMMAND_TYPE,
                                  "count": count_of_limb_2 if i == 2 else N}
                for i in (1, 2, 3) for w in ("error", "command")}

    assert bag_b["topics"] == topics(N) and bag_b["message_count"] == 6 * N
    assert bag_a["topics"] == dict(sorted({
        **topics(N - lost), "/run/applied_commands": {"type": A.APPLIED_TYPE, "count": N},
        "/run/status": {"type": A.STATUS_TYPE, "count": 1}}.items()))
    assert bag_a["message_count"] == 6 * N - 2 * lost + N + 1
    assert bag_a["status"] == {"state": "completed", "step": N, "limb": 0, "reason": REASON,
                               "t": N * PERIOD}
    assert bag_b["status"] is None
    assert bag_b["warnings"] == []
    starts = ["limb 2: 10 missing step(s) (no error and no command): 50-59",
              "limb 1: at 10 step(s) the recorded command is not the voltage",
              "limb 1: the simulator applied the commands of /intruder at 10 step(s)"]
    assert len(bag_a["warnings"]) == len(starts)
    assert all(w.startswith(start) for w, start in zip(bag_a["warnings"], starts))

    for entry, series in ((bag_a, a), (bag_b, b)):
        assert list(entry["limbs"]) == ["1", "2", "3"]
        for i, s in series.items():
            limb, ref = entry["limbs"][str(i)], limb_report(s, PERIOD, math.inf)
            assert limb["total"] == _figures(ref["total"])
            segments = [{"controller": seg.controller, "epoch": seg.epoch,
                         "start_step": int(s.step[seg.start]),
                         "stop_step": int(s.step[seg.stop - 1]) + 1,
                         "t_start": float(s.t[seg.start]), "t_end": float(s.t[seg.stop - 1]),
                         "figures": _figures(fig)} for seg, fig in ref["segments"]]
            assert [{k: v for k, v in g.items() if k != "applied_from"}
                    for g in limb["segments"]] == segments
    assert [[g["controller"], g["start_step"], g["stop_step"], g["applied_from"]]
            for i in ("1", "2") for g in bag_a["limbs"][i]["segments"]] == [
        ["pid", 0, SWITCH, {"/limb1_controller": SWITCH}],
        ["llfc", SWITCH, N, {"/intruder": 10, "/limb1_controller": N - SWITCH - 10}],
        ["pid", 0, SWITCH, {"/limb2_controller": SWITCH - lost}],
        ["llfc", SWITCH, N, {"/limb2_controller": N - SWITCH}]]
    assert all("applied_from" not in g for limb in bag_b["limbs"].values()
               for g in limb["segments"])
    assert bag_a["limbs"]["2"]["steps"] == _steps(N - lost, N - lost, [[LOST[0], LOST[-1]]])
    for entry, i in ((bag_a, "1"), (bag_a, "3"), (bag_b, "1"), (bag_b, "2"), (bag_b, "3")):
        assert entry["limbs"][i]["steps"] == _steps(N, N)

    assert report["comparison"] == {
        "columns": ["run_a", "run_b"],
        "rows": [{"limb": i, "figure": fig, "unit": unit,
                  "values": [x["limbs"][str(i)]["total"][fig] for x in (bag_a, bag_b)]}
                 for i in (1, 2, 3) for fig, unit in FIGURES.items()]}


def test_json_on_stdout_is_report_json(tmp_path, capsys):
    (path_a, _), (path_b, _) = fixture_bags(tmp_path)
    out = tmp_path / "out"
    assert analyze_cli([path_a, path_b, "--out", out, "--no-plots", "--json"]) == 0
    printed = capsys.readouterr().out
    assert printed == (out / "report.json").read_text()
    assert in_order(key_schema(json.loads(printed))) == in_order(json.loads(SCHEMA.read_text()))
