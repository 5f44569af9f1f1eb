"""marker_node's TF and robot_description in process on real DDS: /tf from the joint states
(equal to the kinematics), the latched /tf_static and URDF, and the per-rig frame prefix."""

import xml.etree.ElementTree as ET

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")

from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from tf2_msgs.msg import TFMessage
from visualization_msgs.msg import MarkerArray

from maryland_sim.base import topics
from maryland_sim.base.config import ConfigError, Rig
from maryland_sim.model import rig_frames
from maryland_sim.model.kinematics import forward_kinematics, inverse_kinematics, rig_points
from maryland_sim.nodes.marker_node import MARKER_QOS, MarkerNode
from maryland_sim.ros.qos import LATCHED_QOS, LOCKSTEP_QOS, TF_QOS
from spinning import wait_until

P = Rig().vector()
L2 = Rig().geometry.l2


def joint_state(t_ns: int, theta) -> JointState:
    js = JointState(name=list(topics.JOINT_NAMES))
    js.header.stamp.sec, js.header.stamp.nanosec = divmod(t_ns, 1_000_000_000)
    js.position, js.velocity, js.effort = list(theta), [0.0] * 3, [0.0] * 3
    return js


class Viewer:
    """A peer taking the marker node's /tf, /tf_static, robot_description and markers."""

    def __init__(self, context, node: MarkerNode, namespace: str = "/"):
        self.peer = rclpy.create_node("viewer", context=context, namespace=namespace)
        self.tf: list[TFMessage] = []
        self.static: list[TFMessage] = []
        self.description: list[String] = []
        self.markers: list[MarkerArray] = []
        self.pub = self.peer.create_publisher(JointState, topics.JOINT_STATES, LOCKSTEP_QOS)
        self.peer.create_subscription(TFMessage, topics.TF, self.tf.append, TF_QOS)
        self.peer.create_subscription(TFMessage, topics.TF_STATIC, self.static.append,
                                      LATCHED_QOS)
        self.peer.create_subscription(String, topics.ROBOT_DESCRIPTION, self.description.append,
                                      LATCHED_QOS)
        self.peer.create_subscription(MarkerArray, topics.RIG_MARKERS, self.markers.append,
                                      MARKER_QOS)
        ex = SingleThreadedExecutor(context=context)
        ex.add_node(node)
        ex.add_node(self.peer)
        self.spin = lambda: ex.spin_once(timeout_sec=0.01)
        wait_until(lambda: (self.pub.get_subscription_count() >= 1
                            and node.tf_pub.get_subscription_count() >= 1
                            and node.pub.get_subscription_count() >= 1
                            and self.static and self.description),
                   self.spin, 10.0, "the marker node's endpoints and its latched messages")


def composed(tf: TFMessage) -> dict[str, tuple[str, np.ndarray, np.ndarray]]:
    """{child: (parent, origin, rotation matrix)}, each frame composed down to the base frame."""
    by_child = {t.child_frame_id: t for t in tf.transforms}
    out: dict[str, tuple[str, np.ndarray, np.ndarray]] = {}

    def place(frame: str):
        t = by_child.get(frame)
        if t is None:
            return np.zeros(3), np.eye(3)
        origin, turn = place(t.header.frame_id)
        tr, q = t.transform.translation, t.transform.rotation
        here = origin + turn @ np.array([tr.x, tr.y, tr.z])
        return here, turn @ rig_frames.rotation_matrix((q.x, q.y, q.z, q.w))

    for child, t in by_child.items():
        out[child] = (t.header.frame_id, *place(child))
    return out


def test_tf_of_the_platform_and_limbs_equals_the_kinematics(context):
    node = MarkerNode(context=context, parameter_overrides=[
        Parameter("frame_prefix", value="rig7/"), Parameter("parent_frame", value="map"),
        Parameter("base_translation", value=[1.0, -2.0, 0.5])])
    viewer = Viewer(context, node)
    theta = inverse_kinematics(P, np.array([0.02, -0.03, 0.29]))
    viewer.pub.publish(joint_state(40_000_000, theta))
    wait_until(lambda: viewer.tf and viewer.markers, viewer.spin, 10.0, "the first /tf")
    (tf,) = viewer.tf
    assert all((t.header.stamp.sec, t.header.stamp.nanosec) == (0, 40_000_000)
               for t in tf.transforms)
    frames = composed(tf)
    assert {c: p for c, (p, _, _) in frames.items()} == {
        f"rig7/{child}": f"rig7/{parent}" for child, parent in rig_frames.MOVING_FRAMES}
    M = forward_kinematics(P, theta)
    pts = rig_points(P, M, theta)
    np.testing.assert_allclose(frames["rig7/platform"][1], M, rtol=0, atol=1e-12)
    for i in rig_frames.LIMBS:
        _, arm, arm_turn = frames[f"rig7/limb{i}_upper_arm"]
        _, rod, rod_turn = frames[f"rig7/limb{i}_rod"]
        np.testing.assert_allclose(arm, pts["U"][i - 1], rtol=0, atol=1e-12)
        np.testing.assert_allclose(rod, pts["V"][i - 1], rtol=0, atol=1e-12)
        np.testing.assert_allclose(rod + rod_turn @ [L2, 0, 0], pts["W"][i - 1], atol=1e-12)
    # the base is placed in the parent frame, latched; the markers are drawn in the same base
    (static,) = viewer.static[-1].transforms
    tr = static.transform.translation
    assert (static.header.frame_id, static.child_frame_id) == ("map", "rig7/base")
    assert (tr.x, tr.y, tr.z, static.transform.rotation.w) == (1.0, -2.0, 0.5, 1.0)
    assert {m.header.frame_id for m in viewer.markers[0].markers} == {"rig7/base"}
    # the URDF names every frame TF publishes (links unprefixed, as robot_state_publisher's)
    urdf = ET.fromstring(viewer.description[-1].data)
    links = {link.get("name") for link in urdf.iter("link")}
    assert {f"rig7/{name}" for name in links} == set(frames) | {static.child_frame_id}


def test_the_frame_prefix_defaults_to_the_namespace(context):
    node = MarkerNode(context=context, namespace="/rig3")
    viewer = Viewer(context, node, namespace="/rig3")
    assert node.get_fully_qualified_name() == "/rig3/markers"
    viewer.pub.publish(joint_state(0, inverse_kinematics(P, np.array([0.0, 0.0, 0.3]))))
    wait_until(lambda: viewer.tf, viewer.spin, 10.0, "the first /tf")
    assert {t.child_frame_id for t in viewer.tf[0].transforms} == {
        f"rig3/{child}" for child, _ in rig_frames.MOVING_FRAMES}
    (static,) = viewer.static[-1].transforms
    assert (static.header.frame_id, static.child_frame_id) == ("world", "rig3/base")
    assert node.description_pub.topic_name == "/rig3/robot_description"


@pytest.mark.parametrize("name,value,match", [
    ("parent_frame", "/world", "parent_frame: '/world' is no frame id"),
    ("frame_prefix", "rig 1/", "frame_prefix: 'rig 1/' is no frame id"),
    ("parent_frame", "base", "parent_frame: 'base' is the rig's own base frame"),
])
def test_a_bad_frame_parameter_is_named(context, name, value, match):
    with pytest.raises(ConfigError, match=match):
        MarkerNode(context=context, parameter_overrides=[Parameter(name, value=value)])
