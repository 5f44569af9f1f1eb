"""The four per-limb controllers: one compiled kernel, thin Python classes, a registry.

Contract of every controller (MODEL.md sections 6 and 10): input the joint error e [rad] and its
rate de/dt [rad/s] (SI), converted to degrees inside; output the armature voltage [V] saturated
to +/- v_max.  All memories start at zero.

* PID:        u = Kp e + KI I + KD de/dt, I_k = I_{k-1} + e_k T (rectangle incl. the current sample)
* FOPID:      u = Kp e + KI D^-lam e + KD D^mu e
* FOFP-FOPID: E = K1 e, DE = K2 D^sigma e, e* = e + Ku F(E, DE) (F = -F_LL), then FOPID on e*
* LLFC:       x = -e, u = Ku F_LL(K1 x, K2 dx/dt)

Anti-windup (conditional integration, one rule for all integrating controllers): when the output
before saturation lies beyond +/- v_max and the integrator's input (e, or e* for FOFP-FOPID) has
the same sign as that output, the current sample is not taken into the integrator: PID keeps
I_k = I_{k-1}; for D^-lam the sample enters the operator's memory as 0 (the step is undone and
redone with input 0).  For lam = 1 the two coincide, and the fractional integral's output then only
relaxes by its own memory instead of growing further into saturation.

Bumpless start: ``activate(last_command)`` resets every memory; the first update then outputs
exactly ``last_command`` and records the offset b = last_command - u_law, which decays as
b exp(-T / bumpless_tau) per step (offsets below 1e-290 V are flushed to 0 to keep the arithmetic
clear of subnormals).  ``activate(None)`` is a plain start with no offset.

Kernels (numba, fastmath off): ``controller_update(kind, gains, state, e_rad, edot_rad, T, v_max)``,
``controller_reset(kind, gains, state)``, ``controller_activate(kind, gains, state, has_last,
last_command)``.  The gains vector (``gains_vector(gains, options, period)``) and the state vector
(``state_size(kind, options)`` floats) have the layouts below; the kernels check kind, period and
sizes and raise ValueError on a mismatch (numba does not bounds-check: a short vector never gets
through).  Gains and state rows may be longer than needed (padding in a batched 2-D array).

numba's on-disk cache is keyed on every kernel source by `maryland_control.kernel_cache`.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Mapping

import numpy as np
from numba import njit

from . import fractional as fr
from . import fuzzy as fz
from .fractional import KERNEL_OPTIONS
from .gains import (
    GAINS_CLASSES,
    ControllerOptions,
    FOFPFOPIDGains,
    FOPIDGains,
    Gains,
    LLFCGains,
    PIDGains,
    check_options,
)
from .schema import build

PID, FOPID, FOFP_FOPID, LLFC = 0, 1, 2, 3
KIND_NAMES = tuple(GAINS_CLASSES)       # kind code -> name: the codes follow ControllersConfig
R2D = 180.0 / math.pi
OFFSET_FLUSH = 1e-290

# ---- gains vector layout (slots a kind does not use are 0) ---------------------------------
G_KIND = 0          # kind code, as float
G_PERIOD = 1        # period T the vector was built for [s]
G_DECAY = 2         # exp(-T / bumpless_tau)
G_STATE_SIZE = 3    # floats of state this vector needs
G_SIZE = 4          # length of this vector
G_KP, G_KI, G_KD = 5, 6, 7          # PID, FOPID, FOFP-FOPID
G_K1, G_K2, G_KU = 8, 9, 10         # FOFP-FOPID, LLFC
G_LAM, G_MU, G_SIGMA = 11, 12, 13   # fractional orders (informational: coefficients are in blocks)
G_OP_INT = 14       # offset of the D^-lam block (fractional.OP_* layout); FOPID, FOFP-FOPID
G_OP_DER = 15       # offset of the D^mu block
G_OP_SIG = 16       # offset of the D^sigma block (FOFP-FOPID)
G_FUZZY = 17        # offset of the fuzzy block (fuzzy.FZ_* layout); FOFP-FOPID, LLFC
G_FIXED = 18        # blocks follow from here

# ---- state vector layout --------------------------------------------------------------------
S_PENDING = 0       # 1.0: the next update outputs S_LAST (bumpless start)
S_LAST = 1          # last command handed to activate() [V]
S_OFFSET = 2        # bumpless offset b [V]
S_U = 3             # last output, saturated [V]
S_URAW = 4          # last output before saturation [V]
S_INT = 5           # PID integral I [deg s]
S_ESTAR = 6         # FOFP-FOPID: last pre-compensated error e* [deg]
S_FIXED = 7         # operator memories follow, at the offsets their blocks record


def kind_code(name: str) -> int:
    """Kind constant of a controller name ('pid' -> PID, ...)."""
    if name not in CONTROLLERS:
        raise ValueError(f"unknown controller {name!r}; expected one of {', '.join(CONTROLLERS)}")
    return KIND_NAMES.index(name)


def _op_state_len(options: ControllerOptions) -> int:
    f = options.fractional
    if f.method == "oustaloup":
        return 2 * (2 * f.order + 1)
    return 2 * (f.gl_memory + 1) + 2


def _n_ops(kind: int) -> int:
    return {PID: 0, FOPID: 2, FOFP_FOPID: 3, LLFC: 0}[kind]


def state_size(kind: int | str, options: ControllerOptions | None = None) -> int:
    """Length of the state vector of controller `kind` (code or name) with `options`."""
    options = ControllerOptions() if options is None else options
    if isinstance(kind, str):
        kind = kind_code(kind)
    if kind not in (PID, FOPID, FOFP_FOPID, LLFC):
        raise ValueError(f"unknown controller kind {kind!r}; expected 0..3 ("
                         + ", ".join(KIND_NAMES) + ")")
    return S_FIXED + _n_ops(kind) * _op_state_len(options)


def resolve_memory(options: ControllerOptions, steps: int | None) -> ControllerOptions:
    """`options` with a Grunwald-Letnikov full memory (gl_memory 0) sized to a run of `steps`
    control steps: steps - 1 past samples, so every sample since t = 0 counts. Options of another
    method, or of a short memory, are returned as they are."""
    fo = options.fractional
    if fo.method != "grunwald_letnikov" or fo.gl_memory > 0:
        return options
    if steps is None or int(steps) < 1:
        raise ValueError("options.fractional.gl_memory 0 (full memory) needs the run's length: "
                         f"give steps, the number of control steps of the run (got {steps!r})")
    return dataclasses.replace(options, fractional=dataclasses.replace(
        fo, gl_memory=max(1, int(steps) - 1)))


def gains_vector(gains, options: ControllerOptions | None = None,
                 period: float = 1e-3, steps: int | None = None) -> np.ndarray:
    """Flat gains vector of a gains dataclass (layout: G_* above) for sample period [s]; `steps`
    (the run's control steps) sizes a Grunwald-Letnikov full memory (`resolve_memory`)."""
    options = ControllerOptions() if options is None else options
    if not isinstance(options, ControllerOptions):
        raise TypeError(f"options must be a ControllerOptions, got {type(options).__name__}")
    options = resolve_memory(options, steps)
    check_options(options)
    if not (isinstance(period, (int, float)) and math.isfinite(period) and period > 0.0):
        raise ValueError(f"period must be a positive number of seconds, got {period!r}")
    kind = kind_code(gains.NAME)
    fo = options.fractional
    head = np.zeros(G_FIXED)
    head[G_KIND], head[G_PERIOD] = kind, period
    # bumpless offset: kept for good by the integrating controllers (it is the charge their
    # integral would have had, e.g. the voltage holding the platform up); it decays for the
    # static LLFC, whose own law then takes over
    head[G_DECAY] = 1.0 if kind != LLFC else math.exp(-period / options.bumpless_tau)
    blocks = []
    pos = G_FIXED
    spos = S_FIXED

    def add_op(slot, r):
        nonlocal pos, spos
        blk = fr.operator_block(r, period, fo.method, fo.omega_low, fo.omega_high, fo.order,
                                fo.gl_memory, fo.discretisation)
        blk[fr.OP_STATE] = spos
        head[slot] = pos
        blocks.append(blk)
        pos += blk.size
        spos += int(blk[fr.OP_STATE_LEN])

    def add_fuzzy():
        nonlocal pos
        blk = fz.fuzzy_block(options.fuzzy.inference, options.fuzzy.grid_points)
        head[G_FUZZY] = pos
        blocks.append(blk)
        pos += blk.size

    if kind in (PID, FOPID, FOFP_FOPID):
        head[G_KP], head[G_KI], head[G_KD] = gains.kp, gains.ki, gains.kd
    if kind in (FOFP_FOPID, LLFC):
        head[G_K1], head[G_K2], head[G_KU] = gains.k1, gains.k2, gains.ku
    if kind == FOFP_FOPID:
        head[G_SIGMA] = gains.sigma
        add_op(G_OP_SIG, gains.sigma)
    if kind in (FOPID, FOFP_FOPID):
        head[G_LAM], head[G_MU] = gains.lam, gains.mu
        add_op(G_OP_INT, -gains.lam)
        add_op(G_OP_DER, gains.mu)
    if kind in (FOFP_FOPID, LLFC):
        add_fuzzy()
    head[G_STATE_SIZE] = spos
    head[G_SIZE] = pos
    vec = np.concatenate([head] + blocks)
    assert spos == state_size(kind, options) and vec.size == pos
    return vec


# --------------------------------------------------------------------------------------------
# Kernels
# --------------------------------------------------------------------------------------------
@njit(**KERNEL_OPTIONS)
def _check(kind, gains, state):
    # One non-short-circuit test: cheap, and keeps numba from refcounting in the caller's loop.
    # (Numba does no bounds checking: a short state vector must never reach the kernel.)
    bad = ((gains.size < G_FIXED) | (int(gains[G_KIND]) != kind)
           | (gains.size < int(gains[G_SIZE])) | (state.size < int(gains[G_STATE_SIZE])))
    if bad:
        raise ValueError("controller kernel: gains vector of another kind, or gains/state "
                         "vector shorter than its layout")


@njit(**KERNEL_OPTIONS)
def controller_reset(kind, gains, state):
    """Zero every memory (plain start, no bumpless offset)."""
    _check(kind, gains, state)
    for i in range(state.size):
        state[i] = 0.0


@njit(**KERNEL_OPTIONS)
def controller_activate(kind, gains, state, has_last, last_command):
    """Reset; with `has_last`, the next update outputs `last_command` [V] (bumpless start)."""
    controller_reset(kind, gains, state)
    if has_last:
        state[S_PENDING] = 1.0
        state[S_LAST] = last_command


@njit(**KERNEL_OPTIONS)
def controller_retune(kind, old_gains, new_gains, state, scratch, e_rad, edot_rad, T, v_max):
    """Switch a running controller to new gains of the same kind, bumplessly, memories kept.

    The next update (with this e_rad, edot_rad) outputs what the old gains would have output
    for it; the difference between the two laws is carried as the bumpless offset (for good in
    the integrating controllers, decaying in the LLFC). `scratch` is a work array at least as
    long as `state` (the kernels do not allocate).
    """
    _check(kind, new_gains, state)
    for j in range(state.size):
        scratch[j] = state[j]
    u_old = controller_update(kind, old_gains, scratch[:state.size], e_rad, edot_rad, T, v_max)
    state[S_PENDING] = 1.0
    state[S_LAST] = u_old


@njit(**KERNEL_OPTIONS)
def controller_update(kind, gains, state, e_rad, edot_rad, T, v_max):
    """One control step: error e [rad], rate [rad/s], period T [s] -> voltage in [-v_max, v_max].

    Updates `state` in place. T must be the period the gains vector was built for.
    """
    return controller_update_shared(kind, gains, state, e_rad, edot_rad, T, v_max, gains,
                                    int(gains[G_FUZZY]))


@njit(**KERNEL_OPTIONS)
def controller_update_shared(kind, gains, state, e_rad, edot_rad, T, v_max, fuzzy, f):
    """`controller_update` reading the fuzzy block at fuzzy[f] instead of the gains' own: an
    equal copy (the same options) that many controllers share, so that the lanes of a batch
    keep one copy of the tables in the cache instead of one per lane and limb."""
    _check(kind, gains, state)
    if abs(T - gains[G_PERIOD]) > 1e-9 * gains[G_PERIOD]:
        raise ValueError("controller kernel: T differs from the period the gains were built for")
    e = e_rad * R2D
    ed = edot_rad * R2D
    pending = state[S_PENDING] != 0.0
    last = state[S_LAST]
    b = 0.0
    if not pending:
        b = state[S_OFFSET] * gains[G_DECAY]
        if abs(b) < OFFSET_FLUSH:
            b = 0.0
    kp, ki, kd = gains[G_KP], gains[G_KI], gains[G_KD]

    if kind == PID:
        i_old = state[S_INT]
        i_new = i_old + e * T
        u_law = kp * e + ki * i_new + kd * ed
        u_raw = last if pending else u_law + b
        if (u_raw > v_max or u_raw < -v_max) and e * u_raw > 0.0:
            i_new = i_old
            u_law = kp * e + ki * i_new + kd * ed
            u_raw = last if pending else u_law + b
        state[S_INT] = i_new
    elif kind == FOPID or kind == FOFP_FOPID:
        oi = int(gains[G_OP_INT])
        od = int(gains[G_OP_DER])
        x = e
        if kind == FOFP_FOPID:
            ds = fr.op_step(gains, int(gains[G_OP_SIG]), state, e, False)
            fe = -fz.llfc_eval(fuzzy, f, gains[G_K1] * e, gains[G_K2] * ds)
            x = e + gains[G_KU] * fe
            state[S_ESTAR] = x
        yi = fr.op_step(gains, oi, state, x, True)
        yd = fr.op_step(gains, od, state, x, False)
        u_law = kp * x + ki * yi + kd * yd
        u_raw = last if pending else u_law + b
        if (u_raw > v_max or u_raw < -v_max) and x * u_raw > 0.0:
            yi = fr.op_redo_zero(gains, oi, state)
            u_law = kp * x + ki * yi + kd * yd
            u_raw = last if pending else u_law + b
    elif kind == LLFC:
        u_law = gains[G_KU] * fz.llfc_eval(fuzzy, f, -gains[G_K1] * e, -gains[G_K2] * ed)
        u_raw = last if pending else u_law + b
    else:
        raise ValueError("controller kernel: unknown controller kind")

    if pending:
        b = last - u_law
        state[S_PENDING] = 0.0
    state[S_OFFSET] = b
    u = u_raw
    if u > v_max:
        u = v_max
    elif u < -v_max:
        u = -v_max
    state[S_U] = u
    state[S_URAW] = u_raw
    return u


@njit(**KERNEL_OPTIONS)
def output_clipped(state, v_max):
    """The saturation flag of the last update: its raw output was clipped, |u_raw| > v_max [V]
    (an output exactly at the limit is applied as it is, not clipped)."""
    return abs(state[S_URAW]) > v_max


@njit(**KERNEL_OPTIONS)
def controller_run(kind, gains, state, e_rad, edot_rad, T, v_max, out):
    """controller_update over sequences of errors and rates (for tests and benchmarks)."""
    for k in range(e_rad.size):
        out[k] = controller_update(kind, gains, state, e_rad[k], edot_rad[k], T, v_max)


# --------------------------------------------------------------------------------------------
# Python classes: a ros2_control-style lifecycle over the same kernels
# --------------------------------------------------------------------------------------------
class Controller:
    """Base of the four controllers: configure -> activate -> update ... -> deactivate.

    `update` returns exactly what `controller_update` returns for the same inputs, so the ROS
    node and the offline runner produce identical numbers.
    """

    KIND = -1
    GAINS: type[Gains] = Gains

    def __init__(self, gains=None, options: ControllerOptions | None = None,
                 period: float = 1e-3, v_max: float = 24.0, steps: int | None = None):
        self._active = False
        self.configure(gains, options, period, v_max, steps)

    @property
    def name(self) -> str:
        """Registry name ('pid', 'fopid', 'fofp_fopid', 'llfc')."""
        return KIND_NAMES[self.KIND]

    @property
    def kind(self) -> int:
        return self.KIND

    def configure(self, gains=None, options: ControllerOptions | None = None,
                  period: float = 1e-3, v_max: float = 24.0, steps: int | None = None) -> None:
        """Set gains (dataclass, mapping of its fields, or None = defaults), options, period [s]
        and saturation v_max [V] (`steps`, the run's control steps, sizes a Grunwald-Letnikov
        full memory); leaves the controller inactive with zero memories."""
        if gains is None:
            gains = self.GAINS()
        elif isinstance(gains, Mapping):
            gains = build(self.GAINS, gains, self.name)
        elif not isinstance(gains, self.GAINS):
            raise TypeError(f"{self.name}: gains must be {self.GAINS.__name__}, a mapping of its "
                            f"fields or None, got {type(gains).__name__}")
        options = ControllerOptions() if options is None else options
        if not (isinstance(v_max, (int, float)) and math.isfinite(v_max) and v_max > 0.0):
            raise ValueError(f"{self.name}: v_max must be a positive number of volts, "
                             f"got {v_max!r}")
        options = resolve_memory(options, steps)
        vec = gains_vector(gains, options, period)
        self.gains, self.options = gains, options
        self.period, self.v_max = float(period), float(v_max)
        self._g = vec
        self._s = np.zeros(int(vec[G_STATE_SIZE]))
        self._active = False

    def activate(self, last_command: float | None = None) -> None:
        """Reset memories and start; with last_command [V] the first output equals it (bumpless)."""
        if last_command is not None:
            last_command = float(last_command)
            if not math.isfinite(last_command):
                raise ValueError(f"{self.name}: last_command must be finite, got {last_command!r}")
        controller_activate(self.KIND, self._g, self._s, last_command is not None,
                            0.0 if last_command is None else last_command)
        self._active = True

    def retune(self, gains, error: float, error_rate: float) -> None:
        """Take new gains of this controller while it runs, bumplessly and with its memories
        kept: the next `update(error, error_rate)` [rad, rad/s] outputs what the old gains would
        have; the options and period stay as configured (see `controller_retune`)."""
        if isinstance(gains, Mapping):
            gains = build(self.GAINS, gains, self.name)
        elif not isinstance(gains, self.GAINS):
            raise TypeError(f"{self.name}: gains must be {self.GAINS.__name__} or a mapping of its "
                            f"fields, got {type(gains).__name__}")
        vec = gains_vector(gains, self.options, self.period)
        if int(vec[G_STATE_SIZE]) != self._s.size:
            raise ValueError(f"{self.name}: new gains need another state layout; activate instead")
        controller_retune(self.KIND, self._g, vec, self._s, np.empty_like(self._s), float(error),
                          float(error_rate), self.period, self.v_max)
        self.gains, self._g = gains, vec

    def deactivate(self) -> None:
        """Stop; `update` is refused until the next `activate`."""
        self._active = False

    @property
    def active(self) -> bool:
        return self._active

    def update(self, t: float, dt: float, error: float, error_rate: float) -> float:
        """Voltage [V] for error [rad] and error_rate [rad/s]; dt [s] must equal the period.

        t [s] is the sample time (part of the contract; these discrete laws do not use it).
        """
        if not self._active:
            raise RuntimeError(f"{self.name}: update() before activate()")
        if not abs(dt - self.period) <= 1e-9 * self.period:
            raise ValueError(f"{self.name}: dt = {dt!r} s differs from the configured period "
                             f"{self.period!r} s (the discrete operators are designed for it)")
        return controller_update(self.KIND, self._g, self._s, float(error), float(error_rate),
                                 self.period, self.v_max)

    @property
    def gains_vector(self) -> np.ndarray:
        """A copy of the kernel's gains vector."""
        return self._g.copy()

    @property
    def state(self) -> np.ndarray:
        """A copy of the kernel's state vector."""
        return self._s.copy()

    @property
    def saturated(self) -> bool:
        """Whether the last output was clipped to +/- v_max (`output_clipped`)."""
        return bool(output_clipped(self._s, self.v_max))

    @property
    def last_output(self) -> float:
        """Last saturated output [V] (0 before the first update)."""
        return float(self._s[S_U])


class PIDController(Controller):
    """u = Kp e + KI I + KD de/dt with conditional-integration anti-windup."""

    KIND = PID
    GAINS = PIDGains


class FOPIDController(Controller):
    """u = Kp e + KI D^-lam e + KD D^mu e."""

    KIND = FOPID
    GAINS = FOPIDGains


class FOFPFOPIDController(Controller):
    """Fractional-order fuzzy pre-compensator cascaded with an FOPID acting on e*."""

    KIND = FOFP_FOPID
    GAINS = FOFPFOPIDGains


class LLFCController(Controller):
    """Lyapunov-based fuzzy controller u = Ku F_LL(K1 x, K2 dx/dt), x = -e."""

    KIND = LLFC
    GAINS = LLFCGains


# The classes carry a Controller suffix because PID, FOPID, FOFP_FOPID and LLFC are the integer
# kind codes the compiled kernels (and a batched runner's njit loop) dispatch on.
CONTROLLERS = {cls.GAINS.NAME: cls for cls in sorted(
    (PIDController, FOPIDController, FOFPFOPIDController, LLFCController), key=lambda c: c.KIND)}
assert tuple(CONTROLLERS) == KIND_NAMES and all(
    KIND_NAMES[cls.KIND] == name for name, cls in CONTROLLERS.items())


def make_controller(name: str, gains=None, options: ControllerOptions | None = None,
                    period: float = 1e-3, v_max: float = 24.0,
                    steps: int | None = None) -> Controller:
    """A configured (inactive) controller by registry name; call `activate()` before `update()`.
    `steps` (the run's control steps) sizes a Grunwald-Letnikov full memory."""
    kind_code(name)
    return CONTROLLERS[name](gains, options, period, v_max, steps)


def kernel_inputs(name: str, gains=None, options: ControllerOptions | None = None,
                  period: float = 1e-3, steps: int | None = None
                  ) -> tuple[int, np.ndarray, np.ndarray]:
    """(kind, gains vector, zero state) for calling the kernels directly, e.g. in a runner."""
    c = make_controller(name, gains, options, period, steps=steps)
    return c.KIND, c._g, c._s
