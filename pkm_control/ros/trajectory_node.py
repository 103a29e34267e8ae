"""trajectory_node: jerk-limited slider commands over ROS (a thin adapter).

Subscribes ``joint_setpoints`` (trajectory_msgs/JointTrajectory: knots with
positions and velocities, matched by joint name) and ``joint_states``
(sensor_msgs/JointState, the measured sliders); publishes ``joint_commands``
(sensor_msgs/JointState: position and velocity per slider, stamped with the
time the sample is for, exactly one control period apart) at
``control_rate``, ``trajectory_status`` (diagnostic_msgs/DiagnosticStatus,
on every change and at ``status_rate``) and ``/diagnostics`` at 1 Hz;
services ``~/stop`` and ``~/reset`` (std_srvs/Trigger).  The behaviour lives
in :mod:`pkm_control.runtime.follower`.

Run: ``trajectory_node --ros-args --params-file config/common.yaml --params-file
config/orthoglide.yaml``.
"""

from __future__ import annotations

import collections
import sys
import time

from builtin_interfaces.msg import Time as TimeMsg
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory

from pkm_control.ros.common import (COMMAND_QOS, STATUS_QOS, STREAM_QOS, check_joint_limit,
                                    declare_float, declare_joint_limits, declare_joint_names,
                                    declare_machine, run_node)
from pkm_control.runtime.follower import FollowerConfig, JointLimits, TrajectoryFollower

NODE_NAME = 'trajectory_node'
DIAGNOSTICS_PERIOD = 1.0  # s
# A tick that has to catch up more than this (ns) is logged (throttled).
LATE_WARNING_NS = 20_000_000
# Setpoints: every message counts, none is replayed to a late joiner (an old
# trajectory must never start on a restart); VOLATILE also matches a
# TRANSIENT_LOCAL publisher.
SETPOINT_QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                          durability=DurabilityPolicy.VOLATILE,
                          history=HistoryPolicy.KEEP_LAST)
LIMIT_PARAMETERS = ('max_joint_velocity', 'max_joint_acceleration', 'max_joint_jerk')
# name -> (default, low, high, unit, description); changeable at run time.
RUNTIME_FLOATS = {
    'lookahead': (0.05, 0.0, 1.0, 's',
                  'how far ahead the setpoint is sampled and the time Ruckig is given to '
                  'get there; >= 2 control periods'),
    'max_lookahead': (0.5, 0.0, 5.0, 's',
                      'longest lookahead used while the setpoint outruns the limits (an '
                      'intercept); >= lookahead'),
    'feedback_timeout': (0.1, 0.001, 60.0, 's',
                         'longest time without fresh joint_states before the fault stop'),
    'max_following_error': (0.01, 1e-6, 10.0, 'm',
                            'largest |measured - commanded| slider position before the '
                            'fault stop'),
    'joint_range_tolerance': (1e-4, 0.0, 0.1, 'm',
                              'how far a command may pass an end of [0, Drho]; a brake that '
                              'would go further is a fault'),
}


class TrajectoryNode(Node):
    """The trajectory follower as a ROS node; see the module docstring."""

    def __init__(self, **kwargs):
        super().__init__(NODE_NAME, **kwargs)
        self.machine = declare_machine(self)
        self.joint_names = declare_joint_names(self)
        limits = declare_joint_limits(self)
        self.control_rate = declare_float(self, 'control_rate', 500.0,
                                          'joint_commands rate (Hz)', 10.0, 2000.0,
                                          read_only=True)
        self.status_rate = declare_float(self, 'status_rate', 10.0,
                                         'periodic trajectory_status rate (Hz)', 0.1, 100.0,
                                         read_only=True)
        options = {name: declare_float(self, name, default, f'{text} ({unit})', low, high)
                   for name, (default, low, high, unit, text) in RUNTIME_FLOATS.items()}
        self.period_ns = int(round(1e9 / self.control_rate))
        config = FollowerConfig(
            joint_range=self.machine.geometry.joint_range,
            limits=JointLimits(*(limits[name] for name in LIMIT_PARAMETERS)),
            control_period=self.period_ns * 1e-9, joint_names=tuple(self.joint_names),
            geometry=self.machine.geometry, **options)
        self.follower = TrajectoryFollower(config)
        self.add_on_set_parameters_callback(self._on_set_parameters)

        # Control runs on the monotonic clock, so that a step of the system
        # clock cannot stall or rush the loop; stamps are ROS time anchored
        # here, as the simulated axes anchor theirs.
        self._t0_monotonic_ns = time.monotonic_ns()
        self._t0_ns = self.get_clock().now().nanoseconds
        self.command_publisher = self.create_publisher(JointState, 'joint_commands', COMMAND_QOS)
        self.status_publisher = self.create_publisher(DiagnosticStatus, 'trajectory_status',
                                                      STATUS_QOS)
        self.diagnostics_publisher = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self.create_subscription(JointTrajectory, 'joint_setpoints', self._on_setpoints,
                                 SETPOINT_QOS)
        self.create_subscription(JointState, 'joint_states', self._on_joint_states, STREAM_QOS)
        self.create_service(Trigger, '~/stop', self._on_stop)
        self.create_service(Trigger, '~/reset', self._on_reset)
        self._command_msg = JointState(name=list(self.joint_names))
        self._last_state = None
        self._ruckig_recoveries_logged = 0
        # One timer: every executor wake-up rebuilds the wait set from all
        # entities, so fewer timers cost less at 1 kHz.
        self._status_period_ns = int(round(1e9 / self.status_rate))
        self._next_status_ns = 0
        self._next_diagnostics_ns = 0
        # Loop timing over the last second, summarised with /diagnostics:
        # timer periods (wall clock) and CPU time per tick (this thread).
        window = int(round(self.control_rate * DIAGNOSTICS_PERIOD))
        self._tick_periods = collections.deque(maxlen=window)
        self._tick_times = collections.deque(maxlen=window)
        self._last_tick_ns = None
        self._timing = []
        self.create_timer(self.period_ns * 1e-9, self._tick)
        self.get_logger().info(f'machine {self.machine.describe()}')
        self.get_logger().info(
            f'joints {self.joint_names}, joint_commands at {self.control_rate:g} Hz, '
            f'limits v {limits["max_joint_velocity"]} m/s, a {limits["max_joint_acceleration"]} '
            f'm/s^2, j {limits["max_joint_jerk"]} m/s^3, lookahead {options["lookahead"]:g} s, '
            f'feedback_timeout {options["feedback_timeout"]:g} s, max_following_error '
            f'{options["max_following_error"]:g} m')
        self._publish_status()

    # ----------------------------------------------------------- time
    def _elapsed_ns(self) -> int:
        return time.monotonic_ns() - self._t0_monotonic_ns

    def _now(self) -> float:
        """Follower time: seconds since this node started, monotonic."""
        return self._elapsed_ns() * 1e-9

    def _follower_time(self, stamp) -> float:
        return (stamp.sec * 1_000_000_000 + stamp.nanosec - self._t0_ns) * 1e-9

    def _command_stamp(self, cycle: int) -> TimeMsg:
        # Integer arithmetic: successive stamps are exactly one period apart,
        # so the stream differentiates cleanly by its stamps.
        origin_ns = self._t0_ns + int(round(self.follower.origin * 1e9))
        stamp_ns = origin_ns + cycle * self.period_ns
        return TimeMsg(sec=stamp_ns // 1_000_000_000, nanosec=stamp_ns % 1_000_000_000)

    # ----------------------------------------------------------- streams
    def _tick(self) -> None:
        started = time.monotonic_ns()
        cpu = time.thread_time_ns()
        if self._last_tick_ns is not None:
            self._tick_periods.append(started - self._last_tick_ns)
        self._last_tick_ns = started
        self._control()
        self._tick_times.append(time.thread_time_ns() - cpu)

    def _control(self) -> None:
        now_ns = self._elapsed_ns()
        now = now_ns * 1e-9
        command = self.follower.tick(now)
        late = (self.follower.last_tick_cycles - 1) * self.period_ns
        if command is not None and late > LATE_WARNING_NS:
            self.get_logger().warn(
                f'control loop {late * 1e-6:.1f} ms late: {self.follower.last_tick_cycles} '
                f'cycles computed at once and sent', throttle_duration_sec=5.0)
        if self.follower.ruckig_recoveries != self._ruckig_recoveries_logged:
            self._ruckig_recoveries_logged = self.follower.ruckig_recoveries
            self.get_logger().info(f'Ruckig update retried without time synchronisation: '
                                   f'{self.follower.last_ruckig_error}',
                                   throttle_duration_sec=5.0)
        # Every cycle's command goes out, a late tick's catch-up included:
        # the drives apply each at its stamp (cyclic synchronous position).
        msg = self._command_msg
        for each in self.follower.last_tick_commands:
            msg.header.stamp = self._command_stamp(each.cycle)
            msg.position = list(each.position)
            msg.velocity = list(each.velocity)
            self.command_publisher.publish(msg)
        if self.follower.take_changed() or now_ns >= self._next_status_ns:
            self._publish_status(now_ns=now_ns)
        if now_ns >= self._next_diagnostics_ns:
            self._next_diagnostics_ns = now_ns + int(DIAGNOSTICS_PERIOD * 1e9)
            self._timing = self._timing_values()
            array = DiagnosticArray(status=[self._status_message(now)])
            array.header.stamp = self.get_clock().now().to_msg()
            self.diagnostics_publisher.publish(array)

    def _on_joint_states(self, msg: JointState) -> None:
        stamp = msg.header.stamp
        measured = None if stamp.sec == 0 and stamp.nanosec == 0 else self._follower_time(stamp)
        verdict = self.follower.feedback(self._now(), msg.name, msg.position, msg.velocity,
                                         stamp=measured)
        if not verdict.ok and verdict.code != 'STALE':
            self.get_logger().warn(f'joint_states ignored: {verdict.code}: {verdict.reason}',
                                   throttle_duration_sec=1.0)

    def _on_setpoints(self, msg: JointTrajectory) -> None:
        stamp = msg.header.stamp
        start = None if stamp.sec == 0 and stamp.nanosec == 0 else self._follower_time(stamp)
        points = msg.points
        times = [p.time_from_start.sec + p.time_from_start.nanosec * 1e-9 for p in points]
        positions = [p.positions for p in points]
        velocities = [p.velocities for p in points]
        verdict = self.follower.submit(self._now(), list(msg.joint_names), times, positions,
                                       velocities, start_time=start)
        if verdict.ok:
            self.get_logger().info(f'following {len(points)} setpoints over {times[-1]:.3f} s')
            self._publish_status()
        else:
            text = f'joint_setpoints refused: {verdict.code}: {verdict.reason}'
            self.get_logger().warn(text)
            self._publish_status(level=1, message=text)  # WARN

    # ----------------------------------------------------------- services
    def _on_stop(self, request, response):
        return self._answer('~/stop', self.follower.stop(self._now()), response)

    def _on_reset(self, request, response):
        return self._answer('~/reset', self.follower.reset(self._now()), response)

    def _answer(self, service, verdict, response):
        response.success = verdict.ok
        response.message = verdict.reason if verdict.ok else f'{verdict.code}: {verdict.reason}'
        self.get_logger().info(f'{service}: {response.message}')
        self._publish_status()
        return response

    # ----------------------------------------------------------- parameters
    def _on_set_parameters(self, parameters) -> SetParametersResult:
        limits = self.follower.config.limits
        new_limits = {name: list(getattr(limits, field)) for name, field in
                      zip(LIMIT_PARAMETERS, ('max_velocity', 'max_acceleration', 'max_jerk'))}
        options = {}
        for parameter in parameters:
            name, value = parameter.name, parameter.value
            if name in LIMIT_PARAMETERS:
                try:
                    values = [float(v) for v in value]
                    check_joint_limit(name, values)
                except (TypeError, ValueError) as error:
                    return SetParametersResult(successful=False, reason=str(error))
                new_limits[name] = values
            elif name in RUNTIME_FLOATS:
                _, low, high, unit, _ = RUNTIME_FLOATS[name]
                if isinstance(value, int) and not isinstance(value, bool):
                    value = float(value)
                if not isinstance(value, float) or not low <= value <= high:
                    return SetParametersResult(
                        successful=False,
                        reason=f'parameter {name} must be a number in [{low}, {high}] {unit}, '
                               f'got {value!r}')
                options[name] = value
        if options:
            verdict = self.follower.set_options(**options)
            if not verdict.ok:
                return SetParametersResult(successful=False,
                                           reason=f'{", ".join(options)}: {verdict.reason}')
        if any(p.name in LIMIT_PARAMETERS for p in parameters):
            verdict = self.follower.set_limits(JointLimits(*(new_limits[name]
                                                             for name in LIMIT_PARAMETERS)))
            if not verdict.ok:
                names = ', '.join(p.name for p in parameters if p.name in LIMIT_PARAMETERS)
                return SetParametersResult(successful=False, reason=f'{names}: {verdict.reason}')
        return SetParametersResult(successful=True)

    # ----------------------------------------------------------- status
    def _status_message(self, now: float, level: int = None, message: str = None):
        status = self.follower.status(now)
        msg = DiagnosticStatus(name=self.get_name(), hardware_id=self.machine.name)
        msg.level = bytes([status.level if level is None else level])
        msg.message = status.message if message is None else message
        values = [('architecture', self.machine.name),
                  ('control_rate', repr(float(self.control_rate)))] + status.values \
            + self._timing
        msg.values = [KeyValue(key=key, value=value) for key, value in values]
        return msg

    def _timing_values(self):
        """measured_rate (Hz), timer period and tick CPU time (s) p50/p99/max."""
        values = []
        periods = sorted(self._tick_periods)
        if periods:
            values.append(('measured_rate', repr(1e9 * len(periods) / sum(periods))))
        for name, samples in (('period', periods), ('tick_time', sorted(self._tick_times))):
            if samples:
                for label, q in (('p50', 0.5), ('p99', 0.99)):
                    values.append((f'{name}_{label}',
                                   repr(samples[min(len(samples) - 1, int(q * len(samples)))]
                                        * 1e-9)))
                values.append((f'{name}_max', repr(samples[-1] * 1e-9)))
        return values

    def _publish_status(self, level=None, message=None, now_ns=None) -> None:
        now_ns = self._elapsed_ns() if now_ns is None else now_ns
        self._next_status_ns = now_ns + self._status_period_ns
        self.status_publisher.publish(self._status_message(now_ns * 1e-9, level, message))


def main(args=None):
    return run_node(TrajectoryNode, NODE_NAME, args)


if __name__ == '__main__':
    sys.exit(main())
