"""Integration tests against the simulated axes: a pytest plugin and its harness.

The plugin (:mod:`~pkm_control.tools.testing.plugin`, installed as the
``pytest11`` entry point ``pkm_control``) gives the fixtures ``pkm_nodes``,
``pkm_node_set`` and ``pkm_client``; the names below are what a test uses
with them:

* harness: :class:`NodeProcess`, :class:`RosClient`, :func:`wait_for`,
  :func:`wait_until`, :class:`WaitTimeout`;
* node sets: :class:`NodeSet` (start, ready, stop, output, machine, record)
  with the motion helpers (send_target, send_path, run_path, wait_motion_end,
  stop_motion, reset, set_faults), :class:`Verdict`, :class:`Run`,
  :class:`NodeDied`;
* recordings: :class:`Recording`, :class:`JointRecording`,
  :class:`StatusRecording`, :class:`JointSamples`;
* audits (:mod:`~pkm_control.tools.testing.audit`, plain numpy):
  :func:`audit_motion`, :class:`MotionAudit`, :func:`contour_error`,
  :func:`following_error`, :func:`lambda_range`, :func:`derivatives`,
  :func:`tool_points`.

Importing this package or the plugin loads no rclpy: the plugin sets the
ROS environment first.
"""

import importlib

# Name -> module: imported on first use (PEP 562), because the plugin module
# is imported at pytest's start, before it sets the ROS environment, and the
# node-set modules import pkm-bringup, which imports rclpy.
_EXPORTS = {
    'NodeProcess': 'harness', 'RosClient': 'harness', 'WaitTimeout': 'harness',
    'wait_for': 'harness', 'wait_until': 'harness',
    'NodeSet': 'nodeset', 'NodeDied': 'nodeset',
    'Verdict': 'motion', 'Run': 'motion',
    'Recording': 'recorders', 'JointRecording': 'recorders', 'StatusRecording': 'recorders',
    'JointSamples': 'recorders',
    'MotionAudit': 'audit', 'audit_motion': 'audit', 'contour_error': 'audit',
    'following_error': 'audit', 'lambda_range': 'audit', 'derivatives': 'audit',
    'tool_points': 'audit',
}

__all__ = list(_EXPORTS)


def __getattr__(name):
    """The public names of the submodules, imported when first asked for."""
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f'module {__name__!r} has no attribute {name!r}')
    value = getattr(importlib.import_module(f'{__name__}.{module}'), name)
    globals()[name] = value
    return value


def __dir__():
    return sorted(set(globals()) | set(_EXPORTS))
