"""Setpoint placement: the timed motion as setpoints whose interpolation stays on the path.

Plain numpy, no ROS.  The setpoints are placed at the profiles' phase
boundaries (and their midpoints) and the pieces' ends, and refined until
the cubic Hermite interpolation of (position, velocity) between them,
mapped through the direct kinematics, stays within ``chord_tolerance`` of
the planned tool point (checked at ``CHORD_FRACTIONS`` of every interval),
and the interpolated sliders stay in [0, joint_range] (exact extrema of
each cubic, :mod:`pkm_control.interpolation`, as the trajectory node
checks them).  All zones at once, sorted by (zone, time).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from pkm_control import kinematics as kin
from pkm_control.interpolation import hermite_range_pairs
from pkm_control.planning.codes import GuardCode
from pkm_control.planning.config import MachineStep
from pkm_control.planning.profiles import TimingError
from pkm_control.planning.timing import TimedPath, joint_rates, zone_geometry
from pkm_control.planning.verdict import JointSamples

__all__ = ['CHORD_ROUNDS', 'CHORD_FRACTIONS', 'MIN_SETPOINT_STEP', 'ChordCheck',
           'SetpointPlacer']

# Setpoints of one zone closer in time than this (s) are one.
MIN_SETPOINT_STEP = 1e-9
# Chord refinement rounds and the interior fractions the chord is checked at.
CHORD_ROUNDS = 12
CHORD_FRACTIONS = np.array([0.25, 0.5, 0.75])
# Most pieces a failing interval is cut into in one round.
MAX_PIECES = 64


def _sorted_unique(zone, times):
    """(zone, time) pairs sorted by zone then time, without near repeats.

    A time within MIN_SETPOINT_STEP of the one before it in its zone is
    dropped (a piece's end that falls on a phase boundary: once offset by
    the zone's start time they would be the same).
    """
    order = np.lexsort((times, zone))
    zone, times = zone[order], times[order]
    keep = np.concatenate([[True], (zone[1:] != zone[:-1])
                           | (times[1:] > times[:-1] + MIN_SETPOINT_STEP)])
    return zone[keep], times[keep]


class ChordCheck(NamedTuple):
    """Per setpoint interval (inside one zone) of a candidate set of setpoints."""

    first: np.ndarray    # index of the interval's first setpoint
    error: np.ndarray    # largest tool-point distance from the plan (m), inf if not finite
    outside: np.ndarray  # the interpolated sliders leave the joint range


class SetpointPlacer(MachineStep):
    """Places the setpoints of timed paths of one machine."""

    def place(self, path, timed: TimedPath):
        """The setpoints of a timed path, refined (see the module docstring).

        :return: (:class:`~pkm_control.planning.verdict.JointSamples`, the
            largest chord error (m)).
        :raises TimingError: TOO_MANY_SAMPLES beyond max_setpoints, or
            TIMING_FAILED when CHORD_ROUNDS do not reach the tolerance.
        """
        cfg = self.config
        tol = cfg.chord_tolerance
        zones, prof = timed.zones, timed.profiles
        count = len(zones.lengths)
        edges = prof.edges
        mids = 0.5 * (edges[:, :-1] + edges[:, 1:])
        times = np.concatenate([edges, mids], axis=1)
        zone = np.repeat(np.arange(count), times.shape[1])
        times = times.ravel()
        inner = np.flatnonzero(np.arange(path.count) > zones.first[zones.zone_of])
        if len(inner):
            z = zones.zone_of[inner]
            zone = np.concatenate([zone, z])
            times = np.concatenate([times, prof.time_at(z, path.offsets[inner]
                                                        - zones.offsets[z])])
        zone, times = _sorted_unique(zone, times)
        for _ in range(CHORD_ROUNDS):
            check = self._chord_errors(path, timed, zone, times)
            err = check.error
            bad = (err > tol) | check.outside
            if not bad.any():
                break
            # Hermite error ~ dt^4: cut a failing interval into enough pieces.
            with np.errstate(divide='ignore', invalid='ignore', over='ignore'):
                pieces = np.ceil(1.2 * (err[bad] / tol) ** 0.25)
            pieces = np.clip(np.nan_to_num(pieces, nan=2.0, posinf=MAX_PIECES), 2,
                             MAX_PIECES).astype(np.int64)
            i = check.first[bad]
            parent = np.repeat(np.arange(len(i)), pieces - 1)
            step = (np.arange(len(parent))
                    - np.repeat(np.cumsum(pieces - 1) - (pieces - 1), pieces - 1) + 1)
            span = (times[i + 1] - times[i])[parent]
            new_t = times[i][parent] + (step / pieces[parent]) * span
            zone, times = _sorted_unique(np.concatenate([zone, zone[i][parent]]),
                                         np.concatenate([times, new_t]))
            if len(times) - (count - 1) > cfg.max_setpoints:
                raise TimingError(GuardCode.TOO_MANY_SAMPLES,
                                  f'the trajectory needs more than max_setpoints '
                                  f'{cfg.max_setpoints} setpoints for chord_tolerance '
                                  f'{tol} m')
        else:
            raise TimingError(GuardCode.TIMING_FAILED,
                              f'setpoints did not reach chord_tolerance {tol} m (worst '
                              f'{float(err.max()):.3e} m) or keep their interpolation in the '
                              f'joint range in {CHORD_ROUNDS} rounds')
        chord_error = float(err.max()) if len(err) else 0.0
        # A zone's first setpoint is the previous zone's last one: drop the repeat.
        zone_start = np.concatenate([[True], zone[1:] != zone[:-1]])
        keep = ~(zone_start & (zone > 0))
        if keep.sum() > cfg.max_setpoints:
            raise TimingError(GuardCode.TOO_MANY_SAMPLES,
                              f'the trajectory needs more than max_setpoints '
                              f'{cfg.max_setpoints} setpoints')
        rates = joint_rates(self.geometry, self.work_area, path, zones, prof, zone, times)
        vel = rates.velocities
        zone_end = np.concatenate([zone[1:] != zone[:-1], [True]])
        # Exactly at rest at the start, every stop and the end.
        vel[(zone_start & zones.start_stop[zone]) | (zone_end & zones.end_stop[zone])] = 0.0
        offsets = np.concatenate([[0.0], np.cumsum(prof.durations.sum(axis=1))[:-1]])
        samples = JointSamples((times + offsets[zone])[keep], rates.joints[keep], vel[keep],
                               rates.accelerations[keep], rates.points[keep],
                               path.poses[rates.pieces][keep])
        return samples, chord_error

    def _chord_errors(self, path, timed, zone, times) -> ChordCheck:
        """The :class:`ChordCheck` of setpoints at ``times`` (s from each ``zone``'s start).

        The error is the largest distance (m) between the Hermite-interpolated
        tool point and the planned one at CHORD_FRACTIONS of the interval;
        the joint range is checked on the exact extrema of each cubic.
        """
        zones, prof = timed.zones, timed.profiles
        rates = joint_rates(self.geometry, self.work_area, path, zones, prof, zone, times)
        rho, vel = rates.joints, rates.velocities
        first = np.flatnonzero(zone[:-1] == zone[1:])
        dt = times[first + 1] - times[first]
        q0, q1 = rho[first], rho[first + 1]
        v0, v1 = vel[first], vel[first + 1]
        f = CHORD_FRACTIONS
        h00 = 2 * f ** 3 - 3 * f ** 2 + 1
        h10 = f ** 3 - 2 * f ** 2 + f
        h01 = -2 * f ** 3 + 3 * f ** 2
        h11 = f ** 3 - f ** 2
        q = (h00[None, :, None] * q0[:, None, :]
             + h10[None, :, None] * (dt[:, None, None] * v0[:, None, :])
             + h01[None, :, None] * q1[:, None, :]
             + h11[None, :, None] * (dt[:, None, None] * v1[:, None, :]))
        inner = (times[first, None] + f[None, :] * dt[:, None]).ravel()
        inner_zone = np.repeat(zone[first], len(f))
        s = prof.state(inner_zone, inner)[0]
        planned_w = zone_geometry(path, zones, inner_zone, s).points
        actual_b, _ = kin.direct_kinematics(self.geometry, q.reshape(-1, 2))
        err = np.linalg.norm(self.work_area.to_base(planned_w) - actual_b, axis=1)
        err[~np.isfinite(err)] = np.inf
        low, high = hermite_range_pairs(dt, q0, q1, v0, v1)
        span = self.geometry.joint_range
        range_tol = kin.JOINT_RANGE_TOLERANCE * min(span, self.geometry.strut_length)
        outside = ((low < -range_tol) | (high > span + range_tol)).any(axis=1)
        return ChordCheck(first, err.reshape(len(dt), len(f)).max(axis=1), outside)
