"""Bench: the G-code interpreter on a generated 10^6-line program (no ROS).

G1 lines with X Y Z F (a zigzag in the orthoglide work area, mm) and an arc
every ``--arc-every`` lines; prints lines/s of the whole interpretation,
of the lexer alone, and the peak memory (tracemalloc during a second call, and
the process's maxrss).  Speed is measured here, never asserted in tests.

    .venv/bin/python bench/program_parse.py [--lines 1000000] [--arc-every 1000]
"""

import argparse
import resource
import time
import tracemalloc

import numpy as np

from pkm_control.program import interpret
from pkm_control.program.lexer import lex


def program(lines: int, arc_every: int) -> str:
    rng = np.random.default_rng(1)
    x = 100.0 + 700.0 * rng.random(lines)
    y = 100.0 + 700.0 * rng.random(lines)
    z = -5.0 + 10.0 * rng.random(lines)
    f = rng.choice([600.0, 1200.0, 3000.0], lines)
    body = [f'G1 X{a:.3f} Y{b:.3f} Z{c:.3f} F{d:.0f}' for a, b, c, d in zip(x, y, z, f)]
    if arc_every:
        for k in range(arc_every, lines, arc_every):
            # A half circle back to the previous point: its centre is the midpoint.
            xa, ya = x[k - 1], y[k - 1]
            xb, yb = x[k - 2], y[k - 2]
            body[k] = f'G3 X{xb:.3f} Y{yb:.3f} I{(xb - xa) / 2:.4f} J{(yb - ya) / 2:.4f}'
            x[k], y[k] = xb, yb
            body[k + 1 if k + 1 < lines else k] = (
                f'G1 X{x[k + 1]:.3f} Y{y[k + 1]:.3f} Z{z[k + 1]:.3f} F1200'
                if k + 1 < lines else body[k])
    return 'G21 G90 G94 G17\n' + '\n'.join(body) + '\nM30\n'


def main():
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--lines', type=int, default=1_000_000)
    parser.add_argument('--arc-every', type=int, default=1000,
                        help='one G3 every N lines (0: none)')
    args = parser.parse_args()
    interpret('G21 G1 X1 Y1 F100\nG2 X2 Y1 R1\nM30\n')  # compile / load the numba kernel
    for arcs in ([0, args.arc_every] if args.arc_every else [0]):
        text = program(args.lines, arcs)
        n = text.count('\n')
        t0 = time.perf_counter()
        lex(text)
        t_lex = time.perf_counter() - t0
        t0 = time.perf_counter()
        prog = interpret(text)
        elapsed = time.perf_counter() - t0
        # Memory in a second run: tracemalloc slows every Python allocation.
        del prog
        tracemalloc.start()
        prog = interpret(text)
        _, peak = tracemalloc.get_traced_memory()
        tracemalloc.stop()
        arrays = sum(getattr(prog, name).nbytes for name in (
            'points', 'feed', 'rapid', 'line', 'blend', 'event_vertex', 'event_kind',
            'event_value', 'event_line'))
        label = 'plain G1' if not arcs else f'G1 with a G3 every {arcs} lines'
        print(f'{label}: {n} lines ({len(text) / 1e6:.1f} MB) -> {len(prog)} segments, '
              f'{len(prog.event_kind)} events')
        print(f'  interpret {elapsed:.3f} s = {n / elapsed:,.0f} lines/s '
              f'(lexer alone {t_lex:.3f} s = {n / t_lex:,.0f} lines/s)')
        print(f'  peak traced memory {peak / 2**20:.0f} MiB (text {len(text) / 2**20:.0f} MiB, '
              f'program arrays {arrays / 2**20:.0f} MiB)')
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f'process maxrss {rss:.0f} MiB (the generator\'s strings included)')


if __name__ == '__main__':
    main()
