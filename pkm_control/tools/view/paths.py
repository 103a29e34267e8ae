"""The live view's two paths: the admitted one (setpoints) and the executed one (feedback).

Plain numpy, no ROS.  Both are kept as tool points in the base frame {b}
(m, z = 0; see :mod:`pkm_control.tools.view.scene` for the frames), both
bounded in memory: a long program neither grows the node nor the markers
without limit.
"""

from __future__ import annotations

import numpy as np

from pkm_control.machine import Machine
from pkm_control.tools.view.scene import lambda_colours, tool_path

__all__ = ['Trail', 'AdmittedPath', 'decimate']

# A continuation window repeats the previous window's last knot
# (pkm_control.planning.windows); rows this close (m) count as that knot.
SHARED_KNOT_TOLERANCE = 1e-9


def decimate(count: int, most: int) -> np.ndarray:
    """Indices of at most ``most`` (>= 2) of ``count`` rows, evenly spread, first and last kept."""
    if count <= most:
        return np.arange(count)
    return np.unique(np.round(np.linspace(0, count - 1, most)).astype(int))


class Trail:
    """The executed tool path: a ring buffer of the newest ``capacity`` points (base frame, m).

    A point is kept each time the arc length travelled along the points
    given passes a multiple of ``spacing`` (m), so that the buffer covers
    ``capacity * spacing`` of path whatever the feedback rate, and nothing
    piles up at rest.  ``spacing`` 0 keeps every point.

    :param capacity: Most points kept (>= 2).
    :param spacing: Arc length between kept points (m, >= 0).
    :raises ValueError: naming the argument out of its bound.
    """

    def __init__(self, capacity: int, spacing: float):
        if capacity < 2:
            raise ValueError(f'trail capacity must be >= 2 points, got {capacity!r}')
        if not spacing >= 0.0:
            raise ValueError(f'trail spacing must be >= 0 m, got {spacing!r}')
        self.capacity = int(capacity)
        self.spacing = float(spacing)
        self._buffer = np.empty((self.capacity, 2))
        self.version = 0  # incremented whenever the kept points change
        self.clear()

    def clear(self) -> None:
        """Forget every point (a new motion starts)."""
        self._next = 0        # index the next kept point goes to
        self._count = 0
        self._last = None     # last point given (kept or not)
        self._travelled = 0.0  # arc length along every point given (m)
        self.version += 1

    def __len__(self) -> int:
        return self._count

    def extend(self, points) -> None:
        """Add tool points (N, 2) (base frame, m), oldest first; non-finite rows are skipped."""
        points = np.asarray(points, dtype=float).reshape(-1, 2)
        points = points[np.isfinite(points).all(axis=1)]
        if not len(points):
            return
        previous = points[:1] if self._last is None else self._last[None, :]
        steps = np.hypot(*(np.diff(np.vstack([previous, points]), axis=0).T))
        travelled = self._travelled + np.cumsum(steps)
        if self.spacing > 0.0:
            before = np.concatenate([[self._travelled], travelled[:-1]])
            keep = np.floor(travelled / self.spacing) > np.floor(before / self.spacing)
        else:
            keep = np.ones(len(points), bool)
        if self._last is None:
            keep[0] = True  # the first point ever starts the trail
        self._last = points[-1].copy()
        self._travelled = float(travelled[-1])
        kept = points[keep][-self.capacity:]
        if len(kept):
            index = (self._next + np.arange(len(kept))) % self.capacity
            self._buffer[index] = kept
            self._next = int((index[-1] + 1) % self.capacity)
            self._count = min(self._count + len(kept), self.capacity)
            self.version += 1

    def points(self) -> np.ndarray:
        """The kept points (M, 2), oldest first (base frame, m)."""
        if self._count < self.capacity:
            return self._buffer[:self._count].copy()
        return np.roll(self._buffer, -self._next, axis=0)


class AdmittedPath:
    """The admitted tool path of the current motion, coloured by its velocity amplification.

    Fed with the setpoint windows (joint knots, m): a window that starts a
    new motion replaces the path, a continuation window is appended (its
    first knot, shared with the previous window, once).  The tool points
    are the direct kinematics of the knots (base frame, m); their colours
    are lambda's (:func:`pkm_control.tools.view.scene.lambda_colours`,
    bounds from the machine).  At most ``max_knots`` knots are kept (the
    newest), and :meth:`points` gives at most ``display_points`` of them,
    evenly spread along the knots.

    :param machine: The machine (geometry and lambda bounds).
    :param max_knots: Most knots kept (>= 2).
    :param display_points: Most points drawn (>= 2).
    """

    def __init__(self, machine: Machine, max_knots: int = 1_000_000,
                 display_points: int = 2000):
        for name, value in (('max_knots', max_knots), ('display_points', display_points)):
            if value < 2:
                raise ValueError(f'{name} must be >= 2, got {value!r}')
        self.machine = machine
        self.max_knots = int(max_knots)
        self.display_points = int(display_points)
        self._knots = np.zeros((0, 2))
        self._cache = None  # (version, points, colours)
        self.version = 0

    def __len__(self) -> int:
        return len(self._knots)

    def add_window(self, joints, new_motion: bool) -> None:
        """Add one setpoint window's joint knots (N, 2) (m, slider 1, slider 2).

        :param new_motion: True for the window that starts a motion (path
            time 0): the previous path is dropped.
        :raises ValueError: for knots that are not of shape (N, 2).
        """
        joints = np.asarray(joints, dtype=float)
        if joints.ndim != 2 or joints.shape[1] != 2:
            raise ValueError(f'setpoint knots must have shape (N, 2), got {joints.shape}')
        if new_motion:
            self._knots = np.zeros((0, 2))
        elif len(self._knots) and len(joints) and \
                np.abs(joints[0] - self._knots[-1]).max() <= SHARED_KNOT_TOLERANCE:
            joints = joints[1:]
        self._knots = np.vstack([self._knots, joints])[-self.max_knots:]
        self.version += 1

    def clear(self) -> None:
        """Drop the path."""
        self._knots = np.zeros((0, 2))
        self.version += 1

    def _computed(self):
        if self._cache is None or self._cache[0] != self.version:
            knots = self._knots[decimate(len(self._knots), self.display_points)]
            points = tool_path(self.machine.geometry, knots)
            colours = lambda_colours(self.machine.geometry, points, self.machine.lambda_min,
                                     self.machine.lambda_max)
            self._cache = (self.version, points, colours)
        return self._cache

    def points(self) -> np.ndarray:
        """Tool points (M, 2) of the drawn knots, base frame (m), M <= display_points."""
        return self._computed()[1]

    def colours(self) -> np.ndarray:
        """RGBA (M, 4) of :meth:`points`, by lambda."""
        return self._computed()[2]
