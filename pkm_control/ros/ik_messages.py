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
from typing import NamedTuple, Optional

from builtin_interfaces.msg import Duration
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PointStamped
from std_msgs.msg import Float64MultiArray, MultiArrayDimension
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from pkm_control.contract import GuardKey, GuardRequest, ToolStateMetrics
from pkm_control.outcome import CommonCode, format_value
from pkm_control.planning import Verdict

__all__ = ['Request', 'target_request', 'path_request', 'trajectory_message',
           'guard_status_message', 'tool_state_messages', 'diagnostics_message']


class Request(NamedTuple):
    """A target or path as plain values: (x, y) per pose (m) and each pose's frame_id."""

    kind: str                      # a GuardRequest value
    points: list
    frames: list
    rejection: Optional[Verdict]   # set when the message itself is refused


def target_request(msg) -> Request:
    """The :class:`Request` of a ``tool_target`` (geometry_msgs/PointStamped)."""
    point = msg.point
    if not math.isfinite(point.z):
        return Request(GuardRequest.TOOL_TARGET, [], [], Verdict(
            CommonCode.NON_FINITE, f'target: z = {point.z!r} is not finite',
            request=GuardRequest.TOOL_TARGET, segment=0))
    return Request(GuardRequest.TOOL_TARGET, [(point.x, point.y)], [msg.header.frame_id], None)


def path_request(msg) -> Request:
    """The :class:`Request` of a ``tool_path`` (nav_msgs/Path); a pose's own frame first."""
    points, frames = [], []
    for pose in msg.poses:
        position = pose.pose.position
        points.append((position.x, position.y))
        frames.append(pose.header.frame_id or msg.header.frame_id)
    return Request(GuardRequest.TOOL_PATH, points, frames or [msg.header.frame_id], None)


def trajectory_message(joint_names, samples) -> JointTrajectory:
    """``joint_setpoints`` of an admitted motion or one of its windows (JointSamples).

    Stamp zero; ``time_from_start`` the motion's path time (0 at the first
    window's start, a continuation's start otherwise); positions (m), velocities (m/s) and
    accelerations (m/s^2) in every point: the trajectory node interpolates
    the quintic Hermite of the three, the curve the guard checked.  The
    setpoints' times are whole nanoseconds already
    (:data:`~pkm_control.planning.setpoints.TIME_QUANTUM`).
    """
    msg = JointTrajectory()
    msg.joint_names = list(joint_names)
    points = []
    for t, q, v, a in zip(samples.times.tolist(), samples.positions.tolist(),
                          samples.velocities.tolist(), samples.accelerations.tolist()):
        sec = int(math.floor(t))
        point = JointTrajectoryPoint(positions=q, velocities=v, accelerations=a)
        point.time_from_start = Duration(sec=sec, nanosec=min(int(round((t - sec) * 1e9)),
                                                              999_999_999))
        points.append(point)
    msg.points = points
    return msg


def guard_status_message(name: str, verdict: Verdict, sequence: int, plan_time: float,
                         windows: int) -> DiagnosticStatus:
    """The ``guard_status`` answering request number ``sequence``.

    Level OK when admitted at the requested feed, WARN when the joint
    limits lowered it, ERROR when rejected; the verdict's keys plus
    ``sequence``, ``plan_time`` (s, wall time of the plan; 0 for BUSY) and
    ``windows`` (how many windows the admitted motion is published in).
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
    status.values = [KeyValue(key=key, value=value) for key, value in values.items()]
    return status


def tool_state_messages(state, stamp, frame_id: str):
    """(``tool_state``, ``tool_state/metrics``) of a ToolState at the feedback's ``stamp``."""
    msg = PointStamped()
    msg.header.stamp = stamp
    msg.header.frame_id = frame_id
    msg.point.x, msg.point.y = float(state.point[0]), float(state.point[1])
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
