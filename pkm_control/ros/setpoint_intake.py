"""trajectory_node's intake of ``joint_setpoints``: the size checked before the message is read.

rclpy builds a Python object per JointTrajectoryPoint on the executor thread
(a 200 000-knot message held the control loop for half a second); the node
takes the message serialised, reads the knot count from the CDR bytes
(:func:`knot_count`: a walk over the header and the joint names, a few
hundred bytes whatever the size) and refuses TOO_LARGE beyond
``max_setpoint_knots`` before reading it.  Within the bound it reads the
knots as numpy views of the bytes (:func:`read_setpoint`), with rclpy's
deserialisation only for a layout the views do not cover.  Any error while a setpoint
is handled is refused INTERNAL_ERROR (:func:`internal_refusal`) instead of
ending the node: the motion in progress goes on.
"""

from __future__ import annotations

import struct
import traceback
from typing import NamedTuple, Optional

import numpy as np

from pkm_control.outcome import CommonCode, Outcome

__all__ = ['knot_count', 'oversize', 'internal_refusal', 'Setpoint', 'read_setpoint',
           'setpoint_from_message']

_CDR_HEADER = 4
_CDR_LE = b'\x00\x01'


def _align(offset: int, size: int) -> int:
    return -(-offset // size) * size


def _u32(data, offset: int) -> int:
    """The uint32 at ``offset`` of the body (after the encapsulation); IndexError past its end."""
    if offset + 4 > len(data) - _CDR_HEADER:
        raise IndexError(offset)
    return struct.unpack_from('<I', data, _CDR_HEADER + offset)[0]


def _walk_to_points(data):
    """The header of a serialised JointTrajectory: (joint name spans, point count, offset).

    Layout after the 4-byte encapsulation: header (stamp 2 x 4 bytes,
    frame_id string), joint_names (count, then strings, each 4-aligned),
    then the points' count; the spans are (offset, length) of each name's
    CDR string, the offset that of the first point.  None if the bytes are
    not a little-endian CDR JointTrajectory; IndexError if they end early.
    """
    if len(data) < _CDR_HEADER + 16 or bytes(data[:2]) != _CDR_LE:
        return None
    offset = _align(12 + _u32(data, 8), 4)      # after the stamp and the frame_id
    names = _u32(data, offset)
    offset += 4
    if names > (len(data) - _CDR_HEADER) // 5:  # each name takes 5 bytes or more
        return None
    spans = []
    for _ in range(names):
        length = _u32(data, offset)
        spans.append((offset + 4, length))
        offset = _align(offset + 4 + length, 4)
    return spans, _u32(data, offset), offset + 4


def knot_count(data) -> Optional[int]:
    """The number of points of a serialised trajectory_msgs/JointTrajectory, or None.

    A walk over the header and the joint names (:func:`_walk_to_points`).
    None if the bytes are not a little-endian CDR JointTrajectory that long.
    """
    try:
        walked = _walk_to_points(data)
    except IndexError:
        return None
    return None if walked is None else walked[1]


class Setpoint(NamedTuple):
    """A joint_setpoints message as the follower takes it (lists, as rclpy's message gives).

    ``stamp_ns`` the header stamp (0: none); ``times`` each point's
    time_from_start (s); ``positions``, ``velocities``, ``accelerations``
    one list per point (accelerations empty for the cubic).
    """

    stamp_ns: int
    joint_names: list
    times: list
    positions: list
    velocities: list
    accelerations: list


# A point: positions, velocities, accelerations, effort (each a uint32
# count, then its float64s 8-aligned), then time_from_start (int32, uint32).
_SEQUENCES = 4


def _point_layout(data, offset: int, body: int):
    """A point's layout from ``offset``: its fields, time and end offsets.

    The fields: (length, offset of the length, offset of the float64s) of
    its four sequences.
    """
    fields = []
    for _ in range(_SEQUENCES):
        offset = _align(offset, 4)
        count = _u32(data, offset)
        values = _align(offset + 4, 8) if count else offset + 4
        fields.append((count, offset, values))
        offset = values + 8 * count
        if offset > body:
            raise IndexError(offset)
    time_at = _align(offset, 4)
    if time_at + 8 > body:
        raise IndexError(time_at)
    return fields, time_at, time_at + 8


def read_setpoint(data) -> Optional[Setpoint]:
    """The :class:`Setpoint` of a serialised trajectory_msgs/JointTrajectory, or None.

    rclpy would make a Python object per point (31 ms for 5000 points
    here, on the control loop's thread).  A point's layout depends only on
    its sequences' lengths and on where it starts modulo 8: after the
    first one or two, points of equal lengths repeat at one stride, and
    their values are read as numpy views.  None for
    anything else (points of different lengths, bytes too short for what
    they say): the caller then deserialises with rclpy, whose errors name
    what is wrong.
    """
    body = len(data) - _CDR_HEADER
    try:
        walked = _walk_to_points(data)
        if walked is None:
            return None
        spans, points, offset = walked
        names = []
        for at, length in spans:
            if length == 0 or at + length > body:
                return None
            start = _CDR_HEADER + at
            names.append(bytes(data[start:start + length - 1]).decode('utf-8'))
        sec, nanosec = struct.unpack_from('<iI', data, _CDR_HEADER)
        stamp_ns = sec * 1_000_000_000 + nanosec
        if points == 0:
            return Setpoint(stamp_ns, names, [], [], [], [])
        if points > body // 24:                   # each point takes 24 bytes or more
            return None
        # A point's layout follows from where it starts modulo 8: the first
        # points alone until one takes a multiple of 8 bytes (the second or
        # the third, for points of equal lengths), the rest at that stride.
        layouts = [(offset, *_point_layout(data, offset, body))]
        while len(layouts) < min(points, 3):
            layouts.append((layouts[-1][3], *_point_layout(data, layouts[-1][3], body)))
        lengths = [n for n, _, _ in layouts[0][1]]
        if any([n for n, _, _ in layout[1]] != lengths for layout in layouts):
            return None
        sizes = [layout[3] - layout[0] for layout in layouts]
        stable = next((k for k, size in enumerate(sizes) if size % 8 == 0), None)
        if stable is None and points > len(layouts):
            return None  # no stride found: rclpy reads it
        if stable is None:  # every point walked
            stable = len(layouts) - 1
        # (first point, layout, rows, step)
        groups = [(k, layouts[k], 1, 8) for k in range(stable)]
        groups.append((stable, layouts[stable], points - stable, sizes[stable]))
        end = layouts[stable][0] + sizes[stable] * (points - stable)
        # Not more: rmw sizes the buffer by its estimate, which counts the
        # largest alignment padding for every sequence (4 bytes a point more here).
        if end > body:
            return None
        values = [np.empty((points, n)) for n in lengths[:3]]
        times = np.empty(points)
        for first, (_, fields, time_at, _), rows, step in groups:
            which = slice(first, first + rows)
            for k, (n, count_at, at) in enumerate(fields):
                # Every point's lengths as the first's (those walked above are).
                if rows > 1 and (np.ndarray((rows,), '<u4', data, _CDR_HEADER + count_at,
                                            (step,)) != lengths[k]).any():
                    return None
                if k < 3 and n:
                    values[k][which] = np.ndarray((rows, n), '<f8', data, _CDR_HEADER + at,
                                                  (step, 8))
            sec_ns = np.ndarray((rows, 2), '<u4', data, _CDR_HEADER + time_at, (step, 4))
            times[which] = sec_ns[:, 0].view('<i4') + 1e-9 * sec_ns[:, 1]
    except (IndexError, UnicodeDecodeError, struct.error):
        return None
    positions, velocities, accelerations = (v.tolist() for v in values)
    return Setpoint(stamp_ns, names, times.tolist(), positions, velocities, accelerations)


def setpoint_from_message(msg) -> Setpoint:
    """The :class:`Setpoint` of a deserialised trajectory_msgs/JointTrajectory."""
    stamp = msg.header.stamp
    points = msg.points
    return Setpoint(stamp.sec * 1_000_000_000 + stamp.nanosec, list(msg.joint_names),
                    [p.time_from_start.sec + p.time_from_start.nanosec * 1e-9 for p in points],
                    [list(p.positions) for p in points], [list(p.velocities) for p in points],
                    [list(p.accelerations) for p in points])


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
