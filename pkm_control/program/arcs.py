"""Arcs in the XY plane as chords with exact ends (no ROS).

Shared by the interpreter and ``tools/toolpath.py``: the centre of an R
arc, the sweep, and the chord vertices at most ``chord_tolerance`` from the
true circle, the last one exactly the end point.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ['ARC_RADIUS_TOLERANCE', 'ARC_RADIUS_TOLERANCE_RELATIVE', 'SAME_POINT',
           'r_centre', 'radius_mismatch', 'arc_vertices']

# An I/J arc is refused only when its end radius differs from its start
# radius by more than both of these (the LinuxCNC rule), so programs
# rounded to 3 decimals in mm or 4 in inches still run.
ARC_RADIUS_TOLERANCE = 5e-6            # m
ARC_RADIUS_TOLERANCE_RELATIVE = 1e-3   # of the start radius

# Two moves closer than this (m) count as the same point: 1e-12 m is far
# below any axis resolution and far above round-off of metre-scale values.
SAME_POINT = 1e-12


def r_centre(start, end, radius_signed: float, clockwise: bool):
    """Centre (2,) of the R-form arc, or (None, half chord) when R is too small.

    R > 0 is the arc of at most 180 degrees, R < 0 the longer one; a half
    chord longer than |R| within the radius tolerances counts as a half
    circle.  The caller refuses R = 0 and a zero chord.
    """
    start = np.asarray(start, dtype=float)
    end = np.asarray(end, dtype=float)
    radius = abs(radius_signed)
    chord = end - start
    distance = math.hypot(chord[0], chord[1])
    half = distance / 2.0
    if half > radius:
        if half - radius > max(ARC_RADIUS_TOLERANCE, ARC_RADIUS_TOLERANCE_RELATIVE * radius):
            return None, half
        half = radius
    height = math.sqrt(max(radius * radius - half * half, 0.0))
    left = np.array([-chord[1], chord[0]]) / distance
    # The centre of the shorter arc lies to the left of start->end for a
    # counter-clockwise arc; R < 0 asks for the longer arc.
    side = (1.0 if not clockwise else -1.0) * (1.0 if radius_signed > 0 else -1.0)
    return (start + end) / 2.0 + side * height * left, half


def radius_mismatch(r_start: float, r_end: float) -> bool:
    """True when end and start radii differ beyond both tolerances."""
    mismatch = abs(r_end - r_start)
    return mismatch > ARC_RADIUS_TOLERANCE and mismatch > ARC_RADIUS_TOLERANCE_RELATIVE * r_start


def arc_vertices(start, end, centre, clockwise: bool, chord_tolerance: float):
    """Chord vertices after ``start`` of the arc to ``end`` and their sweep fractions.

    An end radius other than the start radius (within the tolerances) is
    met by a spiral.  ``start == end`` is a full circle.

    :return: (xy (count, 2), t (count,)) with ``xy[-1] == end`` exactly and
        ``t[-1] == 1``; t is the fraction of the sweep at each vertex (a
        helix interpolates z with it).
    """
    start = np.asarray(start, dtype=float)
    end = np.asarray(end, dtype=float)
    r_start = math.hypot(start[0] - centre[0], start[1] - centre[1])
    r_end = math.hypot(end[0] - centre[0], end[1] - centre[1])
    a_start = math.atan2(start[1] - centre[1], start[0] - centre[0])
    a_end = math.atan2(end[1] - centre[1], end[0] - centre[0])
    if math.hypot(end[0] - start[0], end[1] - start[1]) <= SAME_POINT:
        sweep = 2.0 * math.pi
    else:
        sweep = (a_end - a_start) % (2.0 * math.pi) if not clockwise \
            else (a_start - a_end) % (2.0 * math.pi)
        if sweep == 0.0:  # end is the start up to round-off of the angles
            sweep = 2.0 * math.pi
    r_max = max(r_start, r_end)
    # A chord spanning angle t lies r (1 - cos(t/2)) inside the circle; at
    # most a quarter turn per chord keeps the polygon a fair circle even
    # for a tolerance as large as the radius.
    step = 2.0 * math.acos(1.0 - chord_tolerance / r_max) if chord_tolerance < r_max \
        else math.pi
    step = min(step, math.pi / 2.0)
    count = max(1, math.ceil(sweep / step - 1e-12))
    t = np.arange(1, count + 1) / count
    angles = a_start + (-sweep if clockwise else sweep) * t
    radii = r_start + (r_end - r_start) * t
    xy = np.asarray(centre)[:2] + radii[:, None] * np.stack([np.cos(angles), np.sin(angles)],
                                                            axis=1)
    xy[-1] = end[:2]
    t[-1] = 1.0
    return xy, t
