"""Jog moves in tool space: the target of a jog message, for the guard (plain numpy, no ROS).

A jog is a straight move that :meth:`pkm_control.planning.Guard.plan`
checks and times like any ``tool_target``; this module only says where it
goes and at which feed.  Everything is in the workpiece frame {w} (m).

- *Continuous* (a velocity, m/s): from the current tool point, a move of
  length ``|v| * timeout`` in the direction of v at feed ``|v|`` (capped at
  ``speed_max``), ending at rest.  A renewal before it ends replaces it, so
  the tool moves while messages come and stops by itself within
  ``timeout`` plus its stop when they stop (a dead man by construction).
  A target beyond the work area's edge is pulled back onto the edge along
  the direction (the move stays admissible; the note says so); a jog that
  points out of the area from its edge has nothing to move and is refused
  ``OUTSIDE_WORK_AREA``.  A zero velocity is a stop.  A renewal while more
  than ``RENEW_WHEN_LEFT * timeout`` of the running move is left keeps it
  (:func:`covered_renewal`).
- *Incremental* (a displacement, m): the move to start + d at a given feed,
  not clipped: outside the area the guard refuses it as it refuses a target.
"""

from __future__ import annotations

import dataclasses
import math
from typing import NamedTuple, Optional

import numpy as np

from pkm_control.contract import GuardRequest
from pkm_control.outcome import CommonCode
from pkm_control.planning.checks import MIN_SEGMENT
from pkm_control.planning.codes import GuardCode
from pkm_control.planning.setpoints import MIN_SETPOINT_STEP
from pkm_control.planning.verdict import JointSamples, Verdict

__all__ = ['JogSettings', 'JogMove', 'continuous_jog', 'increment_jog', 'plan_jog',
           'covered_renewal', 'RENEW_WHEN_LEFT']

# A renewal (the same jog velocity again) replaces the running move only when
# less than this share of jog_timeout is left of it.  Every replacement makes
# the trajectory node join the new move, which starts at rest at the measured
# point, from the moving command: a brake (and a step back over the lag of
# the measurement) at the machine's limits.  Renewing only near the end
# keeps the cruise in between; the tool still stops within jog_timeout plus
# its stop after the last message, as the last replacement came no later.
RENEW_WHEN_LEFT = 0.5

class JogSettings(NamedTuple):
    """ik_node's jog parameters."""

    speed_max: float       # m/s, cap of a continuous jog's feed
    timeout: float         # s, a continuous jog message moves for this long at its feed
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


def continuous_jog(start, velocity, timeout: float, speed_max: float, work_area,
                   min_length: float, request: str, z_range=None) -> JogMove:
    """The move of one continuous jog message (see the module docstring).

    :param start: Current tool point (2,) in {w} (m), or (3,) with the Z slide.
    :param velocity: Jog velocity (2,) in {w} (m/s), finite; (3,) with ``start`` (3,).
    :param timeout: Time (s) the move lasts at its feed: its length is feed * timeout.
    :param speed_max: Cap of the feed (m/s), > 0 (the 3D speed with z).
    :param work_area: The machine's :class:`~pkm_control.kinematics.WorkArea`.
    :param min_length: A move shorter than this (m) has nothing to move.
    :param request: The verdict's ``request`` for a refusal.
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
    length = feed * timeout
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
        if edge_distance < length:
            notes.append(f'target clipped at the work area edge {edge}: '
                         f'{edge_distance * 1e3:.3f} of {length * 1e3:.3f} mm')
            length = edge_distance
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
        capped or clipped; for a stop, an admitted verdict whose trajectory
        is two knots at rest at ``joints``: the trajectory node replaces the
        running jog by it, braking with its jerk-limited join, and is idle
        (ready for the next command, no ~/reset) once it lands.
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
        return continuous_jog(start, vector, settings.timeout, settings.speed_max,
                              guard.work_area, MIN_SEGMENT * guard.geometry.strut_length,
                              request, guard.config.z_range)
    return increment_jog(start, vector, settings.increment_feed)


def _noted(verdict: Verdict, note: str) -> Verdict:
    return dataclasses.replace(verdict, reason=f'{verdict.reason}; {note}') if note else verdict


def _stop(guard, start, joints, request: str) -> Verdict:
    joints = np.asarray(joints, dtype=float)
    state = guard.tool_state(joints)
    rest = np.zeros((2, len(joints)))
    trajectory = JointSamples(np.array([0.0, MIN_SETPOINT_STEP]), np.array([joints, joints]),
                              rest, rest.copy(), np.array([start, start], dtype=float),
                              np.zeros(2, dtype=np.int64))
    return Verdict(CommonCode.OK, f'{request}: zero velocity: stop at the measured point '
                   f'({start[0]:.6f}, {start[1]:.6f}) m (the running jog is replaced by rest '
                   f'there, joined jerk-limited by the trajectory node)', request=request,
                   x=float(start[0]), y=float(start[1]), lambda_min_seen=state.lambda2,
                   lambda_max_seen=state.lambda1,
                   parallel_distance_min=state.parallel_distance,
                   serial_distance_min=state.serial_distance, feed_rate=0.0,
                   feed_rate_requested=0.0, duration=MIN_SETPOINT_STEP, path_length=0.0,
                   trajectory=trajectory)


def covered_renewal(left: float, settings: JogSettings) -> Optional[Verdict]:
    """The answer to a renewal that keeps the running move, or None to replace it.

    :param left: Planned time (s) left of the running continuous jog move,
        the renewal having the same velocity and frame.
    """
    if left < RENEW_WHEN_LEFT * settings.timeout:
        return None
    return Verdict(CommonCode.OK, f'{GuardRequest.JOG}: renewal of the running jog move, '
                   f'{left:.3f} s of it left (replaced when less than '
                   f'{RENEW_WHEN_LEFT * settings.timeout:g} s is): it goes on, nothing new '
                   f'published', request=GuardRequest.JOG)
