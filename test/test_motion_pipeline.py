"""What moves is what was certified (issue 11): an outside audit of the command stream.

Each test runs a node set of the pkm_control pytest plugin on simulated
axes, records ``joint_commands`` and judges it with what is written here,
not with the code under test:

* the tool point of every command sample by this module's own closed-form
  direct kinematics of the 2-PRR family (:func:`direct_kinematics`), in the
  workpiece frame by this module's own transform;
* its distance to the program as written: the polyline, and at blended
  corners the blend curves of :func:`pkm_control.planning.blending.blend_polyline`
  with ik_node's ``blend_tolerance`` and ``blend_max_angle`` (the program's
  G64-like semantics, not the timing under test), within
  ``chord_tolerance`` + PATH_ALLOWANCE;
* every exact stop (a corner that is not blended, and the end) passed
  within CORNER_BOUND;
* velocity, acceleration and jerk of each slider as divided differences of
  the stream over its stamps (first, second and third: each is the
  derivative at some point of its span, for any sample spacing), within
  the joint limits read from trajectory_node, times LIMIT_ALLOWANCE.

The demo program at 0.05 m/s takes over two minutes per machine: those
runs are marked ``slow`` and run only with ``PKM_SLOW_TESTS=1`` in the
environment (``-m 'not slow'`` leaves them out either way).
"""

from __future__ import annotations

import math
import os
import time

import numpy as np
import pytest

from pkm_control.planning.blending import BLEND, blend_polyline

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
DEMO = os.path.join(REPO, 'examples', 'demo_part.nc')
MACHINES = ('orthoglide', 'biglide1', 'biglide2')
SLOW_FEED = 0.05               # m/s
SQUARE_FEED = 0.25             # m/s (the guard slows it where the joint limits ask)
# A 0.6 m square in the orthoglide's 1 x 1 m work area, closed: 90 deg
# corners turn more than blend_max_angle, so each one is an exact stop.
SQUARE = np.array([[0.2, 0.2], [0.8, 0.2], [0.8, 0.8], [0.2, 0.8], [0.2, 0.2]])
PATH_ALLOWANCE = 1e-6          # m over chord_tolerance (the Acceptance)
CORNER_BOUND = 1e-6            # m: an exact-stop vertex is reached within this
STATUS_CONTOUR_BOUND = 1e-6    # m: trajectory_status contour_error_max on the demo
LIMIT_ALLOWANCE = 1.01         # of the joint limits, for the differencing
REST_WINDOW = 0.3              # s a hold is watched at rest
MIN_SEGMENT = 1e-9             # x strut length: shorter moves are no segment (as the guard)
BLEND_SPACING = 1e-4           # m between the samples of a blend curve (sag << 1 nm)
TRAJECTORY = 'trajectory_node'

slow = pytest.mark.skipif(not os.environ.get('PKM_SLOW_TESTS'),
                          reason='slow (minutes); set PKM_SLOW_TESTS=1 to run it')


# ---------------------------------------------------------------- the audit's own geometry

def direct_kinematics(geometry, rho) -> np.ndarray:
    """Tool points (N, 2) in the base frame (m) of slider positions rho (N, 2) (m).

    C = rho1 u1, D = B + rho2 u2 with u_i = (cos alpha_i, sin alpha_i) and
    B = (L0, 0); P is on both circles of radius L around C and D: the
    midpoint of CD plus s h times the left normal of C -> D, h = sqrt(L^2 -
    |CD|^2 / 4), s the assembly mode.  NaN where the struts cannot close.
    """
    rho = np.asarray(rho, dtype=float).reshape(-1, 2)
    u1 = np.array([math.cos(geometry.alpha1), math.sin(geometry.alpha1)])
    u2 = np.array([math.cos(geometry.alpha2), math.sin(geometry.alpha2)])
    c = rho[:, :1] * u1
    d = np.array([geometry.base_length, 0.0]) + rho[:, 1:] * u2
    cd = d - c
    dist = np.hypot(cd[:, 0], cd[:, 1])
    with np.errstate(invalid='ignore', divide='ignore'):
        h = np.sqrt(geometry.strut_length ** 2 - 0.25 * dist ** 2)
        left = np.stack([-cd[:, 1], cd[:, 0]], axis=1) / dist[:, None]
    return 0.5 * (c + d) + geometry.assembly_mode * h[:, None] * left


def to_workpiece(work_area, points_b) -> np.ndarray:
    """Base-frame points (N, 2) in the work area's frame {w} (m).

    {w} has its origin at the rectangle's corner centre - R (width/2,
    height/2) and its x axis along the first side, at ``angle`` from base x.
    """
    c, s = math.cos(work_area.angle), math.sin(work_area.angle)
    rotation = np.array([[c, -s], [s, c]])
    origin = np.asarray(work_area.center, dtype=float) - rotation @ np.array(
        [0.5 * work_area.width, 0.5 * work_area.height])
    return (np.asarray(points_b, dtype=float) - origin) @ rotation


def tool_points(machine, joints) -> np.ndarray:
    """Tool points in {w} (m) of joint positions (N, n) (m), by the audit's DK.

    (N, 2) from the sliders; with the Z slide (n = 3), z appended: (N, 3).
    """
    joints = np.atleast_2d(np.asarray(joints, dtype=float))
    xy = to_workpiece(machine.work_area, direct_kinematics(machine.geometry, joints[:, :2]))
    return np.column_stack([xy, joints[:, 2]]) if joints.shape[1] > 2 else xy


# The programs of this module are planar at z = 0 (the mechanism's plane):
# on a machine with the Z slide, a command's distance to the program
# counts its z as well.
PROGRAM_Z = 0.0


def _with_z(distance, tool) -> np.ndarray:
    """``distance`` (N,) in the plane, made the distance in space for points with z."""
    return distance if tool.shape[1] == 2 else np.hypot(distance, tool[:, 2] - PROGRAM_Z)


class Reference:
    """The program as written: the polyline with its corner blends, and its exact stops.

    :param start: Where the tool starts (2,), {w} (m).
    :param vertices: The program's poses (N, 2), {w} (m).
    :param blend_tolerance: ik_node's blend_tolerance (m); 0 = stop at every vertex.
    :param max_angle: ik_node's blend_max_angle (rad).
    :param strut_length: L (m), for the guard's shortest segment.

    ``polyline``: the executed path as a dense polyline (lines exact, each
    blend sampled every BLEND_SPACING); ``stops``: the points where the tool
    must be at rest (M, 2); ``end``: the last point.
    """

    def __init__(self, start, vertices, blend_tolerance, max_angle, strut_length):
        current = np.asarray(start, dtype=float)
        starts, ends, poses = [], [], []
        for j, vertex in enumerate(np.asarray(vertices, dtype=float)):
            if math.hypot(*(vertex - current)) > MIN_SEGMENT * strut_length:
                starts.append(current)
                ends.append(vertex)
                poses.append(j)
                current = vertex
        path = blend_polyline(np.array(starts), np.array(ends), np.array(poses),
                              blend_tolerance, max_angle)
        rows = [path.starts[:1]]
        for piece in range(path.count):
            if path.kind[piece] == BLEND:
                n = max(16, int(math.ceil(path.lengths[piece] / BLEND_SPACING)))
                local = np.linspace(0.0, path.lengths[piece], n + 1)[1:]
                rows.append(path.geometry(np.full(n, piece), local)[0])
            else:
                rows.append(path.ends[piece:piece + 1])
        self.polyline = np.vstack(rows)
        self.stops = path.ends[path.stop]
        self.end = path.ends[-1]
        self.blends = int(path.blend_count)
        self.distance = PolylineDistance(self.polyline)


class PolylineDistance:
    """Distance of points to a polyline, through a grid of its (subdivided) segments.

    Segments are cut into pieces of at most ``piece`` (m), bucketed by their
    midpoints in cells of ``piece / 2 + reach``; a point is compared with the
    pieces of its cell and the eight around it, which holds every piece
    within ``reach`` of it.  A point farther than ``reach`` from all of them
    is measured against the whole polyline.
    """

    def __init__(self, polyline, piece: float = 2e-3, reach: float = 5e-4):
        p = np.asarray(polyline, dtype=float)
        a, b = p[:-1], p[1:]
        cuts = np.maximum(1, np.ceil(np.hypot(*(b - a).T) / piece)).astype(np.int64)
        index = np.repeat(np.arange(len(a)), cuts)
        k = np.arange(len(index)) - np.repeat(np.cumsum(cuts) - cuts, cuts)
        f0 = (k / cuts[index])[:, None]
        f1 = ((k + 1) / cuts[index])[:, None]
        seg = b[index] - a[index]
        self.a = a[index] + f0 * seg
        self.b = a[index] + f1 * seg
        self.reach = reach
        self.cell = 0.5 * piece + reach
        keys = self._keys(0.5 * (self.a + self.b))
        order = np.argsort(keys, kind='stable')
        self._order = order
        self._keys_sorted = keys[order]

    def _cells(self, points):
        return np.floor(np.asarray(points) / self.cell).astype(np.int64)

    @staticmethod
    def _key(ix, iy):
        return (ix + (1 << 30)) * (1 << 31) + (iy + (1 << 30))

    def _keys(self, points):
        cells = self._cells(points)
        return self._key(cells[:, 0], cells[:, 1])

    def _to(self, q, a, b):
        """Distance (Q,) of points q (Q, 2) to the nearest of segments a -> b (S, 2)."""
        ab = b - a
        length_sq = np.maximum((ab * ab).sum(axis=1), 1e-300)
        out = np.full(len(q), np.inf)
        rows = max(1, 200_000 // max(len(a), 1))
        for begin in range(0, len(q), rows):
            qq = q[begin:begin + rows, None, :]
            t = np.clip(((qq - a) * ab).sum(axis=2) / length_sq, 0.0, 1.0)
            d = np.hypot(*(qq - (a + t[..., None] * ab)).transpose(2, 0, 1))
            out[begin:begin + rows] = d.min(axis=1)
        return out

    def __call__(self, points) -> np.ndarray:
        """Distance (N,) (m) of each point (N, 2) to the polyline; NaN points give NaN."""
        q = np.asarray(points, dtype=float).reshape(-1, 2)
        out = np.full(len(q), np.inf)
        finite = np.isfinite(q).all(axis=1)
        cells = self._cells(np.where(finite[:, None], q, 0.0))
        unique, inverse = np.unique(cells, axis=0, return_inverse=True)
        inverse = inverse.reshape(-1)
        for u, (ix, iy) in enumerate(unique):
            members = np.flatnonzero((inverse == u) & finite)
            if not len(members):
                continue
            candidates = []
            for dx in (-1, 0, 1):
                for dy in (-1, 0, 1):
                    key = self._key(ix + dx, iy + dy)
                    lo = np.searchsorted(self._keys_sorted, key, 'left')
                    hi = np.searchsorted(self._keys_sorted, key, 'right')
                    candidates.append(self._order[lo:hi])
            segs = np.concatenate(candidates)
            if len(segs):
                out[members] = self._to(q[members], self.a[segs], self.b[segs])
        far = np.flatnonzero(finite & ~(out <= self.reach))
        if len(far):
            out[far] = self._to(q[far], self.a, self.b)
        out[~finite] = np.nan
        return out


def joint_rates(stamps, positions) -> tuple:
    """Velocity, acceleration and jerk (m/s, m/s^2, m/s^3) by divided differences.

    v = f[t0, t1], a = 2 f[t0, t1, t2], j = 6 f[t0, ..., t3]: by the mean
    value theorem for divided differences each equals the derivative at
    some time of its span, whatever the spacing, so none can exceed the
    largest derivative of the commanded motion.  Repeated stamps are dropped.
    """
    t = np.asarray(stamps, dtype=float)
    x = np.asarray(positions, dtype=float).reshape(len(t), -1)
    order = np.argsort(t, kind='stable')
    t, x = t[order], x[order]
    keep = np.concatenate([[True], np.diff(t) > 0.0])
    t, x = t[keep], x[keep]
    d1 = np.diff(x, axis=0) / np.diff(t)[:, None]
    d2 = np.diff(d1, axis=0) / (t[2:] - t[:-2])[:, None]
    d3 = np.diff(d2, axis=0) / (t[3:] - t[:-3])[:, None]
    return d1, 2.0 * d2, 6.0 * d3


# ---------------------------------------------------------------- reading the node set

def settings(node_set) -> dict:
    """The guard's path settings and the follower's joint limits, read from the nodes."""
    guard = node_set.client.get_parameters(
        'ik_node', ['chord_tolerance', 'blend_tolerance', 'blend_max_angle'])
    limits = node_set.client.get_parameters(
        TRAJECTORY, ['max_joint_velocity', 'max_joint_acceleration', 'max_joint_jerk'])
    return {**guard, **{name: np.asarray(value, dtype=float) for name, value in limits.items()}}


class Audit:
    """The command stream of one motion judged against the program.

    Attributes (m, m/s, m/s^2, m/s^3): ``path_error`` (largest distance of
    a command's tool point to the reference) and ``worst_point``;
    ``corner_error`` (largest, over the exact stops, of the closest
    approach); ``velocity``, ``acceleration``, ``jerk`` (per slider, the
    largest magnitude); ``ratios`` (each over its limit); ``final_error``
    (last command's tool point to the last point); ``samples``.
    """

    def __init__(self, machine, reference: Reference, commands, config: dict):
        self.samples = len(commands)
        # A recording that lost samples (a stalled test process) shows a gap
        # here: what the stream did there is not audited, say so.
        self.largest_gap = float(np.diff(commands.stamps).max()) if len(commands) > 1 else 0.0
        tool = tool_points(machine, commands.positions)
        self.tool = tool
        distance = _with_z(reference.distance(tool[:, :2]), tool)
        self.distance = distance
        worst = int(np.nanargmax(distance)) if len(distance) else 0
        self.path_error = float(np.nanmax(distance)) if len(distance) else math.nan
        self.worst_point = tuple(tool[worst]) if len(tool) else (math.nan, math.nan)
        self.worst_time = (float(commands.stamps[worst] - commands.stamps[0])
                           if len(tool) else math.nan)
        self.corner_error = max(
            (float(np.nanmin(_with_z(np.hypot(*(tool[:, :2] - stop).T), tool)))
             for stop in reference.stops),
            default=0.0)
        rates = joint_rates(commands.stamps, commands.positions)
        self.velocity, self.acceleration, self.jerk = (
            np.abs(r).max(axis=0) if len(r) else np.zeros(commands.positions.shape[1])
            for r in rates)
        self.ratios = {
            'velocity': self.velocity / config['max_joint_velocity'],
            'acceleration': self.acceleration / config['max_joint_acceleration'],
            'jerk': self.jerk / config['max_joint_jerk']}
        self.final_error = float(_with_z(np.hypot(*(tool[-1:, :2] - reference.end).T),
                                         tool[-1:])[0])
        self.bound = config['chord_tolerance'] + PATH_ALLOWANCE

    def describe(self) -> str:
        """The figures, lengths in micrometres, for an assertion's message."""
        def pair(values):
            return ', '.join(f'{v:.4g}' for v in values)
        r = self.ratios
        return (f'command audit over {self.samples} joint_commands samples (largest gap '
                f'{self.largest_gap * 1e3:.1f} ms):\n'
                f'  path error max   {self.path_error * 1e6:.3f} um (bound '
                f'{self.bound * 1e6:.3f} um) at ({self.worst_point[0]:.6f}, '
                f'{self.worst_point[1]:.6f}) m, {self.worst_time:.3f} s in\n'
                f'  exact stops      closest approach worst {self.corner_error * 1e6:.3f} um\n'
                f'  final            {self.final_error * 1e6:.3f} um from the last point\n'
                f'  velocity         {pair(self.velocity)} m/s ({pair(r["velocity"])} of limit)\n'
                f'  acceleration     {pair(self.acceleration)} m/s^2 '
                f'({pair(r["acceleration"])} of limit)\n'
                f'  jerk             {pair(self.jerk)} m/s^3 ({pair(r["jerk"])} of limit)')

    def assert_within_bounds(self, exact_stops: bool = True) -> None:
        """The Acceptance bounds: path, exact stops, final point and the joint limits."""
        text = self.describe()
        assert self.path_error <= self.bound, text
        if exact_stops:
            assert self.corner_error <= CORNER_BOUND, text
        assert self.final_error <= CORNER_BOUND, text
        for name, ratio in self.ratios.items():
            assert np.all(ratio <= LIMIT_ALLOWANCE), f'{name} over the limit\n{text}'


def contour_error_max_of_status(recording, since: int) -> float:
    """The largest trajectory_status contour_error_max reported since ``since``."""
    values = [v.get('contour_error_max') for v in recording.trajectory_status.values(since)]
    numbers = [v for v in values if isinstance(v, (int, float)) and math.isfinite(v)]
    return max(numbers, default=math.nan)


def reference_of(node_set, run, config) -> Reference:
    """The reference of a Run: its start, its program's poses, ik_node's blend settings."""
    polyline = np.asarray(run.polyline)
    if polyline.shape[1] > 2:  # planar programs: z is PROGRAM_Z throughout, the start's too
        assert np.abs(polyline[:, 2] - PROGRAM_Z).max() <= 1e-9, polyline[:, 2]
        polyline = polyline[:, :2]
    return Reference(polyline[0], polyline[1:], config['blend_tolerance'],
                     config['blend_max_angle'], node_set.machine.geometry.strut_length)


def run_and_audit(node_set, path, feed):
    """Run ``path`` at ``feed``; (run, audit, status contour_error_max, recording)."""
    config = settings(node_set)
    recording = node_set.record()
    time.sleep(0.3)  # let the recording's subscriptions match
    run = node_set.run_path(path, feed=feed, recording=recording)
    assert run.verdict.accepted, run
    commands = recording.joint_commands.samples(run.marks['joint_commands'])
    audit = Audit(node_set.machine, reference_of(node_set, run, config), commands, config)
    status = contour_error_max_of_status(recording, run.marks['trajectory_status'])
    name = path if isinstance(path, str) else f'{len(path)}-point path'
    print(f'\n{node_set.machine_name} {os.path.basename(name)} at {feed} m/s: '
          f'status contour_error_max {status * 1e6:.3f} um\n{audit.describe()}')
    # The audit first: a motion that ends early still says how it went.
    assert run.done, f'{run}\n{audit.describe()}'
    return run, audit, status, recording


# ---------------------------------------------------------------- the tests

def demo_contour_and_boss(folder) -> str:
    """The demo's lines up to the boss circle (N120), the pocket left out: a file in ``folder``."""
    from pkm_control.tools.testing.motion import program_up_to
    return program_up_to(DEMO, 'N120 ', folder)


# The orthoglide's demo at its feed is test_hold_resume_and_feed_override_stay_on_the_path:
# the same run under the same audit, with holds and override steps in it
# (one 40 s demo per machine in CI, not two).  The biglides run the demo's
# contour and boss (arcs in both forms, blended chords, rapids; on biglide2
# the feed is limited by a slider's jerk there too: 23 s of motion instead
# of 40 s of CI's 15 minutes): the whole demo with PKM_SLOW_TESTS=1.
# In CI the biglide2 only (its feed limited by a slider's jerk, the harder
# of the two; biglide1 is the same family with other data, and its 25 s
# moved out of CI's 15 minutes when the timing in stretches added its tests):
# both with PKM_SLOW_TESTS=1.
DEMO_MACHINES = [m for m in MACHINES if m != 'orthoglide'
                 and (m == 'biglide2' or os.environ.get('PKM_SLOW_TESTS'))]


@pytest.mark.parametrize('pkm_node_set', DEMO_MACHINES, indirect=True)
def test_demo_at_its_feed_plays_the_programmed_path(pkm_node_set, tmp_path):
    from pkm_control.tools.toolpath import path_feed, read_toolpath
    program = DEMO
    if not os.environ.get('PKM_SLOW_TESTS'):
        program = demo_contour_and_boss(str(tmp_path))
    feed = path_feed(read_toolpath(program)).feed_rate
    _, audit, status, _ = run_and_audit(pkm_node_set, program, feed)
    audit.assert_within_bounds()
    assert status <= STATUS_CONTOUR_BOUND, f'status contour_error_max {status * 1e6:.3f} um'


@pytest.mark.slow
@slow
@pytest.mark.parametrize('pkm_node_set', MACHINES, indirect=True)
def test_demo_at_a_slow_feed_plays_the_programmed_path(pkm_node_set):
    _, audit, status, _ = run_and_audit(pkm_node_set, DEMO, SLOW_FEED)
    audit.assert_within_bounds()
    assert status <= STATUS_CONTOUR_BOUND, f'status contour_error_max {status * 1e6:.3f} um'


@pytest.mark.pkm_machine('orthoglide')
def test_square_stops_exactly_at_each_corner(pkm_node_set):
    # At SQUARE_FEED: the corners are exact stops at any feed, and at the
    # issue's 0.05 m/s the square alone took a minute of CI's fifteen
    # (PKM_SLOW_TESTS=1 runs the demo at 0.05 m/s).
    _, audit, _, _ = run_and_audit(pkm_node_set, SQUARE, SQUARE_FEED)
    audit.assert_within_bounds(exact_stops=True)


# A circle of 400 chords (0.8 mm) blended at every vertex: some 800 pieces,
# timed in stretches of 48 pieces (ik_node's stretch_pieces, lowered) ahead
# of the motion, about 17 of them, each continuing at speed.
STRETCH_PIECES = 48
CIRCLE_CHORDS = 400


@pytest.mark.pkm_machine('orthoglide')
def test_a_path_timed_in_stretches_ahead_of_the_motion_plays_as_one_motion(pkm_node_set):
    from pkm_control.contract import GuardKey
    from pkm_control.runtime.codes import FollowerCode
    node_set = pkm_node_set
    area = node_set.machine.work_area
    theta = np.linspace(0.0, 2.0 * math.pi, CIRCLE_CHORDS + 1)
    circle = np.column_stack([0.5 * area.width + 0.05 * np.cos(theta),
                              0.5 * area.height + 0.05 * np.sin(theta)])
    # On the module's orthoglide node set (no node set of its own to start),
    # its default given back after.
    default = node_set.client.get_parameters('ik_node', ['stretch_pieces'])['stretch_pieces']
    assert all(r.successful for r in node_set.client.set_parameters(
        'ik_node', stretch_pieces=STRETCH_PIECES))
    try:
        run, audit, status, recording = run_and_audit(node_set, circle, 0.1)
    finally:
        node_set.client.set_parameters('ik_node', stretch_pieces=default)
    reason = run.verdict.message
    assert 'timed in stretches' in reason and math.isnan(run.verdict.values[GuardKey.DURATION])
    audit.assert_within_bounds(exact_stops=False)
    # One motion: the follower never stopped on the path for want of a window.
    codes = {v.get('pause_code') for v in
             recording.trajectory_status.values(run.marks['trajectory_status'])}
    assert FollowerCode.WINDOW_LATE.value not in codes, codes
    # More than the first chunk's windows came (the windows are what moved it).
    sent = recording.joint_commands.samples(run.marks['joint_commands'])
    assert sent.stamps[-1] - sent.stamps[0] > 2.0


def _watch_until(node_set, recording, predicate, timeout, what):
    """Poll the latest command's tool point until ``predicate(point)``; the point."""
    found = []

    def check():
        if not len(recording.joint_commands):
            return False
        point = tool_points(node_set.machine, recording.joint_commands.latest()[None])[0]
        if predicate(point):
            found.append(point)
            return True
        return False
    node_set.wait(check, timeout, what)
    return found[0]


def _trigger(node_set, service):
    from std_srvs.srv import Trigger
    response = node_set.client.call(Trigger, f'{TRAJECTORY}/{service}')
    assert response.success, f'~/{service} refused: {response.message}'
    return response


def _wait_state(node_set, since, state, timeout=10.0):
    node_set.wait(lambda: state in node_set.trajectory_status.states(since), timeout,
                  f'trajectory state {state}')


def _hold_and_resume(node_set, recording):
    """~/hold, then at rest (paused) on the path for REST_WINDOW, then ~/resume."""
    since = node_set.trajectory_status.mark()
    _trigger(node_set, 'hold')
    _wait_state(node_set, since, 'paused')

    def recorded_at_rest():  # this process's recorder has caught up with the pause
        latest = recording.joint_commands.samples(max(len(recording.joint_commands) - 5, 0))
        return len(latest) == 5 and np.ptp(latest.positions, axis=0).max() <= 1e-12
    node_set.wait(recorded_at_rest, 10.0, 'the recorded commands at rest')
    mark = recording.joint_commands.mark()
    time.sleep(REST_WINDOW)
    still = recording.joint_commands.samples(mark)
    assert len(still) > 10
    assert np.ptp(still.positions, axis=0).max() <= 1e-12, 'the command moves while paused'
    since = node_set.trajectory_status.mark()
    _trigger(node_set, 'resume')
    _wait_state(node_set, since, 'moving')
    return still.positions[-1]


def _set_override(node_set, value):
    result = node_set.client.set_parameters(TRAJECTORY, feed_override=float(value))[0]
    assert result.successful, f'feed_override {value} refused: {result.reason}'


@pytest.mark.pkm_machine('orthoglide')
def test_hold_resume_and_feed_override_stay_on_the_path(pkm_node_set):
    """Hold mid-segment (bottom edge) and mid-blend (the boss circle), resume, 100-50-150-100 %."""
    from pkm_control.tools.testing.motion import as_toolpath
    from pkm_control.tools.toolpath import path_feed
    node_set = pkm_node_set
    config = settings(node_set)
    toolpath = as_toolpath(DEMO)
    recording = node_set.record()
    time.sleep(0.3)
    start = node_set.tool_position()
    marks = recording.marks()
    since = node_set.trajectory_status.mark()
    verdict = node_set.send_path(toolpath, feed=path_feed(toolpath).feed_rate)
    assert verdict.accepted, verdict
    # Mid-segment: the bottom edge y = 40 mm, x from 100 to 890 mm.
    _watch_until(node_set, recording,
                 lambda p: 0.35 < p[0] < 0.45 and abs(p[1] - 0.04) < 1e-5, 60.0,
                 'the tool on the middle of the bottom edge')
    held = _hold_and_resume(node_set, recording)
    # Mid-blend: every chord vertex of the boss circle (centre (180, 315) mm,
    # r = 80 mm) is blended; away from its start point (260, 315) mm.
    centre, radius = np.array([0.18, 0.315]), 0.08
    _watch_until(node_set, recording,
                 lambda p: abs(math.hypot(*(p[:2] - centre)) - radius) < 2e-5
                 and math.hypot(*(p[:2] - [0.26, 0.315])) > 0.05, 60.0,
                 'the tool on the boss circle')
    held_blend = _hold_and_resume(node_set, recording)
    # Feed override stepped on the pocket.
    for value, dwell in ((0.5, 1.0), (1.5, 1.0), (1.0, 0.0)):
        assert node_set.trajectory_status.last().get('state') == 'moving'
        _set_override(node_set, value)
        time.sleep(dwell)
    planned = verdict.values.get('duration', 60.0)
    state, reason = node_set.wait_motion_end(since, 2.0 * planned + 30.0)
    assert state.value == 'idle', reason
    commands = recording.joint_commands.samples(marks['joint_commands'])
    polyline = np.vstack([start[:2], toolpath.points[:, :2]])  # planar, z = PROGRAM_Z
    reference = Reference(polyline[0], polyline[1:], config['blend_tolerance'],
                          config['blend_max_angle'], node_set.machine.geometry.strut_length)
    audit = Audit(node_set.machine, reference, commands, config)
    held_at = [float(reference.distance(tool_points(node_set.machine, h[None])[:, :2])[0])
               for h in (held, held_blend)]
    status = contour_error_max_of_status(recording, marks['trajectory_status'])
    print(f'\nheld {held_at[0] * 1e6:.3f} um and {held_at[1] * 1e6:.3f} um from the path'
          f'\nstatus contour_error_max {status * 1e6:.3f} um\n{audit.describe()}')
    audit.assert_within_bounds()
    assert max(held_at) <= audit.bound
    assert status <= STATUS_CONTOUR_BOUND, f'status contour_error_max {status * 1e6:.3f} um'


# ---------------------------------------------------------------- setpoints from outside

def _quintic_setpoint(names, start, end, duration, stamp_zero=True, knots=50):
    """A JointTrajectory from ``start`` to ``end`` (m), rest to rest, smoothstep 10-15-6."""
    from builtin_interfaces.msg import Duration
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint
    msg = JointTrajectory()
    msg.joint_names = list(names)
    start, end = np.asarray(start, float), np.asarray(end, float)
    delta = end - start
    for k in range(knots + 1):
        s = k / knots
        t = s * duration
        p = start + delta * (10 * s ** 3 - 15 * s ** 4 + 6 * s ** 5)
        v = delta * (30 * s ** 2 - 60 * s ** 3 + 30 * s ** 4) / duration
        a = delta * (60 * s - 180 * s ** 2 + 120 * s ** 3) / duration ** 2
        point = JointTrajectoryPoint(positions=[float(x) for x in p],
                                     velocities=[float(x) for x in v],
                                     accelerations=[float(x) for x in a])
        nanos = int(round(t * 1e9))
        point.time_from_start = Duration(sec=nanos // 1_000_000_000,
                                         nanosec=nanos % 1_000_000_000)
        msg.points.append(point)
    return msg


# Setpoints made here, not by the set's ik_node: the trajectory node follows any publisher.
@pytest.mark.pkm_machine('orthoglide', parameters={'trajectory_node': {'setpoint_source': '*'}})
def test_setpoints_beyond_the_limits_are_refused_and_a_replacement_is_joined(pkm_node_set):
    from trajectory_msgs.msg import JointTrajectory

    from pkm_control.outcome import CommonCode
    from pkm_control.ros.common import SETPOINT_QOS
    from pkm_control.runtime.codes import FollowerCode
    node_set = pkm_node_set
    config = settings(node_set)
    names = tuple(node_set.joint_names)
    # The sliders move, a Z slide (when there is one) stays.
    sliders = np.array([1.0, 1.0] + [0.0] * (len(names) - 2))
    publisher = node_set.client.publisher(JointTrajectory, 'joint_setpoints', SETPOINT_QOS)
    recording = node_set.record()
    time.sleep(0.3)
    node_set.wait(lambda: len(recording.joint_commands) > 10, 10.0, 'joint_commands')
    rho0 = recording.joint_commands.latest().copy()

    # Beyond the limits: 0.1 m in 0.1 s, rest to rest (1.9 m/s peak, 58 m/s^2).
    status = node_set.trajectory_status
    refused_before = status.last().get('setpoints_refused', 0)
    mark = recording.joint_commands.mark()
    publisher.publish(_quintic_setpoint(names, rho0, rho0 + 0.1 * sliders, 0.1))
    node_set.wait(lambda: (status.last().get('setpoints_refused', 0) or 0) > refused_before,
                  5.0, 'the setpoint beyond the limits to be refused')
    time.sleep(0.5)
    after = recording.joint_commands.samples(mark)
    assert np.ptp(after.positions, axis=0).max() <= 1e-12, 'the sliders were commanded to move'
    refusal = str(status.last().get('last_refusal', ''))
    code = refusal.split(':', 1)[0].strip()
    known = {c.name for c in FollowerCode} | {c.name for c in CommonCode}
    assert code in known, f'last_refusal {refusal!r} does not start with a code'
    print(f'\nrefused: {refusal}')

    refused_first = status.last().get('setpoints_refused', 0)
    # A replacement while moving: A goes +40 mm in 1 s; 0.4 s in, B from
    # where the command is to -30 mm of the start, in 1 s.
    mark = recording.joint_commands.mark()
    since = status.mark()
    publisher.publish(_quintic_setpoint(names, rho0, rho0 + 0.04 * sliders, 1.0))
    node_set.wait(lambda: 'moving' in status.states(since), 5.0, 'setpoint A to move')
    time.sleep(0.4)
    here = recording.joint_commands.latest()
    target_b = rho0 - 0.03 * sliders
    publisher.publish(_quintic_setpoint(names, here, target_b, 1.0))
    state, reason = node_set.wait_motion_end(since, 20.0)
    time.sleep(0.2)
    commands = recording.joint_commands.samples(mark)
    rates = joint_rates(commands.stamps, commands.positions)
    peaks = [np.abs(r).max(axis=0) for r in rates]
    limits = [config['max_joint_velocity'], config['max_joint_acceleration'],
              config['max_joint_jerk']]
    final = commands.positions[-1]
    text = (f'replacement: ended {state} {reason!r}; final {final} '
            f'(A ends {rho0 + 0.04 * sliders}, '
            f'B ends {target_b}); peaks v {peaks[0]}, a {peaks[1]}, j {peaks[2]}; '
            f'last_refusal {status.last().get("last_refusal")!r}')
    print(text)
    for peak, limit in zip(peaks, limits):
        assert np.all(peak <= LIMIT_ALLOWANCE * limit), text
    # Joined (ends on B) or refused with a code (A runs to its end): either
    # way the stream ends at rest on one of the two.
    ends = [np.abs(final - target).max() for target in (target_b, rho0 + 0.04 * sliders)]
    assert min(ends) <= 1e-9, text
    if ends[1] <= 1e-9:
        assert status.last().get('setpoints_refused', 0) > refused_first, text
