"""Time Guard.plan stage by stage on long CAM-like paths, and the single straight target.

Paths (on one preset, orthoglide by default; bounds lambda in [0.333, 3.003],
blend_tolerance 20 um, 0.1 m/s):

* an Archimedean spiral of 50 000 chords of 1 mm (issue 11's workload);
* the same spiral with 10^6 chords of 0.1 mm (100 m of path).

max_samples and max_setpoints are raised for these runs (their defaults,
500 000 and 50 000, refuse such paths by design); everything else is the
guard's default.  The stages are the Guard's own calls, timed by wrapping
them where Guard.plan calls them (same order, same arguments): input checks
and segments (as_point_list, check_input, check_start, motion_segments),
blending (blend_polyline), check (Certifier.check, with its check samples
and samples/s), timing (Timer.time and Timer.summary), setpoint placement
(SetpointPlacer.place).  Then Certifier.check alone at a finer
sample_spacing (samples/s), and the straight target
plan_target([0.2, 0.2], [0.6, 0.5], 0.1): p50/p99 of 200 runs.

Wall times, with the process's CPU time (time.process_time) next to them:
on a shared machine the wall time includes waiting for a core.  Peak
memory: resource.getrusage maxrss of this process (the high-water mark of
the resident set, all runs so far), and tracemalloc's peak of one extra run
per path (Python and numpy allocations during Guard.plan; that run is not
timed, tracemalloc slows allocation).

    .venv/bin/python bench/plan_scale.py [--machine orthoglide] [--skip-million]
"""

import argparse
import math
import os
import resource
import sys
import time
import tracemalloc

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from pkm_control.machine import preset_machine, preset_names  # noqa: E402
from pkm_control.planning import Guard, GuardConfig  # noqa: E402
from pkm_control.planning import guard as guard_module  # noqa: E402

FEED = 0.1            # m/s
BLEND = 2e-5          # m
LAMBDA = dict(lambda_min=0.333, lambda_max=3.003)


def spiral(machine, n, chord=1e-3):
    """An Archimedean spiral of ``n`` chords of about ``chord`` (m) in the work area: (n+1, 2)."""
    w, h = machine.work_area.width, machine.work_area.height
    c = np.array([w / 2, h / 2])
    rmax = 0.45 * min(w, h)
    length = n * chord
    turns = length / (math.pi * rmax)
    b = rmax / (2 * math.pi * turns)
    thmax = 2 * math.pi * turns
    s = np.linspace(0, b * thmax ** 2 / 2, n + 1)
    th = np.sqrt(2 * s / b)
    r = b * th + 0.01
    return c + np.c_[r * np.cos(th), r * np.sin(th)]


class StageClock:
    """Wraps the calls Guard.plan makes and adds up their wall times per stage."""

    MODULE_STAGES = {'as_point_list': 'input+segments', 'check_input': 'input+segments',
                     'check_start': 'input+segments', 'motion_segments': 'input+segments',
                     'blend_polyline': 'blending'}

    def __init__(self, guard):
        self.times = {}
        self.cpu = {}
        self.samples = 0
        self._originals = {name: getattr(guard_module, name) for name in self.MODULE_STAGES}
        for name, stage in self.MODULE_STAGES.items():
            setattr(guard_module, name, self._wrap(getattr(guard_module, name), stage))
        guard.certifier.check = self._wrap(guard.certifier.check, 'check', self._count)
        guard.timer.time = self._wrap(guard.timer.time, 'timing')
        guard.timer.summary = self._wrap(guard.timer.summary, 'timing')
        guard.setpoints.place = self._wrap(guard.setpoints.place, 'setpoints')

    def _count(self, result):
        self.samples += len(result[1])

    def _wrap(self, func, stage, after=None):
        def timed(*args, **kwargs):
            start, cpu = time.perf_counter(), time.process_time()
            result = func(*args, **kwargs)
            self.times[stage] = self.times.get(stage, 0.0) + time.perf_counter() - start
            self.cpu[stage] = self.cpu.get(stage, 0.0) + time.process_time() - cpu
            if after is not None:
                after(result)
            return result
        return timed

    def reset(self):
        self.times = {}
        self.cpu = {}
        self.samples = 0

    def unwrap(self):
        """Give the guard module its own functions back."""
        for name, func in self._originals.items():
            setattr(guard_module, name, func)


def run_path(guard, clock, label, points):
    """Plan ``points`` (start = points[0]) and print the stage times and the verdict."""
    n = len(points) - 1
    clock.reset()
    start, cpu = time.perf_counter(), time.process_time()
    verdict = guard.plan(points[0], points[1:], feed_rate=FEED)
    total, total_cpu = time.perf_counter() - start, time.process_time() - cpu
    setpoints = 0 if verdict.trajectory is None else len(verdict.trajectory.times)
    print(f'\n{label}: {n} segments, {verdict.path_length:.3f} m -> {verdict.code.value}'
          f' ({setpoints} setpoints, duration {verdict.duration:.3f} s, '
          f'chord_error_max {verdict.chord_error_max:.3e} m)')
    for stage in ('input+segments', 'blending', 'check', 'timing', 'setpoints'):
        extra = ''
        if stage == 'check' and stage in clock.times:
            extra = (f'   {clock.samples} samples, '
                     f'{clock.samples / clock.times[stage] / 1e6:.2f} M samples/s '
                     f'(cpu {clock.samples / clock.cpu[stage] / 1e6:.2f})')
        print(f'  {stage:16s} {clock.times.get(stage, math.nan):8.3f} s '
              f'(cpu {clock.cpu.get(stage, math.nan):7.3f} s){extra}')
    print(f'  {"rest of plan":16s} {total - sum(clock.times.values()):8.3f} s '
          f'(cpu {total_cpu - sum(clock.cpu.values()):7.3f} s)   (sample counts, measures '
          f'seen, the verdict)')
    print(f'  {"total plan":16s} {total:8.3f} s (cpu {total_cpu:7.3f} s)   '
          f'{n / total:,.0f} segments/s')
    tracemalloc.start()
    guard.plan(points[0], points[1:], feed_rate=FEED)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    print(f'  peak memory: tracemalloc {peak / 2**20:.0f} MiB during plan; '
          f'maxrss {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:.0f} MiB '
          f'(process so far)')
    return verdict


def check_rate(machine, points, spacing):
    """Certifier.check alone at ``sample_spacing`` ``spacing`` (m): samples per second."""
    guard = Guard(machine, GuardConfig(**LAMBDA, blend_tolerance=BLEND, sample_spacing=spacing,
                                       max_samples=10_000_000, max_setpoints=2_000_000))
    segments = guard_module.motion_segments(points[0], points[1:],
                                            1e-9 * machine.geometry.strut_length)
    path = guard_module.blend_polyline(*segments, BLEND, guard.config.blend_max_angle)
    per_piece = np.maximum(1, np.ceil(path.lengths / spacing)).astype(np.int64)
    start, cpu = time.perf_counter(), time.process_time()
    offence, measures = guard.certifier.check(path, per_piece)
    elapsed, cpu = time.perf_counter() - start, time.process_time() - cpu
    print(f'  check alone, sample_spacing {spacing:g} m: {len(measures)} samples in '
          f'{elapsed:.3f} s = {len(measures) / elapsed / 1e6:.2f} M samples/s (cpu '
          f'{cpu:.3f} s = {len(measures) / cpu / 1e6:.2f} M samples/s)'
          f' ({"admitted" if offence is None else offence.code.value})')


def target_times(machine, runs=200):
    """plan_target([0.2, 0.2], [0.6, 0.5], 0.1) over ``runs``: p50, p99 (ms), the stages' p50.

    Timed twice: bare (p50, p99), then with the stages wrapped (their p50).
    """
    guard = Guard(machine, GuardConfig(**LAMBDA))
    guard.plan_target([0.2, 0.2], [0.6, 0.5], FEED)
    times = []
    for _ in range(runs):
        start = time.perf_counter()
        guard.plan_target([0.2, 0.2], [0.6, 0.5], FEED)
        times.append(time.perf_counter() - start)
    clock = StageClock(guard)
    stages = {}
    for _ in range(runs):
        clock.reset()
        guard.plan_target([0.2, 0.2], [0.6, 0.5], FEED)
        for stage, value in clock.times.items():
            stages.setdefault(stage, []).append(value)
    clock.unwrap()
    return (1e3 * np.percentile(times, 50), 1e3 * np.percentile(times, 99),
            {stage: 1e3 * np.median(values) for stage, values in stages.items()})


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--machine', default='orthoglide', choices=preset_names())
    parser.add_argument('--skip-million', action='store_true',
                        help='only the 50 000-segment spiral')
    args = parser.parse_args()
    machine = preset_machine(args.machine)
    guard = Guard(machine, GuardConfig(**LAMBDA, blend_tolerance=BLEND,
                                       max_samples=10_000_000, max_setpoints=2_000_000))
    start = time.perf_counter()
    guard.warm_up()
    print(f'{args.machine}: Guard.warm_up (loads or compiles the geometry kernels once per '
          f'process): {time.perf_counter() - start:.3f} s')
    p50, p99, stages = target_times(machine)
    print(f'plan_target([0.2, 0.2], [0.6, 0.5], 0.1): p50 {p50:.2f} ms, p99 {p99:.2f} ms '
          f'(200 runs); stage p50 (ms): '
          + ', '.join(f'{stage} {value:.3f}' for stage, value in stages.items()))
    clock = StageClock(guard)  # from here the Guard's stage calls are timed
    points = spiral(machine, 50_000)
    run_path(guard, clock, 'spiral of 1 mm chords', points)
    check_rate(machine, points, 1e-3)
    check_rate(machine, points, 1e-4)
    if not args.skip_million:
        points = spiral(machine, 1_000_000, chord=1e-4)
        run_path(guard, clock, 'spiral of 0.1 mm chords', points)
        check_rate(machine, points, 1e-4)


if __name__ == '__main__':
    main()
