"""The Z slide along a planned motion: z as a function of the planar path coordinate.

Plain numpy, no ROS.  The Z slide is a serial axis whose position is the
tool z in {w} (identity kinematics), so the planar checks and the planar
blend geometry (blending, certify, the numba kernels) stay as they are, on
the xy projection; this module carries z along them.

- On each straight piece z is linear in the xy arc length (slope m =
  dz/ds_xy of its programmed segment).  A programmed segment with no xy
  length is a pure Z move (a plunge or a retract): the guard splits the
  motion there, both its ends are stops, and :func:`z_move` times it.
- A vertex where the slope changes (beyond :data:`SLOPE_TOLERANCE`) is an
  exact stop (:func:`forced_stops`).  At a vertex blended in xy (same slope
  on both sides) z runs along the blend as the quintic in the blend's arc
  length that meets both lines with their value, slope and zero curvature
  (C2 with the lines); its 3D distance from the programmed polyline is
  certified within ``blend_tolerance`` (:func:`blend_deviations`) or the
  vertex becomes a stop.
- Timing (:func:`z_caps_and_scales`): the feed is the 3D tool speed,
  ds_3d/ds_xy = sqrt(1 + z'^2); the Z joint limits bound z_dot = z' s_dot,
  z_ddot = z'' s_dot^2 + z' s_ddot, z_dddot = z''' s_dot^3 + 3 z'' s_dot
  s_ddot + z' s_dddot with the piece's bounds of |z'|, |z''|, |z'''| and
  the planar profile's speed cap, acceleration and jerk limits; each term
  scales as 1 / k^order under a time scaling k, so the least k per piece
  follows in closed form.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from pkm_control.interpolation import (derivative_coefficients, polynomial_range,
                                       quintic_coefficients)
from pkm_control.planning.blending import BLEND

__all__ = ['SLOPE_TOLERANCE', 'Z_LIMIT_BASE', 'ZPath', 'forced_stops', 'z_path',
           'blend_deviations', 'z_caps_and_scales', 'z_move', 'MIN_JERK_PEAKS']

# Slopes dz/ds_xy that differ by less than this (m/m) are the same (round-off
# of z / length on the chords of a helix is ~1e-16 relative).
SLOPE_TOLERANCE = 1e-9
# Timing limit codes of the Z slide: Z_LIMIT_BASE + JOINT_LIMITS index (the
# sliders' are JOINT_LIMITS index * 2 + slider, below 6).
Z_LIMIT_BASE = 6
# Blend deviation samples: at least this many per blend, and spaced so that
# the Lipschitz margin between them is at most DEVIATION_STEP of the tolerance (half
# of it: the margin is half a spacing), room the xy blend at 95 % of it leaves.
DEVIATION_SAMPLES = 65
DEVIATION_STEP = 0.04
DEVIATION_MAX_SAMPLES = 16385
# Peaks of the rest-to-rest minimum-jerk quintic 10 f^3 - 15 f^4 + 6 f^5 of a
# move D in time T: |v| 15/8 D/T, |a| 10/sqrt(3) D/T^2, |j| 60 D/T^3.
MIN_JERK_PEAKS = (15.0 / 8.0, 10.0 / math.sqrt(3.0), 60.0)
# Relative room the z timing leaves below the Z limits (Ruckig's round-off).
Z_LIMIT_MARGIN = 1e-6


class ZPath(NamedTuple):
    """z on the pieces of an executed path ({w}, m).

    ``coeffs`` (P, 6): power-basis coefficients of z in the piece fraction f
    = sigma / length (sigma the xy arc length from the piece's start);
    ``lengths`` (P,) the pieces' xy lengths (m); ``bounds`` (P, 3) bounds of
    |z'|, |z''|, |z'''| over each piece (derivatives in the xy arc length:
    m/m, 1/m, 1/m^2); ``low``, ``high`` (P,) bounds of z over each piece;
    ``constant`` when z is the same on every piece.
    """

    coeffs: np.ndarray
    lengths: np.ndarray
    bounds: np.ndarray
    low: np.ndarray
    high: np.ndarray
    constant: bool

    def pieces(self, first: int, stop: int) -> 'ZPath':
        """The z of pieces ``first`` .. ``stop - 1`` (:meth:`BlendedPath.pieces`' path)."""
        return ZPath(self.coeffs[first:stop], self.lengths[first:stop],
                     self.bounds[first:stop], self.low[first:stop], self.high[first:stop],
                     self.constant)

    def at(self, piece, sigma):
        """(z, z', z'') at xy arc length ``sigma`` (m) from the start of pieces ``piece``."""
        c = self.coeffs[piece]
        length = self.lengths[piece]
        f = np.clip(sigma / length, 0.0, 1.0)
        z = c[:, 5]
        d1 = 5.0 * c[:, 5]
        d2 = 20.0 * c[:, 5]
        for k in range(4, -1, -1):
            z = z * f + c[:, k]
        for k in range(4, 0, -1):
            d1 = d1 * f + k * c[:, k]
        for k in range(4, 1, -1):
            d2 = d2 * f + k * (k - 1) * c[:, k]
        return z, d1 / length, d2 / (length * length)


def segment_slopes(lengths, dz):
    """dz/ds_xy of segments with xy ``lengths`` > 0 and rises ``dz`` (m)."""
    return np.asarray(dz, dtype=float) / np.asarray(lengths, dtype=float)


def forced_stops(slopes) -> np.ndarray:
    """Per inner vertex of a planar run (n - 1,), whether its slope change makes it a stop."""
    slopes = np.asarray(slopes, dtype=float)
    return np.abs(np.diff(slopes)) > SLOPE_TOLERANCE * (1.0 + np.abs(slopes[1:]))


def _z_on(seg_starts, seg_z, slopes, k, points):
    """The z (m) of xy ``points`` (M, 2) on segments ``k`` of the programmed run."""
    return seg_z[k] + slopes[k] * np.hypot(*(points - seg_starts[k]).T)


def z_path(path, seg_starts, seg_poses, seg_z, slopes) -> ZPath:
    """The z on every piece of ``path`` (a planar run's executed path).

    :param seg_starts: The run's programmed segments' xy starts (n, 2) ({w}, m).
    :param seg_poses: Their end poses (n,), ascending (``path.poses`` refer to them).
    :param seg_z: z at each segment's start (n,) (m).
    :param slopes: dz/ds_xy of each segment (n,).
    """
    count = path.count
    if not np.any(slopes) and np.all(seg_z == seg_z[0]):
        # One depth throughout (every 2D program): z is that constant exactly.
        coeffs = np.zeros((count, 6))
        coeffs[:, 0] = seg_z[0]
        level = np.full(count, float(seg_z[0]))
        return ZPath(coeffs, path.lengths.astype(float), np.zeros((count, 3)), level,
                     level.copy(), True)
    k = np.searchsorted(seg_poses, path.poses)
    z0 = _z_on(seg_starts, seg_z, slopes, k, path.starts)
    blend = path.kind == BLEND
    k1 = np.where(blend, np.minimum(k + 1, len(seg_poses) - 1), k)
    z1 = _z_on(seg_starts, seg_z, slopes, k1, path.ends)
    lengths = path.lengths.astype(float)
    coeffs = np.zeros((count, 6))
    coeffs[:, 0] = z0
    coeffs[:, 1] = z1 - z0
    m = slopes[k]
    if blend.any():
        b = np.flatnonzero(blend)
        coeffs[b] = quintic_coefficients(lengths[b], z0[b], z1[b], m[b], m[b], 0.0, 0.0).T
    bounds = np.zeros((count, 3))
    bounds[:, 0] = np.abs(m)
    low, high = np.minimum(z0, z1), np.maximum(z0, z1)
    if blend.any():
        c = coeffs[b].T
        lo, hi, _, _ = polynomial_range(c)
        low[b], high[b] = lo, hi
        for order in (1, 2, 3):
            d = derivative_coefficients(c, order) / lengths[b] ** order
            lo, hi, _, _ = polynomial_range(d)
            bounds[b, order - 1] = np.maximum(-lo, hi)
    constant = bool(np.all(coeffs[:, 1:] == 0.0) and np.all(coeffs[:, 0] == coeffs[0, 0]))
    return ZPath(coeffs, lengths, bounds, low, high, constant)


def _segment_distance(points, a, b):
    """3D distance of ``points`` (M, 3) from the segments a -> b (M, 3) each."""
    ab = b - a
    t = np.einsum('ij,ij->i', points - a, ab) / np.maximum(np.einsum('ij,ij->i', ab, ab),
                                                           1e-300)
    nearest = a + np.clip(t, 0.0, 1.0)[:, None] * ab
    return np.linalg.norm(points - nearest, axis=1)


def blend_deviations(path, zp: ZPath, seg_starts, seg_ends, seg_z, seg_z_end, seg_poses,
                     tolerance):
    """Bounds of the 3D distance of each sloped blend from the programmed polyline.

    Sampled on the blend (xy from the blend geometry, z from ``zp``) against
    the two programmed 3D segments of its vertex; between samples sigma_a,
    sigma_b apart the distance changes by at most (sigma_b - sigma_a) / 2
    times max |dP_3d/dsigma| = sqrt(1 + max z'^2), added as the margin.
    Blends at constant z (slope 0) are the planar blends: their deviation is
    the planar one, certified by the blending itself, and not checked here.

    :return: (blend pieces checked (B,), their deviation bounds (B,) (m)).
    """
    blends = np.flatnonzero((path.kind == BLEND) & (zp.bounds[:, 0] > 0.0))
    if not len(blends):
        return blends, np.zeros(0)
    k = np.searchsorted(seg_poses, path.poses[blends])
    out = np.empty(len(blends))
    lip = np.sqrt(1.0 + zp.bounds[blends, 0] ** 2)
    samples = np.clip(np.ceil(zp.lengths[blends] * lip / (DEVIATION_STEP * tolerance)) + 1,
                      DEVIATION_SAMPLES, DEVIATION_MAX_SAMPLES).astype(np.int64)
    for j, piece in enumerate(blends):
        u = np.linspace(0.0, 1.0, samples[j])
        pieces = np.full(len(u), piece)
        sigma, points, *_ = path.blend_geometry(pieces, u)
        z, _, _ = zp.at(pieces, sigma)
        p3 = np.column_stack([points, z])
        kin, kout = k[j], k[j] + 1
        a_in = np.r_[seg_starts[kin], seg_z[kin]]
        b_in = np.r_[seg_ends[kin], seg_z_end[kin]]
        b_out = np.r_[seg_ends[kout], seg_z_end[kout]]
        d = np.minimum(_segment_distance(p3, np.broadcast_to(a_in, p3.shape),
                                         np.broadcast_to(b_in, p3.shape)),
                       _segment_distance(p3, np.broadcast_to(b_in, p3.shape),
                                         np.broadcast_to(b_out, p3.shape)))
        out[j] = d.max() + 0.5 * np.diff(sigma).max() * lip[j]
    return blends, out


def z_caps_and_scales(zp: ZPath, caps, feed, config):
    """Per piece: the speed caps with the 3D feed, the least time scaling of the Z limits.

    :param caps: The planar caps (P,) (feed, lowered on blends for curvature), m/s.
    :param feed: The requested 3D tool speed (m/s).
    :return: (caps (P,), scales (P,) >= 1, which Z limit decided (P,), -1 none).
    """
    z1, z2, z3 = zp.bounds.T
    caps = np.minimum(caps, feed / np.sqrt(1.0 + z1 * z1))
    acc, jerk = config.max_tool_acceleration, config.max_tool_jerk
    vz, az, jz = (limits[2] * (1.0 - Z_LIMIT_MARGIN) for limits in
                  (config.max_joint_velocity, config.max_joint_acceleration,
                   config.max_joint_jerk))
    need = np.stack([z1 * caps / vz,
                     np.sqrt((z2 * caps * caps + z1 * acc) / az),
                     np.cbrt((z3 * caps ** 3 + 3.0 * z2 * caps * acc + z1 * jerk) / jz)], axis=1)
    scales = np.maximum(need.max(axis=1), 1.0)
    which = np.where(need.max(axis=1) > 1.0, need.argmax(axis=1), -1)
    return caps, scales, which


def z_move(z0, z1, feed, config):
    """The duration (s) of a rest-to-rest Z move z0 -> z1 (m) at 3D speed ``feed`` (m/s).

    The move is the minimum-jerk quintic, which is exactly the quintic
    Hermite between two knots at rest (what the trajectory node plays), so
    two setpoints carry it with no chord error; its peaks
    (:data:`MIN_JERK_PEAKS`) are kept within the feed and the Z limits.
    """
    distance = abs(float(z1) - float(z0))
    pv, pa, pj = MIN_JERK_PEAKS
    vz = min(float(feed), config.max_joint_velocity[2])
    return max(pv * distance / vz,
               math.sqrt(pa * distance / config.max_joint_acceleration[2]),
               (pj * distance / config.max_joint_jerk[2]) ** (1.0 / 3.0))
