"""The trajectory node's segment peaks of a quintic setpoint: numpy reference against the kernel.

``SetpointTrajectory.segment_peaks`` bounds |v|, |a|, |j| of every segment
(``runtime.setpoint._segment_peaks``): when a new motion's first commands
are out and for every window appended, in the thread of the control loop.
This times it on smooth setpoints (three joints, knots 1-4 ms apart, as the
guard places them on a curve) of 4 to 3000 knots, with the bounds of
``interpolation.polynomial_range`` (numpy, the reference) and of
``runtime.kernels.polynomial_range`` (compiled), and checks that the two
agree.  No ROS.

    .venv/bin/python bench/setpoint_peaks.py [--repeat 50]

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

import numpy as np  # noqa: E402

from pkm_control import interpolation  # noqa: E402
from pkm_control.runtime import kernels, setpoint  # noqa: E402


def smooth_setpoint(knots: int, rng) -> setpoint.SetpointTrajectory:
    t = np.concatenate([[0.0], np.cumsum(rng.uniform(0.001, 0.004, knots - 1))])
    phase = np.array([0.0, 1.0, 2.0])
    p = np.sin(3 * t[:, None] + phase) + t[:, None] ** 2 / 5
    v = 3 * np.cos(3 * t[:, None] + phase) + 2 * t[:, None] / 5
    a = -9 * np.sin(3 * t[:, None] + phase) + 2 / 5
    return setpoint.SetpointTrajectory(list(t), p.tolist(), v.tolist(), accelerations=a.tolist())


def p50_us(func, repeat: int) -> float:
    func()  # the kernel loaded, the caches warm
    times = []
    for _ in range(repeat):
        began = time.perf_counter()
        func()
        times.append(time.perf_counter() - began)
    return 1e6 * statistics.median(times)


def main():
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--repeat', type=int, default=50)
    args = parser.parse_args()
    print(f'{os.cpu_count()} cores, load average {os.getloadavg()[0]:.2f}; kernel loaded in '
          f'{kernels.warm_up():.3f} s')
    rng = np.random.default_rng(1)
    for knots in (4, 30, 300, 3000):
        trajectory = smooth_setpoint(knots, rng)
        c, h = trajectory.coefficients(), np.diff(trajectory.times)
        figures, results = [], []
        for name, bounds in (('numpy', interpolation.polynomial_range),
                             ('compiled', kernels.polynomial_range)):
            setpoint.polynomial_range = bounds
            results.append(setpoint._segment_peaks(c, h))
            cost = p50_us(lambda: setpoint._segment_peaks(c, h), args.repeat)
            figures.append(f'{name} {cost:.0f} us')
        setpoint.polynomial_range = kernels.polynomial_range
        same = 'equal' if np.array_equal(*results) else 'DIFFERENT'
        print(f'{knots:5d} knots ({9 * (knots - 1)} polynomials): {", ".join(figures)} ({same})')


if __name__ == '__main__':
    main()
