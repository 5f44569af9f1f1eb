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

from maryland_sim.base.config import P_A, P_B, P_BTHETA, P_G, P_GLINK, P_I1, P_L1, P_MPLAT
from maryland_sim.model.kinematics import (
    COS_PHI,
    SIN_PHI,
    constraint_jacobians,
    constraint_values,
    fk_scalar,
    forward_kinematics,
    gamma_kernel,
    ik_kernel,
    inverse_kinematics,
    limb_gamma,
    limb_jacobian_row,
)


@njit(cache=True, error_model='numpy', inline='always')
def _inv3_s(a00, a01, a02, a10, a11, a12, a20, a21, a22):
    """Inverse of a 3x3 matrix by its adjugate, on scalars: (det, the inverse's nine entries
    row by row); the entries are garbage if det is 0."""
    c00 = a11 * a22 - a12 * a21
    c01 = a12 * a20 - a10 * a22
    c02 = a10 * a21 - a11 * a20
    det = a00 * c00 + a01 * c01 + a02 * c02
    r = 1.0 / det if det != 0.0 else 0.0
    return (det, c00 * r, (a02 * a21 - a01 * a22) * r, (a01 * a12 - a02 * a11) * r,
            c01 * r, (a00 * a22 - a02 * a20) * r, (a02 * a10 - a00 * a12) * r,
            c02 * r, (a01 * a20 - a00 * a21) * r, (a00 * a11 - a01 * a10) * r)


@njit(cache=True, error_model='numpy', inline='always')
def forward_dynamics_scalar(p, ct0, ct1, ct2, st0, st1, st2, td0, td1, td2, tau0, tau1, tau2):
    """The reduced forward dynamics on scalars, without a branch: (ok, thetaddot_0..2)
    [rad/s^2] from ct_i = cos theta_i, st_i = sin theta_i, the joint rates td_i [rad/s] and the
    joint torques tau_i [N m]. ok is False (the accelerations garbage) when the platform cannot
    be assembled or the pose is a direct singularity.

    The one formula of the simulator's dynamics: `forward_dynamics_kernel` calls it for one
    case, `plant.step_lanes` for several side by side (branch-free, so that the loop over the
    cases vectorises). The per-limb terms are `kinematics.limb_jacobian_row` and
    `kinematics.limb_gamma`, the formulas of `constraint_jacobians` and `gamma_kernel`.
    """
    ok, mx, my, mz = fk_scalar(p, ct0, ct1, ct2, st0, st1, st2)
    a, b, l1 = p[P_A], p[P_B], p[P_L1]
    m00, m01, m02, at0 = limb_jacobian_row(a, b, l1, COS_PHI[0], SIN_PHI[0], ct0, st0, mx, my, mz)
    m10, m11, m12, at1 = limb_jacobian_row(a, b, l1, COS_PHI[1], SIN_PHI[1], ct1, st1, mx, my, mz)
    m20, m21, m22, at2 = limb_jacobian_row(a, b, l1, COS_PHI[2], SIN_PHI[2], ct2, st2, mx, my, mz)
    det, i00, i01, i02, i10, i11, i12, i20, i21, i22 = _inv3_s(m00, m01, m02, m10, m11, m12,
                                                                m20, m21, m22)
    ok = ok & (det != 0.0)
    # J = -A_M^-1 A_theta, Mdot = J thetadot
    j00, j01, j02 = -i00 * at0, -i01 * at1, -i02 * at2
    j10, j11, j12 = -i10 * at0, -i11 * at1, -i12 * at2
    j20, j21, j22 = -i20 * at0, -i21 * at1, -i22 * at2
    vmx = j00 * td0 + j01 * td1 + j02 * td2
    vmy = j10 * td0 + j11 * td1 + j12 * td2
    vmz = j20 * td0 + j21 * td1 + j22 * td2
    g0 = limb_gamma(a, b, l1, COS_PHI[0], SIN_PHI[0], ct0, st0, mx, my, mz, vmx, vmy, vmz, td0)
    g1 = limb_gamma(a, b, l1, COS_PHI[1], SIN_PHI[1], ct1, st1, mx, my, mz, vmx, vmy, vmz, td1)
    g2 = limb_gamma(a, b, l1, COS_PHI[2], SIN_PHI[2], ct2, st2, mx, my, mz, vmx, vmy, vmz, td2)
    # acc = J' thetadot + g z = -A_M^-1 gamma + g z
    acc0 = -(i00 * g0 + i01 * g1 + i02 * g2)
    acc1 = -(i10 * g0 + i11 * g1 + i12 * g2)
    acc2 = -(i20 * g0 + i21 * g1 + i22 * g2)
    acc2 += p[P_G]
    mP, I1, glink, bth = p[P_MPLAT], p[P_I1], p[P_GLINK], p[P_BTHETA]
    # rhs = tau - h; M_theta = I1 I + m_P J^T J
    h0 = mP * (j00 * acc0 + j10 * acc1 + j20 * acc2)
    h0 += glink * ct0 + bth * td0
    h1 = mP * (j01 * acc0 + j11 * acc1 + j21 * acc2)
    h1 += glink * ct1 + bth * td1
    h2 = mP * (j02 * acc0 + j12 * acc1 + j22 * acc2)
    h2 += glink * ct2 + bth * td2
    r0, r1, r2 = tau0 - h0, tau1 - h1, tau2 - h2
    t00 = mP * (j00 * j00 + j10 * j10 + j20 * j20)
    t01 = mP * (j00 * j01 + j10 * j11 + j20 * j21)
    t02 = mP * (j00 * j02 + j10 * j12 + j20 * j22)
    t10 = mP * (j01 * j00 + j11 * j10 + j21 * j20)
    t11 = mP * (j01 * j01 + j11 * j11 + j21 * j21)
    t12 = mP * (j01 * j02 + j11 * j12 + j21 * j22)
    t20 = mP * (j02 * j00 + j12 * j10 + j22 * j20)
    t21 = mP * (j02 * j01 + j12 * j11 + j22 * j21)
    t22 = mP * (j02 * j02 + j12 * j12 + j22 * j22)
    t00 += I1
    t11 += I1
    t22 += I1
    det, n00, n01, n02, n10, n11, n12, n20, n21, n22 = _inv3_s(t00, t01, t02, t10, t11, t12,
                                                                t20, t21, t22)
    ok = ok & (det != 0.0)
    return (ok, n00 * r0 + n01 * r1 + n02 * r2, n10 * r0 + n11 * r1 + n12 * r2,
            n20 * r0 + n21 * r1 + n22 * r2)


@njit(cache=True, error_model='numpy')
def forward_dynamics_kernel(p, theta, thetadot, tau, thetaddot_out):
    """Reduced forward dynamics: thetaddot_out [rad/s^2] from theta [rad], thetadot [rad/s] and
    joint torques tau [N m].  Returns False (thetaddot_out untouched) if the platform cannot be
    assembled (FK fails) or the pose is a direct singularity."""
    ok, a0, a1, a2 = forward_dynamics_scalar(
        p, math.cos(theta[0]), math.cos(theta[1]), math.cos(theta[2]),
        math.sin(theta[0]), math.sin(theta[1]), math.sin(theta[2]),
        thetadot[0], thetadot[1], thetadot[2], tau[0], tau[1], tau[2])
    if ok:
        thetaddot_out[0], thetaddot_out[1], thetaddot_out[2] = a0, a1, a2
    return ok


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
    -A_theta^T lambda + link gravity, lambda = A_M^-T m_P g z (`static_torques_rows` of one
    row). Raises WorkspaceError if M is outside the workspace."""
    return static_torques_rows(p, np.asarray(M, dtype=np.float64).reshape(1, 3))[0]


@njit(cache=True, error_model='numpy')
def _static_rows_kernel(p, M, out):
    """`static_torques` of every row of M (n, 3) into out (n, 3) [N m]; returns the first row
    whose IK fails, or -1. The 3x3 solve A_M^T lambda = m_P g z is written out (the adjugate,
    `_inv3_s`), so the figures do not depend on the CPU's LAPACK kernel."""
    theta, AM, ath = np.empty(3), np.empty((3, 3)), np.empty(3)
    gz = p[P_MPLAT] * (0.0 + p[P_G])
    for k in range(M.shape[0]):
        if ik_kernel(p, M[k], theta) != 0:
            return k
        constraint_jacobians(p, M[k], theta, AM, ath)
        # the inverse of A_M^T is the transpose of A_M's inverse: lambda_i = inv(A_M)[2, i] g z
        det, _, _, _, _, _, _, i20, i21, i22 = _inv3_s(AM[0, 0], AM[0, 1], AM[0, 2],
                                                       AM[1, 0], AM[1, 1], AM[1, 2],
                                                       AM[2, 0], AM[2, 1], AM[2, 2])
        lam = (i20 * gz, i21 * gz, i22 * gz)
        for i in range(3):
            out[k, i] = (p[P_GLINK] * math.cos(theta[i]) - ath[i] * lam[i]) if det != 0.0 \
                else math.nan
    return -1


def static_torques_rows(p, M) -> np.ndarray:
    """`static_torques` of every row of M (n, 3) [m]: tau (n, 3) [N m]. At rest Mdot = thetadot =
    gamma = 0, so thetaddot = 0 and tau = (m_a/2 + m_b) g l1 cos theta - A_theta lambda with
    lambda = A_M^-T m_P g z: the static case of `inverse_dynamics`, in one compiled kernel
    whose operations do not depend on the CPU (no LAPACK). NaN at a direct singularity; raises
    WorkspaceError like `inverse_kinematics` for a pose outside the workspace."""
    M = np.ascontiguousarray(np.atleast_2d(M), dtype=np.float64)
    out = np.empty((M.shape[0], 3))
    k = _static_rows_kernel(p, M, out)
    if k >= 0:
        inverse_kinematics(p, M[k])           # raises the one-pose WorkspaceError
    return out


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
