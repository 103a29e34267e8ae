"""ik_node's responsiveness while a large tool path is received and planned.

Starts the orthoglide node set on simulated axes (sim_axes_node,
trajectory_node and ik_node, each a process, through the pkm_control test
plugin's :class:`~pkm_control.tools.testing.NodeSet`), builds an Archimedean
spiral of ``--segments`` chords of about ``--chord`` m (the reference
workload of issue 11, as in ``bench/plan_scale.py``), and:

1. times, in this process, building the nav_msgs/Path, serialising it and
   deserialising it (rclpy.serialization): the deserialisation is what an
   rclpy executor does when a node takes the message as an object, before
   its callback runs (ik_node takes it serialised and reads it on its
   worker), so it is stated on its own;
2. publishes the serialised message on ``tool_path`` and, until its verdict
   (``guard_status``), records ``tool_state`` (messages per second, longest
   gap) and ``ik_node/get_parameters`` round trips called back to back from
   a thread (each counted in the phase it started in), split into the
   RECEIVE phase (publish until the plan starts: transport and taking the
   message, the plan's start being the verdict's
   receipt minus its ``plan_time``) and the PLAN phase (on ik_node's worker
   thread: conversion, check, timing, setpoints and windows);
3. prints publish -> verdict split into receive and plan, and verdict ->
   the first moving ``joint_commands`` sample; ik_node's peak resident
   memory (VmHWM); then stops the motion (``trajectory_node/stop``).

    .venv/bin/python bench/ik_responsive.py [--segments 1000000] [--chord 1e-3]
        [--feed 0.1] [--window-duration 1.0] [--window-lead 5.0] [--window-max-knots 5000]
        [--max-samples N]

The guard's max_samples and max_setpoints, and ik_node's max_path_poses, are
raised for the run so that the path is not refused for its size.  Prints
figures, asserts nothing.  The machine is shared: figures vary with the load (printed with them).
"""

import argparse
import math
import os
import sys
import threading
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
from pkm_control.ros.ik_params import IK_NODE_PARAMETERS  # noqa: E402
from pkm_control.tools.testing import NodeSet, wait_for  # noqa: E402

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from plan_scale import spiral  # noqa: E402  (the same workload as the planning bench)

MOVED = 1e-9  # m: a command this far from the previous one moves


def path_message(points):
    from geometry_msgs.msg import PoseStamped
    from nav_msgs.msg import Path
    msg = Path()
    poses = []
    for x, y in points.tolist():
        pose = PoseStamped()
        pose.pose.position.x, pose.pose.position.y = x, y
        pose.pose.orientation.w = 1.0
        poses.append(pose)
    msg.poses = poses
    return msg


def percentile(values, q):
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, int(q * len(ordered)))]


def round_trips(label, entries, begin, end):
    """Round trips (start s, duration s) that started between ``begin`` and ``end``."""
    ms = [1e3 * d for t, d in entries if begin <= t <= end]
    if not ms:
        return f'{label}: none completed'
    return (f'{label}: p50 {percentile(ms, 0.5):.2f} ms, max {max(ms):.2f} ms '
            f'({len(ms)} calls)')


def tool_state_rate(label, stamps, begin, end):
    inside = [t for t in stamps if begin <= t <= end]
    span = end - begin
    gaps = np.diff([begin, *inside, end])
    rate = len(inside) / span if span > 0 else math.nan
    return (f'{label}: {len(inside)} messages in {span:.3f} s, {rate:.1f} /s, longest gap '
            f'{1e3 * float(gaps.max()):.1f} ms')


def peak_memory_mb(pid):
    try:
        with open(f'/proc/{pid}/status') as handle:
            for line in handle:
                if line.startswith('VmHWM:'):
                    return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return math.nan


def first_verdict(cell, baseline: int, timeout: float):
    """(receipt time (monotonic s), values) of the first guard_status after ``baseline``, or None.

    Prints why there is none when it does not come within ``timeout`` s.
    """
    wait_for(lambda: len(cell.guard_status.entries) > baseline, timeout, 0.001)
    if len(cell.guard_status.entries) <= baseline:
        print(f'  no verdict within {timeout:g} s')
        return None
    return cell.guard_status.entries[baseline][0], cell.guard_status.values(baseline)[0]


def main():
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--segments', type=int, default=1_000_000)
    parser.add_argument('--chord', type=float, default=1e-3, help='m')
    parser.add_argument('--feed', type=float, default=0.1, help='m/s')
    # ik_node's own defaults, from its parameter rows.
    window = {spec.name: spec.default for spec in IK_NODE_PARAMETERS
              if spec.name.startswith('window_')}
    parser.add_argument('--window-duration', type=float, default=window['window_duration'],
                        help='s')
    parser.add_argument('--window-lead', type=float, default=window['window_lead'], help='s')
    parser.add_argument('--window-max-knots', type=int, default=window['window_max_knots'])
    parser.add_argument('--max-samples', type=int, default=None,
                        help="the guard's max_samples (default: enough for the path; a small "
                             "one measures the receive of a large path with a quick refusal)")
    parser.add_argument('--timeout', type=float, default=1800.0, help='s to wait for the verdict')
    args = parser.parse_args()

    from nav_msgs.msg import Path
    from rcl_interfaces.srv import GetParameters
    from rclpy.serialization import deserialize_message, serialize_message
    from sensor_msgs.msg import JointState

    from geometry_msgs.msg import PointStamped
    from pkm_control.ros.common import COMMAND_QOS, STREAM_QOS

    machine = preset_machine('orthoglide')
    points = spiral(machine, args.segments, args.chord)
    began = time.perf_counter()
    msg = path_message(points)
    built = time.perf_counter() - began
    began = time.perf_counter()
    data = serialize_message(msg)
    serialised = time.perf_counter() - began
    del msg
    began = time.perf_counter()
    deserialize_message(data, Path)
    deserialised = time.perf_counter() - began
    print(f'{args.segments} segments of ~{args.chord * 1e3:g} mm (spiral), feed '
          f'{args.feed:g} m/s; {os.cpu_count()} cores, load average {os.getloadavg()[0]:.2f}')
    print(f'  nav_msgs/Path in this process: built {built:.3f} s, serialised {serialised:.3f} s '
          f'({len(data) / 1e6:.1f} MB), deserialised {deserialised:.3f} s (what an rclpy '
          f'executor does when a node takes it deserialised; ik_node takes it serialised)')

    size = args.segments + 1
    cell = NodeSet('orthoglide', parameters={'ik_node': {
        'feed_rate': args.feed,
        'max_samples': args.max_samples or min(10_000_000, 20 * size + 1000),
        'max_setpoints': min(2_000_000, 10 * size + 1000),
        'max_path_poses': min(10_000_000, size),
        'window_duration': args.window_duration, 'window_lead': args.window_lead,
        'window_max_knots': args.window_max_knots}}).start()
    try:
        cell.wait_ready()
        client = cell.client
        tool_state, commands = [], []
        client.node.create_subscription(PointStamped, Topic.TOOL_STATE,
                                        lambda _m: tool_state.append(time.monotonic()),
                                        STREAM_QOS)

        def on_command(command):
            index = {name: i for i, name in enumerate(command.name)}
            commands.append((time.monotonic(), (command.position[index['rho1']],
                                                command.position[index['rho2']])))
        client.node.create_subscription(JointState, Topic.JOINT_COMMANDS, on_command,
                                        COMMAND_QOS)
        publisher = client.publisher(Path, Topic.TOOL_PATH, 10)
        parameters = client.node.create_client(GetParameters, 'ik_node/get_parameters')
        parameters.wait_for_service(timeout_sec=10.0)
        wait_for(lambda: len(tool_state) > 20 and len(commands) > 20, 10.0)
        trips, done = [], threading.Event()

        def poll_parameters():
            while not done.is_set():
                start = time.monotonic()
                future = parameters.call_async(GetParameters.Request(names=['feed_rate']))
                wait_for(future.done, 60.0, 0.0005)
                trips.append((start, time.monotonic() - start))
        baseline = len(cell.guard_status.entries)
        mark = len(commands)
        poller = threading.Thread(target=poll_parameters, daemon=True)
        poller.start()
        time.sleep(0.5)
        published = time.monotonic()
        publisher.publish(data)  # already serialised: no conversion in this process
        answer = first_verdict(cell, baseline, args.timeout)
        done.set()
        poller.join(65.0)
        if answer is None:
            return
        verdict_at, verdict = answer
        plan = float(verdict.get(GuardKey.PLAN_TIME, math.nan))
        plan_start = verdict_at - plan
        print(f'  verdict {verdict.get(GuardKey.VERDICT)} {verdict.get(GuardKey.CODE)}: '
              f'{verdict.get(GuardKey.SETPOINTS)} setpoints in {verdict.get(GuardKey.WINDOWS)} '
              f'windows, {verdict.get(GuardKey.DURATION)} s of motion')
        print(f'  publish -> verdict {verdict_at - published:.3f} s: receive (transport, '
              f'taking the message, until the plan starts) {plan_start - published:.3f} s, plan '
              f'(guard_status plan_time) {plan:.3f} s')
        print('  ' + tool_state_rate('tool_state while received', tool_state, published,
                                     plan_start))
        print('  ' + tool_state_rate('tool_state while planned', tool_state, plan_start,
                                     verdict_at))
        print('  ' + round_trips('get_parameters while received', trips, published,
                                 plan_start))
        print('  ' + round_trips('get_parameters while planned', trips, plan_start,
                                 verdict_at))
        moved = []

        def first_move():
            for k in range(max(mark, 1), len(commands)):
                a, b = commands[k - 1][1], commands[k][1]
                if max(abs(a[0] - b[0]), abs(a[1] - b[1])) > MOVED:
                    moved.append(commands[k][0])
                    return True
            return False
        if verdict.get(GuardKey.VERDICT) != 'accepted':
            pass
        elif wait_for(first_move, 10.0, 0.001):
            print(f'  verdict -> first moving joint_commands {1e3 * (moved[0] - verdict_at):.1f} '
                  f'ms (publish -> moving {moved[0] - published:.3f} s)')
        else:
            # A trajectory node without continuations refuses a window that
            # ends moving (NOT_AT_REST_AT_END): --window-duration and
            # --window-max-knots above the motion's send it as one window.
            print(f'  no moving joint_commands within 10 s of the verdict; trajectory_status '
                  f'last_refusal: {cell.trajectory_status.last().get(TrajectoryKey.LAST_REFUSAL)}')
        print(f'  ik_node peak resident memory (VmHWM) '
              f'{peak_memory_mb(cell.pids["ik_node"]):.0f} MB')
        try:
            cell.stop_motion()
        except AssertionError:
            pass
    finally:
        cell.stop()


if __name__ == '__main__':
    main()
