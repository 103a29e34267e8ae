"""The simulated drives' parameters, declared once, and the configuration built from them.

:data:`DRIVE_PARAMETERS` is the table of every parameter of ``sim_axes_node``
(name as in YAML and ``-p``, kind, unit, range, default, runtime-changeable,
description).  :class:`DriveConfig` and :class:`Faults` take their defaults
and their checks from its rows, and the node derives its ROS descriptors
and its runtime checks from the same rows, so that a bound is written in
one place.  A value out of its bound raises :class:`SimAxesError`, which
names the parameter and the bound (and, as ``field``, the attribute of the
configuration it was given for).
"""

from __future__ import annotations

import dataclasses
import enum
from typing import Mapping, Sequence

from pkm_control.params import Kind, ParameterError, ParamSpec, spec_table

__all__ = ['DriveModel', 'MODELS', 'MAX_FEEDBACK_DELAY', 'END_STOP_TOLERANCE',
           'DRIVE_PARAMETERS', 'PARAMETERS', 'FAULT_PARAMETERS', 'SimAxesError', 'DriveConfig',
           'Faults', 'HomingConfig', 'joint_bounds']

# Largest feedback delay the history buffer holds (s).
MAX_FEEDBACK_DELAY = 1.0

# A command or position within this distance of a stop counts as on it
# rather than beyond it (m): trajectories ending exactly on Drho carry
# ~1e-16 m of round-off, a real scale resolves ~1e-7 m.
END_STOP_TOLERANCE = 1e-9


class DriveModel(str, enum.Enum):
    """The drive models (``drive_model``); see :mod:`pkm_control.runtime.drives.model`."""

    SECOND_ORDER = 'second_order'  # position loop, natural frequency and damping
    FIRST_ORDER = 'first_order'    # velocity-commanding loop, one corner frequency
    IDEAL = 'ideal'                # feedback = command

    def __str__(self):
        return self.value

    def __format__(self, spec):
        return format(self.value, spec)


MODELS = tuple(model.value for model in DriveModel)

_F, _B, _S = Kind.FLOAT, Kind.BOOL, Kind.STRING

DRIVE_PARAMETERS = (
    ParamSpec('rate', _F, 1000.0, 'joint_states publishing rate', 'Hz', 1.0, 1.0e4,
              runtime=False),
    ParamSpec('status_rate', _F, 10.0, 'periodic sim_axes_status rate', 'Hz', 0.1, 100.0,
              runtime=False),
    ParamSpec('drive_model', _S, DriveModel.SECOND_ORDER.value, 'drive model of every joint',
              choices=MODELS, runtime=False),
    ParamSpec('ideal', _B, False, 'shorthand: true selects drive_model ideal '
              '(pkm-bringup --ideal-axes)', runtime=False),
    ParamSpec('bandwidth', _F, 125.0, 'second order: natural frequency w_n; first order: '
              'corner frequency 1/tau', 'rad/s', 0.1, 1.0e4, runtime=False),
    ParamSpec('damping', _F, 0.8, 'damping ratio zeta of the second-order position loop', '',
              0.05, 10.0, runtime=False),
    ParamSpec('velocity_feedforward', _F, 1.0, 'fraction k_ff of the commanded velocity fed '
              'forward', '', 0.0, 1.0, runtime=False),
    ParamSpec('drive_max_velocity', Kind.FLOAT_ARRAY, (1.0, 1.0), 'drive velocity saturation, '
              'per joint (fewer values than joints: the last repeats)', 'm/s', 1.0e-6, 100.0,
              runtime=False),
    ParamSpec('drive_max_acceleration', Kind.FLOAT_ARRAY, (20.0, 20.0), 'drive acceleration '
              'saturation, per joint (fewer values than joints: the last repeats)', 'm/s^2',
              1.0e-6, 1.0e7, runtime=False),
    ParamSpec('encoder_resolution', _F, 1.0e-7, 'position quantum of the feedback; 0 = none',
              'm', 0.0, 1.0e-3, runtime=False),
    ParamSpec('noise_stddev', _F, 0.0, 'standard deviation of Gaussian noise on the feedback '
              'position', 'm', 0.0, 1.0e-3, runtime=False),
    ParamSpec('random_seed', Kind.INT, 0, 'seed of the feedback noise and of the message drops',
              '', 0, runtime=False),
    ParamSpec('integration_step', _F, 5.0e-4, 'fixed integration time step of the model '
              '(at most 1 / rate)', 's', 1.0e-5, 1.0e-2, runtime=False),
    ParamSpec('command_timeout', _F, 0.1, 'a command older than this is stale: the drive '
              'holds the last commanded position', 's', 1.0e-3, 10.0),
    ParamSpec('command_extrapolation', _F, 0.0, 'the reference moves on at the command '
              'velocity for at most this long after a command, as a drive interpolating '
              'cyclic setpoints does; 0 = hold between commands', 's', 0.0, 1.0, runtime=False),
    ParamSpec('max_catch_up', _F, 1.0, 'longest time integrated in one call; a longer gap is '
              'skipped', 's', 1.0e-3, 10.0, runtime=False),
    ParamSpec('start_position', Kind.FLOAT_ARRAY, None, 'initial joint positions [rho1, rho2] '
              '(and z) in their ranges; empty = inverse kinematics of the work area centre '
              '(and z = 0, or the middle of z_range if 0 is outside it)', 'm', runtime=False),
    ParamSpec('start_homed', _B, True, 'the drives start referenced; a real machine starts '
              'unreferenced (false): positions are offset by unreferenced_offset until '
              '~/home', runtime=False),
    ParamSpec('unreferenced_offset', Kind.FLOAT_ARRAY, (0.0123, -0.0071), 'offset of the '
              'reported positions from the true ones until homed (unknown to the controller), '
              'per joint (fewer values than joints: the last repeats)', 'm', -1.0, 1.0,
              runtime=False),
    ParamSpec('home_switch_position', _F, 0.02, 'true slider position of the home switch '
              'near the start of the stroke (active at and below it); homing latches the '
              'reference at its edge', 'm', 0.0, low_open=True, runtime=False),
    ParamSpec('z_home_switch_position', _F, 0.08, 'true z of the Z slide\'s own home switch '
              '(machines with a Z slide): active from it to the nearer end of z_range (at and '
              'above it when nearer z_max); homing latches the Z reference at its edge', 'm',
              runtime=False),
    ParamSpec('home_position', Kind.FLOAT_ARRAY, None, 'joint positions [rho1, rho2] (and z) '
              'that homing moves to after the reference is set; empty = as start_position\'s '
              'empty default', 'm', runtime=False),
    ParamSpec('homing_velocity', _F, 0.05, 'speed of the homing search and of the move to '
              'home_position', 'm/s', 1.0e-4, 1.0, runtime=False),
    ParamSpec('homing_acceleration', _F, 0.5, 'acceleration limit while homing', 'm/s^2',
              1.0e-3, 100.0, runtime=False),
    ParamSpec('homing_jerk', _F, 5.0, 'jerk limit while homing', 'm/s^3', 1.0e-2, 1.0e4,
              runtime=False),
    ParamSpec('homing_timeout', _F, 60.0, 'a homing not finished within this faults',
              's', 0.1, 3600.0, runtime=False),
    ParamSpec('fault_frozen_feedback', _B, False, 'fault: joint_states repeat the values of '
              'the moment this was set, stamps advancing'),
    ParamSpec('fault_feedback_dropped', _B, False, 'fault: no joint_states at all'),
    ParamSpec('fault_stalled_joint', _S, '', 'fault: name of a mechanically blocked joint '
              '(one of joint_names), empty for none'),
    ParamSpec('fault_feedback_delay', _F, 0.0, 'fault: age of the feedback values', 's', 0.0,
              MAX_FEEDBACK_DELAY),
    ParamSpec('fault_drop_fraction', _F, 0.0, 'fault: probability that a feedback sample is '
              'dropped (seeded)', '', 0.0, 1.0),
)
PARAMETERS = spec_table(DRIVE_PARAMETERS)

# The fault parameters, settable at run time; their defaults are "no fault".
FAULT_PARAMETERS = tuple(spec for spec in DRIVE_PARAMETERS if spec.name.startswith('fault_'))

# Configuration attribute -> its row, where the parameter has another name.
_PARAMETER_OF_FIELD = {
    'model': 'drive_model', 'max_velocity': 'drive_max_velocity',
    'max_acceleration': 'drive_max_acceleration',
    'frozen_feedback': 'fault_frozen_feedback', 'feedback_dropped': 'fault_feedback_dropped',
    'feedback_delay': 'fault_feedback_delay', 'drop_fraction': 'fault_drop_fraction',
}
# Attributes that are no node parameter: the stroke, the joint count and
# z_range come from the machine, the stalled joint's index from
# fault_stalled_joint's name.
_FIELD_SPECS = {
    'joint_range': ParamSpec('joint_range', _F, None, 'Drho, the slider stroke', 'm', 0.0,
                             low_open=True),
    'joint_count': ParamSpec('joint_count', Kind.INT, 2, 'number of joints: 2 sliders, 3 with '
                             'the Z slide', '', 2, 3),
    'z_range': ParamSpec('z_range', Kind.FLOAT_ARRAY, (-0.1, 0.1), 'the Z slide stroke '
                         '[z_min, z_max]', 'm', length=2),
    'stalled_axis': ParamSpec('stalled_axis', Kind.INT, -1, 'index of the blocked joint, -1 '
                              'for none', '', -1, 2),
}
# Per-joint arrays of which fewer values than joints may be given (the last repeats).
_REPEATED = ('max_velocity', 'max_acceleration', 'unreferenced_offset')


class SimAxesError(ParameterError):
    """A configuration value is out of its bound.

    ``name`` is the parameter (as the node declares it), ``field`` the
    attribute of :class:`DriveConfig` or :class:`Faults` it sets, and the
    message names the parameter and the bound.
    """

    def __init__(self, field: str, reason: str, parameter: str = None):
        super().__init__(parameter or _PARAMETER_OF_FIELD.get(field, field), reason)
        self.field = field


def _spec(field: str) -> ParamSpec:
    return _FIELD_SPECS.get(field) or PARAMETERS[_PARAMETER_OF_FIELD.get(field, field)]


def _default(field: str):
    return _spec(field).default


def _check(instance, field: str) -> None:
    """Check one attribute of a frozen dataclass against its row; store it converted."""
    spec = _spec(field)
    value = getattr(instance, field)
    if spec.kind is Kind.FLOAT_ARRAY and isinstance(value, (int, float)) \
            and not isinstance(value, bool):
        value = (value, value)  # one value for both sliders
    why = spec.reason(value)
    if why is not None:
        raise SimAxesError(field, why, spec.name)
    object.__setattr__(instance, field, spec.check(value))


def _per_joint(instance, field: str, count: int, repeat: bool) -> None:
    """Make the array ``field`` one value per joint: the last repeats (``repeat``), or exact."""
    value = tuple(getattr(instance, field))
    name = _spec(field).name
    if len(value) > count or (not repeat and len(value) != count):
        bound = f'{count}' if not repeat else f'1 to {count}'
        raise SimAxesError(field, f'must have {bound} values (one per joint), got '
                                  f'{list(value)!r}', name)
    object.__setattr__(instance, field, value + value[-1:] * (count - len(value)))


def _check_z_range(instance) -> None:
    if not instance.z_range[0] < instance.z_range[1]:
        raise SimAxesError('z_range', f'must be [z_min, z_max] with z_min < z_max, got '
                                      f'{list(instance.z_range)!r}')


def joint_bounds(config) -> tuple:
    """Per joint (low, high) (m): [0, Drho] per slider, then z_range for the Z slide."""
    bounds = ((0.0, config.joint_range),) * 2
    return bounds + ((config.z_range,) if config.joint_count == 3 else ())


@dataclasses.dataclass(frozen=True)
class DriveConfig:
    """Configuration of the simulated drives, one per joint, checked against the rows.

    The same model for every joint (:data:`DRIVE_PARAMETERS`); the
    saturations may be given per joint.

    :param joint_range: Drho (m), > 0: the sliders' end stops are at 0 and Drho.
    :param joint_count: 2 (the sliders) or 3 (and the Z slide, third).
    :param z_range: [z_min, z_max] (m): the Z slide's end stops.
    :param model: One of :data:`MODELS` (parameter ``drive_model``).
    :param bandwidth: w_n (second order) or w_b = 1/tau (first order), rad/s.
    :param damping: Damping ratio zeta of the second-order loop.
    :param velocity_feedforward: k_ff in [0, 1].
    :param max_velocity: Velocity saturation per joint (m/s); a scalar for
        all, fewer values than joints: the last repeats (parameter
        ``drive_max_velocity``); stored one per joint.
    :param max_acceleration: Acceleration saturation per joint (m/s^2), the same way.
    :param encoder_resolution: Feedback position quantum (m); 0 = none.
    :param noise_stddev: Feedback position noise, standard deviation (m).
    :param random_seed: Seed of the noise and the message-drop generators.
    :param integration_step: Fixed model time step (s).
    :param command_timeout: Age (s) after which a command is stale.
    :param max_catch_up: Longest gap (s) integrated in one call; beyond it
        the model time jumps (counted as a time skip).
    :param command_extrapolation: Longest time (s) the reference moves on at
        the last command's velocity; 0 holds it between commands.
    :raises SimAxesError: for the first value out of its bound.
    """

    joint_range: float
    joint_count: int = 2
    z_range: tuple = _default('z_range')
    model: str = _default('model')
    bandwidth: float = _default('bandwidth')
    damping: float = _default('damping')
    velocity_feedforward: float = _default('velocity_feedforward')
    max_velocity: tuple = _default('max_velocity')
    max_acceleration: tuple = _default('max_acceleration')
    encoder_resolution: float = _default('encoder_resolution')
    noise_stddev: float = _default('noise_stddev')
    random_seed: int = _default('random_seed')
    integration_step: float = _default('integration_step')
    command_timeout: float = _default('command_timeout')
    max_catch_up: float = _default('max_catch_up')
    command_extrapolation: float = _default('command_extrapolation')

    def __post_init__(self):
        for field in dataclasses.fields(self):
            _check(self, field.name)
        _check_z_range(self)
        for field in ('max_velocity', 'max_acceleration'):
            _per_joint(self, field, self.joint_count, repeat=True)
        object.__setattr__(self, 'model', DriveModel(self.model))

    @property
    def bounds(self) -> tuple:
        """Per joint, its end stops (low, high) (m)."""
        return joint_bounds(self)

    @classmethod
    def from_parameters(cls, joint_range: float, values: Mapping[str, object],
                        joint_count: int = 2, z_range=_default('z_range')) -> DriveConfig:
        """The configuration from node parameter values (name -> value).

        Parameters not given keep their defaults; ``ideal`` true selects the
        ideal model whatever ``drive_model`` says.
        """
        fields = {}
        for field in dataclasses.fields(cls):
            name = _PARAMETER_OF_FIELD.get(field.name, field.name)
            if name in values:
                fields[field.name] = values[name]
        if values.get('ideal'):
            fields['model'] = DriveModel.IDEAL
        return cls(joint_range=joint_range, joint_count=joint_count, z_range=tuple(z_range),
                   **fields)


@dataclasses.dataclass(frozen=True)
class Faults:
    """Injected faults; the default instance is "no fault".

    :param frozen_feedback: Feedback values stuck at the moment this was set.
    :param feedback_dropped: No feedback at all.
    :param stalled_axis: Index (0, 1, or 2 the Z slide) of a mechanically blocked joint, or -1.
    :param feedback_delay: Age of the feedback values (s), in [0, MAX_FEEDBACK_DELAY].
    :param drop_fraction: Probability that a feedback sample is dropped, [0, 1].
    :raises SimAxesError: for the first value out of its bound.
    """

    frozen_feedback: bool = _default('frozen_feedback')
    feedback_dropped: bool = _default('feedback_dropped')
    stalled_axis: int = _default('stalled_axis')
    feedback_delay: float = _default('feedback_delay')
    drop_fraction: float = _default('drop_fraction')

    def __post_init__(self):
        for field in dataclasses.fields(self):
            _check(self, field.name)

    @classmethod
    def from_parameters(cls, values: Mapping[str, object],
                        joint_names: Sequence[str] = ('rho1', 'rho2')) -> Faults:
        """The faults from the ``fault_*`` parameter values (name -> value).

        :raises SimAxesError: for a value out of its bound, or a stalled
            joint that is not one of ``joint_names``.
        """
        stalled = values.get('fault_stalled_joint', '')
        if stalled and stalled not in joint_names:
            raise SimAxesError('stalled_axis', f'must be empty or one of '
                                               f'{", ".join(joint_names)}, got {stalled!r}',
                               'fault_stalled_joint')
        fields = {field.name: values[_PARAMETER_OF_FIELD[field.name]]
                  for field in dataclasses.fields(cls)
                  if _PARAMETER_OF_FIELD.get(field.name) in values}
        return cls(stalled_axis=list(joint_names).index(stalled) if stalled else -1, **fields)

    def active(self, joint_names: Sequence[str] = ('rho1', 'rho2')) -> list:
        """Names of the active faults, e.g. ['stalled_joint:rho2', 'feedback_delay']."""
        names = []
        if self.frozen_feedback:
            names.append('frozen_feedback')
        if self.feedback_dropped:
            names.append('feedback_dropped')
        if self.stalled_axis >= 0:
            names.append(f'stalled_joint:{joint_names[self.stalled_axis]}')
        if self.feedback_delay > 0.0:
            names.append('feedback_delay')
        if self.drop_fraction > 0.0:
            names.append('drop_fraction')
        return names


@dataclasses.dataclass(frozen=True)
class HomingConfig:
    """The homing of every simulated drive, checked against :data:`DRIVE_PARAMETERS`.

    Positions are true joint positions (m, joint coordinates: [0, Drho] for
    a slider, z_range for the Z slide).  The number of joints is
    len(home_position) (2 or 3).

    :param joint_range: Drho (m): the switch and home_position lie inside.
    :param home_position: Where homing ends, per joint (m).
    :param start_homed: False: the drives start unreferenced.
    :param unreferenced_offset: Reported minus true position until homed (m),
        per joint (fewer values than joints: the last repeats).
    :param home_switch_position: The sliders' switch edge (m); the switch is
        active at and below it.
    :param z_range: [z_min, z_max] (m), the Z slide's stroke.
    :param z_home_switch_position: The Z slide's switch edge (m), inside
        z_range; the switch is active from it to the nearer end.
    :param homing_velocity: Search and move speed (m/s).
    :param homing_acceleration: Acceleration limit (m/s^2).
    :param homing_jerk: Jerk limit (m/s^3).
    :param homing_timeout: Longest homing (s) before it faults.
    :raises SimAxesError: for the first value out of its bound.
    """

    joint_range: float
    home_position: tuple
    z_range: tuple = _default('z_range')
    z_home_switch_position: float = _default('z_home_switch_position')
    start_homed: bool = _default('start_homed')
    unreferenced_offset: tuple = _default('unreferenced_offset')
    home_switch_position: float = _default('home_switch_position')
    homing_velocity: float = _default('homing_velocity')
    homing_acceleration: float = _default('homing_acceleration')
    homing_jerk: float = _default('homing_jerk')
    homing_timeout: float = _default('homing_timeout')

    def __post_init__(self):
        for field in dataclasses.fields(self):
            _check(self, field.name)
        _check_z_range(self)
        count = len(self.home_position)
        if count not in (2, 3):
            raise SimAxesError('home_position', f'must have 2 or 3 values (one per joint), got '
                                                f'{list(self.home_position)!r}')
        _per_joint(self, 'unreferenced_offset', count, repeat=True)
        drho = self.joint_range
        if not self.home_switch_position < drho:
            raise SimAxesError('home_switch_position', f'must be inside the stroke (0, {drho!r})'
                                                       f' m, got {self.home_switch_position!r}')
        low, high = self.z_range
        if count == 3 and not low < self.z_home_switch_position < high:
            raise SimAxesError('z_home_switch_position', f'must be inside z_range ({low!r}, '
                                                         f'{high!r}) m, got '
                                                         f'{self.z_home_switch_position!r}')
        for value, (bottom, top) in zip(self.home_position, self.bounds):
            if not bottom <= value <= top:
                raise SimAxesError('home_position', f'must be within [{bottom!r}, {top!r}] m '
                                                    f'per joint, got '
                                                    f'{list(self.home_position)!r}')

    @property
    def joint_count(self) -> int:
        """2 (the sliders) or 3 (and the Z slide)."""
        return len(self.home_position)

    @property
    def bounds(self) -> tuple:
        """Per joint, its stroke (low, high) (m)."""
        return joint_bounds(self)

    def switch(self, axis: int) -> tuple:
        """(edge (m), side) of joint ``axis``'s home switch.

        The switch is active at and below the edge (side -1, the sliders'
        switch near rho = 0) or at and above it (side +1).
        """
        if axis < 2:
            return self.home_switch_position, -1.0
        edge = self.z_home_switch_position
        low, high = self.z_range
        return edge, (1.0 if high - edge < edge - low else -1.0)

    @classmethod
    def from_parameters(cls, joint_range: float, home_position: Sequence[float],
                        values: Mapping[str, object],
                        z_range=_default('z_range')) -> HomingConfig:
        """The configuration from node parameter values (name -> value); others default."""
        fields = {field.name: values[field.name] for field in dataclasses.fields(cls)
                  if field.name in values
                  and field.name not in ('joint_range', 'home_position', 'z_range')}
        return cls(joint_range=joint_range, home_position=tuple(home_position),
                   z_range=tuple(z_range), **fields)
