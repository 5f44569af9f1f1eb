"""Speed of the ROS 2 graph: lockstep steps per second, composed and as separate processes, and
the share of fresh commands when free-running at 1 kHz.

    python bench/bench_graph.py [--duration 5.0] [--free-duration 5.0] [--repeat 1]
                                [--only lockstep|free]

At T = 1 ms with the full plant (RK4, 2 sub-steps) and LLFC on all limbs (config/*.yaml as they
are), each configuration is run for `--duration` seconds of sim time and timed by the simulator
itself (its final log line "run complete: N steps in X s wall (Y steps/s)": from step 0, which is
published once the whole graph is matched, to the last step; start-up is not counted):

  (1) the composed `rig` process (one executor), without and with the recorder;
  (2) separate processes: sim_node, trajectory_node, 3 x controller_node, with and without
      recorder_node (with it, as `rig` records: every lockstep publisher waits for the
      recorder's subscription and the sim syncs with it every 250 steps, which relies on the
      20 ms writer heartbeat of config/fastdds_profile.xml);
  (3) free-running (`lockstep:=false`, a wall-clock tick every 1 ms) in the composed rig, for
      `--free-duration` s, `--free-repeat` times each: the share of limb-steps whose command was
      fresh (the command answering step k was taken before tick k+1; see
      maryland_sim.nodes.sim_node),
      target >= 99 % (the median of the runs). `--variants` picks them (default events,fifo):
      `events`, the rig as it is (EventsExecutor, the sim's rcl timer); `single`, the
      SingleThreadedExecutor; `loop`, the tick driven from the spin loop by deadlines instead of
      an rcl timer (this script's --child-loop, the rig's nodes composed the same way); `fifo`,
      the rig under SCHED_FIFO (`chrt -f 20`, where permitted); `separate`, the five nodes as
      separate processes (sim, trajectory, 3 controllers), at every period of `--periods`
      (ms), the fastest first: it prints the highest rate whose median holds the target.
      `--busy N` keeps N more processes spinning on the CPU (a busy core) through the
      free-running runs.

It prints each figure beside its baseline from the same run: the composed rig against the
separate processes (ratio) and every lockstep figure against real time (1,000 steps/s). Every
process gets its own process group and ROS_DOMAIN_ID (DDS on loopback by the rig's profile);
it is stopped with SIGINT to the group, SIGKILL after a bound. The figures depend on what else
the machine runs: the load average is printed with them.
"""

from __future__ import annotations

import argparse
import os
import re
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
CONFIG = REPO / "config"
PARAMS = [str(CONFIG / f) for f in ("rig.yaml", "run.yaml", "controllers.yaml")]
REAL_TIME = 1000.0                      # steps/s at T = 1 ms
FRESH_TARGET = 0.99
sys.path.insert(0, str(REPO))
from maryland_sim.nodes.rig import SYNC_EVERY  # noqa: E402  (what `rig` uses with a recorder)

DONE = re.compile(r"run complete: (\d+) steps in ([\d.]+) s wall \((\d+) steps/s\)")
FRESH = re.compile(r"fresh ([\d.]+) % of limb-steps, all three fresh ([\d.]+) % of steps; "
                   r"per limb 1/2/3: fresh \[([\d, ]+)\], late \[([\d, ]+)\], "
                   r"missing \[([\d, ]+)\], held \[([\d, ]+)\], fallback to 0 V \[([\d, ]+)\]"
                   r".*timer overruns (\d+)")

FREE_VARIANTS = {"events": "rig as it is (EventsExecutor, rcl timer)",
                 "separate": "separate processes",
                 "single": "SingleThreadedExecutor",
                 "loop": "EventsExecutor, tick from the spin loop",
                 "fifo": "rig as it is under SCHED_FIFO (chrt -f 20)"}

_domains = iter(range(150 + os.getpid() % 50, 233))


@dataclass
class Result:
    steps: int
    wall: float
    rate: float
    line: str


def ros_env(**extra) -> dict:
    env = dict(os.environ)
    env.pop("ROS_AUTOMATIC_DISCOVERY_RANGE", None)   # the rig's profile keeps DDS on loopback
    env["ROS_DOMAIN_ID"] = str(next(_domains))
    env["PYTHONUNBUFFERED"] = "1"
    env.setdefault("FASTDDS_DEFAULT_PROFILES_FILE", str(CONFIG / "fastdds_profile.xml"))
    env.update(extra)
    return env


def ros_args(*params: str, files: bool = True) -> list[str]:
    out = ["--ros-args"]
    if files:
        for f in PARAMS:
            out += ["--params-file", f]
    for p in params:
        out += ["-p", p]
    return out


def module(name: str) -> list[str]:
    return [sys.executable, "-m", name]


class Group:
    """Processes started in their own process groups, stopped with SIGINT then SIGKILL."""

    def __init__(self, logdir: Path):
        self.logdir = logdir
        self.procs: list[tuple[str, subprocess.Popen, Path]] = []

    def start(self, name: str, argv: list[str], env: dict) -> subprocess.Popen:
        log = self.logdir / f"{name}.log"
        f = log.open("w")
        proc = subprocess.Popen(argv, env=env, stdout=f, stderr=subprocess.STDOUT,
                                stdin=subprocess.DEVNULL, start_new_session=True, cwd=REPO)
        f.close()
        self.procs.append((name, proc, log))
        return proc

    def log(self, name: str) -> str:
        return next(log for n, _, log in self.procs if n == name).read_text()

    def stop(self, bound: float = 10.0) -> None:
        for _, proc, _ in self.procs:
            if proc.poll() is None:
                try:
                    os.killpg(proc.pid, signal.SIGINT)
                except ProcessLookupError:
                    pass
        deadline = time.monotonic() + bound
        for _, proc, _ in self.procs:
            try:
                proc.wait(timeout=max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                try:
                    os.killpg(proc.pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
                proc.wait(timeout=5.0)


def wait_done(group: Group, sim: subprocess.Popen, name: str, bound: float) -> Result:
    try:
        sim.wait(timeout=bound)
    except subprocess.TimeoutExpired:
        group.stop()
        raise RuntimeError(f"{name}: no end within {bound:.0f} s; log:\n{group.log(name)[-3000:]}")
    text = group.log(name)
    m = DONE.search(text)
    if sim.returncode != 0 or m is None:
        group.stop()
        raise RuntimeError(f"{name} exited {sim.returncode} without a complete run; "
                           f"log:\n{text[-3000:]}")
    line = text[m.start():].splitlines()[0]
    return Result(int(m.group(1)), float(m.group(2)), int(m.group(1)) / float(m.group(2)), line)


def composed(duration: float, record: bool, tmp: Path, extra=(), env_extra=None) -> Result:
    group = Group(tmp)
    args = [f"run.duration:={duration}", *extra]
    if record:
        args.append(f"output:={tmp / 'bag_rig'}")
    try:
        sim = group.start("rig", module("maryland_sim.nodes.rig") + ros_args(*args),
                          ros_env(**(env_extra or {})))
        return wait_done(group, sim, "rig", bound=120.0 + 20.0 * duration)
    finally:
        group.stop()


def separate(duration: float, record: bool, tmp: Path, env_extra=None, common=()) -> Result:
    """sim, trajectory, three controllers (and the recorder), each its own process; with the
    recorder, every lockstep publisher waits for it and the sim syncs every SYNC_EVERY steps,
    as `rig` does. `common` parameters go to all but the recorder."""
    group = Group(tmp)
    env = ros_env(**(env_extra or {}))
    wait = (["wait_for_subscribers:=2"] if record else []) + list(common)
    try:
        if record:
            group.start("recorder", module("maryland_sim.nodes.recorder_node")
                        + ros_args(f"output:={tmp / 'bag_separate'}", files=False), env)
        for i in (1, 2, 3):
            group.start(f"limb{i}", module("maryland_sim.nodes.controller_node")
                        + ros_args(f"limb:={i}", *wait) + ["-r", f"__node:=limb{i}_controller"],
                        env)
        group.start("trajectory", module("maryland_sim.nodes.trajectory_node")
                    + ros_args(f"run.duration:={duration}", *wait), env)
        sim = group.start("sim", module("maryland_sim.nodes.sim_node") + ros_args(
            f"run.duration:={duration}", *wait,
            *([f"sync_every:={SYNC_EVERY}"] if record else [])), env)
        return wait_done(group, sim, "sim", bound=120.0 + 20.0 * duration)
    finally:
        group.stop()




def separate_free(duration: float, period_ms: float, tmp: Path) -> Result:
    """Free-running as separate processes at T = period_ms: sim, trajectory, 3 controllers.
    The RK4 sub-step stays 0.5 ms (the motors' electrical time constant is about 1 ms)."""
    return separate(duration, False, tmp,
                    common=(f"run.period:={period_ms / 1e3}", "lockstep:=false",
                            f"run.substeps:={max(2, round(2 * period_ms))}"))


def free_counts(res: Result) -> dict:
    """The simulator's free-running counts, from its final log line."""
    m = FRESH.search(res.line)
    if m is None:
        raise RuntimeError(f"no free-running counts in: {res.line}")
    ints = lambda g: [int(v) for v in g.split(",")]  # noqa: E731
    return dict(fresh_pct=float(m.group(1)), all_fresh_pct=float(m.group(2)),
                fresh=ints(m.group(3)), late=ints(m.group(4)), missing=ints(m.group(5)),
                held=ints(m.group(6)), fallback=ints(m.group(7)), overruns=int(m.group(8)))


def free_running(duration: float, tmp: Path, variant: str) -> tuple[Result, dict]:
    extra = [f"run.duration:={duration}", "lockstep:=false"]
    if variant == "loop":
        argv = [sys.executable, str(Path(__file__).resolve()), "--child-loop"] + ros_args(*extra)
    else:
        argv = module("maryland_sim.nodes.rig") + ros_args(*extra)
        if variant == "fifo":
            argv = ["chrt", "-f", "20"] + argv
    env = ros_env(MARYLAND_EXECUTOR="single" if variant == "single" else "events")
    group = Group(tmp)
    try:
        proc = group.start("rig", argv, env)
        res = wait_done(group, proc, "rig", bound=120.0 + 20.0 * duration)
    finally:
        group.stop()
    return res, free_counts(res)


def start_busy(n: int) -> list[subprocess.Popen]:
    """n processes that keep a core busy (a pure-Python spin), stopped by the caller."""
    return [subprocess.Popen([sys.executable, "-c", "while True: pass"],
                             stdin=subprocess.DEVNULL, start_new_session=True) for _ in range(n)]


def child_loop(argv: list[str]) -> int:
    """The rig's nodes composed as `rig` composes them, free-running with the tick driven from
    the spin loop: spin_once until the next deadline (t0 + n T), then tick; a tick more than a
    period late moves the deadlines on (as an rcl timer does) and counts as an overrun."""
    import rclpy

    from maryland_sim.nodes.rig import build_nodes
    from maryland_sim.ros.spinning import make_executor

    with rclpy.init(args=argv):
        nodes = build_nodes(record=False)
        sim = nodes[0]
        if sim.options.lockstep:
            raise SystemExit("--child-loop is for lockstep:=false")
        sim.timer.cancel()
        executor = make_executor()
        for node in nodes:
            executor.add_node(node)
        period = sim.run.period
        deadline = time.monotonic() + period
        while rclpy.ok() and not sim.finished:
            now = time.monotonic()
            if now < deadline:
                executor.spin_once(timeout_sec=deadline - now)
                continue
            sim._on_timer()
            deadline += period
            if deadline < now:
                deadline = now + period - (now - deadline) % period
        return sim.exit_code


def fifo_permitted() -> bool:
    try:
        return subprocess.run(["chrt", "-f", "20", "true"], capture_output=True,
                              timeout=10).returncode == 0
    except (OSError, subprocess.TimeoutExpired):
        return False


def load() -> str:
    try:
        return " ".join(Path("/proc/loadavg").read_text().split()[:3])
    except OSError:
        return "?"


def free_variant(args, tmp: Path, variant: str, label: str, period: float) -> float:
    """Run one free-running variant `--free-repeat` times at T = period [ms]; print each run
    and the median fresh share [%] against the target, and return that median."""
    fresh = []
    for i in range(args.free_repeat):
        out = tmp / f"free_{variant}_{period:g}_{i}"
        out.mkdir()
        if variant == "separate":
            res = separate_free(args.free_duration, period, out)
            c = free_counts(res)
        else:
            res, c = free_running(args.free_duration, out, variant)
        fresh.append(c["fresh_pct"])
        print(f"  free-running {1e3 / period:g} Hz, {label}: fresh {c['fresh_pct']:.2f} % of "
              f"limb-steps, all three {c['all_fresh_pct']:.2f} % of steps; late "
              f"{c['late']}, missing {c['missing']}, fallback {c['fallback']}; "
              f"{res.rate:.0f} steps/s wall, {c['overruns']} overruns; load {load()}")
    fresh.sort()
    med = fresh[len(fresh) // 2]
    print(f"  => {label} at {1e3 / period:g} Hz: median fresh {med:.2f} % (min {fresh[0]:.2f}, "
          f"max {fresh[-1]:.2f}) against the 99 % target: "
          f"{'met' if med >= 100 * FRESH_TARGET else 'NOT met'}")
    return med


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=5.0, help="sim seconds per lockstep run")
    ap.add_argument("--free-duration", type=float, default=5.0,
                    help="sim seconds of the free-running runs")
    ap.add_argument("--repeat", type=int, default=1, help="runs per configuration (best kept)")
    ap.add_argument("--free-repeat", type=int, default=3, help="free-running runs per variant")
    ap.add_argument("--only", choices=("lockstep", "free"), default=None)
    ap.add_argument("--busy", type=int, default=0,
                    help="processes spinning on the CPU beside the free-running runs")
    ap.add_argument("--periods", default="1,2,5,10",
                    help="free-running periods [ms] of the `separate` variant, comma-separated")
    ap.add_argument("--variants", default="events,fifo",
                    help="free-running variants, comma-separated, from: "
                         + ", ".join(f"{k} ({v})" for k, v in FREE_VARIANTS.items()))
    argv = sys.argv[1:] if argv is None else argv
    if argv and argv[0] == "--child-loop":
        return child_loop(argv[1:])
    args = ap.parse_args(argv)
    print(f"bench_graph: T = 1 ms, LLFC on all limbs, full plant (RK4, 2 sub-steps); "
          f"{os.cpu_count()} CPUs, load average {load()} at start")
    with tempfile.TemporaryDirectory(prefix="bench_graph_") as d:
        tmp = Path(d)
        rates: dict[str, Result] = {}
        missed: list[str] = []
        if args.only in (None, "lockstep"):
            runs = [("composed rig", lambda d: composed(args.duration, False, d)),
                    ("composed rig + recorder", lambda d: composed(args.duration, True, d)),
                    ("separate processes", lambda d: separate(args.duration, False, d)),
                    ("separate processes + recorder", lambda d: separate(args.duration, True, d))]
            for n, (name, fn) in enumerate(runs):
                best = None
                for i in range(args.repeat):
                    d = tmp / f"lockstep_{n}_{i}"
                    d.mkdir()
                    r = fn(d)
                    best = r if best is None or r.rate > best.rate else best
                rates[name] = best
                print(f"  lockstep {name:37s} {best.rate:7.0f} steps/s  ({best.steps} steps in "
                      f"{best.wall:.2f} s wall)  = {best.rate / REAL_TIME:.2f} x real time")
            for rec in ("", " + recorder"):
                c, s = rates[f"composed rig{rec}"], rates[f"separate processes{rec}"]
                print(f"  ratio composed / separate{rec:11s}       {c.rate / s.rate:5.2f}")
            c = rates["composed rig"]
            print(f"  composed rig against the real-time target (1,000 steps/s): "
                  f"{c.rate / REAL_TIME:.2f} x ({'met' if c.rate >= REAL_TIME else 'NOT met'})")
            if c.rate < REAL_TIME:
                missed.append(f"lockstep composed rig {c.rate:.0f} steps/s < {REAL_TIME:.0f}")
        if args.only in (None, "free"):
            variants = [(v, FREE_VARIANTS[v]) for v in args.variants.split(",")]
            if "fifo" in args.variants and not fifo_permitted():
                variants = [(v, label) for v, label in variants if v != "fifo"]
                print("  (SCHED_FIFO not permitted here: that variant is left out)")
            busy = start_busy(args.busy)
            if busy:
                print(f"  ({len(busy)} busy process(es) spinning beside the free-running runs)")
            try:
                for variant, label in variants:
                    periods = ([float(p) for p in args.periods.split(",")]
                               if variant == "separate" else [1.0])
                    held = []
                    for period in sorted(periods):
                        med = free_variant(args, tmp, variant, label, period)
                        if med >= 100 * FRESH_TARGET:
                            held.append(period)
                    if variant == "separate":
                        best = min(held) if held else None
                        print("  => separate processes hold >= 99 % fresh up to "
                              + (f"{1e3 / best:g} Hz (T = {best:g} ms)" if best else
                                 f"none of T = {args.periods} ms"))
                        if best is None:
                            missed.append("free-running separate processes: no period held "
                                          "99 % fresh")
                    elif not held:
                        missed.append(f"free-running {label}: median fresh below "
                                      f"{100 * FRESH_TARGET:g} %")
            finally:
                for p in busy:
                    p.kill()
                    p.wait()
    print(f"load average {load()} at the end")
    for m in missed:
        print(f"bench_graph: target missed: {m}", file=sys.stderr)
    return 1 if missed else 0


if __name__ == "__main__":
    sys.exit(main())
