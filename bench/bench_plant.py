"""Plant throughput on the paper's 30 s reference run (T = 1 ms, RK4 with 2 sub-steps).

    python bench/bench_plant.py [--baseline-span 1.0]

Prints simulated seconds per wall second for
  (a) the plant alone under a constant voltage (the static holding voltage at home),
  (b) the plant in closed loop with the shipped PID kernel (`controller_update`, the paper's
      gains on errors in degrees, references from `joint_reference_run`),
  (c) the same closed loop through the shipped batched runner (`Runner.simulate`, not
      recorded), what the comparison and the tuner run,
each beside a baseline measured in the same run: scipy.integrate.solve_ivp (RK45, rtol 1e-8)
restarted every control period on a plain numpy derivative, over a shorter span and scaled; and
the batched kernel with B = 50 and 200 cases at once (case-seconds per wall second), serial and on
numba's thread pool.  numba compile time is excluded (every kernel is warmed up first).

It also checks that 2 RK4 sub-steps integrate the motor current accurately: the closed-loop SSE
and the current trace against 16 sub-steps.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from pathlib import Path

import numpy as np
from numba import njit
from scipy.integrate import solve_ivp

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from maryland_control.controllers import controller_activate, controller_update, kernel_inputs  # noqa: E402
from maryland_control.gains import ControllersConfig, PIDGains  # noqa: E402
from maryland_sim.base.config import (  # noqa: E402
    P_A,
    P_B,
    P_BM,
    P_BTHETA,
    P_G,
    P_GLINK,
    P_I1,
    P_KB,
    P_KT,
    P_L,
    P_L1,
    P_L2,
    P_MPLAT,
    P_N,
    P_R,
    P_VMAX,
    load_rig,
    load_run,
)
from maryland_sim.loop.runner import Case, Runner  # noqa: E402
from maryland_sim.model.dynamics import static_torques  # noqa: E402
from maryland_sim.model.plant import (  # noqa: E402
    LANES,
    STATE_SIZE,
    derivative_kernel,
    lane_scratch,
    step_batch_parallel_kernel,
    step_batch_serial_kernel,
    step_kernel,
    step_lanes,
)
from maryland_sim.model.references import joint_reference_run  # noqa: E402

KP, KI, KD = 0.15, 0.05, 0.04          # paper PID gains, volts per degree (MODEL.md 6)
DEG = 180.0 / math.pi


# --------------------------------------------------------------------------------------------
# numba loops under test
# --------------------------------------------------------------------------------------------
@njit
def run_constant(p, x, u, T, substeps, steps):
    """Open loop, constant voltage; returns the number of periods completed."""
    for k in range(steps):
        if not step_kernel(p, x, u, k * T, T, substeps, 0.0, 0.0, 0, x):
            return k
    return steps


@njit
def run_lanes(p, X, u, T, substeps, steps):
    """Open loop, constant voltage u (3,), every lane of X (9, L) one case side by side
    (`step_lanes`); returns the periods completed by all lanes."""
    L = X.shape[1]
    U = np.empty((3, L))
    for c in range(L):
        U[:, c] = u
    t = np.zeros(L)
    zeros, none = np.zeros(L), np.zeros(L, np.int64)
    UA, status, work = np.empty((3, L)), np.empty(L, np.int64), lane_scratch(L)
    for k in range(steps):
        t[:] = k * T
        step_lanes(p, X, U, t, T, substeps, zeros, zeros, none, X, UA, status, work, L)
        for c in range(L):
            if status[c] != 0:
                return k
    return steps


@njit
def run_pid(p, x, theta_ref, thetadot_ref, T, substeps, steps, kind, gains, state, dist_amp,
            dist_freq, dist_limb, current_out):
    """Closed loop with the shipped decentralised PID kernel (MODEL.md 6, 10).

    `kind`, `gains` come from `kernel_inputs("pid", ...)`; `state` is (3, state size), one row per
    limb. Returns (periods completed, SSE (3,) [rad^2]); current_out (steps, 3) records the
    current."""
    u = np.empty(3)
    sse = np.zeros(3)
    v_max = p[P_VMAX]
    for j in range(3):
        controller_activate(kind, gains, state[j], False, 0.0)
    for k in range(steps):
        for j in range(3):
            e = theta_ref[k, j] - x[j]
            sse[j] += e * e
            u[j] = controller_update(kind, gains, state[j], e, thetadot_ref[k, j] - x[3 + j], T,
                                     v_max)
        if not step_kernel(p, x, u, k * T, T, substeps, dist_amp, dist_freq, dist_limb, x):
            return k, sse
        for j in range(3):
            current_out[k, j] = x[6 + j]
    return steps, sse


# --------------------------------------------------------------------------------------------
# plain numpy baseline (an independent transcription of MODEL.md 1-3)
# --------------------------------------------------------------------------------------------
PHI = np.array([0.0, 2.0 * np.pi / 3.0, 4.0 * np.pi / 3.0])
U_DIR = np.column_stack([np.cos(PHI), np.sin(PHI), np.zeros(3)])
Z = np.array([0.0, 0.0, 1.0])


def numpy_derivative(p, x, u, tau_d):
    """State derivative with numpy only: FK by three-sphere intersection, reduced dynamics."""
    th, thd, cur = x[0:3], x[3:6], x[6:9]
    ct, st = np.cos(th), np.sin(th)
    centres = (p[P_A] - p[P_B] + p[P_L1] * ct)[:, None] * U_DIR + (p[P_L1] * st)[:, None] * Z
    e, f = centres[0] - centres[2], centres[1] - centres[2]
    n = np.cross(e, f)
    o = np.cross(e @ e * f - f @ f * e, n) / (2.0 * n @ n)
    h = math.sqrt(p[P_L2] ** 2 - o @ o) / np.linalg.norm(n)
    M = centres[2] + o + math.copysign(h, n[2]) * n
    d = M + p[P_B] * U_DIR - (p[P_A] + p[P_L1] * ct)[:, None] * U_DIR - (p[P_L1] * st)[:, None] * Z
    AM = 2.0 * d
    e_dir = np.column_stack([st * np.cos(PHI), st * np.sin(PHI), -ct])
    f_dir = np.column_stack([ct * np.cos(PHI), ct * np.sin(PHI), st])
    ath = 2.0 * p[P_L1] * np.einsum("ij,ij->i", d, e_dir)
    J = -np.linalg.solve(AM, np.diag(ath))
    Md = J @ thd
    dd = Md + p[P_L1] * thd[:, None] * e_dir
    gamma = 2.0 * np.einsum("ij,ij->i", dd, dd) + 2.0 * p[P_L1] * thd ** 2 * np.einsum(
        "ij,ij->i", d, f_dir)
    acc = -np.linalg.solve(AM, gamma) + p[P_G] * Z
    N = p[P_N]
    tau = N * p[P_KT] * cur - N * N * p[P_BM] * thd + tau_d
    hvec = p[P_MPLAT] * J.T @ acc + p[P_GLINK] * ct + p[P_BTHETA] * thd
    Mth = p[P_I1] * np.eye(3) + p[P_MPLAT] * J.T @ J
    thdd = np.linalg.solve(Mth, tau - hvec)
    di = (u - p[P_R] * cur - p[P_KB] * N * thd) / p[P_L]
    return np.concatenate([thd, thdd, di])


def scipy_run(p, x0, T, steps, controller, dist=(0.0, 0.0, 1)):
    """solve_ivp (RK45, rtol 1e-8) restarted every control period, voltage held."""
    amp, freq, limb = dist
    x = x0.copy()
    td = np.zeros(3)

    def rhs(t, y, u):
        td[:] = 0.0
        if amp:
            td[limb - 1] = amp * math.sin(2.0 * math.pi * freq * t)
        return numpy_derivative(p, y, u, td)

    for k in range(steps):
        u = np.clip(controller(k, x), -p[P_VMAX], p[P_VMAX])
        sol = solve_ivp(rhs, (k * T, (k + 1) * T), x, method="RK45", rtol=1e-8, atol=1e-10,
                        args=(u,))
        x = sol.y[:, -1]
    return x


def timed(fn, repeat=3):
    best, out = math.inf, None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out


TARGET_RATE = 200.0   # simulated seconds per wall second, single closed-loop run


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--baseline-span", type=float, default=1.0,
                    help="simulated seconds for the scipy baselines (scaled to per-second rates)")
    args = ap.parse_args()

    rig, run = load_rig(), load_run()
    p = rig.vector()
    T, sub, steps = run.period, run.substeps, run.steps
    ref = joint_reference_run(rig, run)
    th_ref, thd_ref = ref["theta_ref"], ref["thetadot_ref"]
    x0 = np.zeros(STATE_SIZE)
    x0[:3] = th_ref[0]
    home = np.array(rig.home)
    u_hold = p[P_R] * static_torques(p, home) / (p[P_N] * p[P_KT])
    duration = steps * T
    n_base = int(round(args.baseline_span / T))

    print(f"Plant benchmark: paper reference, {duration:g} s at T = {T * 1e3:g} ms, RK4 with "
          f"{sub} sub-steps; cores: {os.cpu_count()}")
    print("numba compile time excluded: every kernel is called once before timing.")

    # the numpy baseline derivative agrees with the kernel
    xt = x0.copy()
    xt[3:6], xt[6:] = (0.3, -0.2, 0.1), (1.0, 1.2, 0.8)
    dk = np.empty(STATE_SIZE)
    derivative_kernel(p, xt, np.array([2.0, -1.0, 0.5]), np.array([0.3, 0.0, 0.0]), dk)
    dn = numpy_derivative(p, xt, np.array([2.0, -1.0, 0.5]), np.array([0.3, 0.0, 0.0]))
    print(f"baseline derivative vs kernel: max relative difference "
          f"{np.max(np.abs(dk - dn) / np.maximum(np.abs(dk), 1e-12)):.1e}")

    pid_gains = PIDGains(kp=KP, ki=KI, kd=KD)
    kind, gvec, s0 = kernel_inputs("pid", pid_gains, None, T)

    def pid_state():
        return np.zeros((3, s0.size))

    # warm up
    run_constant(p, x0.copy(), u_hold, T, sub, 2)
    cur = np.zeros((steps, 3))
    run_pid(p, x0.copy(), th_ref, thd_ref, T, sub, 2, kind, gvec, pid_state(), 0.0, 0.5, 1, cur)

    # accuracy of 2 sub-steps
    cur16 = np.zeros((steps, 3))
    n2, sse2 = run_pid(p, x0.copy(), th_ref, thd_ref, T, sub, steps, kind, gvec, pid_state(),
                       0.0, 0.5, 1, cur)
    n16, sse16 = run_pid(p, x0.copy(), th_ref, thd_ref, T, 16, steps, kind, gvec, pid_state(),
                         0.0, 0.5, 1, cur16)
    assert n2 == n16 == steps, "the closed-loop run failed"
    rel_sse = np.max(np.abs(sse2 - sse16) / sse16)
    rel_cur = np.max(np.abs(cur - cur16)) / np.max(np.abs(cur16))
    print(f"\nconvergence, PID closed loop, {sub} vs 16 sub-steps: SSE per limb "
          f"{', '.join(f'{s:.6e}' for s in sse2)} rad^2; max relative SSE difference "
          f"{rel_sse:.1e} ({'<' if rel_sse < 1e-6 else 'NOT <'} 1e-6); max current difference "
          f"{rel_cur:.1e} of max |i| = {np.max(np.abs(cur16)):.3g} A")

    # (a) plant alone
    t_a, n_a = timed(lambda: run_constant(p, x0.copy(), u_hold, T, sub, steps))
    assert n_a == steps, f"open-loop run failed after {n_a} periods"
    t_sa, _ = timed(lambda: scipy_run(p, x0, T, n_base, lambda k, x: u_hold), repeat=1)
    rate_a, base_a = duration / t_a, args.baseline_span / t_sa

    # (b) plant + the shipped PID kernel
    t_b, _ = timed(lambda: run_pid(p, x0.copy(), th_ref, thd_ref, T, sub, steps, kind, gvec,
                                   pid_state(), 0.0, 0.5, 1, cur))
    # (c) the shipped batched runner, one PID case, figures only
    runner = Runner(rig, run, ControllersConfig(pid=pid_gains))
    case = Case(("pid", "pid", "pid"))
    runner.simulate([case], record=False)                      # warm up
    t_c, (res_c,) = timed(lambda: runner.simulate([case], record=False))
    assert res_c.stable, res_c.failure
    rate_c = duration / t_c
    integ = np.zeros(3)

    def py_pid(k, x):
        # the baseline's controller: the same law in numpy (it is the integrator under test)
        e = (th_ref[k] - x[:3]) * DEG
        integ[:] += e * T
        return KP * e + KI * integ + KD * (thd_ref[k] - x[3:6]) * DEG

    t_sb, _ = timed(lambda: scipy_run(p, x0, T, n_base, py_pid), repeat=1)
    rate_b, base_b = duration / t_b, args.baseline_span / t_sb

    print(f"\nsingle run (simulated s per wall s; baseline: solve_ivp RK45 rtol 1e-8 restarted "
          f"each period, numpy derivative, {args.baseline_span:g} s span scaled):")
    print(f"  (a) plant, constant voltage : {rate_a:10.1f} x real time   baseline "
          f"{base_a:7.3f} x   ratio {rate_a / base_a:8.0f}   ({t_a * 1e3:.1f} ms per 30 s run)")
    print(f"  (b) plant + shipped PID     : {rate_b:10.1f} x real time   baseline "
          f"{base_b:7.3f} x   ratio {rate_b / base_b:8.0f}   ({t_b * 1e3:.1f} ms per 30 s run)")
    print(f"  (c) Runner.simulate, PID    : {rate_c:10.1f} x real time   baseline "
          f"{base_b:7.3f} x   ratio {rate_c / base_b:8.0f}   ({t_c * 1e3:.1f} ms per 30 s run)")
    slowest = min(rate_a, rate_b, rate_c)
    verdict = 'met' if slowest >= TARGET_RATE else 'NOT met'
    print(f"  target >= {TARGET_RATE:g} x real time: {verdict}")

    # lanes: the plant alone, L cases side by side; CPU time (this shared machine's other jobs
    # add wall time, not CPU time), best of 3
    span = 2.0
    n_l = int(round(span / T))
    print(f"\nlanes (plant alone, constant voltage, {span:g} s per case, step_lanes with L "
          f"cases side by side; the closed loop uses {LANES}): CPU time per case-step")
    per_step = {}
    for L in (1, 2, 4, 8, 16, 32, 64):
        X = np.tile(x0[:, None], (1, L))
        run_lanes(p, X.copy(), u_hold, T, sub, 2)                       # warm up
        best = math.inf
        for _ in range(3):
            X = np.tile(x0[:, None], (1, L))
            c0 = time.process_time()
            assert run_lanes(p, X, u_hold, T, sub, n_l) == n_l
            best = min(best, time.process_time() - c0)
        per_step[L] = best / (n_l * L)
        print(f"  L = {L:2d}: {per_step[L] * 1e9:6.0f} ns   x{per_step[1] / per_step[L]:.2f} "
              "against one lane")

    # batched: B independent closed-loop PID cases (e.g. a tuner's population), disturbance
    # amplitude swept over the paper's 0.1 .. 1.0 N m on limb 1
    span = 2.0
    n_b = int(round(span / T))
    print(f"\nbatched closed loop (PID in numpy per period + batch kernel), {span:g} s per case; "
          "case-seconds per wall second:")
    for B in (50, 200):
        rng = np.random.default_rng(0)
        gains = np.array([KP, KI, KD]) * rng.uniform(0.8, 1.2, (B, 3))
        amp = np.linspace(0.1, 1.0, B)
        freq = np.full(B, 0.5)
        limb = np.ones(B, dtype=np.int64)
        results = {}
        for name, kern in (("serial", step_batch_serial_kernel),
                           ("prange", step_batch_parallel_kernel)):
            X = np.tile(x0, (B, 1))
            ok = np.ones(B, bool)
            kern(p, X.copy(), np.zeros((B, 3)), 0.0, T, sub, amp, freq, limb, ok)   # warm up

            def batch():
                X = np.tile(x0, (B, 1))
                integ = np.zeros((B, 3))
                for k in range(n_b):
                    e = (th_ref[k] - X[:, :3]) * DEG
                    integ += e * T
                    U = np.clip(gains[:, :1] * e + gains[:, 1:2] * integ
                                + gains[:, 2:] * (thd_ref[k] - X[:, 3:6]) * DEG,
                                -p[P_VMAX], p[P_VMAX])
                    kern(p, X, U, k * T, T, sub, amp, freq, limb, ok)
                return X

            t_batch, X = timed(batch, repeat=2)
            results[name] = B * span / t_batch
        print(f"  B = {B:3d}: serial {results['serial']:8.0f}   prange {results['prange']:8.0f}   "
              f"(x{results['prange'] / results['serial']:.2f} from threads; single njit run "
              f"{rate_b:.0f})")
    if slowest < TARGET_RATE:
        print(f"bench_plant: target missed: {slowest:.0f} x real time < {TARGET_RATE:g} x",
              file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
