"""sim_node: integrates the manipulator and its motors, publishes /clock and the joint states.

Lockstep (default, DESIGN.md): at step k it publishes /clock t_k, /joint_states and
/platform/position for t_k, waits for the three /limb{i}/command stamped k, integrates
[t_k, t_k+1] with them held, and goes to step k+1. While it waits it re-publishes step k every
`resend_period` seconds of wall time (the other nodes answer a repeated step from their cache, so
a message lost to a late discovery costs nothing); after `command_timeout` it stops with an error
naming the silent limbs. Free-running (`lockstep: false`) steps on a wall-clock timer, holds the
newest command of each limb, counts late and missing ones, and falls back to 0 V after the timeout.

Free-running, precisely. Tick k+1 of the timer integrates [t_k, t_k+1] and publishes step k+1.
For each limb, the command answering step k (stamped k) is
  * fresh   if it was taken before tick k+1: it is applied over [t_k, t_k+1];
  * late    if it was taken after tick k+1 (it is then the newest command and held from then on);
  * missing if it never came during the run;
so fresh + late + missing = steps for every limb. And each step is integrated with, per limb,
  * the fresh command, or
  * held:     the newest older command, if one came within `command_timeout` before the tick, or
  * fallback: 0 V, if none came within `command_timeout` (or none yet at all);
so fresh + held + fallback = steps. The counts are `SimNode.command_stats` (a CommandStats) and
end the final log line. The start is a handshake: step 0 is published once the graph is there
(as in lockstep), and the ticks start once all three commands of step 0 are in; either wait
ends after `command_timeout`, the absent limbs then at 0 V. Steps per second count from there.

How the run ended is latched on /run/status (maryland_msgs/RunStatus: completed, unstable, failed
or interrupted, the step, the reason), so the bag of the run says it. An unstable run is stopped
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

The node is the only source of /clock; its own timers run on the steady (wall) clock whatever
`use_sim_time` says, so a `use_sim_time:=true` given to every node cannot stall it.
"""

from __future__ import annotations

import sys
import time
from functools import partial

import numpy as np
from geometry_msgs.msg import PointStamped
from maryland_msgs.msg import AppliedCommands, LimbCommand, RunStatus
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

from maryland_sim.base import topics
from maryland_sim.base.config import ConfigError, Rig, Run, build, build_section, flatten
from maryland_sim.base.node_config import SimOptions
from maryland_sim.loop.step import command_fault
from maryland_sim.model.plant import Plant, PlantFailure
from maryland_sim.ros.parameters import (NODE_KWARGS, adopt_schema, check_params_files, read_table,
                                         ros_init, params_file_warnings)
from maryland_sim.ros.cdr import MessageCodec
from maryland_sim.ros.qos import CLOCK_QOS, STATUS_QOS, lean_publisher_events, lean_subscription_events, lockstep_qos
from maryland_sim.ros.spinning import (Latch, StopSignal, WithMessageInfo, create_steady_timer,
                                      spin_node, spin_until)

#: Wall seconds between two looks at the graph (publishers, subscribers, QoS): off the 1 kHz path.
GRAPH_CHECK_PERIOD = 0.5
#: Wall seconds between two notes of what a waiting simulator waits for.
WAIT_NOTE_PERIOD = 5.0
#: Wall seconds a failed run waits for its last messages to be acknowledged (a dead reader
#: never acknowledges; a completed run waits up to 10 s for a recorder).
FAILED_ACK_WAIT = 2.0


def start_hint(limb: int) -> str:
    """How to start the controller of `limb`."""
    return (f"ros2 run maryland_sim controller_node --ros-args -r __node:=limb{limb}_controller "
            f"-p limb:={limb}")


#: The node name rmw gives an endpoint whose participant's discovery data has not come yet.
UNKNOWN_NODE_NAME = "_NODE_NAME_UNKNOWN_"


def endpoint_name(info) -> str:
    """Fully qualified node name of a TopicEndpointInfo."""
    ns = info.node_namespace.rstrip("/")
    return f"{ns}/{info.node_name}"

class CommandStats:
    """Free-running: per limb, how the command of each step came and what was applied (module
    doc). Every count is a list over limbs 1, 2, 3."""

    def __init__(self):
        self.steps = 0                  # steps integrated
        self.fresh = [0, 0, 0]          # command of step k taken before tick k+1
        self.late = [0, 0, 0]           # ... taken after it
        self.held = [0, 0, 0]           # step integrated with an older command
        self.fallback = [0, 0, 0]       # step integrated with 0 V (silent beyond the timeout)
        self.stale = [0, 0, 0]          # ignored: a repeat, or older than the command held
        self.ahead = [0, 0, 0]          # ignored: stamped with a step not yet published
        self.all_fresh = 0              # steps where all three commands were fresh
        self.overruns = 0               # ticks later than 1.5 periods after the previous one

    @property
    def missing(self) -> list[int]:
        """Commands of integrated steps that never came."""
        return [self.steps - fresh - late for fresh, late in zip(self.fresh, self.late)]

    @property
    def fresh_fraction(self) -> float:
        """Fraction of (limb, step) pairs with a fresh command."""
        return sum(self.fresh) / (3 * self.steps) if self.steps else 0.0

    @property
    def all_fresh_fraction(self) -> float:
        """Fraction of steps where every limb's command was fresh."""
        return self.all_fresh / self.steps if self.steps else 0.0

    def as_dict(self) -> dict:
        return {"steps": self.steps, "fresh": list(self.fresh), "late": list(self.late),
                "missing": self.missing, "held": list(self.held),
                "fallback": list(self.fallback), "stale": list(self.stale),
                "ahead": list(self.ahead), "all_fresh": self.all_fresh,
                "overruns": self.overruns}

    def summary(self) -> str:
        return (f"fresh {100 * self.fresh_fraction:.2f} % of limb-steps, all three fresh "
                f"{100 * self.all_fresh_fraction:.2f} % of steps; per limb 1/2/3: "
                f"fresh {self.fresh}, late {self.late}, missing {self.missing}, "
                f"held {self.held}, fallback to 0 V {self.fallback}, stale {self.stale}; "
                f"timer overruns {self.overruns}")


class SimNode(Node):
    """The simulated rig: plant and motors stepped in lockstep with the controllers."""

    def __init__(self, node_name: str = "sim", *, defaults=None, **kwargs):
        """`node_name`: the node's name (a `-r __node:=` remap wins); `defaults`: other defaults
        of the node's own parameters (a recording rig's), beneath what files and -p give."""
        super().__init__(node_name, **NODE_KWARGS, **kwargs)
        self.table = {**flatten(Rig(), "rig"), **flatten(Run(), "run"), **flatten(SimOptions(), "")}
        adopt_schema(self, self.table, read_only=self.table, defaults=defaults)
        values = read_table(self, self.table)
        self.rig = build_section(values, "rig")
        self.run = build_section(values, "run")
        opts = build(SimOptions, {k: v for k, v in values.items() if "." not in k}, "")
        self.lockstep = opts.lockstep
        self.command_timeout = opts.command_timeout
        self.startup_timeout = opts.startup_timeout
        self.resend_period = opts.resend_period
        self.exit_when_done = opts.exit_when_done
        self.wait_for_graph = opts.wait_for_graph
        self.wait_for_subscribers = opts.wait_for_subscribers
        self.sync_every = opts.sync_every
        self.fresh_warning = opts.fresh_warning

        self.plant = Plant(self.rig, self.run)
        self.plant.reset()
        self._compile_kernels()
        self.v_max = self.rig.motor.V_max
        self.period_ns = int(round(self.run.period * 1e9))
        self.steps = self.run.steps
        self.k = 0
        self.run_over = Latch()                  # set when the run completes, fails or stops
        self.exit_code = 0
        self.failure: str | None = None
        self.status: RunStatus | None = None      # how the run ended, once it has
        self.status_pub = self.create_publisher(RunStatus, topics.RUN_STATUS, STATUS_QOS)
        self.status_sub = self.create_subscription(RunStatus, topics.RUN_STATUS,
                                                   self._on_status, STATUS_QOS)

        self.clock_pub = self.create_publisher(Clock, topics.CLOCK, CLOCK_QOS,
            event_callbacks=lean_publisher_events())
        qos = lockstep_qos(self.lockstep)
        self.joint_pub = self.create_publisher(JointState, topics.JOINT_STATES, qos,
            event_callbacks=lean_publisher_events())
        self.platform_pub = self.create_publisher(PointStamped, topics.PLATFORM_POSITION, qos,
            event_callbacks=lean_publisher_events())
        # the step's messages go as their CDR bytes (`ros.cdr`: rclpy's message objects cost
        # more than the rest of the step)
        self.clock_codec = MessageCodec(Clock)
        self.joint_codec = MessageCodec(JointState)
        self.platform_codec = MessageCodec(PointStamped)
        self.command_codec = MessageCodec(LimbCommand)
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

        # per-limb command bookkeeping
        self.u = np.zeros(3)                     # voltages held over the current step
        self.u_prev = np.zeros(3)                # lockstep: those of the step before
        self.source = [AppliedCommands.SOURCE_FALLBACK] * 3   # how each voltage of u came
        self.source_gid = [b"", b"", b""]        # publisher gid of the command held in u
        self.source_step = [0, 0, 0]             # the step that command answers
        self.publisher_of: dict[bytes, str] = {}   # gid -> node name, from the graph
        self.have = [False, False, False]        # lockstep: command of step k received
        self.answered = [False, False, False]    # a valid command ever came (else: starting)
        self.rejected = [0, 0, 0]                # commands rejected (command_fault, step ahead)
        self.rejected_now: list = [None, None, None]  # lockstep: why step k's was rejected
        self.other_step: list = [None, None, None]    # lockstep: a step other than k answered
        self.clipped = [0, 0, 0]                 # commands beyond +/- V_max (applied clipped)
        self.notes: list[str] = []               # faults the final status reason carries
        self.next_graph_check = 0.0
        self.last_wait_note = time.monotonic()
        self.recorders: set[str] = set()         # nodes recording the commands, as last seen
        self.recorder_count = -1                 # subscribers of limb 1's commands, as last seen
        self.said: dict[str, str] = {}           # graph warnings given, by subject
        self.last_command_wall = [time.monotonic()] * 3
        self.last_command_step = [-1, -1, -1]
        self.stats = {"resends": 0, "duplicates": 0}     # lockstep
        self.command_stats = CommandStats()                  # free-running
        self.fresh = [False, False, False]       # free-running: command of step k taken
        self.window = (0, 0)                     # free-running: (steps, fresh) at the window start
        self.window_steps = max(1, int(round(1.0 / self.run.period)))   # a second of steps
        self.last_tick_wall = 0.0
        self.step_wall = time.monotonic()
        self.last_publish_wall = 0.0
        self.started = False
        self.priming = False                     # free-running: waiting for step 0's commands
        self.start_wall = time.monotonic()
        self.wall_time = 0.0

        if self.lockstep:
            self.watchdog = create_steady_timer(self, min(self.resend_period, 0.05),
                                                self._watchdog)
        else:
            self.tick = create_steady_timer(self, self.run.period, self._free_running_tick)
        self.get_logger().info(
            f"{'lockstep' if self.lockstep else 'free-running'} run of {self.steps} steps at "
            f"T = {self.run.period * 1e3:g} ms, disturbance {self.run.disturbance.amplitude:g} N m "
            f"on limb {self.run.disturbance.limb}")

    def _compile_kernels(self) -> None:
        """Compile the plant's kernels before any endpoint exists (a cold numba cache takes
        seconds): a node still compiling is not yet in the graph, never one that is silent."""
        scratch = Plant(self.rig, self.run)
        scratch.step(np.zeros(3))
        scratch.platform_position()
        scratch.joint_torques()

    @property
    def finished(self) -> bool:
        """The run is over (completed, failed or interrupted): no step is taken any more."""
        return self.run_over.is_set

    # -------------------------------------------------------------------------------- output
    def _publish_state(self) -> None:
        """Publish /clock, /joint_states and /platform/position for the current step k.

        /platform/position goes out only while something subscribes to it."""
        try:
            M = self.plant.platform_position()
        except PlantFailure as exc:  # not raised out of a callback: that would end the spin
            self._plant_failed(exc)
            return
        sec, nsec = topics.stamp_of_step(self.k, self.period_ns)
        self.clock_pub.publish(self.clock_codec.encode(sec, nsec))
        x = self.plant.state
        self.joint_pub.publish(self.joint_codec.encode(
            sec, nsec, topics.BASE_FRAME, topics.JOINT_NAMES, x[0:3], x[3:6],
            self.plant.joint_torques()))
        if self.platform_pub.get_subscription_count():
            self.platform_pub.publish(self.platform_codec.encode(
                sec, nsec, topics.BASE_FRAME, M[0], M[1], M[2]))
        self.last_publish_wall = time.monotonic()

    def _advance(self) -> None:
        """Integrate [t_k, t_k+1] with the held voltages and move to step k+1."""
        if self.lockstep:
            self.u_prev[:] = self.u
        try:
            applied = self.plant.step(self.u)
        except PlantFailure as exc:
            self._plant_failed(exc)
            return
        if self.applied_pub.get_subscription_count():
            self._publish_applied(applied)
        self.k += 1
        if self.k >= self.steps:
            # steps 0 .. steps-1 were published and answered; the run ends at t = duration
            self.wall_time = time.monotonic() - self.start_wall
            self.get_logger().info(
                f"run complete: {self.steps} steps in {self.wall_time:.2f} s wall "
                f"({self.steps / max(self.wall_time, 1e-9):.0f} steps/s), "
                + (f"{self.stats}" if self.lockstep else self.command_stats.summary()))
            reason = f"{self.steps} steps" + ("" if self.lockstep else
                                              f" free-running: {self.command_stats.summary()}")
            self._end(topics.RUN_COMPLETED, reason + self._fault_summary())
            return
        self.have = [False, False, False]
        if self.lockstep:
            self.rejected_now = [None, None, None]
            self.other_step = [None, None, None]
        if self.lockstep and self.sync_every and self.k % self.sync_every == 0:
            self.wait_until_received(self.command_timeout)
        self.step_wall = time.monotonic()
        self._publish_state()

    def _publish_applied(self, applied: np.ndarray) -> None:
        """Publish what was applied over [t_k, t_k+1]: per limb the voltage the plant applied
        (`applied`, its clipping of u), how it came (command, held, fallback), the step its
        command answers and its publisher."""
        m = self.applied_msg
        m.header.stamp.sec, m.header.stamp.nanosec = topics.stamp_of_step(self.k, self.period_ns)
        m.step = self.k
        m.voltage = applied
        m.clipped = (applied != self.u).tolist()
        m.source = list(self.source)
        m.command_step = list(self.source_step)
        m.publisher = [self._publisher_name(i, gid) if gid else ""
                       for i, gid in enumerate(self.source_gid)]
        self.applied_pub.publish(m)

    def _publisher_name(self, i: int, gid: bytes) -> str:
        """Node name of the publisher `gid` of limb i's command topic ('?' if the graph no
        longer knows it); the graph is asked only for a gid not seen before."""
        name = self.publisher_of.get(gid)
        if name is None:
            for info in self.get_publishers_info_by_topic(topics.limb_command(i + 1)):
                self.publisher_of[bytes(info.endpoint_gid)] = endpoint_name(info)
            name = self.publisher_of.setdefault(gid, "?")
        return name

    def _take_source(self, i: int, step: int, info) -> bool:
        """Note whose command limb i's voltage now is (the message info's publisher gid).
        A command from another publisher than the one before, while that one still publishes
        the topic, is a second source: the run stops before applying it (False)."""
        gid_info = info.get("publisher_gid") if info else None
        gid = bytes(gid_info["data"]) if gid_info else b""
        before = self.source_gid[i]
        if self.started and before and gid != before:
            self.publisher_of.pop(before, None)       # ask the graph who is there now
            old = self._publisher_name(i, before)
            new = self._publisher_name(i, gid)
            if old != "?":                            # the one before still publishes
                self._fail(f"the command of limb {i + 1} for step {step} came from {new}, "
                           f"those before from {old}: "
                           + self._two_publishers(i, sorted({old, new})), limb=i + 1)
                return False
        self.source_gid[i] = gid
        self.source_step[i] = step
        return True

    def wait_until_received(self, timeout: float) -> bool:
        """Block until every subscriber has acknowledged what this node published (bounded)."""
        from rclpy.duration import Duration
        if self.exit_code:
            timeout = min(timeout, FAILED_ACK_WAIT)   # a dead peer would hold it to the bound
        bound = Duration(nanoseconds=int(timeout * 1e9))
        return all(pub.wait_for_all_acked(bound)
                   for pub in (self.joint_pub, self.platform_pub, self.clock_pub,
                               self.applied_pub, self.status_pub))

    def interrupt(self) -> None:
        """Stop stepping at once (Ctrl-C): the run ends at the current step, not as a failure."""
        if self.finished:
            return
        self._end(topics.RUN_INTERRUPTED, f"interrupted at t = {self.k * self.run.period:.3f} s")
        self.get_logger().info(f"interrupted at step {self.k} "
                               f"(t = {self.k * self.run.period:.3f} s)")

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
        step = self.k if step is None else step
        self.status = RunStatus(state=state, step=step, limb=limb, reason=reason)
        sec, nsec = topics.stamp_of_step(step, self.period_ns)
        self.status.header.stamp.sec, self.status.header.stamp.nanosec = sec, nsec
        self.status.header.frame_id = topics.BASE_FRAME
        self.run_over.set()
        if self.context.ok():
            self.status_pub.publish(self.status)

    def _on_status(self, msg: RunStatus) -> None:
        """The trajectory node's verdict "unstable" for step k: the run stops at step k.

        Lockstep takes it only for the step the simulator is at (the step it cannot leave
        without commands; an older verdict is a stale one from another run); free-running
        takes it for any step up to the current one."""
        if self.finished or msg.state != topics.RUN_UNSTABLE:
            return
        if msg.step > self.k or (self.lockstep and (msg.step != self.k or not self.started)):
            return
        self._fail(msg.reason, topics.RUN_UNSTABLE, int(msg.limb), int(msg.step))

    # -------------------------------------------------------------------------------- faults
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

    def _reject(self, i: int, step: int, why: str) -> None:
        """A command that is not applied: counted, warned (throttled); lockstep waits on."""
        self.rejected[i] += 1
        if self.lockstep and step == self.k:
            self.rejected_now[i] = why
        then = ("the step waits for a valid command" if self.lockstep else
                "the command held stays applied")
        self.get_logger().warning(f"limb {i + 1}: rejected a command for step {step}: {why}; "
                                  f"{then}", throttle_duration_sec=2.0)

    def _say(self, subject: str, text: str, error: bool = False) -> None:
        """Log a graph finding once per subject and content (it is checked twice a second)."""
        if self.said.get(subject) == text:
            return
        self.said[subject] = text
        if error:   # (rclpy wants one severity per call site)
            self.get_logger().error(text)
        else:
            self.get_logger().warning(text)

    def _publisher_names(self, topic: str) -> list[str]:
        return sorted(endpoint_name(p) for p in self.get_publishers_info_by_topic(topic))

    def _qos_mismatch(self, i: int) -> str:
        """Why publishers of limb i's command topic do not match, or '' (they all match)."""
        sub = self.command_subs[i]
        topic = self.resolve_topic_name(topics.limb_command(i + 1))
        infos = self.get_publishers_info_by_topic(topic)
        if len(infos) <= sub.get_publisher_count():
            return ""
        mine = lockstep_qos(self.lockstep)
        offers = ", ".join(f"{endpoint_name(p)} offers {p.qos_profile.reliability.name}"
                           for p in infos)
        return (f"{topic}: {offers}; the simulator subscribes {mine.reliability.name} "
                f"{mine.durability.name}: an incompatible QoS, its commands never arrive "
                f"(publish RELIABLE, VOLATILE, KEEP_LAST as the rig does)")

    def _two_publishers(self, i: int, names: list[str]) -> str:
        topic = self.resolve_topic_name(topics.limb_command(i + 1))
        return (f"{len(names)} publishers on {topic} ({', '.join(names)}): the simulator cannot "
                f"tell whose command to apply; stop all but the controller of limb {i + 1}")

    def _check_graph(self) -> None:
        """Twice a second: more than one publisher of a command topic (the run stops) or of
        /clock (a warning), a QoS that cannot match, a recorder that went away.

        It counts endpoints first (a count is a tenth of the cost of the endpoint list, which
        builds a Python object per endpoint with its QoS) and lists them only where a count
        says something is wrong or the subscribers changed: the check runs on the executor
        that free-running ticks at 1 kHz."""
        step = f"step {self.k} (t = {self.k * self.run.period:.3f} s)"
        for i in range(3):
            topic = topics.limb_command(i + 1)
            publishers = self.count_publishers(topic)
            if publishers > 1:
                names = self._publisher_names(topic)
                if len(names) > 1:
                    if self.started:
                        self._fail(self._two_publishers(i, names) + f"; stopped at {step}",
                                   limb=i + 1)
                        return
                    self._say(f"publishers{i}", self._two_publishers(i, names))
            if publishers > self.command_subs[i].get_publisher_count():
                mismatch = self._qos_mismatch(i)
                if mismatch:
                    self._say(f"qos{i}", mismatch, error=True)
        if self.count_publishers(topics.CLOCK) > 1:
            clocks = [n for n in self._publisher_names(topics.CLOCK)
                      if n != self.get_fully_qualified_name()]
            if clocks:
                self._say("clock", f"{', '.join(clocks)} also publish(es) "
                                   f"{self.resolve_topic_name(topics.CLOCK)}: the nodes "
                                   f"on sim time follow two clocks (the lockstep goes by the "
                                   f"message stamps, so the run goes on); stop the other "
                                   f"publisher")
        subscribers = self.count_subscribers(topics.limb_command(1))
        if subscribers == self.recorder_count:
            return          # the same recorders as at the last look
        me = self.get_fully_qualified_name()
        recorders = {endpoint_name(s) for s in
                     self.get_subscriptions_info_by_topic(topics.limb_command(1))} - {me}
        if self.started:
            for gone in sorted(self.recorders - recorders):
                note = (f"recording stopped: {gone} no longer subscribes to the rig's topics "
                        f"at {step}; its bag ends there")
                self.notes.append(note)
                self.get_logger().error(note)
        self.recorders = recorders
        # a node's name comes with its participant's discovery data, which can arrive after its
        # endpoints: until every name is known, list them again at the next look
        known = not any(name.endswith(UNKNOWN_NODE_NAME) for name in recorders)
        self.recorder_count = subscribers if known else -1

    def _waiting_for(self) -> list[str]:
        """What the start of the run still waits for, each with how to start it."""
        missing, absent = [], []
        for i, sub in zip(topics.LIMBS, self.command_subs):
            names = self._publisher_names(topics.limb_command(i))
            mismatch = self._qos_mismatch(i - 1)
            if mismatch:
                missing.append(f"limb {i}: {mismatch}")
            elif len(names) > 1:
                missing.append(self._two_publishers(i - 1, names))
            elif sub.get_publisher_count() == 0:
                absent.append(i)
        if absent:
            missing.insert(0, f"no controller for limb {', '.join(map(str, absent))} (start "
                              f"each: {start_hint(absent[0]).replace(str(absent[0]), 'N')})")
        have = self.joint_pub.get_subscription_count()
        if have < self.wait_for_subscribers:
            missing.append(f"{have} of {self.wait_for_subscribers} subscriptions of "
                           f"{self.resolve_topic_name(topics.JOINT_STATES)} (start the trajectory node: ros2 run "
                           f"maryland_sim trajectory_node"
                           + ("; and the recorder: ros2 run maryland_sim recorder_node"
                              if self.wait_for_subscribers > 1 else "") + ")")
        return missing

    def _silence(self, timeout: float) -> str:
        """Why step k has no command from the limbs still missing: one reason per group."""
        from rclpy.duration import Duration
        k = self.k
        groups: dict[str, list[str]] = {}
        # DDS tells a killed peer only after its lease (seconds); a reader that did not take
        # step k tells it at once (after `timeout` every live reader has): the error stream
        # stopped before the controllers (killed between two limbs' errors, some limbs may have
        # answered step k)
        untaken = not self.joint_pub.wait_for_all_acked(Duration(nanoseconds=200_000_000))
        ns = self.get_namespace().rstrip("/")        # the limb topics as this rig names them
        for i in range(3):
            if self.have[i]:
                continue
            limb = i + 1
            if self.rejected_now[i]:
                why = f"its command for step {k} was rejected: {self.rejected_now[i]}"
            elif self.other_step[i] is not None:
                why = (f"it answers step {self.other_step[i]} instead of {k}: a command must "
                       f"carry the step of the error it answers")
            elif self.answered[i] and self.count_publishers(topics.limb_error(limb)) == 0:
                why = (f"nothing publishes its error stream ({ns}/limb{{L}}/error): the trajectory "
                       "node is gone or not started (ros2 run maryland_sim trajectory_node)")
            elif self.answered[i] and untaken:
                why = (f"no error of step {k} reaches its controller: a subscriber of "
                       f"{self.resolve_topic_name(topics.JOINT_STATES)} did not take step {k} (the trajectory node, "
                       f"which publishes {ns}/limb{{L}}/error, is gone or hung?)")
            elif self.count_publishers(topics.limb_command(limb)) == 0:
                why = (f"the controller of limb {{L}} is dead or silent: nothing publishes "
                       f"{ns}/limb{{L}}/command any more")
            elif self._qos_mismatch(i):
                why = self._qos_mismatch(i)
            elif not self.answered[i]:
                why = (f"the controller of limb {{L}} is dead or silent: it never answered "
                       f"within startup_timeout = {self.startup_timeout:g} s")
            else:
                why = "the controller of limb {L} is dead or silent"
            groups.setdefault(why, []).append(str(limb))
        reasons = [f"limb {', '.join(ls)}: " + why.replace("{L}", ", ".join(ls))
                   for why, ls in groups.items()]
        silent = [ls for group in groups.values() for ls in group]
        return (f"no command from limb {', '.join(sorted(silent))} for step {k} "
                f"(t = {k * self.run.period:.3f} s) within {timeout:g} s: " + "; ".join(reasons))

    # -------------------------------------------------------------------------------- lockstep
    def _graph_ready(self) -> bool:
        if not self.wait_for_graph:
            return True
        return (self.joint_pub.get_subscription_count() >= self.wait_for_subscribers
                and all(s.get_publisher_count() == 1 for s in self.command_subs))

    def _on_command(self, limb: int, data: bytes, info=None) -> None:
        if self.finished:
            return
        msg = self.command_codec.decode(data)
        i = limb - 1
        v = msg.voltage
        fault = command_fault(limb, msg.limb, v)
        if fault:
            self._reject(i, msg.step, fault)
            return
        if abs(v) > self.v_max:
            self.clipped[i] += 1
            self.get_logger().warning(
                f"limb {limb}: command {v:g} V for step {msg.step} is beyond +/- "
                f"{self.v_max:g} V; the motor applies it clipped", throttle_duration_sec=2.0)
        if not self.lockstep:
            self._on_free_running_command(i, msg.step, v, info)
            return
        self.last_command_wall[i] = time.monotonic()
        if msg.step != self.k or self.have[i]:
            if msg.step > self.k:
                self._reject(i, msg.step, f"it answers step {msg.step} while the rig is at step "
                                          f"{self.k}")
                return
            applied = (self.u[i] if msg.step == self.k else
                       self.u_prev[i] if msg.step + 1 == self.k else v)
            if v != applied:
                # a repeat answers identically: another voltage for the step is another source
                names = self._publisher_names(topics.limb_command(limb))
                what = (f"two different commands for step {msg.step} on "
                        f"{self.resolve_topic_name(topics.limb_command(limb))} ({applied:g} V, then {v:g} V) from "
                        f"{', '.join(names)}")
                self._fail(what + (": its commands must carry the step of the error they "
                                   "answer, one command per step" if len(names) == 1 else
                                   ": the simulator cannot tell whose command to apply; stop "
                                   f"all but the controller of limb {limb}"), limb=limb)
                return
            self.stats["duplicates"] += 1
            if msg.step != self.k:
                self.other_step[i] = msg.step
            return
        if not self._take_source(i, msg.step, info):
            return
        self.u[i] = v
        self.source[i] = AppliedCommands.SOURCE_COMMAND
        self.have[i] = True
        self.answered[i] = True
        if all(self.have):
            self._advance()

    def _graph_check_ends_run(self, now: float) -> bool:
        """Run `_check_graph` when it is due (every GRAPH_CHECK_PERIOD s of wall time, from
        either timer); True when the check ended the run."""
        if now < self.next_graph_check:
            return False
        self.next_graph_check = now + GRAPH_CHECK_PERIOD
        self._check_graph()
        return self.finished

    def _watchdog(self) -> None:
        if self.finished:
            return
        now = time.monotonic()
        if self._graph_check_ends_run(now):
            return
        if not self.started:
            if self._graph_ready():
                self.started = True
                self.step_wall = self.start_wall = now
                self._publish_state()
            elif now - self.step_wall > self.startup_timeout:
                self._fail(f"after {self.startup_timeout:g} s (startup_timeout): "
                           + "; ".join(self._waiting_for()))
            elif now - self.last_wait_note > WAIT_NOTE_PERIOD:
                self.last_wait_note = now
                self.get_logger().info("step 0 waits for: " + "; ".join(self._waiting_for()))
            return
        # a limb that never answered is still starting (compiling, matching): startup_timeout
        timeout = (self.command_timeout if all(self.answered)
                   else max(self.command_timeout, self.startup_timeout))
        if now - self.step_wall > timeout:
            self._fail(self._silence(timeout))
        elif now - self.last_publish_wall > self.resend_period:
            self.stats["resends"] += 1
            self._publish_state()
            if now - self.step_wall > WAIT_NOTE_PERIOD and now - self.last_wait_note > \
                    WAIT_NOTE_PERIOD:
                self.last_wait_note = now
                self.get_logger().info(f"still waiting ({now - self.step_wall:.0f} of "
                                       f"{timeout:g} s): " + self._silence(timeout))

    # -------------------------------------------------------------------------------- free-running
    def _on_free_running_command(self, i: int, step: int, v: float, info=None) -> None:
        stats = self.command_stats
        if step > self.k:
            stats.ahead[i] += 1
            return
        if step <= self.last_command_step[i]:
            if not self.priming:         # (the start handshake re-sends step 0: answered again)
                stats.stale[i] += 1      # a repeat, or older than what is held
            return
        if not self._take_source(i, step, info):
            return
        self.answered[i] = True
        if step == self.k:
            self.fresh[i] = True         # taken before tick k+1
        else:
            stats.late[i] += 1           # its step was integrated without it
        self.last_command_step[i] = step
        self.last_command_wall[i] = time.monotonic()
        self.u[i] = v                    # the newest command, held until a newer one

    def _free_running_tick(self) -> None:
        if self.finished:
            return
        now = time.monotonic()
        if self._graph_check_ends_run(now):
            return
        if not self.started:
            ready = self._graph_ready()
            if not ready and now - self.step_wall <= self.command_timeout:
                if now - self.last_wait_note > WAIT_NOTE_PERIOD:
                    self.last_wait_note = now
                    self.get_logger().info("step 0 waits for: " + "; ".join(self._waiting_for()))
                return
            if not ready:
                absent = [str(i) for i, s in zip(topics.LIMBS, self.command_subs)
                          if s.get_publisher_count() == 0]
                self.get_logger().warning(
                    "free-running start without a controller for limb " + ", ".join(absent)
                    + " (0 V until one answers)" if absent else
                    "free-running start with nothing subscribed to /joint_states")
            self.started = self.priming = True
            self.step_wall = now
            self._publish_state()
            return
        if self.priming:
            # a start handshake: the ticks count from the first one after step 0 is answered
            # a controller that is there but never answered is still starting: startup_timeout
            starting = any(not a and s.get_publisher_count()
                           for a, s in zip(self.answered, self.command_subs))
            wait = self.startup_timeout if starting else self.command_timeout
            if not all(self.fresh) and now - self.step_wall <= wait:
                if now - self.last_publish_wall > self.resend_period:
                    self._publish_state()
                return
            self.priming = False
            self.start_wall = self.last_tick_wall = now      # this tick integrates step 0
        stats = self.command_stats
        if now - self.last_tick_wall > 1.5 * self.run.period:
            stats.overruns += 1
        self.last_tick_wall = now
        for i in range(3):
            if self.fresh[i]:
                stats.fresh[i] += 1
                self.source[i] = AppliedCommands.SOURCE_COMMAND
            elif (self.last_command_step[i] >= 0
                  and now - self.last_command_wall[i] <= self.command_timeout):
                stats.held[i] += 1
                self.source[i] = AppliedCommands.SOURCE_HELD
            else:
                stats.fallback[i] += 1
                self.u[i] = 0.0
                self.source[i] = AppliedCommands.SOURCE_FALLBACK
                self.source_gid[i], self.source_step[i] = b"", 0
        if all(self.fresh):
            stats.all_fresh += 1
        stats.steps += 1
        self.fresh = [False, False, False]
        self._check_freshness()
        self._advance()

    def _check_freshness(self) -> None:
        """Free-running: over each second of steps, warn when the fresh share of limb-steps is
        below `fresh_warning` (the run goes on; the final status carries the whole count)."""
        stats = self.command_stats
        steps0, fresh0 = self.window
        if stats.steps - steps0 < self.window_steps:
            return
        share = (sum(stats.fresh) - fresh0) / (3 * (stats.steps - steps0))
        self.window = (stats.steps, sum(stats.fresh))
        if share < self.fresh_warning:
            self.get_logger().warning(
                f"free-running: only {100 * share:.2f} % of the limb-steps of steps "
                f"{steps0}-{stats.steps - 1} had a fresh command (below fresh_warning = "
                f"{100 * self.fresh_warning:g} %): the rest held an older one or 0 V; the run "
                f"is not what lockstep would give (run slower: a longer run.period, or "
                f"lockstep)", throttle_duration_sec=5.0)


def main(args=None) -> int:
    """`ros2 run maryland_sim sim_node`: run the simulator until the run's end or Ctrl-C.

    Bad input (a params file, a -p value) ends with one line on stderr and exit 2."""
    argv = sys.argv if args is None else args
    code = 0
    try:
        files = check_params_files(argv)
        with ros_init(argv):
            stop = StopSignal().install()
            node = SimNode()
            for warning in params_file_warnings(files, [node]):
                node.get_logger().warning(warning)
            executor = spin_node(node, stop, node.run_over)
            if stop:
                node.interrupt()
            if not (stop or node.exit_when_done or node.exit_code):
                spin_until(executor, stop, context=node.context)  # stays up until Ctrl-C
            if not stop:
                # the last steps must reach a recorder before this participant goes away
                node.wait_until_received(10.0)
            code = node.exit_code
    except ConfigError as exc:
        print(f"sim_node: bad configuration: {exc}", file=sys.stderr)
        return 2
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    return code


if __name__ == "__main__":
    sys.exit(main())
