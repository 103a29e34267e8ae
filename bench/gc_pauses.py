"""Garbage-collector pauses of a test process: pytest run here with a gc callback.

Runs pytest in this process on the given test files (default: the guard's
unit tests, then the motion-pipeline and trajectory-node tests, whose
recordings and echoing test client are what a pause silences) and prints
the collections longer than 10 ms: how many, the longest ten (ms, by
generation), and how many objects the collector tracks at the end.
``--no-freeze`` turns off the plugin's freeze before each test
(``gc.freeze`` made a no-op), to see what the recordings alone cost.

    source scripts/ros_env.sh
    .venv/bin/python bench/gc_pauses.py [--no-freeze] [TEST_FILE ...]

Prints figures, asserts nothing (pytest's own outcome is printed too); the
pauses grow with the load of the host.
"""

import argparse
import gc
import os
import sys
import time

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, REPO)

DEFAULT_TESTS = ('test/test_guard.py', 'test/test_motion_pipeline.py',
                 'test/test_trajectory_node.py')
REPORTED = 0.010  # s: a collection longer than this is a pause


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('tests', nargs='*', default=list(DEFAULT_TESTS))
    parser.add_argument('--no-freeze', action='store_true',
                        help="no gc.freeze before each test (the plugin's freeze off)")
    args = parser.parse_args(argv)
    if args.no_freeze:
        gc.freeze = lambda: None
    began, pauses = [0.0], []

    def watch(phase, info):
        if phase == 'start':
            began[0] = time.perf_counter()
            return
        took = time.perf_counter() - began[0]
        if took > REPORTED:
            pauses.append((took, info['generation']))
    gc.callbacks.append(watch)
    import pytest
    os.chdir(REPO)
    outcome = pytest.main([*args.tests, '-q', '-p', 'no:cacheprovider'])
    gc.callbacks.remove(watch)
    pauses.sort(reverse=True)
    longest = ', '.join(f'{took * 1e3:.0f} (gen {generation})' for took, generation in pauses[:10])
    print(f'\n{" ".join(args.tests)}; freeze before each test: '
          f'{"off" if args.no_freeze else "on"}; pytest exit code {int(outcome)}')
    print(f'collections over {REPORTED * 1e3:.0f} ms: {len(pauses)}; longest (ms): '
          f'{longest or "none"}')
    print(f'objects tracked by the collector at the end: {len(gc.get_objects())}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
