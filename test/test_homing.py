"""The homing gate (issue 14): drive-side homing, and motion refused until homed.

Unit tests of :mod:`pkm_control.runtime.drives.homing` through
:class:`SimAxes` (the unreferenced offset, the reference latched at the
switch edge, the jerk-limited profile judged by finite differences of the
true positions, commands ignored while homing, a failed homing), of the
follower's NOT_HOMED gate, and one node set over real topics that starts
unreferenced: a tool_target refused NOT_HOMED with nothing moving,
``sim_axes_node/home``, the reference checked against home_position, then
a tool_target accepted and reached.
"""

import numpy as np
import pytest

from pkm_control.contract import (DriveHomingState, DriveKey, IkDiagnosticsKey,
                                   TrajectoryState)
from pkm_control.outcome import CommonCode
from pkm_control.runtime.config import FollowerConfig, JointLimits
from pkm_control.runtime.drives import DriveCode, DriveConfig, HomingConfig, SimAxes
from pkm_control.runtime.drives.homing import not_homed_reason
from pkm_control.runtime.follower import TrajectoryFollower

DRHO = 0.8                     # m
RESOLUTION = 1.0e-7            # m, the encoder quantum
START = (0.38, 0.30)           # m: rho2 starts on the switch (below its edge)
SWITCH = 0.35                  # m
HOME = (0.40, 0.41)            # m
OFFSET = (0.0123, -0.0071)     # m
V, A, J = 0.05, 0.5, 5.0       # homing limits (m/s, m/s^2, m/s^3)
NAMES = ('rho1', 'rho2')


def _sim(model='second_order', **homing):
    config = DriveConfig(joint_range=DRHO, model=model, encoder_resolution=RESOLUTION)
    settings = dict(start_homed=False, unreferenced_offset=OFFSET, home_switch_position=SWITCH,
                    homing_velocity=V, homing_acceleration=A, homing_jerk=J)
    settings.update(homing)
    return SimAxes(config, START, homing=HomingConfig(DRHO, HOME, **settings))


def _run_homing(sim, limit=30.0):
    """Advance step by step until homing ends; true positions and feedback per step."""
    dt = sim.config.integration_step
    true, reported, homed = [sim.position], [sim.feedback().position], [sim.homing.homed]
    while sim.homing.active and sim.time < limit:
        sim.advance(sim.time + dt)
        true.append(sim.position)
        reported.append(sim.feedback().position)
        homed.append(sim.homing.homed)
    return np.array(true), np.array(reported), np.array(homed)


def test_offset_until_homed_then_the_true_position_from_the_switch_edge_on():
    sim = _sim()
    assert sim.homing.state is DriveHomingState.UNREFERENCED
    assert np.allclose(sim.feedback().position, np.add(START, OFFSET), atol=RESOLUTION)
    assert sim.home().ok
    true, reported, homed = _run_homing(sim)
    assert sim.homing.state is DriveHomingState.HOMED
    for axis in range(2):
        latch = int(np.argmax(homed[:, axis]))
        assert latch > 0
        # The edge was crossed in the latch step (true positions either side).
        before, after = true[latch - 1, axis], true[latch, axis]
        assert min(before, after) <= SWITCH <= max(before, after)
        # From the latch on, reported = true within the encoder resolution.
        assert np.abs(reported[latch:, axis] - true[latch:, axis]).max() <= RESOLUTION / 2 + 1e-12
        assert np.allclose(reported[:latch, axis] - true[:latch, axis], OFFSET[axis],
                           atol=RESOLUTION)
    sim.advance(sim.time + 0.5)  # the drive loop settles on home_position
    assert np.abs(np.subtract(sim.feedback().position, HOME)).max() <= RESOLUTION
    values = dict(sim.status().values)
    assert values[DriveKey.HOMING_STATE] == 'homed'
    assert values[DriveKey.joint(DriveKey.JOINT_HOMED, 'rho2')] == 'true'


def test_homing_profile_within_velocity_acceleration_and_jerk_limits():
    sim = _sim(model='ideal')  # position = the homing reference
    assert sim.home().ok
    true, _, _ = _run_homing(sim)
    dt = sim.config.integration_step
    velocity = np.diff(true, axis=0) / dt
    acceleration = np.diff(true, 2, axis=0) / dt ** 2
    jerk = np.diff(true, 3, axis=0) / dt ** 3
    assert np.abs(velocity).max() <= V * 1.001 + 1e-9
    assert np.abs(acceleration).max() <= A * 1.001 + 1e-6
    assert np.abs(jerk).max() <= J * 1.001 + 1e-3
    # rho1 searched down onto the switch, rho2 (on it) up off it; both end home.
    assert true[:, 0].min() < SWITCH < true[0, 0] and true[:, 1].max() > SWITCH
    assert np.allclose(true[-1], HOME, atol=1e-9)


def test_commands_ignored_while_homing_and_applied_after():
    sim = _sim(model='ideal')
    sim.set_command(np.add(START, OFFSET), velocities=(0.01, 0.0))
    sim.advance(0.002)
    assert sim.home().code is DriveCode.HOMING  # moving: homing starts at rest only
    assert sim.set_command(np.add(START, OFFSET)).ok  # drive coordinates: holds in place
    sim.advance(0.01)
    assert np.allclose(sim.position, START)
    assert sim.home().ok
    sim.advance(sim.time + 0.2)
    reference = sim.position
    verdict = sim.set_command((0.1, 0.1))
    assert verdict.code is DriveCode.HOMING
    assert sim.home().code is DriveCode.HOMING  # already homing
    sim.advance(sim.time + 0.002)
    assert abs(sim.position[0] - reference[0]) < 2 * V * 0.002  # still the homing profile
    assert dict(sim.status().values)[DriveKey.COMMANDS_IGNORED] == '1'
    _run_homing(sim)
    assert sim.set_command((0.42, 0.42), now=sim.time).ok
    sim.advance(sim.time + 0.01)
    assert np.allclose(sim.position, (0.42, 0.42))


def test_a_stalled_slider_ends_homing_in_fault_until_reset():
    sim = _sim(homing_timeout=0.5)
    sim.set_faults(sim.faults.__class__(stalled_axis=0))
    assert sim.home().ok
    _run_homing(sim)
    assert sim.homing.state is DriveHomingState.FAULT
    assert 'rho1' in sim.homing.reason and 'homing_timeout' in sim.homing.reason
    assert sim.status().level == 2
    assert sim.home().code is DriveCode.HOMING_FAILED
    sim.clear_faults()
    assert sim.homing.state is DriveHomingState.UNREFERENCED
    sim.advance(sim.time + 0.5)  # rho2 was searching: it comes to rest first
    assert sim.home().ok


def test_not_homed_reason_from_status_values():
    assert not_homed_reason({}, NAMES) is None  # no homing keys: no gate
    values = {DriveKey.HOMING_STATE: 'unreferenced', 'rho1_homed': 'false', 'rho2_homed': 'false'}
    assert not_homed_reason(values, NAMES) == (
        'joints rho1, rho2 are not homed (sim_axes_status homing_state unreferenced)')
    values.update({DriveKey.HOMING_STATE: 'homed', 'rho1_homed': 'true', 'rho2_homed': 'true'})
    assert not_homed_reason(values, NAMES) == ''


def test_follower_refuses_setpoints_and_tracks_the_measured_position_until_homed():
    limits = JointLimits((0.5, 0.5), (2.0, 2.0), (20.0, 20.0))
    follower = TrajectoryFollower(FollowerConfig(joint_range=DRHO, limits=limits))
    reason = 'joints rho1, rho2 are not homed (sim_axes_status homing_state unreferenced)'
    assert follower.set_referenced(0.0, reason).ok
    # Unreferenced positions may lie outside [0, Drho]: no range fault.
    follower.feedback(0.0, NAMES, (-0.004, 0.3), stamp=0.0)
    follower.tick(0.002)
    follower.feedback(0.004, NAMES, (-0.003, 0.31), stamp=0.004)  # 10 mm: no following fault
    command = follower.tick(0.006)
    assert follower.state is TrajectoryState.IDLE
    assert np.allclose(command.position, (-0.003, 0.31)) and not any(command.velocity)
    verdict = follower.submit(0.006, NAMES, [0.0, 1.0], [[0.1, 0.3], [0.2, 0.3]],
                              [[0.0, 0.0], [0.0, 0.0]])
    assert verdict.code is CommonCode.NOT_HOMED and 'rho1, rho2' in verdict.reason
    assert follower.setpoints_refused == 1
    follower.feedback(0.008, NAMES, (0.2, 0.3), stamp=0.008)  # the reference set
    assert follower.set_referenced(0.008, '').ok
    assert follower.state is TrajectoryState.IDLE
    assert np.allclose(follower.tick(0.010).position, (0.2, 0.3))
    assert follower.submit(0.010, NAMES, [0.0, 1.0], [[0.2, 0.3], [0.21, 0.3]],
                           [[0.0, 0.0], [0.0, 0.0]]).ok


# ---------------------------------------------------------------- over real topics
def test_motion_refused_before_homing_and_allowed_after(pkm_nodes):
    pytest.importorskip('rclpy')
    from diagnostic_msgs.msg import DiagnosticArray
    from std_srvs.srv import Trigger

    from pkm_control import kinematics
    from pkm_control.contract import Service, Topic
    from pkm_control.machine import preset_machine
    from pkm_control.tools.testing import wait_for
    from pkm_control.tools.testing.recorders import Recording

    machine = preset_machine('orthoglide')
    centre = np.asarray(machine.work_area.center, dtype=float)
    start, _ = kinematics.inverse_kinematics(machine.geometry, centre)
    # The sliders near the centre's configuration, the Z slide at 0 (its
    # switch is near the top of the stroke: it homes upward, then comes back).
    home = [float(start[0]) + 0.002, float(start[1]) - 0.002, 0.0]
    nodes = pkm_nodes('orthoglide', wait=False, parameters={'sim_axes_node': {
        'start_homed': False, 'home_switch_position': float(min(start)) - 0.005,
        'home_position': home, 'homing_velocity': 0.05}})
    client = nodes.client
    recording = Recording(client).wait_streaming(timeout=60.0)
    ik_talks = client.recorder(DiagnosticArray, Topic.DIAGNOSTICS, 10)

    def ik_gated():  # ik_node has heard the drives (1 Hz diagnostics) and has feedback
        values = [{kv.key: kv.value for kv in s.values} for m in list(ik_talks)[-2:]
                  for s in m.status if s.name == 'ik_node']
        return any(v.get(IkDiagnosticsKey.NOT_HOMED, '').startswith('joints rho1, rho2')
                   and v.get(IkDiagnosticsKey.FEEDBACK_AGE) != 'nan' for v in values)
    nodes.wait(ik_gated, 60.0, 'ik_node gated by the unreferenced drives')
    marks = recording.marks()
    verdict = nodes.send_target(0.5, 0.5)  # the work area's centre, workpiece frame
    assert not verdict.accepted and verdict.code == CommonCode.NOT_HOMED.value, verdict
    assert 'rho1, rho2, z are not homed' in verdict.message and Service.SIM_AXES_HOME in \
        verdict.message
    # Nothing moves: the commands from before the request to 0.1 s of them
    # after (a host stall once left none between the mark and the verdict).
    def commands():
        return recording.joint_commands.samples(marks['joint_commands']).positions
    assert wait_for(lambda: len(commands()) >= 50, 10.0), len(commands())
    assert np.ptp(commands(), axis=0).max() <= 2 * RESOLUTION

    answer = client.call(Trigger, Service.SIM_AXES_HOME)
    assert answer.success, answer.message
    nodes.wait(lambda: recording.sim_axes_status.last().get(DriveKey.HOMING_STATE) == 'homed',
               30.0, 'homed')
    nodes.wait_ready()  # ik_node publishes tool_state once homed
    # Homed: the slider within one quantum of home_position, and its reading
    # rounded to the quantum (half of one more).
    assert wait_for(lambda: np.abs(recording.joint_states.latest() - home).max()
                    <= 1.5 * RESOLUTION, 5.0), (recording.joint_states.latest(), home)
    target = nodes.tool_position() + [0.005, 0.003, 0.001]  # workpiece frame, z too
    run = nodes.run_path([target], recording=recording)
    assert run.done, str(run)
    reached = nodes.tool_position()  # the audit's direct kinematics of joint_states
    assert np.abs(reached - target).max() <= 1e-5, (reached, target)
