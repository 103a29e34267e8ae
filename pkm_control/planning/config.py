"""The guard's parameters, declared once (:data:`GUARD_PARAMETERS`), and its config.

Plain Python, no ROS.  Each row of :data:`GUARD_PARAMETERS` is a
:class:`pkm_control.params.ParamSpec`: name, kind, unit, range, default,
whether it may change at run time, description.  :class:`GuardConfig`
takes its defaults and its validation from these rows (a refusal names the
parameter and the bound) and checks the one relation between them,
``lambda_min < lambda_max``; ``ik_node`` declares its ROS parameters from
the same rows and checks a change by building a :class:`GuardConfig`.
"""

from __future__ import annotations

import dataclasses
import math

from typing import Optional

from pkm_control.machine import JOINT_LIMIT_NAMES, JOINT_LIMIT_PARAMETERS, MACHINE_PARAMETERS
from pkm_control.params import Kind, ParameterError, ParamSpec, spec_table

__all__ = ['GUARD_PARAMETERS', 'GuardConfig', 'BLEND_MAX_ANGLE_LIMIT', 'MachineStep']

# Largest blend_max_angle (rad): blending a near reversal makes no sense.
BLEND_MAX_ANGLE_LIMIT = 3.0


def _positive(name, default, unit, description, high=None):
    return ParamSpec(name, Kind.FLOAT, default, description, unit=unit, low=0.0, low_open=True,
                     high=high)


GUARD_PARAMETERS = (
    _positive('lambda_min', 1.0 / 3.0, '', 'lower bound on the velocity amplification lambda2 '
              'along every motion; < lambda_max'),
    _positive('lambda_max', 3.0, '', 'upper bound on the velocity amplification lambda1 along '
              'every motion'),
    ParamSpec('parallel_margin', Kind.FLOAT, 0.1, 'least parallel singularity distance '
              '|det A| / L^2 (|sin| of the angle between the struts)', low=0.0, high=1.0,
              high_open=True),
    ParamSpec('serial_margin', Kind.FLOAT, 0.1, 'least serial singularity distance '
              'min |B_ii| / L (|cos| of a strut to its rail)', low=0.0, high=1.0,
              high_open=True),
    ParamSpec('sample_spacing', Kind.FLOAT, 1e-3, 'largest spacing of the check samples along '
              'the path (between them the guard certifies the bounds)', unit='m', low=1e-7,
              high=10.0),
    ParamSpec('chord_tolerance', Kind.FLOAT, 1e-6, 'largest distance between the interpolated '
              'setpoints and the planned tool point', unit='m', low=1e-9, high=1e-2),
    _positive('feed_rate', 0.05, 'm/s', 'tool speed along targets and paths (the tool-path '
              'sender sets it before a path)', high=10.0),
    _positive('max_tool_acceleration', 0.5, 'm/s^2', 'tool acceleration limit along the path',
              high=1000.0),
    _positive('max_tool_jerk', 5.0, 'm/s^3', 'tool jerk limit along the path', high=1e6),
    *JOINT_LIMIT_PARAMETERS,   # shared with the follower (machine.py)
    # The highs bound one check's work (a few seconds each, README): the
    # certification looks at most max_samples samples (grid and refinement),
    # the timing and the setpoint placement scale with max_setpoints.
    ParamSpec('max_samples', Kind.INT, 500_000, 'most samples the check of one motion may look '
              'at: its grid (path length / sample_spacing) and the certification\'s '
              'refinement between them together', low=2, high=10_000_000),
    ParamSpec('max_setpoints', Kind.INT, 50_000, 'most setpoints one trajectory may have (and '
              'at most 4 times as many interval checks while placing them)', low=2,
              high=2_000_000),
    ParamSpec('stretch_pieces', Kind.INT, 4096, 'a motion of more than 3 times this many '
              'pieces (segments and blends) is certified whole, then timed a stretch of this '
              'many pieces at a time ahead of the motion (ik_node; each stretch placed within '
              'max_setpoints); 0 times every motion whole before it starts', low=0,
              high=1_000_000),
    ParamSpec('blend_tolerance', Kind.FLOAT, 0.0, 'largest distance of a corner blend from its '
              'corner and from the path (like G64 P); 0 stops exactly at every vertex',
              unit='m', low=0.0, high=1.0),
    ParamSpec('blend_max_angle', Kind.FLOAT, math.pi / 3.0, 'corners turning by more than this '
              'stop exactly even when blending', unit='rad', low=0.0,
              high=BLEND_MAX_ANGLE_LIMIT),
)
_SPECS = spec_table(GUARD_PARAMETERS)
_Z_RANGE_SPEC = spec_table(MACHINE_PARAMETERS)['z_range']


def _default(name):
    return _SPECS[name].default


@dataclasses.dataclass(frozen=True)
class GuardConfig:
    """Bounds, margins, sampling and limits of the guard, validated on creation.

    One field per row of :data:`GUARD_PARAMETERS` (which gives its unit,
    range, default and meaning); integers given for float fields become
    floats and the joint limits tuples of floats, one per joint.  The
    machine's ``z_range`` (m) makes it a guard of a machine with the Z
    slide (3 joints); None (the default) one without (2 joints).  Joint
    limits left None take the rows' defaults for that many joints.

    :raises ParameterError: (a ValueError) naming the field and its bound,
        ``lambda_min`` not below ``lambda_max``, a joint limit without one
        entry per joint, or a z_range without z_min < z_max.
    """

    lambda_min: float = _default('lambda_min')
    lambda_max: float = _default('lambda_max')
    parallel_margin: float = _default('parallel_margin')
    serial_margin: float = _default('serial_margin')
    sample_spacing: float = _default('sample_spacing')
    chord_tolerance: float = _default('chord_tolerance')
    feed_rate: float = _default('feed_rate')
    max_tool_acceleration: float = _default('max_tool_acceleration')
    max_tool_jerk: float = _default('max_tool_jerk')
    max_joint_velocity: Optional[tuple] = None
    max_joint_acceleration: Optional[tuple] = None
    max_joint_jerk: Optional[tuple] = None
    max_samples: int = _default('max_samples')
    max_setpoints: int = _default('max_setpoints')
    stretch_pieces: int = _default('stretch_pieces')
    blend_tolerance: float = _default('blend_tolerance')
    blend_max_angle: float = _default('blend_max_angle')
    z_range: Optional[tuple] = None

    def __post_init__(self):
        joints = self.joint_count
        for name in JOINT_LIMIT_NAMES:
            if getattr(self, name) is None:
                object.__setattr__(self, name, tuple(_default(name)[:joints]))
        for spec in GUARD_PARAMETERS:
            object.__setattr__(self, spec.name, spec.check(getattr(self, spec.name)))
        if not self.lambda_min < self.lambda_max:
            raise ParameterError('lambda_min', f'({self.lambda_min!r}) must be < lambda_max '
                                 f'({self.lambda_max!r})')
        for name in JOINT_LIMIT_NAMES:
            values = getattr(self, name)
            if len(values) != joints:
                which = 'the sliders and the Z slide' if joints == 3 else 'the two sliders'
                raise ParameterError(name, f'must have {joints} values ({which}), got '
                                     f'{list(values)!r}')
        if self.z_range is not None:
            z_range = _Z_RANGE_SPEC.check(self.z_range)
            if not z_range[0] < z_range[1]:
                raise ParameterError('z_range', f'must be [z_min, z_max] with z_min < z_max, '
                                     f'got {list(z_range)!r}')
            object.__setattr__(self, 'z_range', z_range)

    @property
    def joint_count(self) -> int:
        """Joints of the machine: 3 with the Z slide (``z_range`` given), else 2."""
        return 2 if self.z_range is None else 3

    def replace(self, **changes) -> 'GuardConfig':
        """A copy with some fields changed, validated again."""
        return dataclasses.replace(self, **changes)


class MachineStep:
    """A step of the guard's work, bound to one machine and one guard config.

    :param config: The :class:`GuardConfig`.
    :param geometry: The machine's :class:`~pkm_control.kinematics.Geometry`.
    :param work_area: Its :class:`~pkm_control.kinematics.WorkArea` ({w}).
    """

    def __init__(self, config: GuardConfig, geometry, work_area):
        self.config = config
        self.geometry = geometry
        self.work_area = work_area
