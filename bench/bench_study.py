"""Benchmark of the study's closed-loop throughput (issue 12), on the shipped code.

Throughput is case-seconds of closed loop simulated per wall second: the run length times the
full runs' worth of steps simulated (an unstable candidate stops early and counts for the steps
it ran), over the wall time of the searches, pymoo's own work included. Both ways run in this
one process run, on the same searches (the controllers of the study, one seed each), so the
machine's load is shared alike:

- today's runner, as `maryland tune` runs it: one search after the other, each population one
  batch of `Runner.simulate` with the cases in parallel over the cores;
- the study's: the same searches as independent tasks on local worker processes (one numba
  thread each, `--workers`, default the cores), as `maryland study --workers N` runs them: no
  core waits for the slowest case of a generation or for pymoo between generations.

It prints both and their ratio against the target (1.5x); a miss exits 1.

Usage: python bench/bench_study.py [--duration S] [--population P] [--generations G]
                                   [--workers N]
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

TARGET = 1.5


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=10.0, help="run length [s] (default 10)")
    ap.add_argument("--population", type=int, default=50, help="population (default 50)")
    ap.add_argument("--generations", type=int, default=3, help="generations (default 3)")
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1,
                    help="worker processes of the study's way (default: the cores)")
    args = ap.parse_args(argv)

    from maryland_control.gains import load_controllers
    from maryland_sim.base.config import load_rig, load_run
    from maryland_sim.studies.study import load_study
    from maryland_sim.studies.study.tasks import Task, TaskStore, run_tasks
    from maryland_sim.studies.study import work
    from maryland_sim.studies.tuning.executors import open_workers
    import tempfile

    rig, base = load_rig(), load_controllers()
    run = dataclasses.replace(load_run(), duration=args.duration)
    study = dataclasses.replace(load_study(), population=args.population,
                                generations=args.generations)
    searches = [(c, study.tuning(1)) for c in study.controllers]
    print(f"{len(searches)} searches ({', '.join(study.controllers)}), population "
          f"{args.population} x {args.generations} generations, {args.duration:g} s runs")

    # warm the compiled kernels (cached on disk) outside the timing
    work.search(rig, dataclasses.replace(run, duration=0.05), base, "llfc",
                dataclasses.replace(study.tuning(1), population=4, generations=1), 0)

    t0 = time.perf_counter()
    today = [work.search(rig, run, base, c, s, 0) for c, s in searches]
    wall_today = time.perf_counter() - t0
    cs_today = sum(r["simulated_runs"] for r in today) * run.duration / wall_today

    with tempfile.TemporaryDirectory() as tmp, open_workers(args.workers) as pool:
        # start the workers (spawn, import, numba cache load) outside the timing
        list(pool.executor.map(work.search, [rig], [dataclasses.replace(run, duration=0.05)],
                               [base], ["llfc"],
                               [dataclasses.replace(study.tuning(1), population=4,
                                                    generations=1)], [pool.threads]))
        tasks = [Task(f"search {c}", work.search, (rig, run, base, c, s, pool.threads), 1.0)
                 for c, s in searches]
        t0 = time.perf_counter()
        mine = run_tasks(tasks, TaskStore(tmp), pool.executor, printer=None)
        wall_study = time.perf_counter() - t0
    cs_study = sum(r["simulated_runs"] for r in mine) * run.duration / wall_study
    same = all((a["F"] == b["F"]).all() and a["F"].shape == b["F"].shape
               for a, b in zip(today, mine))
    ratio = cs_study / cs_today
    print(f"today's runner (one search at a time, batch over the cores): "
          f"{cs_today:8.0f} case-s per wall s ({wall_today:.1f} s)")
    print(f"the study ({pool.description.split(',')[0]}):{'':>10}"
          f"{cs_study:8.0f} case-s per wall s ({wall_study:.1f} s)")
    print(f"ratio {ratio:.2f}x (target {TARGET}x): {'met' if ratio >= TARGET else 'MISSED'}; "
          f"the same fronts both ways: {same}")
    return 0 if ratio >= TARGET and same else 1


if __name__ == "__main__":
    sys.exit(main())
