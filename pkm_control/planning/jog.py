"""Jog moves in tool space: the target of a jog message, for the guard (plain numpy, no ROS).

A jog is a straight move that :meth:`pkm_control.planning.Guard.plan`
checks and times like any ``tool_target``; this module only says where it
goes and at which feed.  Everything is in the workpiece frame {w} (m).

- *Continuous* (a velocity, m/s; (3,) with z on a machine with the Z
  slide): ONE certified move from the current tool point along v at feed
  ``|v|`` (capped at ``speed_max``) to the work area's edge or the end of
  the Z stroke (or JOG_MOTION_TIME of travel, if nearer), ending at rest
  there.  ik_node releases its windows (:func:`jog_windows`: at most
  JOG_WINDOW_SHARE of ``timeout`` of path time each) only while messages
  with the same velocity keep coming, up to ``timeout`` ahead of the last
  one: a renewal extends that deadline, nothing is planned again.  When
  messages stop, nothing more is released and the trajectory node stops
  on the path before the open end of what it holds (WINDOW_LATE), within
  ``timeout`` plus its stop after the last message (a dead man).  A jog
  that points out of the area from its edge has nothing to move and is
  refused ``OUTSIDE_WORK_AREA`` (``OUTSIDE_Z_RANGE`` at the Z stroke's
  end).  A zero velocity is a stop.
- *Incremental* (a displacement, m): the move to start + d at a given feed,
  not clipped: outside the area the guard refuses it as it refuses a target.
"""

from __future__ import annotations

import dataclasses
import math
from typing import NamedTuple, Optional

import numpy as np

from pkm_control import kinematics
from pkm_control.contract import GuardRequest
from pkm_control.outcome import CommonCode
from pkm_control.planning.checks import MIN_SEGMENT
from pkm_control.planning.codes import GuardCode
from pkm_control.planning.verdict import Verdict
from pkm_control.planning.windows import Windows, cut_windows, refine

__all__ = ['JogSettings', 'JogMove', 'continuous_jog', 'increment_jog', 'plan_jog',
           'jog_windows', 'stop_path_time', 'JOG_MOTION_TIME', 'JOG_WINDOW_SHARE']

# s of travel at the jog's feed planned at once at most: the edge of the work
# area is usually nearer (1 m at 20 mm/s is 50 s); a very slow jog held longer
# comes to rest at this end and the next message plans a new move from there.
JOG_MOTION_TIME = 120.0
# A continuous jog's windows last at most this share of jog_timeout (s of path
# time): the release runs to the deadline in steps of it, so the path held
# ahead by the trajectory node stays within jog_timeout of the last message.
JOG_WINDOW_SHARE = 0.1


class JogSettings(NamedTuple):
    """ik_node's jog parameters."""

    speed_max: float       # m/s, cap of a continuous jog's feed
    timeout: float         # s, a continuous jog runs until this long after its last message
    increment_feed: float  # m/s, feed of an incremental jog
    joint_speed_max: float = math.inf  # m/s, cap of each slider's speed in a joint jog


class JogMove(NamedTuple):
    """Where a jog goes: a target (2,) in {w} (m) at ``feed`` (m/s), or a stop, or a refusal."""

    target: Optional[np.ndarray]  # None: stop now (zero velocity, or refused)
    feed: float                   # m/s, the guard's feed for the move
    note: str                     # what was capped or clipped ('' if nothing), for the verdict
    rejection: Optional[Verdict] = None


def _edge_distance(start, direction, width: float, height: float, z_range=None) -> tuple:
    """(distance along ``direction`` to the edge of [0, width] x [0, height] (m), edge name).

    With ``z_range`` (start and direction (3,)) also to the ends of the Z stroke.
    """
    best, edge = math.inf, ''
    bounds = [(0, 0.0, width, 'x'), (1, 0.0, height, 'y')]
    if z_range is not None and len(direction) == 3:
        bounds.append((2, z_range[0], z_range[1], 'z'))
    for axis, low, high, name in bounds:
        d = direction[axis]
        if d > 0.0:
            t, where = (high - start[axis]) / d, f'{name} = {high:g} m'
        elif d < 0.0:
            t, where = (low - start[axis]) / d, f'{name} = {low:g} m' if low else f'{name} = 0'
        else:
            continue
        if t < best:
            best, edge = t, where
    return max(best, 0.0), edge


def continuous_jog(start, velocity, speed_max: float, work_area, min_length: float,
                   request: str, travel_time: float = JOG_MOTION_TIME,
                   z_range=None) -> JogMove:
    """The move of a continuous jog (see the module docstring): to the edge along v.

    :param start: Current tool point (2,) in {w} (m), or (3,) with the Z slide.
    :param velocity: Jog velocity (2,) in {w} (m/s), finite; (3,) with ``start`` (3,).
    :param speed_max: Cap of the feed (m/s), > 0 (the 3D speed with z).
    :param work_area: The machine's :class:`~pkm_control.kinematics.WorkArea`.
    :param min_length: A move shorter than this (m) has nothing to move.
    :param request: The verdict's ``request`` for a refusal.
    :param travel_time: Longest travel (s) at the feed: the move ends at
        the edge or after feed * travel_time, whichever is nearer.
    :param z_range: The Z stroke (m), an edge like the work area's.
    """
    start = np.asarray(start, dtype=float)
    velocity = np.asarray(velocity, dtype=float)
    speed = float(np.linalg.norm(velocity))
    if speed == 0.0:
        return JogMove(None, 0.0, 'zero velocity: stop')
    feed = min(speed, speed_max)
    notes = [] if feed == speed else [f'speed {speed:g} m/s capped to jog_speed_max '
                                      f'{speed_max:g} m/s']
    direction = velocity / speed
    length = feed * travel_time
    inside = (start[:2] >= 0.0).all() and start[0] <= work_area.width and \
        start[1] <= work_area.height
    if z_range is not None and len(start) == 3:
        inside = inside and z_range[0] <= start[2] <= z_range[1]
    if inside:
        edge_distance, edge = _edge_distance(start, direction, work_area.width,
                                             work_area.height, z_range)
        if edge_distance < min_length:
            where = ', '.join(f'{c:.6f}' for c in start)
            along = ', '.join(f'{c:.4f}' for c in direction)
            return JogMove(None, feed, '', Verdict(
                GuardCode.OUTSIDE_Z_RANGE if edge.startswith('z') else
                GuardCode.OUTSIDE_WORK_AREA,
                f'{request} refused: the tool at ({where}) m is on the '
                f'work area\'s edge {edge} and the jog direction ({along}) leaves it: nothing '
                f'to move', request=request, x=float(start[0]), y=float(start[1])))
        if edge_distance <= length:
            notes.append(f'planned to the work area edge {edge}, {edge_distance * 1e3:.3f} mm '
                         f'away; released while renewed')
            length = edge_distance
        else:
            notes.append(f'planned for {travel_time:g} s of travel ({length * 1e3:.3f} mm); '
                         f'released while renewed')
        # A move to the edge ends on it: the round-off of start + direction *
        # length must not put it an ulp beyond, where the guard refuses it
        # (OUTSIDE_Z_RANGE for a jog to z_max, in one run of the suite and
        # not in the next: the last bits need not come out the same).
        low, high = [0.0, 0.0], [work_area.width, work_area.height]
        if z_range is not None and len(start) == 3:
            low.append(z_range[0])
            high.append(z_range[1])
        target = np.clip(start + direction * length, low, high)
        return JogMove(target, feed, '; '.join(notes))
    # A start outside the area goes to the guard as it is: it names the bound at sample 0.
    return JogMove(start + direction * length, feed, '; '.join(notes))


def increment_jog(start, displacement, feed: float) -> JogMove:
    """The move to ``start + displacement`` ({w}, m) at ``feed`` (m/s): a relative target."""
    return JogMove(np.asarray(start, dtype=float) + np.asarray(displacement, dtype=float),
                   feed, '')


def plan_jog(guard, start, joints, vector, settings: JogSettings, request: str) -> Verdict:
    """Check and time one jog through ``guard.plan``; the verdict.

    :param guard: The :class:`~pkm_control.planning.Guard`.
    :param start: Current tool point (2,) in {w} (m), from the measured sliders; (3,)
        with the Z slide, whose z the jog holds.
    :param joints: The measured joints (2,) or (3,) (m) the start comes from: a stop
        holds them.
    :param vector: The velocity (m/s, ``request`` 'jog') or the displacement
        (m, 'jog_increment'), (2,) in {w}, or (3,) with z on a machine with the
        Z slide (its stroke an edge like the work area's).
    :param request: A :class:`~pkm_control.contract.GuardRequest` jog value.
    :return: The guard's :class:`Verdict`, its reason ending with what was
        capped or clipped; for a stop (zero velocity), an admitted verdict
        with no trajectory and path_length 0: ik_node ends the running jog
        (the trajectory node stops along the path, then idle, no ~/reset).
    """
    start = np.asarray(start, dtype=float)
    vector = np.asarray(vector, dtype=float)
    # A 2D jog on a machine with the Z slide (start (3,)) holds z.
    planar = len(vector) == 2
    move = _move(guard, start[:2] if planar else start, vector, settings, request)
    if move.rejection is not None:
        return move.rejection
    if move.target is None:
        return _stop(guard, start, joints, request)
    target = np.append(move.target, start[2:]) if planar else move.target
    verdict = guard.plan(start, [target], move.feed, request=request)
    return _noted(verdict, move.note)


def _move(guard, start, vector, settings: JogSettings, request: str) -> JogMove:
    if request == GuardRequest.JOG:
        return continuous_jog(start, vector, settings.speed_max, guard.work_area,
                              MIN_SEGMENT * guard.geometry.strut_length, request,
                              z_range=guard.config.z_range)
    return increment_jog(start, vector, settings.increment_feed)


def _noted(verdict: Verdict, note: str) -> Verdict:
    return dataclasses.replace(verdict, reason=f'{verdict.reason}; {note}') if note else verdict


def _stop(guard, start, joints, request: str) -> Verdict:
    state = guard.tool_state(np.asarray(joints, dtype=float))
    return Verdict(CommonCode.OK, f'{request}: zero velocity: the running jog stops along its '
                   f'path (then idle, no ~/reset); measured at ({start[0]:.6f}, '
                   f'{start[1]:.6f}) m', request=request, x=float(start[0]),
                   y=float(start[1]), lambda_min_seen=state.lambda2,
                   lambda_max_seen=state.lambda1,
                   parallel_distance_min=state.parallel_distance,
                   serial_distance_min=state.serial_distance, feed_rate=0.0,
                   feed_rate_requested=0.0, duration=0.0, path_length=0.0)


def jog_windows(guard, trajectory, settings: JogSettings, window_duration: float,
                window_max_knots: int) -> Windows:
    """A continuous jog's motion in windows of <= JOG_WINDOW_SHARE * jog_timeout (s).

    At most ``window_duration`` too.  The guard's knots of a straight line
    are far apart (a cruise may be one quintic of seconds):
    :func:`~pkm_control.planning.windows.refine` adds knots on the same
    polynomials so that the windows can be that short.
    """
    step = min(window_duration, JOG_WINDOW_SHARE * settings.timeout)
    area, geometry = guard.work_area, guard.geometry

    def to_tool(positions):
        # The planar DK of the two sliders; the Z slide's position is the tool z.
        planar = area.to_workpiece(kinematics.direct_kinematics(geometry, positions[:, :2])[0])
        return np.column_stack([planar, positions[:, 2:]]) if positions.shape[1] > 2 else planar

    return cut_windows(refine(trajectory, step, to_tool), step, window_max_knots)


def stop_path_time(scale: float, joint_speeds, max_acceleration, max_jerk) -> float:
    """Path time (s) that the trajectory node's stop along the path counts on at least.

    The trajectory node stops on the path before an open end once what is
    left of it is no more than its bound on the path time a stop covers
    (:func:`pkm_control.runtime.feed.stop_span`: peak scale times the time
    the scale takes to reach 0, plus cycles).  That time is at least a
    jerk-limited stop's of a point moving at |dq/dtau| * scale under
    scale-rate bounds a / |dq/dtau| and j / |dq/dtau| per joint (the
    node's bounds use the limits' budget left, never more, and the peaks of
    the stretch, at least ``joint_speeds``).  So path released up to this
    much beyond where the node will be at a deadline still makes it begin
    its stop by then.  The node's bound adds cycles that this leaves out
    (2 periods, and LATE_MARGIN_CYCLES before the open end), which cover
    the change of |dq/dtau| over the stop (far below 1 % on a straight jog).

    :param scale: The feed scale (>= 0) the node plays at.
    :param joint_speeds: |dq/dtau| per joint (m/s of path time) somewhere
        on the stretch the stop would cover (e.g. the open end).
    :param max_acceleration: Per-joint acceleration limits (m/s^2).
    :param max_jerk: Per-joint jerk limits (m/s^3).
    """
    slowest = 0.0
    for speed, a, j in zip(joint_speeds, max_acceleration, max_jerk):
        speed = abs(float(speed))
        if speed <= 0.0 or scale <= 0.0:
            continue
        s1, s2 = a / speed, j / speed  # scale rate (1/s) and its rate (1/s^2)
        slowing = (scale / s1 + s1 / s2 if scale * s2 >= s1 * s1
                   else 2.0 * math.sqrt(scale / s2))
        slowest = max(slowest, slowing)
    return scale * slowest
