"""The settling window: the start of a run left out of the tracking figures, so that a tracking
objective measures tracking and not the start-up from rest.

A run starts at rest at the home pose with the motors unpowered; until the controller has taken
up the platform's weight the error is the start-up droop, which can be nearly all of a run's
SSE. With a settling window of t_s [s], the tracking figures (`TRACKING_FIGURES`: the error's
SSE, IAE, ITAE, RMS) count the steps from n_s = round(t_s / T) on; the efforts always count
the whole run.

How: the runner accumulates a run's figures over all its steps, and a run of the first n_s
steps alone is the same run up to n_s (the reference depends on time only, the loop on the
steps before), so the figures after the window are the whole run's sums less that head run's
(`after_window`). The head run's sums are those the whole run has after its first n_s steps,
so the runner hands them over from the one run (`Runner.simulate`'s `head_steps`) wherever the
head run is the whole run's start (`is_head_of`); a head run of another reference costs t_s /
duration of a run more. The difference is exact up to the rounding of the whole run's sums (a
relative 1e-16 of the whole SSE).
"""

from __future__ import annotations

import dataclasses
import math
from typing import Mapping, Sequence

import numpy as np

from maryland_sim.base.config import ConfigError, Run
from maryland_sim.loop.metrics import Figures

#: Figures of the tracking error, which the settling window applies to.
TRACKING_FIGURES = ("sse_rad2", "sse_deg2", "iae", "itae", "rms", "max_abs")
#: Figures summed step by step, so that a span's value is the whole run's less the head's.
SUMMED_FIGURES = ("sse_rad2", "sse_deg2", "iae", "itae", "effort", "effort_above_hold",
                  "activity", "saturated_time", "steps")


def window_steps(run: Run, settling: float) -> int:
    """n_s, the steps of the settling window t_s [s] of `run` (0: no window)."""
    return int(round(settling / run.period)) if settling > 0.0 else 0


def head_run(run: Run, settling: float) -> Run:
    """The run of the settling window alone: `run` cut to its first t_s [s]."""
    return dataclasses.replace(run, duration=window_steps(run, settling) * run.period)


def check_window(settling: float, run: Run, objectives: Sequence, prefix: str) -> None:
    """A settling window must leave steps to measure, and the objectives must be figures that a
    window can cut (max |e| after a window is not known from the whole run's figures)."""
    if not (math.isfinite(settling) and settling >= 0.0):
        raise ConfigError(f"{prefix}.settling: expected a window in seconds >= 0.0, got "
                          f"{settling!r}")
    if settling > 0.0 and window_steps(run, settling) >= run.steps:
        raise ConfigError(f"{prefix}.settling: {settling:g} s leaves no step of the "
                          f"{run.duration:g} s run to measure; expected below {run.duration:g}")
    cut = [o.name for o in objectives if o.figure == "max_abs"]
    if settling > 0.0 and cut:
        raise ConfigError(f"{prefix}.settling: objective {cut[0]} cannot leave out a settling "
                          f"window; use sse_rad2, sse_deg2, iae, itae or rms, or settling 0.0")


def after_window(whole: Figures, head: Figures) -> Figures:
    """The figures of the steps after the window: the whole run's sums less the head run's
    (never below 0), the RMS of what is left, max |e| unknown (NaN)."""
    values = {f: max(0.0, getattr(whole, f) - getattr(head, f)) for f in SUMMED_FIGURES}
    n = int(whole.steps - head.steps)
    values["steps"] = n
    rms = math.sqrt(values["sse_rad2"] / n) if n > 0 else 0.0
    return Figures(rms=rms, max_abs=math.nan, **values)


def settled_totals(whole: Mapping[int, Figures], head: Mapping[int, Figures] | None
                   ) -> dict[int, Figures] | None:
    """Per limb, the figures after the window (None without a window)."""
    if head is None:
        return None
    return {limb: after_window(whole[limb], head[limb]) for limb in whole}


def objective_value(objective, whole: Mapping[int, Figures],
                    settled: Mapping[int, Figures] | None) -> float:
    """An objective of a run: a tracking figure after the window (`settled`, None: no window),
    any other figure over the whole run."""
    use = settled if settled is not None and objective.figure in TRACKING_FIGURES else whole
    return objective.value(use)


def simulate_with_window(runner, head_runner, cases: Sequence) -> list[tuple]:
    """(CaseResult, settled figures per limb or None) of each case, run unrecorded on `runner`
    and, with a window (`head_runner` of `head_run`, None: no window), the head run's figures.
    Where the head run is the whole run's start (`is_head_of`), they are the whole run's own
    sums after the window's steps (`Runner.simulate`'s `head_steps`: the same numbers, one run
    instead of two); otherwise the head run runs too."""
    if head_runner is None:
        return [(r, None) for r in runner.simulate(cases, record=False)]
    if is_head_of(head_runner, runner):
        results = runner.simulate(cases, record=False, head_steps=head_runner.run.steps)
        return [(r, settled_totals(r.totals, r.head_totals) if r.stable else None)
                for r in results]
    results = runner.simulate(cases, record=False)
    heads = head_runner.simulate(cases, record=False)
    return [(r, settled_totals(r.totals, h.totals) if r.stable else None)
            for r, h in zip(results, heads)]


def is_head_of(head_runner, runner) -> bool:
    """Whether `head_runner`'s run is the first steps of `runner`'s, input for input: the same
    rig, controllers and run description but its length, and a reference, holding voltages
    and angle noise that are the start of the whole run's (a reference that depends on the
    run's length, as a path through points at fractions of the run, is not)."""
    n = head_runner.run.steps
    same = (head_runner.rig == runner.rig and head_runner.controllers == runner.controllers
            and dataclasses.replace(head_runner.run, duration=runner.run.duration) == runner.run
            and 0 < n < runner.run.steps)
    return bool(same and all(np.array_equal(getattr(head_runner, a), getattr(runner, a)[:n])
                             for a in ("theta_ref", "thetadot_ref", "u_hold"))
                and np.array_equal(head_runner.noise, runner.noise[:, :n]))
