"""marker_node: a picture of the rig for RViz and Foxglove, as visualization_msgs/MarkerArray.

From /joint_states (and, when it is published, the platform reference) it draws, in the frame
`<frame_prefix>base` (the rig's base frame: z up, origin at the base centre, metres): the base
triangle, the three input links, the parallelogram rods, the joints, the platform and its
centre, and the reference position of the centre. It publishes `rig/markers` once every
`publish_period` seconds of sim time (default 1/30 s), stamped in sim time, so a live graph in
RViz (fixed frame `base`) or a recorded mcap in Foxglove (display frame `base`) shows the
manipulator moving. With the same period and stamps it publishes /tf, the frames of the rig's
links from the same joint state (`model.rig_frames`), as robot_state_publisher does from joint
states; at start it latches /tf_static (`parent_frame` -> base, at `base_translation`) and
`robot_description`, the URDF of the links TF places. Every frame it publishes carries
`frame_prefix` (default: the node's namespace, `rig1/` in /rig1), so rigs sharing a domain keep
their frames apart. While nothing subscribes to `rig/markers` or /tf it draws nothing. In a
process of its own it exits 0 when the run it saw start ends (the simulator's final /run/status
after its `running`; `exit_when_done` false keeps it up). With
`wait_for_viewers` N > 0 (1 with a recorder) it holds its /joint_states subscription only while
N subscriptions of `rig/markers` have matched its publisher and a /joint_states publisher is
known: a lockstep
simulator that counts that subscription starts the run only once the recorder's has matched
(DDS discovers each pair of processes on its own, so the simulator seeing the recorder says
nothing of this node seeing it), the subscription has matched the simulator as it was created,
and the bag gets the pictures from the run's first period.
"""

from __future__ import annotations

import sys
from typing import Sequence

import numpy as np
from builtin_interfaces.msg import Duration as DurationMsg
from builtin_interfaces.msg import Time
from geometry_msgs.msg import Point, PointStamped, TransformStamped
from rclpy.subscription import Subscription
from sensor_msgs.msg import JointState
from std_msgs.msg import ColorRGBA, String
from tf2_msgs.msg import TFMessage
from visualization_msgs.msg import Marker, MarkerArray

from maryland_sim.base import topics
from maryland_sim.base.config import ConfigError, Rig, build_section, flatten
from maryland_sim.base.node_config import MarkerOptions
from maryland_sim.model.kinematics import (
    WorkspaceError,
    forward_kinematics,
    inverse_kinematics,
    rig_points,
)
from maryland_sim.model.rig_frames import (
    BASE,
    PART_COLOURS,
    FramePose,
    check_frame_id,
    namespace_prefix,
    rig_frame_poses,
    robot_description,
)
from maryland_sim.ros.cdr import DropCounter, MessageCodec
from maryland_sim.ros.parameters import adopt_schema, read_table
from maryland_sim.ros.process import NodeUsage, RigNode, run_node
from maryland_sim.ros.qos import (
    LATCHED_QOS,
    MARKER_QOS,
    TF_QOS,
    VIEWER_STATE_QOS,
    lean_subscription_events,
)
from maryland_sim.ros.raw_input import PublisherNames, RawInput
from maryland_sim.ros.rclpy_compat import WithMessageInfo
from maryland_sim.ros.run_end import RunEnd
from maryland_sim.ros.spinning import Latch, create_steady_timer

#: Wall seconds between two looks at the matched viewers (with `wait_for_viewers`).
VIEWER_CHECK_PERIOD = 0.05

def _colour(part: str) -> ColorRGBA:
    r, g, b, a = PART_COLOURS[part]
    return ColorRGBA(r=r, g=g, b=b, a=a)


def _points(rows) -> list[Point]:
    return [Point(x=float(x), y=float(y), z=float(z)) for x, y, z in rows]


def transform(parent: str, child: str, translation, rotation, stamp) -> TransformStamped:
    """The TransformStamped of frame `child` in `parent`: translation [m], quaternion (x, y, z,
    w)."""
    t = TransformStamped(child_frame_id=child)
    t.header.stamp, t.header.frame_id = stamp, parent
    tr, q = t.transform.translation, t.transform.rotation
    tr.x, tr.y, tr.z = (float(v) for v in translation)
    q.x, q.y, q.z, q.w = (float(v) for v in rotation)
    return t


def rig_transforms(poses: list[FramePose], prefix: str, stamp) -> TFMessage:
    """The /tf message of one pose of the rig (`rig_frames.rig_frame_poses`), frames prefixed."""
    return TFMessage(transforms=[transform(prefix + p.parent, prefix + p.child, p.translation,
                                           p.rotation, stamp) for p in poses])


def rig_markers(pts: dict, reference, stamp, frame: str = topics.BASE_FRAME) -> MarkerArray:
    """The MarkerArray of one pose: `pts` from `kinematics.rig_points`, `reference` (3,) or None."""
    U, V, W, M = pts["U"], pts["V"], pts["W"], pts["M"]
    markers = []

    def add(ns: str, kind: int, part: str, points=(), scale=(0.006, 0.006, 0.006), pose=None):
        m = Marker(ns=ns, id=0, type=kind, action=Marker.ADD, lifetime=DurationMsg())
        m.header.stamp, m.header.frame_id = stamp, frame
        m.pose.orientation.w = 1.0
        if pose is not None:
            m.pose.position.x, m.pose.position.y, m.pose.position.z = (float(v) for v in pose)
        m.scale.x, m.scale.y, m.scale.z = scale
        m.color = _colour(part)
        m.points = _points(points)
        markers.append(m)

    add("base", Marker.LINE_STRIP, "base", [*U, U[0]], scale=(0.008, 0.0, 0.0))
    add("links", Marker.LINE_LIST, "links", [q for i in range(3) for q in (U[i], V[i])],
        scale=(0.012, 0.0, 0.0))
    add("rods", Marker.LINE_LIST, "rods", [q for i in range(3) for q in (V[i], W[i])],
        scale=(0.005, 0.0, 0.0))
    add("joints", Marker.SPHERE_LIST, "joints", [*U, *V, *W], scale=(0.014, 0.014, 0.014))
    add("platform", Marker.LINE_STRIP, "platform", [*W, W[0]], scale=(0.01, 0.0, 0.0))
    add("centre", Marker.SPHERE, "centre", scale=(0.018, 0.018, 0.018), pose=M)
    if reference is not None:
        add("reference", Marker.SPHERE, "reference", scale=(0.022, 0.022, 0.022), pose=reference)
    return MarkerArray(markers=markers)


class MarkerNode(RigNode):
    """Joint states in, a picture of the rig out (`rig/markers`), every publish_period of sim
    time."""

    def __init__(self, node_name: str = "markers", **kwargs):
        """`node_name`: the node's name (a `-r __node:=` remap wins)."""
        super().__init__(node_name, **kwargs)
        table = {**flatten(Rig(), "rig"), **flatten(MarkerOptions(), "")}
        adopt_schema(self, table, read_only=table)
        values = read_table(self, table)
        self.rig = build_section(values, "rig")
        self.p = self.rig.vector()
        self.warm_up()
        self.period_ns = int(round(self.get_parameter("publish_period").value * 1e9))
        self.next_ns = 0
        self.reference: tuple[float, float, float] | None = None
        self.samples = 0              # joint states taken
        self.pictures = 0             # marker arrays published
        self.pub = self.create_publisher(MarkerArray, topics.RIG_MARKERS, MARKER_QOS)
        self.tf_pub = self.create_publisher(TFMessage, topics.TF, TF_QOS)
        self._latch_frames()
        # joint states and references come every step: taken as CDR bytes (`ros.cdr`)
        self.joint_codec = MessageCodec(JointState)
        self.reference_codec = MessageCodec(PointStamped)
        # a view: a stream of malformed states is only warned about here (the trajectory
        # node, which takes the same states, ends the run for it)
        drops, names = DropCounter(), PublisherNames(self)
        self.joint_input = RawInput(self, topics.JOINT_STATES, self.joint_codec, drops=drops,
                                    names=names)
        self.reference_input = RawInput(self, topics.PLATFORM_REFERENCE, self.reference_codec,
                                        drops=drops, names=names)
        self.joint_sub: Subscription | None = None
        self.reference_sub: Subscription | None = None
        # the run's end, for a marker node of its own process (`end_latches`): it may take no
        # state (nothing viewing), so it goes by the simulator's 'running' and final statuses
        self.exit_when_done = self.get_parameter("exit_when_done").value
        self.run_end = RunEnd(self, lambda: 0, after_running=True)
        self.wait_for_viewers = self.get_parameter("wait_for_viewers").value
        if self.wait_for_viewers:
            self.viewer_timer = create_steady_timer(self, VIEWER_CHECK_PERIOD,
                                                    self._follow_viewers)
            self._follow_viewers()
        else:
            self._subscribe(True)

    def _latch_frames(self) -> None:
        """Check the frame parameters, then latch /tf_static (parent_frame -> base) and
        robot_description (ConfigError naming a bad frame parameter)."""
        prefix = check_frame_id("frame_prefix", self.get_parameter("frame_prefix").value,
                                empty_ok=True)
        self.frame_prefix = prefix or namespace_prefix(self.get_namespace())
        self.base_frame = self.frame_prefix + BASE
        parent = check_frame_id("parent_frame", self.get_parameter("parent_frame").value)
        if parent == self.base_frame:
            raise ConfigError(f"parent_frame: {parent!r} is the rig's own base frame; expected "
                              f"the frame the base is placed in, e.g. 'world'")
        static = transform(parent, self.base_frame, self.get_parameter("base_translation").value,
                           (0.0, 0.0, 0.0, 1.0), self.get_clock().now().to_msg())
        self.static_pub = self.create_publisher(TFMessage, topics.TF_STATIC, LATCHED_QOS)
        self.static_pub.publish(TFMessage(transforms=[static]))
        self.description_pub = self.create_publisher(String, topics.ROBOT_DESCRIPTION,
                                                     LATCHED_QOS)
        self.description_pub.publish(String(data=robot_description(self.rig)))

    def in_run(self) -> bool:
        return self.samples > 0

    def end_latches(self) -> Sequence[Latch]:
        """The run's end, when `exit_when_done` is true."""
        return (self.run_end.ended,) if self.exit_when_done else ()

    def warm_up(self) -> None:
        """Compile the kinematics kernels now, at the home pose, so the first picture of a run
        does not wait for them (and miss the start of the run)."""
        home = np.asarray(self.rig.home, dtype=float)
        theta_home = inverse_kinematics(self.p, home)
        rig_points(self.p, forward_kinematics(self.p, theta_home), theta_home)

    def _follow_viewers(self) -> None:
        """Subscribe while `wait_for_viewers` subscriptions of rig/markers have matched and a
        publisher of /joint_states is known: a subscription created then matches it at once,
        before the publisher (the simulator) counts the subscription, so no state of the run is
        lost to a match still under way on this side (a best-effort reader drops what comes
        before)."""
        self._subscribe(self.pub.get_subscription_count() >= self.wait_for_viewers
                        and self.count_publishers(topics.JOINT_STATES) > 0)

    def _subscribe(self, on: bool) -> None:
        """Create (on) or destroy the joint state and reference subscriptions."""
        if on and self.joint_sub is None:
            self.joint_sub = self.create_subscription(
                JointState, topics.JOINT_STATES, WithMessageInfo(self._on_joint_state),
                VIEWER_STATE_QOS,
                raw=True, event_callbacks=lean_subscription_events())
            self.reference_sub = self.create_subscription(
                PointStamped, topics.PLATFORM_REFERENCE, WithMessageInfo(self._on_reference),
                VIEWER_STATE_QOS,
                raw=True, event_callbacks=lean_subscription_events())
        elif not on and self.joint_sub is not None:
            for sub in (self.joint_sub, self.reference_sub):
                if sub is not None:
                    self.destroy_subscription(sub)
            self.joint_sub = self.reference_sub = None

    def _on_reference(self, data: bytes, info=None) -> None:
        msg = self.reference_input.decode(data, info)
        if msg is None:
            return
        self.reference = (msg.point_x, msg.point_y, msg.point_z)

    def _on_joint_state(self, data: bytes, info=None) -> None:
        self.samples += 1
        msg = self.joint_input.decode(data, info)
        if msg is None:
            return
        t_ns = msg.header_stamp_sec * 1_000_000_000 + msg.header_stamp_nanosec
        if t_ns < self.next_ns or len(msg.position) != 3:
            return
        drawn, placed = self.pub.get_subscription_count(), self.tf_pub.get_subscription_count()
        if not (drawn or placed):
            # nobody looks: building and converting a picture is a sizeable part of a 1 kHz
            # step, and would make the step it falls in late when free-running
            return
        self.next_ns = t_ns + self.period_ns
        theta = np.asarray(msg.position, dtype=float)
        try:
            M = forward_kinematics(self.p, theta)
        except WorkspaceError:
            return                    # no picture of a rig that cannot be assembled
        stamp = Time(sec=msg.header_stamp_sec, nanosec=msg.header_stamp_nanosec)
        if placed:
            self.tf_pub.publish(rig_transforms(rig_frame_poses(self.p, M, theta),
                                               self.frame_prefix, stamp))
        if drawn:
            self.pub.publish(rig_markers(rig_points(self.p, M, theta), self.reference, stamp,
                                         self.base_frame))
        self.pictures += 1


def main(args=None) -> int:
    """`ros2 run maryland_sim marker_node` beside a running rig; bad input is one line, exit 2."""
    return run_node("marker_node", MarkerNode, args, usage=NodeUsage(
        __doc__, lambda: {**flatten(Rig(), "rig"), **flatten(MarkerOptions(), "")},
        subscribes=[topics.CLOCK, topics.JOINT_STATES, topics.PLATFORM_REFERENCE,
                    topics.RUN_STATUS],
        publishes=[topics.RIG_MARKERS, topics.TF, topics.TF_STATIC, topics.ROBOT_DESCRIPTION]))


if __name__ == "__main__":
    sys.exit(main())
