"""Following an accepted path to its end, and the tool to rest.

After the guard's verdict, :class:`MotionWatch` feeds what the link
receives (tool points, lambda, trajectory_status) into the
:class:`~pkm_control.tools.send.report.RunRecord` and decides how the
motion ends: ``moving`` then ``idle`` is done; a fault, refused setpoints,
a stop, another accepted request or the time limit end it early, as a
:class:`~pkm_control.tools.send.codes.Failure`.  Once done, the final
position is read when the tool has come to rest
(:func:`~pkm_control.tools.send.report.rest_start`).
"""

from __future__ import annotations

import time
from typing import Optional

from pkm_control.contract import GuardKey, GuardVerdict, TrajectoryKey, TrajectoryState
from pkm_control.tools.send.codes import Failure, SendCode
from pkm_control.tools.send.report import (AT_REST_BAND, AT_REST_TIMEOUT, AT_REST_WINDOW,
                                           RunRecord, rest_start)

__all__ = ['MotionWatch']

# Spin period of the follow loop (s): progress and the deadline are checked this often.
SPIN_PERIOD = 0.05


class MotionWatch:
    """Follows one accepted path on the run's link.

    :param link: The run's :class:`~pkm_control.tools.send.session.Link`.
    :param out: Where to talk (:class:`~pkm_control.tools.send.progress.Output`).
    :param refused_before: trajectory_status ``setpoints_refused`` before the
        path was sent (None if unknown): a larger count means ours were refused.
    """

    def __init__(self, link, out, refused_before):
        self.link = link
        self.out = out
        self.refused_before = refused_before
        self._tool_seen = 0
        self._lambda_seen = 0
        self._status_seen = 0
        self._started = False

    def follow(self, record: RunRecord, verdict_index: int, sent_at: float,
               limit: float) -> Optional[Failure]:
        """Record the motion until it ends; None when the path ran to its end.

        :param verdict_index: Index of our verdict in ``link.verdicts``; a later
            accepted verdict replaced our path.
        :param sent_at: When the path was sent (s, monotonic): tool points
            from then on are the motion's.
        :param limit: Longest motion (s); after it the result is MOTION_TIMEOUT
            (the caller stops the motion).
        """
        link = self.link
        deadline = time.monotonic() + limit
        self._tool_seen = len(link.tool_points)
        for sample in link.tool_points:
            if sample.time >= sent_at:
                record.add_tool_point(*sample)
        self._status_seen = len(link.trajectory)
        self._lambda_seen = len(link.lambdas)
        self._started = False
        done, failure = False, None
        while not done and failure is None:
            link.executor.spin_once(timeout_sec=SPIN_PERIOD)
            self._take_streams(record)
            done, failure = self._take_statuses(record)
            # A later accepted request replaced our path, whatever our status said.
            replaced = self._replaced(verdict_index)
            if replaced is not None:
                done, failure = False, replaced
            self.out.progress(record)
            if not done and failure is None and time.monotonic() > deadline:
                failure = Failure.of(SendCode.MOTION_TIMEOUT, 'the path did not finish '
                                     f'within {limit:.1f} s; stopping')
        if failure is None:
            self._wait_for_rest(record)
            self.out.progress(record, force=True)
        elif record.finished_at is None and record.started_at is not None:
            record.finished_at = time.monotonic()
        return failure

    def _take_tool_points(self, record: RunRecord) -> None:
        link = self.link
        for sample in link.tool_points[self._tool_seen:]:
            record.add_tool_point(*sample)
        self._tool_seen = len(link.tool_points)

    def _take_streams(self, record: RunRecord) -> None:
        link = self.link
        self._take_tool_points(record)
        for sample in link.lambdas[self._lambda_seen:]:
            record.add_lambda(sample.lambda1, sample.lambda2)
        self._lambda_seen = len(link.lambdas)

    def _take_statuses(self, record: RunRecord):
        """(done, failure) from the trajectory statuses received since the last look."""
        statuses = self.link.trajectory[self._status_seen:]
        self._status_seen = len(self.link.trajectory)
        for status in statuses:
            values = status.values
            state = values.get(TrajectoryKey.STATE)
            if state == TrajectoryState.MOVING and not self._started:
                self._started = True
                record.started_at = status.time
            if self._started or state == TrajectoryState.FAULT:
                record.add_trajectory_status(values)
            refused = values.get(TrajectoryKey.SETPOINTS_REFUSED)
            if isinstance(refused, int) and isinstance(self.refused_before, int) \
                    and refused > self.refused_before:
                why = values.get(TrajectoryKey.LAST_REFUSAL, '') or '?'
                return False, Failure.of(SendCode.SETPOINTS_REFUSED,
                                         f'the trajectory node refused the setpoints: {why}')
            if state == TrajectoryState.FAULT:
                why = values.get(TrajectoryKey.LAST_FAULT, '') or '?'
                return False, Failure.of(SendCode.TRAJECTORY_FAULT, f'trajectory fault: {why}')
            if self._started and state == TrajectoryState.HOLDING:
                return False, Failure.of(SendCode.MOTION_STOPPED, 'the trajectory node stopped '
                                         'and holds before the end of the path (~/stop?)')
            if self._started and state == TrajectoryState.IDLE:
                record.finished_at = status.time
                return True, None
        return False, None

    def _replaced(self, verdict_index: int) -> Optional[Failure]:
        """A failure if a later request was accepted (it replaced our path)."""
        failure = None
        for verdict in self.link.verdicts[verdict_index + 1:]:
            if verdict.values.get(GuardKey.VERDICT) == GuardVerdict.ACCEPTED:
                failure = Failure.of(SendCode.REPLACED, 'another request was accepted '
                                     f'(sequence {verdict.values.get(GuardKey.SEQUENCE)}) and '
                                     'replaced this path')
        return failure

    def _wait_for_rest(self, record: RunRecord) -> None:
        """Spin until the tool is at rest (or AT_REST_TIMEOUT), then take the last points."""
        link = self.link
        fresh = len(link.tool_points)

        def rested_at():
            samples = link.tool_points[fresh:]
            times = [sample.time for sample in samples]
            begin = rest_start(times, [sample.point for sample in samples])
            return None if begin is None else times[begin]

        record.at_rest = link.spin_until(lambda: rested_at() is not None, AT_REST_TIMEOUT)
        rest = rested_at()
        if rest is not None:
            record.settling_time = max(rest - record.finished_at, 0.0)
        else:
            self.out.error(f'warning: the tool did not come to rest (within {AT_REST_BAND:g} m '
                           f'over {AT_REST_WINDOW:g} s) in {AT_REST_TIMEOUT:g} s after the '
                           'end of the path; the final position is the last one measured')
        self._take_tool_points(record)
