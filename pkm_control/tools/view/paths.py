"""The live view's two paths: the admitted one (setpoints) and the executed one (feedback).

Plain numpy, no ROS.  Both are kept as tool points in the base frame {b}
(m, z = 0; see :mod:`pkm_control.tools.view.scene` for the frames), both
bounded in memory: a long program neither grows the node nor the markers
without limit.
"""

from __future__ import annotations

import numpy as np

from pkm_control.interpolation import cubic_coefficients, quintic_coefficients, quintic_evaluate
from pkm_control.machine import Machine
from pkm_control.tools.view.scene import lambda_colours, tool_path

__all__ = ['Trail', 'AdmittedPath', 'decimate', 'interpolate_knots', 'SAMPLES_PER_INTERVAL']

# A continuation window repeats the previous window's last knot
# (pkm_control.planning.windows); rows this close (m) count as that knot.
SHARED_KNOT_TOLERANCE = 1e-9
# Samples per setpoint interval (knots included once): the knots of a
# straight segment are far apart (32 for a 2 m square), and the curve
# between them, the one trajectory_node plays, bends in tool space.
SAMPLES_PER_INTERVAL = 8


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


def interpolate_knots(times, joints, velocities=None, accelerations=None,
                      samples: int = SAMPLES_PER_INTERVAL) -> np.ndarray:
    """Joint positions (M, 2) (m) along setpoint knots, as trajectory_node interpolates them.

    Quintic Hermite with velocities and accelerations, cubic with velocities
    only, straight lines without (:mod:`pkm_control.interpolation`);
    ``samples`` points per interval, its start knot included, then the last knot.

    :param times: Knot times (s), (N,), increasing.
    :param joints: Knot positions (N, 2) (m); velocities (m/s) and
        accelerations (m/s^2) likewise, or None / empty.
    """
    joints = np.asarray(joints, dtype=float)
    if len(joints) < 2:
        return joints.copy()
    h = np.diff(np.asarray(times, dtype=float))[:, None]
    f = np.arange(samples) / samples
    p0, p1 = joints[:-1], joints[1:]
    if velocities is None or not len(velocities):
        dense = p0[:, None, :] + f[None, :, None] * (p1 - p0)[:, None, :]
    else:
        v = np.asarray(velocities, dtype=float)
        if accelerations is None or not len(accelerations):
            c = cubic_coefficients(h, p0, p1, v[:-1], v[1:])
        else:
            a = np.asarray(accelerations, dtype=float)
            c = quintic_coefficients(h, p0, p1, v[:-1], v[1:], a[:-1], a[1:])
        dense, _, _, _ = quintic_evaluate(c[:, :, None, :], h[:, None, :], f[None, :, None])
    return np.vstack([dense.reshape(-1, 2), joints[-1:]])


class AdmittedPath:
    """The admitted tool path of the current motion, coloured by its velocity amplification.

    Fed with the setpoint windows (knot times, positions, velocities and
    accelerations): a window that starts a new motion replaces the path, a
    continuation window is appended (its first knot, shared with the
    previous window, once).  The knots are interpolated as trajectory_node
    plays them (:func:`interpolate_knots`); the tool points are the direct
    kinematics of those joint samples (base frame, m), their colours
    lambda's (:func:`pkm_control.tools.view.scene.lambda_colours`, bounds
    from the machine).  At most ``max_samples`` joint samples are kept (the
    newest), and :meth:`points` gives at most ``display_points`` of them,
    evenly spread.

    :param machine: The machine (geometry and lambda bounds).
    :param max_samples: Most joint samples kept (>= 2).
    :param display_points: Most points drawn (>= 2).
    """

    def __init__(self, machine: Machine, max_samples: int = 200_000,
                 display_points: int = 2000):
        for name, value in (('max_samples', max_samples), ('display_points', display_points)):
            if value < 2:
                raise ValueError(f'{name} must be >= 2, got {value!r}')
        self.machine = machine
        self.max_samples = int(max_samples)
        self.display_points = int(display_points)
        self._joints = np.zeros((0, 2))
        self._cache = None  # (version, points, colours)
        self.version = 0

    def __len__(self) -> int:
        return len(self._joints)

    def add_window(self, times, joints, velocities=None, accelerations=None,
                   new_motion: bool = True) -> None:
        """Add one setpoint window: knot times (N,) (s), positions (N, 2) (m), rates.

        :param new_motion: True for the window that starts a motion (path
            time 0): the previous path is dropped.
        :raises ValueError: naming the field whose shape does not match.
        """
        joints = np.asarray(joints, dtype=float)
        if joints.ndim != 2 or joints.shape[1] != 2:
            raise ValueError(f'setpoint positions must have shape (N, 2), got {joints.shape}')
        for name, rates in (('velocities', velocities), ('accelerations', accelerations)):
            if rates is not None and len(rates) and np.shape(rates) != joints.shape:
                raise ValueError(f'setpoint {name} must have shape {joints.shape}, got '
                                 f'{np.shape(rates)}')
        if len(times) != len(joints):
            raise ValueError(f'setpoint times must have {len(joints)} values, got {len(times)}')
        dense = interpolate_knots(times, joints, velocities, accelerations)
        if new_motion:
            self._joints = np.zeros((0, 2))
        elif len(self._joints) and len(dense) and \
                np.abs(dense[0] - self._joints[-1]).max() <= SHARED_KNOT_TOLERANCE:
            dense = dense[1:]
        self._joints = np.vstack([self._joints, dense])[-self.max_samples:]
        self.version += 1

    def clear(self) -> None:
        """Drop the path."""
        self._joints = np.zeros((0, 2))
        self.version += 1

    def _computed(self):
        if self._cache is None or self._cache[0] != self.version:
            joints = self._joints[decimate(len(self._joints), self.display_points)]
            points = tool_path(self.machine.geometry, joints)
            colours = lambda_colours(self.machine.geometry, points, self.machine.lambda_min,
                                     self.machine.lambda_max)
            self._cache = (self.version, points, colours)
        return self._cache

    def points(self) -> np.ndarray:
        """Tool points (M, 2) drawn, base frame (m), M <= display_points."""
        return self._computed()[1]

    def colours(self) -> np.ndarray:
        """RGBA (M, 4) of :meth:`points`, by lambda."""
        return self._computed()[2]
