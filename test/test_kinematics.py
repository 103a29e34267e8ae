"""The kinematics core against the paper's numbers and against identities.

The dimensions are the exact section-3.2 values of docs/kinematics.md (strut
length L = 1, and a scaled copy), never figures produced by our own code.
"""

import math
import re

import numpy as np
import pytest

from pkm_control import kinematics as kin
from pkm_control.kinematics import Geometry, GeometryError, PointStatus, WorkArea

SQRT = math.sqrt
# L0/L, Drho/L from docs/kinematics.md (biglide Drho are the 5-digit values given there).
PAPER = {
    'biglide1': dict(alpha1=0.0, alpha2=math.pi, base_length=2 * SQRT(18 / 19),
                     joint_range=0.54693, assembly_mode=-1),
    'biglide2': dict(alpha1=math.pi / 2, alpha2=math.pi / 2, base_length=2 / SQRT(19),
                     joint_range=0.52924, assembly_mode=1),
    'orthoglide': dict(alpha1=math.pi / 4, alpha2=3 * math.pi / 4, base_length=10 / SQRT(26),
                       joint_range=4 / SQRT(13), assembly_mode=1),
}


def paper_geometry(name, strut_length=1.0, **changes):
    spec = dict(PAPER[name], **changes)
    geom = Geometry(strut_length=1.0, **spec)
    return geom.scaled(strut_length)


def random_joints(geom, n, seed=0):
    rng = np.random.default_rng(seed)
    return rng.uniform(0.0, geom.joint_range, size=(n, 2))


def lambdas_at(geom, joints):
    points, status = kin.direct_kinematics(geom, np.atleast_2d(joints))
    assert (status == PointStatus.OK).all()
    return kin.velocity_amplification(kin.jacobian(geom, points, np.atleast_2d(joints)))


def bisect(func, low, high, iterations=200):
    """Root of a scalar function with a sign change on [low, high]."""
    f_low = func(low)
    for _ in range(iterations):
        mid = 0.5 * (low + high)
        if (func(mid) > 0) == (f_low > 0):
            low, f_low = mid, func(mid)
        else:
            high = mid
    return 0.5 * (low + high)


@pytest.mark.parametrize('name', sorted(PAPER))
@pytest.mark.parametrize('strut_length', [1.0, 1.06])
def test_dk_of_ik_and_ik_of_dk_are_identities_over_the_workspace(name, strut_length):
    geom = paper_geometry(name, strut_length)
    joints = random_joints(geom, 100_000, seed=1)
    points, dk_status = kin.direct_kinematics(geom, joints)
    assert (dk_status == PointStatus.OK).all()
    ik_joints, ik_status = kin.inverse_kinematics(geom, points)
    assert (ik_status == PointStatus.OK).all()
    tol = 1e-12 * strut_length
    assert np.abs(ik_joints - joints).max() <= tol
    again, _ = kin.direct_kinematics(geom, ik_joints)
    assert np.abs(again - points).max() <= tol
    chunked = kin.evaluate(geom, points, chunk=4096)
    assert (chunked.status == PointStatus.OK).all()
    assert np.abs(chunked.joints - joints).max() <= tol


@pytest.mark.parametrize('name', sorted(PAPER))
@pytest.mark.parametrize('assembly_mode', [1, -1])
def test_dk_of_one_point_agrees_with_the_vectorised_dk(name, assembly_mode):
    # Beyond the stroke too (joint_range 3 L), so that configurations where
    # the struts cannot close are compared as well: NaN in both.
    geom = paper_geometry(name, 1.06, assembly_mode=assembly_mode, joint_range=3.0)
    joints = random_joints(geom, 2000, seed=4)
    expected, status = kin.direct_kinematics(geom, joints)
    assert (status == PointStatus.NO_DK_SOLUTION).any() and (status == PointStatus.OK).any()
    for rho, point in zip(joints.tolist(), expected):
        got = kin.direct_kinematics_point(geom, *rho)
        assert isinstance(got[0], float) and isinstance(got[1], float)
        assert np.allclose(got, point, rtol=0.0, atol=1e-12, equal_nan=True), (rho, got, point)


def test_arbitrary_rail_angles_and_modes_round_trip():
    rng = np.random.default_rng(7)
    checked = 0
    for _ in range(40):
        geom = Geometry(alpha1=rng.uniform(-math.pi, math.pi),
                        alpha2=rng.uniform(-math.pi, math.pi),
                        base_length=rng.uniform(0.2, 2.5), strut_length=1.0,
                        joint_range=rng.uniform(0.2, 1.5),
                        working_mode=tuple(rng.choice([-1, 1], 2)),
                        assembly_mode=int(rng.choice([-1, 1])))
        joints = random_joints(geom, 2000, seed=checked)
        points, status = kin.direct_kinematics(geom, joints)
        ik_joints, ik_status = kin.inverse_kinematics(geom, points)
        # Keep configurations that this geometry's working mode reaches and
        # that are well away from the serial singularity, where IK is exact.
        _, serial = kin.singularity_distances(geom, points, joints)
        a, b = kin.jacobians(geom, points, joints)
        same_branch = (np.sign(b) == np.array(geom.working_mode)).all(axis=1)
        usable = (status == PointStatus.OK) & same_branch & (serial > 1e-3)
        if not usable.any():
            continue
        checked += 1
        assert (ik_status[usable] == PointStatus.OK).all()
        assert np.abs(ik_joints[usable] - joints[usable]).max() < 1e-9
    assert checked >= 10


@pytest.mark.parametrize('name', sorted(PAPER))
def test_jacobian_matches_central_differences_of_dk(name):
    geom = paper_geometry(name, 1.06)
    joints = random_joints(geom, 500, seed=3)
    points, _ = kin.direct_kinematics(geom, joints)
    jac = kin.jacobian(geom, points, joints)
    step = 1e-6
    for i in range(2):
        offset = np.zeros(2)
        offset[i] = step
        plus, _ = kin.direct_kinematics(geom, joints + offset)
        minus, _ = kin.direct_kinematics(geom, joints - offset)
        numeric = (plus - minus) / (2 * step)
        assert np.abs(numeric - jac[:, :, i]).max() < 1e-6
    inverse = kin.inverse_jacobian(geom, points, joints)
    assert np.abs(np.einsum('nij,njk->nik', inverse, jac) - np.eye(2)).max() < 1e-9


def test_inverse_jacobian_matches_central_differences_of_ik():
    geom = paper_geometry('orthoglide', 1.06)
    joints = random_joints(geom, 500, seed=4)
    points, _ = kin.direct_kinematics(geom, joints)
    inverse = kin.inverse_jacobian(geom, points, joints)
    step = 1e-6
    for i in range(2):
        offset = np.zeros(2)
        offset[i] = step
        plus, _ = kin.inverse_kinematics(geom, points + offset)
        minus, _ = kin.inverse_kinematics(geom, points - offset)
        assert np.abs((plus - minus) / (2 * step) - inverse[:, :, i]).max() < 1e-6


def test_lambdas_are_the_singular_values_of_j():
    geom = paper_geometry('biglide2', 2.0)
    joints = random_joints(geom, 300, seed=5)
    points, _ = kin.direct_kinematics(geom, joints)
    jac = kin.jacobian(geom, points, joints)
    lam1, lam2 = kin.velocity_amplification(jac)
    svd = np.linalg.svd(jac, compute_uv=False)
    assert np.allclose(lam1, svd[:, 0], rtol=1e-12)
    assert np.allclose(lam2, svd[:, 1], rtol=1e-12)
    evaluation = kin.evaluate(geom, points)
    assert np.allclose(evaluation.lambda1, svd[:, 0], rtol=1e-12)
    assert np.allclose(evaluation.lambda2, svd[:, 1], rtol=1e-12)


def test_orthoglide_is_isotropic_with_legs_along_rails_at_the_rail_crossing():
    geom = paper_geometry('orthoglide', 1.06)
    rho = geom.base_length / SQRT(2) - geom.strut_length
    point, status = kin.direct_kinematics(geom, [rho, rho])
    assert status == PointStatus.OK
    assert np.allclose(point, [geom.base_length / 2, geom.base_length / 2], atol=1e-12)
    lam1, lam2 = lambdas_at(geom, [rho, rho])
    assert lam1[0] == pytest.approx(1.0, abs=1e-12)
    assert lam2[0] == pytest.approx(1.0, abs=1e-12)


@pytest.mark.parametrize('name', sorted(PAPER))
def test_lambda_stays_within_the_paper_bounds_over_the_joint_box(name):
    geom = paper_geometry(name)
    grid = np.linspace(0.0, geom.joint_range, 301)
    joints = np.stack(np.meshgrid(grid, grid), axis=-1).reshape(-1, 2)
    lam1, lam2 = lambdas_at(geom, joints)
    # The biglide Drho are printed to 5 digits, so a corner may pass the
    # bound by the rounding: 1e-5 relative.
    assert lam1.max() <= 3.0 * (1 + 1e-5)
    assert lam2.min() >= (1 / 3) * (1 - 1e-5)


def test_biglide1_dimensions_come_from_the_binding_configurations():
    # L0 puts lambda_max = 3 at rho = (0, 0) ...
    def lambda_max_at_origin(base_length):
        geom = paper_geometry('biglide1', base_length=base_length)
        return lambdas_at(geom, [0.0, 0.0])[0][0] - 3.0
    base_length = bisect(lambda_max_at_origin, 1.5, 1.99)
    assert base_length == pytest.approx(2 * SQRT(18 / 19), rel=1e-12)

    # ... and Drho puts lambda_min = 1/3 at (Drho, Drho): Table 1's 0.547.
    def lambda_min_at_far_corner(joint_range):
        geom = paper_geometry('biglide1', joint_range=joint_range)
        return lambdas_at(geom, [joint_range, joint_range])[1][0] - 1 / 3
    joint_range = bisect(lambda_min_at_far_corner, 0.3, 0.7)
    assert joint_range == pytest.approx(0.54693, abs=5e-6)
    assert round(joint_range, 3) == 0.547


def test_biglide2_dimensions_come_from_the_binding_configurations():
    # lambda_max = 3 wherever CD is horizontal (rho1 = rho2) ...
    geom = paper_geometry('biglide2')
    for rho in (0.0, 0.2, geom.joint_range):
        assert lambdas_at(geom, [rho, rho])[0][0] == pytest.approx(3.0, rel=1e-12)

    # ... and lambda_min = 1/3 at (0, Drho): Table 1's 0.529.
    def lambda_min_at_corner(joint_range):
        g = paper_geometry('biglide2', joint_range=joint_range)
        return lambdas_at(g, [0.0, joint_range])[1][0] - 1 / 3
    joint_range = bisect(lambda_min_at_corner, 0.3, 0.8)
    assert joint_range == pytest.approx(0.52924, abs=5e-6)


def test_orthoglide_reaches_lambda_max_at_both_ends_of_the_diagonal():
    geom = paper_geometry('orthoglide')
    for rho in (0.0, geom.joint_range):
        assert lambdas_at(geom, [rho, rho])[0][0] == pytest.approx(3.0, rel=1e-12)


def joints_with_sliders_two_struts_apart(geom, rho1):
    """rho2 >= 0 with |D - C| = 2L, from |B + rho2 u2 - C|^2 = 4 L^2."""
    c, _ = kin.slider_positions(geom, [rho1, 0.0])
    u2 = kin.rail_directions(geom)[1]
    rel = np.array([geom.base_length, 0.0]) - c
    b = 2 * rel @ u2
    cc = rel @ rel - 4 * geom.strut_length ** 2
    return (-b + math.sqrt(b * b - 4 * cc)) / 2


def test_det_a_vanishes_when_c_d_and_p_are_aligned():
    geom = Geometry(alpha1=0.3, alpha2=2.5, base_length=1.2, strut_length=1.0, joint_range=3.0)
    rho2 = joints_with_sliders_two_struts_apart(geom, 0.4)
    joints = np.array([[0.4, rho2]])
    c, d = kin.slider_positions(geom, joints)
    point = 0.5 * (c + d)  # the only point at distance L from both: on CD
    a, _ = kin.jacobians(geom, point, joints)
    assert abs(np.linalg.det(a[0])) < 1e-12
    parallel, _ = kin.singularity_distances(geom, point, joints)
    assert parallel[0] < 1e-12
    lam1, _ = kin.velocity_amplification(kin.jacobian(geom, point, joints))
    assert not np.isfinite(lam1[0]) or lam1[0] > 1e9
    # Both assembly modes meet there.
    for mode in (1, -1):
        dk, status = kin.direct_kinematics(geom.replace(assembly_mode=mode), joints)
        assert np.allclose(dk, point, atol=1e-7)


def test_det_b_vanishes_when_a_strut_is_perpendicular_to_its_rail():
    geom = paper_geometry('biglide2', 1.06)
    rho1 = 0.3
    c, _ = kin.slider_positions(geom, [rho1, 0.0])
    u1 = kin.rail_directions(geom)[0]
    for side in (1.0, -1.0):  # the side from which leg 2 reaches the point
        point = c + side * geom.strut_length * np.array([-u1[1], u1[0]])
        joints, status = kin.inverse_kinematics(geom, point)
        if np.isfinite(joints).all():
            break
    assert joints[0] == pytest.approx(rho1, abs=1e-7)
    _, b = kin.jacobians(geom, point[None], joints[None])
    assert abs(b[0, 0] * b[0, 1]) < 1e-12
    _, serial = kin.singularity_distances(geom, point[None], joints[None])
    assert serial[0] < 1e-12


def test_unreachable_points_get_the_reason():
    geom = paper_geometry('orthoglide', 1.0)
    inside, _ = kin.direct_kinematics(geom, [0.5, 0.5])
    far_above = [geom.base_length / 2, 10.0]
    past_the_stroke, _ = kin.direct_kinematics(geom.replace(joint_range=5.0), [1.6, 1.6])
    other_mode, _ = kin.direct_kinematics(geom.replace(assembly_mode=-1), [0.5, 0.5])
    points = np.array([inside, far_above, past_the_stroke, other_mode, [np.nan, 0.0]])
    joints, status = kin.inverse_kinematics(geom, points)
    assert list(status) == [PointStatus.OK, PointStatus.NO_IK_SOLUTION,
                            PointStatus.OUTSIDE_JOINT_RANGE, PointStatus.OTHER_ASSEMBLY_MODE,
                            PointStatus.NON_FINITE]
    assert np.isnan(joints[1]).any() and np.isnan(joints[4]).all()
    assert list(kin.evaluate(geom, points).status) == list(status)
    assert 'strut length' in kin.status_reason(status[1])


def test_dk_reports_impossible_joint_positions():
    geom = paper_geometry('biglide1', 1.0)
    joints = np.array([[0.1, 0.1], [-0.05, 0.2], [0.0, -3.0], [np.inf, 0.0]])
    wide = geom.replace(base_length=5.0)  # sliders farther than 2L apart
    _, status = kin.direct_kinematics(geom, joints)
    assert list(status[:2]) == [PointStatus.OK, PointStatus.OUTSIDE_JOINT_RANGE]
    assert status[3] == PointStatus.NON_FINITE
    _, wide_status = kin.direct_kinematics(wide, [[0.0, 0.0]])
    assert wide_status[0] == PointStatus.NO_DK_SOLUTION


def test_single_points_keep_their_shape():
    geom = paper_geometry('orthoglide')
    joints, status = kin.inverse_kinematics(geom, [0.98, 0.98])
    assert joints.shape == (2,) and int(status) == PointStatus.OK
    point, _ = kin.direct_kinematics(geom, joints)
    assert point.shape == (2,)


@pytest.mark.parametrize('field,value,words', [
    ('strut_length', 0.0, 'strut_length (L) must be > 0'),
    ('base_length', -1.0, 'base_length (L0) must be > 0'),
    ('joint_range', 0.0, 'joint_range (Drho) must be > 0'),
    ('alpha1', float('nan'), 'alpha1 must be finite'),
    ('assembly_mode', 0, 'assembly_mode must be +1 or -1'),
    ('working_mode', (1, 2), 'working_mode must be two values'),
])
def test_invalid_geometry_is_refused_naming_the_field(field, value, words):
    spec = dict(alpha1=0.0, alpha2=math.pi, base_length=1.9, strut_length=1.0, joint_range=0.5)
    spec[field] = value
    with pytest.raises(GeometryError, match=re.escape(words)):
        Geometry(**spec)


def test_unknown_preset_is_refused_with_the_known_names():
    from pkm_control.machine import preset_machine
    with pytest.raises(GeometryError, match='architecture must be one of biglide1, biglide2, '
                                            'orthoglide or custom'):
        preset_machine('triglide')


def test_workpiece_frame_has_its_origin_at_a_corner_and_axes_along_the_sides():
    area = WorkArea(center=(1.0, 0.8), angle=math.pi / 4, width=1.0, height=0.5)
    corners = area.corners_base()
    assert np.allclose(area.to_base([0.0, 0.0]), area.origin)
    assert np.allclose(corners.mean(axis=0), [1.0, 0.8])
    side = corners[1] - corners[0]
    assert np.allclose(side, [math.cos(math.pi / 4), math.sin(math.pi / 4)])
    assert np.linalg.norm(corners[3] - corners[0]) == pytest.approx(0.5)
    points = np.random.default_rng(0).uniform(-1, 2, size=(100, 2))
    assert np.allclose(area.to_workpiece(area.to_base(points)), points, atol=1e-14)
    assert area.contains([[0.5, 0.25], [1.0, 0.5]]).all()
    assert not area.contains([[1.01, 0.25], [0.5, -0.01]]).any()
    with pytest.raises(GeometryError, match='width and height must be > 0'):
        WorkArea(center=(0, 0), angle=0.0, width=0.0, height=1.0)
