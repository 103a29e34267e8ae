"""trajectory_node as a separate process over real DDS topics.

One node process (the orthoglide preset's parameter file) serves every test
in this module, in test order.  The test client plays the axes: it echoes
every joint_commands sample back as joint_states with the same stamp (ideal
drives), until a test silences it.  Waits are on conditions with timeouts;
the feedback timeout is raised to 0.5 s so that a loaded machine does not
fault the node by accident, and time bounds are generous.

Limits are checked on the received command stream, differentiated by its
stamps (divided differences; a lost sample only widens a span, which keeps
the bound valid), with the same round-off tolerance as the library tests.
"""

import math
import re
import threading
import time

import numpy as np
import pytest

from pkm_control.tools.testing import NodeProcess, RosClient, wait_for

rclpy = pytest.importorskip('rclpy')

from builtin_interfaces.msg import Duration  # noqa: E402
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus  # noqa: E402
from rcl_interfaces.msg import Parameter as ParameterMsg  # noqa: E402
from rcl_interfaces.msg import ParameterType, ParameterValue  # noqa: E402
from rcl_interfaces.srv import SetParameters  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_srvs.srv import Trigger  # noqa: E402
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint  # noqa: E402

from pkm_control.machine import preset_machine  # noqa: E402
from pkm_control.ros.common import (STATUS_QOS, STREAM_QOS, config_file,  # noqa: E402
                                    machine_params)

NAMES = ['rho1', 'rho2']
# The rig speaks two-joint messages: the orthoglide without its Z slide.
# Three joints over DDS: test_runtime_z.py and every NodeSet test.
TWO_AXIS = config_file('orthoglide_2axis.yaml')
LIMITS = {'velocity': 0.5, 'acceleration': 2.0, 'jerk': 20.0}  # config/orthoglide.yaml
PERIOD_NS = 2_000_000      # control_rate 500 Hz
FEEDBACK_TIMEOUT = 0.5     # s
LIMIT_TOLERANCE = 1e-6     # relative, round-off only (see test_trajectory.py)
START = (0.5, 0.6)
CLIENT = 'trajectory_test'  # the rig's node: the trajectory node's setpoint_source


class Rig:
    """The node process, the echoing test client, recorders and helpers."""

    def __init__(self):
        self.drho = preset_machine('orthoglide').geometry.joint_range
        self.node = NodeProcess('trajectory_node', ros_args=[
            *machine_params('orthoglide', TWO_AXIS),
            # Node-prefixed: a plain -p does not override the YAML's node section.
            '-p', f'trajectory_node:feedback_timeout:={FEEDBACK_TIMEOUT}',
            # The test client plays the IK node the trajectory node is paired with.
            '-p', f'trajectory_node:setpoint_source:={CLIENT}'])
        self.client = RosClient(CLIENT)
        node = self.client.node
        self.lock = threading.Lock()
        self.commands = []
        self.echo = True
        self.state_publisher = node.create_publisher(JointState, 'joint_states', STREAM_QOS)
        node.create_subscription(JointState, 'joint_commands', self._on_command, STREAM_QOS)
        self.statuses = self.client.recorder(DiagnosticStatus, 'trajectory_status', STATUS_QOS)
        self.diagnostics = self.client.recorder(DiagnosticArray, '/diagnostics', 10)
        self.setpoints = node.create_publisher(JointTrajectory, 'joint_setpoints', 10)
        self.stop_client = node.create_client(Trigger, 'trajectory_node/stop')
        self.reset_client = node.create_client(Trigger, 'trajectory_node/reset')
        self.hold_client = node.create_client(Trigger, 'trajectory_node/hold')
        self.resume_client = node.create_client(Trigger, 'trajectory_node/resume')
        self.set_client = node.create_client(SetParameters, 'trajectory_node/set_parameters')

    def _on_command(self, msg):
        with self.lock:
            self.commands.append(msg)
            echo = self.echo
        if echo:
            self.state_publisher.publish(JointState(header=msg.header, name=list(msg.name),
                                                    position=list(msg.position),
                                                    velocity=list(msg.velocity)))

    def publish_state(self, positions):
        msg = JointState(name=NAMES, position=list(positions), velocity=[0.0, 0.0])
        msg.header.stamp = self.client.node.get_clock().now().to_msg()
        self.state_publisher.publish(msg)

    def command_count(self):
        with self.lock:
            return len(self.commands)

    def commands_since(self, index):
        with self.lock:
            return list(self.commands[index:])

    def last_command(self):
        with self.lock:
            return self.commands[-1]

    def status(self):
        """The newest trajectory_status as (level, message, values dict)."""
        msg = self.statuses[-1]
        return msg.level[0] if isinstance(msg.level, bytes) else msg.level, msg.message, \
            {kv.key: kv.value for kv in msg.values}

    def state(self):
        return self.status()[2]['state'] if self.statuses else None

    def wait_state(self, state, timeout=10.0):
        return wait_for(lambda: self.state() == state, timeout)

    def settled_command(self, timeout=1.0):
        """The last command once the stream has stopped changing.

        The node publishes a cycle's command before its status, but the two
        topics reach this client independently: a state change can be seen
        before the command of the same cycle.
        """
        def unchanged():
            with self.lock:
                return len(self.commands) >= 2 and \
                    self.commands[-1].position == self.commands[-2].position
        wait_for(unchanged, timeout)
        return self.last_command()

    def wait_event(self, code, since, timeout=5.0):
        """Wait for a WARN trajectory_status naming ``code`` after message ``since``."""
        def seen():
            return any(code in s.message and s.level in (b'\x01', 1)
                       for s in self.statuses[since:])
        return wait_for(seen, timeout)

    def wait_status(self, predicate, timeout=10.0):
        return wait_for(lambda: bool(self.statuses) and predicate(*self.status()), timeout)

    def send(self, times, positions, velocities, names=NAMES, accelerations=None):
        msg = JointTrajectory(joint_names=list(names))
        rows = accelerations if accelerations is not None else [()] * len(times)
        for t, p, v, a in zip(times, positions, velocities, rows):
            point = JointTrajectoryPoint(positions=[float(x) for x in p],
                                         velocities=[float(x) for x in v],
                                         accelerations=[float(x) for x in a])
            sec = int(math.floor(t))
            point.time_from_start = Duration(sec=sec, nanosec=int(round((t - sec) * 1e9)))
            msg.points.append(point)
        self.setpoints.publish(msg)

    def call(self, client, request, timeout=10.0):
        assert client.wait_for_service(timeout_sec=timeout), client.srv_name
        future = client.call_async(request)
        assert wait_for(future.done, timeout), f'no response from {client.srv_name}'
        return future.result()

    def trigger(self, client):
        return self.call(client, Trigger.Request())

    def set_parameter(self, name, value):
        if isinstance(value, (list, tuple)):
            pv = ParameterValue(type=ParameterType.PARAMETER_DOUBLE_ARRAY,
                                double_array_value=[float(v) for v in value])
        else:
            pv = ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=float(value))
        request = SetParameters.Request(parameters=[ParameterMsg(name=name, value=pv)])
        return self.call(self.set_client, request).results[0]

    def close(self):
        self.client.close()
        return self.node.stop()


@pytest.fixture(scope='module')
def rig():
    rig = Rig()
    try:
        assert wait_for(lambda: rig.state_publisher.get_subscription_count() > 0
                        and rig.setpoints.get_subscription_count() > 0, 30.0), \
            'trajectory_node not discovered\n' + rig.node.output()
        # The axes report where they are until the node starts commanding.
        assert wait_for(lambda: rig.publish_state(START) or rig.command_count() > 0,
                        15.0, interval=0.05), 'no joint_commands\n' + rig.node.output()
        yield rig
    finally:
        code = rig.close()
        assert code == 0, f'exit code {code}\n{rig.node.output()}'


def smooth_move(start, end, duration, samples=51):
    t = np.linspace(0.0, duration, samples)
    s = t / duration
    shape = s ** 3 * (10 - 15 * s + 6 * s * s)
    rate = 30 * s * s * (1 - s) ** 2 / duration
    delta = np.subtract(end, start)
    return t, np.asarray(start) + np.outer(shape, delta), np.outer(rate, delta)


def limit_move(start, end, step=0.02):
    """Rest-to-rest straight move using every limit fully (7-phase jerk-limited profile).

    Computed here by hand with the path limits of the binding joints (both
    joints have the same limits on this machine); knots at the phase
    boundaries and every <= ``step`` s, each phase one cubic: the quintic of
    the knots (positions, velocities, accelerations) is the profile exactly.
    """
    delta = np.subtract(end, start).astype(float)
    length = float(np.linalg.norm(delta))
    u = float(np.abs(delta).max()) / length
    vs, acc, jerk = (LIMITS[k] / u for k in ('velocity', 'acceleration', 'jerk'))
    tj, ta = acc / jerk, vs / acc - acc / jerk
    tv = length / vs - (ta + 2 * tj)
    assert ta >= 0.0 and tv >= 0.0
    t, x, v, a = 0.0, 0.0, 0.0, 0.0
    times, states = [0.0], [(0.0, 0.0, 0.0)]
    for j, duration in ((jerk, tj), (0.0, ta), (-jerk, tj), (0.0, tv), (-jerk, tj),
                        (0.0, ta), (jerk, tj)):
        pieces = max(1, int(math.ceil(duration / step - 1e-9))) if duration > 0 else 0
        for _ in range(pieces):
            h = duration / pieces
            x, v, a = x + v * h + a * h * h / 2 + j * h ** 3 / 6, v + a * h + j * h * h / 2, \
                a + j * h
            t += h
            times.append(t)
            states.append((x, v, a))
    states = np.array(states)
    states[-1] = (length, 0.0, 0.0)
    d = delta / length
    return (np.array(times), np.asarray(start) + np.outer(states[:, 0], d),
            np.outer(states[:, 1], d), np.outer(states[:, 2], d))


def quintic_hermite(times, positions, velocities, accelerations, t):
    """The test's own quintic Hermite of the knots at times ``t`` (s): positions (m).

    Basis functions of the textbook quintic Hermite in the segment's fraction.
    """
    times = np.asarray(times)
    i = np.clip(np.searchsorted(times, t, side='right') - 1, 0, len(times) - 2)
    h = (times[i + 1] - times[i])[:, None]
    f = ((t - times[i])[:, None]) / h
    p0, p1 = positions[i], positions[i + 1]
    v0, v1 = velocities[i] * h, velocities[i + 1] * h
    a0, a1 = accelerations[i] * h * h, accelerations[i + 1] * h * h
    f2, f3, f4, f5 = f ** 2, f ** 3, f ** 4, f ** 5
    return ((1 - 10 * f3 + 15 * f4 - 6 * f5) * p0 + (f - 6 * f3 + 8 * f4 - 3 * f5) * v0
            + (f2 / 2 - 1.5 * f3 + 1.5 * f4 - f5 / 2) * a0
            + (10 * f3 - 15 * f4 + 6 * f5) * p1 + (-4 * f3 + 7 * f4 - 3 * f5) * v1
            + (f3 / 2 - f4 + f5 / 2) * a1)


def curved_move(start, delta, duration, samples=61):
    """A curved rest-to-rest setpoint with exact knots: rho1 = S(x), rho2 = S(x)^2 (x = t/T)."""
    t = np.linspace(0.0, duration, samples)
    x = t / duration
    shape = x ** 3 * (10 - 15 * x + 6 * x * x)
    rate = 30 * x * x * (1 - x) ** 2 / duration
    curve = 60 * x * (1 - x) * (1 - 2 * x) / duration ** 2
    p = np.stack([shape, shape ** 2], axis=1) * delta + np.asarray(start)
    v = np.stack([rate, 2 * shape * rate], axis=1) * delta
    a = np.stack([curve, 2 * rate ** 2 + 2 * shape * curve], axis=1) * delta
    return t, p, v, a


def jump(start, end, duration=0.01):
    """Two knots far apart, at rest: needs every limit (an infeasible setpoint)."""
    return [0.0, duration], [start, end], [(0.0, 0.0), (0.0, 0.0)]


def assert_stream_within_limits(messages, what, tolerance=LIMIT_TOLERANCE):
    stamps = np.array([m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec
                       for m in messages], dtype=np.int64)
    steps = np.diff(stamps)
    assert (steps > 0).all(), f'{what}: stamps must increase'
    # Stamps are whole control periods apart (integer arithmetic in the node).
    assert (steps % PERIOD_NS == 0).all(), f'{what}: stamp steps {np.unique(steps)[:5]}'
    assert all(list(m.name) == NAMES for m in messages)
    t = ((stamps - stamps[0]) * 1e-9)[:, None]
    q = np.array([m.position for m in messages])
    velocity = np.array([m.velocity for m in messages])
    d1 = np.diff(q, axis=0) / np.diff(t, axis=0)
    d2 = 2.0 * np.diff(d1, axis=0) / (t[2:] - t[:-2])
    d3 = 3.0 * np.diff(d2, axis=0) / (t[3:] - t[:-3])
    for name, values in (('velocity', d1), ('acceleration', d2), ('jerk', d3),
                         ('velocity', velocity)):
        worst = float(np.abs(values).max())
        assert worst <= LIMITS[name] * (1.0 + tolerance), f'{what}: {name} {worst!r}'
    return [float(np.abs(x).max()) / LIMITS[n]
            for x, n in ((d1, 'velocity'), (d2, 'acceleration'), (d3, 'jerk'))]


def test_status_and_diagnostics_describe_the_node(rig):
    assert rig.wait_state('idle')
    level, message, values = rig.status()
    assert level == 0 and message == 'idle'
    for key in ('progress', 'following_error', 'tracking_lag', 'last_fault',
                'tracking_deviation', 'contour_error', 'feedback_age'):
        assert key in values
    assert values['architecture'] == 'orthoglide' and values['feedback_ok'] == 'true'
    assert wait_for(lambda: any(s.name == 'trajectory_node' for a in rig.diagnostics
                                for s in a.status), 5.0)
    # Holding still where the axes are.
    assert tuple(rig.last_command().position) == pytest.approx(START, abs=1e-12)


def test_motion_at_the_limits_start_to_end(rig):
    # A jump (two knots 10 ms apart) is refused, nothing moves; the same
    # move timed to use every limit fully (quintic knots) is played.
    count = len(rig.statuses)
    rig.send(*jump(START, (0.9, 0.3)))
    assert rig.wait_event('BEYOND_LIMITS', count)
    assert rig.state() == 'idle'
    assert tuple(rig.last_command().position) == pytest.approx(START, abs=1e-12)
    first = rig.command_count()
    times, positions, velocities, accelerations = limit_move(START, (0.9, 0.3))
    rig.send(times, positions, velocities, accelerations=accelerations)
    assert rig.wait_state('moving', 5.0)
    assert rig.wait_state('idle', 10.0)
    commands = rig.commands_since(first)
    use = assert_stream_within_limits(commands, 'jump')
    assert min(use) > 0.99  # every limit reached
    assert tuple(rig.settled_command().position) == pytest.approx((0.9, 0.3), abs=1e-9)
    assert float(rig.status()[2]['progress']) == 1.0


def test_stop_then_reset_over_services(rig):
    here = tuple(rig.last_command().position)
    rig.send(*smooth_move(here, (0.3, 0.9), 3.0))
    assert rig.wait_state('moving', 5.0)
    assert wait_for(lambda: abs(rig.last_command().velocity[0]) > 0.1, 5.0)  # up to speed
    first = rig.command_count()
    response = rig.trigger(rig.stop_client)
    assert response.success, response.message
    assert rig.wait_state('holding', 5.0)
    assert_stream_within_limits(rig.commands_since(first - 3), 'stop')
    held = tuple(rig.last_command().position)
    assert held != pytest.approx((0.3, 0.9), abs=1e-3)   # it did stop on the way
    # Holding: setpoints refused until reset, with the reason in the status.
    count = len(rig.statuses)
    rig.send(*smooth_move(held, (0.3, 0.9), 3.0))
    assert rig.wait_event('STOPPED', count)
    assert rig.state() == 'holding'
    response = rig.trigger(rig.reset_client)
    assert response.success and response.message == 'idle', response.message
    assert rig.wait_state('idle')
    rig.send(*smooth_move(held, (0.3, 0.9), 3.0))
    assert rig.wait_state('moving', 5.0) and rig.wait_state('idle', 10.0)
    assert tuple(rig.settled_command().position) == pytest.approx((0.3, 0.9), abs=1e-9)


def test_bad_setpoints_are_refused_and_the_node_keeps_running(rig):
    here = tuple(rig.last_command().position)
    cases = [
        (dict(names=['rho1', 'rho3']), 'JOINT_NAMES'),
        (dict(positions=[here, (here[0], rig.drho + 0.01)]), 'OUTSIDE_JOINT_RANGE'),
        (dict(positions=[here, (math.nan, here[1])]), 'NON_FINITE'),
        (dict(times=[0.0, 0.0]), 'TIME_NOT_INCREASING'),
        (dict(velocities=[(0.0,), (0.0, 0.0)]), 'WRONG_LENGTH'),
    ]
    for change, code in cases:
        request = dict(times=[0.0, 1.0], positions=[here, (0.6, 0.6)],
                       velocities=[(0.0, 0.0), (0.0, 0.0)], names=NAMES)
        request.update(change)
        count = len(rig.statuses)
        rig.send(request['times'], request['positions'], request['velocities'],
                 request['names'])
        assert rig.wait_event(code, count), code
        assert rig.node.alive()
    assert rig.status()[2]['state'] == 'idle'
    assert tuple(rig.last_command().position) == pytest.approx(here, abs=1e-12)  # no motion
    rig.send(*smooth_move(here, (0.6, 0.6), 2.0))
    assert rig.wait_state('moving', 5.0) and rig.wait_state('idle', 10.0)


def test_parameters_are_checked_at_run_time(rig):
    result = rig.set_parameter('max_following_error', -1.0)
    assert not result.successful and 'max_following_error' in result.reason
    result = rig.set_parameter('max_joint_jerk', [20.0, 0.0])
    assert not result.successful and 'max_joint_jerk' in result.reason
    assert rig.set_parameter('feed_override', 0.8).successful
    assert rig.set_parameter('feed_override', 1.0).successful
    result = rig.set_parameter('feed_override', 1.6)
    assert not result.successful and 'feed_override' in result.reason and '1.5' in result.reason


def test_watchdog_fault_when_feedback_stops_then_reset(rig):
    here = tuple(rig.last_command().position)
    rig.send(*smooth_move(here, (0.9, 0.9), 3.0))
    assert rig.wait_state('moving', 5.0)
    assert wait_for(lambda: abs(rig.last_command().velocity[0]) > 0.05, 5.0)
    first = rig.command_count()
    with rig.lock:
        rig.echo = False
    silent = time.monotonic()
    assert rig.wait_state('fault', 10.0)
    assert time.monotonic() - silent >= FEEDBACK_TIMEOUT
    level, message, values = rig.status()
    assert level == 2 and values['fault_code'] == 'FEEDBACK_TIMEOUT', message
    assert values['last_fault'].startswith('FEEDBACK_TIMEOUT')
    # Logged once as it happens, where an operator (and pkm-bringup) looks.
    assert wait_for(lambda: re.search(r'\[ERROR\].*fault: FEEDBACK_TIMEOUT',
                                      rig.node.output()), 5.0), rig.node.output()
    # Jerk-limited stop, then the command holds (the node keeps publishing).
    assert wait_for(lambda: rig.last_command().velocity[0] == 0.0
                    and rig.last_command().velocity[1] == 0.0, 5.0)
    assert_stream_within_limits(rig.commands_since(first), 'watchdog')
    response = rig.trigger(rig.reset_client)
    assert not response.success and 'FEEDBACK_TIMEOUT' in response.message
    # Feedback back: reset leaves the fault and motion resumes.
    with rig.lock:
        rig.echo = True
    assert wait_for(lambda: rig.status()[2]['feedback_ok'] == 'true', 5.0)
    response = rig.trigger(rig.reset_client)
    assert response.success, response.message
    assert rig.wait_state('idle')
    held = tuple(rig.last_command().position)
    rig.send(*smooth_move(held, (0.9, 0.9), 3.0))
    assert rig.wait_state('moving', 5.0) and rig.wait_state('idle', 10.0)
    assert tuple(rig.settled_command().position) == pytest.approx((0.9, 0.9), abs=1e-9)


def test_hold_resume_and_feed_override_stay_on_the_path(rig):
    here = tuple(rig.last_command().position)
    times, positions, velocities, accelerations = curved_move(here, (-0.3, -0.3), 4.0)
    first = rig.command_count()
    rig.send(times, positions, velocities, accelerations=accelerations)
    assert rig.wait_state('moving', 5.0)
    assert wait_for(lambda: abs(rig.last_command().velocity[0]) > 0.05, 5.0)
    response = rig.trigger(rig.hold_client)
    assert response.success, response.message
    assert rig.wait_state('paused', 5.0)
    paused = tuple(rig.last_command().position)
    time.sleep(0.3)
    assert tuple(rig.last_command().position) == paused       # stopped ...
    assert paused != pytest.approx(tuple(positions[-1]), abs=1e-3)  # ... on the way
    response = rig.trigger(rig.resume_client)
    assert response.success, response.message
    assert rig.wait_state('moving', 5.0)
    time.sleep(0.3)
    assert rig.set_parameter('feed_override', 0.5).successful
    time.sleep(0.6)
    assert rig.set_parameter('feed_override', 1.0).successful
    assert rig.wait_state('idle', 20.0)
    assert tuple(rig.settled_command().position) == pytest.approx(tuple(positions[-1]),
                                                                abs=1e-9)
    commands = rig.commands_since(first)
    assert_stream_within_limits(commands, 'hold, resume, override', tolerance=0.01)
    # Every command is the setpoint at some time: the test's own quintic
    # Hermite of the knots sent, on a dense grid.
    grid = np.linspace(0.0, times[-1], 40001)
    path = quintic_hermite(times, positions, velocities, accelerations, grid)
    q = np.array([c.position for c in commands])
    off = max(float(np.linalg.norm(path - point, axis=1).min()) for point in q)
    resolution = 0.5 * float(np.linalg.norm(velocities, axis=1).max()) * (grid[1] - grid[0])
    assert off <= resolution + 1e-9, (off, resolution)


def test_windows_paced_by_path_time_and_a_late_one_stops_on_the_path(rig):
    here = np.array(rig.last_command().position)
    delta = np.where(here < 0.5, 0.25, -0.25)
    times, positions, velocities, accelerations = curved_move(here, delta, 4.0, samples=81)
    # Windows share their boundary knot; every interior knot moves.
    bounds = [0, 20] + list(range(30, 80, 10)) + [80]
    windows = [(times[i:j + 1], positions[i:j + 1], velocities[i:j + 1],
                accelerations[i:j + 1]) for i, j in zip(bounds, bounds[1:])]
    first = rig.command_count()
    rig.send(*windows[0][:3], accelerations=windows[0][3])
    # (It failed once in CI without a word: say what the node reported.)
    assert rig.wait_status(lambda level, message, values: values.get('path_time_end') == '1.0',
                           5.0), (rig.status(), rig.node.output()[-3000:])
    sent, late_seen, lead = 1, False, 1.0
    deadline = time.monotonic() + 30.0
    while time.monotonic() < deadline and rig.state() != 'idle':
        values = rig.status()[2]
        if sent == 3 and not late_seen:
            # Hold the next window back: the node stops on the path, then waits.
            if values['pause_code'] == 'WINDOW_LATE' and values['state'] == 'paused':
                late_seen = True
                paused = tuple(rig.settled_command().position)
                assert float(values['path_time']) < float(values['path_time_end'])
                time.sleep(0.3)
                assert tuple(rig.last_command().position) == paused
            time.sleep(0.005)
            continue
        if sent < len(windows) and values['path_time_end'] and (
                float(values['path_time_end']) - float(values['path_time']) < lead
                or values['pause_code'] == 'WINDOW_LATE'):
            rig.send(*windows[sent][:3], accelerations=windows[sent][3])
            end = repr(float(windows[sent][0][-1]))
            assert rig.wait_status(lambda level, message, v: v['path_time_end'] == end, 5.0)
            sent += 1
        time.sleep(0.005)
    assert late_seen and sent == len(windows), (late_seen, sent, rig.status(),
                                                 rig.node.output()[-3000:])
    assert rig.wait_state('idle', 10.0)
    values = rig.status()[2]
    assert values['path_time'] == values['path_time_end'] == '' and values['pause_code'] == ''
    assert tuple(rig.settled_command().position) == pytest.approx(tuple(positions[-1]),
                                                                abs=1e-9)
    commands = rig.commands_since(first)
    assert_stream_within_limits(commands, 'windows, a late one', tolerance=0.01)
    grid = np.linspace(0.0, times[-1], 40001)
    path = quintic_hermite(times, positions, velocities, accelerations, grid)
    q = np.array([c.position for c in commands])
    off = max(float(np.linalg.norm(path - point, axis=1).min()) for point in q)
    resolution = 0.5 * float(np.linalg.norm(velocities, axis=1).max()) * (grid[1] - grid[0])
    assert off <= resolution + 1e-9, (off, resolution)


def test_an_empty_setpoint_ends_the_motion_on_its_path_then_idle(rig):
    """The end message (ik_node's, of a jog): a stop along the path, idle, no ~/reset."""
    if rig.state() != 'idle':  # what a test before left (this one starts at rest)
        rig.trigger(rig.reset_client)
        assert rig.wait_state('idle'), rig.status()
    here = np.array(rig.settled_command().position)
    delta = np.where(here < 0.5, 0.2, -0.2)
    times, positions, velocities, accelerations = curved_move(here, delta, 3.0)
    refused = rig.status()[2]['setpoints_refused']
    first = rig.command_count()
    rig.send(times, positions, velocities, accelerations=accelerations)
    assert rig.wait_status(lambda level, message, values: values['state'] == 'moving'
                           and values['path_time'] and float(values['path_time']) > 1.0, 5.0), \
        f'{rig.status()}\n{rig.node.output()[-3000:]}'
    # No joint names either: the end is taken before any check of the message.
    rig.setpoints.publish(JointTrajectory())
    assert rig.wait_state('idle', 5.0), rig.status()
    ended = tuple(rig.settled_command().position)
    values = rig.status()[2]
    assert values['setpoints_refused'] == refused and values['pause_code'] == '', values
    # Stopped well before the end, on the planned path, within the limits.
    assert np.linalg.norm(np.subtract(ended, positions[-1])) > 0.01, ended
    commands = rig.commands_since(first)
    assert_stream_within_limits(commands, 'a motion ended by an empty setpoint')
    grid = np.linspace(0.0, times[-1], 30001)
    path = quintic_hermite(times, positions, velocities, accelerations, grid)
    off = max(float(np.linalg.norm(path - c.position, axis=1).min()) for c in commands)
    resolution = 0.5 * float(np.linalg.norm(velocities, axis=1).max()) * (grid[1] - grid[0])
    assert off <= resolution + 1e-9, (off, resolution)
    # Idle, the end message changes nothing; the next motion needs no ~/reset.
    rig.setpoints.publish(JointTrajectory(joint_names=NAMES))
    time.sleep(0.1)
    assert rig.state() == 'idle' and tuple(rig.last_command().position) == ended
    back = curved_move(ended, np.asarray(here) - ended, 1.0, samples=21)
    rig.send(*back[:3], accelerations=back[3])
    assert rig.wait_state('moving', 5.0) and rig.wait_state('idle', 10.0), rig.status()
    assert rig.status()[2]['setpoints_refused'] == refused


def test_setpoints_from_a_node_other_than_its_pair_are_refused_and_nothing_moves(rig):
    # Pairing (ros/pairing.py): while a node other than setpoint_source (the
    # rig's client) publishes joint_setpoints, every setpoint is refused
    # UNPAIRED_SOURCE naming it, and the commands (the axes' joint_states,
    # echoed) do not move; once it is gone the pair's setpoints play again.
    if rig.state() != 'idle':  # what a test before left (this one starts at rest)
        rig.trigger(rig.reset_client)
        assert rig.wait_state('idle'), rig.status()
    here = tuple(rig.settled_command().position)
    there = (0.5 * (here[0] + 0.6), 0.5 * (here[1] + 0.6))
    stranger = RosClient('setpoint_stranger')
    try:
        publisher = stranger.node.create_publisher(JointTrajectory, 'joint_setpoints', 10)
        assert wait_for(lambda: publisher.get_subscription_count() > 0, 10.0)
        first = rig.command_count()
        count = len(rig.statuses)
        t, p, v = smooth_move(here, there, 2.0)
        msg = JointTrajectory(joint_names=NAMES)
        for tk, pk, vk in zip(t, p, v):
            msg.points.append(JointTrajectoryPoint(
                positions=[float(x) for x in pk], velocities=[float(x) for x in vk],
                time_from_start=Duration(sec=int(tk), nanosec=int(round(tk % 1.0 * 1e9)))))
        # Discovery brings the endpoint before its node's name: until the
        # name arrives the refusal names an unknown node; then the stranger.
        deadline = time.monotonic() + 10.0
        while True:
            publisher.publish(msg)
            assert rig.wait_event('UNPAIRED_SOURCE', count), rig.status()
            count = len(rig.statuses)
            refusal = rig.status()[2]['last_refusal']
            assert refusal.startswith('UNPAIRED_SOURCE'), refusal
            if '/setpoint_stranger' in refusal or time.monotonic() > deadline:
                break
            time.sleep(0.2)
        assert '/setpoint_stranger' in refusal, refusal
        # The pair's own setpoint too: the two cannot be told apart.
        count = len(rig.statuses)
        rig.send(t, p, v)
        assert rig.wait_event('UNPAIRED_SOURCE', count), rig.status()
        time.sleep(0.3)
        assert rig.state() == 'idle'
        moved = [c.position for c in rig.commands_since(first)]
        assert len(moved) > 10 and np.abs(np.subtract(moved, here)).max() <= 1e-12
    finally:
        stranger.close()
    # Gone from the graph (discovery takes a moment): the pair's setpoint plays.
    accepted = int(rig.status()[2]['setpoints_accepted'])

    def played():
        if int(rig.status()[2]['setpoints_accepted']) > accepted:
            return True
        rig.send(t, p, v)
        return False
    assert wait_for(played, 10.0, interval=0.5), rig.status()
    assert rig.wait_state('idle', 10.0), rig.status()
    assert tuple(rig.settled_command().position) == pytest.approx(there, abs=1e-9)


def test_a_publisher_the_graph_does_not_name_yet_is_pending_not_refused():
    # No ROS: the graph as rmw reports it while discovery is under way.
    from types import SimpleNamespace

    from pkm_control.ros.pairing import SetpointSource

    class Graph:
        publishers = []

        def resolve_topic_name(self, topic):
            return '/' + topic

        def get_namespace(self):
            return '/'

        def get_publishers_info_by_topic(self, topic):
            return [SimpleNamespace(node_name=n, node_namespace='/') for n in self.publishers]

    graph = Graph()
    source = SetpointSource(graph, 'joint_setpoints', 'ik_node')
    for publishers, reason, pending in (([], True, True),
                                        (['_NODE_NAME_UNKNOWN_'], True, True),
                                        (['ik_node'], False, False),
                                        (['ik_node', '_NODE_NAME_UNKNOWN_'], True, True),
                                        (['ik_node', 'stranger'], True, False),
                                        (['stranger', '_NODE_NAME_UNKNOWN_'], True, False)):
        graph.publishers = publishers
        pairing = source.check()
        assert (pairing.reason is not None, pairing.pending) == (reason, pending), publishers
    assert '/stranger' in source.check().reason
