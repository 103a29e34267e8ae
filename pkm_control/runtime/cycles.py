"""The control cycles: those due run, each one's update committed and kept (no ROS).

:class:`ControlLoop` runs the control cycles a tick makes due (the missed
ones too, see :class:`~pkm_control.runtime.clock.ControlClock`): each cycle
takes the playback's reference (in playback), makes the command stream's
one update, commits it and records the commanded position for the
following-error look-ups.  What a cycle reaches (a fault, a playback event,
the end of a brake) goes to the follower's state machine through the
callbacks it was built with.
"""

from __future__ import annotations

from typing import Callable, NamedTuple

from ruckig import Result

from pkm_control.runtime.playback import Event
from pkm_control.runtime.stream import Mode

__all__ = ['Command', 'ControlLoop']


class Command(NamedTuple):
    """One command sample.

    :param cycle: Control cycle index since the follower started commanding.
    :param time: Follower time the sample is for (s): origin + cycle * period.
    :param position: (m) per slider, internal order.
    :param velocity: (m/s) per slider.
    :param acceleration: (m/s^2) per slider.
    """

    cycle: int
    time: float
    position: tuple
    velocity: tuple
    acceleration: tuple


class ControlLoop:
    """The follower's control cycles (see module doc).

    :param parts: The follower's clock (ControlClock), stream
        (CommandStream), playback (Playback), history (CommandHistory) and
        tracking (TrackingMetrics).
    :param on_fault: Called with (code, reason) on a fault of the stream,
        before the cycle is committed.
    :param on_event: Called with a playback :class:`Event` (not NONE).
    :param on_rest: Called when a brake has come to rest (the stream holds).
    """

    def __init__(self, clock, stream, playback, history, tracking,
                 on_fault: Callable, on_event: Callable, on_rest: Callable):
        self.clock, self.stream, self.playback = clock, stream, playback
        self.history, self.tracking = history, tracking
        self._on_fault, self._on_event, self._on_rest = on_fault, on_event, on_rest

    def due(self, now: float, ahead: bool = False) -> int:
        """How many cycles are due by ``now`` (s); a skipped stretch delays the setpoint.

        ``ahead``: the next cycle is due up to a period (at most MAX_AHEAD)
        before its time (:meth:`~pkm_control.runtime.clock.ControlClock.due`).
        """
        cycles, skipped = self.clock.due(now, ahead)
        if cycles > 0 and skipped:
            # A very long stall of the caller: the setpoint's clock pauses
            # too, so the stall delays the motion rather than making it lag;
            # stamps before the stall no longer map onto cycles.
            self.playback.delay(skipped)
            self.history.restart(self.clock.cycle + 1)
        return cycles

    def run(self, cycles: int, config, commands: list) -> None:
        """Run ``cycles`` cycles with ``config`` (FollowerConfig); append their Commands."""
        clock = self.clock
        for _ in range(cycles):
            self._cycle(config)
            commands.append(Command(clock.cycle, clock.time_of(clock.cycle),
                                    *self.stream.state()))

    def _cycle(self, config) -> None:
        # The current state is the command for cycle k (time t - dt); this
        # update produces cycle k + 1, for time t.
        clock, stream, playback = self.clock, self.stream, self.playback
        t = clock.time_of(clock.cycle + 1)
        reference = playback.reference(t, config.limits) if stream.mode is Mode.PLAY else None
        result, fault = stream.step(reference, config)
        if fault is not None:
            self._on_fault(fault.code, fault.reason)
        if result is not None:
            event = playback.commit(t, stream, self.tracking, clock.period)
            if event is not Event.NONE:
                self._on_event(event)
        clock.cycle += 1
        self.history.append(stream.position)
        if stream.mode is Mode.BRAKE and result == Result.Finished:
            stream.enter_hold()
            self._on_rest()
