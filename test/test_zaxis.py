"""The guard with the Z slide: 3D tool paths audited from outside.

The machine is built by hand (the brief's orthoglide, L = 1.06 m, a 0.6 m
work area along the rails), so these tests do not depend on the design
module.  Each admitted motion is played here as the trajectory node plays
it (the quintic Hermite of the setpoints, written in this file), mapped
through the direct kinematics written in this file (z is the third joint:
identity), and audited against the programmed polyline in 3D, the Z range
and the limits of all three joints (finite differences of the dense
interpolation), and the 3D tool speed against the feed.
"""

import math

import numpy as np
import pytest

from pkm_control.kinematics import Geometry, WorkArea
from pkm_control.machine import Machine
from pkm_control.outcome import CommonCode
from pkm_control.planning import Guard, GuardCode, GuardConfig

SQRT = math.sqrt
GEOMETRY = Geometry(math.pi / 4, 3 * math.pi / 4, 10 / SQRT(26) * 1.06, 1.06,
                    4 / SQRT(13) * 1.06)


def _closed_form_dk(rho):
    """Tool points (base frame) of slider positions (N, 2): M + s h E (D - C) / |CD|."""
    g = GEOMETRY
    c = rho[:, :1] * [math.cos(g.alpha1), math.sin(g.alpha1)]
    d = [g.base_length, 0.0] + rho[:, 1:2] * [math.cos(g.alpha2), math.sin(g.alpha2)]
    cd = d - c
    dist = np.linalg.norm(cd, axis=1)
    height = np.sqrt(g.strut_length ** 2 - dist ** 2 / 4)
    normal = np.column_stack([-cd[:, 1], cd[:, 0]]) / dist[:, None]
    return (c + d) / 2 + g.assembly_mode * height[:, None] * normal


CENTRE = tuple(_closed_form_dk(np.full((1, 2), GEOMETRY.joint_range / 2))[0])
ANGLE = math.pi / 4
MACHINE = Machine('orthoglide-z-test', GEOMETRY, WorkArea(CENTRE, ANGLE, 0.6, 0.6), 1 / 3, 3.0)
Z_RANGE = (-0.1, 0.1)
MID = np.array([0.3, 0.3])


def to_workpiece(points_b):
    """{b} -> {w}, written here: R(-angle) (P - origin), origin the rectangle's corner."""
    c, s = math.cos(ANGLE), math.sin(ANGLE)
    rot = np.array([[c, -s], [s, c]])
    origin = np.array(CENTRE) - rot @ [0.3, 0.3]
    return (points_b - origin) @ rot


def config(**changes):
    values = dict(z_range=Z_RANGE, feed_rate=0.05)
    values.update(changes)
    return GuardConfig(**values)


def play(traj, per_interval=40):
    """The quintic Hermite of the setpoints at ``per_interval`` points per interval.

    Written from the end conditions (p, v, a at both knots): p(f) = p0 + m0 f
    + b0 f^2 / 2 + c3 f^3 + c4 f^4 + c5 f^5, m = h v, b = h^2 a.
    :return: (times (M,), joints (M, J)).
    """
    t, q, v, a = traj.times, traj.positions, traj.velocities, traj.accelerations
    h = np.diff(t)[:, None]
    d, m0, m1, b0, b1 = q[1:] - q[:-1], h * v[:-1], h * v[1:], h * h * a[:-1], h * h * a[1:]
    rhs = np.stack([d - m0 - b0 / 2, m1 - m0 - b0, b1 - b0])
    system = np.array([[1.0, 1.0, 1.0], [3.0, 4.0, 5.0], [6.0, 12.0, 20.0]])
    c3, c4, c5 = np.einsum('ij,jnk->ink', np.linalg.inv(system), rhs)
    f = np.linspace(0.0, 1.0, per_interval + 1)[:-1][None, :, None]
    out = (q[:-1, None] + m0[:, None] * f + b0[:, None] / 2 * f ** 2 + c3[:, None] * f ** 3
           + c4[:, None] * f ** 4 + c5[:, None] * f ** 5)
    times = (t[:-1, None] + np.diff(t)[:, None] * f[..., 0]).ravel()
    return np.append(times, t[-1]), np.vstack([out.reshape(-1, q.shape[1]), q[-1:]])


def tool_points(joints):
    """{w} tool points (M, 3) of joints (M, 3): DK of the sliders, z the Z slide."""
    return np.column_stack([to_workpiece(_closed_form_dk(joints[:, :2])), joints[:, 2]])


def polyline_distance(points, polyline):
    """3D distance of ``points`` (M, 3) from the polyline (K, 3)."""
    best = np.full(len(points), np.inf)
    for a, b in zip(polyline[:-1], polyline[1:]):
        d = b - a
        s = np.clip(((points - a) @ d) / max(d @ d, 1e-300), 0.0, 1.0)
        best = np.minimum(best, np.linalg.norm(points - (a + s[:, None] * d), axis=1))
    return best


def finite_rates(times, values):
    """|first, second, third| divided differences of samples (M, J), per column maxima."""
    out = []
    t, x = times, values
    for _ in range(3):
        dt = np.diff(t)
        keep = dt > 1e-9
        x = np.diff(x, axis=0)[keep] / dt[keep, None]
        t = 0.5 * (t[1:] + t[:-1])[keep]
        out.append(np.abs(x).max(axis=0))
    return out


def audit(verdict, cfg, polyline, allowed, feed=None):
    """The played motion against the 3D polyline (within ``allowed``), Z range and limits."""
    assert verdict.accepted, verdict.reason
    traj = verdict.trajectory
    assert traj.positions.shape[1] == 3 and traj.tool_points.shape[1] == 3
    assert traj.times[0] == 0.0 and (np.diff(traj.times) > 0).all()
    times, joints = play(traj)
    points = tool_points(joints)
    assert polyline_distance(points, polyline).max() <= allowed
    z_min, z_max = cfg.z_range
    tol = 1e-9 * (z_max - z_min)  # round-off at an end of the stroke
    assert (joints[:, 2] >= z_min - tol).all() and (joints[:, 2] <= z_max + tol).all()
    velocity, acceleration, jerk = finite_rates(times, joints)
    limits = (cfg.max_joint_velocity, cfg.max_joint_acceleration, cfg.max_joint_jerk)
    for rate, limit in zip((velocity, acceleration), limits):
        # Divided differences of the dense interpolation stay below its peaks.
        assert (rate <= np.array(limit) * (1 + 1e-6)).all(), (rate, limit)
    # Jerk: the quintic's third derivative is quadratic within an interval;
    # divided differences straddling a knot may see its jump, so a loose check.
    assert (jerk <= np.array(cfg.max_joint_jerk) * 1.05).all(), jerk
    speed = np.linalg.norm(np.diff(points, axis=0), axis=1) / np.diff(times)
    assert speed.max() <= (cfg.feed_rate if feed is None else feed) * (1 + 1e-3)
    assert np.allclose(points[0], polyline[0], atol=1e-9)
    assert np.allclose(points[-1], polyline[-1], atol=1e-9)
    return traj, times, joints, points


def test_ramp_z_linear_in_the_xy_path():
    cfg = config()
    start = np.array([*MID, 0.0])
    target = np.array([0.4, 0.35, -0.03])
    verdict = Guard(MACHINE, cfg).plan_target(start, target)
    traj, _, joints, points = audit(verdict, cfg, np.array([start, target]),
                                    cfg.chord_tolerance * (1 + 1e-6))
    # On the ramp z is the linear function of the xy distance travelled.
    travelled = np.linalg.norm(points[:, :2] - start[:2], axis=1)
    expected = start[2] + (target[2] - start[2]) * travelled / np.linalg.norm(
        target[:2] - start[:2])
    assert np.abs(points[:, 2] - expected).max() <= 2 * cfg.chord_tolerance
    assert verdict.path_length == pytest.approx(np.linalg.norm(target - start), rel=1e-12)
    assert np.abs(traj.velocities[[0, -1]]).max() == 0.0


def test_z_limit_decides_the_feed_of_a_steep_ramp():
    cfg = config(max_joint_velocity=(0.5, 0.5, 0.01), feed_rate=0.1)
    start = np.array([*MID, 0.0])
    target = np.array([0.35, 0.3, -0.05])  # dz/ds_xy = 1: z_dot = s_dot / sqrt(2) of the 3D
    verdict = Guard(MACHINE, cfg).plan_target(start, target)
    assert verdict.accepted, verdict.reason
    assert verdict.feed_limited and verdict.limiting == 'max_joint_velocity[2]'
    assert 'Z slide' in verdict.reason
    _, times, joints, _ = audit(verdict, cfg, np.array([start, target]),
                                cfg.chord_tolerance * (1 + 1e-6))
    z_speed = np.abs(np.diff(joints[:, 2]) / np.diff(times)).max()
    assert 0.9 * 0.01 <= z_speed <= 0.01 * (1 + 1e-6)


def test_helix_of_chords_blends_within_the_tolerance_in_3d():
    cfg = config(blend_tolerance=2e-5)
    # Two turns down to z_min exactly (a motion may end on an end of the stroke).
    radius, chords, pitch = 0.02, 16, 0.05
    angle = np.linspace(0.0, 4 * math.pi, chords + 1)
    centre = MID - [radius, 0.0]
    polyline = np.column_stack([centre[0] + radius * np.cos(angle),
                                centre[1] + radius * np.sin(angle),
                                -pitch * angle / (2 * math.pi)])
    assert polyline[-1, 2] == pytest.approx(Z_RANGE[0], abs=1e-15)
    verdict = Guard(MACHINE, cfg).plan_path(polyline[0], polyline[1:])
    assert verdict.blended_corners == chords - 1 and verdict.exact_stops == 1, verdict.reason
    traj, _, _, points = audit(verdict, cfg, polyline,
                               cfg.blend_tolerance + cfg.chord_tolerance)
    # Blended: the tool does not stop at the chords' vertices (its 3D speed stays up).
    inner = np.arange(1, len(traj.times) - 1)
    assert np.linalg.norm(traj.velocities[inner, :2], axis=1).min() > 0.0
    assert np.abs(traj.velocities[inner, 2]).min() > 0.0


def test_a_slope_change_is_an_exact_stop():
    cfg = config(blend_tolerance=2e-5)
    start = np.array([*MID, 0.0])
    poses = np.array([[0.32, 0.3, -0.002], [0.34, 0.301, -0.002]])  # ramp, then level
    verdict = Guard(MACHINE, cfg).plan_path(start, poses)
    assert verdict.blended_corners == 0 and verdict.exact_stops == 2, verdict.reason
    traj, *_ = audit(verdict, cfg, np.vstack([start, poses]), cfg.chord_tolerance * 1.000001)
    at_vertex = np.flatnonzero(np.linalg.norm(traj.tool_points - poses[0], axis=1) < 1e-12)
    assert len(at_vertex) == 1 and np.abs(traj.velocities[at_vertex[0]]).max() == 0.0
    # The same corner at one depth is blended.
    level = poses.copy()
    level[0, 2] = 0.0
    level[1, 2] = 0.0
    assert Guard(MACHINE, cfg).plan_path(start, level).blended_corners == 1


def test_plunge_cut_retract():
    cfg = config(blend_tolerance=2e-5)
    start = np.array([*MID, 0.01])
    depth = -0.004
    poses = np.array([[*MID, depth], [0.33, 0.3, depth], [0.33, 0.33, depth],
                      [0.33, 0.33, 0.01]])
    verdict = Guard(MACHINE, cfg).plan_path(start, poses)
    polyline = np.vstack([start, poses])
    traj, times, joints, points = audit(verdict, cfg, polyline,
                                        cfg.blend_tolerance + cfg.chord_tolerance)
    for pose in poses:  # every pose reached; the plunge's and retract's ends at rest
        hit = np.flatnonzero(np.linalg.norm(traj.tool_points - pose, axis=1) < 1e-12)
        assert len(hit) == 1
    for pose in (poses[0], poses[2]):
        hit = np.flatnonzero(np.linalg.norm(traj.tool_points - pose, axis=1) < 1e-12)[0]
        assert np.abs(traj.velocities[hit]).max() == 0.0
    # During the plunge and the retract the sliders do not move and z is monotone.
    plunge = points[:, 2] > depth + 1e-12
    first = np.flatnonzero(~plunge)[0]
    assert np.abs(joints[:first] - joints[0]).max(axis=0)[:2].max() <= 1e-15
    assert (np.diff(joints[:first + 1, 2]) <= 1e-15).all()
    assert verdict.path_length == pytest.approx(
        0.014 + 0.03 + 0.03 + 0.014, rel=1e-9)


def test_z_outside_the_range_is_refused_naming_the_bound():
    guard = Guard(MACHINE, config())
    verdict = guard.plan_path([*MID, 0.0], [[0.31, 0.3, -0.05], [0.32, 0.3, -0.1001]])
    assert verdict.code == GuardCode.OUTSIDE_Z_RANGE and verdict.segment == 1
    assert 'z_min' in verdict.reason and 'pose 1' in verdict.reason
    verdict = guard.plan_target([*MID, 0.0], [*MID, 0.2])
    assert verdict.code == GuardCode.OUTSIDE_Z_RANGE and 'z_max' in verdict.reason
    verdict = guard.plan_target([*MID, 0.15], [0.31, 0.3, 0.0])
    assert verdict.code == GuardCode.OUTSIDE_Z_RANGE and verdict.index == 0


def test_machine_without_z():
    planar = Guard(MACHINE, GuardConfig())
    verdict = planar.plan_target([*MID], [0.31, 0.3, 0.002])
    assert verdict.code == GuardCode.Z_NOT_AVAILABLE and 'z' in verdict.reason
    verdict = planar.plan_target([*MID], [0.31, 0.3, 0.0])
    assert verdict.code == CommonCode.OK
    assert verdict.trajectory.positions.shape[1] == 2
    # A 2D path on a machine with Z holds the start's z.
    verdict = Guard(MACHINE, config()).plan_target([*MID, -0.01], [0.31, 0.3])
    assert verdict.accepted and (verdict.trajectory.positions[:, 2] == -0.01).all()


def test_per_segment_feeds_are_each_segments_speed_limit():
    cfg = config(blend_tolerance=2e-5, feed_rate=0.2)
    start = np.array([*MID, -0.002])
    poses = np.array([[0.36, 0.3, -0.002], [0.42, 0.31, -0.002], [0.42, 0.31, -0.02]])
    feeds = [0.02, 0.08, 0.01]  # a slow cut, a faster one (a blended corner), a plunge
    verdict = Guard(MACHINE, cfg).plan_path(start, poses, feeds)
    polyline = np.vstack([start, poses])
    traj, times, joints, points = audit(verdict, cfg, polyline,
                                        cfg.blend_tolerance + cfg.chord_tolerance, feed=0.08)
    assert verdict.feed_rate_requested == 0.08 and verdict.blended_corners == 1
    speed = np.linalg.norm(np.diff(points, axis=0), axis=1) / np.diff(times)
    middle = 0.5 * (points[1:] + points[:-1])
    # Which programmed segment each played interval lies on: the nearest (3D).
    near = np.stack([polyline_distance(middle, polyline[k:k + 2]) for k in range(3)])
    on = near.argmin(axis=0)
    for k, feed in enumerate(feeds):
        mine = speed[(on == k) & (near[k] < 1e-4)]
        assert mine.max() <= feed * (1 + 1e-3)
        assert mine.max() >= 0.5 * feed  # it does go at about its own feed
    guard = Guard(MACHINE, cfg)
    refused = guard.plan_path(start, poses, [0.02, 0.08])
    assert refused.code == GuardCode.INVALID_FEED_RATE and '2 per-segment' in refused.reason
    refused = guard.plan_path(start, poses, [0.02, -1.0, 0.01])
    assert refused.code == GuardCode.INVALID_FEED_RATE and refused.segment == 1


def _ik_w(point_w):
    """Sliders at a {w} point: rho_i = (P - A_i).u_i - w_i sqrt(L^2 - ((P - A_i) x u_i)^2)."""
    c, s = math.cos(ANGLE), math.sin(ANGLE)
    rot = np.array([[c, -s], [s, c]])
    p = np.array(CENTRE) + rot @ (np.asarray(point_w, dtype=float) - [0.3, 0.3])
    g = GEOMETRY
    rho = []
    for a, alpha, w in ((np.zeros(2), g.alpha1, g.working_mode[0]),
                        (np.array([g.base_length, 0.0]), g.alpha2, g.working_mode[1])):
        u = np.array([math.cos(alpha), math.sin(alpha)])
        rel = p - a
        across = rel[0] * u[1] - rel[1] * u[0]
        rho.append(rel @ u - w * math.sqrt(g.strut_length ** 2 - across ** 2))
    rho = np.array(rho)
    assert np.allclose(to_workpiece(_closed_form_dk(rho[None, :]))[0], point_w, atol=1e-12)
    return rho


def test_jogs_on_a_machine_with_z():
    from pkm_control.planning.jog import JogSettings, plan_jog
    from pkm_control.planning.joint_jog import plan_joint_jog
    cfg = config()
    guard = Guard(MACHINE, cfg)
    z = -0.02
    sliders = _ik_w(MID)
    joints = np.append(sliders, z)
    settings = JogSettings(speed_max=0.02, timeout=0.5, increment_feed=0.01)
    # A tool jog moves x, y and holds z.
    verdict = plan_jog(guard, np.append(MID, z), joints, np.array([0.01, 0.0]), settings,
                       'jog')
    assert verdict.accepted, verdict.reason
    assert (verdict.trajectory.positions[:, 2] == z).all()
    assert tool_points(verdict.trajectory.positions)[-1, 0] > MID[0]
    # A joint jog of the Z slide moves z alone, within its own limits.
    verdict = plan_joint_jog(guard, joints, [0.0, 0.0, 0.01], 0.5, 0.05)
    assert verdict.accepted, verdict.reason
    traj = verdict.trajectory
    assert traj.positions.shape == (2, 3)
    assert np.array_equal(traj.positions[-1, :2], sliders)
    assert traj.positions[-1, 2] == pytest.approx(z + 0.005, abs=1e-15)
    times, played = play(traj, 200)
    velocity, acceleration, _ = finite_rates(times, played)
    assert velocity[2] <= cfg.max_joint_velocity[2] and velocity[2] <= 0.01 * (1 + 1e-9)
    assert acceleration[2] <= cfg.max_joint_acceleration[2] * (1 + 1e-6)
    # Out of the stroke: refused naming z_range.
    verdict = plan_joint_jog(guard, np.append(sliders, 0.099), [0.0, 0.0, 0.01], 0.5, 0.05)
    assert verdict.code == GuardCode.OUTSIDE_Z_RANGE and 'z_range' in verdict.reason


def test_a_z_jog_moves_the_z_slide_and_stops_at_the_stroke():
    from pkm_control.planning.jog import JogSettings, plan_jog
    cfg = config()
    guard = Guard(MACHINE, cfg)
    settings = JogSettings(speed_max=0.02, timeout=0.5, increment_feed=0.01)
    sliders = _ik_w(MID)
    z = 0.095  # 5 mm below z_max: a 10 mm jog upwards is clipped there
    verdict = plan_jog(guard, np.append(MID, z), np.append(sliders, z),
                       np.array([0.0, 0.0, 0.02]), settings, 'jog')
    assert verdict.accepted, verdict.reason
    assert 'z = 0.1 m' in verdict.reason  # the note names the stroke's end
    _, times, joints, points = audit(verdict, cfg, np.array([[*MID, z], [*MID, 0.1]]),
                                     cfg.chord_tolerance * 1.000001, feed=0.02)
    assert points[-1, 2] == pytest.approx(0.1, abs=1e-12)
    assert np.abs(joints[:, :2] - sliders).max() <= 1e-12
    # On the end of the stroke, a jog further out has nothing to move.
    verdict = plan_jog(guard, np.append(MID, 0.1), np.append(sliders, 0.1),
                       np.array([0.0, 0.0, 0.02]), settings, 'jog')
    assert verdict.code == GuardCode.OUTSIDE_Z_RANGE
