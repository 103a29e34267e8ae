"""Latency of a tool target to the first moving command, and responsiveness under a large path.

Starts the orthoglide node set on simulated axes with the pkm_control test
plugin's :class:`~pkm_control.tools.testing.NodeSet`, then:

1. publishes ``--targets`` tool targets (small moves of ``--step`` m, back
   and forth about the work area's centre), each once the previous motion
   has ended, and measures from the publish to the first ``joint_commands``
   sample whose position differs from the one before by more than 1e-9 m:
   received by this client (monotonic clock), and by its header stamp (the
   control cycle it belongs to, ROS time); p50 / p99 / max in ms; and the
   split seen by this client: publish -> the first ``joint_setpoints``
   window received (ik_node's part, two DDS hops included), that window ->
   the first moving command (trajectory_node's part, with the wait for the
   control cycle), publish -> ``guard_status`` (published after the
   window); the first target's figure on its own (ik_node's first request);
2. publishes a spiral of ``--chords`` chords of about 1 mm on ``tool_path``
   and, from the publish until its verdict, measures the ``tool_state`` rate
   (messages per second and the longest gap) and ``ik_node/get_parameters``
   round trips, called back to back; then stops the motion (``~/stop``).

    .venv/bin/python bench/latency.py [--targets 50] [--step 0.005] [--chords 20000]
    .venv/bin/python bench/latency.py --chords 0   # the targets only

Prints figures, asserts nothing.  The machine is shared: figures vary with
the load.
"""

import argparse
import math
import os
import random
import sys
import threading
import time

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, REPO)
# A domain away from the test runs' 1..100, set before rclpy is loaded.
os.environ.setdefault('ROS_DOMAIN_ID', str(random.SystemRandom().randint(101, 200)))

from pkm_control.tools.testing.plugin import isolate_ros_environment  # noqa: E402

isolate_ros_environment()

import numpy as np  # noqa: E402

from pkm_control.contract import Topic  # noqa: E402
from pkm_control.tools.testing import NodeSet, wait_for  # noqa: E402

MOVED = 1e-9          # m: a command this far from the previous one moves
REST_COMMANDS = 20    # identical commands in a row: the motion has ended


def percentile(values, q):
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, int(q * len(ordered)))]


def summary(label, values_s):
    ms = [1e3 * v for v in values_s]
    if not ms:
        return f'{label}: no samples'
    return (f'{label}: p50 {percentile(ms, 0.5):.2f} ms, p99 {percentile(ms, 0.99):.2f} ms, '
            f'max {max(ms):.2f} ms ({len(ms)} samples)')


def stamp_seconds(stamp):
    return stamp.sec + 1e-9 * stamp.nanosec


class Arrivals:
    """Receipt times (monotonic s) of the messages on one topic, and the last message."""

    def __init__(self, client, msg_type, topic, qos):
        self.times, self.last = [], None
        client.node.create_subscription(msg_type, topic, self._on, qos)

    def _on(self, msg):
        self.times.append(time.monotonic())
        self.last = msg

    def first_after(self, since):
        """The first receipt at or after ``since`` (monotonic s), or None."""
        return next((t for t in self.times if t >= since), None)


class Stream:
    """joint_commands as (receipt monotonic s, header stamp s, (rho1, rho2)), kept in a list."""

    def __init__(self, client):
        from sensor_msgs.msg import JointState

        from pkm_control.ros.common import COMMAND_QOS
        self.entries = []
        client.node.create_subscription(JointState, Topic.JOINT_COMMANDS, self._on, COMMAND_QOS)

    def _on(self, msg):
        index = {name: i for i, name in enumerate(msg.name)}
        self.entries.append((time.monotonic(), stamp_seconds(msg.header.stamp),
                             (msg.position[index['rho1']], msg.position[index['rho2']])))

    def first_move_after(self, start_index):
        """The first entry from ``start_index`` on that differs from its predecessor."""
        entries = self.entries
        for k in range(max(start_index, 1), len(entries)):
            a, b = entries[k - 1][2], entries[k][2]
            if max(abs(a[0] - b[0]), abs(a[1] - b[1])) > MOVED:
                return entries[k]
        return None

    def at_rest(self):
        tail = self.entries[-REST_COMMANDS:]
        return len(tail) == REST_COMMANDS and all(e[2] == tail[0][2] for e in tail)


def target_latency(cell, stream, count, step):
    from diagnostic_msgs.msg import DiagnosticStatus
    from geometry_msgs.msg import PointStamped
    from trajectory_msgs.msg import JointTrajectory

    from pkm_control.ros.common import SETPOINT_QOS, STATUS_QOS
    client = cell.client
    setpoints = Arrivals(client, JointTrajectory, Topic.JOINT_SETPOINTS, SETPOINT_QOS)
    verdicts = Arrivals(client, DiagnosticStatus, Topic.GUARD_STATUS, STATUS_QOS)
    split = {'ik_node (publish -> joint_setpoints received)': [],
             'trajectory_node (joint_setpoints -> first moving command)': [],
             'publish -> guard_status received': []}
    missed_codes = []
    publisher = client.publisher(PointStamped, Topic.TOOL_TARGET, 10)
    area = cell.machine.work_area
    centre = np.array([0.5 * area.width, 0.5 * area.height])
    received, stamped, missed = [], [], 0
    for k in range(count):
        wait_for(stream.at_rest, 10.0)
        time.sleep(0.05)
        x, y = centre + (0.5 * step if k % 2 else -0.5 * step, 0.0)
        msg = PointStamped()
        msg.header.frame_id = ''
        msg.point.x, msg.point.y = float(x), float(y)
        mark = len(stream.entries)
        now_ros = client.node.get_clock().now().nanoseconds * 1e-9
        published = time.monotonic()
        msg.header.stamp = client.node.get_clock().now().to_msg()
        publisher.publish(msg)
        found = []
        if not wait_for(lambda: found.append(stream.first_move_after(mark)) or found[-1],
                        5.0, 0.0005):
            missed += 1
            last = verdicts.last
            missed_codes.append('no guard_status' if last is None else
                                next((kv.value for kv in last.values if kv.key == 'code'), '?'))
            continue
        entry = found[-1]
        received.append(entry[0] - published)
        stamped.append(entry[1] - now_ros)
        window = setpoints.first_after(published)
        wait_for(lambda: verdicts.first_after(published) is not None, 1.0, 0.0005)
        answered = verdicts.first_after(published)
        if window is not None:
            split['ik_node (publish -> joint_setpoints received)'].append(window - published)
            split['trajectory_node (joint_setpoints -> first moving command)'].append(
                entry[0] - window)
        if answered is not None:
            split['publish -> guard_status received'].append(answered - published)
    return received, stamped, missed, split, missed_codes


def spiral(count, chord=1e-3, centre=(0.5, 0.5), r0=0.05):
    """An Archimedean spiral of ``count`` chords of about ``chord`` m from radius r0 (m)."""
    points = []
    pitch = 2e-3  # m per turn
    theta, radius = 0.0, r0
    for _ in range(count + 1):
        points.append((centre[0] + radius * math.cos(theta), centre[1] + radius * math.sin(theta)))
        dtheta = chord / radius
        theta += dtheta
        radius += pitch * dtheta / (2.0 * math.pi)
    return points


def large_path(cell, chords):
    from geometry_msgs.msg import PointStamped, PoseStamped
    from nav_msgs.msg import Path
    from rcl_interfaces.srv import GetParameters

    from pkm_control.ros.common import STREAM_QOS
    client = cell.client
    tool_state = []
    client.node.create_subscription(PointStamped, Topic.TOOL_STATE,
                                    lambda _m: tool_state.append(time.monotonic()), STREAM_QOS)
    publisher = client.publisher(Path, Topic.TOOL_PATH, 10)
    wait_for(lambda: len(tool_state) > 20, 10.0)
    msg = Path()
    msg.header.stamp = client.node.get_clock().now().to_msg()
    for x, y in spiral(chords):
        pose = PoseStamped(header=msg.header)
        pose.pose.position.x, pose.pose.position.y = x, y
        pose.pose.orientation.w = 1.0
        msg.poses.append(pose)
    baseline = len(cell.guard_status.values())
    round_trips, done = [], threading.Event()
    parameter_client = client.node.create_client(GetParameters, 'ik_node/get_parameters')
    parameter_client.wait_for_service(timeout_sec=10.0)

    def poll_parameters():
        while not done.is_set():
            began = time.monotonic()
            future = parameter_client.call_async(GetParameters.Request(names=['feed_rate']))
            wait_for(future.done, 30.0, 0.0005)
            round_trips.append(time.monotonic() - began)
    began = time.monotonic()
    first_tool_state = len(tool_state)
    publisher.publish(msg)
    poller = threading.Thread(target=poll_parameters, daemon=True)
    poller.start()
    wait_for(lambda: len(cell.guard_status.values()) > baseline, 120.0, 0.001)
    verdict_after = time.monotonic() - began
    done.set()
    poller.join(35.0)
    window = [t for t in tool_state[first_tool_state:] if t <= began + verdict_after]
    gaps = np.diff([began, *window, began + verdict_after])
    verdict = cell.guard_status.last()
    try:
        cell.stop_motion()
    except AssertionError:
        pass
    return verdict, verdict_after, window, gaps, round_trips


def main():
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--targets', type=int, default=50)
    parser.add_argument('--step', type=float, default=0.005, help='m between the two targets')
    parser.add_argument('--chords', type=int, default=20000)
    parser.add_argument('--machine', default='orthoglide')
    args = parser.parse_args()
    cell = NodeSet(args.machine).start()
    try:
        cell.wait_ready()
        stream = Stream(cell.client)
        wait_for(lambda: len(stream.entries) > 50, 10.0)
        print(f'{args.machine} node set, {os.cpu_count()} cores, load average '
              f'{os.getloadavg()[0]:.2f}')
        received, stamped, missed, split, missed_codes = target_latency(
            cell, stream, args.targets, args.step)
        print(f'tool_target published -> first moving joint_commands sample '
              f'({args.targets} targets, {args.step * 1e3:g} mm back and forth'
              f'{f", {missed} without a moving command in 5 s" if missed else ""}'
              f'{f" (guard_status codes {sorted(set(missed_codes))})" if missed else ""}):')
        print('  ' + summary('received by this client', received))
        print('  ' + summary("by the command's stamp (its control cycle)", stamped))
        if received:
            print(f'  the first target after start-up: {1e3 * received[0]:.2f} ms')
        print('  split, as this client receives the messages:')
        for label, values in split.items():
            print('    ' + summary(label, values))
        if args.chords <= 0:
            return
        verdict, verdict_after, window, gaps, round_trips = large_path(cell, args.chords)
        print(f'while a {args.chords}-chord path is checked ({verdict_after:.3f} s to its '
              f'verdict: {verdict.get("verdict")} {verdict.get("code")}, '
              f'{verdict.get("setpoints")} setpoints):')
        rate = len(window) / verdict_after if verdict_after > 0 else math.nan
        print(f'  tool_state: {len(window)} messages, {rate:.1f} /s, longest gap '
              f'{1e3 * float(np.max(gaps)):.1f} ms')
        print('  ' + summary('ik_node get_parameters round trip', round_trips))
    finally:
        cell.stop()


if __name__ == '__main__':
    main()
