"""pkm-send against a fake IK node, over real DDS.

The fake (an rclpy node named ``ik_node`` in the test process, in a
namespace of its own) has a ``feed_rate`` parameter (so the standard
parameter service is the real one), answers every tool_path on
guard_status, and for an accepted path plays a motion: tool_state points
along the commanded path displaced by a known offset, trajectory_status
moving -> idle with known following errors, and known lambda values.
pkm-send runs as a separate process (``python -m pkm_control.tools.send``); the
tests check its exit code, the file line it names, and that its summary
reports the figures the fake injected.
"""

import itertools
import json
import math
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from pkm_control.tools.testing import RosClient

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

pytest.importorskip('rclpy')

from diagnostic_msgs.msg import DiagnosticStatus, KeyValue  # noqa: E402
from geometry_msgs.msg import PointStamped  # noqa: E402
from nav_msgs.msg import Path  # noqa: E402
from rcl_interfaces.msg import SetParametersResult  # noqa: E402
from rclpy.node import Node  # noqa: E402
from std_msgs.msg import Float64MultiArray  # noqa: E402
from std_srvs.srv import Trigger  # noqa: E402

from pkm_control.contract import Topic  # noqa: E402
from pkm_control.ros.common import STATUS_QOS  # noqa: E402
from pkm_control.tools.send.report import AT_REST_BAND, rest_start  # noqa: E402

_namespaces = itertools.count()

OFFSET = 2e-4               # m, lateral offset of the fake's tool points
FOLLOWING_ERRORS = (1e-5, 3e-5, 2e-5)
LAMBDAS = ((1.10, 0.90), (1.25, 0.80), (1.05, 0.95))  # (lambda1, lambda2)
START = (0.15, 0.10)        # fake tool position before the path (m, {w})
SETTLING_START = 2e-5       # m, the fake's error at the end of the command ...
SETTLING_TAU = 0.03         # s, ... decaying with this time constant

# A program whose pose k is easy to count: linear moves only.
GCODE = """%
(test program: a 100 mm square, poses 0..4 on lines 4..8)
G21 G90
G0 X200 Y150
G1 X300 F600
Y250
X200
Y150
%
"""
GCODE_POSE_LINES = [4, 5, 6, 7, 8]
GCODE_LENGTH = 0.4

CSV = """# header comment
x, y

0.20, 0.15
0.30, 0.15  # second point
0.30, 0.25
"""
CSV_POSE_LINES = [4, 5, 6]


def kv(values):
    return [KeyValue(key=k, value=v) for k, v in values.items()]


class FakeIkNode(Node):
    """Answers tool_path like the IK node and plays the motion of an accepted path."""

    def __init__(self, context, namespace, mode, reject_segment=0, refuse_feed_above=1.0,
                 trajectory_state='idle', spacing=0.004, settling=None):
        super().__init__('ik_node', namespace=namespace, context=context)
        self.mode = mode
        self.settling = settling
        self.end = None
        self.ticks_idle = 0
        self.trajectory_state = trajectory_state
        self.spacing = spacing
        self.stops = []
        self.create_service(Trigger, 'trajectory_node/stop', self._on_stop)
        self.reject_segment = reject_segment
        self.refuse_feed_above = refuse_feed_above
        self.sequence = 0
        self.paths = []
        self.feeds_set = []
        self.declare_parameter('feed_rate', 0.05)
        self.add_on_set_parameters_callback(self._on_set)
        self.guard = self.create_publisher(DiagnosticStatus, 'guard_status', STATUS_QOS)
        self.status = self.create_publisher(DiagnosticStatus, 'trajectory_status', STATUS_QOS)
        self.tool = self.create_publisher(PointStamped, 'tool_state', 10)
        self.metrics = self.create_publisher(Float64MultiArray, Topic.TOOL_STATE_METRICS, 10)
        self.create_subscription(Path, 'tool_path', self._on_path, 10)
        self.position = np.array(START)
        self.samples = []
        self.step = 0
        self.state = 'idle'
        self.create_timer(0.01, self._tick)
        # A stale verdict from an earlier request: transient local, so
        # pkm-send receives it on connecting and must not take it for its own.
        self.sequence = 1
        stale = 'rejected' if mode == 'accept' else 'accepted'
        self._verdict(stale, 'OUTSIDE_WORK_AREA' if stale == 'rejected' else 'OK',
                      'stale verdict of an earlier request', segment=1)

    def _on_stop(self, request, response):
        self.stops.append(time.monotonic())
        self.samples = []
        self.state = 'holding'
        self._publish_status('holding', 0.5, 0.0)
        response.success = True
        response.message = 'stopping'
        return response

    def _on_set(self, params):
        for param in params:
            if param.name == 'feed_rate':
                if not 0.0 < param.value <= self.refuse_feed_above:
                    return SetParametersResult(
                        successful=False,
                        reason=f'feed_rate must be in (0, {self.refuse_feed_above}] m/s, '
                               f'got {param.value}')
                self.feeds_set.append(param.value)
        return SetParametersResult(successful=True)

    def _verdict(self, verdict, code, message, **extra):
        values = {'verdict': verdict, 'code': code, 'request': 'tool_path',
                  'sequence': str(self.sequence), 'index': '-1', 'segment': '-1',
                  'x': 'nan', 'y': 'nan'}
        values.update({k: (repr(float(v)) if isinstance(v, float) else str(v))
                       for k, v in extra.items()})
        self.guard.publish(DiagnosticStatus(level=DiagnosticStatus.OK if verdict == 'accepted'
                                            else DiagnosticStatus.ERROR,
                                            name='ik_node', message=message, values=kv(values)))

    def _publish_status(self, state, progress, following, fault=''):
        self.status.publish(DiagnosticStatus(name='trajectory_node', message=state, values=kv({
            'state': state, 'progress': repr(progress), 'following_error': repr(following),
            'tracking_lag': '0.0', 'last_fault': fault})))

    def _on_path(self, msg):
        self.sequence += 1
        poses = np.array([[p.pose.position.x, p.pose.position.y] for p in msg.poses])
        self.paths.append((msg.header.frame_id, poses))
        if self.mode == 'silent':
            return
        if self.mode == 'reject':
            point = poses[self.reject_segment]
            self._verdict('rejected', 'LAMBDA_ABOVE_MAX',
                          f'segment to pose {self.reject_segment}: lambda1 3.2 > 3.0',
                          index=7, segment=self.reject_segment, x=float(point[0]),
                          y=float(point[1]))
            return
        feed = self.get_parameter('feed_rate').value
        self._verdict('accepted', 'OK', 'path admitted', feed_rate=float(feed),
                      feed_limited='false', duration=1.0, path_length=0.5,
                      lambda_min_seen=0.8, lambda_max_seen=1.25)
        # Tool points every ~4 mm along start -> poses, displaced OFFSET
        # to the left of their segment; the last point exactly at the end.
        vertices = np.vstack([self.position, poses])
        samples = []
        for a, b in zip(vertices[:-1], vertices[1:]):
            length = math.hypot(*(b - a))
            normal = np.array([-(b - a)[1], (b - a)[0]]) / length
            for t in np.linspace(0.0, 1.0, max(2, int(length / self.spacing)), endpoint=False):
                samples.append(a + t * (b - a) + OFFSET * normal)
        samples.append(vertices[-1])
        self.samples = samples
        self.step = 0
        self.state = 'moving' if self.mode == 'accept' else 'faulting'

    def _tick(self):
        # Like the trajectory node: its state at 10 Hz, besides every change.
        self.ticks = getattr(self, 'ticks', 0) + 1
        if self.ticks % 10 == 0 and not self.samples:
            state = self.trajectory_state if self.state == 'idle' else self.state
            self._publish_status(state, 0.0, 0.0, 'feedback lost' if state == 'fault' else '')
        if self.state in ('moving', 'faulting') and self.samples:
            if self.step == 0:
                self._publish_status('moving', 0.0, 0.0)
            self.position = self.samples[min(self.step, len(self.samples) - 1)]
            progress = self.step / (len(self.samples) - 1)
            self.metrics.publish(Float64MultiArray(data=list(LAMBDAS[self.step % 3]) + [0.5, 0.5]))
            if self.step % 5 == 0:
                self._publish_status('moving', progress, FOLLOWING_ERRORS[self.step // 5 % 3])
            if self.state == 'faulting' and self.step >= len(self.samples) // 3:
                self._publish_status('fault', progress, 0.002,
                                     'following error 0.002 m > max_following_error 0.001 m')
                self.state = 'fault'
                self.samples = []
            elif self.step >= len(self.samples) - 1:
                self._publish_status('idle', 1.0, 0.0)
                self.state = 'idle'
                self.end = np.array(self.samples[-1])
                self.ticks_idle = 0
                self.samples = []
            self.step += 1
        elif self.state == 'idle' and self.end is not None and self.settling is not None:
            # Like drives after the command has ended: a decaying error, or
            # a dither that never settles.
            self.ticks_idle += 1
            if self.settling == 'decay':
                offset = SETTLING_START * math.exp(-0.01 * self.ticks_idle / SETTLING_TAU)
            else:
                offset = 5e-6 * (-1) ** self.ticks_idle
            self.position = self.end + np.array([offset, 0.0])
        msg = PointStamped()
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.point.x, msg.point.y = float(self.position[0]), float(self.position[1])
        self.tool.publish(msg)


@pytest.fixture
def ros():
    client = RosClient('send_test_client')
    yield client
    client.close()


@pytest.fixture
def fake(ros):
    nodes = []

    def start(mode, **kwargs):
        namespace = f'/send_test_{os.getpid()}_{next(_namespaces)}'
        node = FakeIkNode(ros.context, namespace, mode, **kwargs)
        nodes.append(node)
        ros.executor.add_node(node)
        return node
    yield start
    for node in nodes:
        ros.executor.remove_node(node)
        node.destroy_node()


def pkm_send(*args, timeout=60.0):
    # The fake IK node here answers tool_path: G-code files go as 2D tool
    # paths (--as-path); the part-program mode (tool_program) is tested over
    # the node set in test_program_node.py.
    if any(str(a).endswith('.nc') for a in args):
        args = (*args, '--as-path')
    env = dict(os.environ, PYTHONUNBUFFERED='1')
    env['PYTHONPATH'] = REPO + os.pathsep + env.get('PYTHONPATH', '')
    proc = subprocess.run([sys.executable, '-m', 'pkm_control.tools.send', *args], env=env,
                          cwd=REPO, capture_output=True, text=True, timeout=timeout)
    return proc


def write(tmp_path, name, text):
    path = tmp_path / name
    path.write_text(text)
    return str(path)


def result_of(proc):
    assert proc.stdout.strip(), proc.stderr
    return json.loads(proc.stdout.strip().splitlines()[-1])


# ---------------------------------------------------------------- no DDS

@pytest.mark.filterwarnings('ignore::pytest.PytestUnraisableExceptionWarning')
def test_an_interrupt_swallowed_where_it_was_raised_is_raised_again_once():
    # A KeyboardInterrupt raised in a finaliser only prints "Exception
    # ignored": pkm-send's wait loops raise it again (Interrupt.raise_if_lost)
    # so that Ctrl-C still stops the motion, and only until it is handled.
    from pkm_control.tools.exits import Interrupt

    class Finaliser:
        def __del__(self):
            signal.raise_signal(signal.SIGINT)  # the handler raises here, inside __del__

    previous = signal.getsignal(signal.SIGINT), signal.getsignal(signal.SIGTERM)
    try:
        Interrupt.install()
        Interrupt.raise_if_lost()  # no signal: nothing
        Finaliser()  # pytest reports the swallowed exception as a warning (ignored)
        with pytest.raises(KeyboardInterrupt) as raised:
            Interrupt.raise_if_lost()
        assert Interrupt.caused(raised.value)
        Interrupt.raise_if_lost()  # handled: not again
        Interrupt.install()  # a new run starts clean
        Interrupt.raise_if_lost()
    finally:
        signal.signal(signal.SIGINT, previous[0])
        signal.signal(signal.SIGTERM, previous[1])


def test_an_interrupt_that_pybind11_turned_into_a_runtime_error_is_still_the_interrupt():
    # Ctrl-C while rclpy's C++ converts a message comes out as that call's
    # RuntimeError: after the signal it is the interrupt, before it a bug.
    from pkm_control.tools.exits import Interrupt
    previous = signal.getsignal(signal.SIGINT), signal.getsignal(signal.SIGTERM)
    try:
        Interrupt.install()
        mangled = RuntimeError("Unable to convert call argument '0' to Python object")
        assert not Interrupt.caused(mangled)
        with pytest.raises(KeyboardInterrupt):
            signal.raise_signal(signal.SIGINT)
        assert Interrupt.caused(mangled) and Interrupt.caused(KeyboardInterrupt())
        assert not Interrupt.caused(ValueError())
    finally:
        signal.signal(signal.SIGINT, previous[0])
        signal.signal(signal.SIGTERM, previous[1])


def test_rest_start_needs_enough_points_over_the_window_within_the_band():
    times = [0.01 * k for k in range(20)]
    decaying = [(1e-4 * math.exp(-k / 3.0), 0.0) for k in range(20)]
    begin = rest_start(times, decaying, band=1e-6, count=5, window=0.04)
    assert begin is not None
    newest = decaying[-1][0]
    assert all(abs(x - newest) <= 1e-6 for x, _ in decaying[begin:])
    assert abs(decaying[begin - 1][0] - newest) > 1e-6
    # Too short a window, too few points, or still moving: not at rest.
    assert rest_start(times[:3], [(0.0, 0.0)] * 3, band=1e-6, count=5, window=0.0) is None
    assert rest_start([0.0, 0.001, 0.002, 0.003, 0.004], [(0.0, 0.0)] * 5,
                      band=1e-6, count=5, window=0.05) is None
    moving = [(1e-5 * k, 0.0) for k in range(20)]
    assert rest_start(times, moving, band=1e-6, count=5, window=0.05) is None
    assert rest_start([], [], band=1e-6, count=5, window=0.05) is None


def test_file_error_exits_2_with_the_line_and_word(tmp_path):
    program = write(tmp_path, 'bad.nc', 'G21\nG0 X0 Y0\nG1 X10 Z-1 F100\n')
    proc = pkm_send(program, '--json')
    assert proc.returncode == 2, proc.stderr
    assert f'{program}:3:' in proc.stderr and 'Z-1' in proc.stderr
    result = result_of(proc)
    assert result['result'] == 'error' and result['line'] == 3 and result['word'] == 'Z-1'


def test_usage_error_exits_2(tmp_path):
    program = write(tmp_path, 'p.csv', '0,0\n0.1,0\n')
    assert pkm_send(program, '--feed', '-1').returncode == 2
    assert pkm_send().returncode == 2


# ------------------------------------------------------- against the fake

def test_rejection_prints_code_reason_and_the_gcode_line(tmp_path, fake):
    node = fake('reject', reject_segment=2)
    program = write(tmp_path, 'square.nc', GCODE)
    proc = pkm_send(program, '--namespace', node.get_namespace(), '--json')
    assert proc.returncode == 3, proc.stderr
    assert 'LAMBDA_ABOVE_MAX' in proc.stderr and 'lambda1 3.2 > 3.0' in proc.stderr
    # Segment 2 ends at pose 2, written on line 6 of the file.
    assert f'{program}:6: Y250' in proc.stderr
    result = result_of(proc)
    assert result['result'] == 'rejected' and result['code'] == 'LAMBDA_ABOVE_MAX'
    assert result['line'] == GCODE_POSE_LINES[2] and result['segment'] == 2
    # The sent poses are the program's points in metres, frame '' ({w}).
    frame, poses = node.paths[-1]
    assert frame == ''
    np.testing.assert_allclose(poses, [[0.2, 0.15], [0.3, 0.15], [0.3, 0.25], [0.2, 0.25],
                                       [0.2, 0.15]], atol=1e-12)
    # F600 mm/min programmed: the fake's feed_rate was set to 0.01 m/s first.
    assert node.feeds_set == [pytest.approx(0.01)]


def test_rejection_of_the_approach_names_the_first_motion(tmp_path, fake):
    node = fake('reject', reject_segment=0)
    program = write(tmp_path, 'path.csv', CSV)
    proc = pkm_send(program, '--namespace', node.get_namespace(), '--json')
    assert proc.returncode == 3, proc.stderr
    assert result_of(proc)['line'] == CSV_POSE_LINES[0]
    assert 'approach' in proc.stderr
    assert node.feeds_set == []  # a CSV programs no feed


def test_accepted_path_runs_to_the_end_and_the_summary_reports_what_happened(tmp_path, fake):
    node = fake('accept')
    program = write(tmp_path, 'square.nc', GCODE)
    plot = str(tmp_path / 'run.png')
    proc = pkm_send(program, '--namespace', node.get_namespace(), '--json', '--plot', plot)
    assert proc.returncode == 0, proc.stderr
    result = result_of(proc)
    assert result['result'] == 'done', result
    summary = result['summary']
    # Contour error: the fake displaced its tool points by OFFSET from the
    # commanded path (approach from START included).
    assert summary['contour_error_max'] == pytest.approx(OFFSET, rel=0.02)
    assert 0.5 * OFFSET < summary['contour_error_rms'] <= OFFSET * 1.02
    assert summary['following_error_max'] == pytest.approx(max(FOLLOWING_ERRORS))
    assert summary['lambda_min'] == pytest.approx(min(l2 for _, l2 in LAMBDAS))
    assert summary['lambda_max'] == pytest.approx(max(l1 for l1, _ in LAMBDAS))
    assert summary['path_length'] == pytest.approx(GCODE_LENGTH)
    start_to_first = math.hypot(0.2 - START[0], 0.15 - START[1])
    assert summary['approach_length'] == pytest.approx(start_to_first)
    assert summary['distance_done'] == pytest.approx(GCODE_LENGTH + start_to_first, abs=1e-6)
    assert summary['final_position_error'] < 1e-9
    assert summary['feed_rate'] == pytest.approx(0.01)
    assert summary['samples'] > 100
    assert 0.0 < summary['time'] < 30.0
    # The stale rejection the fake published before pkm-send connected
    # was ignored: pkm-send followed the path.
    with open(plot, 'rb') as handle:
        assert handle.read(8) == b'\x89PNG\r\n\x1a\n'


def test_the_final_position_is_read_once_the_tool_has_come_to_rest(tmp_path, fake):
    node = fake('accept', settling='decay')
    program = write(tmp_path, 'square.nc', GCODE)
    proc = pkm_send(program, '--namespace', node.get_namespace(), '--json')
    assert proc.returncode == 0, proc.stderr
    summary = result_of(proc)['summary']
    assert summary['at_rest'] is True
    # The fake's error decays from 20 um: at rest within the band, some
    # time constants after the command ended.
    assert summary['final_position_error'] < AT_REST_BAND
    assert summary['settling_time'] > SETTLING_TAU


def test_a_tool_that_never_comes_to_rest_is_reported_not_at_rest(tmp_path, fake):
    node = fake('accept', settling='dither')
    program = write(tmp_path, 'square.nc', GCODE)
    proc = pkm_send(program, '--namespace', node.get_namespace())
    assert proc.returncode == 0, proc.stderr
    assert 'did not come to rest' in proc.stderr
    assert 'not at rest' in proc.stdout


def test_feed_option_overrides_the_file_and_human_summary(tmp_path, fake):
    node = fake('accept')
    program = write(tmp_path, 'square.nc', GCODE)
    proc = pkm_send(program, '--namespace', node.get_namespace(), '--feed', '0.02')
    assert proc.returncode == 0, proc.stderr
    assert node.feeds_set == [pytest.approx(0.02)]
    assert 'contour error' in proc.stdout and 'lambda met' in proc.stdout
    assert '[' in proc.stderr and '/0.' in proc.stderr  # a progress line was shown


def test_refused_feed_exits_3_with_the_nodes_reason(tmp_path, fake):
    node = fake('accept', refuse_feed_above=0.5)
    program = write(tmp_path, 'square.nc', GCODE)
    proc = pkm_send(program, '--namespace', node.get_namespace(), '--feed', '0.9', '--json')
    assert proc.returncode == 3, proc.stderr
    result = result_of(proc)
    assert result['code'] == 'FEED_REFUSED' and '(0, 0.5]' in result['reason']
    assert node.paths == []  # nothing was sent


def test_trajectory_fault_exits_4_with_the_fault(tmp_path, fake):
    node = fake('fault')
    program = write(tmp_path, 'path.csv', CSV)
    proc = pkm_send(program, '--namespace', node.get_namespace(), '--json', '--quiet')
    assert proc.returncode == 4, proc.stderr
    result = result_of(proc)
    assert result['code'] == 'TRAJECTORY_FAULT' and 'max_following_error' in result['reason']
    assert result['summary']['samples'] > 0


def test_no_verdict_times_out_with_5(tmp_path, fake):
    node = fake('silent')
    program = write(tmp_path, 'path.csv', CSV)
    proc = pkm_send(program, '--namespace', node.get_namespace(), '--json',
                    '--verdict-timeout', '1')
    assert proc.returncode == 5, proc.stderr
    assert result_of(proc)['code'] == 'NO_VERDICT'
    assert len(node.paths) == 1


def test_no_node_set_times_out_with_5(tmp_path):
    program = write(tmp_path, 'path.csv', CSV)
    proc = pkm_send(program, '--namespace', f'/nobody_{os.getpid()}', '--json',
                    '--connect-timeout', '1')
    assert proc.returncode == 5
    assert result_of(proc)['code'] == 'NO_IK_NODE'


def test_record_writes_an_mcap_that_standard_readers_decode(tmp_path, fake):
    reader = pytest.importorskip('mcap_ros2.reader',
                                 reason='optional extra: pip install .[record]')
    node = fake('accept')
    program = write(tmp_path, 'square.nc', GCODE)
    bag = str(tmp_path / 'run.mcap')
    proc = pkm_send(program, '--namespace', node.get_namespace(), '--quiet', '--record', bag)
    assert proc.returncode == 0, proc.stderr
    by_topic = {}
    for item in reader.read_ros2_messages(bag):
        by_topic.setdefault(item.channel.topic, []).append(item)
    ns = node.get_namespace()
    paths = by_topic[f'{ns}/tool_path']
    assert len(paths) == 1 and paths[0].schema.name == 'nav_msgs/msg/Path'
    np.testing.assert_allclose(
        [(p.pose.position.x, p.pose.position.y) for p in paths[0].ros_msg.poses],
        [(0.2, 0.15), (0.3, 0.15), (0.3, 0.25), (0.2, 0.25), (0.2, 0.15)], atol=1e-12)
    verdicts = [{kv.key: kv.value for kv in m.ros_msg.values}
                for m in by_topic[f'{ns}/guard_status']]
    assert any(v['verdict'] == 'accepted' for v in verdicts)
    states = [{kv.key: kv.value for kv in m.ros_msg.values}['state']
              for m in by_topic[f'{ns}/trajectory_status']]
    assert 'moving' in states and states[-1] == 'idle'
    assert len(by_topic[f'{ns}/tool_state']) > 50


@pytest.mark.parametrize('state', ['holding', 'fault'])
def test_trajectory_node_holding_or_in_fault_fails_before_sending(tmp_path, fake, state):
    node = fake('accept', trajectory_state=state)
    program = write(tmp_path, 'path.csv', CSV)
    proc = pkm_send(program, '--namespace', node.get_namespace(), '--json')
    assert proc.returncode == 4, proc.stderr
    result = result_of(proc)
    assert result['code'] == 'TRAJECTORY_NOT_READY' and 'reset' in result['reason']
    assert node.paths == []


# A parent that ignores SIGINT (a background job of a non-interactive
# shell, some CI runners) passes SIG_IGN on through exec; Ctrl-C must stop
# the motion all the same.
IGNORING_SIGINT = ('import os, signal, sys; signal.signal(signal.SIGINT, signal.SIG_IGN); '
                   'os.execv(sys.executable, [sys.executable, *sys.argv[1:]])')


@pytest.mark.parametrize('inherited', ['default', 'ignored'])
def test_ctrl_c_during_the_motion_calls_stop_and_exits_130(tmp_path, fake, inherited):
    node = fake('accept', spacing=0.0005)  # about 10 s of motion
    program = write(tmp_path, 'square.nc', GCODE)
    env = dict(os.environ, PYTHONUNBUFFERED='1')
    env['PYTHONPATH'] = REPO + os.pathsep + env.get('PYTHONPATH', '')
    launcher = [sys.executable] + (['-c', IGNORING_SIGINT] if inherited == 'ignored' else [])
    proc = subprocess.Popen([*launcher, '-m', 'pkm_control.tools.send', program, '--as-path',
                             '--namespace', node.get_namespace()], env=env, cwd=REPO, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        for line in proc.stderr:
            if 'accepted' in line:
                break
        deadline = time.monotonic() + 10.0
        while node.state != 'moving' and time.monotonic() < deadline:
            time.sleep(0.01)
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=20)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, err
    assert len(node.stops) == 1 and 'stop' in err


def test_a_program_progress_line_counts_the_program_time_without_the_pauses():
    from pkm_control.contract import ProgramKey
    from pkm_control.tools.send.program import program_progress
    values = {ProgramKey.STATE: 'running', ProgramKey.LINE: 72, ProgramKey.TOOL: 2,
              ProgramKey.SPINDLE: 15000.0, ProgramKey.COOLANT: 2}
    line = program_progress(values, 80.0, 2.5, 89.6)
    assert line == ('running line 72  77.5 of 89.6 s planned + 2.5 s paused  tool T2  '
                    'spindle 15000.0  coolant 2')
    assert 'paused' not in program_progress(values, 80.0, 0.0, 89.6)
    # Timed ahead as it runs: no planned total, and no 'nan' shown for it.
    streamed = program_progress(values, 80.0, 0.0, math.nan)
    assert '80.0 s (timed ahead as it runs)' in streamed and 'nan' not in streamed


def test_the_share_shown_is_of_the_verdicts_duration_never_of_one_window():
    from pkm_control.contract import TrajectoryKey
    from pkm_control.tools.send.progress import progress_line
    from pkm_control.tools.send.report import RunRecord
    record = RunRecord([(0.0, 0.0), (1.0, 0.0)])
    record.planned_duration = 10.0
    # The follower is 90 % through the window it holds, 2.5 s into 10 s.
    record.add_trajectory_status({TrajectoryKey.STATE: 'moving', TrajectoryKey.PATH_TIME: 2.5,
                                  TrajectoryKey.PROGRESS: 0.9})
    assert record.progress == 0.25 and progress_line(record).endswith('moving 25%')
    # Timed ahead as it runs: the verdict has no duration, and no share is shown.
    streamed = RunRecord([(0.0, 0.0), (1.0, 0.0)])
    streamed.planned_duration = math.nan
    streamed.add_trajectory_status({TrajectoryKey.STATE: 'moving', TrajectoryKey.PATH_TIME: 2.5,
                                    TrajectoryKey.PROGRESS: 0.9})
    assert streamed.progress is None and progress_line(streamed).endswith('moving')


def test_a_stop_by_someone_else_mid_path_exits_4(tmp_path, fake):
    node = fake('accept', spacing=0.0005)
    program = write(tmp_path, 'square.nc', GCODE)
    env = dict(os.environ, PYTHONUNBUFFERED='1')
    env['PYTHONPATH'] = REPO + os.pathsep + env.get('PYTHONPATH', '')
    proc = subprocess.Popen([sys.executable, '-m', 'pkm_control.tools.send', program,
                             '--as-path', '--namespace', node.get_namespace(), '--json'],
                            env=env, cwd=REPO, text=True, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE)
    try:
        deadline = time.monotonic() + 20.0
        while node.step < 50 and time.monotonic() < deadline:
            time.sleep(0.01)
        node._on_stop(Trigger.Request(), Trigger.Response())  # as a ~/stop call would
        out, err = proc.communicate(timeout=20)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 4, err
    result = json.loads(out.strip().splitlines()[-1])
    assert result['code'] == 'MOTION_STOPPED' and result['summary']['samples'] >= 40
