"""What a search writes: the front as CSV and JSON, its plot, and the chosen gains as a ROS 2
parameter file that the controller node and `maryland compare --gains` load as it is."""

from __future__ import annotations

import csv
import dataclasses
import json
from pathlib import Path

import numpy as np

from maryland_control.gains import gains_yaml
from maryland_sim.loop.metrics import FIGURES
from maryland_sim.studies.tuning.search import TuningResult


def gains_file_text(result: TuningResult) -> str:
    """ROS 2 parameter file with the chosen gains (loads with --params-file and --gains)."""
    objs = ", ".join(f"{k} = {v:.6g}" for k, v in result.chosen_objectives.items())
    header = (f"{result.controller} gains tuned by `maryland tune` (NSGA-II, population "
              f"{result.settings.population}, {result.generations} generations, "
              f"{result.evaluations} evaluations, seed {result.settings.seed}) on "
              f"{result.run.duration:g} s runs.\nChosen front point: {objs}.\n"
              f"Use: controller_node --ros-args --params-file FILE, "
              f"or maryland compare --gains FILE")
    return gains_yaml({result.controller: result.gains}, header=header)


def front_records(result: TuningResult) -> list[dict]:
    """One row per front member: index, chosen flag, gains, objectives (the CSV's rows)."""
    rows = []
    for j, (x, f) in enumerate(zip(result.X, result.F)):
        row = {"index": j, "chosen": j == result.chosen}
        row.update({n: float(v) for n, v in zip(result.variables, x)})
        row.update({o.name: float(v) for o, v in zip(result.objectives, f)})
        rows.append(row)
    return rows


def result_json(result: TuningResult) -> dict:
    """The whole result as plain data: variables, bounds, front, chosen point, search, run."""
    s = result.settings
    return {
        "controller": result.controller,
        "variables": list(result.variables),
        "bounds": {n: [float(lo), float(hi)] for n, lo, hi in
                   zip(result.variables, result.lower, result.upper)},
        "objectives": [{"name": o.name, "figure": o.figure, "limb": o.limb or "all",
                        "unit": FIGURES[o.figure]} for o in result.objectives],
        "front": [{"gains": {n: float(v) for n, v in zip(result.variables, x)},
                   "objectives": {o.name: float(v) for o, v in zip(result.objectives, f)}}
                  for x, f in zip(result.X, result.F)],
        "chosen": {"index": result.chosen, "gains": dataclasses.asdict(result.gains),
                   "objectives": result.chosen_objectives,
                   "rule": "nearest the ideal point, objectives normalised to [0, 1] over "
                           "the front"},
        "search": {"population": s.population, "generations": result.generations,
                   "evaluations": result.evaluations, "unstable": result.unstable,
                   "seed": s.seed, "wall_time_s": result.wall_time, "evaluated": result.backend,
                   "limits": {"generations": s.generations, "evaluations": s.evaluations,
                              "wall_time_s": s.wall_time},
                   "algorithm": dataclasses.asdict(s.algorithm)},
        "run": {"duration_s": result.run.duration, "period_s": result.run.period,
                "error_bound_deg": result.run.error_bound_deg,
                "reference": result.run.reference.kind},
        "progress": result.progress,
    }


def plot_front(result: TuningResult, path: Path) -> Path:
    """PNG of the front (first two objectives) with the chosen point marked (paper's Fig. 5(d))."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.5, 5))
    o = result.objectives
    if len(o) >= 2:
        ev = result.archive_F[result.archive_stable]
        if ev.size:
            ax.scatter(ev[:, 0], ev[:, 1], s=8, c="0.8", label="evaluated (stable)")
        ax.plot(result.F[:, 0], result.F[:, 1], "o-", c="tab:blue", ms=5, lw=1,
                label=f"Pareto front ({len(result.F)})")
        c = result.F[result.chosen]
        ax.plot(c[0], c[1], "*", c="tab:red", ms=16, label="chosen point")
        ax.annotate(", ".join(f"{k}={v:.3g}" for k, v in result.chosen_gains.items()),
                    (c[0], c[1]), textcoords="offset points", xytext=(8, 8), fontsize=8)
        ax.set_xlabel(o[0].label)
        ax.set_ylabel(o[1].label)
        if len(o) > 2:
            ax.set_title(f"{result.controller}: front, first two of {len(o)} objectives")
        else:
            ax.set_title(f"{result.controller}: Pareto front (NSGA-II)")
        if len(result.F) > 1 and np.all(result.F[:, :2] > 0):
            lo, hi = result.F[:, :2].min(axis=0), result.F[:, :2].max(axis=0)
            if hi[0] / lo[0] > 100:
                ax.set_xscale("log")
            if hi[1] / lo[1] > 100:
                ax.set_yscale("log")
            # keep the front in view when the evaluated cloud is much wider
            pad = 0.15 * (hi - lo) + 1e-12 * np.abs(hi)
            if ax.get_xscale() == "linear":
                ax.set_xlim(lo[0] - pad[0], hi[0] + pad[0])
            if ax.get_yscale() == "linear":
                ax.set_ylim(lo[1] - pad[1], hi[1] + pad[1])
    else:
        ax.plot(np.arange(len(result.F)), result.F[:, 0], "o", c="tab:blue")
        ax.plot([result.chosen], [result.F[result.chosen, 0]], "*", c="tab:red", ms=16,
                label="chosen point")
        ax.set_xlabel("front member")
        ax.set_ylabel(o[0].label)
        ax.set_title(f"{result.controller}: best found (single objective)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def write_outputs(result: TuningResult, out_dir: str | Path, plot: bool = True) -> dict:
    """front.csv, front.json, front.png and gains.yaml in `out_dir`; returns {kind: path}."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = {}
    rows = front_records(result)
    paths["csv"] = out / "front.csv"
    with paths["csv"].open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    paths["json"] = out / "front.json"
    paths["json"].write_text(json.dumps(result_json(result), indent=1))
    paths["gains"] = out / "gains.yaml"
    paths["gains"].write_text(gains_file_text(result))
    if plot:
        paths["png"] = plot_front(result, out / "front.png")
    return paths
