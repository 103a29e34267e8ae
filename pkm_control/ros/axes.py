"""The declared machine's Z stroke for the runtime nodes.

n = len(joint_names): 2 (the sliders) or 3 (and the Z slide, third).  The
Z stroke is the machine parameter ``z_range``
(:func:`pkm_control.ros.common.declare_z_range`, one declaration for every
node).
"""

from __future__ import annotations

from pkm_control.ros.common import declare_z_range
from pkm_control.runtime.config import DEFAULT_Z_RANGE

__all__ = ['z_range', 'z_start']


def z_range(node, joint_names) -> tuple:
    """[z_min, z_max] (m): the machine's ``z_range`` parameter, declared here.

    Without the Z slide the stroke is unused (the default is returned).

    :raises ParameterError: naming ``z_range`` for a value out of its bound.
    """
    stroke = declare_z_range(node, joint_names)
    return DEFAULT_Z_RANGE if stroke is None else tuple(float(x) for x in stroke)


def z_start(bounds) -> float:
    """Where the Z slide starts by default (m): 0 (the mechanism's plane), or mid-stroke."""
    low, high = bounds
    return 0.0 if low <= 0.0 <= high else 0.5 * (low + high)
