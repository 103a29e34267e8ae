"""Corner blending of polyline tool paths (the G64 P idea), plain numpy, no ROS.

A polyline start -> pose 0 -> pose 1 ... is turned into the path that is
actually executed: a sequence of *pieces*, straight lines and blend curves.
Everything is in the workpiece frame {w} (m); path coordinates are arc
lengths (m).

Blends
------
At an interior vertex V where the direction turns by theta (0 < |theta| <=
``max_angle``), the corner is replaced by a quintic Bezier curve b0..b5 from
A = V - T_a t_in to B = V + T_b t_out, tangent to both segments:

    b1 = V - T_a (1 - c_a) t_in,   b2 = V - T_a (1 - 2 c_a) t_in + (5/4) kappa_a (c_a T_a)^2 n_in
    b4 = V + T_b (1 - c_b) t_out,  b3 = V + T_b (1 - 2 c_b) t_out + (5/4) kappa_b (c_b T_b)^2 n_out

(n = the left normal; 5 c T = (T_a + T_b) (theta/2) / tan(theta/2), the
length of a circular arc with these tangents, so that |dP/du| is close to
the arc length).  The curve has exactly the curvature kappa_a at A and
kappa_b at B, so where two pieces meet the curvature is continuous (G2):
the tool acceleration, hence the joint acceleration, does not jump and the
joint jerk stays finite (a circular-arc blend would make it infinite where
it meets a line).

* T_a = min(half the incoming segment, T_tol), T_b = min(half the outgoing
  one, T_tol), with T_tol the length for which a symmetric zero-end blend
  lies ``tolerance`` from V (closed form in :func:`zero_end_deviation`).
  Blends never overlap, and those of a chord polygon (chords of slowly
  varying length) meet at every chord's midpoint.
* Next to a straight piece the end curvature is 0.  Where the blends of two
  neighbouring vertices turning the same way use up the whole segment
  between them (the chords of a G-code arc), they meet at its midpoint with
  the average of their mean curvatures (turning / length): the chords of an
  arc become a curve of almost constant curvature instead of a chain of
  curvature bumps.
* A blend with one such curved end and a free straight side turns like a
  curvature ramp from 0, whose turning is centred 2/3 along it: its free
  side gets twice the length of the curved one (still at most half of its
  segment), so the curvature runs linearly into the arc.

Checked on every blend, with a fallback to zero end curvature and then to
a symmetric T <= T_tol for a blend that fails, for which they hold by
construction:

* cross(P', P''), a degree-7 polynomial, has Bernstein coefficients of the
  sign of the turn (up to the round-off of the control points), and every
  control point of the hodograph P' lies
  ahead along the corner's bisector: the curvature never changes sign and
  the heading turns monotonically by theta < pi.  Such a convex arc lies
  in the triangle of its chord and its end tangents, i.e. in (A, V, B):
  a convex work area that holds A, V and B holds the blend;
* the distance from V to the curve, at the closest of ``SHAPE_POINTS``
  samples refined by Newton (a point of the curve, so never less than the
  true distance), is <= ``tolerance``.  For a convex arc tangent to both
  segments no point is farther from the polyline than that closest point
  is from V (the arc from A to it lies in the triangle it forms with its end
  tangents, whose farthest point from line AV is that point), so the whole
  blend stays within ``tolerance`` of the programmed polyline.

Corners turning by more than ``max_angle``, every vertex when ``tolerance``
is 0, and the end of the path are *stops* (the tool is at rest there);
vertices turning by less than ``COLLINEAR_ANGLE`` need no blend and no stop.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from pkm_control.planning import geometry_kernels as kernels

__all__ = ['LINE', 'BLEND', 'COLLINEAR_ANGLE', 'SHAPE_POINTS', 'BlendedPath',
           'blend_polyline', 'zero_end_deviation']

LINE = 0
BLEND = 1
# Direction changes below this (rad) are round-off of a straight line.
COLLINEAR_ANGLE = 1e-12
# Points per blend for the deviation and the sampled curvature.
SHAPE_POINTS = 65
# Relative margin kept below blend_tolerance.
TOLERANCE_MARGIN = 1e-9
# Two blends whose half lengths add up to the segment within this fraction
# of it meet at its midpoint (no straight piece between them).
TIGHT = 1e-9
# Arc length: cells per blend and Gauss-Legendre nodes per cell; Newton steps
# for the inverse (quadratic convergence from the cell's linear guess).  The
# table's points also start the timing's verification grid on a blend, which
# refines it where the joint rates change fast (planning.timing).
ARC_CELLS = 32
_GL_X, _GL_W = np.polynomial.legendre.leggauss(4)
_GL_X = 0.5 * (_GL_X + 1.0)
_GL_W = 0.5 * _GL_W
NEWTON_STEPS = 2
# Bernstein -> monomial for degree 5: P(u) = sum_m u^m sum_i M[m, i] b_i.
_M5 = np.array([[math.comb(5, i) * math.comb(5 - i, m - i) * (-1) ** (m - i) if m >= i
                 else 0 for i in range(6)] for m in range(6)], dtype=float)
# Newton steps refining a blend's closest sample to its corner.
DEVIATION_NEWTON_STEPS = 8
# cross(P', P'') in degree-7 Bernstein form: B^4_i B^3_j = W[i, j] B^7_{i+j}.
_CROSS_WEIGHTS = np.array([[math.comb(4, i) * math.comb(3, j) / math.comb(7, i + j)
                            for j in range(4)] for i in range(5)])


def _arc_ratio(theta):
    """(|theta|/2) / tan(|theta|/2): a circular arc's length over its two tangent lengths."""
    half = 0.5 * np.abs(np.asarray(theta, dtype=float))
    with np.errstate(invalid='ignore', divide='ignore'):
        return np.where(half > 1e-8, half / np.tan(np.maximum(half, 1e-300)), 1.0 - half ** 2 / 3)


def _shape_factor(theta):
    """The shape factor c of a symmetric blend (module docstring) for turnings |theta| (rad)."""
    return 0.4 * _arc_ratio(theta)


def zero_end_deviation(theta):
    """Distance from V to a zero-end-curvature blend, per unit T.

    The blend is symmetric about the corner's bisector; its point there is
    B(1/2) = V + T (16 - 25 c) / 32 (t_out - t_in), and |t_out - t_in| =
    2 sin(|theta| / 2).
    """
    c = _shape_factor(theta)
    return (16.0 - 25.0 * c) / 16.0 * np.sin(0.5 * np.abs(np.asarray(theta, dtype=float)))


def _cross(a, b):
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


def _controls(half_a, half_b, t_in, t_out, ratio, kappa_a, kappa_b):
    """Control points (N, 6, 2) relative to the corner.

    T = half_a on the incoming segment, half_b on the outgoing one.  The end
    speeds |dP/du| = 5 c T are both the estimated arc length (T_a + T_b)
    (theta/2) / tan(theta/2), ``ratio`` being :func:`_arc_ratio` of theta.
    """
    arc = ratio * (half_a + half_b) / 5.0
    return kernels.controls(*(np.ascontiguousarray(x, dtype=float) for x in (
        half_a, half_b, t_in, t_out, arc, kappa_a, kappa_b)))


def _check_blends(b, t_in, t_out, sign, tolerance):
    """Which blends satisfy the module docstring's conditions, and their measures.

    Per blend (:func:`~pkm_control.planning.geometry_kernels.check_blends`):
    cross(P', P'') as a degree-7 Bernstein polynomial, whose coefficients
    (times the turning sign, up to the round-off of control points known to
    ~1e-16 of their size) are non-negative: a curvature of one sign
    everywhere; the hodograph's control points ahead along the bisector;
    the closest of SHAPE_POINTS samples to the corner refined by Newton on
    P . P' = 0 near it (the distance of a point of the curve, so never
    below the true distance); the largest sampled curvature and the bound
    max |P''| / min |P'|^2 from the control points.

    :return: (ok, sampled deviation (m), sampled and bounded curvature
        (1/m), all (N,); monomial coefficients (N, 6, 2)).
    """
    return kernels.check_blends(
        np.ascontiguousarray(b, dtype=float), np.ascontiguousarray(t_in, dtype=float),
        np.ascontiguousarray(t_out, dtype=float), np.ascontiguousarray(sign, dtype=float),
        float(tolerance), _CROSS_WEIGHTS, _M5, SHAPE_POINTS, DEVIATION_NEWTON_STEPS)


def _recheck_blends(b, t_in, t_out, sign, tolerance, previous=None):
    """:func:`_check_blends` of control points ``b``, reusing ``previous`` results.

    ``previous`` is (control points, results) of an earlier call on the same
    corners: a blend whose control points are unchanged has the same results
    (the checks are per blend), so only the changed ones are checked again,
    and their rows of the previous results are overwritten.

    :return: (control points, the results of :func:`_check_blends`).
    """
    if previous is None:
        return b, _check_blends(b, t_in, t_out, sign, tolerance)
    old_b, results = previous
    changed = np.flatnonzero((b != old_b).any(axis=(1, 2)))
    if len(changed):
        for out, new in zip(results, _check_blends(b[changed], t_in[changed], t_out[changed],
                                                   sign[changed], tolerance)):
            out[changed] = new
    return b, results


def _junction_curvatures(curved, mean):
    """Signed curvature where blends meet.

    On segments marked ``curved`` it is the average of the two blends' mean
    curvatures (turning / length), 0 elsewhere.

    Along the chords of an arc every blend's mean is the same, so the
    junctions get it and the blends run at almost constant curvature.  (A
    least-squares fit of end curvatures to the means alternates along a
    chain that starts at a straight end; the local average does not.)
    """
    junction = np.zeros(len(curved))
    k = np.flatnonzero(curved)
    junction[k] = 0.5 * (mean[k - 1] + mean[k])
    return junction


@dataclasses.dataclass
class BlendedPath:
    """The executed path as pieces (P of them), in {w} (m).

    :param kind: LINE or BLEND per piece.
    :param poses: Index of the path pose whose vertex (a blend) or incoming
        segment (a line) holds the piece.
    :param starts: Start point of each piece (P, 2).
    :param ends: End point (P, 2).
    :param tangents: A line's direction (a blend's incoming one), (P, 2).
    :param lengths: Arc length (m).
    :param offsets: Path coordinate of each piece's start (m).
    :param stop: Whether the tool is at rest at the piece's end.
    :param corners: A blend's corner V (NaN for lines).
    :param coeffs: Monomial coefficients of P(u) - V, (P, 6, 2).
    :param tables: Arc length at u = k / ARC_CELLS, (P, ARC_CELLS + 1).
    :param deviations: Sampled distance from V to the blend (m).
    :param kappa_max: Sampled largest |curvature| (1/m); 0 for lines.
    :param kappa_bound: A proven bound on it, max |P''| / min |P'|^2 from
        the control points (1/m); 0 for lines.
    :param blend_count: Corners blended.
    :param stop_count: Stops, the end of the path included.
    """

    kind: np.ndarray
    poses: np.ndarray
    starts: np.ndarray
    ends: np.ndarray
    tangents: np.ndarray
    lengths: np.ndarray
    offsets: np.ndarray
    stop: np.ndarray
    corners: np.ndarray
    coeffs: np.ndarray
    tables: np.ndarray
    deviations: np.ndarray
    kappa_max: np.ndarray
    kappa_bound: np.ndarray
    blend_count: int
    stop_count: int

    @property
    def count(self) -> int:
        """The number of pieces P."""
        return len(self.kind)

    @property
    def total_length(self) -> float:
        """The executed path's length (m)."""
        return float(self.lengths.sum())

    def pieces(self, first: int, stop: int, end_at_rest: bool = False) -> 'BlendedPath':
        """Pieces ``first`` .. ``stop - 1`` as a path of their own (views, no copies but ``stop``).

        Path coordinates start at 0 on the first of them; pose indices stay
        the whole path's.  ``end_at_rest`` makes the last piece end at a
        stop (a stretch timed ahead: :mod:`~pkm_control.planning.stretches`).
        """
        at_rest = self.stop[first:stop].copy()
        if end_at_rest:
            at_rest[-1] = True
        kind = self.kind[first:stop]
        return BlendedPath(
            kind=kind, poses=self.poses[first:stop], starts=self.starts[first:stop],
            ends=self.ends[first:stop], tangents=self.tangents[first:stop],
            lengths=self.lengths[first:stop],
            offsets=self.offsets[first:stop] - self.offsets[first], stop=at_rest,
            corners=self.corners[first:stop], coeffs=self.coeffs[first:stop],
            tables=self.tables[first:stop], deviations=self.deviations[first:stop],
            kappa_max=self.kappa_max[first:stop], kappa_bound=self.kappa_bound[first:stop],
            blend_count=int(np.count_nonzero(kind == BLEND)),
            stop_count=int(np.count_nonzero(at_rest)))

    # -------------------------------------------------------------- geometry
    def _parameter(self, piece, local):
        """Bezier parameter u of arc length ``local`` (m) on blend pieces.

        The table's cell, linear inside it, then NEWTON_STEPS on the arc
        length (quadratic convergence from the cell's linear guess).
        """
        return kernels.parameters_of(self.coeffs, self.tables, piece,
                                     np.ascontiguousarray(local, float), NEWTON_STEPS,
                                     _GL_X, _GL_W)

    def geometry(self, piece, local):
        """Points, unit tangents, curvatures and their rates on pieces ``piece``.

        At arc length ``local`` (m) from the start of each piece; curvature in
        1/m (signed, + = left turn), its arc-length derivative in 1/m^2; the
        ends of a piece exactly at its end points.
        """
        piece = np.asarray(piece, dtype=np.int64)
        lengths = self.lengths[piece]
        local = np.minimum(np.maximum(np.asarray(local, dtype=float), 0.0), lengths)
        n = len(piece)
        kappa = np.zeros(n)
        kappa_s = np.zeros(n)
        line = self.kind[piece] == LINE
        if line.all():  # the common case, and every one with exact stops
            points = self.starts[piece] + local[:, None] * self.tangents[piece]
            at_end = local >= lengths
            points[at_end] = self.ends[piece[at_end]]
            return points, self.tangents[piece], kappa, kappa_s
        points = np.empty((n, 2))
        tangents = np.empty((n, 2))
        if line.any():
            p = piece[line]
            points[line] = self.starts[p] + local[line, None] * self.tangents[p]
            tangents[line] = self.tangents[p]
        blend = ~line
        if blend.any():
            p = piece[blend]
            (points[blend], tangents[blend], kappa[blend],
             kappa_s[blend]) = self._blend_at(p, self._parameter(p, local[blend]))
        at_start = local <= 0.0
        at_end = local >= lengths
        points[at_start] = self.starts[piece[at_start]]
        points[at_end] = self.ends[piece[at_end]]
        return points, tangents, kappa, kappa_s

    def _blend_at(self, piece, u):
        """Points, tangents, curvatures and their arc-length rates on blends.

        At Bezier parameters ``u`` of blend pieces ``piece``.
        """
        return kernels.blend_points(self.coeffs, self.corners, piece,
                                    np.ascontiguousarray(u, float))

    def blend_geometry(self, piece, u):
        """Arc length from the start and the geometry at Bezier parameters ``u`` on blends.

        For blend pieces ``piece`` at u in [0, 1] (one each per point): (arc
        length from the piece's start (m), points, unit tangents, curvatures
        (1/m), their arc-length rates (1/m^2)), the arc length from the table
        and Gauss-Legendre within its cell (no inversion needed), u = 0 and 1
        exactly at the piece's end points.
        """
        piece = np.asarray(piece, dtype=np.int64)
        u = np.minimum(np.maximum(np.asarray(u, dtype=float), 0.0), 1.0)
        cell = np.minimum(np.floor(u * ARC_CELLS), ARC_CELLS - 1)
        # At the table's own points the Gauss-Legendre part is exactly 0.
        local = self.tables[piece, cell.astype(np.int64)] + kernels.arc_lengths(
            self.coeffs, piece, cell / ARC_CELLS, u, _GL_X, _GL_W)
        points, tangents, kappa, kappa_s = self._blend_at(piece, u)
        first, last = u <= 0.0, u >= 1.0
        points[first] = self.starts[piece[first]]
        points[last] = self.ends[piece[last]]
        local[last] = self.lengths[piece[last]]
        return local, points, tangents, kappa, kappa_s

    def points_at(self, u, piece):
        """Points at path coordinate ``u`` (m from the start) on pieces ``piece``."""
        piece = np.ascontiguousarray(piece, dtype=np.int64)
        return kernels.path_points(self.kind, self.starts, self.ends, self.tangents,
                                   self.lengths, self.corners, self.coeffs, self.tables, piece,
                                   np.asarray(u, dtype=float) - self.offsets[piece],
                                   NEWTON_STEPS, _GL_X, _GL_W)

    def piece_at(self, u, first=None, last=None):
        """The piece holding path coordinate ``u`` (m).

        A piece boundary belongs to the piece that ends there; optionally
        clipped to [first, last].
        """
        piece = np.searchsorted(self.offsets, u, side='left') - 1
        piece = np.minimum(np.maximum(piece, 0), self.count - 1)
        if first is not None:
            piece = np.minimum(np.maximum(piece, first), last)
        return piece


def _shape_blends(n, blended, theta, lengths, tangents, tolerance):
    """The blends at the vertices ``blended`` (module docstring): lengths, shape, measures.

    :param n: The number of segments; ``theta`` the turning (rad) at each
        of the n - 1 vertices; ``lengths``, ``tangents`` the segments'.
    :param tolerance: The largest deviation (m), its margin taken.
    :return: (length used on segment j before vertex j, on segment j + 1
        after it (n - 1,) each; per blend its monomial coefficients relative
        to the corner (B, 6, 2) and (deviation, sampled and bounded
        curvature) (3, B)).
    """
    half_a = np.zeros(n - 1)    # blend length used on segment j (before vertex j)
    half_b = np.zeros(n - 1)    # and on segment j + 1
    vb = np.flatnonzero(blended)
    th = theta[vb]
    limit = tolerance / zero_end_deviation(th)
    ratio = _arc_ratio(th)
    base_a = np.zeros(n - 1)
    base_b = np.zeros(n - 1)
    base_a[vb] = np.minimum(0.5 * lengths[vb], limit)
    base_b[vb] = np.minimum(0.5 * lengths[vb + 1], limit)
    # Tight segments k (between vertices k - 1 and k, both blended, used up):
    # the blends meet at the midpoint.
    k = np.arange(1, n - 1)
    tight = np.zeros(n, dtype=bool)
    tight[k] = (blended[k - 1] & blended[k]
                & (base_b[k - 1] + base_a[k] >= lengths[k] * (1.0 - TIGHT)))
    same = np.zeros(n, dtype=bool)
    same[k] = np.sign(theta[k - 1]) == np.sign(theta[k])
    curved = tight & same

    def layout(curved):
        """Blend lengths on each side and the junction curvatures."""
        ha, hb = base_a.copy(), base_b.copy()
        t_idx = np.flatnonzero(tight)
        hb[t_idx - 1] = 0.5 * lengths[t_idx]
        ha[t_idx] = 0.5 * lengths[t_idx]
        # One curved end and one free (straight) side: a curvature ramp from
        # 0 to the junction's value turns about its centroid, 2/3 along, so
        # the free side gets twice the length (at most half its segment).
        free_in = vb[curved[vb + 1] & ~tight[vb]]
        ha[free_in] = np.minimum(2.0 * hb[free_in], 0.5 * lengths[free_in])
        free_out = vb[curved[vb] & ~tight[vb + 1]]
        hb[free_out] = np.minimum(2.0 * ha[free_out], 0.5 * lengths[free_out + 1])
        mean = np.zeros(n - 1)  # mean curvature of each blend: turning / length
        mean[vb] = th / (ha[vb] + hb[vb])
        return ha, hb, _junction_curvatures(curved, mean)

    t_in, t_out, sign = tangents[vb], tangents[vb + 1], np.sign(th)
    checked = None
    for _ in range(n + 1):
        half_a, half_b, junction = layout(curved)
        b = _controls(half_a[vb], half_b[vb], t_in, t_out, ratio, junction[vb],
                      junction[vb + 1])
        checked = _recheck_blends(b, t_in, t_out, sign, tolerance, checked)
        ok, deviation, kmax, kbound, coeffs = checked[1]
        bad = vb[~ok]
        curved_bad = bad[curved[bad] | curved[bad + 1]]
        if not len(curved_bad):
            break
        curved[curved_bad] = False
        curved[curved_bad + 1] = False
    for shrink in (False, True):
        if ok.all():
            break
        # Failing blends have zero end curvature by now (and so do their
        # neighbours where they meet).  Make them symmetric within the
        # closed form: their control points then lie on the two segments
        # in order (convex); a zero-end shape scales with its sides, so
        # round-off over the tolerance goes with a shrink in the ratio.
        # Their segments are no longer used up: a short line appears.
        bad = vb[~ok]
        side = np.minimum(np.minimum(half_a[bad], half_b[bad]), limit[~ok])
        if shrink:
            side *= np.minimum(1.0, 0.999 * tolerance / np.maximum(deviation[~ok], 1e-300))
        half_a[bad] = half_b[bad] = side
        b = _controls(half_a[vb], half_b[vb], t_in, t_out, ratio, junction[vb],
                      junction[vb + 1])
        checked = _recheck_blends(b, t_in, t_out, sign, tolerance, checked)
        ok, deviation, kmax, kbound, coeffs = checked[1]
    if not ok.all():  # pragma: no cover - the symmetric zero-end shape qualifies
        raise RuntimeError('blend construction failed a check')
    return half_a, half_b, coeffs, np.stack([deviation, kmax, kbound])


def blend_polyline(starts, ends, poses, tolerance: float, max_angle: float,
                   stops=None) -> BlendedPath:
    """The executed path of a polyline (segments with positive length).

    :param starts: Segment starts (n, 2), {w} (m).
    :param ends: Segment ends (n, 2); ends[k] = starts[k + 1].
    :param poses: Path pose index of each segment's end (n,).
    :param tolerance: Largest distance (m) of a blend from its corner, >= 0;
        0 stops at every vertex.
    :param max_angle: Corners turning by more than this (rad) stop.
    :param stops: Optional mask of the inner vertices (n - 1,) that must be
        exact stops whatever their turning (the Z slide's slope changes there).
    :return: A :class:`BlendedPath`.
    """
    starts = np.asarray(starts, dtype=float).reshape(-1, 2)
    ends = np.asarray(ends, dtype=float).reshape(-1, 2)
    poses = np.asarray(poses, dtype=np.int64)
    n = len(starts)
    delta = ends - starts
    lengths = np.hypot(delta[:, 0], delta[:, 1])
    tangents = delta / lengths[:, None]
    # Vertex j joins segment j and j + 1.
    theta = np.arctan2(_cross(tangents[:-1], tangents[1:]),
                       np.einsum('ij,ij->i', tangents[:-1], tangents[1:]))
    if tolerance > 0.0:
        straight = np.abs(theta) < COLLINEAR_ANGLE
        blended = ~straight & (np.abs(theta) <= max_angle)
    else:
        straight = blended = np.zeros(n - 1, dtype=bool)
    if stops is not None:
        stops = np.asarray(stops, dtype=bool)
        straight = straight & ~stops
        blended = blended & ~stops
    vb = np.flatnonzero(blended)
    # A hair inside the tolerance, so that round-off of the absolute
    # coordinates cannot put a blend over it.
    tolerance = tolerance * (1.0 - TOLERANCE_MARGIN)
    if len(vb):
        # In a function: its temporaries are gone before the pieces are built.
        half_a, half_b, coeffs, measures = _shape_blends(n, blended, theta, lengths, tangents,
                                                         tolerance)
    else:
        half_a = half_b = np.zeros(n - 1)
        coeffs, measures = np.zeros((0, 6, 2)), np.zeros((3, 0))
    # The pieces in path order: the straight rest of each segment (if any is
    # left) and the blend at its end vertex (if blended).
    (kind, piece_poses, start, end, piece_tangents, length, offset, stop, corner, coeffs_all,
     table, (dev, kmax_all, kbound_all)) = kernels.assemble(
        starts, ends, tangents, lengths, poses, blended, straight, half_a, half_b, coeffs,
        measures, TIGHT, _GL_X, _GL_W, ARC_CELLS)
    return BlendedPath(kind=kind, poses=piece_poses, starts=start, ends=end,
                       tangents=piece_tangents, lengths=length, offsets=offset, stop=stop,
                       corners=corner, coeffs=coeffs_all, tables=table, deviations=dev,
                       kappa_max=kmax_all, kappa_bound=kbound_all, blend_count=int(len(vb)),
                       stop_count=int(stop.sum()))
