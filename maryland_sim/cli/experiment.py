"""`maryland experiment`: run one experiment on a serving rig (`rig --ros-args -p serve:=true`)
through its maryland_msgs/action/RunExperiment action, and print how it went.

    maryland experiment --controller pid --duration 2.0
    maryland experiment --controller pid fopid llfc --gains "{pid: {kp: 0.2}}" \\
        --reference "{kind: hold, offset: [0.01, 0.0, 0.0]}" --record --output bags/run1

The goal is checked here first by the rig's schema (`base.experiment`: the same one-line
message, naming the key, that the rig rejects it with; exit 2), then sent. It prints the
feedback at most once a wall second, then the result: how the run ended, the SSE per limb and
the bag's folder. Exit 0 when the run completed, 1 when it did not (unstable, failed,
interrupted) or the rig rejected the goal (its log says why), 3 when no rig serves the action.
Ctrl-C cancels the goal (the run ends `interrupted` at its step) and waits for its result.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

from maryland_sim.base.experiment import ExperimentGoal, run_overrides

EXIT_NOT_COMPLETED = 1
EXIT_UNREACHABLE = 3
#: Wall seconds between two printed feedback lines.
FEEDBACK_PRINT_SEC = 1.0
#: Wall seconds a cancel (Ctrl-C) waits for the goal's result.
CANCEL_WAIT_SEC = 30.0


def goal_of(args) -> ExperimentGoal:
    return ExperimentGoal(duration=args.duration, controllers=tuple(args.controller),
                          gains=tuple(args.gains), reference=args.reference,
                          disturbance=args.disturbance, profile=args.profile,
                          record=args.record or bool(args.output), output=args.output)


def result_lines(result) -> list[str]:
    """The printed result: how the run ended, the SSE per limb, the bag."""
    lines = [f"run {result.state} at step {result.step}"
             + (f" (limb {result.limb})" if result.limb else "") + f": {result.reason}",
             f"{'limb':<6}{'SSE [rad^2]':>14}"]
    lines += [f"{limb:<6}{sse:>14.6e}" for limb, sse in zip((1, 2, 3), result.sse)]
    if result.bag:
        lines.append(f"bag: {result.bag}")
    return lines


def run(args) -> int:
    goal = goal_of(args)
    run_overrides(goal)                       # a bad goal: one line naming the key, exit 2
    import rclpy
    from rclpy.action import ActionClient
    from rclpy.executors import SingleThreadedExecutor

    from maryland_msgs.action import RunExperiment
    from maryland_sim.ros.parameters import ros_init

    domain = os.environ.get("ROS_DOMAIN_ID", "0")
    with ros_init([]):
        node = rclpy.create_node("maryland_experiment_client", start_parameter_services=False)
        executor = SingleThreadedExecutor(context=node.context)
        executor.add_node(node)
        client: ActionClient = ActionClient(node, RunExperiment, args.action)
        if not client.wait_for_server(timeout_sec=args.timeout):
            print(f"maryland experiment: no rig serves {args.action} on ROS_DOMAIN_ID {domain} "
                  f"(start one: rig --ros-args -p serve:=true)", file=sys.stderr)
            return EXIT_UNREACHABLE
        printed = [0.0]

        def on_feedback(message) -> None:
            fb, now = message.feedback, time.monotonic()
            if now - printed[0] >= FEEDBACK_PRINT_SEC:
                printed[0] = now
                print(f"  step {fb.step}, t = {fb.sim_time:.3f} s, SSE per limb [rad^2]: "
                      + " ".join(f"{v:.4e}" for v in fb.sse), flush=True)

        msg = RunExperiment.Goal(duration=goal.duration, controllers=list(goal.controllers),
                                 gains=list(goal.gains), reference=goal.reference,
                                 disturbance=goal.disturbance, profile=goal.profile,
                                 record=goal.record, output=goal.output)
        sent = client.send_goal_async(msg, feedback_callback=on_feedback)
        executor.spin_until_future_complete(sent, timeout_sec=args.timeout)
        if not sent.done():
            print(f"maryland experiment: {args.action} did not answer the goal within "
                  f"{args.timeout:g} s", file=sys.stderr)
            return EXIT_UNREACHABLE
        handle = sent.result()
        if handle is None or not handle.accepted:
            print("maryland experiment: the rig rejected the goal (a run goes on, or a value "
                  "the rig's own parameters make invalid: its log says which)", file=sys.stderr)
            return EXIT_NOT_COMPLETED
        print(f"goal accepted by {args.action} (ROS_DOMAIN_ID {domain})", flush=True)
        result = handle.get_result_async()
        try:
            while not result.done():
                executor.spin_once(timeout_sec=0.1)
        except KeyboardInterrupt:
            print("maryland experiment: Ctrl-C: canceling the goal", file=sys.stderr, flush=True)
            handle.cancel_goal_async()
            executor.spin_until_future_complete(result, timeout_sec=CANCEL_WAIT_SEC)
            if not result.done():
                return EXIT_NOT_COMPLETED
        done = result.result()
        if done is None:
            return EXIT_NOT_COMPLETED
        answer = done.result
        print("\n".join(result_lines(answer)))
        return 0 if answer.state == "completed" else EXIT_NOT_COMPLETED


def register(subparsers) -> None:
    """Add `maryland experiment` to the CLI."""
    p = subparsers.add_parser(
        "experiment", help="run one experiment on a serving rig (rig -p serve:=true) through "
                           "its RunExperiment action",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--controller", nargs="+", default=[], metavar="NAME",
                   help="the controller of every limb, or of limb 1, 2, 3 (pid, fopid, "
                        "fofp_fopid, llfc; default: the rig's controller_type)")
    p.add_argument("--gains", nargs="+", default=[], metavar="YAML",
                   help="gains as YAML mappings of the controllers' sections, for every limb or "
                        "limb 1, 2, 3, e.g. \"{pid: {kp: 0.2}}\" (default: the rig's)")
    p.add_argument("--duration", type=float, default=0.0,
                   help="the run's length [s] (default 0: the rig's run.duration)")
    p.add_argument("--reference", default="", metavar="YAML",
                   help="run.reference's keys as a YAML mapping, e.g. \"{kind: hold, offset: "
                        "[0.01, 0.0, 0.0]}\" (default: the rig's)")
    p.add_argument("--disturbance", default="", metavar="YAML",
                   help="run.disturbance's keys as a YAML mapping, e.g. \"{amplitude: 0.5, "
                        "limb: 2}\" (default: the rig's)")
    p.add_argument("--profile", default="", help="ideal, lab or a parameter file's path, laid "
                                                 "over the rig's values (default: none)")
    p.add_argument("--record", action="store_true", help="record the run into a bag")
    p.add_argument("--output", default="",
                   help="the bag's folder, new, written by the rig (relative: to the rig's "
                        "working directory; implies --record; default: "
                        "results/bags/rig_<date>_<time>)")
    p.add_argument("--action", default="/run_experiment",
                   help="the action's name (default /run_experiment; /rig1/run_experiment for "
                        "a rig in namespace /rig1)")
    p.add_argument("--timeout", type=float, default=30.0,
                   help="seconds to wait for the rig to answer (default 30)")
    p.set_defaults(func=run)
