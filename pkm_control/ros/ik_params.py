"""ik_node's parameters: declared from their specs, a change checked as a whole.

The guard's parameters are the rows of
:data:`pkm_control.planning.GUARD_PARAMETERS`, the node's own those of
:data:`IK_NODE_PARAMETERS`; both are declared through
:func:`pkm_control.ros.common.declare_specs`, so the descriptors, the
bounds and the refusals come from one table.  A change is checked by
building what it would give (:func:`candidate`): the
:class:`~pkm_control.planning.GuardConfig` (every bound and the relation
``lambda_min < lambda_max``), the node's own values, and, for a geometry
change, the :class:`~pkm_control.kinematics.Geometry` and whether it still
reaches the whole work area.
"""

from __future__ import annotations

from typing import NamedTuple

from pkm_control.kinematics import Geometry, GeometryError
from pkm_control.machine import Machine
from pkm_control.params import Kind, ParamSpec
from pkm_control.planning import GUARD_PARAMETERS, Guard, GuardConfig
from pkm_control.planning.windows import MIN_WINDOW_KNOTS
from pkm_control.ros.common import GEOMETRY_PARAMETERS, declare_specs
from pkm_control.ros.ik_limits import LIMIT_SPECS

__all__ = ['IK_NODE_PARAMETERS', 'JOG_PARAMETERS', 'PROGRAM_PARAMETERS', 'MODE_PARAMETERS',
           'GATED_PARAMETERS',
           'declare_guard', 'declare_node_parameters', 'Candidate', 'candidate']

IK_NODE_PARAMETERS = (
    ParamSpec('workpiece_frame', Kind.STRING, 'workpiece', 'frame_id of the workpiece frame '
              '(the work area is [0, width] x [0, height] in it); an empty frame_id means '
              'this frame', runtime=False),
    ParamSpec('base_frame', Kind.STRING, 'pkm_base', 'frame_id of the machine base frame (A at '
              'the origin, B on the x axis); targets in it are transformed', runtime=False),
    ParamSpec('tool_state_rate', Kind.FLOAT, 50.0, 'tool_state and tool_state/metrics rate',
              unit='Hz', low=0.1, high=1000.0, runtime=False),
    ParamSpec('feedback_timeout', Kind.FLOAT, 1.0, 'joint_states older than this do not count '
              'as the current position', unit='s', low=0.01, high=60.0),
    ParamSpec('start_tolerance', Kind.FLOAT, 1e-5, 'a measured start this close outside the '
              'joint range or the work area is snapped onto it (encoder quantisation at a '
              'corner)', unit='m', low=0.0, high=1e-3),
    ParamSpec('window_duration', Kind.FLOAT, 1.0, 'path time of one joint_setpoints window '
              '(an admitted motion is published in windows the trajectory node appends)',
              unit='s', low=0.01, high=3600.0),
    ParamSpec('window_lead', Kind.FLOAT, 5.0, 'the next window is published when less than '
              'this path time is left of what the trajectory node received', unit='s',
              low=0.01, high=3600.0),
    ParamSpec('window_max_knots', Kind.INT, 5000, 'most setpoints in one window',
              low=MIN_WINDOW_KNOTS, high=10_000_000),
    ParamSpec('jog_speed_max', Kind.FLOAT, 0.02, 'cap of a continuous jog\'s tool speed '
              '(jog: a faster velocity is capped, the verdict says so)', unit='m/s',
              low=1e-6, high=1.0),
    ParamSpec('jog_timeout', Kind.FLOAT, 0.25, 'dead man: a continuous jog runs until this '
              'long after its last message (no window beyond is released), then stops along '
              'the path; renew well within it (10 Hz at 0.25 s); also the duration of a '
              'joint jog message', unit='s', low=0.1, high=5.0),
    ParamSpec('jog_increment_feed', Kind.FLOAT, 0.01, 'tool speed of an incremental jog '
              '(jog_increment)', unit='m/s', low=1e-6, high=1.0),
    ParamSpec('jog_joint_speed_max', Kind.FLOAT, 0.01, 'cap of each slider\'s speed in a '
              'joint jog (jog_joints)', unit='m/s', low=1e-6, high=1.0),
    # Part programs (tool_program): pkm_control.planning.program_run.
    ParamSpec('rapid_rate', Kind.FLOAT, 0.2, 'tool speed of a program\'s G0 rapids (lowered '
              'by the joint limits as every feed)', unit='m/s', low=0.0, high=10.0,
              low_open=True),
    *(ParamSpec(f'work_offset_g{k}', Kind.FLOAT_ARRAY, [0.0, 0.0, 0.0],
                f'work offset G{k}: (x, y, z) of the program zero in the workpiece frame',
                unit='m', length=3) for k in range(54, 60)),
    ParamSpec('tool_lengths', Kind.FLOAT_ARRAY, [0.0], 'tool length of G43 H1, H2, ... '
              '(entry k is H k+1; unset ones 0), added to the programmed z', unit='m',
              ),
    ParamSpec('optional_stop', Kind.BOOL, False, 'M1 pauses the program like M0 (else it is '
              'skipped)'),
    ParamSpec('block_delete', Kind.BOOL, False, 'lines that start with / are skipped'),
    ParamSpec('program_start_line', Kind.INT, 1, 'run the next tool_program from this file '
              'line (1 = the whole program), the modal state of the lines before restored',
              low=1, high=2_000_000_000),
    # Request size limits (pkm_control.ros.ik_limits): refused TOO_LARGE, unread.
    *LIMIT_SPECS,
)
PROGRAM_PARAMETERS = ('rapid_rate', *(f'work_offset_g{k}' for k in range(54, 60)),
                      'tool_lengths', 'optional_stop', 'block_delete', 'program_start_line')
JOG_PARAMETERS = ('jog_speed_max', 'jog_timeout', 'jog_increment_feed', 'jog_joint_speed_max')
MODE_PARAMETERS = ('working_mode', 'assembly_mode')
# Parameters whose change is refused while a motion runs.
GATED_PARAMETERS = frozenset(
    [spec.name for spec in GUARD_PARAMETERS]
    + [spec.name for spec in IK_NODE_PARAMETERS if spec.runtime]
    + list(GEOMETRY_PARAMETERS) + list(MODE_PARAMETERS))


def declare_guard(node, machine, z_range=None) -> GuardConfig:
    """Declare the guard's parameters (lambda bounds from ``machine``); its config.

    :param z_range: The Z slide's stroke (m) on a machine with one, else None
        (:func:`~pkm_control.ros.common.declare_z_range`).
    :raises ParameterError: naming a parameter out of its bound, the lambda
        bounds in the wrong order, or a joint limit without one entry per joint.
    """
    values = declare_specs(node, GUARD_PARAMETERS, {'lambda_min': machine.lambda_min,
                                                    'lambda_max': machine.lambda_max})
    return GuardConfig(**values, z_range=z_range)


def declare_node_parameters(node) -> dict:
    """Declare :data:`IK_NODE_PARAMETERS`; name -> checked value."""
    return declare_specs(node, IK_NODE_PARAMETERS)


class Candidate(NamedTuple):
    """What a parameter change would give."""

    machine: Machine
    config: GuardConfig
    values: dict      # IK_NODE_PARAMETERS that may change at run time: name -> value


def candidate(node, machine, parameters, rebuild=False, z_range=None) -> Candidate:
    """The machine, guard config and node values after ``parameters`` (rclpy Parameters).

    :param machine: The node's current :class:`~pkm_control.machine.Machine`
        (its work area stays: the workpiece does not move).
    :param rebuild: Rebuild the geometry from the parameters even if none
        of them is in ``parameters`` (after a change).
    :param z_range: The machine's Z stroke (read-only), None without Z.
    :raises ValueError: (ParameterError, GeometryError) naming the
        parameter and the bound.
    """
    changed = {p.name: p.value for p in parameters}

    def value(name):
        return changed[name] if name in changed else node.get_parameter(name).value

    config = GuardConfig(**{spec.name: value(spec.name) for spec in GUARD_PARAMETERS},
                         z_range=z_range)
    values = {spec.name: spec.check(value(spec.name)) for spec in IK_NODE_PARAMETERS
              if spec.runtime}
    geometry_names = [n for n in changed if n in GEOMETRY_PARAMETERS or n in MODE_PARAMETERS]
    if not (geometry_names or rebuild):
        return Candidate(machine, config, values)
    geometry = Geometry(working_mode=tuple(value('working_mode')),
                        assembly_mode=value('assembly_mode'),
                        **{field: value(name)
                           for name, (field, _, _) in GEOMETRY_PARAMETERS.items()})
    if geometry == machine.geometry:
        return Candidate(machine, config, values)
    new = Machine(machine.name, geometry, machine.work_area, machine.lambda_min,
                  machine.lambda_max)
    # Reachability only: IK, joint range and assembly mode.
    reach = Guard(new, config.replace(lambda_min=1e-9, lambda_max=1e9, parallel_margin=0.0,
                                      serial_margin=0.0)).check_work_area()
    if not reach.accepted:
        raise GeometryError(f'parameters {", ".join(geometry_names)}: the geometry cannot '
                            f'reach its work area ({reach.code.value}: {reach.reason})')
    return Candidate(new, config, values)
