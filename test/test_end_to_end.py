"""End to end: the three nodes as separate processes over real DDS.

Each test starts its own node set in this run's ROS domain: ``pkm-bringup``
where bringup itself is under test, else the ``pkm_nodes`` fixture of the
pkm_control pytest plugin (:mod:`pkm_control.tools.testing`), the harness
users get; it drives the set with ``pkm-send`` or with tool targets and
checks what the simulated axes did.

Bounds used below, stated once:
- contour error (DK of the measured joints to the commanded polyline):
  CONTOUR_ERROR_BOUND;
- following error (per slider, commanded minus measured) stays below the
  trajectory node's max_following_error fault threshold (config, 10 mm);
- lambda met stays within the guard's bounds of the YAML files;
- the final tool position is within FINAL_POSITION_BOUND of the program's
  last point.
"""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import tempfile
import time

import numpy as np
import pytest

from pkm_control.tools.testing import wait_for

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

MACHINES = ('orthoglide', 'biglide1', 'biglide2')
DEMO = os.path.join(REPO, 'examples', 'demo_part.nc')
SQUARE = os.path.join(REPO, 'examples', 'square.csv')
CONTOUR_ERROR_BOUND = 1e-3     # m: typically 0.1 mm; a control-loop stall under load costs more
FINAL_POSITION_BOUND = 1e-5    # m
FOLLOWING_ERROR_FAULT = 0.01   # m, trajectory_node max_following_error in config/
FEEDBACK_TIMEOUT = 0.5         # s, trajectory_node feedback_timeout in config/
LAMBDA_BOUNDS = (0.333, 3.003)  # ik_node lambda_min / lambda_max in config/
READY_TIMEOUT = 60.0


def env():
    return dict(os.environ, PYTHONUNBUFFERED='1',
                PYTHONPATH=REPO + os.pathsep + os.environ.get('PYTHONPATH', ''))


class Bringup:
    """pkm-bringup in the background, its stderr kept in a file."""

    def __init__(self, *args):
        self.err = tempfile.NamedTemporaryFile('w+', prefix='bringup_', suffix='.log',
                                               delete=False)
        self.proc = subprocess.Popen([sys.executable, '-m', 'pkm_control.tools.bringup', *args],
                                     stdout=subprocess.DEVNULL, stderr=self.err, env=env(),
                                     cwd=REPO)

    def text(self):
        with open(self.err.name) as handle:
            return handle.read()

    def wait_ready(self):
        assert wait_for(lambda: 'all nodes ready' in self.text() or self.proc.poll() is not None,
                        READY_TIMEOUT, interval=0.1), self.text()
        assert self.proc.poll() is None, self.text()

    def stop(self):
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(30)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        return self.proc.returncode


def send(path, *options, timeout=300):
    """pkm-send as a process; returns (exit code, parsed --json result, stderr)."""
    done = subprocess.run([sys.executable, '-m', 'pkm_control.tools.send', path, '--json',
                           '--quiet', *options], capture_output=True, text=True, env=env(),
                          cwd=REPO, timeout=timeout)
    try:
        result = json.loads(done.stdout)
    except json.JSONDecodeError:
        result = None
    return done.returncode, result, done.stderr


def sender_output(sender) -> str:
    """What a pkm-send process said (stopped first if it still runs), for a failure."""
    if sender.poll() is None:
        sender.terminate()
    try:
        out, err = sender.communicate(timeout=10)
    except subprocess.TimeoutExpired:
        sender.kill()
        out, err = sender.communicate()
    return f'pkm-send exit {sender.returncode}, stdout {out!r}, stderr {err!r}'


def start_send(path, *options):
    return subprocess.Popen([sys.executable, '-m', 'pkm_control.tools.send', path, '--json',
                             '--quiet', *options], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env(), cwd=REPO)


def values(status):
    return {kv.key: kv.value for kv in status.values}


def status_qos():
    from pkm_control.ros.common import STATUS_QOS
    return STATUS_QOS


def deep_qos(depth=1000):
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    return QoSProfile(depth=depth, reliability=ReliabilityPolicy.RELIABLE)


# pkm-bringup --run on the orthoglide; on the two biglides only with
# PKM_SLOW_TESTS=1: test_motion_pipeline runs the demo over the node set and
# audits every command (in CI on the orthoglide and the biglide2, with
# PKM_SLOW_TESTS=1 on the biglide1 too), so that CI pays for the demo once
# per machine at most.
_ALL_MACHINES = bool(os.environ.get('PKM_SLOW_TESTS'))
BRINGUP_MACHINES = [machine if machine == 'orthoglide' or _ALL_MACHINES else
                    pytest.param(machine, marks=pytest.mark.skip(
                        reason='the demo is test_motion_pipeline\'s in CI; PKM_SLOW_TESTS=1 '
                               'runs it here'))
                    for machine in MACHINES]


@pytest.mark.parametrize('machine', BRINGUP_MACHINES)
def test_demo_program_runs_to_completion_within_bounds(machine, tmp_path):
    # As a 2D tool path (--as-path): the summary with the contour error is
    # the path mode's; the part-program mode is test_program_node's.  The
    # demo's contour and boss (arcs in both forms, blended chords, rapids)
    # in CI: the whole demo on the orthoglide is test_motion_pipeline's hold
    # and override test, audited command by command; here the whole demo
    # with PKM_SLOW_TESTS=1.
    from pkm_control.tools.testing.motion import program_up_to
    program = DEMO if _ALL_MACHINES else program_up_to(DEMO, 'N120 ', str(tmp_path))
    code = subprocess.run(
        [sys.executable, '-m', 'pkm_control.tools.bringup', '--architecture', machine,
         '--run', program, '--ready-timeout', str(READY_TIMEOUT), '--send-args',
         '--json --quiet --as-path'],
        capture_output=True, text=True, env=env(), cwd=REPO, timeout=600)
    assert code.returncode == 0, code.stderr[-4000:]
    result = json.loads(code.stdout)
    summary = result['summary']
    assert result['result'] == 'done'
    assert summary['contour_error_max'] < CONTOUR_ERROR_BOUND
    assert summary['following_error_max'] < FOLLOWING_ERROR_FAULT
    assert LAMBDA_BOUNDS[0] <= summary['lambda_min'] <= summary['lambda_max'] <= LAMBDA_BOUNDS[1]
    assert summary['final_position_error'] < FINAL_POSITION_BOUND
    assert summary['at_rest'] is True
    # The tool was tracked along the whole path (with PKM_SLOW_TESTS=1 the
    # pocket's retraced last pass included).
    total = summary['path_length'] + summary['approach_length']
    assert summary['distance_done'] == pytest.approx(total, abs=1e-4)
    # Every node came up and went down cleanly.
    for node in ('sim_axes_node', 'trajectory_node', 'ik_node'):
        assert f'ready: {node}' in code.stderr
    assert 'Traceback' not in code.stderr


def joint_positions(messages):
    return np.array([[dict(zip(m.name, m.position))[n] for n in ('rho1', 'rho2')]
                     for m in list(messages)])


def assert_stops_cleanly(node_set):
    """Stop the node set; every node must exit with code 0."""
    codes = node_set.stop()
    assert set(codes.values()) == {0}, f'{codes}\n{node_set.output(40)}'


def test_a_bad_program_is_rejected_before_any_motion(pkm_nodes):
    from sensor_msgs.msg import JointState
    cell = pkm_nodes('orthoglide', ready_timeout=READY_TIMEOUT)
    client = cell.client
    try:
        states = client.recorder(JointState, 'joint_states', 100)
        assert wait_for(lambda: len(states) > 50, 20.0)
        with tempfile.TemporaryDirectory() as folder:
            # Line 4 leaves the 1 m x 1 m work area; the rest is fine.
            outside = os.path.join(folder, 'outside.nc')
            with open(outside, 'w') as handle:
                handle.write('G21 G90\nG0 X200 Y200 F6000\nG1 X800\nG1 Y1200\nG1 X200\n')
            code, result, stderr = send(outside)
            assert code == 3, stderr
            assert result['code'] == 'OUTSIDE_WORK_AREA'
            assert 'outside.nc:4' in stderr and 'Y1200' in stderr

            # A path inside the work area that crosses a lowered lambda bound.
            assert client.set_parameters('ik_node', lambda_max=1.2)[0].successful
            corner = os.path.join(folder, 'corner.csv')
            with open(corner, 'w') as handle:
                handle.write('x,y\n0.5,0.5\n0.98,0.98\n')
            code, result, stderr = send(corner)
            assert code == 3, stderr
            assert result['code'] == 'LAMBDA_ABOVE_MAX'
        moved = joint_positions(states)
        assert len(moved) > 100
        # Not one encoder count (0.1 um) of motion while both were refused.
        assert np.ptp(moved, axis=0).max() <= 1e-7 + 1e-12
    finally:
        assert_stops_cleanly(cell)


def test_stop_mid_path_comes_to_rest_within_limits_and_a_new_program_runs(pkm_nodes, tmp_path):
    from diagnostic_msgs.msg import DiagnosticStatus
    from sensor_msgs.msg import JointState
    cell = pkm_nodes('orthoglide', ready_timeout=READY_TIMEOUT)
    client = cell.client
    try:
        statuses = client.recorder(DiagnosticStatus, 'trajectory_status', status_qos())
        commands = client.recorder(JointState, 'joint_commands', deep_qos(20000))
        sender = start_send(DEMO)
        assert wait_for(lambda: any(values(s).get('state') == 'moving'
                                    and float(values(s).get('progress', 0)) > 0.05
                                    for s in list(statuses)), 60.0)
        stopped_at = len(commands)
        assert cell.stop_motion().success
        assert wait_for(lambda: values(statuses[-1]).get('state') == 'holding', 20.0)
        out, err = sender.communicate(timeout=60)
        assert sender.returncode == 4, err

        tail = list(commands)[max(stopped_at - 5, 0):]
        stamps = np.array([m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec for m in tail])
        velocity = np.array([m.velocity for m in tail])
        assert np.abs(velocity[-1]).max() < 1e-9  # at rest
        # Commanded acceleration from consecutive command velocities, where
        # no message was lost (a gap would average over a longer interval).
        dt = np.diff(stamps)
        regular = (dt > 0) & (dt < 1.5 * np.median(dt))
        acceleration = np.diff(velocity, axis=0)[regular] / dt[regular, None]
        assert np.abs(acceleration).max() <= 2.0 * 1.05  # max_joint_acceleration, config/

        # The stop holds until reset, as an operator's stop should; then a
        # short path (the square's first edge) runs.
        edge = str(tmp_path / 'edge.csv')
        with open(edge, 'w') as handle:
            handle.write('x, y\n0.20, 0.15\n0.30, 0.15\n')
        code, result, stderr = send(edge, '--feed', '0.25', '--reset')
        assert code == 0, stderr
        assert result['summary']['final_position_error'] < FINAL_POSITION_BOUND
    finally:
        assert_stops_cleanly(cell)


def test_axes_killed_mid_path_fault_the_trajectory_node_which_stops_commanding(pkm_nodes):
    from diagnostic_msgs.msg import DiagnosticStatus
    from sensor_msgs.msg import JointState
    cell = pkm_nodes('orthoglide', wait=False)
    client = cell.client
    sim, trajectory, ik = (cell.process(name)
                           for name in ('sim_axes_node', 'trajectory_node', 'ik_node'))
    try:
        statuses = client.recorder(DiagnosticStatus, 'trajectory_status', status_qos())
        # When the trajectory node sent each status (the system clock, rmw's
        # source timestamp): this process, recording every command, may take
        # them late on a loaded host, the node's own timing is the question.
        sent_ns = []
        client.node.create_subscription(
            DiagnosticStatus, 'trajectory_status',
            lambda msg, info: sent_ns.append((values(msg).get('state'),
                                              info['source_timestamp'])), status_qos())
        commands = client.recorder(JointState, 'joint_commands', deep_qos(20000))
        assert wait_for(lambda: any(values(s).get('state') == 'idle' for s in list(statuses)),
                        READY_TIMEOUT)
        # ik_node talks (tool_state) once joint_states reach it: before, the
        # program would be refused NO_FEEDBACK (seen once).
        cell.wait_ready(READY_TIMEOUT)
        sender = start_send(DEMO, '--connect-timeout', '30')
        moving = wait_for(lambda: sender.poll() is not None
                          or any(values(s).get('state') == 'moving'
                                 and float(values(s).get('progress', 0)) > 0.02
                                 for s in list(statuses)), 60.0)
        assert moving and sender.poll() is None, (
            f'the demo did not start moving: {sender_output(sender)}; trajectory_status '
            f'{[values(s) for s in list(statuses)[-3:]]}')
        sim.kill()
        killed_ns = time.time_ns()
        assert wait_for(lambda: values(statuses[-1]).get('state') == 'fault', 10.0)
        # Sent within the feedback timeout plus load slack.
        assert wait_for(lambda: any(state == 'fault' for state, _ in list(sent_ns)), 10.0)
        fault_ns = next(stamp for state, stamp in list(sent_ns) if state == 'fault')
        assert (fault_ns - killed_ns) * 1e-9 < FEEDBACK_TIMEOUT + 2.0
        assert 'FEEDBACK_TIMEOUT' in values(statuses[-1]).get('last_fault', '') + \
            statuses[-1].message
        out, err = sender.communicate(timeout=60)
        assert sender.returncode == 4, err
        # After the fault stop the commands stand still.
        time.sleep(1.0)
        count = len(commands)
        assert wait_for(lambda: len(commands) > count + 20, 10.0)
        last = list(commands)[-20:]
        assert all(abs(v) < 1e-12 for m in last for v in m.velocity)
        assert np.ptp(np.array([m.position for m in last]), axis=0).max() < 1e-12
        assert trajectory.alive() and ik.alive()
    finally:
        cell.stop()


# A stall of one process: shorter than the simulated drives' command_timeout
# (0.1 s, config/), the longest gap in the commands they bridge (a longer
# silence of the controller is a real fault).  A stall of the whole machine
# (both processes at once, as a loaded virtual machine does now and then,
# ~0.33 s seen here) costs no gap at all: the commands wait in the queue.
# Run with PKM_SLOW_TESTS=1 (some 55 s, which CI's 15 minutes do not hold).
# The stall of both faulted FOLLOWING_ERROR by one stall's travel in about a
# third of the runs until a sample's receipt time stopped mixing a clock
# read before the take with an age read at it (README, trajectory node).
STALLS = pytest.mark.skipif(not os.environ.get('PKM_SLOW_TESTS'),
                            reason='slow (about a minute); set PKM_SLOW_TESTS=1 to run it')


@STALLS
@pytest.mark.parametrize('stalled, stall', [(('trajectory_node',), 0.08),
                                            (('sim_axes_node',), 0.08),
                                            (('trajectory_node', 'sim_axes_node'), 0.3)],
                         ids=['trajectory_node', 'sim_axes_node', 'both'])
def test_a_node_process_stalled_mid_path_costs_no_fault(pkm_nodes, stalled, stall):
    # biglide1 at a rapid's feed: the fastest sliders of the demos, where a
    # lost command cycle shows most as following error.
    cell = pkm_nodes('biglide1', ready_timeout=READY_TIMEOUT)
    client = cell.client
    try:
        pids = [cell.pids[name] for name in stalled]
        sender = start_send(SQUARE, '--feed', '0.25', '--reset')
        from diagnostic_msgs.msg import DiagnosticStatus
        statuses = client.recorder(DiagnosticStatus, 'trajectory_status', status_qos())
        assert wait_for(lambda: any(values(s).get('state') == 'moving'
                                    for s in list(statuses)), 60.0), cell.output(40)
        for _ in range(3):
            time.sleep(0.4)
            for pid in pids:
                os.kill(pid, signal.SIGSTOP)
            time.sleep(stall)
            for pid in pids:
                os.kill(pid, signal.SIGCONT)
        out, err = sender.communicate(timeout=120)
        assert sender.returncode == 0, err + cell.output(40)
        summary = json.loads(out)['summary']
        assert summary['following_error_max'] < FOLLOWING_ERROR_FAULT
        assert summary['contour_error_max'] < CONTOUR_ERROR_BOUND
        assert summary['final_position_error'] < FINAL_POSITION_BOUND
        # The stall really happened: the stalled node noticed it was late.
        for name in stalled:
            output = cell.process(name).output()
            assert re.search(rf'\[{name}\]: .*late', output), output
    finally:
        assert_stops_cleanly(cell)


MAX_JOINT_VELOCITY = 0.5      # m/s, max_joint_velocity of the sliders in config/
RUNAWAY_SLACK = 1.2            # measured speed above the limit by this: running away


def _joint_arrays(messages):
    """(stamps, positions of rho1 and rho2) of recorded JointState messages."""
    stamps, positions = [], []
    for msg in messages:
        index = {name: i for i, name in enumerate(msg.name)}
        stamps.append(msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec)
        positions.append([msg.position[index['rho1']], msg.position[index['rho2']]])
    return np.array(stamps), np.array(positions)


def _peak_speed(messages) -> float:
    """Largest slider speed (m/s) by finite differences of the measured positions."""
    stamps, positions = _joint_arrays(messages)
    keep = np.concatenate([[True], np.diff(stamps) > 0])
    stamps, positions = stamps[keep], positions[keep]
    return float((np.abs(np.diff(positions, axis=0)) / np.diff(stamps)[:, None]).max())


def _ready_pid(text, name, other_than=None):
    pids = [int(pid) for pid in re.findall(rf'ready: {name} \(pid (\d+)', text)]
    pids = [pid for pid in pids if pid != other_than]
    return pids[-1] if pids else None


# With PKM_SLOW_TESTS=1: in one fresh-clone CI run the trajectory node was in
# fault throughout the wait after ik_node's restart (open, not understood).
@STALLS
def test_bringup_restarts_a_dead_ik_node_and_stops_the_set_when_the_trajectory_node_dies(
        tmp_path):
    """pkm-bringup's death policy (pkm_control/tools/supervision.py), the axes audited."""
    from diagnostic_msgs.msg import DiagnosticStatus
    from sensor_msgs.msg import JointState

    from pkm_control.tools.testing import RosClient
    bringup = Bringup('--architecture', 'orthoglide')
    client = None
    try:
        bringup.wait_ready()
        client = RosClient('bringup_audit')
        states = client.recorder(JointState, 'joint_states', deep_qos(20000))
        statuses = client.recorder(DiagnosticStatus, 'trajectory_status', status_qos())
        assert wait_for(lambda: len(states) > 10, 20.0)
        # The square at 0.1 m/s: some 13 s, windows beyond ik_node's 5 s lead.
        sender = start_send(SQUARE, '--feed', '0.1', '--connect-timeout', '30')
        assert wait_for(lambda: any(values(s).get('state') == 'moving' for s in list(statuses)),
                        60.0), bringup.text()
        time.sleep(0.5)
        ik_pid = _ready_pid(bringup.text(), 'ik_node')
        os.kill(ik_pid, signal.SIGKILL)
        sender.kill()  # nobody else commands: what follows is the policy's doing
        sender.wait()
        # Restarted: a new ik_node talks, the set runs on.
        assert wait_for(lambda: _ready_pid(bringup.text(), 'ik_node', ik_pid) is not None,
                        READY_TIMEOUT, interval=0.1), bringup.text()
        assert 'ik_node killed by SIGKILL; restarting it' in bringup.text()
        # Without ik_node the trajectory node plays what it holds, then stops on
        # the path where the next window is missing; the sliders come to rest.
        assert wait_for(lambda: any(values(s).get('state') == 'paused'
                                    and values(s).get('pause_code') == 'WINDOW_LATE'
                                    for s in list(statuses)), 30.0), \
            [values(s).get('state') for s in list(statuses)[-5:]]
        assert wait_for(lambda: np.ptp(_joint_arrays(list(states)[-100:])[1], axis=0).max()
                        < 1e-6, 10.0)
        assert _peak_speed(list(states)) < MAX_JOINT_VELOCITY * RUNAWAY_SLACK
        assert bringup.proc.poll() is None, bringup.text()
        # The restarted ik_node runs the next path from where the tool stands.
        short = tmp_path / 'short.csv'
        short.write_text('x, y\n0.30, 0.25\n0.40, 0.25\n')
        sender = start_send(str(short), '--feed', '0.1', '--connect-timeout', '30')
        assert wait_for(lambda: values(statuses[-1]).get('state') == 'moving'
                        or sender.poll() is not None, 60.0), bringup.text()
        # The trajectory node killed mid-motion: the drives hold their last
        # command, and pkm-bringup stops the others.
        before = len(states)
        speed_at_kill = _peak_speed(list(states)[-20:])
        os.kill(_ready_pid(bringup.text(), 'trajectory_node'), signal.SIGKILL)
        bringup.proc.wait(30)
        sender.kill()
        text = bringup.text()
        assert bringup.proc.returncode == 1, text
        assert 'trajectory_node killed by SIGKILL; stopping the others' in text
        assert 'all nodes stopped' in text
        after = list(states)[before:]
        assert len(after) > 10
        assert _peak_speed(after) <= max(speed_at_kill, 1e-3) * RUNAWAY_SLACK
    finally:
        bringup.stop()
        if client is not None:
            client.close()


def test_a_hundred_targets_back_to_back_are_each_answered(pkm_nodes):
    from diagnostic_msgs.msg import DiagnosticStatus
    from geometry_msgs.msg import PointStamped
    cell = pkm_nodes('orthoglide', ready_timeout=READY_TIMEOUT)
    client = cell.client
    try:
        verdicts = client.recorder(DiagnosticStatus, 'guard_status', deep_qos())
        publisher = client.node.create_publisher(PointStamped, 'tool_target', deep_qos())
        assert wait_for(lambda: publisher.get_subscription_count() > 0, 20.0)
        time.sleep(0.5)  # let the transient-local history of earlier verdicts arrive
        before = len(verdicts)
        rng = np.random.default_rng(3)
        for x, y in rng.uniform(0.1, 0.9, size=(100, 2)):
            msg = PointStamped()
            msg.header.frame_id = 'workpiece'
            msg.point.x, msg.point.y = float(x), float(y)
            publisher.publish(msg)
        assert wait_for(lambda: len(verdicts) - before >= 100, 60.0), len(verdicts) - before
        answers = [values(v) for v in list(verdicts)[before:]]
        assert len(answers) == 100
        assert all(a['request'] == 'tool_target' for a in answers)
        assert len({a['sequence'] for a in answers}) == 100
        assert all(a['verdict'] in ('accepted', 'rejected') for a in answers)
        assert any(a['verdict'] == 'accepted' for a in answers)
    finally:
        assert_stops_cleanly(cell)


@pytest.mark.parametrize('executor', ['events', 'single'])
def test_the_nodes_run_a_path_planned_on_the_worker_on_either_executor(pkm_nodes, monkeypatch,
                                                                       tmp_path, executor):
    # run_node spins on rclpy's EventsExecutor unless PKM_CONTROL_EXECUTOR
    # says 'single' (ros.common.make_executor).  A path larger than
    # ik_node's INLINE_REQUEST is planned on its worker thread and handed
    # back as a task: on either executor it is answered and run to its end.
    from nav_msgs.msg import Path
    from geometry_msgs.msg import PoseStamped
    from rclpy.serialization import serialize_message

    from pkm_control.ros.ik_node import INLINE_REQUEST
    monkeypatch.setenv('PKM_CONTROL_EXECUTOR', executor)
    angles = np.linspace(0.0, 2.0 * np.pi, 200)
    points = np.c_[0.5 + 0.03 * np.cos(angles), 0.5 + 0.03 * np.sin(angles)]
    path = Path(poses=[PoseStamped() for _ in points])
    for pose, (x, y) in zip(path.poses, points):
        pose.pose.position.x, pose.pose.position.y = float(x), float(y)
    assert len(serialize_message(path)) > INLINE_REQUEST
    circle = str(tmp_path / 'circle.csv')
    np.savetxt(circle, points, delimiter=', ', header='x, y', comments='')
    cell = pkm_nodes('orthoglide', ready_timeout=READY_TIMEOUT)
    try:
        for name, process in cell.processes.items():
            assert f'spinning on the {executor} executor' in process.output(), name
        code, result, stderr = send(circle, '--feed', '0.25')
        assert code == 0, stderr
        assert result['summary']['final_position_error'] < FINAL_POSITION_BOUND
    finally:
        assert_stops_cleanly(cell)
