"""Example 2: check tool paths with the guard; one is admitted, one rejected.

The guard (pkm_control.planning) checks a whole path before anything may
move: every point in the work area, reachable in the machine's modes, the
sliders inside [0, Drho], lambda within its bounds and clear of both
singularities, proven between the check samples too.  A rejection is a
value: a stable code, a reason naming the quantity and its bound, and the
first offending point.  Coordinates are in the workpiece frame {w} (m).
No ROS.

    .venv/bin/python examples/02_check_path.py
"""

from pkm_control.machine import preset_machine
from pkm_control.planning import Guard, GuardConfig


def report(name, verdict):
    print(f'{name}: {"accepted" if verdict.accepted else "rejected"}, code {verdict.code}')
    if verdict.accepted:
        print(f'  {verdict.check_samples} check samples over {verdict.path_length:.3f} m; '
              f'lambda seen in [{verdict.lambda_min_seen:.3f}, {verdict.lambda_max_seen:.3f}], '
              f'least parallel distance {verdict.parallel_distance_min:.3f}, '
              f'least serial distance {verdict.serial_distance_min:.3f}')
    else:
        print(f'  reason: {verdict.reason}')
        print(f'  first offending point ({verdict.x:.4f}, {verdict.y:.4f}) m on the segment '
              f'to pose {verdict.segment}')


def main():
    machine = preset_machine('orthoglide')
    # The lambda bounds of config/common.yaml: 0.1 % headroom over the
    # design's 1/3 and 3, since the guard must prove them between samples.
    guard = Guard(machine, GuardConfig(lambda_min=0.333, lambda_max=3.003))
    work = machine.work_area
    print(f'{machine.name}: work area [0, {work.width:.4f}] x [0, {work.height:.4f}] m in {{w}}')
    start = (0.5 * work.width, 0.5 * work.height)

    # A 0.6 m square around the centre, back to the start.
    square = [(0.2, 0.2), (0.8, 0.2), (0.8, 0.8), (0.2, 0.8), (0.2, 0.2), start]
    report('square inside the work area', guard.plan(start, square, timed=False))

    # The same square, 0.1 m too wide: its second corner is outside.
    too_wide = [(0.2, 0.2), (1.1, 0.2), (1.1, 0.8), (0.2, 0.8), start]
    report('square past the work area', guard.plan(start, too_wide, timed=False))


if __name__ == '__main__':
    main()
