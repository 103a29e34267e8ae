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

from pkm_control.machine import JOINT_LIMIT_PARAMETERS
from pkm_control.params import Kind, ParameterError, ParamSpec, spec_table

__all__ = ['LIMIT_SPECS', 'OPTION_SPECS', 'RATE_SPECS', 'TRAJECTORY_NODE_SPECS',
           'TRAJECTORY_NODE_TABLE', 'JOINT_RANGE', 'CONTROL_PERIOD', 'JointLimits',
           'FollowerConfig']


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

# Settings that may change at run time (TrajectoryFollower.set_options).
OPTION_SPECS = (
    ParamSpec('feed_override', Kind.FLOAT, 1.0,
              'feed override: the playback time runs at this scale (0 holds on the path), '
              'lowered above 1 where a joint limit would be passed', '', 0.0, 1.5),
    ParamSpec('feedback_timeout', Kind.FLOAT, 0.1,
              'longest time without fresh joint_states before the fault stop', 's', 0.001, 60.0),
    ParamSpec('max_following_error', Kind.FLOAT, 0.01,
              'largest |measured - commanded| slider position before the fault stop', 'm',
              1e-6, 10.0),
    ParamSpec('joint_range_tolerance', Kind.FLOAT, 1e-4,
              'how far a command may pass an end of [0, Drho]; a brake that would go further '
              'is a fault', 'm', 0.0, 0.1),
    ParamSpec('in_position_window', Kind.FLOAT_ARRAY, (5e-6,),
              'in position: each slider within this of its final command (one value for both, '
              'or one per slider)', 'm', 1e-8, 0.01),
    ParamSpec('in_position_speed', Kind.FLOAT, 1e-3,
              'in position: and each measured slider speed below this (velocity of '
              'joint_states; zeros if it has none)', 'm/s', 1e-6, 1.0),
    ParamSpec('settle_timeout', Kind.FLOAT, 1.0,
              'longest time from the end of the commands to in position before the fault '
              'stop (SETTLE_TIMEOUT)', 's', 0.01, 60.0),
)

# Library-only rows: the stroke comes from the machine, the period from control_rate.
JOINT_RANGE = ParamSpec('joint_range', Kind.FLOAT, None,
                        'Drho, the slider stroke: each slider stays in [0, Drho]', 'm',
                        low=0.0, low_open=True, runtime=False)
CONTROL_PERIOD = ParamSpec('control_period', Kind.FLOAT, 0.002, 'control cycle', 's', 1e-4, 0.1,
                           runtime=False)

TRAJECTORY_NODE_SPECS = LIMIT_SPECS + RATE_SPECS + OPTION_SPECS
TRAJECTORY_NODE_TABLE = spec_table(TRAJECTORY_NODE_SPECS)
_OPTION_DEFAULTS = {spec.name: spec.default for spec in OPTION_SPECS}


@dataclasses.dataclass(frozen=True)
class JointLimits:
    """Per-slider kinematic limits (rows ``max_joint_*`` of LIMIT_SPECS).

    :param max_velocity: (m/s) per slider, > 0.
    :param max_acceleration: (m/s^2) per slider, > 0.
    :param max_jerk: (m/s^3) per slider, > 0.
    :raises ParameterError: naming the parameter and the field.
    """

    max_velocity: tuple
    max_acceleration: tuple
    max_jerk: tuple

    def __post_init__(self):
        """Check every field against its row; store it as a tuple of floats."""
        for field, spec in zip(LIMIT_FIELDS, LIMIT_SPECS):
            value = getattr(self, field)
            why = spec.reason(value)
            if why is not None:
                raise ParameterError(spec.name, f'({field}) {why}')
            object.__setattr__(self, field, spec.check(value))

    @classmethod
    def from_parameters(cls, values: Mapping) -> JointLimits:
        """The limits from parameter values by name (``max_joint_velocity``, ...)."""
        return cls(*(values[spec.name] for spec in LIMIT_SPECS))

    def as_parameters(self) -> dict:
        """Parameter name -> [slider 1, slider 2]."""
        return {spec.name: list(getattr(self, field))
                for field, spec in zip(LIMIT_FIELDS, LIMIT_SPECS)}


@dataclasses.dataclass(frozen=True)
class FollowerConfig:
    """Everything the follower needs, validated once against the rows above.

    :param joint_range: Drho (m): each slider stays in [0, Drho].
    :param limits: The per-slider :class:`JointLimits`.
    :param control_period: Control cycle (s), in [1e-4, 0.1].
    :param joint_names: The two slider names, in internal order.
    :param feed_override: The feed override, in [0, 1.5] (1 plays setpoints as timed).
    :param feedback_timeout: Longest time without fresh feedback (s).
    :param max_following_error: Largest |measured - commanded| per slider (m).
    :param joint_range_tolerance: How far (m) a command may transiently pass
        a range end (tracking round-off); a brake that would go further is a fault.
    :param in_position_window: (m) one value, or one per slider (stored per slider):
        in position when each slider is within it of its final command ...
    :param in_position_speed: (m/s) ... and moves slower than this.
    :param settle_timeout: Longest time (s) from the end of the commands to in position.
    :param geometry: Optional kinematics.Geometry; with it the Cartesian
        deviations caused by the tracking lag are measured.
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
    geometry: object = None

    def __post_init__(self):
        """Check every field against its row, then the relations between them."""
        names = tuple(self.joint_names)
        if len(names) != 2 or len(set(names)) != 2 or not all(names):
            raise ParameterError('joint_names', f'must be two distinct names, got {list(names)!r}')
        object.__setattr__(self, 'joint_names', names)
        for spec in (JOINT_RANGE, CONTROL_PERIOD) + OPTION_SPECS:
            object.__setattr__(self, spec.name, spec.check(getattr(self, spec.name)))
        window = self.in_position_window
        if len(window) not in (1, 2):
            raise ParameterError('in_position_window', f'must have 1 value (both sliders) or 2 '
                                                       f'(one per slider), got {list(window)!r}')
        object.__setattr__(self, 'in_position_window', window * (2 // len(window)))
        if not isinstance(self.limits, JointLimits):
            raise ValueError('limits must be a JointLimits')
