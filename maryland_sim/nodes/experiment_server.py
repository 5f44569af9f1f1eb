"""The serving rig (`rig --ros-args -p serve:=true`): one long-lived process that runs
experiment after experiment on request, over maryland_msgs/action/RunExperiment.

It spins the `/rig` parameter node, which serves `run_experiment` (`ros.experiment_action`),
and nothing else until a goal comes. A goal's run is built in this process as the composed
`rig` builds its one run (`rig.build_nodes`: sim, trajectory, the controllers of /rig's
`limbs`, a recorder when the goal records, the marker node), each node given the goal's values
over the process's own parameters (`base.experiment`), so a bad value rejects the goal in the
schema's words and the compiled kernels stay warm from one run to the next. The run's lifecycle:

1. goal: checked, its nodes built (not yet spun), accepted; a second goal meanwhile is rejected;
2. run: the nodes join the executor and the run goes as in `rig` (the simulator latches
   `running` on run/status at step 0 and its final status at the end); the score
   (`RunScore`: the true tracking error of every step integrated) gives the feedback;
3. end: completed, unstable or failed as in `rig`; a cancel interrupts the run at the step the
   simulator is at; the recorder drains and closes the bag; the nodes are destroyed;
4. result: the final status, the SSE per limb and the bag's folder; the next goal may come.

Ctrl-C (or SIGTERM) interrupts a run going on (its goal gets its result, `interrupted`), and the
process exits 0.
"""

from __future__ import annotations

import time
from typing import Sequence

import numpy as np
from rclpy.executors import Executor
from rclpy.node import Node
from rclpy.parameter import Parameter

from maryland_sim.base.experiment import ExperimentGoal, run_overrides
from maryland_sim.base.node_config import RigOptions
from maryland_sim.loop.step import tracking_error
from maryland_sim.nodes.recorder_node import RecorderNode
from maryland_sim.nodes.rig_nodes import build_nodes, destroy_nodes
from maryland_sim.ros.experiment_action import ExperimentAction, Job
from maryland_sim.ros.spinning import Latch, StopSignal, spin_until

#: Feedback is sent every this many steps of a run (0.1 s of sim time at 1 kHz).
FEEDBACK_EVERY = 100
#: Wall seconds the process spins, once stopped, for a goal's result to reach its client.
RESULT_DELIVERY_SEC = 1.0


class RunScore:
    """The running SSE [rad^2] per limb of one run, as the offline runner sums it: the true
    tracking error (the trajectory node's reference against the plant's true angles) of every
    step the simulator integrates, in step order. `report(k, sse)` is called every
    FEEDBACK_EVERY steps."""

    def __init__(self, trajectory, report):
        self.trajectory, self.report = trajectory, report
        self.sse = [0.0, 0.0, 0.0]
        self.steps = 0

    def on_step(self, k: int, x: np.ndarray) -> None:
        """Step k is integrated from the true state `x` at t_k."""
        theta_ref, thetadot_ref = self.trajectory.theta_ref, self.trajectory.thetadot_ref
        j = min(k, len(theta_ref) - 1)
        for i in range(3):
            e, _ = tracking_error(theta_ref[j, i], thetadot_ref[j, i], x[i], x[3 + i])
            self.sse[i] += e * e
        self.steps = k + 1
        if self.steps % FEEDBACK_EVERY == 0:
            self.report(k, list(self.sse))


class ExperimentRun:
    """One goal's run: its nodes (sim first, built at once, raising ConfigError or
    WorkspaceError for a goal that cannot run), its score and its bag."""

    def __init__(self, goal: ExperimentGoal, options: RigOptions, context=None):
        overrides = run_overrides(goal)
        self.nodes = build_nodes(
            record=overrides.record, context=context, limbs=options.limbs,
            overrides=lambda name: [Parameter(key, value=value)
                                    for key, value in overrides.node_values(name).items()])
        self.sim, self.trajectory = self.nodes[0], self.nodes[1]
        self.recorder = next((n for n in self.nodes if isinstance(n, RecorderNode)), None)
        self.score = RunScore(self.trajectory, lambda k, sse: None)
        self.sim.step_hooks.append(self.score.on_step)

    @property
    def bag(self) -> str:
        """The bag's folder ('' when the run records none)."""
        return str(self.recorder.output) if self.recorder is not None else ""

    def refusals(self) -> list[Latch]:
        return [node.name_guard.refused for node in self.nodes]


class ServingRig:
    """The `rig -p serve:=true` process (a `process.NodeProcess`: the module doc)."""

    def __init__(self, rig_node: Node, options: RigOptions, context=None):
        self.rig_node, self.options, self.context = rig_node, options, context
        self.action = ExperimentAction(rig_node, self._prepare, self._cancel)
        self.run: ExperimentRun | None = None       # the run going on
        self.interrupted_job: Job | None = None    # a goal a signal ended, to deliver
        rig_node.get_logger().info(
            f"serving maryland_msgs/action/RunExperiment on "
            f"{rig_node.resolve_topic_name('run_experiment')}, one run at a time")

    def _prepare(self, goal: ExperimentGoal) -> ExperimentRun:
        return ExperimentRun(goal, self.options, self.context)

    def _cancel(self) -> None:
        if self.run is not None:
            self.run.sim.interrupt()

    # ------------------------------------------------------------------------ NodeProcess
    def process_nodes(self) -> Sequence[Node]:
        return [self.rig_node]

    def warn(self, text: str) -> None:
        self.rig_node.get_logger().warning(text)

    def end_latches(self) -> Sequence[Latch]:
        return (self.action.ready,)

    def after_spin(self, executor: Executor, stop: StopSignal) -> int:
        """Run goal after goal until a signal; exit 0."""
        while not stop:
            if self.action.ready:
                self._run(executor, stop)
            else:
                spin_until(executor, stop, self.action.ready, context=self.rig_node.context)
        if self.interrupted_job is not None and self.interrupted_job.done.done():
            # the goal a signal interrupted: its result still has to reach its client (the
            # goal ends in a task of the executor, the answer goes out in another)
            deadline = time.monotonic() + RESULT_DELIVERY_SEC
            sent = None
            while time.monotonic() < deadline and self.rig_node.context.ok():
                executor.spin_once(timeout_sec=0.05)
                if self.interrupted_job.returned and sent is None:
                    sent = time.monotonic()
                if sent is not None and time.monotonic() - sent > 0.25:
                    break
        return 0

    def _run(self, executor: Executor, stop: StopSignal) -> None:
        """The accepted goal's run, from its nodes joining the executor to its result."""
        job = self.action.take()
        run: ExperimentRun = job.run
        self.run, self.interrupted_job = run, None
        run.score.report = lambda k, sse: self.action.feedback(
            job, k, k * run.sim.run.period, sse)
        try:
            for node in run.nodes:
                executor.add_node(node)
            refusals = run.refusals()
            spin_until(executor, stop, run.sim.run_over, *refusals,
                       context=self.rig_node.context)
            if stop:
                run.sim.interrupt()
                self.interrupted_job = job   # its result goes out before the process ends
            elif any(refusals) and not run.sim.finished:
                run.sim.fail("a node of the run found its name taken on the domain (its "
                             "error line names it)")
            for node in run.nodes:      # the last messages reach the recorder
                if hasattr(node, "drain"):
                    node.drain(executor)
        finally:
            self.run = None
            for node in run.nodes:
                executor.remove_node(node)
            self._settle(executor)
            destroy_nodes(run.nodes)
            self.action.finish(job, run.sim.status, run.score.sse, run.bag)

    def _settle(self, executor: Executor) -> None:
        """Spin until a task posted now has run. The EventsExecutor takes a node's removal at
        its next turn and runs the events before it in order, so after this none of the
        removed nodes' callbacks (their final run/status, say) can run on a destroyed node."""
        settled = Latch()
        executor.create_task(settled.set)
        spin_until(executor, settled, context=self.rig_node.context)

    def close(self) -> None:
        """A run still going on (a second signal) or a goal accepted and not yet run: its bag
        closed, its nodes destroyed."""
        waiting = self.action.waiting
        for run in (self.run, waiting.run if waiting is not None else None):
            if run is not None:
                destroy_nodes(run.nodes)
        self.run = None
        self.action.server.destroy()
