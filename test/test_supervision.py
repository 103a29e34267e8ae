"""pkm-bringup's death policy, what a restarted ik_node must not do, and a node's stop.

The policy (:mod:`pkm_control.tools.supervision`): ik_node and view_node are
restarted, at most MAX_RESTARTS times within RESTART_WINDOW; the death of
trajectory_node or sim_axes_node stops the set.  test_end_to_end runs it
through pkm-bringup with the axes audited.  A restarted ik_node does not
know the motion its predecessor published: :class:`MotionWatch` keeps it
BUSY while the follower says that motion is moving or stopping.  The test
harness's verdict matching survives the restart (its sequence starts at 1
again).  No ROS traffic; one child process runs a node (run_node) whose
clean shutdown hangs: it must exit STOP_GRACE after SIGTERM all the same;
another ends its own process once shut down, its output flushed.
"""

import math
from types import SimpleNamespace

import pytest

from pkm_control.ros.ik_motion import STATUS_FRESH, MotionWatch
from pkm_control.tools.supervision import DEATH_POLICY, DeathAction, RestartBudget


def test_the_commanders_are_restarted_the_drive_side_stops_the_set():
    budget = RestartBudget(max_restarts=3, window=60.0)
    for name in ('ik_node', 'view_node'):
        action, reason = budget.decide(name, 0.0)
        assert action is DeathAction.RESTART and 'restarting' in reason
    for name in ('trajectory_node', 'sim_axes_node', 'a_node_nobody_named'):
        action, reason = budget.decide(name, 0.0)
        assert action is DeathAction.STOP_SET and 'stopping the others' in reason
    assert set(DEATH_POLICY) == {'ik_node', 'view_node', 'trajectory_node', 'sim_axes_node'}


def test_a_crash_loop_stops_the_set_and_old_deaths_are_forgotten():
    budget = RestartBudget(max_restarts=3, window=60.0)
    actions = [budget.decide('ik_node', t)[0] for t in (0.0, 1.0, 2.0)]
    assert actions == [DeathAction.RESTART] * 3
    action, reason = budget.decide('ik_node', 3.0)
    assert action is DeathAction.STOP_SET and '4 times within 60 s' in reason
    # Another node has its own count; a death a window later starts afresh.
    assert budget.decide('view_node', 3.0)[0] is DeathAction.RESTART
    later = RestartBudget(max_restarts=3, window=60.0)
    for t in (0.0, 1.0, 2.0):
        later.decide('ik_node', t)
    assert later.decide('ik_node', 62.5)[0] is DeathAction.RESTART


class _Clock:
    def __init__(self):
        self.now = 100.0

    def __call__(self):
        return self.now


def test_a_motion_this_ik_node_did_not_publish_keeps_it_busy_while_it_moves():
    clock = _Clock()
    watch = MotionWatch(clock)
    assert not watch.busy()
    # The follower plays what an ik_node before a restart published.
    for state in ('moving', 'stopping'):
        watch.on_state(state)
        assert watch.busy(), state
        assert 'did not publish' in watch.reason()
    # At rest on the path (a late window, a hold) or ended: a new plan starts there.
    for state in ('paused', 'idle', 'holding', 'fault'):
        watch.on_state(state)
        assert not watch.busy(), state
    # A status that stopped coming says nothing.
    watch.on_state('moving')
    clock.now += STATUS_FRESH + 0.1
    assert not watch.busy()


def test_its_own_motion_is_still_busy_until_its_planned_end():
    clock = _Clock()
    watch = MotionWatch(clock)
    watch.started(2.0)
    watch.on_state('idle')  # not yet moving: the planned end counts
    assert watch.busy() and 'planned end' in watch.reason()
    watch.on_state('moving')
    watch.on_state('idle')  # idle after moving ends it
    assert not watch.busy()


def test_a_first_message_the_follower_never_takes_counts_as_lost_after_the_timeout():
    from pkm_control.ros.ik_motion import DELIVERY_TIMEOUT
    clock = _Clock()
    watch = MotionWatch(clock)
    watch.started(1.0, first_end=0.75)  # a 1 s motion, its first message ending at 0.75 s
    t = 0.0
    while t < DELIVERY_TIMEOUT - 0.1:  # a restarted follower, idle at 10 Hz, never holds it
        watch.on_state('idle', 0, path_time_end=math.nan)
        assert watch.busy() and not watch.lost(), t  # busy past its planned end: not seen taken
        clock.now += 0.1
        t += 0.1
    clock.now += 0.2
    watch.on_state('idle', 0)
    assert watch.lost()
    watch.give_up()
    assert not watch.busy() and not watch.lost()


@pytest.mark.parametrize('state, path_time_end', [('moving', 0.75), ('idle', 0.75)],
                         ids=['moving', 'held'])
def test_a_first_message_seen_taken_is_never_lost(state, path_time_end):
    from pkm_control.ros.ik_motion import DELIVERY_TIMEOUT
    clock = _Clock()
    watch = MotionWatch(clock)
    watch.started(1.0, first_end=0.75)
    watch.on_state(state, 0, path_time_end=path_time_end)  # held: waiting for its start stamp
    clock.now += 2 * DELIVERY_TIMEOUT
    watch.on_state('idle', 0)
    assert not watch.lost()
    # A silent follower says nothing either way: no loss, and not busy after the planned end.
    other = MotionWatch(clock)
    other.started(1.0, first_end=0.75)
    other.on_state('idle', 0)
    clock.now += 2 * DELIVERY_TIMEOUT
    assert not other.lost() and not other.busy()


class _Statuses:
    """A StatusRecording's interface over a list of guard_status values."""

    def __init__(self):
        self.items = []

    def mark(self):
        return len(self.items)

    def values(self, start=0):
        return self.items[start:]

    def messages(self, start=0):
        return [SimpleNamespace(values=[SimpleNamespace(key=k, value=str(v))
                                        for k, v in item.items()], message='')
                for item in self.items[start:]]

    def last(self):
        return self.items[-1] if self.items else {}


def test_the_harness_hears_a_restarted_ik_node_whose_sequence_starts_again():
    from pkm_control.tools.testing.motion import MotionCommands

    class Host(MotionCommands):
        def check_alive(self):
            pass

        def where(self):
            return ''
    host = Host()
    host.guard_status = _Statuses()
    host.client = SimpleNamespace(resolve=lambda name: '/' + name)
    # The ik_node before the restart answered up to sequence 5.
    host.guard_status.items = [{'request': 'tool_target', 'sequence': s, 'verdict': 'accepted',
                                'code': 'OK'} for s in range(1, 6)]
    host.verdict_epoch = host.guard_status.mark()  # what NodeSet.restart('ik_node') does

    def answer():  # the restarted node's first verdict: sequence 1
        host.guard_status.items.append({'request': 'tool_target', 'sequence': 1,
                                        'verdict': 'rejected', 'code': 'BUSY'})
    verdict = host._verdict_after('tool_target', answer, timeout=2.0)
    assert not verdict.accepted and verdict.code == 'BUSY'


STUCK_NODE = '''
import sys, time
from rclpy.node import Node
from pkm_control.ros.common import run_node

class StuckNode(Node):
    def __init__(self):
        super().__init__('stuck_node')
        self.create_timer(0.05, lambda: None)
        print('spinning', flush=True)

    def destroy_node(self):
        time.sleep(60.0)  # a clean shutdown that never ends

sys.exit(run_node(StuckNode, 'stuck_node'))
'''


def test_a_node_whose_shutdown_hangs_exits_within_its_grace_after_sigterm(tmp_path):
    import os
    import signal
    import subprocess
    import sys
    import time

    from pkm_control.ros.common import EXIT_STUCK, STOP_GRACE
    script = tmp_path / 'stuck_node.py'
    script.write_text(STUCK_NODE)
    # Discovery off the network: this child needs no peer.
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    child = subprocess.Popen([sys.executable, str(script)], stdout=subprocess.PIPE,
                             stderr=subprocess.PIPE, text=True, env=env)
    try:
        assert child.stdout.readline().strip() == 'spinning'
        child.send_signal(signal.SIGTERM)
        sent = time.monotonic()
        _, err = child.communicate(timeout=STOP_GRACE + 10.0)
        took = time.monotonic() - sent
    finally:
        if child.poll() is None:
            child.kill()
            child.wait()
    assert child.returncode == EXIT_STUCK, err
    assert f'did not stop within {STOP_GRACE:g} s' in err
    assert STOP_GRACE - 0.5 <= took, took  # it waited for the clean shutdown first


ENDING_NODE = '''
import ctypes, sys
from rclpy.node import Node
from pkm_control.ros.common import run_node

class EndingNode(Node):
    def __init__(self):
        super().__init__('ending_node')
        print('spinning', flush=True)

    def destroy_node(self):
        # Output still buffered when the process ends: Python's (a pipe is
        # fully buffered) and C's (rcutils writes the console through stdio).
        sys.stdout.write('python: no newline, not flushed')
        ctypes.CDLL(None).printf(b'; C: no newline, not flushed')
        super().destroy_node()

run_node(EndingNode, 'ending_node')
print('not reached: run_node ends the process', flush=True)
'''


def test_a_node_ends_its_process_with_its_code_and_its_output_flushed(tmp_path):
    # run_node ends a node's process itself once the node is destroyed and the
    # context shut down (ros.common.end_process: no interpreter finalization).
    import os
    import signal
    import subprocess
    import sys

    script = tmp_path / 'ending_node.py'
    script.write_text(ENDING_NODE)
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    env.pop('PYTHONUNBUFFERED', None)  # it unbuffers C's stdio as well as Python's
    child = subprocess.Popen([sys.executable, str(script)], stdout=subprocess.PIPE,
                             stderr=subprocess.PIPE, text=True, env=env)
    try:
        assert child.stdout.readline().strip() == 'spinning'
        child.send_signal(signal.SIGINT)
        out, err = child.communicate(timeout=20.0)
    finally:
        if child.poll() is None:
            child.kill()
            child.wait()
    assert child.returncode == 0, err
    assert out == 'python: no newline, not flushed; C: no newline, not flushed', (out, err)
