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

The Z slide (a machine whose :class:`GuardConfig` has ``z_range``): poses
are (x, y, z), the planar checks run on the xy projection, z is carried
along it (:mod:`~pkm_control.planning.zaxis`: linear in the xy arc length
on lines, a C2 quintic on same-slope blends certified in 3D, a pure Z
move between stops where a segment has no xy length), the feed is the 3D
speed and the Z limits join the sliders'; the setpoints carry three joints.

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

import dataclasses
import math
from typing import Optional

import numpy as np

from pkm_control.contract import GuardRequest
from pkm_control.kinematics import JOINT_RANGE_TOLERANCE
from pkm_control.outcome import CommonCode
from pkm_control.planning import geometry_kernels
from pkm_control.planning.blending import BLEND, blend_polyline
from pkm_control.planning.certify import SAMPLE_CODES, Certifier
from pkm_control.planning.checks import (MIN_SEGMENT, as_point_list, check_input, check_start,
                                         motion_segments, reject)
from pkm_control.planning.codes import GuardCode
from pkm_control.planning.config import GuardConfig
from pkm_control.planning.measures import (Column, ToolState, seen_measures, tool_point,
                                           tool_state)
from pkm_control.planning.profiles import TimingError
from pkm_control.planning.setpoints import TIME_QUANTUM, SetpointPlacer
from pkm_control.planning.stretches import MotionStream, Stretches
from pkm_control.planning.timing import Timer
from pkm_control.planning.verdict import JointSamples, Verdict
from pkm_control.planning.zaxis import (blend_deviations, forced_stops, segment_slopes, z_move,
                                        z_path)

__all__ = ['Guard', 'BLEND_SHRINK', 'STOP_SAMPLES']

# What timing one stretch between exact stops costs, in check samples
# (counted against max_samples before the timing runs).
STOP_SAMPLES = 32
# With stream=True a run of more than this many times config.stretch_pieces
# pieces is timed in stretches (shorter ones are timed whole: a stretch or two).
STREAM_FACTOR = 3
# The xy blend tolerance, as fractions of blend_tolerance, tried in turn on
# a run whose sloped blends pass blend_tolerance in 3D (Guard._executed).
BLEND_SHRINK = (1.0, 0.95, 0.8)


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

    def tool_point(self, joints) -> np.ndarray:
        """The tool point (x, y[, z]) in {w} (m) at ``joints``: :meth:`tool_state`, no measures."""
        return tool_point(self.geometry, self.work_area, joints)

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

    def _far_outside(self, vertices, request, feed, poses=None) -> Optional[Verdict]:
        """OUTSIDE_WORK_AREA for the first pose beyond the blend tolerance outside the area.

        Asked when a motion is too long to sample, which is usually one to
        such a pose; None if there is none.  ``poses`` names the vertices as
        in :meth:`_plan_run`.  The executed path passes within
        ``blend_tolerance`` of every vertex, so such a pose takes it outside
        the (convex) area, wherever sampling would have found it first.
        """
        w, h = self.work_area.width, self.work_area.height
        points = np.asarray(vertices, dtype=float)
        names = None if poses is None else np.asarray(poses)
        outside = np.maximum.reduce([-points[:, 0], points[:, 0] - w, -points[:, 1],
                                     points[:, 1] - h])
        bad = np.flatnonzero(outside > self.config.blend_tolerance)
        if not len(bad):
            return None
        k = int(bad[0])
        j = k if names is None else int(names[k])
        x, y = (float(v) for v in points[k, :2])
        what = 'the target' if request == GuardRequest.TOOL_TARGET else f'pose {j}'
        return reject(GuardCode.OUTSIDE_WORK_AREA,
                      f'{what} ({x:.6g}, {y:.6g}) m is outside the work area [0, {w:.6f}] x '
                      f'[0, {h:.6f}] m (by {float(outside[k]):.4g} m)', request, feed, segment=j,
                      x=x, y=y)

    def plan(self, start, vertices, feed_rate=None, request=GuardRequest.TOOL_PATH,
             timed: bool = True, blend: bool = True, stream: bool = False) -> Verdict:
        """Check the motion as a whole; time it if it is admitted.

        :param start: The current tool point (2,) or (3,) (x, y[, z]) in {w} (m).
        :param vertices: The poses (N, 2) or (N, 3) in {w} (m).  On a machine
            with the Z slide (``config.z_range``) z is the tool z (a 2D pose or
            start has the start's z, a 2D start z = 0) and the setpoints carry
            three joints; without it a z other than 0 is refused
            (Z_NOT_AVAILABLE).
        :param feed_rate: Tool speed (m/s), the 3D speed with Z; None means
            ``config.feed_rate``.  Or one feed per segment (N,) (segment k
            ends at pose k; a part program's F words): each is its segment's
            speed limit (a blend's the lower of its two), the verdict's
            ``feed_rate_requested`` the largest.
        :param request: 'tool_target' or 'tool_path' (copied into the verdict).
        :param timed: False to check only (an admitted verdict then has no
            trajectory).
        :param blend: False to check the polyline itself (exact stops)
            whatever ``config.blend_tolerance`` says.
        :param stream: True to take a long motion in chunks: a run of more
            than 3 x ``config.stretch_pieces`` pieces is certified whole and
            timed a stretch at a time (:mod:`~pkm_control.planning.stretches`);
            ``verdict.trajectory`` is then the first chunk and
            ``verdict.stream`` gives the rest, and the duration, feed and
            peak speed are left unknown (NaN) until it is timed.
        :return: A :class:`Verdict`; ``verdict.trajectory`` when admitted.
        """
        cfg = self.config
        feed = cfg.feed_rate if feed_rate is None else feed_rate
        vertices = as_point_list(vertices)
        rejected = check_input(vertices, feed, request)
        if rejected is not None:
            return rejected
        feeds = None
        if isinstance(feed, (list, tuple, np.ndarray)):
            feeds = np.asarray(feed, dtype=float).reshape(-1)
            feed = float(feeds.max())
        start, rejected = check_start(start, feed, request)
        if rejected is not None:
            return rejected
        feed = float(feed)
        if cfg.z_range is None:
            rejected = _no_z(start, vertices, request, feed)
            if rejected is not None:
                return rejected
            return self._plan_run(start[:2], vertices[:, :2], feed, request, timed, blend,
                                  feeds=feeds, stream=stream)
        return self._plan_z(start, vertices, feed, request, timed, blend, feeds, stream)

    # ------------------------------------------------------------ with the Z slide
    def _plan_z(self, start, vertices, feed, request, timed, blend, feeds=None,
                stream=False) -> Verdict:
        """:meth:`plan` on a machine with the Z slide: planar runs and pure Z moves."""
        cfg = self.config
        z_min, z_max = cfg.z_range
        z0 = float(start[2]) if len(start) == 3 else 0.0
        start = np.array([start[0], start[1], z0])
        if vertices.shape[1] == 2:
            vertices = np.column_stack([vertices, np.full(len(vertices), z0)])
        if not z_min <= z0 <= z_max:
            bound = 'z_min' if z0 < z_min else 'z_max'
            return reject(GuardCode.OUTSIDE_Z_RANGE,
                          f'start: the current tool z {z0:.6f} m is outside z_range '
                          f'[{z_min:.6f}, {z_max:.6f}] m ({bound})', request, feed, index=0,
                          x=float(start[0]), y=float(start[1]))
        outside = np.flatnonzero((vertices[:, 2] < z_min) | (vertices[:, 2] > z_max))
        if len(outside):
            j = int(outside[0])
            z = float(vertices[j, 2])
            bound = f'z_min {z_min:.6f}' if z < z_min else f'z_max {z_max:.6f}'
            what = 'target' if request == GuardRequest.TOOL_TARGET else f'pose {j}'
            return reject(GuardCode.OUTSIDE_Z_RANGE,
                          f'{what}: z = {z:.6f} m is outside z_range [{z_min:.6f}, '
                          f'{z_max:.6f}] m (beyond {bound} m)', request, feed, segment=j,
                          x=float(vertices[j, 0]), y=float(vertices[j, 1]))
        min_length = MIN_SEGMENT * self.geometry.strut_length
        keep = np.flatnonzero(geometry_kernels.kept_vertices_3d(
            start, np.ascontiguousarray(vertices), float(min_length)))
        if not len(keep):
            what = 'the target is' if request == GuardRequest.TOOL_TARGET else 'every pose is'
            return reject(GuardCode.DEGENERATE_PATH,
                          f'{what} at the start ({start[0]:.6f}, {start[1]:.6f}, '
                          f'{start[2]:.6f}) m (within {min_length:.1e} m): nothing to move',
                          request, feed)
        ends = vertices[keep]
        if feeds is not None:
            feeds = feeds[keep]
        starts = np.vstack([start[None, :], ends[:-1]])
        xy_length = np.hypot(*(ends[:, :2] - starts[:, :2]).T)
        plunge = xy_length <= min_length
        # Parts: runs of planar segments, and pure Z moves one by one.
        edges = np.flatnonzero(np.diff(plunge.astype(np.int8)) != 0) + 1
        bounds = np.concatenate([[0], edges, [len(ends)]])
        parts = []
        for a, b in zip(bounds[:-1], bounds[1:]):
            if plunge[a]:
                parts.extend(('z', k, k + 1) for k in range(a, b))
            else:
                parts.append(('xy', a, b))
        if len(parts) == 1 and parts[0][0] == 'xy':
            return self._plan_run(start, ends, feed, request, timed, blend, poses=keep,
                                  feeds=feeds, stream=stream)
        return self._plan_parts(parts, starts, ends, keep, feed, request, timed, blend, feeds,
                                stream)

    def _plan_parts(self, parts, starts, ends, poses, feed, request, timed, blend,
                    feeds=None, stream=False) -> Verdict:
        """A motion with pure Z moves: each part planned, the verdicts joined."""
        verdicts = []
        offset = 0  # check samples before the part (its sample 0 is the last one before)
        for kind, a, b in parts:
            if kind == 'xy':
                verdict = self._plan_run(starts[a], ends[a:b], feed, request, timed, blend,
                                         poses=poses[a:b],
                                         feeds=None if feeds is None else feeds[a:b],
                                         stream=stream)
                if not verdict.accepted:
                    if verdict.index > 0:
                        verdict = dataclasses.replace(verdict, index=verdict.index + offset)
                    return verdict
                offset += verdict.check_samples - 1
            else:
                verdict = self._z_move(starts[a], ends[a], int(poses[a]),
                                       feed if feeds is None else float(feeds[a]), request,
                                       timed, offset)
                if not verdict.accepted:
                    return verdict
            verdicts.append(verdict)
        return _joined(verdicts, request, feed, timed, feeds is not None,
                       self.config.stretch_pieces)

    def _z_move(self, start, end, pose, feed, request, timed, index) -> Verdict:
        """A pure Z move start -> end (3,) at rest at both ends (a plunge or a retract)."""
        point = start[None, :2]
        m = self.certifier.measures(point)
        code = self.certifier.sample_codes(point, m)[0]
        common = dict(path_length=float(abs(end[2] - start[2])), check_samples=1,
                      exact_stops=1, **seen_measures(m))
        if code:
            offence = self.certifier.offences.at_sample(SAMPLE_CODES[code - 1], index, 0,
                                                        point[0], m[0], _PosePath(pose))
            return reject(offence.code, f'Z move to pose {pose}: {offence.reason}', request,
                          feed, index=index, segment=pose, x=float(start[0]),
                          y=float(start[1]), **common)
        if not timed:
            return Verdict(CommonCode.OK, 'admitted (Z move, not timed)', request=request,
                           feed_rate_requested=feed, **common)
        duration = z_move(start[2], end[2], feed, self.config)
        duration = math.ceil(duration * (1.0 + 1e-9) / TIME_QUANTUM) * TIME_QUANTUM
        rho = np.array([m[0, Column.RHO1], m[0, Column.RHO2]])
        positions = np.array([[*rho, start[2]], [*rho, end[2]]])
        zero = np.zeros((2, 3))
        samples = JointSamples(np.array([0.0, duration]), positions, zero, zero.copy(),
                               np.array([start, end], dtype=float), np.array([pose, pose]))
        return Verdict(CommonCode.OK, f'Z move {start[2]:.6f} -> {end[2]:.6f} m in '
                       f'{duration:.3f} s', request=request, feed_rate=feed,
                       feed_rate_requested=feed, peak_speed=0.0, duration=duration,
                       chord_error_max=0.0, trajectory=samples, **common)

    # ------------------------------------------------------------ one planar run
    def _plan_run(self, start, vertices, feed, request, timed, blend, poses=None,
                  feeds=None, stream=False) -> Verdict:
        """A motion whose every segment has xy length: (N, 2) planar, or (N, 3) with Z.

        :param start: (2,) or, with Z, (3,) in {w} (m).
        :param poses: The vertices' pose indices (default 0..N-1): a run of
            a longer motion names its poses as the motion does.
        :param feeds: Per vertex, its segment's feed (m/s), or None: ``feed`` throughout.
        """
        cfg = self.config
        with_z = cfg.z_range is not None
        z_start = float(start[2]) if len(start) == 3 else 0.0
        if with_z and vertices.shape[1] == 2:
            vertices = np.column_stack([vertices, np.full(len(vertices), z_start)])
        min_length = MIN_SEGMENT * self.geometry.strut_length
        segments = motion_segments(start[:2], vertices[:, :2], min_length)
        if len(segments.poses) == 0:
            what = 'the target is' if request == GuardRequest.TOOL_TARGET else 'every pose is'
            return reject(GuardCode.DEGENERATE_PATH,
                          f'{what} at the start ({start[0]:.6f}, {start[1]:.6f}) m '
                          f'(within {min_length:.1e} m): nothing to move', request, feed)
        zinfo = None
        if with_z:
            seg_z_end = vertices[segments.poses, 2]
            seg_z = np.concatenate([[z_start], seg_z_end[:-1]])
            lengths = np.hypot(*(segments.ends - segments.starts).T)
            zinfo = (seg_z, seg_z_end, segment_slopes(lengths, seg_z_end - seg_z))
        seg_feeds = None if feeds is None else feeds[segments.poses]
        if poses is not None:
            segments = segments._replace(poses=np.asarray(poses)[segments.poses])
        path, zp = self._executed(segments, zinfo, blend)
        piece_feed = feed if seg_feeds is None else _piece_feeds(path, segments.poses,
                                                                 seg_feeds)
        del segments  # what follows needs the path only (memory of a long program)

        # Counted in floats first: a path to (1e300, 1e300) needs more samples
        # than an int64 holds (the cast would wrap negative), or infinitely many.
        with np.errstate(over='ignore'):
            per_piece_count = np.maximum(1.0, np.ceil(path.lengths / cfg.sample_spacing))
        total_count = 1.0 + float(per_piece_count.sum())
        if not total_count <= cfg.max_samples:
            far = self._far_outside(vertices, request, feed, poses)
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
        length = path.total_length if zp is None else float(np.hypot(
            path.lengths, zp.coeffs[:, 1:].sum(axis=1)).sum())
        common = dict(path_length=length, check_samples=total,
                      blended_corners=path.blend_count, exact_stops=path.stop_count,
                      **seen_measures(measures[:last]))
        del measures  # (N, 7): not needed for the timing
        if offence is not None:
            return reject(offence.code, offence.reason, request, feed, index=offence.index,
                          segment=int(path.poses[offence.piece]), x=float(offence.point[0]),
                          y=float(offence.point[1]), **common)
        if zp is not None:
            rejected = self._z_range_of(path, zp, request, feed, common)
            if rejected is not None:
                return rejected
        if not timed:
            return Verdict(CommonCode.OK, f'admitted ({total} samples checked, not timed)',
                           request=request, feed_rate_requested=feed, **common)
        # The timing's work, refused before it is done: a jerk-limited
        # profile and its phase grid per stretch between exact stops cost
        # about as much as STOP_SAMPLES check samples (~40 us on a loaded
        # core: 10^5 exact stops took 7 s), counted with the grid against
        # max_samples; and every piece ends on a setpoint.
        stop_work = total + STOP_SAMPLES * path.stop_count
        if stop_work > cfg.max_samples:
            return reject(GuardCode.TOO_MANY_SAMPLES,
                          f'timing the motion\'s {path.stop_count} exact stops counts as '
                          f'{STOP_SAMPLES} check samples each: {stop_work} with its {total} '
                          f'check samples, more than max_samples {cfg.max_samples}', request,
                          feed, **common)
        stretch = cfg.stretch_pieces
        if stream and stretch and path.count > STREAM_FACTOR * stretch:
            return self._streamed(path, piece_feed, zp, request, feed, common)
        if path.count + 1 > cfg.max_setpoints:
            return reject(GuardCode.TOO_MANY_SAMPLES,
                          f'the trajectory needs at least {path.count + 1} setpoints (one at '
                          f'the end of each of its {path.count} pieces), more than '
                          f'max_setpoints {cfg.max_setpoints}', request, feed, **common)
        try:
            # The whole run as one stretch (it ends at rest): timed, placed,
            # and timed again without the held pieces' caps where their
            # setpoints cannot be placed.
            whole = next(Stretches(self.timer, self.setpoints, path, piece_feed, zp,
                                   stretch_pieces=path.count))
        except TimingError as error:
            where = {} if error.segment < 0 else {'segment': error.segment}
            return reject(error.code, str(error), request, feed, **{**common, **where})
        timed_path, samples, chord_error = whole.timed, whole.samples, whole.chord_error
        summary = self.timer.summary(path, piece_feed, timed_path, samples)
        return Verdict(CommonCode.OK, summary.message, request=request,
                       feed_rate=summary.feed_used, feed_rate_requested=feed,
                       feed_limited=summary.feed_limited, limiting=summary.limiting,
                       peak_speed=summary.peak_speed, duration=float(samples.times[-1]),
                       chord_error_max=chord_error, trajectory=samples, **common)

    def _streamed(self, path, piece_feed, zp, request, feed, common) -> Verdict:
        """A certified run timed in stretches: the verdict with its first chunk and the rest."""
        stretch = self.config.stretch_pieces
        stream = MotionStream([Stretches(self.timer, self.setpoints, path, piece_feed, zp,
                                         stretch, max(1, stretch // 4))])
        try:
            first = stream.next_chunk()
        except TimingError as error:
            where = {} if error.segment < 0 else {'segment': error.segment}
            return reject(error.code, str(error), request, feed, **{**common, **where})
        message = _stream_reason(stretch, f'{path.total_length:.6f} m in {path.count} pieces',
                                 first)
        return Verdict(CommonCode.OK, message, request=request, feed_rate_requested=feed,
                       chord_error_max=stream.chord_error_max, trajectory=first,
                       stream=None if stream.done else stream, **common)

    def _executed(self, segments, zinfo, blend):
        """The executed path of a run and z along it (None without the Z slide).

        With Z: a vertex where the slope dz/ds_xy changes is a stop.  A
        sloped blend's 3D deviation bound adds z's to the planar one, which
        the blending puts at blend_tolerance: a run with a sloped vertex is
        blended in xy within BLEND_SHRINK[1] times the tolerance (one
        without, within the tolerance itself); when a sloped blend passes
        blend_tolerance in 3D, the run is blended again within the next
        fraction, and the sloped blends still beyond it after the last
        become stops.
        """
        cfg = self.config
        tolerance = cfg.blend_tolerance if blend else 0.0
        if zinfo is None:
            return blend_polyline(*segments, tolerance, cfg.blend_max_angle), None
        seg_z, seg_z_end, slopes = zinfo
        stops = forced_stops(slopes)
        # A sloped blend at the full xy tolerance has no room left for z: start lower.
        shrinks = BLEND_SHRINK[1:] if (slopes[1:][~stops] != 0.0).any() else BLEND_SHRINK
        for rounds in range(len(shrinks) + 1):
            shrink = shrinks[min(rounds, len(shrinks) - 1)]
            path = blend_polyline(*segments, tolerance * shrink, cfg.blend_max_angle, stops)
            zp = z_path(path, segments.starts, segments.poses, seg_z, slopes)
            if not path.blend_count or rounds == len(shrinks):
                break
            blends, deviation = blend_deviations(path, zp, segments.starts, segments.ends,
                                                 seg_z, seg_z_end, segments.poses, tolerance)
            over = deviation > tolerance
            if not over.any():
                break
            if rounds == len(shrinks) - 1:
                stops[np.searchsorted(segments.poses, path.poses[blends[over]])] = True
        return path, zp

    def _z_range_of(self, path, zp, request, feed, common) -> Optional[Verdict]:
        """OUTSIDE_Z_RANGE when z on a piece (a blend's quintic) leaves z_range."""
        z_min, z_max = self.config.z_range
        tol = JOINT_RANGE_TOLERANCE * (z_max - z_min)  # round-off, as in the setpoints
        bad = np.flatnonzero((zp.low < z_min - tol) | (zp.high > z_max + tol))
        if not len(bad):
            return None
        k = int(bad[0])
        low = zp.low[k] < z_min
        value, bound = (zp.low[k], f'z_min {z_min:.6f}') if low else (zp.high[k],
                                                                      f'z_max {z_max:.6f}')
        return reject(GuardCode.OUTSIDE_Z_RANGE,
                      f'segment {path.poses[k]}: the executed z reaches {value:.6f} m between '
                      f'the poses (a blend), beyond {bound} m of z_range', request, feed,
                      segment=int(path.poses[k]), x=float(path.starts[k, 0]),
                      y=float(path.starts[k, 1]), **common)


class _PosePath:
    """What OffenceWriter needs of a path to name the pose of a Z move."""

    def __init__(self, pose):
        self.poses = np.array([pose])


def _piece_feeds(path, seg_poses, seg_feeds) -> np.ndarray:
    """Per piece of ``path``, its segment's feed; a blend's the lower of its two segments'."""
    k = np.searchsorted(seg_poses, path.poses)
    after = np.minimum(k + 1, len(seg_feeds) - 1)
    return np.where(path.kind == BLEND, np.minimum(seg_feeds[k], seg_feeds[after]),
                    seg_feeds[k])


def _no_z(start, vertices, request, feed) -> Optional[Verdict]:
    """Z_NOT_AVAILABLE for a z other than 0 on a machine without the Z slide."""
    if len(start) == 3 and start[2] != 0.0:
        return reject(GuardCode.Z_NOT_AVAILABLE, f'start: z = {start[2]:.6f} m, but this '
                      f'machine has no Z slide (z must be 0)', request, feed, index=0)
    if vertices.shape[1] == 3:
        bad = np.flatnonzero(vertices[:, 2] != 0.0)
        if len(bad):
            j = int(bad[0])
            what = 'target' if request == GuardRequest.TOOL_TARGET else f'pose {j}'
            return reject(GuardCode.Z_NOT_AVAILABLE,
                          f'{what}: z = {vertices[j, 2]:.6f} m, but this machine has no Z '
                          f'slide (z must be 0)', request, feed, segment=j,
                          x=float(vertices[j, 0]), y=float(vertices[j, 1]))
    return None


def _joined(verdicts, request, feed, timed, per_segment=False, stretch_pieces=0) -> Verdict:
    """One verdict of the parts of a motion, one after the other (all admitted)."""
    def extreme(name, pick):
        values = [getattr(v, name) for v in verdicts if not math.isnan(getattr(v, name))]
        return pick(values) if values else math.nan
    common = dict(
        request=request, feed_rate_requested=feed,
        path_length=float(sum(v.path_length for v in verdicts)),
        check_samples=1 + sum(v.check_samples - 1 for v in verdicts),
        blended_corners=sum(v.blended_corners for v in verdicts),
        exact_stops=sum(v.exact_stops for v in verdicts),
        lambda_min_seen=extreme('lambda_min_seen', min),
        lambda_max_seen=extreme('lambda_max_seen', max),
        parallel_distance_min=extreme('parallel_distance_min', min),
        serial_distance_min=extreme('serial_distance_min', min))
    moves = sum(1 for v in verdicts if v.check_samples == 1)
    if not timed:
        return Verdict(CommonCode.OK, f'admitted ({common["check_samples"]} samples checked, '
                       f'{moves} Z moves, not timed)', **common)
    if any(v.stream is not None for v in verdicts):
        return _joined_stream(verdicts, common, moves, stretch_pieces)
    parts = []
    offset = 0.0
    for k, v in enumerate(verdicts):
        t = v.trajectory
        skip = 0 if k == 0 else 1  # a part starts at rest where the one before ended
        parts.append((t.times[skip:] + offset, t.positions[skip:], t.velocities[skip:],
                      t.accelerations[skip:], t.tool_points[skip:], t.segments[skip:]))
        offset += float(t.times[-1])
    samples = JointSamples(*(np.concatenate(field) for field in zip(*parts)))
    slowest = min(verdicts, key=lambda v: v.feed_rate)
    limited = [v for v in verdicts if v.feed_limited]
    what = 'per-segment feeds up to' if per_segment else 'feed'
    message = (f'accepted at {what} {feed:.6g} m/s' if not limited else
               f'accepted: {limited[0].reason.split(", ")[0].replace("accepted: ", "")}')
    message += (f', {common["path_length"]:.6f} m in {samples.times[-1]:.3f} s, '
                f'{len(samples.times)} setpoints, {moves} Z moves')
    return Verdict(CommonCode.OK, message, feed_rate=slowest.feed_rate,
                   feed_limited=bool(limited), limiting=limited[0].limiting if limited else '',
                   peak_speed=max(v.peak_speed for v in verdicts), duration=float(offset),
                   chord_error_max=max(v.chord_error_max for v in verdicts),
                   trajectory=samples, **common)


def _stream_reason(stretch_pieces: int, what: str, first: JointSamples) -> str:
    """The reason of a motion admitted with its first chunk (``what``: its length and parts)."""
    return (f'accepted: certified whole, timed in stretches of {stretch_pieces} pieces ahead '
            f'of the motion: {what}, the first {first.times[-1]:.3f} s timed '
            f'({len(first.times)} setpoints)')


def _joined_stream(verdicts, common, moves, stretch_pieces) -> Verdict:
    """:func:`_joined` of parts one of which is timed in stretches: a stream of them all."""
    sources = []
    for v in verdicts:
        if v.stream is not None:
            v.stream.replay(v.trajectory)  # its first chunk, in its own time
            sources.append(v.stream)
        else:
            sources.append(v.trajectory)
    stream = MotionStream(sources, max(v.chord_error_max for v in verdicts))
    first = stream.next_chunk()
    message = _stream_reason(stretch_pieces, f'{common["path_length"]:.6f} m with {moves} Z '
                             f'moves', first)
    return Verdict(CommonCode.OK, message, chord_error_max=stream.chord_error_max,
                   trajectory=first, stream=None if stream.done else stream, **common)
