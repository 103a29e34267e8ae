"""The timing's rounds: what they reuse between rounds changes nothing, and the result holds.

The workload is a CAM-like one: a spiral of 0.1 mm chords whose vertices
are rounded to 0.1 um (four decimals in mm, as posts write them), blended
within 20 um.  The rounding makes the blends' curvature jitter, so the
sliders' jerk limits slow most of the pieces, each by its own factor, and
the timing takes several rounds: the case in which the rounds reuse zones
timed before, and the first round's guess is refined only where it matters.
"""

import math

import numpy as np
import pytest

from pkm_control.machine import preset_machine
from pkm_control.planning import Guard, GuardConfig
from pkm_control.planning import kernels
from pkm_control.planning import timing as timing_module
from pkm_control.planning.blending import blend_polyline
from pkm_control.planning.guard import motion_segments
from pkm_control.planning.profiles import (RETRY_SPEED_ALLOWANCE, PathProfiles, ProfileMaker,
                                           Zones, plan_zones, reach, zone_matches)
from pkm_control.planning.timing import StartSpeedError

FEED = 0.1  # m/s
BLEND = 2e-5  # m


def rounded_spiral(machine, chords=600, chord=1e-4):
    """An Archimedean spiral around the work area's centre, vertices rounded to 0.1 um."""
    w, h = machine.work_area.width, machine.work_area.height
    radius, pitch = 0.05, 2e-3
    theta, points = 0.0, []
    for _ in range(chords + 1):
        r = radius + pitch * theta / (2 * math.pi)
        points.append((w / 2 + r * math.cos(theta), h / 2 + r * math.sin(theta)))
        theta += chord / r
    return np.round(np.array(points), 7)


def blended_spiral(chords=600):
    """(orthoglide guard, the rounded spiral's points, its path blended within BLEND)."""
    machine = preset_machine('orthoglide')
    guard = Guard(machine, GuardConfig(blend_tolerance=BLEND))
    points = rounded_spiral(machine, chords)
    segments = motion_segments(points[0], points[1:], 1e-9 * machine.geometry.strut_length)
    return guard, points, blend_polyline(*segments, BLEND, guard.config.blend_max_angle)


@pytest.fixture(scope='module')
def timed():
    guard, _, path = blended_spiral()
    return guard, path, guard.timer.time(path, FEED)


def test_the_workload_needs_several_rounds_of_slowing(timed):
    guard, path, result = timed
    slowed = result.scale > 1.0 + 1e-9
    # Most pieces slowed, by factors that differ: one zone each, rounds to settle.
    assert slowed.mean() > 0.5
    assert len(np.unique(np.round(result.scale[slowed], 6))) > 50
    assert len(result.zones.first) > 100


def test_reusing_unchanged_zones_gives_what_evaluating_every_zone_gives(timed, monkeypatch):
    guard, path, result = timed
    monkeypatch.setattr(timing_module, '_same_zones',
                        lambda before, zones: np.zeros(len(zones.first), dtype=bool))
    again = guard.timer.time(path, FEED)
    for name in ('caps', 'scale', 'limit'):
        assert np.array_equal(getattr(again, name), getattr(result, name)), name
    for name in ('first', 'last', 'v_start', 'v_end'):
        assert np.array_equal(getattr(again.zones, name), getattr(result.zones, name)), name
    assert np.array_equal(again.profiles.durations, result.profiles.durations)


def test_joint_rates_on_a_grid_ten_times_finer_stay_within_the_limits(timed):
    """The numpy reference of the joint rates (not the kernels the timer uses), densely."""
    guard, path, result = timed
    cfg = guard.config
    prof, zones = result.profiles, result.zones
    edges = prof.edges
    zone = np.repeat(np.arange(len(edges)), 200)
    times = (np.tile(np.linspace(0.0, 1.0, 200), len(edges)) * edges[zone, -1])
    rates = guard.timer.joint_rates(path, zones, prof, zone, times)
    ratio = max(float((np.abs(rates.velocities) / cfg.max_joint_velocity[:2]).max()),
                float((np.abs(rates.accelerations) / cfg.max_joint_acceleration[:2]).max()),
                float((np.abs(rates.jerks) / cfg.max_joint_jerk[:2]).max()))
    # The jerk limits are what slowed the path: it runs close to them, not over.
    assert 0.9 < ratio <= 1.0 + 1e-9


def test_the_compiled_knot_passes_are_the_reference_passes():
    rng = np.random.default_rng(7)
    count = 400
    room = rng.uniform(0.0, 2e-3, count)
    room[rng.random(count) < 0.05] = 0.0
    acc = rng.uniform(0.5, 5.0, count)
    jerk = rng.uniform(10.0, 500.0, count)
    end_stop = rng.random(count) < 0.1
    end_stop[-1] = True
    start_stop = np.concatenate([[True], end_stop[:-1]])
    knots = np.zeros(count + 1)
    knots[1:-1] = np.where(end_stop[:-1], 0.0, rng.uniform(0.0, 0.2, count - 1))
    expected = knots.copy()
    for z in np.flatnonzero(~end_stop):
        expected[z + 1] = min(expected[z + 1], reach(expected[z], room[z], acc[z], jerk[z]))
    for z in np.flatnonzero(~start_stop)[::-1]:
        expected[z] = min(expected[z], reach(expected[z + 1], room[z], acc[z], jerk[z]))
    kernels.knot_passes(knots, start_stop, end_stop, room, acc, jerk)
    np.testing.assert_allclose(knots, expected, rtol=1e-12, atol=0.0)
    assert (knots[1:-1] < expected.max()).any() and (knots > 0).any()


def test_plan_zones_knots_allow_each_zone_its_speed_change(timed):
    """Each zone's end speed is reachable from its start within its length (reach)."""
    guard, path, result = timed
    z = result.zones
    for k in range(len(z.first)):
        low, high = sorted((z.v_start[k], z.v_end[k]))
        assert reach(low, z.lengths[k], z.accelerations[k], z.jerks[k]) >= high * (1 - 1e-9)


def test_refining_in_small_batches_gives_what_one_batch_gives(timed, monkeypatch):
    guard, path, result = timed
    monkeypatch.setattr(timing_module, 'REFINE_BATCH', 7)
    again = guard.timer.time(path, FEED)
    assert np.array_equal(again.scale, result.scale)
    assert np.array_equal(again.profiles.durations, result.profiles.durations)


def test_profiles_kept_from_the_round_before_are_the_profiles_timed_afresh(timed):
    guard, path, result = timed
    cfg = guard.config
    tiny = 1e-9 * guard.geometry.strut_length
    # The round before: the last third of the path slower (its zones and the
    # knots before it change, the rest do not).
    caps = result.caps / result.scale
    acc = cfg.max_tool_acceleration / result.scale ** 2
    jerk = cfg.max_tool_jerk / result.scale ** 3
    zones = plan_zones(path, caps, acc, jerk, tiny)
    slower = caps.copy()
    slower[-len(caps) // 3:] *= 0.8
    before = plan_zones(path, slower, acc, jerk, tiny)
    maker = guard.timer.profile_maker
    kept = maker.profiles(zones, (before, maker.profiles(before)))
    fresh = maker.profiles(zones)
    for name in ('durations', 'jerks', 'acc', 'vel', 'pos'):
        assert np.array_equal(getattr(kept, name), getattr(fresh, name)), name
    assert 0 < zone_matches(before, zones)[1].mean() < 1  # some kept, some timed again


def test_reach_is_the_speed_whose_jerk_limited_change_takes_exactly_the_length():
    # Its definition, in closed form: the change dv takes dv / a + a / j
    # (2 sqrt(dv / j) below dv = a^2 / j) at the mean speed.
    rng = np.random.default_rng(3)
    for _ in range(500):
        v, length = rng.uniform(0.0, 0.3), rng.uniform(1e-6, 0.05)
        a, j = rng.uniform(0.2, 5.0), rng.uniform(2.0, 500.0)
        dv = reach(v, length, a, j) - v
        duration = dv / a + a / j if dv > a * a / j else 2.0 * math.sqrt(dv / j)
        assert (v + dv / 2.0) * duration == pytest.approx(length, rel=1e-9)


def test_pieces_held_below_their_cap_are_slowed_without_slowing_the_whole_motion(monkeypatch):
    # A blend piece whose own cap is high but whose neighbours' knots hold
    # it slower is not slowed by a lower cap until the cap is below its
    # speed: the rounds used to shrink such a cap a few percent a round, run
    # out, and slow the whole motion as one (here by 1.3 %).  Its speed is
    # now capped at what its zone reached, over the factor.
    guard, _, path = blended_spiral()

    def slowed(self, scale):
        raise AssertionError(f'the motion was slowed as a whole by {np.max(scale):.4f}')
    monkeypatch.setattr(PathProfiles, 'slowed', slowed)
    result = guard.timer.time(path, FEED)
    assert (result.scale > 1.0).any()
    held = np.isfinite(result.held)
    assert held.any()
    # A held piece runs within its held cap: at most the speed its zone reached.
    top = result.profiles.speed_range()[1][result.zones.zone_of]
    assert (top[held] <= result.held[held] * (1.0 + 1e-9)).all()


def test_a_zone_that_ends_at_its_speed_cap_is_timed():
    # bench/program_scale.py at 20 000 lines was refused, TIMING_FAILED: Ruckig
    # failed on this 0.1 mm zone, whose end speed is its cap (the Ruckig
    # notes: a target exactly at the velocity limit can fail).  The retries
    # now raise the cap by RETRY_SPEED_ALLOWANCE.
    v0, v1, length = 0.02680569778614334, 0.026806074247668232, 0.00010600077762483716
    acc, jerk = 0.035928277235747014, 0.0963096067172243
    one = np.array
    zones = Zones(first=one([0]), last=one([0]), zone_of=one([0]), offsets=one([0.0]),
                  lengths=one([length]), caps=one([v1]), accelerations=one([acc]),
                  jerks=one([jerk]), v_start=one([v0]), v_end=one([v1]),
                  start_stop=one([False]), end_stop=one([False]), spans=one([0]))
    prof = ProfileMaker().profiles(zones)
    s, sd, sdd, _ = prof.state(np.array([0, 0]), np.array([0.0, prof.durations.sum()]))
    assert s[1] == pytest.approx(length, rel=1e-9)
    assert sd == pytest.approx([v0, v1], rel=1e-12)
    assert np.abs(sdd).max() < 1e-9
    assert prof.speed_range()[1][0] <= v1 * (1.0 + RETRY_SPEED_ALLOWANCE)


def test_plan_zones_starts_a_continued_motion_at_its_speed():
    guard, _, path = blended_spiral(200)
    cfg = guard.config
    caps = np.full(path.count, 0.05)
    acc = np.full(path.count, cfg.max_tool_acceleration)
    jerk = np.full(path.count, cfg.max_tool_jerk)
    zones = plan_zones(path, caps, acc, jerk, 1e-9, start_speed=0.04)
    assert zones.v_start[0] == 0.04 and not zones.start_stop[0]
    # Above the first zone's cap: kept at the cap (the caller sees it lowered).
    assert plan_zones(path, caps, acc, jerk, 1e-9, start_speed=0.07).v_start[0] == 0.05
    # A zone ends where a break says, at speed.
    breaks = np.zeros(path.count, dtype=bool)
    breaks[50] = True
    broken = plan_zones(path, caps, acc, jerk, 1e-9, breaks=breaks)
    k = int(np.flatnonzero(broken.last == 50)[0])
    assert not broken.end_stop[k] and broken.v_end[k] > 0.0
    assert broken.first[k + 1] == 51


def test_a_continued_motion_the_path_cannot_keep_is_refused_with_its_speed():
    guard, _, path = blended_spiral(200)
    with pytest.raises(StartSpeedError, match='cannot continue at 0.2 m/s'):
        guard.timer.time(path, FEED, start_speed=0.2)  # above the feed
    kept = guard.timer.time(path, FEED, start_speed=0.01)
    assert kept.zones.v_start[0] == pytest.approx(0.01, rel=1e-12)


def test_micrometre_pieces_whose_held_caps_split_their_zone_are_still_admitted():
    # Found by test_guard's property test: 27 collinear pieces of 1.45 um on a
    # biglide2 with slow joints.  With the held pieces' caps the rounds split
    # the one zone into 15 whose short phases the quintic between two knots
    # 0.2 ms apart (MIN_SETPOINT_STEP) followed beyond the joint jerk limit:
    # TIMING_FAILED.  The guard now times such a path again without them.
    from pkm_control.kinematics import Geometry, WorkArea
    from pkm_control.machine import Machine
    geometry = Geometry(alpha1=math.pi / 2, alpha2=math.pi / 2, base_length=0.4588314677411235,
                        strut_length=1.0, joint_range=0.52924, working_mode=(1, 1),
                        assembly_mode=1)
    machine = Machine(name='biglide2-test', geometry=geometry,
                      work_area=WorkArea(center=(0.2, 1.2), angle=0.0, width=3.0, height=3.0),
                      lambda_min=1 / 3, lambda_max=3.0)
    config = GuardConfig(lambda_min=1 / 3, lambda_max=3.01, feed_rate=0.01,
                         max_joint_velocity=(0.015, 0.015), max_joint_acceleration=(0.06, 0.06),
                         max_joint_jerk=(0.6, 0.6), blend_tolerance=2e-05)
    start = np.array([1.52941573, 1.29979053])
    x = start[0] - 1.4484e-6 * np.arange(1, 28)
    poses = np.column_stack([x, np.full(27, start[1])])
    verdict = Guard(machine, config).plan_path(start, poses)
    assert verdict.accepted, verdict.reason
    jerk = np.abs(np.diff(verdict.trajectory.accelerations, axis=0)) / \
        np.diff(verdict.trajectory.times)[:, None]
    assert (jerk <= 0.6 * 1.01).all()
