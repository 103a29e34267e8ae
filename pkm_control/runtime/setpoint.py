"""Setpoint trajectories: knots checked once, then sampled every control cycle.

No ROS.  A setpoint is a joint trajectory of knots (time, position,
velocity and acceleration per slider) that the follower interpolates with
the quintic Hermite curve of :mod:`pkm_control.interpolation` (C2), the
curve the guard places its setpoints for.  A setpoint without
accelerations (an empty ``accelerations`` in every point, as a hand-made
JointTrajectory may be) is interpolated as a cubic Hermite of positions
and velocities (C1, as ros2_control's joint_trajectory_controller does
then): its acceleration jumps at the knots.  :func:`validate_setpoint`
refuses what the follower cannot follow safely, with a
:class:`~pkm_control.runtime.codes.FollowerCode`
and a reason naming the point.
"""

from __future__ import annotations

import bisect
import functools
import itertools
import math
from typing import Sequence

import numpy as np

from pkm_control.interpolation import (RANGE_SLACK, bernstein_coefficients, cubic_coefficients,
                                       derivative_coefficients, hermite_extrema, hermite_point,
                                       quintic_coefficients, quintic_extrema, quintic_point)
from pkm_control.outcome import OK, CommonCode, Outcome
from pkm_control.runtime.codes import FollowerCode
from pkm_control.runtime.config import FollowerConfig
from pkm_control.runtime.kernels import polynomial_range

__all__ = ['SetpointTrajectory', 'validate_setpoint', 'SETPOINT_RANGE_TOLERANCE',
           'AT_REST_VELOCITY', 'START_TIME_TOLERANCE']

# Setpoint knots and Hermite segments may touch the range ends up to this
# round-off (relative to Drho), like kinematics.JOINT_RANGE_TOLERANCE.
SETPOINT_RANGE_TOLERANCE = 1e-9
# Speeds (m/s) and accelerations (m/s^2) below this count as at rest.
AT_REST_VELOCITY = 1e-9
# A first time_from_start (s) within this of 0 starts a new motion; after it, a continuation.
START_TIME_TOLERANCE = 1e-9


class SetpointTrajectory:
    """A validated setpoint: knots in internal joint order, quintic (or cubic) Hermite.

    :param times: Knot times (s): the motion's path time, strictly
        increasing; first 0 for a new motion, the path time it continues
        from for a continuation window (then the knots before the one
        played may have been dropped, see :meth:`append`).
    :param positions: Knot positions (m), one row per knot: (rho1, rho2)
        or (rho1, rho2, z), in the config's joint order.
    :param velocities: Knot velocities (m/s), one row per knot.
    :param start_time: Follower time (s) of time_from_start 0, or None for
        "on receipt".
    :param accelerations: Knot accelerations (m/s^2), one row per knot, or
        None: then the cubic Hermite of positions and velocities.
    :param coefficients: The segments' :meth:`coefficients`, if the caller
        has computed them from these knots (:func:`validate_setpoint` has).

    Build it with :func:`validate_setpoint`, which checks what this class assumes.
    """

    def __init__(self, times, positions, velocities, start_time=None, accelerations=None,
                 coefficients=None):
        # Plain floats: sampling runs per control cycle, numpy scalars are slow.
        self.times = np.asarray(times, dtype=float).tolist()
        self.positions = [tuple(row) for row in np.asarray(positions, dtype=float).tolist()]
        self.velocities = [tuple(row) for row in np.asarray(velocities, dtype=float).tolist()]
        self.accelerations = (None if accelerations is None else
                              [tuple(row) for row in
                               np.asarray(accelerations, dtype=float).tolist()])
        self.start_time = start_time
        self.joint_count = len(self.positions[0]) if self.positions else 2
        self._rest = (0.0,) * self.joint_count
        self._segment = 0
        self._peaks = None
        self._coefficients = coefficients
        self._rest_times = None  # knot times at rest, found when first asked

    def last_rest(self, t: float):
        """Time (s) of the last knot after ``t`` and before the end at rest (v = a = 0), or None.

        Where the setpoint itself is at rest (an exact stop), playback may
        pause for free: every joint's velocity and acceleration are 0 there
        whatever the feed scale.
        """
        rests = self._rests()
        return rests[-1] if rests and rests[-1] > t else None

    def next_rest(self, t: float):
        """Time (s) of the first knot after ``t`` and before the end at rest, or None."""
        rests = self._rests()
        k = bisect.bisect_right(rests, t)
        return rests[k] if k < len(rests) else None

    def _rests(self) -> list:
        """The times (s) of the knots at rest but the last, ascending."""
        if self._rest_times is None:
            rest = AT_REST_VELOCITY
            acc = self.accelerations if self.accelerations else [self._rest] * len(self.times)
            self._rest_times = [self.times[k] for k in range(len(self.times) - 1)
                                if max(map(abs, self.velocities[k] + acc[k])) <= rest]
        return self._rest_times

    @property
    def is_open(self) -> bool:
        """True if the last knot is moving (velocity or acceleration not 0): a window."""
        end_acc = self.accelerations[-1] if self.accelerations else self._rest
        return max(map(abs, self.velocities[-1] + end_acc)) > AT_REST_VELOCITY

    @property
    def continuation(self) -> bool:
        """True if the first knot is after path time 0: it continues the motion played."""
        return self.times[0] > START_TIME_TOLERANCE

    def append(self, window: 'SetpointTrajectory', keep_from: float) -> None:
        """Append ``window`` (which starts at this one's last knot), dropping knots played.

        The segments that end at or before path time ``keep_from`` (s) are
        dropped, so the knots kept are those not yet played plus the window:
        memory and the cost of an append stay bounded by what is received
        ahead, whatever the motion's length.  The segment peaks follow.
        """
        k = min(max(bisect.bisect_right(self.times, keep_from) - 1, 0), len(self.times) - 1)
        peaks = (self.segment_peaks()[:, k:] if len(self.times) > 1
                 else np.zeros((3, 0, self.joint_count)))
        self.times = self.times[k:] + window.times[1:]
        self.positions = self.positions[k:] + window.positions[1:]
        self.velocities = self.velocities[k:] + window.velocities[1:]
        self.accelerations = self.accelerations[k:] + window.accelerations[1:]
        self._peaks = np.concatenate([peaks, window.segment_peaks()], axis=1)
        self._coefficients = None
        self._segment = 0
        self._rest_times = None

    @property
    def quintic(self) -> bool:
        """True if interpolated C2 (accelerations given), False for the cubic."""
        return self.accelerations is not None

    @property
    def duration(self) -> float:
        """time_from_start of the last knot (s)."""
        return self.times[-1]

    @property
    def final_position(self) -> tuple:
        """The last knot's positions (m)."""
        return self.positions[-1]

    def sample(self, t: float):
        """The interpolation at time ``t`` (s): quintic Hermite, or cubic without accelerations.

        :return: (positions (m), velocities (m/s), accelerations (m/s^2)),
            each a tuple of one value per joint.  Before the first knot its position, velocity and
            acceleration (0 for a cubic); after the end the last knot, at rest.
        """
        times = self.times
        if t < times[0]:
            # Before the start: the start state (a replacement may start moving).
            start_acc = self.accelerations[0] if self.accelerations else self._rest
            return self.positions[0], self.velocities[0], start_acc
        if t >= times[-1]:
            return self.positions[-1], self._rest, self._rest
        i = self._segment
        # Sampling moves forward almost always: try the cached segment first.
        if not (times[i] <= t < times[i + 1]):
            i = bisect.bisect_right(times, t) - 1
            self._segment = i
        t0 = times[i]
        h = times[i + 1] - t0
        if self.accelerations is not None:
            return quintic_point((t - t0) / h, h, self.positions[i], self.positions[i + 1],
                                 self.velocities[i], self.velocities[i + 1],
                                 self.accelerations[i], self.accelerations[i + 1])
        return hermite_point((t - t0) / h, h, self.positions[i], self.positions[i + 1],
                             self.velocities[i], self.velocities[i + 1])

    def position(self, t: float) -> tuple:
        """Positions (m) at time ``t`` (s), as :meth:`sample`."""
        return self.sample(t)[0]

    def velocity(self, t: float) -> tuple:
        """Velocities (m/s) at time ``t`` (s), as :meth:`sample`."""
        return self.sample(t)[1]

    def acceleration(self, t: float) -> tuple:
        """Accelerations (m/s^2) at time ``t`` (s), as :meth:`sample`."""
        return self.sample(t)[2]

    def coefficients(self) -> np.ndarray:
        """(6, M, n) power-basis coefficients of the M segments in their fraction f (m).

        :func:`~pkm_control.interpolation.quintic_coefficients`, or
        :func:`~pkm_control.interpolation.cubic_coefficients` (c4 = c5 = 0);
        computed once (the range check, the hulls and the peaks all take them).
        """
        if self._coefficients is None:
            a = None if self.accelerations is None else np.asarray(self.accelerations)
            self._coefficients = _coefficients(np.asarray(self.times),
                                               np.asarray(self.positions),
                                               np.asarray(self.velocities), a)
        return self._coefficients

    def segment_peaks(self) -> np.ndarray:
        """Per segment and joint, peak |velocity|, |acceleration|, |jerk|: (3, M, n).

        Units m/s, m/s^2, m/s^3.
        Bounds never below the true peaks and at most RANGE_SLACK of the
        segment's scale above them, as
        :func:`~pkm_control.interpolation.segment_peaks` gives them;
        computed once (:func:`_segment_peaks`).  A single knot has one
        segment of zeros.
        """
        if self._peaks is None:
            if len(self.times) < 2:
                self._peaks = np.zeros((3, 1, self.joint_count))
            else:
                self._peaks = _segment_peaks(self.coefficients(), np.diff(self.times))
        return self._peaks

    def hull_peaks(self) -> np.ndarray:
        """(3, M, n) bounds never below :meth:`segment_peaks`: the Bernstein hulls, no halving.

        On [0, 1] a polynomial lies within the hull of its Bernstein
        coefficients, so the largest |coefficient| bounds it: a few matrix
        products, for a limit check that the setpoint passes with room.
        """
        if len(self.times) < 2:
            return np.zeros((3, 1, self.joint_count))
        return _hull_peaks(self.coefficients(), np.diff(self.times))

    def peak_rates(self) -> np.ndarray:
        """(3, n): the whole setpoint's peak |velocity|, |acceleration|, |jerk| per joint."""
        return self.segment_peaks().max(axis=1)


def _coefficients(t, q, v, a=None) -> np.ndarray:
    """(6, M, n) coefficients of the segments of knots ``t`` (N,), ``q``, ``v``, ``a`` (N, n)."""
    h = np.diff(t)[:, None]
    if a is None:
        return cubic_coefficients(h, q[:-1], q[1:], v[:-1], v[1:])
    return quintic_coefficients(h, q[:-1], q[1:], v[:-1], v[1:], a[:-1], a[1:])


def _hull_peaks(c, h) -> np.ndarray:
    """(3, M, n) max |Bernstein coefficient| of each derivative of ``c`` (6, M, n) over ``h``."""
    h = np.asarray(h, dtype=float)[:, None]
    rows = _derivative_hulls(len(c) - 1)
    b = np.abs(np.tensordot(rows, c, 1))  # the three derivatives' coefficients at once
    hulls, start = [], 0
    for order in (1, 2, 3):
        end = start + len(c) - order
        hulls.append(b[start:end].max(axis=0) / h ** order)
        start = end
    return np.stack(hulls)


@functools.lru_cache(maxsize=None)
def _derivative_hulls(degree: int) -> np.ndarray:
    """(rows, degree + 1): power-basis coefficients to the derivatives' Bernstein ones.

    The 1st, 2nd and 3rd derivatives stacked (the 1st's degree rows, then
    the 2nd's, the 3rd's), each in the fraction f: divide by h^order for the
    time derivative.
    """
    identity = np.eye(degree + 1)
    return np.concatenate([bernstein_coefficients(derivative_coefficients(identity, order))
                           for order in (1, 2, 3)])


def _segment_peaks(c, h) -> np.ndarray:
    """(3, M, n) peak |v|, |a|, |j| of segments with coefficients ``c`` (6, M, n) over ``h`` (s).

    The bounds of :func:`~pkm_control.interpolation.segment_peaks` (each
    derivative's :func:`~pkm_control.interpolation.polynomial_range` with
    RANGE_SLACK of its own scale), found in one subdivision for the three
    derivatives instead of one each: the lower degrees are padded with zero
    coefficients (the same polynomials), so the halvings run once over
    all of them; compiled (:mod:`~pkm_control.runtime.kernels`), since
    they run in the control loop's thread.
    """
    h = np.asarray(h, dtype=float)[:, None]
    degree = len(c) - 1
    rows = []
    for order in (1, 2, 3):
        d = derivative_coefficients(c, order) / h ** order
        rows.append(np.concatenate([d, np.zeros((order - 1,) + d.shape[1:])]))
    flat = np.concatenate(rows, axis=1).reshape(degree, -1)
    low, high, _, _ = polynomial_range(flat, RANGE_SLACK * np.abs(flat).max(axis=0))
    return np.maximum(-low, high).reshape((3,) + c.shape[1:])


def validate_setpoint(config: FollowerConfig, names: Sequence[str], times: Sequence[float],
                      positions: Sequence[Sequence[float]],
                      velocities: Sequence[Sequence[float]], start_time=None,
                      accelerations=None):
    """Check a joint setpoint trajectory and put it in internal joint order.

    :param config: The follower configuration (names, range, limits).
    :param names: The message's joint names (matched by name, any order).
    :param times: time_from_start per point (s): the motion's path time,
        from 0 (a new motion) or from where a continuation starts (> 0).
    :param positions: Per point, one position per name (m).
    :param velocities: Per point, one velocity per name (m/s).
    :param start_time: Follower time of time_from_start 0, or None (on receipt).
    :param accelerations: Per point, one acceleration per name (m/s^2), or
        None (or all points without accelerations): cubic interpolation.
    :return: (SetpointTrajectory or None, Outcome).  Codes: JOINT_NAMES,
        NO_POINTS, WRONG_LENGTH, NON_FINITE, FIRST_TIME_NOT_ZERO,
        TIME_NOT_INCREASING, OUTSIDE_JOINT_RANGE, NOT_AT_REST_AT_END.
        The joint limits are not checked here: the follower checks the
        interpolation's :meth:`SetpointTrajectory.segment_peaks` against them;
        nor is a continuation's match with what was received
        (:mod:`~pkm_control.runtime.windows`).  A quintic setpoint may end
        moving: an open window.
    """
    names = list(names)
    expected = list(config.joint_names)
    joints = len(expected)
    if len(names) != joints or len(set(names)) != joints or set(names) != set(expected):
        return None, Outcome(FollowerCode.JOINT_NAMES,
                             f'joint_names must be {expected} (any order), got {names}')
    order = [names.index(name) for name in expected]
    n = len(times)
    if n == 0:
        return None, Outcome(FollowerCode.NO_POINTS,
                             'points is empty: at least the start point is needed')
    if accelerations is not None and not any(len(row) for row in accelerations):
        accelerations = None  # no point has accelerations: the cubic
    if (len(positions) != n or len(velocities) != n
            or (accelerations is not None and len(accelerations) != n)):
        extra = '' if accelerations is None else f' and {len(accelerations)} accelerations'
        return None, Outcome(CommonCode.WRONG_LENGTH,
                             f'{n} times but {len(positions)} positions and '
                             f'{len(velocities)} velocities lists{extra}')
    fields = [('positions', positions), ('velocities', velocities)]
    if accelerations is not None:
        fields.append(('accelerations', accelerations))
    arrays = []
    for field, rows in fields:
        flat = list(itertools.chain.from_iterable(rows))
        if len(flat) != joints * n or any(len(row) != joints for row in rows):
            i = next(i for i, row in enumerate(rows) if len(row) != joints)
            return None, Outcome(CommonCode.WRONG_LENGTH,
                                 f'points[{i}].{field} has {len(rows[i])} values, needs one '
                                 f'per joint ({joints})')
        arrays.append(np.array(flat, dtype=float).reshape(n, joints)[:, order])
    t = np.asarray(times, dtype=float)
    p, v = arrays[:2]
    acc = arrays[2] if accelerations is not None else None
    checked = [('time_from_start', t), ('positions', p), ('velocities', v)]
    if acc is not None:
        checked.append(('accelerations', acc))
    for field, array in checked:
        bad = ~np.isfinite(array)
        if bad.any():
            i = int(np.argwhere(bad)[0][0])
            return None, Outcome(CommonCode.NON_FINITE, f'points[{i}].{field} is NaN or infinite')
    if start_time is not None and not math.isfinite(start_time):
        return None, Outcome(CommonCode.NON_FINITE, 'header.stamp is not a finite time')
    if t[0] < -START_TIME_TOLERANCE:
        return None, Outcome(FollowerCode.FIRST_TIME_NOT_ZERO,
                             f'points[0].time_from_start must be 0 (a new motion) or the path '
                             f'time a continuation starts at (> 0), got {t[0]!r} s')
    steps = np.diff(t)
    if (steps <= 0.0).any():
        i = int(np.argmax(steps <= 0.0)) + 1
        return None, Outcome(FollowerCode.TIME_NOT_INCREASING,
                             f'points[{i}].time_from_start {t[i]!r} s is not after '
                             f'points[{i - 1}] ({t[i - 1]!r} s): times must increase strictly')
    coefficients = None if acc is None or n < 2 else _coefficients(t, p, v, acc)
    verdict = _range_verdict(config, t, p, v, acc, coefficients)
    if not verdict.ok:
        return None, verdict
    if acc is None and np.abs(v[-1]).max() > AT_REST_VELOCITY:
        return None, Outcome(FollowerCode.NOT_AT_REST_AT_END,
                             f'points[{n - 1}].velocities must be 0: a setpoint without '
                             f'accelerations ends at rest (only a quintic window may end '
                             f'moving), got {v[-1].tolist()} m/s')
    return SetpointTrajectory(t, p, v, start_time, acc, coefficients), OK


def _hull_in_range(config: FollowerConfig, coefficients) -> bool:
    """True if the Bernstein hull of every quintic segment lies in its joint's range.

    On [0, 1] a polynomial lies within the hull of its Bernstein
    coefficients, so a hull inside the range (with the tolerance) proves the
    interpolation is: one matrix product, where the subdivided bounds of
    :func:`~pkm_control.interpolation.quintic_extrema` take a few halvings
    per segment, before the first command of a new motion.  Those are left
    for a setpoint whose hull reaches a bound; they decide it, and the
    refusal names the value and where it lies.
    """
    if coefficients is None:
        return False
    hull = bernstein_coefficients(coefficients)  # (6, M, n)
    bounds = np.asarray(config.bounds, dtype=float)
    tol = SETPOINT_RANGE_TOLERANCE * (bounds[:, 1] - bounds[:, 0])
    return bool((hull.min(axis=(0, 1)) >= bounds[:, 0] - tol).all()
                and (hull.max(axis=(0, 1)) <= bounds[:, 1] + tol).all())


def _range_verdict(config: FollowerConfig, t, p, v, a=None, coefficients=None) -> Outcome:
    """OK if every knot and the interpolation between them stay in the joint's range.

    [0, Drho] for a slider, z_range for the Z slide (the reason names z_range).
    The quintic: OK if its Bernstein hulls lie in the range
    (:func:`_hull_in_range` of its ``coefficients``), else its bounds decide (never inside its true
    extrema, at most RANGE_SLACK of its scale beyond them); the cubic: its
    exact extrema.
    """
    if a is not None and _hull_in_range(config, coefficients):
        return OK
    kind = 'Hermite interpolation' if a is None else 'quintic Hermite interpolation'
    lows, highs, arg_low, arg_high = (hermite_extrema(t, p, v) if a is None
                                      else quintic_extrema(t, p, v, a))
    for j, (name, (bottom, top)) in enumerate(zip(config.joint_names, config.bounds)):
        # The tolerance is relative to the stroke, like kinematics.JOINT_RANGE_TOLERANCE.
        tol = SETPOINT_RANGE_TOLERANCE * (top - bottom)
        for value, where, bad in ((lows[j], arg_low[j], lows[j] < bottom - tol),
                                  (highs[j], arg_high[j], highs[j] > top + tol)):
            if bad:
                k = int(where)
                place = (f'points[{k}]' if where == k else
                         f'between points[{k}] and points[{k + 1}] ({kind})')
                if j == 2:
                    # The Z slide's stroke: the same code, the reason names z_range.
                    return Outcome(CommonCode.OUTSIDE_JOINT_RANGE,
                                   f'{name} = {value:.6g} m {place} is outside z_range '
                                   f'[{bottom:.6g}, {top:.6g}] m')
                return Outcome(CommonCode.OUTSIDE_JOINT_RANGE,
                               f'{name} = {value:.6g} m {place} is outside the joint range '
                               f'[0, {top:.6g}] m')
    return OK
