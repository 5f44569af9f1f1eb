"""Gain and phase margins of the sampled loop at the home pose: the paper's stability claim,
tested on the loop the runner plays (its period, its command delay, its velocity estimate).

- the plant linearised at rest at the home pose (`linear_plant`): x' = A dx + B du about the
  state holding the platform (angles from the inverse kinematics, the holding currents, zero
  velocity) and its holding voltages, A and B by central differences of the model's derivative
  (`plant.derivative_kernel`), then held over each period (zero-order hold, scipy.signal); the
  Coulomb friction is left out (its tanh has the slope F_c / v_s at rest, 100 N m s/rad on the
  lab rig: an artefact of the smoothing's scale, where a real joint either sticks or slides);
- each controller's small-signal response to the error e and its rate ed (`controller_response`,
  V/rad and V s/rad): PID exactly (the rectangle integral T / (1 - z^-1)); FOPID through the
  fractional operators' discrete blocks as the runner builds them (`fractional.
  block_frequency_response`); the fuzzy ones about zero error, their fuzzy map replaced by its
  slopes there (central differences of the map the kernels evaluate);
- the velocity the controller sees: the true one (ideal), or the filtered backward difference of
  the angle (`loop.lab`); the command reaches the motor d samples later;
- the loop broken at limb 1's command with limbs 2 and 3 closed (loop at a time):
  L1 = H11 - H1r (I + Hrr)^-1 Hr1, H = z^-d (C_e G_theta + C_ed G_velocity), negative feedback;
- `margins`: the phase crossovers (L on the negative real axis, the Nyquist frequency included)
  and the gain crossovers (|L| = 1) of a loop's response on a fine grid of (0, pi/T], each
  crossing interpolated linearly; the gain margin 1/|L| [dB] above 0 dB nearest it (how much
  the loop gain may rise), the one below 0 dB nearest it (how much it may fall: the plant at the
  home pose is open-loop unstable, so too little gain destabilises it too) and the phase margin
  180 deg + arg L nearest 0;
- `closed_loop_poles`: the poles of the whole linearised sampled loop (the three limbs, their
  controllers in state space, the velocity estimate and the delay line), so that the margins
  are read with the loop's stability beside them (a margin of an unstable loop is no margin).
"""

from __future__ import annotations

import dataclasses
import math
from typing import Callable, Sequence

import numpy as np

from maryland_control import fractional as fr
from maryland_control import fuzzy as fz
from maryland_control.controllers import G_OP_DER, G_OP_INT, G_OP_SIG, R2D, gains_vector
from maryland_control.gains import ControllersConfig
from maryland_sim.base.config import P_KT, P_N, P_R, Rig, Run
from maryland_sim.loop.lab import LAB_DELAY, LAB_GAIN, lab_vector
from maryland_sim.model.dynamics import static_torques
from maryland_sim.model.kinematics import inverse_kinematics
from maryland_sim.model.plant import derivative_kernel

GRID_POINTS = 4000          # frequencies of the grid, log-spaced up to the Nyquist frequency
LOWEST_HZ = 0.01            # its lowest frequency [Hz]
CURVE_POINTS = 300          # frequencies of the Nyquist curve a study keeps per gain set
FUZZY_STEP = 1e-4           # central-difference step of the fuzzy map's slopes (its inputs)


def equilibrium(rig: Rig) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(p, x, u): the parameter vector of `rig` without Coulomb friction, the state (9,) at rest
    at the home pose holding the platform (the holding currents) and the holding voltages (3,)
    [V]."""
    p = dataclasses.replace(rig, friction=dataclasses.replace(rig.friction, coulomb=0.0)).vector()
    home = np.asarray(rig.home, float)
    x = np.zeros(9)
    x[:3] = inverse_kinematics(p, home)
    x[6:] = static_torques(p, home) / (p[P_N] * p[P_KT])
    return p, x, p[P_R] * x[6:]


def _derivative(p, x, u) -> np.ndarray:
    out = np.empty(9)
    if not derivative_kernel(p, np.ascontiguousarray(x), np.ascontiguousarray(u), np.zeros(3),
                             out):
        raise ValueError("margins: the platform cannot be assembled at the home pose")
    return out


def linear_plant(rig: Rig, run: Run) -> tuple[np.ndarray, np.ndarray]:
    """(Ad, Bd): the plant at the home pose linearised and held over the period T (ZOH), state
    deviations (theta, thetadot, current) and voltage deviations."""
    from scipy.signal import cont2discrete

    p, x0, u0 = equilibrium(rig)
    A, B = np.empty((9, 9)), np.empty((9, 3))
    for j in range(9):
        h = 1e-6 * max(1.0, abs(x0[j]))
        dx = np.zeros(9)
        dx[j] = h
        A[:, j] = (_derivative(p, x0 + dx, u0) - _derivative(p, x0 - dx, u0)) / (2 * h)
    for j in range(3):
        du = np.zeros(3)
        du[j] = 1e-6
        B[:, j] = (_derivative(p, x0, u0 + du) - _derivative(p, x0, u0 - du)) / 2e-6
    Ad, Bd, *_ = cont2discrete((A, B, np.eye(9), np.zeros((9, 3))), run.period, method="zoh")
    return Ad, Bd


def plant_response(Ad: np.ndarray, Bd: np.ndarray, z: np.ndarray) -> tuple[np.ndarray, ...]:
    """(G_theta, G_thetadot), each (n, 3, 3): the sampled angles' and velocities' response to
    the voltages at the points z (n,) (rad/V, rad/(V s))."""
    n = Ad.shape[0]
    X = np.linalg.solve(z[:, None, None] * np.eye(n)[None] - Ad[None], np.broadcast_to(
        Bd, (z.size,) + Bd.shape))
    return X[:, :3, :], X[:, 3:6, :]


def fuzzy_slopes(inference: str, grid_points: int) -> tuple[float, float]:
    """(dF/dX1, dF/dX2) of the LLFC's fuzzy map F_LL at (0, 0), by central differences."""
    h = FUZZY_STEP
    f = fz.llfc_surface(np.array([h, -h, 0.0, 0.0]), np.array([0.0, 0.0, h, -h]), inference,
                        grid_points)
    return float((f[0] - f[1]) / (2 * h)), float((f[2] - f[3]) / (2 * h))


def controller_response(controller: str, cfg: ControllersConfig, run: Run,
                        z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(C_e, C_ed) (n,) of `controller` with the gains of `cfg`: its small-signal command [V]
    per radian of error and per rad/s of error rate at the points z (see the module)."""
    g = cfg.gains(controller)
    opts = cfg.options
    vec = gains_vector(g, opts, run.period, run.steps)
    T = run.period
    zi = 1.0 / z
    omega = np.angle(z) / T

    def block(slot):
        o = int(vec[slot])
        blk = vec[o:o + int(vec[o + fr.OP_LEN])]
        return fr.block_frequency_response(blk, T, omega)

    zero = np.zeros(z.shape, complex)
    if controller == "pid":
        return R2D * (g.kp + g.ki * T / (1.0 - zi)), zero + R2D * g.kd
    if controller == "llfc":
        f1, f2 = fuzzy_slopes(opts.fuzzy.inference, opts.fuzzy.grid_points)
        return zero - R2D * g.ku * g.k1 * f1, zero - R2D * g.ku * g.k2 * f2
    fopid = g.kp + g.ki * block(G_OP_INT) + g.kd * block(G_OP_DER)
    if controller == "fopid":
        return R2D * fopid, zero
    if controller == "fofp_fopid":
        f1, f2 = fuzzy_slopes(opts.fuzzy.inference, opts.fuzzy.grid_points)
        pre = 1.0 - g.ku * (g.k1 * f1 + g.k2 * f2 * block(G_OP_SIG))
        return R2D * pre * fopid, zero
    raise ValueError(f"margins: no small-signal model of controller {controller!r}")


# --------------------------------------------------------------------------------------------
# The controllers' small-signal e-paths in state space (A, B, C, D), SISO, x_k+1 = A x + B e,
# u = C x + D e: what `closed_loop_poles` closes the plant with.
# --------------------------------------------------------------------------------------------
def _static(k: float) -> tuple:
    return np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), np.array([[float(k)]])


def _series(first: tuple, second: tuple) -> tuple:
    """`second` driven by the output of `first`."""
    A1, B1, C1, D1 = first
    A2, B2, C2, D2 = second
    n1, n2 = A1.shape[0], A2.shape[0]
    A = np.zeros((n1 + n2, n1 + n2))
    A[:n1, :n1], A[n1:, :n1], A[n1:, n1:] = A1, B2 @ C1, A2
    return A, np.vstack([B1, B2 @ D1]), np.hstack([D2 @ C1, C2]), D2 @ D1


def _parallel(*systems: tuple) -> tuple:
    """The sum of the outputs of `systems` driven by one input."""
    n = sum(S[0].shape[0] for S in systems)
    A, B, C, D = np.zeros((n, n)), np.zeros((n, 1)), np.zeros((1, n)), np.zeros((1, 1))
    j = 0
    for Ai, Bi, Ci, Di in systems:
        m = Ai.shape[0]
        A[j:j + m, j:j + m], B[j:j + m], C[:, j:j + m] = Ai, Bi, Ci
        D += Di
        j += m
    return A, B, C, D


def _scaled(S: tuple, k: float) -> tuple:
    A, B, C, D = S
    return A, B, C * k, D * k


def _operator_ss(vec: np.ndarray, slot: int) -> tuple | None:
    """A fractional operator's block (at gains slot `slot`) in state space: the Oustaloup
    cascade, a section y = b0 x + s, s' = b1 x - a1 y, as `fractional` steps it (None for a
    Grunwald-Letnikov block: its memory is too long a state)."""
    o = int(vec[slot])
    if int(vec[o + fr.OP_METHOD]) != fr.METHOD_OUSTALOUP:
        return None
    S = _static(1.0)
    for i in range(int(vec[o + fr.OP_N])):           # section 0 first, as the kernel runs them
        b0, b1, a1 = vec[o + fr.OP_COEF + 3 * i: o + fr.OP_COEF + 3 * i + 3]
        section = (np.array([[-a1]]), np.array([[b1 - a1 * b0]]), np.array([[1.0]]),
                   np.array([[b0]]))
        S = _series(S, section)
    return _scaled(S, vec[o + fr.OP_GAIN])


def controller_ss(controller: str, cfg: ControllersConfig, run: Run) -> tuple | None:
    """(A, B, C, D, C_ed): the e-path of `controller` in state space [V/rad] and its static
    gain on the error rate [V s/rad] (`controller_response`'s, in state space); None when an
    operator is not one (Grunwald-Letnikov)."""
    g = cfg.gains(controller)
    opts = cfg.options
    if controller == "pid":
        integral = (np.array([[1.0]]), np.array([[run.period]]), np.array([[g.ki]]),
                    np.array([[g.ki * run.period]]))
        return (*_scaled(_parallel(_static(g.kp), integral), R2D), R2D * g.kd)
    if controller == "llfc":
        f1, f2 = fuzzy_slopes(opts.fuzzy.inference, opts.fuzzy.grid_points)
        return (*_static(-R2D * g.ku * g.k1 * f1), -R2D * g.ku * g.k2 * f2)
    vec = gains_vector(g, opts, run.period, run.steps)
    op_int, op_der = _operator_ss(vec, G_OP_INT), _operator_ss(vec, G_OP_DER)
    if op_int is None or op_der is None:
        return None
    S = _parallel(_static(g.kp), _scaled(op_int, g.ki), _scaled(op_der, g.kd))
    if controller == "fofp_fopid":
        sigma = _operator_ss(vec, G_OP_SIG)
        if sigma is None:
            return None
        f1, f2 = fuzzy_slopes(opts.fuzzy.inference, opts.fuzzy.grid_points)
        pre = _parallel(_static(1.0 - g.ku * g.k1 * f1), _scaled(sigma, -g.ku * g.k2 * f2))
        S = _series(pre, S)
    return (*_scaled(S, R2D), 0.0)


def closed_loop_poles(rig: Rig, run: Run, controller: str, cfg: ControllersConfig,
                      plant: tuple | None = None) -> np.ndarray | None:
    """The poles of the linearised sampled loop, every limb under `controller`: the state
    (plant deviations, the velocity estimate and angle of the step before, the controllers'
    states, the delay lines) advanced one step by one matrix; None when the controller has no
    state-space form here."""
    ss = controller_ss(controller, cfg, run)
    if ss is None:
        return None
    Ac, Bc, Cc, Dc, ced = ss
    Ad, Bd = linear_plant(rig, run) if plant is None else plant
    lab = lab_vector(rig, run)
    d, a, T = int(lab[LAB_DELAY]), float(lab[LAB_GAIN]), run.period
    nc = Ac.shape[0]
    # the state: x (9), w_k-1 (3), theta_k-1 (3), controller states (3 nc), delay line (3 d)
    ix, iw, ith, ic, il = 0, 9, 12, 15, 15 + 3 * nc
    n = il + 3 * d
    eye = np.eye(n)
    theta = eye[ix:ix + 3]
    w = ((1.0 - a) * eye[iw:iw + 3] + (a / T) * (theta - eye[ith:ith + 3]) if a > 0.0
         else eye[ix + 3:ix + 6])
    e, ed = -theta, -w
    cmd = np.zeros((3, n))
    M = np.zeros((n, n))
    for i in range(3):
        cs = slice(ic + i * nc, ic + (i + 1) * nc)
        cmd[i] = Cc[0] @ eye[cs] + Dc[0, 0] * e[i] + ced * ed[i]
        M[cs] = Ac @ eye[cs] + np.outer(Bc[:, 0], e[i])
    u = cmd if d == 0 else np.stack([eye[il + 3 * (d - 1) + i] for i in range(3)])
    M[ix:ix + 9] = Ad @ eye[ix:ix + 9] + Bd @ u
    M[iw:iw + 3], M[ith:ith + 3] = w, theta
    for j in range(d):                      # the line: cmd_k-1 .. cmd_k-d, newest first
        M[il + 3 * j: il + 3 * j + 3] = cmd if j == 0 else eye[il + 3 * (j - 1): il + 3 * j]
    return np.linalg.eigvals(M)


def limb_loop(rig: Rig, run: Run, controller: str, cfg: ControllersConfig,
              plant: tuple | None = None) -> Callable[[np.ndarray], np.ndarray]:
    """L1(z): the loop broken at limb 1's command, every limb under `controller` with `cfg`'s
    gains, limbs 2 and 3 closed (see the module). `plant`: `linear_plant`'s (Ad, Bd), if known."""
    Ad, Bd = linear_plant(rig, run) if plant is None else plant
    lab = lab_vector(rig, run)
    d, a, T = int(lab[LAB_DELAY]), float(lab[LAB_GAIN]), run.period

    def loop(z: np.ndarray) -> np.ndarray:
        z = np.asarray(z, complex)
        G, Gv = plant_response(Ad, Bd, z)
        if a > 0.0:                     # the filtered backward difference of the angle
            zi = 1.0 / z
            Gv = (a * (1.0 - zi) / T / (1.0 - (1.0 - a) * zi))[:, None, None] * G
        ce, ced = controller_response(controller, cfg, run, z)
        H = z[:, None, None] ** -d * (ce[:, None, None] * G + ced[:, None, None] * Gv)
        inner = np.linalg.solve(np.eye(2)[None] + H[:, 1:, 1:], H[:, 1:, :1])
        return H[:, 0, 0] - (H[:, :1, 1:] @ inner)[:, 0, 0]

    return loop


def _crossings(omega: np.ndarray, f: np.ndarray) -> list[tuple[int, float]]:
    """(index j, fraction s) of each sign change of f between omega[j] and omega[j+1], the root
    at omega[j] + s (omega[j+1] - omega[j]) by linear interpolation."""
    out = []
    for j in np.flatnonzero(np.signbit(f[:-1]) != np.signbit(f[1:])):
        s = f[j] / (f[j] - f[j + 1]) if f[j] != f[j + 1] else 0.0
        out.append((int(j), float(s)))
    return out


def margins(loop: Callable[[np.ndarray], np.ndarray], period: float,
            points: int = GRID_POINTS) -> dict:
    """The gain and phase margins of the negative-feedback loop L(z) (`loop`, vectorised over
    z) sampled at `period` [s]: every phase crossover (frequency [Hz], gain margin [dB]) and
    gain crossover (frequency [Hz], phase margin [deg]) on (0, pi/T], and the margins nearest
    instability (None where the loop has no such crossing)."""
    nyquist = math.pi / period
    omega = np.geomspace(2 * math.pi * LOWEST_HZ, nyquist, points)[:-1]
    L = loop(np.exp(1j * omega * period))
    phase_x, gain_x = [], []
    for j, s in _crossings(omega, L.imag):
        value = L[j] + s * (L[j + 1] - L[j])
        if value.real < 0.0:
            w = omega[j] + s * (omega[j + 1] - omega[j])
            phase_x.append({"hz": w / (2 * math.pi), "gm_db": -20.0 * math.log10(-value.real)})
    at_nyquist = complex(loop(np.array([-1.0 + 0j]))[0])
    if at_nyquist.real < 0.0:
        phase_x.append({"hz": 0.5 / period, "gm_db": -20.0 * math.log10(-at_nyquist.real)})
    for j, s in _crossings(omega, np.abs(L) - 1.0):
        value = L[j] + s * (L[j + 1] - L[j])
        w = omega[j] + s * (omega[j + 1] - omega[j])
        margin = 180.0 + math.degrees(np.angle(value))
        gain_x.append({"hz": w / (2 * math.pi), "pm_deg": (margin + 180.0) % 360.0 - 180.0})
    up = min((c for c in phase_x if c["gm_db"] > 0.0), key=lambda c: c["gm_db"], default=None)
    down = max((c for c in phase_x if c["gm_db"] <= 0.0), key=lambda c: c["gm_db"],
               default=None)
    nearest = min(gain_x, key=lambda c: abs(c["pm_deg"]), default=None)
    return {"gain_margin_db": up["gm_db"] if up else None,
            "phase_crossover_hz": up["hz"] if up else None,
            "gain_margin_low_db": down["gm_db"] if down else None,
            "low_crossover_hz": down["hz"] if down else None,
            "phase_margin_deg": nearest["pm_deg"] if nearest else None,
            "gain_crossover_hz": nearest["hz"] if nearest else None,
            "phase_crossovers": phase_x, "gain_crossovers": gain_x}


def gain_set_margins(rig: Rig, run: Run, sets: Sequence[tuple]) -> list[dict]:
    """The margins (`margins` of `limb_loop`) of each gain set ((label, controller,
    ControllersConfig)) on `rig`, with the plant's unstable poles at the home pose and the
    closed loop's spectral radius (the largest |pole|; stable below 1)."""
    plant = linear_plant(rig, run)
    unstable = int(np.count_nonzero(np.abs(np.linalg.eigvals(plant[0])) > 1.0))
    lab = lab_vector(rig, run)
    out = []
    omega = np.geomspace(2 * math.pi * LOWEST_HZ, math.pi / run.period, CURVE_POINTS)
    for label, c, cfg in sets:
        loop = limb_loop(rig, run, c, cfg, plant)
        curve = loop(np.exp(1j * omega * run.period))
        poles = closed_loop_poles(rig, run, c, cfg, plant)
        radius = None if poles is None else float(np.max(np.abs(poles)))
        out.append({"label": label, "controller": c, "delay": int(lab[LAB_DELAY]),
                    "velocity_filter_gain": float(lab[LAB_GAIN]),
                    "plant_unstable_poles": unstable,
                    "closed_loop_radius": radius,
                    "closed_loop_stable": None if radius is None else radius < 1.0,
                    **margins(loop, run.period),
                    "nyquist": {"hz": (omega / (2 * math.pi)).tolist(),
                                "re": curve.real.tolist(), "im": curve.imag.tolist()}})
    return out
