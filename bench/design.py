"""Cost of the dimension synthesis: Tables 1 and 2, one preset, the angle sweeps.

Prints wall-clock seconds (one process, one core) for:
- Tables 1 and 2 and the biglide2 square variant from a cold cache
  (what `pkm-design` computes);
- one preset (design_for_area, what machine.preset_machine and every node
  pay at start-up), and work_area() of a hand-built geometry;
- the symmetric and the grid angle sweeps (the `pkm-design sweep` defaults),
  each with its refinement between grid angles;
- an independent cross-check of the exact inscribed-rectangle search: a
  600 x 600 raster of the workspace at the chosen orientation, and a dense
  orientation scan, so that a tighter rectangle elsewhere would show.

    .venv/bin/python bench/design.py [--skip-sweep] [--steps 37] [--grid-steps 19]
"""

import argparse
import math
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from pkm_control import design, kinematics as kin  # noqa: E402
from pkm_control.design import rectangles, sizing, synthesis  # noqa: E402
from pkm_control.design.cli import MACHINES, tables_data  # noqa: E402
from pkm_control.design.presets import preset_design  # noqa: E402


def clear_caches():
    for fn in (synthesis._synthesis_candidates, sizing._unit_design, sizing._design_cached,
               rectangles._work_area_cached):
        fn.cache_clear()


def timed(fn, *args, **kwargs):
    start = time.perf_counter()
    value = fn(*args, **kwargs)
    return value, time.perf_counter() - start


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--skip-sweep', action='store_true')
    parser.add_argument('--steps', type=int, default=37)
    parser.add_argument('--grid-steps', type=int, default=19)
    args = parser.parse_args()

    clear_caches()
    _, seconds = timed(tables_data)
    print(f'Tables 1 + 2 + square variant, cold cache: {seconds:.2f} s')
    for name in MACHINES:
        clear_caches()
        _, seconds = timed(preset_design, name)
        print(f'  one preset, cold cache ({name}): {seconds:.3f} s')
    _, seconds = timed(preset_design, 'orthoglide')
    print(f'  one preset, cached: {seconds * 1e6:.1f} us')
    geom = kin.Geometry(math.pi / 4, 3 * math.pi / 4, 10 / math.sqrt(26) * 1.06, 1.06,
                        4 / math.sqrt(13) * 1.06)
    _, seconds = timed(design.work_area, geom)
    print(f'  work_area(hand-built orthoglide geometry): {seconds:.3f} s')

    print('Cross-check of the inscribed rectangles (L = 1):')
    for name in MACHINES:
        result = preset_design(name)
        unit = result.unit_geometry
        best = result.unit_area / 1.0
        raster = rectangles.RasterRegion(unit, result.rectangle.angle, 1 / 3, 3.0, 600)
        raster_area, _ = raster.rectangle()
        scan = max(rectangles.RotatedWorkspace(unit, math.radians(a)).rectangle(
            False, 24, 32, 2)[0] for a in range(-44, 46))
        print(f'  {name:<10} exact {best:.6f} at {math.degrees(result.rectangle.angle):6.2f} deg;'
              f' 600^2 raster there {raster_area:.6f} ({100 * (raster_area / best - 1):+.2f} %);'
              f' best of a 1-degree scan {scan:.6f}')

    if args.skip_sweep:
        return
    points, seconds = timed(design.sweep_symmetric, steps=args.steps,
                            alpha1_range=(0.0, math.pi))
    best = min(points, key=lambda p: p.envelope_area)
    print(f'Symmetric sweep, {args.steps} angles x 2 assembly modes: {seconds:.1f} s '
          f'({len(points)} designs; most compact alpha1 = {math.degrees(best.alpha1):.1f} deg, '
          f'envelope {best.envelope_area:.3f} m^2)')
    refined, seconds_r = timed(design.refine_sweep_point, best, math.pi / (args.steps - 1), True)
    print(f'  refinement between grid angles: {seconds_r:.1f} s (alpha1 = '
          f'{math.degrees(refined.alpha1):.2f} deg, envelope {refined.envelope_area:.3f} m^2)')
    seconds += seconds_r
    points, seconds2 = timed(design.sweep_grid, steps=args.grid_steps)
    best = min(points, key=lambda p: p.envelope_area)
    refined, seconds_r = timed(design.refine_sweep_point, best, math.pi / (args.grid_steps - 1),
                               False)
    seconds2 += seconds_r
    print(f'Grid sweep, {args.grid_steps} x {args.grid_steps} (half by symmetry) x 2 modes: '
          f'{seconds2:.1f} s ({len(points)} designs; most compact alpha = '
          f'({math.degrees(best.alpha1):.1f}, {math.degrees(best.alpha2):.1f}) deg, '
          f'envelope {best.envelope_area:.3f} m^2)')
    print(f'  with refinement between grid angles ({seconds_r:.1f} s): alpha = '
          f'({math.degrees(refined.alpha1):.2f}, {math.degrees(refined.alpha2):.2f}) deg, '
          f'envelope {refined.envelope_area:.3f} m^2')
    print(f'Full angle sweep (both, refined): {seconds + seconds2:.1f} s')


if __name__ == '__main__':
    main()
