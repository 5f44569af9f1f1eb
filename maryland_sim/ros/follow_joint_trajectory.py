"""The `control_msgs/action/FollowJointTrajectory` action on `follow_joint_trajectory`, served by
the trajectory node as ros2_control's joint_trajectory_controller serves it, so MoveIt-style
clients can drive the rig.

- A goal's `trajectory` is taken as a JointTrajectory on `reference/joint_trajectory` is
  (`ros.reference_input`: the three actuated joints by name, from its stamp or the next step).
  A goal that cannot be followed (malformed, out of the workspace, near a singularity, a
  multi-DOF trajectory) is rejected, with a warning saying why. An accepted goal replaces the
  reference from its first step on, and replaces a goal still running (which is aborted).
- While it runs, every `FEEDBACK_EVERY` steps the feedback gives the desired, actual and error
  angles and rates of the step. A `path_tolerance` on a joint's position or velocity that is
  broken aborts the goal with PATH_TOLERANCE_VIOLATED, naming the joint and by how much.
- Once the trajectory's last point is due, the goal succeeds as soon as every joint is within
  its `goal_tolerance`, or aborts with GOAL_TOLERANCE_VIOLATED once `goal_time_tolerance` has
  passed too. Tolerances of 0 (or none given) are not checked.
- A cancel holds the reference where it is at the next step; the goal ends canceled.
- The run ending ends a goal still running (aborted, saying how the run ended).

Times are sim times and steps are the lockstep's, so with a stamp in the future a goal's outcome
does not depend on timing.
"""

from __future__ import annotations

from typing import Callable

import numpy as np
from control_msgs.action import FollowJointTrajectory
from rclpy.action import ActionServer, CancelResponse, GoalResponse
from rclpy.node import Node
from rclpy.task import Future
from trajectory_msgs.msg import JointTrajectoryPoint

from maryland_sim.base import topics
from maryland_sim.model.joint_path import JointPath, JointPathRejected
from maryland_sim.ros.reference_input import joint_path_of

#: Feedback is sent every this many steps of a running goal (10 ms at 1 kHz).
FEEDBACK_EVERY = 10
Result = FollowJointTrajectory.Result


def tolerances(specs, what: str) -> np.ndarray:
    """(3, 2) position [rad] and velocity [rad/s] tolerances per actuated joint from
    JointTolerance messages (0: not checked). Raises JointPathRejected for an unknown joint."""
    out = np.zeros((3, 2))
    for spec in specs:
        if spec.name not in topics.JOINT_NAMES:
            raise JointPathRejected(f"{what}: unknown joint {spec.name!r} (the joints are "
                                    f"{', '.join(topics.JOINT_NAMES)})")
        out[topics.JOINT_NAMES.index(spec.name)] = (max(spec.position, 0.0),
                                                    max(spec.velocity, 0.0))
    return out


def broken(tol: np.ndarray, error: np.ndarray, rate_error: np.ndarray) -> str:
    """Which joint breaks which tolerance and by how much ('' when none does)."""
    for i, name in enumerate(topics.JOINT_NAMES):
        for value, limit, what, unit in ((error[i], tol[i, 0], "position", "rad"),
                                         (rate_error[i], tol[i, 1], "velocity", "rad/s")):
            if limit > 0.0 and abs(value) > limit:
                return (f"{name}: {what} error {abs(value):.6g} {unit} beyond its tolerance "
                        f"{limit:g} {unit}")
    return ""


class _Goal:
    """A running goal: its handle, the path it follows, its tolerances and its outcome."""

    def __init__(self, handle, path: JointPath, goal):
        self.handle = handle
        self.path = path
        self.end = path.start + float(path.times[-1])
        self.path_tol = tolerances(goal.path_tolerance, "path_tolerance")
        self.goal_tol = tolerances(goal.goal_tolerance, "goal_tolerance")
        self.grace = topics.seconds_of(goal.goal_time_tolerance.sec,
                                        goal.goal_time_tolerance.nanosec)
        self.result: FollowJointTrajectory.Result | None = None
        self.outcome = ""                      # succeed | abort | canceled
        self.steps = 0
        self.wake: Future = Future()           # done at the goal's next step or its end

    def next_turn(self) -> None:
        """Wake the goal's execution (a step was answered, or the goal ended)."""
        woken, self.wake = self.wake, Future()
        woken.set_result(None)


class FollowJointTrajectoryServer:
    """The action server of `node` (the module doc). `follow(path, who)` applies a path (raises
    JointPathRejected or WorkspaceError); `hold(who)` holds the reference from the next step;
    `earliest()` is the sim time [s] of the next step the node answers."""

    def __init__(self, node: Node, follow: Callable[[JointPath, str], None],
                 hold: Callable[[str], None], earliest: Callable[[], float], period: float):
        self.node, self.follow, self.hold = node, follow, hold
        self.earliest, self.period = earliest, period
        self.active: _Goal | None = None
        self.pending: tuple[JointPath, object] | None = None
        self.server = ActionServer(node, FollowJointTrajectory, "follow_joint_trajectory",
                                   execute_callback=self._execute,
                                   goal_callback=self._on_goal,
                                   handle_accepted_callback=self._on_accepted,
                                   cancel_callback=lambda handle: CancelResponse.ACCEPT)

    # ------------------------------------------------------------------------ goals
    def _on_goal(self, goal) -> GoalResponse:
        """Accept a goal whose trajectory the rig can follow, applying it at once."""
        try:
            if goal.multi_dof_trajectory.points:
                raise JointPathRejected("a multi-DOF trajectory: the rig's joints are revolute "
                                        "(send the platform's path on reference/platform_path)")
            path = joint_path_of(goal.trajectory, self.earliest())
            tolerances(goal.path_tolerance, "path_tolerance")
            tolerances(goal.goal_tolerance, "goal_tolerance")
            self.follow(path, "a follow_joint_trajectory goal")
        except ValueError as exc:            # JointPathRejected, WorkspaceError
            self.node.get_logger().warning(f"follow_joint_trajectory: goal rejected: {exc}")
            return GoalResponse.REJECT
        self.pending = (path, goal)
        return GoalResponse.ACCEPT

    def _on_accepted(self, handle) -> None:
        assert self.pending is not None
        path, goal = self.pending
        self.pending = None
        if self.active is not None:
            self._finish(self.active, "abort", Result.INVALID_GOAL,
                         "replaced by a newer goal")
        self.active = _Goal(handle, path, goal)
        handle.execute()

    async def _execute(self, handle) -> FollowJointTrajectory.Result:
        """Wait (without blocking the executor) until the steps end the goal."""
        goal = self.active
        assert goal is not None and goal.handle is handle
        while goal.result is None:
            if handle.is_cancel_requested:
                self.hold("a canceled follow_joint_trajectory goal")
                self._finish(goal, "canceled", Result.SUCCESSFUL, "canceled; holding")
                break
            await goal.wake
        return goal.result

    def _finish(self, goal: _Goal, outcome: str, code: int, words: str) -> None:
        goal.result = Result(error_code=code, error_string=words)
        goal.outcome = outcome
        if outcome == "succeed":
            goal.handle.succeed()
        elif outcome == "canceled":
            goal.handle.canceled()
        else:
            goal.handle.abort()
        if self.active is goal:
            self.active = None
        goal.next_turn()

    # ------------------------------------------------------------------------ steps
    def on_step(self, k: int, theta_ref, thetadot_ref, theta, thetadot) -> None:
        """Step k answered with these reference and measured angles [rad] and rates [rad/s]."""
        goal = self.active
        if goal is None or goal.result is not None:
            return
        t = k * self.period
        if t < goal.path.start:
            goal.next_turn()
            return
        goal.steps += 1
        error = np.asarray(theta_ref) - np.asarray(theta)
        rate_error = np.asarray(thetadot_ref) - np.asarray(thetadot)
        if goal.steps % FEEDBACK_EVERY == 1:
            goal.handle.publish_feedback(self._feedback(k, theta_ref, thetadot_ref, theta,
                                                        thetadot, error, rate_error))
        why = broken(goal.path_tol, error, rate_error)
        if why and t < goal.end:
            self._finish(goal, "abort", Result.PATH_TOLERANCE_VIOLATED, f"at t = {t:.6g} s: {why}")
        elif t >= goal.end:
            why = broken(goal.goal_tol, error, rate_error)
            if not why:
                self._finish(goal, "succeed", Result.SUCCESSFUL, "")
            elif t > goal.end + goal.grace:
                self._finish(goal, "abort", Result.GOAL_TOLERANCE_VIOLATED,
                             f"at t = {t:.6g} s: {why}")
        if goal.result is None:
            goal.next_turn()

    def _feedback(self, k, theta_ref, thetadot_ref, theta, thetadot, error, rate_error):
        fb = FollowJointTrajectory.Feedback(joint_names=list(topics.JOINT_NAMES))
        fb.header.stamp.sec, fb.header.stamp.nanosec = topics.stamp_of_step(
            k, int(round(self.period * 1e9)))
        fb.header.frame_id = topics.BASE_FRAME
        fb.desired = JointTrajectoryPoint(positions=[float(v) for v in theta_ref],
                                          velocities=[float(v) for v in thetadot_ref])
        fb.actual = JointTrajectoryPoint(positions=[float(v) for v in theta],
                                         velocities=[float(v) for v in thetadot])
        fb.error = JointTrajectoryPoint(positions=[float(v) for v in error],
                                        velocities=[float(v) for v in rate_error])
        t = k * self.period - (self.active.path.start if self.active else 0.0)
        fb.index = int(np.searchsorted(self.active.path.times, t)) if self.active else 0
        return fb

    def end_of_run(self, how: str) -> None:
        """The run ended (`how`): a goal still running is aborted."""
        if self.active is not None and self.active.result is None:
            self._finish(self.active, "abort", Result.INVALID_GOAL, f"the run ended: {how}")

