"""Offences found by the certification, and their reasons in words.

Plain numpy, no ROS.  An :class:`Offence` is where a motion first breaks a
bound: its code, the reason naming the quantity and the bound, the check
sample's index, the piece of the executed path and the point ({w}, m).
The :class:`OffenceWriter` words them for one machine and config.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from pkm_control.outcome import CommonCode
from pkm_control.planning.codes import GuardCode
from pkm_control.planning.config import MachineStep
from pkm_control.planning.measures import Column

__all__ = ['Offence', 'OffenceWriter']


class Offence(NamedTuple):
    """The first place where a motion breaks (or may break) a bound."""

    code: GuardCode
    reason: str
    index: int         # check sample (see Verdict.index)
    piece: int         # piece of the executed path (BlendedPath)
    point: np.ndarray  # {w} (m), (2,)


class OffenceWriter(MachineStep):
    """Offences with their reasons, for one machine and guard config."""

    def where(self, index, piece, point, path) -> str:
        """Sample ``index`` (0: the start) on ``piece``'s segment at ``point`` ({w}), in words."""
        return self._where(index, piece, point, path)

    def _where(self, index, piece, point, path):
        if index == 0:
            return (f'sample 0, the start of the motion (current tool position '
                    f'x={point[0]:.6f}, y={point[1]:.6f} m)')
        pose = int(path.poses[piece])
        return (f'sample {index} on segment {pose} (x={point[0]:.6f}, y={point[1]:.6f} m, '
                f'workpiece frame)')

    def at_sample(self, code, index, piece, point, m, path) -> Offence:
        """A sample that breaks a bound itself; ``m`` its measures (Column.COUNT,)."""
        cfg = self.config
        geom = self.geometry
        area = self.work_area
        detail = {
            GuardCode.OUTSIDE_WORK_AREA: f'is outside the work area [0, {area.width:.6f}] x '
                                         f'[0, {area.height:.6f}] m',
            GuardCode.NO_IK_SOLUTION: f'has no inverse kinematics solution (farther than the '
                                      f'strut length L = {geom.strut_length:.6f} m from a '
                                      f'rail)',
            CommonCode.OUTSIDE_JOINT_RANGE: f'needs rho = ({m[Column.RHO1]:.6f}, '
                                           f'{m[Column.RHO2]:.6f}) m, outside the joint range '
                                           f'[0, {geom.joint_range:.6f}] m',
            GuardCode.OTHER_ASSEMBLY_MODE: 'is reachable only in the other assembly mode '
                                           f'(assembly_mode {geom.assembly_mode:+d})',
            GuardCode.NEAR_SERIAL_SINGULARITY: f'has serial distance {m[Column.SERIAL]:.6f}, '
                                               f'below serial_margin {cfg.serial_margin}',
            GuardCode.NEAR_PARALLEL_SINGULARITY: f'has parallel distance '
                                                 f'{m[Column.PARALLEL]:.6f}, below '
                                                 f'parallel_margin {cfg.parallel_margin}',
            GuardCode.LAMBDA_ABOVE_MAX: f'has lambda1 = {m[Column.LAMBDA1]:.6f}, above '
                                        f'lambda_max {cfg.lambda_max:.6f}',
            GuardCode.LAMBDA_BELOW_MIN: f'has lambda2 = {m[Column.LAMBDA2]:.6f}, below '
                                        f'lambda_min {cfg.lambda_min:.6f}',
        }[code]
        where = self._where(index, piece, point, path)
        return Offence(code, f'{where} {detail}', int(index), int(piece), point)

    def at_corner(self, index, piece, path) -> Offence:
        """A blended corner outside the work area (its blend starts at sample ``index``)."""
        area = self.work_area
        corner = path.corners[piece]
        pose = int(path.poses[piece])
        return Offence(GuardCode.OUTSIDE_WORK_AREA,
                       f'the corner at pose {pose} (x={corner[0]:.6f}, y={corner[1]:.6f} m, '
                       f'workpiece frame) is outside the work area [0, {area.width:.6f}] x '
                       f'[0, {area.height:.6f}] m; its blend (from sample {index} on) is '
                       f'certified inside the work area only when the corner is',
                       int(index), int(piece), corner)

    def uncertified(self, code, index, piece, point, m, spacing, path) -> Offence:
        """A bound that cannot be proved between samples ``spacing`` (m) apart.

        ``spacing`` 0 means not even within the chord tolerance of the path.
        """
        cfg = self.config
        what = {
            CommonCode.OUTSIDE_JOINT_RANGE: f'a slider could leave the joint range [0, '
                                           f'{self.geometry.joint_range:.6f}] m',
            GuardCode.NEAR_SERIAL_SINGULARITY: f'the serial distance ({m[Column.SERIAL]:.6f} '
                                               f'here) could fall below serial_margin '
                                               f'{cfg.serial_margin}',
            GuardCode.NEAR_PARALLEL_SINGULARITY: f'the parallel distance '
                                                 f'({m[Column.PARALLEL]:.6f} here) could fall '
                                                 f'below parallel_margin '
                                                 f'{cfg.parallel_margin}',
            GuardCode.LAMBDA_ABOVE_MAX: f'lambda1 ({m[Column.LAMBDA1]:.6f} here) could exceed '
                                        f'lambda_max {cfg.lambda_max:.6f}',
            GuardCode.LAMBDA_BELOW_MIN: f'lambda2 ({m[Column.LAMBDA2]:.6f} here) could fall '
                                        f'below lambda_min {cfg.lambda_min:.6f}',
        }[code]
        where = self._where(index, piece, point, path)
        if spacing > 0.0:
            within = (f'between samples {spacing:.2e} m apart (plus chord_tolerance '
                      f'{cfg.chord_tolerance} m)')
        else:
            within = (f'within chord_tolerance {cfg.chord_tolerance} m of the path, '
                      f'however finely sampled')
        return Offence(code, f'near {where}: {what} {within}; the motion runs too close to '
                       f'the bound to be certified', int(index), int(piece), point)
