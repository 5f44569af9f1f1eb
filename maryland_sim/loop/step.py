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

3 and 4 are the controller's part and live with the controllers (`maryland_control.limb`, taken
from there here). `runner._closed_loop` calls these kernels for every case of a batch; the nodes
call the same kernels one limb at a time: the trajectory node calls 1 and 2 (it knows all three
errors), the controller node 3 and 4 through `LimbLoop`. So the two paths cannot drift apart.
"""

from __future__ import annotations

import math

from numba import njit

from maryland_control.fractional import KERNEL_OPTIONS
from maryland_control.limb import (  # noqa: F401
    CONSISTENCY_TOLERANCE,
    LimbLoop,
    apply_switch,
    error_fault,  # (part of the step)
    limb_step,
    limb_step_shared,
)

# Why a run stopped early (a failure code).
FAIL_NONE, FAIL_NOT_FINITE, FAIL_ERROR_BOUND = 0, 1, 2
FAIL_REASONS = {
    FAIL_NOT_FINITE: "the state stopped being finite or the platform could not be assembled",
    FAIL_ERROR_BOUND: "the tracking error exceeded the run's error bound",
}
# Figures accumulated per limb (acc[ACC_*]): sum e^2, sum |e|, sum t |e|, max |e|, sum u^2,
# saturated steps, steps, sum (u - u_hold)^2, sum (u_k - u_k-1)^2.
(ACC_SSE, ACC_ABS, ACC_TABS, ACC_MAXABS, ACC_EFFORT, ACC_SAT, ACC_COUNT, ACC_HOLD, ACC_ACTIVITY,
 ACC_SIZE) = range(10)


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
def accumulate_figures(acc, t, e, u, saturated, u_hold, u_before):
    """Add step t [s] with error e [rad], applied u [V] and its flag to the figures row `acc`.

    u_hold [V] is the static holding voltage of the limb at this step's reference pose (the
    effort above it is summed), u_before [V] the voltage applied over the step before (0 before
    the first step of a run: the motor starts unpowered), for the activity sum (u - u_before)^2.
    """
    ae = abs(e)
    acc[ACC_SSE] += e * e
    acc[ACC_ABS] += ae
    acc[ACC_TABS] += t * ae
    if ae > acc[ACC_MAXABS]:
        acc[ACC_MAXABS] = ae
    acc[ACC_EFFORT] += u * u
    dh = u - u_hold
    acc[ACC_HOLD] += dh * dh
    du = u - u_before
    acc[ACC_ACTIVITY] += du * du
    if saturated:
        acc[ACC_SAT] += 1.0
    acc[ACC_COUNT] += 1.0


@njit(**KERNEL_OPTIONS)
def accumulate_series(acc, t, e, u, saturated, u_hold, u_before):
    """`accumulate_figures` over recorded per-step arrays, in step order; u_before [V] is the
    voltage applied before the first of them."""
    prev = u_before
    for k in range(e.shape[0]):
        accumulate_figures(acc, t[k], e[k], u[k], saturated[k], u_hold[k], prev)
        prev = u[k]

