"""The trajectory follower as a library: limits, streaming, faults, refusals.

Time is passed in explicitly and the axes are played by the test (feedback
= the command, stamped with its time, unless a test breaks it); nothing
here touches ROS.  Expected figures come from the limits, the setpoint and
the timeouts the test sets, never from a previous run.

Limits are checked on the command stream itself, differentiated by its
stamps with divided differences: the k-th divided difference of a function
equals a weighted mean of its k-th derivative over the samples' span, so
for a stream that obeys |v| <= V, |a| <= A, |j| <= J the differences obey
the same bounds exactly, up to floating-point round-off.  The stated
tolerance is that round-off (LIMIT_TOLERANCE, relative) and nothing more.
"""

import math

import numpy as np
import pytest
from ruckig import ControlInterface, InputParameter, Ruckig, RuckigError, Synchronization, \
    Trajectory

from pkm_control.kinematics import Geometry, direct_kinematics, direct_kinematics_point
from pkm_control.runtime.brake import brake_distance_bound, brake_extrema
from pkm_control.runtime.config import FollowerConfig, JointLimits
from pkm_control.runtime.feed import SCALE_BUDGET_FLOOR
from pkm_control.runtime.follower import TrajectoryFollower
from pkm_control.runtime.setpoint import SetpointTrajectory, validate_setpoint
from pkm_control.runtime.stream import reachable_target

# Orthoglide of the paper (L = 1.06 m), built by hand (brief): Drho = 1.176 m.
GEOMETRY = Geometry(math.pi / 4, 3 * math.pi / 4, 10 / math.sqrt(26) * 1.06, 1.06,
                    4 / math.sqrt(13) * 1.06)
DRHO = GEOMETRY.joint_range
LIMITS = JointLimits((0.5, 0.4), (2.0, 1.5), (20.0, 15.0))
NAMES = ('rho1', 'rho2')
PERIOD = 0.002
# Relative tolerance on the differentiated stream: round-off only.  The
# third divided difference of positions ~1 m stored with 1e-16 relative
# error at a 2 ms period is ~1e-7 m/s^3; Ruckig's own profile arithmetic is
# of the same order.  1e-6 of the limit is far above both and far below any
# real violation.
LIMIT_TOLERANCE = 1e-6
START = (0.5, 0.6)


def make(**overrides):
    config = dict(joint_range=DRHO, limits=LIMITS, control_period=PERIOD, joint_names=NAMES,
                  geometry=GEOMETRY)
    config.update(overrides)
    return TrajectoryFollower(FollowerConfig(**config))


class Axes:
    """Drives the follower on a fixed clock; plays perfect axes (echo) by default.

    ``feedback`` may be replaced per test: a callable (follower, now,
    command) that reports what the axes measure, or None for silence.
    """

    def __init__(self, follower, start=START, now=0.0, period=None):
        self.follower = follower
        self.now = now
        self.period = period or follower.config.control_period
        self.commands = []
        self.feedback = self.echo
        assert follower.feedback(now, NAMES, start, (0.0, 0.0), stamp=now).ok
        self.step()

    @staticmethod
    def echo(follower, now, command):
        follower.feedback(now, NAMES, command.position, command.velocity, stamp=command.time)

    def step(self, now=None):
        self.now = self.now + self.period if now is None else now
        command = self.follower.tick(self.now)
        if command is not None:
            self.commands.append(command)
            if self.feedback is not None:
                self.feedback(self.follower, self.now, command)
        return command

    def run(self, duration=None, until=None, limit=60.0):
        """Step for ``duration`` s, or until ``until()`` is true (fails after ``limit`` s)."""
        end = self.now + (duration if duration is not None else limit)
        while self.now < end - 1e-12:
            self.step()
            if until is not None and until():
                return self.now
        assert until is None, f'condition not met within {limit} s'
        return self.now

    def submit(self, times, positions, velocities, names=NAMES, start_time=None):
        return self.follower.submit(self.now, names, times, positions, velocities, start_time)


def stream(commands):
    """(times, positions (N, 2), velocities (N, 2)) of a command list."""
    times = np.array([c.time for c in commands])
    return (times, np.array([c.position for c in commands]),
            np.array([c.velocity for c in commands]))


def divided_derivatives(times, positions):
    """First, second and third derivatives estimated by divided differences."""
    t = times[:, None]
    d1 = np.diff(positions, axis=0) / np.diff(t, axis=0)
    d2 = np.diff(d1, axis=0) / (t[2:] - t[:-2])
    d3 = np.diff(d2, axis=0) / (t[3:] - t[:-3])
    return d1, 2.0 * d2, 6.0 * d3


def assert_within_limits(commands, limits=LIMITS, what=''):
    times, positions, velocities = stream(commands)
    assert (np.diff(times) > 0).all(), 'command times must increase'
    v, a, j = divided_derivatives(times, positions)
    for name, values, bound in (('velocity', v, limits.max_velocity),
                                ('acceleration', a, limits.max_acceleration),
                                ('jerk', j, limits.max_jerk),
                                ('commanded velocity', velocities, limits.max_velocity)):
        worst = np.abs(values).max(axis=0)
        for joint in range(2):
            assert worst[joint] <= bound[joint] * (1.0 + LIMIT_TOLERANCE), (
                f'{what}: {name} of {NAMES[joint]} reaches {worst[joint]!r}, '
                f'limit {bound[joint]}')
    return v, a, j


def peak_use(commands, limits=LIMITS):
    """Largest |derivative| / limit reached, per derivative (shows a test saturates)."""
    times, positions, _ = stream(commands)
    v, a, j = divided_derivatives(times, positions)
    return [float(np.max(np.abs(x) / np.array(bound)))
            for x, bound in ((v, limits.max_velocity), (a, limits.max_acceleration),
                             (j, limits.max_jerk))]


def line(start, end, duration, samples=2):
    """A straight joint-space setpoint at constant speed that ends at rest.

    Infeasible when short: a velocity step at both ends.
    """
    times = np.linspace(0.0, duration, samples)
    s = times / duration
    positions = np.outer(1 - s, start) + np.outer(s, end)
    velocity = (np.asarray(end) - np.asarray(start)) / duration
    velocities = np.tile(velocity, (samples, 1))
    velocities[0] = 0.0
    velocities[-1] = 0.0
    return times, positions, velocities


def smooth_move(start, end, duration, step=0.01):
    """Rest-to-rest quintic (smoothstep) in joint space, sampled every ``step`` s."""
    times = np.arange(0.0, duration + 1e-12, step)
    times[-1] = duration
    s = times / duration
    shape = s ** 3 * (10 - 15 * s + 6 * s * s)
    rate = 30 * s * s * (1 - s) ** 2 / duration
    delta = np.asarray(end) - np.asarray(start)
    return times, np.asarray(start) + np.outer(shape, delta), np.outer(rate, delta)


def limit_move(start, end, limits=LIMITS, step=0.02):
    """A rest-to-rest straight joint-space move that uses every limit fully (7 phases).

    The time-optimal jerk-limited profile along the line, computed here by
    hand (jerk +J, 0, -J, 0, -J, 0, +J) with the path limits of the binding
    joints: on each of velocity, acceleration and jerk some joint is exactly
    at its limit.  Knots at the phase boundaries and every <= ``step`` s in
    between; each phase is one cubic, so the cubic (and the quintic) Hermite
    of the knots is the profile exactly, C2 across the knots.

    :return: (times (s), positions (m), velocities (m/s), accelerations (m/s^2)).
    """
    delta = np.subtract(end, start).astype(float)
    length = float(np.linalg.norm(delta))
    u = np.abs(delta) / length
    with np.errstate(divide='ignore'):
        vs, acc, jerk = (float(np.min(np.asarray(bound) / u)) for bound in
                         (limits.max_velocity, limits.max_acceleration, limits.max_jerk))
    tj = acc / jerk
    ta = vs / acc - tj
    tv = length / vs - (ta + 2 * tj)
    assert ta >= 0.0 and tv >= 0.0, 'limit_move: too short to reach every limit'
    phases = [(jerk, tj), (0.0, ta), (-jerk, tj), (0.0, tv), (-jerk, tj), (0.0, ta),
              (jerk, tj)]
    times, states = [0.0], [(0.0, 0.0, 0.0)]
    t, (x, v, a) = 0.0, states[0]
    for j, duration in phases:
        pieces = max(1, int(math.ceil(duration / step - 1e-9)))
        h = duration / pieces
        for _ in range(pieces if duration > 0.0 else 0):
            x, v, a = x + v * h + a * h * h / 2 + j * h ** 3 / 6, v + a * h + j * h * h / 2, \
                a + j * h
            t += h
            times.append(t)
            states.append((x, v, a))
    states = np.array(states)
    states[-1] = (length, 0.0, 0.0)  # the profile's own end, without the sum's round-off
    direction = delta / length
    return (np.array(times), np.asarray(start) + np.outer(states[:, 0], direction),
            np.outer(states[:, 1], direction), np.outer(states[:, 2], direction))


def wave(duration, fraction, step, centre=START):
    """A smooth two-joint wave using ``fraction`` of the limits, rest to rest."""
    amplitude = 0.1
    omega = fraction * min(LIMITS.max_velocity[1] / amplitude,
                           math.sqrt(LIMITS.max_acceleration[1] / amplitude),
                           (LIMITS.max_jerk[1] / amplitude) ** (1 / 3))
    ramp = 1.0

    def envelope(x):
        x = np.clip(x, 0.0, 1.0)
        return x ** 3 * (10 - 15 * x + 6 * x * x)

    def f(t):
        return envelope(t / ramp) * envelope((duration - t) / ramp) * np.sin(omega * t) * amplitude

    times = np.arange(0.0, duration + 1e-12, step)
    times[-1] = duration
    q = f(times)
    dq = (f(times + 1e-7) - f(times - 1e-7)) / 2e-7
    dq[0] = dq[-1] = 0.0
    return (times, np.stack([centre[0] + q, centre[1] - 0.7 * q], axis=1),
            np.stack([dq, -0.7 * dq], axis=1))


# ------------------------------------------------------------------ setpoints
def test_hermite_reproduces_a_cubic_exactly():
    # Cubic Hermite interpolation is exact for cubics: sampling the knots of
    # p(t) = c0 + c1 t + c2 t^2 + c3 t^3 must give p, p' and p'' everywhere.
    c = np.array([[0.3, 0.2, -0.1, 0.05], [0.7, -0.1, 0.04, -0.02]])

    def p(t):
        return c[:, 0] + c[:, 1] * t + c[:, 2] * t ** 2 + c[:, 3] * t ** 3

    def dp(t):
        return c[:, 1] + 2 * c[:, 2] * t + 3 * c[:, 3] * t ** 2

    def ddp(t):
        return 2 * c[:, 2] + 6 * c[:, 3] * t

    times = [0.0, 0.3, 0.35, 1.0, 2.0]
    setpoint = SetpointTrajectory(times, [p(t) for t in times], [dp(t) for t in times])
    for t in np.linspace(0.0, 1.999, 97):
        pos, vel, acc = setpoint.sample(float(t))
        assert np.allclose(pos, p(t), atol=1e-12)
        assert np.allclose(vel, dp(t), atol=1e-11)
        assert np.allclose(acc, ddp(t), atol=1e-9)


def test_sample_before_start_and_after_end():
    setpoint = SetpointTrajectory([0.0, 1.0], [(0.1, 0.2), (0.3, 0.4)], [(0.05, 0.0), (0, 0)])
    assert setpoint.sample(-1.0) == ((0.1, 0.2), (0.05, 0.0), (0.0, 0.0))
    assert setpoint.sample(5.0) == ((0.3, 0.4), (0.0, 0.0), (0.0, 0.0))


CONFIG = FollowerConfig(joint_range=DRHO, limits=LIMITS, control_period=PERIOD)
GOOD = dict(names=NAMES, times=[0.0, 1.0], positions=[(0.5, 0.6), (0.6, 0.6)],
            velocities=[(0.0, 0.0), (0.0, 0.0)])


@pytest.mark.parametrize('change, code, words', [
    (dict(names=('rho1', 'rho3')), 'JOINT_NAMES', ['rho1', 'rho2']),
    (dict(names=('rho1', 'rho1')), 'JOINT_NAMES', ['rho1']),
    (dict(names=('rho1',)), 'JOINT_NAMES', ['rho2']),
    (dict(times=[], positions=[], velocities=[]), 'NO_POINTS', ['points']),
    (dict(positions=[(0.5,), (0.6, 0.6)]), 'WRONG_LENGTH', ['points[0].positions']),
    (dict(velocities=[(0.0, 0.0), (0.0, 0.0, 0.0)]), 'WRONG_LENGTH', ['points[1].velocities']),
    (dict(velocities=[(0.0, 0.0)]), 'WRONG_LENGTH', ['velocities']),
    (dict(positions=[(0.5, 0.6), (math.nan, 0.6)]), 'NON_FINITE', ['points[1].positions']),
    (dict(velocities=[(0.0, math.inf), (0.0, 0.0)]), 'NON_FINITE', ['points[0].velocities']),
    (dict(times=[0.0, math.nan]), 'NON_FINITE', ['time_from_start']),
    (dict(times=[-0.1, 1.0]), 'FIRST_TIME_NOT_ZERO', ['points[0].time_from_start', '0']),
    (dict(times=[0.0, 0.0]), 'TIME_NOT_INCREASING', ['points[1]']),
    (dict(times=[0.0, 1.0, 0.5], positions=[(0.5, 0.6)] * 3, velocities=[(0, 0)] * 3),
     'TIME_NOT_INCREASING', ['points[2]']),
    (dict(positions=[(0.5, 0.6), (-0.001, 0.6)]), 'OUTSIDE_JOINT_RANGE',
     ['rho1', 'points[1]', f'{DRHO:.6g}']),
    (dict(positions=[(0.5, 0.6), (0.5, DRHO + 0.001)]), 'OUTSIDE_JOINT_RANGE',
     ['rho2', f'{DRHO:.6g}']),
    # Knots inside, the Hermite curve between them outside: 2 mm from the
    # end at 0.4 m/s both ways over 1 s overshoots by ~0.1 m.
    (dict(positions=[(0.5, DRHO - 0.002), (0.5, DRHO - 0.002)],
          velocities=[(0.0, 0.4), (0.0, 0.0)]),
     'OUTSIDE_JOINT_RANGE', ['rho2', 'between points[0] and points[1]']),
    (dict(velocities=[(0.0, 0.0), (0.1, 0.0)]), 'NOT_AT_REST_AT_END', ['points[1].velocities']),
])
def test_bad_setpoints_are_refused_with_a_reason(change, code, words):
    request = dict(GOOD, **change)
    setpoint, verdict = validate_setpoint(CONFIG, request['names'], request['times'],
                                          request['positions'], request['velocities'])
    assert setpoint is None
    assert verdict.code == code, verdict
    for word in words:
        assert word in verdict.reason, (word, verdict.reason)


def _quintic_values(h, q0, q1, v0, v1, a0, a1, f):
    """The quintic Hermite of one segment at fractions f, solved here from its end conditions."""
    # In the fraction f (0..1): p(f) = sum c_k f^k with p, p', p'' at both ends given.
    rows = [[f0 ** k if d == 0 else (k * f0 ** (k - 1) if d == 1 and k else
                                     (k * (k - 1) * f0 ** (k - 2) if d == 2 and k > 1 else 0.0))
             for k in range(6)] for f0 in (0.0, 1.0) for d in (0, 1, 2)]
    ends = [q0, v0 * h, a0 * h * h, q1, v1 * h, a1 * h * h]
    c = np.linalg.solve(np.array(rows), np.array(ends))
    return sum(c[k] * f ** k for k in range(6))


def test_quintic_range_check_matches_a_dense_audit():
    # Random two-knot quintics near the top of the stroke: refused exactly when
    # the test's own quintic, sampled densely, leaves the range (up to a band
    # of 1e-9 m either side, which the sampling and the bounds' slack need).
    rng = np.random.default_rng(7)
    f = np.linspace(0.0, 1.0, 4001)
    refused = accepted = 0
    for _ in range(300):
        h = float(rng.uniform(0.01, 0.5))
        q0, q1 = DRHO - rng.uniform(0.0, 2e-3, 2)
        v0, v1 = rng.uniform(-0.05, 0.05, 2)
        a0, a1 = rng.uniform(-2.0, 2.0, 2)
        peak = _quintic_values(h, q0, q1, v0, v1, a0, a1, f).max()
        setpoint, verdict = validate_setpoint(
            CONFIG, ('rho1', 'rho2'), [0.0, h], [(0.5, q0), (0.5, q1)],
            [(0.0, v0), (0.0, v1)], accelerations=[(0.0, a0), (0.0, a1)])
        if peak > DRHO + 1e-9:
            assert verdict.code == 'OUTSIDE_JOINT_RANGE', (h, q0, q1, v0, v1, a0, a1, peak)
            refused += 1
        elif peak < DRHO - 1e-9:
            assert verdict.ok, (verdict, h, q0, q1, v0, v1, a0, a1, peak)
            accepted += 1
    assert refused > 50 and accepted > 50  # both sides of the bound were tried


def test_a_good_setpoint_is_accepted_in_any_name_order():
    setpoint, verdict = validate_setpoint(CONFIG, ('rho2', 'rho1'), [0.0, 1.0],
                                          [(0.6, 0.5), (0.6, 0.7)], [(0, 0), (0, 0)])
    assert verdict.ok, verdict
    # Internal order is (rho1, rho2): the second knot moves rho1 to 0.7.
    assert setpoint.positions[1] == (0.7, 0.6)


def test_hull_peaks_bound_the_quintic_rates_sampled_densely():
    # The Bernstein hulls the limit check passes a setpoint on must never be
    # below the true peak |v|, |a|, |j| of a segment: audited against the
    # test's own quintic (solved from the end conditions), sampled densely.
    rng = np.random.default_rng(3)
    f = np.linspace(0.0, 1.0, 2001)
    for _ in range(40):
        knots = int(rng.integers(2, 6))
        times = np.cumsum(np.r_[0.0, rng.uniform(0.005, 0.2, knots - 1)])
        q, v, a = (rng.normal(scale=s, size=(knots, 2)) for s in (0.01, 0.1, 1.0))
        setpoint = SetpointTrajectory(times, q, v, accelerations=a)
        hulls = setpoint.hull_peaks()
        for m in range(knots - 1):
            h = times[m + 1] - times[m]
            for j in range(2):
                rows = [[f0 ** k if d == 0 else (k * f0 ** (k - 1) if d == 1 and k else
                                                 (k * (k - 1) * f0 ** (k - 2) if d == 2 and k > 1
                                                  else 0.0)) for k in range(6)]
                        for f0 in (0.0, 1.0) for d in (0, 1, 2)]
                ends = [q[m, j], v[m, j] * h, a[m, j] * h * h,
                        q[m + 1, j], v[m + 1, j] * h, a[m + 1, j] * h * h]
                power = np.polynomial.Polynomial(np.linalg.solve(np.array(rows), ends))
                for order in (1, 2, 3):
                    peak = np.abs(power.deriv(order)(f)).max() / h ** order
                    assert hulls[order - 1, m, j] >= peak * (1 - 1e-9), (order, m, j)


def test_the_coefficients_follow_the_knots_through_an_append():
    # validate_setpoint hands the coefficients of its range check on (one
    # computation per setpoint); after an append they are those of the knots held.
    def fresh(setpoint):
        return SetpointTrajectory(setpoint.times, setpoint.positions, setpoint.velocities,
                                  accelerations=setpoint.accelerations).coefficients()
    names = ('rho2', 'rho1')  # reordered into the internal order first
    setpoint, verdict = validate_setpoint(
        CONFIG, names, [0.0, 0.1, 0.2], [(0.6, 0.5), (0.6, 0.51), (0.6, 0.52)],
        [(0.0, 0.0), (0.0, 0.1), (0.0, 0.1)], accelerations=[(0.0, 0.0), (0.0, 1.0), (0.0, 0.0)])
    assert verdict.ok, verdict
    assert np.array_equal(setpoint.coefficients(), fresh(setpoint))
    window, verdict = validate_setpoint(
        CONFIG, names, [0.2, 0.3], [(0.6, 0.52), (0.6, 0.53)], [(0.0, 0.1), (0.0, 0.0)],
        accelerations=[(0.0, 0.0), (0.0, 0.0)])
    assert verdict.ok and window.continuation, verdict
    setpoint.append(window, keep_from=0.15)
    assert len(setpoint.times) == 3
    assert np.array_equal(setpoint.coefficients(), fresh(setpoint))


def test_quintic_setpoints_are_range_checked_on_the_quintic():
    # Knots inside, at rest at both ends, but an acceleration of 40 m/s^2
    # at the start over 1 s: the quintic overshoots the range end by far,
    # audited here by the test's own quintic (solved from the end conditions).
    q0, q1, a0 = DRHO - 0.01, DRHO - 0.01, 40.0
    system = np.array([[1.0, 1.0, 1.0], [3.0, 4.0, 5.0], [6.0, 12.0, 20.0]])
    c3, c4, c5 = np.linalg.solve(system, [q1 - q0 - a0 / 2, -a0, -a0])
    f = np.linspace(0.0, 1.0, 1001)
    peak = (q0 + a0 / 2 * f ** 2 + c3 * f ** 3 + c4 * f ** 4 + c5 * f ** 5).max()
    assert peak > DRHO
    times, positions, velocities = [0.0, 1.0], [(0.5, q0), (0.5, q1)], [(0, 0), (0, 0)]
    setpoint, verdict = validate_setpoint(CONFIG, ('rho1', 'rho2'), times, positions,
                                          velocities, accelerations=[(0, a0), (0, 0)])
    assert setpoint is None and verdict.code == 'OUTSIDE_JOINT_RANGE', verdict
    assert 'quintic Hermite' in verdict.reason and 'rho2' in verdict.reason
    # The same knots without accelerations are the cubic: a straight rest, accepted.
    setpoint, verdict = validate_setpoint(CONFIG, ('rho1', 'rho2'), times, positions,
                                          velocities)
    assert verdict.ok and not setpoint.quintic
    # Empty accelerations in every point (a hand-made message) mean the cubic too.
    setpoint, verdict = validate_setpoint(CONFIG, ('rho1', 'rho2'), times, positions,
                                          velocities, accelerations=[(), ()])
    assert verdict.ok and not setpoint.quintic
    # Accelerations in internal order, checked for length and finiteness.
    setpoint, verdict = validate_setpoint(CONFIG, ('rho2', 'rho1'), times, positions,
                                          velocities, accelerations=[(0.1, 0.2), (0, 0)])
    assert verdict.ok and setpoint.quintic and setpoint.accelerations[0] == (0.2, 0.1)
    _, verdict = validate_setpoint(CONFIG, ('rho1', 'rho2'), times, positions, velocities,
                                   accelerations=[(0.0,), (0, 0)])
    assert verdict.code == 'WRONG_LENGTH' and 'points[0].accelerations' in verdict.reason
    _, verdict = validate_setpoint(CONFIG, ('rho1', 'rho2'), times, positions, velocities,
                                   accelerations=[(0, 0), (math.nan, 0)])
    assert verdict.code == 'NON_FINITE' and 'points[1].accelerations' in verdict.reason


def test_refused_setpoints_leave_the_motion_running():
    axes = Axes(make())
    assert axes.submit(*smooth_move(START, (0.8, 0.8), 2.0)).ok
    axes.run(0.5)
    progress = axes.follower.progress
    verdict = axes.submit([0.0, 1.0], [(0.5, 0.6), (2.0, 0.6)], [(0, 0), (0, 0)])
    assert verdict.code == 'OUTSIDE_JOINT_RANGE'
    assert axes.follower.state == 'moving'
    axes.run(until=lambda: axes.follower.state == 'idle', limit=3.0)
    assert progress < axes.follower.progress == 1.0
    assert axes.commands[-1].position == pytest.approx((0.8, 0.8), abs=1e-9)
    values = dict(axes.follower.status(axes.now).values)
    assert values['setpoints_refused'] == '1' and values['setpoints_accepted'] == '1'
    assert values['last_refusal'].startswith('OUTSIDE_JOINT_RANGE: rho1 = 2 m')


# ------------------------------------------------------------------ limits
def test_limits_at_start_on_a_move_that_uses_every_limit():
    # Two knots 0.4 m apart in 10 ms ask for 60 m/s: refused, nothing moves.
    axes = Axes(make())
    verdict = axes.submit(*line(START, (0.9, 0.2), 0.01))
    assert verdict.code == 'BEYOND_LIMITS' and 'max_joint_velocity' in verdict.reason
    axes.run(0.1)
    assert all(c.position == START for c in axes.commands)
    # The same move, timed to use every limit fully: the command saturates
    # every limit and passes none.
    times, positions, velocities, _ = limit_move(START, (0.9, 0.2))
    assert axes.submit(times, positions, velocities).ok
    axes.run(until=lambda: axes.follower.state == 'idle', limit=5.0)
    assert_within_limits(axes.commands, what='start')
    assert min(peak_use(axes.commands)) > 0.99  # the limits were actually reached
    assert axes.commands[-1].position == pytest.approx((0.9, 0.2), abs=1e-9)


def test_limits_on_stop_at_full_speed():
    # Stopped at 0.5 m/s: along the path, at up to the full deceleration.
    axes = Axes(make())
    times, positions, velocities, _ = limit_move(START, (1.1, 0.6))
    assert axes.submit(times, positions, velocities).ok
    axes.run(until=lambda: abs(axes.commands[-1].velocity[0]) >= 0.999 * 0.5, limit=3.0)
    assert axes.follower.stop(axes.now).ok
    assert axes.follower.state == 'stopping'
    stopped_at = len(axes.commands)
    axes.run(until=lambda: axes.follower.state == 'holding', limit=2.0)
    assert_within_limits(axes.commands, what='stop')
    # Braking from 0.5 m/s at 2 m/s^2 takes at least 0.25 s, and the brake
    # used the full deceleration.
    assert (len(axes.commands) - stopped_at) * PERIOD >= 0.25
    assert peak_use(axes.commands[stopped_at - 3:])[1] > 0.99
    held = axes.commands[-1].position
    assert held[0] < 1.1 - 0.05  # stopped on the way, not at the path's end
    axes.run(0.2)
    assert axes.commands[-1].position == held and axes.commands[-1].velocity == (0.0, 0.0)


def test_stop_where_the_path_leaves_no_budget_brakes_in_joint_space():
    # A circle at the velocity limit uses rho2's acceleration fully: slowing
    # the scale along it has no budget (floored), so ~/stop falls back to the
    # jerk-limited joint-space brake, says so, and stops within the limits.
    axes = Axes(make())
    assert axes.submit(*circle(3.0, 1.0, 0.1, 0.01)).ok
    axes.run(1.0)
    verdict = axes.follower.stop(axes.now)
    assert verdict.ok and 'joint-space brake' in verdict.reason
    assert axes.follower.state == 'stopping'
    stopped_at = len(axes.commands)
    axes.run(until=lambda: axes.follower.state == 'holding', limit=2.0)
    assert (len(axes.commands) - stopped_at) * PERIOD < 0.5
    assert_within_limits(axes.commands, what='joint-space stop')
    assert 'joint-space brake' in axes.follower.status(axes.now).message
    assert axes.follower.reset(axes.now).ok
    assert 'joint-space brake' not in axes.follower.status(axes.now).message


def test_stop_before_a_knot_at_rest_ends_there_on_the_path_not_with_the_brake():
    # Two moves that use every limit, rest to rest, in one setpoint: stopped
    # in the first one's braking, the scale has no budget (floored), but the
    # stop along the path ends on the knot at rest between them at the
    # latest, within the brake's reach: no joint-space brake (which chose the
    # brake before, looking ahead past that knot into the second move).
    middle, end = (0.9, 0.2), (0.3, 0.6)
    first, second = limit_move(START, middle), limit_move(middle, end)
    times = np.concatenate([first[0], first[0][-1] + second[0][1:]])
    knots = [np.concatenate([a, b[1:]]) for a, b in zip(first[1:], second[1:])]
    floored = JointLimits(*(tuple(x * (1.0 + SCALE_BUDGET_FLOOR) for x in bound) for bound in
                            (LIMITS.max_velocity, LIMITS.max_acceleration, LIMITS.max_jerk)))
    for stop_at in (first[0][-1] - 0.55, first[0][-1] - 0.1):
        axes = Axes(make())
        assert axes.follower.submit(axes.now, NAMES, times, *knots[:2],
                                    accelerations=knots[2]).ok
        axes.run(stop_at)
        verdict = axes.follower.stop(axes.now)
        assert verdict.ok and 'joint-space brake' not in verdict.reason, verdict.reason
        axes.run(until=lambda: axes.follower.state == 'holding', limit=2.0)
        assert axes.commands[-1].position == pytest.approx(middle, abs=1e-9)
        # Slowing where the move uses the jerk fully passes it by at most the
        # budget floor (README, feed hold on the path).
        assert_within_limits(axes.commands, floored, what='stop onto the knot at rest')


def test_submit_takes_accelerations():
    # The quintic setpoint (knot accelerations) through submit, as
    # trajectory_node passes JointTrajectoryPoint.accelerations.
    axes = Axes(make())
    times, positions, velocities, accelerations = limit_move(START, (0.9, 0.2))
    follower = axes.follower
    assert follower.submit(axes.now, NAMES, times, positions, velocities,
                           accelerations=accelerations).ok
    axes.run(until=lambda: follower.state == 'idle', limit=5.0)
    assert_within_limits(axes.commands, what='quintic submit')
    assert axes.commands[-1].position == pytest.approx((0.9, 0.2), abs=1e-9)
    jumpy = np.array(accelerations, dtype=float)
    jumpy[len(jumpy) // 2, 0] += 50.0  # a knot acceleration far beyond the limit
    verdict = follower.submit(axes.now, NAMES, times, positions, velocities,
                              accelerations=jumpy)
    assert verdict.code == 'BEYOND_LIMITS'
    assert follower.last_refusal.startswith('BEYOND_LIMITS')


def test_limits_on_replacement_in_the_opposite_direction():
    axes = Axes(make())
    assert axes.submit(*limit_move(START, (1.1, 0.1))[:3]).ok
    axes.run(0.5)
    moving = axes.commands[-1]
    assert moving.velocity[0] > 0.4
    # The new trajectory starts from rest at a point 5 cm away from the
    # command (a sender that planned from a stale state) and goes back.
    assert axes.submit(*limit_move((0.7, 0.5), (0.3, 0.7))[:3]).ok
    axes.run(until=lambda: axes.follower.state == 'idle', limit=5.0)
    assert_within_limits(axes.commands, what='replacement')
    assert axes.commands[-1].position == pytest.approx((0.3, 0.7), abs=1e-9)


def test_limits_on_a_feedback_fault_at_full_speed():
    axes = Axes(make(feedback_timeout=0.05))
    assert axes.submit(*limit_move(START, (1.1, 0.6))[:3]).ok
    axes.run(until=lambda: abs(axes.commands[-1].velocity[0]) >= 0.999 * 0.5, limit=3.0)
    axes.feedback = None  # the axes fall silent
    silent_from = axes.now
    axes.run(until=lambda: axes.follower.state == 'fault', limit=1.0)
    assert axes.follower.fault_code == 'FEEDBACK_TIMEOUT'
    assert 0.05 < axes.now - silent_from <= 0.05 + 2 * PERIOD
    axes.run(until=lambda: axes.follower.at_rest(), limit=2.0)
    assert_within_limits(axes.commands, what='feedback fault')


def test_limits_with_an_irregular_caller():
    # Late and skipped ticks (a loaded executor): the missed cycles are
    # computed, every sample keeps its own time, and the limits hold.
    rng = np.random.default_rng(7)
    axes = Axes(make())
    assert axes.submit(*wave(4.0, 0.8, 0.01)).ok
    now = axes.now
    while axes.follower.state == 'moving':
        now += PERIOD + float(rng.choice([0.0, 0.0, 0.0, 0.3, 1.0, 2.6]) * PERIOD)
        axes.step(now)
    times = np.array([c.time for c in axes.commands])
    cycles = np.array([c.cycle for c in axes.commands])
    assert np.allclose(times, axes.follower.origin + cycles * PERIOD, rtol=0, atol=1e-12)
    assert axes.follower.catch_up_cycles > 100
    assert_within_limits(axes.commands, what='irregular caller')


# ------------------------------------------------------------------ streaming
def nearest_setpoint_times(setpoint, times, positions, window=0.2, dense=0.0002):
    """For each command (time, position), the nearest setpoint time within +-window.

    Brute force over a dense grid: independent of the follower's own matcher;
    the window keeps a wave's earlier passes out.
    """
    grid = np.arange(0.0, setpoint.duration + dense, dense)
    reference = np.array([setpoint.sample(float(t))[0] for t in grid])
    found = []
    for t, position in zip(times, positions):
        near = (grid >= t - window) & (grid <= t + window)
        distances = np.linalg.norm(reference[near] - position, axis=1)
        found.append(grid[near][np.argmin(distances)])
    return np.array(found)


def circle(duration, fraction, radius, step, centre=START):
    """A circle in joint space at up to ``fraction`` of rho2's velocity limit.

    Rest to rest (quintic angle profile), sampled every ``step`` s.  It never
    retraces itself within 0.2 s, so the nearest point is unambiguous.
    """
    peak_rate = fraction * LIMITS.max_velocity[1] / radius   # rad/s
    sweep = peak_rate * duration / 1.875                      # smoothstep peak = 1.875 / T
    times = np.arange(0.0, duration + 1e-12, step)
    times[-1] = duration
    s = times / duration
    angle = sweep * s ** 3 * (10 - 15 * s + 6 * s * s)
    rate = sweep * 30 * s * s * (1 - s) ** 2 / duration
    positions = np.stack([centre[0] + radius * (np.cos(angle) - 1.0),
                          centre[1] + radius * np.sin(angle)], axis=1)
    velocities = np.stack([-radius * np.sin(angle) * rate, radius * np.cos(angle) * rate], axis=1)
    return times, positions, velocities


@pytest.mark.parametrize('fraction, radius', [(0.5, 0.15), (0.9, 0.1)])
@pytest.mark.parametrize('step', [0.001, 0.01, 0.05])
def test_streaming_without_stops_and_with_bounded_lag(step, fraction, radius):
    # (0.9, 0.1 m): 0.36 m/s and a centripetal 1.3 m/s^2, 87 % of rho2's
    # acceleration limit: a dense, demanding but feasible setpoint.
    axes = Axes(make())
    times, positions, velocities = circle(4.0, fraction, radius, step)
    assert axes.submit(times, positions, velocities).ok
    start = axes.now
    setpoint = SetpointTrajectory(times, positions, velocities)
    axes.run(until=lambda: axes.follower.state == 'idle', limit=6.0)
    commands = axes.commands[1:]
    assert_within_limits(commands, what='streaming')
    t = np.array([c.time for c in commands]) - start
    q = np.array([c.position for c in commands])
    v = np.array([c.velocity for c in commands])
    ref_q = np.array([setpoint.sample(float(x))[0] for x in t])
    ref_v = np.array([setpoint.sample(float(x))[1] for x in t])
    moving = np.linalg.norm(ref_v, axis=1) > 0.02  # m/s
    # No stop between samples: wherever the setpoint moves, the command moves
    # at nearly its speed (a stop-and-go follower would dip to 0 at every knot).
    speed_ratio = np.linalg.norm(v[moving], axis=1) / np.linalg.norm(ref_v[moving], axis=1)
    assert 0.9 < speed_ratio.min() and speed_ratio.max() < 1.1
    # Lag, measured independently of the follower: the command's time minus
    # the setpoint time of the nearest setpoint position.
    lag = t[moving] - nearest_setpoint_times(setpoint, t[moving], q[moving])
    # Bounds: Ruckig reaches each target exactly on time, but its plan between
    # now and then is not the setpoint's cubic, so the command is off by up
    # to ~0.1 mm (lookahead 0.05 s); at 2 cm/s that reads as ~4 ms.
    assert np.abs(lag).max() <= 0.005, np.abs(lag).max()  # s
    fast = np.linalg.norm(ref_v[moving], axis=1) > 0.1    # m/s
    assert np.abs(lag[fast]).max() <= 0.002, np.abs(lag[fast]).max()  # s
    assert np.abs(q - ref_q).max() < 2e-4  # m, position error at equal time
    # The follower's own measures agree with the independent one (its lag
    # also counts the slow ends, where a 0.1 um offset is a long time).
    assert axes.follower.tracking_lag_max <= 0.05
    assert axes.follower.tracking_deviation_max < 2e-3  # m, Cartesian
    assert axes.follower.progress == 1.0


def test_an_infeasible_setpoint_is_refused_and_nothing_moves():
    # Twice the velocity limit of rho1 on a 0.6 m straight line (1 m/s for
    # 0.6 s): chased, it would lag by up to 0.39 s; it is refused on
    # receipt, naming the joint, the quantity and the limit, and the command
    # stays where it is.
    axes = Axes(make(), start=(0.2, 0.6))
    times, positions, velocities = line((0.2, 0.6), (0.8, 0.6), 0.6, samples=61)
    verdict = axes.submit(times, positions, velocities)
    assert verdict.code == 'BEYOND_LIMITS'
    for word in ('rho1 velocity', 'max_joint_velocity 0.5', 'points['):
        assert word in verdict.reason
    axes.run(1.0)
    assert axes.follower.state == 'idle' and axes.follower.setpoint is None
    assert all(c.position == (0.2, 0.6) and c.velocity == (0.0, 0.0) for c in axes.commands)
    values = dict(axes.follower.status(axes.now).values)
    assert values['setpoints_refused'] == '1' and values['setpoints_accepted'] == '0'
    assert values['last_refusal'].startswith('BEYOND_LIMITS: rho1 velocity')
    assert axes.follower.tracking_lag_max == 0.0


# ------------------------------------------------------------------ watchdog
def test_watchdog_fault_reset_and_resume():
    axes = Axes(make(feedback_timeout=0.1))
    assert axes.submit(*smooth_move(START, (0.9, 0.9), 2.0)).ok
    axes.run(0.5)
    axes.feedback = None
    silent_from = axes.now
    axes.run(until=lambda: axes.follower.state == 'fault', limit=1.0)
    assert 0.1 < axes.now - silent_from <= 0.1 + 2 * PERIOD
    assert axes.follower.last_fault.startswith('FEEDBACK_TIMEOUT: no fresh joint_states')
    axes.run(until=axes.follower.at_rest, limit=2.0)
    # Nothing moves again until reset: the command holds, setpoints refused.
    verdict = axes.submit(*smooth_move(axes.commands[-1].position, (0.9, 0.9), 2.0))
    assert verdict.code == 'FAULT'
    verdict = axes.follower.reset(axes.now)
    assert verdict.code == 'FEEDBACK_TIMEOUT'
    held = axes.commands[-1].position
    axes.run(0.3)
    assert axes.commands[-1].position == held
    # Feedback back: reset succeeds, and a new trajectory completes.
    axes.feedback = Axes.echo
    axes.run(2 * PERIOD)
    assert axes.follower.reset(axes.now).ok
    assert axes.follower.state == 'idle'
    assert axes.submit(*smooth_move(held, (0.9, 0.9), 2.0)).ok
    axes.run(until=lambda: axes.follower.state == 'idle', limit=3.0)
    assert axes.commands[-1].position == pytest.approx((0.9, 0.9), abs=1e-9)
    assert_within_limits(axes.commands, what='watchdog')


def test_following_error_compares_at_the_measurement_stamp_between_cycles():
    # The axes sample on their own clock, between control cycles.  Axes that
    # follow the command exactly (here: the command interpolated to their
    # sample time) have no following error, wherever their stamps fall.
    axes = Axes(make())
    errors, speeds = [], []

    def between_cycles(follower, now, command):
        if len(axes.commands) < 2:
            return Axes.echo(follower, now, command)
        before = axes.commands[-2]
        t = before.time + 0.3 * (command.time - before.time)
        position = [b + 0.3 * (c - b) for b, c in zip(before.position, command.position)]
        follower.feedback(now, NAMES, position, command.velocity, stamp=t)
        errors.append(follower.following_error)
        speeds.append(max(abs(v) for v in command.velocity))

    def after_the_newest(follower, now, command):
        # Sampled after the newest command, which the drives move on at its
        # velocity.
        t = command.time + 0.4 * PERIOD
        position = [p + v * 0.4 * PERIOD for p, v in zip(command.position, command.velocity)]
        follower.feedback(now, NAMES, position, command.velocity, stamp=t)
        errors.append(follower.following_error)
        speeds.append(max(abs(v) for v in command.velocity))

    for feedback, target in ((between_cycles, (0.9, 0.9)), (after_the_newest, START)):
        errors.clear()
        speeds.clear()
        axes.feedback = feedback
        assert axes.submit(*smooth_move(axes.commands[-1].position, target, 2.0)).ok
        axes.run(until=lambda: axes.follower.state == 'idle', limit=3.0)
        assert max(speeds) * PERIOD * 0.3 > 1e-4  # the nearest cycle would be this far off
        # Linear interpolation of a smooth command over < 1 ms: curvature error only.
        assert max(errors) < 1e-6, feedback.__name__


def test_frozen_stamps_count_as_no_feedback():
    axes = Axes(make(feedback_timeout=0.08))
    frozen = axes.commands[-1].time

    def same_stamp(follower, now, command):
        follower.feedback(now, NAMES, command.position, command.velocity, stamp=frozen)

    axes.feedback = same_stamp
    start = axes.now
    axes.run(until=lambda: axes.follower.state == 'fault', limit=1.0)
    assert axes.follower.fault_code == 'FEEDBACK_TIMEOUT'
    assert 0.08 < axes.now - start <= 0.08 + 2 * PERIOD


def test_our_own_stall_is_not_a_feedback_loss():
    axes = Axes(make(feedback_timeout=0.05))
    axes.run(0.1)
    # The caller stalls 1 s (feedback sat unread in its queue): the first
    # tick after the stall must not fault; the queued sample arrives next.
    axes.feedback = None
    axes.step(axes.now + 1.0)
    assert axes.follower.state == 'idle'
    # The axes' process stalled too (the whole machine did): their sample
    # comes a few ticks later.
    for _ in range(5):
        axes.step()
    assert axes.follower.state == 'idle'
    last = axes.commands[-1]
    axes.follower.feedback(axes.now, NAMES, last.position, last.velocity, stamp=last.time)
    axes.feedback = Axes.echo
    axes.run(0.2)
    assert axes.follower.state == 'idle'
    # 0.5 s caught up (MAX_CATCH_UP_TIME), the rest skipped.
    assert axes.follower.skipped_time == pytest.approx(0.5, abs=PERIOD)


def test_feedback_lost_under_late_ticks_still_faults():
    # Every tick 30 ms late: each adds at most WATCHDOG_MAX_GAP (20 ms) to the
    # watchdog, so silence is still caught, within a bounded number of ticks.
    axes = Axes(make(feedback_timeout=0.05))
    axes.run(0.1)
    axes.feedback = None
    silent_from = axes.now
    for _ in range(10):
        axes.step(axes.now + 0.03)
        if axes.follower.state == 'fault':
            break
    assert axes.follower.fault_code == 'FEEDBACK_TIMEOUT'
    assert axes.now - silent_from <= 3 * 0.03 + 1e-9


def test_a_stall_in_motion_is_caught_up_true_to_the_stamps():
    # 0.2 s without a tick while moving: the missed cycles are computed, the
    # next sample is 0.2 s of motion later and says so in its time; the
    # stream stays within the limits and the motion ends on time.
    axes = Axes(make(feedback_timeout=0.5))
    times, positions, velocities = smooth_move(START, (0.9, 0.9), 2.0)
    assert axes.submit(times, positions, velocities).ok
    start = axes.now
    axes.run(0.6)
    before = axes.commands[-1]
    axes.step(axes.now + 0.2)
    after = axes.commands[-1]
    assert after.time - before.time == pytest.approx(0.2, abs=1e-9)
    assert after.cycle - before.cycle == 100
    axes.run(until=lambda: axes.follower.state == 'idle', limit=3.0)
    assert_within_limits(axes.commands, what='stall')
    assert axes.now - start == pytest.approx(2.0, abs=0.01)
    assert axes.follower.skipped_time == 0.0


# ------------------------------------------------------------------ following error
def test_following_error_uses_the_command_at_the_measurement_time():
    # Axes that report 5 cycles late but stamp correctly: no following error.
    axes = Axes(make())
    delayed = []

    def late(follower, now, command):
        delayed.append(command)
        if len(delayed) > 5:
            old = delayed[-6]
            follower.feedback(now, NAMES, old.position, old.velocity, stamp=old.time)

    axes.feedback = late
    assert axes.submit(*smooth_move(START, (0.9, 0.9), 1.5)).ok
    axes.run(1.0)
    assert axes.follower.state == 'moving'
    assert axes.follower.following_error_max < 1e-12
    # Compared with the newest command the error would be ~5 cycles of motion.
    assert abs(delayed[-1].position[0] - delayed[-6].position[0]) > 1e-3


def test_frozen_axes_fault_on_following_error_then_reset_resumes():
    axes = Axes(make(max_following_error=0.005))
    assert axes.submit(*smooth_move(START, (0.9, 0.9), 2.0)).ok
    axes.run(0.8)
    stuck = axes.commands[-1].position

    def frozen(follower, now, command):
        follower.feedback(now, NAMES, stuck, (0.0, 0.0), stamp=command.time)

    axes.feedback = frozen
    axes.run(until=lambda: axes.follower.state == 'fault', limit=1.0)
    assert axes.follower.fault_code == 'FOLLOWING_ERROR'
    assert 0.005 < axes.follower.following_error < 0.005 + 0.5 * PERIOD * 1.01
    assert 'max_following_error 0.005 m' in axes.follower.last_fault
    axes.run(until=axes.follower.at_rest, limit=2.0)
    assert_within_limits(axes.commands, what='following-error fault')
    assert axes.follower.state == 'fault'
    # Reset: the command starts again from where the axes are.
    assert axes.follower.reset(axes.now).ok
    axes.feedback = Axes.echo
    axes.step()
    assert axes.commands[-1].position == pytest.approx(stuck, abs=1e-15)
    assert axes.submit(*smooth_move(stuck, (0.9, 0.9), 2.0)).ok
    axes.run(until=lambda: axes.follower.state == 'idle', limit=3.0)
    assert axes.commands[-1].position == pytest.approx((0.9, 0.9), abs=1e-9)


# ------------------------------------------------------------------ stop, range, errors
def test_stop_holds_and_refuses_until_reset():
    axes = Axes(make())
    assert axes.follower.stop(axes.now).ok
    assert axes.follower.state == 'holding'
    assert axes.submit(*smooth_move(START, (0.9, 0.9), 2.0)).code == 'STOPPED'
    assert axes.follower.reset(axes.now).ok and axes.follower.state == 'idle'
    assert axes.submit(*smooth_move(START, (0.9, 0.9), 2.0)).ok
    axes.run(0.3)
    assert axes.follower.reset(axes.now).reason.startswith('nothing to reset')
    assert axes.follower.stop(axes.now).reason == 'stopping along the path'
    assert axes.follower.reset(axes.now).code == 'STILL_STOPPING'


def test_no_command_and_no_setpoint_before_feedback():
    follower = make()
    assert follower.tick(0.0) is None
    verdict = follower.submit(0.0, NAMES, *smooth_move(START, (0.9, 0.9), 2.0))
    assert verdict.code == 'NO_FEEDBACK'


def test_feedback_outside_the_range_is_a_fault():
    follower = make()
    follower.feedback(0.0, NAMES, (DRHO + 0.01, 0.5), (0.0, 0.0))
    assert follower.fault_code == 'FEEDBACK_OUT_OF_RANGE'
    assert follower.reset(0.001).code == 'OUTSIDE_JOINT_RANGE'


def test_axes_that_cannot_stop_inside_the_range_are_a_fault_and_braked():
    # First seen 2 cm from the end at 0.4 m/s outwards: stopping takes
    # 0.4^2 / (2 * 2) + ... > 4 cm, so the range will be left.
    follower = make()
    follower.feedback(0.0, NAMES, (DRHO - 0.02, 0.5), (0.4, 0.0))
    assert follower.fault_code == 'JOINT_RANGE'
    assert 'rho1 could not stop inside the joint range' in follower.last_fault
    axes = Axes.__new__(Axes)
    axes.follower, axes.now, axes.period, axes.commands = follower, 0.0, PERIOD, []
    axes.feedback = Axes.echo
    axes.run(until=follower.at_rest, limit=1.0)
    final = axes.commands[-1].position[0]
    assert DRHO < final < DRHO + 0.05


def _overshooting_setpoint(tolerance):
    """A setpoint past the range end, handed over without validation.

    validate_setpoint refuses such a setpoint (OUTSIDE_JOINT_RANGE), so no
    message reaches this: it stands for a caller of the public
    ``set_trajectory`` (or a planning error) whose command would leave the
    range.  rho1 goes from rest at 0.9 m at the limits (cruise 0.45 m/s) to
    rest 5 cm past Drho.  Braking from 0.45 m/s needs 0.073 m, so the
    per-cycle brake check must act before rho1 passes Drho - 0.073 m.
    """
    cruise = JointLimits((0.45, 0.4), LIMITS.max_acceleration, LIMITS.max_jerk)
    setpoint = SetpointTrajectory(*limit_move((0.9, 0.6), (DRHO + 0.05, 0.6), cruise)[:3])
    axes = Axes(make(joint_range_tolerance=tolerance), start=(0.9, 0.6))
    assert axes.follower.set_trajectory(setpoint, axes.now).ok
    axes.run(until=lambda: axes.follower.state != 'moving', limit=5.0)
    axes.run(until=axes.follower.at_rest, limit=5.0)
    assert_within_limits(axes.commands, what='range')
    return axes, max(c.position[0] for c in axes.commands)


def test_tracking_that_would_leave_the_range_is_a_fault_instead():
    # With a tolerance this large the check does not bind here: the command
    # goes past the end (the scenario is real) ...
    axes, highest = _overshooting_setpoint(tolerance=0.1)
    assert highest > DRHO + 1e-4
    assert axes.follower.state == 'idle'
    # ... and with the default tolerance the follower brakes before that and
    # faults, and no command passes the end by more than the tolerance.
    axes, highest = _overshooting_setpoint(tolerance=1e-4)
    assert axes.follower.fault_code == 'JOINT_RANGE'
    assert 'rho1 could not stop inside the joint range' in axes.follower.last_fault
    assert DRHO - 0.01 < highest <= DRHO + 1e-4  # it got close: the check bound


@pytest.mark.parametrize('speed', [0.45, 0.5])
def test_a_join_onto_a_moving_start_lands_on_it(speed):
    # A replacement that starts moving (the cruise of a move at the limits,
    # at ``speed``), joined from rest 0.18 m behind: the join lands on its
    # start state within the limits, then the setpoint plays to its end.
    cruise = JointLimits((speed, 0.4), LIMITS.max_acceleration, LIMITS.max_jerk)
    times, positions, velocities, _ = limit_move((0.6, 0.6), (1.1, 0.6), cruise)
    first = int(np.argmax(positions[:, 0] >= 0.9))
    assert velocities[first, 0] == pytest.approx(speed)
    setpoint = SetpointTrajectory(times[first:] - times[first], positions[first:],
                                  velocities[first:])
    axes = Axes(make(), start=(0.72, 0.6))
    assert axes.follower.set_trajectory(setpoint, axes.now).ok
    axes.run(until=lambda: axes.follower.state != 'moving', limit=5.0)
    assert axes.follower.state == 'idle', axes.follower.last_fault
    assert_within_limits(axes.commands, what='join onto a moving start')
    assert axes.commands[-1].position == pytest.approx((1.1, 0.6), abs=1e-9)


def _replace_ruckig_update(monkeypatch, follower, update):
    """Route the follower's Ruckig ``update`` through ``update(real, inp, out)``."""
    real = follower.stream._otg
    proxy = type('Proxy', (), {'update': staticmethod(lambda inp, out: update(real, inp, out)),
                               'calculate': staticmethod(real.calculate)})()
    monkeypatch.setattr(follower.stream, '_otg', proxy)


def _failing_ruckig(monkeypatch, follower, failures):
    """Make the follower's Ruckig update raise on its next ``failures`` calls."""
    calls = []

    def update(real, inp, out):
        calls.append(1)
        if len(calls) <= failures:
            raise RuckigError('[ruckig] simulated error in step 2')
        return real.update(inp, out)

    _replace_ruckig_update(monkeypatch, follower, update)


def test_a_ruckig_error_is_retried_without_synchronisation(monkeypatch):
    axes = Axes(make())
    assert axes.submit(*limit_move(START, (1.1, 0.3))[:3]).ok
    axes.run(0.3)
    _failing_ruckig(monkeypatch, axes.follower, failures=1)
    axes.step()
    assert axes.follower.state == 'moving'
    assert axes.follower.ruckig_recoveries == 1
    assert 'simulated error' in dict(axes.follower.status(axes.now).values)['last_ruckig_error']
    axes.run(until=lambda: axes.follower.state == 'idle', limit=3.0)
    assert_within_limits(axes.commands, what='ruckig retry')
    assert axes.commands[-1].position == pytest.approx((1.1, 0.3), abs=1e-9)


def test_a_ruckig_error_twice_is_a_fault_not_a_crash(monkeypatch):
    axes = Axes(make())
    assert axes.submit(*limit_move(START, (1.1, 0.3))[:3]).ok
    axes.run(0.3)
    _failing_ruckig(monkeypatch, axes.follower, failures=2)
    axes.step()
    assert axes.follower.fault_code == 'RUCKIG_ERROR'
    assert 'simulated error in step 2' in axes.follower.last_fault
    axes.run(until=axes.follower.at_rest, limit=2.0)
    assert_within_limits(axes.commands, what='ruckig error')
    status = axes.follower.status(axes.now)
    assert status.level == 2 and dict(status.values)['state'] == 'fault'
    assert status.message.startswith('RUCKIG_ERROR')


def test_a_non_finite_ruckig_state_is_retried_and_never_commanded(monkeypatch):
    # Ruckig 0.19.4 once returned Working with a NaN acceleration; passed on,
    # the next update failed on its own input.
    axes = Axes(make())
    assert axes.submit(*limit_move(START, (1.1, 0.3))[:3]).ok
    axes.run(0.3)
    follower = axes.follower
    real_out = follower.stream._out
    calls = []

    class PoisonedOutput:
        def __getattr__(self, name):
            value = getattr(real_out, name)
            if name == 'new_acceleration' and len(calls) == 1:
                return [math.nan, value[1]]
            return value

        def pass_to_input(self, inp):
            if len(calls) == 1:
                inp.current_acceleration = [math.nan, 0.0]
            real_out.pass_to_input(inp)

    def update(real, inp, out):
        calls.append(1)
        return real.update(inp, real_out)

    _replace_ruckig_update(monkeypatch, follower, update)
    monkeypatch.setattr(follower.stream, '_out', PoisonedOutput())
    axes.step()
    assert len(calls) == 2  # the poisoned update and its retry
    assert follower.state == 'moving' and follower.ruckig_recoveries == 1
    assert 'non-finite state' in follower.last_ruckig_error
    axes.run(until=lambda: follower.state == 'idle', limit=3.0)
    assert all(math.isfinite(x) for c in axes.commands
               for x in c.position + c.velocity + c.acceleration)
    assert_within_limits(axes.commands, what='non-finite retry')


def test_limits_change_only_at_rest():
    axes = Axes(make())
    slower = JointLimits((0.2, 0.2), (1.0, 1.0), (10.0, 10.0))
    assert axes.submit(*limit_move(START, (0.9, 0.9))[:3]).ok
    axes.run(0.2)
    assert axes.follower.set_limits(slower).code == 'MOVING'
    axes.run(until=lambda: axes.follower.state == 'idle', limit=5.0)
    assert axes.follower.set_limits(slower).ok
    first = len(axes.commands)
    # The old limits' move is refused under the new ones; one timed for them plays.
    assert axes.submit(*limit_move((0.9, 0.9), (0.5, 0.5))[:3]).code == 'BEYOND_LIMITS'
    assert axes.submit(*limit_move((0.9, 0.9), (0.5, 0.5), slower)[:3]).ok
    axes.run(until=lambda: axes.follower.state == 'idle', limit=5.0)
    assert_within_limits(axes.commands[first:], limits=slower, what='new limits')
    assert peak_use(axes.commands[first:], slower)[0] > 0.99


def test_config_bounds_are_named():
    with pytest.raises(ValueError, match='feed_override'):
        FollowerConfig(joint_range=DRHO, limits=LIMITS, control_period=0.002, feed_override=1.6)
    with pytest.raises(ValueError, match='max_jerk'):
        JointLimits((1, 1), (1, 1), (1, 0))
    assert make().set_options(max_following_error=-1.0).code == 'OUT_OF_RANGE'
    refused = make().set_options(feed_override=-0.1)
    assert refused.code == 'OUT_OF_RANGE' and 'feed_override' in refused.reason


# ------------------------------------------------------------------ helpers vs references
def test_brake_extrema_match_dense_sampling():
    otg = Ruckig(2, 0.001)
    inp = InputParameter(2)
    inp.max_velocity, inp.max_acceleration, inp.max_jerk = [0.5, 0.5], [2.0, 2.0], [20.0, 20.0]
    inp.control_interface = ControlInterface.Velocity
    inp.synchronization = Synchronization.No
    inp.target_velocity = inp.target_acceleration = [0.0, 0.0]
    trajectory = Trajectory(2)
    rng = np.random.default_rng(3)
    for _ in range(300):
        # Some states beyond the limits too (measured seeds): brake pre-phases.
        inp.current_position = list(rng.uniform(0.0, 1.0, 2))
        inp.current_velocity = list(rng.uniform(-0.6, 0.6, 2))
        inp.current_acceleration = list(rng.uniform(-2.5, 2.5, 2))
        otg.calculate(inp, trajectory)
        grid = np.linspace(0.0, trajectory.duration, 4001)
        sampled = np.array([trajectory.at_time(float(t))[0] for t in grid])
        for dof, (low, high) in enumerate(brake_extrema(trajectory)):
            # Exact extrema lie outside the sampled range by at most the
            # grid's resolution (speed * step ~ 1e-4 * 0.5 and a parabola tip).
            assert low <= sampled[:, dof].min() + 1e-12
            assert high >= sampled[:, dof].max() - 1e-12
            assert sampled[:, dof].min() - low < 1e-6
            assert high - sampled[:, dof].max() < 1e-6


def test_brake_distance_bound_covers_the_exact_brake():
    otg = Ruckig(1, 0.001)
    inp = InputParameter(1)
    inp.max_velocity, inp.max_acceleration, inp.max_jerk = [0.5], [2.0], [20.0]
    inp.control_interface = ControlInterface.Velocity
    inp.target_velocity = inp.target_acceleration = [0.0]
    trajectory = Trajectory(1)
    rng = np.random.default_rng(13)
    tightest = math.inf
    for _ in range(2000):
        v, a = float(rng.uniform(-0.5, 0.5)), float(rng.uniform(-2.0, 2.0))
        inp.current_position, inp.current_velocity, inp.current_acceleration = [0.0], [v], [a]
        otg.calculate(inp, trajectory)
        (low, high), = brake_extrema(trajectory)
        bound = brake_distance_bound(v, a, 2.0, 20.0)
        assert max(-low, high) <= bound + 1e-12, (v, a)
        if max(-low, high) > 1e-3:
            tightest = min(tightest, bound / max(-low, high))
    assert tightest < 3.0  # a bound, but not a useless one


def test_tool_point_matches_direct_kinematics():
    rng = np.random.default_rng(5)
    joints = rng.uniform(0.0, DRHO, (50, 2))
    expected, _ = direct_kinematics(GEOMETRY, joints)
    for rho, point in zip(joints, expected):
        assert direct_kinematics_point(GEOMETRY, *rho) == pytest.approx(point, abs=1e-9)


def test_trimmed_targets_are_accepted_by_ruckig():
    otg = Ruckig(1, 0.002)
    inp = InputParameter(1)
    inp.max_velocity, inp.max_acceleration, inp.max_jerk = [0.5], [2.0], [20.0]
    rng = np.random.default_rng(11)
    for _ in range(500):
        v, a = rng.uniform(-0.8, 0.8), rng.uniform(-4.0, 4.0)
        tv, ta = reachable_target(v, a, 0.5, 2.0, 20.0)
        inp.current_position, inp.target_position = [0.0], [float(rng.uniform(-1, 1))]
        inp.target_velocity, inp.target_acceleration = [tv], [ta]
        otg.calculate(inp, Trajectory(1))  # raises RuckigError if not reachable
        if abs(v) < 0.4 and abs(a) < 0.5:
            assert (tv, ta) == (v, a)


# ------------------------------------------------------------------ exact playback, feed
def finite_difference_audit(commands, limits=LIMITS, allowance=0.01):
    """Velocity, acceleration and jerk by finite differences within the limits (+1 %)."""
    times, positions, _ = stream(commands)
    v, a, j = divided_derivatives(times, positions)
    for name, values, bound in (('velocity', v, limits.max_velocity),
                                ('acceleration', a, limits.max_acceleration),
                                ('jerk', j, limits.max_jerk)):
        worst = np.abs(values).max(axis=0)
        for joint in range(2):
            assert worst[joint] <= bound[joint] * (1.0 + allowance), (name, joint, worst)


def test_playback_is_the_setpoint_sampled_at_each_cycle():
    axes = Axes(make())
    times, positions, velocities = circle(3.0, 0.9, 0.1, 0.01)
    assert axes.submit(times, positions, velocities).ok
    start = axes.follower.setpoint.start_time
    reference = SetpointTrajectory(times, positions, velocities)  # independent copy
    first = len(axes.commands)
    axes.run(until=lambda: axes.follower.state == 'idle', limit=5.0)
    commands = axes.commands[first:]
    finite_difference_audit(commands)
    worst = max(max(abs(c.position[j] - reference.sample(c.time - start)[0][j])
                    for j in range(2)) for c in commands)
    assert worst <= 1e-9, worst
    assert axes.follower.tracking.contour_error_max <= 1e-9
    assert axes.commands[-1].position == pytest.approx(tuple(positions[-1]), abs=1e-12)


def test_hold_resume_and_override_stay_on_the_path():
    axes = Axes(make())
    times, positions, velocities = circle(3.0, 0.9, 0.1, 0.01)
    assert axes.submit(times, positions, velocities).ok
    follower = axes.follower
    reference = SetpointTrajectory(times, positions, velocities)
    first = len(axes.commands)
    taus = []

    def run(duration=None, until=None):
        end = axes.now + (duration if duration is not None else 20.0)
        while axes.now < end - 1e-12:
            axes.step()
            if follower.setpoint is not None and follower.feed_scale >= 0.0:
                taus.append(follower.feed.tau)
            if until is not None and until():
                return
        assert until is None

    run(0.9)
    assert follower.hold(axes.now).ok
    run(until=lambda: follower.state == 'paused')
    paused = axes.commands[-1].position
    run(0.2)
    assert axes.commands[-1].position == paused and follower.feed_scale == 0.0
    assert follower.resume(axes.now).ok and follower.state == 'moving'
    for override in (0.5, 1.5, 1.0):
        run(0.4)
        assert follower.set_options(feed_override=override).ok
    run(until=lambda: follower.state == 'idle')
    commands = axes.commands[first:]
    finite_difference_audit(commands)
    assert (np.diff(taus) >= -1e-12).all()  # tau never goes back
    # Every command is the setpoint at some tau (found independently on a grid).
    grid = np.linspace(0.0, reference.duration, 30001)
    path = np.array([reference.sample(float(t))[0] for t in grid])
    off = max(np.linalg.norm(path - np.array(c.position), axis=1).min() for c in commands)
    resolution = 0.5 * np.abs(velocities).max() * np.sqrt(2) * (grid[1] - grid[0])
    assert off <= resolution + 1e-9, (off, resolution)  # the grid's resolution
    assert axes.commands[-1].position == pytest.approx(tuple(positions[-1]), abs=1e-12)


def test_a_setpoint_beyond_the_limits_is_refused_with_the_numbers():
    axes = Axes(make())
    verdict = axes.submit(*smooth_move(START, (1.0, 0.6), 1.0))  # rho1 at 0.94 m/s
    assert verdict.code == 'BEYOND_LIMITS'
    for word in ('rho1', 'velocity', 'max_joint_velocity', '0.5'):
        assert word in verdict.reason
    assert axes.follower.state == 'idle'


def test_a_replacement_while_moving_is_joined_within_the_limits():
    axes = Axes(make())
    assert axes.submit(*smooth_move(START, (0.9, 0.9), 2.0)).ok
    axes.run(0.8)
    assert axes.commands[-1].velocity[0] > 0.1
    assert axes.submit(*smooth_move((0.7, 0.7), (0.4, 0.8), 2.0)).ok
    axes.run(until=lambda: axes.follower.state == 'idle', limit=6.0)
    finite_difference_audit(axes.commands)
    assert axes.commands[-1].position == pytest.approx((0.4, 0.8), abs=1e-12)


def test_stop_goes_along_the_path_then_holds():
    axes = Axes(make())
    times, positions, velocities = circle(3.0, 0.9, 0.1, 0.01)
    assert axes.submit(times, positions, velocities).ok
    reference = SetpointTrajectory(times, positions, velocities)
    first = len(axes.commands)
    axes.run(1.0)
    assert axes.follower.stop(axes.now).ok and axes.follower.state == 'stopping'
    axes.run(until=lambda: axes.follower.state == 'holding', limit=5.0)
    commands = axes.commands[first:]
    finite_difference_audit(commands)
    grid = np.linspace(0.0, reference.duration, 30001)
    path = np.array([reference.sample(float(t))[0] for t in grid])
    off = max(np.linalg.norm(path - np.array(c.position), axis=1).min() for c in commands)
    resolution = 0.5 * np.abs(velocities).max() * np.sqrt(2) * (grid[1] - grid[0])
    assert off <= resolution + 1e-9, (off, resolution)  # the grid's resolution
    assert axes.submit(*smooth_move(axes.commands[-1].position, START, 2.0)).code == 'STOPPED'


# ------------------------------------------------------------------ windows
def wavy_move(duration, step=0.02, start=START, delta=(0.2, 0.0), wobble=0.08, turns=1):
    """A rest-to-rest quintic setpoint (knots p, v, a) moving at every interior knot.

    rho1 = start + delta S(x), rho2 = start + wobble sin(2 pi turns S(x)), x = t / T, S the
    smoothstep: every knot but the two ends moves, so any interior knot is a window boundary.
    """
    t = np.arange(0.0, duration + 1e-12, step)
    t[-1] = duration
    x = t / duration
    phase = x ** 3 * (10 - 15 * x + 6 * x * x)
    rate = 30 * x * x * (1 - x) ** 2 / duration
    curve = 60 * x * (1 - x) * (1 - 2 * x) / duration ** 2
    k = 2 * math.pi * turns
    p = np.stack([start[0] + delta[0] * phase, start[1] + wobble * np.sin(k * phase)], axis=1)
    v = np.stack([delta[0] * rate, wobble * k * np.cos(k * phase) * rate], axis=1)
    a = np.stack([delta[0] * curve, wobble * (-k * k * np.sin(k * phase) * rate ** 2
                                              + k * np.cos(k * phase) * curve)], axis=1)
    return t, p, v, a


def split(move, first, knots):
    """Windows of ``move`` (times, p, v, a): the first ``first`` knots, then ``knots`` more each.

    Consecutive windows share their boundary knot, as the protocol asks.
    """
    n = len(move[0])
    bounds = [0] + list(range(first - 1, n - 1, knots)) + [n - 1]
    bounds = sorted(set(bounds))
    return [tuple(np.asarray(x)[i:j + 1] for x in move) for i, j in zip(bounds, bounds[1:])]


def status_values(follower, now):
    return dict(follower.status(now).values)


class Feeder:
    """Submits the next window when path_time_end - path_time < ``lead`` (ik_node's pacing)."""

    def __init__(self, axes, windows, lead):
        self.axes, self.windows, self.lead = axes, list(windows), lead
        self.sent = 0
        self.paused = True   # the test holds the windows back while True
        self.buffered = []   # knots the follower holds, after each cycle
        self.late = 0        # cycles with pause_code WINDOW_LATE

    def send(self):
        times, p, v, a = self.windows[self.sent]
        verdict = self.axes.follower.submit(self.axes.now, NAMES, times, p, v, accelerations=a)
        assert verdict.ok, verdict
        self.sent += 1

    def step(self):
        self.axes.step()
        follower = self.axes.follower
        if follower.setpoint is not None:
            self.buffered.append(len(follower.setpoint.times))
        if self.paused or self.sent >= len(self.windows) or \
                follower.state not in ('moving', 'paused'):
            return
        values = status_values(follower, self.axes.now)
        self.late += values['pause_code'] == 'WINDOW_LATE'
        if values['path_time_end'] and (float(values['path_time_end'])
                                        - float(values['path_time']) < self.lead
                                        or values['pause_code'] == 'WINDOW_LATE'):
            self.send()

    def run(self, until, limit=60.0):
        end = self.axes.now + limit
        while self.axes.now < end:
            self.step()
            if until():
                return
        raise AssertionError(f'condition not met within {limit} s')


def play_whole(move):
    axes = Axes(make())
    times, p, v, a = move
    assert axes.follower.submit(axes.now, NAMES, times, p, v, accelerations=a).ok
    first = len(axes.commands)
    axes.run(until=lambda: axes.follower.state == 'idle', limit=30.0)
    return axes.commands[first:]


def on_the_path(reference, commands, tolerance=1e-9):
    """Worst distance (m) of each command from the setpoint at the tau found for it.

    tau found by the test: Gauss-Newton from the previous command's tau (commands
    go forward along the path), on an independent SetpointTrajectory of the knots.
    """
    tau, worst = None, 0.0
    for c in commands:
        # A command moves at most 1.5 periods of path time on: the nearest of a fine grid
        # just ahead (all of the path for the first), then Newton steps of at most 1e-4 s.
        grid = (np.linspace(0.0, reference.duration, 20001) if tau is None
                else tau + np.linspace(0.0, 0.004, 41))
        tau = float(min(grid, key=lambda g: math.dist(reference.sample(g)[0], c.position)))
        for _ in range(30):
            p, v, _ = reference.sample(tau)
            speed = v[0] * v[0] + v[1] * v[1]
            if speed < 1e-24:
                break
            step = ((c.position[0] - p[0]) * v[0] + (c.position[1] - p[1]) * v[1]) / speed
            step = min(max(step, -1e-4), 1e-4)
            tau = min(max(tau + step, 0.0), reference.duration)
            if abs(step) < 1e-13:
                break
        p = reference.sample(tau)[0]
        worst = max(worst, abs(c.position[0] - p[0]), abs(c.position[1] - p[1]))
    return worst


def test_windows_play_command_for_command_as_the_whole_setpoint():
    move = wavy_move(4.0)
    whole = play_whole(move)
    axes = Axes(make())
    feeder = Feeder(axes, split(move, 30, 20), lead=0.5)
    feeder.send()
    feeder.paused = False
    first = len(axes.commands)
    feeder.run(until=lambda: axes.follower.state == 'idle')
    windowed = axes.commands[first:]
    assert feeder.sent == len(feeder.windows) > 5 and feeder.late == 0
    assert len(windowed) == len(whole)
    for a, b in zip(windowed, whole):
        assert a.time - windowed[0].time == pytest.approx(b.time - whole[0].time, abs=1e-12)
        for x, y in zip(a.position + a.velocity + a.acceleration,
                        b.position + b.velocity + b.acceleration):
            assert abs(x - y) <= 1e-12
    assert windowed[-1].position == pytest.approx(tuple(move[1][-1]), abs=1e-12)


def test_a_continuation_that_does_not_match_is_refused_and_the_motion_goes_on():
    move = wavy_move(4.0)
    windows = split(move, 60, 60)
    axes = Axes(make())
    follower = axes.follower
    times, p, v, a = windows[1]
    assert follower.submit(axes.now, NAMES, times, p, v, accelerations=a).code == 'NOT_PLAYING'
    feeder = Feeder(axes, windows, lead=0.5)
    feeder.send()
    axes.run(0.3)
    shifted = p.copy()
    shifted[:, 1] += 2e-9  # the whole window moved by 2 nm: not where the motion ends
    for bad, words in (((times + 1e-8, p, v, a), ['path time']),
                       ((times, shifted, v, a), ['positions', 'rho2']),
                       ((times, p, v * (1 + 1e-6), a), ['velocities']),
                       ((times, p, v, a + 1e-8), ['accelerations'])):
        received = follower.setpoints_received
        ends = follower.setpoint.duration
        verdict = follower.submit(axes.now, NAMES, *bad[:3], accelerations=bad[3])
        assert verdict.code == 'CONTINUATION_MISMATCH', verdict
        for word in words:
            assert word in verdict.reason, (word, verdict.reason)
        assert follower.setpoint.duration == ends and follower.state == 'moving'
        assert follower.setpoints_received == received + 1
    # Without accelerations it may not end moving at all.
    verdict = follower.submit(axes.now, NAMES, times, p, v)
    assert verdict.code == 'NOT_AT_REST_AT_END' and follower.state == 'moving'
    feeder.paused = False
    first = len(axes.commands)
    feeder.run(until=lambda: follower.state == 'idle')
    assert axes.commands[-1].position == pytest.approx(tuple(move[1][-1]), abs=1e-12)
    assert follower.status(axes.now).values[-1] != ('pause_code', 'WINDOW_LATE')
    assert on_the_path(SetpointTrajectory(*move[:3], accelerations=move[3]),
                       axes.commands[first:]) <= 1e-9
    # A continuation of a motion that ended at rest: it is complete.
    assert follower.submit(axes.now, NAMES, times, p, v, accelerations=a).code == 'NOT_PLAYING'


def test_open_windows_that_cannot_be_stopped_along_are_refused():
    move = wavy_move(4.0)
    axes = Axes(make())
    follower = axes.follower
    times, p, v, a = split(move, 60, 60)[0]
    assert follower.submit(axes.now, NAMES, times, p, v).code == 'NOT_AT_REST_AT_END'
    short = split(move, 4, 60)[0]  # 0.06 s of path time ending at speed
    verdict = follower.submit(axes.now, NAMES, *short[:3], accelerations=short[3])
    assert verdict.code == 'WINDOW_TOO_SHORT', verdict
    assert follower.state == 'idle'


@pytest.mark.parametrize('settings', [{}, {'feed_override': 1.5},
                                      {'control_period': 0.1, 'feed_override': 1.5}])
def test_ik_nodes_first_message_grows_until_the_follower_can_stop_along_it(settings):
    # ik_node sends the windows through window_lead as one first message; an
    # open one shorter than a stop along it is refused WINDOW_TOO_SHORT (a
    # part program's first motion after a tool change was).  stop_rule grows
    # it by the follower's own bound, at the follower's control rate and override.
    from pkm_control.planning.verdict import JointSamples
    from pkm_control.planning.windows import cut_windows
    from pkm_control.ros.ik_motion import WindowFeed, stop_rule
    move = [np.asarray(column, dtype=float) for column in wavy_move(4.0)]
    samples = JointSamples(move[0], move[1], move[2], move[3], np.zeros((len(move[0]), 2)),
                           np.zeros(len(move[0]), dtype=int))
    windows = cut_windows(samples, 0.06, 5000)
    for rule, code in ((None, 'WINDOW_TOO_SHORT'),
                       (stop_rule(LIMITS.max_velocity, LIMITS.max_acceleration,
                                  LIMITS.max_jerk, 1.0 / settings.get('control_period', PERIOD),
                                  settings.get('feed_override', 1.0)), 'OK')):
        follower = Axes(make(**settings)).follower
        first = WindowFeed(windows, lead=0.0, long_enough=rule).first()[0]
        verdict = follower.submit(0.0, NAMES, first.times, first.positions, first.velocities,
                                  accelerations=first.accelerations)
        assert verdict.code == code, (rule, verdict)
    assert first.times[-1] < move[0][-1]  # still open: grown, not the whole motion


def test_a_late_window_stops_on_the_path_then_goes_on_by_itself():
    move = wavy_move(4.0)
    reference = SetpointTrajectory(*move[:3], accelerations=move[3])
    windows = split(move, 50, 25)
    axes = Axes(make())
    follower = axes.follower
    feeder = Feeder(axes, windows, lead=0.5)
    feeder.send()
    feeder.paused = False
    first = len(axes.commands)
    feeder.run(until=lambda: feeder.sent == 3)
    feeder.paused = True  # the next window is late
    end = follower.setpoint.duration
    feeder.run(until=lambda: follower.state == 'paused', limit=5.0)
    values = status_values(follower, axes.now)
    assert values['pause_code'] == 'WINDOW_LATE' and 'late' in follower.status(axes.now).message
    axes.run(0.3)  # stays paused, on the path, short of the open end
    assert axes.commands[-1].velocity == (0.0, 0.0)
    assert axes.commands[-1].position == axes.commands[-2].position
    assert float(values['path_time']) < end == float(values['path_time_end'])
    stopped = axes.commands[first:]
    assert np.abs(stopped[-1].position[1] - move[1][-1][1]) > 1e-3  # not at the motion's end
    assert on_the_path(reference, stopped) <= 1e-9
    finite_difference_audit(stopped)
    # The late window arrives: on by itself, to the motion's last point.
    feeder.paused = False
    feeder.run(until=lambda: follower.state == 'idle')
    commands = axes.commands[first:]
    assert on_the_path(reference, commands) <= 1e-9
    finite_difference_audit(commands)
    assert axes.commands[-1].position == pytest.approx(tuple(move[1][-1]), abs=1e-12)
    assert status_values(follower, axes.now)['pause_code'] == ''
    assert status_values(follower, axes.now)['path_time'] == ''


def test_an_ended_open_motion_stops_on_the_path_and_is_idle_without_reset():
    """An ended motion (finish: an empty joint_setpoints) stops on the path, then idle."""
    move = wavy_move(4.0)
    reference = SetpointTrajectory(*move[:3], accelerations=move[3])
    windows = split(move, 50, 25)
    axes = Axes(make())
    follower = axes.follower
    feeder = Feeder(axes, windows, lead=0.5)
    feeder.send()
    feeder.paused = False
    first = len(axes.commands)
    feeder.run(until=lambda: feeder.sent == 3)
    feeder.paused = True
    assert follower.finish(axes.now).ok and follower.state == 'moving'
    feeder.run(until=lambda: follower.state == 'idle', limit=5.0)
    axes.run(0.2)
    stopped = axes.commands[first:]
    assert axes.commands[-1].velocity == (0.0, 0.0)
    assert axes.commands[-1].position == axes.commands[-2].position
    assert on_the_path(reference, stopped) <= 1e-9
    finite_difference_audit(stopped)
    assert status_values(follower, axes.now)['pause_code'] == ''
    assert follower.setpoints_refused == 0
    # Idle: a new motion is taken as it is, with no reset, and ends where it should.
    here = axes.commands[-1].position
    assert follower.submit(axes.now, NAMES, *smooth_move(here, START, 1.0)).ok
    axes.run(until=lambda: follower.state == 'idle', limit=5.0)
    assert axes.commands[-1].position == pytest.approx(START, abs=1e-12)


def test_a_motion_stopped_for_a_late_window_ends_at_once_or_is_replaced():
    move = wavy_move(4.0)
    for replace in (False, True):
        axes = Axes(make())
        follower = axes.follower
        feeder = Feeder(axes, split(move, 50, 25), lead=0.5)
        feeder.send()
        feeder.paused = False
        feeder.run(until=lambda: feeder.sent == 2)
        feeder.paused = True  # late: the stop on the path, then paused
        feeder.run(until=lambda: follower.state == 'paused', limit=5.0)
        axes.run(0.1)
        here = axes.commands[-1].position
        if not replace:
            verdict = follower.finish(axes.now)
            assert verdict.ok and follower.state == 'idle', verdict
            assert status_values(follower, axes.now)['pause_code'] == ''
            axes.run(0.1)
            assert axes.commands[-1].position == here
            assert follower.finish(axes.now).reason == 'nothing to end (state idle)'
            continue
        # A new motion replaces the paused one and plays at the override (not at
        # the late stop's scale 0), to its end.
        assert follower.submit(axes.now, NAMES, *smooth_move(here, START, 1.0)).ok
        axes.run(until=lambda: follower.state == 'idle', limit=5.0)
        assert axes.commands[-1].position == pytest.approx(START, abs=1e-12)


def test_hold_resume_and_override_across_window_boundaries():
    move = wavy_move(4.0)
    reference = SetpointTrajectory(*move[:3], accelerations=move[3])
    windows = split(move, 30, 10)
    boundaries = [w[0][-1] for w in windows]
    axes = Axes(make())
    follower = axes.follower
    feeder = Feeder(axes, windows, lead=0.4)
    feeder.send()
    feeder.paused = False
    first = len(axes.commands)
    feeder.run(until=lambda: follower.playback.path_time > 1.0)
    boundary = min(b for b in boundaries if b > follower.playback.path_time + 0.03)
    feeder.run(until=lambda: follower.playback.path_time > boundary - 0.02)
    assert follower.hold(axes.now).ok
    feeder.run(until=lambda: follower.state == 'paused', limit=5.0)
    assert follower.playback.path_time > boundary  # the stop crossed a boundary
    assert status_values(follower, axes.now)['pause_code'] == ''
    axes.run(0.2)
    assert follower.resume(axes.now).ok
    for override in (0.5, 1.5, 1.0):
        for _ in range(200):
            feeder.step()
        assert follower.set_options(feed_override=override).ok
    feeder.run(until=lambda: follower.state == 'idle')
    commands = axes.commands[first:]
    finite_difference_audit(commands)
    assert on_the_path(reference, commands) <= 1e-9
    assert axes.commands[-1].position == pytest.approx(tuple(move[1][-1]), abs=1e-12)


def test_stop_across_windows_goes_along_the_path():
    move = wavy_move(4.0)
    reference = SetpointTrajectory(*move[:3], accelerations=move[3])
    axes = Axes(make())
    follower = axes.follower
    feeder = Feeder(axes, split(move, 30, 10), lead=0.4)
    feeder.send()
    feeder.paused = False
    first = len(axes.commands)
    feeder.run(until=lambda: follower.playback.path_time > 1.5)
    assert follower.stop(axes.now).ok and follower.state == 'stopping'
    feeder.run(until=lambda: follower.state == 'holding', limit=5.0)
    commands = axes.commands[first:]
    finite_difference_audit(commands)
    assert on_the_path(reference, commands) <= 1e-9


def test_memory_stays_bounded_over_200_windows():
    move = wavy_move(22.0, turns=6)
    windows = split(move, 30, 5)
    assert len(windows) > 200
    axes = Axes(make())
    feeder = Feeder(axes, windows, lead=0.6)
    feeder.send()
    feeder.paused = False
    feeder.run(until=lambda: axes.follower.state == 'idle', limit=30.0)
    assert feeder.sent == len(windows) and feeder.late == 0
    # 0.6 s of lead plus a window (5 knots) at 0.02 s per knot, and the segment played.
    assert max(feeder.buffered) <= 0.6 / 0.02 + 5 + 3, max(feeder.buffered)
    assert len(move[0]) > 5 * max(feeder.buffered)
    assert axes.commands[-1].position == pytest.approx(tuple(move[1][-1]), abs=1e-12)


def test_an_open_window_ended_at_speed_brakes_with_window_late(monkeypatch):
    # Should the stop along the path start too late (its bound is not a
    # proof), the end of an open window reached at speed is a fault brake,
    # jerk-limited, never a command frozen at speed.
    from pkm_control.runtime.playback import Playback
    monkeypatch.setattr(Playback, '_late', lambda self, limits: False)
    move = wavy_move(4.0)
    windows = split(move, 50, 25)
    axes = Axes(make())
    follower = axes.follower
    feeder = Feeder(axes, windows, lead=0.5)
    feeder.send()
    feeder.paused = True
    first = len(axes.commands)
    axes.run(6.0)
    # The clamped reference at the open end is caught by the per-cycle limit
    # check first (BEYOND_LIMITS) where it jumps; an end reached within the
    # limits is WINDOW_LATE.  Either way: the brake, never a frozen command.
    assert follower.state == 'fault', follower.state
    assert follower.fault_code in ('WINDOW_LATE', 'BEYOND_LIMITS'), follower.last_fault
    braked = axes.commands[first:]
    assert braked[-1].velocity == pytest.approx((0.0, 0.0), abs=1e-9)
    finite_difference_audit(braked)


def test_the_command_history_has_nothing_for_a_stamp_this_loop_stalled_past():
    # The axes sample on their own clock: up to a period past the newest
    # command they are compared with it moved on at its velocity; further
    # on, this loop stalled and no command exists for the stamp yet (the
    # drives held or extrapolated it their own way): nothing to compare.
    from pkm_control.runtime.clock import ControlClock
    from pkm_control.runtime.tracking import CommandHistory
    clock = ControlClock(0.002)
    clock.due(0.0)
    history = CommandHistory()
    history.restart(0)
    for k in range(10):
        history.append((0.1 * k, -0.1 * k))
    velocity = (50.0, -50.0)  # m/s: 0.1 m per 2 ms cycle
    newest = clock.origin + 9 * 0.002
    assert history.at(newest - 0.001, newest, clock, velocity) == pytest.approx((0.85, -0.85))
    assert history.at(newest + 0.001, newest, clock, velocity) == pytest.approx((0.95, -0.95))
    assert history.at(newest + 0.010, newest + 0.010, clock, velocity) is None


def test_a_new_motion_runs_its_first_cycle_ahead_on_the_grid():
    # A node that has a motion accepted between two ticks runs the next
    # cycle at once (ahead): the command is for that cycle's own time (on
    # the grid, at most a period after now), it moves, the regular tick
    # then finds that cycle done, and the stream is the setpoint sampled at
    # each cycle's time as without it, within the limits.
    axes = Axes(make())
    axes.run(0.02)
    follower = axes.follower
    last = axes.commands[-1]
    now = axes.now + 0.3 * PERIOD  # the setpoints arrive between two ticks
    # The smoothstep's own accelerations (a quintic from rest: no join needed).
    times, positions, velocities = smooth_move(START, (0.52, 0.6), 0.5)
    s = times / 0.5
    accelerations = np.outer(60 * s * (1 - s) * (1 - 2 * s) / 0.5 ** 2, (0.02, 0.0))
    assert follower.submit(now, NAMES, times, positions, velocities,
                           accelerations=accelerations).ok
    start = follower.setpoint.start_time
    assert follower.tick(now) is None  # not due yet on the regular grid
    first = follower.tick(now, ahead=True)
    assert first is not None and first.cycle == last.cycle + 1
    assert first.time == pytest.approx(last.time + PERIOD, abs=1e-12)
    assert now < first.time <= now + PERIOD
    assert max(abs(a - b) for a, b in zip(first.position, last.position)) > 1e-9
    assert follower.tick(now, ahead=True) is None  # never more than one cycle ahead
    axes.echo(follower, now, first)
    axes.commands.append(first)
    assert axes.step() is None  # the regular tick: that cycle is done
    axes.run(until=lambda: follower.state == 'idle', limit=2.0)
    commands = axes.commands[axes.commands.index(last):]
    assert [c.cycle for c in commands] == list(range(last.cycle, commands[-1].cycle + 1))
    assert_within_limits(commands, what='ahead')
    reference = SetpointTrajectory(times, positions, velocities,
                                   accelerations=accelerations)  # independent copy
    played = [c for c in commands[1:] if c.time - start <= times[-1]]
    worst = max(max(abs(c.position[j] - reference.sample(c.time - start)[0][j])
                    for j in range(2)) for c in played)
    assert worst <= 1e-9, worst


@pytest.mark.parametrize('period', [0.002, 0.001, 0.01])
def test_a_cycle_runs_ahead_by_at_most_a_period_and_max_ahead(period):
    # Regularly a cycle is due half a period before its time; ahead, also
    # when its time is less than min(period, MAX_AHEAD) away, never more.
    from pkm_control.runtime.clock import MAX_AHEAD, ControlClock
    clock = ControlClock(period)
    assert clock.due(0.0) == (1, 0.0)  # anchored: cycle 1 is for now
    clock.cycle = 1
    lead = min(period, MAX_AHEAD)
    for before in (0.999 * period, 0.51 * period, 1.001 * lead, 0.999 * lead, 0.0):
        now = clock.time_of(2) - before
        regular = clock.due(now)[0]
        assert regular == (1 if before <= 0.5 * period else 0)
        ahead = 1 if before < lead or regular else 0  # less than a period, MAX_AHEAD
        assert clock.due(now, ahead=True)[0] == ahead, before


@pytest.mark.parametrize('early', [0.0, 0.3, 0.5, 0.9])
def test_a_motion_from_rest_at_the_jerk_limit_received_after_a_cycle_computed_ahead(early):
    # A cycle is computed up to half a period before its time (a tick with
    # `ahead` up to a period): a motion received then started its clock at
    # the receipt, so its first cycle came more than one period into it; from
    # rest into a phase at full jerk that is more jerk than the limits allow
    # (fusion360_linuxcnc.ngc's G53 G0 Z0 after the motion cut at its M9:
    # BEYOND_LIMITS, 2.29 ms of path in a 2 ms period).  The first cycle
    # plays at most one period of it.
    axes = Axes(make())
    axes.run(0.1)
    follower = axes.follower
    newest = follower.clock.time_of(follower.clock.cycle)
    received = newest - early * PERIOD  # the newest command was computed before its time
    times, positions, velocities, accelerations = limit_move(START, (1.1, 0.6))
    verdict = follower.submit(received, NAMES, times, positions, velocities,
                              accelerations=accelerations)
    assert verdict.ok, verdict
    first = len(axes.commands)
    axes.run(until=lambda: follower.state in ('idle', 'fault') and len(axes.commands) > first
             + 10, limit=10.0)
    assert follower.state == 'idle', follower.last_fault
    assert_within_limits(axes.commands[first - 1:], what='start from rest at full jerk')
