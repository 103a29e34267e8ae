"""Whether a motion ik_node published is still running (plain Python, no ROS).

ik_node answers BUSY, and refuses parameter changes, while a motion it
published runs: until its planned end, and for as long after as
``trajectory_status`` says moving, paused (a feed hold) or stopping
(:data:`pkm_control.contract.BUSY_STATES`); a state that ends a motion
(holding, fault: :data:`~pkm_control.contract.ENDING_STATES`), or idle
after moving, ends it earlier.
"""

from __future__ import annotations

import dataclasses
import math
import time

from pkm_control.contract import BUSY_STATES, ENDING_STATES, TrajectoryState

__all__ = ['STATUS_FRESH', 'MotionWatch']

# After the planned end, a motion still counts as running for as long as
# trajectory_status (fresher than this, s) says moving, paused or stopping.
STATUS_FRESH = 1.0


@dataclasses.dataclass
class _Motion:
    end: float                 # planned end (monotonic s)
    seen_moving: bool = False  # trajectory_status said moving, paused or stopping since


class MotionWatch:
    """The running motion, if any, and the trajectory node's latest state.

    :param clock: Monotonic time (s).
    """

    def __init__(self, clock=time.monotonic):
        self._clock = clock
        self._motion = None
        self.state = ''                 # the latest trajectory_status state ('' if none)
        self.state_received = -math.inf  # when it came (monotonic s)

    def started(self, duration: float) -> None:
        """A motion of ``duration`` (s) was published now."""
        self._motion = _Motion(self._clock() + duration)

    def on_state(self, state: str) -> None:
        """``trajectory_status`` reported ``state`` (a TrajectoryState value)."""
        self.state, self.state_received = state, self._clock()
        if self._motion is None:
            return
        if state in BUSY_STATES:
            self._motion.seen_moving = True
        elif state in ENDING_STATES or (state == TrajectoryState.IDLE
                                        and self._motion.seen_moving):
            self._motion = None

    def busy(self) -> bool:
        """True while the motion runs (see the module docstring)."""
        if self._motion is None:
            return False
        now = self._clock()
        if now < self._motion.end:
            return True
        if self.state in BUSY_STATES and now - self.state_received < STATUS_FRESH:
            return True
        self._motion = None
        return False

    def reason(self) -> str:
        """Why a request is refused while busy, in words."""
        remaining = max(0.0, self._motion.end - self._clock()) if self._motion else 0.0
        return (f'a motion is running (planned end in {remaining:.3f} s, trajectory_status '
                f'{self.state or "unknown"}); wait for it or stop it')
