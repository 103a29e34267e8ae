"""The drives' command: what was commanded, for when, and what the reference is now.

A command is a position and a velocity per slider.  A position beyond an
end stop is clamped to [0, Drho] (flagged and counted), and a velocity into
a stop is dropped.  Between commands the reference r is held (zero-order
hold), or, with ``command_extrapolation`` = h > 0 (s), moved on at the
command's velocity for at most h after the time t_k the command is for (its
stamp; the time it took effect if it has none),
r(t) = r_k + v_k min(t - t_k, h): the linear interpolation a drive in
cyclic synchronous mode does between its controller's setpoints, so that a
controller cycle that comes late costs no following error, and a command
that took effect after its time (queued behind a stall of the simulator)
is where it says the slider should be.  A command older than
``command_timeout`` (s, model time) is stale: the velocity feed-forward is
dropped and the drive settles on the (extrapolated) commanded position.
Before the first command the reference is the start position.
"""

from __future__ import annotations

import math
from typing import Optional, Sequence, Tuple

from pkm_control.contract import DriveCommandState
from pkm_control.outcome import OK, CommonCode, Outcome
from pkm_control.runtime.drives.codes import DriveCode
from pkm_control.runtime.drives.config import END_STOP_TOLERANCE, DriveConfig

__all__ = ['match_joint_command', 'CommandReference']


def match_joint_command(joint_names: Sequence[str], names: Sequence[str],
                        positions: Sequence[float], velocities: Sequence[float]):
    """Pick this machine's joints out of a JointState-like command, by name.

    :param joint_names: The joint names (2 or 3), in model order.
    :param names: The message's names.
    :param positions: The message's positions (m), one per name.
    :param velocities: The message's velocities (m/s), one per name, or empty
        (no feed-forward).
    :return: (outcome, positions, velocities) in model order; the lists are
        None unless the outcome is OK.  Codes: WRONG_LENGTH, DUPLICATE_JOINT,
        MISSING_JOINT.
    """
    if len(positions) != len(names):
        return (Outcome(CommonCode.WRONG_LENGTH, f'position has {len(positions)} values for '
                                                 f'{len(names)} names'), None, None)
    if len(velocities) not in (0, len(names)):
        return (Outcome(CommonCode.WRONG_LENGTH, f'velocity has {len(velocities)} values for '
                                                 f'{len(names)} names (0 or one per name)'),
                None, None)
    if len(set(names)) != len(names):
        return (Outcome(DriveCode.DUPLICATE_JOINT, f'names repeat a joint: {list(names)!r}'),
                None, None)
    index = {name: i for i, name in enumerate(names)}
    missing = [name for name in joint_names if name not in index]
    if missing:
        return (Outcome(DriveCode.MISSING_JOINT, f'no command for joint {", ".join(missing)} '
                                                 f'(names {list(names)!r})'), None, None)
    pos = [float(positions[index[name]]) for name in joint_names]
    vel = ([float(velocities[index[name]]) for name in joint_names] if velocities
           else [0.0] * len(joint_names))
    return OK, pos, vel


class CommandReference:
    """The latest command of every joint, its timing, and the counts of what came in.

    :param config: The drives' configuration (strokes, timeout, extrapolation).
    :param start: Start positions (m), inside the end stops: the reference
        before the first command.
    """

    def __init__(self, config: DriveConfig, start: Sequence[float]):
        self.bounds = config.bounds      # per joint, its end stops (m)
        self.count = len(self.bounds)
        self.timeout = config.command_timeout        # s
        self.extrapolation = config.command_extrapolation  # s
        self.position = list(start)      # clamped commanded positions (m)
        self.velocity = [0.0] * self.count  # commanded velocities (m/s)
        self.command_time = None         # model time (s) the last command took effect
        self.reference_time = None       # model time (s) the last command is for (t_k)
        self.received = 0
        self.rejected = 0
        self.last_rejection = ''         # 'CODE: reason' of the last refused command
        self.last_rejection_code = ''
        self.clear_latches()

    def clear_latches(self) -> None:
        """Forget the clamp flags and counts (a fault reset)."""
        self.clamped = [False] * self.count  # the latest command was beyond a stop, per joint
        self.limit_hits = [0] * self.count   # commands beyond a stop, per joint

    def take(self, positions: Sequence[float], velocities: Sequence[float], time: float,
             stamp: Optional[float]) -> Outcome:
        """Take a command that takes effect at model time ``time`` (s).

        :param stamp: Model time (s) the command is for; None, in the future,
            or older than the timeout (another clock) means ``time``.
        :return: OK, or WRONG_LENGTH / NON_FINITE with the reason; a refused
            command changes nothing but the rejection count.
        """
        positions, velocities = list(positions), list(velocities)
        n = self.count
        if len(positions) != n or len(velocities) != n:
            return self.reject(Outcome(
                CommonCode.WRONG_LENGTH, f'need {n} positions and {n} velocities, got '
                                         f'{len(positions)} and {len(velocities)}'))
        try:
            values = [float(v) for v in positions + velocities]
        except (TypeError, ValueError):
            return self.reject(Outcome(CommonCode.NON_FINITE, 'command values must be numbers'))
        if not all(math.isfinite(v) for v in values):
            return self.reject(Outcome(
                CommonCode.NON_FINITE, f'command values must be finite, got positions '
                                       f'{positions!r}, velocities {velocities!r}'))
        for i, (low, high) in enumerate(self.bounds):
            position, velocity = values[i], values[n + i]
            beyond = position < low - END_STOP_TOLERANCE or position > high + END_STOP_TOLERANCE
            self.clamped[i] = beyond
            if beyond:
                self.limit_hits[i] += 1
            clamped = min(max(position, low), high)
            # Feed-forward into a stop makes no sense: the reference is pinned there.
            if (clamped == low and velocity < 0.0) or (clamped == high and velocity > 0.0):
                velocity = 0.0
            self.position[i] = clamped
            self.velocity[i] = velocity
        self.command_time = time
        if stamp is None or not time - self.timeout <= stamp <= time:
            stamp = time
        self.reference_time = stamp
        self.received += 1
        return OK

    def hold(self, positions: Sequence[float]) -> None:
        """Hold ``positions`` (m, inside the stops) from now on: where homing left the joints."""
        self.position = [float(v) for v in positions]
        self.velocity = [0.0] * self.count
        self.clamped = [False] * self.count

    def reject(self, outcome: Outcome) -> Outcome:
        """Count a refused command and remember why; returns ``outcome``."""
        self.rejected += 1
        self.last_rejection = f'{outcome.code}: {outcome.reason}'
        self.last_rejection_code = outcome.code
        return outcome

    def is_stale(self, time: float) -> bool:
        """True before the first command and once the last is older than the timeout."""
        return self.command_time is None or time - self.command_time > self.timeout

    def state(self, time: float) -> DriveCommandState:
        """NONE (no command yet), FRESH or STALE at model time ``time`` (s)."""
        if self.command_time is None:
            return DriveCommandState.NONE
        return DriveCommandState.STALE if self.is_stale(time) else DriveCommandState.FRESH

    def at(self, time: float) -> Tuple[tuple, tuple]:
        """The reference at model time ``time`` (s): (positions (m), velocities (m/s)) per joint.

        Extrapolated from the command's time within the horizon and kept
        inside the end stops; the velocities are 0 while the command is stale.
        """
        ahead = 0.0
        if self.extrapolation > 0.0 and self.reference_time is not None:
            ahead = min(time - self.reference_time, self.extrapolation)
        positions, velocities = tuple(self.position), tuple(self.velocity)
        if ahead > 0.0:
            positions = tuple(min(max(r + v * ahead, low), high) for r, v, (low, high)
                              in zip(positions, velocities, self.bounds))
        if self.is_stale(time):
            velocities = (0.0,) * self.count
        return positions, velocities
