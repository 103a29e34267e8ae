"""Jogging: the jog target (unit) and a jog over real topics (one node set, closed-form DK).

The unit tests check :mod:`pkm_control.planning.jog` (length, direction,
cap, clipping at the work area's edge, zero velocity) and the message
refusals; the node test sends continuous jog messages at 10 Hz and audits
the recorded ``joint_commands`` from outside, with the test's own direct
kinematics.
"""

import math
import time

import numpy as np
import pytest

from pkm_control import kinematics as kin
from pkm_control.contract import GuardRequest
from pkm_control.machine import preset_machine
from pkm_control.outcome import CommonCode
from pkm_control.planning import Guard, GuardCode, GuardConfig
from pkm_control.planning.jog import (RENEW_WHEN_LEFT, JogSettings, continuous_jog,
                                      covered_renewal, increment_jog, plan_jog)

MACHINE = preset_machine('orthoglide')
AREA = MACHINE.work_area
CENTRE = np.array([AREA.width / 2, AREA.height / 2])
MIN_LENGTH = 1e-9


def test_continuous_jog_moves_speed_times_timeout_along_the_velocity():
    move = continuous_jog(CENTRE, [0.003, -0.004], 0.25, 0.02, AREA, MIN_LENGTH, 'jog')
    assert move.rejection is None and move.note == ''
    assert move.feed == pytest.approx(0.005)
    step = move.target - CENTRE
    assert np.linalg.norm(step) == pytest.approx(0.005 * 0.25)
    assert step / np.linalg.norm(step) == pytest.approx([0.6, -0.8])


def test_continuous_jog_caps_the_speed_and_says_so():
    move = continuous_jog(CENTRE, [0.0, 0.05], 0.25, 0.02, AREA, MIN_LENGTH, 'jog')
    assert move.feed == 0.02
    assert move.target - CENTRE == pytest.approx([0.0, 0.02 * 0.25])
    assert 'capped to jog_speed_max' in move.note


def test_continuous_jog_is_clipped_at_the_edge_and_refused_on_it():
    near = np.array([AREA.width - 0.001, 0.3 * AREA.height])
    move = continuous_jog(near, [0.02, 0.02], 0.25, 0.02, AREA, MIN_LENGTH, 'jog')
    assert move.target[0] == pytest.approx(AREA.width, abs=1e-15)
    assert move.target - near == pytest.approx([0.001, 0.001])
    assert 'clipped at the work area edge x' in move.note
    on_edge = np.array([AREA.width, 0.3 * AREA.height])
    refused = continuous_jog(on_edge, [0.01, 0.0], 0.25, 0.02, AREA, MIN_LENGTH, 'jog')
    assert refused.target is None
    assert refused.rejection.code == GuardCode.OUTSIDE_WORK_AREA
    assert 'edge x' in refused.rejection.reason
    # Along the edge is still a move.
    along = continuous_jog(on_edge, [0.0, 0.01], 0.25, 0.02, AREA, MIN_LENGTH, 'jog')
    assert along.rejection is None and along.target[1] > on_edge[1]


def test_zero_velocity_is_a_stop_at_rest_at_the_measured_joints():
    assert continuous_jog(CENTRE, [0.0, 0.0], 0.25, 0.02, AREA, MIN_LENGTH, 'jog').target is None
    guard = Guard(MACHINE, GuardConfig())
    joints, _ = kin.inverse_kinematics(MACHINE.geometry, AREA.to_base(CENTRE))
    settings = JogSettings(0.02, 0.25, 0.01)
    verdict = plan_jog(guard, CENTRE, joints, [0.0, 0.0], settings, GuardRequest.JOG)
    assert verdict.accepted and 'stop' in verdict.reason
    trajectory = verdict.trajectory
    assert np.array_equal(trajectory.positions, [joints, joints])
    assert not trajectory.velocities.any() and not trajectory.accelerations.any()
    # A move goes through the guard: an increment off the area is refused there.
    assert increment_jog(CENTRE, [0.001, -0.002], 0.01).target == pytest.approx(
        CENTRE + [0.001, -0.002])
    out = plan_jog(guard, CENTRE, joints, [AREA.width, 0.0], settings,
                   GuardRequest.JOG_INCREMENT)
    assert out.code == GuardCode.OUTSIDE_WORK_AREA
    inside = plan_jog(guard, CENTRE, joints, [0.001, 0.0], settings, GuardRequest.JOG_INCREMENT)
    assert inside.accepted and inside.feed_rate_requested == 0.01


def test_a_renewal_keeps_the_running_move_until_its_end_is_near():
    settings = JogSettings(0.02, 0.25, 0.01)
    kept = covered_renewal(0.2, settings)
    assert kept.accepted and 'goes on' in kept.reason
    assert covered_renewal(RENEW_WHEN_LEFT * 0.25 - 1e-6, settings) is None


def test_jog_messages_other_axes_and_non_finite_are_refused_naming_the_field():
    pytest.importorskip('rclpy')
    from geometry_msgs.msg import PointStamped, TwistStamped

    from pkm_control.ros.ik_messages import jog_increment_request, jog_request
    twist = TwistStamped()
    twist.twist.linear.x, twist.twist.angular.z = 0.01, 0.1
    refusal = jog_request(twist).rejection
    assert refusal.code == GuardCode.UNSUPPORTED_JOG_AXIS
    assert 'twist.angular.z = 0.1' in refusal.reason
    twist.twist.angular.z, twist.twist.linear.y = 0.0, math.nan
    assert jog_request(twist).rejection.code == CommonCode.NON_FINITE
    twist.twist.linear.y = 0.02
    # (x, y, z): z moves the Z slide; the node refuses it on a machine without one.
    assert jog_request(twist).vector == (0.01, 0.02, 0.0)
    point = PointStamped()
    point.point.z = 0.001
    assert jog_increment_request(point).vector == (0.0, 0.0, 0.001)
    from sensor_msgs.msg import JointState

    from pkm_control.ros.ik_messages import joint_jog_request
    names = ['rho1', 'rho2']
    assert joint_jog_request(JointState(name=['rho2'], velocity=[0.003]),
                             names).vector == (0.0, 0.003)
    assert 'rho9' in joint_jog_request(JointState(name=['rho9'], velocity=[0.0]),
                                       names).rejection.reason
    assert joint_jog_request(JointState(name=names, velocity=[0.1]),
                             names).rejection.code == CommonCode.WRONG_LENGTH


# ---------------------------------------------------------------- over real topics

JOG_VELOCITY = np.array([0.012, -0.009])  # m/s in {w}: 15 mm/s, below jog_speed_max 20 mm/s
JOG_RATE = 10.0      # Hz, jog messages
JOG_MESSAGES = 10
# s: delivery of the last message, ik_node's plan and the trajectory node's join, on a
# shared 2-core host.
DELIVERY = 0.3
SPEED_ALLOWANCE = 1.01
# m: a replacement is joined by the trajectory node in joint space (from the moving
# command to the new move's start at rest at the measured point): off the line by
# some 30 um at 15 mm/s.
JOIN_ACROSS = 1e-4


def _jog_verdicts(recording, since, request):
    return [v for v in recording.guard_status.values(since) if v.get('request') == request]


def test_a_jog_moves_along_its_direction_and_stops_when_not_renewed(pkm_nodes):
    from geometry_msgs.msg import PointStamped, TwistStamped

    from pkm_control.tools.testing.audit import tool_points
    from pkm_control.tools.testing.recorders import STAMP_ORIGIN_SEC
    node_set = pkm_nodes('orthoglide')
    client = node_set.client
    limits = client.get_parameters('ik_node', ['jog_speed_max', 'jog_timeout'])
    speed_max, timeout = limits['jog_speed_max'], limits['jog_timeout']
    jog = client.publisher(TwistStamped, 'jog', 10)
    increment = client.publisher(PointStamped, 'jog_increment', 10)
    recording = node_set.record()
    time.sleep(0.3)
    mark = recording.joint_commands.mark()
    since = recording.guard_status.mark()
    start = tool_points(MACHINE, recording.joint_commands.latest())[0]

    last_stamp = None
    for _ in range(JOG_MESSAGES):
        msg = TwistStamped()
        msg.header.stamp = client.node.get_clock().now().to_msg()
        msg.twist.linear.x, msg.twist.linear.y = map(float, JOG_VELOCITY)
        jog.publish(msg)
        last_stamp = (msg.header.stamp.sec - STAMP_ORIGIN_SEC) + 1e-9 * msg.header.stamp.nanosec
        time.sleep(1.0 / JOG_RATE)
    node_set.wait(lambda: len(_jog_verdicts(recording, since, 'jog')) >= JOG_MESSAGES, 10.0,
                  'a guard_status for every jog message')
    time.sleep(timeout + 0.5)
    verdicts = _jog_verdicts(recording, since, 'jog')
    assert all(v['verdict'] == 'accepted' for v in verdicts), verdicts
    # The last move published (a renewal may keep the running move instead: no duration).
    last_duration = [v['duration'] for v in verdicts if math.isfinite(v['duration'])][-1]

    commands = recording.joint_commands.samples(mark)
    points = tool_points(MACHINE, commands.positions)
    direction = JOG_VELOCITY / np.linalg.norm(JOG_VELOCITY)
    offsets = points - start
    along = offsets @ direction
    across = np.abs(offsets @ [-direction[1], direction[0]])
    speeds = np.linalg.norm(np.diff(points, axis=0), axis=1) / np.diff(commands.stamps)
    moving = np.flatnonzero(np.abs(np.diff(commands.positions, axis=0)).max(axis=1) > 1e-12)
    rest_at = commands.stamps[moving[-1] + 1]
    text = (f'jog: {len(verdicts)} verdicts, moved {along[-1] * 1e3:.3f} mm along (sent '
            f'{np.linalg.norm(JOG_VELOCITY) * JOG_MESSAGES / JOG_RATE * 1e3:.1f} mm of '
            f'velocity x time), {across.max() * 1e6:.3f} um across at most, peak speed '
            f'{speeds.max() * 1e3:.2f} mm/s (jog_speed_max {speed_max * 1e3:g}), at rest '
            f'{rest_at - last_stamp:.3f} s after the last message (its move lasts '
            f'{last_duration:.3f} s, jog_timeout {timeout:g} s)')
    print('\n' + text)
    assert speeds.max() <= SPEED_ALLOWANCE * speed_max, text
    assert across.max() <= JOIN_ACROSS, text
    assert along[-1] >= 0.5 * np.linalg.norm(JOG_VELOCITY) * JOG_MESSAGES / JOG_RATE, text
    assert along.min() >= -1e-5, text
    # The last move ends at rest by itself: jog_timeout plus its stop (the verdict's duration).
    assert rest_at - last_stamp <= last_duration + DELIVERY, text

    # Zero velocity stops a running jog at once; the set stays ready (no ~/reset).
    node_set.wait_at_rest(recording.joint_states)
    refused = node_set.trajectory_status.last().get('setpoints_refused')
    since = recording.guard_status.mark()
    for velocity in (JOG_VELOCITY, (0.0, 0.0)):
        msg = TwistStamped()
        msg.header.stamp = client.node.get_clock().now().to_msg()
        msg.twist.linear.x, msg.twist.linear.y = map(float, velocity)
        jog.publish(msg)
        time.sleep(0.15)
    node_set.wait(lambda: len(_jog_verdicts(recording, since, 'jog')) >= 2, 10.0,
                  'the verdicts of a jog and its stop')
    stop = _jog_verdicts(recording, since, 'jog')[-1]
    assert stop['verdict'] == 'accepted' and stop['path_length'] == 0.0, stop
    node_set.wait_at_rest(recording.joint_states)
    last = node_set.trajectory_status.last()
    assert last.get('state') == 'idle' and last.get('setpoints_refused') == refused, last

    # The node set takes the next command as it is: an incremental jog ends at start + d.
    here = node_set.tool_position()
    step = np.array([-0.004, 0.003])
    mark = recording.joint_commands.mark()
    motion = node_set.trajectory_status.mark()
    msg = PointStamped()
    msg.header.stamp = client.node.get_clock().now().to_msg()
    msg.point.x, msg.point.y = map(float, step)
    since = recording.guard_status.mark()
    increment.publish(msg)
    node_set.wait(lambda: _jog_verdicts(recording, since, 'jog_increment'), 10.0,
                  'the jog_increment verdict')
    verdict = _jog_verdicts(recording, since, 'jog_increment')[0]
    assert verdict['verdict'] == 'accepted', verdict
    state, reason = node_set.wait_motion_end(motion, 10.0)
    assert reason == '', reason
    time.sleep(0.1)
    final = tool_points(MACHINE, recording.joint_commands.samples(mark).positions[-1])[0]
    error = np.linalg.norm(final - (here + step))
    print(f'jog_increment {step * 1e3} mm: ends {error * 1e6:.3f} um from start + d')
    assert error <= 1e-6


# ---------------------------------------------------------------- joint jog, the way out

OUTSIDE_W = np.array([AREA.width + 0.01, 0.5 * AREA.height])  # 10 mm beyond the edge x = w


def _joints_of(point_w):
    joints, status = kin.inverse_kinematics(MACHINE.geometry, AREA.to_base(point_w))
    assert status == kin.PointStatus.OK
    return joints


def _inward():
    """Slider velocity direction (2,) from OUTSIDE_W towards the work area (max |v_i| = 1)."""
    step = _joints_of(OUTSIDE_W - [0.02, 0.0]) - _joints_of(OUTSIDE_W)
    return step / np.abs(step).max()


def test_joint_jog_is_admitted_only_where_it_improves_the_violated_bound():
    from pkm_control.planning.joint_jog import plan_joint_jog
    guard = Guard(MACHINE, GuardConfig())
    q0 = _joints_of(OUTSIDE_W)
    inward = plan_joint_jog(guard, q0, 0.02 * _inward(), 0.25, 0.01)
    assert inward.accepted and 'work area (violated by 0.01' in inward.reason, inward.reason
    step = inward.trajectory.positions[-1] - q0
    assert np.abs(step).max() == pytest.approx(0.01 * 0.25)  # capped at 0.01 m/s
    outward = plan_joint_jog(guard, q0, -0.01 * _inward(), 0.25, 0.01)
    assert outward.code == GuardCode.JOG_WORSENS and 'work area' in outward.reason
    # Inside, a joint jog that would leave the area is refused with the bound's own code.
    edge = _joints_of([AREA.width - 1e-4, 0.5 * AREA.height])
    leaving = plan_joint_jog(guard, edge, -0.01 * _inward(), 0.25, 0.01)
    assert leaving.code == GuardCode.OUTSIDE_WORK_AREA, leaving.reason


def test_out_of_the_work_area_a_tool_jog_is_refused_and_a_joint_jog_leads_back(pkm_nodes):
    from geometry_msgs.msg import TwistStamped
    from sensor_msgs.msg import JointState

    from pkm_control.tools.testing.audit import tool_points
    q0 = _joints_of(OUTSIDE_W)
    node_set = pkm_nodes('orthoglide', parameters={
        'sim_axes_node': {'start_position': [float(q) for q in q0]}})
    client = node_set.client
    jog = client.publisher(TwistStamped, 'jog', 10)
    joint_jog = client.publisher(JointState, 'jog_joints', 10)
    recording = node_set.record()
    time.sleep(0.3)

    def answer(request, publish):
        since = recording.guard_status.mark()
        publish()
        node_set.wait(lambda: _jog_verdicts(recording, since, request), 10.0,
                      f'the {request} verdict')
        return _jog_verdicts(recording, since, request)[0]

    def send_joint_jog(velocity):
        msg = JointState(name=['rho2', 'rho1'], velocity=[float(velocity[1]),
                                                          float(velocity[0])])
        msg.header.stamp = client.node.get_clock().now().to_msg()
        return answer('jog_joints', lambda: joint_jog.publish(msg))

    twist = TwistStamped()
    twist.twist.linear.x = -0.01  # towards the area: still refused, the start is outside
    tool = answer('jog', lambda: jog.publish(twist))
    assert tool['verdict'] == 'rejected' and tool['code'] == 'OUTSIDE_WORK_AREA', tool
    worse = send_joint_jog(-0.01 * _inward())
    assert worse['verdict'] == 'rejected' and worse['code'] == 'JOG_WORSENS', worse

    mark = recording.joint_commands.mark()
    motion = node_set.trajectory_status.mark()
    better = send_joint_jog(0.01 * _inward())
    assert better['verdict'] == 'accepted', better
    state, reason = node_set.wait_motion_end(motion, 10.0)
    assert reason == '', reason
    time.sleep(0.1)
    final = tool_points(MACHINE, recording.joint_commands.samples(mark).positions[-1])[0]
    print(f'\njoint jog out: tool x {OUTSIDE_W[0]:.6f} -> {final[0]:.6f} m (edge {AREA.width})')
    assert final[0] - AREA.width < 0.01 - 1e-3
