"""sim_axes_node as a separate process over real DDS topics.

One node process (the orthoglide without Z, config/orthoglide_2axis.yaml) serves every test
in this module, in test order: joint_states at the configured rate from the
start position, commands followed, end stops reported, faults set through
parameters at runtime taking effect and clearing.  Waits are on conditions
with timeouts; rate bounds are generous because the machine is shared.
"""

import math
import statistics
import threading
import time

import pytest

from pkm_control.tools.testing import NodeProcess, RosClient, wait_for

rclpy = pytest.importorskip('rclpy')

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus  # noqa: E402
from rcl_interfaces.msg import Parameter as ParameterMsg  # noqa: E402
from rcl_interfaces.msg import ParameterType, ParameterValue  # noqa: E402
from rcl_interfaces.srv import GetParameters, SetParameters  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_srvs.srv import Trigger  # noqa: E402

from pkm_control import kinematics  # noqa: E402
from pkm_control.contract import DriveCommandState, DriveKey, Topic  # noqa: E402
from pkm_control.machine import preset_machine  # noqa: E402
from pkm_control.ros.common import (STATUS_QOS, STREAM_QOS, config_file,  # noqa: E402
                                    machine_params)

RATE = 1000.0
ENCODER_RESOLUTION = 1.0e-7
NAMES = ['rho1', 'rho2']
# The rig speaks two-joint messages: the orthoglide without its Z slide.
# Three joints over DDS: test_runtime_z.py and every NodeSet test.
TWO_AXIS = config_file('orthoglide_2axis.yaml')
K = DriveKey


class Rig:
    """The node process, a test client, recorders and helpers."""

    def __init__(self):
        self.machine = preset_machine('orthoglide')
        self.node = NodeProcess('sim_axes_node', ros_args=[
            *machine_params('orthoglide', TWO_AXIS),
            # Node-prefixed: a plain -p does not override the YAML's node section.
            '-p', f'sim_axes_node:rate:={RATE}',
            '-p', f'sim_axes_node:encoder_resolution:={ENCODER_RESOLUTION}',
            '-p', 'sim_axes_node:drive_model:=second_order',
            '-p', 'sim_axes_node:command_timeout:=0.2'])
        self.client = RosClient('sim_axes_test')
        node = self.client.node
        self.lock = threading.Lock()
        self.states = []  # (receive time, msg)
        node.create_subscription(JointState, Topic.JOINT_STATES, self._on_state, STREAM_QOS)
        self.statuses = self.client.recorder(DiagnosticStatus, Topic.SIM_AXES_STATUS, STATUS_QOS)
        self.diagnostics = self.client.recorder(DiagnosticArray, Topic.DIAGNOSTICS, 10)
        self.commands = node.create_publisher(JointState, Topic.JOINT_COMMANDS, STREAM_QOS)
        self.set_client = node.create_client(SetParameters, 'sim_axes_node/set_parameters')
        self.get_client = node.create_client(GetParameters, 'sim_axes_node/get_parameters')
        self.reset_client = node.create_client(Trigger, 'sim_axes_node/reset_faults')

    def _on_state(self, msg):
        with self.lock:
            self.states.append((time.monotonic(), msg))

    def state_count(self):
        with self.lock:
            return len(self.states)

    def states_since(self, index):
        with self.lock:
            return [msg for _, msg in self.states[index:]]

    def latest(self):
        with self.lock:
            return self.states[-1][1]

    def status(self):
        """The newest sim_axes_status as (level, message, values dict)."""
        msg = self.statuses[-1]
        return msg.level, msg.message, {kv.key: kv.value for kv in msg.values}

    def wait_status(self, predicate, timeout=5.0):
        return wait_for(lambda: bool(self.statuses) and predicate(*self.status()), timeout)

    def send(self, positions, velocities=(0.0, 0.0), names=NAMES):
        msg = JointState(name=list(names), position=[float(p) for p in positions],
                         velocity=[float(v) for v in velocities])
        msg.header.stamp = self.client.node.get_clock().now().to_msg()
        self.commands.publish(msg)

    def stream(self, positions, duration, velocities=(0.0, 0.0), period=0.005):
        """Publish the same command every ``period`` s for ``duration`` s (holds it fresh)."""
        end = time.monotonic() + duration
        while time.monotonic() < end:
            self.send(positions, velocities)
            time.sleep(period)

    def call(self, client, request, timeout=10.0):
        assert client.wait_for_service(timeout_sec=timeout), client.srv_name
        future = client.call_async(request)
        assert wait_for(future.done, timeout), f'no response from {client.srv_name}'
        return future.result()

    def set_parameter(self, name, value):
        if isinstance(value, bool):
            pv = ParameterValue(type=ParameterType.PARAMETER_BOOL, bool_value=value)
        elif isinstance(value, str):
            pv = ParameterValue(type=ParameterType.PARAMETER_STRING, string_value=value)
        else:
            pv = ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=float(value))
        request = SetParameters.Request(parameters=[ParameterMsg(name=name, value=pv)])
        return self.call(self.set_client, request).results[0]

    def get_parameter(self, name):
        value = self.call(self.get_client, GetParameters.Request(names=[name])).values[0]
        return {ParameterType.PARAMETER_BOOL: value.bool_value,
                ParameterType.PARAMETER_STRING: value.string_value,
                ParameterType.PARAMETER_DOUBLE: value.double_value}[value.type]

    def close(self):
        self.client.close()
        code = self.node.stop()
        return code


@pytest.fixture(scope='module')
def rig():
    rig = Rig()
    try:
        ok = wait_for(lambda: rig.state_count() > 0 and bool(rig.statuses)
                      and rig.commands.get_subscription_count() > 0, 20.0)
        assert ok, 'sim_axes_node not talking:\n' + rig.node.output()
        yield rig
    finally:
        code = rig.close()
        if code != 0:
            print(rig.node.output())
        assert code == 0, f'sim_axes_node exit code {code}'


def test_states_at_the_configured_rate_from_the_start_position(rig):
    start, _ = kinematics.inverse_kinematics(rig.machine.geometry, rig.machine.work_area.center)
    first = rig.latest()
    assert list(first.name) == NAMES
    for measured, expected in zip(first.position, start):
        assert abs(measured - expected) <= ENCODER_RESOLUTION / 2 + 1e-12
    assert list(first.velocity) == [0.0, 0.0]
    count, t0 = rig.state_count(), time.monotonic()
    assert wait_for(lambda: time.monotonic() - t0 >= 2.0, 5.0)
    messages = rig.states_since(count)
    wall_rate = len(messages) / (time.monotonic() - t0)
    # Generous band for a loaded 2-core machine; never above the setting.
    assert 0.5 * RATE <= wall_rate <= 1.1 * RATE, wall_rate
    stamps = [m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec for m in messages]
    intervals = [b - a for a, b in zip(stamps, stamps[1:])]
    assert min(intervals) > 0.0  # strictly increasing stamps
    assert statistics.median(intervals) == pytest.approx(1.0 / RATE, rel=0.5)
    # Stamps follow the wall clock: their span matches the messages' spread in time.
    assert stamps[-1] - stamps[0] <= (time.monotonic() - t0) + 0.05
    level, message, values = rig.status()
    assert level == DiagnosticStatus.OK and 'no command received yet' in message
    assert values[K.COMMAND_STATE] == DriveCommandState.NONE
    assert values[K.ARCHITECTURE] == 'orthoglide'
    assert float(values[K.MEASURED_RATE]) > 0.4 * RATE
    assert wait_for(lambda: bool(rig.diagnostics), 3.0)
    assert rig.diagnostics[-1].status[0].name == 'sim_axes_node'


def test_commands_are_followed_with_consistent_states(rig):
    start = list(rig.latest().position)
    target = [start[0] + 0.01, start[1] - 0.005]
    # Names in the other order: matched by name, not by position.
    end = time.monotonic() + 0.5
    while time.monotonic() < end:
        rig.send([target[1], target[0]], names=['rho2', 'rho1'])
        time.sleep(0.005)
    rig.stream(target, 0.3)
    final = rig.latest()
    for measured, wanted in zip(final.position, target):
        assert abs(measured - wanted) <= ENCODER_RESOLUTION
    _, _, values = rig.status()
    assert values[K.COMMAND_STATE] in (DriveCommandState.FRESH, DriveCommandState.STALE)
    assert abs(float(values[K.joint(K.JOINT_FOLLOWING_ERROR, 'rho1')])) < 1e-6
    # Consistency while it moved: position differences over stamp differences
    # match the reported velocities (encoder quantum / dt of slack).
    rig.send(start)
    moving_from = rig.state_count()
    rig.stream(start, 0.4, period=0.001)  # commands at up to 1 kHz, as a trajectory node
    moving = rig.states_since(moving_from)
    # Commands arriving between ticks do not cost joint_states messages: the
    # rate by the messages' own stamps (this process may read them late).
    span = ((moving[-1].header.stamp.sec - moving[0].header.stamp.sec)
            + 1e-9 * (moving[-1].header.stamp.nanosec - moving[0].header.stamp.nanosec))
    assert span > 0.1 and (len(moving) - 1) / span >= 0.5 * RATE, (len(moving), span)
    speeds = []
    for a, b in zip(moving, moving[1:]):
        dt = (b.header.stamp.sec - a.header.stamp.sec) + 1e-9 * (b.header.stamp.nanosec
                                                                  - a.header.stamp.nanosec)
        if dt <= 0.0:
            continue
        for i in range(2):
            slope = (b.position[i] - a.position[i]) / dt
            mean_velocity = 0.5 * (a.velocity[i] + b.velocity[i])
            # Over one interval the velocity changes by at most a_max * dt.
            assert abs(slope - mean_velocity) <= 2 * ENCODER_RESOLUTION / dt + 20.0 * dt
            speeds.append(abs(mean_velocity))
    assert max(speeds) > 0.01  # it really moved


def test_command_beyond_the_end_stop_is_clamped_and_reported(rig):
    drho = rig.machine.geometry.joint_range
    start = list(rig.latest().position)
    rig.stream([drho + 0.05, start[1]], 0.1)
    clamped = K.joint(K.JOINT_COMMAND_CLAMPED, 'rho1')
    assert rig.wait_status(lambda level, message, v: v[clamped] == 'true')
    level, message, values = rig.status()
    assert level == DiagnosticStatus.WARN and 'clamped: rho1' in message
    assert float(values[K.joint(K.JOINT_COMMAND, 'rho1')]) == drho
    assert int(values[K.joint(K.JOINT_LIMIT_HITS, 'rho1')]) >= 1
    rig.stream([drho + 0.05, start[1]], 1.5)
    assert max(m.position[0] for m in rig.states_since(0)) <= drho + ENCODER_RESOLUTION
    rig.stream(start, 1.5)
    assert abs(rig.latest().position[0] - start[0]) <= ENCODER_RESOLUTION
    assert rig.wait_status(lambda level, message, v: v[clamped] == 'false')


def test_fault_feedback_dropped_set_at_runtime_and_cleared(rig):
    result = rig.set_parameter('fault_feedback_dropped', True)
    assert result.successful, result.reason
    assert rig.wait_status(lambda level, m, v: v[K.ACTIVE_FAULTS] == 'feedback_dropped')
    assert rig.status()[0] == DiagnosticStatus.ERROR
    # Nothing in a 0.5 s window after the change has settled.
    t0 = time.monotonic()
    wait_for(lambda: time.monotonic() - t0 > 0.1, 1.0)
    count = rig.state_count()
    wait_for(lambda: time.monotonic() - t0 > 0.6, 2.0)
    assert rig.state_count() == count
    assert rig.set_parameter('fault_feedback_dropped', False).successful
    assert wait_for(lambda: rig.state_count() > count + 100, 5.0)
    assert rig.wait_status(lambda level, m, v: v[K.ACTIVE_FAULTS] == 'none')


def test_fault_frozen_feedback(rig):
    start = list(rig.latest().position)
    assert rig.set_parameter('fault_frozen_feedback', True).successful
    count = rig.state_count()
    rig.stream([start[0] - 0.01, start[1]], 0.5)
    frozen = rig.states_since(count)
    assert len(frozen) > 50
    assert all(list(m.position) == list(frozen[0].position) for m in frozen)
    assert frozen[-1].header.stamp != frozen[0].header.stamp
    _, _, values = rig.status()
    # It did move.
    assert abs(float(values[K.joint(K.JOINT_POSITION, 'rho1')]) - (start[0] - 0.01)) < 1e-4
    assert rig.set_parameter('fault_frozen_feedback', False).successful
    rig.stream([start[0] - 0.01, start[1]], 0.2)
    assert abs(rig.latest().position[0] - (start[0] - 0.01)) <= ENCODER_RESOLUTION
    rig.stream(start, 0.5)


def test_fault_stalled_joint_and_reset_service(rig):
    start = list(rig.latest().position)
    assert rig.set_parameter('fault_stalled_joint', 'rho2').successful
    target = [start[0], start[1] + 0.01]
    rig.stream(target, 0.5)
    assert abs(rig.latest().position[1] - start[1]) <= ENCODER_RESOLUTION
    assert rig.wait_status(lambda level, m, v: v[K.joint(K.JOINT_STALLED, 'rho2')] == 'true')
    _, message, values = rig.status()
    assert 'stalled_joint:rho2' in message
    assert float(values[K.joint(K.JOINT_FOLLOWING_ERROR, 'rho2')]) == pytest.approx(0.01, abs=1e-6)
    response = rig.call(rig.reset_client, Trigger.Request())
    assert response.success and 'stalled_joint:rho2' in response.message
    assert rig.get_parameter('fault_stalled_joint') == ''
    rig.stream(target, 0.5)
    assert abs(rig.latest().position[1] - target[1]) <= ENCODER_RESOLUTION
    assert rig.wait_status(lambda level, m, v: v[K.ACTIVE_FAULTS] == 'none'
                           and v[K.joint(K.JOINT_LIMIT_HITS, 'rho1')] == '0')


def test_fault_drop_fraction(rig):
    assert rig.set_parameter('fault_drop_fraction', 0.5).successful
    assert rig.wait_status(lambda level, m, v: v[K.ACTIVE_FAULTS] == 'drop_fraction')
    _, _, before = rig.status()
    t0 = time.monotonic()
    wait_for(lambda: time.monotonic() - t0 > 1.0, 2.0)
    assert rig.wait_status(lambda level, m, v: int(v[K.SAMPLES_DROPPED])
                           > int(before[K.SAMPLES_DROPPED]) + 200)
    _, _, after = rig.status()
    dropped = int(after[K.SAMPLES_DROPPED]) - int(before[K.SAMPLES_DROPPED])
    sent = int(after[K.SAMPLES_SENT]) - int(before[K.SAMPLES_SENT])
    assert dropped / (dropped + sent) == pytest.approx(0.5, abs=0.1)
    assert rig.set_parameter('fault_drop_fraction', 0.0).successful


def test_bad_fault_parameters_are_refused_with_the_bound(rig):
    result = rig.set_parameter('fault_drop_fraction', 1.5)
    assert not result.successful
    assert 'fault_drop_fraction' in result.reason and '[0, 1]' in result.reason
    result = rig.set_parameter('fault_stalled_joint', 'rho3')
    assert not result.successful and 'rho1, rho2' in result.reason
    result = rig.set_parameter('fault_feedback_delay', -0.1)
    assert not result.successful and 'fault_feedback_delay' in result.reason
    assert rig.get_parameter('fault_drop_fraction') == 0.0
    # Read-only drive parameters cannot change under a running model.
    assert not rig.set_parameter('bandwidth', 10.0).successful
    assert rig.node.alive()
    assert math.isfinite(rig.latest().position[0])


def test_bad_start_position_exits_with_a_clear_error():
    node = NodeProcess('sim_axes_node', name='sim_axes_bad_start', ros_args=[
        *machine_params('orthoglide', TWO_AXIS), '-p', 'start_position:=[5.0, 0.1]'])
    try:
        node.proc.wait(timeout=20.0)
    finally:
        if node.alive():
            node.kill()
    output = node.output()
    assert node.proc.returncode == 1, output
    assert 'start_position' in output and 'outside the joint range' in output
