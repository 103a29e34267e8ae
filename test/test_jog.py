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
from pkm_control.planning.jog import (JOG_WINDOW_SHARE, JogSettings, continuous_jog,
                                      increment_jog, jog_windows, plan_jog, stop_path_time)

MACHINE = preset_machine('orthoglide')
AREA = MACHINE.work_area
CENTRE = np.array([AREA.width / 2, AREA.height / 2])
MIN_LENGTH = 1e-9
# The default machine has the Z slide (config/common.yaml): its stroke and the
# per-joint limits (rho1, rho2, z).
Z_RANGE = (-0.1, 0.1)
LIMITS_3 = dict(max_joint_velocity=(0.5, 0.5, 0.25), max_joint_acceleration=(2.0, 2.0, 2.0),
                max_joint_jerk=(20.0, 20.0, 20.0))
Z0 = 0.01  # m, the z the unit tests' jogs start at


def _edge_time(start, direction):
    """Distance (m) from ``start`` along the unit ``direction`` to the edge of the area."""
    size = np.array([AREA.width, AREA.height])
    with np.errstate(divide='ignore'):
        t = np.where(direction > 0, (size - start) / direction,
                     np.where(direction < 0, -start / direction, np.inf))
    return t.min()


def test_continuous_jog_is_one_move_to_the_edge_along_the_velocity():
    move = continuous_jog(CENTRE, [0.009, -0.012], 0.02, AREA, MIN_LENGTH, 'jog')
    assert move.rejection is None and 'edge y = 0' in move.note
    assert move.feed == pytest.approx(0.015)
    step = move.target - CENTRE
    assert np.linalg.norm(step) == pytest.approx(_edge_time(CENTRE, np.array([0.6, -0.8])))
    assert step / np.linalg.norm(step) == pytest.approx([0.6, -0.8])
    assert move.target[1] == pytest.approx(0.0, abs=1e-12)
    # A slow jog stops at travel_time of travel if the edge is farther.
    slow = continuous_jog(CENTRE, [1e-4, 0.0], 0.02, AREA, MIN_LENGTH, 'jog', travel_time=10.0)
    assert slow.target - CENTRE == pytest.approx([1e-3, 0.0])
    assert 'planned for 10 s of travel' in slow.note
    # With the Z slide, the Z stroke is an edge like the work area's.
    up = continuous_jog(np.append(CENTRE, 0.09), [0.0, 0.0, 0.01], 0.02, AREA, MIN_LENGTH,
                        'jog', z_range=Z_RANGE)
    assert up.rejection is None and 'edge z = 0.1 m' in up.note
    assert up.target == pytest.approx([*CENTRE, 0.1], abs=1e-12)
    out = continuous_jog(np.append(CENTRE, 0.1), [0.001, 0.0, 0.01], 0.02, AREA, MIN_LENGTH,
                         'jog', z_range=Z_RANGE)
    assert out.target is None and out.rejection.code == GuardCode.OUTSIDE_Z_RANGE


def test_continuous_jog_caps_the_speed_and_says_so():
    move = continuous_jog(CENTRE, [0.0, 0.05], 0.02, AREA, MIN_LENGTH, 'jog')
    assert move.feed == 0.02
    assert move.target - CENTRE == pytest.approx([0.0, AREA.height - CENTRE[1]])
    assert 'capped to jog_speed_max' in move.note


def test_continuous_jog_is_refused_on_the_edge_pointing_out():
    on_edge = np.array([AREA.width, 0.3 * AREA.height])
    refused = continuous_jog(on_edge, [0.01, 0.0], 0.02, AREA, MIN_LENGTH, 'jog')
    assert refused.target is None
    assert refused.rejection.code == GuardCode.OUTSIDE_WORK_AREA
    assert 'edge x' in refused.rejection.reason
    # Along the edge is still a move.
    along = continuous_jog(on_edge, [0.0, 0.01], 0.02, AREA, MIN_LENGTH, 'jog')
    assert along.rejection is None and along.target[1] == pytest.approx(AREA.height)


def test_zero_velocity_is_a_stop_and_an_increment_goes_through_the_guard():
    assert continuous_jog(CENTRE, [0.0, 0.0], 0.02, AREA, MIN_LENGTH, 'jog').target is None
    guard = Guard(MACHINE, GuardConfig())
    joints, _ = kin.inverse_kinematics(MACHINE.geometry, AREA.to_base(CENTRE))
    settings = JogSettings(0.02, 0.25, 0.01)
    verdict = plan_jog(guard, CENTRE, joints, [0.0, 0.0], settings, GuardRequest.JOG)
    assert verdict.accepted and 'stop' in verdict.reason
    assert verdict.trajectory is None and verdict.path_length == 0.0
    # A move goes through the guard: an increment off the area is refused there.
    assert increment_jog(CENTRE, [0.001, -0.002], 0.01).target == pytest.approx(
        CENTRE + [0.001, -0.002])
    out = plan_jog(guard, CENTRE, joints, [AREA.width, 0.0], settings,
                   GuardRequest.JOG_INCREMENT)
    assert out.code == GuardCode.OUTSIDE_WORK_AREA
    inside = plan_jog(guard, CENTRE, joints, [0.001, 0.0], settings, GuardRequest.JOG_INCREMENT)
    assert inside.accepted and inside.feed_rate_requested == 0.01


# m/s in {w}: 15 mm/s with a z component, on the 3-axis default (z held by neither edge).
UNIT_VELOCITY = np.array([0.012, -0.0084, 0.0045])


def _jog_motion(settings):
    guard = Guard(MACHINE, GuardConfig(z_range=Z_RANGE, **LIMITS_3))
    sliders, _ = kin.inverse_kinematics(MACHINE.geometry, AREA.to_base(CENTRE))
    start, joints = np.append(CENTRE, Z0), np.append(sliders, Z0)
    verdict = plan_jog(guard, start, joints, UNIT_VELOCITY, settings, GuardRequest.JOG)
    assert verdict.accepted, verdict.reason
    return verdict, jog_windows(guard, verdict.trajectory, settings, 1.0, 5000)


def test_a_jog_is_cut_into_short_windows_on_the_same_curve():
    from pkm_control.runtime.setpoint import SetpointTrajectory
    settings = JogSettings(0.02, 0.25, 0.01)
    verdict, windows = _jog_motion(settings)
    original, refined = verdict.trajectory, windows.samples
    assert len(refined.times) > 10 * len(original.times)
    lengths = [windows.end_time(k) - windows.start_time(k) for k in range(len(windows))]
    assert max(lengths) <= JOG_WINDOW_SHARE * settings.timeout + 1e-9
    assert windows.end_time(len(windows) - 1) == original.times[-1]
    # The same polynomials: the refined knots sample the original curve exactly.
    curve = SetpointTrajectory(original.times, original.positions, original.velocities,
                               accelerations=original.accelerations)
    worst = 0.0
    for t, p, v, a in zip(refined.times, refined.positions, refined.velocities,
                          refined.accelerations):
        q, dq, ddq = curve.sample(float(t))
        worst = max(worst, np.abs(np.subtract(q, p)).max() / 1e-3,
                    np.abs(np.subtract(dq, v)).max() / 1e-3,
                    np.abs(np.subtract(ddq, a)).max())
    assert worst <= 1e-9, worst
    assert refined.positions.shape[1] == 3
    assert np.allclose(refined.tool_points, _tool_w(refined.positions), atol=1e-12)
    # Straight along v in space, z included, from (centre, Z0).
    offsets = _tool_w(refined.positions) - np.append(CENTRE, Z0)
    unit = UNIT_VELOCITY / np.linalg.norm(UNIT_VELOCITY)
    across = np.linalg.norm(offsets - np.outer(offsets @ unit, unit), axis=1)
    assert across.max() <= GuardConfig().chord_tolerance + 1e-9
    assert (offsets @ unit)[-1] > 0.1


def test_a_jog_run_releases_only_up_to_its_deadline():
    from pkm_control.ros.ik_motion import JogRun
    settings = JogSettings(0.02, 0.25, 0.01)
    _, windows = _jog_motion(settings)
    run = JogRun('key', windows, settings.timeout, now=0.0)
    first = run.release(0.0)
    assert len(first) == 1 and first[0].times[0] == 0.0
    assert first[0].times[-1] <= settings.timeout
    assert first[0].times[-1] > settings.timeout - JOG_WINDOW_SHARE * settings.timeout - 1e-9
    end = float(first[0].times[-1])
    assert run.release(0.05) == []  # no status yet: the follower is taken at path time 0
    # A status of another motion (its end is no window of ours) is no anchor.
    run.on_status('moving', 0.1, 7.0, 1.0, now=0.1)
    run.renew(0.1)
    assert run.release(0.1) == []  # still path time 0 + 0.25 s left: all of it is out
    # The follower at path time 0.1 s, holding what was sent: 0.25 s more may go out.
    run.on_status('moving', 0.1, end, 1.0, now=0.1)
    ahead = run.release(0.1)
    assert ahead and ahead[0].times[0] == end
    assert 0.35 - JOG_WINDOW_SHARE * 0.25 - 1e-9 < ahead[0].times[-1] <= 0.35
    # Later, the estimate moves on at the reported scale.
    assert run.path_time(0.15) == pytest.approx(0.15)
    assert not run.expired(0.349) and run.expired(0.35)


LATE = 0.08  # s, one renewal this late: the path held ahead still covers it


def test_without_the_end_message_the_late_window_stop_is_the_dead_man():
    """ik_node's release alone bounds the stop: the follower is never told to end."""
    from pkm_control.ros.ik_motion import JogRun
    from pkm_control.runtime.config import FollowerConfig, JointLimits
    from pkm_control.runtime.follower import TrajectoryFollower
    period = 0.002
    limits = JointLimits(LIMITS_3['max_joint_velocity'], LIMITS_3['max_joint_acceleration'],
                         LIMITS_3['max_joint_jerk'])
    settings = JogSettings(0.02, 0.25, 0.01)
    verdict, windows = _jog_motion(settings)
    names = ('rho1', 'rho2', 'z')
    follower = TrajectoryFollower(FollowerConfig(
        joint_range=MACHINE.geometry.joint_range, limits=limits, control_period=period,
        joint_names=names, geometry=MACHINE.geometry, z_range=Z_RANGE))
    start = verdict.trajectory.positions[0]
    assert follower.feedback(0.0, names, start, (0.0, 0.0, 0.0), stamp=0.0).ok
    run = JogRun('key', windows, settings.timeout, now=0.0, stop_time=lambda scale, speeds:
                 stop_path_time(scale, speeds, limits.max_acceleration, limits.max_jerk))
    commands = []

    def send(released):
        for w in released:
            assert follower.submit(now, names, w.times, w.positions, w.velocities,
                                   accelerations=w.accelerations).ok

    # Messages every 0.1 s up to last_message, one of them LATE s late (0.58 s for 0.5 s).
    now, last_message = 0.0, 1.0
    renewals = {round(t / period) for t in (0.1, 0.2, 0.3, 0.4, 0.5 + LATE, 0.6, 0.7, 0.8,
                                            0.9, 1.0)}
    send(run.release(now))
    for cycle in range(1, 1000):
        now = cycle * period
        command = follower.tick(now)
        commands.append(command)
        follower.feedback(now, names, command.position, command.velocity, stamp=command.time)
        if cycle in renewals:
            run.renew(now)
        if cycle % 5 == 0:  # trajectory_status and ik_node's tick, every 10 ms
            values = dict(follower.status(now).values)
            run.on_status(values['state'], float(values['path_time'] or 'nan'),
                          float(values['path_time_end'] or 'nan'),
                          float(values['feed_scale']), now)
            if not run.expired(now):
                send(run.release(now))
    values = dict(follower.status(now).values)
    assert follower.state == 'paused' and values['pause_code'] == 'WINDOW_LATE', values
    times = np.array([c.time for c in commands])
    positions = np.array([c.position for c in commands])
    points = _tool_w(positions)
    speeds = np.linalg.norm(np.diff(points, axis=0), axis=1) / period
    moving = np.flatnonzero(np.abs(np.diff(positions, axis=0)).max(axis=1) > 0.0)
    rest_at = times[moving[-1] + 1]
    joint_speeds = np.abs(np.diff(positions, axis=0)).max(axis=0) / period
    stop = max(_stop_time(v, a, j) for v, a, j in zip(joint_speeds, limits.max_acceleration,
                                                       limits.max_jerk))
    ramped = int(np.argmax(speeds >= (1.0 - SPEED_BAND) * verdict.feed_rate))
    cruise = speeds[ramped:int(np.searchsorted(times, last_message))]
    print(f'\nno end message: at rest {rest_at - last_message:.3f} s after the last message '
          f'(jog_timeout {settings.timeout:g} s + stop {stop:.3f} s); cruise '
          f'{cruise.min() * 1e3:.3f} to {cruise.max() * 1e3:.3f} mm/s')
    assert rest_at - last_message <= settings.timeout + stop + 2 * period
    # The stop began by the deadline: path held beyond it was no more than the stop counts on.
    slowing = times[1:][(times[1:] > last_message) & (speeds < (1.0 - 1e-6) * verdict.feed_rate)]
    assert slowing[0] - last_message <= settings.timeout + 2 * period, slowing[0]
    assert np.abs(cruise / verdict.feed_rate - 1.0).max() <= SPEED_BAND
    assert len(cruise) * period >= 0.8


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

# m/s in {w} (x, y, z): 15 mm/s, below jog_speed_max 20 mm/s; z moves the Z slide.
JOG_VELOCITY = np.array([0.012, -0.0084, 0.0045])
JOG_RATE = 10.0      # Hz, jog messages
JOG_MESSAGES = 15    # 1.5 s of renewals
# s: delivery of the last message's end (ik_node notices the deadline on its
# 10 ms tick, the trajectory node stops on its next cycle), on a shared 2-core host.
DELIVERY = 0.15
# s, the node test's jog_timeout: a renewal may come up to some 0.43 s late before
# the tool slows down (0.08 s at the default 0.25 s, which the unit test above
# plays on a simulated clock); a loaded 2-core host stalls a process that long,
# and at 0.4 s one renewal of this test's sender came too late (a second jog
# planned after the first had stopped, as a dead-man jog should).
NODE_JOG_TIMEOUT = 0.6
SPEED_BAND = 0.02    # the speed after the ramp stays within 2 % of the jog speed
BACKWARDS = 1e-6     # m the projection on the jog direction may ever go back


def _tool_w(positions):
    """The test's own direct kinematics: tool points in {w} (m) of joints (N, n) (m).

    C = rho1 u1, D = B + rho2 u2, P = M + s h E (D - C) / |D - C| (KINEMATICS.md);
    with the Z slide (n = 3) the tool point is (P, z): (N, 3), else (N, 2).
    """
    g = MACHINE.geometry
    joints = np.atleast_2d(np.asarray(positions, dtype=float))
    rho = joints[:, :2]
    c = rho[:, :1] * [math.cos(g.alpha1), math.sin(g.alpha1)]
    d = rho[:, 1:] * [math.cos(g.alpha2), math.sin(g.alpha2)] + [g.base_length, 0.0]
    e = d - c
    dist = np.hypot(e[:, 0], e[:, 1])
    scale = g.assembly_mode * np.sqrt(g.strut_length ** 2 - 0.25 * dist ** 2) / dist
    points = 0.5 * (c + d) + scale[:, None] * np.stack([-e[:, 1], e[:, 0]], axis=1)
    planar = AREA.to_workpiece(points)
    return np.column_stack([planar, joints[:, 2:]]) if joints.shape[1] > 2 else planar


def _stop_time(speed, acceleration, jerk):
    """Time (s) a jerk-limited stop from ``speed`` takes, at these limits (one slider)."""
    if speed * jerk <= acceleration ** 2:
        return 2.0 * math.sqrt(speed / jerk)
    return speed / acceleration + acceleration / jerk


def _jog_verdicts(recording, since, request):
    return [v for v in recording.guard_status.values(since) if v.get('request') == request]


def _send_jogs(client, jog, velocity, count):
    """``count`` jog messages at JOG_RATE; the stamp (recorder's seconds) of the last."""
    from geometry_msgs.msg import TwistStamped

    from pkm_control.tools.testing.recorders import STAMP_ORIGIN_SEC
    last = None
    for k in range(count):
        msg = TwistStamped()
        msg.header.stamp = client.node.get_clock().now().to_msg()
        msg.twist.linear.x, msg.twist.linear.y, msg.twist.linear.z = (
            float(c) for c in np.append(velocity, [0.0] * (3 - len(velocity))))
        jog.publish(msg)
        last = (msg.header.stamp.sec - STAMP_ORIGIN_SEC) + 1e-9 * msg.header.stamp.nanosec
        if k + 1 < count:
            time.sleep(1.0 / JOG_RATE)
    return last


def _stamp_now(client):
    """The client's ROS time now, in the recorder's seconds (as the command stamps)."""
    from pkm_control.tools.testing.recorders import STAMP_ORIGIN_SEC
    now = client.node.get_clock().now().to_msg()
    return (now.sec - STAMP_ORIGIN_SEC) + 1e-9 * now.nanosec


def _wait_recorded(node_set, recording, stamp):
    """Wait until this process has recorded joint_commands up to ``stamp`` and idle."""
    def recorded():
        commands = recording.joint_commands.samples(max(len(recording.joint_commands) - 3, 0))
        return (len(commands) and commands.stamps[-1] >= stamp
                and node_set.trajectory_status.last().get('state') == 'idle')
    node_set.wait(recorded, 10.0, 'joint_commands recorded to rest, and idle')


def test_a_renewed_jog_runs_smoothly_and_stops_when_not_renewed(pkm_nodes):
    from geometry_msgs.msg import PointStamped, TwistStamped
    node_set = pkm_nodes('orthoglide', parameters={'ik_node': {'jog_timeout': NODE_JOG_TIMEOUT}})
    client = node_set.client
    ik = client.get_parameters('ik_node', ['jog_timeout', 'chord_tolerance'])
    timeout, chord = ik['jog_timeout'], ik['chord_tolerance']
    limits = client.get_parameters('trajectory_node', ['max_joint_acceleration',
                                                       'max_joint_jerk'])
    jog = client.publisher(TwistStamped, 'jog', 10)
    increment = client.publisher(PointStamped, 'jog_increment', 10)
    recording = node_set.record()
    time.sleep(0.3)
    mark = recording.joint_commands.mark()
    since = recording.guard_status.mark()
    refused = node_set.trajectory_status.last().get('setpoints_refused')
    start = _tool_w(recording.joint_commands.latest())[0]

    first_stamp = _send_jogs(client, jog, JOG_VELOCITY, 1)
    last_stamp = _send_jogs(client, jog, JOG_VELOCITY, JOG_MESSAGES - 1)
    node_set.wait(lambda: len(_jog_verdicts(recording, since, 'jog')) >= JOG_MESSAGES, 10.0,
                  'a guard_status for every jog message')
    _wait_recorded(node_set, recording, last_stamp + timeout + 1.0)
    verdicts = _jog_verdicts(recording, since, 'jog')
    assert all(v['verdict'] == 'accepted' for v in verdicts), verdicts
    # One motion planned; every later message only renews it.
    planned = [v for v in verdicts if math.isfinite(v['path_length'])]
    assert len(planned) == 1 and planned[0] is verdicts[0], verdicts
    assert planned[0]['windows'] > 0 and all(v['windows'] == 0 for v in verdicts[1:]), verdicts

    commands = recording.joint_commands.samples(mark)
    points = _tool_w(commands.positions)
    speed = np.linalg.norm(JOG_VELOCITY)
    direction = JOG_VELOCITY / speed
    along = (points - start) @ direction
    across = np.linalg.norm(points - start - np.outer(along, direction), axis=1)
    backwards = np.maximum.accumulate(along) - along
    dt = np.diff(commands.stamps)
    speeds = np.linalg.norm(np.diff(points, axis=0), axis=1) / dt
    joint_speed = np.abs(np.diff(commands.positions, axis=0)).max(axis=1) / dt
    ramped = int(np.argmax(speeds >= (1.0 - SPEED_BAND) * speed))
    cruise = slice(ramped, int(np.searchsorted(commands.stamps, last_stamp)))
    moving = np.flatnonzero(np.abs(np.diff(commands.positions, axis=0)).max(axis=1) > 1e-12)
    rest_at = commands.stamps[moving[-1] + 1]
    stop = max(_stop_time(joint_speed[cruise].max(), a, j)
               for a, j in zip(limits['max_joint_acceleration'], limits['max_joint_jerk']))
    text = (f'jog renewed {JOG_MESSAGES} times at {JOG_RATE:g} Hz: moved '
            f'{along[-1] * 1e3:.3f} mm along (z {start[2] * 1e3:.3f} -> '
            f'{points[-1, 2] * 1e3:.3f} mm), {across.max() * 1e6:.3f} um across at most, '
            f'{backwards.max() * 1e9:.1f} nm backwards at most; speed after the ramp '
            f'({commands.stamps[ramped] - first_stamp:.3f} s after the first message) '
            f'{speeds[cruise].min() * 1e3:.3f} (at '
            f'{commands.stamps[ramped + np.argmin(speeds[cruise])] - first_stamp:.3f} s) to '
            f'{speeds[cruise].max() * 1e3:.3f} mm/s over '
            f'{commands.stamps[cruise.stop] - commands.stamps[ramped]:.3f} s (jog '
            f'{speed * 1e3:g} mm/s); at rest {rest_at - last_stamp:.3f} s after the last '
            f'message (jog_timeout {timeout:g} s + stop {stop:.3f} s)')
    print('\n' + text)
    assert commands.stamps[cruise.stop] - commands.stamps[ramped] >= 0.8, text
    assert np.abs(speeds[cruise] / speed - 1.0).max() <= SPEED_BAND, text
    assert backwards.max() <= BACKWARDS, text
    assert across.max() <= chord + 1e-9, text
    assert points[-1, 2] - start[2] >= 0.5 * JOG_VELOCITY[2] * JOG_MESSAGES / JOG_RATE, text
    assert rest_at - last_stamp <= timeout + stop + DELIVERY, text
    last = node_set.trajectory_status.last()
    assert last.get('state') == 'idle' and last.get('setpoints_refused') == refused, last

    # Ready as it is (no ~/reset): a new jog, then zero velocity stops it along its path.
    here = _tool_w(recording.joint_commands.latest())[0]
    mark = recording.joint_commands.mark()
    since = recording.guard_status.mark()
    other = np.array([-0.01, 0.004])  # x, y only: z is held
    _send_jogs(client, jog, other, 3)
    stopped = _send_jogs(client, jog, (0.0, 0.0), 1)
    node_set.wait(lambda: len(_jog_verdicts(recording, since, 'jog')) >= 4, 10.0,
                  'the verdicts of a jog and its stop')
    verdicts = _jog_verdicts(recording, since, 'jog')
    assert all(v['verdict'] == 'accepted' for v in verdicts), verdicts
    assert verdicts[-1]['path_length'] == 0.0, verdicts[-1]
    _wait_recorded(node_set, recording, stopped + 1.0)
    points = _tool_w(recording.joint_commands.samples(mark).positions)
    unit = np.append(other, 0.0) / np.linalg.norm(other)
    along = (points - here) @ unit
    across = np.linalg.norm(points - here - np.outer(along, unit), axis=1)
    print(f'second jog: {along[-1] * 1e3:.3f} mm along, {across.max() * 1e6:.3f} um across, '
          f'stopped by zero velocity')
    assert along[-1] >= 0.5 * np.linalg.norm(other) * 2 / JOG_RATE
    assert (np.maximum.accumulate(along) - along).max() <= BACKWARDS
    assert across.max() <= chord + 1e-9
    last = node_set.trajectory_status.last()
    assert last.get('state') == 'idle' and last.get('setpoints_refused') == refused, last

    # The node set takes the next command as it is: an incremental jog ends at start + d.
    here = node_set.tool_position()
    step = np.array([-0.004, 0.003, -0.002])  # dz moves the Z slide
    mark = recording.joint_commands.mark()
    motion = node_set.trajectory_status.mark()
    msg = PointStamped()
    msg.header.stamp = client.node.get_clock().now().to_msg()
    msg.point.x, msg.point.y, msg.point.z = map(float, step)
    since = recording.guard_status.mark()
    increment.publish(msg)
    node_set.wait(lambda: _jog_verdicts(recording, since, 'jog_increment'), 10.0,
                  'the jog_increment verdict')
    verdict = _jog_verdicts(recording, since, 'jog_increment')[0]
    assert verdict['verdict'] == 'accepted', verdict
    state, reason = node_set.wait_motion_end(motion, 10.0)
    assert reason == '', reason
    _wait_recorded(node_set, recording, _stamp_now(client))
    final = _tool_w(recording.joint_commands.samples(mark).positions[-1])[0]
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
    from pkm_control.tools.testing.recorders import ros_stamp_now
    q0 = _joints_of(OUTSIDE_W)
    node_set = pkm_nodes('orthoglide', parameters={
        'sim_axes_node': {'start_position': [float(q) for q in q0] + [0.0]}})  # z = 0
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
    recording.wait_caught_up(ros_stamp_now(client))  # a loaded host delivers it late
    final = tool_points(MACHINE, recording.joint_commands.samples(mark).positions[-1])[0]
    print(f'\njoint jog out: tool x {OUTSIDE_W[0]:.6f} -> {final[0]:.6f} m (edge {AREA.width})')
    assert final[0] - AREA.width < 0.01 - 1e-3


def test_a_jog_to_the_edge_ends_on_it_not_an_ulp_beyond():
    # Random starts inside the box (work area x Z stroke) and directions: the
    # move to the edge ends on the box, never outside it by round-off (before
    # the clip, about one in twenty did, and the guard refused the jog).
    rng = np.random.default_rng(3)
    low = np.array([0.0, 0.0, Z_RANGE[0]])
    high = np.array([AREA.width, AREA.height, Z_RANGE[1]])
    for _ in range(2000):
        start = rng.uniform(low, high)
        velocity = rng.normal(size=3) * 0.01
        move = continuous_jog(start, velocity, 0.02, AREA, 1e-9, GuardRequest.JOG,
                              travel_time=1e6, z_range=Z_RANGE)
        assert move.rejection is None, move.rejection
        target = move.target
        assert (target >= low).all() and (target <= high).all(), (start, velocity, target)
        assert min(np.abs(target - low).min(), np.abs(target - high).min()) <= 1e-12
