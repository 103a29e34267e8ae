"""Example 3: time a tool path: duration, feed and the sliders' peak velocities.

An admitted path comes back time-parameterised: jerk-limited along the
path (Ruckig), slowed wherever a slider would exceed its velocity,
acceleration or jerk limit, as setpoints (time, slider positions and
velocities) that the trajectory node interpolates.  A 72-sided polygon is
timed stopping exactly at every corner, then with its corners blended
within 20 um; a straight move asks for more speed than a slider may have.
Coordinates in the workpiece frame {w} (m).  No ROS.

    .venv/bin/python examples/03_time_path.py
"""

import math

import numpy as np

from pkm_control.machine import preset_machine
from pkm_control.planning import Guard, GuardConfig


def report(name, verdict, config):
    print(f'{name}: code {verdict.code}')
    if not verdict.accepted:
        print(f'  reason: {verdict.reason}')
        return
    samples = verdict.trajectory
    peak = np.abs(samples.velocities).max(axis=0)
    limited = f' (lowered by {verdict.limiting})' if verdict.feed_limited else ''
    print(f'  duration {verdict.duration:.3f} s for {verdict.path_length:.3f} m; feed '
          f'{verdict.feed_rate_requested:.4f} m/s requested, {verdict.feed_rate:.4f} m/s on '
          f'the slowest segment{limited}')
    print(f'  peak tool speed {verdict.peak_speed:.4f} m/s; {verdict.exact_stops} exact stops, '
          f'{verdict.blended_corners} blended corners')
    print(f'  {len(samples.times)} setpoints; peak slider velocities '
          f'{peak[0]:.4f}, {peak[1]:.4f} m/s (limits {config.max_joint_velocity[0]:g}, '
          f'{config.max_joint_velocity[1]:g} m/s)')


def main():
    machine = preset_machine('orthoglide')
    # The lambda bounds of config/common.yaml; the other limits are GuardConfig's
    # defaults (0.5 m/s per slider, 0.5 m/s^2 and 5 m/s^3 along the path).
    exact = GuardConfig(lambda_min=0.333, lambda_max=3.003)
    blended = exact.replace(blend_tolerance=2e-5)
    work = machine.work_area
    centre = (0.5 * work.width, 0.5 * work.height)
    # 72 corners on a circle of radius 0.4 m, from and back to the centre.
    polygon = [(centre[0] + 0.4 * math.cos(k * math.pi / 36),
                centre[1] + 0.4 * math.sin(k * math.pi / 36)) for k in range(73)] + [centre]

    for name, config in (('72-gon, exact stops, 0.1 m/s', exact),
                         ('72-gon, corners blended within 20 um, 0.1 m/s', blended)):
        report(name, Guard(machine, config).plan_path(centre, polygon, feed_rate=0.1), config)

    # Along x_w, which is rail 1's direction on the orthoglide: slider 1 would
    # need more than its 0.5 m/s, so the guard lowers the feed (it does not refuse).
    line = [(0.05, 0.5), (0.95, 0.5)]
    report('straight move along x_w, 0.6 m/s requested',
           Guard(machine, exact).plan_path(centre, line, feed_rate=0.6), exact)


if __name__ == '__main__':
    main()
