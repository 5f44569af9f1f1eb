"""References from other ROS 2 systems: a `trajectory_msgs/JointTrajectory` on
`reference/joint_trajectory`, taken as ros2_control's joint_trajectory_controller takes one,
a platform target (`geometry_msgs/PointStamped`, frame `base`) on
`reference/platform_target`, reached in a straight line over the node's `target_duration`, and
a platform path (`trajectory_msgs/MultiDOFJointTrajectory` of one joint, `platform`, frame
`base`: each point's first transform's translation is the platform centre [m], reached at its
`time_from_start`; rotations and rates are not used, the platform only translates).

- `joint_names` are the three actuated joints (`topics.JOINT_NAMES`, in any order); each point
  gives their positions [rad], and velocities [rad/s] for all points or for none (cubic or
  straight segments, `model.joint_path`). Accelerations and efforts are not used.
- `header.stamp` is the sim time `time_from_start` counts from. A zero stamp means now, and so
  does a stamp the node has already answered steps beyond: the path then starts at the next
  step the node answers, so no step it answered changes (a repeated step gets the same answer).
- A target's `header.stamp` is when the move starts, by the same rule.
- A path or target replaces the reference from its first step on. One that is malformed,
  leaves the workspace or comes near a singularity is refused with a warning naming the
  publisher, the time, the point and the limb, and the reference stays as it was.
"""

from __future__ import annotations

from functools import partial
from typing import Callable

import numpy as np
from geometry_msgs.msg import PointStamped
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from trajectory_msgs.msg import JointTrajectory, MultiDOFJointTrajectory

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
    times = np.array([topics.seconds_of(p.time_from_start.sec, p.time_from_start.nanosec)
                      for p in points])
    angles = np.array([[p.positions[j] for j in order] for p in points], dtype=float)
    rates = (np.array([[p.velocities[j] for j in order] for p in points], dtype=float)
             if with_rates[0] else None)
    return JointPath(start_time(msg.header.stamp, earliest), times, angles, rates)


def start_time(stamp, earliest: float) -> float:
    """The sim time [s] a reference stamped `stamp` starts at: the stamp, or `earliest` (the
    next step the node answers) for a zero stamp or one before it."""
    t = topics.seconds_of(stamp.sec, stamp.nanosec)
    return t if t >= earliest and t > 0.0 else earliest


def target_of(msg: PointStamped) -> np.ndarray:
    """The platform target [m] of a PointStamped in the rig's base frame (JointPathRejected for
    another frame: the rig has no transforms to take it from)."""
    if msg.header.frame_id not in ("", topics.BASE_FRAME):
        raise JointPathRejected(f"frame_id {msg.header.frame_id!r}: give the target in "
                                f"{topics.BASE_FRAME!r}")
    return np.array([msg.point.x, msg.point.y, msg.point.z])


#: The name of the platform centre's joint in a MultiDOFJointTrajectory.
PLATFORM_JOINT = "platform"


def platform_path_of(msg: MultiDOFJointTrajectory) -> tuple[np.ndarray, np.ndarray]:
    """(points (n, 3) [m], times (n,) [s from the stamp]) of a MultiDOFJointTrajectory of the
    platform joint in the base frame (JointPathRejected otherwise)."""
    if list(msg.joint_names) != [PLATFORM_JOINT]:
        raise JointPathRejected(f"joint_names must be [{PLATFORM_JOINT!r}] (the platform "
                                f"centre), got {list(msg.joint_names)[:6]}")
    if msg.header.frame_id not in ("", topics.BASE_FRAME):
        raise JointPathRejected(f"frame_id {msg.header.frame_id!r}: give the path in "
                                f"{topics.BASE_FRAME!r}")
    if not msg.points or any(len(p.transforms) != 1 for p in msg.points):
        raise JointPathRejected("give one transform (the platform's) on every point, and at "
                                "least one point")
    points = np.array([[p.transforms[0].translation.x, p.transforms[0].translation.y,
                        p.transforms[0].translation.z] for p in msg.points])
    times = np.array([topics.seconds_of(p.time_from_start.sec, p.time_from_start.nanosec)
                      for p in msg.points])
    return points, times


class ExternalReferences:
    """`node`'s subscriptions of reference/joint_trajectory and reference/platform_target.
    A JointPath goes to `follow(path, publisher)`, a target or a platform path to
    `move_along(points, times, start, publisher)` [m, s] (a target is one point reached in
    `target_duration()` s); each applies it or raises JointPathRejected / WorkspaceError
    (`model.joint_path`), and a refusal is warned about, naming the publisher. `earliest()` is
    the sim time [s] of the next step the node answers."""

    def __init__(self, node: Node, follow: Callable[[JointPath, str], None],
                 move_along: Callable[[np.ndarray, np.ndarray, float, str], None],
                 target_duration: Callable[[], float], earliest: Callable[[], float],
                 publisher_name: Callable[[str, bytes], str]):
        self.node = node
        self.earliest = earliest
        self.publisher_name = publisher_name
        self.taken = 0
        self.refused = 0
        self.subscriptions = [node.create_subscription(
            msg_type, topic, WithMessageInfo(partial(self._on_message, apply,
                                                     node.resolve_topic_name(topic))),
            REFERENCE_QOS)
            for msg_type, topic, apply in (
                (JointTrajectory, topics.REFERENCE_JOINT_TRAJECTORY,
                 lambda msg, who: follow(joint_path_of(msg, self.earliest()), who)),
                (PointStamped, topics.REFERENCE_PLATFORM_TARGET,
                 lambda msg, who: move_along(target_of(msg)[None, :],
                                             np.array([target_duration()]),
                                             start_time(msg.header.stamp, self.earliest()), who)),
                (MultiDOFJointTrajectory, topics.REFERENCE_PLATFORM_PATH,
                 lambda msg, who: move_along(*platform_path_of(msg),
                                             start_time(msg.header.stamp, self.earliest()), who)))]

    def _on_message(self, apply, topic: str, msg, info=None) -> None:
        who = self.publisher_name(topic, publisher_gid(info))
        try:
            apply(msg, who)
        except ValueError as exc:           # JointPathRejected, WorkspaceError
            self.refused += 1
            self.node.get_logger().warning(f"{topic} from {who}: refused, the reference is "
                                           f"unchanged: {exc}")
            return
        self.taken += 1
