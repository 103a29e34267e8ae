"""Certified setpoints cut into windows: bounded slices published one after another.

Plain numpy, no ROS.  The guard certifies a whole motion
(:class:`~pkm_control.planning.verdict.JointSamples`); ik_node then
publishes it as consecutive windows that the trajectory node appends to the
running motion.  Two neighbouring windows share their boundary knot (the
last knot of one is the first of the next, with the same time, positions,
velocities and accelerations), so that the continuation starts exactly
where what was received ends.  Times stay the motion's path time (s from
its start): a window's first time is where it continues the motion, 0 for
the first.

A boundary is never a knot at rest (all velocities and accelerations 0)
except the motion's end: a window ending at rest ends the motion for the
follower, so a stop inside the motion (an exact-stop corner) must lie
inside a window.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from pkm_control.interpolation import quintic_coefficients, quintic_evaluate
from pkm_control.planning.verdict import JointSamples

__all__ = ['Windows', 'cut_windows', 'refine', 'MIN_WINDOW_KNOTS']

# A window needs two knots; three let a boundary step back over a single
# rest knot and stay within the knot bound.
MIN_WINDOW_KNOTS = 3


@dataclasses.dataclass(frozen=True)
class Windows:
    """A motion cut into windows.

    :param samples: The whole certified motion, N knots.
    :param bounds: Knot indices of the boundaries, (M + 1,), strictly
        increasing from 0 to N - 1: window k is knots bounds[k] ..
        bounds[k + 1], both included.
    """

    samples: JointSamples
    bounds: np.ndarray

    def __len__(self) -> int:
        """The number of windows M."""
        return len(self.bounds) - 1

    def window(self, k: int, through: int = None) -> JointSamples:
        """Window ``k`` (0 <= k < M), or windows ``k`` to ``through`` as one; path time (s)."""
        through = k if through is None else through
        first, last = int(self.bounds[k]), int(self.bounds[through + 1]) + 1
        s = self.samples
        return JointSamples(s.times[first:last], s.positions[first:last],
                            s.velocities[first:last], s.accelerations[first:last],
                            s.tool_points[first:last], s.segments[first:last])

    def start_time(self, k: int) -> float:
        """Path time (s) where window ``k`` starts."""
        return float(self.samples.times[self.bounds[k]])

    def end_time(self, k: int) -> float:
        """Path time (s) where window ``k`` ends."""
        return float(self.samples.times[self.bounds[k + 1]])


def cut_windows(samples: JointSamples, window_duration: float,
                window_max_knots: int) -> Windows:
    """Cut a certified motion into windows of about ``window_duration`` of path time.

    Each window ends at the last knot within ``window_duration`` (s) of its
    start and within ``window_max_knots`` knots; if that knot is at rest,
    at the next moving knot when that stays within the knot bound, else at
    the moving knot before it, else (a run of rest knots longer than the
    bound, which the guard's setpoints do not have) at the next moving
    knot.  A window has at least two knots; a motion shorter than
    ``window_duration`` is one window.  Setup is vectorised over the knots,
    then each window costs one binary search.

    :param samples: The whole motion, times strictly increasing from 0.
    :param window_duration: Path time per window (s), > 0.
    :param window_max_knots: Most knots per window, >= MIN_WINDOW_KNOTS.
    :return: The :class:`Windows`.
    :raises ValueError: if a bound is out of its range.
    """
    if not window_duration > 0.0:
        raise ValueError(f'window_duration must be > 0 s, got {window_duration!r}')
    if window_max_knots < MIN_WINDOW_KNOTS:
        raise ValueError(f'window_max_knots must be >= {MIN_WINDOW_KNOTS}, got '
                         f'{window_max_knots!r}')
    times = samples.times
    last = len(times) - 1
    moving = ((samples.velocities != 0.0) | (samples.accelerations != 0.0)).any(axis=1)
    moving[last] = True  # the end may be a boundary, at rest or not
    index = np.arange(last + 1)
    # The first moving knot at or after i, and the last at or before i.
    next_moving = np.minimum.accumulate(np.where(moving, index, last)[::-1])[::-1]
    previous_moving = np.maximum.accumulate(np.where(moving, index, -1))
    bounds = [0]
    start = 0
    while start < last:
        end = int(np.searchsorted(times, times[start] + window_duration, side='right')) - 1
        end = max(start + 1, min(end, start + window_max_knots - 1, last))
        if not moving[end]:
            after, before = int(next_moving[end]), int(previous_moving[end])
            end = (after if after - start < window_max_knots or before <= start
                   else before)
        bounds.append(end)
        start = end
    return Windows(samples, np.asarray(bounds, dtype=np.int64))


def refine(samples: JointSamples, max_step: float, to_tool) -> JointSamples:
    """The same motion with knots at most about ``max_step`` (s) apart, to cut short windows.

    Each knot interval longer than ``max_step`` is split into equal pieces
    at interior knots carrying the quintic Hermite's own position,
    velocity and acceleration there.  A quintic is fixed by p, v, a at both
    ends of an interval, so each piece is the same polynomial: the curve
    played, and what the guard certified of it, do not change.  The new
    knots' times are whole nanoseconds (as time_from_start carries them),
    and the segment is evaluated at exactly that time.

    :param samples: The certified motion (quintic knots).
    :param max_step: Longest knot interval wanted (s), > 0 (well above
        the nanosecond rounding).
    :param to_tool: Tool points in {w} (m), (M, 2) or (M, 3) with the Z
        slide, of joint positions (M, n) (m), for the new knots' ``tool_points``.
    :return: The refined :class:`JointSamples` (the same object if no
        interval is longer than ``max_step``).
    """
    if not max_step > 0.0:
        raise ValueError(f'max_step must be > 0 s, got {max_step!r}')
    times = samples.times
    dt = np.diff(times)
    pieces = np.ceil(dt / max_step - 1e-9).astype(np.int64)
    if not (pieces > 1).any():
        return samples
    interval = np.repeat(np.arange(len(dt)), np.maximum(pieces - 1, 0))
    # k = 1 .. pieces - 1 within each split interval.
    starts = np.cumsum(np.maximum(pieces - 1, 0)) - np.maximum(pieces - 1, 0)
    k = np.arange(len(interval)) - starts[interval] + 1
    t = np.round((times[interval] + dt[interval] * k / pieces[interval]) * 1e9) * 1e-9
    h = dt[interval][:, None]
    p, v, a = samples.positions, samples.velocities, samples.accelerations
    c = quintic_coefficients(h, p[interval], p[interval + 1], v[interval], v[interval + 1],
                             a[interval], a[interval + 1])
    q, dq, ddq, _ = quintic_evaluate(c, h, ((t - times[interval]) / dt[interval])[:, None])
    order = np.argsort(np.concatenate([times, t]), kind='stable')

    def merged(old, new):
        return np.concatenate([old, new])[order]
    return JointSamples(merged(times, t), merged(p, q), merged(v, dq), merged(a, ddq),
                        merged(samples.tool_points, np.asarray(to_tool(q), dtype=float)),
                        merged(samples.segments, samples.segments[interval + 1]))
