"""Benchmark of the study's closed-loop throughput against today's runner.

Throughput is case-seconds of closed loop simulated per wall second: the run length times the
full runs' worth of steps simulated (an unstable candidate stops early and counts for the steps
it ran), over the wall time of the searches, pymoo's own work included. Both ways run the same
searches (the controllers of the study, one seed each):

- today's runner: the code of commit dfcdfd5 (before the closed loop's speed work), as
  `maryland tune` ran it there: one search after the other, each population one batch of
  `Runner.simulate` with the cases in parallel over the cores. `git archive dfcdfd5` of its
  packages and config goes into a temporary folder and runs in a subprocess with that folder
  first on its PYTHONPATH (its own numba cache, keyed on its sources);
Both search with the study settings of dfcdfd5's config/study.yaml (linear bounds, which this tree
reads alike; its own log-scale bounds are unknown to the baseline).

- the study's: this tree's code, the same searches as independent tasks on local worker
  processes (one numba thread each, `--workers`, default the cores), as `maryland study
  --workers N` runs them, also in a subprocess.

The two alternate (today, study, today, study, ...: `--rounds`, default 3), so that the load of
a shared machine falls on both alike. Each round of each way is printed. The verdict compares
each way's best round (its case-seconds over its wall time): other jobs on the machine only ever
add wall time, so the fastest of a way's rounds is the one nearest its undisturbed speed (the
rationale of `timeit`'s minimum); the ratio of the sums over all rounds, and the median of
the rounds' own study/today ratios (each pair run back to back), are printed beside it. The kernels
are bit-exact to dfcdfd5, so both ways must find the same fronts (the same
seeds): the bench checks it. It prints both throughputs and their ratio against the target
(1.5x); a miss, or different fronts, exits 1; no git history with dfcdfd5 exits 2.

Usage: python bench/bench_study.py [--duration S] [--population P] [--generations G]
                                   [--workers N] [--rounds R]
"""

from __future__ import annotations

import argparse
import os
import pickle
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
TARGET = 1.5
BASELINE = "dfcdfd5"
PACKAGES = ("maryland_sim", "maryland_control", "config")


def _warm_worker(spec) -> int:
    """A study worker's warm-up: a tiny search (imports, numba cache load), then a pause so
    that the other workers take the other warm-up tasks; returns the worker's process id."""
    from maryland_sim.studies.study import work

    rig, run, base, settings = spec
    work.search(rig, run, base, "llfc", settings, 1)
    time.sleep(0.5)
    return os.getpid()


def _child(args) -> int:
    """One way, timed, in this process: the code on sys.path[0] (this tree or the baseline)."""
    sys.path.insert(0, args.root)
    import dataclasses

    from maryland_sim.base.config import load_controllers, load_rig, load_run
    from maryland_sim.studies.study import load_study, work
    from maryland_sim.studies.study.tasks import Task, TaskStore, run_tasks
    from maryland_sim.studies.tuning.executors import open_workers

    rig, base = load_rig(), load_controllers()
    run = dataclasses.replace(load_run(), duration=args.duration)
    study = dataclasses.replace(load_study(args.study), population=args.population,
                                generations=args.generations)
    searches = [(c, study.tuning(1)) for c in study.controllers]
    warm_run = dataclasses.replace(run, duration=0.05)
    warm = dataclasses.replace(study.tuning(1), population=4, generations=1)
    if args.child == "today":
        # warm the compiled kernels (cached on disk) outside the timing
        work.search(rig, warm_run, base, "llfc", warm, 0)
        t0 = time.perf_counter()
        found = [work.search(rig, run, base, c, s, 0) for c, s in searches]
        wall = time.perf_counter() - t0
        how = "one search at a time, batch over the cores"
    else:
        with tempfile.TemporaryDirectory() as tmp, open_workers(args.workers) as pool:
            # start every worker (spawn, import, numba cache load) outside the timing: warm-up
            # tasks until each worker has run one (a fast worker could take them all)
            seen: set = set()
            for _ in range(10):
                seen |= set(pool.executor.map(_warm_worker, [(rig, warm_run, base, warm)] *
                                              args.workers))
                if len(seen) >= args.workers:
                    break
            tasks = [Task(f"search {c}", work.search, (rig, run, base, c, s, pool.threads),
                          work.search_cost(c, s, run) if hasattr(work, "search_cost") else 1.0)
                     for c, s in searches]
            t0 = time.perf_counter()
            found = run_tasks(tasks, TaskStore(tmp), pool.executor, printer=None)
            wall = time.perf_counter() - t0
            how = pool.description.split(",")[0]
    with open(args.out, "wb") as f:
        pickle.dump({"F": [r["F"] for r in found], "wall": wall, "how": how,
                     "case_s": sum(r["simulated_runs"] for r in found) * run.duration}, f)
    return 0


def _baseline_tree() -> str | None:
    """The packages of commit BASELINE extracted into a folder of the system's temporary
    directory (kept between runs, so that numba's cache of its kernels, keyed on their paths,
    is reused), or None (message printed)."""
    dest = Path(tempfile.gettempdir()) / f"maryland-bench-baseline-{BASELINE}"
    if (dest / ".complete").is_file():
        return str(dest)
    try:
        archive = subprocess.run(["git", "-C", str(ROOT), "archive", BASELINE, *PACKAGES],
                                 capture_output=True, check=False)
    except FileNotFoundError:
        print(f"bench_study: git is not installed: today's runner (commit {BASELINE}) cannot be "
              "rebuilt, nothing to compare against")
        return None
    if archive.returncode != 0:
        print(f"bench_study: commit {BASELINE} (today's runner, before the speed work) is not in "
              f"this checkout's git history ({archive.stderr.decode().strip()}); the bench "
              "compares against it and cannot run without it")
        return None
    dest.mkdir(exist_ok=True)
    subprocess.run(["tar", "-x", "-C", str(dest)], input=archive.stdout, check=True)
    (dest / ".complete").write_text(BASELINE + "\n")
    return str(dest)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=10.0, help="run length [s] (default 10)")
    ap.add_argument("--population", type=int, default=50, help="population (default 50)")
    ap.add_argument("--generations", type=int, default=3, help="generations (default 3)")
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1,
                    help="worker processes of the study's way (default: the cores)")
    ap.add_argument("--rounds", type=int, default=3,
                    help="alternations today/study (default 3)")
    ap.add_argument("--child", choices=("today", "study"), help=argparse.SUPPRESS)
    ap.add_argument("--root", help=argparse.SUPPRESS)
    ap.add_argument("--out", help=argparse.SUPPRESS)
    ap.add_argument("--study", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child:
        return _child(args)

    sys.path.insert(0, str(ROOT))
    from maryland_sim.studies.study import load_study
    base_root = _baseline_tree()
    if base_root is None:
        return 2
    # both ways search the baseline's study settings (its linear bounds, which this tree reads
    # alike; this tree's log-scale bounds are unknown to it), so they must find the same fronts
    study_file = str(Path(base_root) / "config" / "study.yaml")
    study = load_study(study_file)
    print(f"{len(study.controllers)} searches ({', '.join(study.controllers)}), population "
          f"{args.population} x {args.generations} generations, {args.duration:g} s runs, "
          f"{args.rounds} rounds (today's runner = commit {BASELINE}; the search settings of "
          f"its config/study.yaml)")
    with tempfile.TemporaryDirectory() as tmp:
        common = ["--duration", str(args.duration), "--population", str(args.population),
                  "--generations", str(args.generations), "--workers", str(args.workers),
                  "--study", study_file]
        totals = {"today": [0.0, 0.0], "study": [0.0, 0.0]}
        best = {"today": 0.0, "study": 0.0}
        last_today = float("nan")
        paired: list[float] = []        # study/today of each round (run back to back)
        fronts: dict = {"today": [], "study": []}
        how = {}
        for k in range(args.rounds):
            for way, root in (("today", base_root), ("study", str(ROOT))):
                out = Path(tmp) / f"{way}-{k}.pkl"
                env = dict(os.environ, PYTHONPATH=os.pathsep.join(
                    [root] + [p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep)
                              if p and Path(p).resolve() != ROOT]))
                subprocess.run([sys.executable, str(Path(__file__).resolve()), "--child", way,
                                "--root", root, "--out", str(out), *common], env=env,
                               check=True, cwd=tmp)
                with open(out, "rb") as f:
                    r = pickle.load(f)
                totals[way][0] += r["case_s"]
                totals[way][1] += r["wall"]
                best[way] = max(best[way], r["case_s"] / r["wall"])
                fronts[way].append(r["F"])
                how[way] = r["how"]
                rate = r["case_s"] / r["wall"]
                pair = (f"; study/today this round {rate / last_today:.2f}x" if way == "study"
                        else "")
                if way == "study":
                    paired.append(rate / last_today)
                last_today = rate
                print(f"  round {k + 1} {way}: {rate:8.0f} case-s per wall s "
                      f"({r['wall']:.1f} s){pair}", flush=True)
    summed = {w: c / t for w, (c, t) in totals.items()}
    same = all(len(a) == len(b) and all(x.shape == y.shape and (x == y).all()
                                         for x, y in zip(a, b))
               for a, b in zip(fronts["today"], fronts["study"]))
    ratio = best["study"] / best["today"]
    labels = {"today": f"today's runner ({how['today']}, {BASELINE}):",
              "study": f"the study ({how['study']}, this tree):"}
    width = max(map(len, labels.values()))
    for way in ("today", "study"):
        print(f"{labels[way]:<{width}} {best[way]:8.0f} case-s per wall s (best of "
              f"{args.rounds}; all rounds {summed[way]:.0f} in {totals[way][1]:.1f} s)")
    print(f"ratio {ratio:.2f}x (target {TARGET}x): {'met' if ratio >= TARGET else 'MISSED'} "
          f"(all rounds summed: {summed['study'] / summed['today']:.2f}x; median of the rounds' "
          f"own ratios {sorted(paired)[len(paired) // 2]:.2f}x, not the verdict); "
          f"the same fronts both ways: {same}")
    return 0 if ratio >= TARGET and same else 1


if __name__ == "__main__":
    sys.exit(main())
