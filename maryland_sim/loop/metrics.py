"""Figures of merit of a tracking run (MODEL.md section 9), shared by the runner and the bag
analysis.

One definition: every figure is summed step by step by `step.accumulate_figures` and finished by
`figures_from_accumulator`. The runner does so inside its compiled loop (a run not recorded);
`figures_of_merit` does so over recorded per-step arrays (the runner's series, a bag). Equal
inputs give equal numbers, to the bit, by construction.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, fields, replace
from typing import Sequence

import numpy as np

from maryland_sim.loop.step import (
    ACC_ABS,
    ACC_ACTIVITY,
    ACC_COUNT,
    ACC_EFFORT,
    ACC_HOLD,
    ACC_MAXABS,
    ACC_SAT,
    ACC_SIZE,
    ACC_SSE,
    ACC_TABS,
    accumulate_series,
)

RAD2DEG = 180.0 / np.pi

def _figure(unit: str, description: str):
    """A figure of merit: a field of `Figures` with its unit and meaning (the one declaration)."""
    return field(metadata={"unit": unit, "description": description})


@dataclass(frozen=True)
class Figures:
    """Figures of merit of one limb over a span of control steps (MODEL.md section 9).

    Each field declares its unit and meaning; `FIGURES` and every list of figure names (report
    columns, CSV columns, tuning objectives) come from these fields, in this order.
    """

    sse_rad2: float = _figure("rad^2", "sum e_k^2 (the paper's SSE)")
    sse_deg2: float = _figure("deg^2", "the SSE in degrees")
    iae: float = _figure("rad*s", "sum |e_k| T")
    itae: float = _figure("rad*s^2", "sum t_k |e_k| T")
    rms: float = _figure("rad", "root mean square of e")
    max_abs: float = _figure("rad", "max |e_k|")
    effort: float = _figure("V^2", "sum u_k^2 of the applied voltage (the paper's w2)")
    effort_above_hold: float = _figure(
        "V^2", "sum (u_k - u_hold,k)^2, u_hold,k the static voltage holding the limb at the "
               "reference pose of step k (`runner.holding_voltages`)")
    activity: float = _figure("V^2", "sum (u_k - u_k-1)^2 (u_-1 = 0: the motor starts unpowered)")
    saturated_time: float = _figure("s", "T x steps whose voltage was clipped to +/- V_max")
    steps: int = _figure("", "the number of steps")

    def as_dict(self) -> dict:
        return asdict(self)


#: {figure name: unit}, in report order: the figures registry.
FIGURES: dict[str, str] = {f.name: f.metadata["unit"] for f in fields(Figures)}


def figures_from_accumulator(acc: np.ndarray, period: float) -> Figures:
    """Figures of one limb from its accumulated sums (`step.ACC_*` layout) and period T [s]."""
    n = int(acc[ACC_COUNT])
    sse = float(acc[ACC_SSE])
    return Figures(
        sse_rad2=sse,
        sse_deg2=sse * RAD2DEG ** 2,
        iae=float(acc[ACC_ABS] * period),
        itae=float(acc[ACC_TABS] * period),
        rms=math.sqrt(sse / n) if n else 0.0,
        max_abs=float(acc[ACC_MAXABS]),
        effort=float(acc[ACC_EFFORT]),
        effort_above_hold=float(acc[ACC_HOLD]),
        activity=float(acc[ACC_ACTIVITY]),
        saturated_time=float(acc[ACC_SAT] * period),
        steps=n,
    )


def figures_of_merit(t: np.ndarray, error: np.ndarray, voltage: np.ndarray, period: float,
                     v_max: float, saturated: np.ndarray | None = None,
                     hold: np.ndarray | None = None, u_before: float = 0.0) -> Figures:
    """Figures of one limb from per-step samples t_k [s], e_k [rad] and applied u_k [V].

    `saturated` (bool per step) is the record's flag: the voltage was clipped (|u_raw| > V_max).
    A record without flags counts a step as saturated when its voltage is at the rail,
    |u_k| >= v_max (the raw output is not known then). `hold` [V] per step is the static holding
    voltage at the reference pose (None: not known, e.g. a bag: effort_above_hold is then NaN);
    `u_before` [V] the voltage applied before the first sample (0 at the start of a run).
    """
    t = np.ascontiguousarray(t, dtype=float)
    e = np.ascontiguousarray(error, dtype=float)
    u = np.ascontiguousarray(voltage, dtype=float)
    if not (t.shape == e.shape == u.shape) or e.ndim != 1:
        raise ValueError(f"t, error and voltage must be 1-D and of one length, got "
                         f"{t.shape}, {e.shape}, {u.shape}")
    sat = (np.abs(u) >= v_max) if saturated is None else np.asarray(saturated, dtype=bool)
    if sat.shape != e.shape:
        raise ValueError(f"saturated must have one flag per step ({e.size}), got {sat.shape}")
    h = np.zeros_like(e) if hold is None else np.ascontiguousarray(hold, dtype=float)
    if h.shape != e.shape:
        raise ValueError(f"hold must have one voltage per step ({e.size}), got {h.shape}")
    acc = np.zeros(ACC_SIZE)
    accumulate_series(acc, t, e, u, np.ascontiguousarray(sat), h, float(u_before))
    figures = figures_from_accumulator(acc, period)
    return figures if hold is not None else replace(figures, effort_above_hold=math.nan)


@dataclass(frozen=True)
class Segment:
    """A span of steps [start, stop) of one limb run by one controller."""

    start: int
    stop: int
    controller: str
    epoch: int


def controller_segments(controllers: Sequence[str],
                        epochs: Sequence[int] | None = None) -> list[Segment]:
    """Split a per-step sequence of controller names (and switch epochs) into contiguous segments.

    A new segment starts wherever the epoch changes, or, without epochs, the name changes.
    """
    n = len(controllers)
    if n == 0:
        return []
    keys = list(epochs) if epochs is not None else list(controllers)
    out: list[Segment] = []
    start = 0
    for k in range(1, n + 1):
        if k == n or keys[k] != keys[start]:
            out.append(Segment(start, k, str(controllers[start]),
                               int(epochs[start]) if epochs is not None else len(out)))
            start = k
    return out


@dataclass
class LimbSeries:
    """Per-step record of one limb: what the runner produces and what a bag analysis rebuilds.

    Arrays of one length n, indexed by control step: step k, t_k [s], error e_k [rad],
    error_rate [rad/s], reference theta_ref [rad], position theta [rad], voltage u_k applied
    over [t_k, t_k+1] [V], saturated (bool: that voltage was clipped, |u_raw| > V_max), controller
    name and switch epoch per step; hold: the static holding voltage at the reference pose per
    step [V] (None where not known, e.g. a bag).
    """

    step: np.ndarray
    t: np.ndarray
    error: np.ndarray
    error_rate: np.ndarray
    reference: np.ndarray
    position: np.ndarray
    voltage: np.ndarray
    saturated: np.ndarray
    controller: np.ndarray
    epoch: np.ndarray
    hold: np.ndarray | None = None

    def __len__(self) -> int:
        return int(self.step.size)


def limb_report(series: LimbSeries, period: float, v_max: float) -> dict:
    """Figures of one limb over the whole record and per controller segment.

    Returns ``{"total": Figures, "segments": [(Segment, Figures), ...]}``.
    """
    hold = series.hold
    total = figures_of_merit(series.t, series.error, series.voltage, period, v_max,
                             series.saturated, hold)
    segs = []
    for seg in controller_segments(list(series.controller), list(series.epoch)):
        sl = slice(seg.start, seg.stop)
        before = float(series.voltage[seg.start - 1]) if seg.start > 0 else 0.0
        segs.append((seg, figures_of_merit(series.t[sl], series.error[sl], series.voltage[sl],
                                           period, v_max, series.saturated[sl],
                                           None if hold is None else hold[sl], before)))
    return {"total": total, "segments": segs}
