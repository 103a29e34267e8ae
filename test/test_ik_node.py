"""The IK node over real topics: a separate process, a test client, DDS between.

The node runs the orthoglide preset with its YAML file; the client plays the
drives (fake joint_states at the work area's centre) and the trajectory
node's status, and checks what comes back against the kinematics core.
"""

import math

import numpy as np
import pytest

from pkm_control import kinematics as kin
from pkm_control.machine import preset_machine
from pkm_control.tools.testing import NodeProcess, RosClient, wait_for

rclpy = pytest.importorskip('rclpy')
from diagnostic_msgs.msg import DiagnosticStatus, KeyValue  # noqa: E402
from geometry_msgs.msg import PointStamped, PoseStamped  # noqa: E402
from nav_msgs.msg import Path  # noqa: E402
from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue  # noqa: E402
from rcl_interfaces.srv import GetParameters, SetParameters  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_msgs.msg import Float64MultiArray  # noqa: E402
from trajectory_msgs.msg import JointTrajectory  # noqa: E402

from pkm_control.ros.common import STATUS_QOS, machine_params  # noqa: E402

TIMEOUT = 15.0  # s, generous: the machine is shared
ONE_WINDOW = 3600.0  # s: window_duration longer than any motion here
MACHINE = preset_machine('orthoglide')
AREA = MACHINE.work_area
CENTRE_W = np.array([AREA.width / 2, AREA.height / 2])
JOINTS, _ = kin.inverse_kinematics(MACHINE.geometry, AREA.to_base(CENTRE_W))


def ik_of(point_w):
    joints, status = kin.inverse_kinematics(MACHINE.geometry, AREA.to_base(point_w))
    assert status == kin.PointStatus.OK
    return joints


class Rig:
    """The node process and a client with the node's peers faked."""

    def __init__(self):
        self.client = RosClient('ik_node_test_client')
        node = self.client.node
        self.verdicts = self.client.recorder(DiagnosticStatus, 'guard_status', STATUS_QOS)
        self.setpoints = self.client.recorder(JointTrajectory, 'joint_setpoints', 10)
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
            msg = JointState(name=['rho2', 'rho1'], position=[joints[1], joints[0]])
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

    def send_target(self, x, y, frame=''):
        msg = PointStamped()
        msg.header.frame_id = frame
        msg.point.x, msg.point.y = float(x), float(y)
        self.target_pub.publish(msg)

    def send_path(self, points, frame=''):
        msg = Path()
        msg.header.frame_id = frame
        for x, y in points:
            pose = PoseStamped()
            pose.pose.position.x, pose.pose.position.y = float(x), float(y)
            msg.poses.append(pose)
        self.path_pub.publish(msg)

    def trajectory_status(self, state):
        self.status_pub.publish(DiagnosticStatus(
            name='trajectory_node', values=[KeyValue(key='state', value=state)]))

    def call(self, client, request):
        future = client.call_async(request)
        assert wait_for(future.done, TIMEOUT)
        return future.result()

    def set_parameter(self, name, value):
        if isinstance(value, float):
            pv = ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=value)
        else:
            pv = ParameterValue(type=ParameterType.PARAMETER_INTEGER, integer_value=value)
        request = SetParameters.Request(parameters=[Parameter(name=name, value=pv)])
        return self.call(self.set_client, request).results[0]

    def get_parameter(self, name):
        answer = self.call(self.get_client, GetParameters.Request(names=[name]))
        return answer.values[0].double_value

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
    traj = rig.setpoints[0]
    assert list(traj.joint_names) == ['rho1', 'rho2']
    assert traj.header.stamp.sec == 0 and traj.header.stamp.nanosec == 0
    first, last = traj.points[0], traj.points[-1]
    assert np.allclose(first.positions, JOINTS, atol=1e-9)
    assert np.allclose(last.positions, ik_of(target), atol=1e-9)
    assert np.allclose(last.velocities, 0.0, atol=1e-12)
    duration = last.time_from_start.sec + 1e-9 * last.time_from_start.nanosec
    assert duration == pytest.approx(float(values['duration']), abs=1e-6)
    assert all(len(p.positions) == 2 and len(p.velocities) == 2 for p in traj.points)
    # A second target while the first runs: BUSY, nothing published.
    rig.send_target(*CENTRE_W)
    values, msg = rig.verdict(3)
    assert values['code'] == 'BUSY' and 'motion is running' in msg.message
    refused = rig.set_parameter('feed_rate', 0.02)
    assert not refused.successful and 'motion is running' in refused.reason
    # The trajectory node reports a stop (holding): the motion is over.
    make_idle(rig)
    base_point = AREA.to_base(CENTRE_W + np.array([-0.15, 0.1]))
    rig.send_target(*base_point, frame='pkm_base')
    values, msg = rig.verdict(4)
    assert values['verdict'] == 'accepted', msg.message
    assert wait_for(lambda: len(rig.setpoints) == 2, TIMEOUT)
    joints, _ = kin.inverse_kinematics(MACHINE.geometry, base_point)
    assert np.allclose(rig.setpoints[1].points[-1].positions, joints, atol=1e-9)


def _sequence(rig):
    return max(int({kv.key: kv.value for kv in m.values}.get('sequence', 0))
               for m in list(rig.verdicts))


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
