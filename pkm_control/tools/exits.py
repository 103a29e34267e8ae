"""Exit statuses of the console tools, pkm-send and pkm-bringup, declared once.

``pkm-bringup --run FILE`` exits with the status of the pkm-send it ran,
so both tools share one number space: each status is an :class:`ExitCode`
with the word pkm-send's JSON result gives (``"result": "rejected"``) and a
description, from which the ``--help`` epilogs and README's table come.
:class:`Interrupt` is how the tools take Ctrl-C (INTERRUPTED).
"""

from __future__ import annotations

import enum
import signal

__all__ = ['ExitCode', 'Interrupt', 'epilog']


class ExitCode(enum.IntEnum):
    """A tool's exit status; ``result`` is its word in pkm-send's JSON result."""

    def __new__(cls, number: int, result: str, description: str):
        """A member ``NAME = number, result, description``."""
        member = int.__new__(cls, number)
        member._value_ = number
        member.result = result
        member.description = description
        return member

    DONE = 0, 'done', ('pkm-send: the path ran to its end; pkm-bringup: stopped cleanly, '
                       'or its --run path is done')
    NODE_DIED = 1, 'node_died', ('pkm-bringup: trajectory_node or sim_axes_node died, or a '
                                 'node did not start again (too many restarts, not ready); '
                                 'the others were shut down')
    USAGE = 2, 'error', 'usage or file error (the line and word are named); nothing was sent'
    REJECTED = 3, 'rejected', ('the guard rejected the path, or the IK node refused the feed; '
                               'pkm-ctl: the node refused the command (its reason is printed)')
    FAULT = 4, 'fault', ('trajectory fault, setpoints refused, a stop or another accepted '
                         'request before the end, or the trajectory node holding / in fault '
                         'before anything was sent; pkm-ctl home: homing ended in a fault')
    TIMEOUT = 5, 'timeout', ('no IK node, no verdict, or the motion took longer than '
                             '--timeout, after which the motion is stopped; pkm-ctl: no such '
                             'service or status, no answer, or not homed in time')
    NOT_READY = 6, 'not_ready', 'pkm-bringup: a node did not talk within --ready-timeout'
    INTERRUPTED = 130, 'interrupted', ('Ctrl-C or SIGTERM; during the motion pkm-send asks '
                                       'trajectory_node/stop for the jerk-limited stop')


def epilog(codes) -> str:
    """The ``--help`` epilog listing ``codes``: 'exit codes: 0 done, 2 error, ...'."""
    return 'exit codes: ' + ', '.join(f'{int(code)} {code.result}' for code in codes)


class Interrupt:
    """The operator's interrupt (Ctrl-C, SIGTERM): raised as KeyboardInterrupt, and remembered.

    Raised while rclpy's C++ converts a message (a subscription's take
    calls back into Python), pybind11 turns it into that call's
    RuntimeError ("Unable to convert call argument ..."): seen once in CI,
    pkm-send then exited 1 instead of stopping the motion and exiting 130.
    """

    seen = False
    handled = False

    @classmethod
    def install(cls) -> None:
        """Handle SIGINT and SIGTERM so, explicitly.

        Not Python's default: a process started with SIGINT ignored (a
        background job of a non-interactive shell, some CI runners)
        inherits SIG_IGN, and Python then leaves Ctrl-C ignored.
        """
        cls.seen = cls.handled = False
        signal.signal(signal.SIGINT, cls._raise)
        signal.signal(signal.SIGTERM, cls._raise)

    @classmethod
    def _raise(cls, signum, frame):
        cls.seen = True
        raise KeyboardInterrupt

    @classmethod
    def caused(cls, exc: BaseException) -> bool:
        """Whether ``exc`` is the interrupt, as raised or as pybind11 passed it on.

        True marks the interrupt handled (:meth:`raise_if_lost`).
        """
        caused = isinstance(exc, KeyboardInterrupt) or (isinstance(exc, RuntimeError)
                                                         and cls.seen)
        cls.handled = cls.handled or caused
        return caused

    @classmethod
    def raise_if_lost(cls) -> None:
        """Raise the interrupt again if it came but never reached a handler.

        Raised where Python swallows an exception (a finaliser, a callback
        that only prints "Exception ignored"), Ctrl-C would leave the motion
        running: once in CI pkm-send ran a path to its end after the signal.
        pkm-send's wait loops call this every turn.
        """
        if cls.seen and not cls.handled:
            raise KeyboardInterrupt
