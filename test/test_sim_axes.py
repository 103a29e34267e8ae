"""The simulated drives as a library: responses against the model's formulas.

Expected figures come from the continuous-time model the configuration
names (textbook step and ramp responses of first- and second-order loops,
trapezoidal motion at the saturation limits), never from a previous run.
Time is passed in explicitly; nothing here touches ROS.
"""

import math

import pytest

from pkm_control.contract import DriveCommandState, DriveKey
from pkm_control.runtime.drives import (DRIVE_PARAMETERS, END_STOP_TOLERANCE, FAULT_PARAMETERS,
                                        PARAMETERS, CommandPacer, DriveConfig, Faults, SimAxes,
                                        SimAxesError, StatusLevel, match_joint_command)
from pkm_control.runtime.drives.pacing import CLOCK_TOLERANCE, MAX_REPLAY

OK, WARN, ERROR = StatusLevel.OK, StatusLevel.WARN, StatusLevel.ERROR
K = DriveKey

DRHO = 1.0
# Saturation limits far away, for the linear-regime tests.
LINEAR = dict(max_velocity=100.0, max_acceleration=1.0e7, encoder_resolution=0.0)


def make(start=(0.5, 0.5), **kwargs):
    kwargs.setdefault('joint_range', DRHO)
    return SimAxes(DriveConfig(**kwargs), start)


def run(sim, duration, command=None):
    """Step ``sim`` one fixed step at a time for ``duration`` s.

    ``command(t)`` (optional) returns (positions, velocities) set at the
    start of every step.  Returns a list of (t, position, velocity) after
    each step, true state.
    """
    dt = sim.config.integration_step
    trace = []
    for _ in range(int(round(duration / dt))):
        if command is not None:
            positions, velocities = command(sim.time)
            assert sim.set_command(positions, velocities).ok
        assert sim.advance(sim.time + dt) == 1
        trace.append((sim.time, sim.position, sim.velocity))
    return trace


def settling_time(times, values, final, band):
    """First sample time after which |value - final| stays within band."""
    last_out = None
    for k, value in enumerate(values):
        if abs(value - final) > band:
            last_out = k
    assert last_out is not None and last_out + 1 < len(times)
    return times[last_out + 1]


def second_order_step(t, zeta, wn):
    """Unit step response of w_n^2 / (s^2 + 2 zeta w_n s + w_n^2), textbook form."""
    if zeta < 1.0:
        wd = wn * math.sqrt(1.0 - zeta * zeta)
        return 1.0 - math.exp(-zeta * wn * t) * (
            math.cos(wd * t) + zeta / math.sqrt(1.0 - zeta * zeta) * math.sin(wd * t))
    if zeta == 1.0:
        return 1.0 - (1.0 + wn * t) * math.exp(-wn * t)
    root = wn * math.sqrt(zeta * zeta - 1.0)
    p1, p2 = -zeta * wn + root, -zeta * wn - root
    return 1.0 + (p2 * math.exp(p1 * t) - p1 * math.exp(p2 * t)) / (p1 - p2)


# ----------------------------------------------------------------- step responses
@pytest.mark.parametrize('zeta', [0.3, 0.7])
def test_second_order_underdamped_step(zeta):
    wn, dt, step = 60.0, 1.0e-4, 1.0e-3
    sim = make(model='second_order', bandwidth=wn, damping=zeta, integration_step=dt, **LINEAR)
    start = sim.position[0]
    trace = run(sim, 12.0 / (zeta * wn), lambda t: ((start + step, start), (0.0, 0.0)))
    times = [t for t, _, _ in trace]
    unit = [(x[0] - start) / step for _, x, _ in trace]
    # The whole curve is the textbook one (the step is exact while linear).
    assert max(abs(u - second_order_step(t, zeta, wn)) for t, u in zip(times, unit)) < 1e-9
    # Overshoot exp(-pi zeta / sqrt(1 - zeta^2)) at t_p = pi / w_d.
    wd = wn * math.sqrt(1.0 - zeta * zeta)
    peak = max(range(len(unit)), key=unit.__getitem__)
    assert unit[peak] - 1.0 == pytest.approx(math.exp(-math.pi * zeta / math.sqrt(1 - zeta ** 2)),
                                             rel=1e-4)
    assert abs(times[peak] - math.pi / wd) <= dt
    # 2 % settling time: within one step of the textbook curve's, and below
    # the envelope bound -ln(0.02 sqrt(1 - zeta^2)) / (zeta w_n).
    fine = [k * 1.0e-6 for k in range(int(times[-1] / 1.0e-6))]
    expected = settling_time(fine, [second_order_step(t, zeta, wn) for t in fine], 1.0, 0.02)
    measured = settling_time(times, unit, 1.0, 0.02)
    assert abs(measured - expected) <= dt + 1e-12
    assert measured <= -math.log(0.02 * math.sqrt(1.0 - zeta ** 2)) / (zeta * wn) + dt
    # Steady state: e^(-12) of the step after 12 / (zeta w_n).
    assert abs(unit[-1] - 1.0) < 2.0 * math.exp(-12.0) / math.sqrt(1.0 - zeta ** 2)
    # The other slider was not commanded and did not move.
    assert all(x[1] == start for _, x, _ in trace)


@pytest.mark.parametrize('zeta', [1.0, 2.0])
def test_second_order_critically_and_overdamped_step(zeta):
    wn, dt, step = 80.0, 2.0e-4, -2.0e-3
    sim = make(model='second_order', bandwidth=wn, damping=zeta, integration_step=dt, **LINEAR)
    start = sim.position[0]
    trace = run(sim, 0.5, lambda t: ((start + step, start), (0.0, 0.0)))
    unit = [(x[0] - start) / step for _, x, _ in trace]
    assert max(abs(u - second_order_step(t, zeta, wn))
               for (t, _, _), u in zip(trace, unit)) < 1e-9
    assert max(unit) <= 1.0 + 1e-12  # no overshoot at zeta >= 1
    # Velocity is the derivative of the position curve: w_n^2 t e^(-w_n t) at zeta = 1.
    if zeta == 1.0:
        for t, _, v in trace[::50]:
            assert v[0] / step == pytest.approx(wn * wn * t * math.exp(-wn * t), abs=1e-9)


def test_step_response_does_not_depend_on_the_integration_step():
    wn, zeta = 50.0, 0.5
    traces = {}
    for dt in (1.0e-4, 2.0e-3):
        sim = make(model='second_order', bandwidth=wn, damping=zeta, integration_step=dt,
                   **LINEAR)
        traces[dt] = {round(t, 9): x[0] for t, x, _ in run(
            sim, 0.2, lambda t: ((0.51, 0.5), (0.0, 0.0)))}
    common = set(traces[1.0e-4]) & set(traces[2.0e-3])
    assert len(common) >= 99
    assert max(abs(traces[1.0e-4][t] - traces[2.0e-3][t]) for t in common) < 1e-12


def test_first_order_step():
    wb, dt, step = 40.0, 1.0e-4, 5.0e-3
    sim = make(model='first_order', bandwidth=wb, integration_step=dt, **LINEAR)
    start = sim.position[1]
    trace = run(sim, 10.0 / wb, lambda t: ((start, start + step), (0.0, 0.0)))
    times = [t for t, _, _ in trace]
    unit = [(x[1] - start) / step for _, x, _ in trace]
    assert max(abs(u - (1.0 - math.exp(-wb * t))) for t, u in zip(times, unit)) < 1e-9
    # v = w_b (r - x) in the linear regime.
    for (t, x, v) in trace[::100]:
        assert v[1] == pytest.approx(wb * (start + step - x[1]), abs=1e-12)
    assert max(unit) <= 1.0 + 1e-12
    # 2 % settling time ln(50) / w_b, to one step.
    assert abs(settling_time(times, unit, 1.0, 0.02) - math.log(50.0) / wb) <= dt + 1e-12


# ------------------------------------------------------------------ ramp responses
def ramp(rate, start=0.2):
    return lambda t: ((start + rate * t, start + 0.5 * rate * t), (rate, 0.5 * rate))


@pytest.mark.parametrize('model, feedforward', [('second_order', 0.0), ('second_order', 0.5),
                                                ('second_order', 1.0), ('first_order', 0.0),
                                                ('first_order', 0.7)])
def test_ramp_following_error(model, feedforward):
    wn, zeta, dt, rate = 100.0, 0.8, 1.0e-4, 0.05
    sim = make(start=(0.2, 0.2), model=model, bandwidth=wn, damping=zeta,
               velocity_feedforward=feedforward, integration_step=dt, **LINEAR)
    run(sim, 0.5, ramp(rate))
    if model == 'second_order':
        expected = 2.0 * zeta * (1.0 - feedforward) * rate / wn
    else:
        expected = (1.0 - feedforward) * rate / wn
    error = sim.following_error
    # The reference is held between commands (one per step): at most
    # rate * dt more lag than the continuous ramp.
    assert error[0] == pytest.approx(expected, abs=rate * dt)
    assert error[1] == pytest.approx(0.5 * expected, abs=0.5 * rate * dt)
    # Within a held step the velocity relaxes by a factor ~exp(-w dt).
    assert sim.velocity[0] == pytest.approx(rate, rel=wn * dt)
    assert dict(sim.status().values)[K.joint(K.JOINT_FOLLOWING_ERROR, 'rho1')] == repr(error[0])


# --------------------------------------------------------------------- saturation
def accelerations(trace, dt, axis):
    return [(b[2][axis] - a[2][axis]) / dt for a, b in zip(trace, trace[1:])]


def test_second_order_saturation_gives_trapezoidal_motion():
    v_max, a_max, dt = 0.2, 2.0, 5.0e-4
    sim = make(start=(0.1, 0.5), model='second_order', bandwidth=100.0, damping=0.8,
               max_velocity=(v_max, 1.0), max_acceleration=(a_max, 10.0), integration_step=dt,
               encoder_resolution=0.0)
    trace = run(sim, 5.0, lambda t: ((0.9, 0.5), (0.0, 0.0)))
    speeds = [abs(v[0]) for _, _, v in trace]
    assert max(speeds) <= v_max * (1 + 1e-12)
    assert max(abs(a) for a in accelerations(trace, dt, 0)) <= a_max * (1 + 1e-9)
    # Accelerates at exactly a_max until v_max (t = v_max / a_max = 0.1 s).
    for t, _, v in trace[:190]:
        assert v[0] == pytest.approx(a_max * t, rel=1e-9)
    assert speeds[int(0.5 / dt)] == pytest.approx(v_max, rel=1e-12)
    # Midpoint 0.5 crossed at t_a + (0.4 - v_max^2 / (2 a_max)) / v_max.
    # (the first sample at or past it is at most one step later).
    t_mid = next(t for t, x, _ in trace if x[0] >= 0.5)
    t_cross = v_max / a_max + (0.4 - v_max ** 2 / (2 * a_max)) / v_max
    assert t_cross - 1e-9 <= t_mid <= t_cross + dt + 1e-9
    # Then it settles on the command, no steady-state error.
    assert sim.position[0] == pytest.approx(0.9, abs=1e-9)
    assert all(x[1] == 0.5 for _, x, _ in trace)


def test_first_order_saturation():
    v_max, a_max, dt = 0.1, 1.0, 5.0e-4
    sim = make(start=(0.5, 0.8), model='first_order', bandwidth=50.0, max_velocity=v_max,
               max_acceleration=a_max, integration_step=dt, encoder_resolution=0.0)
    trace = run(sim, 4.0, lambda t: ((0.5, 0.5), (0.0, 0.0)))
    assert max(abs(v[1]) for _, _, v in trace) == pytest.approx(v_max, rel=1e-12)
    assert max(abs(a) for a in accelerations(trace, dt, 1)) <= a_max * (1 + 1e-9)
    # First step: the loop asks for w_b * 0.5 m = 25 m/s, the drive gives a_max dt.
    assert trace[0][2][1] == pytest.approx(-a_max * dt, rel=1e-12)
    # 0.3 m at 0.1 m/s takes 3 s plus the ramps; then no steady-state error.
    assert sim.position[1] == pytest.approx(0.5, abs=1e-9)


# ------------------------------------------------------------ measurement effects
def test_encoder_quantisation():
    resolution = 1.0e-6
    sim = make(start=(0.1234567891, 0.5), model='second_order', encoder_resolution=resolution)
    run(sim, 0.2, lambda t: ((0.1234567891 + 0.3 * t, 0.5), (0.3, 0.0)))
    for _ in range(50):
        sim.advance(sim.time + sim.config.integration_step)
        sample = sim.feedback()
        for measured, true in zip(sample.position, sim.position):
            counts = measured / resolution
            assert abs(counts - round(counts)) < 1e-6
            assert abs(measured - true) <= resolution / 2 + 1e-15
        assert sample.velocity == sim.velocity


def test_measurement_noise_is_seeded_and_has_the_configured_spread():
    sigma, n = 1.0e-5, 4000

    def samples(seed):
        sim = make(model='second_order', noise_stddev=sigma, encoder_resolution=0.0,
                   random_seed=seed)
        out = []
        for _ in range(n):
            sim.advance(sim.time + sim.config.integration_step)
            out.append(sim.feedback().position[0] - sim.position[0])
        assert sim.position == (0.5, 0.5)  # noise is on the measurement only
        return out

    first = samples(7)
    mean = sum(first) / n
    std = math.sqrt(sum((e - mean) ** 2 for e in first) / (n - 1))
    # Standard errors: sigma / sqrt(n) for the mean, sigma / sqrt(2 n) for the spread.
    assert abs(mean) < 5 * sigma / math.sqrt(n)
    assert std == pytest.approx(sigma, abs=5 * sigma / math.sqrt(2 * n))
    assert samples(7) == first
    assert samples(8) != first


def test_ideal_mode_feedback_equals_command():
    sim = make(model='ideal', encoder_resolution=1.0e-3, noise_stddev=1.0e-4)
    for k in range(20):
        positions, velocities = (0.3 + 0.01 * k, 0.6 - 0.02 * k), (0.25, -0.5)
        assert sim.set_command(positions, velocities, now=sim.time).ok
        sim.advance(sim.time + sim.config.integration_step)
        sample = sim.feedback()
        assert sample.position == positions
        assert sample.velocity == velocities
        assert sim.following_error == (0.0, 0.0)


# ------------------------------------------------------------------- end stops
def test_commands_beyond_the_end_stops_are_clamped_and_reported():
    sim = make(model='ideal')
    result = sim.set_command((-0.05, DRHO + 0.2), (-0.1, 0.3))
    assert result.ok
    assert sim.reference == (0.0, DRHO)
    sim.advance(sim.time + 0.01)
    assert sim.position == (0.0, DRHO)
    assert sim.velocity == (0.0, 0.0)  # no feed-forward into a stop
    status = sim.status()
    values = dict(status.values)
    assert status.level == WARN and 'clamped: rho1, rho2' in status.message
    assert values[K.joint(K.JOINT_COMMAND_CLAMPED, 'rho1')] == 'true'
    assert values[K.joint(K.JOINT_COMMAND_CLAMPED, 'rho2')] == 'true'
    assert values[K.joint(K.JOINT_LIMIT_HITS, 'rho1')] == '1'
    assert values[K.joint(K.JOINT_AT_END_STOP, 'rho1')] == 'true'
    # Back inside: the flag follows the latest command, the count stays until reset.
    assert sim.set_command((0.4, DRHO), (0.0, 0.0)).ok
    values = dict(sim.status().values)
    assert values[K.joint(K.JOINT_COMMAND_CLAMPED, 'rho1')] == 'false'
    assert values[K.joint(K.JOINT_LIMIT_HITS, 'rho1')] == '1'
    # Exactly on the stop is not beyond.
    assert values[K.joint(K.JOINT_COMMAND_CLAMPED, 'rho2')] == 'false'
    assert sim.set_command((0.4, DRHO + 0.5 * END_STOP_TOLERANCE), (0.0, 0.0)).ok
    assert dict(sim.status().values)[K.joint(K.JOINT_COMMAND_CLAMPED, 'rho2')] == 'false'
    sim.clear_faults()
    assert dict(sim.status().values)[K.joint(K.JOINT_LIMIT_HITS, 'rho1')] == '0'


def test_overshoot_is_caught_by_the_hard_stop():
    # zeta = 0.2 overshoots a step by exp(-pi 0.2 / sqrt(0.96)) = 53 %: a
    # step from 0.5 to Drho would reach 1.26 without the stop.
    sim = make(model='second_order', bandwidth=50.0, damping=0.2, **LINEAR)
    trace = run(sim, 1.0, lambda t: ((0.5, DRHO), (0.0, 0.0)))
    assert max(x[1] for _, x, _ in trace) == DRHO
    contact = next(k for k, (_, x, _) in enumerate(trace) if x[1] == DRHO)
    assert trace[contact][2][1] <= 0.0  # stopped dead, not pushing through
    values = dict(sim.status().values)
    assert values[K.joint(K.JOINT_END_STOP_HITS, 'rho2')] == '1'
    assert values[K.joint(K.JOINT_COMMAND_CLAMPED, 'rho2')] == 'false'
    assert sim.position[1] == DRHO and values[K.joint(K.JOINT_AT_END_STOP, 'rho2')] == 'true'
    # The lower stop too.
    assert sim.set_command((0.0, DRHO), (0.0, 0.0)).ok
    run(sim, 1.0)
    assert min(p for p in [sim.position[0]]) == 0.0
    assert dict(sim.status().values)[K.joint(K.JOINT_END_STOP_HITS, 'rho1')] == '1'


# ---------------------------------------------------- timing and stale commands
def test_integration_is_independent_of_how_often_advance_is_called():
    commands = [(0.001 * k, (0.5 + 0.0004 * k, 0.5 - 0.0003 * k), (0.4, -0.3))
                for k in range(200)]

    def simulate(call_times):
        sim = make(model='second_order', integration_step=2.0e-4)
        states, pending = {}, list(commands)
        for now in call_times:
            while pending and pending[0][0] <= now:
                t, positions, velocities = pending.pop(0)
                sim.set_command(positions, velocities, now=t)
            sim.advance(now)
            states[round(sim.time, 9)] = sim.position
        return states

    regular = simulate([k * 2.0e-4 for k in range(1, 1501)])
    # Irregular calls: 0.1 .. 7 ms apart, like a loaded executor.
    irregular_times, t, k = [], 0.0, 0
    while t < 0.3:
        t += 1.0e-4 * (1 + (k * 37) % 70)
        irregular_times.append(t)
        k += 1
    irregular = simulate(irregular_times)
    common = set(regular) & set(irregular)
    assert len(common) > 50
    assert all(regular[t] == irregular[t] for t in common)


def test_advance_steps_whole_steps_and_skips_long_gaps():
    sim = make(integration_step=1.0e-3, max_catch_up=0.05)
    assert sim.advance(0.0025) == 2
    assert sim.advance(0.0029) == 0
    assert sim.time == pytest.approx(0.002)
    assert sim.advance(2.0) == 50
    assert sim.time == pytest.approx(2.0)
    assert dict(sim.status().values)[K.TIME_SKIPS] == '1'


def test_stale_commands_hold_the_last_commanded_position():
    wn, zeta, timeout = 100.0, 0.8, 0.05
    sim = make(start=(0.5, 0.5), model='second_order', bandwidth=wn, damping=zeta,
               command_timeout=timeout, **LINEAR)
    assert sim.command_state() == DriveCommandState.NONE
    run(sim, 0.2)
    assert sim.position == (0.5, 0.5) and sim.velocity == (0.0, 0.0)  # holds the start
    assert sim.status().level == OK
    # One command with a velocity, then silence: while fresh, the feed-forward
    # pushes x towards r + 2 zeta v / w_n; once stale the drive holds r.
    assert sim.set_command((0.6, 0.5), (0.2, 0.0)).ok
    run(sim, timeout * 0.9)
    assert sim.command_state() == DriveCommandState.FRESH
    run(sim, 2.0)
    assert sim.command_state() == DriveCommandState.STALE
    assert sim.position[0] == pytest.approx(0.6, abs=1e-9)
    assert abs(sim.velocity[0]) < 1e-9
    status = sim.status()
    assert status.level == WARN and 'stale' in status.message
    # The excursion while fresh went past r, as the feed-forward demands.
    sim2 = make(start=(0.5, 0.5), model='second_order', bandwidth=wn, damping=zeta,
                command_timeout=10.0, **LINEAR)
    sim2.set_command((0.6, 0.5), (0.2, 0.0))
    run(sim2, 1.0)
    assert sim2.position[0] == pytest.approx(0.6 + 2 * zeta * 0.2 / wn, abs=1e-9)


def test_extrapolation_moves_the_reference_on_for_at_most_its_horizon():
    horizon, timeout = 0.05, 0.2
    sim = make(start=(0.5, 0.5), model='ideal', command_extrapolation=horizon,
               command_timeout=timeout)
    assert sim.set_command((0.5, 0.5), (0.2, -0.1)).ok
    run(sim, 0.02)
    assert sim.position[0] == pytest.approx(0.5 + 0.2 * 0.02, abs=1e-12)
    assert sim.position[1] == pytest.approx(0.5 - 0.1 * 0.02, abs=1e-12)
    run(sim, 0.1)  # past the horizon, not yet stale: the reference stopped moving
    assert sim.position[0] == pytest.approx(0.5 + 0.2 * horizon, abs=1e-12)
    run(sim, timeout)  # stale: held there, no velocity
    assert sim.command_state() == DriveCommandState.STALE
    assert sim.position[0] == pytest.approx(0.5 + 0.2 * horizon, abs=1e-12)
    assert sim.velocity == (0.0, 0.0)


def test_extrapolation_stops_at_the_end_stops():
    sim = make(start=(DRHO - 0.001, 0.5), model='ideal', command_extrapolation=0.1)
    sim.set_command((DRHO - 0.001, 0.5), (0.5, 0.0))
    run(sim, 0.05)
    assert sim.position[0] == DRHO


@pytest.mark.parametrize('horizon', [0.0, 0.05])
def test_a_late_command_costs_following_error_only_without_extrapolation(horizon):
    # A ramp at rate R commanded every millisecond, with or without one 30 ms
    # gap (a late controller cycle).  With velocity feed-forward the loop
    # follows the ramp itself up to the step's own hold (R dt / 2), so what
    # the gap adds is the gap's.
    rate, gap = 0.3, (0.200, 0.230)

    def worst_error(with_gap):
        sim = make(start=(0.2, 0.5), model='second_order', bandwidth=125.0, damping=0.8,
                   command_extrapolation=horizon, **LINEAR)
        worst, t = 0.0, 0.0
        while t < 0.4:
            if not (with_gap and gap[0] <= t < gap[1]):
                sim.set_command((0.2 + rate * t, 0.5), (rate, 0.0))
            t += 1.0e-3
            sim.advance(t)
            if t > 0.1:  # after the start transient
                worst = max(worst, abs(sim.position[0] - (0.2 + rate * sim.time)))
        return worst

    added = worst_error(True) - worst_error(False)
    if horizon >= gap[1] - gap[0]:
        assert added < 1e-6
    else:
        # Held for the gap, the reference falls behind by up to R * gap.
        assert added > 0.3 * rate * (gap[1] - gap[0])


def test_a_command_applied_after_its_stamp_extrapolates_from_its_stamp():
    # Queued behind a stall of the simulator, a command takes effect 30 ms
    # after the time it is for: the reference is where it says the slider
    # should be by then, not 30 ms behind.
    sim = make(start=(0.5, 0.5), model='ideal', command_extrapolation=0.05,
               command_timeout=0.1)
    run(sim, 0.1)
    stamp = sim.time
    run(sim, 0.03)
    assert sim.set_command((0.5, 0.5), (0.2, -0.1), stamp=stamp).ok
    run(sim, 0.005)
    assert sim.position[0] == pytest.approx(0.5 + 0.2 * (sim.time - stamp), abs=1e-12)
    assert sim.position[1] == pytest.approx(0.5 - 0.1 * (sim.time - stamp), abs=1e-12)
    # Without a usable stamp (none, or older than command_timeout: another
    # clock) the extrapolation runs from the time it took effect.
    for old in (None, sim.time - 0.5):
        start = sim.time
        assert sim.set_command((0.5, 0.5), (0.2, -0.1), stamp=old).ok
        run(sim, 0.005)
        assert sim.position[0] == pytest.approx(0.5 + 0.2 * (sim.time - start), abs=1e-12)


def test_ideal_mode_stale_drops_the_velocity():
    sim = make(model='ideal', command_timeout=0.01)
    sim.set_command((0.4, 0.6), (0.1, 0.1))
    run(sim, 0.005)
    assert sim.velocity == (0.1, 0.1)
    run(sim, 0.02)
    assert sim.velocity == (0.0, 0.0) and sim.position == (0.4, 0.6)


# ------------------------------------------------------------------- commands
def test_bad_commands_are_rejected_and_change_nothing():
    sim = make()
    for positions, velocities, code in [((0.1, math.nan), (0.0, 0.0), 'NON_FINITE'),
                                        ((0.1, 0.2), (math.inf, 0.0), 'NON_FINITE'),
                                        ((0.1,), (0.0, 0.0), 'WRONG_LENGTH')]:
        result = sim.set_command(positions, velocities)
        assert result.code == code and result.reason
    run(sim, 0.1)
    assert sim.position == (0.5, 0.5) and sim.command_state() == DriveCommandState.NONE
    values = dict(sim.status().values)
    assert values[K.COMMANDS_REJECTED] == '3' and values[K.COMMANDS_RECEIVED] == '0'
    assert values[K.LAST_REJECTION].startswith('WRONG_LENGTH')


def test_match_joint_command_by_name():
    names = ('rho1', 'rho2')
    result, pos, vel = match_joint_command(names, ['extra', 'rho2', 'rho1'], [9.0, 0.2, 0.1],
                                           [9.0, -1.0, 1.0])
    assert result.ok and pos == [0.1, 0.2] and vel == [1.0, -1.0]
    result, pos, vel = match_joint_command(names, ['rho2', 'rho1'], [0.2, 0.1], [])
    assert result.ok and vel == [0.0, 0.0]
    assert match_joint_command(names, ['rho1'], [0.1], [])[0].code == 'MISSING_JOINT'
    assert 'rho2' in match_joint_command(names, ['rho1'], [0.1], [])[0].reason
    assert match_joint_command(names, ['rho1', 'rho2'], [0.1], [])[0].code == 'WRONG_LENGTH'
    assert match_joint_command(names, ['rho1', 'rho2'], [0.1, 0.2],
                               [1.0])[0].code == 'WRONG_LENGTH'
    assert match_joint_command(names, ['rho1', 'rho1'], [0.1, 0.2],
                               [])[0].code == 'DUPLICATE_JOINT'


@pytest.mark.parametrize('field, kwargs', [
    ('bandwidth', dict(bandwidth=0.0)), ('damping', dict(damping=-1.0)),
    ('model', dict(model='third_order')), ('max_velocity', dict(max_velocity=(1.0, 0.0))),
    ('max_acceleration', dict(max_acceleration=(1.0, 2.0, 3.0))),
    ('integration_step', dict(integration_step=0.5)), ('joint_range', dict(joint_range=-1.0)),
    ('velocity_feedforward', dict(velocity_feedforward=1.5)),
    ('noise_stddev', dict(noise_stddev=math.nan)), ('random_seed', dict(random_seed=-3)),
])
def test_bad_configuration_names_the_field(field, kwargs):
    kwargs.setdefault('joint_range', DRHO)
    with pytest.raises(SimAxesError) as info:
        DriveConfig(**kwargs)
    assert info.value.field == field and field in str(info.value)


def test_start_outside_the_joint_range_is_refused():
    with pytest.raises(SimAxesError, match='rho2.*outside the joint range'):
        make(start=(0.5, DRHO + 0.01))


# --------------------------------------------------------------------- faults
def moving_sim(**kwargs):
    """A second-order drive following a ramp on both sliders (0.1 m/s, 0.05 m/s)."""
    kwargs.setdefault('model', 'second_order')
    kwargs.setdefault('encoder_resolution', 0.0)
    sim = make(start=(0.2, 0.2), **kwargs)
    command = ramp(0.1, start=0.2)
    run(sim, 0.1, command)
    return sim, command


def test_frozen_feedback_repeats_the_last_sample_and_clears():
    sim, command = moving_sim()
    sim.set_faults(Faults(frozen_feedback=True))
    frozen = sim.feedback()
    assert frozen.position == sim.position
    run(sim, 0.2, command)
    sample = sim.feedback()
    assert sample.position == frozen.position and sample.velocity == frozen.velocity
    assert sample.time == pytest.approx(frozen.time + 0.2)
    assert sim.position[0] > frozen.position[0] + 0.015  # the axis kept moving
    status = sim.status()
    assert status.level == ERROR and dict(status.values)[K.ACTIVE_FAULTS] == 'frozen_feedback'
    sim.clear_faults()
    assert sim.feedback().position == sim.position
    assert sim.status().level == OK


def test_feedback_dropped_sends_nothing_and_clears():
    sim, command = moving_sim()
    sim.set_faults(Faults(feedback_dropped=True))
    for _ in range(20):
        run(sim, 0.001, command)
        assert sim.feedback() is None
    values = dict(sim.status().values)
    assert values[K.SAMPLES_DROPPED] == '20' and values[K.FAULT_FEEDBACK_DROPPED] == 'true'
    sim.set_faults(Faults())
    assert sim.feedback().position == sim.position


def test_stalled_axis_stops_while_the_other_follows_and_resumes_on_reset():
    sim, command = moving_sim()
    sim.set_faults(Faults(stalled_axis=1))
    stalled_at = sim.position[1]
    before = sim.following_error[1]
    run(sim, 0.3, command)
    assert sim.position[1] == stalled_at and sim.velocity[1] == 0.0
    assert sim.feedback().position[1] == stalled_at  # the feedback tells the truth
    # Reference moved on by 0.05 m/s * 0.3 s.
    assert sim.following_error[1] == pytest.approx(before + 0.05 * 0.3, abs=1e-9)
    assert abs(sim.following_error[0]) < 1e-3  # the other slider still follows
    status = sim.status()
    values = dict(status.values)
    assert status.level == ERROR and 'stalled_joint:rho2' in status.message
    assert values[K.joint(K.JOINT_STALLED, 'rho2')] == 'true'
    assert values[K.joint(K.JOINT_STALLED, 'rho1')] == 'false'
    assert values[K.FAULT_STALLED_JOINT] == 'rho2'
    sim.clear_faults()
    run(sim, 1.0, command)
    assert abs(sim.following_error[1]) < 1e-3


def test_feedback_delay_reports_old_values_at_the_current_time():
    delay = 0.05
    sim, command = moving_sim(integration_step=5.0e-4)
    history = {}
    for t, x, v in run(sim, 0.2, command):
        history[round(t, 9)] = (x, v)
    sim.set_faults(Faults(feedback_delay=delay))
    sample = sim.feedback()
    assert sample.time == pytest.approx(sim.time)
    assert sample.position == history[round(sim.time - delay, 9)][0]
    assert sample.velocity == history[round(sim.time - delay, 9)][1]
    # About delay * ramp rate behind the true slider.
    assert sim.position[0] - sample.position[0] == pytest.approx(0.1 * delay, rel=1e-3)
    sim.clear_faults()
    assert sim.feedback().position == sim.position


def test_a_fraction_of_feedback_is_dropped_reproducibly():
    fraction, n = 0.3, 5000

    def pattern(seed):
        sim = make(random_seed=seed)
        sim.set_faults(Faults(drop_fraction=fraction))
        return [sim.feedback() is None for _ in range(n)], sim

    drops, sim = pattern(3)
    rate = sum(drops) / n
    assert rate == pytest.approx(fraction, abs=5 * math.sqrt(fraction * (1 - fraction) / n))
    assert pattern(3)[0] == drops
    values = dict(sim.status().values)
    assert int(values[K.SAMPLES_DROPPED]) + int(values[K.SAMPLES_SENT]) == n
    sim.clear_faults()
    assert all(sim.feedback() is not None for _ in range(1000))


def test_faults_validate_and_list_themselves():
    with pytest.raises(SimAxesError) as info:
        Faults(feedback_delay=2.0)
    assert info.value.field == 'feedback_delay' and '[0, 1]' in str(info.value)
    with pytest.raises(SimAxesError):
        Faults(drop_fraction=-0.1)
    with pytest.raises(SimAxesError):
        Faults(stalled_axis=3)  # 0, 1 the sliders, 2 the Z slide
    with pytest.raises(SimAxesError):
        Faults(frozen_feedback=1)
    everything = Faults(True, True, 0, 0.1, 0.5)
    assert everything.active() == ['frozen_feedback', 'feedback_dropped', 'stalled_joint:rho1',
                                   'feedback_delay', 'drop_fraction']
    assert Faults().active() == []


# ------------------------------------------------------------- command pacing
def test_pacer_applies_a_stamped_command_at_its_stamp_within_bounds():
    pacer, timeout = CommandPacer(1.0e-3), 0.1
    # Unstamped: on receipt.
    assert pacer.command_times(None, 5.0, 5.0, timeout) == (5.0, None, 0.0)
    # Stamped 30 ms ago: at its stamp.
    due, stamp, lead = pacer.command_times(4.97, 5.0, 5.0, timeout)
    assert (due, stamp) == (4.97, 4.97) and lead == pytest.approx(-0.03)
    # Older than the timeout while the model is current: no further back than that.
    assert pacer.command_times(4.5, 5.0, 5.0, timeout)[0] == pytest.approx(5.0 - timeout)
    # The model is further back (this process stalled): replayed at the stamp,
    # but never more than MAX_REPLAY ago.
    assert pacer.command_times(4.7, 5.0, 4.6, timeout)[0] == 4.7
    assert pacer.command_times(4.0, 5.0, 4.0, timeout)[0] == pytest.approx(5.0 - MAX_REPLAY)
    # Ahead of this clock: on receipt, and the lead is kept.
    due, _, lead = pacer.command_times(5.05, 5.0, 5.0, timeout)
    assert due == 5.0 and lead == pytest.approx(0.05) and lead > CLOCK_TOLERANCE
    assert pacer.command_lead_max == pytest.approx(0.05)


def test_pacer_waits_for_commands_while_they_flow():
    period, timeout = 1.0e-3, 0.1
    pacer = CommandPacer(period)
    assert pacer.tick(1.0, timeout) == (1.0, 0.0)  # no command yet: with the clock
    pacer.command_applied(1.0)
    assert pacer.tick(1.001, timeout) == (1.001, 0.0)
    # A stall of this process: the model waits one tick past the latest command.
    horizon, late = pacer.tick(1.201, timeout)
    assert horizon == pytest.approx(1.0 + period)
    assert late == pytest.approx(0.2 - period) and pacer.tick_late_max == late
    # The stall counts as one period: commands still flow after it.
    assert pacer.tick(1.202, timeout)[0] == pytest.approx(1.0 + period)
    # Once none has come for command_timeout, the model runs on with the clock.
    t = 1.202
    while t < 1.4:
        t += period
        horizon, _ = pacer.tick(t, timeout)
    assert horizon == t


# ------------------------------------------------------------ parameter table
def test_configuration_from_node_parameters():
    config = DriveConfig.from_parameters(DRHO, {'drive_model': 'first_order', 'ideal': True,
                                                'drive_max_velocity': [0.5, 0.6],
                                                'bandwidth': 50, 'rate': 500.0})
    assert config.model == 'ideal' and config.max_velocity == (0.5, 0.6)
    assert config.bandwidth == 50.0 and isinstance(config.bandwidth, float)
    assert DriveConfig.from_parameters(DRHO, {}) == DriveConfig(joint_range=DRHO)
    # Defaults come from the table's rows.
    assert DriveConfig(joint_range=DRHO).command_timeout == PARAMETERS['command_timeout'].default
    faults = Faults.from_parameters({'fault_stalled_joint': 'rho2', 'fault_feedback_delay': 0.1},
                                    ('rho1', 'rho2'))
    assert faults == Faults(stalled_axis=1, feedback_delay=0.1)
    assert Faults.from_parameters({spec.name: spec.default for spec in FAULT_PARAMETERS}) \
        == Faults()
    with pytest.raises(SimAxesError) as info:
        Faults.from_parameters({'fault_stalled_joint': 'rho3'})
    assert info.value.name == 'fault_stalled_joint' and 'rho1, rho2' in str(info.value)
    with pytest.raises(SimAxesError) as info:
        DriveConfig(joint_range=DRHO, max_velocity=(1.0, 200.0))
    assert info.value.name == 'drive_max_velocity' and '[1e-06, 100] m/s' in str(info.value)


def test_only_the_command_timeout_and_the_faults_change_at_runtime():
    runtime = {spec.name for spec in DRIVE_PARAMETERS if spec.runtime}
    assert runtime == {'command_timeout'} | {spec.name for spec in FAULT_PARAMETERS}
    assert all(spec.description for spec in DRIVE_PARAMETERS)
