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
import os
import sys

from pkm_control.design import PRESETS, preset_design, work_area
from pkm_control.kinematics import Geometry, GeometryError, WorkArea
from pkm_control.params import Kind, ParameterError, ParamSpec

__all__ = ['PRESETS', 'Machine', 'preset_names', 'preset_machine', 'machine_for_geometry',
           'GEOMETRY_PARAMETERS', 'MODE_PARAMETERS', 'MACHINE_PARAMETERS',
           'JOINT_LIMIT_PARAMETERS', 'Z_RANGE', 'axis_count', 'has_z', 'check_axes',
           'describe_z', 'config_file']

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
    ParamSpec('joint_names', Kind.STRING_ARRAY, ['rho1', 'rho2', 'z'],
              'names of the joints in JointState and JointTrajectory messages: the two '
              'sliders, then the Z slide if the machine has one (2 or 3 names)',
              runtime=False),
    ParamSpec('z_range', Kind.FLOAT_ARRAY, (-0.1, 0.1),
              'stroke [z_min, z_max] of the Z slide (the tool z in {w}); unused without Z',
              'm', length=2, runtime=False),
)
Z_RANGE = 'z_range'
# Joints of a machine without and with the Z slide (the slide is the last joint).
PLANAR_JOINTS = 2
AXIS_COUNTS = (2, 3)


def _joint_limit(name: str, default: float, z_default: float, what: str,
                 unit: str) -> ParamSpec:
    return ParamSpec(name, Kind.FLOAT_ARRAY, (default, default, z_default),
                     f'per-joint {what} limit (slider 1, slider 2[, Z slide]): one entry '
                     f'per joint_names entry', unit, low=0.0, low_open=True)


# Shared by the guard (feed limiting) and the follower (Ruckig), and set once
# for both under /** in config/common.yaml.
JOINT_LIMIT_PARAMETERS = (
    _joint_limit('max_joint_velocity', 0.5, 0.25, 'velocity', 'm/s'),
    _joint_limit('max_joint_acceleration', 2.0, 2.0, 'acceleration', 'm/s^2'),
    _joint_limit('max_joint_jerk', 20.0, 20.0, 'jerk', 'm/s^3'),
)
JOINT_LIMIT_NAMES = tuple(spec.name for spec in JOINT_LIMIT_PARAMETERS)


def axis_count(joint_names) -> int:
    """The number of joints n of a machine with these ``joint_names``."""
    return len(joint_names)


def has_z(joint_names) -> bool:
    """Whether the machine has the Z slide (a third joint)."""
    return len(joint_names) == 3


def check_axes(joint_names, limits=None, z_range=None) -> None:
    """The relation checks of the axes, once for every node: names, limit counts, Z range.

    ``joint_names`` has 2 or 3 distinct, non-empty names (the third the Z
    slide); each joint limit in ``limits`` (name -> sequence) has one entry
    per joint; ``z_range`` (when the machine has Z) has z_min < z_max.

    :raises ParameterError: naming the parameter, the count or the bound.
    """
    names = list(joint_names)
    if len(names) not in AXIS_COUNTS or len(set(names)) != len(names) or not all(names):
        raise ParameterError('joint_names', f'must be 2 or 3 distinct names (the sliders, '
                             f'then the Z slide), got {names!r}')
    for name, values in (limits or {}).items():
        if len(values) != len(names):
            raise ParameterError(name, f'must have {len(names)} values, one per joint of '
                                 f'joint_names {names}, got {list(values)!r}')
    if z_range is not None and has_z(names):
        low, high = (float(v) for v in z_range)
        if not low < high:
            raise ParameterError(Z_RANGE, f'must be [z_min, z_max] with z_min < z_max, got '
                                 f'{[low, high]!r}')


def describe_z(joint_names, z_range) -> str:
    """The Z axis for the start-up log, with the work area's line."""
    if not has_z(joint_names):
        return 'no Z slide (2 joints: tool z is 0)'
    return (f'Z slide {joint_names[2]!r}: z in [{float(z_range[0]):.4f}, '
            f'{float(z_range[1]):.4f}] m')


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


def config_file(name: str) -> str:
    """Path of ``config/<name>`` whether installed (share/) or run from the source tree."""
    # pkm_control/machine.py -> the folder that holds the package.
    here = os.path.dirname(os.path.abspath(__file__))
    # The source tree (editable installs), pip's data_files under the
    # environment's prefix, then the ament prefixes (colcon / a ROS install:
    # where ament_index_python looks, without importing it in the core).
    prefixes = [sys.prefix] + [p for p in os.environ.get('AMENT_PREFIX_PATH', '').split(
        os.pathsep) if p]
    candidates = [os.path.join(os.path.dirname(here), 'config', name)] + [
        os.path.join(prefix, 'share', 'pkm_control', 'config', name) for prefix in prefixes]
    for path in candidates:
        if os.path.isfile(path):
            return path
    raise FileNotFoundError(f'config file {name} not found in {candidates}')
