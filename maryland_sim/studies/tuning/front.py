"""The Pareto front of a search and the point chosen on it.

The front is the non-dominated set (pymoo's `NonDominatedSorting`, first front) of the final
population's stable members, without repeated gains, sorted by the objectives in order. The
chosen point is the front member nearest the ideal point after normalising each objective to
[0, 1] over the front [default, MODEL.md section 7].
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from pymoo.util.nds.non_dominated_sorting import NonDominatedSorting


def pareto_mask(F: np.ndarray) -> np.ndarray:
    """True where a row of F is non-dominated within F (minimisation); equal rows are kept."""
    F = np.atleast_2d(np.asarray(F, float))
    keep = np.zeros(F.shape[0], dtype=bool)
    if F.shape[0]:
        keep[NonDominatedSorting().do(F, only_non_dominated_front=True)] = True
    return keep


def choose_point(F: np.ndarray) -> int:
    """Index of the front member nearest the ideal point, each objective normalised to [0, 1].

    An objective that does not vary over the front normalises to 0. Ties go to the lowest index.
    """
    F = np.atleast_2d(np.asarray(F, float))
    lo, hi = F.min(axis=0), F.max(axis=0)
    span = np.where(hi > lo, hi - lo, 1.0)
    Z = (F - lo) / span
    return int(np.argmin(np.sqrt(np.sum(Z * Z, axis=1))))


class Front(NamedTuple):
    """A Pareto front: gains X (m, n_var), objectives F (m, n_obj), the chosen row."""

    X: np.ndarray
    F: np.ndarray
    chosen: int


def stable_front(X: np.ndarray, F: np.ndarray, stable: np.ndarray) -> Front:
    """The front of the rows of (X, F) where `stable`; at least one row must be stable."""
    X, F = np.asarray(X, float)[stable], np.asarray(F, float)[stable]
    on_front = pareto_mask(F)
    X, F = X[on_front], F[on_front]
    _, first = np.unique(np.round(X, 15), axis=0, return_index=True)
    first = np.sort(first)                      # keep the first of repeated gains, in order
    X, F = X[first], F[first]
    order = np.lexsort(F.T[::-1])               # by the first objective, then the next ...
    X, F = X[order], F[order]
    return Front(X, F, choose_point(F))
