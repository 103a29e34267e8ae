"""Cost of the simulated drives, and the node's achieved joint_states rate.

Library: microseconds per fixed integration step (both sliders, a new
command every millisecond) for each drive model, per feedback sample, and
the share of one core the defaults need in real time (2 kHz steps, 1 kHz
feedback).  With ``--node``: starts sim_axes_node (orthoglide preset) as
its own process, records joint_states for ``--seconds``, and prints the
achieved rate, the inter-arrival jitter (p50, p99, max) and the node's CPU
use.

    .venv/bin/python bench/sim_axes.py [--node] [--seconds 5] [--rate 1000]
"""

import argparse
import os
import statistics
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from pkm_control.runtime.drives import MODELS, DriveConfig, Faults, SimAxes  # noqa: E402


def bench_library(model_time=2.0):
    for model in MODELS:
        config = DriveConfig(joint_range=1.0, model=model)
        sim = SimAxes(config, (0.5, 0.5))
        dt = config.integration_step
        start = time.perf_counter()
        t = 0.0
        while t < model_time:
            t += 1.0e-3
            sim.set_command((0.5 + 0.1 * t, 0.5 - 0.1 * t), (0.1, -0.1), now=t)
            sim.advance(t)
        steps = round(sim.time / dt)  # set_command advances too
        step_us = (time.perf_counter() - start) / steps * 1e6
        sim.set_faults(Faults(feedback_delay=0.01))
        start = time.perf_counter()
        for _ in range(20000):
            sim.feedback()
        feedback_us = (time.perf_counter() - start) / 20000 * 1e6
        share = (step_us / dt + feedback_us * 1000.0) * 1e-6
        print(f'{model:13s} {step_us:6.2f} us/step (incl. commands at 1 kHz), '
              f'{feedback_us:5.2f} us/feedback, real-time share of a core at the defaults '
              f'{100 * share:4.1f} %')


def bench_node(seconds, rate):
    import rclpy  # noqa: F401 - fail early without ROS
    from sensor_msgs.msg import JointState

    from pkm_control.tools.testing import NodeProcess, RosClient, wait_for

    from pkm_control.ros.common import STREAM_QOS, machine_params

    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    # The node's own section of the YAML is only overridden node-qualified.
    node = NodeProcess('sim_axes_node', ros_args=[*machine_params('orthoglide'),
                                                  '-p', f'sim_axes_node:rate:={float(rate)}'])
    client = RosClient('sim_axes_bench')
    arrivals = []
    client.node.create_subscription(JointState, 'joint_states',
                                    lambda msg: arrivals.append(time.monotonic()), STREAM_QOS)
    try:
        if not wait_for(lambda: len(arrivals) > 100, 30.0):
            print('no joint_states:\n' + node.output())
            return
        ticks = os.sysconf('SC_CLK_TCK')

        def cpu():
            with open(f'/proc/{node.proc.pid}/stat') as handle:
                fields = handle.read().rsplit(')', 1)[1].split()
            return (int(fields[11]) + int(fields[12])) / ticks

        first, cpu0, t0 = len(arrivals), cpu(), time.monotonic()
        wait_for(lambda: time.monotonic() - t0 >= seconds, seconds + 5.0)
        elapsed, cpu1, window = time.monotonic() - t0, cpu(), arrivals[first:]
        gaps = sorted((b - a) * 1e3 for a, b in zip(window, window[1:]))
        print(f'node: {len(window) / elapsed:.1f} Hz received over {elapsed:.1f} s '
              f'(configured {rate:g}), inter-arrival p50 {statistics.median(gaps):.3f} ms, '
              f'p99 {gaps[int(0.99 * len(gaps))]:.3f} ms, max {gaps[-1]:.3f} ms, '
              f'node CPU {100 * (cpu1 - cpu0) / elapsed:.1f} % of a core')
    finally:
        client.close()
        node.stop()


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--node', action='store_true', help='also run the node over DDS')
    parser.add_argument('--seconds', type=float, default=5.0)
    parser.add_argument('--rate', type=float, default=1000.0,
                        help='joint_states rate for --node (Hz, default 1000)')
    args = parser.parse_args()
    bench_library()
    if args.node:
        bench_node(args.seconds, args.rate)


if __name__ == '__main__':
    main()
