"""Wall time of an experiment: a fresh `rig` process per run against a goal to one serving rig.

    python bench/bench_serving.py [--runs 3] [--duration 1.0]

The baseline starts `rig --ros-args <config> -p run.duration:=D -p controller_type:=pid` once per
run and times it from start to exit (what a script of N experiments did before RunExperiment).
Then one `rig -p serve:=true` is started and a client in this process sends the same run as
RunExperiment goals, one after another, each timed from sending the goal to its result (the
first includes the action's discovery). It prints both series and the ratio of their medians,
the serving rig's second goal on; it exits 1 when a goal is not faster than a fresh process.
Every process gets a ROS_DOMAIN_ID of its own (test/dds_domains.py); the figures depend on what
else the machine runs: the load average is printed with them.
"""

from __future__ import annotations

import argparse
import os
import signal
import statistics
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO / "test"))
from dds_domains import lease_domain, pool_from_env  # noqa: E402

PARAMS = [a for f in ("rig.yaml", "run.yaml", "controllers.yaml")
          for a in ("--params-file", str(REPO / "config" / f))]


def fresh_runs(runs: int, duration: float) -> list[float]:
    out = []
    for _ in range(runs):
        t0 = time.monotonic()
        subprocess.run(["rig", "--ros-args", *PARAMS, "-p", f"run.duration:={duration}",
                        "-p", "controller_type:=pid"], check=True, capture_output=True,
                       timeout=600)
        out.append(time.monotonic() - t0)
    return out


def served_runs(runs: int, duration: float) -> list[float]:
    import rclpy
    from rclpy.action import ActionClient

    from maryland_msgs.action import RunExperiment

    rig = subprocess.Popen(["rig", "--ros-args", *PARAMS, "-p", "serve:=true"],
                           stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    out = []
    try:
        with rclpy.init(args=[]):
            node = rclpy.create_node("bench_serving_client")
            client = ActionClient(node, RunExperiment, "/run_experiment")
            assert client.wait_for_server(timeout_sec=120), "no serving rig"
            for _ in range(runs):
                t0 = time.monotonic()
                sent = client.send_goal_async(RunExperiment.Goal(duration=duration,
                                                                 controllers=["pid"]))
                rclpy.spin_until_future_complete(node, sent, timeout_sec=120)
                result = sent.result().get_result_async()
                rclpy.spin_until_future_complete(node, result, timeout_sec=600)
                assert result.result().result.state == "completed", result.result()
                out.append(time.monotonic() - t0)
    finally:
        rig.send_signal(signal.SIGINT)
        rig.wait(timeout=60)
    return out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--duration", type=float, default=1.0)
    args = parser.parse_args()
    lease = lease_domain(pool_from_env(""))
    try:
        os.environ["ROS_DOMAIN_ID"] = str(lease.domain)
        fresh = fresh_runs(args.runs, args.duration)
        served = served_runs(args.runs + 1, args.duration)
    finally:
        lease.release()
    ratio = statistics.median(fresh) / statistics.median(served[1:])
    print(f"a {args.duration:g} s run, PID, load average {os.getloadavg()[0]:.1f}")
    print("fresh rig process per run [s]: " + " ".join(f"{t:.2f}" for t in fresh))
    print("goal to a serving rig [s]:     " + " ".join(f"{t:.2f}" for t in served)
          + " (the first with the action's discovery)")
    print(f"median fresh / median served (from the second goal): {ratio:.1f}x")
    return 0 if ratio > 1.0 else 1


if __name__ == "__main__":
    sys.exit(main())
