"""Objectives of a tuning search: a figure of merit of one limb, or of all three, to minimise."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Mapping, Sequence

from maryland_sim.base.config import ConfigError, Run
from maryland_sim.loop.metrics import FIGURES

#: Figures that can be objectives (every `metrics.Figures` field but the step count).
OBJECTIVE_FIELDS = tuple(f for f in FIGURES if f != "steps")
#: The paper's w1 = sum e11^2 (limb-1 SSE, rad^2) and w2 = sum u1^2 (limb-1 effort, V^2).
DEFAULT_OBJECTIVES = ("sse_rad2:1", "effort:1")


@dataclass(frozen=True)
class Objective:
    """A figure of merit to minimise: `figure` of `limb` (1-3), or summed over the limbs (0)."""

    figure: str
    limb: int = 1

    @classmethod
    def parse(cls, text: str, source: str = "--objective") -> "Objective":
        """``FIGURE[:LIMB]``, e.g. ``sse_rad2:1``, ``effort:1``, ``iae:all``; LIMB defaults to 1."""
        if not isinstance(text, str):
            raise ConfigError(f"{source}: expected FIGURE:LIMB, e.g. 'sse_rad2:1', got {text!r}")
        parts = text.strip().split(":")
        figure = parts[0].strip()
        if figure not in OBJECTIVE_FIELDS:
            raise ConfigError(f"{source}: unknown figure {figure!r} in {text!r}; expected one of "
                              + ", ".join(OBJECTIVE_FIELDS))
        if len(parts) > 2:
            raise ConfigError(f"{source}: expected FIGURE:LIMB, e.g. 'sse_rad2:1', got {text!r}")
        limb_s = parts[1].strip() if len(parts) == 2 else "1"
        if limb_s == "all":
            return cls(figure, 0)
        if limb_s not in ("1", "2", "3"):
            raise ConfigError(f"{source}: limb {limb_s!r} in {text!r} must be 1, 2, 3 or all")
        return cls(figure, int(limb_s))

    @property
    def name(self) -> str:
        """Column name, e.g. ``sse_rad2_limb1`` or ``effort_all``."""
        return f"{self.figure}_" + (f"limb{self.limb}" if self.limb else "all")

    @property
    def label(self) -> str:
        """Axis label, e.g. ``sse_rad2, limb 1 [rad^2]``."""
        where = f"limb {self.limb}" if self.limb else "sum of limbs"
        unit = FIGURES[self.figure]
        return f"{self.figure}, {where}" + (f" [{unit}]" if unit else "")

    def value(self, totals: Mapping[int, Any]) -> float:
        """This objective from a CaseResult's per-limb `totals` (in the figure's unit)."""
        if self.limb:
            return float(getattr(totals[self.limb], self.figure))
        return float(sum(getattr(totals[i], self.figure) for i in (1, 2, 3)))

    def stable_bound(self, run: Run, v_max: float) -> float:
        """An upper bound of this objective over any stable run of `run` (|e| <= the run's error
        bound and |u| <= `v_max` [V] at every step), in the figure's unit."""
        n, T = run.steps, run.period
        e_max = math.radians(run.error_bound_deg)
        per_limb = {
            "sse_rad2": n * e_max ** 2,
            "sse_deg2": n * run.error_bound_deg ** 2,
            "iae": n * T * e_max,
            "itae": T * T * e_max * n * (n - 1) / 2.0,
            "rms": e_max,
            "max_abs": e_max,
            "effort": n * v_max ** 2,
            # |u| <= V_max and, for a reachable pose, |u_hold| <= V_max; so |difference| <= 2 V_max
            "effort_above_hold": n * (2.0 * v_max) ** 2,
            "activity": n * (2.0 * v_max) ** 2,
            "saturated_time": n * T,
        }[self.figure]
        bound = per_limb * (3 if self.limb == 0 else 1)
        return max(bound, 1e-300)


def parse_objectives(items: Sequence[str], source: str) -> tuple[Objective, ...]:
    """Objectives from their ``FIGURE:LIMB`` texts; at least one, no repeats."""
    if isinstance(items, str) or not isinstance(items, (list, tuple)) or not items:
        raise ConfigError(f"{source}: expected a non-empty list of FIGURE:LIMB texts, e.g. "
                          f"{list(DEFAULT_OBJECTIVES)!r}, got {items!r}")
    objs = tuple(Objective.parse(t, source) for t in items)
    seen = set()
    for o in objs:
        if o in seen:
            raise ConfigError(f"{source}: objective {o.name} is given twice")
        seen.add(o)
    return objs
