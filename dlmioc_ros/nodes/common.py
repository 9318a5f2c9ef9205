"""What every dlmioc_ros node shares: model/planner parameters, QoS profiles, the executor, the lifecycle.

Nodes are thin: parameters -> a frozen config -> core objects; messages -> ``msg_adapters`` -> core.

Threads (the one scheme of every node; README "Threads"): ``run_node`` spins the node in one
``NodeExecutor`` (rclpy's ``MultiThreadedExecutor`` without its busy loop) of ``NODE_THREADS``
threads; the planner, whose callbacks all return at once, in rclpy's single-threaded C++
``EventsExecutor`` (``make_short_callback_executor``). A node's input callbacks, services and
parameter callbacks share its default (mutually exclusive) callback group, so the state they touch
has one writer at a time; work that blocks for long gets a ``MutuallyExclusiveCallbackGroup`` of its
own (the tuner's generations, the recorder's bag writes), driven by a timer or a guard condition,
so inputs, heartbeats and status stay on time. The node modules start no threads, queues or pools
of their own. Two workers run outside the executor: the ROS-free ``learning.plan_service.PlanService``
of the planner, which owns the optimizer (not thread-safe) and a priority queue (live goals first,
``busy`` answers beyond ``max_pending``); and the tuner's remote-evaluator transport
(``nodes.remote_evaluator.TopicTransport``), a node of its own spun by an ``EventsExecutor`` in one
thread, so that planner answers are taken in while a generation waits for them.
"""

from __future__ import annotations

import faulthandler
import hashlib
import math
import os
import signal
import sys
import threading
from dataclasses import dataclass
from typing import Any, Callable, Sequence

import rclpy
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, SetParametersResult
from rclpy.exceptions import ParameterException
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy_impl
from rclpy.context import Context
from rclpy.executors import (
    ConditionReachedException,
    Executor,
    ExternalShutdownException,
    MultiThreadedExecutor,
    ShutdownException,
    TimeoutException,
)
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from rclpy.signals import SignalHandlerOptions
from rclpy.task import Task

from dlmioc_ros.errors import DlmiocError
from dlmioc_ros.nodes.errors import NodeConfigError
from dlmioc_ros.learning import PlannerSpec
from dlmioc_ros.learning.evaluators import FailedPlan
from dlmioc_ros.options import OptionError, OptionSpec
from dlmioc_ros.planning import ParameterSpace, PlannerOptions
from dlmioc_ros.robot import LWR_DEFAULT_POSTURE, LWR_KEY_POINTS, RobotModelError
from dlmioc_ros.robot.config import ROBOT_PARAMETERS, RobotConfig
from msg_adapters import encode_plan_result

# The C layer's error, through rclpy's implementation module (no private import).
RCLError = _rclpy_impl.RCLError

__all__ = [
    "DEMO_HISTORY",
    "DEMO_QOS",
    "LATCHED_QOS",
    "RELIABLE_QOS",
    "SENSOR_QOS",
    "NODE_THREADS",
    "EMPTY_DOUBLE_LISTS",
    "ModelConfig",
    "NodeExecutor",
    "declare",
    "declare_option",
    "declare_options",
    "declare_model_parameters",
    "encodable_result",
    "make_executor",
    "make_short_callback_executor",
    "message_digest",
    "option_checker",
    "read_model_config",
    "reject_non_finite",
    "run_node",
]

# θ and the scene: the latest value matters and late joiners must get it (like robot_description).
LATCHED_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=1,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)
# Requests, results and demos: nothing may be dropped; a deep queue absorbs a generation's burst.
RELIABLE_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=200, reliability=ReliabilityPolicy.RELIABLE)
# Recorded demos (demos/trajectory): a tuner that (re)starts later still gets the publisher's last
# DEMO_HISTORY demos and drops those it has by key (tuning_session.claim).  Both ends need it: a
# transient-local subscription does not match a volatile publisher (``ros2 topic pub`` is
# transient local by default; RViz's Publish Point is not, so demos/grasp stays RELIABLE_QOS).
DEMO_HISTORY = 1000
DEMO_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=DEMO_HISTORY,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)
# Joint states: best-effort subscription matches both reliable and best-effort publishers.
SENSOR_QOS = qos_profile_sensor_data


def declare(
    node: Node,
    name: str,
    default: object,
    description: str,
    *,
    read_only: bool = False,
    float_range: tuple[float, float] | None = None,
    int_range: tuple[int, int] | None = None,
    constraints: str = "",
    dynamic: bool = False,
) -> None:
    """Declare one parameter with a full ``ParameterDescriptor``.

    ``constraints`` goes to ``additional_constraints`` (shown by ``ros2 param describe``): the
    allowed values of a choice or the shape of an array, which the numeric ranges cannot say.
    """
    descriptor = ParameterDescriptor(
        description=description,
        read_only=read_only,
        additional_constraints=constraints,
        dynamic_typing=dynamic,
    )
    if float_range is not None:
        descriptor.floating_point_range = [
            FloatingPointRange(from_value=float(float_range[0]), to_value=float(float_range[1]), step=0.0)
        ]
    if int_range is not None:
        descriptor.integer_range = [
            IntegerRange(from_value=int(int_range[0]), to_value=int(int_range[1]), step=0)
        ]
    if isinstance(default, (list, tuple)) and not default:
        # rclpy types an empty list as BYTE_ARRAY and would reject a string-array override; an
        # empty override (``-p name:=[]``) of a dynamically typed parameter reads as None.
        descriptor.dynamic_typing = True
    node.declare_parameter(name, default, descriptor)


def declare_option(node: Node, spec: OptionSpec) -> None:
    """Declare the ROS parameter of an ``OptionSpec`` (its default, range, description, constraints)."""
    float_range = int_range = None
    if spec.low is not None or spec.high is not None:
        bounds = (spec.low if spec.low is not None else -1e300, spec.high if spec.high is not None else 1e300)
        if spec.kind is int:
            int_range = (int(bounds[0]), int(bounds[1]))
        elif spec.kind is float:
            float_range = bounds
    default = list(spec.default) if isinstance(spec.default, (list, tuple)) else spec.default
    declare(
        node,
        spec.name,
        default,
        spec.description,
        read_only=spec.read_only,
        float_range=float_range,
        int_range=int_range,
        constraints=spec.constraints,
    )


def declare_options(node: Node, specs: Sequence[OptionSpec]) -> dict[str, Any]:
    """Declare every spec's parameter and return the values the node starts with, by name."""
    for spec in specs:
        declare_option(node, spec)
    return {spec.name: node.get_parameter(spec.name).value for spec in specs}


def option_checker(specs: Sequence[OptionSpec]) -> Callable[[Sequence[Parameter]], SetParametersResult]:
    """An on-set callback: ``reject_non_finite``, then ``OptionSpec.check`` of each spec's parameter."""
    by_name = {spec.name: spec for spec in specs}

    def check(params: Sequence[Parameter]) -> SetParametersResult:
        result = reject_non_finite(params)
        for param in params if result.successful else ():
            try:
                if param.name in by_name:
                    by_name[param.name].check(param.value)
            except (OptionError, TypeError, ValueError) as err:
                return SetParametersResult(successful=False, reason=f"parameter {err}")
        return result

    return check


_MODEL_PARAMETERS: tuple[tuple[str, object, str, dict[str, Any]], ...] = (
    (
        "robot_description",
        "",
        "URDF XML of the arm (robot_state_publisher convention); wins over urdf_path",
        {},
    ),
    (
        "urdf_path",
        "",
        "URDF file of the arm (a path or package://<pkg>/<path>); empty = the bundled KUKA LWR 4+",
        {},
    ),
    ("end_effector", "lwr_palm", "end-effector frame (goal and sketch frame)", {}),
    (
        "planned_joints",
        [],
        "joints a plan moves; empty = the movable joints from the root to end_effector",
        {"constraints": "movable joints of the URDF, no mimic joints"},
    ),
    (
        "held_joints",
        [],
        "joints not planned held at held_positions (the others: mid-range; a mimic joint follows its leader)",
        {"constraints": "movable joints of the URDF, not planned"},
    ),
    (
        "held_positions",
        [],
        "position in rad or m of each held_joints entry",
        {"constraints": "one per held joint, within its limits"},
    ),
    (
        "key_points",
        [kp.frame for kp in LWR_KEY_POINTS],
        "key-point frames for costs, losses and obstacle checks",
        {"constraints": "frames of the URDF", "dynamic": True},
    ),
    (
        "key_point_radii",
        [kp.radius for kp in LWR_KEY_POINTS],
        "collision radius in m of each key point; empty = 0.05 each (the LWR's for its frames)",
        {"constraints": "one per key point, >= 0, or empty", "dynamic": True},
    ),
    (
        "default_posture",
        list(LWR_DEFAULT_POSTURE),
        "q_default in rad of the planned joints, model order; empty = mid-range (the default "
        "applies to the LWR's joints only, mid-range elsewhere)",
        {"constraints": "one per planned joint, within the limits, or empty", "dynamic": True},
    ),
    ("horizon", 20, "optimized steps T per plan", {"int_range": (3, 1000)}),
    (
        "duration",
        2.0,
        "motion duration in s where no learned duration model times the plan (the tuner's timing)",
        {"float_range": (0.1, 120.0)},
    ),
    (
        "exposed_parameters",
        [],
        "θ entries the tuner searches, in order; empty = per-planned-joint velocity weights + "
        "task/cylinder/posture weights",
        {"constraints": "names of the θ registry (README), no repeats"},
    ),
)
"""(name, default, description, descriptor options) of the read-only model parameters."""


def declare_model_parameters(node: Node) -> None:
    """Robot model, key points, planner horizon and the θ layout (read-only: fixed at start).

    The robot ones (``robot.config.ROBOT_PARAMETERS``) are what a robot file sets
    (``--ros-args --params-file robot.yaml``, README "Your robot"); their lists are dynamically
    typed, so an empty override (``-p default_posture:=[]``) means "the default for this robot".
    """
    for name, default, description, options in _MODEL_PARAMETERS:
        declare(node, name, default, description, read_only=True, **options)


EMPTY_DOUBLE_LISTS = ("held_positions",)
"""Parameters declared as an empty list of numbers (rclpy cannot type an empty list)."""


@dataclass(frozen=True)
class ModelConfig:
    """The model/planner part of a node's parameters, validated.

    Attributes:
        spec: picklable planner specification (URDF XML, key points, end effector, held joints,
            options).
        exposed: θ entry names in order.
    """

    spec: PlannerSpec
    exposed: tuple[str, ...] | None

    def parameter_space(self, joint_names: Sequence[str]) -> ParameterSpace:
        """θ layout; ``exposed=None`` means the default set for these joints (``default_exposed``)."""
        return ParameterSpace(joint_names, self.exposed)


def read_model_config(node: Node) -> ModelConfig:
    """Read the parameters of ``declare_model_parameters``; raises NodeConfigError naming the bad one."""
    values = {name: node.get_parameter(name).value for name in ROBOT_PARAMETERS}
    try:
        robot = RobotConfig.from_values(values)
        spec = PlannerSpec.from_robot(
            robot,
            PlannerOptions(
                horizon=int(node.get_parameter("horizon").value),
                duration=float(node.get_parameter("duration").value),
            ),
        )
    except RobotModelError as err:
        raise NodeConfigError(str(err)) from err
    return ModelConfig(spec=spec, exposed=robot.exposed)


def message_digest(msg: object) -> str:
    """A digest of a message's field values: the same message met again (a replayed history).

    From ``repr`` (every field, floats exactly, any NaN as ``nan``), not from the serialized
    bytes: those differed between two processes for the same message with a NaN in it, so a
    restarted tuner took a refused message for a new one."""
    return hashlib.sha1(repr(msg).encode(), usedforsecurity=False).hexdigest()


def encodable_result(result: Any, key: str, result_args: Sequence[Any]) -> Any:
    """``result``, or a ``FailedPlan`` saying why it cannot be encoded as the answer to ``key``
    (``result_args``: ``encode_plan_result``'s planner id, joint names and message types)."""
    try:
        encode_plan_result(result, key, *result_args)
    except DlmiocError as err:
        return FailedPlan(status="numerical_failure", message=str(err))
    return result


def reject_non_finite(params: Sequence[Parameter]) -> SetParametersResult:
    """On-set callback part: reject NaN / inf for double parameters (a range alone lets NaN in)."""
    for param in params:
        value = param.value
        if isinstance(value, float) and not math.isfinite(value):
            return SetParametersResult(
                successful=False, reason=f"parameter {param.name} must be finite, got {value}"
            )
        if isinstance(value, (list, tuple)) and any(
            isinstance(v, float) and not math.isfinite(v) for v in value
        ):
            return SetParametersResult(successful=False, reason=f"parameter {param.name} contains NaN or inf")
    return SetParametersResult(successful=True)


# How long the main thread may sit in one wait before it looks at the stop flag again.
STOP_POLL_PERIOD = 0.1  # s
# Executor threads: one may block in a long callback (a generation, a bag write) while the input
# group and the status timer each still get one; one is spare.
NODE_THREADS = 4


_START_WAIT = 0.02  # s the spinning thread waits for a pool thread to start a submitted callback


class NodeExecutor(MultiThreadedExecutor):
    """rclpy's ``MultiThreadedExecutor`` without its busy loop while a callback waits for a thread.

    rclpy (Jazzy) yields a task again from every ``spin_once`` until a pool thread has started it,
    and each time rebuilds the wait set and submits the task once more.  The pool thread needs the
    GIL the spinning thread holds, so every message cost ~5 ms (the GIL switch interval) of such
    spinning: measured in the tuner, ~11 wait sets per message and ~0.1 CPU-s per generation taken
    from the planners on a 2-core machine.  Here a task is submitted once; while it has not started,
    ``spin_once`` blocks on its start (releasing the GIL) instead.  A started coroutine that is
    yielded again (it awaits a future) is resubmitted as rclpy does.
    """

    def __init__(self, num_threads: int, *, context: Context | None = None) -> None:
        super().__init__(num_threads=num_threads, context=context)
        self._queued: dict[Task, threading.Event] = {}  # submitted, not started yet

    def _run(self, task: Task, started: threading.Event) -> None:
        self._queued.pop(task, None)
        started.set()
        task()

    def _spin_once_impl(
        self, timeout_sec: Any = None, wait_condition: Callable[[], bool] = lambda: False
    ) -> None:
        try:
            task, _, _ = self.wait_for_ready_callbacks(timeout_sec, None, wait_condition)
        except (ExternalShutdownException, ShutdownException, TimeoutException, ConditionReachedException):
            return
        started = self._queued.get(task)
        if started is not None:
            started.wait(_START_WAIT)  # then look again: other work may be ready meanwhile
            return
        started = self._queued[task] = threading.Event()
        self._executor.submit(self._run, task, started)
        self._futures.append(task)
        for future in self._futures[:]:
            if future.done():
                self._futures.remove(future)
                future.result()  # raise any exceptions, as rclpy does


def make_executor(context: Context | None = None) -> MultiThreadedExecutor:
    """The executor the tuner and the recorder run in (see the module docstring); tests spin
    nodes in it too."""
    return NodeExecutor(num_threads=NODE_THREADS, context=context)


def make_short_callback_executor(context: Context | None = None) -> Executor:
    """The executor of a node whose callbacks all return at once (the planner: its solves run on
    ``PlanService``'s worker): rclpy's C++ ``EventsExecutor``, one thread that never rebuilds a wait
    set.  Measured in a 2-planner tuning run it cuts the planners' CPU outside the solver by about
    a third (~10 ms per generation and planner), CPU the solvers share the cores with.  ``NodeExecutor``
    where the rclpy build has no ``EventsExecutor``."""
    try:
        from rclpy.experimental import EventsExecutor
    except ImportError:  # an rclpy without the experimental executors
        return make_executor(context)
    return EventsExecutor(context=context)


def run_node(
    make_node: Callable[[], Node],
    args: Sequence[str] | None = None,
    *,
    make_runner: Callable[[Context], Executor] = make_executor,
) -> int:
    """Jazzy lifecycle: init, build, spin until Ctrl-C / SIGTERM / shutdown, destroy, try_shutdown.

    The node is spun by ``make_runner(node.context)`` (default ``make_executor``); its
    ``destroy_node`` ends the long work of its own callback groups (the executor no longer hands
    out callbacks then).  A node that reports ``abandoned_work`` (a callback that outlived its
    grace, e.g. an in-process generation of the tuner) ends the process at once instead of
    waiting for that thread.

    SIGINT and SIGTERM are handled here, not by rclpy: rclpy's deferred handler thread now and
    then lost a SIGTERM (about 1 run in 7 of the bag-replay test: the handler was installed, the
    signal delivered, and the executor never woke).  A Python handler only sets a flag; the
    executor spins in ``STOP_POLL_PERIOD`` slices and the loop ends at the next slice, so no
    callback is cut in half.  A second signal raises ``KeyboardInterrupt`` for a node whose
    teardown hangs.  ``kill -USR1 <pid>`` prints every thread's Python stack to stderr.
    """
    faulthandler.register(signal.SIGUSR1, all_threads=True)
    stop = threading.Event()

    def request_stop(signum: int, frame: object) -> None:
        if stop.is_set():
            raise KeyboardInterrupt
        stop.set()

    previous = {sig: signal.signal(sig, request_stop) for sig in (signal.SIGINT, signal.SIGTERM)}
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    node: Node | None = None
    try:
        node = make_node()
        runner = make_runner(node.context)
        runner.add_node(node)
        while not stop.is_set() and node.context.ok():
            runner.spin_once(timeout_sec=STOP_POLL_PERIOD)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except RCLError:
        # The node shut its own context down (tuner exit_when_done) under a running wait or
        # publish; rclpy then raises RCLError instead of ExternalShutdownException (ros2/rclpy#398).
        if rclpy.ok(context=node.context if node is not None else None):
            raise
    except (DlmiocError, ParameterException) as err:
        # Bad parameters at start-up (out of range, wrong type, inconsistent): say which and
        # exit non-zero instead of a traceback.
        (node.get_logger() if node else rclpy.logging.get_logger("dlmioc_ros")).fatal(str(err))
        return 2
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    if getattr(node, "abandoned_work", False):
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(0)  # the interpreter would join the executor thread still running that work
    return 0
