"""Rail-angle sweeps: the most compact design for a work area over (alpha1, alpha2).

Each angle pair is designed at L = 1 in both assembly modes with the
coarse rectangle search and scaled to the target area; the smaller
envelope wins.  Plain numpy, no ROS; angles in rad, lengths in m.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from pkm_control.design.bounds import DesignError
from pkm_control.design.rectangles import best_rectangle
from pkm_control.design.search import golden_max
from pkm_control.design.synthesis import synthesize
from pkm_control.design.workspace import envelope
from pkm_control.kinematics import GeometryError

__all__ = ['SweepPoint', 'sweep_symmetric', 'sweep_grid', 'refine_sweep_point']


class SweepPoint(NamedTuple):
    """One design of an angle sweep (lengths for the target area, m)."""

    alpha1: float
    alpha2: float
    assembly_mode: int
    base_length: float
    strut_length: float
    joint_range: float
    envelope_area: float
    unit_area: float
    rectangle_angle: float
    aspect: float


def _sweep_design(alpha1, alpha2, target_area, lambda_min, lambda_max, working_mode, square,
                  modes=(1, -1)):
    best = None
    for mode in modes:
        try:
            synthesis = synthesize(alpha1, alpha2, lambda_min, lambda_max, working_mode, mode,
                                   1.0, 'square' if square else 'rectangle')
            rect = best_rectangle(synthesis.geometry, square, coarse=True)
        except (DesignError, GeometryError):
            continue
        if rect.area <= 0.0:
            continue
        unit = synthesis.geometry
        scale = math.sqrt(target_area / rect.area)
        env = envelope(unit, samples=65).area * scale * scale
        point = SweepPoint(alpha1, alpha2, mode, unit.base_length * scale, scale,
                           unit.joint_range * scale, env, rect.area, rect.angle,
                           max(rect.width, rect.height) / min(rect.width, rect.height))
        if best is None or point.envelope_area < best.envelope_area:
            best = point
    return best


def sweep_symmetric(steps=46, target_area=1.0, lambda_min=1.0 / 3.0, lambda_max=3.0,
                    working_mode=(1, 1), square=False, alpha1_range=(0.0, math.pi / 2.0)):
    """Designs along alpha2 = pi - alpha1 (mirror-symmetric machines).

    :return: List of :class:`SweepPoint` (designs that exist), each with the
        better of the two assembly modes (smaller envelope).
    """
    out = []
    for a1 in np.linspace(alpha1_range[0], alpha1_range[1], steps):
        point = _sweep_design(float(a1), float(math.pi - a1), target_area, lambda_min,
                              lambda_max, working_mode, square)
        if point is not None:
            out.append(point)
    return out


def sweep_grid(steps=19, target_area=1.0, lambda_min=1.0 / 3.0, lambda_max=3.0,
               working_mode=(1, 1), square=False):
    """Designs on a grid of (alpha1, alpha2) in [0, pi]^2.

    The mirror image about the perpendicular bisector of AB maps
    (alpha1, alpha2) to (pi - alpha2, pi - alpha1) with the same envelope,
    so only alpha1 + alpha2 <= pi is computed.
    """
    out = []
    angles = np.linspace(0.0, math.pi, steps)
    for a1 in angles:
        for a2 in angles:
            if a1 + a2 > math.pi + 1e-12:
                continue
            point = _sweep_design(float(a1), float(a2), target_area, lambda_min, lambda_max,
                                  working_mode, square)
            if point is not None:
                out.append(point)
    return out


def refine_sweep_point(point, step, symmetric, target_area=1.0, lambda_min=1.0 / 3.0,
                       lambda_max=3.0, working_mode=(1, 1), square=False, levels=6):
    """Refine a sweep's most compact design between the grid angles.

    Symmetric machines: golden-section search of the envelope over alpha1
    in [alpha1 - step, alpha1 + step]; general: a shrinking 3 x 3 pattern
    search over (alpha1, alpha2), in the point's assembly mode.  Designs
    that do not exist count as infinitely large.

    :param point: The sweep's best :class:`SweepPoint`.
    :param step: The sweep's angle step (rad).
    :return: The best :class:`SweepPoint` found (``point`` if none is better).
    """
    cache = {}

    def evaluate(a1, a2):
        key = (round(a1, 12), round(a2, 12))
        if key not in cache:
            cache[key] = _sweep_design(a1, a2, target_area, lambda_min, lambda_max,
                                       working_mode, square, (point.assembly_mode,))
        return cache[key]

    def size(p):
        return math.inf if p is None else p.envelope_area

    best = point
    if symmetric:
        def negative_envelope(a1):
            return -size(evaluate(a1, math.pi - a1))
        golden_max(negative_envelope, point.alpha1 - step, point.alpha1 + step, 2 * levels)
    else:
        centre, half = (point.alpha1, point.alpha2), step
        for _ in range(levels):
            for d1 in (-half, 0.0, half):
                for d2 in (-half, 0.0, half):
                    candidate = evaluate(centre[0] + d1, centre[1] + d2)
                    if size(candidate) < size(best):
                        best = candidate
            centre = (best.alpha1, best.alpha2)
            half *= 0.5
    for candidate in cache.values():
        if size(candidate) < size(best):
            best = candidate
    return best
