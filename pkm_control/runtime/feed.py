"""Feed hold and override on the path: the playback clock tau and its scale s (no ROS).

Playback samples the setpoint q(tau) at the setpoint time tau, and tau
advances by the feed scale s (tau' = s; s = 1 plays the setpoint as
timed).  The joint state commanded is then

    v = q' s,   a = q'' s^2 + q' s',   j = q''' s^3 + 3 q'' s s' + q' s''

(q', q'', q''' derivatives by tau).  :class:`FeedScale` drives s with a
1-DOF Ruckig profile on the velocity interface: Ruckig's position is tau,
its velocity s, its acceleration s' and its jerk s''; so tau is the exact
integral of s and s', s'' are bounded by Ruckig's acceleration and jerk
limits, which are set every cycle from the setpoint's peaks ahead
(:func:`scale_bounds`):

    |s'|  <= s1 = min_j (A_j - P2_j s_hi^2) / P1_j
    |s''| <= s2 = min_j (J_j - P3_j s_hi^3 - 3 P2_j s_hi s1) / P1_j

(s1 lowered where it would leave s2 less than half of (J_j - P3_j s_hi^3) / P1_j:
a large s' with a small s'' stops slower than a balanced pair)

with P1, P2, P3 the peaks of |q'|, |q''|, |q'''| per joint over the stretch
of the setpoint a change of s can cover (a window from tau, long enough for
s to go from s_hi to 0 with the bounds of that same window: a fixed point),
and s_hi = max(s, target), so that every s the profile passes through is
covered; a change in progress keeps its bounds.  Where the setpoint itself
uses a limit fully, a change waits (s steady) if the budget comes back within
BUDGET_WAIT; otherwise the budget is floored at SCALE_BUDGET_FLOOR of the
limit, so that a hold always progresses (the stream then passes the limit by
at most that fraction).  Above 100 % the
target is capped where the window ahead would pass a limit at that scale:
s <= V / P1, sqrt(A / P2), cbrt(J / P3).

:func:`segment_peaks` gives the per-segment peaks of a cubic Hermite
setpoint, and :func:`limit_verdict` refuses, on receipt, a setpoint whose
peaks pass the limits by more than LIMIT_ALLOWANCE.
"""

from __future__ import annotations

import bisect
import math

import numpy as np
from ruckig import ControlInterface, InputParameter, OutputParameter, Result, Ruckig

from pkm_control.outcome import OK, Outcome
from pkm_control.runtime.codes import FollowerCode

__all__ = ['FeedScale', 'SegmentPeaks', 'segment_peaks', 'limit_verdict', 'scale_bounds',
           'stop_span', 'LIMIT_ALLOWANCE', 'SCALE_BUDGET_FLOOR', 'MAX_SCALE_RATE']

# A setpoint may ask for the joint limits times (1 + this) (round-off of
# whoever planned it); beyond, it is refused.  The per-cycle limit check
# allows the same.
LIMIT_ALLOWANCE = 0.01
# Least share of a limit given to changing the scale where the setpoint
# already uses the limit fully (so that a hold always makes progress).
SCALE_BUDGET_FLOOR = 1e-3
# A change of s reversed while s' is large brakes s' with this much more
# s'' than it needs to stay inside [0, the last goal] (Ruckig's rounding).
BRAKE_FLOOR_SLACK = 1e-6
# ... once what it needs exceeds the bound by this fraction (below it, s
# passes its bound by at most this share of what is left: nothing).
BRAKE_FLOOR_TRIGGER = 1e-3
# Bounds of s' (1/s) and s'' (1/s^2) where no joint moves.
MAX_SCALE_RATE = 1e3
# A change of s that would find no budget where it starts (the setpoint
# uses a limit fully there) waits, s steady, for the budget to come back if
# it does within this much setpoint time (s): waiting keeps the joints within
# their limits exactly.  Longer saturated stretches (a path at a limit
# throughout) get SCALE_BUDGET_FLOOR instead, so that a hold progresses.
BUDGET_WAIT = 0.2
# Rounds of widening the window of a change of s (then the rest of the setpoint).
HORIZON_ROUNDS = 64
# A scale this close to its target counts as there (s has no unit).
SCALE_SETTLED = 1e-9
QUANTITIES = ('velocity', 'acceleration', 'jerk')


class SegmentPeaks:
    """Per-segment peaks |q'|, |q''|, |q'''| of a setpoint, and their suffix maxima.

    :param peaks: (3, M, n) array: quantity (velocity m/s, acceleration
        m/s^2, jerk m/s^3), segment, joint; or a callable giving it, called
        when the peaks are first needed (:meth:`resolve`).
    :param times: The knot times (s), M + 1.
    :param jumps: Optional (M - 1, n) acceleration jumps at interior knots
        (m/s^2) of a C1 (cubic) setpoint; None for a C2 one.
    :param hull: Optional (3, M, n) bounds never below the peaks (the
        Bernstein hulls: cheaper, looser), for :func:`limit_verdict`.
    """

    def __init__(self, peaks, times, jumps=None, hull=None):
        self._source = peaks
        self._peaks = self._suffix = None
        self.times = list(times)
        self.jumps = jumps
        self.hull = hull
        if not callable(peaks):
            self.resolve()

    @property
    def ready(self) -> bool:
        """True once the peaks are computed."""
        return self._peaks is not None

    def resolve(self) -> None:
        """Compute the peaks (if given as a callable) and their suffix maxima, once."""
        if self._peaks is None:
            source = self._source
            self._peaks = np.asarray(source() if callable(source) else source, dtype=float)
            # suffix[:, i] = max over segments i.. (the whole rest of the setpoint).
            self._suffix = np.maximum.accumulate(self._peaks[:, ::-1], axis=1)[:, ::-1].copy()

    @property
    def peaks(self) -> np.ndarray:
        """(3, M, n) peaks (computed on first use)."""
        self.resolve()
        return self._peaks

    @property
    def suffix(self) -> np.ndarray:
        """(3, M, n): suffix[:, i] = the peaks over segments i to the end."""
        self.resolve()
        return self._suffix

    def segment(self, tau: float) -> int:
        """Index of the segment containing setpoint time ``tau`` (s), clamped."""
        i = bisect.bisect_right(self.times, tau) - 1
        return min(max(i, 0), self.peaks.shape[1] - 1)

    def rest(self, tau: float):
        """(3, n) peaks over the setpoint from ``tau`` (s) to its end."""
        return self.suffix[:, self.segment(tau)]

    def window(self, tau: float, end: float):
        """(3, n) peaks over the segments that [tau, end] (s) touches."""
        i, k = self.segment(tau), self.segment(end)
        if k <= i:
            return self.peaks[:, i]
        return self.peaks[:, i:k + 1].max(axis=1)


def segment_peaks(setpoint) -> SegmentPeaks:
    """The peaks of ``setpoint`` (a SetpointTrajectory), per segment.

    Uses the setpoint's own ``segment_peaks()`` ((3, M, n) array) when it has
    one (the quintic setpoints), computed when first needed, with its
    ``hull_peaks()`` for :func:`limit_verdict`; otherwise the cubic Hermite
    of the knots: |q'| at the ends and the vertex, |q''| at the ends, |q'''|
    constant.
    """
    own = getattr(setpoint, 'segment_peaks', None)
    if own is not None:
        return SegmentPeaks(own, setpoint.times, hull=setpoint.hull_peaks())
    t = np.asarray(setpoint.times, dtype=float)
    q = np.asarray(setpoint.positions, dtype=float)
    v = np.asarray(setpoint.velocities, dtype=float)
    if len(t) < 2:
        return SegmentPeaks(np.zeros((3, 1, q.shape[-1])), [0.0, 0.0])
    h = np.diff(t)[:, None]
    m0, m1 = h * v[:-1], h * v[1:]
    a = 2.0 * (q[:-1] - q[1:]) + m0 + m1
    b = 3.0 * (q[1:] - q[:-1]) - 2.0 * m0 - m1
    speed = np.maximum(np.abs(v[:-1]), np.abs(v[1:]))
    with np.errstate(invalid='ignore', divide='ignore'):
        f = np.where(np.abs(a) > 1e-300, -b / (3.0 * a), -1.0)
    inside = (f > 0.0) & (f < 1.0)
    f = np.where(inside, f, 0.0)
    vertex = np.abs((3.0 * a * f + 2.0 * b) * f + m0) / h
    speed = np.where(inside, np.maximum(speed, vertex), speed)
    start_acc, end_acc = 2.0 * b / h ** 2, (6.0 * a + 2.0 * b) / h ** 2
    accel = np.maximum(np.abs(start_acc), np.abs(end_acc))
    jerk = np.abs(6.0 * a) / h ** 3
    jumps = np.abs(start_acc[1:] - end_acc[:-1])
    return SegmentPeaks(np.stack([speed, accel, jerk]), t.tolist(), jumps)


def limit_verdict(config, peaks: SegmentPeaks) -> Outcome:
    """OK, or BEYOND_LIMITS naming the joint, quantity, value, limit and place.

    A peak above the limit times (1 + LIMIT_ALLOWANCE) is refused; so is,
    for a cubic setpoint, a jump in acceleration at a knot larger than the
    jerk limit can make in one control period.  Hull bounds (``peaks.hull``)
    within the limits settle it without computing the peaks.
    """
    limits = config.limits
    bounds = (limits.max_velocity, limits.max_acceleration, limits.max_jerk)
    grace = 1.0 + LIMIT_ALLOWANCE
    if peaks.hull is not None and peaks.jumps is None and not peaks.ready:
        if (peaks.hull.max(axis=1) <= np.asarray(bounds, dtype=float) * grace).all():
            return OK
    for k, (quantity, bound) in enumerate(zip(QUANTITIES, bounds)):
        for j, name in enumerate(config.joint_names):
            values = peaks.peaks[k, :, j]
            i = int(np.argmax(values))
            if values[i] > bound[j] * grace:
                return Outcome(FollowerCode.BEYOND_LIMITS,
                               f'{name} {quantity} {values[i]:.6g} exceeds max_joint_{quantity} '
                               f'{bound[j]:g} (+{100 * LIMIT_ALLOWANCE:g} %) between '
                               f'points[{i}] and points[{i + 1}]')
    if peaks.jumps is not None and len(peaks.jumps):
        for j, name in enumerate(config.joint_names):
            step = limits.max_jerk[j] * config.control_period * grace
            i = int(np.argmax(peaks.jumps[:, j]))
            if peaks.jumps[i, j] > step:
                return Outcome(FollowerCode.BEYOND_LIMITS,
                               f'{name} acceleration jumps by {peaks.jumps[i, j]:.6g} m/s^2 at '
                               f'points[{i + 1}]: max_joint_jerk {limits.max_jerk[j]:g} allows '
                               f'{step:.6g} m/s^2 per control period')
    return OK


def scale_bounds(limits, peaks, s_hi: float, floor: float = SCALE_BUDGET_FLOOR):
    """(s1, s2): bounds of |s'| (1/s) and |s''| (1/s^2) keeping the joints in their limits.

    :param limits: The JointLimits.
    :param peaks: (3, n) peaks |q'|, |q''|, |q'''| per joint of the stretch.
    :param s_hi: The largest scale the change passes through.
    :param floor: Least share of a limit given to the change (0: none).
    """
    s1 = s2 = MAX_SCALE_RATE
    for j in range(len(limits.max_velocity)):
        p1, p2, p3 = peaks[0][j], peaks[1][j], peaks[2][j]
        if p1 <= 0.0:
            continue
        a, jerk = limits.max_acceleration[j], limits.max_jerk[j]
        budget = a - p2 * s_hi * s_hi
        if p2 > 0.0 and s_hi > 0.0:
            # s' uses jerk too (3 q'' s s'): leave s'' at least half of what is left.
            budget = min(budget, p1 * (jerk - p3 * s_hi ** 3) / (6.0 * p2 * s_hi))
        s1 = min(s1, max(budget, floor * a) / p1)
    for j in range(len(limits.max_velocity)):
        p1, p2, p3 = peaks[0][j], peaks[1][j], peaks[2][j]
        if p1 <= 0.0:
            continue
        jerk = limits.max_jerk[j]
        s2 = min(s2, max(jerk - p3 * s_hi ** 3 - 3.0 * p2 * s_hi * s1,
                         floor * jerk) / p1)
    return s1, s2


def scale_cap(limits, peaks) -> float:
    """Largest scale at which the stretch with these (3, n) peaks stays within the limits."""
    cap = math.inf
    for j in range(len(limits.max_velocity)):
        p1, p2, p3 = peaks[0][j], peaks[1][j], peaks[2][j]
        if p1 > 0.0:
            cap = min(cap, limits.max_velocity[j] / p1)
        if p2 > 0.0:
            cap = min(cap, math.sqrt(limits.max_acceleration[j] / p2))
        if p3 > 0.0:
            cap = min(cap, (limits.max_jerk[j] / p3) ** (1.0 / 3.0))
    return cap


class FeedScale:
    """The playback clock: tau, s, s' (1-DOF Ruckig, velocity interface).

    :param period: The control period (s).
    """

    def __init__(self, period: float):
        self._dt = period
        self._otg = Ruckig(1, period)
        inp = InputParameter(1)
        inp.control_interface = ControlInterface.Velocity
        inp.max_velocity = [1e9]
        inp.max_acceleration = [MAX_SCALE_RATE]
        inp.max_jerk = [MAX_SCALE_RATE]
        inp.target_velocity = [1.0]
        inp.target_acceleration = [0.0]
        self._inp, self._out = inp, OutputParameter(1)
        self.target = 1.0      # the scale asked for (override, or 0 on hold / stop)
        self.goal = 1.0        # the target after the cap above 100 %
        self.bounds = (MAX_SCALE_RATE, MAX_SCALE_RATE)
        # Setpoint time (s) the change of s in progress has been bounded up
        # to: its window never shrinks while s changes (see _horizon).
        self._reach = None
        self._s_hi = 0.0       # the s_hi the bounds in force were computed for
        # The highest goal of the change of s in progress: a reversal (s' > 0,
        # target below s) turns s back before it, never above (_brake_floor).
        self._ceiling = 1.0

    @property
    def period(self) -> float:
        """The control period (s)."""
        return self._dt

    @property
    def tau(self) -> float:
        """Setpoint time (s) of the current command."""
        return self._inp.current_position[0]

    @property
    def scale(self) -> float:
        """The feed scale s of the current command."""
        return self._inp.current_velocity[0]

    @property
    def rate(self) -> float:
        """The rate of the scale, s' (1/s)."""
        return self._inp.current_acceleration[0]

    def start(self, tau: float, scale: float) -> None:
        """Play from setpoint time ``tau`` (s) at ``scale``, steady."""
        inp = self._inp
        inp.current_position = [tau]
        inp.current_velocity = [scale]
        inp.current_acceleration = [0.0]
        self._reach = None
        self._ceiling = scale

    def settled(self) -> bool:
        """True when s is at its goal and not changing."""
        return (abs(self.scale - self.goal) <= SCALE_SETTLED
                and abs(self.rate) <= SCALE_SETTLED)

    def advance(self, limits, peaks: SegmentPeaks) -> None:
        """One control period: bounds from the peaks ahead, then tau, s, s' move on."""
        inp = self._inp
        tau, s = self.tau, self.scale
        target = self.target
        if target > 1.0:
            # Above 100 %: no faster than the stretch ahead allows (never
            # below 100 %, which the setpoint was accepted for).
            reach = self._horizon(limits, peaks, tau, max(s, target))
            target = max(1.0, min(target, scale_cap(limits, peaks.window(tau, reach))))
        self.goal = target
        if abs(self.rate) <= SCALE_SETTLED:
            self._ceiling = max(s, target)  # a change begins: its own goal
        elif target > self._ceiling:
            self._ceiling = target  # never lowered while s changes
        if self.settled() and s == target:
            inp.current_position = [tau + s * self._dt]
            self._reach = None
            return
        s_hi = max(s, target)
        if abs(self.rate) <= SCALE_SETTLED and self._must_wait(limits, peaks, tau, s_hi):
            inp.current_position = [tau + s * self._dt]
            inp.current_acceleration = [0.0]
            return
        s1, s2 = self._brake_floor(*self.change_bounds(limits, peaks, tau, s_hi))
        self.bounds = (s1, s2)
        inp.max_acceleration = [s1]
        inp.max_jerk = [s2]
        inp.target_velocity = [target]
        result = self._otg.update(inp, self._out)
        if result not in (Result.Working, Result.Finished):
            raise ValueError(f'feed scale update returned {result!r}')
        self._out.pass_to_input(inp)
        if result == Result.Finished:
            inp.current_velocity = [target]
            inp.current_acceleration = [0.0]

    def change_bounds(self, limits, peaks, tau: float, s_hi: float):
        """(s1, s2) for a change of s through at most s_hi from setpoint time ``tau`` (s)."""
        if (self._reach is not None and abs(self.rate) > SCALE_SETTLED
                and s_hi <= self._s_hi and tau < self._reach):
            # A change in progress keeps the bounds it started with (its
            # window covers it, reversed once): new ones, of a window moved
            # on, could lie below the s' already reached.
            return self.bounds
        self._reach = self._horizon(limits, peaks, tau, s_hi)
        self._s_hi = s_hi
        return scale_bounds(limits, peaks.window(tau, self._reach), s_hi)

    def _brake_floor(self, s1: float, s2: float):
        """(s1, s2) raised to what brings the current s' to 0 with s inside [0, ceiling].

        Braking s' with s'' at most s2 moves s on by s'^2 / (2 s2) first.
        Bounds that shrank while s' was large (a stretch using a limit fully
        entering the window: floored bounds) would carry s past the last
        goal, or below 0 (the path played backwards; seen: a hold, a resume
        and a hold again within 60 ms on a setpoint at 90 % of its limits
        ran s down to -199).  Either breaks the limits far more than the
        s'' needed to stop the change in time.
        """
        s, rate = self.scale, self.rate
        if abs(rate) <= SCALE_SETTLED:
            return s1, s2
        room = s if rate < 0.0 else self._ceiling - s
        need = rate * rate / (2.0 * max(room, SCALE_SETTLED))
        if need <= s2 * (1.0 + BRAKE_FLOOR_TRIGGER):
            # A profile braking with s2 already (a stop's own end) needs
            # just s2: left alone, to Ruckig's rounding.
            return s1, s2
        return max(s1, abs(rate)), need * (1.0 + BRAKE_FLOOR_SLACK)

    def _must_wait(self, limits, peaks, tau: float, s_hi: float) -> bool:
        """True if the segment at ``tau`` leaves no budget and one within BUDGET_WAIT does."""
        return self._budget_back(limits, peaks, tau, s_hi) > tau

    def _budget_back(self, limits, peaks, tau: float, s_hi: float) -> float:
        """Setpoint time (s) from which a change of s starts: ``tau``, or the wait's end."""
        i = peaks.segment(tau)
        if min(scale_bounds(limits, peaks.peaks[:, i], s_hi, floor=0.0)) > 0.0:
            return tau
        for k in range(i + 1, peaks.peaks.shape[1]):
            if peaks.times[k] - tau > BUDGET_WAIT:
                return tau
            if min(scale_bounds(limits, peaks.peaks[:, k], s_hi, floor=0.0)) > 0.0:
                return peaks.times[k]
        return tau

    def stop_span(self, limits, peaks: SegmentPeaks) -> float:
        """Path time (s) a stop along the path begun now covers at most (see stop_span).

        The peaks counted are those of twice the stretch the stop's own
        bounds would cover (:meth:`_horizon`): a limit used further on does
        not slow a stop here, as it does not in :meth:`advance`.
        """
        tau, s = self.tau, self.scale
        in_force = self.bounds if self._reach is not None and abs(self.rate) > SCALE_SETTLED \
            else None
        far = tau + 2.0 * (self._horizon(limits, peaks, tau, s) - tau)
        return stop_span(limits, peaks, tau, s, self.rate, self._dt, in_force, far)

    def clone(self) -> 'FeedScale':
        """A copy of this clock (tau, s, s', target, the change's bounds), to look ahead with."""
        other = FeedScale(self._dt)
        for name in ('current_position', 'current_velocity', 'current_acceleration'):
            setattr(other._inp, name, list(getattr(self._inp, name)))
        other.target, other.goal, other.bounds = self.target, self.goal, self.bounds
        other._reach, other._s_hi, other._ceiling = self._reach, self._s_hi, self._ceiling
        return other

    def _horizon(self, limits, peaks, tau: float, s_hi: float) -> float:
        """Setpoint time (s) up to which a change of s through s_hi may reach.

        With bounds (s1, s2) a change from s_hi to 0 takes at most
        s_hi / s1 + s1 / s2 (+ a period); tau moves on by at most s_hi times
        that, twice over so that a change reversed midway (a resume during
        the slow-down of a hold) stays inside.  The bounds are those of the
        stretch covered, found by iteration: from the current segment (or the
        reach of the change in progress: its window never shrinks, so its
        bounds never drop under an s' already reached), widen the window to
        the reach its own bounds give until the peaks no longer grow (each
        round adds a segment or ends).  Bounding by the whole rest of the
        setpoint instead lets a limit used far ahead (its final deceleration)
        floor the budget, and a stop barely slows down.
        """
        end = tau if self._reach is None else max(tau, self._reach)
        window = peaks.window(tau, end)
        for _ in range(HORIZON_ROUNDS):
            s1, s2 = scale_bounds(limits, window, s_hi)
            end = max(end, tau + 2.0 * s_hi * (s_hi / s1 + s1 / s2 + 2.0 * self._dt))
            wider = peaks.window(tau, end)
            if np.array_equal(wider, window):
                return end
            window = wider
        s1, s2 = scale_bounds(limits, peaks.rest(tau), s_hi)
        return max(end, tau + 2.0 * s_hi * (s_hi / s1 + s1 / s2 + 2.0 * self._dt))


def stop_span(limits, peaks: SegmentPeaks, tau: float, scale: float, rate: float,
              period: float, in_force=None, far=None) -> float:
    """Path time (s) that bringing the scale to 0 from (``scale``, ``rate``) covers at most.

    An upper bound on what :meth:`FeedScale.advance` does with target 0 from
    setpoint time ``tau`` (s): its bounds (s1, s2) are those of a window
    from tau, so at least those of a wider one: [tau, ``far``] (s), or the
    rest of the setpoint (:meth:`SegmentPeaks.rest`) with ``far`` None; at
    s_hi = ``scale`` as it uses them; or the bounds ``in_force`` of a change
    in progress, which it keeps.  The scale
    peaks at s_pk = s + max(s', 0)^2 / (2 s2) and reaches 0 within
    |s'| / s2 (s' to 0) plus s_pk / s1 + s1 / s2 (s' reaching s1) or
    2 sqrt(s_pk / s2) (not reaching it), plus 2 periods; a wait for budget
    (BUDGET_WAIT of setpoint time) is added where the rest has none at all.
    With the rest of the setpoint, the bound only decreases as tau advances
    at a steady scale (the rest shrinks); with a window, it may grow where a
    stretch nearer a limit enters it, at least half the window ahead.

    :param period: The control period (s).
    :param in_force: (s1, s2) of a change of s in progress, or None.
    :param far: End (s) of the stretch whose peaks count, or None: the rest.
    """
    rest = peaks.rest(tau) if far is None else peaks.window(tau, far)
    s1, s2 = scale_bounds(limits, rest, scale)
    if in_force is not None:
        s1, s2 = min(s1, in_force[0]), min(s2, in_force[1])
    # The 1-DOF Ruckig that drives the scale to 0 may end a hair below it
    # (-1e-15): a negative peak would take the square root below apart.
    peak = max(scale, 0.0) + max(rate, 0.0) ** 2 / (2.0 * s2)
    # The deceleration from (peak, 0): trapezoidal if s' reaches s1, else triangular.
    slowing = peak / s1 + s1 / s2 if peak * s2 >= s1 * s1 else 2.0 * math.sqrt(peak / s2)
    span = peak * (abs(rate) / s2 + slowing + 2.0 * period)
    if min(scale_bounds(limits, rest, scale, floor=0.0)) <= 0.0:
        span += BUDGET_WAIT
    return span
