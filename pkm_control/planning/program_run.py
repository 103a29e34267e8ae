"""A part program as certified motions: its plan, its timeline and its run (no ROS).

:func:`plan_program` takes an interpreted :class:`~pkm_control.program.Program`
and the measured start, fills the coordinates the program has not set yet
("where the machine is") from the start, cuts the program at its event
vertices and certifies every motion with :meth:`Guard.plan
<pkm_control.planning.Guard.plan>` before anything moves (all or nothing):
rapids at ``rapid_rate``, G1/G2/G3 at their F (one feed per segment, each
lowered by the joint limits as every feed is).  The first refusal names the
file line of the offending segment (``file:line: reason``).

Cutting at the events keeps the timeline simple and is what a controller
does anyway: a dwell, a pause, a tool change, a spindle or coolant change
happen at rest, between two motions (LinuxCNC stops the motion queue for
them as well).  Each motion starts at rest exactly where the one before
ended (its last programmed point), so the whole plan is certified from one
measured start.

Blending: a motion's interior vertices all G61 (blend 0) run with exact
stops; otherwise the motion is blended within the smallest ``G64 P`` it
holds, or the guard's ``blend_tolerance`` where the program says G64
without P.

:class:`ProgramRun` is the run's state machine (ik_node drives it): idle,
running, dwell, paused (M0, M1 with optional stop, a tool change), stopped
(a hold to stop, a stop or a fault: resumed from the line where it stopped),
done, rejected; it maps the follower's path time to the line being run and
holds the spindle, coolant and tool at the program's point in time.
"""

from __future__ import annotations

import bisect
import dataclasses
import enum
import math
from typing import Optional

import numpy as np

from pkm_control.contract import GuardRequest
from pkm_control.outcome import CommonCode
from pkm_control.planning.codes import GuardCode
from pkm_control.planning.guard import Guard
from pkm_control.planning.verdict import Verdict
from pkm_control.program.model import EventKind, Program

__all__ = ['StepKind', 'ProgramState', 'RunState', 'Step', 'ProgramPlan', 'plan_program',
           'fill_start', 'ProgramRun', 'feed_label', 'dwell_rest_from']

# A z this close to 0 (m) counts as "no Z" on a machine without the Z slide.
Z_ZERO = 1e-12
# Two points closer than this (m) in xy are the same xy: a pure Z move.
SAME_XY = 1e-9


class StepKind(str, enum.Enum):
    """What one step of a program run is."""

    MOTION = 'motion'  # a certified motion (windows, holds, override)
    DWELL = 'dwell'    # G4 P: rest for ``seconds``
    PAUSE = 'pause'    # M0, M1 (optional stop on), M6: wait for the operator
    END = 'end'        # M2 / M30: the program ends here


class ProgramState(str, enum.Enum):
    """``program_status`` state."""

    IDLE = 'idle'          # no program
    RUNNING = 'running'    # a motion of the program plays
    DWELL = 'dwell'        # resting for a G4 P
    PAUSED = 'paused'      # M0 / M1 / tool change: ~/resume_program goes on
    STOPPED = 'stopped'    # a stop or a fault ended a motion: ~/resume_program re-plans
    DONE = 'done'          # ran to its end (M2 / M30, or its last line)
    REJECTED = 'rejected'  # refused: nothing moved (or, after a resume, nothing more)


@dataclasses.dataclass(frozen=True)
class RunState:
    """What the program has switched on at a point in time."""

    spindle: float = 0.0  # signed S (rev/min), 0 stopped
    coolant: int = 0      # bit mask: 1 mist, 2 flood
    tool: int = 0         # tool in the spindle


@dataclasses.dataclass(frozen=True)
class Step:
    """One step of the run.

    :param kind: A :class:`StepKind`.
    :param line: File line of the step (a motion: its first segment's).
    :param state: Spindle, coolant and tool while the step runs.
    :param first, last: Program segments [first, last) of a motion; the
        approach of a run from line (from the measured start to
        ``points[0]``) is segment -1 of the first motion.
    :param verdict: The motion's admitted verdict (its trajectory).
    :param seconds: A dwell's length (s).
    :param reason: A pause's reason in words (M0, M1, tool change T..).
    :param tool: The tool number of a tool change (else 0).
    """

    kind: StepKind
    line: int
    state: RunState
    first: int = 0
    last: int = 0
    verdict: Optional[Verdict] = None
    seconds: float = 0.0
    reason: str = ''
    tool: int = 0
    approach: bool = False

    def line_at(self, program: Program, path_time: float, timeline=None) -> int:
        """The file line run at ``path_time`` (s) of this motion.

        :param timeline: The :class:`Timeline` of a motion timed in
            stretches (its verdict's trajectory is only the first chunk).
        """
        if self.kind != StepKind.MOTION or self.verdict is None:
            return self.line
        if not math.isfinite(path_time):
            return self.line
        seg = (timeline or Timeline(self.verdict.trajectory)).segment_at(path_time)
        segment = self.first - int(self.approach) + seg
        return int(program.line[max(segment, self.first)])


class Timeline:
    """Times and segments of a motion's setpoints, chunk by chunk (16 bytes a knot)."""

    def __init__(self, first):
        self._ends, self._times, self._segments = [], [], []
        self.add(first)

    def add(self, chunk) -> None:
        """Append a chunk (JointSamples; its first knot is the last one before)."""
        self._times.append(np.asarray(chunk.times))
        self._segments.append(np.asarray(chunk.segments))
        self._ends.append(float(chunk.times[-1]))

    def segment_at(self, path_time: float) -> int:
        """The motion's pose index of the setpoint at or before ``path_time`` (s)."""
        k = min(bisect.bisect_left(self._ends, path_time), len(self._ends) - 1)
        times = self._times[k]
        i = min(max(int(np.searchsorted(times, path_time, side='right')) - 1, 0), len(times) - 1)
        return int(self._segments[k][i])


@dataclasses.dataclass(frozen=True)
class ProgramPlan:
    """A certified program: its steps and what they add up to.

    :param program: The interpreted program.
    :param points: Its points with the unknown coordinates filled (N + 1, 3), m.
    :param steps: The steps in order.
    :param verdict: One verdict for the whole program (guard_status): OK
        with the sums (duration with the dwells, path length), or the
        first refusal.
    :param feed_times: {feed label: planned s} (labels of :func:`feed_label`).
    :param z_moves: [(line, z from, z to)] of the pure Z moves (m).
    :param dwell_time: Sum of the dwells (s).
    """

    program: Program
    points: np.ndarray
    steps: tuple
    verdict: Verdict
    feed_times: dict
    z_moves: tuple
    dwell_time: float

    @property
    def motion_time(self) -> float:
        """Sum of the motions' planned durations (s)."""
        return float(sum(s.verdict.duration for s in self.steps if s.kind == StepKind.MOTION))


def feed_label(feed: float, rapid: bool, unit: float = 1e-3) -> str:
    """A feed as the program says it: 'rapid' or 'F<units/min>' (``unit`` m per unit)."""
    return 'rapid' if rapid else f'F{feed * 60.0 / unit:g}'


def fill_start(program: Program, start, has_z: bool):
    """The program's points with "where the machine is" (NaN) filled from ``start``.

    :param start: Measured tool point (x, y[, z]) in {w} (m).
    :return: (N + 1, 3) points; z of a machine without the Z slide is 0.
    """
    start = np.asarray(start, dtype=float)
    z0 = float(start[2]) if has_z and len(start) > 2 else 0.0
    fill = np.array([start[0], start[1], z0])
    points = np.array(program.points, dtype=float)
    unknown = np.isnan(points)
    # A coordinate the program has not set yet stays where the machine is.
    points[unknown] = np.broadcast_to(fill, points.shape)[unknown]
    return points


def _refusal(program: Program, verdict: Verdict, line: int) -> Verdict:
    return dataclasses.replace(verdict, reason=f'{program.source}:{line}: {verdict.reason}',
                               request=GuardRequest.TOOL_PROGRAM)


def _motion_guard(guard, blends):
    """(guard, blend) for a motion whose interior vertices have ``blends`` (m, NaN default)."""
    if len(blends) and (blends == 0.0).all():
        return guard, False
    given = blends[np.isfinite(blends) & (blends > 0.0)]
    if len(given):
        tolerance = float(given.min())
        if tolerance != guard.config.blend_tolerance:
            return Guard(guard.machine, guard.config.replace(blend_tolerance=tolerance)), True
    return guard, True


def _add_feed_times(feed_times: dict, program, trajectory, a: int, b: int,
                    approach: bool) -> None:
    """Add a motion's time (s) per feed label to ``feed_times``, grouped with numpy.

    The motion covers program segments ``a`` .. ``b - 1`` (with ``approach``
    one more before them, at the rapid rate).  One pass per label, not per
    segment: a loop over 10^6 segments each summing its own intervals
    would be quadratic.
    """
    seg = np.minimum(a - int(approach) + trajectory.segments[1:], b - 1)
    dt = np.diff(trajectory.times)
    segments, inverse = np.unique(seg, return_inverse=True)
    per_segment = np.bincount(inverse.ravel(), weights=dt, minlength=len(segments))
    inside = np.clip(segments, 0, None)
    # Segments alike in (feed, rapid) share a label; the approach is 'rapid'.
    keys = np.column_stack([np.where(segments < a, -2.0, np.nan_to_num(program.feed[inside],
                                                                       nan=-1.0)),
                            program.rapid[inside].astype(float)])
    labels, which = np.unique(keys, axis=0, return_inverse=True)
    totals = np.bincount(which.ravel(), weights=per_segment, minlength=len(labels))
    for (feed, rapid), total in zip(labels.tolist(), totals.tolist()):
        label = ('rapid' if feed == -2.0 else
                 feed_label(math.nan if feed == -1.0 else feed, bool(rapid),
                            program.start_state.unit))
        feed_times[label] = feed_times.get(label, 0.0) + total


def plan_program(guard, program: Program, start, rapid_rate: float,
                 optional_stop: bool = False, timed: bool = True, stream: bool = False):
    """Certify a whole program from the measured ``start``: (ProgramPlan or None, verdict).

    :param guard: The :class:`~pkm_control.planning.Guard` of the machine.
    :param program: The interpreted program.
    :param start: Measured tool point (x, y[, z]) in {w} (m).
    :param rapid_rate: Tool speed of G0 (m/s), lowered by the joint limits.
    :param optional_stop: M1 pauses (else it is skipped).
    :param timed: False checks only (no trajectories: a plan to look at).
    :param stream: True times a long motion in stretches ahead of it
        (``Guard.plan``'s ``stream``): its step's verdict then holds the
        first chunk and the stream, the plan's duration is NaN and its
        per-feed times grow with :meth:`ProgramRun.add_chunk`.
    :return: The plan and its verdict; (None, the refusal) if any motion
        is refused (its reason starts with ``file:line:``).
    """
    request = GuardRequest.TOOL_PROGRAM
    if not (rapid_rate > 0.0 and math.isfinite(rapid_rate)):
        return None, Verdict(GuardCode.INVALID_FEED_RATE, f'rapid_rate {rapid_rate!r} m/s '
                             f'is not a finite number > 0', request=request)
    has_z = guard.config.z_range is not None
    points = fill_start(program, start, has_z)
    n = len(program)
    if not has_z:
        moved = np.flatnonzero(np.abs(points[1:, 2]) > Z_ZERO)
        if len(moved):
            k = int(moved[0])
            line = int(program.line[k])
            return None, _refusal(program, Verdict(
                GuardCode.Z_NOT_AVAILABLE, f'this machine has no Z slide, the program moves '
                f'z to {points[k + 1, 2]:.6g} m', request=request, segment=k), line)
    feeds = np.where(program.rapid, rapid_rate, program.feed)
    start = np.asarray(start, dtype=float)
    start3 = np.array([start[0], start[1], float(start[2]) if has_z and len(start) > 2
                       else 0.0])
    events = program.events()
    cuts = sorted({v for v, *_ in events if 0 < v < n} | {0, n})
    by_vertex = {}
    for vertex, kind, value, line in events:
        by_vertex.setdefault(vertex, []).append((kind, value, line))
    steps, verdicts = [], []
    # From nothing on: the program's (and a run from line's restored) tool,
    # spindle and coolant are events at vertex 0.
    state = RunState()
    feed_times, dwell_time = {}, 0.0
    ended = False
    for a, b in zip(cuts[:-1] + [n], cuts[1:] + [n]):
        for kind, value, line in by_vertex.get(a, ()):
            if kind == EventKind.DWELL:
                steps.append(Step(StepKind.DWELL, line, state, seconds=value))
                dwell_time += value
            elif kind == EventKind.PAUSE:
                steps.append(Step(StepKind.PAUSE, line, state, reason=f'M0 (line {line})'))
            elif kind == EventKind.OPTIONAL_PAUSE and optional_stop:
                steps.append(Step(StepKind.PAUSE, line, state,
                                  reason=f'M1 optional stop (line {line})'))
            elif kind == EventKind.TOOL_CHANGE:
                tool = int(value)
                state = dataclasses.replace(state, tool=tool)
                steps.append(Step(StepKind.PAUSE, line, state, tool=tool,
                                  reason=f'tool change: load tool T{tool} (line {line})'))
            elif kind == EventKind.SPINDLE:
                state = dataclasses.replace(state, spindle=value)
            elif kind == EventKind.COOLANT:
                state = dataclasses.replace(state, coolant=int(value))
            elif kind == EventKind.END:
                steps.append(Step(StepKind.END, line, state))
                ended = True
        if ended or b <= a:
            if ended:
                break
            continue
        first_point = points[a] if a > 0 else start3
        vertices = points[a + 1:b + 1]
        seg_feeds = feeds[a:b]
        approach = a == 0 and float(np.max(np.abs(points[0] - start3))) > 0.0
        if approach:
            # Run from line (or a resume): first to where the block before
            # ended, at the rapid rate as a G0 would (the operator starts it
            # from a safe point; a resume retraces the stopped block's cut).
            vertices = np.vstack([points[0][None, :], vertices])
            seg_feeds = np.concatenate([[rapid_rate], seg_feeds])
        motion_guard, blend = _motion_guard(guard, program.blend[a + 1:b])
        verdict = motion_guard.plan(first_point, vertices, feed_rate=seg_feeds,
                                    request=request, timed=timed, blend=blend, stream=stream)
        if verdict.code == GuardCode.DEGENERATE_PATH:
            continue  # every point is where the one before ended (G53 G0 Z0 at z 0): no motion
        if not verdict.accepted:
            seg = a - int(approach) + max(verdict.segment, 0)
            line = int(program.line[min(max(seg, a), n - 1)])
            return None, _refusal(program, dataclasses.replace(
                verdict, segment=min(max(seg, a), n - 1)), line)
        verdicts.append(verdict)
        steps.append(Step(StepKind.MOTION, int(program.line[a]), state, first=a, last=b,
                          verdict=verdict, approach=approach))
        if timed:
            _add_feed_times(feed_times, program, verdict.trajectory, a, b, approach)
    if not verdicts:
        return None, Verdict(GuardCode.DEGENERATE_PATH, f'{program.source}: the program '
                             f'moves nothing from the measured start', request=request)
    xy_same = np.hypot(*(points[1:, :2] - points[:-1, :2]).T) <= SAME_XY
    z_moved = np.abs(points[1:, 2] - points[:-1, 2]) > SAME_XY
    z_moves = tuple((int(program.line[k]), float(points[k, 2]), float(points[k + 1, 2]))
                    for k in np.flatnonzero(xy_same & z_moved))
    duration = float(sum(v.duration for v in verdicts)) + dwell_time if timed else math.nan
    streamed = sum(v.stream is not None for v in verdicts)
    limited = [v for v in verdicts if v.feed_limited]
    motions = len(verdicts)
    summary = dataclasses.replace(
        verdicts[0], code=CommonCode.OK, request=request, duration=duration,
        path_length=float(sum(v.path_length for v in verdicts)),
        feed_rate=min(v.feed_rate for v in verdicts),
        feed_rate_requested=max(v.feed_rate_requested for v in verdicts),
        feed_limited=bool(limited), limiting=limited[0].limiting if limited else '',
        peak_speed=max(v.peak_speed for v in verdicts),
        check_samples=sum(v.check_samples for v in verdicts),
        blended_corners=sum(v.blended_corners for v in verdicts),
        exact_stops=sum(v.exact_stops for v in verdicts),
        chord_error_max=max(v.chord_error_max for v in verdicts),
        lambda_min_seen=min(v.lambda_min_seen for v in verdicts),
        lambda_max_seen=max(v.lambda_max_seen for v in verdicts),
        parallel_distance_min=min(v.parallel_distance_min for v in verdicts),
        serial_distance_min=min(v.serial_distance_min for v in verdicts),
        trajectory=None,
        reason=(f'{program.source}: accepted: {n} segments in {motions} motions, '
                f'{len(z_moves)} Z moves, {sum(s.kind == StepKind.PAUSE for s in steps)} '
                f'pauses, dwells {dwell_time:.3f} s'
                + (f', {streamed} motions timed in stretches ahead of them' if streamed
                   else f', {duration:.3f} s' if timed else '')
                + (f'; {limited[0].reason.split(", ")[0].replace("accepted: ", "")}'
                   if limited else '')))
    return ProgramPlan(program, points, tuple(steps), summary, feed_times, z_moves,
                       dwell_time), summary


def dwell_rest_from(previous: Optional[Step], motion_end, motion_sent, dwell_end, now):
    """When the machine came to rest before the step after ``previous`` (one clock, any unit).

    A dwell counts from there: from the follower's stamp of the end of the
    motion before it (``motion_end``, if it is that motion's: not before
    ``motion_sent``, when it was sent), from the end of the dwell before it
    (``dwell_end``), else from ``now`` (after a pause, at the start).
    """
    kind = None if previous is None else previous.kind
    if kind == StepKind.MOTION and motion_end is not None and motion_end >= motion_sent:
        return min(motion_end, now)
    if kind == StepKind.DWELL and dwell_end is not None:
        return min(dwell_end, now)
    return now


class ProgramRun:
    """The run of a certified program, step by step (ik_node drives it).

    ``advance()`` moves to the next step and returns it (None at the end);
    the driver then publishes a motion, waits a dwell, or waits for the
    operator (``resume()``).  ``motion_ended()`` / ``stopped()`` report
    what the follower did with the motion.
    """

    def __init__(self, plan: ProgramPlan):
        self.plan = plan
        self.index = -1
        self.state = ProgramState.IDLE
        self.line = plan.program.start_line
        self.dwell_end = math.nan  # clock time (s) the running dwell ends
        self.stopped_line = 0
        self.stop_reason = ''  # why the motion was ended, if not by the operator or a fault
        # The motion after the running dwell is already with the follower,
        # stamped to start at the dwell's end: advance() must not send it again.
        self.prestarted = False
        self._timelines = {}  # id(step) -> Timeline of a motion timed in stretches

    def add_chunk(self, step: Step, chunk) -> None:
        """A next chunk of ``step``'s motion was timed (its verdict has a stream).

        The line shown while it runs and the plan's per-feed times follow it.
        """
        timeline = self._timelines.get(id(step))
        if timeline is None:
            timeline = self._timelines[id(step)] = Timeline(step.verdict.trajectory)
        timeline.add(chunk)
        _add_feed_times(self.plan.feed_times, self.plan.program, chunk, step.first, step.last,
                        step.approach)

    @property
    def step(self) -> Optional[Step]:
        """The current step (None before the first and after the last)."""
        steps = self.plan.steps
        return steps[self.index] if 0 <= self.index < len(steps) else None

    @property
    def run_state(self) -> RunState:
        """Spindle, coolant and tool now."""
        step = self.step
        if step is not None:
            return step.state
        steps = self.plan.steps
        return steps[-1].state if self.index >= len(steps) and steps else RunState()

    @property
    def next_step(self) -> Optional[Step]:
        """The step after the current one (None at the end)."""
        steps = self.plan.steps
        return steps[self.index + 1] if -1 <= self.index < len(steps) - 1 else None

    def motion_after_dwells(self):
        """(the motion after the running dwell and any dwells right after it, their seconds).

        (None, seconds) when no motion follows them (a pause, the end).
        """
        steps, k, seconds = self.plan.steps, self.index, 0.0
        while 0 <= k < len(steps) and steps[k].kind == StepKind.DWELL:
            seconds += steps[k].seconds
            k += 1
        after = steps[k] if 0 <= k < len(steps) else None
        return (after if after is not None and after.kind == StepKind.MOTION else None), seconds

    def advance(self, now: float, rest_from: Optional[float] = None) -> Optional[Step]:
        """Go to the next step (at clock time ``now``, s); the new step or None when done.

        :param rest_from: Clock time (s) the machine came to rest before a
            dwell (the end of the motion before it, the end of the dwell
            before it): the dwell ends its G4 P after that, not after ``now``
            (which comes later by the messages' hops and the driver's tick).
        """
        self.prestarted = False
        self.index += 1
        step = self.step
        if step is None:
            self.state = ProgramState.DONE
            return None
        self.line = step.line
        if step.kind == StepKind.MOTION:
            self.state = ProgramState.RUNNING
        elif step.kind == StepKind.DWELL:
            self.state = ProgramState.DWELL
            self.dwell_end = (now if rest_from is None else rest_from) + step.seconds
        elif step.kind == StepKind.PAUSE:
            self.state = ProgramState.PAUSED
        else:
            self.state = ProgramState.DONE
            self.index = len(self.plan.steps)
        return step

    def dwell_over(self, now: float) -> bool:
        """A dwell is running and its time is up."""
        return self.state == ProgramState.DWELL and now >= self.dwell_end

    def on_path_time(self, path_time: float) -> int:
        """The follower's path time (s) of the running motion: the line run (kept)."""
        step = self.step
        # No path time (nothing plays: a status between two motions, or
        # after a stop) keeps the line last run.
        if self.state == ProgramState.RUNNING and step is not None and math.isfinite(path_time):
            self.line = step.line_at(self.plan.program, path_time,
                                     self._timelines.get(id(step)))
        return self.line

    @property
    def moving(self) -> bool:
        """A motion of the program is with the follower (running, or prestarted in a dwell)."""
        return self.state == ProgramState.RUNNING or (
            self.state == ProgramState.DWELL and self.prestarted)

    def stopped(self, reason: str = '') -> int:
        """The running motion was ended by a stop or a fault (why, if not the operator's).

        :return: The line to resume from.
        """
        self.prestarted = False
        self.state = ProgramState.STOPPED
        self.stopped_line = self.line
        self.stop_reason = reason
        return self.line

    @property
    def active(self) -> bool:
        """The program has not ended (running, dwell, paused or stopped)."""
        return self.state in (ProgramState.RUNNING, ProgramState.DWELL, ProgramState.PAUSED,
                              ProgramState.STOPPED)
