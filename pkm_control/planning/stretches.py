"""A certified path timed and placed stretch by stretch, ahead of the motion.

Plain numpy, no ROS.  The guard certifies a whole path before anything
moves (every geometric check, all-or-nothing); timing it all at once then
costs about as long as the checks several times over (a 10^6-line program
of 0.1 mm chords: minutes), and holds every piece's timing at once.  Here
the timing and the setpoints come a stretch at a time instead, each a
bounded amount of work, so that motion can start after the first one and the
rest is timed while it runs.

A stretch times pieces ``a .. e - 1`` from the speed the motion has at
piece ``a`` (0 at the start), as if the tool stopped at the end of piece
``e - 1``: the *tail*, pieces ``c .. e - 1`` beyond the stretch's
``stretch_pieces``, is a look-ahead at least ``TAIL_BRAKES`` braking
distances long, so that the stop it ends in does not reach back to ``c``.
A zone ends at ``c`` (a knot at zero path acceleration), and only pieces
``a .. c - 1`` are committed: placed as setpoints and handed on.  The next
stretch starts at ``c`` with that knot's speed and the time scaling the
pieces there already needed (:meth:`~pkm_control.planning.timing.Timer.time`'s
``slowing``).  Should it not be able to keep that speed (the pieces ahead
need more slowing than the look-ahead saw: a
:class:`~pkm_control.planning.timing.StartSpeedError`), the tail that was
timed with the stretch before is committed instead: the tool stops on the
path at its end, and the next stretch starts there from rest.  Every
committed part is verified as a whole-path timing is (every piece's joint
rates on the final profiles, the chord, area, joint-range and rate checks of
its setpoints); consecutive parts share their boundary knot.
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple, Optional

import numpy as np

from pkm_control.planning.codes import GuardCode
from pkm_control.planning.profiles import TimingError, Zones
from pkm_control.planning.setpoints import TIME_QUANTUM
from pkm_control.planning.timing import StartSpeedError, TimedPath
from pkm_control.planning.verdict import SAMPLE_FIELDS, JointSamples, join_samples

__all__ = ['STRETCH_PIECES', 'TAIL_PIECES', 'TAIL_BRAKES', 'JOIN_TOLERANCE', 'Stretch',
           'braking_distance', 'timed_part', 'Stretches', 'MotionStream']

# Pieces committed per stretch (a G64 program line is two: its chord and a
# blend): some 0.3 s of timing on a loaded core for the bench program.
STRETCH_PIECES = 4096
# The look-ahead beyond them: at least this many pieces, and at least
# TAIL_BRAKES braking distances from the top speed.
TAIL_PIECES = 1024
TAIL_BRAKES = 2.0
# Where two parts meet, the knot each computed for itself agrees within
# these (time s, positions m, velocities m/s, accelerations m/s^2, tool
# points m); the later part then starts on the earlier one's knot.  The
# accelerations differ most: rho'' v^2 + rho' s_ddot with s_ddot the
# profiles' zero end and start acceleration up to Ruckig's round-off (6e-9
# m/s^2 seen on bench/program_scale.py); in the first interval's quintic
# such a difference moves the tool by about da h^2 / 10, 1e-14 m at h = 4 ms.
JOIN_TOLERANCE = {'times': 0.0, 'positions': 1e-9, 'velocities': 1e-7,
                  'accelerations': 1e-5, 'tool_points': 1e-9}


def braking_distance(speed: float, acceleration: float, jerk: float) -> float:
    """Path length (m) a jerk-limited stop from ``speed`` (m/s) needs, at most.

    (v / 2) (v / a + a / j) at the limits (m/s^2, m/s^3); a time scaling of
    the limits by k (v / k, a / k^2, j / k^3) leaves it as it is.
    """
    return 0.5 * speed * (speed / acceleration + acceleration / jerk)


class Stretch(NamedTuple):
    """One committed part of the motion.

    ``samples``: its setpoints in the motion's path time (s from the start of
    the motion), the first knot the last of the part before; ``timed``: its
    :class:`~pkm_control.planning.timing.TimedPath` (pieces ``first`` ..
    ``stop - 1`` of the path); ``chord_error`` (m) of its setpoints;
    ``rest``: it ends at rest before the path's end (the next stretch could
    not continue at speed); ``last``: it ends the motion.
    """

    samples: JointSamples
    timed: TimedPath
    first: int
    stop: int
    chord_error: float
    rest: bool
    last: bool


def timed_part(timed: TimedPath, first_zone: int, stop_zone: int) -> tuple:
    """Zones ``first_zone`` .. ``stop_zone - 1`` of a timed path: (first piece, stop, TimedPath).

    Piece and zone indices of the part start at 0, its path coordinates
    at its first piece (:meth:`~pkm_control.planning.blending.BlendedPath.pieces`).
    """
    z = timed.zones
    p0, p1 = int(z.first[first_zone]), int(z.last[stop_zone - 1]) + 1
    zones = Zones(first=z.first[first_zone:stop_zone] - p0,
                  last=z.last[first_zone:stop_zone] - p0,
                  zone_of=z.zone_of[p0:p1] - first_zone,
                  offsets=z.offsets[first_zone:stop_zone] - z.offsets[first_zone],
                  lengths=z.lengths[first_zone:stop_zone],
                  caps=z.caps[first_zone:stop_zone],
                  accelerations=z.accelerations[first_zone:stop_zone],
                  jerks=z.jerks[first_zone:stop_zone],
                  v_start=z.v_start[first_zone:stop_zone], v_end=z.v_end[first_zone:stop_zone],
                  start_stop=z.start_stop[first_zone:stop_zone],
                  end_stop=z.end_stop[first_zone:stop_zone],
                  spans=z.spans[first_zone:stop_zone] - z.spans[first_zone])
    p = timed.profiles
    rows = slice(first_zone, stop_zone)
    profiles = dataclasses.replace(p, durations=p.durations[rows], jerks=p.jerks[rows],
                                   acc=p.acc[rows], vel=p.vel[rows], pos=p.pos[rows],
                                   lengths=p.lengths[rows])
    return p0, p1, TimedPath(zones, profiles, timed.caps[p0:p1], timed.scale[p0:p1],
                             timed.limit[p0:p1], timed.held[p0:p1])


class _Held(NamedTuple):
    """A timed part not committed yet (pieces ``first`` .. ``stop - 1``), placed or not."""

    timed: TimedPath
    first: int
    stop: int
    placed: Optional[tuple] = None  # (JointSamples from 0 s, chord error)


class Stretches:
    """Iterates the committed :class:`Stretch` es of a certified path (see the module docstring).

    :param timer: The machine's :class:`~pkm_control.planning.timing.Timer`.
    :param placer: Its :class:`~pkm_control.planning.setpoints.SetpointPlacer`.
    :param path: The certified executed path
        (:class:`~pkm_control.planning.blending.BlendedPath`).
    :param feed: The speed limit (m/s), one or one per piece.
    :param zp: The Z slide along the path, or None.
    :raises TimingError: from ``next``, as the whole-path timing raises it;
        the parts before it stand (a controlled stop is the caller's).
    """

    def __init__(self, timer, placer, path, feed, zp=None, stretch_pieces: int = STRETCH_PIECES,
                 tail_pieces: int = TAIL_PIECES):
        if stretch_pieces < 1 or tail_pieces < 1:
            raise ValueError(f'stretch_pieces {stretch_pieces} and tail_pieces {tail_pieces} '
                             f'must be >= 1')
        cfg = timer.config
        self._timer, self._placer = timer, placer
        self._path, self._zp = path, zp
        self._feed = np.broadcast_to(np.asarray(feed, dtype=float), (path.count,))
        self._stretch_pieces, self._tail_pieces = int(stretch_pieces), int(tail_pieces)
        top = float(self._feed.max())
        self._tail_length = TAIL_BRAKES * braking_distance(top, cfg.max_tool_acceleration,
                                                           cfg.max_tool_jerk)
        self._ends = path.offsets + path.lengths
        self._next = 0            # first piece of the next stretch
        self._speed = 0.0         # the tool speed there (m/s)
        self._time = 0.0          # its path time (s)
        self._slowing = None      # (scale, limit, held) of the pieces ahead, the last stretch's
        self._held: Optional[_Held] = None
        self._knot = None         # the last committed knot (time, positions, vel, acc, point, seg)
        self.rests = 0            # stretches that ended at rest before the path's end
        self.done = False

    def __iter__(self):
        return self

    def __next__(self) -> Stretch:
        if self.done:
            raise StopIteration
        try:
            held = self._time_stretch()
        except StartSpeedError:
            if self._held is None:  # pragma: no cover - only a continuation has a speed
                raise
            held = self._held
            self._held, self._slowing = None, None
            self.rests += 1
        return self._commit(held)

    # ------------------------------------------------------------------ stretches
    def _bounds(self, a: int) -> tuple:
        """(commit stop c, stretch stop e) of the stretch from piece ``a``."""
        count = self._path.count
        c = a + self._stretch_pieces
        if c >= count:
            return count, count
        e = max(c + self._tail_pieces,
                int(np.searchsorted(self._ends, self._path.offsets[c] + self._tail_length)) + 1)
        if e >= count:
            return count, count  # the rest fits in the look-ahead: time it to the end
        return c, e

    def _time_stretch(self, hold: bool = True) -> _Held:
        """Time the next stretch; keep its tail; return its part to commit, placed.

        As the guard does for a whole path, a part whose setpoints cannot
        be placed is timed again without the held pieces' caps
        (:meth:`~pkm_control.planning.timing.Timer.time`'s ``hold``).
        """
        a = self._next
        c, e = self._bounds(a)
        path = self._path.pieces(a, e, end_at_rest=True)
        zp = None if self._zp is None else self._zp.pieces(a, e)
        breaks = None
        if c < e:
            breaks = np.zeros(e - a, dtype=bool)
            breaks[c - a - 1] = True
        slowing = None
        if self._slowing is not None:
            scale, limit, held = self._slowing
            n = min(len(scale), e - a)
            slowing = (np.concatenate([scale[:n], np.ones(e - a - n)]),
                       np.concatenate([limit[:n], np.zeros(e - a - n, dtype=np.int64)]),
                       np.concatenate([held[:n], np.full(e - a - n, np.inf)]))
        timed = self._timer.time(path, self._feed[a:e], zp, start_speed=self._speed,
                                 breaks=breaks, slowing=slowing, hold=hold)
        zones = len(timed.zones.lengths)
        committed = int(timed.zones.zone_of[c - a - 1]) + 1
        _, _, part = timed_part(timed, 0, committed)
        if committed < zones:
            _, _, tail = timed_part(timed, committed, zones)
            self._held = _Held(tail, c, e)
            self._slowing = (timed.scale[c - a:], timed.limit[c - a:], timed.held[c - a:])
        else:
            self._held, self._slowing = None, None
        held = _Held(part, a, c)
        try:
            return held._replace(placed=self._place(held))
        except TimingError:
            if not hold or not np.isfinite(timed.held).any():
                raise
            return self._time_stretch(hold=False)

    def _place(self, held: _Held) -> tuple:
        """(setpoints from 0 s, chord error) of a timed part."""
        path = self._path.pieces(held.first, held.stop, end_at_rest=held.timed.zones.end_stop[-1])
        zp = None if self._zp is None else self._zp.pieces(held.first, held.stop)
        return self._placer.place(path, held.timed, zp)

    def _commit(self, held: _Held) -> Stretch:
        """Hand a part on (its setpoints placed now if they were not)."""
        samples, chord_error = held.placed or self._place(held)
        times = np.round((self._time + samples.times) / TIME_QUANTUM) * TIME_QUANTUM
        samples = dataclasses.replace(samples, times=times)
        if self._knot is not None:
            samples = self._joined(samples)
        last = held.stop >= self._path.count
        rest = not last and bool(held.timed.zones.end_stop[-1])
        self._next = held.stop
        self._speed = 0.0 if rest else float(held.timed.zones.v_end[-1])
        self._time = float(times[-1])
        self._knot = tuple(getattr(samples, name)[-1].copy() for name in SAMPLE_FIELDS)
        self.done = last
        return Stretch(samples, held.timed, held.first, held.stop, chord_error, rest, last)

    def _joined(self, samples: JointSamples) -> JointSamples:
        """``samples`` with their first knot the last committed one (equal up to round-off)."""
        for name, value in zip(SAMPLE_FIELDS, self._knot):
            mine = getattr(samples, name)[0]
            if name != 'segments':
                gap = float(np.max(np.abs(mine - value)))
                if not gap <= JOIN_TOLERANCE[name]:
                    raise TimingError(GuardCode.TIMING_FAILED, f'stretch join: the knot\'s '
                                      f'{name} differ by {gap:.3e}')
        arrays = {name: getattr(samples, name).copy() for name in SAMPLE_FIELDS}
        for name, value in zip(SAMPLE_FIELDS, self._knot):
            arrays[name][0] = value
        return dataclasses.replace(samples, **arrays)


def _moving(samples: JointSamples) -> bool:
    """Whether the motion moves at its last knot (a window may end there: windows.py)."""
    return bool(np.any(samples.velocities[-1] != 0.0) or np.any(samples.accelerations[-1] != 0.0))


class MotionStream:
    """The setpoints of a certified motion, in chunks, as its stretches are timed.

    A motion of parts one after the other (``sources``, each starting at rest
    where the one before ends, or continuing it): an admitted part's
    :class:`~pkm_control.planning.verdict.JointSamples`, or a
    :class:`Stretches` (or another MotionStream) that times its part a
    stretch at a time.  :meth:`next_chunk` gives the next chunk in the
    motion's path time (s from its start): its first knot is the last knot
    of the chunk before (the first chunk's the motion's start), and it never
    ends at rest before the motion's end, so that it can be cut into windows
    (:func:`~pkm_control.planning.windows.cut_windows`) that the follower
    appends to the running motion.

    ``duration`` (s) is the path time covered so far, ``setpoints`` the
    knots handed out, ``chord_error_max`` (m) the largest chord error of
    the stretches, ``rests`` the stretches that ended at rest for want of a
    join (:class:`Stretches`).
    """

    def __init__(self, sources, chord_error: float = 0.0):
        self._sources = list(sources)
        self._offset = 0.0       # path time (s) where the current source started
        self._last = None        # the last knot handed out, as a one-knot JointSamples
        self.duration = 0.0
        self.setpoints = 0
        self.chord_error_max = float(chord_error)
        self._rests = 0
        self._replay = None

    @property
    def done(self) -> bool:
        """Every chunk has been handed out."""
        return not self._sources and self._replay is None

    def replay(self, chunk: JointSamples) -> None:
        """Hand ``chunk``, the one :meth:`next_chunk` gave last, out again first.

        A stream that is a part of a longer motion (its first chunk already
        taken for the part's verdict) is then a source like any other.
        """
        self._replay = chunk

    @property
    def rests(self) -> int:
        """Stretches of this motion that ended at rest for want of a join, so far."""
        return self._rests + sum(s.rests for s in self._sources
                                 if not isinstance(s, JointSamples))

    def next_chunk(self) -> Optional[JointSamples]:
        """The next chunk (see the class docstring), or None when the motion is done.

        :raises TimingError: as the stretches raise it; what was handed out
            before stands (stopping on it is the caller's).
        """
        if self._replay is not None:
            chunk, self._replay = self._replay, None
            return chunk
        # Each piece starts on the knot the one before ends on (a later
        # chunk's first, the last one handed out).
        pieces = [] if self._last is None else [self._last]
        pulled = False
        while self._sources:
            raw = self._pull()
            if raw is None:
                continue
            pieces.append(raw)
            pulled = True
            if _moving(raw) and self._sources:
                break
        if not pulled:
            return None
        chunk = join_samples(pieces)
        self.setpoints += len(chunk.times) - (self._last is not None)
        self._last = _last_knot(chunk)
        self.duration = float(chunk.times[-1])
        return chunk

    def _pull(self) -> Optional[JointSamples]:
        """The current source's next piece in motion time, or None if it had no more."""
        source = self._sources[0]
        if isinstance(source, JointSamples):
            raw, finished = source, True
        elif isinstance(source, MotionStream):
            raw = source.next_chunk()
            finished = source.done
        else:
            stretch = next(source, None)
            raw = None if stretch is None else stretch.samples
            if stretch is not None:
                self.chord_error_max = max(self.chord_error_max, stretch.chord_error)
            finished = source.done
        if finished:
            self._sources.pop(0)
            if not isinstance(source, JointSamples):
                self._rests += source.rests
                self.chord_error_max = max(self.chord_error_max,
                                           getattr(source, 'chord_error_max', 0.0))
        if raw is None:
            self._offset = self.duration
            return None
        moved = dataclasses.replace(raw, times=np.round((self._offset + raw.times)
                                                        / TIME_QUANTUM) * TIME_QUANTUM)
        self.duration = float(moved.times[-1])
        if finished:
            self._offset = self.duration
        return moved


def _last_knot(samples: JointSamples) -> JointSamples:
    """The last knot of ``samples`` as a one-knot JointSamples (copies)."""
    return JointSamples(*(getattr(samples, name)[-1:].copy() for name in SAMPLE_FIELDS))
