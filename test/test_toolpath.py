"""Tool-path readers: G-code subset and CSV to a polyline in metres.

Each test states the G-code or CSV fact it checks; expected values come
from the program text (unit arithmetic, circle geometry), not from the
reader.
"""

import math
import os

import numpy as np
import pytest

from pkm_control.outcome import CodeEnum
from pkm_control.tools.toolpath import (INCH, PolylineTracker, ToolPathError,
                                        distance_to_polyline, parse_csv, parse_gcode, path_feed,
                                        read_toolpath)

EXAMPLES = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))),
                        'examples')


def refused(text, code, line, word=None, reader=parse_gcode):
    with pytest.raises(ToolPathError) as info:
        reader(text)
    error = info.value
    assert error.code == code, str(error)
    # A declared code with its description, not a bare string.
    assert isinstance(error.code, CodeEnum) and error.code.description, str(error)
    assert error.line == line, str(error)
    if word is not None:
        assert error.word == word, str(error)
    assert (f':{line}:' in str(error)) if line is not None else True
    return error


def arc_checks(path, centre, radius, start, end, tolerance):
    """Every vertex on the circle, every chord within ``tolerance`` of it, ends exact."""
    points = path.points
    assert np.array_equal(points[0], start) and np.array_equal(points[-1], end)
    radii = np.hypot(*(points - centre).T)
    np.testing.assert_allclose(radii, radius, rtol=0, atol=1e-12)
    midpoints = 0.5 * (points[1:] + points[:-1])
    sagitta = radius - np.hypot(*(midpoints - centre).T)
    assert sagitta.max() <= tolerance * (1 + 1e-9)
    return np.unwrap(np.arctan2(points[:, 1] - centre[1], points[:, 0] - centre[0]))


# ------------------------------------------------------------- linear, units

def test_linear_moves_in_millimetres_by_default_and_feed_per_minute():
    path = parse_gcode('G0 X10 Y20\nG1 X30 F600\nY40\n')
    np.testing.assert_allclose(path.points, [[0.010, 0.020], [0.030, 0.020], [0.030, 0.040]],
                               atol=1e-15)
    # G0 X10 Y20 is the first motion: it becomes the first vertex (the
    # approach is the IK node's), so both segments are G1 at 600 mm/min.
    np.testing.assert_allclose(path.feeds, [0.01, 0.01])
    assert not path.rapid.any()
    assert list(path.lines) == [1, 2, 3]


def test_rapids_are_flagged_and_have_no_feed():
    path = parse_gcode('G90 G21\nG0 X0 Y0\nG1 X10 F1200\nG0 X10 Y10\nG1 X0\n')
    assert list(path.rapid) == [False, True, False]
    assert path.feeds[0] == pytest.approx(0.02) and math.isnan(path.feeds[1])
    assert path.feeds[2] == pytest.approx(0.02)  # F is modal across the rapid


def test_g20_inches_for_coordinates_and_feed():
    path = parse_gcode('G20 G90\nG0 X1 Y2\nG1 X3 F60\n')
    np.testing.assert_allclose(path.points, [[INCH, 2 * INCH], [3 * INCH, 2 * INCH]])
    assert path.feeds[0] == pytest.approx(INCH)  # 60 in/min = 1 in/s


def test_units_switch_mid_program_and_feed_keeps_its_metres_per_second():
    path = parse_gcode('G21 G0 X25.4 Y0\nG1 F600 X50.8\nG20 X3\n')
    np.testing.assert_allclose(path.points[:, 0], [0.0254, 0.0508, 3 * INCH])
    # F600 was read in mm/min; switching to inches does not re-scale it.
    np.testing.assert_allclose(path.feeds, [0.01, 0.01])


def test_g91_incremental_moves_add_up_to_the_absolute_path():
    absolute = parse_gcode('G90 G0 X10 Y10\nG1 F300 X20 Y10\nX20 Y30\nX5 Y30\n')
    relative = parse_gcode('G90 G0 X10 Y10\nG91 G1 F300 X10\nY20\nX-15 Y0\n')
    np.testing.assert_allclose(relative.points, absolute.points, atol=1e-15)
    assert list(relative.lines) == [1, 2, 3, 4]


def test_g90_after_g91_is_absolute_again():
    path = parse_gcode('G0 X10 Y10\nG91 G1 F100 X5\nG90 X1 Y2\n')
    np.testing.assert_allclose(path.points[-1], [0.001, 0.002])


def test_comments_line_numbers_percent_lowercase_spaces_and_leading_zeros():
    text = ('%\n'
            '(program header)\n'
            'N10 G21 G90 ; metric, absolute\n'
            'n20 g00 x 1.5 Y-2. (inline) F 100\n'
            '\n'
            'N30 G01 X+.5 Y-2 ;move\n'
            '%\n')
    path = parse_gcode(text)
    np.testing.assert_allclose(path.points, [[0.0015, -0.002], [0.0005, -0.002]])
    assert list(path.lines) == [4, 6]
    assert path.feeds[0] == pytest.approx(0.1 / 60.0)  # F100: 0.1 m/min


def test_motion_mode_is_modal_and_a_modal_only_line_moves_nothing():
    path = parse_gcode('G1 F60 X0 Y0\nX1\nG0\nY1\nX2 Y2\n')
    assert list(path.rapid) == [False, True, True]


def test_zero_length_moves_add_no_vertex():
    path = parse_gcode('G0 X1 Y1\nG1 F60 X1 Y1\nG91 X0\nG90 X2\n')
    np.testing.assert_allclose(path.points, [[0.001, 0.001], [0.002, 0.001]])
    assert list(path.lines) == [1, 4]


def test_start_given_becomes_vertex_zero_with_line_zero():
    path = parse_gcode('G91 G1 F60 X10\n', start=(0.5, 0.25))
    np.testing.assert_allclose(path.points, [[0.5, 0.25], [0.51, 0.25]])
    assert list(path.lines) == [0, 1]
    assert path.line_of_pose(1) == 1


# ---------------------------------------------------------------------- arcs

@pytest.mark.parametrize('tolerance', [1e-3, 1e-5, 1e-7])
def test_ccw_quarter_arc_stays_within_the_chord_tolerance_with_exact_ends(tolerance):
    # G3 from (10, 0) to (0, 10) about the origin, radius 10 mm.
    path = parse_gcode('G0 X10 Y0\nG3 X0 Y10 I-10 J0 F600\n', chord_tolerance=tolerance)
    angles = arc_checks(path, (0.0, 0.0), 0.010, [0.010, 0.0], [0.0, 0.010], tolerance)
    assert np.all(np.diff(angles) > 0)  # counter-clockwise
    assert angles[-1] - angles[0] == pytest.approx(math.pi / 2)
    # As few chords as the tolerance allows: n = ceil(sweep / (2 acos(1 - tol/r))).
    expected = math.ceil((math.pi / 2) / (2 * math.acos(1 - tolerance / 0.010)))
    assert len(path.points) - 1 == expected


def test_cw_arc_goes_clockwise_the_short_way():
    path = parse_gcode('G0 X0 Y10\nG2 X10 Y0 I0 J-10 F600\n')
    angles = arc_checks(path, (0.0, 0.0), 0.010, [0.0, 0.010], [0.010, 0.0], 1e-5)
    assert np.all(np.diff(angles) < 0)
    assert angles[0] - angles[-1] == pytest.approx(math.pi / 2)


def test_three_quarter_arc_and_arc_across_the_angle_wrap():
    # G3 from (0, -10) to (-10, 0) about the origin: through +x and +y, 270 deg.
    path = parse_gcode('G0 X0 Y-10\nG3 X-10 Y0 I0 J10\n')
    angles = arc_checks(path, (0.0, 0.0), 0.010, [0.0, -0.010], [-0.010, 0.0], 1e-5)
    assert angles[-1] - angles[0] == pytest.approx(1.5 * math.pi)


def test_full_circle_from_ij_with_end_at_start_or_no_xy():
    for text in ('G0 X20 Y10\nG2 X20 Y10 I-10 J0\n', 'G0 X20 Y10\nG2 I-10\n'):
        path = parse_gcode(text)
        angles = arc_checks(path, (0.010, 0.010), 0.010, [0.020, 0.010], [0.020, 0.010], 1e-5)
        assert angles[0] - angles[-1] == pytest.approx(2 * math.pi)


def test_ij_is_incremental_from_the_arc_start_in_g91_too():
    absolute = parse_gcode('G0 X30 Y40\nG3 X10 Y40 I-10 J0\n')
    incremental = parse_gcode('G0 X30 Y40\nG91 G3 X-20 Y0 I-10 J0\n')
    np.testing.assert_allclose(incremental.points, absolute.points, atol=1e-15)
    arc_checks(absolute, (0.020, 0.040), 0.010, [0.030, 0.040], [0.010, 0.040], 1e-5)


@pytest.mark.parametrize('ij, r', [
    ('G3 X0 Y10 I-10 J0', 'G3 X0 Y10 R10'),        # ccw, short arc
    ('G2 X0 Y10 I-10 J0', 'G2 X0 Y10 R-10'),       # cw the long way round: 270 deg
    ('G2 X20 Y-10 I0 J-10', 'G2 X20 Y-10 R10'),    # cw, short arc about (10, -10)
    ('G3 X20 Y-10 I0 J-10', 'G3 X20 Y-10 R-10'),   # ccw, long arc
    ('G3 X-10 Y0 I-10 J0', 'G3 X-10 Y0 R10'),      # half circle
])
def test_r_form_gives_the_same_arc_as_ij(ij, r):
    start = 'G0 X10 Y0\n'
    from_ij = parse_gcode(start + ij + '\n')
    from_r = parse_gcode(start + r + '\n')
    assert from_r.points.shape == from_ij.points.shape
    np.testing.assert_allclose(from_r.points, from_ij.points, rtol=0, atol=1e-12)


def test_r_form_sweep_is_at_most_half_a_turn_for_positive_r():
    path = parse_gcode('G0 X10 Y0\nG2 X0 Y10 R10\n')
    # The short clockwise arc from (10, 0) to (0, 10) has its centre at (10, 10).
    angles = arc_checks(path, (0.010, 0.010), 0.010, [0.010, 0.0], [0.0, 0.010], 1e-5)
    assert angles[0] - angles[-1] == pytest.approx(math.pi / 2)


def test_ij_end_radius_within_rounding_is_accepted_and_the_end_is_exact():
    # Centre (0, 0); end radius 10.002 mm vs 10 mm: rounding-sized, accepted.
    path = parse_gcode('G0 X10 Y0\nG3 X0 Y10.002 I-10 J0\n')
    assert np.array_equal(path.points[-1], [0.0, 0.010002])


def test_arc_in_inches_and_feed_per_segment():
    path = parse_gcode('G20 G0 X1 Y0\nG3 X0 Y1 R1 F120\n')
    arc_checks(path, (0.0, 0.0), INCH, [INCH, 0.0], [0.0, INCH], 1e-5)
    np.testing.assert_allclose(path.feeds, 2 * INCH)


# ------------------------------------------------------------------ refusals

@pytest.mark.parametrize('word, code', [
    ('Z1', 'UNSUPPORTED_WORD'), ('M30', 'UNSUPPORTED_WORD'), ('S1000', 'UNSUPPORTED_WORD'),
    ('T1', 'UNSUPPORTED_WORD'), ('G17', 'UNSUPPORTED_WORD'), ('G91.1', 'UNSUPPORTED_WORD'),
    ('G4', 'UNSUPPORTED_WORD'), ('E5', 'UNSUPPORTED_WORD'), ('#1=5', 'UNSUPPORTED_WORD'),
    ('/', 'UNSUPPORTED_WORD'), ('X', 'BAD_WORD'),
])
def test_unsupported_words_are_refused_with_line_number_and_word(word, code):
    refused(f'G0 X0 Y0\nG1 F100 X1\n{word}\n', code, 3, word)


def test_refused_word_in_the_middle_of_a_line_names_that_word():
    error = refused('G0 X0 Y0\n\n(ok)\nN40 G1 X1 Z-2 F100\n', 'UNSUPPORTED_WORD', 4, 'Z-2')
    assert 'axis' in error.reason


@pytest.mark.parametrize('text, code, line, word', [
    ('G0 X0 Y0\nG1 F0 X1\n', 'BAD_FEED', 2, 'F0'),
    ('G0 X0 Y0\nG1 X1 X2\n', 'DUPLICATE_WORD', 2, 'X2'),
    ('G0 X0 Y0\nG0 G1 X1\n', 'MODAL_CONFLICT', 2, 'G0 G1'),
    ('G0 X0 Y0\nG1 X1 I2\n', 'ARC_WORD_WITHOUT_ARC', 2, 'I2'),
    ('X1 Y1\n', 'NO_MOTION_MODE', 1, 'X1'),
    ('G1 X1\n', 'UNKNOWN_START', 1, 'X1'),
    ('G91 G1 X1 Y1\n', 'UNKNOWN_START', 1, None),
    ('G2 X1 Y1 I1\n', 'UNKNOWN_START', 1, 'G2'),
    ('G0 X0 Y0\nG2 X30 Y0 R10\n', 'ARC_RADIUS', 2, 'R10'),
    ('G0 X10 Y0\nG3 X0 Y11 I-10 J0\n', 'ARC_RADIUS', 2, 'I-10 J0'),
    ('G0 X10 Y0\nG3 X10 Y0 R5\n', 'ARC_FORMAT', 2, 'R5'),
    ('G0 X10 Y0\nG3 X0 Y10 R10 I-10\n', 'ARC_FORMAT', 2, 'R10'),
    ('G0 X10 Y0\nG3 X0 Y10 I0 J0\n', 'ARC_RADIUS', 2, None),
    ('G0 X0 Y0 (open comment\n', 'BAD_COMMENT', 1, None),
    ('G0 X0 Y0 (a (nested) one)\n', 'BAD_COMMENT', 1, None),
    ('G0 X0 Y0 )\n', 'BAD_COMMENT', 1, None),
    ('(only comments)\n%\nG21\n', 'EMPTY', None, None),
])
def test_malformed_programs_are_refused_with_the_line(text, code, line, word):
    refused(text, code, line, word)


def test_semicolon_comment_hides_words_after_it():
    path = parse_gcode('G0 X0 Y0 ; Z10 M30\n')
    assert len(path) == 1


# ---------------------------------------------------------------- feed choice

def test_path_feed_is_the_lowest_cutting_feed_and_warns_when_feeds_differ():
    path = parse_gcode('G0 X0 Y0\nG1 X10 F1200\nG0 X20\nG1 X30 F600\nX40 F3000\n')
    choice = path_feed(path)
    assert choice.feed_rate == pytest.approx(0.01)
    assert choice.feeds == pytest.approx((0.01, 0.02, 0.05))
    assert 'lowest' in choice.warning and 'rapids' in choice.warning


def test_path_feed_single_feed_no_warning_and_none_without_f():
    assert path_feed(parse_gcode('G0 X0 Y0\nG1 X10 F600\nY10\n')) == (
        pytest.approx(0.01), (pytest.approx(0.01),), '')
    assert path_feed(parse_gcode('G0 X0 Y0\nG1 X10\n')).feed_rate is None
    assert path_feed(parse_csv('0,0\n1,0\n')).feed_rate is None


def test_path_feed_says_when_moves_come_before_the_first_f():
    choice = path_feed(parse_gcode('G0 X0 Y0\nG1 X10\nX20 F600\n'))
    assert choice.feed_rate == pytest.approx(0.01) and 'before the first F' in choice.warning


# ----------------------------------------------------------------------- CSV

def test_csv_header_comments_blank_lines_and_line_numbers():
    text = '# square\nx, y\n\n0.1, 0.2\n0.3,0.2  # corner\n0.3, 0.2\n0.3, 0.4\n'
    path = parse_csv(text)
    np.testing.assert_allclose(path.points, [[0.1, 0.2], [0.3, 0.2], [0.3, 0.4]])
    assert list(path.lines) == [4, 5, 7]  # the duplicate on line 6 is dropped
    assert path.feeds.shape == (2,) and np.isnan(path.feeds).all() and not path.rapid.any()


@pytest.mark.parametrize('text, code, line, word', [
    ('x,y\n0,0\n1,abc\n', 'BAD_NUMBER', 3, 'abc'),
    ('0,0\nx,y\n', 'BAD_NUMBER', 2, 'x'),
    ('0,0\n1,2,3\n', 'BAD_ROW', 2, '1,2,3'),
    ('0,0\n1\n', 'BAD_ROW', 2, '1'),
    ('0,0\nnan,1\n', 'NON_FINITE', 2, 'nan'),
    ('0,0\n1,inf\n', 'NON_FINITE', 2, 'inf'),
    ('x,y\n# nothing\n', 'EMPTY', None, None),
    ('', 'EMPTY', None, None),
])
def test_csv_errors_name_the_line_and_field(text, code, line, word):
    refused(text, code, line, word, reader=parse_csv)


# ------------------------------------------------------------ files, examples

def test_read_toolpath_by_extension_and_errors(tmp_path):
    csv = tmp_path / 'p.csv'
    csv.write_text('0,0\n0.1,0\n')
    nc = tmp_path / 'p.nc'
    nc.write_text('G0 X0 Y0\nG1 X100 F60\n')
    np.testing.assert_allclose(read_toolpath(str(csv)).points, read_toolpath(str(nc)).points)
    assert read_toolpath(str(csv)).source == str(csv)
    other = tmp_path / 'p.txt'
    other.write_text('0,0\n')
    with pytest.raises(ToolPathError) as info:
        read_toolpath(str(other))
    assert info.value.code == 'UNKNOWN_FORMAT'
    assert len(read_toolpath(str(other), fmt='csv')) == 1
    with pytest.raises(ToolPathError) as info:
        read_toolpath(str(tmp_path / 'missing.nc'))
    assert info.value.code == 'FILE_ERROR'


def test_example_square_csv_is_a_closed_square():
    path = read_toolpath(os.path.join(EXAMPLES, 'square.csv'))
    assert np.array_equal(path.points[0], path.points[-1])
    sides = path.segment_lengths
    assert len(sides) == 4 and np.allclose(sides, sides[0])


def test_example_gcode_sample_reads_and_has_one_feed():
    path = read_toolpath(os.path.join(EXAMPLES, 'sample.nc'))
    assert path_feed(path).feed_rate is not None
    assert len(path) > 10


# ----------------------------------------------------------- contour distance

def test_distance_to_polyline_perpendicular_and_beyond_the_ends():
    polyline = [[0.0, 0.0], [1.0, 0.0], [1.0, 1.0]]
    distance, station = distance_to_polyline(
        [[0.5, 0.1], [-0.3, -0.4], [1.2, 0.5], [1.0, 2.0]], polyline)
    np.testing.assert_allclose(distance, [0.1, 0.5, 0.2, 1.0])
    np.testing.assert_allclose(station, [0.5, 0.0, 1.5, 2.0])


def test_tracker_follows_a_zigzag_without_jumping_to_the_next_pass():
    # Two passes 1 mm apart; a point 0.6 mm off pass 1 is globally nearer pass 2.
    polyline = [[0.0, 0.0], [0.1, 0.0], [0.1, 0.001], [0.0, 0.001]]
    tracker = PolylineTracker(polyline, window=0.05)
    station, distance = tracker.update([0.02, 0.0006])
    # The tracker looks 5 cm ahead of the first segment only, so it stays
    # on pass 1 (station 0.02) instead of pass 2 (station 0.181).
    assert station == pytest.approx(0.02) and distance == pytest.approx(0.0006)
    _, global_station = distance_to_polyline([[0.02, 0.0006]], polyline)
    assert global_station[0] == pytest.approx(0.1 + 0.001 + 0.08)
    for x in np.linspace(0.03, 0.1, 8):
        station, _ = tracker.update([x, 0.0])
    assert station == pytest.approx(0.1)
    station, _ = tracker.update([0.05, 0.001])
    assert station == pytest.approx(0.151)
    # It never goes back: the nearest point ahead is behind it on pass 2.
    assert tracker.update([0.08, 0.0])[0] == pytest.approx(0.151)


def test_tracker_follows_a_pass_retraced_in_the_other_direction():
    # Like the demo pocket's last pass: out along y = 0, back over the same
    # line, then up. Every point of the way back is also on the way out.
    polyline = [[0.0, 0.0], [0.1, 0.0], [0.0, 0.0], [0.0, 0.05]]
    tracker = PolylineTracker(polyline, window=0.05)
    for x in np.linspace(0.0, 0.1, 21):
        station, distance = tracker.update([x, 0.0])
    assert station == pytest.approx(0.1) and distance == pytest.approx(0.0, abs=1e-12)
    for k, x in enumerate(np.linspace(0.1, 0.0, 21)[1:], start=1):
        station, distance = tracker.update([x, 0.0])
        assert station == pytest.approx(0.1 + 0.005 * k)
        assert distance == pytest.approx(0.0, abs=1e-12)
    for y in np.linspace(0.0, 0.05, 11)[1:]:
        station, _ = tracker.update([0.0, y])
    assert station == pytest.approx(tracker.length) and tracker.length == pytest.approx(0.25)


def test_tracker_goes_round_a_square_through_points_short_of_each_corner():
    square = np.array([[0.0, 0.0], [0.1, 0.0], [0.1, 0.1], [0.0, 0.1], [0.0, 0.0]])
    tracker = PolylineTracker(square, window=0.05)
    # 3 mm steps, 0.2 mm inside: no point lands exactly on a corner.
    expected = np.arange(0.0, 0.4, 0.003)
    for station in expected:
        side = min(int(station / 0.1), 3)
        along = station - 0.1 * side
        direction = (square[side + 1] - square[side]) / 0.1
        normal = np.array([-direction[1], direction[0]])
        got, distance = tracker.update(square[side] + along * direction + 2e-4 * normal)
        # Near a corner the inside point is nearer the other side; away from
        # the corners the station and the 0.2 mm offset are exact.
        if 0.0003 < along < 0.0997:
            assert got == pytest.approx(station, abs=1e-12)
            assert distance == pytest.approx(2e-4)
    assert tracker.update(square[-1])[0] == pytest.approx(0.4)


def test_every_chord_of_an_arc_maps_to_the_arc_line():
    path = parse_gcode('G0 X10 Y0\nG3 X0 Y10 I-10 J0 F600\nG1 X-5\n')
    assert path.lines[0] == 1 and path.lines[-1] == 3
    assert set(path.lines[1:-1]) == {2} and len(path.lines) > 10
    # The guard's segment k ends at pose k: every arc chord is line 2.
    assert {path.line_of_pose(k) for k in range(1, len(path) - 1)} == {2}


@pytest.mark.parametrize('name', ['square.csv', 'sample.nc'])
def test_examples_lie_inside_the_work_area_of_every_preset(name):
    from pkm_control.machine import preset_machine, preset_names
    path = read_toolpath(os.path.join(EXAMPLES, name))
    for machine in map(preset_machine, preset_names()):
        assert machine.work_area.contains(path.points, tolerance=0.0).all(), machine.name
