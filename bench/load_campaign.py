"""Load campaign: programs back to back, targets at 1 kHz, two machines at once, memory.

Three parts, each on node sets of the test plugin's
:class:`~pkm_control.tools.testing.NodeSet` (simulated axes):

1. ``--programs`` part programs back to back (examples/programs/, in turn)
   on ``tool_program``, their pauses (M0, M1, tool changes) resumed at
   once through ``ik_node/resume_program``: each must end ``done``.
2. ``tool_target`` messages at ``--rate`` Hz for ``--seconds`` s (points
   in the work area, on a reliable depth-1000 publisher): every one sent
   must be answered on ``guard_status`` (BUSY counts as answered).  The
   count of requests ik_node took is its ``sequence`` (one per request).
3. Two machines in two namespaces (orthoglide in ``cell1``, biglide1 in
   ``cell2``) each running the square at once: each namespaced topic has
   its own cell's node as its only publisher, nothing is published under
   the root namespace, each status names its own architecture, each
   ``tool_state`` its own frame, and each cell's measured tool point
   (direct kinematics of its joint_states) stays on its own square.

The resident memory (VmRSS) of every node is read when each set is ready
and when its part ends.  Several parts run each in a process of its own
(this script with ``--part``), so that one part's recordings do not slow
the next part's readers.

    .venv/bin/python bench/load_campaign.py [--programs 10] [--seconds 60] [--rate 1000]

Prints the figures; exits 1 if a part fails.  Takes several minutes; not
part of the test suite.
"""

import argparse
import glob
import hashlib
import itertools
import os
import subprocess
import sys
import threading
import time

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, REPO)
if not os.environ.get('ROS_DOMAIN_ID'):  # one no other run on the host holds
    from pkm_control.tools.testing.plugin import claim_ros_domain  # noqa: E402
    os.environ['ROS_DOMAIN_ID'] = str(claim_ros_domain(101, 200))

from pkm_control.tools.testing.plugin import isolate_ros_environment  # noqa: E402

isolate_ros_environment()

import numpy as np  # noqa: E402

from pkm_control.contract import GuardKey, ProgramKey, Topic, TrajectoryKey  # noqa: E402
from pkm_control.tools.send import status_values  # noqa: E402
from pkm_control.tools.testing import NodeSet, contour_error, wait_for  # noqa: E402

PROGRAMS = sorted(glob.glob(os.path.join(REPO, 'examples', 'programs', '*')))
SQUARE = os.path.join(REPO, 'examples', 'square.csv')
CONTOUR_BOUND = 1e-3   # m: the measured tool point from its square (test_end_to_end's bound)
PROGRAM_TIMEOUT = 300.0  # s per program
_RUNS = itertools.count(1)


def rss_mb(pid: int) -> float:
    """Resident memory of process ``pid`` (MB), from /proc/<pid>/status."""
    with open(f'/proc/{pid}/status') as handle:
        for line in handle:
            if line.startswith('VmRSS:'):
                return int(line.split()[1]) / 1024.0
    return float('nan')


def memory(cell) -> dict:
    return {name: rss_mb(pid) for name, pid in cell.pids.items()}


def print_memory(label, start, end):
    for name in start:
        print(f'  memory {label} {name:16s} {start[name]:7.1f} MB at start, '
              f'{end[name]:7.1f} MB at end ({end[name] - start[name]:+.1f} MB)')


def run_program(cell, path) -> tuple:
    """Run one part program to its end; (state, seconds, pauses resumed, why it stopped)."""
    from diagnostic_msgs.msg import DiagnosticStatus
    from std_msgs.msg import String
    from std_srvs.srv import Trigger

    from pkm_control.contract import Service
    from pkm_control.ros.common import STATUS_QOS
    with open(path) as handle:
        # Its own program_id: the same file again is not matched to the run before.
        text = f'(load campaign run {next(_RUNS)})\n' + handle.read()
    program_id = hashlib.sha256(text.encode()).hexdigest()[:16]
    statuses = cell.client.recorder(DiagnosticStatus, Topic.PROGRAM_STATUS, STATUS_QOS)
    publisher = cell.client.publisher(String, Topic.TOOL_PROGRAM)
    began = time.monotonic()
    publisher.publish(String(data=text))
    resumed, state, why = 0, None, ''
    last_pause = None
    try:
        while time.monotonic() - began < PROGRAM_TIMEOUT:
            time.sleep(0.05)
            mine = [status_values(m) for m in list(statuses)]
            mine = [v for v in mine if v.get(ProgramKey.PROGRAM_ID) == program_id]
            if not mine:
                continue
            state = mine[-1].get(ProgramKey.STATE)
            if state in ('done', 'rejected', 'stopped'):
                if state != 'done':
                    fault = cell.trajectory_status.last().get(TrajectoryKey.LAST_FAULT, '')
                    why = f'{mine[-1].get(ProgramKey.PAUSE_REASON, "")} {fault}'.strip()
                break
            if state == 'paused' and last_pause != len(mine):
                last_pause = len(mine)
                answer = cell.client.call(Trigger, Service.RESUME_PROGRAM)
                resumed += bool(answer.success)
    finally:
        cell.client.node.destroy_publisher(publisher)
    return state, time.monotonic() - began, resumed, why


def part_programs(args) -> bool:
    print(f'1. {args.programs} part programs back to back (orthoglide)', flush=True)
    cell = NodeSet('orthoglide').start()
    ok = True
    try:
        cell.wait_ready()
        start = memory(cell)
        done = resets = 0
        for k in range(args.programs):
            path = PROGRAMS[k % len(PROGRAMS)]
            if cell.trajectory_status.last().get(TrajectoryKey.STATE) in ('fault', 'holding'):
                # One program's fault is reported with it; the next starts clean.
                resets += bool(cell.reset().success)
                wait_for(lambda: cell.trajectory_status.last().get(TrajectoryKey.STATE)
                         == 'idle', 10.0, 0.05)
            state, seconds, resumed, why = run_program(cell, path)
            done += state == 'done'
            print(f'  {k + 1:2d} {os.path.basename(path):26s} {state} in {seconds:6.1f} s '
                  f'({resumed} pauses resumed){": " + why if why else ""}', flush=True)
        end = memory(cell)
        ok = done == args.programs and not cell.dead()
        print(f'  programs: {args.programs} run, {done} done, {resets} resets after a '
              f'fault; nodes alive: {not cell.dead()}')
        print_memory('programs', start, end)
    finally:
        cell.stop()
    return ok


def part_stream(args) -> bool:
    print(f'2. tool_target at {args.rate:g} Hz for {args.seconds:g} s (orthoglide)', flush=True)
    from diagnostic_msgs.msg import DiagnosticStatus
    from geometry_msgs.msg import PointStamped
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from rclpy.serialization import deserialize_message
    deep = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
    cell = NodeSet('orthoglide').start()
    try:
        cell.wait_ready()
        start = memory(cell)
        # Kept serialised, read after the stream: this process publishes at
        # the stream's rate too, and building each answer's Python message as
        # it comes made this reader, not ik_node, fall past guard_status'
        # history (2000 answers) on a busy host.
        verdicts = []
        cell.client.node.create_subscription(
            DiagnosticStatus, Topic.GUARD_STATUS, verdicts.append,
            QoSProfile(depth=100000, reliability=ReliabilityPolicy.RELIABLE), raw=True)
        publisher = cell.client.publisher(PointStamped, Topic.TOOL_TARGET, deep)
        time.sleep(0.5)  # the transient-local history first
        before = len(verdicts)
        mark = cell.trajectory_status.mark()
        rng = np.random.default_rng(5)
        targets = rng.uniform([0.2, 0.15], [0.5, 0.45], size=(int(args.rate * args.seconds), 2))
        period = 1.0 / args.rate
        sent = 0
        began = time.monotonic()
        # Paced on the monotonic clock: a late publish is caught up, not skipped.
        for k, (x, y) in enumerate(targets):
            delay = began + k * period - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            msg = PointStamped()
            msg.header.frame_id = ''
            msg.point.x, msg.point.y = float(x), float(y)
            publisher.publish(msg)
            sent += 1
        elapsed = time.monotonic() - began

        # Nothing but this stream is requested meanwhile: every answer is one of its own.
        wait_for(lambda: len(verdicts) - before >= sent, 60.0, 0.05)
        answering = time.monotonic() - began
        values = [status_values(deserialize_message(m, DiagnosticStatus))
                  for m in verdicts[before:]]
        values = [v for v in values if v.get(GuardKey.REQUEST) == 'tool_target']
        codes = {}
        for v in values:
            codes[v.get(GuardKey.CODE)] = codes.get(v.get(GuardKey.CODE), 0) + 1
        sequences = [v.get(GuardKey.SEQUENCE) for v in values
                     if isinstance(v.get(GuardKey.SEQUENCE), int)]
        taken = (max(sequences) - min(sequences) + 1) if sequences else 0
        end = memory(cell)
        faults = {v.get(TrajectoryKey.LAST_FAULT) for v in cell.trajectory_status.values(mark)
                  if v.get(TrajectoryKey.STATE) == 'fault'}
        ok = len(values) == sent and not cell.dead()
        print(f'  sent {sent} in {elapsed:.1f} s ({sent / elapsed:.0f} Hz); answered '
              f'{len(values)} within {answering:.0f} s of the first '
              f'({", ".join(f"{c} {n}" for c, n in sorted(codes.items()))}); ik_node took '
              f'{taken} (its sequences); nodes alive: {not cell.dead()}')
        if faults:
            print(f'  trajectory faults meanwhile: {sorted(faults)}')
        print_memory('stream', start, end)
    finally:
        cell.stop()
    return ok


def _own_publishers(cell, topics) -> list:
    """Problems: a topic of the cell whose publishers are not exactly its own node."""
    node = cell.client.node
    problems = []
    for topic, publisher in topics:
        name = cell.client.resolve(topic)
        infos = node.get_publishers_info_by_topic(name)
        found = sorted(f'{i.node_namespace.rstrip("/")}/{i.node_name}' for i in infos)
        expected = [f'/{cell.namespace}/{publisher}']
        if found != expected:
            problems.append(f'{name}: publishers {found}, expected {expected}')
    return problems


def part_namespaces(args) -> bool:
    print('3. two machines in two namespaces at once (orthoglide in cell1, biglide1 in '
          'cell2)', flush=True)
    from geometry_msgs.msg import PointStamped
    cells = [NodeSet('orthoglide', namespace='cell1'), NodeSet('biglide1', namespace='cell2')]
    ok = True
    try:
        for cell in cells:
            cell.start()
        for cell in cells:
            cell.wait_ready()
        start = [memory(cell) for cell in cells]
        recordings = [cell.record() for cell in cells]
        frames = []
        for cell in cells:
            frames.append(cell.client.recorder(PointStamped, Topic.TOOL_STATE, 10))
        runs = [None, None]

        def run(k):
            runs[k] = cells[k].run_path(SQUARE, feed=0.1, recording=recordings[k])
        threads = [threading.Thread(target=run, args=(k,)) for k in range(2)]
        for thread in threads:
            thread.start()
        for thread in threads:
            thread.join()
        topics = [(Topic.JOINT_STATES, 'sim_axes_node'), (Topic.JOINT_COMMANDS,
                                                          'trajectory_node'),
                  (Topic.TRAJECTORY_STATUS, 'trajectory_node'), (Topic.JOINT_SETPOINTS,
                                                                 'ik_node'),
                  (Topic.GUARD_STATUS, 'ik_node'), (Topic.TOOL_STATE, 'ik_node'),
                  (Topic.SIM_AXES_STATUS, 'sim_axes_node')]
        root = cells[0].client.node
        for k, cell in enumerate(cells):
            problems = _own_publishers(cell, topics)
            status = cell.trajectory_status.last()
            if status.get(TrajectoryKey.ARCHITECTURE) != cell.machine_name:
                problems.append(f'trajectory_status architecture '
                                f'{status.get(TrajectoryKey.ARCHITECTURE)}')
            frame = cell.client.get_parameters('ik_node', ['workpiece_frame'])[
                'workpiece_frame']
            seen = {m.header.frame_id for m in list(frames[k])}
            if seen != {frame}:
                problems.append(f'tool_state frames {sorted(seen)}, expected {frame!r}')
            result = runs[k]
            if result is None or not result.done:
                problems.append(f'square: {result}')
            else:
                states = recordings[k].joint_states.samples(result.marks['joint_states'])
                error = float(contour_error(cell.machine, states.positions,
                                            result.polyline).max())
                if error > CONTOUR_BOUND:
                    problems.append(f'contour error {error * 1e3:.3f} mm off its own square')
            print(f'  {cell.namespace} {cell.machine_name}: '
                  f'{"ok: " + str(result) if not problems else "; ".join(problems)}')
            ok = ok and not problems and not cell.dead()
        stray = [name for name, _ in root.get_topic_names_and_types()
                 if name.strip('/') in {t for t, _ in topics}]
        if stray:
            print(f'  published under the root namespace: {stray}')
            ok = False
        for k, cell in enumerate(cells):
            print_memory(cell.namespace, start[k], memory(cell))
    finally:
        for cell in cells:
            cell.stop()
    return ok


def main():
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--programs', type=int, default=10)
    parser.add_argument('--seconds', type=float, default=60.0)
    parser.add_argument('--rate', type=float, default=1000.0)
    parser.add_argument('--part', action='append', choices=('programs', 'stream', 'namespaces'),
                        help='run only these parts (repeatable)')
    args = parser.parse_args()
    parts = {'programs': part_programs, 'stream': part_stream, 'namespaces': part_namespaces}
    results = {}
    began = time.monotonic()
    if len(args.part or parts) == 1:
        name = (args.part or list(parts))[0]
        results[name] = parts[name](args)
    else:
        # Each part in a process of its own: run after the programs part in
        # one process (which had recorded some 20 minutes of 500 Hz streams),
        # the stream's guard_status reader here fell more than guard_status'
        # history of 2000 answers behind (6312 answers lost to it, while
        # ik_node took all 60 000); in a fresh process it kept up, twice.
        for name in parts:
            if not args.part or name in args.part:
                command = [sys.executable, os.path.abspath(__file__), '--part', name,
                           '--programs', str(args.programs), '--seconds', str(args.seconds),
                           '--rate', str(args.rate)]
                results[name] = subprocess.run(command, env=os.environ).returncode == 0
    verdicts = ', '.join(f'{name} {"ok" if ok else "FAILED"}' for name, ok in results.items())
    print(f'load campaign: {verdicts} in {time.monotonic() - began:.0f} s; '
          f'load {os.getloadavg()[0]:.1f}')
    return 0 if all(results.values()) else 1


if __name__ == '__main__':
    sys.exit(main())
