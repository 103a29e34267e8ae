"""In position: the axes settled at the final command after a motion (no ROS).

:class:`InPosition` is fed once per control tick by the follower with
the tick's commands, whether the command is at rest at the end of a motion
(idle or holding, the stream holding its last position) and the newest
measured state with its measurement time.  Once the commands have come to
rest it watches the measured sliders: the motion is *in position* when
every slider is within ``in_position_window`` (m) of its final command and
moves slower than ``in_position_speed`` (m/s).  ``settle_time`` is the
time from the first command at rest (its cycle's time, the stamp of that
joint_commands sample) to the measurement time of the sample found in
position (its joint_states stamp), 0 if that sample is older.  If the
axes are not in position ``settle_timeout`` (s, command time) after the
end, the check returns a SETTLE_TIMEOUT fault for the follower to apply.

In position is latched until the command moves again: once settled, a
slider drifting out of the window again is the following-error check's
business (``max_following_error``), and a signal flickering at the border
of the window (encoder counts, noise) would only flood ``trajectory_status``.
Times are follower time (s, monotonic, any origin).
"""

from __future__ import annotations

import math
from typing import Optional, Tuple

from pkm_control.outcome import Outcome
from pkm_control.runtime.codes import FollowerCode

__all__ = ['InPosition']


class InPosition:
    """Whether the last motion is in position, and how long it took (see module doc)."""

    def __init__(self):
        self.in_position = False
        # Per joint, settled in its window (the same test, per joint; all True
        # is in_position); () until the commands first rest with a measurement.
        self.joints: Tuple[bool, ...] = ()
        self.settle_time = math.nan  # s from the end of the commands to in position
        self.ended_at: Optional[float] = None  # time of the first command at rest (s)

    def update(self, commands, resting: bool, measured, measured_at: Optional[float],
               config) -> Tuple[bool, Optional[Outcome]]:
        """One control tick's look at the axes.

        :param commands: The tick's commands
            (:class:`~pkm_control.runtime.cycles.Command`, oldest first, at least one).
        :param resting: True when the commands have ended: the command holds
            its final position (idle or holding after ~/stop); False while it
            moves, pauses, stops or is in fault (not in position, no timeout).
        :param measured: (positions (m), velocities (m/s)) per joint: the newest
            measured state, or None.
        :param measured_at: Its measurement time (s, follower clock; the
            receipt time for unstamped feedback).
        :param config: The FollowerConfig (``in_position_window``,
            ``in_position_speed``, ``settle_timeout``, ``joint_names``).
        :return: (changed, fault): whether ``in_position`` changed, and None
            or the SETTLE_TIMEOUT fault.
        """
        if not resting:
            changed = self.in_position
            self.in_position = False
            self.joints = ()
            self.ended_at = None
            self.settle_time = math.nan
            return changed, None
        final = commands[-1]
        if self.ended_at is None:
            # A late tick ran several cycles: the first of them at rest.
            self.ended_at = next((c.time for c in commands if c.position == final.position
                                  and not any(c.velocity) and not any(c.acceleration)),
                                 final.time)
        if self.in_position or measured is None:
            return False, None
        self.joints = _settled(final.position, measured, config)
        worst = _worst(final.position, measured, config)
        if worst is None:
            self.in_position = True
            self.settle_time = max(measured_at - self.ended_at, 0.0)
            return True, None
        waited = final.time - self.ended_at
        if waited <= config.settle_timeout:
            return False, None
        # The follower faults (not resting): a reset starts the wait afresh.
        self.ended_at = None
        return False, Outcome(FollowerCode.SETTLE_TIMEOUT,
                              f'{worst} {waited:.3g} s after the commands ended '
                              f'(settle_timeout {config.settle_timeout:g} s)')


def _settled(command, measured, config) -> Tuple[bool, ...]:
    """Per joint: within its in_position_window of ``command``, slower than in_position_speed."""
    positions, velocities = measured
    return tuple(abs(p - c) <= w and abs(v) <= config.in_position_speed
                 for p, c, v, w in zip(positions, command, velocities,
                                       config.in_position_window))


def _worst(command, measured, config) -> Optional[str]:
    """What keeps the axes out of position (the joint furthest out, by its bound), or None."""
    positions, velocities = measured
    worst, excess = None, 1.0
    for j, name in enumerate(config.joint_names):
        window = config.in_position_window[j]
        distance = abs(positions[j] - command[j])
        if distance / window > excess:
            excess = distance / window
            worst = (f'{name} is {distance:.3g} m from its final command {command[j]:.6g} m '
                     f'(in_position_window {window:g} m)')
        speed = abs(velocities[j])
        if speed / config.in_position_speed > excess:
            excess = speed / config.in_position_speed
            worst = (f'{name} still moves at {speed:.3g} m/s (in_position_speed '
                     f'{config.in_position_speed:g} m/s)')
    return worst
