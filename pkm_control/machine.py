"""The controller's machine: a geometry, its work area and its lambda bounds.

A preset is a design specification, not a set of typed-in dimensions (the
paper's three are :data:`pkm_control.design.presets.PRESETS`): its
dimensions (L0, L, Drho) and its work area come from the section 3.2
synthesis in :mod:`pkm_control.design`, scaled so that the largest
inscribed rectangle has the prescribed surface (paper Table 2: 1 m^2).
Conventions (frames, modes) are those of docs/kinematics.md.  No ROS import.

Dependency direction: kinematics <- design <- machine.  The design package
needs the kinematics only; this module assembles its results into the
:class:`Machine` the guard, the follower and the nodes use, so it imports
the design package and the design package never imports it.
"""

from __future__ import annotations

import dataclasses
import functools
import math

from pkm_control.design import PRESETS, preset_design, work_area
from pkm_control.kinematics import Geometry, GeometryError, WorkArea
from pkm_control.params import Kind, ParamSpec

__all__ = ['PRESETS', 'Machine', 'preset_names', 'preset_machine', 'machine_for_geometry',
           'GEOMETRY_PARAMETERS', 'MODE_PARAMETERS', 'MACHINE_PARAMETERS',
           'JOINT_LIMIT_PARAMETERS']

# The machine as every node declares it.  The geometry's bounds (alpha in
# [-pi, pi], lengths > 0, ...) are Geometry's own checks, which name the
# field; a preset gives the defaults, 'custom' needs them all.  Read-only,
# except in ik_node, which rebuilds its guard on a change (declare_machine).
GEOMETRY_PARAMETERS = (
    ParamSpec('alpha1', Kind.FLOAT, None, 'direction of rail 1 from the base x axis', 'rad',
              runtime=False),
    ParamSpec('alpha2', Kind.FLOAT, None, 'direction of rail 2 from the base x axis', 'rad',
              runtime=False),
    ParamSpec('base_length', Kind.FLOAT, None, 'L0, distance between the rail origins A and B',
              'm', runtime=False),
    ParamSpec('strut_length', Kind.FLOAT, None, 'L, length of both struts', 'm',
              runtime=False),
    ParamSpec('joint_range', Kind.FLOAT, None, 'Drho, slider stroke; rho_i in [0, Drho]', 'm',
              runtime=False),
)
MODE_PARAMETERS = (
    ParamSpec('working_mode', Kind.INT_ARRAY, None,
              'IK branch per leg: +1 means (P - C_i).u_i > 0', length=2, choices=(1, -1),
              runtime=False),
    ParamSpec('assembly_mode', Kind.INT, None, 'DK branch: sign((D - C) x (P - C))',
              choices=(1, -1), runtime=False),
)
MACHINE_PARAMETERS = (
    ParamSpec('architecture', Kind.STRING, 'orthoglide',
              'machine preset, or custom (geometry given in full)',
              choices=(*sorted(PRESETS), 'custom'), runtime=False),
    *GEOMETRY_PARAMETERS,
    *MODE_PARAMETERS,
    ParamSpec('joint_names', Kind.STRING_ARRAY, ['rho1', 'rho2'],
              'names of the two sliders in JointState and JointTrajectory messages', length=2,
              runtime=False),
)


def _joint_limit(name: str, default: float, what: str, unit: str) -> ParamSpec:
    return ParamSpec(name, Kind.FLOAT_ARRAY, (default, default),
                     f'per-slider {what} limit (slider 1, slider 2)', unit, low=0.0,
                     low_open=True, length=2)


# Shared by the guard (feed limiting) and the follower (Ruckig), and set once
# for both under /** in config/common.yaml.
JOINT_LIMIT_PARAMETERS = (
    _joint_limit('max_joint_velocity', 0.5, 'velocity', 'm/s'),
    _joint_limit('max_joint_acceleration', 2.0, 'acceleration', 'm/s^2'),
    _joint_limit('max_joint_jerk', 20.0, 'jerk', 'm/s^3'),
)


@dataclasses.dataclass(frozen=True)
class Machine:
    """A machine ready to control: geometry, work area and kinetostatic bounds.

    :param name: Preset name, or 'custom'.
    :param geometry: The mechanism's dimensions and modes.
    :param work_area: The prescribed rectangle and its workpiece frame.
    :param lambda_min: Lower velocity amplification bound the design keeps.
    :param lambda_max: Upper velocity amplification bound the design keeps.
    """

    name: str
    geometry: Geometry
    work_area: WorkArea
    lambda_min: float
    lambda_max: float

    def describe(self) -> str:
        """One line with the derived dimensions and work area, for start-up logs."""
        g, w = self.geometry, self.work_area
        return (f'{self.name}: alpha=({math.degrees(g.alpha1):.1f}, '
                f'{math.degrees(g.alpha2):.1f}) deg, '
                f'L0={g.base_length:.4f} m, L={g.strut_length:.4f} m, Drho={g.joint_range:.4f} m, '
                f'work area {w.width:.4f} x {w.height:.4f} m = {w.area:.4f} m^2 '
                f'centred at ({w.center[0]:.4f}, {w.center[1]:.4f}) m, '
                f'at {math.degrees(w.angle):.1f} deg')


def preset_names():
    """Names of the paper's machines."""
    return sorted(PRESETS)


@functools.lru_cache(maxsize=None)
def preset_machine(name: str) -> Machine:
    """The paper's machine ``name``, dimensioned for its prescribed work area.

    :raises GeometryError: for an unknown name (the message lists the known ones).
    """
    if name not in PRESETS:
        raise GeometryError(
            f'architecture must be one of {", ".join(preset_names())} or custom, got {name!r}')
    spec = PRESETS[name]
    result = preset_design(name)
    return Machine(name, result.geometry, result.work_area,
                   spec['lambda_min'], spec['lambda_max'])


def machine_for_geometry(geometry: Geometry, lambda_min: float = 1.0 / 3.0,
                         lambda_max: float = 3.0, name: str = 'custom') -> Machine:
    """A machine with the given geometry and its largest inscribed work area.

    The work area is the largest rectangle, at its best orientation, inside
    the part of the workspace where lambda stays within the bounds.
    """
    area = work_area(geometry, lambda_min=lambda_min, lambda_max=lambda_max)
    return Machine(name, geometry, area, lambda_min, lambda_max)
