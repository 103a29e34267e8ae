"""The live view: its geometry against closed-form kinematics, and view_node over real topics.

The closed forms are written here, not taken from pkm_control.kinematics:
slider i at A_i + rho_i (cos alpha_i, sin alpha_i), the tool point the
intersection of the two strut circles on the side of the assembly mode.
"""

import math
import subprocess
import sys

import numpy as np
import pytest

from pkm_control.machine import preset_machine, preset_names
from pkm_control.tools.view import (AdmittedPath, Trail, amplification_badness,
                                    badness_colours, lambda_colours, mechanism, rail_segments,
                                    tool_path, work_area_outline, workpiece_axes, z_slide)
from pkm_control.tools.view.config import MarkerId
from pkm_control.tools.view.paths import SAMPLES_PER_INTERVAL, decimate, interpolate_knots
from pkm_control.tools.view.scene import GREY

MACHINES = preset_names()


def sliders_closed_form(geometry, rho):
    """C and D (N, 2) of joint positions (N, 2), base frame (m)."""
    c = rho[:, :1] * np.array([math.cos(geometry.alpha1), math.sin(geometry.alpha1)])
    d = np.array([geometry.base_length, 0.0]) + rho[:, 1:] * np.array(
        [math.cos(geometry.alpha2), math.sin(geometry.alpha2)])
    return c, d


def tool_closed_form(geometry, rho):
    """P (N, 2): the strut circles' intersection with sign((D - C) x (P - C)) = s."""
    c, d = sliders_closed_form(geometry, rho)
    cd = d - c
    dist = np.linalg.norm(cd, axis=1)
    height = np.sqrt(geometry.strut_length ** 2 - (dist / 2.0) ** 2)
    normal = np.stack([-cd[:, 1], cd[:, 0]], axis=1) / dist[:, None]
    return (c + d) / 2.0 + geometry.assembly_mode * height[:, None] * normal


def joints_in_work_area(machine, count=50, seed=1):
    """Joint positions (count, 2) of random tool points of the work area (the DK is defined)."""
    from pkm_control.kinematics import inverse_kinematics
    area = machine.work_area
    rng = np.random.default_rng(seed)
    points_w = rng.uniform([0.0, 0.0], [area.width, area.height], size=(count, 2))
    joints, _ = inverse_kinematics(machine.geometry, area.to_base(points_w))
    return joints


# ---------------------------------------------------------------- the scene

@pytest.mark.parametrize('name', MACHINES)
def test_rails_span_the_joint_range_from_the_rail_origins(name):
    geometry = preset_machine(name).geometry
    rails = rail_segments(geometry)
    ends = np.array([[0.0, 0.0], [geometry.joint_range, geometry.joint_range]])
    c, d = sliders_closed_form(geometry, ends)
    np.testing.assert_allclose(rails[0], c, atol=1e-12)
    np.testing.assert_allclose(rails[1], d, atol=1e-12)


@pytest.mark.parametrize('name', MACHINES)
def test_sliders_struts_and_tool_match_the_closed_form(name):
    machine = preset_machine(name)
    geometry = machine.geometry
    rho = joints_in_work_area(machine)
    scene = mechanism(geometry, rho)
    c, d = sliders_closed_form(geometry, rho)
    np.testing.assert_allclose(scene.sliders[:, 0], c, atol=1e-12)
    np.testing.assert_allclose(scene.sliders[:, 1], d, atol=1e-12)
    np.testing.assert_allclose(scene.tool, tool_closed_form(geometry, rho), atol=1e-9)
    # Each strut runs from its slider to P and has the length L.
    np.testing.assert_array_equal(scene.struts[:, :, 0], scene.sliders)
    np.testing.assert_array_equal(scene.struts[:, 0, 1], scene.tool)
    np.testing.assert_array_equal(scene.struts[:, 1, 1], scene.tool)
    lengths = np.linalg.norm(scene.struts[:, :, 1] - scene.struts[:, :, 0], axis=-1)
    np.testing.assert_allclose(lengths, geometry.strut_length, atol=1e-9)
    np.testing.assert_allclose(scene.slider_angles, [geometry.alpha1, geometry.alpha2])
    # One configuration keeps its shape; the executed path is the same DK.
    single = mechanism(geometry, rho[0])
    assert single.struts.shape == (2, 2, 2) and single.tool.shape == (2,)
    np.testing.assert_allclose(tool_path(geometry, rho), tool_closed_form(geometry, rho),
                               atol=1e-9)


def test_the_z_slide_is_drawn_at_the_tool_point_along_base_z():
    # The z joint is the tool's z: the carriage at (P, z), the stroke the
    # vertical line through P over z_range; joints with z draw the same path.
    machine = preset_machine('orthoglide')
    rho = joints_in_work_area(machine)
    tool = tool_closed_form(machine.geometry, rho[:1])[0]
    stroke, carriage = z_slide(tool, -0.03, (-0.1, 0.1))
    np.testing.assert_allclose(stroke, [[*tool, -0.1], [*tool, 0.1]], atol=1e-15)
    np.testing.assert_allclose(carriage, [*tool, -0.03], atol=1e-15)
    with_z = np.column_stack([rho, np.linspace(-0.05, 0.05, len(rho))])
    np.testing.assert_allclose(tool_path(machine.geometry, with_z),
                               tool_closed_form(machine.geometry, rho), atol=1e-9)


def test_struts_that_cannot_close_have_no_tool_point():
    geometry = preset_machine('orthoglide').geometry
    # Both sliders 0.5 m behind their rail origins: more than 2 L apart.
    rho = np.array([[0.3, 0.3], [-0.5, -0.5]])
    c, d = sliders_closed_form(geometry, rho[1:])
    assert np.linalg.norm(d - c) > 2.0 * geometry.strut_length
    scene = mechanism(geometry, rho)
    assert np.isfinite(scene.tool[0]).all() and np.isnan(scene.tool[1]).all()
    np.testing.assert_allclose(tool_path(geometry, rho), scene.tool[:1])


@pytest.mark.parametrize('name', MACHINES)
def test_work_area_outline_and_workpiece_axes_in_the_base_frame(name):
    area = preset_machine(name).work_area
    c, s = math.cos(area.angle), math.sin(area.angle)
    x_w, y_w = np.array([c, s]), np.array([-s, c])
    origin = np.array(area.center) - area.width / 2.0 * x_w - area.height / 2.0 * y_w
    corners = np.array([origin, origin + area.width * x_w,
                        origin + area.width * x_w + area.height * y_w,
                        origin + area.height * y_w, origin])
    np.testing.assert_allclose(work_area_outline(area), corners, atol=1e-12)
    axes = workpiece_axes(area, length=0.1)
    np.testing.assert_allclose(axes[0], [origin, origin + 0.1 * x_w], atol=1e-12)
    np.testing.assert_allclose(axes[1], [origin, origin + 0.1 * y_w], atol=1e-12)


# ---------------------------------------------------------------- lambda colours

def test_badness_is_zero_at_isotropy_one_on_the_bounds_and_monotone_in_log_scale():
    lo, hi = 1.0 / 3.0, 3.0
    up = np.geomspace(1.0, 4.0, 200)      # lambda1 rising, lambda2 = 1
    down = np.geomspace(1.0, 0.25, 200)   # lambda2 falling, lambda1 = 1
    rising = amplification_badness(up, np.ones_like(up), lo, hi)
    falling = amplification_badness(np.ones_like(down), down, lo, hi)
    for badness in (rising, falling):
        assert badness[0] == 0.0
        assert np.all(np.diff(badness) >= 0.0)
        assert badness[-1] == 1.0
    np.testing.assert_allclose(amplification_badness([3.0, 1.0, math.sqrt(3.0)],
                                                     [1.0, 1.0 / 3.0, 1.0], lo, hi),
                               [1.0, 1.0, 0.5], atol=1e-12)
    # The worse factor decides.
    assert amplification_badness([math.sqrt(3.0)], [1.0 / 3.0], lo, hi)[0] == 1.0
    assert np.isnan(amplification_badness([np.nan], [1.0], lo, hi)[0])
    with pytest.raises(ValueError, match='lambda_min'):
        amplification_badness([1.0], [1.0], 1.5, 3.0)
    with pytest.raises(ValueError, match='lambda_max'):
        amplification_badness([1.0], [1.0], 0.5, 1.0)


def test_colours_go_from_green_to_red_monotonically():
    badness = np.linspace(0.0, 1.0, 101)
    colours = badness_colours(badness)
    assert np.all(np.diff(colours[:, 0]) >= 0.0)   # red rises
    assert np.all(np.diff(colours[:, 1]) <= 0.0)   # green falls
    assert colours[0, 1] > 0.5 and colours[0, 0] == 0.0
    assert colours[-1, 0] == 1.0 and colours[-1, 1] == 0.0
    assert np.all(colours[:, 3] == 1.0)
    np.testing.assert_array_equal(badness_colours([np.nan])[0], GREY)


def test_path_colours_follow_lambda_of_the_points():
    machine = preset_machine('orthoglide')
    points = machine.work_area.to_base(np.array([[0.5, 0.5], [0.0, 0.0], [0.02, 0.98]]))
    colours = lambda_colours(machine.geometry, points, machine.lambda_min, machine.lambda_max)
    assert colours.shape == (3, 4)
    # Nearer a bound (the corners) is redder than the centre.
    assert colours[1, 0] >= colours[0, 0] and colours[2, 0] >= colours[0, 0]


# ---------------------------------------------------------------- the paths

def test_trail_is_a_bounded_ring_buffer_spaced_by_arc_length():
    trail = Trail(capacity=5, spacing=0.01)
    trail.extend([[0.0, 0.0]])
    trail.extend(np.zeros((10, 2)))  # at rest: nothing piles up
    assert len(trail) == 1
    line = np.stack([np.linspace(0.001, 0.1, 100), np.zeros(100)], axis=1)
    trail.extend(line[:37])
    trail.extend(line[37:])
    kept = trail.points()
    assert len(kept) == 5
    np.testing.assert_allclose(kept[:, 0], [0.06, 0.07, 0.08, 0.09, 0.1], atol=1.01e-3)
    assert np.all(np.diff(kept[:, 0]) > 0.0)  # oldest first
    version = trail.version
    trail.clear()
    assert len(trail) == 0 and trail.version > version
    with pytest.raises(ValueError, match='capacity'):
        Trail(1, 0.0)
    every = Trail(capacity=3, spacing=0.0)
    every.extend([[0.0, 0.0], [np.nan, 0.0], [1.0, 0.0]])
    np.testing.assert_array_equal(every.points(), [[0.0, 0.0], [1.0, 0.0]])


def test_admitted_path_appends_windows_once_and_a_new_motion_replaces_it():
    machine = preset_machine('orthoglide')
    rho = joints_in_work_area(machine, count=9)
    times = np.arange(9) * 0.5
    path = AdmittedPath(machine, display_points=1000)
    path.add_window(times[:5], rho[:5], new_motion=True)
    path.add_window(times[4:], rho[4:], new_motion=False)  # shares knot 4
    assert len(path) == 8 * SAMPLES_PER_INTERVAL + 1
    knots = path.points()[::SAMPLES_PER_INTERVAL]
    np.testing.assert_allclose(knots, tool_closed_form(machine.geometry, rho), atol=1e-9)
    assert path.colours().shape == (len(path), 4)
    path.add_window(times[:2], rho[2:4], new_motion=True)
    np.testing.assert_allclose(path.points()[[0, -1]],
                               tool_closed_form(machine.geometry, rho[2:4]), atol=1e-9)
    with pytest.raises(ValueError, match='positions'):
        path.add_window(times[:2], np.zeros(4), new_motion=True)
    with pytest.raises(ValueError, match='velocities'):
        path.add_window(times[:2], rho[:2], np.zeros((3, 2)), new_motion=True)


def test_knots_are_interpolated_as_the_quintic_hermite_the_follower_plays():
    # One joint moving 0 -> 1 m in 1 s at rest at both ends: the quintic
    # smoothstep p(f) = 10 f^3 - 15 f^4 + 6 f^5.
    times = np.array([0.0, 1.0])
    joints = np.array([[0.0, 0.5], [1.0, 0.5]])
    zero = np.zeros((2, 2))
    dense = interpolate_knots(times, joints, zero, zero, samples=4)
    f = np.array([0.0, 0.25, 0.5, 0.75, 1.0])
    np.testing.assert_allclose(dense[:, 0], 10 * f ** 3 - 15 * f ** 4 + 6 * f ** 5,
                               atol=1e-12)
    np.testing.assert_allclose(dense[:, 1], 0.5)
    # Cubic with velocities only: 3 f^2 - 2 f^3; straight without rates.
    cubic = interpolate_knots(times, joints, zero, None, samples=4)
    np.testing.assert_allclose(cubic[:, 0], 3 * f ** 2 - 2 * f ** 3, atol=1e-12)
    np.testing.assert_allclose(interpolate_knots(times, joints, samples=4)[:, 0], f)


def test_decimation_keeps_the_ends_and_the_bound():
    index = decimate(10_000, 2000)
    assert len(index) <= 2000 and index[0] == 0 and index[-1] == 9999
    assert np.all(np.diff(index) > 0)
    np.testing.assert_array_equal(decimate(5, 10), np.arange(5))


def test_the_scene_needs_no_ros():
    code = ('import importlib.abc, sys\n'
            'class NoRos(importlib.abc.MetaPathFinder):\n'
            '    def find_spec(self, name, path=None, target=None):\n'
            "        if name.split('.')[0] in ('rclpy', 'visualization_msgs', 'geometry_msgs'):\n"
            "            raise ImportError(name)\n"
            'sys.meta_path.insert(0, NoRos())\n'
            'import pkm_control.tools.view, pkm_control.tools.view.config\n')
    proc = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr


# ---------------------------------------------------------------- view_node

def distance_to_polyline(points, polyline):
    """Distance (M,) of each point (M, 2) to a polyline (K, 2) (m)."""
    a, b = polyline[:-1], polyline[1:]
    ab = b - a
    t = np.einsum('mkj,kj->mk', points[:, None, :] - a[None], ab) / np.maximum(
        np.einsum('kj,kj->k', ab, ab), 1e-300)
    nearest = a[None] + np.clip(t, 0.0, 1.0)[..., None] * ab[None]
    return np.linalg.norm(points[:, None, :] - nearest, axis=-1).min(axis=1)


def _markers(array, key):
    return [m for m in array.markers if (m.ns, m.id) == key]


def test_view_node_draws_the_measured_mechanism_and_the_paths(pkm_nodes):
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from visualization_msgs.msg import Marker, MarkerArray

    from diagnostic_msgs.msg import DiagnosticArray

    from pkm_control.contract import IkDiagnosticsKey, Topic
    from pkm_control.tools.testing.harness import NodeProcess
    from pkm_control.tools.testing.recorders import STAMP_ORIGIN_SEC

    nodes = pkm_nodes('orthoglide', wait=False, drives='ideal')
    view = NodeProcess('view_node', nodes.ros_args('view_node'), name='view_node',
                       log_dir=nodes.log_dir)
    try:
        arrays = nodes.client.recorder(MarkerArray, Topic.MARKERS,
                                       QoSProfile(depth=100,
                                                  reliability=ReliabilityPolicy.RELIABLE))
        ik_talks = nodes.client.recorder(DiagnosticArray, Topic.DIAGNOSTICS, 10)
        nodes.wait_ready()

        def view_matched():  # the admitted path reaches the view only once DDS matched it
            counts = [kv.value for m in list(ik_talks)[::-1] for s in m.status
                      if s.name == 'ik_node' for kv in s.values
                      if kv.key == IkDiagnosticsKey.SETPOINT_SUBSCRIBERS]
            return bool(counts) and int(counts[0]) >= 2  # trajectory_node and view_node
        nodes.wait(view_matched, 10.0, "ik_node's joint_setpoints matched to view_node")
        recording = nodes.record()
        machine, geometry = nodes.machine, nodes.machine.geometry
        since = nodes.trajectory_status.mark()
        target_w = np.array([0.56, 0.53])
        verdict = nodes.send_target(*target_w)
        assert verdict.accepted, verdict
        state, reason = nodes.wait_motion_end(since, 30.0)
        assert not reason, reason
        first = len(arrays)
        nodes.wait(lambda: len(arrays) >= first + 3 or not view.alive(), 10.0,
                   'three marker arrays after the motion')
        assert view.alive(), view.output()
    finally:
        view.stop()
    samples = recording.joint_states.samples()
    by_stamp = {round(stamp * 1e9): position
                for stamp, position in zip(samples.stamps, samples.positions)}
    everything = [m for array in list(arrays) for m in array.markers]
    assert {m.header.frame_id for m in everything} == {'pkm_base'}
    # DELETEALL only in the node's first message (which may go before this client matched).
    assert all(m.action != Marker.DELETEALL for m in everything[1:])
    expected = {'mechanism', 'work_area', 'workpiece_frame', 'paths'}
    if len(nodes.joint_names) == 3:
        expected.add('z_slide')  # the Z slide of the 3-axis preset
    assert {m.ns for m in everything if m.action != Marker.DELETEALL} == expected
    checked = 0
    for array in list(arrays):
        for struts in _markers(array, MarkerId.STRUTS):
            stamp = struts.header.stamp
            key = round(((stamp.sec - STAMP_ORIGIN_SEC) + 1e-9 * stamp.nanosec) * 1e9)
            if key not in by_stamp:
                continue  # a sample from before the recording matched
            rho = np.asarray(by_stamp[key])[None, :2]  # the sliders (z: the Z slide's)
            c, d = sliders_closed_form(geometry, rho)
            p = tool_closed_form(geometry, rho)[0]
            ends = np.array([[q.x, q.y, q.z] for q in struts.points])
            assert struts.type == Marker.LINE_LIST and ends.shape == (4, 3)
            np.testing.assert_allclose(ends[:, 2], 0.0)
            np.testing.assert_allclose(ends[:, :2], [c[0], p, d[0], p], atol=1e-6)
            lengths = np.linalg.norm(ends[1::2] - ends[0::2], axis=1)
            np.testing.assert_allclose(lengths, geometry.strut_length, atol=1e-6)
            checked += 1
    assert checked >= 3, f'only {checked} strut markers matched a recorded joint_states'
    # The last array after the motion shows the final position, from the latest sample.
    final = recording.joint_states.latest()
    last_struts = [m for a in list(arrays) for m in _markers(a, MarkerId.STRUTS)][-1]
    tip = np.array([last_struts.points[1].x, last_struts.points[1].y])
    np.testing.assert_allclose(tip, tool_closed_form(geometry, final[None, :2])[0], atol=1e-6)
    # The admitted path ends at the target; its colours are lambda's.
    admitted = [m for a in list(arrays) for m in _markers(a, MarkerId.ADMITTED_PATH)
                if m.action == Marker.ADD][-1]
    assert admitted.type == Marker.LINE_STRIP and len(admitted.colors) == len(admitted.points)
    path = np.array([[q.x, q.y] for q in admitted.points])
    np.testing.assert_allclose(path[-1], machine.work_area.to_base(target_w), atol=1e-5)
    expected = lambda_colours(geometry, path, machine.lambda_min, machine.lambda_max)
    np.testing.assert_allclose([[c.r, c.g, c.b, c.a] for c in admitted.colors], expected,
                               atol=1e-6)
    executed = [m for a in list(arrays) for m in _markers(a, MarkerId.EXECUTED_PATH)
                if m.action == Marker.ADD][-1]
    trail = np.array([[q.x, q.y] for q in executed.points])
    assert len(trail) >= 2
    assert np.linalg.norm(trail[-1] - path[-1]) < 1e-3
    # Ideal drives play the commands: the executed path lies on the admitted one.
    assert distance_to_polyline(trail, path).max() < 1e-4
    outline = [m for a in list(arrays) for m in _markers(a, MarkerId.WORK_AREA)][-1]
    np.testing.assert_allclose([[q.x, q.y] for q in outline.points],
                               work_area_outline(machine.work_area), atol=1e-12)
