"""trajectory_node's intake of ``joint_setpoints``: the size checked before the message is read.

rclpy builds a Python object per JointTrajectoryPoint on the executor thread
(a 200 000-knot message held the control loop for half a second); the node
takes the message serialised, reads the knot count from the CDR bytes
(:func:`knot_count`: a walk over the header and the joint names, a few
hundred bytes whatever the size) and refuses TOO_LARGE beyond
``max_setpoint_knots`` before deserialising it.  Any error while a setpoint
is handled is refused INTERNAL_ERROR (:func:`internal_refusal`) instead of
ending the node: the motion in progress goes on.
"""

from __future__ import annotations

import struct
import traceback
from typing import Optional

from pkm_control.outcome import CommonCode, Outcome

__all__ = ['knot_count', 'oversize', 'internal_refusal']

_CDR_HEADER = 4
_CDR_LE = b'\x00\x01'


def _align(offset: int, size: int) -> int:
    return -(-offset // size) * size


def knot_count(data) -> Optional[int]:
    """The number of points of a serialised trajectory_msgs/JointTrajectory, or None.

    Layout after the 4-byte encapsulation: header (stamp 2 x 4 bytes,
    frame_id string), joint_names (count, then strings, each 4-aligned),
    then the points' count.  None if the bytes are not a little-endian CDR
    JointTrajectory that long.
    """
    if len(data) < _CDR_HEADER + 16 or bytes(data[:2]) != _CDR_LE:
        return None
    body = len(data) - _CDR_HEADER

    def u32(offset):
        if offset + 4 > body:
            raise IndexError(offset)
        return struct.unpack_from('<I', data, _CDR_HEADER + offset)[0]
    try:
        offset = _align(12 + u32(8), 4)          # after the stamp and the frame_id
        names = u32(offset)
        offset += 4
        if names > body // 5:                     # each name takes 5 bytes or more
            return None
        for _ in range(names):
            offset = _align(offset + 4 + u32(offset), 4)
        return u32(offset)
    except IndexError:
        return None


def oversize(data, max_knots: int) -> Optional[Outcome]:
    """TOO_LARGE if the serialised setpoint has more than ``max_knots`` knots, else None."""
    count = knot_count(data)
    if count is None or count <= max_knots:
        return None
    return Outcome(CommonCode.TOO_LARGE, f'points: {count} knots is more than '
                                         f'max_setpoint_knots {max_knots} ({len(data) / 1e6:.1f} '
                                         f'MB not read)')


def internal_refusal(error: BaseException, log) -> Outcome:
    """The INTERNAL_ERROR refusal of a setpoint whose handling raised ``error``; logged."""
    log.error('joint_setpoints: unexpected error, refused INTERNAL_ERROR (the node goes on):\n'
              + ''.join(traceback.format_exception(error)))
    return Outcome(CommonCode.INTERNAL_ERROR, f'the node raised {type(error).__name__}: '
                                              f'{error}; the setpoint was refused (a bug: '
                                              f'please report it with this message)')
