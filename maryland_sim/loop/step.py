"""One control step of the rig: the single definition the batched runner and the nodes share.

At step k (t_k = k T) each limb i goes through, in this order (DESIGN.md, "Lockstep"):

1. `tracking_error`: e = theta_ref - theta [rad], de = thetadot_ref - thetadot [rad/s];
2. `first_violation`: the run stops at step k, before any update of that step, when an error
   is not finite or |e| > the run's error bound (limbs checked 1, 2, 3; the first one is named,
   `failure_message` says it); step k then counts for no limb;
3. `apply_switch`: a switch queued for step k is applied at the step boundary;
4. `limb_step`: the controller update, the voltage saturated to +/- V_max and its flag: a step is
   saturated when the applied voltage was clipped, |u_raw| > V_max (a raw output exactly at the
   limit is applied as it is);
5. `accumulate_figures`: the figures of merit summed per step (metrics.figures_from_accumulator
   finishes them), the same kernel for a run in memory and for a recorded series.

`runner._closed_loop` calls these kernels for every case of a batch; the nodes call the same
kernels one limb at a time: the trajectory node calls 1 and 2 (it knows all three errors), the
controller node 3 and 4 through `LimbLoop`. So the two paths cannot drift apart.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from maryland_control.controllers import (G_STATE_SIZE, KIND_NAMES, controller_activate,
                                          controller_retune, controller_update, kind_code,
                                          output_clipped)
from maryland_control.fractional import KERNEL_OPTIONS

# Why a run stopped early (a failure code).
FAIL_NONE, FAIL_NOT_FINITE, FAIL_ERROR_BOUND = 0, 1, 2
FAIL_REASONS = {
    FAIL_NOT_FINITE: "the state stopped being finite or the platform could not be assembled",
    FAIL_ERROR_BOUND: "the tracking error exceeded the run's error bound",
}
# Figures accumulated per limb (acc[ACC_*]): sum e^2, sum |e|, sum t |e|, max |e|, sum u^2,
# saturated steps, steps.
ACC_SSE, ACC_ABS, ACC_TABS, ACC_MAXABS, ACC_EFFORT, ACC_SAT, ACC_COUNT, ACC_SIZE = range(8)


def failure_message(code: int, limb: int, t: float, error_bound_deg: float) -> str:
    """The one-line verdict of a run stopped at t [s] naming `limb` (1-3; 0: the platform)."""
    who = f"limb {limb}" if limb else "the platform"
    text = f"{who} at t = {t:.3f} s: {FAIL_REASONS[code]}"
    if code == FAIL_ERROR_BOUND:
        text += f" ({error_bound_deg:g} deg)"
    return text


def command_fault(limb: int, msg_limb: int, voltage: float) -> str:
    """Why a command received for `limb` cannot be applied, or '' when it can: the one rule the
    simulator rejects commands by and the analysis leaves them out by. A command must carry its
    limb (or 0) and a finite voltage [V]; a voltage beyond +/- V_max is not a fault (the motor
    applies it clipped)."""
    if msg_limb not in (0, limb):
        return f"it carries limb {msg_limb}"
    if not math.isfinite(voltage):
        return f"its voltage is not finite ({voltage})"
    return ""


#: How far an error may be from its reference minus its position [rad] (or the rates [rad/s]):
#: the trajectory node computes it as exactly that difference (`tracking_error`).
CONSISTENCY_TOLERANCE = 1e-9


def error_fault(limb: int, msg_limb: int, error: float, error_rate: float, reference: float,
                reference_rate: float, position: float, velocity: float) -> str:
    """Why an error message received for `limb` must not reach its controller, or '' when it
    may: the one rule the controller node rejects error messages by and the analysis leaves
    them out by. It must carry its limb (or 0), finite values, and an error that is its
    reference minus its position [rad] (the rate likewise [rad/s]) within
    CONSISTENCY_TOLERANCE."""
    if msg_limb not in (0, limb):
        return f"it carries limb {msg_limb}"
    if not (math.isfinite(error) and math.isfinite(error_rate)):
        return f"non-finite error ({error}, {error_rate})"
    if abs(error - (reference - position)) > CONSISTENCY_TOLERANCE:
        return (f"its error {error:.6g} rad is not its reference minus its position "
                f"({reference:.6g} - {position:.6g} rad)")
    if abs(error_rate - (reference_rate - velocity)) > CONSISTENCY_TOLERANCE:
        return (f"its error rate {error_rate:.6g} rad/s is not its reference rate minus its "
                f"velocity ({reference_rate:.6g} - {velocity:.6g} rad/s)")
    return ""


@njit(**KERNEL_OPTIONS)
def tracking_error(theta_ref, thetadot_ref, theta, thetadot):
    """(e [rad], de/dt [rad/s]) of one joint from its reference and its measured state."""
    return theta_ref - theta, thetadot_ref - thetadot


@njit(**KERNEL_OPTIONS)
def error_bound_violated(e, bound):
    """Failure code of one error e [rad] against the bound [rad]: FAIL_NONE when within it."""
    if not math.isfinite(e):
        return FAIL_NOT_FINITE
    if abs(e) > bound:
        return FAIL_ERROR_BOUND
    return FAIL_NONE


@njit(**KERNEL_OPTIONS)
def first_violation(e, edot, bound):
    """(code, limb 1-3) of the first limb whose error e[i] [rad] (or rate) breaks the run, or
    (FAIL_NONE, 0). A non-finite rate counts as a non-finite state."""
    for i in range(e.shape[0]):
        code = error_bound_violated(e[i], bound)
        if code == FAIL_NONE and not math.isfinite(edot[i]):
            code = FAIL_NOT_FINITE
        if code != FAIL_NONE:
            return code, i + 1
    return FAIL_NONE, 0


@njit(**KERNEL_OPTIONS)
def apply_switch(kind, gains, state, scratch, new_kind, new_gains, same_options, e, edot, T,
                 v_max, last_command):
    """Switch one limb at a step boundary, before that step's update; returns the kind now running.

    The same controller with the same options takes the new gains with its memories kept (its
    next output is what the old gains would have given: `controller_retune`); another controller
    (or other options) starts from zero memories and outputs `last_command` [V] first
    (`controller_activate`). The caller then runs on `new_gains`.
    """
    if new_kind == kind and same_options:
        controller_retune(kind, gains, new_gains, state, scratch, e, edot, T, v_max)
    else:
        controller_activate(new_kind, new_gains, state, True, last_command)
    return new_kind


@njit(**KERNEL_OPTIONS)
def limb_step(kind, gains, state, e, edot, T, v_max):
    """One controller update: (applied voltage in [-v_max, v_max] [V], saturated: it was clipped)."""
    u = controller_update(kind, gains, state, e, edot, T, v_max)
    return u, output_clipped(state, v_max)


@njit(**KERNEL_OPTIONS)
def accumulate_figures(acc, t, e, u, saturated):
    """Add step t [s] with error e [rad], applied u [V] and its flag to the figures row `acc`."""
    ae = abs(e)
    acc[ACC_SSE] += e * e
    acc[ACC_ABS] += ae
    acc[ACC_TABS] += t * ae
    if ae > acc[ACC_MAXABS]:
        acc[ACC_MAXABS] = ae
    acc[ACC_EFFORT] += u * u
    if saturated:
        acc[ACC_SAT] += 1.0
    acc[ACC_COUNT] += 1.0


@njit(**KERNEL_OPTIONS)
def accumulate_series(acc, t, e, u, saturated):
    """`accumulate_figures` over recorded per-step arrays, in step order."""
    for k in range(e.shape[0]):
        accumulate_figures(acc, t[k], e[k], u[k], saturated[k])


class LimbLoop:
    """One limb's controller as a node runs it: the runner's step kernels on one limb's arrays.

    `switch` applies a switch at the current step boundary (call it before that step's `step`);
    `step` returns (voltage [V], saturated). `controller` names the kind running.
    """

    def __init__(self, controller: str, gains: np.ndarray, period: float, v_max: float):
        self.kind = kind_code(controller)
        self.gains = gains
        self._state = np.zeros(int(gains[G_STATE_SIZE]))
        self._scratch = np.empty_like(self._state)
        self.period, self.v_max = float(period), float(v_max)
        self.last_command = 0.0
        controller_activate(self.kind, self.gains, self._state, False, 0.0)

    @property
    def controller(self) -> str:
        return KIND_NAMES[self.kind]

    @property
    def state(self) -> np.ndarray:
        """A copy of the controller's kernel state."""
        return self._state.copy()

    def switch(self, controller: str, gains: np.ndarray, same_options: bool, error: float,
               error_rate: float) -> None:
        """Run `controller` on kernel `gains` from this step on (see `apply_switch`); error [rad]
        and error_rate [rad/s] are this step's."""
        kind = kind_code(controller)
        if not (kind == self.kind and same_options):
            # another controller: fresh memories of its own layout
            self._state = np.zeros(int(gains[G_STATE_SIZE]))
            self._scratch = np.empty_like(self._state)
        self.kind = apply_switch(self.kind, self.gains, self._state, self._scratch, kind, gains,
                                 same_options, float(error), float(error_rate), self.period,
                                 self.v_max, self.last_command)
        self.gains = gains

    def step(self, error: float, error_rate: float) -> tuple[float, bool]:
        """This step's voltage [V] for error [rad] and its rate [rad/s], and its saturation flag."""
        u, saturated = limb_step(self.kind, self.gains, self._state, float(error),
                                 float(error_rate), self.period, self.v_max)
        self.last_command = float(u)
        return self.last_command, bool(saturated)
