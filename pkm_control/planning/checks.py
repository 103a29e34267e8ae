"""Input checks of a motion: points, frames, feed rate, start, segments.

Plain numpy, no ROS.  These run before any sample is taken; each failure
is a :class:`~pkm_control.planning.verdict.Verdict` with index -1 (0 for
the start) whose reason names the pose or the value.
"""

from __future__ import annotations

import math
from typing import NamedTuple, Optional

import numpy as np

from pkm_control.contract import GuardRequest
from pkm_control.outcome import CommonCode
from pkm_control.planning import geometry_kernels as kernels
from pkm_control.planning.codes import GuardCode
from pkm_control.planning.verdict import Verdict

__all__ = ['MIN_SEGMENT', 'as_point_list', 'reject', 'check_input', 'check_start',
           'resolve_frame', 'Segments', 'motion_segments']

# Segments shorter than this fraction of L are dropped as duplicate vertices.
MIN_SEGMENT = 1e-9


def as_point_list(values) -> Optional[np.ndarray]:
    """(N, 2) or (N, 3) float array (x, y[, z]), or None when a point has neither.

    Every point has the same number of coordinates.
    """
    if values is None:
        return None
    if isinstance(values, np.ndarray) and values.dtype.kind in 'fiu':
        array = values.astype(float)
        return array if array.ndim == 2 and array.shape[1] in (2, 3) else (
            np.empty((0, 2)) if array.size == 0 else None)
    try:
        array = np.array([[float(c) for c in point] for point in values], dtype=float)
    except (TypeError, ValueError):
        return None
    if array.ndim != 2 or array.shape[1] not in (2, 3):
        if array.size == 0:
            return np.empty((0, 2))
        return None
    return array


def _float(value):
    try:
        return float(value)
    except (TypeError, ValueError):
        return math.nan


def reject(code, reason, request, feed, **fields) -> Verdict:
    """A rejection of ``request`` at the requested ``feed`` (m/s, NaN if not a number)."""
    return Verdict(code, reason, request=request, feed_rate_requested=_float(feed), **fields)


def check_input(vertices, feed, request=GuardRequest.TOOL_PATH) -> Optional[Verdict]:
    """The checks that need no start: a rejection, or None.

    MISSING_COORDINATE, EMPTY_PATH, NON_FINITE (naming the pose) and
    INVALID_FEED_RATE, in this order.

    :param vertices: The poses (N, 2) in {w} (m), or None when a pose does
        not have two coordinates.
    :param feed: The requested tool speed (m/s), or one per segment (segment
        k ends at pose k), (N,).
    :param request: 'tool_target' or 'tool_path' (copied into the verdict).
    """
    if vertices is None:
        return reject(GuardCode.MISSING_COORDINATE, 'poses: every pose must have two '
                      'coordinates (x, y) or three (x, y, z)', request, feed)
    vertices = np.asarray(vertices, dtype=float)
    if vertices.size == 0:
        return reject(GuardCode.EMPTY_PATH, 'poses: the path has no poses', request, feed)
    if vertices.ndim != 2 or vertices.shape[1] not in (2, 3):
        return reject(GuardCode.MISSING_COORDINATE, f'poses: expected (x, y) or (x, y, z) per '
                      f'pose, got an '
                      f'array of shape {vertices.shape}', request, feed)
    bad = np.flatnonzero(~np.isfinite(vertices).all(axis=1))
    if len(bad):
        j = int(bad[0])
        what = 'target' if request == GuardRequest.TOOL_TARGET else f'pose {j}'
        return reject(CommonCode.NON_FINITE, f'{what}: coordinates {vertices[j].tolist()} are '
                      f'not finite', request, feed, segment=j, x=vertices[j, 0],
                      y=vertices[j, 1])
    if isinstance(feed, (list, tuple, np.ndarray)):
        return _check_feeds(feed, len(vertices), request)
    if not (isinstance(feed, (int, float)) and not isinstance(feed, bool)
            and math.isfinite(feed) and feed > 0.0):
        return reject(GuardCode.INVALID_FEED_RATE,
                      f'feed_rate must be a finite number > 0 m/s, got {feed!r}', request, feed)
    return None


def _check_feeds(feeds, count, request) -> Optional[Verdict]:
    """INVALID_FEED_RATE unless ``feeds`` has one finite feed > 0 per segment (pose)."""
    try:
        values = np.asarray(feeds, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        return reject(GuardCode.INVALID_FEED_RATE, f'feed_rate: per-segment feeds must be '
                      f'numbers (m/s), got {feeds!r}', request, math.nan)
    if len(values) != count:
        return reject(GuardCode.INVALID_FEED_RATE, f'feed_rate: {len(values)} per-segment '
                      f'feeds for {count} segments (one per pose)', request, math.nan)
    bad = np.flatnonzero(~(np.isfinite(values) & (values > 0.0)))
    if len(bad):
        j = int(bad[0])
        return reject(GuardCode.INVALID_FEED_RATE, f'feed_rate of segment {j} must be a finite '
                      f'number > 0 m/s, got {values[j]!r}', request, math.nan, segment=j)
    return None


def check_start(start, feed, request):
    """The start (2,) or (3,) in {w} (m) as an array, or a rejection.

    MISSING_COORDINATE or NON_FINITE.

    :return: (start, None) or (None, Verdict).
    """
    start_arr = as_point_list([start]) if start is not None else None
    if start_arr is None:
        return None, reject(GuardCode.MISSING_COORDINATE, 'start: the current tool position '
                            'must have two coordinates (x, y) or three (x, y, z)', request,
                            feed)
    if not np.isfinite(start_arr).all():
        return None, reject(CommonCode.NON_FINITE, f'start: the current tool position '
                            f'{start_arr[0].tolist()} is not finite', request, feed, index=0)
    return start_arr[0], None


def resolve_frame(points, frame_id: str, workpiece_frame: str, base_frame: str, work_area):
    """Points in the workpiece frame, or a rejection for an unknown frame.

    :param points: (N, 2) coordinates in frame ``frame_id`` (m).
    :param frame_id: The message's frame; '' means the workpiece frame.
    :param workpiece_frame: frame_id of {w}.
    :param base_frame: frame_id of {b}; points in it are transformed.
    :param work_area: The :class:`~pkm_control.kinematics.WorkArea` ({w} in {b}).
    :return: (points_w, None) or (None, Verdict with code UNKNOWN_FRAME).
    """
    if frame_id in ('', workpiece_frame):
        return np.asarray(points, dtype=float), None
    if frame_id == base_frame:
        return work_area.to_workpiece(np.asarray(points, dtype=float)), None
    return None, Verdict(GuardCode.UNKNOWN_FRAME,
                         f'frame_id {frame_id!r} is neither the workpiece frame '
                         f'{workpiece_frame!r} (or empty) nor the base frame {base_frame!r}')


class Segments(NamedTuple):
    """The motion's segments in {w} (m): starts and ends (n, 2), ending poses (n,)."""

    starts: np.ndarray
    ends: np.ndarray
    poses: np.ndarray


def motion_segments(start, vertices, min_length) -> Segments:
    """The segments start -> vertices[0] -> ..., dropping those not longer than ``min_length``."""
    start = np.asarray(start, dtype=float).reshape(2)
    vertices = np.ascontiguousarray(vertices, dtype=float).reshape(-1, 2)
    poses = np.flatnonzero(kernels.kept_vertices(start, vertices, float(min_length)))
    ends = vertices[poses]
    starts = np.empty_like(ends)
    if len(ends):
        starts[0] = start
        starts[1:] = ends[:-1]
    return Segments(starts, ends, poses.astype(np.int64))
