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

The kernels allocate nothing and run per limb and step: compiled without reference counting
(`plant.HOT_KERNEL_OPTIONS`).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from maryland_sim.model.plant import HOT_KERNEL_OPTIONS


@njit(**HOT_KERNEL_OPTIONS)
def encoder_resolution(counts: float, gear_ratio: float) -> float:
    """Joint-angle resolution q [rad] of `counts` per motor revolution behind `gear_ratio`
    (0 when counts is 0: no quantisation)."""
    if counts <= 0.0:
        return 0.0
    return 2.0 * math.pi / (counts * gear_ratio)


@njit(**HOT_KERNEL_OPTIONS)
def quantise(value: float, step: float) -> float:
    """The nearest multiple of `step` (half up); `value` itself when step is 0."""
    if step <= 0.0:
        return value
    return step * math.floor(value / step + 0.5)


@njit(**HOT_KERNEL_OPTIONS)
def measured_angle(theta: float, noise: float, resolution: float) -> float:
    """The angle [rad] the controller reads: theta plus `noise` (one draw, [rad]) read by an
    encoder of `resolution` [rad] (0: exact)."""
    return quantise(theta + noise, resolution)


@njit(**HOT_KERNEL_OPTIONS)
def lowpass_gain(cutoff_hz: float, period: float) -> float:
    """a = 1 - exp(-2 pi f_c T) of the first-order low-pass (0 when f_c is 0)."""
    if cutoff_hz <= 0.0:
        return 0.0
    return 1.0 - math.exp(-2.0 * math.pi * cutoff_hz * period)


@njit(**HOT_KERNEL_OPTIONS)
def estimated_velocity(previous_estimate: float, angle: float, previous_angle: float,
                       period: float, gain: float) -> float:
    """The next velocity estimate [rad/s]: the backward difference of the measured angles
    [rad] over `period` [s], filtered with `gain` (`lowpass_gain`)."""
    difference = (angle - previous_angle) / period
    return previous_estimate + gain * (difference - previous_estimate)


@njit(**HOT_KERNEL_OPTIONS)
def delay_command(line: np.ndarray, head: int, command: float) -> tuple[float, int]:
    """Push `command` [V] into the delay line `line` (length d, the commands not yet applied,
    oldest at `head`) and pop the one to apply now: (applied [V], new head). An empty line (d
    = 0) applies `command` itself."""
    d = line.shape[0]
    if d == 0:
        return command, head
    applied = line[head]
    line[head] = command
    head += 1
    return applied, head if head < d else 0     # (head + 1) mod d, without an integer division


@njit(**HOT_KERNEL_OPTIONS)
def pwm_step(bits: int, v_max: float) -> float:
    """The voltage resolution [V] of a sign-magnitude PWM of `bits` over +/- v_max (0: none)."""
    if bits <= 0:
        return 0.0
    return v_max / (2.0 ** bits - 1.0)


@njit(**HOT_KERNEL_OPTIONS)
def applied_voltage(u: float, v_max: float, step: float) -> float:
    """The voltage [V] the motor gets for a command u already within +/- v_max: the nearest
    level of the PWM (`pwm_step`), never beyond the rails."""
    q = quantise(u, step)
    return min(max(q, -v_max), v_max)


# --------------------------------------------------------------------------------------------
# One joint's sensing and one motor's actuation at a step: the runner's lanes and the simulator
# node call these, so the two loops cannot drift apart.
# --------------------------------------------------------------------------------------------
# The lab settings of a run as the kernels take them (`lab_vector`): encoder resolution q [rad],
# low-pass gain a, delay d [samples], PWM step [V].
LAB_RESOLUTION, LAB_GAIN, LAB_DELAY, LAB_PWM_STEP, LAB_SIZE = range(5)


def lab_vector(rig, run) -> np.ndarray:
    """The settings (LAB_SIZE,) of `rig`'s sensing and actuation at `run`'s period: what the
    kernels below take (every entry 0 on the ideal rig)."""
    v = np.zeros(LAB_SIZE)
    s, a, mo = rig.sensing, rig.actuation, rig.motor
    v[LAB_RESOLUTION] = encoder_resolution(float(s.encoder_counts), mo.N)
    v[LAB_GAIN] = lowpass_gain(s.velocity_cutoff, run.period)
    v[LAB_DELAY] = a.delay
    v[LAB_PWM_STEP] = pwm_step(a.pwm_bits, mo.V_max)
    return v


def angle_noise(rig, run, limb: int, steps: int) -> np.ndarray:
    """Limb `limb`'s (1-3) angle noise [rad] at steps 0..steps-1: standard normal draws of a
    stream of its own, seeded by (run.noise_seed, limb) with numpy's Generator, times the rig's
    sigma. Empty when the rig has no angle noise. The same draws in the runner and the graph."""
    sigma = rig.sensing.angle_noise
    if sigma == 0.0:
        return np.zeros(0)
    draws = np.random.default_rng([run.noise_seed, limb]).standard_normal(steps)
    return sigma * draws


@njit(**HOT_KERNEL_OPTIONS)
def sense_joint(theta: float, thetadot: float, noise: float, lab: np.ndarray,
                period: float, previous_angle: float, previous_estimate: float,
                first: bool) -> tuple[float, float]:
    """What one joint's driver reports at a step: (measured angle [rad], velocity [rad/s]) of
    the true theta [rad], thetadot [rad/s] with this step's `noise` draw [rad] (0: none),
    `lab` from `lab_vector`. Without a velocity filter the velocity is the true one; with one,
    the filtered backward difference of the measured angles (previous_angle [rad] and
    previous_estimate [rad/s] are the step before's; at the `first` step the joint is at rest:
    no difference yet, the estimate 0)."""
    value = theta + noise if noise != 0.0 else theta
    angle = quantise(value, lab[LAB_RESOLUTION])
    gain = lab[LAB_GAIN]
    if gain == 0.0:
        return angle, thetadot
    if first:
        return angle, 0.0
    return angle, estimated_velocity(previous_estimate, angle, previous_angle, period, gain)


@njit(**HOT_KERNEL_OPTIONS)
def actuate_motor(line: np.ndarray, head: int, command: float, v_max: float,
                  lab: np.ndarray) -> tuple[float, int]:
    """What one motor gets over this step for the controller's `command` [V] (within +/- v_max):
    the command d steps old (`delay_command` over `line`, of length d), at the PWM's resolution.
    Returns (applied voltage [V], the line's new head). A command that is not finite passes as
    it is (the plant refuses it)."""
    applied, new_head = delay_command(line, head, command)
    step = lab[LAB_PWM_STEP]
    if step > 0.0 and math.isfinite(applied):
        applied = applied_voltage(applied, v_max, step)
    return applied, new_head
