"""Streaming jerk-limited slider motion: the follower's state machine (no ROS).

Time is passed in explicitly (seconds, any origin, monotonic), so
everything here is unit-testable without DDS.

:class:`TrajectoryFollower` turns joint setpoint trajectories (knots with
position and velocity, interpolated by cubic Hermite) into a command stream
at a fixed control period, with ONE persistent Ruckig object updated once
per control cycle.  It is the state machine; its parts do one job each:

- :mod:`~pkm_control.runtime.setpoint`: setpoints checked and sampled;
- :mod:`~pkm_control.runtime.stream`: the Ruckig stream, the lookahead;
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
last commanded position, accepting setpoints), moving, stopping (``stop``:
jerk-limited brake), holding (stopped on request; setpoints refused until
``reset``), fault (braked; refused until ``reset`` once the cause is gone).

Faults: no fresh feedback for longer than ``feedback_timeout``; a
following error (measured slider position minus the command at the
measurement's time) above ``max_following_error``; a Ruckig error; a
command state that could not stop inside the joint range; feedback outside
the joint range when the axes are first seen.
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
        """Change the OPTION_SPECS settings (lookahead, ...), validated as in FollowerConfig."""
        unknown = set(changes) - _OPTIONS
        if unknown:
            return Outcome(Code.UNKNOWN_OPTION, f'cannot change {sorted(unknown)} at run time')
        try:
            self.config = dataclasses.replace(self.config, **changes)
        except ValueError as error:
            return Outcome(Code.OUT_OF_RANGE, str(error))
        return OK

    # ----------------------------------------------------------- requests
    def submit(self, now: float, names, times, positions, velocities,
               start_time: Optional[float] = None) -> Outcome:
        """Validate a setpoint (see :func:`validate_setpoint`) and follow it if good.

        A refused setpoint changes nothing: the motion in progress goes on.
        """
        setpoint, verdict = validate_setpoint(self.config, names, times, positions,
                                              velocities, start_time)
        if not verdict.ok:
            self.setpoints_received += 1
            self.refuse(verdict)
            return verdict
        return self.set_trajectory(setpoint, now)

    def set_trajectory(self, setpoint: SetpointTrajectory, now: float) -> Outcome:
        """Follow ``setpoint`` from now (or its start time), blending from the command."""
        self.setpoints_received += 1
        verdict = self._may_accept()
        if not verdict.ok:
            self.refuse(verdict)
            return verdict
        start = setpoint.start_time
        # A start in the past (stamped by the sender, delivered later) starts now.
        setpoint.start_time = now if start is None or start < now else start
        self._setpoint = setpoint
        self.tracking.start()
        self._set_state(State.MOVING)
        self.stream.start_tracking(self.config.lookahead)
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
        """Jerk-limited stop, then hold; setpoints are refused until :meth:`reset`."""
        if self.state is State.FAULT:
            return Outcome(Code.FAULT, f'already stopped by a fault ({self.last_fault})')
        if self.state in (State.STOPPING, State.HOLDING):
            return Outcome(OK.code, f'already {self.state}')
        self._setpoint = None
        if self.stream.mode in (Mode.TRACK, Mode.BRAKE):
            self.stream.enter_brake()
            self._set_state(State.STOPPING)
            return Outcome(OK.code, 'stopping')
        self._set_state(State.HOLDING)
        return Outcome(OK.code, 'holding')

    def reset(self, now: float) -> Outcome:
        """Leave holding or fault (once the cause is gone) for idle."""
        if self.state in (State.IDLE, State.MOVING):
            return Outcome(OK.code, f'nothing to reset (state {self.state})')
        if self.state is State.STOPPING:
            return Outcome(Code.STILL_STOPPING, 'still braking; reset once holding')
        if self.state is State.HOLDING:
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
            if self._setpoint is not None:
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
        result, fault = stream.step(self._setpoint, t - clock.period, self.config)
        if fault is not None:
            self._fault(fault.code, fault.reason)
        if result is not None:
            stream.commit()
        clock.cycle += 1
        self.history.append(stream.position)
        if stream.mode is Mode.TRACK:
            setpoint = self._setpoint
            self.tracking.measure(setpoint, t, stream.position, clock.period)
            if result == Result.Finished and t - setpoint.start_time >= setpoint.duration:
                self.tracking.finish()
                self._setpoint = None
                stream.enter_hold()
                self._set_state(State.IDLE)
        elif stream.mode is Mode.BRAKE and result == Result.Finished:
            stream.enter_hold()
            if self.state is State.STOPPING:
                self._set_state(State.HOLDING)
            else:
                self._changed = True

    def _fault(self, code: FollowerCode, reason: str):
        self.fault_code = code
        self.last_fault = f'{code}: {reason}'
        self._setpoint = None
        if self.stream.mode in (Mode.TRACK, Mode.BRAKE):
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
