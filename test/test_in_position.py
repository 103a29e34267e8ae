"""In position (issue 14, part 3): the axes settled at the final command, or SETTLE_TIMEOUT.

The logic (:class:`pkm_control.runtime.in_position.InPosition`) on made-up
sample sequences, the follower applying it (status keys, the fault, reset),
then two short node tests over real topics: a tool target ends in position
with the recorded joint_states within the window of the final
joint_commands, and a stalled slider that cannot settle faults with
SETTLE_TIMEOUT.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import time

import numpy as np
import pytest

from pkm_control.contract import TrajectoryKey as Key
from pkm_control.contract import TrajectoryState
from pkm_control.kinematics import Geometry
from pkm_control.params import ParameterError
from pkm_control.runtime.codes import FollowerCode
from pkm_control.runtime.cycles import Command
from pkm_control.runtime.config import FollowerConfig, JointLimits
from pkm_control.runtime.follower import TrajectoryFollower
from pkm_control.runtime.in_position import InPosition

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
GEOMETRY = Geometry(math.pi / 4, 3 * math.pi / 4, 10 / math.sqrt(26) * 1.06, 1.06,
                    4 / math.sqrt(13) * 1.06)
LIMITS = JointLimits((0.5, 0.4), (2.0, 1.5), (20.0, 15.0))
NAMES = ('rho1', 'rho2')
PERIOD = 0.002
START = (0.5, 0.6)
FINAL = (0.5, 0.6)   # the command at rest in the InPosition tests (m)
STILL = (0.0, 0.0)


def config(**overrides):
    values = dict(joint_range=GEOMETRY.joint_range, limits=LIMITS, control_period=PERIOD,
                  joint_names=NAMES, geometry=GEOMETRY)
    values.update(overrides)
    return FollowerConfig(**values)


def at(t):
    """A tick's commands: one cycle at follower time t (s), at rest at FINAL."""
    return [Command(int(round(t / PERIOD)), t, FINAL, STILL, STILL)]


def off(dx1, dx2=0.0):
    """Measured positions FINAL + (dx1, dx2) (m)."""
    return (FINAL[0] + dx1, FINAL[1] + dx2)


# ---------------------------------------------------------------- the check alone

def test_in_position_once_every_slider_is_within_the_window_after_the_commands_ended():
    cfg = config(in_position_window=(5e-6,))
    check = InPosition()
    # Moving: never in position, whatever the axes measure.
    assert check.update(at(0.0), False, (FINAL, STILL), 0.0, cfg) == (False, None)
    assert not check.in_position and math.isnan(check.settle_time)
    # The commands end at t = 1.0; the sliders decay into the window.
    for t, error in ((1.0, 1e-4), (1.1, 2e-5), (1.2, 6e-6)):
        assert check.update(at(t), True, (off(error, -error), STILL), t, cfg) == (False, None)
        assert not check.in_position
    assert check.update(at(1.3), True, (off(4e-6, -4.5e-6), STILL), 1.3, cfg) == (True, None)
    assert check.in_position and check.settle_time == pytest.approx(0.3)
    # Latched until the command moves again (a count of drift changes nothing).
    assert check.update(at(1.4), True, (off(7e-6), STILL), 1.4, cfg) == (False, None)
    assert check.in_position and check.settle_time == pytest.approx(0.3)
    assert check.update(at(1.5), False, (off(0.0), STILL), 1.5, cfg) == (True, None)
    assert not check.in_position and math.isnan(check.settle_time)


def test_a_slider_still_moving_inside_the_window_is_not_in_position():
    cfg = config(in_position_speed=1e-3)
    check = InPosition()
    assert check.update(at(0.0), True, (off(1e-6), (2e-3, 0.0)), 0.0, cfg) == (False, None)
    assert check.update(at(0.1), True, (off(1e-6), (0.0, -1.5e-3)), 0.1, cfg) == (False, None)
    assert check.update(at(0.2), True, (off(1e-6), (5e-4, -5e-4)), 0.2, cfg) == (True, None)
    assert check.settle_time == pytest.approx(0.2)


def test_the_window_is_per_slider_when_two_values_are_given():
    cfg = config(in_position_window=(1e-6, 1e-4))
    assert cfg.in_position_window == (1e-6, 1e-4)
    check = InPosition()
    assert check.update(at(0.0), True, (off(2e-6, 5e-5), STILL), 0.0, cfg) == (False, None)
    assert check.update(at(0.1), True, (off(5e-7, 9e-5), STILL), 0.1, cfg) == (True, None)


def test_not_settled_within_settle_timeout_is_a_settle_timeout_naming_the_slider():
    cfg = config(in_position_window=(5e-6,), settle_timeout=0.5)
    check = InPosition()
    assert check.update(at(2.0), True, (off(1e-6, 3e-3), STILL), 2.0, cfg) == (False, None)
    assert check.update(at(2.5), True, (off(1e-6, 3e-3), STILL), 2.5, cfg) == (False, None)
    changed, fault = check.update(at(2.52), True, (off(1e-6, 3e-3), STILL), 2.52, cfg)
    assert not changed and fault.code is FollowerCode.SETTLE_TIMEOUT
    for text in ('rho2', '0.003 m', 'in_position_window 5e-06 m', 'settle_timeout 0.5 s',
                 '0.52 s'):
        assert text in fault.reason, fault.reason
    assert not check.in_position


def test_settle_time_runs_from_the_first_command_at_rest_to_the_stamp_of_the_sample():
    cfg = config()
    check = InPosition()
    # A late tick: two cycles still moving, then three at rest (from t = 1.004).
    moving = [Command(k, 0.002 * k, off(-1e-5 * (502 - k)), (0.01, 0.0), (-1.0, 0.0))
              for k in (500, 501)]
    commands = moving + [Command(k, 0.002 * k, FINAL, STILL, STILL) for k in (502, 503, 504)]
    assert check.update(commands, True, (off(2e-5), STILL), 1.006, cfg) == (False, None)
    assert check.ended_at == pytest.approx(1.004)
    # Found in position by a sample stamped 1.05 s, received on a later tick.
    assert check.update(at(1.06), True, (off(1e-6), STILL), 1.05, cfg) == (True, None)
    assert check.settle_time == pytest.approx(0.046)
    # A sample measured before the end that is in position already: 0.
    check = InPosition()
    assert check.update(at(2.0), True, (off(1e-6), STILL), 1.998, cfg) == (True, None)
    assert check.settle_time == 0.0


def test_no_measured_state_yet_is_not_in_position():
    check = InPosition()
    assert check.update(at(0.0), True, None, 0.0, config()) == (False, None)
    assert not check.in_position


def test_the_parameters_are_checked_against_their_rows():
    assert config().in_position_window == (5e-6, 5e-6)
    with pytest.raises(ParameterError, match='in_position_window.*1 value'):
        config(in_position_window=(1e-6, 1e-6, 1e-6))
    with pytest.raises(ParameterError, match='in_position_window'):
        config(in_position_window=(0.5,))
    with pytest.raises(ParameterError, match='settle_timeout'):
        config(settle_timeout=0.0)
    with pytest.raises(ParameterError, match='in_position_speed'):
        config(in_position_speed=-1.0)


# ---------------------------------------------------------------- in the follower

class LaggingAxes:
    """The follower on a fixed clock, its axes a first-order lag (tau s) behind the command.

    ``stalled`` is the index of a slider that does not move at all, or None.
    """

    def __init__(self, follower, tau=0.01, stalled=None):
        self.follower, self.tau, self.stalled = follower, tau, stalled
        self.now = 0.0
        self.position = np.array(START)
        self.velocity = np.zeros(2)
        assert follower.feedback(self.now, NAMES, START, STILL, stamp=self.now).ok
        self.step()

    def step(self):
        self.now += PERIOD
        command = self.follower.tick(self.now)
        if command is not None:
            target = np.array(command.position)
            new = target + (self.position - target) * math.exp(-PERIOD / self.tau)
            if self.stalled is not None:
                new[self.stalled] = self.position[self.stalled]
            self.velocity = (new - self.position) / PERIOD
            self.position = new
        self.follower.feedback(self.now, NAMES, tuple(self.position), tuple(self.velocity),
                               stamp=self.now)

    def run(self, until, limit=10.0):
        end = self.now + limit
        while self.now < end:
            self.step()
            if until():
                return self.now
        raise AssertionError(f'not within {limit} s')


def status(follower, now):
    return dict(follower.status(now).values)


def move(axes, delta=0.004, duration=0.3):
    """A quintic setpoint from START to START + delta on slider 1 (m), at rest at both ends."""
    end = (START[0] + delta, START[1])
    verdict = axes.follower.submit(axes.now, NAMES, [0.0, duration], [START, end],
                                   [STILL, STILL], accelerations=[STILL, STILL])
    assert verdict.ok, verdict
    return end


def test_the_follower_reports_in_position_and_the_settle_time_after_a_motion():
    follower = TrajectoryFollower(config())
    axes = LaggingAxes(follower, tau=0.02)
    # At start-up the command is seeded where the axes are: in position.
    axes.run(lambda: follower.settle.in_position, limit=0.1)
    end = move(axes)
    follower.take_changed()
    axes.step()
    assert status(follower, axes.now)[Key.IN_POSITION] == 'false'
    assert follower.take_changed()
    axes.run(lambda: follower.state is TrajectoryState.IDLE)
    ended = axes.now
    values = status(follower, axes.now)
    assert values[Key.IN_POSITION] == 'false' and values[Key.SETTLE_TIME] == 'nan'
    follower.take_changed()
    settled = axes.run(lambda: follower.settle.in_position, limit=1.0)
    assert follower.take_changed()  # published on the change
    values = status(follower, axes.now)
    assert values[Key.IN_POSITION] == 'true'
    # The lag left at the end of the commands takes a while to decay.
    assert float(values[Key.SETTLE_TIME]) == pytest.approx(settled - ended, abs=PERIOD)
    assert float(values[Key.SETTLE_TIME]) > 10 * PERIOD
    assert abs(axes.position[0] - end[0]) <= 5e-6
    assert abs(axes.velocity[0]) <= 1e-3


def test_a_slider_that_cannot_settle_faults_with_settle_timeout_and_reset_recovers():
    follower = TrajectoryFollower(config(settle_timeout=0.2))
    axes = LaggingAxes(follower, stalled=0)
    move(axes)
    axes.run(lambda: follower.state is TrajectoryState.IDLE)
    ended = axes.now
    axes.run(lambda: follower.state is TrajectoryState.FAULT, limit=1.0)
    assert axes.now - ended == pytest.approx(0.2, abs=2 * PERIOD)
    assert follower.fault_code is FollowerCode.SETTLE_TIMEOUT
    assert 'rho1' in follower.last_fault and '0.004 m' in follower.last_fault
    values = status(follower, axes.now)
    assert values[Key.FAULT_CODE] == 'SETTLE_TIMEOUT' and values[Key.IN_POSITION] == 'false'
    # The reset starts again from where the axes are: in position at once.
    assert follower.reset(axes.now).ok
    axes.stalled = None
    axes.run(lambda: follower.settle.in_position, limit=0.1)
    assert follower.state is TrajectoryState.IDLE
    assert follower.settle.settle_time <= 2 * PERIOD


def test_in_position_is_false_while_paused_on_the_path():
    follower = TrajectoryFollower(config())
    axes = LaggingAxes(follower)
    move(axes, delta=0.05, duration=1.0)
    axes.run(lambda: follower.progress > 0.3)
    assert follower.hold(axes.now).ok
    axes.run(lambda: follower.state is TrajectoryState.PAUSED)
    for _ in range(100):
        axes.step()
        assert not follower.settle.in_position
    assert follower.resume(axes.now).ok
    axes.run(lambda: follower.settle.in_position, limit=3.0)


# ---------------------------------------------------------------- over real topics

WINDOW = 5e-6          # m, in_position_window's default
TARGET_STEP = 0.004    # m in x from where the tool is: a short move
STALL_TIMEOUT = 0.4    # s, settle_timeout of the stalled-slider test


def after_the_motion(recording, since, predicate):
    """A function returning the first trajectory_status values that ``predicate`` accepts.

    Only statuses from index ``since`` on, after one that says moving; None if none yet.
    """
    def find():
        moved = False
        for values in recording.trajectory_status.values(since):
            moved = moved or values.get(Key.STATE) == TrajectoryState.MOVING
            if moved and predicate(values):
                return values
        return None
    return find


def test_a_tool_target_ends_in_position_within_the_window_of_the_final_command(pkm_nodes,
                                                                             tmp_path):
    cell = pkm_nodes('orthoglide')
    recording = cell.record()
    start = cell.tool_position()
    since = recording.trajectory_status.mark()
    assert cell.send_target(start[0] + TARGET_STEP, start[1]).accepted
    settled = after_the_motion(recording, since, lambda v: v.get(Key.IN_POSITION) is True)
    cell.wait(lambda: settled() is not None, 10.0, 'trajectory_status in_position true')
    values = settled()
    assert values[Key.STATE] == TrajectoryState.IDLE
    time.sleep(0.3)  # the axes measured after that moment
    commands = recording.joint_commands.samples()
    final = commands.positions[-1]
    moving = np.flatnonzero(np.any(commands.positions != final, axis=1))
    assert len(moving) > 10, 'the motion is not in the recording'
    # The node's moment of in position: the first command at rest (its
    # stamp) plus settle_time, which is the stamp of the sample it judged.
    claim = commands.stamps[moving[-1] + 1] + values[Key.SETTLE_TIME]
    # 50 measurements after that moment (a loaded host delays this recorder).
    cell.wait(lambda: (recording.joint_states.samples().stamps >= claim - 1e-6).sum() > 50,
              10.0, '50 joint_states after the moment of in position')
    states = recording.joint_states.samples()
    after = states.stamps >= claim - 1e-6
    error = np.abs(states.positions[after] - final).max(axis=1)
    assert error.max() <= WINDOW, f'{error.max() * 1e6:.2f} um from the final command'

    # pkm-send reads the final position once in position, and says how long that took.
    here = cell.tool_position()
    program = tmp_path / 'short.csv'
    program.write_text(f'{here[0]:.6f}, {here[1]:.6f}\n{here[0] - TARGET_STEP:.6f}, '
                       f'{here[1]:.6f}\n')
    proc = subprocess.run([sys.executable, '-m', 'pkm_control.tools.send', str(program),
                           '--json', '--quiet'], capture_output=True, text=True, timeout=60,
                          env=dict(os.environ, PYTHONPATH=REPO + os.pathsep
                                   + os.environ.get('PYTHONPATH', '')))
    assert proc.returncode == 0, proc.stderr
    summary = json.loads(proc.stdout.strip().splitlines()[-1])['summary']
    assert summary['at_rest'] is True
    assert 0.0 <= summary['settle_time'] < 1.0  # settle_timeout
    assert summary['settling_time'] == summary['settle_time']


def test_a_stalled_slider_that_cannot_settle_faults_with_settle_timeout(pkm_nodes):
    # A stall (not a feedback fault): the slider stays where it was, a few
    # mm from the final command, under max_following_error (10 mm): only
    # the settle timeout sees it.
    cell = pkm_nodes('orthoglide', faults={'fault_stalled_joint': 'rho1'},
                     parameters={'trajectory_node': {'settle_timeout': STALL_TIMEOUT}})
    recording = cell.record()
    start = cell.tool_position()
    since = recording.trajectory_status.mark()
    assert cell.send_target(start[0] + TARGET_STEP, start[1]).accepted
    faulted = after_the_motion(recording, since,
                               lambda v: v.get(Key.STATE) == TrajectoryState.FAULT)
    cell.wait(lambda: faulted() is not None, 10.0, 'trajectory_status fault')
    values = faulted()
    assert values[Key.FAULT_CODE] == 'SETTLE_TIMEOUT', values[Key.LAST_FAULT]
    assert values[Key.IN_POSITION] is False
    for text in ('rho1', 'in_position_window 5e-06 m', f'settle_timeout {STALL_TIMEOUT:g} s'):
        assert text in values[Key.LAST_FAULT], values[Key.LAST_FAULT]
    # It went idle (the commands ended) before the fault: no following error.
    states = [v.get(Key.STATE) for v in recording.trajectory_status.values(since)]
    assert TrajectoryState.IDLE in states[states.index(TrajectoryState.MOVING):]
    # Once the slider is free again, ~/reset recovers: idle and in position.
    assert cell.reset_faults().success
    assert cell.reset().success
    cell.wait(lambda: recording.trajectory_status.last().get(Key.IN_POSITION) is True, 5.0,
              'in_position after ~/reset')
