"""The guard as a library: one test per code, the dense check, the timing facts.

Machines are built by hand (the brief's orthoglide with L = 1.06 m and a
work area picked inside its workspace, the paper's biglide2 with L = 1,
and a custom biglide-like machine for the kinematic backstops), so these
tests do not depend on the design module.  Expected indices come from the
documented sampling rule (sample 0 is the start; segment k adds
ceil(length / sample_spacing) equally spaced samples ending at its pose),
recomputed here, and expected violations from the kinematics core.
"""

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from pkm_control import kinematics as kin
from pkm_control.guard import (CODE_DESCRIPTIONS, Code, Guard, GuardConfig, Verdict,
                               resolve_frame)
from pkm_control.kinematics import Geometry, PointStatus, WorkArea
from pkm_control.machine import Machine

SQRT = math.sqrt

# The brief's orthoglide: Table 1 proportions with L = 1.06 m.
ORTHO_GEOMETRY = Geometry(math.pi / 4, 3 * math.pi / 4, 10 / SQRT(26) * 1.06, 1.06,
                          4 / SQRT(13) * 1.06)
_centre, _ = kin.direct_kinematics(ORTHO_GEOMETRY, [ORTHO_GEOMETRY.joint_range / 2] * 2)
# A 0.6 m square along the rails around the middle of the joint box.
ORTHO = Machine('orthoglide-test', ORTHO_GEOMETRY,
                WorkArea(tuple(_centre), math.pi / 4, 0.6, 0.6), 1 / 3, 3.0)
# The same geometry with a work area far larger than its workspace, so that
# the kinematic checks, not the rectangle, decide.
ORTHO_OPEN = Machine('orthoglide-open', ORTHO_GEOMETRY,
                     WorkArea((1.0, 1.0), 0.0, 6.0, 6.0), 1 / 3, 3.0)
# The paper's biglide2 (KINEMATICS.md, L = 1): lambda1 = 3 along rho1 = rho2.
BIGLIDE2 = Machine('biglide2-test',
                   Geometry(math.pi / 2, math.pi / 2, 2 / SQRT(19), 1.0, 0.52924),
                   WorkArea((0.2, 1.2), 0.0, 3.0, 3.0), 1 / 3, 3.0)
# Collinear rails along x, tool below them, rails long enough that the
# sliders stay in range right up to the rail line and down to depth L.
BIGLIDE_WIDE = Machine('biglide-wide',
                       Geometry(0.0, math.pi, 2.2, 1.0, 1.0, assembly_mode=-1),
                       WorkArea((1.1, 0.0), 0.0, 4.0, 4.0), 1 / 3, 3.0)
# Only the kinematic backstops: no margins, lambda bounds out of the way.
BACKSTOP = dict(lambda_min=1e-3, lambda_max=1e3, parallel_margin=0.0, serial_margin=0.0)


def grid(start, vertices, spacing):
    """Check samples by the documented rule: (points, segment of each)."""
    points, segments = [np.asarray(start, float)], [0]
    current = np.asarray(start, float)
    for k, vertex in enumerate(np.asarray(vertices, float)):
        n = max(1, math.ceil(math.dist(current, vertex) / spacing))
        for j in range(1, n + 1):
            points.append(current + (j / n) * (vertex - current))
            segments.append(k)
        current = vertex
    return np.array(points), np.array(segments)


def first_failing(machine, points, predicate):
    """Index of the first grid point where predicate(evaluation) is True."""
    ev = kin.evaluate(machine.geometry, machine.work_area.to_base(points))
    bad = np.flatnonzero(predicate(ev))
    assert len(bad), 'the test path never violates the bound'
    return int(bad[0]), ev


def workpiece(machine, joints, allowed=(PointStatus.OK,)):
    """Tool point in {w} for slider positions (DK)."""
    point, status = kin.direct_kinematics(machine.geometry, np.asarray(joints, float))
    assert status in allowed
    return machine.work_area.to_workpiece(point)


def assert_offence(verdict, code, index, segment, point):
    assert verdict.code == code, verdict.reason
    assert not verdict.accepted and verdict.trajectory is None
    assert verdict.index == index, verdict.reason
    assert verdict.segment == segment
    assert verdict.x == pytest.approx(point[0], abs=1e-12)
    assert verdict.y == pytest.approx(point[1], abs=1e-12)
    assert f'sample {index}' in verdict.reason


def assert_gap(value, bound, at_least=2e-5):
    """The sample before the crossing is clearly inside (so the raw sample decides)."""
    assert abs(value - bound) > at_least


# ---------------------------------------------------------------- input codes

def test_every_code_has_a_description_and_stable_upper_snake_value():
    for code in Code:
        assert code.value == code.name and code.value.isupper()
        assert CODE_DESCRIPTIONS[code]


def test_missing_coordinate():
    guard = Guard(ORTHO, GuardConfig())
    verdict = guard.plan_path([0.3, 0.3], [[0.1, 0.1], [0.2]])
    assert verdict.code == Code.MISSING_COORDINATE and verdict.index == -1
    assert 'pose' in verdict.reason
    assert guard.plan_target([0.3, 0.3], None).code == Code.MISSING_COORDINATE
    assert guard.plan_target([0.3], [0.2, 0.2]).code == Code.MISSING_COORDINATE
    assert guard.plan_path([0.3, 0.3], [[0.1, 0.1, 0.0]]).code == Code.MISSING_COORDINATE


def test_non_finite_pose_names_the_pose():
    guard = Guard(ORTHO, GuardConfig())
    verdict = guard.plan_path([0.3, 0.3], [[0.1, 0.1], [0.2, 0.2], [math.nan, 0.2]])
    assert verdict.code == Code.NON_FINITE
    assert verdict.segment == 2 and verdict.index == -1
    assert 'pose 2' in verdict.reason
    assert math.isnan(verdict.x) and verdict.y == 0.2
    verdict = guard.plan_target([0.3, 0.3], [0.1, math.inf])
    assert verdict.code == Code.NON_FINITE and verdict.segment == 0
    start = guard.plan_target([math.nan, 0.3], [0.1, 0.1])
    assert start.code == Code.NON_FINITE and start.index == 0 and 'start' in start.reason


def test_unknown_frame_and_base_frame_conversion():
    area = ORTHO.work_area
    points = np.array([[0.1, 0.2], [0.3, 0.4]])
    same, verdict = resolve_frame(points, '', 'workpiece', 'pkm_base', area)
    assert verdict is None and np.array_equal(same, points)
    same, verdict = resolve_frame(points, 'workpiece', 'workpiece', 'pkm_base', area)
    assert verdict is None and np.array_equal(same, points)
    base = area.to_base(points)
    back, verdict = resolve_frame(base, 'pkm_base', 'workpiece', 'pkm_base', area)
    assert verdict is None and np.allclose(back, points, atol=1e-12)
    none, verdict = resolve_frame(points, 'map', 'workpiece', 'pkm_base', area)
    assert none is None and verdict.code == Code.UNKNOWN_FRAME
    assert "'map'" in verdict.reason and "'workpiece'" in verdict.reason


def test_empty_path():
    verdict = Guard(ORTHO, GuardConfig()).plan_path([0.3, 0.3], [])
    assert verdict.code == Code.EMPTY_PATH and verdict.index == -1


def test_degenerate_path_and_duplicate_vertices():
    guard = Guard(ORTHO, GuardConfig())
    verdict = guard.plan_path([0.3, 0.3], [[0.3, 0.3], [0.3, 0.3 + 1e-13]])
    assert verdict.code == Code.DEGENERATE_PATH
    assert guard.plan_target([0.3, 0.3], [0.3, 0.3]).code == Code.DEGENERATE_PATH
    # Repeated vertices inside a real path are dropped, not rejected; the
    # segment numbers still name the given poses.
    verdict = guard.plan_path([0.3, 0.3], [[0.3, 0.3], [0.4, 0.3], [0.4, 0.3], [0.4, 0.4]])
    assert verdict.accepted, verdict.reason
    assert set(verdict.trajectory.segments) == {1, 3}


@pytest.mark.parametrize('feed', [0.0, -0.1, math.nan, math.inf])
def test_invalid_feed_rate(feed):
    verdict = Guard(ORTHO, GuardConfig()).plan_target([0.3, 0.3], [0.4, 0.4], feed_rate=feed)
    assert verdict.code == Code.INVALID_FEED_RATE
    assert 'feed_rate' in verdict.reason and '> 0' in verdict.reason


def test_too_many_samples():
    guard = Guard(ORTHO, GuardConfig(max_samples=100))
    verdict = guard.plan_target([0.1, 0.1], [0.5, 0.1])  # 400 samples at 1 mm
    assert verdict.code == Code.TOO_MANY_SAMPLES and 'max_samples 100' in verdict.reason
    guard = Guard(ORTHO, GuardConfig(max_setpoints=10))
    verdict = guard.plan_path([0.1, 0.1], [[0.5, 0.1], [0.5, 0.5], [0.1, 0.5]])
    assert verdict.code == Code.TOO_MANY_SAMPLES and 'max_setpoints 10' in verdict.reason


def test_timing_failed_is_a_value():
    # Ruckig refuses a feed this small; the guard turns it into a verdict.
    verdict = Guard(ORTHO, GuardConfig()).plan_target([0.3, 0.3], [0.4, 0.4], feed_rate=1e-300)
    assert verdict.code == Code.TIMING_FAILED and 'Ruckig' in verdict.reason


def test_config_errors_name_the_field_and_bound():
    with pytest.raises(ValueError, match=r'lambda_min .* must be < lambda_max'):
        GuardConfig(lambda_min=3.0, lambda_max=2.0)
    with pytest.raises(ValueError, match=r'sample_spacing must be a finite number > 0'):
        GuardConfig(sample_spacing=0.0)
    with pytest.raises(ValueError, match=r'serial_margin must be in \[0, 1\)'):
        GuardConfig(serial_margin=1.5)
    with pytest.raises(ValueError, match=r'max_joint_jerk must be two finite values > 0'):
        GuardConfig(max_joint_jerk=(1.0, -1.0))
    assert GuardConfig(feed_rate=1).feed_rate == 1.0


# -------------------------------------------------------------- sample codes

def test_outside_work_area():
    config = GuardConfig()
    start, target = [0.3, 0.3], [0.75, 0.42]
    points, _ = grid(start, [target], config.sample_spacing)
    index = int(np.flatnonzero(points[:, 0] > ORTHO.work_area.width)[0])
    verdict = Guard(ORTHO, config).plan_target(start, target)
    assert_offence(verdict, Code.OUTSIDE_WORK_AREA, index, 0, points[index])
    assert verdict.request == 'tool_target'
    # Measures cover the samples up to the offending one.
    ev = kin.evaluate(ORTHO.geometry, ORTHO.work_area.to_base(points[:index + 1]))
    assert verdict.lambda_max_seen == pytest.approx(ev.lambda1.max())
    assert verdict.serial_distance_min == pytest.approx(ev.serial_distance.min())


def test_start_outside_the_work_area_is_sample_zero():
    verdict = Guard(ORTHO, GuardConfig()).plan_target([-0.01, 0.3], [0.3, 0.3])
    assert_offence(verdict, Code.OUTSIDE_WORK_AREA, 0, 0, [-0.01, 0.3])
    assert 'start of the motion' in verdict.reason


def test_no_ik_solution():
    # Straight down below the middle of the rails: beyond depth L there is
    # no IK.  The last step (0.2 m) is shorter than the spacing (0.25 m), so
    # the sample after p1 is p2, and p1 is far enough from the serial
    # singularity to be certified over half a step.
    machine = BIGLIDE_WIDE
    config = GuardConfig(sample_spacing=0.25, **BACKSTOP)
    to_w = machine.work_area.to_workpiece
    start, p1, p2 = to_w([1.1, -0.5]), to_w([1.1, -0.85]), to_w([1.1, -1.05])
    assert kin.evaluate(machine.geometry, [[1.1, -0.85]]).status[0] == PointStatus.OK
    # Independent fact: p2 is farther than L from the rail line y = 0.
    assert abs(-1.05) > machine.geometry.strut_length
    points, _ = grid(start, [p1, p2], config.sample_spacing)
    assert len(points) == 4
    verdict = Guard(machine, config).plan_path(start, [p1, p2])
    assert_offence(verdict, Code.NO_IK_SOLUTION, 3, 1, p2)


def test_outside_joint_range():
    machine = ORTHO_OPEN
    config = GuardConfig(**BACKSTOP)
    drho = machine.geometry.joint_range
    start = workpiece(machine, [0.5 * drho, 0.5 * drho])
    target = workpiece(machine, [1.3 * drho, 0.6 * drho],
                       allowed=(PointStatus.OUTSIDE_JOINT_RANGE,))
    points, _ = grid(start, [target], config.sample_spacing)
    index, ev = first_failing(machine, points, lambda ev: (ev.joints > drho).any(axis=1))
    assert_gap(ev.joints[index - 1].max(), drho)
    verdict = Guard(machine, config).plan_target(start, target)
    assert_offence(verdict, Code.OUTSIDE_JOINT_RANGE, index, 0, points[index])
    assert f'{drho:.6f}' in verdict.reason


def test_other_assembly_mode():
    # Up through the rail line: above it the same sliders reach the tool in
    # the other assembly mode.  One 0.31 m step with spacing 0.35 m jumps
    # over the parallel singularity on the line.
    machine = BIGLIDE_WIDE
    config = GuardConfig(sample_spacing=0.35, **BACKSTOP)
    to_w = machine.work_area.to_workpiece
    depth = math.sin(math.radians(15.0))
    start, p1, p2 = to_w([1.1, -0.5]), to_w([1.1, -depth]), to_w([1.1, 0.05])
    joints, status = kin.inverse_kinematics(machine.geometry, [1.1, 0.05])
    c, d = kin.slider_positions(machine.geometry, joints)
    sign = np.sign((d - c)[0] * (0.05 - c[1]) - (d - c)[1] * (1.1 - c[0]))
    assert sign == -machine.geometry.assembly_mode
    assert ((joints >= 0) & (joints <= machine.geometry.joint_range)).all()
    verdict = Guard(machine, config).plan_path(start, [p1, p2])
    assert_offence(verdict, Code.OTHER_ASSEMBLY_MODE, 2, 1, p2)


@pytest.mark.parametrize('code, changes, target, predicate, measure, bound', [
    (Code.NEAR_SERIAL_SINGULARITY, dict(serial_margin=0.95), [0.56, 0.55],
     lambda ev, b: ev.serial_distance < b, lambda ev: ev.serial_distance, 0.95),
    (Code.NEAR_PARALLEL_SINGULARITY, dict(parallel_margin=0.9), [0.55, 0.55],
     lambda ev, b: ev.parallel_distance < b, lambda ev: ev.parallel_distance, 0.9),
    (Code.LAMBDA_ABOVE_MAX, dict(lambda_max=1.5), [0.55, 0.55],
     lambda ev, b: ev.lambda1 > b, lambda ev: ev.lambda1, 1.5),
    (Code.LAMBDA_BELOW_MIN, dict(lambda_min=0.75), [0.55, 0.55],
     lambda ev, b: ev.lambda2 < b, lambda ev: ev.lambda2, 0.75),
])
def test_margin_and_lambda_codes(code, changes, target, predicate, measure, bound):
    config = GuardConfig(**changes)
    start = [0.3, 0.3]
    # A two-segment path: the first segment is clean, the second crosses.
    first = [0.3, 0.35]
    points, segments = grid(start, [first, target], config.sample_spacing)
    index, ev = first_failing(ORTHO, points, lambda ev: predicate(ev, bound))
    assert segments[index] == 1
    assert_gap(measure(ev)[index - 1], bound)
    verdict = Guard(ORTHO, config).plan_path(start, [first, target])
    assert_offence(verdict, code, index, 1, points[index])
    assert str(bound) in verdict.reason


def test_a_lambda_bound_crossed_between_admissible_vertices_is_found():
    # biglide2: lambda1 = 3 where rho1 = rho2, far less at these two ends.
    machine = BIGLIDE2
    a = workpiece(machine, [0.52920418, 0.1146573])
    b = workpiece(machine, [0.09551911, 0.48511654])
    ends = kin.evaluate(machine.geometry, machine.work_area.to_base([a, b]))
    assert (ends.status == PointStatus.OK).all() and ends.lambda1.max() < 1.8
    middle = kin.evaluate(machine.geometry, machine.work_area.to_base([(a + b) / 2]))
    assert middle.lambda1[0] > 2.9
    # On the regular grid ...
    config = GuardConfig(lambda_max=2.5)
    points, _ = grid(a, [b], config.sample_spacing)
    index, _ = first_failing(machine, points, lambda ev: ev.lambda1 > 2.5)
    verdict = Guard(machine, config).plan_target(a, b)
    assert_offence(verdict, Code.LAMBDA_ABOVE_MAX, index, 0, points[index])
    assert 0 < index < len(points) - 1
    # ... and with a spacing longer than the segment (only the two ends are
    # grid samples): the certification refines the interval and finds it.
    coarse = Guard(machine, GuardConfig(lambda_max=2.5, sample_spacing=10.0)).plan_target(a, b)
    assert coarse.code == Code.LAMBDA_ABOVE_MAX and coarse.index == 1
    found = kin.evaluate(machine.geometry, machine.work_area.to_base([[coarse.x, coarse.y]]))
    assert found.lambda1[0] > 2.5
    # The point lies strictly between the two ends, on the segment.
    along = np.dot([coarse.x, coarse.y] - a, b - a) / np.dot(b - a, b - a)
    assert 0.0 < along < 1.0
    offset = np.array([coarse.x, coarse.y]) - a
    assert abs((b - a)[0] * offset[1] - (b - a)[1] * offset[0]) < 1e-12


def test_grazing_the_bound_is_rejected_as_not_certified():
    # The same segment with the paper's lambda_max = 3: it peaks 2e-5 below
    # the bound, closer than the chord tolerance allows to certify.
    machine = BIGLIDE2
    a = workpiece(machine, [0.52920418, 0.1146573])
    b = workpiece(machine, [0.09551911, 0.48511654])
    dense = np.linspace(0, 1, 20001)[:, None] * (b - a) + a
    ev = kin.evaluate(machine.geometry, machine.work_area.to_base(dense))
    assert 2.9999 < ev.lambda1.max() < 3.0
    verdict = Guard(machine, GuardConfig()).plan_target(a, b)
    assert verdict.code == Code.LAMBDA_ABOVE_MAX
    assert 'could exceed lambda_max' in verdict.reason
    # With headroom the same motion is admitted.
    assert Guard(machine, GuardConfig(lambda_max=3.01)).plan_target(a, b).accepted


# ------------------------------------------------------------ admitted motion

def hermite(samples, per_interval=20):
    """Cubic Hermite interpolation of the setpoints, as the trajectory node does."""
    t, q, v = samples.times, samples.positions, samples.velocities
    f = np.linspace(0.0, 1.0, per_interval + 1)[:-1]
    h00, h10 = 2 * f**3 - 3 * f**2 + 1, f**3 - 2 * f**2 + f
    h01, h11 = -2 * f**3 + 3 * f**2, f**3 - f**2
    dt = np.diff(t)[:, None, None]
    out = (h00[None, :, None] * q[:-1, None] + h10[None, :, None] * dt * v[:-1, None]
           + h01[None, :, None] * q[1:, None] + h11[None, :, None] * dt * v[1:, None])
    return np.vstack([out.reshape(-1, 2), q[-1:]])


def distance_to_polyline(points, polyline):
    best = np.full(len(points), np.inf)
    for a, b in zip(polyline[:-1], polyline[1:]):
        d = b - a
        s = np.clip(((points - a) @ d) / max(d @ d, 1e-300), 0.0, 1.0)
        best = np.minimum(best, np.linalg.norm(points - (a + s[:, None] * d), axis=1))
    return best


def test_admitted_path_starts_ends_and_stops_at_the_vertices():
    machine = ORTHO
    start = np.array([0.1, 0.1])
    poses = np.array([[0.5, 0.1], [0.5, 0.5], [0.1, 0.5]])
    verdict = Guard(machine, GuardConfig()).plan_path(start, poses)
    assert verdict.accepted and verdict.code == Code.OK, verdict.reason
    traj = verdict.trajectory
    assert traj.times[0] == 0.0 and (np.diff(traj.times) > 0).all()
    assert verdict.duration == traj.times[-1]
    assert verdict.path_length == pytest.approx(1.2)
    base = machine.work_area.to_base
    ik = lambda p: kin.inverse_kinematics(machine.geometry, base(p))[0]  # noqa: E731
    assert np.allclose(traj.positions[0], ik(start), atol=1e-12)
    for pose in poses:  # a setpoint at every vertex, at rest
        hit = np.flatnonzero(np.linalg.norm(traj.tool_points - pose, axis=1) < 1e-12)
        assert len(hit) == 1
        assert np.allclose(traj.positions[hit[0]], ik(pose), atol=1e-12)
        assert np.abs(traj.velocities[hit[0]]).max() < 1e-12
    # Setpoints are where IK says for their tool points.
    assert np.allclose(traj.positions, ik(traj.tool_points), atol=1e-12)
    contract = verdict.key_values()
    assert contract['verdict'] == 'accepted' and contract['code'] == 'OK'
    assert contract['request'] == 'tool_path' and contract['feed_limited'] == 'false'
    assert float(contract['duration']) == verdict.duration


def test_joint_velocities_are_inverse_jacobian_times_tool_velocity():
    machine = ORTHO
    start, target = np.array([0.1, 0.2]), np.array([0.5, 0.45])
    traj = Guard(machine, GuardConfig()).plan_target(start, target).trajectory
    base = machine.work_area.to_base(traj.tool_points)
    jac = kin.jacobian(machine.geometry, base, traj.positions)
    tool_velocity_b = np.einsum('nij,nj->ni', jac, traj.velocities)
    tool_velocity_w = tool_velocity_b @ machine.work_area.rotation
    direction = (target - start) / np.linalg.norm(target - start)
    cross = tool_velocity_w[:, 0] * direction[1] - tool_velocity_w[:, 1] * direction[0]
    assert np.abs(cross).max() < 1e-12
    assert (tool_velocity_w @ direction >= -1e-12).all()
    assert (tool_velocity_w @ direction).max() <= GuardConfig().feed_rate * (1 + 1e-9)


def test_interpolated_setpoints_stay_within_the_chord_tolerance():
    machine = ORTHO
    start = np.array([0.05, 0.55])
    poses = np.array([[0.55, 0.05], [0.55, 0.55], [0.3, 0.2]])
    for tolerance in (1e-6, 1e-4):
        config = GuardConfig(chord_tolerance=tolerance, feed_rate=0.3)
        verdict = Guard(machine, config).plan_path(start, poses)
        assert verdict.accepted, verdict.reason
        joints = hermite(verdict.trajectory)
        tool_b, status = kin.direct_kinematics(machine.geometry, joints)
        assert (status == PointStatus.OK).all()
        tool_w = machine.work_area.to_workpiece(tool_b)
        polyline = np.vstack([start, poses])
        assert distance_to_polyline(tool_w, polyline).max() <= tolerance
        assert verdict.chord_error_max <= tolerance


@pytest.mark.parametrize('limit_name, limits', [
    ('max_joint_velocity', dict(max_joint_velocity=(0.02, 0.5))),
    ('max_joint_acceleration', dict(max_joint_acceleration=(0.05, 0.05))),
    ('max_joint_jerk', dict(max_joint_jerk=(0.2, 0.2))),
])
def test_feed_is_limited_by_the_joint_limits(limit_name, limits):
    machine = ORTHO
    start, target = np.array([0.1, 0.1]), np.array([0.5, 0.4])
    free = Guard(machine, GuardConfig(feed_rate=0.2)).plan_target(start, target)
    assert free.accepted and not free.feed_limited
    config = GuardConfig(feed_rate=0.2, **limits)
    verdict = Guard(machine, config).plan_target(start, target)
    assert verdict.accepted and verdict.feed_limited, verdict.reason
    assert verdict.limiting.startswith(limit_name)
    assert 'feed limited by ' + limit_name in verdict.reason
    assert verdict.feed_rate < verdict.feed_rate_requested == 0.2
    assert verdict.duration > free.duration
    traj = verdict.trajectory
    vmax = np.array(config.max_joint_velocity)
    amax = np.array(config.max_joint_acceleration)
    jmax = np.array(config.max_joint_jerk)
    assert (np.abs(traj.velocities) <= vmax).all()
    assert (np.abs(traj.accelerations) <= amax).all()
    dt = np.diff(traj.times)[:, None]
    # Mean-value facts: a difference quotient never exceeds the bound on the rate.
    assert (np.abs(np.diff(traj.velocities, axis=0)) / dt <= amax * (1 + 1e-9)).all()
    assert (np.abs(np.diff(traj.accelerations, axis=0)) / dt <= jmax * (1 + 1e-9)).all()
    assert verdict.key_values()['feed_limited'] == 'true'


def test_path_derivatives_match_finite_differences_of_ik():
    guard = Guard(ORTHO, GuardConfig())
    area = ORTHO.work_area
    start, direction = np.array([0.2, 0.1]), np.array([0.6, 0.8])
    s = np.linspace(0.0, 0.4, 4001)
    points = start + s[:, None] * direction
    rho, d1, d2, d3 = guard._path_derivatives(points, direction)
    ik = kin.inverse_kinematics(ORTHO.geometry, area.to_base(points))[0]
    assert np.allclose(rho, ik, atol=1e-12)
    h = s[1] - s[0]
    assert np.allclose(np.gradient(ik, h, axis=0)[2:-2], d1[2:-2], atol=1e-6)
    assert np.allclose(np.gradient(d1, h, axis=0)[2:-2], d2[2:-2], atol=1e-5)
    assert np.allclose(np.gradient(d2, h, axis=0)[2:-2], d3[2:-2], atol=1e-4)


def test_certification_bounds_hold_along_random_lines():
    """The rate bounds of the module docstring, checked numerically."""
    rng = np.random.default_rng(7)
    geom = ORTHO_GEOMETRY
    length = geom.strut_length
    box = rng.uniform(0.0, geom.joint_range, size=(400, 2))
    starts, _ = kin.direct_kinematics(geom, box)
    angles = rng.uniform(0.0, 2 * math.pi, 400)
    sigma = np.linspace(0.0, 0.05, 201)
    checked = 0
    for p0, angle in zip(starts, angles):
        line = p0 + sigma[:, None] * np.array([math.cos(angle), math.sin(angle)])
        ev = kin.evaluate(geom, line)
        valid = np.flatnonzero(ev.status != PointStatus.OK)
        stop = valid[0] if len(valid) else len(sigma)
        if stop < 3:
            continue
        ev = kin.Evaluation(*(field[:stop] for field in ev))
        sg = sigma[:stop]
        c0 = ev.serial_distance[0]
        c_lo_sq = c0 ** 2 - 2 * sg / length
        ok = c_lo_sq > 0
        c_lo = np.sqrt(np.where(ok, c_lo_sq, np.nan))
        assert (ev.serial_distance[ok] ** 2 >= c_lo_sq[ok] - 1e-12).all()
        drop = c0 - c_lo[ok]
        assert (ev.parallel_distance[0] - ev.parallel_distance[ok] <= 2 * drop + 1e-12).all()
        assert (np.abs(ev.joints[ok] - ev.joints[0]).max(axis=1) <= length * drop + 1e-12).all()
        # Second order: within h^2 / (8 L c_lo^3) of the chord between two samples.
        h = sg[ok][-1]
        c_h = math.sqrt(max(c0 ** 2 - 2 * h / length, 0.0))
        if c_h > 0:
            chord = ev.joints[0] + np.outer(sg[ok] / h, ev.joints[ok][-1] - ev.joints[0])
            bump = h * h / (8 * length * c_h ** 3)
            assert (np.abs(ev.joints[ok] - chord).max() <= bump + 1e-12)
        dmu = SQRT(2) * (1 / c_lo[ok] - 1 / c0)
        assert (np.abs(1 / ev.lambda1[ok] - 1 / ev.lambda1[0]) <= dmu + 1e-12).all()
        assert (np.abs(1 / ev.lambda2[ok] - 1 / ev.lambda2[0]) <= dmu + 1e-12).all()
        checked += 1
    assert checked > 300


# ------------------------------------------------------------- property test

MACHINES = {
    'orthoglide': (ORTHO, dict()),
    'biglide2': (BIGLIDE2, dict(lambda_max=3.01)),
}


@st.composite
def motions(draw):
    """A machine, a configuration and a random polyline.

    Points are drawn mostly over the work area (orthoglide), or as DK of
    joints mostly over the joint box (biglide2, whose work area is larger
    than its workspace), sometimes a little beyond, so that admissions and
    every kind of rejection occur.  Bounds are drawn so that they bind
    inside the workspace, and spacings as coarse as 2 m leave only the
    vertices as grid samples: then only the certification between samples
    keeps the admitted motion inside the bounds.
    """
    name = draw(st.sampled_from(sorted(MACHINES)))
    machine, base = MACHINES[name]
    area = machine.work_area
    unit = st.floats(0.0, 1.0)
    beyond = draw(st.integers(0, 4)) == 0
    if name == 'biglide2':
        drho = machine.geometry.joint_range
        low, high = (-0.03, 1.03) if beyond else (0.0, 1.0)

        def point(low=low, high=high):
            q = [drho * (low + (high - low) * draw(unit)) for _ in range(2)]
            p, status = kin.direct_kinematics(machine.geometry, q)
            assert status != PointStatus.NO_DK_SOLUTION
            return area.to_workpiece(p)
        start = point(0.05, 0.95)
    else:
        low, high = (-0.05, 0.65) if beyond else (0.0, 0.6)

        def point(low=low, high=high):
            return np.array([low + (high - low) * draw(unit) for _ in range(2)])
        start = point(0.0, 0.6)
    poses = np.array([point() for _ in range(draw(st.integers(1, 4)))])
    def bound(usual, low, high):  # the usual value, or one that binds somewhere
        return usual if draw(st.booleans()) else low + (high - low) * draw(unit)
    config = GuardConfig(
        sample_spacing=draw(st.sampled_from([1e-3, 0.02, 0.5, 2.0])),
        feed_rate=0.01 + 0.49 * draw(unit),
        lambda_max=bound(base.get('lambda_max', 3.0), 1.3, 3.0),
        lambda_min=bound(1 / 3, 1 / 3, 0.8),
        serial_margin=bound(0.1, 0.1, 0.95), parallel_margin=bound(0.1, 0.1, 0.95))
    return machine, config, start, poses


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(motions())
def test_property_admitted_trajectories_stay_inside_the_bounds(motion):
    machine, config, start, poses = motion
    verdict = Guard(machine, config).plan_path(start, poses)
    polyline = np.vstack([start, poses])
    event(f'{machine.name}: {verdict.code.value}')
    if not verdict.accepted:
        assert isinstance(verdict, Verdict) and verdict.code in set(Code)
        if verdict.index >= 0:  # the offending point is on the path
            assert distance_to_polyline(np.array([[verdict.x, verdict.y]]), polyline)[0] < 1e-9
        return
    traj = verdict.trajectory
    # Finer than the guard's check: at least 4 interpolated points per check spacing.
    step = np.linalg.norm(np.diff(traj.tool_points, axis=0), axis=1).max()
    per = max(8, int(math.ceil(4 * step / config.sample_spacing)))
    joints = hermite(traj, per)
    tool_b, status = kin.direct_kinematics(machine.geometry, joints)
    assert (status == PointStatus.OK).all()
    ev = kin.evaluate(machine.geometry, tool_b)
    assert (ev.status == PointStatus.OK).all()
    assert (ev.lambda1 <= config.lambda_max).all()
    assert (ev.lambda2 >= config.lambda_min).all()
    assert (ev.serial_distance >= config.serial_margin).all()
    assert (ev.parallel_distance >= config.parallel_margin).all()
    tol = kin.JOINT_RANGE_TOLERANCE * machine.geometry.strut_length
    assert (joints >= -tol).all() and (joints <= machine.geometry.joint_range + tol).all()
    tool_w = machine.work_area.to_workpiece(tool_b)
    assert distance_to_polyline(tool_w, polyline).max() <= config.chord_tolerance
