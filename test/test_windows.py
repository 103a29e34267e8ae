"""Cutting certified setpoints into windows (pkm_control.planning.windows), no ROS.

Checked on the guard's own setpoints (a path with exact stops, so rest
knots inside the motion) and on hand-made samples: the windows put back
together are the samples exactly, neighbours share their boundary knot, no
boundary but the end is at rest, and each window respects its duration and
knot bounds (or says why not: a rest knot pushed the boundary on).  And
ik_node's pacing of them (:class:`pkm_control.ros.ik_motion.WindowFeed`,
plain Python) against fake path times.  And a late window played on guard
setpoints with knots at rest (runtime.playback): it pauses on them, not
along a rapid that uses a limit fully.
"""

import numpy as np
import pytest

from pkm_control.machine import preset_machine
from pkm_control.planning import Guard, GuardConfig
from pkm_control.planning.verdict import JointSamples
from pkm_control.planning.windows import MIN_WINDOW_KNOTS, cut_windows
from pkm_control.ros.ik_motion import WindowFeed

MACHINE = preset_machine('orthoglide')
AREA = MACHINE.work_area
CENTRE = np.array([AREA.width / 2, AREA.height / 2])


def guard_samples():
    """A certified motion with two exact stops inside it."""
    guard = Guard(MACHINE, GuardConfig(lambda_min=0.333, lambda_max=3.003, feed_rate=0.1))
    poses = CENTRE + np.array([[0.05, 0.0], [0.05, 0.05], [-0.02, 0.05]])
    verdict = guard.plan(CENTRE, poses)
    assert verdict.accepted, verdict.reason
    return verdict.trajectory


def at_rest(samples, i):
    return not (samples.velocities[i].any() or samples.accelerations[i].any())


def hand_samples(moving):
    """Samples 10 ms apart, at rest where ``moving`` is False (the ends always at rest)."""
    n = len(moving)
    flags = np.asarray(moving, dtype=bool)
    flags[[0, -1]] = False
    velocities = np.where(flags[:, None], 0.1, 0.0) * np.ones((n, 2))
    return JointSamples(np.arange(n) * 0.01, np.cumsum(velocities, axis=0) * 0.01,
                        velocities, np.zeros((n, 2)), np.zeros((n, 2)), np.zeros(n, int))


def check(windows, duration, max_knots):
    """The properties every cut has; the number of bounds pushed on by a rest knot."""
    samples = windows.samples
    parts = [windows.window(k) for k in range(len(windows))]
    assert windows.bounds[0] == 0 and windows.bounds[-1] == len(samples.times) - 1
    assert (np.diff(windows.bounds) >= 1).all()
    for name in ('times', 'positions', 'velocities', 'accelerations', 'tool_points',
                 'segments'):
        whole = getattr(samples, name)
        joined = np.concatenate([getattr(parts[0], name)]
                                + [getattr(p, name)[1:] for p in parts[1:]])
        assert np.array_equal(joined, whole), name
    pushed = 0
    for k, (a, b) in enumerate(zip(parts, parts[1:])):
        assert a.times[-1] == b.times[0] and np.array_equal(a.positions[-1], b.positions[0])
        assert np.array_equal(a.velocities[-1], b.velocities[0])
        assert np.array_equal(a.accelerations[-1], b.accelerations[0])
        assert not at_rest(samples, windows.bounds[k + 1]), k
        assert windows.start_time(k + 1) == windows.end_time(k) == a.times[-1]
    for k, part in enumerate(parts):
        assert 2 <= len(part.times) <= max_knots, k
        span = part.times[-1] - part.times[0]
        if span > duration + 1e-12:
            # Longer only when it is the shortest window (two knots) or the
            # boundary was pushed on past a rest knot.
            pushed += 1
            assert len(part.times) == 2 or at_rest(samples, windows.bounds[k + 1] - 1), k
    return pushed


def test_a_short_motion_is_one_window():
    samples = guard_samples()
    windows = cut_windows(samples, samples.times[-1] + 1.0, 5000)
    assert len(windows) == 1 and windows.bounds.tolist() == [0, len(samples.times) - 1]
    check(windows, samples.times[-1] + 1.0, 5000)


@pytest.mark.parametrize('duration, max_knots', [(0.2, 5000), (0.05, 5000), (1.0, 7),
                                                 (0.3, MIN_WINDOW_KNOTS), (1e-4, 5000)])
def test_guard_setpoints_cut_and_joined_back(duration, max_knots):
    samples = guard_samples()
    rest_inside = [i for i in range(1, len(samples.times) - 1) if at_rest(samples, i)]
    assert len(rest_inside) == 2  # the two exact stops
    windows = cut_windows(samples, duration, max_knots)
    assert len(windows) > 3
    check(windows, duration, max_knots)


def test_a_rest_knot_at_the_cut_moves_the_boundary_to_the_next_moving_knot():
    moving = [True] * 40
    moving[10] = False   # the duration (0.1 s) ends exactly on it
    samples = hand_samples(moving)
    windows = cut_windows(samples, 0.1, 5000)
    assert windows.bounds[1] == 11
    assert check(windows, 0.1, 5000) >= 1
    # With the knot bound the boundary steps back instead.
    windows = cut_windows(samples, 0.1, 11)
    assert windows.bounds[1] == 9
    check(windows, 0.1, 11)


def test_a_run_of_rest_knots_stays_inside_one_window():
    moving = [True] * 30
    moving[5:9] = [False] * 4
    samples = hand_samples(moving)
    windows = cut_windows(samples, 0.06, MIN_WINDOW_KNOTS)
    assert not set(range(5, 9)) & set(windows.bounds.tolist())
    assert windows.bounds[-1] == 29


def test_bounds_out_of_range_are_refused():
    samples = guard_samples()
    with pytest.raises(ValueError, match='window_duration'):
        cut_windows(samples, 0.0, 5000)
    with pytest.raises(ValueError, match='window_max_knots'):
        cut_windows(samples, 1.0, 2)


def test_window_feed_hands_out_the_first_windows_then_paces_by_path_time():
    samples = guard_samples()
    windows = cut_windows(samples, 0.2, 5000)
    ends = [windows.end_time(k) for k in range(len(windows))]
    feed = WindowFeed(windows, lead=0.5)
    first = feed.first()
    # One message: the windows through the lead plus the first window (the
    # trajectory node judges a new open motion by its first message alone).
    k = next(k for k, end in enumerate(ends) if end >= 0.5 + ends[0])
    assert len(first) == 1 and first[0].times[0] == 0.0 and first[0].times[-1] == ends[k]
    assert np.array_equal(first[0].times, np.concatenate(
        [windows.window(0).times] + [windows.window(j).times[1:] for j in range(1, k + 1)]))
    assert feed.handed_end == ends[k] and feed.pending == len(windows) - k - 1
    ends = ends[k - 1:]  # from here on, as if the first message were windows 0 and 1
    # Not this motion's status, not all received yet, or enough ahead: nothing.
    assert feed.on_status('idle', 0.0, ends[1]) == []
    assert feed.on_status('moving', 0.0, ends[0]) == []
    assert feed.on_status('moving', ends[1] - 0.5, ends[1]) == []
    # Less than the lead left: windows until the lead is covered again.
    more = feed.on_status('paused', ends[1] - 0.1, ends[1])
    assert more and more[0].times[0] == ends[1]
    assert feed.handed_end - (ends[1] - 0.1) >= 0.5
    assert windows.end_time(k + len(more) - 1) - (ends[1] - 0.1) < 0.5
    handed = k + 1 + len(more)
    while feed.pending:
        end = feed.handed_end
        handed += len(feed.on_status('moving', end - 0.01, end))
    assert handed == len(windows) and feed.on_status('moving', 0.0, feed.handed_end) == []
    feed = WindowFeed(windows, lead=0.1)
    assert len(feed.first()) == 1
    feed.drop()
    assert feed.pending == 0 and feed.on_status('moving', 0.0, feed.handed_end) == []
    one = WindowFeed(cut_windows(samples, 100.0, 5000), lead=1e3)
    assert len(one.first()) == 1 and one.pending == 0


def test_a_closed_feed_ends_the_motion_only_where_the_follower_stopped_at_its_last_window():
    # The rest of a motion could not be timed: what was timed is handed out
    # as ever, and the motion ends once the follower stands at the end of the
    # last window, paused for want of the next (WINDOW_LATE).
    windows = cut_windows(guard_samples(), 0.2, 5000)
    feed = WindowFeed(windows, lead=0.1)
    feed.first()
    end = feed.handed_end
    assert not feed.stalled('paused', end, late=True)  # not closed: a window may come
    feed.close('timing failed')
    assert feed.closed == 'timing failed'
    assert not feed.stalled('paused', end, late=True)  # windows still to hand out
    while feed.pending:
        feed.on_status('paused', feed.handed_end, feed.handed_end, late=True)
    end = feed.handed_end
    assert not feed.stalled('moving', end, late=False)   # still playing up to it
    assert not feed.stalled('paused', end, late=False)   # a feed hold, not the end
    assert not feed.stalled('paused', end - 0.1, late=True)  # not all of it received
    assert feed.stalled('paused', end, late=True)


def test_window_feed_sends_the_next_window_to_a_follower_that_waits_for_it():
    # The follower's stop bound may exceed the lead: paused for want of a
    # window (WINDOW_LATE) with more than the lead still received, it must
    # get the next window, or both sides would wait for each other.
    windows = cut_windows(guard_samples(), 0.2, 5000)
    feed = WindowFeed(windows, lead=0.1)
    feed.first()
    end = feed.handed_end
    assert feed.on_status('paused', 0.0, end) == []
    late = feed.on_status('paused', 0.0, end, late=True)
    assert len(late) == 1 and late[0].times[0] == end


def cut_and_rapids():
    """Guard setpoints of cuts and rapid Z moves (the Z slide's jerk used fully), rests between."""
    from pkm_control.planning.program_run import StepKind, plan_program
    from pkm_control.program import interpret
    guard = Guard(MACHINE, GuardConfig(z_range=(-0.1, 0.1), lambda_min=0.333, lambda_max=3.003))
    text = 'G21 G90\nG1 X520 Y500 Z0 F1200\nG0 Z15\nG1 X540 F1200\nG0 Z-2\nG1 X560\nM30\n'
    start = np.array([0.5, 0.5, 0.0])
    plan, verdict = plan_program(guard, interpret(text, 'rest'), start, 0.2)
    assert verdict.accepted, verdict.reason
    return next(s for s in plan.steps if s.kind == StepKind.MOTION).verdict.trajectory


def three_joint_follower():
    from pkm_control.runtime.config import FollowerConfig, JointLimits
    from pkm_control.runtime.follower import TrajectoryFollower
    limits = JointLimits((0.5, 0.5, 0.25), (2.0, 2.0, 2.0), (20.0, 20.0, 20.0))
    return TrajectoryFollower(FollowerConfig(
        joint_range=MACHINE.geometry.joint_range, limits=limits, control_period=0.002,
        joint_names=('rho1', 'rho2', 'z'), z_range=(-0.1, 0.1)))


def test_an_open_first_message_with_a_knot_at_rest_after_its_start_is_long_enough():
    """Playback can pause on that knot: no stop along the rapid after it is needed.

    (The freecad program's first motion after its tool change was refused
    WINDOW_TOO_SHORT: 19 s of path time against a 30 s bound for a stop
    along its rapids.)
    """
    from pkm_control.runtime.feed import segment_peaks
    from pkm_control.runtime.setpoint import SetpointTrajectory
    from pkm_control.runtime.windows import stop_along_needs
    samples = cut_and_rapids()
    first_rest = next(i for i in range(1, len(samples.times)) if at_rest(samples, i))
    follower = three_joint_follower()
    limits = follower.config.limits

    def message(end):  # knots 0 .. end, open (the knot after a rest moves)
        assert not at_rest(samples, end)
        return SetpointTrajectory(samples.times[:end + 1], samples.positions[:end + 1],
                                  samples.velocities[:end + 1],
                                  accelerations=samples.accelerations[:end + 1])

    cut = message(first_rest - 1)  # the first cut, open, no knot at rest after its start
    assert stop_along_needs(cut, segment_peaks(cut), limits, 0.002, 1.0) > 0.0
    moving = next(i for i in range(first_rest, len(samples.times)) if not at_rest(samples, i))
    short = message(moving)  # just past the knot at rest, into the rapid
    assert stop_along_needs(short, segment_peaks(short), limits, 0.002, 1.0) == 0.0
    names = ('rho1', 'rho2', 'z')
    follower.feedback(0.0, names, short.positions[0], (0.0,) * 3)
    follower.tick(0.0)
    verdict = follower.submit(0.0, names, short.times, short.positions,
                              short.velocities, accelerations=short.accelerations)
    assert verdict.ok, verdict


def test_a_late_window_pauses_on_the_knot_at_rest_before_a_stretch_at_the_limits():
    """A cut, then a rapid Z move that uses the Z slide's jerk fully (no budget to slow there).

    The windows come only once playback waits for them.  It must not stop
    along the path for a window while a knot at rest lies ahead (a late
    window's stop, reckoned over the rapid, looked 5 to 13 s long: the
    freecad program on a loaded host stopped and started dozens of times,
    and the scale's reversals there ended in BEYOND_LIMITS); it pauses on
    that knot exactly, goes on at once when the window comes, and every
    step passes the command stream's limit check.
    """
    from pkm_control.runtime.config import FollowerConfig, JointLimits
    from pkm_control.runtime.playback import Playback
    from pkm_control.runtime.setpoint import SetpointTrajectory
    from pkm_control.runtime.stream import CommandStream

    samples = cut_and_rapids()
    rests = [samples.times[i] for i in range(1, len(samples.times) - 1) if at_rest(samples, i)]
    assert len(rests) >= 3
    windows = cut_windows(samples, 0.05, 5000)
    assert len(windows) > 10

    def setpoint(k):
        w = windows.window(k)
        return SetpointTrajectory(w.times, w.positions, w.velocities,
                                  accelerations=w.accelerations)

    period, lead = 0.002, 0.12
    limits = JointLimits((0.5, 0.5, 0.25), (2.0, 2.0, 2.0), (20.0, 20.0, 20.0))
    config = FollowerConfig(joint_range=MACHINE.geometry.joint_range, limits=limits,
                            control_period=period, joint_names=('rho1', 'rho2', 'z'),
                            z_range=(-0.1, 0.1))
    playback, stream = Playback(period), CommandStream(config)
    first = setpoint(0)
    stream.seed(list(first.positions[0]), [0.0] * 3, limits)
    stream.start_playing()
    playback.retarget(False, 1.0)

    class Joined:
        def at(self, target):
            return True

        def start_playing(self):
            pass

    assert playback.start(first, 0.0, Joined(), config).ok
    sent, t, pauses, positions, stops = 1, 0.0, [], [], 0
    while sent < len(windows) or playback.path_time < samples.times[-1]:
        assert t < 60.0, 'the motion did not end'
        # The sender keeps a short lead (enough for a stop along the cuts,
        # not along the rapids) and answers a wait at once.
        left = playback.setpoint.duration - playback.path_time
        if sent < len(windows) and (playback.still() or left < lead):
            if playback.resting:
                pauses.append(playback.path_time)
            playback.append(setpoint(sent), playback.path_time)
            playback.retarget(False, 1.0)
            sent += 1
        t += period
        was_starved = playback.starved
        ahead = playback.setpoint.last_rest(playback.path_time) if playback.started else None
        reference = playback.reference(t, limits)
        if playback.starved and not was_starved:
            stops += 1
            # With a knot at rest ahead, late only on it, never along the path.
            assert playback.resting or ahead is None, \
                f'a stop along the path at {playback.path_time} s, a knot at rest at {ahead} s'
            if playback.resting:
                assert reference[1] == (0.0,) * 3 and reference[2] == (0.0,) * 3
        assert 0.0 <= playback.scale <= 1.0
        result, fault = stream.step(reference, config)
        assert fault is None, fault.reason
        stream.commit()
        positions.append(stream.position)
    # It paused, only on knots at rest, and each time went on at once.
    assert pauses and all(min(abs(p - r) for r in rests) < 1e-12 for p in pauses), pauses
    assert stops > len(pauses)  # and late along the path where no knot at rest was ahead
    steps = np.diff(np.array(positions), n=3, axis=0) / period ** 3
    assert np.abs(steps).max(axis=0).max() <= 20.0 * 1.01


def test_a_sender_told_what_playback_needs_sends_in_time_and_playback_never_waits():
    """The same cut and rapids, paced by ik_node's WindowFeed with a lead too short for them.

    trajectory_status (every 0.1 s) carries ``path_time_needed``
    (Playback.needed_end): how far the setpoint must be received for
    playback not to stop on its own, at a knot at rest or along the path.
    Told it, the feed sends each window before it is needed: playback never
    pauses, and ends at the end of the motion.  Told nothing (needed NaN),
    the same feed lets it wait at least once (the lead alone is too short).
    """
    import math

    from pkm_control.runtime.config import FollowerConfig, JointLimits
    from pkm_control.runtime.playback import Playback
    from pkm_control.runtime.setpoint import SetpointTrajectory
    from pkm_control.runtime.stream import CommandStream

    samples = cut_and_rapids()
    period, lead, status_period = 0.002, 0.12, 0.1
    limits = JointLimits((0.5, 0.5, 0.25), (2.0, 2.0, 2.0), (20.0, 20.0, 20.0))
    config = FollowerConfig(joint_range=MACHINE.geometry.joint_range, limits=limits,
                            control_period=period, joint_names=('rho1', 'rho2', 'z'),
                            z_range=(-0.1, 0.1))

    def as_setpoint(w):
        return SetpointTrajectory(w.times, w.positions, w.velocities,
                                  accelerations=w.accelerations)

    class Joined:
        def at(self, target):
            return True

        def start_playing(self):
            pass

    def play(told: bool):
        feed = WindowFeed(cut_windows(samples, 0.05, 5000), lead=lead)
        first = as_setpoint(feed.first()[0])
        playback, stream = Playback(period), CommandStream(config)
        stream.seed(list(first.positions[0]), [0.0] * 3, limits)
        stream.start_playing()
        playback.retarget(False, 1.0)
        assert playback.start(first, 0.0, Joined(), config).ok
        t, next_status, waits = 0.0, 0.0, 0
        while playback.path_time < samples.times[-1]:
            assert t < 60.0, 'the motion did not end'
            if t >= next_status:
                next_status += status_period
                needed = playback.needed_end(limits) if told else math.nan
                for window in feed.on_status('moving', playback.path_time,
                                             playback.setpoint.duration, playback.starved,
                                             needed):
                    playback.append(as_setpoint(window), playback.path_time)
                    playback.retarget(False, 1.0)
            t += period
            was_starved = playback.starved
            reference = playback.reference(t, limits)
            waits += playback.starved and not was_starved
            result, fault = stream.step(reference, config)
            assert fault is None, fault.reason
            stream.commit()
        return waits, feed.pending

    assert play(told=True) == (0, 0)
    waits, _ = play(told=False)
    assert waits > 0


def test_a_need_far_ahead_is_met_a_few_windows_per_status_never_in_one_burst():
    # The setpoints' QoS keeps the last SETPOINT_QOS.depth messages: 30 s of
    # windows asked for at once overwrote one before it was delivered, and
    # the follower, refusing every later one, stopped for good.
    from pkm_control.ros.common import SETPOINT_QOS
    from pkm_control.ros.ik_motion import MAX_WINDOWS_AT_ONCE
    assert MAX_WINDOWS_AT_ONCE < SETPOINT_QOS.depth
    windows = cut_windows(guard_samples(), 0.05, 5000)
    feed = WindowFeed(windows, lead=0.1)
    feed.first()
    total, given = feed.pending, 0
    assert total > 3 * MAX_WINDOWS_AT_ONCE
    needed = 1e9  # the whole motion, at once
    while feed.pending:
        held = feed.handed_end  # the follower holds all handed out (path_time_end)
        batch = feed.on_status('moving', 0.0, held, needed=needed)
        assert 1 <= len(batch) <= MAX_WINDOWS_AT_ONCE and batch[0].times[0] == held
        # A status before the follower holds the batch brings nothing more.
        assert feed.on_status('moving', 0.0, held, needed=needed) == []
        given += len(batch)
    assert given == total


def test_the_need_at_a_knot_at_rest_is_where_playback_would_pause_on_it():
    """Playback.needed_end with a knot at rest ahead: received past it, no pause on that knot.

    The cut and rapids received up to a moving knot K (open there), played
    at scale 1 from the start: playback pauses on the last knot at rest
    before K exactly when what is received ends no later than the need it
    reported at the start.  Both outcomes occur over the K tried.
    """
    from pkm_control.runtime.config import FollowerConfig, JointLimits
    from pkm_control.runtime.playback import Playback
    from pkm_control.runtime.setpoint import SetpointTrajectory
    from pkm_control.runtime.stream import CommandStream

    samples = cut_and_rapids()
    period = 0.002
    limits = JointLimits((0.5, 0.5, 0.25), (2.0, 2.0, 2.0), (20.0, 20.0, 20.0))
    config = FollowerConfig(joint_range=MACHINE.geometry.joint_range, limits=limits,
                            control_period=period, joint_names=('rho1', 'rho2', 'z'),
                            z_range=(-0.1, 0.1))
    moving = [k for k in range(1, len(samples.times) - 1) if not at_rest(samples, k)
              and any(at_rest(samples, i) for i in range(1, k))]

    class Joined:
        def at(self, target):
            return True

        def start_playing(self):
            pass

    outcomes = set()
    for k in moving:
        rest = max(i for i in range(1, k) if at_rest(samples, i))  # the last one before K
        setpoint = SetpointTrajectory(samples.times[:k + 1], samples.positions[:k + 1],
                                      samples.velocities[:k + 1],
                                      accelerations=samples.accelerations[:k + 1])
        playback, stream = Playback(period), CommandStream(config)
        stream.seed(list(setpoint.positions[0]), [0.0] * 3, limits)
        stream.start_playing()
        playback.retarget(False, 1.0)
        assert playback.start(setpoint, 0.0, Joined(), config).ok
        t = period
        playback.reference(t, limits)
        needed = playback.needed_end(limits)
        assert needed > samples.times[rest]
        while playback.path_time < samples.times[rest] and not playback.starved:
            t += period
            playback.reference(t, limits)
        paused = playback.starved and playback.resting
        assert paused == (samples.times[k] <= needed), (k, samples.times[k], needed)
        assert not playback.starved or paused  # never a stop along the path before it
        outcomes.add(paused)
    assert outcomes == {True, False}


def test_a_hold_in_a_rapid_ends_on_the_next_knot_at_rest_at_the_latest():
    """A hold anywhere on cuts and Z rapids: still within a second, every step within the limits.

    In a rapid that uses the Z slide's jerk fully the scale has no budget to
    slow down (floored bounds): a hold there crept on for up to 34 s (17 s
    of path) on the freecad program.  It now ends on the next knot at rest
    at the latest, and the resume goes on from there.
    """
    from pkm_control.runtime.feed import segment_peaks
    from pkm_control.runtime.playback import Playback
    from pkm_control.runtime.setpoint import SetpointTrajectory
    from pkm_control.runtime.stream import CommandStream

    samples = cut_and_rapids()
    follower = three_joint_follower()
    config, limits, period = follower.config, follower.config.limits, 0.002
    slowest = 0.0
    for hold_at in np.linspace(0.05, samples.times[-1] - 0.05, 41):
        setpoint = SetpointTrajectory(samples.times, samples.positions, samples.velocities,
                                      accelerations=samples.accelerations)
        playback, stream = Playback(period), CommandStream(config)
        playback.retarget(False, 1.0)
        playback.start_mid_path(setpoint, float(hold_at), 1.0, segment_peaks(setpoint))
        q, dq, ddq = setpoint.sample(float(hold_at))
        stream.seed(q, dq, limits, accelerations=ddq)
        stream.start_playing()
        playback.held = True
        playback.retarget(False, 1.0)
        t, held_for = 0.0, None
        while playback.path_time < samples.times[-1]:
            assert t < 30.0, f'hold at {hold_at:.3f} s: the motion did not end'
            if held_for is None and playback.still():
                held_for = t
                playback.held = False  # resume
                playback.retarget(False, 1.0)
            t += period
            reference = playback.reference(t, limits)
            result, fault = stream.step(reference, config)
            assert fault is None, (hold_at, fault.reason)
            stream.commit()
        # Still before the end, or at the end itself (at rest) within a second.
        slowest = max(slowest, t if held_for is None else held_for)
    assert slowest < 1.0, slowest


def test_window_feed_hands_out_the_windows_of_chunks_appended_while_it_runs():
    # A motion timed ahead in stretches: the windows of each new chunk join
    # the feed and are handed out as the follower's path time asks.
    samples = hand_samples(np.ones(601, dtype=bool))  # 6 s, moving but at its ends

    def part(first, last):  # knots first..last - 1; chunks share their boundary knot
        return JointSamples(*(getattr(samples, name)[first:last] for name in (
            'times', 'positions', 'velocities', 'accelerations', 'tool_points', 'segments')))
    first = cut_windows(part(0, 200), 0.5, 1000)
    rest = cut_windows(part(199, 601), 0.5, 1000)
    feed = WindowFeed(first, lead=1.0)
    taken = feed.first()
    handed = feed.handed_end
    assert len(taken) == 1 and handed >= 1.0
    while feed.pending:
        out = feed.on_status('moving', feed.handed_end - 0.5, feed.handed_end)
        assert out
    assert feed.handed_end == pytest.approx(samples.times[199])
    assert feed.on_status('moving', feed.handed_end, feed.handed_end) == []
    feed.extend(rest)
    assert feed.pending == len(rest)
    out = feed.on_status('moving', feed.handed_end - 0.1, feed.handed_end)
    # The first appended window starts on the knot the handed-out ones ended on.
    assert out and out[0].times[0] == pytest.approx(samples.times[199])
    while feed.pending:
        feed.on_status('moving', feed.handed_end - 0.1, feed.handed_end)
    assert feed.handed_end == samples.times[-1]
