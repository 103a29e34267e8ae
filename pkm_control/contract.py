"""The system contract: topic names, states and status keys, named once.

Plain Python, no ROS.  Whoever writes a status (the follower, the guard's
verdict, the simulated drives) and whoever reads it (``ik_node``,
``pkm-send``, the test plugin, the benchmarks) import the names from here,
so that a key renamed on one side cannot silently go missing on the other.
Status values travel as ``diagnostic_msgs/KeyValue`` strings
(:func:`pkm_control.outcome.format_value`).
"""

from __future__ import annotations

import enum

__all__ = ['Topic', 'TrajectoryState', 'ENDING_STATES', 'BUSY_STATES', 'TrajectoryKey',
           'GuardKey', 'GuardVerdict', 'GuardRequest', 'ToolStateMetrics', 'DriveKey',
           'DriveCommandState', 'DriveHomingState', 'Service', 'IkDiagnosticsKey', 'ProgramKey']


class Topic:
    """Topic and service names, relative (so that a namespace applies)."""

    TOOL_TARGET = 'tool_target'
    TOOL_PATH = 'tool_path'
    JOG = 'jog'                        # geometry_msgs/TwistStamped: continuous tool jog
    JOG_INCREMENT = 'jog_increment'    # geometry_msgs/PointStamped: relative tool move
    JOG_JOINTS = 'jog_joints'          # sensor_msgs/JointState: slider velocities, the way out
    TOOL_PROGRAM = 'tool_program'      # std_msgs/String: a part program's text (G-code)
    PROGRAM_STATUS = 'program_status'  # diagnostic_msgs/DiagnosticStatus: the program's run
    JOINT_STATES = 'joint_states'
    JOINT_SETPOINTS = 'joint_setpoints'
    JOINT_COMMANDS = 'joint_commands'
    GUARD_STATUS = 'guard_status'
    TRAJECTORY_STATUS = 'trajectory_status'
    SIM_AXES_STATUS = 'sim_axes_status'
    TOOL_STATE = 'tool_state'
    TOOL_STATE_METRICS = 'tool_state/metrics'
    MARKERS = 'markers'  # visualization_msgs/MarkerArray of view_node, in the base frame
    DIAGNOSTICS = '/diagnostics'


class Service:
    """The node set's services as a client sees them: ``node/service``, relative."""

    TRAJECTORY_STOP = 'trajectory_node/stop'     # std_srvs/Trigger: jerk-limited stop
    TRAJECTORY_RESET = 'trajectory_node/reset'   # std_srvs/Trigger: leave holding / fault
    TRAJECTORY_HOLD = 'trajectory_node/hold'     # std_srvs/Trigger: feed hold on the path
    TRAJECTORY_RESUME = 'trajectory_node/resume'  # std_srvs/Trigger: go on after a hold
    IK_SET_PARAMETERS = 'ik_node/set_parameters'  # rcl_interfaces/SetParameters
    SIM_AXES_HOME = 'sim_axes_node/home'         # std_srvs/Trigger: start homing the drives
    # std_srvs/Trigger: go on after M0 / M1 / a tool change; after a stop or a
    # fault (trajectory_node/reset first) re-plan from the line where it stopped.
    RESUME_PROGRAM = 'ik_node/resume_program'


class TrajectoryState(str, enum.Enum):
    """States of the trajectory follower (``trajectory_status`` key ``state``)."""

    IDLE = 'idle'          # at rest, setpoints accepted
    MOVING = 'moving'      # following a setpoint trajectory
    PAUSED = 'paused'      # stopped on the path by ~/hold or feed_override 0; ~/resume goes on
    STOPPING = 'stopping'  # stopping along the path after ~/stop
    HOLDING = 'holding'    # stopped by ~/stop; setpoints refused until ~/reset
    FAULT = 'fault'        # stopped by a fault; nothing moves until ~/reset

    def __str__(self):
        return self.value

    def __format__(self, spec):
        return format(self.value, spec)


# Messages of joint_setpoints the publisher and the trajectory node's queue
# keep (ros.common.SETPOINT_QOS, KEEP_LAST): ik_node never sends more windows
# at once than half of it (ros.ik_motion.MAX_WINDOWS_AT_ONCE).
SETPOINT_DEPTH = 10

# States that end a running motion at once (the sender gives up, ik_node is free).
ENDING_STATES = frozenset({TrajectoryState.HOLDING, TrajectoryState.FAULT})
# States in which a new motion must not be sent.
BUSY_STATES = frozenset({TrajectoryState.MOVING, TrajectoryState.PAUSED,
                         TrajectoryState.STOPPING})


class TrajectoryKey:
    """Keys of ``trajectory_status`` (diagnostic_msgs/DiagnosticStatus values)."""

    STATE = 'state'
    PROGRESS = 'progress'
    FOLLOWING_ERROR = 'following_error'
    FOLLOWING_ERROR_MAX = 'following_error_max'
    TRACKING_LAG = 'tracking_lag'
    TRACKING_LAG_MAX = 'tracking_lag_max'
    TRACKING_DEVIATION = 'tracking_deviation'
    TRACKING_DEVIATION_MAX = 'tracking_deviation_max'
    CONTOUR_ERROR = 'contour_error'
    CONTOUR_ERROR_MAX = 'contour_error_max'
    LAST_FAULT = 'last_fault'
    FAULT_CODE = 'fault_code'
    FEEDBACK_OK = 'feedback_ok'
    FEEDBACK_AGE = 'feedback_age'
    SETPOINTS_RECEIVED = 'setpoints_received'
    SETPOINTS_ACCEPTED = 'setpoints_accepted'
    SETPOINTS_REFUSED = 'setpoints_refused'
    LAST_REFUSAL = 'last_refusal'
    FEED_SCALE = 'feed_scale'
    FEED_OVERRIDE = 'feed_override'
    TRAJECTORY_DURATION = 'trajectory_duration'
    COMMAND_POSITION = 'command_position'
    COMMAND_VELOCITY = 'command_velocity'
    CYCLES = 'cycles'
    CATCH_UP_CYCLES = 'catch_up_cycles'
    SKIPPED_TIME = 'skipped_time'
    RUCKIG_ERRORS = 'ruckig_errors'
    RUCKIG_RECOVERIES = 'ruckig_recoveries'
    LAST_RUCKIG_ERROR = 'last_ruckig_error'
    # Windowed setpoints: path time played and received (s), why playback paused by itself.
    PATH_TIME = 'path_time'
    PATH_TIME_END = 'path_time_end'
    PAUSE_CODE = 'pause_code'
    # Path time (s) up to which an open setpoint must be received for playback
    # not to stop on its own (Playback.needed_end; nan when it ends at rest):
    # ik_node sends the next window before path_time_end falls short of it.
    PATH_TIME_NEEDED = 'path_time_needed'
    # ROS time (integer ns) of the command that ended the last motion at its
    # end (the first one at rest there; '' before any): ik_node times a
    # program's dwell from it, so the rest lasts G4 P, not P plus the hops.
    MOTION_END_STAMP = 'motion_end_stamp'
    # The commands ended and every slider settled in its window (bool), and
    # how long that took (s, nan until it has).
    IN_POSITION = 'in_position'
    SETTLE_TIME = 'settle_time'
    # Per joint, in joint_names order (space-separated, one value per joint):
    # the names, the signed following error (m) and its largest |.| over
    # the setpoint, and whether each joint is settled in its window (1 / 0).
    JOINT_NAMES = 'joint_names'
    FOLLOWING_ERRORS = 'following_errors'
    FOLLOWING_ERRORS_MAX = 'following_errors_max'
    IN_POSITION_JOINTS = 'in_position_joints'
    # Added by trajectory_node: the machine, the loop rate and its timing.
    ARCHITECTURE = 'architecture'
    CONTROL_RATE = 'control_rate'
    MEASURED_RATE = 'measured_rate'
    PERIOD_P50 = 'period_p50'
    PERIOD_P99 = 'period_p99'
    PERIOD_MAX = 'period_max'
    TICK_TIME_P50 = 'tick_time_p50'
    TICK_TIME_P99 = 'tick_time_p99'
    TICK_TIME_MAX = 'tick_time_max'


class GuardVerdict:
    """Values of ``guard_status`` key ``verdict``."""

    ACCEPTED = 'accepted'
    REJECTED = 'rejected'


class GuardKey:
    """Keys of ``guard_status`` (one DiagnosticStatus per request)."""

    VERDICT = 'verdict'
    CODE = 'code'
    REQUEST = 'request'
    SEQUENCE = 'sequence'
    INDEX = 'index'
    SEGMENT = 'segment'
    X = 'x'
    Y = 'y'
    LAMBDA_MIN_SEEN = 'lambda_min_seen'
    LAMBDA_MAX_SEEN = 'lambda_max_seen'
    PARALLEL_DISTANCE_MIN = 'parallel_distance_min'
    SERIAL_DISTANCE_MIN = 'serial_distance_min'
    FEED_RATE = 'feed_rate'
    FEED_RATE_REQUESTED = 'feed_rate_requested'
    FEED_LIMITED = 'feed_limited'
    LIMITING = 'limiting'
    PEAK_SPEED = 'peak_speed'
    DURATION = 'duration'
    PATH_LENGTH = 'path_length'
    CHECK_SAMPLES = 'check_samples'
    SETPOINTS = 'setpoints'
    CHORD_ERROR_MAX = 'chord_error_max'
    BLENDED_CORNERS = 'blended_corners'
    EXACT_STOPS = 'exact_stops'
    # Added by ik_node: how long the plan took (s, wall time: conversion,
    # check, timing and cutting, from the request's callback to the verdict)
    # and how many windows the admitted motion is published in.
    PLAN_TIME = 'plan_time'
    WINDOWS = 'windows'
    # The request's header.stamp (s), so that a sender tells its answer from
    # a verdict of the transient-local history that reached it late.
    REQUEST_STAMP = 'request_stamp'
    # Added by ik_node: its answers so far, this one included (every request
    # received is answered once: accepted + rejected = sequence; busy counts
    # the BUSY rejections).  A sender that sent more than ``sequence`` lost
    # requests before the node (its own publisher's history: see README).
    ACCEPTED_COUNT = 'accepted_count'
    REJECTED_COUNT = 'rejected_count'
    BUSY_COUNT = 'busy_count'


class GuardRequest:
    """Values of ``guard_status`` key ``request``: which input the verdict answers."""

    TOOL_TARGET = 'tool_target'
    TOOL_PATH = 'tool_path'
    JOG = 'jog'
    JOG_INCREMENT = 'jog_increment'
    JOG_JOINTS = 'jog_joints'
    TOOL_PROGRAM = 'tool_program'
    # ik_node's check of the whole work area at start-up and before a
    # geometry change (logged, never published).
    WORK_AREA = 'work_area'


class ToolStateMetrics:
    """Layout of ``tool_state/metrics`` (std_msgs/Float64MultiArray)."""

    LABEL = 'lambda1 lambda2 parallel_distance serial_distance'
    LAMBDA1, LAMBDA2, PARALLEL_DISTANCE, SERIAL_DISTANCE = range(4)


class DriveCommandState(str, enum.Enum):
    """Values of ``sim_axes_status`` key ``command_state``: how old the drives' command is."""

    NONE = 'none'    # no command yet: holding the start position
    FRESH = 'fresh'  # the latest command is younger than command_timeout
    STALE = 'stale'  # older: holding the last commanded position, no feed-forward

    def __str__(self):
        return self.value

    def __format__(self, spec):
        return format(self.value, spec)


class DriveKey:
    """Keys of ``sim_axes_status`` (the simulated drives' DiagnosticStatus).

    Per-slider keys are templates: ``DriveKey.joint(DriveKey.JOINT_POSITION,
    'rho1')`` is ``'rho1_position'``.
    """

    # Added by sim_axes_node (the process and its loop).
    ARCHITECTURE = 'architecture'
    RATE = 'rate'
    MEASURED_RATE = 'measured_rate'
    TICK_LATE_MAX = 'tick_late_max'
    COMMAND_LEAD_MAX = 'command_lead_max'
    # The drive model.
    DRIVE_MODEL = 'drive_model'
    MODEL_TIME = 'model_time'
    COMMAND_STATE = 'command_state'
    COMMANDS_RECEIVED = 'commands_received'
    COMMANDS_REJECTED = 'commands_rejected'
    LAST_REJECTION = 'last_rejection'
    ACTIVE_FAULTS = 'active_faults'
    FAULT_FROZEN_FEEDBACK = 'fault_frozen_feedback'
    FAULT_FEEDBACK_DROPPED = 'fault_feedback_dropped'
    FAULT_STALLED_JOINT = 'fault_stalled_joint'
    FAULT_FEEDBACK_DELAY = 'fault_feedback_delay'
    FAULT_DROP_FRACTION = 'fault_drop_fraction'
    SAMPLES_SENT = 'samples_sent'
    SAMPLES_DROPPED = 'samples_dropped'
    TIME_SKIPS = 'time_skips'
    # The reference (DriveHomingState), why homing failed, commands ignored while homing.
    HOMING_STATE = 'homing_state'
    HOMING_FAULT = 'homing_fault'
    COMMANDS_IGNORED = 'commands_ignored'
    # Per slider, '{joint}' replaced by its name.
    JOINT_POSITION = '{joint}_position'
    JOINT_VELOCITY = '{joint}_velocity'
    JOINT_COMMAND = '{joint}_command'
    JOINT_FOLLOWING_ERROR = '{joint}_following_error'
    JOINT_COMMAND_CLAMPED = '{joint}_command_clamped'
    JOINT_LIMIT_HITS = '{joint}_limit_hits'
    JOINT_AT_END_STOP = '{joint}_at_end_stop'
    JOINT_END_STOP_HITS = '{joint}_end_stop_hits'
    JOINT_STALLED = '{joint}_stalled'
    JOINT_HOMED = '{joint}_homed'  # its reference is set: reported = true position

    @staticmethod
    def joint(template: str, joint: str) -> str:
        """The key of a per-slider template for the slider named ``joint``."""
        return template.format(joint=joint)


class IkDiagnosticsKey:
    """Keys of ik_node's ``/diagnostics`` status (its health, at 1 Hz)."""

    REQUESTS = 'requests'
    ACCEPTED = 'accepted'
    REJECTED = 'rejected'
    LAST_CODE = 'last_code'
    BUSY = 'busy'
    FEEDBACK_AGE = 'feedback_age'
    WORK_AREA_ADMISSIBLE = 'work_area_admissible'
    FEED_RATE = 'feed_rate'
    PLANNING = 'planning'               # a request is being planned (on the worker thread)
    WINDOWS_PENDING = 'windows_pending'  # windows of the running motion not published yet
    # The homing gate: why requests are refused NOT_HOMED, 'none' when homed,
    # 'no drive status' before (or without) any sim_axes_status.
    NOT_HOMED = 'not_homed'
    # Subscriptions DDS has matched to joint_setpoints (the trajectory node,
    # a view node, a recorder): who receives the next motion.
    SETPOINT_SUBSCRIBERS = 'setpoint_subscribers'


class ProgramKey:
    """Keys of ik_node's ``program_status`` (one per change of state or line)."""

    STATE = 'state'                # pkm_control.planning.program_run.ProgramState value
    PROGRAM_ID = 'program_id'      # first 16 hex digits of the text's SHA-256 (match a send)
    CODE = 'code'                  # OK, or the refusal's code
    LINE = 'line'                  # file line being run (or refused, or where it stopped)
    START_LINE = 'start_line'      # the line the run started from (1: the whole program)
    STEP = 'step'                  # the current step (0-based) of ``steps``
    STEPS = 'steps'
    SPINDLE = 'spindle'            # signed S (rev/min), 0 stopped
    COOLANT = 'coolant'            # bit mask: 1 mist (M7), 2 flood (M8)
    TOOL = 'tool'                  # tool in the spindle
    PAUSE_REASON = 'pause_reason'  # why paused or stopped, '' otherwise
    DURATION = 'duration'          # planned s, motions and dwells
    DWELL_TIME = 'dwell_time'      # planned s of the dwells
    FEED_TIMES = 'feed_times'      # planned s per feed: 'rapid=1.2 F600=3.4' (F in units/min)
    Z_MOVES = 'z_moves'            # number of pure Z moves
    Z_TRAVEL = 'z_travel'          # m of Z travel in them


class DriveHomingState(str, enum.Enum):
    """Values of ``sim_axes_status`` key ``homing_state``: are the positions referenced."""

    UNREFERENCED = 'unreferenced'  # positions offset by an unknown amount: call ~/home
    HOMING = 'homing'              # searching the home switch, then moving to home_position
    HOMED = 'homed'                # referenced: the reported positions are the true ones
    FAULT = 'fault'                # homing could not finish (homing_fault says why)

    def __str__(self):
        return self.value

    def __format__(self, spec):
        return format(self.value, spec)
