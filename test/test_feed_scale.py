"""The feed scale's profile keeps the joints within their limits (runtime.feed, no ROS).

A setpoint that uses the joint velocity and acceleration limits at 90 % is
played through FeedScale as the follower plays it (q at tau each cycle),
while the scale is driven through holds, resumes during a hold's slow-down
and override steps; the command stream's divided differences (velocity,
acceleration, jerk from the positions alone) must stay within the limits
(+1 %, LIMIT_ALLOWANCE).  The known risk: bounds that shrink while s' is
large (a resume during the slow-down raises the scale the bounds are for),
so that Ruckig brakes s' from beyond its new limit.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from ruckig import InputParameter, Result, Ruckig, Synchronization, Trajectory

from pkm_control.runtime.config import JointLimits
from pkm_control.runtime.feed import LIMIT_ALLOWANCE, FeedScale, segment_peaks
from pkm_control.runtime.setpoint import SetpointTrajectory

LIMITS = JointLimits((0.5, 0.4), (2.0, 1.5), (20.0, 15.0))
BOUNDS = np.array([LIMITS.max_velocity, LIMITS.max_acceleration, LIMITS.max_jerk])
PERIOD = 0.002
USE = 0.9  # share of the velocity and acceleration limits the setpoint uses


def make_setpoint(jerk_use: float, step: float = 0.01) -> SetpointTrajectory:
    """A rest-to-rest move per joint at USE of V and A, quintic knots every ``step`` (s)."""
    inp = InputParameter(2)
    inp.current_position = [0.3, 0.9]
    inp.target_position = [0.9, 0.4]
    inp.max_velocity = [USE * v for v in LIMITS.max_velocity]
    inp.max_acceleration = [USE * a for a in LIMITS.max_acceleration]
    inp.max_jerk = [jerk_use * j for j in LIMITS.max_jerk]
    inp.synchronization = Synchronization.No  # each joint reaches its own peaks
    trajectory = Trajectory(2)
    assert Ruckig(2).calculate(inp, trajectory) == Result.Working
    times = np.linspace(0.0, trajectory.duration, math.ceil(trajectory.duration / step) + 1)
    p, v, a = zip(*(trajectory.at_time(t)[:3] for t in times))
    return SetpointTrajectory(times, p, v, accelerations=a)


def play(setpoint, events, limit=20000):
    """Positions (m) per cycle, the scale's target set to events[k] at cycle k."""
    peaks = segment_peaks(setpoint)
    feed = FeedScale(PERIOD)
    feed.start(0.0, 1.0)
    positions = [setpoint.position(0.0)]
    for k in range(1, limit):
        if k in events:
            feed.target = events[k]
        feed.advance(LIMITS, peaks)
        positions.append(setpoint.position(feed.tau))
        if feed.tau >= setpoint.duration:
            break
    else:
        pytest.fail(f'the setpoint did not end within {limit} cycles')
    return np.array(positions)


def usage(positions):
    """(3, 2): max |divided difference| of order 1, 2, 3 per joint over the limit."""
    return np.array([np.abs(np.diff(positions, n=order, axis=0)).max(axis=0)
                     / PERIOD ** order / BOUNDS[order - 1] for order in (1, 2, 3)])


def check(positions, what):
    ratio = usage(positions)
    worst = np.unravel_index(np.argmax(ratio), ratio.shape)
    assert ratio.max() <= 1.0 + LIMIT_ALLOWANCE, (
        f'{what}: joint {worst[1]} {("velocity", "acceleration", "jerk")[worst[0]]} at '
        f'{ratio.max():.4f} of its limit')
    return ratio


@pytest.fixture(scope='module', params=[0.5, 0.7], ids=['jerk50', 'jerk70'])
def setpoint(request):
    setpoint = make_setpoint(request.param)
    peaks = segment_peaks(setpoint).peaks.max(axis=1)
    # The premise: V and A used at 90 %, nothing beyond the limits.
    assert np.allclose(peaks[0] / BOUNDS[0], USE, atol=1e-3)
    assert np.all(peaks[1] / BOUNDS[1] > USE - 1e-3)
    assert np.all(peaks / BOUNDS <= 1.0)
    return setpoint


def test_plain_playback_uses_the_limits_as_planned(setpoint):
    ratio = check(play(setpoint, {}), 'plain playback')
    assert ratio[0].max() == pytest.approx(USE, abs=2e-3)


@pytest.mark.parametrize('hold', [40, 120, 152, 250, 400, 600, 760])
def test_resume_during_the_slow_down_of_a_hold(setpoint, hold):
    for delay in (2, 5, 10, 20, 40, 70, 110):
        check(play(setpoint, {hold: 0.0, hold + delay: 1.0}),
              f'hold at cycle {hold}, resume {delay} cycles later')


@pytest.mark.parametrize('start', [30, 100, 200, 350, 500, 700])
def test_override_steps(setpoint, start):
    for first, second in ((1.5, 0.5), (0.5, 1.5), (1.5, 0.0), (0.1, 1.2), (0.0, 1.5)):
        for delay in (3, 15, 40):
            events = {start: first, start + delay: second, start + delay + 60: 1.0}
            check(play(setpoint, events),
                  f'override {first} at cycle {start}, {second} {delay} cycles later')


def test_hold_from_the_capped_override_then_resume(setpoint):
    for delay in (5, 30, 90):
        check(play(setpoint, {1: 1.5, 200: 0.0, 200 + delay: 1.5}),
              f'override 1.5, hold at cycle 200, resume {delay} cycles later')


def test_a_hold_again_soon_after_a_resume_never_reverses_or_overshoots_the_scale():
    """Hold, resume, hold again within tens of cycles, anywhere on a setpoint at 90 % of J.

    The bounds of the second change are those of a window moved on; where a
    stretch at the limits enters it they are floored, far below the s'
    reached.  Braking s' with them ran s to -199 (the path played backwards,
    11x the jerk limit) or past the last goal; a late window's stop and the
    window arriving flip the target so, on a loaded host.
    """
    setpoint = make_setpoint(0.9)
    peaks = segment_peaks(setpoint)
    for hold in range(100, 700, 37):
        for resume, again in ((2, 3), (10, 15), (30, 30), (60, 8)):
            events = {hold: 0.0, hold + resume: 1.0, hold + resume + again: 0.0,
                      hold + resume + again + 100: 1.0}
            feed = FeedScale(PERIOD)
            feed.start(0.0, 1.0)
            positions, lowest, highest = [setpoint.position(0.0)], 1.0, 1.0
            for k in range(1, 20000):
                if k in events:
                    feed.target = events[k]
                feed.advance(LIMITS, peaks)
                lowest, highest = min(lowest, feed.scale), max(highest, feed.scale)
                positions.append(setpoint.position(feed.tau))
                if feed.tau >= setpoint.duration:
                    break
            what = f'hold at cycle {hold}, resume {resume} later, hold {again} after'
            assert feed.tau >= setpoint.duration, f'{what}: did not end (s {feed.scale})'
            assert -1e-9 <= lowest and highest <= 1.0 + 1e-9, (what, lowest, highest)
            check(np.array(positions), what)


def test_override_steps_that_turn_a_change_back_stay_within_the_limits_and_end():
    """An override step, the opposite one 8 or 25 cycles later, then 100 %: anywhere on the path.

    Before: the scale went below 0 (the path played backwards) when bounds
    shrank mid-change; and a guard against that which took the lowered
    goal as its ceiling (150 % capped, then 100 % while still rising)
    braked s' at once: 10x the jerk limit.
    """
    setpoint = make_setpoint(0.7)
    peaks = segment_peaks(setpoint)
    for start in range(20, 800, 23):
        for first, second in ((0.5, 1.5), (0.0, 1.5), (1.5, 1.0)):
            for delay in (8, 25):
                events = {start: first, start + delay: second, start + delay + 60: 1.0}
                what = f'override {first} at cycle {start}, {second} {delay} cycles later'
                feed = FeedScale(PERIOD)
                feed.start(0.0, 1.0)
                positions, lowest = [setpoint.position(0.0)], 1.0
                for k in range(1, 20000):
                    if k in events:
                        feed.target = events[k]
                    feed.advance(LIMITS, peaks)
                    lowest = min(lowest, feed.scale)
                    positions.append(setpoint.position(feed.tau))
                    if feed.tau >= setpoint.duration:
                        break
                assert feed.tau >= setpoint.duration and lowest >= -1e-9, (what, lowest)
                check(np.array(positions), what)


@pytest.mark.parametrize('jerk_use', [0.5, 0.9])
def test_stop_span_bounds_every_stop_along_the_path(jerk_use):
    """FeedScale.stop_span is never below the path time a stop begun then covers.

    From many places on a setpoint at 90 % of V and A, steady or mid-way through a
    change of the scale (rising to 150 %, or falling), the stop is played to rest on a
    copy of the clock and the path time it covered compared with the bound.
    """
    setpoint = make_setpoint(jerk_use)
    peaks = segment_peaks(setpoint)
    checked, tightest = 0, math.inf
    for start in np.linspace(0.05, setpoint.duration - 0.05, 23):
        for target, cycles in ((1.0, 0), (1.5, 20), (0.2, 30)):
            feed = FeedScale(PERIOD)
            feed.start(float(start), 1.0)
            feed.target = target
            for _ in range(cycles):
                feed.advance(LIMITS, peaks)
            bound = feed.stop_span(LIMITS, peaks)
            begin = feed.tau
            feed.target = 0.0
            for _ in range(20000):
                feed.advance(LIMITS, peaks)
                if feed.settled() or feed.tau >= setpoint.duration:
                    break
            if feed.tau >= setpoint.duration:
                assert bound >= setpoint.duration - begin  # ran to the end: so may the bound
                continue
            assert feed.settled()
            covered = feed.tau - begin
            assert covered <= bound, (start, target, covered, bound)
            tightest = min(tightest, bound / max(covered, 1e-12))
            checked += 1
    assert checked >= 10
    if jerk_use == 0.5:  # with jerk to spare, a bound, not a vacuous one
        assert tightest < 4.0, tightest


def test_stop_span_of_a_scale_a_hair_below_zero_is_finite():
    # The scale's 1-DOF Ruckig can end a stop at -1e-15; the bound took the
    # square root of a negative peak and killed trajectory_node ('math
    # domain error') on a loaded host, where late windows stop often.
    from pkm_control.runtime.feed import stop_span
    peaks = segment_peaks(make_setpoint(0.9))
    for scale in (-1e-15, 0.0):
        span = stop_span(LIMITS, peaks, 0.5, scale, 0.0, PERIOD)
        assert math.isfinite(span) and span >= 0.0
