"""Sampling and certification: a motion's measures proved within their bounds.

Plain numpy, no ROS.  :meth:`Certifier.check` samples the executed path
(a :class:`~pkm_control.planning.blending.BlendedPath`, in {w}) and
returns the first :class:`~pkm_control.planning.offences.Offence`, or
None when every interval between samples is certified.

Conservative sampling
---------------------
Samples are spaced at most ``sample_spacing`` along every piece of the
executed path (the segments, or the straight pieces and the blend curves
that replace the corners: pkm_control.planning.blending), and each interval between
neighbouring samples is *certified*: the measures are shown to stay within
their bounds everywhere in between, not only at the samples.  The bounds on
how fast they can change come from the strut angles theta_i (P = C_i + L
e(theta_i)), with c_i = |cos(theta_i - alpha_i)| = |B_ii| / L the serial
distance of leg i; sigma and ds are path lengths (arc lengths on a blend):

1. Moving the tool by ds along any path turns strut i by at most
   |dtheta_i| <= ds / (L c_i)  (solve dP = drho_i u_i + L dtheta_i e_i^perp).
2. Hence |dc_i| <= |dtheta_i| <= ds / (L c_i), i.e. d(c_i^2)/ds >= -2/L, and the
   serial distance c = min_i c_i obeys, a path length sigma from a sample,
   c(sigma) >= c_lo = sqrt(c0^2 - 2 sigma / L).
3. The parallel distance |sin(theta_1 - theta_2)| changes by at most
   |dtheta_1| + |dtheta_2| <= 2 ds / (L c); integrated with (2):
   drop <= 2 (c0 - c_lo).
4. A slider moves by |drho_i| <= ds / c_i; integrated: <= L (c0 - c_lo).
   Along a path of curvature kappa also |rho_i''| <= 1 / (L c^3) + kappa / c
   (the straight-line term b^2 L^2 / r^3 with r = L c_i, from the closed-form
   IK, plus grad(rho_i) . kappa n with |grad rho_i| = 1 / c_i), so between two
   samples h apart rho_i stays within h^2 / 8 times that bound of the chord
   between them (kappa: the blend's proven curvature bound, 0 on a line);
   the guard uses whichever of the two bounds certifies.
5. J^-1 = B^-1 A has rows e_i^T / c_i, so it depends on the strut angles
   only; d(e_i / c_i)/dtheta_i has norm 1 / c_i^2, so ||dJ^-1|| <=
   sqrt(2) ds / (L c^3) and (Weyl) its singular values mu = 1/lambda move
   by at most sqrt(2) (1 / c_lo - 1 / c0).
6. The work area is a convex rectangle.  A straight piece is inside when
   its samples are.  A blend lies in the triangle of its corner V and its
   two ends (pkm_control.planning.blending), so it is inside when they are: its
   ends are samples, and its corner is checked too (a corner outside the
   work area is rejected even if its blend would cut inside it: the
   program asks for that point).  So a blend never leaves the work area
   when the programmed corner lies in it; it can, unlike the polyline,
   cross a lambda or margin bound, which the certification along it finds.

Every point of an interval of length h lies within sigma = h/2 of one of
its ends, plus ``chord_tolerance`` for the trajectory node's interpolation
between setpoints (which keeps the tool within that distance of the
checked path; the sliders' range is instead checked on that
interpolation exactly, see pkm_control.planning.setpoints).  So a sample must clear its bound by
the change (2)-(5) allow over sigma.  An interval whose ends do not is
subdivided (up to ``REFINE_DEPTH`` times by ``REFINE_FACTOR``) until it is
certified, a sample really violates a bound, or it cannot be certified
(an end closer to a bound than the chord tolerance alone allows), which
rejects it too: the guard never admits what it could not prove.  The
lambda bounds therefore need a little headroom where a design puts lambda
exactly on them (the YAML start values: 0.1 %).  The refinement's samples
count against ``max_samples`` with the grid's: a path that runs along a
bound just clear of it would multiply its intervals by REFINE_FACTOR per
round with nothing to stop it; past the budget it is refused
TOO_MANY_SAMPLES where the refinement could not go on.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from pkm_control import kinematics as kin
from pkm_control.kinematics import PointStatus
from pkm_control.planning import geometry_kernels as kernels
from pkm_control.planning.blending import BLEND
from pkm_control.outcome import CommonCode
from pkm_control.planning.codes import GuardCode
from pkm_control.planning.config import MachineStep
from pkm_control.planning.measures import Column, evaluate_measures
from pkm_control.planning.offences import Offence, OffenceWriter

__all__ = ['REFINE_FACTOR', 'REFINE_DEPTH', 'SAMPLE_CODES', 'CERT_CODES', 'Certifier']

# Certification refinement: an uncertified interval is cut into
# REFINE_FACTOR pieces, at most REFINE_DEPTH times (1 mm -> 0.5 nm, below the
# kinematics' joint-range tolerance of 1e-9 L).
REFINE_FACTOR = 8
REFINE_DEPTH = 7

# Per-sample checks in the order they are reported when several fail at once.
SAMPLE_CODES = (GuardCode.OUTSIDE_WORK_AREA, GuardCode.NO_IK_SOLUTION,
                CommonCode.OUTSIDE_JOINT_RANGE, GuardCode.OTHER_ASSEMBLY_MODE,
                GuardCode.NEAR_SERIAL_SINGULARITY, GuardCode.NEAR_PARALLEL_SINGULARITY,
                GuardCode.LAMBDA_ABOVE_MAX, GuardCode.LAMBDA_BELOW_MIN)
# Certification failures possible for samples that pass every point check.
CERT_CODES = (CommonCode.OUTSIDE_JOINT_RANGE, GuardCode.NEAR_SERIAL_SINGULARITY,
              GuardCode.NEAR_PARALLEL_SINGULARITY, GuardCode.LAMBDA_ABOVE_MAX,
              GuardCode.LAMBDA_BELOW_MIN)

_SQRT2 = math.sqrt(2.0)


def _first_failing(failing, count) -> np.ndarray:
    """Per point, 1 + the index of the first True of ``failing`` (a list of masks), or 0."""
    codes = np.zeros(count, dtype=np.int64)
    for k in range(len(failing) - 1, -1, -1):
        codes[failing[k]] = k + 1
    return codes


class _Intervals(NamedTuple):
    """Intervals between neighbouring samples still to be certified.

    Path coordinates ``u_a`` < ``u_b`` (m) of their ends, the piece that
    holds them, the grid sample ``end`` that closes them, and the measures
    ``m_a``, ``m_b`` (K, Column.COUNT) at both ends.
    """

    u_a: np.ndarray
    u_b: np.ndarray
    piece: np.ndarray
    end: np.ndarray
    m_a: np.ndarray
    m_b: np.ndarray

    def select(self, mask) -> '_Intervals':
        return _Intervals(*(field[mask] for field in self))


class Certifier(MachineStep):
    """Samples and certifies motions of one machine (see the module docstring)."""

    def __init__(self, config, geometry, work_area):
        super().__init__(config, geometry, work_area)
        self.offences = OffenceWriter(config, geometry, work_area)

    def measures(self, points_w) -> np.ndarray:
        """The measures (N, Column.COUNT) at tool points (N, 2) in {w} (m)."""
        return evaluate_measures(self.geometry, self.work_area, points_w)

    def sample_codes(self, points_w, m) -> np.ndarray:
        """Index into SAMPLE_CODES + 1 of the first failing check per point (0 = OK)."""
        cfg = self.config
        status = m[:, Column.STATUS]
        serial, parallel = m[:, Column.SERIAL], m[:, Column.PARALLEL]
        failing = [
            ~self.work_area.contains(points_w),
            status == PointStatus.NO_IK_SOLUTION,
            status == PointStatus.OUTSIDE_JOINT_RANGE,
            status == PointStatus.OTHER_ASSEMBLY_MODE,
            ~(serial >= cfg.serial_margin) | ~(serial > 0.0),
            ~(parallel >= cfg.parallel_margin) | ~(parallel > 0.0),
            ~(m[:, Column.LAMBDA1] <= cfg.lambda_max),
            ~(m[:, Column.LAMBDA2] >= cfg.lambda_min),
        ]
        return _first_failing(failing, len(m))

    def joints_by_curvature(self, m_a, m_b, spacing, kappa=0.0) -> np.ndarray:
        """True where the sliders provably stay in range between two samples.

        |rho_i''| <= K = 1 / (L c^3) + kappa / c along a path of curvature at
        most kappa (1/m; 0 on a straight piece), so rho_i stays within K h^2
        / 8 of the chord between the two samples ``spacing`` = h (m) apart;
        with the serial bound of the module docstring for c over the
        interval.  Much tighter than the first-order bound where a segment
        touches a joint limit tangentially (as the design's work area does).
        """
        geom = self.geometry
        length = geom.strut_length
        with np.errstate(invalid='ignore', divide='ignore'):
            c_sq = np.minimum(m_a[:, Column.SERIAL], m_b[:, Column.SERIAL]) ** 2 - spacing / length
            c_lo = np.sqrt(np.maximum(c_sq, 0.0))
            bump = spacing * spacing / 8.0 * (1.0 / (length * c_lo ** 3) + kappa / c_lo)
            tol = kin.JOINT_RANGE_TOLERANCE * length
            ok = c_sq > 0.0
            for col in Column.JOINTS:
                ok &= np.minimum(m_a[:, col], m_b[:, col]) - bump >= -tol
                ok &= np.maximum(m_a[:, col], m_b[:, col]) + bump <= geom.joint_range + tol
        return ok

    def certify(self, m, half, chord, joints_ok=None) -> np.ndarray:
        """Index into CERT_CODES + 1 of the first measure not certified (0 = certified).

        ``m`` are the measures at an interval end, ``half`` (m) the path
        length from it that must be covered (half the interval) and
        ``chord`` (m) the interpolation's distance from the path on top of
        it; see the module docstring.  The joint range is certified along
        the path only: the setpoints' interpolation is checked against it
        exactly (cubic extrema) when they are made.  ``joints_ok`` marks
        intervals whose joint range is already certified otherwise.
        """
        cfg = self.config
        geom = self.geometry
        length = geom.strut_length
        c = m[:, Column.SERIAL]
        rho1, rho2 = m[:, Column.RHO1], m[:, Column.RHO2]
        with np.errstate(invalid='ignore', divide='ignore'):
            path_lo_sq = c * c - 2.0 * half / length
            slide = length * (c - np.sqrt(np.maximum(path_lo_sq, 0.0)))
            tol = kin.JOINT_RANGE_TOLERANCE * length
            first_order = ((path_lo_sq > 0.0)
                           & (rho1 - slide >= -tol)
                           & (rho1 + slide <= geom.joint_range + tol)
                           & (rho2 - slide >= -tol)
                           & (rho2 + slide <= geom.joint_range + tol))
            joints_ok = first_order if joints_ok is None else first_order | joints_ok
            c_lo_sq = c * c - 2.0 * (half + chord) / length
            c_lo = np.sqrt(np.maximum(c_lo_sq, 0.0))
            drop = c - c_lo
            serial_ok = (c_lo_sq > 0.0) & (c_lo >= cfg.serial_margin)
            parallel_lo = m[:, Column.PARALLEL] - 2.0 * drop
            parallel_ok = (parallel_lo >= cfg.parallel_margin) & (parallel_lo > 0.0)
            dmu = _SQRT2 * (1.0 / c_lo - 1.0 / c)
            lambda_max_ok = 1.0 / m[:, Column.LAMBDA1] - dmu >= 1.0 / cfg.lambda_max
            lambda_min_ok = 1.0 / m[:, Column.LAMBDA2] + dmu <= 1.0 / cfg.lambda_min
        failing = [~joints_ok, ~serial_ok, ~(serial_ok & parallel_ok),
                   ~(serial_ok & lambda_max_ok), ~(serial_ok & lambda_min_ok)]
        return _first_failing(failing, len(m))

    def check(self, path, per_piece):
        """The first offence along the motion (or None) and the grid samples' measures.

        :param path: The executed path
            (:class:`~pkm_control.planning.blending.BlendedPath`).
        :param per_piece: The number of grid samples each piece adds (P,).
        :return: (:class:`~pkm_control.planning.offences.Offence` or None,
            measures (1 + sum(per_piece), Column.COUNT) of the grid samples).
        """
        cfg = self.config
        offences = self.offences
        seg = np.repeat(np.arange(path.count), per_piece)
        first = np.concatenate([[0], np.cumsum(per_piece)[:-1]])
        step = np.arange(len(seg)) - first[seg] + 1
        frac = step / per_piece[seg]
        u = np.concatenate([[0.0], path.offsets[seg] + frac * path.lengths[seg]])
        seg = np.concatenate([[0], seg])
        points = path.points_at(u, seg)
        m = self.measures(points)
        codes = self.sample_codes(points, m)

        best = None  # (u, Offence)
        bad = np.flatnonzero(codes)
        if len(bad):
            i = int(bad[0])
            best = (u[i], offences.at_sample(SAMPLE_CODES[codes[i] - 1], i, seg[i], points[i],
                                             m[i], path))
        # A blend is certified inside the (convex) work area by its corner.
        blends = np.flatnonzero(path.kind == BLEND)
        outside = blends[~self.work_area.contains(path.corners[blends])]
        if len(outside) and (best is None or path.offsets[outside[0]] < best[0]):
            p = int(outside[0])
            best = (path.offsets[p], offences.at_corner(int(first[p]) + 1, p, path))
        # Intervals between grid samples, all inside one piece by construction.
        a = np.arange(len(u) - 1)
        limit = best[0] if best else math.inf
        keep = (codes[a] == 0) & (codes[a + 1] == 0) & (u[a] < limit)
        a = a[keep]
        # The first round (depth 0) on every grid interval in one pass; the
        # intervals it does not certify go through it again below (the same
        # arithmetic) and on to the refinement.
        geom = self.geometry
        certified = kernels.grid_certified(
            m, u, seg, path.kappa_bound, cfg.chord_tolerance, geom.strut_length,
            geom.joint_range, kin.JOINT_RANGE_TOLERANCE * geom.strut_length, cfg.serial_margin,
            cfg.parallel_margin, 1.0 / cfg.lambda_max, 1.0 / cfg.lambda_min)
        a = a[~certified[a]]
        evaluated = len(u)  # samples looked at: the grid, then the refinement's
        ints = _Intervals(u[a], u[a + 1], seg[a + 1], a + 1, m[a], m[a + 1])
        for depth in range(REFINE_DEPTH + 1 if len(a) else 0):
            half = 0.5 * (ints.u_b - ints.u_a)
            curved = self.joints_by_curvature(ints.m_a, ints.m_b, 2.0 * half,
                                              path.kappa_bound[ints.piece])
            cert_a = self.certify(ints.m_a, half, cfg.chord_tolerance, curved)
            cert_b = self.certify(ints.m_b, half, cfg.chord_tolerance, curved)
            failed = (cert_a > 0) | (cert_b > 0)
            ints = ints.select(failed)
            cert_a, cert_b, half = cert_a[failed], cert_b[failed], half[failed]
            if not len(ints.u_a):
                break
            # Hopeless: an end fails even for a vanishing spacing (the chord
            # tolerance alone), or the spacing is already far below it, or
            # the depth is used up.  Such an interval offends where it fails.
            limit_a = self.certify(ints.m_a, 0.0, cfg.chord_tolerance)
            limit_b = self.certify(ints.m_b, 0.0, cfg.chord_tolerance)
            at_limit = (limit_a > 0) | (limit_b > 0)
            hopeless = at_limit | (depth == REFINE_DEPTH)
            # The end that fails (at the limit if that is why it is hopeless).
            use_a = np.where(at_limit, limit_a > 0, cert_a > 0)
            cert = np.where(at_limit, np.where(use_a, limit_a, limit_b),
                            np.where(use_a, cert_a, cert_b))
            where = np.where(use_a, ints.u_a, ints.u_b)
            candidates = np.flatnonzero(hopeless & (where < limit))
            if len(candidates):
                j = int(candidates[np.argmin(where[candidates])])
                index = int(ints.end[j])
                if where[j] == u[index - 1]:  # the failing end is a grid sample itself
                    index -= 1
                point = path.points_at(where[j:j + 1], ints.piece[j:j + 1])[0]
                best = (where[j], offences.uncertified(
                    CERT_CODES[int(cert[j]) - 1], index, ints.piece[j], point,
                    ints.m_a[j] if use_a[j] else ints.m_b[j],
                    0.0 if at_limit[j] else 2.0 * half[j], path))
                limit = best[0]
            ints = ints.select(~hopeless & (ints.u_a < limit))
            if not len(ints.u_a):
                break
            # The refinement's samples count against max_samples with the
            # grid's: a path that runs along a bound, just clear of it,
            # would otherwise multiply its intervals by 8 per round (a
            # minute for 0.1 m along biglide2's lambda ridge).
            more = len(ints.u_a) * (REFINE_FACTOR - 1)
            if evaluated + more > cfg.max_samples:
                best = self._over_budget(ints, evaluated, more, u, path)
                break
            evaluated += more
            ints, limit, best = self._refine(ints, limit, best, path)
        return (best[1] if best else None), m

    def _over_budget(self, ints, evaluated, more, u, path):
        """(u, TOO_MANY_SAMPLES Offence) where the refinement would pass max_samples."""
        j = int(np.argmin(ints.u_a))
        index = int(ints.end[j]) - 1
        point = path.points_at(ints.u_a[j:j + 1], ints.piece[j:j + 1])[0]
        stretch = float(ints.u_b.max() - ints.u_a.min())
        where = self.offences.where(index, int(ints.piece[j]), point, path)
        spacing = float((ints.u_b[j] - ints.u_a[j]) / REFINE_FACTOR)
        return (float(ints.u_a[j]), Offence(
            GuardCode.TOO_MANY_SAMPLES,
            f'near {where}: certifying the bounds between the samples needs more than '
            f'max_samples {self.config.max_samples} samples in all ({evaluated} so far, '
            f'{more} more to sample {len(ints.u_a)} intervals at {spacing:.2e} m, over '
            f'{stretch:.4g} m of path): the motion runs close to a bound without crossing '
            f'it; keep it farther from the bound or raise max_samples', index,
            int(ints.piece[j]), point))

    def _refine(self, ints, limit, best, path):
        """Cut each interval into REFINE_FACTOR pieces and check the new samples.

        :return: (the sub-intervals still to certify, the path coordinate
            of the first offence so far, (u, Offence) or None).
        """
        n = len(ints.u_a)
        k = np.arange(1, REFINE_FACTOR) / REFINE_FACTOR
        new_u = (ints.u_a[:, None] + k[None, :] * (ints.u_b - ints.u_a)[:, None])
        new_seg = np.repeat(ints.piece, REFINE_FACTOR - 1)
        new_points = path.points_at(new_u.ravel(), new_seg)
        new_m = self.measures(new_points)
        new_codes = self.sample_codes(new_points, new_m)
        bad = np.flatnonzero(new_codes)
        if len(bad):
            j = bad[np.argmin(new_u.ravel()[bad])]
            if new_u.ravel()[j] < limit:
                parent = j // (REFINE_FACTOR - 1)
                best = (new_u.ravel()[j], self.offences.at_sample(
                    SAMPLE_CODES[new_codes[j] - 1], int(ints.end[parent]), new_seg[j],
                    new_points[j], new_m[j], path))
                limit = best[0]
        # Sub-intervals: ends are (a, new..., b) of each parent.
        all_u = np.concatenate([ints.u_a[:, None], new_u, ints.u_b[:, None]], axis=1)
        all_m = np.concatenate([ints.m_a[:, None, :],
                                new_m.reshape(n, REFINE_FACTOR - 1, -1),
                                ints.m_b[:, None, :]], axis=1)
        all_c = np.concatenate([np.zeros((n, 1), np.int64),
                                new_codes.reshape(n, REFINE_FACTOR - 1),
                                np.zeros((n, 1), np.int64)], axis=1)
        ok = (all_c[:, :-1] == 0) & (all_c[:, 1:] == 0) & (all_u[:, :-1] < limit)
        sub = _Intervals(all_u[:, :-1][ok], all_u[:, 1:][ok],
                         np.repeat(ints.piece, REFINE_FACTOR).reshape(n, -1)[ok],
                         np.repeat(ints.end, REFINE_FACTOR).reshape(n, -1)[ok],
                         all_m[:, :-1][ok], all_m[:, 1:][ok])
        return sub, limit, best
