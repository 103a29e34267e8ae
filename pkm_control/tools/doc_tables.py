"""README's parameter and code tables, generated from the code that declares them.

Each table sits in README.md between ``<!-- BEGIN GENERATED: <name> -->`` and
``<!-- END GENERATED -->``; this module renders every one from the
parameter specs (:mod:`pkm_control.params`) and the code enums
(:class:`pkm_control.outcome.CodeEnum`), with the start values the shipped
``config/common.yaml`` sets.  ``test/test_readme.py`` fails when README and
the code disagree; ``python -m pkm_control.tools.doc_tables --write``
brings README up to date.
"""

from __future__ import annotations

import argparse
import difflib
import os
import re
import sys

import yaml

from pkm_control import contract
from pkm_control.kinematics import PointStatus, status_reason
from pkm_control.machine import JOINT_LIMIT_PARAMETERS, MACHINE_PARAMETERS
from pkm_control.outcome import CommonCode
from pkm_control.params import markdown_table
from pkm_control.planning import GUARD_PARAMETERS, GuardCode
from pkm_control.program import ProgramCode
from pkm_control.ros.common import config_file
from pkm_control.ros.ik_params import IK_NODE_PARAMETERS
from pkm_control.runtime.codes import FollowerCode
from pkm_control.runtime.config import OPTION_SPECS, PAIRING_SPECS, RATE_SPECS
from pkm_control.runtime.drives import DRIVE_PARAMETERS, DriveCode
from pkm_control.tools.exits import ExitCode
from pkm_control.tools.send.codes import SendCode
from pkm_control.tools.toolpath import ToolPathCode

__all__ = ['TABLES', 'render', 'update', 'main']

BEGIN = '<!-- BEGIN GENERATED: {} -->'
END = '<!-- END GENERATED -->'
_BLOCK = re.compile(r'(<!-- BEGIN GENERATED: (?P<name>[\w:-]+) -->\n)(?P<body>.*?)(' + END + ')',
                    re.S)
_SHARED = {spec.name for spec in JOINT_LIMIT_PARAMETERS}


def _start_values(node: str = None) -> dict:
    """What config/common.yaml sets for every node (/**) and for ``node``."""
    with open(config_file('common.yaml')) as stream:
        data = yaml.safe_load(stream)
    values = dict(data.get('/**', {}).get('ros__parameters', {}))
    for section in (node, f'/**/{node}') if node else ():
        values.update(data.get(section, {}).get('ros__parameters', {}))
    return values


def _code_table(enum_class) -> str:
    rows = ['| code | meaning |', '|---|---|']
    rows += [f'| `{name}` | {member.description.replace("|", chr(92) + "|")} |'
             for name, member in enum_class.__members__.items()]
    return '\n'.join(rows)


def _exit_table() -> str:
    rows = ['| exit | result | meaning |', '|---|---|---|']
    rows += [f'| {int(code)} | `{code.result}` | {code.description} |' for code in ExitCode]
    return '\n'.join(rows)


def _point_status_table() -> str:
    rows = ['| status | meaning |', '|---|---|']
    rows += [f'| `{status.name}` | {status_reason(status)} |' for status in PointStatus]
    return '\n'.join(rows)


def _key_list(namespace) -> str:
    """The keys a contract class names, in declaration order, as inline code."""
    keys = [value.replace('{joint}', '<j>') for name, value in vars(namespace).items()
            if name.isupper() and isinstance(value, str)]
    return ', '.join(f'`{key}`' for key in keys) + '.'


TABLES = {
    'params:machine': lambda: markdown_table(MACHINE_PARAMETERS + JOINT_LIMIT_PARAMETERS,
                                             _start_values()),
    'params:ik_node': lambda: markdown_table(
        [s for s in GUARD_PARAMETERS if s.name not in _SHARED] + list(IK_NODE_PARAMETERS),
        _start_values('ik_node')),
    'params:trajectory_node': lambda: markdown_table(RATE_SPECS + PAIRING_SPECS + OPTION_SPECS,
                                                     _start_values('trajectory_node')),
    'params:sim_axes_node': lambda: markdown_table(DRIVE_PARAMETERS,
                                                   _start_values('sim_axes_node')),
    'codes:common': lambda: _code_table(CommonCode),
    'codes:point_status': _point_status_table,
    'codes:guard': lambda: _code_table(GuardCode),
    'codes:follower': lambda: _code_table(FollowerCode),
    'codes:drives': lambda: _code_table(DriveCode),
    'codes:toolpath': lambda: _code_table(ToolPathCode),
    'codes:program': lambda: _code_table(ProgramCode),
    'codes:send': lambda: _code_table(SendCode),
    'exits': _exit_table,
    'keys:trajectory_status': lambda: _key_list(contract.TrajectoryKey),
    'keys:guard_status': lambda: _key_list(contract.GuardKey),
    'keys:sim_axes_status': lambda: _key_list(contract.DriveKey),
    'keys:ik_diagnostics': lambda: _key_list(contract.IkDiagnosticsKey),
    'keys:program_status': lambda: _key_list(contract.ProgramKey),
}


def render(text: str) -> str:
    """``text`` (README) with every generated block rendered anew.

    :raises KeyError: for a block whose name is not in :data:`TABLES`.
    """
    def block(match):
        return match.group(1) + TABLES[match.group('name')]() + '\n' + END
    return _BLOCK.sub(block, text)


def update(path: str, write: bool) -> str:
    """The unified diff between ``path`` and its rendering ('' if none); writes it if asked."""
    with open(path) as stream:
        old = stream.read()
    new = render(old)
    if write and new != old:
        with open(path, 'w') as stream:
            stream.write(new)
    return ''.join(difflib.unified_diff(old.splitlines(True), new.splitlines(True),
                                        path, path + ' (generated)'))


def main(argv=None) -> int:
    """Check README's generated tables (exit 1 on a difference) or rewrite them."""
    parser = argparse.ArgumentParser(prog='python -m pkm_control.tools.doc_tables',
                                     description=__doc__.splitlines()[0])
    parser.add_argument('readme', nargs='?', default=os.path.join(
        os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))),
        'README.md'))
    parser.add_argument('--write', action='store_true', help='rewrite the tables in place')
    args = parser.parse_args(argv)
    diff = update(args.readme, args.write)
    if diff and not args.write:
        sys.stdout.write(diff)
        return 1
    return 0


if __name__ == '__main__':
    sys.exit(main())
