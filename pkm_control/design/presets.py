"""The paper's three machines as design specifications (no ROS).

A preset is what the paper prescribes, not a set of typed-in dimensions:
rail angles (rad), working mode, assembly mode (conventions in
docs/kinematics.md), the velocity amplification bounds and the work-area
surface (m^2, paper Table 2: 1 m^2).  :func:`preset_design` turns one into
dimensions with :func:`pkm_control.design.sizing.design_for_area`;
:mod:`pkm_control.machine` builds the controller's machine from it.
"""

from __future__ import annotations

import math

from pkm_control.design.sizing import DesignResult, design_for_area

__all__ = ['PRESETS', 'preset_design']

PRESETS = {
    'biglide1': {
        'alpha1': 0.0, 'alpha2': math.pi,
        'working_mode': (1, 1), 'assembly_mode': -1,
        'lambda_min': 1.0 / 3.0, 'lambda_max': 3.0,
        'work_area': 1.0,
    },
    'biglide2': {
        'alpha1': math.pi / 2.0, 'alpha2': math.pi / 2.0,
        'working_mode': (1, 1), 'assembly_mode': 1,
        'lambda_min': 1.0 / 3.0, 'lambda_max': 3.0,
        'work_area': 1.0,
    },
    'orthoglide': {
        'alpha1': math.pi / 4.0, 'alpha2': 3.0 * math.pi / 4.0,
        'working_mode': (1, 1), 'assembly_mode': 1,
        'lambda_min': 1.0 / 3.0, 'lambda_max': 3.0,
        'work_area': 1.0,
    },
}


def preset_design(name: str, shape: str = 'rectangle', target_area=None) -> DesignResult:
    """The section 3.2 design of preset ``name`` (cached).

    :param name: A key of :data:`PRESETS` (KeyError otherwise).
    :param shape: 'rectangle' or 'square' work area.
    :param target_area: Work-area surface (m^2); None means the preset's own.
    """
    spec = PRESETS[name]
    area = spec['work_area'] if target_area is None else target_area
    return design_for_area(
        spec['alpha1'], spec['alpha2'], target_area=area,
        lambda_min=spec['lambda_min'], lambda_max=spec['lambda_max'],
        working_mode=spec['working_mode'], assembly_mode=spec['assembly_mode'], shape=shape)
