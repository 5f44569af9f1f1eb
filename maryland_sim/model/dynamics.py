"""Rigid-body dynamics of the manipulator by Lagrange multipliers (MODEL.md section 2).

Lumped model: translating mass m_P = m_p + 3 m_b at the platform centre M, joint-side inertia
I_1 = m_a l1^2/3 + m_b l1^2 + N^2 J_m at each actuated joint, link gravity moment
(m_a/2 + m_b) g l1 cos theta_i, extra joint viscous friction b_theta.  Units: theta [rad],
M [m], tau [N m], lambda [N/m].

Two forward-dynamics forms that agree to round-off on consistent states:
- `forward_dynamics_kernel` (numba, the simulator's): reduced to the actuated angles,
  M_theta theta'' = tau - h with M_theta = I_1 I + m_P J^T J and
  h = m_P J^T (J'theta' + g z) + (m_a/2 + m_b) g l1 cos theta + b_theta theta';
- `forward_dynamics_kkt` (numpy, the cross-check): the 9x9 KKT system in q = [M, theta] with
  Baumgarte stabilisation, solved through its Schur complement.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from maryland_sim.base.config import P_BTHETA, P_G, P_GLINK, P_I1, P_MPLAT
from maryland_sim.model.kinematics import (constraint_jacobians, constraint_values, fk_cs, forward_kinematics,
                         gamma_cs, gamma_kernel, ik_kernel, inverse_kinematics,
                         jacobians_cs)

# Rows of the (WORK_ROWS, 3) scratch array of `forward_dynamics_ws`.
_W_M, _W_MDOT, _W_ATH, _W_GAMMA, _W_ACC, _W_AM, _W_AMINV, _W_J, _W_MTH = 0, 1, 2, 3, 4, 5, 8, 11, 14
WORK_ROWS = 17


@njit(cache=True, error_model='numpy', inline='always')
def inv3(A, out):
    """Inverse of a 3x3 matrix by its adjugate into `out`; returns det A (out is garbage if 0)."""
    c00 = A[1, 1] * A[2, 2] - A[1, 2] * A[2, 1]
    c01 = A[1, 2] * A[2, 0] - A[1, 0] * A[2, 2]
    c02 = A[1, 0] * A[2, 1] - A[1, 1] * A[2, 0]
    det = A[0, 0] * c00 + A[0, 1] * c01 + A[0, 2] * c02
    if det == 0.0:
        return det
    r = 1.0 / det
    out[0, 0] = c00 * r
    out[1, 0] = c01 * r
    out[2, 0] = c02 * r
    out[0, 1] = (A[0, 2] * A[2, 1] - A[0, 1] * A[2, 2]) * r
    out[1, 1] = (A[0, 0] * A[2, 2] - A[0, 2] * A[2, 0]) * r
    out[2, 1] = (A[0, 1] * A[2, 0] - A[0, 0] * A[2, 1]) * r
    out[0, 2] = (A[0, 1] * A[1, 2] - A[0, 2] * A[1, 1]) * r
    out[1, 2] = (A[0, 2] * A[1, 0] - A[0, 0] * A[1, 2]) * r
    out[2, 2] = (A[0, 0] * A[1, 1] - A[0, 1] * A[1, 0]) * r
    return det


@njit(cache=True, error_model='numpy', inline='always')
def forward_dynamics_ws(p, theta, thetadot, tau, thetaddot_out, W):
    """`forward_dynamics_kernel` with caller-owned scratch W (WORK_ROWS, 3): no allocation.

    On success W[0] holds M [m] and W[1] Mdot [m/s] of the state.
    """
    M, Mdot, ath, gam, acc = W[_W_M], W[_W_MDOT], W[_W_ATH], W[_W_GAMMA], W[_W_ACC]
    AM = W[_W_AM:_W_AM + 3]
    AMi = W[_W_AMINV:_W_AMINV + 3]
    J = W[_W_J:_W_J + 3]
    Mth = W[_W_MTH:_W_MTH + 3]
    ct = (math.cos(theta[0]), math.cos(theta[1]), math.cos(theta[2]))
    st = (math.sin(theta[0]), math.sin(theta[1]), math.sin(theta[2]))
    if not fk_cs(p, ct, st, M):
        return False
    jacobians_cs(p, M, ct, st, AM, ath)
    if inv3(AM, AMi) == 0.0:
        return False
    for r in range(3):                       # J = -A_M^-1 A_theta, Mdot = J thetadot
        for c in range(3):
            J[r, c] = -AMi[r, c] * ath[c]
        Mdot[r] = J[r, 0] * thetadot[0] + J[r, 1] * thetadot[1] + J[r, 2] * thetadot[2]
    gamma_cs(p, M, ct, st, Mdot, thetadot, gam)
    for r in range(3):                       # acc = J' thetadot + g z = -A_M^-1 gamma + g z
        acc[r] = -(AMi[r, 0] * gam[0] + AMi[r, 1] * gam[1] + AMi[r, 2] * gam[2])
    acc[2] += p[P_G]
    mP, I1, glink, bth = p[P_MPLAT], p[P_I1], p[P_GLINK], p[P_BTHETA]
    rhs = thetaddot_out
    for r in range(3):                       # rhs = tau - h; M_theta = I1 I + m_P J^T J
        h = mP * (J[0, r] * acc[0] + J[1, r] * acc[1] + J[2, r] * acc[2])
        h += glink * ct[r] + bth * thetadot[r]
        rhs[r] = tau[r] - h
        for c in range(3):
            Mth[r, c] = mP * (J[0, r] * J[0, c] + J[1, r] * J[1, c] + J[2, r] * J[2, c])
        Mth[r, r] += I1
    if inv3(Mth, AMi) == 0.0:                # A_M^-1 no longer needed: reuse its rows
        return False
    r0, r1, r2 = rhs[0], rhs[1], rhs[2]
    for r in range(3):
        thetaddot_out[r] = AMi[r, 0] * r0 + AMi[r, 1] * r1 + AMi[r, 2] * r2
    return True


@njit(cache=True, error_model='numpy')
def forward_dynamics_kernel(p, theta, thetadot, tau, thetaddot_out):
    """Reduced forward dynamics: thetaddot_out [rad/s^2] from theta [rad], thetadot [rad/s] and
    joint torques tau [N m].  Returns False if the platform cannot be assembled (FK fails) or the
    pose is a direct singularity."""
    W = np.empty((WORK_ROWS, 3))
    return forward_dynamics_ws(p, theta, thetadot, tau, thetaddot_out, W)


def forward_dynamics(p, theta, thetadot, tau) -> np.ndarray:
    """thetaddot (3,) [rad/s^2] of the reduced model; raises RuntimeError if it cannot be formed."""
    out = np.empty(3)
    args = [np.ascontiguousarray(v, dtype=np.float64) for v in (theta, thetadot, tau)]
    if not forward_dynamics_kernel(p, *args, out):
        raise RuntimeError(f"forward dynamics undefined at theta = {args[0]} rad: the platform "
                           "cannot be assembled or sits on a direct singularity")
    return out


def forward_dynamics_kkt(p, q, qdot, tau, alpha: float = 20.0, beta: float = 20.0):
    """Full KKT form in q = [Mx, My, Mz, theta1..3] with Baumgarte stabilisation.

    Solves [M_q  -A^T; A  0] [q''; lambda] = [Q - G; -gamma - 2 alpha A q' - beta^2 Gamma]
    through the Schur complement (A M_q^-1 A^T) lambda = ..., M_q diagonal.
    alpha, beta [1/s].  Returns (qddot (6,) [m/s^2 | rad/s^2], lam (3,) [N/m]).
    """
    q = np.ascontiguousarray(q, dtype=np.float64)
    qdot = np.ascontiguousarray(qdot, dtype=np.float64)
    M, theta = q[:3].copy(), q[3:].copy()
    Mdot, thetadot = qdot[:3].copy(), qdot[3:].copy()
    AM, ath = np.empty((3, 3)), np.empty(3)
    constraint_jacobians(p, M, theta, AM, ath)
    A = np.hstack([AM, np.diag(ath)])
    gam, Gam = np.empty(3), np.empty(3)
    gamma_kernel(p, M, theta, Mdot, thetadot, gam)
    constraint_values(p, M, theta, Gam)
    mq = np.array([p[P_MPLAT]] * 3 + [p[P_I1]] * 3)
    Q = np.concatenate([np.zeros(3), np.asarray(tau, dtype=np.float64) - p[P_BTHETA] * thetadot])
    G = np.concatenate([[0.0, 0.0, p[P_MPLAT] * p[P_G]], p[P_GLINK] * np.cos(theta)])
    f = (Q - G) / mq
    rhs = -gam - 2.0 * alpha * (A @ qdot) - beta ** 2 * Gam
    S = (A / mq) @ A.T
    lam = np.linalg.solve(S, rhs - A @ f)
    qddot = f + (A.T @ lam) / mq
    return qddot, lam


def joint_motion(p, M, Mdot, Mddot):
    """First steps of Tsai's procedure: (theta, thetadot, thetaddot) (3,) each, by IK,
    thetadot = -A_theta^-1 A_M Mdot and thetaddot = -A_theta^-1 (A_M Mddot + gamma).
    Raises WorkspaceError if M is outside the workspace."""
    M = np.ascontiguousarray(M, dtype=np.float64)
    Mdot = np.ascontiguousarray(Mdot, dtype=np.float64)
    Mddot = np.ascontiguousarray(Mddot, dtype=np.float64)
    theta = inverse_kinematics(p, M)
    AM, ath = np.empty((3, 3)), np.empty(3)
    constraint_jacobians(p, M, theta, AM, ath)
    thetadot = -(AM @ Mdot) / ath
    gam = np.empty(3)
    gamma_kernel(p, M, theta, Mdot, thetadot, gam)
    thetaddot = -(AM @ Mddot + gam) / ath
    return theta, thetadot, thetaddot


def inverse_dynamics(p, M, Mdot, Mddot) -> np.ndarray:
    """Actuator torques tau (3,) [N m] for a platform motion (M [m], Mdot [m/s], Mddot [m/s^2]).

    Tsai's procedure: IK -> thetadot -> thetaddot -> lambda = A_M^-T m_P (Mddot + g z) ->
    tau_i = I_1 thetaddot_i + (m_a/2 + m_b) g l1 cos theta_i + b_theta thetadot_i
    - A_theta,ii lambda_i.
    """
    M = np.ascontiguousarray(M, dtype=np.float64)
    theta, thetadot, thetaddot = joint_motion(p, M, Mdot, Mddot)
    AM, ath = np.empty((3, 3)), np.empty(3)
    constraint_jacobians(p, M, theta, AM, ath)
    lam = np.linalg.solve(AM.T, p[P_MPLAT] * (np.asarray(Mddot, dtype=np.float64)
                                              + np.array([0.0, 0.0, p[P_G]])))
    return (p[P_I1] * thetaddot + p[P_GLINK] * np.cos(theta) + p[P_BTHETA] * thetadot
            - ath * lam)


def static_torques(p, M) -> np.ndarray:
    """Joint torques tau (3,) [N m] holding the platform at rest at M [m]:
    -A_theta^T lambda + link gravity, lambda = A_M^-T m_P g z."""
    z = np.zeros(3)
    return inverse_dynamics(p, M, z, z)


@njit(cache=True, error_model='numpy')
def _static_rows_kernel(p, M, theta, AM, ath):
    """IK and constraint Jacobians of every row of M (n, 3): theta (n, 3), AM (n, 3, 3),
    ath (n, 3); returns the first row whose IK fails (its 1-based limb in `limb`), or -1."""
    for k in range(M.shape[0]):
        err = ik_kernel(p, M[k], theta[k])
        if err != 0:
            return k, err
        constraint_jacobians(p, M[k], theta[k], AM[k], ath[k])
    return -1, 0


def static_torques_rows(p, M) -> np.ndarray:
    """`static_torques` of every row of M (n, 3) [m]: tau (n, 3) [N m], equal to the bit to the
    one-pose function (the same kernels, the same batched LAPACK solve, the same order of
    operations: at rest Mdot = thetadot = gamma = 0, so thetaddot = 0 and
    tau = (m_a/2 + m_b) g l1 cos theta - A_theta lambda). Raises WorkspaceError like it."""
    M = np.ascontiguousarray(np.atleast_2d(M), dtype=np.float64)
    n = M.shape[0]
    theta, ath = np.empty((n, 3)), np.empty((n, 3))
    AM = np.empty((n, 3, 3))
    k, _ = _static_rows_kernel(p, M, theta, AM, ath)
    if k >= 0:
        inverse_kinematics(p, M[k])           # raises the one-pose WorkspaceError
    # the one-pose path adds I_1 thetaddot and b_theta thetadot, both signed zeros here, which
    # leave every sum unchanged
    b = np.zeros((n, 3, 1))
    b[:, 2, 0] = p[P_MPLAT] * (0.0 + p[P_G])
    lam = np.linalg.solve(np.swapaxes(AM, 1, 2), b)[:, :, 0]
    return p[P_GLINK] * np.cos(theta) - ath * lam


def energy(p, theta, thetadot) -> float:
    """Total mechanical energy T + U [J] (U = 0 at z = 0 and theta = 0)."""
    theta = np.ascontiguousarray(theta, dtype=np.float64)
    thetadot = np.asarray(thetadot, dtype=np.float64)
    M = forward_kinematics(p, theta)
    AM, ath = np.empty((3, 3)), np.empty(3)
    constraint_jacobians(p, M, theta, AM, ath)
    Mdot = -np.linalg.solve(AM, ath * thetadot)
    T = 0.5 * p[P_MPLAT] * Mdot @ Mdot + 0.5 * p[P_I1] * thetadot @ thetadot
    U = p[P_MPLAT] * p[P_G] * M[2] + p[P_GLINK] * np.sum(np.sin(theta))
    return float(T + U)
