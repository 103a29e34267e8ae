"""The ROS half of pkm-send: its node, and one run from connecting to the verdict.

:class:`Link` is the sender's rclpy node: subscriptions that store what
arrives (the main loop decides), the tool_path publisher and the MCAP
recorder.  :class:`Sender` runs the steps: find the node set, take the
guard_status baseline, check (or ``--reset``) the trajectory node, set the
feed, send the path and await its verdict; an accepted path is followed by
:class:`~pkm_control.tools.send.follow.MotionWatch`.  :func:`run_ros`
wraps a run in rclpy and makes Ctrl-C and SIGTERM the operator's stop.

Verdict matching: guard_status is transient local, so on connecting the
sender receives the last verdicts of earlier requests.  It waits for the
publisher to match and for that history to arrive, takes the highest
``sequence`` seen as the baseline, and accepts only a ``tool_path``
verdict with a larger ``sequence`` that arrives after it sent its path.
"""

from __future__ import annotations

import math
import os
import time
from typing import NamedTuple, Optional

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import PointStamped, PoseStamped
from nav_msgs.msg import Path
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from trajectory_msgs.msg import JointTrajectory

from pkm_control.contract import (ENDING_STATES, GuardKey, GuardRequest, GuardVerdict, Service,
                                  Topic, ToolStateMetrics, TrajectoryKey, TrajectoryState)
from pkm_control.ros.common import STATUS_QOS
from pkm_control.tools.exits import ExitCode, Interrupt
from pkm_control.tools.send.codes import Failure, Rejection, SendCode
from pkm_control.tools.send.follow import MotionWatch
from pkm_control.tools.send.progress import Output
from pkm_control.tools.send.record import Recorder
from pkm_control.tools.send.report import (RunRecord, RunReport, offending_line, status_values,
                                           summarise, write_plot)
from pkm_control.tools.send.services import NodeServices
from pkm_control.tools.toolpath import ToolPath

__all__ = ['DEFAULT_MOTION_TIMEOUT', 'Link', 'Sender', 'run_ros']

# Without a planned duration from the guard, give the motion this long (s).
DEFAULT_MOTION_TIMEOUT = 600.0
# Settle time (s) after the guard_status publisher matched, for its
# transient-local history to arrive before the sequence baseline is taken.
HISTORY_SETTLE = 0.3
# Longest wait (s) for the first tool_state and trajectory_status before
# sending; without them the approach and the trajectory state are unknown.
STATE_WAIT = 5.0
# A trajectory node in these states refuses setpoints (or is about to):
# the path would be accepted and never run.
NOT_READY_STATES = ENDING_STATES | {TrajectoryState.STOPPING}
# A start closer than this (m) to the first pose needs no approach segment.
SAME_POINT = 1e-9

# Volatile where history would only be stale; reliable so that no state
# change is lost; best effort for the streams, which matches publishers of
# either reliability.
EVENTS_QOS = QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.VOLATILE, history=HistoryPolicy.KEEP_LAST)
STREAM_QOS = QoSProfile(depth=50, reliability=ReliabilityPolicy.BEST_EFFORT,
                        durability=DurabilityPolicy.VOLATILE, history=HistoryPolicy.KEEP_LAST)
# What --record writes: (topic, type, QoS).
RECORDED_TOPICS = (
    (Topic.TOOL_PATH, Path, EVENTS_QOS),
    (Topic.GUARD_STATUS, DiagnosticStatus, EVENTS_QOS),
    (Topic.TRAJECTORY_STATUS, DiagnosticStatus, EVENTS_QOS),
    (Topic.TOOL_STATE, PointStamped, STREAM_QOS),
    (Topic.JOINT_SETPOINTS, JointTrajectory, EVENTS_QOS),
    (Topic.JOINT_COMMANDS, JointState, STREAM_QOS),
    (Topic.JOINT_STATES, JointState, STREAM_QOS),
)


class GuardMessage(NamedTuple):
    """A guard_status as received: monotonic time (s), its values, the message."""

    time: float
    values: dict
    message: DiagnosticStatus


class TrajectoryMessage(NamedTuple):
    """A trajectory_status as received: monotonic time (s) and its values."""

    time: float
    values: dict


class ToolPoint(NamedTuple):
    """A tool_state point as received: monotonic time (s), (x, y) (m, {w})."""

    time: float
    point: tuple


class LambdaSample(NamedTuple):
    """tool_state/metrics as received: monotonic time (s), lambda1, lambda2."""

    time: float
    lambda1: float
    lambda2: float


class Link:
    """The sender's node in ``namespace``: what it hears, kept in order of arrival.

    :param namespace: The node set's namespace ('' for the root).
    :param record: MCAP file to record the run to, or None.
    """

    def __init__(self, namespace: str, record: Optional[str] = None):
        namespace = '/' + namespace.strip('/') if namespace.strip('/') else '/'
        self.node = Node(f'pkm_send_{os.getpid()}', namespace=namespace)
        self.executor = SingleThreadedExecutor()
        self.executor.add_node(self.node)
        self.path_publisher = self.node.create_publisher(Path, Topic.TOOL_PATH, 10)
        self.verdicts = []          # GuardMessage
        self.trajectory = []        # TrajectoryMessage
        self.tool_points = []       # ToolPoint
        self.tool_z = []            # tool_state z (m), one per ToolPoint
        self.lambdas = []           # LambdaSample
        self.guard_subscription = self.node.create_subscription(
            DiagnosticStatus, Topic.GUARD_STATUS, self._on_guard, STATUS_QOS)
        # Transient local like the publisher: the trajectory node's current
        # state arrives on the match, not only with its next 10 Hz status.
        self.node.create_subscription(DiagnosticStatus, Topic.TRAJECTORY_STATUS,
                                      self._on_trajectory, STATUS_QOS)
        self.node.create_subscription(PointStamped, Topic.TOOL_STATE, self._on_tool_state,
                                      STREAM_QOS)
        self.node.create_subscription(Float64MultiArray, Topic.TOOL_STATE_METRICS,
                                      self._on_metrics, STREAM_QOS)
        self.recorder = Recorder(self.node, record, RECORDED_TOPICS) if record else None

    @property
    def namespace(self) -> str:
        """The node's namespace without a trailing '/' ('' for the root)."""
        return self.node.get_namespace().rstrip('/')

    def _on_guard(self, msg):
        self.verdicts.append(GuardMessage(time.monotonic(), status_values(msg), msg))

    def _on_trajectory(self, msg):
        self.trajectory.append(TrajectoryMessage(time.monotonic(), status_values(msg)))

    def _on_tool_state(self, msg):
        self.tool_points.append(ToolPoint(time.monotonic(), (msg.point.x, msg.point.y)))
        self.tool_z.append(msg.point.z)

    def _on_metrics(self, msg):
        if len(msg.data) > ToolStateMetrics.LAMBDA2:
            self.lambdas.append(LambdaSample(time.monotonic(),
                                             float(msg.data[ToolStateMetrics.LAMBDA1]),
                                             float(msg.data[ToolStateMetrics.LAMBDA2])))

    def latest_trajectory(self) -> dict:
        """The latest trajectory_status values ({} before the first)."""
        return self.trajectory[-1].values if self.trajectory else {}

    def state_seen(self, state: TrajectoryState, since: int) -> bool:
        """Whether a trajectory_status from index ``since`` on reported ``state``."""
        return any(m.values.get(TrajectoryKey.STATE) == state for m in self.trajectory[since:])

    def spin_until(self, predicate, timeout: float) -> bool:
        """Spin until ``predicate()`` holds (True) or ``timeout`` s have passed (False)."""
        deadline = time.monotonic() + timeout
        while True:
            if predicate():
                return True
            remaining = deadline - time.monotonic()
            if remaining <= 0.0:
                return False
            self.executor.spin_once(timeout_sec=min(0.05, remaining))

    def path_message(self, points) -> Path:
        """The nav_msgs/Path of (N, 2) points (m), stamped now, frame '' ({w})."""
        msg = Path()
        msg.header.stamp = self.node.get_clock().now().to_msg()
        msg.header.frame_id = ''
        for x, y in points:
            pose = PoseStamped()
            pose.header = msg.header
            pose.pose.position.x = float(x)
            pose.pose.position.y = float(y)
            pose.pose.orientation.w = 1.0
            msg.poses.append(pose)
        return msg

    def close(self) -> None:
        """Finish the recording, then take the node down."""
        if self.recorder is not None:
            self.recorder.close()
        self.executor.shutdown()
        self.node.destroy_node()


class Sender:
    """One run of pkm-send on its link: everything up to and after the verdict.

    :param link: The run's :class:`Link`.
    :param path: The tool path to send.
    :param options: pkm-send's parsed command line.
    :param out: Where to talk.
    :param report: Filled as the run goes (feed set, verdict, summary).
    """

    def __init__(self, link: Link, path: ToolPath, options, out: Output, report: RunReport):
        self.link = link
        self.services = NodeServices(link, out)
        self.path = path
        self.options = options
        self.out = out
        self._stamp = None  # s, our path's header.stamp once sent (ik_node echoes it)
        self.report = report

    @property
    def accepted(self) -> bool:
        """Whether the guard accepted our path (a motion may be running)."""
        verdict = self.report.verdict or {}
        return verdict.get(GuardKey.VERDICT) == GuardVerdict.ACCEPTED

    def _fail(self, failure: Failure) -> Failure:
        self.out.error(failure.reason)
        return failure

    def run(self, feed: Optional[float]) -> Optional[Failure]:
        """Send the path with ``feed`` (m/s, None: the IK node's) and follow it to the end.

        :return: None when the path ran to its end, else why not.
        """
        deadline = time.monotonic() + self.options.connect_timeout
        failure = self._connect(deadline)
        if failure is not None:
            return self._fail(failure)
        baseline, stale = self._baseline(deadline)
        failure = self._check_trajectory_node(deadline)
        if failure is not None:
            return self._fail(failure)
        # Our setpoints were refused if this count grows during the motion.
        refused_before = self.link.latest_trajectory().get(TrajectoryKey.SETPOINTS_REFUSED)
        if feed is not None:
            failure = self.services.set_feed(feed, deadline)
            if failure is not None:
                return self._fail(failure)
            self.report.feed_rate_set = float(feed)
        record, sent_at = self._send()
        found = self._await_verdict(baseline, stale)
        if found is None:
            return self._fail(Failure.of(
                SendCode.NO_VERDICT, f'no verdict on {self.link.namespace}/guard_status within '
                f'{self.options.verdict_timeout:g} s of sending the path'))
        index, verdict = found
        values = verdict.values
        self.report.verdict = values
        if values.get(GuardKey.VERDICT) != GuardVerdict.ACCEPTED:
            return self._rejected(verdict)
        limit = self._accepted(values)
        duration = values.get(GuardKey.DURATION)
        if isinstance(duration, (int, float)):
            record.planned_duration = float(duration)
        watch = MotionWatch(self.link, self.out, refused_before)
        failure = watch.follow(record, index, sent_at, limit)
        if failure is not None and failure.code == SendCode.MOTION_TIMEOUT:
            self.services.stop_motion()
        self._conclude(record)
        return self._fail(failure) if failure is not None else None

    def _connect(self, deadline: float) -> Optional[Failure]:
        """Wait for the IK node (a tool_path subscriber) and the guard_status publisher."""
        link, ns = self.link, self.link.namespace
        if not link.spin_until(lambda: link.path_publisher.get_subscription_count() > 0,
                               deadline - time.monotonic()):
            return Failure.of(SendCode.NO_IK_NODE,
                              f'no node subscribes to {ns}/{Topic.TOOL_PATH} within '
                              f'{self.options.connect_timeout:g} s: is the node set running '
                              f'(pkm-bringup) in this namespace and ROS_DOMAIN_ID?')
        if not link.spin_until(lambda: link.guard_subscription.get_publisher_count() > 0,
                               deadline - time.monotonic()):
            return Failure.of(SendCode.NO_GUARD_STATUS,
                              f'nobody publishes {ns}/{Topic.GUARD_STATUS}')
        return None

    def _baseline(self, deadline: float):
        """(highest guard_status sequence seen, number of verdicts seen) once history is in.

        Transient-local history arrives right after the match; wait for it
        (and for a tool point: the approach starts there) before taking the
        baseline.  trajectory_status comes at 10 Hz: one is due within the
        same wait.
        """
        link = self.link
        settle_end = time.monotonic() + HISTORY_SETTLE
        link.spin_until(lambda: time.monotonic() >= settle_end and link.tool_points
                        and link.trajectory,
                        max(HISTORY_SETTLE, min(STATE_WAIT, deadline - time.monotonic())))
        sequences = [v.values.get(GuardKey.SEQUENCE) for v in link.verdicts]
        baseline = max((s for s in sequences if isinstance(s, int)), default=0)
        return baseline, len(link.verdicts)

    def _check_trajectory_node(self, deadline: float) -> Optional[Failure]:
        """Fail if the trajectory node holds, stops or is in fault (after ``--reset``)."""
        link, ns = self.link, self.link.namespace
        state = link.latest_trajectory().get(TrajectoryKey.STATE)
        if self.options.reset and state in ENDING_STATES:
            failure = self.services.reset(state, deadline)
            if failure is not None:
                return failure
        latest = link.latest_trajectory()
        state = latest.get(TrajectoryKey.STATE)
        if state in NOT_READY_STATES:
            why = latest.get(TrajectoryKey.LAST_FAULT) if state == TrajectoryState.FAULT else ''
            return Failure.of(SendCode.TRAJECTORY_NOT_READY,
                              f'{ns}/trajectory_node is {state}' + (f' ({why})' if why else '')
                              + f': call {ns}/{Service.TRAJECTORY_RESET} first '
                              '(pkm-send --reset); nothing was sent')
        if not link.trajectory:
            self.out.info(f'no {ns}/{Topic.TRAJECTORY_STATUS} yet: is the trajectory node '
                          'running?')
        return None

    def _send(self):
        """Publish the path; (the run's record, the time it was sent (s, monotonic))."""
        link, path = self.link, self.path
        start = link.tool_points[-1].point if link.tool_points else None
        commanded = path.points
        if start is not None and math.hypot(start[0] - path.points[0, 0],
                                            start[1] - path.points[0, 1]) > SAME_POINT:
            commanded = np.vstack([start, path.points])
        record = RunRecord(commanded)
        message = link.path_message(path.points)
        self._stamp = message.header.stamp.sec + message.header.stamp.nanosec * 1e-9
        link.path_publisher.publish(message)
        sent_at = time.monotonic()
        self.out.info(f'sent {len(path)} poses to {link.namespace}/{Topic.TOOL_PATH}; waiting '
                      'for the guard')
        return record, sent_at

    def _our_verdict(self, baseline: int, stale: int):
        """(index, GuardMessage) of the first verdict on our path, or None."""
        for index in range(stale, len(self.link.verdicts)):
            verdict = self.link.verdicts[index]
            values = verdict.values
            if values.get(GuardKey.REQUEST, GuardRequest.TOOL_PATH) != GuardRequest.TOOL_PATH:
                continue
            stamp = values.get(GuardKey.REQUEST_STAMP)
            if isinstance(stamp, float) and stamp > 0.0:
                # The echo of our path's stamp: a verdict of the history
                # that reached us after the baseline is not ours.
                if stamp != self._stamp:
                    continue
                return index, verdict
            sequence = values.get(GuardKey.SEQUENCE)
            if isinstance(sequence, int) and sequence <= baseline:
                continue
            return index, verdict
        return None

    def _await_verdict(self, baseline: int, stale: int):
        if not self.link.spin_until(lambda: self._our_verdict(baseline, stale) is not None,
                                    self.options.verdict_timeout):
            return None
        return self._our_verdict(baseline, stale)

    def _rejected(self, verdict: GuardMessage) -> Rejection:
        values, reason = verdict.values, verdict.message.message
        where = offending_line(self.path, values)
        code = values.get(GuardKey.CODE, SendCode.REJECTED)
        out = self.out
        out.error(f'rejected: {code}: {reason}')
        if where.line is not None:
            what = (' (the approach from the current tool position to the first point)'
                    if where.approach else '')
            out.error(f'  {self.path.source}:{where.line}: {where.text}{what}')
        x, y = values.get(GuardKey.X), values.get(GuardKey.Y)
        if isinstance(x, (int, float)) and isinstance(y, (int, float)):
            out.error(f'  at x={x:.6f} y={y:.6f} m (workpiece frame)'
                      + (f', segment ending at pose {where.segment}'
                         if where.segment is not None else ''))
        return Rejection(code, reason, ExitCode.REJECTED, where)

    def _accepted(self, values: dict) -> float:
        """Say what the guard accepted; the motion's time limit (s)."""
        duration = values.get(GuardKey.DURATION)
        timed = isinstance(duration, (int, float))
        self.out.info(f'accepted (sequence {values.get(GuardKey.SEQUENCE)}): feed '
                      f'{values.get(GuardKey.FEED_RATE, float("nan")):.4f} m/s'
                      + (' (limited by the joint limits)'
                         if values.get(GuardKey.FEED_LIMITED) else '')
                      + (f', planned {duration:.2f} s' if timed else ''))
        if self.options.timeout is not None:
            return self.options.timeout
        if timed and math.isfinite(duration):
            return 2.0 * duration + 10.0
        return DEFAULT_MOTION_TIMEOUT

    def _conclude(self, record: RunRecord) -> None:
        """The summary (and the plot) of a followed motion, whatever its end."""
        self.out.finish_bar()
        self.report.summary = summarise(record, self.path, self.report.verdict)
        if self.options.plot:
            write_plot(self.options.plot, record, self.path)
            self.out.info(f'plot written to {self.options.plot}')
        if self.link.recorder is not None:
            self.out.info(f'recorded {self.link.recorder.count} messages to '
                          f'{self.options.record}')


def run_ros(path: ToolPath, feed: Optional[float], options, out: Output, report: RunReport,
            ros_args) -> None:
    """One run in its own rclpy context; the outcome is in ``report``.

    :param ros_args: ``--ros-args ...`` from the command line (remappings, ...).
    """
    # No rclpy signal handler: Ctrl-C must leave the context alive so that
    # the stop request can still go out.
    rclpy.init(args=['pkm-send', *ros_args], signal_handler_options=SignalHandlerOptions.NO)
    # Ctrl-C is the operator's stop, and pkm-bringup stops its sender with
    # SIGINT too: it must never be ignored (Interrupt.install).
    Interrupt.install()
    link = None
    try:
        link = Link(options.namespace, options.record)
        sender = Sender(link, path, options, out, report)
        try:
            report.failure = sender.run(feed)
        except (KeyboardInterrupt, RuntimeError) as exc:
            if not Interrupt.caused(exc):
                raise
            out.finish_bar()
            out.error('interrupted')
            if sender.accepted:
                sender.services.stop_motion()
            report.failure = Failure.of(SendCode.INTERRUPTED, 'interrupted')
    finally:
        if link is not None:
            link.close()
        rclpy.try_shutdown()
