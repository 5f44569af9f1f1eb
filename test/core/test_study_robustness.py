"""The study's robustness half and its profiles: the bootstrap interval on a known distribution,
the Monte-Carlo draws (delay included) and their grouping by delay, the hypervolume floor from
the lab profile's encoder, the profile settings and the ranks side by side."""

import dataclasses
import math

import numpy as np
import pytest

from maryland_control.gains import ControllersConfig
from maryland_sim.base.config import ConfigError, load_rig, load_run, read_yaml
from maryland_sim.studies.study import DEFAULT_STUDY, build_study, load_study, work
from maryland_sim.studies.study.profiles import floor_resolution, profile_ranks
from maryland_sim.studies.study.settings import MonteCarloSettings
from maryland_sim.studies.study.statistics import bootstrap_interval


def test_bootstrap_intervals_cover_the_true_quantiles_about_95_percent_of_the_time():
    """200 samples of 200 from the standard exponential (median ln 2, 95th percentile ln 20),
    fixed seeds: the 95 % intervals cover the truth in 90-99 % of the samples (a binomial of
    200 trials at 0.95 lies there with probability > 0.99), and never when shifted."""
    rng = np.random.default_rng(7)
    truth = {50.0: math.log(2.0), 95.0: math.log(20.0)}
    for q, true in truth.items():
        covered = shifted = 0
        for j in range(200):
            x = rng.exponential(1.0, 200)
            lo, hi = bootstrap_interval(x, q, 0.95, 500, seed=j)
            assert lo <= np.percentile(x, q) <= hi
            covered += lo <= true <= hi
            lo2, hi2 = bootstrap_interval(x + 2.0, q, 0.95, 500, seed=j)
            shifted += lo2 <= true <= hi2
        assert 0.90 <= covered / 200 <= 0.99, (q, covered)
        assert shifted == 0


def test_bootstrap_is_seeded_and_narrows_with_the_sample():
    x = np.random.default_rng(1).normal(0.0, 1.0, 400)
    assert bootstrap_interval(x, 50.0, seed=3) == bootstrap_interval(x, 50.0, seed=3)
    wide = np.subtract(*bootstrap_interval(x[:25], 50.0, seed=3)[::-1])
    narrow = np.subtract(*bootstrap_interval(x, 50.0, seed=3)[::-1])
    assert narrow < wide
    with pytest.raises(ValueError, match="non-empty finite sample"):
        bootstrap_interval([], 50.0)
    with pytest.raises(ValueError, match="non-finite"):
        bootstrap_interval([1.0, math.nan], 50.0)


def test_draws_span_their_ranges_and_the_delays_0_to_2():
    mc = MonteCarloSettings(draws=300)
    draws = work.model_draws(mc)
    assert draws == work.model_draws(mc)                  # the fixed seed: the same draws
    f = {k: np.array([dict(d)[k] for _, d in draws]) for k in work.DRAW_FACTORS}
    for key, half in (("payload", mc.payload), ("resistance", mc.resistance),
                      ("torque_constant", mc.torque_constant), ("inductance", mc.inductance),
                      ("rotor_inertia", mc.rotor_inertia)):
        assert np.all(np.abs(f[key] - 1.0) <= half) and np.ptp(f[key]) > 1.5 * half, key
    assert np.all((0.0 <= f["coulomb"]) & (f["coulomb"] <= mc.coulomb_max))
    assert set(f["delay"].tolist()) == {0, 1, 2}
    rig = load_rig(profile="lab")
    drawn = work.drawn_rig(rig, dict(draws[0][1]))
    d = dict(draws[0][1])
    assert drawn.motor.L == rig.motor.L * d["inductance"]
    assert drawn.motor.Jm == rig.motor.Jm * d["rotor_inertia"]
    assert drawn.friction.coulomb == d["coulomb"] and drawn.actuation.delay == d["delay"]
    assert drawn.sensing == rig.sensing and drawn.actuation.pwm_bits == rig.actuation.pwm_bits


def test_grouping_by_delay_gives_the_per_draw_results_of_one_batch_per_draw():
    """The draws regrouped into chunks of one delay each (the study's tasks) give each draw the
    records that draw gives run on its own, on this machine."""
    rig, base = load_rig(profile="lab"), ControllersConfig()
    run = dataclasses.replace(load_run(), duration=0.3)
    sets = (("pid paper", "pid", base), ("llfc paper", "llfc", base))
    draws = work.model_draws(MonteCarloSettings(draws=5, seed=11))
    chunks = work.delay_groups(draws, 2)
    delays = [[dict(f)["delay"] for _, f in chunk] for chunk in chunks]
    assert all(len(set(d)) == 1 and len(d) <= 2 for d in delays)
    assert [d[0] for d in delays] == sorted(d[0] for d in delays)
    assert sorted(i for chunk in chunks for i, _ in chunk) == list(range(5))
    grouped = [r for chunk in chunks
               for r in work.monte_carlo(rig, run, sets, chunk, ("sse_rad2",), 0)]
    alone = [r for draw in draws
             for r in work.monte_carlo(rig, run, sets, (draw,), ("sse_rad2",), 0)]
    key = lambda r: (r["draw"], r["label"])                          # noqa: E731
    assert sorted(grouped, key=key) == sorted(alone, key=key)
    # each draw is a rig of its own: no two records alike (the equality above is not vacuous)
    assert len({r["sse_rad2"] for r in alone}) == len(alone)


def test_the_floor_comes_from_the_lab_profiles_encoder():
    s = load_study()
    floor = floor_resolution(None, s)
    assert floor["resolution_rad"] == pytest.approx(2 * math.pi / (2000 * 20.0), rel=1e-15)
    assert "profile lab: 2000 counts/rev" in floor["source"]
    plain = dataclasses.replace(s, floor_profile="", encoder_resolution=1e-3)
    assert floor_resolution(None, plain) == {"resolution_rad": 1e-3,
                                             "source": "study.encoder_resolution"}
    assert floor_resolution(None, dataclasses.replace(s, floor_profile="ideal"))[
        "resolution_rad"] == 0.0


def test_profile_settings_and_their_seeds():
    s = load_study()
    assert s.profiles == ("lab", "ideal") and s.seeds == tuple(range(1, 11))
    assert s.profile_seeds(0) == s.seeds and s.profile_seeds(1) == (1, 2, 3, 4, 5)
    assert s.monte_carlo.draws == 200
    assert dataclasses.replace(s, other_profile_seeds=0).profile_seeds(1) == s.seeds
    doc = read_yaml(DEFAULT_STUDY)["study"]

    def bad(**changes):
        mc = changes.pop("monte_carlo", {})
        return build_study({**doc, **changes, "monte_carlo": {**doc["monte_carlo"], **mc}})

    with pytest.raises(ConfigError, match=r"study\.profiles: 'lob' is no profile; expected one "
                                          r"of ideal, lab"):
        bad(profiles=["lob"])
    with pytest.raises(ConfigError, match=r"study\.floor_profile: 'x' is no profile"):
        bad(floor_profile="x")
    with pytest.raises(ConfigError, match="expected distinct profiles"):
        bad(profiles=["lab", "lab"])
    with pytest.raises(ConfigError, match=r"monte_carlo\.delay_min: 2 is above delay_max 1"):
        bad(monte_carlo={"delay_min": 2, "delay_max": 1})
    with pytest.raises(ConfigError, match=r"monte_carlo\.delay_max"):
        bad(monte_carlo={"delay_max": 11})
    assert bad(floor_profile="").floor_profile == ""


def test_ranks_put_the_larger_hypervolume_and_the_smaller_sse_first():
    def study(hv, sse):
        return {"fronts": {c: {"hypervolume": {"median": h, "per_seed": [h]}}
                           for c, h in hv.items()},
                "choices": {c: {"equal_effort": {"nominal": {"sse_rad2_after": v}}}
                            for c, v in sse.items()}}
    ranks = profile_ranks({"lab": study({"pid": 1.0, "llfc": 2.0, "fopid": 2.0},
                                        {"pid": 1e-3, "llfc": 1e-4, "fopid": 1e-2}),
                           "ideal": study({"pid": 3.0, "llfc": 0.5, "fopid": 1.0},
                                          {"pid": 1e-6, "llfc": 1e-5}),
                           })
    assert [ranks[c]["lab"]["hv_rank"] for c in ("pid", "llfc", "fopid")] == [3, 1, 1]
    assert [ranks[c]["lab"]["sse_rank"] for c in ("pid", "llfc", "fopid")] == [2, 1, 3]
    assert [ranks[c]["ideal"]["hv_rank"] for c in ("pid", "llfc", "fopid")] == [1, 3, 2]
    assert ranks["fopid"]["ideal"]["sse_rank"] is None      # no choice: no rank
