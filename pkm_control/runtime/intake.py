"""Measured joint states in: the first one seeds the command, the rest are checked (no ROS).

:class:`FeedbackIntake` passes each sample to the
:class:`~pkm_control.runtime.feedback.FeedbackMonitor` (names, freshness,
stamps); the first accepted sample starts the command stream from the
measured state (:meth:`FeedbackIntake.seed`), every later one is compared
with the command at the sample's stamp (the following error).  Faults are
returned to the follower, whose state machine applies them.
"""

from __future__ import annotations

from typing import Optional

from pkm_control.outcome import OK, Outcome
from pkm_control.runtime.codes import FollowerCode
from pkm_control.runtime.feedback import FeedbackMonitor, range_verdict

__all__ = ['FeedbackIntake']


class FeedbackIntake:
    """The follower's feedback path (see module doc).

    :param joint_names: The joint names, internal order.
    :param parts: The follower's clock (ControlClock), stream
        (CommandStream), history (CommandHistory) and tracking
        (TrackingMetrics).
    """

    def __init__(self, joint_names, clock, stream, history, tracking):
        self.monitor = FeedbackMonitor(joint_names)
        self.clock, self.stream, self.history, self.tracking = clock, stream, history, tracking
        self.seeded = False  # the command has started from a measured state

    def take(self, now: float, names, positions, velocities, stamp: Optional[float],
             config):
        """One measured sample (see :meth:`TrajectoryFollower.feedback`).

        :param config: The FollowerConfig.
        :return: (verdict, fault): the sample's verdict (not OK: ignored), and
            None or the fault it reveals: the seed's (FEEDBACK_OUT_OF_RANGE,
            JOINT_RANGE) for the first sample, FOLLOWING_ERROR for later ones.
        """
        verdict = self.monitor.accept(now, names, positions, velocities, stamp)
        if not verdict.ok:
            return verdict, None
        position, velocity = self.monitor.measured
        if not self.seeded:
            verdict = self.seed(position, velocity, config)
            return OK, None if verdict.ok else verdict
        command = self.history.at(stamp if stamp is not None else now, now, self.clock,
                                  self.stream.velocity)
        if command is not None:
            excess = self.tracking.follow(position, command, config)
            if excess:
                return OK, Outcome(FollowerCode.FOLLOWING_ERROR, excess)
        return OK, None

    def seed(self, positions, velocities, config) -> Outcome:
        """Start commanding from a measured state (m, m/s); brake if it moves.

        :return: OK, or FEEDBACK_OUT_OF_RANGE / JOINT_RANGE when the axes are
            outside the range or cannot stop inside it.
        """
        self.stream.seed(positions, velocities, config.limits)
        # A jump of the command to where the axes are: old history is void.
        self.history.restart(self.clock.cycle + 1)
        self.seeded = True
        verdict = range_verdict(config, positions)
        if not verdict.ok:
            return Outcome(FollowerCode.FEEDBACK_OUT_OF_RANGE, verdict.reason)
        return self.stream.check_brake(config, *self.stream.state(), what='the measured state')
