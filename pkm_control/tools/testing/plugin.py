"""The pytest plugin: node sets on simulated axes for integration tests.

Installed with the package (entry point ``pytest11``: ``pkm_control``), so
any ``pytest`` run in the environment has it; ``-p no:pkm_control`` turns it
off.  Before any test module imports rclpy it gives the run a ROS domain of
its own (``ROS_DOMAIN_ID`` 1..100 that no other run on the host holds, unless
the caller set one: :func:`claim_ros_domain`), keeps DDS
discovery on this machine (``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``), quick
to find processes started together (``config/fastdds_discovery.xml``), and a
fresh ``ROS_LOG_DIR``.

Fixtures:

* ``pkm_nodes``: a factory, ``pkm_nodes('biglide1', namespace='cell1',
  drives='ideal', faults={...})`` -> a started, ready
  :class:`~pkm_control.tools.testing.nodeset.NodeSet`; every set it made is
  stopped after the test, failed or not.
* ``pkm_node_set``: one ready node set, chosen by ``@pytest.mark.pkm_machine``,
  by indirect parametrization (``@pytest.mark.parametrize('pkm_node_set',
  ['orthoglide', 'biglide1'], indirect=True)``), or by ``--pkm-machine``
  (repeat the option to run every such test once per machine).
* ``pkm_client``: a RosClient in the root namespace, for faking peers.

When a test fails, the output of its nodes is attached to the report, one
section per node.  Before each test the objects alive are frozen out of the
garbage collector's reach (:func:`pytest_runtest_setup`), so that its pauses
stay short while node sets run.
"""

from __future__ import annotations

import gc
import os
import random
import tempfile

import pytest

from pkm_control.machine import config_file
from pkm_control.tools.testing.harness import stop_live_processes

DEFAULT_MACHINE = 'orthoglide'
# Fast DDS's profile variable, and the project's discovery profile in config/.
DISCOVERY_PROFILE_VARIABLE = 'FASTRTPS_DEFAULT_PROFILES_FILE'
DISCOVERY_PROFILE = 'fastdds_discovery.xml'
REPORT_LINES = 200  # lines of each node's output attached to a failed test's report
_NODE_SETS = pytest.StashKey[list]()


def pytest_addoption(parser):
    """--pkm-machine, --pkm-drives, --pkm-ready-timeout."""
    group = parser.getgroup('pkm_control', 'pkm_control node sets')
    group.addoption('--pkm-machine', action='append', default=None, metavar='NAME_OR_FILE',
                    help='machine of the pkm_node_set fixture: a preset (orthoglide, '
                    'biglide1, biglide2) or a parameter file; repeat to run each test '
                    f'using it once per machine (default {DEFAULT_MACHINE})')
    group.addoption('--pkm-drives', choices=('modelled', 'ideal'), default='modelled',
                    help='simulated drives of the node sets: modelled (config/) or ideal')
    group.addoption('--pkm-ready-timeout', type=float, default=60.0, metavar='S',
                    help='seconds a node set may take to start (default 60)')


# Held for the life of the process: the lock on the claimed domain.
_DOMAIN_LOCK = []


def claim_ros_domain(low: int = 1, high: int = 100) -> int:
    """A ROS domain id no other run on this host holds, held until this process ends.

    Random ids alone collide: five test runs at once share one of 100
    domains about one time in ten, and then hear each other's nodes.  Each
    claimed id is an exclusive ``flock`` on a file in the temporary folder,
    as ``scripts/ros_env.sh`` takes for the shell it configures; the lock
    goes with the process (and its children) however it ends.  Fast DDS
    derives ports from the id; 1..100 stays clear of the default domain 0
    and of the ephemeral port range.
    """
    import fcntl
    ids = list(range(low, high + 1))
    random.SystemRandom().shuffle(ids)
    for domain in ids:
        lock = open(os.path.join(tempfile.gettempdir(), f'pkm_control_domain_{domain}.lock'), 'w')
        try:
            fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            lock.close()
            continue
        _DOMAIN_LOCK.append(lock)
        return domain
    return ids[0]  # every id held: share one rather than refuse to run


def isolate_ros_environment() -> None:
    """Own ROS domain, discovery on localhost, fresh log folder; a caller's choice is kept.

    Fast DDS gets the project's discovery profile (config/fastdds_discovery.xml:
    a node set is heard in about 2 s instead of 4) unless one is named.
    """
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    if not os.environ.get(DISCOVERY_PROFILE_VARIABLE):
        try:
            os.environ[DISCOVERY_PROFILE_VARIABLE] = config_file(DISCOVERY_PROFILE)
        except FileNotFoundError:
            pass  # an install without it: Fast DDS's defaults, slower to discover
    if not os.environ.get('ROS_DOMAIN_ID'):
        os.environ['ROS_DOMAIN_ID'] = str(claim_ros_domain())
    if not os.environ.get('ROS_LOG_DIR'):
        os.environ['ROS_LOG_DIR'] = tempfile.mkdtemp(prefix='pkm_control_ros_log_')


def pytest_configure(config):
    """Isolate the run's ROS environment (before rclpy is imported); declare the marker."""
    isolate_ros_environment()
    config.addinivalue_line(
        'markers', 'pkm_machine(machine, **options): the node set of the pkm_node_set '
        'fixture: a preset or a parameter file, and NodeSet options (namespace, drives, '
        'faults, parameters, nodes)')


def _machines(config) -> list:
    return config.getoption('--pkm-machine', default=None) or [DEFAULT_MACHINE]


def pytest_runtest_setup(item):
    """Before each test: what earlier tests left goes out of the collector's reach.

    A full collection scans every tracked object; with the recordings and
    node-set clients of earlier tests alive that took up to 1 s (bench/gc_pauses.py), during
    which this process's recorders and echoes fell silent (commands lost,
    a trajectory node's feedback timed out).  Frozen objects are still
    freed by reference counting; only cycles among them stay.
    """
    gc.collect()
    gc.freeze()


def pytest_generate_tests(metafunc):
    """With several --pkm-machine options, run each pkm_node_set test once per machine."""
    if 'pkm_node_set' not in metafunc.fixturenames:
        return
    machines = _machines(metafunc.config)
    if len(machines) < 2 or metafunc.definition.get_closest_marker('pkm_machine'):
        return
    if any('pkm_node_set' in marker.args[0]
           for marker in metafunc.definition.iter_markers('parametrize')):
        return
    metafunc.parametrize('pkm_node_set', machines, indirect=True,
                         ids=[os.path.basename(m) for m in machines])


def _options(machine, options, config) -> dict:
    """NodeSet keyword arguments: a .yaml or existing file is the user's parameter file."""
    options = dict(options)
    options.setdefault('drives', config.getoption('--pkm-drives', default='modelled'))
    if machine is not None and (str(machine).endswith(('.yaml', '.yml'))
                                or os.path.isfile(str(machine))):
        options['params_file'] = str(machine)
    elif machine is not None:
        options['machine'] = machine
    return options


class NodeSetFactory:
    """What the ``pkm_nodes`` fixture gives: call it to start a node set."""

    def __init__(self, request):
        self._request = request
        self.node_sets = request.node.stash.setdefault(_NODE_SETS, [])

    def __call__(self, machine=None, wait: bool = True, ready_timeout: float = None,
                 **options):
        """Start the node set of ``machine`` (a preset or a parameter file) and wait for it.

        :param wait: False to return at once (start two sets, then
            ``wait_ready()`` each, to overlap their start-up).
        :param ready_timeout: Seconds to wait (default ``--pkm-ready-timeout``).
        :param options: NodeSet options: namespace, drives, faults,
            parameters, nodes, log_dir.
        """
        from pkm_control.tools.testing.nodeset import NodeSet
        config = self._request.config
        if machine is None and 'params_file' not in options:
            machine = _machines(config)[0]
        node_set = NodeSet(**_options(machine, options, config))
        self.node_sets.append(node_set)
        node_set.start()
        if wait:
            node_set.wait_ready(ready_timeout or config.getoption('--pkm-ready-timeout',
                                                                  default=60.0))
        return node_set

    def stop_all(self) -> None:
        """Stop every node set this factory started (the last one first)."""
        for node_set in reversed(self.node_sets):
            node_set.stop()


@pytest.fixture
def pkm_nodes(request):
    """Factory of node sets, all stopped after the test: ``pkm_nodes('biglide1', ...)``."""
    factory = NodeSetFactory(request)
    try:
        yield factory
    finally:
        factory.stop_all()


@pytest.fixture
def pkm_node_set(request, pkm_nodes):
    """One ready node set: the marker ``pkm_machine``, an indirect parameter, or --pkm-machine.

    An indirect parameter is a machine (preset or file) or a dict of NodeSet
    options with an optional 'machine' key.
    """
    machine, options = None, {}
    marker = request.node.get_closest_marker('pkm_machine')
    if marker is not None:
        machine = marker.args[0] if marker.args else marker.kwargs.get('machine')
        options = {k: v for k, v in marker.kwargs.items() if k != 'machine'}
    param = getattr(request, 'param', None)
    if isinstance(param, dict):
        options.update(param)
        machine = options.pop('machine', machine)
    elif param is not None:
        machine = param
    return pkm_nodes(machine, **options)


@pytest.fixture
def pkm_client():
    """A RosClient in the root namespace of the run's domain, closed after the test."""
    from pkm_control.tools.testing.harness import RosClient
    client = RosClient(f'pkm_test_client_{os.getpid()}')
    try:
        yield client
    finally:
        client.close()


@pytest.hookimpl(wrapper=True)
def pytest_runtest_makereport(item, call):
    """Attach the nodes' output to the report of a failed test (one section per node)."""
    report = yield
    if report.failed:
        for node_set in item.stash.get(_NODE_SETS, []):
            for name, process in node_set.processes.items():
                lines = process.output().splitlines()
                shown = '\n'.join(lines[-REPORT_LINES:])
                cut = f', last {REPORT_LINES} of {len(lines)} lines' \
                    if len(lines) > REPORT_LINES else ''
                report.sections.append(
                    (f'{node_set.where()}{name} output (pid {process.pid}, '
                     f'{process.describe_exit()}{cut}, {process.log_path})', shown))
    return report


def pytest_keyboard_interrupt(excinfo):
    """Ctrl-C: stop every node now (the fixtures' teardown runs later, if at all)."""
    stop_live_processes()


def pytest_unconfigure(config):
    """Last line of defence: no node outlives the run."""
    stop_live_processes()
