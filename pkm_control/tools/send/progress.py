"""Where pkm-send talks: information, errors and the progress bar on stderr.

Results go to stdout (:mod:`pkm_control.tools.send.cli`); everything a
person watches goes to stderr, so that ``--json`` output stays one clean
line.  A terminal gets a live bar, a log a progress line every 2 s.
"""

from __future__ import annotations

import sys
import time

from pkm_control.tools.send.report import RunRecord

__all__ = ['progress_line', 'Output']

# Seconds between two progress lines: a terminal's bar, a log's line.
TTY_PERIOD = 0.1
LOG_PERIOD = 2.0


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


class Output:
    """Information and progress on stderr (``quiet`` keeps only errors)."""

    def __init__(self, quiet: bool, as_json: bool):
        self.quiet = quiet
        self.as_json = as_json
        self.tty = sys.stderr.isatty()
        self._last_progress = 0.0
        self._bar_shown = False

    def info(self, text: str) -> None:
        """An information line (not with ``--quiet``)."""
        if not self.quiet:
            self._clear_bar()
            print(f'pkm-send: {text}', file=sys.stderr, flush=True)

    def error(self, text: str) -> None:
        """An error or warning line, always shown."""
        self._clear_bar()
        print(f'pkm-send: {text}', file=sys.stderr, flush=True)

    def progress(self, record: RunRecord, force: bool = False) -> None:
        """The progress line, at most once a period unless ``force``."""
        if self.quiet:
            return
        now = time.monotonic()
        period = TTY_PERIOD if self.tty else LOG_PERIOD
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
        """End the live bar's line, so that what follows starts on its own."""
        if self._bar_shown:
            sys.stderr.write('\n')
            sys.stderr.flush()
            self._bar_shown = False
