"""Time the guard: check and timing of typical motions on the three presets.

Prints, per preset, the wall time of Guard.plan (check + timing) and of the
check alone, with the number of check samples and setpoints, for: a 0.5 m
straight target, the work area's perimeter and diagonals, and a circle of
radius 0.3 m as a 1000-segment polyline (a CAM-like path).  Start values of
config/<preset>.yaml for the bounds (lambda in [0.333, 3.003]).

    .venv/bin/python bench/guard.py [--repeat 5]
"""

import argparse
import math
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from pkm_control.guard import Guard, GuardConfig  # noqa: E402
from pkm_control.machine import preset_machine, preset_names  # noqa: E402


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


if __name__ == '__main__':
    main()
