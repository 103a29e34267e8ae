"""Node processes and an in-test ROS client: the plumbing of the test plugin.

``NodeProcess`` starts a node as a separate process (``python -m
pkm_control.ros.<module>``, the same ``main`` its console script runs, or any
module given by its dotted name) in the test's ROS domain, its output in a
log file.  ``RosClient`` is an in-test rclpy node, spun in a background
thread, with helpers to record topics, call services and set parameters.
``wait_for`` polls without fixed sleeps; ``wait_until`` does the same and
raises :class:`WaitTimeout`, a message that says what it waited for.

rclpy (and pkm-bringup, which imports it) is imported only when a
``RosClient`` is made or a node stopped, so that the plugin can set the ROS
environment before anything loads it.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
import weakref

__all__ = ['WaitTimeout', 'wait_for', 'wait_until', 'NodeProcess', 'RosClient',
           'stop_live_processes']

# Every NodeProcess not yet stopped: the plugin stops what a test left behind.
_LIVE = weakref.WeakSet()
# The folder that holds the pkm_control package, for the children's PYTHONPATH.
_PACKAGE_PARENT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.dirname(
    os.path.abspath(__file__)))))


class WaitTimeout(AssertionError):
    """A wait ran out; the message says what was awaited and for how long.

    An AssertionError, so that pytest reports it as a test failure.
    """


def wait_for(predicate, timeout: float, interval: float = 0.01, spin=None) -> bool:
    """Poll ``predicate`` until it is true or ``timeout`` (s) has passed.

    :param spin: Called with ``interval`` instead of sleeping (an executor's
        spin_once, for a node spun in this thread).
    :return: The predicate's last value, as a bool.
    """
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if spin is not None:
            spin(interval)
        else:
            time.sleep(interval)
        if predicate():
            return True
    return bool(predicate())


def wait_until(predicate, timeout: float, what: str, interval: float = 0.01,
               details=None) -> None:
    """Wait like :func:`wait_for`; raise :class:`WaitTimeout` naming ``what`` if it runs out.

    :param what: What was awaited, e.g. 'a verdict on /cell1/guard_status'.
    :param details: None, or a callable returning text appended to the message
        (the state seen last, a node's output).
    """
    if wait_for(predicate, timeout, interval):
        return
    message = f'timed out after {timeout:g} s waiting for {what}'
    if details is not None:
        message += f'\n{details()}'
    raise WaitTimeout(message)


def _die_with_parent() -> None:
    """In the child before exec: SIGTERM when the test process dies (Linux only).

    The fixtures stop their nodes at teardown; this covers a test process
    that is killed outright (SIGKILL, a CI timeout), which runs no teardown.
    """
    try:
        import ctypes
        pr_set_pdeathsig = 1
        ctypes.CDLL(None, use_errno=True).prctl(pr_set_pdeathsig, signal.SIGTERM)
    except (OSError, AttributeError):
        pass


class NodeProcess:
    """A node in its own process; its output (stdout and stderr) goes to a log file.

    :param module: A module of ``pkm_control.ros`` ('ik_node') or any module by
        its dotted name ('my_cell.client_node'); it is run with ``python -m``.
    :param ros_args: Arguments after ``--ros-args`` (parameter files, ``-p``, ``-r``).
    :param args: Arguments before ``--ros-args``.
    :param name: Name for the log file and messages (default: ``module``).
    :param log_dir: Folder of the log file (default: a temporary file under
        ``ROS_LOG_DIR`` or the system's temporary folder).
    :param env: Extra environment variables for the process.
    :param cwd: Working directory (default: the test's).
    """

    def __init__(self, module: str, ros_args=(), args=(), name=None, log_dir=None, env=None,
                 cwd=None):
        self.module = module if '.' in module else f'pkm_control.ros.{module}'
        self.name = name or module
        folder = log_dir or os.environ.get('ROS_LOG_DIR') or None
        if folder:
            os.makedirs(folder, exist_ok=True)
        handle, self.log_path = tempfile.mkstemp(prefix=f'{self.name}_', suffix='.log',
                                                 dir=folder)
        cmd = [sys.executable, '-m', self.module, *args]
        if ros_args:
            cmd += ['--ros-args', *ros_args]
        self.command = cmd
        environment = dict(os.environ, PYTHONUNBUFFERED='1', **(env or {}))
        environment['PYTHONPATH'] = (_PACKAGE_PARENT + os.pathsep
                                     + environment.get('PYTHONPATH', '')).rstrip(os.pathsep)
        with os.fdopen(handle, 'w') as log:
            self.proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT,
                                         stdin=subprocess.DEVNULL, env=environment, cwd=cwd,
                                         preexec_fn=_die_with_parent)
        _LIVE.add(self)

    @property
    def pid(self) -> int:
        """The process id."""
        return self.proc.pid

    def alive(self) -> bool:
        """True while the process runs."""
        return self.proc.poll() is None

    def output(self) -> str:
        """Everything the node printed so far."""
        with open(self.log_path, errors='replace') as handle:
            return handle.read()

    def describe_exit(self) -> str:
        """'still running', 'exited with code N' or 'killed by SIGNAME'."""
        code = self.proc.poll()
        if code is None:
            return 'still running'
        if code < 0:
            return f'killed by {signal.Signals(-code).name}'
        return f'exited with code {code}'

    def stop(self, timeout: float = 10.0) -> int:
        """SIGINT (the nodes shut down cleanly on it), SIGKILL after ``timeout`` s; exit code."""
        from pkm_control.tools.bringup import stop_process
        code = stop_process(self.proc, timeout)
        _LIVE.discard(self)
        return code

    def kill(self) -> None:
        """SIGKILL, and wait for the process to end."""
        self.proc.kill()
        self.proc.wait()
        _LIVE.discard(self)


def stop_live_processes(timeout: float = 5.0) -> list:
    """Stop every NodeProcess still running; the names of those that were."""
    names = []
    for process in list(_LIVE):
        if process.alive():
            names.append(process.name)
        process.stop(timeout)
    return names


class RosClient:
    """An rclpy node for tests in a context of its own, spun in a background thread.

    :param name: The node's name.
    :param namespace: Its namespace ('' or 'cell1'); relative topic and
        service names resolve in it, as the node set's do.
    """

    def __init__(self, name: str = 'test_client', namespace: str = ''):
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.node import Node
        self._rclpy = rclpy
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = Node(name, namespace='/' + namespace.strip('/'), context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._running = True
        self.spin_error = None  # what ended the spin thread, if anything did
        self._thread.start()

    def _spin(self):
        from rclpy.exceptions import InvalidHandle
        while self._running and self._rclpy.ok(context=self.context):
            try:
                self.executor.spin_once(timeout_sec=0.05)
            except InvalidHandle:
                # An entity destroyed from the test thread while this one
                # was building its wait set (rclpy defers the destruction and
                # raises here); it is gone from the next wait set.  Letting
                # this end the thread would leave every recording deaf.
                continue
            except Exception as error:  # noqa: BLE001 - handed to the test thread
                # Kept for check_spinning (a node set's check_alive), which
                # fails the waiting test with it; after close() it is the
                # shutdown race and means nothing.
                if self._running:
                    self.spin_error = error
                return

    def check_spinning(self) -> None:
        """Raise if the spin thread has ended while the client is open.

        :raises RuntimeError: naming what ended it; nothing would be heard after.
        """
        if self._running and not self._thread.is_alive():
            raise RuntimeError(f'{self.node.get_name()}: the spin thread ended '
                               f'({self.spin_error!r}); nothing is received any more')

    def resolve(self, name: str) -> str:
        """The fully qualified name of a topic, for messages."""
        return self.node.resolve_topic_name(name)

    def recorder(self, msg_type, topic: str, qos=10) -> list:
        """Subscribe and collect every message in a list (appended from the spin thread)."""
        messages = []
        self.node.create_subscription(msg_type, topic, messages.append, qos)
        return messages

    def publisher(self, msg_type, topic: str, qos=10, timeout: float = 20.0):
        """A publisher, returned once a subscriber has matched.

        :raises WaitTimeout: if nobody subscribes within ``timeout`` s.
        """
        publisher = self.node.create_publisher(msg_type, topic, qos)
        wait_until(lambda: publisher.get_subscription_count() > 0, timeout,
                   f'a subscriber of {self.resolve(topic)}')
        return publisher

    def call(self, srv_type, service: str, request=None, timeout: float = 20.0):
        """Call a service and return its response.

        :raises WaitTimeout: if the service is not there or does not answer in time.
        """
        client = self.node.create_client(srv_type, service)
        try:
            name = self.node.resolve_service_name(service)
            if not client.wait_for_service(timeout_sec=timeout):
                raise WaitTimeout(f'timed out after {timeout:g} s waiting for the service '
                                  f'{name}')
            future = client.call_async(request if request is not None else srv_type.Request())
            wait_until(future.done, timeout, f'an answer of {name}')
            return future.result()
        finally:
            self.node.destroy_client(client)

    def set_parameters(self, node_name: str, timeout: float = 20.0, **values) -> list:
        """Set parameters of a node (relative name, e.g. 'ik_node'); one result per value.

        Values keep their Python type: write 1.2, not 1, for a double.
        """
        from rcl_interfaces.srv import SetParameters
        from rclpy.parameter import Parameter
        request = SetParameters.Request(parameters=[
            Parameter(name, value=value).to_parameter_msg() for name, value in values.items()])
        return list(self.call(SetParameters, f'{node_name}/set_parameters', request,
                              timeout).results)

    def get_parameters(self, node_name: str, names, timeout: float = 20.0) -> dict:
        """Parameter name -> Python value, read from a running node."""
        from rcl_interfaces.srv import GetParameters
        from rclpy.parameter import parameter_value_to_python
        names = list(names)
        response = self.call(GetParameters, f'{node_name}/get_parameters',
                             GetParameters.Request(names=names), timeout)
        return {name: parameter_value_to_python(value)
                for name, value in zip(names, response.values)}

    def close(self) -> None:
        """Stop spinning, destroy the node and shut its context down."""
        self._running = False
        self._thread.join(timeout=2.0)
        self.executor.shutdown()
        self.node.destroy_node()
        self._rclpy.shutdown(context=self.context)
