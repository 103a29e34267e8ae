"""The pytest plugin of pkm_control.tools.testing, tested as users meet it.

The example test a user copies (examples/user_tests/test_square.py) runs green in a
pytest of its own, and fails with a readable message (the audit, the nodes'
output) when its tolerance is broken; a failed, an interrupted (SIGINT) and
a killed (SIGKILL) test session leave no node process behind; two node sets
in two namespaces do not hear each other and each runs its own machine
file; several machines parametrize a test.  The audit's arithmetic is
checked on made-up recordings, without nodes.

Node-set starts cost a few seconds each on a loaded machine: the sessions
that only need a live process start sim_axes_node alone.
"""

import math
import os
import re
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from pkm_control import kinematics
from pkm_control.machine import preset_machine
from pkm_control.tools.testing import (JointSamples, NodeSet, RosClient, WaitTimeout,
                                       audit_motion, contour_error, derivatives, following_error,
                                       lambda_range, tool_points, wait_until)

pytest_plugins = ['pytester']

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
EXAMPLE = os.path.join(REPO, 'examples', 'user_tests', 'test_square.py')
SESSION_TIMEOUT = 240.0   # s for a pytest session of its own that starts node sets


def alive(pid: int) -> bool:
    """True if process ``pid`` exists and is not a zombie."""
    try:
        with open(f'/proc/{pid}/stat') as handle:
            return handle.read().rsplit(')', 1)[1].split()[0] != 'Z'
    except FileNotFoundError:
        return False


# ------------------------------------------------------------------ audit, no nodes

def _orthoglide_joints(points_w):
    machine = preset_machine('orthoglide')
    joints, _ = kinematics.inverse_kinematics(machine.geometry,
                                              machine.work_area.to_base(points_w))
    return machine, joints


def test_contour_error_is_the_distance_of_the_direct_kinematics_to_the_polyline():
    polyline = np.array([[0.2, 0.2], [0.8, 0.2], [0.8, 0.8]])
    on_path = np.array([[0.3, 0.2], [0.8, 0.5], [0.8, 0.8]])
    off_path = on_path + np.array([[0.0, 1e-4], [-2e-4, 0.0], [3e-4, 4e-4]])
    machine, joints = _orthoglide_joints(np.vstack([on_path, off_path]))
    np.testing.assert_allclose(tool_points(machine, joints), np.vstack([on_path, off_path]),
                               atol=1e-12)
    error = contour_error(machine, joints, polyline)
    np.testing.assert_allclose(error, [0, 0, 0, 1e-4, 2e-4, 5e-4], atol=1e-12)


def test_the_audit_of_three_joints_takes_z_as_the_tool_z():
    # (rho1, rho2, z): the tool point is the planar DK plus z; a polyline
    # with z is judged in space, one without in the plane; three columns of
    # following error and of rates; a recording of three names.
    from types import SimpleNamespace

    from pkm_control.tools.testing.recorders import STAMP_ORIGIN_SEC, JointRecording
    polyline = np.array([[0.2, 0.2, 0.0], [0.8, 0.2, 0.05]])
    on_path = np.array([[0.5, 0.2, 0.025], [0.8, 0.2, 0.05]])
    off_path = on_path + np.array([[0.0, 0.0, 3e-4], [0.0, 4e-4, 0.0]])
    points = np.vstack([on_path, off_path])
    machine, sliders = _orthoglide_joints(points[:, :2])
    joints = np.column_stack([sliders, points[:, 2]])
    np.testing.assert_allclose(tool_points(machine, joints), points, atol=1e-12)
    # The distance to the segment in space: 3e-4 along z has a component
    # across the (slightly rising) segment of 3e-4 * cos(slope).
    slope = math.atan2(0.05, 0.6)
    np.testing.assert_allclose(contour_error(machine, joints, polyline),
                               [0, 0, 3e-4 * math.cos(slope), 4e-4], atol=1e-12)
    np.testing.assert_allclose(contour_error(machine, joints, polyline[:, :2]),
                               [0, 0, 0, 4e-4], atol=1e-12)
    commands = JointSamples(np.array([0.0, 1.0]), np.array([[0.0, 1.0, 0.0], [1.0, 1.0, 0.1]]),
                            np.zeros((2, 3)))
    states = JointSamples(np.array([0.5]), np.array([[0.4, 1.0, 0.06]]), np.zeros((1, 3)))
    np.testing.assert_allclose(following_error(commands, states), [[-0.1, 0.0, 0.01]],
                               atol=1e-12)
    result = audit_motion(machine, polyline, JointSamples(np.arange(4.0), joints,
                                                          np.zeros((4, 3))))
    assert len(result.final_position) == 3 and len(result.velocity_max) == 3
    assert result.final_position_error == pytest.approx(4e-4, abs=1e-12)
    recording = JointRecording(None, 'joint_commands', ('rho1', 'rho2', 'z'))
    recording.add(SimpleNamespace(
        header=SimpleNamespace(stamp=SimpleNamespace(sec=STAMP_ORIGIN_SEC, nanosec=5)),
        name=['z', 'rho2', 'rho1'], position=[0.05, 0.6, 0.5], velocity=[]))
    # Without every joint: a row of its own (marks count messages), not a sample.
    recording.add(SimpleNamespace(header=None, name=['rho1'], position=[0.1], velocity=[]))
    recording.add(SimpleNamespace(
        header=SimpleNamespace(stamp=SimpleNamespace(sec=STAMP_ORIGIN_SEC + 1, nanosec=0)),
        name=['rho1', 'rho2', 'z'], position=[0.1, 0.2, 0.3], velocity=[1.0, 2.0, 3.0]))
    assert len(recording) == 3
    samples = recording.samples()
    np.testing.assert_array_equal(samples.positions, [[0.5, 0.6, 0.05], [0.1, 0.2, 0.3]])
    np.testing.assert_array_equal(samples.stamps, [5e-9, 1.0])
    assert np.isnan(samples.velocities[0]).all()
    np.testing.assert_array_equal(samples.velocities[1], [1.0, 2.0, 3.0])
    np.testing.assert_array_equal(recording.samples(1).positions, [[0.1, 0.2, 0.3]])
    assert len(recording.samples(3)) == 0


def test_following_error_compares_at_the_measurements_stamp():
    commands = JointSamples(np.array([0.0, 1.0, 2.0]),
                            np.array([[0.0, 1.0], [1.0, 1.0], [2.0, 0.0]]), np.zeros((3, 2)))
    # Measured at 0.5 s and 1.5 s (inside), and at 3 s (after the last command).
    states = JointSamples(np.array([0.5, 1.5, 3.0]),
                          np.array([[0.4, 1.0], [1.5, 0.6], [9.0, 9.0]]), np.zeros((3, 2)))
    np.testing.assert_allclose(following_error(commands, states),
                               [[-0.1, 0.0], [0.0, 0.1]], atol=1e-12)


def test_derivatives_of_a_cubic_by_finite_differences():
    t = np.linspace(0.0, 1.0, 1001)
    t = np.insert(t, 500, t[500])  # a repeated sample is dropped
    x = np.stack([t ** 3, 2.0 * t], axis=1)
    velocity, acceleration, jerk = derivatives(t, x)
    assert (len(velocity), len(acceleration), len(jerk)) == (1000, 999, 998)
    np.testing.assert_allclose(jerk[:, 0], 6.0, rtol=1e-6)
    np.testing.assert_allclose(velocity[:, 1], 2.0, rtol=1e-9)
    np.testing.assert_allclose(acceleration[:, 1], 0.0, atol=1e-6)


def test_recorded_stamps_keep_their_nanoseconds_for_the_jerk():
    # The outside audit of the biglide1 demo saw 37.6 m/s^3 of jerk (1.88 of
    # the limit) in a stream with 16.7: the recorder gave header stamps as
    # float seconds since the epoch, which keep only ~2.4e-7 s; at 0.47 m/s
    # and 2 ms the third divided difference turned that into ~20 m/s^3.
    # Here: no ROS, messages as the recorder reads them, stamped from a
    # minute after now, exactly 2 ms apart; the motion's jerk is 10 m/s^3.
    from types import SimpleNamespace

    from pkm_control.tools.testing.recorders import JointRecording
    period_ns, jerk = 2_000_000, 10.0
    origin_ns = (int(time.time()) + 60) * 1_000_000_000 + 123_456_789
    recording = JointRecording(None, 'joint_commands', ('rho1', 'rho2'))
    for k in range(2000):
        t = k * period_ns * 1e-9
        stamp_ns = origin_ns + k * period_ns
        stamp = SimpleNamespace(sec=stamp_ns // 1_000_000_000, nanosec=stamp_ns % 1_000_000_000)
        q = 0.3 + 0.47 * t + jerk * t ** 3 / 6.0
        recording.add(SimpleNamespace(
            header=SimpleNamespace(stamp=stamp), name=['rho2', 'rho1'],
            position=[0.5 - q, q], velocity=[]))
    samples = recording.samples()
    assert np.isnan(samples.velocities).all()
    rates = derivatives(samples.stamps, samples.positions)
    # Within 1 % of the motion's own jerk (round-off of the positions alone
    # is ~1e-16 m * 8 / (2 ms)^3 = 1e-7 m/s^3).
    assert np.abs(rates[2]).max() <= 1.01 * jerk, np.abs(rates[2]).max()
    np.testing.assert_allclose(np.diff(samples.stamps), 2e-3, rtol=0.0, atol=1e-12)


def test_lambda_range_and_the_audit_of_a_made_up_motion():
    machine = preset_machine('orthoglide')
    path = np.array([[0.2, 0.5], [0.8, 0.5]])
    points = np.stack([np.linspace(0.2, 0.8, 301), np.full(301, 0.5)], axis=1)
    _, joints = _orthoglide_joints(points)
    evaluation = kinematics.evaluate(machine.geometry, machine.work_area.to_base(points))
    low, high = lambda_range(machine, joints)
    assert low == pytest.approx(evaluation.lambda2.min(), rel=1e-9)
    assert high == pytest.approx(evaluation.lambda1.max(), rel=1e-9)
    stamps = np.arange(301) * 0.002
    states = JointSamples(stamps + 0.001, joints, np.zeros_like(joints))
    commands = JointSamples(stamps, joints, np.zeros_like(joints))
    result = audit_motion(machine, path, states, commands)
    assert result.contour_error_max < 1e-12
    assert result.final_position_error < 1e-12
    assert result.final_position == pytest.approx((0.8, 0.5), abs=1e-12)
    # Measured 1 ms after each command: the slider's speed times 1 ms.
    speed = np.abs(np.diff(joints, axis=0) / 0.002).max()
    assert result.following_error_max == pytest.approx(speed * 0.001, rel=0.05)
    assert max(result.velocity_max) == pytest.approx(speed, rel=1e-9)
    assert result.samples == 301
    assert 'contour error max     0.00 um' in result.describe()
    with pytest.raises(ValueError, match='no joint_states'):
        audit_motion(machine, path, JointSamples(np.zeros(0), np.zeros((0, 2)),
                                                 np.zeros((0, 2))))


def test_a_wait_that_runs_out_says_what_it_waited_for():
    with pytest.raises(WaitTimeout, match=r'timed out after 0.05 s waiting for the moon\nlast'):
        wait_until(lambda: False, 0.05, 'the moon', details=lambda: 'last: none')


def test_the_client_keeps_spinning_past_an_entity_destroyed_under_it():
    # rclpy raises InvalidHandle from spin_once when the test thread destroys
    # a subscription while the wait set is built; a client that died of it
    # would leave every later recording deaf.  Simulate the race once.
    from rclpy.exceptions import InvalidHandle
    from std_msgs.msg import String
    client = RosClient('pkm_test_spin')
    try:
        spin_once = client.executor.spin_once
        raised = []

        def racing_spin_once(timeout_sec=None):
            if not raised:
                raised.append(True)
                raise InvalidHandle('cannot use Destroyable because destruction was requested')
            spin_once(timeout_sec=timeout_sec)
        client.executor.spin_once = racing_spin_once
        heard = client.recorder(String, '/pkm_test_spin_topic')
        publisher = client.publisher(String, '/pkm_test_spin_topic')
        wait_until(lambda: raised, 5.0, 'the simulated race')
        wait_until(lambda: publisher.publish(String(data='x')) or heard, 5.0, 'a message')
        client.check_spinning()

        def failing_spin_once(timeout_sec=None):
            raise RuntimeError('broken executor')
        client.executor.spin_once = failing_spin_once
        wait_until(lambda: not client._thread.is_alive(), 5.0, 'the spin thread to end')
        with pytest.raises(RuntimeError, match='spin thread ended.*broken executor'):
            client.check_spinning()
    finally:
        client.close()


def test_a_polled_subscription_waits_for_its_node_to_take_it():
    # The nodes read their 500 Hz streams at their own tick: the executor
    # must never run the subscription, and a take returns what came, oldest
    # first, with the receipt time from the middleware's receipt stamp.
    from std_msgs.msg import String

    from pkm_control.ros.common import STREAM_QOS, PolledSubscription
    client = RosClient('pkm_test_polled')
    try:
        polled = PolledSubscription(client.node, String, '/pkm_test_polled_topic', STREAM_QOS)
        publisher = client.publisher(String, '/pkm_test_polled_topic', STREAM_QOS)
        for k in range(3):
            publisher.publish(String(data=str(k)))
        time.sleep(0.3)  # the client spins meanwhile: nothing may run the callback
        client.check_spinning()
        taken = polled.take_all()
        now_ns = time.monotonic_ns()
        assert [msg.data for msg, _ in taken] == ['0', '1', '2']
        # Received (monotonic clock) before the sleep, not at the take.
        assert all(0.25 < (now_ns - received_ns) * 1e-9 < 5.0 for _, received_ns in taken), \
            (now_ns, taken)
        assert polled.take() is None
    finally:
        client.close()


def test_in_a_namespace_the_parameter_files_name_the_nodes_in_it(tmp_path):
    import yaml
    node_set = NodeSet('biglide2', namespace='/cell1/', log_dir=str(tmp_path),
                       parameters={'trajectory_node': {'feedback_timeout': 0.3}},
                       faults={'fault_stalled_joint': 'rho2'}, drives='ideal')
    files = node_set.ros_args('sim_axes_node')
    files = [files[i + 1] for i, arg in enumerate(files) if arg == '--params-file']
    keys = [set(yaml.safe_load(open(path))) for path in files]
    # common.yaml names its node sections /**/<node>, which match in any
    # namespace; plain keys (a user's file, the overrides) are qualified.
    assert keys[0] == {'/**', '/**/ik_node', '/**/trajectory_node', '/**/sim_axes_node'}
    assert keys[-1] == {'/cell1/trajectory_node'}
    args = ' '.join(node_set.ros_args('sim_axes_node'))
    assert '-r __ns:=/cell1' in args and '-p architecture:=biglide2' in args
    assert '-p ideal:=true' in args and '-p fault_stalled_joint:=rho2' in args
    assert 'ideal' not in ' '.join(node_set.ros_args('ik_node'))
    with pytest.raises(ValueError, match='not a sim_axes_node fault'):
        NodeSet(faults={'bandwidth': 1.0}, log_dir=str(tmp_path))
    with pytest.raises(ValueError, match='unknown node'):
        NodeSet(nodes=('ik_node', 'io_node'), log_dir=str(tmp_path))


# ------------------------------------------------------------ sessions of their own

def test_the_run_gets_its_own_domain_and_log_folder_and_keeps_a_callers_domain(pytester):
    pytester.makepyfile(test_env='''
        import os
        def test_env():
            print('DOMAIN', os.environ['ROS_DOMAIN_ID'], os.environ['ROS_LOG_DIR'],
                  os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'])
    ''')
    env = {k: v for k, v in os.environ.items()
           if k not in ('ROS_DOMAIN_ID', 'ROS_LOG_DIR', 'ROS_AUTOMATIC_DISCOVERY_RANGE')}
    for domain in (None, '42'):
        run = subprocess.run([sys.executable, '-m', 'pytest', '-s', '-q', '-p',
                              'no:cacheprovider', 'test_env.py'],
                             env=dict(env, **({'ROS_DOMAIN_ID': domain} if domain else {})),
                             cwd=pytester.path, capture_output=True, text=True, timeout=60)
        assert run.returncode == 0, run.stdout + run.stderr
        found = re.search(r'DOMAIN (\d+) (\S+) LOCALHOST', run.stdout)
        assert found, run.stdout
        assert 1 <= int(found.group(1)) <= 100 and os.path.isdir(found.group(2))
        if domain:
            assert found.group(1) == domain


def test_the_example_runs_green_and_a_broken_tolerance_fails_readably(pytester):
    example = open(EXAMPLE).read()
    broken = example.replace('CONTOUR_TOLERANCE = 0.5e-3', 'CONTOUR_TOLERANCE = 1e-9')
    # A 40 mm square: a broken tolerance fails as well on it, sooner.
    broken = re.sub(r'^SQUARE = .*$', 'SQUARE = [(0.4, 0.4), (0.44, 0.4), (0.44, 0.44), '
                    '(0.4, 0.44), (0.4, 0.4)]', broken, count=1, flags=re.M)
    assert broken != example and '(0.44, 0.4)' in broken
    pytester.makepyfile(test_square=example, test_broken_square=broken)
    result = pytester.runpytest_subprocess('-p', 'no:cacheprovider', timeout=SESSION_TIMEOUT)
    result.assert_outcomes(passed=1, failed=1)
    text = result.stdout.str()
    # The assertion, the audit that broke it, and every node's output.
    assert re.search(r'assert audit.contour_error_max < CONTOUR_TOLERANCE', text), text
    assert re.search(r'contour error max +\d+\.\d\d um', text), text
    for node in ('sim_axes_node', 'trajectory_node', 'ik_node'):
        assert re.search(rf'- {node} output \(pid \d+, still running', text), text
    assert 'test_broken_square.py::test_my_square_is_cut_within_tolerance' in text
    # The failed test left no node behind.
    pids = [int(p) for p in re.findall(r'output \(pid (\d+),', text)]
    assert len(pids) == 3
    assert not [pid for pid in pids if alive(pid)]


INTERRUPTED = '''
import os, time
def test_waits(pkm_nodes):
    cell = pkm_nodes(nodes=('sim_axes_node',))
    with open({pids!r}, 'w') as handle:
        handle.write(' '.join(str(pid) for pid in cell.pids.values()))
    time.sleep(120)
'''


@pytest.mark.parametrize('signum', [signal.SIGINT, signal.SIGKILL], ids=['SIGINT', 'SIGKILL'])
def test_an_interrupted_or_killed_session_leaves_no_node_behind(pytester, signum):
    pids_file = pytester.path / 'pids.txt'
    pytester.makepyfile(test_waits=INTERRUPTED.format(pids=str(pids_file)))
    session = subprocess.Popen([sys.executable, '-m', 'pytest', '-q', '-p', 'no:cacheprovider',
                                'test_waits.py'], cwd=pytester.path, stdout=subprocess.PIPE,
                               stderr=subprocess.STDOUT, text=True)
    try:
        wait_until(pids_file.exists, 90.0, 'the inner session to start sim_axes_node')
        time.sleep(0.2)
        pids = [int(p) for p in pids_file.read_text().split()]
        assert pids and all(alive(pid) for pid in pids)
        session.send_signal(signum)
        out, _ = session.communicate(timeout=60)
    finally:
        if session.poll() is None:
            session.kill()
            session.wait()
    if signum == signal.SIGINT:
        assert 'KeyboardInterrupt' in out, out
    wait_until(lambda: not any(alive(pid) for pid in pids), 15.0,
               f'the nodes {pids} to end after {signal.Signals(signum).name}')


def test_several_machines_parametrize_the_node_set_fixture(pytester):
    # pkm_nodes replaced by a recorder of its arguments: no nodes needed here.
    pytester.makeconftest('''
        import pytest
        @pytest.fixture
        def pkm_nodes():
            return lambda machine=None, **options: (machine, options)
    ''')
    pytester.makepyfile(test_machines='''
        import pytest
        def test_default(pkm_node_set):
            print('SET', pkm_node_set)
        @pytest.mark.pkm_machine('biglide2', drives='ideal', namespace='cell9')
        def test_marked(pkm_node_set):
            print('SET', pkm_node_set)
        @pytest.mark.parametrize('pkm_node_set', ['orthoglide', {'machine': 'biglide1',
                                 'faults': {'fault_drop_fraction': 0.1}}], indirect=True)
        def test_param(pkm_node_set):
            print('SET', pkm_node_set)
    ''')
    result = pytester.runpytest('-s', '-p', 'no:cacheprovider', '--pkm-machine', 'orthoglide',
                                '--pkm-machine', 'biglide1')
    result.assert_outcomes(passed=5)
    text = result.stdout.str()
    assert text.count("SET ('orthoglide', {})") == 2  # default[orthoglide], param[0]
    assert "SET ('biglide1', {})" in text              # default[biglide1]
    assert "SET ('biglide2', {'drives': 'ideal', 'namespace': 'cell9'})" in text
    assert "SET ('biglide1', {'faults': {'fault_drop_fraction': 0.1}})" in text


# ------------------------------------------------------------ two node sets, in process

def test_two_node_sets_in_two_namespaces_do_not_hear_each_other(pkm_nodes):
    cell1 = pkm_nodes('orthoglide', namespace='cell1', wait=False, drives='ideal')
    cell2 = pkm_nodes('biglide1', namespace='cell2', wait=False, drives='ideal')
    cell1.wait_ready()
    cell2.wait_ready()
    # Each runs its own machine file, node sections included (namespaced keys).
    assert (cell1.machine.name, cell2.machine.name) == ('orthoglide', 'biglide1')
    for cell in (cell1, cell2):
        assert cell.client.get_parameters('ik_node', ['lambda_max'])['lambda_max'] == 3.003
        assert cell.client.get_parameters(
            'trajectory_node', ['feedback_timeout'])['feedback_timeout'] == 0.5

    recording1, recording2 = cell1.record(), cell2.record()
    start2 = cell2.joint_positions()
    verdicts2 = len(cell2.guard_status)
    run = cell1.run_path([(0.45, 0.5), (0.55, 0.5)], feed=0.1, recording=recording1)
    assert run.done, run
    end = cell1.tool_position()
    assert np.hypot(*(end[:2] - (0.55, 0.5))) < 1e-6, end  # (z stays at 0)
    # cell2 saw no verdict, no command, and did not move.
    time.sleep(0.3)
    assert len(cell2.guard_status) == verdicts2, cell2.guard_status.values()
    commands2 = recording2.joint_commands.samples().positions
    assert len(commands2) == 0 or np.ptp(commands2, axis=0).max() < 1e-12, commands2
    moved = recording2.joint_states.samples().positions
    assert len(moved) > 100 and np.abs(moved - start2).max() < 1e-9, (len(moved), start2)
    assert cell2.trajectory_status.last()['state'] == 'idle'
    assert cell1.stop() == {'ik_node': 0, 'trajectory_node': 0, 'sim_axes_node': 0}
    assert cell2.stop() == {'ik_node': 0, 'trajectory_node': 0, 'sim_axes_node': 0}


def test_on_the_events_executor_a_lean_node_runs_its_callbacks_and_tasks_but_not_its_polled_ones():
    # rclpy's EventsExecutor ignores callback groups: LeanNode keeps its
    # polled subscriptions out of the list the executor reads, and a task
    # made on another thread (ik_node's worker hands back so) runs on the
    # spinning thread.
    import threading

    import rclpy.context
    from rclpy.experimental import EventsExecutor
    from std_msgs.msg import String

    from pkm_control.ros.common import STREAM_QOS, LeanNode, PolledSubscription
    context = rclpy.context.Context()
    context.init()
    executor = EventsExecutor(context=context)
    try:
        node = LeanNode('pkm_test_lean', context=context)
        polled = PolledSubscription(node, String, 'pkm_test_lean_polled', STREAM_QOS)
        called = []
        node.create_subscription(String, 'pkm_test_lean_called',
                                 lambda msg: called.append(msg.data), STREAM_QOS)
        assert [s.topic_name for s in node.subscriptions] == ['/pkm_test_lean_called']
        executor.add_node(node)
        for topic in ('pkm_test_lean_polled', 'pkm_test_lean_called'):
            node.create_publisher(String, topic, STREAM_QOS).publish(String(data=topic))
        ran_on = []
        threading.Thread(target=lambda: executor.create_task(
            lambda: ran_on.append(threading.current_thread()))).start()
        deadline = time.monotonic() + 5.0
        while (not called or not ran_on) and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        assert called == ['pkm_test_lean_called']
        assert ran_on == [threading.current_thread()]
        assert [msg.data for msg, _ in polled.take_all()] == ['pkm_test_lean_polled']
        node.destroy_node()
    finally:
        executor.shutdown()
        context.try_shutdown()


def test_the_executor_is_chosen_by_the_environment_and_a_bad_name_is_refused(monkeypatch):
    import rclpy.context
    from rclpy.executors import SingleThreadedExecutor

    from pkm_control.ros.common import EXECUTOR_ENV, make_executor
    context = rclpy.context.Context()
    context.init()
    try:
        monkeypatch.setenv(EXECUTOR_ENV, 'single')
        executor, kind = make_executor(context=context)
        assert kind == 'single' and isinstance(executor, SingleThreadedExecutor)
        executor.shutdown()
        monkeypatch.delenv(EXECUTOR_ENV)
        executor, kind = make_executor(context=context)
        assert kind == 'events' and type(executor).__name__ == 'EventsExecutor'
        executor.shutdown()
        monkeypatch.setenv(EXECUTOR_ENV, 'multi')
        with pytest.raises(ValueError, match="PKM_CONTROL_EXECUTOR='multi': must be one of "
                                             "events, single"):
            make_executor(context=context)
    finally:
        context.try_shutdown()
