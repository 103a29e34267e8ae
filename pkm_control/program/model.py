"""What the interpreter hands the controller: Program, its events and modal state (no ROS)."""

from __future__ import annotations

import dataclasses
import enum
from typing import Optional

import numpy as np

__all__ = ['EventKind', 'ModalState', 'Program']


class EventKind(enum.IntEnum):
    """An event at a vertex, before the segment that starts there.

    ``value`` per kind: DWELL seconds; TOOL_CHANGE the T number; SPINDLE
    the speed S (rev/min) signed by direction (> 0 M3 clockwise, < 0 M4,
    0 M5 stopped); COOLANT a bit mask (1 mist M7, 2 flood M8, 0 off M9);
    PAUSE, OPTIONAL_PAUSE and END 0.
    """

    DWELL = 0
    PAUSE = 1            # M0: hold until resumed
    OPTIONAL_PAUSE = 2   # M1: the same when the optional-stop switch is on
    TOOL_CHANGE = 3      # M6: pause for the operator, the tool number reported
    SPINDLE = 4          # M3 / M4 / M5, S
    COOLANT = 5          # M7 / M8 / M9
    END = 6              # M2 / M30: nothing after it runs


@dataclasses.dataclass(frozen=True)
class ModalState:
    """The modal state at one point of a program (what run-from-line restores).

    Lengths in metres, feed in m/s.
    """

    unit: float                # m per program unit (1e-3 after G21, 0.0254 after G20)
    incremental: bool          # G91
    arc_incremental: bool      # G91.1 (I J from the arc start), False after G90.1
    motion: Optional[int]      # 0 1 2 3, None before any (or after G80)
    feed: float                # m/s, NaN before any F
    work_offset: int           # 54 .. 59
    tool: int                  # the tool in the spindle (M6), 0 before any
    tool_selected: Optional[int]  # the last T
    tool_length: float         # m, of G43 H (0 after G49)
    spindle: float             # signed S (rev/min), 0 stopped
    coolant: int               # bit mask: 1 mist, 2 flood
    blend: float               # m: G64 P, NaN for G64 alone (controller default), 0 for G61
    position: tuple            # (x, y, z) of the controlled point in {w} (m), NaN unknown


@dataclasses.dataclass(frozen=True)
class Program:
    """An interpreted part program: a 3-D polyline, per-segment facts and events.

    :param points: (N + 1, 3) controlled point in the workpiece frame {w}
        (m), work offset applied and the G43 tool length added to z; NaN in
        a coordinate the program has not set yet means "where the machine
        is" (the controller fills it from the measured start).
    :param feed: (N,) m/s of each segment; NaN for rapids.
    :param rapid: (N,) True for G0 (run at the controller's rapid rate).
    :param line: (N,) int32 file line of each segment.
    :param blend: (N + 1,) blend tolerance at each vertex (m): 0 exact stop
        (G61, and the start), NaN the controller's default (G64 without P).
    :param event_vertex, event_kind, event_value, event_line: (E,) events in
        program order: at vertex ``event_vertex`` (before segment k =
        vertex k), an :class:`EventKind`, its value and its line.
    :param notes: Facts the sender should show (lines not run, ...).
    :param start_state: Modal state at points[0] (run from line: restored).
    :param end_state: Modal state after the last line run.
    :param start_line: The line motion starts from (1 for the whole file).
    :param source: File name, for messages.
    """

    points: np.ndarray
    feed: np.ndarray
    rapid: np.ndarray
    line: np.ndarray
    blend: np.ndarray
    event_vertex: np.ndarray
    event_kind: np.ndarray
    event_value: np.ndarray
    event_line: np.ndarray
    notes: tuple
    start_state: ModalState
    end_state: ModalState
    start_line: int = 1
    source: str = '<string>'

    def __len__(self) -> int:
        """Number of segments N."""
        return len(self.feed)

    def events(self, kind: Optional[EventKind] = None):
        """[(vertex, EventKind, value, line)] of every event (of ``kind``)."""
        return [(int(v), EventKind(k), float(x), int(n))
                for v, k, x, n in zip(self.event_vertex, self.event_kind, self.event_value,
                                      self.event_line)
                if kind is None or k == kind]
