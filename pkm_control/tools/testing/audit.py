"""What users assert on, computed from recordings: plain numpy, no ROS.

The functions take arrays (a :class:`~pkm_control.tools.testing.recorders.JointSamples`
or plain (N, 2) joint positions) and a :class:`~pkm_control.machine.Machine`;
tool points are in the workpiece frame {w} of the machine's work area, the
frame of ``tool_target`` and ``tool_path``, in metres.

* :func:`tool_points`: direct kinematics of joint positions, in {w}.
* :func:`contour_error`: distance of those points to the programmed polyline.
* :func:`following_error`: measured minus commanded slider position, the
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


def tool_points(machine, positions) -> np.ndarray:
    """Tool points (N, 2) in the workpiece frame (m) for slider positions (N, 2) (m).

    NaN where the struts cannot close.
    """
    points, _ = kinematics.direct_kinematics(machine.geometry,
                                             np.asarray(positions, dtype=float).reshape(-1, 2))
    return machine.work_area.to_workpiece(points)


def contour_error(machine, positions, polyline) -> np.ndarray:
    """Distance (N,) (m) of each measured tool point to the polyline (M, 2) in {w} (m).

    :param positions: Slider positions (N, 2) (m), e.g. ``joint_states`` samples.
    :param polyline: The programmed path in the workpiece frame, the approach
        from the start point included (see ``Run.polyline``).
    """
    distance, _ = distance_to_polyline(tool_points(machine, positions), polyline)
    return distance


def following_error(commands, states) -> np.ndarray:
    """Measured minus commanded slider position (M, 2) (m) at each measurement's stamp.

    The command is interpolated linearly between the two commands around the
    measurement's stamp; measurements outside the commands' time span are
    left out (before the first command nothing was commanded).

    :param commands: JointSamples of ``joint_commands``.
    :param states: JointSamples of ``joint_states``.
    """
    c_t, c_p = np.asarray(commands.stamps), np.asarray(commands.positions)
    s_t, s_p = np.asarray(states.stamps), np.asarray(states.positions)
    if len(c_t) < 2 or len(s_t) == 0:
        return np.zeros((0, 2))
    order = np.argsort(c_t, kind='stable')
    c_t, c_p = c_t[order], c_p[order]
    inside = (s_t >= c_t[0]) & (s_t <= c_t[-1])
    t = s_t[inside]
    commanded = np.stack([np.interp(t, c_t, c_p[:, axis]) for axis in range(2)], axis=1)
    return s_p[inside] - commanded


def lambda_range(machine, positions) -> tuple:
    """(smallest lambda2, largest lambda1) over slider positions (N, 2) (m); dimensionless.

    lambda1 >= lambda2 are the singular values of J = A^-1 B (joint rates to
    tool velocity), as the guard and ``tool_state/metrics`` use them.
    """
    joints = np.asarray(positions, dtype=float).reshape(-1, 2)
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
    following_error_max: float     # largest |measured - commanded| of either slider
    lambda_min: float              # smallest lambda2 met
    lambda_max: float              # largest lambda1 met
    final_position: tuple          # last measured tool point (x, y) in {w}
    final_position_error: float    # its distance to the path's last point
    velocity_max: tuple            # per slider, of the commands (NaN without commands)
    acceleration_max: tuple        # per slider, of the commands
    jerk_max: tuple                # per slider, of the commands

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
                f'  final position        ({self.final_position[0]:.6f}, '
                f'{self.final_position[1]:.6f}) m, {um(self.final_position_error)} from the end\n'
                f'  commanded peak        v {pair(self.velocity_max, "m/s")}; '
                f'a {pair(self.acceleration_max, "m/s^2")}; j {pair(self.jerk_max, "m/s^3")}')


def _peak(values) -> tuple:
    values = np.asarray(values)
    if not len(values):
        return (float('nan'), float('nan'))
    return tuple(float(v) for v in np.abs(values).max(axis=0))


def audit_motion(machine, polyline, states, commands: Optional[object] = None) -> MotionAudit:
    """Contour and following error, lambda, final position and peak rates of one motion.

    :param machine: The machine the nodes run (``NodeSet.machine``).
    :param polyline: The programmed path (M, 2) in {w} (m), approach included.
    :param states: JointSamples of ``joint_states`` over the motion.
    :param commands: JointSamples of ``joint_commands`` over the motion, or None
        (then following error and the rates are NaN).
    :raises ValueError: if ``states`` holds no sample.
    """
    if not len(states):
        raise ValueError('no joint_states samples to audit')
    polyline = np.atleast_2d(np.asarray(polyline, dtype=float))
    final = tool_points(machine, states.positions[-1:])[0]
    low, high = lambda_range(machine, states.positions)
    nan = float('nan')
    following, rates = nan, ((nan, nan),) * 3
    if commands is not None and len(commands) > 1:
        error = following_error(commands, states)
        following = float(np.abs(error).max()) if len(error) else nan
        rates = tuple(_peak(d) for d in derivatives(commands.stamps, commands.positions))
    return MotionAudit(
        samples=len(states),
        contour_error_max=float(np.nanmax(contour_error(machine, states.positions, polyline))),
        following_error_max=following, lambda_min=low, lambda_max=high,
        final_position=(float(final[0]), float(final[1])),
        final_position_error=float(np.hypot(*(final - polyline[-1]))),
        velocity_max=rates[0], acceleration_max=rates[1], jerk_max=rates[2])
