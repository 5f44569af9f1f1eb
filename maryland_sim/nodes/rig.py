"""rig: the whole graph composed in one process on one executor, for speed.

Runs sim, trajectory, the three limb controllers and (with a non-empty `output` parameter, or
`record:=true`) the recorder as separate rclpy nodes in one process. They still talk over DDS
topics exactly as separate processes do; only the process boundary is gone, and with it the
per-node /clock subscriptions: one subscription sets every composed node's sim time
(`ros.spinning.share_clock_subscription`). Parameters given with `--ros-args -p` /
`--params-file` reach every node that declares them (`controller_type` sets all three
controllers; `limbN_controller:controller_type:=pid` one of them).
"""

from __future__ import annotations

import sys

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.signals import SignalHandlerOptions

from maryland_sim.base.config import ConfigError
from maryland_sim.model.kinematics import WorkspaceError
from maryland_sim.ros.spinning import StopSignal, make_executor, share_clock_subscription, spin_until


def build_nodes(record: bool, context=None):
    """Create the rig's nodes (sim first) in `context` (default: the global one)."""
    from maryland_control.controller_node import ControllerNode
    from maryland_sim.nodes.sim_node import SimNode
    from maryland_sim.nodes.trajectory_node import TrajectoryNode

    from rclpy.parameter import Parameter

    # with a recorder, every lockstep publisher waits for its subscription too
    wait = [Parameter("wait_for_subscribers", value=2)] if record else []
    sync = [Parameter("sync_every", value=SYNC_EVERY)] if record else []
    nodes = ([SimNode(context=context, parameter_overrides=wait + sync),
              TrajectoryNode(context=context, parameter_overrides=wait)]
             + [ControllerNode(limb, context=context, parameter_overrides=wait)
                for limb in (1, 2, 3)])
    if record:
        from maryland_sim.nodes.recorder_node import RecorderNode
        nodes.append(RecorderNode(context=context))
    share_clock_subscription(nodes)
    return nodes


#: With a recorder, the simulator lets it catch up every this many steps (its QoS depth is 1000).
SYNC_EVERY = 250


def wants_recording(argv) -> bool:
    """Record when the ROS arguments set the recorder's `output` or `record:=true`."""
    return any(a.startswith(("output:=", "recorder:output:=")) or a in ("record:=true",
                                                                        "record:=True")
               for a in argv)


def main(args=None) -> int:
    """`ros2 run maryland_sim rig --ros-args --params-file ... -p output:=run.mcap`."""
    argv = sys.argv if args is None else args
    code = 0
    nodes = []
    try:
        with rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO):
            stop = StopSignal().install()
            try:
                nodes = build_nodes(wants_recording(argv))
            except (ConfigError, WorkspaceError) as exc:
                print(f"rig: bad configuration: {exc}", file=sys.stderr)
                return 2
            sim = nodes[0]
            executor = make_executor()
            for node in nodes:
                executor.add_node(node)
            try:
                spin_until(executor, stop, sim.run_over)
                if stop:
                    sim.interrupt()
                # let the last messages reach the recorder before its bag is closed
                recorder = next((n for n in nodes if hasattr(n, "drain")), None)
                if recorder is not None:
                    recorder.drain(executor)
            finally:
                for node in nodes:
                    close = getattr(node, "close", None)
                    if close is not None:
                        close()
            code = sim.exit_code
    except (KeyboardInterrupt, ExternalShutdownException):
        for node in nodes:
            close = getattr(node, "close", None)
            if close is not None:
                close()
    return code


if __name__ == "__main__":
    sys.exit(main())
