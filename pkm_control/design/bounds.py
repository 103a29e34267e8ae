"""The velocity amplification bounds over joint configurations (paper section 3.2).

The base of the design package: its error, its tolerances, lambda1 and
lambda2 at joint configurations rho (through the direct kinematics of
:mod:`pkm_control.kinematics`), the relative excess over the bounds
lambda_min < lambda < lambda_max, and where that excess peaks on the
joint box [0, Drho]^2.  Plain numpy, no ROS; lengths in m.
"""

from __future__ import annotations

import math

import numpy as np

from pkm_control import kinematics as kin
from pkm_control.kinematics import Geometry, PointStatus

__all__ = [
    'DESIGN_TOLERANCE', 'VERIFY_TOLERANCE', 'DesignError', 'check_bounds',
    'amplification_at_joints', 'bound_violation', 'box_edges', 'edge_point', 'edge_violation',
    'box_keeps_bounds',
]

# Relative tolerance on lambda within which the synthesis counts a bound as
# kept: L0 and Drho are root-found to ~1e-15, and on biglide2 lambda1 equals
# lambda_max along the whole diagonal rho1 = rho2 by construction.
DESIGN_TOLERANCE = 1e-12
# Tolerance of the inside checks (relative, of lambda and of L for joints).
VERIFY_TOLERANCE = 1e-9


class DesignError(ValueError):
    """The synthesis has no solution for these inputs; the message says why.

    Raised while a machine is being configured (bad inputs, or a
    specification no design satisfies), never per sample: callers show the
    message and refuse the configuration, as for a GeometryError.
    """


def check_bounds(lambda_min, lambda_max):
    """Raise DesignError unless 0 < lambda_min < 1 < lambda_max (finite)."""
    if not (math.isfinite(lambda_min) and math.isfinite(lambda_max)
            and 0.0 < lambda_min < 1.0 < lambda_max):
        raise DesignError(
            f'lambda bounds must satisfy 0 < lambda_min < 1 < lambda_max, got '
            f'lambda_min={lambda_min!r}, lambda_max={lambda_max!r}')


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


def box_edges(joint_range, samples):
    """Joint samples on the four edges of [0, D]^2 and their edge parameter."""
    t = np.linspace(0.0, joint_range, samples)
    zeros = np.zeros_like(t)
    full = np.full_like(t, joint_range)
    edges = [np.stack([zeros, t], 1), np.stack([t, zeros], 1),
             np.stack([full, t], 1), np.stack([t, full], 1)]
    return edges, t


def edge_point(edge, joint_range, s):
    """Joints at parameters ``s`` (m) along edge 0-3 of [0, D]^2 (as box_edges)."""
    if edge == 0:
        return np.stack([np.zeros_like(s), s], 1)
    if edge == 1:
        return np.stack([s, np.zeros_like(s)], 1)
    if edge == 2:
        return np.stack([np.full_like(s, joint_range), s], 1)
    return np.stack([s, np.full_like(s, joint_range)], 1)


def edge_violation(geom, joint_range, lambda_min, lambda_max, samples=65, levels=3):
    """Worst bound violation on the boundary of [0, D]^2, refined by zooming.

    Each edge's worst sample is refined in three zoom levels of 33 samples
    (the four edges in one vectorised call per level).

    :return: (violation, joints, upper) of the worst configuration found.
    """
    edges, t = box_edges(joint_range, samples)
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
        pts = np.concatenate([edge_point(e, joint_range, s[e]) for e in range(4)])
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
    return edge_violation(geom, geom.joint_range, lambda_min, lambda_max)[0] <= tolerance
