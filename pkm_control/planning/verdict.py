"""The guard's answer: a :class:`Verdict`, and the admitted motion as :class:`JointSamples`.

Plain numpy, no ROS.  :meth:`Verdict.key_values` gives the
``guard_status`` key/value strings of the system contract
(:class:`pkm_control.contract.GuardKey`).
"""

from __future__ import annotations

import dataclasses
import math
from typing import Optional

import numpy as np

from pkm_control.contract import GuardKey, GuardRequest, GuardVerdict
from pkm_control.outcome import CodeEnum, CommonCode, format_value

__all__ = ['JointSamples', 'SAMPLE_FIELDS', 'join_samples', 'Verdict']


@dataclasses.dataclass(frozen=True)
class JointSamples:
    """An admitted motion as setpoints (N >= 2), strictly increasing in time.

    :param times: Time from start (s), (N,), times[0] = 0, whole nanoseconds
        (as time_from_start carries them), at least
        :data:`~pkm_control.planning.setpoints.MIN_SETPOINT_STEP` apart but
        for stops.
    :param positions: Joint positions (m), (N, n): the sliders rho, then the
        Z slide (= tool z) on a machine with one (n = 3).
    :param velocities: Joint velocities (m/s), (N, n); zero at the start,
        at every stop (every corner with exact stops) and at the end.
    :param accelerations: Joint accelerations (m/s^2), (N, n), of the planned
        motion (rho'' s_dot^2 + rho' s_ddot), zero at rest; published with
        the positions and velocities: the trajectory node interpolates the
        quintic Hermite of all three (:mod:`pkm_control.interpolation`).
    :param tool_points: Planned tool points in {w} (m), (N, 2), or (N, 3) with z.
    :param segments: Index of the path pose whose vertex (a blend) or incoming
        segment holds each setpoint's tool point, (N,).
    """

    times: np.ndarray
    positions: np.ndarray
    velocities: np.ndarray
    accelerations: np.ndarray
    tool_points: np.ndarray
    segments: np.ndarray


# The per-knot arrays of JointSamples, in their order.
SAMPLE_FIELDS = tuple(field.name for field in dataclasses.fields(JointSamples))


def join_samples(parts) -> JointSamples:
    """Consecutive parts (JointSamples) as one: each starts on the knot the one before ends on.

    The first part is kept whole; of each later one its first knot (that
    shared knot) is left out.
    """
    if len(parts) == 1:
        return parts[0]
    return JointSamples(*(np.concatenate([getattr(parts[0], name)]
                                         + [getattr(p, name)[1:] for p in parts[1:]])
                          for name in SAMPLE_FIELDS))


@dataclasses.dataclass(frozen=True)
class Verdict:
    """The guard's answer to one target or path.

    ``code`` is ``CommonCode.OK`` when admitted, else a
    :class:`~pkm_control.planning.codes.GuardCode` (or ``CommonCode.NON_FINITE``).
    ``index`` counts check samples along the whole executed motion (0 is
    the start; each piece adds ceil(length / sample_spacing) samples equally
    spaced in arc length and ending at its end; with exact stops the pieces
    are the segments, ending at their poses); for an offence found by
    refinement between two samples it is the sample after it, and ``x``,
    ``y`` are the exact offending point ({w}, m); for a blended corner
    outside the work area it is the blend's first sample and ``x``, ``y``
    the corner.  ``segment`` is the index of the path pose whose vertex (a
    blend) or incoming segment holds the offender.  Input errors (no sample
    involved) have index -1 and ``segment`` the offending pose (-1 if
    none).  The measures are over the check samples of the admitted motion;
    for a rejection, over the samples up to and including the offending one
    (NaN where there were none).  ``blended_corners`` and ``exact_stops``
    (the end included) describe the executed path.  Speeds in m/s, lengths
    in m, ``duration`` in s.
    """

    code: CodeEnum
    reason: str
    request: str = GuardRequest.TOOL_PATH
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
    # The rest of a motion timed in stretches ahead of it (planning.stretches.MotionStream):
    # ``trajectory`` is then its first chunk; None when ``trajectory`` is all of it.
    stream: Optional[object] = None

    @property
    def accepted(self) -> bool:
        """True if the motion is admitted (code OK)."""
        return self.code == CommonCode.OK

    def key_values(self) -> dict:
        """The ``guard_status`` key/value pairs (strings) of the system contract."""
        def number(value):
            return format_value(float(value))

        def count(value):
            return format_value(int(value))
        setpoints = 0 if self.trajectory is None else len(self.trajectory.times)
        return {
            GuardKey.VERDICT: GuardVerdict.ACCEPTED if self.accepted else GuardVerdict.REJECTED,
            GuardKey.CODE: self.code.value,
            GuardKey.REQUEST: self.request,
            GuardKey.INDEX: count(self.index),
            GuardKey.SEGMENT: count(self.segment),
            GuardKey.X: number(self.x),
            GuardKey.Y: number(self.y),
            GuardKey.LAMBDA_MIN_SEEN: number(self.lambda_min_seen),
            GuardKey.LAMBDA_MAX_SEEN: number(self.lambda_max_seen),
            GuardKey.PARALLEL_DISTANCE_MIN: number(self.parallel_distance_min),
            GuardKey.SERIAL_DISTANCE_MIN: number(self.serial_distance_min),
            GuardKey.FEED_RATE: number(self.feed_rate),
            GuardKey.FEED_RATE_REQUESTED: number(self.feed_rate_requested),
            GuardKey.FEED_LIMITED: format_value(bool(self.feed_limited)),
            GuardKey.LIMITING: self.limiting,
            GuardKey.PEAK_SPEED: number(self.peak_speed),
            GuardKey.DURATION: number(self.duration),
            GuardKey.PATH_LENGTH: number(self.path_length),
            GuardKey.CHECK_SAMPLES: count(self.check_samples),
            GuardKey.SETPOINTS: count(setpoints),
            GuardKey.CHORD_ERROR_MAX: number(self.chord_error_max),
            GuardKey.BLENDED_CORNERS: count(self.blended_corners),
            GuardKey.EXACT_STOPS: count(self.exact_stops),
        }
