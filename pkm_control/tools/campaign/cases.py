"""The hostile-input cases, by group.

Every builder is called with the :class:`~pkm_control.tools.campaign.runner.Campaign`
when its case runs, so that points are placed from the measured tool point
and from this module's own closed-form kinematics (KINEMATICS.md), not from
what the guard says.  Most cases must be refused without motion; those on an
edge of what is admissible (exactly on the work-area boundary, a denormal or
negative-zero offset) may be admitted: then the motion must end in the area.
"""

from __future__ import annotations

import math
import time

import numpy as np

from pkm_control.tools.campaign import messages as m
from pkm_control.tools.campaign.runner import Case

__all__ = ['GROUPS', 'cases', 'singular_points', 'lambda_bound_point', 'key_names']

NAN, INF = math.nan, math.inf
HUGE = 1e300
DENORMAL = 5e-324


def _rail(geometry, leg):
    """(origin, direction) of rail ``leg`` (1 or 2) in the base frame."""
    alpha = geometry.alpha1 if leg == 1 else geometry.alpha2
    origin = np.zeros(2) if leg == 1 else np.array([geometry.base_length, 0.0])
    return origin, np.array([math.cos(alpha), math.sin(alpha)])


def singular_points(geometry) -> dict:
    """Base-frame points on a serial singularity of each leg (strut normal to its rail).

    P = C + L n with C the slider at mid-stroke and n the rail's normal
    (both sides): there (P - C).u = 0, det B = 0.  Computed here from the
    conventions, not by the library.
    """
    points = {}
    for leg in (1, 2):
        origin, u = _rail(geometry, leg)
        c = origin + 0.5 * geometry.joint_range * u
        normal = np.array([-u[1], u[0]])
        for side, sign in (('left', 1.0), ('right', -1.0)):
            points[f'serial leg {leg} {side}'] = c + sign * geometry.strut_length * normal
    return points


def lambda_bound_point(geometry) -> np.ndarray:
    """Base-frame tool point at the joint-box corner rho = (0, 0), where lambda_max binds.

    KINEMATICS.md: L0 is chosen so that lambda_max = 3 at rho = (0, 0).  The
    two struts meet where both circles of radius L around the sliders cross,
    on the assembly-mode side (s = sign((D - C) x (P - C))).
    """
    c = _rail(geometry, 1)[0]
    d = _rail(geometry, 2)[0]
    half = np.linalg.norm(d - c) / 2.0
    mid = (c + d) / 2.0
    along = (d - c) / (2.0 * half)
    normal = np.array([-along[1], along[0]])
    height = math.sqrt(max(geometry.strut_length ** 2 - half ** 2, 0.0))
    return mid + geometry.assembly_mode * height * normal


def _z(campaign):
    point = campaign.tool_point()
    return float(point[2]) if len(point) > 2 else 0.0


def _here(campaign):
    point = campaign.tool_point()
    return float(point[0]), float(point[1]), _z(campaign)


def _frames(campaign):
    values = campaign.client.get_parameters('ik_node', ['workpiece_frame', 'base_frame'])
    return values['workpiece_frame'], values['base_frame']


def _target_cases():
    def t(name, fn, expect='reject'):
        return Case('targets', name, 'tool_target', fn, expect)

    def at(x, y, z=None):
        return lambda c: m.target(x, y, _z(c) if z is None else z)
    out = [t('nan x', at(NAN, 0.5)), t('nan y', at(0.5, NAN)), t('nan z', at(0.5, 0.5, NAN)),
           t('inf x', at(INF, 0.5)), t('-inf y', at(0.5, -INF)), t('inf z', at(0.5, 0.5, INF)),
           t('1e300 both', at(HUGE, HUGE)), t('-1e300 both', at(-HUGE, -HUGE)),
           t('1e300 x', at(HUGE, 0.5)), t('max float', at(1.7976931348623157e308, 0.5)),
           t('1e300 z', at(0.5, 0.5, HUGE)),
           t('1e300 in base frame', lambda c: m.target(HUGE, HUGE, _z(c), _frames(c)[1])),
           t('max float in base frame', lambda c: m.target(1.7e308, -1.7e308, _z(c),
                                                           _frames(c)[1])),
           t('-1 m outside', at(-1.0, 0.5))]

    # Edges: the point of the same y exactly on x = 0 (admissible), one ulp
    # beyond it and 1 um beyond (the guard's snap and tolerances apply to the
    # start, not to a target), negative zero and denormal offsets.
    def edge(x_of):
        return lambda c: m.target(x_of(c), _here(c)[1], _z(c))
    out += [t('on the edge x = 0', edge(lambda c: 0.0), 'answer'),
            t('edge x = -0.0', edge(lambda c: -0.0), 'answer'),
            t('edge x = denormal', edge(lambda c: DENORMAL), 'answer'),
            t('edge x = -denormal', edge(lambda c: -DENORMAL), 'answer'),
            t('1 um outside x = 0', edge(lambda c: -1e-6)),
            t('1 um outside x = width', edge(lambda c: c.machine.work_area.width + 1e-6))]
    # Points of the mechanism's own bounds, in the base frame: a singularity,
    # lambda_max at the joint-box corner.
    for label in ('serial leg 1 left', 'serial leg 1 right', 'serial leg 2 left',
                  'serial leg 2 right'):
        out.append(t(f'singularity {label}', lambda c, label=label: m.target(
            *singular_points(c.machine.geometry)[label], _z(c), _frames(c)[1])))
    out.append(t('lambda bound at rho = (0, 0)', lambda c: m.target(
        *lambda_bound_point(c.machine.geometry), _z(c), _frames(c)[1])))
    return out


def _path_cases(large=(100_000, 1_000_000)):
    def p(name, fn, expect='reject', kind='tool_path'):
        return Case('paths', name, kind, fn, expect)

    def here_points(c, n):
        return np.tile(np.array(_here(c)), (n, 1))
    out = [p('empty', lambda c: m.path([])),
           p('single pose here', lambda c: m.path(here_points(c, 1)), 'answer'),
           p('1000 repeated poses here', lambda c: m.path(here_points(c, 1000)), 'answer'),
           p('zero length (2 poses here)', lambda c: m.path(here_points(c, 2)), 'answer'),
           p('hairpin 1 mm out and back', lambda c: m.path(
               here_points(c, 3) + np.array([[0, 0, 0], [1e-3, 0, 0], [0, 0, 0]])), 'answer'),
           p('nan in pose 500', lambda c: m.path(np.vstack([
               here_points(c, 500), [[NAN, 0.5, _z(c)]], here_points(c, 10)]))),
           p('inf last pose', lambda c: m.path(np.vstack([here_points(c, 3),
                                                          [[0.5, INF, _z(c)]]]))),
           p('1e300 pose', lambda c: m.path(np.vstack([here_points(c, 1),
                                                       [[HUGE, HUGE, _z(c)]]])))]
    for n in large:
        # n poses on a line inside the area, the last one far outside: the
        # whole request must be refused (size, or the bad pose), in bounded time.
        def build(c, n=n):
            x, y, z = _here(c)
            points = np.column_stack([np.full(n, x), np.linspace(y, y, n), np.full(n, z)])
            points[-1, 0] = -HUGE
            return m.path_cdr(points)
        out.append(p(f'{n} poses', build))
    return out


def _program_cases(huge_lines=200_000):
    def g(name, text_fn):
        return Case('programs', name, 'tool_program', lambda c: m.program(text_fn(c)))
    return [
        g('empty', lambda c: ''),
        g('malformed number', lambda c: 'G1 X1.2.3 F100\n'),
        g('word without value', lambda c: 'G1 X\n'),
        g('unknown word', lambda c: 'Q5 G1 X0 F100\n'),
        g('unknown G code', lambda c: 'G987 X0\n'),
        g('nan value', lambda c: 'G1 Xnan F100\n'),
        g('huge value', lambda c: f'G1 X{"9" * 400} F100\n'),
        g('binary garbage', lambda c: bytes(range(1, 256)).decode('latin-1') * 4),
        g('unterminated comment', lambda c: 'G1 (X0 F100\n'),
        g('outside the area', lambda c: 'G21 G90\nG1 X-5000 Y0 F600\nM2\n'),
        g(f'{huge_lines} lines', lambda c: 'G21 G90 G1 X0 Y0 F600\n' * huge_lines + 'G987\n'),
        g('one 8 MB line', lambda c: '(' + 'x' * 8_000_000 + ')\nG987\n'),
    ]


def _frame_cases():
    def f(name, frame_fn, kind='tool_target'):
        def build(c):
            x, y, z = _here(c)
            frame = frame_fn(c)
            if kind == 'tool_path':
                return m.path([(x, y, z), (x, y, z)], frame)
            return m.target(x, y, z, frame)
        return Case('frame ids', name, kind, build)
    return [f('unknown map', lambda c: 'map'), f('malformed ///', lambda c: '///'),
            f('spaces', lambda c: ' workpiece '), f('unicode', lambda c: 'wörk\u2603'),
            f('10 kB name', lambda c: 'w' * 10_000),
            f('case changed', lambda c: _frames(c)[0].upper()),
            f('unknown on a path', lambda c: 'map', 'tool_path'),
            Case('frame ids', 'mixed pose frames', 'tool_path', lambda c: m.path(
                [_here(c), _here(c)], '', [_frames(c)[0], 'map']))]


def _setpoint_cases():
    def s(name, fn, expect='reject'):
        return Case('joint_setpoints', name, 'joint_setpoints', fn, expect)

    def knots(c, positions, times, velocities=None, names=None, accelerations=None):
        names = list(c.joint_names) if names is None else names
        return m.setpoints(names, times, positions, velocities, accelerations)

    def here(c):
        return c.joints()

    def still(c, n=2, times=(0.0, 1.0)):
        q = here(c)
        return knots(c, [q] * n, times, [np.zeros(len(q))] * n)
    span = lambda c: c.machine.geometry.joint_range  # noqa: E731
    return [
        s('wrong names', lambda c: knots(c, [here(c)] * 2, (0.0, 1.0),
                                         [np.zeros(len(here(c)))] * 2,
                                         names=['a', 'b', 'c'][:len(here(c))])),
        s('missing a joint', lambda c: knots(c, [here(c)[:-1]] * 2, (0.0, 1.0),
                                             [np.zeros(len(here(c)) - 1)] * 2,
                                             names=list(c.joint_names)[:-1])),
        s('short positions', lambda c: knots(c, [here(c)[:1]] * 2, (0.0, 1.0),
                                             [np.zeros(len(here(c)))] * 2)),
        s('no velocities', lambda c: knots(c, [here(c)] * 2, (0.0, 1.0))),
        s('nan position', lambda c: knots(c, [here(c), here(c) * NAN], (0.0, 1.0),
                                          [np.zeros(len(here(c)))] * 2)),
        s('nan velocity', lambda c: knots(c, [here(c)] * 2, (0.0, 1.0),
                                          [np.zeros(len(here(c))), np.full(len(here(c)), NAN)])),
        s('out of range -1 m', lambda c: knots(c, [here(c), here(c) - 1.0], (0.0, 10.0),
                                               [np.zeros(len(here(c)))] * 2)),
        s('beyond span', lambda c: knots(c, [here(c), here(c) + 2 * span(c)], (0.0, 60.0),
                                         [np.zeros(len(here(c)))] * 2)),
        s('negative first time', lambda c: still(c, 2, (-1.0, 1.0))),
        s('non-monotonic times', lambda c: still(c, 3, (0.0, 2.0, 1.0))),
        s('repeated time', lambda c: still(c, 2, (0.0, 0.0))),
        s('0.3 m in 10 ms', lambda c: knots(c, [here(c), here(c) + np.r_[0.3, np.zeros(
            len(here(c)) - 1)]], (0.0, 0.01), [np.zeros(len(here(c)))] * 2)),
        s('1e300 velocity', lambda c: knots(c, [here(c)] * 2, (0.0, 1.0),
                                            [np.zeros(len(here(c))),
                                             np.full(len(here(c)), HUGE)])),
        s('huge time', lambda c: still(c, 2, (0.0, 1e18))),
        s('200000 knots', lambda c: still(c, 200_000, np.arange(200_000) * 1e-3)),
    ]


def _parameter_cases():
    def q(name, node, **values):
        return Case('parameters', name, 'parameter', lambda c: (node, values))

    def start_motion(c):
        """A 100 mm move along y from here (2 s at the default feed), admitted, then running."""
        from pkm_control.tools.campaign.runner import ANSWER_TIMEOUT
        x, y, z = _here(c)
        area = c.machine.work_area
        # Off the edge: a start a hair outside is snapped, a target there is not.
        x = min(max(x, 1e-3), area.width - 1e-3)
        dy = 0.1 if y + 0.1 < area.height else -0.1
        mark, baseline = c._guard_baseline()
        c.publisher('tool_target').publish(m.target(x, y + dy, z))
        values, reason = c._guard_answer('tool_target', mark, baseline, ANSWER_TIMEOUT)
        if values is None or values.get('verdict') != 'accepted':
            raise AssertionError(f'the motion to change parameters in was not admitted: '
                                 f'{reason}')
        status = c.nodes.trajectory_status
        deadline = time.monotonic() + ANSWER_TIMEOUT
        while str((status.last() or {}).get('state')) != 'moving':
            if time.monotonic() > deadline:
                raise AssertionError('the admitted motion to change parameters in did not '
                                     'start (trajectory_status never moving)')
            time.sleep(0.02)
    out = [q('feed_rate a string', 'ik_node', feed_rate='fast'),
           q('feed_rate negative', 'ik_node', feed_rate=-1.0),
           q('feed_rate nan', 'ik_node', feed_rate=NAN),
           q('feed_rate inf', 'ik_node', feed_rate=INF),
           q('lambda_min > lambda_max', 'ik_node', lambda_min=5.0),
           q('lambda_max below lambda_min', 'ik_node', lambda_max=0.3),
           q('chord_tolerance 1 km', 'ik_node', chord_tolerance=1000.0),
           q('sample_spacing 0', 'ik_node', sample_spacing=0.0),
           q('strut length 1e300', 'ik_node', strut_length=HUGE),
           q('joint_names changed', 'ik_node', joint_names=['a', 'b']),
           q('window_max_knots 0', 'ik_node', window_max_knots=0),
           q('feed_override 5', 'trajectory_node', feed_override=5.0),
           q('feed_override nan', 'trajectory_node', feed_override=NAN),
           q('control_rate read-only', 'trajectory_node', control_rate=10.0),
           q('fault_drop_fraction 2', 'sim_axes_node', fault_drop_fraction=2.0),
           q('fault_stalled_joint unknown', 'sim_axes_node', fault_stalled_joint='nope')]
    out.append(Case('parameters', 'feed_rate while moving', 'parameter',
                    lambda c: ('ik_node', {'feed_rate': 0.01}), before=start_motion))
    out.append(Case('parameters', 'geometry while moving', 'parameter',
                    lambda c: ('ik_node', {'strut_length': c.machine.geometry.strut_length
                                           * 1.001}), before=start_motion))
    return out


def _jog_cases():
    def j(name, kind, fn):
        return Case('jogs', name, kind, fn)
    return [j('nan jog', 'jog', lambda c: m.twist(NAN, 0.0)),
            j('inf jog', 'jog', lambda c: m.twist(0.0, INF)),
            j('angular jog', 'jog', lambda c: m.twist(0.0, 0.0, 0.0, (0.0, 0.0, 1.0))),
            j('jog in unknown frame', 'jog', lambda c: m.twist(0.01, 0.0, frame='map')),
            j('nan increment', 'jog_increment', lambda c: m.increment(NAN, 0.0)),
            j('1e300 increment', 'jog_increment', lambda c: m.increment(HUGE, HUGE)),
            j('joint jog unknown names', 'jog_joints', lambda c: m.joint_jog(['a', 'b'],
                                                                             [0.01, 0.0])),
            j('joint jog nan', 'jog_joints', lambda c: m.joint_jog(
                c.joint_names, [NAN] * len(c.joint_names))),
            j('joint jog wrong length', 'jog_joints', lambda c: m.joint_jog(
                c.joint_names, [0.01]))]


def key_names(table) -> list:
    """The key names of a contract key class (its upper-case string constants)."""
    return [value for name, value in vars(table).items()
            if name.isupper() and isinstance(value, str)]


def _centre_or_near(c):
    """A target at the work area's centre, or 1 cm above it if the tool is within 5 mm."""
    area = c.machine.work_area
    centre = np.array([area.width / 2, area.height / 2])
    near = float(np.hypot(*(np.asarray(_here(c)[:2]) - centre))) < 5e-3
    return m.target(centre[0], centre[1] + (0.01 if near else 0.0), _z(c))


def _status_cases():
    """Foreign messages on the topics the nodes read from each other.

    No node answers these (they are streams, not requests): a case is
    handled when every node is alive and answering and the sliders did not
    move.  A spoofed but well-formed measurement may fault the trajectory
    node (it disagrees with the command): a stop, reset before the next case.
    """
    from pkm_control.contract import DriveKey, TrajectoryKey

    def js(name, fn):
        return Case('status topics', name, 'joint_states', fn)

    def ts(name, fn):
        return Case('status topics', name, 'trajectory_status', fn)

    def ds(name, fn):
        return Case('status topics', name, 'sim_axes_status', fn)

    def joints(c, positions, names=None):
        return m.joint_state(list(c.joint_names) if names is None else names, positions)
    n = lambda c: len(c.joint_names)  # noqa: E731
    garbage = ('nan', '-inf', '1e300', '', 'x' * 300, '-1', '99999999999999999999999999')
    drive_keys = key_names(DriveKey)
    return [
        js('joint_states nan', lambda c: joints(c, [NAN] * n(c))),
        js('joint_states 1e300', lambda c: joints(c, [HUGE] * n(c))),
        js('joint_states denormal and -0', lambda c: joints(c, [DENORMAL, -0.0, DENORMAL][
            :n(c)])),
        js('joint_states unknown names', lambda c: joints(c, c.joints(), ['a', 'b', 'c'][
            :n(c)])),
        js('joint_states short positions', lambda c: joints(c, c.joints()[:1])),
        js('joint_states 5 cm off', lambda c: joints(c, c.joints() + 0.05)),
        js('joint_states 100000 names', lambda c: joints(
            c, np.zeros(100_000), [f'j{k}' for k in range(100_000)])),
        ts('trajectory_status moving forever', lambda c: m.status('trajectory_node', 0, [
            (TrajectoryKey.STATE, 'moving'), (TrajectoryKey.PATH_TIME, 'nan'),
            (TrajectoryKey.PATH_TIME_END, 'inf'),
            (TrajectoryKey.MOTION_END_STAMP, '9' * 40)])),
        ts('trajectory_status garbage values', lambda c: m.status('trajectory_node', 200, [
            (key, garbage[k % len(garbage)]) for k, key in enumerate(key_names(TrajectoryKey))])),
        ts('trajectory_status no values', lambda c: m.status('', 0, [])),
        ts('trajectory_status 10000 keys', lambda c: m.status('trajectory_node', 0, [
            (f'k{k}', 'nan') for k in range(10_000)])),
        ds('sim_axes_status not homed', lambda c: m.status('sim_axes_node', 0, [
            (DriveKey.HOMING_STATE, 'unreferenced')] + [
            (DriveKey.joint(DriveKey.JOINT_HOMED, name), 'false') for name in c.joint_names])),
        ds('sim_axes_status garbage values', lambda c: m.status('sim_axes_node', 3, [
            (key, garbage[k % len(garbage)]) for k, key in enumerate(drive_keys)])),
        ds('sim_axes_status no values', lambda c: m.status('sim_axes_node', 0, [])),
        # Then the nodes must still take a motion (no foreign value kept).
        Case('status topics', 'a target after them', 'tool_target', _centre_or_near, 'admit'),
    ]


def _burst_cases(count=1500):
    """``count`` NaN targets back to back (more than the old queue depth, 1000).

    Each must be answered (the runner's burst judge): none lost on the way in
    or on guard_status.
    """
    return [Case('rate', f'{count} targets back to back', 'burst', lambda c: count)]


GROUPS = {'targets': _target_cases, 'paths': _path_cases, 'programs': _program_cases,
          'frame ids': _frame_cases, 'joint_setpoints': _setpoint_cases,
          'parameters': _parameter_cases, 'jogs': _jog_cases, 'rate': _burst_cases,
          'status topics': _status_cases}


def cases(groups=None) -> list:
    """The cases of ``groups`` (names of :data:`GROUPS`; None: all), in order."""
    names = list(GROUPS) if groups is None else list(groups)
    unknown = [name for name in names if name not in GROUPS]
    if unknown:
        raise ValueError(f'unknown group {unknown}; the groups are {", ".join(GROUPS)}')
    return [case for name in names for case in GROUPS[name]()]
