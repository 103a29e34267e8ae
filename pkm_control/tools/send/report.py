"""What a pkm-send run saw and what it means: no ROS here.

Status decoding (:func:`status_values`), where a rejection points in the
file (:func:`offending_line`), the record of a run (:class:`RunRecord`),
when the tool came to rest (:func:`rest_start`), the summary
(:func:`summarise`, :class:`RunSummary`), the JSON result
(:class:`RunReport`) and the plot (:func:`write_plot`, matplotlib being an
optional extra).  Lengths in m, times in s, points in the workpiece frame {w}.
"""

from __future__ import annotations

import dataclasses
import math
import os
from typing import Optional

import numpy as np

from pkm_control.contract import GuardKey, TrajectoryKey
from pkm_control.tools.exits import ExitCode
from pkm_control.tools.send.codes import Failure, SourceLocation
from pkm_control.tools.toolpath import PolylineTracker, ToolPath, distance_to_polyline

__all__ = ['AT_REST_BAND', 'AT_REST_SAMPLES', 'AT_REST_WINDOW', 'AT_REST_TIMEOUT',
           'status_values', 'offending_line', 'RunRecord', 'rest_start', 'RunSummary',
           'summarise', 'format_summary', 'RunReport', 'json_safe', 'write_plot']

# The drives settle after the command has ended (the following error
# decays, ~40 ms for the simulated axes): the final position is read when
# the tool is at rest, AT_REST_SAMPLES or more tool points over at least
# AT_REST_WINDOW s all within AT_REST_BAND of the newest (ten encoder
# counts of the simulated axes), or after AT_REST_TIMEOUT s with a warning.
AT_REST_BAND = 1e-6       # m
AT_REST_SAMPLES = 5
AT_REST_WINDOW = 0.1      # s
AT_REST_TIMEOUT = 2.0     # s


def status_values(msg) -> dict:
    """A DiagnosticStatus's KeyValues as a dict, numbers and booleans parsed.

    Contract: snake_case keys, numbers as repr floats, booleans 'true'/'false'
    (:func:`pkm_control.outcome.format_value`).  Other strings stay strings.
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


def _is_number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def offending_line(path: ToolPath, values: dict) -> SourceLocation:
    """Where a guard rejection points in the file.

    The guard reports ``segment``, the index of the path pose that ends the
    offending segment (0: the approach from the current tool position to
    the first pose), and ``x``, ``y``.  Poses are the path's vertices one to
    one, so the segment's pose gives the source line.  Without a usable
    ``segment``, the nearest segment to (x, y) does.

    :param values: The verdict's :func:`status_values`.
    :return: The :class:`~pkm_control.tools.send.codes.SourceLocation`; all
        None / '' when the verdict points nowhere.
    """
    segment = values.get(GuardKey.SEGMENT)
    if not (isinstance(segment, int) and 0 <= segment < len(path)):
        segment = None
        x, y = values.get(GuardKey.X), values.get(GuardKey.Y)
        if _is_number(x) and _is_number(y) and math.isfinite(x) and math.isfinite(y):
            if len(path) == 1:
                segment = 0
            else:
                _, station = distance_to_polyline([[x, y]], path.points)
                stations = path.stations
                segment = int(min(max(np.searchsorted(stations, station[0], side='left'), 1),
                                  len(path) - 1))
    if segment is None:
        return SourceLocation()
    line = path.line_of_pose(segment)
    lines = _source_lines(path)
    text = lines[line - 1].strip() if 0 < line <= len(lines) else ''
    return SourceLocation(line, segment, text, segment == 0)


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
        self.state = None     # the trajectory node's latest state (a string)
        self.progress = None
        self.planned_duration = math.nan  # s, the verdict's: the whole motion's path time
        self.started_at = None
        self.finished_at = None
        self.at_rest = None         # the final position was read at rest
        self.settling_time = math.nan  # s from the end of the command to rest
        self.settle_time = math.nan    # s, the trajectory node's (end of the commands to
                                       # in position)

    @property
    def total(self) -> float:
        """Length of the commanded polyline, approach included (m)."""
        return self.tracker.length

    def add_tool_point(self, t: float, point) -> None:
        """Record a tool point (m, {w}) received at ``t`` (s, monotonic)."""
        station, _ = self.tracker.update(point)
        self.times.append(t)
        self.points.append((float(point[0]), float(point[1])))
        self.stations.append(station)

    def add_lambda(self, lambda1: float, lambda2: float) -> None:
        """Record the IK node's lambda pair (finite pairs only)."""
        if math.isfinite(lambda1) and math.isfinite(lambda2):
            self.lambdas.append((max(lambda1, lambda2), min(lambda1, lambda2)))

    def add_trajectory_status(self, values: dict) -> None:
        """Record a trajectory_status (its :func:`status_values`)."""
        self.state = values.get(TrajectoryKey.STATE, self.state)
        # The share of the verdict's duration is the share of the motion.
        # The follower's own progress is not: it is the share of what it has
        # received, one window of it.  A motion timed ahead as it runs has
        # no duration in its verdict, and no share is shown (the distance is).
        path_time = values.get(TrajectoryKey.PATH_TIME)
        if _is_number(path_time) and self.planned_duration > 0.0:
            self.progress = min(float(path_time) / self.planned_duration, 1.0)
        # following_error_max is the trajectory node's running maximum since
        # this trajectory started: it holds the peaks between two messages.
        for key in (TrajectoryKey.FOLLOWING_ERROR, TrajectoryKey.FOLLOWING_ERROR_MAX):
            following = values.get(key)
            if _is_number(following) and math.isfinite(following):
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


@dataclasses.dataclass(frozen=True)
class RunSummary:
    """The run's figures (m, s, m/s); NaN where nothing was measured.

    The JSON result's ``summary`` holds these fields by name.
    """

    time: float                  # s from the first 'moving' to the end
    path_length: float           # m, the file's path
    approach_length: float       # m, from the tool position to the first point
    distance_done: float         # m along the commanded polyline, approach included
    contour_error_max: float     # m, measured tool point to the commanded polyline
    contour_error_rms: float     # m, over the tool_state samples
    following_error_max: float   # m, the trajectory node's
    lambda_min: float            # met, lowest lambda2
    lambda_max: float            # met, highest lambda1
    lambda_min_planned: float    # the guard's verdict
    lambda_max_planned: float
    feed_rate: float             # m/s, the verdict's
    feed_limited: Optional[bool]  # the joint limits lowered the feed
    planned_duration: float      # s, the verdict's
    final_position_error: float  # m, last measured point to the last path point
    at_rest: Optional[bool]      # the final position was read at rest
    settling_time: float         # s, end of the command to rest (settle_time if reported)
    settle_time: float           # s, trajectory_status settle_time: end to in position
    samples: int                 # tool_state points recorded


def summarise(record: RunRecord, path: ToolPath, verdict: Optional[dict] = None) -> RunSummary:
    """The run summary from the record, the path and the guard's verdict values.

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
    return RunSummary(
        time=elapsed,
        path_length=path.length,
        approach_length=record.total - path.length,
        # How far along the commanded polyline (approach included) the tool
        # was tracked: record.total when it ran the whole path.
        distance_done=record.tracker.station,
        contour_error_max=contour_max,
        contour_error_rms=contour_rms,
        following_error_max=max(record.following) if record.following else math.nan,
        lambda_min=float(lambdas[:, 1].min()) if len(lambdas) else math.nan,
        lambda_max=float(lambdas[:, 0].max()) if len(lambdas) else math.nan,
        lambda_min_planned=verdict.get(GuardKey.LAMBDA_MIN_SEEN, math.nan),
        lambda_max_planned=verdict.get(GuardKey.LAMBDA_MAX_SEEN, math.nan),
        feed_rate=verdict.get(GuardKey.FEED_RATE, math.nan),
        feed_limited=verdict.get(GuardKey.FEED_LIMITED),
        planned_duration=verdict.get(GuardKey.DURATION, math.nan),
        final_position_error=final_error,
        at_rest=record.at_rest,
        settling_time=record.settling_time,
        settle_time=record.settle_time,
        samples=len(points),
    )


def _length(value: float) -> str:
    return 'n/a' if not math.isfinite(value) else f'{value:.6f} m'


def _small_length(value: float) -> str:
    if not math.isfinite(value):
        return 'n/a'
    return f'{value * 1e6:.1f} um' if value < 1e-3 else f'{value * 1e3:.3f} mm'


def _number(value, fmt: str = '.3f') -> str:
    return 'n/a' if not _is_number(value) or not math.isfinite(value) else format(value, fmt)


def format_summary(summary: RunSummary) -> str:
    """The summary as the lines pkm-send prints."""
    s, um, num = summary, _small_length, _number
    if s.at_rest and _is_number(s.settle_time) and math.isfinite(s.settle_time):
        # The trajectory node's in_position: within its window, not yet at rest.
        rest = f' (in position {num(1e3 * s.settle_time, ".0f")} ms after the command ended)'
    elif s.at_rest:
        rest = f' (at rest {num(1e3 * s.settling_time, ".0f")} ms after the command ended)'
    else:
        rest = ' (not at rest)' if s.at_rest is False else ''
    lines = [
        f'time            {num(s.time, ".2f")} s (planned {num(s.planned_duration, ".2f")} s)',
        f'path length     {_length(s.path_length)}'
        + (f' (+ {s.approach_length:.6f} m approach)' if s.approach_length > 1e-9 else ''),
        f'feed            {num(s.feed_rate, ".4f")} m/s'
        + (' (limited by the joint limits)' if s.feed_limited else ''),
        f'contour error   max {um(s.contour_error_max)}, RMS {um(s.contour_error_rms)} '
        f'({s.samples} samples)',
        f'following error max {um(s.following_error_max)}',
        f'lambda met      [{num(s.lambda_min)}, {num(s.lambda_max)}] '
        f'(planned [{num(s.lambda_min_planned)}, {num(s.lambda_max_planned)}])',
        f'final position  {um(s.final_position_error)} from the last point' + rest,
    ]
    return '\n'.join(lines)


def json_safe(value):
    """``value`` with NaN and infinities as None and numpy scalars as Python's."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_safe(v) for v in value]
    if isinstance(value, np.generic):
        return value.item()
    return value


@dataclasses.dataclass
class RunReport:
    """What pkm-send reports at the end (the JSON result with ``--json``).

    :param file: The tool-path file as given.
    :param feed_rate_set: The feed set on the IK node (m/s), or None.
    :param verdict: The guard's verdict on the path (its status values), or None.
    :param summary: The run's figures once the motion was followed, or None.
    :param failure: Why the run ended early, or None when the path ran to its end.
    """

    file: str
    feed_rate_set: Optional[float] = None
    verdict: Optional[dict] = None
    summary: Optional[RunSummary] = None
    failure: Optional[Failure] = None

    @property
    def exit_code(self) -> ExitCode:
        """The status pkm-send exits with."""
        return self.failure.exit_code if self.failure is not None else ExitCode.DONE

    def document(self) -> dict:
        """The JSON result: file, result, exit_code, and what is known of the rest."""
        document = {'file': self.file}
        if self.feed_rate_set is not None:
            document['feed_rate_set'] = self.feed_rate_set
        if self.verdict is not None:
            document['verdict'] = self.verdict
        if self.summary is not None:
            document['summary'] = dataclasses.asdict(self.summary)
        if self.failure is not None:
            document.update(self.failure.fields())
        code = self.exit_code
        document.update(result=code.result, exit_code=int(code))
        return json_safe(document)


def write_plot(filename: str, record: RunRecord, path: ToolPath) -> None:
    """Commanded vs executed path, and contour error along the path, to a PNG."""
    # matplotlib is an optional extra (pip install .[plot]), needed only for
    # --plot, which the command line checks before anything runs.  A bare
    # Figure renders with Agg: no pyplot, no backend to choose, no global state.
    from matplotlib.figure import Figure

    points = np.asarray(record.points, dtype=float).reshape(-1, 2)
    figure = Figure(figsize=(12, 5.5))
    ax_path, ax_error = figure.subplots(1, 2)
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
