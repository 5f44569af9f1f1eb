"""The main job (`make demo` / `maryland demo`): the paper's run through the whole ROS 2 graph.

Starts the composed `rig` (simulator, trajectory, three controllers, recorder) on the paper's
30 s run with LLFC on every limb, records it to a rosbag2 bag, analyses the bag into the SSE
table, JSON/CSV and plots, and checks the bag's SSE against the offline closed-loop runner on the
same configuration.
"""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from maryland_sim.base.config import ConfigError, profile_path
from maryland_sim.base.output_paths import output_dir


def rig_command(args, bag: Path, controller: str) -> list[str]:
    """The `rig` command line for the inputs of the shared options."""
    cmd = [sys.executable, "-m", "maryland_sim.nodes.rig", "--ros-args", "--log-level", "warn",
           "--params-file", str(args.rig)]
    if getattr(args, "profile", None):                # the profile's values over the rig file
        cmd += ["--params-file", str(profile_path(args.profile))]
    cmd += ["--params-file", str(args.run), "--params-file", str(args.controllers)]
    for g in args.gains:
        cmd += ["--params-file", str(g)]
    cmd += ["-p", f"controller_type:={controller}", "-p", f"output:={bag}"]
    if args.duration is not None:
        cmd += ["-p", f"run.duration:={float(args.duration)}"]
    return cmd


def demo_domain(requested: int | None) -> int:
    """The DDS domain of the demo's graph: `requested`, or one of its own (60..99, never the
    env file's default 42), so it cannot mix with a graph already running on the user's domain."""
    if requested is not None:
        return requested
    domain = 60 + os.getpid() % 40
    return domain if domain != 42 else 43


def run_rig(cmd: list[str], timeout: float, domain: int) -> int:
    """Run the rig in its own process group; Ctrl-C and the time bound stop it cleanly."""
    env = dict(os.environ)
    env["ROS_DOMAIN_ID"] = str(domain)
    proc = subprocess.Popen(cmd, env=env, start_new_session=True)
    try:
        return proc.wait(timeout=timeout)
    except (KeyboardInterrupt, subprocess.TimeoutExpired):
        os.killpg(proc.pid, signal.SIGINT)
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
        raise


def main_job(args) -> int:
    from maryland_sim.bags import analysis
    from maryland_sim.cli.inputs import load_inputs
    from maryland_sim.loop.runner import Runner

    rig, run, gains = load_inputs(args)          # a bad config stops here, naming the key
    out: Path = output_dir(args.out)
    bag = out / "bag"
    if bag.is_symlink() or (bag.exists() and not bag.is_dir()):
        raise ConfigError(f"--out {out}: {bag} is not a folder; the demo records its bag there "
                          "(move it away)")
    if bag.exists():
        import shutil
        shutil.rmtree(bag)
    ctrl = args.controller
    domain = demo_domain(args.domain)
    print(f"[demo] the rig on the paper's run: {run.duration:g} s at T = {run.period * 1e3:g} ms, "
          f"{ctrl} on every limb, recording to {bag} (ROS_DOMAIN_ID {domain})", flush=True)
    t0 = time.perf_counter()
    code = run_rig(rig_command(args, bag, ctrl), timeout=max(600.0, 60.0 * run.duration),
                   domain=domain)
    wall = time.perf_counter() - t0
    if code != 0:
        print(f"[demo] the rig exited with code {code}", file=sys.stderr)
        return code
    print(f"[demo] {run.steps} lockstep steps recorded; the rig process ran {wall:.1f} s wall, "
          f"start-up included", flush=True)

    try:
        result = analysis.analyze_bag(bag, period=run.period)
    except analysis.AnalysisError as exc:
        print(f"[demo] the recorded bag could not be analysed: {exc}", file=sys.stderr)
        return 1
    report = analysis.build_report([result])
    print(analysis.format_report(report))
    paths = analysis.write_outputs(report, out)
    paths += analysis.plot(result, out)

    offline = Runner(rig, run, gains).run_one((ctrl, ctrl, ctrl))
    print("\n[demo] the bag against the offline closed-loop runner (same configuration):")
    worst = 0.0
    for limb in (1, 2, 3):
        a = result.report.limbs[limb].total.sse_rad2
        b = offline.totals[limb].sse_rad2
        rel = abs(a - b) / max(abs(b), 1e-300)
        worst = max(worst, rel if math.isfinite(rel) else math.inf)   # a NaN SSE disagrees
        print(f"  limb {limb}: SSE bag {a:.12e} rad^2, offline {b:.12e} rad^2, "
              f"relative difference {rel:.1e}")
    print("\n[demo] wrote " + ", ".join(str(p) for p in paths))
    if worst > 1e-9:
        print(f"[demo] the graph and the offline runner disagree ({worst:.1e} > 1e-9)",
              file=sys.stderr)
        return 1
    return 0
