"""Example 1: synthesise a machine and print its dimensions and work area.

The paper's section 3.2 procedure (pkm_control.design) for the orthoglide's
specification: rail angles, modes, lambda bounds 1/3 and 3, a 1 m^2 work
area.  Then the same procedure for rail angles of your own, and the
controller's Machine built from the preset.  No ROS.

    .venv/bin/python examples/01_design.py
"""

import math

from pkm_control import design
from pkm_control.machine import preset_machine


def show(title, result):
    g, work = result.geometry, result.work_area
    print(title)
    print(f'  rail angles        alpha = ({math.degrees(g.alpha1):.1f}, '
          f'{math.degrees(g.alpha2):.1f}) deg, working mode {g.working_mode}, '
          f'assembly mode {g.assembly_mode:+d}')
    print(f'  dimensions         L0 = {g.base_length:.4f} m, L = {g.strut_length:.4f} m, '
          f'Drho = {g.joint_range:.4f} m')
    print(f'  per unit L         L0/L = {result.unit_geometry.base_length:.5f}, '
          f'Drho/L = {result.unit_geometry.joint_range:.5f}, S/L^2 = {result.unit_area:.5f}')
    print(f'  binding            {result.l0_binding.describe()}')
    print(f'  binding            {result.drho_binding.describe()}')
    print(f'  work area          {work.width:.4f} x {work.height:.4f} m = {work.area:.4f} m^2 '
          f'at {math.degrees(work.angle):.2f} deg')
    print(f'  workpiece frame    origin ({work.origin[0]:.4f}, {work.origin[1]:.4f}) m '
          f'in the base frame')
    print(f'  envelope           {result.envelope.width:.4f} x {result.envelope.height:.4f} m '
          f'= {result.envelope.area:.4f} m^2')
    print(f'  singularity margin parallel {result.parallel_distance_min:.3f}, '
          f'serial {result.serial_distance_min:.3f} (0 = singular)')


def main():
    spec = design.PRESETS['orthoglide']
    orthoglide = design.design_for_area(
        spec['alpha1'], spec['alpha2'], target_area=spec['work_area'],
        lambda_min=spec['lambda_min'], lambda_max=spec['lambda_max'],
        working_mode=spec['working_mode'], assembly_mode=spec['assembly_mode'])
    show('orthoglide, 1 m^2 work area (paper Table 2: L0 2.08, L 1.06, Drho 1.18 m)',
         orthoglide)

    # Rails at 50 and 130 degrees, a 0.25 m^2 square work area.
    custom = design.design_for_area(math.radians(50.0), math.radians(130.0), target_area=0.25,
                                    shape='square')
    show('custom: alpha = (50, 130) deg, 0.25 m^2 square', custom)

    # What the nodes load for architecture: orthoglide.
    print('controller machine:')
    print('  ' + preset_machine('orthoglide').describe())


if __name__ == '__main__':
    main()
