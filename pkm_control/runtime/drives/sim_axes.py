"""The simulated joint drives: commands in, fixed-step integration, feedback and status out.

:class:`SimAxes` is the coordinator: it takes commands into its
:class:`~pkm_control.runtime.drives.commands.CommandReference`, steps one
:class:`~pkm_control.runtime.drives.model.SliderDrive` per joint (the two
sliders and, on a machine with one, the Z slide: its own drive, the same
model, its end stops at z_range) at the
reference of each step, records the true state for its
:class:`~pkm_control.runtime.drives.feedback.FeedbackChannel`, and reports
the whole as a status.  The fixed step ``integration_step`` is the model's
own, whatever the rate at which commands arrive.  No ROS: time is passed
in explicitly (seconds on any monotonic scale).

Until referenced (:mod:`~pkm_control.runtime.drives.homing`), feedback and
commands are in the drives' own, offset, coordinates; :meth:`SimAxes.home`
searches the home switch and sets the reference.

The ``stalled_axis`` fault blocks one joint mechanically (velocity 0,
position fixed) while its reference moves on, so its following error
grows; on reset it resumes following.  Every fault clears when reset
(:meth:`SimAxes.clear_faults`) or set back to its neutral value.
"""

from __future__ import annotations

import dataclasses
import enum
import math
from typing import NamedTuple, Optional, Sequence, Tuple

from pkm_control.contract import DriveCommandState, DriveKey
from pkm_control.outcome import Outcome, format_value
from pkm_control.runtime.drives.commands import CommandReference
from pkm_control.runtime.drives.config import (END_STOP_TOLERANCE, PARAMETERS, DriveConfig,
                                               Faults, HomingConfig, SimAxesError)
from pkm_control.runtime.drives.feedback import Feedback, FeedbackChannel
from pkm_control.runtime.drives.homing import Homing
from pkm_control.runtime.drives.model import SliderDrive

__all__ = ['StatusLevel', 'Status', 'SimAxes']


class StatusLevel(enum.IntEnum):
    """Level of the drives' status (the values of diagnostic_msgs/DiagnosticStatus)."""

    OK = 0
    WARN = 1
    ERROR = 2


class Status(NamedTuple):
    """Drive status: a :class:`StatusLevel`, a human message, (key, value) strings."""

    level: StatusLevel
    message: str
    values: list


class SimAxes:
    """The simulated drives, one per joint: commands in, fixed-step integration, feedback out.

    :param config: A :class:`DriveConfig` (its joint_count: 2, or 3 with the Z slide).
    :param start_position: Initial joint positions (m), one per joint, inside their strokes.
    :param start_time: Model time of the initial state (s).
    :param joint_names: Names used in the status keys.
    :param homing: A :class:`HomingConfig`; None: referenced from the start,
        home_position the start position.
    :raises SimAxesError: for a start position outside the joint range.
    """

    def __init__(self, config: DriveConfig, start_position: Sequence[float],
                 start_time: float = 0.0, joint_names: Sequence[str] = ('rho1', 'rho2'),
                 homing: Optional[HomingConfig] = None):
        self.config = config
        self.joint_names = tuple(joint_names)
        why = PARAMETERS['start_position'].reason(start_position)
        if why is not None:
            raise SimAxesError('start_position', why)
        start = [float(v) for v in start_position]
        bounds = config.bounds
        if len(self.joint_names) != len(bounds):
            raise SimAxesError('joint_names', f'must name the {len(bounds)} joints of the '
                                              f'drives (joint_count), got '
                                              f'{list(self.joint_names)!r}', 'joint_names')
        if len(start) != len(bounds):
            raise SimAxesError('start_position', f'must have one value per joint '
                                                 f'({len(bounds)}: {list(self.joint_names)}), '
                                                 f'got {start!r}')
        for axis, (name, value, (low, high)) in enumerate(zip(self.joint_names, start, bounds)):
            if not low - END_STOP_TOLERANCE <= value <= high + END_STOP_TOLERANCE:
                where = 'z_range' if axis == 2 else 'the joint range'
                raise SimAxesError('start_position', f'must be within [{low!r}, {high!r}] m: '
                                                     f'{name} = {value!r} m is outside {where}')
        start = [min(max(v, low), high) for v, (low, high) in zip(start, bounds)]
        self._dt = config.integration_step
        self._start_time = float(start_time)
        self._steps = 0         # model time = start_time + steps * dt (+ skipped)
        self._skipped = 0.0     # time jumped over by catch-up limits (s)
        self._time_skips = 0
        self._axes = tuple(SliderDrive(config, axis, value) for axis, value in enumerate(start))
        self._commands = CommandReference(config, start)
        self._feedback = FeedbackChannel(config)
        self._faults = Faults()
        homing = homing or HomingConfig(config.joint_range, tuple(start), z_range=config.z_range)
        if homing.joint_count != len(bounds):
            raise SimAxesError('home_position', f'must have one value per joint '
                                                f'({len(bounds)}), got '
                                                f'{list(homing.home_position)!r}')
        self.homing = Homing(homing, self.joint_names)
        self._record()

    # ----------------------------------------------------------------- state
    @property
    def time(self) -> float:
        """Model time of the newest step (s)."""
        return self._start_time + self._steps * self._dt + self._skipped

    @property
    def position(self) -> Tuple[float, ...]:
        """True joint positions (m), before quantisation, noise and faults."""
        return tuple(axis.position for axis in self._axes)

    @property
    def velocity(self) -> Tuple[float, ...]:
        """True joint velocities (m/s)."""
        return tuple(axis.velocity for axis in self._axes)

    @property
    def reference(self) -> Tuple[float, ...]:
        """Commanded positions after the end-stop clamp (m)."""
        return tuple(self._commands.position)

    @property
    def following_error(self) -> Tuple[float, ...]:
        """Reference minus true position, per joint (m)."""
        return tuple(r - axis.position for r, axis in zip(self._commands.position, self._axes))

    @property
    def faults(self) -> Faults:
        """The injected faults."""
        return self._faults

    @property
    def samples_sent(self) -> int:
        """Feedback samples handed out (not dropped) so far."""
        return self._feedback.samples_sent

    def command_state(self) -> DriveCommandState:
        """NONE (no command yet), FRESH or STALE (older than command_timeout)."""
        return self._commands.state(self.time)

    # -------------------------------------------------------------- commands
    def set_command(self, positions: Sequence[float], velocities: Optional[Sequence[float]] = None,
                    now: Optional[float] = None, stamp: Optional[float] = None) -> Outcome:
        """Take a new command, effective from model time ``now``.

        The model is first integrated up to ``now`` with the previous
        command, so the command takes effect at the step it arrived in.

        :param positions: Commanded joint positions (m), model order.
        :param velocities: Commanded velocities (m/s) for the feed-forward;
            None: zeros.
        :param now: Arrival time (s); None means the current model time.
        :param stamp: Model time (s) the command is for, at most ``now``: the
            extrapolation runs from it.  None, in the future, or older than
            ``command_timeout`` (another clock) means the time it takes effect.
        :return: OK, or WRONG_LENGTH / NON_FINITE with the reason; a rejected
            command changes nothing.  A position beyond an end stop is
            accepted, clamped and counted (``limit_hits``).  While homing,
            HOMING: ignored and counted (``commands_ignored``).
        """
        if now is not None:
            self.advance(now)
        if velocities is None:
            velocities = (0.0,) * len(self._axes)
        verdict = self.homing.take_command()
        if not verdict.ok:
            return verdict
        # Commands are in the drives' coordinates: offset until referenced.
        offset = self.homing.offset
        positions = [p - o for p, o in zip(positions, offset)] if any(offset) else positions
        return self._commands.take(positions, velocities, self.time, stamp)

    def home(self) -> Outcome:
        """Start homing from the current state (see :mod:`~pkm_control.runtime.drives.homing`).

        :return: OK, or HOMING (already homing, or moving) / HOMING_FAILED with
            the reason (nothing changes).
        """
        return self.homing.start(self.position, self.time, self.velocity)

    def note_rejection(self, outcome: Outcome) -> None:
        """Count a command rejected before it reached the model (e.g. by name matching)."""
        self._commands.reject(outcome)

    def set_command_timeout(self, command_timeout: float) -> None:
        """Change the age (s) after which a command is stale.

        :raises SimAxesError: outside its bound.
        """
        self.config = dataclasses.replace(self.config, command_timeout=command_timeout)
        self._commands.timeout = self.config.command_timeout

    # ------------------------------------------------------------ integration
    def advance(self, now: float) -> int:
        """Integrate whole fixed steps up to model time ``now`` (s).

        :return: The number of steps taken (0 if ``now`` is within the current
            step or in the past).  A gap longer than ``max_catch_up`` is
            integrated for ``max_catch_up`` and the rest skipped, counted in
            ``time_skips``.
        """
        dt = self._dt
        steps = int(math.floor((now - self.time) / dt + 1e-9))
        if steps <= 0:
            return 0
        limit = max(1, int(self.config.max_catch_up / dt))
        if steps > limit:
            self._skipped += (steps - limit) * dt
            self._time_skips += 1
            self._feedback.restart()
            self._record()
            steps = limit
        for _ in range(steps):
            self._step()
        return steps

    def _step(self) -> None:
        self._steps += 1
        homing = self.homing.active
        references, velocities = (self.homing.reference if homing
                                  else self._commands.at)(self.time)
        stalled = self._faults.stalled_axis
        for i, axis in enumerate(self._axes):
            if i == stalled:
                axis.stall()
            else:
                axis.step(references[i], velocities[i])
        if homing and self.homing.observe(self.position, self.time):
            self._commands.hold(self.homing.hold_position(self.position))
        self._record()

    def _record(self) -> None:
        offset = self.homing.offset
        reported = tuple(x + o for x, o in zip(self.position, offset))
        self._feedback.record(self.time, reported, self.velocity)

    # --------------------------------------------------------------- feedback
    def feedback(self) -> Optional[Feedback]:
        """The sample to publish now, or None when this one is dropped.

        Call after :meth:`advance`; each call is one message (the drop
        probability applies per call).
        """
        return self._feedback.sample(self.time)

    # ----------------------------------------------------------------- faults
    def set_faults(self, faults: Faults) -> None:
        """Replace the injected faults (effective from the current model time)."""
        self._feedback.set_faults(faults, self.time)
        self._faults = faults

    def clear_faults(self) -> None:
        """Clear every fault, the latched end-stop flags and counters, a failed homing."""
        self.set_faults(Faults())
        self.homing.reset()
        self._commands.clear_latches()
        for axis in self._axes:
            axis.clear_latches()

    # ----------------------------------------------------------------- status
    def status(self) -> Status:
        """Level, message and snake_case key/values for a DiagnosticStatus.

        ERROR while a fault is injected; WARN while the latest command was
        clamped, a joint is on an end stop, or the commands went stale;
        OK otherwise.  Keys: :class:`pkm_control.contract.DriveKey`.
        """
        names, commands, f = self.joint_names, self._commands, self._faults
        faults = f.active(names)
        command_state = self.command_state()
        reasons, level = [], StatusLevel.OK
        if faults:
            level = StatusLevel.ERROR
            reasons.append('fault injected: ' + ', '.join(faults))
        homing_level, homing_reason = self.homing.summary()
        if homing_reason:
            level = max(level, StatusLevel(homing_level))
            reasons.append(homing_reason)
        clamped = [n for n, c in zip(names, commands.clamped) if c]
        if clamped:
            level = max(level, StatusLevel.WARN)
            reasons.append('command beyond the end stops, clamped: ' + ', '.join(clamped))
        stops = [n for n, axis in zip(names, self._axes) if axis.at_end_stop]
        if stops:
            level = max(level, StatusLevel.WARN)
            reasons.append('at end stop: ' + ', '.join(stops))
        if command_state is DriveCommandState.STALE:
            level = max(level, StatusLevel.WARN)
            reasons.append(f'commands stale (none for > {self.config.command_timeout!r} s): '
                           'holding the last commanded position')
        elif command_state is DriveCommandState.NONE:
            reasons.append('no command received yet: holding the start position')
        message = '; '.join(reasons) if reasons else 'following commands'
        values = [
            (DriveKey.DRIVE_MODEL, self.config.model),
            (DriveKey.MODEL_TIME, self.time),
            (DriveKey.COMMAND_STATE, command_state),
            (DriveKey.COMMANDS_RECEIVED, commands.received),
            (DriveKey.COMMANDS_REJECTED, commands.rejected),
            (DriveKey.LAST_REJECTION, commands.last_rejection or 'none'),
            (DriveKey.ACTIVE_FAULTS, ','.join(faults) or 'none'),
            (DriveKey.FAULT_FROZEN_FEEDBACK, f.frozen_feedback),
            (DriveKey.FAULT_FEEDBACK_DROPPED, f.feedback_dropped),
            (DriveKey.FAULT_STALLED_JOINT, names[f.stalled_axis] if f.stalled_axis >= 0 else ''),
            (DriveKey.FAULT_FEEDBACK_DELAY, f.feedback_delay),
            (DriveKey.FAULT_DROP_FRACTION, f.drop_fraction),
            (DriveKey.SAMPLES_SENT, self._feedback.samples_sent),
            (DriveKey.SAMPLES_DROPPED, self._feedback.samples_dropped),
            (DriveKey.TIME_SKIPS, self._time_skips),
        ] + self.homing.status_values()
        error = self.following_error
        for i, (name, axis) in enumerate(zip(names, self._axes)):
            values += [(DriveKey.joint(template, name), value) for template, value in (
                (DriveKey.JOINT_POSITION, axis.position),
                (DriveKey.JOINT_VELOCITY, axis.velocity),
                (DriveKey.JOINT_COMMAND, commands.position[i]),
                (DriveKey.JOINT_FOLLOWING_ERROR, error[i]),
                (DriveKey.JOINT_COMMAND_CLAMPED, commands.clamped[i]),
                (DriveKey.JOINT_LIMIT_HITS, commands.limit_hits[i]),
                (DriveKey.JOINT_AT_END_STOP, axis.at_end_stop),
                (DriveKey.JOINT_END_STOP_HITS, axis.end_stop_hits),
                (DriveKey.JOINT_STALLED, i == f.stalled_axis),
                (DriveKey.JOINT_HOMED, self.homing.homed[i]),
            )]
        return Status(level, message, [(k, format_value(v)) for k, v in values])

    def status_signature(self) -> tuple:
        """The discrete part of the status.

        It changes exactly when the status should be published at once
        rather than at the next periodic tick.
        """
        return (self.command_state(), self._faults, tuple(self._commands.clamped),
                tuple(axis.at_end_stop for axis in self._axes),
                tuple(axis.end_stop_hits for axis in self._axes),
                self._commands.last_rejection_code, self.homing.state, self.homing.homed)
