"""The FollowJointTrajectory server's rules (ros/follow_joint_trajectory.py) on their own: the
tolerances a goal gives per joint, and which one a state breaks and by how much."""

import numpy as np
import pytest

pytest.importorskip("control_msgs")

from control_msgs.msg import JointTolerance

from maryland_sim.model.joint_path import JointPathRejected
from maryland_sim.ros.follow_joint_trajectory import broken, tolerances


def test_tolerances_are_per_joint_by_name_and_zero_where_not_given():
    tol = tolerances([JointTolerance(name="theta12", position=0.01, velocity=0.5)], "goal")
    np.testing.assert_array_equal(tol, [[0.0, 0.0], [0.01, 0.5], [0.0, 0.0]])
    with pytest.raises(JointPathRejected, match="goal: unknown joint 'elbow'"):
        tolerances([JointTolerance(name="elbow", position=0.1)], "goal")


def test_a_broken_tolerance_names_the_joint_the_quantity_and_the_amount():
    tol = np.array([[0.0, 0.0], [0.01, 0.0], [0.0, 0.2]])
    error, rate = np.array([5.0, 0.005, 0.0]), np.array([9.0, 0.0, 0.1])
    assert broken(tol, error, rate) == ""          # limb 1 unchecked, the others within
    assert broken(tol, np.array([0.0, -0.02, 0.0]), rate) == (
        "theta12: position error 0.02 rad beyond its tolerance 0.01 rad")
    assert broken(tol, error, np.array([0.0, 0.0, -0.3])) == (
        "theta13: velocity error 0.3 rad/s beyond its tolerance 0.2 rad/s")
