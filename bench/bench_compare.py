"""Wall time of the paper's whole comparison (4 controllers x 11 cases x 30 s) against a
straightforward per-step baseline measured in the same run.

Baseline: the node path in plain Python, one case at a time: `Plant.step` and the controller
classes called once per 1 ms step (what a naive simulator loop does). It is timed on one case
for a few seconds of sim time and scaled to 44 cases x 30 s.

    python bench/bench_compare.py
"""

import sys
import time

import numpy as np

from maryland_control.controllers import make_controller
from maryland_sim.base.config import load_controllers, load_rig, load_run
from maryland_sim.model.plant import Plant
from maryland_sim.model.references import joint_reference_run
from maryland_sim.studies.comparison import run_comparison

BASELINE_SPAN = 3.0  # s of sim time per controller for the baseline


def baseline_seconds_per_case(rig, run, gains, name):
    """Wall seconds per simulated second of the per-step Python loop."""
    plant = Plant(rig, run)
    plant.reset()
    ref = joint_reference_run(rig, run)
    ctrls = [make_controller(name, gains.gains(name), gains.options, run.period, rig.motor.V_max)
             for _ in range(3)]
    for c in ctrls:
        c.activate(None)
    n = min(int(BASELINE_SPAN / run.period), run.steps)
    u = np.zeros(3)
    t0 = time.perf_counter()
    for k in range(n):
        x = plant.state
        for i in range(3):
            u[i] = ctrls[i].update(k * run.period, run.period, ref["theta_ref"][k, i] - x[i],
                                   ref["thetadot_ref"][k, i] - x[3 + i])
        plant.step(u)
    return (time.perf_counter() - t0) / (n * run.period)


TARGET_WALL = 30.0  # s: the whole comparison must take at most this long


def main() -> int:
    rig, run, gains = load_rig(), load_run(), load_controllers()
    names = ("pid", "fopid", "fofp_fopid", "llfc")
    # warm up the compiled kernels (compile time is not what this measures)
    import dataclasses
    run_comparison(rig, dataclasses.replace(run, duration=0.05), gains, amplitudes=(1.0,))
    for name in names:
        baseline_seconds_per_case(rig, dataclasses.replace(run, duration=0.05), gains, name)

    t0 = time.perf_counter()
    cmp = run_comparison(rig, run, gains)
    batched = time.perf_counter() - t0
    cases = len(cmp.results)
    per_sim_s = np.mean([baseline_seconds_per_case(rig, run, gains, n) for n in names])
    baseline = per_sim_s * run.duration * cases
    print(f"paper comparison: {cases} runs x {run.duration:g} s at T = {run.period * 1e3:g} ms "
          f"(numba compile excluded)")
    print(f"  batched runner         : {batched:8.2f} s wall  (target <= {TARGET_WALL:g} s: "
          f"{'met' if batched <= TARGET_WALL else 'NOT met'})")
    print(f"  per-step Python loop   : {baseline:8.2f} s wall  (measured on {BASELINE_SPAN:g} s "
          f"per controller, scaled to {cases} x {run.duration:g} s)")
    print(f"  ratio                  : {baseline / batched:8.1f} x")
    if batched > TARGET_WALL:
        print(f"bench_compare: target missed: {batched:.1f} s > {TARGET_WALL:g} s",
              file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
