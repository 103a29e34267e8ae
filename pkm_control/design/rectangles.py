"""The largest rectangle inscribed in a design's workspace (paper section 3.2, step 4).

Plain numpy, no ROS; points in the base frame {b} (m), angles in rad.

Containment is exact, not sampled, when the joint box keeps the lambda
bounds.  The workspace W is then the set {P : IK(P) in the box, assembly
mode s}, bounded by circular arcs of radius L.  For leg i in working mode
+1 the set {rho_i <= Drho} is convex (the disk around the rail's end C'
united with the half-strip behind it) and {rho_i < 0} is a convex obstacle
(the disk around the rail origin A and the half-strip behind it); for
working mode -1 the roles of the two ends swap.  An axis-aligned rectangle
(in a frame rotated by its orientation) lies in W exactly when its x
interval lies in the intersection of the convex sets' chords at its two y
levels, misses the x projections of both obstacle disks over its y range,
and one interior point is in W (the rectangle is connected and W is
separated from the other assembly mode's image by the parallel
singularity).  That gives the widest rectangle for any (y0, y1) in closed
form (:class:`RotatedWorkspace`); a search over (y0, y1) and the
orientation does the rest.  When the box does not keep the bounds (a
custom machine), the region is W restricted to the bounds and the
rectangle comes from a raster search (:class:`RasterRegion`), verified by
dense sampling.

:func:`work_area` turns the rectangle into the controller's
:class:`~pkm_control.kinematics.WorkArea`, shrunk by a hair and verified by
inverse kinematics of dense samples.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from typing import NamedTuple

import numpy as np

from pkm_control import kinematics as kin
from pkm_control.design.bounds import (VERIFY_TOLERANCE, DesignError, box_keeps_bounds,
                                       check_bounds)
from pkm_control.design.search import golden_max
from pkm_control.design.workspace import workspace_boundary
from pkm_control.kinematics import Geometry, PointStatus, WorkArea

__all__ = ['WORK_AREA_SHRINK', 'Rectangle', 'Verification', 'RotatedWorkspace', 'RasterRegion',
           'best_rectangle', 'largest_rectangle', 'largest_square', 'verify_rectangle',
           'verified_work_area', 'work_area']

# The work area handed to the controller is shrunk about its centre by this
# relative amount so that joints on its boundary are strictly inside
# [0, Drho] (about 1e-10 L) instead of on the bound to round-off.
WORK_AREA_SHRINK = 1e-9


@dataclasses.dataclass(frozen=True)
class Rectangle:
    """A rectangle in the base frame: centre (m), angle of its first side (rad), sides (m).

    ``angle`` is normalised to (-pi/4, pi/4]; ``width`` runs along the
    first side.
    """

    center: tuple
    angle: float
    width: float
    height: float

    @property
    def area(self) -> float:
        """Surface (m^2)."""
        return self.width * self.height

    def work_area(self) -> WorkArea:
        """The rectangle as a :class:`WorkArea` (workpiece frame at a corner)."""
        return WorkArea(self.center, self.angle, self.width, self.height)

    def scaled(self, factor: float) -> 'Rectangle':
        """The rectangle of the machine scaled by ``factor`` about the base origin."""
        return Rectangle((self.center[0] * factor, self.center[1] * factor), self.angle,
                         self.width * factor, self.height * factor)

    def shrunk(self, fraction: float) -> 'Rectangle':
        """The same rectangle with both sides shortened by ``fraction``, same centre."""
        return dataclasses.replace(self, width=self.width * (1.0 - fraction),
                                   height=self.height * (1.0 - fraction))

    def resized(self, width_factor: float = 1.0, height_factor: float = 1.0) -> 'Rectangle':
        """The same rectangle with its sides multiplied by the factors, same centre."""
        return dataclasses.replace(self, width=self.width * width_factor,
                                   height=self.height * height_factor)

    def to_dict(self) -> dict:
        """Plain data for JSON output (m, rad and deg, m^2)."""
        return {'center': list(self.center), 'angle': self.angle,
                'angle_deg': math.degrees(self.angle), 'width': self.width,
                'height': self.height, 'area': self.area}


def _normalised_rectangle(center, angle, width, height) -> Rectangle:
    """Rectangle with its angle reduced to (-pi/4, pi/4] (quarter turns swap the sides)."""
    quarter = math.pi / 2.0
    turns = math.floor((angle + math.pi / 4.0) / quarter)
    angle -= turns * quarter
    if angle <= -math.pi / 4.0 + 1e-12:
        angle += quarter
        turns -= 1
    if turns % 2:
        width, height = height, width
    return Rectangle((float(center[0]), float(center[1])), float(angle), float(width),
                     float(height))


class Verification(NamedTuple):
    """Result of :func:`verify_rectangle`.

    ok: every sample reachable, joints in [0, Drho], lambda within bounds
    (with the tolerances given); the excesses are the worst values seen
    (<= 0 means inside): joint excess in units of L, lambda excess relative.
    """

    ok: bool
    samples: int
    all_reachable: bool
    joint_excess: float
    lambda_excess: float
    lambda_min_seen: float
    lambda_max_seen: float


def _rotation(angle):
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s], [s, c]])


class RotatedWorkspace:
    """W in a frame rotated by ``angle``: closed-form widest rectangles.

    See the module docstring for why this is exact.  Everything that does
    not depend on the rectangle is precomputed: each leg's half-strip
    becomes linear bounds x >= a + b y, x <= a + b y and conditions
    a + b y <= 0.
    """

    def __init__(self, geom: Geometry, angle: float):
        self.geom = geom
        self.angle = angle
        self.rotation = _rotation(angle)
        rot_t = self.rotation.T
        length = geom.strut_length
        self.length = length
        u = kin.rail_directions(geom)
        origins = np.array([[0.0, 0.0], [geom.base_length, 0.0]])
        self.disks = []      # centres of the legs' convex disks (rotated frame)
        self.lowers, self.uppers, self.conditions = [], [], []
        self.obstacles = []  # centres of the obstacle disks
        for i in range(2):
            w = geom.working_mode[i]
            start = origins[i]
            end = origins[i] + geom.joint_range * u[i]
            q = rot_t @ (end if w > 0 else start)
            z = rot_t @ (start if w > 0 else end)
            e = rot_t @ (-w * u[i])
            n = rot_t @ np.array([-u[i][1], u[i][0]])
            # Half-strip from q along e of half-width L, as c x >= r0 + r1 y:
            # (P - q).e >= 0, (P - q).n >= -L, -(P - q).n >= -L.
            rows = [(e[0], q[0] * e[0] + q[1] * e[1], -e[1]),
                    (n[0], -length + q[0] * n[0] + q[1] * n[1], -n[1]),
                    (-n[0], -length - q[0] * n[0] - q[1] * n[1], n[1])]
            lowers, uppers, conditions = [], [], []
            for c, r0, r1 in rows:
                if c > 1e-14:
                    lowers.append((r0 / c, r1 / c))
                elif c < -1e-14:
                    uppers.append((r0 / c, r1 / c))
                else:
                    conditions.append((r0, r1))
            self.disks.append(q)
            self.lowers.append(lowers)
            self.uppers.append(uppers)
            self.conditions.append(conditions)
            self.obstacles.append(z)
        # Lean inside test of probe points (rotated frame): IK in the box
        # and the assembly mode, as kinematics.inverse_kinematics decides it.
        self._u = u
        self._w = geom.working_mode
        boundary = workspace_boundary(geom, 128) @ self.rotation
        self.y_range = (float(boundary[:, 1].min()), float(boundary[:, 1].max()))
        self.x_range = (float(boundary[:, 0].min()), float(boundary[:, 0].max()))

    def _chord(self, y):
        """x-interval of the line at height y inside both legs' convex sets."""
        length_sq = self.length * self.length
        lo = np.full(y.shape, -np.inf)
        hi = np.full(y.shape, np.inf)
        for i in range(2):
            q = self.disks[i]
            dy = y - q[1]
            rem = length_sq - dy * dy
            disk_ok = rem >= 0.0
            half = np.sqrt(np.where(disk_ok, rem, 0.0))
            d_lo = np.where(disk_ok, q[0] - half, np.inf)
            d_hi = np.where(disk_ok, q[0] + half, -np.inf)
            h_lo = np.full(y.shape, -np.inf)
            h_hi = np.full(y.shape, np.inf)
            for a, b in self.lowers[i]:
                h_lo = np.maximum(h_lo, a + b * y)
            for a, b in self.uppers[i]:
                h_hi = np.minimum(h_hi, a + b * y)
            empty = h_lo > h_hi
            for r0, r1 in self.conditions[i]:
                empty |= r0 + r1 * y > 0.0
            h_lo = np.where(empty, np.inf, h_lo)
            h_hi = np.where(empty, -np.inf, h_hi)
            # The leg's set is convex, so the two pieces form one interval.
            lo = np.maximum(lo, np.minimum(d_lo, h_lo))
            hi = np.minimum(hi, np.maximum(d_hi, h_hi))
        return lo, hi

    def _shadow(self, z, y0, y1):
        """x-projection of the open obstacle disk around z over heights [y0, y1].

        A miss is (inf, inf): an empty interval lying after everything.
        """
        inside = (y0 <= z[1]) & (z[1] <= y1)
        dy = np.where(inside, 0.0, np.minimum(np.abs(y0 - z[1]), np.abs(y1 - z[1])))
        rem = self.length * self.length - dy * dy
        hit = rem > 0.0
        half = np.sqrt(np.where(hit, rem, 0.0))
        return np.where(hit, z[0] - half, np.inf), np.where(hit, z[0] + half, np.inf)

    def _inside(self, x, y):
        """Whether rotated-frame points have IK in the joint box and the assembly mode."""
        g = self.geom
        rot = self.rotation
        px = rot[0, 0] * x + rot[0, 1] * y
        py = rot[1, 0] * x + rot[1, 1] * y
        length_sq = self.length * self.length
        tol = kin.JOINT_RANGE_TOLERANCE * self.length
        ok = np.ones(x.shape, dtype=bool)
        legs = []
        for i, ox in enumerate((0.0, g.base_length)):
            ux, uy = self._u[i]
            rx = px - ox
            along = rx * ux + py * uy
            across = rx * uy - py * ux
            rem = length_sq - across * across
            ok &= rem >= 0.0
            rho = along - self._w[i] * np.sqrt(np.where(rem >= 0.0, rem, 0.0))
            ok &= (rho >= -tol) & (rho <= g.joint_range + tol)
            legs.append((rx - rho * ux, py - rho * uy))
        (ax, ay), (bx, by) = legs
        det_a = ax * by - ay * bx
        return ok & (det_a * g.assembly_mode > 0.0)

    def widest(self, y0, y1):
        """Widest rectangle [x0, x1] x [y0, y1] inside W, for arrays y0 < y1.

        :return: (width, x0, x1); width 0 where none exists.
        """
        lo0, hi0 = self._chord(y0)
        lo1, hi1 = self._chord(y1)
        lo = np.maximum(lo0, lo1)
        hi = np.minimum(hi0, hi1)
        a_l, a_r = self._shadow(self.obstacles[0], y0, y1)
        b_l, b_r = self._shadow(self.obstacles[1], y0, y1)
        swap = b_l < a_l
        o1l, o1r = np.where(swap, b_l, a_l), np.where(swap, b_r, a_r)
        o2l, o2r = np.where(swap, a_l, b_l), np.where(swap, a_r, b_r)
        merge = o2l <= o1r
        o1r = np.where(merge, np.maximum(o1r, o2r), o1r)
        o2l = np.where(merge, np.inf, o2l)
        o2r = np.where(merge, np.inf, o2r)
        lefts = np.stack([lo, np.maximum(lo, o1r), np.maximum(lo, o2r)])
        rights = np.stack([np.minimum(hi, o1l), np.minimum(hi, o2l), hi])
        widths = rights - lefts
        finite = np.isfinite(widths) & (widths > 1e-12 * self.length) & (y1 > y0)
        xm = np.where(finite, 0.5 * (np.where(finite, lefts, 0.0)
                                     + np.where(finite, rights, 0.0)), 0.0)
        ym = np.broadcast_to(0.5 * (y0 + y1), xm.shape)
        valid = finite & self._inside(xm, ym)
        widths = np.where(valid, widths, 0.0)
        k = np.argmax(widths, axis=0)
        pick = (k, *np.indices(k.shape))
        return widths[pick], lefts[pick], rights[pick]

    def _objective(self, y0, y1, square):
        width, _, _ = self.widest(y0, y1)
        height = y1 - y0
        if square:
            side = np.minimum(width, height)
            return np.where(height > 0.0, side * side, 0.0)
        return np.where(height > 0.0, width * height, 0.0)

    def best(self, square=False, levels=34, coarse_samples=32, starts=3):
        """Largest rectangle (or square) at this orientation, in rotated coordinates.

        A grid over (y0, y1) picks up to ``starts`` separated candidates;
        each is refined by a shrinking 7 x 7 pattern search.

        :return: (area, x0, x1, y0, y1).
        """
        ymin, ymax = self.y_range
        span = ymax - ymin
        n = coarse_samples
        ys = np.linspace(ymin, ymax, n)
        i0, i1 = np.triu_indices(n, 1)
        values = self._objective(ys[i0], ys[i1], square)
        order = np.argsort(values)[::-1]
        chosen = []
        for idx in order[:50]:
            if values[idx] <= 0.0 or len(chosen) >= starts:
                break
            c = (ys[i0[idx]], ys[i1[idx]])
            if all(abs(c[0] - s[0]) + abs(c[1] - s[1]) > 2.5 * span / n for s in chosen):
                chosen.append(c)
        if not chosen:
            return 0.0, 0.0, 0.0, 0.0, 0.0
        c0 = np.array([c[0] for c in chosen])[:, None]
        c1 = np.array([c[1] for c in chosen])[:, None]
        best = np.full((len(chosen), 1), -1.0)
        pattern = np.linspace(-1.0, 1.0, 7)
        g0, g1 = (a.ravel()[None, :] for a in np.meshgrid(pattern, pattern, indexing='ij'))
        half = 1.5 * span / (n - 1)
        for _ in range(levels):
            cand0 = c0 + half * g0
            cand1 = c1 + half * g1
            v = self._objective(cand0, cand1, square)
            j = np.argmax(v, axis=1)
            rows = np.arange(len(chosen))
            better = v[rows, j] >= best[:, 0]
            best[:, 0] = np.where(better, v[rows, j], best[:, 0])
            c0[:, 0] = np.where(better, cand0[rows, j], c0[:, 0])
            c1[:, 0] = np.where(better, cand1[rows, j], c1[:, 0])
            half *= 0.5
        k = int(np.argmax(best[:, 0]))
        y0, y1 = float(c0[k, 0]), float(c1[k, 0])
        width, x0, x1 = (float(a[0]) for a in self.widest(np.array([y0]), np.array([y1])))
        if square:
            side = min(width, y1 - y0)
            xm, ym = 0.5 * (x0 + x1), 0.5 * (y0 + y1)
            return side * side, xm - side / 2, xm + side / 2, ym - side / 2, ym + side / 2
        return width * (y1 - y0), x0, x1, y0, y1

    def rectangle(self, square=False, levels=34, coarse_samples=32, starts=3):
        """Largest rectangle (or square) at this orientation: (area (m^2), Rectangle).

        The arguments are those of :meth:`best`.
        """
        area, x0, x1, y0, y1 = self.best(square, levels, coarse_samples, starts)
        centre = self.rotation @ np.array([0.5 * (x0 + x1), 0.5 * (y0 + y1)])
        return area, _normalised_rectangle(centre, self.angle, x1 - x0, y1 - y0)


class RasterRegion:
    """W restricted to the lambda bounds, sampled on a grid in a rotated frame.

    Used when the joint box does not keep the bounds; the rectangle found
    is shrunk until dense sampling verifies it.
    """

    def __init__(self, geom, angle, lambda_min, lambda_max, samples=160):
        self.geom = geom
        self.angle = angle
        self.rotation = _rotation(angle)
        boundary = workspace_boundary(geom, 128) @ self.rotation
        (x_lo, y_lo), (x_hi, y_hi) = boundary.min(0), boundary.max(0)
        self.xs = np.linspace(x_lo, x_hi, samples)
        self.ys = np.linspace(y_lo, y_hi, samples)
        gx, gy = np.meshgrid(self.xs, self.ys)
        points = np.stack([gx.ravel(), gy.ravel()], 1) @ self.rotation.T
        ev = kin.evaluate(geom, points)
        with np.errstate(invalid='ignore'):
            good = ((ev.status == PointStatus.OK)
                    & (ev.lambda1 <= lambda_max * (1 + VERIFY_TOLERANCE))
                    & (ev.lambda2 >= lambda_min * (1 - VERIFY_TOLERANCE)))
        self.inside = good.reshape(samples, samples)  # [y index, x index]

    def rectangle(self, square=False):
        """Largest rectangle (or square) of inside cells: (area (m^2), Rectangle or None).

        Every row band is scanned for its longest run of inside columns; the
        result is the grid rectangle between cell centres.
        """
        inside = self.inside
        rows, cols = inside.shape
        best = (0.0, 0, 0, 0, 0)
        band = inside.copy()
        dx = self.xs[1] - self.xs[0]
        dy = self.ys[1] - self.ys[0]
        for height in range(1, rows):
            # band[i] = columns inside for all rows i .. i + height.
            band = band[:-1] & inside[height:]
            if not band.any():
                break
            counts = np.cumsum(band, axis=1)
            resets = np.maximum.accumulate(np.where(~band, counts, 0), axis=1)
            runs = counts - resets
            h = height * dy
            if square:
                runs = np.minimum(runs, int(h / dx) + 1)
            widths = (runs - 1) * dx
            area = (np.minimum(widths, h) ** 2) if square else widths * h
            idx = np.unravel_index(int(np.argmax(area)), area.shape)
            if area[idx] > best[0]:
                end = idx[1]
                start = end - runs[idx] + 1
                best = (float(area[idx]), start, end, idx[0], idx[0] + height)
        area, c0, c1, r0, r1 = best
        if area <= 0.0:
            return 0.0, None
        x0, x1, y0, y1 = self.xs[c0], self.xs[c1], self.ys[r0], self.ys[r1]
        if square:
            side = min(x1 - x0, y1 - y0)
            xm, ym = 0.5 * (x0 + x1), 0.5 * (y0 + y1)
            x0, x1, y0, y1 = xm - side / 2, xm + side / 2, ym - side / 2, ym + side / 2
        centre = self.rotation @ np.array([0.5 * (x0 + x1), 0.5 * (y0 + y1)])
        return (x1 - x0) * (y1 - y0), _normalised_rectangle(centre, self.angle, x1 - x0, y1 - y0)


# Precision of the (y0, y1) search per stage of the orientation search:
# (pattern-search levels, coarse grid samples, starts).
_STAGES = {
    'scan': (14, 24, 2), 'refine': (24, 32, 2), 'final': (40, 40, 3),
    'sweep-scan': (10, 20, 1), 'sweep-refine': (14, 24, 1), 'sweep-final': (24, 32, 2),
}


def _search_orientation(at_angle, coarse):
    """Best orientation in (-pi/4, pi/4] of a rectangle family; returns the Rectangle.

    ``at_angle(angle, stage)`` gives (area, Rectangle).  A scan over the
    quarter turn, golden-section refinement around the best scan angle and
    a final precise evaluation; 0 and 45 degrees (where mirror-symmetric
    machines often have their optimum) are always tried and preferred when
    as good to within 1e-9.
    """
    prefix = 'sweep-' if coarse else ''
    steps = 12 if coarse else 18
    step = (math.pi / 2.0) / steps
    angles = [float(a) for a in -math.pi / 4.0 + (np.arange(steps) + 1) * step]
    scan = {a: at_angle(a, prefix + 'scan')[0] for a in angles}
    # Mirror-symmetric machines have optima at +theta and -theta: break the
    # tie towards the larger angle instead of by round-off.
    top = max(scan.values())
    centre = max(a for a in angles if scan[a] >= top * (1.0 - 1e-6))
    refined = {}

    def area(angle):
        if angle not in refined:
            refined[angle] = at_angle(angle, prefix + 'refine')[0]
        return refined[angle]

    angle, _ = golden_max(area, centre - step, centre + step, 8 if coarse else 15)
    best = at_angle(angle, prefix + 'final')
    for special in (0.0, math.pi / 4.0):
        if coarse and abs(special - angle) > 2.0 * step:
            continue
        candidate = at_angle(special, prefix + 'final')
        if candidate[0] >= best[0] * (1.0 - 1e-9):
            best = candidate
    return best[1]


def best_rectangle(geom, square=False, coarse=False) -> Rectangle:
    """Largest rectangle (or square) in the joint box's image, at its best orientation.

    The exact method without the lambda check: for designs whose box keeps
    the bounds (the synthesis, the sweeps); ``coarse`` is the sweeps'
    faster search.  See :func:`largest_rectangle` for the general case.
    """
    def at_angle(angle, stage):
        return RotatedWorkspace(geom, angle).rectangle(square, *_STAGES[stage])
    return _search_orientation(at_angle, coarse)


def largest_rectangle(geom: Geometry, angle=None, square=False, lambda_min=None,
                      lambda_max=None, coarse=False) -> Rectangle:
    """Largest rectangle inscribed in the workspace.

    :param geom: The machine geometry.
    :param angle: Orientation of the rectangle's first side (rad), or None
        for the best orientation.
    :param square: Largest square instead of largest rectangle.
    :param lambda_min: If given (with lambda_max), the region is restricted
        to where the bounds hold; when the whole joint box keeps them this
        is W itself and the exact method is used, else a raster search
        whose result is shrunk until dense sampling verifies it.
    :param lambda_max: See lambda_min.
    :param coarse: Faster, slightly less tight search (angle sweeps).
    :return: The :class:`Rectangle` (touching the workspace boundary).
    :raises DesignError: when no rectangle fits.
    """
    exact = True
    if lambda_min is not None or lambda_max is not None:
        lmin = 1.0 / 3.0 if lambda_min is None else lambda_min
        lmax = 3.0 if lambda_max is None else lambda_max
        check_bounds(lmin, lmax)
        exact = box_keeps_bounds(geom, lmin, lmax)
    if exact:
        def at_angle(a, stage):
            return RotatedWorkspace(geom, a).rectangle(square, *_STAGES[stage])
    else:
        def at_angle(a, stage):
            samples = 200 if stage.endswith('final') else 96
            area, rect = RasterRegion(geom, a, lmin, lmax, samples).rectangle(square)
            return area, rect
    if angle is not None:
        area, rect = at_angle(float(angle), 'final')
    else:
        rect = _search_orientation(at_angle, coarse or not exact)
        area = rect.area if rect is not None else 0.0
    if rect is None or area <= 0.0:
        raise DesignError('no rectangle fits in the workspace')
    if not exact:
        rect = _shrink_until_verified(geom, rect, lmin, lmax)
    return rect


def largest_square(geom: Geometry, angle=None, **kwargs) -> Rectangle:
    """Largest inscribed square; see :func:`largest_rectangle`."""
    return largest_rectangle(geom, angle=angle, square=True, **kwargs)


def verify_rectangle(geom: Geometry, rect, lambda_min=1.0 / 3.0, lambda_max=3.0,
                     samples_per_side=2000, interior=41, joint_tolerance=0.0,
                     lambda_tolerance=VERIFY_TOLERANCE) -> Verification:
    """Check by inverse kinematics that a rectangle lies inside the workspace.

    Dense samples on its four sides (corners included) and an interior grid
    must have an IK solution in the assembly mode, joints in
    [-tol L, Drho + tol L] and lambda within the bounds up to a relative
    tolerance.

    :param rect: A :class:`Rectangle` or :class:`WorkArea`.
    """
    work = rect if isinstance(rect, WorkArea) else rect.work_area()
    s = np.linspace(0.0, 1.0, samples_per_side + 1)
    w, h = work.width, work.height
    sides = np.concatenate([
        np.stack([s * w, np.zeros_like(s)], 1), np.stack([np.full_like(s, w), s * h], 1),
        np.stack([(1 - s) * w, np.full_like(s, h)], 1),
        np.stack([np.zeros_like(s), (1 - s) * h], 1)])
    g = np.linspace(0.0, 1.0, interior)
    gx, gy = np.meshgrid(g * w, g * h)
    points_w = np.concatenate([sides, np.stack([gx.ravel(), gy.ravel()], 1)])
    ev = kin.evaluate(geom, work.to_base(points_w))
    length = geom.strut_length
    reachable = bool(np.isin(ev.status, (PointStatus.OK, PointStatus.OUTSIDE_JOINT_RANGE)).all()
                     and np.isfinite(ev.joints).all())
    with np.errstate(invalid='ignore'):
        joint_excess = float(np.nanmax(np.maximum(-ev.joints, ev.joints - geom.joint_range))
                             / length)
        lam_hi = float(np.nanmax(ev.lambda1))
        lam_lo = float(np.nanmin(ev.lambda2))
    if not reachable:
        wrong_mode = (ev.status == PointStatus.OTHER_ASSEMBLY_MODE).any()
        joint_excess = max(joint_excess, math.inf if wrong_mode else joint_excess)
    lambda_excess = max(lam_hi / lambda_max - 1.0, lambda_min / lam_lo - 1.0)
    ok = (reachable and joint_excess <= joint_tolerance
          and lambda_excess <= lambda_tolerance)
    return Verification(bool(ok), len(points_w), reachable, joint_excess, lambda_excess,
                        lam_lo, lam_hi)


def _shrink_until_verified(geom, rect, lambda_min, lambda_max):
    """Shrink a rectangle about its centre until dense sampling verifies it."""
    fraction = WORK_AREA_SHRINK
    for _ in range(40):
        candidate = rect.shrunk(fraction)
        if verify_rectangle(geom, candidate, lambda_min, lambda_max).ok:
            return candidate
        fraction = min(0.5, fraction * 4.0 if fraction > 1e-4 else fraction * 10.0)
    raise DesignError('could not verify an inscribed rectangle inside the workspace')


def verified_work_area(geom, rect, lambda_min, lambda_max):
    """The rectangle shrunk by a hair and verified, as a WorkArea."""
    fraction = WORK_AREA_SHRINK
    for _ in range(6):
        candidate = rect.shrunk(fraction)
        check = verify_rectangle(geom, candidate, lambda_min, lambda_max, samples_per_side=1000,
                                 interior=21)
        if check.ok:
            return candidate.work_area()
        fraction *= 10.0
    raise DesignError(
        f'the inscribed rectangle failed verification (joint excess {check.joint_excess:.3g} L, '
        f'lambda excess {check.lambda_excess:.3g})')


@functools.lru_cache(maxsize=256)
def _work_area_cached(geom, lambda_min, lambda_max):
    rect = largest_rectangle(geom, lambda_min=lambda_min, lambda_max=lambda_max)
    return verified_work_area(geom, rect, lambda_min, lambda_max)


def work_area(geometry: Geometry, lambda_min=1.0 / 3.0, lambda_max=3.0) -> WorkArea:
    """The controller's work area for a given machine.

    The largest rectangle, at its best orientation, inside the part of the
    workspace where IK lands in the joint box and lambda stays within the
    bounds; shrunk about its centre by :data:`WORK_AREA_SHRINK` and verified
    by IK of dense boundary samples (joints strictly in [0, Drho], lambda
    within the bounds to a relative 1e-9).  Cached per (geometry, bounds).

    :raises DesignError: when nothing fits or verification fails.
    """
    check_bounds(float(lambda_min), float(lambda_max))
    return _work_area_cached(geometry, float(lambda_min), float(lambda_max))
