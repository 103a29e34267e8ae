"""The runnable examples under examples/ run without ROS and print what they promise.

Each example runs as a subprocess in which rclpy and the ROS message
packages cannot be imported (their sys.modules entries are None, so any
``import rclpy`` raises ImportError), from the repository root; the test
checks the exit status and the lines that carry the example's point.
"""

import os
import re
import subprocess
import sys

import pytest

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
EXAMPLES = os.path.join(REPO, 'examples')
ROS_MODULES = ('rclpy', 'rcl_interfaces', 'builtin_interfaces', 'std_msgs', 'sensor_msgs',
               'geometry_msgs', 'trajectory_msgs', 'diagnostic_msgs')
# Block the ROS modules, then run the script as __main__ with its own argv.
WRAPPER = (
    'import runpy, sys\n'
    'for name in {modules!r}:\n'
    '    sys.modules[name] = None\n'
    'sys.argv = [{path!r}]\n'
    'runpy.run_path({path!r}, run_name="__main__")\n'
)


def run_without_ros(path, after=''):
    """Run the script at ``path`` with the ROS modules blocked, then the code ``after``."""
    source = WRAPPER.format(modules=ROS_MODULES, path=path) + after
    env = dict(os.environ, PYTHONPATH=REPO + os.pathsep + os.environ.get('PYTHONPATH', ''))
    return subprocess.run([sys.executable, '-c', source], cwd=REPO, env=env,
                          capture_output=True, text=True, timeout=120)


def test_rclpy_is_unavailable_in_the_wrapper():
    result = run_without_ros(os.devnull, 'import rclpy\n')
    assert result.returncode != 0
    assert 'ModuleNotFoundError: import of rclpy halted' in result.stderr, result.stderr


def test_every_example_is_tested():
    scripts = sorted(name for name in os.listdir(EXAMPLES) if name.endswith('.py'))
    assert scripts == sorted(EXPECTED)


EXPECTED = {
    '01_design.py': [
        r'^orthoglide, 1 m\^2 work area',
        r'^  dimensions +L0 = 2\.08\d\d m, L = 1\.06\d\d m, Drho = 1\.17\d\d m$',
        r'^  binding +Drho: lambda1 = 3 at rho = \(Drho, Drho\)$',
        r'^  work area +1\.0000 x 1\.0000 m = 1\.0000 m\^2 at 45\.00 deg$',
        r'^custom: alpha = \(50, 130\) deg, 0\.25 m\^2 square$',
        r'^  orthoglide: alpha=\(45\.0, 135\.0\) deg, L0=2\.0831 m',
    ],
    '02_check_path.py': [
        r'^square inside the work area: accepted, code OK$',
        r'^square past the work area: rejected, code OUTSIDE_WORK_AREA$',
        r'^  reason: sample \d+ on segment 1 .* is outside the work area',
    ],
    '03_time_path.py': [
        r'^72-gon, exact stops, 0\.1 m/s: code OK$',
        r'^  peak tool speed 0\.1000 m/s; 74 exact stops, 0 blended corners$',
        r'^  peak tool speed 0\.1000 m/s; 3 exact stops, 71 blended corners$',
        r'^  duration .* 0\.4950 m/s on the slowest segment '
        r'\(lowered by max_joint_velocity\[0\]\)$',
        r'^  \d+ setpoints; peak slider velocities 0\.4950, ',
    ],
}


@pytest.mark.parametrize('script', sorted(EXPECTED))
def test_example_runs_without_ros(script):
    result = run_without_ros(os.path.join(EXAMPLES, script))
    assert result.returncode == 0, result.stderr
    for pattern in EXPECTED[script]:
        assert re.search(pattern, result.stdout, re.MULTILINE), (pattern, result.stdout)

