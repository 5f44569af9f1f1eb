"""Fractional operators D^r: Grunwald-Letnikov and the Oustaloup cascade (MODEL.md section 6)."""

import math

import numpy as np
import pytest
from scipy.special import gamma

from maryland_control import fractional as fr
from maryland_control.fractional import (
    GrunwaldLetnikovOperator,
    OustaloupOperator,
    make_operator,
    op_redo_zero,
    op_step,
)

T = 1e-3


# ---- Grunwald-Letnikov ------------------------------------------------------------------------
def gl_power_error(r, p, period, t_end=1.0, t_min=0.1):
    n = int(round(t_end / period)) + 1
    t = np.arange(n) * period
    y = GrunwaldLetnikovOperator(r, period, memory=n).run(t ** p)   # memory covers the span
    exact = gamma(p + 1) / gamma(p + 1 - r) * t ** (p - r)
    m = t >= t_min
    return np.abs(y[m] / exact[m] - 1.0).max()


@pytest.mark.parametrize("r", [0.5, -0.5, 0.3, -0.236, 0.726])
@pytest.mark.parametrize("p", [1.0, 1.5, 2.0])
def test_gl_power_law(r, p):
    """D^r t^p = Gamma(p+1)/Gamma(p+1-r) t^(p-r): within 1 % for t >= 0.1 s at T = 1 ms, and the
    error is first order in T (halving T halves it, ratio within [0.4, 0.6])."""
    e1 = gl_power_error(r, p, T)
    e2 = gl_power_error(r, p, T / 2)
    assert e1 < 1e-2
    assert 0.4 < e2 / e1 < 0.6


def test_gl_order_one_is_backward_difference():
    rng = np.random.default_rng(0)
    x = rng.normal(size=500)
    y = GrunwaldLetnikovOperator(1.0, T, memory=50).run(x)
    expected = np.diff(np.concatenate([[0.0], x])) / T
    np.testing.assert_allclose(y, expected, rtol=1e-12, atol=1e-9)
    # and the derivative of a smooth signal to O(T)
    t = np.arange(2000) * T
    y = GrunwaldLetnikovOperator(1.0, T, memory=10).run(np.sin(3 * t))
    assert np.abs(y[1:] - 3 * np.cos(3 * t[1:])).max() < 3 * 9 * T


def test_gl_order_minus_one_is_rectangle_integral():
    rng = np.random.default_rng(1)
    x = rng.normal(size=800)
    y = GrunwaldLetnikovOperator(-1.0, T, memory=800).run(x)
    np.testing.assert_allclose(y, np.cumsum(x) * T, rtol=1e-12, atol=1e-15)


def test_gl_short_memory_forgets():
    x = np.ones(300)
    y = GrunwaldLetnikovOperator(-1.0, T, memory=99).run(x)   # moving sum of the last 100 samples
    assert y[98] == pytest.approx(99 * T, rel=1e-12)
    np.testing.assert_allclose(y[99:], 100 * T, rtol=1e-12)


def test_gl_weights_recursion():
    w = GrunwaldLetnikovOperator(0.5, T, memory=5).weights
    expected = [1.0]
    for j in range(1, 6):
        expected.append(expected[-1] * (1 - 1.5 / j))
    np.testing.assert_allclose(w, expected, rtol=0, atol=0)


# ---- Oustaloup --------------------------------------------------------------------------------
BAND = np.logspace(-2, 2, 201)


@pytest.mark.parametrize("r", [0.5, -0.5, 0.236, -0.236, 0.726])
def test_oustaloup_frequency_response_in_band(r):
    """Against (j w)^r for w in [1e-2, 1e2] rad/s (N = 5, band 1e-3..1e3, T = 1 ms): magnitude
    within 0.1 dB, phase within 6|r| degrees (the worst is at 1e2, near the band edge)."""
    h = OustaloupOperator(r, T).frequency_response(BAND)
    ideal = (1j * BAND) ** r
    db = 20 * np.log10(np.abs(h) / np.abs(ideal))
    phase = np.degrees(np.angle(h / ideal))
    assert np.abs(db).max() < 0.1
    assert np.abs(phase).max() < 6.0 * abs(r)


@pytest.mark.parametrize("r", [0.5, -0.5, 0.726])
def test_matched_discretisation_in_band_and_against_the_continuous_sections(r):
    """Matched pole-zero sections: the same in-band accuracy against (j w)^r at low frequency,
    and each section's DC gain and pole equal the continuous ones exactly."""
    op = OustaloupOperator(r, T, discretisation="matched")
    low = BAND[BAND <= 10.0]
    h = op.frequency_response(low)
    ideal = (1j * low) ** r
    assert np.abs(20 * np.log10(np.abs(h) / np.abs(ideal))).max() < 0.1
    assert np.abs(np.degrees(np.angle(h / ideal))).max() < 6.0 * abs(r)
    np.testing.assert_allclose(op.discrete_poles, np.exp(-op.poles * T), rtol=1e-12)
    dc = op.frequency_response(np.array([0.0]))[0]
    assert dc.real == pytest.approx(op.gain * np.prod(op.zeros / op.poles), rel=1e-9)
    with pytest.raises(ValueError, match="tustin, matched"):
        OustaloupOperator(r, T, discretisation="euler")


def test_oustaloup_zeros_poles_formula():
    zeros, poles, gain = fr.oustaloup_zeros_poles(0.5, 1e-3, 1e3, 5)
    k = np.arange(-5, 6)
    np.testing.assert_allclose(zeros, 1e-3 * 1e6 ** ((k + 5 + 0.25) / 11), rtol=1e-14)
    np.testing.assert_allclose(poles, 1e-3 * 1e6 ** ((k + 5 + 0.75) / 11), rtol=1e-14)
    assert gain == pytest.approx(1e3 ** 0.5)
    assert zeros.size == poles.size == 11


def test_oustaloup_order_one_is_a_lead_derivative():
    """r = 1: the pairs cancel to w_h (s + w_b)/(s + w_h); a ramp gives slope 1 (+ w_b t)."""
    op = OustaloupOperator(1.0, T)
    c = 2 / T
    z1 = np.exp(-1j * BAND * T)
    lead = 1e3 * ((c + 1e-3) + (1e-3 - c) * z1) / ((c + 1e3) + (1e3 - c) * z1)
    np.testing.assert_allclose(op.frequency_response(BAND), lead, rtol=1e-9)
    t = np.arange(1001) * T
    y = op.run(t)
    assert abs(y[-1] - 1.0) < 2e-3
    assert abs(y[500] - 1.0) < 2e-3


def test_oustaloup_order_minus_one_integrates():
    """r = -1: (s + w_h)/(w_h (s + w_b)), an integrator for t << 1/w_b = 1000 s."""
    op = OustaloupOperator(-1.0, T)
    t = np.arange(1001) * T
    y = op.run(np.ones_like(t))
    np.testing.assert_allclose(y[100:], t[100:], atol=2e-3)
    h = op.frequency_response(BAND)
    np.testing.assert_allclose(np.abs(h) * BAND, 1.0, rtol=2e-2)


@pytest.mark.parametrize("r", [0.5, -0.5, 0.236, -0.236, 0.726, 0.486, 1.0, -1.0, 1.5])
@pytest.mark.parametrize("period", [1e-4, 1e-3, 1e-2])
def test_oustaloup_sections_stable(r, period):
    poles = OustaloupOperator(r, period).discrete_poles
    assert poles.size == 11
    assert np.all(np.abs(poles) < 1.0)


@pytest.mark.parametrize("r", [0.5, -0.5, 0.726])
def test_oustaloup_impulse_response_finite_over_a_million_steps(r):
    op = OustaloupOperator(r, T)
    x = np.zeros(1_000_000)
    x[0] = 1.0
    y = op.run(x)
    assert np.all(np.isfinite(y))
    assert np.abs(y).max() <= abs(y[0]) + 1e-12 or r < 0
    assert abs(y[-1]) < 1e-3 * np.abs(y).max()


# ---- common behaviour -------------------------------------------------------------------------
@pytest.mark.parametrize("method", ["oustaloup", "grunwald_letnikov"])
def test_step_reset_and_run_agree(method):
    rng = np.random.default_rng(2)
    x = rng.normal(size=300)
    op = make_operator(0.5, T, method, gl_memory=100)
    y_run = op.run(x)
    op.reset()
    y_step = np.array([op.step(v) for v in x])
    np.testing.assert_array_equal(y_run, y_step)


@pytest.mark.parametrize("method", ["oustaloup", "grunwald_letnikov"])
def test_redo_zero_equals_feeding_zero(method):
    """The anti-windup undo: a step with x then 'redo with 0' equals having fed 0 at that step."""
    rng = np.random.default_rng(3)
    x = rng.normal(size=60)
    blk = fr.operator_block(-0.5, T, method, gl_memory=20)
    a = np.zeros(int(blk[fr.OP_STATE_LEN]))
    b = np.zeros_like(a)
    for k, v in enumerate(x):
        if k % 7 == 3:
            op_step(blk, 0, a, v, True)
            ya = op_redo_zero(blk, 0, a)
            yb = op_step(blk, 0, b, 0.0, False)
        else:
            ya = op_step(blk, 0, a, v, False)
            yb = op_step(blk, 0, b, v, False)
        assert ya == pytest.approx(yb, rel=1e-12, abs=1e-12)


def test_gl_frequency_response_tends_to_jw_power_at_low_frequency():
    h = GrunwaldLetnikovOperator(0.5, T, memory=100000).frequency_response(np.array([1.0, 10.0]))
    np.testing.assert_allclose(h, (1j * np.array([1.0, 10.0])) ** 0.5, rtol=2e-2)


@pytest.mark.parametrize("bad", [dict(r=math.nan), dict(r=2.5), dict(period=0.0),
                                 dict(period=-1e-3), dict(order=0), dict(omega_low=1e4)])
def test_bad_operator_arguments(bad):
    kw = dict(r=0.5, period=T, omega_low=1e-3, omega_high=1e3, order=5)
    kw.update(bad)
    with pytest.raises(ValueError):
        OustaloupOperator(**kw)


def test_unknown_method():
    with pytest.raises(ValueError, match="oustaloup, grunwald_letnikov"):
        make_operator(0.5, T, "tustin")
