"""Fault campaign: feedback faults, a stalled axis and each node killed, mid-path.

Starts the orthoglide node set on simulated axes (the test plugin's
:class:`~pkm_control.tools.testing.NodeSet`), and for every case sends a
tool path (the 0.3 m square at 0.1 m/s, some 13 s), injects the fault about
a second into the motion, and judges from outside:

* **handled**: the case ends in a stop (trajectory_status ``fault``, or
  ``paused`` on the path for a missing window) or a hold of the drives,
  with the cause reported (``last_fault`` / ``pause_code`` naming the
  expected code), or, for a fault the controller rides out, the path done;
  every recorded ``joint_commands`` sample from the injection on keeps the
  joint limits (velocity, acceleration and jerk by finite differences of
  the commands, +2 %); the measured sliders (``joint_states``) stop and
  stay still, never faster than the velocity limit +20 % (but for the first
  50 ms of the delayed feedback, whose onset steps the reported positions
  back by the delay's travel: a jump of the report, not of a slider).
* **recovered**: the fault cleared (``sim_axes_node/reset_faults``) or the
  killed node restarted (the simulator where the mechanism stood), then
  ``trajectory_node/reset`` when holding or in fault, then a new part
  program on ``tool_program`` runs to ``done``.

    .venv/bin/python bench/fault_campaign.py [--case NAME ...] [--machine orthoglide]

Prints one line per case and ``tried / handled / recovered``; exits 1 if a
case was not handled or did not recover.  Takes a few minutes; not part of
the test suite.
"""

import argparse
import hashlib
import itertools
import os
import sys
import time
from dataclasses import dataclass, field

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, REPO)
if not os.environ.get('ROS_DOMAIN_ID'):  # one no other run on the host holds
    from pkm_control.tools.testing.plugin import claim_ros_domain  # noqa: E402
    os.environ['ROS_DOMAIN_ID'] = str(claim_ros_domain(101, 200))

from pkm_control.tools.testing.plugin import isolate_ros_environment  # noqa: E402

isolate_ros_environment()

import numpy as np  # noqa: E402

from pkm_control.contract import ProgramKey, Topic, TrajectoryKey  # noqa: E402
from pkm_control.machine import preset_names  # noqa: E402
from pkm_control.tools.send import status_values  # noqa: E402
from pkm_control.tools.testing import NodeSet, derivatives, wait_for  # noqa: E402

SQUARE = os.path.join(REPO, 'examples', 'square.csv')
FEED = 0.1              # m/s: the square takes some 13 s, longer than ik_node's window lead
INJECT_AFTER = 1.0      # s of motion before the fault
LIMIT_SLACK = 1.02      # the follower's own check allows +1 %
SPEED_SLACK = 1.2       # measured sliders: the drive's overshoot on a stop
STILL_BAND = 1e-5       # m: sliders this still over STILL_WINDOW are at rest
STILL_WINDOW = 0.3      # s
END_TIMEOUT = 30.0      # s from the injection to the end of the case
_RUNS = itertools.count(1)
DUMP = os.environ.get('PKM_FAULTS_DUMP', '')  # a folder: each case's recordings, for a look
# The recovery program: two moves in the square's corner, mm.
PROGRAM = 'G21 G90\nG1 X300 Y250 F3000\nG1 X350 Y300\nG1 X300 Y250\nM2\n'


@dataclass
class Case:
    """One fault: how it is injected and how it may end.

    ``faults``: sim_axes_node fault parameters; ``kill``: a node to SIGKILL;
    ``ends``: accepted (state, code) ends, code '' for a path done;
    ``feedback``: False if no joint_states come while the fault lasts (the
    rest is then judged on the commands, and on the sliders once it is cleared);
    ``speed_after``: s of joint_states after the injection left out of the
    measured-speed check, where the fault itself steps what is reported.
    """

    name: str
    faults: dict = field(default_factory=dict)
    kill: str = ''
    ends: tuple = ()
    feedback: bool = True
    speed_after: float = 0.0


CASES = (
    Case('frozen feedback', {'fault_frozen_feedback': True},
         ends=(('fault', 'FOLLOWING_ERROR'),)),
    Case('dropped feedback', {'fault_feedback_dropped': True},
         ends=(('fault', 'FEEDBACK_TIMEOUT'),), feedback=False),
    # The delay's onset steps the reported positions 0.2 s of travel back
    # within one sample (the values get old, their time does not:
    # runtime/drives/feedback.py): a jump of the report, not of a slider.
    Case('delayed feedback 0.2 s', {'fault_feedback_delay': 0.2},
         ends=(('fault', 'FOLLOWING_ERROR'), ('idle', '')), speed_after=0.05),
    Case('lossy feedback 50 %', {'fault_drop_fraction': 0.5}, ends=(('idle', ''),)),
    Case('lossy feedback 99.9 %', {'fault_drop_fraction': 0.999},
         ends=(('fault', 'FEEDBACK_TIMEOUT'),), feedback=False),
    Case('stalled axis rho1', {'fault_stalled_joint': 'rho1'},
         ends=(('fault', 'FOLLOWING_ERROR'),)),
    Case('ik_node killed', kill='ik_node', ends=(('paused', 'WINDOW_LATE'),)),
    Case('trajectory_node killed', kill='trajectory_node', ends=(('hold', ''),)),
    Case('sim_axes_node killed', kill='sim_axes_node', ends=(('fault', 'FEEDBACK_TIMEOUT'),),
         feedback=False),
)


def limits(cell):
    values = cell.client.get_parameters('trajectory_node', [
        'max_joint_velocity', 'max_joint_acceleration', 'max_joint_jerk'])
    return tuple(np.array(values[k], float) for k in (
        'max_joint_velocity', 'max_joint_acceleration', 'max_joint_jerk'))


def command_excess(samples, vmax, amax, jmax) -> str:
    """'' if the commands keep the limits (finite differences), else what passed which."""
    if len(samples) < 4:
        return ''
    velocity, _, _ = derivatives(samples.stamps, samples.positions)
    # The commands' velocities, differenced: one order better conditioned than positions.
    acceleration, jerk, _ = derivatives(samples.stamps, samples.velocities)
    excess = []
    for what, values, limit in (('velocity', velocity, vmax), ('acceleration', acceleration,
                                                                 amax), ('jerk', jerk, jmax)):
        peak = np.abs(values).max(axis=0)
        for j, (p, m) in enumerate(zip(peak, limit)):
            if p > m * LIMIT_SLACK:
                excess.append(f'joint {j} {what} {p:.4g} > {m:g}')
    return ', '.join(excess)


def at_rest(samples) -> bool:
    if len(samples) < 2 or samples.stamps[-1] - samples.stamps[0] < STILL_WINDOW:
        return False
    recent = samples.positions[samples.stamps >= samples.stamps[-1] - STILL_WINDOW]
    return float(np.ptp(recent, axis=0).max()) <= STILL_BAND


def trajectory_end(values, case, start_state_ok):
    """The (state, code) the trajectory node's statuses show as an end, or None."""
    for v in values:
        state = v.get(TrajectoryKey.STATE)
        if state == 'fault':
            return 'fault', str(v.get(TrajectoryKey.FAULT_CODE, ''))
        if state == 'paused' and v.get(TrajectoryKey.PAUSE_CODE):
            return 'paused', str(v.get(TrajectoryKey.PAUSE_CODE))
        if state == 'idle' and start_state_ok():
            return 'idle', ''
        if state == 'holding':
            return 'holding', ''
    return None


def run_program(cell, text=PROGRAM, timeout=60.0) -> str:
    """Publish a part program on tool_program; '' once its program_status says done."""
    # Its own program_id: a 'done' of an earlier run (transient local) is not this one's.
    text = f'(recovery {next(_RUNS)} at {time.time():.6f})\n' + text
    from diagnostic_msgs.msg import DiagnosticStatus
    from std_msgs.msg import String

    from pkm_control.ros.common import STATUS_QOS
    program_id = hashlib.sha256(text.encode()).hexdigest()[:16]
    statuses = cell.client.recorder(DiagnosticStatus, Topic.PROGRAM_STATUS, STATUS_QOS)
    publisher = cell.client.publisher(String, Topic.TOOL_PROGRAM)
    time.sleep(0.3)  # the transient-local history of earlier runs arrives first
    start = len(statuses)
    publisher.publish(String(data=text))
    seen = []

    def ended():
        for msg in statuses[start:]:
            values = status_values(msg)
            if values.get(ProgramKey.PROGRAM_ID) != program_id:
                continue
            seen.append(values.get(ProgramKey.STATE))
            if values.get(ProgramKey.STATE) in ('done', 'rejected', 'stopped'):
                return True
        return False
    try:
        if not wait_for(ended, timeout, 0.05):
            return f'no end of the program within {timeout:g} s (states {seen[-3:]})'
        last = [status_values(m) for m in statuses[start:]
                if status_values(m).get(ProgramKey.PROGRAM_ID) == program_id][-1]
        if last.get(ProgramKey.STATE) != 'done':
            trajectory = cell.trajectory_status.last()
            return f'program {last.get(ProgramKey.STATE)}: {last.get(ProgramKey.CODE)} ' \
                f'{last.get(ProgramKey.PAUSE_REASON, "")} (trajectory ' \
                f'{trajectory.get(TrajectoryKey.STATE)}: ' \
                f'{trajectory.get(TrajectoryKey.LAST_FAULT, "")})'
        return ''
    finally:
        cell.client.node.destroy_publisher(publisher)


def prepare(cell) -> str:
    """A clean start for the next case, whatever the last one left: '' or why not."""
    cell.reset_faults()
    if cell.trajectory_status.last().get(TrajectoryKey.STATE) in ('holding', 'fault'):
        return reset_trajectory(cell)
    return ''


def reset_trajectory(cell) -> str:
    """~/reset (retried while the feedback is not fresh yet), then idle: '' or why not."""
    answer = None
    for _ in range(20):
        answer = cell.reset()
        if answer.success:
            break
        time.sleep(0.25)
    if not answer.success:
        return f'~/reset refused: {answer.message}'
    if not wait_for(lambda: cell.trajectory_status.last().get(TrajectoryKey.STATE)
                    == 'idle', 10.0, 0.05):
        last = cell.trajectory_status.last()
        return (f'not idle after ~/reset ({last.get(TrajectoryKey.STATE)}: '
                f'{last.get(TrajectoryKey.LAST_FAULT, "")})')
    return ''


def run_case(cell, case, limits_) -> tuple:
    """(handled: str '' or why not, recovered: str '' or why not, what happened)."""
    unclean = prepare(cell)
    if unclean:
        return f'no clean start: {unclean}', 'not tried', ''
    # A recording per case, closed after it: kept, each one's joint streams
    # slowed this client until statuses came seconds late (the later cases
    # then judged a motion that had ended as ended by the fault).
    recording = cell.record()
    try:
        return _run_case(cell, case, limits_, recording)
    finally:
        cell.stop_recording(recording)


def _run_case(cell, case, limits_, recording) -> tuple:
    vmax, amax, jmax = limits_
    # trajectory_status is transient local: a new recording first gets the
    # last statuses (the recovery program's end, moving), which would pass
    # for this case's motion.  This one's counts setpoints_received past them.
    time.sleep(0.5)
    since = recording.trajectory_status.mark()
    received = int(float(cell.trajectory_status.last().get(TrajectoryKey.SETPOINTS_RECEIVED, 0)))
    verdict = cell.send_path(SQUARE, feed=FEED)
    if not verdict.accepted:
        return f'path rejected: {verdict.code}', 'not tried', ''
    moving = lambda: any(v.get(TrajectoryKey.STATE) == 'moving'  # noqa: E731
                         and int(float(v.get(TrajectoryKey.SETPOINTS_RECEIVED, 0))) > received
                         for v in recording.trajectory_status.values(since))
    if not wait_for(moving, 10.0, 0.02):
        last = recording.trajectory_status.values(since)[-1:] or [{}]
        return (f'the path did not start (trajectory {last[0].get(TrajectoryKey.STATE)}: '
                f'{last[0].get(TrajectoryKey.LAST_FAULT, "")})'), 'not tried', ''
    time.sleep(INJECT_AFTER)
    marks = recording.marks()
    injected = time.monotonic()
    if case.faults:
        cell.set_faults(**case.faults)
    else:
        cell.process(case.kill).kill()
    # The end: a state of the trajectory node, or the drives holding still.
    end = None
    after = marks['trajectory_status']
    while time.monotonic() - injected < END_TIMEOUT and end is None:
        time.sleep(0.05)
        if case.kill == 'trajectory_node':
            if at_rest(recording.joint_states.samples(marks['joint_states'])):
                end = ('hold', '')
            continue
        end = trajectory_end(recording.trajectory_status.values(after), case,
                             lambda: True)
    elapsed = time.monotonic() - injected
    what = f'ended {end[0]} {end[1]}'.strip() if end else 'no end'
    problems = []
    if end is None:
        problems.append(f'no end within {END_TIMEOUT:g} s')
    elif end not in case.ends:
        problems.append(f'{what}, expected one of {case.ends}')
    # The sliders stop and stay still (fault: after the brake; paused: on the path);
    # without feedback, the commands (the drives follow them once it is back).
    stream = recording.joint_states if case.feedback else recording.joint_commands
    if end is not None and not wait_for(
            lambda: at_rest(stream.samples(marks[stream is recording.joint_states
                                                 and 'joint_states' or 'joint_commands'])),
            15.0, 0.1):
        problems.append(f'the {"sliders" if case.feedback else "commands"} did not come to '
                        f'rest')
    commands = recording.joint_commands.samples(marks['joint_commands'])
    excess = command_excess(commands, vmax, amax, jmax)
    if excess:
        problems.append(f'commands beyond the limits: {excess}')
    measured = recording.joint_states.samples(marks['joint_states'])
    judged = measured.stamps >= measured.stamps[0] + case.speed_after if len(measured) else []
    if np.count_nonzero(judged) > 2:
        speed = np.abs(derivatives(measured.stamps[judged],
                                   measured.positions[judged])[0]).max(axis=0)
        if np.any(speed > vmax * SPEED_SLACK):
            problems.append(f'measured speed {np.round(speed, 4).tolist()} m/s')
    what += f' after {elapsed:.2f} s; {len(commands)} commands audited'
    if DUMP:
        os.makedirs(DUMP, exist_ok=True)
        np.savez(os.path.join(DUMP, case.name.replace(' ', '_') + '.npz'),
                 command_stamps=commands.stamps, command_positions=commands.positions,
                 command_velocities=commands.velocities, state_stamps=measured.stamps,
                 state_positions=measured.positions)
        with open(os.path.join(DUMP, case.name.replace(' ', '_') + '.status'), 'w') as out:
            for v in recording.trajectory_status.values(since):
                out.write(repr(v) + '\n')
    handled = '; '.join(problems)
    return handled, recover(cell, case, recording), what


def recover(cell, case, recording) -> str:
    """Clear the fault or restart the node, ~/reset if needed, run a program: '' if done."""
    try:
        if case.faults:
            answer = cell.reset_faults()
            if not answer.success:
                return f'reset_faults refused: {answer.message}'
            if not case.feedback:
                mark = recording.joint_states.mark()
                if not wait_for(lambda: at_rest(recording.joint_states.samples(mark)),
                                10.0, 0.1):
                    return 'the sliders were not at rest once the feedback came back'
        elif case.kill == 'sim_axes_node':
            # The mechanism stood still where it was last measured.
            position = recording.joint_states.latest()
            cell.restart('sim_axes_node', start_position=[float(v) for v in position])
        else:
            cell.restart(case.kill)
        state = cell.trajectory_status.last().get(TrajectoryKey.STATE)
        if state in ('holding', 'fault'):
            # The feedback needs a moment to be fresh again; a reset too soon is refused.
            unreset = reset_trajectory(cell)
            if unreset:
                return unreset
        return run_program(cell)
    except AssertionError as error:
        return f'{type(error).__name__}: {str(error).splitlines()[0]}'


def main():
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--machine', default='orthoglide', choices=preset_names())
    parser.add_argument('--case', action='append', help='run only the cases whose name '
                        'contains this (repeatable)')
    args = parser.parse_args()
    cases = [c for c in CASES if not args.case or any(a in c.name for a in args.case)]
    cell = NodeSet(args.machine).start()
    tried = handled = recovered = 0
    try:
        cell.wait_ready()
        limits_ = limits(cell)
        for case in cases:
            tried += 1
            began = time.monotonic()
            try:
                not_handled, not_recovered, what = run_case(cell, case, limits_)
            except AssertionError as error:
                not_handled, not_recovered, what = str(error).splitlines()[0], 'not tried', ''
            handled += not not_handled
            recovered += not not_recovered
            alive = 'all nodes alive' if not cell.dead() else f'dead: {cell.dead()}'
            print(f'{case.name:24s} handled {"yes" if not not_handled else "NO: " + not_handled}'
                  f' | recovered {"yes" if not not_recovered else "NO: " + not_recovered}'
                  f' | {what} | {alive} | {time.monotonic() - began:.1f} s', flush=True)
    finally:
        cell.stop()
    print(f'fault campaign ({args.machine}): {tried} tried, {handled} handled, '
          f'{recovered} recovered; load {os.getloadavg()[0]:.1f}')
    return 0 if handled == recovered == tried else 1


if __name__ == '__main__':
    sys.exit(main())
