"""The Ruckig command stream: one persistent Ruckig object, one update a cycle.

No ROS.  :class:`CommandStream` owns the Ruckig object, its input (the
current command state and the target) and output, and the stream's
:class:`Mode`: joining a setpoint, playing it, braking to rest, or holding.

Playback (Mode.PLAY).  The command of each cycle IS the setpoint sampled
at that cycle's setpoint time (the follower passes it in: position,
velocity, acceleration).  Ruckig stays in the loop as the limit check:
from the previous command, the target is the new one (the reference one
control period ahead) with ``minimum_duration`` one period, and limits
LIMIT_ALLOWANCE above the joint limits.  A reference that respects those
limits is reached in exactly one period (measured: ~1e-10 m from the
reference); the stream of references is then a chain of jerk-limited
pieces, so its divided differences stay within the limits too.  A plan
longer than the period, a state more than CHECK_TOLERANCE off, or a target
Ruckig refuses, means the setpoint asks for more than the limits: a
BEYOND_LIMITS fault (braked), never a chase.

Joining (Mode.JOIN).  When a setpoint does not start at the command state
(the first motion from the measured state, a replacement while moving),
Ruckig's own time-synchronised plan reaches the setpoint's start state
exactly; its duration is the time-optimal one rounded up to whole control
periods (``minimum_duration``), so that the join ends exactly on a cycle,
where playback takes over.  The plan is made once and sampled each cycle.

Normally one Ruckig update per control cycle (:meth:`CommandStream.step`);
a second one only when the first was discarded (a command state whose brake
would leave the joint range: brake instead) or raised (this build's time
synchronisation fails now and then near rest: retried once without it; a
second failure brakes, and a failing brake freezes the command), or when
the limit check's time-synchronised plan came out longer than the period
(asked again per joint, see :meth:`CommandStream._check`).  Faults are
returned to the follower as an Outcome.
"""

from __future__ import annotations

import enum
import itertools
import math

from ruckig import (ControlInterface, InputParameter, OutputParameter, Result, Ruckig,
                    RuckigError, Synchronization, Trajectory)

from pkm_control.outcome import Outcome
from pkm_control.runtime.brake import BrakeCheck, plan_brake, plan_hold
from pkm_control.runtime.codes import FollowerCode
from pkm_control.runtime.feed import LIMIT_ALLOWANCE

__all__ = ['Mode', 'CommandStream', 'join_limits', 'quintic_step_within', 'rest_step_within',
           'reachable_target', 'TARGET_MARGIN',
           'CHECK_TOLERANCE']

# Ruckig's targets are kept this fraction inside the velocity and
# acceleration limits: a target exactly on the limit makes this build's
# step 1/2 fail numerically.
TARGET_MARGIN = 1e-3
# Largest |Ruckig's state after one period - the reference| (m, and m/s,
# m/s^2 scaled by the period) the limit check accepts: feasible references
# are reproduced to ~1e-10 m, 3.5 % too much jerk is ~3e-8 m off.
CHECK_TOLERANCE = 1e-8
# A check plan longer than the period by this fraction is beyond the limits
# (unless the quintic bound or each joint alone says otherwise).  Within it,
# Ruckig's state one period on must still land on the reference: its
# numerics now and then give a plan a hair long for a step that uses a limit
# (seen: 2.000003 ms for 2 ms mid-motion, the biglide2 demo's feed limited by
# a slider's jerk, with 1e-6 here: BEYOND_LIMITS).  Made in one period, a
# step of a plan 1e-4 longer needs ~3e-4 more jerk (time scaling by 1 + e
# scales jerk by (1 + e)^3): noise next to LIMIT_ALLOWANCE.
CHECK_DURATION_SLACK = 1e-4
# The join's limits are raised by this fraction above what its target uses,
# so that a target at a limit is a hair inside (see reachable_target).
JOIN_HEADROOM = 1e-9
# A join plan this much (s) longer than its whole periods counts as them.
JOIN_DURATION_TOLERANCE = 1e-9
# Attempts at a join duration of whole control periods.
JOIN_ROUNDING_TRIES = 8


class Mode(enum.Enum):
    """What the command stream is doing (internal; the follower's state is the public one)."""

    NONE = 'none'    # no command yet: the axes have not been seen
    JOIN = 'join'    # Ruckig's plan to a setpoint's start state (time-synchronised)
    PLAY = 'play'    # the setpoint itself, checked by Ruckig each cycle
    BRAKE = 'brake'  # time-optimal brake to rest, per slider (velocity interface)
    HOLD = 'hold'    # at rest, holding the commanded position


class CommandStream:
    """The command state, advanced one control cycle per :meth:`step`.

    :param config: The :class:`~pkm_control.runtime.config.FollowerConfig`
        (control period, limits).
    """

    def __init__(self, config):
        self._dt = config.control_period
        # One Ruckig of n DOF: the sliders and the Z slide are planned and
        # synchronised together, as the tool point needs them.
        self._joints = joints = config.joint_count
        self._otg = Ruckig(joints, self._dt)
        self._inp = InputParameter(joints)
        self._out = OutputParameter(joints)
        self._brake_check = BrakeCheck(joints)
        self.mode = Mode.NONE
        self._join = None          # the join's plan (a Ruckig Trajectory)
        self._join_periods = 0     # its duration in control periods
        self._join_left = 0        # control periods the join has left
        self._join_state = None    # the JOIN cycle's sample of the plan
        self._reference = None     # the PLAY cycle's reference state
        self.ruckig_errors = 0
        self.ruckig_recoveries = 0
        self.last_ruckig_error = ''
        self.apply_limits(config.limits)

    # ----------------------------------------------------------- state
    def apply_limits(self, limits) -> None:
        """Plan with these :class:`~pkm_control.runtime.config.JointLimits` from now on."""
        grace = 1.0 + LIMIT_ALLOWANCE
        self._limits = (list(limits.max_velocity), list(limits.max_acceleration),
                        list(limits.max_jerk))
        self._check_limits = tuple([x * grace for x in row] for row in self._limits)
        self._use_limits(self._check_limits if self.mode is Mode.PLAY else self._limits)
        self._brake_check.apply_limits(limits)

    def _use_limits(self, limits) -> None:
        inp = self._inp
        inp.max_velocity, inp.max_acceleration, inp.max_jerk = limits

    @property
    def position(self):
        """The current command's positions (m per joint)."""
        return self._inp.current_position

    @property
    def velocity(self):
        """The current command's velocities (m/s per joint)."""
        return self._inp.current_velocity

    def state(self):
        """The current command: (positions (m), velocities (m/s), accelerations (m/s^2))."""
        inp = self._inp
        return (tuple(inp.current_position), tuple(inp.current_velocity),
                tuple(inp.current_acceleration))

    def next_state(self):
        """The state the last update produced (not yet committed)."""
        if self.mode is Mode.PLAY:
            return self._reference
        if self.mode is Mode.JOIN:
            return self._join_state
        out = self._out
        return out.new_position, out.new_velocity, out.new_acceleration

    def seed(self, positions, velocities, limits, accelerations=None) -> None:
        """Start from a measured state (m, m/s; velocity clipped to the limit); brake if moving.

        :param accelerations: The state's accelerations (m/s^2); None: 0, as
            measured feedback has none.  Given, the command starts mid-motion
            (a simulation or a test joining a setpoint at a path time).
        """
        inp = self._inp
        inp.current_position = list(positions)
        inp.current_velocity = [max(-v_max, min(v_max, v))
                                for v, v_max in zip(velocities, limits.max_velocity)]
        inp.current_acceleration = ([0.0] * self._joints if accelerations is None
                                    else [float(a) for a in accelerations])
        if any(inp.current_velocity):
            self.enter_brake()
        else:
            self.enter_hold()

    def check_brake(self, config, position, velocity, acceleration,
                    what: str = 'the next command'):
        """OK if the brake from this state stops inside the joint range (see BrakeCheck)."""
        return self._brake_check.check(self._otg, config, position, velocity, acceleration,
                                       what)

    def brake_reach(self):
        """Per joint, how far (m) the joint-space brake from the current command moves."""
        return self._brake_check.reach(self._otg, *self.state())

    def at(self, state, tolerance: float = 1e-9) -> bool:
        """True if the command is ``state`` (p, v, a) within ``tolerance`` (m; v, a by period)."""
        dt = self._dt
        inp = self._inp
        for now, want, scale in ((inp.current_position, state[0], 1.0),
                                 (inp.current_velocity, state[1], dt),
                                 (inp.current_acceleration, state[2], dt * dt)):
            if any(abs(x - y) * scale > tolerance for x, y in zip(now, want)):
                return False
        return True

    # ----------------------------------------------------------- modes
    def start_join(self, target, limits) -> None:
        """Join the state ``target`` (p, v, a) with Ruckig's plan, ending on a whole cycle.

        The plan is computed once, its duration a whole number of periods,
        and sampled each cycle (:meth:`_join_update`): re-planning every
        cycle with the remaining time as ``minimum_duration`` now and then
        jumps to a far longer profile (measured: 1.05 s instead of 0.088 s),
        and the join then missed its target.  The target is the setpoint's
        own start state, exactly: the join's limits are raised to what that
        state uses (a setpoint may use LIMIT_ALLOWANCE more), then by
        JOIN_HEADROOM, so that Ruckig does not fail on a target at a limit.

        :raises RuckigError: if Ruckig cannot plan it.
        """
        inp = self._inp
        velocity, acceleration, jerk = join_limits(target, limits)
        inp.max_velocity, inp.max_acceleration, inp.max_jerk = velocity, acceleration, jerk
        inp.control_interface = ControlInterface.Position
        inp.synchronization = Synchronization.Time
        inp.minimum_duration = None
        inp.target_position = list(target[0])
        inp.target_velocity = list(target[1])
        inp.target_acceleration = list(target[2])
        trajectory = Trajectory(self._joints)
        self._join_calculate(trajectory)
        periods = max(1, math.ceil(trajectory.duration / self._dt - 1e-9))
        # A duration stretched to whole periods may fall in a blocked
        # interval; Ruckig then returns a longer one: round that up again.
        for _ in range(JOIN_ROUNDING_TRIES):
            inp.minimum_duration = periods * self._dt
            self._join_calculate(trajectory)
            if trajectory.duration <= periods * self._dt + JOIN_DURATION_TOLERANCE:
                break
            periods = max(periods + 1, math.ceil(trajectory.duration / self._dt - 1e-9))
        else:
            raise RuckigError(f'no join duration of whole periods: Ruckig plans '
                              f'{trajectory.duration:.6g} s for {periods * self._dt:.6g} s')
        inp.minimum_duration = None
        self._join = trajectory
        self._join_periods = periods
        self._join_left = periods
        self.mode = Mode.JOIN

    def _join_calculate(self, trajectory) -> None:
        """Ruckig's plan into ``trajectory``; a failure retried without synchronisation."""
        inp = self._inp
        try:
            result = self._otg.calculate(inp, trajectory)
        except (RuckigError, ValueError):
            inp.synchronization = Synchronization.No
            result = self._otg.calculate(inp, trajectory)
        if result not in (Result.Working, Result.Finished):
            raise RuckigError(f'Ruckig could not plan the join: {result!r}')

    def start_playing(self) -> None:
        """Play references from now on (:meth:`step` with one each cycle)."""
        inp = self._inp
        self._use_limits(self._check_limits)
        inp.control_interface = ControlInterface.Position
        inp.synchronization = Synchronization.Time
        self.mode = Mode.PLAY

    def enter_brake(self) -> None:
        """Brake to rest from the current state."""
        self._use_limits(self._limits)
        plan_brake(self._inp)
        self.mode = Mode.BRAKE

    def enter_hold(self) -> None:
        """Hold where the command is, or brake first if it is still moving."""
        self._use_limits(self._limits)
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
        inp.current_velocity = [0.0] * self._joints
        inp.current_acceleration = [0.0] * self._joints
        self.enter_hold()

    # ----------------------------------------------------------- cycles
    def step(self, reference, config):
        """One cycle's update, made safe.

        :param reference: In Mode.PLAY, the setpoint's state (p, v, a) for
            this cycle; ignored otherwise.
        :param config: The :class:`~pkm_control.runtime.config.FollowerConfig`.
        :return: (result, fault): the Ruckig Result, or None if no update
            could be made (the command is then frozen where it is); and None,
            or the fault (JOINT_RANGE, BEYOND_LIMITS, RUCKIG_ERROR) after
            which the stream brakes.
        """
        try:
            if self.mode is Mode.PLAY:
                fault = self._check(reference, config)
                if fault is not None:
                    self.enter_brake()
                    return self.update(), fault
                result = Result.Finished
            elif self.mode is Mode.JOIN:
                result = self._join_update()
            else:
                return self.update(), None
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
        if self.mode in (Mode.PLAY, Mode.JOIN):
            inp = self._inp
            p, v, a = self._reference if self.mode is Mode.PLAY else self._join_state
            inp.current_position, inp.current_velocity, inp.current_acceleration = \
                list(p), list(v), list(a)
        else:
            self._out.pass_to_input(self._inp)

    def joined(self) -> bool:
        """True once the join's last cycle has been committed (the command is its target)."""
        return self.mode is Mode.JOIN and self._join_left <= 0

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

    def _join_update(self):
        """The join's plan sampled one period on; the last sample is its target."""
        self._join_left -= 1
        if self._join_left <= 0:
            inp = self._inp
            state = (list(inp.target_position), list(inp.target_velocity),
                     list(inp.target_acceleration))
            result = Result.Finished
        else:
            elapsed = (self._join_periods - self._join_left) * self._dt
            state = tuple(list(x) for x in self._join.at_time(elapsed)[:3])
            result = Result.Working
        if not all(math.isfinite(x) for x in itertools.chain(*state)):
            raise RuckigError(f'the join\'s plan has a non-finite state {state}')
        self._join_state = state
        return result

    def _retried_update(self):
        """An update; a failure is retried once without time synchronisation."""
        try:
            return self.update()
        except (RuckigError, ValueError) as error:
            self.ruckig_recoveries += 1
            self.last_ruckig_error = ' '.join(str(error).split())[:600]
            inp = self._inp
            inp.synchronization = Synchronization.No
            try:
                return self.update()
            finally:
                inp.synchronization = Synchronization.Time

    def _check(self, reference, config):
        """None if Ruckig reaches ``reference`` from the command in one period, else why."""
        self._reference = reference
        inp = self._inp
        inp.target_position = list(reference[0])
        inp.target_velocity = list(reference[1])
        inp.target_acceleration = list(reference[2])
        inp.minimum_duration = self._dt
        dt = self._dt
        if rest_step_within(self.state(), reference, dt, self._check_limits):
            # A step onto a knot at rest (the playback paused there: a late
            # window, a hold) from late in the approach: Ruckig, asked for
            # exactly one period, now and then plans it longer.
            return None
        # A Ruckig error (failing again without synchronisation) is not a
        # verdict on the setpoint: it propagates to step() as RUCKIG_ERROR.
        self._retried_update()
        out = self._out
        if out.trajectory.duration > dt * (1.0 + CHECK_DURATION_SLACK):
            # This build finds no one-period profile for some feasible tiny
            # steps (measured: from rest to a setpoint 0.32 ms into its jerk
            # ramp, 1e-11 m and 1e-7 m/s away, it plans 2.38 ms; the last
            # cycle of a motion, 59 us of path time from its end at rest,
            # 2.57 ms): both faulted BEYOND_LIMITS.  The step is feasible if
            # the quintic joining the two states in one period keeps the
            # limits (a sufficient condition, bounded from its coefficients),
            # or if each joint on its own reaches it in one period (the
            # limits are per joint): asked in that order.
            duration = out.trajectory.duration
            if quintic_step_within(self.state(), reference, dt, self._check_limits):
                return None
            inp.synchronization = Synchronization.No
            try:
                self._retried_update()
            finally:
                inp.synchronization = Synchronization.Time
            if out.trajectory.duration > dt * (1.0 + CHECK_DURATION_SLACK):
                return self._beyond(config, reference, f'the limits need '
                                                       f'{duration:.6g} s to reach it, not one '
                                                       f'period ({dt:g} s)')
        for now, want, scale in ((out.new_position, reference[0], 1.0),
                                 (out.new_velocity, reference[1], dt),
                                 (out.new_acceleration, reference[2], dt * dt)):
            for x, y in zip(now, want):
                if abs(x - y) * scale > CHECK_TOLERANCE:
                    return self._beyond(config, reference, f'Ruckig lands {abs(x - y):.3g} '
                                                           f'off it')
        return None

    def _beyond(self, config, reference, why: str) -> Outcome:
        inp = self._inp
        return Outcome(FollowerCode.BEYOND_LIMITS,
                       f'the setpoint leaves the joint limits (+{100 * LIMIT_ALLOWANCE:g} %) '
                       f'from the command {list(inp.current_position)} m, '
                       f'{list(inp.current_velocity)} m/s, '
                       f'{list(inp.current_acceleration)} m/s^2 to {list(reference[0])} m, '
                       f'{list(reference[1])} m/s, {list(reference[2])} m/s^2 one period on '
                       f'(the whole state: a fault can be replayed from it): {why}')


def quintic_step_within(state, reference, dt: float, limits) -> bool:
    """Whether the quintic joining ``state`` to ``reference`` in ``dt`` keeps ``limits``.

    Per joint, the quintic in time with the two states' position, velocity
    and acceleration at its ends; its |velocity|, |acceleration| and |jerk|
    over [0, dt] are bounded by the sums of its coefficients' magnitudes
    (triangle inequality), so True means feasible, never the reverse.

    :param state: (positions (m), velocities (m/s), accelerations (m/s^2)) now.
    :param reference: The same one period on.
    :param dt: The period (s).
    :param limits: (max velocities, max accelerations, max jerks) per joint.
    """
    for j in range(len(state[0])):
        p0, v0, a0 = state[0][j], state[1][j], state[2][j]
        p1, v1, a1 = reference[0][j], reference[1][j], reference[2][j]
        h, t = p1 - p0, dt
        c3 = (20.0 * h - (8.0 * v1 + 12.0 * v0) * t - (3.0 * a0 - a1) * t * t) / (2.0 * t ** 3)
        c4 = (-30.0 * h + (14.0 * v1 + 16.0 * v0) * t + (3.0 * a0 - 2.0 * a1) * t * t) \
            / (2.0 * t ** 4)
        c5 = (12.0 * h - 6.0 * (v1 + v0) * t + (a1 - a0) * t * t) / (2.0 * t ** 5)
        c3, c4, c5 = abs(c3), abs(c4), abs(c5)
        velocity = abs(v0) + abs(a0) * t + 3.0 * c3 * t * t + 4.0 * c4 * t ** 3 + 5.0 * c5 * t ** 4
        acceleration = abs(a0) + 6.0 * c3 * t + 12.0 * c4 * t * t + 20.0 * c5 * t ** 3
        jerk = 6.0 * c3 + 24.0 * c4 * t + 60.0 * c5 * t * t
        if not (velocity <= limits[0][j] and acceleration <= limits[1][j]
                and jerk <= limits[2][j]):
            return False
    return True


def rest_step_within(state, reference, dt: float, limits) -> bool:
    """Whether ``reference`` is a state at rest that ``state`` reaches within ``dt`` and stays.

    Per joint: already there at rest; or one phase of constant jerk
    j = -a0^2 / (2 v0) bringing velocity and acceleration to 0 together
    after delta = 2 v0 / a0 <= ``dt`` (the end of a jerk-limited approach to
    rest, the setpoint's own last phase), |j| within the jerk limit, landing
    within CHECK_TOLERANCE of the reference position; then standing still
    for the rest of the period.  Velocity and acceleration only shrink on
    the way.  A sufficient condition: True means feasible.

    :param state: (positions (m), velocities (m/s), accelerations (m/s^2)) now.
    :param reference: The same one period on; False unless every velocity
        and acceleration is 0.
    :param dt: The period (s).
    :param limits: (max velocities, max accelerations, max jerks) per joint.
    """
    if any(reference[1]) or any(reference[2]):
        return False
    for j in range(len(state[0])):
        p0, v0, a0, p1 = state[0][j], state[1][j], state[2][j], reference[0][j]
        if v0 == 0.0 and a0 == 0.0:
            if abs(p1 - p0) > CHECK_TOLERANCE:
                return False
            continue
        if v0 == 0.0 or a0 == 0.0 or (v0 > 0.0) == (a0 > 0.0):
            return False  # not decelerating towards rest
        delta = -2.0 * v0 / a0
        jerk = a0 * a0 / (2.0 * abs(v0))
        if not (delta <= dt and jerk <= limits[2][j] and abs(v0) <= limits[0][j]
                and abs(a0) <= limits[1][j]):
            return False
        signed = jerk if a0 < 0.0 else -jerk
        landing = p0 + v0 * delta + a0 * delta * delta / 2.0 + signed * delta ** 3 / 6.0
        if abs(landing - p1) > CHECK_TOLERANCE:
            return False
    return True


def join_limits(target, limits):
    """The join's (velocity, acceleration, jerk) limits: the joint limits, or what ``target`` uses.

    Ruckig refuses |v| > v_max and a target from which the velocity limit is
    inevitably crossed: |v| + a^2 / (2 j) > v_max.  A setpoint accepted
    within LIMIT_ALLOWANCE may start there; the join may then use as much,
    and no more.  All raised by JOIN_HEADROOM (m/s, m/s^2, m/s^3 per joint).
    """
    grace = 1.0 + JOIN_HEADROOM
    velocity, acceleration = [], []
    for j in range(len(limits.max_velocity)):
        v, a = abs(target[1][j]), abs(target[2][j])
        velocity.append(max(limits.max_velocity[j],
                            v + a * a / (2.0 * limits.max_jerk[j])) * grace)
        acceleration.append(max(limits.max_acceleration[j], a) * grace)
    return velocity, acceleration, [x * grace for x in limits.max_jerk]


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
