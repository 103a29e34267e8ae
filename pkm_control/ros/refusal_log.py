"""Logging a flood of refusals without paying for each one.

A sender that streams requests while a motion runs gets one ``BUSY``
answer per request, at up to the rate it sends; one that streams bad
points gets one rejection each.  rclpy's logger finds its caller with
``inspect`` on every call (about a third of a BUSY answer's cost,
measured with py-spy at 1 kHz), and a thousand identical warnings a
second tell an operator nothing the first does not.  So the first
refusal of a run (consecutive refusals with one code) is logged whole,
the ones after it are counted, and the count is logged once a second and
when the run ends.  Every answer is still published on ``guard_status``:
only the log is condensed.
"""

from __future__ import annotations

from typing import Optional

SUMMARY_PERIOD = 1.0  # s between two summaries of one run of refusals


class RefusalLog:
    """Which refusals to log, and the summary of the ones that were not.

    :meth:`refused` and :meth:`other` are told of every answer; each
    returns the lines to log now (possibly none).  :meth:`tick` (the
    node's diagnostics timer) returns the summary of a run still going.
    """

    def __init__(self):
        self.code: Optional[str] = None  # the current run's code, None outside a run
        self.first_unlogged = self.last_unlogged = 0  # request sequence numbers
        self.unlogged = 0
        self.last_line = ''
        self.summarised_at = 0.0  # s, monotonic

    def refused(self, code: str, sequence: int, line: str, now: float) -> list:
        """A refusal ``code`` of request ``sequence`` whose log ``line`` is given.

        The first of a run is logged as its ``line`` (after the summary of
        the run it ends, if one is owed); a later one is counted, and the
        summary comes once ``SUMMARY_PERIOD`` has passed.
        """
        if code != self.code:
            lines = self.other(now)
            self.code, self.summarised_at = code, now
            return lines + [line]
        if self.unlogged == 0:
            self.first_unlogged = sequence
        self.unlogged += 1
        self.last_unlogged, self.last_line = sequence, line
        return self.tick(now)

    def other(self, now: float) -> list:
        """An answer that is logged on its own: the run ends; its summary, if owed."""
        lines = [self._summary(now)] if self.unlogged else []
        self.code = None
        return lines

    def tick(self, now: float) -> list:
        """The summary of a run whose last summary is ``SUMMARY_PERIOD`` old, if owed."""
        if self.unlogged and now - self.summarised_at >= SUMMARY_PERIOD:
            return [self._summary(now)]
        return []

    def _summary(self, now: float) -> str:
        count, first, last = self.unlogged, self.first_unlogged, self.last_unlogged
        self.unlogged, self.summarised_at = 0, now
        numbers = f'#{first}' if first == last else f'#{first}..#{last}'
        return (f'{count} more request{"s" if count > 1 else ""} ({numbers}) answered '
                f'{self.code}, not logged one by one; the last: {self.last_line}')
