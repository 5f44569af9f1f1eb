"""Platform reference trajectories and the joint references derived from them (MODEL.md 5, 10).

`ReferenceTrajectory` gives M_ref(t) [m] with analytic first and second derivatives.  The joint
references theta_ref = IK(M_ref), thetadot_ref = -A_theta^-1 A_M Mdot_ref come from one compiled
path kernel that both the per-sample function (`joint_reference_at`) and the whole-run function
(`joint_reference_run`, the table the offline runner and the trajectory node both use) call, so
the two give bit-identical numbers at the same t_k = k * period.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from maryland_sim.base.config import Reference, Rig, Run
from maryland_sim.base.memory import check_fits
from maryland_sim.model.kinematics import (
    WorkspaceError,
    constraint_jacobians,
    joint_reference_sample,
    singularity_kernel,
    workspace_error_at,
)

KIND_PAPER, KIND_HOLD, KIND_SINUSOID, KIND_WAYPOINTS = 0, 1, 2, 3
KINDS = {"paper": KIND_PAPER, "hold": KIND_HOLD, "sinusoid": KIND_SINUSOID,
         "waypoints": KIND_WAYPOINTS}

# check_workspace's default margins on the dimensionless singularity measures of
# `kinematics.singularity_kernel` (1 at the home pose of the default rig, 0 at a singularity).
MIN_DET_AM_UNIT = 0.05
MIN_ATHETA_UNIT = 0.05


@njit(cache=True)
def _sample_one(kind, home, coef, wp_t, wp_d, t, M, Md, Mdd):
    """M_ref, its rate and acceleration at time t [s] into M, Md, Mdd (3,)."""
    for j in range(3):
        M[j] = home[j]
        Md[j] = 0.0
        Mdd[j] = 0.0
    if kind == KIND_PAPER:
        A, Ts = coef[0], coef[1]
        if 0.0 <= t < 3.0 * Ts:
            j = min(int(t // Ts), 2)
            tau = t - j * Ts
            w = 2.0 * math.pi / Ts
            M[j] += 0.5 * A * (1.0 - math.cos(w * tau))
            Md[j] = 0.5 * A * w * math.sin(w * tau)
            Mdd[j] = 0.5 * A * w * w * math.cos(w * tau)
    elif kind == KIND_HOLD:
        for j in range(3):
            M[j] += coef[j]
    elif kind == KIND_SINUSOID:
        for j in range(3):
            amp, w, ph = coef[j], 2.0 * math.pi * coef[3 + j], coef[6 + j]
            M[j] += amp * math.sin(w * t + ph)
            Md[j] = amp * w * math.cos(w * t + ph)
            Mdd[j] = -amp * w * w * math.sin(w * t + ph)
    else:                                    # waypoints, quintic blends, hold outside
        n = wp_t.shape[0]
        if t <= wp_t[0]:
            for j in range(3):
                M[j] += wp_d[0, j]
        elif t >= wp_t[n - 1]:
            for j in range(3):
                M[j] += wp_d[n - 1, j]
        else:
            k = 0
            while t >= wp_t[k + 1]:
                k += 1
            dt = wp_t[k + 1] - wp_t[k]
            s = (t - wp_t[k]) / dt
            q = s * s * s * (10.0 + s * (-15.0 + 6.0 * s))
            dq = 30.0 * s * s * (1.0 - s) * (1.0 - s) / dt
            ddq = 60.0 * s * (1.0 - s) * (1.0 - 2.0 * s) / (dt * dt)
            for j in range(3):
                step = wp_d[k + 1, j] - wp_d[k, j]
                M[j] += wp_d[k, j] + step * q
                Md[j] = step * dq
                Mdd[j] = step * ddq


@njit(cache=True)
def _sample_kernel(kind, home, coef, wp_t, wp_d, ts, M, Md, Mdd):
    for k in range(ts.shape[0]):
        _sample_one(kind, home, coef, wp_t, wp_d, ts[k], M[k], Md[k], Mdd[k])


@njit(cache=True)
def reference_path_kernel(p, kind, home, coef, wp_t, wp_d, ts, M, Md, Mdd, theta, thetadot):
    """Platform and joint references at each time of ts (n,) into the (n,3) outputs.

    Returns (index, limb) of the first sample outside the workspace, or (-1, 0).
    """
    for k in range(ts.shape[0]):
        _sample_one(kind, home, coef, wp_t, wp_d, ts[k], M[k], Md[k], Mdd[k])
        err = joint_reference_sample(p, M[k], Md[k], theta[k], thetadot[k])
        if err != 0:
            return k, err
    return -1, 0


class ReferenceTrajectory:
    """M_ref(t) about the rig's home pose, from a `config.Reference`.

    kinds: ``paper`` (MODEL.md 5: three out-and-back moves A(1 - cos(2 pi t/T_s))/2 in x, then y,
    then z, each T_s long; home before 0 and after 3 T_s), ``hold`` (home + offset), ``sinusoid``
    (home + sine_amplitude sin(2 pi sine_frequency t + sine_phase) per axis) and ``waypoints``
    (home-relative waypoints at waypoint_times joined by quintic blends with zero velocity and
    acceleration at each waypoint; the last one held).
    """

    def __init__(self, rig: Rig, reference_cfg: Reference):
        cfg = reference_cfg
        if cfg.kind not in KINDS:
            raise ValueError(f"reference kind {cfg.kind!r}: expected one of {', '.join(KINDS)}")
        self.kind = cfg.kind
        self.config = cfg
        self.home = np.asarray(rig.home, dtype=np.float64)
        self._kind = KINDS[cfg.kind]
        wp_t = np.zeros(1)
        wp_d = np.zeros((1, 3))
        if cfg.kind == "paper":
            coef = np.array([cfg.amplitude, cfg.segment_duration])
        elif cfg.kind == "hold":
            coef = np.asarray(cfg.offset, dtype=np.float64)
        elif cfg.kind == "sinusoid":
            coef = np.concatenate([np.asarray(v, dtype=np.float64) for v in
                                   (cfg.sine_amplitude, cfg.sine_frequency, cfg.sine_phase)])
        else:
            wp_t = np.asarray(cfg.waypoint_times, dtype=np.float64)
            wp_d = np.column_stack([np.asarray(v, dtype=np.float64) for v in
                                    (cfg.waypoint_x, cfg.waypoint_y, cfg.waypoint_z)])
            if wp_t.ndim != 1 or len(wp_t) < 2 or wp_d.shape != (len(wp_t), 3) or np.any(
                    np.diff(wp_t) <= 0.0):
                raise ValueError("waypoints: need at least two strictly increasing times and one "
                                 "x, y, z offset per time")
            coef = np.zeros(1)
        self._args = (self._kind, self.home, np.ascontiguousarray(coef),
                      np.ascontiguousarray(wp_t), np.ascontiguousarray(wp_d))

    @property
    def kernel_args(self) -> tuple:
        """(kind, home, coef, wp_t, wp_d): the leading arguments of `reference_path_kernel`."""
        return self._args

    def sample(self, t):
        """(M, Mdot, Mddot), each (n,3) [m], [m/s], [m/s^2], at times t (n,) or a scalar [s]."""
        ts = np.ascontiguousarray(np.atleast_1d(np.asarray(t, dtype=np.float64)))
        n = ts.shape[0]
        M, Md, Mdd = np.empty((n, 3)), np.empty((n, 3)), np.empty((n, 3))
        _sample_kernel(*self._args, ts, M, Md, Mdd)
        return M, Md, Mdd


def _path(p, traj: ReferenceTrajectory, ts: np.ndarray) -> dict:
    n = ts.shape[0]
    out = {name: np.empty((n, 3)) for name in
           ("M_ref", "Mdot_ref", "Mddot_ref", "theta_ref", "thetadot_ref")}
    k, limb = reference_path_kernel(p, *traj.kernel_args, ts, out["M_ref"], out["Mdot_ref"],
                                    out["Mddot_ref"], out["theta_ref"], out["thetadot_ref"])
    if k >= 0:
        raise workspace_error_at(p, out["M_ref"][k], limb, k, float(ts[k]))
    out["t"] = ts
    return out


def joint_reference_at(p, traj: ReferenceTrajectory, t: float) -> dict:
    """References at one time t [s]: dict(t, M_ref, Mdot_ref, Mddot_ref, theta_ref, thetadot_ref)
    with (3,) arrays [m, m/s, m/s^2, rad, rad/s].  Bit-identical to the row of
    `joint_reference_run` at the same t.  Raises WorkspaceError naming the time and limb."""
    out = _path(p, traj, np.array([float(t)]))
    res = {name: v[0] for name, v in out.items() if name != "t"}
    res["t"] = float(t)
    return res


def sample_times(run: Run) -> np.ndarray:
    """t_k = k * period [s] for k = 0 .. run.steps (run.steps + 1 samples)."""
    return np.arange(run.steps + 1, dtype=np.float64) * run.period


#: Floats per sample of the reference table: t, and M, its two rates, theta and its rate (3 each).
TABLE_FLOATS_PER_SAMPLE = 16


def check_table_size(run: Run, available: int | None = None) -> None:
    """Refuse a run whose reference table would not fit in memory (ConfigError naming why)."""
    n = run.steps + 1
    check_fits(n * TABLE_FLOATS_PER_SAMPLE * 8, "the reference table",
               f"run.duration {run.duration:g} s at run.period {run.period:g} s: {n:.4g} samples",
               available)


def joint_reference_run(rig: Rig, run: Run) -> dict:
    """The whole run's references at t_k = k * period, k = 0 .. run.steps:
    dict(t (n,), M_ref, Mdot_ref, Mddot_ref, theta_ref, thetadot_ref (n,3)).
    Raises WorkspaceError naming the first time and limb outside the workspace, and ConfigError
    when the table would not fit in memory (`check_table_size`)."""
    check_table_size(run)
    return _path(rig.vector(), ReferenceTrajectory(rig, run.reference), sample_times(run))


def _unit(v):
    n = np.linalg.norm(v)
    return v / n if n > 0.0 else v


def check_workspace(rig: Rig, run: Run, min_det_unit: float = MIN_DET_AM_UNIT,
                    min_atheta_unit: float = MIN_ATHETA_UNIT, ref: dict | None = None) -> dict:
    """Refuse a run before it starts if its reference leaves the workspace or comes near a
    singularity.

    Raises WorkspaceError naming the time and the limb.  Otherwise returns the smallest
    dimensionless measures met along the reference: dict(min_det_AM_unit, t_det, min_Atheta_unit,
    t_Atheta) (see `kinematics.singularity_kernel`). `ref`: the run's `joint_reference_run`, when
    the caller has it already.
    """
    ref = joint_reference_run(rig, run) if ref is None else ref
    return check_reference_table(rig.vector(), ref["t"], ref["M_ref"], ref["theta_ref"],
                                 min_det_unit, min_atheta_unit)


def check_reference_table(p: np.ndarray, t: np.ndarray, M_ref: np.ndarray,
                          theta_ref: np.ndarray, min_det_unit: float = MIN_DET_AM_UNIT,
                          min_atheta_unit: float = MIN_ATHETA_UNIT) -> dict:
    """`check_workspace` on reference rows: times t (n,) [s], platform poses M_ref and joint
    angles theta_ref (n, 3) [m, rad] of the rig `p`. Raises WorkspaceError naming the time and
    the limb; returns the smallest singularity measures met."""
    ref = {"M_ref": M_ref, "theta_ref": theta_ref}
    meas = np.empty((t.shape[0], 2))
    singularity_kernel(p, np.ascontiguousarray(M_ref), np.ascontiguousarray(theta_ref), meas)
    k_det = int(np.argmin(meas[:, 0]))
    k_ath = int(np.argmin(meas[:, 1]))
    if meas[k_det, 0] < min_det_unit:
        M, th = ref["M_ref"][k_det], ref["theta_ref"][k_det]
        AM, ath = np.empty((3, 3)), np.empty(3)
        constraint_jacobians(p, M, th, AM, ath)
        rods = AM / np.linalg.norm(AM, axis=1, keepdims=True)
        # the limb whose rod lies closest to the plane of the other two
        off_plane = [abs(rods[i] @ _unit(np.cross(rods[(i + 1) % 3], rods[(i + 2) % 3])))
                     for i in range(3)]
        limb = int(np.argmin(off_plane)) + 1
        raise WorkspaceError(
            f"reference at t = {t[k_det]:.6g} s (sample {k_det}): M = ({M[0]:.6g}, {M[1]:.6g}, "
            f"{M[2]:.6g}) m is near or beyond a direct singularity (det A_M / (2 l2)^3 = "
            f"{meas[k_det, 0]:.3g} < {min_det_unit}); limb {limb}'s rod is nearly in the plane "
            f"of the other two",
            limb=limb, point=M, index=k_det, time=float(t[k_det]))
    if meas[k_ath, 1] < min_atheta_unit:
        M, th = ref["M_ref"][k_ath], ref["theta_ref"][k_ath]
        AM, ath = np.empty((3, 3)), np.empty(3)
        constraint_jacobians(p, M, th, AM, ath)
        limb = int(np.argmin(np.abs(ath))) + 1
        raise WorkspaceError(
            f"reference at t = {t[k_ath]:.6g} s (sample {k_ath}): limb {limb} at M = "
            f"({M[0]:.6g}, {M[1]:.6g}, {M[2]:.6g}) m is near an inverse singularity (the edge of "
            f"its workspace: |A_theta| / (2 l1 l2) = {meas[k_ath, 1]:.3g} < {min_atheta_unit})",
            limb=limb, point=M, index=k_ath, time=float(t[k_ath]))
    return dict(min_det_AM_unit=float(meas[k_det, 0]), t_det=float(t[k_det]),
                min_Atheta_unit=float(meas[k_ath, 1]), t_Atheta=float(t[k_ath]))
