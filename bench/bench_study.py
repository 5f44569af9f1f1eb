"""Benchmark of the study's closed-loop throughput on the lab rig against today's runner.

Throughput is case-seconds of closed loop simulated per wall second: the run length times the
full runs' worth of steps simulated (an unstable candidate stops early and counts for the steps
it ran), over the wall time of the searches, pymoo's own work included. Both ways run the same
searches, the study's way (`maryland study --workers N`: the searches as independent tasks on
local worker processes of one numba thread each), on the lab profile (`config/profiles/lab.yaml`)
and 30 s runs, one seed per controller:

- today's runner: the code of commit 13f8433 (before the controllers ran in lanes): `git archive
  13f8433` of its packages and config goes into a temporary folder and runs in a subprocess with
  that folder first on its PYTHONPATH (its own numba cache, keyed on its sources);
- this tree's code, in a subprocess too.

Both search with the settings of 13f8433's config/study.yaml. The two alternate (today, this
tree, today, ...: `--rounds`, default 3), so that the load of a shared machine falls on both
alike. The verdict compares each way's best round: other jobs only ever add wall time, so the
fastest of a way's rounds is the one nearest its undisturbed speed (the rationale of `timeit`'s
minimum); the ratio of the sums over all rounds and the median of the rounds' own ratios (each
pair run back to back) are printed beside it. The kernels give 13f8433's bits
(`bench/closed_loop_figures.py --check --lab`), so both ways must find the same fronts: the
bench checks it. The machine's load average is printed before and after.

Then the cost per controller: for each kind, a batch of 50 candidates as the tuner sends them
(`closed_loop_figures.candidates`: the configured gains scaled by factors in [0.5, 2], some
unstable), the lab profile, 30 s runs, one `Runner.simulate` on one numba thread, in each tree
(alternating, best of `--cost-rounds`): microseconds per case-step (one step of the plant and
the three limbs' controllers), and whether the two trees' figures are equal to the bit.

It prints both throughputs and their ratio against the target (2x); a miss, different fronts or
different figures exit 1; no git history with 13f8433 exits 2.

Usage: python bench/bench_study.py [--duration S] [--population P] [--generations G]
                                   [--workers N] [--rounds R] [--cost-rounds R]
                                   [--profile NAME] [--skip-study] [--skip-cost]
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
TARGET = 2.0
BASELINE = "13f8433"
PACKAGES = ("maryland_sim", "maryland_control", "config")
KINDS = ("pid", "fopid", "fofp_fopid", "llfc")
COST_CASES = 50


def _warm_worker(spec) -> int:
    """A study worker's warm-up: a tiny search (imports, numba cache load), then a pause so
    that the other workers take the other warm-up tasks; returns the worker's process id."""
    from maryland_sim.studies.study import work

    rig, run, base, settings = spec
    work.search(rig, run, base, "llfc", settings, 1)
    time.sleep(0.5)
    return os.getpid()


def _study_child(args) -> dict:
    """The searches of one way, timed, in this process (the code on sys.path[0])."""
    import dataclasses

    from maryland_sim.base.config import load_controllers, load_rig, load_run
    from maryland_sim.studies.study import load_study, work
    from maryland_sim.studies.study.tasks import Task, TaskStore, run_tasks
    from maryland_sim.studies.tuning.executors import open_workers

    rig, base = load_rig(profile=args.profile), load_controllers()
    run = dataclasses.replace(load_run(), duration=args.duration)
    study = dataclasses.replace(load_study(args.study), population=args.population,
                                generations=args.generations)
    searches = [(c, study.tuning(1)) for c in study.controllers]
    warm_run = dataclasses.replace(run, duration=0.05)
    warm = dataclasses.replace(study.tuning(1), population=4, generations=1, settling=0.0)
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
    return {"F": [r["F"] for r in found], "wall": wall, "how": pool.description.split(",")[0],
            "case_s": sum(r["simulated_runs"] for r in found) * run.duration}


def _cost_child(args) -> dict:
    """Each controller's batch of candidates on one numba thread, timed, in this process: wall
    time, case-steps and the figures of every case."""
    import dataclasses

    import numba
    from closed_loop_figures import candidates

    from maryland_sim.base.config import load_controllers, load_rig, load_run
    from maryland_sim.loop.runner import Case, Runner

    numba.set_num_threads(1)
    rig, base = load_rig(profile=args.profile), load_controllers()
    run = dataclasses.replace(load_run(), duration=args.duration)
    runner = Runner(rig, run, base)
    out = {}
    for kind in KINDS:
        cases = [Case((kind,) * 3, cfg) for cfg in candidates(base, kind, COST_CASES, 19)]
        runner.simulate(cases[:2], record=False)           # load the kernels outside the timing
        t0 = time.perf_counter()
        res = runner.simulate(cases, record=False)
        wall = time.perf_counter() - t0
        out[kind] = {"wall": wall, "steps": sum(int(r.totals[1].steps) for r in res),
                     "stable": sum(r.stable for r in res),
                     "figures": [(r.stable, r.failure, [r.totals[i].as_dict() for i in (1, 2, 3)])
                                 for r in res]}
    return out


def _child(args) -> int:
    sys.path.insert(0, args.root)
    sys.path.insert(1, str(Path(__file__).resolve().parent))
    result = _study_child(args) if args.child == "study" else _cost_child(args)
    with open(args.out, "wb") as f:
        pickle.dump(result, f)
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
        print(f"bench_study: commit {BASELINE} (today's runner, before the controllers ran in "
              f"lanes) is not in this checkout's git history "
              f"({archive.stderr.decode().strip()}); the bench compares against it and cannot "
              "run without it")
        return None
    dest.mkdir(exist_ok=True)
    subprocess.run(["tar", "-x", "-C", str(dest)], input=archive.stdout, check=True)
    (dest / ".complete").write_text(BASELINE + "\n")
    return str(dest)


def _run_way(way: str, child: str, root: str, out: Path, common: list) -> dict:
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(
        [root] + [p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep)
                  if p and Path(p).resolve() != ROOT]))
    subprocess.run([sys.executable, str(Path(__file__).resolve()), "--child", child,
                    "--root", root, "--out", str(out), *common], env=env, check=True,
                   cwd=out.parent)
    with open(out, "rb") as f:
        return pickle.load(f)


def _load() -> str:
    return "load average " + " ".join(f"{v:.2f}" for v in os.getloadavg())


def _study(args, base_root: str, common: list, tmp: str) -> tuple[bool, float]:
    """The searches both ways; returns (met and the same fronts, best-round ratio)."""
    totals = {"today": [0.0, 0.0], "now": [0.0, 0.0]}
    best = {"today": 0.0, "now": 0.0}
    last_today = float("nan")
    paired: list[float] = []        # now/today of each round (run back to back)
    fronts: dict = {"today": [], "now": []}
    how = {}
    for k in range(args.rounds):
        for way, root in (("today", base_root), ("now", str(ROOT))):
            r = _run_way(way, "study", root, Path(tmp) / f"study-{way}-{k}.pkl", common)
            totals[way][0] += r["case_s"]
            totals[way][1] += r["wall"]
            rate = r["case_s"] / r["wall"]
            best[way] = max(best[way], rate)
            fronts[way].append(r["F"])
            how[way] = r["how"]
            pair = ""
            if way == "now":
                paired.append(rate / last_today)
                pair = f"; this tree/today this round {rate / last_today:.2f}x"
            last_today = rate
            print(f"  round {k + 1} {way:5s}: {rate:8.0f} case-s per wall s "
                  f"({r['wall']:.1f} s){pair}; {_load()}", flush=True)
    summed = {w: c / t for w, (c, t) in totals.items()}
    same = all(len(a) == len(b) and all(x.shape == y.shape and (x == y).all()
                                         for x, y in zip(a, b))
               for a, b in zip(fronts["today"], fronts["now"]))
    ratio = best["now"] / best["today"]
    labels = {"today": f"today's runner ({how['today']}, {BASELINE}):",
              "now": f"this tree ({how['now']}):"}
    width = max(map(len, labels.values()))
    for way in ("today", "now"):
        print(f"{labels[way]:<{width}} {best[way]:8.0f} case-s per wall s (best of "
              f"{args.rounds}; all rounds {summed[way]:.0f} in {totals[way][1]:.1f} s)")
    print(f"ratio {ratio:.2f}x (target {TARGET}x): {'met' if ratio >= TARGET else 'MISSED'} "
          f"(all rounds summed: {summed['now'] / summed['today']:.2f}x; median of the rounds' "
          f"own ratios {sorted(paired)[len(paired) // 2]:.2f}x, not the verdict); "
          f"the same fronts both ways: {same}", flush=True)
    return ratio >= TARGET and same, ratio


def _costs(args, base_root: str, common: list, tmp: str) -> bool:
    """Each controller's cost per case-step both ways; returns whether the figures agree."""
    best: dict = {"today": {}, "now": {}}
    figures: dict = {}
    for k in range(args.cost_rounds):
        for way, root in (("today", base_root), ("now", str(ROOT))):
            r = _run_way(way, "cost", root, Path(tmp) / f"cost-{way}-{k}.pkl", common)
            for kind, v in r.items():
                us = 1e6 * v["wall"] / v["steps"]
                best[way][kind] = min(best[way].get(kind, us), us)
                figures.setdefault(way, {})[kind] = v["figures"]
            print(f"  cost round {k + 1} {way:5s}: " + ", ".join(
                f"{kind} {1e6 * v['wall'] / v['steps']:.3f}" for kind, v in r.items())
                + f" us per case-step; {_load()}", flush=True)
    same = figures["today"] == figures["now"]
    print(f"cost per case-step, a batch of {COST_CASES} candidates on one thread, "
          f"{args.duration:g} s runs, {args.profile} profile (best of {args.cost_rounds}):")
    for kind in KINDS:
        t, n = best["today"][kind], best["now"][kind]
        print(f"  {kind:11s} today {t:6.3f} us, this tree {n:6.3f} us: {t / n:.2f}x")
    print(f"the same figures both ways (every case, every limb, to the bit): {same}")
    return same


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=30.0, help="run length [s] (default 30)")
    ap.add_argument("--population", type=int, default=50, help="population (default 50)")
    ap.add_argument("--generations", type=int, default=3, help="generations (default 3)")
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1,
                    help="worker processes of the study (default: the cores)")
    ap.add_argument("--rounds", type=int, default=3,
                    help="alternations today/this tree of the searches (default 3)")
    ap.add_argument("--cost-rounds", type=int, default=2,
                    help="alternations of the per-controller cost (default 2)")
    ap.add_argument("--profile", default="lab", help="rig profile (default lab)")
    ap.add_argument("--skip-study", action="store_true", help="only the per-controller cost")
    ap.add_argument("--skip-cost", action="store_true", help="only the searches")
    ap.add_argument("--child", choices=("study", "cost"), help=argparse.SUPPRESS)
    ap.add_argument("--root", help=argparse.SUPPRESS)
    ap.add_argument("--out", help=argparse.SUPPRESS)
    ap.add_argument("--study", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child:
        return _child(args)

    base_root = _baseline_tree()
    if base_root is None:
        return 2
    # both ways search the baseline's study settings, so they must find the same fronts
    study_file = str(Path(base_root) / "config" / "study.yaml")
    print(f"the {args.profile} profile, {args.duration:g} s runs; today's runner = commit "
          f"{BASELINE}; {_load()}", flush=True)
    common = ["--duration", str(args.duration), "--population", str(args.population),
              "--generations", str(args.generations), "--workers", str(args.workers),
              "--study", study_file, "--profile", args.profile]
    ok = True
    with tempfile.TemporaryDirectory() as tmp:
        if not args.skip_study:
            print(f"the searches of the study settings of {BASELINE}, one seed per controller, "
                  f"population {args.population} x {args.generations} generations, "
                  f"{args.rounds} rounds", flush=True)
            met, _ = _study(args, base_root, common, tmp)
            ok = ok and met
        if not args.skip_cost:
            ok = _costs(args, base_root, common, tmp) and ok
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
