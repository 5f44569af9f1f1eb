"""The closed-loop runner: deterministic, batch-independent, equal to the node path step for
step (same machine, same run: to the bit), and equal to stored figures made on another machine
(to a stated tolerance)."""

import dataclasses

import numpy as np
import pytest

from maryland_control.controllers import make_controller
from maryland_control.gains import ControllersConfig, PIDGains
from maryland_sim.base.config import Rig, Run
from maryland_sim.loop import runner as runner_module
from maryland_sim.loop.runner import Case, Runner, Switch, lane_layout
from maryland_sim.model.plant import Plant
from maryland_sim.model.references import joint_reference_run

SHORT = dataclasses.replace(Run(), duration=2.0)
# a 0.9 V supply, below the ~1.1 V that holds the platform: PID saturates from step ~140 on
LOW_SUPPLY = dataclasses.replace(Rig(), motor=dataclasses.replace(Rig().motor, V_max=0.9))
SAGGING = dataclasses.replace(SHORT, error_bound_deg=60.0)     # where it sags to stays within
NAMES = ("pid", "fopid", "fofp_fopid", "llfc")


@pytest.fixture(scope="module")
def runner():
    return Runner(Rig(), SHORT)


def test_same_inputs_same_outputs_to_the_bit(runner):
    """Same machine, same run (compared to the bit)."""
    a = runner.run_one(("llfc", "pid", "fopid"), disturbance_amplitude=0.5)
    b = runner.run_one(("llfc", "pid", "fopid"), disturbance_amplitude=0.5)
    for limb in (1, 2, 3):
        assert np.array_equal(a.series[limb].error, b.series[limb].error)
        assert np.array_equal(a.series[limb].voltage, b.series[limb].voltage)


def test_a_case_gives_the_same_bits_alone_and_in_a_batch(runner):
    """Same machine, same run (compared to the bit)."""
    cases = [Case((n, n, n), disturbance_amplitude=0.1 * k) for k, n in enumerate(NAMES * 2)]
    batch = runner.simulate(cases, record=True)
    for case, res in zip(cases[::3], batch[::3]):
        alone = runner.simulate([case], record=True)[0]
        for limb in (1, 2, 3):
            assert np.array_equal(alone.series[limb].error, res.series[limb].error)


def _mixed_cases():
    """Cases that end at different steps: stable ones, with disturbances and a switch, and
    unstable ones that stop early (at the error bound, or their state blowing up)."""
    wild = dataclasses.replace(ControllersConfig(), pid=PIDGains(kp=0.15, ki=50.0, kd=0.04))
    wilder = dataclasses.replace(ControllersConfig(), pid=PIDGains(kp=0.0, ki=50.0, kd=0.0))
    cases = [Case((n, n, n), disturbance_amplitude=0.2 * k) for k, n in enumerate(NAMES)]
    cases.insert(1, Case(("pid",) * 3, wild))
    cases.insert(3, Case(("pid",) * 3, wilder))
    cases.append(Case(("pid", "fopid", "llfc"), switches=(Switch(700, 1, "llfc"),)))
    cases.append(Case(("pid",) * 3, wild, disturbance_amplitude=0.5))
    return cases


@pytest.mark.parametrize("layout", [(1, 1), (1, 3), (1, 4), (2, 4), (3, 2), (8, 1), (1, 16)])
@pytest.mark.parametrize("record", [True, False])
def test_every_case_has_its_own_bits_whatever_the_lanes(runner, monkeypatch, layout, record):
    """Same machine, same run: the closed loop steps cases side by side in lanes; a lane whose case
    ends takes the next one, or the last lane moves into it: for any grouping and number of lanes,
    each case gives what it gives alone (the series, the figures and its fate, to the bit)."""
    cases = _mixed_cases()
    alone = [runner.simulate([c], record=record)[0] for c in cases]
    monkeypatch.setattr(runner_module, "lane_layout", lambda B, threads: layout)
    batch = runner.simulate(cases, record=record)
    assert sum(not r.stable for r in alone) >= 3          # cases do end at different steps
    for a, b in zip(alone, batch):
        assert (a.stable, a.failure, a.failure_time) == (b.stable, b.failure, b.failure_time)
        for limb in (1, 2, 3):
            assert a.totals[limb] == b.totals[limb]
            if record:
                assert np.array_equal(a.series[limb].error, b.series[limb].error)
                assert np.array_equal(a.series[limb].voltage, b.series[limb].voltage)
                assert np.array_equal(a.series[limb].epoch, b.series[limb].epoch)


def test_lane_layout_fills_groups_without_idle_lanes():
    assert lane_layout(1, 2) == (1, 1)
    assert lane_layout(2, 2) == (2, 1)
    assert lane_layout(6, 2) == (2, 3)
    assert lane_layout(50, 1) == (1, 50)                 # a tuner's batch: all at once
    assert lane_layout(50, 2) == (2, 25)
    most = runner_module.CLOSED_LOOP_LANES
    assert lane_layout(4 * most + 1, 2) == (2, most)
    assert lane_layout(3, 8) == (3, 1)


def test_accumulated_figures_equal_recorded_ones(runner):
    """Same machine, same run: one definition of the figures: the unrecorded run's sums equal
    figures_of_merit on the recorded series to the bit, for stable, saturated and unstable runs
    alike."""
    cases = [Case((n, n, n)) for n in NAMES]
    rec = runner.simulate(cases, record=True)
    acc = runner.simulate(cases, record=False)
    low = Runner(LOW_SUPPLY, SAGGING)               # saturated most of the time
    sat_cases = [Case(("pid",) * 3, switches=(Switch(1000, 1, "llfc"),))]
    wild = dataclasses.replace(ControllersConfig(), pid=PIDGains(kp=0.15, ki=50.0, kd=0.04))
    unstable = Runner(Rig(), SHORT, wild)            # stopped at the error bound
    pairs = [(rec, acc, SHORT.steps),
             (low.simulate(sat_cases), low.simulate(sat_cases, record=False), SHORT.steps),
             (unstable.simulate(cases[:1]), unstable.simulate(cases[:1], record=False), None)]
    for recorded, accumulated, steps in pairs:
        for r, a in zip(recorded, accumulated):
            assert (r.stable, r.failure) == (a.stable, a.failure)
            for limb in (1, 2, 3):
                assert a.totals[limb] == r.totals[limb]
                assert r.totals[limb].steps == (steps or len(r.series[limb]))
    assert low.simulate(sat_cases)[0].totals[1].saturated_time > 0.5
    assert not unstable.simulate(cases[:1])[0].stable


@pytest.mark.parametrize("name", NAMES)
def test_runner_equals_the_node_path_step_for_step(runner, name):
    """Same machine, same run: plant + controller classes stepped in Python (what the nodes do) give
    the runner's bits."""
    rig, run = Rig(), SHORT
    cfg = ControllersConfig()
    plant = Plant(rig, run)
    plant.reset()
    ref = joint_reference_run(rig, run)
    ctrls = [make_controller(name, getattr(cfg, name), cfg.options, run.period, rig.motor.V_max)
             for _ in range(3)]
    for c in ctrls:
        c.activate(None)
    errors = np.zeros((run.steps, 3))
    for k in range(run.steps):
        x = plant.state
        u = np.zeros(3)
        for i in range(3):
            e = ref["theta_ref"][k, i] - x[i]
            ed = ref["thetadot_ref"][k, i] - x[3 + i]
            errors[k, i] = e
            u[i] = ctrls[i].update(k * run.period, run.period, e, ed)
        plant.step(u)
    res = runner.run_one((name, name, name))
    for i in range(3):
        assert np.array_equal(res.series[i + 1].error, errors[:, i])


def test_the_node_path_step_functions_give_the_runners_bits_and_flags():
    """Same machine, same run: what the nodes run (trajectory: tracking_error + first_violation;
    controller: LimbLoop's switch and step) reproduces the runner's errors, voltages and saturated
    flags, through a switch made while saturated: there the LLFC's first output is the last command,
    V_max, not clipped, so that step is not saturated."""
    from maryland_control.controllers import gains_vector
    from maryland_sim.loop.step import FAIL_NONE, LimbLoop, first_violation, tracking_error

    rig, run, cfg, k_switch = LOW_SUPPLY, SAGGING, ControllersConfig(), 1000
    v_max = rig.motor.V_max
    res = Runner(rig, run).run_one(("pid",) * 3, switches=[Switch(k_switch, 1, "llfc")])
    plant = Plant(rig, run)
    plant.reset()
    ref = joint_reference_run(rig, run)
    loops = [LimbLoop("pid", gains_vector(cfg.pid, cfg.options, run.period), run.period, v_max)
             for _ in range(3)]
    e, ed = np.zeros(3), np.zeros(3)
    u, sat = np.zeros((run.steps, 3)), np.zeros((run.steps, 3), bool)
    for k in range(run.steps):
        x = plant.state
        for i in range(3):
            e[i], ed[i] = tracking_error(ref["theta_ref"][k, i], ref["thetadot_ref"][k, i],
                                         x[i], x[3 + i])
        assert first_violation(e, ed, np.radians(run.error_bound_deg))[0] == FAIL_NONE
        if k == k_switch:
            loops[0].switch("llfc", gains_vector(cfg.llfc, cfg.options, run.period), True,
                            e[0], ed[0])
        for i in range(3):
            u[k, i], sat[k, i] = loops[i].step(e[i], ed[i])
        plant.step(u[k])
    for i in range(3):
        s = res.series[i + 1]
        assert np.array_equal(s.voltage, u[:, i]) and np.array_equal(s.saturated, sat[:, i])
    s = res.series[1]
    assert s.saturated[k_switch - 1] and s.voltage[k_switch - 1] == v_max
    assert s.voltage[k_switch] == v_max and not s.saturated[k_switch]


def test_switch_is_bumpless_and_splits_segments(runner):
    k = 1000
    res = runner.run_one(("pid", "pid", "pid"), switches=[Switch(k, 1, "llfc")])
    s = res.series[1]
    assert list(s.controller[k - 1:k + 1]) == ["pid", "llfc"]
    assert s.epoch[k - 1] == 0 and s.epoch[k] == 1
    assert s.voltage[k] == s.voltage[k - 1]          # first output equals the last command
    segs = res.reports[1]["segments"]
    assert [(g.controller, g.start, g.stop) for g, _ in segs] == [("pid", 0, k),
                                                                  ("llfc", k, SHORT.steps)]
    total = sum(f.sse_rad2 for _, f in segs)
    assert total == pytest.approx(res.totals[1].sse_rad2, rel=1e-12)
    assert set(res.series[2].controller) == {"pid"}


def test_unstable_run_is_reported_with_time_and_limb():
    run = dataclasses.replace(SHORT, error_bound_deg=0.5)
    res = Runner(Rig(), run).run_one(("pid", "pid", "pid"))
    assert not res.stable
    assert res.failure_limb in (1, 2, 3) and 0.0 < res.failure_time < run.duration
    assert f"limb {res.failure_limb}" in res.failure and "error bound" in res.failure
    assert np.all(np.isfinite(res.series[1].error))


def test_destabilising_gains_stop_the_run_not_nan():
    wild = dataclasses.replace(ControllersConfig(), pid=PIDGains(kp=0.0, ki=50.0, kd=0.0))
    res = Runner(Rig(), SHORT, wild).run_one(("pid", "pid", "pid"))
    assert not res.stable and res.failure
    for limb in (1, 2, 3):
        assert np.isfinite(res.totals[limb].sse_rad2)


def test_bad_cases_are_rejected(runner):
    with pytest.raises(ValueError, match="one controller per limb"):
        runner.simulate([Case(("pid", "pid"))])
    with pytest.raises(ValueError, match="expected one of"):
        runner.simulate([Case(("pid", "pid", "lqr"))])
    with pytest.raises(ValueError, match="switch step"):
        runner.simulate([Case(("pid",) * 3, switches=(Switch(10 ** 9, 1, "llfc"),))])


@pytest.mark.parametrize("name", NAMES)
def test_new_gains_of_the_running_controller_keep_its_memories(runner, name):
    """Re-tuning to the same gains mid-run changes nothing at all; to other gains, no jump."""
    k = 1000
    plain = runner.run_one((name,) * 3)
    cfg = ControllersConfig()
    same = runner.run_one((name,) * 3, switches=[Switch(k, 1, name, cfg.gains(name))])
    assert np.array_equal(same.series[1].error, plain.series[1].error)
    assert same.series[1].epoch[k] == 1
    gains = cfg.gains(name)
    # the output gains scale; fractional orders and the FOFP pre-compensator stay (changing what
    # feeds a derivative kicks it, whatever the switch does)
    kept = ("lam", "mu", "sigma") + (("k1", "k2", "ku") if name == "fofp_fopid" else ())
    scaled = type(gains)(**{f: v if f in kept else v * 1.2
                            for f, v in dataclasses.asdict(gains).items()})
    other = runner.run_one((name,) * 3, switches=[Switch(k, 1, name, scaled)])
    s, p = other.series[1], plain.series[1]
    assert s.voltage[k] == p.voltage[k]
    # no jump: the voltage moves step to step as smoothly as without the change
    steps_with = np.max(np.abs(np.diff(s.voltage[k - 1:k + 50])))
    steps_without = np.max(np.abs(np.diff(p.voltage[k - 1:k + 50])))
    assert steps_with <= steps_without + 0.02      # V per 1 ms step


# --- holding voltages (vectorised) and the closed loop's figures against the baseline ---------
def _holding_voltages_one_pose_at_a_time(p, M):
    """The loop `holding_voltages` was before it was vectorised."""
    from maryland_sim.base.config import P_KT, P_N, P_R
    from maryland_sim.model.dynamics import static_torques

    out = np.empty((M.shape[0], 3))
    scale = p[P_R] / (p[P_N] * p[P_KT])
    last = None
    for k in range(M.shape[0]):
        if last is None or not np.array_equal(M[k], M[last]):
            out[k] = scale * static_torques(p, M[k])
            last = k
        else:
            out[k] = out[last]
    return out


def test_holding_voltages_equal_the_one_pose_function_and_balance_the_statics():
    """Same machine, same run (compared to the bit)."""
    from maryland_sim.base.config import P_KT, P_N, P_R
    from maryland_sim.loop.runner import holding_voltages
    from maryland_sim.model.dynamics import forward_dynamics
    from maryland_sim.model.kinematics import inverse_kinematics

    rig, run = Rig(), dataclasses.replace(Run(), duration=30.0)
    p = rig.vector()
    M = joint_reference_run(rig, run)["M_ref"][:run.steps]
    M = np.concatenate([M[::7], np.repeat(M[::3001], 4, axis=0)])    # repeated poses too
    new = holding_voltages(p, M)
    old = _holding_voltages_one_pose_at_a_time(p, M)
    assert np.array_equal(new, old)                  # the brief allows 1e-12; it is the bit
    # physics: at rest at the pose, the current u_hold / R gives joint torques N K_t i that
    # balance gravity: no joint accelerates
    for k in range(0, M.shape[0], 499):
        theta = inverse_kinematics(p, M[k])
        tau = p[P_N] * p[P_KT] * new[k] / p[P_R]
        assert np.abs(forward_dynamics(p, theta, np.zeros(3), tau)).max() < 1e-9
    assert holding_voltages(p, np.empty((0, 3))).shape == (0, 3)


#: Relative tolerance against the stored figures, which were made on another machine. The loop
#: is the same IEEE arithmetic everywhere except the C library's sin and cos (glibc picks a
#: variant per CPU, each within 1 ulp) and, before the holding voltages' 3x3 solve was written
#: out, LAPACK's per-CPU kernel (the written-out solve moved `effort_above_hold` by 1.1e-15 of
#: itself and nothing else); the closed loop is stable, so a few ulp per step stay a few ulp of
#: each figure: 1e-12 leaves a thousandfold margin above round-off and holds nothing more.
STORED_FIGURES_RTOL = 1e-12


def _as_number(value):
    return float.fromhex(value) if isinstance(value, str) and "0x" in value else value


def test_against_stored_numbers_the_paper_runs_give_the_baseline_figures_within_1e_12():
    """Stored numbers, made on another machine (so never compared to the bit): every field of
    `totals`, four controllers, nominal and A_d = 0.5 N m, recorded and not, on the paper's 30 s
    run, equal to those of the code before the speed work (bench/closed_loop_figures.py) to
    STORED_FIGURES_RTOL; the run's stability and failure exactly."""
    import json
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[2]
    sys.path.insert(0, str(root / "bench"))
    try:
        from closed_loop_figures import figures
    finally:
        sys.path.remove(str(root / "bench"))
    ref = json.loads((root / "test/core/data/closed_loop_figures.json").read_text())
    now = figures()
    assert sorted(now) == sorted(ref)
    for key, run in ref.items():
        assert (now[key]["stable"], now[key]["failure"]) == (run["stable"], run["failure"]), key
        assert sorted(now[key]["totals"]) == sorted(run["totals"]), key
        for limb, fields in run["totals"].items():
            assert sorted(now[key]["totals"][limb]) == sorted(fields), (key, limb)
            for name, stored in fields.items():
                got, want = _as_number(now[key]["totals"][limb][name]), _as_number(stored)
                if isinstance(want, float):
                    assert got == pytest.approx(want, rel=STORED_FIGURES_RTOL, abs=0.0), \
                        (key, limb, name)
                else:
                    assert got == want, (key, limb, name)
