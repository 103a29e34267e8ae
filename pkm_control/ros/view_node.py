"""view_node: a live view of the machine for RViz or Foxglove (a thin adapter).

Publishes ``markers`` (visualization_msgs/MarkerArray) at ``view_rate``:
the rails, sliders, struts and tool point from the latest ``joint_states``
(sensor_msgs/JointState, matched by name, read at this node's own tick),
the work area and the workpiece frame's axes, the admitted path (the
direct kinematics of the ``joint_setpoints`` knots, interpolated between
them as trajectory_node plays them, coloured by lambda) and the executed
path (the direct kinematics of every ``joint_states`` sample, a bounded
trail).  On a machine with a Z slide (a third name in ``joint_names``) the
tool is also drawn at its height: a cube at (P, z) on a line along the base
z axis through P over ``z_range`` (namespace ``z_slide``); the mechanism,
the tool point P and both paths stay in the plane of the mechanism, z = 0.
The geometry is built by :mod:`pkm_control.tools.view`, whose
docstrings give the frames and the colour map; this module only turns it
into messages.

Frames (no tf2): every marker has ``frame_id`` = ``base_frame`` (default
``pkm_base``, as ik_node's), points on z = 0; the workpiece frame is drawn
in base coordinates (namespace ``workpiece_frame``).  A viewer's fixed
frame is ``pkm_base``: ``config/pkm_view.rviz`` is a ready RViz2 config.

Markers (:class:`pkm_control.tools.view.config.MarkerId`): stable namespaces
and ids, always ADD, so each one replaces the marker of the same ns/id; a
line marker with fewer than two points (no path yet) and the struts and tool
when the sliders have no direct kinematics are sent as DELETE.  The first
message starts with a DELETEALL, which clears what an earlier run of the
node left in the viewer.  A marker is sent when it changed (the mechanism
when new feedback came, a path when it grew) and every ``refresh_period``
anyway, for a viewer that joins late.  Stamps are the latest joint_states'.
A new motion (a setpoints window at path time 0) replaces the admitted
path and clears the executed one.

Run: ``view_node --ros-args --params-file config/common.yaml --params-file
config/orthoglide.yaml``.
"""

from __future__ import annotations

import math
import sys
import time

import numpy as np
from geometry_msgs.msg import Point
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import ColorRGBA
from trajectory_msgs.msg import JointTrajectory
from visualization_msgs.msg import Marker, MarkerArray

from pkm_control.contract import Topic
from pkm_control.machine import has_z
from pkm_control.ros.axes import z_range
from pkm_control.ros.common import (SETPOINT_QOS, LeanNode, PolledSubscription,
                                    declare_joint_names, declare_machine, declare_spec,
                                    declare_specs, run_node)
from pkm_control.ros.ik_params import IK_NODE_PARAMETERS
from pkm_control.tools.view import AdmittedPath, Trail, mechanism, tool_path, z_slide
from pkm_control.tools.view.config import VIEW_PARAMETERS, MarkerId
from pkm_control.tools.view.scene import rail_segments, work_area_outline, workpiece_axes

NODE_NAME = 'view_node'
# Every joint_states sample between two ticks feeds the executed path: 200
# is 0.4 s at 500 Hz, more than a tick at the lowest useful view_rate
# leaves.  Best effort, so that reliable and best-effort drives both match.
FEEDBACK_QOS = QoSProfile(depth=200, reliability=ReliabilityPolicy.BEST_EFFORT,
                          durability=DurabilityPolicy.VOLATILE, history=HistoryPolicy.KEEP_LAST)
MARKER_QOS = QoSProfile(depth=5, reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.VOLATILE, history=HistoryPolicy.KEEP_LAST)
# Marker sizes as fractions of the strut length L (m / m).
LINE_WIDTH = {MarkerId.RAILS: 0.012, MarkerId.STRUTS: 0.008, MarkerId.WORK_AREA: 0.004,
              MarkerId.WORKPIECE_AXES: 0.006, MarkerId.ADMITTED_PATH: 0.004,
              MarkerId.EXECUTED_PATH: 0.003, MarkerId.Z_STROKE: 0.004}
SLIDER_SIZE = (0.08, 0.04, 0.03)
TOOL_SIZE = 0.03
COLOUR = {MarkerId.RAILS: (0.6, 0.6, 0.65, 1.0), MarkerId.SLIDER1: (0.2, 0.4, 1.0, 1.0),
          MarkerId.SLIDER2: (0.2, 0.4, 1.0, 1.0), MarkerId.STRUTS: (0.9, 0.9, 0.9, 1.0),
          MarkerId.TOOL: (1.0, 0.5, 0.0, 1.0), MarkerId.WORK_AREA: (1.0, 1.0, 1.0, 0.8),
          MarkerId.EXECUTED_PATH: (0.0, 0.9, 1.0, 1.0), MarkerId.Z_STROKE: (0.6, 0.6, 0.65, 1.0),
          MarkerId.Z_TOOL: (1.0, 0.5, 0.0, 1.0)}
AXIS_COLOURS = ((1.0, 0.0, 0.0, 1.0), (0.0, 1.0, 0.0, 1.0))  # x_w red, y_w green


def _points(array) -> list:
    """Points of rows (x, y) (on z = 0) or (x, y, z)."""
    array = np.asarray(array, float)
    if array.ndim == 2 and array.shape[1] == 3:
        return [Point(x=x, y=y, z=z) for x, y, z in array.tolist()]
    return [Point(x=x, y=y, z=0.0) for x, y in array.reshape(-1, 2).tolist()]


def _colours(array) -> list:
    return [ColorRGBA(r=r, g=g, b=b, a=a) for r, g, b, a in np.asarray(array).tolist()]


class ViewNode(LeanNode):
    """The live view as a ROS node; see the module docstring."""

    def __init__(self, **kwargs):
        super().__init__(NODE_NAME, **kwargs)
        self.machine = declare_machine(self)
        self.joint_names = declare_joint_names(self)
        self.has_z = has_z(self.joint_names)
        self.z_range = z_range(self, self.joint_names)
        base_frame = next(spec for spec in IK_NODE_PARAMETERS if spec.name == 'base_frame')
        self.frame_id = declare_spec(self, base_frame)
        values = declare_specs(self, VIEW_PARAMETERS)
        self.refresh_ns = int(values['refresh_period'] * 1e9)
        self.trail = Trail(values['trail_length'], values['trail_spacing'])
        self.path = AdmittedPath(self.machine, display_points=values['path_points'])
        self.publisher = self.create_publisher(MarkerArray, Topic.MARKERS, MARKER_QOS)
        self.joint_states = PolledSubscription(self, JointState, Topic.JOINT_STATES,
                                               FEEDBACK_QOS)
        # A few windows per motion: a callback costs nothing here.
        self.create_subscription(JointTrajectory, Topic.JOINT_SETPOINTS, self._on_setpoints,
                                 SETPOINT_QOS)
        self._joints = None       # latest measured joints (n,) (m)
        self._stamp = None        # its header stamp
        self._orders = {}         # tuple of message joint names -> our order
        self._sent = {}           # MarkerId -> version sent (paths)
        self._next_refresh_ns = 0
        self._cleared = False
        self.create_timer(1.0 / values['view_rate'], self._tick)
        self.get_logger().info(f'machine {self.machine.describe()}')
        self.get_logger().info(f'{Topic.MARKERS} in frame {self.frame_id} at '
                               f'{values["view_rate"]:g} Hz')

    # ----------------------------------------------------------- inputs
    def _order(self, names) -> list:
        """Indices of our joints in a message's names, or None if one is missing."""
        key = tuple(names)
        if key not in self._orders:
            index = {name: i for i, name in enumerate(key)}
            self._orders[key] = ([index[n] for n in self.joint_names]
                                 if all(n in index for n in self.joint_names) else None)
        return self._orders[key]

    def _take_feedback(self) -> bool:
        rows = []
        for msg, _received in self.joint_states.take_all():
            order = self._order(msg.name)
            if order is None or len(msg.position) != len(msg.name):
                self.get_logger().warn(f'joint_states without {self.joint_names} ignored',
                                       throttle_duration_sec=5.0)
                continue
            rows.append([msg.position[i] for i in order])
            self._stamp = msg.header.stamp
        if not rows:
            return False
        joints = np.array(rows)
        self.trail.extend(tool_path(self.machine.geometry, joints))
        self._joints = joints[-1]
        return True

    def _on_setpoints(self, msg: JointTrajectory) -> None:
        if not msg.points:
            return  # the end of a motion (a stop along what is drawn): nothing new to draw
        order = self._order(msg.joint_names)
        if order is None or not msg.points or \
                any(len(p.positions) != len(msg.joint_names) for p in msg.points):
            self.get_logger().warn(f'joint_setpoints without positions of {self.joint_names} '
                                   f'ignored by the view')
            return
        times = [p.time_from_start.sec + 1e-9 * p.time_from_start.nanosec for p in msg.points]

        def rows(field):
            values = [getattr(p, field) for p in msg.points]
            if any(len(v) != len(msg.joint_names) for v in values):
                return None  # absent (or partial): interpolated without them
            # The paths are drawn in the plane of the mechanism: the sliders.
            return [[v[i] for i in order[:2]] for v in values]
        new_motion = times[0] == 0.0
        try:
            self.path.add_window(times, rows('positions'), rows('velocities'),
                                 rows('accelerations'), new_motion)
        except ValueError as error:
            self.get_logger().warn(f'joint_setpoints ignored by the view: {error}')
            return
        if new_motion:
            self.trail.clear()

    # ----------------------------------------------------------- output
    def _marker(self, key, kind: int, colour=None) -> Marker:
        marker = Marker(ns=key[0], id=key[1], type=kind, action=Marker.ADD)
        marker.header.frame_id = self.frame_id
        if self._stamp is not None:
            marker.header.stamp = self._stamp
        else:
            marker.header.stamp = self.get_clock().now().to_msg()
        marker.pose.orientation.w = 1.0
        width = LINE_WIDTH.get(key)
        if width is not None:
            marker.scale.x = width * self.machine.geometry.strut_length
        r, g, b, a = colour or COLOUR.get(key, (1.0, 1.0, 1.0, 1.0))
        marker.color = ColorRGBA(r=r, g=g, b=b, a=a)
        return marker

    def _line(self, key, kind: int, points, colours=None) -> Marker:
        """A LINE_STRIP / LINE_LIST of ``points`` (M, 2); DELETE if it has fewer than two."""
        marker = self._marker(key, kind)
        if len(points) < 2:
            marker.action = Marker.DELETE
            return marker
        marker.points = _points(points)
        if colours is not None:
            marker.colors = _colours(colours)
        return marker

    def _static_markers(self) -> list:
        geometry, area = self.machine.geometry, self.machine.work_area
        axes = workpiece_axes(area)
        return [self._line(MarkerId.RAILS, Marker.LINE_LIST, rail_segments(geometry)),
                self._line(MarkerId.WORK_AREA, Marker.LINE_STRIP, work_area_outline(area)),
                self._line(MarkerId.WORKPIECE_AXES, Marker.LINE_LIST, axes,
                           np.repeat(AXIS_COLOURS, 2, axis=0))]

    def _mechanism_markers(self) -> list:
        scene = mechanism(self.machine.geometry, self._joints[:2])
        length = self.machine.geometry.strut_length
        markers = []
        for key, slider, angle in zip((MarkerId.SLIDER1, MarkerId.SLIDER2), scene.sliders,
                                      scene.slider_angles):
            marker = self._marker(key, Marker.CUBE)
            marker.pose.position.x, marker.pose.position.y = slider.tolist()
            marker.pose.orientation.z = math.sin(0.5 * angle)
            marker.pose.orientation.w = math.cos(0.5 * angle)
            marker.scale.x, marker.scale.y, marker.scale.z = (s * length for s in SLIDER_SIZE)
            markers.append(marker)
        struts = self._line(MarkerId.STRUTS, Marker.LINE_LIST, scene.struts.reshape(-1, 2))
        tool = self._marker(MarkerId.TOOL, Marker.SPHERE)
        if np.isfinite(scene.tool).all():
            tool.pose.position.x, tool.pose.position.y = scene.tool.tolist()
            tool.scale.x = tool.scale.y = tool.scale.z = TOOL_SIZE * length
        else:
            struts.action = tool.action = Marker.DELETE
            struts.points = []
        markers += [struts, tool]
        if self.has_z:
            markers += self._z_markers(scene.tool, length)
        return markers

    def _z_markers(self, tool, length: float) -> list:
        """The Z slide: its stroke through P and the tool at (P, z); DELETE without P."""
        carriage = self._marker(MarkerId.Z_TOOL, Marker.CUBE)
        if not np.isfinite(tool).all():
            stroke = self._marker(MarkerId.Z_STROKE, Marker.LINE_LIST)
            stroke.action = carriage.action = Marker.DELETE
            return [stroke, carriage]
        segment, at = z_slide(tool, self._joints[2], self.z_range)
        stroke = self._line(MarkerId.Z_STROKE, Marker.LINE_LIST, segment)
        carriage.pose.position.x, carriage.pose.position.y, carriage.pose.position.z = \
            at.tolist()
        carriage.scale.x = carriage.scale.y = carriage.scale.z = TOOL_SIZE * length
        return [stroke, carriage]

    def _path_markers(self, refresh: bool) -> list:
        markers = []
        for key, source in ((MarkerId.ADMITTED_PATH, self.path),
                            (MarkerId.EXECUTED_PATH, self.trail)):
            if refresh or self._sent.get(key) != source.version:
                self._sent[key] = source.version
                colours = self.path.colours() if source is self.path else None
                markers.append(self._line(key, Marker.LINE_STRIP, source.points(), colours))
        return markers

    def _tick(self) -> None:
        fresh = self._take_feedback()
        now_ns = time.monotonic_ns()
        refresh = now_ns >= self._next_refresh_ns
        markers = []
        if not self._cleared:
            clear = Marker(action=Marker.DELETEALL)
            clear.header.frame_id = self.frame_id
            markers.append(clear)
            self._cleared = True
        if refresh:
            self._next_refresh_ns = now_ns + self.refresh_ns
            markers += self._static_markers()
        if self._joints is not None and (fresh or refresh):
            markers += self._mechanism_markers()
        markers += self._path_markers(refresh)
        if markers:
            self.publisher.publish(MarkerArray(markers=markers))


def main(args=None):
    """Run view_node until SIGINT/SIGTERM; the exit code."""
    return run_node(ViewNode, NODE_NAME, args)


if __name__ == '__main__':
    sys.exit(main())
