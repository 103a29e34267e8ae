"""Following an accepted path to its end, and the tool to rest.

After the guard's verdict, :class:`MotionWatch` feeds what the link
receives (tool points, lambda, trajectory_status) into the
:class:`~pkm_control.tools.send.report.RunRecord` and decides how the
motion ends: ``moving`` then ``idle`` is done; a fault, refused setpoints,
a stop, another accepted request or the time limit end it early, as a
:class:`~pkm_control.tools.send.codes.Failure`.  Once done, the final
position is read when trajectory_status says ``in_position`` (the node's
``settle_time`` is the summary's); a fault meanwhile (SETTLE_TIMEOUT: the
axes did not settle) is a TRAJECTORY_FAULT, and after IN_POSITION_TIMEOUT
the last position measured is taken with a warning.  A trajectory node
that does not report ``in_position`` gets the tool-point test of
:func:`~pkm_control.tools.send.report.rest_start` instead.
"""

from __future__ import annotations

import time
from typing import Optional

from pkm_control.contract import GuardKey, GuardVerdict, TrajectoryKey, TrajectoryState
from pkm_control.tools.exits import Interrupt
from pkm_control.tools.send.codes import Failure, SendCode
from pkm_control.tools.send.report import (AT_REST_BAND, AT_REST_TIMEOUT, AT_REST_WINDOW,
                                           RunRecord, rest_start)

__all__ = ['MotionWatch']

# Spin period of the follow loop (s): progress and the deadline are checked this often.
SPIN_PERIOD = 0.05
# Last resort after the end of the commands (s): the trajectory node's own
# settle_timeout (default 1 s) faults before this.
IN_POSITION_TIMEOUT = 5.0
# Longest wait for a tool point measured after in position (s): tool_state
# is the direct kinematics of joint_states, computed by another node.
FINAL_POINT_TIMEOUT = 0.5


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
        self._idle = None  # index in link.trajectory of the status that ended it (idle)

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
            Interrupt.raise_if_lost()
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
            if TrajectoryKey.IN_POSITION in link.trajectory[self._idle].values:
                failure = self._wait_in_position(record)
            else:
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
        first = self._status_seen
        statuses = self.link.trajectory[first:]
        self._status_seen = len(self.link.trajectory)
        for index, status in enumerate(statuses, first):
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
                self._idle = index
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

    def _wait_in_position(self, record: RunRecord) -> Optional[Failure]:
        """Spin until trajectory_status says in_position (or a fault), then take the last points.

        From the idle status on: with ideal drives it is in position already.
        """
        link = self.link
        start = self._idle
        found = []

        def settled():
            for status in link.trajectory[start + len(found):]:
                found.append(status)
                state = status.values.get(TrajectoryKey.STATE)
                if state == TrajectoryState.FAULT or \
                        status.values.get(TrajectoryKey.IN_POSITION) is True:
                    return True
            return False

        record.at_rest = link.spin_until(settled, IN_POSITION_TIMEOUT)
        if not record.at_rest:
            self.out.error(f'warning: trajectory_status was not in_position '
                           f'{IN_POSITION_TIMEOUT:g} s after the end of the path; the final '
                           'position is the last one measured')
            self._take_tool_points(record)
            return None
        last = found[-1]
        record.add_trajectory_status(last.values)
        if last.values.get(TrajectoryKey.STATE) == TrajectoryState.FAULT:
            record.at_rest = False
            why = last.values.get(TrajectoryKey.LAST_FAULT, '') or '?'
            return Failure.of(SendCode.TRAJECTORY_FAULT, f'trajectory fault: {why}')
        settle = last.values.get(TrajectoryKey.SETTLE_TIME)
        if isinstance(settle, (int, float)):
            record.settle_time = record.settling_time = float(settle)
        # The final position: a tool point measured once in position.
        link.spin_until(lambda: link.tool_points and link.tool_points[-1].time > last.time,
                        FINAL_POINT_TIMEOUT)
        self._take_tool_points(record)
        return None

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
