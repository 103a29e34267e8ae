"""pkm-send's codes and failures: why a run ended before the end of the path.

A :class:`SendCode` names what pkm-send itself found (no node set, no
verdict, a fault during the motion) and carries the exit status it gives.
A run that stops early ends in a :class:`Failure`: its code (a
:class:`SendCode`, the guard's code of a rejection, or the tool-path
reader's code), the reason, and the exit status; it writes the ``code``,
``reason`` and, for rejections and file errors, the ``line`` fields of the
JSON result.
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple, Optional

from pkm_control.outcome import CodeEnum
from pkm_control.tools.exits import ExitCode

__all__ = ['SendCode', 'Failure', 'FileFailure', 'Rejection', 'SourceLocation']


class SendCode(CodeEnum):
    """What pkm-send found, with the :class:`ExitCode` it exits with (``exit_code``)."""

    def __new__(cls, value: str, exit_code: ExitCode, description: str):
        """A member ``NAME = 'NAME', ExitCode.X, description``."""
        member = str.__new__(cls, value)
        member._value_ = value
        member.exit_code = exit_code
        member.description = description
        return member

    NO_IK_NODE = 'NO_IK_NODE', ExitCode.TIMEOUT, (
        'no node subscribes to tool_path within --connect-timeout: no node set runs in this '
        'namespace and ROS_DOMAIN_ID')
    NO_GUARD_STATUS = 'NO_GUARD_STATUS', ExitCode.TIMEOUT, (
        'nobody publishes guard_status within --connect-timeout')
    NO_PARAMETER_SERVICE = 'NO_PARAMETER_SERVICE', ExitCode.TIMEOUT, (
        "ik_node's parameter service is not there or did not answer; the feed is not set")
    FEED_REFUSED = 'FEED_REFUSED', ExitCode.REJECTED, (
        'the IK node refused the feed_rate (its reason is given); nothing was sent')
    TRAJECTORY_NOT_READY = 'TRAJECTORY_NOT_READY', ExitCode.FAULT, (
        'the trajectory node is holding, stopping or in fault: nothing was sent (see --reset)')
    NO_RESET_SERVICE = 'NO_RESET_SERVICE', ExitCode.TIMEOUT, (
        'trajectory_node/reset is not there or did not answer (--reset)')
    RESET_REFUSED = 'RESET_REFUSED', ExitCode.FAULT, (
        'the trajectory node refused the --reset (the cause remains); nothing was sent')
    RESET_NOT_IDLE = 'RESET_NOT_IDLE', ExitCode.TIMEOUT, (
        'the trajectory node did not report idle after the --reset')
    NO_VERDICT = 'NO_VERDICT', ExitCode.TIMEOUT, (
        'no guard_status verdict on the path within --verdict-timeout of sending it')
    REJECTED = 'REJECTED', ExitCode.REJECTED, (
        "the guard rejected the path but gave no code (a guard's rejection reports its own)")
    SETPOINTS_REFUSED = 'SETPOINTS_REFUSED', ExitCode.FAULT, (
        'the trajectory node refused the setpoints of the accepted path (its last_refusal)')
    TRAJECTORY_FAULT = 'TRAJECTORY_FAULT', ExitCode.FAULT, (
        'the trajectory node went to fault during the motion (its last_fault)')
    MOTION_STOPPED = 'MOTION_STOPPED', ExitCode.FAULT, (
        'the trajectory node stopped and holds before the end of the path (a ~/stop call)')
    REPLACED = 'REPLACED', ExitCode.FAULT, (
        'another request was accepted before the end of the path and replaced it')
    MOTION_TIMEOUT = 'MOTION_TIMEOUT', ExitCode.TIMEOUT, (
        'the path did not finish within --timeout; pkm-send stopped the motion')
    INTERRUPTED = 'INTERRUPTED', ExitCode.INTERRUPTED, (
        'Ctrl-C or SIGTERM; a running motion is stopped through trajectory_node/stop')


@dataclasses.dataclass(frozen=True)
class Failure:
    """Why a run ended early: a code, the reason, and the exit status.

    :param code: A :class:`SendCode`, or another layer's code (the guard's
        for a rejection, the tool-path reader's for a file error).
    :param reason: What happened, for people.
    :param exit_code: The status pkm-send exits with.
    """

    code: str
    reason: str
    exit_code: ExitCode

    @classmethod
    def of(cls, code: SendCode, reason: str) -> 'Failure':
        """A failure under one of pkm-send's own codes, with that code's exit status."""
        return cls(code, reason, code.exit_code)

    def fields(self) -> dict:
        """The failure's fields of the JSON result."""
        return {'code': str(self.code), 'reason': self.reason}


@dataclasses.dataclass(frozen=True)
class FileFailure(Failure):
    """The tool-path file cannot be read: where in it (1-based ``line``, ``word``)."""

    line: Optional[int] = None
    word: Optional[str] = None

    def fields(self) -> dict:
        """The failure's fields of the JSON result, with the line and the word."""
        return {**super().fields(), 'line': self.line, 'word': self.word}


class SourceLocation(NamedTuple):
    """Where a guard rejection points in the file (see ``report.offending_line``).

    ``line`` is 1-based (None when the verdict points nowhere), ``segment``
    the index of the pose that ends the offending segment (or None),
    ``text`` the source line stripped, ``approach`` True when the segment is
    the approach from the current tool position to the first pose.
    """

    line: Optional[int] = None
    segment: Optional[int] = None
    text: str = ''
    approach: bool = False


@dataclasses.dataclass(frozen=True)
class Rejection(Failure):
    """The guard rejected the path: its code and reason, and where in the file."""

    where: SourceLocation = SourceLocation()

    def fields(self) -> dict:
        """The failure's fields of the JSON result, with the line and segment."""
        return {**super().fields(), 'line': self.where.line, 'segment': self.where.segment,
                'source_text': self.where.text}
