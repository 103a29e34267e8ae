"""Zones of the executed path and their jerk-limited tool-speed profiles (Ruckig).

Plain numpy and Ruckig, no ROS.  The tool speed along the path is planned
between stops (the start, the end, unblended corners) in *zones*: runs of
pieces whose speed caps agree within ``ZONE_TOLERANCE`` (a line: the feed;
a blend: the feed and sqrt(max_tool_acceleration / kappa_max), so that the
normal acceleration stays within the limit).  Zones meet at knots with
zero path acceleration, whose speeds come from a forward and a backward
pass (a jerk-limited speed change from v0 to v1 needs the distance (v0 +
v1) / 2 times |v1 - v0| / a + a / j, or times 2 sqrt(|v1 - v0| / j) below
a^2 / j, see :func:`reach`); each zone is one jerk-limited Ruckig profile
(offline ``calculate``) of the path coordinate s (m) from its start to its
end speed with its cap, acceleration and jerk limits along the path.  With
exact stops every zone is a segment and its profile a rest-to-rest one.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from pkm_control.planning import kernels
from pkm_control.planning.codes import GuardCode

__all__ = ['ZONE_TOLERANCE', 'PHASES', 'PROFILE_INPUTS', 'TimingError', 'Zones', 'reach',
           'plan_zones', 'zone_matches', 'PathProfiles', 'ProfileMaker']

# Consecutive pieces whose speed caps agree within this fraction share one
# zone (one profile at the lowest cap): fewer knots at zero acceleration.
ZONE_TOLERANCE = 0.03
# The passes aim for this fraction of a zone's length, so that Ruckig's
# profile between the knot speeds surely exists.
PASS_SLACK = 1e-6
# Factors on a zone's acceleration and jerk limits tried in turn when Ruckig
# fails (the passes leave PASS_SLACK for them).
RUCKIG_RETRIES = (1.0, 1.0 - 1e-9, 1.0 - 1e-8, 1.0 - 1e-7)
# On a retry the speed cap is raised by this fraction: Ruckig can fail on a
# start or end speed exactly at the cap (a 0.1 mm zone from 0.0268057 to its
# cap 0.0268061 m/s, bench/program_scale.py at 20 000 lines; a hair above
# the cap times it).  Far below every margin on the cap; the joint rates
# are verified on the profile as it comes out.
RETRY_SPEED_ALLOWANCE = 1e-9
# Zones shorter than this (m) are crossed at constant speed: Ruckig cannot
# time such a sliver between two different speeds reliably.
TINY_ZONE = 1e-6
# Phases of a Ruckig profile (constant jerk in each).
PHASES = 7
# Grid points per profile phase for the joint-rate verification (at least).
PHASE_POINTS = 16
# The time at a path coordinate: bisection to 2^-12 of a phase, then Newton
# steps in that bracket (quadratic: far below 1e-12 s).
TIME_BISECTIONS = 12
TIME_NEWTON = 4


class TimingError(Exception):
    """The timing failed: ``code`` (a GuardCode) and the reason, for the Verdict.

    ``segment``: the path pose whose incoming segment holds the failure
    (the Verdict's ``segment``), -1 if the failure has no one place.
    """

    def __init__(self, code: GuardCode, reason: str, segment: int = -1):
        super().__init__(reason)
        self.code = code
        self.segment = int(segment)


def reach(speed, length, acceleration, jerk) -> float:
    """Largest speed v1 >= ``speed`` (m/s) whose change from it fits in ``length`` (m).

    The change is jerk-limited (``acceleration`` m/s^2, ``jerk`` m/s^3) with
    zero acceleration at both ends; by symmetry this is also the largest
    speed from which ``speed`` can be reached.  The change takes |dv| / a +
    a / j (2 sqrt(|dv| / j) below dv = a^2 / j) at the mean speed (v0 + v1) / 2.
    """
    return float(kernels.reach(float(speed), float(length), float(acceleration),
                               float(jerk)))


@dataclasses.dataclass
class Zones:
    """Zones of the timing (Z of them), each a run of pieces of the executed path.

    ``first``..``last`` pieces, ``zone_of`` per piece; path coordinate
    ``offsets`` and ``lengths`` (m); speed ``caps`` (m/s), path
    ``accelerations`` (m/s^2) and ``jerks`` (m/s^3) limits; knot speeds
    ``v_start``, ``v_end`` (m/s); whether each starts or ends at a stop; the
    motion between stops (span) each belongs to.
    """

    first: np.ndarray
    last: np.ndarray
    zone_of: np.ndarray
    offsets: np.ndarray
    lengths: np.ndarray
    caps: np.ndarray
    accelerations: np.ndarray
    jerks: np.ndarray
    v_start: np.ndarray
    v_end: np.ndarray
    start_stop: np.ndarray
    end_stop: np.ndarray
    spans: np.ndarray


def _zone_bounds(path, caps, tiny, breaks=None):
    """First and last piece of each zone: pieces joined while their caps agree."""
    count = path.count
    ends = path.stop if breaks is None else path.stop | breaks
    if ends.all():  # exact stops: one zone per piece
        return np.arange(count), np.arange(count)
    first = np.empty(count, dtype=np.int64)
    last = np.empty(count, dtype=np.int64)
    zones = kernels.zone_bounds(ends, np.asarray(caps, dtype=float), path.lengths,
                                float(tiny), ZONE_TOLERANCE, first, last)
    return first[:zones], last[:zones]


def plan_zones(path, caps, accelerations, jerks, tiny, start_speed: float = 0.0,
               breaks=None) -> Zones:
    """The zones of ``path`` and their knot speeds (forward and backward passes).

    :param path: The executed path (:class:`~pkm_control.planning.blending.BlendedPath`).
    :param caps: Per piece, the speed cap (m/s).
    :param accelerations: Per piece, the path acceleration limit (m/s^2).
    :param jerks: Per piece, the path jerk limit (m/s^3).
    :param tiny: Pieces shorter than this (m) join a zone whose cap they do
        not lower.
    :param start_speed: The tool speed (m/s) at the path's start, at zero
        path acceleration: 0 starts at rest; more continues a motion
        (:mod:`~pkm_control.planning.stretches`).  The first zone's cap and
        the passes may lower the first knot below it: the caller checks
        ``v_start[0]``.
    :param breaks: Per piece, whether a zone must end with it (a knot at
        zero path acceleration, not a stop), or None.
    """
    first, last = _zone_bounds(path, caps, tiny, breaks)
    zone_of = np.repeat(np.arange(len(first)), last - first + 1)
    z_caps = np.minimum.reduceat(caps, first)
    z_acc = np.minimum.reduceat(accelerations, first)
    z_jerk = np.minimum.reduceat(jerks, first)
    lengths = np.add.reduceat(path.lengths, first)
    end_stop = path.stop[last]
    start_stop = np.concatenate([[not start_speed > 0.0], end_stop[:-1]])
    spans = np.concatenate([[0], np.cumsum(end_stop[:-1])])
    # Knot speeds: at most the lower of the two caps, 0 at stops.
    knots = np.zeros(len(first) + 1)
    knots[1:-1] = np.where(end_stop[:-1], 0.0, np.minimum(z_caps[:-1], z_caps[1:]))
    knots[0] = min(max(float(start_speed), 0.0), z_caps[0])
    room = np.where(lengths < TINY_ZONE, 0.0, lengths * (1.0 - PASS_SLACK))
    kernels.knot_passes(knots, start_stop, end_stop, room, z_acc, z_jerk)  # with reach
    return Zones(first=first, last=last, zone_of=zone_of, offsets=path.offsets[first],
                 lengths=lengths, caps=z_caps, accelerations=z_acc, jerks=z_jerk,
                 v_start=knots[:-1].copy(), v_end=knots[1:].copy(),
                 start_stop=start_stop, end_stop=end_stop, spans=spans)


# What a zone's profile depends on (Zones fields).
PROFILE_INPUTS = ('lengths', 'caps', 'accelerations', 'jerks', 'v_start', 'v_end')


def zone_matches(before: Zones, zones: Zones, fields=PROFILE_INPUTS):
    """Per zone of ``zones``, the zone of ``before`` on its first piece, and whether they agree.

    :return: (index into ``before``, whether ``fields`` agree exactly), (Z,) each.
    """
    at = np.minimum(np.searchsorted(before.first, zones.first), len(before.first) - 1)
    same = before.first[at] == zones.first
    for name in fields:
        same &= getattr(before, name)[at] == getattr(zones, name)
    return at, same


@dataclasses.dataclass(frozen=True)
class PathProfiles:
    """Jerk-limited profiles of the path coordinate s (m), one per zone (K of them).

    ``durations`` (s) and ``jerks`` (m/s^3) per phase, (K, PHASES); ``acc``,
    ``vel``, ``pos`` at each phase start (Ruckig's Profile t, j, a, v, p),
    (K, PHASES); ``lengths`` (m), (K,).  Times and s are from each zone's start.
    """

    durations: np.ndarray
    jerks: np.ndarray
    acc: np.ndarray
    vel: np.ndarray
    pos: np.ndarray
    lengths: np.ndarray

    @property
    def edges(self) -> np.ndarray:
        """Phase boundary times (K, PHASES + 1), from 0 to each zone's duration (s)."""
        return np.concatenate([np.zeros((len(self.durations), 1)),
                               np.cumsum(self.durations, axis=1)], axis=1)

    def slowed(self, scale) -> 'PathProfiles':
        """The same motions ``scale`` (>= 1, per zone) times slower: v/k, a/k^2, j/k^3."""
        k = np.asarray(scale, dtype=float)[:, None]
        return PathProfiles(self.durations * k, self.jerks / k ** 3, self.acc / k ** 2,
                            self.vel / k, self.pos, self.lengths)

    def locate(self, zone, times):
        """(time into phase (s), phase index) for ``times`` (s) on zones ``zone``."""
        edges = self.edges[zone]
        times = np.clip(times, 0.0, edges[:, -1])
        # The last boundary at or before the time (a zero-length phase is skipped).
        phase = np.minimum((times[:, None] >= edges[:, 1:PHASES]).sum(axis=1), PHASES - 1)
        return times - edges[np.arange(len(zone)), phase], phase

    def grid(self, spacing, zones=None):
        """Dense (zone, phase, time into phase) over every non-empty phase.

        Both ends of a phase are included (so each phase's own jerk is
        checked at its ends), at least PHASE_POINTS per phase and at most
        ``spacing`` (m) of travel apart: :meth:`grid_counts`' points, phase
        k of count n at its duration times i / (n - 1), i = 0..n-1.

        :param zones: The zones (indices, increasing) to grid; None: all.
        """
        k, p, n = self.grid_counts(spacing, zones)
        group = np.repeat(np.arange(len(n)), n)
        index = np.arange(len(group)) - np.repeat(np.cumsum(n) - n, n)
        return k[group], p[group], self.durations[k, p][group] * index / (n[group] - 1)

    def grid_counts(self, spacing, zones=None):
        """The grid of :meth:`grid` as (zone, phase, point count) per non-empty phase.

        What the kernels take (``kernels.phase_grid`` spreads the points
        itself): a few numbers per phase instead of some 40 per zone.
        """
        if zones is None:
            k, p = np.nonzero(self.durations > 0.0)
        else:
            k, p = np.nonzero(self.durations[zones] > 0.0)
            k = zones[k]
        tau = self.durations[k, p]
        travel = np.abs(self._pos(k, p, tau) - self.pos[k, p])
        return k, p, np.maximum(PHASE_POINTS, np.ceil(travel / spacing).astype(np.int64) + 1)

    def _pos(self, k, p, tau):
        return (self.pos[k, p] + self.vel[k, p] * tau + 0.5 * self.acc[k, p] * tau ** 2
                + self.jerks[k, p] * tau ** 3 / 6.0)

    def state(self, zone, times):
        """(s, s_dot, s_ddot, s_dddot) at ``times`` (s) on zones ``zone``; s in [0, length]."""
        tau, phase = self.locate(zone, times)
        return self.state_in(zone, phase, tau)

    def state_in(self, zone, phase, tau):
        """(s, s_dot, s_ddot, s_dddot) at ``tau`` (s) into ``phase`` of zones ``zone``."""
        j = self.jerks[zone, phase]
        a = self.acc[zone, phase]
        v = self.vel[zone, phase]
        s = self.pos[zone, phase] + v * tau + 0.5 * a * tau ** 2 + j * tau ** 3 / 6.0
        sd = v + a * tau + 0.5 * j * tau ** 2
        sdd = a + j * tau
        return np.clip(s, 0.0, self.lengths[zone]), sd, sdd, j

    def time_at(self, zone, s):
        """Times (s from the zone's start) at which zones ``zone`` reach path coordinate ``s``.

        s(t) never decreases, so bisection inside the phase that holds s,
        then Newton in the bracket.
        """
        zone = np.asarray(zone, dtype=np.int64)
        s = np.clip(np.asarray(s, dtype=float), 0.0, self.lengths[zone])
        phase = np.minimum((s[:, None] >= self.pos[zone, 1:PHASES]).sum(axis=1), PHASES - 1)
        low = np.zeros(len(zone))
        high = self.durations[zone, phase].copy()
        for _ in range(TIME_BISECTIONS):
            mid = 0.5 * (low + high)
            below = self._pos(zone, phase, mid) < s
            low = np.where(below, mid, low)
            high = np.where(below, high, mid)
        tau = 0.5 * (low + high)
        for _ in range(TIME_NEWTON):  # inside the bracket, where the speed is > 0
            speed = (self.vel[zone, phase] + self.acc[zone, phase] * tau
                     + 0.5 * self.jerks[zone, phase] * tau ** 2)
            with np.errstate(divide='ignore', invalid='ignore'):
                step = np.where(speed > 0.0, (self._pos(zone, phase, tau) - s) / speed, 0.0)
            tau = np.clip(tau - step, low, high)
        return self.edges[zone, phase] + tau

    def speed_range(self):
        """Least and largest speed (m/s) of each profile, (K,) each."""
        v0, a0, j = self.vel, self.acc, self.jerks
        tau = self.durations
        v1 = v0 + a0 * tau + 0.5 * j * tau ** 2
        with np.errstate(divide='ignore', invalid='ignore'):
            t_ext = np.where(j != 0.0, -a0 / j, -1.0)
        inside = (t_ext > 0.0) & (t_ext < tau)
        v_ext = np.where(inside, v0 + a0 * t_ext + 0.5 * j * t_ext ** 2, v0)
        values = np.concatenate([v0, v1, v_ext], axis=1)
        return values.min(axis=1), values.max(axis=1)


def _first_line(error):
    lines = [line.strip() for line in str(error).splitlines() if line.strip()]
    return lines[0] if lines else type(error).__name__


class ProfileMaker:
    """One offline Ruckig instance (one degree of freedom: s) that times zones."""

    def __init__(self):
        import ruckig  # deferred: the check alone does not need it
        self._ruckig = ruckig
        self._otg = ruckig.Ruckig(1)
        self._input = ruckig.InputParameter(1)
        self._trajectory = ruckig.Trajectory(1)

    def profiles(self, zones: Zones, before=None) -> PathProfiles:
        """One jerk-limited profile per zone (Ruckig ``calculate``).

        From its start to its end speed, both at zero path acceleration,
        within its limits.  Ruckig is deterministic, so a zone with the
        inputs of one timed before gets its profile without a call.

        :param before: The (Zones, PathProfiles) of the round before, or
            None: a zone that starts on the same piece with the same inputs
            (:data:`PROFILE_INPUTS`) keeps the profile it had there.

        :raises TimingError: TIMING_FAILED when Ruckig cannot time a zone.
        """
        rk = self._ruckig
        inp = self._input
        inp.current_position = [0.0]
        inp.current_acceleration = [0.0]
        inp.target_acceleration = [0.0]
        count = len(zones.lengths)
        durations, jerks, acc, vel, pos = (np.zeros((count, PHASES)) for _ in range(5))
        todo = range(count)
        if before is not None:
            old_zones, old = before
            at, same = zone_matches(old_zones, zones, PROFILE_INPUTS)
            for mine, theirs in zip((durations, jerks, acc, vel, pos),
                                    (old.durations, old.jerks, old.acc, old.vel, old.pos)):
                mine[same] = theirs[at[same]]
            todo = np.flatnonzero(~same)
        memo = {}  # zones of this call by their inputs: their profile's row
        for k in todo:
            length = float(zones.lengths[k])
            if length < TINY_ZONE and zones.v_start[k] > 0.0:
                durations[k, 3] = length / zones.v_start[k]  # the passes made v_end = v_start
                vel[k] = zones.v_start[k]
                pos[k, 4:] = length
                continue
            velocity, acceleration, jerk = (float(zones.caps[k]), float(zones.accelerations[k]),
                                            float(zones.jerks[k]))
            key = (length, float(zones.v_start[k]), float(zones.v_end[k]), velocity,
                   acceleration, jerk)
            if key in memo:
                row = memo[key]
                for field in (durations, jerks, acc, vel, pos):
                    field[k] = field[row]
                continue
            inp.current_velocity = [float(zones.v_start[k])]
            inp.target_velocity = [float(zones.v_end[k])]
            inp.target_position = [length]
            for attempt, shrink in enumerate(RUCKIG_RETRIES):
                # A time-scaled zone keeps a^3 / j^2 (what decides whether a
                # rest-to-rest profile reaches a_max), so a segment that sits
                # on that case boundary stays there, where Ruckig can fail by
                # an ulp; slightly lower a and j (within PASS_SLACK) move it off.
                inp.max_velocity = [velocity * (1.0 + RETRY_SPEED_ALLOWANCE * bool(attempt))]
                inp.max_acceleration = [acceleration * shrink]
                inp.max_jerk = [jerk * shrink]
                try:
                    result = self._otg.calculate(inp, self._trajectory)
                    error = f'Ruckig returned {result}'
                except (rk.RuckigError, ValueError) as exc:
                    result, error = None, _first_line(exc)
                if result in (rk.Result.Working, rk.Result.Finished):
                    break
                if attempt == len(RUCKIG_RETRIES) - 1:
                    raise TimingError(GuardCode.TIMING_FAILED,
                                      f'Ruckig could not time a {length:.6f} m stretch at '
                                      f'{velocity:.6g} m/s, {acceleration:.6g} m/s^2, '
                                      f'{jerk:.6g} m/s^3: {error}')
            profile = self._trajectory.profiles[0][0]
            if profile.brake.duration > 0.0:  # pragma: no cover - starts within the limits
                raise TimingError(GuardCode.TIMING_FAILED, 'unexpected Ruckig brake profile')
            durations[k] = profile.t
            jerks[k] = profile.j
            acc[k] = profile.a[:PHASES]
            vel[k] = profile.v[:PHASES]
            pos[k] = profile.p[:PHASES]
            memo[key] = k
        prof = PathProfiles(durations, jerks, acc, vel, pos,
                            np.asarray(zones.lengths, dtype=float))
        low = prof.speed_range()[0]
        backwards = np.flatnonzero(low < -1e-9 * np.maximum(zones.caps, 1e-300))
        if len(backwards):  # the passes leave room: a profile never reverses
            k = int(backwards[0])
            raise TimingError(GuardCode.TIMING_FAILED,
                              f'the speed profile of a {zones.lengths[k]:.6f} m stretch would '
                              f'run backwards ({low[k]:.3e} m/s)')
        return prof
