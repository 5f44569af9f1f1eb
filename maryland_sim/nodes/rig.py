"""rig: the whole graph composed in one process on one executor, for speed.

Runs sim, trajectory, the three limb controllers, (when it records) the recorder and the marker
node (`rig/markers`) as separate rclpy nodes in one process, beside a parameter node `/rig` holding the process's own
parameters. They still talk over DDS topics exactly as separate processes do; only the process
boundary is gone, and with it the per-node /clock subscriptions: one subscription sets every
composed node's sim time (`ros.spinning.share_clock_subscription`). Parameters given with
`--ros-args -p` / `--params-file` reach every node that declares them (`controller_type` sets all
three controllers; `limb1_controller:controller_type:=pid` one of them).

It records when `/rig`'s `record` parameter is true or the recorder's `output` is set (by -p, or
in a params file's `recorder:` section). A recording rig gives its nodes other defaults
(`node_config.RECORDING_DEFAULTS`: wait_for_subscribers 2, sync_every 250), and the simulator
waits for every joint_states subscriber (`sim_defaults`: 3 recording, 2 not); a value the user
gives still wins.

Namespaceable like any node: `rig --ros-args -r __ns:=/rig1` puts every topic under /rig1,
the clock too (/rig1/clock, see `base.topics`).
"""

from __future__ import annotations

import sys

from rclpy.executors import ExternalShutdownException
from rclpy.node import Node

from maryland_sim.base.config import ConfigError, build, flatten
from maryland_sim.base.node_config import RECORDING_DEFAULTS, RigOptions
from maryland_sim.model.kinematics import WorkspaceError
from maryland_sim.ros.parameters import (NODE_KWARGS, adopt_schema, check_params_files, read_table,
                                         ros_init, params_file_warnings)
from maryland_sim.ros.spinning import StopSignal, make_executor, share_clock_subscription, spin_until


#: With a recorder, the simulator lets it catch up every this many steps (its QoS depth is 1000).
SYNC_EVERY = RECORDING_DEFAULTS["sync_every"]


def rig_options(context=None) -> tuple[Node, RigOptions]:
    """The `/rig` parameter node and its checked options."""
    node = Node("rig", context=context, **NODE_KWARGS)
    table = flatten(RigOptions(), "")
    adopt_schema(node, table, read_only=table)
    return node, build(RigOptions, read_table(node, table), "")


def sim_defaults(record: bool, markers: bool = True) -> dict:
    """The simulator's defaults in a rig: it waits for every joint_states subscriber of the
    rig (the trajectory, the recorder, the marker node) so none misses the first step."""
    defaults = dict(RECORDING_DEFAULTS) if record else {}
    defaults["wait_for_subscribers"] = 1 + int(record) + int(markers)
    return defaults


def build_nodes(record: bool | None = None, context=None):
    """Create the rig's nodes (sim first) in `context` (default: the global one). `record`
    None: record when the recorder's `output` is set (`main` passes True when /rig's `record`
    is)."""
    from maryland_control.controller_node import ControllerNode
    from maryland_sim.nodes.marker_node import MarkerNode
    from maryland_sim.nodes.recorder_node import RecorderNode
    from maryland_sim.nodes.sim_node import SimNode
    from maryland_sim.nodes.trajectory_node import TrajectoryNode

    recorder = None
    if record is not False:
        recorder = RecorderNode(context=context, start=False)
        if record is None and not recorder.options.output:
            recorder.destroy_node()
            recorder = None
    defaults = RECORDING_DEFAULTS if recorder is not None else None
    nodes = ([SimNode(context=context, defaults=sim_defaults(recorder is not None)),
              TrajectoryNode(context=context, defaults=defaults)]
             + [ControllerNode(limb, context=context, defaults=defaults) for limb in (1, 2, 3)])
    if recorder is not None:
        recorder.start()
        nodes.append(recorder)
    nodes.append(MarkerNode(context=context))
    share_clock_subscription(nodes)
    return nodes


def main(args=None) -> int:
    """`ros2 run maryland_sim rig --ros-args --params-file ... -p output:=run.mcap`."""
    argv = sys.argv if args is None else args
    code = 0
    nodes = []
    try:
        files = check_params_files(argv)
        with ros_init(argv):
            stop = StopSignal().install()
            rig_node, options = rig_options()
            nodes = build_nodes(record=True if options.record else None)
            for warning in params_file_warnings(files, nodes + [rig_node]):
                rig_node.get_logger().warning(warning)
            sim = nodes[0]
            executor = make_executor()
            for node in nodes + [rig_node]:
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
    except (ConfigError, WorkspaceError) as exc:
        for node in nodes:
            close = getattr(node, "close", None)
            if close is not None:
                close()
        print(f"rig: bad configuration: {exc}", file=sys.stderr)
        return 2
    except (KeyboardInterrupt, ExternalShutdownException):
        for node in nodes:
            close = getattr(node, "close", None)
            if close is not None:
                close()
    return code


if __name__ == "__main__":
    sys.exit(main())
