"""References: shapes, analytic derivatives, joint references, workspace checks."""

import dataclasses

import numpy as np
import pytest

from maryland_sim.base.config import Reference, Rig, Run
from maryland_sim.model.kinematics import WorkspaceError, ik_kernel, joint_rates
from maryland_sim.model.references import (
    ReferenceTrajectory,
    check_workspace,
    joint_reference_at,
    joint_reference_run,
    sample_times,
)

RIG = Rig()
RUN = Run()
P = RIG.vector()
HOME = np.array(RIG.home)

KINDS = {
    "paper": Reference(),
    "hold": Reference(kind="hold", offset=(0.01, -0.02, 0.015)),
    "sinusoid": Reference(kind="sinusoid", sine_amplitude=(0.02, 0.01, 0.015),
                          sine_frequency=(0.2, 0.5, 0.3), sine_phase=(0.0, 1.0, -0.5)),
    "waypoints": Reference(kind="waypoints", waypoint_times=(0.0, 2.0, 5.0, 6.0),
                           waypoint_x=(0.0, 0.03, -0.02, 0.0), waypoint_y=(0.0, 0.01, 0.02, 0.0),
                           waypoint_z=(0.0, 0.02, -0.01, 0.01)),
}


def run_with(reference, duration=30.0):
    return dataclasses.replace(RUN, reference=reference, duration=duration)


def test_paper_reference_shape():
    tr = ReferenceTrajectory(RIG, KINDS["paper"])
    A = KINDS["paper"].amplitude
    M, Md, Mdd = tr.sample(np.array([0.0, 5.0, 10.0, 15.0, 20.0, 25.0, 30.0, 40.0]))
    for k in (0, 2, 4, 6, 7):                  # boundaries and after: home at rest
        np.testing.assert_allclose(M[k], HOME, atol=1e-15)
        assert np.all(np.abs(Md[k]) <= 1e-15)
    for k, axis in ((1, 0), (3, 1), (5, 2)):   # mid-segment: one axis at +A
        expect = HOME.copy()
        expect[axis] += A
        np.testing.assert_allclose(M[k], expect, atol=1e-15)
    # velocity is continuous at every boundary
    eps = 1e-9
    for tb in (10.0, 20.0, 30.0):
        _, before, _ = tr.sample(tb - eps)
        _, after, _ = tr.sample(tb + eps)
        assert np.max(np.abs(before)) < 1e-9 and np.max(np.abs(after)) < 1e-9


@pytest.mark.parametrize("kind", list(KINDS))
def test_analytic_derivatives_match_finite_differences(kind):
    tr = ReferenceTrajectory(RIG, KINDS[kind])
    rng = np.random.default_rng(31)
    t = rng.uniform(0.0, 32.0, 200)
    t = t[np.min(np.abs(t[:, None] - np.array([0.0, 2.0, 5.0, 6.0, 10.0, 20.0, 30.0])),
                 axis=1) > 1e-3]             # away from the kinks of the piecewise kinds
    h = 1e-5
    M, Md, Mdd = tr.sample(t)
    Mp, Mdp, _ = tr.sample(t + h)
    Mm, Mdm, _ = tr.sample(t - h)
    np.testing.assert_allclose(Md, (Mp - Mm) / (2 * h), atol=1e-9)
    np.testing.assert_allclose(Mdd, (Mdp - Mdm) / (2 * h), atol=1e-8)


def test_waypoints_pass_through_with_zero_rate_and_hold():
    cfg = KINDS["waypoints"]
    tr = ReferenceTrajectory(RIG, cfg)
    times = np.array(cfg.waypoint_times)
    M, Md, Mdd = tr.sample(times)
    wp = np.column_stack([cfg.waypoint_x, cfg.waypoint_y, cfg.waypoint_z])
    np.testing.assert_allclose(M, HOME + wp, atol=1e-15)
    assert np.max(np.abs(Md)) < 1e-15 and np.max(np.abs(Mdd)) < 1e-12
    M_after, Md_after, _ = tr.sample(np.array([7.0, 100.0]))
    np.testing.assert_allclose(M_after, np.tile(HOME + wp[-1], (2, 1)), atol=1e-15)
    assert np.all(Md_after == 0.0)
    # half-way through a blend the point is half-way between the waypoints
    M_mid, _, _ = tr.sample(1.0)
    np.testing.assert_allclose(M_mid[0], HOME + 0.5 * (wp[0] + wp[1]), atol=1e-15)


def test_sinusoid_and_hold():
    tr = ReferenceTrajectory(RIG, KINDS["sinusoid"])
    cfg = KINDS["sinusoid"]
    M, Md, _ = tr.sample(0.0)
    np.testing.assert_allclose(M[0], HOME + np.array(cfg.sine_amplitude)
                               * np.sin(cfg.sine_phase), atol=1e-15)
    assert Md[0, 0] > 0.0                      # starts moving, as documented
    M, Md, Mdd = ReferenceTrajectory(RIG, KINDS["hold"]).sample(np.linspace(0, 5, 7))
    np.testing.assert_allclose(M, np.tile(HOME + np.array(KINDS["hold"].offset), (7, 1)))
    assert np.all(Md == 0.0) and np.all(Mdd == 0.0)


def test_joint_reference_run_shapes_and_values():
    ref = joint_reference_run(RIG, RUN)
    n = RUN.steps + 1
    assert ref["t"].shape == (n,) and ref["t"][-1] == RUN.steps * RUN.period
    for key in ("M_ref", "Mdot_ref", "theta_ref", "thetadot_ref"):
        assert ref[key].shape == (n, 3) and np.all(np.isfinite(ref[key]))
    np.testing.assert_array_equal(ref["t"], np.arange(n) * RUN.period)
    th = np.empty(3)
    for k in (0, 1234, 15000, 29999):
        assert ik_kernel(P, ref["M_ref"][k], th) == 0
        np.testing.assert_array_equal(th, ref["theta_ref"][k])
        np.testing.assert_allclose(ref["thetadot_ref"][k],
                                   joint_rates(P, ref["M_ref"][k], th, ref["Mdot_ref"][k]),
                                   rtol=1e-12, atol=1e-15)
    # the rates are the derivatives of the angles
    fd = (ref["theta_ref"][2:] - ref["theta_ref"][:-2]) / (2 * RUN.period)
    smooth = np.ones(n - 2, bool)
    smooth[[9999, 19999]] = False              # samples at 10 s and 20 s: acceleration jumps
    np.testing.assert_allclose(ref["thetadot_ref"][1:-1][smooth], fd[smooth], atol=1e-7)
    # the run starts and ends at the home pose at rest
    np.testing.assert_allclose(ref["M_ref"][[0, -1]], np.tile(HOME, (2, 1)), atol=1e-15)


@pytest.mark.parametrize("kind", list(KINDS))
def test_per_sample_path_is_bit_identical_to_the_run(kind):
    run = run_with(KINDS[kind], duration=12.0)
    ref = joint_reference_run(RIG, run)
    tr = ReferenceTrajectory(RIG, run.reference)
    for k in list(range(0, run.steps + 1, 577)) + [run.steps]:
        one = joint_reference_at(P, tr, k * run.period)
        assert one["t"] == ref["t"][k]
        for key in ("M_ref", "Mdot_ref", "Mddot_ref", "theta_ref", "thetadot_ref"):
            assert np.array_equal(one[key], ref[key][k]), (key, k)


def test_check_workspace_accepts_the_default_run():
    info = check_workspace(RIG, RUN)
    assert info["min_det_AM_unit"] > 0.5 and info["min_Atheta_unit"] > 0.5


def test_check_workspace_rejects_a_1m_amplitude_naming_limb_and_time():
    run = run_with(dataclasses.replace(KINDS["paper"], amplitude=1.0))
    with pytest.raises(WorkspaceError) as exc:
        check_workspace(RIG, run)
    e = exc.value
    assert e.limb in (1, 2, 3) and e.time is not None and 0.0 < e.time < 10.0
    assert f"limb {e.limb}" in str(e) and f"t = {e.time:.6g} s" in str(e)
    assert sample_times(run)[e.index] == e.time
    with pytest.raises(WorkspaceError):
        joint_reference_at(P, ReferenceTrajectory(RIG, run.reference), 5.0)


def test_check_workspace_rejects_near_inverse_singularity():
    # find the edge of the workspace straight up from home, then hold just inside it
    lo, hi = 0.0, 1.0
    th = np.empty(3)
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        if ik_kernel(P, HOME + np.array([0.0, 0.0, mid]), th) == 0:
            lo = mid
        else:
            hi = mid
    run = run_with(Reference(kind="hold", offset=(0.0, 0.0, lo - 1e-6)), duration=1.0)
    joint_reference_run(RIG, run)          # reachable...
    with pytest.raises(WorkspaceError, match="inverse singularity") as exc:
        check_workspace(RIG, run)          # ...but too close to the edge
    assert exc.value.limb in (1, 2, 3) and exc.value.time == 0.0


def test_check_workspace_rejects_crossing_a_direct_singularity():
    # along +x the reachable set extends past a surface where det A_M changes sign
    run = run_with(Reference(kind="hold", offset=(0.33, 0.0, 0.0)), duration=1.0)
    joint_reference_run(RIG, run)
    with pytest.raises(WorkspaceError, match="direct singularity") as exc:
        check_workspace(RIG, run)
    assert exc.value.limb in (1, 2, 3) and "t = 0 s" in str(exc.value)


def test_a_reference_table_beyond_the_machine_is_refused_naming_the_run():
    import dataclasses

    from maryland_sim.base.config import ConfigError
    from maryland_sim.model.references import check_table_size

    long = dataclasses.replace(Run(), duration=1e5)     # 1e8 steps at 1 ms: 12.8 GB
    with pytest.raises(ConfigError) as err:
        check_table_size(long, available=8 * 2**30)
    assert str(err.value) == (
        "run.duration 100000 s at run.period 0.001 s: 1e+08 samples: the reference table needs "
        "11.9 GiB, more than the 4 GiB this machine can give it (half of the 8 GiB available); "
        "shorten run.duration or lengthen run.period")
    check_table_size(Run(), available=8 * 2**30)        # the paper's 30 s run: 3.8 MB
