"""The shared interpolation: quintic Hermite segments, their bounds and peaks.

Audits independent of the code under test: endpoint conditions and
derivatives from numpy.polynomial, extrema and peaks from dense sampling
of that polynomial, continuity from one-sided limits at the knots.
"""

import math

import numpy as np
import pytest
from numpy.polynomial import Polynomial

from pkm_control.interpolation import (cubic_coefficients, hermite_weights, polynomial_range,
                                       quintic_coefficients, quintic_evaluate, quintic_extrema,
                                       quintic_extrema_pairs, quintic_point, segment_peaks)
from pkm_control.runtime.setpoint import SetpointTrajectory

RNG = np.random.default_rng(11)


def random_segments(m, joints=2):
    h = RNG.uniform(1e-3, 0.5, m)
    knots = [RNG.normal(scale=s, size=(m, joints)) for s in (0.3, 0.3, 1.0, 1.0, 5.0, 5.0)]
    return h, knots


def polynomial_in_time(c, h):
    """The numpy Polynomial of the segment in time t in [0, h] from coefficients in f = t / h."""
    return Polynomial([ck / h ** k for k, ck in enumerate(c)])


def test_quintic_meets_position_velocity_acceleration_at_both_ends():
    h, (p0, p1, v0, v1, a0, a1) = random_segments(200)
    c = quintic_coefficients(h[:, None], p0, p1, v0, v1, a0, a1)
    for i in range(0, 200, 17):
        for j in range(2):
            poly = polynomial_in_time(c[:, i, j], h[i])
            d1, d2 = poly.deriv(1), poly.deriv(2)
            for value, want in ((poly(0), p0), (poly(h[i]), p1), (d1(0), v0), (d1(h[i]), v1),
                                (d2(0), a0), (d2(h[i]), a1)):
                assert value == pytest.approx(want[i, j], rel=1e-9, abs=1e-9)


def test_vectorised_and_scalar_evaluation_agree_with_the_polynomial():
    h, knots = random_segments(50)
    p0, p1, v0, v1, a0, a1 = knots
    c = quintic_coefficients(h[:, None], *knots)
    f = np.linspace(0.0, 1.0, 13)
    p, v, a, j = quintic_evaluate(c[:, :, None, :], h[:, None, None], f[None, :, None])
    for i in (0, 7, 49):
        for k in (0, 1):
            poly = polynomial_in_time(c[:, i, k], h[i])
            t = f * h[i]
            for got, want in ((p, poly), (v, poly.deriv()), (a, poly.deriv(2)),
                              (j, poly.deriv(3))):
                assert np.allclose(got[i, :, k], want(t), rtol=1e-9, atol=1e-9)
        for s in (0.0, 0.31, 0.999):
            point = quintic_point(s, float(h[i]), tuple(p0[i]), tuple(p1[i]), tuple(v0[i]),
                                  tuple(v1[i]), tuple(a0[i]), tuple(a1[i]))
            want = quintic_evaluate(c[:, i], h[i], s)[:3]
            for got_row, want_row in zip(point, want):
                assert got_row == pytest.approx(tuple(want_row), rel=1e-12, abs=1e-12)


def test_extrema_bound_dense_sampling_and_are_tight():
    h, knots = random_segments(2000)
    low, high, at_low, at_high = quintic_extrema_pairs(h, *knots)
    c = quintic_coefficients(h[:, None], *knots)
    f = np.linspace(0.0, 1.0, 4001)
    p = quintic_evaluate(c[:, :, None, :], h[:, None, None], f[None, :, None])[0]
    dense_low, dense_high = p.min(axis=1), p.max(axis=1)
    scale = np.abs(c).max(axis=0)
    assert (low <= dense_low + 1e-15).all() and (high >= dense_high - 1e-15).all()
    # Tight: beyond the densest sample by no more than the sampling can miss
    # (a maximum between samples 1/4000 apart differs by <= p'' / 2 (1/8000)^2).
    curvature = 20 * scale
    assert (dense_low - low <= curvature / 2 / 8000 ** 2 + 1e-11 * scale).all()
    assert (high - dense_high <= curvature / 2 / 8000 ** 2 + 1e-11 * scale).all()
    # ... and the place reported holds (about) that value.
    at = quintic_evaluate(c, h[:, None], at_high)[0]
    assert np.allclose(at, high, atol=1e-9)


def test_peaks_bound_dense_sampling_for_quintic_and_cubic():
    h, knots = random_segments(500)
    p0, p1, v0, v1, a0, a1 = knots
    f = np.linspace(0.0, 1.0, 2001)
    for c in (quintic_coefficients(h[:, None], *knots),
              cubic_coefficients(h[:, None], p0, p1, v0, v1)):
        peaks = segment_peaks(c, h)
        rates = quintic_evaluate(c[:, :, None, :], h[:, None, None], f[None, :, None])[1:]
        for k, rate in enumerate(rates):
            dense = np.abs(rate).max(axis=1)
            assert (peaks[k] >= dense * (1 - 1e-12)).all()
            assert (peaks[k] <= dense * (1 + 1e-5) + 1e-12).all()


def test_cubic_coefficients_are_the_cubic_hermite():
    h, (p0, p1, v0, v1, _, _) = random_segments(30)
    c = cubic_coefficients(h[:, None], p0, p1, v0, v1)
    for s in (0.0, 0.2, 0.77, 1.0):
        (w0, w1, w2, w3), _, _ = hermite_weights(s, h[:, None])
        assert np.allclose(quintic_evaluate(c, h[:, None], s)[0],
                           w0 * p0 + w1 * v0 + w2 * p1 + w3 * v1, rtol=1e-12, atol=1e-12)


def test_polynomial_range_on_a_double_extremum_at_the_bound():
    # (f - 1/2)^2 (f - 1/3)^2: minimum 0 reached twice inside, max at f = 1.
    poly = Polynomial.fromroots([0.5, 0.5, 1 / 3, 1 / 3])
    low, high, at_low, at_high = polynomial_range(poly.coef[:, None])
    assert -1e-12 <= -low[0] <= 1e-12 and high[0] == pytest.approx(poly(1.0))
    assert min(abs(at_low[0] - 0.5), abs(at_low[0] - 1 / 3)) < 1e-5 and at_high[0] == 1.0


def test_the_compiled_polynomial_range_gives_the_numpy_versions_bounds():
    # runtime.kernels runs the same halvings in the same order: equal
    # results, on random polynomials (interior extrema, most of them), on
    # ones whose hull passes at once (monotone), on the double extremum
    # above, with a slack of their own and with the default.
    from pkm_control.runtime import kernels
    rng = np.random.default_rng(7)
    cases = [rng.normal(size=(degree + 1, 400)) * rng.uniform(0.01, 100.0, 400)
             for degree in (2, 3, 4, 5)]
    cases.append(np.cumsum(rng.uniform(0.0, 1.0, (6, 50)), axis=0))  # increasing coefficients
    cases.append(Polynomial.fromroots([0.5, 0.5, 1 / 3, 1 / 3]).coef[:, None])
    for c in cases:
        for slack in (None, 1e-9 * np.abs(c).max(axis=0)):
            expected = polynomial_range(c, slack)
            got = kernels.polynomial_range(c, slack)
            for name, e, g in zip(('low', 'high', 'at_low', 'at_high'), expected, got):
                assert np.array_equal(e, g), (name, c.shape, np.abs(e - g).max())
    # And the bounds hold: dense samples never beyond them.
    c = cases[3]
    f = np.linspace(0.0, 1.0, 2001)
    values = np.polynomial.polynomial.polyval(f, c)  # (M, 2001)
    low, high, _, _ = kernels.polynomial_range(c)
    assert (values.min(axis=1) >= low).all() and (values.max(axis=1) <= high).all()


def c2_spline():
    """Knots of a smooth motion: p = sin(3 t) + t^2 / 5 per joint, phase-shifted."""
    t = np.concatenate([[0.0], np.cumsum(RNG.uniform(0.02, 0.2, 30))])
    phase = np.array([0.0, 1.0])
    p = np.sin(3 * t[:, None] + phase) + t[:, None] ** 2 / 5
    v = 3 * np.cos(3 * t[:, None] + phase) + 2 * t[:, None] / 5
    a = -9 * np.sin(3 * t[:, None] + phase) + 2 / 5
    return t, p, v, a


def test_setpoint_sampling_is_c2_across_knots():
    t, p, v, a = c2_spline()
    setpoint = SetpointTrajectory(t, p, v, accelerations=a)
    assert setpoint.quintic
    for k in range(1, len(t) - 1):
        eps = 1e-9
        before = np.array(setpoint.sample(float(t[k] - eps)))
        after = np.array(setpoint.sample(float(t[k] + eps)))
        at = np.array(setpoint.sample(float(t[k])))
        assert np.allclose(at, [p[k], v[k], a[k]], rtol=1e-9, atol=1e-9)
        # Position, velocity and acceleration continuous (jerk bounded: ~eps steps).
        assert np.allclose(before, after, atol=1e-5)
    # And it is the motion to within the interpolation error (smooth: tiny).
    for x in np.linspace(0.0, t[-1], 301)[:-1]:
        pos = np.array(setpoint.position(float(x)))
        assert np.allclose(pos, np.sin(3 * x + np.array([0.0, 1.0])) + x * x / 5, atol=1e-6)


def test_setpoint_peaks_and_extrema_of_the_whole_spline():
    t, p, v, a = c2_spline()
    setpoint = SetpointTrajectory(t, p, v, accelerations=a)
    peaks = setpoint.segment_peaks()
    assert peaks.shape == (3, len(t) - 1, 2)
    # The motion's true peaks: |v| <= 3 + 2 t / 5, |a| <= 9 + 0.4, |j| <= 27 (interpolated: close).
    rates = setpoint.peak_rates()
    assert rates[0] == pytest.approx(np.abs(v).max(axis=0), rel=0.02)
    assert (rates[2] < 27 * 1.05).all()
    low, high, where_low, where_high = quintic_extrema(t, p, v, a)
    dense = np.array([setpoint.position(float(x)) for x in np.linspace(0, t[-1], 20001)])
    assert (low <= dense.min(axis=0) + 1e-15).all() and (high >= dense.max(axis=0) - 1e-15).all()
    assert np.allclose(low, dense.min(axis=0), atol=1e-7)


def test_without_accelerations_the_setpoint_is_the_cubic():
    t, p, v, _ = c2_spline()
    setpoint = SetpointTrajectory(t, p, v)
    assert not setpoint.quintic
    h = t[1] - t[0]
    (w0, w1, w2, w3), _, _ = hermite_weights(0.4, h)
    assert setpoint.position(float(t[0] + 0.4 * h)) == pytest.approx(
        tuple(w0 * p[0] + w1 * v[0] + w2 * p[1] + w3 * v[1]), rel=1e-12)
    assert setpoint.segment_peaks().shape == (3, len(t) - 1, 2)
    assert math.isfinite(setpoint.peak_rates().max())
