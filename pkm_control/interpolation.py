"""Interpolation shared by planning and runtime (plain numpy, no ROS).

The guard places setpoints so that their interpolation stays within the
chord tolerance of the certified path and inside the joint range; the
trajectory node interpolates the same setpoints.  Both must mean the same
curve, so the curve's evaluation and its exact extrema live here, once.
"""

from __future__ import annotations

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
    """The cubic Hermite interval at fraction ``s``: one pair of joints, plain floats.

    For one configuration per control cycle (2 joints, as the 2-DOF family
    has), where numpy scalars cost more than the arithmetic.

    :param s: Fraction of the interval, in [0, 1).
    :param h: The interval's duration (s), > 0.
    :param q0: (q1, q2) at the interval's start (m); ``q1`` at its end.
    :param v0: Velocities (m/s) at the start; ``v1`` at the end.
    :return: (positions (m), velocities (m/s), accelerations (m/s^2)), each
        a 2-tuple.
    """
    (w0, w1, w2, w3), (d0, d1, d2, d3), (e0, e1, e2, e3) = hermite_weights(s, h)
    return ((w0 * q0[0] + w1 * v0[0] + w2 * q1[0] + w3 * v1[0],
             w0 * q0[1] + w1 * v0[1] + w2 * q1[1] + w3 * v1[1]),
            (d0 * q0[0] + d1 * v0[0] + d2 * q1[0] + d3 * v1[0],
             d0 * q0[1] + d1 * v0[1] + d2 * q1[1] + d3 * v1[1]),
            (e0 * q0[0] + e1 * v0[0] + e2 * q1[0] + e3 * v1[0],
             e0 * q0[1] + e1 * v0[1] + e2 * q1[1] + e3 * v1[1]))
