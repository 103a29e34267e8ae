"""The trajectory follower's refusal and fault codes, declared once (no ROS).

A refused setpoint, request or feedback sample, and every fault, carries
one of these codes in its :class:`~pkm_control.outcome.Outcome`; the codes
reach ``trajectory_status`` (``fault_code``, ``last_fault``,
``last_refusal``) and the answers of ``~/stop`` and ``~/reset``.  Wrong
lengths and non-finite values use :class:`~pkm_control.outcome.CommonCode`.
"""

from __future__ import annotations

from pkm_control.outcome import CodeEnum

__all__ = ['FollowerCode']


class FollowerCode(CodeEnum):
    """Why the follower refused something, or why it faulted (a fault brakes)."""

    # A setpoint trajectory refused (the motion in progress goes on).
    JOINT_NAMES = 'JOINT_NAMES', ('the joint names are not the configured joints (the '
                                  'two sliders, and the Z slide if there is one; matched by '
                                  'name, any order)')
    NO_POINTS = 'NO_POINTS', 'the setpoint has no points: at least the start point is needed'
    FIRST_TIME_NOT_ZERO = 'FIRST_TIME_NOT_ZERO', ("the first point's time_from_start is "
                                                  'negative (0 starts a new motion, > 0 '
                                                  'continues the one played)')
    TIME_NOT_INCREASING = 'TIME_NOT_INCREASING', ('time_from_start does not increase strictly '
                                                  'from one point to the next')
    NOT_AT_REST_AT_END = 'NOT_AT_REST_AT_END', ("a setpoint without accelerations (cubic) "
                                                "whose last point's velocities are not 0: only "
                                                'a quintic window may end moving (open)')
    CONTINUATION_MISMATCH = 'CONTINUATION_MISMATCH', (
        'a continuation (points[0].time_from_start > 0) that does not start where what was '
        'received ends (path time within 1e-9 s; positions, velocities, accelerations within '
        '1e-9), continues a motion already ended at rest, has no accelerations or adds no '
        'segment')
    WINDOW_TOO_SHORT = 'WINDOW_TOO_SHORT', ('a new motion ending moving (open) shorter in path '
                                            'time than a stop along it needs at the scale it '
                                            'runs at (plus a margin)')
    BEYOND_LIMITS = 'BEYOND_LIMITS', ('the setpoint asks for more than the joint limits (+1 %): '
                                      'refused on receipt (the reason names the joint, the '
                                      'quantity, the value and the limit); found by the '
                                      "per-cycle check during playback, a fault")
    UNPAIRED_SOURCE = 'UNPAIRED_SOURCE', ('joint_setpoints published by a node other than '
                                          'setpoint_source (the IK node the trajectory node '
                                          'is paired with): while one does, every setpoint '
                                          'is refused (the reason names it) and nothing moves')
    # A request refused.
    FAULT = 'FAULT', 'in fault: nothing moves until ~/reset, once the cause is gone'
    STOPPED = 'STOPPED', 'stopping or holding after ~/stop: setpoints refused until ~/reset'
    STILL_STOPPING = 'STILL_STOPPING', 'a reset while the brake is still running'
    MOVING = 'MOVING', 'the joint limits change only while the sliders are at rest'
    NOT_PLAYING = 'NOT_PLAYING', ('~/hold, ~/resume or a continuation window without a '
                                  'setpoint being played')
    UNKNOWN_OPTION = 'UNKNOWN_OPTION', 'the setting cannot change at run time'
    OUT_OF_RANGE = 'OUT_OF_RANGE', ('a setting is out of its bound (the reason names the '
                                    'parameter and the bound)')
    STALE = 'STALE', ('a joint_states sample whose stamp does not advance (frozen feedback): '
                      'ignored, it does not feed the watchdog')
    # Why playback paused by itself (pause_code): it goes on by itself.
    WINDOW_LATE = 'WINDOW_LATE', ('the continuation of an open window did not arrive in time: '
                                  'stopping (then paused) on the path before the open end; '
                                  'goes on when it arrives')
    # Faults (fault_code): a jerk-limited stop, then nothing moves until ~/reset.
    FEEDBACK_TIMEOUT = 'FEEDBACK_TIMEOUT', 'no fresh joint_states for longer than feedback_timeout'
    FOLLOWING_ERROR = 'FOLLOWING_ERROR', ('a measured joint is further than max_following_error '
                                          'from the command at the measurement time')
    JOINT_RANGE = 'JOINT_RANGE', ('the jerk-limited brake from a command (or measured) state '
                                  'would leave [0, Drho] (a slider) or z_range (the Z '
                                  'slide) by more than joint_range_tolerance')
    RUCKIG_ERROR = 'RUCKIG_ERROR', ('Ruckig failed on a cycle and on its retry without time '
                                    'synchronisation')
    FEEDBACK_OUT_OF_RANGE = 'FEEDBACK_OUT_OF_RANGE', ('the joints, when first seen, are '
                                                      'outside their range')
    SETTLE_TIMEOUT = 'SETTLE_TIMEOUT', ('the joints were not in position (within '
                                        'in_position_window of the final command, slower than '
                                        'in_position_speed) settle_timeout after the commands '
                                        'ended')
