"""The guard as a library: one test per code, the dense check, the timing facts.

Machines are built by hand (the brief's orthoglide with L = 1.06 m and a
work area picked inside its workspace, the paper's biglide2 with L = 1,
and a custom biglide-like machine for the kinematic backstops), so these
tests do not depend on the design module.  Expected indices come from the
documented sampling rule (sample 0 is the start; segment k adds
ceil(length / sample_spacing) equally spaced samples ending at its pose),
recomputed here, and expected violations from the kinematics core.
"""

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from pkm_control import kinematics as kin
from pkm_control.outcome import CommonCode
from pkm_control.planning import (GUARD_PARAMETERS, Guard, GuardCode, GuardConfig, Verdict,
                                  resolve_frame)
from pkm_control.planning import timing as timing_module
from pkm_control.planning.blending import blend_polyline
from pkm_control.kinematics import Geometry, PointStatus, WorkArea
from pkm_control.machine import Machine
from pkm_control.machine import preset_machine
from pkm_control.tools.toolpath import parse_gcode, path_feed, read_toolpath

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
    for code in GuardCode:
        assert code.value == code.name and code.value.isupper()
        assert code.description


def test_missing_coordinate():
    guard = Guard(ORTHO, GuardConfig())
    verdict = guard.plan_path([0.3, 0.3], [[0.1, 0.1], [0.2]])
    assert verdict.code == GuardCode.MISSING_COORDINATE and verdict.index == -1
    assert 'pose' in verdict.reason
    assert guard.plan_target([0.3, 0.3], None).code == GuardCode.MISSING_COORDINATE
    assert guard.plan_target([0.3], [0.2, 0.2]).code == GuardCode.MISSING_COORDINATE
    # (x, y, z) is a pose (z = 0 on this machine without Z); four coordinates are not.
    assert guard.plan_path([0.3, 0.3], [[0.1, 0.1, 0.0, 0.0]]).code == \
        GuardCode.MISSING_COORDINATE


def test_non_finite_pose_names_the_pose():
    guard = Guard(ORTHO, GuardConfig())
    verdict = guard.plan_path([0.3, 0.3], [[0.1, 0.1], [0.2, 0.2], [math.nan, 0.2]])
    assert verdict.code == CommonCode.NON_FINITE
    assert verdict.segment == 2 and verdict.index == -1
    assert 'pose 2' in verdict.reason
    assert math.isnan(verdict.x) and verdict.y == 0.2
    verdict = guard.plan_target([0.3, 0.3], [0.1, math.inf])
    assert verdict.code == CommonCode.NON_FINITE and verdict.segment == 0
    start = guard.plan_target([math.nan, 0.3], [0.1, 0.1])
    assert start.code == CommonCode.NON_FINITE and start.index == 0 and 'start' in start.reason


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
    assert none is None and verdict.code == GuardCode.UNKNOWN_FRAME
    assert "'map'" in verdict.reason and "'workpiece'" in verdict.reason


def test_empty_path():
    verdict = Guard(ORTHO, GuardConfig()).plan_path([0.3, 0.3], [])
    assert verdict.code == GuardCode.EMPTY_PATH and verdict.index == -1


def test_degenerate_path_and_duplicate_vertices():
    guard = Guard(ORTHO, GuardConfig())
    verdict = guard.plan_path([0.3, 0.3], [[0.3, 0.3], [0.3, 0.3 + 1e-13]])
    assert verdict.code == GuardCode.DEGENERATE_PATH
    assert guard.plan_target([0.3, 0.3], [0.3, 0.3]).code == GuardCode.DEGENERATE_PATH
    # Repeated vertices inside a real path are dropped, not rejected; the
    # segment numbers still name the given poses.
    verdict = guard.plan_path([0.3, 0.3], [[0.3, 0.3], [0.4, 0.3], [0.4, 0.3], [0.4, 0.4]])
    assert verdict.accepted, verdict.reason
    assert set(verdict.trajectory.segments) == {1, 3}


@pytest.mark.parametrize('feed', [0.0, -0.1, math.nan, math.inf])
def test_invalid_feed_rate(feed):
    verdict = Guard(ORTHO, GuardConfig()).plan_target([0.3, 0.3], [0.4, 0.4], feed_rate=feed)
    assert verdict.code == GuardCode.INVALID_FEED_RATE
    assert 'feed_rate' in verdict.reason and '> 0' in verdict.reason


def test_too_many_samples():
    guard = Guard(ORTHO, GuardConfig(max_samples=100))
    verdict = guard.plan_target([0.1, 0.1], [0.5, 0.1])  # 400 samples at 1 mm
    assert verdict.code == GuardCode.TOO_MANY_SAMPLES and 'max_samples 100' in verdict.reason
    guard = Guard(ORTHO, GuardConfig(max_setpoints=10))
    verdict = guard.plan_path([0.1, 0.1], [[0.5, 0.1], [0.5, 0.5], [0.1, 0.5]])
    assert verdict.code == GuardCode.TOO_MANY_SAMPLES and 'max_setpoints 10' in verdict.reason


def test_the_certification_refinement_counts_against_max_samples():
    # 1 cm along biglide2's ridge rho1 = rho2, where lambda1 = 3 exactly,
    # with lambda_max 1e-5 above it: every sample is admissible and clear of
    # the bound by too little for 1 mm intervals, so the certification cuts
    # them by 8 per round (10^5 samples for 1 cm; a minute for 0.1 m before
    # the budget).  Those samples count against max_samples with the grid's.
    machine = preset_machine('biglide2')
    ends = kin.direct_kinematics(machine.geometry, np.array([[0.2, 0.2], [0.21, 0.21]]))[0]
    start, end = machine.work_area.to_workpiece(ends)
    config = GuardConfig(lambda_min=0.333, lambda_max=3.0 + 1e-5)
    admitted = Guard(machine, config).plan_path(start, [end])
    assert admitted.accepted, admitted.reason
    grid = admitted.check_samples
    assert grid <= 20  # 1 cm at 1 mm: the refinement is what costs
    verdict = Guard(machine, config.replace(max_samples=1000)).plan_path(start, [end])
    assert verdict.code == GuardCode.TOO_MANY_SAMPLES, verdict.reason
    assert 'max_samples 1000' in verdict.reason
    assert 'between the samples' in verdict.reason
    # Refused at the start of the stretch it could not afford, the first sample.
    assert verdict.index == 0 and (verdict.x, verdict.y) == pytest.approx(tuple(start))


@pytest.mark.parametrize('limits, words', [
    (dict(max_setpoints=100), ['max_setpoints 100', '201 setpoints']),
    (dict(max_samples=5000), ['max_samples 5000', '200 exact stops', '32 check samples'])])
def test_the_timing_work_is_refused_before_it_is_done(monkeypatch, limits, words):
    # 200 exact-stop segments (90 deg zigzag, 1.4 mm): each piece ends on a
    # setpoint (201 > max_setpoints 100), and each stop's profile counts as
    # 32 check samples (6400 > max_samples 5000, the grid's 283 alone pass):
    # refused without a Ruckig profile being made.
    def no_timing(*args, **kwargs):
        raise AssertionError('timed')
    monkeypatch.setattr(timing_module.Timer, 'time', no_timing)
    poses = [[0.2 + 1e-3 * k, 0.3 + 1e-3 * (k % 2)] for k in range(1, 201)]
    verdict = Guard(ORTHO, GuardConfig(**limits)).plan_path([0.2, 0.3], poses)
    assert verdict.code == GuardCode.TOO_MANY_SAMPLES, verdict.reason
    assert all(word in verdict.reason for word in words), verdict.reason
    assert verdict.check_samples < 5000 and verdict.exact_stops == 200


def test_the_setpoint_placement_work_is_bounded(monkeypatch):
    # A blended circle at chord_tolerance 1e-9 takes three placement rounds
    # (counted here on the placer's own calls).  Its setpoints fit
    # max_setpoints; the intervals checked over the rounds count against
    # PLACEMENT_WORK x max_setpoints, and a round that can cut nothing ends
    # the placement instead of repeating the same check.
    from pkm_control.planning import setpoints as setpoints_module
    placer = setpoints_module.SetpointPlacer
    rounds = []
    original = placer._chord_errors

    def counted(self, path, timed, packed, offsets, times, fixed):
        rounds.append(len(times) - 1)
        return original(self, path, timed, packed, offsets, times, fixed)
    monkeypatch.setattr(placer, '_chord_errors', counted)
    theta = np.linspace(0.0, 2.0 * math.pi, 60)
    circle = np.column_stack([0.3 + 0.12 * np.cos(theta), 0.3 + 0.12 * np.sin(theta)])
    config = GuardConfig(chord_tolerance=1e-9, blend_tolerance=1e-4, feed_rate=0.2)
    verdict = Guard(ORTHO, config).plan_path([0.42, 0.3], circle)
    assert verdict.accepted, verdict.reason
    knots = len(verdict.trajectory.times)
    assert len(rounds) >= 2 and sum(rounds) > knots, rounds
    config = config.replace(max_setpoints=knots)
    assert Guard(ORTHO, config).plan_path([0.42, 0.3], circle).accepted
    monkeypatch.setattr(setpoints_module, 'PLACEMENT_WORK', 1)
    verdict = Guard(ORTHO, config).plan_path([0.42, 0.3], circle)
    assert verdict.code == GuardCode.TOO_MANY_SAMPLES, verdict.reason
    assert f'max_setpoints {knots}' in verdict.reason and 'interval checks' in verdict.reason
    # Nothing can be cut (every interval shorter than twice the step): one
    # round per try.  The placement tries twice (the second keeping the
    # phase edges where the jerk jumps), and the guard times the path once
    # more without the held pieces' caps if it had any: each try one round.
    monkeypatch.setattr(setpoints_module, 'MIN_SETPOINT_STEP', 1e3)
    rounds.clear()
    verdict = Guard(ORTHO, config.replace(max_setpoints=50_000)).plan_path([0.42, 0.3], circle)
    assert verdict.code == GuardCode.TIMING_FAILED and 'in 1 rounds' in verdict.reason, verdict
    assert len(rounds) in (2, 4), rounds
    # The refusal says where (a pose of the path, and the interval's time) and why.
    assert 'over the chord target' in verdict.reason and 'the worst between' in verdict.reason
    assert 0 <= verdict.segment < len(circle), verdict.segment


@pytest.mark.parametrize('name, value', [('max_samples', 10_000_001),
                                         ('max_setpoints', 2_000_001)])
def test_the_work_bounds_are_capped_by_the_config(name, value):
    # The caps bound one check's work whatever the parameters (README).
    with pytest.raises(ValueError, match=name):
        GuardConfig(**{name: value})
    assert getattr(GuardConfig(**{name: value - 1}), name) == value - 1


@pytest.mark.parametrize('target', [(1e300, 1e300), (1e308, -1e308), (-1e12, 0.5)])
def test_a_huge_target_is_refused_outside_the_work_area_not_crashed(target):
    # (1e300, 1e300) used to overflow the sample count's cast to int64
    # ('negative dimensions are not allowed') and take ik_node down.
    verdict = Guard(ORTHO, GuardConfig()).plan_target([0.3, 0.3], list(target))
    assert verdict.code == GuardCode.OUTSIDE_WORK_AREA, verdict.reason
    assert verdict.reason.startswith('the target (') and 'outside the work area' in verdict.reason
    verdict = Guard(ORTHO, GuardConfig()).plan_path([0.3, 0.3], [[0.4, 0.4], list(target)])
    assert verdict.code == GuardCode.OUTSIDE_WORK_AREA and verdict.reason.startswith('pose 1 (')


def test_timing_failed_is_a_value():
    # Ruckig refuses a feed this small; the guard turns it into a verdict.
    verdict = Guard(ORTHO, GuardConfig()).plan_target([0.3, 0.3], [0.4, 0.4], feed_rate=1e-300)
    assert verdict.code == GuardCode.TIMING_FAILED and 'Ruckig' in verdict.reason


def test_config_errors_name_the_field_and_bound():
    with pytest.raises(ValueError, match=r'lambda_min .* must be < lambda_max'):
        GuardConfig(lambda_min=3.0, lambda_max=2.0)
    with pytest.raises(ValueError, match=r'sample_spacing must be in \[1e-07, 10\] m'):
        GuardConfig(sample_spacing=0.0)
    with pytest.raises(ValueError, match=r'serial_margin must be in \[0, 1\)'):
        GuardConfig(serial_margin=1.5)
    with pytest.raises(ValueError, match=r'max_joint_jerk must be > 0 m/s\^3 \(each value\)'):
        GuardConfig(max_joint_jerk=(1.0, -1.0))
    with pytest.raises(ValueError, match=r'max_joint_jerk must have 2 values'):
        GuardConfig(max_joint_jerk=(1.0,))
    assert GuardConfig(feed_rate=1).feed_rate == 1.0


def test_config_fields_are_the_parameter_table():
    fields = [f.name for f in dataclasses.fields(GuardConfig)]
    # z_range is the machine's row (a machine with the Z slide), not the guard's.
    assert fields == [spec.name for spec in GUARD_PARAMETERS] + ['z_range']
    planar, with_z = GuardConfig(), GuardConfig(z_range=(-0.1, 0.1))
    for spec in GUARD_PARAMETERS:
        assert spec.description
        if spec.name.startswith('max_joint_'):
            # One entry per joint: the sliders' without Z, all three with it.
            assert getattr(planar, spec.name) == tuple(spec.default[:2])
            assert getattr(with_z, spec.name) == tuple(spec.default) and len(spec.default) == 3
        else:
            assert getattr(planar, spec.name) == spec.default == getattr(with_z, spec.name)


# -------------------------------------------------------------- sample codes

def test_outside_work_area():
    config = GuardConfig()
    start, target = [0.3, 0.3], [0.75, 0.42]
    points, _ = grid(start, [target], config.sample_spacing)
    index = int(np.flatnonzero(points[:, 0] > ORTHO.work_area.width)[0])
    verdict = Guard(ORTHO, config).plan_target(start, target)
    assert_offence(verdict, GuardCode.OUTSIDE_WORK_AREA, index, 0, points[index])
    assert verdict.request == 'tool_target'
    # Measures cover the samples up to the offending one.
    ev = kin.evaluate(ORTHO.geometry, ORTHO.work_area.to_base(points[:index + 1]))
    assert verdict.lambda_max_seen == pytest.approx(ev.lambda1.max())
    assert verdict.serial_distance_min == pytest.approx(ev.serial_distance.min())


def test_start_outside_the_work_area_is_sample_zero():
    verdict = Guard(ORTHO, GuardConfig()).plan_target([-0.01, 0.3], [0.3, 0.3])
    assert_offence(verdict, GuardCode.OUTSIDE_WORK_AREA, 0, 0, [-0.01, 0.3])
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
    assert_offence(verdict, GuardCode.NO_IK_SOLUTION, 3, 1, p2)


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
    assert_offence(verdict, CommonCode.OUTSIDE_JOINT_RANGE, index, 0, points[index])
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
    assert_offence(verdict, GuardCode.OTHER_ASSEMBLY_MODE, 2, 1, p2)


@pytest.mark.parametrize('code, changes, target, predicate, measure, bound', [
    (GuardCode.NEAR_SERIAL_SINGULARITY, dict(serial_margin=0.95), [0.56, 0.55],
     lambda ev, b: ev.serial_distance < b, lambda ev: ev.serial_distance, 0.95),
    (GuardCode.NEAR_PARALLEL_SINGULARITY, dict(parallel_margin=0.9), [0.55, 0.55],
     lambda ev, b: ev.parallel_distance < b, lambda ev: ev.parallel_distance, 0.9),
    (GuardCode.LAMBDA_ABOVE_MAX, dict(lambda_max=1.5), [0.55, 0.55],
     lambda ev, b: ev.lambda1 > b, lambda ev: ev.lambda1, 1.5),
    (GuardCode.LAMBDA_BELOW_MIN, dict(lambda_min=0.75), [0.55, 0.55],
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
    assert_offence(verdict, GuardCode.LAMBDA_ABOVE_MAX, index, 0, points[index])
    assert 0 < index < len(points) - 1
    # ... and with a spacing longer than the segment (only the two ends are
    # grid samples): the certification refines the interval and finds it.
    coarse = Guard(machine, GuardConfig(lambda_max=2.5, sample_spacing=10.0)).plan_target(a, b)
    assert coarse.code == GuardCode.LAMBDA_ABOVE_MAX and coarse.index == 1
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
    assert verdict.code == GuardCode.LAMBDA_ABOVE_MAX
    assert 'could exceed lambda_max' in verdict.reason
    # With headroom the same motion is admitted.
    assert Guard(machine, GuardConfig(lambda_max=3.01)).plan_target(a, b).accepted


# ------------------------------------------------------------ admitted motion

def quintic(samples, per_interval=20, rates=False):
    """Quintic Hermite interpolation of the setpoints, as the trajectory node plays them.

    Written here from the end conditions (p, v, a at both knots), not taken
    from pkm_control.interpolation: p(f) = p0 + m0 f + b0 f^2 / 2 + c3 f^3 +
    c4 f^4 + c5 f^5 with m = h v, b = h^2 a, solved for p, p', p'' at f = 1.
    """
    t, q, v, a = samples.times, samples.positions, samples.velocities, samples.accelerations
    h = np.diff(t)[:, None]
    d, m0, m1, b0, b1 = q[1:] - q[:-1], h * v[:-1], h * v[1:], h * h * a[:-1], h * h * a[1:]
    rhs = np.stack([d - m0 - b0 / 2, m1 - m0 - b0, b1 - b0])  # p, p', p'' at f = 1
    system = np.array([[1.0, 1.0, 1.0], [3.0, 4.0, 5.0], [6.0, 12.0, 20.0]])
    c3, c4, c5 = np.einsum('ij,jnk->ink', np.linalg.inv(system), rhs)
    f = np.linspace(0.0, 1.0, per_interval + 1)[:-1][None, :, None]
    out = (q[:-1, None] + m0[:, None] * f + b0[:, None] / 2 * f**2 + c3[:, None] * f**3
           + c4[:, None] * f**4 + c5[:, None] * f**5)
    joints = np.vstack([out.reshape(-1, 2), q[-1:]])
    if not rates:
        return joints
    f = np.linspace(0.0, 1.0, per_interval + 1)[None, :, None]  # both ends of each interval
    h = h[:, None]
    c3, c4, c5 = c3[:, None], c4[:, None], c5[:, None]
    vel = (m0[:, None] + b0[:, None] * f + 3 * c3 * f**2 + 4 * c4 * f**3 + 5 * c5 * f**4) / h
    acc = (b0[:, None] + 6 * c3 * f + 12 * c4 * f**2 + 20 * c5 * f**3) / h**2
    jerk = (6 * c3 + 24 * c4 * f + 60 * c5 * f**2) / h**3
    return joints, [np.abs(x).max(axis=(0, 1)) for x in (vel, acc, jerk)]


def closed_form_dk(geometry, joints):
    """Tool points (base frame) of slider positions, written here: M + s h E (D - C) / |CD|."""
    rho = np.asarray(joints, dtype=float)
    c = rho[:, :1] * [math.cos(geometry.alpha1), math.sin(geometry.alpha1)]
    d = [geometry.base_length, 0.0] + rho[:, 1:] * [math.cos(geometry.alpha2),
                                                    math.sin(geometry.alpha2)]
    cd = d - c
    dist = np.linalg.norm(cd, axis=1)
    height = np.sqrt(geometry.strut_length**2 - dist**2 / 4)
    normal = np.column_stack([-cd[:, 1], cd[:, 0]]) / dist[:, None]
    return (c + d) / 2 + geometry.assembly_mode * height[:, None] * normal


def audit_interpolation(machine, config, traj, planned_path, per_interval):
    """The quintic interpolation of ``traj`` against ``planned_path`` and the joint range.

    ``planned_path(points)`` is the distance (m) of tool points in {w} from
    the path the guard planned (the polyline with its blends).  Returns the
    joints and tool points ({w}) the audit looked at.
    """
    joints = quintic(traj, per_interval)
    tool_w = machine.work_area.to_workpiece(closed_form_dk(machine.geometry, joints))
    assert np.isfinite(tool_w).all()
    assert planned_path(tool_w).max() <= config.chord_tolerance * (1 + 1e-9) + 1e-12
    tol = kin.JOINT_RANGE_TOLERANCE * machine.geometry.strut_length
    assert (joints >= -tol).all() and (joints <= machine.geometry.joint_range + tol).all()
    return joints, tool_w


def hermite(samples, per_interval=20):
    """The interpolation the trajectory node plays (quintic), for the older audits below."""
    return quintic(samples, per_interval)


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
    assert verdict.accepted and verdict.code == CommonCode.OK, verdict.reason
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


@pytest.mark.parametrize('name', ['orthoglide', 'biglide1'])
@pytest.mark.parametrize('tolerance', [1e-6, 1e-2])
def test_the_executed_motion_along_the_edges_stays_in_the_work_area(name, tolerance):
    # The guard certifies the planned path in the work area; the trajectory
    # node plays the setpoints' quintic, which may leave that path by up to
    # chord_tolerance (0.83 mm at 1e-2 along an edge, before the placement
    # held it to the area).  Each side's middle, along the side then inward:
    # refused with a code, or the quintic, evaluated densely with the
    # closed form written here, stays inside (the area's own 1e-9 m).
    machine = preset_machine(name)
    w, h = machine.work_area.width, machine.work_area.height
    sides = [([0.2 * w, 0.0], [[0.8 * w, 0.0], [0.5 * w, 0.3 * h]]),
             ([w, 0.2 * h], [[w, 0.8 * h], [0.7 * w, 0.5 * h]]),
             ([0.8 * w, h], [[0.2 * w, h], [0.5 * w, 0.7 * h]]),
             ([0.0, 0.8 * h], [[0.0, 0.2 * h], [0.3 * w, 0.5 * h]])]
    config = GuardConfig(chord_tolerance=tolerance, feed_rate=0.3, lambda_min=0.333,
                         lambda_max=3.003)
    admitted = 0
    for start, poses in sides:
        verdict = Guard(machine, config).plan_path(np.array(start), np.array(poses))
        if not verdict.accepted:
            assert verdict.code in GuardCode and verdict.reason, verdict
            continue
        admitted += 1
        tool_w = machine.work_area.to_workpiece(
            closed_form_dk(machine.geometry, quintic(verdict.trajectory, per_interval=400)))
        beyond = np.max([-tool_w[:, 0], tool_w[:, 0] - w, -tool_w[:, 1], tool_w[:, 1] - h])
        assert beyond <= 1e-9, (name, tolerance, start, beyond)
        # Still within the chord tolerance of the polyline (what it was for).
        assert distance_to_polyline(tool_w, np.vstack([start, poses])).max() <= tolerance
    assert admitted >= 2, 'the audit looked at too few admitted paths'


def test_an_edge_path_whose_interpolation_cannot_be_held_inside_is_refused(monkeypatch):
    # With no setpoint allowed closer than 1000 s, nothing can be cut: the
    # quintic along the edge at chord_tolerance 1e-2 leaves the work area
    # (0.8 mm in the audit above, before the placement held it), so the
    # motion is refused OUTSIDE_WORK_AREA, the reason saying where and why.
    from pkm_control.planning import setpoints as setpoints_module
    monkeypatch.setattr(setpoints_module, 'MIN_SETPOINT_STEP', 1e3)
    machine = preset_machine('orthoglide')
    w = machine.work_area.width
    config = GuardConfig(chord_tolerance=1e-2, feed_rate=0.3)
    verdict = Guard(machine, config).plan_path([0.2 * w, 0.0], [[0.8 * w, 0.0]])
    assert verdict.code == GuardCode.OUTSIDE_WORK_AREA, verdict.reason
    assert 'interpolation between the setpoints' in verdict.reason
    assert 'leaves the work area' in verdict.reason, verdict.reason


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


def test_a_segment_on_a_ruckig_case_boundary_is_timed():
    # 2 a^3 / j^2 = 0.04 m: a 40 mm rest-to-rest profile just reaches a_max.
    # Slowing it for the joint jerk keeps a^3 / j^2, so it stays on that case
    # boundary, where Ruckig on its own fails by an ulp.
    config = GuardConfig(feed_rate=0.25, max_tool_acceleration=2.0, max_tool_jerk=20.0,
                         max_joint_jerk=(10.0, 10.0))
    verdict = Guard(ORTHO, config).plan_path([0.1, 0.3], [[0.14, 0.3], [0.14, 0.34]])
    assert verdict.accepted and verdict.feed_limited, verdict.reason
    traj = verdict.trajectory
    dt = np.diff(traj.times)[:, None]
    assert (np.abs(np.diff(traj.accelerations, axis=0)) / dt <= 10.0 * (1 + 1e-9)).all()


def path_derivatives_w(machine, points, tangents, *curvature):
    """kinematics.path_derivatives for points and unit tangents in {w}."""
    area = machine.work_area
    return kin.path_derivatives(machine.geometry, area.to_base(points),
                                np.asarray(tangents) @ area.rotation.T, *curvature)


def test_path_derivatives_match_finite_differences_of_ik():
    area = ORTHO.work_area
    start, direction = np.array([0.2, 0.1]), np.array([0.6, 0.8])
    s = np.linspace(0.0, 0.4, 4001)
    points = start + s[:, None] * direction
    rho, d1, d2, d3 = path_derivatives_w(ORTHO, points, direction)
    ik = kin.inverse_kinematics(ORTHO.geometry, area.to_base(points))[0]
    assert np.allclose(rho, ik, atol=1e-12)
    h = s[1] - s[0]
    assert np.allclose(np.gradient(ik, h, axis=0)[2:-2], d1[2:-2], atol=1e-6)
    assert np.allclose(np.gradient(d1, h, axis=0)[2:-2], d2[2:-2], atol=1e-5)
    assert np.allclose(np.gradient(d2, h, axis=0)[2:-2], d3[2:-2], atol=1e-4)


def test_compiled_path_derivatives_equal_the_core_reference():
    # The planning's timing and setpoints call the compiled loop; the core's
    # numpy function (checked against finite differences above) is the reference.
    from pkm_control.planning.geometry_kernels import path_derivatives_of
    rng = np.random.default_rng(3)
    for machine in (ORTHO, preset_machine('biglide1'), preset_machine('biglide2')):
        geom = machine.geometry
        points = machine.work_area.to_base(rng.uniform(0.0, 0.6, size=(200, 2)))
        angle = rng.uniform(0.0, 2 * math.pi, 200)
        tangents = np.stack([np.cos(angle), np.sin(angle)], axis=1)
        kappa, kappa_s = rng.uniform(-50.0, 50.0, 200), rng.uniform(-1e3, 1e3, 200)
        for extra in ((), (kappa, kappa_s)):
            reference = kin.path_derivatives(geom, points, tangents, *extra)
            compiled = path_derivatives_of(geom, points, tangents, *extra)
            for want, got in zip(reference, compiled):
                assert np.allclose(got, want, rtol=1e-12, atol=1e-12)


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


# ------------------------------------------------------------------- blending
#
# Facts from the issue and the module docstrings: a blend stays within
# blend_tolerance of its corner and of the polyline, uses at most half of
# each adjacent segment, keeps the tangent (and the curvature: the joint
# acceleration may not jump) continuous; blend_tolerance 0 stops at every
# vertex; the guard certifies the curve that is executed.  The curves are
# sampled through BlendedPath.points_at (positions only); tangents and
# curvatures are estimated from those positions here.

BLEND = GuardConfig(blend_tolerance=2e-5)


def blended(start, poses, tolerance, max_angle=math.pi / 3):
    """The executed path of start -> poses (segments as the guard makes them)."""
    points = np.vstack([start, poses])
    return blend_polyline(points[:-1], points[1:], np.arange(len(poses)), tolerance,
                          max_angle)


def sample_piece(path, p, count=2001):
    """Points along piece p, equally spaced in its arc length."""
    u = path.offsets[p] + np.linspace(0.0, path.lengths[p], count)
    return path.points_at(u, np.full(count, p))


def tool_speeds(machine, traj):
    """|J rho_dot| at the setpoints (m/s), from the kinematics core."""
    base = machine.work_area.to_base(traj.tool_points)
    jac = kin.jacobian(machine.geometry, base, traj.positions)
    return np.linalg.norm(np.einsum('nij,nj->ni', jac, traj.velocities), axis=1)


def circle_through(a, b, c):
    """Curvature of the circle through three points (1/m)."""
    ab, bc, ca = np.linalg.norm(b - a), np.linalg.norm(c - b), np.linalg.norm(a - c)
    cross = (b - a)[0] * (c - a)[1] - (b - a)[1] * (c - a)[0]
    return 2.0 * abs(cross) / (ab * bc * ca)


def test_blends_stay_within_the_tolerance_and_keep_tangent_and_curvature():
    tol = 2e-5
    start = np.array([0.05, 0.05])
    turns = [10.0, -45.0, 59.0, 0.0, 30.0, 90.0, -20.0]  # deg; 0 = collinear, 90 > max
    lengths = [0.1, 0.004, 0.05, 0.03, 0.03, 0.05, 0.05, 0.05]
    heading, point, poses = 0.0, start, []
    for k, length in enumerate(lengths):
        point = point + length * np.array([math.cos(heading), math.sin(heading)])
        poses.append(point)
        if k < len(turns):
            heading += math.radians(turns[k])
    # ... then, tangent to it, a quarter circle of radius 50 mm as the chords the
    # G-code reader makes, and a straight line tangent to its end.
    mm = 1e3 * point
    left = 50.0 * np.array([-math.sin(heading), math.cos(heading)])
    end = mm + left + 50.0 * np.array([math.cos(heading), math.sin(heading)])
    after = end + 50.0 * left / 50.0
    arc = parse_gcode(f'G21 G90 G1 X{mm[0]:.9f} Y{mm[1]:.9f}\n'
                      f'G3 X{end[0]:.9f} Y{end[1]:.9f} I{left[0]:.9f} J{left[1]:.9f}\n'
                      f'G1 X{after[0]:.9f} Y{after[1]:.9f}')
    poses = np.vstack([poses, np.asarray(arc.points)[1:]])
    polyline = np.vstack([start, poses])
    path = blended(start, poses, tol)
    ends_at = [int(p) for p in path.poses[path.stop]]
    # Corners sharper than blend_max_angle stop; collinear vertices need no blend.
    assert ends_at == [5, len(poses) - 1]
    # Every interior vertex but the stop and the collinear one is blended.
    assert path.blend_count == len(poses) - 3
    segment_lengths = np.linalg.norm(np.diff(polyline, axis=0), axis=1)
    for p in np.flatnonzero(path.kind == 1):
        j = int(path.poses[p])
        corner = polyline[j + 1]
        curve = sample_piece(path, p)
        assert np.allclose(curve[0], path.starts[p]) and np.allclose(curve[-1], path.ends[p])
        # Within the tolerance of the corner and of the programmed polyline.
        assert np.linalg.norm(curve - corner, axis=1).min() <= tol
        assert distance_to_polyline(curve, polyline).max() <= tol * (1 + 1e-9)
        # The ends lie on the two segments, at most half of each from the corner.
        for end, seg in ((curve[0], j), (curve[-1], j + 1)):
            assert distance_to_polyline(end[None], polyline[seg:seg + 2])[0] < 1e-15
            assert np.linalg.norm(end - corner) <= 0.5 * segment_lengths[seg] * (1 + 1e-12)
    # Tangent and curvature continuous where pieces meet, except at the stops
    # (a circular-arc blend would jump from 0 to its full curvature).
    h = 1e-7
    total = path.offsets[-1] + path.lengths[-1]
    for p in range(1, path.count):
        b = path.offsets[p]
        u = np.array([b - 2 * h, b - h, b, b + h, b + 2 * h])
        q = path.points_at(u, path.piece_at(u))
        t_in = (q[2] - q[1]) / np.linalg.norm(q[2] - q[1])
        t_out = (q[3] - q[2]) / np.linalg.norm(q[3] - q[2])
        k_in, k_out = circle_through(*q[:3]), circle_through(*q[2:])
        if path.stop[p - 1]:
            assert np.linalg.norm(t_out - t_in) > 1.0  # the 90 degree corner
        else:
            full = max(circle_through(*sample_piece(path, n, 3)) for n in (p - 1, p))
            # Secants h apart differ by about kappa h; a kink by its angle.
            assert np.linalg.norm(t_out - t_in) < 2 * h * full + 1e-8, p
            assert abs(k_in - k_out) < 0.01 * full + 0.05, (p, k_in, k_out, full)
    assert total == pytest.approx(path.total_length)
    # The chords of the arc become a curve of almost constant curvature 1/r.
    arc_blends = [p for p in np.flatnonzero(path.kind == 1) if path.poses[p] >= len(lengths) + 2]
    middle = arc_blends[len(arc_blends) // 2]
    q = sample_piece(path, middle, 5)
    assert circle_through(q[0], q[2], q[4]) == pytest.approx(1 / 0.05, rel=2e-3)


def test_blend_tolerance_zero_stops_at_every_vertex_a_tolerance_does_not():
    start = np.array([0.1, 0.1])
    poses = np.array([[0.3, 0.1], [0.5, 0.12], [0.52, 0.3]])  # 5.7 and 78 deg turns
    exact = Guard(ORTHO, GuardConfig(blend_tolerance=0.0)).plan_path(start, poses)
    smooth = Guard(ORTHO, BLEND).plan_path(start, poses)
    assert exact.accepted and smooth.accepted, (exact.reason, smooth.reason)
    assert exact.blended_corners == 0 and exact.exact_stops == 3
    assert smooth.blended_corners == 1 and smooth.exact_stops == 2
    for verdict, at_rest in ((exact, [True, True, True]), (smooth, [False, True, True])):
        traj = verdict.trajectory
        speed = tool_speeds(ORTHO, traj)
        for pose, rest in zip(poses, at_rest):
            near = np.linalg.norm(traj.tool_points - pose, axis=1)
            if rest:  # a setpoint exactly at the vertex, at rest
                i = int(np.argmin(near))
                assert near[i] < 1e-12 and np.abs(traj.velocities[i]).max() < 1e-12
            else:  # nothing passes through the corner, and nothing near it stops
                assert near.min() > 0.0
                assert speed[near < 0.002].min() > 0.5 * BLEND.feed_rate
    assert smooth.duration < exact.duration


def test_an_arc_of_many_chords_runs_without_stopping():
    # A quarter circle of radius 0.2 m at 10 um chord tolerance: 79 chords of
    # 4 mm.  The curvature cap sqrt(0.5 / 5) = 0.32 m/s is above the feed and
    # nothing else binds, so the tool runs at the feed between one
    # jerk-limited start and stop: length / v + v / a + a / j at most.
    program = parse_gcode('G21 G90 G1 X100 Y300\nG2 X300 Y500 I200 J0')
    points = np.asarray(program.points)
    polyline_length = np.linalg.norm(np.diff(points, axis=0), axis=1).sum()
    assert len(points) > 70
    config = GuardConfig(feed_rate=0.1, blend_tolerance=2e-5)
    verdict = Guard(ORTHO, config).plan_path(points[0], points[1:])
    assert verdict.accepted and not verdict.feed_limited, verdict.reason
    assert verdict.blended_corners == len(points) - 2 and verdict.exact_stops == 1
    traj = verdict.trajectory
    speed = tool_speeds(ORTHO, traj)
    assert (speed[1:-1] > 0.0).all()
    near_vertex = distance_to_polyline(traj.tool_points, points[1:-1]) < 2e-3
    assert speed[near_vertex & (traj.times > 1.0) & (traj.times < verdict.duration - 1.0)].min() \
        > 0.99 * config.feed_rate
    a, j, v = config.max_tool_acceleration, config.max_tool_jerk, config.feed_rate
    assert polyline_length / v < verdict.duration <= (polyline_length / v + v / a + a / j) * 1.01
    # The same chords with exact stops take several times as long.
    exact = Guard(ORTHO, config.replace(blend_tolerance=0.0)).plan_path(points[0], points[1:])
    assert exact.duration > 3 * verdict.duration


def test_a_spiral_of_chords_runs_without_stopping():
    # Chords of slowly changing length: neighbouring blends still meet at the
    # chords' midpoints, no sliver of straight line between them.
    turns = np.linspace(0.0, 6 * math.pi, 401)
    radius = 0.05 + 0.2 * turns / turns[-1]
    points = 0.3 + np.column_stack([radius * np.cos(turns), radius * np.sin(turns)])
    config = GuardConfig(feed_rate=0.1, blend_tolerance=1e-4)  # chords up to 12 mm
    verdict = Guard(ORTHO, config).plan_path(points[0], points[1:])
    assert verdict.accepted, verdict.reason
    assert verdict.blended_corners == len(points) - 2 and verdict.exact_stops == 1
    path = blended(points[0], points[1:], 1e-4)
    assert (path.kind[1:-1] == 1).all()  # blend after blend between the two end lines
    assert (tool_speeds(ORTHO, verdict.trajectory)[1:-1] > 0.0).all()


@pytest.mark.parametrize('rounds', [None, 0])
def test_blended_arc_keeps_the_joint_limits(rounds, monkeypatch):
    # rounds 0: no local slowing, only the exact fallback (the motion between
    # two stops slowed as a whole).
    if rounds is not None:
        monkeypatch.setattr(timing_module, 'TIMING_ROUNDS', rounds)
    program = parse_gcode('G21 G90 G1 X100 Y300\nG2 X300 Y500 I200 J0\nG1 X500')
    points = np.asarray(program.points)
    config = GuardConfig(feed_rate=0.3, blend_tolerance=2e-5, max_joint_velocity=(0.2, 0.2),
                         max_joint_acceleration=(0.3, 0.3), max_joint_jerk=(1.0, 1.0))
    verdict = Guard(ORTHO, config).plan_path(points[0], points[1:])
    assert verdict.accepted and verdict.feed_limited, verdict.reason
    assert verdict.limiting.startswith('max_joint_') and 'feed limited by' in verdict.reason
    traj = verdict.trajectory
    dt = np.diff(traj.times)[:, None]
    for rate, limit in ((traj.velocities, config.max_joint_velocity),
                        (traj.accelerations, config.max_joint_acceleration)):
        assert (np.abs(rate) <= np.array(limit)).all()
    assert (np.abs(np.diff(traj.velocities, axis=0)) / dt
            <= np.array(config.max_joint_acceleration) * (1 + 1e-9)).all()
    assert (np.abs(np.diff(traj.accelerations, axis=0)) / dt
            <= np.array(config.max_joint_jerk) * (1 + 1e-9)).all()
    assert (tool_speeds(ORTHO, traj)[1:-1] > 0.0).all()


def test_a_corner_on_the_work_area_edge_is_blended_inward_one_outside_is_rejected():
    # The work area is convex and a blend lies in the triangle of its corner
    # and its ends, so a blend can only leave it where the corner does: a
    # corner on the edge is cut inward; a corner outside is rejected even
    # where its blend alone would stay inside (the program asks for it).
    tol = 1e-3
    config = GuardConfig(blend_tolerance=tol)
    start, after = np.array([0.1, 0.06]), np.array([0.5, 0.06])
    on_edge = np.array([0.3, 0.0])
    verdict = Guard(ORTHO, config).plan_path(start, [on_edge, after])
    assert verdict.accepted and verdict.blended_corners == 1, verdict.reason
    joints = hermite(verdict.trajectory, 40)
    tool_w = ORTHO.work_area.to_workpiece(kin.direct_kinematics(ORTHO.geometry, joints)[0])
    assert tool_w[:, 1].min() > 0.0  # strictly inside: the corner is cut
    assert np.linalg.norm(tool_w - on_edge, axis=1).min() <= tol + config.chord_tolerance
    outside = np.array([0.3, -2e-4])
    path = blended(start, [outside, after], tol)
    curve = sample_piece(path, int(np.flatnonzero(path.kind == 1)[0]))
    assert curve[:, 1].min() > 0.0  # the blend alone would be inside ...
    verdict = Guard(ORTHO, config).plan_path(start, [outside, after])
    assert verdict.code == GuardCode.OUTSIDE_WORK_AREA and verdict.segment == 0, verdict.reason
    assert (verdict.x, verdict.y) == (outside[0], outside[1]) and 'corner' in verdict.reason
    assert verdict.index == math.ceil(path.lengths[0] / config.sample_spacing) + 1


def lambda_ridge_corner(inside):
    """A 40 deg corner of biglide2 pointing into the band lambda1 > 2.9.

    The band lies around rho1 = rho2 (lambda1 = 3 on it); the corner is
    ``inside`` (m) across the band's edge, with 20 mm legs that leave the
    band within 0.6 mm of the corner.
    """
    machine = BIGLIDE2
    on_ridge = workpiece(machine, [0.26, 0.26])
    lam = lambda x: kin.evaluate(machine.geometry, machine.work_area.to_base(  # noqa: E731
        [[x, on_ridge[1]]])).lambda1[0]
    low, high = on_ridge[0] - 0.5, on_ridge[0]  # bisection for the band's left edge
    assert lam(low) < 2.9 < lam(high)
    for _ in range(60):
        mid = 0.5 * (low + high)
        low, high = (mid, high) if lam(mid) < 2.9 else (low, mid)
    corner = np.array([high + inside, on_ridge[1]])
    leg = 0.02 * np.array([-math.sin(math.radians(20)), math.cos(math.radians(20))])
    return machine, corner + leg, [corner, corner + leg * [1, -1]]


def test_the_guard_checks_the_blend_not_the_corner_it_replaces():
    machine, start, poses = lambda_ridge_corner(inside=2e-4)
    config = GuardConfig(lambda_max=2.9)
    # The corner itself is beyond lambda_max: exact stops are rejected there.
    exact = Guard(machine, config).plan_path(start, poses)
    assert exact.code == GuardCode.LAMBDA_ABOVE_MAX, exact.reason
    assert np.hypot(exact.x - poses[0][0], exact.y - poses[0][1]) < 6e-4
    # A 2 mm blend cuts the tip off, 1 mm from the corner: admitted, and the
    # interpolated motion stays below lambda_max.
    wide = Guard(machine, config.replace(blend_tolerance=2e-3)).plan_path(start, poses)
    assert wide.accepted and wide.blended_corners == 1, wide.reason
    joints = hermite(wide.trajectory, 40)
    ev = kin.evaluate(machine.geometry, kin.direct_kinematics(machine.geometry, joints)[0])
    assert ev.lambda1.max() <= 2.9
    # A 0.1 mm blend still crosses the bound: rejected on the blend itself
    # (off the polyline, within the tolerance), the straight pieces are fine.
    narrow = Guard(machine, config.replace(blend_tolerance=1e-4)).plan_path(start, poses)
    assert narrow.code == GuardCode.LAMBDA_ABOVE_MAX and narrow.segment == 0, narrow.reason
    off = distance_to_polyline(np.array([[narrow.x, narrow.y]]), np.vstack([start, poses]))[0]
    assert 1e-7 < off <= 1e-4
    found = kin.evaluate(machine.geometry, machine.work_area.to_base([[narrow.x, narrow.y]]))
    assert found.lambda1[0] > 2.9 - 1e-4  # at the bound (or beyond it)


def test_path_derivatives_along_a_blend_match_finite_differences_of_ik():
    path = blended([0.1, 0.2], [[0.3, 0.25], [0.45, 0.45]], 2e-3)
    p = int(np.flatnonzero(path.kind == 1)[0])
    s = np.linspace(0.0, path.lengths[p], 4001)
    points, tangents, kappa, kappa_s = path.geometry(np.full(len(s), p), s)
    h = s[1] - s[0]
    # s is the arc length: unit speed along the curve.
    assert np.allclose(np.linalg.norm(np.gradient(points, h, axis=0), axis=1)[1:-1], 1.0,
                       atol=1e-6)
    rho, d1, d2, d3 = path_derivatives_w(ORTHO, points, tangents, kappa, kappa_s)
    ik = kin.inverse_kinematics(ORTHO.geometry, ORTHO.work_area.to_base(points))[0]
    assert np.allclose(rho, ik, atol=1e-12)
    assert np.allclose(np.gradient(ik, h, axis=0)[2:-2], d1[2:-2], atol=1e-6)
    assert np.allclose(np.gradient(d1, h, axis=0)[2:-2], d2[2:-2], atol=1e-3)
    assert np.allclose(np.gradient(d2, h, axis=0)[2:-2], d3[2:-2], rtol=1e-3, atol=1e-1)
    assert np.abs(d2).max() > 10 * np.abs(path_derivatives_w(ORTHO, points, tangents)[2]).max()


def test_a_large_sharp_blend_keeps_the_joint_jerk_where_it_peaks_between_grid_points():
    # Found by the property test below: the 0.23 m blend at (0, 0.2625) turns
    # by 2.4 rad with a curvature peak of 56 1/m, and the joint jerk there
    # (the curvature rate's term) peaked inside a cell of the blend's fixed
    # 32-cell verification grid, 4 % over the grid's largest value; the
    # admitted setpoints' jerk came out 20.34 m/s^3 against 20.
    config = GuardConfig(lambda_max=1.3, sample_spacing=0.02, feed_rate=0.5,
                         max_tool_acceleration=2, max_tool_jerk=20, blend_tolerance=0.2,
                         blend_max_angle=2.5)
    verdict = Guard(ORTHO, config).plan_path([0, 0], [[0.075, 0], [0, 0.2625], [0.45, 0]])
    assert verdict.accepted and verdict.blended_corners == 2, verdict.reason
    assert verdict.limiting == 'max_joint_jerk[1]'
    traj = verdict.trajectory
    dt = np.diff(traj.times)[:, None]
    jerk = np.abs(np.diff(traj.accelerations, axis=0)) / dt
    assert (jerk <= np.array(config.max_joint_jerk) * (1 + 1e-9)).all(), jerk.max()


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
    keeps the admitted motion inside the bounds.  Half of the motions are
    blended, with tolerances from machining values to ones as large as the
    segments, so that blends of every shape meet the bounds.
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
    if draw(st.integers(0, 3)) == 0:  # the chords of an arc, as G2/G3 give them
        radius = 0.01 + 0.12 * draw(unit)
        angles = 2 * math.pi * draw(unit) + np.linspace(0.0, (draw(unit) - 0.5) * 6.0,
                                                        draw(st.integers(3, 40)))
        radii = radius * (1.0 + (draw(unit) - 0.5) * np.linspace(0.0, 1.0, len(angles)))
        arc = start + np.column_stack([radii * np.cos(angles) - radius * math.cos(angles[0]),
                                       radii * np.sin(angles) - radius * math.sin(angles[0])])
        poses = arc[1:]
    def bound(usual, low, high):  # the usual value, or one that binds somewhere
        return usual if draw(st.booleans()) else low + (high - low) * draw(unit)
    blend = draw(st.sampled_from([0.0, 0.0, 2e-5, 1e-3, 0.05, 0.2]))
    tool_limits = draw(st.sampled_from([(0.5, 5.0), (2.0, 20.0), (0.05, 1.0)]))
    joint = draw(st.sampled_from([1.0, 1.0, 0.2, 0.03]))  # scales the joint limits
    config = GuardConfig(
        max_tool_acceleration=tool_limits[0], max_tool_jerk=tool_limits[1],
        max_joint_velocity=(0.5 * joint, 0.5 * joint),
        max_joint_acceleration=(2.0 * joint, 2.0 * joint),
        max_joint_jerk=(20.0 * joint, 20.0 * joint),
        sample_spacing=draw(st.sampled_from([1e-3, 0.02, 0.5, 2.0])),
        feed_rate=0.01 + 0.49 * draw(unit),
        lambda_max=bound(base.get('lambda_max', 3.0), 1.3, 3.0),
        lambda_min=bound(1 / 3, 1 / 3, 0.8),
        serial_margin=bound(0.1, 0.1, 0.95), parallel_margin=bound(0.1, 0.1, 0.95),
        blend_tolerance=blend, blend_max_angle=draw(st.sampled_from([math.pi / 3, 2.5])))
    return machine, config, start, poses


@settings(max_examples=250, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(motions())
def test_property_admitted_trajectories_stay_inside_the_bounds(motion):
    machine, config, start, poses = motion
    verdict = Guard(machine, config).plan_path(start, poses)
    polyline = np.vstack([start, poses])
    blend = config.blend_tolerance
    event(f'{machine.name}: {verdict.code.value}'
          f'{" with blends" if verdict.blended_corners else ""}')
    if not verdict.accepted:
        assert isinstance(verdict, Verdict)
        assert verdict.code in set(GuardCode) | {CommonCode.OK, CommonCode.NON_FINITE,
                                                 CommonCode.OUTSIDE_JOINT_RANGE}
        assert verdict.code != GuardCode.TIMING_FAILED, verdict.reason  # a checked motion is timed
        if verdict.index >= 0:  # the offending point is on the path (or its corner)
            offender = np.array([[verdict.x, verdict.y]])
            assert distance_to_polyline(offender, polyline)[0] <= blend + 1e-9
        return
    traj = verdict.trajectory
    # The joint limits at the setpoints, and (mean value theorem) between them.
    dt = np.diff(traj.times)[:, None]
    assert (np.abs(traj.velocities) <= np.array(config.max_joint_velocity)).all()
    assert (np.abs(traj.accelerations) <= np.array(config.max_joint_acceleration)).all()
    assert (np.abs(np.diff(traj.velocities, axis=0)) / dt
            <= np.array(config.max_joint_acceleration) * (1 + 1e-9)).all()
    assert (np.abs(np.diff(traj.accelerations, axis=0)) / dt
            <= np.array(config.max_joint_jerk) * (1 + 1e-9)).all()
    # Finer than the guard's check: at least 4 interpolated points per check spacing.
    step = np.linalg.norm(np.diff(traj.tool_points, axis=0), axis=1).max()
    per = max(8, int(math.ceil(4 * step / config.sample_spacing)))
    joints, peaks = quintic(traj, per, rates=True)
    # The interpolation the trajectory node plays keeps the joint limits too.
    for peak, name in zip(peaks, ('max_joint_velocity', 'max_joint_acceleration',
                                  'max_joint_jerk')):
        assert (peak <= np.array(getattr(config, name)) * (1 + 1e-6)).all(), (name, peak)
    if not verdict.blended_corners:  # the planned path is the polyline: within the chord
        audit_interpolation(machine, config, traj,
                            lambda p: distance_to_polyline(p, polyline), per)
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
    assert distance_to_polyline(tool_w, polyline).max() <= blend + config.chord_tolerance
    assert machine.work_area.contains(tool_w, tolerance=config.chord_tolerance + 1e-9).all()


DEMO = Path(__file__).resolve().parent.parent / 'examples' / 'demo_part.nc'


@pytest.mark.parametrize('preset', ['biglide1', 'biglide2', 'orthoglide'])
@pytest.mark.parametrize('feed', [None, 0.05])
def test_setpoints_of_the_demo_and_a_square_are_the_path(preset, feed):
    # Exact stops: the planned path is the polyline itself, so the quintic
    # interpolation (the test's own, through the test's own DK) must stay
    # within chord_tolerance of it, and inside the joint range.
    machine = preset_machine(preset)
    program = read_toolpath(str(DEMO))
    points = np.asarray(program.points)
    config = GuardConfig(lambda_min=0.333, lambda_max=3.003)
    w, h = machine.work_area.width, machine.work_area.height
    square = np.array([[0.2 * w, 0.2 * h], [0.8 * w, 0.2 * h], [0.8 * w, 0.8 * h],
                       [0.2 * w, 0.8 * h], [0.2 * w, 0.2 * h]])
    for poly, rate in ((points, feed or path_feed(program).feed_rate), (square, feed or 0.25)):
        verdict = Guard(machine, config).plan(poly[0], poly[1:], feed_rate=rate)
        assert verdict.accepted, verdict.reason
        traj = verdict.trajectory
        audit_interpolation(machine, config, traj, lambda p: distance_to_polyline(p, poly), 16)
        # Every vertex is a setpoint at rest, exactly on the vertex.
        base = machine.work_area.to_base
        ik = kin.inverse_kinematics(machine.geometry, base(poly))[0]
        for q in ik:
            hit = np.linalg.norm(traj.positions - q, axis=1).min()
            assert hit < 1e-12


# config/common.yaml's ik_node section (the guard's values the nodes run with).
IK_NODE_CONFIG = dict(lambda_min=0.333, lambda_max=3.003, parallel_margin=0.1, serial_margin=0.1,
                      sample_spacing=1e-3, chord_tolerance=1e-6, feed_rate=0.05,
                      max_tool_acceleration=0.5, max_tool_jerk=5.0, blend_tolerance=2e-5,
                      blend_max_angle=1.0472, max_joint_velocity=(0.5, 0.5),
                      max_joint_acceleration=(2.0, 2.0), max_joint_jerk=(20.0, 20.0))


def test_the_audit_square_setpoints_are_the_path_as_the_follower_plays_them():
    # The outside audit (test_motion_pipeline::test_square_stops_exactly_at_
    # each_corner): the orthoglide, from the work-area centre around the 0.6 m
    # square at 0.05 m/s, exact stops.  ~34 setpoints over 57.5 s, so the
    # intervals last seconds and only the quintic of (p, v, a) holds the
    # chord: every interval's quintic (the test's own, through its own DK),
    # 256 points per interval, within chord_tolerance of the polyline.
    from pkm_control.runtime.config import FollowerConfig, JointLimits
    from pkm_control.runtime.setpoint import validate_setpoint
    machine = preset_machine('orthoglide')
    config = GuardConfig(**IK_NODE_CONFIG)
    w, h = machine.work_area.width, machine.work_area.height
    start = np.array([0.5 * w, 0.5 * h])
    square = np.array([[0.2, 0.2], [0.8, 0.2], [0.8, 0.8], [0.2, 0.8], [0.2, 0.2]])
    polyline = np.vstack([start, square])
    verdict = Guard(machine, config).plan_path(start, square)
    assert verdict.accepted and verdict.exact_stops == 5, verdict.reason
    traj = verdict.trajectory
    per = 256
    joints, _ = audit_interpolation(machine, config, traj,
                                    lambda p: distance_to_polyline(p, polyline), per)
    # The follower's curve is this one: the setpoint with its accelerations
    # (as trajectory_node receives JointTrajectoryPoint.accelerations),
    # sampled at the same times.
    follower = FollowerConfig(joint_range=machine.geometry.joint_range,
                              limits=JointLimits(config.max_joint_velocity,
                                                 config.max_joint_acceleration,
                                                 config.max_joint_jerk),
                              geometry=machine.geometry)
    times = np.concatenate([(traj.times[:-1, None] + np.linspace(0.0, 1.0, per + 1)[:-1]
                             * np.diff(traj.times)[:, None]).ravel(), traj.times[-1:]])

    def played(accelerations):
        setpoint, outcome = validate_setpoint(follower, ('rho1', 'rho2'), traj.times.tolist(),
                                              traj.positions.tolist(),
                                              traj.velocities.tolist(),
                                              accelerations=accelerations)
        assert outcome.ok, outcome.reason
        return np.array([setpoint.position(t) for t in times])

    assert np.abs(played(traj.accelerations.tolist()) - joints).max() < 1e-12
    # What the audit saw (18.7 um off the top edge 35.2 s in): the same knots
    # without their accelerations, the cubic.  The check above must see it.
    cubic_w = machine.work_area.to_workpiece(closed_form_dk(machine.geometry, played(None)))
    assert distance_to_polyline(cubic_w, polyline).max() > 10 * config.chord_tolerance


def test_the_biglide1_demo_setpoints_sampled_every_cycle_keep_the_joint_limits():
    # The outside audit (test_motion_pipeline::test_demo_at_its_feed_plays_
    # the_programmed_path[biglide1]): the demo at its 0.25 m/s from the work-
    # area centre with ik_node's config, 537 setpoints over 40.06 s.  Sampled
    # as the trajectory node samples them (every 2 ms, the quintic of p, v, a)
    # the command's divided differences stay within the joint limits + 1 %:
    # jerk 16.5 / 14.5 m/s^3 of 20 (the quintic's peak bound 19.4 / 19.5).
    # The 37.6 m/s^3 the audit reported came from its stamps (float epoch
    # seconds, ~2.4e-7 s; see test_plugin), not from these setpoints.
    from pkm_control.runtime.config import FollowerConfig, JointLimits
    from pkm_control.runtime.setpoint import validate_setpoint
    machine = preset_machine('biglide1')
    program = read_toolpath(str(DEMO))
    config = GuardConfig(**dict(IK_NODE_CONFIG, feed_rate=0.25))
    w, h = machine.work_area.width, machine.work_area.height
    start = np.array([0.5 * w, 0.5 * h])
    verdict = Guard(machine, config).plan_path(start, np.asarray(program.points),
                                               feed_rate=path_feed(program).feed_rate)
    assert verdict.accepted, verdict.reason
    traj = verdict.trajectory
    limits = JointLimits(config.max_joint_velocity, config.max_joint_acceleration,
                         config.max_joint_jerk)
    follower = FollowerConfig(joint_range=machine.geometry.joint_range, limits=limits,
                              geometry=machine.geometry)
    setpoint, outcome = validate_setpoint(follower, ('rho1', 'rho2'), traj.times.tolist(),
                                          traj.positions.tolist(), traj.velocities.tolist(),
                                          accelerations=traj.accelerations.tolist())
    assert outcome.ok, outcome.reason
    period = 2e-3
    for phase in (0.0, 0.37 * period):
        t = np.arange(phase, traj.times[-1] + 0.1, period)
        q = np.array([setpoint.position(x) for x in t])
        for order, limit in enumerate((config.max_joint_velocity,
                                       config.max_joint_acceleration,
                                       config.max_joint_jerk), start=1):
            rate = np.abs(np.diff(q, order, axis=0)).max(axis=0) / period ** order
            assert (rate <= 1.01 * np.asarray(limit)).all(), (phase, order, rate)


def test_tool_point_is_the_direct_kinematics_in_the_workpiece_frame():
    # The start of every request: the closed form of direct kinematics (the
    # plain-float one) taken to {w} by the work area's own rotation here,
    # z the Z slide's; no point where the struts cannot close.
    machine = preset_machine('orthoglide')
    guard = Guard(machine, GuardConfig(z_range=(-0.1, 0.1)))
    area = machine.work_area
    c, s = math.cos(area.angle), math.sin(area.angle)
    span = machine.geometry.joint_range
    for rho1, rho2 in [(0.3 * span, 0.6 * span), (0.9 * span, 0.2 * span), (0.5, 0.5)]:
        xb, yb = kin.direct_kinematics_point(machine.geometry, rho1, rho2)
        dx, dy = xb - area.origin[0], yb - area.origin[1]
        expected = (dx * c + dy * s, -dx * s + dy * c)
        assert guard.tool_point([rho1, rho2]) == pytest.approx(expected, abs=1e-12)
        assert guard.tool_point([rho1, rho2, 0.04]) == pytest.approx((*expected, 0.04),
                                                                     abs=1e-12)
    far = machine.geometry.base_length + 4.0 * machine.geometry.strut_length
    assert np.isnan(guard.tool_point([-far, far])).all()


# Found by a search of test_guard's arcs: 36 chords of 26 um on an arc, slow
# joints.  Merging knots closer than MIN_SETPOINT_STEP left an interval across
# a jump of the profile's jerk that the quintic did not follow within the
# joint jerk limit and that was too short to cut (test_guard's property test
# met such a case on micrometre chords): TIMING_FAILED.
JERK_EDGE_START = (0.31229722248038444, 0.505282100858733)
JERK_EDGE_POSES = [
    (0.3123230407757652, 0.5052875903346422),
    (0.3123488600079249, 0.5052930719053579),
    (0.31237468017505093, 0.5052985455707223),
    (0.3124005012753308, 0.5053040113305776),
    (0.3124263233069521, 0.5053094691847666),
    (0.312452146268102, 0.5053149191331325),
    (0.31247797015696815, 0.5053203611755186),
    (0.31250379497173775, 0.5053257953117688),
    (0.31252962071059825, 0.5053312215417274),
    (0.31255544737173696, 0.5053366398652389),
    (0.3125812749533411, 0.5053420502821482),
    (0.31260710345359805, 0.5053474527923008),
    (0.31263293287069494, 0.5053528473955421),
    (0.31265876320281905, 0.5053582340917183),
    (0.3126845944481576, 0.5053636128806759),
    (0.31271042660489773, 0.5053689837622616),
    (0.3127362596712266, 0.5053743467363226),
    (0.31276209364533125, 0.5053797018027065),
    (0.3127879285253989, 0.505385048961261),
    (0.3128137643096165, 0.5053903882118346),
    (0.31283960099617114, 0.5053957195542759),
    (0.31286543858324983, 0.5054010429884337),
    (0.3128912770690395, 0.5054063585141576),
    (0.31291711645172726, 0.5054116661312972),
    (0.31294295672949995, 0.5054169658397027),
    (0.31296879790054455, 0.5054222576392247),
    (0.3129946399630478, 0.5054275415297139),
    (0.3130204829151968, 0.5054328175110215),
    (0.3130463267551782, 0.5054380855829992),
    (0.3130721714811789, 0.5054433457454989),
    (0.3130980170913856, 0.505448597998373),
    (0.3131238635839852, 0.5054538423414742),
    (0.31314971095716443, 0.5054590787746555),
    (0.3131755592091099, 0.5054643072977703),
    (0.3132014083380084, 0.5054695279106725),
    (0.31322725834204657, 0.5054747406132163),
]


def test_an_interval_across_a_jerk_jump_too_short_to_cut_gets_its_phase_edge_as_a_knot(
        monkeypatch):
    from pkm_control.planning import setpoints as setpoints_module
    config = GuardConfig(feed_rate=0.01, max_tool_acceleration=2.0, max_tool_jerk=20.0,
                         max_joint_velocity=(0.1, 0.1), max_joint_acceleration=(0.4, 0.4),
                         max_joint_jerk=(4.0, 4.0), blend_tolerance=2e-05)
    verdict = Guard(ORTHO, config).plan_path(JERK_EDGE_START, JERK_EDGE_POSES)
    assert verdict.accepted, verdict.reason
    t = verdict.trajectory
    jerk = np.abs(np.diff(t.accelerations, axis=0)) / np.diff(t.times)[:, None]
    assert (jerk <= 4.0 * 1.01).all(), jerk.max()
    # The first try alone (knots merged as before) refuses it.
    placer = setpoints_module.SetpointPlacer
    monkeypatch.setattr(placer, 'place', lambda self, path, timed, zp=None:
                        self._place(path, timed, zp, False))
    refused = Guard(ORTHO, config).plan_path(JERK_EDGE_START, JERK_EDGE_POSES)
    assert refused.code == GuardCode.TIMING_FAILED and 'beyond the joint limits' in \
        refused.reason, refused.reason
