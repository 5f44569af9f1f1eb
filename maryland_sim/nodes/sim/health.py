"""The simulator's health, as /diagnostics reports it once a second of wall time: one report for
the run and one per limb, each with a level and the figures behind it (`SimHealth.reports`).

Levels follow the thresholds the node warns by in its log:

- a limb is WARN while the step waits for its command longer than `resend_period` (the step is
  then re-published), ERROR beyond `command_timeout` (lockstep: the run stops; free-running:
  the motor gets 0 V);
- free-running, a limb is WARN when fewer than `fresh_warning` of its steps since the last
  report had a fresh command;
- a limb is WARN when a command of it was rejected since the last report;
- the run is ERROR once it has failed, OK otherwise.

Figures per limb: rejected and clipped commands (since the start and since the last report),
the share of steps since the last report whose command was clipped at +/- V_max, and
free-running the fresh share. For the run: the step, the sim time, the steps per wall second
since the last report and, free-running, how far sim time lags behind the wall clock.
"""

from __future__ import annotations

from dataclasses import dataclass

from maryland_sim.nodes.sim.stepping import Stepping
from maryland_sim.ros.diagnostics import ERROR, OK, WARN, Report


@dataclass
class _Marks:
    """The counters at the last report."""

    wall: float
    step: int
    rejected: list[int]
    clipped: list[int]
    fresh: list[int]
    counted: int


class SimHealth:
    """What the simulator's /diagnostics says of `stepping` (the module doc)."""

    def __init__(self, stepping: Stepping, lockstep: bool):
        self.stepping, self.lockstep = stepping, lockstep
        self.marks = self._marks(stepping.clock())

    def _marks(self, now: float) -> _Marks:
        s = self.stepping
        stats = getattr(s, "command_stats", None)
        return _Marks(now, s.k, [b.rejected for b in s.inboxes], [b.clipped for b in s.inboxes],
                      list(stats.fresh) if stats else [0, 0, 0], stats.steps if stats else 0)

    def reports(self, now: float, failure: str | None) -> list[Report]:
        """The run's report and each limb's at wall time `now` [s] (`failure`: why the run
        failed, if it has); the next report counts from here."""
        s, before = self.stepping, self.marks
        marks = self.marks = self._marks(now)
        steps = max(marks.step - before.step, 0)
        rate = steps / (now - before.wall) if now > before.wall else 0.0
        run = Report("run", ERROR if failure else OK, failure or (
            f"step {s.k} of {s.steps}" if s.started else "waiting for the graph"),
            {"step": str(s.k), "sim_time_s": f"{s.k * s.run.period:.6g}",
             "steps_per_wall_s": f"{rate:.1f}"})
        if not self.lockstep and s.started:
            run.values["lag_behind_wall_s"] = f"{(now - s.start_wall) - s.k * s.run.period:.3f}"
        return [run] + [self._limb(i, now, before, marks, steps) for i in range(3)]

    def _limb(self, i: int, now: float, before: _Marks, marks: _Marks, steps: int) -> Report:
        s, opts = self.stepping, self.stepping.options
        inbox = s.inboxes[i]
        rejected = marks.rejected[i] - before.rejected[i]
        clipped = marks.clipped[i] - before.clipped[i]
        values = {"rejected": str(inbox.rejected), "rejected_since_last": str(rejected),
                  "clipped": str(inbox.clipped),
                  "clipped_share_since_last": f"{clipped / steps:.4f}" if steps else "0"}
        level, words = OK, []
        waited = now - (s.step_wall if self.lockstep else inbox.last_command_wall)
        pending = s.started and (not inbox.have if self.lockstep else True)
        if pending and waited > opts.command_timeout:
            level = ERROR
            words.append(f"no command for {waited:.1f} s (command_timeout "
                         f"{opts.command_timeout:g} s)")
        elif pending and waited > opts.resend_period:
            level = WARN
            words.append(f"waiting {waited:.1f} s for its command of step {s.k}"
                         if self.lockstep else f"no command for {waited:.1f} s")
        if not self.lockstep:
            counted = marks.counted - before.counted
            fresh = (marks.fresh[i] - before.fresh[i]) / counted if counted else 1.0
            values["fresh_share_since_last"] = f"{fresh:.4f}"
            if counted and opts.fresh_warning and fresh < opts.fresh_warning:
                level = max(level, WARN)
                words.append(f"{100 * fresh:.1f} % fresh (below fresh_warning "
                             f"{100 * opts.fresh_warning:g} %)")
        if rejected:
            level = max(level, WARN)
            words.append(f"{rejected} command(s) rejected")
        return Report(f"limb {i + 1}", level, "; ".join(words) or "OK", values)
