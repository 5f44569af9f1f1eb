"""A joint trajectory, a platform target and a platform path from another ROS 2 system move
the real rig as they move the runner.

A peer in the test process publishes, as a planner would, a `trajectory_msgs/JointTrajectory`
on `reference/joint_trajectory` and a `geometry_msgs/PointStamped` on
`reference/platform_target`, then a `MultiDOFJointTrajectory` of the platform on
`reference/platform_path`: for the first two, first one the rig cannot take (refused, naming the
publisher and why, the reference unchanged), then one stamped for a later sim time. The
lockstep graph follows them from those steps, and its recorded SSE equals the offline runner
fed the same references (`Runner.follow`, `move_to`, `move_along`) to 1e-9. The simulator
waits for the peer's /joint_states subscription before step 0, and the peer subscribes only
once everything is out, so all of it reaches the trajectory node before the run starts; the
target goes once the path is taken (a later reference replaces an earlier one from its start
on, so their order matters).
"""

from __future__ import annotations

import dataclasses
import re

import numpy as np
from builtin_interfaces.msg import Duration, Time
from geometry_msgs.msg import PointStamped, Transform
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import (
    JointTrajectory,
    JointTrajectoryPoint,
    MultiDOFJointTrajectory,
    MultiDOFJointTrajectoryPoint,
)

from maryland_sim.bags.analysis import load_bag
from maryland_sim.base import topics
from maryland_sim.base.config import load_controllers, load_rig, load_run
from maryland_sim.loop.runner import Runner
from maryland_sim.model.joint_path import JointPath
from maryland_sim.model.kinematics import inverse_kinematics
from processes import PARAM_FILES, wait_until
from test_graph import Observer, assert_bag_equals_offline

DURATION = 2.0
START = 0.6                       # s, the sim time the path counts from
TIMES = (0.2, 0.5)                # s from START
OFFSETS = (0.03, 0.0)             # rad, added to the home angles at each point
RATES = ((0.05, -0.02, 0.0), (0.0, 0.0, 0.0))   # rad/s at each point
TARGET_START, TARGET_DURATION = 1.2, 0.25       # s
TARGET_OFFSET = (0.01, -0.01, 0.005)            # m from home
PATH_START, PATH_TIMES = 1.5, (0.2, 0.4)         # s
PATH = ((0.0, 0.01, 0.305), (0.0, 0.0, 0.3))     # m, the platform centre at each time


def platform_path(t: float, points, times) -> MultiDOFJointTrajectory:
    msg = MultiDOFJointTrajectory(joint_names=["platform"])
    msg.header.stamp, msg.header.frame_id = stamp(t), "base"
    for q, dt in zip(points, times):
        point = MultiDOFJointTrajectoryPoint(transforms=[Transform()])
        (point.transforms[0].translation.x, point.transforms[0].translation.y,
         point.transforms[0].translation.z) = (float(v) for v in q)
        point.time_from_start = Duration(sec=int(dt), nanosec=int(round((dt % 1) * 1e9)))
        msg.points.append(point)
    return msg


def stamp(t: float) -> Time:
    return Time(sec=int(t), nanosec=int(round((t % 1) * 1e9)))


def target(t: float, point) -> PointStamped:
    msg = PointStamped()
    msg.header.stamp, msg.header.frame_id = stamp(t), "base"
    msg.point.x, msg.point.y, msg.point.z = (float(v) for v in point)
    return msg


def trajectory(start: float, angles, rates=None, names=topics.JOINT_NAMES) -> JointTrajectory:
    msg = JointTrajectory(joint_names=list(names))
    msg.header.stamp = stamp(start)
    for i, (t, q) in enumerate(zip(TIMES, angles)):
        point = JointTrajectoryPoint(positions=[float(v) for v in q])
        if rates is not None:
            point.velocities = [float(v) for v in rates[i]]
        point.time_from_start = Duration(sec=int(t), nanosec=int(round((t % 1) * 1e9)))
        msg.points.append(point)
    return msg


def test_a_trajectory_and_a_target_move_the_rig_as_they_move_the_runner(graph, tmp_path,
                                                                        ros_domain_id):
    rig = load_rig()
    home = inverse_kinematics(rig.vector(), np.asarray(rig.home, float))
    angles = [home + offset for offset in OFFSETS]
    goal = np.asarray(rig.home, float) + TARGET_OFFSET
    peer = Observer(ros_domain_id)
    try:
        qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        publisher = peer.node.create_publisher(JointTrajectory, "/reference/joint_trajectory",
                                               qos)
        targets = peer.node.create_publisher(PointStamped, "/reference/platform_target", qos)
        paths = peer.node.create_publisher(MultiDOFJointTrajectory, "/reference/platform_path",
                                           qos)
        bag = tmp_path / "bag"
        graph.start("rig", "rig", *PARAM_FILES, "-p", f"run.duration:={DURATION}",
                    "-p", "controller_type:=pid", "-p", f"output:={bag}",
                    "-p", f"trajectory:target_duration:={TARGET_DURATION}",
                    "-p", "sim:wait_for_subscribers:=4")    # trajectory, recorder, markers, peer
        # the trajectory node and the recorder
        wait_until(lambda: min(pub.get_subscription_count()
                               for pub in (publisher, targets, paths)) >= 2, 120,
                   "the rig subscribing the reference/ topics")
        publisher.publish(trajectory(START, [home + 1.5, home]))          # out of reach
        publisher.publish(trajectory(START, angles, RATES))
        # a later reference replaces an earlier one from its start on: the target goes second
        wait_until(lambda: "points, followed from step" in graph.log("rig"), 60,
                   "the trajectory node following the path")
        targets.publish(target(TARGET_START, (0.0, 0.0, -5.0)))          # out of reach
        targets.publish(target(TARGET_START, goal))
        wait_until(lambda: "m at 0.25 s from step" in graph.log("rig"), 60,
                   "the trajectory node taking the target")
        paths.publish(platform_path(PATH_START, PATH, PATH_TIMES))
        peer.node.create_subscription(JointState, "/joint_states", lambda msg: None, qos)
        assert graph.wait("rig", 180) == 0, graph.log("rig")[-3000:]
    finally:
        peer.close()
    log = graph.log("rig")
    assert "/reference/joint_trajectory from /test_observer" in log, log[-3000:]
    refused = [line for line in log.splitlines() if "refused, the reference is unchanged" in line]
    assert len(refused) == 2, log[-3000:]
    assert all("/test_observer" in line and "reference at t = " in line for line in refused)
    unreachable, = (line for line in refused if "/reference/platform_target" in line)
    assert re.search(r"limb \d cannot reach M = ", unreachable), unreachable
    first = round(START / load_run().period)
    assert f"2 points, followed from step {first} (t = {START:g} s)" in log, log[-3000:]
    moved = round(TARGET_START / load_run().period)
    assert f"at {TARGET_DURATION:g} s from step {moved} (t = {TARGET_START:g} s)" in log
    along = round(PATH_START / load_run().period)
    assert f"2 point(s), to ({', '.join(f'{v:.6g}' for v in PATH[-1])}) m at {PATH_TIMES[-1]:g} " \
           f"s from step {along} (t = {PATH_START:g} s)" in log, log[-3000:]

    offline = Runner(rig, dataclasses.replace(load_run(), duration=DURATION), load_controllers())
    assert offline.follow(JointPath(START, np.array(TIMES), np.array(angles),
                                    np.array(RATES))) == first
    assert offline.move_to(goal, TARGET_START, TARGET_DURATION) == moved
    assert offline.move_along(np.array(PATH), np.array(PATH_TIMES), PATH_START) == along
    expected = offline.run_one(("pid",) * 3)
    assert_bag_equals_offline(bag, expected, offline.run.steps)
    # the reference did move: the followed path is what the limbs were sent
    series, _info = load_bag(bag)
    k_peak = first + round(TIMES[0] / offline.run.period)
    assert abs(series[1].reference[k_peak] - angles[0][0]) < 1e-12
    np.testing.assert_allclose(series[1].reference[-1], offline.theta_ref[-1, 0], atol=0)
