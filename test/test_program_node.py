"""A part program end to end on the simulated 3-axis machine (tool_program, program_status).

One node set (orthoglide with the Z slide, ideal drives): a program with a
refused word is refused with its line and word and nothing moves; then
the corpus file ``linuxcnc_sample.ngc`` runs from a line (the modal state
of the lines before restored: tool, spindle, coolant, arc-centre mode) to
its end, resumed through ``ik_node/resume_program`` at the tool change and
the M0.  Everything is audited from the recorded ``joint_commands`` with
the closed-form direct kinematics written here: the arc after the start
line at its F on the circle the restored G91.1 gives, the rapid at the rapid
rate, the z rests at the programmed depths, the dwell as long as
programmed, the M0 holding until resumed, the end at the M2's position.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import re
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from pkm_control.tools.testing import wait_for

rclpy = pytest.importorskip('rclpy')
from std_msgs.msg import String  # noqa: E402
from std_srvs.srv import Trigger  # noqa: E402

from pkm_control.contract import ProgramKey, Service, Topic  # noqa: E402
from pkm_control.tools.testing.recorders import StatusRecording, ros_stamp_now  # noqa: E402

REPO = Path(__file__).resolve().parent.parent
SAMPLE = REPO / 'examples' / 'programs' / 'linuxcnc_sample.ngc'
RAPID = 0.15      # m/s, the rapid_rate set here
TIMEOUT = 60.0    # s per wait, generous: the machine is shared
HOLD = 1.0        # s the test waits at the M0 before resuming
REST = 1e-7       # m: joint_commands this close count as one position (at rest)


def _dk(machine, joints):
    """Tool points (x, y, z) in {w} of joints (N, 3): circle intersection, {b} -> {w}, z = z."""
    g, area = machine.geometry, machine.work_area
    c = joints[:, :1] * [math.cos(g.alpha1), math.sin(g.alpha1)]
    d = [g.base_length, 0.0] + joints[:, 1:2] * [math.cos(g.alpha2), math.sin(g.alpha2)]
    cd = d - c
    dist = np.linalg.norm(cd, axis=1)
    height = np.sqrt(g.strut_length ** 2 - dist ** 2 / 4)
    normal = np.column_stack([-cd[:, 1], cd[:, 0]]) / dist[:, None]
    p_b = (c + d) / 2 + g.assembly_mode * height[:, None] * normal
    ca, sa = math.cos(area.angle), math.sin(area.angle)
    rot = np.array([[ca, -sa], [sa, ca]])
    origin = np.array(area.center) - rot @ [area.width / 2, area.height / 2]
    return np.column_stack([(p_b - origin) @ rot, joints[:, 2]])


def _line_of(text, pattern):
    return next(k + 1 for k, line in enumerate(text.splitlines()) if re.search(pattern, line))


def _rests(stamps, points):
    """[(start s, end s, point)] of the runs of equal commands (at rest)."""
    still = np.linalg.norm(np.diff(points, axis=0), axis=1) <= REST
    runs, k = [], 0
    while k < len(still):
        if still[k]:
            j = k
            while j < len(still) and still[j]:
                j += 1
            runs.append((stamps[k], stamps[j], points[k]))
            k = j
        k += 1
    return runs


def _within_cycles(stamps, first, last, seconds, period):
    """The rest recorded at samples first..last lasts ``seconds`` within two cycles.

    Exact when the samples next to it are the cycles next to it; a loaded
    test process may lose samples, then the rest is known between the two.
    """
    rest = stamps[last] - stamps[first]
    wide = stamps[min(last + 1, len(stamps) - 1)] - stamps[max(first - 1, 0)] - 2 * period
    assert rest - 2 * period <= seconds <= wide + 2 * period, (rest, wide, seconds)


def test_a_program_runs_from_a_line_through_its_pauses_to_its_end(pkm_nodes):
    nodes = pkm_nodes('orthoglide', drives='ideal', parameters={'ik_node': {
        'rapid_rate': RAPID}})
    client = nodes.client
    machine = nodes.machine
    recording = nodes.record()
    program = StatusRecording(client, Topic.PROGRAM_STATUS)
    publish = client.publisher(String, Topic.TOOL_PROGRAM, 10)
    text = SAMPLE.read_text()
    start_line = _line_of(text, r'^G1 Z-4 F150')

    def status_after(mark, predicate, what, text_of=None):
        # program_status repeats the last state every second: one of this
        # text's (its SHA-256, computed here), when a text is given.
        ident = (None if text_of is None else
                 hashlib.sha256(text_of.encode('utf-8')).hexdigest()[:16])
        found = []

        def seen():
            found[:] = [v for v in program.values(mark) if predicate(v)
                        and (ident is None or str(v.get(ProgramKey.PROGRAM_ID)) == ident)]
            return bool(found)
        assert wait_for(seen, TIMEOUT), (what, program.values(mark)[-3:],
                                         recording.trajectory_status.last().get('last_fault'))
        return found[0]

    def at_rest(begin):
        # The recording may lag the status on a loaded machine: everything
        # stamped until now in, the last commands standing still.
        recording.wait_caught_up(ros_stamp_now(client), TIMEOUT)

        def still():
            positions = recording.joint_commands.samples(begin).positions
            return len(positions) > 50 and np.ptp(positions[-50:], axis=0).max() <= REST
        assert wait_for(still, TIMEOUT)

    # A refused word: its line and the word, nothing published.
    mark, setpoints = program.mark(), recording.joint_commands.mark()
    publish.publish(String(data='G21 G90\nG0 X200 Y200\nG18 G2 X300 Y200 R50\nM30\n'))
    refused = status_after(mark, lambda v: v.get(ProgramKey.STATE) == 'rejected', 'refusal')
    assert refused[ProgramKey.LINE] == 3 and refused[ProgramKey.CODE] == 'PLANE'
    verdicts = [v for v in recording.guard_status.values() if v.get('request') == 'tool_program']
    assert verdicts and verdicts[-1]['verdict'] == 'rejected'
    assert 'tool_program:3:' in program.messages(mark)[-1].message
    assert '[G18]' in program.messages(mark)[-1].message
    before = recording.joint_commands.samples(setpoints).positions
    assert np.ptp(before, axis=0).max() <= REST

    # Two dwells in a row between two motions: one rest of their sum, timed
    # from the follower's end stamp (within two control cycles).
    mark, begin_dwell = program.mark(), recording.joint_commands.mark()
    publish.publish(String(data='G21 G90\nG0 X500 Y500 Z0\nG1 X505 F600\nG4 P0.3\nG4 P0.2\n'
                                'G1 X500\nM30\n'))
    status_after(mark, lambda v: v.get(ProgramKey.STATE) == 'done', 'dwells done')
    at_rest(begin_dwell)
    samples = recording.joint_commands.samples(begin_dwell)
    period = float(np.median(np.diff(samples.stamps)))
    at = np.linalg.norm(_dk(machine, samples.positions) - [0.505, 0.5, 0.0], axis=1) <= 1e-9
    edges = np.flatnonzero(np.diff(np.concatenate([[0], at.astype(int), [0]])))
    assert len(edges) == 2  # one visit
    _within_cycles(samples.stamps, edges[0], edges[1] - 1, 0.5, period)

    # Stopped mid-cut, reset, resumed: re-planned from the line where it stopped.
    mark, begin_stop = program.mark(), recording.joint_commands.mark()
    far = 0.56
    publish.publish(String(data=f'G21 G90\nG0 X500 Y500 Z0\nG1 X{far * 1e3:g} F900\n'
                                'G1 X500\nM30\n'))
    status_after(mark, lambda v: v.get(ProgramKey.STATE) == 'running'
                 and v.get(ProgramKey.LINE) == 3, 'running line 3')
    time.sleep(0.5)
    assert nodes.stop_motion().success
    stopped = status_after(mark, lambda v: v.get(ProgramKey.STATE) == 'stopped', 'stopped')
    assert stopped[ProgramKey.LINE] == 3
    assert wait_for(lambda: recording.trajectory_status.last().get('state') == 'holding',
                    TIMEOUT)
    assert nodes.reset().success
    assert wait_for(lambda: recording.trajectory_status.last().get('state') == 'idle', TIMEOUT)
    assert client.call(Trigger, Service.RESUME_PROGRAM).success
    status_after(mark, lambda v: v.get(ProgramKey.STATE) == 'done', 'done after the resume')
    at_rest(begin_stop)
    resumed = _dk(machine, recording.joint_commands.samples(begin_stop).positions)
    assert resumed[:, 0].max() == pytest.approx(far, abs=1e-6)  # the stopped line, run again
    np.testing.assert_allclose(resumed[-1], [0.5, 0.5, 0.0], atol=1e-6)

    # The corpus file from a line through pkm-send (tool_program, program_start_line
    # set by --start-line): the restored tool change pauses first.
    begin = recording.joint_commands.mark()
    mark = program.mark()
    sender = subprocess.Popen(
        [sys.executable, '-m', 'pkm_control.tools.send', str(SAMPLE), '--start-line',
         str(start_line), '--no-optional-stop', '--json', '--quiet'], stdout=subprocess.PIPE,
        stderr=subprocess.PIPE, text=True, cwd=REPO, env=dict(
            os.environ, PYTHONUNBUFFERED='1',
            PYTHONPATH=str(REPO) + os.pathsep + os.environ.get('PYTHONPATH', '')))
    try:
        paused = status_after(mark, lambda v: v.get(ProgramKey.STATE) == 'paused',
                              'tool change', text)
        assert paused[ProgramKey.TOOL] == int(re.search(r'\bT(\d+) M6', text).group(1))
        assert 'tool change' in paused[ProgramKey.PAUSE_REASON]
        assert paused[ProgramKey.START_LINE] == start_line
        assert client.call(Trigger, Service.RESUME_PROGRAM).success
        running = status_after(mark, lambda v: v.get(ProgramKey.STATE) == 'running',
                               'running', text)
        spindle = float(re.search(r'\bS(\d+) M3', text).group(1))
        assert (running[ProgramKey.SPINDLE], running[ProgramKey.COOLANT]) == (spindle, 1)
        m0 = _line_of(text, r'^M0')
        held = status_after(mark, lambda v: v.get(ProgramKey.STATE) == 'paused'
                            and v.get(ProgramKey.LINE) == m0, 'M0', text)
        assert 'M0' in held[ProgramKey.PAUSE_REASON]
        time.sleep(HOLD)
        assert client.call(Trigger, Service.RESUME_PROGRAM).success
        out, err = sender.communicate(timeout=TIMEOUT)
    finally:
        if sender.poll() is None:
            sender.kill()
            sender.communicate()
    assert sender.returncode == 0, err
    result = json.loads(out)
    done = status_after(mark, lambda v: v.get(ProgramKey.STATE) == 'done', 'done', text)
    assert done[ProgramKey.LINE] == _line_of(text, r'^M2')
    lines_seen = {v.get(ProgramKey.LINE) for v in program.values(mark)
                  if v.get(ProgramKey.STATE) == 'running'}
    arc_line = start_line + 1
    assert arc_line in lines_seen
    # The sender's summary: the feeds after the start line, the Z moves, both pauses.
    summary = result['summary']
    assert set(summary['feed_times']) == {'rapid', 'F150', 'F800'}
    assert summary['pauses'] == 2 and summary['pause_time'] >= HOLD
    z_words = [k for k in range(start_line, len(text.splitlines()) + 1)
               if re.fullmatch(r'G[01] Z-?[\d.]+( F\d+)?', text.splitlines()[k - 1].split('(')[0]
                               .strip())]
    assert summary['z_moves'] == len(z_words)
    at_rest(begin)

    samples = recording.joint_commands.samples(begin)
    stamps, p = samples.stamps, _dk(machine, samples.positions)
    speed = np.linalg.norm(np.diff(p, axis=0), axis=1) / np.diff(stamps)
    mid = 0.5 * (p[1:] + p[:-1])
    # The arc after the start line (G3 ... I J with the restored G91.1):
    # on the circle about its start + (I, J), at its F.
    x0, y0, i, j = (float(v) * 1e-3 for v in re.search(
        r'X([\d.]+) Y([\d.]+) I(-?[\d.]+) J(-?[\d.]+)', text.splitlines()[arc_line - 1]).groups())
    depth = float(re.search(r'Z(-?[\d.]+)', text.splitlines()[start_line - 1]).group(1)) * 1e-3
    feed = float(re.search(r'F(\d+)', text.splitlines()[arc_line - 1]).group(1)) / 60000
    radius = math.hypot(i, j)
    on_arc = (np.abs(np.hypot(mid[:, 0] - (x0 + i), mid[:, 1] - (y0 + j)) - radius) < 5e-5) \
        & (np.abs(mid[:, 2] - depth) < 1e-6) & (speed > 1e-4)
    assert on_arc.sum() > 100
    assert speed[on_arc].max() <= feed * 1.01
    assert np.median(speed[on_arc]) >= 0.97 * feed
    # The rapid to X200 Y200 at the clearance height: at the rapid rate.
    clear = float(re.search(r'G0 Z(-?[\d.]+)', text.splitlines()[m0 - 2]).group(1)) * 1e-3
    rapid = (np.abs(mid[:, 2] - clear) < 1e-6) & (speed > 1e-4)
    assert rapid.sum() > 50
    assert 0.97 * RAPID <= speed[rapid].max() <= RAPID * 1.01
    rests = _rests(stamps, p)
    # The dwell at the arc's end, at depth, between two motions (the M1 is
    # off): as long as programmed within two control cycles, from the stamps
    # of the commands exactly at the arc's end.
    dwell = float(re.search(r'G4 P([\d.]+)', text).group(1))
    period = float(np.median(np.diff(stamps)))
    at = np.linalg.norm(p - [x0, y0, depth], axis=1) <= 1e-9
    edges = np.flatnonzero(np.diff(np.concatenate([[0], at.astype(int), [0]])))
    first, end = max(zip(edges[::2], edges[1::2]), key=lambda r: r[1] - r[0])
    _within_cycles(stamps, first, end - 1, dwell, period)
    # The M0 at the clearance height held until resumed.
    at_clear = [b - a for a, b, q in rests if abs(q[2] - clear) < 1e-6
                and math.dist(q[:2], (x0, y0)) < 1e-5]
    assert at_clear and max(at_clear) >= HOLD
    # The end: where the block before M2 goes, nothing after.
    end = re.search(r'G0 X([\d.]+) Y([\d.]+)', text.splitlines()[m0]).groups()
    np.testing.assert_allclose(p[-1], [float(end[0]) * 1e-3, float(end[1]) * 1e-3, clear],
                               atol=1e-6)
    assert speed[-20:].max() <= 1e-9


# Two motions of 75 blended chords each (a half circle of radius 50 mm at
# F6000, with their plunges and retracts), a dwell between them; ik_node's
# stretch_pieces lowered so that each is timed in some six stretches ahead of
# it (the verdict holds only the first of them).
STRETCH_PIECES = 24
CHORDS = 75
FEED = 0.1  # m/s (F6000)


def _half_circle(start_angle):
    angles = start_angle + np.linspace(0.0, math.pi, CHORDS + 1)[1:]
    return [f'G1 X{500 + 50 * math.cos(a):.4f} Y{500 + 50 * math.sin(a):.4f}' for a in angles]


def test_a_program_timed_in_stretches_ahead_of_its_motions_runs_to_its_end(pkm_nodes):
    nodes = pkm_nodes('orthoglide', drives='ideal', parameters={'ik_node': {
        'rapid_rate': RAPID, 'stretch_pieces': STRETCH_PIECES}})
    client = nodes.client
    recording = nodes.record()
    program = StatusRecording(client, Topic.PROGRAM_STATUS)
    publish = client.publisher(String, Topic.TOOL_PROGRAM, 10)
    lines = (['G21 G90 G64 P0.02', 'G0 X550 Y500 Z0.5', 'G1 Z-0.5 F300', 'F6000']
             + _half_circle(0.0) + ['G0 Z0.5', 'G4 P0.3', 'G1 Z-0.5 F300', 'F6000']
             + _half_circle(math.pi) + ['G0 Z0.5', 'M30'])
    text = '\n'.join(lines) + '\n'
    last_cut = [k + 1 for k, line in enumerate(lines) if line.startswith('G1 X')]
    first_end, second_end = last_cut[CHORDS - 1], last_cut[-1]
    mark, begin = program.mark(), recording.joint_commands.mark()
    time.sleep(0.3)
    publish.publish(String(data=text))
    assert wait_for(lambda: any(v.get(ProgramKey.STATE) == 'done'
                                for v in program.values(mark)), TIMEOUT), \
        program.values(mark)[-3:]
    done = next(v for v in program.values(mark) if v.get(ProgramKey.STATE) == 'done')
    verdict = [m for m in recording.guard_status.messages()
               if any(kv.key == 'request' and kv.value == 'tool_program' for kv in m.values)][-1]
    assert 'timed in stretches ahead of them' in verdict.message, verdict.message
    # The line shown follows both motions past their first chunk, to their last cut.
    running = [v[ProgramKey.LINE] for v in program.values(mark)
               if v.get(ProgramKey.STATE) == 'running']
    assert max(v for v in running if v <= first_end) >= first_end - 3, running
    assert max(running) >= second_end - 3, running
    # The per-feed times hold every chunk: at least the cuts' length at F,
    # at most half as long again (their speed changes at the plunges).
    cut_length = 2 * CHORDS * 2 * 0.05 * math.sin(math.pi / (2 * CHORDS))
    feed_times = dict(item.split('=') for item in done[ProgramKey.FEED_TIMES].split())
    assert cut_length / FEED <= float(feed_times['F6000']) <= 1.5 * cut_length / FEED, feed_times
    # The machine went all the way: at rest above the end of the second cut.
    recording.wait_caught_up(ros_stamp_now(client), TIMEOUT)
    end = _dk(nodes.machine, recording.joint_commands.samples(begin).positions[-1:])[0]
    np.testing.assert_allclose(end, [0.55, 0.5, 0.0005], atol=1e-6)
