"""`maryland analyze`: the offline analysis of rosbag2 recordings of the rig
(`maryland_sim.bags.analysis`): SSE and friends per limb and controller segment, tables,
report.json, figures.csv, comparison.csv and plots.

    maryland analyze BAG [BAG ...] --out DIR [--no-plots] [--json] [--recover] [--strict]

Bad input (not a bag, missing topics, an unwritable --out, ...) is one line on stderr and exit
2; with --strict, a bag that gives warnings exits 1.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from maryland_sim.bags.analysis import (
    AnalysisError,
    TopicNames,
    analyze_bag,
    bag_names,
    build_report,
    format_report,
    plot,
    report_json,
    write_outputs,
)
from maryland_sim.base import topics as rig_topics
from maryland_sim.base.output_paths import output_dir
from maryland_sim.cli.inputs import EXIT_BAD_INPUT

PROG = "maryland analyze"
DESCRIPTION = ("SSE (rad^2, deg^2), IAE, ITAE, RMS, max|e|, sum u^2 and time saturated per limb "
               "and per controller segment, from rosbag2 recordings of the rig (mcap or "
               "sqlite3)")


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The options of `maryland analyze`."""
    p.add_argument("bags", nargs="+", metavar="BAG",
                   help="rosbag2 bag folder, or a .mcap/.db3 file (several: a comparison)")
    p.add_argument("--out", type=Path, default=Path("results/analysis"),
                   help="folder for report.json, figures.csv, comparison.csv and plots "
                        "(default: %(default)s)")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    p.add_argument("--json", action="store_true",
                   help="print the JSON report on stdout instead of the tables")
    p.add_argument("--period", type=float, help="control period T [s] (default: from the "
                                                "stamps, t_k = k T)")
    p.add_argument("--recover", action="store_true",
                   help="analyse what can be read of a bag whose recorder was killed or whose "
                        "data is damaged (without it such a bag is an error saying what was "
                        "found); the warnings say what was lost")
    p.add_argument("--limbs", type=int, nargs="+", default=list(rig_topics.LIMBS),
                   help="limbs to analyse (default: 1 2 3)")
    p.add_argument("--error-topic-format", default=TopicNames.error,
                   help="error topic of limb {i} (default: %(default)s)")
    p.add_argument("--command-topic-format", default=TopicNames.command,
                   help="command topic of limb {i} (default: %(default)s)")
    p.add_argument("--position-topic", default=TopicNames.position,
                   help="platform position topic for the plots (default: %(default)s)")
    p.add_argument("--reference-topic", default=TopicNames.reference,
                   help="platform reference topic for the plots (default: %(default)s)")
    p.add_argument("--namespace", default=None,
                   help="namespace of the rig whose topics to read, e.g. /rig1 (default: the "
                        "one the bag holds)")
    p.add_argument("--strict", action="store_true",
                   help="exit with status 1 when a bag gives warnings (gaps, duplicates, ...)")


def run(args) -> int:
    """The `analyze` command: returns the exit status; bad input is a message, not a trace."""
    try:
        output_dir(args.out)
        topics = TopicNames(error=args.error_topic_format, command=args.command_topic_format,
                            position=args.position_topic, reference=args.reference_topic,
                            limbs=tuple(args.limbs), namespace=args.namespace)
        analyses = [analyze_bag(p, topics, period=args.period, platform=not args.no_plots,
                                recover=args.recover) for p in args.bags]
        report = build_report(analyses)
        try:
            paths = write_outputs(report, args.out)
            if not args.no_plots:
                names = bag_names([a.info.path for a in analyses])
                for name, a in zip(names, analyses):
                    sub = args.out / "plots" / (name if len(analyses) > 1 else "")
                    paths += plot(a, sub)
        except OSError as exc:
            raise AnalysisError(f"--out {args.out}: cannot write: {exc.strerror or exc}") from None
    except AnalysisError as exc:
        print(f"{PROG}: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print(f"{PROG}: interrupted", file=sys.stderr)
        return 130
    if args.json:
        print(report_json(report))
    else:
        print(format_report(report))
        print("\nwrote " + ", ".join(str(p) for p in paths))
    return 1 if (args.strict and report.warned) else 0


def register(subparsers) -> argparse.ArgumentParser:
    """Add the `analyze` subcommand to the `maryland` CLI."""
    p = subparsers.add_parser(
        "analyze", help="SSE and friends per limb and controller segment from rosbag2 bags",
        description=DESCRIPTION)
    add_arguments(p)
    p.set_defaults(func=run)
    return p
