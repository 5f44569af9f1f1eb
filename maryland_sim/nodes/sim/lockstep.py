"""Lockstep stepping (DESIGN.md, "Lockstep"): step k is integrated once the three commands
stamped k are in; while they are not, step k is re-published every `resend_period`, and after
`command_timeout` (`startup_timeout` for a limb that never answered) the run stops naming the
silent limbs. A repeated command is counted; a second, different one for a step stops the run.

The timeouts count the time the simulator was there to take a command: a gap between two ticks
beyond `STALL_GAP` is the simulator's own stall (its process not scheduled, on a loaded
machine), not the limbs' silence, and is left out, so the commands that came in meanwhile are
taken before a timeout is judged.
"""

from __future__ import annotations

from maryland_sim.nodes.sim.inbox import SOURCE_COMMAND
from maryland_sim.nodes.sim.stepping import WAIT_NOTE_PERIOD, Stepping

#: A gap [s] between two timer ticks beyond which the simulator itself stalled (its node ticks
#: every min(resend_period, 0.05 s)).
STALL_GAP = 0.2


class LockstepStepping(Stepping):
    """Deterministic stepping: every step waits for its three commands."""

    AFTER_REJECTION = "the step waits for a valid command"

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.stats = {"resends": 0, "duplicates": 0, "stalls": 0}
        # when the timer last ticked; None before its first tick, whose gap (the node's
        # start-up: kernels compiled, the other nodes built) is no stall
        self.last_tick: float | None = None

    def reject(self, i: int, step: int, why: str) -> None:
        if step == self.k:
            self.inboxes[i].rejected_now = why
        super().reject(i, step, why)

    def take(self, i: int, step: int, voltage: float, gid: bytes) -> None:
        inbox = self.inboxes[i]
        inbox.last_command_wall = self.clock()
        if step != self.k or inbox.have:
            self._take_other(i, step, voltage, gid)
            return
        if not self.take_source(i, step, gid):
            return
        inbox.voltage = voltage
        inbox.source = SOURCE_COMMAND
        inbox.have = inbox.answered = True
        if all(b.have for b in self.inboxes):
            self.advance()

    def _take_other(self, i: int, step: int, voltage: float, gid: bytes = b"") -> None:
        """A command that is not the first of step k: a step ahead is rejected; a repeat of
        the same voltage is a duplicate (a resend answered again); another voltage for a step
        already taken is another source, and stops the run."""
        inbox = self.inboxes[i]
        if step > self.k:
            # stamped from the future: rejected, and its publisher kept for the silence
            # diagnosis (a peer's, not the controller's, fault)
            inbox.ahead = (step, gid)
            self.reject(i, step, f"it answers step {step} while the rig is at step {self.k}")
            return
        applied = (inbox.voltage if step == self.k else
                   inbox.previous_voltage if step + 1 == self.k else voltage)
        if voltage != applied:
            # a repeat answers identically: another voltage for the step is another source
            self.port.fail(self.graph.conflicting_commands(i + 1, step, applied, voltage),
                           limb=i + 1)
            return
        self.stats["duplicates"] += 1
        if step != self.k:
            inbox.other_step = step

    def on_timer(self, now: float) -> None:
        """Start once the graph is there (or give up after startup_timeout); then re-publish
        a step still waiting, and stop one that waited beyond its timeout (the simulator's own
        stalls left out)."""
        gap = 0.0 if self.last_tick is None else now - self.last_tick
        self.last_tick = now
        if gap > STALL_GAP:
            self.stats["stalls"] += 1
            self.step_wall += gap          # the limbs' commands may be queued: take them first
        if not self.started:
            self._start(now)
            return
        # a limb that never answered is still starting (compiling, matching): startup_timeout
        opts = self.options
        timeout = (opts.command_timeout if all(b.answered for b in self.inboxes)
                   else max(opts.command_timeout, opts.startup_timeout))
        if now - self.step_wall > timeout:
            silent = [i + 1 for i, inbox in enumerate(self.inboxes) if not inbox.have]
            self.port.fail(self.graph.silence(self.k, self.inboxes, timeout),
                           limb=silent[0] if len(silent) == 1 else 0)
        elif now - self.last_publish_wall > opts.resend_period:
            self.stats["resends"] += 1
            self.publish()
            if now - self.step_wall > WAIT_NOTE_PERIOD and now - self.last_wait_note > \
                    WAIT_NOTE_PERIOD:
                self.last_wait_note = now
                self.logger.info(f"still waiting ({now - self.step_wall:.0f} of "
                                 f"{timeout:g} s): "
                                 + self.graph.silence(self.k, self.inboxes, timeout))

    def _start(self, now: float) -> None:
        if self.graph.ready():
            self.started = True
            self.step_wall = self.start_wall = now
            self.publish()
        elif now - self.step_wall > self.options.startup_timeout:
            self.port.fail(f"after {self.options.startup_timeout:g} s (startup_timeout): "
                           + "; ".join(self.graph.waiting_for()))
        else:
            self.note_waiting(now)

    def before_next_step(self) -> None:
        sync_every = self.options.sync_every
        if sync_every and self.k % sync_every == 0:
            self.port.wait_until_received(self.options.command_timeout)

    def takes_verdict(self, step: int) -> bool:
        """Only for the step the simulator is at: the step it cannot leave without commands
        (an older verdict is a stale one from another run)."""
        return self.started and step == self.k

    def log_summary(self) -> str:
        return f"{self.stats}"
