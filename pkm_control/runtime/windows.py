"""Setpoints in: a new motion, or a window continuing the motion played (no ROS).

The window protocol (``joint_setpoints``, trajectory_msgs/JointTrajectory):
``points[0].time_from_start`` is the motion's path time at the window's
start.

- 0: a new motion.  It replaces the one running, joined with Ruckig
  (:meth:`~pkm_control.runtime.playback.Playback.start`).
- > 0: a continuation of the motion played.  It must start exactly where
  what was received ends (path time within CONTINUITY_TOLERANCE s;
  positions, velocities, accelerations within CONTINUITY_TOLERANCE m,
  m/s, m/s^2) and be quintic, else it is refused (CONTINUATION_MISMATCH, or
  NOT_PLAYING when nothing plays) and nothing changes.  It is appended
  continuous in p, v, a; the knots already played are dropped, so memory
  and the cost of an append stay bounded by what is received ahead.
- No points at all: the sender ends the motion played
  (:meth:`~pkm_control.runtime.follower.TrajectoryFollower.finish`): a stop
  along the path as for a late window, then idle, setpoints accepted
  without ~/reset (the trajectory node calls it before any check).

Either is first checked as any setpoint (:func:`validate_setpoint`, then its
segment peaks against the limits, :func:`limit_verdict`): within its own
knots, which is all of it since it joins the motion at a knot.  A setpoint
ending at rest (velocities and accelerations 0) ends the motion; one ending
moving is OPEN: a continuation must follow.  Playback stops on the path
before an open end when the continuation is late (WINDOW_LATE, see
:mod:`~pkm_control.runtime.playback`), so a new open motion too short to
stop along within, at the scale it runs at, and with no knot at rest after
its start to pause on, is refused (WINDOW_TOO_SHORT).
"""

from __future__ import annotations

from pkm_control.contract import TrajectoryState as State
from pkm_control.outcome import OK, CommonCode, Outcome
from pkm_control.runtime.codes import FollowerCode as Code
from pkm_control.runtime.feed import FeedScale, limit_verdict, segment_peaks
from pkm_control.runtime.playback import LATE_MARGIN_CYCLES
from pkm_control.runtime.setpoint import SetpointTrajectory, validate_setpoint

__all__ = ['SetpointIntake', 'continuation_verdict', 'CONTINUITY_TOLERANCE', 'stop_along_needs']

# A continuation starts where what was received ends within this (s; m, m/s, m/s^2).
CONTINUITY_TOLERANCE = 1e-9


def continuation_verdict(config, received, window: SetpointTrajectory) -> Outcome:
    """OK if ``window`` continues ``received`` (the SetpointTrajectory played, or None).

    :return: OK, NOT_PLAYING (nothing plays) or CONTINUATION_MISMATCH with
        what differs, by how much.
    """
    if received is None:
        return Outcome(Code.NOT_PLAYING, f'a continuation (points[0].time_from_start '
                                         f'{window.times[0]!r} s > 0) but no motion is played: '
                                         f'a new motion starts at 0')
    end = received.duration
    if not received.is_open:
        return Outcome(Code.CONTINUATION_MISMATCH, f'the motion received ends at rest at path '
                                                   f'time {end!r} s: it is complete')
    if not window.quintic or len(window.times) < 2:
        return Outcome(Code.CONTINUATION_MISMATCH, 'a continuation needs accelerations and at '
                                                   'least two points')
    if abs(window.times[0] - end) > CONTINUITY_TOLERANCE:
        return Outcome(Code.CONTINUATION_MISMATCH,
                       f'starts at path time {window.times[0]!r} s, what was received ends at '
                       f'{end!r} s')
    for field in ('positions', 'velocities', 'accelerations'):
        ours, theirs = getattr(received, field)[-1], getattr(window, field)[0]
        for name, a, b in zip(config.joint_names, ours, theirs):
            if not abs(a - b) <= CONTINUITY_TOLERANCE:
                return Outcome(Code.CONTINUATION_MISMATCH,
                               f'points[0].{field} of {name} is {b!r}, what was received ends '
                               f'at {a!r} (difference {b - a:.3g})')
    return OK


def size_verdict(config, knots: int, last_time: float) -> Outcome:
    """TOO_LARGE if a setpoint has more knots or a later last knot than the config allows.

    Checked before anything else (and, by the node, on the serialised message
    before it is read), so that an oversized message costs no more than this.
    """
    if knots > config.max_setpoint_knots:
        return Outcome(CommonCode.TOO_LARGE, f'points: {knots} knots is more than '
                                             f'max_setpoint_knots {config.max_setpoint_knots}')
    if last_time > config.max_setpoint_duration:
        return Outcome(CommonCode.TOO_LARGE, f'points[-1].time_from_start: {last_time:g} s is '
                                             f'later than max_setpoint_duration '
                                             f'{config.max_setpoint_duration:g} s')
    return OK


def stop_along_needs(setpoint: SetpointTrajectory, peaks, limits, period: float,
                     scale: float) -> float:
    """Path time (s) an open new motion must last for a stop along it (WINDOW_TOO_SHORT).

    The bound :meth:`SetpointIntake.submit` holds a new motion's first
    message to, so that whoever sends one (ik_node's first message) can
    make it long enough by the same rule.

    :param setpoint: The message as a :class:`SetpointTrajectory`.
    :param peaks: Its :func:`~pkm_control.runtime.feed.segment_peaks`.
    :param limits: The follower's :class:`~pkm_control.runtime.config.JointLimits`.
    :param period: The control period (s).
    :param scale: The feed scale the motion starts at (the override, 1 if moving).
    :return: 0 when a knot at rest follows its start: playback can pause on
        that knot whatever comes after it (see Playback.reference).
    """
    if setpoint.last_rest(setpoint.times[0]) is not None:
        return 0.0
    feed = FeedScale(period)  # the clock it would start with
    feed.start(setpoint.times[0], scale)
    return feed.stop_span(limits, peaks) + LATE_MARGIN_CYCLES * period * scale


class SetpointIntake:
    """The follower's setpoints: checked, then started or appended (see module doc).

    :param follower: The :class:`~pkm_control.runtime.follower.TrajectoryFollower`
        (its config, state, playback, stream and tracking).
    """

    def __init__(self, follower):
        self.follower = follower
        self.setpoints_received = self.setpoints_accepted = self.setpoints_refused = 0
        self.last_refusal = ''

    def submit(self, now: float, names, times, positions, velocities, start_time=None,
               accelerations=None) -> Outcome:
        """Check a setpoint message's content and start or append it (see module doc)."""
        config = self.follower.config
        too_large = size_verdict(config, len(times), times[-1] if len(times) else 0.0)
        if not too_large.ok:
            self.setpoints_received += 1
            self.refuse(too_large)
            return too_large
        setpoint, verdict = validate_setpoint(config, names, times, positions, velocities,
                                              start_time, accelerations=accelerations)
        peaks = None
        if verdict.ok:
            peaks = segment_peaks(setpoint)
            verdict = limit_verdict(config, peaks)
        if verdict.ok and setpoint.continuation:
            return self.append(setpoint)
        if verdict.ok and setpoint.is_open:
            verdict = self._long_enough(setpoint, peaks)
        if not verdict.ok:
            self.setpoints_received += 1
            self.refuse(verdict)
            return verdict
        return self.start(setpoint, now, peaks)

    def start(self, setpoint: SetpointTrajectory, now: float, peaks=None) -> Outcome:
        """Play ``setpoint`` as a new motion from now (or its start time), joined first.

        The join is Ruckig's time-optimal plan to the setpoint's start state
        (at the scale it will start with), rounded up to whole cycles; none
        when the command is already there: then an unstamped setpoint's
        clock starts at the newest command (:meth:`_start_time`).  A hold in
        force stays.
        """
        follower = self.follower
        self.setpoints_received += 1
        verdict = self._may_accept()
        if verdict.ok:
            # A late window's stop or an end belonged to the motion replaced: the
            # new one starts at the override (a rest start would start at scale 0).
            follower.playback.starved = follower.playback.ending = False
            follower._brake_to_idle = False
            follower.retarget()
            verdict = follower.playback.start(setpoint, self._start_time(setpoint, now),
                                              follower.stream, follower.config, peaks)
        if not verdict.ok:
            self.refuse(verdict)
            return verdict
        follower.tracking.start()
        follower.set_state(State.MOVING)
        self.setpoints_accepted += 1
        return verdict

    def append(self, window: SetpointTrajectory) -> Outcome:
        """Append a continuation to the motion played; a late stop then goes on by itself."""
        follower = self.follower
        playback = follower.playback
        self.setpoints_received += 1
        verdict = self._may_accept()
        if verdict.ok:
            verdict = continuation_verdict(follower.config, playback.setpoint, window)
        if not verdict.ok:
            self.refuse(verdict)
            return verdict
        # Knots before both the command and the tracking's match are played.
        keep_from = min(playback.path_time, follower.tracking.progress_time)
        playback.append(window, keep_from)
        follower.retarget()
        self.setpoints_accepted += 1
        follower.set_state(follower.state)  # a change to publish
        return OK

    def refuse(self, verdict: Outcome) -> None:
        """Count a refused setpoint and keep why."""
        self.setpoints_refused += 1
        self.last_refusal = f'{verdict.code}: {verdict.reason}'
        self.follower.set_state(self.follower.state)

    def _long_enough(self, setpoint: SetpointTrajectory, peaks) -> Outcome:
        """OK if an open new motion is longer than a stop along it from the scale it runs at."""
        config = self.follower.config
        moving = any(setpoint.velocities[0]) or any(setpoint.accelerations[0])
        scale = max(config.feed_override, 1.0 if moving else 0.0)
        needed = stop_along_needs(setpoint, peaks, config.limits, config.control_period, scale)
        if setpoint.duration - setpoint.times[0] <= needed:
            return Outcome(Code.WINDOW_TOO_SHORT,
                           f'ends moving after {setpoint.duration:.6g} s of path time; a stop '
                           f'along it at scale {scale:g} needs up to {needed:.6g} s')
        return OK

    def _start_time(self, setpoint: SetpointTrajectory, now: float) -> float:
        """When an unstamped setpoint's path time 0 is: the newest command's time, or ``now``.

        The newest command is the state the setpoint starts from when no
        join is needed (the join lands on the setpoint's clock otherwise),
        so its clock starts there and the next cycle already plays one
        period of the motion, instead of a fraction of one that a start
        from rest hardly moves.  Never more than a period before ``now``:
        no command of the motion is stamped before it was received.
        """
        clock = self.follower.clock
        if setpoint.start_time is not None or clock.origin is None:
            return now  # a stamped start keeps its own time (one in the past: now)
        newest = clock.time_of(clock.cycle)
        return min(now, max(newest, now - clock.period))

    def _may_accept(self) -> Outcome:
        follower = self.follower
        if not follower.intake.seeded:
            return Outcome(CommonCode.NO_FEEDBACK, 'no joint_states received yet: the start '
                                                   'state is unknown')
        if follower.state is State.FAULT:
            return Outcome(Code.FAULT, f'in fault ({follower.last_fault}); call ~/reset once '
                                       f'the cause is gone')
        if follower.state in (State.STOPPING, State.HOLDING):
            return Outcome(Code.STOPPED, f'{follower.state} after ~/stop; call ~/reset to '
                                         f'accept setpoints again')
        return OK
