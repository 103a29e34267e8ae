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

from pkm_control import kinematics as kin  # the core imports nothing of the planning

__all__ = ['check_blends', 'assemble', 'arc_lengths', 'blend_points', 'parameters_of',
           'path_points', 'kept_vertices', 'measures', 'grid_certified', 'path_derivatives',
           'controls', 'path_derivatives_of']

# IEEE division (inf, NaN) as numpy's, not Python's ZeroDivisionError.
_jit = numba.njit(cache=True, nogil=True, error_model='numpy')


# Horner's scheme on the coefficients m!/(m - order)! c_m of derivative
# ``order`` of blend n's quintic at u, written out per order: (x, y).
@_jit
def _p0(c, n, u):
    return (((((c[n, 5, 0] * u + c[n, 4, 0]) * u + c[n, 3, 0]) * u + c[n, 2, 0]) * u
             + c[n, 1, 0]) * u + c[n, 0, 0],
            ((((c[n, 5, 1] * u + c[n, 4, 1]) * u + c[n, 3, 1]) * u + c[n, 2, 1]) * u
             + c[n, 1, 1]) * u + c[n, 0, 1])


@_jit
def _p1(c, n, u):
    return ((((5.0 * c[n, 5, 0] * u + 4.0 * c[n, 4, 0]) * u + 3.0 * c[n, 3, 0]) * u
             + 2.0 * c[n, 2, 0]) * u + c[n, 1, 0],
            (((5.0 * c[n, 5, 1] * u + 4.0 * c[n, 4, 1]) * u + 3.0 * c[n, 3, 1]) * u
             + 2.0 * c[n, 2, 1]) * u + c[n, 1, 1])


@_jit
def _p2(c, n, u):
    return (((20.0 * c[n, 5, 0] * u + 12.0 * c[n, 4, 0]) * u + 6.0 * c[n, 3, 0]) * u
            + 2.0 * c[n, 2, 0],
            ((20.0 * c[n, 5, 1] * u + 12.0 * c[n, 4, 1]) * u + 6.0 * c[n, 3, 1]) * u
            + 2.0 * c[n, 2, 1])


@_jit
def _p3(c, n, u):
    return ((60.0 * c[n, 5, 0] * u + 24.0 * c[n, 4, 0]) * u + 6.0 * c[n, 3, 0],
            (60.0 * c[n, 5, 1] * u + 24.0 * c[n, 4, 1]) * u + 6.0 * c[n, 3, 1])


@_jit
def _speed(c, n, u):
    x, y = _p1(c, n, u)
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
        c0x, c1x, c2x, c3x, c4x, c5x = (coeffs[n, 0, 0], coeffs[n, 1, 0], coeffs[n, 2, 0],
                                        coeffs[n, 3, 0], coeffs[n, 4, 0], coeffs[n, 5, 0])
        c0y, c1y, c2y, c3y, c4y, c5y = (coeffs[n, 0, 1], coeffs[n, 1, 1], coeffs[n, 2, 1],
                                        coeffs[n, 3, 1], coeffs[n, 4, 1], coeffs[n, 5, 1])
        for k in range(shape_points):
            u = k / last
            px = ((((c5x * u + c4x) * u + c3x) * u + c2x) * u + c1x) * u + c0x
            py = ((((c5y * u + c4y) * u + c3y) * u + c2y) * u + c1y) * u + c0y
            d1x = (((5.0 * c5x * u + 4.0 * c4x) * u + 3.0 * c3x) * u + 2.0 * c2x) * u + c1x
            d1y = (((5.0 * c5y * u + 4.0 * c4y) * u + 3.0 * c3y) * u + 2.0 * c2y) * u + c1y
            d2x = ((20.0 * c5x * u + 12.0 * c4x) * u + 6.0 * c3x) * u + 2.0 * c2x
            d2y = ((20.0 * c5y * u + 12.0 * c4y) * u + 6.0 * c3y) * u + 2.0 * c2y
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
            p0x, p0y = _p0(coeffs, n, x)
            p1x, p1y = _p1(coeffs, n, x)
            p2x, p2y = _p2(coeffs, n, x)
            f = p0x * p1x + p0y * p1y
            df = (p1x * p1x + p1y * p1y) + (p0x * p2x + p0y * p2y)
            x = min(max(_nan_to_num(x - f / df), lo), hi)
        rx, ry = _p0(coeffs, n, x)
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
def _arc_table(coeffs, n, row, gl_x, gl_w, speeds):
    """Arc length at u = k / cells, k = 0..cells, of blend ``n`` into ``row`` (cells + 1) (m).

    ``speeds`` (cells * nodes) is room to work in.

    The speeds at all Gauss-Legendre nodes of the blend first, from the
    coefficients held in locals (a loop without branches, which
    vectorises), then the sums of :func:`_cell_length`.
    """
    cells = len(row) - 1
    nodes = len(gl_x)
    x5, x4, x3, x2, x1 = (5.0 * coeffs[n, 5, 0], 4.0 * coeffs[n, 4, 0],
                          3.0 * coeffs[n, 3, 0], 2.0 * coeffs[n, 2, 0], coeffs[n, 1, 0])
    y5, y4, y3, y2, y1 = (5.0 * coeffs[n, 5, 1], 4.0 * coeffs[n, 4, 1],
                          3.0 * coeffs[n, 3, 1], 2.0 * coeffs[n, 2, 1], coeffs[n, 1, 1])
    for k in range(cells):
        u0 = k / cells
        u1 = (k + 1) / cells
        for g in range(nodes):
            u = u0 + (u1 - u0) * gl_x[g]
            x = (((x5 * u + x4) * u + x3) * u + x2) * u + x1
            y = (((y5 * u + y4) * u + y3) * u + y2) * u + y1
            speeds[k * nodes + g] = math.sqrt(x * x + y * y)
    row[0] = 0.0
    total = 0.0
    for k in range(cells):
        cell = 0.0
        for g in range(nodes):
            cell += speeds[k * nodes + g] * gl_w[g]
        total += ((k + 1) / cells - k / cells) * cell
        row[k + 1] = total


@_jit
def assemble(starts, ends, tangents, lengths, poses, blended, straight, half_a, half_b,
             coeffs, blend_measures, tight, gl_x, gl_w, cells):
    """The executed path's pieces in path order (blending.blend_polyline's assembly).

    Slot 2j is the straight rest of segment j (if more than ``tight`` of it
    is left), slot 2j + 1 the blend at vertex j (if ``blended``); blends
    are numbered in vertex order: monomial ``coeffs`` (B, 6, 2) relative to
    the corner, ``blend_measures`` (3, B)
    (deviation, sampled and bounded curvature).  A blend's arc-length
    table (``cells`` + 1 points, :func:`arc_tables`' sums) gives its length;
    a blend that follows a blend starts where that one ends.

    :return: Per piece (P of them): kind (0 line, 1 blend), poses, starts,
        ends, tangents (P, 2), lengths, offsets (m), stop, corners (NaN
        for lines), coeffs (P, 6, 2), tables (P, cells + 1), the three
        measures (3, P) (0 for lines).
    """
    n = len(starts)
    count = 0
    for j in range(n):
        head = half_b[j - 1] if j > 0 and blended[j - 1] else 0.0
        tail = half_a[j] if j < n - 1 and blended[j] else 0.0
        if lengths[j] - head - tail > tight * lengths[j]:
            count += 1
        if j < n - 1 and blended[j]:
            count += 1
    kind = np.empty(count, dtype=np.int8)
    piece_poses = np.empty(count, dtype=np.int64)
    start = np.empty((count, 2))
    end = np.empty((count, 2))
    piece_tangents = np.empty((count, 2))
    length = np.empty(count)
    offsets = np.empty(count)
    # Every element is written once below (the line rows with their NaN and
    # zeros): at 10^6 pieces, zeroing first would be a second pass over them.
    stop = np.empty(count, dtype=np.bool_)
    corners = np.empty((count, 2))
    coeffs_out = np.empty((count, 6, 2))
    tables = np.empty((count, cells + 1))
    measures = np.empty((3, count))
    speeds = np.empty(cells * len(gl_x))
    p = 0
    blend = 0
    for j in range(n):
        head = half_b[j - 1] if j > 0 and blended[j - 1] else 0.0
        tail = half_a[j] if j < n - 1 and blended[j] else 0.0
        if lengths[j] - head - tail > tight * lengths[j]:
            kind[p] = 0
            for c in range(2):
                start[p, c] = starts[j, c] + head * tangents[j, c]
                end[p, c] = ends[j, c] - tail * tangents[j, c]
            length[p] = math.hypot(end[p, 0] - start[p, 0], end[p, 1] - start[p, 1])
            stop[p] = j == n - 1 or not (blended[j] or straight[j])
            piece_poses[p] = poses[j]
            piece_tangents[p, 0] = tangents[j, 0]
            piece_tangents[p, 1] = tangents[j, 1]
            corners[p, 0] = corners[p, 1] = np.nan
            coeffs_out[p] = 0.0
            tables[p] = 0.0
            for m in range(3):
                measures[m, p] = 0.0
            p += 1
        if j < n - 1 and blended[j]:
            kind[p] = 1
            stop[p] = False
            for c in range(2):
                corners[p, c] = ends[j, c]
                # The first and last control points (:func:`controls`).
                start[p, c] = ends[j, c] + -half_a[j] * tangents[j, c]
                end[p, c] = ends[j, c] + half_b[j] * tangents[j + 1, c]
                for i in range(6):
                    coeffs_out[p, i, c] = coeffs[blend, i, c]
            if p > 0 and kind[p - 1] == 1:
                start[p, 0] = end[p - 1, 0]
                start[p, 1] = end[p - 1, 1]
            for m in range(3):
                measures[m, p] = blend_measures[m, blend]
            _arc_table(coeffs, blend, tables[p], gl_x, gl_w, speeds)
            length[p] = tables[p, cells]
            piece_poses[p] = poses[j]
            piece_tangents[p, 0] = tangents[j, 0]
            piece_tangents[p, 1] = tangents[j, 1]
            blend += 1
            p += 1
    stop[count - 1] = True
    total = 0.0
    for p in range(count):
        offsets[p] = total
        total += length[p]
    return (kind, piece_poses, start, end, piece_tangents, length, offsets, stop, corners,
            coeffs_out, tables, measures)


@_jit
def controls(half_a, half_b, t_in, t_out, arc, kappa_a, kappa_b):
    """Blend control points (N, 6, 2) relative to the corner (blending's ``_controls``).

    :param half_a: Length used on the incoming segment (m); ``half_b`` on
        the outgoing one.
    :param t_in: Incoming unit tangents (N, 2); ``t_out`` outgoing ones.
    :param arc: The end speeds |dP/du| / 5 (m).
    :param kappa_a: End curvatures (1/m) at the start; ``kappa_b`` at the end.
    """
    b = np.empty((len(half_a), 6, 2))
    for k in range(len(half_a)):
        ta = half_a[k]
        tb = half_b[k]
        ca = arc[k] / ta
        cb = arc[k] / tb
        bend_a = 1.25 * kappa_a[k] * (ca * ta) ** 2
        bend_b = 1.25 * kappa_b[k] * (cb * tb) ** 2
        ix, iy = t_in[k, 0], t_in[k, 1]
        ox, oy = t_out[k, 0], t_out[k, 1]
        b[k, 0, 0] = -ta * ix
        b[k, 0, 1] = -ta * iy
        b[k, 1, 0] = -ta * (1.0 - ca) * ix
        b[k, 1, 1] = -ta * (1.0 - ca) * iy
        b[k, 2, 0] = -ta * (1.0 - 2.0 * ca) * ix + bend_a * -iy
        b[k, 2, 1] = -ta * (1.0 - 2.0 * ca) * iy + bend_a * ix
        b[k, 3, 0] = tb * (1.0 - 2.0 * cb) * ox + bend_b * -oy
        b[k, 3, 1] = tb * (1.0 - 2.0 * cb) * oy + bend_b * ox
        b[k, 4, 0] = tb * (1.0 - cb) * ox
        b[k, 4, 1] = tb * (1.0 - cb) * oy
        b[k, 5, 0] = tb * ox
        b[k, 5, 1] = tb * oy
    return b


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
        x0, y0 = _p0(coeffs, n, u[k])
        x1, y1 = _p1(coeffs, n, u[k])
        x2, y2 = _p2(coeffs, n, u[k])
        x3, y3 = _p3(coeffs, n, u[k])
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
    out = np.empty(len(local))
    for k in range(len(local)):
        out[k] = _parameter(coeffs, tables, pieces[k], local[k], newton_steps, gl_x, gl_w)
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


@_jit
def kept_vertices_3d(start, vertices, min_length):
    """:func:`kept_vertices` with the 3D distance: points (x, y, z) (m), a mask (N,)."""
    keep = np.zeros(len(vertices), dtype=np.bool_)
    cx = start[0]
    cy = start[1]
    cz = start[2]
    for j in range(len(vertices)):
        dx = vertices[j, 0] - cx
        dy = vertices[j, 1] - cy
        dz = vertices[j, 2] - cz
        if math.sqrt(dx * dx + dy * dy + dz * dz) > min_length:
            keep[j] = True
            cx = vertices[j, 0]
            cy = vertices[j, 1]
            cz = vertices[j, 2]
    return keep


@_jit
def _parameter(coeffs, tables, n, s, newton_steps, gl_x, gl_w):
    """Bezier parameter of arc length ``s`` (m) on blend ``n`` (see :func:`parameters_of`)."""
    cells = tables.shape[1] - 1
    cell = 0
    for j in range(1, cells + 1):
        if tables[n, j] <= s:
            cell += 1
    cell = min(max(cell, 0), cells - 1)
    low = tables[n, cell]
    high = tables[n, cell + 1]
    frac = min(max(_nan_to_num((s - low) / (high - low)), 0.0), 1.0)
    u = (cell + frac) / cells
    for _ in range(newton_steps):
        u0 = min(max(math.floor(min(max(u, 0.0), 1.0) * cells), 0.0), cells - 1.0)
        at = tables[n, int(u0)] + _cell_length(coeffs, n, u0 / cells, u, gl_x, gl_w)
        u = min(max(u - (at - s) / _speed(coeffs, n, u), 0.0), 1.0)
    return u


@_jit
def path_points(kind, starts, ends, tangents, lengths, corners, coeffs, tables, pieces, local,
                newton_steps, gl_x, gl_w):
    """Points (N, 2) (m) at arc length ``local[k]`` from the start of piece pieces[k].

    The points of :meth:`~pkm_control.planning.blending.BlendedPath.geometry`
    (``local`` clipped to the piece, a piece's ends exactly its end points)
    without the tangents and curvatures.
    """
    out = np.empty((len(pieces), 2))
    for k in range(len(pieces)):
        n = pieces[k]
        s = min(max(local[k], 0.0), lengths[n])
        if s >= lengths[n]:
            out[k, 0] = ends[n, 0]
            out[k, 1] = ends[n, 1]
        elif s <= 0.0:
            out[k, 0] = starts[n, 0]
            out[k, 1] = starts[n, 1]
        elif kind[n] == 0:
            out[k, 0] = starts[n, 0] + s * tangents[n, 0]
            out[k, 1] = starts[n, 1] + s * tangents[n, 1]
        else:
            x, y = _p0(coeffs, n, _parameter(coeffs, tables, n, s, newton_steps, gl_x, gl_w))
            out[k, 0] = corners[n, 0] + x
            out[k, 1] = corners[n, 1] + y
    return out


@_jit
def measures(points_w, cos_a, sin_a, origin_x, origin_y, u, base, length, w1, w2, assembly,
             lo, hi, status_codes):
    """The guard's measures (N, 7) at tool points ``points_w`` (N, 2) in {w} (m).

    The arithmetic of :func:`pkm_control.kinematics.evaluate` after
    :meth:`~pkm_control.kinematics.WorkArea.to_base`, one point at a time,
    in the columns of :class:`pkm_control.planning.measures.Column`
    (serial, parallel, lambda1, lambda2, rho1, rho2, status).

    :param u: Rail directions (2, 2) (rows u1, u2).
    :param lo: Least admitted slider position (m); ``hi`` the largest.
    :param status_codes: PointStatus OK, OUTSIDE_JOINT_RANGE,
        OTHER_ASSEMBLY_MODE, NO_IK_SOLUTION, NON_FINITE as floats (5,).
    """
    n_points = len(points_w)
    out = np.empty((n_points, 7))
    length_sq = length * length
    inv_length = 1.0 / length
    inv_length_sq = 1.0 / length_sq
    u1x, u1y, u2x, u2y = u[0, 0], u[0, 1], u[1, 0], u[1, 1]
    for k in range(n_points):
        px = points_w[k, 0]
        py = points_w[k, 1]
        x = px * cos_a - py * sin_a + origin_x
        y = px * sin_a + py * cos_a + origin_y
        xb = x - base
        along1 = x * u1x + y * u1y
        across1 = x * u1y - y * u1x
        along2 = xb * u2x + y * u2y
        across2 = xb * u2y - y * u2x
        root1 = math.sqrt(length_sq - across1 * across1)
        root2 = math.sqrt(length_sq - across2 * across2)
        rho1 = along1 - w1 * root1
        rho2 = along2 - w2 * root2
        a00 = x - rho1 * u1x
        a01 = y - rho1 * u1y
        a10 = xb - rho2 * u2x
        a11 = y - rho2 * u2y
        b1 = w1 * root1
        b2 = w2 * root2
        det_a = a00 * a11 - a01 * a10
        inv_det = 1.0 / det_a
        j00 = a11 * b1 * inv_det
        j01 = -a01 * b2 * inv_det
        j10 = -a10 * b1 * inv_det
        j11 = a00 * b2 * inv_det
        q = math.hypot(0.5 * (j00 + j11), 0.5 * (j10 - j01))
        r = math.hypot(0.5 * (j00 - j11), 0.5 * (j10 + j01))
        out[k, 0] = (math.nan if math.isnan(root1) or math.isnan(root2)
                     else min(root1, root2) * inv_length)
        out[k, 1] = abs(det_a) * inv_length_sq
        out[k, 2] = q + r
        out[k, 3] = abs(q - r)
        out[k, 4] = rho1
        out[k, 5] = rho2
        if not (math.isfinite(x) and math.isfinite(y)):
            status = status_codes[4]
        elif math.isnan(root1) or math.isnan(root2):
            status = status_codes[3]
        elif not (rho1 >= lo and rho1 <= hi and rho2 >= lo and rho2 <= hi):
            status = status_codes[1]
        elif not det_a * assembly > 0.0:
            status = status_codes[2]
        else:
            status = status_codes[0]
        out[k, 6] = status
    return out


@_jit
def _nan_min(a, b):
    return math.nan if math.isnan(a) or math.isnan(b) else min(a, b)


@_jit
def _nan_max(a, b):
    return math.nan if math.isnan(a) or math.isnan(b) else max(a, b)


@_jit
def _end_certified(m, k, half, chord, joints_ok, length, joint_range, tol, serial_margin,
                   parallel_margin, inv_lambda_max, inv_lambda_min, sqrt2):
    """True where :meth:`pkm_control.planning.certify.Certifier.certify` returns 0 at row k."""
    c = m[k, 0]
    path_lo_sq = c * c - 2.0 * half / length
    slide = length * (c - math.sqrt(max(path_lo_sq, 0.0)))
    rho1 = m[k, 4]
    rho2 = m[k, 5]
    first_order = (path_lo_sq > 0.0 and rho1 - slide >= -tol
                   and rho1 + slide <= joint_range + tol
                   and rho2 - slide >= -tol and rho2 + slide <= joint_range + tol)
    if not (first_order or joints_ok):
        return False
    c_lo_sq = c * c - 2.0 * (half + chord) / length
    c_lo = math.sqrt(max(c_lo_sq, 0.0))
    drop = c - c_lo
    if not (c_lo_sq > 0.0 and c_lo >= serial_margin):
        return False
    parallel_lo = m[k, 1] - 2.0 * drop
    if not (parallel_lo >= parallel_margin and parallel_lo > 0.0):
        return False
    dmu = sqrt2 * (1.0 / c_lo - 1.0 / c)
    return (1.0 / m[k, 2] - dmu >= inv_lambda_max) and (1.0 / m[k, 3] + dmu <= inv_lambda_min)


@_jit
def grid_certified(m, u, pieces, kappa_bound, chord, length, joint_range, tol, serial_margin,
                   parallel_margin, inv_lambda_max, inv_lambda_min):
    """Which intervals between neighbouring samples k, k + 1 are certified as they are.

    The first round of :meth:`pkm_control.planning.certify.Certifier.check`
    (its ``joints_by_curvature`` and ``certify`` at both ends, the same
    arithmetic) for the intervals between samples k and k + 1 (m: their
    measures (N, 7), u: path coordinates (m), pieces: the piece holding
    sample k + 1 and so the interval).  :return: A mask (N - 1,).
    """
    sqrt2 = math.sqrt(2.0)
    out = np.zeros(len(u) - 1, dtype=np.bool_)
    for k in range(len(u) - 1):
        half = 0.5 * (u[k + 1] - u[k])
        spacing = 2.0 * half
        c_sq = _nan_min(m[k, 0], m[k + 1, 0]) ** 2 - spacing / length
        c_lo = math.sqrt(max(c_sq, 0.0))
        bump = spacing * spacing / 8.0 * (1.0 / (length * c_lo ** 3)
                                          + kappa_bound[pieces[k + 1]] / c_lo)
        curved = c_sq > 0.0
        for col in (4, 5):
            curved = (curved and _nan_min(m[k, col], m[k + 1, col]) - bump >= -tol
                      and _nan_max(m[k, col], m[k + 1, col]) + bump <= joint_range + tol)
        out[k] = (_end_certified(m, k, half, chord, curved, length, joint_range, tol,
                                 serial_margin, parallel_margin, inv_lambda_max,
                                 inv_lambda_min, sqrt2)
                  and _end_certified(m, k + 1, half, chord, curved, length, joint_range, tol,
                                     serial_margin, parallel_margin, inv_lambda_max,
                                     inv_lambda_min, sqrt2))
    return out


@_jit
def path_derivatives(points, tangents, kappa, kappa_s, curved, u, base, length, modes):
    """The arithmetic of :func:`pkm_control.kinematics.path_derivatives`, one point at a time.

    :param points: Tool points (N, 2) in {b} (m).
    :param tangents: Unit tangents (N, 2) in {b}.
    :param kappa: Curvatures (N,) (1/m); ``kappa_s`` their rates (1/m^2);
        both used only when ``curved``.
    :param u: Rail directions (2, 2); ``modes`` the working modes (2,).
    :return: (rho (m), d1, d2 (1/m), d3 (1/m^2)), each (N, 2).
    """
    n_points = len(points)
    out0 = np.empty((n_points, 2))
    out1 = np.empty((n_points, 2))
    out2 = np.empty((n_points, 2))
    out3 = np.empty((n_points, 2))
    length_sq = length * length
    for k in range(n_points):
        tx = tangents[k, 0]
        ty = tangents[k, 1]
        if curved:
            sx = kappa[k] * -ty
            sy = kappa[k] * tx
            qx = kappa_s[k] * -ty - kappa[k] ** 2 * tx
            qy = kappa_s[k] * tx - kappa[k] ** 2 * ty
        for i in range(2):
            w = modes[i]
            ux = u[i, 0]
            uy = u[i, 1]
            rel_x = points[k, 0] - (base if i else 0.0)
            rel_y = points[k, 1]
            gx = uy
            gy = -ux
            across = rel_x * gx + rel_y * gy
            x1 = tx * gx + ty * gy
            r = math.sqrt(length_sq - across * across)
            r3 = r ** 3
            out0[k, i] = rel_x * ux + rel_y * uy - w * r
            out1[k, i] = tx * ux + ty * uy + w * across * x1 / r
            d2 = w * length_sq * x1 * x1 / r3
            d3 = 3.0 * w * length_sq * across * x1 ** 3 / r ** 5
            if curved:
                x2 = sx * gx + sy * gy
                x3 = qx * gx + qy * gy
                d2 += sx * ux + sy * uy + w * across * x2 / r
                d3 += qx * ux + qy * uy + w * (3.0 * length_sq * x1 * x2 / r3 + across * x3 / r)
            out2[k, i] = d2
            out3[k, i] = d3
    return out0, out1, out2, out3


def path_derivatives_of(geom, points, tangents, curvature=None, curvature_rate=None):
    """:func:`pkm_control.kinematics.path_derivatives` through the compiled loop.

    Same arguments and result (a :class:`~pkm_control.kinematics.PathDerivatives`);
    the core keeps the numpy reference (no planning import there),
    ``test_guard`` checks that the two agree.
    """
    p = np.ascontiguousarray(np.asarray(points, dtype=float).reshape(-1, 2))
    t = np.ascontiguousarray(np.broadcast_to(np.asarray(tangents, dtype=float), p.shape))
    curved = curvature is not None
    if curved:
        kappa = np.ascontiguousarray(curvature, dtype=float).reshape(len(p))
        kappa_s = np.ascontiguousarray(curvature_rate, dtype=float).reshape(len(p))
    else:
        kappa = kappa_s = np.zeros(len(p))
    return kin.PathDerivatives(*path_derivatives(
        p, t, kappa, kappa_s, curved, kin.rail_directions(geom), float(geom.base_length),
        float(geom.strut_length), np.asarray(geom.working_mode, dtype=float)))
