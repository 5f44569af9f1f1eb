"""NSGA-II tuning (issues 6 and 9): seeded, small budgets, short runs."""

import csv
import dataclasses
import json
import math

import numpy as np
import pytest
import yaml

from maryland_control.gains import ControllersConfig, LLFCGains
from maryland_sim.base.config import ConfigError, load_controllers, load_rig, load_run
from maryland_sim.studies.tuning import (
    CONTROLLERS,
    EvalSpec,
    Objective,
    TuningError,
    build_tuning,
    choose_point,
    decision_space,
    evaluate,
    evaluate_chunk,
    fair_comparison,
    load_tuning,
    open_workers,
    pareto_mask,
    tune,
    write_outputs,
)

SEED = 7


@pytest.fixture(scope="module")
def inputs():
    rig = load_rig()
    run = dataclasses.replace(load_run(), duration=1.0)
    return rig, run, load_controllers()


@pytest.fixture(scope="module")
def settings():
    return load_tuning().replace(population=8, generations=3, seed=SEED)


@pytest.fixture(scope="module")
def tuned(inputs, settings):
    rig, run, base = inputs
    lines = []
    r = tune(rig, run, base, "llfc", settings, printer=lines.append)
    return r, lines


def test_short_run_gives_front_and_files(tuned, tmp_path):
    r, lines = tuned
    assert len(r.F) >= 1 and r.X.shape == (len(r.F), 3)
    assert np.all(np.isfinite(r.F)) and np.all(pareto_mask(r.F))
    assert r.evaluations == 24 and r.generations == 3
    # bounds respected
    assert np.all(r.X >= r.lower) and np.all(r.X <= r.upper)
    # one progress line per generation, naming evaluations, unstable and time left
    gen_lines = [s for s in lines if s.startswith("gen ")]
    assert len(gen_lines) == 3
    assert all("evals" in s and "unstable" in s and "left" in s and "sse_rad2_limb1=" in s
               for s in gen_lines)

    paths = write_outputs(r, tmp_path)
    assert {"csv", "json", "gains", "png"} <= set(paths)
    assert paths["png"].stat().st_size > 1000
    rows = list(csv.DictReader(paths["csv"].open()))
    assert len(rows) == len(r.F)
    assert [k for k in rows[0]][2:] == ["k1", "k2", "ku", "sse_rad2_limb1", "effort_limb1"]
    assert sum(row["chosen"] == "True" for row in rows) == 1
    doc = json.loads(paths["json"].read_text())
    assert doc["controller"] == "llfc" and len(doc["front"]) == len(r.F)
    assert doc["chosen"]["index"] == r.chosen
    assert doc["search"]["evaluations"] == 24 and doc["search"]["seed"] == SEED


def test_gains_file_loads_as_it_is(tuned, tmp_path):
    r, _ = tuned
    path = write_outputs(r, tmp_path, plot=False)["gains"]
    doc = yaml.safe_load(path.read_text())
    section = doc["/**"]["ros__parameters"]["llfc"]
    assert set(section) == {"k1", "k2", "ku"}
    assert all(type(v) is float for v in section.values())
    cfg = load_controllers(overlays=[path])
    assert cfg.llfc == r.gains
    assert cfg.llfc == LLFCGains(**r.chosen_gains)
    assert cfg.pid == ControllersConfig().pid   # only the tuned section changes


def test_objectives_equal_runner_figures(tuned, inputs):
    from maryland_sim.loop.runner import Case, Runner

    r, _ = tuned
    rig, run, base = inputs
    res = Runner(rig, run, base).simulate([Case(("llfc",) * 3, r.config)], record=False)[0]
    assert res.stable
    assert r.F[r.chosen, 0] == res.totals[1].sse_rad2
    assert r.F[r.chosen, 1] == res.totals[1].effort
    rec = Runner(rig, run, base).run_one(("llfc",) * 3, gains=r.config)
    assert rec.totals[1].sse_rad2 == pytest.approx(r.F[r.chosen, 0], rel=1e-9)
    assert rec.totals[1].effort == pytest.approx(r.F[r.chosen, 1], rel=1e-9)


def test_same_seed_same_front_in_process(tuned, inputs, settings):
    r, _ = tuned
    again = tune(*inputs, "llfc", settings, printer=None)
    assert np.array_equal(again.X, r.X) and np.array_equal(again.F, r.F)
    assert again.chosen == r.chosen
    other = tune(*inputs, "llfc", settings.replace(seed=SEED + 1), printer=None)
    assert not np.array_equal(other.archive_X, r.archive_X)


def test_same_front_with_two_worker_processes(tuned, inputs, settings):
    r, _ = tuned
    w = tune(*inputs, "llfc", settings, workers=2, printer=None)
    assert "2 local worker processes" in w.backend
    assert np.array_equal(w.X, r.X) and np.array_equal(w.F, r.F)
    assert np.array_equal(w.archive_F, r.archive_F)


def test_same_front_on_a_dask_cluster(tuned, inputs, settings):
    distributed = pytest.importorskip("distributed", reason="dask.distributed is not installed")
    r, _ = tuned
    with distributed.LocalCluster(n_workers=2, processes=True, threads_per_worker=1,
                                  host="127.0.0.1", dashboard_address=None) as cluster:
        d = tune(*inputs, "llfc", settings, dask=cluster.scheduler_address, printer=None)
    assert "dask cluster" in d.backend and "2 batches per generation" in d.backend
    assert np.array_equal(d.X, r.X) and np.array_equal(d.F, r.F)
    assert np.array_equal(d.archive_F, r.archive_F)


def test_a_bug_stops_the_search_at_once(inputs, settings):
    """A TypeError inside the runner is a bug, not an unstable candidate: it propagates from the
    first generation, in this process and from a worker process alike."""
    rig, run, _ = inputs
    broken = dataclasses.replace(ControllersConfig(), options="not a ControllerOptions")
    spec = EvalSpec(rig, run, broken, "llfc", ("k1", "k2", "ku"), settings.objectives)
    with pytest.raises(TypeError, match="options must be a ControllerOptions"):
        evaluate_chunk(spec, np.array([[0.654, 0.075, 2.546]]))
    for workers in (1, 2):
        with pytest.raises(TypeError, match="options must be a ControllerOptions"):
            tune(rig, run, broken, "llfc", settings.replace(generations=50), workers=workers,
                 printer=None)


def test_gains_outside_their_validity_range_raise(inputs, settings):
    rig, run, base = inputs
    spec = EvalSpec(rig, run, base, "llfc", ("k1", "k2", "ku"), settings.objectives)
    with pytest.raises(ConfigError, match=r"llfc\.ku: -1\.0 is outside the allowed range"):
        evaluate_chunk(spec, np.array([[0.5, 0.5, 2.0], [0.5, 0.5, -1.0]]))
    with pytest.raises(ConfigError, match=r"llfc\.k2: expected a float in \[0\.0, 1000000\.0\]"):
        evaluate_chunk(spec, np.array([[0.5, np.nan, 2.0]]))


def test_chunked_evaluation_equals_one_batch(inputs, settings):
    rig, run, base = inputs
    spec = EvalSpec(rig, run, base, "llfc", ("k1", "k2", "ku"), settings.objectives)
    X = np.random.default_rng(1).random((5, 3)) * [1.0, 1.0, 5.0]
    one = evaluate(spec, X)
    with open_workers(1) as w:
        three = evaluate(spec, X, w.executor, chunks=3)
    assert np.array_equal(one.F, three.F) and np.array_equal(one.stable, three.stable)
    assert one.failures == three.failures


def test_bad_workers_or_dask_address_is_a_clear_error():
    with pytest.raises(ConfigError, match="--workers: expected a positive number"):
        open_workers(0)
    with pytest.raises(ConfigError, match="threads: expected a non-negative number"):
        open_workers(1, threads=-1)
    with open_workers(1, threads=1) as w:
        assert w.threads == 1 and w.slots == 1 and "1 thread(s)" in w.description
    pytest.importorskip("distributed", reason="dask.distributed is not installed")
    with pytest.raises(ConfigError, match="--dask nowhere: cannot connect to the dask scheduler"):
        open_workers(dask="nowhere")


def test_unstable_candidates_are_penalised_and_counted(inputs, settings):
    rig, _, base = inputs
    run = dataclasses.replace(load_run(), duration=2.0)
    # Ku near zero cannot hold the platform up against gravity: those runs leave the error bound
    s = build_tuning({"bounds": {"llfc": {"k1": [0.0, 1.0], "k2": [0.0, 1.0],
                                          "ku": [0.0, 5.0]}}}).replace(population=8,
                                                                       generations=2, seed=3)
    spec = EvalSpec(rig, run, base, "llfc", ("k1", "k2", "ku"), s.objectives)
    X = np.array([[0.654, 0.075, 2.546], [0.5, 0.5, 0.0], [0.0, 0.0, 0.0]])
    F, stable, frac, failures = evaluate_chunk(spec, X)
    B = spec.penalty_bounds()
    assert stable.tolist() == [True, False, False]
    assert np.all(np.isfinite(F))
    assert np.all(F[0] <= B) and np.all(F[1:] >= 2 * B)
    assert np.allclose(F[1:], B * (3.0 - frac[1:, None]))
    assert failures[0] is None and "limb" in failures[1]

    # a search whose bounds include such gains counts them and keeps them off the front
    s2 = build_tuning({"bounds": {"llfc": {"k1": [0.0, 1.0], "k2": [0.0, 1.0],
                                           "ku": [0.0, 0.6]}}}).replace(population=8,
                                                                        generations=2, seed=3)
    r = tune(rig, run, base, "llfc", s2, printer=None)
    assert r.unstable > 0
    assert r.unstable == int(np.count_nonzero(~r.archive_stable))
    assert np.all(np.isfinite(r.archive_F))
    assert np.all(r.archive_F[~r.archive_stable] >= 2 * B)
    assert np.all(r.F <= B)


def test_no_stable_candidate_is_a_clear_error(inputs):
    rig, _, base = inputs
    run = dataclasses.replace(load_run(), duration=2.0)
    s = build_tuning({"bounds": {"llfc": {"ku": [0.0, 0.001]}}}).replace(population=4,
                                                                        generations=1)
    with pytest.raises(TuningError, match="no stable llfc candidate"):
        tune(rig, run, base, "llfc", s, printer=None)


def test_choose_point_nearest_normalised_ideal():
    F = np.array([[0.0, 100.0], [1.0, 10.0], [3.0, 2.0], [10.0, 0.0]])
    # normalised: (0,1), (0.1,0.1), (0.3,0.02), (1,0) -> (0.1, 0.1) is nearest the origin
    assert choose_point(F) == 1
    assert choose_point(np.array([[1.0, 5.0]])) == 0
    assert pareto_mask(np.array([[1.0, 1.0], [2.0, 2.0], [0.5, 3.0]])).tolist() == [True, False,
                                                                                      True]


def test_pareto_mask_is_the_non_dominated_set():
    """Row i is kept iff no row is <= it everywhere and < it somewhere; ties and repeats stay."""
    rng = np.random.default_rng(4)
    F = rng.integers(0, 6, size=(60, 3)).astype(float)   # coarse values: many ties and repeats
    F[7] = F[3]
    expected = [not np.any(np.all(F <= f, axis=1) & np.any(F < f, axis=1)) for f in F]
    assert pareto_mask(F).tolist() == expected
    assert pareto_mask(np.array([[1.0, 2.0], [1.0, 2.0]])).tolist() == [True, True]
    assert pareto_mask(np.empty((0, 2))).tolist() == []


def test_objective_parsing_and_bounds():
    assert Objective.parse("sse_rad2:1") == Objective("sse_rad2", 1)
    assert Objective.parse("effort") == Objective("effort", 1)
    assert Objective.parse("iae:all").limb == 0
    run = load_run()
    b = Objective("sse_rad2", 1).stable_bound(run, 24.0)
    assert b == pytest.approx(run.steps * math.radians(run.error_bound_deg) ** 2)
    for bad, what in (("sse:1", "unknown figure 'sse'"), ("effort:4", "limb '4'"),
                      ("steps:1", "unknown figure 'steps'"), ("effort:1:2", "FIGURE:LIMB")):
        with pytest.raises(ConfigError, match=what):
            Objective.parse(bad)


def test_every_controller_has_default_bounds():
    s = load_tuning()
    for c in CONTROLLERS:
        names, lo, hi = decision_space(s, c)
        assert np.all(lo < hi)
        gains = getattr(ControllersConfig(), c)
        # the paper's gains lie inside the default bounds
        for n, low, high in zip(names, lo, hi):
            assert low <= getattr(gains, n) <= high, (c, n)
    assert decision_space(s, "llfc")[0] == ("k1", "k2", "ku")
    assert decision_space(s, "fofp_fopid")[0] == ("k1", "k2", "sigma", "ku", "lam", "mu", "kp",
                                                  "ki", "kd")


@pytest.mark.parametrize("doc, message", [
    ({"bounds": {"llfc": {"k3": [0.0, 1.0]}}}, r"tuning\.bounds\.llfc\.k3: unknown gain"),
    ({"bounds": {"llfc": {"ku": [5.0, 1.0]}}}, r"tuning\.bounds\.llfc\.ku: lower bound 5\.0"),
    ({"bounds": {"lqr": {"k": [0.0, 1.0]}}}, r"tuning\.bounds\.lqr: unknown controller"),
    ({"bounds": {"llfc": {"ku": [0, 5]}}}, r"tuning\.bounds\.llfc\.ku: expected \[lower, upper\]"),
    ({"bounds": {"fopid": {"lam": [0.0, 1.0]}}},
     r"tuning\.bounds\.fopid\.lam: .* leaves the range"),
    ({"log_scale": {"llfc": ["k1"]}, "bounds": {"llfc": {"k1": [0.0, 1.0]}}},
     r"tuning\.log_scale\.llfc: k1 on a log scale needs a lower bound above 0"),
    ({"log_scale": {"llfc": ["k9"]}, "bounds": {"llfc": {"k1": [0.1, 1.0]}}},
     r"tuning\.log_scale\.llfc: k9 is not a decision variable of llfc; expected one of k1"),
    ({"log_scale": {"llfc": "k1"}, "bounds": {"llfc": {"k1": [0.1, 1.0]}}},
     r"tuning\.log_scale\.llfc: expected a list of gain names"),
    ({"objectives": ["sse_rad2:1", "sse_rad2:1"]}, r"tuning\.objectives: objective .* twice"),
    ({"populaton": 10}, r"tuning\.populaton: unknown key"),
    ({"population": 1}, r"tuning\.population"),
    ([1, 2], r"tuning: expected a mapping of tuning settings, got \[1, 2\]"),
])
def test_bad_tuning_input_names_the_key(doc, message):
    with pytest.raises(ConfigError, match=message):
        build_tuning(doc)


@pytest.mark.parametrize("text, words", [
    ("", "an empty file (nothing but blanks or comments)"),
    ("# tuning\n# nothing set\n", "an empty file (nothing but blanks or comments)"),
    ("/**: {}\n", "/**: an empty section"),
    ("/**:\n  ros__parameters:\n    tuning:\n      population: 10\n      algorithm:\n",
     "tuning.algorithm: no value"),
    ("tuning: {}\n", "tuning: an empty section"),
    ("tuning:\n", "tuning: no value"),
    ("tuning:\n  population: 10\n  algorithm:\n", "tuning.algorithm: no value"),
    ("tuning:\n  population: 10\n  algorithm: {}\n", "tuning.algorithm: an empty section"),
])
def test_a_tuning_file_that_says_nothing_is_refused(tmp_path, text, words):
    """An empty, comment-only or cut tuning file, or an empty section, is one line naming the
    file, never a search on the defaults."""
    path = tmp_path / "tuning.yaml"
    path.write_text(text)
    with pytest.raises(ConfigError) as info:
        load_tuning(path)
    message = str(info.value)
    assert message.startswith(f"{path}: ") and words in message and "\n" not in message, message


def test_bad_input_on_the_command_line(tmp_path, capsys):
    from maryland_sim.cli.main import main

    with pytest.raises(SystemExit) as exc:
        main(["tune", "--controller", "lqr"])
    assert exc.value.code == 2
    assert "lqr" in capsys.readouterr().err
    bad = tmp_path / "tuning.yaml"
    bad.write_text("tuning:\n  bounds:\n    llfc:\n      ku: [3.0, 1.0]\n")
    assert main(["tune", "--tuning", str(bad), "--duration", "0.5"]) == 2
    err = capsys.readouterr().err
    assert "tuning.bounds.llfc.ku" in err and str(bad) in err
    assert main(["tune", "--objective", "foo:1", "--duration", "0.5"]) == 2
    assert "foo" in capsys.readouterr().err
    with pytest.raises(ConfigError, match="unknown controller 'lqr'"):
        decision_space(load_tuning(), "lqr")


def test_cli_tunes_with_one_command(tmp_path, capsys):
    from maryland_sim.cli.main import main

    out = tmp_path / "llfc"
    code = main(["tune", "--controller", "llfc", "--duration", "1.0", "--population", "6",
                 "--generations", "2", "--seed", "5", "--out", str(out)])
    text = capsys.readouterr().out
    assert code == 0
    assert text.count("\ngen ") + text.startswith("gen ") == 2
    for name in ("front.csv", "front.json", "front.png", "gains.yaml"):
        assert (out / name).is_file(), name
    assert "--params-file" in text and str(out / "gains.yaml") in text
    assert load_controllers(overlays=[out / "gains.yaml"]).llfc != ControllersConfig().llfc


def test_fair_comparison_tunes_all_four_then_compares(inputs, tmp_path):
    rig, _, base = inputs
    run = dataclasses.replace(load_run(), duration=0.5)
    s = load_tuning().replace(population=4, generations=1, seed=SEED)
    lines = []
    results, config, cmp, paths = fair_comparison(rig, run, base, s, tmp_path,
                                                  printer=lines.append, plots=False)
    assert set(results) == set(CONTROLLERS)
    assert all(r.evaluations == 4 for r in results.values())
    cfg = load_controllers(overlays=[paths["gains"]])
    for c in CONTROLLERS:
        assert getattr(cfg, c) == results[c].gains == getattr(config, c)
    assert cmp is not None and set(cmp.controllers) == set(CONTROLLERS)
    assert any("Table 4" in s for s in lines) and any("Table 5" in s for s in lines)
    assert (tmp_path / "compare" / "comparison.csv").is_file()


def test_termination_by_evaluations_or_wall_time(inputs, settings):
    import argparse

    from maryland_sim.cli.tune import settings_from_args

    by_evals = tune(*inputs, "llfc", settings.replace(generations=0, evaluations=16),
                    printer=None)
    assert by_evals.evaluations == 16 and by_evals.generations == 2
    by_time = tune(*inputs, "llfc", dataclasses.replace(settings, generations=0, evaluations=0,
                                                        wall_time=1e-6), printer=None)
    assert by_time.generations == 1 and by_time.evaluations == 8
    ns = argparse.Namespace(tuning=None, generations=None, evaluations=40, wall_time=None,
                            seed=3, population=10, objective=["iae:all", "effort:2"])
    s = settings_from_args(ns)
    assert (s.generations, s.evaluations, s.wall_time, s.seed, s.population) == (0, 40, 0.0, 3, 10)
    assert s.objectives == (Objective("iae", 0), Objective("effort", 2))


def test_a_log_scale_gain_is_searched_uniformly_in_log10(inputs):
    """k1 on [1e-3, 1e3] in log10: the first generation's k1 spread over the six decades
    (about half below 1, where a linear search would put 0.1 %); every candidate in its
    bounds, and the front's gains are gains, not their logarithms."""
    rig, run, base = inputs
    run = dataclasses.replace(run, duration=0.05)
    s = build_tuning({"population": 40, "generations": 1, "seed": SEED,
                      "bounds": {"llfc": {"k1": [1.0e-3, 1.0e3], "k2": [0.0, 0.2],
                                          "ku": [0.0, 24.0]}},
                      "log_scale": {"llfc": ["k1"]}})
    r = tune(rig, run, base, "llfc", s, printer=None)
    k1 = r.archive_X[:, 0]
    assert np.all((k1 >= 1e-3) & (k1 <= 1e3)) and np.all(r.archive_X[:, 2] <= 24.0)
    assert 0.3 < np.mean(k1 < 1.0) < 0.7, np.sort(k1)
    assert np.all((r.X[:, 0] >= 1e-3) & (r.X[:, 0] <= 1e3))
    assert r.gains.k1 == pytest.approx(r.X[r.chosen, 0])


def test_a_settling_window_leaves_the_start_out_of_the_tracking_objective(inputs, settings):
    """With settling 0.25 s the SSE objective is the sum over the recorded steps from 250 on,
    the effort the whole run's; each generation's stable front is recorded, the last one the
    search's front."""
    from maryland_sim.loop.runner import Runner

    rig, run, base = inputs
    r = tune(rig, run, base, "pid", settings.replace(settling=0.25), printer=None)
    rec = Runner(rig, run, base).run_one(("pid",) * 3, gains=r.config)
    e = rec.series[1].error
    assert r.F[r.chosen, 0] == pytest.approx(float(np.sum(e[250:] ** 2)), rel=1e-9)
    assert r.F[r.chosen, 0] < rec.totals[1].sse_rad2
    assert r.F[r.chosen, 1] == pytest.approx(rec.totals[1].effort, rel=1e-9)
    assert [p["generation"] for p in r.progress] == [1, 2, 3]
    assert {tuple(f) for f in r.progress[-1]["front"]} == {tuple(f) for f in r.F.tolist()}
    with pytest.raises(ConfigError, match="settling: 1 s leaves no step"):
        tune(rig, run, base, "pid", settings.replace(settling=1.0), printer=None)
