"""The compiled kernel of the trajectory node's setpoint peaks (numba), plain numbers, no ROS.

:func:`pkm_control.interpolation.polynomial_range` bounds polynomials on
[0, 1] by Bernstein hulls and de Casteljau halvings, vectorised over the
polynomials: one numpy pass per halving level, up to RANGE_DEPTH of them,
each a few tens of numpy calls whatever the number of polynomials.  The
trajectory node bounds |v|, |a|, |j| of every segment of a setpoint so,
when a new motion's first commands are out and at every window appended:
in one process 0.7 ms for the 9 polynomials of a 4-knot setpoint, and
1.5 us a polynomial for large windows (random quintics), inside the
executor thread that runs the control loop.  :func:`polynomial_range`
here computes the same bounds with one compiled loop per polynomial: the
same halvings, in the same order of operations, so that its results equal
the numpy version's (the reference, test/test_interpolation.py).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from pkm_control.interpolation import RANGE_DEPTH, range_inputs

__all__ = ['polynomial_range', 'upper_bounds', 'warm_up']


@njit(cache=True, nogil=True, error_model='numpy')
def upper_bounds(b, slack, depth):
    """Upper bound of each Bernstein polynomial (n + 1, M) over [0, 1], and where.

    The compiled ``interpolation._upper``: per polynomial the best value
    seen (the ends, then the midpoints of the pieces halved), and the
    pieces whose hull exceeds it by more than ``slack`` halved again, at
    most ``depth`` times.

    :param b: Bernstein coefficients (n + 1, M), float64.
    :param slack: Allowed overestimate per polynomial, (M,).
    :param depth: Most halvings (RANGE_DEPTH).
    :return: (bound, where), each (M,): bound >= the maximum, at most
        ``slack`` above it once the pieces closed; the fraction of the best
        value found.
    """
    n1, m = b.shape
    n = n1 - 1
    bound = np.empty(m)
    where = np.empty(m)
    work = np.empty(n1)
    # The pieces alive (coefficients, start, width) and the next level's, in
    # buffers reused from polynomial to polynomial, grown when a level needs more.
    capacity = 64
    coeff, start, width = np.empty((capacity, n1)), np.empty(capacity), np.empty(capacity)
    halves = np.empty((2 * capacity, n1))
    next_start, next_width = np.empty(2 * capacity), np.empty(2 * capacity)
    mids = np.empty(capacity)
    alive = np.empty(2 * capacity, dtype=np.bool_)
    for p in range(m):
        best = max(b[0, p], b[n, p])
        at = 1.0 if b[n, p] > b[0, p] else 0.0
        s = slack[p]
        top = b[0, p]
        for r in range(1, n1):
            top = max(top, b[r, p])
        if not top > best + s:
            bound[p] = best + s
            where[p] = at
            continue
        coeff[0, :] = b[:, p]
        start[0] = 0.0
        width[0] = 1.0
        k = 1
        for _ in range(depth):
            if k == 0:
                break
            # Left halves first, then right halves, as the numpy version orders them.
            for i in range(k):
                for r in range(n1):
                    work[r] = coeff[i, r]
                halves[i, 0] = work[0]
                halves[k + i, n] = work[n]
                for level in range(1, n1):
                    for r in range(n1 - level):
                        work[r] = 0.5 * (work[r] + work[r + 1])
                    halves[i, level] = work[0]
                    halves[k + i, n - level] = work[n - level]
                mids[i] = work[0]
                half = 0.5 * width[i]
                next_start[i], next_width[i] = start[i], half
                next_start[k + i], next_width[k + i] = start[i] + half, half
            before = best
            for i in range(k):
                best = max(best, mids[i])
            for i in range(k):  # the last piece that reached the new best names where
                if mids[i] > before and mids[i] == best:
                    at = start[i] + 0.5 * width[i]
            # The halves whose hull still exceeds best + s stay, in order.
            kept = 0
            for i in range(2 * k):
                top = halves[i, 0]
                for r in range(1, n1):
                    top = max(top, halves[i, r])
                alive[i] = top > best + s
                kept += alive[i]
            if kept > capacity:
                capacity = 2 * kept
                coeff, start, width = (np.empty((capacity, n1)), np.empty(capacity),
                                       np.empty(capacity))
                mids = np.empty(capacity)
            j = 0
            for i in range(2 * k):
                if alive[i]:
                    for r in range(n1):
                        coeff[j, r] = halves[i, r]
                    start[j], width[j] = next_start[i], next_width[i]
                    j += 1
            if 2 * kept > halves.shape[0]:
                halves = np.empty((2 * capacity, n1))
                next_start, next_width = np.empty(2 * capacity), np.empty(2 * capacity)
                alive = np.empty(2 * capacity, dtype=np.bool_)
            k = kept
        top = best + s
        for i in range(k):
            for r in range(n1):
                top = max(top, coeff[i, r])
        bound[p] = top
        where[p] = at
    return bound, where


def polynomial_range(c, slack=None):
    """:func:`pkm_control.interpolation.polynomial_range`, compiled: the same bounds.

    :param c: Power-basis coefficients (n + 1, M) in the fraction f.
    :param slack: Allowed overestimate per polynomial, (M,) or a float;
        default RANGE_SLACK times the largest |Bernstein coefficient|.
    :return: (low, high, at_low, at_high), each (M,).
    """
    b, slack = range_inputs(c, slack)
    high, at_high = upper_bounds(b, slack, RANGE_DEPTH)
    neg_low, at_low = upper_bounds(-b, slack, RANGE_DEPTH)
    return -neg_low, high, at_low, at_high


def warm_up() -> float:
    """Load (or compile, the first time) the kernel; the seconds it took.

    numba compiles on first use and caches next to this module: a node
    calls this at start-up, so that its first setpoint does not wait for it.
    """
    import time
    began = time.perf_counter()
    polynomial_range(np.array([[0.0], [1.0], [-1.0]]))  # x - x^2: an interior maximum
    return time.perf_counter() - began
