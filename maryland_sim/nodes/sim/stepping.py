"""What both ways of stepping the simulator share (`Stepping`), and what they ask of the node
(`StepPort`) and of the graph (`GraphView`).

A strategy takes the commands (`on_command`) and the wall-clock ticks of the node's timer
(`on_timer`) and decides when step k is published, integrated and left; the node does the
publishing and integrating (`StepPort`) and answers what the graph holds (`GraphView`). Both are
protocols, so the strategies run in tests without rclpy or DDS.
"""

from __future__ import annotations

import time
from typing import Callable, Protocol, Sequence

import numpy as np

from maryland_sim.base.config import Run
from maryland_sim.base.node_config import SimOptions
from maryland_sim.loop.step import command_fault
from maryland_sim.nodes.sim.inbox import LimbInbox

#: Wall seconds between two notes of what a waiting simulator waits for.
WAIT_NOTE_PERIOD = 5.0


class StepPort(Protocol):
    """What a stepping strategy has the node do."""

    def publish_state(self) -> None:
        """Publish /clock, /joint_states (and /platform/position) of the current step."""

    def integrate(self, u: np.ndarray) -> bool:
        """Integrate [t_k, t_k+1] with the voltages `u` [V] held (and record what was applied);
        False when the plant failed (the node has then ended the run)."""

    def complete(self) -> None:
        """The last step was integrated: end the run as completed."""

    def fail(self, why: str, limb: int = 0) -> None:
        """End the run as failed with the one-line reason `why` (`limb`: the culprit, 0: none)."""

    def wait_until_received(self, timeout: float) -> bool:
        """Block until every subscriber has acknowledged what was published (`timeout` s)."""


class GraphView(Protocol):
    """What a stepping strategy asks of the graph (the node's `GraphMonitor`)."""

    def ready(self) -> bool:
        """Whether step 0 may go out: the readers and the three controllers are there."""

    def waiting_for(self) -> list[str]:
        """What the start of the run still waits for, each with how to start it."""

    def silence(self, k: int, inboxes: Sequence[LimbInbox], timeout: float) -> str:
        """Why step k has no command from the limbs still missing (the timeout's reason)."""

    def matched_publishers(self, limb: int) -> int:
        """Publishers of `limb`'s command topic matched by the simulator's subscription."""

    def second_source(self, limb: int, step: int, before: bytes, gid: bytes) -> str:
        """Why a command of `limb` from publisher `gid`, after those of `before`, stops the run
        ('' if `before` no longer publishes: a restarted controller)."""

    def conflicting_commands(self, limb: int, step: int, applied: float, voltage: float) -> str:
        """Why a second, different command for one step stops the run, naming the publishers."""


class Logger(Protocol):
    """The part of rclpy's node logger the strategies use (one call site per message: rclpy
    throttles per call site)."""

    def info(self, message: str, **kwargs) -> bool: ...

    def warning(self, message: str, **kwargs) -> bool: ...


class Stepping:
    """The step k, the limbs' inboxes and the wall-clock marks of a run; the command checks
    both strategies share. `clock` is the monotonic wall clock [s] (a test's own in tests)."""

    #: What happens after a rejected command (the end of its warning).
    AFTER_REJECTION = ""

    def __init__(self, options: SimOptions, run: Run, v_max: float, port: StepPort,
                 graph: GraphView, logger: Logger, clock: Callable[[], float] = time.monotonic):
        self.options, self.run, self.v_max = options, run, v_max
        self.port, self.graph, self.logger, self.clock = port, graph, logger, clock
        self.steps = run.steps
        self.k = 0                               # the step published and not yet integrated
        now = clock()
        self.inboxes = [LimbInbox(last_command_wall=now) for _ in range(3)]
        self.u = np.zeros(3)                     # the voltages integrated over step k [V]
        self.started = False                     # step 0 went out
        self.step_wall = now                     # when step k went out (or the node started)
        self.start_wall = now                    # when the run's stepping started
        self.last_publish_wall = 0.0
        self.last_wait_note = now
        self.wall_time = 0.0                     # wall seconds of the completed run

    # ------------------------------------------------------------------------ commands
    def on_command(self, limb: int, msg_limb: int, step: int, voltage: float,
                   gid: bytes) -> None:
        """A command of `limb`'s topic: carrying `msg_limb`, answering `step`, `voltage` [V],
        from the publisher `gid`. A command fault is rejected; a voltage beyond V_max counted."""
        i = limb - 1
        fault = command_fault(limb, msg_limb, voltage)
        if fault:
            self.reject(i, step, fault)
            return
        if abs(voltage) > self.v_max:
            self.inboxes[i].clipped += 1
            self.logger.warning(
                f"limb {limb}: command {voltage:g} V for step {step} is beyond +/- "
                f"{self.v_max:g} V; the motor applies it clipped", throttle_duration_sec=2.0)
        self.take(i, step, voltage, gid)

    def take(self, i: int, step: int, voltage: float, gid: bytes) -> None:
        """A valid command of limb i+1 (the strategy's own rules)."""
        raise NotImplementedError

    def reject(self, i: int, step: int, why: str) -> None:
        """A command that is not applied: counted, warned (throttled)."""
        self.inboxes[i].rejected += 1
        self.logger.warning(f"limb {i + 1}: rejected a command for step {step}: {why}; "
                            f"{self.AFTER_REJECTION}", throttle_duration_sec=2.0)

    def take_source(self, i: int, step: int, gid: bytes) -> bool:
        """Note whose command limb i's voltage now is. A command from another publisher than
        the one before, while that one still publishes, is a second source: the run stops
        before applying it (False)."""
        inbox = self.inboxes[i]
        before = inbox.source_gid
        if self.started and before and gid != before:
            why = self.graph.second_source(i + 1, step, before, gid)
            if why:
                self.port.fail(why, limb=i + 1)
                return False
        inbox.source_gid = gid
        inbox.source_step = step
        return True

    # ------------------------------------------------------------------------ steps
    def on_timer(self, now: float) -> None:
        """A tick of the node's wall-clock timer at `now` [s] (the run is not over)."""
        raise NotImplementedError

    def takes_verdict(self, step: int) -> bool:
        """Whether an "unstable" verdict for `step` ends the run."""
        raise NotImplementedError

    def publish(self) -> None:
        """Have the node publish step k."""
        self.port.publish_state()
        self.last_publish_wall = self.clock()

    def advance(self) -> None:
        """Integrate [t_k, t_k+1] with the held voltages and move to step k+1."""
        for i, inbox in enumerate(self.inboxes):
            inbox.previous_voltage = inbox.voltage
            self.u[i] = inbox.voltage
        if not self.port.integrate(self.u):
            return
        self.k += 1
        if self.k >= self.steps:
            # steps 0 .. steps-1 were published and answered; the run ends at t = duration
            self.wall_time = self.clock() - self.start_wall
            self.port.complete()
            return
        for inbox in self.inboxes:
            inbox.next_step()
        self.before_next_step()
        self.step_wall = self.clock()
        self.publish()

    def before_next_step(self) -> None:
        """What the strategy does between two steps (after k moved on, before it goes out)."""

    def note_waiting(self, now: float) -> None:
        """Say what step 0 waits for, every WAIT_NOTE_PERIOD s."""
        if now - self.last_wait_note > WAIT_NOTE_PERIOD:
            self.last_wait_note = now
            self.logger.info("step 0 waits for: " + "; ".join(self.graph.waiting_for()))

    # ------------------------------------------------------------------------ the end
    def log_summary(self) -> str:
        """How the commands came, for the final log line."""
        raise NotImplementedError

    def reason_summary(self) -> str:
        """What the final status reason of a completed run adds after its step count."""
        return ""
