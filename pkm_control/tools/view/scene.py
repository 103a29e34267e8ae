"""Scene geometry of the live view, as plain numpy data (no ROS).

Frame convention (no tf2): everything is given in the machine's base frame
{b} (``pkm_base``, ik_node's ``base_frame``), in metres, on the plane z = 0:
rail origin A = (0, 0), B = (L0, 0), x along AB (docs/kinematics.md).  The
workpiece frame {w} is not a tf frame either: its pose in {b} is the work
area's (:class:`~pkm_control.kinematics.WorkArea`): origin
``work_area.origin`` = centre - R(angle) (width/2, height/2), x axis at
``work_area.angle`` from the base x axis, so that the work area is
[0, width] x [0, height] in {w}.  :func:`workpiece_axes` draws {w}'s axes
in {b}.

Rails, sliders, struts and the tool point come from the kinematics of
:mod:`pkm_control.kinematics` (slider i at A_i + rho_i u_i, P the direct
kinematics in the geometry's assembly mode).  Every function is
vectorised: joint positions of shape (N, 2) give arrays with a leading N
axis, a single (2,) none.

Colour map of the velocity amplification (:func:`amplification_badness`,
:func:`badness_colours`): the worse of the two factors, in log scale
relative to its bound, b = max(ln lambda1 / ln lambda_max,
ln lambda2 / ln lambda_min) clipped to [0, 1]: 0 where J is isotropic
(lambda1 = lambda2 = 1), 1 on a bound (the paper's 1/3 and 3).  Colours run
green (b = 0) through yellow (b = 1/2) to red (b = 1); grey where lambda is
undefined (no IK solution).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from pkm_control.kinematics import (Geometry, WorkArea, direct_kinematics, evaluate,
                                    rail_directions, slider_positions)

__all__ = ['Mechanism', 'rail_segments', 'mechanism', 'z_slide', 'tool_path', 'work_area_outline',
           'workpiece_axes', 'amplification_badness', 'badness_colours', 'lambda_colours',
           'GREEN', 'YELLOW', 'RED', 'GREY']

# RGBA, components in [0, 1].
GREEN = (0.0, 0.85, 0.0, 1.0)
YELLOW = (1.0, 0.85, 0.0, 1.0)
RED = (1.0, 0.0, 0.0, 1.0)
GREY = (0.5, 0.5, 0.5, 1.0)


class Mechanism(NamedTuple):
    """The moving parts for joint positions rho, in the base frame (m).

    Shapes for N configurations (no leading N axis for a single one):
    ``sliders`` (N, 2, 2): C and D; ``tool`` (N, 2): P, NaN where the struts
    cannot close; ``struts`` (N, 2, 2, 2): strut i as [slider i, P];
    ``slider_angles`` (2,): rail directions alpha1, alpha2 (rad), the
    sliders' orientation; ``status`` (N,): the direct kinematics'
    :class:`~pkm_control.kinematics.PointStatus`.
    """

    sliders: np.ndarray
    tool: np.ndarray
    struts: np.ndarray
    slider_angles: np.ndarray
    status: np.ndarray


def rail_segments(geometry: Geometry) -> np.ndarray:
    """The two rails as segments over the joint range [0, Drho], base frame (m).

    :return: (2, 2, 2): rail i is [A_i, A_i + Drho u_i] with A_1 = (0, 0),
        A_2 = (L0, 0).
    """
    origins = np.array([[0.0, 0.0], [geometry.base_length, 0.0]])
    ends = origins + geometry.joint_range * rail_directions(geometry)
    return np.stack([origins, ends], axis=1)


def mechanism(geometry: Geometry, joints) -> Mechanism:
    """Sliders, tool point and struts for joint positions ``joints`` (m), base frame.

    :param joints: rho = (rho1, rho2) (m), shape (N, 2) or (2,).
    """
    rho = np.asarray(joints, dtype=float)
    single = rho.ndim == 1
    rho = np.atleast_2d(rho)
    c, d = slider_positions(geometry, rho)
    tool, status = direct_kinematics(geometry, rho)
    sliders = np.stack([c, d], axis=1)
    struts = np.stack([sliders, np.broadcast_to(tool[:, None, :], sliders.shape)], axis=2)
    angles = np.array([geometry.alpha1, geometry.alpha2])
    if single:
        return Mechanism(sliders[0], tool[0], struts[0], angles, status[0])
    return Mechanism(sliders, tool, struts, angles, status)


def z_slide(tool, z: float, z_range) -> tuple:
    """The Z slide drawn at the tool point: its stroke and the tool at its height (m, {b}).

    The z joint is the tool's z (its kinematics is the identity, base z
    axis); the mechanism lies in the plane z = 0 (z joint 0).

    :param tool: P = (x, y) (m), the direct kinematics of (rho1, rho2).
    :param z: The z joint (m).
    :param z_range: [z_min, z_max] (m), the stroke.
    :return: (stroke (2, 3): [(P, z_min), (P, z_max)], carriage (3,): (P, z)).
    """
    x, y = (float(v) for v in tool[:2])
    low, high = (float(v) for v in z_range)
    return np.array([[x, y, low], [x, y, high]]), np.array([x, y, float(z)])


def tool_path(geometry: Geometry, joints) -> np.ndarray:
    """Tool points P (N, 2) in the base frame (m) of joint positions (N, 2) (m).

    Joint positions (N, 3) (with z) give the same points: the paths are
    drawn in the plane of the mechanism.  Rows whose struts cannot close are
    left out (a polyline has no gap).
    """
    joints = np.asarray(joints, dtype=float)
    joints = joints[:, :2] if joints.ndim == 2 else joints.reshape(-1, 2)
    points, _ = direct_kinematics(geometry, joints)
    return points[np.isfinite(points).all(axis=1)]


def work_area_outline(work_area: WorkArea) -> np.ndarray:
    """The work area as a closed polyline (5, 2) in the base frame (m).

    Counter-clockwise from {w}'s origin; the last point repeats the first.
    """
    corners = work_area.corners_base()
    return np.vstack([corners, corners[:1]])


def workpiece_axes(work_area: WorkArea, length: float = None) -> np.ndarray:
    """{w}'s x and y axes drawn in the base frame (m).

    :param length: Length of each axis (m); default a quarter of the work
        area's shorter side.
    :return: (2, 2, 2): [origin, origin + length x_w] and [origin, origin + length y_w].
    """
    if length is None:
        length = 0.25 * min(work_area.width, work_area.height)
    origin = work_area.origin
    axes = work_area.rotation.T * length  # rows: x_w and y_w in {b}
    return np.stack([np.stack([origin, origin + axes[0]]),
                     np.stack([origin, origin + axes[1]])])


def amplification_badness(lambda1, lambda2, lambda_min: float,
                          lambda_max: float) -> np.ndarray:
    """How close the velocity amplification is to its bounds, in log scale, in [0, 1].

    b = max(ln lambda1 / ln lambda_max, ln lambda2 / ln lambda_min), clipped
    to [0, 1]: 0 at lambda1 = lambda2 = 1, 1 on (or past) a bound; NaN where
    a lambda is NaN.

    :param lambda1: Largest singular value of J, shape (N,).
    :param lambda2: Smallest singular value of J, shape (N,).
    :param lambda_min: Lower bound, in (0, 1).
    :param lambda_max: Upper bound, > 1.
    :raises ValueError: naming the bound outside its range.
    """
    if not 0.0 < lambda_min < 1.0:
        raise ValueError(f'lambda_min must be in (0, 1), got {lambda_min!r}')
    if not lambda_max > 1.0:
        raise ValueError(f'lambda_max must be > 1, got {lambda_max!r}')
    lambda1 = np.asarray(lambda1, dtype=float)
    lambda2 = np.asarray(lambda2, dtype=float)
    with np.errstate(divide='ignore', invalid='ignore'):
        upper = np.log(lambda1) / math.log(lambda_max)
        lower = np.log(lambda2) / math.log(lambda_min)
    badness = np.clip(np.maximum(upper, lower), 0.0, 1.0)
    badness[np.isnan(lambda1) | np.isnan(lambda2)] = np.nan
    return badness


def badness_colours(badness) -> np.ndarray:
    """RGBA colours (N, 4) of badness values (N,): green 0, yellow 1/2, red 1, grey NaN.

    Linear between the three stops, so each channel is monotone in b.
    """
    badness = np.asarray(badness, dtype=float)
    stops = np.array([GREEN, YELLOW, RED])
    at = np.array([0.0, 0.5, 1.0])
    clipped = np.clip(np.nan_to_num(badness, nan=0.0), 0.0, 1.0)
    colours = np.stack([np.interp(clipped, at, stops[:, k]) for k in range(4)], axis=-1)
    colours[np.isnan(badness)] = GREY
    return colours


def lambda_colours(geometry: Geometry, points, lambda_min: float,
                   lambda_max: float) -> np.ndarray:
    """RGBA colours (N, 4) of tool points (N, 2) (base frame, m) by their lambda.

    lambda1 and lambda2 from :func:`pkm_control.kinematics.evaluate`; see
    :func:`amplification_badness` and :func:`badness_colours`.
    """
    points = np.asarray(points, dtype=float).reshape(-1, 2)
    if not len(points):
        return np.zeros((0, 4))
    measures = evaluate(geometry, points)
    return badness_colours(amplification_badness(measures.lambda1, measures.lambda2,
                                                 lambda_min, lambda_max))
