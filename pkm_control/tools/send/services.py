"""The node set's services as pkm-send calls them: the IK node's feed, reset, stop.

Each call waits for the service within the run's deadline and answers with
a :class:`~pkm_control.tools.send.codes.Failure` (None on success), so
that the run can stop with the right code and exit status.
"""

from __future__ import annotations

import time
from typing import Optional

from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters
from std_srvs.srv import Trigger

from pkm_control.contract import Service, TrajectoryState
from pkm_control.tools.send.codes import Failure, SendCode

__all__ = ['FEED_PARAMETER', 'NodeServices']

# The IK node's parameter that sets the tool speed along a path (m/s).
FEED_PARAMETER = 'feed_rate'
# Longest wait for the best-effort stop (s): Ctrl-C must not hang.
STOP_WAIT = 2.0


def _remaining(deadline: float, least: float) -> float:
    return max(deadline - time.monotonic(), least)


class NodeServices:
    """Calls the node set's services for one run.

    :param link: The run's :class:`~pkm_control.tools.send.session.Link`.
    :param out: Where to talk (:class:`~pkm_control.tools.send.progress.Output`).
    """

    def __init__(self, link, out):
        self.link = link
        self.out = out

    def _full_name(self, service: str) -> str:
        return self.link.node.resolve_service_name(service)

    def set_feed(self, feed: float, deadline: float) -> Optional[Failure]:
        """Set the IK node's feed_rate (m/s) through its standard parameter service."""
        node = self.link.node
        client = node.create_client(SetParameters, Service.IK_SET_PARAMETERS)
        service = self._full_name(Service.IK_SET_PARAMETERS)
        try:
            if not client.wait_for_service(timeout_sec=_remaining(deadline, 0.5)):
                return Failure.of(SendCode.NO_PARAMETER_SERVICE, f'{service} is not available')
            request = SetParameters.Request()
            request.parameters = [Parameter(name=FEED_PARAMETER, value=ParameterValue(
                type=ParameterType.PARAMETER_DOUBLE, double_value=float(feed)))]
            future = client.call_async(request)
            if not self.link.spin_until(future.done, _remaining(deadline, 2.0)):
                return Failure.of(SendCode.NO_PARAMETER_SERVICE, f'{service} did not answer')
            answer = future.result().results[0]
            if not answer.successful:
                return Failure.of(SendCode.FEED_REFUSED,
                                  f'the IK node refused {FEED_PARAMETER} {feed:.6g} m/s: '
                                  f'{answer.reason}')
            self.out.info(f'{FEED_PARAMETER} set to {feed:.6g} m/s')
            return None
        finally:
            node.destroy_client(client)

    def reset(self, state: str, deadline: float) -> Optional[Failure]:
        """``--reset``: leave holding or fault through the trajectory node's reset.

        :param state: The state the trajectory node is in, for the messages.
        :return: None once the node reports idle.
        """
        node = self.link.node
        client = node.create_client(Trigger, Service.TRAJECTORY_RESET)
        service = self._full_name(Service.TRAJECTORY_RESET)
        trajectory_node = service.rsplit('/', 1)[0]
        try:
            if not client.wait_for_service(timeout_sec=_remaining(deadline, 0.1)):
                return Failure.of(SendCode.NO_RESET_SERVICE, f'{service} is not available')
            future = client.call_async(Trigger.Request())
            if not self.link.spin_until(future.done, _remaining(deadline, 0.1)):
                return Failure.of(SendCode.NO_RESET_SERVICE, f'{service} did not answer')
            answer = future.result()
            if not answer.success:
                return Failure.of(SendCode.RESET_REFUSED,
                                  f'{trajectory_node} was {state} and refused the reset: '
                                  f'{answer.message}; nothing was sent')
            self.out.info(f'reset {trajectory_node} ({state}): {answer.message}')
            seen = len(self.link.trajectory)
            if not self.link.spin_until(lambda: self.link.state_seen(TrajectoryState.IDLE, seen),
                                        _remaining(deadline, 0.1)):
                return Failure.of(SendCode.RESET_NOT_IDLE,
                                  f'{trajectory_node} did not report idle after the reset')
            return None
        finally:
            node.destroy_client(client)

    def stop_motion(self) -> None:
        """Ask the trajectory node for its jerk-limited stop (best effort, 2 s)."""
        node = self.link.node
        client = node.create_client(Trigger, Service.TRAJECTORY_STOP)
        try:
            if client.wait_for_service(timeout_sec=STOP_WAIT):
                future = client.call_async(Trigger.Request())
                if self.link.spin_until(future.done, STOP_WAIT):
                    self.out.error(f'stop: {future.result().message or "requested"}')
                    return
            self.out.error(f'could not reach {Service.TRAJECTORY_STOP}')
        finally:
            node.destroy_client(client)
