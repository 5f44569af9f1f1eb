"""Compile every kernel of the closed loop into numba's on-disk cache, once.

The offline runner, the nodes and the tests all load the same cached machine code
(`maryland_control.kernel_cache`); a cold cache costs each process that needs a kernel its own
compile.
Run before many processes start at once (the parallel test suite, a launch of separate
processes), so that they all load instead of compiling side by side:

    python -m maryland_sim.loop.precompile
"""

from __future__ import annotations

import dataclasses
import sys
import time

import numpy as np

from maryland_control.controllers import KIND_NAMES, gains_vector
from maryland_control.limb import LimbLoop
from maryland_sim.base.config import Rig, Run, load_controllers
from maryland_sim.loop.rig_io import RigIO
from maryland_sim.loop.runner import Case, Runner, platform_positions
from maryland_sim.loop.step import first_violation, tracking_error
from maryland_sim.model.plant import Plant, step_batch_kernel


def compile_kernels() -> None:
    """Run each compiled path once on a few steps: the batched runner (recorded and not, with and
    without a disturbance), the simulator's plant, sensors and drives and the batch kernel, a
    node's limb loop (an update and a switch) and the trajectory node's error kernels."""
    rig, run = Rig(), dataclasses.replace(Run(), duration=0.005)
    controllers = load_controllers()
    runner = Runner(rig, run, controllers)
    kinds = list(KIND_NAMES)
    cases = [Case((k, k, k), disturbance_amplitude=a) for k in kinds for a in (0.0, 0.5)]
    for record in (False, True):
        runner.simulate(cases, record=record)
    plant = Plant(rig, run)
    io = RigIO(rig, run)                            # the simulator node's sensors and drives
    io.sense(0, plant.state)
    plant.step(io.actuate(np.zeros(3)))
    plant.platform_position()
    plant.joint_torques()
    platform_positions(rig.vector(), np.zeros((1, 3)))
    p = rig.vector()
    for params in (p, p[None, :]):                  # one rig for every case, or one each
        for parallel in (False, True):
            x = np.tile(plant.state, (1, 1))
            step_batch_kernel(params, x, np.zeros((1, 3)), 0.0, run.period, run.substeps,
                              np.zeros(1), np.zeros(1), np.zeros(1, np.int64), np.zeros(1, bool),
                              parallel=parallel)
    for kind in kinds:
        gains = gains_vector(controllers.gains(kind), controllers.options, run.period, run.steps)
        loop = LimbLoop(kind, gains, run.period, rig.motor.V_max)
        loop.step(0.0, 0.0)
        loop.switch(kind, gains, True, 0.0, 0.0)
    tracking_error(0.0, 0.0, 0.0, 0.0)
    first_violation(np.zeros(3), np.zeros(3), 1.0)


def main() -> int:
    start = time.monotonic()
    compile_kernels()
    print(f"[precompile] the closed loop's kernels are in numba's cache "
          f"({time.monotonic() - start:.1f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
