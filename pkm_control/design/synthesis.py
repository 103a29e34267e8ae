"""Steps 1 and 2 of the section 3.2 procedure: the base length L0 and the joint range Drho.

Plain numpy, no ROS.  Lengths in m (any consistent unit works), angles in
rad, points in the base frame {b} of :mod:`pkm_control.kinematics`
(A = (0, 0), B = (L0, 0)).  For rail angles (alpha1, alpha2), modes and
bounds lambda_min < lambda < lambda_max, at strut length L:

1. ``L0``: the base length that puts a lambda bound exactly at rho = (0, 0)
   (C on A, D on B); :func:`base_length_candidates` finds every such root.
2. ``Drho``: the largest joint range for which the whole joint box
   [0, Drho]^2 keeps both bounds (:func:`feasible_joint_range`); the box
   grows monotonically, so the first violation appears on its outer edges.

Each dimension comes with its :class:`Binding`, the configuration where it
meets its bound (docs/kinematics.md lists the paper's).  When several L0
qualify, :func:`synthesize` keeps the one whose workspace holds the largest
inscribed rectangle (:mod:`pkm_control.design.rectangles`).
"""

from __future__ import annotations

import dataclasses
import functools
import math

import numpy as np

from pkm_control import kinematics as kin
from pkm_control.design.bounds import (DESIGN_TOLERANCE, VERIFY_TOLERANCE, DesignError,
                                       amplification_at_joints, bound_violation, check_bounds,
                                       edge_violation)
from pkm_control.design.rectangles import best_rectangle
from pkm_control.design.search import bisect
from pkm_control.design.workspace import polygon_area, workspace_boundary
from pkm_control.kinematics import Geometry

__all__ = ['MAX_JOINT_RANGE', 'Binding', 'Synthesis', 'base_length_candidates',
           'feasible_joint_range', 'synthesize']

# Search range of the joint range, in strut lengths.
MAX_JOINT_RANGE = 4.0


@dataclasses.dataclass(frozen=True)
class Binding:
    """Where a design dimension meets its velocity amplification bound.

    :param quantity: 'L0' or 'Drho'.
    :param bound: 'lambda_max' or 'lambda_min'.
    :param bound_value: The bound's value (dimensionless).
    :param joints: rho = (rho1, rho2) (m) of the binding configuration.
    :param where: Label, e.g. 'rho = (Drho, Drho)' or 'rho1 = rho2'.
    """

    quantity: str
    bound: str
    bound_value: float
    joints: tuple
    where: str

    def scaled(self, factor: float) -> 'Binding':
        """The binding of the machine scaled by ``factor`` (joints times factor)."""
        return dataclasses.replace(self, joints=tuple(j * factor for j in self.joints))

    def describe(self) -> str:
        """One line, e.g. 'Drho: lambda2 = 0.333333 at rho = (Drho, Drho)'."""
        symbol = 'lambda1' if self.bound == 'lambda_max' else 'lambda2'
        return f'{self.quantity}: {symbol} = {self.bound_value:.6g} at {self.where}'

    def to_dict(self) -> dict:
        """Plain data for JSON output (joints in m)."""
        return {'quantity': self.quantity, 'bound': self.bound,
                'bound_value': self.bound_value, 'joints': list(self.joints),
                'where': self.where}


@dataclasses.dataclass(frozen=True)
class Synthesis:
    """Steps 1-2 of the procedure: dimensions at a given strut length.

    :param geometry: L0, L, Drho and the modes.
    :param l0_binding: Where L0 meets its bound.
    :param drho_binding: Where the box [0, Drho]^2 first meets a bound.
    :param lambda_min: Lower bound used.
    :param lambda_max: Upper bound used.
    """

    geometry: Geometry
    l0_binding: Binding
    drho_binding: Binding
    lambda_min: float
    lambda_max: float


def base_length_candidates(alpha1, alpha2, lambda_min=1.0 / 3.0, lambda_max=3.0,
                           working_mode=(1, 1), assembly_mode=1, strut_length=1.0,
                           samples=400):
    """Every base length that puts a lambda bound exactly at rho = (0, 0).

    At rho = (0, 0) the sliders sit on the rail origins, so C = A, D = B
    and the configuration depends on L0 only (0 < L0 < 2L).  A root of
    lambda1 = lambda_max or of lambda2 = lambda_min where the other bound is
    kept and the configuration is in the requested modes is a candidate.

    :return: List of (L0 (m), Binding), in increasing L0.
    """
    check_bounds(lambda_min, lambda_max)
    length = float(strut_length)
    rails = np.array([[math.cos(alpha1), math.sin(alpha1)],
                      [math.cos(alpha2), math.sin(alpha2)]])
    w1, w2 = (int(m) for m in working_mode)
    s = int(assembly_mode)

    def excesses(base_lengths):
        """log(lambda1/lambda_max), log(lambda_min/lambda2), valid at rho = (0, 0).

        C = A = (0, 0), D = B = (L0, 0), so P = (L0/2, s h), h = sqrt(L^2 - L0^2/4)
        (kinematics.direct_kinematics written out for many L0 at once).
        """
        base = np.asarray(base_lengths, dtype=float)
        h = s * np.sqrt(np.maximum(length * length - 0.25 * base * base, 0.0))
        a00, a01 = 0.5 * base, h          # P - C
        a10, a11 = -0.5 * base, h         # P - D
        b1 = a00 * rails[0, 0] + a01 * rails[0, 1]
        b2 = a10 * rails[1, 0] + a11 * rails[1, 1]
        det = a00 * a11 - a01 * a10
        with np.errstate(divide='ignore', invalid='ignore'):
            lam1, lam2 = kin.singular_values_2x2(a11 * b1 / det, -a01 * b2 / det,
                                                 -a10 * b1 / det, a00 * b2 / det)
            valid = ((base < 2.0 * length) & (w1 * b1 > 0.0) & (w2 * b2 > 0.0)
                     & (det * s > 0.0) & (lam2 > 0.0) & np.isfinite(lam1))
            over = np.where(valid, np.log(lam1 / lambda_max), np.nan)
            under = np.where(valid, np.log(lambda_min / lam2), np.nan)
        return over, under, valid

    grid = np.linspace(0.0, 2.0 * length, samples + 1)[1:-1]
    over, under, valid = excesses(grid)
    found = []
    for which, values in (('lambda_max', over), ('lambda_min', under)):
        for i in range(len(grid) - 1):
            if not (valid[i] and valid[i + 1]):
                continue
            if (values[i] > 0.0) == (values[i + 1] > 0.0):
                continue
            rising = values[i + 1] > 0.0
            index = 0 if which == 'lambda_max' else 1

            def beyond(base, index=index, rising=rising):
                over_b, under_b, ok = excesses([base])
                value = (over_b if index == 0 else under_b)[0]
                return (value > 0.0) == rising if ok[0] else True

            lo, hi = bisect(beyond, grid[i], grid[i + 1], iterations=200)
            root = lo if rising else hi
            over_r, under_r, ok = excesses([root])
            other = under_r[0] if index == 0 else over_r[0]
            if ok[0] and other <= DESIGN_TOLERANCE:
                bound_value = lambda_max if which == 'lambda_max' else lambda_min
                found.append((root, Binding('L0', which, bound_value, (0.0, 0.0),
                                            'rho = (0, 0)')))
    found.sort(key=lambda item: item[0])
    return found


def _configuration_label(joints, joint_range):
    tol = 1e-6 * joint_range

    def name(value):
        if abs(value) <= tol:
            return '0'
        if abs(value - joint_range) <= tol:
            return 'Drho'
        return f'{value / joint_range:.4f} Drho'

    return f'rho = ({name(joints[0])}, {name(joints[1])})'


def feasible_joint_range(geom: Geometry, lambda_min=1.0 / 3.0, lambda_max=3.0,
                         grid=161, tolerance=DESIGN_TOLERANCE):
    """Largest Drho for which the whole box [0, Drho]^2 keeps both lambda bounds.

    The geometry's own joint_range is ignored.  A coarse grid over
    [0, 4L]^2 brackets the first box size with a violation (including
    interior extremes); bisection on the outer edges of the box, with the
    worst edge sample refined, pins it down.

    :return: (Drho (m), Binding at the first violating configuration).
    :raises DesignError: when rho = (0, 0) itself breaks a bound or no
        bound limits the range within 4 L.
    """
    check_bounds(lambda_min, lambda_max)
    cap = MAX_JOINT_RANGE * geom.strut_length
    t = np.linspace(0.0, cap, grid)
    r1, r2 = np.meshgrid(t, t, indexing='ij')
    violation, _ = bound_violation(geom, np.stack([r1.ravel(), r2.ravel()], 1),
                                   lambda_min, lambda_max)
    box_max = np.maximum.accumulate(np.maximum.accumulate(
        violation.reshape(grid, grid), axis=0), axis=1)
    bad = np.nonzero(np.diagonal(box_max) > tolerance)[0]
    if len(bad) == 0:
        raise DesignError(f'no lambda bound limits the joint range below {MAX_JOINT_RANGE:g} L')
    k = int(bad[0])
    if k == 0:
        raise DesignError('rho = (0, 0) already breaks a lambda bound: no joint range is feasible')

    def violated(size):
        return edge_violation(geom, size, lambda_min, lambda_max)[0] > tolerance

    lo, hi = t[k - 1], t[k]
    while not violated(hi):
        # The coarse grid saw the violation between edge samples: widen.
        lo, hi = hi, min(hi + (t[1] - t[0]), cap * 1.5)
        if hi >= cap * 1.5:
            raise DesignError('could not bracket the joint range')
    while violated(lo) and lo > 0.0:
        lo = max(0.0, lo - (t[1] - t[0]))
    lo, hi = bisect(violated, lo, hi, iterations=200, xtol=1e-14 * geom.strut_length)
    value, joints, upper = edge_violation(geom, hi, lambda_min, lambda_max)
    bound = 'lambda_max' if upper else 'lambda_min'
    label = _configuration_label(joints, hi)
    return lo, Binding('Drho', bound, lambda_max if upper else lambda_min,
                       (float(joints[0]), float(joints[1])), label)


def _l0_label(geom, lambda_min, lambda_max, binding):
    """'rho1 = rho2' when the L0 bound holds along the whole diagonal (biglide2)."""
    t = np.linspace(0.0, geom.joint_range, 9)[1:]
    lam1, lam2, valid = amplification_at_joints(geom, np.stack([t, t], 1))
    values = lam1 if binding.bound == 'lambda_max' else lam2
    if valid.all() and np.all(np.abs(values / binding.bound_value - 1.0) < VERIFY_TOLERANCE):
        return dataclasses.replace(binding, where='rho1 = rho2 (CD at its rho = (0, 0) shape)')
    return binding


@functools.lru_cache(maxsize=256)
def _synthesis_candidates(alpha1, alpha2, lambda_min, lambda_max, working_mode,
                          assembly_mode):
    """Every (L0, Drho) pair of the procedure at L = 1, as Synthesis objects."""
    results = []
    for base, l0_binding in base_length_candidates(alpha1, alpha2, lambda_min, lambda_max,
                                                   working_mode, assembly_mode):
        probe = Geometry(alpha1, alpha2, base, 1.0, 1.0, working_mode, assembly_mode)
        try:
            drho, drho_binding = feasible_joint_range(probe, lambda_min, lambda_max)
        except DesignError:
            continue
        if drho < 1e-6:
            continue
        geom = probe.replace(joint_range=drho)
        results.append(Synthesis(geom, _l0_label(geom, lambda_min, lambda_max, l0_binding),
                                 drho_binding, lambda_min, lambda_max))
    return tuple(results)


def synthesize(alpha1, alpha2, lambda_min=1.0 / 3.0, lambda_max=3.0, working_mode=(1, 1),
               assembly_mode=1, strut_length=1.0, shape='rectangle'):
    """Steps 1-2: L0 and Drho for strut length L.

    When several base lengths put a bound at rho = (0, 0), the one whose
    machine holds the largest inscribed rectangle (or square) per L^2 is
    chosen: it is the smallest machine for a given work area.

    :raises DesignError: when no base length gives a feasible joint range.
    """
    check_bounds(lambda_min, lambda_max)
    candidates = _synthesis_candidates(float(alpha1), float(alpha2), float(lambda_min),
                                       float(lambda_max), tuple(working_mode),
                                       int(assembly_mode))
    if not candidates:
        raise DesignError(
            f'no base length L0 puts a lambda bound at rho = (0, 0) with a feasible joint '
            f'range for alpha = ({alpha1:.6g}, {alpha2:.6g}) rad, working mode '
            f'{tuple(working_mode)}, assembly mode {assembly_mode}')
    best = candidates[0]
    if len(candidates) > 1:
        # The inscribed rectangle is smaller than the workspace itself, so a
        # candidate whose whole workspace is smaller than the best rectangle
        # found so far cannot win.
        square = shape == 'square'
        by_size = sorted(candidates, key=lambda c: -polygon_area(workspace_boundary(c.geometry)))
        best_area = -1.0
        for candidate in by_size:
            if polygon_area(workspace_boundary(candidate.geometry)) <= best_area:
                continue
            area = best_rectangle(candidate.geometry, square, coarse=True).area
            if area > best_area:
                best, best_area = candidate, area
    if strut_length != 1.0:
        best = dataclasses.replace(
            best, geometry=best.geometry.scaled(strut_length),
            l0_binding=best.l0_binding.scaled(strut_length),
            drho_binding=best.drho_binding.scaled(strut_length))
    return best
