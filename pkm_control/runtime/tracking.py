"""How well the command follows: following error, lag, deviation, contour error.

No ROS.  :class:`CommandHistory` keeps the recent commands so that a
measurement is compared with the command at its own stamp;
:class:`TrackingMetrics` holds the figures ``trajectory_status`` reports:

- following error (m): measured joint position minus the command at the
  measurement's time, per joint (``following_errors``) and the worst joint;
- tracking lag (s): how far the command is behind the playback clock tau
  (the setpoint time whose position best matches the command; 0 in exact
  playback);
- tracking deviation (m, Cartesian): the tool where the command puts it
  against where the setpoint puts it at the same time;
- contour error (m, Cartesian): the tool against the matched setpoint
  point, i.e. off the path rather than late on it.

The tool point is the direct kinematics of (rho1, rho2) and, with a Z
slide, the z joint itself (its kinematics is the identity).
"""

from __future__ import annotations

import collections
import math

from pkm_control.kinematics import direct_kinematics_point

__all__ = ['CommandHistory', 'TrackingMetrics', 'HISTORY_LENGTH', 'STAMP_FUTURE_TOLERANCE',
           'MATCH_RESOLUTION', 'tool_point']

# Command history kept for following-error look-ups (cycles).
HISTORY_LENGTH = 1024
# A feedback stamp within this many seconds in the future counts as now
# (clock granularity between processes).
STAMP_FUTURE_TOLERANCE = 0.005
# Positions closer than this (m, a fine linear encoder's resolution) count
# as the same when matching the command to the setpoint for the lag.
MATCH_RESOLUTION = 1e-7


class CommandHistory:
    """The commanded positions of the last HISTORY_LENGTH cycles, by cycle index."""

    def __init__(self, length: int = HISTORY_LENGTH):
        self._positions = collections.deque(maxlen=length)
        self._first = 0  # cycle index of the oldest entry

    def restart(self, next_cycle: int) -> None:
        """Forget the history; the next entry is for cycle ``next_cycle``.

        Called when the command jumped, or stamps no longer map onto cycles.
        """
        self._positions.clear()
        self._first = next_cycle

    def append(self, position) -> None:
        """The command (m per joint) of the next cycle."""
        positions = self._positions
        if len(positions) == positions.maxlen:
            self._first += 1
        positions.append(tuple(position))

    def at(self, when: float, now: float, clock, velocity):
        """Commanded positions at follower time ``when`` (s), or None if there is none.

        None before the first command, and for a stamp more than a period
        beyond the newest command (this loop stalled: no command for it yet).

        Interpolated linearly between the two cycles around ``when``: the
        axes sample on their own clock, and the nearest cycle alone would be
        up to half a period off, i.e. v dt / 2 of false following error.

        :param clock: The :class:`~pkm_control.runtime.clock.ControlClock`.
        :param velocity: The newest command's velocity (m/s per joint).
        """
        history = self._positions
        if not history:
            return None
        dt = clock.period
        if not (now - history.maxlen * dt <= when <= now + STAMP_FUTURE_TOLERANCE):
            when = now  # a stamp on another clock: compare with the newest command
        index = (when - clock.origin) / dt - self._first
        last = len(history) - 1
        if index <= 0.0:
            return history[0]
        if index >= last:
            # The axes sampled after the newest command (their clock runs
            # ahead of this loop's phase by up to a period): it, moved on
            # at its velocity, as the drives interpolate it.  Further ahead
            # this loop stalled: the drives moved on their own way (held or
            # extrapolated the command, as configured there), and no command
            # was computed for that stamp yet, so there is nothing to compare.
            ahead = (index - last) * dt
            if ahead > dt + STAMP_FUTURE_TOLERANCE:
                return None
            return tuple(p + v * ahead for p, v in zip(history[last], velocity))
        i = int(index)
        fraction = index - i
        return tuple(a + fraction * (b - a) for a, b in zip(history[i], history[i + 1]))


class TrackingMetrics:
    """The tracking figures of the current setpoint (and their maxima).

    :param geometry: kinematics.Geometry for the Cartesian figures, or None
        (they are then NaN).
    """

    def __init__(self, geometry=None):
        self.geometry = geometry
        self.following_error = 0.0        # m, the worst joint
        self.following_error_max = 0.0
        self.following_errors = ()        # m, signed, per joint (measured - command)
        self.following_errors_max = ()    # m, |.| per joint, over the setpoint
        self.tracking_lag = 0.0           # s
        self.tracking_lag_max = 0.0
        self.tracking_deviation = 0.0     # m, Cartesian
        self.tracking_deviation_max = 0.0
        self.contour_error = 0.0          # m, Cartesian
        self.contour_error_max = 0.0
        self.progress = 0.0               # 0..1 of the setpoint
        self.progress_time = 0.0          # path time the command has reached (s)

    def start(self) -> None:
        """A new setpoint: progress and the maxima start again."""
        self.progress_time = 0.0
        self.progress = 0.0
        self.tracking_lag_max = self.tracking_deviation_max = self.contour_error_max = 0.0
        self.following_error_max = self.following_error
        self.following_errors_max = tuple(abs(e) for e in self.following_errors)

    def finish(self) -> None:
        """The setpoint is done: all of it covered, nothing behind."""
        self.progress = 1.0
        self.tracking_lag = self.tracking_deviation = self.contour_error = 0.0

    def follow(self, measured, command, config) -> str:
        """Record the following error of a measurement against the command.

        :param measured: Measured positions (m) per joint.
        :param command: Commanded positions (m) at the measurement's time.
        :param config: The FollowerConfig (max_following_error, joint names).
        :return: '' or, when the error exceeds max_following_error, why
            (the worst joint and its signed error).
        """
        # Plain loops: this runs for every feedback sample (1 kHz).
        errors = [m - c for m, c in zip(measured, command)]
        peaks = list(self.following_errors_max) or [0.0] * len(errors)
        j, largest = 0, -1.0
        for k, error in enumerate(errors):
            size = abs(error)
            if size > largest:  # the first joint on ties
                j, largest = k, size
            if size > peaks[k]:
                peaks[k] = size
        self.following_errors = tuple(errors)
        self.following_errors_max = tuple(peaks)
        signed = errors[j]
        self.following_error = largest
        if self.following_error > self.following_error_max:
            self.following_error_max = self.following_error
        limit = config.max_following_error
        if self.following_error <= limit:
            return ''
        return (f'following error of {config.joint_names[j]} {signed:+.6f} m exceeds '
                f'max_following_error {limit} m')

    def measure(self, setpoint, tau: float, command, dt: float) -> None:
        """Tracking lag, progress and the Cartesian deviations at setpoint time ``tau``.

        :param setpoint: The :class:`~pkm_control.runtime.setpoint.SetpointTrajectory`.
        :param tau: Setpoint time (s) the command is for (the playback clock,
            which the feed scale advances).
        :param command: Commanded positions (m) per joint.
        :param dt: Control period (s): how far the match may advance per cycle.
        """
        elapsed = min(tau, setpoint.duration)
        # Progress: the setpoint time whose position best matches the
        # command, never going back; Gauss-Newton from the previous match one
        # cycle on and, if that did not advance (a crawling or stationary
        # stretch gives no gradient), also from "on time", keeping the later
        # one on ties (offsets below MATCH_RESOLUTION would read as large
        # lags where the setpoint crawls).
        low, high = self.progress_time, max(elapsed, 0.0)
        sigma, matched = _match(setpoint, command, min(low + dt, high), low, high)
        if sigma < min(low + 0.5 * dt, high):
            best = math.dist(command, matched)
            candidate, position = _match(setpoint, command, high, low, high)
            distance = math.dist(command, position)
            if distance <= best + MATCH_RESOLUTION:
                sigma, matched = candidate, position
        self.progress_time = sigma
        duration = setpoint.duration
        self.progress = sigma / duration if duration > 0.0 else 1.0
        self.tracking_lag = max(elapsed - sigma, 0.0) if elapsed >= 0.0 else 0.0
        self.tracking_lag_max = max(self.tracking_lag_max, self.tracking_lag)
        geometry = self.geometry
        if geometry is None:
            self.tracking_deviation = self.contour_error = math.nan
            return
        now_pos, _, _ = setpoint.sample(max(elapsed, 0.0))
        tool = tool_point(geometry, command)
        self.tracking_deviation = math.dist(tool, tool_point(geometry, now_pos))
        self.contour_error = math.dist(tool, tool_point(geometry, matched))
        self.tracking_deviation_max = max(self.tracking_deviation_max, self.tracking_deviation)
        self.contour_error_max = max(self.contour_error_max, self.contour_error)


def tool_point(geometry, joints) -> tuple:
    """The tool point (m) of joint positions: DK of (rho1, rho2), then z (identity) if given.

    (x, y) for two joints, (x, y, z) for three.
    """
    x, y = direct_kinematics_point(geometry, joints[0], joints[1])[:2]
    return (x, y) if len(joints) == 2 else (x, y, joints[2])


def _match(setpoint, command, sigma, low, high):
    """Gauss-Newton for the setpoint time in [low, high] nearest ``command`` (joint space)."""
    for _ in range(3):
        position, velocity, _ = setpoint.sample(sigma)
        speed_sq = sum(v * v for v in velocity)
        if speed_sq < 1e-18:
            return sigma, position
        step = sum((c - p) * v for c, p, v in zip(command, position, velocity)) / speed_sq
        previous, sigma = sigma, min(max(sigma + step, low), high)
        if abs(sigma - previous) < 1e-7:  # s: converged (or clamped)
            break
    position, _, _ = setpoint.sample(sigma)
    return sigma, position
