"""marker_node in process on real DDS: the picture of the rig it publishes for RViz and Foxglove."""

import time

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")

from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from visualization_msgs.msg import Marker, MarkerArray

from maryland_sim.base import topics
from maryland_sim.base.config import Rig
from maryland_sim.model.kinematics import forward_kinematics, inverse_kinematics
from maryland_sim.nodes.marker_node import MARKER_QOS, MarkerNode
from maryland_sim.ros.qos import LOCKSTEP_QOS
from spinning import wait_until

P = Rig().vector()


def joint_state(t_ns: int, theta) -> JointState:
    js = JointState(name=list(topics.JOINT_NAMES))
    js.header.stamp.sec, js.header.stamp.nanosec = divmod(t_ns, 1_000_000_000)
    js.header.frame_id = topics.BASE_FRAME
    js.position, js.velocity, js.effort = list(theta), [0.0] * 3, [0.0] * 3
    return js


def test_markers_draw_the_pose_once_per_publish_period(context):
    node = MarkerNode(context=context)
    peer = rclpy.create_node("peer", context=context)
    pub = peer.create_publisher(JointState, topics.JOINT_STATES, LOCKSTEP_QOS)
    got: list[MarkerArray] = []
    peer.create_subscription(MarkerArray, topics.RIG_MARKERS, got.append, MARKER_QOS)
    ex = SingleThreadedExecutor(context=context)
    ex.add_node(node)
    ex.add_node(peer)
    spin = lambda: ex.spin_once(timeout_sec=0.01)   # noqa: E731
    wait_until(lambda: pub.get_subscription_count() >= 1 and node.pub.get_subscription_count() >= 1,
               spin, 10.0, "the marker node's endpoints")
    theta = inverse_kinematics(P, np.array([0.01, 0.0, 0.3]))
    # 0, 10 and 20 ms fall in one 1/30 s period: one picture; 40 ms starts the next (the node
    # takes joint states best-effort, newest only: each is sent once the last one was taken)
    for n, t_ms in enumerate((0, 10, 20, 40), start=1):
        pub.publish(joint_state(t_ms * 1_000_000, theta))
        wait_until(lambda: node.samples >= n, spin, 10.0, f"joint state {n}")
    wait_until(lambda: len(got) >= 2, spin, 10.0, "two pictures")
    for _ in range(20):
        spin()
    assert len(got) == 2 and node.pictures == 2
    first = {m.ns: m for m in got[0].markers}
    assert set(first) == {"base", "links", "rods", "joints", "platform", "centre"}
    assert all(m.header.frame_id == topics.BASE_FRAME for m in first.values())
    assert got[1].markers[0].header.stamp.nanosec == 40_000_000
    rods = np.array([[p.x, p.y, p.z] for p in first["rods"].points]).reshape(3, 2, 3)
    assert np.allclose(np.linalg.norm(rods[:, 1] - rods[:, 0], axis=1), Rig().geometry.l2)
    centre = first["centre"].pose.position
    assert np.allclose([centre.x, centre.y, centre.z], forward_kinematics(P, theta))
    assert first["links"].type == Marker.LINE_LIST and len(first["links"].points) == 6


def marker_node_and_peer(context, overrides=()):
    """(a MarkerNode, a peer node, the peer's joint-state publisher, a spin of both once)."""
    node = MarkerNode(context=context, parameter_overrides=list(overrides))
    peer = rclpy.create_node("peer", context=context)
    pub = peer.create_publisher(JointState, topics.JOINT_STATES, LOCKSTEP_QOS)
    ex = SingleThreadedExecutor(context=context)
    ex.add_node(node)
    ex.add_node(peer)
    return node, peer, pub, lambda: ex.spin_once(timeout_sec=0.01)


def test_nothing_is_drawn_while_nobody_looks_and_the_first_viewer_gets_a_picture(context):
    """A picture costs about 0.4 ms of the spinning thread: without a subscriber to rig/markers
    none is made; the first joint state after a viewer subscribes is drawn at once."""
    node, peer, pub, spin = marker_node_and_peer(context)
    wait_until(lambda: pub.get_subscription_count() >= 1, spin, 10.0, "the joint state match")
    theta = inverse_kinematics(P, np.array([0.0, 0.0, 0.3]))
    for n, t_ms in enumerate((0, 40, 80), start=1):
        pub.publish(joint_state(t_ms * 1_000_000, theta))
        wait_until(lambda: node.samples >= n, spin, 10.0, f"joint state {n}")
    assert node.pictures == 0
    got: list[MarkerArray] = []
    peer.create_subscription(MarkerArray, topics.RIG_MARKERS, got.append, MARKER_QOS)
    wait_until(lambda: node.pub.get_subscription_count() >= 1, spin, 10.0, "the viewer match")
    # 90 ms: within the period that began at 80 ms, which drew nothing, so it is drawn
    pub.publish(joint_state(90 * 1_000_000, theta))
    wait_until(lambda: len(got) >= 1, spin, 10.0, "the first picture")
    assert node.pictures == 1 and got[0].markers[0].header.stamp.nanosec == 90_000_000


def test_with_wait_for_viewers_it_takes_joint_states_only_while_a_viewer_looks(context):
    """wait_for_viewers:=1 (a recording launch): the /joint_states subscription, which a lockstep
    simulator counts before step 0, exists only while a subscription of rig/markers has matched
    the node's publisher, so a run cannot start before the recorder's has; it goes with the
    viewer (a viewer that came and went before the recorder does not start the run)."""
    node, peer, pub, spin = marker_node_and_peer(
        context, [Parameter("wait_for_viewers", value=1)])
    end = time.monotonic() + 0.5                     # ten looks at the viewers
    while time.monotonic() < end:
        spin()
    assert pub.get_subscription_count() == 0
    got: list[MarkerArray] = []
    viewer = peer.create_subscription(MarkerArray, topics.RIG_MARKERS, got.append, MARKER_QOS)
    wait_until(lambda: pub.get_subscription_count() == 1, spin, 10.0, "the joint state match")
    pub.publish(joint_state(0, inverse_kinematics(P, np.array([0.0, 0.0, 0.3]))))
    wait_until(lambda: len(got) >= 1, spin, 10.0, "the first picture")
    peer.destroy_subscription(viewer)
    wait_until(lambda: pub.get_subscription_count() == 0, spin, 10.0,
               "the subscription gone with the viewer")
