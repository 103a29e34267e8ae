"""A 10^6-line part program: parse, certify, verdict, first motion, ik_node's memory.

Generates a program of ``--lines`` G1 lines (an Archimedean spiral of chords
of about ``--chord`` m in the orthoglide work area, at one depth, F
``--feed`` mm/min, blended (``G64``, as CAM posts write: a program starts in
G61, exact stop at every vertex), after a G0 to its start and a plunge; the
workload of ``bench/plan_scale.py`` as G-code) and:

1. in this process (no ROS), times ``interpret`` (parse), ``plan_program``
   with ``timed=False`` (certify: every segment checked, no trajectory) and
   ``plan_program`` (the whole verdict: certify, time, setpoints), and the
   bytes of the setpoints a timed plan holds up front;
2. starts the orthoglide node set (the test plugin's NodeSet; ik_node's
   ``max_samples`` / ``max_setpoints`` raised for the size), publishes the
   text on ``tool_program`` (std_msgs/String) and prints publish -> verdict
   (``guard_status``, with ik_node's ``plan_time``), verdict -> the first
   moving ``joint_commands`` and ik_node's peak resident memory (VmHWM)
   before the program and after its verdict; then stops the motion.

    .venv/bin/python bench/program_scale.py [--lines 1000000] [--chord 1e-4]
        [--feed 6000] [--skip-node | --skip-in-process]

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

from pkm_control.contract import GuardKey, Topic  # noqa: E402
from pkm_control.machine import preset_machine  # noqa: E402
from pkm_control.planning import Guard, GuardConfig  # noqa: E402
from pkm_control.planning.program_run import plan_program  # noqa: E402
from pkm_control.program import interpret  # noqa: E402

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


def in_process(machine, text, sizes):
    """Parse, certify and the whole verdict timed here (no ROS)."""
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
    plan, verdict = plan_program(guard, program, start, 0.15)
    whole = time.perf_counter() - t0
    n = text.count('\n')
    print(f'  in this process: parse {parse:.2f} s ({n / parse:,.0f} lines/s), certify '
          f'(untimed) {certify:.2f} s [{checked.code}], whole verdict (certify, time, '
          f'setpoints) {whole:.2f} s [{verdict.code}]')
    if plan is not None:
        nbytes = knots = 0
        for step in plan.steps:
            t = getattr(step.verdict, 'trajectory', None)
            if t is not None:
                knots += len(t.times)
                nbytes += sum(getattr(t, name).nbytes for name in (
                    'times', 'positions', 'velocities', 'accelerations', 'segments'))
        print(f'  the timed plan holds {knots:,} setpoints up front: {nbytes / 2**20:.0f} MiB '
              f'of arrays; {verdict.duration / 3600:.2f} h of motion')
    import resource
    print(f'  this process\'s peak resident memory: '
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
    args = parser.parse_args()

    machine = preset_machine('orthoglide')
    text = program_text(machine, args.lines, args.chord, args.feed)
    print(f'{args.lines} G1 lines ({len(text) / 1e6:.1f} MB), chords ~{args.chord * 1e3:g} mm, '
          f'F{args.feed:g}; {os.cpu_count()} cores, load average {os.getloadavg()[0]:.2f}')
    size = args.lines + 10
    # Raised for the size, within the config's caps (10^7 samples, 2 x 10^6 setpoints).
    sizes = {'max_samples': min(10_000_000, 20 * size + 1000),
             'max_setpoints': min(2_000_000, 10 * size + 1000)}
    if not args.skip_in_process:
        in_process(machine, text, sizes)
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
              f'{took - plan:.2f} s, ik_node plan_time (parse + whole verdict) {plan:.2f} s')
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
        print(f'  ik_node peak resident memory (VmHWM) {idle:.0f} MB before the program, '
              f'{peak_memory_mb(pid):.0f} MB after its verdict')
        try:
            cell.stop_motion()
        except AssertionError:
            pass
    finally:
        cell.stop()


if __name__ == '__main__':
    main()
