"""CDR bytes of the messages the nodes exchange every cycle, without rclpy's conversion.

rclpy's ``publish(msg)`` converts the Python message to its C struct
field by field (an object per JointTrajectoryPoint), then rmw serialises
that struct; ``publish(data)`` with the serialised bytes skips both.  A
take makes a message object likewise.  The messages of every control
cycle, and those on the way from a tool target to the first moving
command, go as bytes:

- :class:`JointStateWriter`: ``joint_commands`` (trajectory_node, each
  cycle) and ``joint_states`` (the simulated axes): the names are written
  once, each message patches the stamp and the values into the same buffer;
- :class:`JointStateReader`: the same two read back (the simulated axes
  take the commands, trajectory_node and ik_node the joint states);
- :class:`JointTrajectoryWriter`: ``joint_setpoints`` (ik_node), the
  points of a large message written as strided numpy views, as
  :func:`pkm_control.ros.setpoint_intake.read_setpoint` reads them.

The layout is XCDR1, little endian (what Fast DDS and rmw send): a 4-byte
encapsulation header, then the fields in order, each aligned to its size
(strings and sequence lengths to 4, float64 values to 8) counted from the
end of that header; a string is its byte length with the NUL, the bytes,
the NUL; an empty sequence is its length alone.  Padding is written as
zeros (rmw leaves it as it finds it).  The shared helpers here are also
those of the readers (``setpoint_intake``, ``ik_messages``).
"""

from __future__ import annotations

import functools
import math
import struct
from typing import NamedTuple, Optional

import numpy as np
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState

__all__ = ['CDR_LE', 'HEADER_BYTES', 'SMALL_POINTS', 'align', 'read_u32', 'JointStateValues',
           'JointStateReader', 'joint_state_values', 'JointStateWriter', 'PointLayout',
           'point_layout', 'JointTrajectoryWriter']

#: The encapsulation of little-endian CDR (the first two of its four bytes).
CDR_LE = b'\x00\x01'

#: Bytes before the body: the encapsulation, from which nothing is aligned.
HEADER_BYTES = 4

#: Up to this many points a JointTrajectory is packed and unpacked point by
#: point with struct (a tool target's few knots), more as strided numpy views.
SMALL_POINTS = 16

_U32 = struct.Struct('<I')
_STAMP = struct.Struct('<iI')
_NS = 1_000_000_000


def align(offset: int, size: int) -> int:
    """``offset`` (bytes into the body) rounded up to a multiple of ``size``."""
    return -(-offset // size) * size


def read_u32(data, offset: int) -> int:
    """The uint32 at ``offset`` of the body; IndexError past its end."""
    if offset + 4 > len(data) - HEADER_BYTES:
        raise IndexError(offset)
    return _U32.unpack_from(data, HEADER_BYTES + offset)[0]


class JointStateValues(NamedTuple):
    """A sensor_msgs/JointState as the nodes use it: the stamp (ns, 0: none) and lists."""

    stamp_ns: int
    name: list
    position: list
    velocity: list
    effort: list


class JointStateReader:
    """Values of serialised sensor_msgs/JointState messages, one stream's (it keeps its names).

    rclpy's take of a JointState makes its message object (about 30 us a
    message here); a node that reads a 500 Hz stream each cycle takes the
    bytes and reads the values with :meth:`read`.  A stream's names do not
    change from one message to the next: the same name bytes as the message
    before give the names decoded then.
    """

    def __init__(self):
        self._names = (None, ())  # the last names: as bytes, as decoded

    def read(self, data) -> JointStateValues:
        """The values of ``data``: read from the bytes, or by rclpy if they are not as expected.

        rclpy's deserialisation reads what :meth:`read_bytes` does not (it
        raises on bytes that are no JointState, as a take would have).
        """
        values = self.read_bytes(data)
        if values is None:
            values = joint_state_values(deserialize_message(data, JointState))
        return values

    def read_bytes(self, data) -> Optional[JointStateValues]:
        """The values of a little-endian CDR JointState, or None.

        None if the bytes are shorter than they say or a name is not UTF-8.
        """
        body = len(data) - HEADER_BYTES
        if body < 16 or bytes(data[:2]) != CDR_LE:
            return None
        try:
            sec, nanosec = _STAMP.unpack_from(data, HEADER_BYTES)
            offset = align(12 + read_u32(data, 8), 4)  # after the stamp and the frame_id
            count = read_u32(data, offset)
            if count > body // 5:                      # each name takes 5 bytes or more
                return None
            names_at = offset = offset + 4
            spans = []
            for _ in range(count):
                length = read_u32(data, offset)
                if length == 0 or offset + 4 + length > body:
                    return None
                spans.append((HEADER_BYTES + offset + 4, length - 1))
                offset = align(offset + 4 + length, 4)
            raw_names = bytes(data[HEADER_BYTES + names_at:HEADER_BYTES + offset])
            if raw_names == self._names[0]:
                names = list(self._names[1])
            else:
                names = [bytes(data[at:at + length]).decode('utf-8') for at, length in spans]
                self._names = (raw_names, tuple(names))
            sequences = []
            for _ in range(3):  # position, velocity, effort
                offset = align(offset, 4)
                length = read_u32(data, offset)
                at = align(offset + 4, 8) if length else offset + 4
                offset = at + 8 * length
                if offset > body:
                    return None
                sequences.append(list(struct.unpack_from(f'<{length}d', data,
                                                         HEADER_BYTES + at)))
        except (IndexError, UnicodeDecodeError, struct.error):
            return None
        return JointStateValues(sec * _NS + nanosec, names, *sequences)


def joint_state_values(msg) -> JointStateValues:
    """The :class:`JointStateValues` of a deserialised sensor_msgs/JointState."""
    stamp = msg.header.stamp
    return JointStateValues(stamp.sec * _NS + stamp.nanosec, list(msg.name), list(msg.position),
                            list(msg.velocity), list(msg.effort))


def _pad(body: bytearray, size: int) -> None:
    body.extend(bytes(align(len(body), size) - len(body)))


def _string(body: bytearray, text: str) -> None:
    raw = text.encode('utf-8') + b'\x00'
    _pad(body, 4)
    body.extend(_U32.pack(len(raw)))
    body.extend(raw)


def _header(body: bytearray, frame_id: str) -> None:
    """std_msgs/Header with a zero stamp (the caller patches it at body offset 0)."""
    body.extend(bytes(8))
    _string(body, frame_id)


def _string_sequence(body: bytearray, texts) -> None:
    _pad(body, 4)
    body.extend(_U32.pack(len(texts)))
    for text in texts:
        _string(body, text)


def _float64_sequence(body: bytearray, count: int) -> int:
    """A sequence of ``count`` zeros; the body offset of its values."""
    _pad(body, 4)
    body.extend(_U32.pack(count))
    if count:
        _pad(body, 8)
    at = len(body)
    body.extend(bytes(8 * count))
    return at


def _split_stamp(stamp_ns: int) -> tuple:
    return stamp_ns // _NS, stamp_ns % _NS


class JointStateWriter:
    """Serialised sensor_msgs/JointState of fixed joint names: position and velocity, no effort.

    :param names: The joint names, in the order of the values.
    :param frame_id: ``header.frame_id``.

    The names are written once; :meth:`serialise` patches the stamp and the
    values into the same buffer and returns a copy of it (1 us for three
    joints, where rclpy's conversion took 8).
    """

    def __init__(self, names, frame_id: str = ''):
        self.names = list(names)
        body = bytearray()
        _header(body, frame_id)
        _string_sequence(body, self.names)
        count = len(self.names)
        self._position_at = HEADER_BYTES + _float64_sequence(body, count)
        self._velocity_at = HEADER_BYTES + _float64_sequence(body, count)
        _float64_sequence(body, 0)  # effort
        self._buffer = bytearray(CDR_LE + b'\x00\x00') + body
        self._values = struct.Struct(f'<{count}d')

    def serialise(self, stamp_ns: int, position, velocity) -> bytes:
        """The message stamped ``stamp_ns`` (ns since the epoch of its clock).

        :param position: (m) one per name.
        :param velocity: (m/s) one per name.
        """
        buffer = self._buffer
        _STAMP.pack_into(buffer, HEADER_BYTES, *_split_stamp(stamp_ns))
        self._values.pack_into(buffer, self._position_at, *position)
        self._values.pack_into(buffer, self._velocity_at, *velocity)
        return bytes(buffer)


# A JointTrajectoryPoint: positions, velocities, accelerations, effort
# (each a length, then its float64s 8-aligned), then time_from_start
# (int32 sec, uint32 nanosec).


class PointLayout(NamedTuple):
    """Where a point's fields lie, in body offsets, for the point that starts at ``start``."""

    start: int
    fields: tuple   # (length offset, values offset) of each of the four sequences
    time_at: int
    end: int
    packer: struct.Struct  # the point from ``start`` to ``end``, padding as zeros

    @property
    def size(self) -> int:
        """The point's bytes, its padding included."""
        return self.end - self.start


@functools.lru_cache(maxsize=256)  # a node meets a few: one per (start, lengths)
def point_layout(start: int, counts: tuple) -> PointLayout:
    """Where the fields of a point of sequences of ``counts`` lie when it starts at ``start``."""
    fields, offset, fmt = [], start, ['<']
    for count in counts:
        at = align(offset, 4)
        values = align(at + 4, 8) if count else at + 4
        fields.append((at, values))
        fmt += [f'{at - offset}x', 'I', f'{values - at - 4}x', f'{count}d']
        offset = values + 8 * count
    time_at = align(offset, 4)
    fmt += [f'{time_at - offset}x', 'iI']
    return PointLayout(start, tuple(fields), time_at, time_at + 8, struct.Struct(''.join(fmt)))


def _rows(values, points: int) -> np.ndarray:
    """``values`` as an array of ``points`` rows (of no columns if it is empty)."""
    values = np.asarray(values, dtype=float)
    if values.ndim == 2:
        return values
    return values.reshape(points, -1 if values.size else 0)


class JointTrajectoryWriter:
    """Serialised trajectory_msgs/JointTrajectory of fixed joint names, points of equal lengths.

    :param joint_names: The joints, in the order of each point's values.
    :param frame_id: ``header.frame_id``.

    A point's layout depends only on its lengths and on where it starts
    modulo 8: after the first, every point is laid out as the second, one
    stride apart.  A message of up to
    :attr:`SMALL_POINTS` points is packed point by point (a tool target's
    few knots: 10 us, where building the message for rclpy took 40), a
    larger one as strided numpy views (5000 knots: 0.2 ms instead of 80).
    """

    #: Up to this many points a message is packed point by point.
    SMALL_POINTS = SMALL_POINTS

    def __init__(self, joint_names, frame_id: str = ''):
        self.joint_names = list(joint_names)
        body = bytearray()
        _header(body, frame_id)
        _string_sequence(body, self.joint_names)
        _pad(body, 4)
        self._prefix = bytes(CDR_LE + b'\x00\x00') + body  # the point count follows
        self._first = len(body) + 4

    def _classes(self, counts: tuple) -> tuple:
        """(the first point's layout, the second's) for sequences of ``counts``."""
        first = point_layout(self._first, counts)
        # The second starts where the first ends and takes a multiple of 8
        # bytes, whatever the lengths (test_cdr tries each combination of
        # empty and non-empty sequences): the rest repeat it.
        return first, point_layout(first.end, counts)

    def serialise(self, times, positions, velocities, accelerations, stamp_ns: int = 0) -> bytes:
        """The message of N points.

        :param times: (N,) each point's ``time_from_start`` (s), >= 0:
            written as whole seconds and nanoseconds (rounded, at most
            999 999 999).
        :param positions: (N, n) (m).
        :param velocities: (N, n) (m/s), or (N, 0).
        :param accelerations: (N, n) (m/s^2), or (N, 0).
        :param stamp_ns: ``header.stamp`` (ns; 0, the default: none).
        """
        times = np.asarray(times, dtype=float).reshape(-1)
        points = len(times)
        values = [_rows(v, points) for v in (positions, velocities, accelerations)]
        counts = (*(v.shape[1] for v in values), 0)
        first, rest = self._classes(counts)
        end = first.start + (first.size + (points - 1) * rest.size if points else 0)
        buffer = bytearray(HEADER_BYTES + end)
        buffer[:len(self._prefix)] = self._prefix
        _STAMP.pack_into(buffer, HEADER_BYTES, *_split_stamp(int(stamp_ns)))
        _U32.pack_into(buffer, HEADER_BYTES + self._first - 4, points)
        if points <= self.SMALL_POINTS:
            for k, (t, q, v, a) in enumerate(zip(times.tolist(), *(v.tolist() for v in values))):
                sec = math.floor(t)
                nanosec = min(round((t - sec) * 1e9), _NS - 1)
                layout = first if k == 0 else rest
                start = first.start if k == 0 else rest.start + (k - 1) * rest.size
                layout.packer.pack_into(buffer, HEADER_BYTES + start, counts[0], *q, counts[1],
                                        *v, counts[2], *a, 0, sec, nanosec)
            return bytes(buffer)
        seconds = np.floor(times)
        nanoseconds = np.minimum(np.round((times - seconds) * 1e9), _NS - 1)
        for layout, which in ((first, slice(0, 1)), (rest, slice(1, points))):
            rows, step = len(range(points)[which]), layout.size
            if rows == 0:
                continue
            for k, (count_at, values_at) in enumerate(layout.fields):
                np.ndarray((rows,), '<u4', buffer, HEADER_BYTES + count_at, (step,))[:] = \
                    counts[k]
                if k < 3 and counts[k]:
                    np.ndarray((rows, counts[k]), '<f8', buffer, HEADER_BYTES + values_at,
                               (step, 8))[:] = values[k][which]
            at = HEADER_BYTES + layout.time_at
            np.ndarray((rows,), '<i4', buffer, at, (step,))[:] = seconds[which]
            np.ndarray((rows,), '<u4', buffer, at + 4, (step,))[:] = nanoseconds[which]
        return bytes(buffer)
