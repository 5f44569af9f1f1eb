"""`maryland`: the rig's command line: offline runs and studies, a running rig's parameters.

`param` and `experiment` talk to a running rig; the others work offline.

Every subcommand reads the same `config/*.yaml` files as the nodes. Bad input ends with a message
naming what is wrong and a non-zero exit, never a traceback.
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading
import time
from pathlib import Path

from maryland_control.registry import NAMES
from maryland_sim.base.config import CONFIG_DIR, ConfigError
from maryland_sim.base.output_paths import output_dir, output_file
from maryland_sim.cli.inputs import (
    EXIT_BAD_INPUT,
    add_config_options,
    check_controller_names,
    load_inputs,
)


def print_run_summary(result, run) -> None:
    """Per-limb figures of one run, as a table."""
    print(f"{'limb':<6}{'controller':<12}{'SSE [rad^2]':>14}{'SSE [deg^2]':>14}{'IAE':>11}"
          f"{'RMS [rad]':>12}{'max|e| [rad]':>14}{'sum u^2':>12}")
    for limb in (1, 2, 3):
        f = result.totals[limb]
        ctrl = "/".join(dict.fromkeys(result.series[limb].controller)) if result.series else ""
        print(f"{limb:<6}{ctrl:<12}{f.sse_rad2:>14.5e}{f.sse_deg2:>14.5e}{f.iae:>11.3e}"
              f"{f.rms:>12.3e}{f.max_abs:>14.3e}{f.effort:>12.4e}")
    if not result.stable:
        print(f"UNSTABLE: {result.failure}")


# ----------------------------------------------------------------------------------------------
def cmd_simulate(args) -> int:
    """One offline closed-loop run; prints SSE per limb."""
    from maryland_sim.loop.runner import Runner, Switch

    rig, run, gains = load_inputs(args)
    names = args.controller if len(args.controller) == 3 else args.controller * 3
    if len(args.controller) not in (1, 3):
        raise ConfigError("--controller: give one name for all limbs or three (limb 1, 2, 3)")
    check_controller_names("--controller", names)
    switches = []
    for spec in args.switch:
        try:
            t_s, limb_s, name = spec.split(":")
            step, limb = int(round(float(t_s) / run.period)), int(limb_s)
        except ValueError:
            raise ConfigError(f"--switch {spec!r}: expected TIME:LIMB:CONTROLLER, "
                              "e.g. 5.0:1:llfc") from None
        check_controller_names(f"--switch {spec!r}", [name])
        if limb not in (1, 2, 3) or not 0 < step < run.steps:
            raise ConfigError(f"--switch {spec!r}: expected a limb 1, 2 or 3 and a time inside the "
                              f"run, (0, {run.duration:g}) s")
        switches.append(Switch(step, limb, name))
    if args.out:
        output_dir(args.out)
    t0 = time.perf_counter()
    runner = Runner(rig, run, gains)
    result = runner.run_one(names, switches=switches, disturbance_amplitude=args.disturbance)
    wall = time.perf_counter() - t0
    print(f"closed-loop run: {run.duration:g} s at T = {run.period * 1e3:g} ms, "
          f"controllers {', '.join(names)}, disturbance "
          f"{run.disturbance.amplitude if args.disturbance is None else args.disturbance:g} N m "
          f"({wall:.2f} s wall)")
    if args.profile:
        print(f"profile {args.profile}: the figures are of the true tracking error; the "
              f"controllers saw the measured state")
    print_run_summary(result, run)
    if args.out:
        import json
        (args.out / "simulate.json").write_text(json.dumps({
            "stable": result.stable, "failure": result.failure,
            "limbs": {str(i): result.totals[i].as_dict() for i in (1, 2, 3)}}, indent=1))
        print(f"wrote {args.out / 'simulate.json'}")
    return 0 if result.stable else 1


def cmd_compare(args) -> int:
    """The paper's comparison: tables, JSON/CSV and plots."""
    from maryland_sim.studies.comparison import (
        disturbance_table,
        nominal_table,
        plot_comparison,
        run_comparison,
        write_comparison,
    )

    rig, run, gains = load_inputs(args)
    check_controller_names("--only", args.controllers_list)
    out = output_dir(args.out)
    t0 = time.perf_counter()
    cmp = run_comparison(rig, run, gains, controllers=args.controllers_list)
    wall = time.perf_counter() - t0
    print(f"{len(cmp.results)} closed-loop runs of {run.duration:g} s in {wall:.1f} s wall\n")
    print(nominal_table(cmp))
    print()
    print(disturbance_table(cmp, limb=args.limb))
    paths = write_comparison(cmp, out)
    if not args.no_plots:
        paths += plot_comparison(cmp, out)
    print("\nwrote " + ", ".join(str(p) for p in paths))
    return 0


def cmd_animate(args) -> int:
    """A recorded run as a GIF (or MP4) of the manipulator moving."""
    from maryland_sim.bags.analysis import AnalysisError
    from maryland_sim.bags.animation import animate_bag
    from maryland_sim.base.config import load_rig

    rig = load_rig(args.rig)
    out = output_file(args.out or Path(args.bag).with_suffix("").parent / "run.gif")
    t0 = time.perf_counter()
    try:
        path = animate_bag(args.bag, out, rig, fps=args.fps, speed=args.speed, rig_file=args.rig,
                           warn=lambda line: print(f"maryland animate: warning: {line}",
                                                   file=sys.stderr, flush=True))
    except AnalysisError as exc:
        raise ConfigError(str(exc)) from None
    print(f"wrote {path} ({time.perf_counter() - t0:.1f} s wall)")
    return 0


def cmd_view(args) -> int:
    """A recorded run's /rig/markers as a rerun recording; with --serve, in rerun's web viewer."""
    from maryland_sim.bags import rerun_view
    from maryland_sim.bags.analysis import AnalysisError

    out = output_file(args.out or Path(args.bag).with_suffix("").parent / "run.rrd")
    t0 = time.perf_counter()
    try:
        if args.serve:                  # a taken port is said before the bag is read
            rerun_view.check_port_free(args.port)
        pictures = rerun_view.recorded_pictures(args.bag)
        path = rerun_view.write_rrd(pictures, out)
        print(f"wrote {path}: {len(pictures)} pictures of the rig over {pictures[-1].t:.3f} s "
              f"of sim time ({time.perf_counter() - t0:.1f} s wall)", flush=True)
        if not args.serve:
            print(f"open it with: rerun {path}")
            return 0
        viewer = rerun_view.serve_web(path, web_port=args.port)
    except AnalysisError as exc:
        raise ConfigError(str(exc)) from None
    print(f"serving the web viewer on 127.0.0.1 only, open {viewer.url} (Ctrl-C ends)",
          flush=True)
    for sig in (signal.SIGTERM, signal.SIGHUP):   # these end it like Ctrl-C: viewer stopped too
        signal.signal(sig, lambda *_: sys.exit(0))
    try:
        return viewer.wait()
    except KeyboardInterrupt:         # the way to end it
        return 0
    finally:
        viewer.stop()


def cmd_demo(args) -> int:
    """The main job: the paper's run through the rig, SSE table and plots."""
    from maryland_sim.cli import demo
    return demo.main_job(args)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="maryland", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    p = sub.add_parser("simulate", help="one offline closed-loop run, SSE per limb")
    add_config_options(p)
    p.add_argument("--controller", nargs="+", default=["llfc"],
                   help="controller for all limbs, or one per limb (pid, fopid, fofp_fopid, llfc)")
    p.add_argument("--disturbance", type=float, help="limb-1 disturbance amplitude A_d [N m]")
    p.add_argument("--switch", action="append", default=[], metavar="TIME:LIMB:CONTROLLER",
                   help="switch a limb's controller at a time, e.g. 15.0:1:llfc (repeatable)")
    p.add_argument("--out", type=Path, help="folder for simulate.json")
    p.set_defaults(func=cmd_simulate)

    p = sub.add_parser("compare", help="the paper's comparison of the four controllers")
    add_config_options(p)
    p.add_argument("--out", type=Path, default=Path("results/compare"), help="output folder")
    p.add_argument("--limb", type=int, default=1, choices=(1, 2, 3),
                   help="limb whose SSE the disturbance table shows (default 1)")
    p.add_argument("--only", dest="controllers_list", nargs="+",
                   default=list(NAMES), help="controllers to compare (default: all)")
    p.add_argument("--no-plots", action="store_true")
    p.set_defaults(func=cmd_compare)

    p = sub.add_parser("animate", help="a recorded run as a GIF (or MP4) of the manipulator")
    p.add_argument("bag", metavar="BAG", help="rosbag2 bag folder, or a .mcap/.db3 file")
    p.add_argument("--out", type=Path,
                   help="output file, .gif or .mp4 (MP4 needs ffmpeg; default: run.gif beside "
                        "the bag)")
    p.add_argument("--rig", type=Path, default=CONFIG_DIR / "rig.yaml",
                   help="the recorded rig's geometry (default: %(default)s)")
    p.add_argument("--fps", type=float, default=10.0, help="frames per second (default 10)")
    p.add_argument("--speed", type=float, default=2.0,
                   help="sim seconds per second of animation (default 2: twice real time)")
    p.set_defaults(func=cmd_animate)

    p = sub.add_parser("view", help="a recorded run's picture of the rig in rerun (3D over "
                                    "sim time)")
    p.add_argument("bag", metavar="BAG", help="rosbag2 bag folder, or a .mcap/.db3 file, "
                                              "holding /rig/markers")
    p.add_argument("--out", type=Path,
                   help="the rerun recording to write, .rrd (default: run.rrd beside the bag)")
    p.add_argument("--serve", action="store_true",
                   help="serve rerun's web viewer showing it, on 127.0.0.1, until Ctrl-C")
    p.add_argument("--port", type=int, default=0, choices=range(0, 65536), metavar="0..65535",
                   help="the web viewer's HTTP port with --serve (default 0: a free one; a port "
                        "another program holds is refused)")
    p.set_defaults(func=cmd_view)

    p = sub.add_parser("demo", help="the main job: the paper's run through the rig")
    add_config_options(p)
    p.add_argument("--out", type=Path, default=Path("results/demo"), help="output folder")
    p.add_argument("--controller", default="llfc", help="controller on every limb (default llfc)")
    p.add_argument("--domain", type=int, choices=range(0, 102), metavar="0..101",
                   help="ROS_DOMAIN_ID of the demo's graph (default: one of its own, 60..99)")
    p.set_defaults(func=cmd_demo)

    from maryland_sim.cli import analyze, experiment, param, study, tune
    for module in (analyze, tune, param, study, experiment):
        module.register(sub)
    return parser


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised where the program is, so that it ends as on Ctrl-C: every `finally`
    and `with` on the way out runs (worker processes ended, child processes stopped)."""


def _raise_terminated(signum, frame) -> None:
    raise Terminated(signal.Signals(signum).name)


def main(argv=None) -> int:
    from maryland_sim.model.kinematics import WorkspaceError

    parser = build_parser()
    args = parser.parse_args(argv)
    in_main_thread = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGTERM, _raise_terminated) if in_main_thread else None
    try:
        return int(args.func(args) or 0)
    except (ConfigError, WorkspaceError) as exc:
        print(f"maryland {args.command}: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except Terminated:
        print(f"maryland {args.command}: terminated by SIGTERM", file=sys.stderr)
        return 128 + signal.SIGTERM
    except KeyboardInterrupt:
        print(f"maryland {args.command}: interrupted", file=sys.stderr)
        return 130
    finally:
        if in_main_thread:
            signal.signal(signal.SIGTERM, previous)


if __name__ == "__main__":
    sys.exit(main())
