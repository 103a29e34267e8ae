"""pkm-send: send a tool-path file to a running node set and follow it to the end.

    pkm-send examples/square.csv
    pkm-send part.nc --namespace cell1 --feed 0.02 --plot run.png --json

Reads FILE (CSV of x, y in metres, or the G-code subset of
:mod:`pkm_control.tools.toolpath`), sets the IK node's ``feed_rate``
through its standard parameter service when the file programs a feed
(``--feed`` overrides, in m/s), publishes the polyline as a nav_msgs/Path
on ``tool_path``, and waits for the guard's verdict on ``guard_status``.
A rejection prints the code, the reason and the line of the file that
holds the offending segment.  While the path runs, a progress bar on
stderr shows the distance done, the tool speed, lambda and the trajectory
state; at the end a summary gives the time, the path length, the contour
error (distance of the measured tool point, direct kinematics of the
measured joints as the IK node publishes it on ``tool_state``, to the
commanded polyline), the largest following error and the lambda range met.

Lambda comes from ``tool_state/metrics``, the state, progress and
following error (its running ``following_error_max`` too) from
``trajectory_status``.  The path is done when trajectory_status has gone
``moving`` after the verdict and then ``idle``; the final position is
read once trajectory_status says ``in_position`` (the drives settle after
the command has ended; the node faults with SETTLE_TIMEOUT if they do
not), or, from a node that does not report it, once the tool has come to
rest (:func:`~pkm_control.tools.send.report.rest_start`).

The exit status is a :class:`pkm_control.tools.exits.ExitCode`, the
``code`` of an early end a :class:`~pkm_control.tools.send.codes.SendCode`
(or the guard's, or the tool-path reader's).

Modules: :mod:`~.cli` (command line, the printed result),
:mod:`~.session` (the rclpy node and the run up to the verdict),
:mod:`~.program` (a part program on ``tool_program``, followed on ``program_status``),
:mod:`~.follow` (the motion to its end), :mod:`~.services` (feed, reset,
stop), :mod:`~.report` (record, summary, JSON result, plot; no ROS),
:mod:`~.progress` (stderr), :mod:`~.record` (``--record`` to MCAP),
:mod:`~.codes` (codes and failures).  This package's import does not
load rclpy: :func:`status_values` (no ROS) is here for other readers of
the node set's statuses.
"""

from pkm_control.tools.send.report import status_values

__all__ = ['status_values']
