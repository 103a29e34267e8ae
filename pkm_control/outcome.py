"""Errors as values, shared by the libraries (no ROS): one result vocabulary.

An :class:`Outcome` is a stable UPPER_SNAKE ``code`` ('OK' on success) and a
human ``reason``, as Ruckig's Result or Klipper's move_error: callers branch
on the code, people read the reason.  Each layer declares its codes once, as
a :class:`CodeEnum` whose members carry their description
(``NO_FEEDBACK = 'NO_FEEDBACK', 'no recent joint_states ...'``), and uses
them everywhere; README's code tables list the same members (a test checks
that every code is unique, described and documented).  ``format_value``
renders a value for a diagnostic_msgs/KeyValue the same way in every status
the nodes publish.
"""

from __future__ import annotations

import enum
from typing import NamedTuple

__all__ = ['CodeEnum', 'CommonCode', 'Outcome', 'OK', 'format_value']


class CodeEnum(str, enum.Enum):
    """Base of every layer's codes: the value is the UPPER_SNAKE string.

    Members are declared as ``NAME = 'NAME', 'description'``; the member
    compares equal to its string, so a code read back from a KeyValue
    matches it.
    """

    def __new__(cls, value: str, description: str = ''):
        """A member ``NAME = 'NAME', 'description'``."""
        member = str.__new__(cls, value)
        member._value_ = value
        member.description = description
        return member

    def __str__(self):
        return self.value

    def __format__(self, spec):
        return format(self.value, spec)


class CommonCode(CodeEnum):
    """Codes for conditions every layer meets; declared here once, used by all.

    A layer's own enum must not repeat these names (a test checks that every
    code name is declared in exactly one enum).
    """

    OK = 'OK', 'success: admitted, accepted or done'
    NON_FINITE = 'NON_FINITE', 'a value is NaN or infinite'
    WRONG_LENGTH = 'WRONG_LENGTH', ('a list has the wrong number of values (names, positions, '
                                    'velocities, coordinates)')
    OUTSIDE_JOINT_RANGE = 'OUTSIDE_JOINT_RANGE', (
        'a position needs a joint outside its range (a slider outside [0, joint_range], the Z '
        'slide outside z_range): a check sample of the guard, a setpoint knot or the '
        'interpolation between two, or a measured joint')
    NOT_HOMED = 'NOT_HOMED', ('the drives are not referenced (sim_axes_status homing_state): '
                              'direct kinematics of their positions means nothing; ik_node '
                              'refuses requests, trajectory_node setpoints (its command tracks '
                              'the measured position); call sim_axes_node/home')
    NO_FEEDBACK = 'NO_FEEDBACK', (
        'no recent joint_states with every joint name (or their direct kinematics failed): '
        'the start state is unknown')
    TOO_LARGE = 'TOO_LARGE', (
        'a request is larger than its documented maximum (path poses, program bytes or lines, '
        'setpoint knots or duration; the reason names the field, the size and the bound): '
        'refused before it is read, in a time that does not grow with it')
    INTERNAL_ERROR = 'INTERNAL_ERROR', (
        'a message or parameter raised an unexpected error in the node (a bug: the reason '
        'names the exception); it was refused and the node goes on')


class Outcome(NamedTuple):
    """``code`` 'OK' or a stable UPPER_SNAKE code (a :class:`CodeEnum`), and why."""

    code: str
    reason: str = ''

    @property
    def ok(self) -> bool:
        """True for success."""
        return self.code == 'OK'


OK = Outcome(CommonCode.OK)


def format_value(value) -> str:
    """A KeyValue string: booleans 'true'/'false', floats as repr, others str."""
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, float):
        return repr(value)
    return str(value)
