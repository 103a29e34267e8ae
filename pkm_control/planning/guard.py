"""The guard: admit a tool target or a polyline tool path as a whole, or reject it.

Plain numpy and Ruckig, no ROS.  A motion is the straight move from the
current tool position (the *start*) to a target, or the polyline start ->
pose 0 -> pose 1 -> ...; segment k ends at path pose k (a target is
segment 0).  Everything here is in the workpiece frame {w} of the
machine's :class:`~pkm_control.kinematics.WorkArea` unless said otherwise.

:meth:`Guard.plan` checks the whole motion before anything may move and
either rejects it with a :class:`~pkm_control.planning.verdict.Verdict`
carrying a stable code (:class:`~pkm_control.planning.codes.GuardCode`),
a reason naming the quantity and its bound, and the first offending
sample; or admits it and returns the time-parameterised joint trajectory
(:class:`~pkm_control.planning.verdict.JointSamples`: times, slider
positions and velocities).  Errors are values: nothing here raises on bad
input.  The Guard coordinates one module per job:

1. :mod:`~pkm_control.planning.checks`: the input (points, feed, start)
   and the segments;
2. :mod:`~pkm_control.planning.blending`: the executed path;
3. :mod:`~pkm_control.planning.certify`: sampling and certification of
   the bounds between samples (the derivation is there);
4. :mod:`~pkm_control.planning.profiles` and
   :mod:`~pkm_control.planning.timing`: zones, Ruckig profiles and the
   time scaling into the joint limits;
5. :mod:`~pkm_control.planning.setpoints`: setpoints whose interpolation
   stays within ``chord_tolerance`` of the path and in the joint range.

Blending: with ``blend_tolerance`` = 0 (the default) the tool stops
exactly at every vertex.  With ``blend_tolerance`` > 0 every corner
turning by at most ``blend_max_angle`` is replaced by a G2 blend curve that
stays within ``blend_tolerance`` of the corner and of the polyline and
uses at most half of each adjacent segment; collinear vertices need none;
sharper corners and the end of the path stay exact stops.  The verdict's
``index`` counts samples along the executed path and ``segment`` names the
pose whose vertex (a blend) or incoming segment (a line) holds the offender.
"""

from __future__ import annotations

from typing import Optional

import numpy as np

from pkm_control.contract import GuardRequest
from pkm_control.outcome import CommonCode
from pkm_control.planning.blending import blend_polyline
from pkm_control.planning.certify import Certifier
from pkm_control.planning.checks import (MIN_SEGMENT, as_point_list, check_input, check_start,
                                         motion_segments, reject)
from pkm_control.planning.codes import GuardCode
from pkm_control.planning.config import GuardConfig
from pkm_control.planning.measures import ToolState, seen_measures, tool_state
from pkm_control.planning.profiles import TimingError
from pkm_control.planning.setpoints import SetpointPlacer
from pkm_control.planning.timing import Timer
from pkm_control.planning.verdict import Verdict

__all__ = ['Guard']


class Guard:
    """Checks and times motions of one machine.

    :param machine: A :class:`~pkm_control.machine.Machine` (geometry and work area).
    :param config: The :class:`~pkm_control.planning.config.GuardConfig`.
    """

    def __init__(self, machine, config: GuardConfig):
        self.machine = machine
        self.config = config
        self.geometry = machine.geometry
        self.work_area = machine.work_area
        self.certifier = Certifier(config, self.geometry, self.work_area)
        self.timer = Timer(config, self.geometry, self.work_area)
        self.setpoints = SetpointPlacer(config, self.geometry, self.work_area)

    def warm_up(self) -> Verdict:
        """Plan a short blended zigzag at the work area's centre once, and forget it.

        The geometry kernels (:mod:`~pkm_control.planning.geometry_kernels`)
        compile on their first call, or load from numba's disk cache: a few
        tenths of a second once per process.  A node calls this at start-up
        so that its first request does not pay for it.

        :return: The zigzag's :class:`Verdict` (whatever it is: only the
            calls matter).
        """
        w, h = self.work_area.width, self.work_area.height
        step = 1e-3 * min(w, h)
        # Turns of 33 deg (blended, below blend_max_angle's default) and an end stop.
        zigzag = np.array([[0.5 * w + k * step, 0.5 * h + 0.3 * (k % 2) * step]
                           for k in range(1, 6)])
        blended = Guard(self.machine, self.config.replace(blend_tolerance=0.1 * step))
        return blended.plan([0.5 * w, 0.5 * h], zigzag)

    def tool_state(self, joints) -> ToolState:
        """Direct kinematics of slider positions ``joints`` (2,) (m) and the measures there."""
        return tool_state(self.geometry, self.work_area, joints)

    def plan_target(self, start, target, feed_rate: Optional[float] = None) -> Verdict:
        """Check and time the straight move from ``start`` to ``target`` ({w}, m)."""
        target = as_point_list([target]) if target is not None else None
        return self.plan(start, target, feed_rate, request=GuardRequest.TOOL_TARGET)

    def plan_path(self, start, poses, feed_rate: Optional[float] = None) -> Verdict:
        """Check and time the polyline start -> poses[0] -> poses[1] ... ({w}, m)."""
        return self.plan(start, as_point_list(poses), feed_rate, request=GuardRequest.TOOL_PATH)

    def check_work_area(self) -> Verdict:
        """Check (without timing) the work area's perimeter and both diagonals.

        The reachable workspace is the image of the joint box, a region
        without holes, so a rectangle whose boundary is admitted lies in it;
        the diagonals are checked as well.  Used by the node at start-up and
        before a geometry change.

        :return: A :class:`Verdict` with request 'work_area' (OK: no trajectory).
        """
        w, h = self.work_area.width, self.work_area.height
        loop = [[w, 0.0], [w, h], [0.0, h], [0.0, 0.0], [w, h], [0.0, h], [w, 0.0]]
        return self.plan([0.0, 0.0], as_point_list(loop), request=GuardRequest.WORK_AREA,
                         timed=False, blend=False)

    def check_input(self, vertices, feed_rate=None,
                    request=GuardRequest.TOOL_PATH) -> Optional[Verdict]:
        """The input checks alone (no start needed): a rejection, or None.

        MISSING_COORDINATE, EMPTY_PATH, NON_FINITE (naming the pose) and
        INVALID_FEED_RATE, in this order; ``feed_rate`` None means
        ``config.feed_rate``.
        """
        feed = self.config.feed_rate if feed_rate is None else feed_rate
        return check_input(vertices, feed, request)

    def _far_outside(self, vertices, request, feed) -> Optional[Verdict]:
        """OUTSIDE_WORK_AREA for the first pose beyond the blend tolerance outside the area.

        Asked when a motion is too long to sample, which is usually one to
        such a pose; None if there is none.  The executed path passes within
        ``blend_tolerance`` of every vertex, so such a pose takes it outside
        the (convex) area, wherever sampling would have found it first.
        """
        w, h = self.work_area.width, self.work_area.height
        poses = np.asarray(vertices, dtype=float)
        outside = np.maximum.reduce([-poses[:, 0], poses[:, 0] - w, -poses[:, 1],
                                     poses[:, 1] - h])
        bad = np.flatnonzero(outside > self.config.blend_tolerance)
        if not len(bad):
            return None
        j = int(bad[0])
        x, y = (float(v) for v in poses[j, :2])
        what = 'the target' if request == GuardRequest.TOOL_TARGET else f'pose {j}'
        return reject(GuardCode.OUTSIDE_WORK_AREA,
                      f'{what} ({x:.6g}, {y:.6g}) m is outside the work area [0, {w:.6f}] x '
                      f'[0, {h:.6f}] m (by {float(outside[j]):.4g} m)', request, feed, segment=j,
                      x=x, y=y)

    def plan(self, start, vertices, feed_rate=None, request=GuardRequest.TOOL_PATH,
             timed: bool = True, blend: bool = True) -> Verdict:
        """Check the motion as a whole; time it if it is admitted.

        :param start: The current tool point (2,) in {w} (m).
        :param vertices: The poses (N, 2) in {w} (m).
        :param feed_rate: Tool speed (m/s); None means ``config.feed_rate``.
        :param request: 'tool_target' or 'tool_path' (copied into the verdict).
        :param timed: False to check only (an admitted verdict then has no
            trajectory).
        :param blend: False to check the polyline itself (exact stops)
            whatever ``config.blend_tolerance`` says.
        :return: A :class:`Verdict`; ``verdict.trajectory`` when admitted.
        """
        cfg = self.config
        feed = cfg.feed_rate if feed_rate is None else feed_rate
        vertices = as_point_list(vertices)
        rejected = check_input(vertices, feed, request)
        if rejected is not None:
            return rejected
        start, rejected = check_start(start, feed, request)
        if rejected is not None:
            return rejected
        feed = float(feed)

        min_length = MIN_SEGMENT * self.geometry.strut_length
        segments = motion_segments(start, vertices, min_length)
        if len(segments.poses) == 0:
            what = 'the target is' if request == GuardRequest.TOOL_TARGET else 'every pose is'
            return reject(GuardCode.DEGENERATE_PATH,
                          f'{what} at the start ({start[0]:.6f}, {start[1]:.6f}) m '
                          f'(within {min_length:.1e} m): nothing to move', request, feed)
        path = blend_polyline(*segments, cfg.blend_tolerance if blend else 0.0,
                              cfg.blend_max_angle)
        del segments  # what follows needs the path only (memory of a long program)

        # Counted in floats first: a path to (1e300, 1e300) needs more samples
        # than an int64 holds (the cast would wrap negative), or infinitely many.
        with np.errstate(over='ignore'):
            per_piece_count = np.maximum(1.0, np.ceil(path.lengths / cfg.sample_spacing))
        total_count = 1.0 + float(per_piece_count.sum())
        if not total_count <= cfg.max_samples:
            far = self._far_outside(vertices, request, feed)
            if far is not None:
                return far
            return reject(GuardCode.TOO_MANY_SAMPLES,
                          f'the motion ({path.total_length:.4g} m) needs {total_count:.4g} check '
                          f'samples at sample_spacing {cfg.sample_spacing} m, more than '
                          f'max_samples {cfg.max_samples}', request, feed,
                          path_length=path.total_length)
        per_piece = per_piece_count.astype(np.int64)
        total = int(total_count)

        offence, measures = self.certifier.check(path, per_piece)
        last = len(measures) if offence is None else offence.index + 1
        common = dict(path_length=path.total_length, check_samples=total,
                      blended_corners=path.blend_count, exact_stops=path.stop_count,
                      **seen_measures(measures[:last]))
        del measures  # (N, 7): not needed for the timing
        if offence is not None:
            return reject(offence.code, offence.reason, request, feed, index=offence.index,
                          segment=int(path.poses[offence.piece]), x=float(offence.point[0]),
                          y=float(offence.point[1]), **common)
        if not timed:
            return Verdict(CommonCode.OK, f'admitted ({total} samples checked, not timed)',
                           request=request, feed_rate_requested=feed, **common)
        try:
            timed_path = self.timer.time(path, feed)
            samples, chord_error = self.setpoints.place(path, timed_path)
        except TimingError as error:
            return reject(error.code, str(error), request, feed, **common)
        summary = self.timer.summary(path, feed, timed_path, samples)
        return Verdict(CommonCode.OK, summary.message, request=request,
                       feed_rate=summary.feed_used, feed_rate_requested=feed,
                       feed_limited=summary.feed_limited, limiting=summary.limiting,
                       peak_speed=summary.peak_speed, duration=float(samples.times[-1]),
                       chord_error_max=chord_error, trajectory=samples, **common)
