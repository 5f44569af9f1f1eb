"""sim_node: integrates the manipulator and its motors, publishes /clock and the joint states.

Lockstep (default, DESIGN.md): at step k it publishes /clock t_k, /joint_states and
/platform/position for t_k, waits for the three /limb{i}/command stamped k, integrates
[t_k, t_k+1] with them held, and goes to step k+1. While it waits it re-publishes step k every
`resend_period` seconds of wall time (the other nodes answer a repeated step from their cache, so
a message lost to a late discovery costs nothing); after `command_timeout` it stops with an error
naming the silent limbs. Free-running (`lockstep: false`) steps on a wall-clock timer, holds the
newest command of each limb, counts late and missing ones, and falls back to 0 V after the timeout.

Free-running, precisely: `nodes/sim/free_running.py`; its counts are the stepping's
`command_stats` (a CommandStats) and end the final log line. The parts: one `LimbInbox` per limb
(`nodes/sim/inbox.py`), the stepping strategy (`nodes/sim/lockstep.py`,
`nodes/sim/free_running.py`) and the `GraphMonitor` (`nodes/sim/monitor.py`); this node wires
them to rclpy.

How the run goes and how it ended is latched on /run/status (maryland_msgs/RunStatus: running
from step 0 on, then completed, unstable, failed or interrupted, the step, the reason), so the
bag of the run says it. An unstable run is stopped
by the trajectory node, which computes the errors: it answers step k with the verdict "unstable"
on /run/status instead of errors (the offline runner's error-bound rule and failure text); the
simulator takes it for the step it is at, stops there, publishes the verdict as the run's status
and exits non-zero.

Faults (README, "What happens when..."): a command it cannot apply (`loop.step.command_fault`:
a wrong limb field, a non-finite voltage; or, lockstep, a step ahead of the rig) is rejected,
counted (`rejected`) and warned about; lockstep then waits for a valid command of the step, so
one mistaken message costs nothing and a stream of them ends the run as a silent controller
would, naming the rejection. A voltage beyond +/- V_max is applied clipped and counted
(`clipped`). Twice a second, on the timer, it looks at the graph: a second publisher of a
command topic stops the run naming them (two different commands for one step stop it at
once), a second /clock publisher and a QoS that cannot match are named, a recorder that goes
away is said and noted in the final status (`notes`). A limb that has never answered is still
starting and gets `startup_timeout`; on a timeout the reason names what it can tell: a rejected
command, another step answered, a /joint_states reader that did not take the step (the
trajectory node gone), a publisher gone, a QoS mismatch, or a dead or silent controller. The
final status reason of a completed run carries the counts (and, free-running, the freshness
summary the analysis reads). Free-running, it warns as it runs when fewer than `fresh_warning`
of a second's limb-steps had a fresh command.

What it applied is recorded per step on run/applied_commands (maryland_msgs/AppliedCommands,
while something subscribes): the voltage each motor got, whether it was the step's command, an
older one held or the 0 V fallback, and the node that published it (each command's publisher
gid, from its message info, named through the graph). A command of a limb from another
publisher than the one before, while that one still publishes, stops the run before it is
applied.

Once a second of wall time it reports its health on /diagnostics (`nodes/sim/health.py`: the
step rate, per limb a stale command, rejected and clipped commands, the fresh share).

The node is the only source of /clock; its own timers run on the steady (wall) clock whatever
`use_sim_time` says, so a `use_sim_time:=true` given to every node cannot stall it.
"""

from __future__ import annotations

import sys
import time
from functools import partial
from typing import Callable, Sequence

import numpy as np
from geometry_msgs.msg import PointStamped
from rclpy.executors import Executor
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

from maryland_msgs.msg import AppliedCommands, LimbCommand, RunStatus
from maryland_sim.base import topics
from maryland_sim.base.config import Rig, Run, build, build_section, check_sampling, flatten
from maryland_sim.base.node_config import SimOptions
from maryland_sim.loop.rig_io import RigIO
from maryland_sim.model.plant import Plant, PlantFailure
from maryland_sim.nodes.sim.free_running import FreeRunningStepping
from maryland_sim.nodes.sim.health import SimHealth
from maryland_sim.nodes.sim.inbox import SOURCE_FALLBACK
from maryland_sim.nodes.sim.lockstep import LockstepStepping
from maryland_sim.nodes.sim.monitor import GraphMonitor
from maryland_sim.ros.cdr import DropCounter, MessageCodec
from maryland_sim.ros.diagnostics import DIAGNOSTICS, DiagnosticsPublisher
from maryland_sim.ros.parameters import adopt_schema, read_table
from maryland_sim.ros.process import NodeUsage, RigNode, run_node
from maryland_sim.ros.qos import (
    CLOCK_QOS,
    STATUS_QOS,
    STATUS_READER_QOS,
    lean_publisher_events,
    lean_subscription_events,
    lockstep_qos,
)
from maryland_sim.ros.raw_input import PublisherNames, RawInput
from maryland_sim.ros.rclpy_compat import WithMessageInfo, publisher_gid
from maryland_sim.ros.spinning import Latch, StopSignal, create_steady_timer, spin_until
from maryland_sim.ros.status_writers import CONTROLLER, TRAJECTORY, StatusWriters

#: Wall seconds a failed run waits for its last messages to be acknowledged (a dead reader
#: never acknowledges; a completed run waits up to 10 s for a recorder).
FAILED_ACK_WAIT = 2.0


class SimNode(RigNode):
    """The simulated rig: plant and motors stepped in lockstep with the controllers."""

    SIM_TIME = False     # the only source of /clock: its timers run on the steady clock

    def __init__(self, node_name: str = "sim", *, defaults=None, **kwargs):
        """`node_name`: the node's name (a `-r __node:=` remap wins); `defaults`: other defaults
        of the node's own parameters (a recording rig's), beneath what files and -p give."""
        super().__init__(node_name, **kwargs)
        self.table = {**flatten(Rig(), "rig"), **flatten(Run(), "run"), **flatten(SimOptions(), "")}
        adopt_schema(self, self.table, read_only=self.table, defaults=defaults)
        values = read_table(self, self.table)
        self.rig = build_section(values, "rig")
        self.run = build_section(values, "run")
        check_sampling(self.rig, self.run)
        self.options = build(SimOptions, {k: v for k, v in values.items() if "." not in k}, "")
        self.lockstep = self.options.lockstep

        self.plant = Plant(self.rig, self.run)
        self.plant.reset()
        self.rig_io = RigIO(self.rig, self.run)    # the joint drivers and motor drives
        self.warm_up()
        self.v_max = self.rig.motor.V_max
        self.period_ns = int(round(self.run.period * 1e9))
        self.steps = self.run.steps
        self.run_over = Latch()                  # set when the run completes, fails or stops
        self.exit_code = 0
        self.failure: str | None = None
        self.status: RunStatus | None = None      # how the run ended, once it has
        self.announced = False                    # "running" latched (step 0 went out)
        #: called with (k, the true state x at t_k) before step k is integrated (`integrate`)
        self.step_hooks: list[Callable[[int, np.ndarray], None]] = []
        self._create_endpoints()
        self.monitor = GraphMonitor(self, self.joint_pub, self.command_subs, self.options,
                                    self.run.period)
        strategy = LockstepStepping if self.lockstep else FreeRunningStepping
        self.stepping = strategy(self.options, self.run, self.v_max, self, self.monitor,
                                 self.get_logger())
        period = min(self.options.resend_period, 0.05) if self.lockstep else self.run.period
        self.timer = create_steady_timer(self, period, self._on_timer)
        self.health = SimHealth(self.stepping, self.lockstep)
        self.diagnostics = DiagnosticsPublisher(
            self, lambda: self.health.reports(self.stepping.clock(), self.failure),
            lambda: topics.stamp_of_step(self.k, self.period_ns))
        self.get_logger().info(
            f"{'lockstep' if self.lockstep else 'free-running'} run of {self.steps} steps at "
            f"T = {self.run.period * 1e3:g} ms, disturbance {self.run.disturbance.amplitude:g} N m "
            f"on limb {self.run.disturbance.limb}")

    def _create_endpoints(self) -> None:
        """The run's status, the step's publishers (as CDR bytes) and the command subscriptions."""
        self.status_pub = self.create_publisher(RunStatus, topics.RUN_STATUS, STATUS_QOS)
        self.status_sub = self.create_subscription(RunStatus, topics.RUN_STATUS,
                                                   WithMessageInfo(self._on_status),
                                                   STATUS_READER_QOS)
        self.clock_pub = self.create_publisher(Clock, topics.CLOCK, CLOCK_QOS,
                                               event_callbacks=lean_publisher_events())
        qos = lockstep_qos(self.lockstep)
        self.joint_pub = self.create_publisher(JointState, topics.JOINT_STATES, qos,
                                               event_callbacks=lean_publisher_events())
        # the ground truth, with the QoS of the joint states it stands beside
        self.true_joint_pub = self.create_publisher(JointState, topics.TRUE_JOINT_STATES, qos,
                                                    event_callbacks=lean_publisher_events())
        self.platform_pub = self.create_publisher(PointStamped, topics.PLATFORM_POSITION, qos,
                                                  event_callbacks=lean_publisher_events())
        # the step's messages go as their CDR bytes (`ros.cdr`: rclpy's message objects cost
        # more than the rest of the step)
        self.clock_codec = MessageCodec(Clock)
        self.joint_codec = MessageCodec(JointState)
        self.platform_codec = MessageCodec(PointStamped)
        self.command_codec = MessageCodec(LimbCommand)
        drops, names = DropCounter(), PublisherNames(self)
        # who may stop the run: the trajectory node (its verdict, a stop request), a
        # controller (a stop request); another node's status is named and ignored
        self.status_writers = StatusWriters(self, (TRAJECTORY, CONTROLLER), names=names)
        self.command_inputs = [RawInput(self, topics.limb_command(i), self.command_codec,
                                        on_stream=self.fail, drops=drops, names=names)
                               for i in topics.LIMBS]
        self.applied_pub = self.create_publisher(AppliedCommands, topics.APPLIED_COMMANDS, qos,
                                                 event_callbacks=lean_publisher_events())
        self.applied_msg = AppliedCommands()
        self.applied_msg.header.frame_id = topics.BASE_FRAME
        # (the message info carries the publisher's gid: whose command each one is)
        self.command_subs = [
            self.create_subscription(LimbCommand, topics.limb_command(i),
                                     WithMessageInfo(partial(self._on_command, i)), qos,
                                     raw=True, event_callbacks=lean_subscription_events())
            for i in topics.LIMBS]

    def warm_up(self) -> None:
        """Compile the plant's kernels before any endpoint exists (a cold numba cache takes
        seconds): a node still compiling is not yet in the graph, never one that is silent."""
        scratch = Plant(self.rig, self.run)
        scratch.step(np.zeros(3))
        scratch.platform_position()
        scratch.joint_torques()
        io = RigIO(self.rig, self.run)
        io.sense(0, scratch.state)
        io.actuate(np.zeros(3))

    # -------------------------------------------------------------------------------- state
    @property
    def finished(self) -> bool:
        """The run is over (completed, failed or interrupted): no step is taken any more."""
        return self.run_over.is_set

    @property
    def k(self) -> int:
        """The current step: published, not yet integrated."""
        return self.stepping.k

    @property
    def started(self) -> bool:
        """Step 0 went out."""
        return self.stepping.started

    def in_run(self) -> bool:
        return self.started

    @property
    def rejected(self) -> list[int]:
        """Commands rejected per limb 1, 2, 3."""
        return [inbox.rejected for inbox in self.stepping.inboxes]

    @property
    def clipped(self) -> list[int]:
        """Commands beyond +/- V_max (applied clipped) per limb 1, 2, 3."""
        return [inbox.clipped for inbox in self.stepping.inboxes]

    @property
    def notes(self) -> list[str]:
        """Faults the final status reason carries (a recorder gone)."""
        return self.monitor.notes

    # -------------------------------------------------------------------------------- input
    def _on_command(self, limb: int, data: bytes, info=None) -> None:
        if self.finished:
            return
        msg = self.command_inputs[limb - 1].decode(data, info)
        if msg is None:
            return                 # dropped (malformed): the step waits for a valid one
        self.stepping.on_command(limb, msg.limb, msg.step, msg.voltage, publisher_gid(info))

    def _on_timer(self) -> None:
        """The wall-clock timer: the graph check when due, then the stepping's tick."""
        if self.finished:
            return
        if not self.started and not self.name_guard.check():
            return                 # another node is named like it: step 0 never goes out
        now = time.monotonic()
        if self.monitor.due(now):
            failure = self.monitor.check(self.stepping.k, self.stepping.started)
            if failure is not None:
                self.fail(*failure)
                return
        self.stepping.on_timer(now)

    def _on_status(self, msg: RunStatus, info=None) -> None:
        """The trajectory node's verdict "unstable" for a step the stepping takes it for
        (lockstep: the step it is at; free-running: any step up to it): the run stops there.
        A request to stop ("failed": `raw_input.stop_request`, a hostile or broken peer it
        named) of the trajectory node or a controller, for the step the simulator is at or the
        one before: the run stops at its current step with that reason. Another writer's
        status is named in a warning and ignored (`status_writers`)."""
        if self.finished or msg.state not in (topics.RUN_UNSTABLE, topics.RUN_FAILED):
            return
        roles = (TRAJECTORY,) if msg.state == topics.RUN_UNSTABLE else (TRAJECTORY, CONTROLLER)
        self.status_writers.sort(msg, publisher_gid(info), self._take_status, roles)

    def _take_status(self, msg: RunStatus, role: str) -> None:
        if self.finished:
            return
        step = int(msg.step)
        if msg.state == topics.RUN_UNSTABLE:
            if self.stepping.takes_verdict(step):
                self._fail(msg.reason, topics.RUN_UNSTABLE, int(msg.limb), step)
        elif self.started and (self.stepping.takes_verdict(step)
                               or self.stepping.takes_verdict(step + 1)):
            self._fail(msg.reason)

    # -------------------------------------------------------------------------------- output
    def publish_state(self) -> None:
        """Publish /clock, /joint_states and /platform/position for the current step k.

        /platform/position goes out only while something subscribes to it."""
        try:
            M = self.plant.platform_position()
        except PlantFailure as exc:  # not raised out of a callback: that would end the spin
            self._plant_failed(exc)
            return
        if not self.announced:
            self.announced = True
            self.status_pub.publish(self._status(
                topics.RUN_RUNNING, self.k, 0, f"{self.steps} steps at T = {self.run.period:g} s"))
        sec, nsec = topics.stamp_of_step(self.k, self.period_ns)
        self.clock_pub.publish(self.clock_codec.encode(sec, nsec))
        x = self.plant.state
        effort = self.plant.joint_torques()
        angle, rate = self.rig_io.sense(self.k, x)
        self.joint_pub.publish(self.joint_codec.encode(
            sec, nsec, topics.BASE_FRAME, topics.JOINT_NAMES, angle, rate, effort))
        if self.true_joint_pub.get_subscription_count():
            self.true_joint_pub.publish(self.joint_codec.encode(
                sec, nsec, topics.BASE_FRAME, topics.JOINT_NAMES, x[0:3], x[3:6], effort))
        if self.platform_pub.get_subscription_count():
            self.platform_pub.publish(self.platform_codec.encode(
                sec, nsec, topics.BASE_FRAME, M[0], M[1], M[2]))

    def integrate(self, u: np.ndarray) -> bool:
        """Integrate [t_k, t_k+1] with the commands `u` [V] through the drives (`RigIO`: the
        commands d steps old at the PWM's resolution) held; record what was applied."""
        for hook in self.step_hooks:
            hook(self.k, self.plant.state)
        driven = self.rig_io.actuate(u)
        try:
            applied = self.plant.step(driven)
        except PlantFailure as exc:
            self._plant_failed(exc)
            return False
        if self.applied_pub.get_subscription_count():
            self._publish_applied(self.rig_io.delayed, applied)
        return True

    def complete(self) -> None:
        """The last step was integrated: latch "completed" with the counts."""
        wall = self.stepping.wall_time
        self.get_logger().info(
            f"run complete: {self.steps} steps in {wall:.2f} s wall "
            f"({self.steps / max(wall, 1e-9):.0f} steps/s), " + self.stepping.log_summary())
        self._end(topics.RUN_COMPLETED, f"{self.steps} steps" + self.stepping.reason_summary()
                  + self._fault_summary() + "".join(f"; {s}" for s in [self.rig_io.summary()]
                                                    if s))

    def _publish_applied(self, u: np.ndarray, applied: np.ndarray) -> None:
        """Publish what was applied over [t_k, t_k+1]: per limb the voltage the motor got
        (`applied`: the command u it comes from, clipped, at the PWM's resolution), how it came
        (command, held, fallback), the step its command answers and its publisher. With a delay
        of d samples the command is the one of step k - d; before the first arrives the motor
        holds 0 V (recorded as the fallback)."""
        m = self.applied_msg
        m.header.stamp.sec, m.header.stamp.nanosec = topics.stamp_of_step(self.k, self.period_ns)
        m.step = self.k
        m.voltage = applied
        m.clipped = (np.abs(u) > self.v_max).tolist() if not self.rig_io.ideal \
            else (applied != u).tolist()
        inboxes = self.stepping.inboxes
        d = self.rig_io.delay
        waiting = self.k < d                      # no command has reached the motors yet
        m.source = [SOURCE_FALLBACK if waiting else inbox.source for inbox in inboxes]
        m.command_step = [0 if waiting else max(inbox.source_step - d, 0) for inbox in inboxes]
        m.publisher = ["" if waiting or not inbox.source_gid else
                       self.monitor.publisher_name(limb, inbox.source_gid)
                       for limb, inbox in zip(topics.LIMBS, inboxes)]
        self.applied_pub.publish(m)

    def wait_until_received(self, timeout: float) -> bool:
        """Block until every subscriber has acknowledged what this node published (bounded)."""
        from rclpy.duration import Duration
        if self.exit_code:
            timeout = min(timeout, FAILED_ACK_WAIT)   # a dead peer would hold it to the bound
        bound = Duration(nanoseconds=int(timeout * 1e9))
        return all(pub.wait_for_all_acked(bound)
                   for pub in (self.joint_pub, self.true_joint_pub, self.platform_pub,
                               self.clock_pub, self.applied_pub, self.status_pub))

    # -------------------------------------------------------------------------------- the end
    def interrupt(self) -> None:
        """Stop stepping at once (Ctrl-C): the run ends at the current step, not as a failure."""
        if self.finished:
            return
        self._end(topics.RUN_INTERRUPTED, f"interrupted at t = {self.k * self.run.period:.3f} s")
        self.get_logger().info(f"interrupted at step {self.k} "
                               f"(t = {self.k * self.run.period:.3f} s)")

    def fail(self, why: str, limb: int = 0) -> None:
        """End the run as failed (`limb`: the culprit, 0 none)."""
        self._fail(why, limb=limb)

    def _fail(self, why: str, state: str = topics.RUN_FAILED, limb: int = 0,
              step: int | None = None) -> None:
        self.failure = why
        self.exit_code = 1
        self._end(state, why, limb, step)
        self.get_logger().error(why)

    def _plant_failed(self, exc: PlantFailure) -> None:
        """The state stopped being finite or the platform cannot be assembled: an unstable run,
        as the offline runner calls it."""
        self._fail(f"the plant failed at step {self.k} (t = {self.k * self.run.period:.3f} s): "
                   f"{exc}", topics.RUN_UNSTABLE)

    def _end(self, state: str, reason: str, limb: int = 0, step: int | None = None) -> None:
        """End the run at `step` (default: the current one): latch its status on /run/status
        and stop stepping."""
        self.status = self._status(state, self.k if step is None else step, limb, reason)
        self.run_over.set()
        if self.context.ok():
            self.status_pub.publish(self.status)

    def _status(self, state: str, step: int, limb: int, reason: str) -> RunStatus:
        """A /run/status message stamped with step `step`'s sim time."""
        status = RunStatus(state=state, step=step, limb=limb, reason=reason)
        status.header.stamp.sec, status.header.stamp.nanosec = topics.stamp_of_step(
            step, self.period_ns)
        status.header.frame_id = topics.BASE_FRAME
        return status

    def _fault_summary(self) -> str:
        """What went wrong without ending the run, for the final status reason ('' if nothing)."""
        parts = []
        if any(self.rejected):
            parts.append(f"rejected commands per limb 1/2/3: {self.rejected}")
        if any(self.clipped):
            parts.append(f"commands beyond +/- {self.v_max:g} V (applied clipped) per limb "
                         f"1/2/3: {self.clipped}")
        parts += self.notes
        return "".join(f"; {p}" for p in parts)

    # -------------------------------------------------------------------------------- process
    def end_latches(self) -> Sequence[Latch]:
        return (self.run_over,)

    def after_spin(self, executor: Executor, stop: StopSignal) -> int:
        """Interrupted: latch it. Otherwise stay up until Ctrl-C unless `exit_when_done` (or a
        failure), and let the last steps reach a recorder before this participant goes."""
        if stop:
            self.interrupt()
        if not (stop or self.options.exit_when_done or self.exit_code):
            spin_until(executor, stop, context=self.context)  # stays up until Ctrl-C
        if not stop:
            # the last steps must reach a recorder before this participant goes away
            self.wait_until_received(10.0)
        return self.exit_code


def main(args=None) -> int:
    """`ros2 run maryland_sim sim_node`: run the simulator until the run's end or Ctrl-C.

    Bad input (a params file, a -p value) ends with one line on stderr and exit 2."""
    return run_node("sim_node", SimNode, args, usage=NodeUsage(
        __doc__, lambda: {**flatten(Rig(), "rig"), **flatten(Run(), "run"),
                          **flatten(SimOptions(), "")},
        subscribes=[topics.limb_command(i) for i in topics.LIMBS],
        publishes=[topics.CLOCK, topics.JOINT_STATES, topics.PLATFORM_POSITION,
                   topics.RUN_STATUS, topics.APPLIED_COMMANDS, DIAGNOSTICS]))


if __name__ == "__main__":
    sys.exit(main())
