"""One limb's controller over the kernels: the switch at a step boundary, the update and the
saturation flag.

These are the controller's part of the rig's one control step (`maryland_sim.loop.step`): the
batched runner calls `apply_switch` and `limb_step` for every case and limb, the controller node
calls them through `LimbLoop`, so the switch rule and the flag cannot differ between the two.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from maryland_control.controllers import (
    G_FUZZY,
    G_STATE_SIZE,
    KIND_NAMES,
    controller_activate,
    controller_retune,
    controller_update_shared,
    kind_code,
    output_clipped,
)
from maryland_control.fractional import KERNEL_OPTIONS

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
    """One controller update: (applied voltage in [-v_max, v_max] [V], saturated: it was
    clipped)."""
    return limb_step_shared(kind, gains, state, e, edot, T, v_max, gains, int(gains[G_FUZZY]))


@njit(**KERNEL_OPTIONS)
def limb_step_shared(kind, gains, state, e, edot, T, v_max, fuzzy, f):
    """`limb_step` with the fuzzy block read at fuzzy[f], an equal copy shared by many limbs
    (`controller_update_shared`)."""
    u = controller_update_shared(kind, gains, state, e, edot, T, v_max, fuzzy, f)
    return u, output_clipped(state, v_max)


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
