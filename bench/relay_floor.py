"""The floor under ``bench/latency.py``: two relays that do nothing but pass a message on.

The latency that ``bench/latency.py`` measures (tool_target published -> the
first moving ``joint_commands`` sent) crosses two processes: ik_node, which
plans, and the trajectory node, which joins the motion.  This bench keeps
the hops and takes the work out.  Next to the orthoglide node set, at rest
on its simulated axes (so that the host carries the same load: two 1 kHz
control loops), it starts two relay processes built as the nodes are (rclpy,
:class:`~pkm_control.ros.common.LeanNode`, the executor of
:func:`~pkm_control.ros.common.make_executor`, raw subscriptions):

- the first takes a ``PointStamped`` and publishes a 4-knot
  ``JointTrajectory`` (the bytes of :class:`~pkm_control.ros.cdr.JointTrajectoryWriter`,
  the size of a 5 mm target's window), with the setpoints' QoS;
- the second, which also runs a 1 kHz timer that does nothing (the wake-ups
  of a control loop), takes it and publishes a ``JointState``
  (:class:`~pkm_control.ros.cdr.JointStateWriter`) with the commands' QoS.

It publishes ``--messages`` points, one each ``--gap`` s (as latency.py
sends a target once the motion before it has ended: about 0.3 s), and
prints, from the middleware's source timestamps on the system clock as
latency.py does: publish -> the first relay sent, the first sent -> the
second sent, and publish -> the second sent (the floor of the whole).

    .venv/bin/python bench/relay_floor.py [--messages 60] [--gap 0.3]
    .venv/bin/python bench/relay_floor.py --no-node-set   # the relays alone on the host

Prints figures, asserts nothing.  The machine is shared: figures vary with
the load; run it next to latency.py, interleaved, to compare.
"""

import argparse
import os
import subprocess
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

IN_TOPIC = 'relay_floor/target'
MID_TOPIC = 'relay_floor/setpoints'
OUT_TOPIC = 'relay_floor/commands'
JOINTS = ('rho1', 'rho2', 'z')
TICK_PERIOD = 1e-3  # s: the second relay's timer, as the trajectory node's control loop
READY_TIMEOUT = 30.0


def relay_node(role: str):
    """The node class of one relay ('first' or 'second')."""
    import numpy as np
    from geometry_msgs.msg import PointStamped
    from sensor_msgs.msg import JointState
    from trajectory_msgs.msg import JointTrajectory

    from pkm_control.ros.cdr import JointStateWriter, JointTrajectoryWriter
    from pkm_control.ros.common import COMMAND_QOS, SETPOINT_QOS, LeanNode

    class Relay(LeanNode):
        def __init__(self):
            super().__init__(f'relay_{role}')
            if role == 'first':
                writer = JointTrajectoryWriter(JOINTS)
                times = np.array([0.0, 0.08, 0.24, 0.32])
                knots = np.zeros((4, len(JOINTS)))
                publisher = self.create_publisher(JointTrajectory, MID_TOPIC, SETPOINT_QOS)
                in_type, in_topic, in_qos = PointStamped, IN_TOPIC, 10

                def on_message(_data):
                    publisher.publish(writer.serialise(times, knots, knots, knots))
            else:
                writer = JointStateWriter(JOINTS)
                position = velocity = np.zeros(len(JOINTS))
                publisher = self.create_publisher(JointState, OUT_TOPIC, COMMAND_QOS)
                in_type, in_topic, in_qos = JointTrajectory, MID_TOPIC, SETPOINT_QOS
                self.create_timer(TICK_PERIOD, lambda: None)

                def on_message(_data):
                    publisher.publish(writer.serialise(time.time_ns(), position, velocity))
            self.create_subscription(in_type, in_topic, on_message, in_qos, raw=True)
    return Relay


def measure(count: int, gap: float) -> dict:
    """Source timestamps (system ns) per message: published, first relay sent, second sent."""
    import rclpy
    from geometry_msgs.msg import PointStamped
    from sensor_msgs.msg import JointState
    from trajectory_msgs.msg import JointTrajectory

    from pkm_control.ros.common import COMMAND_QOS, SETPOINT_QOS
    from pkm_control.tools.testing import wait_for
    rclpy.init()
    node = rclpy.create_node('relay_floor_client')
    mid, out = [], []
    node.create_subscription(JointTrajectory, MID_TOPIC,
                             lambda _m, info: mid.append(info['source_timestamp']),
                             SETPOINT_QOS, raw=True)
    node.create_subscription(JointState, OUT_TOPIC,
                             lambda _m, info: out.append(info['source_timestamp']),
                             COMMAND_QOS, raw=True)
    publisher = node.create_publisher(PointStamped, IN_TOPIC, 10)
    executor = rclpy.executors.SingleThreadedExecutor()
    executor.add_node(node)

    def spin_until(condition, timeout):
        return wait_for(lambda: executor.spin_once(timeout_sec=0.0005) or condition(), timeout,
                        0.0)

    def answered():
        return len(out) > len(published) - 1 and len(mid) > len(published) - 1

    # Both relays matched end to end: a message goes through.
    published = []
    ready = time.monotonic() + READY_TIMEOUT
    while time.monotonic() < ready and not out:
        publisher.publish(PointStamped())
        spin_until(lambda: bool(out), 0.5)
    if not out:
        raise RuntimeError(f'the relays did not answer within {READY_TIMEOUT:g} s')
    spin_until(lambda: False, 0.5)
    mid.clear()
    out.clear()
    for _ in range(count):
        spin_until(lambda: False, gap)
        published.append(time.time_ns())  # the system clock, as the middleware's stamps
        publisher.publish(PointStamped())
        if not spin_until(answered, 5.0):
            raise RuntimeError(f'message {len(published)} not relayed within 5 s')
    executor.shutdown()
    node.destroy_node()
    rclpy.try_shutdown()
    return {'published': published, 'first': mid[:count], 'second': out[:count]}


def main():
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--messages', type=int, default=60)
    parser.add_argument('--gap', type=float, default=0.3, help='s between two messages')
    parser.add_argument('--no-node-set', action='store_true',
                        help='the relays alone, without the node set beside them')
    parser.add_argument('--relay', choices=('first', 'second'), help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.relay:
        from pkm_control.ros.common import run_node
        sys.exit(run_node(relay_node(args.relay), f'relay_{args.relay}'))
    from pkm_control.ros.common import EXECUTOR_ENV, EXECUTORS
    from pkm_control.tools.testing import NodeSet
    sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
    from latency import summary  # the same percentiles and line as latency.py's

    def spans(starts, ends):
        return [1e-9 * (b - a) for a, b in zip(starts, ends)]
    cell = None if args.no_node_set else NodeSet('orthoglide').start()
    relays = []
    try:
        if cell is not None:
            cell.wait_ready()
        relays = [subprocess.Popen([sys.executable, os.path.abspath(__file__), '--relay', role])
                  for role in ('first', 'second')]
        stamps = measure(args.messages, args.gap)
        beside = 'beside the orthoglide node set at rest' if cell else 'alone'
        print(f'two relays on the {os.environ.get(EXECUTOR_ENV) or EXECUTORS[0]} executor, '
              f'{beside}, {os.cpu_count()} cores, load average {os.getloadavg()[0]:.2f}; '
              f'a message each {args.gap:g} s:')
        pub, first, second = stamps['published'], stamps['first'], stamps['second']
        print('  ' + summary('publish -> the first relay sent', spans(pub, first)))
        print('  ' + summary('the first sent -> the second sent', spans(first, second)))
        print('  ' + summary('publish -> the second sent (the floor)', spans(pub, second)))
    finally:
        for relay in relays:
            relay.send_signal(2)  # SIGINT: run_node stops and shuts down cleanly
        for relay in relays:
            try:
                relay.wait(10.0)
            except subprocess.TimeoutExpired:
                relay.kill()
        if cell is not None:
            cell.stop()


if __name__ == '__main__':
    main()
