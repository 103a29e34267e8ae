"""Kinematics of the two-slider (2-PRR) planar parallel mechanism family.

Plain numpy, no ROS.  Every function is stateless and vectorised over
arrays of points or joint positions of shape (N, 2); a single point of
shape (2,) is accepted too and the result keeps that shape.

Mechanism (Wenger, Gosselin, Chablat, "A comparative study of parallel
kinematic architectures for machining applications"):

* Base frame {b}: origin at rail origin A = (0, 0), x axis along AB,
  B = (L0, 0).  All lengths in metres (any consistent unit works).
* Rail i has direction u_i = (cos alpha_i, sin alpha_i); slider i sits at
  C = A + rho1 u1 and D = B + rho2 u2, with rho_i in [0, Drho].
* A strut of length L joins each slider to the tool point P = (x, y).
* Working mode (the IK branch) w_i = +1 means (P - C_i) . u_i > 0: the tool
  is ahead of the slider along its rail.
* Assembly mode (the DK branch) s = sign(det A) = sign((D - C) x (P - C)).

docs/kinematics.md explains these conventions and gives the paper's
machines and binding configurations under them.

Jacobians (paper section 2.3): A p_dot = B rho_dot with
A = [(p - c)^T; (p - d)^T], B = diag((p - c).u1, (p - d).u2),
J = A^-1 B (joint rates -> tool velocity), J^-1 = B^-1 A.
The velocity amplification factors lambda1 >= lambda2 are the singular
values of J.  det A = 0 is a parallel singularity (C, D, P aligned),
det B = 0 a serial one (a strut perpendicular to its rail).

The family interface is: a validated geometry record (:class:`Geometry`),
``inverse_kinematics``, ``direct_kinematics``, ``jacobians``,
``velocity_amplification``, ``singularity_distances``, ``evaluate`` and
``path_derivatives`` (joint motion along a tool path).
Another mechanism family would provide the same functions over its own
geometry record.
"""

from __future__ import annotations

import dataclasses
import enum
import math
from typing import NamedTuple

import numpy as np

__all__ = [
    'GeometryError', 'Geometry', 'PointStatus', 'WorkArea', 'Evaluation',
    'rail_directions', 'slider_positions', 'inverse_kinematics',
    'direct_kinematics', 'direct_kinematics_point', 'jacobians', 'jacobian',
    'inverse_jacobian', 'PathDerivatives', 'path_derivatives', 'singular_values_2x2',
    'velocity_amplification', 'singularity_distances', 'evaluate', 'status_reason',
]

# Relative tolerance (of L) within which a joint value counts as on the
# joint-range boundary rather than outside it: round-off of DK(IK(p)) is
# ~1e-15 L, a real axis resolves ~1e-7 m.
JOINT_RANGE_TOLERANCE = 1e-9

# Points per chunk in evaluate(): keeps the ~20 temporaries (8 bytes a
# point each) within L2 cache.
EVALUATE_CHUNK = 8192


class GeometryError(ValueError):
    """A geometry parameter is out of its bound; the message names it."""


class PointStatus(enum.IntEnum):
    """Why a point or joint position is or is not a valid configuration."""

    OK = 0
    NON_FINITE = 1            # NaN or infinite coordinate
    NO_IK_SOLUTION = 2        # tool point farther than L from a rail
    OUTSIDE_JOINT_RANGE = 3   # a slider would leave [0, Drho]
    OTHER_ASSEMBLY_MODE = 4   # reachable only in the other DK branch (or on det A = 0)
    NO_DK_SOLUTION = 5        # sliders farther than 2L apart, or coincident


_STATUS_REASONS = {
    PointStatus.OK: 'reachable',
    PointStatus.NON_FINITE: 'coordinate is NaN or infinite',
    PointStatus.NO_IK_SOLUTION: 'no inverse kinematics solution: the tool point is '
                                'farther than the strut length from a rail',
    PointStatus.OUTSIDE_JOINT_RANGE: 'outside the joint range [0, Drho]',
    PointStatus.OTHER_ASSEMBLY_MODE: 'only reachable in the other assembly mode '
                                     '(or on the parallel singularity)',
    PointStatus.NO_DK_SOLUTION: 'no direct kinematics solution: sliders more than '
                                'two strut lengths apart or coincident',
}


def status_reason(status: int) -> str:
    """Human-readable reason for a :class:`PointStatus` value."""
    return _STATUS_REASONS[PointStatus(int(status))]


@dataclasses.dataclass(frozen=True)
class Geometry:
    """Dimensions and modes of one machine of the family, validated once.

    :param alpha1: Direction of rail 1 from the base x axis (rad).
    :param alpha2: Direction of rail 2 from the base x axis (rad).
    :param base_length: L0, distance between the rail origins A and B (m), > 0.
    :param strut_length: L, length of both struts (m), > 0.
    :param joint_range: Drho, stroke of both sliders (m), > 0; rho_i in [0, Drho].
    :param working_mode: (w1, w2), each +1 or -1; +1 is (P - C_i).u_i > 0.
    :param assembly_mode: s = sign((D - C) x (P - C)), +1 or -1.
    """

    alpha1: float
    alpha2: float
    base_length: float
    strut_length: float
    joint_range: float
    working_mode: tuple = (1, 1)
    assembly_mode: int = 1

    def __post_init__(self):
        for name in ('alpha1', 'alpha2', 'base_length', 'strut_length', 'joint_range'):
            value = getattr(self, name)
            try:
                value = float(value)
            except (TypeError, ValueError):
                raise GeometryError(f'{name} must be a number, got {value!r}') from None
            if not math.isfinite(value):
                raise GeometryError(f'{name} must be finite, got {value!r}')
            object.__setattr__(self, name, value)
        for name, symbol in (('base_length', 'L0'), ('strut_length', 'L'),
                             ('joint_range', 'Drho')):
            if getattr(self, name) <= 0.0:
                raise GeometryError(
                    f'{name} ({symbol}) must be > 0 m, got {getattr(self, name)!r}')
        modes = tuple(self.working_mode)
        if len(modes) != 2 or any(m not in (1, -1) for m in modes):
            raise GeometryError(
                f'working_mode must be two values each +1 or -1, got {self.working_mode!r}')
        object.__setattr__(self, 'working_mode', tuple(int(m) for m in modes))
        if self.assembly_mode not in (1, -1):
            raise GeometryError(
                f'assembly_mode must be +1 or -1, got {self.assembly_mode!r}')
        object.__setattr__(self, 'assembly_mode', int(self.assembly_mode))

    def scaled(self, factor: float) -> 'Geometry':
        """The same machine with every length multiplied by ``factor`` (> 0)."""
        if not factor > 0.0:
            raise GeometryError(f'scale factor must be > 0, got {factor!r}')
        return dataclasses.replace(
            self, base_length=self.base_length * factor,
            strut_length=self.strut_length * factor,
            joint_range=self.joint_range * factor)

    def replace(self, **changes) -> 'Geometry':
        """A copy with some fields changed, validated again."""
        return dataclasses.replace(self, **changes)


@dataclasses.dataclass(frozen=True)
class WorkArea:
    """The prescribed rectangular work area and its workpiece frame {w}.

    The rectangle has its centre at ``center`` (base frame, m), its first side
    at ``angle`` (rad) from the base x axis, and sides ``width`` (along the
    first side) by ``height`` (m).  The workpiece frame {w} has its origin at
    the corner centre - R(angle) (width/2, height/2), x along the first side
    and y along the second, so the work area is [0, width] x [0, height]
    in {w}.
    """

    center: tuple
    angle: float
    width: float
    height: float

    def __post_init__(self):
        object.__setattr__(self, 'center', (float(self.center[0]), float(self.center[1])))
        for name in ('angle', 'width', 'height'):
            value = float(getattr(self, name))
            if not math.isfinite(value):
                raise GeometryError(f'work area {name} must be finite, got {value!r}')
            object.__setattr__(self, name, value)
        if self.width <= 0.0 or self.height <= 0.0:
            raise GeometryError(
                f'work area width and height must be > 0 m, got {self.width}, {self.height}')

    @property
    def area(self) -> float:
        """Surface of the work area (m^2)."""
        return self.width * self.height

    @property
    def rotation(self) -> np.ndarray:
        """R_bw: columns are the workpiece x and y axes in the base frame."""
        c, s = math.cos(self.angle), math.sin(self.angle)
        return np.array([[c, -s], [s, c]])

    @property
    def origin(self) -> np.ndarray:
        """Origin of {w} in the base frame (m)."""
        return np.asarray(self.center) - self.rotation @ np.array(
            [self.width / 2.0, self.height / 2.0])

    def to_base(self, points_w) -> np.ndarray:
        """Workpiece-frame points (..., 2) to base-frame points (m)."""
        points_w = np.asarray(points_w, dtype=float)
        c, s = math.cos(self.angle), math.sin(self.angle)
        ox, oy = self.origin
        # Written out: a matmul with an inner size of 2 costs more than the products.
        out = np.empty(points_w.shape)
        x, y = points_w[..., 0], points_w[..., 1]
        out[..., 0] = x * c - y * s + ox
        out[..., 1] = x * s + y * c + oy
        return out

    def to_workpiece(self, points_b) -> np.ndarray:
        """Base-frame points (..., 2) to workpiece-frame points (m)."""
        points_b = np.asarray(points_b, dtype=float)
        c, s = math.cos(self.angle), math.sin(self.angle)
        ox, oy = self.origin
        out = np.empty(points_b.shape)
        x, y = points_b[..., 0] - ox, points_b[..., 1] - oy
        out[..., 0] = x * c + y * s
        out[..., 1] = -x * s + y * c
        return out

    def contains(self, points_w, tolerance: float = 1e-9) -> np.ndarray:
        """True where a workpiece-frame point lies in [0, width] x [0, height]."""
        points_w = np.asarray(points_w, dtype=float)
        x, y = points_w[..., 0], points_w[..., 1]
        return ((x >= -tolerance) & (x <= self.width + tolerance)
                & (y >= -tolerance) & (y <= self.height + tolerance))

    def corners_base(self) -> np.ndarray:
        """The four corners (4, 2) in the base frame, counter-clockwise from {w}'s origin."""
        return self.to_base(np.array(
            [[0.0, 0.0], [self.width, 0.0], [self.width, self.height], [0.0, self.height]]))


def _as_points(values):
    """(N, 2) float array view of the input and whether it was a single point."""
    array = np.asarray(values, dtype=float)
    single = array.ndim == 1
    array = np.atleast_2d(array)
    if array.ndim != 2 or array.shape[1] != 2:
        raise ValueError(f'expected points of shape (N, 2) or (2,), got {np.shape(values)}')
    return array, single


def rail_directions(geom: Geometry) -> np.ndarray:
    """Unit rail directions u1, u2 as rows of a (2, 2) array (base frame)."""
    return np.array([[math.cos(geom.alpha1), math.sin(geom.alpha1)],
                     [math.cos(geom.alpha2), math.sin(geom.alpha2)]])


def slider_positions(geom: Geometry, joints):
    """Slider points C and D for joint positions rho.

    :param geom: The machine geometry.
    :param joints: rho = (rho1, rho2) in m, shape (N, 2) or (2,).
    :return: (C, D), each of the input's shape, in the base frame (m).

    Example: orthoglide, rho = (0, 0) gives C = A = (0, 0), D = B = (L0, 0).
    """
    rho, single = _as_points(joints)
    u = rail_directions(geom)
    with np.errstate(invalid='ignore'):  # inf * 0 for a non-finite input is NaN
        c = rho[:, :1] * u[0]
        d = rho[:, 1:] * u[1]
    d[:, 0] += geom.base_length
    if single:
        return c[0], d[0]
    return c, d


def inverse_kinematics(geom: Geometry, points):
    """Joint positions for tool points, in the geometry's working mode.

    rho_i = (P - A_i).u_i - w_i sqrt(L^2 - ((P - A_i) x u_i)^2).

    :param geom: The machine geometry.
    :param points: Tool points P in the base frame (m), shape (N, 2) or (2,).
    :return: (joints, status): joints (m) of the input's shape, NaN where no
        real solution exists; status a :class:`PointStatus` array (uint8)
        of shape (N,) (or a scalar for a single point).  A finite joint
        value with a non-OK status (outside the range, other assembly
        mode) is the branch's solution, returned for diagnostics.
    """
    p, single = _as_points(points)
    u = rail_directions(geom)
    length_sq = geom.strut_length ** 2
    rel = (p, p - np.array([geom.base_length, 0.0]))
    joints = np.empty_like(p)
    status = np.zeros(len(p), dtype=np.uint8)
    with np.errstate(invalid='ignore'):
        for i in range(2):
            along = rel[i] @ u[i]
            across = rel[i][:, 0] * u[i][1] - rel[i][:, 1] * u[i][0]
            disc = length_sq - across * across
            joints[:, i] = along - geom.working_mode[i] * np.sqrt(disc)
            status[disc < 0.0] = PointStatus.NO_IK_SOLUTION
        tol = JOINT_RANGE_TOLERANCE * geom.strut_length
        out_of_range = ((joints < -tol) | (joints > geom.joint_range + tol)).any(axis=1)
        status[(status == PointStatus.OK) & out_of_range] = PointStatus.OUTSIDE_JOINT_RANGE
        c, d = slider_positions(geom, joints)
        det_a = _cross(p - c, p - d)
        wrong_branch = ~(det_a * geom.assembly_mode > 0.0)
        status[(status == PointStatus.OK) & wrong_branch] = PointStatus.OTHER_ASSEMBLY_MODE
    status[~np.isfinite(p).all(axis=1)] = PointStatus.NON_FINITE
    joints[status == PointStatus.NON_FINITE] = np.nan
    if single:
        return joints[0], status[0]
    return joints, status


def direct_kinematics(geom: Geometry, joints):
    """Tool points for joint positions, in the geometry's assembly mode.

    P = M + s h E (D - C)/|D - C|, M the midpoint of CD, h = sqrt(L^2 - |CD|^2/4),
    E the +90 degree rotation.

    :param geom: The machine geometry.
    :param joints: rho (m), shape (N, 2) or (2,).
    :return: (points, status): P in the base frame (m), NaN where no solution;
        status as in :func:`inverse_kinematics` (NON_FINITE,
        OUTSIDE_JOINT_RANGE, NO_DK_SOLUTION).  Points outside the joint
        range are still computed when the circles intersect.
    """
    rho, single = _as_points(joints)
    c, d = slider_positions(geom, rho)
    cd = d - c
    dist = np.hypot(cd[:, 0], cd[:, 1])
    status = np.zeros(len(rho), dtype=np.uint8)
    with np.errstate(invalid='ignore', divide='ignore'):
        half_sq = geom.strut_length ** 2 - 0.25 * dist * dist
        no_solution = ~(half_sq >= 0.0) | ~(dist > 0.0)
        scale = geom.assembly_mode * np.sqrt(half_sq) / dist
        points = 0.5 * (c + d)
        points[:, 0] -= scale * cd[:, 1]
        points[:, 1] += scale * cd[:, 0]
    tol = JOINT_RANGE_TOLERANCE * geom.strut_length
    out_of_range = ((rho < -tol) | (rho > geom.joint_range + tol)).any(axis=1)
    status[out_of_range] = PointStatus.OUTSIDE_JOINT_RANGE
    status[no_solution] = PointStatus.NO_DK_SOLUTION
    points[no_solution] = np.nan
    status[~np.isfinite(rho).all(axis=1)] = PointStatus.NON_FINITE
    if single:
        return points[0], status[0]
    return points, status


def direct_kinematics_point(geom: Geometry, rho1: float, rho2: float):
    """The tool point of one configuration, in the geometry's assembly mode.

    Plain floats, no numpy: the same closure as :func:`direct_kinematics`
    (P = M + s h E (D - C)/|D - C|), for callers that need one point per
    control cycle, where building numpy arrays costs more than the
    arithmetic.  No range or status check.

    :param geom: The machine geometry.
    :param rho1: Slider 1 position along rail 1 (m).
    :param rho2: Slider 2 position along rail 2 (m).
    :return: (x, y) of P in the base frame (m); (nan, nan) where the struts
        cannot close (|CD| > 2 L, or C = D).
    """
    c1, s1 = math.cos(geom.alpha1), math.sin(geom.alpha1)
    c2, s2 = math.cos(geom.alpha2), math.sin(geom.alpha2)
    cx, cy = rho1 * c1, rho1 * s1
    dx, dy = geom.base_length + rho2 * c2, rho2 * s2
    ex, ey = dx - cx, dy - cy
    dist = math.hypot(ex, ey)
    half_sq = geom.strut_length ** 2 - 0.25 * dist * dist
    if not (half_sq >= 0.0 and dist > 0.0):
        return (math.nan, math.nan)
    scale = geom.assembly_mode * math.sqrt(half_sq) / dist
    return (0.5 * (cx + dx) - scale * ey, 0.5 * (cy + dy) + scale * ex)


def _cross(a, b):
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


def jacobians(geom: Geometry, points, joints):
    """Parallel and serial Jacobians at configurations (P, rho).

    :param geom: The machine geometry.
    :param points: Tool points P (m), shape (N, 2).
    :param joints: Matching joint positions rho (m), shape (N, 2).
    :return: (A, B): A of shape (N, 2, 2), rows (P - C)^T and (P - D)^T (m);
        B of shape (N, 2), the diagonal ((P - C).u1, (P - D).u2) (m).
        A p_dot = diag(B) rho_dot.
    """
    p, _ = _as_points(points)
    rho, _ = _as_points(joints)
    c, d = slider_positions(geom, rho)
    u = rail_directions(geom)
    a = np.stack([p - c, p - d], axis=1)
    b = np.stack([a[:, 0] @ u[0], a[:, 1] @ u[1]], axis=1)
    return a, b


def jacobian(geom: Geometry, points, joints) -> np.ndarray:
    """J = A^-1 B, shape (N, 2, 2): p_dot = J rho_dot (dimensionless).

    Infinite entries at a parallel singularity (det A = 0).
    """
    a, b = jacobians(geom, points, joints)
    det_a = a[:, 0, 0] * a[:, 1, 1] - a[:, 0, 1] * a[:, 1, 0]
    with np.errstate(divide='ignore', invalid='ignore'):
        adj = np.stack([np.stack([a[:, 1, 1], -a[:, 0, 1]], axis=-1),
                        np.stack([-a[:, 1, 0], a[:, 0, 0]], axis=-1)], axis=1)
        return adj * b[:, None, :] / det_a[:, None, None]


def inverse_jacobian(geom: Geometry, points, joints) -> np.ndarray:
    """J^-1 = B^-1 A, shape (N, 2, 2): rho_dot = J^-1 p_dot (dimensionless).

    Infinite entries at a serial singularity (det B = 0).
    """
    a, b = jacobians(geom, points, joints)
    with np.errstate(divide='ignore', invalid='ignore'):
        return a / b[:, :, None]


class PathDerivatives(NamedTuple):
    """Joint positions and their arc-length derivatives along a tool path, (N, 2) each.

    ``d1`` is J^-1 t, the slider motion per metre of tool travel (m/m);
    ``d2`` (1/m) and ``d3`` (1/m^2) the second and third derivatives.  With
    s(t) the path coordinate: rho_dot = d1 s_dot, rho_ddot = d2 s_dot^2 +
    d1 s_ddot, rho_dddot = d3 s_dot^3 + 3 d2 s_dot s_ddot + d1 s_dddot.
    """

    joints: np.ndarray  # rho (m)
    d1: np.ndarray      # drho/ds = J^-1 t (dimensionless)
    d2: np.ndarray      # d2rho/ds2 (1/m)
    d3: np.ndarray      # d3rho/ds3 (1/m^2)


def path_derivatives(geom: Geometry, points, tangents, curvature=None,
                     curvature_rate=None) -> PathDerivatives:
    """Joint positions and their first three arc-length derivatives along a path.

    With dP/ds = t, d2P/ds2 = kappa n, d3P/ds3 = kappa' n - kappa^2 t and,
    per leg, rho_i = (P - A_i).u_i - w_i r_i, X_i = (P - A_i) x u_i,
    r_i = sqrt(L^2 - X_i^2):
    rho' = t.u + w X X' / r (= J^-1 t, row i of J^-1 being (P - C_i)^T / B_ii),
    rho'' = P''.u + w (L^2 X'^2 / r^3 + X X'' / r),
    rho''' = P'''.u + w (3 L^2 X X'^3 / r^5 + 3 L^2 X' X'' / r^3 + X X''' / r),
    with X' = t x u etc.; on a line rho'' = w b^2 L^2 / r^3 and
    rho''' = 3 w b^3 L^2 X / r^5 with b = t x u.

    :param geom: The machine geometry.
    :param points: Tool points P in the base frame {b} (m), shape (N, 2).
    :param tangents: Unit tangents t of the path in {b}, one (2,) for all
        points or one per point (N, 2).
    :param curvature: Signed curvature kappa (1/m, + = left turn) per point,
        shape (N,), or None for a straight line.
    :param curvature_rate: dkappa/ds (1/m^2) per point, shape (N,); used
        only with ``curvature``.
    :return: A :class:`PathDerivatives`, each field (N, 2), NaN where the
        point has no IK solution.

    Example: where strut i lies along its rail (X_i = 0, r_i = L),
    d1[:, i] = t.u_i: the slider moves with the tool's component along it.
    """
    p, _ = _as_points(points)
    t = np.broadcast_to(np.asarray(tangents, dtype=float), p.shape)
    straight = curvature is None
    if not straight:
        kappa = np.asarray(curvature, dtype=float)[:, None]
        normal = np.stack([-t[:, 1], t[:, 0]], axis=1)  # the left normal
        second = kappa * normal
        third = np.asarray(curvature_rate, dtype=float)[:, None] * normal - kappa ** 2 * t
    u = rail_directions(geom)
    length_sq = geom.strut_length ** 2
    out = [np.empty((len(p), 2)) for _ in range(4)]
    with np.errstate(invalid='ignore'):
        for i, origin in enumerate((0.0, geom.base_length)):
            w = geom.working_mode[i]
            rel_x = p[:, 0] - origin
            rel_y = p[:, 1]
            g = np.array([u[i, 1], -u[i, 0]])
            across = rel_x * g[0] + rel_y * g[1]
            x1 = t @ g
            r = np.sqrt(length_sq - across * across)
            out[0][:, i] = rel_x * u[i, 0] + rel_y * u[i, 1] - w * r
            out[1][:, i] = t @ u[i] + w * across * x1 / r
            out[2][:, i] = w * length_sq * x1 * x1 / r ** 3
            out[3][:, i] = 3.0 * w * length_sq * across * x1 ** 3 / r ** 5
            if not straight:
                x2, x3 = second @ g, third @ g
                out[2][:, i] += second @ u[i] + w * across * x2 / r
                out[3][:, i] += (third @ u[i] + w * (3.0 * length_sq * x1 * x2 / r ** 3
                                                     + across * x3 / r))
    return PathDerivatives(*out)


def singular_values_2x2(m00, m01, m10, m11):
    """Singular values (s1 >= s2 >= 0) of 2x2 matrices given by their entries.

    Closed form without eigen-decomposition: with E = (m00 + m11)/2,
    F = (m00 - m11)/2, G = (m10 + m01)/2, H = (m10 - m01)/2,
    s1 = hypot(E, H) + hypot(F, G) and s2 = |hypot(E, H) - hypot(F, G)|.
    """
    q = np.hypot(0.5 * (m00 + m11), 0.5 * (m10 - m01))
    r = np.hypot(0.5 * (m00 - m11), 0.5 * (m10 + m01))
    return q + r, np.abs(q - r)


def velocity_amplification(jac):
    """Velocity amplification factors lambda1 >= lambda2 of Jacobians J.

    :param jac: J of shape (N, 2, 2) (or (2, 2)).
    :return: (lambda1, lambda2), the singular values of J, shape (N,).
    """
    jac = np.asarray(jac, dtype=float)
    return singular_values_2x2(jac[..., 0, 0], jac[..., 0, 1], jac[..., 1, 0], jac[..., 1, 1])


def singularity_distances(geom: Geometry, points, joints):
    """Normalised distances to the parallel and the serial singularities.

    :return: (parallel, serial), each shape (N,), dimensionless in [0, 1]:
        parallel = |det A| / L^2 = |sin| of the angle between the struts
        (0 when C, D, P are aligned); serial = min_i |(P - C_i).u_i| / L =
        min_i |cos(theta_i - alpha_i)| (0 when a strut is perpendicular to
        its rail).
    """
    a, b = jacobians(geom, points, joints)
    length_sq = geom.strut_length ** 2
    det_a = a[:, 0, 0] * a[:, 1, 1] - a[:, 0, 1] * a[:, 1, 0]
    return np.abs(det_a) / length_sq, np.abs(b).min(axis=1) / geom.strut_length


class Evaluation(NamedTuple):
    """Per-point results of :func:`evaluate`; every field has shape (N,) or (N, 2)."""

    joints: np.ndarray             # rho (m), (N, 2)
    status: np.ndarray             # PointStatus (uint8)
    lambda1: np.ndarray            # largest velocity amplification factor
    lambda2: np.ndarray            # smallest velocity amplification factor
    det_a: np.ndarray              # det A (m^2)
    det_b: np.ndarray              # det B (m^2)
    parallel_distance: np.ndarray  # |det A| / L^2
    serial_distance: np.ndarray    # min |B_ii| / L


def evaluate(geom: Geometry, points, chunk: int = EVALUATE_CHUNK) -> Evaluation:
    """IK, velocity amplification and singularity measures for many points.

    Same results as :func:`inverse_kinematics`, :func:`jacobian`,
    :func:`velocity_amplification` and :func:`singularity_distances`
    combined, computed in cache-sized chunks with the 2x2 algebra written
    out.  Measures are NaN where IK has no solution.

    :param geom: The machine geometry.
    :param points: Tool points in the base frame (m), shape (N, 2).
    :param chunk: Points per chunk.
    :return: An :class:`Evaluation`.
    """
    p, _ = _as_points(points)
    n = len(p)
    out = Evaluation(np.empty((n, 2)), np.empty(n, np.uint8), *(np.empty(n) for _ in range(6)))
    u = rail_directions(geom)
    base = geom.base_length
    length = geom.strut_length
    length_sq = length * length
    w1, w2 = geom.working_mode
    lo = -JOINT_RANGE_TOLERANCE * length
    hi = geom.joint_range - lo
    u1x, u1y, u2x, u2y = u[0, 0], u[0, 1], u[1, 0], u[1, 1]
    with np.errstate(invalid='ignore', divide='ignore'):
        for start in range(0, n, chunk):
            sl = slice(start, start + chunk)
            x = p[sl, 0]
            y = p[sl, 1]
            xb = x - base
            # Leg 1 from A = (0, 0), leg 2 from B = (L0, 0).
            along1 = x * u1x + y * u1y
            across1 = x * u1y - y * u1x
            along2 = xb * u2x + y * u2y
            across2 = xb * u2y - y * u2x
            root1 = np.sqrt(length_sq - across1 * across1)
            root2 = np.sqrt(length_sq - across2 * across2)
            rho1 = along1 - w1 * root1
            rho2 = along2 - w2 * root2
            # P - C = (P - A) - rho1 u1; its component along u1 is w1 * root1.
            a00 = x - rho1 * u1x
            a01 = y - rho1 * u1y
            a10 = xb - rho2 * u2x
            a11 = y - rho2 * u2y
            b1 = w1 * root1
            b2 = w2 * root2
            det_a = a00 * a11 - a01 * a10
            inv_det = 1.0 / det_a
            # J = adj(A) diag(B) / det A.
            j00 = a11 * b1 * inv_det
            j01 = -a01 * b2 * inv_det
            j10 = -a10 * b1 * inv_det
            j11 = a00 * b2 * inv_det
            lam1, lam2 = singular_values_2x2(j00, j01, j10, j11)
            out.joints[sl, 0] = rho1
            out.joints[sl, 1] = rho2
            out.lambda1[sl] = lam1
            out.lambda2[sl] = lam2
            out.det_a[sl] = det_a
            out.det_b[sl] = b1 * b2
            out.parallel_distance[sl] = np.abs(det_a) * (1.0 / length_sq)
            out.serial_distance[sl] = np.minimum(root1, root2) * (1.0 / length)
            status = out.status[sl]
            status[:] = PointStatus.OK
            in_range = (rho1 >= lo) & (rho1 <= hi) & (rho2 >= lo) & (rho2 <= hi)
            status[~in_range] = PointStatus.OUTSIDE_JOINT_RANGE
            status[in_range & ~(det_a * geom.assembly_mode > 0.0)] = \
                PointStatus.OTHER_ASSEMBLY_MODE
            # NaN roots compare False above, so they were marked out of range.
            status[np.isnan(root1) | np.isnan(root2)] = PointStatus.NO_IK_SOLUTION
            status[~(np.isfinite(x) & np.isfinite(y))] = PointStatus.NON_FINITE
    return out
