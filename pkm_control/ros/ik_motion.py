"""ik_node's motion bookkeeping (plain Python, no ROS): running, windows, the planner.

:class:`MotionWatch`: ik_node answers BUSY, and refuses parameter changes,
while a motion it published runs: until its planned end, and for as long
after as ``trajectory_status`` says moving, paused (a feed hold, a late
window) or stopping (:data:`pkm_control.contract.BUSY_STATES`); a state that
ends a motion (holding, fault: :data:`~pkm_control.contract.ENDING_STATES`),
or idle after moving, ends it earlier.  A motion it did not publish (that
of an ik_node before a restart) keeps it BUSY too while the follower says
moving or stopping (:data:`FOREIGN_BUSY_STATES`).

:class:`WindowFeed`: the windows of the admitted motion still to publish,
paced by the follower's path time (``trajectory_status`` ``path_time`` and
``path_time_end``).

:class:`JogRun`: a continuous jog's windows, released only up to the
deadline its messages set (the last one's time plus ``jog_timeout``).

:class:`PlanWorker`: one thread that plans one request at a time, off the
executor thread, and hands each result back through a callback.
"""

from __future__ import annotations

import bisect
import dataclasses
import functools
import math
import queue
import threading
import time
from typing import NamedTuple, Optional

from pkm_control.contract import BUSY_STATES, ENDING_STATES, SETPOINT_DEPTH, TrajectoryState
from pkm_control.planning.profiles import TimingError
from pkm_control.planning.verdict import join_samples
from pkm_control.runtime.config import TRAJECTORY_NODE_SPECS, JointLimits
from pkm_control.runtime.feed import segment_peaks
from pkm_control.runtime.setpoint import SetpointTrajectory
from pkm_control.runtime.windows import stop_along_needs

__all__ = ['STATUS_FRESH', 'FOREIGN_BUSY_STATES', 'END_MATCH', 'MAX_SCALE', 'DELIVERY_TIMEOUT',
           'TIMED_AHEAD', 'MotionWatch', 'WindowFeed', 'ChunkResult', 'TimingAhead', 'JogRun',
           'PlanWorker']

# Path time (s) of a motion timed in stretches that ik_node keeps timed
# ahead of the follower's path time (a chunk is some 4096 pieces: seconds to
# tens of seconds of motion, timed in a fraction of a second).
TIMED_AHEAD = 20.0
# After the planned end, a motion still counts as running for as long as
# trajectory_status (fresher than this, s) says moving, paused or stopping.
STATUS_FRESH = 1.0
# trajectory_status path_time_end this close (s) to the end of the windows
# published: the follower holds all of them.  Knots are >= 0.2 ms apart, so
# one microsecond tells windows apart and covers the decimal round trip.
END_MATCH = 1e-6
# A motion this node did not publish (an ik_node's before a restart,
# setpoints from elsewhere) that the follower reports in one of these states
# (fresher than STATUS_FRESH) makes a request BUSY: planned from where the
# tool is now, the follower would join it from where the tool has moved on
# meanwhile, a join no guard certified.  Paused is not: the tool stands
# where the new plan starts.
FOREIGN_BUSY_STATES = frozenset({TrajectoryState.MOVING, TrajectoryState.STOPPING})
# Largest feed scale the trajectory node plays at (feed_override's top): a
# jog's path time is extrapolated at no more than this.
MAX_SCALE = 1.5
# Path time (s) by which the windows handed out should pass the follower's
# path_time_needed: that need grows with its path time (at most MAX_SCALE
# s per second) and trajectory_status comes every 0.1 s at its default
# status_rate, so a window sent this much ahead arrives before it is needed.
NEED_AHEAD = 0.5
# Windows handed out after one trajectory_status at most.  The setpoints'
# publisher and the trajectory node's queue keep the last SETPOINT_DEPTH
# messages: a burst of more overwrites one not yet delivered, the follower
# refuses every later one (CONTINUATION_MISMATCH) and stops where what it
# holds ends, for good (seen when path_time_needed asked for 30 s of windows
# at once).  The next status, once the follower holds these, brings more.
MAX_WINDOWS_AT_ONCE = SETPOINT_DEPTH // 2


# A motion's first message the follower has not taken (trajectory_status
# neither busy nor holding it: path_time_end) this long (s) after it was
# published, while its statuses say idle, was lost: DDS had not matched the
# trajectory node's subscription yet (a restarted node; a killed one stays
# matched until its lease runs out).  Longer than the trajectory node's
# PAIRING_GRACE (4 s), for which it may hold a message from a publisher the
# graph does not name yet.  Never sent again blindly: played late, or twice,
# it would join from wherever the tool is then, a move nobody certified.
DELIVERY_TIMEOUT = 6.0


@dataclasses.dataclass
class _Motion:
    end: float                 # planned end (monotonic s)
    seen_moving: bool = False  # trajectory_status said moving, paused or stopping since
    refused_before: Optional[int] = None  # the follower's setpoints_refused when published
    first_end: float = math.nan  # path time (s) where its first message ends
    sent: float = 0.0          # when the first message was published (monotonic s)
    taken: bool = False        # a status showed the follower busy with it or holding it


class MotionWatch:
    """The running motion, if any, and the trajectory node's latest state.

    :param clock: Monotonic time (s).
    """

    def __init__(self, clock=time.monotonic):
        self._clock = clock
        self._motion = None
        self.state = ''                 # the latest trajectory_status state ('' if none)
        self.state_received = -math.inf  # when it came (monotonic s)
        self.refused_count = None        # the latest setpoints_refused (None if unknown)
        self.refused = False             # the last motion ended because it was refused

    def started(self, duration: float, first_end: float = math.nan) -> None:
        """A motion of ``duration`` (s) was published now.

        :param first_end: Path time (s) where its first message ends (NaN:
            not watched for delivery, a jog's renewals are its own check).
        """
        now = self._clock()
        self._motion = _Motion(now + duration, refused_before=self.refused_count,
                               first_end=first_end, sent=now)
        self.refused = False

    def extend(self, duration: float) -> None:
        """The running motion is now planned to last ``duration`` (s) from its publication."""
        if self._motion is not None:
            self._motion.end = self._motion.sent + duration

    def lost(self) -> bool:
        """True once the first message counts as lost (see DELIVERY_TIMEOUT).

        The latest trajectory_status, fresh, says idle, and no status since
        the first message was published showed the follower busy with it or
        holding it, DELIVERY_TIMEOUT s on.
        """
        motion, now = self._motion, self._clock()
        return not (motion is None or motion.taken or math.isnan(motion.first_end)
                    or self.state != TrajectoryState.IDLE
                    or now - self.state_received >= STATUS_FRESH
                    or now - motion.sent < DELIVERY_TIMEOUT)

    def give_up(self) -> None:
        """The motion never reached the follower (:meth:`lost`): it no longer runs."""
        self._motion = None

    def cut(self) -> None:
        """The motion was ended before its planned end (a jog no longer renewed).

        It runs on for as long as ``trajectory_status`` says moving, paused
        or stopping (the stop along the path), as after a planned end.
        """
        if self._motion is not None:
            self._motion.end = min(self._motion.end, self._clock())

    def on_state(self, state: str, refused: Optional[int] = None,
                 path_time_end: float = math.nan) -> bool:
        """``trajectory_status`` reported ``state`` (a TrajectoryState value).

        :param refused: Its ``setpoints_refused`` count, if it has one.
        :param path_time_end: Its ``path_time_end`` (s; NaN when it holds
            no setpoint): the end of the first message means it holds it.
        :return: True if this state ended the motion (a stop, a fault, idle
            after moving, or idle with a refusal counted since the motion was
            published: the follower refused it, ``refused`` is then True;
            without this a refused first message, WINDOW_TOO_SHORT, left the
            windows pending and every request BUSY for good).
        """
        self.state, self.state_received = state, self._clock()
        if refused is not None:
            self.refused_count = refused
        if self._motion is None:
            return False
        if state in BUSY_STATES or abs(path_time_end - self._motion.first_end) <= END_MATCH:
            self._motion.taken = True
        before = self._motion.refused_before
        if state == TrajectoryState.IDLE and refused is not None and before is not None \
                and refused > before and not self._motion.seen_moving:
            self._motion = None
            self.refused = True
            return True
        if state in BUSY_STATES:
            self._motion.seen_moving = True
        elif state in ENDING_STATES or (state == TrajectoryState.IDLE
                                        and self._motion.seen_moving):
            self._motion = None
            return True
        return False

    def busy(self) -> bool:
        """True while the motion runs (see the module docstring)."""
        now = self._clock()
        if self._motion is None:
            return self._foreign_busy(now)
        if now < self._motion.end:
            return True
        if self.state in BUSY_STATES and now - self.state_received < STATUS_FRESH:
            return True
        if not self._motion.taken and not math.isnan(self._motion.first_end) \
                and now - self.state_received < STATUS_FRESH:
            return True  # a follower talks but was not seen taking it: lost() will tell
        self._motion = None
        return self._foreign_busy(now)

    def _foreign_busy(self, now: float) -> bool:
        return self.state in FOREIGN_BUSY_STATES and now - self.state_received < STATUS_FRESH

    def reason(self) -> str:
        """Why a request is refused while busy, in words."""
        if self._motion is None:
            return (f'the trajectory node is {self.state} with a motion this node did not '
                    f'publish (one of an ik_node before a restart, or setpoints from '
                    f'elsewhere); wait for it or stop it')
        remaining = max(0.0, self._motion.end - self._clock()) if self._motion else 0.0
        return (f'a motion is running (planned end in {remaining:.3f} s, trajectory_status '
                f'{self.state or "unknown"}); wait for it or stop it')


@functools.lru_cache(maxsize=4)
def _joint_limits(max_velocity: tuple, max_acceleration: tuple, max_jerk: tuple) -> JointLimits:
    # Built once per set of limits, not per motion: JointLimits checks each field.
    return JointLimits(max_velocity, max_acceleration, max_jerk)


def stop_rule(max_velocity, max_acceleration, max_jerk, control_rate: float,
              feed_override: float):
    """The trajectory node's test of an open first message, as a predicate on JointSamples.

    True if the samples last longer than a stop along them needs
    (:func:`pkm_control.runtime.windows.stop_along_needs`) at the scale the
    trajectory node would start them at, from its ``control_rate`` (Hz)
    and ``feed_override`` as its latest ``trajectory_status`` reports them.

    :param max_velocity: Per joint (m/s), and the accelerations (m/s^2) and jerks (m/s^3).
    """
    period = 1.0 / control_rate
    limits = _joint_limits(tuple(max_velocity), tuple(max_acceleration), tuple(max_jerk))

    def long_enough(samples) -> bool:
        moving = bool(samples.velocities[0].any() or samples.accelerations[0].any())
        scale = max(feed_override, 1.0 if moving else 0.0)
        setpoint = SetpointTrajectory(samples.times, samples.positions, samples.velocities,
                                      None, samples.accelerations)
        needed = stop_along_needs(setpoint, segment_peaks(setpoint), limits, period, scale)
        return float(samples.times[-1] - samples.times[0]) > needed
    return long_enough


# What stop_rule assumes of a trajectory node not heard from yet: its defaults.
FOLLOWER_DEFAULTS = {spec.name: spec.default for spec in TRAJECTORY_NODE_SPECS
                     if spec.name in ('control_rate', 'feed_override')}


class WindowFeed:
    """The windows of one admitted motion, handed out as the follower needs them.

    Before any ``trajectory_status`` of this motion, :meth:`first` gives
    the first window (and the second if the first is shorter than
    ``lead``).  Then each status whose ``path_time_end`` is the end of what
    was handed out (the follower holds all of it) and leaves less than
    ``lead`` of path time to play gives windows until ``lead`` is covered
    again or none is left.  A motion timed ahead in stretches
    (:class:`~pkm_control.planning.stretches.MotionStream`) gets the windows
    of each new chunk with :meth:`extend`; if the rest cannot be timed,
    :meth:`close` says so, and the motion ends where the follower has
    :meth:`stalled`.

    :param windows: A :class:`~pkm_control.planning.windows.Windows`.
    :param lead: Path time (s) the follower should hold ahead of its path time.
    """

    def __init__(self, windows, lead: float, long_enough=None):
        self._lead = lead
        self._long_enough = long_enough
        self.closed = ''            # why no window follows those pending ('' while some may)
        self._pending = []          # windows (JointSamples) not handed out, in order
        self._handed_end = math.nan  # path time (s) where the handed-out windows end
        self.extend(windows)

    def extend(self, windows) -> None:
        """Append the windows (:class:`~pkm_control.planning.windows.Windows`) of a next chunk."""
        self._pending.extend(windows.window(k) for k in range(len(windows)))

    @property
    def pending(self) -> int:
        """Windows not handed out yet."""
        return len(self._pending)

    @property
    def handed_end(self) -> float:
        """Path time (s) where the windows handed out so far end (NaN if none)."""
        return self._handed_end

    def first(self) -> list:
        """What to publish with the verdict: one message (JointSamples), the lead and a window.

        One message, not several: the trajectory node judges a new motion
        by its first message alone (an open one must be long enough to stop
        along, WINDOW_TOO_SHORT), and where the setpoint uses a joint limit
        fully that stop takes seconds of path time.
        """
        windows = self._pending
        last = 0
        while last + 1 < len(windows) and \
                _end(windows[last]) < self._lead + _end(windows[0]):
            last += 1
        # An open first message shorter than a stop along it is refused
        # (WINDOW_TOO_SHORT); it grows, doubling, until it is not or closes.
        while last + 1 < len(windows) and self._long_enough is not None \
                and not self._long_enough(join_samples(windows[:last + 1])):
            last = min(2 * last + 1, len(windows) - 1)
        taken = [join_samples(windows[:last + 1])]
        del windows[:last + 1]
        self._handed_end = _end(taken[0])
        return taken

    def on_status(self, state: str, path_time: float, path_time_end: float,
                  late: bool = False, needed: float = math.nan) -> list:
        """The windows to publish after a ``trajectory_status`` (path times in s).

        ``needed``: ``path_time_needed``, the path time up to which the
        follower must hold the motion not to stop on its own (NaN: it does
        not say); windows are handed out until it is passed by NEED_AHEAD
        as well as ``lead`` covered, since the follower's stop bound may
        exceed ``lead`` (where the stretch ahead uses a limit fully, the
        feed scale has little budget to slow down with).  ``late``: the
        follower stops on the path for want of a window all the same
        (``pause_code`` WINDOW_LATE); it gets the next one whatever the
        lead says.  At most MAX_WINDOWS_AT_ONCE at a time.
        """
        if (not self.pending or math.isnan(self._handed_end) or state not in BUSY_STATES
                or not abs(path_time_end - self.handed_end) <= END_MATCH):
            return []
        windows = self._pending
        count = 1 if late else 0
        while count < min(len(windows), MAX_WINDOWS_AT_ONCE):
            end = self._handed_end if count == 0 else _end(windows[count - 1])
            if end - path_time >= self._lead and not end < needed + NEED_AHEAD:  # NaN: none
                break
            count += 1
        return self._take(count)

    def drop(self) -> None:
        """Hand out nothing more (the motion was stopped or replaced)."""
        self._pending.clear()

    def close(self, reason: str) -> None:
        """No window will follow those pending: the rest of the motion cannot be timed (why)."""
        self.closed = reason

    def stalled(self, state: str, path_time_end: float, late: bool) -> bool:
        """True once a closed feed's follower has stopped at the end of its last window.

        It stands still on the path, paused for want of a window
        (``late``: ``pause_code`` WINDOW_LATE) that will not come: the
        motion ends there.
        """
        return (bool(self.closed) and not self._pending and late
                and state == TrajectoryState.PAUSED
                and abs(path_time_end - self._handed_end) <= END_MATCH)

    def _take(self, count):
        taken = self._pending[:count]
        del self._pending[:count]
        if taken:
            self._handed_end = _end(taken[-1])
        return taken


def _end(window) -> float:
    return float(window.times[-1])


class ChunkResult(NamedTuple):
    """A chunk of a motion timed ahead (:class:`TimingAhead`), back on the executor thread."""

    ahead: 'TimingAhead'
    chunk: Optional[object]   # JointSamples, None when the motion was timed to its end
    error: Optional[Exception]  # the TimingError that ended the timing, if one did
    seconds: float            # wall time of the job (s)


class TimingAhead:
    """The rest of a motion timed in stretches: a chunk at a time, ahead of the follower.

    ik_node runs :meth:`job` on its worker whenever :meth:`due`; each chunk's
    windows are appended to the motion's :class:`WindowFeed`.  If the
    timing falls behind, the follower runs out of windows and stops on the
    path (``pause_code`` WINDOW_LATE) until the next one comes; if it fails
    (a TimingError), what was timed is all that runs.

    :param stream: The verdict's :class:`~pkm_control.planning.stretches.MotionStream`.
    :param step: The program step whose motion it is, or None.
    :param ahead: Path time (s) to keep timed ahead of the follower's.
    """

    def __init__(self, stream, step=None, ahead: float = None):
        self.stream = stream
        self.step = step
        self.ahead = TIMED_AHEAD if ahead is None else ahead
        self.path_time = 0.0   # the follower's latest path time (s)
        self.chunks = 1        # the verdict's first one
        self.seconds = 0.0     # wall time spent timing (s)

    def due(self) -> bool:
        """Another chunk is to be timed now."""
        return not self.stream.done and self.stream.duration - self.path_time < self.ahead

    def job(self):
        """A job for the worker: time the next chunk, return a :class:`ChunkResult`."""
        def run():
            began = time.perf_counter()
            try:
                chunk, error = self.stream.next_chunk(), None
            except TimingError as failure:
                chunk, error = None, failure
            return ChunkResult(self, chunk, error, time.perf_counter() - began)
        return run

    def took(self, result: ChunkResult) -> None:
        """Count a finished job."""
        self.chunks += result.chunk is not None
        self.seconds += result.seconds


class JogRun:
    """A continuous jog's windows, released while its messages keep coming.

    The whole move (to the work area's edge) is planned once and cut into
    short windows; a window is handed out only if it ends within the path
    time the trajectory node will reach by the deadline (the last message's
    time plus ``timeout``): the follower's path time now, estimated from its
    latest ``trajectory_status`` for this motion (``path_time`` moved on at
    its ``feed_scale``, 0 before the first), plus the time left to the
    deadline (plus, with ``stop_time``, the least path time the follower's
    stop counts on).  So by the deadline the follower has begun its stop on
    the path before the open end (WINDOW_LATE), if no new window came: it
    is at rest within ``timeout`` plus its stop after the last message,
    even if nothing more comes from here.  :meth:`renew` moves
    the deadline on; nothing is planned again.

    :param key: What identifies the jog (frame, vx, vy, vz): a message with the
        same key renews it.
    :param windows: The motion's :class:`~pkm_control.planning.windows.Windows`.
    :param timeout: jog_timeout (s).
    :param now: Monotonic time (s) of the message that started it.
    :param stop_time: See :meth:`release`; None: nothing beyond the deadline's path time.
    """

    def __init__(self, key, windows, timeout: float, now: float, stop_time=None):
        self.key = key
        self._windows = windows
        self.timeout = timeout
        self.deadline = now + timeout
        self._next = 0
        self._ends = [windows.end_time(k) for k in range(len(windows))]
        samples, bounds = windows.samples, windows.bounds
        self._end_speeds = [samples.velocities[bounds[k + 1]] for k in range(len(windows))]
        self._stop_time = stop_time
        self._anchor = None  # (path_time s, feed_scale, when monotonic s) of a status of ours

    @property
    def pending(self) -> int:
        """Windows not handed out yet."""
        return len(self._windows) - self._next

    def renew(self, now: float) -> None:
        """A message with the same velocity came at ``now``: the deadline moves on."""
        self.deadline = max(self.deadline, now + self.timeout)

    def expired(self, now: float) -> bool:
        """True once the deadline has passed (no message within ``timeout``)."""
        return now >= self.deadline

    def on_status(self, state: str, path_time: float, path_time_end: float, scale: float,
                  now: float) -> None:
        """A ``trajectory_status``: kept as the path time's anchor if it is this motion's.

        It is when its ``path_time_end`` is the end of a window handed out
        (the follower holds this motion up to there).
        """
        if not (self._next and math.isfinite(path_time) and math.isfinite(path_time_end)):
            return
        k = bisect.bisect_left(self._ends, path_time_end - END_MATCH, 0, self._next)
        if k < self._next and abs(self._ends[k] - path_time_end) <= END_MATCH:
            moving = state == TrajectoryState.MOVING and math.isfinite(scale)
            self._anchor = (path_time, min(max(scale, 0.0), MAX_SCALE) if moving else 0.0,
                            now)

    def path_time(self, now: float) -> float:
        """The follower's path time (s) at ``now``, estimated (see the class docstring)."""
        if self._anchor is None:
            return 0.0
        tau, scale, when = self._anchor
        return tau + max(now - when, 0.0) * scale

    def release(self, now: float) -> list:
        """The windows to publish now, as one message (a list of 0 or 1 JointSamples).

        The first release always hands out at least the first window (a new
        motion needs one).  With ``stop_time`` (scale, joint speeds (n,)) ->
        s, a lower bound of the path time the follower's stop counts on
        (:func:`pkm_control.planning.jog.stop_path_time`), a window may end
        that much beyond: the follower still begins its stop by the
        deadline, and holds that much more path against a late message.
        """
        horizon = self.path_time(now) + (self.deadline - now)
        scale = 1.0 if self._anchor is None else self._anchor[1]
        last = self._next
        while last < len(self._ends) and self._ends[last] <= horizon + (
                0.0 if self._stop_time is None
                else self._stop_time(scale, self._end_speeds[last])):
            last += 1
        if self._next == 0:
            last = max(last, 1)
        if last == self._next:
            return []
        taken = [self._windows.window(self._next, last - 1)]
        self._next = last
        return taken

    def drop(self) -> None:
        """Hand out nothing more."""
        self._next = len(self._windows)


class PlanWorker:
    """One daemon thread running one job at a time; results through ``done``.

    :param done: Called on the worker thread after each job, with no
        argument; it wakes the executor (ik_node hands it a task), which
        then takes the result with :meth:`result`.
    """

    def __init__(self, done):
        self._done = done
        self._jobs = queue.SimpleQueue()
        self._results = queue.SimpleQueue()
        self._running = False
        threading.Thread(target=self._loop, name='ik_node planner', daemon=True).start()

    @property
    def running(self) -> bool:
        """A job was submitted and its result not taken yet."""
        return self._running

    def submit(self, job) -> None:
        """Run ``job()`` on the worker; refused (RuntimeError) while one runs."""
        if self._running:
            raise RuntimeError('a plan is running')
        self._running = True
        self._jobs.put(job)

    def result(self):
        """The finished job's return value, or None if there is none yet.

        :raises Exception: what the job raised (a bug), on the caller's
            thread, as if the job had run there.
        """
        try:
            value, error = self._results.get_nowait()
        except queue.Empty:
            return None
        self._running = False
        if error is not None:
            raise error
        return value

    def _loop(self):
        while True:
            job = self._jobs.get()
            try:
                self._results.put((job(), None))
            except Exception as error:  # noqa: BLE001 - re-raised by result()
                self._results.put((None, error))
            self._done()
