"""The simulated plant: manipulator dynamics + one PMDC motor per limb (MODEL.md sections 2, 3, 8).

State x (9,) float64 = [theta (3) rad, thetadot (3) rad/s, current (3) A].
Joint torque   tau_i = N Kt i_i - N^2 Bm thetadot_i - tau_f,i + tau_d,i  [N m]
Coulomb        tau_f,i = F_c tanh(thetadot_i / v_s)                        [N m]
Armature       L di_i/dt = u_i - R i_i - Kb N thetadot_i                  [V]
with u the applied voltage, the command clipped at +/- V_max.  The b_theta friction and gravity are
in the manipulator's h (see `dynamics`); the joint's torques and the Coulomb friction are
`motor`'s.  Integration: classical RK4 with `substeps` equal sub-steps per control period T, the
voltage held over the period (zero-order hold) and the disturbance tau_d = A_d sin(2 pi f_d t)
on one joint evaluated at every RK stage time.

The kernels are numba-compiled. `step_lanes` is the one integrator: it advances several independent
cases side by side, one per SIMD lane, with caller-owned scratch (the closed loop,
`runner._closed_loop`, allocates nothing per step); `step_status` is it with one lane.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange
from numba.np.unsafe.ndarray import to_fixed_tuple

from maryland_sim.base.config import P_BM, P_KT, P_N, P_SIZE, P_VMAX, Rig, Run
from maryland_sim.model.dynamics import forward_dynamics_scalar
from maryland_sim.model.kinematics import fk_kernel, inverse_kinematics
from maryland_sim.model.motor import coulomb_torque, current_rate, joint_torque, motor_constants

STATE_SIZE = 9
# step status codes (see `step_status`)
STEP_OK, STEP_NOT_FINITE, STEP_NOT_ASSEMBLABLE, STEP_BAD_COMMAND = 0, 1, 2, 3
# Cases a closed loop steps side by side (`step_lanes`). The compiled loop over the lanes takes 16
# at a time (4 AVX2 registers of 4 float64): fewer run mostly through its scalar remainder
# (bench/bench_plant.py prints the cost per case-step against the number of lanes).
LANES = 16
# batches of at least two chunks of LANES cases run on numba's thread pool, a chunk per thread
PARALLEL_MIN_BATCH = 2 * LANES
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


@njit(**HOT_KERNEL_OPTIONS)
def derivative_lanes(p, X, UA, TD, XD, OK, CS, live):
    """State derivatives of the first `live` of L lanes (columns), a case each: X (9, L) states,
    UA (3, L) applied voltages [V] (not clipped here), TD (3, L) disturbance torques [N m] ->
    XD (9, L); OK (L,) is False where the platform cannot be assembled (that lane's XD is then
    garbage). CS (9, L) is scratch: the angles' cosines and sines, the Coulomb torques.

    The angles' sin and cos are taken lane by lane (libm calls); the rest is one loop over the
    lanes of branch-free arithmetic (`dynamics.forward_dynamics_scalar`), which the compiler
    vectorises: each lane's operations, and so its bits, are those of a case on its own. One
    lane alone (the simulator node's plant) takes a straight path through the same formulas:
    the vectorised loops' remainders cost it about half as much again.
    """
    # the parameters as a tuple: loads the compiler hoists out of the loop over the lanes (reads
    # of the array there might alias the lanes' stores, and then the loop is not vectorised)
    q = to_fixed_tuple(p, P_SIZE)
    N, Kt, Bm, R, L, Kb, F_c, v_s = motor_constants(q)
    if live == 1:
        t0, t1, t2 = X[0, 0], X[1, 0], X[2, 0]
        td0, td1, td2 = X[3, 0], X[4, 0], X[5, 0]
        ok, a0, a1, a2 = forward_dynamics_scalar(
            q, math.cos(t0), math.cos(t1), math.cos(t2), math.sin(t0), math.sin(t1),
            math.sin(t2), td0, td1, td2,
            joint_torque(N, Kt, Bm, X[6, 0], td0, coulomb_torque(F_c, v_s, td0), TD[0, 0]),
            joint_torque(N, Kt, Bm, X[7, 0], td1, coulomb_torque(F_c, v_s, td1), TD[1, 0]),
            joint_torque(N, Kt, Bm, X[8, 0], td2, coulomb_torque(F_c, v_s, td2), TD[2, 0]))
        OK[0] = ok
        XD[0, 0], XD[1, 0], XD[2, 0] = td0, td1, td2
        XD[3, 0], XD[4, 0], XD[5, 0] = a0, a1, a2
        for j in range(3):
            XD[6 + j, 0] = current_rate(R, L, Kb, N, UA[j, 0], X[6 + j, 0], X[3 + j, 0])
        return
    for j in range(3):
        for c in range(live):
            # (the compiler makes the pair one call of libm's sincos: sin's and cos's bits)
            angle = X[j, c]
            CS[j, c] = math.cos(angle)
            CS[3 + j, c] = math.sin(angle)
            CS[6 + j, c] = coulomb_torque(F_c, v_s, X[3 + j, c])
    for c in range(live):
        td0, td1, td2 = X[3, c], X[4, c], X[5, c]
        ok, a0, a1, a2 = forward_dynamics_scalar(
            q, CS[0, c], CS[1, c], CS[2, c], CS[3, c], CS[4, c], CS[5, c], td0, td1, td2,
            joint_torque(N, Kt, Bm, X[6, c], td0, CS[6, c], TD[0, c]),
            joint_torque(N, Kt, Bm, X[7, c], td1, CS[7, c], TD[1, c]),
            joint_torque(N, Kt, Bm, X[8, c], td2, CS[8, c], TD[2, c]))
        OK[c] = ok
        XD[3, c], XD[4, c], XD[5, c] = a0, a1, a2
    # (a loop of its own: with these stores and the voltages' loads in the loop above, the
    # compiler would need more run-time alias checks than it allows, and not vectorise it)
    for j in range(3):
        for c in range(live):
            XD[j, c] = X[3 + j, c]
            XD[6 + j, c] = current_rate(R, L, Kb, N, UA[j, c], X[6 + j, c], X[3 + j, c])


@njit(cache=True, error_model='numpy')
def derivative_kernel(p, x, u_applied, tau_d, xdot_out):
    """State derivative xdot_out (9,) for state x (9,), applied voltage u_applied (3,) [V] (not
    clipped here) and disturbance torques tau_d (3,) [N m].  False if the platform cannot be
    assembled at x (xdot_out is then garbage)."""
    X, XD = np.empty((STATE_SIZE, 1)), np.empty((STATE_SIZE, 1))
    UA, TD, CS = np.empty((3, 1)), np.empty((3, 1)), np.empty((9, 1))
    OK = np.empty(1, np.bool_)
    X[:, 0] = x
    UA[:, 0] = u_applied
    TD[:, 0] = tau_d
    derivative_lanes(p, X, UA, TD, XD, OK, CS, 1)
    xdot_out[:] = XD[:, 0]
    return OK[0]


@njit(**HOT_KERNEL_OPTIONS, inline='always')
def _disturbance_lanes(t, s, h, stage, dist_amp, dist_freq, dist_limb, TD, live):
    """TD (3, L) [N m]: each lane's disturbance at its stage time of sub-step s (stage 0: the
    sub-step's start t + s h, 1: its middle, 2: its end; t (L,) [s] the lanes' period starts)."""
    for c in range(live):
        TD[0, c] = 0.0
        TD[1, c] = 0.0
        TD[2, c] = 0.0
        limb, amp = dist_limb[c], dist_amp[c]
        if 1 <= limb <= 3 and amp != 0.0:
            ts = t[c] + s * h
            if stage == 1:
                ts = ts + 0.5 * h
            elif stage == 2:
                ts = ts + h
            TD[limb - 1, c] = amp * math.sin(2.0 * math.pi * dist_freq[c] * ts)


@njit(cache=True, error_model='numpy')
def lane_scratch(lanes):
    """Scratch of `step_lanes` for `lanes` lanes: (S (7, 9, L) the RK4 states and stages,
    TD (3, L) disturbance torques, CS (9, L) cosines, sines and Coulomb torques, OK (L,)
    assembly flags). Allocate once, reuse every step."""
    return (np.empty((7, STATE_SIZE, lanes)), np.empty((3, lanes)), np.empty((9, lanes)),
            np.empty(lanes, np.bool_))


@njit(**HOT_KERNEL_OPTIONS)
def step_lanes(p, X, U, t, T, substeps, dist_amp, dist_freq, dist_limb, X_out, UA, status,
               scratch, live):
    """Advance the first `live` of L lanes, an independent case each, over one control period.

    X (9, L) states, lane c from t[c] to t[c] + T [s] with `substeps` equal RK4 sub-steps;
    U (3, L) commands [V], clipped at +/- V_max into UA (3, L) and held over the period;
    disturbance dist_amp[c] [N m] * sin(2 pi dist_freq[c] [Hz] tau) on joint dist_limb[c]
    (1-based; 0 = none) at each stage time tau. X_out (9, L) may be X. status (L,) gets each
    lane's code: STEP_OK, STEP_BAD_COMMAND (U not finite: nothing integrated),
    STEP_NOT_ASSEMBLABLE or STEP_NOT_FINITE; a failed lane's X_out holds its state at t.
    scratch: `lane_scratch(L)`. Nothing is allocated; lanes from `live` on are not touched.
    The cost is about that of `live` cases: keep the cases in the first lanes.

    The one RK4 of the rig: `step_status` is this with one lane. A lane's arithmetic is that of
    a case on its own, operation for operation, whatever the other lanes hold: a lane that has
    failed (or holds no case) goes on computing garbage that no other lane sees.
    """
    S, TD, CS, OK = scratch
    x0, xc, xs, k1, k2, k3, k4 = S[0], S[1], S[2], S[3], S[4], S[5], S[6]
    v_max = p[P_VMAX]
    for c in range(live):
        status[c] = STEP_OK
    # (loops over the lanes innermost: rows of (9, L) arrays, which the compiler vectorises)
    for j in range(STATE_SIZE):
        for c in range(live):
            x0[j, c] = X[j, c]
            xc[j, c] = X[j, c]
    for j in range(3):
        for c in range(live):
            u = U[j, c]
            UA[j, c] = v_max if u > v_max else (-v_max if u < -v_max else u)
            if not math.isfinite(u):
                status[c] = STEP_BAD_COMMAND
    h = T / substeps
    for s in range(substeps):
        _disturbance_lanes(t, s, h, 0, dist_amp, dist_freq, dist_limb, TD, live)
        _stage(p, xc, UA, TD, k1, OK, CS, status, live)
        _offset(xs, xc, 0.5 * h, k1, live)
        _disturbance_lanes(t, s, h, 1, dist_amp, dist_freq, dist_limb, TD, live)
        _stage(p, xs, UA, TD, k2, OK, CS, status, live)
        _offset(xs, xc, 0.5 * h, k2, live)
        _stage(p, xs, UA, TD, k3, OK, CS, status, live)
        _offset(xs, xc, h, k3, live)
        _disturbance_lanes(t, s, h, 2, dist_amp, dist_freq, dist_limb, TD, live)
        _stage(p, xs, UA, TD, k4, OK, CS, status, live)
        for j in range(STATE_SIZE):
            for c in range(live):
                xc[j, c] += h / 6.0 * (k1[j, c] + 2.0 * (k2[j, c] + k3[j, c]) + k4[j, c])
        for c in range(live):
            if status[c] == STEP_OK:
                for j in range(STATE_SIZE):
                    if not math.isfinite(xc[j, c]):
                        status[c] = STEP_NOT_FINITE
    for c in range(live):
        if status[c] == STEP_OK:
            for j in range(STATE_SIZE):
                X_out[j, c] = xc[j, c]
        else:
            for j in range(STATE_SIZE):
                if status[c] != STEP_BAD_COMMAND and not math.isfinite(x0[j, c]):
                    status[c] = STEP_NOT_FINITE
                X_out[j, c] = x0[j, c]


@njit(**HOT_KERNEL_OPTIONS, inline='always')
def _stage(p, X, UA, TD, K, OK, CS, status, live):
    """One RK4 stage: K = the derivative at X; a lane still running whose dynamics could not be
    formed fails, STEP_NOT_ASSEMBLABLE."""
    derivative_lanes(p, X, UA, TD, K, OK, CS, live)
    for c in range(live):
        if status[c] == STEP_OK and not OK[c]:
            status[c] = STEP_NOT_ASSEMBLABLE


@njit(**HOT_KERNEL_OPTIONS, inline='always')
def _offset(XS, XC, a, K, live):
    """The next stage's state XS = XC + a K, lane by lane (a = h/2 or h [s])."""
    for j in range(STATE_SIZE):
        for c in range(live):
            XS[j, c] = XC[j, c] + a * K[j, c]


@njit(cache=True, error_model='numpy')
def one_lane_work():
    """Scratch of `step_status_ws`: `step_lanes`'s arrays for one lane, carved out of three
    allocations. Allocate once, reuse every step."""
    n = STATE_SIZE
    f = np.empty(n + 3 + 3 + 3 + 7 * n + 3 + 9)
    i = np.empty(2, np.int64)
    X, U, UA = f[0:n].reshape((n, 1)), f[n:n + 3].reshape((3, 1)), f[n + 3:n + 6].reshape((3, 1))
    t, amp, freq = f[n + 6:n + 7], f[n + 7:n + 8], f[n + 8:n + 9]
    S = f[n + 9:8 * n + 9].reshape((7, n, 1))
    TD, CS = f[8 * n + 9:8 * n + 12].reshape((3, 1)), f[8 * n + 12:8 * n + 21].reshape((9, 1))
    return X, U, UA, t, amp, freq, i[0:1], i[1:2], (S, TD, CS, np.empty(1, np.bool_))


@njit(cache=True, error_model='numpy')
def step_status_ws(p, x, u, t, T, substeps, dist_amp, dist_freq, dist_limb, x_out,
                   u_applied_out, work):
    """`step_status` with its scratch `work` from `one_lane_work` (the Plant's, kept)."""
    X, U, UA, tl, amp, freq, limb, status, scratch = work
    for j in range(STATE_SIZE):
        X[j, 0] = x[j]
    for j in range(3):
        U[j, 0] = u[j]
    tl[0], amp[0], freq[0], limb[0] = t, dist_amp, dist_freq, dist_limb
    step_lanes(p, X, U, tl, T, substeps, amp, freq, limb, X, UA, status, scratch, 1)
    for j in range(STATE_SIZE):
        x_out[j] = X[j, 0]
    for j in range(3):
        u_applied_out[j] = UA[j, 0]
    return status[0]


@njit(cache=True, error_model='numpy')
def step_status(p, x, u, t, T, substeps, dist_amp, dist_freq, dist_limb, x_out, u_applied_out):
    """`step_kernel` returning a status code: STEP_OK, STEP_NOT_FINITE, STEP_NOT_ASSEMBLABLE or
    STEP_BAD_COMMAND (u not finite: nothing integrated), and writing the applied (clipped)
    voltage into u_applied_out (3,): `step_lanes` with one lane.

    x_out may be x itself.  On failure x_out holds x (the state at t).
    """
    return step_status_ws(p, x, u, t, T, substeps, dist_amp, dist_freq, dist_limb, x_out,
                          u_applied_out, one_lane_work())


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
def _step_batch_chunk(P2, X, U, t, T, substeps, dist_amp, dist_freq, dist_limb, ok_out, lo, hi):
    """Cases lo..hi-1 of a batch through `step_lanes`: side by side when they share one
    parameter vector (P2 of one row), one at a time when each has its own."""
    width = hi - lo if P2.shape[0] == 1 else 1
    Xl, Ul, XN, UA = (np.empty((STATE_SIZE, width)), np.empty((3, width)),
                      np.empty((STATE_SIZE, width)), np.empty((3, width)))
    tl = np.full(width, t)
    status = np.empty(width, np.int64)
    work = lane_scratch(width)
    for first in range(lo, hi, width):
        for c in range(width):
            Xl[:, c] = X[first + c]
            Ul[:, c] = U[first + c]
        row = 0 if P2.shape[0] == 1 else first
        step_lanes(P2[row], Xl, Ul, tl, T, substeps, dist_amp[first:first + width],
                   dist_freq[first:first + width], dist_limb[first:first + width], XN, UA,
                   status, work, width)
        for c in range(width):
            X[first + c] = XN[:, c]
            ok_out[first + c] = status[c] == STEP_OK


@njit(cache=True, error_model='numpy')
def step_batch_serial_kernel(P, X, U, t, T, substeps, dist_amp, dist_freq, dist_limb, ok_out):
    """`step_batch_kernel` on one thread (njit-callable)."""
    P2 = P.reshape((-1, P.shape[-1]))
    B = X.shape[0]
    for lo in range(0, B, LANES):
        _step_batch_chunk(P2, X, U, t, T, substeps, dist_amp, dist_freq, dist_limb, ok_out, lo,
                          min(B, lo + LANES))


@njit(cache=True, error_model='numpy', parallel=True)
def step_batch_parallel_kernel(P, X, U, t, T, substeps, dist_amp, dist_freq, dist_limb, ok_out):
    """`step_batch_kernel` with chunks of LANES cases spread over numba's thread pool (prange)."""
    P2 = P.reshape((-1, P.shape[-1]))
    B = X.shape[0]
    for chunk in prange((B + LANES - 1) // LANES):
        lo = chunk * LANES
        _step_batch_chunk(P2, X, U, t, T, substeps, dist_amp, dist_freq, dist_limb, ok_out, lo,
                          min(B, lo + LANES))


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
        self._work = one_lane_work()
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
        status = step_status_ws(self.vector, self._x, u, t, self.run.period, self.run.substeps,
                                amp, freq, limb, self._x_next, self._u_next, self._work)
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

