"""Latency of a tool target to the first moving command, and responsiveness under a large path.

Starts the orthoglide node set on simulated axes with the pkm_control test
plugin's :class:`~pkm_control.tools.testing.NodeSet`, then:

1. publishes ``--targets`` tool targets (small moves of ``--step`` m, back
   and forth about the work area's centre), each once the previous motion
   has ended, and measures from the publish to the first ``joint_commands``
   sample whose position differs from the one before by more than 1e-9 m.
   All on the system clock of this host, from the middleware's own stamps
   of each message (rmw's source and received timestamps), so that this
   client's Python does not count: when the trajectory node sent that
   command (the controller's latency), when this client's middleware
   received it (one hop more), and, for comparison, when this client took
   it (polling every 0.5 ms); by its header stamp (the control cycle it belongs to);
   p50 / p99 / max in ms; and the split: publish -> ik_node sent the first
   ``joint_setpoints`` window (ik_node's part, the hop to it included),
   that window sent -> the first moving command sent (trajectory_node's
   part: the hop, the join, the wait for the control cycle), publish ->
   ``guard_status`` sent (published after the window); the first target's
   figure on its own (ik_node's first request); and when that command was
   sent from its own stamp (a new motion's first cycle runs ahead of it);
2. publishes a spiral of ``--chords`` chords of about 1 mm on ``tool_path``
   and, from the publish until its verdict, measures the ``tool_state`` rate
   (messages per second and the longest gap) and ``ik_node/get_parameters``
   round trips, called back to back; then stops the motion (``~/stop``).

    .venv/bin/python bench/latency.py [--targets 50] [--step 0.005] [--chords 20000]
    .venv/bin/python bench/latency.py --chords 0   # the targets only
    .venv/bin/python bench/latency.py --executor single  # rclpy's SingleThreadedExecutor

Prints figures, asserts nothing.  The machine is shared: figures vary with
the load.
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

from pkm_control.contract import Topic  # noqa: E402
from pkm_control.ros.common import EXECUTOR_ENV, EXECUTORS  # noqa: E402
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
    """The middleware's source timestamps (system ns) of the messages on one topic."""

    def __init__(self, client, msg_type, topic, qos):
        self.sent, self.last = [], None
        client.node.create_subscription(msg_type, topic, self._on, qos)

    def _on(self, msg, info):
        self.sent.append(info['source_timestamp'])
        self.last = msg

    def first_after(self, since_ns):
        """The source stamp of the first message sent at or after ``since_ns``, or None."""
        return next((t for t in self.sent if t >= since_ns), None)


class Stream:
    """joint_commands, one entry per message, in a list, filled by :meth:`poll`.

    Each entry: (poll time, header stamp, source timestamp, received
    timestamp) in system ns, and (rho1, rho2) in m.  Taken by this thread
    rather than by the client's executor: a callback per command at the
    control rate would load the two cores the node set runs on.
    """

    def __init__(self, client):
        from sensor_msgs.msg import JointState

        from pkm_control.ros.common import COMMAND_QOS, PolledSubscription
        self.entries = []
        self.subscription = PolledSubscription(client.node, JointState, Topic.JOINT_COMMANDS,
                                               COMMAND_QOS)

    def poll(self):
        """Take every command waiting; self, for chaining."""
        while (taken := self.subscription.take_with_info()) is not None:
            msg, info = taken
            index = {name: i for i, name in enumerate(msg.name)}
            stamp = msg.header.stamp
            self.entries.append(((time.time_ns(), stamp.sec * 1_000_000_000 + stamp.nanosec,
                                  info['source_timestamp'], info['received_timestamp']),
                                 (msg.position[index['rho1']], msg.position[index['rho2']])))
        return self

    def first_move_after(self, start_index):
        """The first entry from ``start_index`` on that differs from its predecessor."""
        entries = self.entries
        for k in range(max(start_index, 1), len(entries)):
            a, b = entries[k - 1][1], entries[k][1]
            if max(abs(a[0] - b[0]), abs(a[1] - b[1])) > MOVED:
                return entries[k]
        return None

    def at_rest(self):
        tail = self.poll().entries[-REST_COMMANDS:]
        return len(tail) == REST_COMMANDS and all(e[1] == tail[0][1] for e in tail)


LATENCIES = ('sent by trajectory_node (source timestamp)',
             "received by this client's middleware",
             'taken by this client',
             "by the command's stamp (its control cycle)")
SPLIT = ('ik_node (publish -> joint_setpoints sent)',
         'trajectory_node (joint_setpoints sent -> first moving command sent)',
         'publish -> guard_status sent')
# When the first moving command was sent, from its own stamp (negative: before
# the cycle it is for, as a new motion's first cycle runs on the setpoints'
# arrival; a regular tick sends a cycle from half a period before its stamp).
LEAD = 'first moving command sent - its stamp'



def target_latency(cell, stream, count, step):
    """Latencies (s) per kind (LATENCIES, SPLIT), the targets missed and their codes."""
    from diagnostic_msgs.msg import DiagnosticStatus
    from geometry_msgs.msg import PointStamped
    from trajectory_msgs.msg import JointTrajectory

    from pkm_control.ros.common import SETPOINT_QOS, STATUS_QOS
    client = cell.client
    setpoints = Arrivals(client, JointTrajectory, Topic.JOINT_SETPOINTS, SETPOINT_QOS)
    verdicts = Arrivals(client, DiagnosticStatus, Topic.GUARD_STATUS, STATUS_QOS)
    latencies = {label: [] for label in LATENCIES + SPLIT + (LEAD,)}
    missed_codes = []
    publisher = client.publisher(PointStamped, Topic.TOOL_TARGET, 10)
    area = cell.machine.work_area
    centre = np.array([0.5 * area.width, 0.5 * area.height])
    for k in range(count):
        wait_for(stream.at_rest, 10.0)
        time.sleep(0.05)
        x, y = centre + (0.5 * step if k % 2 else -0.5 * step, 0.0)
        msg = PointStamped()
        msg.header.frame_id = ''
        msg.point.x, msg.point.y = float(x), float(y)
        mark = len(stream.poll().entries)
        msg.header.stamp = client.node.get_clock().now().to_msg()
        published = time.time_ns()  # the system clock, as the middleware's stamps
        publisher.publish(msg)
        found = []
        if not wait_for(lambda: found.append(stream.poll().first_move_after(mark)) or found[-1],
                        5.0, 0.0005):
            last = verdicts.last
            missed_codes.append('no guard_status' if last is None else
                                next((kv.value for kv in last.values if kv.key == 'code'), '?'))
            continue
        (seen, stamp, sent, received), _ = found[-1]
        for label, ns in zip(LATENCIES, (sent, received, seen, stamp)):
            latencies[label].append(1e-9 * (ns - published))
        latencies[LEAD].append(1e-9 * (sent - stamp))
        window = setpoints.first_after(published)
        wait_for(lambda: verdicts.first_after(published) is not None, 1.0, 0.0005)
        answered = verdicts.first_after(published)
        if window is not None:
            latencies[SPLIT[0]].append(1e-9 * (window - published))
            latencies[SPLIT[1]].append(1e-9 * (sent - window))
        if answered is not None:
            latencies[SPLIT[2]].append(1e-9 * (answered - published))
    return latencies, missed_codes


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
    parser.add_argument('--executor', choices=EXECUTORS,
                        default=os.environ.get(EXECUTOR_ENV) or EXECUTORS[0],
                        help='what the nodes spin on (ros.common.make_executor)')
    args = parser.parse_args()
    os.environ[EXECUTOR_ENV] = args.executor  # the node processes inherit it
    cell = NodeSet(args.machine).start()
    try:
        cell.wait_ready()
        stream = Stream(cell.client)
        wait_for(lambda: len(stream.poll().entries) > 50, 10.0)
        print(f'{args.machine} node set on the {args.executor} executor, {os.cpu_count()} '
              f'cores, load average {os.getloadavg()[0]:.2f}')
        latencies, missed_codes = target_latency(cell, stream, args.targets, args.step)
        missed = len(missed_codes)
        print(f'tool_target published -> first moving joint_commands sample '
              f'({args.targets} targets, {args.step * 1e3:g} mm back and forth'
              f'{f", {missed} without a moving command in 5 s" if missed else ""}'
              f'{f" (guard_status codes {sorted(set(missed_codes))})" if missed else ""}):')
        for label in LATENCIES:
            print('  ' + summary(label, latencies[label]))
        first = latencies[LATENCIES[0]]
        if first:
            print(f'  the first target after start-up: {1e3 * first[0]:.2f} ms (sent)')
        print('  split, by the source timestamps:')
        for label in SPLIT:
            print('    ' + summary(label, latencies[label]))
        lead = sorted(1e3 * v for v in latencies[LEAD])
        if lead:
            print(f'  {LEAD}: min {lead[0]:.2f} ms, p50 {percentile(lead, 0.5):.2f} ms, '
                  f'max {lead[-1]:.2f} ms')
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
