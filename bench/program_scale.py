"""A 10^6-line part program: parse, certify, first motion, timing ahead, memory.

Generates a program of ``--lines`` G1 lines (an Archimedean spiral of chords
of about ``--chord`` m in the orthoglide work area, at one depth, F
``--feed`` mm/min, blended (``G64``, as CAM posts write: a program starts in
G61, exact stop at every vertex), after a G0 to its start and a plunge; the
workload of ``bench/plan_scale.py`` as G-code) and:

1. in this process (no ROS), times ``interpret`` (parse), ``plan_program``
   with ``timed=False`` (certify: every segment checked, no trajectory),
   ``plan_program`` as ik_node runs it (``stream=True``: certified whole,
   the first chunk timed: what the verdict waits for), then the rest of the
   motion timed chunk by chunk as ik_node does ahead of the follower (wall
   time against the motion's own duration, stops for want of a join), and
   this process's peak resident memory; with ``--whole`` also the verdict
   timed whole before anything moves (``stream=False``: minutes);
2. starts the orthoglide node set (the test plugin's NodeSet; ik_node's
   ``max_samples`` and program size limits raised for the size, its
   ``max_setpoints`` left at its default: a stretch is placed within it),
   publishes the text on ``tool_program`` (std_msgs/String) and prints
   publish -> verdict (``guard_status``, with ik_node's ``plan_time``),
   verdict -> the first moving ``joint_commands``, whether the motion runs
   on past its first chunk for ``--watch`` s without a late window
   (``pause_code`` WINDOW_LATE), and ik_node's peak resident memory (VmHWM)
   before the program and after the watch; then stops the motion.

    .venv/bin/python bench/program_scale.py [--lines 1000000] [--chord 1e-4]
        [--feed 6000] [--watch 40] [--whole] [--skip-node | --skip-in-process]

Prints figures, asserts nothing; the machine is shared (the load is printed).
"""

import argparse
import math
import os
import sys
import time

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, REPO)
# A domain away from the test runs' 1..100, set before rclpy is loaded.
if not os.environ.get('ROS_DOMAIN_ID'):  # one no other run on the host holds
    from pkm_control.tools.testing.plugin import claim_ros_domain  # noqa: E402
    os.environ['ROS_DOMAIN_ID'] = str(claim_ros_domain(101, 200))

from pkm_control.tools.testing.plugin import isolate_ros_environment  # noqa: E402

isolate_ros_environment()

import numpy as np  # noqa: E402

from pkm_control.contract import GuardKey, Topic, TrajectoryKey  # noqa: E402
from pkm_control.machine import preset_machine  # noqa: E402
from pkm_control.planning import Guard, GuardConfig  # noqa: E402
from pkm_control.planning.program_run import plan_program  # noqa: E402
from pkm_control.program import interpret  # noqa: E402
from pkm_control.runtime.codes import FollowerCode  # noqa: E402

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from plan_scale import spiral  # noqa: E402  (the same workload as the planning bench)
from ik_responsive import first_verdict, peak_memory_mb  # noqa: E402

MOVED = 1e-9  # m: a command this far from the previous one moves
DEPTH = -1.0  # mm


def program_text(machine, lines: int, chord: float, feed: float) -> str:
    points = spiral(machine, lines, chord) * 1e3  # {w}, mm
    head = (f'G17 G21 G90 G94 G64\nG0 X{points[0, 0]:.4f} Y{points[0, 1]:.4f} Z5\n'
            f'G1 Z{DEPTH:g} F300\nF{feed:g}\n')
    body = '\n'.join(f'G1 X{x:.4f} Y{y:.4f}' for x, y in points[1:])
    return head + body + '\nG0 Z5\nM30\n'


def n_lines(text: str) -> int:
    return text.count('\n') + (not text.endswith('\n'))


def in_process(machine, text, sizes, whole: bool):
    """Parse, certify, the streamed verdict and the timing ahead, timed here (no ROS)."""
    import resource
    # As the node runs it (config/common.yaml): lambda bounds, corners blended within 20 um.
    guard = Guard(machine, GuardConfig(z_range=(-0.1, 0.1), lambda_min=0.333, lambda_max=3.003,
                                       blend_tolerance=2e-5, **sizes))
    interpret('G21 G1 X1 Y1 F100\nG2 X2 Y1 R1\nM30\n')  # load the numba lexer
    t0 = time.perf_counter()
    program = interpret(text, 'bench')
    parse = time.perf_counter() - t0
    start = np.array([0.5, 0.5, 0.0])
    t0 = time.perf_counter()
    _, checked = plan_program(guard, program, start, 0.15, timed=False)
    certify = time.perf_counter() - t0
    t0 = time.perf_counter()
    plan, verdict = plan_program(guard, program, start, 0.15, stream=True)
    streamed = time.perf_counter() - t0
    n = text.count('\n')
    print(f'  in this process: parse {parse:.2f} s ({n / parse:,.0f} lines/s), certify '
          f'(untimed) {certify:.2f} s [{checked.code}], verdict as ik_node gives it (certify, '
          f'time the first chunk) {streamed:.2f} s [{verdict.code}]')
    if plan is not None:
        motions = [s.verdict for s in plan.steps if s.verdict is not None]
        first = sum(float(v.trajectory.times[-1]) for v in motions)
        print(f'  the verdict holds {sum(len(v.trajectory.times) for v in motions):,} setpoints '
              f'({first:.1f} s of motion); {sum(v.stream is not None for v in motions)} of its '
              f'{len(motions)} motions timed ahead in chunks')
        t0 = time.perf_counter()
        chunks = setpoints = rests = 0
        duration = 0.0
        for v in motions:
            stream = v.stream
            while stream is not None and not stream.done:
                if stream.next_chunk() is not None:
                    chunks += 1
            if stream is not None:
                setpoints += stream.setpoints
                rests += stream.rests
                duration += stream.duration
            else:
                setpoints += len(v.trajectory.times)
                duration += float(v.trajectory.times[-1])
        ahead = time.perf_counter() - t0
        print(f'  then timed ahead: {chunks} chunks in {ahead:.1f} s for {duration / 3600:.2f} h '
              f'of motion ({duration / max(ahead, 1e-9):.0f} s of motion per s of timing), '
              f'{setpoints:,} setpoints, {rests} stops for want of a join')
    print(f'  this process\'s peak resident memory: '
          f'{resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:.0f} MiB')
    if whole:
        t0 = time.perf_counter()
        _, timed = plan_program(guard.__class__(machine, guard.config.replace(
            max_setpoints=min(2_000_000, 10 * n + 1000))), program, start, 0.15)
        print(f'  timed whole before moving (stream=False): {time.perf_counter() - t0:.1f} s '
              f'[{timed.code}], {timed.duration / 3600:.2f} h of motion; peak resident memory '
              f'{resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:.0f} MiB')
    return verdict


def main():
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--lines', type=int, default=1_000_000)
    parser.add_argument('--chord', type=float, default=1e-4, help='m')
    parser.add_argument('--feed', type=float, default=6000.0, help='mm/min')
    parser.add_argument('--skip-node', action='store_true', help='only the in-process part')
    parser.add_argument('--skip-in-process', action='store_true', help='only the node part')
    parser.add_argument('--timeout', type=float, default=1800.0, help='s to wait for the verdict')
    parser.add_argument('--watch', type=float, default=40.0,
                        help='s of motion to watch after the first moving command')
    parser.add_argument('--whole', action='store_true',
                        help='also time the whole verdict before motion, in this process')
    args = parser.parse_args()

    machine = preset_machine('orthoglide')
    text = program_text(machine, args.lines, args.chord, args.feed)
    print(f'{args.lines} G1 lines ({len(text) / 1e6:.1f} MB), chords ~{args.chord * 1e3:g} mm, '
          f'F{args.feed:g}; {os.cpu_count()} cores, load average {os.getloadavg()[0]:.2f}')
    size = args.lines + 10
    # The check's work raised for the size, within its cap (10^7 samples);
    # max_setpoints stays at its default: each stretch is placed within it.
    sizes = {'max_samples': min(10_000_000, 20 * size + 1000)}
    if not args.skip_in_process:
        in_process(machine, text, sizes, args.whole)
    if args.skip_node:
        return

    from diagnostic_msgs.msg import DiagnosticStatus  # noqa: F401  (rclpy loaded)
    from sensor_msgs.msg import JointState
    from std_msgs.msg import String

    from pkm_control.ros.common import COMMAND_QOS
    from pkm_control.tools.testing import NodeSet, wait_for

    # The program's own size limits raised for it, within their ranges.
    limits = {'max_program_bytes': min(100_000_000, len(text.encode()) + 1000),
              'max_program_lines': min(10_000_000, n_lines(text) + 100)}
    cell = NodeSet('orthoglide', parameters={'ik_node': {**sizes, **limits}}).start()
    try:
        cell.wait_ready()
        client = cell.client
        commands = []

        def on_command(command):
            commands.append((time.monotonic(), tuple(command.position)))
        client.node.create_subscription(JointState, Topic.JOINT_COMMANDS, on_command,
                                        COMMAND_QOS)
        publisher = client.publisher(String, Topic.TOOL_PROGRAM, 10)
        wait_for(lambda: len(commands) > 20 and publisher.get_subscription_count() > 0, 10.0)
        pid = cell.pids['ik_node']
        idle = peak_memory_mb(pid)
        message = String(data=text)
        baseline = len(cell.guard_status.entries)
        mark = len(commands)
        published = time.monotonic()
        publisher.publish(message)
        answer = first_verdict(cell, baseline, args.timeout)
        if answer is None:
            return
        verdict_at, verdict = answer
        plan = float(verdict.get(GuardKey.PLAN_TIME, math.nan))
        took = verdict_at - published
        print(f'  over DDS: verdict {verdict.get(GuardKey.VERDICT)} '
              f'{verdict.get(GuardKey.CODE)} {took:.2f} s after the publish: receive '
              f'{took - plan:.2f} s, ik_node plan_time (parse, certify, first chunk) '
              f'{plan:.2f} s')
        moved = []

        def first_move():
            for k in range(max(mark, 1), len(commands)):
                a, b = commands[k - 1][1], commands[k][1]
                if max(abs(x - y) for x, y in zip(a, b)) > MOVED:
                    moved.append(commands[k][0])
                    return True
            return False
        if verdict.get(GuardKey.VERDICT) == 'accepted' and wait_for(first_move, 30.0, 0.001):
            print(f'  verdict -> first moving joint_commands {1e3 * (moved[0] - verdict_at):.0f} '
                  f'ms (publish -> moving {moved[0] - published:.2f} s)')
            status_mark = cell.trajectory_status.mark()
            time.sleep(args.watch)
            tail = commands[-50:]
            still = max(abs(x - y) for x, y in zip(tail[0][1], tail[-1][1])) <= MOVED
            late = [v for v in cell.trajectory_status.values(status_mark)
                    if v.get(TrajectoryKey.PAUSE_CODE) == FollowerCode.WINDOW_LATE.value]
            where = ''.join(f'; at path time {v.get(TrajectoryKey.PATH_TIME)} s, its windows '
                            f'ending at {v.get(TrajectoryKey.PATH_TIME_END)} s'
                            for v in late[:3])
            print(f'  after {args.watch:g} s of motion: {"at rest" if still else "moving"}, '
                  f'{len(late)} trajectory_status with pause_code '
                  f'{FollowerCode.WINDOW_LATE.value}{where}')
        print(f'  ik_node peak resident memory (VmHWM) {idle:.0f} MB before the program, '
              f'{peak_memory_mb(pid):.0f} MB after the verdict and the watch')
        try:
            cell.stop_motion()
        except AssertionError:
            pass
    finally:
        cell.stop()


if __name__ == '__main__':
    main()
