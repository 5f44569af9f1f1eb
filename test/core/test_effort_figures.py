"""The two effort figures that gravity does not swamp: effort above the holding voltage and
control activity, summed in the one accumulation (`loop.step.accumulate_figures`)."""

import dataclasses

import numpy as np
import pytest

from maryland_sim.base.config import ConfigError, Rig, Run
from maryland_sim.loop.metrics import figures_of_merit
from maryland_sim.loop.runner import Case, Runner, holding_voltages
from maryland_sim.model.plant import Plant
from maryland_sim.studies.tuning.objectives import Objective

T, V_MAX = 1e-3, 24.0


def test_constant_holding_voltage_at_rest_holds_the_platform_and_costs_nothing_above_it():
    """u = u_hold at the home pose with the matching current keeps the platform at rest, and
    then effort_above_hold is 0 while the paper's effort is n u_hold^2."""
    rig, run = Rig(), dataclasses.replace(Run(), duration=0.2)
    plant = Plant(rig, run)
    p = rig.vector()
    M_home = np.array(rig.home, float)
    u_hold = holding_voltages(p, M_home[None, :])[0]
    x = plant.state
    x[6:9] = u_hold / rig.motor.R        # at rest the current is u / R
    plant.set_state(x)
    n = run.steps
    for _ in range(n):
        plant.step(u_hold)
    assert np.max(np.abs(plant.state[0:3] - x[0:3])) < 1e-9
    assert np.max(np.abs(plant.state[3:6])) < 1e-9
    t = np.arange(n) * T
    for i in range(3):
        u = np.full(n, u_hold[i])
        f = figures_of_merit(t, np.zeros(n), u, T, V_MAX, hold=np.full(n, u_hold[i]))
        assert f.effort_above_hold == 0.0
        assert f.effort == pytest.approx(n * u_hold[i] ** 2, rel=1e-12)
        # the only change of voltage is the switch-on from 0 V
        assert f.activity == pytest.approx(u_hold[i] ** 2, rel=1e-12)


def test_a_ramp_gives_the_known_activity_and_effort_above_hold():
    """u_k = a k: sum (u_k - u_k-1)^2 = (n - 1) a^2 (u_-1 = 0 = u_0); above a hold h:
    sum (a k - h)^2 in closed form."""
    n, a, h = 1000, 0.01, 0.7
    k = np.arange(n, dtype=float)
    f = figures_of_merit(k * T, np.zeros(n), a * k, T, V_MAX, hold=np.full(n, h))
    assert f.activity == pytest.approx((n - 1) * a * a, rel=1e-12)
    closed = a * a * (n - 1) * n * (2 * n - 1) / 6 - 2 * a * h * n * (n - 1) / 2 + n * h * h
    assert f.effort_above_hold == pytest.approx(closed, rel=1e-12)
    # started from 0.5 V before the first sample: the first step adds (0 - 0.5)^2
    g = figures_of_merit(k * T, np.zeros(n), a * k, T, V_MAX, hold=np.full(n, h), u_before=0.5)
    assert g.activity == pytest.approx((n - 1) * a * a + 0.25, rel=1e-12)


def test_without_a_holding_voltage_the_figure_is_unknown_not_zero():
    n = 10
    f = figures_of_merit(np.arange(n) * T, np.zeros(n), np.ones(n), T, V_MAX)
    assert np.isnan(f.effort_above_hold)
    with pytest.raises(ValueError, match="hold must have one voltage per step"):
        figures_of_merit(np.arange(n) * T, np.zeros(n), np.ones(n), T, V_MAX, hold=np.ones(3))


def test_gravity_swamps_the_paper_effort_but_not_the_new_figures():
    """PID at the paper's gains: sum u1^2 is mostly the holding voltage; above it, little."""
    run = dataclasses.replace(Run(), duration=3.0)
    r = Runner(Rig(), run).simulate([Case(("pid",) * 3)], record=False)[0]
    f = r.totals[1]
    assert f.effort > 50 * f.effort_above_hold
    assert f.activity < f.effort_above_hold


def test_the_new_figures_are_objectives_with_a_stable_bound():
    for name in ("effort_above_hold", "activity"):
        o = Objective.parse(f"{name}:1")
        assert o.stable_bound(Run(), V_MAX) == Run().steps * (2 * V_MAX) ** 2
    with pytest.raises(ConfigError, match="unknown figure 'effort_hold'"):
        Objective.parse("effort_hold:1")
