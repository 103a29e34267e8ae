"""pkm-design: the paper's Tables 1 and 2, custom designs and rail-angle sweeps.

Usage::

    pkm-design                      # Tables 1 and 2 and the biglide2 square variant
    pkm-design tables --json
    pkm-design custom --alpha1 30 --alpha2 150 --area 0.25
    pkm-design custom --alpha1 45 --alpha2 135 --strut-length 1.2 --square
    pkm-design sweep --kind symmetric --steps 37
    pkm-design plot --output-dir /tmp/pkm   # needs matplotlib (pip install .[plot])

Angles on the command line are in degrees; lengths in m, areas in m^2.
No ROS import.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time

from pkm_control import design
from pkm_control.design import preset_design

# The paper's Tables 1 and 2 and its biglide2 square variant (section 3.2).
PAPER_TABLE1 = {
    'biglide1': {'L0/L': 1.946, 'Drho/L': 0.547, 'S/L^2': 0.107},
    'biglide2': {'L0/L': 0.458, 'Drho/L': 0.529, 'S/L^2': 0.249},
    'orthoglide': {'L0/L': 1.961, 'Drho/L': 1.109, 'S/L^2': 0.885},
}
PAPER_TABLE2 = {
    'biglide1': {'L0': 5.95, 'L': 3.05, 'Drho': 1.67, 'envelope': 16.45},
    'biglide2': {'L0': 0.92, 'L': 2.00, 'Drho': 1.06, 'envelope': 8.50},
    'orthoglide': {'L0': 2.08, 'L': 1.06, 'Drho': 1.18, 'envelope': 3.91},
}
PAPER_SQUARE_BIGLIDE2 = {'L0': 1.075, 'L': 2.348, 'Drho': 1.242}
MACHINES = tuple(sorted(design.PRESETS))


def table1_values(result):
    """Our Table 1 row: L0/L, Drho/L, S/L^2."""
    u = result.unit_geometry
    return {'L0/L': u.base_length, 'Drho/L': u.joint_range, 'S/L^2': result.unit_area}


def table2_values(result):
    """Our Table 2 row: L0, L, Drho (m) and envelope (m^2) for the target area."""
    g = result.geometry
    return {'L0': g.base_length, 'L': g.strut_length, 'Drho': g.joint_range,
            'envelope': result.envelope.area}


def relative_error(ours, paper):
    """(ours - paper) / paper."""
    return (ours - paper) / paper


def comparison_rows(paper, ours):
    """One row per quantity of ``paper``: the paper's value, ours, the relative error."""
    return [{'quantity': key, 'paper': paper[key], 'ours': ours[key],
             'relative_error': relative_error(ours[key], paper[key])} for key in paper]


def tables_data():
    """Everything `pkm-design tables` prints, as plain data."""
    out = {'table1': {}, 'table2': {}, 'machines': {}}
    for name in MACHINES:
        result = preset_design(name)
        out['table1'][name] = comparison_rows(PAPER_TABLE1[name], table1_values(result))
        out['table2'][name] = comparison_rows(PAPER_TABLE2[name], table2_values(result))
        out['machines'][name] = result.to_dict()
    square = preset_design('biglide2', shape='square')
    out['square_variant'] = {
        'machine': 'biglide2',
        'rows': comparison_rows(PAPER_SQUARE_BIGLIDE2, table2_values(square)),
        'design': square.to_dict()}
    return out


def _fmt_row(name, row):
    return (f'{name:<11} {row["quantity"]:<14} {row["paper"]:>9.3f} {row["ours"]:>10.5f} '
            f'{100.0 * row["relative_error"]:>+8.2f} %')


def _describe_design(result, indent='            '):
    wa, rect = result.work_area, result.rectangle
    lines = [
        f'{indent}{result.l0_binding.describe()}',
        f'{indent}{result.drho_binding.describe()}',
        f'{indent}work area {rect.width:.4f} x {rect.height:.4f} m at '
        f'{math.degrees(rect.angle):.2f} deg, centre ({rect.center[0]:.4f}, '
        f'{rect.center[1]:.4f}) m, workpiece origin ({wa.origin[0]:.4f}, {wa.origin[1]:.4f}) m',
        f'{indent}envelope {result.envelope.width:.4f} x {result.envelope.height:.4f} m; '
        f'min singularity distances: parallel {result.parallel_distance_min:.3f}, '
        f'serial {result.serial_distance_min:.3f}',
    ]
    return lines


def print_tables(data, file=None):
    """Print :func:`tables_data` as the three comparison tables and the bindings."""
    file = sys.stdout if file is None else file
    header = f'{"mechanism":<11} {"quantity":<14} {"paper":>9} {"ours":>10} {"error":>10}'

    def table(title, rows_by_name):
        print(title, file=file)
        print(header, file=file)
        for name, rows in rows_by_name:
            for i, row in enumerate(rows):
                print(_fmt_row(name if i == 0 else '', row), file=file)
        print('', file=file)

    table('Table 1: dimensions and work area per unit strut length (L = 1)',
          [(name, data['table1'][name]) for name in MACHINES])
    table('Table 2: dimensions for a 1 m^2 work area (lengths in m, envelope in m^2)',
          [(name, data['table2'][name]) for name in MACHINES])
    table('biglide2 with a square work area of 1 m^2 (paper section 3.3)',
          [('biglide2', data['square_variant']['rows'])])
    print('Binding configurations and work areas (1 m^2 designs):', file=file)
    for name in MACHINES:
        print(f'  {name}', file=file)
        for line in _describe_design(preset_design(name)):
            print(line, file=file)
    print('  biglide2, square', file=file)
    for line in _describe_design(preset_design('biglide2', shape='square')):
        print(line, file=file)
    print('', file=file)
    print('Note: the paper measured S with a CAD sketch; Table 2 scales by 1/sqrt(S), so its\n'
          'L0, L, Drho carry half and its envelope all of the S difference.', file=file)


def _positive(text):
    value = float(text)
    if not (math.isfinite(value) and value > 0.0):
        raise argparse.ArgumentTypeError(f'must be a number > 0, got {text!r}')
    return value


def _mode(text):
    value = int(text)
    if value not in (1, -1):
        raise argparse.ArgumentTypeError(f'must be +1 or -1, got {text!r}')
    return value


def custom_design(args):
    """The design for custom angles; scaled to --area or to --strut-length."""
    alpha1, alpha2 = math.radians(args.alpha1), math.radians(args.alpha2)
    shape = 'square' if args.square else 'rectangle'
    kwargs = dict(lambda_min=args.lambda_min, lambda_max=args.lambda_max,
                  working_mode=tuple(args.working_mode), assembly_mode=args.assembly_mode,
                  shape=shape)
    if args.strut_length is not None:
        unit = design.design_for_area(alpha1, alpha2, 1.0, **kwargs)
        area = unit.unit_area * args.strut_length ** 2
    else:
        area = args.area
    return design.design_for_area(alpha1, alpha2, area, **kwargs)


def print_custom(result, file=None):
    """Print a custom design: per unit L, for the target area, bindings and work area."""
    file = sys.stdout if file is None else file
    g, u = result.geometry, result.unit_geometry
    print(f'Design for alpha = ({math.degrees(g.alpha1):.3f}, {math.degrees(g.alpha2):.3f}) deg, '
          f'working mode {g.working_mode}, assembly mode {g.assembly_mode:+d}, '
          f'{result.lambda_min:.4g} <= lambda <= {result.lambda_max:.4g}, {result.shape}',
          file=file)
    print(f'  per unit L: L0/L = {u.base_length:.5f}, Drho/L = {u.joint_range:.5f}, '
          f'S/L^2 = {result.unit_area:.5f}, envelope/L^2 = {result.unit_envelope:.5f}', file=file)
    print(f'  for S = {result.target_area:.6g} m^2: L0 = {g.base_length:.4f} m, '
          f'L = {g.strut_length:.4f} m, Drho = {g.joint_range:.4f} m, '
          f'envelope = {result.envelope.area:.4f} m^2', file=file)
    for line in _describe_design(result, indent='  '):
        print(line, file=file)


def run_sweep(args):
    """Both sweeps (or one) and the most compact design of each."""
    out = {}
    started = time.perf_counter()
    kwargs = dict(target_area=args.area, lambda_min=args.lambda_min,
                  lambda_max=args.lambda_max, square=args.square)
    if args.kind in ('symmetric', 'both'):
        out['symmetric'] = design.sweep_symmetric(
            steps=args.steps, alpha1_range=(0.0, math.pi), **kwargs)
    if args.kind in ('grid', 'both'):
        out['grid'] = design.sweep_grid(steps=args.grid_steps, **kwargs)
    return out, time.perf_counter() - started


def refined_best(results, kind, args):
    """The sweep's most compact design, refined between the grid angles."""
    points = results[kind]
    best = min(points, key=lambda p: p.envelope_area)
    steps = args.steps if kind == 'symmetric' else args.grid_steps
    return design.refine_sweep_point(
        best, math.pi / (steps - 1), kind == 'symmetric', args.area, args.lambda_min,
        args.lambda_max, square=args.square)


def _point_dict(point):
    d = point._asdict()
    d['alpha1_deg'] = math.degrees(point.alpha1)
    d['alpha2_deg'] = math.degrees(point.alpha2)
    d['rectangle_angle_deg'] = math.degrees(point.rectangle_angle)
    return d


def print_sweep(results, elapsed, args, file=None):
    """Print the sweeps' most compact designs, refined, against the paper's machines."""
    file = sys.stdout if file is None else file
    shape = 'square' if args.square else 'rectangle'
    print(f'Rail-angle sweep for a {args.area:.6g} m^2 {shape} work area, '
          f'{args.lambda_min:.4g} <= lambda <= {args.lambda_max:.4g} '
          f'({elapsed:.1f} s)', file=file)
    refs = {name: preset_design(name, shape, args.area).envelope.area for name in MACHINES}
    print('  paper machines: ' + ', '.join(f'{n} {a:.3f} m^2' for n, a in refs.items()),
          file=file)
    header = (f'  {"alpha1":>7} {"alpha2":>7} {"mode":>4} {"L0":>7} {"L":>7} {"Drho":>7} '
              f'{"S/L^2":>7} {"envelope":>9} {"angle":>6} {"aspect":>6}')
    for kind, points in results.items():
        print(f'{kind} sweep: {len(points)} designs exist', file=file)
        if not points:
            continue
        print(header, file=file)
        for p in sorted(points, key=lambda p: p.envelope_area)[:args.top]:
            print(f'  {math.degrees(p.alpha1):7.1f} {math.degrees(p.alpha2):7.1f} '
                  f'{p.assembly_mode:+4d} {p.base_length:7.3f} {p.strut_length:7.3f} '
                  f'{p.joint_range:7.3f} {p.unit_area:7.4f} {p.envelope_area:9.3f} '
                  f'{math.degrees(p.rectangle_angle):6.1f} {p.aspect:6.2f}', file=file)
        best = min(points, key=lambda p: p.envelope_area)
        print(f'  most compact of the {kind} sweep: alpha = ({math.degrees(best.alpha1):.1f}, '
              f'{math.degrees(best.alpha2):.1f}) deg, envelope {best.envelope_area:.3f} m^2',
              file=file)
        refined = refined_best(results, kind, args)
        final = design.design_for_area(refined.alpha1, refined.alpha2, args.area,
                                       args.lambda_min, args.lambda_max, (1, 1),
                                       refined.assembly_mode, shape)
        g = final.geometry
        print(f'  refined between grid angles: alpha = ({math.degrees(g.alpha1):.2f}, '
              f'{math.degrees(g.alpha2):.2f}) deg, assembly mode {g.assembly_mode:+d}, '
              f'L0 = {g.base_length:.3f} m, L = {g.strut_length:.3f} m, '
              f'Drho = {g.joint_range:.3f} m, envelope {final.envelope.area:.3f} m^2 '
              f'({100 * (final.envelope.area / refs["orthoglide"] - 1):+.1f} % vs the '
              f'orthoglide)', file=file)


def make_parser():
    """The pkm-design argument parser (sub-commands tables, custom, sweep, plot)."""
    parser = argparse.ArgumentParser(
        prog='pkm-design',
        description='Dimension synthesis of 2-PRR parallel machines (Wenger, Gosselin, '
                    'Chablat, section 3.2): the paper\'s tables, custom designs, angle sweeps '
                    'and pictures. Angles in degrees, lengths in m, areas in m^2.')
    sub = parser.add_subparsers(dest='command')

    tables = sub.add_parser('tables', help="Tables 1 and 2: the paper's value, ours, error")
    tables.add_argument('--json', action='store_true', help='machine-readable output')

    def bounds(p):
        p.add_argument('--lambda-min', type=_positive, default=1.0 / 3.0,
                       help='lower velocity amplification bound (default 1/3)')
        p.add_argument('--lambda-max', type=_positive, default=3.0,
                       help='upper velocity amplification bound (default 3)')
        p.add_argument('--square', action='store_true',
                       help='size for the largest square instead of the largest rectangle')
        p.add_argument('--json', action='store_true', help='machine-readable output')

    custom = sub.add_parser('custom', help='design for custom rail angles')
    custom.add_argument('--alpha1', type=float, required=True, help='rail 1 direction (deg)')
    custom.add_argument('--alpha2', type=float, required=True, help='rail 2 direction (deg)')
    size = custom.add_mutually_exclusive_group()
    size.add_argument('--area', type=_positive, default=1.0,
                      help='target work area (m^2, default 1)')
    size.add_argument('--strut-length', type=_positive, default=None,
                      help='strut length L (m) instead of a target area')
    custom.add_argument('--working-mode', type=_mode, nargs=2, default=[1, 1],
                        metavar=('W1', 'W2'), help='IK branch per leg, +1 or -1 (default 1 1)')
    custom.add_argument('--assembly-mode', type=_mode, default=1,
                        help='DK branch, +1 or -1 (default +1)')
    custom.add_argument('--plot', metavar='PNG', help='also draw the design to this PNG')
    bounds(custom)

    sweep = sub.add_parser('sweep', help='most compact machine over the rail angles')
    sweep.add_argument('--kind', choices=('symmetric', 'grid', 'both'), default='both')
    sweep.add_argument('--steps', type=int, default=37,
                       help='symmetric sweep: alpha1 samples over [0, 180] deg (default 37)')
    sweep.add_argument('--grid-steps', type=int, default=19,
                       help='grid sweep: samples per angle over [0, 180] deg (default 19)')
    sweep.add_argument('--area', type=_positive, default=1.0,
                       help='target work area (m^2, default 1)')
    sweep.add_argument('--top', type=int, default=8, help='designs listed per sweep')
    sweep.add_argument('--plot', metavar='PNG', help='also plot envelope over the angles')
    bounds(sweep)

    plot = sub.add_parser('plot', help='one PNG per paper machine (needs matplotlib)')
    plot.add_argument('--output-dir', default='.', help='folder for the PNG files')
    plot.add_argument('--square', action='store_true', help='square work areas')
    return parser


def main(args=None):
    """Run pkm-design; returns the exit status (0, or 2 for a design or input error)."""
    parser = make_parser()
    ns = parser.parse_args(args)
    command = ns.command or 'tables'
    try:
        if command == 'tables':
            data = tables_data()
            if getattr(ns, 'json', False):
                print(json.dumps(data, indent=2))
            else:
                print_tables(data)
        elif command == 'custom':
            result = custom_design(ns)
            if ns.json:
                print(json.dumps(result.to_dict(), indent=2))
            else:
                print_custom(result)
            if ns.plot:
                # Plotting needs matplotlib, an optional extra: imported only when asked.
                from pkm_control.design import plots as plot_design
                plot_design.plot_design(result, ns.plot, title='custom design')
                print(f'wrote {ns.plot}', file=sys.stderr)
        elif command == 'sweep':
            if ns.steps < 2 or ns.grid_steps < 2:
                parser.error('--steps and --grid-steps must be >= 2')
            results, elapsed = run_sweep(ns)
            if ns.json:
                data = {kind: {'designs': [_point_dict(p) for p in points],
                               'most_compact': _point_dict(refined_best(results, kind, ns))
                               if points else None}
                        for kind, points in results.items()}
                data['seconds'] = elapsed
                print(json.dumps(data, indent=2))
            else:
                print_sweep(results, elapsed, ns)
            if ns.plot:
                from pkm_control.design import plots as plot_design
                plot_design.plot_sweep(results, ns.plot)
                print(f'wrote {ns.plot}', file=sys.stderr)
        elif command == 'plot':
            from pkm_control.design import plots as plot_design
            shape = 'square' if ns.square else 'rectangle'
            for name in MACHINES:
                path = plot_design.plot_preset(name, ns.output_dir, shape)
                print(f'wrote {path}')
    except (design.DesignError, ValueError) as error:
        print(f'pkm-design: error: {error}', file=sys.stderr)
        return 2
    except BrokenPipeError:
        # Output piped into head & co.: stop quietly.
        sys.stdout = open(os.devnull, 'w')
        return 0
    except ImportError as error:
        print(f'pkm-design: error: {error}; plotting needs matplotlib '
              f'(pip install .[plot])', file=sys.stderr)
        return 2
    return 0


if __name__ == '__main__':
    sys.exit(main())
