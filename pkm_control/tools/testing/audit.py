"""What users assert on, computed from recordings: plain numpy, no ROS.

The functions take arrays (a :class:`~pkm_control.tools.testing.recorders.JointSamples`
or plain (N, n) joint positions: n = 2 sliders, or 3 with the Z slide) and a
:class:`~pkm_control.machine.Machine`; tool points are in the workpiece
frame {w} of the machine's work area, the frame of ``tool_target`` and
``tool_path``, in metres: (x, y) the direct kinematics of (rho1, rho2),
and z the z joint itself (its kinematics is the identity; {w}'s z axis is
the base z axis).

* :func:`tool_points`: direct kinematics of joint positions, in {w}.
* :func:`contour_error`: distance of those points to the programmed polyline.
* :func:`following_error`: measured minus commanded joint position, the
  command interpolated at each measurement's stamp.
* :func:`lambda_range`: the velocity amplification factors met.
* :func:`derivatives`: velocity, acceleration and jerk by finite differences.
* :func:`audit_motion`: all of it for one motion, as a :class:`MotionAudit`.

Finite differences amplify the encoder quantisation (0.1 um at 500 Hz is
12.5 m/s^3 of jerk noise): judge acceleration and jerk on
``joint_commands``, the measured positions on contour and following error.
"""

from __future__ import annotations

from typing import NamedTuple, Optional

import numpy as np

from pkm_control import kinematics
from pkm_control.tools.toolpath import distance_to_polyline

__all__ = ['tool_points', 'contour_error', 'following_error', 'lambda_range', 'derivatives',
           'MotionAudit', 'audit_motion']


def _joints(positions) -> np.ndarray:
    """Joint positions as (N, n), n = 2 or 3 (a single row (n,) becomes (1, n))."""
    joints = np.atleast_2d(np.asarray(positions, dtype=float))
    if joints.shape[-1] not in (2, 3):
        raise ValueError(f'joint positions must have 2 or 3 columns, got {joints.shape}')
    return joints


def tool_points(machine, positions) -> np.ndarray:
    """Tool points in the workpiece frame (m) for joint positions (N, n) (m).

    (N, 2) for the two sliders; (N, 3) with the Z slide, z the z joint.
    NaN where the struts cannot close.
    """
    joints = _joints(positions)
    points, _ = kinematics.direct_kinematics(machine.geometry, joints[:, :2])
    planar = machine.work_area.to_workpiece(points)
    return planar if joints.shape[1] == 2 else np.column_stack([planar, joints[:, 2]])


def _distance_3d(points, polyline) -> np.ndarray:
    """Distance (N,) of points (N, 3) to the polyline (M, 3) (m): nearest segment point."""
    if len(polyline) == 1:
        return np.linalg.norm(points - polyline[0], axis=1)
    a, ab = polyline[:-1], np.diff(polyline, axis=0)
    length_sq = (ab * ab).sum(axis=1)
    best = np.full(len(points), np.inf)
    for k in range(len(a)):  # per segment: the memory stays (N, 3)
        t = ((points - a[k]) @ ab[k]) / length_sq[k] if length_sq[k] > 0.0 else 0.0
        t = np.clip(t, 0.0, 1.0)
        nearest = a[k] + np.multiply.outer(t, ab[k]) if np.ndim(t) else a[k] + t * ab[k]
        best = np.fmin(best, np.linalg.norm(points - nearest, axis=1))
    return best


def contour_error(machine, positions, polyline) -> np.ndarray:
    """Distance (N,) (m) of each measured tool point to the polyline in {w} (m).

    :param positions: Joint positions (N, n) (m), e.g. ``joint_states`` samples.
    :param polyline: The programmed path in the workpiece frame, the approach
        from the start point included (see ``Run.polyline``): (M, 2), the
        distance in the plane (z left out), or (M, 3) with the joint z
        (three joints), the distance in space.
    """
    polyline = np.atleast_2d(np.asarray(polyline, dtype=float))
    points = tool_points(machine, positions)
    if polyline.shape[1] == 3:
        if points.shape[1] != 3:
            raise ValueError('a polyline with z needs joint positions with the z joint')
        return _distance_3d(points, polyline)
    distance, _ = distance_to_polyline(points[:, :2], polyline)
    return distance


def following_error(commands, states) -> np.ndarray:
    """Measured minus commanded joint position (M, n) (m) at each measurement's stamp.

    The command is interpolated linearly between the two commands around the
    measurement's stamp; measurements outside the commands' time span are
    left out (before the first command nothing was commanded).

    :param commands: JointSamples of ``joint_commands``.
    :param states: JointSamples of ``joint_states``.
    """
    c_t, c_p = np.asarray(commands.stamps), np.asarray(commands.positions)
    s_t, s_p = np.asarray(states.stamps), np.asarray(states.positions)
    if len(c_t) < 2 or len(s_t) == 0:
        return np.zeros((0, c_p.shape[-1] if c_p.ndim == 2 else 2))
    order = np.argsort(c_t, kind='stable')
    c_t, c_p = c_t[order], c_p[order]
    inside = (s_t >= c_t[0]) & (s_t <= c_t[-1])
    t = s_t[inside]
    commanded = np.stack([np.interp(t, c_t, c_p[:, axis]) for axis in range(c_p.shape[1])],
                         axis=1)
    return s_p[inside] - commanded


def lambda_range(machine, positions) -> tuple:
    """(smallest lambda2, largest lambda1) over joint positions (N, n) (m); dimensionless.

    lambda1 >= lambda2 are the singular values of J = A^-1 B (slider rates to
    planar tool velocity), as the guard and ``tool_state/metrics`` use them;
    the Z slide (identity) does not enter.
    """
    joints = _joints(positions)[:, :2]
    points, _ = kinematics.direct_kinematics(machine.geometry, joints)
    lambda1, lambda2 = kinematics.velocity_amplification(
        kinematics.jacobian(machine.geometry, points, joints))
    return float(np.nanmin(lambda2)), float(np.nanmax(lambda1))


def derivatives(stamps, values) -> tuple:
    """Velocity, acceleration and jerk by finite differences of samples over time.

    Samples with a stamp not after the previous one (a repeated message) are
    dropped.  Each derivative is taken between consecutive samples of the
    one before and stamped at their midpoints, so it has one row less.

    :param stamps: (N,) time of each sample (s).
    :param values: (N, K) positions (m).
    :return: (velocity, acceleration, jerk): arrays (N-1, K), (N-2, K),
        (N-3, K) in m/s, m/s^2, m/s^3 (empty if there are too few samples).
    """
    t = np.asarray(stamps, dtype=float)
    x = np.asarray(values, dtype=float).reshape(len(t), -1)
    keep = np.concatenate([[True], np.diff(t) > 0.0]) if len(t) else np.zeros(0, bool)
    t, x = t[keep], x[keep]
    out = []
    for _ in range(3):
        if len(t) < 2:
            out.append(np.zeros((0, x.shape[1])))
            t, x = t[:0], x[:0]
            continue
        x = np.diff(x, axis=0) / np.diff(t)[:, None]
        t = 0.5 * (t[1:] + t[:-1])
        out.append(x)
    return tuple(out)


class MotionAudit(NamedTuple):
    """One motion judged from its recordings (m, m/s, m/s^2, m/s^3; lambda dimensionless)."""

    samples: int                   # joint_states samples audited
    contour_error_max: float       # largest distance of the measured tool point to the path
    following_error_max: float     # largest |measured - commanded| of any joint
    lambda_min: float              # smallest lambda2 met
    lambda_max: float              # largest lambda1 met
    final_position: tuple          # last measured tool point (x, y) or (x, y, z) in {w}
    final_position_error: float    # its distance to the path's last point
    velocity_max: tuple            # per joint, of the commands (NaN without commands)
    acceleration_max: tuple        # per joint, of the commands
    jerk_max: tuple                # per joint, of the commands

    def describe(self) -> str:
        """The audit in a few lines, lengths in micrometres, for an assertion's message."""
        def um(value):
            return f'{value * 1e6:.2f} um'

        def pair(values, unit):
            return ', '.join(f'{v:.4g}' for v in values) + f' {unit}'
        return (f'motion audit over {self.samples} joint_states samples:\n'
                f'  contour error max     {um(self.contour_error_max)}\n'
                f'  following error max   {um(self.following_error_max)}\n'
                f'  lambda                {self.lambda_min:.4f} .. {self.lambda_max:.4f}\n'
                f'  final position        ('
                f'{", ".join(f"{v:.6f}" for v in self.final_position)}) m, '
                f'{um(self.final_position_error)} from the end\n'
                f'  commanded peak        v {pair(self.velocity_max, "m/s")}; '
                f'a {pair(self.acceleration_max, "m/s^2")}; j {pair(self.jerk_max, "m/s^3")}')


def _peak(values) -> tuple:
    values = np.asarray(values)
    if not len(values):
        return (float('nan'),) * (values.shape[-1] if values.ndim == 2 else 2)
    return tuple(float(v) for v in np.abs(values).max(axis=0))


def audit_motion(machine, polyline, states, commands: Optional[object] = None) -> MotionAudit:
    """Contour and following error, lambda, final position and peak rates of one motion.

    :param machine: The machine the nodes run (``NodeSet.machine``).
    :param polyline: The programmed path (M, 2) in {w} (m), approach included;
        (M, 3) with z (three joints): then the contour error and the final
        position are judged in space.
    :param states: JointSamples of ``joint_states`` over the motion.
    :param commands: JointSamples of ``joint_commands`` over the motion, or None
        (then following error and the rates are NaN).
    :raises ValueError: if ``states`` holds no sample.
    """
    if not len(states):
        raise ValueError('no joint_states samples to audit')
    polyline = np.atleast_2d(np.asarray(polyline, dtype=float))
    final = tool_points(machine, states.positions[-1:])[0]
    if polyline.shape[1] == 2:
        final = final[:2]  # judged in the plane, as the contour error
    low, high = lambda_range(machine, states.positions)
    nan = float('nan')
    following, rates = nan, ((nan,) * np.shape(states.positions)[-1],) * 3
    if commands is not None and len(commands) > 1:
        error = following_error(commands, states)
        following = float(np.abs(error).max()) if len(error) else nan
        rates = tuple(_peak(d) for d in derivatives(commands.stamps, commands.positions))
    return MotionAudit(
        samples=len(states),
        contour_error_max=float(np.nanmax(contour_error(machine, states.positions, polyline))),
        following_error_max=following, lambda_min=low, lambda_max=high,
        final_position=tuple(float(v) for v in final),
        final_position_error=float(np.linalg.norm(final - polyline[-1])),
        velocity_max=rates[0], acceleration_max=rates[1], jerk_max=rates[2])
