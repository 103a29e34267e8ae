"""The measures the guard bounds, per point: at check samples and at measured joints.

Plain numpy, no ROS.  Check samples keep their measures as the columns of
one (N, :data:`Column.COUNT`) array (gathering rows of one array is what
the certification does most), named by :class:`Column`.  A
:class:`ToolState` is the direct kinematics of measured joints and the
measures there (``tool_state`` and ``tool_state/metrics`` of ik_node).
"""

from __future__ import annotations

import dataclasses
import math
from typing import Optional, NamedTuple

import numpy as np

from pkm_control import kinematics as kin
from pkm_control.kinematics import PointStatus
from pkm_control.planning import geometry_kernels as kernels

__all__ = ['Column', 'evaluate_measures', 'SeenMeasures', 'seen_measures', 'ToolState',
           'tool_state']


class Column:
    """Columns of a measures array (N, COUNT), one row per point."""

    SERIAL = 0         # serial distance c = min_i |B_ii| / L
    PARALLEL = 1       # parallel distance |det A| / L^2
    LAMBDA1 = 2        # largest velocity amplification factor
    LAMBDA2 = 3        # smallest velocity amplification factor
    RHO1 = 4           # slider 1 position (m)
    RHO2 = 5           # slider 2 position (m)
    STATUS = 6         # PointStatus, as a float
    JOINTS = (RHO1, RHO2)
    COUNT = 7


_STATUS_CODES = np.array([PointStatus.OK, PointStatus.OUTSIDE_JOINT_RANGE,
                          PointStatus.OTHER_ASSEMBLY_MODE, PointStatus.NO_IK_SOLUTION,
                          PointStatus.NON_FINITE], dtype=float)


def evaluate_measures(geometry, work_area, points_w) -> np.ndarray:
    """The measures (N, Column.COUNT) at tool points ``points_w`` (N, 2) in {w} (m).

    :func:`pkm_control.kinematics.evaluate` of the points in {b}, one point
    at a time (:func:`~pkm_control.planning.geometry_kernels.measures`).
    """
    points_w = np.ascontiguousarray(points_w, dtype=float).reshape(-1, 2)
    origin = work_area.origin
    length = geometry.strut_length
    lo = -kin.JOINT_RANGE_TOLERANCE * length
    return kernels.measures(points_w, math.cos(work_area.angle), math.sin(work_area.angle),
                            float(origin[0]), float(origin[1]), kin.rail_directions(geometry),
                            float(geometry.base_length), float(length),
                            float(geometry.working_mode[0]), float(geometry.working_mode[1]),
                            float(geometry.assembly_mode), lo, geometry.joint_range - lo,
                            _STATUS_CODES)


class SeenMeasures(NamedTuple):
    """Extremes of the measures over check samples (the Verdict's fields of that name)."""

    lambda_min_seen: float
    lambda_max_seen: float
    parallel_distance_min: float
    serial_distance_min: float


def seen_measures(m) -> dict:
    """The :class:`SeenMeasures` of measures ``m`` as Verdict fields ({} if none is finite)."""
    ok = np.isfinite(m[:, Column.LAMBDA1]) & np.isfinite(m[:, Column.LAMBDA2])
    if not ok.any():
        return {}
    m = m[ok]
    return SeenMeasures(float(m[:, Column.LAMBDA2].min()), float(m[:, Column.LAMBDA1].max()),
                        float(m[:, Column.PARALLEL].min()),
                        float(m[:, Column.SERIAL].min()))._asdict()


@dataclasses.dataclass(frozen=True)
class ToolState:
    """Direct kinematics of measured joints and the measures there.

    ``status`` is a :class:`~pkm_control.kinematics.PointStatus`; the
    point and the measures are NaN when there is no DK solution.
    """

    status: int
    point: np.ndarray          # {w} (m)
    point_base: np.ndarray     # {b} (m)
    lambda1: float
    lambda2: float
    parallel_distance: float
    serial_distance: float
    in_work_area: bool
    z: Optional[float] = None  # the Z slide (m, = tool z in {w}); None on a machine without

    @property
    def point_3d(self) -> np.ndarray:
        """The tool point (x, y[, z]) in {w} (m): with z when the machine has the Z slide."""
        return self.point if self.z is None else np.append(self.point, self.z)


def tool_point(geometry, work_area, joints) -> np.ndarray:
    """:attr:`ToolState.point_3d` at ``joints`` (2,) or (3,) (m), without the measures.

    The same closed form as :func:`tool_state` in plain floats
    (:func:`~pkm_control.kinematics.direct_kinematics_point`; equal up to
    round-off, 1e-15 m) and the same rule: NaN x, y where the struts cannot
    close or a joint is not finite; a point outside the joint range is
    still its point.  For a caller that needs the point alone: a motion's
    start, on the path of every request, where numpy on one point costs
    some 0.2 ms and the measures more.
    """
    joints = [float(q) for q in np.asarray(joints, dtype=float).reshape(-1)]
    xb, yb = kin.direct_kinematics_point(geometry, joints[0], joints[1])
    if math.isfinite(xb) and math.isfinite(yb):
        # work_area.to_workpiece, on one point.
        c, s = math.cos(work_area.angle), math.sin(work_area.angle)
        x, y = xb - work_area.origin[0], yb - work_area.origin[1]
        point = [x * c + y * s, -x * s + y * c]
    else:
        point = [math.nan, math.nan]
    return np.array(point + joints[2:3])


def tool_state(geometry, work_area, joints) -> ToolState:
    """The :class:`ToolState` at joint positions ``joints`` (2,) or, with Z, (3,) (m)."""
    joints = np.asarray(joints, dtype=float).reshape(-1)
    z = float(joints[2]) if len(joints) == 3 else None
    joints = joints[:2]
    point_b, status = kin.direct_kinematics(geometry, joints)
    nan = math.nan
    if status not in (PointStatus.OK, PointStatus.OUTSIDE_JOINT_RANGE):
        return ToolState(int(status), np.full(2, nan), np.full(2, nan), nan, nan, nan, nan,
                         False, z)
    ev = kin.evaluate(geometry, point_b[None, :])
    point_w = work_area.to_workpiece(point_b)
    return ToolState(int(status), point_w, point_b, float(ev.lambda1[0]), float(ev.lambda2[0]),
                     float(ev.parallel_distance[0]), float(ev.serial_distance[0]),
                     bool(work_area.contains(point_w[None, :])[0]), z)
