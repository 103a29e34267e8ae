"""pkm-send for part programs: the text on ``tool_program``, followed on ``program_status``.

The controller interprets and certifies the program (ik_node, README "Part
programs"); the sender publishes the file's text as std_msgs/String on
``tool_program`` (as any ROS client may), sets ``program_start_line`` and
``optional_stop`` on the IK node first, knows its answer by
``program_status`` ``program_id`` (the first 16 hex digits of the text's
SHA-256), shows the state and the current line while it runs, prints each
pause (M0, M1, a tool change with its tool number) and waits for the
operator (``pkm-ctl resume`` calls ``ik_node/resume_program``), or, with
``--auto-resume S``, resumes by itself after S seconds.  The summary gives
the time, the planned per-feed times and the Z moves.
"""

from __future__ import annotations

import dataclasses
import hashlib
import math
import time
from typing import Optional

from diagnostic_msgs.msg import DiagnosticStatus
from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters
from std_msgs.msg import String
from std_srvs.srv import Trigger

from pkm_control.contract import ProgramKey, Service, Topic, TrajectoryKey
from pkm_control.ros.common import STATUS_QOS
from pkm_control.tools.exits import ExitCode, Interrupt
from pkm_control.tools.send.codes import Failure, Rejection, SendCode, SourceLocation
from pkm_control.tools.send.report import status_values
from pkm_control.tools.send.session import Link

__all__ = ['ProgramSummary', 'format_program_summary', 'program_progress', 'program_id',
           'ProgramSender', 'run_program']

# The name ik_node gives the program text in its messages (it has no file).
PROGRAM_SOURCE = 'tool_program'
# s between two progress lines on stderr.
PROGRESS_PERIOD = 0.5
# s for the transient-local program_status history to arrive before sending.
HISTORY_SETTLE = 0.3


def program_id(text: str) -> str:
    """What ik_node calls the program in program_status: 16 hex digits of its SHA-256."""
    return hashlib.sha256(text.encode('utf-8')).hexdigest()[:16]


@dataclasses.dataclass
class ProgramSummary:
    """What a program run adds up to (seconds, metres)."""

    time: float                 # from the verdict to done (pauses included)
    planned_duration: float     # motions and dwells, as certified
    feed_times: dict            # planned s per feed ('rapid', 'F600' in program units/min)
    dwell_time: float
    pauses: int                 # pauses waited for (M0, M1, tool changes)
    pause_time: float           # s spent paused
    z_moves: int                # pure Z moves (plunges, retracts)
    z_travel: float             # m of Z in them
    lines_seen: int             # distinct lines reported while running
    last_line: int
    final_position: tuple       # tool_state (x, y, z) at the end, m


def program_progress(values: dict, elapsed: float, paused: float, planned: float) -> str:
    """The progress line of a program run (stderr, every PROGRESS_PERIOD).

    :param values: The newest program_status values (ProgramKey).
    :param elapsed: s since the verdict, pauses included.
    :param paused: s of it spent paused (M0, M1, tool changes), the pause
        under way included: the program's own time is the rest, the figure
        that meets the planned duration at the end.
    :param planned: The certified duration of motions and dwells (s); NaN
        for a program whose motion is timed ahead as it runs.
    """
    run = elapsed - paused
    of = (f'{run:.1f} of {planned:.1f} s planned' if math.isfinite(planned) else
          f'{run:.1f} s (timed ahead as it runs)')
    waited = f' + {paused:.1f} s paused' if paused > 0.0 else ''
    return (f'{values.get(ProgramKey.STATE)} line {values.get(ProgramKey.LINE)}  {of}{waited}  '
            f'tool T{values.get(ProgramKey.TOOL)}  spindle {values.get(ProgramKey.SPINDLE)}  '
            f'coolant {values.get(ProgramKey.COOLANT)}')


def format_program_summary(s: ProgramSummary) -> str:
    """The summary lines pkm-send prints for a program."""
    feeds = ', '.join(f'{k} {v:.2f} s' for k, v in s.feed_times.items()) or 'none'
    x, y, z = (tuple(s.final_position) + (math.nan,) * 3)[:3]
    # A program with a motion timed ahead in stretches has no planned total.
    planned = (f'planned {s.planned_duration:.2f} s of motion and dwells'
               if math.isfinite(s.planned_duration) else 'motion timed ahead as it ran')
    return '\n'.join([
        f'time            {s.time:.2f} s ({planned}, {s.pause_time:.2f} s in {s.pauses} '
        f'pauses)',
        f'per feed        {feeds}',
        f'dwells          {s.dwell_time:.2f} s',
        f'Z moves         {s.z_moves} ({1e3 * s.z_travel:.1f} mm of Z)',
        f'lines           {s.lines_seen} reported, ended at line {s.last_line}',
        f'final position  x={x:.6f} y={y:.6f} z={z:.6f} m',
    ])


def _feed_times(text) -> dict:
    out = {}
    for item in str(text or '').split():
        key, _, value = item.partition('=')
        try:
            out[key] = float(value)
        except ValueError:
            continue
    return out


class ProgramSender:
    """One program run of pkm-send on its link (:class:`~.session.Link`).

    :param link: The run's :class:`~.session.Link` (its node, trajectory_status, tool_state).
    :param text: The program.
    :param source: The file name, put in place of ``tool_program`` in messages.
    :param options: pkm-send's options (``start_line``, ``optional_stop``,
        ``auto_resume``, timeouts).
    """

    def __init__(self, link, text: str, source: str, options, out, report):
        self.link, self.text, self.source = link, text, source
        self.options, self.out, self.report = options, out, report
        self.id = program_id(text)
        node = link.node
        self.publisher = node.create_publisher(String, Topic.TOOL_PROGRAM, 10)
        self.statuses = []  # (monotonic s, values, message)
        self.subscription = node.create_subscription(
            DiagnosticStatus, Topic.PROGRAM_STATUS, self._on_status, STATUS_QOS)

    def _on_status(self, msg):
        values = status_values(msg)
        if str(values.get(ProgramKey.PROGRAM_ID)) == self.id:
            self.statuses.append((time.monotonic(), values, msg.message))

    def _named(self, text: str) -> str:
        return str(text).replace(f'{PROGRAM_SOURCE}:', f'{self.source}:')

    def _set_parameters(self, deadline) -> Optional[Failure]:
        node = self.link.node
        client = node.create_client(SetParameters, Service.IK_SET_PARAMETERS)
        try:
            if not client.wait_for_service(timeout_sec=max(deadline - time.monotonic(), 0.5)):
                return Failure.of(SendCode.NO_PARAMETER_SERVICE,
                                  f'{Service.IK_SET_PARAMETERS} is not available')
            request = SetParameters.Request()
            request.parameters = [
                Parameter(name='program_start_line', value=ParameterValue(
                    type=ParameterType.PARAMETER_INTEGER,
                    integer_value=int(self.options.start_line)))]
            if self.options.optional_stop is not None:
                request.parameters.append(Parameter(name='optional_stop', value=ParameterValue(
                    type=ParameterType.PARAMETER_BOOL, bool_value=self.options.optional_stop)))
            future = client.call_async(request)
            if not self.link.spin_until(future.done, max(deadline - time.monotonic(), 2.0)):
                return Failure.of(SendCode.NO_PARAMETER_SERVICE,
                                  f'{Service.IK_SET_PARAMETERS} did not answer')
            for parameter, answer in zip(request.parameters, future.result().results):
                if not answer.successful:
                    return Failure.of(SendCode.FEED_REFUSED, f'the IK node refused '
                                      f'{parameter.name}: {answer.reason}')
            return None
        finally:
            node.destroy_client(client)

    def _resume(self) -> str:
        node = self.link.node
        client = node.create_client(Trigger, Service.RESUME_PROGRAM)
        try:
            if not client.wait_for_service(timeout_sec=5.0):
                return f'{Service.RESUME_PROGRAM} is not available'
            future = client.call_async(Trigger.Request())
            if not self.link.spin_until(future.done, 5.0):
                return f'{Service.RESUME_PROGRAM} did not answer'
            return future.result().message
        finally:
            node.destroy_client(client)

    def run(self, connect_deadline: float) -> Optional[Failure]:
        """Send the program and follow it to its end; None when done, else why not."""
        link, out = self.link, self.out
        if not link.spin_until(lambda: self.publisher.get_subscription_count() > 0,
                               connect_deadline - time.monotonic()):
            return Failure.of(SendCode.NO_IK_NODE, f'no node subscribes to '
                              f'{link.namespace}/{Topic.TOOL_PROGRAM} within '
                              f'{self.options.connect_timeout:g} s: is the node set running?')
        failure = self._set_parameters(connect_deadline)
        if failure is not None:
            return failure
        settle = time.monotonic() + HISTORY_SETTLE
        link.spin_until(lambda: time.monotonic() >= settle, HISTORY_SETTLE + 0.1)
        seen = len(self.statuses)
        self.publisher.publish(String(data=self.text))
        out.info(f'sent {self.source} ({len(self.text.splitlines())} lines, program '
                 f'{self.id}) on {link.namespace}/{Topic.TOOL_PROGRAM}, from line '
                 f'{self.options.start_line}; waiting for the verdict')
        if not link.spin_until(lambda: len(self.statuses) > seen,
                               self.options.verdict_timeout):
            return Failure.of(SendCode.NO_VERDICT, f'no program_status for {self.id} within '
                              f'{self.options.verdict_timeout:g} s of sending it')
        _, values, message = self.statuses[seen]
        if values.get(ProgramKey.STATE) == 'rejected':
            return self._rejected(values, message)
        out.info(self._named(message))
        return self._follow(seen, time.monotonic())

    def _rejected(self, values, message) -> Rejection:
        line = values.get(ProgramKey.LINE)
        line = int(line) if isinstance(line, (int, float)) and line > 0 else None
        code = str(values.get(ProgramKey.CODE) or SendCode.REJECTED)
        reason = self._named(message)
        self.out.error(f'rejected: {code}: {reason}')
        text = ''
        if line is not None and line <= len(self.text.splitlines()):
            text = self.text.splitlines()[line - 1].strip()
            self.out.error(f'  {self.source}:{line}: {text}')
        return Rejection(code, reason, ExitCode.REJECTED, SourceLocation(line, None, text))

    def _follow(self, seen: int, verdict_at: float) -> Optional[Failure]:
        link, out, options = self.link, self.out, self.options
        limit = options.timeout if options.timeout is not None else math.inf
        first = self.statuses[seen][1]
        planned = float(first.get(ProgramKey.DURATION) or math.nan)
        if options.timeout is None and math.isfinite(planned) and options.auto_resume is not None:
            # Waiting for an operator has no limit; resuming by itself, the
            # run has its planned time, twice, and the pauses.
            limit = 2.0 * planned + 30.0 + 10.0 * options.auto_resume
        lines, pauses, pause_time = set(), 0, 0.0
        index, printed, paused_at, resume_at = seen, -math.inf, None, None
        values = first
        while True:
            link.spin_until(lambda: len(self.statuses) > index, PROGRESS_PERIOD / 5)
            Interrupt.raise_if_lost()
            for _, values, message in self.statuses[index:]:
                state = values.get(ProgramKey.STATE)
                line = values.get(ProgramKey.LINE)
                if state == 'running' and isinstance(line, (int, float)):
                    lines.add(int(line))
                if state == 'paused' and paused_at is None:
                    paused_at = time.monotonic()
                    pauses += 1
                    out.finish_bar()
                    reason = values.get(ProgramKey.PAUSE_REASON, '')
                    if options.auto_resume is not None:
                        resume_at = paused_at + options.auto_resume
                        out.error(f'paused: {reason}; resuming by itself in '
                                  f'{options.auto_resume:g} s (--auto-resume)')
                    else:
                        out.error(f'paused: {reason}; pkm-ctl resume goes on')
                elif state != 'paused' and paused_at is not None:
                    pause_time += time.monotonic() - paused_at
                    paused_at, resume_at = None, None
            index = len(self.statuses)
            state = values.get(ProgramKey.STATE)
            now = time.monotonic()
            if resume_at is not None and now >= resume_at:
                out.info(f'resume: {self._resume()}')
                resume_at = math.inf
            if state == 'done':
                break
            if state in ('rejected', 'stopped'):
                out.finish_bar()
                trajectory = link.latest_trajectory()
                code = (SendCode.TRAJECTORY_FAULT if trajectory.get(TrajectoryKey.STATE)
                        == 'fault' else SendCode.MOTION_STOPPED)
                return Failure.of(code, f'the program {state} at line '
                                  f'{values.get(ProgramKey.LINE)}: '
                                  f'{values.get(ProgramKey.PAUSE_REASON, "")}')
            if now - verdict_at > limit:
                return Failure.of(SendCode.MOTION_TIMEOUT, f'the program did not end within '
                                  f'{limit:.1f} s')
            if now - printed >= PROGRESS_PERIOD:
                printed = now
                waiting = 0.0 if paused_at is None else now - paused_at
                out.info(program_progress(values, now - verdict_at, pause_time + waiting, planned))
        point = link.tool_points[-1].point if link.tool_points else (math.nan, math.nan)
        z = link.tool_z[-1] if link.tool_z else math.nan
        self.report.summary = ProgramSummary(
            time=time.monotonic() - verdict_at, planned_duration=planned,
            feed_times=_feed_times(values.get(ProgramKey.FEED_TIMES)),
            dwell_time=float(values.get(ProgramKey.DWELL_TIME) or 0.0), pauses=pauses,
            pause_time=pause_time, z_moves=int(values.get(ProgramKey.Z_MOVES) or 0),
            z_travel=float(values.get(ProgramKey.Z_TRAVEL) or 0.0), lines_seen=len(lines),
            last_line=int(values.get(ProgramKey.LINE) or 0),
            final_position=(point[0], point[1], z))
        return None



def run_program(text: str, source: str, options, out, report, ros_args) -> None:
    """One program run in its own rclpy context (as :func:`~.session.run_ros`)."""
    import rclpy
    from rclpy.signals import SignalHandlerOptions

    from pkm_control.tools.send.services import NodeServices
    rclpy.init(args=['pkm-send', *ros_args], signal_handler_options=SignalHandlerOptions.NO)
    Interrupt.install()
    link = None
    try:
        link = Link(options.namespace, options.record)
        sender = ProgramSender(link, text, source, options, out, report)
        try:
            report.failure = sender.run(time.monotonic() + options.connect_timeout)
            if report.failure is not None:
                out.error(report.failure.reason)
        except (KeyboardInterrupt, RuntimeError) as exc:
            if not Interrupt.caused(exc):
                raise
            out.finish_bar()
            out.error('interrupted')
            NodeServices(link, out).stop_motion()
            report.failure = Failure.of(SendCode.INTERRUPTED, 'interrupted')
    finally:
        if link is not None:
            link.close()
        rclpy.try_shutdown()
