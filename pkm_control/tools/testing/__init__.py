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

Nothing here imports rclpy at import time: the plugin sets the ROS
environment first.
"""

from pkm_control.tools.testing.audit import (MotionAudit, audit_motion, contour_error,
                                             derivatives, following_error, lambda_range,
                                             tool_points)
from pkm_control.tools.testing.harness import (NodeProcess, RosClient, WaitTimeout, wait_for,
                                               wait_until)
from pkm_control.tools.testing.motion import Run, Verdict
from pkm_control.tools.testing.nodeset import NodeDied, NodeSet
from pkm_control.tools.testing.recorders import (JointRecording, JointSamples, Recording,
                                                 StatusRecording)

__all__ = ['NodeProcess', 'RosClient', 'WaitTimeout', 'wait_for', 'wait_until', 'NodeSet',
           'NodeDied', 'Verdict', 'Run', 'Recording', 'JointRecording', 'StatusRecording',
           'JointSamples', 'MotionAudit', 'audit_motion', 'contour_error', 'following_error',
           'lambda_range', 'derivatives', 'tool_points']
