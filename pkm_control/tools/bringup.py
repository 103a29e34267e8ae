"""pkm-bringup: start the node set for one machine and supervise it.

Starts ``sim_axes_node``, ``trajectory_node`` and ``ik_node`` as separate
processes with the machine's parameter file, waits until each one talks
(``joint_states``, ``trajectory_status``, ``tool_state``), prints one line
per node when it is ready, streams the nodes' warnings and errors, and
shuts every node down cleanly on Ctrl-C, on SIGTERM, or as soon as one of
them dies (saying which and how).  With ``--run FILE`` it sends a tool path
with ``pkm-send`` once everything is ready and exits with the sender's exit
code when the path is done.  With ``--view`` it starts ``view_node`` too (the
live view on ``markers``: ``rviz2 -d config/pkm_view.rviz``).  With
``--home`` it homes the drives (``sim_axes_node/home``) once the nodes are
ready, and waits until every joint is homed (or reports why homing failed)
before ``--run`` or supervising.  When a node dies once the set is ready,
:mod:`pkm_control.tools.supervision` decides: ik_node and view_node are
restarted (at most three times a minute), the death of trajectory_node or
sim_axes_node stops the others.  While the drives are not homed, ik_node
publishes no ``tool_state``; its ``/diagnostics`` then says it is ready.

    pkm-bringup --architecture orthoglide
    pkm-bringup --params-file my_machine.yaml --namespace cell1
    pkm-bringup --architecture biglide2 --run examples/demo_part.nc
    pkm-bringup --no-sim          # real drives publish joint_states instead
    pkm-bringup --view            # and the live view for RViz
    pkm-bringup --home            # home the drives first (start_homed false)
"""

from __future__ import annotations

import argparse
import collections
import os
import signal
import subprocess
import sys
import threading
import time

import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import PointStamped
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger
from visualization_msgs.msg import MarkerArray

from pkm_control.contract import DriveHomingState, DriveKey, Service, Topic
from pkm_control.machine import preset_names
from pkm_control.ros.common import STATUS_QOS, machine_params
from pkm_control.tools.exits import ExitCode, epilog
from pkm_control.tools.supervision import DeathAction, RestartBudget

# Start order: the axes first, so that the others find feedback at once.
NODES = (
    ('sim_axes_node', 'pkm_control.ros.sim_axes_node'),
    ('trajectory_node', 'pkm_control.ros.trajectory_node'),
    ('ik_node', 'pkm_control.ros.ik_node'),
)
# A node is ready when this topic carries its first message: (topic, type, QoS).
# trajectory_status is transient local, so a status sent before the watcher
# matched still counts; the streams are volatile (depth 10).
READY_TOPIC = {
    'sim_axes_node': (Topic.JOINT_STATES, JointState, 10),
    'trajectory_node': (Topic.TRAJECTORY_STATUS, DiagnosticStatus, STATUS_QOS),
    'ik_node': (Topic.TOOL_STATE, PointStamped, 10),
    'view_node': (Topic.MARKERS, MarkerArray, 10),
}
# Started with --view, after the node set: the live view for RViz or Foxglove.
VIEW_NODE = ('view_node', 'pkm_control.ros.view_node')
SEVERE_MARKERS = ('[WARN]', '[ERROR]', '[FATAL]', 'Traceback', 'Error:', 'Exception')
# pkm-bringup's own exit statuses; with --run it exits with pkm-send's.
BRINGUP_EXIT_CODES = (ExitCode.DONE, ExitCode.NODE_DIED, ExitCode.USAGE, ExitCode.NOT_READY)


class NodeProcess:
    """One node in its own process, its output kept and its warnings echoed."""

    def __init__(self, name, module, ros_args, log_dir, echo, log_mode='w'):
        self.name = name
        self.module, self.ros_args, self.log_dir = module, list(ros_args), log_dir
        self.log_path = os.path.join(log_dir, f'{name}.log')
        self.tail = collections.deque(maxlen=20)
        self._echo = echo
        self._log_mode = log_mode
        cmd = [sys.executable, '-m', module, '--ros-args', *ros_args]
        env = dict(os.environ, PYTHONUNBUFFERED='1')
        self.proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                     stdin=subprocess.DEVNULL, env=env, text=True,
                                     start_new_session=True)  # Ctrl-C reaches us, not them
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self):
        in_traceback = False
        with open(self.log_path, self._log_mode) as log:
            for line in self.proc.stdout:
                log.write(line)
                log.flush()
                line = line.rstrip('\n')
                self.tail.append(line)
                in_traceback = in_traceback or line.startswith('Traceback')
                if in_traceback or any(marker in line for marker in SEVERE_MARKERS):
                    self._echo(f'[{self.name}] {line}')

    def restarted(self) -> 'NodeProcess':
        """The same node started again with the same arguments, its log appended to."""
        return NodeProcess(self.name, self.module, self.ros_args, self.log_dir, self._echo,
                           log_mode='a')

    @property
    def returncode(self):
        """The process's exit code, None while it runs."""
        return self.proc.poll()

    def describe_exit(self) -> str:
        """How the process ended ('exited with code 1', 'killed by SIGKILL'), for people."""
        code = self.proc.returncode
        if code is None:
            return 'still running'
        if code < 0:
            return f'killed by {signal.Signals(-code).name}'
        return f'exited with code {code}'

    def stop(self, timeout: float = 5.0) -> None:
        """SIGINT (the nodes shut down cleanly on it), SIGKILL after ``timeout``."""
        stop_process(self.proc, timeout)
        self._reader.join(timeout=1.0)


def stop_process(proc: subprocess.Popen, timeout: float) -> int:
    """SIGINT ``proc``, SIGKILL it if it is still running after ``timeout`` s; exit code."""
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
    return proc.returncode


def parse_args(argv):
    """pkm-bringup's command line."""
    parser = argparse.ArgumentParser(
        prog='pkm-bringup', description='Start and supervise the pkm_control node set.',
        epilog=epilog(BRINGUP_EXIT_CODES) + '; with --run, the exit code of pkm-send')
    parser.add_argument('--architecture', choices=preset_names(), default='orthoglide',
                        help='machine preset (default orthoglide); selects config/<name>.yaml')
    parser.add_argument('--params-file', help='machine parameter file, loaded after '
                        'config/common.yaml (default: the preset\'s config/<architecture>.yaml)')
    parser.add_argument('--namespace', default='', help='ROS namespace of the node set')
    parser.add_argument('--no-sim', action='store_true',
                        help='do not start sim_axes_node (real drives provide joint_states)')
    parser.add_argument('--ideal-axes', action='store_true',
                        help='simulated axes without lag (feedback equals command)')
    parser.add_argument('--view', action='store_true', help='also start view_node (markers '
                        'for RViz or Foxglove: rviz2 -d config/pkm_view.rviz)')
    parser.add_argument('--run', metavar='FILE', help='send this tool path (CSV or G-code) '
                        'with pkm-send once ready, then shut down')
    parser.add_argument('--send-args', default='',
                        help='extra pkm-send options for --run, as one string')
    parser.add_argument('--home', action='store_true',
                        help='home the drives (sim_axes_node/home) once the nodes are ready, '
                        'and wait until they are homed')
    parser.add_argument('--home-timeout', type=float, default=120.0,
                        help='seconds to wait for the homing to end (default 120)')
    parser.add_argument('--ready-timeout', type=float, default=30.0,
                        help='seconds to wait for every node to talk (default 30)')
    parser.add_argument('--log-dir', help='folder for the nodes\' full output '
                        '(default: under ROS_LOG_DIR or a temporary folder)')
    return parser.parse_args(argv)


def namespace_arg(namespace: str):
    """The ``--ros-args`` remapping that puts a node in ``namespace`` ([] for the root)."""
    namespace = namespace.strip('/')
    return ['-r', f'__ns:=/{namespace}'] if namespace else []


class Supervisor:
    """Starts the nodes, watches them, and takes them down together."""

    def __init__(self, args):
        self.args = args
        self.params_args = machine_params(args.architecture, args.params_file)
        self.params_file = self.params_args[-1]
        base = args.log_dir or os.environ.get('ROS_LOG_DIR') or '/tmp'
        self.log_dir = args.log_dir or os.path.join(base, f'pkm_bringup_{os.getpid()}')
        os.makedirs(self.log_dir, exist_ok=True)
        self.nodes = []
        self.budget = RestartBudget()
        self._print_lock = threading.Lock()
        self._stopping = False

    def say(self, text: str) -> None:
        """One line on stderr, whole even when the nodes' readers echo at once."""
        with self._print_lock:
            print(text, file=sys.stderr, flush=True)

    def start(self) -> None:
        """Start every node with the machine's parameter files, the axes first."""
        ros_args = [*self.params_args, *namespace_arg(self.args.namespace)]
        if self.args.params_file is None:
            # The preset's file names its architecture; say it again so that
            # a copied file cannot silently start another machine.
            ros_args += ['-p', f'architecture:={self.args.architecture}']
        for name, module in NODES:
            if name == 'sim_axes_node' and self.args.no_sim:
                continue
            extra = ['-p', 'ideal:=true'] if name == 'sim_axes_node' and self.args.ideal_axes \
                else []
            self.nodes.append(NodeProcess(name, module, ros_args + extra, self.log_dir, self.say))
        if self.args.view:
            self.nodes.append(NodeProcess(*VIEW_NODE, ros_args, self.log_dir, self.say))
        self.say(f'[bringup] started {", ".join(n.name for n in self.nodes)} with '
                 f'{self.params_file} (logs in {self.log_dir})')

    def dead_node(self):
        """A started node that has exited, or None."""
        for node in self.nodes:
            if node.returncode is not None:
                return node
        return None

    def report_death(self, node, what: str = 'shutting the others down') -> None:
        """Say which node died and how, what follows, and the last lines it wrote."""
        self.say(f'[bringup] {node.name} {node.describe_exit()}; {what}')
        for line in list(node.tail)[-8:]:
            self.say(f'[bringup]   {node.name}: {line}')

    def handle_death(self, node) -> bool:
        """Apply the death policy to ``node``, which has exited; True if the set runs on.

        Restarted, the node must talk again within ``--ready-timeout``: one that
        cannot start again stops the set.
        """
        action, what = self.budget.decide(node.name, time.monotonic())
        self.report_death(node, what)
        if action is not DeathAction.RESTART or self._stopping:
            return False
        fresh = node.restarted()
        self.nodes[self.nodes.index(node)] = fresh
        self.say(f'[bringup] restarted {fresh.name} (pid {fresh.proc.pid})')
        return self.wait_ready([fresh])

    def wait_ready(self, nodes=None) -> bool:
        """True once every node of ``nodes`` (default: all started) has published its ready topic.

        A death of any node meanwhile ends the wait (False): a set that cannot
        start is not supervised.
        """
        rclpy.init(args=['--ros-args', *namespace_arg(self.args.namespace)])
        watcher = Node('pkm_bringup_watch')
        pending = {n.name: n for n in (self.nodes if nodes is None else nodes)}
        started = time.monotonic()
        subscriptions = []

        def ready(name):
            def callback(_msg):
                node = pending.pop(name, None)
                if node is not None:
                    self.say(f'[bringup] ready: {name} (pid {node.proc.pid}, '
                             f'{time.monotonic() - started:.1f} s)')
            return callback

        for name in list(pending):
            topic, msg_type, qos = READY_TOPIC[name]
            subscriptions.append(watcher.create_subscription(msg_type, topic, ready(name), qos))
        # Unreferenced drives: ik_node publishes no tool_state, only /diagnostics.
        ik_ready, unhomed = ready('ik_node'), []

        def on_drive_status(msg):
            values = {kv.key: kv.value for kv in msg.values}
            state = values.get(DriveKey.HOMING_STATE, DriveHomingState.HOMED.value)
            unhomed[:] = [state] if state != DriveHomingState.HOMED.value else []

        def on_diagnostics(msg):
            if unhomed and any(status.name == 'ik_node' for status in msg.status):
                ik_ready(msg)
        subscriptions.append(watcher.create_subscription(
            DiagnosticStatus, Topic.SIM_AXES_STATUS, on_drive_status, STATUS_QOS))
        subscriptions.append(watcher.create_subscription(
            DiagnosticArray, Topic.DIAGNOSTICS, on_diagnostics, 10))
        try:
            deadline = started + self.args.ready_timeout
            while pending and time.monotonic() < deadline and not self._stopping:
                rclpy.spin_once(watcher, timeout_sec=0.1)
                dead = self.dead_node()
                if dead is not None:
                    self.report_death(dead, 'before the set was ready: shutting the others '
                                      'down')
                    return False
            if pending:
                if not self._stopping:
                    self.say(f'[bringup] not ready after {self.args.ready_timeout:.0f} s: '
                             f'{", ".join(pending)} (see {self.log_dir})')
                return False
            return True
        finally:
            watcher.destroy_node()
            rclpy.shutdown()

    def home(self) -> bool:
        """Call sim_axes_node/home and wait until homed; False (said why) if it fails."""
        rclpy.init(args=['--ros-args', *namespace_arg(self.args.namespace)])
        watcher = Node('pkm_bringup_home')
        status, seen = {}, set()

        def on_status(msg):
            status.update((kv.key, kv.value) for kv in msg.values)
            seen.add(status.get(DriveKey.HOMING_STATE))
        watcher.create_subscription(DiagnosticStatus, Topic.SIM_AXES_STATUS, on_status,
                                    STATUS_QOS)
        client = watcher.create_client(Trigger, Service.SIM_AXES_HOME)
        try:
            if not client.wait_for_service(timeout_sec=5.0):
                self.say(f'[bringup] no {Service.SIM_AXES_HOME} service: cannot home')
                return False
            seen.clear()
            future = client.call_async(Trigger.Request())
            rclpy.spin_until_future_complete(watcher, future, timeout_sec=5.0)
            answer = future.result()
            if answer is None or not answer.success:
                self.say(f'[bringup] {Service.SIM_AXES_HOME} refused: '
                         f'{"no answer" if answer is None else answer.message}')
                return False
            self.say(f'[bringup] homing ({answer.message})')
            started = time.monotonic()
            deadline = started + self.args.home_timeout
            while time.monotonic() < deadline and not self._stopping:
                rclpy.spin_once(watcher, timeout_sec=0.1)
                state = status.get(DriveKey.HOMING_STATE)
                # A homed from before the call (homing again) is not the answer.
                if state == DriveHomingState.HOMED.value and \
                        DriveHomingState.HOMING.value in seen:
                    self.say(f'[bringup] homed ({time.monotonic() - started:.1f} s)')
                    return True
                if state == DriveHomingState.FAULT.value:
                    self.say(f'[bringup] homing failed: {status.get(DriveKey.HOMING_FAULT)}')
                    return False
                if self.dead_node() is not None:
                    self.report_death(self.dead_node())
                    return False
            if not self._stopping:
                self.say(f'[bringup] not homed after {self.args.home_timeout:.0f} s '
                         f'(homing_state {status.get(DriveKey.HOMING_STATE)})')
            return False
        finally:
            watcher.destroy_node()
            rclpy.shutdown()

    def run_sender(self) -> int:
        """Run ``pkm-send`` on ``--run FILE``; its exit code (NODE_DIED if a node died)."""
        cmd = [sys.executable, '-m', 'pkm_control.tools.send', self.args.run]
        if self.args.namespace:
            cmd += ['--namespace', self.args.namespace]
        cmd += self.args.send_args.split()
        self.say(f'[bringup] sending {self.args.run}')
        sender = subprocess.Popen(cmd)
        while sender.poll() is None:
            if self._stopping:
                sender.send_signal(signal.SIGINT)
                sender.wait()
                break
            dead = self.dead_node()
            if dead is not None and not self.handle_death(dead):
                sender.send_signal(signal.SIGINT)
                sender.wait()
                return ExitCode.NODE_DIED
            time.sleep(0.05)
        return sender.returncode

    def supervise(self) -> int:
        """Watch the nodes until Ctrl-C / SIGTERM (DONE) or one dies unrestarted (NODE_DIED)."""
        self.say('[bringup] all nodes ready; Ctrl-C stops them')
        while not self._stopping:
            dead = self.dead_node()
            if dead is not None and not self.handle_death(dead):
                return ExitCode.NODE_DIED
            time.sleep(0.1)
        return ExitCode.DONE

    @property
    def stopping(self) -> bool:
        """Whether Ctrl-C or SIGTERM asked the supervisor to stop."""
        return self._stopping

    def request_stop(self, *_):
        """Signal handler: stop supervising (the nodes are stopped by :meth:`shutdown`)."""
        self._stopping = True

    def shutdown(self) -> None:
        """Stop every node, the commanders first and the axes last."""
        for node in reversed(self.nodes):  # the commanders first, the axes last
            node.stop()
        for node in self.nodes:
            if node.returncode not in (0, None, -signal.SIGINT):
                self.say(f'[bringup] {node.name} {node.describe_exit()}')
        self.say('[bringup] all nodes stopped')


def main(argv=None) -> int:
    """Console script ``pkm-bringup``; returns (and exits with) the exit code."""
    args = parse_args(sys.argv[1:] if argv is None else argv)
    try:
        supervisor = Supervisor(args)
    except FileNotFoundError as error:
        print(f'pkm-bringup: {error}', file=sys.stderr)
        return int(ExitCode.USAGE)
    signal.signal(signal.SIGINT, supervisor.request_stop)
    signal.signal(signal.SIGTERM, supervisor.request_stop)
    supervisor.start()
    code = ExitCode.NOT_READY
    try:
        if supervisor.wait_ready() and (not args.home or supervisor.home()):
            code = supervisor.run_sender() if args.run else supervisor.supervise()
        elif supervisor.dead_node() is not None:
            code = ExitCode.NODE_DIED
        elif supervisor.stopping:
            code = ExitCode.DONE
    finally:
        supervisor.shutdown()
    return int(code)


if __name__ == '__main__':
    sys.exit(main())
