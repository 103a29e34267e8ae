"""ROS plumbing shared by the nodes: machine parameters, descriptors, QoS.

The nodes are thin adapters; this module keeps the parameter conventions
identical across them so that one YAML file configures the whole machine.
"""

from __future__ import annotations

import dataclasses
import gc
import math
import os
import sys
import time
import traceback
from typing import NoReturn, Optional

from rcl_interfaces.msg import IntegerRange, ParameterDescriptor, ParameterType
from rclpy.callback_groups import CallbackGroup
from rclpy.event_handler import PublisherEventCallbacks, SubscriptionEventCallbacks
from rclpy.exceptions import InvalidHandle
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from pkm_control.contract import SETPOINT_DEPTH
from pkm_control.kinematics import Geometry, GeometryError
from pkm_control.machine import GEOMETRY_PARAMETERS as GEOMETRY_SPECS
from pkm_control.machine import MACHINE_PARAMETERS, MODE_PARAMETERS as MODE_SPECS
from pkm_control.machine import (JOINT_LIMIT_NAMES, Z_RANGE, Machine, check_axes, config_file,
                                 has_z, machine_for_geometry, preset_machine)
from pkm_control.params import Kind, ParamSpec, spec_table

__all__ = [
    'STATUS_QOS', 'STREAM_QOS', 'COMMAND_QOS', 'SETPOINT_QOS', 'GEOMETRY_PARAMETERS',
    'MACHINE_TABLE',
    'descriptor', 'declare_spec', 'declare_specs', 'parameter_refusal', 'declare_machine',
    'declare_joint_names', 'declare_z_range', 'check_joint_limits', 'config_file',
    'machine_params', 'param_value', 'run_node', 'end_process', 'make_executor',
    'freeze_heap', 'PolledSubscription', 'log_line', 'LeanNode',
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
# Setpoints (ik_node -> trajectory_node): every message counts and none is
# replayed to a late joiner (an old trajectory must never start when the
# trajectory node restarts).
SETPOINT_QOS = QoSProfile(depth=SETPOINT_DEPTH, reliability=ReliabilityPolicy.RELIABLE,
                          durability=DurabilityPolicy.VOLATILE,
                          history=HistoryPolicy.KEEP_LAST)

MACHINE_TABLE = spec_table(MACHINE_PARAMETERS)


class LeanNode(Node):
    """An rclpy Node that offers its executor only what the executor runs.

    - Its publishers and subscriptions get no default QoS event handlers.
      rclpy gives each two (incompatible QoS, incompatible type: each logs
      a warning), as waitables: the SingleThreadedExecutor adds every one
      to its wait set at each wake-up and, after the wait, looks through
      them before it runs what woke it.  ik_node has 32 of them, and they
      doubled the cost of a wake-up (``bench/node_overhead.py``:
      ``spin_once`` with nothing to do 193-391 us with them, 111-195 us
      without).  The warnings still come from the other end of a mismatch,
      since rclpy and rclcpp give their endpoints these defaults too.
      Callbacks passed explicitly are kept.
    - Its polled subscriptions (:class:`PolledSubscription`) are left out of
      :attr:`subscriptions`, the list every executor reads (rclpy's EventsExecutor ignores
      callback groups, so the group that never runs is not enough there).
      :meth:`destroy_node` still destroys them.
    """

    def create_publisher(self, *args, event_callbacks=None, **kwargs):
        """:meth:`rclpy.node.Node.create_publisher`, without the default event handlers."""
        if event_callbacks is None:
            event_callbacks = PublisherEventCallbacks(use_default_callbacks=False)
        return super().create_publisher(*args, event_callbacks=event_callbacks, **kwargs)

    def create_subscription(self, *args, event_callbacks=None, **kwargs):
        """:meth:`rclpy.node.Node.create_subscription`, without the default event handlers."""
        if event_callbacks is None:
            event_callbacks = SubscriptionEventCallbacks(use_default_callbacks=False)
        return super().create_subscription(*args, event_callbacks=event_callbacks, **kwargs)

    @property
    def subscriptions(self):
        """The subscriptions an executor runs: all but the polled ones."""
        return (each for each in super().subscriptions
                if not isinstance(each.callback_group, _NeverRun))


class _NeverRun(CallbackGroup):
    """A callback group the executor never runs, and so never waits on."""

    def can_execute(self, entity) -> bool:
        return False

    def beginning_execution(self, entity) -> bool:
        return False

    def ending_execution(self, entity) -> None:
        pass


def _not_called(_msg) -> None:
    raise AssertionError('a polled subscription is never run by the executor')


def take_message(subscription):
    """(message, rmw's info dict) of the oldest message waiting on ``subscription``, or None.

    Through the subscription handle, as rclpy's executor itself takes
    (``Executor._take_subscription``): rclpy has no public take.  None too
    once the subscription is destroyed with its node.
    """
    try:
        with subscription.handle:
            return subscription.handle.take_message(subscription.msg_type, subscription.raw)
    except InvalidHandle:
        return None


class PolledSubscription:
    """A subscription the node reads when it needs to, not on every arrival.

    rclpy's executor rebuilds its wait set in Python on every wake-up (a few
    hundred microseconds here, measured with py-spy), so a 500 Hz stream
    that a node only reads at its own control tick, or when a request
    comes, would wake it 500 times a second for nothing: a third of a core
    per node on this machine.  The subscription sits in a callback group
    that never executes, which keeps it out of the SingleThreadedExecutor's
    wait set (and a :class:`LeanNode` keeps it out of the EventsExecutor's); the
    middleware keeps its last ``qos.depth`` messages until :meth:`take`.

    Taking goes through the subscription handle, as rclpy's executor itself
    does (``Executor._take_subscription``): rclpy has no public take.

    :param node: The rclpy node that owns the subscription.
    :param msg_type: The message class.
    :param topic: The topic name (relative names resolve in the node's namespace).
    :param qos: Its QoS profile; ``depth`` bounds what waits between two takes.
    :param raw: Take the serialised messages (bytes), for a reader that
        needs one of those waiting and deserialises only that one.
    """

    def __init__(self, node, msg_type, topic: str, qos: QoSProfile, raw: bool = False):
        self.subscription = node.create_subscription(msg_type, topic, _not_called, qos,
                                                     callback_group=_NeverRun(), raw=raw)

    def take_with_info(self):
        """The oldest message not taken yet and rmw's message info (a dict), or None.

        The info holds ``source_timestamp`` and ``received_timestamp``
        (system clock ns, as rmw gives them; 0 where it gives none).
        """
        return take_message(self.subscription)

    def take(self):
        """The oldest message not taken yet and when it was received, or None if there is none.

        The receipt time is in nanoseconds on ``time.monotonic_ns()``'s clock,
        from the middleware's receipt stamp (system clock) converted at the
        take, both clocks read together: an age handed back instead, and
        subtracted from a clock the caller read before the take, put a
        sample received just before a stall of this process (SIGSTOP, a
        starved VM) a whole stall too early, and the trajectory node then
        compared it with a command 0.3 s older (a false FOLLOWING_ERROR).
        Floored at no later than the take; the take itself if the
        middleware gave no stamp.
        """
        taken = self.take_with_info()
        if taken is None:
            return None
        msg, info = taken
        received_ns = info.get('received_timestamp', 0) if isinstance(info, dict) else 0
        monotonic_ns, system_ns = time.monotonic_ns(), time.time_ns()
        age_ns = max(system_ns - received_ns, 0) if received_ns > 0 else 0
        return msg, monotonic_ns - age_ns

    def take_all(self) -> list:
        """Every message waiting, oldest first, each as (message, receipt time ns)."""
        taken = []
        while (each := self.take()) is not None:
            taken.append(each)
        return taken


def _rcutils_log():
    """The call to rcutils that rclpy's logger ends in, or None where this rclpy has none."""
    try:
        from rclpy.impl.implementation_singleton import rclpy_implementation
        return rclpy_implementation.rclpy_logging_rcutils_log
    except (ImportError, AttributeError):
        return None


_RCUTILS_LOG = _rcutils_log()


def log_line(logger, severity, text: str) -> None:
    """Log ``text`` at ``severity`` (rclpy LoggingSeverity) as ``logger`` would, unfiltered.

    rclpy's logger looks for its caller on every call, for its ``once`` and
    ``throttle`` filters: ``inspect.getframeinfo`` on each frame up from
    the logger, each a walk over the bytecode positions of its function.
    In ik_node's request handler that was 0.3-0.6 ms a line (cProfile,
    py-spy; ``bench/node_overhead.py``: 0.15-0.3 ms five frames down, 3-7
    us here), on the two cores where the trajectory node joins the
    setpoints just sent.  A line that uses no filter goes to rcutils here,
    with the caller's function, file and line read from its frame: the
    call rclpy's logger ends in, and so the same output and ``/rosout``.
    The logger's own path where this rclpy lacks that call.
    """
    if not logger.is_enabled_for(severity):
        return
    if _RCUTILS_LOG is None:
        logger.log(text, severity)
        return
    frame = sys._getframe(1)
    code = frame.f_code
    _RCUTILS_LOG(severity, logger.name, text, code.co_name, code.co_filename, frame.f_lineno)


DRAIN_BUDGET = 0.01  # s a burst of requests may hold the executor before its timers run


class DrainingSubscription:
    """A request subscription that answers a burst in one wake-up of the executor.

    rclpy's executor rebuilds its wait set in Python for each message it
    hands out, which at 1 kHz of requests cost as much as answering them
    (py-spy).  After the message the executor took, this takes the ones
    waiting behind it on the same subscription, oldest first, for up to
    ``budget`` seconds; then the executor runs its timers and other
    subscriptions, and comes back for the rest.  Every message is still
    handed to ``callback`` once, in arrival order.

    :param node: The rclpy node that owns the subscription.
    :param msg_type: The message class.
    :param topic: The topic name.
    :param callback: Called with each message (serialised bytes if ``raw``).
    :param qos: Its QoS profile.
    :param raw: Take the serialised message, as ``create_subscription(raw=True)``.
    :param budget: Seconds of draining per wake-up (the first message is always handled).
    """

    def __init__(self, node, msg_type, topic: str, callback, qos: QoSProfile,
                 raw: bool = False, budget: float = DRAIN_BUDGET):
        self.callback = callback
        self.budget = budget
        self.subscription = node.create_subscription(msg_type, topic, self._on_message, qos,
                                                     raw=raw)

    def _on_message(self, msg):
        self.callback(msg)
        deadline = time.monotonic() + self.budget
        while time.monotonic() < deadline:
            taken = take_message(self.subscription)
            if taken is None:
                return
            self.callback(taken[0])


# name -> (Geometry field, unit, description), derived from the machine's rows.
GEOMETRY_PARAMETERS = {spec.name: (spec.name, spec.unit, spec.description)
                       for spec in GEOMETRY_SPECS}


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
    if isinstance(value, tuple):
        value = list(value)  # rclpy infers array types from lists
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


def param_value(node, name):
    """A parameter's value; integers given for double parameters become floats."""
    value = node.get_parameter(name).value
    return float(value) if isinstance(value, int) and not isinstance(value, bool) else value


def _declare_geometry(node, spec: ParamSpec, default: float, architecture: str) -> float:
    # A 'custom' machine has no default (NaN until given); the descriptor's
    # dynamic typing accepts an integer from YAML or -p (alpha1: 1).
    node.declare_parameter(spec.name, default, descriptor(spec))
    value = param_value(node, spec.name)
    if not isinstance(value, float) or math.isnan(value):
        raise GeometryError(f'parameter {spec.name} ({spec.unit}) must be given for '
                            f'architecture {architecture}, got {value!r}')
    return value


def declare_machine(node, read_only: bool = True) -> Machine:
    """Declare ``architecture``, the geometry and the modes; build the machine.

    ``architecture`` is one of the presets or ``custom``.  The geometry
    parameters default to the preset's synthesised values, so a YAML file
    or ``-p`` overrides only what it names; ``custom`` needs all of them.
    The rows are :data:`pkm_control.machine.MACHINE_PARAMETERS`.

    :param read_only: False where the geometry may change at run time (ik_node).
    :raises GeometryError: naming the parameter and its bound.
    """
    spec = MACHINE_TABLE['architecture']
    node.declare_parameter(spec.name, spec.default, descriptor(spec))
    architecture = node.get_parameter('architecture').value
    if spec.reason(architecture) is not None:
        raise GeometryError(f'architecture must be {spec.bound_text()}, got {architecture!r}')
    base = preset_machine(architecture) if architecture != 'custom' else None
    values = {}
    for spec in GEOMETRY_SPECS:
        spec = dataclasses.replace(spec, runtime=not read_only)
        default = getattr(base.geometry, spec.name) if base else math.nan
        values[spec.name] = _declare_geometry(node, spec, default, architecture)
    modes = {}
    for spec in MODE_SPECS:
        spec = dataclasses.replace(spec, runtime=not read_only)
        if base is not None:
            default = getattr(base.geometry, spec.name)
        else:
            default = (1, 1) if spec.kind is Kind.INT_ARRAY else 1
        default = list(default) if spec.kind is Kind.INT_ARRAY else default
        modes[spec.name] = declare_spec(node, spec, default)
    geometry = Geometry(working_mode=tuple(modes['working_mode']),
                        assembly_mode=modes['assembly_mode'], **values)
    if base is not None and geometry == base.geometry:
        return base
    return machine_for_geometry(geometry, name=architecture)


def declare_joint_names(node) -> list:
    """Declare ``joint_names``: the two sliders, then the Z slide if the machine has one.

    Distinct names as in JointState messages; n = len(joint_names) is the
    number of joints every joint array carries.

    :raises ParameterError: naming the parameter and the bound.
    """
    names = list(declare_spec(node, MACHINE_TABLE['joint_names']))
    check_axes(names)
    return names


def declare_z_range(node, joint_names) -> Optional[tuple]:
    """Declare ``z_range`` (m); the stroke (z_min, z_max) with the Z slide, else None.

    Declared on every machine (a machine file may set it either way); used
    only when ``joint_names`` has the Z slide.

    :raises ParameterError: naming z_range when z_min is not below z_max.
    """
    z_range = tuple(declare_spec(node, MACHINE_TABLE[Z_RANGE]))
    check_axes(joint_names, z_range=z_range)
    return z_range if has_z(joint_names) else None


def check_joint_limits(joint_names, values) -> None:
    """The joint limits in ``values`` (name -> value) have one entry per joint.

    :raises ParameterError: naming the limit and the count.
    """
    check_axes(joint_names, {name: values[name] for name in JOINT_LIMIT_NAMES
                             if name in values})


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
# A node asked to stop (SIGINT, SIGTERM) that has not exited this long (s)
# after exits hard: a clean shutdown stuck in DDS must not leave a node
# running (seen once: a node set's sim_axes_node alive 15 s after the
# SIGTERM its killed parent's death sent it).
STOP_GRACE = 5.0
EXIT_STUCK = 3  # the exit code of that hard exit
# Names the executor run_node spins a node on: 'events' (the default) or
# 'single'; a diagnostic switch, for comparing the two (bench/latency.py).
EXECUTOR_ENV = 'PKM_CONTROL_EXECUTOR'
EXECUTORS = ('events', 'single')


def make_executor(kind: Optional[str] = None, context=None):
    """The executor a node of this package spins on, and its name.

    ``'events'``: rclpy's EventsExecutor (``rclpy.experimental`` of this
    rclpy).  It waits and takes in C++ and calls the Python callback,
    where the SingleThreadedExecutor rebuilds its wait set in Python at
    every wake-up (``bench/node_overhead.py``: 150-370 us of Python each,
    at 500 wake-ups a second; ``bench/node_load.py``: the node set at rest
    80-88 % of a core on it, 55-61 % on this one).  It has no guard conditions (a worker
    thread hands back through ``executor.create_task``, which both
    executors take from any thread), and it ignores callback groups
    (:class:`LeanNode` hides its polled subscriptions).  Its ``spin()``
    does not return after a shutdown; run_node spins it once at a time,
    as it spins the other.  ``'single'``: rclpy's SingleThreadedExecutor;
    also what an rclpy without the EventsExecutor gets.

    :param kind: ``'events'`` or ``'single'``; default: the environment's
        ``PKM_CONTROL_EXECUTOR``, else ``'events'``.
    :param context: The rclpy context (default: rclpy's default context).
    :raises ValueError: naming the variable and the values it takes.
    """
    from rclpy.executors import SingleThreadedExecutor

    kind = kind or os.environ.get(EXECUTOR_ENV) or EXECUTORS[0]
    if kind not in EXECUTORS:
        raise ValueError(f'{EXECUTOR_ENV}={kind!r}: must be one of {", ".join(EXECUTORS)}')
    if kind == 'events':
        try:
            from rclpy.experimental import EventsExecutor
        except ImportError:
            kind = 'single'
        else:
            return EventsExecutor(context=context), kind
    return SingleThreadedExecutor(context=context), kind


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


def end_process(code: int) -> NoReturn:
    """End this process now with ``code``, its output flushed, without Python's finalization.

    A node's process has nothing left to do once :func:`run_node` has
    destroyed the node and shut the context down: its endpoints and its
    participant have left the graph by then.  The interpreter's
    finalization that a normal exit runs next takes 0.4-0.6 s in ik_node
    and the trajectory node (tearing down numba's compiled code and
    rclpy's modules), with the CPU busy and nothing gained, every time a
    node set stops.  Python's and C's buffered output is flushed first.
    """
    import ctypes
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):  # closed, or its reader gone
            pass
    try:
        ctypes.CDLL(None).fflush(None)  # C stdio: rcutils' console output
    except (OSError, AttributeError):
        pass
    os._exit(code)


def run_node(node_class, node_name: str, args=None) -> NoReturn:
    """Spin one node on :func:`make_executor`'s executor until SIGINT/SIGTERM; end the process.

    No rclpy signal handler: it shuts the context down from the signal, so a
    callback already running (a timer's publish) or the executor's next wait
    set meets an invalid context and the node dies with RCLError.  Raising
    KeyboardInterrupt from the signal is no better: it can land inside
    rclpy's C++ message conversion.  So SIGINT and SIGTERM only ask the spin
    loop to stop (within SPIN_TIMEOUT); the node is destroyed and the context
    shut down after it, and a second SIGINT interrupts at once.  A shutdown
    not done STOP_GRACE s after the signal ends the process (code EXIT_STUCK).  A bad
    parameter or geometry (ValueError, ParameterException) ends the node with
    a one-line error naming it and code 1; the same error raised while the
    node runs is printed with its traceback first.  The process then ends
    with the exit code (:func:`end_process`).
    """
    import signal
    import threading

    import rclpy
    from rclpy.exceptions import ParameterException
    from rclpy.executors import ExternalShutdownException
    from rclpy.signals import SignalHandlerOptions

    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    stop = threading.Event()
    stop_done = threading.Event()  # set once the node and the context are shut down

    def exit_if_stuck():
        if not stop_done.wait(STOP_GRACE):
            print(f'{node_name}: did not stop within {STOP_GRACE:g} s of the signal; '
                  f'exiting without a clean shutdown', file=sys.stderr, flush=True)
            os._exit(EXIT_STUCK)

    def request_stop(signum, frame):
        if not stop.is_set():
            threading.Thread(target=exit_if_stuck, name='stop-grace', daemon=True).start()
        stop.set()
        signal.signal(signal.SIGINT, signal.default_int_handler)

    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, request_stop)
        signal.signal(signal.SIGTERM, request_stop)
    node = None
    executor = None
    code = 0
    spinning = False
    try:
        node = node_class()
        executor, kind = make_executor()
        node.get_logger().info(f'spinning on the {kind} executor')
        freeze_heap()
        executor.add_node(node)
        spinning = True
        while not stop.is_set() and rclpy.ok():
            executor.spin_once(timeout_sec=SPIN_TIMEOUT)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except (ValueError, ParameterException) as error:
        if spinning:  # not a bad parameter: a fault of the node's own, with its traceback
            traceback.print_exc(file=sys.stderr)
        print(f'{node_name}: error: {error}', file=sys.stderr)
        code = 1
    finally:
        # The node first: once it is destroyed its worker hands nothing
        # back, and a task given to a SingleThreadedExecutor shut down raises.
        if node is not None:
            node.destroy_node()
        if executor is not None:
            executor.shutdown()
        rclpy.try_shutdown()
        stop_done.set()
        # Frozen objects are never collected; hand them back so that the
        # interpreter frees them at exit (nanobind reports leaks otherwise).
        gc.unfreeze()
    end_process(code)
