"""Streaming jerk-limited slider motion: the follower's state machine (no ROS).

Time is passed in explicitly (seconds, any origin, monotonic), so
everything here is unit-testable without DDS.

:class:`TrajectoryFollower` plays joint setpoint trajectories at a fixed
control period: the command of each cycle is the setpoint sampled at the
cycle's setpoint time tau, which advances by the feed scale s (feed hold,
override, ~/stop along the path).  ONE persistent Ruckig object, updated
once per control cycle, is the limit check during playback and the
jerk-limited generator for what is not the setpoint: joining it, the fault
brake.  Setpoints asking for more than the limits (+1 %) are refused on
receipt (BEYOND_LIMITS).  It is the state machine; its parts do one job each:

- :mod:`~pkm_control.runtime.setpoint`: setpoints checked and sampled;
- :mod:`~pkm_control.runtime.feed`: tau and the feed scale, peaks, refusal;
- :mod:`~pkm_control.runtime.stream`: the Ruckig stream: join, check, brake;
- :mod:`~pkm_control.runtime.brake`: the brake's reach, the stop plans;
- :mod:`~pkm_control.runtime.feedback`: measured states, the watchdog;
- :mod:`~pkm_control.runtime.clock`: control cycles and catching up;
- :mod:`~pkm_control.runtime.tracking`: following error, lag, deviations;
- :mod:`~pkm_control.runtime.status`: the ``trajectory_status`` snapshot;
- :mod:`~pkm_control.runtime.config` and :mod:`~pkm_control.runtime.codes`.

Joint range.  Ruckig 0.19.4 ignores position limits, so they are enforced
here twice: setpoints are refused when a knot or a Hermite segment leaves
[0, Drho]; and every new command state must be able to stop inside
[-tol, Drho + tol] with the jerk-limited brake.  If it could not, the cycle
is discarded and the follower brakes from the previous state, which could,
and faults.

States (:class:`~pkm_control.contract.TrajectoryState`): idle (holding the
last commanded position, accepting setpoints), moving, paused (``hold`` or
feed override 0: stopped on the path; ``resume`` goes on), stopping
(``stop``: the scale to 0 along the path, or a jerk-limited brake while
joining), holding (stopped on request; setpoints refused until ``reset``),
fault (braked in joint space; refused until ``reset`` once the cause is gone).

Faults: no fresh feedback for longer than ``feedback_timeout``; a
following error (measured slider position minus the command at the
measurement's time) above ``max_following_error``; a Ruckig error; a
command state that could not stop inside the joint range; a setpoint that
the per-cycle check finds beyond the limits (BEYOND_LIMITS); feedback
outside the joint range when the axes are first seen.
"""

from __future__ import annotations

import dataclasses
from typing import List, NamedTuple, Optional

from ruckig import Result

from pkm_control.contract import TrajectoryState
from pkm_control.outcome import OK, CommonCode, Outcome
from pkm_control.runtime.clock import ControlClock
from pkm_control.runtime.codes import FollowerCode
from pkm_control.runtime.config import OPTION_SPECS, FollowerConfig, JointLimits
from pkm_control.runtime.feed import FeedScale, limit_verdict, segment_peaks
from pkm_control.runtime.feedback import FeedbackMonitor, range_verdict
from pkm_control.runtime.setpoint import SetpointTrajectory, validate_setpoint
from pkm_control.runtime.status import FollowerStatus, trajectory_status
from pkm_control.runtime.stream import CommandStream, Mode
from pkm_control.runtime.tracking import CommandHistory, TrackingMetrics

__all__ = ['Command', 'TrajectoryFollower']

State = TrajectoryState
Code = FollowerCode
_OPTIONS = frozenset(spec.name for spec in OPTION_SPECS)


class Command(NamedTuple):
    """One command sample.

    :param cycle: Control cycle index since the follower started commanding.
    :param time: Follower time the sample is for (s): origin + cycle * period.
    :param position: (m) per slider, internal order.
    :param velocity: (m/s) per slider.
    :param acceleration: (m/s^2) per slider.
    """

    cycle: int
    time: float
    position: tuple
    velocity: tuple
    acceleration: tuple


class _Part:
    """A read-only attribute of one of the follower's parts, under the same name."""

    def __init__(self, part: str):
        self.part = part

    def __set_name__(self, owner, name):
        self.name = name

    def __get__(self, follower, owner=None):
        return self if follower is None else getattr(getattr(follower, self.part), self.name)


class TrajectoryFollower:
    """Setpoint trajectories in, a jerk-limited command stream out (see module doc).

    Call :meth:`feedback` for every measured sample, :meth:`tick` from the
    control timer, and :meth:`submit`, :meth:`stop`, :meth:`reset` on
    requests.  All take ``now`` (s) on one monotonic clock.
    """

    # The parts' figures, read through the follower (one _Part each).
    (progress, following_error, following_error_max, tracking_lag, tracking_lag_max,
     tracking_deviation_max) = (_Part('tracking') for _ in range(6))
    catch_up_cycles, last_tick_cycles, skipped_time = (_Part('clock') for _ in range(3))
    ruckig_recoveries, last_ruckig_error = _Part('stream'), _Part('stream')

    def __init__(self, config: FollowerConfig):
        self.config = config
        self.stream = CommandStream(config)
        self.feed = FeedScale(config.control_period)
        self._peaks = None
        self._held = False     # ~/hold asks for scale 0
        self._start_scale = 1.0
        self._feed_started = False  # the feed clock runs (tau, s) for the setpoint played
        self.clock = ControlClock(config.control_period)
        self.history = CommandHistory()
        self.monitor = FeedbackMonitor(config.joint_names)
        self.tracking = TrackingMetrics(config.geometry)
        self.state = State.IDLE
        self._seeded = False
        self._last_tick = None
        self._setpoint: Optional[SetpointTrajectory] = None
        self.fault_code = ''
        self.last_fault = ''
        self.setpoints_received = self.setpoints_accepted = self.setpoints_refused = 0
        self.last_refusal = ''
        self.last_tick_commands: List[Command] = []
        self._changed = True

    # ----------------------------------------------------------- settings
    @property
    def origin(self) -> float:
        """Follower time of control cycle 0 (s); 0.0 before the first command."""
        return 0.0 if self.clock.origin is None else self.clock.origin

    @property
    def setpoint(self) -> Optional[SetpointTrajectory]:
        """The setpoint being followed, or None."""
        return self._setpoint

    def at_rest(self) -> bool:
        """True when the command is not moving (idle, holding, or a settled fault)."""
        return self.stream.mode in (Mode.NONE, Mode.HOLD)

    def set_limits(self, limits: JointLimits) -> Outcome:
        """New per-slider limits; only while the command is at rest."""
        if not self.at_rest():
            return Outcome(Code.MOVING, f'limits can change only while the sliders are at rest '
                                        f'(state {self.state})')
        self.config = dataclasses.replace(self.config, limits=limits)
        self.stream.apply_limits(limits)
        return OK

    def set_options(self, **changes) -> Outcome:
        """Change the OPTION_SPECS settings (feed_override, ...), checked as in FollowerConfig."""
        unknown = set(changes) - _OPTIONS
        if unknown:
            return Outcome(Code.UNKNOWN_OPTION, f'cannot change {sorted(unknown)} at run time')
        try:
            self.config = dataclasses.replace(self.config, **changes)
        except ValueError as error:
            return Outcome(Code.OUT_OF_RANGE, str(error))
        self._retarget()
        return OK

    @property
    def feed_override(self) -> float:
        """The feed override in force (1 plays setpoints as timed)."""
        return self.config.feed_override

    @property
    def feed_scale(self) -> float:
        """The feed scale s of the current command (0 when nothing plays)."""
        return self.feed.scale if self.stream.mode is Mode.PLAY else 0.0

    def _retarget(self) -> None:
        """The scale asked for: 0 on hold or stop, else the override."""
        self.feed.target = 0.0 if self._held or self.state is State.STOPPING \
            else self.config.feed_override
        if self.state is State.PAUSED and self.feed.target > 0.0:
            self._set_state(State.MOVING)

    # ----------------------------------------------------------- requests
    def submit(self, now: float, names, times, positions, velocities,
               start_time: Optional[float] = None) -> Outcome:
        """Validate a setpoint (see :func:`validate_setpoint`) and follow it if good.

        A refused setpoint changes nothing: the motion in progress goes on.
        """
        setpoint, verdict = validate_setpoint(self.config, names, times, positions,
                                              velocities, start_time)
        if verdict.ok:
            peaks = segment_peaks(setpoint)
            verdict = limit_verdict(self.config, peaks)
        if not verdict.ok:
            self.setpoints_received += 1
            self.refuse(verdict)
            return verdict
        return self.set_trajectory(setpoint, now, peaks)

    def set_trajectory(self, setpoint: SetpointTrajectory, now: float, peaks=None) -> Outcome:
        """Play ``setpoint`` from now (or its start time), joined from the command first.

        The join is Ruckig's time-optimal plan to the setpoint's start state
        (at the scale it will start with), rounded up to whole cycles; none
        when the command is already there.  A hold in force stays.
        """
        self.setpoints_received += 1
        verdict = self._may_accept()
        if not verdict.ok:
            self.refuse(verdict)
            return verdict
        peaks = segment_peaks(setpoint) if peaks is None else peaks
        start = setpoint.start_time
        # A start in the past (stamped by the sender, delivered later) starts now.
        setpoint.start_time = now if start is None or start < now else start
        p0, v0, a0 = setpoint.sample(0.0)
        self._retarget()
        # A setpoint that starts at rest may start held; a moving one at the override.
        moving_start = any(v0) or any(a0)
        s0 = self.feed.target if not moving_start else max(self.config.feed_override, 1.0)
        s0 = min(s0, 1.0)
        target = (p0, (v0[0] * s0, v0[1] * s0), (a0[0] * s0 * s0, a0[1] * s0 * s0))
        joining = not self.stream.at(target)
        if joining:
            try:
                self.stream.start_join(target, self.config.limits)
            except (RuntimeError, ValueError) as error:
                verdict = Outcome(Code.RUCKIG_ERROR, f'no join to the setpoint\'s start: '
                                                     f'{" ".join(str(error).split())[:200]}')
                self.refuse(verdict)
                return verdict
        self._setpoint, self._peaks, self._start_scale = setpoint, peaks, s0
        self._feed_started = False
        if not joining:
            self.stream.start_playing()
        self.tracking.start()
        self._set_state(State.MOVING)
        self.setpoints_accepted += 1
        return verdict

    def refuse(self, verdict: Outcome) -> None:
        """Count a refused setpoint and keep why."""
        self.setpoints_refused += 1
        self.last_refusal = f'{verdict.code}: {verdict.reason}'
        self._changed = True

    def _may_accept(self) -> Outcome:
        if not self._seeded:
            return Outcome(CommonCode.NO_FEEDBACK, 'no joint_states received yet: the start state '
                                             'is unknown')
        if self.state is State.FAULT:
            return Outcome(Code.FAULT, f'in fault ({self.last_fault}); call ~/reset once the '
                                       f'cause is gone')
        if self.state in (State.STOPPING, State.HOLDING):
            return Outcome(Code.STOPPED, f'{self.state} after ~/stop; call ~/reset to accept '
                                         f'setpoints again')
        return OK

    def stop(self, now: float) -> Outcome:
        """Stop along the path (scale to 0), then hold; setpoints refused until :meth:`reset`.

        While joining (not yet on the path) the stop is a jerk-limited brake.
        """
        if self.state is State.FAULT:
            return Outcome(Code.FAULT, f'already stopped by a fault ({self.last_fault})')
        if self.state in (State.STOPPING, State.HOLDING):
            return Outcome(OK.code, f'already {self.state}')
        mode = self.stream.mode
        if mode is Mode.PLAY:
            self._set_state(State.STOPPING)
            self._retarget()
            return Outcome(OK.code, 'stopping along the path')
        self._setpoint = None
        if mode in (Mode.JOIN, Mode.BRAKE):
            self.stream.enter_brake()
            self._set_state(State.STOPPING)
            return Outcome(OK.code, 'stopping')
        self._set_state(State.HOLDING)
        return Outcome(OK.code, 'holding')

    def hold(self, now: float) -> Outcome:
        """Feed hold: the scale to 0 along the path, then PAUSED; :meth:`resume` goes on."""
        if self.state not in (State.MOVING, State.PAUSED):
            return Outcome(Code.NOT_PLAYING, f'nothing to hold (state {self.state})')
        self._held = True
        self._retarget()
        return Outcome(OK.code, 'paused' if self.state is State.PAUSED else 'holding on the path')

    def resume(self, now: float) -> Outcome:
        """Leave a feed hold: the scale back to the feed override."""
        if not self._held and self.state is not State.PAUSED:
            return Outcome(Code.NOT_PLAYING, f'no hold to resume (state {self.state})')
        self._held = False
        self._retarget()
        if self.config.feed_override == 0.0:
            return Outcome(OK.code, 'resumed, but feed_override is 0: still paused')
        return Outcome(OK.code, 'resuming')

    def reset(self, now: float) -> Outcome:
        """Leave holding or fault (once the cause is gone) for idle."""
        if self.state in (State.IDLE, State.MOVING, State.PAUSED):
            return Outcome(OK.code, f'nothing to reset (state {self.state})')
        if self.state is State.STOPPING:
            return Outcome(Code.STILL_STOPPING, 'still braking; reset once holding')
        if self.state is State.HOLDING:
            self._held = False
            self._set_state(State.IDLE)
            return Outcome(OK.code, 'idle')
        if not self.at_rest():
            return Outcome(Code.STILL_STOPPING, 'the fault brake is still running')
        if not self.feedback_fresh(now):
            return Outcome(Code.FEEDBACK_TIMEOUT, self.monitor.silence(now, self.config))
        positions, velocities = self.monitor.measured
        verdict = range_verdict(self.config, positions)
        if not verdict.ok:
            return verdict
        # Axes may have moved while faulted (a following-error fault means
        # they were not where commanded): start again from where they are.
        verdict = self._seed(positions, velocities)
        if not verdict.ok:
            self._fault(verdict.code, verdict.reason)
            return verdict
        self.tracking.following_error = 0.0
        self._held = False
        self.fault_code = ''
        self._set_state(State.IDLE)
        return Outcome(OK.code, 'idle')

    # ----------------------------------------------------------- feedback
    def feedback(self, now: float, names, positions, velocities=(),
                 stamp: Optional[float] = None) -> Outcome:
        """A measured sample (matched by name); checks the following error.

        :param now: Receipt time (s).
        :param stamp: Measurement time (s, follower clock), or None; a stamp
            that does not advance makes the sample stale (frozen feedback).
        """
        verdict = self.monitor.accept(now, names, positions, velocities, stamp)
        if not verdict.ok:
            return verdict
        position, velocity = self.monitor.measured
        if not self._seeded:
            verdict = self._seed(position, velocity)
            if not verdict.ok:
                self._fault(verdict.code, verdict.reason)
            self._changed = True
            return OK
        command = self.history.at(stamp if stamp is not None else now, now, self.clock,
                                  self.stream.velocity)
        if command is not None:
            excess = self.tracking.follow(position, command, self.config)
            if excess and self.state is not State.FAULT:
                self._fault(Code.FOLLOWING_ERROR, excess)
        return OK

    def feedback_age(self, now: float) -> float:
        """Seconds since the last fresh feedback sample (inf if none)."""
        return self.monitor.age(now)

    def feedback_fresh(self, now: float) -> bool:
        """True if the last fresh sample is within feedback_timeout."""
        return self.monitor.fresh(now, self.config.feedback_timeout)

    def _seed(self, positions, velocities) -> Outcome:
        """Start commanding from a measured state (m, m/s); brake if it moves.

        :return: OK, or FEEDBACK_OUT_OF_RANGE / JOINT_RANGE when the axes are
            outside the range or cannot stop inside it.
        """
        self.stream.seed(positions, velocities, self.config.limits)
        # A jump of the command to where the axes are: old history is void.
        self.history.restart(self.clock.cycle + 1)
        self._seeded = True
        verdict = range_verdict(self.config, positions)
        if not verdict.ok:
            return Outcome(Code.FEEDBACK_OUT_OF_RANGE, verdict.reason)
        return self.stream.check_brake(self.config, *self.stream.state(),
                                       what='the measured state')

    # ----------------------------------------------------------- control
    def tick(self, now: float) -> Optional[Command]:
        """Run the control cycles due by ``now``; the newest command, or None.

        Normally one cycle per call.  If the caller was late by whole
        periods, the missed cycles are computed too (the command clock stays
        locked to ``now`` and each sample's time matches its cycle) and kept
        in ``last_tick_commands``, oldest first, so that a caller can send
        every cycle's command; beyond MAX_CATCH_UP_TIME the rest of the gap
        is skipped and the setpoint paused by as much.  None before the first
        feedback, or when no cycle is due yet.
        """
        self.last_tick_commands = []
        previous_tick, self._last_tick = self._last_tick, now
        if not self._seeded:
            return None
        clock = self.clock
        cycles, skipped = clock.due(now)
        if cycles <= 0:
            return None
        if skipped:
            # A very long stall of the caller: the setpoint's clock pauses
            # too, so the stall delays the motion rather than making it lag;
            # stamps before the stall no longer map onto cycles.
            if self._setpoint is not None and not self._feed_started:
                self._setpoint.start_time += skipped
            self.history.restart(clock.cycle + 1)
        if self.monitor.timed_out(previous_tick, now, self.config.feedback_timeout) and \
                self.state is not State.FAULT:
            self._fault(Code.FEEDBACK_TIMEOUT, self.monitor.silence(now, self.config))
        commands = self.last_tick_commands
        for _ in range(cycles):
            self._run_cycle()
            commands.append(Command(clock.cycle, clock.time_of(clock.cycle),
                                    *self.stream.state()))
        return commands[-1]

    def _run_cycle(self):
        # The current state is the command for cycle k (time t - dt); this
        # update produces cycle k + 1, for time t.
        clock, stream = self.clock, self.stream
        t = clock.time_of(clock.cycle + 1)
        reference = self._reference(t) if stream.mode is Mode.PLAY else None
        result, fault = stream.step(reference, self.config)
        if fault is not None:
            self._fault(fault.code, fault.reason)
        if result is not None:
            playing = stream.mode is Mode.PLAY
            stream.commit()
            if stream.joined():
                # The join landed on the setpoint's start state at time t:
                # its clock starts here (or later, for a future stamp).
                self._setpoint.start_time = max(self._setpoint.start_time, t)
                stream.start_playing()
            elif playing:
                self._after_play(t)
        clock.cycle += 1
        self.history.append(stream.position)
        if stream.mode is Mode.BRAKE and result == Result.Finished:
            stream.enter_hold()
            if self.state is State.STOPPING:
                self._set_state(State.HOLDING)
            else:
                self._changed = True

    def _reference(self, t: float):
        """The setpoint's state for the cycle at time ``t`` (s): at tau, scaled by s."""
        setpoint, feed = self._setpoint, self.feed
        if not self._feed_started:
            if t < setpoint.start_time and not any(setpoint.sample(0.0)[1]):
                return setpoint.sample(0.0)  # waiting at rest for its start time
            # Playback's first cycle: tau on the setpoint's clock (a start
            # between cycles gives a fraction of a period).
            feed.start(max(t - setpoint.start_time, 0.0), self._start_scale)
            self._feed_started = True
        else:
            feed.advance(self.config.limits, self._peaks)
        q, dq, ddq = setpoint.sample(feed.tau)
        s, rate = feed.scale, feed.rate
        s2 = s * s
        return (q, (dq[0] * s, dq[1] * s),
                (ddq[0] * s2 + dq[0] * rate, ddq[1] * s2 + dq[1] * rate))

    def _after_play(self, t: float) -> None:
        """Progress, the end of the setpoint, and the pauses of a playback cycle."""
        setpoint, feed = self._setpoint, self.feed
        if not self._feed_started:
            return
        tau = feed.tau
        self.tracking.measure(setpoint, min(tau, setpoint.duration), self.stream.position,
                              self.clock.period)
        if tau >= setpoint.duration:
            self.tracking.finish()
            self._setpoint = None
            self.stream.enter_hold()
            self._set_state(State.HOLDING if self.state is State.STOPPING else State.IDLE)
            return
        if feed.target == 0.0 and feed.settled():
            if self.state is State.STOPPING:
                self._setpoint = None
                self.stream.enter_hold()
                self._set_state(State.HOLDING)
            elif self.state is State.MOVING:
                self._set_state(State.PAUSED)

    def _fault(self, code: FollowerCode, reason: str):
        self.fault_code = code
        self.last_fault = f'{code}: {reason}'
        self._setpoint = None
        self._held = False
        if self.stream.mode in (Mode.JOIN, Mode.PLAY, Mode.BRAKE):
            self.stream.enter_brake()
        elif self.stream.mode is Mode.NONE:
            self.stream.mode = Mode.HOLD
        self._set_state(State.FAULT)

    def _set_state(self, state: TrajectoryState):
        self.state = state
        self._changed = True

    # ----------------------------------------------------------- status
    def take_changed(self) -> bool:
        """True once after every state change or event (for on-change publishing)."""
        changed, self._changed = self._changed, False
        return changed

    def command(self) -> Optional[tuple]:
        """Current commanded (positions, velocities, accelerations), or None."""
        return self.stream.state() if self._seeded else None

    def status(self, now: float) -> FollowerStatus:
        """Snapshot for trajectory_status (see :func:`runtime.status.trajectory_status`)."""
        return trajectory_status(self, now)
