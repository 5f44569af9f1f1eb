"""Figures of merit of a tracking run (MODEL.md section 9), shared by the runner and the bag analysis.

Both the offline closed-loop runner and the analysis of a recorded bag call `figures_of_merit`
on the same per-step arrays, so equal inputs give equal numbers by construction.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Sequence

import numpy as np

RAD2DEG = 180.0 / np.pi

#: Names and units of the figures, in report order.
FIGURES = {
    "sse_rad2": "rad^2", "sse_deg2": "deg^2", "iae": "rad*s", "itae": "rad*s^2",
    "rms": "rad", "max_abs": "rad", "effort": "V^2", "saturated_time": "s", "steps": "",
}


@dataclass(frozen=True)
class Figures:
    """Figures of merit of one limb over a span of control steps.

    sse_rad2 = sum e_k^2 [rad^2] (the paper's SSE), sse_deg2 the same in deg^2, iae = sum |e_k| T
    [rad s], itae = sum t_k |e_k| T [rad s^2], rms and max_abs of e [rad], effort = sum u_k^2 of the
    applied voltage [V^2], saturated_time = T x (steps with |u| at the limit) [s], steps = count.
    """

    sse_rad2: float
    sse_deg2: float
    iae: float
    itae: float
    rms: float
    max_abs: float
    effort: float
    saturated_time: float
    steps: int

    def as_dict(self) -> dict:
        return asdict(self)


def figures_of_merit(t: np.ndarray, error: np.ndarray, voltage: np.ndarray, period: float,
                     v_max: float, saturated: np.ndarray | None = None) -> Figures:
    """Figures of one limb from per-step samples t_k [s], e_k [rad] and applied u_k [V].

    `saturated` (bool per step) says where the command was clipped; without it a step counts as
    saturated when |u_k| >= v_max.
    """
    t = np.asarray(t, dtype=float)
    e = np.asarray(error, dtype=float)
    u = np.asarray(voltage, dtype=float)
    if not (t.shape == e.shape == u.shape) or e.ndim != 1:
        raise ValueError(f"t, error and voltage must be 1-D and of one length, got "
                         f"{t.shape}, {e.shape}, {u.shape}")
    n = e.size
    if n == 0:
        return Figures(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0)
    sse = float(np.sum(e * e))
    abs_e = np.abs(e)
    sat = (np.abs(u) >= v_max) if saturated is None else np.asarray(saturated, dtype=bool)
    return Figures(
        sse_rad2=sse,
        sse_deg2=sse * RAD2DEG ** 2,
        iae=float(np.sum(abs_e) * period),
        itae=float(np.sum(t * abs_e) * period),
        rms=float(np.sqrt(sse / n)),
        max_abs=float(np.max(abs_e)),
        effort=float(np.sum(u * u)),
        saturated_time=float(np.count_nonzero(sat) * period),
        steps=int(n),
    )


@dataclass(frozen=True)
class Segment:
    """A span of steps [start, stop) of one limb run by one controller."""

    start: int
    stop: int
    controller: str
    epoch: int


def controller_segments(controllers: Sequence[str], epochs: Sequence[int] | None = None) -> list[Segment]:
    """Split a per-step sequence of controller names (and switch epochs) into contiguous segments.

    A new segment starts wherever the epoch changes, or, without epochs, the name changes.
    """
    n = len(controllers)
    if n == 0:
        return []
    keys = list(epochs) if epochs is not None else list(controllers)
    out, start = [], 0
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
    over [t_k, t_k+1] [V], saturated (bool), controller name and switch epoch per step.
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

    def __len__(self) -> int:
        return int(self.step.size)


def limb_report(series: LimbSeries, period: float, v_max: float) -> dict:
    """Figures of one limb over the whole record and per controller segment.

    Returns ``{"total": Figures, "segments": [(Segment, Figures), ...]}``.
    """
    total = figures_of_merit(series.t, series.error, series.voltage, period, v_max, series.saturated)
    segs = []
    for seg in controller_segments(list(series.controller), list(series.epoch)):
        sl = slice(seg.start, seg.stop)
        segs.append((seg, figures_of_merit(series.t[sl], series.error[sl], series.voltage[sl],
                                           period, v_max, series.saturated[sl])))
    return {"total": total, "segments": segs}
