"""Send targets and paths to a node set and wait for the verdict and the end of the motion.

:class:`MotionCommands` is the half of :class:`~pkm_control.tools.testing.nodeset.NodeSet`
that talks to the running nodes: it publishes a geometry_msgs/PointStamped on
``tool_target`` or a nav_msgs/Path on ``tool_path``, matches the guard's
answer on ``guard_status`` (a ``sequence`` above every one seen before, for the
same request kind, as ``pkm-send`` does) and follows ``trajectory_status``
until the motion has gone ``moving`` and back to ``idle``, or ended
``holding`` or in ``fault``.  Every wait raises a
:class:`~pkm_control.tools.testing.harness.WaitTimeout` that says what it
waited for, and fails at once with the node's output if a node dies.

Points are in the workpiece frame {w} (m) unless a frame is named.
"""

from __future__ import annotations

import math
import os
import time
from typing import NamedTuple, Optional

import numpy as np

from pkm_control.contract import (GuardKey, GuardRequest, GuardVerdict, Service, Topic,
                                  TrajectoryKey, TrajectoryState)
from pkm_control.tools.send import status_values
from pkm_control.tools.testing.harness import WaitTimeout, wait_for
from pkm_control.tools.testing.recorders import ros_stamp_now
from pkm_control.tools.toolpath import ToolPath, path_feed, read_toolpath

__all__ = ['Verdict', 'Run', 'MotionCommands', 'program_up_to']

VERDICT_TIMEOUT = 20.0         # s from publishing to the guard's answer
DEFAULT_MOTION_TIMEOUT = 600.0  # s when the verdict gives no planned duration
POLL = 0.02                    # s between looks at the recordings
SAME_POINT = 1e-9              # m: a start this close to the first point adds no approach
AT_REST_BAND = 1e-6            # m: sliders this still are at rest (pkm-send's band)
AT_REST_WINDOW = 0.1           # s over which they must stay still
AT_REST_TIMEOUT = 5.0          # s the drives may take to settle after the last command


class Verdict(NamedTuple):
    """The guard's answer to one request (``guard_status``).

    ``accepted``: the verdict is 'accepted'; ``code``: 'OK' or the guard's
    rejection code; ``message``: the reason, for people; ``values``: every
    key of the status, parsed (:class:`pkm_control.contract.GuardKey`).
    """

    accepted: bool
    code: str
    message: str
    values: dict


class Run(NamedTuple):
    """A path sent and followed to its end (see :meth:`MotionCommands.run_path`).

    ``state``: the trajectory state it ended in (None if it was rejected);
    ``reason``: why it ended that way ('' when done); ``polyline``: the
    programmed path in {w} (m) with the approach from ``start``, what the
    contour error is measured against; ``duration``: from the verdict to the
    end (s); ``marks``: the recording counts when the path was sent
    (``Recording.marks()``) or None.
    """

    verdict: Verdict
    state: Optional[TrajectoryState]
    reason: str
    polyline: np.ndarray
    start: np.ndarray
    duration: float
    marks: Optional[dict]

    @property
    def done(self) -> bool:
        """True if the path was accepted and the motion ended idle."""
        return self.verdict.accepted and self.state is TrajectoryState.IDLE

    def __str__(self):
        if not self.verdict.accepted:
            return f'path rejected: {self.verdict.code}: {self.verdict.message}'
        text = f'path accepted, motion ended {self.state} after {self.duration:.2f} s'
        return text + (f': {self.reason}' if self.reason else '')

    def __repr__(self):
        # What pytest shows for ``assert run.done, run``: the story, not the arrays.
        return f'Run({self})'


def _state(values: dict):
    try:
        return TrajectoryState(values.get(TrajectoryKey.STATE))
    except ValueError:
        return None


def program_up_to(program: str, block: str, folder: str) -> str:
    """A copy of ``program`` up to and with its first line starting with ``block``, then ``%``.

    For a test that needs only the first part of a long program (the
    demo's contour and boss, ``block='N120 '``).  :return: The copy's path in ``folder``.
    """
    lines = open(program).read().splitlines()
    last = next(k for k, line in enumerate(lines) if line.startswith(block))
    name = f'{os.path.splitext(os.path.basename(program))[0]}_to_{block.strip()}.nc'
    path = os.path.join(folder, name)
    with open(path, 'w') as handle:
        handle.write('\n'.join(lines[:last + 1] + ['%']) + '\n')
    return path


def as_toolpath(path) -> ToolPath:
    """A ToolPath from a ToolPath, a CSV or G-code file name, or points in {w} (m).

    Points are (N, 2), z = 0 (the plane of the mechanism), or (N, 3).
    """
    if isinstance(path, ToolPath):
        return path
    if isinstance(path, (str, bytes)) or hasattr(path, '__fspath__'):
        return read_toolpath(str(path))
    points = np.atleast_2d(np.asarray(path, dtype=float))
    n = len(points)
    return ToolPath(points, np.zeros(n, int), np.full(max(n - 1, 0), np.nan),
                    np.zeros(max(n - 1, 0), bool), '<points>')


class MotionCommands:
    """Targets, paths, stops and faults for a running node set (mixed into NodeSet).

    Needs from the host: ``client`` (a RosClient in the set's namespace),
    ``machine``, ``joint_names``, ``where()`` and ``check_alive()``.
    """

    def __init__(self):
        self.trajectory_status = None
        self.guard_status = None
        self._publishers = {}
        # guard_status index where the running ik_node's verdicts begin: a
        # restarted ik_node counts its sequence from 1 again, so the
        # sequences of the one before must not hide its answers.
        self.verdict_epoch = 0

    def _start_commands(self) -> None:
        from pkm_control.tools.testing.recorders import StatusRecording
        self.trajectory_status = StatusRecording(self.client, Topic.TRAJECTORY_STATUS)
        self.guard_status = StatusRecording(self.client, Topic.GUARD_STATUS)

    def wait(self, predicate, timeout: float, what: str) -> None:
        """Wait for ``predicate``; fail at once if a node dies, or with ``what`` on timeout."""
        def check():
            self.check_alive()
            return predicate()
        if not wait_for(check, timeout, POLL):
            last = self.trajectory_status.last() if self.trajectory_status else {}
            raise WaitTimeout(f'{self.where()}timed out after {timeout:g} s waiting for {what} '
                              f'(trajectory state last seen: '
                              f'{last.get(TrajectoryKey.STATE, "none")})')
        # What the nodes reported up to now, the recordings made here may not
        # have received yet (a loaded test process reads its subscriptions
        # late): let the live streams catch up with this moment.
        for recording in getattr(self, 'recordings', ()):
            recording.catch_up()

    def _publisher(self, msg_type, topic: str):
        if topic not in self._publishers:
            self._publishers[topic] = self.client.publisher(msg_type, topic, 10)
        return self._publishers[topic]

    # ------------------------------------------------------------ where the tool is
    def joint_positions(self, timeout: float = 10.0) -> np.ndarray:
        """The joint positions (n,) (m) from the next ``joint_states`` message."""
        from sensor_msgs.msg import JointState
        got = []
        subscription = self.client.node.create_subscription(
            JointState, Topic.JOINT_STATES, got.append, 10)
        try:
            self.wait(lambda: got, timeout, f'a message on {self.client.resolve("joint_states")}')
        finally:
            self.client.node.destroy_subscription(subscription)
        msg = got[-1]
        index = {name: i for i, name in enumerate(msg.name)}
        return np.array([msg.position[index[n]] for n in self.joint_names])

    def tool_position(self, timeout: float = 10.0) -> np.ndarray:
        """The tool point in {w} (m): DK of the measured sliders, (x, y), and z with a Z slide."""
        from pkm_control.tools.testing.audit import tool_points
        return tool_points(self.machine, self.joint_positions(timeout))[0]

    # ------------------------------------------------------------ requests
    def _verdict_after(self, request: str, publish, timeout: float) -> Verdict:
        start = self.guard_status.mark()
        baseline = max((v.get(GuardKey.SEQUENCE, 0)
                        for v in self.guard_status.values(self.verdict_epoch)
                        if isinstance(v.get(GuardKey.SEQUENCE), int)), default=0)
        publish()
        found = []

        def answered():
            for msg in self.guard_status.messages(start):
                values = status_values(msg)
                sequence = values.get(GuardKey.SEQUENCE)
                if values.get(GuardKey.REQUEST) == request and isinstance(sequence, int) \
                        and sequence > baseline:
                    found.append(Verdict(values.get(GuardKey.VERDICT) == GuardVerdict.ACCEPTED,
                                         str(values.get(GuardKey.CODE, '')), msg.message,
                                         values))
                    return True
            return False
        self.wait(answered, timeout,
                  f'a verdict on {self.client.resolve(Topic.GUARD_STATUS)} for the {request} sent')
        return found[0]

    def send_target(self, x: float, y: float, frame: str = '',
                    timeout: float = VERDICT_TIMEOUT, z: float = 0.0) -> Verdict:
        """Publish a tool target on ``tool_target`` and return the guard's verdict.

        :param x: Target x (m) in ``frame``.
        :param y: Target y (m).
        :param z: Target z (m), the Z slide's (0 on a machine without one).
        :param frame: '' or the ik_node's workpiece_frame for {w}, its base_frame for {b}.
        """
        from geometry_msgs.msg import PointStamped
        publisher = self._publisher(PointStamped, Topic.TOOL_TARGET)
        msg = PointStamped()
        msg.header.stamp = self.client.node.get_clock().now().to_msg()
        msg.header.frame_id = frame
        msg.point.x, msg.point.y, msg.point.z = float(x), float(y), float(z)
        return self._verdict_after(GuardRequest.TOOL_TARGET, lambda: publisher.publish(msg),
                                   timeout)

    def set_feed(self, feed: float) -> None:
        """Set the IK node's ``feed_rate`` (m/s) for the next paths.

        :raises AssertionError: with the node's reason if it refuses the value.
        """
        result = self.client.set_parameters('ik_node', feed_rate=float(feed))[0]
        assert result.successful, f'{self.where()}ik_node refused feed_rate {feed:g} m/s: ' \
            f'{result.reason}'

    def send_path(self, path, feed: float = None, frame: str = '',
                  timeout: float = VERDICT_TIMEOUT) -> Verdict:
        """Publish a path on ``tool_path`` and return the guard's verdict.

        :param path: (N, 2) points in ``frame`` (m), a CSV or G-code file, or a ToolPath.
        :param feed: Feed (m/s) to set first; None keeps the node's, except that
            a file programming a feed sets that one (as pkm-send does).
        :param frame: '' or the ik_node's workpiece_frame for {w}, its base_frame for {b}.
        """
        from geometry_msgs.msg import PoseStamped
        from nav_msgs.msg import Path
        toolpath = as_toolpath(path)
        if feed is None and toolpath.source != '<points>':
            feed = path_feed(toolpath).feed_rate
        if feed is not None:
            self.set_feed(feed)
        publisher = self._publisher(Path, Topic.TOOL_PATH)
        msg = Path()
        msg.header.stamp = self.client.node.get_clock().now().to_msg()
        msg.header.frame_id = frame
        points = np.asarray(toolpath.points, dtype=float)
        for x, y, z in np.column_stack([points[:, :2], points[:, 2] if points.shape[1] > 2
                                        else np.zeros(len(points))]):
            pose = PoseStamped(header=msg.header)
            position = pose.pose.position
            position.x, position.y, position.z = float(x), float(y), float(z)
            pose.pose.orientation.w = 1.0
            msg.poses.append(pose)
        return self._verdict_after(GuardRequest.TOOL_PATH, lambda: publisher.publish(msg),
                                   timeout)

    # ------------------------------------------------------------ the motion
    def wait_motion_end(self, since: int, timeout: float) -> tuple:
        """Follow ``trajectory_status`` from index ``since`` to the end of the motion.

        The end is ``idle`` after ``moving``, or ``holding`` / ``fault`` at any
        time, or setpoints refused.

        :return: (state, reason): the final TrajectoryState and '' or why it
            did not end idle.
        """
        refused_before = self.trajectory_status.last().get(TrajectoryKey.SETPOINTS_REFUSED)
        outcome = []

        def ended():
            started = False
            for values in self.trajectory_status.values(since):
                state = _state(values)
                refused = values.get(TrajectoryKey.SETPOINTS_REFUSED)
                if isinstance(refused, int) and isinstance(refused_before, int) \
                        and refused > refused_before:
                    outcome.append((state, 'setpoints refused: '
                                    f'{values.get(TrajectoryKey.LAST_REFUSAL, "")}'))
                elif state is TrajectoryState.FAULT:
                    outcome.append((state, f'fault: {values.get(TrajectoryKey.LAST_FAULT, "")}'))
                elif state is TrajectoryState.HOLDING:
                    outcome.append((state, 'stopped (~/stop) before the end'))
                elif state is TrajectoryState.MOVING:
                    started = True
                elif started and state is TrajectoryState.IDLE:
                    outcome.append((state, ''))
                if outcome:
                    return True
            return False
        topic = self.client.resolve(Topic.TRAJECTORY_STATUS)
        self.wait(ended, timeout, f'the motion to end ({topic} moving, then idle, holding or '
                  'fault)')
        return outcome[0]

    def run_path(self, path, feed: float = None, frame: str = '', timeout: float = None,
                 recording=None) -> Run:
        """Send a path, wait for the verdict and, if accepted, for the end of the motion.

        :param path: As :meth:`send_path`.
        :param timeout: For the motion (s); default twice the guard's planned
            duration plus 10 s.
        :param recording: A Recording to mark at the send (``Run.marks``), so
            that the audit looks at this motion only.
        :return: The :class:`Run`; assert on ``run.done`` (its str says what happened).
        """
        toolpath = as_toolpath(path)
        start = self.tool_position()
        points = np.asarray(toolpath.points, dtype=float)
        if len(start) > points.shape[1]:  # 2-D points on a machine with Z: z = 0, as sent
            points = np.column_stack([points, np.zeros(len(points))])
        polyline = points if np.linalg.norm(start - points[0]) <= SAME_POINT \
            else np.vstack([start, points])
        marks = recording.marks() if recording is not None else None
        since = self.trajectory_status.mark()
        verdict = self.send_path(toolpath, feed, frame)
        if not verdict.accepted:
            return Run(verdict, None, verdict.message, polyline, start, 0.0, marks)
        if timeout is None:
            planned = verdict.values.get(GuardKey.DURATION)
            timeout = (2.0 * planned + 10.0 if isinstance(planned, (int, float))
                       and math.isfinite(planned) else DEFAULT_MOTION_TIMEOUT)
        began = time.monotonic()
        state, reason = self.wait_motion_end(since, timeout)
        duration = time.monotonic() - began
        if recording is not None:
            recording.wait_caught_up(ros_stamp_now(self.client))
            if state is TrajectoryState.IDLE:
                self.wait_at_rest(recording.joint_states)
        return Run(verdict, state, reason, polyline, start, duration, marks)

    def wait_at_rest(self, joint_states, band: float = AT_REST_BAND,
                     window: float = AT_REST_WINDOW, timeout: float = AT_REST_TIMEOUT) -> None:
        """Wait until the recorded sliders stay within ``band`` (m) for ``window`` (s).

        The drives settle for a while after the last command; the final
        position is the one measured at rest.

        :param joint_states: A JointRecording of ``joint_states``.
        :raises WaitTimeout: if they still move after ``timeout`` s.
        """
        def at_rest():
            samples = joint_states.samples(max(len(joint_states) - 2000, 0))
            if len(samples) < 2 or samples.stamps[-1] - samples.stamps[0] < window:
                return False
            recent = samples.positions[samples.stamps >= samples.stamps[-1] - window]
            return float(np.ptp(recent, axis=0).max()) <= band
        self.wait(at_rest, timeout, f'the sliders to rest (within {band:g} m over {window:g} s '
                  f'on {joint_states.topic})')

    def stop_motion(self):
        """Call ``trajectory_node/stop`` (the jerk-limited stop); its Trigger response."""
        from std_srvs.srv import Trigger
        return self.client.call(Trigger, Service.TRAJECTORY_STOP)

    def reset(self):
        """Call ``trajectory_node/reset`` (leave holding or fault); its Trigger response."""
        from std_srvs.srv import Trigger
        return self.client.call(Trigger, Service.TRAJECTORY_RESET)

    def set_faults(self, **faults) -> None:
        """Inject faults at run time (sim_axes_node ``fault_*`` parameters).

        :raises AssertionError: with the node's reason if it refuses one.
        """
        for (name, _), result in zip(faults.items(),
                                     self.client.set_parameters('sim_axes_node', **faults)):
            assert result.successful, f'{self.where()}sim_axes_node refused {name}: ' \
                f'{result.reason}'

    def reset_faults(self):
        """Call ``sim_axes_node/reset_faults`` (every fault back to neutral); its response."""
        from std_srvs.srv import Trigger
        return self.client.call(Trigger, 'sim_axes_node/reset_faults')
