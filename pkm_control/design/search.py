"""One-dimensional searches shared by the design steps (no ROS).

Bisection of a predicate (the base length and joint range roots) and
golden-section maximisation (rectangle orientation, sweep refinement).
"""

from __future__ import annotations

import math

__all__ = ['bisect', 'golden_max']


def bisect(predicate, lo, hi, iterations=80, xtol=0.0):
    """Shrink [lo, hi] with predicate(lo) False and predicate(hi) True."""
    for _ in range(iterations):
        mid = 0.5 * (lo + hi)
        if mid <= lo or mid >= hi or hi - lo <= xtol:
            break
        if predicate(mid):
            hi = mid
        else:
            lo = mid
    return lo, hi


def golden_max(f, lo, hi, iterations):
    """Maximise a unimodal f on [lo, hi] by golden-section search; (x, f(x))."""
    ratio = (math.sqrt(5.0) - 1.0) / 2.0
    a, b = lo, hi
    c = b - ratio * (b - a)
    d = a + ratio * (b - a)
    fc, fd = f(c), f(d)
    for _ in range(iterations):
        if fc >= fd:
            b, d, fd = d, c, fc
            c = b - ratio * (b - a)
            fc = f(c)
        else:
            a, c, fc = c, d, fd
            d = a + ratio * (b - a)
            fd = f(d)
    return (c, fc) if fc >= fd else (d, fd)
