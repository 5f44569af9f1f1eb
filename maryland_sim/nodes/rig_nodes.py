"""The rig's nodes for one run, built in one process: what the composed `rig` spins for its run
and what the serving rig (`nodes/experiment_server.py`) builds for each goal and destroys after
it (`build_nodes`, `destroy_nodes`)."""

from __future__ import annotations

from typing import Callable, Sequence

from rclpy.executors import Executor
from rclpy.parameter import Parameter

from maryland_sim.base.node_config import RECORDING_DEFAULTS
from maryland_sim.ros.process import RigNode, build_node
from maryland_sim.ros.spinning import share_clock_subscription


def sim_defaults(record: bool, markers: bool = True) -> dict:
    """The simulator's defaults in a rig: it waits for every joint_states subscriber of the
    rig (the trajectory, the recorder, the marker node) so none misses the first step."""
    defaults = dict(RECORDING_DEFAULTS) if record else {}
    defaults["wait_for_subscribers"] = 1 + int(record) + int(markers)
    return defaults


def build_nodes(record: bool | None = None, context=None, limbs: Sequence[int] = (1, 2, 3),
                overrides: Callable[[str], Sequence[Parameter]] = lambda name: ()):
    """Create the rig's nodes (sim first) in `context` (default: the global one). `record`
    None: record when the recorder's `output` is set (`main` passes True when /rig's `record`
    is). `limbs`: the limbs whose controller is composed (the others wait for an outside one).
    `overrides(name)`: parameters the node `name` gets over the process's (a goal's). A node
    that raises (bad input) leaves none of the others behind: they are closed and destroyed."""
    from maryland_sim.nodes.controller_node import ControllerNode
    from maryland_sim.nodes.marker_node import MarkerNode
    from maryland_sim.nodes.recorder_node import RecorderNode
    from maryland_sim.nodes.sim_node import SimNode
    from maryland_sim.nodes.trajectory_node import TrajectoryNode

    made: list = []

    def make(node):
        made.append(node)
        return node

    try:
        recorder = None
        if record is not False:
            recorder = make(build_node(RecorderNode, context=context, start=False,
                                       parameter_overrides=list(overrides("recorder"))))
            if record is None and not recorder.options.output:
                made.remove(recorder)
                recorder.destroy_node()
                recorder = None
        defaults = RECORDING_DEFAULTS if recorder is not None else None
        nodes = [make(build_node(SimNode, context=context,
                                 defaults=sim_defaults(recorder is not None),
                                 parameter_overrides=overrides("sim"))),
                 make(build_node(TrajectoryNode, context=context, defaults=defaults,
                                 parameter_overrides=overrides("trajectory")))]
        nodes += [make(build_node(ControllerNode, limb, context=context, defaults=defaults,
                                  parameter_overrides=overrides(f"limb{limb}_controller")))
                  for limb in sorted(limbs)]
        if recorder is not None:
            recorder.start()
            nodes.append(recorder)
        nodes.append(make(build_node(MarkerNode, context=context,
                                     parameter_overrides=overrides("markers"))))
    except BaseException:
        destroy_nodes(made)
        raise
    share_clock_subscription(nodes)
    return nodes


def destroy_nodes(nodes: Sequence[RigNode], executor: Executor | None = None) -> None:
    """Take the rig's `nodes` off `executor` (when given), close them (a recorder's bag) and
    destroy them with every endpoint, the action servers too (rclpy's `destroy_node` leaves
    those: the trajectory node's follow_joint_trajectory)."""
    for node in nodes:
        if executor is not None:
            executor.remove_node(node)
    for node in nodes:
        node.close()
        follow = getattr(node, "follow_server", None)
        if follow is not None:
            follow.server.destroy()
        node.destroy_node()
