"""The project's tests use the pkm_control pytest plugin, one harness for them and users.

The plugin (:mod:`pkm_control.tools.testing.plugin`) comes with the package
as its ``pytest11`` entry point: it gives the run its own ROS domain and log
folder before any test imports rclpy, and the node-set fixtures.  An
environment installed before that entry point existed gets the plugin
registered here instead (scripts/setup_venv.sh reinstalls it).

The designs' disk cache (:data:`pkm_control.design.sizing.CACHE_DIR_VARIABLE`)
is a folder of this run's, unless the caller names one: the suite, and the
nodes it starts, compute every design once per run and read nothing left
from outside it.
"""

import atexit
import os
import shutil
import tempfile

from pkm_control.design.sizing import CACHE_DIR_VARIABLE

if CACHE_DIR_VARIABLE not in os.environ:
    os.environ[CACHE_DIR_VARIABLE] = tempfile.mkdtemp(prefix='pkm_control_cache_')
    atexit.register(shutil.rmtree, os.environ[CACHE_DIR_VARIABLE], ignore_errors=True)


def pytest_configure(config):
    if not config.pluginmanager.has_plugin('pkm_control'):
        from pkm_control.tools.testing import plugin
        config.pluginmanager.register(plugin, 'pkm_control')
