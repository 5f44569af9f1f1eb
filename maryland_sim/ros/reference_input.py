"""References from other ROS 2 systems: a `trajectory_msgs/JointTrajectory` on
`reference/joint_trajectory`, taken as ros2_control's joint_trajectory_controller takes one.

- `joint_names` are the three actuated joints (`topics.JOINT_NAMES`, in any order); each point
  gives their positions [rad], and velocities [rad/s] for all points or for none (cubic or
  straight segments, `model.joint_path`). Accelerations and efforts are not used.
- `header.stamp` is the sim time `time_from_start` counts from. A zero stamp means now, and so
  does a stamp the node has already answered steps beyond: the path then starts at the next
  step the node answers, so no step it answered changes (a repeated step gets the same answer).
- A path replaces the reference from its first step on. One that is malformed, leaves the
  workspace or comes near a singularity is refused with a warning naming the publisher, the
  time and the limb, and the reference stays as it was.
"""

from __future__ import annotations

from typing import Callable

import numpy as np
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from trajectory_msgs.msg import JointTrajectory

from maryland_sim.base import topics
from maryland_sim.model.joint_path import JointPath, JointPathRejected
from maryland_sim.ros.rclpy_compat import WithMessageInfo, publisher_gid

#: Reliable, volatile, keep-last 10: what a planner's publisher (or `ros2 topic pub`) offers
#: by default, as joint_trajectory_controller subscribes.
REFERENCE_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                           reliability=ReliabilityPolicy.RELIABLE,
                           durability=DurabilityPolicy.VOLATILE)


def joint_path_of(msg: JointTrajectory, earliest: float) -> JointPath:
    """The JointPath of a JointTrajectory message; `earliest` [s] is the sim time of the next
    step the node answers (a zero or earlier stamp starts there). Raises JointPathRejected."""
    names = list(msg.joint_names)
    if sorted(names) != sorted(topics.JOINT_NAMES):
        raise JointPathRejected(f"joint_names must be {', '.join(topics.JOINT_NAMES)} (in any "
                                f"order), got {names[:6]}")
    order = [names.index(name) for name in topics.JOINT_NAMES]
    points = list(msg.points)
    if not points:
        raise JointPathRejected("it has no points")
    if any(len(p.positions) != 3 for p in points):
        raise JointPathRejected("every point needs 3 positions")
    with_rates = [len(p.velocities) for p in points]
    if set(with_rates) not in ({0}, {3}):
        raise JointPathRejected("give 3 velocities on every point or on none")
    times = np.array([p.time_from_start.sec + 1e-9 * p.time_from_start.nanosec
                      for p in points])
    angles = np.array([[p.positions[j] for j in order] for p in points], dtype=float)
    rates = (np.array([[p.velocities[j] for j in order] for p in points], dtype=float)
             if with_rates[0] else None)
    stamp = msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec
    start = stamp if stamp >= earliest and stamp > 0.0 else earliest
    return JointPath(start, times, angles, rates)


class JointTrajectoryInput:
    """`node`'s subscription of reference/joint_trajectory: each message becomes a JointPath
    handed to `follow(path, publisher)`, which applies it or raises JointPathRejected /
    WorkspaceError (`model.joint_path`); a refusal is warned about, naming the publisher."""

    def __init__(self, node: Node, follow: Callable[[JointPath, str], None],
                 earliest: Callable[[], float], publisher_name: Callable[[str, bytes], str]):
        self.node = node
        self.follow = follow
        self.earliest = earliest
        self.publisher_name = publisher_name
        self.topic = node.resolve_topic_name(topics.REFERENCE_JOINT_TRAJECTORY)
        self.taken = 0
        self.refused = 0
        self.subscription = node.create_subscription(
            JointTrajectory, topics.REFERENCE_JOINT_TRAJECTORY, WithMessageInfo(self._on_message),
            REFERENCE_QOS)

    def _on_message(self, msg: JointTrajectory, info=None) -> None:
        who = self.publisher_name(self.topic, publisher_gid(info))
        try:
            self.follow(joint_path_of(msg, self.earliest()), who)
        except ValueError as exc:           # JointPathRejected, WorkspaceError
            self.refused += 1
            self.node.get_logger().warning(f"{self.topic} from {who}: refused, the reference "
                                           f"is unchanged: {exc}")
            return
        self.taken += 1
