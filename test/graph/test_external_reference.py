"""A joint trajectory from another ROS 2 system moves the real rig as it moves the runner.

A peer in the test process publishes `trajectory_msgs/JointTrajectory` on
`reference/joint_trajectory`, as a planner would: first one the rig cannot take (refused,
naming the publisher and why, the reference unchanged), then one stamped for a later sim time.
The lockstep graph follows it from that step, and its recorded SSE equals the offline runner
fed the same path (`Runner.follow`) to 1e-9. The simulator waits for the peer's /joint_states
subscription before step 0, and the peer subscribes only once both trajectories are out, so
both reach the trajectory node before the run starts.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from builtin_interfaces.msg import Duration, Time
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from maryland_sim.bags.analysis import load_bag
from maryland_sim.base import topics
from maryland_sim.base.config import load_controllers, load_rig, load_run
from maryland_sim.loop.runner import Runner
from maryland_sim.model.joint_path import JointPath
from maryland_sim.model.kinematics import inverse_kinematics
from processes import PARAM_FILES, wait_until
from test_graph import Observer, assert_bag_equals_offline

DURATION = 1.5
START = 0.6                       # s, the sim time the path counts from
TIMES = (0.2, 0.5)                # s from START
OFFSETS = (0.03, 0.0)             # rad, added to the home angles at each point
RATES = ((0.05, -0.02, 0.0), (0.0, 0.0, 0.0))   # rad/s at each point


def trajectory(start: float, angles, rates=None, names=topics.JOINT_NAMES) -> JointTrajectory:
    msg = JointTrajectory(joint_names=list(names))
    msg.header.stamp = Time(sec=int(start), nanosec=int(round((start % 1) * 1e9)))
    for i, (t, q) in enumerate(zip(TIMES, angles)):
        point = JointTrajectoryPoint(positions=[float(v) for v in q])
        if rates is not None:
            point.velocities = [float(v) for v in rates[i]]
        point.time_from_start = Duration(sec=int(t), nanosec=int(round((t % 1) * 1e9)))
        msg.points.append(point)
    return msg


def test_a_joint_trajectory_moves_the_rig_as_it_moves_the_runner(graph, tmp_path,
                                                                 ros_domain_id):
    rig = load_rig()
    home = inverse_kinematics(rig.vector(), np.asarray(rig.home, float))
    angles = [home + offset for offset in OFFSETS]
    peer = Observer(ros_domain_id)
    try:
        qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        publisher = peer.node.create_publisher(JointTrajectory, "/reference/joint_trajectory",
                                               qos)
        bag = tmp_path / "bag"
        graph.start("rig", "rig", *PARAM_FILES, "-p", f"run.duration:={DURATION}",
                    "-p", "controller_type:=pid", "-p", f"output:={bag}",
                    "-p", "sim:wait_for_subscribers:=4")    # trajectory, recorder, markers, peer
        # the trajectory node and the recorder
        wait_until(lambda: publisher.get_subscription_count() >= 2, 120,
                   "the rig subscribing reference/joint_trajectory")
        publisher.publish(trajectory(START, [home + 1.5, home]))          # out of reach
        publisher.publish(trajectory(START, angles, RATES))
        peer.node.create_subscription(JointState, "/joint_states", lambda msg: None, qos)
        assert graph.wait("rig", 180) == 0, graph.log("rig")[-3000:]
    finally:
        peer.close()
    log = graph.log("rig")
    assert "/reference/joint_trajectory from /test_observer" in log, log[-3000:]
    refused = [line for line in log.splitlines() if "refused, the reference is unchanged" in line]
    assert len(refused) == 1, log[-3000:]
    assert "/test_observer" in refused[0] and "reference at t = " in refused[0], refused[0]
    first = round(START / load_run().period)
    assert f"2 points, followed from step {first} (t = {START:g} s)" in log, log[-3000:]

    offline = Runner(rig, dataclasses.replace(load_run(), duration=DURATION), load_controllers())
    assert offline.follow(JointPath(START, np.array(TIMES), np.array(angles),
                                    np.array(RATES))) == first
    expected = offline.run_one(("pid",) * 3)
    assert_bag_equals_offline(bag, expected, offline.run.steps)
    # the reference did move: the followed path is what the limbs were sent
    series, _info = load_bag(bag)
    k_peak = first + round(TIMES[0] / offline.run.period)
    assert abs(series[1].reference[k_peak] - angles[0][0]) < 1e-12
