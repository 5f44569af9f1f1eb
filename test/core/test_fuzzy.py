"""Fuzzy inference of the LLFC and the FOFP pre-compensator (MODEL.md section 6)."""

import numpy as np
import pytest

from maryland_control import fuzzy as fz
from maryland_control.fuzzy import llfc_closed_form, llfc_surface, precompensator_surface

AXIS = np.linspace(-12.0, 12.0, 97)
X1, X2 = np.meshgrid(AXIS, AXIS, indexing="ij")
EXTREMES = np.array([0.0, 1e-300, -1e-300, 1e-8, -1e-8, 2.5, -5.0, 25.0, -25.0, 36.0, 37.0,
                     -38.0, 700.0, -745.0, 800.0, np.inf, -np.inf])


def test_product_equals_closed_form():
    """The general product / weighted-average formula equals -2.5 (tanh(X1/2) + tanh(X2/2))."""
    x = np.linspace(-40.0, 40.0, 321)
    a, b = np.meshgrid(x, x, indexing="ij")
    np.testing.assert_allclose(llfc_surface(a, b, "product"), llfc_closed_form(a, b),
                               rtol=0, atol=1e-12)


@pytest.mark.parametrize("grid_points", [11, 12, 201, 1000, 1001])
def test_fast_mamdani_equals_direct_grid_sum(grid_points):
    """The O(1) piecewise kernel is the grid centroid sum to round-off (1e-12), everywhere."""
    rng = np.random.default_rng(grid_points)
    pts = [rng.uniform(-s, s, (2, 3000)) for s in (0.3, 3.0, 30.0, 900.0)]
    pts.append(np.array(np.meshgrid(EXTREMES, EXTREMES)).reshape(2, -1))
    for a, b in pts:
        fast = llfc_surface(a, b, "mamdani", grid_points)
        direct = llfc_surface(a, b, "mamdani", grid_points, direct=True)
        np.testing.assert_allclose(fast, direct, rtol=0, atol=1e-12)


@pytest.mark.parametrize("grid_points", [11, 1001])
def test_the_pieces_ends_do_not_depend_on_their_estimates(grid_points):
    """The kernel estimates where the aggregate's pieces end from radii sqrt(-ln w) that it
    approximates (no log); the splits find the ends exactly on the stored sets from wherever
    they start, so the half sums with the exact radii, with the estimates and with radii far
    off are the same to the bit. The estimates are within a quarter of a grid step (5e-3)
    of the exact radii, so that the splits start next to the ends."""
    g = fz.fuzzy_block("mamdani", grid_points)
    rng = np.random.default_rng(5)
    xs = np.concatenate([rng.uniform(-s, s, (2, 400)) for s in (0.3, 3.0, 30.0)], axis=1)
    xs = np.concatenate([xs, np.array(np.meshgrid(EXTREMES[:-2], EXTREMES[:-2])).reshape(2, -1)],
                        axis=1)
    worst = 0.0
    for x1, x2 in xs.T:
        w1, wz, w4 = fz._strengths(x1, x2)
        v1, vz, v4, r1, rz, r4 = fz._strengths_radii(x1, x2)
        assert (v1, vz, v4) == (w1, wz, w4)
        exact = [np.sqrt(-np.log(w)) if w > 0.0 else np.inf for w in (w1, wz, w4)]
        for est, ex in zip((r1, rz, r4), exact):
            if np.isfinite(ex) and ex < 20.0:
                worst = max(worst, abs(est - ex))
        for order in ((w1, wz, w4), (w4, wz, w1)):
            radii = [exact[(w1, wz, w4).index(w)] for w in order]
            want = fz._half_sums(g, 0, *order, *radii)
            for trial in ((r1, rz, r4) if order[0] == w1 else (r4, rz, r1), (0.0, 0.0, 0.0),
                          (9.0, 0.3, 14.0)):
                assert fz._half_sums(g, 0, *order, *trial) == want
    assert worst < 5e-3            # a quarter of the default grid step (0.02)


@pytest.mark.parametrize("inference", ["mamdani", "product"])
def test_surface_odd_zero_at_origin_bounded(inference):
    f = llfc_surface(X1, X2, inference)
    np.testing.assert_allclose(llfc_surface(-X1, -X2, inference), -f, rtol=0, atol=1e-12)
    assert llfc_surface(0.0, 0.0, inference) == 0.0
    assert np.all(np.abs(f) <= 10.0)      # the output universe
    assert np.all(np.abs(f) < 5.0)        # in fact inside the outer sets' peaks
    ext = llfc_surface(*np.meshgrid(EXTREMES, EXTREMES), inference)
    assert np.all(np.isfinite(ext)) and np.all(np.abs(ext) <= 5.0)


@pytest.mark.parametrize("inference", ["mamdani", "product"])
def test_llfc_surface_monotone_non_increasing(inference):
    f = llfc_surface(X1, X2, inference)
    assert np.diff(f, axis=0).max() <= 1e-12
    assert np.diff(f, axis=1).max() <= 1e-12


@pytest.mark.parametrize("inference", ["mamdani", "product"])
def test_lyapunov_sign_property(inference):
    """Where x and dx/dt share a sign (X1 = K1 x, X2 = K2 dx/dt, K > 0), F opposes x. In fact
    sign F = -sign(X1 + X2) exactly for both inferences."""
    f = llfc_surface(X1, X2, inference)
    band = 1e-9
    same = (X1 * X2 > 0) & (np.abs(X1) > band)
    assert np.all(np.sign(f[same]) == -np.sign(X1[same]))
    off = np.abs(X1 + X2) > band
    assert np.all(np.sign(f[off]) == -np.sign(X1[off] + X2[off]))


def test_nan_input_gives_nan():
    assert np.isnan(llfc_surface(np.nan, 0.0))
    assert np.isnan(llfc_surface(0.0, np.nan, "product"))


def test_precompensator_is_minus_llfc():
    np.testing.assert_array_equal(precompensator_surface(X1, X2), -llfc_surface(X1, X2))


def test_default_grid_accuracy_against_fine_grid():
    """The default grid (1001 points) is within 1.2e-4 of a 100001-point grid (output range +-5)."""
    assert fz.DEFAULT_GRID_POINTS == 1001
    x = np.linspace(-8.0, 8.0, 81)
    a, b = np.meshgrid(x, x)
    fine = llfc_surface(a, b, grid_points=100001)
    err = np.abs(llfc_surface(a, b) - fine).max()
    assert err < 1.2e-4
    err201 = np.abs(llfc_surface(a, b, grid_points=201) - fine).max()
    assert err201 > 10 * err   # why not fewer points: the min-kinks make the error fall as h^2


def test_output_grid_symmetric():
    for g in (11, 12, 1001):
        y = fz.output_grid(g)
        assert y.size == g and y[0] == -10.0 and y[-1] == 10.0
        np.testing.assert_array_equal(y, -y[::-1])
        np.testing.assert_allclose(np.diff(y), 20.0 / (g - 1), rtol=1e-12)


# ---- scikit-fuzzy as an independent oracle ------------------------------------------------
def _skfuzzy_mamdani(skf, x1, x2, y, swap=False):
    """Mamdani min/min/max + centroid built from scikit-fuzzy's membership and defuzz functions."""
    sig = 1.0 / np.sqrt(2.0)                       # exp(-(y-c)^2) = gaussmf(y, c, 1/sqrt 2)
    nl, ze, pl = (skf.gaussmf(y, c, sig) for c in (-5.0, 0.0, 5.0))
    if swap:                                       # FOFP pre-compensator rules
        nl, pl = pl, nl
    p1 = skf.sigmf(np.array([x1]), 0.0, 1.0)[0]
    p2 = skf.sigmf(np.array([x2]), 0.0, 1.0)[0]
    n1, n2 = 1.0 - p1, 1.0 - p2
    r1 = np.fmin(np.fmin(p1, p2), nl)              # (p, p) -> n.l
    r2 = np.fmin(np.fmin(p1, n2), ze)              # (p, n) -> zero
    r3 = np.fmin(np.fmin(n1, p2), ze)              # (n, p) -> zero
    r4 = np.fmin(np.fmin(n1, n2), pl)              # (n, n) -> p.l
    agg = np.fmax(np.fmax(r1, r2), np.fmax(r3, r4))
    return skf.defuzz(y, agg, "centroid")


@pytest.mark.parametrize("grid_points", [201, 1001])
def test_mamdani_matches_scikit_fuzzy(grid_points):
    """Same grid, same sets: scikit-fuzzy's centroid (exact for the piecewise-linear aggregate)
    differs from the grid sum only by end-point terms of order exp(-25); tolerance 1e-9."""
    skf = pytest.importorskip("skfuzzy")
    y = np.linspace(-10.0, 10.0, grid_points)
    pts = np.linspace(-6.0, 6.0, 9 if grid_points > 500 else 13)
    for a in pts:
        for b in pts:
            ref = _skfuzzy_mamdani(skf, a, b, y)
            assert llfc_surface(a, b, "mamdani", grid_points) == pytest.approx(ref, abs=1e-9)
            ref_pre = _skfuzzy_mamdani(skf, a, b, y, swap=True)
            assert precompensator_surface(a, b, "mamdani", grid_points) == pytest.approx(
                ref_pre, abs=1e-9)


def test_block_is_copied():
    blk = fz.fuzzy_block()
    blk[:] = 0.0
    assert llfc_surface(1.0, 1.0) != 0.0


def test_bad_inference_or_grid():
    with pytest.raises(ValueError, match="mamdani, product"):
        fz.fuzzy_block("sugeno")
    with pytest.raises(ValueError, match="grid_points"):
        fz.fuzzy_block("mamdani", 5)
