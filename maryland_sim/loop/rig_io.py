"""A lab rig's joint drivers and motor drives, one step at a time: what the simulator node does
with the kernels the runner's lanes use (`loop.lab`), so the graph's simulator is the hardware
of the offline loop, number for number.

`sense(k, x)` gives what the joint drivers report at step k (the measured angle and the
estimated velocity) from the true state x, once per step: a step published again reads the
same. `actuate(u)` gives what the motors get over the step for the controllers' commands u:
the commands d steps old at the drive's resolution. With the ideal rig both pass the true state
and the commands through unchanged, to the bit.
"""

from __future__ import annotations

import numpy as np

from maryland_sim.base.config import Rig, Run
from maryland_sim.loop.lab import (
    LAB_DELAY,
    LAB_GAIN,
    LAB_PWM_STEP,
    LAB_RESOLUTION,
    actuate_motor,
    angle_noise,
    lab_vector,
    sense_joint,
)


class RigIO:
    """The sensing and actuation of one rig's three limbs over a run."""

    def __init__(self, rig: Rig, run: Run):
        self.lab = lab_vector(rig, run)
        self.period, self.v_max = float(run.period), float(rig.motor.V_max)
        self.delay = int(self.lab[LAB_DELAY])
        self.pwm_step = float(self.lab[LAB_PWM_STEP])
        self.ideal = not self.lab.any()
        self.noise = np.stack([angle_noise(rig, run, limb, run.steps) for limb in (1, 2, 3)])
        self.reset()

    def reset(self) -> None:
        """At a run's start: nothing measured yet, every delay line at 0 V (motors unpowered)."""
        self.angle, self.rate = np.zeros(3), np.zeros(3)
        self.sensed_step = -1
        self.lines = np.zeros((3, self.delay))
        self.heads = np.zeros(3, np.int64)
        self.delayed = np.zeros(3)

    def sense(self, k: int, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(measured angles (3,) [rad], velocities (3,) [rad/s]) the drivers report at step k
        for the true state x (9,); computed at the first call of a step, kept for the others."""
        if k != self.sensed_step:
            for i in range(3):
                draw = float(self.noise[i, k]) if k < self.noise.shape[1] else 0.0
                self.angle[i], self.rate[i] = sense_joint(
                    float(x[i]), float(x[3 + i]), draw, self.lab, self.period,
                    float(self.angle[i]), float(self.rate[i]), k == 0)
            self.sensed_step = k
        return self.angle.copy(), self.rate.copy()

    def actuate(self, u: np.ndarray) -> np.ndarray:
        """The voltages (3,) [V] the motors get over this step for the commands u (3,) [V]
        (call once per integrated step). `delayed` is then the commands they come from, as
        the controllers sent them."""
        out = np.empty(3)
        for i in range(3):
            head = int(self.heads[i])
            self.delayed[i] = self.lines[i, head] if self.delay else float(u[i])
            out[i], self.heads[i] = actuate_motor(self.lines[i], head, float(u[i]), self.v_max,
                                                  self.lab)
        return out

    def summary(self) -> str:
        """The lab rig's settings in words, for the run's final status ('' on the ideal rig):
        the analysis reads the delay and the PWM step from it (`LAB_PATTERN` there)."""
        if self.ideal:
            return ""
        return (f"lab rig: delay {self.delay} sample(s), PWM step {self.pwm_step:.9g} V, "
                f"encoder step {self.lab[LAB_RESOLUTION]:.9g} rad, velocity filter gain "
                f"{self.lab[LAB_GAIN]:.9g}")
