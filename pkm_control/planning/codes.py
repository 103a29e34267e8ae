"""The guard's verdict codes (``guard_status`` key ``code``), declared once.

``OK`` and ``NON_FINITE`` are :class:`pkm_control.outcome.CommonCode`
members, shared with every layer, and are not repeated here.  Besides the
guard's own codes, :class:`GuardCode` holds the two that ``ik_node``
answers with before the guard is asked (``NO_FEEDBACK``, ``BUSY``), so
that one table holds every code a ``guard_status`` can carry.
"""

from __future__ import annotations

from pkm_control.outcome import CodeEnum

__all__ = ['GuardCode']


class GuardCode(CodeEnum):
    """Why a target or a path was rejected (the value is the UPPER_SNAKE name)."""

    MISSING_COORDINATE = 'MISSING_COORDINATE', ('a point is missing or does not have two '
                                                'coordinates')
    UNKNOWN_FRAME = 'UNKNOWN_FRAME', ('frame_id is neither the workpiece frame (or empty) nor '
                                      'the base frame')
    EMPTY_PATH = 'EMPTY_PATH', 'the path has no poses'
    DEGENERATE_PATH = 'DEGENERATE_PATH', 'the motion has no length: every pose is at the start'
    INVALID_FEED_RATE = 'INVALID_FEED_RATE', 'the feed rate is not a finite number > 0'
    TOO_MANY_SAMPLES = 'TOO_MANY_SAMPLES', ('the check needs more than max_samples samples '
                                            '(its grid and the certification\'s refinement '
                                            'near a bound together), or the trajectory more '
                                            'than max_setpoints setpoints (or 4 times as many '
                                            'interval checks to place them)')
    OUTSIDE_WORK_AREA = 'OUTSIDE_WORK_AREA', ('a sample lies outside the work area [0, width] x '
                                              '[0, height]')
    NO_IK_SOLUTION = 'NO_IK_SOLUTION', 'a sample is farther than the strut length from a rail'
    OTHER_ASSEMBLY_MODE = 'OTHER_ASSEMBLY_MODE', ('a sample is reachable only in the other '
                                                  'assembly mode')
    NEAR_SERIAL_SINGULARITY = 'NEAR_SERIAL_SINGULARITY', (
        'serial distance below serial_margin (at a sample, or not certified between samples)')
    NEAR_PARALLEL_SINGULARITY = 'NEAR_PARALLEL_SINGULARITY', (
        'parallel distance below parallel_margin (at a sample, or not certified between '
        'samples)')
    LAMBDA_ABOVE_MAX = 'LAMBDA_ABOVE_MAX', ('lambda1 above lambda_max (at a sample, or not '
                                            'certified between samples)')
    LAMBDA_BELOW_MIN = 'LAMBDA_BELOW_MIN', ('lambda2 below lambda_min (at a sample, or not '
                                            'certified between samples)')
    OUTSIDE_Z_RANGE = 'OUTSIDE_Z_RANGE', ('a pose, the start or the executed z between them '
                                          'is outside z_range [z_min, z_max] of the Z slide')
    Z_NOT_AVAILABLE = 'Z_NOT_AVAILABLE', ('a z other than 0 asked of a machine without the Z '
                                          'slide (joint_names has two names)')
    UNSUPPORTED_JOG_AXIS = 'UNSUPPORTED_JOG_AXIS', ('a tool jog asks for motion it does not have '
                                                    '(angular not 0, or a z without the Z '
                                                    'slide)')
    JOG_WORSENS = 'JOG_WORSENS', ('a joint jog from a position that violates a bound does not '
                                  'improve that bound (the reason names it)')
    TIMING_FAILED = 'TIMING_FAILED', 'Ruckig or the setpoint refinement failed (reason says how)'
    # Answered by ik_node before the guard is asked (and CommonCode.NO_FEEDBACK).
    BUSY = 'BUSY', 'a motion is running; nothing was published'
    NO_FOLLOWER = 'NO_FOLLOWER', ('admitted, but no trajectory node subscribes to '
                                  'joint_setpoints: nothing was published, nothing would move')
