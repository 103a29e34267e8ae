"""How long a node set takes to start: processes spawned -> every node heard ready.

Starts sim_axes_node, trajectory_node and ik_node (a preset) ``--runs``
times with the test harness (:class:`~pkm_control.tools.testing.NodeSet`),
each time until all three have published their ready topic (the
trajectory node hearing the simulated axes, ik_node publishing tool_state),
and prints the times and the time to stop.  By default with this shell's
environment (``source scripts/ros_env.sh``: the project's Fast DDS discovery
profile, the designs' disk cache); ``--default-discovery`` runs without the
discovery profile, ``--no-design-cache`` without the disk cache (each node
synthesises its preset's design again).

    source scripts/ros_env.sh
    .venv/bin/python bench/node_set_start.py [--runs 5] [--machine orthoglide]
        [--default-discovery] [--no-design-cache]
"""

import argparse
import os
import statistics
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--runs', type=int, default=5)
    parser.add_argument('--machine', default='orthoglide')
    parser.add_argument('--default-discovery', action='store_true',
                        help="Fast DDS's own discovery settings (no profile file)")
    parser.add_argument('--no-design-cache', action='store_true',
                        help='every node synthesises its design (PKM_CONTROL_CACHE_DIR=)')
    args = parser.parse_args(argv)
    from pkm_control.design.sizing import CACHE_DIR_VARIABLE
    from pkm_control.tools.testing.plugin import DISCOVERY_PROFILE_VARIABLE
    if args.default_discovery:
        os.environ.pop(DISCOVERY_PROFILE_VARIABLE, None)
    if args.no_design_cache:
        os.environ[CACHE_DIR_VARIABLE] = ''
    from pkm_control.tools.testing.nodeset import NodeSet
    print(f'{args.machine}, {args.runs} runs; discovery profile: '
          f'{os.environ.get(DISCOVERY_PROFILE_VARIABLE) or "none (Fast DDS defaults)"}; '
          f'design cache: {"off" if args.no_design_cache else "on"}')
    ready, stopped = [], []
    for run in range(args.runs):
        node_set = NodeSet(args.machine)
        start = time.monotonic()
        node_set.start().wait_ready()
        ready.append(time.monotonic() - start)
        start = time.monotonic()
        node_set.stop()
        stopped.append(time.monotonic() - start)
        print(f'  run {run + 1}: ready in {ready[-1]:.2f} s, stopped in {stopped[-1]:.2f} s')
    print(f'ready: median {statistics.median(ready):.2f} s, min {min(ready):.2f} s, '
          f'max {max(ready):.2f} s; stop: median {statistics.median(stopped):.2f} s')
    return 0


if __name__ == '__main__':
    sys.exit(main())
