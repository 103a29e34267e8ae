"""Codes of the simulated drives: why a joint command is refused.

Conditions every layer meets (``OK``, ``NON_FINITE``, ``WRONG_LENGTH``) are
:class:`pkm_control.outcome.CommonCode` members; these are the drives' own.
"""

from __future__ import annotations

from pkm_control.outcome import CodeEnum

__all__ = ['DriveCode']


class DriveCode(CodeEnum):
    """Why ``joint_commands`` was refused, beyond :class:`~pkm_control.outcome.CommonCode`."""

    DUPLICATE_JOINT = 'DUPLICATE_JOINT', 'a joint command names the same joint twice'
    MISSING_JOINT = 'MISSING_JOINT', ('a joint command has no value for one of the sliders '
                                      '(joint_names)')
    HOMING = 'HOMING', ('a joint command while the drives home (ignored, counted in '
                        'commands_ignored), or ~/home while already homing or while the '
                        'sliders move')
    HOMING_FAILED = 'HOMING_FAILED', ('homing could not finish (timeout, Ruckig, no switch '
                                      'before the end of the stroke): ~/reset_faults, then '
                                      '~/home again')
