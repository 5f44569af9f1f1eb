"""Benchmark of the NSGA-II tuning, on the shipped code: the tuning package's
`GainsProblem` and `evaluate` over the shipped runner and controller kernels.

1. Evaluations per second on the full run (30 s by default): the batched problem (the whole
   population in one `Runner.simulate`, cases in parallel over the cores) against pymoo's
   `ElementwiseProblem` calling the single-run simulator (`Runner.simulate([case])`) once per
   candidate, both in this run. The elementwise baseline uses a smaller population (it is slow);
   the figure compared is evaluations per second, which does not depend on the population.
   The ratio is printed; it has no target.
2. The speed target: the LLFC tuned with population 50 for 50 generations on the full run in
   under 2 minutes. By default (quick mode) it is extrapolated from 2 generations, said so in
   the output, and the extrapolation is checked against the same 120 s; `--full` runs all 50
   and checks the measured wall time. A miss exits 1.

Usage: python bench/bench_tuning.py [--full] [--workers N] [--duration S] [--population P]
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

TARGET_S = 120.0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--full", action="store_true", help="run the whole 50 x 50 target search")
    ap.add_argument("--duration", type=float, help="run length [s] (default: the run file's)")
    ap.add_argument("--population", type=int, default=50, help="batched population (default 50)")
    ap.add_argument("--elementwise-population", type=int, default=10,
                    help="candidates for the elementwise baseline (default 10)")
    ap.add_argument("--generations", type=int, default=50, help="target generations (default 50)")
    ap.add_argument("--workers", type=int, default=1, help="worker processes for the target run")
    args = ap.parse_args(argv)

    from pymoo.core.problem import ElementwiseProblem

    from maryland_sim.base.config import load_controllers, load_rig, load_run
    from maryland_sim.loop.runner import Case, Runner
    from maryland_sim.studies.tuning import (
        EvalSpec,
        GainsProblem,
        candidate_config,
        decision_space,
        evaluate,
        load_tuning,
        tune,
    )

    rig, run = load_rig(), load_run()
    if args.duration:
        run = dataclasses.replace(run, duration=args.duration)
    base = load_controllers()
    settings = load_tuning()
    names, xl, xu = decision_space(settings, "llfc")
    objectives = settings.objectives
    import numba
    print(f"machine: {os.cpu_count()} cores, numba {numba.get_num_threads()} threads; run "
          f"{run.duration:g} s at T = {run.period * 1e3:g} ms ({run.steps} steps), "
          f"{base.options.fuzzy.inference} LLFC")

    spec = EvalSpec(rig, run, base, "llfc", names, tuple(objectives))
    rng = np.random.default_rng(0)
    X = xl + (xu - xl) * rng.random((args.population, len(names)))

    # warm-up: compile / load the numba cache, build the Runner, outside the clock
    t = time.perf_counter()
    evaluate(spec, X[:2])
    print(f"warm-up (Runner build + JIT/cache load): {time.perf_counter() - t:.2f} s")

    # --- batched problem -----------------------------------------------------------------
    # Unstable candidates stop early and cost less, so both paths are also compared on the
    # closed-loop steps they actually ran (steps/s), which does not depend on the mix.
    def stable_of(F):
        return np.all(F <= spec.penalty_bounds(), axis=1)

    problem = GainsProblem(spec, xl, xu)
    t = time.perf_counter()
    Fb = problem.evaluate(X)
    dt_b = time.perf_counter() - t
    rate_b = len(X) / dt_b

    # --- elementwise baseline -------------------------------------------------------------
    runner = Runner(rig, run, base)
    ran = []

    class Elementwise(ElementwiseProblem):
        def __init__(self):
            super().__init__(n_var=len(names), n_obj=len(objectives), xl=xl, xu=xu)

        def _evaluate(self, x, out, *a, **k):
            r = runner.simulate([Case(("llfc",) * 3, candidate_config(base, "llfc", names, x))],
                                record=False)[0]
            ran.append(r.totals[1].steps)
            out["F"] = [o.value(r.totals) for o in objectives]

    ew = Elementwise()
    m = max(1, min(args.elementwise_population, len(X)))
    ew.evaluate(X[:1])   # warm-up of this path
    ran.clear()
    t = time.perf_counter()
    Fe = ew.evaluate(X[:m])
    dt_e = time.perf_counter() - t
    rate_e = m / dt_e
    steps_e = sum(ran) / dt_e
    # the steps the batched evaluation simulated (counted by a rerun outside the clock)
    res_b = runner.simulate([Case(("llfc",) * 3, candidate_config(base, "llfc", names, x))
                             for x in X], record=False)
    steps_b = sum(r.totals[1].steps for r in res_b) / dt_b
    n_st_b = sum(r.stable for r in res_b)
    print(f"batched Problem:      {len(X):>3} evaluations ({n_st_b} stable) in {dt_b:7.2f} s -> "
          f"{rate_b:7.2f} evaluations/s, {steps_b / 1e6:6.3f} M closed-loop steps/s")
    print(f"ElementwiseProblem:   {m:>3} evaluations ({sum(s == run.steps for s in ran)} stable) "
          f"in {dt_e:7.2f} s -> {rate_e:7.2f} evaluations/s, {steps_e / 1e6:6.3f} M closed-loop "
          f"steps/s (a smaller population for the baseline: the first {m} of the same candidates)")
    stable = stable_of(Fb[:m])
    same = np.array_equal(Fb[:m][stable], Fe[stable])
    print(f"ratio batched / elementwise: {rate_b / rate_e:.2f}x in evaluations/s, "
          f"{steps_b / steps_e:.2f}x in closed-loop steps/s (objectives identical on the "
          f"{int(stable.sum())} stable shared candidates: {same})")

    # --- the target -----------------------------------------------------------------------
    P, G = 50, args.generations
    total_evals = P * G
    if args.full:
        s = settings.replace(population=P, generations=G, evaluations=0, wall_time=0.0)
        t, c = time.perf_counter(), _cpu()
        r = tune(rig, run, base, "llfc", s, workers=args.workers, printer=None)
        wall, cpu = time.perf_counter() - t, _cpu() - c
        met = wall < TARGET_S
        print(f"target: LLFC, population {P} x {G} generations ({r.evaluations} evaluations, "
              f"{r.unstable} unstable) on the {run.duration:g} s run: {wall:.1f} s wall "
              f"(measured, {r.backend}); target < {TARGET_S:.0f} s: "
              f"{'MET' if met else 'MISSED'}")
        _cpu_note(cpu, wall)
        print(f"chosen point: {r.chosen_gains} -> {r.chosen_objectives}")
    else:
        # Unstable candidates stop early, and the first generations hold more of them than the
        # later ones, so extrapolating by evaluations underestimates. The checked figure
        # extrapolates by the closed-loop steps simulated, taking every remaining evaluation to
        # run the full length: an upper estimate.
        g0 = 2
        s = settings.replace(population=P, generations=g0, evaluations=0, wall_time=0.0)
        t, c = time.perf_counter(), _cpu()
        r = tune(rig, run, base, "llfc", s, workers=args.workers, printer=None)
        wall, cpu = time.perf_counter() - t, _cpu() - c
        by_evals = wall * total_evals / r.evaluations
        per_run = wall / r.simulated_runs
        upper = wall + per_run * (total_evals - r.evaluations)
        met = upper < TARGET_S
        print(f"target: LLFC, population {P} x {G} generations on the {run.duration:g} s run: "
              f"EXTRAPOLATED from {g0} generations ({r.evaluations} evaluations, "
              f"{r.simulated_runs:.1f} full runs' worth of steps, in {wall:.1f} s, {r.backend}): "
              f"~{by_evals:.0f} s by evaluations, <= ~{upper:.0f} s taking every later "
              f"evaluation as a full run; target < {TARGET_S:.0f} s on the upper estimate: "
              f"{'MET' if met else 'MISSED'} (run with --full to measure)")
        _cpu_note(cpu, wall, total_evals / r.evaluations)
    return 0 if met else 1


def _cpu() -> float:
    """CPU seconds of this process and its finished children (all threads)."""
    t = os.times()
    return t.user + t.system + t.children_user + t.children_system


def _cpu_note(cpu: float, wall: float, scale: float = 1.0) -> None:
    """CPU time against wall time: on a shared machine the wall figure says little alone."""
    n = os.cpu_count() or 1
    what = "of the target" if scale == 1.0 else f"extrapolated x{scale:.0f}"
    print(f"  CPU {cpu:.1f} s in {wall:.1f} s wall = {cpu / wall:.2f} of {n} cores busy (fewer: "
          f"the machine is shared); ideal on {n} idle cores, CPU / {n} {what}: "
          f"~{cpu * scale / n:.0f} s")


if __name__ == "__main__":
    sys.exit(main())
