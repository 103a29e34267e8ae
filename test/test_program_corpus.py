"""Every corpus program end to end on the simulated 3-axis machine (issue 12's acceptance).

One node set (orthoglide with the Z slide, ideal drives, ``optional_stop``
on) runs each file of ``examples/programs/`` from its first line to its
M2 / M30 over DDS, resuming every pause (M0, M1, tool change) after
``HOLD`` s.  The whole program runs at feed override 1, so the corpus
takes some 12 minutes: the test is marked slow (``PKM_SLOW_TESTS=1``); CI
runs the dwell timing, a corpus file from a line and the refusals in
``test_program_node.py``.

Audited from the recorded ``joint_commands`` with the closed-form direct
kinematics written here:

* the programmed path: the interpreter's points (checked block by block in
  ``test_program.py``) whose feeds and rapids this file reads again from the
  text (its own modal F and G0/G1/G2/G3); every command sample within the
  blend and chord tolerances of it;
* every cutting block at no more than its F, and a long one at it (the
  verdicts report no joint-limited slow-down for the corpus, which the
  test checks from guard_status); every rapid at no more than
  ``rapid_rate`` and a long one at it;
* every Z target of a pure Z move reached;
* every G4 dwell a rest of its P between two motions within two control
  cycles (from the stamps), counted from the resume when a pause comes
  before it, at least P when a pause follows it;
* every M0 / M1 / M6 a pause at the text's line, nothing moving until the
  resume; the program done at the line of its M2 / M30, at the last point.
"""

from __future__ import annotations

import hashlib
import math
import os
import re
import time
from pathlib import Path

import numpy as np
import pytest

from pkm_control.program import interpret
from pkm_control.tools.testing import wait_for

rclpy = pytest.importorskip('rclpy')
from rclpy.qos import QoSProfile, ReliabilityPolicy  # noqa: E402
from std_msgs.msg import String  # noqa: E402
from std_srvs.srv import Trigger  # noqa: E402

from pkm_control.contract import ProgramKey, Service, Topic  # noqa: E402
from pkm_control.tools.testing.plugin import NodeSetFactory  # noqa: E402
from pkm_control.tools.testing.recorders import (  # noqa: E402
    RECORDING_DEPTH, STAMP_ORIGIN_SEC, StatusRecording, ros_stamp_now)
# The test's own closed-form direct kinematics, one copy for both program tests.
from test_program_node import _dk  # noqa: E402

REPO = Path(__file__).resolve().parent.parent
CORPUS = sorted((REPO / 'examples' / 'programs').iterdir())
RAPID = 0.15      # m/s, the rapid_rate set here
HOLD = 0.3        # s the test waits at each pause before resuming
TIMEOUT = 60.0    # s per wait beyond a program's planned duration
BLEND = 2e-5      # m, blend_tolerance of config/common.yaml (the corpus' G64 P are smaller)
CHORD = 1e-6      # m, chord_tolerance of config/common.yaml
PATH_TOL = BLEND + CHORD + 1e-6  # m: a command sample this close to the programmed path
AT = 1e-9         # m: a command this close to a point is at it
MOVING = 1e-6     # m/s: a sample pair slower than this is at rest
LONG_CUT = 5e-3   # m: a cutting block this long reaches its F (0.5 mm to reach 2400 mm/min)
LONG_RAPID = 3e-2  # m: a rapid this long reaches rapid_rate
AFTER_DONE = 0.1  # s recorded after the program's done
UNRECORDED = 0.1  # a block whose time the recording misses more of than this is not judged
RECORDING_QOS = QoSProfile(depth=RECORDING_DEPTH, reliability=ReliabilityPolicy.RELIABLE)
slow = pytest.mark.skipif(not os.environ.get('PKM_SLOW_TESTS'),
                          reason='slow (12 min); set PKM_SLOW_TESTS=1 to run it')


def _code(line: str) -> str:
    """A line without its comments, upper case."""
    return re.sub(r'\([^)]*\)', '', line).split(';')[0].upper()


def _text_modes(text):
    """Per file line (1-based): (modal F in mm/min, modal motion word) as the text sets them."""
    feed, motion, modes = math.nan, None, {}
    for k, line in enumerate(text.splitlines(), 1):
        code = _code(line)
        f = re.search(r'F\s*([\d.]+)', code)
        if f:
            feed = float(f.group(1))
        for g in re.findall(r'G0*([0-3])(?![\d.])', code):
            motion = int(g)
        modes[k] = (feed, motion)
    return modes


def _events(text):
    """[(line, kind, value)] of G4 / M0 / M1 / M6 / M2 / M30 in the text."""
    found = []
    for k, line in enumerate(text.splitlines(), 1):
        code = _code(line)
        p = re.search(r'G0*4\b.*?P\s*([\d.]+)', code)
        if p:
            found.append((k, 'dwell', float(p.group(1))))
        for m in re.findall(r'M0*(\d+)(?![\d.])', code):
            m = int(m)
            if m in (0, 1, 6):
                found.append((k, 'pause', m))
            elif m in (2, 30):
                found.append((k, 'end', m))
    return found


def _runs(mask):
    """[(first, last)] index ranges where ``mask`` is True."""
    edges = np.flatnonzero(np.diff(np.concatenate([[0], mask.astype(int), [0]])))
    return list(zip(edges[::2], edges[1::2] - 1))


class RawCommands:
    """``joint_commands`` recorded as serialised messages, read as arrays when asked."""

    def __init__(self, client, joint_names):
        from sensor_msgs.msg import JointState
        self.type, self.names, self.entries = JointState, tuple(joint_names), []
        client.node.create_subscription(JointState, Topic.JOINT_COMMANDS, self.entries.append,
                                        RECORDING_QOS, raw=True)

    def __len__(self):
        return len(self.entries)

    def samples(self, start=0):
        """(stamps less STAMP_ORIGIN_SEC s, positions (N, joints)) from ``start`` on."""
        from rclpy.serialization import deserialize_message
        stamps, positions = [], []
        for data in self.entries[start:]:
            msg = deserialize_message(data, self.type)
            order = [list(msg.name).index(name) for name in self.names]
            stamps.append(msg.header.stamp.sec - STAMP_ORIGIN_SEC
                          + 1e-9 * msg.header.stamp.nanosec)
            positions.append([msg.position[i] for i in order])
        return np.array(stamps), np.array(positions).reshape(-1, len(self.names))

    def caught_up(self, stamp):
        return bool(self.entries) and self.samples(len(self.entries) - 1)[0][-1] >= stamp


@pytest.fixture(scope='module')
def corpus_nodes(request):
    factory = NodeSetFactory(request)
    try:
        # The ideal drives' following error is only their feedback's lag
        # behind a late tick of a loaded host (0.35 s late in a rapid: 55 mm;
        # the default fault is at 10 mm): over 12 minutes, raised out of the
        # way so that a stall does not end the run; the audit is on the
        # commands, not on the feedback (test_trajectory_node covers the fault).
        nodes = factory('orthoglide', drives='ideal', parameters={
            'ik_node': {'rapid_rate': RAPID, 'optional_stop': True},
            'trajectory_node': {'max_following_error': 0.5}})
        # joint_commands only, kept serialised (read after the run): a loaded
        # test process that takes the 500 Hz streams as messages loses samples.
        commands = RawCommands(nodes.client, nodes.joint_names)
        faults = StatusRecording(nodes.client, Topic.TRAJECTORY_STATUS)
        assert wait_for(lambda: len(commands) > 0, TIMEOUT)
        yield nodes, commands, faults, StatusRecording(nodes.client, Topic.PROGRAM_STATUS)
    finally:
        factory.stop_all()


def _run(nodes, trajectory, program, text):
    """Send ``text``, resume every pause after HOLD s; [(line, seen, call, answered)] of them."""
    client = nodes.client
    ident = hashlib.sha256(text.encode('utf-8')).hexdigest()[:16]
    mark = program.mark()
    client.publisher(String, Topic.TOOL_PROGRAM, 10).publish(String(data=text))
    pauses, handled = [], set()
    deadline = None
    while True:
        values = [v for v in program.values(mark)
                  if str(v.get(ProgramKey.PROGRAM_ID)) == ident]
        last = values[-1] if values else {}
        state = last.get(ProgramKey.STATE)
        if state in ('rejected', 'stopped'):
            fault = trajectory.last().get('last_fault')
            pytest.fail(f'{state}: {last}; trajectory_status last_fault {fault}')
        if deadline is None and state in ('running', 'paused', 'dwell'):
            # A loaded host plays late (the follower's clock waits out long stalls).
            deadline = time.monotonic() + 2 * float(last[ProgramKey.DURATION]) + TIMEOUT
        if state == 'done':
            return last, pauses
        if state == 'paused' and last[ProgramKey.STEP] not in handled:
            handled.add(last[ProgramKey.STEP])
            seen = ros_stamp_now(client)
            time.sleep(HOLD)
            call = ros_stamp_now(client)
            assert client.call(Trigger, Service.RESUME_PROGRAM).success
            pauses.append((int(last[ProgramKey.LINE]), seen, call, ros_stamp_now(client)))
        assert time.monotonic() < (deadline or time.monotonic() + TIMEOUT), \
            (last, nodes.output(20))
        time.sleep(0.02)


@slow
@pytest.mark.parametrize('path', CORPUS, ids=lambda p: p.name)
def test_corpus_program_end_to_end(corpus_nodes, path):
    nodes, commands, trajectory, program = corpus_nodes
    machine = nodes.machine
    if trajectory.last().get('state') in ('fault', 'holding'):
        # A fault of the file before (a loaded host's stall): reset, then run this one.
        answer = nodes.reset()
        assert answer.success, answer.message
        assert wait_for(lambda: trajectory.last().get('state') == 'idle', TIMEOUT)
    del commands.entries[:]  # the files before: memory (a file is some 80 000 commands)
    guard_mark = nodes.guard_status.mark()
    text = path.read_text()
    assert 'G20' not in text  # the corpus is in mm: F in mm/min, coordinates in mm
    assert wait_for(lambda: len(commands) > 0, TIMEOUT)
    start = _dk(machine, commands.samples(len(commands) - 1)[1])[-1]
    done, pauses = _run(nodes, trajectory, program, text)
    # Done comes as the last command arrives at rest: the recording runs on
    # for AFTER_DONE, so that its end shows the rest (checked below).
    now = ros_stamp_now(nodes.client) + AFTER_DONE
    assert wait_for(lambda: commands.caught_up(now), TIMEOUT)
    verdicts = [v for v in nodes.guard_status.values(guard_mark)
                if v.get('request') == 'tool_program']
    assert verdicts and verdicts[-1]['verdict'] == 'accepted'
    assert not verdicts[-1]['feed_limited']  # no joint-limited slow-down to allow for

    stamps, joints = commands.samples()
    p = _dk(machine, joints)
    period = float(np.median(np.diff(stamps)))
    # Pairs of consecutive cycles only: a loaded test process may lose
    # samples (counted in the message), and a pair across a gap cuts corners.
    whole = np.diff(stamps) < 1.5 * period
    lost = float(np.diff(stamps)[~whole].sum() / (stamps[-1] - stamps[0]))
    step = np.diff(p, axis=0)
    speed = np.linalg.norm(step, axis=1) / np.diff(stamps)
    mid = 0.5 * (p[1:] + p[:-1])
    moving = (speed > MOVING) & whole
    direction = step / np.maximum(np.linalg.norm(step, axis=1), 1e-300)[:, None]

    # The programmed path: the interpreter's points, the unknown start filled here.
    prog = interpret(text, path.name)
    points = np.where(np.isnan(prog.points), start, prog.points)
    modes = _text_modes(text)
    n = len(prog)
    feeds = np.empty(n)
    for k in range(n):
        feed, motion = modes[int(prog.line[k])]
        assert bool(prog.rapid[k]) == (motion == 0), (k, prog.line[k])
        feeds[k] = RAPID if motion == 0 else feed / 60000.0
        if motion != 0:
            assert prog.feed[k] == pytest.approx(feeds[k], rel=1e-12)

    # Each sample against each segment: distance, inside, along it.
    nearest = np.full(len(mid), np.inf)
    off = np.full(len(p), np.inf)  # every sample's distance to the path
    allowed = np.zeros(len(mid))
    peak = {}
    for k in range(n):
        a, b = points[k], points[k + 1]
        ab = b - a
        length = float(np.linalg.norm(ab))
        if length < AT:
            continue
        f = (mid - a) @ ab / length ** 2
        dist = np.linalg.norm(mid - (a + np.clip(f, 0, 1)[:, None] * ab), axis=1)
        nearest = np.minimum(nearest, dist)
        g = np.clip((p - a) @ ab / length ** 2, 0, 1)
        off = np.minimum(off, np.linalg.norm(p - (a + g[:, None] * ab), axis=1))
        on = (dist <= PATH_TOL) & (f > 0) & (f < 1) & moving & (direction @ (ab / length) > 0.99)
        allowed[on] = np.maximum(allowed[on], feeds[k])
        line = int(prog.line[k])
        total, top, rapid, times = peak.get(line, (0.0, 0.0, bool(prog.rapid[k]), []))
        times.extend(stamps[:-1][on].tolist())
        peak[line] = (total + length, max(top, float(speed[on].max(initial=0.0))), rapid, times)
    if os.environ.get('PKM_CORPUS_DUMP'):
        np.savez(f'/tmp/corpus_{path.stem}.npz', stamps=stamps, p=p, points=points,
                 line=prog.line, feeds=feeds)
    worst = int(np.argmax(off))
    assert off.max() <= PATH_TOL and nearest[moving].max() <= PATH_TOL, (
        'a command sample off the programmed path', off[worst], p[worst],
        stamps[worst] - stamps[0], f'{100 * lost:.0f} % of the time not recorded')
    # Samples on no segment (along it) are in the corner blends: the larger
    # feed of the two segments at the corner bounds them.
    corner = moving & (allowed == 0)
    for i in np.flatnonzero(corner):
        d = np.linalg.norm(points[:-1] - mid[i], axis=1)
        k = int(np.argmin(d))
        allowed[i] = max(feeds[max(k - 1, 0)], feeds[k])
    assert (speed[moving] <= 1.01 * allowed[moving]).all(), \
        float((speed[moving] / allowed[moving]).max())
    checked = unknown = 0
    for line, (length, top, rapid, times) in peak.items():
        feed = RAPID if rapid else modes[line][0] / 60000.0
        if length < (LONG_RAPID if rapid else LONG_CUT):
            continue
        # Its peak is judged where the recording holds the block (a gap over
        # UNRECORDED of its time may be where it runs at F).  Not by its
        # samples on a segment: an arc's samples in the blends of its chords
        # are on none.
        first, last = min(times, default=0.0), max(times, default=0.0)
        inside = (stamps[:-1] >= first) & (stamps[1:] <= last)
        missed = float(np.diff(stamps)[inside & ~whole].sum())
        if not times or missed > UNRECORDED * (last - first):
            unknown += 1
            continue
        checked += 1
        assert top >= 0.97 * feed, (line, top, feed)
    print(f'{path.name}: {checked} long blocks at their F, {unknown} not judged (samples '
          f'lost); {100 * lost:.0f} % of the time not recorded')

    # Z targets of the pure Z moves reached.
    for k in range(n):
        a, b = points[k], points[k + 1]
        if np.hypot(*(b[:2] - a[:2])) < AT and abs(b[2] - a[2]) > AT:
            near = np.linalg.norm(p - b, axis=1)
            i = int(np.argmin(near))
            # Exact where the cycles next to the closest sample are recorded;
            # across lost samples, wider by what a rapid covers in the gap.
            gap = stamps[min(i + 1, len(p) - 1)] - stamps[max(i - 1, 0)] - 2 * period
            assert near[i] <= PATH_TOL + RAPID * gap, (prog.line[k], b, near[i], gap)

    events = _events(text)
    # The pauses: the text's M0 / M1 / M6 lines (the restored ones none: line 1 on).
    assert [line for line, *_ in pauses] == [k for k, kind, _ in events if kind == 'pause']
    for line, seen, call, _ in pauses:
        held = (stamps >= seen) & (stamps <= call)
        assert held.sum() >= 2 and np.ptp(p[held], axis=0).max() <= AT, (line, held.sum())
    motion_lines = set(int(x) for x in prog.line)
    pause_lines = [k for k, kind, _ in events if kind == 'pause']
    for k, kind, value in events:
        if kind != 'dwell':
            continue
        before = np.flatnonzero(prog.line < k)
        vertex = points[before[-1] + 1] if len(before) else points[0]
        at = np.linalg.norm(p - vertex, axis=1) <= AT
        first, last = max(_runs(at), key=lambda r: r[1] - r[0])
        rest = stamps[last] - stamps[first]
        # The rest ends between the recorded samples around it: exact when
        # they are the cycles next to it, wider across lost samples.
        wide = (stamps[min(last + 1, len(p) - 1)] - stamps[max(first - 1, 0)]) - 2 * period
        # What comes before and after the dwell in the text: a motion or a pause.
        prior = max([m for m in motion_lines | set(pause_lines) if m < k], default=0)
        later = min([m for m in motion_lines | set(pause_lines) if m > k], default=0)
        if later in pause_lines or not later:
            assert wide >= value - 2 * period, (k, rest, wide, value)
        elif prior in pause_lines:
            # After a pause: the dwell counts from the resume (answered in between).
            _, _, call, answered = next(q for q in pauses if q[0] == prior)
            ends = stamps[min(last + 1, len(p) - 1)] - period
            assert call + value - 2 * period <= ends and stamps[last] <= \
                answered + value + 2 * period, (k, stamps[last] - call, value)
        else:
            # Between two motions: a rest of P from the stamps.
            assert rest - 2 * period <= value <= wide + 2 * period, (k, rest, wide, value)
        print(f'{path.name}: G4 P{value:g} at line {k}: rest {rest:.4f} s (up to {wide:.4f} s '
              f'across lost samples; {100 * lost:.0f} % of the time not recorded)')
    # The end at the M2 / M30, at the last programmed point, at rest.
    end = next(k for k, kind, _ in events if kind == 'end')
    assert done[ProgramKey.LINE] == end
    np.testing.assert_allclose(p[-1], points[-1], atol=1e-6)
    assert speed[-20:].max() <= MOVING
    # Last: whether the recording held enough of the long blocks to judge them.
    assert checked >= 3 * unknown, 'the recording lost too much to judge the feeds'
