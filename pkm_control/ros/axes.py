"""The declared machine's joints for the runtime nodes: their count and the Z stroke.

n = len(joint_names): 2 (the sliders) or 3 (and the Z slide, third).  The
Z stroke is the machine parameter ``z_range``
(:func:`pkm_control.ros.common.declare_z_range`, one declaration for every
node).
"""

from __future__ import annotations

from pkm_control.params import ParameterError
from pkm_control.ros.common import declare_z_range
from pkm_control.runtime.config import DEFAULT_Z_RANGE

__all__ = ['joint_count', 'z_range', 'z_start']


def joint_count(joint_names) -> int:
    """n, the number of joints named; 2 or 3.

    :raises ParameterError: naming ``joint_names`` otherwise.
    """
    count = len(joint_names)
    if count not in (2, 3):
        raise ParameterError('joint_names', f'must have 2 or 3 names (the sliders, then the Z '
                                            f'slide), got {list(joint_names)!r}')
    return count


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
