"""Compiled kernels of the timing's verification grid (numba), plain numbers, no ROS.

One loop per grid evaluates a point in full: the path there (line, or blend
Bezier with its arc-length inversion), the joints' arc-length derivatives
rho', rho'', rho''' of the closed-form IK, the s-motion of the zone's
profile and the joint rates over their limits, reduced per piece as they
go.  They compute what the numpy functions they mirror compute, in the same
order of operations where it matters (up to round-off):
:meth:`~pkm_control.planning.blending.BlendedPath.geometry` and
``blend_geometry``, :func:`~pkm_control.kinematics.path_derivatives`,
:meth:`~pkm_control.planning.profiles.PathProfiles.time_at`, ``state`` and
``state_in``, and the first round of
:func:`~pkm_control.planning.timing.blend_grid_rates`; the numpy
versions stay the reference (and serve the refinement's few points).

Per piece the reduction keeps ``colmax`` (P, 6): the largest |v| / v_max,
|a| / a_max, |j| / j_max per joint (columns JOINT_LIMITS index * 2 +
joint); the time scalings follow from it by sqrt and cbrt, which are
monotone, so the largest scaling of a piece is that of its maxima.

``mach`` packs the machine: {w} -> {b} rotation (r00, r01, r10, r11) and
origin (x, y) (m), the legs' base x (0, L0) (m), the strut length squared
(m^2), the rail directions (u1x, u1y, u2x, u2y) and the working modes (w1,
w2): 16 numbers.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = ['GL_X', 'GL_W', 'pack_machine', 'pack_profiles', 'zone_bounds', 'reach',
           'knot_passes', 'piece_scales', 'phase_grid', 'blend_factors', 'blend_grid', 'times_at',
           'knot_states', 'chord_check']

# Division by zero and sqrt of a negative give inf and NaN, as in numpy.
_JIT = dict(cache=True, nogil=True, error_model='numpy')
_INLINE = dict(_JIT, inline='always')
PHASES = 7
ARC_CELLS = 32
# Bisection steps and Newton steps of the time at a path coordinate
# (profiles.TIME_BISECTIONS, profiles.TIME_NEWTON).
_BISECTIONS = 12
_NEWTON = 4
# Arc-length inversion Newton steps (blending.NEWTON_STEPS).
_ARC_NEWTON = 2
# Gauss-Legendre nodes and weights on [0, 1] of the arc length (as blending's).
GL_X, GL_W = np.polynomial.legendre.leggauss(4)
GL_X = 0.5 * (GL_X + 1.0)
GL_W = 0.5 * GL_W
# Relative margins of the constant-speed short cut (blend_grid): far above
# round-off, so that the grid it stands for surely lies inside one phase and
# splits no cell.
_PHASE_MARGIN = 1e-9
_SPLIT_MARGIN = 1e-9


def pack_machine(geometry, work_area, rails) -> np.ndarray:
    """The 16 numbers ``mach`` of the machine (module docstring).

    :param rails: Unit rail directions (2, 2) in {b}
        (:func:`~pkm_control.kinematics.rail_directions`).
    """
    r = np.asarray(work_area.rotation, dtype=float)
    o = np.asarray(work_area.origin, dtype=float)
    return np.array([r[0, 0], r[0, 1], r[1, 0], r[1, 1], o[0], o[1], 0.0,
                     geometry.base_length, geometry.strut_length ** 2,
                     rails[0, 0], rails[0, 1], rails[1, 0], rails[1, 1],
                     geometry.working_mode[0], geometry.working_mode[1], 0.0])


def pack_profiles(prof) -> np.ndarray:
    """The profiles ``pr`` (K, 6, PHASES + 1) that the kernels take.

    Per zone the phases' pos, vel, acc, jerks, durations (the zone's length
    after them) and edges of a :class:`~pkm_control.planning.profiles.PathProfiles`.
    """
    pr = np.zeros((len(prof.lengths), 6, PHASES + 1))
    for row, field in enumerate((prof.pos, prof.vel, prof.acc, prof.jerks, prof.durations)):
        pr[:, row, :PHASES] = field
    pr[:, 4, PHASES] = prof.lengths
    pr[:, 5] = prof.edges
    return pr


@njit(**_INLINE)
def _hodograph(cs, q, e, u):
    """P'(u) of blend q's coordinate e, monomial coefficients cs (P, 6, 2) (_poly's order)."""
    return ((((5.0 * cs[q, 5, e] * u + 4.0 * cs[q, 4, e]) * u + 3.0 * cs[q, 3, e]) * u
             + 2.0 * cs[q, 2, e]) * u + cs[q, 1, e])


@njit(**_INLINE)
def _speed(cs, q, u):
    """|P'(u)| of blend q."""
    x = _hodograph(cs, q, 0, u)
    y = _hodograph(cs, q, 1, u)
    return math.sqrt(x * x + y * y)


@njit(**_INLINE)
def _arc_length(cs, q, u0, u1, glx, glw):
    total = 0.0
    for k in range(len(glx)):
        total += _speed(cs, q, u0 + (u1 - u0) * glx[k]) * glw[k]
    return (u1 - u0) * total


@njit(**_INLINE)
def _parameter(tables, cs, q, local, glx, glw):
    """Bezier parameter of arc length ``local`` (m) on blend q (BlendedPath._parameter)."""
    cell = 0
    for k in range(1, ARC_CELLS + 1):
        if tables[q, k] <= local:
            cell += 1
    cell = min(max(cell, 0), ARC_CELLS - 1)
    low = tables[q, cell]
    high = tables[q, cell + 1]
    frac = (local - low) / (high - low)
    if math.isnan(frac):
        frac = 0.0
    u = (cell + min(max(frac, 0.0), 1.0)) / ARC_CELLS
    for _ in range(_ARC_NEWTON):
        u0 = min(max(math.floor(min(max(u, 0.0), 1.0) * ARC_CELLS), 0.0), ARC_CELLS - 1.0)
        s = tables[q, int(u0)] + _arc_length(cs, q, u0 / ARC_CELLS, u, glx, glw)
        u = min(max(u - (s - local) / _speed(cs, q, u), 0.0), 1.0)
    return u


@njit(**_INLINE)
def _blend_at(cs, q, u):
    """Point (from the corner), unit tangent, curvature, its arc-length rate on blend q at u."""
    x0, y0, x2, y2, x3, y3 = 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    for m in range(5, -1, -1):
        x0 = x0 * u + cs[q, m, 0]
        y0 = y0 * u + cs[q, m, 1]
    for m in range(5, 1, -1):
        x2 = x2 * u + m * (m - 1) * cs[q, m, 0]
        y2 = y2 * u + m * (m - 1) * cs[q, m, 1]
    for m in range(5, 2, -1):
        x3 = x3 * u + m * (m - 1) * (m - 2) * cs[q, m, 0]
        y3 = y3 * u + m * (m - 1) * (m - 2) * cs[q, m, 1]
    x1 = _hodograph(cs, q, 0, u)
    y1 = _hodograph(cs, q, 1, u)
    speed = math.sqrt(x1 * x1 + y1 * y1)
    inv = 1.0 / speed
    inv3 = inv * inv * inv
    c12 = x1 * y2 - y1 * x2
    dk_du = (x1 * y3 - y1 * x3) * inv3 - 3.0 * c12 * (x1 * x2 + y1 * y2) * (inv3 * inv * inv)
    return x0, y0, x1 * inv, y1 * inv, c12 * inv3, dk_du * inv


@njit(**_INLINE)
def _derivatives(mach, px, py, tx, ty, kappa, kappa_s, out):
    """rho', rho'', rho''' per joint at a {w} point into out (6,): (d1_1, d1_2, d2_1, ...).

    An ``out`` of 8 gets the joints rho (m) too, in out[6:8].
    """
    bx = px * mach[0] + py * mach[1] + mach[4]
    by = px * mach[2] + py * mach[3] + mach[5]
    ux = tx * mach[0] + ty * mach[1]
    uy = tx * mach[2] + ty * mach[3]
    # Second and third derivatives of the point: kappa n, kappa' n - kappa^2 t.
    nx, ny = -uy, ux
    sx, sy = kappa * nx, kappa * ny
    qx = kappa_s * nx - kappa * kappa * ux
    qy = kappa_s * ny - kappa * kappa * uy
    length_sq = mach[8]
    for i in range(2):
        rx, ry = mach[9 + 2 * i], mach[10 + 2 * i]
        w = mach[13 + i]
        rel_x = bx - mach[6 + i]
        gx, gy = ry, -rx
        across = rel_x * gx + by * gy
        x1 = ux * gx + uy * gy
        root = math.sqrt(length_sq - across * across)
        inv = 1.0 / root
        inv3 = inv * inv * inv
        x2 = sx * gx + sy * gy
        x3 = qx * gx + qy * gy
        out[i] = ux * rx + uy * ry + w * across * x1 * inv
        out[2 + i] = (w * length_sq * x1 * x1 * inv3
                      + (sx * rx + sy * ry + w * across * x2 * inv))
        out[4 + i] = (3.0 * w * length_sq * across * x1 * x1 * x1 * (inv3 * inv * inv)
                      + (qx * rx + qy * ry + w * (3.0 * length_sq * x1 * x2 * inv3
                                                  + across * x3 * inv)))
        if len(out) > 6:
            out[6 + i] = rel_x * rx + by * ry - w * root


@njit(**_INLINE)
def _pos(pr, z, p, tau):
    return (pr[z, 0, p] + pr[z, 1, p] * tau + 0.5 * pr[z, 2, p] * tau ** 2
            + pr[z, 3, p] * tau ** 3 / 6.0)


@njit(**_INLINE)
def _time_at(pr, z, s):
    """The time (s from zone z's start) at which zone z reaches s: PathProfiles.time_at."""
    s = min(max(s, 0.0), pr[z, 4, PHASES])
    phase = 0
    for p in range(1, PHASES):
        if s >= pr[z, 0, p]:
            phase += 1
    phase = min(phase, PHASES - 1)
    low = 0.0
    high = pr[z, 4, phase]
    for _ in range(_BISECTIONS):
        mid = 0.5 * (low + high)
        if _pos(pr, z, phase, mid) < s:
            low = mid
        else:
            high = mid
    tau = 0.5 * (low + high)
    for _ in range(_NEWTON):
        speed = pr[z, 1, phase] + pr[z, 2, phase] * tau + 0.5 * pr[z, 3, phase] * tau ** 2
        step = (_pos(pr, z, phase, tau) - s) / speed if speed > 0.0 else 0.0
        tau = min(max(tau - step, low), high)
    return pr[z, 5, phase] + tau


@njit(**_INLINE)
def _state(pr, z, t):
    """(s, s_dot, s_ddot, s_dddot) of zone z at time t (s): PathProfiles.state."""
    t = min(max(t, 0.0), pr[z, 5, PHASES])
    # PathProfiles.locate: the last boundary at or before the time.
    ph = 0
    for p in range(1, PHASES):
        if t >= pr[z, 5, p]:
            ph += 1
    ph = min(ph, PHASES - 1)
    tau = t - pr[z, 5, ph]
    j = pr[z, 3, ph]
    a = pr[z, 2, ph]
    v = pr[z, 1, ph]
    s = min(max(pr[z, 0, ph] + v * tau + 0.5 * a * tau ** 2 + j * tau ** 3 / 6.0, 0.0),
            pr[z, 4, PHASES])
    return s, v + a * tau + 0.5 * j * tau ** 2, a + j * tau, j


@njit(**_INLINE)
def _motion_at(pr, z, s):
    """(s_dot, s_ddot, s_dddot) where zone z reaches s: PathProfiles.time_at, then state."""
    _, sd, sdd, sddd = _state(pr, z, _time_at(pr, z, s))
    return sd, sdd, sddd


@njit(**_JIT)
def times_at(zone, s, pr):
    """PathProfiles.time_at: times (s from each zone's start) where zones ``zone`` reach ``s``."""
    out = np.empty(len(zone))
    for n in range(len(zone)):
        out[n] = _time_at(pr, zone[n], s[n])
    return out


@njit(**_INLINE)
def _rates(d, sd, sdd, sddd, limits, out, signed):
    """Joint rates (6,) into ``signed``, over their limits into ``out`` (colmax's columns).

    :return: False if one is not finite.
    """
    finite = True
    for i in range(2):
        vel = d[i] * sd
        acc = d[2 + i] * (sd * sd) + d[i] * sdd
        jerk = d[4 + i] * sd ** 3 + 3.0 * d[2 + i] * (sd * sdd) + d[i] * sddd
        signed[i], signed[2 + i], signed[4 + i] = vel, acc, jerk
        out[i] = abs(vel) / limits[0, i]
        out[2 + i] = abs(acc) / limits[1, i]
        out[4 + i] = abs(jerk) / limits[2, i]
    for c in range(6):
        if not math.isfinite(out[c]):
            finite = False
    return finite


@njit(**_INLINE)
def _largest_scale(r):
    """The largest time scaling of rates over limits r (6,): max(r_v, sqrt(r_a), cbrt(r_j))."""
    best = 0.0
    for i in range(2):
        best = max(best, r[i], math.sqrt(r[2 + i]), np.cbrt(r[4 + i]))
    return best


@njit(**_INLINE)
def _walk(offsets, u, found):
    """BlendedPath.piece_at before its clipping: the last piece starting before u.

    Walks from ``found`` (points mostly follow each other along the path).
    """
    count = len(offsets)
    while found + 1 < count and offsets[found + 1] < u:
        found += 1
    while found > 0 and not offsets[found] < u:
        found -= 1
    return found


@njit(**_INLINE)
def _path_at(piece, local, kind, starts, ends, tangents, lengths, corners, coeffs, tables,
             glx, glw):
    """BlendedPath.geometry at arc length ``local`` (m) on ``piece``.

    :return: Point (m), unit tangent, curvature (1/m) and its rate (1/m^2), {w}.
    """
    local = min(max(local, 0.0), lengths[piece])
    kappa = 0.0
    kappa_s = 0.0
    if kind[piece] == 0:
        px = starts[piece, 0] + local * tangents[piece, 0]
        py = starts[piece, 1] + local * tangents[piece, 1]
        tx, ty = tangents[piece, 0], tangents[piece, 1]
    else:
        b = _parameter(tables, coeffs, piece, local, glx, glw)
        px, py, tx, ty, kappa, kappa_s = _blend_at(coeffs, piece, b)
        px += corners[piece, 0]
        py += corners[piece, 1]
        if local <= 0.0:
            px, py = starts[piece, 0], starts[piece, 1]
    if local >= lengths[piece]:
        px, py = ends[piece, 0], ends[piece, 1]
    return px, py, tx, ty, kappa, kappa_s


@njit(**_JIT)
def phase_grid(zone, phase, count, pr, z_offsets, z_first, z_last,
               kind, offsets, starts, ends, tangents, lengths, corners, coeffs, tables, mach,
               limits, glx, glw, colmax):
    """Joint rates on the profile phases' grid (PathProfiles.grid), into ``colmax``.

    ``zone``, ``phase``, ``count``: PathProfiles.grid_counts, each phase's
    points spread here as PathProfiles.grid spreads them.

    :return: The first piece (in grid order) whose rates are not finite, or -1.
    """
    d = np.empty(6)
    r = np.empty(6)
    signed = np.empty(6)
    found = 0
    bad = -1
    for m in range(len(zone)):
        z, p, n = zone[m], phase[m], count[m]
        j = pr[z, 3, p]
        a = pr[z, 2, p]
        v = pr[z, 1, p]
        for i in range(n):
            t = pr[z, 4, p] * i / (n - 1)
            s = pr[z, 0, p] + v * t + 0.5 * a * t ** 2 + j * t ** 3 / 6.0
            s = min(max(s, 0.0), pr[z, 4, PHASES])
            sd = v + a * t + 0.5 * j * t ** 2
            sdd = a + j * t
            found = _walk(offsets, z_offsets[z] + s, found)
            piece = min(max(found, z_first[z]), z_last[z])
            px, py, tx, ty, kappa, kappa_s = _path_at(
                piece, z_offsets[z] + s - offsets[piece], kind, starts, ends, tangents,
                lengths, corners, coeffs, tables, glx, glw)
            _derivatives(mach, px, py, tx, ty, kappa, kappa_s, d)
            if not _rates(d, sd, sdd, j, limits, r, signed) and bad < 0:
                bad = piece
            for c in range(6):
                colmax[piece, c] = max(colmax[piece, c], r[c])
    return bad


@njit(**_INLINE)
def _blend_point(k, piece, starts, ends, corners, coeffs):
    """Point, unit tangent, curvature and its rate of blend grid point u = k / ARC_CELLS."""
    px, py, tx, ty, kappa, kappa_s = _blend_at(coeffs, piece, k / ARC_CELLS)
    px += corners[piece, 0]
    py += corners[piece, 1]
    if k == 0:
        px, py = starts[piece, 0], starts[piece, 1]
    elif k == ARC_CELLS:
        px, py = ends[piece, 0], ends[piece, 1]
    return px, py, tx, ty, kappa, kappa_s


@njit(**_JIT)
def blend_factors(blends, starts, ends, corners, coeffs, tables, lengths, mach, limits,
                  grid_change, factors, speeds):
    """Per blend, what its grid needs at a constant tool speed (blend_grid's short cut).

    ``factors`` (B, 6): the largest |rho'|, |rho''|, |rho'''| per joint on
    the blend's grid points u = k / ARC_CELLS; ``speeds`` (B,): the speed
    (m/s) below which, at constant speed, no cell between them changes a
    joint rate by more than ``grid_change`` of its limit (inf if none can;
    NaN where the derivatives are not finite).

    The arithmetic of _blend_point and _derivatives, written out over all
    grid points of a blend with its coefficients in locals: loops without
    branches or stores that later points read, which vectorise.
    """
    points = ARC_CELLS + 1
    px = np.empty(points)
    py = np.empty(points)
    tx = np.empty(points)
    ty = np.empty(points)
    ka = np.empty(points)
    ks = np.empty(points)
    d = np.empty((6, points))
    change = np.empty(6)
    m0, m1, m2, m3, m4, m5 = mach[0], mach[1], mach[2], mach[3], mach[4], mach[5]
    length_sq = mach[8]
    for b in range(len(blends)):
        piece = blends[b]
        c0x, c1x, c2x, c3x, c4x, c5x = (coeffs[piece, 0, 0], coeffs[piece, 1, 0],
                                        coeffs[piece, 2, 0], coeffs[piece, 3, 0],
                                        coeffs[piece, 4, 0], coeffs[piece, 5, 0])
        c0y, c1y, c2y, c3y, c4y, c5y = (coeffs[piece, 0, 1], coeffs[piece, 1, 1],
                                        coeffs[piece, 2, 1], coeffs[piece, 3, 1],
                                        coeffs[piece, 4, 1], coeffs[piece, 5, 1])
        vx, vy = corners[piece, 0], corners[piece, 1]
        for k in range(points):
            u = k / ARC_CELLS
            # _blend_at: Horner from the top coefficient (0 * u + c = c exactly).
            x0 = ((((c5x * u + c4x) * u + c3x) * u + c2x) * u + c1x) * u + c0x
            y0 = ((((c5y * u + c4y) * u + c3y) * u + c2y) * u + c1y) * u + c0y
            x2 = ((20.0 * c5x * u + 12.0 * c4x) * u + 6.0 * c3x) * u + 2.0 * c2x
            y2 = ((20.0 * c5y * u + 12.0 * c4y) * u + 6.0 * c3y) * u + 2.0 * c2y
            x3 = (60.0 * c5x * u + 24.0 * c4x) * u + 6.0 * c3x
            y3 = (60.0 * c5y * u + 24.0 * c4y) * u + 6.0 * c3y
            x1 = (((5.0 * c5x * u + 4.0 * c4x) * u + 3.0 * c3x) * u + 2.0 * c2x) * u + c1x
            y1 = (((5.0 * c5y * u + 4.0 * c4y) * u + 3.0 * c3y) * u + 2.0 * c2y) * u + c1y
            speed = math.sqrt(x1 * x1 + y1 * y1)
            inv = 1.0 / speed
            inv3 = inv * inv * inv
            c12 = x1 * y2 - y1 * x2
            dk_du = ((x1 * y3 - y1 * x3) * inv3
                     - 3.0 * c12 * (x1 * x2 + y1 * y2) * (inv3 * inv * inv))
            px[k] = x0 + vx
            py[k] = y0 + vy
            tx[k] = x1 * inv
            ty[k] = y1 * inv
            ka[k] = c12 * inv3
            ks[k] = dk_du * inv
        px[0], py[0] = starts[piece, 0], starts[piece, 1]
        px[ARC_CELLS], py[ARC_CELLS] = ends[piece, 0], ends[piece, 1]
        for i in range(2):
            rx, ry = mach[9 + 2 * i], mach[10 + 2 * i]
            w = mach[13 + i]
            base = mach[6 + i]
            gx, gy = ry, -rx
            for k in range(points):
                # _derivatives, leg i.
                bx = px[k] * m0 + py[k] * m1 + m4
                by = px[k] * m2 + py[k] * m3 + m5
                ux = tx[k] * m0 + ty[k] * m1
                uy = tx[k] * m2 + ty[k] * m3
                kappa = ka[k]
                kappa_s = ks[k]
                nx, ny = -uy, ux
                sx, sy = kappa * nx, kappa * ny
                qx = kappa_s * nx - kappa * kappa * ux
                qy = kappa_s * ny - kappa * kappa * uy
                rel_x = bx - base
                across = rel_x * gx + by * gy
                x1 = ux * gx + uy * gy
                root = math.sqrt(length_sq - across * across)
                inv = 1.0 / root
                inv3 = inv * inv * inv
                x2 = sx * gx + sy * gy
                x3 = qx * gx + qy * gy
                d[i, k] = ux * rx + uy * ry + w * across * x1 * inv
                d[2 + i, k] = (w * length_sq * x1 * x1 * inv3
                               + (sx * rx + sy * ry + w * across * x2 * inv))
                d[4 + i, k] = (3.0 * w * length_sq * across * x1 * x1 * x1 * (inv3 * inv * inv)
                               + (qx * rx + qy * ry + w * (3.0 * length_sq * x1 * x2 * inv3
                                                           + across * x3 * inv)))
        finite = True
        for c in range(6):
            top = 0.0
            step = 0.0
            for k in range(points):
                top = max(top, abs(d[c, k]))
                finite = finite and math.isfinite(d[c, k])
                if k > 0:
                    step = max(step, abs(d[c, k] - d[c, k - 1]))
            factors[b, c] = top
            change[c] = step
        # At constant speed v a cell changes the rates by |d rho'| v,
        # |d rho''| v^2, |d rho'''| v^3 (_cell_change): the least v at which
        # one of them reaches grid_change of its limit.
        lowest = np.inf
        for i in range(2):
            lowest = min(lowest, grid_change * limits[0, i] / change[i],
                         math.sqrt(grid_change * limits[1, i] / change[2 + i]),
                         np.cbrt(grid_change * limits[2, i] / change[4 + i]))
        speeds[b] = lowest if finite else np.nan


@njit(**_INLINE)
def _phase_of(pr, z, s):
    phase = 0
    for p in range(1, PHASES):
        if s >= pr[z, 0, p]:
            phase += 1
    return min(phase, PHASES - 1)


@njit(**_INLINE)
def _cruise_speed(pr, z, s0, s1):
    """The constant speed of zone z over [s0, s1] if one phase holds it well inside, else 0."""
    p = _phase_of(pr, z, s0)
    if _phase_of(pr, z, s1) != p or pr[z, 3, p] != 0.0 or pr[z, 2, p] != 0.0:
        return 0.0
    margin = _PHASE_MARGIN * pr[z, 4, PHASES]
    if not s0 - pr[z, 0, p] > margin:
        return 0.0
    end = pr[z, 0, p + 1] if p + 1 < PHASES else pr[z, 4, PHASES]
    if not end - s1 > margin:
        return 0.0
    return pr[z, 1, p]


@njit(**_JIT)
def blend_grid(blends, zone_of, z_offsets, pr,
               offsets, starts, ends, corners, coeffs, tables, lengths, mach, limits,
               grid_change, factors, speeds, on_phases, colmax, split):
    """The blends' grid points u = k / ARC_CELLS and its first refinement round.

    Into ``colmax``; a blend that one constant-speed phase holds well inside,
    at a speed below ``speeds`` (:func:`blend_factors`), gets ``factors``
    times the speed's powers (its rates there exactly, up to round-off) and
    no split; every other blend is evaluated point by point, and each of
    its cells that :func:`~pkm_control.planning.timing.blend_grid_rates`
    would split in its first round is written to a row of ``split`` (piece,
    cell k, largest change over GRID_CHANGE, then per end u = k /
    ARC_CELLS and (k + 1) / ARC_CELLS: the joints' path derivatives (6, as
    in _derivatives), |s_dot|, |s_ddot|, |s_dddot| (3), the joint rates (6,
    colmax's columns, signed)), ``on_phases`` (P,) being the largest
    time scaling on the phase grid per piece.

    :return: (first blend piece with rates not finite or -1, cells in split);
        the cell count exceeds ``len(split)`` when split was too short.
    """
    d = np.empty((ARC_CELLS + 1, 6))
    motion = np.empty((ARC_CELLS + 1, 3))
    r = np.empty((ARC_CELLS + 1, 6))
    signed = np.empty((ARC_CELLS + 1, 6))
    own = np.empty(6)
    change = np.empty(6)
    reach = np.empty(6)
    bad = -1
    cells = 0
    for b in range(len(blends)):
        piece = blends[b]
        z = zone_of[piece]
        base = offsets[piece] - z_offsets[z]
        v = _cruise_speed(pr, z, base, base + lengths[piece])
        if v > 0.0 and v < speeds[b] * (1.0 - _SPLIT_MARGIN):
            for i in range(2):
                colmax[piece, i] = max(colmax[piece, i], factors[b, i] * v / limits[0, i])
                colmax[piece, 2 + i] = max(colmax[piece, 2 + i],
                                           factors[b, 2 + i] * (v * v) / limits[1, i])
                colmax[piece, 4 + i] = max(colmax[piece, 4 + i],
                                           factors[b, 4 + i] * v ** 3 / limits[2, i])
            continue
        for c in range(6):
            own[c] = 0.0
        for k in range(ARC_CELLS + 1):
            px, py, tx, ty, kappa, kappa_s = _blend_point(k, piece, starts, ends, corners,
                                                          coeffs)
            _derivatives(mach, px, py, tx, ty, kappa, kappa_s, d[k])
            local = lengths[piece] if k == ARC_CELLS else tables[piece, k]
            sd, sdd, sddd = _motion_at(pr, z, base + local)
            if not _rates(d[k], sd, sdd, sddd, limits, r[k], signed[k]) and bad < 0:
                bad = piece
            motion[k, 0], motion[k, 1], motion[k, 2] = abs(sd), abs(sdd), abs(sddd)
            for c in range(6):
                own[c] = max(own[c], r[k, c])
                colmax[piece, c] = max(colmax[piece, c], r[k, c])
        ratio = max(on_phases[piece], _largest_scale(own))
        for k in range(ARC_CELLS):
            sv = max(motion[k, 0], motion[k + 1, 0])
            sa = max(motion[k, 1], motion[k + 1, 1])
            sj = max(motion[k, 2], motion[k + 1, 2])
            largest = 0.0
            for i in range(2):
                d0 = abs(d[k + 1, i] - d[k, i])
                d1 = abs(d[k + 1, 2 + i] - d[k, 2 + i])
                d2 = abs(d[k + 1, 4 + i] - d[k, 4 + i])
                change[i] = d0 * sv / limits[0, i]
                change[2 + i] = (d1 * sv * sv + d0 * sa) / limits[1, i]
                change[4 + i] = (d2 * sv ** 3 + 3.0 * d1 * sv * sa + d0 * sj) / limits[2, i]
            for c in range(6):
                largest = max(largest, change[c])
            if not largest > grid_change:
                continue
            for c in range(6):
                reach[c] = max(r[k, c], r[k + 1, c]) + change[c]
            if _largest_scale(reach) > ratio:
                if cells < len(split):
                    row = split[cells]
                    row[0], row[1], row[2] = piece, k, largest
                    for e in range(2):
                        at = 3 + 15 * e
                        for c in range(6):
                            row[at + c] = d[k + e, c]
                            row[at + 9 + c] = signed[k + e, c]
                        for c in range(3):
                            row[at + 6 + c] = motion[k + e, c]
                cells += 1
    return bad, cells


@njit(**_JIT)
def zone_bounds(stop, caps, lengths, tiny, tolerance, first, last):
    """profiles._zone_bounds' loop: zones into ``first``, ``last``; returns their count."""
    count = len(caps)
    zones = 0
    p = 0
    while p < count:
        start = p
        low = high = caps[p]
        while not stop[p] and p + 1 < count:
            cap = caps[p + 1]
            new_low, new_high = min(low, cap), max(high, cap)
            # A tiny piece joins unless it would lower the zone's cap.
            if new_high <= new_low * (1.0 + tolerance) or (lengths[p + 1] < tiny and cap >= low):
                p += 1
                low, high = new_low, new_high
            else:
                break
        first[zones] = start
        last[zones] = p
        zones += 1
        p += 1
    return zones


@njit(**_INLINE)
def reach(v, length, a, j):
    """profiles.reach (see there): the largest speed whose change from ``v`` fits ``length``."""
    if not length > 0.0:
        return v
    # Below a^2 / j: (2 v + dv) sqrt(dv / j) = length, i.e. j x^3 + 2 v x = length
    # with x = sqrt(dv / j); Newton from an upper bound of the root (convex).
    x = (length / j) ** (1.0 / 3.0)
    if v > 0.0:
        x = min(x, length / (2.0 * v))
    for _ in range(60):
        step = (j * x ** 3 + 2.0 * v * x - length) / (3.0 * j * x * x + 2.0 * v)
        x -= step
        if step <= 1e-15 * x:
            break
    dv = j * x * x
    if dv > a * a / j:
        # (v + dv / 2)(dv / a + a / j) = length: dv^2 / (2a) + B dv + C = 0.
        b = v / a + a / (2.0 * j)
        c = v * a / j - length
        dv = a * (-b + math.sqrt(b * b - 2.0 * c / a))
    return v + dv


@njit(**_JIT)
def knot_passes(knots, start_stop, end_stop, room, acc, jerk):
    """profiles.plan_zones' forward and backward passes over the knot speeds, in place.

    ``knots`` (Z + 1,) the caps at the knots (0 at stops); per zone whether
    it starts or ends at a stop, the length it may use (m) and its path
    acceleration (m/s^2) and jerk (m/s^3) limits.
    """
    count = len(room)
    for z in range(count):
        if not end_stop[z]:  # a knot at a stop stays at 0
            knots[z + 1] = min(knots[z + 1], reach(knots[z], room[z], acc[z], jerk[z]))
    for z in range(count - 1, -1, -1):
        if not start_stop[z]:
            knots[z] = min(knots[z], reach(knots[z + 1], room[z], acc[z], jerk[z]))


@njit(**_JIT)
def piece_scales(colmax, scales, limits):
    """Per piece the largest time scaling of its rate maxima ``colmax`` and its column.

    Into ``scales`` (P,) and ``limits`` (P,): max(r_v, sqrt(r_a), cbrt(r_j))
    over both joints, the first column that reaches it (JOINT_LIMITS index *
    2 + joint).
    """
    for p in range(len(colmax)):
        best = colmax[p, 0]
        which = 0
        for c in range(1, 6):
            x = colmax[p, c]
            power = 1 if c < 2 else (2 if c < 4 else 3)
            # The root only where it may win (it is the costly part).
            if not x > best ** power * (1.0 - 1e-12):
                continue
            x = x if power == 1 else (math.sqrt(x) if power == 2 else np.cbrt(x))
            if x > best:
                best = x
                which = c
        scales[p] = best
        limits[p] = which


@njit(**_JIT)
def knot_states(zone, times, pr, z_offsets, z_first, z_last, kind, offsets, starts, ends,
                tangents, lengths, corners, coeffs, tables, mach, glx, glw, points, joints,
                vel, acc, jerk, speeds, pieces):
    """The timed motion at ``times`` (s from the start of zone ``zone``): timing.joint_rates.

    Into ``points`` ({w}, m), ``joints`` (m), ``vel``, ``acc``, ``jerk``
    (m/s^k), each (N, 2), ``speeds`` s_dot (m/s) and ``pieces`` (N,).
    """
    d = np.empty(8)
    found = 0
    for n in range(len(zone)):
        z = zone[n]
        s, sd, sdd, sddd = _state(pr, z, times[n])
        found = _walk(offsets, z_offsets[z] + s, found)
        piece = min(max(found, z_first[z]), z_last[z])
        px, py, tx, ty, kappa, kappa_s = _path_at(
            piece, z_offsets[z] + s - offsets[piece], kind, starts, ends, tangents, lengths,
            corners, coeffs, tables, glx, glw)
        _derivatives(mach, px, py, tx, ty, kappa, kappa_s, d)
        for i in range(2):
            joints[n, i] = d[6 + i]
            vel[n, i] = d[i] * sd
            acc[n, i] = d[2 + i] * (sd * sd) + d[i] * sdd
            jerk[n, i] = d[4 + i] * sd ** 3 + 3.0 * d[2 + i] * (sd * sdd) + d[i] * sddd
        points[n, 0] = px
        points[n, 1] = py
        speeds[n] = sd
        pieces[n] = piece


@njit(**_INLINE)
def _hull(c, order, dt, bernstein, d):
    """Least and largest Bernstein coefficient of time derivative ``order`` of a quintic.

    ``c`` (6,) its power-basis coefficients in the fraction f, ``dt`` its
    duration (s), ``d`` (6,) room to work in: the derivative is a convex
    combination of them (NaN, NaN if one is not finite).
    """
    for k in range(6):
        d[k] = c[k]
    scale = 1.0
    for o in range(1, order + 1):
        for k in range(6 - o):
            d[k] = (k + 1) * d[k + 1]
        scale *= dt
    low = math.inf
    high = -math.inf
    nan = False
    for i in range(6 - order):
        b = 0.0
        for k in range(i + 1):
            b += bernstein[order, i, k] * (d[k] / scale)
        if math.isnan(b):
            nan = True
        low = min(low, b)
        high = max(high, b)
    if nan:
        return math.nan, math.nan
    return low, high


@njit(**_JIT)
def chord_check(times, joints, vel, acc, t_offsets, fractions, pr, z_offsets, z_first,
                z_last, kind, offsets, starts, ends, tangents, lengths, corners, coeffs, tables,
                mach, legs, bernstein, span, range_tol, rate_limits, glx, glw, area, error,
                outside, fast, beyond):
    """Per interval between knots k and k + 1, the checks of SetpointPlacer._chord_errors.

    The quintic Hermite segment of (``joints``, ``vel``, ``acc``) (N, 2)
    at ``times`` (N,) (s, absolute; zone z runs from t_offsets[z]), at
    ``fractions`` of the interval, through the direct kinematics
    (``legs``: rail directions u1x, u1y, u2x, u2y, base length (m), strut
    length (m), assembly mode), against the planned tool point there
    (:meth:`SetpointPlacer._zone_times` of a knot that is not a stop, then
    PathProfiles.state and zone_geometry): the largest distance (m) into
    ``error`` (inf where not finite).  ``outside``: the Bernstein hull of a
    joint's quintic does not clear [-range_tol, span + range_tol] (m);
    ``fast``: that of its velocity, acceleration or jerk does not clear
    ``rate_limits`` (3, 2) (m/s^k, their round-off allowance included).
    ``beyond``: the largest distance (m) by which the interpolated tool point
    at the ``fractions`` lies outside the work area [0, area[0]] x [0,
    area[1]] of {w} (``mach``'s frame; negative: inside by that much; inf
    where not finite).  Into ``error``, ``outside``, ``fast``, ``beyond`` (N - 1,).
    """
    zones = len(t_offsets) - 1
    c = np.empty((2, 6))
    work = np.empty(6)
    strut = legs[5]
    zone = 0
    found = 0
    for m in range(len(times) - 1):
        dt = times[m + 1] - times[m]
        h2 = dt * dt
        # interpolation.quintic_coefficients.
        for i in range(2):
            p0 = joints[m, i]
            m0 = dt * vel[m, i]
            m1 = dt * vel[m + 1, i]
            b0 = h2 * acc[m, i]
            b1 = h2 * acc[m + 1, i]
            dq = joints[m + 1, i] - p0
            c[i, 0] = p0
            c[i, 1] = m0
            c[i, 2] = 0.5 * b0
            c[i, 3] = 10.0 * dq - 6.0 * m0 - 4.0 * m1 - 1.5 * b0 + 0.5 * b1
            c[i, 4] = -15.0 * dq + 8.0 * m0 + 7.0 * m1 + 1.5 * b0 - b1
            c[i, 5] = 6.0 * dq - 3.0 * m0 - 3.0 * m1 - 0.5 * b0 + 0.5 * b1
        worst = -math.inf
        far = -math.inf
        for f in fractions:
            q0 = c[0, 0] + f * (c[0, 1] + f * (c[0, 2] + f * (c[0, 3] + f * (
                c[0, 4] + f * c[0, 5]))))
            q1 = c[1, 0] + f * (c[1, 1] + f * (c[1, 2] + f * (c[1, 3] + f * (
                c[1, 4] + f * c[1, 5]))))
            t = times[m] + f * dt
            while zone + 1 < zones and t_offsets[zone + 1] <= t:
                zone += 1
            while zone > 0 and not t_offsets[zone] <= t:
                zone -= 1
            local = min(max(t - t_offsets[zone], 0.0), t_offsets[zone + 1] - t_offsets[zone])
            s = _state(pr, zone, local)[0]
            found = _walk(offsets, z_offsets[zone] + s, found)
            piece = min(max(found, z_first[zone]), z_last[zone])
            px, py, _, _, _, _ = _path_at(piece, z_offsets[zone] + s - offsets[piece], kind,
                                          starts, ends, tangents, lengths, corners, coeffs,
                                          tables, glx, glw)
            bx = px * mach[0] + py * mach[1] + mach[4]
            by = px * mach[2] + py * mach[3] + mach[5]
            # kinematics.direct_kinematics' closure, without its status.
            cx = q0 * legs[0]
            cy = q0 * legs[1]
            dx = legs[4] + q1 * legs[2]
            dy = q1 * legs[3]
            ex = dx - cx
            ey = dy - cy
            dist = math.hypot(ex, ey)
            half_sq = strut * strut - 0.25 * dist * dist
            err = math.inf
            past = math.inf
            if half_sq >= 0.0 and dist > 0.0:
                scale = legs[6] * math.sqrt(half_sq) / dist
                tx = 0.5 * (cx + dx) - scale * ey
                ty = 0.5 * (cy + dy) + scale * ex
                gx = bx - tx
                gy = by - ty
                err = math.sqrt(gx * gx + gy * gy)
                if not math.isfinite(err):
                    err = math.inf
                # The interpolated tool point in {w}: R^T (t - o).
                ux = tx - mach[4]
                uy = ty - mach[5]
                wx = mach[0] * ux + mach[2] * uy
                wy = mach[1] * ux + mach[3] * uy
                past = max(-wx, wx - area[0], -wy, wy - area[1])
                if not math.isfinite(past):
                    past = math.inf
            worst = max(worst, err)
            far = max(far, past)
        error[m] = worst
        beyond[m] = far
        out = False
        over = False
        for i in range(2):
            low, high = _hull(c[i], 0, dt, bernstein, work)
            if not (low >= -range_tol and high <= span + range_tol):
                out = True
            for order in range(1, 4):
                low, high = _hull(c[i], order, dt, bernstein, work)
                limit = rate_limits[order - 1, i]
                if not (-low <= limit and high <= limit):
                    over = True
        outside[m] = out
        fast[m] = over
