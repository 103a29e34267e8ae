"""Interpolation shared by planning and runtime (plain numpy, no ROS).

The guard places setpoints so that their interpolation stays within the
chord tolerance of the certified path and inside the joint range; the
trajectory node interpolates the same setpoints.  Both must mean the same
curve, so the curve's evaluation and its exact extrema live here, once.
"""

from __future__ import annotations

import functools
from math import comb

import numpy as np

__all__ = ['hermite_range', 'hermite_range_pairs', 'hermite_extrema_pairs', 'hermite_extrema',
           'hermite_weights', 'hermite_point']


def hermite_range(dt, q, v):
    """Exact extrema of cubic Hermite interpolation between knots.

    :param dt: Interval durations (s), (N - 1,).
    :param q: Knot positions, (N, J).
    :param v: Knot velocities, (N, J).
    :return: (low, high), each (N - 1, J): the least and largest value of
        each interval's cubic, its ends included.
    """
    q, v = np.asarray(q, dtype=float), np.asarray(v, dtype=float)
    return hermite_range_pairs(dt, q[:-1], q[1:], v[:-1], v[1:])


def hermite_range_pairs(dt, q0, q1, v0, v1):
    """Exact extrema of cubic Hermite intervals given by their end knots.

    :param dt: Interval durations (s), (M,).
    :param q0: Start positions, (M, J); ``q1`` the end positions.
    :param v0: Start velocities (per s), (M, J); ``v1`` the end velocities.
    :return: (low, high), each (M, J), as :func:`hermite_range`.
    """
    low, high, _, _ = hermite_extrema_pairs(dt, q0, q1, v0, v1)
    return low, high


def hermite_extrema_pairs(dt, q0, q1, v0, v1):
    """Exact extrema of cubic Hermite intervals, and where in each they lie.

    :param dt: Interval durations (s), (M,).
    :param q0: Start positions, (M, J); ``q1`` the end positions.
    :param v0: Start velocities (per s), (M, J); ``v1`` the end velocities.
    :return: (low, high, at_low, at_high), each (M, J): the least and
        largest value of each interval's cubic, its ends included, and the
        fraction f in [0, 1] of the interval where each is reached (an end
        on ties with the interior, the start on ties between the ends).
    """
    q0, q1 = np.asarray(q0, dtype=float), np.asarray(q1, dtype=float)
    dt = np.asarray(dt, dtype=float)[:, None]
    m0, m1 = dt * v0, dt * v1
    # H(f) = a f^3 + b f^2 + m0 f + q0 on f in [0, 1].
    a = 2.0 * (q0 - q1) + m0 + m1
    b = 3.0 * (q1 - q0) - 2.0 * m0 - m1
    low, high = np.minimum(q0, q1), np.maximum(q0, q1)
    at_low = np.where(q1 < q0, 1.0, 0.0)
    at_high = np.where(q1 > q0, 1.0, 0.0)
    # H'(f) = 3a f^2 + 2b f + m0 = 0.
    qa, qb, qc = 3.0 * a, 2.0 * b, m0
    with np.errstate(invalid='ignore', divide='ignore'):
        disc = qb * qb - 4.0 * qa * qc
        root = np.sqrt(np.maximum(disc, 0.0))
        quadratic = np.abs(qa) > 1e-300
        candidates = [np.where(quadratic, (-qb - root) / (2.0 * qa), -qc / qb),
                      np.where(quadratic, (-qb + root) / (2.0 * qa), np.nan)]
    for f in candidates:
        inside = np.isfinite(f) & (f > 0.0) & (f < 1.0) & (disc >= 0.0)
        f = np.where(inside, f, 0.0)
        value = ((a * f + b) * f + m0) * f + q0
        at_low = np.where(inside & (value < low), f, at_low)
        at_high = np.where(inside & (value > high), f, at_high)
        low = np.where(inside, np.minimum(low, value), low)
        high = np.where(inside, np.maximum(high, value), high)
    return low, high, at_low, at_high


def hermite_extrema(times, q, v):
    """Per joint, the least and largest value of a whole Hermite spline, and where.

    :param times: Knot times (s), (N,), increasing.
    :param q: Knot positions, (N, J).
    :param v: Knot velocities (per s), (N, J).
    :return: (low, high, where_low, where_high), each (J,); ``where`` is
        k + f, knot k plus the fraction f of the interval after it (a whole
        number is the knot itself; the first such place on ties).
    """
    t = np.asarray(times, dtype=float)
    q, v = np.asarray(q, dtype=float), np.asarray(v, dtype=float)
    if len(t) < 2:
        return (q.min(axis=0), q.max(axis=0), q.argmin(axis=0).astype(float),
                q.argmax(axis=0).astype(float))
    low, high, at_low, at_high = hermite_extrema_pairs(np.diff(t), q[:-1], q[1:], v[:-1], v[1:])
    joints = np.arange(q.shape[1])
    k_low, k_high = low.argmin(axis=0), high.argmax(axis=0)
    return (low[k_low, joints], high[k_high, joints], k_low + at_low[k_low, joints],
            k_high + at_high[k_high, joints])


def hermite_weights(s, h):
    """Weights of the knots in a cubic Hermite interval and its derivatives.

    Works on floats and on numpy arrays of fractions alike.

    :param s: Fraction of the interval, in [0, 1].
    :param h: The interval's duration (s).
    :return: (value, rate, curvature): each the 4 weights of (q0, v0, q1,
        v1) in the interpolated position, its time derivative (per s) and
        its second derivative (per s^2).
    """
    s2 = s * s
    s3 = s2 * s
    d00 = (6.0 * s2 - 6.0 * s) / h
    e00 = (12.0 * s - 6.0) / (h * h)
    value = (2.0 * s3 - 3.0 * s2 + 1.0, (s3 - 2.0 * s2 + s) * h, 3.0 * s2 - 2.0 * s3,
             (s3 - s2) * h)
    rate = (d00, 3.0 * s2 - 4.0 * s + 1.0, -d00, 3.0 * s2 - 2.0 * s)
    curvature = (e00, (6.0 * s - 4.0) / h, -e00, (6.0 * s - 2.0) / h)
    return value, rate, curvature


def hermite_point(s, h, q0, q1, v0, v1):
    """The cubic Hermite interval at fraction ``s``: one configuration, plain floats.

    For one configuration per control cycle (2 or 3 joints), where numpy
    scalars cost more than the arithmetic.

    :param s: Fraction of the interval, in [0, 1).
    :param h: The interval's duration (s), > 0.
    :param q0: Joint positions at the interval's start (m); ``q1`` at its end.
    :param v0: Velocities (m/s) at the start; ``v1`` at the end.
    :return: (positions (m), velocities (m/s), accelerations (m/s^2)), each
        a tuple of one value per joint.
    """
    (w0, w1, w2, w3), (d0, d1, d2, d3), (e0, e1, e2, e3) = hermite_weights(s, h)
    p, v, a = [], [], []
    for k in range(len(q0)):
        x0, m0, x1, m1 = q0[k], v0[k], q1[k], v1[k]
        p.append(w0 * x0 + w1 * m0 + w2 * x1 + w3 * m1)
        v.append(d0 * x0 + d1 * m0 + d2 * x1 + d3 * m1)
        a.append(e0 * x0 + e1 * m0 + e2 * x1 + e3 * m1)
    return tuple(p), tuple(v), tuple(a)


# ------------------------------------------------------------------ quintic
#
# A quintic Hermite segment meets (position, velocity, acceleration) at both
# ends, so a spline of them is C2: the interpolation of setpoints with
# accelerations (JointTrajectoryPoint.accelerations), as ros2_control's
# joint_trajectory_controller interpolates them too.  In the fraction f in
# [0, 1] of a segment of duration h it is p(f) = sum_k c_k f^k with
#   c0 = p0, c1 = h v0, c2 = h^2 a0 / 2,
#   c3 = 10 d - 6 h v0 - 4 h v1 - (3 a0 - a1) h^2 / 2,
#   c4 = -15 d + 8 h v0 + 7 h v1 + (3 a0 - 2 a1) h^2 / 2,
#   c5 = 6 d - 3 h v0 - 3 h v1 - (a0 - a1) h^2 / 2,      d = p1 - p0;
# the time derivatives are p^(k)(f) / h^k.

# Bernstein subdivision: most halvings, and the default slack of the bounds
# relative to the polynomial's own size (far below any tolerance in use).
RANGE_DEPTH = 48
RANGE_SLACK = 1e-12

__all__ += ['RANGE_DEPTH', 'RANGE_SLACK', 'bernstein_matrix', 'bernstein_coefficients',
            'range_inputs',
            'quintic_coefficients', 'quintic_evaluate',
            'quintic_point', 'polynomial_range', 'quintic_extrema_pairs', 'quintic_extrema',
            'derivative_coefficients', 'segment_peaks', 'cubic_coefficients']


def quintic_coefficients(h, p0, p1, v0, v1, a0, a1):
    """Power-basis coefficients of quintic Hermite segments in their fraction f.

    All arguments broadcast together (e.g. ``h`` (M, 1) with the rest (M, J)).

    :param h: Segment durations (s), > 0.
    :param p0: Start positions (m); ``p1`` the end positions.
    :param v0: Start velocities (m/s); ``v1`` the end velocities.
    :param a0: Start accelerations (m/s^2); ``a1`` the end accelerations.
    :return: (6, ...) array c with p(f) = sum_k c[k] f^k (m), f in [0, 1].
    """
    h = np.asarray(h, dtype=float)
    p0, p1 = np.asarray(p0, dtype=float), np.asarray(p1, dtype=float)
    m0, m1 = h * np.asarray(v0, dtype=float), h * np.asarray(v1, dtype=float)
    h2 = h * h
    b0, b1 = h2 * np.asarray(a0, dtype=float), h2 * np.asarray(a1, dtype=float)
    d = p1 - p0
    c3 = 10.0 * d - 6.0 * m0 - 4.0 * m1 - 1.5 * b0 + 0.5 * b1
    c4 = -15.0 * d + 8.0 * m0 + 7.0 * m1 + 1.5 * b0 - b1
    c5 = 6.0 * d - 3.0 * m0 - 3.0 * m1 - 0.5 * b0 + 0.5 * b1
    return np.stack(np.broadcast_arrays(p0, m0, 0.5 * b0, c3, c4, c5))


def cubic_coefficients(h, p0, p1, v0, v1):
    """The cubic Hermite segments of :func:`hermite_weights` as (6, ...) power-basis coefficients.

    The same layout as :func:`quintic_coefficients` (c4 = c5 = 0), so that
    :func:`quintic_evaluate` and :func:`segment_peaks` serve both.
    """
    h = np.asarray(h, dtype=float)
    p0, p1 = np.asarray(p0, dtype=float), np.asarray(p1, dtype=float)
    m0, m1 = h * np.asarray(v0, dtype=float), h * np.asarray(v1, dtype=float)
    a = 2.0 * (p0 - p1) + m0 + m1
    b = 3.0 * (p1 - p0) - 2.0 * m0 - m1
    p0, m0, a, b = np.broadcast_arrays(p0, m0, a, b)
    zero = np.zeros_like(p0)
    return np.stack([p0, m0, b, a, zero, zero])


def quintic_evaluate(c, h, f):
    """Position, velocity, acceleration and jerk of segments at fractions ``f``.

    Vectorised: ``c`` (6, ...) from :func:`quintic_coefficients`, ``h``
    (s) and ``f`` (in [0, 1]) broadcast with ``c[0]``.

    :return: (p (m), v (m/s), a (m/s^2), j (m/s^3)).
    """
    c0, c1, c2, c3, c4, c5 = c
    h = np.asarray(h, dtype=float)
    f = np.asarray(f, dtype=float)
    p = c0 + f * (c1 + f * (c2 + f * (c3 + f * (c4 + f * c5))))
    v = (c1 + f * (2.0 * c2 + f * (3.0 * c3 + f * (4.0 * c4 + f * 5.0 * c5)))) / h
    a = (2.0 * c2 + f * (6.0 * c3 + f * (12.0 * c4 + f * 20.0 * c5))) / (h * h)
    j = (6.0 * c3 + f * (24.0 * c4 + f * 60.0 * c5)) / (h * h * h)
    return p, v, a, j


def quintic_point(s, h, q0, q1, v0, v1, a0, a1):
    """The quintic Hermite segment at fraction ``s``: one configuration, plain floats.

    The scalar twin of :func:`quintic_coefficients` and
    :func:`quintic_evaluate` for one configuration per control cycle (2 or
    3 joints), where numpy scalars cost more than the arithmetic.

    :param s: Fraction of the segment, in [0, 1].
    :param h: The segment's duration (s), > 0.
    :param q0: Joint positions at the segment's start (m); ``q1`` at its end.
    :param v0: Velocities (m/s) at the start; ``v1`` at the end.
    :param a0: Accelerations (m/s^2) at the start; ``a1`` at the end.
    :return: (positions (m), velocities (m/s), accelerations (m/s^2)), each
        a tuple of one value per joint.
    """
    h2 = h * h
    out_p, out_v, out_a = [], [], []
    for k in range(len(q0)):
        p0, m0, m1 = q0[k], h * v0[k], h * v1[k]
        b0, b1 = h2 * a0[k], h2 * a1[k]
        d = q1[k] - p0
        c2 = 0.5 * b0
        c3 = 10.0 * d - 6.0 * m0 - 4.0 * m1 - 1.5 * b0 + 0.5 * b1
        c4 = -15.0 * d + 8.0 * m0 + 7.0 * m1 + 1.5 * b0 - b1
        c5 = 6.0 * d - 3.0 * m0 - 3.0 * m1 - 0.5 * b0 + 0.5 * b1
        out_p.append(p0 + s * (m0 + s * (c2 + s * (c3 + s * (c4 + s * c5)))))
        out_v.append((m0 + s * (2.0 * c2 + s * (3.0 * c3 + s * (4.0 * c4 + s * 5.0 * c5))))
                     / h)
        out_a.append((2.0 * c2 + s * (6.0 * c3 + s * (12.0 * c4 + s * 20.0 * c5))) / h2)
    return tuple(out_p), tuple(out_v), tuple(out_a)


def derivative_coefficients(c, order=1):
    """Power-basis coefficients (in f) of the ``order``-th derivative in f of ``c``.

    Divide by h^order for the time derivative.  The degree drops by
    ``order``: (n + 1 - order, ...) rows.
    """
    c = np.asarray(c, dtype=float)
    for _ in range(order):
        k = np.arange(1, len(c)).reshape((-1,) + (1,) * (c.ndim - 1))
        c = k * c[1:]
    return c


@functools.lru_cache(maxsize=None)
def bernstein_matrix(n: int) -> np.ndarray:
    """(n + 1, n + 1): power-basis coefficients to Bernstein coefficients over [0, 1]."""
    return np.array([[comb(i, k) / comb(n, k) if k <= i else 0.0 for k in range(n + 1)]
                     for i in range(n + 1)])


def bernstein_coefficients(c):
    """Bernstein coefficients over [0, 1] of power-basis coefficients (n + 1, ...)."""
    c = np.asarray(c, dtype=float)
    return np.tensordot(bernstein_matrix(len(c) - 1), c, 1)


def range_inputs(c, slack=None):
    """(Bernstein coefficients (n + 1, M), slack (M,)) of :func:`polynomial_range`'s input.

    The default slack is RANGE_SLACK times each polynomial's largest
    |Bernstein coefficient|; both arrays are contiguous and writable.
    """
    b = np.ascontiguousarray(bernstein_coefficients(c))
    if slack is None:
        slack = RANGE_SLACK * np.abs(b).max(axis=0)
    return b, np.broadcast_to(np.asarray(slack, dtype=float), b.shape[1:]).copy()


def _upper(b, slack):
    """Upper bound of each Bernstein polynomial (n + 1, M) over [0, 1], and where.

    See :func:`polynomial_range` for what the bound guarantees.
    """
    n = len(b) - 1
    best = np.maximum(b[0], b[n])
    where = np.where(b[n] > b[0], 1.0, 0.0)
    alive = np.flatnonzero(b.max(axis=0) > best + slack)
    owner, start, width, coeff = alive, np.zeros(len(alive)), np.ones(len(alive)), b[:, alive]
    for _ in range(RANGE_DEPTH):
        if not len(owner):
            break
        # de Casteljau at 1/2: the exact Bernstein coefficients of both halves.
        left, right = [coeff[0]], [coeff[n]]
        work = coeff
        for _ in range(n):
            work = 0.5 * (work[:-1] + work[1:])
            left.append(work[0])
            right.append(work[-1])
        mid_value = left[-1]
        half = 0.5 * width
        mid = start + half
        better = mid_value > best[owner]
        # Several pieces of one owner may improve it: keep the largest (maximum.at).
        np.maximum.at(best, owner, mid_value)
        hit = better & (mid_value == best[owner])
        where[owner[hit]] = mid[hit]
        coeff = np.concatenate([np.array(left), np.array(right[::-1])], axis=1)
        owner = np.concatenate([owner, owner])
        start = np.concatenate([start, mid])
        width = np.concatenate([half, half])
        keep = coeff.max(axis=0) > best[owner] + slack[owner]
        owner, start, width, coeff = owner[keep], start[keep], width[keep], coeff[:, keep]
    bound = best + slack
    if len(owner):
        np.maximum.at(bound, owner, coeff.max(axis=0))
    return bound, where


def polynomial_range(c, slack=None):
    """Conservative, tight bounds of polynomials over [0, 1]: Bernstein hull and subdivision.

    Why the bounds hold: on [0, 1] a polynomial of degree n is a convex
    combination of its Bernstein coefficients b_0..b_n (the Bernstein
    basis is non-negative and sums to 1), so it lies within [min b, max b],
    and b_0, b_n are its values at the ends.  De Casteljau's halving gives
    the exact Bernstein coefficients of each half.  Each polynomial's best
    attained value (ends and midpoints seen) is kept; a piece whose hull
    lies within ``slack`` of it cannot hold a value beyond best + slack and
    is dropped, the others are halved, at most RANGE_DEPTH times.  The
    upper bound returned is the larger of best + slack and the hulls of the
    pieces still open, so it is never below the true maximum; and since a
    piece's hull exceeds its maximum by O(width^2) the pieces close within
    a few tens of halvings: the bound then exceeds the maximum by at most
    ``slack``.  The lower bound likewise.

    :param c: Power-basis coefficients (n + 1, M) in the fraction f.
    :param slack: Allowed overestimate per polynomial (same unit as c),
        (M,) or a float; default RANGE_SLACK times the largest |coefficient|.
    :return: (low, high, at_low, at_high), each (M,): low <= min and high >=
        max over [0, 1], and the fraction where the best value found lies.

    The reference of :func:`pkm_control.runtime.kernels.polynomial_range`,
    which computes the same bounds compiled, one polynomial at a time.
    """
    b, slack = range_inputs(c, slack)
    high, at_high = _upper(b, slack)
    neg_low, at_low = _upper(-b, slack)
    return -neg_low, high, at_low, at_high


def _flat(c):
    """(6, ...) coefficients as (6, M) and the shape to restore."""
    c = np.asarray(c, dtype=float)
    return c.reshape(len(c), -1), c.shape[1:]


def quintic_extrema_pairs(dt, q0, q1, v0, v1, a0, a1):
    """Bounds of quintic Hermite segments given by their end knots, and where they lie.

    :param dt: Segment durations (s), (M,).
    :param q0: Start positions, (M, J); ``q1`` the end positions.
    :param v0: Start velocities (per s), (M, J); ``v1`` the end velocities.
    :param a0: Start accelerations (per s^2), (M, J); ``a1`` the end ones.
    :return: (low, high, at_low, at_high), each (M, J): conservative bounds
        of each segment's least and largest value, ends included, at most
        RANGE_SLACK times the segment's scale beyond the true extrema
        (:func:`polynomial_range`), and the fraction where each lies.
    """
    c = quintic_coefficients(np.asarray(dt, dtype=float)[:, None], q0, q1, v0, v1, a0, a1)
    flat, shape = _flat(c)
    return tuple(x.reshape(shape) for x in polynomial_range(flat))


def quintic_extrema(times, q, v, a):
    """Per joint, bounds of a whole quintic Hermite spline, and where they lie.

    :param times: Knot times (s), (N,), increasing.
    :param q: Knot positions, (N, J); ``v`` velocities, ``a`` accelerations.
    :return: (low, high, where_low, where_high), each (J,), as
        :func:`hermite_extrema` (``where`` is knot k plus the fraction).
    """
    t = np.asarray(times, dtype=float)
    q, v, a = (np.asarray(x, dtype=float) for x in (q, v, a))
    if len(t) < 2:
        return (q.min(axis=0), q.max(axis=0), q.argmin(axis=0).astype(float),
                q.argmax(axis=0).astype(float))
    low, high, at_low, at_high = quintic_extrema_pairs(np.diff(t), q[:-1], q[1:], v[:-1],
                                                       v[1:], a[:-1], a[1:])
    joints = np.arange(q.shape[1])
    k_low, k_high = low.argmin(axis=0), high.argmax(axis=0)
    return (low[k_low, joints], high[k_high, joints], k_low + at_low[k_low, joints],
            k_high + at_high[k_high, joints])


def segment_peaks(c, h, slack=None):
    """Peak |velocity|, |acceleration| and |jerk| of each segment (conservative bounds).

    :param c: (6, M, J) coefficients (:func:`quintic_coefficients` or
        :func:`cubic_coefficients`).
    :param h: Segment durations (s), (M,).
    :param slack: Relative overestimate allowed (default RANGE_SLACK).
    :return: (3, M, J): per segment and joint, bounds of the largest |v|
        (m/s), |a| (m/s^2) and |j| (m/s^3), each at most ``slack`` times the
        segment's own scale above the true peak (:func:`polynomial_range`).
    """
    c = np.asarray(c, dtype=float)
    h = np.asarray(h, dtype=float)[:, None]
    peaks = []
    for order in (1, 2, 3):
        d = derivative_coefficients(c, order) / h ** order
        flat, shape = _flat(d)
        scale = np.abs(flat).max(axis=0)
        low, high, _, _ = polynomial_range(flat, (RANGE_SLACK if slack is None else slack)
                                           * scale)
        peaks.append(np.maximum(-low, high).reshape(shape))
    return np.stack(peaks)
