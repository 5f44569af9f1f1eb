"""Held-out validation: the chosen gains on runs they were not tuned on.

The searches tune every controller on one run (the study's: the paper's three moves). A gain
set that is good only there has learnt that run. The held-out runs (`held_out_runs`), each from
the study's rig and run:

- ``fast_moves``: the paper's moves `speed_factor` times as fast (each move and the run that
  much shorter);
- ``sinusoid``: every axis a sinusoid of `sine_amplitude` [m] at `sine_frequency` [Hz] about
  the home pose, for the study's duration;
- ``waypoints``: a path through home-relative waypoints at given fractions of the run, joined
  by the reference's quintic blends;
- ``payload``: the paper's run with the platform mass m_p times `payload_factor`.

Each gain set is run unrecorded on each (`run_held_out`, a study task), with its limb-1 SSE over
the whole run and after the settling window (`tuning.window`).
"""

from __future__ import annotations

import dataclasses
from typing import Sequence

from maryland_sim.base.config import Rig, Run
from maryland_sim.loop.runner import Case, Runner
from maryland_sim.model.references import check_workspace
from maryland_sim.studies.study.settings import ValidationSettings
from maryland_sim.studies.tuning.evaluation import set_threads
from maryland_sim.studies.tuning.window import head_run, simulate_with_window, window_steps

#: The held-out runs, in table order.
HELD_OUT = ("fast_moves", "sinusoid", "waypoints", "payload")


def held_out_runs(rig: Rig, run: Run, v: ValidationSettings) -> list[tuple[str, str, Rig, Run]]:
    """(name, description, rig, run) of each held-out run, from the study's rig and run; a run
    the rig cannot follow (beyond its workspace) raises ConfigError naming it."""
    ref = run.reference
    paper = dataclasses.replace(ref, kind="paper")
    fast = dataclasses.replace(paper, segment_duration=ref.segment_duration / v.speed_factor)
    sine = dataclasses.replace(ref, kind="sinusoid", sine_amplitude=tuple(v.sine_amplitude),
                               sine_frequency=(v.sine_frequency,) * 3, sine_phase=(0.0,) * 3)
    points = dataclasses.replace(
        ref, kind="waypoints",
        waypoint_times=tuple(round(f * run.duration, 9) for f in v.waypoint_fractions),
        waypoint_x=tuple(v.waypoint_x), waypoint_y=tuple(v.waypoint_y),
        waypoint_z=tuple(v.waypoint_z))
    heavy = dataclasses.replace(rig, masses=dataclasses.replace(
        rig.masses, m_p=rig.masses.m_p * v.payload_factor))
    amp = ", ".join(f"{a:g}" for a in v.sine_amplitude)
    out = [
        ("fast_moves", f"the paper's moves x{v.speed_factor:g} as fast", rig,
         dataclasses.replace(run, duration=run.duration / v.speed_factor, reference=fast)),
        ("sinusoid", f"xyz sinusoid ({amp}) m at {v.sine_frequency:g} Hz", rig,
         dataclasses.replace(run, reference=sine)),
        ("waypoints", f"{len(v.waypoint_fractions)} waypoints", rig,
         dataclasses.replace(run, reference=points)),
        ("payload", f"the paper's run, m_p x{v.payload_factor:g}", heavy,
         dataclasses.replace(run, reference=paper)),
    ]
    for name, _, r, u in out:
        check_workspace(r, u)
    return out


def run_held_out(name: str, rig: Rig, run: Run, sets: Sequence[tuple], settling: float,
                 threads: int) -> list[dict]:
    """Every gain set ((label, controller, ControllersConfig)) on one held-out run: records of
    limb 1's SSE [rad^2] over the whole run and after the settling window t_s [s] (None where
    unstable, or where the window leaves no step), and the effort above hold [V^2]."""
    set_threads(threads)
    cases = [Case((c, c, c), cfg, label=label) for label, c, cfg in sets]
    windowed = 0 < window_steps(run, settling) < run.steps
    head = Runner(rig, head_run(run, settling)) if windowed else None
    out = []
    for (label, controller, _), (r, settled) in zip(
            sets, simulate_with_window(Runner(rig, run), head, cases)):
        ok = bool(r.stable)
        out.append({"run": name, "label": label, "controller": controller, "stable": ok,
                    "failure": r.failure,
                    "sse_rad2": float(r.totals[1].sse_rad2) if ok else None,
                    "sse_rad2_after": (float(settled[1].sse_rad2)
                                       if ok and settled is not None else None),
                    "effort_above_hold": float(r.totals[1].effort_above_hold) if ok else None})
    return out
