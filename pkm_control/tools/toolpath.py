"""Tool-path readers: a CSV of x, y points and a G-code subset, to one polyline.

No ROS import.  Both readers return a :class:`ToolPath`: the vertices of a
polyline in the workpiece frame {w} (metres), the source line of every
vertex, and per segment the programmed feed (m/s) and whether it is a rapid.

Units
-----
* CSV: x, y in metres, workpiece frame, as everywhere in pkm_control.
* G-code: lengths (X, Y, I, J, R) in the program's unit, millimetres by
  default (G21) or inches after G20 (1 in = 0.0254 m); F in program units
  per minute (G94 feed per minute), so F600 in G21 is 600 mm/min =
  0.01 m/s.  F is converted to m/s when it is read: a later G20/G21 does not
  re-scale a feed already programmed (program F after the unit, as usual).

G-code subset
-------------
``G0 G1`` (linear: rapid and feed), ``G2 G3`` (clockwise and
counter-clockwise arcs seen from +z, in the XY plane of {w}) with the centre
as ``I J`` (incremental from the arc start, in every distance mode) or as
``R`` (R > 0: the arc of at most 180 degrees, R < 0: the longer one; a full
circle needs I/J), ``F`` feed, ``G20 G21`` units, ``G90 G91`` absolute and
incremental distance mode, ``N`` line numbers (ignored), comments in
parentheses and after ``;``, and ``%`` delimiter lines.  G0-G3, G20/G21 and
G90/G91 are modal; a line with X or Y and no motion word repeats the motion
mode.  Anything else (Z, M, S, T, G17, G91.1, parameters ``#``, block
delete ``/``) is refused with its line number and the word: this reader
never guesses what a word means.

Words on one line take effect in this order: units, distance mode, feed,
motion (the RS274/NGC order for this subset).

Start point: the program's first motion starts from wherever the tool is,
which the file cannot know.  Unless ``start`` is given, the polyline's
first vertex is the end of the first motion (the sender's IK node makes the
approach move from the current tool position), so that motion must give
both X and Y in G90 and must not be an arc.

Arcs are replaced by chords whose vertices lie on the arc (both ends
exact), at most ``chord_tolerance`` (m) from the true circle; an I/J arc
whose end radius differs from its start radius (within
:data:`ARC_RADIUS_TOLERANCE` and :data:`ARC_RADIUS_TOLERANCE_RELATIVE`,
both exceeded is an error) is interpolated as a spiral that meets both ends.
Zero-length moves add no vertex.
"""

from __future__ import annotations

import dataclasses
import math
import os
import re
from typing import NamedTuple, Optional

import numpy as np

from pkm_control.outcome import CodeEnum, CommonCode
from pkm_control.program.arcs import (ARC_RADIUS_TOLERANCE, ARC_RADIUS_TOLERANCE_RELATIVE,
                                      SAME_POINT, arc_vertices, r_centre, radius_mismatch)
from pkm_control.program.codes import ProgramCode, ProgramError

__all__ = [
    'ToolPathCode', 'ToolPathError', 'ToolPath', 'FeedChoice', 'MILLIMETRE', 'INCH',
    'DEFAULT_CHORD_TOLERANCE', 'ARC_RADIUS_TOLERANCE', 'ARC_RADIUS_TOLERANCE_RELATIVE',
    'CSV_EXTENSIONS', 'GCODE_EXTENSIONS', 'parse_csv', 'parse_gcode', 'read_toolpath',
    'path_feed', 'distance_to_polyline', 'PolylineTracker',
]

MILLIMETRE = 1e-3  # m per program unit after G21 (the default)
INCH = 0.0254      # m per program unit after G20

# 10 um: well below what the axes follow, and a 0.1 m radius circle
# still needs only about 220 chords.
DEFAULT_CHORD_TOLERANCE = 1e-5

CSV_EXTENSIONS = ('.csv',)
GCODE_EXTENSIONS = ('.nc', '.ngc', '.gcode', '.gc', '.g', '.tap', '.cnc')

_SAME_POINT = SAME_POINT

_WORD = re.compile(r'([A-Za-z])\s*([+-]?\s*(?:\d+(?:\.\d*)?|\.\d+))')


class ToolPathCode(CodeEnum):
    """Why a tool-path file cannot be read; a NaN or infinite coordinate is ``NON_FINITE``.

    ``NON_FINITE`` is :class:`pkm_control.outcome.CommonCode`'s, shared by every layer;
    the G-code refusals are :class:`pkm_control.program.ProgramCode`'s, shared with
    the interpreter.
    """

    FILE_ERROR = 'FILE_ERROR', 'the file cannot be read (missing, no permission, not UTF-8)'
    UNKNOWN_FORMAT = 'UNKNOWN_FORMAT', ('neither CSV nor G-code: the extension or the '
                                        'format named is not one of them')
    EMPTY = 'EMPTY', 'the file holds no point (CSV) or no motion (G-code)'
    BAD_ROW = 'BAD_ROW', 'a CSV row does not have exactly two fields x, y'
    BAD_NUMBER = 'BAD_NUMBER', 'a CSV field is not a number'


class ToolPathError(ProgramError):
    """A tool-path file cannot be read: ``file:line: reason [word]`` (see ProgramError).

    :param code: A :class:`ToolPathCode`, a :class:`ProgramCode` or ``CommonCode.NON_FINITE``.
    """


@dataclasses.dataclass(frozen=True)
class ToolPath:
    """A polyline tool path in the workpiece frame and where it came from.

    :param points: Vertices (N, 2), or (N, 3) with z, workpiece frame {w} (m), N >= 1.
    :param lines: (N,) 1-based source line of each vertex: the line whose
        motion ends there (0 for a ``start`` given by the caller).
    :param feeds: (N - 1,) programmed feed of each segment (m/s); NaN for
        rapids and for moves before any F (and for every CSV segment).
    :param rapid: (N - 1,) True where the segment is a G0 rapid.
    :param source: File name, for messages.
    """

    points: np.ndarray
    lines: np.ndarray
    feeds: np.ndarray
    rapid: np.ndarray
    source: str = '<string>'

    def __len__(self) -> int:
        return len(self.points)

    @property
    def segment_lengths(self) -> np.ndarray:
        """(N - 1,) length of each segment (m)."""
        return np.linalg.norm(np.diff(self.points, axis=0), axis=1) if len(self.points) > 1 \
            else np.zeros(0)

    @property
    def stations(self) -> np.ndarray:
        """(N,) distance along the path from the first vertex to each vertex (m)."""
        return np.concatenate([[0.0], np.cumsum(self.segment_lengths)])

    @property
    def length(self) -> float:
        """Total length (m), rapids included."""
        return float(self.segment_lengths.sum())

    def line_of_pose(self, index: int) -> int:
        """Source line of vertex ``index`` (the guard's ``segment`` is one).

        The guard reports the index of the pose that ends the offending
        segment; index 0 is the approach to the first pose, whose line is
        the first motion's.
        """
        if not 0 <= index < len(self.lines):
            raise IndexError(f'pose index {index} outside [0, {len(self.lines) - 1}]')
        return int(self.lines[index])


class FeedChoice(NamedTuple):
    """The single feed to send for a whole path (see :func:`path_feed`)."""

    feed_rate: Optional[float]  # m/s, None when the file programs no cutting feed
    feeds: tuple                # distinct programmed cutting feeds (m/s), ascending
    warning: str                # '' or why the choice may not be what the file says


def _build(points, lines, feeds, rapid, source) -> ToolPath:
    path = ToolPath(np.asarray(points, dtype=float).reshape(-1, 2),
                    np.asarray(lines, dtype=int), np.asarray(feeds, dtype=float),
                    np.asarray(rapid, dtype=bool), source)
    for array in (path.points, path.lines, path.feeds, path.rapid):
        array.flags.writeable = False
    return path


# --------------------------------------------------------------------- CSV

def parse_csv(text: str, source: str = '<string>') -> ToolPath:
    """Read a CSV of ``x, y`` rows (m, workpiece frame) into a :class:`ToolPath`.

    One point per row, comma separated.  Blank lines and ``#`` comments
    (whole line or trailing) are skipped; the first row may be a header
    (any row whose fields are not numbers, before the first point).
    Consecutive duplicate points are dropped.

    :raises ToolPathError: BAD_ROW (not two fields), BAD_NUMBER,
        NON_FINITE, EMPTY; with the line number and the field.
    """
    points, lines = [], []
    header_allowed = True
    for number, raw in enumerate(text.splitlines(), start=1):
        line = raw.split('#', 1)[0].strip()
        if not line:
            continue
        fields = [f.strip() for f in line.split(',')]
        values = []
        for field in fields:
            try:
                values.append(float(field))
            except ValueError:
                values.append(None)
        if header_allowed and all(v is None for v in values):
            header_allowed = False
            continue
        header_allowed = False
        if len(fields) != 2:
            raise ToolPathError(ToolPathCode.BAD_ROW,
                                f'expected 2 fields x,y (m), got {len(fields)}', number, line,
                                source)
        for field, value in zip(fields, values):
            if value is None:
                raise ToolPathError(ToolPathCode.BAD_NUMBER, 'not a number', number, field, source)
            if not math.isfinite(value):
                raise ToolPathError(CommonCode.NON_FINITE, 'coordinate must be finite', number,
                                    field, source)
        if points and math.hypot(values[0] - points[-1][0],
                                 values[1] - points[-1][1]) <= _SAME_POINT:
            continue
        points.append(values)
        lines.append(number)
    if not points:
        raise ToolPathError(ToolPathCode.EMPTY, 'no points in the file', None, None, source)
    n = len(points)
    return _build(points, lines, np.full(n - 1, np.nan), np.zeros(n - 1, bool), source)


# ------------------------------------------------------------------ G-code

_MOTION = {0, 1, 2, 3}
_UNITS = {20: INCH, 21: MILLIMETRE}
_DISTANCE = {90: False, 91: True}  # True: incremental
_LETTERS = set('GXYIJRFN')
_WHY_NOT = {
    'Z': 'Z is not an axis of this two-axis machine',
    'A': 'rotary axes are not supported', 'B': 'rotary axes are not supported',
    'C': 'rotary axes are not supported',
    'M': 'M codes (spindle, coolant, program end) are not supported',
    'S': 'spindle speed is not supported', 'T': 'tool changes are not supported',
    'K': 'K (arc centre along z) is not supported: arcs are in the XY plane',
    'P': 'P words (dwell, repeats) are not supported',
}


def _strip_comments(raw: str, number: int, source: str) -> str:
    """The line without ``( ... )`` and ``; ...`` comments."""
    out = []
    depth_start = None
    for pos, char in enumerate(raw):
        if depth_start is not None:
            if char == ')':
                depth_start = None
            elif char == '(':
                raise ToolPathError(ProgramCode.BAD_COMMENT, 'nested "(" inside a comment',
                                    number, raw[depth_start:].strip(), source)
            continue
        if char == ';':
            break
        if char == '(':
            depth_start = pos
            out.append(' ')  # a comment separates words
            continue
        if char == ')':
            raise ToolPathError(ProgramCode.BAD_COMMENT, '")" without "("', number,
                                raw.strip(), source)
        out.append(char)
    if depth_start is not None:
        raise ToolPathError(ProgramCode.BAD_COMMENT, 'comment not closed with ")"', number,
                            raw[depth_start:].strip(), source)
    return ''.join(out)


def _words(line: str, number: int, source: str):
    """[(letter, value, text)] of one comment-free line; refuses what is not a word."""
    words = []
    pos = 0
    while pos < len(line):
        if line[pos].isspace():
            pos += 1
            continue
        match = _WORD.match(line, pos)
        if match is None:
            end = pos + 1
            while end < len(line) and not line[end].isspace() and not line[end].isalpha():
                end += 1
            text = line[pos:end]
            if line[pos].isalpha():
                raise ToolPathError(ProgramCode.BAD_WORD, 'letter without a number', number, text,
                                    source)
            raise ToolPathError(ProgramCode.UNSUPPORTED_WORD,
                                'not a G-code word of the supported subset', number, text,
                                source)
        letter = match.group(1).upper()
        text = match.group(0).replace(' ', '')
        if letter not in _LETTERS:
            raise ToolPathError(ProgramCode.UNSUPPORTED_WORD,
                                _WHY_NOT.get(letter, f'{letter} words are not supported'),
                                number, text, source)
        words.append((letter, float(match.group(2).replace(' ', '')), text))
        pos = match.end()
    return words


class _GcodeState:
    """Modal state of the interpreter."""

    def __init__(self, start, default_unit):
        self.unit = default_unit
        self.incremental = False
        self.motion = None
        self.feed = math.nan  # m/s
        self.position = (np.array(start, dtype=float) if start is not None
                         else np.array([math.nan, math.nan]))


def parse_gcode(text: str, source: str = '<string>',
                chord_tolerance: float = DEFAULT_CHORD_TOLERANCE, start=None,
                default_unit: float = MILLIMETRE) -> ToolPath:
    """Interpret the supported G-code subset (module docstring) into a :class:`ToolPath`.

    :param text: The program.
    :param source: File name for messages.
    :param chord_tolerance: Largest distance (m) of an arc's chords from the
        true arc, > 0.
    :param start: Optional (x, y) tool position (m, {w}) before the first
        motion; it becomes vertex 0 with line 0.  Without it the first
        motion's end is vertex 0.
    :param default_unit: Metres per program unit before any G20/G21
        (:data:`MILLIMETRE` by default).
    :raises ToolPathError: with the line number and the word.
    """
    if not (chord_tolerance > 0.0 and math.isfinite(chord_tolerance)):
        raise ValueError(f'chord_tolerance must be > 0 m, got {chord_tolerance!r}')
    state = _GcodeState(start, default_unit)
    points, lines, feeds, rapid = [], [], [], []
    if start is not None:
        if not np.isfinite(state.position).all():
            raise ValueError(f'start must be two finite coordinates, got {start!r}')
        points.append(state.position.copy())
        lines.append(0)
    for number, raw in enumerate(text.splitlines(), start=1):
        if raw.strip() == '%':
            continue
        words = _words(_strip_comments(raw, number, source), number, source)
        if not words:
            continue
        _execute(state, words, number, source, chord_tolerance, points, lines, feeds, rapid)
    if not points:
        raise ToolPathError(ToolPathCode.EMPTY, 'no motion in the program', None, None, source)
    return _build(points, lines, feeds, rapid, source)


def _execute(state, words, number, source, chord_tolerance, points, lines, feeds, rapid):
    """Apply one line's words to ``state`` and append its vertices."""
    def error(code, reason, word=None):
        return ToolPathError(code, reason, number, word, source)

    groups = {}
    values = {}
    for letter, value, text in words:
        if letter == 'G':
            if value != int(value):
                raise error(ProgramCode.UNSUPPORTED_WORD, 'only G0 G1 G2 G3 G20 G21 G90 G91 are '
                            'supported', text)
            code = int(value)
            group = ('motion' if code in _MOTION else 'units' if code in _UNITS
                     else 'distance' if code in _DISTANCE else None)
            if group is None:
                raise error(ProgramCode.UNSUPPORTED_WORD, 'only G0 G1 G2 G3 G20 G21 G90 G91 are '
                            'supported', text)
            if group in groups:
                raise error(ProgramCode.MODAL_CONFLICT, f'two {group} words on one line',
                            f'{groups[group][1]} {text}')
            groups[group] = (code, text)
        else:
            if letter in values:
                raise error(ProgramCode.DUPLICATE_WORD, f'{letter} given twice on one line', text)
            values[letter] = (value, text)
    values.pop('N', None)

    if 'units' in groups:
        state.unit = _UNITS[groups['units'][0]]
    if 'distance' in groups:
        state.incremental = _DISTANCE[groups['distance'][0]]
    if 'F' in values:
        feed, text = values.pop('F')
        if not feed > 0.0:
            raise error(ProgramCode.BAD_FEED, 'F must be > 0 (units per minute)', text)
        state.feed = feed * state.unit / 60.0
    if 'motion' in groups:
        state.motion = groups['motion'][0]

    arc_words = [values[k][1] for k in ('I', 'J', 'R') if k in values]
    has_xy = 'X' in values or 'Y' in values
    if arc_words and state.motion not in (2, 3):
        raise error(ProgramCode.ARC_WORD_WITHOUT_ARC, 'I, J and R need G2 or G3', arc_words[0])
    if not has_xy and not arc_words:
        return  # a modal-only line
    if state.motion is None:
        raise error(ProgramCode.NO_MOTION_MODE, 'coordinates before any G0, G1, G2 or G3',
                    (values.get('X') or values.get('Y'))[1])

    current = state.position
    target = current.copy()
    for axis, letter in enumerate('XY'):
        if letter in values:
            value = values[letter][0] * state.unit
            target[axis] = current[axis] + value if state.incremental else value
    if not np.isfinite(target).all():
        raise error(ProgramCode.UNKNOWN_START, 'the tool position before this move is not known: '
                    'the first motion must give both X and Y in G90',
                    ' '.join(values[k][1] for k in 'XY' if k in values) or None)
    if not np.isfinite(current).all():
        if state.motion in (2, 3):
            raise error(ProgramCode.UNKNOWN_START, 'an arc cannot be the first motion (its start '
                        'point is not known); move to the start with G0 or G1 first',
                        f'G{state.motion}')
        points.append(target)
        lines.append(number)
        state.position = target
        return

    if state.motion in (0, 1):
        if math.hypot(*(target - current)) > _SAME_POINT:
            points.append(target)
            lines.append(number)
            feeds.append(math.nan if state.motion == 0 else state.feed)
            rapid.append(state.motion == 0)
        state.position = target
        return

    vertices = _arc(current, target, values, state, chord_tolerance, error)
    points.extend(vertices)
    lines.extend([number] * len(vertices))
    feeds.extend([state.feed] * len(vertices))
    rapid.extend([False] * len(vertices))
    state.position = target


def _arc(start, end, values, state, chord_tolerance, error):
    """Vertices after ``start`` of a G2/G3 arc to ``end``, the last one exactly ``end``."""
    clockwise = state.motion == 2
    chord = end - start
    distance = math.hypot(*chord)
    if 'R' in values:
        if 'I' in values or 'J' in values:
            raise error(ProgramCode.ARC_FORMAT, 'give either R or I/J, not both', values['R'][1])
        radius_word = values['R']
        radius = abs(radius_word[0]) * state.unit
        if distance <= _SAME_POINT:
            raise error(ProgramCode.ARC_FORMAT, 'R cannot describe a full circle: use I and J',
                        radius_word[1])
        if radius <= 0.0:
            raise error(ProgramCode.ARC_RADIUS, 'R must not be 0', radius_word[1])
        centre, half = r_centre(start, end, radius_word[0] * state.unit, clockwise)
        if centre is None:
            raise error(ProgramCode.ARC_RADIUS, 'R is smaller than half the distance to '
                        f'the end point ({half / state.unit:.6g} program units)',
                        radius_word[1])
    else:
        centre = start + np.array([values.get('I', (0.0,))[0],
                                   values.get('J', (0.0,))[0]]) * state.unit
    r_start = math.hypot(*(start - centre))
    r_end = math.hypot(*(end - centre))
    if r_start <= _SAME_POINT:
        raise error(ProgramCode.ARC_RADIUS, 'arc centre is at its start point (radius 0)',
                    ' '.join(values[k][1] for k in ('I', 'J') if k in values) or None)
    if radius_mismatch(r_start, r_end):
        raise error(ProgramCode.ARC_RADIUS, f'radius to the end point ({r_end / state.unit:.6g}) '
                    f'differs from radius to the start point ({r_start / state.unit:.6g})',
                    ' '.join(values[k][1] for k in ('I', 'J') if k in values))
    xy, _ = arc_vertices(start, end, centre, clockwise, chord_tolerance)
    return list(xy[:-1]) + [end.copy()]


# ------------------------------------------------------------- file, feed

def read_toolpath(path: str, fmt: Optional[str] = None,
                  chord_tolerance: float = DEFAULT_CHORD_TOLERANCE) -> ToolPath:
    """Read a tool-path file: CSV or G-code by ``fmt`` or by extension.

    :param path: File name.
    :param fmt: 'csv', 'gcode', or None to go by the extension
        (:data:`CSV_EXTENSIONS`, :data:`GCODE_EXTENSIONS`).
    :param chord_tolerance: Arc chord tolerance (m) for G-code.
    :raises ToolPathError: FILE_ERROR, UNKNOWN_FORMAT, or a reader's error.
    """
    if fmt is None:
        extension = os.path.splitext(path)[1].lower()
        if extension in CSV_EXTENSIONS:
            fmt = 'csv'
        elif extension in GCODE_EXTENSIONS:
            fmt = 'gcode'
        else:
            raise ToolPathError(
                ToolPathCode.UNKNOWN_FORMAT,
                f'cannot tell the format from the extension {extension!r}: '
                f'use {", ".join(CSV_EXTENSIONS)} for CSV, {", ".join(GCODE_EXTENSIONS)} '
                'for G-code, or name the format', None, None, path)
    if fmt not in ('csv', 'gcode'):
        raise ToolPathError(ToolPathCode.UNKNOWN_FORMAT,
                            f'format must be csv or gcode, got {fmt!r}', None, None, path)
    try:
        with open(path, encoding='utf-8') as handle:
            text = handle.read()
    except (OSError, UnicodeDecodeError) as exc:
        raise ToolPathError(ToolPathCode.FILE_ERROR, f'cannot read the file: {exc}', None, None,
                            path) from None
    if fmt == 'csv':
        return parse_csv(text, path)
    return parse_gcode(text, path, chord_tolerance)


def path_feed(path: ToolPath, relative_tolerance: float = 1e-9) -> FeedChoice:
    """The one feed (m/s) to use for a whole path: its lowest programmed cutting feed.

    The IK node applies a single ``feed_rate`` to a path, so a program with
    several feeds runs everywhere at its slowest one (never faster than
    programmed); the warning says so.  Rapids (G0) run at that feed too.

    :return: A :class:`FeedChoice`; ``feed_rate`` is None when no cutting
        segment has a programmed feed.
    """
    cutting = path.feeds[~path.rapid]
    programmed = cutting[np.isfinite(cutting)]
    distinct = []
    for value in np.sort(programmed):
        if not distinct or value > distinct[-1] * (1.0 + relative_tolerance):
            distinct.append(float(value))
    if not distinct:
        return FeedChoice(None, (), '')
    notes = []
    if len(distinct) > 1:
        notes.append(f'the program uses {len(distinct)} feeds from {distinct[0]:.6g} to '
                     f'{distinct[-1]:.6g} m/s; one feed applies to the whole path, so it '
                     f'runs at the lowest, {distinct[0]:.6g} m/s')
    if len(programmed) < len(cutting):
        notes.append('some cutting moves come before the first F; they run at '
                     f'{distinct[0]:.6g} m/s too')
    if path.rapid.any():
        notes.append(f'rapids (G0) run at {distinct[0]:.6g} m/s')
    return FeedChoice(distinct[0], tuple(distinct), '; '.join(notes))


# --------------------------------------------------------- contour error

def distance_to_polyline(points, polyline, chunk: int = 4096):
    """Distance from each point to a polyline, and where along it the nearest point is.

    :param points: (M, 2) query points (m).
    :param polyline: (N, 2) vertices (m), N >= 1.
    :return: (distance, station): (M,) distance to the nearest point of the
        polyline (m) and that point's distance along the polyline from
        vertex 0 (m).
    """
    query = np.atleast_2d(np.asarray(points, dtype=float))
    vertices = np.atleast_2d(np.asarray(polyline, dtype=float))
    if len(vertices) == 1:
        return np.hypot(*(query - vertices[0]).T), np.zeros(len(query))
    a = vertices[:-1]
    ab = np.diff(vertices, axis=0)
    length_sq = (ab * ab).sum(axis=1)
    stations = np.concatenate([[0.0], np.cumsum(np.sqrt(length_sq))])
    safe = np.where(length_sq > 0.0, length_sq, 1.0)
    distance = np.empty(len(query))
    station = np.empty(len(query))
    rows = max(1, chunk // len(a))
    for begin in range(0, len(query), rows):
        q = query[begin:begin + rows, None, :]
        t = np.clip((((q - a) * ab).sum(axis=2)) / safe, 0.0, 1.0)
        t[:, length_sq == 0.0] = 0.0
        d = np.hypot(*(q - (a + t[..., None] * ab)).transpose(2, 0, 1))
        best = d.argmin(axis=1)
        rows_idx = np.arange(len(best))
        distance[begin:begin + rows] = d[rows_idx, best]
        station[begin:begin + rows] = (stations[best]
                                       + t[rows_idx, best] * np.sqrt(length_sq[best]))
    return distance, station


class PolylineTracker:
    """Follows a moving point along a polyline without jumping to a later pass.

    A pocket passes close to itself, so the globally nearest segment can lie
    far ahead; the tracker only looks at the path from its current station
    to ``window`` (m) further on, and never goes back.  Searching from the
    current station, not from the start of the current segment, is what
    lets it follow a path that doubles back on itself (a last pass retraced
    in the other direction): the segment already run lies behind it.

    :param polyline: (N, 2) vertices (m).
    :param window: Path length (m) searched ahead of the current station.
    """

    def __init__(self, polyline, window: float = 0.05):
        self.vertices = np.atleast_2d(np.asarray(polyline, dtype=float))
        lengths = np.hypot(*np.diff(self.vertices, axis=0).T) if len(self.vertices) > 1 \
            else np.zeros(0)
        self.stations = np.concatenate([[0.0], np.cumsum(lengths)])
        self.window = window
        self.segment = 0
        self.station = 0.0

    @property
    def length(self) -> float:
        """Length of the polyline (m)."""
        return float(self.stations[-1])

    def update(self, point):
        """Advance to ``point``; return (station, distance) in m.

        The distance is to the path ahead of the current station (not
        behind it): to the nearest point of the polyline when the point is
        on or ahead of its station.
        """
        if len(self.vertices) == 1:
            return 0.0, float(math.hypot(*(np.asarray(point) - self.vertices[0])))
        # Segments that start within the window ahead of the current
        # station, and always the next one, so that the end of a segment
        # is never a dead end.
        beyond = int(np.searchsorted(self.stations, self.station + self.window, side='right'))
        last = min(max(beyond + 1, self.segment + 3), len(self.vertices))
        part = self.vertices[self.segment:last].copy()
        start, end = self.stations[self.segment], self.stations[self.segment + 1]
        if end > start:
            fraction = (self.station - start) / (end - start)
            part[0] = part[0] + fraction * (part[1] - part[0])
        # The search starts at the current station, so it never goes back.
        distance, station = distance_to_polyline([point], part)
        self.station += float(station[0])
        self.segment = min(int(np.searchsorted(self.stations, self.station, side='right')) - 1,
                           len(self.vertices) - 2)
        return self.station, float(distance[0])
