"""Playback of one setpoint: its start, its clock tau and scale s, each cycle's state (no ROS).

:class:`Playback` owns the setpoint being played, its peaks and the
:class:`~pkm_control.runtime.feed.FeedScale` (tau, s, s').  It starts a
setpoint (the command stream's join to its start state, at the scale it
starts with), gives each playback cycle's reference (the setpoint sampled at
tau, scaled by s), and after each cycle's update lands the join on the
setpoint's clock or reports what playback reached (:class:`Event`).  The
follower keeps the state machine: it turns those events into states.

The commanded joint state at setpoint time tau and scale s (q', q'' by tau):

    position q(tau),   velocity q' s,   acceleration q'' s^2 + q' s'

A late window (an open setpoint whose continuation has not come): while a
knot at rest lies ahead before the open end (an exact stop: v = a = 0 for
every joint), playback goes on and, if the continuation is still missing
when it gets there, pauses exactly on it (scale 0 at once: at rest the state
is the same for every s, and it goes on at once too).  Only past the last
such knot is a stop along the path begun in time (its bound,
FeedScale.stop_span, counts the stretches it may cover; over a rapid that
uses a limit fully the scale has no budget to change and the bound is long).
For the same reason any slow-down to 0 (a hold, a stop, a late window, an
end) ends on the next knot at rest at the latest, instead of creeping on
along a rapid with floored bounds.
"""

from __future__ import annotations

import enum
import math
from typing import Optional

from pkm_control.outcome import OK, Outcome
from pkm_control.runtime.codes import FollowerCode
from pkm_control.runtime.feed import SCALE_SETTLED, FeedScale, SegmentPeaks, segment_peaks
from pkm_control.runtime.setpoint import SetpointTrajectory
from pkm_control.runtime.stream import Mode

__all__ = ['Event', 'Playback']


class Event(enum.Enum):
    """What a playback cycle reached (for the follower's state machine)."""

    NONE = 'none'    # nothing new
    END = 'end'      # tau reached the setpoint's end: the command holds there
    STILL = 'still'  # the scale settled at 0 (hold, override 0 or ~/stop): still on the path
    LATE = 'late'    # an open window's continuation is late: a stop on the path began


# ~/stop brakes in joint space when stopping along the path would move more
# than this many times the brake's distance (plus STOP_REACH_SLACK, m).  A
# circle at 90 % of the limits stops along the path in 3.3 times the brake's
# distance (its acceleration leaves the scale a small budget); where the
# setpoint uses a limit fully the budget is floored and the ratio is ~100s.
STOP_REACH_FACTOR = 4.0
STOP_REACH_SLACK = 1e-6
# Longest stop along the path (s of control time) played ahead to decide.
STOP_LOOK_AHEAD = 5.0
# An open window stops on the path when what is left of it is no more than
# the stop's bound (feed.stop_span) plus this many cycles at the scale.
LATE_MARGIN_CYCLES = 3
# While more than this many times that bound is left (at a steady scale), the
# bound is not computed again every cycle.
LATE_RECHECK = 2.0


class Playback:
    """The setpoint played, and its clock (see module doc).

    :param period: The control period (s).
    """

    def __init__(self, period: float):
        self.feed = FeedScale(period)
        self.setpoint: Optional[SetpointTrajectory] = None
        self.peaks: Optional[SegmentPeaks] = None
        self.held = False            # ~/hold asks for scale 0
        self.starved = False         # an open window's continuation is late: scale 0
        self.ending = False          # the sender ended the motion (an empty setpoint): scale 0
        self._late_began = False     # the stop for a late window began this cycle
        self._span, self._span_scale = 0.0, None  # feed.stop_span, and the scale it was for
        self._needed_key, self._needed = None, math.nan  # needed_end at a knot at rest, cached
        self._start_scale = 1.0
        self.started = False         # the feed clock runs (tau, s) for the setpoint played
        self.resting = False         # paused on a knot at rest (a late window, a hold: reference)

    @property
    def scale(self) -> float:
        """The feed scale s of the current command."""
        return self.feed.scale

    @property
    def path_time(self) -> float:
        """The path time tau (s) of the command, from the motion's start."""
        return self.feed.tau if self.started else self.setpoint.times[0]

    def retarget(self, stopping: bool, override: float) -> float:
        """The scale asked for: 0 on hold, stop, a late window or an end, else ``override``."""
        self.feed.target = (0.0 if self.held or stopping or self.starved or self.ending
                            else override)
        return self.feed.target

    def clear(self) -> None:
        """Nothing plays any more."""
        self.setpoint = None
        self.starved = self.ending = self.resting = False

    def still(self) -> bool:
        """True when the scale has settled at 0 on the path (nothing moves along it)."""
        feed = self.feed
        return (self.started and feed.target == 0.0 and abs(feed.scale) <= SCALE_SETTLED
                and abs(feed.rate) <= SCALE_SETTLED)

    def append(self, window: SetpointTrajectory, keep_from: float) -> None:
        """Append a continuation ``window`` (checked by the caller); a late stop ends.

        :param keep_from: Path time (s) before which knots may be dropped
            (the earliest the command or the tracking still looks at).
        """
        self.setpoint.append(window, keep_from)
        self.peaks = SegmentPeaks(self.setpoint.segment_peaks(), self.setpoint.times)
        self.starved = False  # the caller retargets: the scale goes back to the override
        self._span_scale = None  # new peaks ahead: the stop's bound is computed again

    def start(self, setpoint: SetpointTrajectory, now: float, stream, config,
              peaks: Optional[SegmentPeaks] = None) -> Outcome:
        """Play ``setpoint`` from now (or its start time), the stream joined to it first.

        The join is Ruckig's time-optimal plan to the setpoint's start state
        (at the scale it will start with), rounded up to whole cycles; none
        when the command is already there.  The scale's target must be set
        (:meth:`retarget`) before.

        :return: OK, or RUCKIG_ERROR when no join can be planned (nothing
            changes then but the setpoint's start time).
        """
        peaks = segment_peaks(setpoint) if peaks is None else peaks
        start = setpoint.start_time
        # A start in the past (stamped by the sender, delivered later) starts now.
        setpoint.start_time = now if start is None or start < now else start
        p0, v0, a0 = setpoint.sample(0.0)
        # A setpoint that starts at rest may start held; a moving one at the override.
        moving_start = any(v0) or any(a0)
        s0 = self.feed.target if not moving_start else max(config.feed_override, 1.0)
        s0 = min(s0, 1.0)
        target = (p0, tuple(v * s0 for v in v0), tuple(a * s0 * s0 for a in a0))
        joining = not stream.at(target)
        if joining:
            try:
                stream.start_join(target, config.limits)
            except (RuntimeError, ValueError) as error:
                return Outcome(FollowerCode.RUCKIG_ERROR,
                               f'no join to the setpoint\'s start: '
                               f'{" ".join(str(error).split())[:200]}')
        self._play(setpoint, peaks, s0, started=False)
        if not joining:
            stream.start_playing()
        return OK

    def start_mid_path(self, setpoint: SetpointTrajectory, path_time: float,
                       scale: float = 1.0, peaks: Optional[SegmentPeaks] = None) -> None:
        """Play ``setpoint`` on from ``path_time`` (s) at ``scale``, the command already there.

        No join: the stream must hold the setpoint's state at that time
        (:meth:`CommandStream.seed <pkm_control.runtime.stream.CommandStream.seed>`
        with its accelerations, then ``start_playing``), as a simulation or
        a test that begins in the middle of a motion has it.  The scale's
        target is set with :meth:`retarget`, as for :meth:`start`.
        """
        self.feed.start(float(path_time), float(scale))
        self._play(setpoint, segment_peaks(setpoint) if peaks is None else peaks, float(scale),
                   started=True)

    def _play(self, setpoint, peaks, start_scale: float, started: bool) -> None:
        """``setpoint`` is the one played now, nothing pending from the one before."""
        self.setpoint, self.peaks, self._start_scale = setpoint, peaks, start_scale
        self.started = started
        self.starved = self.ending = self.resting = False
        self._span_scale = None

    def delay(self, seconds: float) -> None:
        """Shift a setpoint not yet started by ``seconds`` (a long stall of the caller)."""
        if self.setpoint is not None and not self.started:
            self.setpoint.start_time += seconds

    def reference(self, t: float, limits):
        """The setpoint's state (p, v, a) for the cycle at time ``t`` (s): at tau, scaled by s."""
        setpoint, feed = self.setpoint, self.feed
        if not self.started:
            if t < setpoint.start_time and not any(setpoint.sample(0.0)[1]):
                return setpoint.sample(0.0)  # waiting at rest for its start time
            # Playback's first cycle: tau on the setpoint's clock (a start
            # between cycles gives a fraction of a period), never more than
            # one period at the starting scale from the start state: a
            # setpoint received after the newest cycle was computed (a cycle
            # runs up to half a period, a tick with `ahead` up to one, before
            # its time) would otherwise start up to 2 periods in, more jerk
            # than the limits allow from rest into a phase at full jerk.
            feed.start(min(max(t - setpoint.start_time, 0.0), feed.period * self._start_scale),
                       self._start_scale)
            self.started = True
        else:
            if self.resting and feed.target > 0.0:
                # The continuation came: on from the knot at rest at once
                # (at rest the scale may jump; ramping it up there would
                # take the bounds of the stretch ahead, floored where it
                # uses a limit fully: a rapid would crawl).
                feed.start(feed.tau, min(feed.target, 1.0))
                self.resting = False
            rest, stop_at = None, None
            if setpoint.is_open and not self.starved and feed.target > 0.0:
                # Before the last knot at rest ahead, a late window needs no
                # stop along the path: playback can pause at that knot.
                rest = setpoint.last_rest(feed.tau)
                if rest is None and self._late(limits):
                    self.starved = self._late_began = True
                    feed.target = 0.0
            elif feed.target == 0.0 and feed.scale > 0.0:
                # A hold, stop or late window slowing down: it ends on the
                # next knot at rest at the latest.  Over a rapid that uses a
                # limit fully the scale has no budget to slow down and would
                # creep on for seconds (seen: 34 s, 17 s of path).
                stop_at = setpoint.next_rest(feed.tau)
            feed.advance(limits, self.peaks)
            pause = None
            if rest is not None and feed.tau >= rest and self._late_from(rest, limits):
                pause, feed.target = rest, 0.0
                self.starved = self._late_began = True
            elif stop_at is not None and feed.tau >= stop_at:
                pause = stop_at
            if pause is not None:
                # Paused exactly on the knot (the step onto it: the
                # setpoint's approach, then standing still within the period).
                feed.start(pause, 0.0)
                self.resting = True
        q, dq, ddq = setpoint.sample(feed.tau)
        s, rate = feed.scale, feed.rate
        s2 = s * s
        return (q, tuple(d * s for d in dq),
                tuple(dd * s2 + d * rate for d, dd in zip(dq, ddq)))

    def _late_from(self, rest: float, limits) -> bool:
        """True if, played on at the current scale from the knot at rest ``rest`` (s), late."""
        return self.setpoint.duration - rest <= self._span_from(rest, self.feed.scale, limits)

    def _span_from(self, rest: float, scale: float, limits) -> float:
        """Path time (s) to be received past the knot at rest ``rest`` to play on from it.

        At ``scale``: the bound of a stop along the path from there, plus
        the margin of LATE_MARGIN_CYCLES.
        """
        feed = self.feed.clone()
        feed.start(rest, scale)
        return feed.stop_span(limits, self.peaks) + LATE_MARGIN_CYCLES * feed.period * scale

    def needed_end(self, limits) -> float:
        """Path time (s) up to which an open setpoint must be received to play on; NaN if closed.

        What a sender of windows needs to know to send the next one in time
        (``trajectory_status`` ``path_time_needed``): with a knot at rest
        ahead, playback pauses on it unless what is received beyond it
        covers a stop along the path from it (at the scale asked for, or
        the current one if higher), and that stop can take longer than the
        sender's lead where the stretch after it uses a limit fully; past
        the last such knot it stops on the path once what is left is the
        stop's bound last computed (:meth:`_late`).
        """
        setpoint, feed = self.setpoint, self.feed
        if setpoint is None or not setpoint.is_open:
            return math.nan
        scale = max(feed.scale, feed.target)
        rest = setpoint.last_rest(feed.tau)
        if rest is None:
            return feed.tau + self._span + LATE_MARGIN_CYCLES * feed.period * scale
        key = (rest, setpoint.duration, scale)
        if key != self._needed_key:  # computed again on an append or a new scale
            self._needed_key, self._needed = key, rest + self._span_from(rest, scale, limits)
        return self._needed

    def _late(self, limits) -> bool:
        """True if the open window left is no more than a stop on it needs (plus a margin)."""
        feed = self.feed
        left = self.setpoint.duration - feed.tau
        margin = LATE_MARGIN_CYCLES * feed.period * (feed.scale + abs(feed.rate) * feed.period)
        steady = feed.rate == 0.0
        if not (steady and self._span_scale == feed.scale) or \
                left <= LATE_RECHECK * self._span + margin:
            # Far from the open end, at a steady scale, the bound computed stands.
            self._span = feed.stop_span(limits, self.peaks)
            self._span_scale = feed.scale if steady else None
        return left <= self._span + margin

    def commit(self, t: float, stream, tracking, period: float) -> Event:
        """Commit the cycle's update (for time ``t``, s); land a join, measure playback.

        :param tracking: The :class:`~pkm_control.runtime.tracking.TrackingMetrics`.
        :param period: The control period (s).
        """
        playing = stream.mode is Mode.PLAY
        stream.commit()
        if stream.joined():
            # The join landed on the setpoint's start state at time t:
            # its clock starts here (or later, for a future stamp).
            self.setpoint.start_time = max(self.setpoint.start_time, t)
            stream.start_playing()
            return Event.NONE
        if not playing or not self.started:
            return Event.NONE
        setpoint, feed = self.setpoint, self.feed
        tau = feed.tau
        tracking.measure(setpoint, min(tau, setpoint.duration), stream.position, period)
        if tau >= setpoint.duration:
            tracking.finish()
            return Event.END
        if self._late_began:
            self._late_began = False
            return Event.LATE
        if feed.target == 0.0 and feed.settled():
            return Event.STILL
        return Event.NONE

    def stop_off_the_path(self, config, brake_reach) -> str:
        """'' if the stop along the path is short enough, else why the joint-space brake stops.

        Along the path the scale's bounds are those of the stretch it covers;
        where the setpoint uses a limit fully over a long stretch they are
        floored (SCALE_BUDGET_FLOOR) and the stop would run on.  An
        operator's stop must stop: beyond STOP_REACH_FACTOR times the
        jerk-limited brake's distance, that brake (which may leave the path)
        stops instead.  The stop along the path ends on the next knot at
        rest at the latest (:meth:`reference`), and so does the look-ahead.

        :param config: The FollowerConfig (limits, control period).
        :param brake_reach: Callable giving the jerk-limited brake's distance (m) per slider.
        """
        if not self.started:
            return ''
        setpoint = self.setpoint
        feed = self.feed.clone()  # the stop played ahead on a copy of the clock
        feed.target = 0.0
        here = setpoint.position(feed.tau)
        stop_at = setpoint.next_rest(feed.tau)
        end = setpoint.duration if stop_at is None else stop_at
        try:
            farthest = STOP_REACH_FACTOR * max(brake_reach()) + STOP_REACH_SLACK
            for _ in range(round(STOP_LOOK_AHEAD / config.control_period)):
                feed.advance(config.limits, self.peaks)
                there = setpoint.position(min(feed.tau, end))
                along = max(abs(x - y) for x, y in zip(here, there))
                if along > farthest:
                    break
                if feed.tau >= end or feed.settled():
                    return ''
        except (RuntimeError, ValueError):
            return ''  # no look-ahead: the stop along the path is safe, if slow
        return (f'stopping with the joint-space brake: along the path the stop would move '
                f'more than {farthest:.4g} m ({STOP_REACH_FACTOR:g} times the brake\'s '
                f'distance; the brake may leave the path)')
