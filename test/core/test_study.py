"""`maryland study --quick` end to end on both profiles (lab the main one, ideal beside it): a real
search (pymoo NSGA-II on the batched runner), real measures, resumable tasks; the chosen gains
reproduce through `maryland simulate` on their profile."""

import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from maryland_sim.base.config import ConfigError
from maryland_sim.cli.main import main
from maryland_sim.studies.study import load_study, measures

ROOT = Path(__file__).resolve().parents[2]


def _numbers(study: dict):
    """The study's numbers without the wall times (which no two runs share)."""
    if isinstance(study, dict):
        return {k: _numbers(v) for k, v in study.items() if not k.startswith("wall_time")}
    if isinstance(study, list):
        return [_numbers(v) for v in study]
    return study


def _study(out: Path, *extra) -> dict:
    """The summary study.json with each profile's study.json under "studies"."""
    assert main(["study", "--quick", "--out", str(out), "--no-plots", *extra]) == 0
    summary = json.loads((out / "study.json").read_text())
    summary["studies"] = {name: json.loads((out / path).read_text())
                          for name, path in summary["reports"].items()}
    return summary


@pytest.fixture(scope="module")
def whole(tmp_path_factory):
    out = tmp_path_factory.mktemp("whole")
    return out, _study(out)


def test_quick_study_measures_real_fronts(whole):
    out, summary = whole
    assert summary["profiles"] == ["lab", "ideal"] and summary["main"] == "lab"
    assert summary["seeds"] == {"lab": [1, 2], "ideal": [1]}
    study = summary["studies"]["lab"]
    assert study["profile"] == "lab"
    assert study["seeds"] == [1, 2] and study["duration"] == 2.0
    for c in ("pid", "fopid", "fofp_fopid", "llfc"):
        hv = study["fronts"][c]["hypervolume"]["per_seed"]
        assert len(hv) == 2 and all(math.isfinite(v) and v >= 0.0 for v in hv)
        for s in study["fronts"][c]["searches"]:
            assert s["evaluations"] == 8 * 3 and s["error"] is None
    # the searches beat the paper's PID, the unit of the space, so their fronts have volume
    for c in ("pid", "fopid", "llfc"):
        assert study["fronts"][c]["hypervolume"]["median"] > 0.0
    assert len(study["rank_tests"]) == 6 and study["rank_family"]["size"] == 6
    assert all(0.0 < t["p_value"] <= t["p_holm"] <= 1.0 for t in study["rank_tests"])
    assert all(0.0 <= t["A12"] <= 1.0 for t in study["rank_tests"])
    # the SSE objective leaves out the quick preset's 0.5 s window; the floor is n q^2 / 12
    assert study["settling"] == {"window_s": 0.5, "steps": 500, "applies_to": "sse_rad2_limb1"}
    assert study["hv_floor"]["steps"] == 1500
    q = 2 * math.pi / (2000 * 20.0)       # the lab profile's encoder behind N = 20
    assert study["hv_floor"]["sse"] == pytest.approx(1500 * q ** 2 / 12, rel=1e-12)
    for c, fr in study["fronts"].items():
        conv = fr["convergence"]
        assert [len(h) for h in conv["per_seed"]] == [3, 3] and len(conv["median"]) == 3
        # the last generation's front is the search's front: the same hypervolume
        assert [h[-1] for h in conv["per_seed"]] == pytest.approx(fr["hypervolume"]["per_seed"])
    for p in study["paper"].values():
        assert p["sse_rad2_after"] < p["sse_rad2"]
        assert p["objectives"]["sse_rad2_limb1"] == p["sse_rad2_after"]
    runs = [r["run"] for r in study["held_out_runs"]]
    assert runs == ["fast_moves", "sinusoid", "waypoints", "payload"]
    assert len(study["held_out"]) == 4 * 12
    for r in study["held_out"]:
        if r["stable"]:
            assert 0.0 <= r["sse_rad2_after"] <= r["sse_rad2"]
    for c, chs in study["choices"].items():
        assert set(chs) == {"equal_effort", "log_knee"}
        if chs["equal_effort"]["within_budget"]:
            assert chs["equal_effort"]["objectives"]["effort_above_hold_limb1"] <= \
                study["effort_budget"]
    mc = study["monte_carlo"]
    assert len(mc) == 12 and all(m["draws"] == 6 for m in mc.values())
    for m in mc.values():
        if m["sse_median"] is not None:
            lo, hi = m["sse_median_ci95"]
            assert lo <= m["sse_median"] <= hi and m["sse_p95_ci95"][0] <= m["sse_p95"]
    delays = {r["delay"] for r in study["monte_carlo_records"]}
    assert delays <= {0, 1, 2} and len(delays) > 1
    assert {r["amplitude"] for r in study["sweep"]} == {0.0, 1.0}
    assert [m["label"] for m in study["margins"]] == list(mc)
    assert all(m["delay"] == 1 and m["closed_loop_stable"] in (True, False)
               for m in study["margins"])
    ideal = summary["studies"]["ideal"]
    assert ideal["seeds"] == [1] and ideal["rank_tests"] == []
    assert all(m["delay"] == 0 for m in ideal["margins"])
    assert ideal["hv_floor"]["resolution_rad"] == study["hv_floor"]["resolution_rad"]
    for c in ("pid", "fopid", "fofp_fopid", "llfc"):
        assert set(summary["ranks"][c]) == {"lab", "ideal"}
        assert summary["ranks"][c]["lab"]["hv_median"] == study["fronts"][c]["hypervolume"][
            "median"]
    for name in ("study.md", "ranks.csv", "lab/study.md", "ideal/study.md", "lab/margins.csv"):
        assert (out / name).is_file(), name
    for name in ("study.md", "fronts.csv", "hypervolume.csv", "sweep.csv", "monte_carlo.csv",
                 "choices.csv", "held_out.csv", "gains/equal_effort.yaml", "gains/log_knee.yaml"):
        assert (out / "lab" / name).is_file(), name


def test_one_profile_alone_finds_the_fronts_it_finds_beside_the_main_one(whole, tmp_path):
    """`--profile ideal` studies that profile alone, on every seed; its seed-1 searches are the
    ones the two-profile study ran beside lab (the same tasks, the same floor)."""
    alone = _study(tmp_path / "alone", "--profile", "ideal")
    assert alone["profiles"] == ["ideal"] and alone["seeds"] == {"ideal": [1, 2]}
    one, beside = alone["studies"]["ideal"], whole[1]["studies"]["ideal"]
    assert one["hv_floor"] == beside["hv_floor"]
    for c in ("pid", "fopid", "fofp_fopid", "llfc"):
        assert one["fronts"][c]["seed_fronts"][0] == beside["fronts"][c]["seed_fronts"][0]
        assert one["fronts"][c]["hypervolume"]["per_seed"][0] == \
            beside["fronts"][c]["hypervolume"]["per_seed"][0]


def test_same_seeds_give_the_same_numbers(whole, tmp_path):
    _, study = whole
    assert _numbers(_study(tmp_path / "again")) == _numbers(study)


def test_a_killed_study_resumes_to_the_numbers_of_a_whole_one(whole, tmp_path):
    """SIGKILL once some tasks are on disk; the rerun redoes none of them and equals the whole."""
    out = tmp_path / "killed"
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.Popen([sys.executable, "-m", "maryland_sim.cli.main", "study", "--quick",
                             "--out", str(out), "--no-plots"], cwd=ROOT, env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 60
    try:
        while time.monotonic() < deadline and len(list((out / "tasks").glob("*.json"))) < 3:
            time.sleep(0.05)
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait()
    kept = sorted(p.name for p in (out / "tasks").glob("*.json"))
    assert len(kept) >= 3 and not (out / "study.json").exists()
    mtimes = {p: (out / "tasks" / p).stat().st_mtime_ns for p in kept}
    resumed = _study(out)
    assert {p: (out / "tasks" / p).stat().st_mtime_ns for p in kept} == mtimes
    assert not list((out / "tasks").glob(".*.tmp"))
    assert _numbers(resumed) == _numbers(whole[1])


def test_chosen_gains_reproduce_their_objectives_through_maryland_simulate(whole, tmp_path):
    """The whole-run figures, and the SSE after the 0.5 s window as the 2 s run's SSE less the
    first 0.5 s run's (the window's definition)."""
    out, summary = whole
    study = summary["studies"]["lab"]

    def limb1(choice, c, duration):
        sim = tmp_path / f"{choice}-{c}-{duration}"
        assert main(["simulate", "--profile", "lab", "--controller", c, "--gains",
                     str(out / "lab" / "gains" / f"{choice}.yaml"), "--duration", duration,
                     "--out", str(sim)]) == 0
        return json.loads((sim / "simulate.json").read_text())["limbs"]["1"]

    for choice in ("equal_effort", "log_knee"):
        for c in ("pid", "llfc"):
            whole_run, head = limb1(choice, c, "2.0"), limb1(choice, c, "0.5")
            ch = study["choices"][c][choice]
            want = ch["objectives"]
            assert whole_run["sse_rad2"] == pytest.approx(ch["nominal"]["sse_rad2"], rel=1e-12)
            assert whole_run["sse_rad2"] - head["sse_rad2"] == pytest.approx(
                want["sse_rad2_limb1"], rel=1e-9)
            assert ch["nominal"]["sse_rad2_after"] == pytest.approx(want["sse_rad2_limb1"],
                                                                    rel=1e-12)
            assert whole_run["effort_above_hold"] == pytest.approx(
                want["effort_above_hold_limb1"], rel=1e-12)


def test_measures_closed_forms():
    # one point (0, 0.5) in the HV space against the reference (1, 1): area 1 x 0.5
    F = np.array([[1.0, 0.5]])
    assert measures.hypervolume(F, (1.0, 1.0), (10.0, 1.0)) == pytest.approx(0.5)
    assert measures.hypervolume(np.array([[100.0, 0.5]]), (1.0, 1.0), (10.0, 1.0)) == 0.0
    F = np.array([[1.0, 9.0], [2.0, 5.0], [8.0, 1.0]])
    assert measures.choose_at_budget(F, 6.0) == (1, True)
    assert measures.choose_at_budget(F, 0.5) == (2, False)
    X = np.array([[0.0, 0.5], [0.995, 0.5]])
    hits = measures.bound_hits(("a", "b"), X[1], np.zeros(2), np.ones(2), X,
                               np.array([True, False]))
    assert [(h["gain"], h["side"]) for h in hits] == [("a", "upper")]
    assert hits[0]["unstable_share_near"] == 1.0 and hits[0]["stability_limits"]
    # a gain searched in log10 on [1e-3, 1e5] is measured there: 500 is far from both bounds
    # (linearly it would be within 1 % of the lower one), 9.9e4 is within 1 % of the upper
    lo, hi, log = np.array([1e-3]), np.array([1e5]), np.array([True])
    A = np.array([[500.0], [9.9e4]])
    assert measures.bound_hits(("g",), A[0], lo, hi, A, np.ones(2, bool), log=log) == []
    assert [h["side"] for h in measures.bound_hits(("g",), A[1], lo, hi, A, np.ones(2, bool),
                                                   log=log)] == ["upper"]


def test_bad_study_settings_are_named(tmp_path):
    bad = tmp_path / "study.yaml"
    bad.write_text("study:\n  seeds: [1, 1]\n")
    with pytest.raises(ConfigError, match="seeds: expected a non-empty list of distinct"):
        load_study(bad)
    bad.write_text("study:\n  objectives: ['effort:1', 'sse_rad2:1']\n")
    with pytest.raises(ConfigError, match="an SSE first and an effort"):
        load_study(bad)
    bad.write_text("study:\n  controllers: ['pid', 'lqr']\n")
    with pytest.raises(ConfigError, match="'lqr' is not a controller"):
        load_study(bad)


def _free_port() -> int:
    import socket
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_a_study_on_a_dask_cluster_gives_the_local_numbers(whole, tmp_path):
    """A real `dask scheduler` and `dask worker` over TCP on 127.0.0.1 run the tasks."""
    port = _free_port()
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    dask = str(Path(sys.executable).with_name("dask"))
    procs = [subprocess.Popen([dask, "scheduler", "--host", "127.0.0.1", "--port", str(port),
                               "--no-dashboard"], env=env, cwd=tmp_path,
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]
    try:
        procs.append(subprocess.Popen([dask, "worker", f"tcp://127.0.0.1:{port}", "--nworkers",
                                       "1", "--nthreads", "2", "--no-dashboard", "--host",
                                       "127.0.0.1"], env=env, cwd=tmp_path,
                                      stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        from distributed import Client
        with Client(f"tcp://127.0.0.1:{port}", timeout="30s") as client:
            client.wait_for_workers(1, timeout=30)
        study = _study(tmp_path / "dask", "--dask", f"tcp://127.0.0.1:{port}")
    finally:
        for p in reversed(procs):
            p.terminate()
            try:
                p.wait(timeout=10)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
    assert _numbers(study) == _numbers(whole[1])


def test_a_damaged_store_is_recomputed_to_the_whole_numbers_and_runs_no_pickle(
        whole, tmp_path, capsys):
    """A copy of a finished study's tasks: one search result tampered with, one replaced by a
    crafted pickle, one cut short, a crafted pickle beside them. The rerun warns once per file,
    computes those three again, loads no pickle and gives the numbers of the whole study."""
    import pickle
    import shutil

    out = tmp_path / "damaged"
    shutil.copytree(whole[0] / "tasks", out / "tasks")
    marker = tmp_path / "payload-ran"

    class Payload:
        def __reduce__(self):
            return (open, (str(marker), "w"))

    evil = pickle.dumps(Payload())
    searches = sorted((out / "tasks").glob("search-*.json"))
    tampered, replaced, cut = searches[:3]
    doc = json.loads(tampered.read_text())
    doc["value"]["F"]["$array"]["data"][0] *= 0.5          # a better front, digest unchanged
    tampered.write_text(json.dumps(doc))
    replaced.write_bytes(evil)
    cut.write_bytes(cut.read_bytes()[:1000])
    (out / "tasks" / "beside.pkl").write_bytes(evil)
    capsys.readouterr()
    study = _study(out)
    err = capsys.readouterr().err.splitlines()
    assert not marker.exists()
    assert len(err) == 4, err
    assert err[0].startswith(f"warning: {out / 'tasks'}: 1 file(s) that are not task results")
    for path, why in ((tampered, "its content does not match its digest"),
                      (replaced, "not a task result (not UTF-8 text"),
                      (cut, "not a task result (not JSON")):
        assert any(line.startswith(f"warning: {path}: {why}") for line in err), (path, err)
    assert _numbers(study) == _numbers(whole[1])


def test_a_crafted_pickle_in_a_fresh_store_is_never_loaded(whole, tmp_path, capsys):
    import pickle

    out = tmp_path / "fresh"
    marker = tmp_path / "payload-ran"

    class Payload:
        def __reduce__(self):
            return (open, (str(marker), "w"))

    (out / "tasks").mkdir(parents=True)
    (out / "tasks" / "search-pid-seed-1-0123456789abcdef.pkl").write_bytes(
        pickle.dumps(Payload()))
    study = _study(out)
    assert not marker.exists()
    assert "are ignored, never opened: search-pid-seed-1" in capsys.readouterr().err
    assert _numbers(study) == _numbers(whole[1])
