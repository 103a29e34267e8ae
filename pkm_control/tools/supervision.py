"""What pkm-bringup does when a node of the set dies: the death policy, as data.

Plain Python (no ROS), so that the policy is read, tested and documented in
one place (README, Bring-up).  The choice per node follows from what its
death leaves behind:

* ``ik_node`` and ``view_node`` are **restarted**.  Neither commands the
  drives: without ik_node the trajectory node plays the windows it holds and
  stops on the path where the next one is missing (``WINDOW_LATE``, then
  ``paused``); the axes stand still.  A fresh ik_node plans from the
  measured position, so the operator can send the next program at once.
  The view draws; nothing depends on it.
* ``trajectory_node`` and ``sim_axes_node`` **stop the set**.  The trajectory
  node is what makes every stop jerk-limited: when it dies mid-path the
  drives lose their command stream and hold the last command (the simulated
  ones after ``command_timeout``), an abrupt end the operator must see, not
  one a restart hides.  The simulated axes are the machine: a restarted
  simulator would start again at its start position (a jump no real machine
  makes), and real drives (``--no-sim``) are not ours to restart.

A node restarted too often is a crash loop, not a glitch: more than
:data:`MAX_RESTARTS` deaths of one node within :data:`RESTART_WINDOW`
seconds stop the set as well.
"""

from __future__ import annotations

import collections
import enum

__all__ = ['DeathAction', 'DEATH_POLICY', 'MAX_RESTARTS', 'RESTART_WINDOW', 'RestartBudget']

# Deaths of one node within RESTART_WINDOW (s) that are still restarted; one
# more stops the set.  Three covers a node killed by hand or by a rare bug;
# a node that dies at every start would otherwise restart for ever.
MAX_RESTARTS = 3
RESTART_WINDOW = 60.0


class DeathAction(str, enum.Enum):
    """What pkm-bringup does when a node dies."""

    RESTART = 'restart'    # start it again with the same arguments; the others run on
    STOP_SET = 'stop_set'  # stop the others (commanders first, the axes last), exit NODE_DIED


# Node name -> action.  A node not named here stops the set (the safe default).
DEATH_POLICY = {
    'ik_node': DeathAction.RESTART,
    'view_node': DeathAction.RESTART,
    'trajectory_node': DeathAction.STOP_SET,
    'sim_axes_node': DeathAction.STOP_SET,
}

# Why, for the line pkm-bringup prints.
_WHY = {
    'ik_node': 'it commands nothing: the trajectory node stops on the path at the missing '
               'window and the axes hold',
    'view_node': 'it only draws',
    'trajectory_node': 'the drives hold their last command; a restart would hide the abrupt '
                       'end of the command stream',
    'sim_axes_node': 'the simulated machine is gone; a restart would start it at another '
                     'position',
}


class RestartBudget:
    """The restarts granted per node: at most ``max_restarts`` within ``window`` s."""

    def __init__(self, max_restarts: int = MAX_RESTARTS, window: float = RESTART_WINDOW):
        self.max_restarts = max_restarts
        self.window = window
        self._deaths = collections.defaultdict(collections.deque)

    def decide(self, name: str, now: float) -> tuple:
        """A death of node ``name`` at ``now`` (monotonic s): (DeathAction, reason)."""
        action = DEATH_POLICY.get(name, DeathAction.STOP_SET)
        why = _WHY.get(name, 'a node the policy does not name')
        if action is DeathAction.STOP_SET:
            return action, f'stopping the others ({why})'
        deaths = self._deaths[name]
        deaths.append(now)
        while deaths and deaths[0] < now - self.window:
            deaths.popleft()
        if len(deaths) > self.max_restarts:
            return (DeathAction.STOP_SET,
                    f'stopping the others: it died {len(deaths)} times within '
                    f'{self.window:g} s (at most {self.max_restarts} restarts)')
        return action, f'restarting it ({why}; restart {len(deaths)} of at most ' \
            f'{self.max_restarts} within {self.window:g} s)'
