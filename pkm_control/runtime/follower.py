"""Streaming jerk-limited joint motion: the follower's state machine (no ROS).

n joints: the two sliders (rho1, rho2) and, on a machine with a Z slide,
z (n = len(joint_names), 2 or 3); one Ruckig of n DOF plays them together.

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
- :mod:`~pkm_control.runtime.windows`: new motions and continuation windows in;
- :mod:`~pkm_control.runtime.playback`: the setpoint played: start, each cycle's state;
- :mod:`~pkm_control.runtime.feed`: tau and the feed scale, peaks, refusal;
- :mod:`~pkm_control.runtime.stream`: the Ruckig stream: join, check, brake;
- :mod:`~pkm_control.runtime.brake`: the brake's reach, the stop plans;
- :mod:`~pkm_control.runtime.feedback`: measured states, the watchdog;
- :mod:`~pkm_control.runtime.clock`: control cycles and catching up;
- :mod:`~pkm_control.runtime.tracking`: following error, lag, deviations;
- :mod:`~pkm_control.runtime.in_position`: settled at the final command, its timeout;
- :mod:`~pkm_control.runtime.status`: the ``trajectory_status`` snapshot;
- :mod:`~pkm_control.runtime.config` and :mod:`~pkm_control.runtime.codes`.

Joint range.  Ruckig 0.19.4 ignores position limits, so they are enforced
here twice: setpoints are refused when a knot or a Hermite segment leaves
[0, Drho] (a slider) or z_range (the Z slide); and every new command state
must be able to stop inside each range widened by tol with the
jerk-limited brake.  If it could not, the cycle
is discarded and the follower brakes from the previous state, which could,
and faults.

States (:class:`~pkm_control.contract.TrajectoryState`): idle (holding the
last commanded position, accepting setpoints), moving, paused (``hold`` or
feed override 0: stopped on the path; ``resume`` goes on; or an open
window whose continuation is late, WINDOW_LATE: it goes on when that
arrives), stopping
(``stop``: the scale to 0 along the path, or a jerk-limited brake while
joining), holding (stopped on request; setpoints refused until ``reset``),
fault (braked in joint space; refused until ``reset`` once the cause is gone).

Unreferenced drives (:meth:`TrajectoryFollower.set_referenced`): their
positions mean nothing (they home on their own), so setpoints are refused
(NOT_HOMED) and the command tracks each measured position, without
following-error or range checks; once referenced, the command starts again
from the measured state (as after ~/reset).

Faults: no fresh feedback for longer than ``feedback_timeout``; a
following error (measured joint position minus the command at the
measurement's time) above ``max_following_error``; a Ruckig error; a
command state that could not stop inside the joint range; a setpoint that
the per-cycle check finds beyond the limits (BEYOND_LIMITS); feedback
outside the joint range when the axes are first seen; the axes not in
position ``settle_timeout`` after the commands ended (SETTLE_TIMEOUT).
"""

from __future__ import annotations

import dataclasses
import math
from typing import List, Optional

from pkm_control.contract import TrajectoryState
from pkm_control.outcome import OK, CommonCode, Outcome
from pkm_control.runtime.clock import ControlClock
from pkm_control.runtime.codes import FollowerCode
from pkm_control.runtime.cycles import Command, ControlLoop
from pkm_control.runtime.config import OPTION_SPECS, FollowerConfig, JointLimits
from pkm_control.runtime.feedback import range_verdict
from pkm_control.runtime.in_position import InPosition
from pkm_control.runtime.intake import FeedbackIntake
from pkm_control.runtime.playback import Event, Playback
from pkm_control.runtime.setpoint import SetpointTrajectory
from pkm_control.runtime.status import FollowerStatus, trajectory_status
from pkm_control.runtime.stream import CommandStream, Mode
from pkm_control.runtime.tracking import CommandHistory, TrackingMetrics
from pkm_control.runtime.windows import SetpointIntake

__all__ = ['Command', 'TrajectoryFollower']

State = TrajectoryState
Code = FollowerCode
_OPTIONS = frozenset(spec.name for spec in OPTION_SPECS)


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
    # The setpoint followed (or None) and its clock (FeedScale: tau, s, s').
    setpoint, feed = _Part('playback'), _Part('playback')
    setpoints_received, setpoints_accepted, setpoints_refused, last_refusal = (
        _Part('setpoints') for _ in range(4))

    def __init__(self, config: FollowerConfig):
        self.config = config
        self.stream = CommandStream(config)
        self.playback = Playback(config.control_period)
        self.clock = ControlClock(config.control_period)
        self.history = CommandHistory()
        self.tracking = TrackingMetrics(config.geometry)
        self.intake = FeedbackIntake(config.joint_names, self.clock, self.stream, self.history,
                                     self.tracking)
        self.monitor = self.intake.monitor
        self.settle = InPosition()
        self.loop = ControlLoop(self.clock, self.stream, self.playback, self.history,
                                self.tracking, self._fault, self._on_event, self._on_rest)
        self.state = State.IDLE
        self._last_tick = None
        self.fault_code = ''
        self.last_fault = ''
        self.setpoints = SetpointIntake(self)
        self.stop_note = ''   # how the last ~/stop stops, if not along the path
        # Follower time (s) of the command that ended the last motion at its
        # end (NaN before any): trajectory_status motion_end_stamp.
        self.motion_end_time = math.nan
        self._brake_to_idle = False  # a brake begun by finish() ends idle
        self.last_tick_commands: List[Command] = []
        self._changed = True
        self.not_homed = ''   # why the drives are not referenced; '' when they are

    # ----------------------------------------------------------- settings
    @property
    def origin(self) -> float:
        """Follower time of control cycle 0 (s); 0.0 before the first command."""
        return 0.0 if self.clock.origin is None else self.clock.origin

    def at_rest(self) -> bool:
        """True when the command is not moving (idle, holding, or a settled fault)."""
        return self.stream.mode in (Mode.NONE, Mode.HOLD)

    def set_limits(self, limits: JointLimits) -> Outcome:
        """New per-joint limits; only while the command is at rest."""
        if limits.count != self.config.joint_count:
            return Outcome(Code.OUT_OF_RANGE,
                           f'max_joint_velocity: must have one value per joint '
                           f'({self.config.joint_count}), got {limits.count}')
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
        self.retarget()
        return OK

    @property
    def feed_override(self) -> float:
        """The feed override in force (1 plays setpoints as timed)."""
        return self.config.feed_override

    @property
    def feed_scale(self) -> float:
        """The feed scale s of the current command (0 when nothing plays)."""
        return self.playback.scale if self.stream.mode is Mode.PLAY else 0.0

    def retarget(self) -> None:
        """The scale asked for: 0 on hold, stop or a late window, else the override."""
        target = self.playback.retarget(self.state is State.STOPPING, self.config.feed_override)
        if self.state is State.PAUSED and target > 0.0:
            self.set_state(State.MOVING)

    # ----------------------------------------------------------- requests
    def submit(self, now: float, names, times, positions, velocities,
               start_time: Optional[float] = None, accelerations=None) -> Outcome:
        """Validate a setpoint and start it (time 0) or append it (a continuation).

        See :mod:`~pkm_control.runtime.windows`.  With ``accelerations`` (m/s^2
        per point, or None / empty) the knots are a quintic Hermite's; the
        segment peaks must be within the limits (:func:`limit_verdict`).  A
        refused setpoint changes nothing: the motion in progress goes on.
        """
        if self.not_homed:
            self.setpoints.setpoints_received += 1
            verdict = Outcome(CommonCode.NOT_HOMED, self.not_homed)
            self.setpoints.refuse(verdict)
            return verdict
        return self.setpoints.submit(now, names, times, positions, velocities, start_time,
                                     accelerations)

    def refuse_setpoint(self, verdict: Outcome) -> Outcome:
        """Count a setpoint refused before its content is looked at.

        TOO_LARGE from its serialised size, UNPAIRED_SOURCE from who may have
        sent it; the motion in progress goes on as for any refused setpoint.
        """
        self.setpoints.setpoints_received += 1
        self.setpoints.refuse(verdict)
        return verdict

    def set_referenced(self, now: float, not_homed: str = '') -> Outcome:
        """The drives' reference: ``not_homed`` says why they are not referenced, '' if they are.

        Becoming unreferenced drops the motion (the drives home by
        themselves, ignoring commands); becoming referenced starts the
        command from the measured state (FEEDBACK_OUT_OF_RANGE, JOINT_RANGE:
        a fault); a follower in fault stays there until :meth:`reset`.
        """
        was, self.not_homed = self.not_homed, not_homed
        if not_homed and not was:
            self.playback.clear()
            self.stream.enter_hold()
            if self.state is not State.FAULT:
                self.set_state(State.IDLE)
        elif was and not not_homed and self.intake.seeded and self.state is not State.FAULT:
            positions, velocities = self.monitor.measured
            verdict = self.intake.seed(positions, velocities, self.config)
            if not verdict.ok:
                self._fault(verdict.code, verdict.reason)
                return verdict
            self.tracking.following_error = 0.0
            self.set_state(State.IDLE)
        return OK

    def set_trajectory(self, setpoint: SetpointTrajectory, now: float, peaks=None) -> Outcome:
        """Play ``setpoint`` as a new motion, joined from the command first (SetpointIntake)."""
        return self.setpoints.start(setpoint, now, peaks)

    def complete(self) -> None:
        """Compute what a new setpoint's start deferred: its exact segment peaks.

        Its limit check passed on the peaks' hull bounds
        (:func:`~pkm_control.runtime.feed.limit_verdict`), so that its first
        commands did not wait for the Bernstein halvings; a change of the
        feed scale needs the peaks and would compute them then, inside a
        control cycle.  Call this after a cycle's commands are out.
        """
        if self.playback.peaks is not None:
            self.playback.peaks.resolve()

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
            self.set_state(State.STOPPING)
            self.stop_note = self.playback.stop_off_the_path(self.config,
                                                             self.stream.brake_reach)
            if not self.stop_note:
                self.retarget()
                return Outcome(OK.code, 'stopping along the path')
            self.playback.clear()
            self.stream.enter_brake()
            return Outcome(OK.code, self.stop_note)
        self.playback.clear()
        if mode in (Mode.JOIN, Mode.BRAKE):
            self.stream.enter_brake()
            self.set_state(State.STOPPING)
            return Outcome(OK.code, 'stopping')
        self.set_state(State.HOLDING)
        return Outcome(OK.code, 'holding')

    def finish(self, now: float) -> Outcome:
        """The sender ends the motion (an empty ``joint_setpoints``): stop, then idle.

        Playing, the scale goes to 0 along the path, as for a late window
        (jerk-limited), and the motion ends there: idle, setpoints accepted,
        no :meth:`reset`; already still on the path (a late window's stop,
        a feed hold), it ends at once.  Joining, the jerk-limited brake
        stops, then idle.  Anything else (idle, an operator's stop, a
        fault) is left as it is.  A new motion may replace the one ending.
        """
        if self.state not in (State.MOVING, State.PAUSED):
            return Outcome(OK.code, f'nothing to end (state {self.state})')
        mode = self.stream.mode
        if mode is Mode.PLAY and self.playback.setpoint is not None:
            self.playback.ending = True
            self.retarget()
            if self.playback.still():
                self._end_motion()
                return Outcome(OK.code, 'ended where it was still on the path: idle')
            return Outcome(OK.code, 'ending: stopping along the path, then idle')
        self.playback.clear()
        if mode in (Mode.JOIN, Mode.BRAKE):
            self.stream.enter_brake()
            self._brake_to_idle = True
            return Outcome(OK.code, 'ending while joining: braking, then idle')
        self.set_state(State.IDLE)
        return Outcome(OK.code, 'idle')

    def hold(self, now: float) -> Outcome:
        """Feed hold: the scale to 0 along the path, then PAUSED; :meth:`resume` goes on."""
        if self.state not in (State.MOVING, State.PAUSED):
            return Outcome(Code.NOT_PLAYING, f'nothing to hold (state {self.state})')
        self.playback.held = True
        self.retarget()
        return Outcome(OK.code, 'paused' if self.state is State.PAUSED else 'holding on the path')

    def resume(self, now: float) -> Outcome:
        """Leave a feed hold: the scale back to the feed override."""
        if not self.playback.held and self.state is not State.PAUSED:
            return Outcome(Code.NOT_PLAYING, f'no hold to resume (state {self.state})')
        self.playback.held = False
        self.retarget()
        if self.playback.starved:
            return Outcome(OK.code, 'resumed, but the next window is late (WINDOW_LATE): '
                                    'paused until it arrives')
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
            self.playback.held = False
            self.stop_note = ''
            self.set_state(State.IDLE)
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
        verdict = self.intake.seed(positions, velocities, self.config)
        if not verdict.ok:
            self._fault(verdict.code, verdict.reason)
            return verdict
        self.tracking.following_error = 0.0
        self.playback.held = False
        self.fault_code = ''
        self.set_state(State.IDLE)
        return Outcome(OK.code, 'idle')

    # ----------------------------------------------------------- feedback
    def feedback(self, now: float, names, positions, velocities=(),
                 stamp: Optional[float] = None) -> Outcome:
        """A measured sample (matched by name); checks the following error.

        :param now: Receipt time (s).
        :param stamp: Measurement time (s, follower clock), or None; a stamp
            that does not advance makes the sample stale (frozen feedback).
        """
        if self.not_homed:
            return self._track(now, names, positions, velocities, stamp)
        first = not self.intake.seeded
        verdict, fault = self.intake.take(now, names, positions, velocities, stamp,
                                          self.config)
        if fault is not None and (first or self.state is not State.FAULT):
            self._fault(fault.code, fault.reason)
        if first and verdict.ok:
            self._changed = True
        return verdict

    def _track(self, now: float, names, positions, velocities, stamp) -> Outcome:
        """Unreferenced: the command is the measured position, at rest; nothing is checked."""
        verdict = self.intake.monitor.accept(now, names, positions, velocities, stamp)
        if verdict.ok:
            self.stream.seed(self.monitor.measured[0], (0.0,) * self.config.joint_count,
                             self.config.limits)
            self.history.restart(self.clock.cycle + 1)
            self._changed |= not self.intake.seeded
            self.intake.seeded = True
        return verdict

    def feedback_age(self, now: float) -> float:
        """Seconds since the last fresh feedback sample (inf if none)."""
        return self.monitor.age(now)

    def feedback_fresh(self, now: float) -> bool:
        """True if the last fresh sample is within feedback_timeout."""
        return self.monitor.fresh(now, self.config.feedback_timeout)

    # ----------------------------------------------------------- control
    def tick(self, now: float, ahead: bool = False) -> Optional[Command]:
        """Run the control cycles due by ``now``; the newest command, or None.

        Normally one cycle per call.  If the caller was late by whole
        periods, the missed cycles are computed too (the command clock stays
        locked to ``now`` and each sample's time matches its cycle) and kept
        in ``last_tick_commands``, oldest first, so that a caller can send
        every cycle's command; beyond MAX_CATCH_UP_TIME the rest of the gap
        is skipped and the setpoint paused by as much.  None before the first
        feedback, or when no cycle is due yet.

        ``ahead``: also run the next cycle if its time is less than a
        period (and :data:`~pkm_control.runtime.clock.MAX_AHEAD`) after
        ``now``: a caller that has just had a motion accepted sends its
        first command without waiting for the next tick; the command is
        still for its own cycle's time, and the regular tick after it finds
        that cycle done.
        """
        self.last_tick_commands = []
        previous_tick, self._last_tick = self._last_tick, now
        if not self.intake.seeded:
            return None
        cycles = self.loop.due(now, ahead)
        if cycles <= 0:
            return None
        if self.monitor.timed_out(previous_tick, now, self.config.feedback_timeout) and \
                self.state is not State.FAULT:
            self._fault(Code.FEEDBACK_TIMEOUT, self.monitor.silence(now, self.config))
        self.loop.run(cycles, self.config, self.last_tick_commands)
        self._check_settling()
        return self.last_tick_commands[-1]

    def _check_settling(self) -> None:
        """In position once the commands have ended (idle or holding), else its fault."""
        resting = self.state in (State.IDLE, State.HOLDING) and self.at_rest()
        monitor = self.monitor
        changed, fault = self.settle.update(
            self.last_tick_commands, resting, monitor.measured,
            monitor.time if monitor.stamp is None else monitor.stamp, self.config)
        self._changed = self._changed or changed
        if fault is not None:
            self._fault(fault.code, fault.reason)

    def _on_event(self, event: Event) -> None:
        """A playback cycle reached the end, began a late window's stop, or settled at 0."""
        if event is Event.LATE:
            self._changed = True  # pause_code WINDOW_LATE; PAUSED once still
        elif event is Event.END and self.playback.setpoint.is_open and \
                self.playback.scale > 0.0:
            # The stop along the path came too late (its bound is not a proof):
            # the command must not freeze at speed; the jerk-limited brake stops.
            self._fault(Code.WINDOW_LATE, 'an open window ended at speed before its '
                                          'continuation arrived: braked in joint space')
        elif event is Event.STILL and self.playback.ending and self.state is not State.STOPPING:
            self._end_motion()  # the sender ended it (finish): stopped on the path
        elif event is Event.END or self.state is State.STOPPING:
            # At the setpoint's end, or stopped on the path by ~/stop.
            stopping = self.state is State.STOPPING
            if not stopping:
                # This cycle (clock.cycle + 1, not yet counted) is the first at the end.
                self.motion_end_time = self.clock.time_of(self.clock.cycle + 1)
            self.playback.clear()
            self.stream.enter_hold()
            self.set_state(State.HOLDING if stopping else State.IDLE)
        elif self.state is State.MOVING:
            self.set_state(State.PAUSED)

    def _on_rest(self) -> None:
        """A brake came to rest: holding after ~/stop, idle after finish (a fault stays)."""
        finishing, self._brake_to_idle = self._brake_to_idle, False
        if self.state is State.STOPPING:
            self.set_state(State.HOLDING)
        elif finishing and self.state in (State.MOVING, State.PAUSED):
            self.set_state(State.IDLE)
        else:
            self._changed = True

    def _end_motion(self) -> None:
        """The motion ends where the command is: nothing plays, idle."""
        self.playback.clear()
        self.stream.enter_hold()
        self.set_state(State.IDLE)

    def _fault(self, code: FollowerCode, reason: str):
        self.fault_code = code
        self.last_fault = f'{code}: {reason}'
        self.playback.clear()
        self.playback.held = False
        if self.stream.mode in (Mode.JOIN, Mode.PLAY, Mode.BRAKE):
            self.stream.enter_brake()
        elif self.stream.mode is Mode.NONE:
            self.stream.mode = Mode.HOLD
        self.set_state(State.FAULT)

    def set_state(self, state: TrajectoryState):
        """Enter ``state`` (the same one again marks a change to publish)."""
        self.state = state
        self._changed = True

    # ----------------------------------------------------------- status
    def take_changed(self) -> bool:
        """True once after every state change or event (for on-change publishing)."""
        changed, self._changed = self._changed, False
        return changed

    def command(self) -> Optional[tuple]:
        """Current commanded (positions, velocities, accelerations), or None."""
        return self.stream.state() if self.intake.seeded else None

    def status(self, now: float) -> FollowerStatus:
        """Snapshot for trajectory_status (see :func:`runtime.status.trajectory_status`)."""
        return trajectory_status(self, now)
