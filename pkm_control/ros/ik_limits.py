"""ik_node's request size limits and its answer to an unexpected error.

A request larger than its documented maximum (``max_path_poses``,
``max_program_bytes``, ``max_program_lines``: :data:`LIMIT_PARAMETERS`) is
refused TOO_LARGE before it is read: a ``tool_path`` arrives serialised and
its pose count is read from the CDR header (a few bytes), a program's size
and line count are a length and a byte count, so the refusal costs the
node the same short time whatever the size.  An input that raises an
unexpected exception anywhere in its handling is answered INTERNAL_ERROR
naming the exception (a bug, logged with its traceback) instead of ending
the node: one bad message must not stop the machine.
"""

from __future__ import annotations

import traceback
from typing import Optional

from pkm_control.outcome import CommonCode
from pkm_control.params import Kind, ParamSpec
from pkm_control.planning import Verdict
from pkm_control.ros.ik_messages import path_pose_count

__all__ = ['LIMIT_SPECS', 'LIMIT_PARAMETERS', 'path_refusal', 'program_refusal',
           'internal_error']

LIMIT_SPECS = (
    ParamSpec('max_path_poses', Kind.INT, 100_000, 'most poses in one tool_path; a longer '
              'path is refused TOO_LARGE from its serialised header, unread (a path of this '
              'size takes seconds to certify on a loaded 2-core host, during which other '
              'requests are BUSY)', low=1, high=10_000_000),
    ParamSpec('max_program_bytes', Kind.INT, 4_000_000, 'largest tool_program text (UTF-8 '
              'bytes); a larger one is refused TOO_LARGE before it is interpreted', unit='B',
              low=1, high=100_000_000),
    ParamSpec('max_program_lines', Kind.INT, 50_000, 'most lines in one tool_program; more '
              'are refused TOO_LARGE before it is interpreted (200 000 lines took more than '
              '20 s to certify)', low=1, high=10_000_000),
)
LIMIT_PARAMETERS = tuple(spec.name for spec in LIMIT_SPECS)


def path_refusal(kind: str, data, max_poses: int) -> Optional[Verdict]:
    """TOO_LARGE if the serialised path has more than ``max_poses`` poses, else None."""
    if not isinstance(data, (bytes, bytearray, memoryview)):
        return None
    count = path_pose_count(data)
    if count is None or count <= max_poses:
        return None
    return Verdict(CommonCode.TOO_LARGE, f'{kind} refused: poses: {count} poses is more than '
                   f'max_path_poses {max_poses} ({len(data) / 1e6:.1f} MB not read); send it '
                   f'in parts, or raise max_path_poses', request=kind)


def program_refusal(kind: str, text: str, max_bytes: int, max_lines: int) -> Optional[Verdict]:
    """TOO_LARGE if the program text has more than ``max_bytes`` bytes or ``max_lines`` lines."""
    size = len(text.encode('utf-8', 'surrogatepass')) if len(text) * 4 > max_bytes \
        else len(text)
    if size > max_bytes:
        return Verdict(CommonCode.TOO_LARGE, f'{kind} refused: data: {size} bytes is more '
                       f'than max_program_bytes {max_bytes}; nothing was interpreted',
                       request=kind)
    lines = text.count('\n') + (0 if text.endswith('\n') or not text else 1)
    if lines > max_lines:
        return Verdict(CommonCode.TOO_LARGE, f'{kind} refused: data: {lines} lines is more '
                       f'than max_program_lines {max_lines}; nothing was interpreted',
                       request=kind)
    return None


def internal_error(kind: str, error: BaseException, log) -> Verdict:
    """The INTERNAL_ERROR answer to ``error``, raised while handling a ``kind``; logged."""
    log.error(f'{kind}: unexpected error, refused INTERNAL_ERROR (the node goes on):\n'
              + ''.join(traceback.format_exception(error)))
    return Verdict(CommonCode.INTERNAL_ERROR, f'{kind} refused: the node raised '
                   f'{type(error).__name__}: {error}; nothing was published (a bug: please '
                   f'report it with this message)', request=kind)
