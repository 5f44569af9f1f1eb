"""A MoveIt-style client drives the real rig through control_msgs/action/FollowJointTrajectory.

A peer in the test process sends, as MoveIt's trajectory execution would, first a goal the rig
cannot follow (rejected), then one stamped for a later sim time with a goal tolerance. The goal
succeeds once its last point is due and every joint is within its tolerance; the feedback
carries the reference the limbs were sent; and the run's SSE equals the offline runner fed the
same trajectory (`Runner.follow`) to 1e-9. As in test_external_reference, the simulator waits
for the peer's /joint_states subscription, made once the goal is accepted, before step 0.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from action_msgs.msg import GoalStatus
from control_msgs.action import FollowJointTrajectory
from control_msgs.msg import JointTolerance
from rclpy.action import ActionClient
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState

from maryland_sim.bags.analysis import load_bag
from maryland_sim.base import topics
from maryland_sim.base.config import load_controllers, load_rig, load_run
from maryland_sim.loop.runner import Runner
from maryland_sim.model.joint_path import JointPath
from maryland_sim.model.kinematics import inverse_kinematics
from processes import PARAM_FILES, wait_until
from test_external_reference import RATES, START, TIMES, trajectory
from test_graph import Observer, assert_bag_equals_offline

DURATION = 1.5
OFFSETS = (0.03, 0.0)             # rad, added to the home angles at each point


def goal_of(msg, tolerance: float | None = None):
    goal = FollowJointTrajectory.Goal(trajectory=msg)
    if tolerance is not None:
        goal.goal_tolerance = [JointTolerance(name=name, position=tolerance)
                               for name in topics.JOINT_NAMES]
    return goal


def test_a_follow_joint_trajectory_goal_moves_the_rig_as_the_runner_and_succeeds(
        graph, tmp_path, ros_domain_id):
    rig = load_rig()
    home = inverse_kinematics(rig.vector(), np.asarray(rig.home, float))
    angles = [home + offset for offset in OFFSETS]
    peer = Observer(ros_domain_id)
    feedback: list = []
    try:
        client = ActionClient(peer.node, FollowJointTrajectory, "/follow_joint_trajectory")
        bag = tmp_path / "bag"
        graph.start("rig", "rig", *PARAM_FILES, "-p", f"run.duration:={DURATION}",
                    "-p", "controller_type:=llfc", "-p", f"output:={bag}",
                    "-p", "sim:wait_for_subscribers:=4")    # trajectory, recorder, markers, peer
        assert client.wait_for_server(timeout_sec=120), graph.log("rig")[-3000:]
        refused = client.send_goal_async(goal_of(trajectory(START, [home + 1.5, home])))
        wait_until(refused.done, 30, "the answer to the unreachable goal")
        assert not refused.result().accepted
        sent = client.send_goal_async(goal_of(trajectory(START, angles, RATES), 0.2),
                                      feedback_callback=feedback.append)
        wait_until(sent.done, 30, "the answer to the goal")
        handle = sent.result()
        assert handle.accepted
        result = handle.get_result_async()
        qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        peer.node.create_subscription(JointState, "/joint_states", lambda msg: None, qos)
        wait_until(result.done, 120, "the goal's result")
        assert graph.wait("rig", 180) == 0, graph.log("rig")[-3000:]
    finally:
        peer.close()
    assert result.result().status == GoalStatus.STATUS_SUCCEEDED, result.result()
    assert result.result().result.error_code == FollowJointTrajectory.Result.SUCCESSFUL
    log = graph.log("rig")
    assert "follow_joint_trajectory: goal rejected: reference at t = " in log, log[-3000:]

    offline = Runner(rig, dataclasses.replace(load_run(), duration=DURATION), load_controllers())
    first = offline.follow(JointPath(START, np.array(TIMES), np.array(angles), np.array(RATES)))
    assert first == round(START / offline.run.period)
    expected = offline.run_one(("llfc",) * 3)
    assert_bag_equals_offline(bag, expected, offline.run.steps)
    # the feedback: the reference, the measured state and their difference at its step
    assert len(feedback) > 10
    for fb in (feedback[0].feedback, feedback[-1].feedback):
        k = round((fb.header.stamp.sec + 1e-9 * fb.header.stamp.nanosec) / offline.run.period)
        assert k >= first and list(fb.joint_names) == list(topics.JOINT_NAMES)
        np.testing.assert_array_equal(fb.desired.positions, offline.theta_ref[k])
        np.testing.assert_allclose(np.subtract(fb.desired.positions, fb.actual.positions),
                                   fb.error.positions, atol=1e-15)
        np.testing.assert_allclose(fb.actual.positions,
                                   [expected.series[limb].position[k] for limb in (1, 2, 3)],
                                   rtol=1e-9, atol=1e-12)


def test_a_canceled_goal_ends_canceled_and_the_reference_holds_where_it_was(
        graph, tmp_path, ros_domain_id):
    """A slow 10 s move, canceled once it runs: the goal ends CANCELED, and from the step the
    cancel took effect the limbs' reference stays where the move had brought it."""
    rig = load_rig()
    home = inverse_kinematics(rig.vector(), np.asarray(rig.home, float))
    peer = Observer(ros_domain_id)
    feedback: list = []
    try:
        client = ActionClient(peer.node, FollowJointTrajectory, "/follow_joint_trajectory")
        bag = tmp_path / "bag"
        graph.start("rig", "rig", *PARAM_FILES, "-p", "run.duration:=3.0",
                    "-p", "controller_type:=llfc", "-p", f"output:={bag}")
        assert client.wait_for_server(timeout_sec=120), graph.log("rig")[-3000:]
        move = trajectory(0.0, [home + 0.05, home + 0.1])
        move.points[0].time_from_start.sec, move.points[1].time_from_start.sec = 5, 10
        sent = client.send_goal_async(goal_of(move), feedback_callback=feedback.append)
        wait_until(sent.done, 30, "the answer to the goal")
        handle = sent.result()
        assert handle.accepted
        wait_until(lambda: len(feedback) >= 3, 60, "the goal's feedback")
        canceled = handle.cancel_goal_async()
        result = handle.get_result_async()
        wait_until(lambda: canceled.done() and result.done(), 60, "the cancel and the result")
        assert graph.wait("rig", 180) == 0, graph.log("rig")[-3000:]
    finally:
        peer.close()
    assert result.result().status == GoalStatus.STATUS_CANCELED, result.result()
    log = graph.log("rig")
    held = [line for line in log.splitlines()
            if "a canceled follow_joint_trajectory goal: 1 points, followed from step" in line]
    assert len(held) == 1, log[-3000:]
    k = int(held[0].rsplit("from step ", 1)[1].split()[0])
    series, _info = load_bag(bag)
    reference = series[1].reference
    assert 0 < k < reference.size - 1
    assert np.all(reference[k:] == reference[k])           # held from the cancel on
    assert reference[k] > home[0] + 1e-4                   # where the move had brought it
