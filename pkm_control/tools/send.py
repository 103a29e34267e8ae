"""pkm-send: send a tool-path file to a running node set and follow it to the end.

    pkm-send examples/square.csv
    pkm-send part.nc --namespace cell1 --feed 0.02 --plot run.png --json

Reads FILE (CSV of x, y in metres, or the G-code subset of
:mod:`pkm_control.tools.toolpath`), sets the IK node's ``feed_rate`` through its
standard parameter service when the file programs a feed (``--feed``
overrides, in m/s), publishes the polyline as a nav_msgs/Path on
``tool_path``, and waits for the guard's verdict on ``guard_status``.  A
rejection prints the code, the reason and the line of the file that holds
the offending segment.  While the path runs, a progress bar on stderr shows
the distance done, the tool speed, lambda and the trajectory state; at the
end a summary gives the time, the path length, the contour error (distance
of the measured tool point, direct kinematics of the measured joints as the
IK node publishes it on ``tool_state``, to the commanded polyline), the
largest following error and the lambda range met.

Lambda comes from ``tool_state/metrics`` (std_msgs/Float64MultiArray,
[lambda1, lambda2, parallel_distance, serial_distance]), the state,
progress and following error (its running ``following_error_max`` too)
from ``trajectory_status``.  The path is done when trajectory_status has
gone ``moving`` after the verdict and then ``idle``; the final position
is read once the tool has come to rest (the drives settle after the
command has ended, see :func:`rest_start`).

Verdict matching: guard_status is transient local, so on connecting
pkm-send receives the last verdicts of earlier requests.  It waits for the
publisher to match and for that history to arrive, takes the highest
``sequence`` seen as the baseline, and accepts only a ``tool_path`` verdict
with a larger ``sequence`` that arrives after it sent its path.

Exit codes: 0 done; 2 usage or file error; 3 rejected (by the guard, or the
IK node refused the feed); 4 fault (trajectory fault, setpoints refused, a
stop or another accepted request before the end, or the trajectory node
holding / in fault before anything was sent); 5 timeout (no IK node, no
verdict, or the motion took longer than ``--timeout``, after which the
motion is stopped); 130 interrupted (Ctrl-C or SIGTERM during the motion
asks ``trajectory_node/stop`` for the jerk-limited stop).

The parts without ROS (verdict decoding, line mapping, the run summary, the
progress line) are plain functions, tested without DDS.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import signal
import sys
import time
from typing import Optional

import numpy as np

from pkm_control.tools.toolpath import (DEFAULT_CHORD_TOLERANCE, PolylineTracker, ToolPath,
                                  ToolPathError, distance_to_polyline, path_feed,
                                  read_toolpath)

__all__ = ['EXIT_DONE', 'EXIT_USAGE', 'EXIT_REJECTED', 'EXIT_FAULT', 'EXIT_TIMEOUT',
           'EXIT_INTERRUPTED', 'status_values', 'offending_line', 'RunRecord', 'summarise',
           'progress_line', 'rest_start', 'main']

EXIT_DONE = 0
EXIT_USAGE = 2
EXIT_REJECTED = 3
EXIT_FAULT = 4
EXIT_TIMEOUT = 5
EXIT_INTERRUPTED = 130

RESULT_NAMES = {EXIT_DONE: 'done', EXIT_USAGE: 'error', EXIT_REJECTED: 'rejected',
                EXIT_FAULT: 'fault', EXIT_TIMEOUT: 'timeout', EXIT_INTERRUPTED: 'interrupted'}

# The IK node's monitoring next to tool_state: lambda1, lambda2, ...
LAMBDA_TOPIC = 'tool_state/metrics'
# Without a planned duration from the guard, give the motion this long (s).
DEFAULT_MOTION_TIMEOUT = 600.0
# Settle time (s) after the guard_status publisher matched, for its
# transient-local history to arrive before the sequence baseline is taken.
HISTORY_SETTLE = 0.3
# Longest wait (s) for the first tool_state and trajectory_status before
# sending; without them the approach and the trajectory state are unknown.
STATE_WAIT = 5.0
# The drives settle after the command has ended (the following error
# decays, ~40 ms for the simulated axes): the final position is read when
# the tool is at rest, AT_REST_SAMPLES or more tool points over at least
# AT_REST_WINDOW s all within AT_REST_BAND of the newest (ten encoder
# counts of the simulated axes), or after AT_REST_TIMEOUT s with a warning.
AT_REST_BAND = 1e-6       # m
AT_REST_SAMPLES = 5
AT_REST_WINDOW = 0.1      # s
AT_REST_TIMEOUT = 2.0     # s


# ------------------------------------------------------------ no ROS here

def status_values(msg) -> dict:
    """A DiagnosticStatus's KeyValues as a dict, numbers and booleans parsed.

    Contract: snake_case keys, numbers as repr floats, booleans 'true'/'false'.
    Other strings stay strings.
    """
    out = {}
    for item in msg.values:
        text = item.value.strip()
        if text in ('true', 'false'):
            out[item.key] = text == 'true'
            continue
        for kind in (int, float):
            try:
                out[item.key] = kind(text)
                break
            except ValueError:
                continue
        else:
            out[item.key] = item.value
    return out


def _source_lines(path: ToolPath) -> list:
    try:
        with open(path.source, encoding='utf-8') as handle:
            return handle.read().splitlines()
    except (OSError, UnicodeDecodeError):
        return []


def offending_line(path: ToolPath, values: dict) -> dict:
    """Where a guard rejection points in the file.

    The guard reports ``segment``, the index of the path pose that ends the
    offending segment (0: the approach from the current tool position to
    the first pose), and ``x``, ``y``.  Poses are the path's vertices one to
    one, so the segment's pose gives the source line.  Without a usable
    ``segment``, the nearest segment to (x, y) does.

    :return: dict with ``line`` (1-based, or None), ``segment`` (or None),
        ``text`` (the source line, stripped, or ''), ``approach`` (True when
        the segment is the approach to the first pose).
    """
    segment = values.get('segment')
    if not (isinstance(segment, int) and 0 <= segment < len(path)):
        segment = None
        x, y = values.get('x'), values.get('y')
        if isinstance(x, (int, float)) and isinstance(y, (int, float)) \
                and math.isfinite(x) and math.isfinite(y):
            if len(path) == 1:
                segment = 0
            else:
                _, station = distance_to_polyline([[x, y]], path.points)
                stations = path.stations
                segment = int(min(max(np.searchsorted(stations, station[0], side='left'), 1),
                                  len(path) - 1))
    if segment is None:
        return {'line': None, 'segment': None, 'text': '', 'approach': False}
    line = path.line_of_pose(segment)
    lines = _source_lines(path)
    text = lines[line - 1].strip() if 0 < line <= len(lines) else ''
    return {'line': line, 'segment': segment, 'text': text, 'approach': segment == 0}


class RunRecord:
    """What was seen while a path ran: tool points, lambda, trajectory status.

    :param commanded: (N, 2) polyline the tool should follow (m, {w}),
        the approach from the start point included.
    """

    def __init__(self, commanded):
        self.commanded = np.atleast_2d(np.asarray(commanded, dtype=float))
        self.tracker = PolylineTracker(self.commanded)
        self.times = []       # s, monotonic
        self.points = []      # m, {w}
        self.stations = []    # m along the commanded path
        self.lambdas = []     # (lambda1, lambda2)
        self.following = []   # m
        self.state = None
        self.progress = None
        self.started_at = None
        self.finished_at = None
        self.at_rest = None         # the final position was read at rest
        self.settling_time = math.nan  # s from the end of the command to rest

    @property
    def total(self) -> float:
        return self.tracker.length

    def add_tool_point(self, t: float, point) -> None:
        station, _ = self.tracker.update(point)
        self.times.append(t)
        self.points.append((float(point[0]), float(point[1])))
        self.stations.append(station)

    def add_lambda(self, lambda1: float, lambda2: float) -> None:
        if math.isfinite(lambda1) and math.isfinite(lambda2):
            self.lambdas.append((max(lambda1, lambda2), min(lambda1, lambda2)))

    def add_trajectory_status(self, values: dict) -> None:
        self.state = values.get('state', self.state)
        progress = values.get('progress')
        if isinstance(progress, (int, float)):
            self.progress = float(progress)
        # following_error_max is the trajectory node's running maximum since
        # this trajectory started: it holds the peaks between two messages.
        for key in ('following_error', 'following_error_max'):
            following = values.get(key)
            if isinstance(following, (int, float)) and math.isfinite(following):
                self.following.append(abs(float(following)))

    def speed(self, span: float = 0.25) -> float:
        """Tool speed (m/s) over the last ``span`` seconds of tool points."""
        if len(self.times) < 2:
            return 0.0
        end = len(self.times) - 1
        begin = end
        while begin > 0 and self.times[end] - self.times[begin - 1] <= span:
            begin -= 1
        if begin == end:
            begin = end - 1
        dt = self.times[end] - self.times[begin]
        if dt <= 0.0:
            return 0.0
        steps = np.diff(np.asarray(self.points[begin:end + 1]), axis=0)
        return float(np.hypot(*steps.T).sum() / dt)


def rest_start(times, points, band: float = AT_REST_BAND, count: int = AT_REST_SAMPLES,
               window: float = AT_REST_WINDOW) -> Optional[int]:
    """Where the tool came to rest: index of the first point of the resting run, or None.

    :param times: Receipt times of the tool points (s, monotonic).
    :param points: Tool points (m, {w}), oldest first.
    :return: The index ``i`` such that ``points[i:]`` all lie within ``band``
        (m) of the newest point, when they are ``count`` or more and span at
        least ``window`` seconds; None while the tool is not (yet) at rest.
    """
    if not len(points):
        return None
    newest = points[-1]
    begin = len(points) - 1
    while begin > 0 and math.hypot(points[begin - 1][0] - newest[0],
                                   points[begin - 1][1] - newest[1]) <= band:
        begin -= 1
    if len(points) - begin >= count and times[-1] - times[begin] >= window:
        return begin
    return None


def summarise(record: RunRecord, path: ToolPath, verdict: Optional[dict] = None) -> dict:
    """The run summary as plain numbers (m, s, m/s); NaN where nothing was measured.

    Contour error is the distance of every measured tool point to the
    commanded polyline (approach included); RMS is over the tool_state
    samples, which come at a steady rate.
    """
    verdict = verdict or {}
    points = np.asarray(record.points, dtype=float).reshape(-1, 2)
    if len(points):
        contour, _ = distance_to_polyline(points, record.commanded)
        contour_max = float(contour.max())
        contour_rms = float(math.sqrt(float(np.mean(contour ** 2))))
        final_error = float(math.hypot(*(points[-1] - path.points[-1])))
    else:
        contour_max = contour_rms = final_error = math.nan
    lambdas = np.asarray(record.lambdas, dtype=float).reshape(-1, 2)
    elapsed = (record.finished_at - record.started_at
               if record.started_at is not None and record.finished_at is not None
               else math.nan)
    return {
        'time': elapsed,
        'path_length': path.length,
        'approach_length': record.total - path.length,
        # How far along the commanded polyline (approach included) the tool
        # was tracked: record.total when it ran the whole path.
        'distance_done': record.tracker.station,
        'contour_error_max': contour_max,
        'contour_error_rms': contour_rms,
        'following_error_max': max(record.following) if record.following else math.nan,
        'lambda_min': float(lambdas[:, 1].min()) if len(lambdas) else math.nan,
        'lambda_max': float(lambdas[:, 0].max()) if len(lambdas) else math.nan,
        'lambda_min_planned': verdict.get('lambda_min_seen', math.nan),
        'lambda_max_planned': verdict.get('lambda_max_seen', math.nan),
        'feed_rate': verdict.get('feed_rate', math.nan),
        'feed_limited': verdict.get('feed_limited'),
        'planned_duration': verdict.get('duration', math.nan),
        'final_position_error': final_error,
        'at_rest': record.at_rest,
        'settling_time': record.settling_time,
        'samples': len(points),
    }


def progress_line(record: RunRecord, width: int = 24) -> str:
    """One status line: bar, distance done / total, speed, lambda, state."""
    total = record.total
    done = record.stations[-1] if record.stations else 0.0
    fraction = min(max(done / total, 0.0), 1.0) if total > 0.0 else 0.0
    filled = int(round(fraction * width))
    bar = '#' * filled + '-' * (width - filled)
    text = f'[{bar}] {done:7.3f}/{total:.3f} m {100.0 * fraction:3.0f}%' \
           f'  feed {record.speed():.4f} m/s'
    if record.lambdas:
        lambda1, lambda2 = record.lambdas[-1]
        text += f'  lambda {lambda2:.3f}..{lambda1:.3f}'
    if record.state:
        text += f'  {record.state}'
        if record.progress is not None:
            text += f' {100.0 * record.progress:.0f}%'
    return text


def _format_length(value: float) -> str:
    return 'n/a' if not math.isfinite(value) else f'{value:.6f} m'


def format_summary(summary: dict) -> str:
    """The summary as the lines pkm-send prints."""
    def um(value):
        if not math.isfinite(value):
            return 'n/a'
        return f'{value * 1e6:.1f} um' if value < 1e-3 else f'{value * 1e3:.3f} mm'

    def num(value, fmt='.3f'):
        return 'n/a' if not isinstance(value, (int, float)) or not math.isfinite(value) \
            else format(value, fmt)

    lines = [
        f'time            {num(summary["time"], ".2f")} s '
        f'(planned {num(summary["planned_duration"], ".2f")} s)',
        f'path length     {_format_length(summary["path_length"])}'
        + (f' (+ {summary["approach_length"]:.6f} m approach)'
           if summary['approach_length'] > 1e-9 else ''),
        f'feed            {num(summary["feed_rate"], ".4f")} m/s'
        + (' (limited by the joint limits)' if summary.get('feed_limited') else ''),
        f'contour error   max {um(summary["contour_error_max"])}, '
        f'RMS {um(summary["contour_error_rms"])} ({summary["samples"]} samples)',
        f'following error max {um(summary["following_error_max"])}',
        f'lambda met      [{num(summary["lambda_min"])}, {num(summary["lambda_max"])}] '
        f'(planned [{num(summary["lambda_min_planned"])}, '
        f'{num(summary["lambda_max_planned"])}])',
        f'final position  {um(summary["final_position_error"])} from the last point'
        + (f' (at rest {num(1e3 * summary["settling_time"], ".0f")} ms after the command ended)'
           if summary.get('at_rest') else
           ' (not at rest)' if summary.get('at_rest') is False else ''),
    ]
    return '\n'.join(lines)


def _json_safe(value):
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_json_safe(v) for v in value]
    if isinstance(value, np.generic):
        return value.item()
    return value


def write_plot(filename: str, record: RunRecord, path: ToolPath) -> None:
    """Commanded vs executed path, and contour error along the path, to a PNG."""
    import matplotlib
    matplotlib.use('Agg')
    from matplotlib import pyplot as plt

    points = np.asarray(record.points, dtype=float).reshape(-1, 2)
    figure, (ax_path, ax_error) = plt.subplots(1, 2, figsize=(12, 5.5))
    ax_path.plot(record.commanded[:, 0], record.commanded[:, 1], '-', color='0.6', lw=2.5,
                 label='commanded')
    if len(points):
        ax_path.plot(points[:, 0], points[:, 1], '-', color='C3', lw=1.0,
                     label='executed (tool_state)')
    if len(record.commanded) > len(path.points):
        ax_path.plot(*record.commanded[0], '^', color='0.3', label='start (approach from)')
    ax_path.plot(*path.points[0], 'o', color='C2', label='first point')
    ax_path.plot(*path.points[-1], 's', color='C0', label='last point')
    ax_path.set_aspect('equal', adjustable='datalim')
    ax_path.set_xlabel('x (m, workpiece frame)')
    ax_path.set_ylabel('y (m, workpiece frame)')
    ax_path.set_title(os.path.basename(path.source))
    ax_path.legend(loc='best', fontsize='small')
    ax_path.grid(True, alpha=0.3)
    if len(points):
        contour, _ = distance_to_polyline(points, record.commanded)
        ax_error.plot(record.stations, contour * 1e6, '-', color='C3', lw=1.0)
    ax_error.set_xlabel('distance along the path (m)')
    ax_error.set_ylabel('contour error (um)')
    ax_error.set_title('contour error: measured tool point to commanded path')
    ax_error.grid(True, alpha=0.3)
    figure.tight_layout()
    figure.savefig(filename, dpi=110)
    plt.close(figure)


# ------------------------------------------------------------ command line

def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog='pkm-send',
        description='Send a tool path (CSV of x,y in metres, or G-code) to a running '
                    'pkm_control node set and follow it to the end.',
        epilog='exit codes: 0 done, 2 usage or file error, 3 rejected, 4 fault, '
               '5 timeout, 130 interrupted (Ctrl-C stops the motion)')
    parser.add_argument('file', metavar='FILE', help='tool path: .csv or G-code '
                        '(.nc .ngc .gcode .gc .g .tap .cnc)')
    parser.add_argument('--format', choices=('csv', 'gcode'),
                        help='file format (default: from the extension)')
    parser.add_argument('--namespace', default='', help='namespace of the node set '
                        '(default: the root namespace)')
    parser.add_argument('--feed', type=float, metavar='M_PER_S',
                        help='feed rate for the whole path (m/s), instead of the file\'s')
    parser.add_argument('--chord-tolerance', type=float, default=DEFAULT_CHORD_TOLERANCE,
                        metavar='M', help='G-code arc chord tolerance (m, default '
                        f'{DEFAULT_CHORD_TOLERANCE:g})')
    parser.add_argument('--timeout', type=float, metavar='S',
                        help='limit for the motion (s; default: twice the planned duration '
                             f'+ 10 s, or {DEFAULT_MOTION_TIMEOUT:.0f} s)')
    parser.add_argument('--connect-timeout', type=float, default=10.0, metavar='S',
                        help='limit for finding the IK node and setting the feed (s, '
                             'default 10)')
    parser.add_argument('--verdict-timeout', type=float, default=30.0, metavar='S',
                        help='limit for the guard\'s verdict after sending (s, default 30: '
                             'a long program takes the guard a while to check)')
    parser.add_argument('--reset', action='store_true',
                        help='if the trajectory node is holding (after a stop) or in fault, '
                             'call its ~/reset first (it refuses while the cause remains)')
    parser.add_argument('--quiet', action='store_true',
                        help='no progress bar and no information lines on stderr')
    parser.add_argument('--json', action='store_true',
                        help='print the result and summary as one JSON object on stdout')
    parser.add_argument('--plot', metavar='PNG', help='write commanded vs executed path and '
                        'contour error to this PNG (needs matplotlib)')
    parser.add_argument('--record', metavar='MCAP', help='record the run to an MCAP file '
                        '(needs mcap-ros2-support: pip install .[record])')
    return parser


def _check_args(parser, args) -> None:
    if args.feed is not None and not (math.isfinite(args.feed) and args.feed > 0.0):
        parser.error(f'--feed must be > 0 m/s, got {args.feed}')
    if not (math.isfinite(args.chord_tolerance) and args.chord_tolerance > 0.0):
        parser.error(f'--chord-tolerance must be > 0 m, got {args.chord_tolerance}')
    for name in ('timeout', 'connect_timeout', 'verdict_timeout'):
        value = getattr(args, name)
        if value is not None and not (math.isfinite(value) and value > 0.0):
            parser.error(f'--{name.replace("_", "-")} must be > 0 s, got {value}')
    if args.plot:
        try:
            import matplotlib  # noqa: F401
        except ImportError:
            parser.error('--plot needs matplotlib (pip install .[plot])')
    if args.record:
        try:
            import mcap.writer  # noqa: F401
            import mcap_ros2  # noqa: F401
        except ImportError:
            parser.error('--record needs mcap-ros2-support (pip install .[record])')


class Output:
    """Where pkm-send talks: information and progress on stderr, results on stdout."""

    def __init__(self, quiet: bool, as_json: bool):
        self.quiet = quiet
        self.as_json = as_json
        self.tty = sys.stderr.isatty()
        self._last_progress = 0.0
        self._bar_shown = False

    def info(self, text: str) -> None:
        if not self.quiet:
            self._clear_bar()
            print(f'pkm-send: {text}', file=sys.stderr, flush=True)

    def error(self, text: str) -> None:
        self._clear_bar()
        print(f'pkm-send: {text}', file=sys.stderr, flush=True)

    def progress(self, record: RunRecord, force: bool = False) -> None:
        if self.quiet:
            return
        now = time.monotonic()
        # A terminal gets a live bar; a log gets a line every 2 s.
        period = 0.1 if self.tty else 2.0
        if not force and now - self._last_progress < period:
            return
        self._last_progress = now
        line = progress_line(record)
        if self.tty:
            sys.stderr.write('\r\033[K' + line)
            self._bar_shown = True
        else:
            sys.stderr.write(line + '\n')
        sys.stderr.flush()

    def _clear_bar(self) -> None:
        if self._bar_shown:
            sys.stderr.write('\r\033[K')
            self._bar_shown = False

    def finish_bar(self) -> None:
        if self._bar_shown:
            sys.stderr.write('\n')
            sys.stderr.flush()
            self._bar_shown = False


# ------------------------------------------------------------- the ROS half
# rclpy is imported inside these functions so that --help, file errors and
# the functions above work without starting ROS.

def message_definition(type_name: str) -> str:
    """The ros2msg schema text of ``pkg/msg/Type`` with its dependencies, as rosbag2 writes it.

    Read from the packages' installed ``msg/*.msg`` files (``share/<pkg>``),
    each dependency after a line of 80 '=' and ``MSG: pkg/Type``.

    :raises FileNotFoundError: when a definition file cannot be found.
    """
    import re as _re
    primitives = {'bool', 'byte', 'char', 'float32', 'float64', 'int8', 'uint8', 'int16',
                  'uint16', 'int32', 'uint32', 'int64', 'uint64', 'string', 'wstring'}

    def share_dirs(package):
        dirs = []
        try:
            from ament_index_python.packages import get_package_share_directory
            dirs.append(get_package_share_directory(package))
        except Exception:  # noqa: BLE001 - no ament index: look where the wheels put it
            pass
        prefixes = [sys.prefix] + [p for p in os.environ.get('AMENT_PREFIX_PATH', '').split(
            os.pathsep) if p]
        dirs += [os.path.join(prefix, 'share', package) for prefix in prefixes]
        return dirs

    def read(package, name):
        for folder in share_dirs(package):
            candidate = os.path.join(folder, 'msg', name + '.msg')
            if os.path.isfile(candidate):
                with open(candidate, encoding='utf-8') as handle:
                    return handle.read()
        raise FileNotFoundError(f'no definition of {package}/msg/{name} under '
                                f'{share_dirs(package)}')

    def dependencies(package, text):
        found = []
        for line in text.splitlines():
            line = line.split('#', 1)[0].strip()
            if not line:
                continue
            field_type = line.split()[0]
            if '=' in line.split(None, 1)[-1] and field_type in primitives:
                continue  # a constant
            base = _re.sub(r'\[.*\]$', '', field_type)
            base = _re.sub(r'<=\d+$', '', base)
            if base in primitives:
                continue
            if '/' in base:
                dep_package, dep_name = base.split('/')[0], base.split('/')[-1]
            else:
                dep_package, dep_name = package, base
            found.append((dep_package, dep_name))
        return found

    package, _, name = type_name.split('/')
    main_text = read(package, name)
    parts, seen = [], {(package, name)}
    queue = dependencies(package, main_text)
    while queue:
        dep = queue.pop(0)
        if dep in seen:
            continue
        seen.add(dep)
        text = read(*dep)
        parts.append('=' * 80 + f'\nMSG: {dep[0]}/{dep[1]}\n' + text)
        queue += dependencies(dep[0], text)
    return '\n'.join([main_text.rstrip('\n')] + [p.rstrip('\n') for p in parts]) + '\n'


class _Recorder:
    """Writes the serialized messages of the node set's topics to an MCAP file."""

    def __init__(self, node, filename, topics):
        from mcap.writer import CompressionType, Writer
        compression = CompressionType.NONE
        for kind, module in (('ZSTD', 'zstandard'), ('LZ4', 'lz4')):
            try:
                __import__(module)
                compression = getattr(CompressionType, kind)
                break
            except ImportError:
                continue
        self._handle = open(filename, 'wb')
        self._writer = Writer(self._handle, compression=compression)
        self._writer.start(profile='ros2', library='pkm_control pkm-send')
        self._node = node
        self._subscriptions = []
        self._schemas = {}
        self.count = 0
        for topic, msg_type, qos in topics:
            type_name = _type_name(msg_type)
            if type_name not in self._schemas:
                self._schemas[type_name] = self._writer.register_schema(
                    type_name, 'ros2msg', message_definition(type_name).encode())
            resolved = node.resolve_topic_name(topic)
            channel = self._writer.register_channel(resolved, 'cdr', self._schemas[type_name])
            self._subscriptions.append(node.create_subscription(
                msg_type, topic, self._writer_for(channel), qos, raw=True))

    def _writer_for(self, channel):
        def write(data):
            stamp = time.time_ns()
            self._writer.add_message(channel, log_time=stamp, data=bytes(data),
                                     publish_time=stamp)
            self.count += 1
        return write

    def close(self):
        for subscription in self._subscriptions:
            self._node.destroy_subscription(subscription)
        self._subscriptions = []
        self._writer.finish()
        self._handle.close()


def _type_name(msg_type) -> str:
    module = msg_type.__module__.split('.')
    return f'{module[0]}/{module[1]}/{msg_type.__name__}'


class _Session:
    """One run of pkm-send on its own rclpy node."""

    def __init__(self, path: ToolPath, options, out: Output):
        from diagnostic_msgs.msg import DiagnosticStatus
        from geometry_msgs.msg import PointStamped
        from nav_msgs.msg import Path
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.node import Node
        from rclpy.qos import (DurabilityPolicy, HistoryPolicy, QoSProfile,
                               ReliabilityPolicy)
        from pkm_control.ros.common import STATUS_QOS

        self.path = path
        self.options = options
        self.out = out
        namespace = '/' + options.namespace.strip('/') if options.namespace.strip('/') else '/'
        self.node = Node(f'pkm_send_{os.getpid()}', namespace=namespace)
        self.executor = SingleThreadedExecutor()
        self.executor.add_node(self.node)
        # Volatile where history would only be stale; reliable so that no
        # state change is lost; best effort for the streams, which matches
        # publishers of either reliability.
        events = QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE,
                            durability=DurabilityPolicy.VOLATILE,
                            history=HistoryPolicy.KEEP_LAST)
        stream = QoSProfile(depth=50, reliability=ReliabilityPolicy.BEST_EFFORT,
                            durability=DurabilityPolicy.VOLATILE,
                            history=HistoryPolicy.KEEP_LAST)
        self.qos = {'events': events, 'stream': stream, 'status': STATUS_QOS}
        self.path_publisher = self.node.create_publisher(Path, 'tool_path', 10)
        self.verdicts = []          # (monotonic time, values, message)
        self.trajectory = []        # (monotonic time, values)
        self.tool_points = []       # (monotonic time, (x, y))
        self.lambdas = []           # (monotonic time, lambda1, lambda2)
        self.guard_subscription = self.node.create_subscription(
            DiagnosticStatus, 'guard_status', self._on_guard, STATUS_QOS)
        # Transient local like the publisher: the trajectory node's current
        # state arrives on the match, not only with its next 10 Hz status.
        self.node.create_subscription(DiagnosticStatus, 'trajectory_status',
                                      self._on_trajectory, STATUS_QOS)
        self.node.create_subscription(PointStamped, 'tool_state', self._on_tool_state, stream)
        self._subscribe_lambda(stream)
        self.accepted = False
        self.refused_before = None
        self.recorder = None
        if options.record:
            self.recorder = self._start_recorder(options.record)

    # callbacks: store, the main loop decides
    def _on_guard(self, msg):
        self.verdicts.append((time.monotonic(), status_values(msg), msg))

    def _on_trajectory(self, msg):
        self.trajectory.append((time.monotonic(), status_values(msg)))

    def _on_tool_state(self, msg):
        self.tool_points.append((time.monotonic(), (msg.point.x, msg.point.y)))

    def _subscribe_lambda(self, qos):
        from std_msgs.msg import Float64MultiArray

        def on_metrics(msg):
            if len(msg.data) >= 2:
                self.lambdas.append((time.monotonic(), float(msg.data[0]), float(msg.data[1])))
        self.node.create_subscription(Float64MultiArray, LAMBDA_TOPIC, on_metrics, qos)

    def _start_recorder(self, filename):
        from diagnostic_msgs.msg import DiagnosticStatus
        from geometry_msgs.msg import PointStamped
        from nav_msgs.msg import Path
        from sensor_msgs.msg import JointState
        from trajectory_msgs.msg import JointTrajectory
        topics = [('tool_path', Path, self.qos['events']),
                  ('guard_status', DiagnosticStatus, self.qos['events']),
                  ('trajectory_status', DiagnosticStatus, self.qos['events']),
                  ('tool_state', PointStamped, self.qos['stream']),
                  ('joint_setpoints', JointTrajectory, self.qos['events']),
                  ('joint_commands', JointState, self.qos['stream']),
                  ('joint_states', JointState, self.qos['stream'])]
        return _Recorder(self.node, filename, topics)

    def spin_until(self, predicate, timeout: float) -> bool:
        deadline = time.monotonic() + timeout
        while True:
            if predicate():
                return True
            remaining = deadline - time.monotonic()
            if remaining <= 0.0:
                return False
            self.executor.spin_once(timeout_sec=min(0.05, remaining))

    def close(self):
        if self.recorder is not None:
            self.recorder.close()
        self.executor.shutdown()
        self.node.destroy_node()

    # the run
    def run(self, feed: Optional[float], result: dict) -> int:
        options, out, path = self.options, self.out, self.path
        ns = self.node.get_namespace().rstrip('/')
        deadline = time.monotonic() + options.connect_timeout
        if not self.spin_until(lambda: self.path_publisher.get_subscription_count() > 0,
                               deadline - time.monotonic()):
            return self._fail(result, EXIT_TIMEOUT, 'NO_IK_NODE',
                              f'no node subscribes to {ns}/tool_path within '
                              f'{options.connect_timeout:g} s: is the node set running '
                              f'(pkm-bringup) in this namespace and ROS_DOMAIN_ID?')
        if not self.spin_until(lambda: self.guard_subscription.get_publisher_count() > 0,
                               deadline - time.monotonic()):
            return self._fail(result, EXIT_TIMEOUT, 'NO_GUARD_STATUS',
                              f'nobody publishes {ns}/guard_status')
        # Transient-local history arrives right after the match; wait for it
        # (and for a tool point: the approach starts there) before taking
        # the sequence baseline.
        # trajectory_status comes at 10 Hz: one is due within the same wait.
        settle_end = time.monotonic() + HISTORY_SETTLE
        self.spin_until(lambda: time.monotonic() >= settle_end and self.tool_points
                        and self.trajectory,
                        max(HISTORY_SETTLE, min(STATE_WAIT, deadline - time.monotonic())))
        baseline = max((v.get('sequence', 0) for _, v, _ in self.verdicts
                        if isinstance(v.get('sequence'), int)), default=0)
        stale = len(self.verdicts)
        # A trajectory node that holds or is in fault refuses setpoints: the
        # path would be accepted and never run.
        latest = self.trajectory[-1][1] if self.trajectory else {}
        if options.reset and latest.get('state') in ('fault', 'holding'):
            code = self._reset(latest['state'], deadline, result)
            if code is not None:
                return code
            latest = self.trajectory[-1][1]
        if latest.get('state') in ('fault', 'holding', 'stopping'):
            why = latest.get('last_fault') if latest.get('state') == 'fault' else ''
            return self._fail(result, EXIT_FAULT, 'TRAJECTORY_NOT_READY',
                              f'{ns}/trajectory_node is {latest["state"]}'
                              + (f' ({why})' if why else '')
                              + f': call {ns}/trajectory_node/reset first (pkm-send --reset); '
                              'nothing was sent')
        if not self.trajectory:
            out.info(f'no {ns}/trajectory_status yet: is the trajectory node running?')
        self.refused_before = latest.get('setpoints_refused')

        if feed is not None:
            code = self._set_feed(feed, deadline, result)
            if code is not None:
                return code

        start = self.tool_points[-1][1] if self.tool_points else None
        commanded = path.points
        if start is not None and math.hypot(start[0] - path.points[0, 0],
                                            start[1] - path.points[0, 1]) > 1e-9:
            commanded = np.vstack([start, path.points])
        record = RunRecord(commanded)
        self.path_publisher.publish(self._path_message())
        sent_at = time.monotonic()
        out.info(f'sent {len(path)} poses to {ns}/tool_path; waiting for the guard')

        def our_verdict():
            for _, values, msg in self.verdicts[stale:]:
                if values.get('request', 'tool_path') != 'tool_path':
                    continue
                sequence = values.get('sequence')
                if isinstance(sequence, int) and sequence <= baseline:
                    continue
                return values, msg
            return None

        if not self.spin_until(lambda: our_verdict() is not None, options.verdict_timeout):
            return self._fail(result, EXIT_TIMEOUT, 'NO_VERDICT',
                              f'no verdict on {ns}/guard_status within '
                              f'{options.verdict_timeout:g} s of sending the path')
        values, msg = our_verdict()
        result['verdict'] = values
        if values.get('verdict') != 'accepted':
            return self._rejected(values, msg, result)
        verdict_index = self.verdicts.index(next(v for v in self.verdicts
                                                 if v[1] is values))
        duration = values.get('duration')
        out.info(f'accepted (sequence {values.get("sequence")}): feed '
                 f'{values.get("feed_rate", float("nan")):.4f} m/s'
                 + (' (limited by the joint limits)' if values.get('feed_limited') else '')
                 + (f', planned {duration:.2f} s' if isinstance(duration, (int, float)) else ''))
        if options.timeout is not None:
            limit = options.timeout
        elif isinstance(duration, (int, float)) and math.isfinite(duration):
            limit = 2.0 * duration + 10.0
        else:
            limit = DEFAULT_MOTION_TIMEOUT
        return self._follow(record, values, verdict_index, sent_at, limit, result)

    def _path_message(self):
        from geometry_msgs.msg import PoseStamped
        from nav_msgs.msg import Path
        msg = Path()
        msg.header.stamp = self.node.get_clock().now().to_msg()
        msg.header.frame_id = self.frame_id()
        for x, y in self.path.points:
            pose = PoseStamped()
            pose.header = msg.header
            pose.pose.position.x = float(x)
            pose.pose.position.y = float(y)
            pose.pose.orientation.w = 1.0
            msg.poses.append(pose)
        return msg

    def frame_id(self) -> str:
        return ''

    def _set_feed(self, feed, deadline, result) -> Optional[int]:
        from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
        from rcl_interfaces.srv import SetParameters
        client = self.node.create_client(SetParameters, 'ik_node/set_parameters')
        service = self.node.resolve_service_name('ik_node/set_parameters')
        try:
            if not client.wait_for_service(timeout_sec=max(deadline - time.monotonic(), 0.5)):
                return self._fail(result, EXIT_TIMEOUT, 'NO_PARAMETER_SERVICE',
                                  f'{service} is not available')
            request = SetParameters.Request()
            request.parameters = [Parameter(name='feed_rate', value=ParameterValue(
                type=ParameterType.PARAMETER_DOUBLE, double_value=float(feed)))]
            future = client.call_async(request)
            if not self.spin_until(future.done, max(deadline - time.monotonic(), 2.0)):
                return self._fail(result, EXIT_TIMEOUT, 'NO_PARAMETER_SERVICE',
                                  f'{service} did not answer')
            answer = future.result().results[0]
            if not answer.successful:
                return self._fail(result, EXIT_REJECTED, 'FEED_REFUSED',
                                  f'the IK node refused feed_rate {feed:.6g} m/s: '
                                  f'{answer.reason}')
            self.out.info(f'feed_rate set to {feed:.6g} m/s')
            result['feed_rate_set'] = float(feed)
            return None
        finally:
            self.node.destroy_client(client)

    def _fail(self, result, code, error_code, reason) -> int:
        self.out.error(reason)
        result.update(code=error_code, reason=reason)
        return code

    def _rejected(self, values, msg, result) -> int:
        where = offending_line(self.path, values)
        code = values.get('code', 'REJECTED')
        result.update(code=code, reason=msg.message, line=where['line'],
                      segment=where['segment'], source_text=where['text'])
        self.out.error(f'rejected: {code}: {msg.message}')
        if where['line'] is not None:
            what = (' (the approach from the current tool position to the first point)'
                    if where['approach'] else '')
            self.out.error(f'  {self.path.source}:{where["line"]}: {where["text"]}{what}')
        x, y = values.get('x'), values.get('y')
        if isinstance(x, (int, float)) and isinstance(y, (int, float)):
            self.out.error(f'  at x={x:.6f} y={y:.6f} m (workpiece frame)'
                           + (f', segment ending at pose {where["segment"]}'
                              if where['segment'] is not None else ''))
        return EXIT_REJECTED

    def _follow(self, record, verdict, verdict_index, sent_at, limit, result) -> int:
        out = self.out
        deadline = time.monotonic() + limit
        tool_seen = len(self.tool_points)
        for t, point in self.tool_points:
            if t >= sent_at:
                record.add_tool_point(t, point)
        status_seen = len(self.trajectory)
        lambda_seen = len(self.lambdas)
        started = False
        outcome = None
        self.accepted = True
        while outcome is None:
            self.executor.spin_once(timeout_sec=0.05)
            for t, point in self.tool_points[tool_seen:]:
                record.add_tool_point(t, point)
            tool_seen = len(self.tool_points)
            for _, lambda1, lambda2 in self.lambdas[lambda_seen:]:
                record.add_lambda(lambda1, lambda2)
            lambda_seen = len(self.lambdas)
            for t, values in self.trajectory[status_seen:]:
                state = values.get('state')
                if state == 'moving' and not started:
                    started = True
                    record.started_at = t
                if started or state == 'fault':
                    record.add_trajectory_status(values)
                refused = values.get('setpoints_refused')
                if isinstance(refused, int) and isinstance(self.refused_before, int) \
                        and refused > self.refused_before:
                    outcome = (EXIT_FAULT, 'SETPOINTS_REFUSED', 'the trajectory node refused '
                               f'the setpoints: {values.get("last_refusal", "") or "?"}')
                    break
                if state == 'fault':
                    outcome = (EXIT_FAULT, 'TRAJECTORY_FAULT',
                               f'trajectory fault: {values.get("last_fault", "") or "?"}')
                    break
                if started and state == 'holding':
                    outcome = (EXIT_FAULT, 'STOPPED', 'the trajectory node stopped and holds '
                               'before the end of the path (~/stop?)')
                    break
                if started and state == 'idle':
                    record.finished_at = t
                    outcome = (EXIT_DONE, None, None)
                    break
            status_seen = len(self.trajectory)
            for _, values, _ in self.verdicts[verdict_index + 1:]:
                if values.get('verdict') == 'accepted':
                    outcome = (EXIT_FAULT, 'REPLACED', 'another request was accepted '
                               f'(sequence {values.get("sequence")}) and replaced this path')
            out.progress(record)
            if outcome is None and time.monotonic() > deadline:
                outcome = (EXIT_TIMEOUT, 'MOTION_TIMEOUT', f'the path did not finish within '
                           f'{limit:.1f} s; stopping')
        code, error_code, reason = outcome
        if code == EXIT_DONE:
            fresh = len(self.tool_points)

            def rest():
                times = [t for t, _ in self.tool_points[fresh:]]
                begin = rest_start(times, [p for _, p in self.tool_points[fresh:]])
                return None if begin is None else times[begin]

            record.at_rest = self.spin_until(lambda: rest() is not None, AT_REST_TIMEOUT)
            rested_at = rest()
            if rested_at is not None:
                record.settling_time = max(rested_at - record.finished_at, 0.0)
            else:
                out.error(f'warning: the tool did not come to rest (within {AT_REST_BAND:g} m '
                          f'over {AT_REST_WINDOW:g} s) in {AT_REST_TIMEOUT:g} s after the '
                          'end of the path; the final position is the last one measured')
            for t, point in self.tool_points[tool_seen:]:
                record.add_tool_point(t, point)
            out.progress(record, force=True)
        else:
            if record.finished_at is None and record.started_at is not None:
                record.finished_at = time.monotonic()
            if code == EXIT_TIMEOUT:
                self.stop_motion()
        out.finish_bar()
        summary = summarise(record, self.path, verdict)
        result['summary'] = summary
        if self.options.plot:
            write_plot(self.options.plot, record, self.path)
            out.info(f'plot written to {self.options.plot}')
        if self.recorder is not None:
            out.info(f'recorded {self.recorder.count} messages to {self.options.record}')
        if error_code is not None:
            return self._fail(result, code, error_code, reason)
        return code

    def _reset(self, state: str, deadline: float, result: dict) -> Optional[int]:
        """``--reset``: leave holding or fault through trajectory_node/reset."""
        from std_srvs.srv import Trigger
        ns = self.node.get_namespace().rstrip('/')
        client = self.node.create_client(Trigger, 'trajectory_node/reset')
        try:
            if not client.wait_for_service(timeout_sec=max(0.1, deadline - time.monotonic())):
                return self._fail(result, EXIT_TIMEOUT, 'NO_RESET_SERVICE',
                                  f'{ns}/trajectory_node/reset is not available')
            future = client.call_async(Trigger.Request())
            if not self.spin_until(future.done, max(0.1, deadline - time.monotonic())):
                return self._fail(result, EXIT_TIMEOUT, 'NO_RESET_SERVICE',
                                  f'{ns}/trajectory_node/reset did not answer')
            answer = future.result()
            if not answer.success:
                return self._fail(result, EXIT_FAULT, 'RESET_REFUSED',
                                  f'{ns}/trajectory_node was {state} and refused the reset: '
                                  f'{answer.message}; nothing was sent')
            self.out.info(f'reset {ns}/trajectory_node ({state}): {answer.message}')
            seen = len(self.trajectory)
            if not self.spin_until(lambda: any(v.get('state') == 'idle'
                                               for _, v in self.trajectory[seen:]),
                                   max(0.1, deadline - time.monotonic())):
                return self._fail(result, EXIT_TIMEOUT, 'RESET_NOT_IDLE',
                                  f'{ns}/trajectory_node did not report idle after the reset')
            return None
        finally:
            self.node.destroy_client(client)

    def stop_motion(self) -> None:
        """Ask the trajectory node for its jerk-limited stop (best effort, 2 s)."""
        from std_srvs.srv import Trigger
        client = self.node.create_client(Trigger, 'trajectory_node/stop')
        try:
            if client.wait_for_service(timeout_sec=2.0):
                future = client.call_async(Trigger.Request())
                if self.spin_until(future.done, 2.0):
                    self.out.error(f'stop: {future.result().message or "requested"}')
                    return
            self.out.error('could not reach trajectory_node/stop')
        finally:
            self.node.destroy_client(client)


def _raise_interrupt(signum, frame):
    raise KeyboardInterrupt


def _run_ros(path, feed, options, out, result, ros_args) -> int:
    import rclpy
    from rclpy.signals import SignalHandlerOptions
    # No rclpy signal handler: Ctrl-C must leave the context alive so that
    # the stop request can still go out.
    rclpy.init(args=['pkm-send', *ros_args], signal_handler_options=SignalHandlerOptions.NO)
    # Explicitly, not Python's default: a process started with SIGINT
    # ignored (a background job of a non-interactive shell, some CI
    # runners) inherits SIG_IGN, and Python then leaves Ctrl-C ignored.
    # Here Ctrl-C is the operator's stop, and pkm-bringup stops its
    # sender with SIGINT too: it must never be ignored.
    signal.signal(signal.SIGINT, signal.default_int_handler)
    signal.signal(signal.SIGTERM, _raise_interrupt)
    session = None
    try:
        session = _Session(path, options, out)
        try:
            return session.run(feed, result)
        except KeyboardInterrupt:
            out.finish_bar()
            out.error('interrupted')
            if session.accepted or result.get('verdict', {}).get('verdict') == 'accepted':
                session.stop_motion()
            result.update(result='interrupted', code='INTERRUPTED')
            return EXIT_INTERRUPTED
    finally:
        if session is not None:
            session.close()
        rclpy.try_shutdown()


def main(args=None) -> int:
    """Console script ``pkm-send``; returns (and exits with) the exit code."""
    argv = list(sys.argv[1:] if args is None else args)
    ros_args = []
    if '--ros-args' in argv:
        cut = argv.index('--ros-args')
        argv, ros_args = argv[:cut], argv[cut:]
    parser = build_parser()
    options = parser.parse_args(argv)
    _check_args(parser, options)
    out = Output(options.quiet, options.json)
    result = {'file': options.file}
    try:
        path = read_toolpath(options.file, options.format, options.chord_tolerance)
    except ToolPathError as exc:
        out.error(str(exc))
        result.update(result='error', exit_code=EXIT_USAGE, code=exc.code,
                      reason=exc.reason, line=exc.line, word=exc.word)
        return _finish(out, result, EXIT_USAGE)
    choice = path_feed(path)
    if options.feed is not None:
        feed, feed_source = options.feed, '--feed'
    elif choice.feed_rate is not None:
        feed, feed_source = choice.feed_rate, 'the file'
        if choice.warning:
            out.error(f'warning: {choice.warning}')
    else:
        feed, feed_source = None, None
    out.info(f'{path.source}: {len(path)} points, {path.length:.4f} m'
             + (f', feed {feed:.6g} m/s from {feed_source}' if feed is not None
                else ', no feed programmed: the IK node\'s feed_rate applies'))

    try:
        code = _run_ros(path, feed, options, out, result, ros_args)
    except KeyboardInterrupt:
        code = EXIT_INTERRUPTED
        result.setdefault('result', 'interrupted')
    return _finish(out, result, code)


def _finish(out: Output, result: dict, code: int) -> int:
    out.finish_bar()
    result.setdefault('result', RESULT_NAMES.get(code, 'error'))
    result['exit_code'] = code
    if out.as_json:
        print(json.dumps(_json_safe(result), sort_keys=True), flush=True)
    elif 'summary' in result:
        print(format_summary(result['summary']), flush=True)
    return code


if __name__ == '__main__':
    sys.exit(main())
