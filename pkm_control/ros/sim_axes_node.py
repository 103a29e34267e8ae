"""sim_axes_node: simulated slider drives over ROS (a thin adapter over sim_axes).

Subscribes ``joint_commands`` (sensor_msgs/JointState, position and
velocity per slider, matched by name), integrates the drive model of
:mod:`pkm_control.runtime.drives` with its own fixed step, and publishes
``joint_states`` (sensor_msgs/JointState, stamped with the model time of the
sample) at ``rate``, ``sim_axes_status`` (diagnostic_msgs/DiagnosticStatus)
on every change and at ``status_rate``, and ``/diagnostics`` at 1 Hz.

Faults are injected at runtime through the ``fault_*`` parameters; the
``~/reset_faults`` service (std_srvs/Trigger) sets them all back to neutral
and clears the latched end-stop counters.

Run: ``sim_axes_node --ros-args --params-file config/common.yaml --params-file
config/orthoglide.yaml``.
"""

from __future__ import annotations

import math
import sys
import time

from builtin_interfaces.msg import Time as TimeMsg
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import ParameterDescriptor, ParameterType, SetParametersResult
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger

from pkm_control import kinematics
from pkm_control.ros.common import (COMMAND_QOS, STATUS_QOS, STREAM_QOS, declare_float,
                                    declare_joint_names, declare_machine, int_descriptor,
                                    param_value, run_node)
from pkm_control.runtime.drives import (MODELS, PARAMETER_BOUNDS, DriveConfig, Faults, SimAxes,
                                  SimAxesError, format_value, match_joint_command)

NODE_NAME = 'sim_axes_node'
DIAGNOSTICS_PERIOD = 1.0  # s
# A tick this late (s) is logged (throttled): the drives then see commands
# late and the following error reflects this process, not the controller.
LATE_WARNING = 0.02
# Commands stamped further ahead of this node's clock than this (s) mean
# the two processes' clocks disagree (a system clock step between their
# starts); they are applied on receipt, and the following error shows it.
CLOCK_TOLERANCE = 0.005
# Longest stall of this process (s) after which the commands queued during
# it are still applied at their stamps (joint_commands is 200 deep).
MAX_REPLAY = 0.4

# Drive-model parameters: node parameter -> DriveConfig field.
_MODEL_FLOATS = {
    'bandwidth': 'bandwidth',
    'damping': 'damping',
    'velocity_feedforward': 'velocity_feedforward',
    'encoder_resolution': 'encoder_resolution',
    'noise_stddev': 'noise_stddev',
    'integration_step': 'integration_step',
    'max_catch_up': 'max_catch_up',
    'command_extrapolation': 'command_extrapolation',
}
_DEFAULTS = DriveConfig(joint_range=1.0)

# DriveConfig fields whose node parameter has another name.
_PARAMETER_OF_FIELD = {'model': 'drive_model', 'max_velocity': 'drive_max_velocity',
                       'max_acceleration': 'drive_max_acceleration'}

# Fault parameters settable at runtime, with their neutral values.
FAULT_PARAMETERS = {
    'fault_frozen_feedback': False,
    'fault_feedback_dropped': False,
    'fault_stalled_joint': '',
    'fault_feedback_delay': 0.0,
    'fault_drop_fraction': 0.0,
}


def _bounded_description(key: str) -> str:
    low, high, unit, text = PARAMETER_BOUNDS[key]
    return f'{text}' + (f' ({unit})' if unit else '')


class SimAxesNode(Node):
    """The simulated drives as a ROS node; see the module docstring."""

    def __init__(self, **kwargs):
        super().__init__(NODE_NAME, **kwargs)
        self.machine = declare_machine(self)
        self.joint_names = declare_joint_names(self)
        self.get_logger().info(f'machine {self.machine.describe()}')
        self.rate = declare_float(self, 'rate', 1000.0, 'joint_states publishing rate (Hz)',
                                  1.0, 10000.0, read_only=True)
        self.status_rate = declare_float(self, 'status_rate', 10.0,
                                         'periodic sim_axes_status rate (Hz)', 0.1, 100.0,
                                         read_only=True)
        self.declare_parameter(
            'drive_model', _DEFAULTS.model,
            ParameterDescriptor(type=ParameterType.PARAMETER_STRING, read_only=True,
                                description='drive model: ' + ', '.join(MODELS)))
        # pkm-bringup --ideal-axes passes ideal:=true.
        self.declare_parameter(
            'ideal', False,
            ParameterDescriptor(type=ParameterType.PARAMETER_BOOL, read_only=True,
                                description='shorthand: true selects drive_model ideal'))
        model_values = {}
        for name, field in _MODEL_FLOATS.items():
            low, high, _, _ = PARAMETER_BOUNDS[field]
            model_values[field] = declare_float(self, name, getattr(_DEFAULTS, field),
                                                _bounded_description(field), low, high,
                                                read_only=True)
        for name, field in (('drive_max_velocity', 'max_velocity'),
                            ('drive_max_acceleration', 'max_acceleration')):
            self.declare_parameter(
                name, list(getattr(_DEFAULTS, field)),
                ParameterDescriptor(type=ParameterType.PARAMETER_DOUBLE_ARRAY, read_only=True,
                                    description=_bounded_description(field)
                                    + ', two values in [{:g}, {:g}]'.format(
                                        *PARAMETER_BOUNDS[field][:2])))
            model_values[field] = list(self.get_parameter(name).value)
        self.declare_parameter('random_seed', 0, int_descriptor(
            'seed of the feedback noise and of the message drops', 0, 2 ** 31 - 1,
            read_only=True))
        timeout_low, timeout_high, _, _ = PARAMETER_BOUNDS['command_timeout']
        command_timeout = declare_float(self, 'command_timeout', _DEFAULTS.command_timeout,
                                        _bounded_description('command_timeout'),
                                        timeout_low, timeout_high)
        self.declare_parameter(
            'start_position', [],
            ParameterDescriptor(dynamic_typing=True, read_only=True,
                                description='initial slider positions [rho1, rho2] (m) in '
                                            '[0, Drho]; empty = inverse kinematics of the '
                                            'work area centre'))
        try:
            config = DriveConfig(joint_range=self.machine.geometry.joint_range,
                                 model='ideal' if self.get_parameter('ideal').value
                                 else self.get_parameter('drive_model').value,
                                 random_seed=self.get_parameter('random_seed').value,
                                 command_timeout=command_timeout, **model_values)
        except SimAxesError as error:  # name the parameter, not the library field
            raise SimAxesError(_PARAMETER_OF_FIELD.get(error.field, error.field),
                               error.reason) from None
        if config.integration_step > 1.0 / self.rate + 1e-12:
            raise SimAxesError('integration_step', f'must be <= 1 / rate = {1.0 / self.rate:g} s '
                                                   f'so that every message carries a new '
                                                   f'sample, got {config.integration_step!r}')
        self.sim = SimAxes(config, self._start_position(), joint_names=self.joint_names)
        self._declare_faults()
        self.add_on_set_parameters_callback(self._check_parameters)
        self.add_post_set_parameters_callback(self._apply_parameters)

        self._t0_monotonic_ns = time.monotonic_ns()
        self._t0_stamp_ns = self.get_clock().now().nanoseconds
        self._last_command_due = None   # model time (s) of the latest command
        self._last_tick = None           # model time (s) of the previous tick
        self._command_wait = 0.0         # s this process ran since it last read a command
        self.tick_late_max = 0.0         # s beyond one period, worst so far
        self.command_lead_max = 0.0      # s a command's stamp was ahead of us, worst
        self.state_publisher = self.create_publisher(JointState, 'joint_states', STREAM_QOS)
        self.status_publisher = self.create_publisher(DiagnosticStatus, 'sim_axes_status',
                                                      STATUS_QOS)
        self.diagnostics_publisher = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self.create_subscription(JointState, 'joint_commands', self._on_command,
                                 COMMAND_QOS)
        self.create_service(Trigger, '~/reset_faults', self._on_reset_faults)
        self._state_msg = JointState(name=list(self.joint_names))
        self._signature = None
        self._published_time = -1.0
        self._rate_window = (time.monotonic(), 0)
        self.measured_rate = 0.0
        # One timer: every executor wake-up rebuilds the wait set from all
        # entities, so fewer timers cost less at 1 kHz.
        self._next_status = time.monotonic()
        self._next_diagnostics = time.monotonic() + DIAGNOSTICS_PERIOD
        self.create_timer(1.0 / self.rate, self._tick)
        self.get_logger().info(
            f'{config.model} drives, bandwidth {config.bandwidth:g} rad/s, damping '
            f'{config.damping:g}, feed-forward {config.velocity_feedforward:g}, step '
            f'{config.integration_step:g} s, joint_states at {self.rate:g} Hz, start '
            f'{list(self.sim.position)} m')
        self._publish_status()

    # ---------------------------------------------------------------- set-up
    def _start_position(self):
        # An empty YAML list arrives unset (None).
        value = list(self.get_parameter('start_position').value or [])
        if value:
            if len(value) != 2 or not all(isinstance(v, (int, float)) and not isinstance(v, bool)
                                          for v in value):
                raise SimAxesError('start_position', f'must be empty or two numbers (m), got '
                                                     f'{value!r}')
            return [float(v) for v in value]
        center = self.machine.work_area.center
        joints, status = kinematics.inverse_kinematics(self.machine.geometry, center)
        if status != kinematics.PointStatus.OK:
            raise SimAxesError('start_position', f'the work area centre {center} m has no valid '
                                                 f'joint position: '
                                                 f'{kinematics.status_reason(status)}')
        return [float(v) for v in joints]

    def _declare_faults(self):
        descriptions = {
            'fault_frozen_feedback': 'fault: joint_states repeat the values of the moment this '
                                     'was set, stamps advancing',
            'fault_feedback_dropped': 'fault: no joint_states at all',
            'fault_stalled_joint': 'fault: name of a mechanically blocked slider, '
                                   'empty for none',
        }
        for name in ('fault_frozen_feedback', 'fault_feedback_dropped'):
            self.declare_parameter(name, False, ParameterDescriptor(
                type=ParameterType.PARAMETER_BOOL, description=descriptions[name]))
        self.declare_parameter('fault_stalled_joint', '', ParameterDescriptor(
            type=ParameterType.PARAMETER_STRING,
            description=descriptions['fault_stalled_joint'] + ': ' + ', '.join(self.joint_names)))
        for name in ('fault_feedback_delay', 'fault_drop_fraction'):
            key = name[len('fault_'):]
            low, high, _, _ = PARAMETER_BOUNDS[key]
            declare_float(self, name, 0.0, _bounded_description(key), low, high)
        # Faults given at start-up (YAML or -p) apply from the start.
        self.sim.set_faults(self._faults_from({}))

    def _faults_from(self, changes: dict) -> Faults:
        """Faults from the current parameters, overridden by ``changes`` (name -> value)."""
        def value(name):
            return changes[name] if name in changes else param_value(self, name)
        stalled = value('fault_stalled_joint')
        if stalled and stalled not in self.joint_names:
            raise SimAxesError('fault_stalled_joint', f'must be empty or one of '
                                                      f'{", ".join(self.joint_names)}, got '
                                                      f'{stalled!r}')
        return Faults(frozen_feedback=value('fault_frozen_feedback'),
                      feedback_dropped=value('fault_feedback_dropped'),
                      stalled_axis=self.joint_names.index(stalled) if stalled else -1,
                      feedback_delay=value('fault_feedback_delay'),
                      drop_fraction=value('fault_drop_fraction'))

    # ------------------------------------------------------------ parameters
    def _check_parameters(self, parameters) -> SetParametersResult:
        changes = {}
        for parameter in parameters:
            name, value = parameter.name, parameter.value
            if isinstance(value, int) and not isinstance(value, bool):
                value = float(value)
            if name in ('fault_feedback_delay', 'fault_drop_fraction', 'command_timeout'):
                key = name[len('fault_'):] if name.startswith('fault_') else name
                low, high, unit, _ = PARAMETER_BOUNDS[key]
                if not isinstance(value, float) or not (math.isfinite(value)
                                                        and low <= value <= high):
                    unit = f' {unit}' if unit else ''
                    return SetParametersResult(
                        successful=False,
                        reason=f'{name} must be a number in [{low:g}, {high:g}]{unit}, '
                               f'got {parameter.value!r}')
            elif name == 'fault_stalled_joint' and value not in ('', *self.joint_names):
                return SetParametersResult(
                    successful=False,
                    reason=f'fault_stalled_joint must be empty or one of '
                           f'{", ".join(self.joint_names)}, got {value!r}')
            changes[name] = value
        faults = {k: v for k, v in changes.items() if k in FAULT_PARAMETERS}
        if faults:
            try:
                self._faults_from(faults)
            except SimAxesError as error:  # types the descriptors did not catch
                return SetParametersResult(successful=False, reason=str(error))
        return SetParametersResult(successful=True)

    def _apply_parameters(self, parameters) -> None:
        names = {p.name for p in parameters}
        if 'command_timeout' in names:
            self.sim.set_command_timeout(param_value(self, 'command_timeout'))
        if names & set(FAULT_PARAMETERS):
            self.sim.set_faults(self._faults_from({}))
            active = self.sim.faults.active(self.joint_names)
            self.get_logger().warn(f'faults now: {", ".join(active) or "none"}')
            self._publish_status()

    def _on_reset_faults(self, request, response):
        active = self.sim.faults.active(self.joint_names)
        self.set_parameters([Parameter(name, value=value)
                             for name, value in FAULT_PARAMETERS.items()])
        self.sim.clear_faults()
        self._publish_status()
        response.success = True
        response.message = ('cleared ' + ', '.join(active)) if active else 'no fault was active'
        response.message += '; end-stop counters cleared'
        return response

    # -------------------------------------------------------------- streams
    def _model_now(self) -> float:
        return (time.monotonic_ns() - self._t0_monotonic_ns) * 1e-9

    def _command_times(self, msg: JointState, now: float):
        """(due, stamp): model times (s) at which a command takes effect and that it is for.

        A real drive receives each cyclic command when it is due; this
        process may read it late (a stall of its own on a loaded machine),
        and integrating up to the reading time would turn that stall into
        following error that real drives would not have.  So a stamped
        command takes effect at its stamp (the time the trajectory node
        computed it for), never in the future and never more than
        ``command_timeout`` in the past (MAX_REPLAY after a stall of this
        process), and the drive's reference moves on from its stamp (see
        :mod:`pkm_control.runtime.drives`); an unstamped one takes effect when
        read, stamp None.
        """
        stamp_ns = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        if stamp_ns == 0:
            return now, None
        stamp = (stamp_ns - self._t0_stamp_ns) * 1e-9
        lead = stamp - now
        if lead > CLOCK_TOLERANCE:
            self.command_lead_max = max(self.command_lead_max, lead)
            self.get_logger().warn(
                f'joint_commands stamped {lead * 1e3:.1f} ms ahead of this node\'s clock: '
                f'the clocks of the two processes disagree; applied on receipt',
                throttle_duration_sec=5.0)
        # Never before command_timeout ago, unless the model is still further
        # back (this process stalled, the commands waited in the queue): then
        # at their stamps, within MAX_REPLAY.
        earliest = max(min(now - self.sim.config.command_timeout, self.sim.time),
                       now - MAX_REPLAY)
        return min(max(stamp, earliest), now), stamp

    def _on_command(self, msg: JointState) -> None:
        result, positions, velocities = match_joint_command(
            self.joint_names, msg.name, msg.position, msg.velocity)
        if result.ok:
            due, stamp = self._command_times(msg, self._model_now())
            result = self.sim.set_command(positions, velocities, now=due, stamp=stamp)
            if result.ok:
                self._last_command_due = max(due, self._last_command_due or due)
                self._command_wait = 0.0
        else:
            self.sim.note_rejection(result)
        if not result.ok:
            self.get_logger().warn(f'joint_commands rejected: {result.code}: {result.reason}',
                                   throttle_duration_sec=1.0)

    def _tick(self) -> None:
        # No new step since the last message (a late tick's follower):
        # sending the sample again would repeat a stamp.  Commands advance
        # the model too, so compare times rather than count steps here.
        now = self._model_now()
        period = 1.0 / self.rate
        if self._last_tick is not None:
            gap = now - self._last_tick
            if gap - period > LATE_WARNING:
                self.tick_late_max = max(self.tick_late_max, gap - period)
                self.get_logger().warn(f'tick {(gap - period) * 1e3:.1f} ms late: commands '
                                       f'queued meanwhile are applied at their stamps',
                                       throttle_duration_sec=5.0)
                # This process stalled, not the controller: the commands sent
                # meanwhile wait unread in the queue, so the stall counts as
                # one period until they have been read.
                gap = period
            self._command_wait += gap
        self._last_tick = now
        horizon = now
        last = self._last_command_due
        if last is not None and self._command_wait <= self.sim.config.command_timeout:
            # Commands are flowing: run at most one tick past the latest, so
            # that commands still queued behind a stall of this process are
            # applied at their own times (see _command_times).  Once none has
            # come for command_timeout the model runs on with the clock and
            # holds.
            horizon = min(now, last + period)
        self.sim.advance(horizon)
        if self.sim.time <= self._published_time:
            return
        self._published_time = self.sim.time
        sample = self.sim.feedback()
        if sample is not None:
            msg = self._state_msg
            msg.header.stamp = self._stamp(sample.time)
            msg.position = list(sample.position)
            msg.velocity = list(sample.velocity)
            self.state_publisher.publish(msg)
        now = time.monotonic()
        if now >= self._next_diagnostics:
            self._next_diagnostics = max(self._next_diagnostics + DIAGNOSTICS_PERIOD, now)
            self._publish_diagnostics()
        if now >= self._next_status or self.sim.status_signature() != self._signature:
            self._publish_status()

    def _publish_status(self) -> None:
        now = time.monotonic()
        self._next_status = max(self._next_status + 1.0 / self.status_rate, now)
        self._signature = self.sim.status_signature()
        self.status_publisher.publish(self._status_message())

    def _stamp(self, model_time: float):
        stamp_ns = self._t0_stamp_ns + int(round(model_time * 1e9))
        return TimeMsg(sec=stamp_ns // 1_000_000_000, nanosec=stamp_ns % 1_000_000_000)

    def _status_message(self) -> DiagnosticStatus:
        status = self.sim.status()
        now = time.monotonic()
        start, sent = self._rate_window
        total = int(dict(status.values)['samples_sent'])
        if now - start >= 0.5:
            self.measured_rate = (total - sent) / (now - start)
            self._rate_window = (now, total)
        values = [KeyValue(key='architecture', value=self.machine.name),
                  KeyValue(key='rate', value=format_value(self.rate)),
                  KeyValue(key='measured_rate', value=format_value(float(self.measured_rate))),
                  KeyValue(key='tick_late_max', value=format_value(self.tick_late_max)),
                  KeyValue(key='command_lead_max', value=format_value(self.command_lead_max))]
        values += [KeyValue(key=k, value=v) for k, v in status.values]
        return DiagnosticStatus(level=bytes([status.level]), name=self.get_name(),
                                message=status.message, hardware_id=self.machine.name,
                                values=values)

    def _publish_diagnostics(self) -> None:
        array = DiagnosticArray(status=[self._status_message()])
        array.header.stamp = self.get_clock().now().to_msg()
        self.diagnostics_publisher.publish(array)


def main(args=None):
    return run_node(SimAxesNode, NODE_NAME, args)


if __name__ == '__main__':
    sys.exit(main())
