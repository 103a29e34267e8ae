"""Hostile messages, built without trusting the code under test.

Plain builders of ROS messages (imported lazily, so that the module loads
without a ROS environment until a message is made) and of the CDR bytes of
a ``nav_msgs/Path`` with many poses: 10^6 PoseStamped objects would take
rclpy a minute to build and serialise, the bytes take numpy a few ms.  The
layout follows the CDR rules (little endian, 4-byte encapsulation header,
each primitive aligned to its size from the end of that header); a test
checks it against ``rclpy.serialization.serialize_message``.
"""

from __future__ import annotations

import struct

import numpy as np

__all__ = ['target', 'path', 'path_cdr', 'program', 'setpoints', 'twist', 'increment',
           'joint_jog', 'joint_state', 'status', 'CDR_LE']

CDR_LE = b'\x00\x01\x00\x00'  # CDR encapsulation: little endian, no options


def _stamp(header, stamp):
    if stamp is not None:
        header.stamp = stamp


def target(x, y, z=0.0, frame='', stamp=None):
    """A geometry_msgs/PointStamped (any float, any frame string)."""
    from geometry_msgs.msg import PointStamped
    msg = PointStamped()
    _stamp(msg.header, stamp)
    msg.header.frame_id = frame
    msg.point.x, msg.point.y, msg.point.z = float(x), float(y), float(z)
    return msg


def path(points, frame='', pose_frames=None, stamp=None):
    """A nav_msgs/Path of (N, 2) or (N, 3) points (z 0 when 2), one frame per pose if given."""
    from geometry_msgs.msg import PoseStamped
    from nav_msgs.msg import Path
    msg = Path()
    _stamp(msg.header, stamp)
    msg.header.frame_id = frame
    for k, point in enumerate(points):
        pose = PoseStamped()
        pose.header.frame_id = frame if pose_frames is None else pose_frames[k]
        position = pose.pose.position
        position.x, position.y = float(point[0]), float(point[1])
        position.z = float(point[2]) if len(point) > 2 else 0.0
        pose.pose.orientation.w = 1.0
        msg.poses.append(pose)
    return msg


def _align(offset: int, size: int) -> int:
    return -(-offset // size) * size


def path_cdr(points, frame: str = '', sec: int = 0, nanosec: int = 0) -> bytes:
    """The CDR bytes of a nav_msgs/Path: (N, 3) points, every pose's frame_id empty.

    Each pose: stamp (2 x 4 bytes), frame_id (length 1 and its 0 byte), then
    the position and orientation (7 float64, 8-aligned).
    """
    points = np.asarray(points, dtype=float).reshape(-1, 3)
    name = frame.encode('utf-8') + b'\x00'
    body = bytearray(struct.pack('<iII', sec, nanosec, len(name)) + name)
    body += b'\x00' * (_align(len(body), 4) - len(body))
    body += struct.pack('<I', len(points))
    head = len(body)
    # The first pose's header starts 4-aligned; its pose 8-aligned after 13 bytes.
    first = _align(head + 13, 8) - head
    stride = _align(13, 8) + 56 if first == _align(13, 8) else None
    out = bytearray(body)
    if len(points):
        pose_head = struct.pack('<iII', 0, 0, 1) + b'\x00'
        if stride is None:
            # The header's end is not 8-aligned: the first pose has its own padding,
            # the others the common stride (their headers start 8-aligned).
            block = pose_head + b'\x00' * (first - 13)
            first_pose = block + np.array([*points[0], 0.0, 0.0, 0.0, 1.0]).tobytes()
            out += first_pose
            rest = points[1:]
        else:
            rest = points
        if len(rest):
            stride = _align(13, 8) + 56
            records = np.zeros((len(rest), stride), dtype=np.uint8)
            records[:, :13] = np.frombuffer(pose_head, dtype=np.uint8)
            values = np.zeros((len(rest), 7))
            values[:, :3] = rest
            values[:, 6] = 1.0
            records[:, stride - 56:] = values.view(np.uint8).reshape(len(rest), 56)
            out += records.tobytes()
    return CDR_LE + bytes(out)


def program(text: str):
    """A std_msgs/String with the program text."""
    from std_msgs.msg import String
    return String(data=text)


def setpoints(names, times, positions, velocities=None, accelerations=None):
    """A trajectory_msgs/JointTrajectory: one knot per time (s), rows of values per joint."""
    from builtin_interfaces.msg import Duration
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint
    msg = JointTrajectory(joint_names=list(names))
    for k, t in enumerate(times):
        point = JointTrajectoryPoint()
        point.positions = [float(v) for v in positions[k]]
        if velocities is not None:
            point.velocities = [float(v) for v in velocities[k]]
        if accelerations is not None:
            point.accelerations = [float(v) for v in accelerations[k]]
        seconds = float(t)
        whole = int(np.floor(seconds))
        point.time_from_start = Duration(sec=max(min(whole, 2**31 - 1), -2**31),
                                         nanosec=int(round((seconds - whole) * 1e9)) % 10**9)
        msg.points.append(point)
    return msg


def twist(vx, vy, vz=0.0, angular=(0.0, 0.0, 0.0), frame='', stamp=None):
    """A geometry_msgs/TwistStamped (a continuous jog)."""
    from geometry_msgs.msg import TwistStamped
    msg = TwistStamped()
    _stamp(msg.header, stamp)
    msg.header.frame_id = frame
    msg.twist.linear.x, msg.twist.linear.y, msg.twist.linear.z = float(vx), float(vy), float(vz)
    msg.twist.angular.x, msg.twist.angular.y, msg.twist.angular.z = (float(a) for a in angular)
    return msg


def increment(dx, dy, dz=0.0, frame='', stamp=None):
    """A geometry_msgs/PointStamped on jog_increment."""
    return target(dx, dy, dz, frame, stamp)


def joint_jog(names, velocities, positions=()):
    """A sensor_msgs/JointState on jog_joints (velocity per slider name)."""
    from sensor_msgs.msg import JointState
    return JointState(name=list(names), velocity=[float(v) for v in velocities],
                      position=[float(v) for v in positions])


def joint_state(names, positions, velocities=(), stamp=None):
    """A sensor_msgs/JointState as the drives publish it (any names, any lengths)."""
    from sensor_msgs.msg import JointState
    msg = JointState(name=list(names), position=[float(v) for v in positions],
                     velocity=[float(v) for v in velocities])
    _stamp(msg.header, stamp)
    return msg


def status(name, level, pairs, message=''):
    """A diagnostic_msgs/DiagnosticStatus of (key, value) text ``pairs`` at ``level`` (0-255)."""
    from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
    return DiagnosticStatus(name=name, level=bytes([int(level) % 256]), message=message,
                            values=[KeyValue(key=k, value=v) for k, v in pairs])
