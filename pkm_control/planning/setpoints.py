"""Setpoint placement: the timed motion as setpoints whose interpolation stays on the path.

Plain numpy, no ROS.  The setpoints are placed at the profiles' phase
boundaries and the pieces' ends (so that the motion is smooth inside every
interval: one Ruckig phase of one piece), and refined until the quintic
Hermite interpolation of (position, velocity, acceleration) between them
(:mod:`pkm_control.interpolation`, the curve the trajectory node plays),
mapped through the direct kinematics, stays within ``chord_tolerance`` of
the planned tool point (sampled at ``CHORD_FRACTIONS`` of every interval,
within ``CHORD_MARGIN`` of the tolerance),
the interpolated tool point stays in the work area (:data:`AREA_TOLERANCE`,
:data:`AREA_SLACK`: the guard certified the planned path in it, and a path
along an edge would otherwise be executed up to ``chord_tolerance`` outside),
the interpolated sliders stay in [0, joint_range] (bounds of each quintic
that are never below its extrema, as the trajectory node checks them), and
the quintic's own peak velocity, acceleration and jerk stay within the
joint limits (the timed motion keeps them, the interpolation must too: the
trajectory node refuses setpoints beyond them).  Quintic interpolation
errs by O(dt^6) where the cubic erred by O(dt^4): far fewer setpoints for
the same tolerance.  All zones at once, sorted by (zone, time).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from pkm_control import kinematics as kin
from pkm_control.interpolation import (polynomial_range, quintic_coefficients, quintic_evaluate,
                                       quintic_extrema_pairs, segment_peaks)
from pkm_control.planning import kernels
from pkm_control.planning.codes import GuardCode
from pkm_control.planning.config import MachineStep
from pkm_control.planning.profiles import TimingError
from pkm_control.planning.timing import JOINT_LIMITS, JointRates, TimedPath
from pkm_control.planning.verdict import JointSamples

__all__ = ['CHORD_ROUNDS', 'CHORD_FRACTIONS', 'CHORD_MARGIN', 'AREA_TOLERANCE', 'AREA_SLACK',
           'MIN_SETPOINT_STEP', 'PLACEMENT_WORK', 'TIME_QUANTUM',
           'ChordCheck', 'SetpointPlacer']

# Setpoints closer in time than this (s) are merged, but for the stops: the
# quintic's jerk is 60 c5 / h^3, so the round-off of the knot positions
# (~1e-15 m) would show as a jerk of 60e-15 / h^3, 7.5e-3 m/s^3 at 0.2 ms
# (the trajectory node samples every 2 ms).
MIN_SETPOINT_STEP = 2e-4
# The message carries time_from_start in whole nanoseconds: the setpoints
# are placed on that grid, so that the published knots are the checked ones.
TIME_QUANTUM = 1e-9
# Chord refinement rounds and the interior fractions the chord is checked at.
CHORD_ROUNDS = 12
# A sample, not a bound: on a long interval (seconds, along the work
# area's edge) the error has two lobes, and three samples at quarters
# missed a 1.15 um peak of a 1 um tolerance.  Nine samples and a target of
# CHORD_MARGIN times the tolerance leave room for the peak between two
# samples (a lobe half a period wide overshoots its samples by about 5 %).
CHORD_FRACTIONS = np.arange(1, 10) / 10.0
CHORD_MARGIN = 0.9
# The work area holds the executed motion, not only the planned path: at
# every CHORD_FRACTIONS sample the interpolated tool point must lie in it
# (within AREA_TOLERANCE, the planned path's own tolerance,
# WorkArea.contains) by AREA_SLACK times the interval's chord error: the
# room the chord target leaves for a peak between two samples (1 /
# CHORD_MARGIN - 1), which the error's outward part may also use.  An
# interval along an edge is cut until its error is that small (quintic:
# ~dt^6, a few times as many knots there).
AREA_TOLERANCE = 1e-9
AREA_SLACK = 1.0 / CHORD_MARGIN - 1.0
# The placement's work: every round checks every interval, so the intervals
# checked over all rounds are bounded by PLACEMENT_WORK times max_setpoints
# (a motion whose knots do not converge would otherwise cost CHORD_ROUNDS
# full passes: 36 s for 10^5 exact stops).
PLACEMENT_WORK = 4
# Most pieces a failing interval is cut into in one round.
MAX_PIECES = 64
# The quintic's peak joint rates may pass the limits by this round-off only.
RATE_ROUNDOFF = 1e-9


def _merge(times, fixed, kept=None):
    """Knots sorted by time, those within MIN_SETPOINT_STEP of a neighbour merged.

    ``fixed`` knots (the start, the stops, the end) stay; of a run of
    others closer than the step the first stays, and one closer than the
    step to the fixed knot after it goes.  ``kept`` knots (or None) stay
    too, without being fixed (:meth:`SetpointPlacer.place`'s second try).
    """
    order = np.argsort(times, kind='stable')
    times, fixed = times[order], fixed[order]
    kept = np.zeros(len(times), dtype=bool) if kept is None else kept[order]
    # Repeats of a fixed (kept) knot: keep one, fixed (kept).
    same = np.concatenate([[False], times[1:] <= times[:-1]])
    fixed = fixed | np.concatenate([fixed[1:] & same[1:], [False]])
    kept = kept | np.concatenate([kept[1:] & same[1:], [False]])
    first = ~same
    times, fixed, kept = times[first], fixed[first], kept[first]
    for _ in range(2):
        strong = fixed | kept
        gap_before = np.concatenate([[np.inf], np.diff(times)])
        gap_after = np.concatenate([np.diff(times), [np.inf]])
        next_strong = np.concatenate([strong[1:], [False]])
        drop = ~strong & ((gap_before < MIN_SETPOINT_STEP)
                          | (next_strong & (gap_after < MIN_SETPOINT_STEP)))
        if not drop.any():
            break
        times, fixed, kept = times[~drop], fixed[~drop], kept[~drop]
    return times, fixed


class ChordCheck(NamedTuple):
    """Per setpoint interval of a candidate set of setpoints."""

    first: np.ndarray    # index of the interval's first setpoint
    error: np.ndarray    # largest tool-point distance from the plan (m), inf if not finite
    outside: np.ndarray  # the interpolated sliders leave the joint range
    fast: np.ndarray     # the interpolation's peak joint rates pass the joint limits
    rates: JointRates    # the timed motion at the setpoints
    beyond: np.ndarray   # how far (m) the interpolated tool point leaves the work area


class SetpointPlacer(MachineStep):
    """Places the setpoints of timed paths of one machine."""

    def __init__(self, config, geometry, work_area):
        super().__init__(config, geometry, work_area)
        self._mach = kernels.pack_machine(geometry, work_area,
                                                 kin.rail_directions(geometry))

    def place(self, path, timed: TimedPath, zp=None):
        """The setpoints of a timed path, refined (see the module docstring).

        Knots closer than MIN_SETPOINT_STEP are merged; where that leaves an
        interval across a jump of the profile's jerk that the quintic
        cannot follow within the joint limits and that is too short to cut
        (micrometre pieces: test_guard's property test), a second try keeps
        every such phase edge as a knot.

        With the Z slide (``zp`` a :class:`~pkm_control.planning.zaxis.ZPath`)
        the setpoints carry z as the third joint, and its quintic between
        the knots is held to the same rules (:meth:`_z_check`): the chord
        error is the 3D one, z stays in ``z_range`` and its peak rates
        within the Z limits.

        :return: (:class:`~pkm_control.planning.verdict.JointSamples`, the
            largest chord error (m)).
        :raises TimingError: TOO_MANY_SAMPLES beyond max_setpoints, or
            TIMING_FAILED when CHORD_ROUNDS do not reach the tolerance.
        """
        try:
            return self._place(path, timed, zp, False)
        except TimingError as error:
            if error.code != GuardCode.TIMING_FAILED:
                raise
            try:
                return self._place(path, timed, zp, True)
            except TimingError:
                raise error from None

    def _place(self, path, timed: TimedPath, zp, jerk_edges: bool):
        """:meth:`place` once; ``jerk_edges`` keeps the phase edges where the jerk jumps."""
        cfg = self.config
        tol = cfg.chord_tolerance
        zones, prof = timed.zones, timed.profiles
        count = len(zones.lengths)
        offsets = np.concatenate([[0.0], np.cumsum(prof.durations.sum(axis=1))])
        packed = kernels.pack_profiles(prof)
        # Absolute times: phase edges, the pieces' ends; fixed: the stops and the end.
        times = (prof.edges + offsets[:-1, None]).ravel()
        fixed = np.zeros(times.shape, dtype=bool).reshape(count, -1)
        fixed[:, 0] = zones.start_stop
        fixed[:, -1] = zones.end_stop
        # The motion's ends stay knots, also where it does not rest there (a
        # stretch's ends: the next one starts on that knot).
        fixed[0, 0] = fixed[-1, -1] = True
        fixed = fixed.ravel()
        inner = np.flatnonzero(np.arange(path.count) > zones.first[zones.zone_of])
        if len(inner):
            z = zones.zone_of[inner]
            times = np.concatenate([times, offsets[z] + kernels.times_at(
                z, path.offsets[inner] - zones.offsets[z], packed)])
            fixed = np.concatenate([fixed, np.zeros(len(inner), dtype=bool)])
        kept = None
        if jerk_edges:
            jumps = np.zeros((count, prof.durations.shape[1] + 1), dtype=bool)
            jumps[:, 1:-1] = prof.jerks[:, 1:] != prof.jerks[:, :-1]
            kept = np.concatenate([jumps.ravel(), np.zeros(len(times) - jumps.size, bool)])
        times = np.round(times / TIME_QUANTUM) * TIME_QUANTUM
        times, fixed = _merge(times, fixed, kept)
        checked = 0  # intervals checked so far, over the rounds
        for rounds in range(1, CHORD_ROUNDS + 1):
            checked += len(times) - 1
            if checked > PLACEMENT_WORK * cfg.max_setpoints:
                raise TimingError(GuardCode.TOO_MANY_SAMPLES,
                                  f'placing the setpoints needs more than {PLACEMENT_WORK} x '
                                  f'max_setpoints {cfg.max_setpoints} interval checks ('
                                  f'{len(times)} setpoints in this round, chord_tolerance '
                                  f'{tol} m)')
            check = self._chord_errors(path, timed, packed, offsets, times, fixed)
            checked_times = times  # the setpoints of this check (a cut below replaces times)
            err = check.error
            # The tool point leaves the work area, or may between the samples.
            area_excess = check.beyond + AREA_SLACK * err
            off_area = ~(area_excess <= AREA_TOLERANCE)
            bad = (err > CHORD_MARGIN * tol) | check.outside | check.fast | off_area
            if zp is not None:
                z_knots, z_err, z_out, z_fast = self._z_check(path, timed, offsets, times,
                                                              fixed, zp)
                err = np.hypot(err, z_err)
                bad |= (err > CHORD_MARGIN * tol) | z_out | z_fast
            if not bad.any():
                break
            # Quintic Hermite error ~ dt^6: cut a failing interval into enough
            # pieces, none shorter than MIN_SETPOINT_STEP.
            i = np.flatnonzero(bad)
            span = times[i + 1] - times[i]
            with np.errstate(divide='ignore', invalid='ignore', over='ignore'):
                pieces = np.ceil(1.2 * (err[bad] / (CHORD_MARGIN * tol)) ** (1.0 / 6.0))
                # Off the area: the error must shrink by about the excess.
                ratio = np.where(off_area[bad], (area_excess[bad] + AREA_TOLERANCE)
                                 / AREA_TOLERANCE, 1.0)
                pieces = np.fmax(pieces, np.ceil(1.2 * ratio ** (1.0 / 6.0)))
            pieces = np.clip(np.nan_to_num(pieces, nan=2.0, posinf=MAX_PIECES), 2, MAX_PIECES)
            pieces = np.minimum(pieces, np.floor(span / MIN_SETPOINT_STEP)).astype(np.int64)
            cut = pieces >= 2
            i, span, pieces = i[cut], span[cut], pieces[cut]
            if not len(i):
                break  # nothing left to cut: another round would check the same setpoints
            parent = np.repeat(np.arange(len(i)), pieces - 1)
            step = (np.arange(len(parent))
                    - np.repeat(np.cumsum(pieces - 1) - (pieces - 1), pieces - 1) + 1)
            new_t = times[i][parent] + (step / pieces[parent]) * span[parent]
            new_t = np.round(new_t / TIME_QUANTUM) * TIME_QUANTUM
            times, fixed = _merge(np.concatenate([times, new_t]),
                                  np.concatenate([fixed, np.zeros(len(new_t), dtype=bool)]))
            if len(times) > cfg.max_setpoints:
                raise TimingError(GuardCode.TOO_MANY_SAMPLES,
                                  f'the trajectory needs more than max_setpoints '
                                  f'{cfg.max_setpoints} setpoints for chord_tolerance '
                                  f'{tol} m')
        if bad.any():
            if off_area.any() and not (bad & ~off_area).any():
                k = int(np.argmax(np.where(off_area, area_excess, -np.inf)))
                at = checked_times - checked_times[0]
                raise TimingError(GuardCode.OUTSIDE_WORK_AREA,
                                  f'the interpolation between the setpoints at {at[k]:.6f} s '
                                  f'and {at[k + 1]:.6f} s leaves the work area by up to '
                                  f'{max(float(check.beyond[k]), 0.0):.3e} m (plus '
                                  f'{AREA_SLACK:.2f} of its chord error '
                                  f'{float(check.error[k]):.3e} m between samples) in '
                                  f'{rounds} rounds: keep the path farther from the edge than '
                                  f'chord_tolerance {tol} m, or lower it')
            # Where and why: the worst failing interval, and how many fail for each cause.
            k = int(np.argmax(np.where(bad, np.nan_to_num(err, nan=np.inf), -np.inf)))
            at = checked_times - checked_times[0]
            causes = [f'{int(n)} {what}' for n, what in (
                (np.count_nonzero(err > CHORD_MARGIN * tol), 'over the chord target'),
                (np.count_nonzero(check.outside), 'out of the joint range'),
                (np.count_nonzero(check.fast), 'beyond the joint limits'),
                (np.count_nonzero(off_area), 'off the work area')) if n]
            raise TimingError(GuardCode.TIMING_FAILED,
                              f'setpoints did not reach chord_tolerance {tol} m (worst '
                              f'{float(err.max()):.3e} m) or keep their interpolation in the '
                              f'joint range and limits in {rounds} rounds: of '
                              f'{len(err)} intervals {", ".join(causes)}; the worst between '
                              f'{at[k]:.6f} s and {at[k + 1]:.6f} s '
                              f'({at[k + 1] - at[k]:.3e} s, error {float(err[k]):.3e} m)',
                              segment=int(path.poses[check.rates.pieces[k + 1]]))
        chord_error = float(err.max()) if len(err) else 0.0
        if len(times) > cfg.max_setpoints:
            raise TimingError(GuardCode.TOO_MANY_SAMPLES,
                              f'the trajectory needs more than max_setpoints '
                              f'{cfg.max_setpoints} setpoints')
        rates = check.rates  # the setpoints are those checked last
        joints, vel, acc, points = (rates.joints, rates.velocities, rates.accelerations,
                                    rates.points)
        if zp is not None:
            z, zv, za = z_knots
            joints, vel, acc = (np.column_stack([a, b]) for a, b in
                                ((joints, z), (vel, zv), (acc, za)))
            points = np.column_stack([points, z])
        samples = JointSamples(times - times[0], joints, vel, acc, points,
                               path.poses[rates.pieces])
        return samples, chord_error

    def _z_check(self, path, timed, offsets, times, fixed, zp):
        """The Z slide at the setpoints and between them.

        :return: ((z, z_dot, z_ddot) at the knots (N,) each, per interval:
            the largest |z interpolated - z planned| at CHORD_FRACTIONS (m),
            whether the quintic leaves z_range, whether its peak rates pass
            the Z limits).
        """
        count = len(times) - 1
        if zp.constant:  # z held: the quintic is that constant exactly
            z = np.full(len(times), zp.coeffs[0, 0])
            zero = np.zeros(len(times))
            return (z, zero, zero.copy()), np.zeros(count), np.zeros(count, bool), \
                np.zeros(count, bool)
        z, zv, za = self._z_at(path, timed, offsets, times, fixed, zp)
        rest = _at_rest(timed, fixed)
        zv[rest] = 0.0
        za[rest] = 0.0
        dt = times[1:] - times[:-1]
        c = quintic_coefficients(dt, z[:-1], z[1:], zv[:-1], zv[1:], za[:-1], za[1:])
        inner = times[:-1, None] + dt[:, None] * CHORD_FRACTIONS[None, :]
        planned, _, _ = self._z_at(path, timed, offsets, inner.ravel(),
                                   np.zeros(inner.size, dtype=bool), zp)
        played, _, _, _ = quintic_evaluate(c[:, :, None], dt[:, None], CHORD_FRACTIONS[None, :])
        err = np.abs(played - planned.reshape(inner.shape)).max(axis=1)
        low, high, _, _ = polynomial_range(c)
        z_min, z_max = self.config.z_range
        # As for the sliders: a value within the round-off tolerance of an
        # end is on it (a motion that ends on z_min approaches it from above).
        tol = kin.JOINT_RANGE_TOLERANCE * (z_max - z_min)
        outside = (low < z_min - tol) | (high > z_max + tol)
        limits = np.array([getattr(self.config, name)[2] for name in JOINT_LIMITS])
        peaks = segment_peaks(c[:, :, None], dt)[:, :, 0]
        fast = ~(peaks <= limits[:, None] * (1.0 + RATE_ROUNDOFF)).all(axis=0)
        return (z, zv, za), np.where(np.isfinite(err), err, np.inf), outside, fast

    def _z_at(self, path, timed, offsets, times, fixed, zp):
        """(z, z_dot, z_ddot) of the timed motion at absolute ``times`` (s)."""
        zones = timed.zones
        zone, local = self._zone_times(timed, offsets, times, fixed)
        s, sd, sdd, _ = timed.profiles.state(zone, local)
        u = zones.offsets[zone] + s
        piece = path.piece_at(u, zones.first[zone], zones.last[zone])
        z, d1, d2 = zp.at(piece, u - path.offsets[piece])
        return z, d1 * sd, d2 * sd * sd + d1 * sdd

    @staticmethod
    def _zone_times(timed, offsets, times, fixed):
        """(zone, time from its start) of absolute ``times`` (s); a stop in the zone it starts.

        ``fixed`` knots are zone boundaries: the zone that starts there (the
        last zone for the end), so that a stop is exactly its zone's start.
        """
        count = len(offsets) - 1
        zone = np.minimum(np.maximum(np.searchsorted(offsets, times, side='right') - 1, 0),
                          count - 1)
        # A stop lies on a zone start (up to TIME_QUANTUM): the nearest one.
        nearest = np.minimum(np.searchsorted(offsets, times - 0.5 * TIME_QUANTUM), count)
        stop_zone = np.minimum(nearest, count - 1)
        zone = np.where(fixed, stop_zone, zone)
        local = np.where(fixed & (nearest == count), timed.profiles.durations.sum(axis=1)[-1],
                         np.where(fixed, 0.0, times - offsets[zone]))
        return zone, np.minimum(np.maximum(local, 0.0), offsets[zone + 1] - offsets[zone])

    def _knot_rates(self, path, timed, packed, offsets, times, fixed):
        """The timed motion's :class:`~pkm_control.planning.timing.JointRates` at the setpoints.

        :func:`~pkm_control.planning.timing.joint_rates` in one compiled loop
        (:func:`~pkm_control.planning.kernels.knot_states`).  Exactly at rest
        (velocity and acceleration 0) at the stops (the ``fixed`` knots),
        where the profile is at rest up to round-off.
        """
        zone, local = self._zone_times(timed, offsets, times, fixed)
        n = len(times)
        rates = JointRates(np.empty((n, 2)), np.empty((n, 2)), np.empty((n, 2)),
                           np.empty((n, 2)), np.empty((n, 2)), np.empty(n),
                           np.empty(n, dtype=np.int64))
        kernels.knot_states(
            zone, local, packed, *self._zone_arrays(timed.zones),
            *self._path_arrays(path), self._mach, kernels.GL_X, kernels.GL_W,
            *rates)
        rest = _at_rest(timed, fixed)
        rates.velocities[rest] = 0.0
        rates.accelerations[rest] = 0.0
        return rates

    @staticmethod
    def _zone_arrays(zones):
        return zones.offsets, zones.first, zones.last

    @staticmethod
    def _path_arrays(path):
        return (path.kind, path.offsets, path.starts, path.ends, path.tangents, path.lengths,
                path.corners, path.coeffs, path.tables)

    def _chord_errors(self, path, timed, packed, offsets, times, fixed) -> ChordCheck:
        """The :class:`ChordCheck` of setpoints at absolute ``times`` (s), stops ``fixed``.

        The error is the largest distance (m) between the quintic-interpolated
        tool point and the planned one at CHORD_FRACTIONS of the interval;
        the joint range and the joint limits are checked on bounds of each
        quintic's extrema and peak rates that are never below the true ones:
        the Bernstein hull first (:func:`~pkm_control.planning.kernels.chord_check`
        does all of that per interval), and where it does not clear the
        range or a limit, the subdivided bounds decide, as without the hull
        (:func:`~pkm_control.interpolation.polynomial_range`).
        """
        rates = self._knot_rates(path, timed, packed, offsets, times, fixed)
        rho, vel, acc = rates.joints, rates.velocities, rates.accelerations
        first = np.arange(len(times) - 1)
        geom = self.geometry
        span = geom.joint_range
        range_tol = kin.JOINT_RANGE_TOLERANCE * min(span, geom.strut_length)
        limits = np.array([getattr(self.config, name)[:2] for name in JOINT_LIMITS])
        legs = np.concatenate([kin.rail_directions(geom).ravel(),
                               [geom.base_length, geom.strut_length, geom.assembly_mode]])
        err = np.empty(len(first))
        outside = np.empty(len(first), dtype=bool)
        fast = np.empty(len(first), dtype=bool)
        beyond = np.empty(len(first))
        area = np.array([self.work_area.width, self.work_area.height], dtype=float)
        kernels.chord_check(
            times, rho, vel, acc, offsets, CHORD_FRACTIONS, packed,
            *self._zone_arrays(timed.zones), *self._path_arrays(path), self._mach,
            legs.astype(float), _BERNSTEIN, float(span), float(range_tol),
            limits * (1.0 + RATE_ROUNDOFF), kernels.GL_X, kernels.GL_W, area, err,
            outside, fast, beyond)
        with np.errstate(invalid='ignore'):
            near = np.flatnonzero(outside)
            if len(near):
                low, high, _, _ = quintic_extrema_pairs(
                    times[near + 1] - times[near], rho[near], rho[near + 1], vel[near],
                    vel[near + 1], acc[near], acc[near + 1])
                outside[near] = ((low < -range_tol) | (high > span + range_tol)).any(axis=1)
            near = np.flatnonzero(fast)
            if len(near):
                dt = times[near + 1] - times[near]
                c = quintic_coefficients(dt[:, None], rho[near], rho[near + 1], vel[near],
                                         vel[near + 1], acc[near], acc[near + 1])
                peaks = segment_peaks(c, dt)
                fast[near] = ~(peaks <= limits[:, None, :] * (1.0 + RATE_ROUNDOFF)).all(
                    axis=(0, 2))
        return ChordCheck(first, err, outside, fast, rates, beyond)


def _at_rest(timed: TimedPath, fixed):
    """Which of the ``fixed`` knots (sorted by time) are at rest: all but a moving start or end.

    A stretch (:mod:`~pkm_control.planning.stretches`) may start and end
    moving; its end knots are fixed, so that they stay, but not at rest.
    """
    rest = fixed.copy()
    rest[0] &= bool(timed.zones.start_stop[0])
    rest[-1] &= bool(timed.zones.end_stop[-1])
    return rest


def _bernstein_matrices():
    """Power basis -> Bernstein coefficients over [0, 1] for degrees 5, 4, 3, 2: (4, 6, 6)."""
    out = np.zeros((4, 6, 6))
    for order in range(4):
        degree = 5 - order
        for i in range(degree + 1):
            for k in range(i + 1):
                out[order, i, k] = math.comb(i, k) / math.comb(degree, k)
    return out


_BERNSTEIN = _bernstein_matrices()
