"""Fixed costs of the nodes' plumbing, in one process: an executor wake-up, a log line, a take.

What each node pays around its own work, whatever the request:

1. ``SingleThreadedExecutor.spin_once(timeout_sec=0)`` on ik_node and on the
   trajectory node with nothing to do (the wait set built, waited on, looked
   through): as shipped (``ros.common.LeanNode``), and with
   rclpy's default QoS event handlers on every publisher and subscription;
2. one log line from five frames down (as in a request handler): rclpy's
   ``logger.info`` against ``ros.common.log_line``;
3. five ``joint_states`` waiting, taken as messages, against taken
   serialised with only the newest read (ros.cdr.JointStateReader: ik_node's feedback);
4. a ``joint_setpoints`` of 4, 500 and 5000 knots read into the lists the
   follower takes: rclpy's deserialisation, against the trajectory node's
   ``ros.setpoint_intake.read_setpoint`` (numpy views of the CDR bytes);
5. a ``joint_commands`` and a ``joint_setpoints`` of 4, 500 and 5000 knots
   made into the bytes a publish sends: built as rclpy messages and
   serialised by rclpy (the work ``publish(msg)`` does), against the
   nodes' writers (``ros.cdr``: ``JointStateWriter``,
   ``JointTrajectoryWriter``);
6. ik_node's answer to a ``tool_target`` 5 mm from the work area's centre
   (back and forth, the orthoglide with its Z slide, feedback made up, no
   follower: a publish reaches nobody): from the request to the setpoints'
   publish, the guard's plan within it, and the whole answer; back to
   back, then each after the process slept :data:`ASLEEP` (the caches
   then hold other work, as in a node that waits for its next request);
7. the trajectory node's answer to that target's ``joint_setpoints``
   (``setpoint_source`` any, the follower at rest and fed): from the
   callback to the first command's publish, and the whole callback; back
   to back, then each after :data:`ASLEEP` of control ticks (as in the
   node, whose loop runs while it waits for a motion);
8. the trajectory node's pairing check of a setpoint (``ros.pairing``:
   the ROS graph's publishers of ``joint_setpoints``, here one node named
   ik_node in this process), back to back and each after :data:`ASLEEP`
   asleep: the real node makes it for every setpoint it receives, a part
   the bench above leaves out (``setpoint_source`` any).

    .venv/bin/python bench/node_overhead.py [--repeat 300]

Prints p50 per call, asserts nothing.  The machine is shared: figures vary
with the load.
"""

import argparse
import os
import statistics
import sys
import time

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, REPO)
if not os.environ.get('ROS_DOMAIN_ID'):  # one no other run on the host holds
    from pkm_control.tools.testing.plugin import claim_ros_domain  # noqa: E402
    os.environ['ROS_DOMAIN_ID'] = str(claim_ros_domain(101, 200))

from pkm_control.tools.testing.plugin import isolate_ros_environment  # noqa: E402

isolate_ros_environment()


def median_us(seconds) -> float:
    """The median of durations in s, in us."""
    return 1e6 * statistics.median(seconds)


def p50_us(func, repeat: int) -> float:
    """The median time of ``repeat`` calls of ``func`` (us)."""
    times = []
    for _ in range(repeat):
        began = time.perf_counter()
        func()
        times.append(time.perf_counter() - began)
    return median_us(times)


def with_default_event_handlers(node_class):
    """``node_class`` with rclpy's own create_publisher / create_subscription."""
    from rclpy.node import Node

    class Defaults(node_class):
        create_publisher = Node.create_publisher
        create_subscription = Node.create_subscription
    Defaults.__name__ = node_class.__name__
    return Defaults


def wake_ups(repeat: int) -> None:
    from rclpy.executors import SingleThreadedExecutor

    from pkm_control.ros.ik_node import IkNode
    from pkm_control.ros.trajectory_node import TrajectoryNode
    print('spin_once(timeout_sec=0), nothing to do:')
    for node_class in (IkNode, TrajectoryNode):
        for label, cls in (('as shipped', node_class),
                           ("with rclpy's default event handlers",
                            with_default_event_handlers(node_class))):
            node = cls()
            executor = SingleThreadedExecutor()
            executor.add_node(node)
            waitables = len(list(node.waitables))
            cost = p50_us(lambda: executor.spin_once(timeout_sec=0.0), repeat)
            print(f'  {node_class.__name__} {label} ({waitables} waitables): {cost:.0f} us')
            executor.remove_node(node)
            executor.shutdown()
            node.destroy_node()


def log_lines(repeat: int) -> None:
    from rclpy.logging import LoggingSeverity
    from rclpy.node import Node

    from pkm_control.ros.common import log_line
    node = Node('bench_log_line')
    logger = node.get_logger()
    logger.set_level(LoggingSeverity.INFO)

    def down(depth, func):
        return func() if depth == 0 else down(depth - 1, func)
    text = 'tool_target #1 accepted (planned in 0.001 s, 1 poses, 1 windows): a line'
    # The lines go to the console: stderr is sent away while they are timed.
    saved = os.dup(2)
    with open(os.devnull, 'w') as null:
        os.dup2(null.fileno(), 2)
        try:
            rclpy_cost = p50_us(lambda: down(5, lambda: logger.info(text)), repeat)
            ours = p50_us(lambda: down(5, lambda: log_line(logger, LoggingSeverity.INFO, text)),
                          repeat)
        finally:
            os.dup2(saved, 2)
            os.close(saved)
    print(f'one log line, five frames down: logger.info {rclpy_cost:.0f} us, log_line '
          f'{ours:.0f} us')
    node.destroy_node()


def feedback_takes(repeat: int) -> None:
    from rclpy.node import Node
    from sensor_msgs.msg import JointState

    from pkm_control.ros.cdr import JointStateReader
    from pkm_control.ros.common import STREAM_QOS, PolledSubscription
    from pkm_control.ros.ik_node import FEEDBACK_QOS
    reader = JointStateReader()
    node = Node('bench_feedback_take')
    publisher = node.create_publisher(JointState, 'bench_joint_states', STREAM_QOS)
    as_messages = PolledSubscription(node, JointState, 'bench_joint_states', FEEDBACK_QOS)
    serialised = PolledSubscription(node, JointState, 'bench_joint_states', FEEDBACK_QOS,
                                    raw=True)
    time.sleep(0.5)  # matched
    msg = JointState(name=['rho1', 'rho2', 'z'], position=[0.5, 0.5, 0.0],
                     velocity=[0.0, 0.0, 0.0])
    message_costs, raw_costs = [], []
    for _ in range(repeat):
        for _ in range(FEEDBACK_QOS.depth):
            publisher.publish(msg)
        time.sleep(0.002)
        began = time.perf_counter()
        as_messages.take_all()
        message_costs.append(time.perf_counter() - began)
        began = time.perf_counter()
        taken = serialised.take_all()
        reader.read(taken[-1][0])
        raw_costs.append(time.perf_counter() - began)
    print(f'{FEEDBACK_QOS.depth} joint_states waiting: taken as messages '
          f'{median_us(message_costs):.0f} us, serialised with the newest read by '
          f'JointStateReader '
          f'{median_us(raw_costs):.0f} us')
    node.destroy_node()


def setpoint_reads(repeat: int) -> None:
    from builtin_interfaces.msg import Duration
    from rclpy.serialization import deserialize_message, serialize_message
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

    from pkm_control.ros.setpoint_intake import read_setpoint, setpoint_from_message
    figures = []
    for knots in (4, 500, 5000):
        msg = JointTrajectory(joint_names=['rho1', 'rho2', 'z'])
        msg.points = [JointTrajectoryPoint(
            positions=[0.5 + 1e-4 * k, 0.5, 0.0], velocities=[0.01, 0.0, 0.0],
            accelerations=[0.0, 0.0, 0.0], time_from_start=Duration(nanosec=2_000_000 * k))
            for k in range(knots)]
        data = serialize_message(msg)
        count = max(5, repeat // max(1, knots // 50))
        def by_rclpy():
            return setpoint_from_message(deserialize_message(data, JointTrajectory))
        rclpy_us = p50_us(by_rclpy, count)
        figures.append(f'{knots} knots: rclpy {rclpy_us:.0f} us, read_setpoint '
                       f'{p50_us(lambda: read_setpoint(data), count):.0f} us')
    print(f'a joint_setpoints read into the follower\'s lists: {"; ".join(figures)}')


def message_writes(repeat: int) -> None:
    import math

    import numpy as np
    from builtin_interfaces.msg import Duration, Time
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import JointState
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

    from pkm_control.ros.cdr import JointStateWriter, JointTrajectoryWriter
    names = ['rho1', 'rho2', 'z']
    msg = JointState(name=names)
    position, velocity = (0.5, 0.5, 0.0), (0.01, 0.0, 0.0)

    def command_by_rclpy():
        msg.header.stamp = Time(sec=1, nanosec=2_000_000)
        msg.position, msg.velocity = list(position), list(velocity)
        return serialize_message(msg)
    writer = JointStateWriter(names)
    print(f'a joint_commands made into bytes: rclpy {p50_us(command_by_rclpy, repeat):.0f} us, '
          f'JointStateWriter '
          f'{p50_us(lambda: writer.serialise(1_002_000_000, position, velocity), repeat):.1f} us')
    figures = []
    trajectory_writer = JointTrajectoryWriter(names)
    for knots in (4, 500, 5000):
        times = 2e-3 * np.arange(knots)
        positions = np.column_stack([0.5 + 1e-4 * np.arange(knots), np.full(knots, 0.5),
                                     np.zeros(knots)])
        velocities, accelerations = np.full((knots, 3), 0.01), np.zeros((knots, 3))

        def by_rclpy():  # what ik_node did: a message of point objects, then rclpy's CDR
            setpoints = JointTrajectory(joint_names=names)
            points = []
            for t, q, v, a in zip(times.tolist(), positions.tolist(), velocities.tolist(),
                                  accelerations.tolist()):
                sec = math.floor(t)
                points.append(JointTrajectoryPoint(
                    positions=q, velocities=v, accelerations=a, time_from_start=Duration(
                        sec=sec, nanosec=min(round((t - sec) * 1e9), 999_999_999))))
            setpoints.points = points
            return serialize_message(setpoints)
        count = max(5, repeat // max(1, knots // 50))
        rclpy_us = p50_us(by_rclpy, count)
        ours_us = p50_us(lambda: trajectory_writer.serialise(times, positions, velocities,
                                                             accelerations), count)
        figures.append(f'{knots} knots: rclpy {rclpy_us:.0f} us, JointTrajectoryWriter '
                       f'{ours_us:.0f} us')
    print(f'a joint_setpoints made into bytes: {"; ".join(figures)}')


#: How long (s) the process sleeps before each timed answer in the second
#: run: a request after the motion before it, as in ``bench/latency.py``.
ASLEEP = 0.05


def target_request(repeat: int) -> None:
    import numpy as np
    from geometry_msgs.msg import PointStamped

    from pkm_control import kinematics as kin
    from pkm_control.contract import GuardRequest
    from pkm_control.ros import ik_node as module
    node = module.IkNode()
    node._follower_matched = lambda: True  # no follower in this process
    node.not_homed = ''
    area = node.guard.machine.work_area
    centre = np.array([area.width / 2, area.height / 2])
    sliders, _ = kin.inverse_kinematics(node.guard.machine.geometry, area.to_base(centre))
    joints = np.append(sliders, 0.0)
    published, plans, setpoints = [], [], []
    publish = node._publish_windows
    node.setpoint_publisher.publish = setpoints.append  # no follower here: kept for the next

    def publish_windows(windows):
        publish(windows)
        published.append(time.perf_counter())
    node._publish_windows = publish_windows
    plan = node.guard.plan

    def timed_plan(*args, **kwargs):
        began = time.perf_counter()
        verdict = plan(*args, **kwargs)
        plans.append(time.perf_counter() - began)
        return verdict
    node.guard.plan = timed_plan
    msg = PointStamped()

    def answers(count, asleep):
        to_publish, whole, planned = [], [], len(plans)
        for k in range(count + 50):  # the first 50 not counted
            node.feedback = (module._now(), joints.copy(), None)
            node.feed, node.motion, node.jogging = None, module.MotionWatch(module._now), False
            msg.point.x, msg.point.y = float(centre[0] + (0.0025 if k % 2 else -0.0025)), \
                float(centre[1])
            if k >= 50 and asleep:
                time.sleep(asleep)
            began = time.perf_counter()
            node._request(GuardRequest.TOOL_TARGET, module.target_request, msg)
            if k >= 50:
                to_publish.append(published[-1] - began)
                whole.append(time.perf_counter() - began)
        return (f'to the setpoints\' publish {median_us(to_publish):.0f} us, of which the '
                f'guard\'s plan {median_us(plans[planned + 50:]):.0f} us; the whole answer '
                f'{median_us(whole):.0f} us')
    print(f'ik_node, a 5 mm tool_target: back to back: {answers(repeat, 0.0)}')
    print(f'  each after {1e3 * ASLEEP:.0f} ms asleep: {answers(max(20, repeat // 4), ASLEEP)}')
    node.destroy_node()
    return joints, setpoints[-2:]


def setpoint_answer(repeat: int, joints, setpoints) -> None:
    import numpy as np
    from rclpy.parameter import Parameter

    from pkm_control.ros.cdr import JointStateReader, JointStateWriter
    from pkm_control.ros.trajectory_node import TrajectoryNode
    from pkm_control.runtime.follower import TrajectoryFollower
    # Any publisher: ik_node's setpoints come from this process, not over DDS.
    node = TrajectoryNode(parameter_overrides=[Parameter('setpoint_source', value='*')])
    state = JointStateReader().read(JointStateWriter(node.joint_names).serialise(
        1, joints.tolist(), [0.0] * len(joints)))
    sent = []
    publish = node.command_publisher.publish

    def publish_command(data):
        sent.append(time.perf_counter())
        publish(data)
    node.command_publisher.publish = publish_command

    rng = np.random.default_rng(1)

    def answers(count, ticking):
        to_command, whole = [], []
        for k in range(count + 30):  # the first 30 not counted
            node.follower = TrajectoryFollower(node.follower.config)  # at rest, fed
            node._on_joint_states(state, node._now())
            node.follower.set_referenced(node._now(), '')
            node._control()
            period = node.period_ns * 1e-9
            end = time.perf_counter() + (ticking if k >= 30 else 0.0)
            while time.perf_counter() < end:  # the control loop's ticks meanwhile
                time.sleep(period)
                node._control()
            if ticking:  # the setpoint comes between two ticks
                time.sleep(period * float(rng.uniform(0.1, 0.9)))
            before, began = len(sent), time.perf_counter()
            node._on_setpoint_data(setpoints[k % 2])
            done = time.perf_counter()
            while len(sent) == before:  # its first command left for the next tick
                time.sleep(period / 10)
                node._control()
            if k >= 30:
                to_command.append(sent[before] - began)
                whole.append(done - began)
        return (f'to the first command\'s publish {median_us(to_command):.0f} us; the whole '
                f'callback {median_us(whole):.0f} us')
    print(f'trajectory_node, that target\'s joint_setpoints: back to back: {answers(repeat, 0.0)}')
    print(f'  each after {1e3 * ASLEEP:.0f} ms of control ticks: '
          f'{answers(max(20, repeat // 4), ASLEEP)}')
    node.destroy_node()


def pairing_checks(repeat: int) -> None:
    import rclpy
    from trajectory_msgs.msg import JointTrajectory

    from pkm_control.contract import Topic
    from pkm_control.ros.common import SETPOINT_QOS
    from pkm_control.ros.pairing import SetpointSource
    source_node = rclpy.create_node('ik_node')
    node = rclpy.create_node('trajectory_node')
    try:
        source_node.create_publisher(JointTrajectory, Topic.JOINT_SETPOINTS, SETPOINT_QOS)
        source = SetpointSource(node, Topic.JOINT_SETPOINTS, 'ik_node')
        deadline = time.monotonic() + 5.0
        while source.check().reason is not None and time.monotonic() < deadline:
            time.sleep(0.01)
        pairing = source.check()
        if pairing.reason is not None:
            print(f'pairing check: not paired after 5 s ({pairing.reason})')
            return

        def asleep():
            time.sleep(ASLEEP)
            began = time.perf_counter()
            source.check()
            return time.perf_counter() - began
        cold = [asleep() for _ in range(max(20, repeat // 10))]
        print(f'the pairing check of a setpoint (ros.pairing): back to back '
              f'{p50_us(source.check, repeat):.0f} us; each after {1e3 * ASLEEP:.0f} ms asleep '
              f'{median_us(cold):.0f} us')
    finally:
        node.destroy_node()
        source_node.destroy_node()


def main():
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--repeat', type=int, default=300)
    args = parser.parse_args()
    import rclpy
    config = os.path.join(REPO, 'config')
    rclpy.init(args=['--ros-args', '--params-file', os.path.join(config, 'common.yaml'),
                     '--params-file', os.path.join(config, 'orthoglide.yaml')])
    try:
        print(f'{os.cpu_count()} cores, load average {os.getloadavg()[0]:.2f}')
        wake_ups(args.repeat)
        log_lines(args.repeat)
        feedback_takes(args.repeat)
        setpoint_reads(args.repeat)
        message_writes(args.repeat)
        setpoint_answer(args.repeat, *target_request(args.repeat))
        pairing_checks(args.repeat)
    finally:
        rclpy.try_shutdown()


if __name__ == '__main__':
    main()
