"""Drive-side homing of the simulated joints: the reference, searched and set (no ROS).

As a CiA 402 servo drive homes in its own homing mode: until referenced,
the reported position is the true one plus an unknown offset
(``unreferenced_offset``), so direct kinematics of it means nothing.
:meth:`Homing.start` plans, per slider, a jerk-limited search (Ruckig,
velocity interface, ``homing_velocity``, ``homing_acceleration``,
``homing_jerk``) toward the home switch at ``home_switch_position`` near
the start of the stroke (rho = 0).  The switch is active at and below its
position: a slider starting on it moves off it (upward) first.  When the
TRUE position crosses the switch edge, the drive captures the encoder at
the edge (a touch-probe latch), so the reference is set exactly there: the
offset becomes 0 and the reported position is the true one, quantised to
``encoder_resolution``.  The slider then moves jerk-limited (Ruckig,
position interface, from its state at the latch) to ``home_position`` and
holds: HOMED once it has settled within HOME_WINDOW.  While homing, joint
commands are ignored (counted).  A homing that cannot finish
(``homing_timeout``, no switch before the end of the stroke, e.g. a stalled
slider; a Ruckig error) ends in FAULT with a reason; :meth:`Homing.reset`
makes it UNREFERENCED again.

Homing homes every joint at once.  The Z slide (third joint, if there is
one) searches its own switch at ``z_home_switch_position``, active from it
to the nearer end of z_range (at and above it near z_max: a Z slide
homes away from the workpiece), the same way.

Positions here are true joint positions (m, joint coordinates); times are
the model time (s).
"""

from __future__ import annotations

from typing import List, Mapping, Optional, Sequence, Tuple

from ruckig import ControlInterface, InputParameter, Result, Ruckig, Trajectory

from pkm_control.contract import DriveHomingState, DriveKey
from pkm_control.outcome import OK, Outcome
from pkm_control.runtime.drives.codes import DriveCode
from pkm_control.runtime.drives.config import END_STOP_TOLERANCE, HomingConfig

__all__ = ['AxisHoming', 'Homing', 'not_homed_reason']

State = DriveHomingState
# Homing ends once each slider has settled this close to home_position (m,
# true position), so that a controller taking over from the measured
# position holds home_position within the encoder resolution.
HOME_WINDOW = 1.0e-7
# Homing starts only with the sliders slower than this (m/s): at rest.
AT_REST_VELOCITY = 1.0e-4


class AxisHoming:
    """One joint's homing profile: the search to the switch edge, then the move home.

    :param config: The homing configuration.
    :param axis: Which joint (0, 1 the sliders, 2 the Z slide): picks its
        switch and its home position.
    :param position: True position (m) when homing starts, at rest.
    :param time: Model time (s) homing starts.
    :raises ValueError: when Ruckig cannot plan (reported as a homing fault).
    """

    def __init__(self, config: HomingConfig, axis: int, position: float, time: float):
        self._config = config
        self._home = config.home_position[axis]
        self._switch, self._side = config.switch(axis)
        # The switch is active from its edge towards its end of the stroke
        # (side): from on it, search away from that end, else towards it.
        self.direction = -self._side if self._on(position) else self._side
        self.latched = False
        self._plan(time, (position, 0.0, 0.0), ControlInterface.Velocity)

    def _plan(self, time: float, state, interface) -> None:
        config = self._config
        inp = InputParameter(1)
        inp.control_interface = interface
        inp.current_position, inp.current_velocity, inp.current_acceleration = (
            [value] for value in state)
        inp.target_position, inp.target_acceleration = [self._home], [0.0]
        # The search runs at the homing velocity: keep the limit a hair above
        # it (a target exactly on the limit can fail numerically).
        search = interface is ControlInterface.Velocity
        inp.target_velocity = [self.direction * config.homing_velocity if search else 0.0]
        inp.max_velocity = [config.homing_velocity * (1.001 if search else 1.0)]
        inp.max_acceleration = [config.homing_acceleration]
        inp.max_jerk = [config.homing_jerk]
        trajectory = Trajectory(1)
        result = Ruckig(1).calculate(inp, trajectory)
        if result not in (Result.Working, Result.Finished):
            raise ValueError(f'Ruckig could not plan the homing move: {result}')
        self._trajectory, self._start = trajectory, time

    def state(self, time: float) -> Tuple[float, float, float]:
        """The reference (m, m/s, m/s^2) at model time ``time`` (s).

        After the search's ramp the velocity stays the search velocity
        (Ruckig extrapolates a finished velocity-interface profile).
        """
        t = max(time - self._start, 0.0)
        if self.latched:
            t = min(t, self._trajectory.duration)
        position, velocity, acceleration = self._trajectory.at_time(t)
        return position[0], velocity[0], acceleration[0]

    def finished(self, time: float) -> bool:
        """True once the slider is latched and its move to home_position has ended."""
        return self.latched and time - self._start >= self._trajectory.duration

    def _on(self, position: float) -> bool:
        """True if the switch is active at the true ``position`` (m): at or beyond its edge."""
        return position <= self._switch if self._side < 0.0 else position >= self._switch

    def observe(self, position: float, time: float) -> bool:
        """Look at the true position (m) after a step; True when the switch edge trips now."""
        if self.latched:
            return False
        on = self._on(position)
        crossed = on if self.direction == self._side else not on
        if crossed:
            self._plan(time, self.state(time), ControlInterface.Position)
            self.latched = True
        return crossed


class Homing:
    """The reference of every joint: unreferenced, homing, homed or fault (see module doc).

    :param config: The homing configuration (its home_position has one entry per joint).
    :param joint_names: The joint names, for the reasons.
    """

    def __init__(self, config: HomingConfig, joint_names: Sequence[str] = ('rho1', 'rho2')):
        self.config = config
        self.joint_names = tuple(joint_names)
        homed = config.start_homed
        self.state = State.HOMED if homed else State.UNREFERENCED
        self.offset = ([0.0] * config.joint_count if homed
                       else list(config.unreferenced_offset))  # m, per joint
        self.reason = ''          # why the last homing failed
        self.commands_ignored = 0
        self._axes: Optional[List[AxisHoming]] = None
        self._started = 0.0

    @property
    def active(self) -> bool:
        """True while homing: the homing profile, not the commands, is the reference."""
        return self.state is State.HOMING

    @property
    def homed(self) -> Tuple[bool, ...]:
        """Per joint: its reference is set (reported position = true position)."""
        return tuple(offset == 0.0 for offset in self.offset)

    def start(self, positions: Sequence[float], time: float,
              velocities: Sequence[float] = ()) -> Outcome:
        """Start homing from true positions (m) at model time ``time`` (s).

        :param velocities: True velocities (m/s): homing starts at rest only.
        :return: OK, or HOMING (already homing, or the sliders move) /
            HOMING_FAILED (a failed homing not reset) with the reason; a
            refusal changes nothing.
        """
        if self.state is State.HOMING:
            return Outcome(DriveCode.HOMING, 'already homing')
        if self.state is State.FAULT:
            return Outcome(DriveCode.HOMING_FAILED, f'the last homing failed ({self.reason}); '
                                                    f'call ~/reset_faults first')
        if any(abs(v) > AT_REST_VELOCITY for v in velocities):
            return Outcome(DriveCode.HOMING, f'the joints move ({list(velocities)!r} m/s): '
                                             f'home them at rest')
        try:
            self._axes = [AxisHoming(self.config, axis, position, time)
                          for axis, position in enumerate(positions)]
        except ValueError as error:
            self._fail(str(error))
            return Outcome(DriveCode.HOMING_FAILED, self.reason)
        self._started = time
        self.state = State.HOMING
        return OK

    def reset(self) -> None:
        """Leave a failed homing: unreferenced again (the reference is unknown)."""
        if self.state is State.FAULT:
            self.state, self.reason = State.UNREFERENCED, ''

    def hold_position(self, positions: Sequence[float]) -> Sequence[float]:
        """Where the drives hold once homing ended: home_position, or (failed) ``positions``."""
        return self.config.home_position if self.state is State.HOMED else positions

    def take_command(self) -> Outcome:
        """A joint command arrived: OK to apply, HOMING (ignored, counted) while homing."""
        if not self.active:
            return OK
        self.commands_ignored += 1
        return Outcome(DriveCode.HOMING, 'joint command ignored while the drives home')

    def reference(self, time: float) -> Tuple[tuple, tuple]:
        """The homing reference at model time ``time``: (positions (m), velocities (m/s)).

        Per joint, kept inside its stroke (velocity 0 where it is clamped).
        """
        positions, velocities = [], []
        for axis, (low, high) in zip(self._axes, self.config.bounds):
            r, v, _ = axis.state(time)
            if not low <= r <= high:
                r, v = min(max(r, low), high), 0.0
            positions.append(r)
            velocities.append(v)
        return tuple(positions), tuple(velocities)

    def observe(self, positions: Sequence[float], time: float) -> bool:
        """After a homing step: latch, finish, or fail; True when homing has just ended."""
        for i, (axis, position, (low, high)) in enumerate(zip(self._axes, positions,
                                                              self.config.bounds)):
            if axis.observe(position, time):
                self.offset[i] = 0.0  # the encoder captured at the switch edge
            reference = axis.state(time)[0]
            if not axis.latched and not (low + END_STOP_TOLERANCE < reference
                                         < high - END_STOP_TOLERANCE):
                self._fail(f'{self.joint_names[i]} found no home switch before the end '
                           f'of the stroke (stalled? true position {position:.6f} m)')
                return True
        if all(axis.finished(time) and abs(position - home) <= HOME_WINDOW for axis, position, home
               in zip(self._axes, positions, self.config.home_position)):
            self.state, self._axes = State.HOMED, None
            return True
        if time - self._started > self.config.homing_timeout:
            waiting = [name for name, axis in zip(self.joint_names, self._axes)
                       if not axis.finished(time)]
            self._fail(f'not finished within homing_timeout {self.config.homing_timeout!r} s: '
                       f'{", ".join(waiting)}')
            return True
        return False

    def _fail(self, reason: str) -> None:
        self.state, self.reason, self._axes = State.FAULT, reason, None

    def summary(self) -> Tuple[int, str]:
        """(level, reason) for the status message: 1 WARN, 2 ERROR; '' when homed."""
        if self.state is State.UNREFERENCED:
            return 1, 'not referenced (positions offset): call ~/home'
        if self.state is State.HOMING:
            return 1, 'homing: joint commands ignored'
        if self.state is State.FAULT:
            return 2, f'homing failed: {self.reason}'
        return 0, ''

    def status_values(self) -> list:
        """(key, value) pairs of ``sim_axes_status`` for the reference."""
        return [(DriveKey.HOMING_STATE, self.state),
                (DriveKey.HOMING_FAULT, self.reason or 'none'),
                (DriveKey.COMMANDS_IGNORED, self.commands_ignored)]


def not_homed_reason(values: Mapping[str, str], joint_names: Sequence[str]) -> Optional[str]:
    """What a reader of ``sim_axes_status`` concludes about the reference.

    :param values: The status's key -> value strings.
    :param joint_names: The sliders that must be homed.
    :return: None when the status says nothing about homing (drives without
        it: no gate), '' when every joint is homed, else the reason, e.g.
        'joints rho1, rho2 are not homed (sim_axes_status homing_state
        unreferenced)'.
    """
    state = values.get(DriveKey.HOMING_STATE)
    if state is None:
        return None
    waiting = [name for name in joint_names
               if values.get(DriveKey.joint(DriveKey.JOINT_HOMED, name)) != 'true']
    if not waiting and state == State.HOMED:
        return ''
    if not waiting:  # homing again, or failed, after the reference was set
        waiting = list(joint_names)
    noun = 'joint' if len(waiting) == 1 else 'joints'
    verb = 'is' if len(waiting) == 1 else 'are'
    return (f'{noun} {", ".join(waiting)} {verb} not homed (sim_axes_status homing_state '
            f'{state})')
