"""Setpoints only from the guard: whose joint_setpoints trajectory_node follows.

The trajectory node is paired with one IK node, ``setpoint_source``
(default ``ik_node`` in the trajectory node's own namespace; ``/ns/name``
names one elsewhere).  The installed rclpy (Jazzy, 7.1.6) hands a
subscription callback of two arguments a MessageInfo that holds
``source_timestamp``, ``received_timestamp``, ``publication_sequence_number``
and ``reception_sequence_number`` but not the publisher's gid, so one
message cannot be traced to the publisher that sent it.  The pairing is
therefore a property of the topic: a setpoint is followed only while every
publisher the ROS graph shows on ``joint_setpoints`` belongs to the paired
node.  While any other node publishes there, every setpoint is refused
(``UNPAIRED_SOURCE``, the reason naming the other publishers), the paired
node's as well, since the two cannot be told apart: the motion in progress
goes on until its windows run out (then it stops on its path, as for a late
window) and nothing new starts.  That fails safe: a stray planner, a test
tool or a second IK node left publishing stops new motion and says who it
is, instead of being chased.  A graph without any publisher (the sender's
endpoint not yet discovered) refuses too.

``setpoint_source`` ``'*'`` follows any publisher (a test rig driving the
node directly, an own planner): nothing then checks who sent the setpoints.
"""

from __future__ import annotations

from typing import Optional

from pkm_control.runtime.config import ANY_SOURCE

__all__ = ['SetpointSource', 'full_node_name']


def full_node_name(namespace: str, name: str) -> str:
    """'/ns/name' of a node name in a namespace ('/name' in the root)."""
    return f'{namespace.rstrip("/")}/{name}'


class SetpointSource:
    """The pairing of one trajectory node (see the module docstring).

    :param node: The trajectory node (an rclpy Node: its graph and namespace).
    :param topic: The setpoint topic as the node names it.
    :param source: ``setpoint_source``: a node name, ``/ns/name``, or ``'*'``.
    """

    def __init__(self, node, topic: str, source: str):
        self.node = node
        self.topic = node.resolve_topic_name(topic)
        self.any = source.strip() == ANY_SOURCE
        source = source.strip()
        self.source = '' if self.any else (
            source if source.startswith('/') else
            full_node_name(node.get_namespace(), source))

    def describe(self) -> str:
        """How the node is paired, for its start-up log."""
        if self.any:
            return f'{self.topic} followed from any publisher (setpoint_source {ANY_SOURCE!r})'
        return f'{self.topic} followed only while {self.source} is its only publisher'

    def refusal(self) -> Optional[str]:
        """Why a setpoint received now is not followed, or None (it is)."""
        if self.any:
            return None
        publishers = self.node.get_publishers_info_by_topic(self.topic)
        others = sorted({full_node_name(p.node_namespace, p.node_name) for p in publishers}
                        - {self.source})
        if others:
            return (f'{self.topic} is published by {", ".join(others)}, not only by the paired '
                    f'{self.source} (setpoint_source): a setpoint cannot be traced to its '
                    f'publisher, so none is followed until the others stop publishing')
        if not publishers:
            return (f'no publisher of {self.topic} is known yet (the paired {self.source} '
                    f'is not in the graph): not followed')
        return None
