"""Dimension synthesis and workspace analysis against the paper's Tables 1 and 2.

The expected values are the paper's (Wenger, Gosselin, Chablat, section
3.2) and the closed forms and identities of docs/kinematics.md; the inside
checks use the kinematics core directly, not the design module's own
verification.
"""

import json
import math
import pickle

import numpy as np
import pytest

from pkm_control import kinematics as kin
from pkm_control import design
from pkm_control.design import PRESETS, cli as design_cli, sizing

PAPER_TABLE1 = {  # L0/L, Drho/L, S/L^2
    'biglide1': (1.946, 0.547, 0.107),
    'biglide2': (0.458, 0.529, 0.249),
    'orthoglide': (1.961, 1.109, 0.885),
}
PAPER_TABLE2 = {  # L0, L, Drho (m), envelope (m^2) for S = 1 m^2
    'biglide1': (5.95, 3.05, 1.67, 16.45),
    'biglide2': (0.92, 2.00, 1.06, 8.50),
    'orthoglide': (2.08, 1.06, 1.18, 3.91),
}
PAPER_SQUARE_BIGLIDE2 = (1.075, 2.348, 1.242)  # L0, L, Drho for a 1 m^2 square
NAMES = sorted(PAPER_TABLE1)


def preset(name, shape='rectangle', target_area=1.0):
    spec = PRESETS[name]
    return design.design_for_area(spec['alpha1'], spec['alpha2'], target_area,
                                  spec['lambda_min'], spec['lambda_max'],
                                  spec['working_mode'], spec['assembly_mode'], shape)


def rel(ours, paper):
    return abs(ours - paper) / abs(paper)


def lambdas_at_joints(geom, joints):
    joints = np.atleast_2d(joints)
    points, status = kin.direct_kinematics(geom, joints)
    lam1, lam2 = kin.velocity_amplification(kin.jacobian(geom, points, joints))
    return lam1, lam2, points


def rectangle_samples(work, per_side=1500, interior=25):
    """Base-frame points on a WorkArea's sides (corners included) and inside."""
    s = np.linspace(0.0, 1.0, per_side + 1)
    w, h = work.width, work.height
    sides = np.concatenate([
        np.stack([s * w, 0 * s], 1), np.stack([0 * s + w, s * h], 1),
        np.stack([s * w, 0 * s + h], 1), np.stack([0 * s, s * h], 1)])
    g = np.linspace(0.0, 1.0, interior)
    gx, gy = np.meshgrid(g * w, g * h)
    return work.to_base(np.concatenate([sides, np.stack([gx.ravel(), gy.ravel()], 1)]))


def inside(geom, work, lambda_min=1 / 3, lambda_max=3.0, joint_tolerance=0.0,
           lambda_tolerance=1e-9):
    """IK of dense samples: in the assembly mode, joints in the box, lambda in bounds."""
    ev = kin.evaluate(geom, rectangle_samples(work))
    finite = np.isfinite(ev.joints).all(axis=1)
    if not finite.all():
        return False
    c, d = kin.slider_positions(geom, ev.joints)
    p = rectangle_samples(work)
    det_a = (p - c)[:, 0] * (p - d)[:, 1] - (p - c)[:, 1] * (p - d)[:, 0]
    tol = joint_tolerance * geom.strut_length
    return bool((det_a * geom.assembly_mode > 0).all()
                and (ev.joints >= -tol).all() and (ev.joints <= geom.joint_range + tol).all()
                and (ev.lambda1 <= lambda_max * (1 + lambda_tolerance)).all()
                and (ev.lambda2 >= lambda_min * (1 - lambda_tolerance)).all())


# ---------------------------------------------------------------- Table 1

@pytest.mark.parametrize('name', NAMES)
def test_table1_dimensions_within_0p2_percent(name):
    unit = preset(name).unit_geometry
    assert unit.strut_length == 1.0
    assert rel(unit.base_length, PAPER_TABLE1[name][0]) < 0.002
    assert rel(unit.joint_range, PAPER_TABLE1[name][1]) < 0.002


def test_table1_closed_forms():
    # docs/kinematics.md: L0 from lambda_max = 3 at rho = (0, 0); orthoglide Drho closed form.
    assert preset('biglide1').unit_geometry.base_length == pytest.approx(
        2 * math.sqrt(18 / 19), rel=1e-12)
    assert preset('biglide2').unit_geometry.base_length == pytest.approx(
        2 / math.sqrt(19), rel=1e-12)
    assert preset('orthoglide').unit_geometry.base_length == pytest.approx(
        10 / math.sqrt(26), rel=1e-12)
    assert preset('orthoglide').unit_geometry.joint_range == pytest.approx(
        4 / math.sqrt(13), rel=1e-9)


@pytest.mark.parametrize('name, bound, corners', [
    ('biglide1', 'lambda_min', [(1, 1)]),
    ('biglide2', 'lambda_min', [(0, 1), (1, 0)]),   # symmetric machine: either corner
    ('orthoglide', 'lambda_max', [(1, 1)]),
])
def test_binding_configurations(name, bound, corners):
    result = preset(name)
    unit = result.unit_geometry
    assert result.l0_binding.bound == 'lambda_max'
    assert result.l0_binding.joints == (0.0, 0.0)
    drho = result.drho_binding
    assert drho.bound == bound
    scaled = np.array(drho.joints) / result.geometry.joint_range
    assert any(np.allclose(scaled, c, atol=1e-6) for c in corners), drho
    # At the binding corner the bound is met exactly (independent lambda computation).
    lam1, lam2, _ = lambdas_at_joints(unit, np.array(corners[0], float) * unit.joint_range)
    value = lam1[0] if bound == 'lambda_max' else lam2[0]
    assert value == pytest.approx(drho.bound_value, rel=1e-9)
    lam1, _, _ = lambdas_at_joints(unit, [0.0, 0.0])
    assert lam1[0] == pytest.approx(3.0, rel=1e-12)


def test_biglide2_l0_bound_holds_along_the_diagonal():
    unit = preset('biglide2').unit_geometry
    t = np.linspace(0, unit.joint_range, 11)
    lam1, _, _ = lambdas_at_joints(unit, np.stack([t, t], 1))
    np.testing.assert_allclose(lam1, 3.0, rtol=1e-12)
    assert 'rho1 = rho2' in preset('biglide2').l0_binding.where


@pytest.mark.parametrize('name', NAMES)
def test_joint_range_is_the_largest_box_keeping_the_bounds(name):
    unit = preset(name).unit_geometry
    for factor, keeps in ((1.0, True), (1.002, False)):
        g = unit.replace(joint_range=unit.joint_range * factor)
        t = np.linspace(0, g.joint_range, 121)
        r1, r2 = np.meshgrid(t, t)
        lam1, lam2, _ = lambdas_at_joints(g, np.stack([r1.ravel(), r2.ravel()], 1))
        ok = (lam1 <= 3 * (1 + 1e-9)).all() and (lam2 >= (1 - 1e-9) / 3).all()
        assert ok == keeps, (factor, lam1.max(), lam2.min())


@pytest.mark.parametrize('name', NAMES)
def test_workspace_has_no_singularity_and_boundary_is_reachable(name):
    unit = preset(name).unit_geometry
    parallel, serial = design.singularity_margins(unit)
    assert parallel > 0.1 and serial > 0.1
    boundary = design.workspace_boundary(unit, 64)
    joints, status = kin.inverse_kinematics(unit, boundary)
    assert (status == kin.PointStatus.OK).all()
    # The boundary is the image of the box edges: one joint at 0 or Drho.
    on_edge = np.minimum(np.abs(joints), np.abs(joints - unit.joint_range)).min(axis=1)
    assert on_edge.max() < 1e-9


@pytest.mark.parametrize('name', NAMES)
def test_table1_work_area_within_2_percent(name):
    assert rel(preset(name).unit_area, PAPER_TABLE1[name][2]) < 0.02


def test_fixed_orientations_match_kinematics_md():
    # docs/kinematics.md: the 45-degree square of biglide1 is 0.1083 L^2, the
    # orthoglide's 0.8863 L^2; an axis-aligned rectangle is about 29 % smaller.
    b1 = preset('biglide1').unit_geometry
    o = preset('orthoglide').unit_geometry
    assert design.largest_rectangle(b1, angle=math.pi / 4).area == pytest.approx(0.1083, rel=1e-3)
    at_45 = design.largest_rectangle(o, angle=math.pi / 4).area
    assert at_45 == pytest.approx(0.8863, rel=1e-3)
    assert design.largest_rectangle(o, angle=0.0).area / at_45 == pytest.approx(0.71, abs=0.02)
    # The best orientation is at least as good as any fixed one.
    assert preset('biglide1').unit_area >= design.largest_rectangle(b1, angle=math.pi / 4).area


# ---------------------------------------------------------------- Table 2

@pytest.mark.parametrize('name', NAMES)
def test_table2_dimensions_within_1_percent(name):
    g = preset(name).geometry
    l0, length, drho, _ = PAPER_TABLE2[name]
    assert rel(g.base_length, l0) < 0.01
    assert rel(g.strut_length, length) < 0.01
    assert rel(g.joint_range, drho) < 0.01


@pytest.mark.parametrize('name', NAMES)
def test_table2_envelope(name):
    result = preset(name)
    paper_s = PAPER_TABLE1[name][2]
    paper_envelope = PAPER_TABLE2[name][3]
    # The envelope geometry reproduces the paper's figure at the paper's S
    # (Table 2 scales Table 1 by 1/sqrt(S)) ...
    assert rel(result.unit_envelope / paper_s, paper_envelope) < 0.01
    # ... and with our S it differs by exactly the S ratio, which Table 1
    # bounds to 2 %.
    assert result.envelope.area == pytest.approx(result.unit_envelope / result.unit_area,
                                                 rel=1e-9)
    assert rel(result.envelope.area, paper_envelope) < 0.025


def test_biglide1_envelope_closed_form():
    # Rails on AB, P lowest at rho = (Drho, Drho): width L0, depth sqrt(L^2 - |CD|^2/4).
    g = preset('biglide1').unit_geometry
    env = design.envelope(g)
    assert env.width == pytest.approx(g.base_length, rel=1e-12)
    assert env.height == pytest.approx(
        math.sqrt(1 - ((g.base_length - 2 * g.joint_range) / 2) ** 2), rel=1e-9)


def test_biglide2_square_variant_within_0p5_percent():
    result = preset('biglide2', shape='square')
    g = result.geometry
    for ours, paper in zip((g.base_length, g.strut_length, g.joint_range),
                           PAPER_SQUARE_BIGLIDE2):
        assert rel(ours, paper) < 0.005
    assert result.rectangle.width == pytest.approx(result.rectangle.height, rel=1e-12)
    assert abs(result.rectangle.angle) < 1e-9   # sides parallel to AB
    assert result.unit_area == pytest.approx(0.1816, rel=1e-3)   # docs/kinematics.md


def test_scaling_identities():
    one, four = preset('orthoglide'), preset('orthoglide', target_area=4.0)
    assert four.geometry.strut_length == pytest.approx(2 * one.geometry.strut_length, rel=1e-12)
    assert four.geometry.base_length == pytest.approx(2 * one.geometry.base_length, rel=1e-12)
    assert four.envelope.area == pytest.approx(4 * one.envelope.area, rel=1e-9)
    assert four.work_area.area == pytest.approx(4.0, rel=1e-8)


# ---------------------------------------------------------------- inscribed rectangles

@pytest.mark.parametrize('name, shape', [(n, 'rectangle') for n in NAMES]
                         + [('biglide2', 'square')])
def test_work_area_inside_and_tight(name, shape):
    result = preset(name, shape)
    g, work = result.geometry, result.work_area
    assert work.area == pytest.approx(1.0, rel=1e-8)
    # A guard with exact joint bounds accepts the whole boundary, corners included.
    assert inside(g, work, joint_tolerance=0.0)
    for grow in ((1.01, 1.0), (1.0, 1.01)):
        bigger = kin.WorkArea(work.center, work.angle, work.width * grow[0],
                              work.height * grow[1])
        assert not inside(g, bigger, joint_tolerance=1e-9)


@pytest.mark.parametrize('name', NAMES)
def test_work_area_of_a_geometry_matches_the_design(name):
    result = preset(name)
    work = design.work_area(result.geometry)
    assert work.area == pytest.approx(result.work_area.area, rel=1e-6)
    assert inside(result.geometry, work)


def test_hand_built_orthoglide_scales_with_l_squared():
    g = kin.Geometry(math.pi / 4, 3 * math.pi / 4, 10 / math.sqrt(26) * 1.06, 1.06,
                     4 / math.sqrt(13) * 1.06)
    work = design.work_area(g)
    assert work.area == pytest.approx(preset('orthoglide').unit_area * 1.06 ** 2, rel=1e-6)
    assert work.angle == pytest.approx(math.pi / 4, abs=1e-9)
    assert inside(g, work)


def test_work_area_where_the_box_breaks_the_bounds():
    # Orthoglide with a longer stroke: part of the box exceeds lambda_max,
    # so the work area must stay where the bounds hold.
    unit = preset('orthoglide').unit_geometry
    g = unit.replace(joint_range=1.35)
    assert not design.box_keeps_bounds(g)
    work = design.work_area(g)
    assert inside(g, work)
    assert work.area > 0.5


def test_largest_square_and_given_orientation():
    o = preset('orthoglide').unit_geometry
    sq = design.largest_square(o)
    assert sq.width == pytest.approx(sq.height, rel=1e-12)
    # The orthoglide's best rectangle is itself a square at 45 degrees.
    assert sq.area == pytest.approx(preset('orthoglide').unit_area, rel=1e-6)
    tilted = design.largest_rectangle(o, angle=math.radians(20))
    assert tilted.angle == pytest.approx(math.radians(20), abs=1e-12)
    assert inside(o, tilted.shrunk(1e-9).work_area())
    assert not inside(o, tilted.resized(1.01).work_area(), joint_tolerance=1e-9)


def test_orthoglide_isotropic_point():
    g = preset('orthoglide').geometry
    point, joints, lam1, lam2 = design.isotropic_point(g)
    expected = g.base_length / math.sqrt(2) - g.strut_length
    np.testing.assert_allclose(joints, [expected, expected], atol=1e-4 * g.strut_length)
    np.testing.assert_allclose(point, [g.base_length / 2] * 2, atol=1e-4 * g.strut_length)
    assert lam1 == pytest.approx(1.0, abs=1e-9) and lam2 == pytest.approx(1.0, abs=1e-9)


def test_bad_inputs_are_design_errors():
    with pytest.raises(design.DesignError, match='target_area'):
        design.design_for_area(0.0, math.pi, target_area=-1.0, assembly_mode=-1)
    with pytest.raises(design.DesignError, match='shape'):
        design.design_for_area(0.0, math.pi, shape='circle', assembly_mode=-1)
    with pytest.raises(design.DesignError, match='lambda'):
        design.design_for_area(0.0, math.pi, lambda_min=2.0, assembly_mode=-1)
    # Parallel rails pointing up with P below them: no configuration in the working mode.
    with pytest.raises(design.DesignError, match='no base length'):
        design.design_for_area(math.pi / 2, math.pi / 2, assembly_mode=-1)


def test_results_are_cached_and_hashable():
    assert preset('biglide2') is preset('biglide2')
    hash(preset('biglide2').geometry)


def _fresh_unit_design(args):
    sizing._unit_design.cache_clear()
    return sizing._unit_design(*args)


def test_the_disk_cache_gives_what_computing_gives_and_only_for_the_same_code(
        tmp_path, monkeypatch):
    args = (math.pi / 4, 3 * math.pi / 4, 1 / 3, 3.0, (1, 1), 1, 'rectangle')
    monkeypatch.setenv(sizing.CACHE_DIR_VARIABLE, '')  # off: computed
    computed = _fresh_unit_design(args)
    monkeypatch.setenv(sizing.CACHE_DIR_VARIABLE, str(tmp_path))
    calls = []
    compute = sizing._compute_unit_design
    monkeypatch.setattr(sizing, '_compute_unit_design',
                        lambda *a: calls.append(a) or compute(*a))
    assert _fresh_unit_design(args) == computed and len(calls) == 1  # computed, stored
    files = list(tmp_path.glob('unit_design_*.pickle'))
    assert len(files) == 1
    assert _fresh_unit_design(args) == computed and len(calls) == 1  # read back
    # Another version of the design code: its own file, computed again.
    monkeypatch.setattr(sizing, '_source_digest', lambda: 'another version')
    assert _fresh_unit_design(args) == computed and len(calls) == 2
    monkeypatch.undo()
    monkeypatch.setenv(sizing.CACHE_DIR_VARIABLE, str(tmp_path))
    monkeypatch.setattr(sizing, '_compute_unit_design',
                        lambda *a: calls.append(a) or compute(*a))
    # A damaged file, or one holding another key, is computed again and replaced.
    files[0].write_bytes(b'not a pickle')
    assert _fresh_unit_design(args) == computed and len(calls) == 3
    files[0].write_bytes(pickle.dumps((('other', 'key'), computed)))
    assert _fresh_unit_design(args) == computed and len(calls) == 4
    assert _fresh_unit_design(args) == computed and len(calls) == 4
    sizing._unit_design.cache_clear()


# ---------------------------------------------------------------- command line

def test_cli_tables_json(capsys):
    assert design_cli.main(['tables', '--json']) == 0
    data = json.loads(capsys.readouterr().out)
    for name in NAMES:
        rows = {r['quantity']: r for r in data['table1'][name]}
        assert rows['L0/L']['paper'] == PAPER_TABLE1[name][0]
        assert abs(rows['L0/L']['relative_error']) < 0.002
        rows2 = {r['quantity']: r for r in data['table2'][name]}
        assert rows2['L']['paper'] == PAPER_TABLE2[name][1]
        assert rows2['L']['relative_error'] == pytest.approx(
            (rows2['L']['ours'] - rows2['L']['paper']) / rows2['L']['paper'])
    assert {r['quantity'] for r in data['square_variant']['rows']} == {'L0', 'L', 'Drho'}


def test_cli_text_tables_and_custom(capsys):
    assert design_cli.main([]) == 0
    out = capsys.readouterr().out
    assert 'Table 1' in out and 'Table 2' in out and 'square' in out
    assert design_cli.main(['custom', '--alpha1', '45', '--alpha2', '135',
                            '--strut-length', '2', '--json']) == 0
    data = json.loads(capsys.readouterr().out)
    assert data['L'] == pytest.approx(2.0, rel=1e-9)
    assert data['table1']['L0_per_L'] == pytest.approx(10 / math.sqrt(26), rel=1e-12)
    assert design_cli.main(['custom', '--alpha1', '90', '--alpha2', '90',
                            '--assembly-mode', '-1']) == 2
    assert 'no base length' in capsys.readouterr().err
