"""The statistics of the study's comparisons, as pure functions of samples.

- `a12`: the Vargha-Delaney effect size A12 of two samples, the probability that a value drawn
  from the first is larger than one drawn from the second (ties count half): 0.5 = no effect,
  1 = every value of the first is larger, 0 = every one smaller;
- `a12_magnitude`: Vargha and Delaney's (2000) words for it (negligible, small, medium, large
  at |A12 - 0.5| of 0.06, 0.14, 0.21);
- `holm`: Holm's (1979) step-down adjustment of a family of p-values, which keeps the
  family-wise error rate at most alpha for any dependence between the tests;
- `bootstrap_interval`: the percentile bootstrap interval of a quantile of a sample (Efron and
  Tibshirani 1993, ch. 13), from a seeded generator: the same interval every time.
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


def bootstrap_interval(sample: ArrayLike, q: float, level: float = 0.95, resamples: int = 2000,
                       seed: int = 0) -> tuple[float, float]:
    """(low, high): the percentile bootstrap interval at confidence `level` of the q-th
    percentile (0..100: 50 the median) of `sample`. `resamples` resamples of the sample's size,
    drawn with replacement by numpy's Generator seeded with `seed`; the interval's ends are the
    (1 - level)/2 and (1 + level)/2 quantiles of the resamples' percentiles."""
    x = np.asarray(sample, float).ravel()
    if x.size == 0 or not np.all(np.isfinite(x)):
        raise ValueError(f"bootstrap_interval: expected a non-empty finite sample, got {x.size} "
                         "values" + ("" if x.size == 0 else " with a non-finite one"))
    if not 0.0 <= q <= 100.0 or not 0.0 < level < 1.0 or resamples < 1:
        raise ValueError(f"bootstrap_interval: expected q in [0, 100], level in (0, 1) and "
                         f"resamples >= 1, got {q}, {level}, {resamples}")
    rng = np.random.default_rng(seed)
    rows = rng.integers(0, x.size, size=(int(resamples), x.size))
    stats = np.percentile(x[rows], q, axis=1)
    tail = 100.0 * (1.0 - level) / 2.0
    low, high = np.percentile(stats, [tail, 100.0 - tail])
    return float(low), float(high)
