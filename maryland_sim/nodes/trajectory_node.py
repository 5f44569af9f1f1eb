"""trajectory_node: streams the platform reference through inverse kinematics as per-limb errors.

For every /joint_states sample of step k it publishes /limb{i}/error (e = theta_ref - theta,
its rate, the reference and the measurement, stamped k) and, while something subscribes to it,
/platform/reference. The reference
of the whole run is computed once at start-up by the same function the offline runner uses, and
checked against the workspace, so a reference that leaves the workspace stops the node before
anything moves. A repeated step is answered from the same table, identically. A
trajectory_msgs/JointTrajectory on reference/joint_trajectory replaces the reference from a
step on (`ros.reference_input`: its stamp, or the next step it answers), as the offline runner's
`Runner.follow` does with the same path.

The error and the error bound are the offline runner's kernels (`maryland_sim.loop.step`). When an
error of step k is not finite or leaves `run.error_bound_deg`, the node answers step k with no
errors but with the verdict on /run/status (state "unstable", step k, the runner's failure text);
the simulator, which cannot take step k without its commands, stops there. The run thus ends at
the very step the runner stops at, whatever the timing, and a repeated step k gets the same
verdict again.

When the simulator goes away without having ended the run (killed: nothing publishes
/joint_states any more, and no final /run/status came), the node says so, latches the verdict
"failed" on /run/status at the last step it saw (so a recorder's bag says the run was cut), and
exits 1; a final status from another node than the simulator does not hide that. Started as a
process of its own, it exits 0 on the simulator's final /run/status of its run
(`ros.run_end`). A /clock going back to a negative time (another publisher's mistake)
is dropped with a warning. The kernels are compiled before any endpoint exists, so a node
compiling from a cold cache is one that is not there yet, never one that is silent. Once a
second of wall time it reports its health on /diagnostics (`nodes/node_health.py`: the step
rate, references taken and refused, the verdict).
"""

from __future__ import annotations

import math
import sys
from typing import Sequence

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import PointStamped
from rclpy.duration import Duration
from rclpy.executors import Executor
from sensor_msgs.msg import JointState

from maryland_msgs.msg import LimbError, RunStatus
from maryland_sim.base import topics
from maryland_sim.base.config import ConfigError, Rig, Run, build_section, check_sampling, flatten
from maryland_sim.base.node_config import TrajectoryOptions
from maryland_sim.loop.step import FAIL_NONE, failure_message, first_violation, tracking_error
from maryland_sim.model.joint_path import JointPath, followed_reference, moved_along
from maryland_sim.model.kinematics import WorkspaceError
from maryland_sim.model.references import check_workspace, joint_reference_run
from maryland_sim.nodes.node_health import TrajectoryHealth
from maryland_sim.ros.cdr import MessageCodec
from maryland_sim.ros.diagnostics import DIAGNOSTICS, DiagnosticsPublisher
from maryland_sim.ros.follow_joint_trajectory import FollowJointTrajectoryServer
from maryland_sim.ros.parameters import adopt_schema, read_table
from maryland_sim.ros.process import NodeUsage, RigNode, run_node
from maryland_sim.ros.qos import (
    STATUS_QOS,
    lean_publisher_events,
    lean_subscription_events,
    lockstep_qos,
)
from maryland_sim.ros.raw_input import RawInput, SoleSource, stop_request
from maryland_sim.ros.rclpy_compat import WithMessageInfo
from maryland_sim.ros.reference_input import ExternalReferences
from maryland_sim.ros.run_end import RunEnd
from maryland_sim.ros.spinning import Latch, StopSignal, create_steady_timer

#: Wall seconds between two looks at whether the simulator is still there.
SIMULATOR_CHECK_PERIOD = 0.5


class TrajectoryNode(RigNode):
    """Reference streamer: joint states in, per-limb tracking errors out."""

    def __init__(self, node_name: str = "trajectory", *, defaults=None, **kwargs):
        """`node_name`: the node's name (a `-r __node:=` remap wins); `defaults`: other defaults
        of its own parameters (a recording rig's), beneath what files and -p give."""
        super().__init__(node_name, **kwargs)
        table = {**flatten(Rig(), "rig"), **flatten(Run(), "run"),
                 **flatten(TrajectoryOptions(), "")}
        adopt_schema(self, table, read_only=table, defaults=defaults)
        values = read_table(self, table)
        self.rig = build_section(values, "rig")
        self.run = build_section(values, "run")
        check_sampling(self.rig, self.run)
        ref = joint_reference_run(self.rig, self.run)
        check_workspace(self.rig, self.run, ref=ref)
        self.t_ref = ref["t"]
        self.theta_ref = ref["theta_ref"]
        self.thetadot_ref = ref["thetadot_ref"]
        self.M_ref = ref["M_ref"]
        self.period_ns = int(round(self.run.period * 1e9))
        self.error_bound = math.radians(self.run.error_bound_deg)
        self.e, self.edot = np.empty(3), np.empty(3)
        self.verdict: RunStatus | None = None       # set once an error broke the run
        self.warm_up()
        self.done = Latch()                         # set when the node must stop
        self.exit_code = 0
        self.last_step = -1                         # the newest step a sample came for

        qos = lockstep_qos(bool(self.get_parameter("lockstep").value))
        self.error_pubs = [self.create_publisher(LimbError, topics.limb_error(i), qos,
                                                 event_callbacks=lean_publisher_events())
                           for i in topics.LIMBS]
        self.reference_pub = self.create_publisher(PointStamped, topics.PLATFORM_REFERENCE,
                                                   qos,
            event_callbacks=lean_publisher_events())
        # the step's messages go as their CDR bytes (`ros.cdr`: rclpy's message objects cost
        # more than the rest of the step)
        self.joint_codec = MessageCodec(JointState)
        self.error_codec = MessageCodec(LimbError)
        self.reference_codec = MessageCodec(PointStamped)
        self.error_frames = [f"limb{i}" for i in topics.LIMBS]
        self.status_pub = self.create_publisher(RunStatus, topics.RUN_STATUS, STATUS_QOS)
        self.simulator_check = create_steady_timer(self, SIMULATOR_CHECK_PERIOD,
                                                   self._check_simulator)
        # the run's end: the simulator's final status alone (another node's is ignored)
        steps = len(self.theta_ref)
        self.run_end = RunEnd(self, lambda: self.last_step, newest_step=None
                              if self.get_parameter("lockstep").value else lambda: steps,
                              on_end=lambda msg: self.follow_server.end_of_run(
                                  f"{msg.state} at step {msg.step}"))
        self.guard_clock()
        self.joint_input = RawInput(self, topics.JOINT_STATES, self.joint_codec,
                                    on_stream=self._stop_run)
        # the states come from the simulator alone: another publisher stops the run
        self.joint_source = SoleSource(self, topics.JOINT_STATES, names=self.joint_input.names,
                                       on_foreign=self._stop_run, what="simulator")
        self.joint_sub = self.create_subscription(JointState, topics.JOINT_STATES,
                                                  WithMessageInfo(self._on_joint_state), qos,
                                                  raw=True,
                                                  event_callbacks=lean_subscription_events())
        # joint trajectories and platform targets from other systems replace the reference
        self.target_duration = float(self.get_parameter("target_duration").value)
        self.reference_input = ExternalReferences(
            self, self.follow, self.move_along, lambda: self.target_duration,
            lambda: (self.last_step + 1) * self.run.period, self.joint_input.names.name)
        self.follow_server = FollowJointTrajectoryServer(
            self, self.follow, self.hold, lambda: (self.last_step + 1) * self.run.period,
            self.run.period)
        self.wait_for_subscribers = self.get_parameter("wait_for_subscribers").value
        self.ready = self.wait_for_subscribers == 0
        self.samples = 0
        self.health = TrajectoryHealth(self)
        self.diagnostics = DiagnosticsPublisher(
            self, self.health.reports,
            lambda: topics.stamp_of_step(max(self.last_step, 0), self.period_ns))
        self.get_logger().info(f"reference '{self.run.reference.kind}' over "
                               f"{self.run.duration:g} s ({len(self.theta_ref)} samples)")

    def _on_joint_state(self, data: bytes, info=None) -> None:
        if not self.joint_source.takes(info):
            return      # another publisher's (refused, named)
        msg = self.joint_input.decode(data, info)
        if msg is None:
            return      # dropped (malformed): the simulator re-publishes the step
        sec, nsec = msg.header_stamp_sec, msg.header_stamp_nanosec
        k = topics.step_of_stamp(sec, nsec, self.period_ns)
        if len(msg.position) != 3 or len(msg.velocity) != 3:
            self.get_logger().error(f"/joint_states step {k}: expected 3 positions and velocities, "
                                    f"got {len(msg.position)} and {len(msg.velocity)}")
            return
        if not 0 <= k < len(self.theta_ref):
            self.get_logger().warning(f"/joint_states step {k} is outside the reference "
                                      f"(0..{len(self.theta_ref) - 1}); holding the last sample",
                                      throttle_duration_sec=5.0)
            k_ref = min(max(k, 0), len(self.theta_ref) - 1)
        else:
            k_ref = k
        if not self.ready:
            self.ready = all(p.get_subscription_count() >= self.wait_for_subscribers
                             for p in self.error_pubs)
            if not self.ready:
                return  # the simulator re-publishes this step until it is answered
        self.samples += 1
        new_step = k > self.last_step
        if new_step:
            self.last_step = k
        e, edot = self.e, self.edot
        for i in range(3):
            e[i], edot[i] = tracking_error(self.theta_ref[k_ref, i], self.thetadot_ref[k_ref, i],
                                           msg.position[i], msg.velocity[i])
        code, limb = first_violation(e, edot, self.error_bound)
        if code != FAIL_NONE:
            self._publish_verdict(k, Time(sec=sec, nanosec=nsec), code, limb)
            return
        theta_ref, thetadot_ref = self.theta_ref[k_ref], self.thetadot_ref[k_ref]
        if new_step:
            self.follow_server.on_step(k, theta_ref, thetadot_ref, msg.position, msg.velocity)
        for i, pub in enumerate(self.error_pubs):
            pub.publish(self.error_codec.encode(
                sec, nsec, self.error_frames[i], k, i + 1, e[i], edot[i], theta_ref[i],
                thetadot_ref[i], msg.position[i], msg.velocity[i]))
        if self.reference_pub.get_subscription_count():
            M = self.M_ref[k_ref]
            self.reference_pub.publish(self.reference_codec.encode(
                sec, nsec, topics.BASE_FRAME, M[0], M[1], M[2]))

    def follow(self, path: JointPath, publisher: str) -> None:
        """Follow `path` from its first step on (`model.joint_path`; raises JointPathRejected
        or WorkspaceError, the reference unchanged, for one the rig cannot take)."""
        self._take(followed_reference(self.rig.vector(), path, self.run.period, self.t_ref,
                                      self.theta_ref, self.thetadot_ref, self.M_ref),
                   f"{topics.REFERENCE_JOINT_TRAJECTORY} from {publisher}: "
                   f"{path.times.size} points, followed")

    def hold(self, publisher: str) -> None:
        """Hold the reference angles from the next step on (rates 0)."""
        first = min(self.last_step + 1, len(self.theta_ref) - 1)
        self.follow(JointPath(first * self.run.period, np.zeros(1),
                              self.theta_ref[first][None, :].copy()), publisher)

    def move_along(self, points, times, start: float, publisher: str) -> None:
        """Move the platform centre through `points` [m] reached `times` [s] after `start`."""
        end = points[-1]
        self._take(moved_along(self.rig.vector(), points, times, start, self.run.period,
                               self.t_ref, self.theta_ref, self.thetadot_ref, self.M_ref),
                   f"platform move from {publisher}: {len(times)} point(s), to ({end[0]:.6g}, "
                   f"{end[1]:.6g}, {end[2]:.6g}) m at {times[-1]:g} s")

    def _take(self, rows, what: str) -> None:
        self.theta_ref, self.thetadot_ref, self.M_ref, first = rows
        self.get_logger().info(f"{what} from step {first} (t = {first * self.run.period:.6g} s)")

    def in_run(self) -> bool:
        return self.samples > 0

    def warm_up(self) -> None:
        """Compile the error kernels before any endpoint exists (seconds from a cold cache)."""
        tracking_error(0.0, 0.0, 0.0, 0.0)
        first_violation(self.e, self.edot, self.error_bound)

    def _stop_run(self, reason: str) -> None:
        """Have the simulator end the run with `reason` (a stream of bad states)."""
        self.status_pub.publish(stop_request(self.last_step, self.period_ns, reason))

    def _check_simulator(self) -> None:
        """The simulator gone mid-run (nothing publishes /joint_states, and it never sent the
        run's final status: another node's does not count): say so, latch "failed" at the last
        step seen, and stop."""
        if self.done or self.run_end.ended or self.samples == 0 or self.verdict is not None:
            return
        if self.count_publishers(topics.JOINT_STATES):
            return
        k = max(self.last_step, 0)
        states = self.resolve_topic_name(topics.JOINT_STATES)
        reason = (f"the simulator is gone: nothing publishes {states} since step "
                  f"{k} (t = {k * self.run.period:.3f} s) and it never said the run ended "
                  f"(killed?); the run was cut there")
        status = RunStatus(state=topics.RUN_FAILED, step=k, limb=0, reason=reason)
        status.header.stamp.sec, status.header.stamp.nanosec = topics.stamp_of_step(
            k, self.period_ns)
        status.header.frame_id = topics.BASE_FRAME
        self.status_pub.publish(status)
        self.get_logger().error(reason)
        self.exit_code = 1
        self.done.set()

    def _publish_verdict(self, k: int, stamp, code: int, limb: int) -> None:
        """Answer step k with the run's end: "unstable" on /run/status (the runner's text)."""
        if self.verdict is None or self.verdict.step != k:
            reason = failure_message(code, limb, k * self.run.period, self.run.error_bound_deg)
            self.verdict = RunStatus(state=topics.RUN_UNSTABLE, step=k, limb=limb, reason=reason)
            self.verdict.header.stamp = stamp
            self.verdict.header.frame_id = topics.BASE_FRAME
            self.get_logger().error(f"step {k}: {reason}; the run stops here")
        self.status_pub.publish(self.verdict)


    # ------------------------------------------------------------------------ process
    def end_latches(self) -> Sequence[Latch]:
        return (self.done, self.run_end.ended)

    def after_spin(self, executor: Executor, stop: StopSignal) -> int:
        """Stopped by itself (the simulator gone): its verdict reaches the readers first; by
        the simulator's final status (`run_end`): its last errors reach a recorder, exit 0."""
        if self.done:
            self.status_pub.wait_for_all_acked(Duration(seconds=2.0))
            return self.exit_code
        self.run_end.wait_for_readers([*self.error_pubs, self.reference_pub, self.status_pub])
        return 0


def main(args=None) -> int:
    """`ros2 run maryland_sim trajectory_node`; bad input ends with one line and exit 2."""
    return run_node("trajectory_node", TrajectoryNode, args,
                    bad_input=(ConfigError, WorkspaceError), usage=NodeUsage(
        __doc__, lambda: {**flatten(Rig(), "rig"), **flatten(Run(), "run"),
                          **flatten(TrajectoryOptions(), "")},
        subscribes=[topics.CLOCK, topics.JOINT_STATES, topics.RUN_STATUS,
                    topics.REFERENCE_JOINT_TRAJECTORY, topics.REFERENCE_PLATFORM_TARGET,
                    topics.REFERENCE_PLATFORM_PATH],
        publishes=[*(topics.limb_error(i) for i in topics.LIMBS), topics.PLATFORM_REFERENCE,
                   topics.RUN_STATUS, DIAGNOSTICS]))


if __name__ == "__main__":
    sys.exit(main())
