"""Errors as values, shared by the libraries (no ROS).

An :class:`Outcome` is a stable UPPER_SNAKE ``code`` ('OK' on success) and a
human ``reason``, as Ruckig's Result or Klipper's move_error: callers branch
on the code, people read the reason.  ``format_value`` renders a value for
a diagnostic_msgs/KeyValue the same way in every status the nodes publish.
"""

from __future__ import annotations

from typing import NamedTuple

__all__ = ['Outcome', 'OK', 'format_value']


class Outcome(NamedTuple):
    """``code`` 'OK' or a stable UPPER_SNAKE code, and why."""

    code: str
    reason: str = ''

    @property
    def ok(self) -> bool:
        return self.code == 'OK'


OK = Outcome('OK')


def format_value(value) -> str:
    """A KeyValue string: booleans 'true'/'false', floats as repr, others str."""
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, float):
        return repr(value)
    return str(value)
