"""`run_study`: the four controllers searched alike over several seeds, their fronts measured,
two choices per controller, and the chosen gains' robustness.

Stages, each a list of independent tasks (`tasks.run_tasks`, resumable):

0. the paper's gains, nominal, in this process: the unit of the hypervolume space and the
   default effort budget;
1. one NSGA-II search per controller and seed (`work.search`), the same budget and objectives;
2. per controller: the merged front, the hypervolume per seed (the SSE axis floored at the
   resolution floor) and per generation (the convergence), the equal-effort and log-knee
   choices, the bound warnings (`measures`);
3. the chosen gains and the paper's: nominal run and disturbance sweep (`work.sweep`, one task
   per controller), the model-uncertainty Monte Carlo (`work.monte_carlo`, chunks of draws of
   one command delay each), the held-out runs (`validation.run_held_out`, one task per run);
4. the gain and phase margins of every gain set's sampled loop at the home pose (`margins`, in
   this process).

The tracking objective leaves the settling window out (`tuning.window`); the tables keep the
whole-run SSE, the paper's figure, beside it.
"""

from __future__ import annotations

import dataclasses
import platform
import time
from pathlib import Path
from typing import Any, Callable

import numpy as np

from maryland_control.gains import GAINS_CLASSES, ControllersConfig
from maryland_sim.base.config import Rig, Run
from maryland_sim.loop.runner import Case, Runner
from maryland_sim.studies.study import margins, measures, statistics, validation, work
from maryland_sim.studies.study.settings import StudySettings
from maryland_sim.studies.study.tasks import Task, TaskStore, run_tasks
from maryland_sim.studies.tuning.evaluation import candidate_config
from maryland_sim.studies.tuning.executors import open_workers
from maryland_sim.studies.tuning.settings import log_scaled
from maryland_sim.studies.tuning.window import (
    check_window,
    head_run,
    objective_value,
    simulate_with_window,
    window_steps,
)

CHOICES = ("equal_effort", "log_knee")
GAIN_SETS = ("paper",) + CHOICES


def software_versions() -> dict:
    import numba
    import pymoo
    import scipy
    return {"python": platform.python_version(), "numpy": np.__version__,
            "numba": numba.__version__, "pymoo": pymoo.__version__, "scipy": scipy.__version__}


def paper_figures(rig: Rig, run: Run, base: ControllersConfig, settings: StudySettings) -> dict:
    """Limb-1 figures of each controller at the paper's (the base config's) gains, nominal:
    whole-run figures, the SSE after the settling window (`sse_rad2_after`) and the objectives
    as the searches measure them."""
    names = settings.controllers
    s = settings
    head = Runner(rig, head_run(run, s.settling), base) if s.settling > 0.0 else None
    runs = simulate_with_window(Runner(rig, run, base), head, [Case((c, c, c)) for c in names])
    figs = sorted(set(settings.report_figures) | {o.figure for o in settings.objectives})
    out = {}
    for c, (r, settled) in zip(names, runs):
        rec = {"stable": r.stable, **{f: float(getattr(r.totals[1], f)) for f in figs}}
        rec["sse_rad2_after"] = float((settled or r.totals)[1].sse_rad2)
        rec["objectives"] = {o.name: objective_value(o, r.totals, settled)
                             for o in s.objectives}
        out[c] = rec
    return out


def validity_range(controller: str, names) -> tuple:
    """(low, high) arrays of the range the controller's gains dataclass accepts (None: open)."""
    fields = {f.name: f.metadata for f in dataclasses.fields(GAINS_CLASSES[controller])}
    lo = [fields[n].get("low") for n in names]
    hi = [fields[n].get("high") for n in names]
    return (np.array([-np.inf if v is None else v for v in lo], float),
            np.array([np.inf if v is None else v for v in hi], float))


def _summary(values) -> dict:
    v = np.asarray(values, float)
    return {"median": float(np.median(v)), "min": float(v.min()), "max": float(v.max())}


def run_study(rig: Rig, run: Run, base: ControllersConfig | None, settings: StudySettings,
              out_dir: str | Path, workers: int = 1, dask=None,
              printer: Callable[[str], None] | None = print,
              resolution: float | None = None, store: TaskStore | None = None) -> dict:
    """Run (or resume) the study of one rig, its tasks kept in `store` (None: a store under
    `out_dir`/tasks); returns every number as a JSON-ready dict (`study.json`). `resolution`
    [rad]: the q of the hypervolume's SSE floor (None: settings.encoder_resolution)."""
    t_start = time.perf_counter()
    base = ControllersConfig() if base is None else base
    run = dataclasses.replace(run, duration=float(settings.duration))
    out = Path(out_dir)
    store = TaskStore(out / "tasks") if store is None else store
    s = settings
    obj_sse, obj_eff = s.objectives
    check_window(s.settling, run, s.objectives, "study")
    paper = paper_figures(rig, run, base, s)
    unit = ((paper["pid"]["objectives"][obj_sse.name], paper["pid"]["objectives"][obj_eff.name])
            if "pid" in paper else (1.0, 1.0))
    q = s.encoder_resolution if resolution is None else float(resolution)
    floor = measures.sse_floor(run.steps - window_steps(run, s.settling), q)
    budget = s.effort_budget or unit[1]
    say = printer or (lambda _: None)
    with open_workers(workers, dask) as pool:
        say(f"maryland study: {len(s.controllers)} controllers x {len(s.seeds)} seeds, "
            f"population {s.population} x {s.generations} generations, {run.duration:g} s "
            f"runs; objectives {obj_sse.name}, {obj_eff.name}; tasks on {pool.description}")
        cost = s.population * s.generations * run.duration
        searches = [Task(f"search {c} seed {seed}", work.search,
                         (rig, run, base, c, s.tuning(seed), pool.threads), cost)
                    for c in s.controllers for seed in s.seeds]
        found = run_tasks(searches, store, pool.executor, printer, "[search] ")
        by_ctrl = {c: [f for f in found if f["controller"] == c] for c in s.controllers}
        fronts: dict[str, Any] = {}
        choices: dict[str, Any] = {}
        sets: list[tuple] = []
        warnings: list[str] = []
        for c in s.controllers:
            sets.append((f"{c} paper", c, base))
            fronts[c], merged = _front_of(by_ctrl[c], unit, s, floor)
            if merged is None:
                warnings.append(f"{c}: no search found a stable candidate")
                continue
            choices[c], chosen = _choices_of(c, by_ctrl[c], merged, budget, s, warnings)
            sets += [(f"{c} {name}", c, candidate_config(base, c, fronts[c]["variables"], x))
                     for name, x in chosen.items()]
        figs = tuple(dict.fromkeys(("sse_rad2",) + tuple(s.report_figures)
                                   + (obj_eff.figure,)))
        sweep_tasks, mc_tasks = _robustness_tasks(rig, run, sets, s, figs, pool.threads)
        held_tasks = _held_out_tasks(rig, run, sets, s, pool.threads)
        robust = run_tasks(sweep_tasks + mc_tasks + held_tasks, store, pool.executor, printer,
                           "[robust] ")
    nominal = [r for d in robust[:len(sweep_tasks)] for r in d["nominal"]]
    sweep = [r for d in robust[:len(sweep_tasks)] for r in d["sweep"]]
    n_robust = len(sweep_tasks) + len(mc_tasks)
    mc = _in_draw_order(robust[len(sweep_tasks):n_robust])
    held_out = [r for chunk in robust[n_robust:] for r in chunk]
    mc_summary = _monte_carlo_summary(sets, mc, s)
    for c in choices:
        for name in choices[c]:
            rec = next(r for r in nominal if r["label"] == f"{c} {name}")
            choices[c][name]["nominal"] = rec
    hv_by_ctrl = {c: fronts[c]["hypervolume"]["per_seed"] for c in s.controllers}
    return {
        "tool": "maryland study",
        "settings": _settings_dict(s), "seeds": list(s.seeds), "duration": run.duration,
        "software": software_versions(), "effort_budget": budget,
        "hv_unit": {obj_sse.name: unit[0], obj_eff.name: unit[1]},
        "hv_reference_point": measures.hv_reference_point(s.hv_reference).tolist(),
        **_method(rig, run, s, floor, q),
        "objectives": [o.name for o in s.objectives],
        "objective_figures": [o.figure for o in s.objectives],
        "base_gains": {c: dataclasses.asdict(getattr(base, c)) for c in s.controllers},
        "paper": paper, "fronts": fronts,
        "rank_tests": measures.rank_tests(hv_by_ctrl) if len(s.seeds) > 1 else [],
        "choices": choices, "warnings": warnings, "nominal": nominal, "sweep": sweep,
        "monte_carlo": mc_summary, "monte_carlo_records": mc,
        "held_out": held_out,
        "margins": margins.gain_set_margins(rig, run, sets),
        "wall_time_s": time.perf_counter() - t_start,
    }


def _method(rig: Rig, run: Run, s: StudySettings, floor: float, q: float) -> dict:
    """What the report states about its method: the hypervolume's floor, the settling window,
    the family of the rank tests and the held-out runs."""
    n = len(s.controllers)
    return {
        "hv_floor": {"sse": floor, "resolution_rad": q,
                     "steps": run.steps - window_steps(run, s.settling)},
        "settling": {"window_s": s.settling, "steps": window_steps(run, s.settling),
                     "applies_to": s.objectives[0].name},
        "rank_family": {"tests": "every pair of the study's controllers, on their per-seed "
                                 "hypervolumes", "size": n * (n - 1) // 2,
                        "alpha": measures.RANK_ALPHA},
        "held_out_runs": [{"run": name, "description": d, "duration": u.duration}
                          for name, d, _, u in validation.held_out_runs(rig, run, s.validation)],
    }


def _convergence(runs: list[dict], unit: tuple[float, float], s: StudySettings,
                 floor: float) -> dict:
    """Hypervolume of each generation's front, per seed, and the median over the seeds of each
    generation (of the searches that ran every generation)."""
    per_seed = [[measures.hypervolume(np.asarray(F), unit, s.hv_reference, floor) if len(F)
                 else 0.0 for F in r["generation_fronts"]] for r in runs]
    full = [h for h in per_seed if len(h) == s.generations]
    median = np.median(np.asarray(full), axis=0).tolist() if full else []
    return {"per_seed": per_seed, "median": median}


def _front_of(runs: list[dict], unit: tuple[float, float], s: StudySettings, floor: float):
    """The `fronts` entry of one controller from its searches (one per seed), and its merged
    front (X, F), None when no search found a stable candidate."""
    per_seed_hv = [measures.hypervolume(r["F"], unit, s.hv_reference, floor) if len(r["F"])
                   else 0.0 for r in runs]
    nonempty = [(r["X"], r["F"]) for r in runs if len(r["F"])]
    entry = {"hypervolume": {"per_seed": per_seed_hv, **_summary(per_seed_hv)},
             "seeds": [r["seed"] for r in runs],
             "convergence": _convergence(runs, unit, s, floor),
             "seed_fronts": [{"seed": r["seed"], "X": np.asarray(r["X"]).tolist(),
                              "F": np.asarray(r["F"]).tolist()} for r in runs],
             "variables": list(runs[0]["variables"]),
             "lower": runs[0]["lower"].tolist(), "upper": runs[0]["upper"].tolist(),
             "searches": [{k: r[k] for k in ("seed", "evaluations", "unstable",
                                             "wall_time", "simulated_runs", "error")}
                          | {"front_size": int(len(r["F"]))} for r in runs]}
    if not nonempty:
        entry["merged"] = None
        return entry, None
    X, F = measures.merged_front(nonempty)
    entry["merged"] = {"X": X.tolist(), "F": F.tolist(),
                       "hypervolume": measures.hypervolume(F, unit, s.hv_reference, floor)}
    return entry, (X, F)


def _choices_of(c: str, runs: list[dict], merged, budget: float, s: StudySettings,
                warnings: list[str]) -> tuple[dict, dict[str, np.ndarray]]:
    """The members of controller `c`'s merged front (X, F) the study reports: the one at the
    effort budget (`equal_effort`) and the knee of the log front (`log_knee`). Returns their
    records ({name: gains, objectives, bound hits}) and their gain vectors; what needs saying
    (a gain at its bound, no member within the budget) is appended to `warnings`."""
    X, F = merged
    obj_sse, obj_eff = s.objectives
    archive_X = np.concatenate([r["archive_X"] for r in runs])
    archive_stable = np.concatenate([r["archive_stable"] for r in runs])
    row_b, within = measures.choose_at_budget(F, budget)
    rows = {"equal_effort": row_b, "log_knee": measures.choose_log_knee(F)}
    records: dict[str, Any] = {}
    names, lo, hi = list(runs[0]["variables"]), runs[0]["lower"], runs[0]["upper"]
    for name, row in rows.items():
        hits = measures.bound_hits(names, X[row], lo, hi, archive_X, archive_stable,
                                   validity_range(c, names), log_scaled(s.tuning(1), c))
        warnings += [_bound_warning(c, name, h) for h in hits]
        records[name] = {
            "gains": dict(zip(names, map(float, X[row]))),
            "objectives": {obj_sse.name: float(F[row, 0]), obj_eff.name: float(F[row, 1])},
            "bound_hits": hits}
        if name == "equal_effort":
            records[name]["within_budget"] = within
            if not within:
                warnings.append(f"{c}: no front member within the effort budget "
                                f"{budget:.6g}; the least-effort member is chosen")
    return records, {name: X[row] for name, row in rows.items()}


def _bound_warning(c: str, name: str, h: dict) -> str:
    """The warning for a chosen gain within 1 % of its search bound, saying what limits it."""
    return (f"{c} {name}: {h['gain']} = {h['value']:.6g} within 1 % of its "
            f"{h['side']} bound {h['bound']:g}; " + (
                f"{100 * h['unstable_share_near']:.0f} % of the "
                f"{h['near_candidates']} candidates near that bound were unstable"
                + (" (stability limits this range)" if h["stability_limits"] else
                   " (the controller accepts no wider range)"
                   if h["at_validity_limit"] else " (widen this bound)")))


def _robustness_tasks(rig: Rig, run: Run, sets: list[tuple], s: StudySettings,
                      figs: tuple[str, ...], threads: int) -> tuple[list[Task], list[Task]]:
    """The tasks of the robustness half: one disturbance sweep per controller (its gain sets)
    and the Monte-Carlo model draws in chunks, every gain set in each; cost in simulated s."""
    per_ctrl_sets = {c: [g for g in sets if g[1] == c] for c in s.controllers}
    amps = tuple(float(a) for a in s.disturbance_amplitudes)
    sweep_tasks = [Task(f"sweep {c}", work.sweep,
                        (rig, run, tuple(per_ctrl_sets[c]), amps, s.disturbance_frequency,
                         s.disturbance_limb, figs, threads, s.settling),
                        len(per_ctrl_sets[c]) * (len(amps) + 1) * run.duration)
                   for c in s.controllers]
    chunks = work.delay_groups(work.model_draws(s.monte_carlo), s.monte_carlo.draws_per_task)
    mc_tasks = [Task(f"monte-carlo delay {dict(chunk[0][1])['delay']} draws "
                     f"{chunk[0][0]}-{chunk[-1][0]}", work.monte_carlo,
                     (rig, run, tuple(sets), chunk, figs, threads),
                     len(sets) * len(chunk) * run.duration)
                for chunk in chunks]
    return sweep_tasks, mc_tasks


def _held_out_tasks(rig: Rig, run: Run, sets: list[tuple], s: StudySettings,
                    threads: int) -> list[Task]:
    """One task per held-out run, every gain set in each; cost in simulated s."""
    return [Task(f"held-out {name}", validation.run_held_out,
                 (name, r, u, tuple(sets), s.settling, threads), len(sets) * u.duration)
            for name, _, r, u in validation.held_out_runs(rig, run, s.validation)]


def _in_draw_order(chunks: list) -> list:
    """The Monte-Carlo tasks' records in draw order (the tasks group the draws by delay), each
    draw's gain sets in set order."""
    return sorted((r for chunk in chunks for r in chunk), key=lambda r: r["draw"])


def _monte_carlo_summary(sets: list[tuple], mc: list[dict], s: StudySettings) -> dict:
    """Per gain set: its draws, the fraction stable (overall and per drawn delay), and the median
    and 95th percentile SSE [rad^2] of the stable ones with their seeded bootstrap 95 %
    intervals (None when none was stable)."""
    summary = {}
    m = s.monte_carlo
    for label, c, _ in sets:
        recs = sorted((r for r in mc if r["label"] == label), key=lambda r: r["draw"])
        sse = np.array([r["sse_rad2"] for r in recs if r["stable"]], float)
        delays = sorted({int(r["delay"]) for r in recs})
        entry = {"controller": c, "draws": len(recs),
                 "stable_fraction": len(sse) / max(1, len(recs)),
                 "stable_by_delay": {str(d): float(np.mean([r["stable"] for r in recs
                                                            if int(r["delay"]) == d]))
                                     for d in delays}}
        for key, q in (("sse_median", 50.0), ("sse_p95", 95.0)):
            entry[key] = float(np.percentile(sse, q)) if sse.size else None
            entry[f"{key}_ci95"] = (list(statistics.bootstrap_interval(
                sse, q, 0.95, m.bootstrap_resamples, m.seed)) if sse.size else None)
        summary[label] = entry
    return summary


def _settings_dict(s: StudySettings) -> dict:
    d = dataclasses.asdict(s)
    d["objectives"] = [o.name for o in s.objectives]
    d["bounds"] = {c: {g: list(b) for g, b in gains.items()} for c, gains in s.bounds.items()}
    return d
