"""CPU share of each node of an idle node set: what the machine pays before any motion.

Starts the orthoglide node set on simulated axes (the pkm_control test
plugin's :class:`~pkm_control.tools.testing.NodeSet`), lets it settle for
``--settle`` s, then reads each process's CPU time (/proc/<pid>/stat, user
+ system) over ``--seconds`` s and prints it as a share of one core.  At
rest the nodes still run their loops: the simulated axes publish
joint_states at the machine file's rate, the trajectory node commands at
its control rate, ik_node publishes tool_state.

    .venv/bin/python bench/node_load.py [--seconds 10] [--machine orthoglide] [--executor single]

Prints figures, asserts nothing.  The machine is shared: figures vary with
the load (printed with them).
"""

import argparse
import os
import sys
import time

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, REPO)
if not os.environ.get('ROS_DOMAIN_ID'):  # one no other run on the host holds
    from pkm_control.tools.testing.plugin import claim_ros_domain  # noqa: E402
    os.environ['ROS_DOMAIN_ID'] = str(claim_ros_domain(101, 200))

from pkm_control.tools.testing.plugin import isolate_ros_environment  # noqa: E402

isolate_ros_environment()

from pkm_control.machine import preset_names  # noqa: E402
from pkm_control.ros.common import EXECUTOR_ENV, EXECUTORS  # noqa: E402
from pkm_control.tools.testing import NodeSet  # noqa: E402

CLOCK_TICKS = os.sysconf('SC_CLK_TCK')


def cpu_seconds(pid: int) -> float:
    """User + system CPU time of process ``pid`` so far (s)."""
    with open(f'/proc/{pid}/stat') as handle:
        fields = handle.read().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / CLOCK_TICKS


def main():
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--seconds', type=float, default=10.0)
    parser.add_argument('--settle', type=float, default=2.0)
    parser.add_argument('--machine', default='orthoglide', choices=preset_names())
    parser.add_argument('--executor', choices=EXECUTORS,
                        default=os.environ.get(EXECUTOR_ENV) or EXECUTORS[0],
                        help='what the nodes spin on (ros.common.make_executor)')
    args = parser.parse_args()
    os.environ[EXECUTOR_ENV] = args.executor  # the node processes inherit it
    cell = NodeSet(args.machine).start()
    try:
        cell.wait_ready()
        time.sleep(args.settle)
        pids = dict(cell.pids)
        began = {name: cpu_seconds(pid) for name, pid in pids.items()}
        start = time.monotonic()
        time.sleep(args.seconds)
        elapsed = time.monotonic() - start
        shares = {name: (cpu_seconds(pid) - began[name]) / elapsed
                  for name, pid in pids.items()}
        print(f'{args.machine} node set at rest on the {args.executor} executor, '
              f'{elapsed:.1f} s, {os.cpu_count()} cores, '
              f'load average {os.getloadavg()[0]:.2f}:')
        for name, share in shares.items():
            print(f'  {name}: {100 * share:.1f} % of a core')
        print(f'  all nodes: {100 * sum(shares.values()):.1f} % of a core')
    finally:
        cell.stop()


if __name__ == '__main__':
    main()
