"""The study's statistics and measures against hand-computed cases: A12, Holm's step-down rule,
the hypervolume's resolution floor, the settling window against a recorded run, and the
held-out runs."""

import dataclasses
import math

import numpy as np
import pytest

from maryland_control.gains import ControllersConfig
from maryland_sim.base.config import ConfigError, Rig, Run, load_rig, load_run, read_yaml
from maryland_sim.loop.metrics import Figures
from maryland_sim.loop.runner import Case, Runner
from maryland_sim.studies.study import DEFAULT_STUDY, build_study, measures
from maryland_sim.studies.study.settings import ValidationSettings
from maryland_sim.studies.study.statistics import a12, a12_magnitude, holm
from maryland_sim.studies.study.validation import HELD_OUT, held_out_runs, run_held_out
from maryland_sim.studies.tuning.objectives import Objective
from maryland_sim.studies.tuning.window import (
    after_window,
    check_window,
    head_run,
    objective_value,
    simulate_with_window,
    window_steps,
)


def test_a12_of_identical_separated_and_overlapping_samples():
    x = [1.0, 2.0, 3.0, 4.0]
    assert a12(x, x) == 0.5                      # every pair a tie or mirrored
    assert a12([5.0, 6.0, 7.0], [1.0, 2.0]) == 1.0
    assert a12([1.0, 2.0], [5.0, 6.0, 7.0]) == 0.0
    # by hand: x = (1, 3), y = (2, 3): pairs (1,2) <, (1,3) <, (3,2) >, (3,3) tie -> 1.5 / 4
    assert a12([1.0, 3.0], [2.0, 3.0]) == pytest.approx(0.375)
    # A12(x, y) + A12(y, x) = 1
    rng = np.random.default_rng(7)
    u, v = rng.normal(size=9), rng.normal(0.5, 1.0, size=6)
    assert a12(u, v) + a12(v, u) == pytest.approx(1.0)
    assert [a12_magnitude(a) for a in (0.52, 0.42, 0.6, 0.3, 0.95)] == [
        "negligible", "small", "small", "medium", "large"]
    with pytest.raises(ValueError, match="non-empty"):
        a12([], [1.0])


def test_a12_is_mann_whitney_u_over_mn():
    from scipy.stats import mannwhitneyu

    x, y = [0.3, 0.9, 0.9, 1.4, 2.0], [0.1, 0.9, 1.1, 1.5]
    u = mannwhitneyu(x, y, alternative="two-sided").statistic
    assert a12(x, y) == pytest.approx(u / (len(x) * len(y)))


def test_holm_step_down_on_a_textbook_family():
    # sorted: 0.005 <= 0.05/4, 0.01 <= 0.05/3 rejected; 0.03 > 0.05/2 stops the procedure, so
    # 0.04 is kept although 0.04 <= 0.05/1 alone would reject it
    p = [0.01, 0.04, 0.03, 0.005]
    adjusted, rejected = holm(p, 0.05)
    assert adjusted.tolist() == pytest.approx([0.03, 0.06, 0.06, 0.02])
    assert rejected.tolist() == [True, False, False, True]
    # the adjusted values are monotone in the order of the raw ones and capped at 1
    adjusted, rejected = holm([0.9, 0.5, 0.02], 0.05)
    assert adjusted.tolist() == pytest.approx([1.0, 1.0, 0.06])
    assert not rejected.any()
    assert holm([0.04], 0.05)[1].tolist() == [True]   # a family of one: no correction
    with pytest.raises(ValueError, match="p-values must lie in"):
        holm([0.5, 1.5])


def test_rank_tests_carry_a12_and_holm_over_the_family():
    hv = {"a": [5.0, 6.0, 7.0, 8.0], "b": [1.0, 2.0, 3.0, 4.0], "c": [1.5, 2.5, 3.5, 4.5]}
    tests = measures.rank_tests(hv)
    assert [(t["a"], t["b"]) for t in tests] == [("a", "b"), ("a", "c"), ("b", "c")]
    ab = tests[0]
    assert ab["A12"] == 1.0 and ab["magnitude"] == "large"
    adjusted, rejected = holm([t["p_value"] for t in tests])
    assert [t["p_holm"] for t in tests] == adjusted.tolist()
    assert [t["rejected_holm"] for t in tests] == rejected.tolist()
    assert tests[2]["A12"] == pytest.approx(a12(hv["b"], hv["c"]))


def test_the_floor_makes_fronts_that_differ_below_it_equal():
    unit, ref = (1e-3, 1.0), (10.0, 10.0)
    floor = measures.sse_floor(1000, 1e-3)          # n q^2 / 12
    assert floor == pytest.approx(1000 * 1e-6 / 12)
    a = np.array([[1e-6, 2.0], [1e-5, 1.0], [1e-3, 0.5]])
    b = a.copy()
    b[0, 0], b[1, 0] = 1e-9, 5e-5                   # both still below the floor 8.3e-5
    assert measures.hypervolume(a, unit, ref, floor) == measures.hypervolume(b, unit, ref, floor)
    assert measures.hypervolume(a, unit, ref) != measures.hypervolume(b, unit, ref)
    # by hand: the floored points (log10(floor/1e-3), 2), (same, 1), (0, 0.5) to (1, 10)
    z = math.log10(floor / 1e-3)
    want = (1.0 - z) * (10.0 - 1.0) + (1.0 - 0.0) * (1.0 - 0.5)
    assert measures.hypervolume(a, unit, ref, floor) == pytest.approx(want)
    # a point above the floor is untouched by it
    c = np.array([[1e-3, 0.5]])
    assert measures.hypervolume(c, unit, ref, floor) == measures.hypervolume(c, unit, ref)
    assert measures.sse_floor(1000, 0.0) == 0.0


def _figures(**v) -> Figures:
    """Figures with the given values, every other one 0."""
    return Figures(**{**{f.name: 0.0 for f in dataclasses.fields(Figures)}, "steps": 0, **v})


def test_after_window_subtracts_the_head_and_objectives_pick_their_span():
    whole = _figures(sse_rad2=10.0, effort=4.0, iae=3.0, steps=100, max_abs=2.0)
    head = _figures(sse_rad2=9.0, effort=1.0, iae=2.5, steps=20, max_abs=2.0)
    after = after_window(whole, head)
    assert (after.sse_rad2, after.effort, after.iae, after.steps) == (1.0, 3.0, 0.5, 80)
    assert after.rms == pytest.approx(math.sqrt(1.0 / 80)) and math.isnan(after.max_abs)
    totals, settled = {1: whole}, {1: after}
    assert objective_value(Objective("sse_rad2", 1), totals, settled) == 1.0
    assert objective_value(Objective("effort", 1), totals, settled) == 4.0   # whole run
    assert objective_value(Objective("sse_rad2", 1), totals, None) == 10.0


def test_the_settling_window_equals_the_recorded_tail_of_the_run():
    """SSE after t_s from the whole run less the head run equals the sum over the recorded
    steps from n_s on, for every controller, on the configured rig and run (whatever profile
    they describe: the head run must be the whole run's first steps)."""
    rig, run = load_rig(), dataclasses.replace(load_run(), duration=1.0)
    settling = 0.3
    n_s = window_steps(run, settling)
    assert n_s == 300 and head_run(run, settling).steps == 300
    names = ("pid", "fopid", "fofp_fopid", "llfc")
    cases = [Case((c, c, c)) for c in names]
    runs = simulate_with_window(Runner(rig, run), Runner(rig, head_run(run, settling)), cases)
    recorded = Runner(rig, run).simulate(cases, record=True)
    for (r, settled), rec in zip(runs, recorded):
        assert r.stable
        for limb in (1, 2, 3):
            e = rec.series[limb].error
            assert settled[limb].steps == e.size - n_s
            tail = float(np.sum(e[n_s:] ** 2))
            assert settled[limb].sse_rad2 == pytest.approx(tail, rel=1e-9, abs=1e-300)
            u, h = rec.series[limb].voltage, rec.series[limb].hold
            assert settled[limb].effort_above_hold == pytest.approx(
                float(np.sum((u[n_s:] - h[n_s:]) ** 2)), rel=1e-9)


def test_bad_windows_are_named():
    run = Run(duration=2.0)
    with pytest.raises(ConfigError, match="settling: 2 s leaves no step"):
        check_window(2.0, run, (Objective("sse_rad2", 1),), "study")
    with pytest.raises(ConfigError, match="max_abs_limb1 cannot leave out"):
        check_window(0.5, run, (Objective("max_abs", 1),), "tuning")
    check_window(0.0, run, (Objective("max_abs", 1),), "tuning")   # no window: any figure
    doc = read_yaml(DEFAULT_STUDY)["study"]
    with pytest.raises(ConfigError, match="study.settling: 40 s leaves nothing"):
        build_study({**doc, "settling": 40.0})
    with pytest.raises(ConfigError, match="waypoint_y: expected 6 offsets"):
        build_study({**doc, "validation": {"waypoint_y": [0.0, 0.01]}})
    with pytest.raises(ConfigError, match="waypoint_fractions: expected strictly increasing"):
        build_study({**doc, "validation": {
            "waypoint_fractions": [0.0, 0.5, 0.5, 0.7, 0.8, 1.0]}})


def test_held_out_runs_are_the_stated_references():
    rig, run = Rig(), Run(duration=30.0)
    v = ValidationSettings()
    runs = {name: (r, u) for name, _, r, u in held_out_runs(rig, run, v)}
    assert tuple(runs) == HELD_OUT
    fast = runs["fast_moves"][1]
    assert fast.duration == 15.0 and fast.reference.segment_duration == 5.0
    sine = runs["sinusoid"][1].reference
    assert sine.kind == "sinusoid" and sine.sine_frequency == (1.0, 1.0, 1.0)
    points = runs["waypoints"][1].reference
    assert points.kind == "waypoints" and points.waypoint_times == (0.0, 6.0, 12.0, 18.0, 24.0,
                                                                    30.0)
    heavy, paper = runs["payload"]
    assert heavy.masses.m_p == pytest.approx(1.5 * rig.masses.m_p)
    assert paper.reference.kind == "paper"


def test_a_held_out_run_reports_whole_and_settled_sse():
    rig, run = Rig(), Run(duration=1.0)
    sets = (("pid paper", "pid", ControllersConfig()),)
    name, _, r, u = held_out_runs(rig, run, ValidationSettings())[1]       # the sinusoid
    rec = run_held_out(name, r, u, sets, 0.25, 0)[0]
    whole = Runner(r, u).simulate([Case(("pid",) * 3)], record=True)[0]
    e = whole.series[1].error
    assert rec["stable"] and rec["run"] == "sinusoid"
    assert rec["sse_rad2"] == whole.totals[1].sse_rad2
    assert rec["sse_rad2_after"] == pytest.approx(float(np.sum(e[250:] ** 2)), rel=1e-9)
