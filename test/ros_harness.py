"""Helpers for tests that talk to nodes over real DDS topics.

``NodeProcess`` starts a node as a separate process (``python -m
pkm_control.ros.<module>``, the same ``main`` its console script runs) in the
test's ROS domain; ``RosClient`` is an in-test rclpy node with helpers to
wait on discovery and on messages without fixed sleeps.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import threading
import time

from pkm_control.tools.bringup import stop_process

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


class NodeProcess:
    """A node in its own process; output goes to a log file shown on failure."""

    def __init__(self, module: str, ros_args=(), args=(), name=None):
        self.name = name or module
        self.log = tempfile.NamedTemporaryFile(
            mode='w+', prefix=f'{self.name}_', suffix='.log', delete=False)
        cmd = [sys.executable, '-m', f'pkm_control.ros.{module}', *args]
        if ros_args:
            cmd += ['--ros-args', *ros_args]
        env = dict(os.environ, PYTHONUNBUFFERED='1')
        env['PYTHONPATH'] = REPO + os.pathsep + env.get('PYTHONPATH', '')
        self.proc = subprocess.Popen(cmd, stdout=self.log, stderr=subprocess.STDOUT,
                                     env=env, cwd=REPO)

    def alive(self) -> bool:
        return self.proc.poll() is None

    def output(self) -> str:
        with open(self.log.name) as handle:
            return handle.read()

    def stop(self, timeout: float = 10.0) -> int:
        """SIGINT, then SIGKILL after ``timeout``; returns the exit code."""
        return stop_process(self.proc, timeout)

    def kill(self) -> None:
        self.proc.kill()
        self.proc.wait()


def wait_for(predicate, timeout: float, interval: float = 0.01, spin=None) -> bool:
    """Poll ``predicate`` (spinning ``spin`` if given) until true or timeout."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if spin is not None:
            spin(interval)
        else:
            time.sleep(interval)
        if predicate():
            return True
    return bool(predicate())


class RosClient:
    """An rclpy node for tests, spun in a background thread."""

    def __init__(self, name='test_client'):
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.node import Node
        self._rclpy = rclpy
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = Node(name, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._lock = threading.Lock()
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._running = True
        self._thread.start()

    def _spin(self):
        while self._running and self._rclpy.ok(context=self.context):
            try:
                self.executor.spin_once(timeout_sec=0.05)
            except Exception:  # noqa: BLE001 - shutdown race
                if self._running:
                    raise

    def recorder(self, msg_type, topic, qos=10):
        """Subscribe and collect every message in a list (thread-safe append)."""
        messages = []
        self.node.create_subscription(msg_type, topic, messages.append, qos)
        return messages

    def close(self):
        self._running = False
        self._thread.join(timeout=2.0)
        self.executor.shutdown()
        self.node.destroy_node()
        self._rclpy.shutdown(context=self.context)
