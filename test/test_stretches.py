"""A certified path timed stretch by stretch: one continuous motion, within every limit.

The workload is test_timing's: a spiral of 0.1 mm chords rounded to 0.1 um
and blended within 20 um, whose jerk limits slow most pieces each by its own
factor.  The audit is the test's own: the quintic Hermite of the published
knots (position, velocity, acceleration) evaluated here, its direct
kinematics written here, its derivatives in closed form.
"""

import math

import numpy as np
import pytest

from pkm_control.machine import preset_machine
from pkm_control.planning import Guard, GuardConfig
from pkm_control.planning.stretches import Stretches, braking_distance
from pkm_control.planning.profiles import TimingError
from pkm_control.planning.timing import StartSpeedError

from test_timing import BLEND, FEED, blended_spiral, rounded_spiral

CHORDS = 1500
STRETCH = 300   # pieces: about five stretches
TAIL = 100      # pieces; the braking distance makes the look-ahead longer
U = np.linspace(0.0, 1.0, 11)


def direct_kinematics(geometry, rho) -> np.ndarray:
    """Tool points (N, 2) in the base frame (m) of slider positions rho (N, 2) (m).

    P lies on the circles of radius L around C = rho1 u1 and D = B + rho2 u2:
    the midpoint of CD plus (assembly mode) h times the left normal of C -> D.
    """
    u1 = np.array([math.cos(geometry.alpha1), math.sin(geometry.alpha1)])
    u2 = np.array([math.cos(geometry.alpha2), math.sin(geometry.alpha2)])
    c = rho[:, :1] * u1
    d = np.array([geometry.base_length, 0.0]) + rho[:, 1:] * u2
    cd = d - c
    dist = np.hypot(cd[:, 0], cd[:, 1])
    h = np.sqrt(geometry.strut_length ** 2 - 0.25 * dist ** 2)
    left = np.stack([-cd[:, 1], cd[:, 0]], axis=1) / dist[:, None]
    return 0.5 * (c + d) + geometry.assembly_mode * h[:, None] * left


def quintic(times, p, v, a):
    """Per interval and joint the quintic Hermite's coefficients in u = (t - t0) / h.

    (intervals, 6, joints), and h (intervals,).
    """
    h = np.diff(times)[:, None]
    dp = p[1:] - p[:-1]
    v0, v1, a0, a1 = v[:-1] * h, v[1:] * h, a[:-1] * h * h, a[1:] * h * h
    c = [p[:-1], v0, 0.5 * a0,
         10 * dp - 6 * v0 - 4 * v1 - 1.5 * a0 + 0.5 * a1,
         -15 * dp + 8 * v0 + 7 * v1 + 1.5 * a0 - a1,
         6 * dp - 3 * v0 - 3 * v1 - 0.5 * a0 + 0.5 * a1]
    return np.stack(c, axis=1), h[:, 0]


def evaluate(c, h, order):
    """Time derivative ``order`` of the quintics at U: (intervals, len(U), joints)."""
    out = np.zeros((c.shape[0], len(U), c.shape[2]))
    for k in range(order, 6):
        factor = math.factorial(k) / math.factorial(k - order)
        out += factor * c[:, None, k, :] * (U ** (k - order))[None, :, None]
    return out / h[:, None, None] ** order


@pytest.fixture(scope='module')
def workload():
    guard, points, path = blended_spiral(CHORDS)
    return guard.machine, guard, points, path


def stretched(guard, path, **kwargs):
    stretches = Stretches(guard.timer, guard.setpoints, path, FEED, stretch_pieces=STRETCH,
                          tail_pieces=TAIL, **kwargs)
    return stretches, list(stretches)


def joined(parts):
    """The parts' knots as one motion (each part's first knot is the last one's)."""
    names = ('times', 'positions', 'velocities', 'accelerations')
    return [np.concatenate([getattr(parts[0].samples, n)]
                           + [getattr(p.samples, n)[1:] for p in parts[1:]]) for n in names]


def audit(machine, guard, points, parts):
    """The motion's interpolation on the path and within the joint limits, by this module."""
    cfg = guard.config
    for before, after in zip(parts[:-1], parts[1:]):
        assert after.first == before.stop
        for name in ('times', 'positions', 'velocities', 'accelerations'):
            assert np.array_equal(getattr(before.samples, name)[-1],
                                  getattr(after.samples, name)[0]), name
    times, p, v, a = joined(parts)
    assert (np.diff(times) > 0).all()
    c, h = quintic(times, p, v, a)
    rho = evaluate(c, h, 0).reshape(-1, 2)
    tool = machine.work_area.to_workpiece(direct_kinematics(machine.geometry, rho))
    # The distance to the polyline's segments near each interval's (its
    # knots' pose index, +-3: a wrong index only makes the distance larger).
    segments = np.concatenate([parts[0].samples.segments]
                              + [q.samples.segments[1:] for q in parts[1:]])[:-1]
    near = np.clip(np.repeat(segments, len(U))[:, None] + np.arange(-3, 4), 0,
                   len(points) - 2)
    a0, ab = points[near], points[near + 1] - points[near]
    along = np.clip(((tool[:, None, :] - a0) * ab).sum(axis=2) / (ab * ab).sum(axis=2), 0, 1)
    distance = np.linalg.norm(tool[:, None, :] - a0 - along[..., None] * ab, axis=2).min(axis=1)
    # The blends leave the polyline by up to BLEND; the setpoints the blended
    # path by up to chord_tolerance.
    assert distance.max() <= BLEND + cfg.chord_tolerance + 1e-9, distance.max()
    for order, name in ((1, 'max_joint_velocity'), (2, 'max_joint_acceleration'),
                        (3, 'max_joint_jerk')):
        peak = np.abs(evaluate(c, h, order)).max(axis=(0, 1))
        assert (peak <= np.array(getattr(cfg, name)[:2]) * (1.0 + 1e-6)).all(), (name, peak)
    assert np.array_equal(v[0], [0.0, 0.0]) and np.array_equal(v[-1], [0.0, 0.0])
    return times


def test_the_stretches_make_one_motion_on_the_path_within_the_joint_limits(workload):
    machine, guard, points, path = workload
    stretches, parts = stretched(guard, path)
    assert len(parts) >= 4 and stretches.rests == 0
    assert parts[0].first == 0 and parts[-1].stop == path.count and parts[-1].last
    assert not any(p.rest for p in parts)
    times = audit(machine, guard, points, parts)
    # Between the parts the tool moves on at speed.
    for part in parts[:-1]:
        assert np.abs(part.samples.velocities[-1]).max() > 1e-3
    # No slower than the whole path timed at once (each is a verified timing
    # of its own; here the stretches came out 6 % faster).
    whole = guard.setpoints.place(path, guard.timer.time(path, FEED))[0]
    assert times[-1] <= whole.times[-1] * 1.01


def test_the_look_ahead_is_at_least_two_braking_distances(workload):
    machine, guard, points, path = workload
    cfg = guard.config
    stretches = Stretches(guard.timer, guard.setpoints, path, FEED, stretch_pieces=STRETCH,
                          tail_pieces=TAIL)
    c, e = stretches._bounds(0)
    assert c == STRETCH and e - c >= TAIL
    brake = braking_distance(FEED, cfg.max_tool_acceleration, cfg.max_tool_jerk)
    assert path.offsets[e - 1] + path.lengths[e - 1] - path.offsets[c] >= 2 * brake


def test_a_stretch_that_cannot_go_on_at_speed_stops_at_the_end_of_the_look_ahead(workload,
                                                                                  monkeypatch):
    machine, guard, points, path = workload
    real = guard.timer.time
    calls = []

    def time(*args, **kwargs):
        calls.append(kwargs.get('start_speed', 0.0))
        if len(calls) == 2:
            raise StartSpeedError(kwargs['start_speed'], 'refused by the test')
        return real(*args, **kwargs)
    monkeypatch.setattr(guard.timer, 'time', time)
    stretches, parts = stretched(guard, path)
    assert stretches.rests == 1
    # The first stretch's look-ahead was committed: it ends at rest, and the
    # next stretch starts from rest where it ended.
    assert parts[1].rest and not parts[0].rest
    assert np.array_equal(parts[1].samples.velocities[-1], [0.0, 0.0])
    assert np.array_equal(parts[1].samples.accelerations[-1], [0.0, 0.0])
    assert calls[2] == 0.0 and calls[1] > 0.0
    audit(machine, guard, points, parts)


def test_a_streamed_plan_with_z_moves_comes_in_chunks_that_make_one_motion():
    # A plunge, a blended run of 1200 rounded chords, a retract: Guard.plan
    # with stream=True certifies it whole and hands out the first chunk; the
    # chunks share their boundary knots and end moving, but for the last.
    machine = preset_machine('orthoglide')
    guard = Guard(machine, GuardConfig(blend_tolerance=BLEND, z_range=(-0.05, 0.05),
                                       stretch_pieces=200))
    xy = rounded_spiral(machine, 1200)
    poses = np.vstack([[*xy[0], -0.001], np.column_stack([xy[1:], np.full(1200, -0.001)]),
                       [*xy[-1], 0.002]])
    start = [*xy[0], 0.002]
    verdict = guard.plan(start, poses, feed_rate=FEED, stream=True)
    assert verdict.accepted and verdict.stream is not None, verdict.reason
    assert 'timed in stretches' in verdict.reason and math.isnan(verdict.duration)
    chunks = [verdict.trajectory]
    while not verdict.stream.done:
        chunks.append(verdict.stream.next_chunk())
    assert verdict.stream.next_chunk() is None and len(chunks) >= 4
    for before, after in zip(chunks[:-1], chunks[1:]):
        assert np.abs(before.velocities[-1]).max() > 0.0  # windows never end at rest inside
        for name in ('times', 'positions', 'velocities', 'accelerations', 'tool_points'):
            assert np.array_equal(getattr(before, name)[-1], getattr(after, name)[0]), name
        assert (np.diff(after.times) > 0).all()
    assert verdict.stream.setpoints == sum(len(c.times) for c in chunks) - (len(chunks) - 1)
    # The same motion as the plan timed whole: the same start, end and z moves.
    whole = guard.plan(start, poses, feed_rate=FEED)
    assert whole.stream is None and math.isfinite(whole.duration)
    last = chunks[-1]
    np.testing.assert_array_equal(last.positions[-1], whole.trajectory.positions[-1])
    np.testing.assert_array_equal(chunks[0].positions[0], whole.trajectory.positions[0])
    assert last.times[-1] <= whole.duration * 1.01
    # A motion of at most 3 x stretch_pieces pieces is timed whole.
    short = guard.plan(start, poses[:20], feed_rate=FEED, stream=True)
    assert short.accepted and short.stream is None and math.isfinite(short.duration)


def test_parts_that_meet_on_knots_equal_up_to_round_off_are_joined(workload):
    # bench/program_scale.py: at one zone knot the two parts' accelerations
    # differed by 6e-9 m/s^2 (the profiles' zero end acceleration, up to
    # Ruckig's round-off); a real mismatch is refused.
    machine, guard, points, path = workload
    stretches = Stretches(guard.timer, guard.setpoints, path, FEED, stretch_pieces=STRETCH,
                          tail_pieces=TAIL)
    first = next(stretches)
    knot = stretches._knot  # the knot the second part starts on
    second = next(stretches)
    assert np.array_equal(first.samples.accelerations[-1], second.samples.accelerations[0])
    stretches._knot = (knot[0], knot[1], knot[2], knot[3] + 6e-9, knot[4], knot[5])
    joined = stretches._joined(second.samples)
    np.testing.assert_array_equal(joined.accelerations[0], knot[3] + 6e-9)
    stretches._knot = (knot[0], knot[1] + 1e-3, *knot[2:])
    with pytest.raises(TimingError, match="stretch join: the knot's positions differ"):
        stretches._joined(second.samples)
