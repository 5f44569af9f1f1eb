"""Fuzzy inference of the LLFC and of the FOFP-FOPID pre-compensator (MODEL.md section 6).

Inputs X1, X2 (dimensionless) each have two fuzzy sets, ``mu_p(X) = 1 / (1 + exp(-X))`` and
``mu_n = 1 - mu_p``.  The output universe is y in [-10, 10] with sets
``n.l = exp(-(y + 5)^2)``, ``zero = exp(-y^2)``, ``p.l = exp(-(y - 5)^2)``.
LLFC rules: (p, p) -> n.l, (p, n) -> zero, (n, p) -> zero, (n, n) -> p.l, giving F_LL(X1, X2).
The pre-compensator's rules swap n.l and p.l, so its surface is exactly ``-F_LL``.

Inference:

* ``mamdani`` [default]: AND = min, implication = min, aggregation = max, centroid
  ``sum y_i mu(y_i) / sum mu(y_i)`` on a uniform grid of `grid_points` points over [-10, 10].
  Default 1001 points: against a 200001-point grid the surface is within 1.0e-4 (RMS 1.9e-5) on
  X1, X2 in [-8, 8] (201 points: 2.6e-3; 401: 6.9e-4; the error falls as h^2 from the min-kinks).
  The kernel evaluates that grid centroid *exactly* (to round-off, ~2e-14, tested against the
  direct sum) at a cost independent of the grid size (the direct sum's grows with it): on
  y > 0 the output sets are ordered (n.l < zero and
  n.l < p.l everywhere, zero > p.l for y < 2.5 and p.l >= zero beyond), so the clipped aggregate
  is, piece by piece, either a plateau at a rule strength or one raw set; the pieces' ends follow
  from ``|y - c| <= sqrt(-ln w)`` (estimated, then found exactly on the stored values) and
  their sums from prefix sums of the stored sets.  y < 0 is the mirror image with the
  strengths of n.l and p.l swapped.
* ``product``: AND = product, weighted average of the rule consequents' peaks (-5, 0, 0, 5);
  closed form ``F_LL = -2.5 (tanh(X1/2) + tanh(X2/2))``.

Block layout (at offset ``f`` of a gains vector; see ``fuzzy_block``):
``FZ_INFERENCE`` (INF_MAMDANI/INF_PRODUCT), ``FZ_LEN``, ``FZ_H`` (grid points with y > 0),
``FZ_CENTER`` (1 if y = 0 is a grid point), ``FZ_Y0`` (first y > 0), ``FZ_STEP`` (grid step h),
``FZ_INV_STEP`` (1/h), ``FZ_J25`` (count of points with zero > p.l), ``FZ_J5`` (index of the
p.l peak),
``FZ_E25`` (exp(-25) = n.l(0) = p.l(0)), then from ``FZ_ARR``: N[H], Z[H], P[H] (the sets on
y > 0), and prefix sums (H+1 each) SN0, SN1, SZ0, SZ1, SP0, SP1, SY1 with
``SM0[k] = sum_{j<k} M_j``, ``SM1[k] = sum_{j<k} y_j M_j``, ``SY1[k] = sum_{j<k} y_j``.
"""

from __future__ import annotations

import functools
import math

import numpy as np
from numba import njit

from .fractional import KERNEL_OPTIONS

INF_MAMDANI = 0
INF_PRODUCT = 1
INFERENCES = {"mamdani": INF_MAMDANI, "product": INF_PRODUCT}

DEFAULT_GRID_POINTS = 1001
Y_MIN, Y_MAX = -10.0, 10.0
OUT_CENTRES = (-5.0, 0.0, 5.0)   # peaks of n.l, zero, p.l

(FZ_INFERENCE, FZ_LEN, FZ_H, FZ_CENTER, FZ_Y0, FZ_STEP, FZ_INV_STEP, FZ_J25, FZ_J5, FZ_E25,
 FZ_ARR) = range(11)
# array order after FZ_ARR: N, Z, P (H each), then SN0, SN1, SZ0, SZ1, SP0, SP1, SY1 (H+1 each)
A_N, A_Z, A_P = 0, 1, 2
P_SN0, P_SN1, P_SZ0, P_SZ1, P_SP0, P_SP1, P_SY1 = range(7)


def output_grid(grid_points: int) -> np.ndarray:
    """The full uniform output grid over [-10, 10], exactly symmetric about 0."""
    y_pos, center = _positive_grid(grid_points)
    return np.concatenate([-y_pos[::-1], [0.0] if center else [], y_pos])


def _positive_grid(grid_points: int) -> tuple[np.ndarray, bool]:
    g = int(grid_points)
    if g != grid_points or g < 11:
        raise ValueError(f"grid_points must be an integer >= 11, got {grid_points!r}")
    if g % 2:
        h_count = (g - 1) // 2
        return Y_MAX * np.arange(1, h_count + 1) / h_count, True
    h_count = g // 2
    return (2.0 * np.arange(h_count) + 1.0) * Y_MAX / (g - 1), False


@functools.lru_cache(maxsize=16)
def _fuzzy_block_cached(inference: str, grid_points: int) -> np.ndarray:
    if inference not in INFERENCES:
        raise ValueError(f"unknown inference {inference!r}; expected one of "
                         + ", ".join(INFERENCES))
    y, center = _positive_grid(grid_points)
    h = y.size
    n_set, z_set, p_set = np.exp(-(y + 5.0) ** 2), np.exp(-y ** 2), np.exp(-(y - 5.0) ** 2)
    j25 = int(np.count_nonzero(z_set > p_set))
    j5 = int(np.argmax(p_set))
    # the structure the kernel relies on, checked on the stored values
    ok = (np.all(n_set < z_set) and np.all(n_set < p_set) and np.all(np.diff(z_set) < 0)
          and np.all(np.diff(n_set) < 0) and np.all(np.diff(p_set[:j5 + 1]) > 0)
          and np.all(np.diff(p_set[j5:]) <= 0) and np.all(z_set[:j25] > p_set[:j25])
          and np.all(z_set[j25:] <= p_set[j25:]) and j25 <= j5)
    if not ok:  # pragma: no cover - holds for every grid with >= 11 points
        raise ValueError(f"output grid of {grid_points} points breaks the kernel's ordering")
    pre = lambda v: np.concatenate([[0.0], np.cumsum(v)])  # noqa: E731
    arrays = [n_set, z_set, p_set, pre(n_set), pre(y * n_set), pre(z_set), pre(y * z_set),
              pre(p_set), pre(y * p_set), pre(y)]
    blk = np.concatenate([np.zeros(FZ_ARR)] + arrays)
    blk[FZ_INFERENCE] = INFERENCES[inference]
    blk[FZ_LEN] = blk.size
    blk[FZ_H] = h
    blk[FZ_CENTER] = 1.0 if center else 0.0
    blk[FZ_Y0] = y[0]
    blk[FZ_STEP] = y[1] - y[0]
    blk[FZ_INV_STEP] = 1.0 / blk[FZ_STEP]
    blk[FZ_J25], blk[FZ_J5] = j25, j5
    blk[FZ_E25] = math.exp(-25.0)
    return blk


def fuzzy_block(inference: str = "mamdani", grid_points: int = DEFAULT_GRID_POINTS) -> np.ndarray:
    """A fresh copy of the fuzzy block for `inference` and `grid_points` (layout above)."""
    return _fuzzy_block_cached(inference, int(grid_points)).copy()


# --------------------------------------------------------------------------------------------
# Kernels
# --------------------------------------------------------------------------------------------
@njit(**KERNEL_OPTIONS)
def sigmoid(x):
    """mu_p(x) = 1 / (1 + exp(-x))."""
    return 1.0 / (1.0 + math.exp(-x))


@njit(**KERNEL_OPTIONS)
def llfc_product(x1, x2):
    """F_LL by product inference and weighted average of the consequents' peaks (general form)."""
    p1 = sigmoid(x1)
    p2 = sigmoid(x2)
    n1 = 1.0 - p1
    n2 = 1.0 - p2
    w_pp, w_pn, w_np, w_nn = p1 * p2, p1 * n2, n1 * p2, n1 * n2
    num = w_pp * OUT_CENTRES[0] + (w_pn + w_np) * OUT_CENTRES[1] + w_nn * OUT_CENTRES[2]
    return num / (w_pp + w_pn + w_np + w_nn)


@njit(**KERNEL_OPTIONS)
def _strengths(x1, x2):
    p1 = sigmoid(x1)
    p2 = sigmoid(x2)
    n1 = 1.0 - p1
    n2 = 1.0 - p2
    w1 = min(p1, p2)                       # R1 (p, p) -> n.l
    w4 = min(n1, n2)                       # R4 (n, n) -> p.l
    wz = max(min(p1, n2), min(n1, p2))     # R2, R3 -> zero, aggregated by max
    return w1, wz, w4


@njit(**KERNEL_OPTIONS)
def llfc_mamdani_direct(g, f, x1, x2):
    """Mamdani F_LL by the direct O(grid) sum: the reference the fast kernel is tested against."""
    if x1 != x1 or x2 != x2:
        return np.nan
    w1, wz, w4 = _strengths(x1, x2)
    h = int(g[f + FZ_H])
    a = f + FZ_ARR
    y0, dy = g[f + FZ_Y0], g[f + FZ_STEP]
    num = 0.0
    den = 0.0
    for j in range(h):
        n, z, p = g[a + j], g[a + h + j], g[a + 2 * h + j]
        cz = min(wz, z)
        mu_pos = max(max(min(w1, n), cz), min(w4, p))   # at +y_j
        mu_neg = max(max(min(w1, p), cz), min(w4, n))   # at -y_j (n.l(-y) = p.l(y))
        num += (y0 + j * dy) * (mu_pos - mu_neg)
        den += mu_pos + mu_neg
    if g[f + FZ_CENTER] != 0.0:
        e25 = g[f + FZ_E25]
        den += max(max(min(w1, e25), wz), min(w4, e25))
    return num / den


@njit(**KERNEL_OPTIONS)
def _log1p_exp_abs(E, x):
    """log(1 + exp(-|x|)) to 3e-5 from E = exp(-x) (Pade [3/3] of log1p): an estimate."""
    t = E if x >= 0.0 else 1.0 / E
    return t * (60.0 + t * (60.0 + 11.0 * t)) / (60.0 + t * (90.0 + t * (36.0 + 3.0 * t)))


@njit(**KERNEL_OPTIONS)
def _strengths_radii(x1, x2):
    """`_strengths` (the same bits) and estimates of the radii sqrt(-ln w) of each strength w
    (|y - c| below which exp(-(y - c)^2) >= w), to about 1e-4 of a grid step or better away
    from w = 1: where the aggregate's pieces end (`_half_sums`), which the splits then find
    exactly from wherever they start. -ln mu_p(x) = max(-x, 0) + log(1 + exp(-|x|)) and
    -ln mu_n(x) = max(x, 0) + the same, from the exp the memberships are made of: no log."""
    E1 = math.exp(-x1)
    E2 = math.exp(-x2)
    p1 = 1.0 / (1.0 + E1)                  # sigmoid(x1), sigmoid(x2)
    p2 = 1.0 / (1.0 + E2)
    n1 = 1.0 - p1
    n2 = 1.0 - p2
    w1 = min(p1, p2)
    w4 = min(n1, n2)
    wz = max(min(p1, n2), min(n1, p2))
    s1 = _log1p_exp_abs(E1, x1)
    s2 = _log1p_exp_abs(E2, x2)
    lp1, ln1 = max(-x1, 0.0) + s1, max(x1, 0.0) + s1
    lp2, ln2 = max(-x2, 0.0) + s2, max(x2, 0.0) + s2
    return (w1, wz, w4, math.sqrt(max(lp1, lp2)), math.sqrt(min(max(lp1, ln2), max(ln1, lp2))),
            math.sqrt(max(ln1, ln2)))


@njit(**KERNEL_OPTIONS)
def _count_le(q, h):
    """Number of grid indices j in [0, h] with j <= q (q in index units)."""
    if not q >= 0.0:
        return 0
    if q >= h:
        return h
    return int(q) + 1


@njit(**KERNEL_OPTIONS)
def _first_ge(q, h):
    """Smallest grid index j in [0, h] with j >= q."""
    if not q > 0.0:
        return 0
    if q > h:
        return h
    k = int(q)
    return k + 1 if k < q else k


@njit(**KERNEL_OPTIONS)
def _split_dec(g, a, w, lo, hi, k):
    """First k in [lo, hi] with M_j >= w before and M_j < w from k on (M decreasing)."""
    if k < lo:
        k = lo
    if k > hi:
        k = hi
    while k > lo and g[a + k - 1] < w:
        k -= 1
    while k < hi and g[a + k] >= w:
        k += 1
    return k


@njit(**KERNEL_OPTIONS)
def _split_inc(g, a, w, lo, hi, k):
    """First k in [lo, hi] with M_j < w before and M_j >= w from k on (M increasing)."""
    if k < lo:
        k = lo
    if k > hi:
        k = hi
    while k > lo and g[a + k - 1] >= w:
        k -= 1
    while k < hi and g[a + k] < w:
        k += 1
    return k


@njit(**KERNEL_OPTIONS)
def _half_sums(g, f, al, be, ga, r_al, r_be, r_ga):
    """sum_j mu_j and sum_j y_j mu_j over y_j > 0 for mu_j = max(min(al, N_j), min(be, Z_j),
    min(ga, P_j)), using prefix sums over the pieces of the aggregate (see module docstring)."""
    h = int(g[f + FZ_H])
    y0, idy = g[f + FZ_Y0], g[f + FZ_INV_STEP]
    j25, j5 = int(g[f + FZ_J25]), int(g[f + FZ_J5])
    an = f + FZ_ARR
    az = an + h
    ap = an + 2 * h
    pb = an + 3 * h
    sn0, sn1 = pb + P_SN0 * (h + 1), pb + P_SN1 * (h + 1)
    sz0, sz1 = pb + P_SZ0 * (h + 1), pb + P_SZ1 * (h + 1)
    sp0, sp1 = pb + P_SP0 * (h + 1), pb + P_SP1 * (h + 1)
    sy1 = pb + P_SY1 * (h + 1)
    s0 = 0.0
    s1 = 0.0
    # n.l wins on a prefix: where al > max(be, ga) and N_j >= max(be, ga)
    if be >= ga:
        m, r_m = be, r_be
    else:
        m, r_m = ga, r_ga
    jn = 0
    if al > m:
        jn = _split_dec(g, an, m, 0, h, _count_le((r_m - 5.0 - y0) * idy, h))
        k = _split_dec(g, an, al, 0, jn, _count_le((r_al - 5.0 - y0) * idy, h))
        s0 += al * k + (g[sn0 + jn] - g[sn0 + k])
        s1 += al * g[sy1 + k] + (g[sn1 + jn] - g[sn1 + k])
    # region A (zero > p.l): zero wins unless ga > be and P_j >= be (a suffix, P increasing)
    lo = jn
    a_end = j25 if j25 > jn else jn
    if a_end > lo:
        s_a = a_end
        if ga > be:
            s_a = _split_inc(g, ap, be, lo, a_end, _first_ge((5.0 - r_be - y0) * idy, h))
            k = _split_inc(g, ap, ga, s_a, a_end, _first_ge((5.0 - r_ga - y0) * idy, h))
            s0 += (g[sp0 + k] - g[sp0 + s_a]) + ga * (a_end - k)
            s1 += (g[sp1 + k] - g[sp1 + s_a]) + ga * (g[sy1 + a_end] - g[sy1 + k])
        k = _split_dec(g, az, be, lo, s_a, _count_le((r_be - y0) * idy, h))
        s0 += be * (k - lo) + (g[sz0 + s_a] - g[sz0 + k])
        s1 += be * (g[sy1 + k] - g[sy1 + lo]) + (g[sz1 + s_a] - g[sz1 + k])
    # region B (p.l >= zero): p.l wins unless be > ga and Z_j >= ga (a prefix, Z decreasing)
    lo = a_end
    if h > lo:
        s_b = lo
        if be > ga:
            s_b = _split_dec(g, az, ga, lo, h, _count_le((r_ga - y0) * idy, h))
            k = _split_dec(g, az, be, lo, s_b, _count_le((r_be - y0) * idy, h))
            s0 += be * (k - lo) + (g[sz0 + s_b] - g[sz0 + k])
            s1 += be * (g[sy1 + k] - g[sy1 + lo]) + (g[sz1 + s_b] - g[sz1 + k])
        i_end = j5 if j5 > s_b else s_b
        if i_end > s_b:  # p.l rising: raw, then plateau
            k = _split_inc(g, ap, ga, s_b, i_end, _first_ge((5.0 - r_ga - y0) * idy, h))
            s0 += (g[sp0 + k] - g[sp0 + s_b]) + ga * (i_end - k)
            s1 += (g[sp1 + k] - g[sp1 + s_b]) + ga * (g[sy1 + i_end] - g[sy1 + k])
        if h > i_end:    # p.l falling: plateau, then raw
            k = _split_dec(g, ap, ga, i_end, h, _count_le((5.0 + r_ga - y0) * idy, h))
            s0 += ga * (k - i_end) + (g[sp0 + h] - g[sp0 + k])
            s1 += ga * (g[sy1 + k] - g[sy1 + i_end]) + (g[sp1 + h] - g[sp1 + k])
    return s0, s1


@njit(**KERNEL_OPTIONS)
def llfc_mamdani(g, f, x1, x2):
    """Mamdani F_LL(X1, X2): the grid centroid of the fuzzy block at g[f], in O(1)."""
    if x1 != x1 or x2 != x2:
        return np.nan
    w1, wz, w4, r1, rz, r4 = _strengths_radii(x1, x2)
    s0p, s1p = _half_sums(g, f, w1, wz, w4, r1, rz, r4)   # y > 0
    s0m, s1m = _half_sums(g, f, w4, wz, w1, r4, rz, r1)   # y < 0, mirrored
    den = s0p + s0m
    if g[f + FZ_CENTER] != 0.0:
        e25 = g[f + FZ_E25]
        den += max(max(min(w1, e25), wz), min(w4, e25))
    return (s1p - s1m) / den


@njit(**KERNEL_OPTIONS)
def llfc_eval(g, f, x1, x2):
    """F_LL(X1, X2) by the inference the fuzzy block at g[f] selects."""
    if int(g[f + FZ_INFERENCE]) == INF_PRODUCT:
        return llfc_product(x1, x2)
    return llfc_mamdani(g, f, x1, x2)


@njit(**KERNEL_OPTIONS)
def _surface(g, x1, x2, out, direct):
    for i in range(out.size):
        if direct:
            out[i] = llfc_mamdani_direct(g, 0, x1[i], x2[i])
        else:
            out[i] = llfc_eval(g, 0, x1[i], x2[i])


# --------------------------------------------------------------------------------------------
# Vectorised surfaces
# --------------------------------------------------------------------------------------------
def llfc_surface(x1, x2, inference: str = "mamdani", grid_points: int = DEFAULT_GRID_POINTS,
                 direct: bool = False):
    """F_LL on broadcast arrays X1, X2 (scalars give a float).

    `direct` evaluates the Mamdani centroid by the plain O(grid) sum (reference and tests).
    """
    blk = _fuzzy_block_cached(inference, int(grid_points))
    a, b = np.broadcast_arrays(np.asarray(x1, dtype=float), np.asarray(x2, dtype=float))
    out = np.empty(a.shape)
    _surface(blk, np.ascontiguousarray(a).ravel(), np.ascontiguousarray(b).ravel(),
             out.reshape(-1), bool(direct) and inference == "mamdani")
    return float(out) if out.ndim == 0 else out


def precompensator_surface(e, de, inference: str = "mamdani",
                           grid_points: int = DEFAULT_GRID_POINTS):
    """F of the FOFP-FOPID pre-compensator: rules (p,p) -> p.l, (n,n) -> n.l, else zero = -F_LL."""
    return -llfc_surface(e, de, inference, grid_points)


def llfc_closed_form(x1, x2):
    """Product-inference F_LL in closed form, -2.5 (tanh(X1/2) + tanh(X2/2))."""
    x1, x2 = np.asarray(x1, dtype=float), np.asarray(x2, dtype=float)
    return -2.5 * (np.tanh(x1 / 2.0) + np.tanh(x2 / 2.0))
