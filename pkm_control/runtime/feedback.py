"""Measured joint states in: checked, matched by name, and the watchdog (no ROS).

:class:`FeedbackMonitor` accepts a joint_states sample (refusing wrong
lengths, unknown names, non-finite values and stamps that do not advance)
and counts how long this process has run since the last fresh one: the
feedback watchdog.
"""

from __future__ import annotations

import math
from typing import Optional, Sequence

from pkm_control.outcome import OK, CommonCode, Outcome
from pkm_control.runtime.codes import FollowerCode

__all__ = ['FeedbackMonitor', 'range_verdict', 'WATCHDOG_MAX_GAP']

# Most time (s) one tick adds to the feedback watchdog's wait: a longer gap
# between ticks is a stall of this process, not silence of the axes.
WATCHDOG_MAX_GAP = 0.02


class FeedbackMonitor:
    """The newest measured state and how old it is.

    :param joint_names: The joint names (2 or 3), in internal order.
    """

    def __init__(self, joint_names: Sequence[str]):
        self.joint_names = tuple(joint_names)
        self.measured = None  # (positions (m), velocities (m/s)) per joint, last fresh sample
        self.time = None      # its receipt time (s)
        self.wait = 0.0       # s this process ran since then (the watchdog)
        self.stamp = None     # its measurement time (s), if stamped
        self.count = 0

    def accept(self, now: float, names: Sequence[str], positions: Sequence[float],
               velocities: Sequence[float] = (), stamp: Optional[float] = None) -> Outcome:
        """Take a sample (matched by name) as the newest state, or refuse it.

        :param now: Receipt time (s).
        :param stamp: Measurement time (s, follower clock), or None.
        :return: OK, or WRONG_LENGTH, JOINT_NAMES, NON_FINITE, STALE (a stamp
            that does not advance: frozen feedback).
        """
        names = list(names)
        if len(positions) != len(names) or len(velocities) not in (0, len(names)):
            return Outcome(CommonCode.WRONG_LENGTH, f'{len(names)} names, {len(positions)} '
                                                    f'positions, {len(velocities)} velocities')
        try:
            index = [names.index(name) for name in self.joint_names]
        except ValueError:
            return Outcome(FollowerCode.JOINT_NAMES, f'joint_states must name '
                                                     f'{list(self.joint_names)}, got {names}')
        pos = tuple(float(positions[i]) for i in index)
        vel = (tuple(float(velocities[i]) for i in index) if len(velocities)
               else (0.0,) * len(index))
        if not all(math.isfinite(x) for x in pos + vel):
            return Outcome(CommonCode.NON_FINITE,
                           f'joint_states has NaN or infinite values {pos} {vel}')
        if stamp is not None and self.stamp is not None and stamp <= self.stamp:
            return Outcome(FollowerCode.STALE, f'stamp {stamp!r} s does not advance')
        self.stamp = stamp
        self.measured = (pos, vel)
        self.time = now
        self.wait = 0.0
        self.count += 1
        return OK

    def age(self, now: float) -> float:
        """Seconds since the last fresh sample (inf if none)."""
        return math.inf if self.time is None else now - self.time

    def fresh(self, now: float, timeout: float) -> bool:
        """True if the last fresh sample is at most ``timeout`` (s) old."""
        return self.age(now) <= timeout

    def timed_out(self, previous_tick: Optional[float], now: float, timeout: float) -> bool:
        """Count the time since the previous control tick; True once it exceeds ``timeout``.

        Only time during which this process ran counts: after a stall of our
        own (often the whole machine's, the axes' process stalled too) the
        feedback may be queued unread, so a late tick adds at most
        WATCHDOG_MAX_GAP.  Counted from the sample's receipt when it came
        since the previous tick, so that the wait is not counted from before it.

        :param previous_tick: The previous tick's time (s), or None (the first).
        """
        if previous_tick is not None:
            since = previous_tick if self.time is None else max(previous_tick, self.time)
            self.wait += min(max(now - since, 0.0), WATCHDOG_MAX_GAP)
        return self.wait > timeout

    def silence(self, now: float, config) -> str:
        """The reason of a FEEDBACK_TIMEOUT: how long, against ``config.feedback_timeout``."""
        return (f'no fresh joint_states for {self.age(now):.3f} s '
                f'(feedback_timeout {config.feedback_timeout} s)')


def range_verdict(config, positions) -> Outcome:
    """OK if measured ``positions`` (m) are inside their range give or take the tolerance.

    [0, Drho] for a slider, z_range for the Z slide.
    """
    tol = config.joint_range_tolerance
    for j, (value, (low, high)) in enumerate(zip(positions, config.bounds)):
        if not low - tol <= value <= high + tol:
            what = 'z_range' if j == 2 else 'the joint range'
            return Outcome(CommonCode.OUTSIDE_JOINT_RANGE,
                           f'measured {config.joint_names[j]} = {value:.6g} m is outside '
                           f'{what} [{low:.6g}, {high:.6g}] m (tolerance {tol:g} m)')
    return OK
