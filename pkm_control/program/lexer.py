"""The G-code lexer: a numba kernel over the program's bytes, arrays out (no ROS).

One pass over the text splits lines, drops comments, reads the words
(letter and number) and classifies each line.  A *plain* line holds only
``G0``/``G1``, ``X Y Z F N`` (each at most once, F > 0, no block delete):
its values go to per-line columns and it keeps no words, so that a program
of 10^6 such lines costs a few arrays, not a Python object per line.  Every
other line keeps its words (letter, value, byte span) for the interpreter.
A lexing error (comment, letter without a number, ``#`` / ``[``, O-word
control flow) is stored as a word of letter 0 whose value is its
:data:`LEX_ERRORS` kind; it is raised only if the line is run.

Numbers: up to 15 significant digits are read exactly as ``float()`` reads
them (an integer below 2^53 divided by an exact power of ten is correctly
rounded); longer ones are flagged and re-read by Python.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ['PLAIN', 'SLASH', 'EMPTY', 'PERCENT', 'LEX_ERRORS', 'Lexed', 'lex']

PLAIN, SLASH, EMPTY, PERCENT = 1, 2, 4, 8

# Kind (the value of a letter-0 word) -> (code name, reason).
LEX_ERRORS = {
    1: ('BAD_COMMENT', 'nested "(" inside a comment'),
    2: ('BAD_COMMENT', 'comment not closed with ")"'),
    3: ('BAD_COMMENT', '")" without "("'),
    4: ('BAD_WORD', 'letter without a number'),
    5: ('EXPRESSION', '# parameters and [ ] expressions are not supported'),
    6: ('BAD_WORD', 'not a G-code word'),
    7: ('O_WORD', 'O-word control flow is not supported (only O1234 alone on its line)'),
}

_JIT = dict(cache=True, nogil=True, error_model='numpy')
_POW10 = np.array([10.0 ** k for k in range(23)])


@njit(**_JIT)
def _count_lines(buf):
    # splitlines: a final newline ends the last line, it does not start one.
    count = 0
    for byte in buf:
        if byte == 10:
            count += 1
    if len(buf) and buf[-1] != 10:
        count += 1
    return count


@njit(**_JIT)
def _grow(letters, values, starts, ends, exact, need):
    capacity = len(letters)
    if need <= capacity:
        return letters, values, starts, ends, exact
    capacity = max(2 * capacity, need)
    new_l = np.empty(capacity, np.uint8)
    new_v = np.empty(capacity, np.float64)
    new_s = np.empty(capacity, np.int64)
    new_e = np.empty(capacity, np.int64)
    new_x = np.empty(capacity, np.bool_)
    n = len(letters)
    new_l[:n] = letters
    new_v[:n] = values
    new_s[:n] = starts
    new_e[:n] = ends
    new_x[:n] = exact
    return new_l, new_v, new_s, new_e, new_x


@njit(**_JIT)
def _lex(buf, keep_all, n_lines):
    n = len(buf)
    line_start = np.empty(n_lines + 1, np.int64)
    word_first = np.empty(n_lines + 1, np.int64)
    flags = np.zeros(n_lines, np.uint8)
    motion = np.full(n_lines, -1, np.int8)
    cols = np.full((n_lines, 4), np.nan)  # X Y Z F of plain lines
    letters = np.empty(1024, np.uint8)
    values = np.empty(1024, np.float64)
    starts = np.empty(1024, np.int64)
    ends = np.empty(1024, np.int64)
    exact = np.empty(1024, np.bool_)
    pow10 = _POW10
    w = 0
    line = 0
    i = 0
    while line < n_lines:
        line_start[line] = i
        word_first[line] = w
        j = i
        while j < n and buf[j] != 10:
            j += 1
        end = j
        if end > i and buf[end - 1] == 13:
            end -= 1
        k = i
        while k < end and (buf[k] == 32 or buf[k] == 9):
            k += 1
        flag = 0
        if k < end and buf[k] == 47:  # '/' block delete
            flag |= SLASH
            k += 1
        plain = True
        seen = 0  # bit per letter of the plain set
        n_words = 0
        failed = False
        while k < end:
            c = buf[k]
            if c == 32 or c == 9:
                k += 1
                continue
            if c == 59:  # ';' comment to the end of the line
                break
            if c == 40:  # '(' comment
                m = k + 1
                kind = 2
                while m < end:
                    if buf[m] == 41:
                        kind = 0
                        break
                    if buf[m] == 40:
                        kind = 1
                        break
                    m += 1
                if kind != 0:
                    e0, e1, ek = k, end, kind
                    failed = True
                    break
                k = m + 1
                continue
            if c == 41:
                e0, e1, ek = k, k + 1, 3
                failed = True
                break
            if c == 37:  # '%'
                flag |= PERCENT
                k += 1
                continue
            up = c & 0xDF
            if up < 65 or up > 90:
                e0, e1, ek = k, k + 1, 5 if (c == 35 or c == 91 or c == 93) else 6
                while e1 < end and buf[e1] != 32 and buf[e1] != 9 and \
                        not (65 <= (buf[e1] & 0xDF) <= 90):
                    e1 += 1
                failed = True
                break
            m = k + 1
            while m < end and (buf[m] == 32 or buf[m] == 9):
                m += 1
            sign = 1.0
            if m < end and (buf[m] == 43 or buf[m] == 45):
                if buf[m] == 45:
                    sign = -1.0
                m += 1
                while m < end and (buf[m] == 32 or buf[m] == 9):
                    m += 1
            mant = 0
            digits = 0
            frac = 0
            dot = False
            while m < end:
                d = buf[m]
                if 48 <= d <= 57:
                    if digits < 18:
                        mant = mant * 10 + (d - 48)
                    digits += 1
                    if dot:
                        frac += 1
                    m += 1
                elif d == 46 and not dot:
                    dot = True
                    m += 1
                else:
                    break
            if digits == 0:
                nxt = buf[m] if m < end else 0
                if nxt == 35 or nxt == 91:
                    e0, e1, ek = k, min(m + 1, end), 5
                else:
                    e0, e1, ek = k, k + 1, 4
                failed = True
                break
            ok = digits <= 15 and frac <= 22
            value = sign * (mant / pow10[frac]) if ok else 0.0
            if up == 79:  # 'O': a program number alone, or control flow
                r = m
                while r < end and (buf[r] == 32 or buf[r] == 9):
                    r += 1
                if r < end and buf[r] != 59 and buf[r] != 40:
                    e0, e1, ek = k, end, 7
                    failed = True
                    break
            bit = 0
            if up == 71:
                bit = 1
                if not ok or not (value == 0.0 or value == 1.0):
                    plain = False
            elif up == 88:
                bit = 2
            elif up == 89:
                bit = 4
            elif up == 90:
                bit = 8
            elif up == 70:
                bit = 16
                if not value > 0.0:
                    plain = False
            elif up == 78:
                bit = 32
            else:
                plain = False
            if bit == 0 or (seen & bit) != 0 or not ok:
                plain = False
            seen |= bit
            if plain:
                if bit == 1:
                    motion[line] = np.int8(value)
                elif bit == 2:
                    cols[line, 0] = value
                elif bit == 4:
                    cols[line, 1] = value
                elif bit == 8:
                    cols[line, 2] = value
                elif bit == 16:
                    cols[line, 3] = value
            letters, values, starts, ends, exact = _grow(letters, values, starts, ends, exact,
                                                         w + 1)
            letters[w] = up
            values[w] = value
            starts[w] = k
            ends[w] = m
            exact[w] = ok
            w += 1
            n_words += 1
            k = m
        if failed:
            letters, values, starts, ends, exact = _grow(letters, values, starts, ends, exact,
                                                         w + 1)
            letters[w] = 0
            values[w] = ek
            starts[w] = e0
            ends[w] = e1
            exact[w] = True
            w += 1
            plain = False
        if n_words == 0 and not failed:
            flag |= EMPTY
            plain = False
        if (flag & SLASH) != 0:
            plain = False
        if plain:
            flag |= PLAIN
            if not keep_all:
                w = word_first[line]
        else:
            motion[line] = -1
            cols[line, :] = np.nan
        flags[line] = flag
        line += 1
        i = j + 1
    line_start[n_lines] = n + 1
    word_first[n_lines] = w
    return (line_start, word_first, flags, motion, cols, letters[:w].copy(), values[:w].copy(),
            starts[:w].copy(), ends[:w].copy(), exact[:w].copy())


class Lexed:
    """The lexer's arrays for one text (see the module docstring).

    Lines are 0-based here (line ``i`` is file line ``i + 1``).
    """

    def __init__(self, data: bytes, keep_all: bool):
        self.data = data
        self.buf = buf = np.frombuffer(data, np.uint8)
        n_lines = _count_lines(buf)
        (self.line_start, self.word_first, self.flags, self.motion, self.cols, self.letters,
         self.values, self.starts, self.ends, self.exact) = _lex(buf, keep_all, n_lines)
        self.n_lines = n_lines

    def text(self, start: int, end: int) -> str:
        """The program text between two byte offsets."""
        return self.data[start:end].decode('utf-8', 'replace')

    def words(self, line: int):
        """[(letter, value, text)] of a line that kept its words (letter '' for an error)."""
        a, b = int(self.word_first[line]), int(self.word_first[line + 1])
        out = []
        data = self.data
        for letter, value, start, end, exact in zip(
                self.letters[a:b].tolist(), self.values[a:b].tolist(),
                self.starts[a:b].tolist(), self.ends[a:b].tolist(), self.exact[a:b].tolist()):
            text = data[start:end].decode('utf-8', 'replace')
            if not letter:
                out.append(('', value, text.strip()))
                continue
            if not exact:
                value = float(''.join(text[1:].split()))
            out.append((chr(letter), value, ''.join(text.split())))
        return out


def lex(text, keep_all: bool = False) -> Lexed:
    """Lex a program (str or bytes); ``keep_all`` keeps the words of plain lines too."""
    data = text.encode('utf-8') if isinstance(text, str) else bytes(text)
    return Lexed(data, keep_all)
