"""Compiled per-blend loops of the path geometry (numba), plain arrays, no ROS.

The blending (:mod:`pkm_control.planning.blending`) evaluates a quintic per
blend at dozens of parameters; as numpy array expressions that costs more
in temporaries and dispatch than in arithmetic (a profile of a 5000-segment
spiral spent 0.44 s there).  These loops compute the very same quantities,
in the same order of operations as the numpy expressions they replace (so
equal up to the summation order of a dot product), one blend at a time.
Everything is in {w} (m) relative to a blend's corner; ``coeffs`` are the
monomial coefficients (N, 6, 2) of P(u) - V, u in [0, 1].

Compiled on first use and cached on disk (``cache=True``).
"""

from __future__ import annotations

import math

import numba
import numpy as np

__all__ = ['check_blends', 'arc_tables', 'arc_lengths', 'blend_points', 'parameters_of']

# IEEE division (inf, NaN) as numpy's, not Python's ZeroDivisionError.
_jit = numba.njit(cache=True, nogil=True, error_model='numpy')


@_jit
def _horner(c, n, u, order):
    """Derivative ``order`` (0..3) of blend ``n``'s quintic at u: (x, y).

    Horner's scheme on the derivative's coefficients m!/(m - order)! c_m,
    written out per order (a loop over a runtime order does not unroll).
    """
    if order == 0:
        x = ((((c[n, 5, 0] * u + c[n, 4, 0]) * u + c[n, 3, 0]) * u + c[n, 2, 0]) * u
             + c[n, 1, 0]) * u + c[n, 0, 0]
        y = ((((c[n, 5, 1] * u + c[n, 4, 1]) * u + c[n, 3, 1]) * u + c[n, 2, 1]) * u
             + c[n, 1, 1]) * u + c[n, 0, 1]
    elif order == 1:
        x = (((5.0 * c[n, 5, 0] * u + 4.0 * c[n, 4, 0]) * u + 3.0 * c[n, 3, 0]) * u
             + 2.0 * c[n, 2, 0]) * u + c[n, 1, 0]
        y = (((5.0 * c[n, 5, 1] * u + 4.0 * c[n, 4, 1]) * u + 3.0 * c[n, 3, 1]) * u
             + 2.0 * c[n, 2, 1]) * u + c[n, 1, 1]
    elif order == 2:
        x = ((20.0 * c[n, 5, 0] * u + 12.0 * c[n, 4, 0]) * u + 6.0 * c[n, 3, 0]) * u \
            + 2.0 * c[n, 2, 0]
        y = ((20.0 * c[n, 5, 1] * u + 12.0 * c[n, 4, 1]) * u + 6.0 * c[n, 3, 1]) * u \
            + 2.0 * c[n, 2, 1]
    else:
        x = (60.0 * c[n, 5, 0] * u + 24.0 * c[n, 4, 0]) * u + 6.0 * c[n, 3, 0]
        y = (60.0 * c[n, 5, 1] * u + 24.0 * c[n, 4, 1]) * u + 6.0 * c[n, 3, 1]
    return x, y


@_jit
def _speed(c, n, u):
    x, y = _horner(c, n, u, 1)
    return math.sqrt(x * x + y * y)


@_jit
def _cell_length(c, n, u0, u1, gl_x, gl_w):
    """Arc length of blend ``n`` from u0 to u1 by Gauss-Legendre (gl_x, gl_w on [0, 1])."""
    total = 0.0
    for g in range(len(gl_x)):
        total += _speed(c, n, u0 + (u1 - u0) * gl_x[g]) * gl_w[g]
    return (u1 - u0) * total


@_jit
def _nan_to_num(x):
    if math.isnan(x):
        return 0.0
    if math.isinf(x):
        return 1.7976931348623157e308 if x > 0.0 else -1.7976931348623157e308
    return x


@_jit
def check_blends(b, t_in, t_out, sign, tolerance, weights, m5, shape_points, newton_steps):
    """The blend checks of :func:`pkm_control.planning.blending._check_blends`, per blend.

    :param b: Control points (N, 6, 2) relative to the corner (m).
    :param t_in: Incoming unit tangents (N, 2).
    :param t_out: Outgoing unit tangents (N, 2).
    :param sign: Sign of each turn (N,).
    :param tolerance: Largest deviation from the corner (m).
    :param weights: weights[i, j] = C(4,i) C(3,j) / C(7,i+j) (5, 4).
    :param m5: Bernstein -> monomial matrix (6, 6).
    :param shape_points: Samples of each blend (deviation, curvature).
    :param newton_steps: Newton steps refining the closest sample.
    :return: (ok, deviation (m), sampled curvature max (1/m), curvature bound
        (1/m), monomial coefficients (N, 6, 2)).
    """
    n_blends = b.shape[0]
    ok = np.zeros(n_blends, dtype=np.bool_)
    deviation = np.empty(n_blends)
    kappa_max = np.empty(n_blends)
    kappa_bound = np.empty(n_blends)
    coeffs = np.zeros((n_blends, 6, 2))
    d = np.empty((5, 2))
    e = np.empty((4, 2))
    coef = np.empty(8)
    dist_sq = np.empty(shape_points)
    kappa = np.empty(shape_points)
    last = shape_points - 1
    for n in range(n_blends):
        big_d = 0.0
        big_b = 0.0
        for k in range(6):
            big_b = max(big_b, abs(b[n, k, 0]), abs(b[n, k, 1]))
        for k in range(5):
            for j in range(2):
                d[k, j] = 5.0 * (b[n, k + 1, j] - b[n, k, j])
                big_d = max(big_d, abs(d[k, j]))
        for k in range(4):
            for j in range(2):
                e[k, j] = 20.0 * ((b[n, k + 2, j] - b[n, k + 1, j])
                                  - (b[n, k + 1, j] - b[n, k, j]))
        for k in range(8):
            coef[k] = 0.0
        for i in range(5):
            for j in range(4):
                coef[i + j] += weights[i, j] * (d[i, 0] * e[j, 1] - d[i, 1] * e[j, 0])
        noise = 1e-12 * big_d * 20.0 * big_b
        convex = True
        for k in range(8):
            if not coef[k] * sign[n] >= -noise:
                convex = False
        bx = t_in[n, 0] + t_out[n, 0]
        by = t_in[n, 1] + t_out[n, 1]
        norm = math.sqrt(bx * bx + by * by)
        bx /= norm
        by /= norm
        along_min = math.inf
        for k in range(5):
            along_min = min(along_min, d[k, 0] * bx + d[k, 1] * by)
        forward = along_min > 0.0
        for m in range(6):
            for j in range(2):
                total = 0.0
                for i in range(6):
                    total += m5[m, i] * b[n, i, j]
                coeffs[n, m, j] = total
        # Branch-free sampling (it vectorises), then the reductions: numpy's
        # argmin (the first NaN, else the first smallest) and max (NaN if any).
        for k in range(shape_points):
            u = k / last
            px, py = _horner(coeffs, n, u, 0)
            d1x, d1y = _horner(coeffs, n, u, 1)
            d2x, d2y = _horner(coeffs, n, u, 2)
            dist_sq[k] = px * px + py * py
            speed = math.sqrt(d1x * d1x + d1y * d1y)
            kappa[k] = abs(d1x * d2y - d1y * d2x) / (speed * speed * speed)
        best = 0
        kmax = kappa[0]
        for k in range(1, shape_points):
            if not dist_sq[k] >= dist_sq[best] and not math.isnan(dist_sq[best]):
                best = k
            if not kappa[k] <= kmax and not math.isnan(kmax):
                kmax = kappa[k]
        best_distance = math.sqrt(dist_sq[best])
        lo = max(best - 1, 0) / last
        hi = min(best + 1, last) / last
        x = best / last
        for _ in range(newton_steps):
            p0x, p0y = _horner(coeffs, n, x, 0)
            p1x, p1y = _horner(coeffs, n, x, 1)
            p2x, p2y = _horner(coeffs, n, x, 2)
            f = p0x * p1x + p0y * p1y
            df = (p1x * p1x + p1y * p1y) + (p0x * p2x + p0y * p2y)
            x = min(max(_nan_to_num(x - f / df), lo), hi)
        rx, ry = _horner(coeffs, n, x, 0)
        refined = math.sqrt(rx * rx + ry * ry)
        if math.isnan(best_distance) or math.isnan(refined):
            dev = math.nan
        else:
            dev = min(best_distance, refined)
        deviation[n] = dev
        kappa_max[n] = kmax
        second = 0.0
        for k in range(4):
            second = max(second, math.hypot(e[k, 0], e[k, 1]))
        if forward:
            low = max(along_min, 0.0)
            kappa_bound[n] = second / (low * low)
        else:
            kappa_bound[n] = math.inf
        ok[n] = convex and forward and dev <= tolerance
    return ok, deviation, kappa_max, kappa_bound, coeffs


@_jit
def arc_tables(coeffs, cells, gl_x, gl_w):
    """Arc length at u = k / cells, k = 0..cells, of each blend: (N, cells + 1) (m)."""
    n_blends = coeffs.shape[0]
    table = np.zeros((n_blends, cells + 1))
    for n in range(n_blends):
        total = 0.0
        for k in range(cells):
            total += _cell_length(coeffs, n, k / cells, (k + 1) / cells, gl_x, gl_w)
            table[n, k + 1] = total
    return table


@_jit
def arc_lengths(coeffs, pieces, u0, u1, gl_x, gl_w):
    """Arc length (m) of blend pieces[k] from u0[k] to u1[k], inside one table cell, (N,)."""
    out = np.empty(len(u0))
    for k in range(len(u0)):
        out[k] = _cell_length(coeffs, pieces[k], u0[k], u1[k], gl_x, gl_w)
    return out


@_jit
def blend_points(coeffs, corners, pieces, u):
    """Points, unit tangents, curvatures and their arc-length rates of blend pieces[k] at u[k].

    :return: (points (N, 2) (m), tangents (N, 2), kappa (N,) (1/m),
        dkappa/ds (N,) (1/m^2)).
    """
    n_points = len(u)
    points = np.empty((n_points, 2))
    tangents = np.empty((n_points, 2))
    kappa = np.empty(n_points)
    kappa_s = np.empty(n_points)
    for k in range(n_points):
        n = pieces[k]
        x0, y0 = _horner(coeffs, n, u[k], 0)
        x1, y1 = _horner(coeffs, n, u[k], 1)
        x2, y2 = _horner(coeffs, n, u[k], 2)
        x3, y3 = _horner(coeffs, n, u[k], 3)
        speed = math.hypot(x1, y1)
        c12 = x1 * y2 - y1 * x2
        dk_du = ((x1 * y3 - y1 * x3) / speed ** 3
                 - 3.0 * c12 * (x1 * x2 + y1 * y2) / speed ** 5)
        points[k, 0] = corners[n, 0] + x0
        points[k, 1] = corners[n, 1] + y0
        tangents[k, 0] = x1 / speed
        tangents[k, 1] = y1 / speed
        kappa[k] = c12 / speed ** 3
        kappa_s[k] = dk_du / speed
    return points, tangents, kappa, kappa_s


@_jit
def parameters_of(coeffs, tables, pieces, local, newton_steps, gl_x, gl_w):
    """Bezier parameter u of arc length ``local[k]`` (m) on blend pieces[k], (N,).

    The table's cell, linear inside it, then Newton steps on the arc length
    (table + Gauss-Legendre from the cell start), clipped to [0, 1].
    """
    cells = tables.shape[1] - 1
    out = np.empty(len(local))
    for k in range(len(local)):
        n = pieces[k]
        s = local[k]
        cell = 0
        for j in range(1, cells + 1):
            if tables[n, j] <= s:
                cell += 1
        cell = min(max(cell, 0), cells - 1)
        low = tables[n, cell]
        high = tables[n, cell + 1]
        frac = (s - low) / (high - low)
        frac = min(max(_nan_to_num(frac), 0.0), 1.0)
        u = (cell + frac) / cells
        for _ in range(newton_steps):
            u0 = min(max(math.floor(min(max(u, 0.0), 1.0) * cells), 0.0), cells - 1.0)
            at = tables[n, int(u0)] + _cell_length(coeffs, n, u0 / cells, u, gl_x, gl_w)
            u = min(max(u - (at - s) / _speed(coeffs, n, u), 0.0), 1.0)
        out[k] = u
    return out


@_jit
def kept_vertices(start, vertices, min_length):
    """Which vertices end a segment longer than ``min_length`` (m) from the last kept point.

    The polyline start -> vertices[0] -> ...: a vertex within ``min_length``
    of the point before it (the start or the last kept vertex) is dropped.
    :return: A mask (N,).
    """
    keep = np.zeros(len(vertices), dtype=np.bool_)
    cx = start[0]
    cy = start[1]
    for j in range(len(vertices)):
        if math.hypot(vertices[j, 0] - cx, vertices[j, 1] - cy) > min_length:
            keep[j] = True
            cx = vertices[j, 0]
            cy = vertices[j, 1]
    return keep
