"""pkm-send's command line: arguments, the file, the feed, and what is printed at the end.

The run itself is :func:`pkm_control.tools.send.session.run_ros`; this
module reads the tool-path file (a file error exits before ROS starts),
chooses the feed, and prints the result: the summary on stdout, or with
``--json`` one JSON object (:meth:`~pkm_control.tools.send.report.RunReport.document`).
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import math
import sys

from pkm_control.program import ProgramError, interpret
from pkm_control.tools.exits import ExitCode, Interrupt, epilog
from pkm_control.tools.send.codes import Failure, FileFailure, SendCode
from pkm_control.tools.send.progress import Output
from pkm_control.tools.send.report import RunReport, format_summary
from pkm_control.tools.send.session import DEFAULT_MOTION_TIMEOUT, run_ros
from pkm_control.tools.toolpath import (DEFAULT_CHORD_TOLERANCE, GCODE_EXTENSIONS,
                                        ToolPathCode, ToolPathError, path_feed, read_toolpath)

__all__ = ['SEND_EXIT_CODES', 'build_parser', 'main']

# The exit statuses pkm-send gives (the others are pkm-bringup's).
SEND_EXIT_CODES = (ExitCode.DONE, ExitCode.USAGE, ExitCode.REJECTED, ExitCode.FAULT,
                   ExitCode.TIMEOUT, ExitCode.INTERRUPTED)
# What the optional extras need: (option, modules, how to install).
EXTRAS = (('plot', ('matplotlib',), '--plot needs matplotlib (pip install .[plot])'),
          ('record', ('mcap', 'mcap_ros2'),
           '--record needs mcap-ros2-support (pip install .[record])'))


def build_parser() -> argparse.ArgumentParser:
    """pkm-send's argument parser."""
    parser = argparse.ArgumentParser(
        prog='pkm-send',
        description='Send a tool path (CSV of x,y in metres, or G-code) to a running '
                    'pkm_control node set and follow it to the end.',
        epilog=epilog(SEND_EXIT_CODES) + ' (Ctrl-C stops the motion)')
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
    parser.add_argument('--as-path', action='store_true',
                        help='send a G-code file as a 2D tool path (tool_path, one feed, the '
                        'subset of README "Sending tool paths") instead of as a part program '
                        'on tool_program')
    parser.add_argument('--start-line', type=int, default=1, metavar='N',
                        help='part program: run from file line N, the modal state of the '
                        'lines before restored (sets ik_node program_start_line; default 1)')
    parser.add_argument('--optional-stop', action=argparse.BooleanOptionalAction,
                        default=None, help='part program: M1 pauses (sets ik_node '
                        'optional_stop; default: as the node has it)')
    parser.add_argument('--auto-resume', type=float, metavar='S',
                        help='part program: resume a pause (M0, M1, tool change) by itself '
                        'after S seconds instead of waiting for pkm-ctl resume')
    parser.add_argument('--plot', metavar='PNG', help='write commanded vs executed path and '
                        'contour error to this PNG (needs matplotlib)')
    parser.add_argument('--record', metavar='MCAP', help='record the run to an MCAP file '
                        '(needs mcap-ros2-support: pip install .[record])')
    return parser


def _check_args(parser: argparse.ArgumentParser, args) -> None:
    """Refuse (exit 2) what argparse's types cannot: signs, NaN, missing extras."""
    if args.feed is not None and not (math.isfinite(args.feed) and args.feed > 0.0):
        parser.error(f'--feed must be > 0 m/s, got {args.feed}')
    if not (math.isfinite(args.chord_tolerance) and args.chord_tolerance > 0.0):
        parser.error(f'--chord-tolerance must be > 0 m, got {args.chord_tolerance}')
    for name in ('timeout', 'connect_timeout', 'verdict_timeout'):
        value = getattr(args, name)
        if value is not None and not (math.isfinite(value) and value > 0.0):
            parser.error(f'--{name.replace("_", "-")} must be > 0 s, got {value}')
    if args.start_line < 1:
        parser.error(f'--start-line must be >= 1, got {args.start_line}')
    if args.auto_resume is not None and not (math.isfinite(args.auto_resume)
                                             and args.auto_resume >= 0.0):
        parser.error(f'--auto-resume must be >= 0 s, got {args.auto_resume}')
    for option, modules, why in EXTRAS:
        if getattr(args, option) and any(importlib.util.find_spec(m) is None
                                         for m in modules):
            parser.error(why)


def _feed(path, options, out: Output):
    """(feed in m/s or None, where it comes from): --feed, else the file's lowest F."""
    choice = path_feed(path)
    if options.feed is not None:
        return options.feed, '--feed'
    if choice.feed_rate is not None:
        if choice.warning:
            out.error(f'warning: {choice.warning}')
        return choice.feed_rate, 'the file'
    return None, None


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
    report = RunReport(options.file)
    if _is_program(options):
        for given, name in ((options.plot, '--plot'), (options.feed, '--feed')):
            if given is not None:
                parser.error(f'{name} is for tool paths (a part program has its own F '
                             f'words and the rapid rate): add --as-path')
        return _send_program(options, out, report, ros_args)
    try:
        path = read_toolpath(options.file, options.format, options.chord_tolerance)
    except ToolPathError as exc:
        out.error(str(exc))
        report.failure = FileFailure(exc.code, exc.reason, ExitCode.USAGE, exc.line, exc.word)
        return _finish(out, report)
    feed, feed_source = _feed(path, options, out)
    out.info(f'{path.source}: {len(path)} points, {path.length:.4f} m'
             + (f', feed {feed:.6g} m/s from {feed_source}' if feed is not None
                else ', no feed programmed: the IK node\'s feed_rate applies'))
    try:
        run_ros(path, feed, options, out, report, ros_args)
    except (KeyboardInterrupt, RuntimeError) as exc:
        if not Interrupt.caused(exc):
            raise
        report.failure = report.failure or Failure.of(SendCode.INTERRUPTED, 'interrupted')
    return _finish(out, report)


def _is_program(options) -> bool:
    """A G-code file goes to the controller's interpreter unless --as-path says otherwise."""
    if options.as_path or options.format == 'csv':
        return False
    return options.format == 'gcode' or options.file.lower().endswith(GCODE_EXTENSIONS)


def _send_program(options, out: Output, report: RunReport, ros_args) -> int:
    """Send the file as a part program (tool_program) and follow it."""
    from pkm_control.tools.send.program import run_program
    try:
        with open(options.file, encoding='utf-8') as handle:
            text = handle.read()
    except (OSError, UnicodeDecodeError) as exc:
        out.error(f'{options.file}: {exc}')
        report.failure = FileFailure(ToolPathCode.FILE_ERROR.value, str(exc), ExitCode.USAGE)
        return _finish(out, report)
    # The words are checked here first, so that a file error exits 2 before
    # ROS starts, as a tool path's does; the controller interprets the
    # program again with its own tables (work offsets, tool lengths).
    try:
        interpret(text, options.file, start_line=options.start_line)
    except ProgramError as exc:
        out.error(str(exc))
        report.failure = FileFailure(exc.code.value, exc.reason, ExitCode.USAGE, exc.line,
                                     exc.word)
        return _finish(out, report)
    try:
        run_program(text, options.file, options, out, report, ros_args)
    except (KeyboardInterrupt, RuntimeError) as exc:
        if not Interrupt.caused(exc):
            raise
        report.failure = report.failure or Failure.of(SendCode.INTERRUPTED, 'interrupted')
    return _finish(out, report)


def _finish(out: Output, report: RunReport) -> int:
    """Print the result (JSON or the summary) and give the exit code."""
    out.finish_bar()
    if out.as_json:
        print(json.dumps(report.document(), sort_keys=True), flush=True)
    elif report.summary is not None:
        from pkm_control.tools.send.program import ProgramSummary, format_program_summary
        print(format_program_summary(report.summary) if isinstance(report.summary,
                                                                    ProgramSummary)
              else format_summary(report.summary), flush=True)
    return int(report.exit_code)
