"""What a lab rig's controller sees and what its motor gets, one limb at a time: the kernels of
the non-ideal loop (encoder, angle noise, velocity estimate, command delay, voltage resolution).

Each effect has a setting that turns it off, and off is exact: the ideal loop's numbers pass
through unchanged.

- encoder: an incremental encoder on the motor shaft resolves q = 2 pi / (counts N) [rad] of
  joint angle (counts per motor revolution after quadrature, N the gear ratio); the reading is
  the nearest multiple of q (round half up, the same on every CPU). counts = 0: exact angle.
- angle noise: white Gaussian noise of standard deviation sigma [rad] added to the angle before
  it is read (it moves the reading across counts, as jitter does). sigma = 0: none.
- velocity: the backward difference of the measured angle through a first-order low-pass of
  cut-off f_c [Hz], discretised exactly for a held input: w_k = w_k-1 + a (d_k - w_k-1),
  a = 1 - exp(-2 pi f_c T). f_c = 0: the true velocity (the ideal loop).
- delay: the command computed from the measurement of step k is applied over
  [t_k+d, t_k+d+1]; until then the motor holds the command before it. d = 0: none.
- voltage resolution: a sign-magnitude PWM (or DAC) of b bits over +/- V_max applies the nearest
  multiple of V_max / (2^b - 1) within the rails. b = 0: the real-valued voltage.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True, error_model='numpy')
def encoder_resolution(counts: float, gear_ratio: float) -> float:
    """Joint-angle resolution q [rad] of `counts` per motor revolution behind `gear_ratio`
    (0 when counts is 0: no quantisation)."""
    if counts <= 0.0:
        return 0.0
    return 2.0 * math.pi / (counts * gear_ratio)


@njit(cache=True, error_model='numpy')
def quantise(value: float, step: float) -> float:
    """The nearest multiple of `step` (half up); `value` itself when step is 0."""
    if step <= 0.0:
        return value
    return step * math.floor(value / step + 0.5)


@njit(cache=True, error_model='numpy')
def measured_angle(theta: float, noise: float, resolution: float) -> float:
    """The angle [rad] the controller reads: theta plus `noise` (one draw, [rad]) read by an
    encoder of `resolution` [rad] (0: exact)."""
    return quantise(theta + noise, resolution)


@njit(cache=True, error_model='numpy')
def lowpass_gain(cutoff_hz: float, period: float) -> float:
    """a = 1 - exp(-2 pi f_c T) of the first-order low-pass (0 when f_c is 0)."""
    if cutoff_hz <= 0.0:
        return 0.0
    return 1.0 - math.exp(-2.0 * math.pi * cutoff_hz * period)


@njit(cache=True, error_model='numpy')
def estimated_velocity(previous_estimate: float, angle: float, previous_angle: float,
                       period: float, gain: float) -> float:
    """The next velocity estimate [rad/s]: the backward difference of the measured angles
    [rad] over `period` [s], filtered with `gain` (`lowpass_gain`)."""
    difference = (angle - previous_angle) / period
    return previous_estimate + gain * (difference - previous_estimate)


@njit(cache=True, error_model='numpy')
def delay_command(line: np.ndarray, head: int, command: float) -> tuple[float, int]:
    """Push `command` [V] into the delay line `line` (length d, the commands not yet applied,
    oldest at `head`) and pop the one to apply now: (applied [V], new head). An empty line (d
    = 0) applies `command` itself."""
    d = line.shape[0]
    if d == 0:
        return command, head
    applied = line[head]
    line[head] = command
    return applied, (head + 1) % d


@njit(cache=True, error_model='numpy')
def pwm_step(bits: int, v_max: float) -> float:
    """The voltage resolution [V] of a sign-magnitude PWM of `bits` over +/- v_max (0: none)."""
    if bits <= 0:
        return 0.0
    return v_max / (2.0 ** bits - 1.0)


@njit(cache=True, error_model='numpy')
def applied_voltage(u: float, v_max: float, step: float) -> float:
    """The voltage [V] the motor gets for a command u already within +/- v_max: the nearest
    level of the PWM (`pwm_step`), never beyond the rails."""
    q = quantise(u, step)
    return min(max(q, -v_max), v_max)
