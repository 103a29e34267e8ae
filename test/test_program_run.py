"""A part program as certified motions (planning/program_run.py), audited from outside.

The machine is the orthoglide preset with the Z slide; the direct
kinematics and the workpiece frame are written here from the geometry's
numbers, and every expectation (the lines of the events, the arc's centre,
the feeds) is read from the program text in this file, not from the plan.
"""

import math
import re
from pathlib import Path

import numpy as np
import pytest

from pkm_control.machine import preset_machine
from pkm_control.planning import Guard, GuardCode, GuardConfig
from pkm_control.planning.program_run import (ProgramRun, ProgramState, StepKind, dwell_rest_from,
                                              plan_program)
from pkm_control.program import interpret

PROGRAMS = Path(__file__).resolve().parent.parent / 'examples' / 'programs'
SAMPLE = PROGRAMS / 'linuxcnc_sample.ngc'
MACHINE = preset_machine('orthoglide')
BLEND = 2e-5
CONFIG = dict(z_range=(-0.1, 0.1), blend_tolerance=BLEND, lambda_min=0.333, lambda_max=3.003)
START = np.array([0.5, 0.5, 0.0])
RAPID = 0.2


def _guard(**changes):
    return Guard(MACHINE, GuardConfig(**{**CONFIG, **changes}))


def _dk_workpiece(rho):
    """Tool points in {w} of slider positions (N, 2): circle intersection, then {b} -> {w}."""
    g = MACHINE.geometry
    c = rho[:, :1] * [math.cos(g.alpha1), math.sin(g.alpha1)]
    d = [g.base_length, 0.0] + rho[:, 1:2] * [math.cos(g.alpha2), math.sin(g.alpha2)]
    cd = d - c
    dist = np.linalg.norm(cd, axis=1)
    height = np.sqrt(g.strut_length ** 2 - dist ** 2 / 4)
    normal = np.column_stack([-cd[:, 1], cd[:, 0]]) / dist[:, None]
    p_b = (c + d) / 2 + g.assembly_mode * height[:, None] * normal
    area = MACHINE.work_area
    ca, sa = math.cos(area.angle), math.sin(area.angle)
    rot = np.array([[ca, -sa], [sa, ca]])
    origin = np.array(area.center) - rot @ [area.width / 2, area.height / 2]
    return (p_b - origin) @ rot


def _lines_with(text, pattern):
    return [k + 1 for k, line in enumerate(text.splitlines())
            if re.search(pattern, line.split('(')[0])]


def _segment_distance(p, a, b):
    ab = b - a
    f = np.clip(((p - a) @ ab) / max(ab @ ab, 1e-30), 0.0, 1.0)
    return float(np.linalg.norm(p - (a + f * ab)))


@pytest.fixture(scope='module')
def sample_plan():
    text = SAMPLE.read_text()
    program = interpret(text, SAMPLE.name)
    plan, verdict = plan_program(_guard(), program, START, RAPID, optional_stop=True)
    assert verdict.accepted, verdict.reason
    return text, program, plan


def test_steps_are_the_programs_events_and_motions_cover_it(sample_plan):
    text, program, plan = sample_plan
    steps = plan.steps
    pauses = [s.line for s in steps if s.kind == StepKind.PAUSE]
    assert pauses == sorted(_lines_with(text, r'\bM6\b') + _lines_with(text, r'\bM[01]\b'))
    assert [s.line for s in steps if s.kind == StepKind.DWELL] == _lines_with(text, r'\bG4\b')
    dwell = float(re.search(r'G4 P([\d.]+)', text).group(1))
    assert [s.seconds for s in steps if s.kind == StepKind.DWELL] == [dwell]
    assert steps[-1].kind == StepKind.END and steps[-1].line == _lines_with(text, r'\bM2\b')[0]
    tool = [s for s in steps if s.tool][0]
    assert tool.tool == int(re.search(r'\bT(\d+) M6', text).group(1))
    motions = [s for s in steps if s.kind == StepKind.MOTION]
    assert motions[0].first == 0 and motions[-1].last == len(program)
    assert all(a.last == b.first for a, b in zip(motions[:-1], motions[1:]))
    # Without the optional stop M1 is no pause.
    plan_no_m1, _ = plan_program(_guard(), program, START, RAPID, optional_stop=False)
    assert len([s for s in plan_no_m1.steps if s.kind == StepKind.PAUSE]) == len(pauses) - 1


def test_motions_end_where_programmed_and_lines_follow_the_path(sample_plan):
    _, program, plan = sample_plan
    points = plan.points
    for step in (s for s in plan.steps if s.kind == StepKind.MOTION):
        t = step.verdict.trajectory
        xy = _dk_workpiece(t.positions[:, :2])
        np.testing.assert_allclose(xy, t.tool_points[:, :2], atol=2e-6)
        np.testing.assert_allclose(t.positions[:, 2], t.tool_points[:, 2], atol=1e-12)
        first = START if step.first == 0 else points[step.first]
        np.testing.assert_allclose(np.append(xy[0], t.positions[0, 2]), first, atol=2e-6)
        np.testing.assert_allclose(np.append(xy[-1], t.positions[-1, 2]), points[step.last],
                                   atol=2e-6)
        # The line reported at each knot's time holds the tool point.
        for i in range(0, len(t.times), max(1, len(t.times) // 60)):
            line = step.line_at(program, float(t.times[i]))
            segs = np.flatnonzero(program.line == line)
            p = np.append(xy[i], t.positions[i, 2])
            near = min(_segment_distance(p, points[k], points[k + 1]) for k in segs)
            assert near <= 1.5 * BLEND, (line, near)


def test_cutting_at_f_and_rapids_at_the_rapid_rate(sample_plan):
    text, program, plan = sample_plan
    by_line = {}
    for step in (s for s in plan.steps if s.kind == StepKind.MOTION):
        t = step.verdict.trajectory
        p = np.column_stack([_dk_workpiece(t.positions[:, :2]), t.positions[:, 2]])
        speed = np.linalg.norm(np.diff(p, axis=0), axis=1) / np.diff(t.times)
        for i, v in enumerate(speed):
            line = step.line_at(program, float(0.5 * (t.times[i] + t.times[i + 1])))
            by_line[line] = max(by_line.get(line, 0.0), float(v))
    lines = text.splitlines()
    long_cut = _lines_with(text, r'G1 X600 F1000')[0]
    feed = 1000 / 60000
    assert 0.97 * feed <= by_line[long_cut] <= feed * 1.001
    for line, peak in by_line.items():
        words = lines[line - 1].split('(')[0]
        if re.search(r'\bG0\b', words):
            assert peak <= RAPID * 1.001, (line, peak)
    rapid_xy = _lines_with(text, r'G0 X200 Y200$')[0]
    assert by_line[rapid_xy] >= 0.9 * RAPID
    assert set(plan.feed_times) == {'rapid', 'F200', 'F1000', 'F150', 'F800'}
    total = sum(plan.feed_times.values()) + plan.dwell_time
    assert total == pytest.approx(plan.verdict.duration, rel=1e-9)


def test_a_refusal_names_the_line_and_nothing_is_planned():
    text = 'G21 G90\nG0 X100 Y100 Z5\nG1 X200 F600\nG1 X2500\nG1 X300\nM30\n'
    program = interpret(text, 'far.nc')
    plan, verdict = plan_program(_guard(), program, START, RAPID)
    assert plan is None and verdict.code == GuardCode.OUTSIDE_WORK_AREA
    assert verdict.reason.startswith(f'far.nc:{_lines_with(text, "X2500")[0]}:')
    # A machine without Z refuses the first line that moves z.
    grbl = (PROGRAMS / 'grbl.nc').read_text()
    plan, verdict = plan_program(Guard(MACHINE, GuardConfig()), interpret(grbl, 'grbl.nc'),
                                 START[:2], RAPID)
    first_z = _lines_with(grbl, r'^\s*(G[01]\s+)?Z')[0]
    assert plan is None and verdict.code == GuardCode.Z_NOT_AVAILABLE
    assert verdict.reason.startswith(f'grbl.nc:{first_z}:')


def test_run_from_line_restores_the_modal_state_and_runs():
    text = SAMPLE.read_text()
    line = _lines_with(text, r'G1 Z-4 F150')[0]
    program = interpret(text, SAMPLE.name, start_line=line)
    plan, verdict = plan_program(_guard(), program, START, RAPID, optional_stop=True)
    assert verdict.accepted, verdict.reason
    first = plan.steps[0]
    tool = int(re.search(r'\bT(\d+) M6', text).group(1))
    assert first.kind == StepKind.PAUSE and first.tool == tool
    motion = plan.steps[1]
    spindle = float(re.search(r'\bS(\d+) M3', text).group(1))
    assert motion.kind == StepKind.MOTION and motion.approach
    assert (motion.state.spindle, motion.state.coolant, motion.state.tool) == (spindle, 1, tool)
    # The arc after the start line needs the restored G91.1 (I J from the
    # arc start): its points lie on the circle about start + (I, J).
    t = motion.verdict.trajectory
    p = _dk_workpiece(t.positions[:, :2])
    arc_line = line + 1
    arc = re.search(r'X([\d.]+) Y([\d.]+) I(-?[\d.]+) J(-?[\d.]+)', text.splitlines()[
        arc_line - 1])
    x0, y0, i, j = (float(v) * 1e-3 for v in arc.groups())
    on_arc = [k for k in range(len(t.times)) if motion.line_at(program, t.times[k]) == arc_line]
    assert len(on_arc) > 10
    radius = np.hypot(p[on_arc, 0] - (x0 + i), p[on_arc, 1] - (y0 + j))
    np.testing.assert_allclose(radius, math.hypot(i, j), atol=1e-5 + 2 * BLEND)


def test_the_run_goes_through_its_steps():
    text = SAMPLE.read_text()
    program = interpret(text, SAMPLE.name, start_line=_lines_with(text, r'G1 Z-4 F150')[0])
    plan, _ = plan_program(_guard(), program, START, RAPID, optional_stop=True)
    run = ProgramRun(plan)
    seen = []
    now = 100.0
    while run.advance(now) is not None and run.state != ProgramState.DONE:
        seen.append(run.state)
        if run.state == ProgramState.DWELL:
            assert not run.dwell_over(now + plan.dwell_time - 1e-3)
            assert run.dwell_over(now + plan.dwell_time)
    assert seen == [ProgramState.PAUSED, ProgramState.RUNNING, ProgramState.DWELL,
                    ProgramState.PAUSED, ProgramState.RUNNING, ProgramState.PAUSED,
                    ProgramState.RUNNING]
    assert run.state == ProgramState.DONE and not run.active
    again = ProgramRun(plan)
    again.advance(now)
    again.advance(now)
    assert again.state == ProgramState.RUNNING
    assert again.stopped() == again.line and again.state == ProgramState.STOPPED


def test_a_dwell_counts_from_the_rest_before_it():
    text = SAMPLE.read_text()
    program = interpret(text, SAMPLE.name, start_line=_lines_with(text, r'G1 Z-4 F150')[0])
    plan, _ = plan_program(_guard(), program, START, RAPID, optional_stop=False)
    dwell = float(re.search(r'G4 P([\d.]+)', text).group(1))
    run = ProgramRun(plan)
    while run.next_step is not None and run.next_step.kind != StepKind.DWELL:
        run.advance(100.0)
    motion = run.step
    assert motion.kind == StepKind.MOTION and run.next_step.kind == StepKind.DWELL
    # The follower ended the motion at 100.2 (its stamp), seen at 100.25:
    # the dwell ends P after 100.2; a stale stamp (before the motion was
    # sent at 100.0) or none counts from now; a dwell after a dwell from its end.
    rest = dwell_rest_from(motion, 100.2, 100.0, None, 100.25)
    assert rest == 100.2
    assert dwell_rest_from(motion, 99.9, 100.0, None, 100.25) == 100.25
    assert dwell_rest_from(motion, None, 100.0, None, 100.25) == 100.25
    step = run.advance(100.25, rest_from=rest)
    assert step.kind == StepKind.DWELL and step.seconds == dwell
    assert not run.dwell_over(100.2 + dwell - 1e-6) and run.dwell_over(100.2 + dwell)
    assert dwell_rest_from(step, None, 0.0, 100.2 + dwell, 100.3 + dwell) == 100.2 + dwell
    # The motion after the dwell sent early (stamped for the dwell's end):
    # a stop while it waits stops the program at the dwell's line.
    assert run.next_step.kind == StepKind.MOTION
    assert run.motion_after_dwells() == (run.next_step, dwell)
    run.prestarted = True
    assert run.moving
    assert run.stopped() == step.line and not run.moving and run.stop_reason == ''
    # A stop that ik_node made (the rest of a motion could not be timed) says why.
    assert run.stopped('timing failed') == step.line and run.stop_reason == 'timing failed'
