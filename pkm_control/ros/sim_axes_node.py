"""sim_axes_node: simulated joint drives over ROS (a thin adapter over runtime.drives).

One drive per joint of ``joint_names`` (the two sliders and, with a third
name, the Z slide: the same model, its end stops at ``z_range``, its own
home switch at ``z_home_switch_position``).  Subscribes ``joint_commands``
(sensor_msgs/JointState, position and velocity per joint, matched by
name), integrates the drive model of :mod:`pkm_control.runtime.drives`
with its own fixed step, and publishes
``joint_states`` (sensor_msgs/JointState, stamped with the model time of the
sample) at ``rate``, ``sim_axes_status`` (diagnostic_msgs/DiagnosticStatus,
keys :class:`pkm_control.contract.DriveKey`) on every change and at
``status_rate``, and ``/diagnostics`` at 1 Hz.  The commands are read and
the joint states written as CDR bytes (:mod:`pkm_control.ros.cdr`), no
message object per cycle.  The parameters are the rows of
:data:`pkm_control.runtime.drives.DRIVE_PARAMETERS`.

Faults are injected at runtime through the ``fault_*`` parameters; the
``~/reset_faults`` service (std_srvs/Trigger) sets them all back to neutral
and clears the latched end-stop counters and a failed homing.

With ``start_homed`` false the drives start unreferenced (as a real machine
does): ``~/home`` (std_srvs/Trigger, answers at once) starts the drive-side
homing of :mod:`pkm_control.runtime.drives.homing`; ``sim_axes_status``
keys ``homing_state`` and ``{joint}_homed`` say where it is.

Run: ``sim_axes_node --ros-args --params-file config/common.yaml --params-file
config/orthoglide.yaml``.
"""

from __future__ import annotations

import sys
import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import ParameterType, SetParametersResult
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger

from pkm_control import kinematics
from pkm_control.contract import DriveKey, Topic
from pkm_control.outcome import format_value
from pkm_control.params import ParameterError
from pkm_control.machine import axis_count
from pkm_control.ros.axes import z_range, z_start
from pkm_control.ros.cdr import JointStateReader, JointStateValues, JointStateWriter
from pkm_control.ros.common import (COMMAND_QOS, STATUS_QOS, STREAM_QOS, LeanNode,
                                    PolledSubscription, declare_joint_names, declare_machine,
                                    declare_specs, descriptor, param_value, parameter_refusal,
                                    run_node)
from pkm_control.runtime.drives import (DRIVE_PARAMETERS, FAULT_PARAMETERS, PARAMETERS,
                                        CommandPacer, DriveCode, DriveConfig, Faults,
                                        HomingConfig, SimAxes, SimAxesError, match_joint_command)
from pkm_control.runtime.drives.pacing import CLOCK_TOLERANCE

NODE_NAME = 'sim_axes_node'
DIAGNOSTICS_PERIOD = 1.0  # s
FAULT_NAMES = frozenset(spec.name for spec in FAULT_PARAMETERS)
# Joint positions whose empty default means the work area centre (dynamic typing).
CENTRE_DEFAULTED = ('start_position', 'home_position')


class SimAxesNode(LeanNode):
    """The simulated drives as a ROS node; see the module docstring."""

    def __init__(self, **kwargs):
        super().__init__(NODE_NAME, **kwargs)
        self.machine = declare_machine(self)
        self.joint_names = declare_joint_names(self)
        self.get_logger().info(f'machine {self.machine.describe()}')
        values = declare_specs(self, [spec for spec in DRIVE_PARAMETERS
                                      if spec.name not in CENTRE_DEFAULTED])
        self.rate, self.status_rate = values['rate'], values['status_rate']
        config = DriveConfig.from_parameters(self.machine.geometry.joint_range, values,
                                             axis_count(self.joint_names),
                                             z_range(self, self.joint_names))
        self.drives = config
        if config.integration_step > 1.0 / self.rate + 1e-12:
            raise ParameterError('integration_step', f'must be <= 1 / rate = '
                                                     f'{1.0 / self.rate:g} s so that every '
                                                     f'message carries a new sample, got '
                                                     f'{config.integration_step!r}')
        start = self._joint_position('start_position')
        homing = HomingConfig.from_parameters(config.joint_range,
                                              self._joint_position('home_position'), values,
                                              config.z_range)
        self.sim = SimAxes(config, start, joint_names=self.joint_names, homing=homing)
        # Faults given at start-up (YAML or -p) apply from the start.
        self.sim.set_faults(Faults.from_parameters(values, self.joint_names))
        self.add_on_set_parameters_callback(self._check_parameters)
        self.add_post_set_parameters_callback(self._apply_parameters)

        self._t0_monotonic_ns = time.monotonic_ns()
        self._t0_stamp_ns = self.get_clock().now().nanoseconds
        self.pacer = CommandPacer(1.0 / self.rate)
        self.state_publisher = self.create_publisher(JointState, Topic.JOINT_STATES, STREAM_QOS)
        self.status_publisher = self.create_publisher(DiagnosticStatus, Topic.SIM_AXES_STATUS,
                                                      STATUS_QOS)
        self.diagnostics_publisher = self.create_publisher(DiagnosticArray, Topic.DIAGNOSTICS,
                                                           10)
        # Read at each tick, oldest first (each command applies at its
        # stamp): a callback per command would wake the executor twice per
        # cycle.  COMMAND_QOS keeps enough of them between two ticks.
        self.commands = PolledSubscription(self, JointState, Topic.JOINT_COMMANDS, COMMAND_QOS,
                                           raw=True)
        self._command_reader = JointStateReader()  # the bytes read, no message object
        self.create_service(Trigger, '~/reset_faults', self._on_reset_faults)
        self.create_service(Trigger, '~/home', self._on_home)
        # joint_states as CDR bytes: no conversion of a message each step (ros/cdr.py).
        self._state_writer = JointStateWriter(self.joint_names)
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
    def _joint_position(self, name: str):
        spec = PARAMETERS[name]
        # Empty by default, and an empty list has no type: dynamic typing.
        desc = descriptor(spec)
        desc.type, desc.dynamic_typing = ParameterType.PARAMETER_NOT_SET, True
        self.declare_parameter(spec.name, [], desc)
        # An empty YAML list arrives unset (None).
        value = self.get_parameter(spec.name).value
        count = self.drives.joint_count
        if value is not None and len(value):
            if len(value) != count:
                raise SimAxesError(name, f'must have one value per joint ({count}: '
                                         f'{list(self.joint_names)}), got {list(value)!r}')
            return list(spec.check(value))
        center = self.machine.work_area.center
        joints, status = kinematics.inverse_kinematics(self.machine.geometry, center)
        if status != kinematics.PointStatus.OK:
            raise SimAxesError(name, f'must be given: the work area centre {center} '
                                                 f'm has no valid joint position: '
                                                 f'{kinematics.status_reason(status)}')
        z = [z_start(self.drives.z_range)] if count == 3 else []
        return [float(v) for v in joints] + z

    def _fault_values(self, changes: dict) -> dict:
        """The fault parameters' values, overridden by ``changes`` (name -> value)."""
        return {name: changes[name] if name in changes else param_value(self, name)
                for name in FAULT_NAMES}

    # ------------------------------------------------------------ parameters
    def _check_parameters(self, parameters) -> SetParametersResult:
        why = parameter_refusal(PARAMETERS, parameters)
        changes = {p.name: p.value for p in parameters if p.name in FAULT_NAMES}
        if not why and changes:
            try:  # the stalled joint's name, which no row can know
                Faults.from_parameters(self._fault_values(changes), self.joint_names)
            except SimAxesError as error:
                why = str(error)
        return SetParametersResult(successful=not why, reason=why)

    def _apply_parameters(self, parameters) -> None:
        names = {p.name for p in parameters}
        if 'command_timeout' in names:
            self.sim.set_command_timeout(param_value(self, 'command_timeout'))
        if names & FAULT_NAMES:
            self.sim.set_faults(Faults.from_parameters(self._fault_values({}),
                                                       self.joint_names))
            active = self.sim.faults.active(self.joint_names)
            self.get_logger().warn(f'faults now: {", ".join(active) or "none"}')
            self._publish_status()

    def _on_reset_faults(self, request, response):
        active = self.sim.faults.active(self.joint_names)
        self.set_parameters([Parameter(spec.name, value=spec.default)
                             for spec in FAULT_PARAMETERS])
        self.sim.clear_faults()
        self._publish_status()
        response.success = True
        response.message = ('cleared ' + ', '.join(active)) if active else 'no fault was active'
        response.message += '; end-stop counters cleared'
        return response

    def _on_home(self, request, response):
        verdict = self.sim.home()
        response.success = verdict.ok
        response.message = ('homing started' if verdict.ok
                            else f'{verdict.code}: {verdict.reason}')
        self.get_logger().info(f'~/home: {response.message}')
        self._publish_status()
        return response

    # -------------------------------------------------------------- streams
    def _model_now(self) -> float:
        return (time.monotonic_ns() - self._t0_monotonic_ns) * 1e-9

    def _on_command(self, msg: JointStateValues, received: float) -> None:
        result, positions, velocities = match_joint_command(
            self.joint_names, msg.name, msg.position, msg.velocity)
        if result.ok:
            # A stamped command takes effect at its stamp (runtime.drives.pacing).
            stamp = None if msg.stamp_ns == 0 else (msg.stamp_ns - self._t0_stamp_ns) * 1e-9
            due, stamp, lead = self.pacer.command_times(
                stamp, received, self.sim.time, self.sim.config.command_timeout)
            if lead > CLOCK_TOLERANCE:
                self.get_logger().warn(
                    f'joint_commands stamped {lead * 1e3:.1f} ms ahead of this node\'s clock: '
                    f'the clocks of the two processes disagree; applied on receipt',
                    throttle_duration_sec=5.0)
            result = self.sim.set_command(positions, velocities, now=due, stamp=stamp)
            if result.ok:
                self.pacer.command_applied(due)
        else:
            self.sim.note_rejection(result)
        if not result.ok and result.code != DriveCode.HOMING:  # ignored while homing, counted
            self.get_logger().warn(f'joint_commands rejected: {result.code}: {result.reason}',
                                   throttle_duration_sec=1.0)

    def _tick(self) -> None:
        for data, received_ns in self.commands.take_all():
            self._on_command(self._command_reader.read(data),
                             (received_ns - self._t0_monotonic_ns) * 1e-9)
        horizon, late = self.pacer.tick(self._model_now(), self.sim.config.command_timeout)
        if late:
            self.get_logger().warn(f'tick {late * 1e3:.1f} ms late: commands queued '
                                   f'meanwhile are applied at their stamps',
                                   throttle_duration_sec=5.0)
        self.sim.advance(horizon)
        # No new step since the last message (a late tick's follower):
        # sending the sample again would repeat a stamp.  Commands advance
        # the model too, so compare times rather than count steps here.
        if self.sim.time <= self._published_time:
            return
        self._published_time = self.sim.time
        sample = self.sim.feedback()
        if sample is not None:
            self.state_publisher.publish(self._state_writer.serialise(
                self._stamp_ns(sample.time), sample.position, sample.velocity))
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

    def _stamp_ns(self, model_time: float) -> int:
        return self._t0_stamp_ns + int(round(model_time * 1e9))

    def _status_message(self) -> DiagnosticStatus:
        status = self.sim.status()
        now = time.monotonic()
        start, sent = self._rate_window
        total = self.sim.samples_sent
        if now - start >= 0.5:
            self.measured_rate = (total - sent) / (now - start)
            self._rate_window = (now, total)
        values = [(DriveKey.ARCHITECTURE, self.machine.name),
                  (DriveKey.RATE, self.rate),
                  (DriveKey.MEASURED_RATE, float(self.measured_rate)),
                  (DriveKey.TICK_LATE_MAX, self.pacer.tick_late_max),
                  (DriveKey.COMMAND_LEAD_MAX, self.pacer.command_lead_max)]
        values = [KeyValue(key=k, value=format_value(v)) for k, v in values]
        values += [KeyValue(key=k, value=v) for k, v in status.values]
        return DiagnosticStatus(level=bytes([status.level]), name=self.get_name(),
                                message=status.message, hardware_id=self.machine.name,
                                values=values)

    def _publish_diagnostics(self) -> None:
        array = DiagnosticArray(status=[self._status_message()])
        array.header.stamp = self.get_clock().now().to_msg()
        self.diagnostics_publisher.publish(array)


def main(args=None):
    """Entry point of ``sim_axes_node``."""
    return run_node(SimAxesNode, NODE_NAME, args)


if __name__ == '__main__':
    sys.exit(main())
