"""Throughput of the vectorised kinematics core against a per-point loop.

Prints points per second for IK + velocity amplification + singularity
distances over 10^6 points of the orthoglide's workspace, the same
computed by kinematics.evaluate (chunked numpy) and by a plain Python loop
over points (math module, the same formulas), on one core.

    .venv/bin/python bench/kinematics.py [--points 1000000] [--chunk 8192]
"""

import argparse
import math
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from pkm_control import kinematics as kin  # noqa: E402


def per_point(geom, points):
    """The same quantities one point at a time, as a reference implementation."""
    u1 = (math.cos(geom.alpha1), math.sin(geom.alpha1))
    u2 = (math.cos(geom.alpha2), math.sin(geom.alpha2))
    length = geom.strut_length
    out = []
    for x, y in points:
        xb = x - geom.base_length
        r1 = math.sqrt(length * length - (x * u1[1] - y * u1[0]) ** 2)
        r2 = math.sqrt(length * length - (xb * u2[1] - y * u2[0]) ** 2)
        rho1 = x * u1[0] + y * u1[1] - r1
        rho2 = xb * u2[0] + y * u2[1] - r2
        a00, a01 = x - rho1 * u1[0], y - rho1 * u1[1]
        a10, a11 = xb - rho2 * u2[0], y - rho2 * u2[1]
        det = a00 * a11 - a01 * a10
        j = np.array([[a11 * r1, -a01 * r2], [-a10 * r1, a00 * r2]]) / det
        s = np.linalg.svd(j, compute_uv=False)
        out.append((rho1, rho2, s[0], s[1], abs(det) / length ** 2, min(r1, r2) / length))
    return out


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--points', type=int, default=1_000_000)
    parser.add_argument('--loop-points', type=int, default=20_000)
    parser.add_argument('--chunk', type=int, default=kin.EVALUATE_CHUNK)
    parser.add_argument('--repeat', type=int, default=5)
    args = parser.parse_args()

    geom = kin.Geometry(math.pi / 4, 3 * math.pi / 4, 10 / math.sqrt(26) * 1.06, 1.06,
                        4 / math.sqrt(13) * 1.06)
    rng = np.random.default_rng(0)
    joints = rng.uniform(0, geom.joint_range, size=(args.points, 2))
    points, _ = kin.direct_kinematics(geom, joints)

    best = math.inf
    for _ in range(args.repeat):
        start = time.perf_counter()
        result = kin.evaluate(geom, points, chunk=args.chunk)
        best = min(best, time.perf_counter() - start)
    assert (result.status == kin.PointStatus.OK).all()

    unchunked = math.inf
    for _ in range(max(1, args.repeat // 2)):
        start = time.perf_counter()
        kin.evaluate(geom, points, chunk=args.points)
        unchunked = min(unchunked, time.perf_counter() - start)

    subset = points[:args.loop_points]
    start = time.perf_counter()
    reference = per_point(geom, subset)
    loop = time.perf_counter() - start
    ref = np.array(reference)
    agree = np.abs(ref[:, 2] - result.lambda1[:len(subset)]).max()

    print(f'points: {args.points}, chunk: {args.chunk}, best of {args.repeat}')
    print(f'vectorised (chunked):   {args.points / best / 1e6:8.2f} M points/s '
          f'({best * 1e3:.1f} ms)')
    print(f'vectorised (one chunk): {args.points / unchunked / 1e6:8.2f} M points/s '
          f'({unchunked * 1e3:.1f} ms)')
    print(f'per-point Python loop:  {len(subset) / loop / 1e6:8.4f} M points/s '
          f'({len(subset)} points, {loop:.2f} s)')
    print(f'speed-up: {loop / len(subset) / (best / args.points):.0f}x; '
          f'max |lambda1 difference| {agree:.1e}')


if __name__ == '__main__':
    main()
