"""The command clock: which control cycles are due, and catching up (no ROS).

Cycle k's command is for follower time ``origin + k * period``.  A caller
that ticks late by whole periods gets the missed cycles computed too, so
that the stream stays true to its stamps (a late sample is a lost sample);
only a stall longer than MAX_CATCH_UP_TIME is skipped: the clock is
re-anchored by the rest of the gap.  A cycle is due half a period before
its time; asked ``ahead`` (a motion just accepted, whose first command
should not wait for the next tick), the next cycle is due up to a whole
period (at most MAX_AHEAD) before it, so its command goes out at once,
still stamped on the grid.
"""

from __future__ import annotations

import math

__all__ = ['ControlClock', 'MAX_AHEAD', 'MAX_CATCH_UP_TIME']

# Longest gap (s) made up by extra control cycles in one tick.  Catching
# up keeps the stream true to its stamps (a late sample is a lost sample,
# the trajectory between them within the limits); only a longer stall of
# the caller is skipped: the command clock re-anchored, the setpoint paused
# (the stamps then jump while the positions do not).
MAX_CATCH_UP_TIME = 0.5
# Longest lead (s) of a cycle run ahead of its time (ControlClock.due's
# ``ahead``): one period at the shipped 500 Hz, and well inside the lead a
# drive takes as on time (the simulated axes': 5 ms) at any rate; a cycle
# is due half a period ahead regardless.
MAX_AHEAD = 0.002


class ControlClock:
    """Control cycles on the follower's clock.

    :param period: The control period (s).
    """

    def __init__(self, period: float):
        self.period = period
        self.origin = None         # follower time of cycle 0 (s), set by the first tick
        self.cycle = 0             # index of the newest command's cycle
        self.catch_up_cycles = 0   # extra cycles computed by late ticks, in all
        self.last_tick_cycles = 0  # cycles the last tick computed
        self.skipped_time = 0.0    # s of stalls skipped, in all

    def time_of(self, cycle: int) -> float:
        """Follower time (s) the command of ``cycle`` is for."""
        return self.origin + cycle * self.period

    def due(self, now: float, ahead: bool = False):
        """The cycles to compute at ``now`` (s), and the time skipped (s).

        The first call anchors the clock so that the next cycle is due now.
        With ``ahead`` a cycle whose time is less than one period (and at
        most MAX_AHEAD) after ``now`` is due too: at most one cycle ahead of
        a regular tick, the one after it is then a period away or more.
        :return: (cycles, skipped): cycles 0 when none is due yet; skipped
            > 0 when a stall beyond MAX_CATCH_UP_TIME was left out, by which
            the clock moved on (the caller pauses the setpoint as much).
        """
        if self.origin is None:
            self.origin = now - self.period * (self.cycle + 1)
        elapsed = (now - self.origin) / self.period  # periods since cycle 0's time
        cycles = int(math.floor(elapsed + 0.5)) - self.cycle  # due half a period before
        if ahead:  # and those less than a period (and MAX_AHEAD) after now
            lead = min(1.0, MAX_AHEAD / self.period)
            cycles = max(cycles, int(math.ceil(elapsed + lead)) - 1 - self.cycle)
        if cycles <= 0:
            return 0, 0.0
        limit = max(1, int(round(MAX_CATCH_UP_TIME / self.period)))
        skipped = 0.0
        if cycles > limit:
            skipped = (cycles - limit) * self.period
            self.origin += skipped
            self.skipped_time += skipped
            cycles = limit
        self.catch_up_cycles += cycles - 1
        self.last_tick_cycles = cycles
        return cycles, skipped
