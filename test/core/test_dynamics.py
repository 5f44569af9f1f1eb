"""Dynamics: inverse vs forward, reduced vs KKT, energy conservation, statics by virtual work."""

import numpy as np
import pytest

from maryland_sim.base.config import P_BM, P_BTHETA, P_G, P_GLINK, P_I1, P_KB, P_MPLAT, P_SIZE, Rig
from maryland_sim.model.dynamics import (
    energy,
    forward_dynamics,
    forward_dynamics_kernel,
    forward_dynamics_kkt,
    inverse_dynamics,
    joint_motion,
    static_torques,
)
from maryland_sim.model.kinematics import (
    constraint_jacobians,
    fk_kernel,
    forward_kinematics,
    gamma_kernel,
    inverse_kinematics,
    platform_jacobian,
)
from maryland_sim.model.plant import step_kernel

RIG = Rig()
P = RIG.vector()
HOME = np.array(RIG.home)
TH0 = inverse_kinematics(P, HOME)


def with_friction(b_theta=0.02):
    p = P.copy()
    p[P_BTHETA] = b_theta
    return p


def random_motions(n, seed):
    rng = np.random.default_rng(seed)
    for _ in range(n):
        yield (HOME + rng.uniform(-0.06, 0.06, 3), rng.normal(0, 0.2, 3), rng.normal(0, 2.0, 3))


def test_parameter_vector_layout():
    assert P.shape == (P_SIZE,) and P.dtype == np.float64


def test_inverse_then_forward_dynamics_returns_the_accelerations():
    p = with_friction()
    for M, Md, Mdd in random_motions(100, seed=11):
        th, thd, thdd = joint_motion(p, M, Md, Mdd)
        tau = inverse_dynamics(p, M, Md, Mdd)
        got = forward_dynamics(p, th, thd, tau)
        assert np.max(np.abs(got - thdd)) <= 1e-8 * max(1.0, np.max(np.abs(thdd)))


def test_joint_motion_matches_differentiated_ik_path():
    """thetadot, thetaddot of Tsai's steps equal central differences of IK along M(t)."""
    rng = np.random.default_rng(12)
    for _ in range(10):
        amp, w, ph = rng.uniform(-0.04, 0.04, 3), rng.uniform(1, 4, 3), rng.uniform(0, 6, 3)

        def path(t):
            return (HOME + amp * np.sin(w * t + ph), amp * w * np.cos(w * t + ph),
                    -amp * w * w * np.sin(w * t + ph))

        t, h = rng.uniform(0, 3), 1e-4
        th, thd, thdd = joint_motion(P, *path(t))
        ik = [inverse_kinematics(P, path(t + k * h)[0]) for k in (-1, 0, 1)]
        np.testing.assert_allclose(thd, (ik[2] - ik[0]) / (2 * h), rtol=1e-6, atol=1e-9)
        np.testing.assert_allclose(thdd, (ik[2] - 2 * ik[1] + ik[0]) / h ** 2, rtol=1e-5,
                                   atol=1e-6)


def test_reduced_and_kkt_forward_dynamics_agree():
    p = with_friction()
    rng = np.random.default_rng(13)
    for _ in range(100):
        th = TH0 + rng.uniform(-0.3, 0.3, 3)
        thd = rng.normal(0, 1.0, 3)
        tau = rng.normal(0, 1.0, 3)
        M = forward_kinematics(p, th)
        J = platform_jacobian(p, M, th)
        q, qd = np.concatenate([M, th]), np.concatenate([J @ thd, thd])
        qdd, lam = forward_dynamics_kkt(p, q, qd, tau)
        thdd = forward_dynamics(p, th, thd, tau)
        scale = max(1.0, np.max(np.abs(thdd)))
        assert np.max(np.abs(qdd[3:] - thdd)) <= 1e-10 * scale
        # the platform acceleration is the one the constraints imply: J thetaddot + J'thetadot
        AM, ath, gam = np.empty((3, 3)), np.empty(3), np.empty(3)
        constraint_jacobians(p, M, th, AM, ath)
        gamma_kernel(p, M, th, J @ thd, thd, gam)
        np.testing.assert_allclose(qdd[:3], J @ thdd - np.linalg.solve(AM, gam),
                                   atol=1e-9 * scale)
        # platform force balance: m_P (Mddot + g z) = A_M^T lambda
        np.testing.assert_allclose(p[P_MPLAT] * (qdd[:3] + [0.0, 0.0, p[P_G]]), AM.T @ lam,
                                   rtol=1e-9, atol=1e-9)


def test_kkt_baumgarte_pulls_back_a_drifted_state():
    th = TH0.copy()
    M = forward_kinematics(P, th)
    q = np.concatenate([M + np.array([0.0, 0.0, 1e-4]), th])      # violates Gamma = 0
    qdd, _ = forward_dynamics_kkt(P, q, np.zeros(6), static_torques(P, M))
    assert qdd[2] < -1e-3       # accelerates back down towards the constraint manifold


def test_forward_dynamics_kernel_reports_unassemblable():
    out = np.full(3, 5.0)
    assert not fk_kernel(P, np.array([2.62, 0.323, 0.323]), np.empty(3))
    assert not forward_dynamics_kernel(P, np.array([2.62, 0.323, 0.323]), np.zeros(3),
                                       np.zeros(3), out)
    with pytest.raises(RuntimeError, match="cannot be assembled"):
        forward_dynamics(P, np.array([2.62, 0.323, 0.323]), np.zeros(3), np.zeros(3))


def test_static_torques_by_virtual_work():
    """tau = -A_theta^T lambda + link gravity = J^T m_P g z + link gravity = dU/dtheta."""
    h = 1e-6
    for M, _, _ in random_motions(30, seed=14):
        th = inverse_kinematics(P, M)
        tau = static_torques(P, M)
        J = platform_jacobian(P, M, th)
        vw = J.T @ np.array([0.0, 0.0, P[P_MPLAT] * P[P_G]]) + P[P_GLINK] * np.cos(th)
        np.testing.assert_allclose(tau, vw, rtol=1e-12, atol=1e-13)
        # the written-out 3x3 solve against the general path's LAPACK solve, at rest
        np.testing.assert_allclose(tau, inverse_dynamics(P, M, np.zeros(3), np.zeros(3)),
                                   rtol=1e-12, atol=1e-13)

        def U(t):
            return energy(P, t, np.zeros(3))

        dU = np.array([(U(th + h * e) - U(th - h * e)) / (2 * h) for e in np.eye(3)])
        np.testing.assert_allclose(tau, dU, rtol=1e-7, atol=1e-8)
        # and the pose is an equilibrium under those torques
        assert np.max(np.abs(forward_dynamics(P, th, np.zeros(3), tau))) < 1e-12


def test_static_torque_at_home_is_symmetric_and_holds_weight():
    tau = static_torques(P, HOME)
    assert tau[0] == pytest.approx(tau[1], abs=1e-14) == pytest.approx(tau[2], abs=1e-14)
    assert tau[0] > 0.0


def test_energy_matches_kinetic_form():
    """T = 1/2 thetadot^T (I_1 I + m_P J^T J) thetadot; U does not depend on thetadot."""
    rng = np.random.default_rng(15)
    for _ in range(10):
        th, thd = TH0 + rng.uniform(-0.2, 0.2, 3), rng.normal(0, 1, 3)
        J = platform_jacobian(P, forward_kinematics(P, th), th)
        Mth = P[P_I1] * np.eye(3) + P[P_MPLAT] * J.T @ J
        T = energy(P, th, thd) - energy(P, th, np.zeros(3))
        assert T == pytest.approx(0.5 * thd @ Mth @ thd, rel=1e-10)


def _free_mechanism(gravity):
    """Motor disconnected (no back-emf, so the current stays zero), no friction."""
    p = P.copy()
    p[P_KB] = 0.0
    p[P_BM] = 0.0
    p[P_BTHETA] = 0.0
    p[P_G] = gravity
    p[P_GLINK] = P[P_GLINK] * gravity / P[P_G]
    return p


def _energy_drift(p, thd0, duration, T, substeps):
    x = np.zeros(9)
    x[:3], x[3:6] = TH0, thd0
    E0 = energy(p, x[:3], x[3:6])
    for k in range(int(round(duration / T))):
        assert step_kernel(p, x, np.zeros(3), k * T, T, substeps, 0.0, 0.0, 0, x)
    assert np.all(x[6:] == 0.0)
    return energy(p, x[:3], x[3:6]) - E0


@pytest.mark.parametrize("gravity, thd0, duration, T", [
    (9.81, (0.6, -0.4, 0.2), 0.16, 0.004),     # falls under gravity: T + U conserved
    (0.0, (3.0, -2.0, 1.0), 0.3, 0.008),       # coasts: T conserved
])
def test_energy_is_conserved_to_fourth_order(gravity, thd0, duration, T):
    p = _free_mechanism(gravity)
    drifts = [_energy_drift(p, np.array(thd0), duration, T, s) for s in (1, 2, 4)]
    assert abs(drifts[2]) < 1e-9
    for coarse, fine in zip(drifts, drifts[1:]):
        assert 12.0 <= coarse / fine <= 20.0, drifts
