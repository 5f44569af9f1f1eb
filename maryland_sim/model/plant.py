"""The simulated plant: manipulator dynamics + one PMDC motor per limb (MODEL.md sections 2, 3, 8).

State x (9,) float64 = [theta (3) rad, thetadot (3) rad/s, current (3) A].
Joint torque   tau_i = N Kt i_i - N^2 Bm thetadot_i + tau_d,i            [N m]
Armature       L di_i/dt = u_i - R i_i - Kb N thetadot_i                  [V]
with u the applied voltage, the command clipped at +/- V_max.  The b_theta friction and gravity are
in the manipulator's h (see `dynamics`).  Integration: classical RK4 with `substeps` equal
sub-steps per control period T, the voltage held over the period (zero-order hold) and the
disturbance tau_d = A_d sin(2 pi f_d t) on one joint evaluated at every RK stage time.

The kernels are numba-compiled; `step_status` allocates its scratch per control period, while the
closed loop (`runner._closed_loop`) passes its own to `step_status_ws` and allocates nothing per step.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from maryland_sim.base.config import P_BM, P_KB, P_KT, P_L, P_N, P_R, P_VMAX, Rig, Run
from maryland_sim.model.dynamics import WORK_ROWS, forward_dynamics_ws
from maryland_sim.model.kinematics import fk_kernel, inverse_kinematics

STATE_SIZE = 9
# step status codes (see `step_status`)
STEP_OK, STEP_NOT_FINITE, STEP_NOT_ASSEMBLABLE, STEP_BAD_COMMAND = 0, 1, 2, 3
# batches at least this large run on numba's thread pool (measured in bench/bench_plant.py:
# on 2 cores, x1.4 at B = 4, x1.7-1.8 at B >= 8; slower than serial at B = 1)
PARALLEL_MIN_BATCH = 4
# The non-allocating kernels of the closed loop's step: no NRT reference counting of the array
# views they take (as `maryland_control`'s kernels), numpy's error model (no zero-division check
# before each division; IEEE results, never an exception). Neither changes a result's bits.
HOT_KERNEL_OPTIONS = dict(cache=True, error_model='numpy', _nrt=False)


class PlantFailure(RuntimeError):
    """The simulation cannot go on: the state stopped being finite, the platform can no longer be
    assembled or the command is not finite.  `time` [s] is the start of the failing control
    period, `step` its index k, `reason` says why."""

    def __init__(self, time: float, reason: str, step: int | None = None):
        super().__init__(f"plant failure at t = {time:.6g} s: {reason}")
        self.time = time
        self.reason = reason
        self.step = step


@njit(cache=True, error_model='numpy')
def saturate_voltage(u, v_max):
    """Applied voltage (3,) [V]: the command u clipped to [-v_max, v_max] (NaN stays NaN)."""
    out = np.empty(u.shape[0])
    for j in range(u.shape[0]):
        out[j] = v_max if u[j] > v_max else (-v_max if u[j] < -v_max else u[j])
    return out


@njit(**HOT_KERNEL_OPTIONS, inline='always')
def derivative_ws(p, x, u_applied, tau_d, xdot_out, W, tau):
    """`derivative_kernel` with caller-owned scratch W (WORK_ROWS, 3) and tau (3,)."""
    N, Kt, Bm = p[P_N], p[P_KT], p[P_BM]
    R, L, Kb = p[P_R], p[P_L], p[P_KB]
    for j in range(3):
        tau[j] = N * Kt * x[6 + j] - N * N * Bm * x[3 + j] + tau_d[j]
    if not forward_dynamics_ws(p, x[0:3], x[3:6], tau, xdot_out[3:6], W):
        return False
    for j in range(3):
        xdot_out[j] = x[3 + j]
        xdot_out[6 + j] = (u_applied[j] - R * x[6 + j] - Kb * N * x[3 + j]) / L
    return True


@njit(cache=True, error_model='numpy')
def derivative_kernel(p, x, u_applied, tau_d, xdot_out):
    """State derivative xdot_out (9,) for state x (9,), applied voltage u_applied (3,) [V] (not
    clipped here) and disturbance torques tau_d (3,) [N m].  False if the platform cannot be
    assembled at x."""
    W = np.empty((WORK_ROWS, 3))
    tau = np.empty(3)
    return derivative_ws(p, x, u_applied, tau_d, xdot_out, W, tau)


@njit(**HOT_KERNEL_OPTIONS)
def _disturbance(t, dist_amp, dist_freq, dist_limb, tau_d):
    tau_d[0] = 0.0
    tau_d[1] = 0.0
    tau_d[2] = 0.0
    if 1 <= dist_limb <= 3 and dist_amp != 0.0:
        tau_d[dist_limb - 1] = dist_amp * math.sin(2.0 * math.pi * dist_freq * t)


@njit(cache=True, error_model='numpy')
def step_scratch():
    """Scratch (S, W) of `step_status_ws`: S (7, 9) the RK4 states and stages, W
    (WORK_ROWS + 2, 3) the dynamics' rows and tau, tau_d. Allocate once, reuse every step."""
    return np.empty((7, STATE_SIZE)), np.empty((WORK_ROWS + 2, 3))


@njit(cache=True, error_model='numpy')
def step_status(p, x, u, t, T, substeps, dist_amp, dist_freq, dist_limb, x_out, u_applied_out):
    """`step_kernel` returning a status code: STEP_OK, STEP_NOT_FINITE, STEP_NOT_ASSEMBLABLE or
    STEP_BAD_COMMAND (u not finite: nothing integrated), and writing the applied (clipped)
    voltage into u_applied_out (3,).

    x_out may be x itself.  On failure x_out holds x (the state at t).
    """
    S, W = step_scratch()
    return step_status_ws(p, x, u, t, T, substeps, dist_amp, dist_freq, dist_limb, x_out,
                          u_applied_out, S, W)


@njit(**HOT_KERNEL_OPTIONS)
def step_status_ws(p, x, u, t, T, substeps, dist_amp, dist_freq, dist_limb, x_out,
                   u_applied_out, S, W):
    """`step_status` with caller-owned scratch S, W of `step_scratch` (nothing allocated: the
    closed loop's hot path). The same operations, the same bits."""
    x0, xc, xs, k1, k2, k3, k4 = S[0], S[1], S[2], S[3], S[4], S[5], S[6]
    tau, td = W[WORK_ROWS], W[WORK_ROWS + 1]
    Wd = W[:WORK_ROWS]
    ua = u_applied_out
    v_max = p[P_VMAX]
    for j in range(STATE_SIZE):
        x0[j] = x[j]
        xc[j] = x[j]
    for j in range(3):
        ua[j] = v_max if u[j] > v_max else (-v_max if u[j] < -v_max else u[j])
        if not math.isfinite(u[j]):
            for i in range(STATE_SIZE):
                x_out[i] = x0[i]
            return STEP_BAD_COMMAND
    h = T / substeps
    status = STEP_OK
    for s in range(substeps):
        ts = t + s * h
        _disturbance(ts, dist_amp, dist_freq, dist_limb, td)
        if not derivative_ws(p, xc, ua, td, k1, Wd, tau):
            status = STEP_NOT_ASSEMBLABLE
            break
        for j in range(STATE_SIZE):
            xs[j] = xc[j] + 0.5 * h * k1[j]
        _disturbance(ts + 0.5 * h, dist_amp, dist_freq, dist_limb, td)
        if not derivative_ws(p, xs, ua, td, k2, Wd, tau):
            status = STEP_NOT_ASSEMBLABLE
            break
        for j in range(STATE_SIZE):
            xs[j] = xc[j] + 0.5 * h * k2[j]
        if not derivative_ws(p, xs, ua, td, k3, Wd, tau):
            status = STEP_NOT_ASSEMBLABLE
            break
        for j in range(STATE_SIZE):
            xs[j] = xc[j] + h * k3[j]
        _disturbance(ts + h, dist_amp, dist_freq, dist_limb, td)
        if not derivative_ws(p, xs, ua, td, k4, Wd, tau):
            status = STEP_NOT_ASSEMBLABLE
            break
        finite = True
        for j in range(STATE_SIZE):
            xc[j] += h / 6.0 * (k1[j] + 2.0 * (k2[j] + k3[j]) + k4[j])
            finite = finite and math.isfinite(xc[j])
        if not finite:
            status = STEP_NOT_FINITE
            break
    if status == STEP_OK:
        for j in range(STATE_SIZE):
            x_out[j] = xc[j]
    else:
        for j in range(STATE_SIZE):
            if not math.isfinite(x0[j]):
                status = STEP_NOT_FINITE
            x_out[j] = x0[j]
    return status


@njit(cache=True, error_model='numpy')
def step_kernel(p, x, u, t, T, substeps, dist_amp, dist_freq, dist_limb, x_out):
    """Advance state x (9,) over one control period [t, t+T] [s] into x_out (may be x).

    u (3,) [V] is the command, clipped at +/- V_max and held over the period; `substeps` equal RK4
    sub-steps; disturbance dist_amp [N m] * sin(2 pi dist_freq [Hz] tau) on joint dist_limb
    (1-based; 0 = none) at each stage time tau.  Returns False (x_out = x) when the state stops
    being finite, the platform cannot be assembled or u is not finite.
    """
    ua = np.empty(3)
    return step_status(p, x, u, t, T, substeps, dist_amp, dist_freq, dist_limb, x_out,
                       ua) == STEP_OK


@njit(cache=True, error_model='numpy')
def step_batch_serial_kernel(P, X, U, t, T, substeps, dist_amp, dist_freq, dist_limb, ok_out):
    """`step_batch_kernel` on one thread (njit-callable)."""
    P2 = P.reshape((-1, P.shape[-1]))
    stride = 0 if P2.shape[0] == 1 else 1
    ua = np.empty(3)
    for b in range(X.shape[0]):
        ok_out[b] = step_status(P2[b * stride], X[b], U[b], t, T, substeps, dist_amp[b],
                                dist_freq[b], dist_limb[b], X[b], ua) == STEP_OK


@njit(cache=True, error_model='numpy', parallel=True)
def step_batch_parallel_kernel(P, X, U, t, T, substeps, dist_amp, dist_freq, dist_limb, ok_out):
    """`step_batch_kernel` with the cases spread over numba's thread pool (prange)."""
    P2 = P.reshape((-1, P.shape[-1]))
    stride = 0 if P2.shape[0] == 1 else 1
    for b in prange(X.shape[0]):
        ua = np.empty(3)
        ok_out[b] = step_status(P2[b * stride], X[b], U[b], t, T, substeps, dist_amp[b],
                                dist_freq[b], dist_limb[b], X[b], ua) == STEP_OK


def step_batch_kernel(P, X, U, t, T, substeps, dist_amp, dist_freq, dist_limb, ok_out,
                      parallel=None):
    """Advance B independent cases one control period [t, t+T] in place.

    P: (P_SIZE,) shared or (B, P_SIZE) per case; X (B,9) states, overwritten; U (B,3) commands [V]
    (clipped at +/- V_max); dist_amp (B,) [N m], dist_freq (B,) [Hz], dist_limb (B,) int64
    (1-based, 0 = none); ok_out (B,) bool.  A failed case keeps its state at t.
    parallel: None = on numba's thread pool when B >= PARALLEL_MIN_BATCH, True/False to force
    (pass False when the caller already runs one process or thread per core).
    Bit-identical to `step_kernel` case by case, serial or parallel.
    """
    if parallel is None:
        parallel = X.shape[0] >= PARALLEL_MIN_BATCH
    kern = step_batch_parallel_kernel if parallel else step_batch_serial_kernel
    kern(P, X, U, t, T, substeps, dist_amp, dist_freq, dist_limb, ok_out)


# --------------------------------------------------------------------------------------------
class Plant:
    """One simulated rig advancing in control periods (lockstep with the controllers).

    `Plant(rig, run)`; `.reset()` puts it at rest at the home pose; `.step(u)` integrates one
    period `run.period` with `run.substeps` RK4 sub-steps and the run's disturbance, returning the
    applied (saturated) voltage.  Time is t_k = k * period, k the number of steps taken.
    """

    def __init__(self, rig: Rig, run: Run):
        self.rig = rig
        self.run = run
        self.vector = rig.vector()
        d = run.disturbance
        self._dist = (float(d.amplitude), float(d.frequency), int(d.limb))
        self._x = np.zeros(STATE_SIZE)
        self._x_next = np.zeros(STATE_SIZE)
        self._k = 0
        self._last_u = np.zeros(3)
        self._u_next = np.zeros(3)
        self.reset()

    def reset(self) -> None:
        """At rest at the home pose: theta = IK(home), zero velocity and current, t = 0."""
        self._x[:] = 0.0
        self._x[0:3] = inverse_kinematics(self.vector, np.asarray(self.rig.home, dtype=np.float64))
        self._k = 0
        self._last_u[:] = 0.0

    @property
    def state(self) -> np.ndarray:
        """Copy of x = [theta (rad), thetadot (rad/s), current (A)] (9,)."""
        return self._x.copy()

    def set_state(self, x) -> None:
        """Replace the state (9,) without changing the time."""
        x = np.asarray(x, dtype=np.float64)
        if x.shape != (STATE_SIZE,):
            raise ValueError(f"state must have shape ({STATE_SIZE},), got {x.shape}")
        self._x[:] = x

    @property
    def k(self) -> int:
        """Number of control periods taken since reset."""
        return self._k

    @property
    def t(self) -> float:
        """Simulation time [s], k * period."""
        return self._k * self.run.period

    @property
    def applied_voltage(self) -> np.ndarray:
        """The voltage (3,) [V] applied over the last period (zero after reset)."""
        return self._last_u.copy()

    def step(self, u) -> np.ndarray:
        """Hold command u (3,) [V] over [t, t + period]; return the applied (clipped) voltage.

        Raises PlantFailure with the time and the reason if the command or the state is not
        finite or the platform can no longer be assembled; the state then stays at time t.
        """
        u = np.asarray(u, dtype=np.float64)
        if u.shape != (3,):
            raise ValueError(f"command must have shape (3,), got {u.shape}")
        t = self.t
        amp, freq, limb = self._dist
        status = step_status(self.vector, self._x, u, t, self.run.period, self.run.substeps,
                             amp, freq, limb, self._x_next, self._u_next)
        if status != STEP_OK:
            if status == STEP_BAD_COMMAND:
                bad = next(i for i in range(3) if not math.isfinite(u[i]))
                reason = f"command voltage of limb {bad + 1} is not finite ({u[bad]})"
            elif status == STEP_NOT_FINITE:
                reason = "the state stopped being finite"
            else:
                reason = ("the platform cannot be assembled (rod spheres do not meet or direct "
                          "singularity)")
            if status != STEP_BAD_COMMAND:
                reason += f" during [{t:.6g}, {t + self.run.period:.6g}] s"
            raise PlantFailure(t, reason, self._k)
        self._x, self._x_next = self._x_next, self._x
        self._last_u, self._u_next = self._u_next, self._last_u
        self._k += 1
        return self._last_u.copy()

    def platform_position(self) -> np.ndarray:
        """Platform centre M (3,) [m] by forward kinematics of the current angles."""
        M = np.empty(3)
        if not fk_kernel(self.vector, self._x[0:3], M):
            raise PlantFailure(self.t, "the platform cannot be assembled", self._k)
        return M

    def disturbance(self, t: float | None = None) -> np.ndarray:
        """Disturbance torques tau_d (3,) [N m] at time t (default: now)."""
        t = self.t if t is None else t
        amp, freq, limb = self._dist
        out = np.zeros(3)
        if 1 <= limb <= 3 and amp != 0.0:
            out[limb - 1] = amp * math.sin(2.0 * math.pi * freq * t)
        return out

    def joint_torques(self, include_disturbance: bool = True) -> np.ndarray:
        """tau_i = N Kt i_i - N^2 Bm thetadot_i (+ tau_d,i) [N m] at the current state."""
        p = self.vector
        tau = p[P_N] * p[P_KT] * self._x[6:9] - p[P_N] ** 2 * p[P_BM] * self._x[3:6]
        return tau + self.disturbance() if include_disturbance else tau

