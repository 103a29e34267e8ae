"""ik_node: guarded inverse kinematics over ROS (a thin adapter over pkm_control.planning).

Subscribes ``tool_target`` (geometry_msgs/PointStamped) and ``tool_path``
(nav_msgs/Path) (and the jogs, below), in the workpiece frame (``workpiece_frame``, or an empty
frame_id) or the base frame (``base_frame``, transformed), plus
``joint_states`` (sensor_msgs/JointState, matched by name; best effort, so
reliable and best-effort publishers both match) and ``trajectory_status``.
Points carry z: on a machine with the Z slide (three ``joint_names``) the
tool z in {w} (the base frame shares it), on one without a z other than 0
is refused Z_NOT_AVAILABLE.  Every target or path is checked as a whole
by :class:`pkm_control.planning.Guard` from the current tool position
(direct kinematics of the latest ``joint_states``), one request at a time.
A path message of more than ``INLINE_REQUEST`` bytes (about 50 poses) is planned on a worker thread
(:class:`~pkm_control.ros.ik_motion.PlanWorker`), so that feedback,
``tool_state``, ``/diagnostics`` and the parameter services keep their
rates while a long path is planned; the result comes back to the executor
thread as a task (``executor.create_task``) and is published from there.  A target or
a smaller path plans in a few ms, less than the hand-off costs: it is
planned in the subscription's callback.  The windows go out first, then
``guard_status``, then the log line.  Exactly one ``guard_status``
(diagnostic_msgs/DiagnosticStatus, reliable, transient local) answers each
request, with the verdict's keys (see
:meth:`pkm_control.planning.Verdict.key_values`), ``sequence``, ``plan_time``
and ``windows``.

An admitted motion goes out as consecutive ``joint_setpoints`` windows
(trajectory_msgs/JointTrajectory: stamp zero, positions, velocities and
accelerations in every point, ``time_from_start`` the motion's path time),
slices of the certified setpoints of about ``window_duration`` s and at most
``window_max_knots`` knots that share their boundary knot
(:mod:`pkm_control.planning.windows`): the first window (starting at path
time 0: a new motion) with the verdict, and the second with it if the first
is shorter than ``window_lead``; then, whenever ``trajectory_status``
reports that the follower holds every window sent (``path_time_end``) and
less than ``window_lead`` of path time is left ahead of ``path_time``, or
less than ``ik_motion.NEED_AHEAD`` past ``path_time_needed`` (how far the
follower must hold the motion not to stop on its own), the next ones until
both are covered.  A stop, a fault or the end of
the motion drops the windows not sent.

Monitoring: ``tool_state`` (geometry_msgs/PointStamped, workpiece frame, the
stamp of the joint_states it comes from; z is the Z slide, 0 without one)
and ``tool_state/metrics`` (std_msgs/Float64MultiArray, data = [lambda1,
lambda2, parallel_distance, serial_distance], the labels in layout.dim[0].label), both at most
``tool_state_rate`` and only when new feedback came; ``/diagnostics`` at 1 Hz.

The start is the direct kinematics of the measured joints, snapped onto
the joint range and the work area when it lies outside by no more than
``start_tolerance`` (encoder quantisation at a corner); farther out, the
guard rejects the motion at sample 0.

Homing gate: while ``sim_axes_status`` says a joint is not homed
(``homing_state``, ``{joint}_homed``), every request is refused NOT_HOMED
(nothing published) and ``tool_state`` is not published (direct kinematics
of unreferenced positions means nothing).  Without any ``sim_axes_status``
(drives that do not publish one) there is no gate, as before.

A request is BUSY (answered at once, nothing published) while another is
being planned, while windows of the admitted motion are still to be sent,
and while a motion it published is running: until its planned end, and for
as long after as ``trajectory_status`` says moving, paused or stopping; a
trajectory_status of holding or fault, or idle after moving, ends it
earlier (a stop ends it).  Parameter changes are refused while busy, and when they would make the
configuration inconsistent (the reason names the parameter and the bound).
A geometry change keeps the work area (the workpiece does not move) and is
refused if the new geometry cannot reach all of it.

Corners: with ``blend_tolerance`` 0 (the default) the tool stops exactly at
every vertex of a path; with ``blend_tolerance`` > 0 (the YAML files: 20 um)
corners turning by at most ``blend_max_angle`` are blended within that
distance and the speed runs on through them, and the guard checks and
times the blended path that is executed (``guard_status`` adds
``blended_corners`` and ``exact_stops``).

A ``tool_path`` is taken serialised and read on the worker thread
(:func:`~pkm_control.ros.ik_messages.path_request_from_cdr`: the positions
as one numpy view when every pose's frame_id has the same length), so that
a path of 10^6 poses does not hold the executor while rclpy would build a
Python object per pose.

Jogging (:mod:`pkm_control.planning.jog`): ``jog`` (geometry_msgs/TwistStamped,
linear x, y, z in m/s in the workpiece or base frame; z only with the Z slide;
angular must be 0, else UNSUPPORTED_JOG_AXIS) and ``jog_increment`` (geometry_msgs/PointStamped,
a displacement dx, dy, dz in m; dz only with the Z slide).  Each jog message is planned
through the same ``Guard.plan`` as a target and answered on ``guard_status``
(request ``jog`` or ``jog_increment``).  A continuous jog is ONE straight
move from the measured tool point along v to the work area's edge (or the
end of the Z stroke, ``z_range``) at feed ``|v|`` (capped at
``jog_speed_max``; the reason says so), cut into windows of at most a tenth
of ``jog_timeout`` (:func:`~pkm_control.planning.jog.jog_windows`)
and released by a :class:`~pkm_control.ros.ik_motion.JogRun`: only up to
the path time the follower reaches by the deadline, the last message's
arrival plus ``jog_timeout``, checked on every trajectory_status and every
JOG_TICK.  A message with the same frame and velocity renews it: the
deadline moves on, nothing is planned (its guard_status says renewal, no
windows).  At the deadline an empty ``joint_setpoints`` ends the motion
(the trajectory node stops along the path, then idle, no ~/reset); had it
been lost, the follower stops before the open end of what it holds
(WINDOW_LATE): within ``jog_timeout`` plus the stop after the last message
either way (a dead man).  Another velocity plans a new move (the trajectory
node joins it); zero velocity ends the running jog in the same way, stopping
along its path (idle after, no ~/reset); an increment moves to the
current point + d at ``jog_increment_feed``.  ``jog_joints``
(sensor_msgs/JointState, velocity per slider name, m/s, capped at
``jog_joint_speed_max``) is the way out of a position that violates a bound
(:mod:`pkm_control.planning.joint_jog`): a straight joint-space move of
v * ``jog_timeout``, admitted only if it improves every bound the start
violates and keeps the others (else JOG_WORSENS or the bound's code), one
minimum-jerk quintic.  A jog replaces a running jog, and is BUSY while
anything else runs.

Part programs (:mod:`pkm_control.planning.program_run`): ``tool_program``
(std_msgs/String, the G-code text) is interpreted with the program
parameters (``work_offset_g54`` .. ``g59``, ``tool_lengths``,
``block_delete``, from ``program_start_line``) and certified whole from
the measured start on the worker thread (one ``guard_status``, request
``tool_program``); then its motions run one after the other as above,
with dwells, pauses (M0, M1 with ``optional_stop``, a tool change) that
wait for ``~/resume_program`` (std_srvs/Trigger) and the end at M2 / M30.
A dwell counts from ``trajectory_status`` ``motion_end_stamp`` (the end of
the motion before it), and the motion after it is sent when it begins,
its first window stamped to start when the dwell ends: the rest in
``joint_commands`` is G4 P, whatever the hops take (when they take less).
``program_status`` (diagnostic_msgs/DiagnosticStatus, keys
:class:`pkm_control.contract.ProgramKey`) says the state, the line (from
``trajectory_status`` ``path_time``), spindle, coolant and tool.  A stop
or a fault leaves the program ``stopped``; after ``trajectory_node/reset``,
``~/resume_program`` re-plans it from the line where it stopped.

Shutdown: SIGINT and SIGTERM end the node with exit code 0 (see ``main``).

The node's helpers: :mod:`~pkm_control.ros.ik_params` (the parameters,
declared from ``planning.GUARD_PARAMETERS`` and ``IK_NODE_PARAMETERS``, and a
change checked as a whole), :mod:`~pkm_control.ros.ik_messages` (message
conversions) and :mod:`~pkm_control.ros.ik_motion` (whether a motion runs).

Run: ``ik_node --ros-args --params-file config/common.yaml --params-file
config/orthoglide.yaml``.
"""

from __future__ import annotations

import hashlib
import math
import sys
import time
from typing import NamedTuple, Optional

import numpy as np
from builtin_interfaces.msg import Time as TimeMsg
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PointStamped, TwistStamped
from nav_msgs.msg import Path
from rcl_interfaces.msg import SetParametersResult
from rclpy.logging import LoggingSeverity
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, String
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory

from pkm_control.contract import (ENDING_STATES, GuardKey, GuardRequest, GuardVerdict,
                                   IkDiagnosticsKey, ProgramKey, Service, Topic, TrajectoryKey,
                                   TrajectoryState)
from pkm_control.machine import describe_z
from pkm_control.outcome import CommonCode, format_value
from pkm_control.planning import Guard, GuardCode, Verdict, resolve_frame
from pkm_control.planning.jog import JogSettings, jog_windows, plan_jog, stop_path_time
from pkm_control.planning.joint_jog import plan_joint_jog
from pkm_control.planning.program_run import (ProgramPlan, ProgramRun, ProgramState,
                                              StepKind, dwell_rest_from, plan_program)
from pkm_control.planning.windows import Windows, cut_windows
from pkm_control.program import ProgramError, interpret
from pkm_control.ros.cdr import JointStateReader, JointTrajectoryWriter
from pkm_control.ros.common import (SETPOINT_QOS, STATUS_QOS, STREAM_QOS, DrainingSubscription,
                                    LeanNode, PolledSubscription,
                                    declare_joint_names, declare_machine, declare_z_range,
                                    log_line, run_node)
from pkm_control.ros.ik_messages import (diagnostics_message, guard_status_message,
                                         jog_increment_request, jog_request,
                                         joint_jog_request,
                                         path_request_from_cdr, request_stamp, target_request,
                                         tool_state_messages)
from pkm_control.ros.ik_motion import (DELIVERY_TIMEOUT, FOLLOWER_DEFAULTS, ChunkResult, JogRun,
                                       MotionWatch, PlanWorker, TimingAhead, WindowFeed,
                                       stop_rule)
from pkm_control.runtime.codes import FollowerCode
from pkm_control.runtime.drives.homing import not_homed_reason
from pkm_control.ros.ik_limits import (LIMIT_PARAMETERS, internal_error, path_refusal,
                                       program_refusal)
from pkm_control.ros.ik_params import (GATED_PARAMETERS, JOG_PARAMETERS, PROGRAM_PARAMETERS,
                                       candidate, declare_guard, declare_node_parameters)
from pkm_control.ros.refusal_log import RefusalLog

NODE_NAME = 'ik_node'
DIAGNOSTICS_PERIOD = 1.0  # s
# Feedback: the newest sample counts; best effort matches any publisher.
FEEDBACK_QOS = QoSProfile(depth=5, reliability=ReliabilityPolicy.BEST_EFFORT,
                          durability=DurabilityPolicy.VOLATILE,
                          history=HistoryPolicy.KEEP_LAST)
# Every request must get its answer: KEEP_ALL, so that this node's reader
# never drops a request it has received (KEEP_LAST 1000 drops the oldest
# once 1000 wait unread, and a loaded host answers only 30-50 requests a
# second: a burst reaches that).  A reliable sender with KEEP_ALL (this profile) is then held
# back by DDS flow control instead of losing requests; one with KEEP_LAST
# can still overwrite requests in its own history before they leave, which
# no receiver can see: guard_status counts (sequence, accepted_count,
# rejected_count) tell it.
REQUEST_QOS = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.VOLATILE, history=HistoryPolicy.KEEP_ALL)
# guard_status: as STATUS_QOS, but a history deep enough that every answer to
# a burst of requests reaches a reader that keeps up with the node's rate
# on average (depth 10 lost 96 of 1500 answers to NaN targets sent back to
# back).  A late joiner gets up to this many past answers: a sender tells
# its own by request_stamp.
GUARD_STATUS_QOS = QoSProfile(depth=2000, reliability=ReliabilityPolicy.RELIABLE,
                              durability=DurabilityPolicy.TRANSIENT_LOCAL,
                              history=HistoryPolicy.KEEP_LAST)
WINDOW_PARAMETERS = ('window_duration', 'window_lead', 'window_max_knots')
# s an admitted motion waits for a joint_setpoints subscriber before NO_FOLLOWER:
# only a request at start-up waits (once matched, the count is cached), and a
# loaded 2-core host has been seen to take more than 1 s to show the
# trajectory node in this node's graph.
FOLLOWER_MATCH_WAIT = 3.0
LARGE_REQUEST = 1_000_000  # bytes: a plan of more is announced in the log when it starts
# A target, or a path message of at most this many bytes (about 50 poses),
# is planned on the executor thread: it plans in a few ms, less than the
# hand-off to the worker and back costs the executor in wake-ups, and
# feedback waits no longer than that.
INLINE_REQUEST = 4096
# Requests that replace a running jog instead of being BUSY.
JOG_REQUESTS = (GuardRequest.JOG, GuardRequest.JOG_INCREMENT, GuardRequest.JOG_JOINTS)
# s between program ticks: a dwell ends within this, the status follows the line.
PROGRAM_TICK = 0.05
# s between two program_status messages when nothing changed.
PROGRAM_STATUS_PERIOD = 1.0
# The name a program's messages give its text (the sender knows its file).
PROGRAM_SOURCE = 'tool_program'
# s: a continuous jog's windows are released, and its deadline checked, this
# often (between trajectory_status messages); a tenth of a jog window or so.
JOG_TICK = 0.01


def _now():
    return time.monotonic()


def _count(text):
    """A status value as an int; None if missing or not a number."""
    try:
        return int(text)
    except (TypeError, ValueError):
        return None


def _float(text) -> float:
    """A status value as a float; NaN if missing or not a number."""
    try:
        return float(text)
    except (TypeError, ValueError):
        return math.nan


class PlanContext(NamedTuple):
    """What a plan needs from the node, taken on the executor thread when it starts."""

    guard: Guard
    workpiece_frame: str
    base_frame: str
    joint_names: list
    feedback: Optional[tuple]  # (age s, joints (2,)) of the latest joint_states, or None
    feedback_timeout: float    # s
    start_tolerance: float     # m
    window_duration: float     # s
    window_max_knots: int
    jog: Optional[JogSettings] = None


class ProgramResult(NamedTuple):
    """A finished program plan, handed back to the executor thread."""

    sequence: int
    verdict: Verdict
    plan: Optional[ProgramPlan]
    line: int                   # the refused line (0 if none or accepted)
    plan_time: float            # s


def plan_program_request(text: str, context: PlanContext, settings: dict,
                         start_line: int) -> tuple:
    """Interpret and certify a program from the measured start: (verdict, plan or None, line)."""
    kind = GuardRequest.TOOL_PROGRAM
    offsets = {k: tuple(settings[f'work_offset_g{k}']) for k in range(54, 60)}
    lengths = {h + 1: float(v) for h, v in enumerate(settings['tool_lengths'])}
    try:
        program = interpret(text, PROGRAM_SOURCE, work_offsets=offsets, tool_lengths=lengths,
                            start_line=start_line, block_delete=settings['block_delete'])
    except ProgramError as error:
        return Verdict(error.code, str(error), request=kind), None, error.line or 0
    start, rejection = _measured_start(kind, context)
    if rejection is not None:
        return rejection, None, 0
    plan, verdict = plan_program(context.guard, program, start, settings['rapid_rate'],
                                 settings['optional_stop'], stream=True)
    line = 0
    if plan is None and 0 <= verdict.segment < len(program):
        line = int(program.line[verdict.segment])
    return verdict, plan, line


class PlanResult(NamedTuple):
    """A finished plan, handed back to the executor thread."""

    sequence: int
    verdict: Verdict
    windows: Optional[Windows]  # the admitted motion's windows (None if rejected)
    plan_time: float            # s, wall time of the whole job
    poses: int
    stamp: float = 0.0          # s, the request's header.stamp (echoed)


def plan_request(convert, msg, context: PlanContext) -> tuple:
    """Check and plan one request on the worker thread: (verdict, windows or None, poses).

    :param convert: ``target_request``, or ``path_request_from_cdr`` of the
        serialised Path, run here so that a large Path is converted off the
        executor thread.
    """
    request = convert(msg)
    verdict, windows = _plan(request, context)
    return verdict, windows, len(request.points)


def _plan(request, context: PlanContext) -> tuple:
    kind, frames = request.kind, request.frames
    if request.rejection is not None:
        return request.rejection, None
    guard = context.guard
    machine = guard.machine
    for frame in frames:
        if frame not in ('', context.workpiece_frame, context.base_frame):
            verdict = resolve_frame(np.empty((0, 2)), frame, context.workpiece_frame,
                                    context.base_frame, machine.work_area)[1]
            return Verdict(verdict.code, f'header.frame_id: {verdict.reason}',
                           request=kind), None
    if request.vector is not None:
        return _plan_jog(request, context)
    points = np.array(request.points, dtype=float)
    points = points.reshape(-1, points.shape[-1] if points.ndim == 2 else 3)
    verdict = guard.check_input(points, request=kind)
    if verdict is not None:
        return verdict, None
    in_base = np.array([frame == context.base_frame and frame != context.workpiece_frame
                        for frame in frames], dtype=bool)[:len(points)]
    if in_base.any():
        # {b} and {w} share the z axis: only x, y change frame.
        points[in_base, :2] = machine.work_area.to_workpiece(points[in_base, :2])
    start, rejection = _measured_start(kind, context)
    if rejection is not None:
        return rejection, None
    verdict = guard.plan(start, points, request=kind, stream=True)
    if not verdict.accepted:
        return verdict, None
    return verdict, cut_windows(verdict.trajectory, context.window_duration,
                                context.window_max_knots)


def _plan_jog(request, context: PlanContext) -> tuple:
    """A jog (:mod:`pkm_control.planning.jog`) from the measured start: (verdict, windows)."""
    vector = np.array(request.vector, dtype=float)
    if request.kind == GuardRequest.JOG_JOINTS:
        return _plan_joint_jog(vector, context)
    if context.guard.config.z_range is None:
        if vector[2] != 0.0:
            field = 'twist.linear.z' if request.kind == GuardRequest.JOG else 'point.z'
            return Verdict(GuardCode.UNSUPPORTED_JOG_AXIS, f'{request.kind} refused: {field} '
                           f'= {vector[2]!r}: this machine has no Z slide (it jogs x and y)',
                           request=request.kind), None
        vector = vector[:2]
    if request.frames[0] == context.base_frame != context.workpiece_frame:
        area = context.guard.work_area  # a direction: rotated, not shifted ({b} shares z)
        vector[:2] = area.to_workpiece(vector[:2]) - area.to_workpiece(np.zeros(2))
    start, rejection = _measured_start(request.kind, context)
    if rejection is not None:
        return rejection, None
    verdict = plan_jog(context.guard, start, context.feedback[1], vector, context.jog,
                       request.kind)
    if not verdict.accepted or verdict.trajectory is None:
        return verdict, None  # a refusal, or a stop (zero velocity): no windows
    if request.kind == GuardRequest.JOG:
        return verdict, jog_windows(context.guard, verdict.trajectory, context.jog,
                                    context.window_duration, context.window_max_knots)
    return verdict, cut_windows(verdict.trajectory, context.window_duration,
                                context.window_max_knots)


def _plan_joint_jog(velocity, context: PlanContext) -> tuple:
    """A joint jog (:mod:`pkm_control.planning.joint_jog`) from the measured sliders."""
    feedback = context.feedback
    kind = GuardRequest.JOG_JOINTS
    if feedback is None or feedback[0] > context.feedback_timeout:
        return Verdict(CommonCode.NO_FEEDBACK, f'{kind} refused: no fresh joint_states',
                       request=kind), None
    verdict = plan_joint_jog(context.guard, feedback[1], velocity, context.jog.timeout,
                             context.jog.joint_speed_max)
    if not verdict.accepted:
        return verdict, None
    return verdict, cut_windows(verdict.trajectory, context.window_duration,
                                context.window_max_knots)


def _measured_start(kind: str, context: PlanContext) -> tuple:
    """(start (2,), or (3,) with Z, in {w} (m), None) from the feedback, or (None, the refusal)."""
    feedback = context.feedback
    if feedback is None or feedback[0] > context.feedback_timeout:
        what = ('no joint_states with joints ' + ', '.join(context.joint_names)
                if feedback is None else
                f'the latest joint_states is {feedback[0]:.3f} s old (more than '
                f'feedback_timeout {context.feedback_timeout:g} s)')
        return None, Verdict(CommonCode.NO_FEEDBACK, f'{kind} refused: {what}: the current '
                             f'tool position is unknown', request=kind)
    start = start_point(context.guard, feedback[1], context.start_tolerance)
    if not np.isfinite(start).all():
        return None, Verdict(CommonCode.NO_FEEDBACK, f'{kind} refused: the measured joints '
                             f'{feedback[1].tolist()} m have no direct kinematics solution',
                             request=kind)
    return start, None


def start_point(guard: Guard, joints, tolerance: float):
    """The start of a motion: DK of the measured joints (m), snapped in if just outside.

    Snapped into the joint range and the work area when it is outside by
    at most ``tolerance`` (m): encoder quantisation and noise put a machine
    that stopped on the boundary (a work area corner) a hair outside;
    without the snap it could never leave.  A start farther out goes to
    the guard as it is, which rejects it at sample 0 naming the bound.
    NaN if there is no DK solution.  With the Z slide (joints (3,)) the
    start is (x, y, z), z snapped into z_range likewise.
    """
    machine = guard.machine
    span = machine.geometry.joint_range
    joints = np.array(joints, dtype=float)
    sliders = joints[:2]
    if (sliders >= -tolerance).all() and (sliders <= span + tolerance).all():
        joints[:2] = np.clip(sliders, 0.0, span)
    z_range = guard.config.z_range
    if len(joints) == 3 and z_range is not None and \
            z_range[0] - tolerance <= joints[2] <= z_range[1] + tolerance:
        joints[2] = min(max(joints[2], z_range[0]), z_range[1])
    point = guard.tool_point(joints)  # the point alone: its measures are the guard's to check
    area = machine.work_area
    snapped = np.clip(point[:2], 0.0, [area.width, area.height])
    if np.isfinite(point[:2]).all() and math.dist(point[:2], snapped) <= tolerance:
        point[:2] = snapped
    return point


class IkNode(LeanNode):
    """The guard as a ROS node; see the module docstring."""

    def __init__(self, **kwargs):
        super().__init__(NODE_NAME, **kwargs)
        self.machine = declare_machine(self, read_only=False)
        self.joint_names = declare_joint_names(self)
        self.z_range = declare_z_range(self, self.joint_names)
        self.guard = Guard(self.machine, declare_guard(self, self.machine, self.z_range))
        values = declare_node_parameters(self)
        self.workpiece_frame = values['workpiece_frame']
        self.base_frame = values['base_frame']
        self.feedback_timeout = values['feedback_timeout']
        self.start_tolerance = values['start_tolerance']
        self.window_values = {name: values[name] for name in WINDOW_PARAMETERS}
        self.jog = JogSettings(*(values[name] for name in JOG_PARAMETERS))
        self.program_values = {name: values[name] for name in PROGRAM_PARAMETERS}
        self.limit_values = {name: values[name] for name in LIMIT_PARAMETERS}

        self.sequence = 0
        self.counts = {GuardVerdict.ACCEPTED: 0, GuardVerdict.REJECTED: 0}
        self.busy_count = 0
        self.refusal_log = RefusalLog()
        self.last_code = ''
        self.feedback = None       # (receipt monotonic time, joints (2,), header stamp)
        self.feedback_new = False
        self.motion = MotionWatch(_now)
        self.work_area_verdict = None
        self.planning = None       # (sequence, kind) of the request being planned
        self.feed = None           # WindowFeed of the admitted motion
        self.ahead = None          # TimingAhead of its rest, if it is timed in stretches
        self.deferred_job = None   # a plan submitted while a chunk was being timed
        # The trajectory node's control_rate and feed_override, from its status
        # (TrajectoryKey.CONTROL_RATE, FEED_OVERRIDE: the parameters' names).
        self.follower_settings = dict(FOLLOWER_DEFAULTS)
        self.jogging = False       # the admitted motion is a jog (a jog replaces it)
        self.jog_key = None        # (frame_id, vx, vy, vz) of the jog being answered
        self.jog_run = None        # JogRun of the continuous jog whose windows are released
        self.program = None        # ProgramRun of the program being run
        self.program_text = ''     # its text (a resume re-plans from it)
        self.program_id = ''
        self.program_start_line = 1
        self.program_rejection = None  # (code, reason, line) of the last refused program
        self.program_sent = (None, -math.inf)  # (the status values sent, when)
        # ROS time (ns) the follower ended its last motion (trajectory_status
        # motion_end_stamp), and when the program's last motion was sent.
        self.motion_end_ns = None
        self.program_motion_sent_ns = 0
        self.program_replanned_lines = set()  # lines re-planned after a lost motion (once each)
        self.program_rest_from_ns = None  # ROS time (ns) the program's last dwell ends
        self._closing = False
        self.worker = PlanWorker(self._wake)

        self._follower_count = 0  # joint_setpoints subscribers when a follower was last seen
        self.setpoint_publisher = self.create_publisher(JointTrajectory, Topic.JOINT_SETPOINTS,
                                                        SETPOINT_QOS)
        # Published as CDR bytes: no message object per knot (ros/cdr.py).
        self.setpoint_writer = JointTrajectoryWriter(self.joint_names)
        self.guard_publisher = self.create_publisher(DiagnosticStatus, Topic.GUARD_STATUS,
                                                     GUARD_STATUS_QOS)
        self.tool_publisher = self.create_publisher(PointStamped, Topic.TOOL_STATE, STREAM_QOS)
        self.metrics_publisher = self.create_publisher(Float64MultiArray,
                                                       Topic.TOOL_STATE_METRICS, STREAM_QOS)
        self.diagnostics_publisher = self.create_publisher(DiagnosticArray, Topic.DIAGNOSTICS,
                                                           10)
        self.program_publisher = self.create_publisher(DiagnosticStatus, Topic.PROGRAM_STATUS,
                                                       STATUS_QOS)
        DrainingSubscription(self, String, Topic.TOOL_PROGRAM, self._on_program, REQUEST_QOS)
        self.create_service(Trigger, '~/resume_program', self._on_resume_program)
        self.create_timer(PROGRAM_TICK, self._program_tick)
        self._publish_program_status(force=True)  # idle: transient local, a client sees it
        DrainingSubscription(
            self, PointStamped, Topic.TOOL_TARGET,
            lambda msg: self._request(GuardRequest.TOOL_TARGET, target_request, msg),
            REQUEST_QOS)
        # Taken serialised: rclpy would make a Python object per pose on the
        # executor thread (15 s for 10^6 poses); the worker reads the
        # positions from the CDR bytes instead.
        DrainingSubscription(
            self, Path, Topic.TOOL_PATH,
            lambda data: self._request(GuardRequest.TOOL_PATH, path_request_from_cdr, data),
            REQUEST_QOS, raw=True)
        DrainingSubscription(
            self, TwistStamped, Topic.JOG,
            lambda msg: self._request(GuardRequest.JOG, jog_request, msg), REQUEST_QOS)
        DrainingSubscription(
            self, PointStamped, Topic.JOG_INCREMENT,
            lambda msg: self._request(GuardRequest.JOG_INCREMENT, jog_increment_request, msg),
            REQUEST_QOS)
        DrainingSubscription(
            self, JointState, Topic.JOG_JOINTS,
            lambda msg: self._request(GuardRequest.JOG_JOINTS,
                                      lambda m: joint_jog_request(m, self.joint_names), msg),
            REQUEST_QOS)
        # Read at each tool_state tick and at each request: nothing needs
        # the 500 Hz stream in between.  Taken serialised: only the newest
        # that names the sliders is read (a deserialisation costs as much as
        # five takes).
        self.joint_states = PolledSubscription(self, JointState, Topic.JOINT_STATES,
                                               FEEDBACK_QOS, raw=True)
        self._state_reader = JointStateReader()  # the newest read from its bytes
        self.create_subscription(DiagnosticStatus, Topic.TRAJECTORY_STATUS,
                                 self._on_trajectory_status, STATUS_QOS)
        # The homing gate: None while no sim_axes_status came (drives without
        # one: no gate), '' when homed, else why not.
        self.not_homed = None
        self.create_subscription(DiagnosticStatus, Topic.SIM_AXES_STATUS,
                                 self._on_drive_status, STATUS_QOS)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.add_post_set_parameters_callback(self._after_set_parameters)
        self.create_timer(1.0 / values['tool_state_rate'], self._publish_tool_state)
        self.create_timer(DIAGNOSTICS_PERIOD, self._publish_diagnostics)
        self._jog_timer = self.create_timer(JOG_TICK, self._jog_tick)
        self._jog_timer.cancel()  # runs only while a continuous jog's windows are released

        # The compiled kernels load now, before the node reports anything,
        # so that the first request does not pay for them.
        warm_up_began = time.perf_counter()
        self.guard.warm_up()
        warm_up_time = time.perf_counter() - warm_up_began
        log = self.get_logger()
        log.info(f'machine {self.machine.describe()}; '
                 f'{describe_z(self.joint_names, self.z_range)}')
        cfg = self.guard.config
        blending = (f'corners blended within {cfg.blend_tolerance:g} m up to '
                    f'{math.degrees(cfg.blend_max_angle):.4g} deg' if cfg.blend_tolerance > 0.0
                    else 'exact stop at every vertex')
        log.info(f'guard: lambda in [{cfg.lambda_min:.6g}, {cfg.lambda_max:.6g}], margins '
                 f'parallel {cfg.parallel_margin:g} serial {cfg.serial_margin:g}, spacing '
                 f'{cfg.sample_spacing:g} m, chord {cfg.chord_tolerance:g} m, feed '
                 f'{cfg.feed_rate:g} m/s, tool a {cfg.max_tool_acceleration:g} m/s^2 j '
                 f'{cfg.max_tool_jerk:g} m/s^3, joint v {list(cfg.max_joint_velocity)} a '
                 f'{list(cfg.max_joint_acceleration)} j {list(cfg.max_joint_jerk)}, '
                 f'{blending}; frames {self.workpiece_frame!r} (workpiece), '
                 f'{self.base_frame!r} (base); joints {self.joint_names}; windows '
                 f'{self._windows_text()}; kernels loaded in {warm_up_time:.3f} s')
        self._check_work_area()

    # ------------------------------------------------------------ feedback
    def _take_feedback(self):
        """Keep the newest joint_states waiting, if one names our sliders."""
        for data, received_ns in reversed(self.joint_states.take_all()):
            msg = self._state_reader.read(data)
            names = msg.name
            try:
                joints = np.array([msg.position[names.index(n)] for n in self.joint_names],
                                  dtype=float)
            except (ValueError, IndexError):
                continue  # not our sliders (or no positions): not feedback
            if not np.isfinite(joints).all():
                continue  # not a measurement: the trajectory node refuses it too (NON_FINITE)
            stamp = TimeMsg(sec=msg.stamp_ns // 1_000_000_000,
                            nanosec=msg.stamp_ns % 1_000_000_000)
            self.feedback = (received_ns * 1e-9, joints, stamp)  # _now()'s clock
            self.feedback_new = True
            return

    def _fresh_feedback(self):
        self._take_feedback()
        if self.feedback is None or _now() - self.feedback[0] > self.feedback_timeout:
            return None
        return self.feedback

    def _publish_tool_state(self):
        self._take_feedback()
        if not self.feedback_new or self.feedback is None or self.not_homed:
            return  # unreferenced positions: their direct kinematics means nothing
        self.feedback_new = False
        _, joints, stamp = self.feedback
        state = self.guard.tool_state(joints)
        if not np.isfinite(state.point).all():
            return
        point, metrics = tool_state_messages(state, stamp, self.workpiece_frame)
        self.tool_publisher.publish(point)
        self.metrics_publisher.publish(metrics)

    def _on_drive_status(self, msg):
        self.not_homed = not_homed_reason({kv.key: kv.value for kv in msg.values},
                                          self.joint_names)

    def _on_trajectory_status(self, msg):
        values = {kv.key: kv.value for kv in msg.values}
        state = values.get(TrajectoryKey.STATE, '')
        end_stamp = values.get(TrajectoryKey.MOTION_END_STAMP, '')
        self.motion_end_ns = int(end_stamp) if end_stamp.isdigit() else None
        for key in FOLLOWER_DEFAULTS:  # the first message is judged by these (stop_rule)
            value = _float(values.get(key))
            if math.isfinite(value) and value >= 0.0 and (value > 0.0 or key != 'control_rate'):
                self.follower_settings[key] = value
        run = self.program
        ended = self.motion.on_state(state, _count(values.get(TrajectoryKey.SETPOINTS_REFUSED)),
                                     _float(values.get(TrajectoryKey.PATH_TIME_END)))
        refusal = (f'joint_setpoints refused: {values.get(TrajectoryKey.LAST_REFUSAL, "")}'
                   if ended and self.motion.refused else '')
        if self.motion.lost():
            self._motion_lost()
            return
        if run is not None and run.moving:
            run.on_path_time(_float(values.get(TrajectoryKey.PATH_TIME)))
            if state in ENDING_STATES or refusal:
                line = run.stopped()
                self.get_logger().warning(f'program stopped at line {line} '
                                          f'({refusal or "trajectory_status " + state}): '
                                          f'{Service.RESUME_PROGRAM} re-plans from it')
        if ended or state in ENDING_STATES:
            if refusal:
                self.get_logger().warning(f'{refusal}: the motion is dropped')
            if self.feed is not None and self.feed.pending:
                self.get_logger().info(f'trajectory_status {state}: {self.feed.pending} '
                                       f'windows of the motion dropped')
            self.feed = self.jog_run = self.ahead = None
        elif self.jog_run is not None:
            self.jog_run.on_status(state, _float(values.get(TrajectoryKey.PATH_TIME)),
                                   _float(values.get(TrajectoryKey.PATH_TIME_END)),
                                   _float(values.get(TrajectoryKey.FEED_SCALE)), _now())
            self._release_jog()
        else:
            path_time = _float(values.get(TrajectoryKey.PATH_TIME))
            if self.ahead is not None and math.isfinite(path_time):
                self.ahead.path_time = path_time
                self._time_ahead()
            path_time_end = _float(values.get(TrajectoryKey.PATH_TIME_END))
            late = values.get(TrajectoryKey.PAUSE_CODE) == FollowerCode.WINDOW_LATE.value
            if self.feed is not None and self.feed.pending:
                needed = _float(values.get(TrajectoryKey.PATH_TIME_NEEDED))
                self._publish_windows(self.feed.on_status(state, path_time, path_time_end,
                                                          late, needed))
            if self.feed is not None and self.feed.stalled(state, path_time_end, late):
                self._end_stalled_motion()
        if run is not None and run.state == ProgramState.RUNNING:
            # The motion's end starts the next step now, not at the next tick.
            self._program_poll()

    def _end_stalled_motion(self) -> None:
        """The follower stands at the end of all that could be timed: the motion ends there.

        An empty ``joint_setpoints``: the follower, still on the path, goes
        idle at once (``TrajectoryFollower.finish``).  A program stops at
        the line reached; ``~/resume_program`` re-plans from it, from where
        the tool stands.
        """
        why, self.feed = self.feed.closed, None
        self._publish_motion_end()
        self.motion.cut()
        log = self.get_logger()
        run = self.program
        if run is None or not run.moving:
            log.error(f'{why}: the motion ended on the path where what was timed ends')
            return
        line = run.stopped(why)
        log.error(f'{why}: program stopped at line {line}; {Service.RESUME_PROGRAM} re-plans '
                  f'from it')
        self._publish_program_status(force=True)

    def _motion_lost(self) -> None:
        """The motion's first message never reached the follower: drop it; a program re-plans.

        A program stops at its line and, once per line, re-plans from it
        as ``~/resume_program`` would (certified again from where the tool
        stands); a second loss at that line leaves it stopped.
        """
        log = self.get_logger()
        why = (f'the trajectory node did not take the motion\'s first message within '
               f'{DELIVERY_TIMEOUT:g} s (trajectory_status idle: DDS had not matched its '
               f'subscription, as after its restart)')
        self.motion.give_up()
        self.feed = self.jog_run = self.ahead = None
        run = self.program
        if run is None or not run.moving:
            log.error(f'{why}: the motion is dropped, nothing moved; send it again')
            return
        line = run.stopped()
        if line in self.program_replanned_lines:
            log.error(f'{why}: program stopped at line {line} (lost there before); '
                      f'{Service.RESUME_PROGRAM} re-plans from it')
            self._publish_program_status(force=True)
            return
        self.program_replanned_lines.add(line)
        log.warning(f'{why}: program stopped at line {line}, re-planned from it')
        self._replan_program(line)

    def busy(self) -> bool:
        """A request is being planned, a motion published here runs, or a program."""
        return (self._motion_busy() or (self.program is not None and self.program.active
                                        and self.program.state != ProgramState.STOPPED))

    def _motion_busy(self) -> bool:
        return (self.worker.running or (self.feed is not None and self.feed.pending > 0)
                or self.motion.busy())

    def _busy_reason(self) -> str:
        run = self.program
        if not self._motion_busy() and run is not None and run.active:
            return (f'a program is {run.state.value} at line {run.line}'
                    + (f' ({run.step.reason}; {Service.RESUME_PROGRAM} goes on)'
                       if run.state == ProgramState.PAUSED else ''))
        if self.worker.running and self.planning is not None:
            sequence, kind = self.planning
            return f'{kind} #{sequence} is being planned; wait for its guard_status'
        if self.feed is not None and self.feed.pending:
            return (f'{self.motion.reason()}; {self.feed.pending} of its windows are still '
                    f'to be sent')
        return self.motion.reason()

    # ------------------------------------------------------------ requests
    def _request(self, kind, convert, msg):
        """A request arrived: handle it; an unexpected error is answered, never fatal."""
        sequence = self.sequence
        try:
            self._take_request(kind, convert, msg)
        except Exception as error:  # noqa: BLE001 - one bad message must not end the node
            self._refuse_internal(kind, error, sequence, msg)

    def _refuse_internal(self, kind, error, sequence, msg=None):
        """Answer INTERNAL_ERROR for a request whose handling raised ``error``."""
        if self.sequence == sequence:
            self.sequence += 1  # it failed before it was counted
        try:
            stamp = request_stamp(msg) if msg is not None else 0.0
        except Exception:  # noqa: BLE001 - the stamp is only echoed
            stamp = 0.0
        verdict = internal_error(kind, error, self.get_logger())
        self._answer(PlanResult(self.sequence, verdict, None, 0.0, 0, stamp))

    def _take_request(self, kind, convert, msg):
        """A target or path arrived: answer BUSY at once, or plan it on the worker."""
        self.sequence += 1
        stamp = request_stamp(msg)
        too_large = path_refusal(kind, msg, self.limit_values['max_path_poses'])
        if too_large is not None:
            # Before BUSY: the sender learns the bound, which waiting would not fix.
            self._answer(PlanResult(self.sequence, too_large, None, 0.0, 0, stamp))
            return
        # A jog replaces a running jog (the trajectory node joins it): BUSY
        # only while something else runs or is being planned.
        replaces = kind in JOG_REQUESTS and self.jogging and not self.worker.running
        linear = msg.twist.linear if kind == GuardRequest.JOG else None
        self.jog_key = (None if linear is None else
                        (msg.header.frame_id, linear.x, linear.y, linear.z))
        run = self.jog_run
        if run is not None and self.jog_key == run.key and not run.expired(_now()):
            self._renew_jog(run, stamp)
            return
        if self.program is not None and self.program.state == ProgramState.STOPPED \
                and not self._motion_busy():
            # Another request: the stopped program is given up (no resume).
            self.program = None
            self._publish_program_status(force=True)
        if self.busy() and not replaces:
            self._answer(PlanResult(self.sequence, Verdict(
                GuardCode.BUSY, f'{kind} refused: {self._busy_reason()}; nothing was '
                f'published', request=kind), None, 0.0, 0, stamp))
            return
        if self.not_homed:
            self._answer(PlanResult(self.sequence, Verdict(
                CommonCode.NOT_HOMED, f'{kind} refused: {self.not_homed}; call '
                f'{Service.SIM_AXES_HOME}', request=kind), None, 0.0, 0, stamp))
            return
        context = self._plan_context()
        sequence = self.sequence

        def job():
            began = time.perf_counter()
            try:
                verdict, windows, poses = plan_request(convert, msg, context)
            except Exception as error:  # noqa: BLE001 - answered, the node goes on
                verdict, windows, poses = internal_error(kind, error, self.get_logger()), None, 0
            return PlanResult(sequence, verdict, windows, time.perf_counter() - began, poses,
                              stamp)
        if not isinstance(msg, bytes) or len(msg) <= INLINE_REQUEST:
            self._answer(job())
            return
        self.planning = (sequence, kind)
        self.worker.submit(job)
        if isinstance(msg, bytes) and len(msg) > LARGE_REQUEST:
            self.get_logger().info(f'{kind} #{sequence}: planning a {len(msg) / 1e6:.1f} MB '
                                   f'message')
        self._publish_diagnostics()

    def _wake(self):
        # On the worker thread.  A task, not a guard condition: rclpy's
        # EventsExecutor has none, and both executors take tasks from any thread.
        executor = self.executor
        if not self._closing and executor is not None:
            executor.create_task(self._on_plan_done)

    def _on_plan_done(self):
        try:
            result = self.worker.result()
        except Exception as error:  # noqa: BLE001 - a job's bug: answered, not fatal
            kind = self.planning[1] if self.planning else GuardRequest.TOOL_PATH
            self.planning = None
            self._answer(PlanResult(self.sequence, internal_error(kind, error,
                                                                  self.get_logger()),
                                    None, 0.0, 0))
            return
        if isinstance(result, ChunkResult):
            self._on_chunk(result)
        elif result is not None:
            self.planning = None
            if isinstance(result, ProgramResult):
                self._answer_program(result)
            else:
                self._answer(result)
        if self.deferred_job is not None and not self.worker.running:
            job, self.deferred_job = self.deferred_job, None
            self.worker.submit(job)
        self._time_ahead()

    def _answer(self, result: PlanResult):
        verdict = result.verdict
        if verdict.accepted and result.windows is not None and not self._follower_matched():
            # A reliable volatile message to nobody is lost: "accepted" would
            # be a motion that never happens.
            verdict = Verdict(GuardCode.NO_FOLLOWER,
                              f'{verdict.request} admitted ({verdict.reason}), but no node '
                              f'subscribes to {Topic.JOINT_SETPOINTS} and publishes '
                              f'{Topic.TRAJECTORY_STATUS}: nothing was published',
                              request=verdict.request)
            result = result._replace(verdict=verdict, windows=None)
        if verdict.accepted and result.windows is not None:
            if verdict.request == GuardRequest.JOG:
                now = _now()
                config = self.guard.config
                self.feed = self.jog_run = JogRun(
                    self.jog_key, result.windows, self.jog.timeout, now,
                    lambda scale, speeds: stop_path_time(scale, speeds,
                                                         config.max_joint_acceleration,
                                                         config.max_joint_jerk))
                self._publish_windows(self.jog_run.release(now))
                self._jog_timer.reset()
            else:
                self.jog_run = None
                self.feed = self._window_feed(result.windows)
                self._publish_windows(self.feed.first())
            self.motion.started(self._known_duration(verdict),
                                math.nan if self.jog_run is not None else self.feed.handed_end)
            self._start_ahead(verdict)
            self.jogging = verdict.request in JOG_REQUESTS
            self.counts[GuardVerdict.ACCEPTED] += 1
        elif not verdict.accepted:
            self.counts[GuardVerdict.REJECTED] += 1
        else:
            # A jog renewal, or a stop (zero velocity): that ends the running jog.
            self.counts[GuardVerdict.ACCEPTED] += 1
            if verdict.request == GuardRequest.JOG and verdict.path_length == 0.0 and \
                    self.jogging and (self.feed is not None or self.motion.busy()):
                self._end_jog('zero velocity', always=True)
        self.last_code = verdict.code.value
        self.busy_count += verdict.code == GuardCode.BUSY
        windows = 0 if result.windows is None else len(result.windows)
        counts = {GuardKey.ACCEPTED_COUNT: self.counts[GuardVerdict.ACCEPTED],
                  GuardKey.REJECTED_COUNT: self.counts[GuardVerdict.REJECTED],
                  GuardKey.BUSY_COUNT: self.busy_count}
        self.guard_publisher.publish(guard_status_message(
            NODE_NAME, verdict, result.sequence, result.plan_time, windows, result.stamp,
            counts))
        # One line per request: log_line, since rclpy's logger would spend
        # more finding this caller than the plan took.
        log = self.get_logger()
        planned = ('' if verdict.code == GuardCode.BUSY else
                   f' (planned in {result.plan_time:.3f} s, {result.poses} poses'
                   + (f', {windows} windows' if windows else '') + ')')
        now = time.monotonic()
        if verdict.accepted:
            for line in self.refusal_log.other(now):
                log_line(log, LoggingSeverity.WARN, line)
            log_line(log, LoggingSeverity.INFO, f'{verdict.request} #{result.sequence} '
                     f'accepted{planned}: {verdict.reason}')
            return
        for line in self.refusal_log.refused(
                verdict.code.value, result.sequence,
                f'{verdict.request} #{result.sequence} rejected {verdict.code.value}{planned}: '
                f'{verdict.reason}', now):
            log_line(log, LoggingSeverity.WARN, line)

    # ------------------------------------------------------------ programs
    def _on_program(self, msg):
        """A part program arrived: handle it; an unexpected error is answered, never fatal."""
        sequence = self.sequence
        try:
            self._take_program(msg)
        except Exception as error:  # noqa: BLE001 - one bad message must not end the node
            self._refuse_internal(GuardRequest.TOOL_PROGRAM, error, sequence)

    def _take_program(self, msg):
        """A part program arrived (std_msgs/String): certify it whole on the worker, then run."""
        self.sequence += 1
        text = msg.data
        program_id = hashlib.sha256(text.encode('utf-8', 'surrogatepass')).hexdigest()[:16]
        kind = GuardRequest.TOOL_PROGRAM
        refusal = program_refusal(kind, text, self.limit_values['max_program_bytes'],
                                  self.limit_values['max_program_lines'])
        # TOO_LARGE before BUSY: the sender learns the bound, which waiting would not fix.
        if refusal is None and self.busy():
            refusal = Verdict(GuardCode.BUSY, f'{kind} refused: {self._busy_reason()}; '
                              f'nothing was published', request=kind)
        elif refusal is None and self.not_homed:
            refusal = Verdict(CommonCode.NOT_HOMED, f'{kind} refused: {self.not_homed}; call '
                              f'{Service.SIM_AXES_HOME}', request=kind)
        if refusal is not None:
            self._answer(PlanResult(self.sequence, refusal, None, 0.0, 0))
            # The refusal for the sender, then the running program's status again.
            self._publish_program_status(rejected=(refusal.code.value, refusal.reason, 0),
                                         program_id=program_id)
            self._publish_program_status(force=True)
            return
        self.program, self.program_text, self.program_id = None, text, program_id
        self.program_replanned_lines = set()
        self.program_start_line = int(self.program_values['program_start_line'])
        self._plan_program(self.program_start_line)

    def _plan_context(self) -> PlanContext:
        """What the worker needs to plan a request: the guard, frames, the latest feedback."""
        self._take_feedback()
        feedback = None if self.feedback is None else (_now() - self.feedback[0],
                                                       self.feedback[1])
        return PlanContext(self.guard, self.workpiece_frame, self.base_frame,
                           self.joint_names, feedback, self.feedback_timeout,
                           self.start_tolerance, self.window_values['window_duration'],
                           self.window_values['window_max_knots'], self.jog)

    def _plan_program(self, start_line: int):
        """Interpret and certify the program text from ``start_line`` on the worker."""
        context = self._plan_context()
        sequence, text, settings = self.sequence, self.program_text, dict(self.program_values)

        def job():
            began = time.perf_counter()
            try:
                verdict, plan, line = plan_program_request(text, context, settings, start_line)
            except Exception as error:  # noqa: BLE001 - answered, the node goes on
                verdict, plan, line = internal_error(GuardRequest.TOOL_PROGRAM, error,
                                                     self.get_logger()), None, 0
            return ProgramResult(sequence, verdict, plan, line, time.perf_counter() - began)
        self.planning = (sequence, GuardRequest.TOOL_PROGRAM)
        self.program_rejection = None
        if self.worker.running:  # a chunk of the motion before is being timed
            self.deferred_job = job
        else:
            self.worker.submit(job)
        self._publish_diagnostics()

    def _answer_program(self, result: ProgramResult):
        verdict = result.verdict
        if verdict.accepted and not self._follower_matched():
            verdict = Verdict(GuardCode.NO_FOLLOWER, f'{verdict.request} admitted, but no node '
                              f'subscribes to {Topic.JOINT_SETPOINTS}: nothing was published',
                              request=verdict.request)
        self.counts[GuardVerdict.ACCEPTED if verdict.accepted else GuardVerdict.REJECTED] += 1
        self.last_code = verdict.code.value
        self.guard_publisher.publish(guard_status_message(
            NODE_NAME, verdict, result.sequence, result.plan_time, 0))
        log = self.get_logger()
        if not verdict.accepted:
            log.warning(f'tool_program #{result.sequence} rejected {verdict.code.value} '
                        f'(planned in {result.plan_time:.3f} s): {verdict.reason}')
            self.program = None
            self.program_rejection = (verdict.code.value, verdict.reason, result.line)
            self._publish_program_status(force=True)
            return
        log.info(f'tool_program #{result.sequence} accepted (planned in '
                 f'{result.plan_time:.3f} s): {verdict.reason}')
        self.program = ProgramRun(result.plan)
        self._program_advance()

    def _program_advance(self):
        """Start the program's next step (a motion is published, a dwell or pause waits)."""
        run = self.program
        previous, prestarted = run.step, run.prestarted
        now_ns = self.get_clock().now().nanoseconds
        rest_ns = dwell_rest_from(previous, self.motion_end_ns, self.program_motion_sent_ns,
                                  self.program_rest_from_ns, now_ns)
        step = run.advance(now_ns * 1e-9, rest_from=rest_ns * 1e-9)
        if step is not None and step.kind == StepKind.DWELL:
            self.program_rest_from_ns = rest_ns + int(round(step.seconds * 1e9))
            after, rest = run.motion_after_dwells()
            if prestarted:
                run.prestarted = True  # a dwell after a dwell: the motion is out already
            elif after is not None:
                # Sent now, stamped to start at the end of the dwells (this one
                # and any right after it): the follower rests exactly their G4 P
                # from the motion end it stamped.
                self._program_motion(after, rest_ns + int(round(rest * 1e9)), now_ns)
                run.prestarted = True
        elif step is not None and step.kind == StepKind.MOTION and not prestarted:
            self._program_motion(step, None, now_ns)
        elif step is not None and step.kind == StepKind.PAUSE:
            self.get_logger().info(f'program paused: {step.reason}; {Service.RESUME_PROGRAM} '
                                   f'goes on')
        elif run.state == ProgramState.DONE:
            self.get_logger().info(f'program done at line {run.line}')
        self._publish_program_status(force=True)

    def _window_feed(self, windows) -> WindowFeed:
        """The windows' feed, its first message long enough for the trajectory node to take."""
        config = self.guard.config
        return WindowFeed(windows, self.window_values['window_lead'],
                          stop_rule(config.max_joint_velocity, config.max_joint_acceleration,
                                    config.max_joint_jerk, **self.follower_settings))

    @staticmethod
    def _known_duration(verdict) -> float:
        """A motion's planned duration (s): of its first chunk if it is timed ahead."""
        return verdict.duration if verdict.stream is None else float(verdict.trajectory.times[-1])

    def _start_ahead(self, verdict, step=None) -> None:
        """A motion timed in stretches was published: time its rest ahead of the follower."""
        self.ahead = None if verdict.stream is None else TimingAhead(verdict.stream, step)
        self._time_ahead()

    def _time_ahead(self) -> None:
        """Time the next chunk of the running motion on the worker, if it is due."""
        ahead = self.ahead
        if ahead is not None and not self.worker.running and ahead.due():
            self.worker.submit(ahead.job())

    def _on_chunk(self, result: ChunkResult) -> None:
        """A chunk of the running motion was timed: its windows join the feed."""
        ahead = result.ahead
        ahead.took(result)
        if ahead is not self.ahead or self.feed is None:
            return  # the motion ended or was replaced meanwhile
        log = self.get_logger()
        stream = ahead.stream
        if result.error is not None:
            why = (f'timing the motion ahead failed at path time {stream.duration:.3f} s '
                   f'({result.error.code.value}: {result.error})')
            log.error(f'{why}: it stops on the path at the end of what was timed '
                      f'(trajectory_status pause_code {FollowerCode.WINDOW_LATE.value}) and '
                      f'ends there')
            self.ahead = None
            self.feed.close(why)
            return
        if result.chunk is not None:
            self.feed.extend(cut_windows(result.chunk, self.window_values['window_duration'],
                                         self.window_values['window_max_knots']))
            self.motion.extend(stream.duration)
            if ahead.step is not None and self.program is not None:
                self.program.add_chunk(ahead.step, result.chunk)
        if stream.done:
            log.info(f'motion timed to its end ahead of it: {stream.duration:.3f} s, '
                     f'{stream.setpoints} setpoints in {ahead.chunks} chunks, timed in '
                     f'{ahead.seconds:.3f} s on the worker, chord error max '
                     f'{stream.chord_error_max:.3g} m, {stream.rests} stops for want of a '
                     f'join')
            self.ahead = None

    def _program_motion(self, step, start_ns, now_ns):
        """Publish a program motion's first windows (stamped ``start_ns``, or at once)."""
        windows = cut_windows(step.verdict.trajectory, self.window_values['window_duration'],
                              self.window_values['window_max_knots'])
        self.feed = self._window_feed(windows)
        self.jogging = False
        first = self.feed.first()
        delay = 0.0 if start_ns is None else max(start_ns - now_ns, 0) * 1e-9
        for k, window in enumerate(first):
            stamp_ns = start_ns if k == 0 and start_ns is not None else 0
            self.setpoint_publisher.publish(self._setpoint_bytes(window, stamp_ns))
        self.program_motion_sent_ns = now_ns
        self.motion.started(delay + self._known_duration(step.verdict), self.feed.handed_end)
        self._start_ahead(step.verdict, step)

    def _program_poll(self):
        """Dwells end, a motion's end starts the next step."""
        run = self.program
        if run.dwell_over(self.get_clock().now().nanoseconds * 1e-9):
            self._program_advance()
        elif run.state == ProgramState.RUNNING and not self._motion_busy() \
                and self.motion.state == TrajectoryState.IDLE:
            self._program_advance()

    def _program_tick(self):
        """Dwells end, a motion's end starts the next step, the status follows the line."""
        if self.program is None:
            return
        self._program_poll()
        self._publish_program_status()

    def _on_resume_program(self, request, response):
        """~/resume_program: go on after a pause; after a stop re-plan from its line."""
        run = self.program
        if run is not None and run.state == ProgramState.PAUSED:
            response.success, response.message = True, f'resumed after {run.step.reason}'
            self._program_advance()
            return response
        if run is not None and run.state == ProgramState.STOPPED:
            if self.motion.state in ENDING_STATES or self._motion_busy():
                response.success = False
                response.message = (f'the program stopped at line {run.stopped_line}; the '
                                    f'trajectory node is {self.motion.state or "unknown"}: '
                                    f'call {Service.TRAJECTORY_RESET} first')
                return response
            line = run.stopped_line
            self._replan_program(line)
            response.success = True
            response.message = (f're-planning from line {line}; the verdict comes on '
                                f'{Topic.GUARD_STATUS} and {Topic.PROGRAM_STATUS}')
            return response
        response.success = False
        response.message = ('no program is paused or stopped (program_status '
                            f'{run.state.value if run is not None else "idle"})')
        return response

    def _replan_program(self, line: int) -> None:
        """Certify the program again from ``line`` (where it stopped), from where the tool is."""
        self.sequence += 1
        self.program_start_line = line
        self.program = None
        self._plan_program(line)

    def _publish_program_status(self, force=False, rejected=None, program_id=None):
        run = self.program
        rejection = rejected or self.program_rejection
        if run is not None:
            plan = run.plan
            state = run.run_state
            step = run.step
            reason = ''
            if run.state == ProgramState.PAUSED and step is not None:
                reason = step.reason
            elif run.state == ProgramState.STOPPED:
                why = f' ({run.stop_reason})' if run.stop_reason else ''
                reason = (f'stopped at line {run.stopped_line}{why}; {Service.TRAJECTORY_RESET}, '
                          f'then {Service.RESUME_PROGRAM} re-plans from it')
            values = {
                ProgramKey.STATE: run.state.value, ProgramKey.CODE: 'OK',
                ProgramKey.LINE: str(run.line),
                ProgramKey.STEP: str(min(run.index, len(plan.steps))),
                ProgramKey.STEPS: str(len(plan.steps)),
                ProgramKey.SPINDLE: format_value(float(state.spindle)),
                ProgramKey.COOLANT: str(state.coolant), ProgramKey.TOOL: str(state.tool),
                ProgramKey.PAUSE_REASON: reason,
                ProgramKey.DURATION: format_value(float(plan.verdict.duration)),
                ProgramKey.DWELL_TIME: format_value(float(plan.dwell_time)),
                ProgramKey.FEED_TIMES: ' '.join(f'{k}={v:.3f}'
                                                for k, v in plan.feed_times.items()),
                ProgramKey.Z_MOVES: str(len(plan.z_moves)),
                ProgramKey.Z_TRAVEL: format_value(float(sum(abs(b - a)
                                                            for _, a, b in plan.z_moves))),
            }
            message = plan.verdict.reason
        elif rejection is not None:
            code, message, line = rejection
            values = {ProgramKey.STATE: ProgramState.REJECTED.value, ProgramKey.CODE: code,
                      ProgramKey.LINE: str(line)}
        else:
            values = {ProgramKey.STATE: ProgramState.IDLE.value}
            message = ''
        values[ProgramKey.PROGRAM_ID] = program_id or self.program_id
        values[ProgramKey.START_LINE] = str(self.program_start_line)
        sent, when = self.program_sent
        if not force and rejected is None and values == sent \
                and _now() - when < PROGRAM_STATUS_PERIOD:
            return
        self.program_sent = (values, _now()) if rejected is None else self.program_sent
        status = DiagnosticStatus()
        status.name = f'{NODE_NAME} program'
        status.level = (DiagnosticStatus.ERROR if values[ProgramKey.STATE] in
                        (ProgramState.REJECTED.value, ProgramState.STOPPED.value)
                        else DiagnosticStatus.OK)
        status.message = message
        status.values = [KeyValue(key=k, value=v) for k, v in values.items()]
        self.program_publisher.publish(status)

    # ---------------------------------------------------------- continuous jog
    def _renew_jog(self, run: JogRun, stamp: float) -> None:
        """The running jog's velocity again: its deadline moves on, nothing is planned."""
        run.renew(_now())
        self._answer(PlanResult(self.sequence, Verdict(
            CommonCode.OK, f'{GuardRequest.JOG}: renewal of the running jog: its windows are '
            f'released until {self.jog.timeout:g} s (jog_timeout) from now, nothing planned '
            f'again; {run.pending} windows left', request=GuardRequest.JOG), None, 0.0, 0,
            stamp))
        self._release_jog()

    def _release_jog(self) -> None:
        """Publish the jog's windows its deadline allows; end it once that has passed."""
        run = self.jog_run
        if run is None:
            return
        now = _now()
        if run.expired(now):
            self._end_jog(f'no jog message within jog_timeout {self.jog.timeout:g} s')
            return
        self._publish_windows(run.release(now))

    def _jog_tick(self) -> None:
        if self.jog_run is None:
            self._jog_timer.cancel()
            return
        self._release_jog()

    def _end_jog(self, why: str, always: bool = False) -> None:
        """End the running motion: an empty joint_setpoints (a stop along the path, then idle).

        At a jog's deadline, not needed when every window was released (the
        last ends at rest within the deadline's path time: the motion ends
        by itself); ``always`` (zero velocity) sends it anyway.  Should the
        message be lost, the follower stops before the open end of what it
        holds all the same.
        """
        run, self.jog_run = self.jog_run, None
        self._jog_timer.cancel()
        self.feed = None
        if not always and run is not None and run.pending == 0:
            return
        self._publish_motion_end()
        self.motion.cut()
        self.get_logger().info(f'jog ended ({why}): stopping along the path, then idle')

    def _follower_matched(self) -> bool:
        """A follower subscribes to joint_setpoints (waiting up to FOLLOWER_MATCH_WAIT s).

        A follower is a node that subscribes to joint_setpoints and publishes
        trajectory_status: others listen too (view_node draws the admitted
        path), and a motion sent only to them would never happen.  Right
        after start-up the trajectory node may not be matched yet: DDS
        matches on its own threads, so a short wait here lets it finish.
        The graph is read again only when the number of subscribers changed.
        """
        deadline = time.monotonic() + FOLLOWER_MATCH_WAIT
        while True:
            count = self.setpoint_publisher.get_subscription_count()
            if count and count == self._follower_count:
                return True
            if count and self._follower_in_graph():
                self._follower_count = count
                return True
            if time.monotonic() >= deadline:
                return False
            time.sleep(0.01)

    def _follower_in_graph(self) -> bool:
        def nodes(infos):
            return {(info.node_namespace, info.node_name) for info in infos}
        listeners = nodes(self.get_subscriptions_info_by_topic(
            self.resolve_topic_name(Topic.JOINT_SETPOINTS)))
        reporters = nodes(self.get_publishers_info_by_topic(
            self.resolve_topic_name(Topic.TRAJECTORY_STATUS)))
        return bool(listeners & reporters)

    def _publish_windows(self, windows):
        for window in windows:
            self.setpoint_publisher.publish(self._setpoint_bytes(window))

    def _publish_motion_end(self):
        """An empty ``joint_setpoints``: the follower stops along the path, then idles."""
        self.setpoint_publisher.publish(self.setpoint_writer.serialise((), (), (), ()))

    def _setpoint_bytes(self, samples, stamp_ns: int = 0) -> bytes:
        """``joint_setpoints`` of a window (JointSamples), serialised (ros/cdr.py).

        Stamp ``stamp_ns`` (0: none); ``time_from_start`` the motion's path
        time (0 at the first window's start, a continuation's start
        otherwise); positions (m), velocities (m/s) and accelerations
        (m/s^2) in every point: the trajectory node interpolates the quintic
        Hermite of the three, the curve the guard checked.  The times are
        whole nanoseconds already (:data:`~pkm_control.planning.setpoints.TIME_QUANTUM`).
        """
        return self.setpoint_writer.serialise(samples.times, samples.positions,
                                              samples.velocities, samples.accelerations,
                                              stamp_ns)

    def _windows_text(self):
        values = self.window_values
        return (f'{values["window_duration"]:g} s, lead {values["window_lead"]:g} s, at '
                f'most {values["window_max_knots"]} knots')

    def destroy_node(self):
        """Destroy the node; a plan still running is abandoned (its thread is a daemon)."""
        self._closing = True
        return super().destroy_node()

    # ---------------------------------------------------------- parameters
    def _on_set_parameters(self, parameters):
        relevant = [p.name for p in parameters if p.name in GATED_PARAMETERS]
        if relevant and self.busy():
            return SetParametersResult(successful=False,
                                       reason=f'{", ".join(relevant)}: refused because '
                                              f'{self._busy_reason()}')
        try:
            candidate(self, self.machine, parameters, z_range=self.z_range)
        except ValueError as error:  # ParameterError and GeometryError are ValueErrors
            return SetParametersResult(successful=False, reason=str(error))
        except ArithmeticError as error:  # a value that overflows the kernels (1e300 m)
            names = ', '.join(p.name for p in parameters)
            return SetParametersResult(successful=False, reason=f'{names}: the value does not '
                                       f'fit the computation ({type(error).__name__}: {error})')
        except Exception as error:  # noqa: BLE001 - a bad value must not end the node
            verdict = internal_error('set_parameters', error, self.get_logger())
            return SetParametersResult(successful=False, reason=verdict.reason)
        return SetParametersResult(successful=True)

    def _after_set_parameters(self, parameters):
        machine, config, values = candidate(self, self.machine, [], rebuild=True,
                                            z_range=self.z_range)
        self.feedback_timeout = values['feedback_timeout']
        self.start_tolerance = values['start_tolerance']
        self.window_values = {name: values[name] for name in WINDOW_PARAMETERS}
        self.jog = JogSettings(*(values[name] for name in JOG_PARAMETERS))
        self.program_values = {name: values[name] for name in PROGRAM_PARAMETERS}
        self.limit_values = {name: values[name] for name in LIMIT_PARAMETERS}
        changed_machine = machine != self.machine
        if changed_machine or config != self.guard.config:
            self.machine = machine
            self.guard = Guard(machine, config)
            names = ', '.join(p.name for p in parameters)
            self.get_logger().info(f'parameters changed ({names})'
                                   + (f': machine {machine.describe()}' if changed_machine
                                      else ''))
            self._check_work_area()

    def _check_work_area(self):
        """Log whether the whole work area is admissible under the current bounds."""
        verdict = self.guard.check_work_area()
        self.work_area_verdict = verdict
        if verdict.accepted:
            self.get_logger().info('the work area (perimeter and diagonals) is admissible '
                                   'under the current bounds and margins')
        else:
            self.get_logger().warning(
                f'part of the work area is not admissible under the current bounds and '
                f'margins ({verdict.code.value}: {verdict.reason}); motions there will be '
                f'rejected')

    # ---------------------------------------------------------- diagnostics
    def _publish_diagnostics(self):
        for line in self.refusal_log.tick(time.monotonic()):
            self.get_logger().warning(line)
        admissible = self.work_area_verdict is not None and self.work_area_verdict.accepted
        problems = []
        if self._fresh_feedback() is None:
            problems.append('no fresh joint_states')
        if self.work_area_verdict is not None and not admissible:
            problems.append('part of the work area is not admissible')
        if self.not_homed:
            problems.append('drives not homed')
        age = math.nan if self.feedback is None else _now() - self.feedback[0]
        values = {
            IkDiagnosticsKey.REQUESTS: str(self.sequence),
            IkDiagnosticsKey.ACCEPTED: str(self.counts[GuardVerdict.ACCEPTED]),
            IkDiagnosticsKey.REJECTED: str(self.counts[GuardVerdict.REJECTED]),
            IkDiagnosticsKey.LAST_CODE: self.last_code,
            IkDiagnosticsKey.BUSY: format_value(self.busy()),
            IkDiagnosticsKey.FEEDBACK_AGE: format_value(float(age)),
            IkDiagnosticsKey.WORK_AREA_ADMISSIBLE: format_value(admissible),
            IkDiagnosticsKey.FEED_RATE: format_value(float(self.guard.config.feed_rate)),
            IkDiagnosticsKey.PLANNING: format_value(self.worker.running),
            IkDiagnosticsKey.WINDOWS_PENDING: format_value(
                0 if self.feed is None else self.feed.pending),
            IkDiagnosticsKey.NOT_HOMED: ('no drive status' if self.not_homed is None
                                         else self.not_homed or 'none'),
            IkDiagnosticsKey.SETPOINT_SUBSCRIBERS: str(
                self.setpoint_publisher.get_subscription_count()),
        }
        self.diagnostics_publisher.publish(diagnostics_message(
            NODE_NAME, self.machine.name, problems, values, self.get_clock().now().to_msg()))


def main(args=None):
    """Run ik_node until SIGINT or SIGTERM; the exit code."""
    return run_node(IkNode, NODE_NAME, args)


if __name__ == '__main__':
    sys.exit(main())
