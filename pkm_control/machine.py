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

__all__ = ['PRESETS', 'Machine', 'preset_names', 'preset_machine', 'machine_for_geometry']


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
