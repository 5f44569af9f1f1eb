"""Kinematics: IK/FK round trips, workspace errors, Jacobians and gamma by finite differences."""

import math

import numpy as np
import pytest

from maryland_sim.base.config import P_L1, P_L2, Rig
from maryland_sim.model.kinematics import (
    COS_PHI,
    SIN_PHI,
    WorkspaceError,
    constraint_jacobians,
    constraint_values,
    fk_kernel,
    forward_kinematics,
    gamma_kernel,
    ik_kernel,
    inverse_kinematics,
    joint_rates,
    joint_reference,
    joint_reference_sample,
    passive_angles,
    platform_jacobian,
    singularity_measures,
)

RIG = Rig()
P = RIG.vector()
HOME = np.array(RIG.home)


def random_poses(n, seed=1):
    """n random platform points well inside the workspace (away from singularities)."""
    rng = np.random.default_rng(seed)
    out = []
    while len(out) < n:
        M = HOME + rng.uniform([-0.12, -0.12, -0.12], [0.12, 0.12, 0.10])
        th = np.empty(3)
        if ik_kernel(P, M, th) != 0:
            continue
        s = singularity_measures(P, M, th)
        if s["det_AM_unit"] > 0.1 and s["min_Atheta_unit"] > 0.1:
            out.append(M)
    return np.array(out)


def test_home_pose_is_symmetric():
    th = inverse_kinematics(P, HOME)
    assert th[0] == th[1] == th[2]
    assert 0.0 < th[0] < math.pi / 2
    np.testing.assert_allclose(forward_kinematics(P, th), HOME, atol=1e-14)


def test_fk_of_ik_round_trip():
    poses = random_poses(250)
    err = max(np.max(np.abs(forward_kinematics(P, inverse_kinematics(P, M)) - M)) for M in poses)
    assert err <= 1e-12


def test_ik_of_fk_round_trip():
    rng = np.random.default_rng(2)
    th0 = inverse_kinematics(P, HOME)
    count, worst = 0, 0.0
    AM, ath = np.empty((3, 3)), np.empty(3)
    while count < 250:
        th = th0 + rng.uniform(-0.6, 0.6, 3)
        M = np.empty(3)
        if not fk_kernel(P, th, M):
            continue
        constraint_jacobians(P, M, th, AM, ath)
        # the knee-out branch is the one with A_theta < 0; keep clear of singularities
        if np.max(ath) > -0.02 or abs(np.linalg.det(AM)) < 0.05:
            continue
        worst = max(worst, np.max(np.abs(inverse_kinematics(P, M) - th)))
        count += 1
    assert worst <= 1e-9


def test_ik_satisfies_the_constraints():
    gam = np.empty(3)
    for M in random_poses(50, seed=3):
        constraint_values(P, M, inverse_kinematics(P, M), gam)
        assert np.max(np.abs(gam)) < 1e-15


@pytest.mark.parametrize("M", [(1.0, 0.0, 0.3), (0.0, 0.0, 2.0), (0.0, -0.9, 0.3),
                               (0.0, 0.0, -0.001), (np.nan, 0.0, 0.3)])
def test_outside_workspace_raises_naming_limb(M):
    th = np.empty(3)
    limb = ik_kernel(P, np.array(M), th)
    assert limb in (1, 2, 3)
    with pytest.raises(WorkspaceError) as exc:
        inverse_kinematics(P, M)
    msg = str(exc.value)
    assert f"limb {limb}" in msg and exc.value.limb == limb
    assert "M = (" in msg
    assert ("outside the workspace" in msg or "off the limb's plane" in msg
            or "not finite" in msg)


def test_far_point_never_gives_nan():
    rng = np.random.default_rng(4)
    th = np.empty(3)
    for _ in range(2000):
        M = rng.uniform(-2.0, 2.0, 3)
        if ik_kernel(P, M, th) == 0:
            assert np.all(np.isfinite(th))


def test_fk_fails_cleanly_when_rods_cannot_meet():
    p = P.copy()
    p[P_L2] = 0.2            # sphere centres 0.3 m from the axis: radius 0.2 m cannot reach
    M = np.full(3, 7.0)
    assert not fk_kernel(p, np.zeros(3), M)
    assert np.all(M == 7.0)
    with pytest.raises(WorkspaceError, match="cannot be assembled"):
        forward_kinematics(p, np.zeros(3))
    assert not fk_kernel(P, np.array([np.nan, 0.0, 0.0]), M)


def test_jacobian_against_finite_differences_of_fk():
    h = 1e-6
    for M in random_poses(40, seed=5):
        th = inverse_kinematics(P, M)
        J = platform_jacobian(P, M, th)
        Jfd = np.empty((3, 3))
        for j in range(3):
            e = np.zeros(3)
            e[j] = h
            Jfd[:, j] = (forward_kinematics(P, th + e) - forward_kinematics(P, th - e)) / (2 * h)
        np.testing.assert_allclose(J, Jfd, atol=1e-8 * np.max(np.abs(J)))
        thd = np.array([0.3, -0.7, 1.1])
        np.testing.assert_allclose(joint_rates(P, M, th, J @ thd), thd, rtol=1e-12)


def test_constraint_jacobian_against_finite_differences():
    rng = np.random.default_rng(6)
    h = 1e-6
    for _ in range(20):
        M = HOME + rng.uniform(-0.1, 0.1, 3)
        th = rng.uniform(-1.0, 1.5, 3)          # any q, consistent or not
        AM, ath = np.empty((3, 3)), np.empty(3)
        constraint_jacobians(P, M, th, AM, ath)
        gp, gm = np.empty(3), np.empty(3)
        for j in range(3):
            e = np.zeros(3)
            e[j] = h
            constraint_values(P, M + e, th, gp)
            constraint_values(P, M - e, th, gm)
            np.testing.assert_allclose((gp - gm) / (2 * h), AM[:, j], atol=1e-9)
            constraint_values(P, M, th + e, gp)
            constraint_values(P, M, th - e, gm)
            expect = np.zeros(3)
            expect[j] = ath[j]
            np.testing.assert_allclose((gp - gm) / (2 * h), expect, atol=1e-9)


def test_gamma_against_finite_difference_of_A_qdot():
    """Gamma'' = A q'' + gamma on an arbitrary smooth path q(t): gamma = d/dt(A qdot) - A q''."""
    rng = np.random.default_rng(7)
    th0 = inverse_kinematics(P, HOME)
    q0 = np.concatenate([HOME, th0])
    for _ in range(10):
        amp = rng.uniform(-0.05, 0.05, 6) * np.array([1, 1, 1, 10, 10, 10])
        w = rng.uniform(1.0, 5.0, 6)
        ph = rng.uniform(0, 2 * np.pi, 6)

        def q(t):
            return q0 + amp * np.sin(w * t + ph)

        def qd(t):
            return amp * w * np.cos(w * t + ph)

        def qdd(t):
            return -amp * w * w * np.sin(w * t + ph)

        def A_qdot(t):
            AM, ath = np.empty((3, 3)), np.empty(3)
            qq, vv = q(t), qd(t)
            constraint_jacobians(P, qq[:3], qq[3:], AM, ath)
            return AM @ vv[:3] + ath * vv[3:]

        t, h = rng.uniform(0, 2), 1e-5
        qq, vv, aa = q(t), qd(t), qdd(t)
        AM, ath = np.empty((3, 3)), np.empty(3)
        constraint_jacobians(P, qq[:3], qq[3:], AM, ath)
        gam = np.empty(3)
        gamma_kernel(P, qq[:3], qq[3:], vv[:3], vv[3:], gam)
        fd = (A_qdot(t + h) - A_qdot(t - h)) / (2 * h) - (AM @ aa[:3] + ath * aa[3:])
        np.testing.assert_allclose(gam, fd, rtol=1e-6, atol=1e-9)


def test_singularity_measures_at_home():
    s = singularity_measures(P, HOME, inverse_kinematics(P, HOME))
    assert set(s) >= {"det_AM", "min_Atheta", "cond_J"}
    assert 0.9 < s["det_AM_unit"] <= 1.0 and 0.8 < s["min_Atheta_unit"] <= 1.0
    assert 1.0 <= s["cond_J"] < 2.0


def test_passive_angles_rebuild_the_platform_joint():
    l1, l2 = P[P_L1], P[P_L2]
    for M in random_poses(20, seed=8):
        th = inverse_kinematics(P, M)
        th2, th3 = passive_angles(P, M, th)
        for i in range(3):
            c, s = COS_PHI[i], SIN_PHI[i]
            cx = M[0] * c + M[1] * s + RIG.geometry.b - RIG.geometry.a
            cy = -M[0] * s + M[1] * c
            rebuilt = (l1 * math.cos(th[i]) + l2 * math.sin(th3[i]) * math.cos(th[i] + th2[i]),
                       l2 * math.cos(th3[i]),
                       l1 * math.sin(th[i]) + l2 * math.sin(th3[i]) * math.sin(th[i] + th2[i]))
            np.testing.assert_allclose(rebuilt, (cx, cy, M[2]), atol=1e-14)


def test_joint_reference_vector_matches_per_sample():
    rng = np.random.default_rng(9)
    M = random_poses(30, seed=10)
    Md = rng.normal(0, 0.1, (30, 3))
    th, thd = joint_reference(P, M, Md)
    one_th, one_thd = np.empty(3), np.empty(3)
    for k in range(30):
        assert joint_reference_sample(P, M[k], Md[k], one_th, one_thd) == 0
        assert np.array_equal(one_th, th[k]) and np.array_equal(one_thd, thd[k])
        np.testing.assert_allclose(thd[k], joint_rates(P, M[k], th[k], Md[k]), rtol=1e-12)


def test_joint_reference_names_failing_sample():
    M = np.tile(HOME, (5, 1))
    M[3, 0] = 1.0
    t = np.arange(5) * 0.5
    with pytest.raises(WorkspaceError) as exc:
        joint_reference(P, M, np.zeros_like(M), t=t)
    assert exc.value.index == 3 and exc.value.time == 1.5
    assert "t = 1.5 s (sample 3)" in str(exc.value) and f"limb {exc.value.limb}" in str(exc.value)


def test_rig_points_close_every_rod_and_sit_on_the_base():
    from maryland_sim.model.kinematics import rig_points
    M = np.array([0.01, -0.02, 0.31])
    theta = inverse_kinematics(P, M)
    pts = rig_points(P, M, theta)
    g = RIG.geometry
    assert np.allclose(np.linalg.norm(pts["W"] - pts["V"], axis=1), g.l2, atol=1e-12)
    assert np.allclose(np.linalg.norm(pts["V"] - pts["U"], axis=1), g.l1, atol=1e-12)
    assert np.allclose(pts["U"][:, 2], 0.0) and np.allclose(np.linalg.norm(pts["U"], axis=1), g.a)
    assert np.allclose(np.linalg.norm(pts["W"] - M, axis=1), g.b)
