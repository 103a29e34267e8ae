"""Interpolation shared by planning and runtime (plain numpy, no ROS).

The guard places setpoints so that their interpolation stays within the
chord tolerance of the certified path and inside the joint range; the
trajectory node interpolates the same setpoints.  Both must mean the same
curve, so the curve's evaluation and its exact extrema live here, once.
"""

from __future__ import annotations

import numpy as np

__all__ = ['hermite_range', 'hermite_range_pairs']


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
    dt = np.asarray(dt, dtype=float)[:, None]
    m0, m1 = dt * v0, dt * v1
    # H(f) = a f^3 + b f^2 + m0 f + q0 on f in [0, 1].
    a = 2.0 * (q0 - q1) + m0 + m1
    b = 3.0 * (q1 - q0) - 2.0 * m0 - m1
    low, high = np.minimum(q0, q1), np.maximum(q0, q1)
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
        low = np.where(inside, np.minimum(low, value), low)
        high = np.where(inside, np.maximum(high, value), high)
    return low, high
