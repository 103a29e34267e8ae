"""The Cartesian workspace of a design: boundary, singularity margins, envelope.

Steps 3 and 5 of the section 3.2 procedure (see :mod:`pkm_control.design`).
The workspace W is the image of the joint box [0, Drho]^2 under the direct
kinematics in the geometry's assembly mode; its boundary is the image of
the box's edges.  The envelope is the bounding box of everything the
mechanism sweeps.  Plain numpy, no ROS; points in the base frame {b} (m).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from pkm_control import kinematics as kin
from pkm_control.design.bounds import amplification_at_joints, box_edges, edge_point
from pkm_control.kinematics import Geometry, PointStatus

__all__ = ['Envelope', 'workspace_boundary', 'polygon_area', 'singularity_margins',
           'isotropic_point', 'envelope']


@dataclasses.dataclass(frozen=True)
class Envelope:
    """Bounding box (base frame, m) of everything the mechanism sweeps."""

    x_min: float
    x_max: float
    y_min: float
    y_max: float

    @property
    def width(self) -> float:
        """Extent along the base x axis (m)."""
        return self.x_max - self.x_min

    @property
    def height(self) -> float:
        """Extent along the base y axis (m)."""
        return self.y_max - self.y_min

    @property
    def area(self) -> float:
        """Envelope surface (m^2)."""
        return self.width * self.height

    def scaled(self, factor: float) -> 'Envelope':
        """The envelope of the machine scaled by ``factor`` about the base origin."""
        return Envelope(self.x_min * factor, self.x_max * factor,
                        self.y_min * factor, self.y_max * factor)

    def to_dict(self) -> dict:
        """Plain data for JSON output (m, m^2)."""
        return {'x_min': self.x_min, 'x_max': self.x_max, 'y_min': self.y_min,
                'y_max': self.y_max, 'width': self.width, 'height': self.height,
                'area': self.area}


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


def polygon_area(points):
    """Area (m^2) of a closed polygon (N, 2), by the shoelace formula."""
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


def envelope(geom: Geometry, samples=257) -> Envelope:
    """Bounding box (base frame) of A, B, the rails out to C' and D', and W.

    W's extremes lie on its boundary (DK is a local diffeomorphism inside),
    so the box edges are sampled and each extreme refined by zooming.
    """
    d = geom.joint_range
    u = kin.rail_directions(geom)
    fixed = np.array([[0.0, 0.0], [geom.base_length, 0.0], d * u[0],
                      [geom.base_length + d * u[1][0], d * u[1][1]]])
    edges, t = box_edges(d, samples)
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
                    p, _ = kin.direct_kinematics(geom, edge_point(edge, d, s))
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
