"""Streaming jerk-limited slider motion: the core of the trajectory node.

No ROS import; time is passed in explicitly (seconds, any origin, monotonic),
so everything here is unit-testable without DDS.

:class:`TrajectoryFollower` turns joint setpoint trajectories (knots with
position and velocity, interpolated by cubic Hermite) into a command stream
at a fixed control period, with ONE persistent Ruckig object updated once per
control cycle (``out.pass_to_input(inp)`` after every successful update).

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

Normally one Ruckig update per control cycle; a second one only when the
first was discarded (a joint-range fault: brake instead) or raised (this
build's time synchronisation fails now and then near rest: retried once
without it; a second failure is a RUCKIG_ERROR fault).

Joint range.  Ruckig 0.19.4 ignores position limits, so they are enforced
here twice: setpoints are refused when a knot or a Hermite segment leaves
[0, Drho]; and every new command state must be able to stop inside
[-tol, Drho + tol] with the jerk-limited brake (checked each cycle by an
offline ``calculate`` on the same Ruckig object and the brake's exact
extrema).  If it could not, the cycle is discarded and the follower brakes
from the previous state, which could, and faults.  (``position_extrema`` of
a velocity-interface trajectory reports a wrong minimum in this build, so
the extrema are computed from the profile phases.)

States: idle (holding the last commanded position, accepting setpoints),
moving, stopping (``stop``: jerk-limited brake), holding (stopped on
request; setpoints refused until ``reset``), fault (braked; refused until
``reset`` once the cause is gone).

Faults: no fresh feedback for longer than ``feedback_timeout``; a
following error (measured slider position minus the command at the
measurement's time) above ``max_following_error``; a Ruckig error; a
command state that could not stop inside the joint range; feedback outside
the joint range when the axes are first seen.
"""

from __future__ import annotations

import bisect
import collections
import itertools
import dataclasses
import math
from typing import List, NamedTuple, Optional, Sequence

from ruckig import (ControlInterface, InputParameter, OutputParameter, Result, Ruckig,
                    RuckigError, Synchronization, Trajectory)

from pkm_control.outcome import OK, Outcome, format_value

__all__ = [
    'STATES', 'Verdict', 'JointLimits', 'FollowerConfig', 'SetpointTrajectory',
    'validate_setpoint', 'brake_extrema', 'brake_distance_bound', 'Command', 'FollowerStatus',
    'TrajectoryFollower',
    'format_value',
]

STATES = ('idle', 'moving', 'stopping', 'holding', 'fault')

# Setpoint knots and Hermite segments may touch the range ends up to this
# round-off (relative to Drho), like kinematics.JOINT_RANGE_TOLERANCE.
SETPOINT_RANGE_TOLERANCE = 1e-9
# Speeds (m/s) and accelerations (m/s^2) below these count as at rest.
AT_REST_VELOCITY = 1e-9
AT_REST_ACCELERATION = 1e-9
# Ruckig's targets are kept this fraction inside the velocity and
# acceleration limits: a target exactly on the limit makes this build's
# step 1/2 fail numerically.
TARGET_MARGIN = 1e-3
# Command history kept for following-error look-ups (cycles).
HISTORY_LENGTH = 1024
# A feedback stamp within this many seconds in the future counts as now
# (clock granularity between processes).
STAMP_FUTURE_TOLERANCE = 0.005
# Positions closer than this (m, a fine linear encoder's resolution) count
# as the same when matching the command to the setpoint for the lag.
MATCH_RESOLUTION = 1e-7
# Time constant (s) with which an enlarged lookahead returns to its setting.
LOOKAHEAD_RELAX = 0.1
# Longest gap (s) made up by extra control cycles in one tick.  Catching
# up keeps the stream true to its stamps (a late sample is a lost sample,
# the trajectory between them within the limits); only a longer stall of
# the caller is skipped: the command clock re-anchored, the setpoint paused
# (the stamps then jump while the positions do not).
MAX_CATCH_UP_TIME = 0.5
# Most time (s) one tick adds to the feedback watchdog's wait: a longer gap
# between ticks is a stall of this process, not silence of the axes.
WATCHDOG_MAX_GAP = 0.02


# Outcome of a request: ``code`` 'OK' or a stable UPPER_SNAKE code, and why.
Verdict = Outcome


@dataclasses.dataclass(frozen=True)
class JointLimits:
    """Per-slider kinematic limits.

    :param max_velocity: (m/s) per slider, > 0.
    :param max_acceleration: (m/s^2) per slider, > 0.
    :param max_jerk: (m/s^3) per slider, > 0.
    """

    max_velocity: tuple
    max_acceleration: tuple
    max_jerk: tuple

    def __post_init__(self):
        for name in ('max_velocity', 'max_acceleration', 'max_jerk'):
            values = tuple(float(v) for v in getattr(self, name))
            if len(values) != 2 or not all(math.isfinite(v) and v > 0.0 for v in values):
                raise ValueError(f'{name} must be two finite values > 0, got {list(values)!r}')
            object.__setattr__(self, name, values)


@dataclasses.dataclass(frozen=True)
class FollowerConfig:
    """Everything the follower needs, validated once.

    :param joint_range: Drho (m): each slider stays in [0, Drho].
    :param limits: The per-slider :class:`JointLimits`.
    :param control_period: Control cycle (s), in [1e-4, 0.1].
    :param joint_names: The two slider names, in internal order.
    :param lookahead: How far ahead the setpoint is sampled and how long
        Ruckig is given to get there (s), >= 2 control periods.
    :param max_lookahead: Longest lookahead used while the setpoint cannot be
        reached in time (s), >= lookahead.
    :param feedback_timeout: Longest time without fresh feedback (s).
    :param max_following_error: Largest |measured - commanded| per slider (m).
    :param joint_range_tolerance: How far (m) a command may transiently pass
        a range end (tracking round-off); a brake that would go further is a fault.
    :param geometry: Optional kinematics.Geometry; with it the Cartesian
        deviations caused by the tracking lag are measured.
    """

    joint_range: float
    limits: JointLimits
    control_period: float = 0.002
    joint_names: tuple = ('rho1', 'rho2')
    lookahead: float = 0.05
    max_lookahead: float = 0.5
    feedback_timeout: float = 0.1
    max_following_error: float = 0.01
    joint_range_tolerance: float = 1e-4
    geometry: object = None

    def __post_init__(self):
        names = tuple(self.joint_names)
        if len(names) != 2 or len(set(names)) != 2 or not all(names):
            raise ValueError(f'joint_names must be two distinct names, got {list(names)!r}')
        object.__setattr__(self, 'joint_names', names)
        checks = (('joint_range', 0.0, math.inf, 'm'),
                  ('control_period', 1e-4, 0.1, 's'),
                  ('feedback_timeout', 1e-3, 60.0, 's'),
                  ('max_following_error', 1e-6, 10.0, 'm'),
                  ('joint_range_tolerance', 0.0, 0.1, 'm'))
        for name, low, high, unit in checks:
            value = float(getattr(self, name))
            if not (math.isfinite(value) and low <= value <= high) or (
                    name == 'joint_range' and value <= 0.0):
                bound = '> 0' if name == 'joint_range' else f'in [{low:g}, {high:g}]'
                raise ValueError(f'{name} must be {bound} {unit}, got {value!r}')
            object.__setattr__(self, name, value)
        lookahead = float(self.lookahead)
        if not (math.isfinite(lookahead) and 2.0 * self.control_period <= lookahead <= 1.0):
            raise ValueError(f'lookahead must be in [2 control periods = '
                             f'{2.0 * self.control_period:g}, 1] s, got {lookahead!r}')
        object.__setattr__(self, 'lookahead', lookahead)
        longest = float(self.max_lookahead)
        if not (math.isfinite(longest) and lookahead <= longest <= 5.0):
            raise ValueError(f'max_lookahead must be in [lookahead = {lookahead:g}, 5] s, '
                             f'got {longest!r}')
        object.__setattr__(self, 'max_lookahead', longest)
        if not isinstance(self.limits, JointLimits):
            raise ValueError('limits must be a JointLimits')


class SetpointTrajectory:
    """A validated setpoint: knots in internal joint order, Hermite-sampled.

    :param times: Knot times from the trajectory start (s), strictly
        increasing, first 0.
    :param positions: Knot positions (m), one (rho1, rho2) per knot.
    :param velocities: Knot velocities (m/s), one pair per knot.
    :param start_time: Follower time (s) of time_from_start 0, or None for
        "on receipt".

    Build it with :func:`validate_setpoint`, which checks what this class assumes.
    """

    def __init__(self, times, positions, velocities, start_time=None):
        import numpy as np
        # Plain floats: sampling runs per control cycle, numpy scalars are slow.
        self.times = np.asarray(times, dtype=float).tolist()
        self.positions = [tuple(row) for row in np.asarray(positions, dtype=float).tolist()]
        self.velocities = [tuple(row) for row in np.asarray(velocities, dtype=float).tolist()]
        self.start_time = start_time
        self._segment = 0

    @property
    def duration(self) -> float:
        """time_from_start of the last knot (s)."""
        return self.times[-1]

    @property
    def final_position(self) -> tuple:
        return self.positions[-1]

    def sample(self, t: float):
        """Cubic Hermite (position and velocity continuous) at time ``t`` (s).

        :return: (positions (m), velocities (m/s), accelerations (m/s^2)),
            each a 2-tuple.  Before 0 the start knot's position and velocity;
            after the end the last knot, at rest.
        """
        times = self.times
        if t < 0.0:
            # Before the start: the start state (a replacement may start moving).
            return self.positions[0], self.velocities[0], (0.0, 0.0)
        if t >= times[-1]:
            return self.positions[-1], (0.0, 0.0), (0.0, 0.0)
        i = self._segment
        # Sampling moves forward almost always: try the cached segment first.
        if not (times[i] <= t < times[i + 1]):
            i = bisect.bisect_right(times, t) - 1
            self._segment = i
        t0 = times[i]
        h = times[i + 1] - t0
        s = (t - t0) / h
        s2 = s * s
        s3 = s2 * s
        h00 = 2.0 * s3 - 3.0 * s2 + 1.0
        h10 = s3 - 2.0 * s2 + s
        h01 = 3.0 * s2 - 2.0 * s3
        h11 = s3 - s2
        d00 = (6.0 * s2 - 6.0 * s) / h
        d10 = 3.0 * s2 - 4.0 * s + 1.0
        d01 = -d00
        d11 = 3.0 * s2 - 2.0 * s
        e00 = (12.0 * s - 6.0) / (h * h)
        e10 = (6.0 * s - 4.0) / h
        e01 = -e00
        e11 = (6.0 * s - 2.0) / h
        p0, p1 = self.positions[i], self.positions[i + 1]
        v0, v1 = self.velocities[i], self.velocities[i + 1]
        pos = (h00 * p0[0] + h10 * h * v0[0] + h01 * p1[0] + h11 * h * v1[0],
               h00 * p0[1] + h10 * h * v0[1] + h01 * p1[1] + h11 * h * v1[1])
        vel = (d00 * p0[0] + d10 * v0[0] + d01 * p1[0] + d11 * v1[0],
               d00 * p0[1] + d10 * v0[1] + d01 * p1[1] + d11 * v1[1])
        acc = (e00 * p0[0] + e10 * v0[0] + e01 * p1[0] + e11 * v1[0],
               e00 * p0[1] + e10 * v0[1] + e01 * p1[1] + e11 * v1[1])
        return pos, vel, acc


def _hermite_range(times, positions, velocities):
    """Per joint, (min, max) of the Hermite spline over all segments, and where."""
    import numpy as np
    t = np.asarray(times)
    p = np.asarray(positions)
    v = np.asarray(velocities)
    lows, highs = p.min(axis=0), p.max(axis=0)
    arg_low, arg_high = p.argmin(axis=0).astype(float), p.argmax(axis=0).astype(float)
    if len(t) < 2:
        return lows, highs, arg_low, arg_high
    h = np.diff(t)[:, None]
    p0, p1, m0, m1 = p[:-1], p[1:], v[:-1] * h, v[1:] * h
    # p(s) = p0 + m0 s + c2 s^2 + c3 s^3 on s in [0, 1].
    c2 = -3.0 * p0 - 2.0 * m0 + 3.0 * p1 - m1
    c3 = 2.0 * p0 + m0 - 2.0 * p1 + m1
    qa, qb, qc = 3.0 * c3, 2.0 * c2, m0
    with np.errstate(invalid='ignore', divide='ignore'):
        disc = qb * qb - 4.0 * qa * qc
        root = np.sqrt(np.where(disc >= 0.0, disc, np.nan))
        candidates = [(-qb + root) / (2.0 * qa), (-qb - root) / (2.0 * qa),
                      np.where(qa == 0.0, -qc / qb, np.nan)]
    for s in candidates:
        inside = (s > 0.0) & (s < 1.0)
        s = np.where(inside, s, 0.0)
        value = np.where(inside, p0 + s * (m0 + s * (c2 + s * c3)), np.nan)
        for j in range(2):
            column = value[:, j]
            if np.isfinite(column).any():
                k = int(np.nanargmin(column))
                if column[k] < lows[j]:
                    lows[j], arg_low[j] = column[k], k + s[k, j]
                k = int(np.nanargmax(column))
                if column[k] > highs[j]:
                    highs[j], arg_high[j] = column[k], k + s[k, j]
    return lows, highs, arg_low, arg_high


def validate_setpoint(config: FollowerConfig, names: Sequence[str], times: Sequence[float],
                      positions: Sequence[Sequence[float]],
                      velocities: Sequence[Sequence[float]], start_time=None):
    """Check a joint setpoint trajectory and put it in internal joint order.

    :param config: The follower configuration (names, range, limits).
    :param names: The message's joint names (matched by name, any order).
    :param times: time_from_start per point (s).
    :param positions: Per point, one position per name (m).
    :param velocities: Per point, one velocity per name (m/s).
    :param start_time: Follower time of time_from_start 0, or None (on receipt).
    :return: (SetpointTrajectory or None, Verdict).  Codes: JOINT_NAMES,
        NO_POINTS, POINT_LENGTH, NON_FINITE, FIRST_TIME_NOT_ZERO,
        TIME_NOT_INCREASING, OUTSIDE_JOINT_RANGE, NOT_AT_REST_AT_END.
        Velocities above the limits are accepted: the command keeps to the
        limits and the lag that causes is measured.
    """
    import numpy as np
    names = list(names)
    expected = list(config.joint_names)
    if len(names) != 2 or len(set(names)) != 2 or set(names) != set(expected):
        return None, Verdict('JOINT_NAMES', f'joint_names must be {expected} (any order), '
                                            f'got {names}')
    order = [names.index(name) for name in expected]
    n = len(times)
    if n == 0:
        return None, Verdict('NO_POINTS', 'points is empty: at least the start point is needed')
    if len(positions) != n or len(velocities) != n:
        return None, Verdict('POINT_LENGTH', f'{n} times but {len(positions)} positions and '
                                             f'{len(velocities)} velocities lists')
    arrays = []
    for field, rows in (('positions', positions), ('velocities', velocities)):
        flat = list(itertools.chain.from_iterable(rows))
        if len(flat) != 2 * n or any(len(row) != 2 for row in rows):
            i = next(i for i, row in enumerate(rows) if len(row) != 2)
            return None, Verdict('POINT_LENGTH', f'points[{i}].{field} has {len(rows[i])} '
                                                 f'values, needs one per joint (2)')
        arrays.append(np.array(flat, dtype=float).reshape(n, 2)[:, order])
    t = np.asarray(times, dtype=float)
    p, v = arrays
    for field, array in (('time_from_start', t), ('positions', p), ('velocities', v)):
        bad = ~np.isfinite(array)
        if bad.any():
            i = int(np.argwhere(bad)[0][0])
            return None, Verdict('NON_FINITE', f'points[{i}].{field} is NaN or infinite')
    if start_time is not None and not math.isfinite(start_time):
        return None, Verdict('NON_FINITE', 'header.stamp is not a finite time')
    if abs(t[0]) > 1e-9:
        return None, Verdict('FIRST_TIME_NOT_ZERO', f'points[0].time_from_start must be 0 '
                                                    f'(the start state), got {t[0]!r} s')
    steps = np.diff(t)
    if (steps <= 0.0).any():
        i = int(np.argmax(steps <= 0.0)) + 1
        return None, Verdict('TIME_NOT_INCREASING',
                             f'points[{i}].time_from_start {t[i]!r} s is not after '
                             f'points[{i - 1}] ({t[i - 1]!r} s): times must increase strictly')
    span = config.joint_range
    tol = SETPOINT_RANGE_TOLERANCE * span
    lows, highs, arg_low, arg_high = _hermite_range(t, p, v)
    for j in range(2):
        name = expected[j]
        for value, where, bad in ((lows[j], arg_low[j], lows[j] < -tol),
                                  (highs[j], arg_high[j], highs[j] > span + tol)):
            if bad:
                k = int(where)
                place = (f'points[{k}]' if where == k else
                         f'between points[{k}] and points[{k + 1}] (Hermite interpolation)')
                return None, Verdict('OUTSIDE_JOINT_RANGE',
                                     f'{name} = {value:.6g} m {place} is outside the joint '
                                     f'range [0, {span:.6g}] m')
    if np.abs(v[-1]).max() > AT_REST_VELOCITY:
        return None, Verdict('NOT_AT_REST_AT_END',
                             f'points[{n - 1}].velocities must be 0 (the trajectory ends at '
                             f'rest), got {v[-1].tolist()} m/s')
    return SetpointTrajectory(t, p, v, start_time), OK


def _segment_extrema(lo, hi, duration, p0, v0, a0, j0):
    """Widen (lo, hi) by a constant-jerk segment's end and interior extrema."""
    if duration <= 0.0:
        return lo, hi
    end = p0 + duration * (v0 + duration * (0.5 * a0 + duration * j0 / 6.0))
    lo, hi = min(lo, end), max(hi, end)
    roots = ()
    if j0 != 0.0:
        disc = a0 * a0 - 2.0 * j0 * v0
        if disc >= 0.0:
            sq = math.sqrt(disc)
            roots = ((-a0 + sq) / j0, (-a0 - sq) / j0)
    elif a0 != 0.0:
        roots = (-v0 / a0,)
    for r in roots:
        if 0.0 < r < duration:
            value = p0 + r * (v0 + r * (0.5 * a0 + r * j0 / 6.0))
            lo, hi = min(lo, value), max(hi, value)
    return lo, hi


def brake_extrema(trajectory: Trajectory):
    """Exact per-DoF (min, max) position of a single-section Ruckig trajectory.

    Computed from the profile phases (constant jerk each), including the
    brake pre-phases Ruckig adds when the start state exceeds the limits.
    """
    extrema = []
    for profile in trajectory.profiles[0]:
        p = profile.p
        lo = hi = p[0]
        brake = profile.brake
        if brake.duration > 0.0:
            bt, bp, bv, ba, bj = brake.t, brake.p, brake.v, brake.a, brake.j
            lo = hi = bp[0]
            for i in range(2):
                lo, hi = _segment_extrema(lo, hi, bt[i], bp[i], bv[i], ba[i], bj[i])
        t, v, a, j = profile.t, profile.v, profile.a, profile.j
        lo, hi = min(lo, p[0]), max(hi, p[0])
        for i in range(7):
            lo, hi = _segment_extrema(lo, hi, t[i], p[i], v[i], a[i], j[i])
        extrema.append((lo, hi))
    return extrema


def brake_distance_bound(velocity, acceleration, max_acceleration, max_jerk):
    """An upper bound (m) on how far a time-optimal brake to rest moves.

    The speed never exceeds v' = |v| + a^2 / (2 j) (the acceleration is
    first brought to zero at most), and the brake lasts at most
    |a| / j + v' / a_max + a_max / j (ramp a to zero, then a full
    deceleration with its jerk ramps); the distance is below their product.
    Used to skip the exact check far from the range ends.
    """
    peak = abs(velocity) + acceleration * acceleration / (2.0 * max_jerk)
    duration = (abs(acceleration) / max_jerk + peak / max_acceleration
                + max_acceleration / max_jerk)
    return peak * duration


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


@dataclasses.dataclass
class FollowerStatus:
    """A snapshot for ``trajectory_status``: level 0 OK / 1 WARN / 2 ERROR."""

    level: int
    message: str
    state: str
    values: list  # (key, value string) pairs


class TrajectoryFollower:
    """Setpoint trajectories in, a jerk-limited command stream out (see module doc).

    Call :meth:`feedback` for every measured sample, :meth:`tick` from the
    control timer, and :meth:`set_trajectory`, :meth:`stop`, :meth:`reset`
    on requests.  All take ``now`` (s) on one monotonic clock.
    """

    def __init__(self, config: FollowerConfig):
        self.config = config
        self._dt = config.control_period
        self._otg = Ruckig(2, self._dt)
        self._inp = InputParameter(2)
        self._out = OutputParameter(2)
        self._probe = InputParameter(2)
        self._probe.control_interface = ControlInterface.Velocity
        self._probe.synchronization = Synchronization.No
        self._probe.target_velocity = [0.0, 0.0]
        self._probe.target_acceleration = [0.0, 0.0]
        self._probe_trajectory = Trajectory(2)
        self._apply_limits(config.limits)
        self.state = 'idle'
        self._mode = None            # 'track' | 'brake' | 'hold'
        self._seeded = False
        self._origin = None          # follower time of cycle 0
        self._cycle = 0
        self._last_tick = None
        self._setpoint: Optional[SetpointTrajectory] = None
        self._lookahead = config.lookahead   # in use (s), adapted
        self._aim = 0.0
        self._history = collections.deque(maxlen=HISTORY_LENGTH)
        self._history_first = 0
        # Feedback.
        self._measured = None        # (positions, velocities)
        self._feedback_time = None   # receipt time of the last fresh sample
        self._feedback_wait = 0.0    # s this process ran since then (the watchdog)
        self._feedback_stamp = None
        self.feedback_count = 0
        # Fault bookkeeping.
        self.fault_code = ''
        self.last_fault = ''
        # Measures.
        self.following_error = 0.0
        self.following_error_max = 0.0
        self.tracking_lag = 0.0
        self.tracking_lag_max = 0.0
        self.tracking_deviation = 0.0
        self.tracking_deviation_max = 0.0
        self.contour_error = 0.0
        self.contour_error_max = 0.0
        self.progress = 0.0
        self._progress_time = 0.0    # setpoint time the command has reached (s)
        # Counters.
        self.setpoints_received = 0
        self.setpoints_accepted = 0
        self.setpoints_refused = 0
        self.last_refusal = ''
        self.catch_up_cycles = 0
        self.last_tick_cycles = 0
        self.last_tick_commands: List[Command] = []
        self.skipped_time = 0.0
        self.ruckig_errors = 0
        self.ruckig_recoveries = 0
        self.last_ruckig_error = ''
        self._changed = True

    # ----------------------------------------------------------- settings
    def _apply_limits(self, limits: JointLimits):
        for target in (self._inp, self._probe):
            target.max_velocity = list(limits.max_velocity)
            target.max_acceleration = list(limits.max_acceleration)
            target.max_jerk = list(limits.max_jerk)

    @property
    def origin(self) -> float:
        """Follower time of control cycle 0 (s); 0.0 before the first command."""
        return 0.0 if self._origin is None else self._origin

    def at_rest(self) -> bool:
        """True when the command is not moving (idle, holding, or a settled fault)."""
        return self._mode in (None, 'hold')

    def set_limits(self, limits: JointLimits) -> Verdict:
        """New per-slider limits; only while the command is at rest."""
        if not self.at_rest():
            return Verdict('MOVING', f'limits can change only while the sliders are at rest '
                                     f'(state {self.state})')
        self.config = dataclasses.replace(self.config, limits=limits)
        self._apply_limits(limits)
        return OK

    def set_options(self, **changes) -> Verdict:
        """Change lookahead, max_lookahead, feedback_timeout, max_following_error or
        joint_range_tolerance (validated as in FollowerConfig)."""
        allowed = {'lookahead', 'max_lookahead', 'feedback_timeout', 'max_following_error',
                   'joint_range_tolerance'}
        unknown = set(changes) - allowed
        if unknown:
            return Verdict('UNKNOWN_OPTION', f'cannot change {sorted(unknown)} at run time')
        try:
            self.config = dataclasses.replace(self.config, **changes)
        except ValueError as error:
            return Verdict('OUT_OF_RANGE', str(error))
        return OK

    # ----------------------------------------------------------- requests
    def set_trajectory(self, setpoint: SetpointTrajectory, now: float) -> Verdict:
        """Follow ``setpoint`` from now (or its start time), blending from the command."""
        self.setpoints_received += 1
        verdict = self._may_accept()
        if verdict.ok:
            start = setpoint.start_time
            # A start in the past (stamped by the sender, delivered later) starts now.
            setpoint.start_time = now if start is None or start < now else start
            self._setpoint = setpoint
            self._lookahead = self.config.lookahead
            self._progress_time = 0.0
            self.progress = 0.0
            self.tracking_lag_max = self.tracking_deviation_max = self.contour_error_max = 0.0
            self.following_error_max = self.following_error
            self._set_state('moving')
            self._mode = 'track'
            self.setpoints_accepted += 1
        else:
            self.refuse(verdict)
        return verdict

    def submit(self, now: float, names, times, positions, velocities,
               start_time: Optional[float] = None) -> Verdict:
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

    def refuse(self, verdict: Verdict) -> None:
        """Count a refused setpoint and keep why."""
        self.setpoints_refused += 1
        self.last_refusal = f'{verdict.code}: {verdict.reason}'
        self._changed = True

    def _may_accept(self) -> Verdict:
        if not self._seeded:
            return Verdict('NO_FEEDBACK', 'no joint_states received yet: the start state '
                                          'is unknown')
        if self.state == 'fault':
            return Verdict('FAULT', f'in fault ({self.last_fault}); call ~/reset once the '
                                    f'cause is gone')
        if self.state in ('stopping', 'holding'):
            return Verdict('STOPPED', f'{self.state} after ~/stop; call ~/reset to accept '
                                      f'setpoints again')
        return OK

    def stop(self, now: float) -> Verdict:
        """Jerk-limited stop, then hold; setpoints are refused until :meth:`reset`."""
        if self.state == 'fault':
            return Verdict('FAULT', f'already stopped by a fault ({self.last_fault})')
        if self.state in ('stopping', 'holding'):
            return Verdict('OK', f'already {self.state}')
        self._setpoint = None
        if self._mode in ('track', 'brake'):
            self._enter_brake()
            self._set_state('stopping')
            return Verdict('OK', 'stopping')
        self._set_state('holding')
        return Verdict('OK', 'holding')

    def reset(self, now: float) -> Verdict:
        """Leave holding or fault (once the cause is gone) for idle."""
        if self.state in ('idle', 'moving'):
            return Verdict('OK', f'nothing to reset (state {self.state})')
        if self.state == 'stopping':
            return Verdict('STILL_STOPPING', 'still braking; reset once holding')
        if self.state == 'holding':
            self._set_state('idle')
            return Verdict('OK', 'idle')
        # Fault.
        if not self.at_rest():
            return Verdict('STILL_STOPPING', 'the fault brake is still running')
        if not self._feedback_fresh(now):
            return Verdict('FEEDBACK_TIMEOUT',
                           f'no fresh joint_states for {self.feedback_age(now):.3f} s '
                           f'(feedback_timeout {self.config.feedback_timeout} s)')
        positions, velocities = self._measured
        verdict = self._check_in_range(positions)
        if not verdict.ok:
            return verdict
        # Axes may have moved while faulted (a following-error fault means
        # they were not where commanded): start again from where they are.
        verdict = self._seed(positions, velocities)
        if not verdict.ok:
            self._fault(verdict.code, verdict.reason)
            return verdict
        self.following_error = 0.0
        self.fault_code = ''
        self._set_state('idle')
        return Verdict('OK', 'idle')

    # ----------------------------------------------------------- feedback
    def feedback(self, now: float, names: Sequence[str], positions: Sequence[float],
                 velocities: Sequence[float] = (), stamp: Optional[float] = None) -> Verdict:
        """A measured sample (matched by name); checks the following error.

        :param now: Receipt time (s).
        :param stamp: Measurement time (s, follower clock), or None; a stamp
            that does not advance makes the sample stale (frozen feedback).
        """
        names = list(names)
        if len(positions) != len(names) or len(velocities) not in (0, len(names)):
            return Verdict('POINT_LENGTH', f'{len(names)} names, {len(positions)} positions, '
                                           f'{len(velocities)} velocities')
        try:
            index = [names.index(name) for name in self.config.joint_names]
        except ValueError:
            return Verdict('JOINT_NAMES', f'joint_states must name '
                                          f'{list(self.config.joint_names)}, got {names}')
        pos = (float(positions[index[0]]), float(positions[index[1]]))
        vel = ((float(velocities[index[0]]), float(velocities[index[1]]))
               if len(velocities) else (0.0, 0.0))
        if not all(math.isfinite(x) for x in pos + vel):
            return Verdict('NON_FINITE', f'joint_states has NaN or infinite values {pos} {vel}')
        if stamp is not None and self._feedback_stamp is not None and \
                stamp <= self._feedback_stamp:
            return Verdict('STALE', f'stamp {stamp!r} s does not advance')
        self._feedback_stamp = stamp
        self._measured = (pos, vel)
        self._feedback_time = now
        self._feedback_wait = 0.0
        self.feedback_count += 1
        if not self._seeded:
            verdict = self._seed(pos, vel)
            if not verdict.ok:
                self._fault(verdict.code, verdict.reason)
            self._changed = True
            return OK
        command = self._command_at(stamp if stamp is not None else now, now)
        if command is not None:
            error = max(abs(pos[0] - command[0]), abs(pos[1] - command[1]))
            self.following_error = error
            if error > self.following_error_max:
                self.following_error_max = error
            if error > self.config.max_following_error and self.state != 'fault':
                j = 0 if abs(pos[0] - command[0]) >= abs(pos[1] - command[1]) else 1
                self._fault('FOLLOWING_ERROR',
                            f'following error of {self.config.joint_names[j]} '
                            f'{pos[j] - command[j]:+.6f} m exceeds max_following_error '
                            f'{self.config.max_following_error} m')
        return OK

    def _command_at(self, when: float, now: float):
        """Commanded positions at follower time ``when`` (s), from the history.

        Interpolated linearly between the two cycles around ``when``: the
        axes sample on their own clock, and the nearest cycle alone would be
        up to half a period off, i.e. v dt / 2 of false following error.
        """
        history = self._history
        if not history:
            return None
        if not (now - HISTORY_LENGTH * self._dt <= when <= now + STAMP_FUTURE_TOLERANCE):
            when = now  # a stamp on another clock: compare with the newest command
        index = (when - self._origin) / self._dt - self._history_first
        last = len(history) - 1
        if index <= 0.0:
            return history[0]
        if index >= last:
            # The axes sampled after the newest command (their clock runs
            # ahead of this loop's phase by up to a period): it, moved on
            # at its velocity, as the drives interpolate it.
            ahead = min((index - last) * self._dt, self._dt + STAMP_FUTURE_TOLERANCE)
            p0, p1 = history[last]
            v0, v1 = self._inp.current_velocity
            return (p0 + v0 * ahead, p1 + v1 * ahead)
        i = int(index)
        fraction = index - i
        (a0, a1), (b0, b1) = history[i], history[i + 1]
        return (a0 + fraction * (b0 - a0), a1 + fraction * (b1 - a1))

    def feedback_age(self, now: float) -> float:
        """Seconds since the last fresh feedback sample (inf if none)."""
        return math.inf if self._feedback_time is None else now - self._feedback_time

    def _feedback_fresh(self, now: float) -> bool:
        return self.feedback_age(now) <= self.config.feedback_timeout

    def _check_in_range(self, positions) -> Verdict:
        span, tol = self.config.joint_range, self.config.joint_range_tolerance
        for j, value in enumerate(positions):
            if not -tol <= value <= span + tol:
                return Verdict('OUTSIDE_JOINT_RANGE',
                               f'measured {self.config.joint_names[j]} = {value:.6g} m is outside '
                               f'the joint range [0, {span:.6g}] m (tolerance {tol:g} m)')
        return OK

    def _seed(self, positions, velocities) -> Verdict:
        """Start commanding from a measured state (m, m/s); brake if it moves.

        :return: OK, or FEEDBACK_OUT_OF_RANGE / JOINT_RANGE when the axes are
            outside the range or cannot stop inside it.
        """
        limits = self.config.limits
        inp = self._inp
        inp.current_position = list(positions)
        inp.current_velocity = [max(-v_max, min(v_max, v))
                                for v, v_max in zip(velocities, limits.max_velocity)]
        inp.current_acceleration = [0.0, 0.0]
        # A jump of the command to where the axes are: old history is void.
        self._history.clear()
        self._history_first = self._cycle + 1
        self._seeded = True
        if any(inp.current_velocity):
            self._enter_brake()
        else:
            self._enter_hold()
        verdict = self._check_in_range(positions)
        if not verdict.ok:
            return Verdict('FEEDBACK_OUT_OF_RANGE', verdict.reason)
        return self._check_brake_envelope(inp.current_position, inp.current_velocity,
                                          inp.current_acceleration, 'the measured state')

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
        if not self._seeded:
            self._last_tick = now
            return None
        previous_tick, self._last_tick = self._last_tick, now
        if self._origin is None:
            self._origin = now - self._dt * (self._cycle + 1)
        due = int(math.floor((now - self._origin) / self._dt + 0.5))
        cycles = due - self._cycle
        if cycles <= 0:
            return None
        limit = max(1, int(round(MAX_CATCH_UP_TIME / self._dt)))
        if cycles > limit:
            # A very long stall of the caller: pause.  The setpoint's clock
            # pauses too, so the stall delays the motion rather than making
            # it lag.
            skipped = (cycles - limit) * self._dt
            self._origin += skipped
            self.skipped_time += skipped
            if self._setpoint is not None:
                self._setpoint.start_time += skipped
            # Stamps before the stall no longer map onto cycles.
            self._history.clear()
            self._history_first = self._cycle + 1
            cycles = limit
        self.catch_up_cycles += cycles - 1
        self.last_tick_cycles = cycles
        # The watchdog counts only time during which this process ran: after
        # a stall of our own (often the whole machine's, the axes' process
        # stalled too) the feedback may be queued unread, so a late tick
        # adds at most WATCHDOG_MAX_GAP to the wait.
        if previous_tick is not None:
            # From the sample's receipt when it came since the last tick, so
            # that the wait is not counted from before it.
            since = previous_tick if self._feedback_time is None else \
                max(previous_tick, self._feedback_time)
            self._feedback_wait += min(max(now - since, 0.0), WATCHDOG_MAX_GAP)
        if self.state != 'fault' and self._feedback_wait > self.config.feedback_timeout:
            self._fault('FEEDBACK_TIMEOUT',
                        f'no fresh joint_states for {self.feedback_age(now):.3f} s '
                        f'(feedback_timeout {self.config.feedback_timeout} s)')
        commands = self.last_tick_commands
        for _ in range(cycles):
            self._run_cycle()
            state = self._inp
            commands.append(Command(self._cycle, self._origin + self._cycle * self._dt,
                                    tuple(state.current_position),
                                    tuple(state.current_velocity),
                                    tuple(state.current_acceleration)))
        return commands[-1]

    def _run_cycle(self):
        # The current state is the command for cycle k (time t - dt); this
        # update produces cycle k + 1, for time t.
        t = self._origin + (self._cycle + 1) * self._dt
        result = self._safe_update(t - self._dt)
        if result is not None:
            self._out.pass_to_input(self._inp)
        self._cycle += 1
        position = self._inp.current_position
        if len(self._history) == self._history.maxlen:
            self._history_first += 1
        self._history.append((position[0], position[1]))
        if self._mode == 'track':
            self._measure(t)
            if result == Result.Finished and \
                    t - self._setpoint.start_time >= self._setpoint.duration:
                self.progress = 1.0
                self.tracking_lag = self.tracking_deviation = self.contour_error = 0.0
                self._setpoint = None
                self._enter_hold()
                self._set_state('idle')
        elif self._mode == 'brake' and result == Result.Finished:
            self._enter_hold()
            if self.state == 'stopping':
                self._set_state('holding')
            else:
                self._changed = True

    def _safe_update(self, t: float):
        """One Ruckig update from the state at time ``t``; errors become faults.

        :return: The Ruckig Result, or None if no update could be made (the
            command is then frozen where it is).
        """
        try:
            if self._mode == 'track':
                self._set_tracking_target(t)
                try:
                    result = self._update()
                    self._adapt_lookahead()
                except (RuckigError, ValueError) as error:
                    # This build's step 2 (time synchronisation) fails now and
                    # then on ordinary inputs near rest; the per-slider
                    # time-optimal plan (step 1 only) is a safe second try.
                    self.ruckig_recoveries += 1
                    self.last_ruckig_error = ' '.join(str(error).split())[:600]
                    self._inp.synchronization = Synchronization.No
                    self._inp.minimum_duration = None
                    result = self._update()
                    self._inp.synchronization = Synchronization.Time
            else:
                result = self._update()
            if self._mode == 'track':
                out = self._out
                verdict = self._check_brake_envelope(out.new_position, out.new_velocity,
                                                     out.new_acceleration)
                if not verdict.ok:
                    # Discard this cycle's state: brake from the previous
                    # one, whose brake was checked a cycle ago.
                    self._fault('JOINT_RANGE', verdict.reason)
                    result = self._update()
            return result
        except (RuckigError, ValueError) as error:
            self.ruckig_errors += 1
            reason = ' '.join(str(error).split())[:300]
            if self._mode != 'brake':
                self._fault('RUCKIG_ERROR', reason)
                try:
                    return self._update()
                except (RuckigError, ValueError) as second:
                    reason = f'{reason}; brake failed: {" ".join(str(second).split())[:200]}'
            # The brake starts from the last good state, so it should not
            # fail; if it does, stop the command where it is (the only step
            # that may break the limits, and the last resort).
            self._fault('RUCKIG_ERROR', f'{reason}; command frozen')
            inp = self._inp
            inp.current_velocity = [0.0, 0.0]
            inp.current_acceleration = [0.0, 0.0]
            self._enter_hold()
            return None

    def _update(self):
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

    def _set_tracking_target(self, t: float):
        """Target for the plan that starts from the current state, at time ``t``."""
        setpoint = self._setpoint
        lookahead = self._lookahead
        elapsed = t - setpoint.start_time
        # Aim at the setpoint lookahead ahead, and arrive no earlier than its
        # time; near the end, at the last knot exactly at the end.
        aim = min(max(elapsed + lookahead, 0.0), setpoint.duration)
        self._aim = aim
        position, velocity, acceleration = setpoint.sample(aim)
        limits = self.config.limits
        target_velocity, target_acceleration = [], []
        for j in range(2):
            v, a = _reachable_target(velocity[j], acceleration[j], limits.max_velocity[j],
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

    def _adapt_lookahead(self):
        """Aim further ahead while the setpoint cannot be reached in time.

        A plan that takes longer than asked means the setpoint outruns the
        limits here; aiming at where it will be when the command can get
        there (an intercept, up to max_lookahead) keeps Ruckig from the
        run-ups and loops it plans towards an unreachable moving state.  The
        lookahead relaxes back with a LOOKAHEAD_RELAX time constant.
        """
        inp = self._inp
        duration = self._out.trajectory.duration
        requested = inp.minimum_duration or 0.0
        setpoint = self._setpoint
        ending = self._aim >= setpoint.duration
        if not ending and duration > requested * 1.02 + self._dt:
            self._lookahead = min(self.config.max_lookahead, max(self._lookahead, duration))
        else:
            relaxed = self._lookahead * (1.0 - self._dt / LOOKAHEAD_RELAX)
            self._lookahead = max(self.config.lookahead, relaxed)

    def _check_brake_envelope(self, position, velocity, acceleration,
                              what: str = 'the next command') -> Verdict:
        """OK if the jerk-limited brake from this state stays in the joint range."""
        span = self.config.joint_range
        limits = self.config.limits
        for j in range(2):
            reach = brake_distance_bound(velocity[j], acceleration[j],
                                         limits.max_acceleration[j], limits.max_jerk[j])
            if not reach < position[j] < span - reach:
                break
        else:
            return OK  # far from both ends: no brake can get there
        probe = self._probe
        probe.current_position = position
        probe.current_velocity = velocity
        probe.current_acceleration = acceleration
        self._otg.calculate(probe, self._probe_trajectory)
        span, tol = self.config.joint_range, self.config.joint_range_tolerance
        for j, (lo, hi) in enumerate(brake_extrema(self._probe_trajectory)):
            if lo < -tol or hi > span + tol:
                value = lo if lo < -tol else hi
                return Verdict('JOINT_RANGE',
                               f'{self.config.joint_names[j]} could not stop inside the joint '
                               f'range: a brake from {what} reaches {value:.6g} m, '
                               f'range [0, {span:.6g}] m (tolerance {tol:g} m)')
        return OK

    def _enter_brake(self):
        inp = self._inp
        inp.control_interface = ControlInterface.Velocity
        inp.synchronization = Synchronization.No
        inp.minimum_duration = None
        inp.target_velocity = [0.0, 0.0]
        inp.target_acceleration = [0.0, 0.0]
        self._mode = 'brake'

    def _enter_hold(self):
        inp = self._inp
        inp.control_interface = ControlInterface.Position
        inp.synchronization = Synchronization.Time
        inp.minimum_duration = None
        inp.target_position = list(inp.current_position)
        inp.target_velocity = [0.0, 0.0]
        inp.target_acceleration = [0.0, 0.0]
        if any(abs(x) > AT_REST_VELOCITY for x in inp.current_velocity) or \
                any(abs(x) > AT_REST_ACCELERATION for x in inp.current_acceleration):
            # Not at rest (brake not finished): brake instead.
            self._enter_brake()
            return
        # A finished profile leaves round-off (~1e-17) in v and a: snap to rest.
        inp.current_velocity = [0.0, 0.0]
        inp.current_acceleration = [0.0, 0.0]
        self._mode = 'hold'

    def _fault(self, code: str, reason: str):
        self.fault_code = code
        self.last_fault = f'{code}: {reason}'
        self._setpoint = None
        if self._mode == 'track' or (self._mode == 'brake'):
            self._enter_brake()
        elif self._mode is None:
            self._mode = 'hold'
        self._set_state('fault')

    def _set_state(self, state: str):
        if state != self.state:
            self.state = state
        self._changed = True

    # ----------------------------------------------------------- measures
    def _measure(self, t: float):
        """Tracking lag, progress and the Cartesian deviations at command time t."""
        setpoint = self._setpoint
        command = self._inp.current_position
        elapsed = min(t - setpoint.start_time, setpoint.duration)
        # Progress: the setpoint time whose position best matches the
        # command, never going back; Gauss-Newton from the previous match one
        # cycle on and, if that did not advance (a crawling or stationary
        # stretch gives no gradient), also from "on time", keeping the later
        # one on ties (offsets below MATCH_RESOLUTION would read as large
        # lags where the setpoint crawls).
        low, high = self._progress_time, max(elapsed, 0.0)
        sigma, matched = self._match(setpoint, command, min(low + self._dt, high), low, high)
        if sigma < min(low + 0.5 * self._dt, high):
            best = math.hypot(command[0] - matched[0], command[1] - matched[1])
            candidate, position = self._match(setpoint, command, high, low, high)
            distance = math.hypot(command[0] - position[0], command[1] - position[1])
            if distance <= best + MATCH_RESOLUTION:
                sigma, matched = candidate, position
        self._progress_time = sigma
        duration = setpoint.duration
        self.progress = sigma / duration if duration > 0.0 else 1.0
        self.tracking_lag = max(elapsed - sigma, 0.0) if elapsed >= 0.0 else 0.0
        self.tracking_lag_max = max(self.tracking_lag_max, self.tracking_lag)
        geometry = self.config.geometry
        if geometry is None:
            self.tracking_deviation = self.contour_error = math.nan
            return
        now_pos, _, _ = setpoint.sample(max(elapsed, 0.0))
        tool = _tool_point(geometry, command[0], command[1])
        reference = _tool_point(geometry, now_pos[0], now_pos[1])
        contour = _tool_point(geometry, matched[0], matched[1])
        self.tracking_deviation = math.hypot(tool[0] - reference[0], tool[1] - reference[1])
        self.contour_error = math.hypot(tool[0] - contour[0], tool[1] - contour[1])
        self.tracking_deviation_max = max(self.tracking_deviation_max, self.tracking_deviation)
        self.contour_error_max = max(self.contour_error_max, self.contour_error)

    @staticmethod
    def _match(setpoint, command, sigma, low, high):
        """Gauss-Newton for the setpoint time in [low, high] nearest ``command``."""
        for _ in range(3):
            position, velocity, _ = setpoint.sample(sigma)
            speed_sq = velocity[0] * velocity[0] + velocity[1] * velocity[1]
            if speed_sq < 1e-18:
                return sigma, position
            step = ((command[0] - position[0]) * velocity[0]
                    + (command[1] - position[1]) * velocity[1]) / speed_sq
            previous, sigma = sigma, min(max(sigma + step, low), high)
            if abs(sigma - previous) < 1e-7:  # s: converged (or clamped)
                break
        position, _, _ = setpoint.sample(sigma)
        return sigma, position

    # ----------------------------------------------------------- status
    def take_changed(self) -> bool:
        """True once after every state change or event (for on-change publishing)."""
        changed, self._changed = self._changed, False
        return changed

    def command(self) -> Optional[tuple]:
        """Current commanded (positions, velocities, accelerations), or None."""
        if not self._seeded:
            return None
        inp = self._inp
        return (tuple(inp.current_position), tuple(inp.current_velocity),
                tuple(inp.current_acceleration))

    def status(self, now: float) -> FollowerStatus:
        """Snapshot for trajectory_status (values: snake_case keys, plain strings)."""
        if not self._seeded:
            level, message = 0, 'waiting for joint_states'
        elif self.state == 'fault':
            level, message = 2, self.last_fault
        elif self.state == 'moving':
            level, message = 0, f'moving, {100.0 * self.progress:.1f} %'
        elif self.state == 'stopping':
            level, message = 0, 'stopping (~/stop)'
        elif self.state == 'holding':
            level, message = 0, 'holding after ~/stop; ~/reset to accept setpoints'
        else:
            level, message = 0, 'idle'
        command = self.command()
        values = [
            ('state', self.state),
            ('progress', float(self.progress)),
            ('following_error', float(self.following_error)),
            ('following_error_max', float(self.following_error_max)),
            ('tracking_lag', float(self.tracking_lag)),
            ('tracking_lag_max', float(self.tracking_lag_max)),
            ('tracking_deviation', float(self.tracking_deviation)),
            ('tracking_deviation_max', float(self.tracking_deviation_max)),
            ('contour_error', float(self.contour_error)),
            ('contour_error_max', float(self.contour_error_max)),
            ('last_fault', self.last_fault),
            ('fault_code', self.fault_code),
            ('feedback_ok', bool(self._seeded and self._feedback_fresh(now))),
            ('feedback_age', float(self.feedback_age(now))),
            ('setpoints_received', self.setpoints_received),
            ('setpoints_accepted', self.setpoints_accepted),
            ('setpoints_refused', self.setpoints_refused),
            ('last_refusal', self.last_refusal),
            ('lookahead_in_use', float(self._lookahead)),
            ('trajectory_duration', float(self._setpoint.duration) if self._setpoint else 0.0),
            ('command_position', 'none' if command is None else
             ' '.join(repr(float(x)) for x in command[0])),
            ('command_velocity', 'none' if command is None else
             ' '.join(repr(float(x)) for x in command[1])),
            ('cycles', self._cycle),
            ('catch_up_cycles', self.catch_up_cycles),
            ('skipped_time', float(self.skipped_time)),
            ('ruckig_errors', self.ruckig_errors),
            ('ruckig_recoveries', self.ruckig_recoveries),
            ('last_ruckig_error', self.last_ruckig_error),
        ]
        return FollowerStatus(level, message, self.state,
                              [(key, format_value(value)) for key, value in values])


def _reachable_target(velocity, acceleration, max_velocity, max_acceleration, max_jerk):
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


def _tool_point(geometry, rho1: float, rho2: float):
    """Direct kinematics for one configuration (scalar; see kinematics.direct_kinematics)."""
    c1, s1 = math.cos(geometry.alpha1), math.sin(geometry.alpha1)
    c2, s2 = math.cos(geometry.alpha2), math.sin(geometry.alpha2)
    cx, cy = rho1 * c1, rho1 * s1
    dx, dy = geometry.base_length + rho2 * c2, rho2 * s2
    ex, ey = dx - cx, dy - cy
    dist = math.hypot(ex, ey)
    half_sq = geometry.strut_length ** 2 - 0.25 * dist * dist
    if not (half_sq >= 0.0 and dist > 0.0):
        return (math.nan, math.nan)
    scale = geometry.assembly_mode * math.sqrt(half_sq) / dist
    return (0.5 * (cx + dx) - scale * ey, 0.5 * (cy + dy) + scale * ex)
