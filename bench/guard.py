"""Time the guard: check and timing of typical motions on the three presets.

Prints, per preset, the wall time of Guard.plan (check + timing) and of the
check alone, with the number of check samples and setpoints, for: a 0.5 m
straight target, the work area's perimeter and diagonals, and a circle of
radius 0.3 m as a 1000-segment polyline (a CAM-like path).  Start values of
config/<preset>.yaml for the bounds (lambda in [0.333, 3.003]).

Then the demo part program examples/demo_part.nc (read with
pkm_control.tools.toolpath.read_toolpath, arcs as 10 um chords; planned from its
first vertex, i.e. without the approach move, at the program's feed) with
exact stops at every vertex and blended with blend_tolerance 20 um (the
YAML start value, corners up to blend_max_angle 60 deg): the planned
duration next to length / feed, and the planning time.

    .venv/bin/python bench/guard.py [--repeat 5] [--blend-tolerance 2e-5]
"""

import argparse
import math
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from pkm_control.planning import Guard, GuardConfig  # noqa: E402
from pkm_control.machine import preset_machine, preset_names  # noqa: E402
from pkm_control.tools.toolpath import path_feed, read_toolpath  # noqa: E402

DEMO = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))),
                    'examples', 'demo_part.nc')


def best_of(repeat, func):
    best, result = math.inf, None
    for _ in range(repeat):
        start = time.perf_counter()
        result = func()
        best = min(best, time.perf_counter() - start)
    return best, result


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--repeat', type=int, default=5)
    parser.add_argument('--blend-tolerance', type=float, default=2e-5,
                        help='blend_tolerance (m) of the blended demo run')
    args = parser.parse_args()
    config = GuardConfig(lambda_min=0.333, lambda_max=3.003)
    print(f'{"machine":11s} {"motion":22s} {"plan ms":>8s} {"check ms":>9s} '
          f'{"samples":>8s} {"setpoints":>9s}  verdict')
    for name in preset_names():
        machine = preset_machine(name)
        guard = Guard(machine, config)
        w, h = machine.work_area.width, machine.work_area.height
        centre = np.array([w / 2, h / 2])
        angle = np.linspace(0.0, 2 * math.pi, 1001)
        radius = 0.3 * min(w, h) / 0.6 if min(w, h) < 0.6 else 0.3
        circle = centre + radius * np.column_stack([np.cos(angle), np.sin(angle)])
        motions = {
            'target 0.5 m': (centre - [0.25, 0.0], [centre + [0.25, 0.0]]),
            'perimeter+diagonals': ([0.0, 0.0], [[w, 0], [w, h], [0, h], [0, 0], [w, h],
                                                 [0, h], [w, 0]]),
            f'circle r={radius:.2f} 1000 seg': (circle[0], circle[1:]),
        }
        for label, (start, poses) in motions.items():
            plan_time, verdict = best_of(args.repeat, lambda: guard.plan(start, poses))
            check_time, _ = best_of(args.repeat,
                                    lambda: guard.plan(start, poses, timed=False))
            setpoints = 0 if verdict.trajectory is None else len(verdict.trajectory.times)
            print(f'{name:11s} {label:22s} {1e3 * plan_time:8.1f} {1e3 * check_time:9.1f} '
                  f'{verdict.check_samples:8d} {setpoints:9d}  {verdict.code.value}')

    program = read_toolpath(DEMO)
    points = np.asarray(program.points)
    feed = path_feed(program).feed_rate
    length = float(np.linalg.norm(np.diff(points, axis=0), axis=1).sum())
    print(f'\n{os.path.relpath(DEMO)}: {len(points)} vertices, {length:.3f} m at '
          f'{feed:g} m/s (length / feed = {length / feed:.1f} s)')
    print(f'{"machine":11s} {"corners":22s} {"plan ms":>8s} {"duration s":>10s} '
          f'{"blended":>8s} {"stops":>6s} {"setpoints":>9s}  verdict')
    for name in preset_names():
        machine = preset_machine(name)
        for label, tolerance in (('exact stops', 0.0),
                                 (f'blended {1e6 * args.blend_tolerance:g} um',
                                  args.blend_tolerance)):
            guard = Guard(machine, config.replace(blend_tolerance=tolerance))
            plan_time, verdict = best_of(
                args.repeat, lambda: guard.plan(points[0], points[1:], feed_rate=feed))
            setpoints = 0 if verdict.trajectory is None else len(verdict.trajectory.times)
            limited = ' (feed limited)' if verdict.feed_limited else ''
            print(f'{name:11s} {label:22s} {1e3 * plan_time:8.1f} {verdict.duration:10.2f} '
                  f'{verdict.blended_corners:8d} {verdict.exact_stops:6d} {setpoints:9d}  '
                  f'{verdict.code.value}{limited}')


if __name__ == '__main__':
    main()
