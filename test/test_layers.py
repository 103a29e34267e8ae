"""The layering holds: nothing outside ros/ and tools/ needs ROS.

The kinematics core, design, planning and runtime are plain numpy (and
Ruckig) so that they can be used, tested and benchmarked without a ROS
installation.  Every core module is imported, one after the other, in one
fresh interpreter in which the ROS Python packages cannot be imported at
all (one interpreter, not one each: the same finding in a second, not 20).
"""

import ast
import importlib.util
import os
import pkgutil
import subprocess
import sys

import pytest

import pkm_control

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
ROS_LAYERS = ('pkm_control.ros', 'pkm_control.tools')
# Top-level packages that come with ROS 2 (rclpy and the message packages).
ROS_PACKAGES = ('rclpy', 'rcl_interfaces', 'builtin_interfaces', 'std_msgs', 'std_srvs',
                'geometry_msgs', 'nav_msgs', 'sensor_msgs', 'trajectory_msgs',
                'diagnostic_msgs', 'visualization_msgs', 'ament_index_python', 'rosidl_runtime_py')

BLOCKER = f'''
import importlib.abc, sys
class _NoRos(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name.split('.')[0] in {ROS_PACKAGES!r}:
            raise ImportError(f'{{name}} is not available (the test hides ROS)')
        return None
sys.meta_path.insert(0, _NoRos())
import importlib, traceback
failed = []
for module in sys.argv[1:]:
    try:
        importlib.import_module(module)
    except Exception:
        failed.append(module + ': ' + traceback.format_exc(limit=-2))
print('\\n'.join(failed), file=sys.stderr)
sys.exit(1 if failed else 0)
'''


def _modules():
    names = []
    for info in pkgutil.walk_packages(pkm_control.__path__, 'pkm_control.'):
        names.append(info.name)
    return sorted(names)


CORE_MODULES = [m for m in _modules() if not m.startswith(ROS_LAYERS)]


def test_the_layers_exist():
    names = set(_modules())
    for package in ('design', 'planning', 'runtime', 'ros', 'tools'):
        assert f'pkm_control.{package}' in names


def test_core_modules_import_without_ros():
    assert len(CORE_MODULES) > 20, CORE_MODULES
    proc = subprocess.run([sys.executable, '-c', BLOCKER, *CORE_MODULES], capture_output=True,
                          text=True, cwd=REPO)
    assert proc.returncode == 0, proc.stderr


def _imports(module):
    """(line, names) of every absolute import in ``module``, deferred ones inside functions too.

    ``from a.b import c`` names ``a.b`` and ``a.b.c``.
    """
    path = importlib.util.find_spec(module).origin
    tree = ast.parse(open(path).read(), path)
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            yield node.lineno, [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            yield node.lineno, [node.module] + [f'{node.module}.{a.name}' for a in node.names]


@pytest.mark.parametrize('module', CORE_MODULES)
def test_module_names_no_ros_package(module):
    # Also deferred imports inside functions: a core module may not reach for ROS at all.
    for line, names in _imports(module):
        roots = {name.split('.')[0] for name in names}
        assert not roots & set(ROS_PACKAGES), f'{module}:{line} imports {sorted(roots)}'


# The shared core that every concern builds on imports none of them (the
# machine module builds presets from the design, one way).
SHARED_CORE = ('pkm_control.kinematics', 'pkm_control.interpolation', 'pkm_control.outcome',
               'pkm_control.contract', 'pkm_control.params')
CONCERNS = ('pkm_control.design', 'pkm_control.planning', 'pkm_control.runtime',
            'pkm_control.ros', 'pkm_control.tools')


@pytest.mark.parametrize('module', SHARED_CORE)
def test_the_shared_core_imports_no_concern(module):
    for line, names in _imports(module):
        for name in names:
            assert not name.startswith(CONCERNS), f'{module}:{line} imports {name}'
