"""The runtime with a third joint, the Z slide (issue 12): follower and drives, n = 3.

Library tests, no ROS: 3-joint configurations and setpoints are built here
directly; then one node set of trajectory_node and sim_axes_node over DDS
with three joint names.  Expected
figures come from closed forms written in this file: the minimum-jerk
polynomial a C2 setpoint samples, the time-optimal jerk-limited stopping
distance, the switch edges and strokes the test sets.  Limits are audited
on the command stream by divided differences, as in test_trajectory.py.
"""

import math

import numpy as np
import pytest

from pkm_control.contract import DriveHomingState, DriveKey
from pkm_control.contract import TrajectoryKey as Key
from pkm_control.kinematics import Geometry
from pkm_control.outcome import CommonCode
from pkm_control.runtime.config import FollowerConfig, JointLimits
from pkm_control.runtime.drives import DriveConfig, HomingConfig, SimAxes, SimAxesError
from pkm_control.runtime.follower import TrajectoryFollower

GEOMETRY = Geometry(math.pi / 4, 3 * math.pi / 4, 10 / math.sqrt(26) * 1.06, 1.06,
                    4 / math.sqrt(13) * 1.06)
DRHO = GEOMETRY.joint_range
NAMES = ('rho1', 'rho2', 'z')
Z_RANGE = (-0.1, 0.1)
# Sliders as test_trajectory; the Z slide's limits as config/common.yaml sets them.
LIMITS = JointLimits((0.5, 0.4, 0.25), (2.0, 1.5, 2.0), (20.0, 15.0, 20.0))
PERIOD = 0.002
LIMIT_TOLERANCE = 1e-6  # relative: round-off of the divided differences only
START = (0.5, 0.6, 0.0)


def make(**overrides):
    config = dict(joint_range=DRHO, limits=LIMITS, control_period=PERIOD, joint_names=NAMES,
                  geometry=GEOMETRY, z_range=Z_RANGE)
    config.update(overrides)
    return TrajectoryFollower(FollowerConfig(**config))


def run(follower, until, now=0.0, limit=10.0, echo=True):
    """Tick on a fixed clock from ``now``, the axes echoing each command; the commands."""
    commands = []
    end = now + limit
    while now < end:
        now += PERIOD
        command = follower.tick(now)
        if command is not None:
            commands.append(command)
            if echo:
                follower.feedback(now, NAMES, command.position, command.velocity,
                                  stamp=command.time)
        if until(follower, now, commands):
            return commands, now
    raise AssertionError(f'condition not met within {limit} s')


def minimum_jerk(start, delta, duration, t):
    """The minimum-jerk move per joint at times ``t``: (p, v, a), each (len(t), n)."""
    u = np.clip(np.asarray(t, dtype=float)[:, None] / duration, 0.0, 1.0)
    d = np.asarray(delta, dtype=float)
    p = np.asarray(start, dtype=float) + d * (10 * u ** 3 - 15 * u ** 4 + 6 * u ** 5)
    v = d / duration * (30 * u ** 2 - 60 * u ** 3 + 30 * u ** 4)
    a = d / duration ** 2 * (60 * u - 180 * u ** 2 + 120 * u ** 3)
    return p, v, a


def assert_within_limits(commands, limits=LIMITS):
    t = np.array([c.time for c in commands])[:, None]
    q = np.array([c.position for c in commands])
    assert q.shape[1] == 3
    d1 = np.diff(q, axis=0) / np.diff(t, axis=0)
    d2 = 2.0 * np.diff(d1, axis=0) / (t[2:] - t[:-2])
    d3 = 3.0 * np.diff(d2, axis=0) / (t[3:] - t[:-3])
    for values, bound in ((d1, limits.max_velocity), (d2, limits.max_acceleration),
                          (d3, limits.max_jerk)):
        worst = np.abs(values).max(axis=0)
        assert (worst <= np.asarray(bound) * (1.0 + LIMIT_TOLERANCE)).all(), (worst, bound)


def test_a_c2_three_joint_setpoint_is_played_exactly():
    # A minimum-jerk move of the three joints, knots every 0.1 s with the
    # polynomial's own p, v, a: the quintic Hermite between them is that
    # polynomial, so every command must be it at the command's time.
    delta, duration = (0.1, -0.08, 0.06), 1.0
    knots = np.linspace(0.0, duration, 11)
    p, v, a = minimum_jerk(START, delta, duration, knots)
    follower = make()
    assert follower.feedback(0.0, NAMES, START, (0.0,) * 3, stamp=0.0).ok
    follower.tick(PERIOD)
    verdict = follower.submit(PERIOD, NAMES, knots.tolist(), p.tolist(), v.tolist(),
                              accelerations=a.tolist())
    assert verdict.ok, verdict
    start = follower.setpoint.start_time
    commands, now = run(follower, now=PERIOD,
                        until=lambda f, _, c: c and f.state == 'idle' and c[-1].time > start + 1)
    playing = [c for c in commands if c.time >= start]
    expected = minimum_jerk(START, delta, duration, [c.time - start for c in playing])
    got = np.array([c.position for c in playing])
    assert np.abs(got - expected[0]).max() <= 1e-9
    assert np.abs(np.array([c.velocity for c in playing]) - expected[1]).max() <= 1e-8
    assert_within_limits(commands)
    # It ends on the last knot, z 6 cm up: the z joint was really played.
    assert got[-1] == pytest.approx(p[-1], abs=1e-12)
    assert got[-1][2] - START[2] == pytest.approx(0.06, abs=1e-12)
    values = dict(follower.status(now).values)
    assert values[Key.JOINT_NAMES] == 'rho1 rho2 z'
    assert len(values[Key.FOLLOWING_ERRORS].split()) == 3
    assert values[Key.IN_POSITION] == 'true'
    assert values[Key.IN_POSITION_JOINTS] == '1 1 1'


def test_three_joint_windows_play_as_the_whole_setpoint():
    # The same kind of move in two windows (the first open, ending moving;
    # its continuation from path time 1 s): the commands are the polynomial.
    delta, duration = (0.2, -0.15, 0.1), 2.0
    knots = np.linspace(0.0, duration, 21)
    p, v, a = minimum_jerk(START, delta, duration, knots)
    follower = make()
    assert follower.feedback(0.0, NAMES, START, (0.0,) * 3, stamp=0.0).ok
    follower.tick(PERIOD)

    def window(k0, k1):
        return (knots[k0:k1].tolist(), p[k0:k1].tolist(), v[k0:k1].tolist(),
                a[k0:k1].tolist())
    times, positions, velocities, accelerations = window(0, 11)
    verdict = follower.submit(PERIOD, NAMES, times, positions, velocities,
                              accelerations=accelerations)
    assert verdict.ok, verdict
    start = follower.setpoint.start_time
    sent = []

    def until(f, now, commands):
        if not sent and now >= start + 0.3:
            sent.append(f.submit(now, NAMES, *window(10, 21)[:3], accelerations=window(10, 21)[3]))
        return f.state == 'idle' and commands[-1].time > start + duration
    commands, _ = run(follower, now=PERIOD, until=until)
    assert sent and sent[0].ok, sent
    playing = [c for c in commands if c.time >= start]
    expected = minimum_jerk(START, delta, duration, [c.time - start for c in playing])[0]
    assert np.abs(np.array([c.position for c in playing]) - expected).max() <= 1e-9
    assert_within_limits(commands)


def test_following_error_per_joint_and_the_contour_error_includes_z():
    # The axes report z 3 mm off the command (the sliders exact): the
    # following error names z, and the contour error (the tool point is
    # DK(rho1, rho2) plus z) sees those 3 mm although the sliders are exact.
    follower = make(max_following_error=0.002)
    delta, duration = (0.05, 0.05, 0.05), 1.0
    knots = np.linspace(0.0, duration, 6)
    p, v, a = minimum_jerk(START, delta, duration, knots)
    assert follower.feedback(0.0, NAMES, START, (0.0,) * 3, stamp=0.0).ok
    follower.tick(PERIOD)
    assert follower.submit(PERIOD, NAMES, knots.tolist(), p.tolist(), v.tolist(),
                           accelerations=a.tolist()).ok
    offset = (0.0, 0.0, 0.003)

    def off(f, now, commands):
        c = commands[-1]
        f.feedback(now, NAMES, np.add(c.position, offset).tolist(), c.velocity, stamp=c.time)
        return f.state == 'fault'

    commands, now = run(follower, now=PERIOD, until=off, echo=False,
                        limit=2.0)
    assert follower.fault_code == 'FOLLOWING_ERROR'
    assert 'following error of z +0.003' in follower.last_fault
    errors = [float(x) for x in dict(follower.status(now).values)[Key.FOLLOWING_ERRORS].split()]
    assert errors[:2] == pytest.approx([0.0, 0.0], abs=1e-9)
    assert errors[2] == pytest.approx(0.003, abs=1e-9)


def test_the_contour_error_of_a_z_only_lag_is_the_z_distance():
    # Tracking metrics measured directly: a command that has z 2 mm behind
    # the setpoint's point at the same time, sliders on it.
    follower = make()
    delta, duration = (0.0, 0.0, 0.05), 1.0
    knots = np.linspace(0.0, duration, 6)
    p, v, a = minimum_jerk(START, delta, duration, knots)
    assert follower.feedback(0.0, NAMES, START, (0.0,) * 3, stamp=0.0).ok
    follower.tick(PERIOD)
    assert follower.submit(PERIOD, NAMES, knots.tolist(), p.tolist(), v.tolist(),
                           accelerations=a.tolist()).ok
    setpoint = follower.setpoint
    tau = 0.5
    command = list(setpoint.sample(tau)[0])
    command[2] -= 0.002
    follower.tracking.measure(setpoint, tau, tuple(command), PERIOD)
    # z-only motion: the nearest setpoint point is on the z line, the deviation
    # from the point at tau is the 2 mm itself.
    assert follower.tracking.tracking_deviation == pytest.approx(0.002, abs=1e-9)
    assert follower.tracking.contour_error <= 1e-9


@pytest.mark.parametrize('how', ['stop', 'feedback_fault'])
def test_a_stop_stays_within_the_limits_of_all_three_joints(how):
    # z at 94 % of its velocity limit when stopped along the path (~/stop)
    # or braked in joint space (the feedback falls silent).
    delta, duration = (0.3, -0.25, 0.15), 1.2
    knots = np.linspace(0.0, duration, 25)
    p, v, a = minimum_jerk((0.4, 0.7, -0.075), delta, duration, knots)
    assert np.abs(v[:, 2]).max() > 0.9 * LIMITS.max_velocity[2]
    follower = make(feedback_timeout=0.05)
    start = tuple(p[0])
    assert follower.feedback(0.0, NAMES, start, (0.0,) * 3, stamp=0.0).ok
    follower.tick(PERIOD)
    assert follower.submit(PERIOD, NAMES, knots.tolist(), p.tolist(), v.tolist(),
                           accelerations=a.tolist()).ok
    t0 = follower.setpoint.start_time
    commands, now = run(follower, now=PERIOD, until=lambda f, now, c: now >= t0 + 0.6)
    moving = commands[-1].velocity
    assert abs(moving[2]) > 0.9 * LIMITS.max_velocity[2]
    if how == 'stop':
        assert follower.stop(now).ok
        done = 'holding'
        more, _ = run(follower, now=now,
                      until=lambda f, _, c: f.state == done)
    else:
        done = 'fault'
        more, _ = run(follower, now=now, echo=False,
                      until=lambda f, _, c: f.state == done and f.at_rest())
        assert follower.fault_code == 'FEEDBACK_TIMEOUT'
    stream = commands + more
    assert_within_limits(stream)
    z = np.array([c.position[2] for c in stream])
    assert Z_RANGE[0] <= z.min() and z.max() <= Z_RANGE[1]
    assert more[-1].velocity == (0.0, 0.0, 0.0)
    # It stopped on the way, not at the end of the move (along the path the
    # scale's budget is small here, so that stop comes close to the end).
    assert more[-1].position[2] < p[-1, 2] - (1e-5 if how == 'stop' else 0.01)


def _stopping_distance(speed, max_acceleration, max_jerk):
    """Time-optimal jerk-limited stop from (speed, a = 0) to rest: the distance (m)."""
    if speed >= max_acceleration ** 2 / max_jerk:  # reaches the full deceleration
        return 0.5 * speed * (speed / max_acceleration + max_acceleration / max_jerk)
    return speed * math.sqrt(speed / max_jerk)


def test_the_brake_check_keeps_the_z_slide_inside_z_range():
    # First seen moving up at its velocity limit: the brake needs d (closed
    # form); 5 mm more room than d is fine, 5 mm less is a fault that names z
    # and z_range, and the brake ends past z_max by less than those 5 mm.
    speed = LIMITS.max_velocity[2]
    d = _stopping_distance(speed, LIMITS.max_acceleration[2], LIMITS.max_jerk[2])
    top = Z_RANGE[1]
    fine = make()
    fine.feedback(0.0, NAMES, (0.5, 0.6, top - d - 0.005), (0.0, 0.0, speed))
    assert fine.fault_code == ''
    follower = make()
    follower.feedback(0.0, NAMES, (0.5, 0.6, top - d + 0.005), (0.0, 0.0, speed))
    assert follower.fault_code == 'JOINT_RANGE'
    assert 'z could not stop inside z_range' in follower.last_fault
    commands, _ = run(follower, until=lambda f, _, c: f.at_rest())
    assert top < commands[-1].position[2] <= top + 0.005 + 1e-9


def test_z_range_is_the_z_slides_own_range():
    # A stroke that excludes 0 and lies outside [0, Drho]: the z joint is
    # judged against it, the sliders against [0, Drho].
    follower = make(z_range=(-0.3, -0.1))
    assert follower.feedback(0.0, NAMES, (0.5, 0.6, -0.2), (0.0,) * 3).ok
    assert follower.fault_code == ''
    other = make(z_range=(-0.3, -0.1))
    other.feedback(0.0, NAMES, (0.5, 0.6, 0.0), (0.0,) * 3)
    assert other.fault_code == 'FEEDBACK_OUT_OF_RANGE' and 'z_range' in other.last_fault


def test_a_setpoint_whose_z_leaves_z_range_between_knots_is_refused():
    # Two knots inside z_range whose quintic between them overshoots z_max:
    # refused with the code of a joint range and the reason naming z_range.
    follower = make()
    assert follower.feedback(0.0, NAMES, START[:2] + (0.09,), (0.0,) * 3, stamp=0.0).ok
    follower.tick(PERIOD)
    verdict = follower.submit(PERIOD, NAMES, [0.0, 0.5],
                              [[0.5, 0.6, 0.09], [0.5, 0.6, 0.095]],
                              [[0.0, 0.0, 0.2], [0.0, 0.0, 0.0]],
                              accelerations=[[0.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
    # The test's own sample of that quintic: it does pass z_max.
    s = np.linspace(0.0, 1.0, 2001)
    h, p0, p1, v0 = 0.5, 0.09, 0.095, 0.2
    dd = p1 - p0
    c3 = 10 * dd - 6 * h * v0
    c4 = -15 * dd + 8 * h * v0
    c5 = 6 * dd - 3 * h * v0
    z = p0 + h * v0 * s + c3 * s ** 3 + c4 * s ** 4 + c5 * s ** 5
    assert z.max() > Z_RANGE[1]
    assert verdict.code == CommonCode.OUTSIDE_JOINT_RANGE
    assert 'z = ' in verdict.reason and 'z_range [-0.1, 0.1]' in verdict.reason
    # Two names where three are configured: refused, naming the three.
    verdict = follower.submit(PERIOD, NAMES[:2], [0.0], [[0.5, 0.6]], [[0.0, 0.0]])
    assert verdict.code == 'JOINT_NAMES' and "'z'" in verdict.reason


def test_three_joint_configs_check_their_counts():
    with pytest.raises(ValueError, match='max_joint_velocity'):
        make(limits=JointLimits((0.5, 0.4), (2.0, 1.5), (20.0, 15.0)))
    with pytest.raises(ValueError, match='max_joint_jerk'):
        JointLimits((0.5, 0.4, 0.25), (2.0, 1.5, 2.0), (20.0, 15.0))
    with pytest.raises(ValueError, match='z_range'):
        make(z_range=(0.1, -0.1))
    assert make(in_position_window=(1e-5,)).config.in_position_window == (1e-5,) * 3
    follower = make()
    verdict = follower.set_limits(JointLimits((0.5, 0.4), (2.0, 1.5), (20.0, 15.0)))
    assert verdict.code == 'OUT_OF_RANGE' and '(3)' in verdict.reason


# --------------------------------------------------------------- the drives
SWITCH, Z_SWITCH = 0.35, 0.08        # m: the sliders' switch edge, the Z slide's
START_3 = (0.38, 0.30, 0.0)          # rho2 starts on its switch (below its edge)
HOME_3 = (0.40, 0.41, 0.05)
OFFSET_3 = (0.0123, -0.0071, 0.0047)
RESOLUTION = 1.0e-7


def _sim3(model='second_order'):
    config = DriveConfig(joint_range=0.8, joint_count=3, z_range=Z_RANGE, model=model,
                         encoder_resolution=RESOLUTION)
    homing = HomingConfig(0.8, HOME_3, z_range=Z_RANGE, z_home_switch_position=Z_SWITCH,
                          start_homed=False, unreferenced_offset=OFFSET_3,
                          home_switch_position=SWITCH, homing_velocity=0.05,
                          homing_acceleration=0.5, homing_jerk=5.0)
    return SimAxes(config, START_3, joint_names=NAMES, homing=homing)


def test_homing_homes_three_drives_the_z_slide_to_its_own_switch():
    sim = _sim3()
    assert np.allclose(sim.feedback().position, np.add(START_3, OFFSET_3), atol=RESOLUTION)
    assert sim.set_command((0.4, 0.4, 0.02), (0.0,) * 3).ok  # unreferenced: taken
    assert sim.home().ok
    assert sim.set_command((0.4, 0.4, 0.02), (0.0,) * 3).code == 'HOMING'  # ignored
    dt = sim.config.integration_step
    true, reported, homed = [sim.position], [sim.feedback().position], [sim.homing.homed]
    while sim.homing.active and sim.time < 30.0:
        sim.advance(sim.time + dt)
        true.append(sim.position)
        reported.append(sim.feedback().position)
        homed.append(sim.homing.homed)
    true, reported, homed = np.array(true), np.array(reported), np.array(homed)
    assert sim.homing.state is DriveHomingState.HOMED
    for axis, edge in enumerate((SWITCH, SWITCH, Z_SWITCH)):
        latch = int(np.argmax(homed[:, axis]))
        assert latch > 0
        before, after = true[latch - 1, axis], true[latch, axis]
        assert min(before, after) <= edge <= max(before, after)
        assert np.abs(reported[latch:, axis] - true[latch:, axis]).max() <= RESOLUTION / 2 + 1e-12
        assert np.allclose(reported[:latch, axis] - true[:latch, axis], OFFSET_3[axis],
                           atol=RESOLUTION)
    # The Z switch is near z_max (0.08 of [-0.1, 0.1]): z searched upwards
    # to it and stayed inside its stroke; the sliders' switch is near rho = 0.
    latch_z = int(np.argmax(homed[:, 2]))
    assert np.all(np.diff(true[:latch_z, 2]) >= -1e-12)
    assert Z_RANGE[0] <= true[:, 2].min() and true[:, 2].max() <= Z_RANGE[1]
    sim.advance(sim.time + 0.5)
    assert np.abs(np.subtract(sim.feedback().position, HOME_3)).max() <= RESOLUTION
    values = dict(sim.status().values)
    assert values[DriveKey.HOMING_STATE] == 'homed'
    assert values[DriveKey.joint(DriveKey.JOINT_HOMED, 'z')] == 'true'
    assert DriveKey.joint(DriveKey.JOINT_POSITION, 'z') in values


def test_the_z_drive_has_its_own_end_stops_and_command_length():
    sim = _sim3(model='ideal')
    sim.homing = type(sim.homing)(HomingConfig(0.8, HOME_3, z_range=Z_RANGE), NAMES)
    assert sim.set_command((0.4, 0.4), (0.0, 0.0)).code == CommonCode.WRONG_LENGTH
    assert sim.set_command((0.4, 0.4, 0.5), (0.0,) * 3, now=sim.time).ok
    sim.advance(sim.time + 0.1)
    assert sim.position[2] == pytest.approx(Z_RANGE[1], abs=1e-12)  # clamped at z_max
    values = dict(sim.status().values)
    assert values[DriveKey.joint(DriveKey.JOINT_COMMAND_CLAMPED, 'z')] == 'true'
    assert values[DriveKey.joint(DriveKey.JOINT_COMMAND_CLAMPED, 'rho1')] == 'false'
    with pytest.raises(SimAxesError, match='joint_names'):  # two names for three drives
        SimAxes(sim.config, START_3)
    # A z below 0 is inside its stroke (rho would not be).
    assert sim.set_command((0.4, 0.4, -0.05), (0.0,) * 3, now=sim.time).ok
    sim.advance(sim.time + 0.1)
    assert sim.position[2] == pytest.approx(-0.05, abs=1e-12)


# ------------------------------------------------------------- over DDS
def test_trajectory_and_sim_axes_nodes_play_three_joints(pkm_nodes):
    # The two runtime nodes with joint_names of three (no ik_node: the
    # setpoint is made here, its joint order shuffled): the Z drive follows,
    # the commands keep every joint's limits, the status reports per joint.
    from builtin_interfaces.msg import Duration
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

    from pkm_control.contract import Topic
    from pkm_control.tools.testing.audit import derivatives

    names = list(NAMES)
    limits = {'max_joint_velocity': list(LIMITS.max_velocity),
              'max_joint_acceleration': list(LIMITS.max_acceleration),
              'max_joint_jerk': list(LIMITS.max_jerk)}
    nodes = pkm_nodes('orthoglide', nodes=('trajectory_node', 'sim_axes_node'), drives='ideal',
                      parameters={'trajectory_node': dict(joint_names=list(names),
                                                         setpoint_source='*', **limits),
                                  'sim_axes_node': {'joint_names': list(names),
                                                    'start_position': [0.5, 0.6, -0.02]}})
    assert nodes.joint_names == NAMES
    recording = nodes.record()
    start = np.array([0.5, 0.6, -0.02])
    assert np.abs(recording.joint_states.latest() - start).max() <= 1e-6
    delta, duration = np.array([0.03, -0.02, 0.08]), 1.0
    knots = np.linspace(0.0, duration, 11)
    p, v, a = minimum_jerk(start, delta, duration, knots)
    order = [2, 0, 1]  # sent as (z, rho1, rho2)
    msg = JointTrajectory(joint_names=[names[i] for i in order])
    for t, pk, vk, ak in zip(knots, p, v, a):
        msg.points.append(JointTrajectoryPoint(
            positions=pk[order].tolist(), velocities=vk[order].tolist(),
            accelerations=ak[order].tolist(),
            time_from_start=Duration(sec=int(t), nanosec=int(round((t % 1.0) * 1e9)))))
    marks = recording.marks()
    nodes.client.publisher(JointTrajectory, Topic.JOINT_SETPOINTS).publish(msg)
    status = recording.trajectory_status
    nodes.wait(lambda: status.last().get(Key.SETPOINTS_ACCEPTED, 0) >= 1
               and status.last().get(Key.IN_POSITION) is True, 10.0, 'in position')
    last = status.last()
    assert last[Key.JOINT_NAMES] == 'rho1 rho2 z'
    assert last[Key.IN_POSITION_JOINTS] == '1 1 1'
    end = recording.joint_states.latest()
    assert np.abs(end - (start + delta)).max() <= 1e-6, end - (start + delta)
    commands = recording.joint_commands.samples(marks['joint_commands'])
    assert commands.positions.shape[1] == 3
    for rates, bound in zip(derivatives(commands.stamps, commands.positions),
                            (LIMITS.max_velocity, LIMITS.max_acceleration, LIMITS.max_jerk)):
        assert (np.abs(rates).max(axis=0) <= np.asarray(bound) * (1.0 + 1e-6)).all()
    # The Z drive reports its own position (a periodic status: the next one).
    z_key = DriveKey.joint(DriveKey.JOINT_POSITION, 'z')
    nodes.wait(lambda: abs(recording.sim_axes_status.last().get(z_key, 0.0) - 0.06) <= 1e-6,
               2.0, 'sim_axes_status z_position at the end')


def test_a_motion_whose_first_cycle_is_a_hair_into_its_jerk_ramp_is_not_beyond_the_limits():
    # Found in a node test: a program's motion faulted BEYOND_LIMITS at its
    # first cycle, which came 0.32 ms of path time into a rest-to-rest
    # setpoint (1e-11 m, 1e-7 m/s from rest): this Ruckig build's time
    # synchronisation planned 2.38 ms for a step each joint makes in one
    # period.  The numbers are the fault's own (trajectory_node's log).
    limits = JointLimits((0.5, 0.5, 0.25), (2.0, 2.0, 2.0), (20.0, 20.0, 20.0))
    start = np.array([0.5037517912203957, 0.5037517912204084, 0.0])
    tau = 3.2117633176497834e-4  # path time of the first cycle (s)
    at_tau = np.array([0.5037517912284986, 0.5037517911956396, -1.0253757973039997e-12])
    duration, knots = 1.0, 200
    # Smoothstep 10-15-6 starts as 10 (t/T)^3: its delta from the first sample.
    delta = (at_tau - start) * duration ** 3 / (10.0 * tau ** 3)
    s = np.linspace(0.0, 1.0, knots + 1)[:, None]
    positions = start + delta * (10 * s ** 3 - 15 * s ** 4 + 6 * s ** 5)
    velocities = delta * (30 * s ** 2 - 60 * s ** 3 + 30 * s ** 4) / duration
    accelerations = delta * (60 * s - 180 * s ** 2 + 120 * s ** 3) / duration ** 2
    follower = make(limits=limits)
    now = 1.0
    assert follower.feedback(now, NAMES, list(start), [0.0] * 3, stamp=now).ok
    follower.tick(now)
    # Stamped (ik_node stamps a motion's start: after a dwell, P later) to
    # start tau before the next cycle of the grid.
    verdict = follower.submit(now, NAMES, list(s[:, 0] * duration), positions.tolist(),
                              velocities.tolist(), start_time=now + PERIOD - tau,
                              accelerations=accelerations.tolist())
    assert verdict.ok, verdict
    follower.complete()
    commands = []
    t = now
    while t < now + duration + 0.5:
        t += PERIOD
        command = follower.tick(t)
        assert not follower.fault_code, follower.last_fault
        if command is not None:
            commands.append(command)
            follower.feedback(t, NAMES, command.position, command.velocity, stamp=command.time)
    assert np.allclose(commands[-1].position, start + delta, atol=1e-9)


def test_the_last_cycle_of_a_motion_a_hair_from_its_end_is_not_beyond_the_limits():
    # Found in the node test above: the last cycle of a minimum-jerk move
    # came 59 us of path time before its end at rest (3e-9 m/s, 1e-13 m
    # from it) and Ruckig planned 2.57 ms for that step: BEYOND_LIMITS.
    # Every phase of the control grid against the move, 40 of them.
    start, delta, duration = np.array(START), np.array([0.03, -0.02, 0.08]), 1.0
    knots = np.linspace(0.0, duration, 11)
    p, v, a = minimum_jerk(start, delta, duration, knots)
    for k in range(40):
        follower = make()
        now = 1.0
        assert follower.feedback(now, NAMES, list(start), [0.0] * 3, stamp=now).ok
        follower.tick(now)
        assert follower.submit(now, NAMES, knots.tolist(), p.tolist(), v.tolist(),
                               start_time=now + PERIOD * (1.0 + k / 40.0),
                               accelerations=a.tolist()).ok
        follower.complete()
        t, commands = now, []
        while t < now + duration + 0.1:
            t += PERIOD
            command = follower.tick(t)
            assert not follower.fault_code, (k, follower.last_fault)
            commands.append(command)
            follower.feedback(t, NAMES, command.position, command.velocity, stamp=command.time)
        assert np.abs(np.array(commands[-1].position) - (start + delta)).max() <= 1e-12
        assert_within_limits(commands)


def test_the_quintic_step_joins_the_two_states_and_its_bound_refuses_a_step_beyond():
    from pkm_control.runtime.stream import quintic_step_within
    rng = np.random.default_rng(7)
    dt = PERIOD
    limits = (list(LIMITS.max_velocity), list(LIMITS.max_acceleration), list(LIMITS.max_jerk))
    # A reference one period along a feasible jerk: inside.
    state = ([0.5, 0.6, 0.0], [0.1, -0.1, 0.05], [0.5, -0.3, 0.2])
    j = np.array([5.0, -4.0, 3.0])
    p0, v0, a0 = (np.array(x) for x in state)
    ahead = (p0 + v0 * dt + a0 * dt ** 2 / 2 + j * dt ** 3 / 6, v0 + a0 * dt + j * dt ** 2 / 2,
             a0 + j * dt)
    assert quintic_step_within(state, ahead, dt, limits)
    # 10 times the jerk limit of rho2 for one period: refused.
    j_far = np.array([0.0, -10.0 * LIMITS.max_jerk[1], 0.0])
    far = (p0 + v0 * dt + a0 * dt ** 2 / 2 + j_far * dt ** 3 / 6,
           v0 + a0 * dt + j_far * dt ** 2 / 2, a0 + j_far * dt)
    assert not quintic_step_within(state, far, dt, limits)
    # The bound is a bound: dense samples of a random step's quintic (its
    # coefficients solved here as a linear system) never exceed it.
    for _ in range(20):
        s0, s1 = rng.normal(size=(2, 3)) * [1e-3, 1e-2, 1.0]
        t = np.array([[1, 0, 0, 0, 0, 0], [0, 1, 0, 0, 0, 0], [0, 0, 2, 0, 0, 0],
                      [1, dt, dt ** 2, dt ** 3, dt ** 4, dt ** 5],
                      [0, 1, 2 * dt, 3 * dt ** 2, 4 * dt ** 3, 5 * dt ** 4],
                      [0, 0, 2, 6 * dt, 12 * dt ** 2, 20 * dt ** 3]])
        c = np.linalg.solve(t, [0.0, s0[1], s0[2], s1[0], s1[1], s1[2]])
        u = np.linspace(0.0, dt, 201)
        jerk = np.abs(6 * c[3] + 24 * c[4] * u + 60 * c[5] * u ** 2).max()
        for scale in (0.99, 1.01):
            ok = quintic_step_within(([0.0], [s0[1]], [s0[2]]), ([s1[0]], [s1[1]], [s1[2]]), dt,
                                     ([1e9], [1e9], [jerk * scale]))
            assert ok is False or scale > 1.0


def test_a_check_plan_a_hair_longer_than_the_period_passes_and_a_longer_one_does_not():
    # Seen in the biglide2 demo (its feed limited by a slider's jerk): the
    # limit check's plan came out 2.000003 ms for a 2 ms step mid-motion and
    # the motion faulted BEYOND_LIMITS.  Here slider 1 at a steady 0.3 m/s is
    # asked for 1e-5 of a period's travel more than the period gives (6 nm):
    # 20 m/s^3 makes ~5 nm in 2 ms, so Ruckig plans 1.6e-6 of a period longer
    # and lands 1e-9 m from the reference.  Asked for 2e-4 more (120 nm, a
    # plan 1.9e-4 longer), the step is beyond the limits.
    from pkm_control.runtime.codes import FollowerCode
    from pkm_control.runtime.stream import CommandStream
    config = FollowerConfig(joint_range=DRHO, limits=LIMITS, control_period=PERIOD,
                            joint_names=NAMES, geometry=GEOMETRY, z_range=Z_RANGE)
    p0, v0 = np.array([0.5, 0.6, 0.0]), np.array([0.3, 0.1, 0.0])

    def step_with(extra):
        ahead = p0 + v0 * PERIOD
        ahead[0] += v0[0] * PERIOD * extra
        stream = CommandStream(config)
        stream.seed(list(p0), list(v0), LIMITS)
        stream.start_playing()
        return stream.step((tuple(ahead), tuple(v0), (0.0, 0.0, 0.0)), config)[1]

    assert step_with(1e-5) is None
    fault = step_with(2e-4)
    assert fault is not None and fault.code is FollowerCode.BEYOND_LIMITS, fault
    # The reason carries the whole state of both ends (accelerations too): a
    # fault seen in a node can be replayed from its log.
    assert fault.reason.count('m/s^2') == 2, fault.reason
