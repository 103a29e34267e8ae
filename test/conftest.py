"""The project's tests use the pkm_control pytest plugin, one harness for them and users.

The plugin (:mod:`pkm_control.tools.testing.plugin`) comes with the package
as its ``pytest11`` entry point: it gives the run its own ROS domain and log
folder before any test imports rclpy, and the node-set fixtures.  An
environment installed before that entry point existed gets the plugin
registered here instead (scripts/setup_venv.sh reinstalls it).
"""


def pytest_configure(config):
    if not config.pluginmanager.has_plugin('pkm_control'):
        from pkm_control.tools.testing import plugin
        config.pluginmanager.register(plugin, 'pkm_control')
