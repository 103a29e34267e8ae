"""The follower's ``trajectory_status`` snapshot, keyed by contract.TrajectoryKey.

No ROS.  :func:`trajectory_status` reads a follower and returns a
:class:`FollowerStatus`: a diagnostic level, a one-line message and the
key/value pairs (strings, :func:`pkm_control.outcome.format_value`) that
``trajectory_node`` publishes and ``ik_node``, ``pkm-send`` and the
benchmarks read back.
"""

from __future__ import annotations

import dataclasses

from pkm_control.contract import TrajectoryKey as Key
from pkm_control.contract import TrajectoryState
from pkm_control.outcome import format_value
from pkm_control.runtime.codes import FollowerCode

__all__ = ['FollowerStatus', 'trajectory_status', 'OK_LEVEL', 'ERROR_LEVEL']

# diagnostic_msgs/DiagnosticStatus levels used here.
OK_LEVEL, ERROR_LEVEL = 0, 2

_MESSAGES = {
    TrajectoryState.STOPPING: 'stopping (~/stop)',
    TrajectoryState.PAUSED: 'paused on the path; ~/resume (or a feed_override > 0) goes on',
    TrajectoryState.HOLDING: 'holding after ~/stop; ~/reset to accept setpoints',
    TrajectoryState.IDLE: 'idle',
}


@dataclasses.dataclass
class FollowerStatus:
    """A snapshot for ``trajectory_status``: level 0 OK / 1 WARN / 2 ERROR."""

    level: int
    message: str
    state: TrajectoryState
    values: list  # (key, value string) pairs


def _joined(values) -> str:
    return ' '.join(repr(float(x)) for x in values)


def _per_joint(values, follower) -> tuple:
    """``values``, or zeros (one per joint) before the first measurement."""
    return tuple(values) or (0.0,) * follower.config.joint_count


def trajectory_status(follower, now: float) -> FollowerStatus:
    """The snapshot of a follower (:class:`~pkm_control.runtime.follower.TrajectoryFollower`).

    :param now: Follower time (s), for the feedback age.
    """
    state = follower.state
    command = follower.command()
    level = OK_LEVEL
    if command is None:
        message = 'waiting for joint_states'
    elif state is TrajectoryState.FAULT:
        level, message = ERROR_LEVEL, follower.last_fault
    elif state is TrajectoryState.MOVING:
        message = (f'moving, {100.0 * follower.progress:.1f} %, feed '
                   f'{100.0 * follower.feed_scale:.0f} %')
    elif state is TrajectoryState.PAUSED and follower.playback.starved:
        message = 'paused on the path: the next window is late (WINDOW_LATE); goes on when it ' \
                  'arrives'
    else:
        message = _MESSAGES[state]
        note = getattr(follower, 'stop_note', '')
        if note and state in (TrajectoryState.STOPPING, TrajectoryState.HOLDING):
            message = f'{message}: {note}'
    tracking, clock, stream = follower.tracking, follower.clock, follower.stream
    setpoint, playback = follower.setpoint, follower.playback
    values = [
        (Key.STATE, state),
        (Key.PROGRESS, float(tracking.progress)),
        (Key.FOLLOWING_ERROR, float(tracking.following_error)),
        (Key.FOLLOWING_ERROR_MAX, float(tracking.following_error_max)),
        (Key.TRACKING_LAG, float(tracking.tracking_lag)),
        (Key.TRACKING_LAG_MAX, float(tracking.tracking_lag_max)),
        (Key.TRACKING_DEVIATION, float(tracking.tracking_deviation)),
        (Key.TRACKING_DEVIATION_MAX, float(tracking.tracking_deviation_max)),
        (Key.CONTOUR_ERROR, float(tracking.contour_error)),
        (Key.CONTOUR_ERROR_MAX, float(tracking.contour_error_max)),
        (Key.LAST_FAULT, follower.last_fault),
        (Key.FAULT_CODE, follower.fault_code),
        (Key.FEEDBACK_OK, bool(command is not None and follower.feedback_fresh(now))),
        (Key.FEEDBACK_AGE, float(follower.feedback_age(now))),
        (Key.SETPOINTS_RECEIVED, follower.setpoints_received),
        (Key.SETPOINTS_ACCEPTED, follower.setpoints_accepted),
        (Key.SETPOINTS_REFUSED, follower.setpoints_refused),
        (Key.LAST_REFUSAL, follower.last_refusal),
        (Key.FEED_SCALE, float(follower.feed_scale)),
        (Key.FEED_OVERRIDE, float(follower.feed_override)),
        (Key.TRAJECTORY_DURATION, float(setpoint.duration) if setpoint else 0.0),
        (Key.COMMAND_POSITION, 'none' if command is None else _joined(command[0])),
        (Key.COMMAND_VELOCITY, 'none' if command is None else _joined(command[1])),
        (Key.CYCLES, clock.cycle),
        (Key.CATCH_UP_CYCLES, clock.catch_up_cycles),
        (Key.SKIPPED_TIME, float(clock.skipped_time)),
        (Key.RUCKIG_ERRORS, stream.ruckig_errors),
        (Key.RUCKIG_RECOVERIES, stream.ruckig_recoveries),
        (Key.LAST_RUCKIG_ERROR, stream.last_ruckig_error),
        # '' when nothing plays.
        (Key.PATH_TIME, float(playback.path_time) if setpoint else ''),
        (Key.PATH_TIME_END, float(setpoint.duration) if setpoint else ''),
        (Key.PAUSE_CODE, FollowerCode.WINDOW_LATE if setpoint and playback.starved else ''),
        (Key.PATH_TIME_NEEDED,
         float(playback.needed_end(follower.config.limits)) if setpoint else ''),
        (Key.IN_POSITION, bool(follower.settle.in_position)),
        (Key.SETTLE_TIME, float(follower.settle.settle_time)),
        (Key.JOINT_NAMES, ' '.join(follower.config.joint_names)),
        (Key.FOLLOWING_ERRORS, _joined(_per_joint(tracking.following_errors, follower))),
        (Key.FOLLOWING_ERRORS_MAX, _joined(_per_joint(tracking.following_errors_max,
                                                      follower))),
        (Key.IN_POSITION_JOINTS, ' '.join(
            str(int(x)) for x in (follower.settle.joints
                                  or (False,) * follower.config.joint_count))),
    ]
    return FollowerStatus(level, message, state,
                          [(key, format_value(value)) for key, value in values])
