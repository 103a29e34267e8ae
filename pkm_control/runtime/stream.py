"""The Ruckig command stream: one persistent Ruckig object, one update a cycle.

No ROS.  :class:`CommandStream` owns the Ruckig object, its input (the
current command state and the target) and output, and the stream's
:class:`Mode`: tracking a setpoint, braking to rest, or holding.

Streaming (no waypoints: the community Ruckig has none).  Each cycle the
target is the setpoint sampled ``lookahead`` ahead of the command's time,
position, velocity and the Hermite acceleration, and Ruckig is asked to
arrive there no earlier than ``lookahead`` from now (``minimum_duration``).
When the setpoint respects the limits Ruckig arrives on time, so the
command follows the setpoint without lag and without stopping at its
samples (error ~0.1 mm at lookahead 0.05 s, the plan between now and then
not being the setpoint's cubic).  A position-and-velocity target with zero
acceleration instead makes the time-optimal pursuit oscillate around the
setpoint by centimetres.  Target velocity and acceleration are trimmed into
the states Ruckig accepts (it raises on a target above the velocity limit,
or one from which the velocity limit is inevitably crossed).

When the setpoint outruns the limits, Ruckig's plan takes longer than
asked; aiming at the same lookahead then makes it plan run-ups and loops
towards an unreachable moving state (11 cm off on a circle 1.5 % over the
acceleration limit).  So the lookahead in use grows to the plan's duration
(an intercept, up to ``max_lookahead``) and relaxes back once the plans are
on time again (2-9 mm on the same circle).  The lag this causes is measured.

Normally one Ruckig update per control cycle (:meth:`CommandStream.step`);
a second one only when the first was discarded (a command state whose brake
would leave the joint range: brake instead) or raised (this build's time
synchronisation fails now and then near rest: retried once without it; a
second failure brakes, and a failing brake freezes the command).  Both are
faults, returned to the follower as an Outcome.
"""

from __future__ import annotations

import enum
import itertools
import math

from ruckig import InputParameter, OutputParameter, Result, Ruckig, RuckigError, Synchronization

from pkm_control.outcome import Outcome
from pkm_control.runtime.brake import BrakeCheck, plan_brake, plan_hold
from pkm_control.runtime.codes import FollowerCode

__all__ = ['Mode', 'CommandStream', 'reachable_target', 'TARGET_MARGIN', 'LOOKAHEAD_RELAX']

# Ruckig's targets are kept this fraction inside the velocity and
# acceleration limits: a target exactly on the limit makes this build's
# step 1/2 fail numerically.
TARGET_MARGIN = 1e-3
# Time constant (s) with which an enlarged lookahead returns to its setting.
LOOKAHEAD_RELAX = 0.1


class Mode(enum.Enum):
    """What the command stream is doing (internal; the follower's state is the public one)."""

    NONE = 'none'    # no command yet: the axes have not been seen
    TRACK = 'track'  # following a setpoint (position interface, time-synchronised)
    BRAKE = 'brake'  # time-optimal brake to rest, per slider (velocity interface)
    HOLD = 'hold'    # at rest, holding the commanded position


class CommandStream:
    """The command state, advanced one control cycle per :meth:`update`.

    :param config: The :class:`~pkm_control.runtime.config.FollowerConfig`
        (control period, limits, lookahead).
    """

    def __init__(self, config):
        self._dt = config.control_period
        self._otg = Ruckig(2, self._dt)
        self._inp = InputParameter(2)
        self._out = OutputParameter(2)
        self._brake_check = BrakeCheck()
        self.mode = Mode.NONE
        self.lookahead = config.lookahead  # in use (s), adapted
        self._aim = 0.0                    # setpoint time aimed at (s)
        self.ruckig_errors = 0
        self.ruckig_recoveries = 0
        self.last_ruckig_error = ''
        self.apply_limits(config.limits)

    # ----------------------------------------------------------- state
    def apply_limits(self, limits) -> None:
        """Plan with these :class:`~pkm_control.runtime.config.JointLimits` from now on."""
        inp = self._inp
        inp.max_velocity = list(limits.max_velocity)
        inp.max_acceleration = list(limits.max_acceleration)
        inp.max_jerk = list(limits.max_jerk)
        self._brake_check.apply_limits(limits)

    @property
    def position(self):
        """The current command's positions (m per slider)."""
        return self._inp.current_position

    @property
    def velocity(self):
        """The current command's velocities (m/s per slider)."""
        return self._inp.current_velocity

    def state(self):
        """The current command: (positions (m), velocities (m/s), accelerations (m/s^2))."""
        inp = self._inp
        return (tuple(inp.current_position), tuple(inp.current_velocity),
                tuple(inp.current_acceleration))

    def next_state(self):
        """The state the last update produced (not yet committed)."""
        out = self._out
        return out.new_position, out.new_velocity, out.new_acceleration

    def seed(self, positions, velocities, limits) -> None:
        """Start from a measured state (m, m/s; velocity clipped to the limit); brake if moving."""
        inp = self._inp
        inp.current_position = list(positions)
        inp.current_velocity = [max(-v_max, min(v_max, v))
                                for v, v_max in zip(velocities, limits.max_velocity)]
        inp.current_acceleration = [0.0, 0.0]
        if any(inp.current_velocity):
            self.enter_brake()
        else:
            self.enter_hold()

    def check_brake(self, config, position, velocity, acceleration,
                    what: str = 'the next command'):
        """OK if the brake from this state stops inside the joint range (see BrakeCheck)."""
        return self._brake_check.check(self._otg, config, position, velocity, acceleration,
                                       what)

    # ----------------------------------------------------------- modes
    def start_tracking(self, lookahead: float) -> None:
        """Follow a (new) setpoint from the current state."""
        self.lookahead = lookahead
        self.mode = Mode.TRACK

    def enter_brake(self) -> None:
        """Brake to rest from the current state."""
        plan_brake(self._inp)
        self.mode = Mode.BRAKE

    def enter_hold(self) -> None:
        """Hold where the command is, or brake first if it is still moving."""
        if plan_hold(self._inp):
            self.mode = Mode.HOLD
        else:
            self.enter_brake()

    def freeze(self) -> None:
        """Stop the command where it is, velocity and acceleration zeroed.

        The last resort when even the brake fails: the only step that may
        break the limits.
        """
        inp = self._inp
        inp.current_velocity = [0.0, 0.0]
        inp.current_acceleration = [0.0, 0.0]
        self.enter_hold()

    # ----------------------------------------------------------- cycles
    def step(self, setpoint, t: float, config):
        """One cycle's update from the state at time ``t`` (s), made safe.

        :param setpoint: The setpoint tracked (used in Mode.TRACK only).
        :param config: The :class:`~pkm_control.runtime.config.FollowerConfig`.
        :return: (result, fault): the Ruckig Result, or None if no update
            could be made (the command is then frozen where it is); and None,
            or the fault (JOINT_RANGE, RUCKIG_ERROR) after which the stream
            brakes.
        """
        try:
            if self.mode is not Mode.TRACK:
                return self.update(), None
            result = self.track(setpoint, t, config)
            verdict = self.check_brake(config, *self.next_state())
            if verdict.ok:
                return result, None
            # Discard this cycle's state: brake from the previous one, whose
            # brake was checked a cycle ago.
            self.enter_brake()
            return self.update(), verdict
        except (RuckigError, ValueError) as error:
            self.ruckig_errors += 1
            reason = ' '.join(str(error).split())[:300]
            if self.mode is not Mode.BRAKE:
                if self.mode is Mode.TRACK:
                    self.enter_brake()
                try:
                    return self.update(), Outcome(FollowerCode.RUCKIG_ERROR, reason)
                except (RuckigError, ValueError) as second:
                    reason = f'{reason}; brake failed: {" ".join(str(second).split())[:200]}'
            # The brake starts from the last good state, so it should not
            # fail; if it does, stop the command where it is.
            self.freeze()
            return None, Outcome(FollowerCode.RUCKIG_ERROR, f'{reason}; command frozen')

    def commit(self) -> None:
        """Make the last update's new state the current command."""
        self._out.pass_to_input(self._inp)

    def update(self):
        """One Ruckig update towards the current target.

        :return: Result.Working or Result.Finished.
        :raises RuckigError: on any other result, or a non-finite new state.
        """
        result = self._otg.update(self._inp, self._out)
        if result not in (Result.Working, Result.Finished):
            raise RuckigError(f'Ruckig update returned {result!r}')
        out = self._out
        # This build now and then returns Working with a NaN state (seen
        # after a late tick's catch-up); passed on, it would poison the next
        # input.  Treated as an error, it gets the same second try.
        if not all(math.isfinite(x) for x in itertools.chain(
                out.new_position, out.new_velocity, out.new_acceleration)):
            inp = self._inp
            raise RuckigError(
                f'Ruckig update returned a non-finite state from position '
                f'{list(inp.current_position)}, velocity {list(inp.current_velocity)}, '
                f'acceleration {list(inp.current_acceleration)} to target position '
                f'{list(inp.target_position)}, velocity {list(inp.target_velocity)}, '
                f'acceleration {list(inp.target_acceleration)}')
        return result

    def track(self, setpoint, t: float, config):
        """One tracking update from the state at time ``t`` (s) towards ``setpoint``.

        A failure is retried once without time synchronisation (the
        per-slider time-optimal plan, step 1 only); the second failure raises.
        """
        self._set_tracking_target(setpoint, t, config.limits)
        try:
            result = self.update()
            self._adapt_lookahead(setpoint, config)
        except (RuckigError, ValueError) as error:
            self.ruckig_recoveries += 1
            self.last_ruckig_error = ' '.join(str(error).split())[:600]
            inp = self._inp
            inp.synchronization = Synchronization.No
            inp.minimum_duration = None
            result = self.update()
            inp.synchronization = Synchronization.Time
        return result

    def _set_tracking_target(self, setpoint, t: float, limits) -> None:
        """Target for the plan that starts from the current state, at time ``t``."""
        lookahead = self.lookahead
        elapsed = t - setpoint.start_time
        # Aim at the setpoint lookahead ahead, and arrive no earlier than its
        # time; near the end, at the last knot exactly at the end.
        aim = min(max(elapsed + lookahead, 0.0), setpoint.duration)
        self._aim = aim
        position, velocity, acceleration = setpoint.sample(aim)
        target_velocity, target_acceleration = [], []
        for j in range(2):
            v, a = reachable_target(velocity[j], acceleration[j], limits.max_velocity[j],
                                    limits.max_acceleration[j], limits.max_jerk[j])
            target_velocity.append(v)
            target_acceleration.append(a)
        inp = self._inp
        inp.target_position = list(position)
        inp.target_velocity = target_velocity
        inp.target_acceleration = target_acceleration
        remaining = aim - elapsed
        # At least one cycle while the target moves: a finished trajectory
        # with a moving target would be extrapolated past the limits.
        if aim >= setpoint.duration:
            inp.minimum_duration = max(remaining, 0.0)
        else:
            inp.minimum_duration = max(remaining, self._dt)

    def _adapt_lookahead(self, setpoint, config) -> None:
        """Aim further ahead while the setpoint cannot be reached in time.

        A plan that takes longer than asked means the setpoint outruns the
        limits here; aiming at where it will be when the command can get
        there (an intercept, up to max_lookahead) keeps Ruckig from the
        run-ups and loops it plans towards an unreachable moving state.  The
        lookahead relaxes back with a LOOKAHEAD_RELAX time constant.
        """
        duration = self._out.trajectory.duration
        requested = self._inp.minimum_duration or 0.0
        ending = self._aim >= setpoint.duration
        if not ending and duration > requested * 1.02 + self._dt:
            self.lookahead = min(config.max_lookahead, max(self.lookahead, duration))
        else:
            relaxed = self.lookahead * (1.0 - self._dt / LOOKAHEAD_RELAX)
            self.lookahead = max(config.lookahead, relaxed)


def reachable_target(velocity, acceleration, max_velocity, max_acceleration, max_jerk):
    """Trim a target (v, a) into the set Ruckig accepts, a margin inside the limits.

    Ruckig refuses |v| > v_max and a target from which the velocity limit is
    inevitably crossed before or after it: |v| + a^2 / (2 j) > v_max.
    """
    v_max = max_velocity * (1.0 - TARGET_MARGIN)
    v = max(-v_max, min(v_max, velocity))
    a_max = min(max_acceleration * (1.0 - TARGET_MARGIN),
                math.sqrt(max(2.0 * max_jerk * (v_max - abs(v)), 0.0)))
    a = max(-a_max, min(a_max, acceleration))
    return v, a
