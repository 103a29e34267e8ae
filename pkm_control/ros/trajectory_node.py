"""trajectory_node: jerk-limited joint commands over ROS (a thin adapter).

n joints from ``joint_names`` (the two sliders and, with a third name, the
Z slide, kept in the machine's ``z_range``); every message carries n
values in joint_names order.

Subscribes ``joint_setpoints`` (trajectory_msgs/JointTrajectory: knots with
positions, velocities and accelerations, matched by joint name; empty
accelerations in every point mean the cubic Hermite; ``points[0]
.time_from_start`` 0 starts a new motion, > 0 appends a window to the one
played: :mod:`pkm_control.runtime.windows`; no points ends the motion
played: a stop along the path, then idle, no ~/reset; taken serialised, more
than ``max_setpoint_knots`` refused TOO_LARGE unread, the others read from
the bytes: :mod:`~pkm_control.ros.setpoint_intake`; followed only while the paired
``setpoint_source`` is its only publisher, :mod:`pkm_control.ros.pairing`)
and ``joint_states``
(sensor_msgs/JointState, the measured joints, read from their bytes:
:mod:`~pkm_control.ros.cdr`); publishes ``joint_commands``
(sensor_msgs/JointState: position and velocity per joint, stamped with the
time the sample is for, exactly one control period apart, written as
bytes) at
``control_rate``, ``trajectory_status`` (diagnostic_msgs/DiagnosticStatus,
on every change and at ``status_rate``) and ``/diagnostics`` at 1 Hz;
services ``~/stop`` (stop along the path, then holding), ``~/reset``,
``~/hold`` (feed hold on the path: paused) and ``~/resume``
(std_srvs/Trigger); the runtime parameter ``feed_override`` ([0, 1.5])
scales the playback time.  While ``sim_axes_status`` (when there is one)
says the drives are not homed, setpoints are refused (NOT_HOMED) and the
command tracks the measured position.  The behaviour lives
in :mod:`pkm_control.runtime.follower`.

Run: ``trajectory_node --ros-args --params-file config/common.yaml --params-file
config/orthoglide.yaml``.
"""

from __future__ import annotations

import collections
import sys
import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import SetParametersResult
from rclpy.logging import LoggingSeverity
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory

from pkm_control.contract import Topic
from pkm_control.contract import TrajectoryKey as Key
from pkm_control.outcome import Outcome
from pkm_control.ros.axes import z_range
from pkm_control.ros.cdr import JointStateReader, JointStateValues, JointStateWriter
from pkm_control.ros.setpoint_intake import (Setpoint, internal_refusal, oversize,
                                             read_setpoint, setpoint_from_message)
from pkm_control.ros.common import (COMMAND_QOS, SETPOINT_QOS, STATUS_QOS, STREAM_QOS,
                                    LeanNode, PolledSubscription,
                                    declare_joint_names, declare_machine, declare_specs, log_line,
                                    parameter_refusal, run_node)
from pkm_control.ros.pairing import MAX_PENDING_SETPOINTS, PAIRING_GRACE, SetpointSource
from pkm_control.runtime import kernels
from pkm_control.runtime.codes import FollowerCode
from pkm_control.runtime.config import (LIMIT_SPECS, OPTION_SPECS, TRAJECTORY_NODE_SPECS,
                                        TRAJECTORY_NODE_TABLE, FollowerConfig, JointLimits)
from pkm_control.runtime.drives.homing import not_homed_reason
from pkm_control.runtime.follower import TrajectoryFollower

NODE_NAME = 'trajectory_node'
DIAGNOSTICS_PERIOD = 1.0  # s
# A tick that has to catch up more than this (ns) is logged (throttled).
LATE_WARNING_NS = 20_000_000
# Parameters (runtime.config.TRAJECTORY_NODE_SPECS) by what a change does.
LIMIT_PARAMETERS = frozenset(spec.name for spec in LIMIT_SPECS)
OPTION_PARAMETERS = frozenset(spec.name for spec in OPTION_SPECS)
# Loop timing keys of trajectory_status, per timed quantity: p50, p99, max.
TIMING_KEYS = ((Key.PERIOD_P50, Key.PERIOD_P99, Key.PERIOD_MAX),
               (Key.TICK_TIME_P50, Key.TICK_TIME_P99, Key.TICK_TIME_MAX))


class TrajectoryNode(LeanNode):
    """The trajectory follower as a ROS node; see the module docstring."""

    def __init__(self, **kwargs):
        super().__init__(NODE_NAME, **kwargs)
        self.machine = declare_machine(self)
        self.joint_names = declare_joint_names(self)  # 2 or 3, checked there
        values = declare_specs(self, TRAJECTORY_NODE_SPECS)
        limits = JointLimits.from_parameters(values)
        self.control_rate = values['control_rate']
        self.status_rate = values['status_rate']
        options = {name: values[name] for name in OPTION_PARAMETERS}
        self.period_ns = int(round(1e9 / self.control_rate))
        config = FollowerConfig(
            joint_range=self.machine.geometry.joint_range, limits=limits,
            control_period=self.period_ns * 1e-9, joint_names=tuple(self.joint_names),
            geometry=self.machine.geometry, z_range=z_range(self, self.joint_names), **options)
        self.follower = TrajectoryFollower(config)
        kernel_time = kernels.warm_up()
        self.add_on_set_parameters_callback(self._on_set_parameters)

        # Control runs on the monotonic clock, so that a step of the system
        # clock cannot stall or rush the loop; stamps are ROS time anchored
        # here, as the simulated axes anchor theirs.
        self._t0_monotonic_ns = time.monotonic_ns()
        self._t0_ns = self.get_clock().now().nanoseconds
        self.command_publisher = self.create_publisher(JointState, Topic.JOINT_COMMANDS,
                                                       COMMAND_QOS)
        self.status_publisher = self.create_publisher(DiagnosticStatus, Topic.TRAJECTORY_STATUS,
                                                      STATUS_QOS)
        self.diagnostics_publisher = self.create_publisher(DiagnosticArray, Topic.DIAGNOSTICS,
                                                           10)
        # Taken serialised: the size is checked before rclpy reads it (setpoint_intake).
        self.create_subscription(JointTrajectory, Topic.JOINT_SETPOINTS,
                                 self._on_setpoint_data, SETPOINT_QOS, raw=True)
        # Setpoints only from the IK node this one is paired with (ros/pairing.py).
        self.setpoint_source = SetpointSource(self, Topic.JOINT_SETPOINTS,
                                              values['setpoint_source'])
        # Setpoints whose publisher the graph does not name yet, in arrival
        # order, and when the first of them came (ros/pairing.py).
        self._unpaired = collections.deque()
        self._unpaired_since = 0.0
        # Read at the start of each control tick, which is when the follower
        # uses it: a callback per sample would wake the executor twice per cycle.
        self.joint_states = PolledSubscription(self, JointState, Topic.JOINT_STATES,
                                               STREAM_QOS, raw=True)
        self._state_reader = JointStateReader()  # the bytes read, no message object
        # The drives' reference (about 10 Hz): a callback is cheap at that rate.
        self.create_subscription(DiagnosticStatus, Topic.SIM_AXES_STATUS, self._on_drive_status,
                                 STATUS_QOS)
        self.create_service(Trigger, '~/stop', self._on_stop)
        self.create_service(Trigger, '~/reset', self._on_reset)
        self.create_service(Trigger, '~/hold', self._on_hold)
        self.create_service(Trigger, '~/resume', self._on_resume)
        # joint_commands as CDR bytes: no conversion of a message each cycle (ros/cdr.py).
        self._command_writer = JointStateWriter(self.joint_names)
        self._last_state = None
        # After an accepted setpoint: (severity, text), logged, and the
        # follower's deferred work done, once the next commands are out.
        self._after_accept = None
        self._ruckig_recoveries_logged = 0
        self._fault_logged = ''  # the fault code last logged ('' outside a fault)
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
        self.get_logger().info(f'setpoints: {self.setpoint_source.describe()}')
        self.get_logger().info(
            f'joints {self.joint_names}, joint_commands at {self.control_rate:g} Hz, '
            f'limits v {list(limits.max_velocity)} m/s, a {list(limits.max_acceleration)} '
            f'm/s^2, j {list(limits.max_jerk)} m/s^3, feed_override {options["feed_override"]:g}, '
            f'feedback_timeout {options["feedback_timeout"]:g} s, max_following_error '
            f'{options["max_following_error"]:g} m; kernel loaded in {kernel_time:.3f} s')
        self._publish_status()

    # ----------------------------------------------------------- time
    def _elapsed_ns(self) -> int:
        return time.monotonic_ns() - self._t0_monotonic_ns

    def _now(self) -> float:
        """Follower time: seconds since this node started, monotonic."""
        return self._elapsed_ns() * 1e-9

    def _command_stamp_ns(self, cycle: int) -> int:
        # Integer arithmetic: successive stamps are exactly one period apart,
        # so the stream differentiates cleanly by its stamps.
        origin_ns = self._t0_ns + int(round(self.follower.origin * 1e9))
        return origin_ns + cycle * self.period_ns

    # ----------------------------------------------------------- streams
    def _tick(self) -> None:
        started = time.monotonic_ns()
        cpu = time.thread_time_ns()
        if self._last_tick_ns is not None:
            self._tick_periods.append(started - self._last_tick_ns)
        self._last_tick_ns = started
        if self._unpaired:
            # Before the cycle, not inside it: following one starts a new
            # motion with a cycle of its own (as a setpoint's callback does).
            self._pair_pending()
        self._control()
        self._tick_times.append(time.thread_time_ns() - cpu)

    def _control(self, ahead: bool = False) -> None:
        for data, received_ns in self.joint_states.take_all():
            self._on_joint_states(self._state_reader.read(data),
                                  (received_ns - self._t0_monotonic_ns) * 1e-9)
        # Read after the take: the cycles run up to a time no earlier than the feedback.
        now_ns = self._elapsed_ns()
        now = now_ns * 1e-9
        command = self.follower.tick(now, ahead)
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
        if self.follower.fault_code != self._fault_logged:
            # Logged once as it happens: trajectory_status carries it too, but the
            # log (and pkm-bringup, which echoes errors) is where an operator looks.
            self._fault_logged = self.follower.fault_code
            if self._fault_logged:
                self.get_logger().error(f'fault: {self.follower.last_fault}; braking, '
                                        f'~/reset once the cause is gone')
        # Every cycle's command goes out, a late tick's catch-up included:
        # the drives apply each at its stamp (cyclic synchronous position).
        writer = self._command_writer
        for each in self.follower.last_tick_commands:
            self.command_publisher.publish(writer.serialise(
                self._command_stamp_ns(each.cycle), each.position, each.velocity))
        if self.follower.take_changed() or now_ns >= self._next_status_ns:
            self._publish_status(now_ns=now_ns)
        if self._after_accept is not None:
            (severity, text), self._after_accept = self._after_accept, None
            # log_line: rclpy's logger would take longer to find this caller.
            log_line(self.get_logger(), severity, text)
            self.follower.complete()
        if now_ns >= self._next_diagnostics_ns:
            self._next_diagnostics_ns = now_ns + int(DIAGNOSTICS_PERIOD * 1e9)
            self._timing = self._timing_values()
            array = DiagnosticArray(status=[self._status_message(now)])
            array.header.stamp = self.get_clock().now().to_msg()
            self.diagnostics_publisher.publish(array)

    def _on_joint_states(self, msg: JointStateValues, received: float) -> None:
        measured = None if msg.stamp_ns == 0 else (msg.stamp_ns - self._t0_ns) * 1e-9
        verdict = self.follower.feedback(received, msg.name, msg.position, msg.velocity,
                                         stamp=measured)
        if not verdict.ok and verdict.code != FollowerCode.STALE:
            self.get_logger().warn(f'joint_states ignored: {verdict.code}: {verdict.reason}',
                                   throttle_duration_sec=1.0)

    def _on_drive_status(self, msg: DiagnosticStatus) -> None:
        reason = not_homed_reason({kv.key: kv.value for kv in msg.values}, self.joint_names)
        if reason is None or reason == self.follower.not_homed:
            return
        verdict = self.follower.set_referenced(self._now(), reason)
        self.get_logger().info(f'drives {"not referenced: " + reason if reason else "homed"}'
                               f'{"" if verdict.ok else f"; {verdict.code}: {verdict.reason}"}')

    def _on_setpoint_data(self, data: bytes) -> None:
        """A serialised setpoint: refused unread if too large; never fatal to the node."""
        try:
            verdict = oversize(data, self.follower.config.max_setpoint_knots)
            if verdict is None:
                setpoint = read_setpoint(data)  # from the bytes, no object per point
                if setpoint is None:  # another layout: rclpy reads it (or says what is wrong)
                    setpoint = setpoint_from_message(deserialize_message(data, JointTrajectory))
                self._on_setpoints(setpoint)
                return
        except Exception as error:  # noqa: BLE001 - one bad message must not end the node
            verdict = internal_refusal(error, self.get_logger())
        self.follower.refuse_setpoint(verdict)
        text = f'joint_setpoints refused: {verdict.code}: {verdict.reason}'
        self.get_logger().warn(text)
        self._publish_status(level=1, message=text)  # WARN

    def _on_setpoints(self, msg: Setpoint) -> None:
        if not self._unpaired:
            pairing = self.setpoint_source.check()
            if pairing.reason is None:
                self._follow(msg)
                return
            if not pairing.pending:
                self._refuse_unpaired(pairing.reason)
                return
            self._unpaired_since = self._now()
        elif len(self._unpaired) >= MAX_PENDING_SETPOINTS:
            self._refuse_unpaired(f'{MAX_PENDING_SETPOINTS} setpoints already wait for the graph '
                                  f'to name their publisher (max {MAX_PENDING_SETPOINTS})')
            return
        self._unpaired.append(msg)  # behind those already waiting: order is kept

    def _pair_pending(self) -> None:
        """Follow, refuse or keep holding the setpoints the graph could not yet name."""
        pairing = self.setpoint_source.check()
        if pairing.pending and self._now() - self._unpaired_since < PAIRING_GRACE:
            return
        held, self._unpaired = list(self._unpaired), collections.deque()
        for msg in held:
            if pairing.reason is None:
                self._follow(msg)
            else:
                self._refuse_unpaired(f'{pairing.reason} (after {PAIRING_GRACE:g} s)'
                                      if pairing.pending else pairing.reason)

    def _refuse_unpaired(self, reason: str) -> None:
        # Not even an empty setpoint is followed: it would end the motion.
        verdict = self.follower.refuse_setpoint(Outcome(FollowerCode.UNPAIRED_SOURCE, reason))
        text = f'joint_setpoints refused: {verdict.code}: {verdict.reason}'
        self.get_logger().warn(text, throttle_duration_sec=1.0)
        self._publish_status(level=1, message=text)  # WARN

    def _follow(self, msg: Setpoint) -> None:
        if not msg.times:
            # The sender ends the motion it sent (ik_node: a jog no longer
            # renewed, or a zero jog velocity): stop along the path, then idle.
            verdict = self.follower.finish(self._now())
            self.get_logger().info(f'joint_setpoints without points: {verdict.reason}')
            return
        start = None if msg.stamp_ns == 0 else (msg.stamp_ns - self._t0_ns) * 1e-9
        times = msg.times
        verdict = self.follower.submit(self._now(), msg.joint_names, times, msg.positions,
                                       msg.velocities, start, accelerations=msg.accelerations)
        if verdict.ok:
            # The commands go out first, then trajectory_status (the state
            # changed) and this line: neither delays the motion.
            if times[0] > 0.0:
                self._after_accept = (LoggingSeverity.DEBUG,
                                      f'appended {len(times)} setpoints, path time '
                                      f'{times[0]:.3f} to {times[-1]:.3f} s')
            else:
                self._after_accept = (LoggingSeverity.INFO,
                                      f'following {len(times)} setpoints over '
                                      f'{times[-1]:.3f} s')
                # A new motion's first command goes out now, not at the next
                # tick (up to a period later): the next cycle is computed
                # ahead of its time and stamped on the grid as ever (the
                # simulated axes apply a command stamped ahead when they read
                # it: at most runtime.clock.MAX_AHEAD early, 2 ms).
                self._control(ahead=True)
        else:
            text = f'joint_setpoints refused: {verdict.code}: {verdict.reason}'
            self.get_logger().warn(text)
            self._publish_status(level=1, message=text)  # WARN

    # ----------------------------------------------------------- services
    def _on_stop(self, request, response):
        return self._answer('~/stop', self.follower.stop(self._now()), response)

    def _on_reset(self, request, response):
        return self._answer('~/reset', self.follower.reset(self._now()), response)

    def _on_hold(self, request, response):
        return self._answer('~/hold', self.follower.hold(self._now()), response)

    def _on_resume(self, request, response):
        return self._answer('~/resume', self.follower.resume(self._now()), response)

    def _answer(self, service, verdict, response):
        response.success = verdict.ok
        response.message = verdict.reason if verdict.ok else f'{verdict.code}: {verdict.reason}'
        self.get_logger().info(f'{service}: {response.message}')
        self._publish_status()
        return response

    # ----------------------------------------------------------- parameters
    def _on_set_parameters(self, parameters) -> SetParametersResult:
        # Every bound is a spec row's; the follower then checks that limits
        # change only at rest (feed_override applies at once, jerk-limited).
        refusal = parameter_refusal(TRAJECTORY_NODE_TABLE, parameters)
        if refusal:
            return SetParametersResult(successful=False, reason=refusal)
        checked = {p.name: TRAJECTORY_NODE_TABLE[p.name].check(p.value) for p in parameters
                   if p.name in TRAJECTORY_NODE_TABLE}
        options = {name: value for name, value in checked.items() if name in OPTION_PARAMETERS}
        if options:
            verdict = self.follower.set_options(**options)
            if not verdict.ok:
                return SetParametersResult(successful=False,
                                           reason=f'{", ".join(options)}: {verdict.reason}')
        limits = {name: value for name, value in checked.items() if name in LIMIT_PARAMETERS}
        if limits:
            values = dict(self.follower.config.limits.as_parameters(), **limits)
            try:  # one value per joint, the same count in the three
                new_limits = JointLimits.from_parameters(values)
            except ValueError as error:
                return SetParametersResult(successful=False, reason=str(error))
            verdict = self.follower.set_limits(new_limits)
            if not verdict.ok:
                return SetParametersResult(successful=False,
                                           reason=f'{", ".join(limits)}: {verdict.reason}')
        return SetParametersResult(successful=True)

    # ----------------------------------------------------------- status
    def _status_message(self, now: float, level: int = None, message: str = None):
        status = self.follower.status(now)
        msg = DiagnosticStatus(name=self.get_name(), hardware_id=self.machine.name)
        msg.level = bytes([status.level if level is None else level])
        msg.message = status.message if message is None else message
        values = [(Key.ARCHITECTURE, self.machine.name),
                  (Key.CONTROL_RATE, repr(float(self.control_rate)))] + status.values \
            + [(Key.MOTION_END_STAMP, self._motion_end_stamp())] + self._timing
        msg.values = [KeyValue(key=key, value=value) for key, value in values]
        return msg

    def _motion_end_stamp(self) -> str:
        # The ROS time of the follower's motion end, as its command was stamped.
        end = self.follower.motion_end_time
        return '' if end != end else str(self._t0_ns + int(round(end * 1e9)))

    def _timing_values(self):
        """measured_rate (Hz), timer period and tick CPU time (s) p50/p99/max."""
        values = []
        periods = sorted(self._tick_periods)
        if periods:
            values.append((Key.MEASURED_RATE, repr(1e9 * len(periods) / sum(periods))))
        for samples, (p50, p99, top) in zip((periods, sorted(self._tick_times)), TIMING_KEYS):
            if samples:
                for key, q in ((p50, 0.5), (p99, 0.99)):
                    values.append((key, repr(samples[min(len(samples) - 1, int(q * len(samples)))]
                                             * 1e-9)))
                values.append((top, repr(samples[-1] * 1e-9)))
        return values

    def _publish_status(self, level=None, message=None, now_ns=None) -> None:
        now_ns = self._elapsed_ns() if now_ns is None else now_ns
        self._next_status_ns = now_ns + self._status_period_ns
        self.status_publisher.publish(self._status_message(now_ns * 1e-9, level, message))


def main(args=None):
    """Run trajectory_node until SIGINT/SIGTERM; the exit code."""
    return run_node(TrajectoryNode, NODE_NAME, args)


if __name__ == '__main__':
    sys.exit(main())
