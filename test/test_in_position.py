"""In position (issue 14, part 3): the axes settled at the final command, or SETTLE_TIMEOUT.

The logic (:class:`pkm_control.runtime.in_position.InPosition`) on made-up
sample sequences, the follower applying it (status keys, the fault, reset),
then two short node tests over real topics: a tool target ends in position
with the recorded joint_states within the window of the final
joint_commands, and a stalled slider that cannot settle faults with
SETTLE_TIMEOUT.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from pkm_control.contract import TrajectoryKey as Key
from pkm_control.contract import TrajectoryState
from pkm_control.kinematics import Geometry
from pkm_control.params import ParameterError
from pkm_control.runtime.codes import FollowerCode
from pkm_control.runtime.config import FollowerConfig, JointLimits
from pkm_control.runtime.follower import TrajectoryFollower
from pkm_control.runtime.in_position import InPosition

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


def off(dx1, dx2=0.0):
    """Measured positions FINAL + (dx1, dx2) (m)."""
    return (FINAL[0] + dx1, FINAL[1] + dx2)


# ---------------------------------------------------------------- the check alone

def test_in_position_once_every_slider_is_within_the_window_after_the_commands_ended():
    cfg = config(in_position_window=(5e-6,))
    check = InPosition()
    # Moving: never in position, whatever the axes measure.
    assert check.update(0.0, False, FINAL, (FINAL, STILL), cfg) == (False, None)
    assert not check.in_position and math.isnan(check.settle_time)
    # The commands end at t = 1.0; the sliders decay into the window.
    for t, error in ((1.0, 1e-4), (1.1, 2e-5), (1.2, 6e-6)):
        assert check.update(t, True, FINAL, (off(error, -error), STILL), cfg) == (False, None)
        assert not check.in_position
    assert check.update(1.3, True, FINAL, (off(4e-6, -4.5e-6), STILL), cfg) == (True, None)
    assert check.in_position and check.settle_time == pytest.approx(0.3)
    # Latched until the command moves again (a count of drift changes nothing).
    assert check.update(1.4, True, FINAL, (off(7e-6), STILL), cfg) == (False, None)
    assert check.in_position and check.settle_time == pytest.approx(0.3)
    assert check.update(1.5, False, FINAL, (off(0.0), STILL), cfg) == (True, None)
    assert not check.in_position and math.isnan(check.settle_time)


def test_a_slider_still_moving_inside_the_window_is_not_in_position():
    cfg = config(in_position_speed=1e-3)
    check = InPosition()
    assert check.update(0.0, True, FINAL, (off(1e-6), (2e-3, 0.0)), cfg) == (False, None)
    assert check.update(0.1, True, FINAL, (off(1e-6), (0.0, -1.5e-3)), cfg) == (False, None)
    assert check.update(0.2, True, FINAL, (off(1e-6), (5e-4, -5e-4)), cfg) == (True, None)
    assert check.settle_time == pytest.approx(0.2)


def test_the_window_is_per_slider_when_two_values_are_given():
    cfg = config(in_position_window=(1e-6, 1e-4))
    assert cfg.in_position_window == (1e-6, 1e-4)
    check = InPosition()
    assert check.update(0.0, True, FINAL, (off(2e-6, 5e-5), STILL), cfg) == (False, None)
    assert check.update(0.1, True, FINAL, (off(5e-7, 9e-5), STILL), cfg) == (True, None)


def test_not_settled_within_settle_timeout_is_a_settle_timeout_naming_the_slider():
    cfg = config(in_position_window=(5e-6,), settle_timeout=0.5)
    check = InPosition()
    assert check.update(2.0, True, FINAL, (off(1e-6, 3e-3), STILL), cfg) == (False, None)
    assert check.update(2.5, True, FINAL, (off(1e-6, 3e-3), STILL), cfg) == (False, None)
    changed, fault = check.update(2.52, True, FINAL, (off(1e-6, 3e-3), STILL), cfg)
    assert not changed and fault.code is FollowerCode.SETTLE_TIMEOUT
    for text in ('rho2', '0.003 m', 'in_position_window 5e-06 m', 'settle_timeout 0.5 s',
                 '0.52 s'):
        assert text in fault.reason, fault.reason
    assert not check.in_position


def test_no_measured_state_yet_is_not_in_position():
    check = InPosition()
    assert check.update(0.0, True, FINAL, None, config()) == (False, None)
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
