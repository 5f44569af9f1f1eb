"""Kinematics of the Maryland manipulator with a1 = a2 = 0 (MODEL.md section 1).

Frames and symbols follow MODEL.md: base frame O-xyz with z up towards the platform, limb i at
phi_i = 0, 120, 240 deg, actuated angle theta_i [rad] of the input link from u_i towards +z,
platform centre M [m].  Each limb's constraint is Gamma_i = |W_i - V_i|^2 - l2^2 = 0 [m^2].

The `*_kernel` functions and `constraint_jacobians` are numba kernels on the hot path: they take
the parameter vector `p` of `Rig.vector()`, write into caller-owned output arrays and never
allocate.  The plain-Python functions below them wrap the kernels, allocate their outputs and turn
failures into `WorkspaceError`.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from maryland_control import kernel_cache  # noqa: F401  (before any kernel is compiled)
from maryland_sim.base.config import P_A, P_B, P_L1, P_L2

# Limb directions u_i = (cos phi_i, sin phi_i, 0) with phi_i = 0, 120, 240 deg, written exactly so
# that the three limbs are symmetric to the last bit (cos 120 deg = -1/2, sin 120 deg = sqrt(3)/2).
_S3 = 0.8660254037844386
COS_PHI = (1.0, -0.5, -0.5)
SIN_PHI = (0.0, _S3, -_S3)


class WorkspaceError(ValueError):
    """A platform point or joint configuration the manipulator cannot take.

    The message names the limb, the point and why; the attributes carry the same facts.
    """

    def __init__(self, message: str, limb: int = 0, point=None, index: int | None = None,
                 time: float | None = None):
        super().__init__(message)
        self.limb = limb
        self.point = None if point is None else tuple(float(v) for v in point)
        self.index = index
        self.time = time


# --------------------------------------------------------------------------------------------
# numba kernels (no allocation)
# --------------------------------------------------------------------------------------------
@njit(cache=True, error_model='numpy')
def ik_kernel(p, M, theta_out):
    """Closed-form inverse kinematics, knee-out branch.  M [m] -> theta_out [rad], in (-pi, pi].

    Returns 0 on success, else the 1-based limb that cannot reach M (theta_out then holds the
    limbs solved before it).  Never produces a NaN for a finite M.
    """
    a, b, l1, l2 = p[P_A], p[P_B], p[P_L1], p[P_L2]
    for i in range(3):
        c, s = COS_PHI[i], SIN_PHI[i]
        cx = M[0] * c + M[1] * s + b - a
        cy = -M[0] * s + M[1] * c
        cz = M[2]
        rho = math.sqrt(cx * cx + cz * cz)
        k = (cx * cx + cy * cy + cz * cz + l1 * l1 - l2 * l2) / (2.0 * l1)
        if not (abs(k) <= rho and rho > 0.0):      # also rejects NaN
            return i + 1
        th = math.atan2(cz, cx) - math.acos(min(1.0, k / rho))
        if th <= -math.pi:
            th += 2.0 * math.pi
        theta_out[i] = th
    return 0


@njit(cache=True, error_model='numpy', inline='always')
def fk_scalar(p, ct0, ct1, ct2, st0, st1, st2):
    """Forward kinematics on scalars, without a branch: (ok, Mx, My, Mz) [m] from
    ct_i = cos theta_i, st_i = sin theta_i. When ok is False (the spheres do not meet, the
    centres are collinear or the input is not finite) the position is garbage. The one formula
    of `fk_kernel` and of the dynamics; branch-free so that a loop over cases (SIMD lanes,
    `plant.step_lanes`) vectorises."""
    a, b, l1, l2 = p[P_A], p[P_B], p[P_L1], p[P_L2]
    # sphere centres P_i = (a - b + l1 cos theta_i) u_i + l1 sin theta_i z
    r0, r1, r2 = a - b + l1 * ct0, a - b + l1 * ct1, a - b + l1 * ct2
    x0, y0, z0 = r0 * COS_PHI[0], r0 * SIN_PHI[0], l1 * st0
    x1, y1, z1 = r1 * COS_PHI[1], r1 * SIN_PHI[1], l1 * st1
    x2, y2, z2 = r2 * COS_PHI[2], r2 * SIN_PHI[2], l1 * st2
    # circumcentre of the centres: C = P2 + ((|e|^2 f - |f|^2 e) x (e x f)) / (2 |e x f|^2)
    ex, ey, ez = x0 - x2, y0 - y2, z0 - z2
    fx, fy, fz = x1 - x2, y1 - y2, z1 - z2
    nx = ey * fz - ez * fy
    ny = ez * fx - ex * fz
    nz = ex * fy - ey * fx
    n2 = nx * nx + ny * ny + nz * nz
    e2 = ex * ex + ey * ey + ez * ez
    f2 = fx * fx + fy * fy + fz * fz
    ok = (n2 > 1e-24 * (e2 * f2)) & (n2 > 0.0)
    wx, wy, wz = e2 * fx - f2 * ex, e2 * fy - f2 * ey, e2 * fz - f2 * ez
    inv = 0.5 / n2
    ox = (wy * nz - wz * ny) * inv
    oy = (wz * nx - wx * nz) * inv
    oz = (wx * ny - wy * nx) * inv
    h2 = l2 * l2 - (ox * ox + oy * oy + oz * oz)     # squared distance from the plane of centres
    ok = ok & (h2 >= 0.0)
    h = math.sqrt((h2 if h2 >= 0.0 else 0.0) / n2)
    h = -h if nz < 0.0 else h
    return ok, x2 + ox + h * nx, y2 + oy + h * ny, z2 + oz + h * nz


@njit(cache=True, error_model='numpy')
def fk_kernel(p, theta, M_out):
    """Forward kinematics: intersection of the three spheres of radius l2 centred at
    P_i = V_i(theta_i) - b u_i, the root with the larger z.  theta [rad] -> M_out [m].

    Returns False (M_out untouched) when the spheres do not intersect, the centres are collinear
    or the input is not finite.
    """
    ok, mx, my, mz = fk_scalar(p, math.cos(theta[0]), math.cos(theta[1]), math.cos(theta[2]),
                               math.sin(theta[0]), math.sin(theta[1]), math.sin(theta[2]))
    if ok:
        M_out[0], M_out[1], M_out[2] = mx, my, mz
    return ok


@njit(cache=True, error_model='numpy', inline='always')
def limb_jacobian_row(a, b, l1, c, s, cti, sti, mx, my, mz):
    """Row i of A_M and the diagonal entry A_theta,ii of limb i (base direction (c, s),
    cos/sin of its joint angle cti, sti) at M = (mx, my, mz), on scalars: (AM_i0, AM_i1, AM_i2,
    Atheta_ii). The one formula of `jacobians_cs` and the dynamics' scalar path."""
    r = b - a - l1 * cti
    cx = mx * c + my * s + b - a
    return (2.0 * (mx + r * c), 2.0 * (my + r * s), 2.0 * (mz - l1 * sti),
            2.0 * l1 * (cx * sti - mz * cti))


@njit(cache=True, error_model='numpy', inline='always')
def limb_gamma(a, b, l1, c, s, cti, sti, mx, my, mz, vmx, vmy, vmz, tdi):
    """gamma_i of limb i at M = (mx, my, mz), Mdot = (vmx, vmy, vmz) and joint rate tdi, on
    scalars: the one formula of `gamma_cs` and the dynamics' scalar path."""
    r = b - a - l1 * cti
    dx, dy, dz = mx + r * c, my + r * s, mz - l1 * sti
    w = l1 * tdi
    vx, vy, vz = vmx + w * sti * c, vmy + w * sti * s, vmz - w * cti
    d_f = dx * cti * c + dy * cti * s + dz * sti
    return 2.0 * (vx * vx + vy * vy + vz * vz) + 2.0 * l1 * tdi ** 2 * d_f


@njit(cache=True, error_model='numpy', inline='always')
def jacobians_cs(p, M, ct, st, AM_out, Atheta_out):
    """`constraint_jacobians` from ct_i = cos theta_i, st_i = sin theta_i."""
    a, b, l1 = p[P_A], p[P_B], p[P_L1]
    for i in range(3):
        (AM_out[i, 0], AM_out[i, 1], AM_out[i, 2],
         Atheta_out[i]) = limb_jacobian_row(a, b, l1, COS_PHI[i], SIN_PHI[i], ct[i], st[i],
                                            M[0], M[1], M[2])


@njit(cache=True, error_model='numpy')
def constraint_jacobians(p, M, theta, AM_out, Atheta_out):
    """A = dGamma/dq = [A_M | A_theta] at (M [m], theta [rad]).

    AM_out (3,3): row i = 2 d_i^T, d_i = W_i - V_i [m].  Atheta_out (3,): the diagonal of A_theta,
    2 l1 (c_xi sin theta_i - M_z cos theta_i) [m^2/rad].
    """
    ct = (math.cos(theta[0]), math.cos(theta[1]), math.cos(theta[2]))
    st = (math.sin(theta[0]), math.sin(theta[1]), math.sin(theta[2]))
    jacobians_cs(p, M, ct, st, AM_out, Atheta_out)


@njit(cache=True, error_model='numpy', inline='always')
def gamma_cs(p, M, ct, st, Mdot, thetadot, out):
    """`gamma_kernel` from ct_i = cos theta_i, st_i = sin theta_i."""
    a, b, l1 = p[P_A], p[P_B], p[P_L1]
    for i in range(3):
        out[i] = limb_gamma(a, b, l1, COS_PHI[i], SIN_PHI[i], ct[i], st[i], M[0], M[1], M[2],
                            Mdot[0], Mdot[1], Mdot[2], thetadot[i])


@njit(cache=True, error_model='numpy')
def gamma_kernel(p, M, theta, Mdot, thetadot, out):
    """Velocity-product term gamma (3,) [m^2/s^2] so that Gamma'' = A q'' + gamma.

    gamma_i = 2 |d_i'|^2 + 2 l1 thetadot_i^2 (d_i . f_i), d_i' = M' + l1 thetadot_i e_i.
    Valid on any path q(t), consistent with the constraints or not.
    """
    ct = (math.cos(theta[0]), math.cos(theta[1]), math.cos(theta[2]))
    st = (math.sin(theta[0]), math.sin(theta[1]), math.sin(theta[2]))
    gamma_cs(p, M, ct, st, Mdot, thetadot, out)


@njit(cache=True, error_model='numpy')
def constraint_values(p, M, theta, out):
    """Gamma_i = |W_i - V_i|^2 - l2^2 [m^2] (zero on a consistent configuration)."""
    a, b, l1, l2 = p[P_A], p[P_B], p[P_L1], p[P_L2]
    for i in range(3):
        c, s = COS_PHI[i], SIN_PHI[i]
        ct, st = math.cos(theta[i]), math.sin(theta[i])
        r = b - a - l1 * ct
        dx, dy, dz = M[0] + r * c, M[1] + r * s, M[2] - l1 * st
        out[i] = dx * dx + dy * dy + dz * dz - l2 * l2


@njit(cache=True, error_model='numpy')
def joint_reference_sample(p, M, Mdot, theta_out, thetadot_out):
    """One reference sample: theta = IK(M) [rad], thetadot = -A_theta^-1 A_M Mdot [rad/s].

    Returns 0, or the 1-based limb that cannot reach M or sits on an inverse singularity
    (A_theta,ii = 0).  The per-sample and vectorised reference paths both call this kernel.
    """
    err = ik_kernel(p, M, theta_out)
    if err != 0:
        return err
    a, b, l1 = p[P_A], p[P_B], p[P_L1]
    for i in range(3):
        c, s = COS_PHI[i], SIN_PHI[i]
        ct, st = math.cos(theta_out[i]), math.sin(theta_out[i])
        r = b - a - l1 * ct
        dx, dy, dz = M[0] + r * c, M[1] + r * s, M[2] - l1 * st
        cx = M[0] * c + M[1] * s + b - a
        ath = 2.0 * l1 * (cx * st - M[2] * ct)
        if ath == 0.0:
            return i + 1
        thetadot_out[i] = -2.0 * (dx * Mdot[0] + dy * Mdot[1] + dz * Mdot[2]) / ath
    return 0


@njit(cache=True, error_model='numpy')
def joint_reference_kernel(p, M, Mdot, theta_out, thetadot_out):
    """`joint_reference_sample` over rows of M, Mdot (n,3).  Returns (index, limb) of the first
    failing sample, or (-1, 0)."""
    for k in range(M.shape[0]):
        err = joint_reference_sample(p, M[k], Mdot[k], theta_out[k], thetadot_out[k])
        if err != 0:
            return k, err
    return -1, 0


@njit(cache=True, error_model='numpy')
def singularity_kernel(p, M, theta, out):
    """Dimensionless distances from singularity for rows of M, theta (n,3) -> out (n,2):
    out[:,0] = det(A_M) / (2 l2)^3 (triple product of the unit rod directions, 0 = direct
    singularity, negative = past one), out[:,1] = min_i |A_theta,ii| / (2 l1 l2) (0 = inverse
    singularity)."""
    l1, l2 = p[P_L1], p[P_L2]
    AM = np.empty((3, 3))
    ath = np.empty(3)
    for k in range(M.shape[0]):
        constraint_jacobians(p, M[k], theta[k], AM, ath)
        det = (AM[0, 0] * (AM[1, 1] * AM[2, 2] - AM[1, 2] * AM[2, 1])
               - AM[0, 1] * (AM[1, 0] * AM[2, 2] - AM[1, 2] * AM[2, 0])
               + AM[0, 2] * (AM[1, 0] * AM[2, 1] - AM[1, 1] * AM[2, 0]))
        out[k, 0] = det / (2.0 * l2) ** 3
        out[k, 1] = min(abs(ath[0]), min(abs(ath[1]), abs(ath[2]))) / (2.0 * l1 * l2)


# --------------------------------------------------------------------------------------------
# Python API
# --------------------------------------------------------------------------------------------
def _fmt(v) -> str:
    return "(" + ", ".join(f"{float(x):.6g}" for x in v) + ") m"


def _unreachable(p, M, limb: int) -> str:
    """Why limb `limb` cannot reach M (for messages)."""
    i = limb - 1
    a, b, l1, l2 = p[P_A], p[P_B], p[P_L1], p[P_L2]
    c, s = COS_PHI[i], SIN_PHI[i]
    cx = M[0] * c + M[1] * s + b - a
    cy = -M[0] * s + M[1] * c
    cz = M[2]
    if not np.all(np.isfinite(M)):
        return "the point is not finite"
    if abs(cy) >= l2:
        return (f"the point is {abs(cy):.4g} m off the limb's plane, more than the rod "
                f"length l2 = {l2:.4g} m")
    reach = math.hypot(cx, cz)
    rod = math.sqrt(l2 * l2 - cy * cy)
    return (f"outside the workspace: the limb spans [{abs(l1 - rod):.4g}, {l1 + rod:.4g}] m in "
            f"its plane, the point needs {reach:.4g} m")


def inverse_kinematics(p, M) -> np.ndarray:
    """Actuated angles theta (3,) [rad] placing the platform centre at M (3,) [m].

    Raises WorkspaceError naming the limb that cannot reach M.
    """
    M = np.ascontiguousarray(M, dtype=np.float64)
    theta = np.empty(3)
    err = ik_kernel(p, M, theta)
    if err:
        raise WorkspaceError(f"limb {err} cannot reach M = {_fmt(M)}: {_unreachable(p, M, err)}",
                             limb=err, point=M)
    return theta


def platform_positions(p: np.ndarray, theta: np.ndarray) -> np.ndarray:
    """Platform centre M (n, 3) [m] by forward kinematics of joint angles theta (n, 3) [rad];
    NaN rows where the rods cannot be assembled."""
    out = np.full((theta.shape[0], 3), np.nan)
    _fk_rows(p, np.ascontiguousarray(theta, dtype=np.float64), out)
    return out


@njit(cache=True, error_model='numpy')
def _fk_rows(p, theta, out):
    M = np.empty(3)
    for k in range(theta.shape[0]):
        if fk_kernel(p, theta[k], M):
            out[k, :] = M


def forward_kinematics(p, theta) -> np.ndarray:
    """Platform centre M (3,) [m] for actuated angles theta (3,) [rad] (upper assembly).

    Raises WorkspaceError when the rods cannot be assembled.
    """
    theta = np.ascontiguousarray(theta, dtype=np.float64)
    M = np.empty(3)
    if not fk_kernel(p, theta, M):
        raise WorkspaceError(
            f"the platform cannot be assembled at theta = ({', '.join(f'{t:.6g}' for t in theta)})"
            f" rad: the three rod spheres of radius l2 = {p[P_L2]:.4g} m do not meet",
            limb=0, point=theta)
    return M


def _jacobians(p, M, theta):
    AM, ath = np.empty((3, 3)), np.empty(3)
    constraint_jacobians(p, np.ascontiguousarray(M, dtype=np.float64),
                         np.ascontiguousarray(theta, dtype=np.float64), AM, ath)
    return AM, ath


def platform_jacobian(p, M, theta) -> np.ndarray:
    """J (3,3) [m/rad] with Mdot = J thetadot, J = -A_M^-1 A_theta."""
    AM, ath = _jacobians(p, M, theta)
    return -np.linalg.solve(AM, np.diag(ath))


def joint_rates(p, M, theta, Mdot) -> np.ndarray:
    """thetadot (3,) [rad/s] = -A_theta^-1 A_M Mdot for a platform velocity Mdot [m/s]."""
    AM, ath = _jacobians(p, M, theta)
    return -(AM @ np.asarray(Mdot, dtype=np.float64)) / ath


def singularity_measures(p, M, theta) -> dict:
    """How far (M, theta) is from a singularity.

    det_AM [m^3]: det A_M (0 = direct singularity); min_Atheta [m^2/rad]: min |A_theta,ii|
    (0 = inverse singularity); cond_J: 2-norm condition number of J; det_AM_unit and
    min_Atheta_unit: the same two made dimensionless by (2 l2)^3 and 2 l1 l2 (det_AM_unit is in
    [-1, 1], positive on the assembly of the home pose; min_Atheta_unit in [0, 1]).
    """
    AM, ath = _jacobians(p, M, theta)
    det = float(np.linalg.det(AM))
    min_ath = float(np.min(np.abs(ath)))
    if det == 0.0 or min_ath == 0.0:
        cond = math.inf
    else:
        cond = float(np.linalg.cond(-np.linalg.solve(AM, np.diag(ath))))
    return dict(det_AM=det, min_Atheta=min_ath, cond_J=cond,
                det_AM_unit=det / (2.0 * p[P_L2]) ** 3,
                min_Atheta_unit=min_ath / (2.0 * p[P_L1] * p[P_L2]))


def passive_angles(p, M, theta):
    """Passive joint angles for display: (theta2 (3,), theta3 (3,)) [rad].

    theta3_i = arccos(c_yi / l2) (rod direction against the limb plane normal); theta2_i is the
    angle of the rod's in-plane projection measured from the input link, in (-pi, pi].
    """
    M = np.asarray(M, dtype=np.float64)
    theta = np.asarray(theta, dtype=np.float64)
    a, b, l1, l2 = p[P_A], p[P_B], p[P_L1], p[P_L2]
    c, s = np.array(COS_PHI), np.array(SIN_PHI)
    cx = M[0] * c + M[1] * s + b - a
    cy = -M[0] * s + M[1] * c
    cz = M[2]
    theta3 = np.arccos(np.clip(cy / l2, -1.0, 1.0))
    theta2 = np.arctan2(cz - l1 * np.sin(theta), cx - l1 * np.cos(theta)) - theta
    theta2 = (theta2 + np.pi) % (2.0 * np.pi) - np.pi
    return theta2, theta3


def rig_points(p, M, theta) -> dict[str, np.ndarray]:
    """The rig's joint positions [m] in the base frame, for pictures (markers, animations).

    For platform centre M (3,) and actuated angles theta (3,) [rad]: ``U`` (3, 3) the actuated
    joints on the base, ``V`` (3, 3) the elbows (input link ends), ``W`` (3, 3) the platform
    joints, one row per limb, and ``M`` (3,). Consistent poses (M = FK(theta)) close every rod:
    |W_i - V_i| = l2.
    """
    M = np.asarray(M, dtype=np.float64)
    theta = np.asarray(theta, dtype=np.float64)
    a, b, l1 = p[P_A], p[P_B], p[P_L1]
    u = np.stack([np.array(COS_PHI), np.array(SIN_PHI), np.zeros(3)], axis=1)   # (3, 3) rows u_i
    z = np.array([0.0, 0.0, 1.0])
    U = a * u
    V = (a + l1 * np.cos(theta))[:, None] * u + (l1 * np.sin(theta))[:, None] * z
    W = M[None, :] + b * u
    return {"U": U, "V": V, "W": W, "M": M.copy()}


def joint_reference(p, M_ref, Mdot_ref, t=None):
    """Joint references for a platform path: theta_ref = IK(M_ref), thetadot_ref =
    -A_theta^-1 A_M Mdot_ref, each (n,3) [rad], [rad/s], from M_ref, Mdot_ref (n,3) [m], [m/s].

    Raises WorkspaceError naming the first failing sample (and its time if `t` (n,) is given).
    """
    M_ref = np.ascontiguousarray(np.atleast_2d(M_ref), dtype=np.float64)
    Mdot_ref = np.ascontiguousarray(np.atleast_2d(Mdot_ref), dtype=np.float64)
    if M_ref.shape != Mdot_ref.shape or M_ref.shape[1] != 3:
        raise ValueError(f"M_ref and Mdot_ref must both be (n, 3), got {M_ref.shape} and "
                         f"{Mdot_ref.shape}")
    theta, thetadot = np.empty_like(M_ref), np.empty_like(M_ref)
    k, limb = joint_reference_kernel(p, M_ref, Mdot_ref, theta, thetadot)
    if k >= 0:
        raise workspace_error_at(p, M_ref[k], limb, k, None if t is None else float(t[k]))
    return theta, thetadot


def workspace_error_at(p, M, limb: int, index: int, time: float | None) -> WorkspaceError:
    """The WorkspaceError for reference sample `index` (at `time` [s]) failing on `limb`."""
    where = f"sample {index}" if time is None else f"t = {time:.6g} s (sample {index})"
    M = np.asarray(M, dtype=np.float64)
    theta = np.empty(3)
    if ik_kernel(p, M, theta) == 0:
        why = "an inverse singularity (A_theta = 0)"
    else:
        why = _unreachable(p, M, limb)
    return WorkspaceError(f"reference at {where}: limb {limb} cannot reach M = {_fmt(M)}: {why}",
                          limb=limb, point=M, index=index, time=time)
