"""model.rig_frames: the rig's frame tree (the poses /tf carries) and its URDF of primitives."""

import dataclasses
import math
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from maryland_sim.base import topics
from maryland_sim.base.config import ConfigError, Rig
from maryland_sim.model import rig_frames
from maryland_sim.model.kinematics import forward_kinematics, inverse_kinematics, rig_points
from maryland_sim.model.rig_frames import (
    MOVING_FRAMES,
    RIG_FRAMES,
    axis_angle,
    check_frame_id,
    multiply,
    namespace_prefix,
    rig_frame_poses,
    robot_description,
    rotation_matrix,
)

RIG = Rig()
P = RIG.vector()
CENTRES = [(0.0, 0.0, 0.3), (0.03, -0.02, 0.28), (-0.04, 0.035, 0.33), (0.05, 0.04, 0.25)]


def in_base(poses) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """{frame: (origin, rotation matrix)} in the base frame, composing each pose on its parent."""
    placed = {rig_frames.BASE: (np.zeros(3), np.eye(3))}
    for pose in poses:
        origin, turn = placed[pose.parent]
        placed[pose.child] = (origin + turn @ np.array(pose.translation),
                              turn @ rotation_matrix(pose.rotation))
    return placed


@pytest.mark.parametrize("centre", CENTRES)
def test_every_frame_sits_where_the_kinematics_puts_the_joints(centre):
    theta = inverse_kinematics(P, np.array(centre))
    M = forward_kinematics(P, theta)
    poses = rig_frame_poses(P, M, theta)
    assert [(p.child, p.parent) for p in poses] == list(MOVING_FRAMES)
    assert all(math.isclose(sum(c * c for c in p.rotation), 1.0, abs_tol=1e-15) for p in poses)
    pts, placed = rig_points(P, M, theta), in_base(poses)
    np.testing.assert_allclose(placed["platform"][0], M, rtol=0, atol=1e-12)
    l1, l2 = RIG.geometry.l1, RIG.geometry.l2
    for i in rig_frames.LIMBS:
        arm_origin, arm_turn = placed[rig_frames.upper_arm(i)]
        rod_origin, rod_turn = placed[rig_frames.rod(i)]
        np.testing.assert_allclose(arm_origin, pts["U"][i - 1], rtol=0, atol=1e-12)
        np.testing.assert_allclose(arm_origin + arm_turn @ [l1, 0, 0], pts["V"][i - 1], atol=1e-12)
        np.testing.assert_allclose(rod_origin, pts["V"][i - 1], rtol=0, atol=1e-12)
        # the rod's x axis reaches the platform joint W_i: the closed chain closes
        np.testing.assert_allclose(rod_origin + rod_turn @ [l2, 0, 0], pts["W"][i - 1],
                                   rtol=0, atol=1e-12)
        # the upper arm turns about its y axis only: y is the limb plane's normal
        phi = 2 * math.pi * (i - 1) / 3
        np.testing.assert_allclose(arm_turn[:, 1], [-math.sin(phi), math.cos(phi), 0], atol=1e-12)


def test_quaternion_helpers_compose_as_rotation_matrices():
    q1, q2 = axis_angle((0.0, 0.0, 1.0), 0.7), axis_angle((0.6, 0.0, 0.8), -1.1)
    np.testing.assert_allclose(rotation_matrix(multiply(q1, q2)),
                               rotation_matrix(q1) @ rotation_matrix(q2), atol=1e-15)
    np.testing.assert_allclose(rotation_matrix(axis_angle((1.0, 0.0, 0.0), math.pi / 2)),
                               [[1, 0, 0], [0, 0, -1], [0, 1, 0]], atol=1e-15)


def urdf(rig=RIG) -> ET.Element:
    return ET.fromstring(robot_description(rig))


def test_the_urdf_parses_and_names_every_frame_tf_publishes():
    root = urdf()
    assert root.tag == "robot"
    links = [link.get("name") for link in root.iter("link")]
    assert sorted(links) == sorted(RIG_FRAMES)
    joints = {j.find("child").get("link"): j for j in root.iter("joint")}
    # a tree: every link but the base has one parent joint, named as TF's parent
    assert sorted(joints) == sorted(child for child, _ in MOVING_FRAMES)
    for child, parent in MOVING_FRAMES:
        assert joints[child].find("parent").get("link") == parent
    for link in root.iter("link"):
        visual = link.find("visual")
        assert visual is not None and visual.find("geometry")[0].tag in {"cylinder", "sphere"}
        assert visual.find("material").get("name") in {m.get("name") for m in root.iter("material")}


def test_the_urdf_joints_agree_with_tf():
    """The actuated joints are continuous joints named as /joint_states names them, so a
    robot_state_publisher fed this URDF and the joint states would place the upper arms as the
    marker node does; the rods and the platform hang on floating joints, placed by TF."""
    root, theta = urdf(), inverse_kinematics(P, np.array(CENTRES[1]))
    poses = {p.child: p for p in rig_frame_poses(P, forward_kinematics(P, theta), theta)}
    for joint in root.iter("joint"):
        child = joint.find("child").get("link")
        xyz = [float(v) for v in joint.find("origin").get("xyz").split()]
        # the joints sit where TF puts their child's origin (the platform's moves: M)
        want_xyz = (0.0, 0.0, 0.0) if child == rig_frames.PLATFORM else poses[child].translation
        np.testing.assert_allclose(xyz, want_xyz, atol=1e-12)
        if joint.get("type") == "continuous":
            k = topics.JOINT_NAMES.index(joint.get("name"))
            yaw = float(joint.find("origin").get("rpy").split()[2])
            axis = [float(v) for v in joint.find("axis").get("xyz").split()]
            want = multiply(axis_angle((0.0, 0.0, 1.0), yaw), axis_angle(axis, theta[k]))
            np.testing.assert_allclose(rotation_matrix(want),
                                       rotation_matrix(poses[child].rotation), atol=1e-12)
        else:
            assert joint.get("type") == "floating", joint.get("name")
    kinds = sorted(j.get("type") for j in root.iter("joint"))
    assert kinds == ["continuous"] * 3 + ["floating"] * 4


def test_the_urdf_is_sized_from_the_geometry():
    big = dataclasses.replace(RIG, geometry=dataclasses.replace(RIG.geometry, a=0.3, l2=0.5, b=0.0))
    root = urdf(big)
    sizes = {link.get("name"): link.find("visual/geometry")[0] for link in root.iter("link")}
    assert float(sizes["base"].get("radius")) == 0.3
    assert float(sizes["limb2_rod"].get("length")) == 0.5
    assert sizes["platform"].tag == "sphere"           # b = 0: the platform is a point


def test_frame_names_and_their_checks():
    assert namespace_prefix("/") == "" and namespace_prefix("/rig1") == "rig1/"
    assert namespace_prefix("/lab/rig2") == "lab/rig2/"
    assert check_frame_id("parent_frame", "world") == "world"
    assert check_frame_id("frame_prefix", "", empty_ok=True) == ""
    for bad in ("", "/world", "my world"):
        with pytest.raises(ConfigError, match="parent_frame: .* expected a name without"):
            check_frame_id("parent_frame", bad)
