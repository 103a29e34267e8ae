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
is, instead of being chased.

Discovery is not instant: a publisher's endpoint can be in the graph before
its node's name is (rmw reports ``_NODE_NAME_UNKNOWN_`` until the node's
discovery information arrives), or not yet in it at all when its first
message is.  Those answers are *pending*, not refusals: the trajectory node
holds such setpoints, in order, and asks again each control cycle for up to
:data:`PAIRING_GRACE` before it refuses them (a fresh pair's first motion,
refused for a name not yet resolved, was a stop at start-up).

``setpoint_source`` ``'*'`` follows any publisher (a test rig driving the
node directly, an own planner): nothing then checks who sent the setpoints.
"""

from __future__ import annotations

from typing import NamedTuple, Optional

from pkm_control.runtime.config import ANY_SOURCE

__all__ = ['MAX_PENDING_SETPOINTS', 'PAIRING_GRACE', 'Pairing', 'SetpointSource', 'full_node_name']

#: How long (s) a setpoint waits for the graph to name its publisher (one
#: participant can be discovered up to 3 s after the others: DDS announcements).
PAIRING_GRACE = 4.0

#: How many such setpoints are held at most (the next ones are refused).
MAX_PENDING_SETPOINTS = 64

#: What rmw reports for a node whose discovery information has not arrived.
UNKNOWN_NAME = '_NODE_NAME_UNKNOWN_'


class Pairing(NamedTuple):
    """Whether a setpoint received now is followed.

    ``reason`` is None when it is; otherwise why not, and ``pending`` says
    whether the graph may still change the answer (unresolved names, no
    publisher yet) or a named stranger publishes (a refusal).
    """

    reason: Optional[str] = None
    pending: bool = False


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

    def check(self) -> Pairing:
        """Whether a setpoint received now is followed (see :class:`Pairing`)."""
        if self.any:
            return Pairing()
        publishers = self.node.get_publishers_info_by_topic(self.topic)
        names = {full_node_name(p.node_namespace, p.node_name) for p in publishers
                 if p.node_name != UNKNOWN_NAME}
        others = sorted(names - {self.source})
        if others:
            return Pairing(f'{self.topic} is published by {", ".join(others)}, not only by the '
                           f'paired {self.source} (setpoint_source): a setpoint cannot be traced '
                           f'to its publisher, so none is followed until the others stop '
                           f'publishing')
        if not publishers:
            return Pairing(f'no publisher of {self.topic} is known (the paired {self.source} '
                           f'is not in the graph): not followed', pending=True)
        if any(p.node_name == UNKNOWN_NAME for p in publishers):
            return Pairing(f'a publisher of {self.topic} has no name in the graph (its node is '
                           f'not discovered yet): not followed until it is {self.source}',
                           pending=True)
        return Pairing()

    def refusal(self) -> Optional[str]:
        """Why a setpoint received now is not followed, or None (it is)."""
        return self.check().reason
