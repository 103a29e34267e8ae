"""Run hostile-input cases against a running node set and judge each from outside.

A :class:`Case` says what to send (a message on an input topic, serialised
bytes, or a parameter change) and what counts as handled:

* ``expect='reject'``: the node that takes the input answers with a
  refusal that has a code and a reason: a ``guard_status`` (request kind,
  a ``sequence`` above every one seen before, verdict rejected, a code
  other than OK, a message) for ik_node's inputs; ``trajectory_status``
  ``setpoints_refused`` counting it with ``last_refusal`` 'CODE: reason' for
  ``joint_setpoints``; an unsuccessful SetParameters result with a reason
  for a parameter.  The sliders must not move: ``joint_states`` before and
  after agree within the encoder noise measured at the start.
* ``expect='answer'``: any answer with a code (the input may be admissible,
  e.g. a target exactly on the work-area edge); an admitted motion is
  followed to its end (trajectory_status idle) and must end inside the work
  area, by this module's own direct kinematics.

After every case each node process must be alive and answer a parameter get
round trip.  Nothing here reads a node's own opinion of whether it is healthy.
"""

from __future__ import annotations

import math
import time
from typing import Callable, NamedTuple, Optional

import numpy as np

from pkm_control.contract import (BUSY_STATES, GuardKey, GuardVerdict, Topic, TrajectoryKey,
                                  TrajectoryState)
from pkm_control.tools.campaign import messages
from pkm_control.tools.send import status_values

__all__ = ['Case', 'Outcome', 'Campaign', 'GroupCount']

ANSWER_TIMEOUT = 20.0    # s from the publish to the answer (a loaded 2-core host)
ALIVE_TIMEOUT = 10.0     # s for a parameter get round trip
MOTION_TIMEOUT = 60.0    # s an admitted case's motion may take
BUSY_TIMEOUT = 60.0      # s a case is sent again while answered BUSY
SETTLE_TIME = 0.3        # s after the answer before joint_states is read again
PUBLISHER_GONE = 0.3     # s for the graph to drop a destroyed publisher
NOISE_FLOOR = 1e-7       # m: the band is at least this (encoder quantisation 0.1 um)
AREA_TOLERANCE = 1e-6    # m the last command may end outside the area (chord_tolerance)
STATUS_KINDS = ('joint_states', 'trajectory_status', 'sim_axes_status')
STATUS_REPEATS = 5       # times a status case's message is sent
STATUS_SUPERSEDED = 0.5  # s for the nodes' own status and feedback to replace a foreign one
ENDED_STATES = (TrajectoryState.IDLE, TrajectoryState.HOLDING, TrajectoryState.FAULT)


class Case(NamedTuple):
    """One hostile input.

    ``kind``: 'tool_target', 'tool_path', 'jog', 'jog_increment', 'jog_joints',
    'tool_program' (guard_status answers), 'joint_setpoints'
    (trajectory_status), 'parameter', or a topic the nodes read from each
    other (:data:`STATUS_KINDS`: no answer, the nodes alive and the sliders
    still); ``build``: called with the
    :class:`Campaign`, returns the message (or bytes), or for 'parameter'
    (node name, {name: value}).
    """

    group: str
    name: str
    kind: str
    build: Callable
    expect: str = 'reject'  # or 'answer' (either verdict), 'admit' (must be admitted)
    # For a parameter case: a motion to start first (the change must be refused
    # while it runs): a callable(campaign) that starts it and returns when moving.
    before: Optional[Callable] = None


class Outcome(NamedTuple):
    """What one case gave: handled or not, why, and the answer's code."""

    case: Case
    handled: bool
    alive: bool
    code: str
    detail: str


class GroupCount(NamedTuple):
    """Cases of one group: tried, handled (answered as expected), nodes alive after."""

    tried: int
    handled: int
    alive: int


TOPIC_TYPES = {}


def _types():
    if not TOPIC_TYPES:
        from diagnostic_msgs.msg import DiagnosticStatus
        from geometry_msgs.msg import PointStamped, TwistStamped
        from nav_msgs.msg import Path
        from sensor_msgs.msg import JointState
        from std_msgs.msg import String
        from trajectory_msgs.msg import JointTrajectory
        TOPIC_TYPES.update({
            'tool_target': (PointStamped, Topic.TOOL_TARGET),
            'tool_path': (Path, Topic.TOOL_PATH),
            'jog': (TwistStamped, Topic.JOG),
            'jog_increment': (PointStamped, Topic.JOG_INCREMENT),
            'jog_joints': (JointState, Topic.JOG_JOINTS),
            'tool_program': (String, Topic.TOOL_PROGRAM),
            'joint_setpoints': (JointTrajectory, Topic.JOINT_SETPOINTS),
            'joint_states': (JointState, Topic.JOINT_STATES),
            'trajectory_status': (DiagnosticStatus, Topic.TRAJECTORY_STATUS),
            'sim_axes_status': (DiagnosticStatus, Topic.SIM_AXES_STATUS)})
    return TOPIC_TYPES


class Campaign:
    """Cases against one ready :class:`~pkm_control.tools.testing.nodeset.NodeSet`."""

    def __init__(self, nodes, log=None):
        from pkm_control.ros.common import SETPOINT_QOS, STATUS_QOS, STREAM_QOS
        from pkm_control.ros.ik_node import REQUEST_QOS
        self.nodes = nodes
        self.client = nodes.client
        self.machine = nodes.machine
        self.joint_names = nodes.joint_names
        self.log = log or (lambda text: None)
        self.recording = nodes.record()
        self.outcomes = []
        self.resets = 0  # trajectory_node resets out of holding or fault
        self._start_outside = 0.0  # m outside the area the command was before the case
        self._publishers = {}
        # Status topics: their own QoS (a volatile writer would not match the
        # nodes' transient-local readers); joint_states is read best effort.
        self._qos = {'joint_setpoints': SETPOINT_QOS, 'joint_states': STREAM_QOS,
                     'trajectory_status': STATUS_QOS, 'sim_axes_status': STATUS_QOS}
        self._request_qos = REQUEST_QOS
        self.band = self._noise_band()
        # Every answer of a burst: a reader as deep as ik_node's guard_status history.
        from pkm_control.ros.ik_node import GUARD_STATUS_QOS
        from pkm_control.tools.testing.recorders import StatusRecording
        self.answers = StatusRecording(self.client, Topic.GUARD_STATUS, GUARD_STATUS_QOS)

    # ------------------------------------------------------------ observations
    def joints(self) -> np.ndarray:
        """The latest measured joints (n,) (m)."""
        return np.asarray(self.recording.joint_states.latest(), dtype=float)

    def _noise_band(self, window: float = 0.5) -> float:
        start = len(self.recording.joint_states)
        time.sleep(window)
        samples = self.recording.joint_states.samples(start)
        spread = float(np.ptp(samples.positions, axis=0).max()) if len(samples) > 1 else 0.0
        return max(4.0 * spread, NOISE_FLOOR)

    def tool_point(self) -> np.ndarray:
        """The measured tool point in {w} (m), (x, y) and z with a Z slide: own DK."""
        from pkm_control.tools.testing.audit import tool_points
        return tool_points(self.machine, self.joints())[0]

    def publisher(self, kind: str):
        """The client's publisher of an input (made once, matched before it is returned)."""
        if kind not in self._publishers:
            msg_type, topic = _types()[kind]
            qos = self._qos.get(kind, self._request_qos)
            self._publishers[kind] = self.client.publisher(msg_type, topic, qos)
        return self._publishers[kind]

    def drop_publisher(self, kind: str) -> None:
        """Destroy the client's publisher of an input (made again when next needed)."""
        publisher = self._publishers.pop(kind, None)
        if publisher is not None:
            self.client.node.destroy_publisher(publisher)

    def alive(self) -> tuple:
        """(every node alive and answering a parameter get, what is wrong)."""
        dead = self.nodes.dead()
        if dead:
            return False, f'{", ".join(dead)} ended'
        for name in self.nodes.processes:
            try:
                self.client.get_parameters(name, ['use_sim_time'], timeout=ALIVE_TIMEOUT)
            except AssertionError as error:  # WaitTimeout
                return False, f'{name} did not answer a parameter get: {error}'
        return True, ''

    # ------------------------------------------------------------ answers
    def _guard_baseline(self):
        values = self.answers.values()
        return (self.answers.mark(),
                max((v.get(GuardKey.SEQUENCE, 0) for v in values
                     if isinstance(v.get(GuardKey.SEQUENCE), int)), default=0))

    def _guard_answer(self, kind, mark, baseline, timeout):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            for msg in self.answers.messages(mark):
                values = status_values(msg)
                sequence = values.get(GuardKey.SEQUENCE)
                if values.get(GuardKey.REQUEST) == kind and isinstance(sequence, int) \
                        and sequence > baseline:
                    return values, msg.message
            if self.nodes.dead():
                return None, 'a node ended'
            time.sleep(0.01)
        return None, f'no guard_status for the {kind} within {timeout:g} s'

    def _trajectory_counts(self):
        last = self.nodes.trajectory_status.last() or {}
        return tuple(int(last.get(key, 0) or 0) for key in (
            TrajectoryKey.SETPOINTS_RECEIVED, TrajectoryKey.SETPOINTS_ACCEPTED,
            TrajectoryKey.SETPOINTS_REFUSED))

    def _setpoint_answer(self, before, timeout):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            last = self.nodes.trajectory_status.last() or {}
            received = int(last.get(TrajectoryKey.SETPOINTS_RECEIVED, 0) or 0)
            if received > before[0]:
                return last
            if self.nodes.dead():
                return None
            time.sleep(0.01)
        return None

    def wait_idle(self, mark: int = None, duration: float = 0.0,
                  timeout: float = MOTION_TIMEOUT) -> str:
        """Wait for the end of an admitted motion; the trajectory state it ended in.

        :param mark: trajectory_status index before the input was sent: the
            motion must be seen running after it (a loaded host reports
            'moving' late, and the 'idle' before it is not the end), unless
            ``duration`` + 2 s pass without (a motion too short to be seen).
        :param duration: The planned duration (s), from the verdict.
        """
        status = self.nodes.trajectory_status
        mark = len(status) if mark is None else mark
        began = time.monotonic()
        deadline = began + timeout
        seen = False
        while time.monotonic() < deadline:
            states = [str(v.get(TrajectoryKey.STATE)) for v in status.values(mark)]
            seen = seen or any(state in BUSY_STATES for state in states)
            state = states[-1] if states else str((status.last() or {}).get(
                TrajectoryKey.STATE))
            waited = time.monotonic() - began
            if (seen or waited > duration + 2.0) and state in ENDED_STATES:
                return state
            time.sleep(0.05)
        return state

    def recover(self) -> None:
        """Leave holding or fault (after a case that stopped the follower); counted."""
        state = str((self.nodes.trajectory_status.last() or {}).get(TrajectoryKey.STATE))
        if state in (TrajectoryState.HOLDING, TrajectoryState.FAULT):
            self.resets += 1
            self.nodes.reset()
            deadline = time.monotonic() + ANSWER_TIMEOUT
            while time.monotonic() < deadline and str((self.nodes.trajectory_status.last()
                                                       or {}).get(TrajectoryKey.STATE)) \
                    in (TrajectoryState.HOLDING, TrajectoryState.FAULT):
                time.sleep(0.05)

    # ------------------------------------------------------------ one case
    def run(self, case: Case) -> Outcome:
        """Send one case, judge it, and keep its :class:`Outcome`."""
        try:
            handled, code, detail = self._run(case)
        except Exception as error:  # noqa: BLE001 - a campaign reports, it does not stop
            handled, code, detail = False, '', f'the campaign failed on it: {error!r}'
        alive, why = self.alive()
        if not alive:
            detail = f'{detail}; {why}' if detail else why
        outcome = Outcome(case, handled and alive, alive, code, detail)
        self.outcomes.append(outcome)
        self.log(f'{"ok  " if outcome.handled else "FAIL"} {case.group}/{case.name}: '
                 f'{code or "-"} {detail[:160]}')
        return outcome

    def _run(self, case: Case) -> tuple:
        # A fault left by the host's load (FEEDBACK_TIMEOUT when the drives
        # are starved) would refuse what the case needs; each case starts clear.
        self.recover()
        if case.before is not None and case.kind != 'parameter':
            case.before(self)
        before = self.joints()
        self._start_outside = self._outside(self.recording.joint_commands.latest())
        if case.kind == 'parameter':
            handled, code, detail = self._parameter(case)
            moved = case.before is not None
        elif case.kind == 'joint_setpoints':
            handled, code, detail, moved = self._setpoints(case)
        elif case.kind in STATUS_KINDS:
            handled, code, detail, moved = self._status(case)
        elif case.kind == 'burst':
            handled, code, detail, moved = self._burst(case)
        else:
            handled, code, detail, moved = self._request(case)
        if case.before is not None:
            self.wait_idle(duration=5.0)
            self.recover()
            return handled, code, detail
        if not moved:
            time.sleep(SETTLE_TIME)
            shift = float(np.abs(self.joints() - before).max())
            if shift > self.band:
                return False, code, (f'{detail}; the sliders moved {shift:.3g} m (noise band '
                                     f'{self.band:.3g} m)')
        return handled, code, detail

    def _judge(self, case, accepted, code, reason, mark=None, duration=0.0) -> tuple:
        """(handled, moved, detail) of an answer with its code and reason."""
        if not code or not reason:
            return False, accepted, f'an answer without a code or a reason ({code!r}, {reason!r})'
        if case.expect == 'reject':
            if accepted or code == 'OK':
                return False, accepted, f'admitted, a rejection was expected: {reason}'
            return True, False, reason
        if case.expect == 'admit' and not accepted:
            return False, False, f'rejected {code}, an admission was expected: {reason}'
        if accepted:
            state = self.wait_idle(mark, duration)
            if state == TrajectoryState.FAULT:
                last = self.nodes.trajectory_status.last() or {}
                state = f'fault ({last.get(TrajectoryKey.LAST_FAULT, "")})'
                self._commands_at_rest()  # a fault brakes on: judge where it ends
            outside = self._outside(self.recording.joint_commands.latest())
            self.recover()
            # An admitted motion must not take the tool further out than it
            # started (a start a hair outside is snapped: start_tolerance).
            if outside > max(self._start_outside, 0.0) + AREA_TOLERANCE:
                return False, True, (f'admitted, the last command is outside the work area by '
                                     f'{outside:.3g} m (it started '
                                     f'{max(self._start_outside, 0.0):.3g} m out; {state}): '
                                     f'{reason}')
            return True, True, f'admitted, ended {state} in the area: {reason}'
        return True, False, reason

    def _outside(self, joints) -> float:
        """How far (m) the tool point of ``joints`` is outside the work area (< 0 inside)."""
        from pkm_control.tools.testing.audit import tool_points
        point = tool_points(self.machine, joints)[0]
        area = self.machine.work_area
        return float(max(-point[0], point[0] - area.width, -point[1], point[1] - area.height))

    def _commands_at_rest(self, timeout: float = 10.0, window: float = 0.2) -> None:
        commands = self.recording.joint_commands
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            samples = commands.samples(max(len(commands) - 500, 0))
            if len(samples) > 1 and samples.stamps[-1] - samples.stamps[0] >= window:
                recent = samples.positions[samples.stamps >= samples.stamps[-1] - window]
                if float(np.ptp(recent, axis=0).max()) == 0.0:
                    return
            time.sleep(0.05)

    def _request(self, case: Case) -> tuple:
        message = case.build(self)
        deadline = time.monotonic() + BUSY_TIMEOUT
        while True:
            status_mark = len(self.nodes.trajectory_status)
            mark, baseline = self._guard_baseline()
            self.publisher(case.kind).publish(message)
            values, reason = self._guard_answer(case.kind, mark, baseline, ANSWER_TIMEOUT)
            if values is None:
                return False, '', reason, False
            code = str(values.get(GuardKey.CODE, ''))
            # BUSY answers the case (a previous one still plans or moves), but
            # says nothing of how this input is handled: send it again.
            if code != 'BUSY' or time.monotonic() > deadline:
                break
            time.sleep(0.2)
        accepted = values.get(GuardKey.VERDICT) == GuardVerdict.ACCEPTED
        duration = values.get(GuardKey.DURATION)
        handled, moved, detail = self._judge(
            case, accepted, code, reason, status_mark,
            duration if isinstance(duration, float) and duration == duration else 0.0)
        return handled, code, detail, moved

    def _setpoints(self, case: Case) -> tuple:
        message = case.build(self)
        counts = self._trajectory_counts()
        status_mark = len(self.nodes.trajectory_status)
        self.publisher(case.kind).publish(message)
        last = self._setpoint_answer(counts, ANSWER_TIMEOUT)
        # Gone once answered: while this client publishes joint_setpoints the
        # paired trajectory node refuses ik_node's setpoints too
        # (UNPAIRED_SOURCE), and a later case's motion would never start.
        self.drop_publisher(case.kind)
        time.sleep(PUBLISHER_GONE)
        if last is None:
            return False, '', f'trajectory_status did not count the setpoint within ' \
                f'{ANSWER_TIMEOUT:g} s', False
        refused = int(last.get(TrajectoryKey.SETPOINTS_REFUSED, 0) or 0) > counts[2]
        refusal = str(last.get(TrajectoryKey.LAST_REFUSAL, ''))
        code, _, reason = refusal.partition(': ')
        if not refused:
            code, reason = 'OK', 'accepted'
        handled, moved, detail = self._judge(case, not refused, code, reason, status_mark,
                                             float(last.get(TrajectoryKey.TRAJECTORY_DURATION,
                                                            0.0) or 0.0))
        return handled, code, detail, moved

    def _status(self, case: Case) -> tuple:
        """A foreign message on a topic the nodes read from each other; no answer is due.

        Sent ``STATUS_REPEATS`` times, then its publisher destroyed (its
        transient-local history with it) and the nodes' own next messages
        awaited; the judge is the caller's: every node alive, the sliders
        still.  The code says where the trajectory node ended.
        """
        message = case.build(self)
        publisher = self.publisher(case.kind)
        for _ in range(STATUS_REPEATS):
            publisher.publish(message)
            time.sleep(0.01)
        self.drop_publisher(case.kind)
        time.sleep(PUBLISHER_GONE + STATUS_SUPERSEDED)
        last = self.nodes.trajectory_status.last() or {}
        state = str(last.get(TrajectoryKey.STATE, ''))
        fault = (str(last.get(TrajectoryKey.LAST_FAULT, '')) if state == TrajectoryState.FAULT
                 else '')
        code = f'{state} ({fault.partition(":")[0]})' if fault else state
        return True, code, f'sent {STATUS_REPEATS} times; the trajectory node {code}' + (
            f': {fault}' if fault else ''), False

    def _burst(self, case: Case) -> tuple:
        """Targets outside the area back to back: one answer each, with a code and a reason."""
        from pkm_control.contract import GuardRequest
        count = case.build(self)
        mark, baseline = self._guard_baseline()
        publisher = self.publisher('tool_target')
        y, z = 0.5, 0.0
        for _ in range(count):
            # NaN: refused by the input check, so the node answers as fast as it can.
            publisher.publish(messages.target(math.nan, y, z))
        seen = {}
        last_news, heard = time.monotonic(), 0
        # Until every answer is in, or none came for ANSWER_TIMEOUT (a slow host
        # answers slowly, but steadily).
        while len(seen) < count and time.monotonic() - last_news < ANSWER_TIMEOUT:
            if len(seen) > heard:
                last_news, heard = time.monotonic(), len(seen)
            fresh = self.answers.messages(mark)
            mark += len(fresh)
            for msg in fresh:
                values = status_values(msg)
                sequence = values.get(GuardKey.SEQUENCE)
                if values.get(GuardKey.REQUEST) == GuardRequest.TOOL_TARGET and \
                        isinstance(sequence, int) and sequence > baseline:
                    seen[sequence] = (str(values.get(GuardKey.CODE, '')), msg.message)
            time.sleep(0.05)
        codes = sorted({code for code, _ in seen.values()})
        bad = [s for s, (code, reason) in seen.items() if not code or code == 'OK' or not reason]
        handled = len(seen) == count and not bad
        top = max(seen, default=baseline) - baseline
        return handled, ','.join(codes), (f'{len(seen)} of {count} answered on guard_status, '
                                          f'the last answer\'s sequence counts {top} received '
                                          f'(codes {", ".join(codes) or "none"}); '
                                          f'{len(bad)} without a rejection code'), False

    def _parameter(self, case: Case) -> tuple:
        node, values = case.build(self)
        try:
            kept = self.client.get_parameters(node, list(values), timeout=ANSWER_TIMEOUT)
        except AssertionError as error:
            return False, '', f'no answer to a parameter get: {error}'
        if case.before is not None:
            case.before(self)  # after the get: the change must come while it runs
        try:
            results = self.client.set_parameters(node, timeout=ANSWER_TIMEOUT, **values)
            changed = {name: kept[name] for (name, _), r in zip(values.items(), results)
                       if r.successful and kept[name] is not None}
            if changed:  # the next cases run on the node's own settings
                self.wait_idle(duration=5.0)
                self.client.set_parameters(node, timeout=ANSWER_TIMEOUT, **changed)
        except AssertionError as error:
            return False, '', f'no answer: {error}'
        except Exception as error:  # noqa: BLE001 - a value rclpy cannot even send
            return True, 'CLIENT_REFUSED', f'rclpy refuses to send it: {error}'
        bad = [r for r in results if r.successful]
        if bad and case.expect == 'reject':
            return False, 'OK', f'{node} accepted {values}'
        reasons = '; '.join(r.reason for r in results if not r.successful)
        if not bad and not reasons:
            return False, '', f'{node} refused {values} without a reason'
        return True, 'REFUSED' if not bad else 'OK', reasons or 'accepted'

    # ------------------------------------------------------------ summary
    def counts(self) -> dict:
        """Each group's :class:`GroupCount`, in the order the groups ran."""
        table = {}
        for outcome in self.outcomes:
            tried, handled, alive = table.get(outcome.case.group, (0, 0, 0))
            table[outcome.case.group] = GroupCount(tried + 1, handled + outcome.handled,
                                                   alive + outcome.alive)
        return table

    def failures(self) -> list:
        """The outcomes not handled."""
        return [o for o in self.outcomes if not o.handled]

    def report(self) -> str:
        """One line per group: tried / handled / nodes alive; then every failure."""
        lines = [f'{"group":<18} {"tried":>6} {"handled":>8} {"alive":>6}']
        total = [0, 0, 0]
        for group, count in self.counts().items():
            lines.append(f'{group:<18} {count.tried:>6} {count.handled:>8} {count.alive:>6}')
            total = [a + b for a, b in zip(total, count)]
        lines.append(f'{"total":<18} {total[0]:>6} {total[1]:>8} {total[2]:>6}')
        lines.append(f'trajectory_node reset out of holding or fault {self.resets} times')
        for outcome in self.failures():
            lines.append(f'FAILED {outcome.case.group}/{outcome.case.name}: {outcome.detail}')
        return '\n'.join(lines)
