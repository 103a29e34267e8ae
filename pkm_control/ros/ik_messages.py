"""ik_node's message conversions: requests in, setpoints and status out.

Between ROS messages and the guard's plain values (:mod:`pkm_control.planning`):
a ``tool_target`` or ``tool_path`` becomes points and frame ids, a
:class:`~pkm_control.planning.JointSamples` a ``joint_setpoints``
JointTrajectory, a :class:`~pkm_control.planning.Verdict` a
``guard_status`` DiagnosticStatus, a :class:`~pkm_control.planning.ToolState`
the ``tool_state`` and ``tool_state/metrics`` messages.
"""

from __future__ import annotations

import math
import struct
from typing import NamedTuple, Optional

import numpy as np

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PointStamped
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from pkm_control.contract import GuardKey, GuardRequest, ToolStateMetrics
from pkm_control.outcome import CommonCode, format_value
from pkm_control.planning import GuardCode, Verdict
from pkm_control.ros.cdr import CDR_LE, HEADER_BYTES, align

__all__ = ['Request', 'target_request', 'jog_request', 'jog_increment_request',
           'joint_jog_request', 'path_request',
           'path_request_from_cdr', 'path_pose_count',
           'guard_status_message', 'tool_state_messages', 'diagnostics_message']


class Request(NamedTuple):
    """A target or path as plain values: (x, y, z) per pose (m) and each pose's frame_id."""

    kind: str                      # a GuardRequest value
    points: object                 # a list of (x, y, z), or an (N, 3) array
    frames: list
    rejection: Optional[Verdict]   # set when the message itself is refused
    # A jog's velocity (m/s) or displacement (m) (x, y, z) in frames[0] (a joint jog's per
    # joint); None for a target or path.
    vector: Optional[tuple] = None


def request_stamp(msg) -> float:
    """A request's header.stamp (s, ROS time; 0.0 if unset), echoed in its ``guard_status``.

    ``msg`` is a message object or a serialised (CDR) message: the stamp
    (int32 sec, uint32 nanosec) comes first in both tool_target and tool_path.
    """
    if isinstance(msg, (bytes, bytearray, memoryview)):
        if len(msg) < HEADER_BYTES + 8:
            return 0.0
        sec, nanosec = struct.unpack_from('<iI', msg, HEADER_BYTES)
    else:
        sec, nanosec = msg.header.stamp.sec, msg.header.stamp.nanosec
    return sec + nanosec * 1e-9


def target_request(msg) -> Request:
    """The :class:`Request` of a ``tool_target`` (geometry_msgs/PointStamped)."""
    point = msg.point
    if not math.isfinite(point.z):
        return Request(GuardRequest.TOOL_TARGET, [], [], Verdict(
            CommonCode.NON_FINITE, f'target: z = {point.z!r} is not finite',
            request=GuardRequest.TOOL_TARGET, segment=0))
    return Request(GuardRequest.TOOL_TARGET, [(point.x, point.y, point.z)],
                   [msg.header.frame_id], None)


def _jog(kind: str, values: dict, frame: str, unit: str) -> Request:
    """A jog's Request from its fields (name -> value): x, y, z first, then those that must be 0.

    The vector is (x, y, z); whether the machine can move z (the Z slide)
    is the node's to say (:func:`~pkm_control.ros.ik_node` refuses a z on a
    machine without it).
    """
    for name, value in values.items():
        if not math.isfinite(value):
            return Request(kind, [], [frame], Verdict(
                CommonCode.NON_FINITE, f'{kind} refused: {name} = {value!r} is not finite',
                request=kind))
    for name, value in list(values.items())[3:]:
        if value != 0.0:
            return Request(kind, [], [frame], Verdict(
                GuardCode.UNSUPPORTED_JOG_AXIS,
                f'{kind} refused: {name} = {value!r} {unit}: the tool jogs x, y and z only '
                f'({", ".join(list(values)[3:])} must be 0)', request=kind))
    x, y, z = list(values.values())[:3]
    return Request(kind, [], [frame], None, (x, y, z))


def jog_request(msg) -> Request:
    """The :class:`Request` of a ``jog`` (geometry_msgs/TwistStamped): linear x, y, z in m/s."""
    linear, angular = msg.twist.linear, msg.twist.angular
    return _jog(GuardRequest.JOG, {
        'twist.linear.x': linear.x, 'twist.linear.y': linear.y, 'twist.linear.z': linear.z,
        'twist.angular.x': angular.x, 'twist.angular.y': angular.y,
        'twist.angular.z': angular.z}, msg.header.frame_id, 'm/s or rad/s')


def jog_increment_request(msg) -> Request:
    """The :class:`Request` of a ``jog_increment`` (geometry_msgs/PointStamped): dx, dy, dz (m)."""
    point = msg.point
    return _jog(GuardRequest.JOG_INCREMENT, {'point.x': point.x, 'point.y': point.y,
                                             'point.z': point.z}, msg.header.frame_id, 'm')


def joint_jog_request(msg, joint_names) -> Request:
    """The :class:`Request` of a ``jog_joints`` (sensor_msgs/JointState): velocity (m/s) by name.

    ``vector`` holds the velocities in the order of ``joint_names``; a slider
    not named moves at 0.
    """
    kind = GuardRequest.JOG_JOINTS
    names, velocities = list(msg.name), list(msg.velocity)
    if len(velocities) != len(names):
        return Request(kind, [], [''], Verdict(
            CommonCode.WRONG_LENGTH,
            f'{kind} refused: {len(names)} names but {len(velocities)} velocities',
            request=kind))
    unknown = [n for n in names if n not in joint_names]
    if unknown:
        return Request(kind, [], [''], Verdict(
            GuardCode.MISSING_COORDINATE, f'{kind} refused: name {unknown} is not a slider '
            f'of this machine ({", ".join(joint_names)})', request=kind))
    by_name = dict(zip(names, velocities))
    vector = tuple(float(by_name.get(n, 0.0)) for n in joint_names)
    for name, value in zip(joint_names, vector):
        if not math.isfinite(value):
            return Request(kind, [], [''], Verdict(
                CommonCode.NON_FINITE, f'{kind} refused: velocity of {name} = {value!r} is '
                f'not finite', request=kind))
    return Request(kind, [], [''], None, vector)


def path_request(msg) -> Request:
    """The :class:`Request` of a ``tool_path`` (nav_msgs/Path); a pose's own frame first."""
    points, frames = [], []
    for pose in msg.poses:
        position = pose.pose.position
        points.append((position.x, position.y, position.z))
        frames.append(pose.header.frame_id or msg.header.frame_id)
    return Request(GuardRequest.TOOL_PATH, points, frames or [msg.header.frame_id], None)


# A serialised nav_msgs/Path: CDR little endian after a 4-byte encapsulation
# header; offsets and alignment below are relative to the body after it (ros/cdr.py).
_POSE_BYTES = 7 * 8   # position (3) and orientation (4) float64


def path_request_from_cdr(data: bytes) -> Request:
    """The :class:`Request` of a serialised ``tool_path`` (nav_msgs/Path, CDR).

    What :func:`path_request` gives from the deserialised message, without
    making a Python object per pose: when every pose's frame_id has the
    same length (all empty, as usual), the poses lie at a constant stride
    and their positions are read as one numpy view.  Otherwise the message
    is deserialised with rclpy and converted pose by pose.
    """
    layout = _uniform_poses(data)
    if layout is None:
        from nav_msgs.msg import Path
        from rclpy.serialization import deserialize_message
        return path_request(deserialize_message(data, Path))
    header_frame, points, frames = layout
    return Request(GuardRequest.TOOL_PATH, points, frames, None)


def path_pose_count(data) -> Optional[int]:
    """The pose count of a serialised ``tool_path`` (nav_msgs/Path, CDR), read from its header.

    A few bytes are read, whatever the size: the count follows the stamp and
    the header's frame_id.  None if the bytes are not a little-endian CDR
    Path that long (the full reader then says what is wrong).
    """
    if len(data) < HEADER_BYTES + 16 or bytes(data[:2]) != CDR_LE:
        return None
    frame_length = struct.unpack_from('<I', data, HEADER_BYTES + 8)[0]
    offset = align(12 + frame_length, 4)
    if HEADER_BYTES + offset + 4 > len(data):
        return None
    return struct.unpack_from('<I', data, HEADER_BYTES + offset)[0]


def _uniform_poses(data):
    """(header frame_id, points (N, 3), frames) of a CDR Path at a constant stride, or None."""
    if len(data) < HEADER_BYTES + 16 or data[:2] != CDR_LE:
        return None

    def u32(offset):
        return struct.unpack_from('<I', data, HEADER_BYTES + offset)[0]

    def text(offset, length):  # a CDR string's characters without its terminating 0
        start = HEADER_BYTES + offset
        return data[start:start + max(length - 1, 0)].decode('utf-8', 'replace')
    body = len(data) - HEADER_BYTES
    frame_length = u32(8)                  # after the stamp (sec, nanosec)
    header_frame = text(12, frame_length)
    offset = align(12 + frame_length, 4)
    if offset + 4 > body:
        return None
    count = u32(offset)
    first = offset + 4
    if count == 0:
        return header_frame, np.empty((0, 3)), [header_frame]
    if first + 12 > body:
        return None
    length = u32(first + 8)
    first_position = align(first + 12 + length, 8)
    first_end = first_position + _POSE_BYTES
    # From the second pose on, every pose starts 8-aligned: one stride.
    position = align(12 + length, 8)
    stride = position + _POSE_BYTES
    end = first_end + stride * (count - 1)
    if not 0 <= body - end < 8:
        return None
    rest = count - 1
    points = np.empty((count, 3))
    points[0] = np.frombuffer(data, '<f8', 3, HEADER_BYTES + first_position)
    frames = [text(first + 12, length) or header_frame]
    if rest:
        lengths = np.ndarray((rest,), '<u4', data, HEADER_BYTES + first_end + 8, (stride,))
        if (lengths != length).any():
            return None
        points[1:] = np.ndarray((rest, 3), '<f8', data, HEADER_BYTES + first_end + position,
                                (stride, 8))
    if length <= 1:
        return header_frame, points, frames * count
    if rest:
        characters = np.ndarray((rest, length - 1), np.uint8, data,
                                HEADER_BYTES + first_end + 12, (stride, 1))
        names, which = np.unique(characters, axis=0, return_inverse=True)
        names = [row.tobytes().decode('utf-8', 'replace') for row in names]
        frames += [names[k] for k in which.reshape(-1).tolist()]
    return header_frame, points, frames


def guard_status_message(name: str, verdict: Verdict, sequence: int, plan_time: float,
                         windows: int, stamp: float = 0.0,
                         counts: Optional[dict] = None) -> DiagnosticStatus:
    """The ``guard_status`` answering request number ``sequence``.

    Level OK when admitted at the requested feed, WARN when the joint
    limits lowered it, ERROR when rejected; the verdict's keys plus
    ``sequence``, ``plan_time`` (s, wall time of the plan; 0 for BUSY) and
    ``windows`` (how many windows the admitted motion is published in) and
    ``request_stamp`` (the request's header.stamp, s: a sender knows its
    answer by it); with ``counts`` (GuardKey count key -> int) those too.
    """
    status = DiagnosticStatus()
    status.name = name
    status.level = (DiagnosticStatus.OK if verdict.accepted and not verdict.feed_limited
                    else DiagnosticStatus.WARN if verdict.accepted
                    else DiagnosticStatus.ERROR)
    status.message = verdict.reason
    values = verdict.key_values()
    values[GuardKey.SEQUENCE] = str(sequence)
    values[GuardKey.PLAN_TIME] = format_value(float(plan_time))
    values[GuardKey.WINDOWS] = str(windows)
    values[GuardKey.REQUEST_STAMP] = format_value(float(stamp))
    for key, count in (counts or {}).items():
        values[key] = str(int(count))
    status.values = [KeyValue(key=key, value=value) for key, value in values.items()]
    return status


def tool_state_messages(state, stamp, frame_id: str):
    """(``tool_state``, ``tool_state/metrics``) of a ToolState at the feedback's ``stamp``."""
    msg = PointStamped()
    msg.header.stamp = stamp
    msg.header.frame_id = frame_id
    msg.point.x, msg.point.y = float(state.point[0]), float(state.point[1])
    msg.point.z = 0.0 if state.z is None else float(state.z)  # the Z slide (identity)
    metrics = Float64MultiArray()
    metrics.layout.dim = [MultiArrayDimension(label=ToolStateMetrics.LABEL, size=4, stride=4)]
    data = [0.0] * 4
    data[ToolStateMetrics.LAMBDA1] = state.lambda1
    data[ToolStateMetrics.LAMBDA2] = state.lambda2
    data[ToolStateMetrics.PARALLEL_DISTANCE] = state.parallel_distance
    data[ToolStateMetrics.SERIAL_DISTANCE] = state.serial_distance
    metrics.data = data
    return msg, metrics


def diagnostics_message(name: str, hardware_id: str, problems, values: dict,
                        stamp) -> DiagnosticArray:
    """``/diagnostics``: WARN naming the ``problems`` if any, else OK 'ready'."""
    status = DiagnosticStatus(name=name, hardware_id=hardware_id)
    status.level = DiagnosticStatus.WARN if problems else DiagnosticStatus.OK
    status.message = '; '.join(problems) if problems else 'ready'
    status.values = [KeyValue(key=k, value=v) for k, v in values.items()]
    array = DiagnosticArray(status=[status])
    array.header.stamp = stamp
    return array
