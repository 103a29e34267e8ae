"""Achieved control rate, period jitter and CPU per tick of trajectory_node.

Starts sim_axes_node, ik_node and trajectory_node (orthoglide preset's
parameter file; trajectory_node at each ``--rates`` value) as separate
processes, sends a tool path (a 24-gon, twice round) to ik_node so that
the trajectory node tracks a real setpoint with the simulated drives
closing the loop, and for ``--seconds`` records:

- control cycles per second (from the stamps of the received commands:
  whole periods, catch-up cycles included), timer ticks per second and
  commands received per second;
- the node's own loop timing (``/diagnostics``, one summary per second):
  timer period p50 / median window, p99 and max / worst window, and the
  thread CPU time per tick;
- joint_commands as received by this client: inter-arrival p50 / p99 / max
  (timer jitter plus transport);
- the node process's CPU time (/proc/<pid>/stat) per control cycle (from
  trajectory_status ``cycles``, +-2 %: sampled at 10 Hz) and as a share of
  one core: everything, joint_states intake at the sim's 1 kHz included.

    .venv/bin/python bench/trajectory_rate.py [--rates 500 1000] [--seconds 6]

The machine is shared: figures vary with the load (printed with them).
"""

import argparse
import math
import os
import statistics
import sys
import threading
import time

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, REPO)
os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
if not os.environ.get('ROS_DOMAIN_ID'):  # one no other run on the host holds
    from pkm_control.tools.testing.plugin import claim_ros_domain  # noqa: E402
    os.environ['ROS_DOMAIN_ID'] = str(claim_ros_domain(101, 200))
if not os.environ.get('ROS_LOG_DIR'):
    import tempfile
    os.environ['ROS_LOG_DIR'] = tempfile.mkdtemp(prefix='pkm_bench_ros_log_')

from pkm_control.tools.testing import NodeProcess, RosClient, wait_for  # noqa: E402

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus  # noqa: E402
from geometry_msgs.msg import PointStamped, PoseStamped  # noqa: E402
from nav_msgs.msg import Path  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402

from pkm_control.contract import Topic, TrajectoryState  # noqa: E402
from pkm_control.contract import TrajectoryKey as Key  # noqa: E402
from pkm_control.machine import preset_machine  # noqa: E402
from pkm_control.ros.common import STATUS_QOS, STREAM_QOS, machine_params  # noqa: E402

CLOCK_TICKS = os.sysconf('SC_CLK_TCK')


def cpu_seconds(pid):
    with open(f'/proc/{pid}/stat') as handle:
        fields = handle.read().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / CLOCK_TICKS  # utime + stime


def percentile(values, q):
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, int(q * len(ordered)))]


def circle_path(stamp, centre=(0.5, 0.5), radius=0.3, samples=24, loops=2):
    msg = Path()
    msg.header.stamp = stamp
    for k in range(samples * loops + 1):
        angle = 2.0 * math.pi * k / samples
        pose = PoseStamped()
        pose.header = msg.header
        pose.pose.position.x = centre[0] + radius * math.cos(angle)
        pose.pose.position.y = centre[1] + radius * math.sin(angle)
        pose.pose.orientation.w = 1.0
        msg.poses.append(pose)
    return msg


class Bench:
    def __init__(self, rate):
        params = machine_params('orthoglide')
        self.nodes = [
            NodeProcess('sim_axes_node', ros_args=params),
            NodeProcess('ik_node', ros_args=params),
            NodeProcess('trajectory_node', ros_args=[
                *params, '-p', f'trajectory_node:control_rate:={float(rate)}']),
        ]
        self.trajectory = self.nodes[2]
        self.client = RosClient('trajectory_rate_bench')
        node = self.client.node
        self.lock = threading.Lock()
        self.arrivals = []
        self.stamps = []
        self.period_ns = int(round(1e9 / rate))
        self.recording = False
        node.create_subscription(JointState, Topic.JOINT_COMMANDS, self._on_command, STREAM_QOS)
        self.status = self.client.recorder(DiagnosticStatus, Topic.TRAJECTORY_STATUS, STATUS_QOS)
        self.guard = self.client.recorder(DiagnosticStatus, Topic.GUARD_STATUS, STATUS_QOS)
        self.diagnostics = []
        node.create_subscription(DiagnosticArray, Topic.DIAGNOSTICS, self._on_diagnostics, 10)
        self.paths = node.create_publisher(Path, Topic.TOOL_PATH, 10)
        # ik_node talks on tool_state once it knows where the tool is.
        self.tool_states = self.client.recorder(PointStamped, Topic.TOOL_STATE, STREAM_QOS)

    def _on_command(self, msg):
        if self.recording:
            with self.lock:
                self.arrivals.append(time.monotonic())
                self.stamps.append(msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec)

    def _on_diagnostics(self, msg):
        for status in msg.status:
            if status.name == 'trajectory_node' and self.recording:
                self.diagnostics.append({kv.key: kv.value for kv in status.values})

    def values(self):
        return {kv.key: kv.value for kv in self.status[-1].values} if self.status else {}

    def run(self, seconds):
        ready = wait_for(lambda: self.values().get(Key.FEEDBACK_OK) == 'true'
                         and self.paths.get_subscription_count() > 0
                         and len(self.tool_states) > 0, 60.0)
        if not ready:
            raise RuntimeError('nodes not ready:\n' + '\n'.join(n.output()[-1500:]
                                                                 for n in self.nodes))
        self.paths.publish(circle_path(self.client.node.get_clock().now().to_msg()))
        if not wait_for(lambda: self.values().get(Key.STATE) == TrajectoryState.MOVING, 30.0):
            verdicts = [s.message for s in self.guard]
            raise RuntimeError(f'no motion; guard said {verdicts}; '
                               f'trajectory_status {self.values()}')
        moving_from = time.monotonic()
        pid = self.trajectory.proc.pid
        cpu_start, cycles_start = cpu_seconds(pid), int(self.values()[Key.CYCLES])
        self.recording = True
        start = time.monotonic()
        time.sleep(seconds)
        self.recording = False
        elapsed = time.monotonic() - start
        cpu_end, cycles_end = cpu_seconds(pid), int(self.values()[Key.CYCLES])
        still_moving = self.values().get(Key.STATE) == TrajectoryState.MOVING
        with self.lock:
            arrivals, stamps = list(self.arrivals), list(self.stamps)
        # Cycles between the first and last received sample, from their stamps
        # (exact multiples of the period), per second of arrival time.
        stamp_cycles = (stamps[-1] - stamps[0]) / self.period_ns
        cycle_rate = stamp_cycles / (arrivals[-1] - arrivals[0])
        gaps = [b - a for a, b in zip(arrivals, arrivals[1:])]
        windows = [d for d in self.diagnostics if Key.PERIOD_P50 in d]
        cycles = cycles_end - cycles_start
        return {
            'elapsed': elapsed, 'moving_whole_window': still_moving,
            'moving_for': time.monotonic() - moving_from,
            'received_rate': len(arrivals) / elapsed,
            'arrival_p50': percentile(gaps, 0.5), 'arrival_p99': percentile(gaps, 0.99),
            'arrival_max': max(gaps),
            'node_rate': statistics.mean(float(d[Key.MEASURED_RATE]) for d in windows),
            'period_p50': statistics.median(float(d[Key.PERIOD_P50]) for d in windows),
            'period_p99': max(float(d[Key.PERIOD_P99]) for d in windows),
            'period_max': max(float(d[Key.PERIOD_MAX]) for d in windows),
            'tick_p50': statistics.median(float(d[Key.TICK_TIME_P50]) for d in windows),
            'tick_p99': max(float(d[Key.TICK_TIME_P99]) for d in windows),
            'tick_max': max(float(d[Key.TICK_TIME_MAX]) for d in windows),
            'cycles_rate': cycle_rate,
            'cpu_per_cycle': (cpu_end - cpu_start) / cycles,
            'cpu_share': (cpu_end - cpu_start) / elapsed,
            'windows': len(windows),
            'catch_up_cycles': int(self.values()[Key.CATCH_UP_CYCLES]),
            'skipped_time': float(self.values()[Key.SKIPPED_TIME]),
            'following_error_max': float(self.values()[Key.FOLLOWING_ERROR_MAX]),
            'contour_error_max': float(self.values()[Key.CONTOUR_ERROR_MAX]),
        }

    def close(self):
        self.client.close()
        for node in reversed(self.nodes):
            node.stop()


def main():
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--rates', type=float, nargs='+', default=[500.0, 1000.0])
    parser.add_argument('--seconds', type=float, default=6.0)
    options = parser.parse_args()
    machine = preset_machine('orthoglide')
    print(f'machine {machine.describe()}')
    print(f'{os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.2f} at start; '
          f'sim_axes_node + ik_node + trajectory_node; tool path: 24-gon r = 0.3 m, twice')
    for rate in options.rates:
        bench = Bench(rate)
        try:
            r = bench.run(options.seconds)
        finally:
            bench.close()
        us = 1e6
        print(f'\ncontrol_rate {rate:g} Hz ({r["elapsed"]:.1f} s, {r["windows"]} 1-s windows, '
              f'tracking the whole window: {r["moving_whole_window"]}, load '
              f'{os.getloadavg()[0]:.2f})')
        print(f'  achieved: {r["cycles_rate"]:.1f} control cycles/s, timer {r["node_rate"]:.1f} '
              f'ticks/s, {r["received_rate"]:.1f} joint_commands/s received')
        print(f'  timer period  p50 {r["period_p50"] * us:8.1f} us  p99 '
              f'{r["period_p99"] * us:8.1f} us  max {r["period_max"] * us:8.1f} us   '
              f'(nominal {us / rate:.1f} us)')
        print(f'  arrivals      p50 {r["arrival_p50"] * us:8.1f} us  p99 '
              f'{r["arrival_p99"] * us:8.1f} us  max {r["arrival_max"] * us:8.1f} us   '
              f'(at this client, with transport)')
        print(f'  tick CPU      p50 {r["tick_p50"] * us:8.1f} us  p99 {r["tick_p99"] * us:8.1f}'
              f' us  max {r["tick_max"] * us:8.1f} us')
        print(f'  CPU {r["cpu_per_cycle"] * us:.1f} us per cycle (process total incl. '
              f'subscriptions and status), {100 * r["cpu_share"]:.1f} % of one core')
        print(f'  catch-up cycles so far {r["catch_up_cycles"]}, skipped {r["skipped_time"]:g} s,'
              f' following error max {r["following_error_max"] * 1e6:.1f} um, contour error '
              f'max {r["contour_error_max"] * 1e6:.1f} um')


if __name__ == '__main__':
    main()
