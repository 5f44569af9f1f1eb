"""`maryland study`: the fair study of the four controllers (config/study.yaml)."""

from __future__ import annotations

import time
from pathlib import Path

from maryland_sim.base.output_paths import output_dir
from maryland_sim.cli.inputs import add_config_options, load_inputs, positive_int
from maryland_sim.studies.study import (
    DEFAULT_STUDY,
    floor_resolution,
    load_study,
    profile_rigs,
    run_profiles,
    write_profiles_report,
)


def register(subparsers) -> None:
    """Add the ``study`` subcommand to the ``maryland`` CLI."""
    p = subparsers.add_parser(
        "study", help="the four controllers tuned alike over several seeds: fronts, "
                      "hypervolume, fair choices, robustness",
        description="Tune every controller by the same NSGA-II budget over several seeds, "
                    "measure the fronts, choose fairly and test the chosen gains' robustness, "
                    "on every profile of the study file's study.profiles (the first the main "
                    "one; --profile: that profile alone). Finished tasks stay on disk: run it "
                    "again to resume.")
    add_config_options(p)
    p.add_argument("--study", type=Path, default=DEFAULT_STUDY,
                   help="study settings (default: %(default)s)")
    p.add_argument("--quick", action="store_true",
                   help="the study file's quick preset: short runs, small population, 2 seeds")
    p.add_argument("--out", type=Path, help="output folder (default results/study, "
                                            "results/study-quick with --quick)")
    p.add_argument("--workers", type=positive_int, default=1,
                   help="local worker processes running tasks side by side (default 1: this "
                        "process, cases in parallel over the cores)")
    p.add_argument("--dask", metavar="ADDRESS",
                   help="run the tasks on a dask cluster, e.g. tcp://127.0.0.1:8786")
    p.add_argument("--no-plots", action="store_true")
    p.set_defaults(func=cmd_study)


def cmd_study(args) -> int:
    rig, run, gains = load_inputs(args)
    settings = load_study(args.study, quick=args.quick)
    if args.duration is not None:
        import dataclasses
        settings = dataclasses.replace(settings, duration=float(args.duration))
    # --profile studies that profile alone; otherwise every profile of study.profiles
    rigs = ({str(args.profile): rig} if args.profile is not None
            else profile_rigs(args.rig, settings.profiles))
    floor = floor_resolution(args.rig, settings)
    out = output_dir(args.out or Path("results/study-quick" if args.quick else "results/study"))
    t0 = time.perf_counter()
    study = run_profiles(rigs, run, gains, settings, out, floor, workers=args.workers,
                         dask=args.dask, printer=lambda line: print(line, flush=True))
    paths = write_profiles_report(study, out, plots=not args.no_plots)
    print(f"\n{(out / 'study.md')}:\n")
    print((out / "study.md").read_text())
    print(f"wrote {', '.join(str(p) for p in paths)} ({time.perf_counter() - t0:.1f} s wall)")
    return 0
