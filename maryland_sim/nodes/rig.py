"""rig: the whole graph composed in one process on one executor, for speed.

Runs sim, trajectory, the three limb controllers, (when it records) the recorder and the marker
node (`rig/markers`) as separate rclpy nodes in one process, beside a parameter node `/rig` holding
the process's own
parameters. They still talk over DDS topics exactly as separate processes do; only the process
boundary is gone, and with it the per-node /clock subscriptions: one subscription sets every
composed node's sim time (`ros.spinning.share_clock_subscription`). Parameters given with
`--ros-args -p` / `--params-file` reach every node that declares them (`controller_type` sets all
three controllers; `limb1_controller:controller_type:=pid` one of them). `-p limbs:=[2,3]`
composes the controllers of limbs 2 and 3 only: limb 1 is left to an outside controller (e.g.
`ros2 run maryland_sim outside_pid`), which the simulator waits for as for its own.

It records when `/rig`'s `record` parameter is true or the recorder's `output` is set (by -p, or
in a params file's `recorder:` section). A recording rig gives its nodes other defaults
(`node_config.RECORDING_DEFAULTS`: wait_for_subscribers 2, sync_every 250), and the simulator
waits for every joint_states subscriber (`sim_defaults`: 3 recording, 2 not); a value the user
gives still wins.

Namespaceable like any node: `rig --ros-args -r __ns:=/rig1` puts every topic under /rig1,
the clock too (/rig1/clock, see `base.topics`).

With `-p serve:=true` it runs no run of its own: it serves maryland_msgs/action/RunExperiment on
`run_experiment` until Ctrl-C, building the run's nodes for each goal in this process (the
compiled kernels stay warm) and one run at a time (`nodes/experiment_server.py`).
"""

from __future__ import annotations

import sys
from typing import Sequence

from rclpy.executors import Executor
from rclpy.node import Node

from maryland_sim.base.config import ConfigError, Rig, Run, build, flatten
from maryland_sim.base.node_config import (
    RECORDING_DEFAULTS,
    MarkerOptions,
    RecorderOptions,
    RigOptions,
    SimOptions,
    TrajectoryOptions,
)
from maryland_sim.base.topics import RIG_TOPIC_TYPES
from maryland_sim.model.kinematics import WorkspaceError
from maryland_sim.nodes.rig_nodes import build_nodes
from maryland_sim.ros.parameters import NODE_KWARGS, adopt_schema, read_table
from maryland_sim.ros.process import NodeUsage, RigNode, run_node
from maryland_sim.ros.spinning import Latch, StopSignal

#: With a recorder, the simulator lets it catch up every this many steps (its QoS depth is 1000).
SYNC_EVERY = RECORDING_DEFAULTS["sync_every"]


def rig_options(context=None) -> tuple[Node, RigOptions]:
    """The `/rig` parameter node and its checked options."""
    node = Node("rig", context=context, **NODE_KWARGS)
    table = flatten(RigOptions(), "")
    adopt_schema(node, table, read_only=table)
    return node, build(RigOptions, read_table(node, table), "")


class ComposedRig:
    """The rig's nodes and its `/rig` parameter node as one process (a `process.NodeProcess`):
    the run's end ends the spin; a signal interrupts the run; the recorder takes what is still
    queued before its bag is closed."""

    def __init__(self, rig_node: Node, options: RigOptions):
        self.rig_node = rig_node
        self.nodes: list[RigNode] = build_nodes(record=True if options.record else None,
                                                limbs=options.limbs)
        self.sim = self.nodes[0]

    def process_nodes(self) -> Sequence[Node]:
        return [*self.nodes, self.rig_node]

    def warn(self, text: str) -> None:
        self.rig_node.get_logger().warning(text)

    def end_latches(self) -> Sequence[Latch]:
        return self.sim.end_latches()

    def after_spin(self, executor: Executor, stop: StopSignal) -> int:
        if stop:
            self.sim.interrupt()
        # let the last messages reach the recorder before its bag is closed
        for node in self.nodes:
            if hasattr(node, "drain"):
                node.drain(executor)
        return self.sim.exit_code

    def close(self) -> None:
        for node in self.nodes:
            node.close()


def composed_rig():
    """The process `rig` runs: one run (`ComposedRig`) or, with /rig's `serve`, goal after
    goal (`experiment_server.ServingRig`)."""
    rig_node, options = rig_options()
    if options.serve:
        from maryland_sim.nodes.experiment_server import ServingRig
        return ServingRig(rig_node, options)
    return ComposedRig(rig_node, options)


def main(args=None) -> int:
    """`ros2 run maryland_sim rig --ros-args --params-file ... -p output:=run.mcap`."""
    return run_node("rig", composed_rig, args, bad_input=(ConfigError, WorkspaceError),
                    usage=NodeUsage(__doc__, rig_parameters, subscribes=list(RIG_TOPIC_TYPES),
                                    publishes=list(RIG_TOPIC_TYPES)))


def rig_parameters() -> dict:
    """{name: (default, metadata)} of every parameter the composed nodes and `/rig` declare."""
    from maryland_sim.nodes.controller_node import node_table

    return {**flatten(RigOptions(), ""), **flatten(Rig(), "rig"), **flatten(Run(), "run"),
            **flatten(SimOptions(), ""), **flatten(TrajectoryOptions(), ""), **node_table(),
            **flatten(RecorderOptions(), ""), **flatten(MarkerOptions(), "")}


if __name__ == "__main__":
    sys.exit(main())
