"""pkm-campaign: the hostile-input campaign against a node set on simulated axes.

Starts ``sim_axes_node``, ``trajectory_node`` and ``ik_node`` (the test
harness's :class:`~pkm_control.tools.testing.nodeset.NodeSet`) in a ROS
domain of their own unless ``ROS_DOMAIN_ID`` is set (a campaign must not
reach a real machine), sends every case of the chosen groups over the real
topics, then the fuzzer's messages, and prints per group: cases tried,
handled (refused with a code and a reason, or admitted where admissible,
the sliders still otherwise), and nodes alive and answering after the case.
Exit status 0 when every case was handled, 1 otherwise, 2 on a usage error.
"""

from __future__ import annotations

import argparse
import platform
import sys
import time

__all__ = ['main']


def _parser():
    from pkm_control.tools.campaign.cases import GROUPS
    parser = argparse.ArgumentParser(
        prog='pkm-campaign', description=__doc__.split('\n\n')[1],
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog='exit status: 0 every case handled, 1 a case failed (each is listed), 2 usage')
    parser.add_argument('--machine', default='orthoglide',
                        help='preset (orthoglide, biglide1, biglide2) or a parameter file')
    parser.add_argument('--group', action='append', choices=list(GROUPS), default=None,
                        help='run only this group (repeat; default all)')
    parser.add_argument('--fuzz', type=int, default=10, metavar='N',
                        help='generated messages per input type (default 10; 0: none)')
    parser.add_argument('--drives', choices=('modelled', 'ideal'), default='modelled')
    parser.add_argument('--verbose', '-v', action='store_true', help='print every case')
    return parser


def main(argv=None) -> int:
    """Run the campaign; the exit status."""
    args = _parser().parse_args(argv)
    if args.fuzz < 0:
        print('pkm-campaign: error: --fuzz must be >= 0', file=sys.stderr)
        return 2
    if args.fuzz:
        try:
            import hypothesis  # noqa: F401 - only checked here, used by the fuzz group
        except ImportError:
            print('pkm-campaign: error: --fuzz needs hypothesis (pip install hypothesis, or '
                  "pip install -e '.[test]'); --fuzz 0 runs without it", file=sys.stderr)
            return 2
    from pkm_control.tools.testing.plugin import isolate_ros_environment
    isolate_ros_environment()
    from pkm_control.tools.campaign.cases import cases
    from pkm_control.tools.campaign.runner import Campaign
    from pkm_control.tools.testing.nodeset import NodeSet

    def log(text):
        if args.verbose or text.startswith('FAIL'):
            print(text, flush=True)
    began = time.monotonic()
    nodes = NodeSet(args.machine, drives=args.drives)
    try:
        nodes.start().wait_ready()
        campaign = Campaign(nodes, log=log)
        for case in cases(args.group):
            campaign.run(case)
        if args.fuzz:
            from pkm_control.tools.campaign.fuzz import run_fuzz
            run_fuzz(campaign, args.fuzz)
        print(f'pkm-campaign: {args.machine}, {args.drives} drives, '
              f'{time.monotonic() - began:.0f} s on {platform.node()} '
              f'({platform.machine()}, {time.strftime("%Y-%m-%d", time.gmtime())})')
        print(campaign.report())
        return 1 if campaign.failures() else 0
    finally:
        nodes.stop()


if __name__ == '__main__':
    sys.exit(main())
