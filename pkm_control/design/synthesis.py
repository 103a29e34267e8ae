"""Dimension synthesis and workspace analysis of the 2-PRR family (paper section 3.2).

Plain numpy, no ROS.  Lengths are in metres (any consistent unit works);
points are in the base frame {b} of :mod:`pkm_control.kinematics`
(A = (0, 0), B = (L0, 0)), angles in radians.

The procedure, for rail angles (alpha1, alpha2), modes and velocity
amplification bounds lambda_min < lambda < lambda_max, at strut length L:

1. ``L0``: the base length that puts a lambda bound exactly at rho = (0, 0)
   (C on A, D on B); :func:`base_length_candidates` finds every such root.
2. ``Drho``: the largest joint range for which the whole joint box
   [0, Drho]^2 keeps both bounds (:func:`feasible_joint_range`); the box
   grows monotonically, so the first violation appears on its outer edges.
3. The Cartesian workspace W = DK(joint box) (:func:`workspace_boundary`),
   singularity-free when the bounds hold (:func:`singularity_margins`).
4. The largest rectangle inscribed in W, at a given orientation or at the
   best one, or the largest square (:func:`largest_rectangle`).
5. The envelope: bounding box of A, B, the rails out to C' and D', and W
   (:func:`envelope`).
6. Scaling every length so that the rectangle has a target area
   (:func:`design_for_area`, paper Table 2 scales to 1 m^2).

Rectangle containment is exact, not sampled, when the joint box keeps the
bounds: W is then the set {P : IK(P) in the box, assembly mode s}, bounded
by circular arcs of radius L.  For leg i in working mode +1 the set
{rho_i <= Drho} is convex (the disk around the rail's end C' united with the
half-strip behind it) and {rho_i < 0} is a convex obstacle (the disk around
the rail origin A and the half-strip behind it); for working mode -1 the
roles of the two ends swap.  An axis-aligned rectangle (in a frame rotated
by its orientation) lies in W exactly when its x interval lies in the
intersection of the convex sets' chords at its two y levels, misses the x
projections of both obstacle disks over its y range, and one interior point
is in W (the rectangle is connected and W is separated from the other
assembly mode's image by the parallel singularity).  That gives the widest
rectangle for any (y0, y1) in closed form; a search over (y0, y1) and the
orientation does the rest.  When the box does not keep the bounds
(a custom machine), the region is W restricted to the bounds and the
rectangle comes from a raster search, verified by dense sampling.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from typing import NamedTuple

import numpy as np

from pkm_control import kinematics as kin
from pkm_control.kinematics import Geometry, GeometryError, PointStatus, WorkArea

__all__ = [
    'DesignError', 'Binding', 'Rectangle', 'Envelope', 'Synthesis', 'DesignResult',
    'Verification', 'SweepPoint',
    'amplification_at_joints', 'bound_violation', 'base_length_candidates',
    'feasible_joint_range', 'synthesize', 'workspace_boundary', 'singularity_margins',
    'box_keeps_bounds', 'isotropic_point', 'largest_rectangle', 'largest_square', 'envelope',
    'verify_rectangle', 'work_area', 'design_for_area', 'sweep_symmetric', 'sweep_grid',
    'refine_sweep_point',
]

# Relative tolerance on lambda within which the synthesis counts a bound as
# kept: L0 and Drho are root-found to ~1e-15, and on biglide2 lambda1 equals
# lambda_max along the whole diagonal rho1 = rho2 by construction.
DESIGN_TOLERANCE = 1e-12
# Tolerance of the inside checks (relative, of lambda and of L for joints).
VERIFY_TOLERANCE = 1e-9
# The work area handed to the controller is shrunk about its centre by this
# relative amount so that joints on its boundary are strictly inside
# [0, Drho] (about 1e-10 L) instead of on the bound to round-off.
WORK_AREA_SHRINK = 1e-9
# Search range of the joint range, in strut lengths.
MAX_JOINT_RANGE = 4.0


class DesignError(ValueError):
    """The synthesis has no solution for these inputs; the message says why."""


@dataclasses.dataclass(frozen=True)
class Binding:
    """Where a design dimension meets its velocity amplification bound.

    :param quantity: 'L0' or 'Drho'.
    :param bound: 'lambda_max' or 'lambda_min'.
    :param bound_value: The bound's value (dimensionless).
    :param joints: rho = (rho1, rho2) (m) of the binding configuration.
    :param where: Label, e.g. 'rho = (Drho, Drho)' or 'rho1 = rho2'.
    """

    quantity: str
    bound: str
    bound_value: float
    joints: tuple
    where: str

    def scaled(self, factor: float) -> 'Binding':
        return dataclasses.replace(self, joints=tuple(j * factor for j in self.joints))

    def describe(self) -> str:
        symbol = 'lambda1' if self.bound == 'lambda_max' else 'lambda2'
        return f'{self.quantity}: {symbol} = {self.bound_value:.6g} at {self.where}'

    def to_dict(self) -> dict:
        return {'quantity': self.quantity, 'bound': self.bound,
                'bound_value': self.bound_value, 'joints': list(self.joints),
                'where': self.where}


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
        return dataclasses.replace(self, width=self.width * width_factor,
                                   height=self.height * height_factor)

    def to_dict(self) -> dict:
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


@dataclasses.dataclass(frozen=True)
class Envelope:
    """Bounding box (base frame, m) of everything the mechanism sweeps."""

    x_min: float
    x_max: float
    y_min: float
    y_max: float

    @property
    def width(self) -> float:
        return self.x_max - self.x_min

    @property
    def height(self) -> float:
        return self.y_max - self.y_min

    @property
    def area(self) -> float:
        """Envelope surface (m^2)."""
        return self.width * self.height

    def scaled(self, factor: float) -> 'Envelope':
        return Envelope(self.x_min * factor, self.x_max * factor,
                        self.y_min * factor, self.y_max * factor)

    def to_dict(self) -> dict:
        return {'x_min': self.x_min, 'x_max': self.x_max, 'y_min': self.y_min,
                'y_max': self.y_max, 'width': self.width, 'height': self.height,
                'area': self.area}


@dataclasses.dataclass(frozen=True)
class Synthesis:
    """Steps 1-2 of the procedure: dimensions at a given strut length.

    :param geometry: L0, L, Drho and the modes.
    :param l0_binding: Where L0 meets its bound.
    :param drho_binding: Where the box [0, Drho]^2 first meets a bound.
    :param lambda_min: Lower bound used.
    :param lambda_max: Upper bound used.
    """

    geometry: Geometry
    l0_binding: Binding
    drho_binding: Binding
    lambda_min: float
    lambda_max: float


@dataclasses.dataclass(frozen=True)
class DesignResult:
    """A machine dimensioned for a target work area.

    :param geometry: Dimensions (m), scaled so that the work area has ``target_area``.
    :param work_area: The inscribed rectangle as the controller's work area,
        shrunk by :data:`WORK_AREA_SHRINK` and verified inside.
    :param rectangle: The inscribed rectangle before that shrink (m).
    :param envelope: Bounding box of the mechanism (m).
    :param l0_binding: Where L0 meets its bound (joints in m).
    :param drho_binding: Where Drho meets its bound (joints in m).
    :param unit_geometry: The same machine at L = 1 (Table 1).
    :param unit_area: S / L^2 (Table 1's last row).
    :param unit_envelope: Envelope surface / L^2.
    :param target_area: The prescribed work area (m^2).
    :param shape: 'rectangle' or 'square'.
    :param lambda_min: Lower velocity amplification bound kept everywhere.
    :param lambda_max: Upper velocity amplification bound kept everywhere.
    :param parallel_distance_min: Smallest |det A| / L^2 over the joint box.
    :param serial_distance_min: Smallest min |B_ii| / L over the joint box.
    """

    geometry: Geometry
    work_area: WorkArea
    rectangle: Rectangle
    envelope: Envelope
    l0_binding: Binding
    drho_binding: Binding
    unit_geometry: Geometry
    unit_area: float
    unit_envelope: float
    target_area: float
    shape: str
    lambda_min: float
    lambda_max: float
    parallel_distance_min: float
    serial_distance_min: float

    @property
    def scale(self) -> float:
        """Strut length L (m): the factor from the L = 1 machine to this one."""
        return self.geometry.strut_length

    def to_dict(self) -> dict:
        g, u = self.geometry, self.unit_geometry
        return {
            'alpha1': g.alpha1, 'alpha2': g.alpha2,
            'alpha1_deg': math.degrees(g.alpha1), 'alpha2_deg': math.degrees(g.alpha2),
            'working_mode': list(g.working_mode), 'assembly_mode': g.assembly_mode,
            'lambda_min': self.lambda_min, 'lambda_max': self.lambda_max,
            'shape': self.shape, 'target_area': self.target_area,
            'table1': {'L0_per_L': u.base_length, 'Drho_per_L': u.joint_range,
                       'S_per_L2': self.unit_area, 'envelope_per_L2': self.unit_envelope},
            'L0': g.base_length, 'L': g.strut_length, 'Drho': g.joint_range,
            'envelope_area': self.envelope.area,
            'envelope': self.envelope.to_dict(),
            'rectangle': self.rectangle.to_dict(),
            'work_area': {'center': list(self.work_area.center), 'angle': self.work_area.angle,
                          'width': self.work_area.width, 'height': self.work_area.height,
                          'area': self.work_area.area,
                          'origin': list(self.work_area.origin)},
            'l0_binding': self.l0_binding.to_dict(),
            'drho_binding': self.drho_binding.to_dict(),
            'parallel_distance_min': self.parallel_distance_min,
            'serial_distance_min': self.serial_distance_min,
        }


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


class SweepPoint(NamedTuple):
    """One design of an angle sweep (lengths for the target area, m)."""

    alpha1: float
    alpha2: float
    assembly_mode: int
    base_length: float
    strut_length: float
    joint_range: float
    envelope_area: float
    unit_area: float
    rectangle_angle: float
    aspect: float


# --------------------------------------------------------------------------
# Velocity amplification over joint configurations

def amplification_at_joints(geom: Geometry, joints):
    """Velocity amplification factors at joint configurations (via DK).

    :param geom: The machine geometry (its joint_range is not used).
    :param joints: rho (m), shape (N, 2).
    :return: (lambda1, lambda2, valid): lambda1 >= lambda2 of shape (N,);
        valid is False where DK has no solution, where the configuration
        is not in the geometry's working mode, or on a singularity.
    """
    rho = np.atleast_2d(np.asarray(joints, dtype=float))
    points, status = kin.direct_kinematics(geom, rho)
    a, b = kin.jacobians(geom, points, rho)
    with np.errstate(invalid='ignore', divide='ignore'):
        lam1, lam2 = kin.velocity_amplification(kin.jacobian(geom, points, rho))
        det_a = a[:, 0, 0] * a[:, 1, 1] - a[:, 0, 1] * a[:, 1, 0]
        modes = np.asarray(geom.working_mode, dtype=float)
        valid = ((status != PointStatus.NO_DK_SOLUTION) & (status != PointStatus.NON_FINITE)
                 & (b * modes > 0.0).all(axis=1) & (det_a * geom.assembly_mode > 0.0)
                 & np.isfinite(lam1) & np.isfinite(lam2))
    return lam1, lam2, valid


def bound_violation(geom: Geometry, joints, lambda_min: float, lambda_max: float):
    """Relative excess over the lambda bounds at joint configurations.

    :return: (violation, upper): violation = max(lambda1/lambda_max - 1,
        lambda_min/lambda2 - 1), +inf where the configuration is invalid
        (see :func:`amplification_at_joints`); <= 0 means both bounds are
        kept.  upper is True where the upper bound is the larger excess.
    """
    lam1, lam2, valid = amplification_at_joints(geom, joints)
    with np.errstate(invalid='ignore', divide='ignore'):
        over = lam1 / lambda_max - 1.0
        under = lambda_min / lam2 - 1.0
    violation = np.where(valid, np.maximum(over, under), np.inf)
    violation[np.isnan(violation)] = np.inf
    return violation, ~(under > over)


def _check_bounds(lambda_min, lambda_max):
    if not (math.isfinite(lambda_min) and math.isfinite(lambda_max)
            and 0.0 < lambda_min < 1.0 < lambda_max):
        raise DesignError(
            f'lambda bounds must satisfy 0 < lambda_min < 1 < lambda_max, got '
            f'lambda_min={lambda_min!r}, lambda_max={lambda_max!r}')


def _bisect(predicate, lo, hi, iterations=80, xtol=0.0):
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


# --------------------------------------------------------------------------
# Step 1: L0

def base_length_candidates(alpha1, alpha2, lambda_min=1.0 / 3.0, lambda_max=3.0,
                           working_mode=(1, 1), assembly_mode=1, strut_length=1.0,
                           samples=400):
    """Every base length that puts a lambda bound exactly at rho = (0, 0).

    At rho = (0, 0) the sliders sit on the rail origins, so C = A, D = B
    and the configuration depends on L0 only (0 < L0 < 2L).  A root of
    lambda1 = lambda_max or of lambda2 = lambda_min where the other bound is
    kept and the configuration is in the requested modes is a candidate.

    :return: List of (L0 (m), Binding), in increasing L0.
    """
    _check_bounds(lambda_min, lambda_max)
    length = float(strut_length)
    rails = np.array([[math.cos(alpha1), math.sin(alpha1)],
                      [math.cos(alpha2), math.sin(alpha2)]])
    w1, w2 = (int(m) for m in working_mode)
    s = int(assembly_mode)

    def excesses(base_lengths):
        """log(lambda1/lambda_max), log(lambda_min/lambda2), valid at rho = (0, 0).

        C = A = (0, 0), D = B = (L0, 0), so P = (L0/2, s h), h = sqrt(L^2 - L0^2/4)
        (kinematics.direct_kinematics written out for many L0 at once).
        """
        base = np.asarray(base_lengths, dtype=float)
        h = s * np.sqrt(np.maximum(length * length - 0.25 * base * base, 0.0))
        a00, a01 = 0.5 * base, h          # P - C
        a10, a11 = -0.5 * base, h         # P - D
        b1 = a00 * rails[0, 0] + a01 * rails[0, 1]
        b2 = a10 * rails[1, 0] + a11 * rails[1, 1]
        det = a00 * a11 - a01 * a10
        with np.errstate(divide='ignore', invalid='ignore'):
            lam1, lam2 = kin.singular_values_2x2(a11 * b1 / det, -a01 * b2 / det,
                                                 -a10 * b1 / det, a00 * b2 / det)
            valid = ((base < 2.0 * length) & (w1 * b1 > 0.0) & (w2 * b2 > 0.0)
                     & (det * s > 0.0) & (lam2 > 0.0) & np.isfinite(lam1))
            over = np.where(valid, np.log(lam1 / lambda_max), np.nan)
            under = np.where(valid, np.log(lambda_min / lam2), np.nan)
        return over, under, valid

    grid = np.linspace(0.0, 2.0 * length, samples + 1)[1:-1]
    over, under, valid = excesses(grid)
    found = []
    for which, values in (('lambda_max', over), ('lambda_min', under)):
        for i in range(len(grid) - 1):
            if not (valid[i] and valid[i + 1]):
                continue
            if (values[i] > 0.0) == (values[i + 1] > 0.0):
                continue
            rising = values[i + 1] > 0.0
            index = 0 if which == 'lambda_max' else 1

            def beyond(base, index=index, rising=rising):
                over_b, under_b, ok = excesses([base])
                value = (over_b if index == 0 else under_b)[0]
                return (value > 0.0) == rising if ok[0] else True

            lo, hi = _bisect(beyond, grid[i], grid[i + 1], iterations=200)
            root = lo if rising else hi
            over_r, under_r, ok = excesses([root])
            other = under_r[0] if index == 0 else over_r[0]
            if ok[0] and other <= DESIGN_TOLERANCE:
                bound_value = lambda_max if which == 'lambda_max' else lambda_min
                found.append((root, Binding('L0', which, bound_value, (0.0, 0.0),
                                            'rho = (0, 0)')))
    found.sort(key=lambda item: item[0])
    return found


# --------------------------------------------------------------------------
# Step 2: Drho

def _box_edges(joint_range, samples):
    """Joint samples on the four edges of [0, D]^2 and their edge parameter."""
    t = np.linspace(0.0, joint_range, samples)
    zeros = np.zeros_like(t)
    full = np.full_like(t, joint_range)
    edges = [np.stack([zeros, t], 1), np.stack([t, zeros], 1),
             np.stack([full, t], 1), np.stack([t, full], 1)]
    return edges, t


def _edge_point(edge, joint_range, s):
    if edge == 0:
        return np.stack([np.zeros_like(s), s], 1)
    if edge == 1:
        return np.stack([s, np.zeros_like(s)], 1)
    if edge == 2:
        return np.stack([np.full_like(s, joint_range), s], 1)
    return np.stack([s, np.full_like(s, joint_range)], 1)


def _edge_violation(geom, joint_range, lambda_min, lambda_max, samples=65, levels=3):
    """Worst bound violation on the boundary of [0, D]^2, refined by zooming.

    Each edge's worst sample is refined in three zoom levels of 33 samples
    (the four edges in one vectorised call per level).

    :return: (violation, joints, upper) of the worst configuration found.
    """
    edges, t = _box_edges(joint_range, samples)
    violation, upper = bound_violation(geom, np.concatenate(edges), lambda_min, lambda_max)
    per_edge = violation.reshape(4, samples)
    index = np.argmax(per_edge, axis=1)
    value = per_edge[np.arange(4), index]
    joints = np.stack([edges[e][index[e]] for e in range(4)])
    ups = upper.reshape(4, samples)[np.arange(4), index]
    centre = t[index]
    half = t[1] - t[0]
    offsets = np.linspace(-1.0, 1.0, 33)
    for _ in range(levels):
        s = np.clip(centre[:, None] + half * offsets[None, :], 0.0, joint_range)
        pts = np.concatenate([_edge_point(e, joint_range, s[e]) for e in range(4)])
        v, u = bound_violation(geom, pts, lambda_min, lambda_max)
        v = v.reshape(4, -1)
        j = np.argmax(v, axis=1)
        best = v[np.arange(4), j]
        better = best > value
        value = np.where(better, best, value)
        pts = pts.reshape(4, -1, 2)
        joints = np.where(better[:, None], pts[np.arange(4), j], joints)
        ups = np.where(better, u.reshape(4, -1)[np.arange(4), j], ups)
        centre = np.where(np.isfinite(best), s[np.arange(4), j], centre)
        half /= 16.0
    e = int(np.argmax(value))
    return float(value[e]), joints[e], bool(ups[e])


def _configuration_label(joints, joint_range):
    tol = 1e-6 * joint_range

    def name(value):
        if abs(value) <= tol:
            return '0'
        if abs(value - joint_range) <= tol:
            return 'Drho'
        return f'{value / joint_range:.4f} Drho'

    return f'rho = ({name(joints[0])}, {name(joints[1])})'


def feasible_joint_range(geom: Geometry, lambda_min=1.0 / 3.0, lambda_max=3.0,
                         grid=161, tolerance=DESIGN_TOLERANCE):
    """Largest Drho for which the whole box [0, Drho]^2 keeps both lambda bounds.

    The geometry's own joint_range is ignored.  A coarse grid over
    [0, 4L]^2 brackets the first box size with a violation (including
    interior extremes); bisection on the outer edges of the box, with the
    worst edge sample refined, pins it down.

    :return: (Drho (m), Binding at the first violating configuration).
    :raises DesignError: when rho = (0, 0) itself breaks a bound or no
        bound limits the range within 4 L.
    """
    _check_bounds(lambda_min, lambda_max)
    cap = MAX_JOINT_RANGE * geom.strut_length
    t = np.linspace(0.0, cap, grid)
    r1, r2 = np.meshgrid(t, t, indexing='ij')
    violation, _ = bound_violation(geom, np.stack([r1.ravel(), r2.ravel()], 1),
                                   lambda_min, lambda_max)
    box_max = np.maximum.accumulate(np.maximum.accumulate(
        violation.reshape(grid, grid), axis=0), axis=1)
    bad = np.nonzero(np.diagonal(box_max) > tolerance)[0]
    if len(bad) == 0:
        raise DesignError(f'no lambda bound limits the joint range below {MAX_JOINT_RANGE:g} L')
    k = int(bad[0])
    if k == 0:
        raise DesignError('rho = (0, 0) already breaks a lambda bound: no joint range is feasible')

    def violated(size):
        return _edge_violation(geom, size, lambda_min, lambda_max)[0] > tolerance

    lo, hi = t[k - 1], t[k]
    while not violated(hi):
        # The coarse grid saw the violation between edge samples: widen.
        lo, hi = hi, min(hi + (t[1] - t[0]), cap * 1.5)
        if hi >= cap * 1.5:
            raise DesignError('could not bracket the joint range')
    while violated(lo) and lo > 0.0:
        lo = max(0.0, lo - (t[1] - t[0]))
    lo, hi = _bisect(violated, lo, hi, iterations=200, xtol=1e-14 * geom.strut_length)
    value, joints, upper = _edge_violation(geom, hi, lambda_min, lambda_max)
    bound = 'lambda_max' if upper else 'lambda_min'
    label = _configuration_label(joints, hi)
    return lo, Binding('Drho', bound, lambda_max if upper else lambda_min,
                       (float(joints[0]), float(joints[1])), label)


def _l0_label(geom, lambda_min, lambda_max, binding):
    """'rho1 = rho2' when the L0 bound holds along the whole diagonal (biglide2)."""
    t = np.linspace(0.0, geom.joint_range, 9)[1:]
    lam1, lam2, valid = amplification_at_joints(geom, np.stack([t, t], 1))
    values = lam1 if binding.bound == 'lambda_max' else lam2
    if valid.all() and np.all(np.abs(values / binding.bound_value - 1.0) < VERIFY_TOLERANCE):
        return dataclasses.replace(binding, where='rho1 = rho2 (CD at its rho = (0, 0) shape)')
    return binding


@functools.lru_cache(maxsize=256)
def _synthesis_candidates(alpha1, alpha2, lambda_min, lambda_max, working_mode,
                          assembly_mode):
    """Every (L0, Drho) pair of the procedure at L = 1, as Synthesis objects."""
    results = []
    for base, l0_binding in base_length_candidates(alpha1, alpha2, lambda_min, lambda_max,
                                                   working_mode, assembly_mode):
        probe = Geometry(alpha1, alpha2, base, 1.0, 1.0, working_mode, assembly_mode)
        try:
            drho, drho_binding = feasible_joint_range(probe, lambda_min, lambda_max)
        except DesignError:
            continue
        if drho < 1e-6:
            continue
        geom = probe.replace(joint_range=drho)
        results.append(Synthesis(geom, _l0_label(geom, lambda_min, lambda_max, l0_binding),
                                 drho_binding, lambda_min, lambda_max))
    return tuple(results)


def synthesize(alpha1, alpha2, lambda_min=1.0 / 3.0, lambda_max=3.0, working_mode=(1, 1),
               assembly_mode=1, strut_length=1.0, shape='rectangle'):
    """Steps 1-2: L0 and Drho for strut length L.

    When several base lengths put a bound at rho = (0, 0), the one whose
    machine holds the largest inscribed rectangle (or square) per L^2 is
    chosen: it is the smallest machine for a given work area.

    :raises DesignError: when no base length gives a feasible joint range.
    """
    _check_bounds(lambda_min, lambda_max)
    candidates = _synthesis_candidates(float(alpha1), float(alpha2), float(lambda_min),
                                       float(lambda_max), tuple(working_mode),
                                       int(assembly_mode))
    if not candidates:
        raise DesignError(
            f'no base length L0 puts a lambda bound at rho = (0, 0) with a feasible joint '
            f'range for alpha = ({alpha1:.6g}, {alpha2:.6g}) rad, working mode '
            f'{tuple(working_mode)}, assembly mode {assembly_mode}')
    best = candidates[0]
    if len(candidates) > 1:
        # The inscribed rectangle is smaller than the workspace itself, so a
        # candidate whose whole workspace is smaller than the best rectangle
        # found so far cannot win.
        square = shape == 'square'
        by_size = sorted(candidates, key=lambda c: -_polygon_area(workspace_boundary(c.geometry)))
        best_area = -1.0
        for candidate in by_size:
            if _polygon_area(workspace_boundary(candidate.geometry)) <= best_area:
                continue
            area = _best_rectangle_fast(candidate.geometry, square, coarse=True).area
            if area > best_area:
                best, best_area = candidate, area
    if strut_length != 1.0:
        best = dataclasses.replace(
            best, geometry=best.geometry.scaled(strut_length),
            l0_binding=best.l0_binding.scaled(strut_length),
            drho_binding=best.drho_binding.scaled(strut_length))
    return best


# --------------------------------------------------------------------------
# Step 3: workspace

def workspace_boundary(geom: Geometry, samples_per_edge=256):
    """Boundary of the Cartesian workspace: the DK image of the joint box's edges.

    :return: Closed polygon (4 * samples_per_edge, 2) in the base frame (m),
        walking rho = (0, 0) -> (Drho, 0) -> (Drho, Drho) -> (0, Drho).
    """
    t = np.linspace(0.0, geom.joint_range, samples_per_edge, endpoint=False)
    d = geom.joint_range
    joints = np.concatenate([
        np.stack([t, np.zeros_like(t)], 1),
        np.stack([np.full_like(t, d), t], 1),
        np.stack([d - t, np.full_like(t, d)], 1),
        np.stack([np.zeros_like(t), d - t], 1)])
    points, _ = kin.direct_kinematics(geom, joints)
    return points


def _polygon_area(points):
    x, y = points[:, 0], points[:, 1]
    return 0.5 * abs(float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))))


def singularity_margins(geom: Geometry, samples=129):
    """Smallest singularity distances over the joint box (grid incl. its edges).

    :return: (parallel, serial): min |det A| / L^2 and min |B_ii| / L; both
        > 0 means the workspace holds no singularity (NaN if DK fails).
    """
    t = np.linspace(0.0, geom.joint_range, samples)
    r1, r2 = np.meshgrid(t, t, indexing='ij')
    joints = np.stack([r1.ravel(), r2.ravel()], 1)
    points, status = kin.direct_kinematics(geom, joints)
    if (status == PointStatus.NO_DK_SOLUTION).any():
        return math.nan, math.nan
    parallel, serial = kin.singularity_distances(geom, points, joints)
    return float(parallel.min()), float(serial.min())


def isotropic_point(geom: Geometry, samples=81, levels=30):
    """Configuration of the joint box whose amplification is closest to lambda1 = lambda2 = 1.

    Minimises max(|ln lambda1|, |ln lambda2|) over a grid of the box, then
    refines by zooming.  For the orthoglide this is its isotropic
    configuration rho1 = rho2 = L0/sqrt(2) - L (lambda1 = lambda2 = 1).

    :return: (P (m, base frame), rho (m), lambda1, lambda2).
    """
    d = geom.joint_range

    def cost(joints):
        lam1, lam2, valid = amplification_at_joints(geom, joints)
        with np.errstate(divide='ignore', invalid='ignore'):
            value = np.maximum(np.abs(np.log(lam1)), np.abs(np.log(lam2)))
        return np.where(valid, value, np.inf)

    t = np.linspace(0.0, d, samples)
    r1, r2 = np.meshgrid(t, t, indexing='ij')
    joints = np.stack([r1.ravel(), r2.ravel()], 1)
    i = int(np.argmin(cost(joints)))
    best = joints[i]
    half = t[1] - t[0]
    offsets = np.linspace(-1.0, 1.0, 9)
    o1, o2 = (a.ravel() for a in np.meshgrid(offsets, offsets, indexing='ij'))
    best_cost = cost(best[None, :])[0]
    for _ in range(levels):
        cand = np.clip(best + half * np.stack([o1, o2], 1), 0.0, d)
        values = cost(cand)
        j = int(np.argmin(values))
        if values[j] <= best_cost:
            best, best_cost = cand[j], values[j]
        half *= 0.5
    lam1, lam2, _ = amplification_at_joints(geom, best[None, :])
    point, _ = kin.direct_kinematics(geom, best)
    return point, best, float(lam1[0]), float(lam2[0])


def box_keeps_bounds(geom: Geometry, lambda_min=1.0 / 3.0, lambda_max=3.0,
                     tolerance=VERIFY_TOLERANCE, samples=65):
    """Whether every configuration of the joint box keeps both lambda bounds.

    Checked on a grid over the box and on its edges with the worst sample
    refined; invalid configurations (no DK, other working mode,
    singularity) count as violations.
    """
    t = np.linspace(0.0, geom.joint_range, samples)
    r1, r2 = np.meshgrid(t, t, indexing='ij')
    violation, _ = bound_violation(geom, np.stack([r1.ravel(), r2.ravel()], 1),
                                   lambda_min, lambda_max)
    if violation.max() > tolerance:
        return False
    return _edge_violation(geom, geom.joint_range, lambda_min, lambda_max)[0] <= tolerance


# --------------------------------------------------------------------------
# Step 4: inscribed rectangles

def _rotation(angle):
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s], [s, c]])


class _RotatedWorkspace:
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
        area, x0, x1, y0, y1 = self.best(square, levels, coarse_samples, starts)
        centre = self.rotation @ np.array([0.5 * (x0 + x1), 0.5 * (y0 + y1)])
        return area, _normalised_rectangle(centre, self.angle, x1 - x0, y1 - y0)


class _RasterRegion:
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

    def rectangle(self, square=False, coarse=False):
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


def _golden_max(f, lo, hi, iterations):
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

    angle, _ = _golden_max(area, centre - step, centre + step, 8 if coarse else 15)
    best = at_angle(angle, prefix + 'final')
    for special in (0.0, math.pi / 4.0):
        if coarse and abs(special - angle) > 2.0 * step:
            continue
        candidate = at_angle(special, prefix + 'final')
        if candidate[0] >= best[0] * (1.0 - 1e-9):
            best = candidate
    return best[1]


def _best_rectangle_fast(geom, square=False, coarse=False):
    def at_angle(angle, stage):
        return _RotatedWorkspace(geom, angle).rectangle(square, *_STAGES[stage])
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
        _check_bounds(lmin, lmax)
        exact = box_keeps_bounds(geom, lmin, lmax)
    if exact:
        def at_angle(a, stage):
            return _RotatedWorkspace(geom, a).rectangle(square, *_STAGES[stage])
    else:
        def at_angle(a, stage):
            samples = 200 if stage.endswith('final') else 96
            area, rect = _RasterRegion(geom, a, lmin, lmax, samples).rectangle(square)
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


# --------------------------------------------------------------------------
# Step 5: envelope

def envelope(geom: Geometry, samples=257) -> Envelope:
    """Bounding box (base frame) of A, B, the rails out to C' and D', and W.

    W's extremes lie on its boundary (DK is a local diffeomorphism inside),
    so the box edges are sampled and each extreme refined by zooming.
    """
    d = geom.joint_range
    u = kin.rail_directions(geom)
    fixed = np.array([[0.0, 0.0], [geom.base_length, 0.0], d * u[0],
                      [geom.base_length + d * u[1][0], d * u[1][1]]])
    edges, t = _box_edges(d, samples)
    x_min, y_min = fixed.min(0)
    x_max, y_max = fixed.max(0)
    step = t[1] - t[0]
    for edge in range(4):
        points, _ = kin.direct_kinematics(geom, edges[edge])
        for axis in (0, 1):
            for sign in (1.0, -1.0):
                values = sign * points[:, axis]
                i = int(np.nanargmax(values))
                centre, half, best = t[i], step, values[i]
                for _ in range(4):
                    s = np.clip(np.linspace(centre - half, centre + half, 33), 0.0, d)
                    p, _ = kin.direct_kinematics(geom, _edge_point(edge, d, s))
                    v = sign * p[:, axis]
                    j = int(np.nanargmax(v))
                    if v[j] > best:
                        best = v[j]
                    centre, half = s[j], half / 16.0
                value = sign * best
                if axis == 0:
                    x_min, x_max = min(x_min, value), max(x_max, value)
                else:
                    y_min, y_max = min(y_min, value), max(y_max, value)
    return Envelope(float(x_min), float(x_max), float(y_min), float(y_max))


# --------------------------------------------------------------------------
# Step 6: scaling, and the controller's work area

def _prepare_work_area(geom, rect, lambda_min, lambda_max):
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
    return _prepare_work_area(geom, rect, lambda_min, lambda_max)


def work_area(geometry: Geometry, lambda_min=1.0 / 3.0, lambda_max=3.0) -> WorkArea:
    """The controller's work area for a given machine.

    The largest rectangle, at its best orientation, inside the part of the
    workspace where IK lands in the joint box and lambda stays within the
    bounds; shrunk about its centre by :data:`WORK_AREA_SHRINK` and verified
    by IK of dense boundary samples (joints strictly in [0, Drho], lambda
    within the bounds to a relative 1e-9).  Cached per (geometry, bounds).

    :raises DesignError: when nothing fits or verification fails.
    """
    _check_bounds(float(lambda_min), float(lambda_max))
    return _work_area_cached(geometry, float(lambda_min), float(lambda_max))


class _UnitDesign(NamedTuple):
    synthesis: Synthesis
    rectangle: Rectangle
    envelope: Envelope
    parallel_distance_min: float
    serial_distance_min: float


@functools.lru_cache(maxsize=256)
def _unit_design(alpha1, alpha2, lambda_min, lambda_max, working_mode, assembly_mode, shape):
    """The design at L = 1, independent of the target area."""
    synthesis = synthesize(alpha1, alpha2, lambda_min, lambda_max, working_mode,
                           assembly_mode, 1.0, shape)
    unit = synthesis.geometry
    rect = _best_rectangle_fast(unit, square=shape == 'square')
    parallel, serial = singularity_margins(unit)
    return _UnitDesign(synthesis, rect, envelope(unit), parallel, serial)


@functools.lru_cache(maxsize=256)
def _design_cached(alpha1, alpha2, target_area, lambda_min, lambda_max, working_mode,
                   assembly_mode, shape):
    unit_design = _unit_design(alpha1, alpha2, lambda_min, lambda_max, working_mode,
                               assembly_mode, shape)
    synthesis, rect = unit_design.synthesis, unit_design.rectangle
    unit = synthesis.geometry
    scale = math.sqrt(target_area / rect.area)
    geom = unit.scaled(scale)
    rect_scaled = rect.scaled(scale)
    return DesignResult(
        geometry=geom,
        work_area=_prepare_work_area(geom, rect_scaled, lambda_min, lambda_max),
        rectangle=rect_scaled,
        envelope=unit_design.envelope.scaled(scale),
        l0_binding=synthesis.l0_binding.scaled(scale),
        drho_binding=synthesis.drho_binding.scaled(scale),
        unit_geometry=unit,
        unit_area=rect.area,
        unit_envelope=unit_design.envelope.area,
        target_area=target_area,
        shape=shape,
        lambda_min=lambda_min,
        lambda_max=lambda_max,
        parallel_distance_min=unit_design.parallel_distance_min,
        serial_distance_min=unit_design.serial_distance_min)


def design_for_area(alpha1, alpha2, target_area=1.0, lambda_min=1.0 / 3.0, lambda_max=3.0,
                    working_mode=(1, 1), assembly_mode=1, shape='rectangle') -> DesignResult:
    """The section 3.2 procedure, scaled so that the work area has ``target_area``.

    :param alpha1: Rail 1 direction (rad).
    :param alpha2: Rail 2 direction (rad).
    :param target_area: Prescribed work-area surface (m^2), > 0.
    :param lambda_min: Lower velocity amplification bound, in (0, 1).
    :param lambda_max: Upper velocity amplification bound, > 1.
    :param working_mode: (w1, w2), each +1 or -1.
    :param assembly_mode: +1 or -1.
    :param shape: 'rectangle' (largest rectangle, best orientation) or
        'square' (largest square, best orientation).
    :return: A :class:`DesignResult`; cached per argument tuple.
    :raises DesignError: for bad inputs or when no design exists.
    """
    if shape not in ('rectangle', 'square'):
        raise DesignError(f"shape must be 'rectangle' or 'square', got {shape!r}")
    try:
        target_area = float(target_area)
    except (TypeError, ValueError):
        raise DesignError(f'target_area must be a number, got {target_area!r}') from None
    if not (math.isfinite(target_area) and target_area > 0.0):
        raise DesignError(f'target_area must be > 0 m^2, got {target_area!r}')
    _check_bounds(float(lambda_min), float(lambda_max))
    modes = tuple(int(m) for m in working_mode)
    try:
        Geometry(alpha1, alpha2, 1.0, 1.0, 1.0, modes, assembly_mode)
    except GeometryError as error:
        raise DesignError(str(error)) from None
    return _design_cached(float(alpha1), float(alpha2), target_area, float(lambda_min),
                          float(lambda_max), modes, int(assembly_mode), shape)


# --------------------------------------------------------------------------
# Angle sweeps

def _sweep_design(alpha1, alpha2, target_area, lambda_min, lambda_max, working_mode, square,
                  modes=(1, -1)):
    best = None
    for mode in modes:
        try:
            synthesis = synthesize(alpha1, alpha2, lambda_min, lambda_max, working_mode, mode,
                                   1.0, 'square' if square else 'rectangle')
            rect = _best_rectangle_fast(synthesis.geometry, square, coarse=True)
        except (DesignError, GeometryError):
            continue
        if rect.area <= 0.0:
            continue
        unit = synthesis.geometry
        scale = math.sqrt(target_area / rect.area)
        env = envelope(unit, samples=65).area * scale * scale
        point = SweepPoint(alpha1, alpha2, mode, unit.base_length * scale, scale,
                           unit.joint_range * scale, env, rect.area, rect.angle,
                           max(rect.width, rect.height) / min(rect.width, rect.height))
        if best is None or point.envelope_area < best.envelope_area:
            best = point
    return best


def sweep_symmetric(steps=46, target_area=1.0, lambda_min=1.0 / 3.0, lambda_max=3.0,
                    working_mode=(1, 1), square=False, alpha1_range=(0.0, math.pi / 2.0)):
    """Designs along alpha2 = pi - alpha1 (mirror-symmetric machines).

    :return: List of :class:`SweepPoint` (designs that exist), each with the
        better of the two assembly modes (smaller envelope).
    """
    out = []
    for a1 in np.linspace(alpha1_range[0], alpha1_range[1], steps):
        point = _sweep_design(float(a1), float(math.pi - a1), target_area, lambda_min,
                              lambda_max, working_mode, square)
        if point is not None:
            out.append(point)
    return out


def sweep_grid(steps=19, target_area=1.0, lambda_min=1.0 / 3.0, lambda_max=3.0,
               working_mode=(1, 1), square=False):
    """Designs on a grid of (alpha1, alpha2) in [0, pi]^2.

    The mirror image about the perpendicular bisector of AB maps
    (alpha1, alpha2) to (pi - alpha2, pi - alpha1) with the same envelope,
    so only alpha1 + alpha2 <= pi is computed.
    """
    out = []
    angles = np.linspace(0.0, math.pi, steps)
    for a1 in angles:
        for a2 in angles:
            if a1 + a2 > math.pi + 1e-12:
                continue
            point = _sweep_design(float(a1), float(a2), target_area, lambda_min, lambda_max,
                                  working_mode, square)
            if point is not None:
                out.append(point)
    return out


def refine_sweep_point(point, step, symmetric, target_area=1.0, lambda_min=1.0 / 3.0,
                       lambda_max=3.0, working_mode=(1, 1), square=False, levels=6):
    """Refine a sweep's most compact design between the grid angles.

    Symmetric machines: golden-section search of the envelope over alpha1
    in [alpha1 - step, alpha1 + step]; general: a shrinking 3 x 3 pattern
    search over (alpha1, alpha2), in the point's assembly mode.  Designs
    that do not exist count as infinitely large.

    :param point: The sweep's best :class:`SweepPoint`.
    :param step: The sweep's angle step (rad).
    :return: The best :class:`SweepPoint` found (``point`` if none is better).
    """
    cache = {}

    def evaluate(a1, a2):
        key = (round(a1, 12), round(a2, 12))
        if key not in cache:
            cache[key] = _sweep_design(a1, a2, target_area, lambda_min, lambda_max,
                                       working_mode, square, (point.assembly_mode,))
        return cache[key]

    def size(p):
        return math.inf if p is None else p.envelope_area

    best = point
    if symmetric:
        def negative_envelope(a1):
            return -size(evaluate(a1, math.pi - a1))
        _golden_max(negative_envelope, point.alpha1 - step, point.alpha1 + step, 2 * levels)
    else:
        centre, half = (point.alpha1, point.alpha2), step
        for _ in range(levels):
            for d1 in (-half, 0.0, half):
                for d2 in (-half, 0.0, half):
                    candidate = evaluate(centre[0] + d1, centre[1] + d2)
                    if size(candidate) < size(best):
                        best = candidate
            centre = (best.alpha1, best.alpha2)
            half *= 0.5
    for candidate in cache.values():
        if size(candidate) < size(best):
            best = candidate
    return best
