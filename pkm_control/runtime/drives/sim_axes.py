"""Simulated slider drives: the hardware stand-in that closes the loop.

Two position-controlled linear axes (the sliders rho1, rho2), integrated with
their own fixed time step, whatever the rate at which commands arrive.  No
ROS import: time is passed in explicitly (seconds on any monotonic scale),
so everything here runs in plain unit tests.

Drive models, per slider, with reference r (the last command, clamped to the
end stops and held between commands) and velocity feed-forward v_r (the
command's velocity, times ``velocity_feedforward`` = k_ff):

* ``second_order``: a position loop with natural frequency w_n =
  ``bandwidth`` (rad/s) and damping ratio zeta = ``damping``,
  a = w_n^2 (r - x) + 2 zeta w_n (k_ff v_r - v).
  Step response: overshoot exp(-pi zeta / sqrt(1 - zeta^2)) for zeta < 1;
  ramp (rate R) following error 2 zeta (1 - k_ff) R / w_n.
* ``first_order``: a velocity-commanding loop with corner frequency
  w_b = ``bandwidth`` (rad/s), v = w_b (r - x) + k_ff v_r: step response
  1 - exp(-w_b t), ramp following error (1 - k_ff) R / w_b.
* ``ideal``: the feedback equals the (clamped) command, no lag, no
  quantisation, no noise.

While the model is linear each step uses the exact solution of the
continuous system over the step (the matrix exponential), so responses
match the textbook formulas to rounding, independent of the step size.
When the linear step would exceed the velocity limit ``max_velocity`` or
the acceleration limit ``max_acceleration`` (per slider), the step is
integrated exactly at the saturated acceleration instead, clipping the
velocity at its limit within the step.

Hard end stops at [0, Drho]: a command beyond is clamped (and flagged and
counted); a slider that overshoots onto a stop is stopped there (velocity
zeroed, contact counted).

Between commands the reference is held (zero-order hold), or, with
``command_extrapolation`` = h > 0 (s), moved on at the command's velocity
for at most h after the time t_k the command is for (its stamp; the time
it took effect if it has none), r(t) = r_k + v_k min(t - t_k, h): the
linear interpolation a drive in cyclic synchronous mode does between its
controller's setpoints, so that a controller cycle that comes late costs
no following error, and a command that took effect after its time (queued
behind a stall of the simulator) is where it says the slider should be.
Stale commands: a command older than ``command_timeout`` (s, model time)
is stale; the drive then drops the velocity feed-forward and holds the
last commanded position (extrapolated as above: it settles on it and
stays).  Before the first command it holds
its start position.

Feedback (what a JointState would carry): the position quantised to
``encoder_resolution`` (m) after adding Gaussian noise of standard deviation
``noise_stddev`` (m) from a generator seeded with ``random_seed``; the
velocity is the model's.  Its time is the model time of the newest step.

Fault injection (:class:`Faults`), for reliability tests; every fault clears
when reset (:meth:`SimAxes.clear_faults`) or set back to its neutral value:

* ``frozen_feedback``: the feedback repeats the sample taken when the fault
  was set (values stuck, times advancing) while the axes keep moving;
* ``feedback_dropped``: no feedback at all (:meth:`SimAxes.feedback`
  returns None);
* ``stalled_axis``: that slider is mechanically blocked (velocity 0,
  position fixed) while its reference moves on, so its following error
  grows; on reset it resumes following;
* ``feedback_delay`` (s): the feedback values are that old (the time still
  says now, as with transport latency that the drive does not timestamp);
* ``drop_fraction``: each feedback sample is dropped with that probability
  (seeded generator, independent of the noise).
"""

from __future__ import annotations

import collections
import dataclasses
import math
import random
from typing import NamedTuple, Optional, Sequence, Tuple

from pkm_control.outcome import Outcome, format_value

__all__ = [
    'MODELS', 'MAX_FEEDBACK_DELAY', 'END_STOP_TOLERANCE', 'OK', 'WARN', 'ERROR',
    'PARAMETER_BOUNDS', 'SimAxesError', 'DriveConfig', 'Faults', 'CommandResult',
    'Feedback', 'Status', 'SimAxes', 'match_joint_command', 'format_value',
]

MODELS = ('second_order', 'first_order', 'ideal')

# Largest feedback delay the history buffer holds (s).
MAX_FEEDBACK_DELAY = 1.0

# A command or position within this distance of a stop counts as on it
# rather than beyond it (m): trajectories ending exactly on Drho carry
# ~1e-16 m of round-off, a real scale resolves ~1e-7 m.
END_STOP_TOLERANCE = 1e-9

# DiagnosticStatus levels (same values as diagnostic_msgs).
OK, WARN, ERROR = 0, 1, 2

# name -> (low, high, unit, description): the single source for the
# library's validation and the node's parameter descriptors.
PARAMETER_BOUNDS = {
    'bandwidth': (0.1, 1.0e4, 'rad/s',
                  'second order: natural frequency w_n; first order: corner frequency 1/tau'),
    'damping': (0.05, 10.0, '', 'damping ratio zeta of the second-order position loop'),
    'velocity_feedforward': (0.0, 1.0, '',
                             'fraction k_ff of the commanded velocity fed forward'),
    'max_velocity': (1.0e-6, 100.0, 'm/s', 'drive velocity saturation, per slider'),
    'max_acceleration': (1.0e-6, 1.0e7, 'm/s^2', 'drive acceleration saturation, per slider'),
    'encoder_resolution': (0.0, 1.0e-3, 'm', 'position quantum of the feedback; 0 = none'),
    'noise_stddev': (0.0, 1.0e-3, 'm',
                     'standard deviation of Gaussian noise on the feedback position'),
    'integration_step': (1.0e-5, 1.0e-2, 's', 'fixed integration time step of the model'),
    'command_timeout': (1.0e-3, 10.0, 's',
                        'a command older than this is stale: the drive holds its position'),
    'command_extrapolation': (0.0, 1.0, 's',
                              'the reference moves on at the command velocity for at most '
                              'this long after a command; 0 = hold between commands'),
    'max_catch_up': (1.0e-3, 10.0, 's',
                     'longest time integrated in one call; a longer gap is skipped'),
    'feedback_delay': (0.0, MAX_FEEDBACK_DELAY, 's', 'fault: age of the feedback values'),
    'drop_fraction': (0.0, 1.0, '', 'fault: probability that a feedback sample is dropped'),
}


class SimAxesError(ValueError):
    """A configuration value is out of its bound; ``field`` names it."""

    def __init__(self, field: str, reason: str):
        super().__init__(f'{field}: {reason}')
        self.field = field
        self.reason = reason


def _check_bounded(field: str, value, key: Optional[str] = None) -> float:
    low, high, unit, _ = PARAMETER_BOUNDS[key or field]
    try:
        value = float(value)
    except (TypeError, ValueError):
        raise SimAxesError(field, f'must be a number, got {value!r}') from None
    if not (math.isfinite(value) and low <= value <= high):
        unit = f' {unit}' if unit else ''
        raise SimAxesError(field, f'must be in [{low:g}, {high:g}]{unit}, got {value!r}')
    return value


def _check_pair(field: str, values, key: str) -> tuple:
    values = tuple(values) if isinstance(values, (list, tuple)) else (values, values)
    if len(values) != 2:
        raise SimAxesError(field, f'must be two values (one per slider), got {list(values)!r}')
    return tuple(_check_bounded(field, v, key) for v in values)


@dataclasses.dataclass(frozen=True)
class DriveConfig:
    """Configuration of both simulated drives, validated once.

    :param joint_range: Drho (m), > 0: the end stops are at 0 and Drho.
    :param model: One of :data:`MODELS`.
    :param bandwidth: w_n (second order) or w_b = 1/tau (first order), rad/s.
    :param damping: Damping ratio zeta of the second-order loop.
    :param velocity_feedforward: k_ff in [0, 1].
    :param max_velocity: Velocity saturation per slider (m/s); a scalar for both.
    :param max_acceleration: Acceleration saturation per slider (m/s^2).
    :param encoder_resolution: Feedback position quantum (m); 0 = none.
    :param noise_stddev: Feedback position noise, standard deviation (m).
    :param random_seed: Seed of the noise and the message-drop generators.
    :param integration_step: Fixed model time step (s).
    :param command_timeout: Age (s) after which a command is stale.
    :param command_extrapolation: Longest time (s) the reference moves on at
        the last command's velocity; 0 holds it between commands.
    :param max_catch_up: Longest gap (s) integrated in one call; beyond it
        the model time jumps (counted as a time skip).
    """

    joint_range: float
    model: str = 'second_order'
    bandwidth: float = 125.0
    damping: float = 0.8
    velocity_feedforward: float = 1.0
    max_velocity: tuple = (1.0, 1.0)
    max_acceleration: tuple = (20.0, 20.0)
    encoder_resolution: float = 1.0e-7
    noise_stddev: float = 0.0
    random_seed: int = 0
    integration_step: float = 5.0e-4
    command_timeout: float = 0.1
    max_catch_up: float = 1.0
    command_extrapolation: float = 0.0

    def __post_init__(self):
        try:
            joint_range = float(self.joint_range)
        except (TypeError, ValueError):
            joint_range = math.nan
        if not (math.isfinite(joint_range) and joint_range > 0.0):
            raise SimAxesError('joint_range', f'must be a finite value > 0 m, got '
                                              f'{self.joint_range!r}')
        object.__setattr__(self, 'joint_range', joint_range)
        if self.model not in MODELS:
            raise SimAxesError('model', f'must be one of {", ".join(MODELS)}, got {self.model!r}')
        for name in ('bandwidth', 'damping', 'velocity_feedforward', 'encoder_resolution',
                     'noise_stddev', 'integration_step', 'command_timeout', 'max_catch_up',
                     'command_extrapolation'):
            object.__setattr__(self, name, _check_bounded(name, getattr(self, name)))
        for name in ('max_velocity', 'max_acceleration'):
            object.__setattr__(self, name, _check_pair(name, getattr(self, name), name))
        if isinstance(self.random_seed, bool) or not isinstance(self.random_seed, int) \
                or self.random_seed < 0:
            raise SimAxesError('random_seed', f'must be an integer >= 0, got '
                                              f'{self.random_seed!r}')


@dataclasses.dataclass(frozen=True)
class Faults:
    """Injected faults; the default instance is "no fault".

    :param frozen_feedback: Feedback values stuck at the moment this was set.
    :param feedback_dropped: No feedback at all.
    :param stalled_axis: Index (0 or 1) of a mechanically blocked slider, or -1.
    :param feedback_delay: Age of the feedback values (s), in [0, MAX_FEEDBACK_DELAY].
    :param drop_fraction: Probability that a feedback sample is dropped, [0, 1].
    """

    frozen_feedback: bool = False
    feedback_dropped: bool = False
    stalled_axis: int = -1
    feedback_delay: float = 0.0
    drop_fraction: float = 0.0

    def __post_init__(self):
        for name in ('frozen_feedback', 'feedback_dropped'):
            if not isinstance(getattr(self, name), bool):
                raise SimAxesError(name, f'must be true or false, got {getattr(self, name)!r}')
        if self.stalled_axis not in (-1, 0, 1) or isinstance(self.stalled_axis, bool):
            raise SimAxesError('stalled_axis', f'must be -1 (none), 0 or 1, got '
                                               f'{self.stalled_axis!r}')
        for name in ('feedback_delay', 'drop_fraction'):
            object.__setattr__(self, name, _check_bounded(name, getattr(self, name)))

    def active(self, joint_names: Sequence[str] = ('rho1', 'rho2')) -> list:
        """Names of the active faults, e.g. ['stalled_joint:rho2', 'feedback_delay']."""
        names = []
        if self.frozen_feedback:
            names.append('frozen_feedback')
        if self.feedback_dropped:
            names.append('feedback_dropped')
        if self.stalled_axis >= 0:
            names.append(f'stalled_joint:{joint_names[self.stalled_axis]}')
        if self.feedback_delay > 0.0:
            names.append('feedback_delay')
        if self.drop_fraction > 0.0:
            names.append('drop_fraction')
        return names


# Outcome of a command: ``code`` 'OK' or a stable UPPER_SNAKE code, and why.
CommandResult = Outcome


class Feedback(NamedTuple):
    """One measured sample: model time (s), positions (m), velocities (m/s)."""

    time: float
    position: Tuple[float, float]
    velocity: Tuple[float, float]


class Status(NamedTuple):
    """Drive status: level (OK/WARN/ERROR), a human message, (key, value) strings."""

    level: int
    message: str
    values: list


def match_joint_command(joint_names: Sequence[str], names: Sequence[str],
                        positions: Sequence[float], velocities: Sequence[float]):
    """Pick this machine's joints out of a JointState-like command, by name.

    :param joint_names: The two slider names, in model order.
    :param names: The message's names.
    :param positions: The message's positions (m), one per name.
    :param velocities: The message's velocities (m/s), one per name, or empty
        (no feed-forward).
    :return: (result, positions, velocities) in model order; the lists are
        None unless result is OK.
    """
    if len(positions) != len(names):
        return (CommandResult('WRONG_LENGTH', f'position has {len(positions)} values for '
                                              f'{len(names)} names'), None, None)
    if len(velocities) not in (0, len(names)):
        return (CommandResult('WRONG_LENGTH', f'velocity has {len(velocities)} values for '
                                              f'{len(names)} names (0 or one per name)'),
                None, None)
    if len(set(names)) != len(names):
        return CommandResult('DUPLICATE_JOINT', f'names repeat a joint: {list(names)!r}'), \
            None, None
    index = {name: i for i, name in enumerate(names)}
    missing = [name for name in joint_names if name not in index]
    if missing:
        return (CommandResult('MISSING_JOINT', f'no command for joint {", ".join(missing)} '
                                               f'(names {list(names)!r})'), None, None)
    pos = [float(positions[index[name]]) for name in joint_names]
    vel = [float(velocities[index[name]]) for name in joint_names] if velocities else [0.0, 0.0]
    return CommandResult('OK'), pos, vel


def _second_order_transition(natural_frequency: float, damping: float, dt: float):
    """exp(M dt) for M = [[0, 1], [-w^2, -2 zeta w]], entries (p00, p01, p10, p11).

    With mu = -zeta w and N = M - mu I, N^2 = delta I, delta = w^2 (zeta^2 - 1),
    so exp(M t) = exp(mu t) (c I + s N) with c, s the (hyperbolic) cosine and
    sine of sqrt(|delta|) t (s divided by sqrt(|delta|)).
    """
    w, z = natural_frequency, damping
    mu = -z * w
    delta = w * w * (z * z - 1.0)
    root = math.sqrt(abs(delta))
    if root * dt < 1e-8:  # critically damped (to rounding): the series limit
        c, s = 1.0, dt
    elif delta > 0.0:
        c, s = math.cosh(root * dt), math.sinh(root * dt) / root
    else:
        c, s = math.cos(root * dt), math.sin(root * dt) / root
    e = math.exp(mu * dt)
    # N = [[-mu, 1], [-w^2, -2 zeta w - mu]] = [[z w, 1], [-w^2, -z w]].
    return (e * (c + s * z * w), e * s, -e * s * w * w, e * (c - s * z * w))


class SimAxes:
    """Both simulated drives: commands in, fixed-step integration, feedback out.

    :param config: A :class:`DriveConfig`.
    :param start_position: Initial slider positions (m), inside [0, Drho].
    :param start_time: Model time of the initial state (s).
    :param joint_names: Names used in the status keys.
    :raises SimAxesError: for a start position outside the joint range.
    """

    def __init__(self, config: DriveConfig, start_position: Sequence[float],
                 start_time: float = 0.0, joint_names: Sequence[str] = ('rho1', 'rho2')):
        self.config = config
        self.joint_names = tuple(joint_names)
        start = [float(v) for v in start_position]
        if len(start) != 2 or not all(math.isfinite(v) for v in start):
            raise SimAxesError('start_position', f'must be two finite values (m), got '
                                                 f'{list(start_position)!r}')
        for i, value in enumerate(start):
            if not -END_STOP_TOLERANCE <= value <= config.joint_range + END_STOP_TOLERANCE:
                raise SimAxesError('start_position', f'{self.joint_names[i]} = {value!r} m is '
                                                     f'outside the joint range [0, '
                                                     f'{config.joint_range!r}] m')
        start = [min(max(v, 0.0), config.joint_range) for v in start]
        self._dt = config.integration_step
        self._start_time = float(start_time)
        self._steps = 0                 # model time = start_time + steps * dt (+ skipped)
        self._skipped = 0.0             # time jumped over by catch-up limits (s)
        self._position = list(start)    # true slider positions (m)
        self._velocity = [0.0, 0.0]     # true slider velocities (m/s)
        self._reference = list(start)   # clamped commanded positions (m)
        self._reference_velocity = [0.0, 0.0]
        self._command_time = None       # model time the last command took effect
        self._reference_time = None     # model time the last command is for (t_k)
        self._faults = Faults()
        self._frozen = None             # Feedback captured when frozen_feedback was set
        self._noise = random.Random(f'{config.random_seed}:noise')
        self._drops = random.Random(f'{config.random_seed}:drops')
        history_length = int(math.ceil(MAX_FEEDBACK_DELAY / self._dt)) + 2
        self._history = collections.deque(maxlen=history_length)
        self._commands_received = 0
        self._commands_rejected = 0
        self._last_rejection = ''
        self._last_rejection_code = ''
        self._samples_sent = 0
        self._samples_dropped = 0
        self._time_skips = 0
        self._clear_latches()
        w, z, kff = config.bandwidth, config.damping, config.velocity_feedforward
        if config.model == 'second_order':
            self._transition = _second_order_transition(w, z, self._dt)
            # Equilibrium offset of x from r under feed-forward v_r: 2 zeta k_ff v_r / w_n.
            self._feedforward_offset = 2.0 * z * kff / w
        else:
            self._decay = math.exp(-w * self._dt)
            self._feedforward_offset = kff / w
        self._record()

    # ----------------------------------------------------------------- state
    @property
    def time(self) -> float:
        """Model time of the newest step (s)."""
        return self._start_time + self._steps * self._dt + self._skipped

    @property
    def position(self) -> Tuple[float, float]:
        """True slider positions (m), before quantisation, noise and faults."""
        return tuple(self._position)

    @property
    def velocity(self) -> Tuple[float, float]:
        """True slider velocities (m/s)."""
        return tuple(self._velocity)

    @property
    def reference(self) -> Tuple[float, float]:
        """Commanded positions after the end-stop clamp (m)."""
        return tuple(self._reference)

    @property
    def following_error(self) -> Tuple[float, float]:
        """Reference minus true position, per slider (m)."""
        return tuple(r - x for r, x in zip(self._reference, self._position))

    @property
    def faults(self) -> Faults:
        return self._faults

    def command_state(self) -> str:
        """'none' (no command yet), 'fresh' or 'stale' (older than command_timeout)."""
        if self._command_time is None:
            return 'none'
        return 'stale' if self._is_stale(self.time) else 'fresh'

    def _is_stale(self, now: float) -> bool:
        return (self._command_time is None
                or now - self._command_time > self.config.command_timeout)

    # -------------------------------------------------------------- commands
    def set_command(self, positions: Sequence[float], velocities: Sequence[float] = (0.0, 0.0),
                    now: Optional[float] = None, stamp: Optional[float] = None) -> CommandResult:
        """Take a new command, effective from model time ``now``.

        The model is first integrated up to ``now`` with the previous
        command, so the command takes effect at the step it arrived in.

        :param positions: Commanded slider positions (m), model order.
        :param velocities: Commanded velocities (m/s) for the feed-forward.
        :param now: Arrival time (s); None means the current model time.
        :param stamp: Model time (s) the command is for, at most ``now``: the
            extrapolation runs from it.  None, in the future, or older than
            ``command_timeout`` (another clock) means the time it takes effect.
        :return: OK, or WRONG_LENGTH / NON_FINITE with the reason; a rejected
            command changes nothing.  A position beyond an end stop is
            accepted, clamped and counted (``limit_hits``).
        """
        if now is not None:
            self.advance(now)
        positions, velocities = list(positions), list(velocities)
        if len(positions) != 2 or len(velocities) != 2:
            return self._reject(CommandResult(
                'WRONG_LENGTH', f'need 2 positions and 2 velocities, got {len(positions)} and '
                                f'{len(velocities)}'))
        try:
            values = [float(v) for v in positions + velocities]
        except (TypeError, ValueError):
            return self._reject(CommandResult('NON_FINITE', 'command values must be numbers'))
        if not all(math.isfinite(v) for v in values):
            return self._reject(CommandResult(
                'NON_FINITE', f'command values must be finite, got positions {positions!r}, '
                              f'velocities {velocities!r}'))
        drho = self.config.joint_range
        for i in range(2):
            position, velocity = values[i], values[2 + i]
            beyond = position < -END_STOP_TOLERANCE or position > drho + END_STOP_TOLERANCE
            self._command_clamped[i] = beyond
            if beyond:
                self._limit_hits[i] += 1
            clamped = min(max(position, 0.0), drho)
            # Feed-forward into a stop makes no sense: the reference is pinned there.
            if (clamped == 0.0 and velocity < 0.0) or (clamped == drho and velocity > 0.0):
                velocity = 0.0
            self._reference[i] = clamped
            self._reference_velocity[i] = velocity
        self._command_time = self.time
        if stamp is None or not self.time - self.config.command_timeout <= stamp <= self.time:
            stamp = self.time
        self._reference_time = stamp
        self._commands_received += 1
        return CommandResult('OK')

    def _reject(self, result: CommandResult) -> CommandResult:
        self._commands_rejected += 1
        self._last_rejection = f'{result.code}: {result.reason}'
        self._last_rejection_code = result.code
        return result

    def note_rejection(self, result: CommandResult) -> None:
        """Count a command rejected before it reached the model (e.g. by name matching)."""
        self._reject(result)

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
            # The history no longer has a uniform spacing; drop it.
            self._history.clear()
            self._record()
            steps = limit
        for _ in range(steps):
            self._step()
        return steps

    def _step(self) -> None:
        self._steps += 1
        stale = self._is_stale(self.time)
        model = self.config.model
        extrapolate = 0.0
        if self.config.command_extrapolation > 0.0 and self._reference_time is not None:
            extrapolate = min(self.time - self._reference_time, self.config.command_extrapolation)
        for i in range(2):
            if i == self._faults.stalled_axis:
                self._velocity[i] = 0.0
                continue
            reference = self._reference[i]
            if extrapolate > 0.0:
                reference = min(max(reference + self._reference_velocity[i] * extrapolate,
                                    0.0), self.config.joint_range)
            reference_velocity = 0.0 if stale else self._reference_velocity[i]
            if model == 'ideal':
                self._position[i] = reference
                self._velocity[i] = reference_velocity
            elif model == 'second_order':
                self._step_second_order(i, reference, reference_velocity)
            else:
                self._step_first_order(i, reference, reference_velocity)
            self._end_stop(i)
        self._record()

    def _step_second_order(self, i: int, reference: float, reference_velocity: float) -> None:
        w, z = self.config.bandwidth, self.config.damping
        v_max, a_max = self.config.max_velocity[i], self.config.max_acceleration[i]
        x, v = self._position[i], self._velocity[i]
        target = reference + self._feedforward_offset * reference_velocity
        p00, p01, p10, p11 = self._transition
        error = x - target
        accel_start = -w * w * error - 2.0 * z * w * v
        x_new = target + p00 * error + p01 * v
        v_new = p10 * error + p11 * v
        accel_end = -w * w * (x_new - target) - 2.0 * z * w * v_new
        if abs(accel_start) <= a_max and abs(accel_end) <= a_max and abs(v_new) <= v_max:
            self._position[i], self._velocity[i] = x_new, v_new
        else:
            self._saturated_step(i, min(max(accel_start, -a_max), a_max), v_max)

    def _step_first_order(self, i: int, reference: float, reference_velocity: float) -> None:
        w = self.config.bandwidth
        v_max, a_max = self.config.max_velocity[i], self.config.max_acceleration[i]
        x, v = self._position[i], self._velocity[i]
        target = reference + self._feedforward_offset * reference_velocity
        v_wanted = -w * (x - target)
        x_new = target + self._decay * (x - target)
        v_new = -w * (x_new - target)
        # Linear while the velocity changes by at most a_max dt over the step
        # (a command may make the ideal first-order velocity jump) and the
        # exponential decay's own acceleration w v stays within a_max.
        if (abs(v_new - v) <= a_max * self._dt and abs(w * v_wanted) <= a_max
                and abs(v_wanted) <= v_max and abs(v_new) <= v_max):
            self._position[i], self._velocity[i] = x_new, v_new
        else:
            v_goal = min(max(v_wanted, -v_max), v_max)
            accel = min(max((v_goal - v) / self._dt, -a_max), a_max)
            self._saturated_step(i, accel, v_max)

    def _saturated_step(self, i: int, accel: float, v_max: float) -> None:
        """One step at constant acceleration, velocity clipped at +-v_max within it."""
        dt = self._dt
        x, v = self._position[i], self._velocity[i]
        v_new = v + accel * dt
        if abs(v_new) > v_max:
            v_limit = math.copysign(v_max, v_new)
            t_reach = (v_limit - v) / accel if accel != 0.0 else 0.0
            t_reach = min(max(t_reach, 0.0), dt)
            x += v * t_reach + 0.5 * accel * t_reach * t_reach + v_limit * (dt - t_reach)
            v = v_limit
        else:
            x += v * dt + 0.5 * accel * dt * dt
            v = v_new
        self._position[i], self._velocity[i] = x, v

    def _end_stop(self, i: int) -> None:
        drho = self.config.joint_range
        x, v = self._position[i], self._velocity[i]
        hit = False
        if x < 0.0:
            x, hit = 0.0, True
            v = max(v, 0.0)
        elif x > drho:
            x, hit = drho, True
            v = min(v, 0.0)
        if hit:
            if not self._in_contact[i]:
                self._end_stop_hits[i] += 1
            self._position[i], self._velocity[i] = x, v
        self._in_contact[i] = hit
        self._at_end_stop[i] = x <= END_STOP_TOLERANCE or x >= drho - END_STOP_TOLERANCE

    def _record(self) -> None:
        self._history.append((self.time, self._position[0], self._position[1],
                              self._velocity[0], self._velocity[1]))

    # --------------------------------------------------------------- feedback
    def _measure(self, sample) -> Feedback:
        _, x0, x1, v0, v1 = sample
        positions = [x0, x1]
        if self.config.model != 'ideal':
            sigma = self.config.noise_stddev
            resolution = self.config.encoder_resolution
            for i in range(2):
                if sigma > 0.0:
                    positions[i] += self._noise.gauss(0.0, sigma)
                if resolution > 0.0:
                    positions[i] = math.floor(positions[i] / resolution + 0.5) * resolution
        return Feedback(self.time, (positions[0], positions[1]), (v0, v1))

    def _delayed_sample(self):
        delay = self._faults.feedback_delay
        if delay <= 0.0:
            return self._history[-1]
        back = int(round(delay / self._dt))
        return self._history[-1 - back] if back < len(self._history) else self._history[0]

    def feedback(self) -> Optional[Feedback]:
        """The sample to publish now, or None when this one is dropped.

        Call after :meth:`advance`; each call is one message (the drop
        probability applies per call).
        """
        faults = self._faults
        if faults.feedback_dropped or (faults.drop_fraction > 0.0
                                       and self._drops.random() < faults.drop_fraction):
            self._samples_dropped += 1
            return None
        self._samples_sent += 1
        if self._frozen is not None:
            return self._frozen._replace(time=self.time)
        return self._measure(self._delayed_sample())

    def set_command_timeout(self, command_timeout: float) -> None:
        """Change the age (s) after which a command is stale.

        :raises SimAxesError: outside its bound.
        """
        self.config = dataclasses.replace(self.config, command_timeout=command_timeout)

    # ----------------------------------------------------------------- faults
    def set_faults(self, faults: Faults) -> None:
        """Replace the injected faults (effective from the current model time)."""
        if faults.frozen_feedback and self._frozen is None:
            # The sample a stuck encoder keeps repeating: the current one.
            self._frozen = self._measure(self._delayed_sample())
        elif not faults.frozen_feedback:
            self._frozen = None
        self._faults = faults

    def clear_faults(self) -> None:
        """Clear every fault and the latched end-stop flags and counters."""
        self.set_faults(Faults())
        self._clear_latches()

    def _clear_latches(self) -> None:
        self._command_clamped = [False, False]
        self._limit_hits = [0, 0]
        self._end_stop_hits = [0, 0]
        self._in_contact = [False, False]
        self._at_end_stop = [False, False]

    # ----------------------------------------------------------------- status
    def status(self) -> Status:
        """Level, message and snake_case key/values for a DiagnosticStatus.

        ERROR while a fault is injected; WARN while the latest command was
        clamped, a slider is on an end stop, or the commands went stale;
        OK otherwise.
        """
        names = self.joint_names
        faults = self._faults.active(names)
        command_state = self.command_state()
        reasons, level = [], OK
        if faults:
            level = ERROR
            reasons.append('fault injected: ' + ', '.join(faults))
        clamped = [n for n, c in zip(names, self._command_clamped) if c]
        if clamped:
            level = max(level, WARN)
            reasons.append('command beyond the end stops, clamped: ' + ', '.join(clamped))
        stops = [n for n, s in zip(names, self._at_end_stop) if s]
        if stops:
            level = max(level, WARN)
            reasons.append('at end stop: ' + ', '.join(stops))
        if command_state == 'stale':
            level = max(level, WARN)
            reasons.append(f'commands stale (none for > {self.config.command_timeout!r} s): '
                           'holding the last commanded position')
        elif command_state == 'none':
            reasons.append('no command received yet: holding the start position')
        message = '; '.join(reasons) if reasons else 'following commands'
        f = self._faults
        values = [
            ('drive_model', self.config.model),
            ('model_time', self.time),
            ('command_state', command_state),
            ('commands_received', self._commands_received),
            ('commands_rejected', self._commands_rejected),
            ('last_rejection', self._last_rejection or 'none'),
            ('active_faults', ','.join(faults) or 'none'),
            ('fault_frozen_feedback', f.frozen_feedback),
            ('fault_feedback_dropped', f.feedback_dropped),
            ('fault_stalled_joint', names[f.stalled_axis] if f.stalled_axis >= 0 else ''),
            ('fault_feedback_delay', f.feedback_delay),
            ('fault_drop_fraction', f.drop_fraction),
            ('samples_sent', self._samples_sent),
            ('samples_dropped', self._samples_dropped),
            ('time_skips', self._time_skips),
        ]
        error = self.following_error
        for i, name in enumerate(names):
            values += [
                (f'{name}_position', self._position[i]),
                (f'{name}_velocity', self._velocity[i]),
                (f'{name}_command', self._reference[i]),
                (f'{name}_following_error', error[i]),
                (f'{name}_command_clamped', self._command_clamped[i]),
                (f'{name}_limit_hits', self._limit_hits[i]),
                (f'{name}_at_end_stop', self._at_end_stop[i]),
                (f'{name}_end_stop_hits', self._end_stop_hits[i]),
                (f'{name}_stalled', i == f.stalled_axis),
            ]
        return Status(level, message, [(k, format_value(v)) for k, v in values])

    def status_signature(self) -> tuple:
        """The discrete part of the status: it changes exactly when the status
        should be published at once rather than at the next periodic tick."""
        return (self.command_state(), self._faults, tuple(self._command_clamped),
                tuple(self._at_end_stop), tuple(self._end_stop_hits),
                self._last_rejection_code)
