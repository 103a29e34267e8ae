"""Recorders of the node set's topics, for assertions after (or during) a motion.

A recorder subscribes once and keeps every message with its receipt time;
its methods turn what arrived so far into arrays or parsed status values.
Messages are appended from the client's spin thread, so every method works
on a snapshot and may be called while the recording goes on.

* :class:`JointRecording`: ``joint_states`` or ``joint_commands``
  (sensor_msgs/JointState), positions and velocities ordered by the machine's
  joint names, stamps from the message headers.
* :class:`StatusRecording`: ``trajectory_status``, ``guard_status``,
  ``sim_axes_status`` (diagnostic_msgs/DiagnosticStatus), values parsed as
  :func:`pkm_control.tools.send.status_values` does.
* :class:`Recording`: the set of them :meth:`NodeSet.record` starts.
"""

from __future__ import annotations

import math
import time
from array import array
from typing import NamedTuple

import numpy as np

from pkm_control.contract import Topic, TrajectoryKey
from pkm_control.machine import MACHINE_PARAMETERS
from pkm_control.tools.send import status_values

__all__ = ['JointSamples', 'JointRecording', 'STAMP_ORIGIN_SEC', 'StatusRecording',
           'Recording', 'ros_stamp_now']

# Subscriber depth of the recordings: a test process that stalls for a
# second on a loaded machine still finds every sample of a 1 kHz stream.
RECORDING_DEPTH = 2000
#: A joint stream heard within this (s) is live: a wait catches it up.
LIVE_WITHIN = 0.5
#: How long (s) a wait gives the live streams to catch up with its end.
CATCH_UP_WAIT = 3.0
# The machine's default joints (the sliders and the Z slide); a node set
# passes the names its nodes declare.
DEFAULT_JOINT_NAMES = tuple(next(spec.default for spec in MACHINE_PARAMETERS
                                 if spec.name == 'joint_names'))
# Whole seconds of ROS time subtracted from every header stamp (taken once,
# so all recordings share it): as float64 seconds since the epoch (~1.8e9 s)
# a stamp keeps only ~2.4e-7 s, which the third divided difference of a
# 2 ms stream turns into ~8 v dt / T^3, tens of m/s^3 of jerk at 0.47 m/s
# that the stream does not have.  Relative to this origin a stamp keeps its
# nanoseconds exactly.
STAMP_ORIGIN_SEC = int(time.time())


def ros_stamp_now(client) -> float:
    """The client's ROS time now, less STAMP_ORIGIN_SEC (s), as recorded stamps are."""
    sec, nanosec = client.node.get_clock().now().seconds_nanoseconds()
    return (sec - STAMP_ORIGIN_SEC) + 1e-9 * nanosec


def _stream_qos():
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    return QoSProfile(depth=RECORDING_DEPTH, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)


class JointSamples(NamedTuple):
    """Joint samples as arrays; row k is message k.

    ``stamps`` (N,) header stamps (s, ROS time less STAMP_ORIGIN_SEC, exact to
    the nanosecond); ``positions`` and
    ``velocities`` (N, n) per joint (n = 2 sliders, or 3 with the Z slide),
    in the order of the machine's joint names (m, m/s; NaN where a message
    carries no velocity).
    """

    stamps: np.ndarray
    positions: np.ndarray
    velocities: np.ndarray

    def __len__(self):
        return len(self.stamps)


class _Recorder:
    """One topic recorded from the client's spin thread (:meth:`add` per message).

    ``client`` None: a recording fed by :meth:`add` alone (no subscription).
    """

    def __init__(self, client, msg_type, topic: str, qos):
        self._node = None if client is None else client.node
        self._subscription = None
        if client is None:
            self.topic = topic
            return
        self.topic = client.resolve(topic)
        self._subscription = client.node.create_subscription(
            msg_type, topic, lambda msg: self.add(msg, time.monotonic()), qos)

    def add(self, msg, received: float = 0.0) -> None:
        """Record ``msg``, received at ``received`` (monotonic s)."""
        raise NotImplementedError

    def close(self) -> None:
        """Stop recording (what was recorded stays): a recorder nobody reads costs the client."""
        if self._subscription is not None:
            self._node.destroy_subscription(self._subscription)
            self._subscription = None

    def mark(self) -> int:
        """The current count: pass it as ``start`` to look only at what comes later."""
        return len(self)


class JointRecording(_Recorder):
    """A recording of a sensor_msgs/JointState topic, kept as numbers.

    Each message becomes a row of flat arrays as it arrives (its stamp, the
    positions and velocities of ``joint_names``), not a message object:
    a motion's streams are tens of thousands of messages, five Python
    objects each, which the test process's garbage collector scanned for
    up to 1 s at a time (bench/gc_pauses.py) (its recorders and echoes stalled meanwhile).
    A message without every joint keeps its row index (marks count
    messages) and is left out of :meth:`samples`.

    :param client: The :class:`~pkm_control.tools.testing.harness.RosClient`,
        or None for a recording fed by :meth:`add` alone (no subscription).
    :param topic: ``joint_states`` or ``joint_commands`` (relative names resolve
        in the client's namespace).
    :param joint_names: The joint names (2 or 3), in the order the arrays use.
    """

    def __init__(self, client, topic: str, joint_names=DEFAULT_JOINT_NAMES):
        self.joint_names = tuple(joint_names)
        n = len(self.joint_names)
        self._received, self._stamps = array('d'), array('d')
        self._positions, self._velocities = array('d'), array('d')
        self._valid = array('b')
        self._nan_row = [math.nan] * n
        if client is None:
            super().__init__(None, None, topic, None)
            return
        from sensor_msgs.msg import JointState
        super().__init__(client, JointState, topic, _stream_qos())

    def add(self, msg, received: float = 0.0) -> None:
        """Record ``msg`` (a JointState), received at ``received`` (monotonic s)."""
        names = msg.name
        try:
            order = [names.index(name) for name in self.joint_names]
        except ValueError:
            order = None
        # The spin thread appends while the test thread reads: the receipt
        # time goes last, so that len(self._received) rows are complete in
        # every array.
        if order is None:
            self._stamps.append(math.nan)
            self._positions.extend(self._nan_row)
            self._velocities.extend(self._nan_row)
            self._valid.append(0)
        else:
            stamp = msg.header.stamp
            self._stamps.append((stamp.sec - STAMP_ORIGIN_SEC) + 1e-9 * stamp.nanosec)
            position, velocity = msg.position, msg.velocity
            self._positions.extend([position[i] for i in order])
            self._velocities.extend([velocity[i] for i in order]
                                    if len(velocity) == len(names) else self._nan_row)
            self._valid.append(1)
        self._received.append(received)

    def __len__(self) -> int:
        return len(self._received)

    def samples(self, start: int = 0) -> JointSamples:
        """The messages from index ``start`` on as arrays (see :class:`JointSamples`)."""
        n = len(self.joint_names)
        count = len(self._received)
        start = min(max(start, 0), count)
        # Slices of the arrays are copies: a buffer exported from the
        # recorder's own arrays would make the spin thread's next append fail.
        valid = np.frombuffer(self._valid[start:count], dtype=np.int8).astype(bool)
        stamps = np.frombuffer(self._stamps[start:count], dtype=float)
        positions = np.frombuffer(self._positions[start * n:count * n], dtype=float)
        velocities = np.frombuffer(self._velocities[start * n:count * n], dtype=float)
        return JointSamples(stamps[valid], positions.reshape(-1, n)[valid],
                            velocities.reshape(-1, n)[valid])

    def caught_up(self, stamp: float) -> bool:
        """Whether a message stamped at or after ``stamp`` has arrived.

        The joint streams are published every cycle, in order, so once one
        stamped after a moment arrives, everything before it has (a loaded
        test process delivers its subscriptions late, not out of order).

        :param stamp: ROS time less STAMP_ORIGIN_SEC (s), as :meth:`samples`.
        """
        last = self.samples(max(len(self) - 1, 0))
        return bool(len(last)) and float(last.stamps[-1]) >= stamp

    def live(self, within: float = None) -> bool:
        """Whether a message arrived within the last ``within`` s (default LIVE_WITHIN)."""
        within = LIVE_WITHIN if within is None else within
        return bool(len(self)) and time.monotonic() - self._received[len(self) - 1] < within

    def latest(self) -> np.ndarray:
        """The last positions received (n,) (m).

        :raises AssertionError: if nothing arrived yet on the topic.
        """
        samples = self.samples(max(len(self) - 5, 0))
        assert len(samples), f'no message on {self.topic} yet'
        return samples.positions[-1]


class StatusRecording(_Recorder):
    """A recording of a diagnostic_msgs/DiagnosticStatus topic (transient local, as published)."""

    def __init__(self, client, topic: str, qos=None):
        from diagnostic_msgs.msg import DiagnosticStatus

        from pkm_control.ros.common import STATUS_QOS
        self.entries = []  # (monotonic receipt time, message)
        # qos: a deeper history, to hear every answer of a burst (STATUS_QOS keeps 10).
        super().__init__(client, DiagnosticStatus, topic, qos or STATUS_QOS)

    def add(self, msg, received: float = 0.0) -> None:
        """Record ``msg``, received at ``received`` (monotonic s)."""
        self.entries.append((received, msg))

    def __len__(self) -> int:
        return len(self.entries)

    def messages(self, start: int = 0) -> list:
        """The messages received so far, from index ``start`` on."""
        return [msg for _, msg in self.entries[start:]]

    def values(self, start: int = 0) -> list:
        """Each status's values as a dict (numbers and booleans parsed), from ``start`` on."""
        return [status_values(msg) for msg in self.messages(start)]

    def last(self) -> dict:
        """The values of the last status received ({} before the first)."""
        entries = self.entries[-1:]
        return status_values(entries[0][1]) if entries else {}

    def states(self, start: int = 0) -> list:
        """The ``state`` of each status from ``start`` on (trajectory_status, sim_axes_status)."""
        return [v.get(TrajectoryKey.STATE) for v in self.values(start)]


# The recorders of a Recording, by attribute name.
RECORDED = ('joint_states', 'joint_commands', 'trajectory_status', 'guard_status',
            'sim_axes_status')


class Recording:
    """The node set's streams and statuses, recorded from the moment it was made.

    Attributes: ``joint_states``, ``joint_commands`` (:class:`JointRecording`),
    ``trajectory_status``, ``guard_status``, ``sim_axes_status``
    (:class:`StatusRecording`).
    """

    def __init__(self, client, joint_names=DEFAULT_JOINT_NAMES):
        self.client = client
        self.joint_states = JointRecording(client, Topic.JOINT_STATES, joint_names)
        self.joint_commands = JointRecording(client, Topic.JOINT_COMMANDS, joint_names)
        self.trajectory_status = StatusRecording(client, Topic.TRAJECTORY_STATUS)
        self.guard_status = StatusRecording(client, Topic.GUARD_STATUS)
        self.sim_axes_status = StatusRecording(client, Topic.SIM_AXES_STATUS)

    def wait_streaming(self, streams=('joint_states', 'joint_commands'),
                       timeout: float = 10.0) -> 'Recording':
        """Block until each of ``streams`` (attribute names) has delivered a message.

        The joint streams are published at the control rate from start-up,
        so a recording that has heard nothing on one has not matched it yet
        (discovery on a loaded host can take a while), and a motion run now
        would go unrecorded.

        :raises AssertionError: naming the silent streams after ``timeout`` s.
        """
        from pkm_control.tools.testing.harness import wait_for
        streams = [getattr(self, name) for name in streams]
        if not wait_for(lambda: all(len(stream) for stream in streams), timeout):
            silent = [stream.topic for stream in streams if not len(stream)]
            raise AssertionError(f'no message on {", ".join(silent)} within {timeout:g} s '
                                 f'of starting the recording')
        return self

    def wait_caught_up(self, stamp: float, timeout: float = 10.0) -> None:
        """Block until both joint streams carry a message stamped at or after ``stamp``.

        A status seen now says what the nodes did up to now; this process's
        recorders may still be behind it on a loaded host.

        :param stamp: ROS time less STAMP_ORIGIN_SEC (s) (see :func:`ros_stamp_now`).
        :raises AssertionError: naming the streams still behind after ``timeout`` s.
        """
        from pkm_control.tools.testing.harness import wait_for
        streams = (self.joint_states, self.joint_commands)
        if not wait_for(lambda: all(s.caught_up(stamp) for s in streams), timeout):
            behind = [s.topic for s in streams if not s.caught_up(stamp)]
            raise AssertionError(f'{", ".join(behind)}: nothing stamped after the end of the '
                                 f'motion within {timeout:g} s (the recording is behind)')

    def catch_up(self, timeout: float = CATCH_UP_WAIT) -> bool:
        """Wait (at most ``timeout`` s) until each live joint stream carries a sample from now on.

        A stream silent for :data:`LIVE_WITHIN` (a stopped or frozen node) is
        not waited for.  Returns whether the live ones caught up; it does not
        raise: the caller's own assertions say what is missing.
        """
        from pkm_control.tools.testing.harness import wait_for
        stamp = ros_stamp_now(self.client)
        streams = [s for s in (self.joint_states, self.joint_commands) if s.live()]
        return wait_for(lambda: all(s.caught_up(stamp) for s in streams), timeout)

    def marks(self) -> dict:
        """Attribute name -> current count, to look later at what came after this moment."""
        return {name: getattr(self, name).mark() for name in RECORDED}

    def close(self) -> None:
        """Stop every recorder (what was recorded stays readable).

        Each recording takes both joint streams at the control rate: a
        script that makes one per run and keeps them all (as the fault
        campaign did) slows its client until the statuses it waits for
        arrive seconds late.
        """
        for name in RECORDED:
            getattr(self, name).close()
