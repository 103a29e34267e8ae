"""The lint of the whole tree, as ROS 2 packages run ament_flake8 / ament_pep257.

pycodestyle, pyflakes and pydocstyle (PEP 257) through ruff, configured in
ruff.toml; a finding fails the test with ruff's own report.
"""

import os
import shutil
import subprocess
import sys

import pytest

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _ruff():
    here = os.path.join(os.path.dirname(sys.executable), 'ruff')
    return here if os.path.exists(here) else shutil.which('ruff')


def test_ruff_finds_nothing():
    ruff = _ruff()
    if ruff is None:
        pytest.fail('ruff is not installed: pip install -e .[test] brings it')
    proc = subprocess.run([ruff, 'check', '--no-cache', '--output-format', 'concise', '.'],
                          cwd=REPO, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout + proc.stderr
