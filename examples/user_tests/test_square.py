"""An integration test of your own tool path on the simulated axes: copy it and adapt it.

Run it with (the pytest plugin comes with pkm_control, ``pip install -e '.[test]'``):

    .venv/bin/python -m pytest examples/user_tests/test_square.py

The ``pkm_node_set`` fixture starts sim_axes_node, trajectory_node and
ik_node for the machine of the ``pkm_machine`` marker (a preset, or your own
parameter file: ``@pytest.mark.pkm_machine('my_machine.yaml')``) in a ROS
domain of this run, waits until every node talks, and stops them after the
test, also when it fails (their output is then in the report).  The audit
computes from the recorded joints what a part's tolerance is about.
"""

import pytest

from pkm_control.contract import TrajectoryState
from pkm_control.tools.testing import audit_motion

# A 200 mm square in the workpiece frame (m), closed, and its feed (m/s).
SQUARE = [(0.4, 0.4), (0.6, 0.4), (0.6, 0.6), (0.4, 0.6), (0.4, 0.4)]
FEED = 0.2

# The part's tolerances (m).  Contour error: distance of the measured tool
# point (direct kinematics of joint_states) to the programmed polyline.
CONTOUR_TOLERANCE = 0.5e-3
FINAL_POSITION_TOLERANCE = 1e-5
FOLLOWING_ERROR_LIMIT = 1e-3
LAMBDA_BOUNDS = (1.0 / 3.0, 3.0)      # velocity amplification the design keeps


@pytest.mark.pkm_machine('orthoglide', drives='modelled')
def test_my_square_is_cut_within_tolerance(pkm_node_set):
    recording = pkm_node_set.record()
    run = pkm_node_set.run_path(SQUARE, feed=FEED, recording=recording)
    assert run.done, run

    audit = audit_motion(pkm_node_set.machine, run.polyline,
                         recording.joint_states.samples(run.marks['joint_states']),
                         recording.joint_commands.samples(run.marks['joint_commands']))
    report = audit.describe()
    assert audit.contour_error_max < CONTOUR_TOLERANCE, report
    assert audit.following_error_max < FOLLOWING_ERROR_LIMIT, report
    assert audit.final_position_error < FINAL_POSITION_TOLERANCE, report
    assert LAMBDA_BOUNDS[0] <= audit.lambda_min <= audit.lambda_max <= LAMBDA_BOUNDS[1], report
    # The commanded slider velocity stays within the machine's limit (config/common.yaml).
    assert max(audit.velocity_max) <= 0.5 * 1.001, report
    assert pkm_node_set.trajectory_status.last()['state'] == TrajectoryState.IDLE
