"""The declared machine's joints for the runtime nodes: their count and the Z stroke.

n = len(joint_names): 2 (the sliders) or 3 (and the Z slide, third).  The
Z stroke is the machine parameter ``z_range`` when the machine declares it
(``declare_machine``), else the library default
(:data:`pkm_control.runtime.config.DEFAULT_Z_RANGE`): read, not declared,
here, so that one declaration serves every node.
"""

from __future__ import annotations

from pkm_control.params import ParameterError
from pkm_control.runtime.config import DEFAULT_Z_RANGE, Z_RANGE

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


def z_range(node) -> tuple:
    """[z_min, z_max] (m): the node's ``z_range`` parameter if declared, else the default.

    :raises ParameterError: naming ``z_range`` for a value out of its bound.
    """
    if not node.has_parameter(Z_RANGE.name):
        return DEFAULT_Z_RANGE
    value = node.get_parameter(Z_RANGE.name).value
    why = Z_RANGE.reason(value)
    if why is None and not value[0] < value[1]:
        why = f'must be [z_min, z_max] with z_min < z_max, got {list(value)!r}'
    if why is not None:
        raise ParameterError(Z_RANGE.name, why)
    return tuple(float(x) for x in value)


def z_start(bounds) -> float:
    """Where the Z slide starts by default (m): 0 (the mechanism's plane), or mid-stroke."""
    low, high = bounds
    return 0.0 if low <= 0.0 <= high else 0.5 * (low + high)
