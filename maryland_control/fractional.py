"""Discrete fractional-order operators D^r (MODEL.md section 6).

Two approximations of the fractional derivative (r > 0) or integral (r < 0) of a sampled signal:

* **Oustaloup** recursive approximation [default]: in the band ``omega_low .. omega_high`` rad/s
  ``D^r ~ omega_high^r * prod_{k=-N..N} (s + w'_k) / (s + w_k)`` with
  ``w'_k = wb (wh/wb)^((k + N + (1 - r)/2) / (2N + 1))`` (zeros) and
  ``w_k  = wb (wh/wb)^((k + N + (1 + r)/2) / (2N + 1))`` (poles).  Each first-order section is
  discretised at the period T, by Tustin (no pre-warping) [default] or by matched pole-zero
  mapping (z = e^{-wT}, DC gain kept), and the sections run as a **cascade**: one high-order
  transfer function would put its poles within ~1e-6 of z = 1 and diverge.
* **Grunwald-Letnikov** with short memory: ``D^r x_k = T^-r sum_{j=0..L} w_j x_{k-j}``,
  ``w_0 = 1``, ``w_j = w_{j-1} (1 - (r + 1) / j)``; samples before the start count as zero.
  r = 1 is the backward difference, r = -1 the rectangle integral including the current sample.

The numbers live in flat float64 *blocks* so that compiled kernels (and the controllers' uniform
``controller_update`` kernel) need nothing else.  Block layout at offset ``o`` of a vector:

- ``o+OP_METHOD``: METHOD_OUSTALOUP or METHOD_GL
- ``o+OP_LEN``: length of the block (floats)
- ``o+OP_N``: Oustaloup: number of sections M = 2N+1; GL: number of weights C = L+1
- ``o+OP_GAIN``: Oustaloup: output gain omega_high^r; GL: T^-r
- ``o+OP_STATE``: offset of the operator's memory in the state vector
- ``o+OP_STATE_LEN``: length of that memory
- ``o+OP_COEF ..``: Oustaloup: (b0, b1, a1) per section, ``y = (b0 + b1 z^-1)/(1 + a1 z^-1) x``;
  GL: w_0 .. w_L

State (at ``s = block[OP_STATE]``): Oustaloup: M section states then M scratch copies (used to
undo a step, see `op_redo_zero`); GL: a doubled ring buffer of 2C samples, the position p of
the newest sample at ``s + 2C`` and the number of samples taken (at most C) at ``s + 2C + 1``; p
moves down by one (mod C) per step and each sample is written at
p and p + C, so x_{k-j} sits at p + j and the dot product reads contiguous memory.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

# Options of every compiled kernel of this package: cached, fastmath off, and no NRT reference
# counting (the kernels never allocate; otherwise numba increfs/decrefs the array arguments on
# entry and exit of a branchy function, ~20 ns a call on the development machine).
KERNEL_OPTIONS = dict(cache=True, _nrt=False, error_model='numpy')


METHOD_OUSTALOUP = 0
METHOD_GL = 1
METHODS = {"oustaloup": METHOD_OUSTALOUP, "grunwald_letnikov": METHOD_GL}

OP_METHOD, OP_LEN, OP_N, OP_GAIN, OP_STATE, OP_STATE_LEN, OP_COEF = range(7)


# --------------------------------------------------------------------------------------------
# Block construction (plain numpy)
# --------------------------------------------------------------------------------------------
def _check_order(r: float) -> float:
    r = float(r)
    if not math.isfinite(r) or abs(r) > 2.0:
        raise ValueError(f"fractional order r must be finite with |r| <= 2, got {r!r}")
    return r


def oustaloup_zeros_poles(r: float, omega_low: float = 1e-3, omega_high: float = 1e3,
                          order: int = 5) -> tuple[np.ndarray, np.ndarray, float]:
    """Analog Oustaloup zeros w'_k, poles w_k [rad/s] (as positive corner frequencies) and gain."""
    r = _check_order(r)
    if not (0.0 < omega_low < omega_high) or not math.isfinite(omega_high):
        raise ValueError(f"need 0 < omega_low < omega_high, got {omega_low!r}, {omega_high!r}")
    if int(order) != order or order < 1:
        raise ValueError(f"Oustaloup order N must be a positive integer, got {order!r}")
    n = int(order)
    m = 2 * n + 1
    k = np.arange(-n, n + 1, dtype=float)
    ratio = omega_high / omega_low
    zeros = omega_low * ratio ** ((k + n + 0.5 * (1.0 - r)) / m)
    poles = omega_low * ratio ** ((k + n + 0.5 * (1.0 + r)) / m)
    return zeros, poles, omega_high ** r


DISCRETISATIONS = ("tustin", "matched")


def oustaloup_block(r: float, period: float, omega_low: float = 1e-3, omega_high: float = 1e3,
                    order: int = 5, discretisation: str = "tustin") -> np.ndarray:
    """Block of the discretised Oustaloup cascade (layout in the module docstring).

    discretisation: 'tustin' (bilinear, no pre-warping) or 'matched' (each section's zero and
    pole mapped by z = e^{-wT}, its DC gain w'/w kept)."""
    _check_period(period)
    zeros, poles, gain = oustaloup_zeros_poles(r, omega_low, omega_high, order)
    m = zeros.size
    blk = np.zeros(OP_COEF + 3 * m)
    blk[OP_METHOD], blk[OP_LEN], blk[OP_N], blk[OP_GAIN] = METHOD_OUSTALOUP, blk.size, m, gain
    blk[OP_STATE_LEN] = 2 * m
    if discretisation == "tustin":
        c = 2.0 / period
        den = c + poles
        b0, b1, a1 = (c + zeros) / den, (zeros - c) / den, (poles - c) / den
    elif discretisation == "matched":
        zq, pq = np.exp(-zeros * period), np.exp(-poles * period)
        k = (zeros / poles) * (1.0 - pq) / (1.0 - zq)
        b0, b1, a1 = k, -k * zq, -pq
    else:
        raise ValueError(f"unknown discretisation {discretisation!r}; expected one of "
                         + ", ".join(DISCRETISATIONS))
    blk[OP_COEF + 0::3] = b0
    blk[OP_COEF + 1::3] = b1
    blk[OP_COEF + 2::3] = a1                  # section pole at z = -a1
    return blk


def gl_weights(r: float, memory: int) -> np.ndarray:
    """Grunwald-Letnikov weights w_0 .. w_L for L = memory."""
    r = _check_order(r)
    if int(memory) != memory or memory < 1:
        raise ValueError(f"Grunwald-Letnikov memory must be a positive integer, got {memory!r}")
    w = np.empty(int(memory) + 1)
    w[0] = 1.0
    for j in range(1, w.size):
        w[j] = w[j - 1] * (1.0 - (r + 1.0) / j)
    return w


def gl_block(r: float, period: float, memory: int = 1000) -> np.ndarray:
    """Block of the short-memory Grunwald-Letnikov operator (layout in the module docstring)."""
    _check_period(period)
    w = gl_weights(r, memory)
    blk = np.zeros(OP_COEF + w.size)
    blk[OP_METHOD], blk[OP_LEN], blk[OP_N], blk[OP_GAIN] = METHOD_GL, blk.size, w.size, period ** -r
    blk[OP_STATE_LEN] = 2 * w.size + 2
    blk[OP_COEF:] = w
    return blk


def operator_block(r: float, period: float, method: str = "oustaloup", omega_low: float = 1e-3,
                   omega_high: float = 1e3, order: int = 5, gl_memory: int = 1000,
                   discretisation: str = "tustin") -> np.ndarray:
    """Block of D^r by `method` ('oustaloup' or 'grunwald_letnikov')."""
    if method == "oustaloup":
        return oustaloup_block(r, period, omega_low, omega_high, order, discretisation)
    if method == "grunwald_letnikov":
        return gl_block(r, period, gl_memory)
    raise ValueError(f"unknown fractional method {method!r}; expected one of {', '.join(METHODS)}")


def _check_period(period: float) -> None:
    if not (isinstance(period, (int, float)) and math.isfinite(period) and period > 0.0):
        raise ValueError(f"period must be a positive number of seconds, got {period!r}")


def block_frequency_response(blk: np.ndarray, period: float, omega) -> np.ndarray:
    """Discrete frequency response H(e^{j omega T}) of a block at omega [rad/s]."""
    z1 = np.exp(-1j * np.asarray(omega, dtype=float) * period)
    n = int(blk[OP_N])
    if int(blk[OP_METHOD]) == METHOD_OUSTALOUP:
        h = np.full(z1.shape, blk[OP_GAIN], dtype=complex)
        for i in range(n):
            b0, b1, a1 = blk[OP_COEF + 3 * i: OP_COEF + 3 * i + 3]
            h *= (b0 + b1 * z1) / (1.0 + a1 * z1)
        return h
    w = blk[OP_COEF:OP_COEF + n]
    return blk[OP_GAIN] * np.polyval(w[::-1], z1)


# --------------------------------------------------------------------------------------------
# Kernels
# --------------------------------------------------------------------------------------------
@njit(**KERNEL_OPTIONS)
def _oustaloup_run(g, o, state, so, x):
    m = int(g[o + OP_N])
    c = o + OP_COEF
    for i in range(m):
        y = g[c + 3 * i] * x + state[so + i]
        state[so + i] = g[c + 3 * i + 1] * x - g[c + 3 * i + 2] * y
        x = y
    return g[o + OP_GAIN] * x


@njit(**KERNEL_OPTIONS)
def _gl_dot(g, o, state, so, p):
    """T^-r sum_j w_j x_{k-j}, the newest sample at ring position p (x_{k-j} at p + j).

    Only the samples taken so far (state[so + 2C + 1], at most C) can be non-zero, so the sum
    stops after them, rounded up to whole groups of four: the partial sums are those of the
    whole memory (the terms left out are 0 x 0), at a cost that grows with the samples taken."""
    n_all = int(g[o + OP_N])
    taken = int(state[so + 2 * n_all + 1])
    n = min(n_all, (taken + 3) // 4 * 4)
    m = n if n < n_all else n - n % 4      # below C, n is a multiple of four
    w = g[o + OP_COEF:o + OP_COEF + n]      # views: indices from 0 skip numba's wraparound test
    x = state[so + p:so + p + n]
    # four interleaved partial sums (fixed order, so deterministic) break the add latency chain
    a0 = 0.0
    a1 = 0.0
    a2 = 0.0
    a3 = 0.0
    for j in range(0, m, 4):
        a0 += w[j] * x[j]
        a1 += w[j + 1] * x[j + 1]
        a2 += w[j + 2] * x[j + 2]
        a3 += w[j + 3] * x[j + 3]
    for j in range(m, n):
        a0 += w[j] * x[j]
    return g[o + OP_GAIN] * ((a0 + a1) + (a2 + a3))


@njit(**KERNEL_OPTIONS)
def op_step(g, o, state, x, save):
    """Advance the operator whose block starts at g[o] by input sample x; return D^r x.

    With `save`, an Oustaloup operator first copies its memory so that `op_redo_zero` can undo
    this step (Grunwald-Letnikov can always undo its last sample).
    """
    so = int(g[o + OP_STATE])
    n = int(g[o + OP_N])
    if int(g[o + OP_METHOD]) == METHOD_OUSTALOUP:
        if save:
            for i in range(n):
                state[so + n + i] = state[so + i]
        return _oustaloup_run(g, o, state, so, x)
    p = int(state[so + 2 * n]) - 1   # the write position moves down the ring
    if p < 0:
        p = n - 1
    state[so + p] = x
    state[so + p + n] = x
    state[so + 2 * n] = p
    if state[so + 2 * n + 1] < n:
        state[so + 2 * n + 1] += 1.0     # samples taken so far, at most C
    return _gl_dot(g, o, state, so, p)


@njit(**KERNEL_OPTIONS)
def op_redo_zero(g, o, state):
    """Undo the last `op_step` (made with save=True) and redo it with input 0; return the output.

    This is the fractional integral's anti-windup: the sample that would push the output further
    into saturation is not taken into the operator's memory.
    """
    so = int(g[o + OP_STATE])
    n = int(g[o + OP_N])
    if int(g[o + OP_METHOD]) == METHOD_OUSTALOUP:
        for i in range(n):
            state[so + i] = state[so + n + i]
        return _oustaloup_run(g, o, state, so, 0.0)
    p = int(state[so + 2 * n])
    state[so + p] = 0.0
    state[so + p + n] = 0.0
    return _gl_dot(g, o, state, so, p)


@njit(**KERNEL_OPTIONS)
def op_run(g, o, state, xs, out):
    """Step the operator over a whole input sequence xs, writing D^r x into out."""
    for k in range(xs.size):
        out[k] = op_step(g, o, state, xs[k], False)


# --------------------------------------------------------------------------------------------
# Python classes over the same kernels
# --------------------------------------------------------------------------------------------
class _Operator:
    """Common part: a block at offset 0 and its own state vector."""

    def __init__(self, blk: np.ndarray, period: float):
        self.block = blk
        self.period = float(period)
        self._state = np.zeros(int(blk[OP_STATE_LEN]))

    def step(self, x: float) -> float:
        """Take one sample x; return the operator's output for it."""
        return op_step(self.block, 0, self._state, float(x), False)

    def run(self, xs) -> np.ndarray:
        """Take a sequence of samples (continuing from the present state); return the outputs."""
        xs = np.ascontiguousarray(xs, dtype=float)
        out = np.empty_like(xs)
        op_run(self.block, 0, self._state, xs, out)
        return out

    def reset(self) -> None:
        """Back to zero memory (all past samples zero)."""
        self._state[:] = 0.0

    def frequency_response(self, omega) -> np.ndarray:
        """Discrete frequency response H(e^{j omega T}) at omega [rad/s] (complex array)."""
        return block_frequency_response(self.block, self.period, omega)


class OustaloupOperator(_Operator):
    """D^r by Oustaloup's approximation in [omega_low, omega_high] rad/s, order N, at period T.

    r: order (r < 0 integrates), period: T [s]. The output has the unit of x times s^-r.
    """

    def __init__(self, r: float, period: float, omega_low: float = 1e-3, omega_high: float = 1e3,
                 order: int = 5, discretisation: str = "tustin"):
        super().__init__(oustaloup_block(r, period, omega_low, omega_high, order, discretisation),
                         period)
        self.r = float(r)
        self.zeros, self.poles, self.gain = oustaloup_zeros_poles(r, omega_low, omega_high, order)

    @property
    def discrete_poles(self) -> np.ndarray:
        """Pole of each first-order section in the z-plane (all inside the unit circle)."""
        return -self.block[OP_COEF + 2::3].copy()


class GrunwaldLetnikovOperator(_Operator):
    """D^r by Grunwald-Letnikov with short memory of `memory` past samples, at period T [s]."""

    def __init__(self, r: float, period: float, memory: int = 1000):
        super().__init__(gl_block(r, period, memory), period)
        self.r = float(r)
        self.memory = int(memory)

    @property
    def weights(self) -> np.ndarray:
        """w_0 .. w_L (without the T^-r scale)."""
        return self.block[OP_COEF:].copy()


def make_operator(r: float, period: float, method: str = "oustaloup", omega_low: float = 1e-3,
                  omega_high: float = 1e3, order: int = 5, gl_memory: int = 1000) -> _Operator:
    """The operator class selected by `method` ('oustaloup' or 'grunwald_letnikov')."""
    if method == "oustaloup":
        return OustaloupOperator(r, period, omega_low, omega_high, order)
    if method == "grunwald_letnikov":
        return GrunwaldLetnikovOperator(r, period, gl_memory)
    raise ValueError(f"unknown fractional method {method!r}; expected one of {', '.join(METHODS)}")
