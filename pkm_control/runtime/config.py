"""The follower's parameters, declared once as ParamSpec rows (no ROS).

Every bound lives in a row here: :class:`JointLimits` and
:class:`FollowerConfig` validate against the rows, ``trajectory_node``
declares its ROS parameters from them (``TRAJECTORY_NODE_SPECS``) and
checks run-time changes with them, and README's parameter table is
``markdown_table(TRAJECTORY_NODE_SPECS)``.  Relations between parameters
are checked once, in :class:`FollowerConfig`.
"""

from __future__ import annotations

import dataclasses
from typing import Mapping

from pkm_control.machine import JOINT_LIMIT_PARAMETERS, MACHINE_PARAMETERS
from pkm_control.params import Kind, ParameterError, ParamSpec, spec_table

__all__ = ['LIMIT_SPECS', 'OPTION_SPECS', 'RATE_SPECS', 'PAIRING_SPECS', 'ANY_SOURCE',
           'TRAJECTORY_NODE_SPECS',
           'TRAJECTORY_NODE_TABLE', 'JOINT_RANGE', 'CONTROL_PERIOD', 'Z_RANGE', 'JointLimits',
           'FollowerConfig', 'joint_bounds', 'DEFAULT_Z_RANGE']


# Shared with ik_node (feed limiting) through config/common.yaml's /** section;
# the follower changes them only at rest.
LIMIT_SPECS = JOINT_LIMIT_PARAMETERS
# The JointLimits field of each limit row.
LIMIT_FIELDS = ('max_velocity', 'max_acceleration', 'max_jerk')

# The node's loop rates (read-only: the timer is built once).
RATE_SPECS = (
    ParamSpec('control_rate', Kind.FLOAT, 500.0, 'joint_commands rate, one control cycle each',
              'Hz', 10.0, 2000.0, runtime=False),
    ParamSpec('status_rate', Kind.FLOAT, 10.0, 'periodic trajectory_status rate', 'Hz', 0.1,
              100.0, runtime=False),
)

# Whose joint_setpoints the node follows (pkm_control.ros.pairing): read-only,
# a pairing that changed while moving would be no pairing.
ANY_SOURCE = '*'
PAIRING_SPECS = (
    ParamSpec('setpoint_source', Kind.STRING, 'ik_node',
              'the node whose joint_setpoints are followed (a name in this node\'s namespace, '
              'or /namespace/name): while another node publishes joint_setpoints every '
              f'setpoint is refused (UNPAIRED_SOURCE); {ANY_SOURCE!r} follows any publisher '
              '(a test rig, an own planner: nothing then checks who sent the setpoints)',
              runtime=False),
)

# Settings that may change at run time (TrajectoryFollower.set_options).
OPTION_SPECS = (
    ParamSpec('feed_override', Kind.FLOAT, 1.0,
              'feed override: the playback time runs at this scale (0 holds on the path), '
              'lowered above 1 where a joint limit would be passed', '', 0.0, 1.5),
    ParamSpec('feedback_timeout', Kind.FLOAT, 0.1,
              'longest time without fresh joint_states before the fault stop', 's', 0.001, 60.0),
    ParamSpec('max_following_error', Kind.FLOAT, 0.01,
              'largest |measured - commanded| joint position before the fault stop', 'm',
              1e-6, 10.0),
    ParamSpec('joint_range_tolerance', Kind.FLOAT, 1e-4,
              'how far a command may pass an end of its range ([0, Drho], z_range for the Z '
              'slide); a brake that would go further is a fault', 'm', 0.0, 0.1),
    ParamSpec('in_position_window', Kind.FLOAT_ARRAY, (5e-6,),
              'in position: each joint within this of its final command (one value for every '
              'joint, or one per joint)', 'm', 1e-8, 0.01),
    ParamSpec('in_position_speed', Kind.FLOAT, 1e-3,
              'in position: and each measured joint speed below this (velocity of '
              'joint_states; zeros if it has none)', 'm/s', 1e-6, 1.0),
    ParamSpec('settle_timeout', Kind.FLOAT, 1.0,
              'longest time from the end of the commands to in position before the fault '
              'stop (SETTLE_TIMEOUT)', 's', 0.01, 60.0),
    # Request size limits: a larger setpoint is refused TOO_LARGE (the node
    # reads the knot count from the serialised message, before rclpy builds
    # an object per knot; keep it >= ik_node's window_max_knots).
    ParamSpec('max_setpoint_knots', Kind.INT, 20_000,
              'most knots in one joint_setpoints message; more are refused TOO_LARGE unread',
              '', 2, 10_000_000),
    ParamSpec('max_setpoint_duration', Kind.FLOAT, 86_400.0,
              'latest time_from_start of a joint_setpoints knot (path time of a motion in '
              'windows); later is refused TOO_LARGE', 's', 1.0, 1e7),
)

# Library-only rows: the stroke comes from the machine, the period from control_rate.
JOINT_RANGE = ParamSpec('joint_range', Kind.FLOAT, None,
                        'Drho, the slider stroke: each slider stays in [0, Drho]', 'm',
                        low=0.0, low_open=True, runtime=False)
CONTROL_PERIOD = ParamSpec('control_period', Kind.FLOAT, 0.002, 'control cycle', 's', 1e-4, 0.1,
                           runtime=False)
# The Z slide's stroke [z_min, z_max]: the machine's own z_range row; only
# used when joint_names has a third name.
Z_RANGE = spec_table(MACHINE_PARAMETERS)['z_range']
DEFAULT_Z_RANGE = tuple(Z_RANGE.default)

TRAJECTORY_NODE_SPECS = LIMIT_SPECS + RATE_SPECS + PAIRING_SPECS + OPTION_SPECS
TRAJECTORY_NODE_TABLE = spec_table(TRAJECTORY_NODE_SPECS)
_OPTION_DEFAULTS = {spec.name: spec.default for spec in OPTION_SPECS}


@dataclasses.dataclass(frozen=True)
class JointLimits:
    """Per-joint kinematic limits (rows ``max_joint_*`` of LIMIT_SPECS).

    :param max_velocity: (m/s) per joint, > 0.
    :param max_acceleration: (m/s^2) per joint, > 0.
    :param max_jerk: (m/s^3) per joint, > 0.
    :raises ParameterError: naming the parameter and the field; the three
        have one entry per joint (2 or 3), the same count each.
    """

    max_velocity: tuple
    max_acceleration: tuple
    max_jerk: tuple

    def __post_init__(self):
        """Check every field against its row; store it as a tuple of floats."""
        for field, spec in zip(LIMIT_FIELDS, LIMIT_SPECS):
            # The count is the machine's (len(joint_names)): checked here
            # against the first field and by FollowerConfig against the names.
            spec = dataclasses.replace(spec, length=None)
            value = getattr(self, field)
            why = spec.reason(value)
            if why is not None:
                raise ParameterError(spec.name, f'({field}) {why}')
            object.__setattr__(self, field, spec.check(value))
        counts = [len(getattr(self, field)) for field in LIMIT_FIELDS]
        for count, spec in zip(counts, LIMIT_SPECS):
            if count not in (2, 3) or count != counts[0]:
                raise ParameterError(spec.name, f'must have one value per joint (2 or 3, as '
                                                f'{LIMIT_SPECS[0].name}), got {count}')

    @property
    def count(self) -> int:
        """Number of joints the limits are for."""
        return len(self.max_velocity)

    @classmethod
    def from_parameters(cls, values: Mapping) -> JointLimits:
        """The limits from parameter values by name (``max_joint_velocity``, ...)."""
        return cls(*(values[spec.name] for spec in LIMIT_SPECS))

    def as_parameters(self) -> dict:
        """Parameter name -> one value per joint."""
        return {spec.name: list(getattr(self, field))
                for field, spec in zip(LIMIT_FIELDS, LIMIT_SPECS)}


@dataclasses.dataclass(frozen=True)
class FollowerConfig:
    """Everything the follower needs, validated once against the rows above.

    :param joint_range: Drho (m): each slider stays in [0, Drho].
    :param limits: The per-joint :class:`JointLimits` (one entry per name).
    :param control_period: Control cycle (s), in [1e-4, 0.1].
    :param joint_names: The joint names, in internal order: the two sliders,
        then the Z slide if there is one (n = 2 or 3 joints).
    :param feed_override: The feed override, in [0, 1.5] (1 plays setpoints as timed).
    :param feedback_timeout: Longest time without fresh feedback (s).
    :param max_following_error: Largest |measured - commanded| per slider (m).
    :param joint_range_tolerance: How far (m) a command may transiently pass
        a range end (tracking round-off); a brake that would go further is a fault.
    :param in_position_window: (m) one value, or one per joint (stored per joint):
        in position when each slider is within it of its final command ...
    :param in_position_speed: (m/s) ... and moves slower than this.
    :param settle_timeout: Longest time (s) from the end of the commands to in position.
    :param max_setpoint_knots: Most knots in one setpoint message (TOO_LARGE beyond).
    :param max_setpoint_duration: Latest knot time (s) of a setpoint (TOO_LARGE beyond).
    :param geometry: Optional kinematics.Geometry; with it the Cartesian
        deviations caused by the tracking lag are measured.
    :param z_range: [z_min, z_max] (m), the Z slide's stroke (third joint);
        unused with two joints.
    :raises ParameterError: naming the parameter and the bound.
    """

    joint_range: float
    limits: JointLimits
    control_period: float = CONTROL_PERIOD.default
    joint_names: tuple = ('rho1', 'rho2')
    feed_override: float = _OPTION_DEFAULTS['feed_override']
    feedback_timeout: float = _OPTION_DEFAULTS['feedback_timeout']
    max_following_error: float = _OPTION_DEFAULTS['max_following_error']
    joint_range_tolerance: float = _OPTION_DEFAULTS['joint_range_tolerance']
    in_position_window: tuple = _OPTION_DEFAULTS['in_position_window']
    in_position_speed: float = _OPTION_DEFAULTS['in_position_speed']
    settle_timeout: float = _OPTION_DEFAULTS['settle_timeout']
    max_setpoint_knots: int = _OPTION_DEFAULTS['max_setpoint_knots']
    max_setpoint_duration: float = _OPTION_DEFAULTS['max_setpoint_duration']
    geometry: object = None
    z_range: tuple = DEFAULT_Z_RANGE

    def __post_init__(self):
        """Check every field against its row, then the relations between them."""
        names = tuple(self.joint_names)
        if len(names) not in (2, 3) or len(set(names)) != len(names) or not all(names):
            raise ParameterError('joint_names', f'must be 2 or 3 distinct names (the sliders, '
                                                f'then the Z slide), got {list(names)!r}')
        object.__setattr__(self, 'joint_names', names)
        for spec in (JOINT_RANGE, CONTROL_PERIOD, Z_RANGE) + OPTION_SPECS:
            object.__setattr__(self, spec.name, spec.check(getattr(self, spec.name)))
        if not self.z_range[0] < self.z_range[1]:
            raise ParameterError('z_range', f'must be [z_min, z_max] with z_min < z_max, got '
                                            f'{list(self.z_range)!r}')
        n = len(names)
        window = self.in_position_window
        if len(window) not in (1, n):
            raise ParameterError('in_position_window', f'must have 1 value (every joint) or {n} '
                                                       f'(one per joint), got {list(window)!r}')
        object.__setattr__(self, 'in_position_window', window * (n // len(window)))
        if not isinstance(self.limits, JointLimits):
            raise ValueError('limits must be a JointLimits')
        for spec in LIMIT_SPECS:
            if self.limits.count != n:
                raise ParameterError(spec.name, f'must have one value per joint ({n}: '
                                                f'{list(names)}), got {self.limits.count}')

    @property
    def joint_count(self) -> int:
        """n, the number of joints (2, or 3 with the Z slide)."""
        return len(self.joint_names)

    @property
    def bounds(self) -> tuple:
        """Per joint (low, high) (m): [0, Drho] for the sliders, z_range for the Z slide."""
        return joint_bounds(self.joint_range, self.joint_count, self.z_range)


def joint_bounds(joint_range: float, count: int, z_range=DEFAULT_Z_RANGE) -> tuple:
    """Per joint (low, high) (m): [0, ``joint_range``] twice, then ``z_range`` if ``count`` = 3."""
    bounds = ((0.0, float(joint_range)),) * 2
    if count == 3:
        bounds += ((float(z_range[0]), float(z_range[1])),)
    return bounds
