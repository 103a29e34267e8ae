"""Why a part program is refused: ProgramCode and ProgramError (no ROS).

Every refusal names the file line and the word as written:
``file:line: reason [word]``.  The G-code readers share these codes
(``tools/toolpath.py`` reads its two-axis subset with them).
"""

from __future__ import annotations

from typing import Optional

from pkm_control.outcome import CodeEnum

__all__ = ['ProgramCode', 'ProgramError']


class ProgramCode(CodeEnum):
    """Why a G-code program cannot be interpreted (each with the line and the word)."""

    BAD_COMMENT = 'BAD_COMMENT', 'a G-code comment is nested, not closed or not opened'
    BAD_WORD = 'BAD_WORD', ('a G-code letter without a number, or a character that starts '
                            'no word')
    UNSUPPORTED_WORD = 'UNSUPPORTED_WORD', ('a G-code word outside the supported set (an '
                                            'unknown G or M code, a letter no command uses)')
    EXPRESSION = 'EXPRESSION', ('# parameters and [ ] expressions: the program must carry '
                                'plain numbers (post-process without variables)')
    O_WORD = 'O_WORD', ('O-word control flow (sub, call, if, while, ...): only a program '
                        'number O1234 alone on its line is accepted')
    PLANE = 'PLANE', 'G18 / G19: arcs only in the XY plane (G17)'
    CUTTER_COMPENSATION = 'CUTTER_COMPENSATION', ('G41 / G42 cutter radius compensation: '
                                                  'post the tool centre path (G40)')
    CANNED_CYCLE = 'CANNED_CYCLE', ('a canned cycle G81-G89 (or G98 / G99): post the '
                                    'cycles expanded to G0 / G1')
    FEED_MODE = 'FEED_MODE', 'G93 inverse time or G95 feed per revolution: only G94 (per minute)'
    COORDINATE_SETTING = 'COORDINATE_SETTING', ('G92 / G10 set offsets from the program: the '
                                                'work offsets and tool lengths are tables '
                                                'given to the interpreter')
    REFERENCE_RETURN = 'REFERENCE_RETURN', ('G28 / G30 return to a stored position the '
                                            'controller does not keep: retract with '
                                            'G53 G0 Z (or the post\'s clearance height)')
    MACHINE_COORDINATES = 'MACHINE_COORDINATES', ('G53 with an arc, in G91, or without a '
                                                  'G0 / G1 motion')
    MODAL_CONFLICT = 'MODAL_CONFLICT', 'two G (or M) words of one modal group on one line'
    DUPLICATE_WORD = 'DUPLICATE_WORD', 'a letter other than G and M given twice on one line'
    BAD_VALUE = 'BAD_VALUE', ('a number out of its domain: G4 P or S negative, T or H not a '
                              'whole number >= 0, a G or M code with decimals it has not')
    UNUSED_WORD = 'UNUSED_WORD', ('a word no command on its line uses (P without G4 / G64, H '
                                  'without G43, R / I / J without G2 / G3, axis words after G80)')
    BAD_FEED = 'BAD_FEED', 'an F word that is not > 0'
    NO_FEED = 'NO_FEED', 'a cutting move (G1, G2, G3) before any F'
    ARC_WORD_WITHOUT_ARC = 'ARC_WORD_WITHOUT_ARC', 'I, J or R outside G2 and G3'
    NO_MOTION_MODE = 'NO_MOTION_MODE', 'coordinates before any G0, G1, G2 or G3 (or after G80)'
    UNKNOWN_START = 'UNKNOWN_START', ('the tool position before a move is not known: the '
                                      'first motion must give X and Y in G90 and not be an '
                                      'arc (or an incremental move from an unknown axis)')
    ARC_FORMAT = 'ARC_FORMAT', ('an arc with both R and I/J, a full circle given with R, or '
                                'G90.1 without both I and J')
    ARC_RADIUS = 'ARC_RADIUS', ('an arc radius of 0, R smaller than half the chord, or end '
                                'and start radii that differ beyond the tolerances')
    NO_MOTION = 'NO_MOTION', 'the program (or its part from the start line on) moves nothing'


class ProgramError(ValueError):
    """A program cannot be interpreted; says where and why: ``file:line: reason [word]``.

    :param code: A :class:`ProgramCode` (or another layer's code).
    :param reason: Human-readable reason.
    :param line: 1-based line number in the file, or None for the whole file.
    :param word: The offending word as written, or None.
    :param source: File name (or '<string>').
    """

    def __init__(self, code: CodeEnum, reason: str, line: Optional[int] = None,
                 word: Optional[str] = None, source: str = '<string>'):
        self.code = code
        self.reason = reason
        self.line = line
        self.word = word
        self.source = source
        where = f'{source}:{line}' if line is not None else source
        super().__init__(f'{where}: {reason}' + (f' [{word}]' if word is not None else ''))
