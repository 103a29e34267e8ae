"""Tools for the operator, on top of the ROS nodes.

``bringup`` (pkm-bringup: start and supervise the node set), ``send``
(pkm-send: send a tool-path file and follow it), ``toolpath`` (the CSV and
G-code readers, no ROS), ``exits`` (the tools' exit statuses) and
``testing`` (the pytest plugin for integration tests).
"""
