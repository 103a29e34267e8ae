"""ik_node: guarded inverse kinematics over ROS (a thin adapter over pkm_control.planning.guard).

Subscribes ``tool_target`` (geometry_msgs/PointStamped) and ``tool_path``
(nav_msgs/Path), in the workpiece frame (``workpiece_frame``, or an empty
frame_id) or the base frame (``base_frame``, transformed), plus
``joint_states`` (sensor_msgs/JointState, matched by name; best effort, so
reliable and best-effort publishers both match) and ``trajectory_status``.
Every target or path is checked as a whole by :class:`pkm_control.planning.guard.Guard`
from the current tool position (direct kinematics of the latest
``joint_states``); an admitted motion goes out as one
``joint_setpoints`` (trajectory_msgs/JointTrajectory: stamp zero = start on
receipt, points[0] the start state, positions and velocities in every
point).  Exactly one ``guard_status`` (diagnostic_msgs/DiagnosticStatus,
reliable, transient local) answers each request, with the verdict's keys
(see :meth:`pkm_control.planning.guard.Verdict.key_values`) and ``sequence``.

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

Run: ``ik_node --ros-args --params-file config/common.yaml --params-file
config/orthoglide.yaml``.
"""

from __future__ import annotations

import math
import sys
import time

import numpy as np
from builtin_interfaces.msg import Duration
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PointStamped
from nav_msgs.msg import Path
from rcl_interfaces.msg import ParameterDescriptor, ParameterType, SetParametersResult
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from pkm_control.outcome import CommonCode
from pkm_control.planning import (BLEND_MAX_ANGLE_LIMIT, Guard, GuardCode, GuardConfig, Verdict,
                                  resolve_frame)
from pkm_control.kinematics import Geometry, GeometryError
from pkm_control.machine import Machine
from pkm_control.ros.common import (GEOMETRY_PARAMETERS, STATUS_QOS, STREAM_QOS,
                                    check_joint_limit, declare_float, declare_joint_limits,
                                    declare_joint_names, declare_machine, int_descriptor,
                                    param_value, run_node)

NODE_NAME = 'ik_node'
DIAGNOSTICS_PERIOD = 1.0  # s
METRICS_LABEL = 'lambda1 lambda2 parallel_distance serial_distance'
# Setpoints: every message counts and none is replayed to a late joiner
# (an old trajectory must never start when the trajectory node restarts).
SETPOINT_QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                          durability=DurabilityPolicy.VOLATILE,
                          history=HistoryPolicy.KEEP_LAST)
# Feedback: the newest sample counts; best effort matches any publisher.
FEEDBACK_QOS = QoSProfile(depth=5, reliability=ReliabilityPolicy.BEST_EFFORT,
                          durability=DurabilityPolicy.VOLATILE,
                          history=HistoryPolicy.KEEP_LAST)
# After the planned end, a motion still counts as running for as long as
# trajectory_status (fresher than this, s) says moving or stopping.
STATUS_FRESH = 1.0
# trajectory_status states that end a running motion at once.
ENDING_STATES = ('holding', 'fault')

# Guard parameters: name -> (low, high, strict low, unit, description); changeable
# while no motion runs.  Defaults come from GuardConfig and the machine.
GUARD_FLOATS = {
    'lambda_min': (0.0, math.inf, True, '', 'lower bound on the velocity amplification '
                   'lambda2 along every motion'),
    'lambda_max': (0.0, math.inf, True, '', 'upper bound on the velocity amplification '
                   'lambda1 along every motion'),
    'parallel_margin': (0.0, 1.0, False, '', 'least parallel singularity distance |det A| / '
                        'L^2 (|sin| of the angle between the struts); < 1'),
    'serial_margin': (0.0, 1.0, False, '', 'least serial singularity distance min |B_ii| / L '
                      '(|cos| of a strut to its rail); < 1'),
    'sample_spacing': (1e-7, 1.0, False, 'm', 'largest spacing of the check samples along '
                       'a segment (between them the guard certifies the bounds)'),
    'chord_tolerance': (1e-9, 1e-2, False, 'm', 'largest distance between the interpolated '
                        'setpoints and the planned tool point'),
    'feed_rate': (0.0, 10.0, True, 'm/s', 'tool speed along targets and paths (the '
                  'tool-path sender sets it before a path)'),
    'max_tool_acceleration': (0.0, 1000.0, True, 'm/s^2', 'tool acceleration limit along '
                              'the path'),
    'max_tool_jerk': (0.0, 1e6, True, 'm/s^3', 'tool jerk limit along the path'),
    'blend_tolerance': (0.0, 0.01, False, 'm', 'largest distance of a corner blend from its '
                        'corner and from the path (like G64 P); 0 stops exactly at every '
                        'vertex'),
    'blend_max_angle': (0.0, BLEND_MAX_ANGLE_LIMIT, False, 'rad', 'corners turning by more '
                        'than this stop exactly even when blending'),
}
GUARD_INTS = {
    'max_samples': (2, 50_000_000, 'most check samples one motion may need'),
    'max_setpoints': (2, 10_000_000, 'most setpoints one trajectory may have'),
}
LIMIT_PARAMETERS = ('max_joint_velocity', 'max_joint_acceleration', 'max_joint_jerk')
MODE_PARAMETERS = ('working_mode', 'assembly_mode')


def _now():
    return time.monotonic()


REQUEST_QOS = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.VOLATILE, history=HistoryPolicy.KEEP_LAST)


class IkNode(Node):
    """The guard as a ROS node; see the module docstring."""

    def __init__(self, **kwargs):
        super().__init__(NODE_NAME, **kwargs)
        self.machine = declare_machine(self, read_only=False)
        self.joint_names = declare_joint_names(self)
        limits = declare_joint_limits(self)
        defaults = GuardConfig()
        values = {}
        for name, (low, high, strict, unit, text) in GUARD_FLOATS.items():
            default = getattr(self.machine, name, None) if name.startswith('lambda') else None
            default = getattr(defaults, name) if default is None else default
            description = f'{text} ({unit})' if unit else text
            values[name] = declare_float(self, name, default, description, low, high)
        for name, (low, high, text) in GUARD_INTS.items():
            self.declare_parameter(name, getattr(defaults, name),
                                   int_descriptor(text, low, high))
            values[name] = self.get_parameter(name).value
        values.update({name: tuple(limits[name]) for name in LIMIT_PARAMETERS})
        self.guard = Guard(self.machine, GuardConfig(**values))
        self.workpiece_frame = self._declare_string(
            'workpiece_frame', 'workpiece', 'frame_id of the workpiece frame (the work area is '
            '[0, width] x [0, height] in it); an empty frame_id means this frame')
        self.base_frame = self._declare_string(
            'base_frame', 'pkm_base', 'frame_id of the machine base frame (A at the origin, '
            'B on the x axis); targets in it are transformed')
        self.tool_state_rate = declare_float(self, 'tool_state_rate', 50.0,
                                             'tool_state and tool_state/metrics rate (Hz)',
                                             0.1, 1000.0, read_only=True)
        self.feedback_timeout = declare_float(
            self, 'feedback_timeout', 1.0, 'joint_states older than this (s) do not count as '
            'the current position', 0.01, 60.0)
        self.start_tolerance = declare_float(
            self, 'start_tolerance', 1e-5, 'a measured start this close (m) outside the joint '
            'range or the work area is snapped onto it (encoder quantisation at a corner)',
            0.0, 1e-3)

        self.sequence = 0
        self.counts = {'accepted': 0, 'rejected': 0}
        self.last_code = ''
        self.feedback = None       # (receipt monotonic time, joints (2,), header stamp)
        self.feedback_new = False
        self.motion = None         # dict(end, published, seen_moving)
        self.trajectory_state = ('', -math.inf)  # (state, receipt monotonic time)
        self.work_area_verdict = None

        self.setpoint_publisher = self.create_publisher(JointTrajectory, 'joint_setpoints',
                                                        SETPOINT_QOS)
        self.guard_publisher = self.create_publisher(DiagnosticStatus, 'guard_status',
                                                     STATUS_QOS)
        self.tool_publisher = self.create_publisher(PointStamped, 'tool_state', STREAM_QOS)
        self.metrics_publisher = self.create_publisher(Float64MultiArray, 'tool_state/metrics',
                                                       STREAM_QOS)
        self.diagnostics_publisher = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        # Every request must get its answer: a queue deep enough for a burst
        # of targets sent back to back while one is being checked.
        self.create_subscription(PointStamped, 'tool_target', self._on_target, REQUEST_QOS)
        self.create_subscription(Path, 'tool_path', self._on_path, REQUEST_QOS)
        self.create_subscription(JointState, 'joint_states', self._on_joint_states,
                                 FEEDBACK_QOS)
        self.create_subscription(DiagnosticStatus, 'trajectory_status',
                                 self._on_trajectory_status, STATUS_QOS)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.add_post_set_parameters_callback(self._after_set_parameters)
        self.create_timer(1.0 / self.tool_state_rate, self._publish_tool_state)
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

    def _declare_string(self, name, default, description):
        self.declare_parameter(name, default, ParameterDescriptor(
            type=ParameterType.PARAMETER_STRING, read_only=True, description=description))
        return self.get_parameter(name).value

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
        msg = PointStamped()
        msg.header.stamp = stamp
        msg.header.frame_id = self.workpiece_frame
        msg.point.x, msg.point.y = float(state.point[0]), float(state.point[1])
        self.tool_publisher.publish(msg)
        metrics = Float64MultiArray()
        metrics.layout.dim = [MultiArrayDimension(label=METRICS_LABEL, size=4, stride=4)]
        metrics.data = [state.lambda1, state.lambda2, state.parallel_distance,
                        state.serial_distance]
        self.metrics_publisher.publish(metrics)

    def _on_trajectory_status(self, msg):
        values = {kv.key: kv.value for kv in msg.values}
        state = values.get('state', '')
        self.trajectory_state = (state, _now())
        if self.motion is None:
            return
        if state in ('moving', 'stopping'):
            self.motion['seen_moving'] = True
        elif state in ENDING_STATES or (state == 'idle' and self.motion['seen_moving']):
            self.motion = None

    def busy(self) -> bool:
        """A motion published here is running (see the module docstring)."""
        if self.motion is None:
            return False
        now = _now()
        if now < self.motion['end']:
            return True
        state, received = self.trajectory_state
        if state in ('moving', 'stopping') and now - received < STATUS_FRESH:
            return True
        self.motion = None
        return False

    def _busy_reason(self):
        remaining = max(0.0, self.motion['end'] - _now()) if self.motion else 0.0
        return (f'a motion is running (planned end in {remaining:.3f} s, trajectory_status '
                f'{self.trajectory_state[0] or "unknown"}); wait for it or stop it')

    # ------------------------------------------------------------ requests
    def _on_target(self, msg):
        self.sequence += 1
        point = msg.point
        if not math.isfinite(point.z):
            verdict = Verdict(CommonCode.NON_FINITE, f'target: z = {point.z!r} is not finite',
                              request='tool_target', segment=0)
        else:
            verdict = self._plan('tool_target', [(point.x, point.y)],
                                 [msg.header.frame_id])
        self._answer(verdict)

    def _on_path(self, msg):
        self.sequence += 1
        points, frames = [], []
        for pose in msg.poses:
            position = pose.pose.position
            points.append((position.x, position.y))
            frames.append(pose.header.frame_id or msg.header.frame_id)
        verdict = self._plan('tool_path', points, frames or [msg.header.frame_id])
        self._answer(verdict)

    def _plan(self, request, points, frames) -> Verdict:
        if self.busy():
            return Verdict(GuardCode.BUSY, f'{request} refused: {self._busy_reason()}; nothing was '
                           f'published', request=request)
        known = ('', self.workpiece_frame, self.base_frame)
        for frame in frames:
            if frame not in known:
                verdict = resolve_frame(np.empty((0, 2)), frame, self.workpiece_frame,
                                        self.base_frame, self.machine.work_area)[1]
                return Verdict(verdict.code, f'header.frame_id: {verdict.reason}',
                               request=request)
        points = np.array(points, dtype=float).reshape(-1, 2)
        verdict = self.guard.check_input(points, request=request)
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
            return Verdict(GuardCode.NO_FEEDBACK, f'{request} refused: {what}: the current tool '
                           f'position is unknown', request=request)
        start = self._start(feedback[1])
        if not np.isfinite(start).all():
            return Verdict(GuardCode.NO_FEEDBACK, f'{request} refused: the measured joints '
                           f'{feedback[1].tolist()} m have no direct kinematics solution',
                           request=request)
        return self.guard.plan(start, points, request=request)

    def _start(self, joints):
        """The start of a motion: DK of the measured joints, snapped into the joint
        range and the work area when it is outside by at most start_tolerance.

        Encoder quantisation and noise put a machine that stopped on the
        boundary (a work area corner) a hair outside; without the snap it
        could never leave.  A start farther out goes to the guard as it is,
        which rejects it at sample 0 naming the bound.  NaN if there is no
        DK solution.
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

    def _answer(self, verdict: Verdict):
        if verdict.accepted:
            self.setpoint_publisher.publish(self._trajectory_message(verdict))
            now = _now()
            self.motion = {'end': now + verdict.duration, 'published': now,
                           'seen_moving': False}
            self.counts['accepted'] += 1
        else:
            self.counts['rejected'] += 1
        self.last_code = verdict.code.value
        status = DiagnosticStatus()
        status.name = NODE_NAME
        status.level = (DiagnosticStatus.OK if verdict.accepted and not verdict.feed_limited
                        else DiagnosticStatus.WARN if verdict.accepted
                        else DiagnosticStatus.ERROR)
        status.message = verdict.reason
        values = verdict.key_values()
        values['sequence'] = str(self.sequence)
        status.values = [KeyValue(key=key, value=value) for key, value in values.items()]
        self.guard_publisher.publish(status)
        log = self.get_logger()
        if verdict.accepted:
            log.info(f'{verdict.request} #{self.sequence} accepted: {verdict.reason}')
        else:
            log.warning(f'{verdict.request} #{self.sequence} rejected {verdict.code.value}: '
                        f'{verdict.reason}')

    def _trajectory_message(self, verdict: Verdict) -> JointTrajectory:
        samples = verdict.trajectory
        msg = JointTrajectory()
        msg.joint_names = list(self.joint_names)  # stamp zero: start on receipt
        points = []
        for t, q, v in zip(samples.times.tolist(), samples.positions.tolist(),
                           samples.velocities.tolist()):
            sec = int(math.floor(t))
            point = JointTrajectoryPoint(positions=q, velocities=v)
            point.time_from_start = Duration(sec=sec, nanosec=min(int(round((t - sec) * 1e9)),
                                                                  999_999_999))
            points.append(point)
        msg.points = points
        return msg

    # ---------------------------------------------------------- parameters
    def _on_set_parameters(self, parameters):
        names = [p.name for p in parameters]
        relevant = [n for n in names if n in GUARD_FLOATS or n in GUARD_INTS
                    or n in LIMIT_PARAMETERS or n in GEOMETRY_PARAMETERS
                    or n in MODE_PARAMETERS or n in ('feedback_timeout', 'start_tolerance')]
        if relevant and self.busy():
            return SetParametersResult(successful=False,
                                       reason=f'{", ".join(relevant)}: refused because '
                                              f'{self._busy_reason()}')
        try:
            self._candidate(parameters)
        except ValueError as error:  # GeometryError is a ValueError
            return SetParametersResult(successful=False, reason=str(error))
        return SetParametersResult(successful=True)

    def _candidate(self, parameters, rebuild=False):
        """The (machine, guard config) the change would give.

        :param rebuild: Rebuild the geometry from the parameters even if none
            of them is in ``parameters`` (after a change).
        :raises ValueError: naming the parameter and the bound.
        """
        changed = {p.name: p.value for p in parameters}

        def value(name):
            if name in changed:
                return changed[name]
            if name in GUARD_INTS or name in MODE_PARAMETERS:
                return self.get_parameter(name).value
            return param_value(self, name)

        def number(name, low, high, strict, unit=''):
            v = value(name)
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise ValueError(f'parameter {name} must be a number, got {v!r}')
            v = float(v)
            above = v > low if strict else v >= low
            if not (math.isfinite(v) and above and v <= high):
                left = '(' if strict else '['
                raise ValueError(f'parameter {name} must be in {left}{low:g}, {high:g}]'
                                 f'{" " + unit if unit else ""}, got {v!r}')
            return v

        fields = {}
        for name, (low, high, strict, unit, _) in GUARD_FLOATS.items():
            fields[name] = number(name, low, high, strict, unit)
        for name, (low, high, _) in GUARD_INTS.items():
            v = value(name)
            if isinstance(v, bool) or not isinstance(v, int) or not low <= v <= high:
                raise ValueError(f'parameter {name} must be an integer in [{low}, {high}], '
                                 f'got {v!r}')
            fields[name] = v
        for name in LIMIT_PARAMETERS:
            values = [float(x) for x in value(name)]
            check_joint_limit(name, values)
            fields[name] = tuple(values)
        if fields['lambda_min'] >= fields['lambda_max']:
            raise ValueError(f'parameter lambda_min ({fields["lambda_min"]!r}) must be < '
                             f'lambda_max ({fields["lambda_max"]!r})')
        config = GuardConfig(**fields)
        number('feedback_timeout', 0.01, 60.0, False, 's')
        number('start_tolerance', 0.0, 1e-3, False, 'm')
        machine = self.machine
        geometry_names = [n for n in changed if n in GEOMETRY_PARAMETERS or n in MODE_PARAMETERS]
        if geometry_names or rebuild:
            geometry_values = {}
            for name, (field, unit, _) in GEOMETRY_PARAMETERS.items():
                geometry_values[field] = number(name, -math.inf, math.inf, False, unit) \
                    if name.startswith('alpha') else number(name, 0.0, math.inf, True, unit)
            geometry = Geometry(working_mode=tuple(value('working_mode')),
                                assembly_mode=value('assembly_mode'), **geometry_values)
            if geometry == self.machine.geometry:
                return machine, config
            machine = Machine(self.machine.name, geometry, self.machine.work_area,
                              self.machine.lambda_min, self.machine.lambda_max)
            # Reachability only: IK, joint range and assembly mode.
            reach = Guard(machine, config.replace(lambda_min=1e-9, lambda_max=1e9,
                                                  parallel_margin=0.0, serial_margin=0.0)
                          ).check_work_area()
            if not reach.accepted:
                raise GeometryError(f'parameters {", ".join(geometry_names)}: the geometry '
                                    f'cannot reach its work area ({reach.code.value}: '
                                    f'{reach.reason})')
        return machine, config

    def _after_set_parameters(self, parameters):
        machine, config = self._candidate([], rebuild=True)
        self.feedback_timeout = param_value(self, 'feedback_timeout')
        self.start_tolerance = param_value(self, 'start_tolerance')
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
        feedback = self._fresh_feedback()
        status = DiagnosticStatus(name=NODE_NAME, hardware_id=self.machine.name)
        problems = []
        if feedback is None:
            problems.append('no fresh joint_states')
        if self.work_area_verdict is not None and not self.work_area_verdict.accepted:
            problems.append('part of the work area is not admissible')
        status.level = DiagnosticStatus.WARN if problems else DiagnosticStatus.OK
        status.message = '; '.join(problems) if problems else 'ready'
        age = math.nan if self.feedback is None else _now() - self.feedback[0]
        values = {
            'requests': str(self.sequence),
            'accepted': str(self.counts['accepted']),
            'rejected': str(self.counts['rejected']),
            'last_code': self.last_code,
            'busy': 'true' if self.busy() else 'false',
            'feedback_age': repr(float(age)),
            'work_area_admissible': 'true' if (self.work_area_verdict is not None
                                               and self.work_area_verdict.accepted)
            else 'false',
            'feed_rate': repr(float(self.guard.config.feed_rate)),
        }
        status.values = [KeyValue(key=k, value=v) for k, v in values.items()]
        array = DiagnosticArray(status=[status])
        array.header.stamp = self.get_clock().now().to_msg()
        self.diagnostics_publisher.publish(array)


def main(args=None):
    return run_node(IkNode, NODE_NAME, args)


if __name__ == '__main__':
    sys.exit(main())
