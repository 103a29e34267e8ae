"""The guard: admit a tool target or a polyline tool path as a whole, or reject it.

Plain numpy and Ruckig, no ROS.  A motion is the straight move from the
current tool position (the *start*) to a target, or the polyline start ->
pose 0 -> pose 1 -> ...; segment k ends at path pose k (a target is
segment 0).  Everything here is in the workpiece frame {w} of the
machine's :class:`~pkm_control.kinematics.WorkArea` unless said otherwise.

:meth:`Guard.plan` checks the whole motion before anything may move and
either rejects it with a :class:`Verdict` carrying a stable :class:`Code`,
a reason naming the quantity and its bound, and the first offending
sample; or admits it and returns the time-parameterised joint trajectory
(:class:`JointSamples`: times, slider positions and velocities).  Errors
are values: nothing here raises on bad input.

Conservative sampling
---------------------
Samples are spaced at most ``sample_spacing`` along every piece of the
executed path (see Blending: the segments, or the straight pieces and the
blend curves that replace the corners), and each interval between
neighbouring samples is *certified*: the measures are shown to stay within
their bounds everywhere in between, not only at the samples.  The bounds on
how fast they can change come from the strut angles theta_i (P = C_i + L
e(theta_i)), with c_i = |cos(theta_i - alpha_i)| = |B_ii| / L the serial
distance of leg i; sigma and ds are path lengths (arc lengths on a blend):

1. Moving the tool by ds along any path turns strut i by at most
   |dtheta_i| <= ds / (L c_i)  (solve dP = drho_i u_i + L dtheta_i e_i^perp).
2. Hence |dc_i| <= |dtheta_i| <= ds / (L c_i), i.e. d(c_i^2)/ds >= -2/L, and the
   serial distance c = min_i c_i obeys, a path length sigma from a sample,
   c(sigma) >= c_lo = sqrt(c0^2 - 2 sigma / L).
3. The parallel distance |sin(theta_1 - theta_2)| changes by at most
   |dtheta_1| + |dtheta_2| <= 2 ds / (L c); integrated with (2):
   drop <= 2 (c0 - c_lo).
4. A slider moves by |drho_i| <= ds / c_i; integrated: <= L (c0 - c_lo).
   Along a path of curvature kappa also |rho_i''| <= 1 / (L c^3) + kappa / c
   (the straight-line term b^2 L^2 / r^3 with r = L c_i, from the closed-form
   IK, plus grad(rho_i) . kappa n with |grad rho_i| = 1 / c_i), so between two
   samples h apart rho_i stays within h^2 / 8 times that bound of the chord
   between them (kappa: the blend's proven curvature bound, 0 on a line);
   the guard uses whichever of the two bounds certifies.
5. J^-1 = B^-1 A has rows e_i^T / c_i, so it depends on the strut angles
   only; d(e_i / c_i)/dtheta_i has norm 1 / c_i^2, so ||dJ^-1|| <=
   sqrt(2) ds / (L c^3) and (Weyl) its singular values mu = 1/lambda move
   by at most sqrt(2) (1 / c_lo - 1 / c0).
6. The work area is a convex rectangle.  A straight piece is inside when
   its samples are.  A blend lies in the triangle of its corner V and its
   two ends (pkm_control.planning.blending), so it is inside when they are: its
   ends are samples, and its corner is checked too (a corner outside the
   work area is rejected even if its blend would cut inside it: the
   program asks for that point).  So a blend never leaves the work area
   when the programmed corner lies in it; it can, unlike the polyline,
   cross a lambda or margin bound, which the certification along it finds.

Every point of an interval of length h lies within sigma = h/2 of one of
its ends, plus ``chord_tolerance`` for the trajectory node's interpolation
between setpoints (which keeps the tool within that distance of the
checked path; the sliders' range is instead checked on that
interpolation exactly, see Timing).  So a sample must clear its bound by
the change (2)-(5) allow over sigma.  An interval whose ends do not is
subdivided (up to ``REFINE_DEPTH`` times by ``REFINE_FACTOR``) until it is
certified, a sample really violates a bound, or it cannot be certified
(an end closer to a bound than the chord tolerance alone allows), which
rejects it too: the guard never admits what it could not prove.  The
lambda bounds therefore need a little headroom where a design puts lambda
exactly on them (the YAML start values: 0.1 %).

Blending
--------
With ``blend_tolerance`` = 0 (the default) the tool stops exactly at every
vertex.  With ``blend_tolerance`` > 0 every corner turning by at most
``blend_max_angle`` is replaced by a G2 blend curve that stays within
``blend_tolerance`` of the corner and of the polyline and uses at most
half of each adjacent segment (:mod:`pkm_control.planning.blending`); collinear
vertices need none; sharper corners and the end of the path stay exact
stops.  The verdict's ``index`` counts samples along the executed path
and ``segment`` names the pose whose vertex (a blend) or incoming segment
(a line) holds the offender.

Timing
------
The tool speed along the path is planned between stops (the start, the
end, unblended corners) in *zones*: runs of pieces whose speed caps agree
within ``ZONE_TOLERANCE`` (a line: the feed; a blend: the feed and
sqrt(max_tool_acceleration / kappa_max), so that the normal acceleration
stays within the limit).  Zones meet at knots with zero path acceleration,
whose speeds come from a forward and a backward pass (a jerk-limited speed
change from v0 to v1 needs the distance (v0 + v1) / 2 times |v1 - v0| / a
+ a / j, or times 2 sqrt(|v1 - v0| / j) below a^2 / j); each zone is one
jerk-limited Ruckig profile (offline ``calculate``) from its start to its
end speed with its cap, ``max_tool_acceleration`` and ``max_tool_jerk``
along the path.  With exact stops every zone is a segment and its profile
a rest-to-rest one.  The joint rates follow exactly from the path
derivatives of the closed-form IK: rho_dot = rho' s_dot, rho_ddot = rho''
s_dot^2 + rho' s_ddot, rho_dddot = rho''' s_dot^3 + 3 rho'' s_dot s_ddot +
rho' s_dddot, with rho' = J^-1 t and the curvature and its derivative in
rho'' and rho'''.  They are evaluated on a dense grid of every phase and
of every blend; where a joint limit would be exceeded the pieces concerned
are slowed by the time scaling that brings their worst ratio back to 1
(velocity ~ 1/k, acceleration ~ 1/k^2, jerk ~ 1/k^3, applied to their cap
and limits: exact for Ruckig's time-optimal profile of a lone zone), with
``LIMIT_MARGIN`` for what lies between grid points, and planned again;
after ``TIMING_ROUNDS`` rounds a motion between two stops that still
exceeds a limit is slowed as a whole by that time scaling, which is exact.
The setpoints are then placed at the profile's phase boundaries and the
pieces' ends and refined until the cubic Hermite interpolation of
(position, velocity) between them, mapped through the direct kinematics,
stays within ``chord_tolerance`` of the planned tool point (checked at
three interior points of every interval), and the interpolated sliders
stay in [0, joint_range] (exact extrema of each cubic, as the trajectory
node checks them).  All zones are timed at once (numpy over zones).
"""

from __future__ import annotations

import dataclasses
import enum
import math
from typing import Optional

import numpy as np

from pkm_control import kinematics as kin
from pkm_control.planning.blending import ARC_CELLS, BLEND, blend_polyline
from pkm_control.interpolation import hermite_range, hermite_range_pairs
from pkm_control.kinematics import PointStatus

__all__ = ['Code', 'CODE_DESCRIPTIONS', 'GuardConfig', 'JointSamples', 'Verdict', 'Guard',
           'resolve_frame', 'ToolState', 'hermite_range', 'REFINE_DEPTH', 'REFINE_FACTOR',
           'LIMIT_MARGIN', 'BLEND_MAX_ANGLE_LIMIT']

# Certification refinement: an uncertified interval is cut into
# REFINE_FACTOR pieces, at most REFINE_DEPTH times (1 mm -> 0.5 nm, below the
# kinematics' joint-range tolerance of 1e-9 L).
REFINE_FACTOR = 8
REFINE_DEPTH = 7
# Joint-rate limits are verified on grid points; the feed is scaled to leave
# this relative margin for the rates between them (they change by far less
# than 1 % between grid points spaced sample_spacing apart).
LIMIT_MARGIN = 0.01
# Grid points per profile phase for the joint-rate verification (at least),
# and per blend (its curvature, hence the joint rates, change along it).
PHASE_POINTS = 16
BLEND_POINTS = ARC_CELLS + 1
# Rounds of local slowing before a motion between stops is slowed as a whole.
TIMING_ROUNDS = 6
# Consecutive pieces whose speed caps agree within this fraction share one
# zone (one profile at the lowest cap): fewer knots at zero acceleration.
ZONE_TOLERANCE = 0.03
# The blend speed cap keeps kappa v^2 this far below max_tool_acceleration
# (kappa_max is sampled on SHAPE_POINTS points of the blend).
KAPPA_MARGIN = 0.01
# The passes aim for this fraction of a zone's length, so that Ruckig's
# profile between the knot speeds surely exists.
PASS_SLACK = 1e-6
# Factors on a zone's acceleration and jerk limits tried in turn when Ruckig
# fails (the passes leave PASS_SLACK for them).
RUCKIG_RETRIES = (1.0, 1.0 - 1e-9, 1.0 - 1e-8, 1.0 - 1e-7)
# Zones shorter than this (m) are crossed at constant speed: Ruckig cannot
# time such a sliver between two different speeds reliably.
TINY_ZONE = 1e-6
# Largest blend_max_angle (rad): blending a near reversal makes no sense.
BLEND_MAX_ANGLE_LIMIT = 3.0
# Segments shorter than this fraction of L are dropped as duplicate vertices.
MIN_SEGMENT = 1e-9
# The time at a path coordinate: bisection to 2^-12 of a phase, then Newton
# steps in that bracket (quadratic: far below 1e-12 s).
TIME_BISECTIONS = 12
TIME_NEWTON = 4
# Setpoints of one zone closer in time than this (s) are one.
MIN_SETPOINT_STEP = 1e-9
# Chord refinement rounds and the interior fractions the chord is checked at.
CHORD_ROUNDS = 12
CHORD_FRACTIONS = np.array([0.25, 0.5, 0.75])

_SQRT2 = math.sqrt(2.0)


class Code(str, enum.Enum):
    """Stable verdict codes (the value is the UPPER_SNAKE string)."""

    OK = 'OK'
    MISSING_COORDINATE = 'MISSING_COORDINATE'
    NON_FINITE = 'NON_FINITE'
    UNKNOWN_FRAME = 'UNKNOWN_FRAME'
    EMPTY_PATH = 'EMPTY_PATH'
    DEGENERATE_PATH = 'DEGENERATE_PATH'
    INVALID_FEED_RATE = 'INVALID_FEED_RATE'
    TOO_MANY_SAMPLES = 'TOO_MANY_SAMPLES'
    OUTSIDE_WORK_AREA = 'OUTSIDE_WORK_AREA'
    NO_IK_SOLUTION = 'NO_IK_SOLUTION'
    OUTSIDE_JOINT_RANGE = 'OUTSIDE_JOINT_RANGE'
    OTHER_ASSEMBLY_MODE = 'OTHER_ASSEMBLY_MODE'
    NEAR_SERIAL_SINGULARITY = 'NEAR_SERIAL_SINGULARITY'
    NEAR_PARALLEL_SINGULARITY = 'NEAR_PARALLEL_SINGULARITY'
    LAMBDA_ABOVE_MAX = 'LAMBDA_ABOVE_MAX'
    LAMBDA_BELOW_MIN = 'LAMBDA_BELOW_MIN'
    TIMING_FAILED = 'TIMING_FAILED'
    # Produced by the node, listed here so that one table holds every code.
    NO_FEEDBACK = 'NO_FEEDBACK'
    BUSY = 'BUSY'

    def __str__(self):
        return self.value


CODE_DESCRIPTIONS = {
    Code.OK: 'admitted; the trajectory is in the verdict (feed_limited says whether '
             'joint limits lowered the feed)',
    Code.MISSING_COORDINATE: 'a point is missing or does not have two coordinates',
    Code.NON_FINITE: 'a coordinate (or the start) is NaN or infinite',
    Code.UNKNOWN_FRAME: 'frame_id is neither the workpiece frame (or empty) nor the base frame',
    Code.EMPTY_PATH: 'the path has no poses',
    Code.DEGENERATE_PATH: 'the motion has no length: every pose is at the start',
    Code.INVALID_FEED_RATE: 'the feed rate is not a finite number > 0',
    Code.TOO_MANY_SAMPLES: 'the check needs more than max_samples samples, or the '
                           'trajectory more than max_setpoints setpoints',
    Code.OUTSIDE_WORK_AREA: 'a sample lies outside the work area [0, width] x [0, height]',
    Code.NO_IK_SOLUTION: 'a sample is farther than the strut length from a rail',
    Code.OUTSIDE_JOINT_RANGE: 'a sample needs a slider outside [0, joint_range]',
    Code.OTHER_ASSEMBLY_MODE: 'a sample is reachable only in the other assembly mode',
    Code.NEAR_SERIAL_SINGULARITY: 'serial distance below serial_margin (at a sample, or '
                                  'not certified between samples)',
    Code.NEAR_PARALLEL_SINGULARITY: 'parallel distance below parallel_margin (at a '
                                    'sample, or not certified between samples)',
    Code.LAMBDA_ABOVE_MAX: 'lambda1 above lambda_max (at a sample, or not certified '
                           'between samples)',
    Code.LAMBDA_BELOW_MIN: 'lambda2 below lambda_min (at a sample, or not certified '
                           'between samples)',
    Code.TIMING_FAILED: 'Ruckig or the setpoint refinement failed (reason says how)',
    Code.NO_FEEDBACK: 'no recent joint_states with both joint names, or their direct '
                      'kinematics failed: the start is unknown',
    Code.BUSY: 'a motion is running; nothing was published',
}

# Per-sample checks in the order they are reported when several fail at once.
_SAMPLE_CODES = (Code.OUTSIDE_WORK_AREA, Code.NO_IK_SOLUTION, Code.OUTSIDE_JOINT_RANGE,
                 Code.OTHER_ASSEMBLY_MODE, Code.NEAR_SERIAL_SINGULARITY,
                 Code.NEAR_PARALLEL_SINGULARITY, Code.LAMBDA_ABOVE_MAX, Code.LAMBDA_BELOW_MIN)
# Certification failures possible for samples that pass every point check.
_CERT_CODES = (Code.OUTSIDE_JOINT_RANGE, Code.NEAR_SERIAL_SINGULARITY,
               Code.NEAR_PARALLEL_SINGULARITY, Code.LAMBDA_ABOVE_MAX, Code.LAMBDA_BELOW_MIN)


def _check_positive(name, value, unit):
    if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0.0):
        raise ValueError(f'{name} must be a finite number > 0 {unit}, got {value!r}')


@dataclasses.dataclass(frozen=True)
class GuardConfig:
    """Bounds, margins, sampling and limits of the guard (validated on creation).

    :param lambda_min: Lower bound on lambda2 along the motion, in (0, lambda_max).
    :param lambda_max: Upper bound on lambda1 along the motion.
    :param parallel_margin: Least parallel distance |det A| / L^2 (= |sin| of the
        strut angle), in [0, 1).
    :param serial_margin: Least serial distance min_i |B_ii| / L, in [0, 1).
    :param sample_spacing: Largest check-sample spacing along a segment (m), > 0.
    :param chord_tolerance: Largest distance (m) between the interpolated
        setpoints' tool point and the planned one, > 0.
    :param feed_rate: Tool speed along the path (m/s), > 0.
    :param max_tool_acceleration: Tool acceleration limit along the path (m/s^2).
    :param max_tool_jerk: Tool jerk limit along the path (m/s^3).
    :param max_joint_velocity: Per-slider limits (m/s), two values > 0.
    :param max_joint_acceleration: Per-slider limits (m/s^2).
    :param max_joint_jerk: Per-slider limits (m/s^3).
    :param max_samples: Most check samples a motion may need.
    :param max_setpoints: Most setpoints a trajectory may have.
    :param blend_tolerance: Largest distance (m) of a corner blend from the
        corner, >= 0; 0 stops exactly at every vertex.
    :param blend_max_angle: Corners turning by more than this (rad, in [0,
        BLEND_MAX_ANGLE_LIMIT]) stop exactly even when blending.
    :raises ValueError: naming the field and its bound.
    """

    lambda_min: float = 1.0 / 3.0
    lambda_max: float = 3.0
    parallel_margin: float = 0.1
    serial_margin: float = 0.1
    sample_spacing: float = 1e-3
    chord_tolerance: float = 1e-6
    feed_rate: float = 0.05
    max_tool_acceleration: float = 0.5
    max_tool_jerk: float = 5.0
    max_joint_velocity: tuple = (0.5, 0.5)
    max_joint_acceleration: tuple = (2.0, 2.0)
    max_joint_jerk: tuple = (20.0, 20.0)
    max_samples: int = 500_000
    max_setpoints: int = 50_000
    blend_tolerance: float = 0.0
    blend_max_angle: float = math.pi / 3.0

    def __post_init__(self):
        for name in ('lambda_min', 'lambda_max', 'parallel_margin', 'serial_margin',
                     'sample_spacing', 'chord_tolerance', 'feed_rate',
                     'max_tool_acceleration', 'max_tool_jerk', 'blend_tolerance',
                     'blend_max_angle'):
            value = getattr(self, name)
            if isinstance(value, int) and not isinstance(value, bool):
                object.__setattr__(self, name, float(value))
        for name, unit in (('lambda_min', ''), ('lambda_max', ''), ('sample_spacing', 'm'),
                           ('chord_tolerance', 'm'), ('feed_rate', 'm/s'),
                           ('max_tool_acceleration', 'm/s^2'), ('max_tool_jerk', 'm/s^3')):
            _check_positive(name, getattr(self, name), unit)
        if not self.lambda_min < self.lambda_max:
            raise ValueError(f'lambda_min ({self.lambda_min!r}) must be < lambda_max '
                             f'({self.lambda_max!r})')
        for name in ('parallel_margin', 'serial_margin'):
            value = getattr(self, name)
            if not (isinstance(value, float) and 0.0 <= value < 1.0):
                raise ValueError(f'{name} must be in [0, 1), got {value!r}')
        value = self.blend_tolerance
        if not (isinstance(value, float) and math.isfinite(value) and value >= 0.0):
            raise ValueError(f'blend_tolerance must be a finite number >= 0 m, got {value!r}')
        value = self.blend_max_angle
        if not (isinstance(value, float) and 0.0 <= value <= BLEND_MAX_ANGLE_LIMIT):
            raise ValueError(f'blend_max_angle must be in [0, {BLEND_MAX_ANGLE_LIMIT}] rad, '
                             f'got {value!r}')
        for name, unit in (('max_joint_velocity', 'm/s'), ('max_joint_acceleration', 'm/s^2'),
                           ('max_joint_jerk', 'm/s^3')):
            values = tuple(float(v) for v in getattr(self, name))
            if len(values) != 2 or not all(math.isfinite(v) and v > 0.0 for v in values):
                raise ValueError(f'{name} must be two finite values > 0 {unit}, '
                                 f'got {list(values)!r}')
            object.__setattr__(self, name, values)
        for name in ('max_samples', 'max_setpoints'):
            value = getattr(self, name)
            if not (isinstance(value, int) and value >= 2):
                raise ValueError(f'{name} must be an integer >= 2, got {value!r}')

    def replace(self, **changes) -> 'GuardConfig':
        """A copy with some fields changed, validated again."""
        return dataclasses.replace(self, **changes)


@dataclasses.dataclass(frozen=True)
class JointSamples:
    """An admitted motion as setpoints (N >= 2), strictly increasing in time.

    :param times: Time from start (s), (N,), times[0] = 0.
    :param positions: Slider positions rho (m), (N, 2).
    :param velocities: Slider velocities (m/s), (N, 2); zero at the start,
        at every stop (every corner with exact stops) and at the end.
    :param accelerations: Slider accelerations (m/s^2), (N, 2), of the planned
        motion (not published: the trajectory node interpolates position and
        velocity).
    :param tool_points: Planned tool points in {w} (m), (N, 2).
    :param segments: Index of the path pose whose vertex (a blend) or incoming
        segment holds each setpoint's tool point, (N,).
    """

    times: np.ndarray
    positions: np.ndarray
    velocities: np.ndarray
    accelerations: np.ndarray
    tool_points: np.ndarray
    segments: np.ndarray


@dataclasses.dataclass(frozen=True)
class Verdict:
    """The guard's answer to one target or path.

    ``index`` counts check samples along the whole executed motion (0 is
    the start; each piece adds ceil(length / sample_spacing) samples equally
    spaced in arc length and ending at its end; with exact stops the pieces
    are the segments, ending at their poses); for an offence found by
    refinement between two samples it is the sample after it, and ``x``,
    ``y`` are the exact offending point; for a blended corner outside the
    work area it is the blend's first sample and ``x``, ``y`` the corner.
    ``segment`` is the index of the path pose whose vertex (a blend) or
    incoming segment holds the offender.  Input errors (no sample involved)
    have index -1 and ``segment`` the offending pose (-1 if none).  The
    measures are over the check samples of the admitted motion; for a
    rejection, over the samples up to and including the offending one (NaN
    where there were none).  ``blended_corners`` and ``exact_stops`` (the
    end included) describe the executed path.
    """

    code: Code
    reason: str
    request: str = 'tool_path'
    index: int = -1
    segment: int = -1
    x: float = math.nan
    y: float = math.nan
    lambda_min_seen: float = math.nan
    lambda_max_seen: float = math.nan
    parallel_distance_min: float = math.nan
    serial_distance_min: float = math.nan
    feed_rate: float = math.nan
    feed_rate_requested: float = math.nan
    feed_limited: bool = False
    limiting: str = ''
    peak_speed: float = math.nan
    duration: float = math.nan
    path_length: float = math.nan
    check_samples: int = 0
    chord_error_max: float = math.nan
    blended_corners: int = 0
    exact_stops: int = 0
    trajectory: Optional[JointSamples] = None

    @property
    def accepted(self) -> bool:
        return self.code == Code.OK

    def key_values(self) -> dict:
        """The diagnostic key/value pairs (strings) of the system contract."""
        def number(value):
            return repr(float(value))
        return {
            'verdict': 'accepted' if self.accepted else 'rejected',
            'code': self.code.value,
            'request': self.request,
            'index': str(int(self.index)),
            'segment': str(int(self.segment)),
            'x': number(self.x),
            'y': number(self.y),
            'lambda_min_seen': number(self.lambda_min_seen),
            'lambda_max_seen': number(self.lambda_max_seen),
            'parallel_distance_min': number(self.parallel_distance_min),
            'serial_distance_min': number(self.serial_distance_min),
            'feed_rate': number(self.feed_rate),
            'feed_rate_requested': number(self.feed_rate_requested),
            'feed_limited': 'true' if self.feed_limited else 'false',
            'limiting': self.limiting,
            'peak_speed': number(self.peak_speed),
            'duration': number(self.duration),
            'path_length': number(self.path_length),
            'check_samples': str(int(self.check_samples)),
            'setpoints': str(0 if self.trajectory is None else len(self.trajectory.times)),
            'chord_error_max': number(self.chord_error_max),
            'blended_corners': str(int(self.blended_corners)),
            'exact_stops': str(int(self.exact_stops)),
        }


@dataclasses.dataclass(frozen=True)
class ToolState:
    """Direct kinematics of measured joints and the measures there.

    ``status`` is a :class:`~pkm_control.kinematics.PointStatus`; the
    point and the measures are NaN when there is no DK solution.
    """

    status: int
    point: np.ndarray          # {w} (m)
    point_base: np.ndarray     # {b} (m)
    lambda1: float
    lambda2: float
    parallel_distance: float
    serial_distance: float
    in_work_area: bool


def resolve_frame(points, frame_id: str, workpiece_frame: str, base_frame: str, work_area):
    """Points in the workpiece frame, or a rejection for an unknown frame.

    :param points: (N, 2) coordinates in frame ``frame_id`` (m).
    :param frame_id: The message's frame; '' means the workpiece frame.
    :return: (points_w, None) or (None, Verdict with code UNKNOWN_FRAME).
    """
    if frame_id in ('', workpiece_frame):
        return np.asarray(points, dtype=float), None
    if frame_id == base_frame:
        return work_area.to_workpiece(np.asarray(points, dtype=float)), None
    return None, Verdict(Code.UNKNOWN_FRAME,
                         f'frame_id {frame_id!r} is neither the workpiece frame '
                         f'{workpiece_frame!r} (or empty) nor the base frame {base_frame!r}')


class _Measures:
    """Per-point measures, columns of one (N, 7) array for cheap gathering."""

    # columns: serial c, parallel, lambda1, lambda2, rho1, rho2, status
    @staticmethod
    def of(ev: kin.Evaluation) -> np.ndarray:
        return np.column_stack([ev.serial_distance, ev.parallel_distance, ev.lambda1,
                                ev.lambda2, ev.joints[:, 0], ev.joints[:, 1],
                                ev.status.astype(float)])


class Guard:
    """Checks and times motions of one machine.

    :param machine: A :class:`~pkm_control.machine.Machine` (geometry and work area).
    :param config: The :class:`GuardConfig`.
    """

    def __init__(self, machine, config: GuardConfig):
        import ruckig  # deferred: the check alone does not need it
        self._ruckig = ruckig
        self.machine = machine
        self.config = config
        self.geometry = machine.geometry
        self.work_area = machine.work_area
        self._otg = ruckig.Ruckig(1)
        self._input = ruckig.InputParameter(1)
        self._trajectory = ruckig.Trajectory(1)

    # ------------------------------------------------------------------ state
    def tool_state(self, joints) -> ToolState:
        """Direct kinematics of slider positions ``joints`` (m) and the measures there."""
        joints = np.asarray(joints, dtype=float).reshape(2)
        point_b, status = kin.direct_kinematics(self.geometry, joints)
        nan = math.nan
        if status not in (PointStatus.OK, PointStatus.OUTSIDE_JOINT_RANGE):
            return ToolState(int(status), np.full(2, nan), np.full(2, nan), nan, nan, nan,
                             nan, False)
        ev = kin.evaluate(self.geometry, point_b[None, :])
        point_w = self.work_area.to_workpiece(point_b)
        return ToolState(int(status), point_w, point_b, float(ev.lambda1[0]),
                         float(ev.lambda2[0]), float(ev.parallel_distance[0]),
                         float(ev.serial_distance[0]),
                         bool(self.work_area.contains(point_w[None, :])[0]))

    # ---------------------------------------------------------------- planning
    def plan_target(self, start, target, feed_rate: Optional[float] = None) -> Verdict:
        """Check and time the straight move from ``start`` to ``target`` ({w}, m)."""
        target = _as_point_list([target]) if target is not None else None
        return self.plan(start, target, feed_rate, request='tool_target')

    def plan_path(self, start, poses, feed_rate: Optional[float] = None) -> Verdict:
        """Check and time the polyline start -> poses[0] -> poses[1] ... ({w}, m)."""
        return self.plan(start, _as_point_list(poses), feed_rate, request='tool_path')

    def check_work_area(self) -> Verdict:
        """Check (without timing) the work area's perimeter and both diagonals.

        The reachable workspace is the image of the joint box, a region
        without holes, so a rectangle whose boundary is admitted lies in it;
        the diagonals are checked as well.  Used by the node at start-up and
        before a geometry change.

        :return: A :class:`Verdict` with request 'work_area' (OK: no trajectory).
        """
        w, h = self.work_area.width, self.work_area.height
        loop = [[w, 0.0], [w, h], [0.0, h], [0.0, 0.0], [w, h], [0.0, h], [w, 0.0]]
        return self.plan([0.0, 0.0], _as_point_list(loop), request='work_area', timed=False,
                         blend=False)

    def check_input(self, vertices, feed_rate=None, request='tool_path') -> Optional[Verdict]:
        """The input checks alone (no start needed): a rejection, or None.

        MISSING_COORDINATE, EMPTY_PATH, NON_FINITE (naming the pose) and
        INVALID_FEED_RATE, in this order.
        """
        feed = self.config.feed_rate if feed_rate is None else feed_rate

        def reject(code, reason, **fields):
            return Verdict(Code(code), reason, request=request, feed_rate_requested=_float(feed),
                           **fields)
        if vertices is None:
            return reject(Code.MISSING_COORDINATE, 'poses: every pose must have two '
                          'coordinates (x, y)')
        vertices = np.asarray(vertices, dtype=float)
        if vertices.size == 0:
            return reject(Code.EMPTY_PATH, 'poses: the path has no poses')
        if vertices.ndim != 2 or vertices.shape[1] != 2:
            return reject(Code.MISSING_COORDINATE, f'poses: expected (x, y) per pose, got an '
                          f'array of shape {vertices.shape}')
        bad = np.flatnonzero(~np.isfinite(vertices).all(axis=1))
        if len(bad):
            j = int(bad[0])
            what = 'target' if request == 'tool_target' else f'pose {j}'
            return reject(Code.NON_FINITE, f'{what}: coordinates {vertices[j].tolist()} are '
                          f'not finite', segment=j, x=vertices[j, 0], y=vertices[j, 1])
        if not (isinstance(feed, (int, float)) and not isinstance(feed, bool)
                and math.isfinite(feed) and feed > 0.0):
            return reject(Code.INVALID_FEED_RATE,
                          f'feed_rate must be a finite number > 0 m/s, got {feed!r}')
        return None

    def plan(self, start, vertices, feed_rate=None, request='tool_path',
             timed: bool = True, blend: bool = True) -> Verdict:
        """Check the motion as a whole; time it if it is admitted.

        :param start: The current tool point (2,) in {w} (m).
        :param vertices: The poses (N, 2) in {w} (m).
        :param feed_rate: Tool speed (m/s); None means ``config.feed_rate``.
        :param request: 'tool_target' or 'tool_path' (copied into the verdict).
        :param timed: False to check only (an admitted verdict then has no
            trajectory).
        :param blend: False to check the polyline itself (exact stops)
            whatever ``config.blend_tolerance`` says.
        :return: A :class:`Verdict`; ``verdict.trajectory`` when admitted.
        """
        cfg = self.config
        feed = cfg.feed_rate if feed_rate is None else feed_rate

        def reject(code, reason, **fields):
            return Verdict(Code(code), reason, request=request, feed_rate_requested=_float(feed),
                           **fields)

        vertices = _as_point_list(vertices)
        rejected = self.check_input(vertices, feed, request)
        if rejected is not None:
            return rejected
        start_arr = _as_point_list([start]) if start is not None else None
        if start_arr is None:
            return reject(Code.MISSING_COORDINATE, 'start: the current tool position must '
                          'have two coordinates (x, y)')
        if not np.isfinite(start_arr).all():
            return reject(Code.NON_FINITE, f'start: the current tool position '
                          f'{start_arr[0].tolist()} is not finite', index=0)
        feed = float(feed)

        min_length = MIN_SEGMENT * self.geometry.strut_length
        starts, ends, poses = _segments(start_arr[0], vertices, min_length)
        if len(poses) == 0:
            what = 'the target is' if request == 'tool_target' else 'every pose is'
            return reject(Code.DEGENERATE_PATH,
                          f'{what} at the start ({start_arr[0, 0]:.6f}, {start_arr[0, 1]:.6f}) m '
                          f'(within {min_length:.1e} m): nothing to move')
        path = blend_polyline(starts, ends, poses, cfg.blend_tolerance if blend else 0.0,
                              cfg.blend_max_angle)

        per_piece = np.maximum(1, np.ceil(path.lengths / cfg.sample_spacing)).astype(np.int64)
        total = 1 + int(per_piece.sum())
        if total > cfg.max_samples:
            return reject(Code.TOO_MANY_SAMPLES,
                          f'the motion ({path.total_length:.4f} m) needs {total} check samples '
                          f'at sample_spacing {cfg.sample_spacing} m, more than max_samples '
                          f'{cfg.max_samples}', path_length=path.total_length)

        offence, grid = self._check(path, per_piece)
        measures = grid['measures']
        last = len(measures) if offence is None else offence['index'] + 1
        seen = _seen(measures[:last])
        common = dict(path_length=path.total_length, check_samples=total,
                      blended_corners=path.blend_count, exact_stops=path.stop_count, **seen)
        if offence is not None:
            return reject(offence['code'], offence['reason'], index=offence['index'],
                          segment=int(path.poses[offence['segment']]),
                          x=float(offence['point'][0]), y=float(offence['point'][1]), **common)
        if not timed:
            return Verdict(Code.OK, f'admitted ({total} samples checked, not timed)',
                           request=request, feed_rate_requested=feed, **common)
        try:
            timing = self._time(path, feed)
        except _TimingError as error:
            return reject(error.code, str(error), **common)
        return Verdict(Code.OK, timing['message'], request=request, index=-1, segment=-1,
                       feed_rate=timing['feed_used'], feed_rate_requested=feed,
                       feed_limited=timing['feed_limited'], limiting=timing['limiting'],
                       peak_speed=timing['peak_speed'],
                       duration=float(timing['samples'].times[-1]),
                       chord_error_max=timing['chord_error'], trajectory=timing['samples'],
                       **common)

    # ------------------------------------------------------------------ check
    def _evaluate(self, points_w):
        ev = kin.evaluate(self.geometry, self.work_area.to_base(points_w))
        return _Measures.of(ev)

    def _sample_codes(self, points_w, m) -> np.ndarray:
        """Index into _SAMPLE_CODES + 1 of the first failing check per point (0 = OK)."""
        cfg = self.config
        status = m[:, 6]
        failing = [
            ~self.work_area.contains(points_w),
            status == PointStatus.NO_IK_SOLUTION,
            status == PointStatus.OUTSIDE_JOINT_RANGE,
            status == PointStatus.OTHER_ASSEMBLY_MODE,
            ~(m[:, 0] >= cfg.serial_margin) | ~(m[:, 0] > 0.0),
            ~(m[:, 1] >= cfg.parallel_margin) | ~(m[:, 1] > 0.0),
            ~(m[:, 2] <= cfg.lambda_max),
            ~(m[:, 3] >= cfg.lambda_min),
        ]
        codes = np.zeros(len(m), dtype=np.int64)
        for k in range(len(failing) - 1, -1, -1):
            codes[failing[k]] = k + 1
        return codes

    def _joints_by_curvature(self, ma, mb, spacing, kappa=0.0) -> np.ndarray:
        """True where the sliders provably stay in range between two samples.

        |rho_i''| <= K = 1 / (L c^3) + kappa / c along a path of curvature at
        most kappa (0 on a straight piece), so rho_i stays within K h^2 / 8
        of the chord between the two samples; with the serial bound of the
        module docstring for c over the interval.  Much tighter than the
        first-order bound where a segment touches a joint limit tangentially
        (as the design's work area does).
        """
        geom = self.geometry
        length = geom.strut_length
        with np.errstate(invalid='ignore', divide='ignore'):
            c_sq = np.minimum(ma[:, 0], mb[:, 0]) ** 2 - spacing / length
            c_lo = np.sqrt(np.maximum(c_sq, 0.0))
            bump = spacing * spacing / 8.0 * (1.0 / (length * c_lo ** 3) + kappa / c_lo)
            tol = kin.JOINT_RANGE_TOLERANCE * length
            ok = c_sq > 0.0
            for col in (4, 5):
                ok &= np.minimum(ma[:, col], mb[:, col]) - bump >= -tol
                ok &= np.maximum(ma[:, col], mb[:, col]) + bump <= geom.joint_range + tol
        return ok

    def _certify(self, m, half, chord, joints_ok=None) -> np.ndarray:
        """Index into _CERT_CODES + 1 of the first measure not certified (0 = certified).

        ``m`` are the measures at an interval end, ``half`` (m) the path
        length from it that must be covered (half the interval) and
        ``chord`` (m) the interpolation's distance from the path on top of
        it; see the module docstring.  The joint range is certified along
        the path only: the setpoints' interpolation is checked against it
        exactly (cubic extrema) when they are made.  ``joints_ok`` marks
        intervals whose joint range is already certified otherwise.
        """
        cfg = self.config
        geom = self.geometry
        length = geom.strut_length
        c = m[:, 0]
        with np.errstate(invalid='ignore', divide='ignore'):
            path_lo_sq = c * c - 2.0 * half / length
            slide = length * (c - np.sqrt(np.maximum(path_lo_sq, 0.0)))
            tol = kin.JOINT_RANGE_TOLERANCE * length
            first_order = ((path_lo_sq > 0.0)
                           & (m[:, 4] - slide >= -tol)
                           & (m[:, 4] + slide <= geom.joint_range + tol)
                           & (m[:, 5] - slide >= -tol)
                           & (m[:, 5] + slide <= geom.joint_range + tol))
            joints_ok = first_order if joints_ok is None else first_order | joints_ok
            c_lo_sq = c * c - 2.0 * (half + chord) / length
            c_lo = np.sqrt(np.maximum(c_lo_sq, 0.0))
            drop = c - c_lo
            serial_ok = (c_lo_sq > 0.0) & (c_lo >= cfg.serial_margin)
            parallel_lo = m[:, 1] - 2.0 * drop
            parallel_ok = (parallel_lo >= cfg.parallel_margin) & (parallel_lo > 0.0)
            dmu = _SQRT2 * (1.0 / c_lo - 1.0 / c)
            lambda_max_ok = 1.0 / m[:, 2] - dmu >= 1.0 / cfg.lambda_max
            lambda_min_ok = 1.0 / m[:, 3] + dmu <= 1.0 / cfg.lambda_min
        failing = [~joints_ok, ~serial_ok, ~(serial_ok & parallel_ok),
                   ~(serial_ok & lambda_max_ok), ~(serial_ok & lambda_min_ok)]
        codes = np.zeros(len(m), dtype=np.int64)
        for k in range(len(failing) - 1, -1, -1):
            codes[failing[k]] = k + 1
        return codes

    def _check(self, path, per_piece):
        """First offence along the motion (dict) or None, and the grid samples.

        ``path`` is the executed path (:class:`~pkm_control.planning.blending.BlendedPath`);
        ``per_piece`` the number of grid samples each piece adds.
        """
        cfg = self.config
        seg = np.repeat(np.arange(path.count), per_piece)
        first = np.concatenate([[0], np.cumsum(per_piece)[:-1]])
        step = np.arange(len(seg)) - first[seg] + 1
        frac = step / per_piece[seg]
        u = np.concatenate([[0.0], path.offsets[seg] + frac * path.lengths[seg]])
        seg = np.concatenate([[0], seg])
        points = path.points_at(u, seg)
        m = self._evaluate(points)
        codes = self._sample_codes(points, m)
        grid = {'measures': m}

        best = None  # (u, offence dict)
        bad = np.flatnonzero(codes)
        if len(bad):
            i = int(bad[0])
            best = (u[i], self._offence(_SAMPLE_CODES[codes[i] - 1], i, seg[i], points[i],
                                        m[i], path))
        # A blend is certified inside the (convex) work area by its corner.
        blends = np.flatnonzero(path.kind == BLEND)
        outside = blends[~self.work_area.contains(path.corners[blends])]
        if len(outside) and (best is None or path.offsets[outside[0]] < best[0]):
            p = int(outside[0])
            best = (path.offsets[p], self._corner_offence(int(first[p]) + 1, p, path))
        # Intervals between grid samples, all inside one piece by construction.
        a = np.arange(len(u) - 1)
        limit = best[0] if best else math.inf
        keep = (codes[a] == 0) & (codes[a + 1] == 0) & (u[a] < limit)
        a = a[keep]
        ints = {'ua': u[a], 'ub': u[a + 1], 'seg': seg[a + 1], 'end': a + 1,
                'ma': m[a], 'mb': m[a + 1]}
        for depth in range(REFINE_DEPTH + 1):
            half = 0.5 * (ints['ub'] - ints['ua'])
            curved = self._joints_by_curvature(ints['ma'], ints['mb'], 2.0 * half,
                                               path.kappa_bound[ints['seg']])
            cert_a = self._certify(ints['ma'], half, cfg.chord_tolerance, curved)
            cert_b = self._certify(ints['mb'], half, cfg.chord_tolerance, curved)
            failed = (cert_a > 0) | (cert_b > 0)
            ints = {key: value[failed] for key, value in ints.items()}
            cert_a, cert_b, half = cert_a[failed], cert_b[failed], half[failed]
            if not len(ints['ua']):
                break
            # Hopeless: an end fails even for a vanishing spacing (the chord
            # tolerance alone), or the spacing is already far below it, or
            # the depth is used up.  Such an interval offends where it fails.
            limit_a = self._certify(ints['ma'], 0.0, cfg.chord_tolerance)
            limit_b = self._certify(ints['mb'], 0.0, cfg.chord_tolerance)
            at_limit = (limit_a > 0) | (limit_b > 0)
            hopeless = at_limit | (depth == REFINE_DEPTH)
            # The end that fails (at the limit if that is why it is hopeless).
            use_a = np.where(at_limit, limit_a > 0, cert_a > 0)
            cert = np.where(at_limit, np.where(use_a, limit_a, limit_b),
                            np.where(use_a, cert_a, cert_b))
            where = np.where(use_a, ints['ua'], ints['ub'])
            candidates = np.flatnonzero(hopeless & (where < limit))
            if len(candidates):
                j = int(candidates[np.argmin(where[candidates])])
                index = int(ints['end'][j])
                if where[j] == u[index - 1]:  # the failing end is a grid sample itself
                    index -= 1
                point = path.points_at(where[j:j + 1], ints['seg'][j:j + 1])[0]
                best = (where[j], self._uncertified(
                    _CERT_CODES[int(cert[j]) - 1], index, ints['seg'][j], point,
                    ints['ma'][j] if use_a[j] else ints['mb'][j],
                    0.0 if at_limit[j] else 2.0 * half[j], path))
                limit = best[0]
            keep = ~hopeless & (ints['ua'] < limit)
            ints = {key: value[keep] for key, value in ints.items()}
            if not len(ints['ua']):
                break
            # Cut each interval into REFINE_FACTOR pieces and evaluate the new points.
            n = len(ints['ua'])
            k = np.arange(1, REFINE_FACTOR) / REFINE_FACTOR
            new_u = (ints['ua'][:, None] + k[None, :] * (ints['ub'] - ints['ua'])[:, None])
            new_seg = np.repeat(ints['seg'], REFINE_FACTOR - 1)
            new_points = path.points_at(new_u.ravel(), new_seg)
            new_m = self._evaluate(new_points)
            new_codes = self._sample_codes(new_points, new_m)
            bad = np.flatnonzero(new_codes)
            if len(bad):
                j = bad[np.argmin(new_u.ravel()[bad])]
                if new_u.ravel()[j] < limit:
                    parent = j // (REFINE_FACTOR - 1)
                    best = (new_u.ravel()[j], self._offence(
                        _SAMPLE_CODES[new_codes[j] - 1], int(ints['end'][parent]), new_seg[j],
                        new_points[j], new_m[j], path))
                    limit = best[0]
            # Sub-intervals: ends are (a, new..., b) of each parent.
            all_u = np.concatenate([ints['ua'][:, None], new_u, ints['ub'][:, None]], axis=1)
            all_m = np.concatenate([ints['ma'][:, None, :],
                                    new_m.reshape(n, REFINE_FACTOR - 1, -1),
                                    ints['mb'][:, None, :]], axis=1)
            all_c = np.concatenate([np.zeros((n, 1), np.int64),
                                    new_codes.reshape(n, REFINE_FACTOR - 1),
                                    np.zeros((n, 1), np.int64)], axis=1)
            ok = (all_c[:, :-1] == 0) & (all_c[:, 1:] == 0) & (all_u[:, :-1] < limit)
            ints = {
                'ua': all_u[:, :-1][ok], 'ub': all_u[:, 1:][ok],
                'seg': np.repeat(ints['seg'], REFINE_FACTOR).reshape(n, -1)[ok],
                'end': np.repeat(ints['end'], REFINE_FACTOR).reshape(n, -1)[ok],
                'ma': all_m[:, :-1][ok], 'mb': all_m[:, 1:][ok],
            }
        return (best[1] if best else None), grid

    def _where(self, index, seg, point, path):
        if index == 0:
            return (f'sample 0, the start of the motion (current tool position '
                    f'x={point[0]:.6f}, y={point[1]:.6f} m)')
        pose = int(path.poses[seg])
        return (f'sample {index} on segment {pose} (x={point[0]:.6f}, y={point[1]:.6f} m, '
                f'workpiece frame)')

    def _offence(self, code, index, seg, point, m, path):
        cfg = self.config
        geom = self.geometry
        where = self._where(index, seg, point, path)
        area = self.work_area
        detail = {
            Code.OUTSIDE_WORK_AREA: f'is outside the work area [0, {area.width:.6f}] x '
                                    f'[0, {area.height:.6f}] m',
            Code.NO_IK_SOLUTION: f'has no inverse kinematics solution (farther than the '
                                 f'strut length L = {geom.strut_length:.6f} m from a rail)',
            Code.OUTSIDE_JOINT_RANGE: f'needs rho = ({m[4]:.6f}, {m[5]:.6f}) m, outside the '
                                      f'joint range [0, {geom.joint_range:.6f}] m',
            Code.OTHER_ASSEMBLY_MODE: 'is reachable only in the other assembly mode '
                                      f'(assembly_mode {geom.assembly_mode:+d})',
            Code.NEAR_SERIAL_SINGULARITY: f'has serial distance {m[0]:.6f}, below '
                                          f'serial_margin {cfg.serial_margin}',
            Code.NEAR_PARALLEL_SINGULARITY: f'has parallel distance {m[1]:.6f}, below '
                                            f'parallel_margin {cfg.parallel_margin}',
            Code.LAMBDA_ABOVE_MAX: f'has lambda1 = {m[2]:.6f}, above lambda_max '
                                   f'{cfg.lambda_max:.6f}',
            Code.LAMBDA_BELOW_MIN: f'has lambda2 = {m[3]:.6f}, below lambda_min '
                                   f'{cfg.lambda_min:.6f}',
        }[code]
        return {'code': code, 'reason': f'{where} {detail}', 'index': int(index),
                'segment': int(seg), 'point': point}

    def _corner_offence(self, index, piece, path):
        area = self.work_area
        corner = path.corners[piece]
        pose = int(path.poses[piece])
        return {'code': Code.OUTSIDE_WORK_AREA, 'index': int(index), 'segment': int(piece),
                'point': corner,
                'reason': f'the corner at pose {pose} (x={corner[0]:.6f}, y={corner[1]:.6f} m, '
                          f'workpiece frame) is outside the work area [0, {area.width:.6f}] x '
                          f'[0, {area.height:.6f}] m; its blend (from sample {index} on) is '
                          f'certified inside the work area only when the corner is'}

    def _uncertified(self, code, index, seg, point, m, spacing, path):
        cfg = self.config
        what = {
            Code.OUTSIDE_JOINT_RANGE: f'a slider could leave the joint range [0, '
                                      f'{self.geometry.joint_range:.6f}] m',
            Code.NEAR_SERIAL_SINGULARITY: f'the serial distance ({m[0]:.6f} here) could fall '
                                          f'below serial_margin {cfg.serial_margin}',
            Code.NEAR_PARALLEL_SINGULARITY: f'the parallel distance ({m[1]:.6f} here) could '
                                            f'fall below parallel_margin '
                                            f'{cfg.parallel_margin}',
            Code.LAMBDA_ABOVE_MAX: f'lambda1 ({m[2]:.6f} here) could exceed lambda_max '
                                   f'{cfg.lambda_max:.6f}',
            Code.LAMBDA_BELOW_MIN: f'lambda2 ({m[3]:.6f} here) could fall below lambda_min '
                                   f'{cfg.lambda_min:.6f}',
        }[code]
        where = self._where(index, seg, point, path)
        if spacing > 0.0:
            within = (f'between samples {spacing:.2e} m apart (plus chord_tolerance '
                      f'{cfg.chord_tolerance} m)')
        else:
            within = (f'within chord_tolerance {cfg.chord_tolerance} m of the path, '
                      f'however finely sampled')
        return {'code': code, 'index': int(index), 'segment': int(seg), 'point': point,
                'reason': f'near {where}: {what} {within}; the motion runs too close to '
                          f'the bound to be certified'}

    # ----------------------------------------------------------------- timing
    def _profiles(self, zones) -> '_Profiles':
        """One jerk-limited profile per zone (Ruckig ``calculate``): from its start
        to its end speed, both at zero path acceleration, within its limits."""
        rk = self._ruckig
        inp = self._input
        inp.current_position = [0.0]
        inp.current_acceleration = [0.0]
        inp.target_acceleration = [0.0]
        phases = np.zeros((5, len(zones.lengths), 7))  # t, j, a, v, p
        for k in range(len(zones.lengths)):
            length = float(zones.lengths[k])
            if length < TINY_ZONE and zones.v_start[k] > 0.0:
                phases[0, k, 3] = length / zones.v_start[k]  # the passes made v_end = v_start
                phases[3, k] = zones.v_start[k]
                phases[4, k, 4:] = length
                continue
            velocity, acceleration, jerk = (float(zones.caps[k]), float(zones.accelerations[k]),
                                            float(zones.jerks[k]))
            inp.current_velocity = [float(zones.v_start[k])]
            inp.target_velocity = [float(zones.v_end[k])]
            inp.target_position = [length]
            inp.max_velocity = [velocity]
            for attempt, shrink in enumerate(RUCKIG_RETRIES):
                # A time-scaled zone keeps a^3 / j^2 (what decides whether a
                # rest-to-rest profile reaches a_max), so a segment that sits
                # on that case boundary stays there, where Ruckig can fail by
                # an ulp; slightly lower a and j (within PASS_SLACK) move it off.
                inp.max_acceleration = [acceleration * shrink]
                inp.max_jerk = [jerk * shrink]
                try:
                    result = self._otg.calculate(inp, self._trajectory)
                    error = f'Ruckig returned {result}'
                except (rk.RuckigError, ValueError) as exc:
                    result, error = None, _first_line(exc)
                if result in (rk.Result.Working, rk.Result.Finished):
                    break
                if attempt == len(RUCKIG_RETRIES) - 1:
                    raise _TimingError(Code.TIMING_FAILED,
                                       f'Ruckig could not time a {length:.6f} m stretch at '
                                       f'{velocity:.6g} m/s, {acceleration:.6g} m/s^2, '
                                       f'{jerk:.6g} m/s^3: {error}')
            profile = self._trajectory.profiles[0][0]
            if profile.brake.duration > 0.0:  # pragma: no cover - starts within the limits
                raise _TimingError(Code.TIMING_FAILED, 'unexpected Ruckig brake profile')
            phases[0, k] = profile.t
            phases[1, k] = profile.j
            phases[2, k] = profile.a[:7]
            phases[3, k] = profile.v[:7]
            phases[4, k] = profile.p[:7]
        prof = _Profiles(*phases, np.asarray(zones.lengths, dtype=float))
        low = prof.speed_range()[0]
        backwards = np.flatnonzero(low < -1e-9 * np.maximum(zones.caps, 1e-300))
        if len(backwards):  # the passes leave room: a profile never reverses
            k = int(backwards[0])
            raise _TimingError(Code.TIMING_FAILED,
                               f'the speed profile of a {zones.lengths[k]:.6f} m stretch would '
                               f'run backwards ({low[k]:.3e} m/s)')
        return prof

    def _zones(self, path, caps, accelerations, jerks) -> '_Zones':
        """Zones of the module docstring and their knot speeds (forward and
        backward passes); per piece: speed cap (m/s), path acceleration and
        jerk limits."""
        count = path.count
        first, last = [], []
        p = 0
        tiny = MIN_SEGMENT * self.geometry.strut_length
        if path.stop.all():  # exact stops: one zone per piece
            first = last = np.arange(count)
            p = count
        while p < count:
            start = p
            low = high = caps[p]
            while not path.stop[p] and p + 1 < count:
                cap = caps[p + 1]
                new_low, new_high = min(low, cap), max(high, cap)
                # A tiny piece joins unless it would lower the zone's cap.
                if (new_high <= new_low * (1.0 + ZONE_TOLERANCE)
                        or (path.lengths[p + 1] < tiny and cap >= low)):
                    p += 1
                    low, high = new_low, new_high
                else:
                    break
            first.append(start)
            last.append(p)
            p += 1
        first = np.array(first, dtype=np.int64)
        last = np.array(last, dtype=np.int64)
        zone_of = np.repeat(np.arange(len(first)), last - first + 1)
        z_caps = np.minimum.reduceat(caps, first)
        z_acc = np.minimum.reduceat(accelerations, first)
        z_jerk = np.minimum.reduceat(jerks, first)
        lengths = np.add.reduceat(path.lengths, first)
        end_stop = path.stop[last]
        start_stop = np.concatenate([[True], end_stop[:-1]])
        spans = np.concatenate([[0], np.cumsum(end_stop[:-1])])
        zones_n = len(first)
        # Knot speeds: at most the lower of the two caps, 0 at stops.
        knots = np.zeros(zones_n + 1)
        knots[1:-1] = np.where(end_stop[:-1], 0.0, np.minimum(z_caps[:-1], z_caps[1:]))
        room = np.where(lengths < TINY_ZONE, 0.0, lengths * (1.0 - PASS_SLACK))
        for z in np.flatnonzero(~end_stop):  # a knot at a stop stays at 0
            knots[z + 1] = min(knots[z + 1], _reach(knots[z], room[z], z_acc[z], z_jerk[z]))
        for z in np.flatnonzero(~start_stop)[::-1]:
            knots[z] = min(knots[z], _reach(knots[z + 1], room[z], z_acc[z], z_jerk[z]))
        return _Zones(first=first, last=last, zone_of=zone_of, offsets=path.offsets[first],
                      lengths=lengths, caps=z_caps, accelerations=z_acc, jerks=z_jerk,
                      v_start=knots[:-1].copy(), v_end=knots[1:].copy(),
                      start_stop=start_stop, end_stop=end_stop, spans=spans)

    def _path_derivatives(self, points_w, tangent_w, curvature=None, curvature_rate=None):
        """rho and its first three arc-length derivatives along a path ({w}), (N, 2) each.

        ``tangent_w`` is the unit tangent, one (2,) or one per point (N, 2);
        ``curvature`` (1/m, + = left turn) and ``curvature_rate`` (1/m^2) per
        point, or None for a straight line.  With dP/ds = t, d2P/ds2 = kappa n,
        d3P/ds3 = kappa' n - kappa^2 t and, per leg, rho_i = (P - A_i).u_i -
        w_i r_i, X_i = (P - A_i) x u_i, r_i = sqrt(L^2 - X_i^2):
        rho' = t.u + w X X' / r, rho'' = P''.u + w (L^2 X'^2 / r^3 + X X'' / r),
        rho''' = P'''.u + w (3 L^2 X X'^3 / r^5 + 3 L^2 X' X'' / r^3 + X X''' / r)
        (X' = t x u etc.); on a line rho'' = w b^2 L^2 / r^3 and rho''' =
        3 w b^3 L^2 X / r^5 with b = t x u.
        """
        geom = self.geometry
        p = self.work_area.to_base(points_w)
        rotation = self.work_area.rotation
        tangents = np.broadcast_to(np.asarray(tangent_w, dtype=float), p.shape)
        t = tangents @ rotation.T
        straight = curvature is None
        if not straight:
            kappa = np.asarray(curvature, dtype=float)[:, None]
            normal = np.stack([-t[:, 1], t[:, 0]], axis=1)  # rotations keep the left normal
            second = kappa * normal
            third = np.asarray(curvature_rate, dtype=float)[:, None] * normal - kappa ** 2 * t
        u = kin.rail_directions(geom)
        length_sq = geom.strut_length ** 2
        out = [np.empty((len(p), 2)) for _ in range(4)]
        for i, origin in enumerate((0.0, geom.base_length)):
            w = geom.working_mode[i]
            rel_x = p[:, 0] - origin
            rel_y = p[:, 1]
            g = np.array([u[i, 1], -u[i, 0]])
            across = rel_x * g[0] + rel_y * g[1]
            x1 = t @ g
            r = np.sqrt(length_sq - across * across)
            out[0][:, i] = rel_x * u[i, 0] + rel_y * u[i, 1] - w * r
            out[1][:, i] = t @ u[i] + w * across * x1 / r
            out[2][:, i] = w * length_sq * x1 * x1 / r ** 3
            out[3][:, i] = 3.0 * w * length_sq * across * x1 ** 3 / r ** 5
            if not straight:
                x2, x3 = second @ g, third @ g
                out[2][:, i] += second @ u[i] + w * across * x2 / r
                out[3][:, i] += (third @ u[i] + w * (3.0 * length_sq * x1 * x2 / r ** 3
                                                     + across * x3 / r))
        return out

    def _zone_geometry(self, path, zones, zone, s):
        """Pieces, points, tangents, curvatures and their rates at ``s`` (m from
        the start of zone ``zone``)."""
        u = zones.offsets[zone] + s
        piece = path.piece_at(u, zones.first[zone], zones.last[zone])
        points, tangents, kappa, kappa_s = path.geometry(piece, u - path.offsets[piece])
        return piece, points, tangents, kappa, kappa_s

    def _joint_rates(self, path, zones, prof, zone, times=None, phase=None, geometry=None):
        """Tool points, joint positions, velocities, accelerations, jerks, tool
        speeds and pieces at ``times`` (s from the start of zone ``zone``, per
        point), or at ``times`` into ``phase`` when the phase is given;
        ``geometry`` (pieces, points, tangents, curvatures, rates) when the
        points are known already."""
        if phase is None:
            s, sd, sdd, sddd = prof.state(zone, times)
        else:
            s, sd, sdd, sddd = prof.state_in(zone, phase, times)
        if geometry is None:
            geometry = self._zone_geometry(path, zones, zone, s)
        piece, points, tangents, kappa, kappa_s = geometry
        if kappa.any() or kappa_s.any():
            rho, d1, d2, d3 = self._path_derivatives(points, tangents, kappa, kappa_s)
        else:
            rho, d1, d2, d3 = self._path_derivatives(points, tangents)
        vel = d1 * sd[:, None]
        acc = d2 * (sd * sd)[:, None] + d1 * sdd[:, None]
        jerk = (d3 * (sd ** 3)[:, None] + 3.0 * d2 * (sd * sdd)[:, None]
                + d1 * sddd[:, None])
        return points, rho, vel, acc, jerk, sd, piece

    def _piece_ratios(self, path, zones, prof, limits):
        """Per piece, the worst joint-limit ratio on the verification grid (as a
        time-scaling factor: |v|/v_max, sqrt(|a|/a_max), cbrt(|j|/j_max)) and
        which (limit * 2 + joint)."""
        cfg = self.config
        zone, phase, tau = prof.grid(cfg.sample_spacing)
        rates = [self._joint_rates(path, zones, prof, zone, tau, phase)]
        blends = np.flatnonzero(path.kind == BLEND)
        if len(blends):
            # At the blends' arc-length table (BLEND_POINTS per blend): known
            # points, no inversion.
            piece, local, points, tangents, kappa, kappa_s = path.table_geometry(blends)
            z = zones.zone_of[piece]
            s = path.offsets[piece] - zones.offsets[z] + local
            rates.append(self._joint_rates(path, zones, prof, z, prof.time_at(z, s),
                                           geometry=(piece, points, tangents, kappa, kappa_s)))
        vel, acc, jerk, piece = (np.concatenate([r[i] for r in rates]) for i in (2, 3, 4, 6))
        with np.errstate(invalid='ignore'):
            point = np.concatenate([np.abs(vel) / limits[0], np.sqrt(np.abs(acc) / limits[1]),
                                    np.cbrt(np.abs(jerk) / limits[2])], axis=1)
        if not np.isfinite(point).all():
            p = int(piece[np.flatnonzero(~np.isfinite(point).all(axis=1))[0]])
            raise _TimingError(Code.TIMING_FAILED,
                               f'joint rates on segment {path.poses[p]} are not finite')
        which = point.argmax(axis=1)
        worst = point[np.arange(len(point)), which]
        ratio = np.zeros(path.count)
        np.maximum.at(ratio, piece, worst)
        hit = worst == ratio[piece]
        limit = np.zeros(path.count, dtype=np.int64)
        limit[piece[hit]] = which[hit]
        return ratio, limit

    def _time(self, path, feed):
        cfg = self.config
        limits = np.array([cfg.max_joint_velocity, cfg.max_joint_acceleration,
                           cfg.max_joint_jerk])  # (limit, joint)
        names = ('max_joint_velocity', 'max_joint_acceleration', 'max_joint_jerk')
        blend = path.kind == BLEND
        with np.errstate(divide='ignore'):
            curve_cap = np.sqrt(cfg.max_tool_acceleration
                                / (path.kappa_max * (1.0 + KAPPA_MARGIN)))
        base = np.where(blend, np.minimum(feed, curve_cap), feed)
        scale = np.ones(path.count)   # time scaling per piece for the joint limits
        limit = np.zeros(path.count, dtype=np.int64)
        spans = np.concatenate([[0], np.cumsum(path.stop[:-1])])
        for rounds in range(TIMING_ROUNDS + 1):
            zones = self._zones(path, base / scale, cfg.max_tool_acceleration / scale ** 2,
                                cfg.max_tool_jerk / scale ** 3)
            prof = self._profiles(zones)
            ratio, worst = self._piece_ratios(path, zones, prof, limits)
            factor = ratio * (1.0 + LIMIT_MARGIN)
            over = factor > 1.0 + 1e-9
            if not over.any():
                break
            limit[over] = worst[over]
            if rounds == TIMING_ROUNDS:
                # The exact fallback: slow each offending motion between stops as a whole.
                span_factor = np.ones(int(spans[-1]) + 1)
                np.maximum.at(span_factor, spans[over], factor[over])
                prof = prof.slowed(span_factor[zones.spans])
                for span in np.flatnonzero(span_factor > 1.0):
                    # Pieces slowed only with their span: by its worst limit.
                    members = spans == span
                    worst_piece = np.flatnonzero(members)[np.argmax(factor[members])]
                    limit[members & (scale <= 1.0 + 1e-9)] = limit[worst_piece]
                scale *= span_factor[spans]
                break
            scale[over] *= factor[over]

        samples, chord_error = self._setpoints(path, zones, prof)
        # As with exact stops, the feed used is the requested one over the
        # largest time scaling the joint limits needed (on a blend that also
        # runs slower for its curvature, the speed there is lower still).
        slowed = scale > 1.0 + 1e-9
        feed_used = float(feed / scale.max())
        peak_speed = float(prof.speed_range()[1].max())
        if slowed.any():
            k = int(np.argmax(scale))
            which, joint = divmod(int(limit[k]), 2)
            name = names[which]
            limiting = f'{name}[{joint}]'
            segments = len(np.unique(path.poses[slowed]))
            message = (f'accepted: feed limited by {name} of slider {joint + 1} to '
                       f'{feed_used:.6g} m/s on segment {path.poses[k]} (requested '
                       f'{feed:.6g} m/s; {segments} of {len(np.unique(path.poses))} segments '
                       f'slowed)')
        else:
            limiting = ''
            message = f'accepted at feed {feed:.6g} m/s'
        message += (f', {path.total_length:.6f} m in {samples.times[-1]:.3f} s, '
                    f'{len(samples.times)} setpoints')
        if path.blend_count:
            corner_speeds = (base / scale)[blend]
            slowest = int(np.flatnonzero(blend)[np.argmin(corner_speeds)])
            message += (f', {path.blend_count} corners blended within '
                        f'{cfg.blend_tolerance:g} m (slowest {corner_speeds.min():.3g} m/s at '
                        f'segment {path.poses[slowest]}), {path.stop_count - 1} exact stops')
        return {'samples': samples, 'feed_used': feed_used, 'feed_limited': bool(slowed.any()),
                'peak_speed': peak_speed, 'limiting': limiting, 'message': message,
                'chord_error': chord_error}

    def _setpoints(self, path, zones, prof):
        """Setpoints at every phase boundary and piece end, refined for the chord
        tolerance and the joint range; all zones at once, sorted by (zone, time)."""
        cfg = self.config
        tol = cfg.chord_tolerance
        count = len(zones.lengths)
        edges = prof.edges  # (Z, 8)
        mids = 0.5 * (edges[:, :-1] + edges[:, 1:])
        zone = np.repeat(np.arange(count), 15)
        times = np.concatenate([edges, mids], axis=1).ravel()
        inner = np.flatnonzero(np.arange(path.count) > zones.first[zones.zone_of])
        if len(inner):
            z = zones.zone_of[inner]
            zone = np.concatenate([zone, z])
            times = np.concatenate([times, prof.time_at(z, path.offsets[inner]
                                                        - zones.offsets[z])])
        zone, times = _sorted_unique(zone, times)
        for _ in range(CHORD_ROUNDS):
            first, err, outside = self._chord_errors(path, zones, prof, zone, times)
            bad = (err > tol) | outside
            if not bad.any():
                break
            # Hermite error ~ dt^4: cut a failing interval into enough pieces.
            with np.errstate(divide='ignore', invalid='ignore', over='ignore'):
                pieces = np.ceil(1.2 * (err[bad] / tol) ** 0.25)
            pieces = np.clip(np.nan_to_num(pieces, nan=2.0, posinf=64.0), 2, 64).astype(np.int64)
            i = first[bad]
            parent = np.repeat(np.arange(len(i)), pieces - 1)
            step = (np.arange(len(parent))
                    - np.repeat(np.cumsum(pieces - 1) - (pieces - 1), pieces - 1) + 1)
            span = (times[i + 1] - times[i])[parent]
            new_t = times[i][parent] + (step / pieces[parent]) * span
            zone, times = _sorted_unique(np.concatenate([zone, zone[i][parent]]),
                                         np.concatenate([times, new_t]))
            if len(times) - (count - 1) > cfg.max_setpoints:
                raise _TimingError(Code.TOO_MANY_SAMPLES,
                                   f'the trajectory needs more than max_setpoints '
                                   f'{cfg.max_setpoints} setpoints for chord_tolerance '
                                   f'{tol} m')
        else:
            raise _TimingError(Code.TIMING_FAILED,
                               f'setpoints did not reach chord_tolerance {tol} m (worst '
                               f'{float(err.max()):.3e} m) or keep their interpolation in the '
                               f'joint range in {CHORD_ROUNDS} rounds')
        chord_error = float(err.max()) if len(err) else 0.0
        # A zone's first setpoint is the previous zone's last one: drop the repeat.
        zone_start = np.concatenate([[True], zone[1:] != zone[:-1]])
        keep = ~(zone_start & (zone > 0))
        if keep.sum() > cfg.max_setpoints:
            raise _TimingError(Code.TOO_MANY_SAMPLES,
                               f'the trajectory needs more than max_setpoints '
                               f'{cfg.max_setpoints} setpoints')
        points, rho, vel, acc, _, _, piece = self._joint_rates(path, zones, prof, zone, times)
        zone_end = np.concatenate([zone[1:] != zone[:-1], [True]])
        # Exactly at rest at the start, every stop and the end.
        vel[(zone_start & zones.start_stop[zone]) | (zone_end & zones.end_stop[zone])] = 0.0
        offsets = np.concatenate([[0.0], np.cumsum(prof.durations.sum(axis=1))[:-1]])
        samples = JointSamples((times + offsets[zone])[keep], rho[keep], vel[keep], acc[keep],
                               points[keep], path.poses[piece][keep])
        return samples, chord_error

    def _chord_errors(self, path, zones, prof, zone, times):
        """Per setpoint interval (inside one zone): its first setpoint's index;
        the largest distance (m) between the Hermite-interpolated tool point
        and the planned one, at CHORD_FRACTIONS of the interval; and whether
        the interpolated sliders leave the joint range (exact cubic extrema)."""
        _, rho, vel, _, _, _, _ = self._joint_rates(path, zones, prof, zone, times)
        first = np.flatnonzero(zone[:-1] == zone[1:])
        dt = times[first + 1] - times[first]
        q0, q1 = rho[first], rho[first + 1]
        v0, v1 = vel[first], vel[first + 1]
        f = CHORD_FRACTIONS
        h00 = 2 * f ** 3 - 3 * f ** 2 + 1
        h10 = f ** 3 - 2 * f ** 2 + f
        h01 = -2 * f ** 3 + 3 * f ** 2
        h11 = f ** 3 - f ** 2
        q = (h00[None, :, None] * q0[:, None, :]
             + h10[None, :, None] * (dt[:, None, None] * v0[:, None, :])
             + h01[None, :, None] * q1[:, None, :]
             + h11[None, :, None] * (dt[:, None, None] * v1[:, None, :]))
        inner = (times[first, None] + f[None, :] * dt[:, None]).ravel()
        inner_zone = np.repeat(zone[first], len(f))
        s = prof.state(inner_zone, inner)[0]
        planned_w = self._zone_geometry(path, zones, inner_zone, s)[1]
        actual_b, _ = kin.direct_kinematics(self.geometry, q.reshape(-1, 2))
        err = np.linalg.norm(self.work_area.to_base(planned_w) - actual_b, axis=1)
        err[~np.isfinite(err)] = np.inf
        low, high = hermite_range_pairs(dt, q0, q1, v0, v1)
        span = self.geometry.joint_range
        range_tol = kin.JOINT_RANGE_TOLERANCE * min(span, self.geometry.strut_length)
        outside = ((low < -range_tol) | (high > span + range_tol)).any(axis=1)
        return first, err.reshape(len(dt), len(f)).max(axis=1), outside


def _reach(speed, length, acceleration, jerk):
    """Largest speed v1 >= ``speed`` (m/s) whose jerk-limited change from
    ``speed`` (zero acceleration at both ends) fits in ``length`` (m); by
    symmetry also the largest speed from which ``speed`` can be reached.

    The change takes |dv| / a + a / j (2 sqrt(|dv| / j) below dv = a^2 / j)
    at the mean speed (v0 + v1) / 2.
    """
    v, a, j = float(speed), float(acceleration), float(jerk)
    if not length > 0.0:
        return v
    # Below a^2 / j: (2 v + dv) sqrt(dv / j) = length, i.e. j x^3 + 2 v x = length
    # with x = sqrt(dv / j); Newton from an upper bound of the root (convex).
    x = (length / j) ** (1.0 / 3.0)
    if v > 0.0:
        x = min(x, length / (2.0 * v))
    for _ in range(60):
        step = (j * x ** 3 + 2.0 * v * x - length) / (3.0 * j * x * x + 2.0 * v)
        x -= step
        if step <= 1e-15 * x:
            break
    dv = j * x * x
    if dv > a * a / j:
        # (v + dv / 2)(dv / a + a / j) = length: dv^2 / (2a) + B dv + C = 0.
        b = v / a + a / (2.0 * j)
        c = v * a / j - length
        dv = a * (-b + math.sqrt(b * b - 2.0 * c / a))
    return v + dv


@dataclasses.dataclass
class _Zones:
    """Zones of the timing (Z of them): pieces ``first``..``last``; ``zone_of``
    per piece; path coordinate ``offsets`` and ``lengths`` (m); speed ``caps``
    (m/s), path ``accelerations`` and ``jerks`` limits; knot speeds
    ``v_start``, ``v_end``; whether each starts or ends at a stop; the
    motion between stops (span) each belongs to."""

    first: np.ndarray
    last: np.ndarray
    zone_of: np.ndarray
    offsets: np.ndarray
    lengths: np.ndarray
    caps: np.ndarray
    accelerations: np.ndarray
    jerks: np.ndarray
    v_start: np.ndarray
    v_end: np.ndarray
    start_stop: np.ndarray
    end_stop: np.ndarray
    spans: np.ndarray


def _sorted_unique(seg, times):
    """(zone, time) pairs sorted by zone then time; a time within
    MIN_SETPOINT_STEP of the one before it in its zone is dropped (a piece's
    end that falls on a phase boundary: once offset by the zone's start
    time they would be the same)."""
    order = np.lexsort((times, seg))
    seg, times = seg[order], times[order]
    keep = np.concatenate([[True], (seg[1:] != seg[:-1])
                           | (times[1:] > times[:-1] + MIN_SETPOINT_STEP)])
    return seg[keep], times[keep]


class _TimingError(Exception):
    def __init__(self, code, reason):
        super().__init__(reason)
        self.code = code


def _segments(start, vertices, min_length):
    """The motion's segments (starts, ends (n, 2), ending poses (n,)) after
    dropping those not longer than ``min_length`` ({w}, m)."""
    current = np.asarray(start, dtype=float)
    starts, ends, poses = [], [], []
    for j, vertex in enumerate(vertices):
        if math.hypot(*(vertex - current)) > min_length:
            starts.append(current)
            ends.append(vertex)
            poses.append(j)
            current = vertex
    return (np.array(starts).reshape(-1, 2), np.array(ends).reshape(-1, 2),
            np.array(poses, dtype=np.int64))


@dataclasses.dataclass(frozen=True)
class _Profiles:
    """7-phase jerk-limited profiles of the path coordinate s (m), one per zone.

    ``durations``, ``jerks`` per phase, (K, 7); ``acc``, ``vel``, ``pos`` at
    each phase start (Ruckig's Profile t, j, a, v, p), (K, 7); ``lengths`` (K,).
    Times and s are from each zone's start.
    """

    durations: np.ndarray
    jerks: np.ndarray
    acc: np.ndarray
    vel: np.ndarray
    pos: np.ndarray
    lengths: np.ndarray

    @property
    def edges(self) -> np.ndarray:
        """Phase boundary times (K, 8), from 0 to each segment's duration."""
        return np.concatenate([np.zeros((len(self.durations), 1)),
                               np.cumsum(self.durations, axis=1)], axis=1)

    def slowed(self, scale) -> '_Profiles':
        """The same motions ``scale`` (>= 1, per segment) times slower: v/k, a/k^2, j/k^3."""
        k = np.asarray(scale, dtype=float)[:, None]
        return _Profiles(self.durations * k, self.jerks / k ** 3, self.acc / k ** 2,
                         self.vel / k, self.pos, self.lengths)

    def locate(self, seg, times):
        """(time into phase, phase index) for times on segments ``seg``."""
        edges = self.edges[seg]
        times = np.clip(times, 0.0, edges[:, -1])
        # The last boundary at or before the time (a zero-length phase is skipped).
        phase = np.minimum((times[:, None] >= edges[:, 1:7]).sum(axis=1), 6)
        return times - edges[np.arange(len(seg)), phase], phase

    def grid(self, spacing):
        """Dense (seg, phase, time into phase) over every non-empty phase, both ends
        included (so each phase's own jerk is checked at its ends), at least
        PHASE_POINTS per phase and at most ``spacing`` (m) of travel apart."""
        k, p = np.nonzero(self.durations > 0.0)
        tau = self.durations[k, p]
        travel = np.abs(self._pos(k, p, tau) - self.pos[k, p])
        n = np.maximum(PHASE_POINTS, np.ceil(travel / spacing).astype(np.int64) + 1)
        group = np.repeat(np.arange(len(n)), n)
        index = np.arange(len(group)) - np.repeat(np.cumsum(n) - n, n)
        return k[group], p[group], tau[group] * index / (n[group] - 1)

    def _pos(self, k, p, tau):
        return (self.pos[k, p] + self.vel[k, p] * tau + 0.5 * self.acc[k, p] * tau ** 2
                + self.jerks[k, p] * tau ** 3 / 6.0)

    def state(self, seg, times):
        """(s, s_dot, s_ddot, s_dddot) at ``times`` on segments ``seg``; s in [0, length]."""
        tau, phase = self.locate(seg, times)
        return self.state_in(seg, phase, tau)

    def state_in(self, seg, phase, tau):
        """The same at ``tau`` into ``phase``."""
        j = self.jerks[seg, phase]
        a = self.acc[seg, phase]
        v = self.vel[seg, phase]
        s = self.pos[seg, phase] + v * tau + 0.5 * a * tau ** 2 + j * tau ** 3 / 6.0
        sd = v + a * tau + 0.5 * j * tau ** 2
        sdd = a + j * tau
        return np.clip(s, 0.0, self.lengths[seg]), sd, sdd, j

    def time_at(self, seg, s):
        """Times (s from the zone's start) at which the profiles of zones ``seg``
        reach path coordinate ``s`` (m); s(t) never decreases, so bisection
        inside the phase that holds s, then Newton in the bracket."""
        seg = np.asarray(seg, dtype=np.int64)
        rows = np.arange(len(seg))
        s = np.clip(np.asarray(s, dtype=float), 0.0, self.lengths[seg])
        phase = np.minimum((s[:, None] >= self.pos[seg, 1:7]).sum(axis=1), 6)
        low = np.zeros(len(seg))
        high = self.durations[seg, phase].copy()
        for _ in range(TIME_BISECTIONS):
            mid = 0.5 * (low + high)
            below = self._pos(seg, phase, mid) < s
            low = np.where(below, mid, low)
            high = np.where(below, high, mid)
        tau = 0.5 * (low + high)
        for _ in range(TIME_NEWTON):  # inside the bracket, where the speed is > 0
            speed = (self.vel[seg, phase] + self.acc[seg, phase] * tau
                     + 0.5 * self.jerks[seg, phase] * tau ** 2)
            with np.errstate(divide='ignore', invalid='ignore'):
                step = np.where(speed > 0.0, (self._pos(seg, phase, tau) - s) / speed, 0.0)
            tau = np.clip(tau - step, low, high)
        return self.edges[seg, phase] + tau

    def speed_range(self):
        """Least and largest speed (m/s) of each profile, (K,) each."""
        v0, a0, j = self.vel, self.acc, self.jerks
        tau = self.durations
        v1 = v0 + a0 * tau + 0.5 * j * tau ** 2
        with np.errstate(divide='ignore', invalid='ignore'):
            t_ext = np.where(j != 0.0, -a0 / j, -1.0)
        inside = (t_ext > 0.0) & (t_ext < tau)
        v_ext = np.where(inside, v0 + a0 * t_ext + 0.5 * j * t_ext ** 2, v0)
        values = np.concatenate([v0, v1, v_ext], axis=1)
        return values.min(axis=1), values.max(axis=1)


def _as_point_list(values):
    """(N, 2) float array, or None when a point does not have two coordinates."""
    if values is None:
        return None
    if isinstance(values, np.ndarray) and values.dtype.kind in 'fiu':
        array = values.astype(float)
        return array if array.ndim == 2 and array.shape[1] == 2 else (
            np.empty((0, 2)) if array.size == 0 else None)
    try:
        array = np.array([[float(c) for c in point] for point in values], dtype=float)
    except (TypeError, ValueError):
        return None
    if array.ndim != 2 or array.shape[1] != 2:
        if array.size == 0:
            return np.empty((0, 2))
        return None
    return array


def _first_line(error):
    lines = [line.strip() for line in str(error).splitlines() if line.strip()]
    return lines[0] if lines else type(error).__name__


def _float(value):
    try:
        return float(value)
    except (TypeError, ValueError):
        return math.nan


def _seen(m):
    ok = np.isfinite(m[:, 2]) & np.isfinite(m[:, 3])
    if not ok.any():
        return {}
    m = m[ok]
    return {'lambda_min_seen': float(m[:, 3].min()), 'lambda_max_seen': float(m[:, 2].max()),
            'parallel_distance_min': float(m[:, 1].min()),
            'serial_distance_min': float(m[:, 0].min())}
