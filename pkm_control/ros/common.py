"""ROS plumbing shared by the nodes: machine parameters, descriptors, QoS.

The nodes are thin adapters; this module keeps the parameter conventions
identical across them so that one YAML file configures the whole machine.
"""

from __future__ import annotations

import gc
import math
import os
import sys

from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                ParameterType)
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from pkm_control.kinematics import Geometry, GeometryError
from pkm_control.machine import PRESETS, Machine, machine_for_geometry, preset_machine
from pkm_control.params import Kind, ParamSpec

__all__ = [
    'STATUS_QOS', 'STREAM_QOS', 'COMMAND_QOS', 'GEOMETRY_PARAMETERS', 'float_descriptor',
    'int_descriptor', 'declare_float', 'declare_machine', 'declare_joint_names',
    'declare_joint_limits', 'check_joint_limit', 'config_file', 'param_value', 'run_node',
    'freeze_heap',
]

# Verdicts and states: every message matters and late joiners get the last.
STATUS_QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.TRANSIENT_LOCAL,
                        history=HistoryPolicy.KEEP_LAST)
# Control streams at up to 1 kHz: the newest sample is the one that counts.
STREAM_QOS = QoSProfile(depth=5, reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.VOLATILE,
                        history=HistoryPolicy.KEEP_LAST)
# Cyclic joint commands: every one counts, since the drives apply each at
# its stamp.  A reader that stalls for a while (a Python process on a loaded
# machine) must still find them all queued: 200 is 0.2 s at 1 kHz, more than
# the drives' command_timeout, after which older commands no longer matter.
COMMAND_QOS = QoSProfile(depth=200, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.VOLATILE,
                         history=HistoryPolicy.KEEP_LAST)

# name -> (Geometry field, unit, description)
GEOMETRY_PARAMETERS = {
    'alpha1': ('alpha1', 'rad', 'direction of rail 1 from the base x axis'),
    'alpha2': ('alpha2', 'rad', 'direction of rail 2 from the base x axis'),
    'base_length': ('base_length', 'm', 'L0, distance between the rail origins A and B'),
    'strut_length': ('strut_length', 'm', 'L, length of both struts'),
    'joint_range': ('joint_range', 'm', 'Drho, slider stroke; rho_i in [0, Drho]'),
}


_ROS_TYPES = {
    Kind.FLOAT: ParameterType.PARAMETER_DOUBLE,
    Kind.INT: ParameterType.PARAMETER_INTEGER,
    Kind.BOOL: ParameterType.PARAMETER_BOOL,
    Kind.STRING: ParameterType.PARAMETER_STRING,
    Kind.FLOAT_ARRAY: ParameterType.PARAMETER_DOUBLE_ARRAY,
    Kind.INT_ARRAY: ParameterType.PARAMETER_INTEGER_ARRAY,
    Kind.STRING_ARRAY: ParameterType.PARAMETER_STRING_ARRAY,
}


def descriptor(spec: ParamSpec) -> ParameterDescriptor:
    """The ROS descriptor of a :class:`~pkm_control.params.ParamSpec`.

    Doubles are declared with dynamic typing, so that ``-p rate:=5`` (an
    integer) is accepted; the spec's check then converts and bounds it, and
    the description states the unit and the bound.
    """
    bound = spec.bound_text()
    text = spec.description + (f' ({bound})' if bound else '')
    desc = ParameterDescriptor(description=text, read_only=not spec.runtime,
                               additional_constraints=bound)
    if spec.kind is Kind.FLOAT:
        desc.dynamic_typing = True
    else:
        desc.type = _ROS_TYPES[spec.kind]
    if (spec.kind is Kind.INT and spec.low is not None and spec.high is not None
            and not spec.low_open and not spec.high_open):
        desc.integer_range = [IntegerRange(from_value=int(spec.low), to_value=int(spec.high),
                                           step=1)]
    return desc


def declare_spec(node, spec: ParamSpec, default=None):
    """Declare one parameter from its spec and return its checked value.

    :param default: Overrides ``spec.default`` (a machine-derived start value).
    :raises ParameterError: naming the parameter and the bound.
    """
    value = spec.default if default is None else default
    node.declare_parameter(spec.name, value, descriptor(spec))
    return spec.check(node.get_parameter(spec.name).value)


def declare_specs(node, specs, defaults=None) -> dict:
    """Declare every spec of ``specs``; name -> checked value."""
    defaults = defaults or {}
    return {spec.name: declare_spec(node, spec, defaults.get(spec.name)) for spec in specs}


def parameter_refusal(table, parameters) -> str:
    """Why a set of rclpy Parameters is refused by the specs in ``table`` ('' if not).

    Names outside the table are left to the caller.
    """
    for parameter in parameters:
        spec = table.get(parameter.name)
        if spec is None:
            continue
        why = spec.reason(parameter.value)
        if why is not None:
            return f'parameter {parameter.name} {why}'
    return ''


def float_descriptor(description: str, low: float = -math.inf, high: float = math.inf,
                     read_only: bool = False) -> ParameterDescriptor:
    """A double parameter descriptor, with a range where both ends are finite."""
    descriptor = ParameterDescriptor(type=ParameterType.PARAMETER_DOUBLE,
                                     description=description, read_only=read_only)
    if math.isfinite(low) and math.isfinite(high):
        descriptor.floating_point_range = [FloatingPointRange(from_value=float(low),
                                                              to_value=float(high))]
    elif math.isfinite(low) or math.isfinite(high):
        descriptor.additional_constraints = (
            f'>= {low}' if math.isfinite(low) else f'<= {high}')
    return descriptor


def int_descriptor(description: str, low: int, high: int, step: int = 1,
                   read_only: bool = False) -> ParameterDescriptor:
    """An integer parameter descriptor with a range."""
    return ParameterDescriptor(
        type=ParameterType.PARAMETER_INTEGER, description=description, read_only=read_only,
        integer_range=[IntegerRange(from_value=low, to_value=high, step=step)])


def param_value(node, name):
    """A parameter's value; integers given for double parameters become floats."""
    value = node.get_parameter(name).value
    return float(value) if isinstance(value, int) and not isinstance(value, bool) else value


def declare_float(node, name: str, default: float, description: str,
                  low: float = -math.inf, high: float = math.inf,
                  read_only: bool = False) -> float:
    """Declare a double parameter that also accepts an integer from YAML or -p.

    ``-p rate:=5`` arrives as an integer; declaring with dynamic typing and
    converting here spares users the ``5.0`` trap.
    """
    # Ranges only apply to typed descriptors, so the bound is checked here
    # and stated in the description.
    bounds = f' [{low}, {high}]' if math.isfinite(low) or math.isfinite(high) else ''
    descriptor = ParameterDescriptor(description=description + bounds, read_only=read_only,
                                     dynamic_typing=True)
    node.declare_parameter(name, float(default), descriptor)
    value = param_value(node, name)
    if not isinstance(value, float) or not math.isfinite(value) or not low <= value <= high:
        raise ValueError(f'parameter {name} must be a number in [{low}, {high}], got {value!r}')
    return value


def declare_machine(node, read_only: bool = True) -> Machine:
    """Declare ``architecture`` and the geometry parameters; build the machine.

    ``architecture`` is one of the presets or ``custom``.  The geometry
    parameters default to the preset's synthesised values, so a YAML file
    or ``-p`` overrides only what it names; ``custom`` needs all of them.

    :raises GeometryError: naming the parameter and its bound.
    """
    node.declare_parameter(
        'architecture', 'orthoglide',
        ParameterDescriptor(type=ParameterType.PARAMETER_STRING, read_only=True,
                            description='machine preset: ' + ', '.join(sorted(PRESETS))
                            + ', or custom (geometry given in full)'))
    architecture = node.get_parameter('architecture').value
    if architecture != 'custom' and architecture not in PRESETS:
        raise GeometryError(f'architecture must be one of {", ".join(sorted(PRESETS))} '
                            f'or custom, got {architecture!r}')
    base = preset_machine(architecture) if architecture != 'custom' else None
    values = {}
    for name, (field, unit, text) in GEOMETRY_PARAMETERS.items():
        default = getattr(base.geometry, field) if base else math.nan
        descriptor = ParameterDescriptor(type=ParameterType.PARAMETER_DOUBLE,
                                         description=f'{text} ({unit})', read_only=read_only,
                                         dynamic_typing=True)
        descriptor.type = ParameterType.PARAMETER_NOT_SET
        node.declare_parameter(name, default, descriptor)
        value = param_value(node, name)
        if not isinstance(value, float) or math.isnan(value):
            raise GeometryError(f'parameter {name} ({unit}) must be given for architecture '
                                f'{architecture}, got {value!r}')
        values[field] = value
    modes = base.geometry if base else None
    node.declare_parameter(
        'working_mode', list(modes.working_mode) if modes else [1, 1],
        ParameterDescriptor(type=ParameterType.PARAMETER_INTEGER_ARRAY, read_only=read_only,
                            description='IK branch per leg: +1 means (P - C_i).u_i > 0'))
    node.declare_parameter(
        'assembly_mode', modes.assembly_mode if modes else 1,
        int_descriptor('DK branch: sign((D - C) x (P - C)), +1 or -1', -1, 1, 2, read_only))
    geometry = Geometry(working_mode=tuple(node.get_parameter('working_mode').value),
                        assembly_mode=node.get_parameter('assembly_mode').value, **values)
    if base is not None and geometry == base.geometry:
        return base
    return machine_for_geometry(geometry, name=architecture)


def declare_joint_names(node) -> list:
    """Declare ``joint_names`` (two slider names, as in JointState messages)."""
    node.declare_parameter(
        'joint_names', ['rho1', 'rho2'],
        ParameterDescriptor(type=ParameterType.PARAMETER_STRING_ARRAY, read_only=True,
                            description='names of the two sliders in JointState and '
                                        'JointTrajectory messages'))
    names = list(node.get_parameter('joint_names').value)
    if len(names) != 2 or len(set(names)) != 2 or not all(names):
        raise ValueError(f'parameter joint_names must be two distinct names, got {names!r}')
    return names


def declare_joint_limits(node, read_only: bool = False):
    """Declare the per-slider velocity, acceleration and jerk limits.

    :return: dict name -> [slider 1, slider 2] in m/s, m/s^2, m/s^3.
    """
    limits = {}
    for name, default, unit in (('max_joint_velocity', 0.5, 'm/s'),
                                ('max_joint_acceleration', 2.0, 'm/s^2'),
                                ('max_joint_jerk', 20.0, 'm/s^3')):
        node.declare_parameter(
            name, [default, default],
            ParameterDescriptor(type=ParameterType.PARAMETER_DOUBLE_ARRAY, read_only=read_only,
                                description=f'per-slider limit ({unit}), two values > 0'))
        values = [float(v) for v in node.get_parameter(name).value]
        check_joint_limit(name, values)
        limits[name] = values
    return limits


def check_joint_limit(name: str, values) -> None:
    """Raise ValueError naming ``name`` unless ``values`` are two finite numbers > 0."""
    if len(values) != 2 or not all(math.isfinite(v) and v > 0.0 for v in values):
        raise ValueError(f'parameter {name} must be two finite values > 0, got {list(values)!r}')


def config_file(name: str) -> str:
    """Path of ``config/<name>`` whether installed (share/) or run from the source tree."""
    # pkm_control/ros/common.py -> the folder that holds the package.
    here = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    # The source tree (editable installs), pip's data_files under the
    # environment's prefix, then the ament index (colcon / a ROS install).
    candidates = [os.path.join(os.path.dirname(here), 'config', name),
                  os.path.join(sys.prefix, 'share', 'pkm_control', 'config', name)]
    try:
        from ament_index_python.packages import get_package_share_directory
        candidates.append(os.path.join(get_package_share_directory('pkm_control'),
                                       'config', name))
    except Exception:  # noqa: BLE001 - not installed as an ament package
        pass
    for path in candidates:
        if os.path.isfile(path):
            return path
    raise FileNotFoundError(f'config file {name} not found in {candidates}')


# Longest wait of the spin loop: how soon a stop request is seen (s).


COMMON_PARAMS = 'common.yaml'


def machine_params(architecture: str = 'orthoglide', params_file: str = None) -> list:
    """The ``--ros-args`` that configure a node for one machine.

    ``config/common.yaml`` (what the family shares) first, then the machine's
    own file: ``params_file`` if given (the user's), else the preset's
    ``config/<architecture>.yaml``.  A later file overrides an earlier one.

    :raises FileNotFoundError: naming the file that is missing.
    """
    machine = params_file or config_file(f'{architecture}.yaml')
    if not os.path.isfile(machine):
        raise FileNotFoundError(f'parameter file {machine}: no such file')
    return ['--params-file', config_file(COMMON_PARAMS), '--params-file', machine]


SPIN_TIMEOUT = 0.1


def freeze_heap() -> None:
    """Move everything allocated so far out of the garbage collector's sight.

    A full collection scans every tracked object: with rclpy, numpy and the
    message modules loaded that took 15-50 ms in these nodes, a stall of the
    control loop.  Objects made at start-up live as long as the node, so
    freezing them after the node is built leaves the collector only what
    the control loop allocates.
    """
    gc.collect()
    gc.freeze()


def run_node(node_class, node_name: str, args=None) -> int:
    """Spin one node on a SingleThreadedExecutor until SIGINT/SIGTERM; exit code.

    No rclpy signal handler: it shuts the context down from the signal, so a
    callback already running (a timer's publish) or the executor's next wait
    set meets an invalid context and the node dies with RCLError.  Raising
    KeyboardInterrupt from the signal is no better: it can land inside
    rclpy's C++ message conversion.  So SIGINT and SIGTERM only ask the spin
    loop to stop (within SPIN_TIMEOUT); the node is destroyed and the context
    shut down after it, and a second SIGINT interrupts at once.  A bad
    parameter or geometry (ValueError, ParameterException) ends the node with
    a one-line error naming it and code 1.
    """
    import signal
    import threading

    import rclpy
    from rclpy.exceptions import ParameterException
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
    from rclpy.signals import SignalHandlerOptions

    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    stop = threading.Event()

    def request_stop(signum, frame):
        stop.set()
        signal.signal(signal.SIGINT, signal.default_int_handler)

    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, request_stop)
        signal.signal(signal.SIGTERM, request_stop)
    node = None
    code = 0
    try:
        node = node_class()
        freeze_heap()
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        while not stop.is_set() and rclpy.ok():
            executor.spin_once(timeout_sec=SPIN_TIMEOUT)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except (ValueError, ParameterException) as error:
        print(f'{node_name}: error: {error}', file=sys.stderr)
        code = 1
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
        # Frozen objects are never collected; hand them back so that the
        # interpreter frees them at exit (nanobind reports leaks otherwise).
        gc.unfreeze()
    return code
