"""The G-code interpreter (pkm_control.program): text -> Program.

Expected values are computed here from the program text (unit arithmetic,
offsets, circle geometry), not read back from the interpreter; the
vectorised plain-line path is checked against the per-line interpreter.
"""

import glob
import math
import os

import numpy as np
import pytest

from pkm_control.outcome import CodeEnum
from pkm_control.program import EventKind, ProgramError, interpret

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CORPUS = sorted(glob.glob(os.path.join(REPO, 'examples', 'programs', '*')))
MM = 1e-3


def read(path):
    with open(path) as stream:
        return stream.read()


def line_of(text, needle):
    """1-based line of the only line that holds ``needle``."""
    found = [n for n, line in enumerate(text.splitlines(), 1) if needle in line]
    assert len(found) == 1, (needle, found)
    return found[0]


def segment_end(program, line):
    """The end vertex of the last segment of ``line``, and that segment's index."""
    k = int(np.flatnonzero(program.line == line)[-1])
    return program.points[k + 1], k


def test_the_corpus_has_the_five_styles():
    names = {os.path.basename(p) for p in CORPUS}
    assert names == {'fusion360_linuxcnc.ngc', 'freecad_linuxcnc.ngc', 'estlcam.nc',
                     'linuxcnc_sample.ngc', 'grbl.nc'}


@pytest.mark.parametrize('path', CORPUS, ids=os.path.basename)
def test_each_corpus_file_interprets_inside_the_work_area(path):
    text = read(path)
    program = interpret(text, path, tool_lengths={1: 0.0, 2: 0.0})
    finite = program.points[np.isfinite(program.points).all(axis=1)]
    assert len(finite) > 20
    assert (finite[:, :2] >= 0.05).all() and (finite[:, :2] <= 0.9).all()
    assert (np.abs(finite[:, 2]) <= 0.05).all()
    kinds = program.event_kind
    assert kinds[-1] == EventKind.END and (kinds == EventKind.END).sum() == 1
    assert EventKind.DWELL in kinds and EventKind.SPINDLE in kinds
    assert program.feed[~program.rapid].min() > 0 and np.isnan(program.feed[program.rapid]).all()
    # The vectorised plain lines compute what the per-line interpreter does.
    reference = interpret(text, path, tool_lengths={1: 0.0, 2: 0.0}, vectorised=False)
    for name in ('points', 'feed', 'rapid', 'line', 'blend', 'event_vertex', 'event_kind',
                 'event_value', 'event_line'):
        assert np.array_equal(getattr(program, name), getattr(reference, name), equal_nan=True), \
            name


def test_fusion_blocks_by_hand():
    path = [p for p in CORPUS if 'fusion' in p][0]
    text = read(path)
    h1, h2 = 0.010, 0.020
    program = interpret(text, path, tool_lengths={1: h1, 2: h2}, work_offsets={54: (0, 0, 0)})
    # N55 G43 Z15. H1: the controlled point carries tool 1's length; x, y already set.
    end, k = segment_end(program, line_of(text, 'N55 '))
    np.testing.assert_allclose(end, [0.305, 0.300, 15 * MM + h1], atol=1e-15)
    assert program.rapid[k]
    # N65 G1 Z1. F1000.: 1000 mm/min.
    end, k = segment_end(program, line_of(text, 'N65 '))
    assert program.feed[k] == pytest.approx(1000 * MM / 60) and not program.rapid[k]
    # N70: a full helical turn about (300, 300), r = 5 mm, z from 1 to -1 mm, at F800.
    line = line_of(text, 'N70 ')
    ks = np.flatnonzero(program.line == line)
    pts = program.points[ks[0]:ks[-1] + 2]
    np.testing.assert_allclose(np.hypot(pts[:, 0] - 0.3, pts[:, 1] - 0.3), 5 * MM, atol=1e-12)
    angle = np.unwrap(np.arctan2(pts[:, 1] - 0.3, pts[:, 0] - 0.3))
    assert angle[-1] - angle[0] == pytest.approx(2 * math.pi)  # counter-clockwise, one turn
    z_expected = (1 * MM + h1) + (angle - angle[0]) / (2 * math.pi) * (-2 * MM)
    np.testing.assert_allclose(pts[:, 2], z_expected, atol=1e-12)
    np.testing.assert_allclose(program.feed[ks], 800 * MM / 60)
    # G64 P0.02 from N45: 0.02 mm at the vertices after it.
    assert program.blend[ks[0] + 1] == pytest.approx(0.02 * MM)
    # N160 G43 Z15. H2 after T2 M6: tool 2's length.
    end, _ = segment_end(program, line_of(text, 'N160 '))
    assert end[2] == pytest.approx(15 * MM + h2)
    # N125 G53 G0 Z0.: machine coordinates, neither offset nor tool length.
    end, _ = segment_end(program, line_of(text, 'N125 '))
    assert end[2] == 0.0
    events = program.events()
    tool_changes = [(v, x, n) for v, kind, x, n in events if kind == EventKind.TOOL_CHANGE]
    assert [x for _, x, _ in tool_changes] == [1, 2]
    assert tool_changes[1][2] == line_of(text, 'N135 ')
    dwell = [(v, x, n) for v, kind, x, n in events if kind == EventKind.DWELL]
    assert dwell == [(dwell[0][0], 0.5, line_of(text, 'N215 '))]
    # The dwell sits at the end of the block before it (N210's last vertex).
    assert dwell[0][0] == segment_end(program, line_of(text, 'N210 '))[1] + 1
    spindle = [x for _, kind, x, _ in events if kind == EventKind.SPINDLE]
    assert spindle == [10000, 12000, 0]


def test_first_motion_from_where_the_machine_is():
    program = interpret('G21 G90\nG0 Z5\nG0 X10 Y20\nG1 Z-1 F60\nM30\n')
    assert np.isnan(program.points[0]).all()
    assert np.isnan(program.points[1, :2]).all() and program.points[1, 2] == 5 * MM
    np.testing.assert_allclose(program.points[2], [0.010, 0.020, 0.005])
    assert program.feed[2] == pytest.approx(0.001)


def test_work_offsets_inches_and_incremental_arc_centres():
    program = interpret('G20 G55 G90 G0 X1 Y2 Z0.5\nG91 G1 X1 F60\nG90.1 G90 G2 X1 Y3 I1 J2\n'
                        'M2\n', work_offsets={55: (0.1, 0.2, -0.01)})
    inch = 0.0254
    np.testing.assert_allclose(program.points[1], [0.1 + inch, 0.2 + 2 * inch, -0.01 + 0.5 * inch])
    np.testing.assert_allclose(program.points[2], [0.1 + 2 * inch, 0.2 + 2 * inch,
                                                   -0.01 + 0.5 * inch])
    assert program.feed[1] == pytest.approx(inch)  # 60 in/min
    # G90.1: the centre (1, 2) in the work offset; end (1, 3) at radius 1 in.
    arc = program.points[3:]
    np.testing.assert_allclose(np.hypot(arc[:, 0] - 0.1 - inch, arc[:, 1] - 0.2 - 2 * inch),
                               inch, atol=1e-12)
    np.testing.assert_allclose(arc[-1, :2], [0.1 + inch, 0.2 + 3 * inch])


def refused(text, code, line, word, **kwargs):
    with pytest.raises(ProgramError) as info:
        interpret(text, 'part.ngc', **kwargs)
    error = info.value
    assert error.code == code and isinstance(error.code, CodeEnum) and error.code.description, \
        str(error)
    assert error.line == line and error.word == word, str(error)
    assert str(error).startswith(f'part.ngc:{line}: ') and str(error).endswith(f' [{word}]')


HEAD = 'G21 G90 G94\nG0 X100 Y100 Z5\nG1 F600\n'  # lines 1-3


@pytest.mark.parametrize('body, code, word', [
    ('G18', 'PLANE', 'G18'), ('G19 G2 X1 Y1 I1', 'PLANE', 'G19'),
    ('G41 D1', 'CUTTER_COMPENSATION', 'G41'), ('G42', 'CUTTER_COMPENSATION', 'G42'),
    ('G81 Z-1 R2', 'CANNED_CYCLE', 'G81'), ('G83 Z-1 R2 Q1', 'CANNED_CYCLE', 'G83'),
    ('o100 sub', 'O_WORD', 'o100 sub'), ('O100 G0 X1', 'O_WORD', 'O100 G0 X1'),
    ('#1 = 5', 'EXPRESSION', '#1'), ('G1 X[1+2]', 'EXPRESSION', 'X['),
    ('G1 X#1', 'EXPRESSION', 'X#'),
    ('G93', 'FEED_MODE', 'G93'), ('G92 X0', 'COORDINATE_SETTING', 'G92'),
    ('G10 L2 P1 X0', 'COORDINATE_SETTING', 'G10'), ('G28 G91 Z0', 'REFERENCE_RETURN', 'G28'),
    ('G38.2 Z-5', 'UNSUPPORTED_WORD', 'G38.2'), ('M98', 'UNSUPPORTED_WORD', 'M98'),
    ('G1 A10', 'UNSUPPORTED_WORD', 'A10'), ('G1 X', 'BAD_WORD', 'X'),
    ('G1 X1 (note (nested))', 'BAD_COMMENT', '(note (nested))'),
    ('G1 X1 (open', 'BAD_COMMENT', '(open'), ('G1 X1 )', 'BAD_COMMENT', ')'),
    ('G0 G1 X1', 'MODAL_CONFLICT', 'G0 G1'),
    ('M3 M5', 'MODAL_CONFLICT', 'M3 M5'), ('G1 X1 X2', 'DUPLICATE_WORD', 'X2'),
    ('G1 X200 F0', 'BAD_FEED', 'F0'), ('G4 P-1', 'BAD_VALUE', 'P-1'),
    ('T1.5 M6', 'BAD_VALUE', 'T1.5'),
    ('G1 X200 P2', 'UNUSED_WORD', 'P2'), ('G1 X200 R5', 'ARC_WORD_WITHOUT_ARC', 'R5'),
    ('G2 X120 Y100 K1 I10', 'PLANE', 'K1'), ('G2 X100 Y100 R10', 'ARC_FORMAT', 'R10'),
    ('G2 X300 Y100 R10', 'ARC_RADIUS', 'R10'), ('G53 G2 X1 Y1 I1', 'MACHINE_COORDINATES', 'G53'),
    ('G80 X10', 'NO_MOTION_MODE', 'X10'),
])
def test_each_refused_word_gives_its_line_and_word(body, code, word):
    refused(HEAD + body + '\nM30\n', code, 4, word)


def test_refusals_about_the_start_and_the_feed():
    refused('G21 G90\nG2 X10 Y10 I5 J5 F100\n', 'UNKNOWN_START', 2, 'G2')
    refused('G21 G91\nG0 X10\n', 'UNKNOWN_START', 2, 'X10')
    refused('G21 G90\nG0 X1 Y1\nG1 X2\n', 'NO_FEED', 3, 'X2')
    # A plain line in a vectorised chunk is refused with its own line too.
    refused('G21 G90\n' + 'G0 X1 Y1\n' * 5 + 'G1 X2\n', 'NO_FEED', 7, 'X2')


def test_lines_after_the_end_are_not_run_and_said_so():
    program = interpret('G21 G0 X1 Y1\nM30\nG0 X2\n(comment)\nG1 G2 X9\n%\n')
    assert len(program) == 1
    assert program.notes == ('lines 3-5 after the program end (M2 / M30, line 2) not run',)


def test_block_delete_switch():
    text = 'G21 G0 X1 Y1\n/G0 X2\nG0 Y3\nM2\n'
    assert len(interpret(text)) == 3  # from the unknown start, to X2, to Y3
    assert len(interpret(text, block_delete=True)) == 2


def test_run_from_line_restores_units_offsets_feed_and_state():
    text = ('G20 G56 G90\n'            # 1 inches, work offset 56
            'T3 M6\n'                  # 2
            'G43 H3\n'                 # 3
            'S8000 M3 M8\n'            # 4
            'G0 X1 Y1 Z0.5\n'          # 5
            'G1 X2 F30\n'              # 6
            'G91\n'                    # 7
            'G1 Y1\n'                  # 8 start here: incremental inches at F30
            'G4 P1\n'                  # 9
            'M30\n')                   # 10
    offsets = {56: (0.2, 0.3, 0.0)}
    inch = 0.0254
    program = interpret(text, work_offsets=offsets, tool_lengths={3: 0.01}, start_line=8)
    np.testing.assert_allclose(program.points[0], [0.2 + 2 * inch, 0.3 + inch, 0.5 * inch + 0.01])
    np.testing.assert_allclose(program.points[1], [0.2 + 2 * inch, 0.3 + 2 * inch,
                                                   0.5 * inch + 0.01])
    assert len(program) == 1 and program.line[0] == 8
    assert program.feed[0] == pytest.approx(30 * inch / 60)
    state = program.start_state
    assert (state.unit, state.incremental, state.work_offset, state.tool) == (inch, True, 56, 3)
    assert state.tool_length == 0.01 and state.spindle == 8000 and state.coolant == 2
    # The restored tool, spindle and coolant are events at vertex 0; the dwell runs.
    events = program.events()
    assert [(v, k) for v, k, _, _ in events] == [
        (0, EventKind.TOOL_CHANGE), (0, EventKind.SPINDLE), (0, EventKind.COOLANT),
        (1, EventKind.DWELL), (1, EventKind.END)]
    # From a line before a modal line: motion starts at the first motion at or after it.
    later = interpret(text, work_offsets=offsets, tool_lengths={3: 0.01}, start_line=7)
    np.testing.assert_array_equal(later.points, program.points)
    with pytest.raises(ProgramError) as info:
        interpret(text, start_line=9)
    assert info.value.code == 'NO_MOTION'


def test_words_without_spaces_lower_case_crlf_and_long_numbers():
    text = 'g21g90\r\ng0x10.5y-.25z+1\r\nG1 X 12.345678901234567 F 600.\r\nm30\r\n'
    program = interpret(text)
    np.testing.assert_array_equal(program.points[1], [10.5 * MM, -0.25 * MM, 1 * MM])
    # 17 significant digits: read as float() reads them.
    assert program.points[2, 0] == float('12.345678901234567') * MM
    assert program.feed[1] == 600 * MM / 60 and list(program.line) == [2, 3]


def test_blend_modes_coolant_mask_and_pauses():
    program = interpret('G21 G0 X1 Y1 Z0\nG61 G1 X2 F60\nG64 P0.5 X3\nG64 X4\nM7 M8\nM0\n'
                        'M1 X5\nM9 M2\n')
    # Before any G61 / G64 the controller's default (NaN); the start is at rest (0).
    np.testing.assert_array_equal(program.blend[:4], [0.0, math.nan, 0.0, 0.5 * MM])
    assert np.isnan(program.blend[4])
    assert [(v, k, x) for v, k, x, _ in program.events()] == [
        (4, EventKind.COOLANT, 3.0), (4, EventKind.PAUSE, 0.0),
        (5, EventKind.OPTIONAL_PAUSE, 0.0),  # after the motion of its own line
        (5, EventKind.COOLANT, 0.0), (5, EventKind.END, 0.0)]


def test_vectorised_chunks_equal_the_per_line_interpreter_on_mixed_programs():
    rng = np.random.default_rng(7)
    lines = ['G21 G90 G0 X100 Y100 Z5', 'G1 F600']
    for _ in range(3000):
        pick = rng.random()
        if pick < 0.55:
            lines.append(f'G1 X{rng.uniform(100, 800):.3f} Y{rng.uniform(100, 800):.3f}')
        elif pick < 0.7:
            lines.append(f'Z{rng.uniform(-5, 5):.4f} F{rng.choice([300, 900])}')
        elif pick < 0.8:
            lines.append(f'G91 G1 X{rng.uniform(-5, 5):.3f}\nY{rng.uniform(-5, 5):.3f}\nG90')
        elif pick < 0.85:
            lines.append('G0 X300 Y300\nG2 X310 Y300 I5 J0\nG1')
        elif pick < 0.9:
            lines.append(f'G20 G0 X{rng.uniform(4, 30):.4f}\nG21')
        elif pick < 0.95:
            lines.append('X300 Y300\nX300 Y300')  # a zero-length move adds no vertex
        else:
            lines.append(f'G55 G1 X{rng.uniform(100, 700):.2f}\nG54')
    text = '\n'.join(lines) + '\nM30\n'
    offsets = {55: (0.01, -0.02, 0.003)}
    fast = interpret(text, work_offsets=offsets)
    slow = interpret(text, work_offsets=offsets, vectorised=False)
    assert len(fast) > 2000
    for name in ('points', 'feed', 'rapid', 'line', 'blend'):
        assert np.array_equal(getattr(fast, name), getattr(slow, name), equal_nan=True), name
    # And from a line in the middle of a chunk.
    fast = interpret(text, work_offsets=offsets, start_line=1500)
    slow = interpret(text, work_offsets=offsets, start_line=1500, vectorised=False)
    assert np.array_equal(fast.points, slow.points, equal_nan=True)
    assert fast.start_state == slow.start_state


def test_a_plain_line_in_arc_mode_needs_a_centre():
    refused('G21 G0 X0 Y0\nG2 X10 Y0 I5 F100\nX20\n', 'ARC_FORMAT', 3, 'G2')
