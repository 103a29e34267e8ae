"""trajectory_node's intake of ``joint_setpoints``: the size checked before the message is read.

rclpy builds a Python object per JointTrajectoryPoint on the executor thread
(a 200 000-knot message held the control loop for half a second); the node
takes the message serialised, reads the knot count from the CDR bytes
(:func:`knot_count`: a walk over the header and the joint names, a few
hundred bytes whatever the size) and refuses TOO_LARGE beyond
``max_setpoint_knots`` before reading it.  Within the bound it reads the
knots from the bytes (:func:`read_setpoint`: a few unpacked with struct,
more as numpy views), with rclpy's deserialisation only for a layout it
does not cover.  Any error while a setpoint is handled is refused
INTERNAL_ERROR (:func:`internal_refusal`) instead of ending the node: the
motion in progress goes on.
"""

from __future__ import annotations

import struct
import traceback
from typing import NamedTuple, Optional

import numpy as np

from pkm_control.outcome import CommonCode, Outcome
from pkm_control.ros.cdr import (CDR_LE, HEADER_BYTES, SMALL_POINTS, align, point_layout,
                                 read_u32)

__all__ = ['knot_count', 'oversize', 'internal_refusal', 'Setpoint', 'read_setpoint',
           'setpoint_from_message']


def _walk_to_points(data):
    """The header of a serialised JointTrajectory: (joint name spans, point count, offset).

    Layout after the 4-byte encapsulation: header (stamp 2 x 4 bytes,
    frame_id string), joint_names (count, then strings, each 4-aligned),
    then the points' count; the spans are (offset, length) of each name's
    CDR string, the offset that of the first point.  None if the bytes are
    not a little-endian CDR JointTrajectory; IndexError if they end early.
    """
    if len(data) < HEADER_BYTES + 16 or bytes(data[:2]) != CDR_LE:
        return None
    offset = align(12 + read_u32(data, 8), 4)      # after the stamp and the frame_id
    names = read_u32(data, offset)
    offset += 4
    if names > (len(data) - HEADER_BYTES) // 5:  # each name takes 5 bytes or more
        return None
    spans = []
    for _ in range(names):
        length = read_u32(data, offset)
        spans.append((offset + 4, length))
        offset = align(offset + 4 + length, 4)
    return spans, read_u32(data, offset), offset + 4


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
# count, then its float64s 8-aligned), then time_from_start (int32, uint32);
# where each lies is ros/cdr.point_layout's, the writer's too.
_SEQUENCES = 4


def _point_counts(data, offset: int, body: int) -> tuple:
    """The four sequence lengths of the point that starts at ``offset``."""
    counts = []
    for _ in range(_SEQUENCES):
        offset = align(offset, 4)
        count = read_u32(data, offset)
        counts.append(count)
        offset = (align(offset + 4, 8) if count else offset + 4) + 8 * count
        if offset > body:
            raise IndexError(offset)
    return tuple(counts)


def read_setpoint(data) -> Optional[Setpoint]:
    """The :class:`Setpoint` of a serialised trajectory_msgs/JointTrajectory, or None.

    rclpy would make a Python object per point (31 ms for 5000 points
    here, on the control loop's thread).  A point's layout depends only on
    its sequences' lengths and on where it starts modulo 8: points of the
    first one's lengths all lie as the second one does, one stride apart
    (:func:`pkm_control.ros.cdr.point_layout`).  Up to
    :data:`~pkm_control.ros.cdr.SMALL_POINTS` points are unpacked one by one, more are read as
    numpy views.  None for anything else (points of different lengths,
    bytes too short for what they say): the caller then deserialises with
    rclpy, whose errors name what is wrong.
    """
    body = len(data) - HEADER_BYTES
    try:
        walked = _walk_to_points(data)
        if walked is None:
            return None
        spans, points, offset = walked
        names = []
        for at, length in spans:
            if length == 0 or at + length > body:
                return None
            start = HEADER_BYTES + at
            names.append(bytes(data[start:start + length - 1]).decode('utf-8'))
        sec, nanosec = struct.unpack_from('<iI', data, HEADER_BYTES)
        stamp_ns = sec * 1_000_000_000 + nanosec
        if points == 0:
            return Setpoint(stamp_ns, names, [], [], [], [])
        if points > body // 24:                   # each point takes 24 bytes or more
            return None
        counts = _point_counts(data, offset, body)
        first = point_layout(offset, counts)
        rest = point_layout(first.end, counts)
        # Not more: rmw sizes the buffer by its estimate, which counts the
        # largest alignment padding for every sequence (4 bytes a point more here).
        if first.end + (points - 1) * rest.size > body:
            return None
        if points <= SMALL_POINTS:
            return _unpacked(data, stamp_ns, names, points, counts, first, rest)
        values = [np.empty((points, n)) for n in counts[:3]]
        times = np.empty(points)
        for layout, which in ((first, slice(0, 1)), (rest, slice(1, points))):
            rows, step = len(range(points)[which]), rest.size
            if rows == 0:
                continue
            for k, (count_at, at) in enumerate(layout.fields):
                # Every point's lengths as the first's (walked above).
                if (np.ndarray((rows,), '<u4', data, HEADER_BYTES + count_at,
                               (step,)) != counts[k]).any():
                    return None
                if k < 3 and counts[k]:
                    values[k][which] = np.ndarray((rows, counts[k]), '<f8', data,
                                                  HEADER_BYTES + at, (step, 8))
            sec_ns = np.ndarray((rows, 2), '<u4', data, HEADER_BYTES + layout.time_at, (step, 4))
            times[which] = sec_ns[:, 0].view('<i4') + 1e-9 * sec_ns[:, 1]
    except (IndexError, UnicodeDecodeError, struct.error):
        return None
    positions, velocities, accelerations = (v.tolist() for v in values)
    return Setpoint(stamp_ns, names, times.tolist(), positions, velocities, accelerations)


def _unpacked(data, stamp_ns, names, points, counts, first, rest) -> Optional[Setpoint]:
    """read_setpoint's few points, each unpacked whole; None if one's lengths differ."""
    # Where each count, each sequence and the time fall in a point's unpacked values.
    starts = [0]
    for count in counts:
        starts.append(starts[-1] + 1 + count)
    count_at = starts[:-1]
    times, columns = [], ([], [], [])
    for k in range(points):
        layout = first if k == 0 else rest
        start = first.start if k == 0 else rest.start + (k - 1) * rest.size
        values = layout.packer.unpack_from(data, HEADER_BYTES + start)
        if any(values[at] != count for at, count in zip(count_at, counts)):
            return None
        for column, at, count in zip(columns, count_at, counts):
            column.append(list(values[at + 1:at + 1 + count]))
        sec, nanosec = values[-2], values[-1]
        times.append(sec + 1e-9 * nanosec)
    return Setpoint(stamp_ns, names, times, *columns)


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
