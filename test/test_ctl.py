"""pkm-ctl, the operator's commands, as a process against a node set over DDS.

Each command runs as its own process (as an operator runs it) and is
judged by what the nodes then report or do, not by pkm-ctl's own words
alone: the drives' homing state and joint_states, the trajectory node's
parameter and state.
"""

import os
import subprocess
import sys

import numpy as np

from pkm_control import kinematics
from pkm_control.contract import DriveKey, TrajectoryKey
from pkm_control.machine import preset_machine

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
RESOLUTION = 1e-7  # m: homed means within this of home_position (runtime/drives/homing.py)


def pkm_ctl(*args, timeout=60.0):
    env = dict(os.environ, PYTHONUNBUFFERED='1')
    env['PYTHONPATH'] = REPO + os.pathsep + env.get('PYTHONPATH', '')
    return subprocess.run([sys.executable, '-m', 'pkm_control.tools.ctl', *args], env=env,
                          cwd=REPO, capture_output=True, text=True, timeout=timeout)


def test_an_operator_homes_overrides_holds_and_resets_with_pkm_ctl(pkm_nodes):
    machine = preset_machine('orthoglide')
    start, _ = kinematics.inverse_kinematics(machine.geometry,
                                             np.asarray(machine.work_area.center, dtype=float))
    home = [float(start[0]) - 0.003, float(start[1]) + 0.002, 0.0]  # the Z slide at 0
    nodes = pkm_nodes('orthoglide', wait=False, parameters={'sim_axes_node': {
        'start_homed': False, 'home_switch_position': float(min(start)) - 0.005,
        'home_position': home, 'homing_velocity': 0.05}})
    recording = nodes.record()
    # The set is up (not yet homed, so not waited for by the factory): the
    # drives publish their status; a status asked for before that says
    # "no status", as it should.
    nodes.wait(lambda: recording.sim_axes_status.last() and recording.trajectory_status.last(),
               15.0, 'sim_axes_status and trajectory_status')

    status = pkm_ctl('status')
    assert status.returncode == 0, status.stderr
    assert 'drives: unreferenced' in status.stdout, status.stdout

    homed = pkm_ctl('home')
    assert homed.returncode == 0, homed.stdout + homed.stderr
    assert 'home: homed' in homed.stdout
    assert recording.sim_axes_status.last().get(DriveKey.HOMING_STATE) == 'homed'
    # Within one quantum of home_position, read to the quantum (half of one more).
    assert np.abs(recording.joint_states.latest() - home).max() <= 1.5 * RESOLUTION

    def override():
        return nodes.client.get_parameters('trajectory_node', ['feed_override'])['feed_override']
    assert pkm_ctl('override', '50').returncode == 0
    assert override() == 0.5
    beyond = pkm_ctl('override', '151')
    assert beyond.returncode == 2 and '[0, 150] %' in beyond.stderr, beyond.stderr
    assert override() == 0.5

    # At rest there is nothing to hold: the node refuses and says why.
    hold = pkm_ctl('hold')
    assert hold.returncode == 3 and 'hold: refused:' in hold.stdout, hold.stdout
    assert pkm_ctl('stop').returncode == 0
    nodes.wait(lambda: recording.trajectory_status.last().get(TrajectoryKey.STATE) == 'holding',
               5.0, 'holding after stop')
    assert pkm_ctl('reset').returncode == 0
    nodes.wait(lambda: recording.trajectory_status.last().get(TrajectoryKey.STATE) == 'idle',
               5.0, 'idle after reset')


def test_without_a_node_set_pkm_ctl_says_so_and_times_out():
    result = pkm_ctl('--namespace', 'nobody_here', '--timeout', '0.5', 'resume')
    assert result.returncode == 5, result.stdout + result.stderr
    assert '/nobody_here/trajectory_node/resume is not available' in result.stderr
