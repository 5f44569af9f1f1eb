"""References sent from outside the rig (joint trajectories, platform targets) and the
reference rows they give.

A `JointPath` is what a `trajectory_msgs/JointTrajectory` says about the three actuated joints:
the sim time its `time_from_start` counts from, and waypoints (time [s] from that start,
angles [rad], optionally rates [rad/s]). `follow_joint_path` turns it into reference rows
(theta_ref, thetadot_ref) from a first step on, as ros2_control's joint_trajectory_controller
samples a trajectory:

- from the reference's own state at the first step to the first waypoint, and between
  waypoints, a cubic Hermite segment when the waypoints give rates, a straight line when they
  give only angles (its rate is the line's slope);
- after the last waypoint, its angles held at rest.

A platform path (`moved_along`) moves the platform centre from the reference's pose at the
first step through points at stated times, in straight lines with the reference's quintic
blend (zero rate and acceleration at each point), the last one held; a target
(`moved_to_target`) is a path of one point. The joints follow through the same inverse
kinematics as every reference.

A new path or target replaces the reference from its first step on. The offline runner and the
trajectory node call the same function on the same rows, so they follow a path alike;
`check_joint_path` refuses a path that leaves the workspace or comes near a singularity before
anything moves, naming the time and the limb.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from maryland_sim.model.kinematics import WorkspaceError, platform_positions, workspace_error_at
from maryland_sim.model.references import (
    KIND_WAYPOINTS,
    check_reference_table,
    reference_path_kernel,
)

#: The most waypoints a path may have.
MAX_WAYPOINTS = 10000


class JointPathRejected(ValueError):
    """A joint path the rig cannot follow; the message says why."""


@dataclass(frozen=True)
class JointPath:
    """Waypoints of the three actuated joints from `start` [s, sim time]: `times` (n,) [s from
    start, increasing], `angles` (n, 3) [rad], `rates` (n, 3) [rad/s] or None (straight lines)."""

    start: float
    times: np.ndarray
    angles: np.ndarray
    rates: np.ndarray | None = None

    def first_step(self, period: float) -> int:
        """The first control step at or after `start` (t_k = k T >= start)."""
        return max(0, math.ceil(self.start / period - 1e-9))


def joint_path_fault(path: JointPath) -> str:
    """Why `path` cannot be followed ('' when it can): the words for a rejection."""
    n = path.times.shape[0]
    if n == 0:
        return "it has no points"
    if n > MAX_WAYPOINTS:
        return f"it has {n} points, more than {MAX_WAYPOINTS}"
    if not math.isfinite(path.start) or path.start < 0.0:
        return f"its start {path.start} s is not a sim time >= 0"
    if path.angles.shape != (n, 3) or (path.rates is not None and path.rates.shape != (n, 3)):
        return "each point needs the three joints' positions (and velocities, if any)"
    values = [path.times, path.angles] + ([path.rates] if path.rates is not None else [])
    if not all(np.all(np.isfinite(v)) for v in values):
        return "a time, position or velocity is not finite"
    if path.times[0] < 0.0 or np.any(np.diff(path.times) <= 0.0):
        return "the points' time_from_start must be >= 0 and strictly increasing"
    return ""


def follow_joint_path(path: JointPath, t: np.ndarray, theta_ref: np.ndarray,
                      thetadot_ref: np.ndarray, first: int) -> None:
    """Rewrite the reference rows k >= `first` of theta_ref, thetadot_ref (n, 3) [rad, rad/s]
    at the sample times t (n,) [s] with `path`, starting from row `first`'s own state."""
    if first >= t.shape[0]:
        return
    times = np.concatenate(([0.0], path.times))
    angles = np.vstack((theta_ref[first], path.angles))
    if path.rates is not None:
        rates = np.vstack((thetadot_ref[first], path.rates))
    tau = t[first:] - path.start
    seg = np.clip(np.searchsorted(times, tau, side="right") - 1, 0, times.shape[0] - 2)
    after = tau >= times[-1]
    t0, t1 = times[seg], times[seg + 1]
    h = (t1 - t0)[:, None]
    s = np.clip((tau - t0) / np.where(t1 > t0, t1 - t0, 1.0), 0.0, 1.0)[:, None]
    p0, p1 = angles[seg], angles[seg + 1]
    if path.rates is None:
        pos = p0 + s * (p1 - p0)
        vel = np.where(h > 0.0, (p1 - p0) / np.where(h > 0.0, h, 1.0), 0.0)
    else:
        v0, v1 = rates[seg], rates[seg + 1]
        s2, s3 = s * s, s * s * s
        pos = ((2 * s3 - 3 * s2 + 1) * p0 + (s3 - 2 * s2 + s) * h * v0
               + (-2 * s3 + 3 * s2) * p1 + (s3 - s2) * h * v1)
        vel = np.where(h > 0.0, ((6 * s2 - 6 * s) * p0 + (3 * s2 - 4 * s + 1) * h * v0
                                 + (-6 * s2 + 6 * s) * p1 + (3 * s2 - 2 * s) * h * v1)
                       / np.where(h > 0.0, h, 1.0), 0.0)
    pos[after] = angles[-1]
    vel[after] = 0.0
    theta_ref[first:] = pos
    thetadot_ref[first:] = vel


def followed_reference(p: np.ndarray, path: JointPath, period: float, t: np.ndarray,
                       theta_ref: np.ndarray, thetadot_ref: np.ndarray,
                       M_ref: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """The reference rows (theta_ref, thetadot_ref, M_ref, first step) with `path` followed from
    its first step on; the rows given are left as they are. Raises JointPathRejected for a
    malformed path and WorkspaceError for one the rig cannot take."""
    fault = joint_path_fault(path)
    if fault:
        raise JointPathRejected(fault)
    first = path.first_step(period)
    theta, thetadot, M = theta_ref.copy(), thetadot_ref.copy(), M_ref.copy()
    follow_joint_path(path, t, theta, thetadot, first)
    check_joint_path(p, t, theta, M, first)
    return theta, thetadot, M, first


def check_joint_path(p: np.ndarray, t: np.ndarray, theta_ref: np.ndarray, M_ref: np.ndarray,
                     first: int) -> None:
    """Set the platform poses M_ref (n, 3) [m] of the reference rows k >= `first` from their
    joint angles theta_ref (n, 3) [rad] at times t (n,) [s]; raises WorkspaceError naming the
    first time the rods cannot be assembled, or the time and limb near a singularity
    (`references.check_reference_table`'s margins)."""
    M_ref[first:] = platform_positions(p, theta_ref[first:])
    bad = np.flatnonzero(~np.all(np.isfinite(M_ref[first:]), axis=1))
    if bad.size:
        k = first + int(bad[0])
        th = theta_ref[k]
        raise WorkspaceError(
            f"reference at t = {t[k]:.6g} s (sample {k}): joint angles ({th[0]:.6g}, "
            f"{th[1]:.6g}, {th[2]:.6g}) rad place no platform (the rods cannot be assembled)",
            limb=0, point=None, index=k, time=float(t[k]))
    check_reference_table(p, t, M_ref, theta_ref)


def moved_to_target(p: np.ndarray, target: np.ndarray, start: float, duration: float,
                    period: float, t: np.ndarray, theta_ref: np.ndarray,
                    thetadot_ref: np.ndarray,
                    M_ref: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """`moved_along` one point: the platform to `target` (3,) [m] from sim time `start` over
    `duration` [s], then held."""
    return moved_along(p, np.asarray(target, dtype=np.float64)[None, :],
                       np.array([duration], dtype=np.float64), start, period, t, theta_ref,
                       thetadot_ref, M_ref)


def moved_along(p: np.ndarray, points: np.ndarray, times: np.ndarray, start: float,
                period: float, t: np.ndarray, theta_ref: np.ndarray, thetadot_ref: np.ndarray,
                M_ref: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """The reference rows (theta_ref, thetadot_ref, M_ref, first step) with the platform centre
    moved through `points` (n, 3) [m], reached `times` (n,) [s] after sim time `start`: from the
    reference's pose at the first step, straight lines with the reference's quintic blend
    between points (at rest at each), the last point held. The rows given are left as they
    are. Raises JointPathRejected for bad points or times, and WorkspaceError naming the time,
    the point and the limb for a move the rig cannot make."""
    points = np.asarray(points, dtype=np.float64)
    times = np.asarray(times, dtype=np.float64)
    n = times.shape[0]
    if n == 0 or n > MAX_WAYPOINTS or points.shape != (n, 3):
        raise JointPathRejected(f"a move needs 1 to {MAX_WAYPOINTS} points (x, y, z) with a "
                                f"time each, got {points.shape[0]} points and {n} times")
    if not (np.all(np.isfinite(points)) and np.all(np.isfinite(times))):
        raise JointPathRejected("a point or a time is not finite")
    if not (math.isfinite(start) and start >= 0.0):
        raise JointPathRejected(f"its start {start} s is not a sim time >= 0")
    if times[0] <= 0.0 or np.any(np.diff(times) <= 0.0):
        raise JointPathRejected(f"the points' times must be > 0 s and strictly increasing, got "
                                f"{times[:6]}")
    first = JointPath(start, np.zeros(1), np.zeros((1, 3))).first_step(period)
    theta, thetadot, M = theta_ref.copy(), thetadot_ref.copy(), M_ref.copy()
    if first >= t.shape[0]:
        return theta, thetadot, M, first
    ts = np.ascontiguousarray(t[first:])
    wp_t = np.concatenate(([start], start + times))
    wp_d = np.ascontiguousarray(np.vstack((M_ref[first], points)))
    rows = [np.empty((ts.shape[0], 3)) for _ in range(5)]
    k, limb = reference_path_kernel(p, KIND_WAYPOINTS, np.zeros(3), np.zeros(1), wp_t, wp_d,
                                    ts, *rows)
    if k >= 0:
        raise workspace_error_at(p, rows[0][k], limb, first + k, float(ts[k]))
    M[first:], theta[first:], thetadot[first:] = rows[0], rows[3], rows[4]
    check_reference_table(p, t, M, theta)
    return theta, thetadot, M, first
