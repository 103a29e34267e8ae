"""Stopping: the jerk-limited brake, its exact reach, and the stop plans (no ROS).

Ruckig 0.19.4 ignores position limits, so the follower proves every new
command state able to stop inside the joint range: an offline ``calculate``
of the brake to rest (velocity interface) and :func:`brake_extrema`, the
exact extrema of its profile phases (``position_extrema`` of such a
trajectory reports a wrong minimum in this build).  Far from the range ends
:func:`brake_distance_bound` spares that calculation.  :func:`plan_brake`
and :func:`plan_hold` set a Ruckig input up for the two ways a motion
ends: braking to rest, and holding where the command stands.
"""

from __future__ import annotations

import math

from ruckig import ControlInterface, InputParameter, Synchronization, Trajectory

from pkm_control.outcome import OK, Outcome
from pkm_control.runtime.codes import FollowerCode
from pkm_control.runtime.setpoint import AT_REST_VELOCITY

__all__ = ['brake_extrema', 'brake_distance_bound', 'plan_brake', 'plan_hold', 'BrakeCheck',
           'AT_REST_ACCELERATION']

# Accelerations (m/s^2) below this count as at rest.
AT_REST_ACCELERATION = 1e-9


def _segment_extrema(lo, hi, duration, p0, v0, a0, j0):
    """Widen (lo, hi) by a constant-jerk segment's end and interior extrema."""
    if duration <= 0.0:
        return lo, hi
    end = p0 + duration * (v0 + duration * (0.5 * a0 + duration * j0 / 6.0))
    lo, hi = min(lo, end), max(hi, end)
    roots = ()
    if j0 != 0.0:
        disc = a0 * a0 - 2.0 * j0 * v0
        if disc >= 0.0:
            sq = math.sqrt(disc)
            roots = ((-a0 + sq) / j0, (-a0 - sq) / j0)
    elif a0 != 0.0:
        roots = (-v0 / a0,)
    for r in roots:
        if 0.0 < r < duration:
            value = p0 + r * (v0 + r * (0.5 * a0 + r * j0 / 6.0))
            lo, hi = min(lo, value), max(hi, value)
    return lo, hi


def brake_extrema(trajectory: Trajectory):
    """Exact per-DoF (min, max) position of a single-section Ruckig trajectory.

    Computed from the profile phases (constant jerk each), including the
    brake pre-phases Ruckig adds when the start state exceeds the limits.
    """
    extrema = []
    for profile in trajectory.profiles[0]:
        p = profile.p
        lo = hi = p[0]
        brake = profile.brake
        if brake.duration > 0.0:
            bt, bp, bv, ba, bj = brake.t, brake.p, brake.v, brake.a, brake.j
            lo = hi = bp[0]
            for i in range(2):  # Ruckig's brake has two phases
                lo, hi = _segment_extrema(lo, hi, bt[i], bp[i], bv[i], ba[i], bj[i])
        t, v, a, j = profile.t, profile.v, profile.a, profile.j
        lo, hi = min(lo, p[0]), max(hi, p[0])
        for i in range(7):
            lo, hi = _segment_extrema(lo, hi, t[i], p[i], v[i], a[i], j[i])
        extrema.append((lo, hi))
    return extrema


def brake_distance_bound(velocity, acceleration, max_acceleration, max_jerk):
    """An upper bound (m) on how far a time-optimal brake to rest moves.

    The speed never exceeds v' = |v| + a^2 / (2 j) (the acceleration is
    first brought to zero at most), and the brake lasts at most
    |a| / j + v' / a_max + a_max / j (ramp a to zero, then a full
    deceleration with its jerk ramps); the distance is below their product.
    Used to skip the exact check far from the range ends.
    """
    peak = abs(velocity) + acceleration * acceleration / (2.0 * max_jerk)
    duration = (abs(acceleration) / max_jerk + peak / max_acceleration
                + max_acceleration / max_jerk)
    return peak * duration


def plan_brake(inp: InputParameter) -> None:
    """Set ``inp`` up for the time-optimal brake to rest, each joint on its own."""
    rest = [0.0] * inp.degrees_of_freedom
    inp.control_interface = ControlInterface.Velocity
    inp.synchronization = Synchronization.No
    inp.minimum_duration = None
    inp.target_velocity = rest
    inp.target_acceleration = rest


def plan_hold(inp: InputParameter) -> bool:
    """Set ``inp`` up to hold the current position; False if it is not at rest.

    A state still moving cannot be held (the caller brakes instead); one at
    rest gets the round-off a finished profile leaves (~1e-17 in v and a)
    snapped to zero.
    """
    rest = [0.0] * inp.degrees_of_freedom
    inp.control_interface = ControlInterface.Position
    inp.synchronization = Synchronization.Time
    inp.minimum_duration = None
    inp.target_position = list(inp.current_position)
    inp.target_velocity = rest
    inp.target_acceleration = rest
    if any(abs(x) > AT_REST_VELOCITY for x in inp.current_velocity) or \
            any(abs(x) > AT_REST_ACCELERATION for x in inp.current_acceleration):
        return False
    inp.current_velocity = rest
    inp.current_acceleration = rest
    return True


class BrakeCheck:
    """Whether the jerk-limited brake from a state stops inside the joint range.

    Holds the offline brake input and its trajectory, reused every cycle.

    :param joints: Degrees of freedom (2, or 3 with the Z slide).
    """

    def __init__(self, joints: int = 2):
        probe = InputParameter(joints)
        plan_brake(probe)
        self._probe = probe
        self._trajectory = Trajectory(joints)

    def apply_limits(self, limits) -> None:
        """Brake with these :class:`~pkm_control.runtime.config.JointLimits`."""
        self._probe.max_velocity = list(limits.max_velocity)
        self._probe.max_acceleration = list(limits.max_acceleration)
        self._probe.max_jerk = list(limits.max_jerk)

    def check(self, otg, config, position, velocity, acceleration,
              what: str = 'the next command') -> Outcome:
        """OK, or JOINT_RANGE if the brake from this state leaves the range.

        :param otg: The Ruckig object to calculate the brake with.
        :param config: The :class:`~pkm_control.runtime.config.FollowerConfig`.
        :param position: (m) per joint; ``velocity`` (m/s), ``acceleration`` (m/s^2).
        :param what: The state's name in the reason.
        """
        bounds = config.bounds
        limits = config.limits
        for j, (low, high) in enumerate(bounds):
            reach = brake_distance_bound(velocity[j], acceleration[j],
                                         limits.max_acceleration[j], limits.max_jerk[j])
            if not low + reach < position[j] < high - reach:
                break
        else:
            return OK  # far from every end: no brake can get there
        probe = self._probe
        probe.current_position = list(position)
        probe.current_velocity = list(velocity)
        probe.current_acceleration = list(acceleration)
        otg.calculate(probe, self._trajectory)
        tol = config.joint_range_tolerance
        for j, ((lo, hi), (low, high)) in enumerate(zip(brake_extrema(self._trajectory),
                                                         bounds)):
            if lo < low - tol or hi > high + tol:
                value = lo if lo < low - tol else hi
                what_range = 'z_range' if j == 2 else 'the joint range'
                return Outcome(FollowerCode.JOINT_RANGE,
                               f'{config.joint_names[j]} could not stop inside {what_range}: '
                               f'a brake from {what} reaches {value:.6g} m, range '
                               f'[{low:.6g}, {high:.6g}] m (tolerance {tol:g} m)')
        return OK

    def reach(self, otg, position, velocity, acceleration):
        """Per joint, how far (m) the jerk-limited brake from this state moves."""
        probe = self._probe
        probe.current_position = list(position)
        probe.current_velocity = list(velocity)
        probe.current_acceleration = list(acceleration)
        otg.calculate(probe, self._trajectory)
        return [max(hi - p, p - lo) for p, (lo, hi) in
                zip(position, brake_extrema(self._trajectory))]
