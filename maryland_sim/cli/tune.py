"""`maryland tune`: NSGA-II tuning of one controller's gains, or of all four and the fair
comparison."""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path
from typing import Mapping

from maryland_sim.base.config import ConfigError
from maryland_sim.base.output_paths import output_dir
from maryland_sim.cli.inputs import add_config_options, load_inputs, positive_float, positive_int
from maryland_sim.studies.tuning import (
    CONTROLLERS,
    DEFAULT_TUNING,
    OBJECTIVE_FIELDS,
    TuningError,
    TuningSettings,
    decision_space,
    fair_comparison,
    load_tuning,
    parse_objectives,
    tune,
    write_outputs,
)


# --------------------------------------------------------------------------------------------
# CLI: maryland tune
# --------------------------------------------------------------------------------------------
def register(subparsers) -> None:
    """Add the ``tune`` subcommand to the ``maryland`` CLI."""
    p = subparsers.add_parser(
        "tune", help="NSGA-II tuning of a controller's gains (pymoo); writes the Pareto front, "
                     "a plot and a gains file",
        description="Tune a controller's gains with NSGA-II on figures of the closed-loop run "
                    "(default: limb-1 SSE and limb-1 effort, MODEL.md section 7). "
                    "`--controller all` tunes the four controllers with one budget and seed and "
                    "runs the paper's comparison with the tuned gains (the fair comparison).")
    add_config_options(p)
    p.add_argument("--controller", default="llfc", choices=CONTROLLERS + ("all",),
                   help="controller whose gains to tune, or all four (default: llfc)")
    p.add_argument("--tuning", type=Path, default=DEFAULT_TUNING,
                   help="bounds, objectives and NSGA-II settings (default: %(default)s)")
    p.add_argument("--objective", action="append", metavar="FIGURE:LIMB",
                   help="objective to minimise, repeatable, e.g. --objective sse_rad2:1 "
                        "--objective effort:1 (FIGURE: " + ", ".join(OBJECTIVE_FIELDS)
                        + "; LIMB: 1, 2, 3 or all); replaces the tuning file's list")
    p.add_argument("--population", type=positive_int, help="individuals per generation")
    p.add_argument("--generations", type=positive_int, help="stop after N generations")
    p.add_argument("--evaluations", type=positive_int,
                   help="stop after the generation that reaches N evaluations")
    p.add_argument("--wall-time", type=positive_float, metavar="SECONDS",
                   help="stop after the generation that passes this wall time")
    p.add_argument("--seed", type=int, help="random seed (same seed, same front)")
    p.add_argument("--workers", type=positive_int, default=1,
                   help="local worker processes, each running a chunk of the population as one "
                        "batch (default 1: this process, cases in parallel over the cores); "
                        "with --dask: the number of chunks")
    p.add_argument("--dask", metavar="ADDRESS",
                   help="dask.distributed scheduler to evaluate on, e.g. tcp://10.0.0.5:8786")
    p.add_argument("--out", type=Path, help="output folder (default: results/tune/<controller>)")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    p.add_argument("--no-compare", action="store_true",
                   help="with --controller all: tune only, skip the comparison")
    p.add_argument("--quiet", action="store_true", help="no per-generation progress lines")
    p.set_defaults(func=cmd_tune)


def settings_from_args(args) -> TuningSettings:
    """The tuning file's settings with the command line's overrides."""
    settings = load_tuning(args.tuning)
    limits = (args.generations, args.evaluations, args.wall_time)
    if any(v is not None for v in limits):
        # command-line limits replace the file's
        settings = dataclasses.replace(settings, generations=args.generations or 0,
                                       evaluations=args.evaluations or 0,
                                       wall_time=float(args.wall_time or 0.0))
    if args.seed is not None and args.seed < 0:
        raise ConfigError(f"--seed: expected a non-negative integer, got {args.seed}")
    objectives = parse_objectives(args.objective, "--objective") if args.objective else None
    return settings.replace(population=args.population, seed=args.seed, objectives=objectives)


def cmd_tune(args) -> int:
    """`maryland tune`: one controller, or all four and the fair comparison."""
    rig, run, base = load_inputs(args)
    settings = settings_from_args(args)
    printer = None if args.quiet else (lambda s: print(s, flush=True))
    say = lambda s: print(s, flush=True)   # noqa: E731
    try:
        if args.controller == "all":
            out = output_dir(args.out or Path("results/tune/all"))
            for c in CONTROLLERS:   # fail fast on missing bounds, before hours of search
                decision_space(settings, c)
            results, _config, _cmp, paths = fair_comparison(
                rig, run, base, settings, out, workers=args.workers, dask=args.dask,
                printer=printer, plots=not args.no_plots,
                compare=not args.no_compare)
            if args.quiet and _cmp is not None:
                from maryland_sim.studies.comparison import disturbance_table, nominal_table
                say(nominal_table(_cmp))
                say("")
                say(disturbance_table(_cmp, limb=1))
            say("")
            for c, r in results.items():
                say(f"{c:<11} {r.evaluations} evaluations, {r.unstable} unstable, "
                    f"{r.wall_time:.1f} s; chosen {_fmt_gains(r.chosen_gains)} -> "
                    f"{_fmt_gains(r.chosen_objectives)}")
            say(f"wrote {paths['gains']} (all four tuned gains) and per-controller fronts under "
                f"{out}" + (f"; comparison in {out / 'compare'}" if "compare" in paths else ""))
            say(f"run it: maryland compare --gains {paths['gains']}")
            return 0
        out = output_dir(args.out or Path("results/tune") / args.controller)
        r = tune(rig, run, base, args.controller, settings, workers=args.workers, dask=args.dask,
                 printer=printer)
        paths = write_outputs(r, out, plot=not args.no_plots)
    except TuningError as exc:
        print(f"maryland tune: {exc}", file=sys.stderr)
        return 1
    say(f"\n{r.controller}: {r.evaluations} evaluations in {r.generations} generations, "
        f"{r.unstable} unstable, {r.wall_time:.1f} s wall; front of {len(r.F)} points")
    say(f"chosen point: {_fmt_gains(r.chosen_gains)} -> {_fmt_gains(r.chosen_objectives)}")
    say("wrote " + ", ".join(str(p) for p in paths.values()))
    say(f"run it: controller_node --ros-args --params-file {paths['gains']}   or   "
        f"maryland compare --gains {paths['gains']}")
    return 0


def _fmt_gains(d: Mapping[str, float]) -> str:
    return "{" + ", ".join(f"{k}: {v:.5g}" for k, v in d.items()) + "}"
