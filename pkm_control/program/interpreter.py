"""The G-code interpreter: program text -> :class:`Program` (no ROS).

Words on one line take effect in the RS274/NGC order: F, S, T, M6, M3-M5,
M7-M9, G4, G17, G20/G21, G40, G43/G49, G54-G59, G61/G64, G90/G91,
G90.1/G91.1, G94, then the motion (G0-G3, or G53 with G0/G1), then M0 M1
M2 M30.  See README, "Part programs", for the supported words and what
each refusal means.

Plain lines (``G0``/``G1`` with ``X Y Z F N``, see :mod:`.lexer`) run in
vectorised chunks that compute exactly what the per-line interpreter
computes (the same operations in the same order); anything unusual in a
chunk (a motion mode other than G0/G1, a G1 before any F, an incremental
move from an unknown axis) sends it through the per-line interpreter,
which raises the refusal with its line and word.
"""

from __future__ import annotations

import math
from typing import Mapping, Optional

import numpy as np

from pkm_control.program.arcs import (SAME_POINT, arc_vertices, r_centre, radius_mismatch)
from pkm_control.program.codes import ProgramCode, ProgramError
from pkm_control.program.lexer import EMPTY, LEX_ERRORS, PLAIN, SLASH, Lexed, lex
from pkm_control.program.model import EventKind, ModalState, Program

__all__ = ['MILLIMETRE', 'INCH', 'DEFAULT_CHORD_TOLERANCE', 'interpret']

MILLIMETRE = 1e-3  # m per program unit after G21 (the default)
INCH = 0.0254      # m per program unit after G20
# 10 um: well below what the axes follow; a 0.1 m radius circle needs ~220 chords.
DEFAULT_CHORD_TOLERANCE = 1e-5
# Lines per vectorised chunk: bounds the temporaries of a long run of plain lines.
_CHUNK = 1 << 16

_C = ProgramCode
_REFUSED_G = {
    18: (_C.PLANE, 'only the XY plane (G17) is supported'),
    19: (_C.PLANE, 'only the XY plane (G17) is supported'),
    41: (_C.CUTTER_COMPENSATION, 'cutter compensation is not supported'),
    42: (_C.CUTTER_COMPENSATION, 'cutter compensation is not supported'),
    93: (_C.FEED_MODE, 'inverse time feed is not supported'),
    95: (_C.FEED_MODE, 'feed per revolution is not supported'),
    92: (_C.COORDINATE_SETTING, 'G92 offsets are not supported'),
    10: (_C.COORDINATE_SETTING, 'G10 from the program is not supported'),
    28: (_C.REFERENCE_RETURN, 'G28 is not supported: retract with G53 G0 Z'),
    30: (_C.REFERENCE_RETURN, 'G30 is not supported: retract with G53 G0 Z'),
    98: (_C.CANNED_CYCLE, 'canned cycles are not supported'),
    99: (_C.CANNED_CYCLE, 'canned cycles are not supported'),
}
_REFUSED_G.update({code: (_C.CANNED_CYCLE, 'canned cycles are not supported')
                   for code in range(81, 90)})
# G code (x10, so that G90.1 is 901) -> modal group.
_GROUP = {0: 'motion', 10: 'motion', 20: 'motion', 30: 'motion', 800: 'motion',
          170: 'plane', 200: 'units', 210: 'units', 400: 'cutter', 430: 'length',
          490: 'length', 540: 'offset', 550: 'offset', 560: 'offset', 570: 'offset',
          580: 'offset', 590: 'offset', 610: 'path', 640: 'path', 900: 'distance',
          910: 'distance', 901: 'arc_distance', 911: 'arc_distance', 940: 'feed_mode',
          40: 'non_modal', 530: 'non_modal'}
_M_GROUP = {0: 'stop', 1: 'stop', 2: 'stop', 30: 'stop', 6: 'tool', 3: 'spindle',
            4: 'spindle', 5: 'spindle', 7: 'coolant', 8: 'coolant', 9: 'coolant'}
_LETTERS = set('GMXYZFSTHPNIJKRO')
_WHY_NOT = {
    'A': 'rotary axes are not supported', 'B': 'rotary axes are not supported',
    'C': 'rotary axes are not supported',
    'U': 'U V W axes are not supported', 'V': 'U V W axes are not supported',
    'W': 'U V W axes are not supported',
    'D': 'D (cutter compensation diameter) is not supported',
    'Q': 'Q words (G64 Q, peck depth) are not supported',
    'L': 'L words (G10, repeats) are not supported',
    'E': 'E words are not supported',
}


class _State:
    """Modal state of the interpreter (lengths in m)."""

    def __init__(self, start, work_offsets, tool_lengths, unit):
        self.unit = unit
        self.incremental = False
        self.arc_incremental = True
        self.motion = None
        self.feed = math.nan
        self.work_offsets = work_offsets
        self.tool_lengths = tool_lengths
        self.work_offset = 54
        self.tool = 0
        self.tool_selected = None
        self.tool_length = 0.0
        self.spindle_direction = 0
        self.speed = 0.0
        self.coolant = 0
        self.blend = math.nan
        self.position = np.array(start, dtype=float) if start is not None \
            else np.full(3, math.nan)
        self._update_offset()

    def _update_offset(self):
        base = np.asarray(self.work_offsets.get(self.work_offset, (0.0, 0.0, 0.0)), dtype=float)
        # The controlled point carries the tool length on z (G43), as the z joint follows it.
        self.offset = base + np.array([0.0, 0.0, self.tool_length])

    def snapshot(self) -> ModalState:
        return ModalState(self.unit, self.incremental, self.arc_incremental, self.motion,
                          self.feed, self.work_offset, self.tool, self.tool_selected,
                          self.tool_length, self.spindle_direction * self.speed, self.coolant,
                          self.blend, tuple(float(v) for v in self.position))


class _Out:
    """Vertices and events as they are made: Python lists, flushed to array chunks."""

    def __init__(self, state):
        self.chunks = []
        self.p, self.f, self.r, self.n, self.b = [], [], [], [], []
        self.count = 1  # vertices so far (vertex 0: the start)
        self.first = state.position.copy()
        self.events = []

    def vertex(self, point, feed, rapid, line, blend):
        self.p.append(point)
        self.f.append(feed)
        self.r.append(rapid)
        self.n.append(line)
        self.b.append(blend)
        self.count += 1

    def flush(self):
        if self.p:
            self.chunks.append((np.array(self.p, dtype=float).reshape(-1, 3),
                                np.array(self.f, dtype=float), np.array(self.r, dtype=bool),
                                np.array(self.n, dtype=np.int32), np.array(self.b, dtype=float)))
            self.p, self.f, self.r, self.n, self.b = [], [], [], [], []

    def chunk(self, points, feed, rapid, line, blend):
        self.flush()
        self.chunks.append((points, feed, rapid, line, blend))
        self.count += len(points)

    def event(self, kind, value, line):
        self.events.append((self.count - 1, int(kind), float(value), line))


def _moved(a, b) -> np.ndarray:
    """Whether b differs from a by more than SAME_POINT (NaN against NaN: the same)."""
    d = np.abs(b - a)
    # A coordinate set for the first time (NaN before) is a move.
    d = np.where(np.isnan(a) & np.isnan(b), 0.0, np.where(np.isnan(d), np.inf, d))
    return np.max(d, axis=-1) > SAME_POINT


def _moved_point(a, b) -> bool:
    """:func:`_moved` of one point, in plain Python (the per-line interpreter's)."""
    for x, y in zip(a.tolist(), b.tolist()):
        if x != x or y != y:  # NaN
            if (x != x) != (y != y):
                return True
        elif abs(y - x) > SAME_POINT:
            return True
    return False


def interpret(text, source: str = '<string>', *, work_offsets: Optional[Mapping] = None,
              tool_lengths: Optional[Mapping] = None, start_line: int = 1,
              block_delete: bool = False, chord_tolerance: float = DEFAULT_CHORD_TOLERANCE,
              start=None, default_unit: float = MILLIMETRE, vectorised: bool = True) -> Program:
    """Interpret a G-code program into a :class:`Program`.

    :param text: The program (str or bytes).
    :param source: File name for messages.
    :param work_offsets: {54..59: (x, y, z) m} of each work offset in {w};
        unset ones (G54 too) are zero.
    :param tool_lengths: {H: m} tool lengths of G43 H; unset ones are 0.
    :param start_line: Run from this file line (1-based): the lines before
        it set the modal state and the position, motion starts at the
        first motion at or after it, from the end point of the block
        before (points[0]).  Resuming from where a program stopped is the
        same call with that line.
    :param block_delete: The block-delete switch: True skips lines that
        start with ``/``.
    :param chord_tolerance: Largest distance (m) of an arc's chords from the
        true arc, > 0.
    :param start: Optional (x, y, z) of the controlled point before the
        program (m, {w}); NaN (default) for "where the machine is".
    :param default_unit: Metres per program unit before any G20/G21.
    :param vectorised: False runs every line through the per-line
        interpreter (the reference the vectorised chunks must equal).
    :raises ProgramError: with the line number and the word.
    """
    if not (chord_tolerance > 0.0 and math.isfinite(chord_tolerance)):
        raise ValueError(f'chord_tolerance must be > 0 m, got {chord_tolerance!r}')
    if start is not None and np.shape(start) != (3,):
        raise ValueError(f'start must be (x, y, z) in m, got {start!r}')
    offsets = {int(k): tuple(float(v) for v in value) for k, value in (work_offsets or {}).items()}
    for key, value in offsets.items():
        if key not in range(54, 60) or len(value) != 3:
            raise ValueError(f'work_offsets: G{key} must be G54..G59 with (x, y, z) in m')
    lengths = {int(k): float(v) for k, v in (tool_lengths or {}).items()}
    state = _State(start, offsets, lengths, default_unit)
    run = _Runner(lex(text, keep_all=not vectorised), state, source, chord_tolerance,
                  block_delete)
    n_lines = run.lexed.n_lines
    first = max(int(start_line), 1) - 1
    end_line = run.lines(0, min(first, n_lines))
    if end_line is not None:
        raise ProgramError(_C.NO_MOTION, f'the program ends (M2 / M30) at line {end_line + 1}, '
                           f'before the start line {start_line}', end_line + 1, None, source)
    start_state = state.snapshot()
    run.begin(start_state, first)
    end_line = run.lines(first, n_lines)
    return run.finish(start_state, end_line, start_line)


class _Runner:
    """Walks the lines: vectorised chunks of plain lines, the others one by one."""

    def __init__(self, lexed: Lexed, state: _State, source, chord_tolerance, block_delete):
        self.lexed = lexed
        self.state = state
        self.source = source
        self.chord_tolerance = chord_tolerance
        self.block_delete = block_delete
        self.out = _Out(state)
        self.runnable = (lexed.flags & (PLAIN | EMPTY)) != 0

    def begin(self, start_state, first):
        """Output starts here: vertex 0 is the current position, the restored state its events."""
        self.out = _Out(self.state)
        if first > 0:
            number = first + 1
            state = self.state
            if state.tool:
                self.out.event(EventKind.TOOL_CHANGE, state.tool, number)
            if state.spindle_direction:
                self.out.event(EventKind.SPINDLE, state.spindle_direction * state.speed, number)
            if state.coolant:
                self.out.event(EventKind.COOLANT, state.coolant, number)

    def lines(self, a, b):
        """Run lines [a, b) (0-based); the index of an M2 / M30 line, or None."""
        i = a
        runnable = self.runnable
        while i < b:
            if runnable[i]:
                j = i + 1
                limit = min(b, i + _CHUNK)
                while j < limit and runnable[j]:
                    j += 1
                if self.lexed.word_first[i] == self.lexed.word_first[j] and self._chunk(i, j):
                    i = j
                    continue
                for k in range(i, j):
                    self._line(k, self._words(k))
                i = j
                continue
            if self._line(i, self._words(i)):
                return i
            i += 1
        return None

    def _words(self, i):
        lexed = self.lexed
        if lexed.word_first[i] == lexed.word_first[i + 1] and lexed.flags[i] & PLAIN:
            # A plain line kept no words: lex it again alone, keeping them.
            start, end = lexed.line_start[i], lexed.line_start[i + 1]
            return lex(lexed.data[start:end], keep_all=True).words(0)
        return lexed.words(i)

    def error(self, code, reason, line, word=None):
        return ProgramError(code, reason, line + 1, word, self.source)

    # ------------------------------------------------------- plain chunks

    def _chunk(self, a, b) -> bool:
        """Lines [a, b) of plain (or empty) lines at once; False: run them one by one."""
        state = self.state
        lexed = self.lexed
        n = b - a
        m = lexed.motion[a:b]
        c = lexed.cols[a:b]
        index = np.arange(n)
        last = np.where(m >= 0, index, -1)
        np.maximum.accumulate(last, out=last)
        inherited = -1 if state.motion is None else state.motion
        mode = np.where(last >= 0, m[np.maximum(last, 0)], inherited)
        has = ~np.isnan(c[:, :3])
        has_any = has.any(axis=1)
        if (has_any & (mode != 0) & (mode != 1)).any():
            return False
        f = c[:, 3]
        known = ~np.isnan(f)
        last_f = np.where(known, index, -1)
        np.maximum.accumulate(last_f, out=last_f)
        feed = np.where(last_f >= 0, f[np.maximum(last_f, 0)] * state.unit / 60.0, state.feed)
        cutting = has_any & (mode == 1)
        if np.isnan(feed[cutting]).any():
            return False
        pos = np.empty((n, 3))
        for axis in range(3):
            values = c[:, axis] * state.unit
            given = has[:, axis]
            p0 = state.position[axis]
            if state.incremental:
                if math.isnan(p0) and given.any():
                    return False
                pos[:, axis] = np.cumsum(np.concatenate([[p0], np.where(given, values, 0.0)]))[1:]
            else:
                target = values + state.offset[axis]
                last_p = np.where(given, index, -1)
                np.maximum.accumulate(last_p, out=last_p)
                pos[:, axis] = np.where(last_p >= 0, target[np.maximum(last_p, 0)], p0)
        previous = np.empty_like(pos)
        previous[0] = state.position
        previous[1:] = pos[:-1]
        moved = has_any & _moved(previous, pos)
        if n:
            state.position = pos[-1].copy()
            state.feed = float(feed[-1])
            state.motion = None if mode[-1] < 0 else int(mode[-1])
        if moved.any():
            rapid = mode[moved] == 0
            self.out.chunk(pos[moved], np.where(rapid, math.nan, feed[moved]), rapid,
                           (index[moved] + a + 1).astype(np.int32),
                           np.full(int(moved.sum()), state.blend))
        return True

    # ---------------------------------------------------------- one line

    def _line(self, i, words) -> bool:
        """Run one line; True when it ends the program (M2 / M30)."""
        lexed = self.lexed
        if lexed.flags[i] & SLASH and self.block_delete:
            return False
        if not words:
            return False
        state = self.state
        out = self.out
        number = i + 1
        groups, m_groups, values = {}, {}, {}
        for letter, value, text in words:
            if not letter:
                name, reason = LEX_ERRORS[int(value)]
                raise self.error(ProgramCode[name], reason, i, text)
            if letter not in _LETTERS:
                raise self.error(_C.UNSUPPORTED_WORD,
                                 _WHY_NOT.get(letter, f'{letter} words are not supported'),
                                 i, text)
            if letter == 'G':
                code10 = round(value * 10)
                if abs(value * 10 - code10) > 1e-9:
                    raise self.error(_C.UNSUPPORTED_WORD, 'unknown G code', i, text)
                if code10 % 10 == 0 and code10 // 10 in _REFUSED_G:
                    code, reason = _REFUSED_G[code10 // 10]
                    raise self.error(code, reason, i, text)
                group = _GROUP.get(code10)
                if group is None:
                    raise self.error(_C.UNSUPPORTED_WORD, 'unknown or unsupported G code', i,
                                     text)
                if group in groups:
                    raise self.error(_C.MODAL_CONFLICT, f'two G words of the {group} group on '
                                     'one line', i, f'{groups[group][1]} {text}')
                groups[group] = (code10, text)
            elif letter == 'M':
                code = round(value)
                group = _M_GROUP.get(code) if code == value else None
                if group is None:
                    raise self.error(_C.UNSUPPORTED_WORD, 'unknown or unsupported M code', i,
                                     text)
                if group in m_groups and not (group == 'coolant' and
                                              {code, m_groups[group][0]} == {7, 8}):
                    raise self.error(_C.MODAL_CONFLICT, f'two M words of the {group} group '
                                     'on one line', i, f'{m_groups[group][1]} {text}')
                if group == 'coolant' and group in m_groups:
                    code = 78  # M7 and M8 together: mist and flood
                m_groups[group] = (code, text)
            else:
                if letter in values:
                    raise self.error(_C.DUPLICATE_WORD, f'{letter} given twice on one line', i,
                                     text)
                values[letter] = (value, text)
        values.pop('N', None)
        if 'O' in values:
            if len(values) > 1 or groups or m_groups:
                raise self.error(_C.O_WORD, 'a program number O must stand alone on its line',
                                 i, values['O'][1])
            return False
        non_modal = groups.get('non_modal', (None,))[0]

        # F, S, T, M6, spindle, coolant.
        if 'F' in values:
            feed, text = values.pop('F')
            if not feed > 0.0:
                raise self.error(_C.BAD_FEED, 'F must be > 0 (units per minute)', i, text)
            state.feed = feed * state.unit / 60.0
        if 'S' in values:
            speed, text = values.pop('S')
            if speed < 0.0:
                raise self.error(_C.BAD_VALUE, 'S must be >= 0 (rev/min)', i, text)
            state.speed = speed
            if state.spindle_direction and 'spindle' not in m_groups:
                out.event(EventKind.SPINDLE, state.spindle_direction * speed, number)
        if 'T' in values:
            tool, text = values.pop('T')
            if tool < 0 or tool != int(tool):
                raise self.error(_C.BAD_VALUE, 'T must be a whole number >= 0', i, text)
            state.tool_selected = int(tool)
        if 'tool' in m_groups:
            if state.tool_selected is None:
                raise self.error(_C.BAD_VALUE, 'M6 without a tool selected by T', i,
                                 m_groups['tool'][1])
            state.tool = state.tool_selected
            out.event(EventKind.TOOL_CHANGE, state.tool, number)
        if 'spindle' in m_groups:
            state.spindle_direction = {3: 1, 4: -1, 5: 0}[m_groups['spindle'][0]]
            out.event(EventKind.SPINDLE, state.spindle_direction * state.speed, number)
        if 'coolant' in m_groups:
            state.coolant = {7: 1, 8: 2, 78: 3, 9: 0}[m_groups['coolant'][0]]
            out.event(EventKind.COOLANT, state.coolant, number)

        # G4, G17, units, G40, tool length, work offset, path mode, distance modes.
        if non_modal == 40:
            if 'P' not in values:
                raise self.error(_C.BAD_VALUE, 'G4 needs P (seconds)', i, groups['non_modal'][1])
            seconds, text = values.pop('P')
            if seconds < 0.0:
                raise self.error(_C.BAD_VALUE, 'G4 P must be >= 0 s', i, text)
            out.event(EventKind.DWELL, seconds, number)
        if 'units' in groups:
            state.unit = MILLIMETRE if groups['units'][0] == 210 else INCH
        if 'length' in groups:
            if groups['length'][0] == 430:
                if 'H' in values:
                    h, text = values.pop('H')
                    if h < 0 or h != int(h):
                        raise self.error(_C.BAD_VALUE, 'H must be a whole number >= 0', i, text)
                    h = int(h)
                else:
                    h = state.tool
                state.tool_length = state.tool_lengths.get(h, 0.0)
            else:
                state.tool_length = 0.0
            state._update_offset()
        if 'offset' in groups:
            state.work_offset = groups['offset'][0] // 10
            state._update_offset()
        if 'path' in groups:
            if groups['path'][0] == 610:
                state.blend = 0.0
            elif 'P' in values:
                tolerance, text = values.pop('P')
                if tolerance < 0.0:
                    raise self.error(_C.BAD_VALUE, 'G64 P must be >= 0', i, text)
                state.blend = tolerance * state.unit
            else:
                state.blend = math.nan
        if 'distance' in groups:
            state.incremental = groups['distance'][0] == 910
        if 'arc_distance' in groups:
            state.arc_incremental = groups['arc_distance'][0] == 911
        for letter in ('P', 'H'):
            if letter in values:
                raise self.error(_C.UNUSED_WORD, f'{letter} without '
                                 f'{"G4 or G64" if letter == "P" else "G43"}', i,
                                 values[letter][1])

        # Motion.
        if 'motion' in groups:
            code10 = groups['motion'][0]
            state.motion = None if code10 == 800 else code10 // 10
        self._motion(i, values, non_modal == 530, groups)

        # Stops.
        if 'stop' in m_groups:
            code = m_groups['stop'][0]
            if code in (2, 30):
                out.event(EventKind.END, 0.0, number)
                return True
            out.event(EventKind.PAUSE if code == 0 else EventKind.OPTIONAL_PAUSE, 0.0, number)
        return False

    def _motion(self, i, values, machine, groups):
        state = self.state
        if 'K' in values:
            # FreeCAD writes K0 on its G17 arcs: the centre's z offset, unused in G17.
            k, text = values.pop('K')
            if state.motion not in (2, 3):
                raise self.error(_C.ARC_WORD_WITHOUT_ARC, 'K needs G2 or G3', i, text)
            if k != 0.0:
                raise self.error(_C.PLANE, 'K other than 0: arcs are in the XY plane (G17)', i,
                                 text)
        arc_words = [values[k][1] for k in ('I', 'J', 'R') if k in values]
        axes = [values[k][1] for k in 'XYZ' if k in values]
        if arc_words and state.motion not in (2, 3):
            raise self.error(_C.ARC_WORD_WITHOUT_ARC, 'I, J and R need G2 or G3', i,
                             arc_words[0])
        if machine:
            if state.motion not in (0, 1):
                raise self.error(_C.MACHINE_COORDINATES, 'G53 needs G0 or G1', i,
                                 groups['non_modal'][1])
            if state.incremental:
                raise self.error(_C.MACHINE_COORDINATES, 'G53 in G91', i,
                                 groups['non_modal'][1])
        if not axes and not arc_words:
            return
        if state.motion is None:
            raise self.error(_C.NO_MOTION_MODE, 'coordinates before any G0, G1, G2 or G3 '
                             '(or after G80)', i, (axes or arc_words)[0])
        current = state.position
        target = current.copy()
        for axis, letter in enumerate('XYZ'):
            if letter in values:
                value = values[letter][0] * state.unit
                if state.incremental:
                    if math.isnan(current[axis]):
                        raise self.error(_C.UNKNOWN_START, f'incremental {letter} from an '
                                         'unknown position: give it in G90 first', i,
                                         values[letter][1])
                    target[axis] = current[axis] + value
                else:
                    target[axis] = value + (0.0 if machine else state.offset[axis])
        if state.motion == 1 and math.isnan(state.feed):
            raise self.error(_C.NO_FEED, 'a cutting move before any F', i, axes[0])
        if state.motion in (0, 1):
            if _moved_point(current, target):
                rapid = state.motion == 0
                self.out.vertex(target, math.nan if rapid else state.feed, rapid, i + 1,
                                state.blend)
            state.position = target
            return
        if math.isnan(state.feed):
            raise self.error(_C.NO_FEED, 'a cutting move before any F', i, (axes or arc_words)[0])
        self._arc(i, values, current, target)
        state.position = target

    def _arc(self, i, values, start, end):
        state = self.state
        clockwise = state.motion == 2
        word = f'G{state.motion}'
        if np.isnan(start[:2]).any():
            raise self.error(_C.UNKNOWN_START, 'an arc cannot start from an unknown position; '
                             'move to its start with G0 or G1 first', i, word)
        if math.isnan(start[2]) and not math.isnan(end[2]):
            raise self.error(_C.UNKNOWN_START, 'a helix cannot start from an unknown z; '
                             'give Z first', i, values['Z'][1])
        ij = ' '.join(values[k][1] for k in ('I', 'J') if k in values) or None
        distance = math.hypot(end[0] - start[0], end[1] - start[1])
        if 'R' in values:
            if 'I' in values or 'J' in values:
                raise self.error(_C.ARC_FORMAT, 'give either R or I/J, not both', i,
                                 values['R'][1])
            radius, text = values['R']
            if distance <= SAME_POINT:
                raise self.error(_C.ARC_FORMAT, 'R cannot describe a full circle: use I and J',
                                 i, text)
            if radius == 0.0:
                raise self.error(_C.ARC_RADIUS, 'R must not be 0', i, text)
            centre, half = r_centre(start[:2], end[:2], radius * state.unit, clockwise)
            if centre is None:
                raise self.error(_C.ARC_RADIUS, 'R is smaller than half the distance to the '
                                 f'end point ({half / state.unit:.6g} program units)', i, text)
        elif state.arc_incremental:
            if ij is None:
                raise self.error(_C.ARC_FORMAT, 'an arc needs I/J or R', i, word)
            centre = start[:2] + np.array([values.get('I', (0.0,))[0],
                                           values.get('J', (0.0,))[0]]) * state.unit
        else:
            if 'I' not in values or 'J' not in values:
                raise self.error(_C.ARC_FORMAT, 'G90.1 needs both I and J', i, ij or word)
            centre = np.array([values['I'][0], values['J'][0]]) * state.unit + state.offset[:2]
        r_start = math.hypot(start[0] - centre[0], start[1] - centre[1])
        r_end = math.hypot(end[0] - centre[0], end[1] - centre[1])
        if r_start <= SAME_POINT:
            raise self.error(_C.ARC_RADIUS, 'arc centre is at its start point (radius 0)', i, ij)
        if radius_mismatch(r_start, r_end):
            raise self.error(_C.ARC_RADIUS, f'radius to the end point ({r_end / state.unit:.6g})'
                             f' differs from radius to the start point '
                             f'({r_start / state.unit:.6g})', i, ij)
        xy, t = arc_vertices(start[:2], end[:2], centre, clockwise, self.chord_tolerance)
        z = start[2] + (end[2] - start[2]) * t
        z[-1] = end[2]
        for k in range(len(t)):
            self.out.vertex((xy[k, 0], xy[k, 1], z[k]), state.feed, False, i + 1, state.blend)

    # -------------------------------------------------------------- end

    def finish(self, start_state, end_line, start_line) -> Program:
        out = self.out
        out.flush()
        lexed = self.lexed
        notes = []
        if end_line is not None:
            rest = np.flatnonzero((lexed.flags[end_line + 1:] & EMPTY) == 0) + end_line + 2
            if len(rest):
                which = f'line {rest[0]}' if len(rest) == 1 else f'lines {rest[0]}-{rest[-1]}'
                notes.append(f'{which} after the program end (M2 / M30, line {end_line + 1}) '
                             'not run')
        else:
            notes.append('the program has no M2 / M30: it ends after its last line')
        # The lexer's arrays are done with: free them before the output is joined.
        self.lexed = self.runnable = lexed = None
        if not out.chunks:
            raise ProgramError(_C.NO_MOTION, 'the program moves nothing' + (
                f' from line {start_line} on' if start_line > 1 else ''), None, None, self.source)
        points = np.concatenate([out.first[None, :]] + [c[0] for c in out.chunks])
        feed = np.concatenate([c[1] for c in out.chunks])
        rapid = np.concatenate([c[2] for c in out.chunks])
        line = np.concatenate([c[3] for c in out.chunks])
        blend = np.concatenate([[0.0]] + [c[4] for c in out.chunks])
        events = out.events
        arrays = [points, feed, rapid, line, blend,
                  np.array([e[0] for e in events], dtype=np.int64),
                  np.array([e[1] for e in events], dtype=np.int8),
                  np.array([e[2] for e in events], dtype=float),
                  np.array([e[3] for e in events], dtype=np.int32)]
        for array in arrays:
            array.flags.writeable = False
        return Program(*arrays, tuple(notes), start_state, self.state.snapshot(),
                       max(int(start_line), 1), self.source)
