"""Free-running stepping (`lockstep: false`): a wall-clock timer integrates a step per tick with
each limb's newest command, and counts how the commands came (`CommandStats`).

Tick k+1 of the timer integrates [t_k, t_k+1] and publishes step k+1. For each limb, the command
answering step k (stamped k) is
  * fresh   if it was taken before tick k+1: it is applied over [t_k, t_k+1];
  * late    if it was taken after tick k+1 (it is then the newest command and held from then on);
  * missing if it never came during the run;
so fresh + late + missing = steps for every limb. And each step is integrated with, per limb,
  * the fresh command, or
  * held:     the newest older command, if one came within `command_timeout` before the tick, or
  * fallback: 0 V, if none came within `command_timeout` (or none yet at all);
so fresh + held + fallback = steps. The start is a handshake: step 0 is published once the graph
is there (as in lockstep), and the ticks start once all three commands of step 0 are in; either
wait ends after `command_timeout` (`startup_timeout` for a controller there but still starting),
the absent limbs then at 0 V. Steps per second count from there.
"""

from __future__ import annotations

from maryland_sim.nodes.sim.inbox import SOURCE_COMMAND, SOURCE_FALLBACK, SOURCE_HELD
from maryland_sim.nodes.sim.stepping import Stepping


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


class FreeRunningStepping(Stepping):
    """Stepping on the wall clock: a step per tick, each limb's newest command held."""

    AFTER_REJECTION = "the command held stays applied"

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.command_stats = CommandStats()
        self.priming = False                     # waiting for step 0's commands
        self.last_tick_wall = 0.0
        self.window = (0, 0)                     # (steps, fresh) at the freshness window's start
        self.window_steps = max(1, int(round(1.0 / self.run.period)))   # a second of steps

    def take(self, i: int, step: int, voltage: float, gid: bytes) -> None:
        stats, inbox = self.command_stats, self.inboxes[i]
        if step > self.k:
            stats.ahead[i] += 1
            return
        if step <= inbox.last_command_step:
            if not self.priming:         # (the start handshake re-sends step 0: answered again)
                stats.stale[i] += 1      # a repeat, or older than what is held
            return
        if not self.take_source(i, step, gid):
            return
        inbox.answered = True
        if step == self.k:
            inbox.fresh = True           # taken before tick k+1
        else:
            stats.late[i] += 1           # its step was integrated without it
        inbox.last_command_step = step
        inbox.last_command_wall = self.clock()
        inbox.voltage = voltage          # the newest command, held until a newer one

    def on_timer(self, now: float) -> None:
        """A tick: the start, the start handshake, or a step integrated."""
        if not self.started:
            self._start(now)
            return
        if self.priming and not self._primed(now):
            return
        self._tick(now)

    def _start(self, now: float) -> None:
        """Publish step 0 once the graph is there, or after command_timeout without it."""
        ready = self.graph.ready()
        if not ready and now - self.step_wall <= self.options.command_timeout:
            self.note_waiting(now)
            return
        if not ready:
            absent = [str(limb) for limb in (1, 2, 3)
                      if self.graph.matched_publishers(limb) == 0]
            self.logger.warning(
                "free-running start without a controller for limb " + ", ".join(absent)
                + " (0 V until one answers)" if absent else
                "free-running start with nothing subscribed to /joint_states")
        self.started = self.priming = True
        self.step_wall = now
        self.publish()

    def _primed(self, now: float) -> bool:
        """The start handshake: the ticks count from the first one after step 0 is answered
        (or after the wait for it ends); until then step 0 is re-sent every resend_period."""
        # a controller that is there but never answered is still starting: startup_timeout
        starting = any(not inbox.answered and self.graph.matched_publishers(limb)
                       for limb, inbox in zip((1, 2, 3), self.inboxes))
        opts = self.options
        wait = opts.startup_timeout if starting else opts.command_timeout
        if not all(b.fresh for b in self.inboxes) and now - self.step_wall <= wait:
            if now - self.last_publish_wall > opts.resend_period:
                self.publish()
            return False
        self.priming = False
        self.start_wall = self.last_tick_wall = now      # this tick integrates step 0
        return True

    def _tick(self, now: float) -> None:
        """Integrate step k with each limb's fresh, held or fallback voltage."""
        stats = self.command_stats
        if now - self.last_tick_wall > 1.5 * self.run.period:
            stats.overruns += 1
        self.last_tick_wall = now
        for i, inbox in enumerate(self.inboxes):
            if inbox.fresh:
                stats.fresh[i] += 1
                inbox.source = SOURCE_COMMAND
            elif (inbox.last_command_step >= 0
                  and now - inbox.last_command_wall <= self.options.command_timeout):
                stats.held[i] += 1
                inbox.source = SOURCE_HELD
            else:
                stats.fallback[i] += 1
                inbox.voltage = 0.0
                inbox.source = SOURCE_FALLBACK
                inbox.source_gid, inbox.source_step = b"", 0
        if all(b.fresh for b in self.inboxes):
            stats.all_fresh += 1
        stats.steps += 1
        for inbox in self.inboxes:
            inbox.fresh = False
        self._check_freshness()
        self.advance()

    def _check_freshness(self) -> None:
        """Over each second of steps, warn when the fresh share of limb-steps is below
        `fresh_warning` (the run goes on; the final status carries the whole count)."""
        stats = self.command_stats
        steps0, fresh0 = self.window
        if stats.steps - steps0 < self.window_steps:
            return
        share = (sum(stats.fresh) - fresh0) / (3 * (stats.steps - steps0))
        self.window = (stats.steps, sum(stats.fresh))
        fresh_warning = self.options.fresh_warning
        if share < fresh_warning:
            self.logger.warning(
                f"free-running: only {100 * share:.2f} % of the limb-steps of steps "
                f"{steps0}-{stats.steps - 1} had a fresh command (below fresh_warning = "
                f"{100 * fresh_warning:g} %): the rest held an older one or 0 V; the run "
                f"is not what lockstep would give (run slower: a longer run.period, or "
                f"lockstep)", throttle_duration_sec=5.0)

    def takes_verdict(self, step: int) -> bool:
        """For any step up to the current one."""
        return step <= self.k

    def log_summary(self) -> str:
        return self.command_stats.summary()

    def reason_summary(self) -> str:
        return f" free-running: {self.command_stats.summary()}"
