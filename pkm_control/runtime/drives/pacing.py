"""When a stamped command takes effect, and how far the drive model may run.

A real drive receives each cyclic command when it is due.  The simulator
is a process of its own that may read commands late (a stall on a loaded
machine), and integrating up to the reading time would turn that stall
into following error that real drives would not have.  So a stamped
command takes effect at its stamp (the time the controller computed it
for), never in the future and never more than ``command_timeout`` in the
past (:data:`MAX_REPLAY` after a stall of this process); and while
commands flow the model runs at most one tick past the latest, so that
commands still queued behind a stall are applied at their own times.  Once
none has come for ``command_timeout`` the model runs on with the clock and
holds.  All times are model times (s) on the simulator's monotonic clock.
"""

from __future__ import annotations

from typing import Optional, Tuple

__all__ = ['LATE_TICK', 'CLOCK_TOLERANCE', 'MAX_REPLAY', 'CommandPacer']

# A tick this late (s) is a stall of the simulator's process: the drives
# see commands late, and the following error then reflects this process,
# not the controller.
LATE_TICK = 0.02
# Commands stamped further ahead of the simulator's clock than this (s)
# mean the two processes' clocks disagree (a system clock step between
# their starts); they are applied on receipt.
CLOCK_TOLERANCE = 0.005
# Longest stall of the simulator (s) after which the commands queued during
# it are still applied at their stamps (joint_commands is 200 deep).
MAX_REPLAY = 0.4


class CommandPacer:
    """The simulator's loop clock: command due times and the model's horizon per tick.

    :param period: The loop's tick period (s), 1 / rate.
    """

    def __init__(self, period: float):
        self.period = period
        self.tick_late_max = 0.0      # s beyond one period, worst so far
        self.command_lead_max = 0.0   # s a command's stamp was ahead of the clock, worst
        self._last_command_due = None  # model time (s) of the latest command
        self._last_tick = None         # model time (s) of the previous tick
        self._command_wait = 0.0       # s this process ran since it last read a command

    def command_times(self, stamp: Optional[float], now: float, model_time: float,
                      command_timeout: float) -> Tuple[float, Optional[float], float]:
        """(due, stamp, lead): when a command read at ``now`` takes effect, and what it is for.

        :param stamp: The command's stamp as model time (s), None if it has none.
        :param now: The clock at reading (s).
        :param model_time: The drive model's time (s).
        :param command_timeout: The drives' command timeout (s).
        :return: ``due`` in [earliest, now]; ``stamp`` as given; ``lead``
            how far (s) the stamp is ahead of ``now`` (0 without a stamp):
            beyond :data:`CLOCK_TOLERANCE` the clocks disagree.
        """
        if stamp is None:
            return now, None, 0.0
        lead = stamp - now
        if lead > CLOCK_TOLERANCE:
            self.command_lead_max = max(self.command_lead_max, lead)
        # Never before command_timeout ago, unless the model is still further
        # back (this process stalled, the commands waited in the queue): then
        # at their stamps, within MAX_REPLAY.
        earliest = max(min(now - command_timeout, model_time), now - MAX_REPLAY)
        return min(max(stamp, earliest), now), stamp, lead

    def command_applied(self, due: float) -> None:
        """Note a command taken by the model at model time ``due`` (s)."""
        last = self._last_command_due
        self._last_command_due = due if last is None else max(due, last)
        self._command_wait = 0.0

    def tick(self, now: float, command_timeout: float) -> Tuple[float, float]:
        """(horizon, late): how far to advance the model at this tick, and its lateness (s).

        ``late`` is how far beyond one period this tick came when that is
        more than :data:`LATE_TICK` (a stall of this process), else 0.
        """
        late = 0.0
        if self._last_tick is not None:
            gap = now - self._last_tick
            if gap - self.period > LATE_TICK:
                late = gap - self.period
                self.tick_late_max = max(self.tick_late_max, late)
                # This process stalled, not the controller: the commands sent
                # meanwhile wait unread in the queue, so the stall counts as
                # one period until they have been read.
                gap = self.period
            self._command_wait += gap
        self._last_tick = now
        last = self._last_command_due
        if last is not None and self._command_wait <= command_timeout:
            return min(now, last + self.period), late
        return now, late
