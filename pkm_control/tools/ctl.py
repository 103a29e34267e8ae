"""pkm-ctl: the operator's commands to a running node set, one per call.

The PyPI build of ROS 2 has no ``ros2`` command line, so the services an
operator uses every day get a command here (each is a standard service or
parameter of a node, callable from any ROS client too):

    pkm-ctl status                 # trajectory, drives, last verdict, in position
    pkm-ctl home                   # sim_axes_node/home, then wait until homed
    pkm-ctl hold | resume          # feed hold on the path, and go on (resume also goes on
                                   # with a program paused at M0 / M1 / a tool change, or
                                   # re-plans a stopped one from its line: resume_program)
    pkm-ctl override 50            # feed override in % (0 to 150), at run time
    pkm-ctl stop | reset           # stop along the path (then holding); leave holding / fault

``--namespace`` addresses a node set in a namespace.  What a node answers
is printed (a refusal with its reason); see ``--help`` for the exit codes.
"""

from __future__ import annotations

import argparse
import sys
import time

import rclpy
from diagnostic_msgs.msg import DiagnosticStatus
from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
from std_srvs.srv import Trigger

from pkm_control.contract import (DriveHomingState, DriveKey, GuardKey, ProgramKey, Service,
                                  Topic, TrajectoryKey)
from pkm_control.ros.common import STATUS_QOS
from pkm_control.tools.exits import ExitCode, Interrupt, epilog

__all__ = ['main']


def _in_position(trajectory: dict) -> str:
    """'true', 'false' or '?', then each joint's flag when the status has them (n joints)."""
    text = trajectory.get(TrajectoryKey.IN_POSITION, '?')
    names = trajectory.get(TrajectoryKey.JOINT_NAMES, '').split()
    flags = trajectory.get(TrajectoryKey.IN_POSITION_JOINTS, '').split()
    if names and len(flags) == len(names):
        text += ' (' + ', '.join(f'{name} {"yes" if flag == "1" else "no"}'
                                 for name, flag in zip(names, flags)) + ')'
    return text

# The services each command calls, and what it says it did.
TRIGGERS = {
    'hold': Service.TRAJECTORY_HOLD,
    'resume': Service.TRAJECTORY_RESUME,
    'stop': Service.TRAJECTORY_STOP,
    'reset': Service.TRAJECTORY_RESET,
}
OVERRIDE_PARAMETER = 'feed_override'          # trajectory_node, a fraction in [0, 1.5]
OVERRIDE_SERVICE = 'trajectory_node/set_parameters'
OVERRIDE_MAX_PERCENT = 150.0
STATUS_WAIT = 4.0  # s: every node's status arrives within this (discovery included)
LATCH_WAIT = 0.3  # s: a discovered publisher's latched (transient local) status arrives by then
SERVICE_TIMEOUT = 10.0  # s
HOME_TIMEOUT = 120.0    # s: the search at homing_velocity can take a while
CTL_EXITS = (ExitCode.DONE, ExitCode.USAGE, ExitCode.REJECTED, ExitCode.FAULT,
             ExitCode.TIMEOUT, ExitCode.INTERRUPTED)
STATUS_TOPICS = (Topic.TRAJECTORY_STATUS, Topic.SIM_AXES_STATUS, Topic.GUARD_STATUS,
                 Topic.PROGRAM_STATUS)
# program_status states in which resume goes on with the program (ik_node/resume_program).
PROGRAM_RESUMABLE = ('paused', 'stopped')


class Operator:
    """One short-lived client node; each method is one command and returns its ExitCode."""

    def __init__(self, namespace: str, timeout: float):
        self.node = Node('pkm_ctl', namespace='/' + namespace.strip('/'))
        # An executor of its own, shut down before the node, as pkm-send
        # does: the global one kept the node through rclpy's shutdown.
        self.executor = SingleThreadedExecutor()
        self.executor.add_node(self.node)
        self.timeout = timeout
        self.statuses = {topic: None for topic in STATUS_TOPICS}
        for topic in STATUS_TOPICS:
            self.node.create_subscription(
                DiagnosticStatus, topic,
                lambda msg, topic=topic: self.statuses.__setitem__(topic, msg), STATUS_QOS)

    def close(self) -> None:
        """Take the node down (its executor first)."""
        self.executor.shutdown()
        self.node.destroy_node()

    def spin_until(self, predicate, timeout: float) -> bool:
        deadline = time.monotonic() + timeout
        while not predicate():
            if time.monotonic() >= deadline:
                return False
            self.executor.spin_once(timeout_sec=0.02)
        return True

    def call(self, service_type, name: str, request):
        """The response of ``name``, or None after saying why there is none."""
        client = self.node.create_client(service_type, name)
        full_name = self.node.resolve_service_name(name)
        try:
            if not client.wait_for_service(timeout_sec=self.timeout):
                print(f'pkm-ctl: {full_name} is not available (is the node set running?)',
                      file=sys.stderr)
                return None
            future = client.call_async(request)
            if not self.spin_until(future.done, self.timeout):
                print(f'pkm-ctl: {full_name} did not answer within {self.timeout:g} s',
                      file=sys.stderr)
                return None
            return future.result()
        finally:
            self.node.destroy_client(client)

    def trigger(self, command: str) -> ExitCode:
        service = TRIGGERS[command]
        if command == 'resume' and self._program_state() in PROGRAM_RESUMABLE:
            # A program paused at M0 / M1 / a tool change, or stopped: the
            # IK node goes on with it (a feed hold is the trajectory node's).
            service = Service.RESUME_PROGRAM
        response = self.call(Trigger, service, Trigger.Request())
        if response is None:
            return ExitCode.TIMEOUT
        print(f'{command}: {"done" if response.success else "refused"}: {response.message}')
        return ExitCode.DONE if response.success else ExitCode.REJECTED

    def override(self, percent: float) -> ExitCode:
        if not 0.0 <= percent <= OVERRIDE_MAX_PERCENT:
            print(f'pkm-ctl: override {percent:g} %: must be in [0, '
                  f'{OVERRIDE_MAX_PERCENT:g}] %', file=sys.stderr)
            return ExitCode.USAGE
        request = SetParameters.Request(parameters=[Parameter(
            name=OVERRIDE_PARAMETER, value=ParameterValue(
                type=ParameterType.PARAMETER_DOUBLE, double_value=percent / 100.0))])
        response = self.call(SetParameters, OVERRIDE_SERVICE, request)
        if response is None:
            return ExitCode.TIMEOUT
        result = response.results[0]
        print(f'override {percent:g} %: {"done" if result.successful else "refused"}'
              f'{": " + result.reason if result.reason else ""}')
        return ExitCode.DONE if result.successful else ExitCode.REJECTED

    def home(self) -> ExitCode:
        # A status from before the call says nothing about this homing.
        self.statuses[Topic.SIM_AXES_STATUS] = None
        response = self.call(Trigger, Service.SIM_AXES_HOME, Trigger.Request())
        if response is None:
            return ExitCode.TIMEOUT
        print(f'home: {"started" if response.success else "refused"}: {response.message}')
        if not response.success:
            return ExitCode.REJECTED
        ended = (DriveHomingState.HOMED.value, DriveHomingState.FAULT.value)
        if not self.spin_until(lambda: self._homing_state() in ended, self.timeout):
            print(f'pkm-ctl: not homed within {self.timeout:g} s (homing_state '
                  f'{self._homing_state() or "unknown"})', file=sys.stderr)
            return ExitCode.TIMEOUT
        values = self._values(Topic.SIM_AXES_STATUS)
        if self._homing_state() == DriveHomingState.FAULT.value:
            print(f'home: fault: {values.get(DriveKey.HOMING_FAULT, "")}')
            return ExitCode.FAULT
        print('home: homed')
        return ExitCode.DONE

    def status(self) -> ExitCode:
        # Discovery of this new process takes a moment, and one participant
        # can come seconds after the others (measured: up to 3 s, DDS's
        # periodic announcement, when the first ones were missed).  A topic
        # is settled once its status arrived, or LATCH_WAIT after its
        # publisher was discovered (it has published nothing: no verdict
        # yet); one without any publisher is waited for up to STATUS_WAIT
        # (then "no status": no simulated drives).  Earlier, a topic without
        # a publisher yet counted as absent at once: the drives' status was
        # reported missing while sim_axes_node ran.
        self.spin_until(lambda: self.statuses[Topic.TRAJECTORY_STATUS] is not None,
                        self.timeout)
        discovered = {}

        def settled(topic, msg):
            if msg is not None:
                return True
            if topic not in discovered and self.node.count_publishers(topic):
                discovered[topic] = time.monotonic()
            return topic in discovered and time.monotonic() - discovered[topic] >= LATCH_WAIT
        self.spin_until(lambda: all([settled(topic, msg) for topic, msg in self.statuses.items()]),
                        STATUS_WAIT)
        trajectory = self._values(Topic.TRAJECTORY_STATUS)
        drives = self._values(Topic.SIM_AXES_STATUS)
        verdict = self._values(Topic.GUARD_STATUS)
        if not (trajectory or drives or verdict):
            print('pkm-ctl: no status from the node set (is it running, in this namespace?)',
                  file=sys.stderr)
            return ExitCode.TIMEOUT
        rows = [
            ('trajectory', trajectory.get(TrajectoryKey.STATE, 'no status')),
            ('in position', _in_position(trajectory)),
            ('feed override', trajectory.get(TrajectoryKey.FEED_OVERRIDE, '?')),
            ('last fault', trajectory.get(TrajectoryKey.LAST_FAULT, '') or 'none'),
            ('drives', drives.get(DriveKey.HOMING_STATE, 'no status')),
            ('program', ' '.join(v for v in (
                self._values(Topic.PROGRAM_STATUS).get(ProgramKey.STATE, 'none'),
                ('line ' + self._values(Topic.PROGRAM_STATUS)[ProgramKey.LINE]
                 if ProgramKey.LINE in self._values(Topic.PROGRAM_STATUS) else ''),
                self._values(Topic.PROGRAM_STATUS).get(ProgramKey.PAUSE_REASON, '')) if v)),
            ('last verdict', ' '.join(v for v in (verdict.get(GuardKey.VERDICT, 'none'),
                                                   verdict.get(GuardKey.CODE, '')) if v)),
        ]
        for label, value in rows:
            print(f'{label:>14}: {value}')
        if self.statuses[Topic.GUARD_STATUS] is not None:
            print(f'{"":>14}  {self.statuses[Topic.GUARD_STATUS].message}')
        return ExitCode.DONE

    def _program_state(self) -> str:
        """program_status state ('' without one), once a published one has arrived."""
        # Waited for whole (discovery can take seconds, see status()): one
        # taken as absent after 0.5 s could send a resume to the wrong node.
        self.spin_until(lambda: self.statuses[Topic.PROGRAM_STATUS] is not None, STATUS_WAIT)
        return self._values(Topic.PROGRAM_STATUS).get(ProgramKey.STATE, '')

    def _values(self, topic: str) -> dict:
        msg = self.statuses[topic]
        return {} if msg is None else {kv.key: kv.value for kv in msg.values}

    def _homing_state(self) -> str:
        return self._values(Topic.SIM_AXES_STATUS).get(DriveKey.HOMING_STATE, '')


def main(argv=None) -> int:
    """Run one operator command; the process exit code."""
    parser = argparse.ArgumentParser(
        prog='pkm-ctl', description=__doc__.split('\n')[0],
        epilog=epilog(CTL_EXITS), formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--namespace', default='', help='namespace of the node set')
    parser.add_argument('--timeout', type=float, default=None,
                        help=f'limit for finding a service and for its answer (s); for home, '
                             f'the limit for homing too (default {SERVICE_TIMEOUT:g}, home '
                             f'{HOME_TIMEOUT:g})')
    commands = parser.add_subparsers(dest='command', required=True)
    commands.add_parser('status', help='trajectory state, drives, last verdict')
    commands.add_parser('home', help='home the drives and wait until homed')
    for command, service in TRIGGERS.items():
        commands.add_parser(command, help=f'call {service}')
    override = commands.add_parser('override', help='feed override in %% (0 to 150)')
    override.add_argument('percent', type=float)
    args = parser.parse_args(argv)
    timeout = args.timeout if args.timeout is not None else (
        HOME_TIMEOUT if args.command == 'home' else SERVICE_TIMEOUT)
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    Interrupt.install()
    operator = None
    try:
        operator = Operator(args.namespace, timeout)
        if args.command == 'status':
            code = operator.status()
        elif args.command == 'home':
            code = operator.home()
        elif args.command == 'override':
            code = operator.override(args.percent)
        else:
            code = operator.trigger(args.command)
    except (KeyboardInterrupt, RuntimeError) as exc:
        if not Interrupt.caused(exc):
            raise
        return ExitCode.INTERRUPTED
    finally:
        if operator is not None:
            operator.close()
        rclpy.try_shutdown()
    return code


if __name__ == '__main__':
    sys.exit(main())
