"""ik_node: guarded inverse kinematics over ROS (a thin adapter over pkm_control.planning).

Subscribes ``tool_target`` (geometry_msgs/PointStamped) and ``tool_path``
(nav_msgs/Path), in the workpiece frame (``workpiece_frame``, or an empty
frame_id) or the base frame (``base_frame``, transformed), plus
``joint_states`` (sensor_msgs/JointState, matched by name; best effort, so
reliable and best-effort publishers both match) and ``trajectory_status``.
Every target or path is checked as a whole by :class:`pkm_control.planning.Guard`
from the current tool position (direct kinematics of the latest
``joint_states``); an admitted motion goes out as one
``joint_setpoints`` (trajectory_msgs/JointTrajectory: stamp zero = start on
receipt, points[0] the start state, positions and velocities in every
point).  Exactly one ``guard_status`` (diagnostic_msgs/DiagnosticStatus,
reliable, transient local) answers each request, with the verdict's keys
(see :meth:`pkm_control.planning.Verdict.key_values`) and ``sequence``.

Monitoring: ``tool_state`` (geometry_msgs/PointStamped, workpiece frame, the
stamp of the joint_states it comes from) and ``tool_state/metrics``
(std_msgs/Float64MultiArray, data = [lambda1, lambda2, parallel_distance,
serial_distance], the labels in layout.dim[0].label), both at most
``tool_state_rate`` and only when new feedback came; ``/diagnostics`` at 1 Hz.

The start is the direct kinematics of the measured joints, snapped onto
the joint range and the work area when it lies outside by no more than
``start_tolerance`` (encoder quantisation at a corner); farther out, the
guard rejects the motion at sample 0.

A request is BUSY (nothing published) while a motion it published is
running: until its planned end, and for as long after as
``trajectory_status`` says moving or stopping; a trajectory_status of
holding or fault, or idle after moving, ends it earlier (a stop ends it).
Parameter changes are refused while busy, and when they would make the
configuration inconsistent (the reason names the parameter and the bound).
A geometry change keeps the work area (the workpiece does not move) and is
refused if the new geometry cannot reach all of it.

Corners: with ``blend_tolerance`` 0 (the default) the tool stops exactly at
every vertex of a path; with ``blend_tolerance`` > 0 (the YAML files: 20 um)
corners turning by at most ``blend_max_angle`` are blended within that
distance and the speed runs on through them, and the guard checks and
times the blended path that is executed (``guard_status`` adds
``blended_corners`` and ``exact_stops``).

Shutdown: SIGINT and SIGTERM end the node with exit code 0 (see ``main``).

The node's helpers: :mod:`~pkm_control.ros.ik_params` (the parameters,
declared from ``planning.GUARD_PARAMETERS`` and ``IK_NODE_PARAMETERS``, and a
change checked as a whole), :mod:`~pkm_control.ros.ik_messages` (message
conversions) and :mod:`~pkm_control.ros.ik_motion` (whether a motion runs).

Run: ``ik_node --ros-args --params-file config/common.yaml --params-file
config/orthoglide.yaml``.
"""

from __future__ import annotations

import math
import sys
import time

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import PointStamped
from nav_msgs.msg import Path
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from trajectory_msgs.msg import JointTrajectory

from pkm_control.contract import GuardVerdict, IkDiagnosticsKey, Topic, TrajectoryKey
from pkm_control.outcome import CommonCode, format_value
from pkm_control.planning import Guard, GuardCode, Verdict, resolve_frame
from pkm_control.ros.common import (SETPOINT_QOS, STATUS_QOS, STREAM_QOS, declare_joint_names,
                                    declare_machine, run_node)
from pkm_control.ros.ik_messages import (diagnostics_message, guard_status_message,
                                         path_request, target_request, tool_state_messages,
                                         trajectory_message)
from pkm_control.ros.ik_motion import MotionWatch
from pkm_control.ros.ik_params import (GATED_PARAMETERS, candidate, declare_guard,
                                       declare_node_parameters)

NODE_NAME = 'ik_node'
DIAGNOSTICS_PERIOD = 1.0  # s
# Feedback: the newest sample counts; best effort matches any publisher.
FEEDBACK_QOS = QoSProfile(depth=5, reliability=ReliabilityPolicy.BEST_EFFORT,
                          durability=DurabilityPolicy.VOLATILE,
                          history=HistoryPolicy.KEEP_LAST)
# Every request must get its answer: a queue deep enough for a burst of
# targets sent back to back while one is being checked.
REQUEST_QOS = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.VOLATILE, history=HistoryPolicy.KEEP_LAST)


def _now():
    return time.monotonic()


class IkNode(Node):
    """The guard as a ROS node; see the module docstring."""

    def __init__(self, **kwargs):
        super().__init__(NODE_NAME, **kwargs)
        self.machine = declare_machine(self, read_only=False)
        self.joint_names = declare_joint_names(self)
        self.guard = Guard(self.machine, declare_guard(self, self.machine))
        values = declare_node_parameters(self)
        self.workpiece_frame = values['workpiece_frame']
        self.base_frame = values['base_frame']
        self.feedback_timeout = values['feedback_timeout']
        self.start_tolerance = values['start_tolerance']

        self.sequence = 0
        self.counts = {GuardVerdict.ACCEPTED: 0, GuardVerdict.REJECTED: 0}
        self.last_code = ''
        self.feedback = None       # (receipt monotonic time, joints (2,), header stamp)
        self.feedback_new = False
        self.motion = MotionWatch(_now)
        self.work_area_verdict = None

        self.setpoint_publisher = self.create_publisher(JointTrajectory, Topic.JOINT_SETPOINTS,
                                                        SETPOINT_QOS)
        self.guard_publisher = self.create_publisher(DiagnosticStatus, Topic.GUARD_STATUS,
                                                     STATUS_QOS)
        self.tool_publisher = self.create_publisher(PointStamped, Topic.TOOL_STATE, STREAM_QOS)
        self.metrics_publisher = self.create_publisher(Float64MultiArray,
                                                       Topic.TOOL_STATE_METRICS, STREAM_QOS)
        self.diagnostics_publisher = self.create_publisher(DiagnosticArray, Topic.DIAGNOSTICS,
                                                           10)
        self.create_subscription(PointStamped, Topic.TOOL_TARGET,
                                 lambda msg: self._answer(target_request(msg)), REQUEST_QOS)
        self.create_subscription(Path, Topic.TOOL_PATH,
                                 lambda msg: self._answer(path_request(msg)), REQUEST_QOS)
        self.create_subscription(JointState, Topic.JOINT_STATES, self._on_joint_states,
                                 FEEDBACK_QOS)
        self.create_subscription(DiagnosticStatus, Topic.TRAJECTORY_STATUS,
                                 self._on_trajectory_status, STATUS_QOS)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.add_post_set_parameters_callback(self._after_set_parameters)
        self.create_timer(1.0 / values['tool_state_rate'], self._publish_tool_state)
        self.create_timer(DIAGNOSTICS_PERIOD, self._publish_diagnostics)

        log = self.get_logger()
        log.info(f'machine {self.machine.describe()}')
        cfg = self.guard.config
        blending = (f'corners blended within {cfg.blend_tolerance:g} m up to '
                    f'{math.degrees(cfg.blend_max_angle):.4g} deg' if cfg.blend_tolerance > 0.0
                    else 'exact stop at every vertex')
        log.info(f'guard: lambda in [{cfg.lambda_min:.6g}, {cfg.lambda_max:.6g}], margins '
                 f'parallel {cfg.parallel_margin:g} serial {cfg.serial_margin:g}, spacing '
                 f'{cfg.sample_spacing:g} m, chord {cfg.chord_tolerance:g} m, feed '
                 f'{cfg.feed_rate:g} m/s, tool a {cfg.max_tool_acceleration:g} m/s^2 j '
                 f'{cfg.max_tool_jerk:g} m/s^3, joint v {list(cfg.max_joint_velocity)} a '
                 f'{list(cfg.max_joint_acceleration)} j {list(cfg.max_joint_jerk)}, '
                 f'{blending}; frames {self.workpiece_frame!r} (workpiece), '
                 f'{self.base_frame!r} (base); joints {self.joint_names}')
        self._check_work_area()

    # ------------------------------------------------------------ feedback
    def _on_joint_states(self, msg):
        names = list(msg.name)
        try:
            joints = np.array([msg.position[names.index(n)] for n in self.joint_names],
                              dtype=float)
        except (ValueError, IndexError):
            return  # not our sliders (or no positions): not feedback
        self.feedback = (_now(), joints, msg.header.stamp)
        self.feedback_new = True

    def _fresh_feedback(self):
        if self.feedback is None or _now() - self.feedback[0] > self.feedback_timeout:
            return None
        return self.feedback

    def _publish_tool_state(self):
        if not self.feedback_new or self.feedback is None:
            return
        self.feedback_new = False
        _, joints, stamp = self.feedback
        state = self.guard.tool_state(joints)
        if not np.isfinite(state.point).all():
            return
        point, metrics = tool_state_messages(state, stamp, self.workpiece_frame)
        self.tool_publisher.publish(point)
        self.metrics_publisher.publish(metrics)

    def _on_trajectory_status(self, msg):
        values = {kv.key: kv.value for kv in msg.values}
        self.motion.on_state(values.get(TrajectoryKey.STATE, ''))

    def busy(self) -> bool:
        """A motion published here is running (see the module docstring)."""
        return self.motion.busy()

    # ------------------------------------------------------------ requests
    def _plan(self, request) -> Verdict:
        kind, frames = request.kind, request.frames
        if self.busy():
            return Verdict(GuardCode.BUSY, f'{kind} refused: {self.motion.reason()}; nothing '
                           f'was published', request=kind)
        for frame in frames:
            if frame not in ('', self.workpiece_frame, self.base_frame):
                verdict = resolve_frame(np.empty((0, 2)), frame, self.workpiece_frame,
                                        self.base_frame, self.machine.work_area)[1]
                return Verdict(verdict.code, f'header.frame_id: {verdict.reason}', request=kind)
        points = np.array(request.points, dtype=float).reshape(-1, 2)
        verdict = self.guard.check_input(points, request=kind)
        if verdict is not None:
            return verdict
        in_base = np.array([frame == self.base_frame and frame != self.workpiece_frame
                            for frame in frames], dtype=bool)[:len(points)]
        if in_base.any():
            points[in_base] = self.machine.work_area.to_workpiece(points[in_base])
        feedback = self._fresh_feedback()
        if feedback is None:
            what = ('no joint_states with joints ' + ', '.join(self.joint_names)
                    if self.feedback is None else
                    f'the latest joint_states is {_now() - self.feedback[0]:.3f} s old (more '
                    f'than feedback_timeout {self.feedback_timeout:g} s)')
            return Verdict(CommonCode.NO_FEEDBACK, f'{kind} refused: {what}: the current tool '
                           f'position is unknown', request=kind)
        start = self._start(feedback[1])
        if not np.isfinite(start).all():
            return Verdict(CommonCode.NO_FEEDBACK, f'{kind} refused: the measured joints '
                           f'{feedback[1].tolist()} m have no direct kinematics solution',
                           request=kind)
        return self.guard.plan(start, points, request=kind)

    def _start(self, joints):
        """The start of a motion: DK of the measured joints, snapped in if just outside.

        Snapped into the joint range and the work area when it is outside
        by at most start_tolerance: encoder quantisation and noise put a
        machine that stopped on the boundary (a work area corner) a hair
        outside; without the snap it could never leave.  A start farther
        out goes to the guard as it is, which rejects it at sample 0 naming
        the bound.  NaN if there is no DK solution.
        """
        tol = self.start_tolerance
        span = self.machine.geometry.joint_range
        joints = np.asarray(joints, dtype=float)
        if (joints >= -tol).all() and (joints <= span + tol).all():
            joints = np.clip(joints, 0.0, span)
        point = self.guard.tool_state(joints).point
        area = self.machine.work_area
        snapped = np.clip(point, 0.0, [area.width, area.height])
        if np.isfinite(point).all() and math.dist(point, snapped) <= tol:
            point = snapped
        return point

    def _answer(self, request):
        self.sequence += 1
        verdict = request.rejection or self._plan(request)
        if verdict.accepted:
            self.setpoint_publisher.publish(trajectory_message(self.joint_names,
                                                               verdict.trajectory))
            self.motion.started(verdict.duration)
            self.counts[GuardVerdict.ACCEPTED] += 1
        else:
            self.counts[GuardVerdict.REJECTED] += 1
        self.last_code = verdict.code.value
        self.guard_publisher.publish(guard_status_message(NODE_NAME, verdict, self.sequence))
        log = self.get_logger()
        if verdict.accepted:
            log.info(f'{verdict.request} #{self.sequence} accepted: {verdict.reason}')
        else:
            log.warning(f'{verdict.request} #{self.sequence} rejected {verdict.code.value}: '
                        f'{verdict.reason}')

    # ---------------------------------------------------------- parameters
    def _on_set_parameters(self, parameters):
        relevant = [p.name for p in parameters if p.name in GATED_PARAMETERS]
        if relevant and self.busy():
            return SetParametersResult(successful=False,
                                       reason=f'{", ".join(relevant)}: refused because '
                                              f'{self.motion.reason()}')
        try:
            candidate(self, self.machine, parameters)
        except ValueError as error:  # ParameterError and GeometryError are ValueErrors
            return SetParametersResult(successful=False, reason=str(error))
        return SetParametersResult(successful=True)

    def _after_set_parameters(self, parameters):
        machine, config, values = candidate(self, self.machine, [], rebuild=True)
        self.feedback_timeout = values['feedback_timeout']
        self.start_tolerance = values['start_tolerance']
        changed_machine = machine != self.machine
        if changed_machine or config != self.guard.config:
            self.machine = machine
            self.guard = Guard(machine, config)
            names = ', '.join(p.name for p in parameters)
            self.get_logger().info(f'parameters changed ({names})'
                                   + (f': machine {machine.describe()}' if changed_machine
                                      else ''))
            self._check_work_area()

    def _check_work_area(self):
        """Log whether the whole work area is admissible under the current bounds."""
        verdict = self.guard.check_work_area()
        self.work_area_verdict = verdict
        if verdict.accepted:
            self.get_logger().info('the work area (perimeter and diagonals) is admissible '
                                   'under the current bounds and margins')
        else:
            self.get_logger().warning(
                f'part of the work area is not admissible under the current bounds and '
                f'margins ({verdict.code.value}: {verdict.reason}); motions there will be '
                f'rejected')

    # ---------------------------------------------------------- diagnostics
    def _publish_diagnostics(self):
        admissible = self.work_area_verdict is not None and self.work_area_verdict.accepted
        problems = []
        if self._fresh_feedback() is None:
            problems.append('no fresh joint_states')
        if self.work_area_verdict is not None and not admissible:
            problems.append('part of the work area is not admissible')
        age = math.nan if self.feedback is None else _now() - self.feedback[0]
        values = {
            IkDiagnosticsKey.REQUESTS: str(self.sequence),
            IkDiagnosticsKey.ACCEPTED: str(self.counts[GuardVerdict.ACCEPTED]),
            IkDiagnosticsKey.REJECTED: str(self.counts[GuardVerdict.REJECTED]),
            IkDiagnosticsKey.LAST_CODE: self.last_code,
            IkDiagnosticsKey.BUSY: format_value(self.busy()),
            IkDiagnosticsKey.FEEDBACK_AGE: format_value(float(age)),
            IkDiagnosticsKey.WORK_AREA_ADMISSIBLE: format_value(admissible),
            IkDiagnosticsKey.FEED_RATE: format_value(float(self.guard.config.feed_rate)),
        }
        self.diagnostics_publisher.publish(diagnostics_message(
            NODE_NAME, self.machine.name, problems, values, self.get_clock().now().to_msg()))


def main(args=None):
    """Run ik_node until SIGINT or SIGTERM; the exit code."""
    return run_node(IkNode, NODE_NAME, args)


if __name__ == '__main__':
    sys.exit(main())
