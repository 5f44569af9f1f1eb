"""The maryland_msgs/action/RunExperiment action on `run_experiment`: how another system runs
an experiment on a serving rig (`rig -p serve:=true`; `nodes/experiment_server.py` runs them).

- A goal is checked and its run's nodes are built as it comes (`prepare(goal)`, which raises
  ConfigError naming the goal's field and the key, or WorkspaceError for a reference the rig
  cannot reach). A goal that cannot be run is rejected with a warning saying why, in the
  schema's one line; so is a goal sent while another one is accepted or running: one run at a
  time, nothing is queued (a client sends the next goal once it has the result).
- An accepted goal waits for the serving loop to `take` it; while its run goes, `feedback`
  sends the step, its sim time and the running SSE per limb.
- A cancel of the running goal calls `cancel()` (the simulator stops at the step it is at:
  `interrupted`); the goal then ends canceled.
- `finish` gives the goal its result: the run's final status (state, step, limb, reason), the
  SSE per limb and the bag's folder. A goal whose run completed or went unstable succeeds (the
  experiment was made; its verdict is the result's state), one canceled ends canceled, and one
  whose run failed or was interrupted otherwise (the rig stopped) is aborted.
"""

from __future__ import annotations

from typing import Any, Callable, Sequence

from rclpy.action import ActionServer, CancelResponse, GoalResponse
from rclpy.node import Node
from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    QoSProfile,
    ReliabilityPolicy,
    qos_profile_action_status_default,
    qos_profile_services_default,
)
from rclpy.task import Future

from maryland_msgs.action import RunExperiment
from maryland_msgs.msg import RunStatus
from maryland_sim.base import topics
from maryland_sim.base.experiment import ExperimentGoal
from maryland_sim.ros.spinning import Latch

#: The action's name, relative to the serving rig's namespace.
RUN_EXPERIMENT = "run_experiment"
#: The feedback's QoS: reliable, volatile, keep-last 10 (rclpy's default for actions, stated).
FEEDBACK_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                          reliability=ReliabilityPolicy.RELIABLE,
                          durability=DurabilityPolicy.VOLATILE)
#: Seconds a goal's result is kept for a client that asks for it late.
RESULT_KEPT_SEC = 300
#: The result states whose goal succeeds: the run was made, its verdict is the result's.
SUCCEEDING = (topics.RUN_COMPLETED, topics.RUN_UNSTABLE)


class Job:
    """An accepted goal: its handle, the prepared run (what `prepare` returned) and, once the
    run has ended, its result."""

    def __init__(self, handle, run: Any):
        self.handle, self.run = handle, run
        self.result: RunExperiment.Result | None = None
        self.done: Future[None] = Future()     # the result is there
        self.returned = Latch()                # the goal has its terminal state and result

    @property
    def goal_id(self) -> str:
        return bytes(self.handle.goal_id.uuid).hex()[:8]


class ExperimentAction:
    """The RunExperiment server of `node` (the module doc). `prepare(goal)` checks an
    `ExperimentGoal` and builds its run (raising ConfigError or WorkspaceError); `cancel()`
    stops the running goal's run. `ready` is set when an accepted goal waits to be taken."""

    def __init__(self, node: Node, prepare: Callable[[ExperimentGoal], Any],
                 cancel: Callable[[], None]):
        self.node, self.prepare, self.cancel = node, prepare, cancel
        self.pending: Any = None                # the run of the goal being accepted
        self.waiting: Job | None = None         # accepted, not yet taken
        self.active: Job | None = None          # taken: its run goes on
        self.ready = Latch()
        self.server = ActionServer(
            node, RunExperiment, RUN_EXPERIMENT, execute_callback=self._execute,
            goal_callback=self._on_goal, handle_accepted_callback=self._on_accepted,
            cancel_callback=self._on_cancel,
            goal_service_qos_profile=qos_profile_services_default,
            result_service_qos_profile=qos_profile_services_default,
            cancel_service_qos_profile=qos_profile_services_default,
            feedback_pub_qos_profile=FEEDBACK_QOS,
            status_pub_qos_profile=qos_profile_action_status_default,
            result_timeout=RESULT_KEPT_SEC)

    @property
    def busy(self) -> bool:
        """Whether a goal is accepted and has no result yet."""
        return self.pending is not None or self.waiting is not None or self.active is not None

    # ------------------------------------------------------------------------ goals
    def _reject(self, why: str) -> GoalResponse:
        self.node.get_logger().warning(f"{RUN_EXPERIMENT}: goal rejected: {why}")
        return GoalResponse.REJECT

    def _on_goal(self, msg) -> GoalResponse:
        if self.busy:
            job = self.active or self.waiting
            return self._reject(f"a run goes on (goal {job.goal_id if job else '?'}); one goal "
                                f"at a time: send it once that one has its result")
        try:
            self.pending = self.prepare(ExperimentGoal.of(msg))
        except ValueError as exc:    # ConfigError, WorkspaceError: bad input, said in one line
            return self._reject(str(exc))
        return GoalResponse.ACCEPT

    def _on_accepted(self, handle) -> None:
        self.waiting = Job(handle, self.pending)
        self.pending = None
        self.node.get_logger().info(f"{RUN_EXPERIMENT}: goal {self.waiting.goal_id} accepted")
        handle.execute()
        self.ready.set()

    def take(self) -> Job:
        """The accepted goal, now running (`ready` is set; it is cleared)."""
        job, self.waiting = self.waiting, None
        assert job is not None
        self.active = job
        self.ready = Latch()
        return job

    def _on_cancel(self, handle) -> CancelResponse:
        job = self.active or self.waiting
        if job is None or job.handle is not handle:
            return CancelResponse.REJECT
        if job is self.active:
            self.cancel()
        return CancelResponse.ACCEPT

    async def _execute(self, handle) -> RunExperiment.Result:
        """Wait (without blocking the executor) for the run's result; end the goal with it."""
        job = self.active if self.active is not None and self.active.handle is handle \
            else self.waiting
        assert job is not None and job.handle is handle
        await job.done
        result = job.result
        assert result is not None
        if handle.is_cancel_requested:
            handle.canceled()
        elif result.state in SUCCEEDING:
            handle.succeed()
        else:
            handle.abort()
        job.returned.set()
        return result

    # ------------------------------------------------------------------------ the run
    def feedback(self, job: Job, step: int, sim_time: float, sse: Sequence[float]) -> None:
        """Step `step` [sim time s] of the job's run was integrated; `sse` [rad^2] per limb."""
        job.handle.publish_feedback(RunExperiment.Feedback(
            step=step, sim_time=sim_time, sse=[float(v) for v in sse]))

    def finish(self, job: Job, status: RunStatus | None, sse: Sequence[float], bag: str) -> None:
        """The job's run ended with `status` (None: it never ended on its own, e.g. its nodes
        could not start): its result; the action takes the next goal."""
        status = status or RunStatus(state=topics.RUN_FAILED, reason="the run did not start")
        job.result = RunExperiment.Result(state=status.state, step=status.step,
                                          limb=status.limb, reason=status.reason,
                                          sse=[float(v) for v in sse], bag=bag)
        if self.active is job:
            self.active = None
        self.node.get_logger().info(
            f"{RUN_EXPERIMENT}: goal {job.goal_id}: {status.state} at step {status.step}, "
            f"SSE per limb 1, 2, 3: {', '.join(f'{v:.6g}' for v in sse)} rad^2"
            + (f"; bag {bag}" if bag else ""))
        job.done.set_result(None)
