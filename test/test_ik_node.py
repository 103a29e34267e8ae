"""The IK node over real topics: a separate process, a test client, DDS between.

The node runs the orthoglide preset with its YAML file; the client plays the
drives (fake joint_states at the work area's centre) and the trajectory
node's status, and checks what comes back against the kinematics core.
"""

import math
import re
import time

import numpy as np
import pytest

from pkm_control import kinematics as kin
from pkm_control.machine import preset_machine
from pkm_control.planning import GUARD_PARAMETERS, Guard, GuardConfig
from pkm_control.tools.testing import NodeProcess, RosClient, wait_for

rclpy = pytest.importorskip('rclpy')
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue  # noqa: E402
from geometry_msgs.msg import PointStamped, PoseStamped  # noqa: E402
from nav_msgs.msg import Path  # noqa: E402
from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue  # noqa: E402
from rcl_interfaces.srv import GetParameters, SetParameters  # noqa: E402
from rclpy.parameter import parameter_value_to_python  # noqa: E402
from rclpy.serialization import deserialize_message  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_msgs.msg import Float64MultiArray, String  # noqa: E402
from trajectory_msgs.msg import JointTrajectory  # noqa: E402

from pkm_control.ros.common import STATUS_QOS, machine_params  # noqa: E402
from pkm_control.ros.ik_messages import path_request, path_request_from_cdr  # noqa: E402

TIMEOUT = 15.0  # s, generous: the machine is shared
ONE_WINDOW = 3600.0  # s: window_duration longer than any motion here
MACHINE = preset_machine('orthoglide')
AREA = MACHINE.work_area
CENTRE_W = np.array([AREA.width / 2, AREA.height / 2])
JOINTS, _ = kin.inverse_kinematics(MACHINE.geometry, AREA.to_base(CENTRE_W))
# The presets have the Z slide (config/common.yaml): the fake feedback holds it here.
Z0 = -0.01
JOINTS3 = np.append(JOINTS, Z0)


def ik_of(point_w, z=Z0):
    """The three joints at ``point_w`` (x, y) in {w} and tool z ``z`` (the Z slide)."""
    joints, status = kin.inverse_kinematics(MACHINE.geometry, AREA.to_base(point_w))
    assert status == kin.PointStatus.OK
    return np.append(joints, z)


class Rig:
    """The node process and a client with the node's peers faked."""

    def __init__(self):
        self.client = RosClient('ik_node_test_client')
        node = self.client.node
        self.verdicts = self.client.recorder(DiagnosticStatus, 'guard_status', STATUS_QOS)
        self.setpoints = self.client.recorder(JointTrajectory, 'joint_setpoints', 100)
        self.diagnostics = self.client.recorder(DiagnosticArray, '/diagnostics', 10)
        self.tool_states = self.client.recorder(PointStamped, 'tool_state', 10)
        self.metrics = self.client.recorder(Float64MultiArray, 'tool_state/metrics', 10)
        self.target_pub = node.create_publisher(PointStamped, 'tool_target', 10)
        self.path_pub = node.create_publisher(Path, 'tool_path', 10)
        self.joint_pub = node.create_publisher(JointState, 'joint_states', 10)
        self.status_pub = node.create_publisher(DiagnosticStatus, 'trajectory_status',
                                                STATUS_QOS)
        self.set_client = node.create_client(SetParameters, 'ik_node/set_parameters')
        self.get_client = node.create_client(GetParameters, 'ik_node/get_parameters')
        self.feeding = False
        self.joints = JOINTS
        node.create_timer(0.05, self._feed)
        # One window per motion unless a test asks for more (the windows
        # have tests of their own below).
        self.process = NodeProcess('ik_node', ros_args=[
            *machine_params('orthoglide'), '-p', f'window_duration:={ONE_WINDOW}'],
            name='ik_node')

    def _feed(self):
        if self.feeding:
            joints = self.joints
            msg = JointState(name=['rho2', 'z', 'rho1'], position=[joints[1], Z0, joints[0]])
            msg.header.stamp = self.client.node.get_clock().now().to_msg()
            self.joint_pub.publish(msg)

    def ready(self):
        ok = wait_for(lambda: self.target_pub.get_subscription_count() > 0
                      and self.path_pub.get_subscription_count() > 0
                      and self.set_client.service_is_ready()
                      and self.get_client.service_is_ready(),
                      TIMEOUT)
        assert ok and self.process.alive(), self.process.output()

    def verdict(self, sequence):
        """The guard_status with this sequence number, as a dict."""
        def find():
            for msg in list(self.verdicts):
                values = {kv.key: kv.value for kv in msg.values}
                if values.get('sequence') == str(sequence):
                    return values, msg
            return None
        assert wait_for(lambda: find() is not None, TIMEOUT), self.process.output()
        return find()

    def send_target(self, x, y, frame='', z=Z0):
        msg = PointStamped()
        msg.header.frame_id = frame
        msg.point.x, msg.point.y, msg.point.z = float(x), float(y), float(z)
        self.target_pub.publish(msg)

    def send_path(self, points, frame=''):
        """A Path of (x, y) poses at z = Z0, or of (x, y, z) poses."""
        msg = Path()
        msg.header.frame_id = frame
        for point in points:
            x, y, z = (*point, Z0) if len(point) == 2 else point
            pose = PoseStamped()
            position = pose.pose.position
            position.x, position.y, position.z = float(x), float(y), float(z)
            msg.poses.append(pose)
        self.path_pub.publish(msg)

    def trajectory_status(self, state, path_time=None, path_time_end=None, **extra):
        values = [KeyValue(key='state', value=state)]
        if path_time is not None:
            values += [KeyValue(key='path_time', value=repr(path_time)),
                       KeyValue(key='path_time_end', value=repr(path_time_end))]
        values += [KeyValue(key=key, value=str(value)) for key, value in extra.items()]
        self.status_pub.publish(DiagnosticStatus(name='trajectory_node', values=values))

    def call(self, client, request):
        future = client.call_async(request)
        assert wait_for(future.done, TIMEOUT)
        return future.result()

    def set_parameter(self, name, value):
        if isinstance(value, bool):
            raise TypeError(name)
        if isinstance(value, float):
            pv = ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=value)
        else:
            pv = ParameterValue(type=ParameterType.PARAMETER_INTEGER, integer_value=value)
        request = SetParameters.Request(parameters=[Parameter(name=name, value=pv)])
        return self.call(self.set_client, request).results[0]

    def get_parameter(self, name):
        answer = self.call(self.get_client, GetParameters.Request(names=[name]))
        return answer.values[0].double_value

    def get_parameters(self, names):
        answer = self.call(self.get_client, GetParameters.Request(names=list(names)))
        return {name: parameter_value_to_python(value)
                for name, value in zip(names, answer.values)}


    def diagnostics_values_after(self, predicate, timeout=TIMEOUT, seen=None):
        """Wait for an ik_node /diagnostics satisfying ``predicate``; True if one came.

        Among those after the first ``seen`` (default: those received now).
        """
        seen = len(self.diagnostics) if seen is None else seen

        def newer():
            for array in list(self.diagnostics)[seen:]:
                for status in array.status:
                    values = {kv.key: kv.value for kv in status.values}
                    if status.name == 'ik_node' and predicate(values):
                        return True
            return False
        return wait_for(newer, timeout)

    def close(self):
        code = self.process.stop()
        self.client.close()
        return code


@pytest.fixture(scope='module')
def rig():
    rig = Rig()
    try:
        rig.ready()
        yield rig
    finally:
        # SIGINT: a clean exit, also while tool_state is being published.
        assert rig.close() == 0, rig.process.output()
        assert 'Traceback' not in rig.process.output(), rig.process.output()


def make_idle(rig):
    """Report a stop until the node takes a parameter again (it is idle then).

    Every request in these tests waits for its own verdict, so nothing can
    start a motion after this returns.
    """
    feed = rig.get_parameter('feed_rate')

    def idle():
        rig.trajectory_status('holding')
        return rig.set_parameter('feed_rate', feed).successful
    assert wait_for(idle, TIMEOUT, interval=0.2), rig.process.output()


def test_no_feedback_is_rejected_and_publishes_nothing(rig):
    rig.send_target(*CENTRE_W + 0.1)
    values, msg = rig.verdict(1)
    assert values['verdict'] == 'rejected' and values['code'] == 'NO_FEEDBACK'
    assert values['request'] == 'tool_target'
    assert 'joint_states' in msg.message
    assert msg.level == DiagnosticStatus.ERROR
    assert rig.setpoints == []


def test_tool_state_is_the_direct_kinematics_of_joint_states(rig):
    rig.feeding = True
    assert wait_for(lambda: rig.tool_states and rig.metrics, TIMEOUT), rig.process.output()
    msg = rig.tool_states[-1]
    assert msg.header.frame_id == 'workpiece'
    # The fake joints are IK of the centre, so DK must give the centre back.
    assert msg.point.x == pytest.approx(CENTRE_W[0], abs=1e-9)
    assert msg.point.y == pytest.approx(CENTRE_W[1], abs=1e-9)
    assert msg.point.z == Z0  # the Z slide is the tool z
    ev = kin.evaluate(MACHINE.geometry, AREA.to_base(CENTRE_W)[None, :])
    data = rig.metrics[-1].data
    assert data[0] == pytest.approx(ev.lambda1[0]) and data[1] == pytest.approx(ev.lambda2[0])
    assert data[2] == pytest.approx(ev.parallel_distance[0])
    assert data[3] == pytest.approx(ev.serial_distance[0])


def test_target_lands_where_ik_says_and_busy_until_stopped(rig):
    target = CENTRE_W + np.array([0.2, -0.1])
    rig.send_target(*target)
    values, msg = rig.verdict(2)
    assert values['verdict'] == 'accepted', msg.message
    assert wait_for(lambda: len(rig.setpoints) == 1, TIMEOUT)
    # Its log line (ros.common.log_line) as rclpy's logger would print it.
    assert wait_for(lambda: '[ik_node]: tool_target #2 accepted (planned in' in
                    rig.process.output(), TIMEOUT), rig.process.output()
    traj = rig.setpoints[0]
    assert list(traj.joint_names) == ['rho1', 'rho2', 'z']
    assert traj.header.stamp.sec == 0 and traj.header.stamp.nanosec == 0
    first, last = traj.points[0], traj.points[-1]
    assert np.allclose(first.positions, JOINTS3, atol=1e-9)
    assert np.allclose(last.positions, ik_of(target), atol=1e-9)
    assert np.allclose(last.velocities, 0.0, atol=1e-12)
    duration = last.time_from_start.sec + 1e-9 * last.time_from_start.nanosec
    assert duration == pytest.approx(float(values['duration']), abs=1e-6)
    assert all(len(p.positions) == 3 and len(p.velocities) == 3 for p in traj.points)
    # A second target while the first runs: BUSY, nothing published.
    rig.send_target(*CENTRE_W)
    values, msg = rig.verdict(3)
    assert values['code'] == 'BUSY' and 'motion is running' in msg.message
    refused = rig.set_parameter('feed_rate', 0.02)
    assert not refused.successful and 'motion is running' in refused.reason
    # The trajectory node reports a stop (holding): the motion is over.
    make_idle(rig)
    base_point = AREA.to_base(CENTRE_W + np.array([-0.15, 0.1]))
    rig.send_target(*base_point, frame='pkm_base', z=Z0 + 0.005)  # {b} and {w} share z
    values, msg = rig.verdict(4)
    assert values['verdict'] == 'accepted', msg.message
    assert wait_for(lambda: len(rig.setpoints) == 2, TIMEOUT)
    joints, _ = kin.inverse_kinematics(MACHINE.geometry, base_point)
    assert np.allclose(rig.setpoints[1].points[-1].positions, [*joints, Z0 + 0.005],
                       atol=1e-9)


def _sequence(rig):
    return max(int({kv.key: kv.value for kv in m.values}.get('sequence', 0))
               for m in list(rig.verdicts))


def test_a_motion_the_follower_refuses_ends_and_the_next_request_is_taken(rig):
    # Found by bench/load_campaign.py: the trajectory node refused a program's
    # first message (WINDOW_TOO_SHORT) and stayed idle; ik_node kept its
    # windows pending and answered BUSY to everything for good.
    rig.feeding = True
    make_idle(rig)
    rig.trajectory_status('idle', setpoints_refused=4)
    assert wait_for(lambda: rig.set_parameter('feed_rate', 0.02).successful, TIMEOUT)
    sequence = _sequence(rig) if list(rig.verdicts) else 0
    count = len(rig.setpoints)
    rig.send_target(*CENTRE_W + np.array([0.2, -0.1]))  # 0.22 m at 0.02 m/s: some 11 s
    values, msg = rig.verdict(sequence + 1)
    assert values['verdict'] == 'accepted', msg.message
    assert wait_for(lambda: len(rig.setpoints) > count, TIMEOUT)
    # The follower says it refused it and stays idle.
    rig.trajectory_status('idle', setpoints_refused=5,
                          last_refusal='WINDOW_TOO_SHORT: ends moving too soon')
    assert wait_for(lambda: rig.set_parameter('feed_rate', 0.05).successful, 5.0), \
        rig.process.output()
    assert 'joint_setpoints refused: WINDOW_TOO_SHORT' in rig.process.output()
    rig.send_target(*CENTRE_W + [0.0, 0.01])
    values, msg = rig.verdict(sequence + 2)
    assert values['verdict'] == 'accepted', msg.message
    make_idle(rig)


def test_guard_status_echoes_the_requests_stamp(rig):
    # A sender tells its answer by its own stamp, not by the sequence it saw
    # before sending (the transient-local history may reach it late).
    make_idle(rig)
    sequence = _sequence(rig)
    msg = Path()
    msg.header.stamp.sec, msg.header.stamp.nanosec = 1_700_000_123, 456_789_012
    pose = PoseStamped()
    pose.pose.position.x, pose.pose.position.y = 7.0, 7.0  # outside: rejected, nothing moves
    msg.poses.append(pose)
    rig.path_pub.publish(msg)
    values, _ = rig.verdict(sequence + 1)
    assert float(values['request_stamp']) == 1_700_000_123 + 456_789_012 * 1e-9


def test_rejections_publish_no_setpoint(rig):
    make_idle(rig)
    before = len(rig.setpoints)
    sequence = _sequence(rig)
    outside = [AREA.width + 0.05, CENTRE_W[1]]
    rig.send_target(*outside)
    values, msg = rig.verdict(sequence + 1)
    assert values['code'] == 'OUTSIDE_WORK_AREA', msg.message
    assert float(values['x']) > AREA.width and int(values['index']) > 0
    assert values['segment'] == '0'
    rig.send_target(*CENTRE_W, frame='map')
    values, msg = rig.verdict(sequence + 2)
    assert values['code'] == 'UNKNOWN_FRAME' and "'map'" in msg.message
    rig.send_path([])
    values, _ = rig.verdict(sequence + 3)
    assert values['code'] == 'EMPTY_PATH' and values['request'] == 'tool_path'
    rig.send_path([CENTRE_W + 0.1, [math.nan, 0.2]])
    values, _ = rig.verdict(sequence + 4)
    assert values['code'] == 'NON_FINITE' and values['segment'] == '1'
    # Then an admitted one: exactly one new trajectory, and it is that one.
    target = CENTRE_W + np.array([0.0, 0.12])
    rig.send_target(*target)
    values, msg = rig.verdict(sequence + 5)
    assert values['verdict'] == 'accepted', msg.message
    assert wait_for(lambda: len(rig.setpoints) > before, TIMEOUT)
    assert len(rig.setpoints) == before + 1
    assert np.allclose(rig.setpoints[-1].points[-1].positions, ik_of(target), atol=1e-9)


def test_path_uses_the_feed_rate_parameter(rig):
    make_idle(rig)
    answer = rig.set_parameter('feed_rate', 0.1)
    assert answer.successful, answer.reason
    assert rig.get_parameter('feed_rate') == 0.1
    sequence = _sequence(rig)
    before = len(rig.setpoints)
    poses = [CENTRE_W + [0.1, 0.0], CENTRE_W + [0.1, 0.1], CENTRE_W + [-0.05, 0.1]]
    rig.send_path(poses)
    values, msg = rig.verdict(sequence + 1)
    assert values['verdict'] == 'accepted', msg.message
    assert float(values['feed_rate_requested']) == 0.1
    assert float(values['path_length']) == pytest.approx(
        math.dist(CENTRE_W, poses[0]) + 0.1 + 0.15)
    assert wait_for(lambda: len(rig.setpoints) == before + 1, TIMEOUT)
    traj = rig.setpoints[-1]
    assert np.allclose(traj.points[-1].positions, ik_of(poses[-1]), atol=1e-9)
    for pose in poses[:-1]:  # an exact stop at every vertex
        corner = ik_of(pose)
        hit = [p for p in traj.points if np.allclose(p.positions, corner, atol=1e-9)]
        assert len(hit) == 1 and np.allclose(hit[0].velocities, 0.0, atol=1e-12)


def test_blend_tolerance_blends_small_corners_zero_stops_exactly(rig):
    poses = [CENTRE_W + [0.1, 0.0], CENTRE_W + [0.2, 0.035]]  # a 19 deg corner
    corner = ik_of(poses[0])
    for tolerance, blended in ((None, True), (0.0, False)):
        make_idle(rig)
        if tolerance is not None:
            answer = rig.set_parameter('blend_tolerance', tolerance)
            assert answer.successful, answer.reason
        sequence = _sequence(rig)
        before = len(rig.setpoints)
        rig.send_path(poses)
        values, msg = rig.verdict(sequence + 1)
        assert values['verdict'] == 'accepted', msg.message
        assert values['blended_corners'] == ('1' if blended else '0'), msg.message
        assert wait_for(lambda: len(rig.setpoints) == before + 1, TIMEOUT)
        traj = rig.setpoints[-1]
        at_corner = [p for p in traj.points if np.allclose(p.positions, corner, atol=1e-9)]
        if blended:  # the YAML value, 20 um: nothing passes through the corner itself
            assert rig.get_parameter('blend_tolerance') == 2e-5 and not at_corner
        else:
            assert len(at_corner) == 1 and np.allclose(at_corner[0].velocities, 0.0,
                                                       atol=1e-12)
    make_idle(rig)
    answer = rig.set_parameter('blend_tolerance', -1e-5)
    assert not answer.successful and 'blend_tolerance' in answer.reason
    assert rig.get_parameter('blend_tolerance') == 0.0
    assert rig.set_parameter('blend_tolerance', 2e-5).successful


def test_refused_parameter_keeps_its_value_and_says_why(rig):
    make_idle(rig)
    old = rig.get_parameter('lambda_min')
    answer = rig.set_parameter('lambda_min', 5.0)
    assert not answer.successful
    assert 'lambda_min' in answer.reason and 'lambda_max' in answer.reason
    assert rig.get_parameter('lambda_min') == old
    answer = rig.set_parameter('sample_spacing', -1.0)
    assert not answer.successful and 'sample_spacing' in answer.reason
    assert rig.get_parameter('sample_spacing') == 0.001
    # A strut too short to reach the work area.
    length = rig.get_parameter('strut_length')
    answer = rig.set_parameter('strut_length', 0.5 * length)
    assert not answer.successful and 'cannot reach its work area' in answer.reason
    assert rig.get_parameter('strut_length') == length
    assert rig.process.alive()


def test_start_a_hair_outside_is_snapped_farther_out_is_rejected_at_sample_0(rig):
    make_idle(rig)
    drho = MACHINE.geometry.joint_range
    # The design's work area touches the joint limit at its corner (w, h):
    # feedback quantised a few nm beyond it must still let the machine leave.
    corner = ik_of([AREA.width, AREA.height])
    assert drho - corner.max() < 1e-6
    rig.joints = np.minimum(corner, drho) + 3e-9
    assert wait_for(lambda: rig.tool_states and abs(rig.tool_states[-1].point.x - AREA.width)
                    < 1e-6, TIMEOUT)
    # Without the snap the start itself is refused ...
    assert rig.set_parameter('start_tolerance', 0.0).successful
    sequence = _sequence(rig)
    rig.send_target(*CENTRE_W)
    values, msg = rig.verdict(sequence + 1)
    assert values['verdict'] == 'rejected' and values['index'] == '0', msg.message
    # ... with it (the default) the machine leaves the corner.
    assert rig.set_parameter('start_tolerance', 1e-5).successful
    rig.send_target(*CENTRE_W)
    values, msg = rig.verdict(sequence + 2)
    assert values['verdict'] == 'accepted', msg.message
    make_idle(rig)
    # 5 mm beyond the joint range: no snap, the guard names the start.
    rig.joints = np.array([drho + 0.005, JOINTS[1]])
    assert wait_for(lambda: rig.tool_states
                    and abs(rig.tool_states[-1].point.x - AREA.width) > 1e-4, TIMEOUT)
    sequence = _sequence(rig)
    rig.send_target(*CENTRE_W)
    values, msg = rig.verdict(sequence + 1)
    assert values['verdict'] == 'rejected' and values['index'] == '0', msg.message
    assert values['code'] in ('OUTSIDE_WORK_AREA', 'OUTSIDE_JOINT_RANGE')
    assert 'start of the motion' in msg.message
    rig.joints = JOINTS


def seconds(duration):
    return duration.sec + 1e-9 * duration.nanosec


def the_guard(rig):
    """A Guard in this process with the node's own parameters."""
    names = [spec.name for spec in GUARD_PARAMETERS]
    values = rig.get_parameters([*names, 'z_range'])
    z_range = values.pop('z_range')
    return Guard(MACHINE, GuardConfig(**values, z_range=z_range))


def test_windows_paced_by_trajectory_status_join_into_the_guards_own_plan(rig):
    make_idle(rig)
    for name, value in (('window_duration', 0.2), ('window_lead', 0.5),
                        ('window_max_knots', 40)):
        answer = rig.set_parameter(name, value)
        assert answer.successful, answer.reason
    # Exact stops at the two 90 degree corners: rest knots inside the motion.
    poses = CENTRE_W + np.array([[0.06, 0.0], [0.06, 0.04], [0.0, 0.04]])
    sequence = _sequence(rig)
    before = len(rig.setpoints)
    rig.send_path(poses)
    values, msg = rig.verdict(sequence + 1)
    assert values['verdict'] == 'accepted', msg.message
    count = int(values['windows'])
    assert count > 3 and float(values['plan_time']) > 0.0
    # The first message starts the motion: the windows through window_lead
    # and one more, as one message, before any trajectory_status.
    assert wait_for(lambda: len(rig.setpoints) >= before + 1, TIMEOUT), rig.process.output()
    assert seconds(rig.setpoints[before].points[0].time_from_start) == 0.0
    assert seconds(rig.setpoints[before].points[-1].time_from_start) >= 0.5
    duration = float(values['duration'])
    # The follower faked: whenever it has everything sent so far, it says
    # 0.1 s of path time are left (less than window_lead).
    while seconds(rig.setpoints[-1].points[-1].time_from_start) < duration - 1e-9:
        received = len(rig.setpoints)
        end = seconds(rig.setpoints[-1].points[-1].time_from_start)
        assert wait_for(lambda: len(rig.setpoints) > received
                        or rig.trajectory_status('moving', end - 0.1, end), TIMEOUT,
                        interval=0.1), rig.process.output()
    windows = list(rig.setpoints)[before:]
    assert 2 < len(windows) < count  # the first message holds several windows
    guard = the_guard(rig)
    plan = guard.plan(guard.tool_state(JOINTS3).point_3d,
                      np.column_stack([poses, np.full(len(poses), Z0)]))
    assert plan.accepted, plan.reason
    expected = plan.trajectory
    points = [windows[0].points[0]] + [p for w in windows for p in w.points[1:]]
    assert len(points) == len(expected.times)
    times = np.array([seconds(p.time_from_start) for p in points])
    assert np.abs(times - expected.times).max() <= 1e-12
    for field, array in (('positions', expected.positions),
                         ('velocities', expected.velocities),
                         ('accelerations', expected.accelerations)):
        assert np.array_equal(np.array([list(getattr(p, field)) for p in points]), array)
    for a, b in zip(windows, windows[1:]):
        last, first = a.points[-1], b.points[0]
        assert seconds(last.time_from_start) == seconds(first.time_from_start)
        assert list(last.positions) == list(first.positions)
        assert any(last.velocities) or any(last.accelerations)  # never cut at rest
        assert len(b.points) <= 40
    assert not any(windows[-1].points[-1].velocities)
    # Everything sent: busy until the follower says the motion ended.
    assert rig.diagnostics_values_after(lambda v: v.get('windows_pending') == '0')
    rig.trajectory_status('idle', times[-1], times[-1])
    make_idle(rig)
    for name, value in (('window_duration', ONE_WINDOW), ('window_lead', 2.0),
                        ('window_max_knots', 5000)):
        assert rig.set_parameter(name, value).successful


def test_a_stop_drops_the_windows_not_sent(rig):
    make_idle(rig)
    assert rig.set_parameter('window_duration', 0.2).successful
    assert rig.set_parameter('window_lead', 0.5).successful
    sequence = _sequence(rig)
    rig.send_path([CENTRE_W + [0.1, 0.0]])
    values, msg = rig.verdict(sequence + 1)
    assert values['verdict'] == 'accepted' and int(values['windows']) > 3, msg.message
    assert rig.diagnostics_values_after(lambda v: int(v.get('windows_pending', 0)) > 0)
    refused = rig.set_parameter('window_duration', 1.0)
    assert not refused.successful and 'windows are still to be sent' in refused.reason
    rig.trajectory_status('holding')
    assert rig.diagnostics_values_after(lambda v: v.get('windows_pending') == '0'
                                        and v.get('busy') == 'false')
    rig.send_target(*CENTRE_W + [0.0, 0.01])
    values, msg = rig.verdict(sequence + 2)
    assert values['verdict'] == 'accepted', msg.message
    make_idle(rig)
    assert rig.set_parameter('window_duration', ONE_WINDOW).successful
    assert rig.set_parameter('window_lead', 2.0).successful


def spiral(count, chord=1e-3, r0=0.05, pitch=2e-3):
    """An Archimedean spiral of ``count`` chords of about ``chord`` m about the centre."""
    theta = np.zeros(count + 1)
    radius = np.full(count + 1, r0)
    for k in range(count):
        step = chord / radius[k]
        theta[k + 1] = theta[k] + step
        radius[k + 1] = radius[k] + pitch * step / (2.0 * math.pi)
    return CENTRE_W + np.c_[radius * np.cos(theta), radius * np.sin(theta)]


def test_a_request_while_a_path_is_planned_is_busy_and_the_node_answers(rig):
    make_idle(rig)
    sequence = _sequence(rig)
    # Counted before the send: publishing 1.4 MB can block until the node
    # has taken it and announced the plan (which may be over within 1 s).
    seen = len(rig.diagnostics)
    rig.send_path(spiral(20000))
    # ik_node announces the plan on /diagnostics when it starts it.
    assert rig.diagnostics_values_after(lambda v: v.get('planning') == 'true',
                                        timeout=60.0, seen=seen), rig.process.output()
    rig.send_target(*CENTRE_W + [0.0, 0.01])
    values, msg = rig.verdict(sequence + 2)
    assert values['code'] == 'BUSY' and 'tool_path #' in msg.message, msg.message
    assert 'being planned' in msg.message, msg.message
    # Parameter services keep answering meanwhile.
    assert rig.get_parameter('feed_rate') > 0.0
    refused = rig.set_parameter('feed_rate', 0.02)
    assert not refused.successful and 'being planned' in refused.reason
    found = []
    assert wait_for(lambda: found.append(_verdict_if_any(rig, sequence + 1)) or found[-1],
                    300.0), rig.process.output()
    path_values = found[-1]
    assert path_values['verdict'] == 'accepted' and path_values['request'] == 'tool_path'
    make_idle(rig)


def _verdict_if_any(rig, sequence):
    for msg in list(rig.verdicts):
        values = {kv.key: kv.value for kv in msg.values}
        if values.get('sequence') == str(sequence):
            return values
    return None


@pytest.mark.parametrize('header', ['', 'workpiece', 'abc'])
@pytest.mark.parametrize('frames', [[], [''], ['pkm_base'], [''] * 5, ['ab'] * 4,
                                    ['a', 'b', 'c'], ['ab', 'a'], ['', 'x', ''],
                                    ['workpiece', 'pkm_base'] * 3])
def test_a_serialised_path_reads_as_the_deserialised_one(header, frames):
    from rclpy.serialization import serialize_message
    msg = Path()
    msg.header.frame_id = header
    for k, frame in enumerate(frames):
        pose = PoseStamped()
        pose.header.frame_id = frame
        pose.pose.position.x = 0.1 * k + 0.123456789
        pose.pose.position.y = [math.nan, -math.inf, 1e-300][k % 3]
        pose.pose.position.z, pose.pose.orientation.w = 7.0, 1.0
        msg.poses.append(pose)
    expected, got = path_request(msg), path_request_from_cdr(serialize_message(msg))
    assert got.kind == expected.kind and got.rejection is None
    # (x, y, z) per pose: z is the tool z (the Z slide).
    assert np.array_equal(np.asarray(got.points, float).reshape(-1, 3),
                          np.asarray(expected.points, float).reshape(-1, 3), equal_nan=True)
    assert (np.asarray(got.points, float).reshape(-1, 3)[:, 2] == 7.0).all()
    assert list(got.frames) == list(expected.frames)


def _lone_ik_node(namespace: str, machine: str = 'orthoglide'):
    """An ik_node in a namespace of its own, and this test's client there: (client, process)."""
    client = RosClient(f'ik_node_{namespace}_client', namespace)
    process = NodeProcess('ik_node', ros_args=[*machine_params(machine),
                                               '-r', f'__ns:=/{namespace}'], name='ik_node')
    return client, process


def _feed_joints(node, names, joints, also=None):
    """From ``node``, joint_states of ``joints`` every 0.05 s (and ``also()`` with each)."""
    joint_pub = node.create_publisher(JointState, 'joint_states', 10)

    def feed():
        msg = JointState(name=list(names), position=[float(j) for j in joints])
        msg.header.stamp = node.get_clock().now().to_msg()
        joint_pub.publish(msg)
        if also is not None:
            also()
    node.create_timer(0.05, feed)


def _answer_to_target(target_pub, verdicts, process, x=0.55, y=0.5):
    """Publish a target at (x, y) in {w} and wait for its guard_status: (values, message)."""
    count = len(verdicts)
    msg = PointStamped()
    msg.point.x, msg.point.y = x, y
    target_pub.publish(msg)
    assert wait_for(lambda: len(verdicts) > count, TIMEOUT), process.output()
    return {kv.key: kv.value for kv in verdicts[-1].values}, verdicts[-1].message


def test_an_admitted_motion_nobody_follows_is_answered_no_follower():
    # An ik_node in a namespace of its own: joint_states from this test, and
    # no trajectory node: only this client listens to joint_setpoints, as
    # view_node does, and it publishes no trajectory_status.  Publishing the
    # motion would lose it and call it accepted; the answer says so.
    client, process = _lone_ik_node('lonely')
    try:
        verdicts = client.recorder(DiagnosticStatus, 'guard_status', STATUS_QOS)
        setpoints = client.recorder(JointTrajectory, 'joint_setpoints', 10)
        node = client.node
        target_pub = node.create_publisher(PointStamped, 'tool_target', 10)
        _feed_joints(node, ['rho1', 'rho2', 'z'], JOINTS3)
        assert wait_for(lambda: target_pub.get_subscription_count() > 0, TIMEOUT), \
            process.output()
        time.sleep(0.5)  # feedback in
        values, message = _answer_to_target(target_pub, verdicts, process)
        assert values['verdict'] == 'rejected' and values['code'] == 'NO_FOLLOWER', values
        assert 'joint_setpoints' in message
        assert setpoints == []
    finally:
        assert process.stop() == 0, process.output()
        client.close()


def test_non_finite_joint_states_are_not_feedback():
    # A NaN sample is no measurement: behind each good joint_states a NaN one
    # follows, and a target is still planned from the good one (no follower
    # here, so the admitted motion is answered NO_FOLLOWER), not refused
    # NO_FEEDBACK for the NaN sample being the newest.
    client, process = _lone_ik_node('nanfeed')
    try:
        verdicts = client.recorder(DiagnosticStatus, 'guard_status', STATUS_QOS)
        node = client.node
        target_pub = client.publisher(PointStamped, 'tool_target', 10)
        nan_pub = node.create_publisher(JointState, 'joint_states', 10)

        def nan_after():
            msg = JointState(name=['rho1', 'rho2', 'z'],
                             position=[math.nan, float(JOINTS3[1]), float(JOINTS3[2])])
            msg.header.stamp = node.get_clock().now().to_msg()
            nan_pub.publish(msg)
        _feed_joints(node, ['rho1', 'rho2', 'z'], JOINTS3, nan_after)
        time.sleep(0.5)  # feedback in
        values, message = _answer_to_target(target_pub, verdicts, process)
        assert values['code'] == 'NO_FOLLOWER', message
    finally:
        assert process.stop() == 0, process.output()
        client.close()


def test_a_burst_of_refused_targets_is_answered_in_order_and_logged_in_summary():
    # 1500 bad targets back to back on a reliable KEEP_ALL publisher (DDS
    # flow control holds it back, nothing is lost on either side): each is
    # answered once, in order, and the log holds the first refusal whole and
    # the rest counted in summaries, not 1500 warnings (logging each was a
    # third of an answer's cost, and what kept 1 kHz streams from being met).
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

    from pkm_control.ros.ik_node import GUARD_STATUS_QOS
    burst = 1500
    client, process = _lone_ik_node('burst')
    try:
        verdicts = client.recorder(DiagnosticStatus, 'guard_status', GUARD_STATUS_QOS)
        node = client.node
        target_pub = client.publisher(PointStamped, 'tool_target', QoSProfile(
            depth=1, reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_ALL))
        _feed_joints(node, ['rho1', 'rho2', 'z'], JOINTS3)
        time.sleep(0.5)  # feedback in
        for k in range(burst):
            msg = PointStamped()
            msg.point.x, msg.point.y = math.nan, 0.5 + 1e-6 * k
            target_pub.publish(msg)
        assert wait_for(lambda: len(verdicts) >= burst, 4 * TIMEOUT), \
            (len(verdicts), process.output())
        answers = [{kv.key: kv.value for kv in msg.values} for msg in verdicts]
        assert [int(a['sequence']) for a in answers] == list(range(1, burst + 1))
        codes = {a['code'] for a in answers}
        assert len(codes) == 1 and 'BUSY' not in codes and 'OK' not in codes, codes
        code = codes.pop()
        # The summaries follow within a diagnostics period; together with the
        # first line they tell every request.
        pattern = re.compile(rf'(\d+) more requests? \(#(\d+)(?:\.\.#(\d+))?\) answered {code}')

        def told():
            return sum(int(found[0]) for found in pattern.findall(process.output()))
        assert wait_for(lambda: told() == burst - 1, TIMEOUT), (told(), process.output())
        output = process.output()
        assert output.count(f'rejected {code}') < 20, output[-3000:]
        assert f'tool_target #1 rejected {code}' in output
    finally:
        assert process.stop() == 0, process.output()
        client.close()


def test_a_motion_the_follower_never_takes_is_dropped_after_the_delivery_timeout():
    # This client stands for a trajectory node whose joint_setpoints
    # subscription DDS had not matched (a restarted one): it subscribes and
    # publishes trajectory_status, idle, but never takes the motion.  ik_node
    # answers BUSY while the motion may still be taken, then drops it (never
    # sending it again: it would join from wherever the tool is by then) and
    # takes the next request.
    from pkm_control.ros.ik_motion import DELIVERY_TIMEOUT
    client, process = _lone_ik_node('deaf')
    try:
        verdicts = client.recorder(DiagnosticStatus, 'guard_status', STATUS_QOS)
        setpoints = client.recorder(JointTrajectory, 'joint_setpoints', 10)
        node = client.node
        status_pub = node.create_publisher(DiagnosticStatus, 'trajectory_status', STATUS_QOS)
        target_pub = node.create_publisher(PointStamped, 'tool_target', 10)
        _feed_joints(node, ['rho1', 'rho2', 'z'], JOINTS3,
                     lambda: status_pub.publish(DiagnosticStatus(
                         name='trajectory_node', values=[KeyValue(key='state', value='idle')])))
        assert wait_for(lambda: target_pub.get_subscription_count() > 0, TIMEOUT), \
            process.output()
        time.sleep(0.5)  # feedback and status in

        def send(x, y):
            return _answer_to_target(target_pub, verdicts, process, x, y)[0]
        values = send(0.55, 0.5)
        assert values['verdict'] == 'accepted', values
        sent = time.monotonic()
        assert wait_for(lambda: len(setpoints) == 1, TIMEOUT)
        # A 0.05 m move at 0.05 m/s ends in ~1.3 s; seen idle, not taken, it still runs.
        time.sleep(2.0)
        assert send(0.5, 0.5)['code'] == 'BUSY'
        assert wait_for(lambda: 'did not take the motion' in process.output(),
                        DELIVERY_TIMEOUT + TIMEOUT), process.output()
        assert time.monotonic() - sent > DELIVERY_TIMEOUT - 0.5
        assert 'nothing moved; send it again' in process.output()
        values = send(0.5, 0.5)
        assert values['verdict'] == 'accepted', values
        assert len(setpoints) == 2  # the lost motion was not published again
    finally:
        assert process.stop() == 0, process.output()
        client.close()


def test_a_machine_without_z_refuses_a_z_and_publishes_two_joints():
    # config/orthoglide_2axis.yaml: two joint names, two entries per joint limit.
    client, process = _lone_ik_node('twoaxis', 'orthoglide_2axis')
    try:
        verdicts = client.recorder(DiagnosticStatus, 'guard_status', STATUS_QOS)
        tool_states = client.recorder(PointStamped, 'tool_state', 10)
        node = client.node
        target_pub = node.create_publisher(PointStamped, 'tool_target', 10)
        _feed_joints(node, ['rho1', 'rho2'], JOINTS)
        assert wait_for(lambda: target_pub.get_subscription_count() > 0 and tool_states,
                        TIMEOUT), process.output()
        assert tool_states[-1].point.z == 0.0
        assert tool_states[-1].point.x == pytest.approx(CENTRE_W[0], abs=1e-9)
        assert 'no Z slide' in process.output()
        for z, code in ((0.002, 'Z_NOT_AVAILABLE'), (0.0, 'NO_FOLLOWER')):
            count = len(verdicts)
            msg = PointStamped()
            msg.point.x, msg.point.y, msg.point.z = CENTRE_W[0] + 0.05, CENTRE_W[1], z
            target_pub.publish(msg)
            assert wait_for(lambda: len(verdicts) > count, TIMEOUT), process.output()
            values = {kv.key: kv.value for kv in verdicts[-1].values}
            assert values['code'] == code, verdicts[-1].message
        assert 'z = 0.002' in verdicts[-2].message
        # A program that moves z: refused with the line of its first Z move,
        # on guard_status (in the reason) and program_status (its line key).
        programs = client.recorder(DiagnosticStatus, 'program_status', STATUS_QOS)
        count = len(verdicts)
        x, y = CENTRE_W * 1e3
        node.create_publisher(String, 'tool_program', 10).publish(String(
            data=f'G21 G90\nG0 X{x:.3f} Y{y:.3f}\nG1 X{x + 5:.3f} F600\nG1 Z-2 F300\nM30\n'))
        assert wait_for(lambda: len(verdicts) > count, TIMEOUT), process.output()
        assert wait_for(lambda: any({kv.key: kv.value for kv in m.values}.get('state')
                                    == 'rejected' for m in programs), TIMEOUT), \
            ([m.values for m in programs], process.output())
        values = {kv.key: kv.value for kv in verdicts[-1].values}
        assert (values['request'], values['code']) == ('tool_program', 'Z_NOT_AVAILABLE')
        assert verdicts[-1].message.startswith('tool_program:4: ')
        rejected = [{kv.key: kv.value for kv in m.values} for m in programs][-1]
        assert (rejected['state'], rejected['code'], rejected['line']) == (
            'rejected', 'Z_NOT_AVAILABLE', '4')
    finally:
        assert process.stop() == 0, process.output()
        client.close()


def test_the_nodes_endpoints_have_no_default_event_handlers():
    # Each would be a waitable in every executor wake-up (ros.common); a
    # callback passed explicitly is still made into one.
    import rclpy.context
    from rclpy.event_handler import SubscriptionEventCallbacks

    from pkm_control.ros.common import LeanNode
    context = rclpy.context.Context()
    context.init()
    try:
        node = LeanNode('no_event_handlers', context=context)
        node.create_publisher(String, 'some_topic', 1)
        node.create_subscription(String, 'some_topic', lambda _m: None, 1)
        assert list(node.waitables) == []
        node.create_subscription(String, 'some_topic', lambda _m: None, 1,
                                 event_callbacks=SubscriptionEventCallbacks(
                                     incompatible_qos=lambda _e: None))
        assert list(node.waitables)  # (with rclpy's defaults for the rest: it was asked)
        node.destroy_node()
    finally:
        context.try_shutdown()


def test_a_motion_whose_rest_cannot_be_timed_ends_where_the_follower_stopped():
    # ik_node in this process (no follower: its trajectory_status is made up
    # here): a path timed in stretches, whose next chunk's timing fails.
    # What was timed is handed out; once the follower stands at its end,
    # paused for want of a window, ik_node ends the motion there (an empty
    # joint_setpoints) instead of leaving it paused and every request BUSY.
    import rclpy.context

    from pkm_control.contract import GuardRequest, TrajectoryKey
    from pkm_control.machine import config_file
    from pkm_control.planning.codes import GuardCode
    from pkm_control.planning.profiles import TimingError
    from pkm_control.ros.ik_motion import ChunkResult
    from pkm_control.ros.ik_node import IkNode, _now
    context = rclpy.context.Context()
    context.init(args=['--ros-args', '--params-file', config_file('common.yaml'), '--params-file',
                       config_file('orthoglide.yaml'), '-p', 'stretch_pieces:=16'])
    node = IkNode(context=context)
    try:
        published = []
        # Published as CDR bytes: read back as the trajectory node's rclpy would.
        node.setpoint_publisher.publish = \
            lambda data: published.append(deserialize_message(data, JointTrajectory))
        node._follower_matched = lambda: True
        node.not_homed = ''
        node.feedback = (_now(), JOINTS3.copy(), None)
        path = Path()
        for k in range(101):  # a circle of radius 50 mm from the start, 100 chords
            pose = PoseStamped()
            angle = 2.0 * math.pi * k / 100
            pose.pose.position.x = float(CENTRE_W[0] + 0.05 * (1.0 - math.cos(angle)))
            pose.pose.position.y = float(CENTRE_W[1] + 0.05 * math.sin(angle))
            pose.pose.position.z = Z0
            path.poses.append(pose)
        node._request(GuardRequest.TOOL_PATH, path_request, path)
        assert node.ahead is not None and node.feed is not None, node.last_code
        first = len(published)
        assert first >= 1 and len(published[0].points) > 1
        node._on_chunk(ChunkResult(node.ahead, None,
                                   TimingError(GuardCode.TIMING_FAILED, 'made to fail'), 0.0))
        assert node.ahead is None and 'made to fail' in node.feed.closed

        def status(end):
            msg = DiagnosticStatus()
            values = {TrajectoryKey.STATE: 'paused', TrajectoryKey.PAUSE_CODE: 'WINDOW_LATE',
                      TrajectoryKey.PATH_TIME: repr(end), TrajectoryKey.PATH_TIME_END: repr(end)}
            msg.values = [KeyValue(key=k, value=v) for k, v in values.items()]
            node._on_trajectory_status(msg)
        while node.feed is not None and node.feed.pending:
            status(node.feed.handed_end)  # each a window more (the follower waits)
        assert all(len(m.points) > 1 for m in published[first:])
        assert node.feed is not None  # handed out, not yet ended
        status(node.feed.handed_end)
        assert node.feed is None
        assert len(published[-1].points) == 0  # the motion ends where it stands
    finally:
        node.destroy_node()
        context.try_shutdown()
