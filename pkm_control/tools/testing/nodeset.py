"""The node set of one machine, started for a test and taken down after it.

:class:`NodeSet` starts ``sim_axes_node``, ``trajectory_node`` and ``ik_node``
(:data:`pkm_control.tools.bringup.NODES`) as separate processes with the
machine's parameter files (:func:`pkm_control.ros.common.machine_params`),
in a namespace of their own if asked, waits until each one talks (the
ready topics of ``pkm-bringup``), and stops them with SIGINT (SIGKILL if
one hangs).  The motion helpers it inherits are in
:mod:`pkm_control.tools.testing.motion`.
"""

from __future__ import annotations

import os
import re
import tempfile
import time

from pkm_control.contract import Topic, TrajectoryKey
from pkm_control.tools.bringup import NODES, READY_TOPIC, namespace_arg
from pkm_control.tools.testing.harness import NodeProcess, RosClient, WaitTimeout
from pkm_control.tools.testing.motion import MotionCommands
from pkm_control.tools.testing.recorders import Recording

__all__ = ['NODE_NAMES', 'DRIVES', 'NodeSet', 'NodeDied']

NODE_NAMES = tuple(name for name, _ in NODES)
# Drive models of the simulated axes: 'modelled' as config/ sets them, or ideal.
DRIVES = ('modelled', 'ideal')
READY_TIMEOUT = 60.0   # s; a node set starts in 3-10 s on a loaded 2-core machine
STOP_TIMEOUT = 10.0    # s per node before SIGKILL
OUTPUT_TAIL = 30       # lines of a dead node's output in the error


class NodeDied(AssertionError):
    """A node of the set ended while the test needed it; the message holds its output."""


def _ros_value(value) -> str:
    """A Python value as a ``-p name:=value`` string (YAML syntax)."""
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, (list, tuple)):
        return '[' + ', '.join(_ros_value(v) for v in value) + ']'
    if isinstance(value, float):
        return repr(value)
    return str(value)


def _safe(text: str) -> str:
    return re.sub(r'[^A-Za-z0-9_.-]+', '_', text).strip('_') or 'root'


# The topics between the nodes: (topic, the node publishing it, the node taking it).
LINKS = ((Topic.JOINT_SETPOINTS, 'ik_node', 'trajectory_node'),
         (Topic.JOINT_COMMANDS, 'trajectory_node', 'sim_axes_node'),
         (Topic.JOINT_STATES, 'sim_axes_node', 'trajectory_node'),
         (Topic.TRAJECTORY_STATUS, 'trajectory_node', 'ik_node'))


class NodeSet(MotionCommands):
    """The nodes of one machine in their own processes, and a client node to drive them.

    :param machine: A preset name (``pkm_control.machine.preset_names()``).
    :param params_file: The user's machine file, loaded after config/common.yaml
        instead of the preset's (then ``machine`` is not passed as architecture:
        the file names it).
    :param namespace: ROS namespace of the set ('' for the root); two sets in
        two namespaces do not hear each other.
    :param drives: 'modelled' (the drive model of config/) or 'ideal'
        (feedback equals command).
    :param faults: sim_axes_node fault parameters, e.g.
        ``{'fault_stalled_joint': 'rho1'}``, set from the start.
    :param parameters: Further parameters per node, e.g.
        ``{'trajectory_node': {'feedback_timeout': 0.3}}`` (a parameter file of
        their own, loaded last).
    :param nodes: Which nodes to start (default all three; leave out
        sim_axes_node to bring your own drives).
    :param log_dir: Folder of the nodes' logs (default: a fresh one under ROS_LOG_DIR).
    """

    def __init__(self, machine: str = 'orthoglide', params_file: str = None,
                 namespace: str = '', drives: str = 'modelled', faults: dict = None,
                 parameters: dict = None, nodes=NODE_NAMES, log_dir: str = None):
        from pkm_control.ros.common import machine_params
        if drives not in DRIVES:
            raise ValueError(f'drives must be one of {", ".join(DRIVES)}, got {drives!r}')
        unknown = set(nodes) - set(NODE_NAMES) | set(parameters or {}) - set(NODE_NAMES)
        if unknown:
            raise ValueError(f'unknown node {sorted(unknown)}; the nodes are '
                             f'{", ".join(NODE_NAMES)}')
        for name in faults or {}:
            if not name.startswith('fault_'):
                raise ValueError(f'{name} is not a sim_axes_node fault parameter (fault_*)')
        self.machine_name = machine
        self.params_file = os.path.abspath(params_file) if params_file else None
        self.namespace = namespace.strip('/')
        self.drives = drives
        self.faults = dict(faults or {})
        self.parameters = {node: dict(values) for node, values in (parameters or {}).items()}
        self.node_names = tuple(name for name in NODE_NAMES if name in nodes)
        base = log_dir or os.environ.get('ROS_LOG_DIR') or tempfile.gettempdir()
        os.makedirs(base, exist_ok=True)
        self.log_dir = log_dir or tempfile.mkdtemp(
            prefix=f'pkm_nodes_{_safe(self.namespace)}_', dir=base)
        self.params_args = self._parameter_files(machine_params(machine, self.params_file))
        self.processes = {}
        self.recordings = []  # made by record(): caught up after each wait()
        self.client = None
        self._ready = set()
        self._ready_subscriptions = []
        self._machine = None
        self._joint_names = None
        super().__init__()

    def __repr__(self):
        return (f'NodeSet({self.params_file or self.machine_name!r}, '
                f'namespace={"/" + self.namespace!r}, drives={self.drives!r})')

    # ------------------------------------------------------------ start, stop
    def _node_key(self, key: str) -> str:
        """A parameter file's node key as it must read in this set's namespace."""
        if key.startswith('/') or not self.namespace:
            return key
        return f'/{self.namespace}/{key}'

    def _parameter_files(self, args: list) -> list:
        """``--params-file`` arguments for this set: namespaced copies, then the overrides.

        rcl matches a file's node key ``ik_node`` only to the node /ik_node, and a
        ``-p ik_node:name:=value`` rule likewise: in a namespace, the nodes would
        silently run on their defaults.  So in a namespace the files are copied
        into the log folder with the node keys qualified (``/cell1/ik_node``),
        and ``parameters`` always go in a last file of their own.
        """
        import yaml
        files = [value for flag, value in zip(args[::2], args[1::2]) if flag == '--params-file']
        if self.namespace:
            copies = []
            for index, path in enumerate(files):
                with open(path) as handle:
                    content = yaml.safe_load(handle) or {}
                copy = os.path.join(self.log_dir, f'{index}_{os.path.basename(path)}')
                with open(copy, 'w') as handle:
                    yaml.safe_dump({self._node_key(k): v for k, v in content.items()}, handle)
                copies.append(copy)
            files = copies
        if self.parameters:
            overrides = os.path.join(self.log_dir, 'parameters.yaml')
            # rcl refuses YAML aliases, which one list given to two nodes would become.
            dumper = type('NoAliases', (yaml.SafeDumper,), {'ignore_aliases': lambda *_: True})
            with open(overrides, 'w') as handle:
                yaml.dump({self._node_key(node): {'ros__parameters': values}
                           for node, values in self.parameters.items()}, handle, Dumper=dumper)
            files.append(overrides)
        return [arg for path in files for arg in ('--params-file', path)]

    def ros_args(self, name: str) -> list:
        """The ``--ros-args`` the node ``name`` is started with."""
        args = [*self.params_args, *namespace_arg(self.namespace)]
        if self.params_file is None:
            # As pkm-bringup: a copied preset file cannot start another machine.
            args += ['-p', f'architecture:={self.machine_name}']
        if name == 'sim_axes_node':
            if self.drives == 'ideal':
                args += ['-p', 'ideal:=true']
            for key, value in self.faults.items():
                args += ['-p', f'{key}:={_ros_value(value)}']
        return args

    def start(self) -> 'NodeSet':
        """Start the processes and the client; returns at once (see :meth:`wait_ready`)."""
        if self.processes:
            return self
        self.client = RosClient(f'pkm_test_{os.getpid()}_{_safe(self.namespace)}',
                                self.namespace)
        self._watch_ready()
        for name, module in NODES:
            if name in self.node_names:
                self.processes[name] = NodeProcess(module, self.ros_args(name), name=name,
                                                   log_dir=self.log_dir)
        self._start_commands()
        return self

    def _watch_ready(self):
        for name in self.node_names:
            topic, msg_type, qos = READY_TOPIC[name]
            self._ready_subscriptions.append(self.client.node.create_subscription(
                msg_type, topic,
                lambda msg, name=name: self._says_ready(name, msg) and self._ready.add(name),
                qos))

    def _says_ready(self, name: str, msg) -> bool:
        """Whether ``msg``, on node ``name``'s ready topic, says it is ready.

        Talking is enough, but for the trajectory node of a set that runs the
        simulated axes: it must hear them too (``feedback_ok``).  DDS can
        match its joint_states subscription seconds after it starts talking
        (seen after a restart), and a motion sent before is refused
        NO_FEEDBACK.  ik_node's ready topic, tool_state, needs feedback already.
        """
        if name != 'trajectory_node' or 'sim_axes_node' not in self.node_names:
            return True
        return any(kv.key == TrajectoryKey.FEEDBACK_OK and kv.value == 'true'
                   for kv in msg.values)

    def dead(self) -> list:
        """Names of the nodes whose process has ended."""
        return [name for name, process in self.processes.items() if not process.alive()]

    def check_alive(self) -> None:
        """Raise :class:`NodeDied` with the output's tail if a node has ended.

        :raises RuntimeError: if the client's spin thread has ended (the test
            would hear nothing and wait for its timeout).
        """
        if self.client is not None:
            self.client.check_spinning()
        for name in self.dead():
            process = self.processes[name]
            tail = '\n'.join(process.output().splitlines()[-OUTPUT_TAIL:])
            raise NodeDied(f'{self.where()}{name} {process.describe_exit()}; its output ends '
                           f'with:\n{tail}')

    def where(self) -> str:
        """'' or 'cell1: ', to say which set a message is about."""
        return f'{self.namespace}: ' if self.namespace else ''

    def wait_ready(self, timeout: float = READY_TIMEOUT) -> 'NodeSet':
        """Block until every node has published its ready topic (see :meth:`_says_ready`).

        :raises NodeDied: if a node ends first.
        :raises WaitTimeout: naming the nodes still silent after ``timeout`` s.
        """
        self.start()
        deadline = time.monotonic() + timeout
        while len(self._ready) < len(self.node_names):
            self.check_alive()
            if time.monotonic() > deadline:
                silent = [n for n in self.node_names if n not in self._ready]
                raise WaitTimeout(
                    f'timed out after {timeout:g} s waiting for {", ".join(silent)} to talk '
                    f'({", ".join(self.client.resolve(READY_TOPIC[n][0]) for n in silent)}; '
                    f'the trajectory node with feedback_ok); '
                    f'logs in {self.log_dir}')
            time.sleep(0.05)
        for subscription in self._ready_subscriptions:
            self.client.node.destroy_subscription(subscription)
        self._ready_subscriptions = []
        self._wait_links(deadline)
        return self

    def _wait_links(self, deadline: float) -> None:
        """Wait until this client's graph shows both ends of each link between the nodes.

        A node that talks may not have matched its peers yet; a setpoint
        published before the trajectory node's subscription matched would be
        lost (volatile), so a test starting at once could wait for a motion
        that never comes.  The graph is this client's view, not the nodes'
        own matching, but on one host the two follow each other closely.
        """
        node = self.client.node
        links = [(topic, publisher, subscriber) for topic, publisher, subscriber in LINKS
                 if publisher in self.processes and subscriber in self.processes]
        while True:
            missing = [topic for topic, _, _ in links
                       if node.count_publishers(self.client.resolve(topic)) == 0
                       or node.count_subscribers(self.client.resolve(topic)) == 0]
            if not missing:
                return
            self.check_alive()
            if time.monotonic() > deadline:
                raise WaitTimeout(f'timed out waiting for both ends of {", ".join(missing)}; '
                                  f'logs in {self.log_dir}')
            time.sleep(0.05)

    def stop(self) -> dict:
        """Stop every node (the commanders first, the axes last); name -> exit code.

        Safe to call twice; the client is closed too.
        """
        codes = {}
        for name in reversed(list(self.processes)):
            codes[name] = self.processes[name].stop(STOP_TIMEOUT)
        if self.client is not None:
            self.client.close()
            self.client = None
        return codes

    def restart(self, name: str, timeout: float = READY_TIMEOUT, **parameters) -> NodeProcess:
        """Start node ``name`` again (stopped first if it still runs); returns once it is ready.

        Ready as :meth:`wait_ready` says: it talks (and the trajectory node
        hears the simulated axes).

        :param parameters: ``-p`` values for this start only, e.g.
            ``start_position=[...]`` for a simulator restarted where the
            mechanism stood (a real machine does not move when its drive
            process dies).
        :raises NodeDied: if it (or another node) ends before it talks.
        :raises WaitTimeout: if it is silent after ``timeout`` s.
        """
        old = self.processes[name]
        if old.alive():
            old.stop(STOP_TIMEOUT)
        module = dict(NODES)[name]
        args = self.ros_args(name) + [arg for key, value in parameters.items()
                                      for arg in ('-p', f'{key}:={_ros_value(value)}')]
        heard = []
        topic, msg_type, qos = READY_TOPIC[name]
        subscription = self.client.node.create_subscription(
            msg_type, topic, lambda msg: self._says_ready(name, msg) and heard.append(msg), qos)
        if name == 'ik_node':
            self.verdict_epoch = self.guard_status.mark()
        try:
            self.processes[name] = NodeProcess(module, args, name=name, log_dir=self.log_dir)
            deadline = time.monotonic() + timeout
            while not heard:
                self.check_alive()
                if time.monotonic() > deadline:
                    raise WaitTimeout(f'{self.where()}{name} restarted but silent on '
                                      f'{self.client.resolve(topic)} after {timeout:g} s')
                time.sleep(0.05)
        finally:
            self.client.node.destroy_subscription(subscription)
        return self.processes[name]

    # ------------------------------------------------------------ inspection
    def process(self, name: str) -> NodeProcess:
        """The process of node ``name`` (its pid, output, stop and kill)."""
        return self.processes[name]

    @property
    def pids(self) -> dict:
        """Node name -> process id."""
        return {name: process.pid for name, process in self.processes.items()}

    def output(self, lines: int = None) -> str:
        """The nodes' output, one headed block per node (the last ``lines`` lines of each)."""
        blocks = []
        for name, process in self.processes.items():
            text = process.output().splitlines()
            shown = text[-lines:] if lines else text
            blocks.append(f'--- {self.where()}{name} (pid {process.pid}, '
                          f'{process.describe_exit()}, {process.log_path})\n'
                          + '\n'.join(shown))
        return '\n'.join(blocks)

    @property
    def machine(self):
        """The :class:`~pkm_control.machine.Machine` the nodes run, read from a node's parameters.

        Read once from ``ik_node`` (or another started node), so that a user's
        parameter file or ``parameters`` override is what the audit uses.
        """
        if self._machine is None:
            self._machine = self._read_machine()
        return self._machine

    @property
    def joint_names(self) -> tuple:
        """The nodes' ``joint_names`` (2, or 3 with the Z slide), read once from a node."""
        if self._joint_names is None:
            node = next(n for n in ('trajectory_node', 'sim_axes_node', 'ik_node')
                        if n in self.processes)
            names = self.client.get_parameters(node, ['joint_names'])['joint_names']
            self._joint_names = tuple(names)
        return self._joint_names

    def _read_machine(self):
        from pkm_control.kinematics import Geometry
        from pkm_control.machine import PRESETS, machine_for_geometry, preset_machine
        from pkm_control.ros.common import GEOMETRY_PARAMETERS
        node = next(n for n in ('ik_node', 'trajectory_node', 'sim_axes_node')
                    if n in self.processes)
        values = self.client.get_parameters(
            node, ['architecture', *GEOMETRY_PARAMETERS, 'working_mode', 'assembly_mode'])
        geometry = Geometry(working_mode=tuple(values['working_mode']),
                            assembly_mode=values['assembly_mode'],
                            **{field: float(values[name])
                               for name, (field, _, _) in GEOMETRY_PARAMETERS.items()})
        architecture = values['architecture']
        if architecture in PRESETS and preset_machine(architecture).geometry == geometry:
            return preset_machine(architecture)
        return machine_for_geometry(geometry, name=architecture)

    def record(self) -> Recording:
        """Start recording joint_states, joint_commands and the status topics (from now on).

        Returns once the joint streams of the set's nodes are being heard, so that
        what follows is recorded.
        """
        publisher = {topic: node for topic, node, _ in LINKS}
        streams = {'joint_states': Topic.JOINT_STATES, 'joint_commands': Topic.JOINT_COMMANDS}
        recording = Recording(self.client, self.joint_names).wait_streaming(
            [name for name, topic in streams.items() if publisher[topic] in self.processes])
        self.recordings.append(recording)  # caught up after each wait()
        return recording

    def stop_recording(self, recording: Recording) -> None:
        """Close a recording made by :meth:`record` (its samples stay readable)."""
        recording.close()
        if recording in self.recordings:
            self.recordings.remove(recording)
