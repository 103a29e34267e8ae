"""Time parameterisation: joint rates along the timed path, scaled into the joint limits.

Plain numpy, no ROS.  The joint rates follow exactly from the path
derivatives of the closed-form IK (:func:`pkm_control.kinematics.path_derivatives`):
rho_dot = rho' s_dot, rho_ddot = rho'' s_dot^2 + rho' s_ddot, rho_dddot =
rho''' s_dot^3 + 3 rho'' s_dot s_ddot + rho' s_dddot, with rho' = J^-1 t
and the curvature and its derivative in rho'' and rho'''.  They are
evaluated on a dense grid of every profile phase and of every blend, the
blends' grid refined where their curvature makes the rates change fast
(:func:`blend_grid_rates`); where
a joint limit would be exceeded the pieces concerned are slowed by the
time scaling that brings their worst ratio back to 1 (velocity ~ 1/k,
acceleration ~ 1/k^2, jerk ~ 1/k^3, applied to their cap and limits: exact
for Ruckig's time-optimal profile of a lone zone), with ``LIMIT_MARGIN``
for what lies between grid points, and planned again; after
``TIMING_ROUNDS`` rounds a motion between two stops that still exceeds a
limit is slowed as a whole by that time scaling, which is exact.  All
zones are timed at once; the grid is evaluated by the numba kernels of
:mod:`~pkm_control.planning.kernels` (the blends' refinement, a few points,
in numpy), and zones that come back unchanged between rounds keep their
Ruckig profile.
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import numpy as np

from pkm_control import kinematics as kin
from pkm_control.planning.blending import ARC_CELLS, BLEND
from pkm_control.planning.checks import MIN_SEGMENT
from pkm_control.planning import geometry_kernels, kernels
from pkm_control.planning.codes import GuardCode
from pkm_control.planning.config import MachineStep
from pkm_control.planning.profiles import PROFILE_INPUTS, PathProfiles, ProfileMaker, \
    TimingError, Zones, plan_zones, zone_matches
from pkm_control.planning.zaxis import Z_LIMIT_BASE, z_caps_and_scales

__all__ = ['LIMIT_MARGIN', 'TIMING_ROUNDS', 'KAPPA_MARGIN', 'JOINT_LIMITS', 'PieceGeometry',
           'JointRates', 'GRID_CHANGE', 'zone_geometry', 'path_derivatives_at', 'joint_rates',
           'time_scale', 'blend_grid_rates', 'TimedPath', 'TimingSummary', 'Timer',
           'START_SPEED_SLACK', 'StartSpeedError']

# Joint-rate limits are verified on grid points; the feed is scaled to leave
# this relative margin for the rates between them (they change by far less
# than 1 % between grid points spaced sample_spacing apart on a profile
# phase, and by about GRID_CHANGE at most between a blend's refined ones).
LIMIT_MARGIN = 0.01
# Rounds of local slowing before a motion between stops is slowed as a whole.
TIMING_ROUNDS = 6
# The blend speed cap keeps kappa v^2 this far below max_tool_acceleration
# (kappa_max is sampled on SHAPE_POINTS points of the blend).
KAPPA_MARGIN = 0.01
# The joint limits of GuardConfig in the order of the ratios (row of the
# limits array: velocity, acceleration, jerk).
JOINT_LIMITS = ('max_joint_velocity', 'max_joint_acceleration', 'max_joint_jerk')
_SLOWED = 1.0 + 1e-9  # a time scaling above this slows
# The blends' verification grid (blend_grid_rates): a cell is split where a
# joint rate can change across it by more than this fraction of its limit,
# into at most GRID_SPLIT cells per round, for at most GRID_ROUNDS rounds.
GRID_CHANGE = LIMIT_MARGIN
GRID_SPLIT = 8
GRID_ROUNDS = 8
# Cells of the blends' refinement evaluated at once (about 10 kB each).
REFINE_BATCH = 20000


# A piece counts as held below its cap when its zone's top speed is below
# the cap by more than this fraction.
HELD_MARGIN = 1e-6
# A start speed is kept when the first knot's comes out within this fraction
# of it (round-off of the passes).
START_SPEED_SLACK = 1e-12


class StartSpeedError(TimingError):
    """A path cannot be timed from the speed it is to start at (a stretch's join)."""

    def __init__(self, start_speed: float, why: str):
        super().__init__(GuardCode.TIMING_FAILED,
                         f'cannot continue at {start_speed:.6g} m/s: {why}')
        self.start_speed = float(start_speed)


class PieceGeometry(NamedTuple):
    """The executed path at some path coordinates: pieces and differential geometry ({w})."""

    pieces: np.ndarray          # (N,)
    points: np.ndarray          # (N, 2) (m)
    tangents: np.ndarray        # unit, (N, 2)
    curvatures: np.ndarray      # kappa (1/m, + = left turn), (N,)
    curvature_rates: np.ndarray  # dkappa/ds (1/m^2), (N,)


class JointRates(NamedTuple):
    """The timed motion at some instants: tool points and the joints' motion."""

    points: np.ndarray         # tool points in {w} (m), (N, 2)
    joints: np.ndarray         # rho (m), (N, 2)
    velocities: np.ndarray     # m/s, (N, 2)
    accelerations: np.ndarray  # m/s^2, (N, 2)
    jerks: np.ndarray          # m/s^3, (N, 2)
    speeds: np.ndarray         # tool speed s_dot (m/s), (N,)
    pieces: np.ndarray         # piece of the executed path, (N,)


def zone_geometry(path, zones: Zones, zone, s) -> PieceGeometry:
    """The path at ``s`` (m from the start of zone ``zone``, per point)."""
    u = zones.offsets[zone] + s
    piece = path.piece_at(u, zones.first[zone], zones.last[zone])
    return PieceGeometry(piece, *path.geometry(piece, u - path.offsets[piece]))


def path_derivatives_at(geometry, work_area, at: PieceGeometry):
    """The joints' arc-length derivatives rho', rho'', rho''' along the path at ``at``.

    :return: A :class:`~pkm_control.kinematics.PathDerivatives` (joints in m,
        derivatives in m/m, 1/m, 1/m^2), each (N, 2).
    """
    # Rotations keep unit tangents and the sign of the curvature.
    points_b = work_area.to_base(at.points)
    tangents_b = at.tangents @ work_area.rotation.T
    if at.curvatures.any() or at.curvature_rates.any():
        return geometry_kernels.path_derivatives_of(geometry, points_b, tangents_b,
                                                    at.curvatures, at.curvature_rates)
    return geometry_kernels.path_derivatives_of(geometry, points_b, tangents_b)


def _rates(d, sd, sdd, sddd):
    """Joint velocities, accelerations and jerks from path derivatives and the s-motion."""
    vel = d.d1 * sd[:, None]
    acc = d.d2 * (sd * sd)[:, None] + d.d1 * sdd[:, None]
    jerk = (d.d3 * (sd ** 3)[:, None] + 3.0 * d.d2 * (sd * sdd)[:, None]
            + d.d1 * sddd[:, None])
    return vel, acc, jerk


def joint_rates(geometry, work_area, path, zones, prof: PathProfiles, zone, times,
                phase=None, at: PieceGeometry = None) -> JointRates:
    """The joints' motion at ``times`` (s from the start of zone ``zone``, per point).

    :param geometry: The machine's :class:`~pkm_control.kinematics.Geometry`.
    :param work_area: Its :class:`~pkm_control.kinematics.WorkArea` ({w} in {b}).
    :param phase: If given, ``times`` are into this profile phase.
    :param at: The path's :class:`PieceGeometry` there when known already.
    """
    if phase is None:
        s, sd, sdd, sddd = prof.state(zone, times)
    else:
        s, sd, sdd, sddd = prof.state_in(zone, phase, times)
    if at is None:
        at = zone_geometry(path, zones, zone, s)
    d = path_derivatives_at(geometry, work_area, at)
    return JointRates(at.points, d.joints, *_rates(d, sd, sdd, sddd), sd, at.pieces)


def time_scale(vel, acc, jerk, limits):
    """Per point, the time scalings that bring each joint rate to its limit, (N, 6).

    |v| / v_max, sqrt(|a| / a_max), cbrt(|j| / j_max) per joint, columns
    JOINT_LIMITS index * 2 + joint; ``limits`` (3, 2) as in JOINT_LIMITS.
    """
    return np.concatenate([np.abs(vel) / limits[0], np.sqrt(np.abs(acc) / limits[1]),
                           np.cbrt(np.abs(jerk) / limits[2])], axis=1)


class _GridPoints(NamedTuple):
    """Points of a blend's verification grid and the timed motion there.

    Piece and Bezier parameter u; the joints' path derivatives ``d`` (3, N,
    2); the s-motion's |s_dot|, |s_ddot|, |s_dddot| ``motion`` (3, N); the
    joint rates over their limits ``rates`` (3, N, 2); the rates themselves
    (vel, acc, jerk), (N, 2) each; the largest time scaling ``scale`` (N,)
    they need.
    """

    piece: np.ndarray
    u: np.ndarray
    d: np.ndarray
    motion: np.ndarray
    rates: np.ndarray
    vel: np.ndarray
    acc: np.ndarray
    jerk: np.ndarray
    scale: np.ndarray

    def take(self, index) -> '_GridPoints':
        """The points at ``index``."""
        return _GridPoints(self.piece[index], self.u[index], self.d[:, index],
                           self.motion[:, index], self.rates[:, index], self.vel[index],
                           self.acc[index], self.jerk[index], self.scale[index])


def _grid_points(geometry, work_area, path, zones, prof, limits, piece, u) -> _GridPoints:
    """The timed motion at Bezier parameters ``u`` of blend pieces ``piece``."""
    local, *shape = path.blend_geometry(piece, u)
    z = zones.zone_of[piece]
    _, sd, sdd, sddd = prof.state(z, prof.time_at(z, path.offsets[piece] - zones.offsets[z]
                                                  + local))
    d = path_derivatives_at(geometry, work_area, PieceGeometry(piece, *shape))
    vel, acc, jerk = _rates(d, sd, sdd, sddd)
    rates = np.stack([np.abs(vel), np.abs(acc), np.abs(jerk)]) / limits[:, None, :]
    with np.errstate(invalid='ignore'):
        scale = np.nan_to_num(_scale(rates).max(axis=1))
    return _GridPoints(piece, u, np.stack([d.d1, d.d2, d.d3]),
                       np.abs(np.stack([sd, sdd, sddd])), rates, vel, acc, jerk, scale)


def _scale(rates):
    """Time scalings (N, 2) that joint rates over their limits (3, N, 2) need."""
    return np.maximum(np.maximum(rates[0], np.sqrt(rates[1])), np.cbrt(rates[2]))


def _kernel_points(piece, u, rows, limits) -> _GridPoints:
    """Grid points from kernels.blend_grid's split rows (derivatives, motion, rates)."""
    d = rows[:, :6].reshape(-1, 3, 2).transpose(1, 0, 2)
    vel, acc, jerk = rows[:, 9:11], rows[:, 11:13], rows[:, 13:15]
    rates = np.stack([np.abs(vel), np.abs(acc), np.abs(jerk)]) / limits[:, None, :]
    with np.errstate(invalid='ignore'):
        scale = np.nan_to_num(_scale(rates).max(axis=1))
    return _GridPoints(piece, u, d, rows[:, 6:9].T, rates, vel, acc, jerk, scale)


def _piece_scales(colmax):
    """Per piece (P,) the largest time scaling of its rate maxima (P, 6), and its column."""
    scales = np.empty(len(colmax))
    limit = np.empty(len(colmax), dtype=np.int64)
    kernels.piece_scales(colmax, scales, limit)
    return scales, limit


def _cell_change(a: _GridPoints, b: _GridPoints, limits):
    """How much the joint rates can change across cells [a, b], over their limits (3, K, 2).

    The change of the rates' path factors rho', rho'', rho''' from a to b
    at the cell's largest |s_dot|, |s_ddot|, |s_dddot| (the s-motion itself
    is smooth within a profile phase: the phase grid resolves it).
    """
    dd = np.abs(b.d - a.d)
    v, acc, j = np.maximum(a.motion, b.motion)[:, :, None]
    return np.stack([dd[0] * v,
                     dd[1] * v * v + dd[0] * acc,
                     dd[2] * v ** 3 + 3.0 * dd[1] * v * acc + dd[0] * j]) / limits[:, None, :]


def _concat(*parts) -> _GridPoints:
    """Grid points one after the other."""
    return _GridPoints(*(np.concatenate(field, axis=1 if k in (2, 3, 4) else 0)
                         for k, field in enumerate(zip(*parts))))


def blend_grid_rates(geometry, work_area, path, zones, prof, limits, ratio, split):
    """Joint rates on the blends' verification grid, dense where they change fast.

    The grid starts at each blend's arc-length table (u = k / ARC_CELLS)
    and, round after round, splits each cell across which a joint rate can
    change by more than GRID_CHANGE of its limit (:func:`_cell_change`)
    into up to GRID_SPLIT equal cells in u, as long as the cell could reach
    the largest time scaling of its piece seen so far (``ratio`` (P,),
    raised as points are added) with its larger end's rates plus that
    change.  A sharp blend's curvature rate, and so
    the joint jerk, peaks within a small part of it: there the grid gets
    fine enough for the rates to change by little more than GRID_CHANGE
    between neighbours, so that the peak between them exceeds the larger
    by about a quarter of that, well inside LIMIT_MARGIN.

    The table's points and the first round's choice of cells are
    :func:`~pkm_control.planning.kernels.blend_grid`'s; this adds the
    points of the refinement.

    :param ratio: Per piece, the largest time scaling on the phase grid and
        the table's points.
    :param split: The cells the first round splits: (piece, k, largest
        change over GRID_CHANGE) rows, the cell running from u = k /
        ARC_CELLS to (k + 1) / ARC_CELLS.
    :return: (velocities, accelerations, jerks (N, 2) each, pieces (N,)) at
        the added points.
    """
    ratio = ratio.copy()
    # In batches of cells, each piece's cells in one batch: a piece's grid
    # depends on its own cells and ratio only, so the points come out the
    # same, and the refinement's memory stays that of a batch.
    pieces = split[:, 0]
    cuts = np.flatnonzero(pieces[1:] != pieces[:-1]) + 1  # where a piece's cells begin
    starts = cuts[np.diff(np.concatenate([[0], cuts]) // REFINE_BATCH) > 0]
    bounds = [0, *starts.tolist(), len(split)]
    found = [_refine(geometry, work_area, path, zones, prof, limits, ratio, split[a:b])
             for a, b in zip(bounds[:-1], bounds[1:])]
    return tuple(np.concatenate([part[k] for part in found]) for k in range(4))


def _refine(geometry, work_area, path, zones, prof, limits, ratio, split):
    """:func:`blend_grid_rates` on the cells ``split`` (all of their pieces' cells)."""
    piece = split[:, 0].astype(np.int64)
    a, b = (_kernel_points(piece, (split[:, 1] + e) / ARC_CELLS, split[:, 3 + 15 * e:], limits)
            for e in range(2))
    largest = split[:, 2]
    found = []
    for rounds in range(GRID_ROUNDS):
        count = np.minimum(np.ceil(largest / GRID_CHANGE), GRID_SPLIT).astype(np.int64)
        # Cell i gets count_i - 1 new points, its new cells run a, new..., b.
        cell = np.repeat(np.arange(len(count)), count - 1)
        step = np.arange(len(cell)) - np.repeat(np.cumsum(count - 1) - (count - 1), count - 1)
        new = _grid_points(geometry, work_area, path, zones, prof, limits, a.piece[cell],
                           a.u[cell] + (b.u - a.u)[cell] * (step + 1) / count[cell])
        found.append((new.vel, new.acc, new.jerk, new.piece))
        if rounds == GRID_ROUNDS - 1:
            break
        # The cells' ends in order: a_i, its new points, b_i, indices into (a, new, b).
        n, extra = len(count), len(cell)
        row = np.repeat(np.arange(n), count + 1)
        at = np.arange(len(row)) - np.repeat(np.cumsum(count + 1) - (count + 1), count + 1)
        start = np.cumsum(count - 1) - (count - 1)
        order = np.where(at == 0, row, np.where(at == count[row], n + extra + row,
                                                n + start[row] + at - 1))
        inner = np.flatnonzero(row[:-1] == row[1:])
        joined = _concat(a, new, b)
        a, b = joined.take(order[inner]), joined.take(order[inner + 1])
        np.maximum.at(ratio, new.piece, new.scale)
        with np.errstate(invalid='ignore'):
            change = _cell_change(a, b, limits)
            largest = change.max(axis=(0, 2))
            split = np.flatnonzero(largest > GRID_CHANGE)
            reach = _scale(np.maximum(a.rates[:, split], b.rates[:, split])
                           + change[:, split]).max(axis=1)
            split = split[reach > ratio[a.piece[split]]]
        if not len(split):
            break
        a, b, largest = a.take(split), b.take(split), largest[split]
    return tuple(np.concatenate([part[k] for part in found]) for k in range(4))


def _distinct(poses) -> int:
    """How many different poses ``poses`` holds: pieces' poses never decrease along the path."""
    return int(np.count_nonzero(poses[1:] != poses[:-1])) + 1 if len(poses) else 0


@dataclasses.dataclass
class _GridWork:
    """What the rounds of :meth:`Timer.time` carry from one to the next.

    ``colmax`` (P, 6): per piece, the largest joint rates over their limits
    on its grid (JOINT_LIMITS index * 2 + joint); ``redo`` (Z,): the zones
    whose pieces are evaluated this round (None: all); ``split_rows``: the
    room the blends' first refinement round needed last time; ``first``:
    this is the first round; ``unrefined``: it left pieces that need
    slowing without the blends' refinement (the next round does all).
    """

    colmax: np.ndarray
    redo: np.ndarray | None = None
    split_rows: int = 0
    first: bool = True
    unrefined: bool = False


def _same_zones(before: Zones, zones: Zones) -> np.ndarray:
    """Per zone of ``zones``: whether ``before`` had it (same pieces, same profile inputs).

    Ruckig is deterministic, so such a zone has the same profile, and its
    pieces the same rates, as in the round before.
    """
    return zone_matches(before, zones, ('last',) + PROFILE_INPUTS)[1]


class TimedPath(NamedTuple):
    """The outcome of :meth:`Timer.time`: zones, their profiles and the slowing."""

    zones: Zones
    profiles: PathProfiles
    caps: np.ndarray    # per piece, the speed cap before slowing (m/s)
    scale: np.ndarray   # per piece, the time scaling the joint limits needed (>= 1)
    limit: np.ndarray   # per piece, which limit decided it (JOINT_LIMITS index * 2 + slider,
    #                     Z_LIMIT_BASE + JOINT_LIMITS index for the Z slide)
    held: np.ndarray    # per piece, a speed cap (m/s) for pieces the knots around them held
    #                     below their cap when they needed slowing (inf elsewhere)


class TimingSummary(NamedTuple):
    """What the Verdict says of an admitted motion's timing."""

    feed_used: float    # m/s
    feed_limited: bool
    limiting: str       # e.g. 'max_joint_velocity[1]', '' if not limited
    peak_speed: float   # m/s
    message: str


class Timer(MachineStep):
    """Times executed paths of one machine within the tool and joint limits."""

    def __init__(self, config, geometry, work_area):
        super().__init__(config, geometry, work_area)
        self.profile_maker = ProfileMaker()
        self._mach = kernels.pack_machine(geometry, work_area, kin.rail_directions(geometry))

    def joint_rates(self, path, zones, prof, zone, times, phase=None, at=None) -> JointRates:
        """:func:`joint_rates` on this machine."""
        return joint_rates(self.geometry, self.work_area, path, zones, prof, zone, times,
                           phase, at)

    def _piece_ratios(self, path, zones, prof, limits, factors, grid: _GridWork):
        """Per piece, the worst joint-limit ratio on the verification grid, and which.

        The ratio is a time-scaling factor (|v|/v_max, sqrt(|a|/a_max),
        cbrt(|j|/j_max)); which is JOINT_LIMITS index * 2 + joint.  The grid
        is every profile phase's (:meth:`PathProfiles.grid`) and, on blends,
        :func:`blend_grid_rates`' (the kernels evaluate all but its
        refinement).  A piece's rates depend on its zone alone (its pieces
        and profile), so only the zones ``grid.redo`` names are evaluated;
        the other pieces keep their row of ``grid.colmax``.

        :param factors: :func:`~pkm_control.planning.kernels.blend_factors`'
            (blends, factors, speeds) of the path.
        """
        redo = grid.redo
        zone, phase, count = prof.grid_counts(self.config.sample_spacing,
                                              None if redo is None else np.flatnonzero(redo))
        colmax = grid.colmax
        if redo is None:
            colmax[:] = 0.0
        else:
            colmax[redo[zones.zone_of]] = 0.0
        mach = self._mach
        pr = kernels.pack_profiles(prof)
        geometry = (path.offsets, path.starts, path.ends)
        bad = kernels.phase_grid(
            zone, phase, count, pr, zones.offsets, zones.first, zones.last, path.kind, *geometry,
            path.tangents, path.lengths, path.corners, path.coeffs, path.tables, mach, limits,
            kernels.GL_X, kernels.GL_W, colmax)
        blends, blend_factors, speeds = factors
        if redo is not None:
            mine = redo[zones.zone_of[blends]]
            blends, blend_factors, speeds = blends[mine], blend_factors[mine], speeds[mine]
        extra = None
        if bad < 0 and len(blends):
            on_phases = _piece_scales(colmax)[0]
            split = np.empty((max(grid.split_rows, 1024 + len(blends) // 16), 33))
            while True:
                bad, cells = kernels.blend_grid(
                    blends, zones.zone_of, zones.offsets, pr, *geometry,
                    path.corners, path.coeffs, path.tables, path.lengths, mach, limits,
                    GRID_CHANGE, blend_factors, speeds, on_phases, colmax, split)
                if cells <= len(split):
                    break
                # Many cells to split: again with room for all (the maxima
                # into colmax come out the same), and that room kept for
                # the next round.
                split = np.empty((cells, 33))
                grid.split_rows = cells
            if bad < 0 and cells:
                ratio = _piece_scales(colmax)[0]
                split = split[:cells]
                if grid.first:
                    # The first round's timing is a guess: where it already
                    # needs slowing, the refinement is left for the round
                    # after, which evaluates every piece again.
                    need = ratio[split[:, 0].astype(np.int64)] * (1.0 + LIMIT_MARGIN) > _SLOWED
                    grid.unrefined = bool(need.any())
                    split = split[~need]
                if len(split):
                    extra = blend_grid_rates(self.geometry, self.work_area, path, zones,
                                             prof, limits, ratio, split)
        if bad >= 0:
            raise TimingError(GuardCode.TIMING_FAILED,
                              f'joint rates on segment {path.poses[bad]} are not finite')
        if extra is not None:
            vel, acc, jerk, piece = extra
            with np.errstate(invalid='ignore'):
                rates = np.concatenate([np.abs(vel) / limits[0], np.abs(acc) / limits[1],
                                        np.abs(jerk) / limits[2]], axis=1)
            if not np.isfinite(rates).all():
                p = int(piece[np.flatnonzero(~np.isfinite(rates).all(axis=1))[0]])
                raise TimingError(GuardCode.TIMING_FAILED,
                                  f'joint rates on segment {path.poses[p]} are not finite')
            np.maximum.at(colmax, piece, rates)
        return _piece_scales(colmax)

    def _blend_factors(self, path, limits):
        """(blends, factors, speeds): :func:`~pkm_control.planning.kernels.blend_factors`."""
        blends = np.flatnonzero(path.kind == BLEND)
        factors = np.empty((len(blends), 6))
        speeds = np.empty(len(blends))
        if len(blends):
            kernels.blend_factors(blends, path.starts, path.ends, path.corners, path.coeffs,
                                  path.tables, path.lengths, self._mach, limits, GRID_CHANGE,
                                  factors, speeds)
        return blends, factors, speeds

    def time(self, path, feed, zp=None, start_speed: float = 0.0, breaks=None,
             slowing=None, hold: bool = True) -> TimedPath:
        """Zones and profiles of ``path`` at ``feed`` (m/s) within every limit.

        :param feed: The speed limit (m/s): one, or one per piece (P,).
        :param zp: The Z slide along the path (:class:`~pkm_control.planning.zaxis.ZPath`),
            or None without one: the feed is then the 3D tool speed and the
            pieces start from the time scaling the Z limits need
            (:func:`~pkm_control.planning.zaxis.z_caps_and_scales`); the
            sliders' rates are checked as without Z.
        :param start_speed: The tool speed at the start (m/s, at zero path
            acceleration); 0 starts at rest, more continues a motion
            (:mod:`~pkm_control.planning.stretches`).
        :param breaks: Per piece, whether a zone ends with it
            (:func:`~pkm_control.planning.profiles.plan_zones`), or None.
        :param slowing: (scale, limit, held) per piece that an earlier timing of
            these pieces needed (:class:`TimedPath`'s), to start the rounds
            from; or None.  The rounds only ever slow further, and every
            piece is verified on the final profiles either way.
        :param hold: Cap the speed of pieces held below their cap (see the
            rounds); False slows by the time scaling alone, as the rounds
            did before that cap: what the guard falls back to when the
            setpoints of a timing with it cannot be placed (on micrometre
            pieces the caps split zones, whose short phases the quintic
            between two knots 0.2 ms apart did not follow within the
            jerk limit; test_guard's property test).
        :raises TimingError: TIMING_FAILED when Ruckig or the joint rates
            fail; :class:`StartSpeedError` when the path cannot be timed from
            ``start_speed``.
        """
        cfg = self.config
        # (limit, slider): the planar kernels check the two sliders.
        limits = np.array([getattr(cfg, name)[:2] for name in JOINT_LIMITS])
        blend = path.kind == BLEND
        with np.errstate(divide='ignore'):
            curve_cap = np.sqrt(cfg.max_tool_acceleration
                                / (path.kappa_max * (1.0 + KAPPA_MARGIN)))
        caps = np.where(blend, np.minimum(feed, curve_cap), feed)
        scale = np.ones(path.count)   # time scaling per piece for the joint limits
        limit = np.zeros(path.count, dtype=np.int64)
        if zp is not None and not zp.constant:
            caps, z_scale, z_which = z_caps_and_scales(zp, caps, feed, cfg)
            scale = z_scale
            limit = np.where(z_which >= 0, Z_LIMIT_BASE + z_which, 0).astype(np.int64)
        held = np.full(path.count, np.inf)  # speed caps of held pieces (m/s)
        if slowing is not None:
            more = slowing[0] > scale
            scale = np.where(more, slowing[0], scale)
            limit = np.where(more, slowing[1], limit)
            if hold:
                held = np.array(slowing[2], dtype=float)
        spans = np.concatenate([[0], np.cumsum(path.stop[:-1])])
        tiny = MIN_SEGMENT * self.geometry.strut_length
        factors = self._blend_factors(path, limits)
        grid = _GridWork(np.zeros((path.count, 6)))
        zones = prof = None
        for rounds in range(TIMING_ROUNDS + 1):
            before = zones
            zones = plan_zones(path, np.minimum(caps / scale, held),
                               cfg.max_tool_acceleration / scale ** 2,
                               cfg.max_tool_jerk / scale ** 3, tiny, start_speed, breaks)
            # Most zones come back unchanged: they keep their profile.
            prof = self.profile_maker.profiles(zones, None if before is None else (before, prof))
            grid.first = before is None
            grid.redo = None if grid.first or grid.unrefined else ~_same_zones(before, zones)
            grid.unrefined = False  # the first round's shortcut may set it
            ratio, worst = self._piece_ratios(path, zones, prof, limits, factors, grid)
            factor = ratio * (1.0 + LIMIT_MARGIN)
            over = factor > _SLOWED
            if not over.any():
                break
            limit[over] = worst[over]
            if rounds == TIMING_ROUNDS:
                # The exact fallback: slow each offending motion between stops as a whole.
                span_factor = np.ones(int(spans[-1]) + 1)
                np.maximum.at(span_factor, spans[over], factor[over])
                if start_speed > 0.0 and span_factor[0] > 1.0:
                    raise StartSpeedError(start_speed, 'the joint limits slow the motion '
                                          'from its start as a whole')
                prof = prof.slowed(span_factor[zones.spans])
                for span in np.flatnonzero(span_factor > 1.0):
                    # Pieces slowed only with their span: by its worst limit.
                    members = spans == span
                    worst_piece = np.flatnonzero(members)[np.argmax(factor[members])]
                    limit[members & (scale <= _SLOWED)] = limit[worst_piece]
                scale *= span_factor[spans]
                break
            # A piece that its neighbours' knots hold below its cap is slowed
            # by a lower cap only once the cap is below its speed: its speed
            # is capped at the one its zone reached over the factor too
            # (else such a piece took many rounds, and then its whole
            # motion was slowed as one).  Only such a piece: one that runs
            # at its cap is slowed by the scaling alone, as before.
            if hold:
                k = np.flatnonzero(over)
                peak = prof.speed_range()[1][zones.zone_of[k]]
                below = peak < caps[k] / scale[k] * (1.0 - HELD_MARGIN)
                k, peak = k[below], peak[below]
                held[k] = np.minimum(held[k], peak / factor[k])
            scale[over] *= factor[over]
        if start_speed > 0.0 and not zones.v_start[0] >= start_speed * (1.0 - START_SPEED_SLACK):
            raise StartSpeedError(start_speed, f'the pieces ahead allow '
                                  f'{zones.v_start[0]:.6g} m/s there')
        return TimedPath(zones, prof, caps, scale, limit, held)

    def summary(self, path, feed, timed: TimedPath, samples) -> TimingSummary:
        """The feed used, what limited it and the Verdict's message.

        :param samples: The motion's :class:`~pkm_control.planning.verdict.JointSamples`.
        """
        cfg = self.config
        scale, limit = timed.scale, timed.limit
        # As with exact stops, the feed used is the requested one over the
        # largest time scaling the joint limits needed (on a blend that also
        # runs slower for its curvature, the speed there is lower still).
        # With a feed per piece (per-segment feeds), the least of the feeds
        # over their scalings, on the piece that has it.
        slowed = scale > _SLOWED
        feeds = np.broadcast_to(np.asarray(feed, dtype=float), scale.shape)
        per_segment = feeds.min() != feeds.max()
        used = feeds / scale
        feed_used = float(used.min())
        peak_speed = float(timed.profiles.speed_range()[1].max())
        feed = float(feeds[np.argmin(used)]) if per_segment else float(feeds.max())
        if slowed.any():
            k = int(np.argmin(used)) if per_segment else int(np.argmax(scale))
            if limit[k] >= Z_LIMIT_BASE:
                which, joint = int(limit[k]) - Z_LIMIT_BASE, 2
                axis = 'the Z slide'
            else:
                which, joint = divmod(int(limit[k]), 2)
                axis = f'slider {joint + 1}'
            name = JOINT_LIMITS[which]
            limiting = f'{name}[{joint}]'
            message = (f'accepted: feed limited by {name} of {axis} to '
                       f'{feed_used:.6g} m/s on segment {path.poses[k]} (requested '
                       f'{feed:.6g} m/s; {_distinct(path.poses[slowed])} of '
                       f'{_distinct(path.poses)} segments slowed)')
        elif per_segment:
            limiting = ''
            message = (f'accepted at per-segment feeds {feeds.min():.6g} to '
                       f'{feeds.max():.6g} m/s')
        else:
            limiting = ''
            message = f'accepted at feed {feed:.6g} m/s'
        message += (f', {path.total_length:.6f} m in {samples.times[-1]:.3f} s, '
                    f'{len(samples.times)} setpoints')
        if path.blend_count:
            blend = path.kind == BLEND
            corner_speeds = np.minimum(timed.caps / scale, timed.held)[blend]
            slowest = int(np.flatnonzero(blend)[np.argmin(corner_speeds)])
            message += (f', {path.blend_count} corners blended within '
                        f'{cfg.blend_tolerance:g} m (slowest {corner_speeds.min():.3g} m/s at '
                        f'segment {path.poses[slowest]}), {path.stop_count - 1} exact stops')
        return TimingSummary(feed_used, bool(slowed.any()), limiting, peak_speed, message)
