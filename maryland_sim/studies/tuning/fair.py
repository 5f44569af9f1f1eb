"""The fair comparison: every controller tuned by the same search (budget, seed, objectives),
then the paper's comparison, nominal and disturbed, with the tuned gains."""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path
from typing import Any, Callable, Sequence

from maryland_control.gains import ControllersConfig, gains_yaml
from maryland_sim.base.config import Rig, Run
from maryland_sim.studies.comparison import (
    disturbance_table,
    nominal_table,
    plot_comparison,
    run_comparison,
    write_comparison,
)
from maryland_sim.studies.tuning.executors import open_workers
from maryland_sim.studies.tuning.outputs import write_outputs
from maryland_sim.studies.tuning.search import tune
from maryland_sim.studies.tuning.settings import CONTROLLERS, TuningSettings


def fair_comparison(rig: Rig, run: Run, base: ControllersConfig | None, settings: TuningSettings,
                    out_dir: str | Path, controllers: Sequence[str] = CONTROLLERS,
                    workers: int = 1, dask=None, printer: Callable[[str], None] | None = print,
                    plots: bool = True, compare: bool = True):
    """Tune each controller with one budget, seed and objective set; write one gains file; then
    run the paper's comparison (nominal and disturbed) with the tuned gains. The four searches
    share one executor (`open_workers(workers, dask)`), so worker processes start once.

    Returns (results {controller: TuningResult}, combined config, Comparison or None, paths).
    """
    base = ControllersConfig() if base is None else base
    out = Path(out_dir)
    results: dict[str, Any] = {}
    paths: dict[str, Any] = {}          # per controller its files, and "gains", "compare"
    config = base
    with open_workers(workers, dask) as pool:
        for c in controllers:
            r = tune(rig, run, base, c, settings, printer=printer, prefix=f"[{c}] ", pool=pool)
            results[c] = r
            paths[c] = write_outputs(r, out / c, plot=plots)
            config = dataclasses.replace(config, **{c: r.gains})
            if printer is not None:
                printer(f"[{c}] chosen {r.chosen_gains} -> {r.chosen_objectives}")
    s = settings
    header = (f"Gains of {', '.join(controllers)} tuned by `maryland tune --controller all`: "
              f"one NSGA-II budget (population {s.population}, limits generations "
              f"{s.generations or '-'}, evaluations {s.evaluations or '-'}, wall time "
              f"{s.wall_time or '-'} s), seed {s.seed}, objectives "
              f"{', '.join(o.name for o in s.objectives)}, {run.duration:g} s runs.\n"
              f"Use: controller_node --ros-args --params-file FILE, "
              f"or maryland compare --gains FILE")
    paths["gains"] = out / "gains.yaml"
    out.mkdir(parents=True, exist_ok=True)
    paths["gains"].write_text(gains_yaml({c: results[c].gains for c in controllers}, header=header))
    cmp = None
    if compare:
        t0 = time.perf_counter()
        cmp = run_comparison(rig, run, config, controllers=tuple(controllers))
        if printer is not None:
            printer(f"\nComparison with the tuned gains ({len(cmp.results)} runs of "
                    f"{run.duration:g} s, {time.perf_counter() - t0:.1f} s wall)\n")
            printer(nominal_table(cmp))
            printer("")
            printer(disturbance_table(cmp, limb=1))
        cdir = out / "compare"
        paths["compare"] = write_comparison(cmp, cdir)
        if plots:
            paths["compare"] += plot_comparison(cmp, cdir)
    return results, config, cmp, paths
