"""How good a front is, and which gains to choose from it.

- `merged_front`: the non-dominated set of a controller's fronts over all seeds;
- `hv_space` / `hypervolume`: pymoo's HV indicator in one space for all four controllers,
  (log10(max(SSE, floor) / SSE_pid), effort / effort_pid) with PID at the paper's gains as the
  unit, and one reference point (log10 r_sse, r_effort) (config `hv_reference`); a front member
  beyond the reference adds nothing. The SSE axis is floored at the resolution floor
  (`sse_floor`: n q^2 / 12, what an encoder of resolution q leaves over n steps), so decades of
  SSE below what a sensor can see count for nothing;
- `rank_tests`: scipy's two-sided Mann-Whitney U test of the per-seed hypervolumes of every pair,
  with the Vargha-Delaney A12 beside each p-value and Holm's correction over the family of all
  the pairs of one study (`statistics`);
- `choose_at_budget`: the least SSE with the effort objective within a budget;
- `choose_log_knee`: the member nearest the ideal point after normalising log10 of each objective
  to [0, 1] over the front (a knee that the front's long tails do not decide);
- `bound_hits`: every chosen gain within 1 % of a bound, with the share of unstable candidates
  the searches evaluated near that bound (high: stability limits the range there).
"""

from __future__ import annotations

import itertools
import math
from typing import Any, Mapping, Sequence

import numpy as np

from maryland_sim.studies.study.statistics import a12, a12_magnitude, holm
from maryland_sim.studies.tuning.front import pareto_mask

BOUND_MARGIN = 0.01      # a gain within 1 % of its range from a bound "sits on" it
NEAR_BOUND = 0.05        # candidates within 5 % of the range from a bound count as near it
UNSTABLE_LIMITS = 0.5    # more than half of those unstable: stability limits the range
RANK_ALPHA = 0.05        # family-wise error rate of the rank tests (Holm)


def merged_front(fronts: Sequence[tuple]) -> tuple:
    """(X, F) of the non-dominated members of the union of (X, F) fronts, sorted by SSE."""
    X = np.concatenate([np.atleast_2d(x) for x, _ in fronts])
    F = np.concatenate([np.atleast_2d(f) for _, f in fronts])
    keep = pareto_mask(F)
    X, F = X[keep], F[keep]
    _, first = np.unique(np.round(F, 12), axis=0, return_index=True)
    X, F = X[np.sort(first)], F[np.sort(first)]
    order = np.lexsort(F.T[::-1])
    return X[order], F[order]


def sse_floor(steps: int, resolution: float) -> float:
    """The resolution floor of an SSE [rad^2] over `steps` steps of a sensor of resolution q
    [rad]: n q^2 / 12, the SSE of a uniform quantisation error of width q (0 when q is 0)."""
    if steps < 0 or not resolution >= 0.0:
        raise ValueError(f"sse_floor: expected steps >= 0 and a resolution >= 0 rad, got "
                         f"{steps} and {resolution}")
    return float(steps) * float(resolution) ** 2 / 12.0


def hv_space(F: np.ndarray, unit: Sequence[float], floor: float = 0.0) -> np.ndarray:
    """Objectives (SSE, effort) in the hypervolume's space: (log10(max(SSE, floor) / unit0),
    effort / unit1); `floor` [the SSE's unit] 0 = none."""
    F = np.atleast_2d(np.asarray(F, float))
    sse = np.maximum(F[:, 0], floor) if floor > 0.0 else F[:, 0]
    return np.column_stack([np.log10(sse / unit[0]), F[:, 1] / unit[1]])


def hv_reference_point(reference: Sequence[float]) -> np.ndarray:
    return np.array([math.log10(reference[0]), float(reference[1])])


def hypervolume(F: np.ndarray, unit: Sequence[float], reference: Sequence[float],
                floor: float = 0.0) -> float:
    """pymoo's hypervolume of front F (SSE, effort) in `hv_space` (SSE floored at `floor`), to
    the reference point."""
    from pymoo.indicators.hv import HV

    Z = hv_space(F, unit, floor)
    ref = hv_reference_point(reference)
    Z = Z[np.all(Z < ref, axis=1)]
    return float(HV(ref_point=ref)(Z)) if Z.shape[0] else 0.0


def rank_tests(hv: Mapping[str, Sequence[float]], alpha: float = RANK_ALPHA) -> list:
    """Two-sided Mann-Whitney U test of the hypervolumes over seeds, every pair (a, b) of
    controllers, with A12 = P(HV_a > HV_b) and Holm's adjusted p-value over the family of all
    the pairs given (rejected: the pair differs at family-wise error rate `alpha`)."""
    from scipy.stats import mannwhitneyu

    out: list[dict[str, Any]] = []
    for a, b in itertools.combinations(hv, 2):
        x, y = np.asarray(hv[a], float), np.asarray(hv[b], float)
        if np.all(x == x[0]) and np.all(y == x[0]):
            p, u = 1.0, float(len(x) * len(y) / 2)
        else:
            res = mannwhitneyu(x, y, alternative="two-sided")
            p, u = float(res.pvalue), float(res.statistic)
        effect = a12(x, y)
        out.append({"a": a, "b": b, "U": u, "p_value": p, "A12": effect,
                    "magnitude": a12_magnitude(effect),
                    "median_a": float(np.median(x)), "median_b": float(np.median(y))})
    if out:
        adjusted, rejected = holm([t["p_value"] for t in out], alpha)
        for t, p_adj, rej in zip(out, adjusted, rejected):
            t["p_holm"], t["rejected_holm"] = float(p_adj), bool(rej)
    return out


def choose_at_budget(F: np.ndarray, budget: float) -> tuple:
    """(row, within): the least-SSE member whose effort is <= budget, or (no member is) the
    least-effort member, with within False."""
    F = np.atleast_2d(F)
    ok = np.flatnonzero(F[:, 1] <= budget)
    if ok.size:
        return int(ok[np.argmin(F[ok, 0])]), True
    return int(np.argmin(F[:, 1])), False


def choose_log_knee(F: np.ndarray) -> int:
    """The member nearest the ideal point, log10 of each objective normalised to [0, 1]."""
    L = np.log10(np.maximum(np.atleast_2d(F), 1e-300))
    lo, hi = L.min(axis=0), L.max(axis=0)
    Z = (L - lo) / np.where(hi > lo, hi - lo, 1.0)
    return int(np.argmin(np.sqrt(np.sum(Z * Z, axis=1))))


def bound_hits(names: Sequence[str], x: np.ndarray, lower: np.ndarray, upper: np.ndarray,
               archive_X: np.ndarray, archive_stable: np.ndarray, validity=None,
               log=None) -> list:
    """Every gain of x within BOUND_MARGIN of the range from a bound, with the share of the
    archive's candidates near that bound that were unstable, and whether the bound is the end of
    the range the controller accepts (`validity`: (low, high) arrays; None: unknown). A gain
    searched on a log scale (`log`, per gain) is measured in log10, as the search saw it."""
    out = []
    v_lo, v_hi = validity if validity is not None else (np.full(len(names), np.nan),) * 2
    log = np.zeros(len(names), dtype=bool) if log is None else np.asarray(log, dtype=bool)

    def scaled(v, j):
        return np.log10(v) if log[j] else v

    for j, n in enumerate(names):
        span = scaled(upper[j], j) - scaled(lower[j], j)
        for side, bound in (("lower", lower[j]), ("upper", upper[j])):
            if abs(scaled(x[j], j) - scaled(bound, j)) > BOUND_MARGIN * span:
                continue
            near = np.abs(scaled(archive_X[:, j], j) - scaled(bound, j)) <= NEAR_BOUND * span
            share = (float(np.mean(~archive_stable[near])) if np.any(near) else float("nan"))
            out.append({"gain": n, "value": float(x[j]), "side": side, "bound": float(bound),
                        "near_candidates": int(np.count_nonzero(near)),
                        "unstable_share_near": share,
                        "stability_limits": bool(share > UNSTABLE_LIMITS),
                        "at_validity_limit": bool(bound == (v_lo[j] if side == "lower"
                                                            else v_hi[j]))})
    return out
