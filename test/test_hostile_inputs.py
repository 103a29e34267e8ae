"""Hostile inputs: a subset of the pkm-campaign over DDS, and the size checks and fixes it needed.

The node-set tests share ONE node set (module scope) and run a
representative case of each group through
:class:`pkm_control.tools.campaign.runner.Campaign`, which judges from
outside: a refusal with a code and a reason on guard_status or
trajectory_status, every node alive and answering a parameter get, the
sliders still within the encoder noise.  Among them the regressions: a
tool_target at (1e300, 1e300) (it ended ik_node: 'negative dimensions are
not allowed'), strut_length 1e300 (OverflowError in the parameter check
ended ik_node), a 200 000-knot setpoint (it held trajectory_node's
control loop for half a second while rclpy read it, then was followed),
a setpoint 1e9 s long (followed), and a burst of NaN targets (answers
lost past guard_status' depth of 10).  Foreign messages on the topics the
nodes read from each other (joint_states, trajectory_status,
sim_axes_status) must leave every node alive, the sliders still, and a
target admitted after them.
The unit tests check the CDR size readers against rclpy's serialiser and
the refusals without ROS traffic.
"""

import math
import types

import numpy as np
import pytest

from pkm_control.outcome import CommonCode
from pkm_control.tools.campaign import cases as campaign_cases
from pkm_control.tools.campaign import messages as m
from pkm_control.tools.campaign.runner import Case


# ------------------------------------------------------------ unit tests
@pytest.mark.parametrize('frame', ['', 'a', 'abcd', 'workpiece'])
@pytest.mark.parametrize('count', [0, 1, 2, 5])
def test_path_cdr_and_pose_count_match_rclpy(frame, count):
    from nav_msgs.msg import Path
    from rclpy.serialization import deserialize_message, serialize_message

    from pkm_control.ros.ik_messages import path_pose_count
    points = np.random.default_rng(count).random((count, 3))
    data = m.path_cdr(points, frame)
    reference = serialize_message(m.path(points, frame, [''] * count))
    assert len(data) == len(reference)  # same layout; padding bytes may differ
    msg = deserialize_message(data, Path)
    assert msg.header.frame_id == frame
    got = np.array([[p.pose.position.x, p.pose.position.y, p.pose.position.z]
                    for p in msg.poses]).reshape(-1, 3)
    assert np.array_equal(got, points)
    assert path_pose_count(data) == path_pose_count(reference) == count


@pytest.mark.parametrize('names', [[], ['rho1'], ['rho1', 'rho2', 'z'], ['x' * 7, 'ab']])
@pytest.mark.parametrize('count', [0, 1, 3])
def test_knot_count_matches_rclpy(names, count):
    from rclpy.serialization import serialize_message

    from pkm_control.ros.setpoint_intake import knot_count, oversize
    data = serialize_message(m.setpoints(names, range(count), [[0.0] * len(names)] * count))
    assert knot_count(data) == count
    assert oversize(data, count) is None
    if count:
        assert oversize(data, count - 1).code == CommonCode.TOO_LARGE
    assert knot_count(data[:len(data) // 2]) in (None, count)  # truncated: never an error


def test_the_setpoint_reader_gives_what_rclpy_deserialises():
    # trajectory_node reads joint_setpoints as numpy views of the CDR bytes
    # (ros/setpoint_intake.read_setpoint); where it reads a message, it must
    # give exactly what rclpy's deserialisation gives, and where the layout
    # is not one it reads (points of different lengths) say None, never raise.
    from builtin_interfaces.msg import Duration, Time
    from rclpy.serialization import deserialize_message, serialize_message
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

    from pkm_control.ros.setpoint_intake import read_setpoint, setpoint_from_message
    rng = np.random.default_rng(5)
    read = 0
    for _ in range(600):
        # Up to 40 points: both of the reader's paths (SMALL_POINTS 16).
        joints, count = int(rng.integers(1, 5)), int(rng.integers(0, 40))
        uniform, quintic = rng.random() < 0.7, rng.random() < 0.6
        efforts = int(rng.integers(0, 3)) if rng.random() < 0.3 else 0  # (uniform ones)
        msg = JointTrajectory(joint_names=[f'j{k}' * int(rng.integers(1, 4))
                                           for k in range(joints)])
        msg.header.frame_id = 'f' * int(rng.integers(0, 6))
        msg.header.stamp = Time(sec=int(rng.integers(-5, 1000)),
                                nanosec=int(rng.integers(0, 10 ** 9)))
        for _ in range(count):
            n = joints if uniform else int(rng.integers(0, 4))
            msg.points.append(JointTrajectoryPoint(
                positions=rng.normal(size=n).tolist(), velocities=rng.normal(size=n).tolist(),
                accelerations=rng.normal(size=n).tolist() if quintic else [],
                effort=rng.normal(size=efforts if uniform else int(rng.integers(0, 2))).tolist(),
                time_from_start=Duration(sec=int(rng.integers(-3, 100)),
                                         nanosec=int(rng.integers(0, 10 ** 9)))))
        data = serialize_message(msg)
        got = read_setpoint(data)
        if uniform:
            assert got is not None, msg
        if got is not None:
            read += 1
            assert got == setpoint_from_message(deserialize_message(data, JointTrajectory))
        for cut in (len(data) // 3, len(data) - 9):
            read_setpoint(data[:max(cut, 0)])  # truncated: None or values, never an error
    assert read > 400


def test_program_refusal_bounds():
    from pkm_control.ros.ik_limits import program_refusal
    assert program_refusal('tool_program', 'G1 X1\n' * 10, 60, 10) is None
    lines = program_refusal('tool_program', 'G1 X1\n' * 11, 1000, 10)
    assert lines.code == CommonCode.TOO_LARGE and '11 lines' in lines.reason
    size = program_refusal('tool_program', '\u2603' * 30, 89, 10)  # 90 UTF-8 bytes
    assert size.code == CommonCode.TOO_LARGE and '90 bytes' in size.reason


def test_follower_refuses_oversized_setpoints():
    from pkm_control.runtime.config import FollowerConfig, JointLimits
    from pkm_control.runtime.windows import size_verdict
    limits = JointLimits((0.5, 0.5), (5.0, 5.0), (50.0, 50.0))
    config = FollowerConfig(joint_range=1.0, limits=limits, max_setpoint_knots=10,
                            max_setpoint_duration=100.0)
    assert size_verdict(config, 10, 100.0).ok
    assert size_verdict(config, 11, 1.0).code == CommonCode.TOO_LARGE
    assert size_verdict(config, 2, 100.5).code == CommonCode.TOO_LARGE


def test_a_request_error_is_answered_not_raised():
    """ik_node's request and program callbacks answer a bug; run_node would end on it."""
    from pkm_control.ros.ik_node import IkNode
    answered = []

    def boom(*args):
        raise ValueError('negative dimensions are not allowed')
    fake = types.SimpleNamespace(sequence=4, _take_request=boom, _take_program=boom,
                                 _refuse_internal=lambda kind, error, seq, msg=None:
                                 answered.append((kind, str(error), seq)))
    IkNode._request(fake, 'tool_target', None, object())
    IkNode._on_program(fake, object())
    assert answered == [('tool_target', 'negative dimensions are not allowed', 4),
                        ('tool_program', 'negative dimensions are not allowed', 4)]


def test_a_run_of_refusals_is_logged_once_then_counted():
    from pkm_control.ros.refusal_log import SUMMARY_PERIOD, RefusalLog
    log = RefusalLog()
    assert log.refused('BUSY', 1, 'one', 0.0) == ['one']
    assert log.refused('BUSY', 2, 'two', 0.1) == []
    assert log.refused('BUSY', 3, 'three', 0.2) == []
    assert log.tick(0.5) == []
    # A summary once a second while the run goes on: the count and the numbers.
    lines = log.tick(SUMMARY_PERIOD + 0.01)
    assert len(lines) == 1 and '2 more requests (#2..#3) answered BUSY' in lines[0]
    assert lines[0].endswith('the last: three')
    assert log.tick(SUMMARY_PERIOD + 0.02) == []
    # Another code ends the run: what was not told yet, then the new line.
    assert log.refused('BUSY', 4, 'four', 1.2) == []
    lines = log.refused('NOT_FINITE', 5, 'five', 1.3)
    assert len(lines) == 2 and '1 more request (#4) answered BUSY' in lines[0]
    assert lines[1] == 'five'
    # An accepted answer ends the run too; nothing owed, nothing said.
    assert log.other(1.4) == []
    assert log.refused('NOT_FINITE', 6, 'six', 1.5) == ['six']


def test_independent_points_are_where_the_conventions_say():
    """The campaign's own bound points: a serial singularity and lambda at rho = (0, 0)."""
    from pkm_control import kinematics
    from pkm_control.machine import preset_machine
    geometry = preset_machine('orthoglide').geometry
    for point in campaign_cases.singular_points(geometry).values():
        # (P - C).u = 0 for the leg's slider C = A + rho u: its strut is normal to its rail.
        for leg in (1, 2):
            origin, u = campaign_cases._rail(geometry, leg)
            rho = float(np.dot(point - origin, u))
            if math.isclose(np.linalg.norm(point - origin - rho * u), geometry.strut_length):
                break
        else:
            pytest.fail(f'{point} is on no serial singularity')
    corner = campaign_cases.lambda_bound_point(geometry)
    rho, _ = kinematics.inverse_kinematics(geometry, corner[None, :])
    assert np.allclose(rho, 0.0, atol=1e-9)


# ------------------------------------------------------------ over DDS
@pytest.fixture(scope='module')
def campaign():
    from pkm_control.tools.campaign.runner import Campaign
    from pkm_control.tools.testing.nodeset import NodeSet
    # Small bounds, so that the messages one above them are quick to build
    # and send; the test reads the bounds back from the nodes.  The setpoint
    # bound stays above ik_node's window_max_knots (5000), as it must.
    nodes = NodeSet('orthoglide', parameters={
        'ik_node': {'max_path_poses': 1000, 'max_program_lines': 1000},
        'trajectory_node': {'max_setpoint_knots': 6000}})
    try:
        nodes.start().wait_ready()
        yield Campaign(nodes)
    finally:
        nodes.stop()


def _case(group, name):
    found = [case for case in campaign_cases.cases([group]) if case.name == name]
    assert len(found) == 1, f'no case {group}/{name}'
    return found[0]


SUBSET = [('targets', '1e300 both'), ('targets', 'nan x'), ('targets', 'max float in base frame'),
          ('targets', 'singularity serial leg 1 left'), ('paths', 'empty'),
          ('programs', 'unknown word'), ('frame ids', 'unknown map'),
          ('joint_setpoints', 'wrong names'), ('joint_setpoints', '0.3 m in 10 ms'),
          ('joint_setpoints', 'huge time'), ('parameters', 'strut length 1e300'),
          ('parameters', 'lambda_max below lambda_min'), ('jogs', 'nan jog'),
          ('status topics', 'joint_states nan'), ('status topics', 'joint_states 5 cm off'),
          ('status topics', 'trajectory_status moving forever'),
          ('status topics', 'sim_axes_status not homed'),
          ('status topics', 'a target after them')]


@pytest.mark.parametrize('group,name', SUBSET, ids=[f'{g}/{n}' for g, n in SUBSET])
def test_campaign_case(campaign, group, name):
    outcome = campaign.run(_case(group, name))
    assert outcome.handled, outcome.detail


def test_oversized_inputs_refused_unread(campaign):
    """TOO_LARGE for a path, a program and a setpoint one above their bound, nodes alive."""
    values = campaign.client.get_parameters('ik_node', ['max_path_poses', 'max_program_lines'])
    knots = campaign.client.get_parameters('trajectory_node', ['max_setpoint_knots'])
    poses, lines = values['max_path_poses'], values['max_program_lines']

    def path(c):
        points = np.tile(campaign_cases._here(c), (poses + 1, 1))
        return m.path_cdr(points)

    def still(c):
        q = c.joints()
        n = knots['max_setpoint_knots'] + 1
        return m.setpoints(c.joint_names, np.arange(n) * 1e-3, [q] * n, [q * 0.0] * n)
    for case in (Case('size', 'path', 'tool_path', path),
                 Case('size', 'program', 'tool_program',
                      lambda c: m.program('G1 X0 Y0 F600\n' * (lines + 1))),
                 Case('size', 'setpoint', 'joint_setpoints', still)):
        outcome = campaign.run(case)
        assert outcome.handled and outcome.code == CommonCode.TOO_LARGE.value, outcome.detail


def test_a_burst_is_answered_in_full(campaign):
    outcome = campaign.run(campaign_cases._burst_cases(200)[0])
    assert outcome.handled, outcome.detail
