"""Joint jog, the way out of a bound-violating position (plain numpy, no ROS).

Where the measured position lies outside the work area, beyond a lambda
bound, within a singularity margin or outside the joint range, every
tool-space move is rejected at sample 0.  A joint jog moves the sliders
along a straight line in joint space, ``q0 -> q0 + v * timeout`` (v the
slider velocities, m/s, scaled so that none exceeds ``speed_max``), and is
admitted only if, along the move, every bound the start violates improves
(its violation never grows and ends smaller) and no bound the start
satisfies becomes violated.  The check samples the line at
``config.sample_spacing / JOINT_SAMPLES_PER_SPACING`` in joint space: the
move is short (a few mm) and slow, and it is a way out, not a certified
path: the tool-space guard certifies what follows.

The move is one quintic rest-to-rest (the trajectory node's quintic Hermite
through two knots at rest is exactly the minimum-jerk polynomial), timed so
that each slider stays within its jog speed and the joint limits:
peak v = 1.875 d / T, a = 5.7735 d / T^2, j = 60 d / T^3.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from pkm_control.contract import GuardRequest
from pkm_control.outcome import CommonCode
from pkm_control.planning.codes import GuardCode
from pkm_control.planning.setpoints import TIME_QUANTUM
from pkm_control.planning.verdict import JointSamples, Verdict

__all__ = ['JOINT_SAMPLES_PER_SPACING', 'BOUND_CODES', 'plan_joint_jog', 'bound_violations']

JOINT_SAMPLES_PER_SPACING = 10
# Peaks of the minimum-jerk quintic of length d over T: v, a, j = factor * d / T^k.
QUINTIC_PEAKS = (1.875, 10.0 / math.sqrt(3.0), 60.0)
# The bounds, their code when the move would violate one the start satisfies.
BOUND_CODES = {
    'work area': GuardCode.OUTSIDE_WORK_AREA,
    'lambda_max': GuardCode.LAMBDA_ABOVE_MAX,
    'lambda_min': GuardCode.LAMBDA_BELOW_MIN,
    'parallel_margin': GuardCode.NEAR_PARALLEL_SINGULARITY,
    'serial_margin': GuardCode.NEAR_SERIAL_SINGULARITY,
    'joint range rho1': GuardCode.JOG_WORSENS,
    'joint range rho2': GuardCode.JOG_WORSENS,
    'z_range': GuardCode.OUTSIDE_Z_RANGE,
}
# A violation that changes by less than this (m or dimensionless) does not count as worse.
TOLERANCE = 1e-12


class _Samples(NamedTuple):
    violations: dict   # bound name -> (N,) violation (> 0 violated, <= 0 satisfied)
    solvable: np.ndarray  # (N,) bool: DK has a solution


def bound_violations(guard, joints) -> _Samples:
    """Each bound's violation at slider positions ``joints`` (N, 2) (m).

    Work area: distance outside [0, width] x [0, height] (m); lambda bounds
    and margins: how far beyond the bound; joint range: how far outside
    [0, Drho] (m).  <= 0 where the bound holds.
    """
    cfg, area = guard.config, guard.work_area
    span = guard.geometry.joint_range
    states = [guard.tool_state(q) for q in np.asarray(joints, dtype=float)]
    points = np.array([s.point for s in states])  # xy: the work area is planar
    outside = np.maximum.reduce([-points[:, 0], points[:, 0] - area.width, -points[:, 1],
                                 points[:, 1] - area.height])
    joints = np.asarray(joints, dtype=float)
    violations = {
        'work area': outside,
        'lambda_max': np.array([s.lambda1 for s in states]) - cfg.lambda_max,
        'lambda_min': cfg.lambda_min - np.array([s.lambda2 for s in states]),
        'parallel_margin': cfg.parallel_margin - np.array([s.parallel_distance
                                                           for s in states]),
        'serial_margin': cfg.serial_margin - np.array([s.serial_distance for s in states]),
        'joint range rho1': np.maximum(-joints[:, 0], joints[:, 0] - span),
        'joint range rho2': np.maximum(-joints[:, 1], joints[:, 1] - span),
    }
    if joints.shape[1] == 3 and cfg.z_range is not None:
        z_min, z_max = cfg.z_range
        violations['z_range'] = np.maximum(z_min - joints[:, 2], joints[:, 2] - z_max)
    return _Samples(violations, np.isfinite(points).all(axis=1))


def plan_joint_jog(guard, joints, velocity, timeout: float, speed_max: float) -> Verdict:
    """Check and time one joint jog from the measured ``joints`` (2,) (m); the verdict.

    :param velocity: Slider velocities (2,) (m/s), in the order of ``joints``.
    :param timeout: The move lasts ``timeout`` at its speed: it is v * timeout long.
    :param speed_max: Cap of each slider's speed (m/s).
    :return: Admitted: a :class:`Verdict` whose trajectory is the quintic
        (two knots at rest), its reason naming the bounds the start violates
        and that the move improves them.  Refused: JOG_WORSENS naming the
        violated bound that would grow, or the code of a bound the start
        satisfies that would be violated; DEGENERATE_PATH for zero velocity
        (a stop is a zero tool jog); NO_IK_SOLUTION where the struts cannot close.
    """
    request = GuardRequest.JOG_JOINTS
    q0 = np.asarray(joints, dtype=float)
    velocity = np.asarray(velocity, dtype=float)
    peak = float(np.abs(velocity).max())
    if peak == 0.0:
        return Verdict(GuardCode.DEGENERATE_PATH, f'{request}: zero velocity: nothing to move '
                       f'(a zero jog on {GuardRequest.JOG} stops)', request=request)
    velocity = velocity * min(1.0, speed_max / peak)
    step = velocity * timeout
    cfg = guard.config
    count = 1 + int(math.ceil(float(np.abs(step).max()) * JOINT_SAMPLES_PER_SPACING
                              / cfg.sample_spacing))
    line = q0 + np.linspace(0.0, 1.0, count + 1)[:, None] * step
    samples = bound_violations(guard, line)
    if not samples.solvable.all():
        index = int(np.flatnonzero(~samples.solvable)[0])
        return Verdict(GuardCode.NO_IK_SOLUTION, f'{request} refused: the struts cannot close '
                       f'at sliders {line[index].round(6).tolist()} m (sample {index}); '
                       f'nothing moves', request=request, index=index)
    violated = []
    for name, values in samples.violations.items():
        start, worst = float(values[0]), float(values.max())
        if start > 0.0:
            growth = np.diff(values)
            if (growth > TOLERANCE).any() or not values[-1] < start:
                k = int(np.flatnonzero(growth > TOLERANCE)[0]) + 1 if \
                    (growth > TOLERANCE).any() else len(values) - 1
                return Verdict(GuardCode.JOG_WORSENS, f'{request} refused: the start violates '
                               f'{name} by {start:.6g} and this direction does not improve it '
                               f'({float(values[k]):.6g} at sample {k}); nothing moves',
                               request=request, index=k)
            violated.append(f'{name} (violated by {start:.6g}, improved to '
                            f'{float(values[-1]):.6g})')
        elif worst > 0.0:
            k = int(np.flatnonzero(values > 0.0)[0])
            return Verdict(BOUND_CODES[name], f'{request} refused: the move would violate '
                           f'{name} (by {worst:.6g}; first at sample {k}), which the start '
                           f'satisfies; nothing moves', request=request, index=k)
    return _timed(guard, q0, step, velocity, violated)


def _timed(guard, q0, step, velocity, violated) -> Verdict:
    cfg = guard.config
    distance = np.abs(step)
    n = len(q0)  # the joints: the sliders, and the Z slide if the machine has one
    limits = (np.abs(velocity), np.asarray(cfg.max_joint_acceleration[:n], dtype=float),
              np.asarray(cfg.max_joint_jerk[:n], dtype=float))
    velocity_limit = np.minimum(limits[0], np.asarray(cfg.max_joint_velocity[:n], dtype=float))
    moving = distance > 0.0
    duration = 0.0
    for k, (factor, limit) in enumerate(zip(QUINTIC_PEAKS, (velocity_limit, *limits[1:]))):
        duration = max(duration, float(np.max(
            (factor * distance[moving] / limit[moving]) ** (1.0 / (k + 1)))))
    duration = math.ceil(duration / TIME_QUANTUM) * TIME_QUANTUM
    q1 = q0 + step
    rest = np.zeros((2, n))
    points = np.array([guard.tool_state(q).point_3d for q in (q0, q1)])
    trajectory = JointSamples(np.array([0.0, duration]), np.array([q0, q1]), rest, rest.copy(),
                              points, np.zeros(2, dtype=np.int64))
    what = ('the start violates ' + '; '.join(violated) + ': this direction improves it'
            if violated else 'the start satisfies every bound and the move keeps them')
    return Verdict(CommonCode.OK, f'{GuardRequest.JOG_JOINTS}: sliders '
                   f'{step.round(9).tolist()} m in {duration:.3f} s; {what}',
                   request=GuardRequest.JOG_JOINTS, duration=duration,
                   path_length=float(np.linalg.norm(points[1] - points[0])),
                   trajectory=trajectory)
