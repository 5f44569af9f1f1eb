"""The statistics of the study's comparisons, as pure functions of samples.

- `a12`: the Vargha-Delaney effect size A12 of two samples, the probability that a value drawn
  from the first is larger than one drawn from the second (ties count half): 0.5 = no effect,
  1 = every value of the first is larger, 0 = every one smaller;
- `a12_magnitude`: Vargha and Delaney's (2000) words for it (negligible, small, medium, large
  at |A12 - 0.5| of 0.06, 0.14, 0.21);
- `holm`: Holm's (1979) step-down adjustment of a family of p-values, which keeps the
  family-wise error rate at most alpha for any dependence between the tests.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

#: Vargha and Delaney's thresholds on |A12 - 0.5|: below the first, negligible; and so on.
A12_THRESHOLDS = ((0.06, "negligible"), (0.14, "small"), (0.21, "medium"))


def a12(x: ArrayLike, y: ArrayLike) -> float:
    """A12 of sample x over sample y: P(X > Y) + P(X = Y) / 2, from every pair (x_i, y_j)."""
    a, b = np.asarray(x, float).ravel(), np.asarray(y, float).ravel()
    if a.size == 0 or b.size == 0:
        raise ValueError(f"a12: expected two non-empty samples, got sizes {a.size} and {b.size}")
    if not (np.all(np.isfinite(a)) and np.all(np.isfinite(b))):
        raise ValueError("a12: the samples must be finite")
    greater = np.count_nonzero(a[:, None] > b[None, :])
    ties = np.count_nonzero(a[:, None] == b[None, :])
    return float((greater + 0.5 * ties) / (a.size * b.size))


def a12_magnitude(value: float) -> str:
    """Vargha and Delaney's word for the size of an effect A12 (in [0, 1])."""
    distance = abs(float(value) - 0.5)
    for limit, word in A12_THRESHOLDS:
        if distance < limit:
            return word
    return "large"


def holm(p_values: ArrayLike, alpha: float = 0.05) -> tuple[np.ndarray, np.ndarray]:
    """(adjusted p-values, rejected) of a family of m tests, in the order given.

    Holm's step-down rule: sort the p-values ascending, p_(1) <= ... <= p_(m); reject H_(1),
    H_(2), ... while p_(i) <= alpha / (m - i + 1) and stop at the first that is not. The
    adjusted p-value of H_(i) is max over j <= i of min(1, (m - j + 1) p_(j)), so a test is
    rejected exactly when its adjusted p-value is <= alpha.
    """
    p = np.asarray(p_values, float).ravel()
    if not 0.0 < alpha < 1.0:
        raise ValueError(f"holm: alpha must be in (0, 1), got {alpha}")
    if np.any(~np.isfinite(p)) or np.any((p < 0.0) | (p > 1.0)):
        raise ValueError(f"holm: p-values must lie in [0, 1], got {p.tolist()}")
    m = p.size
    order = np.argsort(p, kind="stable")
    scaled = np.minimum(1.0, (m - np.arange(m)) * p[order])
    adjusted = np.empty(m)
    adjusted[order] = np.maximum.accumulate(scaled) if m else scaled
    return adjusted, adjusted <= alpha
