"""The dispatcher's ROS transport: plan requests, results and planner heartbeats over topics.

The policy (liveness, load balance, re-dispatch, fallback) is ROS-free, in
``dlmioc_ros.learning.dispatch``; this module only moves messages:

* ``planner_heartbeat`` (DiagnosticArray, one status per planner, name = planner id) →
  ``PlannerHeard``; at a planner's first heartbeat a publisher on ``plan_requests/<id>`` is
  created, and the planner is *ready* once that publisher has matched its subscription.
* ``send`` encodes a chunk of jobs (``msg_adapters.requests``: weights, context and warm start of
  each) into one message on ``plan_requests/<id>``.
* ``plan_results`` (Float64MultiArray, one record per job of a chunk) → one ``JobAnswer`` per
  record: a result, a ``rejected`` / ``busy`` hand-back, or ``malformed`` when the record cannot be
  decoded (then the dispatcher re-sends the job).

Requests go out and results come in as serialized bytes (``Publisher.publish(bytes)``, a raw
subscription; ``msg_adapters.cdr``): the same wire messages, without the ~85 rclpy message objects
per message that building and reading them took.

Threads: the transport has a node of its own, ``<tuner node name>_transport`` in the tuner's
namespace, spun by rclpy's C++ ``EventsExecutor`` (``make_short_callback_executor``) in a thread of
its own.  Its callbacks only decode and queue; ``wait()`` blocks the tuner thread on a condition.
Answers then cost no wait-set rebuild of the tuner node's multi-threaded executor (~30 entities
with parameter services), the tuner's largest CPU cost outside scoring in a 2-planner run.  Its
topic names are resolved by the tuner node (``resolve_topic_name``: the tuner's namespace and
remaps apply).  It takes no command-line arguments of its own (a global ``__node:=`` remap would
give both nodes one name); its name follows the tuner's: ``__node:=my_tuner`` gives ``my_tuner``
and ``my_tuner_transport``.  It is closed with the evaluator, or at interpreter exit (an
``EventsExecutor`` still spinning then aborts the process).
"""

from __future__ import annotations

import atexit
import collections
import os
import re
import secrets
import threading
import time
from typing import Any, Sequence

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.node import Node
from std_msgs.msg import Float64MultiArray

from dlmioc_ros.learning.dispatch import (
    DispatchOptions,
    Dispatcher,
    EvaluationCancelled,
    JobAnswer,
    PlannerHeard,
)
from dlmioc_ros.learning.evaluators import Evaluator, PlanJob, PlannerSpec
from dlmioc_ros.nodes.common import RELIABLE_QOS, STOP_POLL_PERIOD, make_short_callback_executor
from msg_adapters import (
    AdapterError,
    RecordError,
    decode_plan_results,
    diagnostic_status,
    serialize_plan_requests,
)

__all__ = ["EvaluationCancelled", "RemotePlannerEvaluator", "TopicTransport", "planner_announcement"]

_PLANNER_ID = re.compile(r"^[A-Za-z][A-Za-z0-9_]{0,63}$")
_HANDBACKS = ("rejected", "busy")
_MAX_QUEUED_HEARTBEATS = 10_000


def planner_announcement(spec: PlannerSpec, joint_names: Sequence[str]) -> dict[str, str]:
    """The heartbeat values that make a planner's plans equal to this process's: horizon, joints
    and the fingerprint of model + options (``PlannerSpec.fingerprint``)."""
    return {
        "horizon": str(int(spec.options.horizon)),
        "joint_names": ",".join(joint_names),
        "planner_hash": spec.fingerprint(),
    }


class TopicTransport:
    """``DispatchTransport`` over the tuner node's topics (see the module docstring).

    Args:
        node: the tuner's node: it names the transport's node and resolves its topic names.
        joint_names: the model's joint names (requests and results are mapped by name).
    """

    def __init__(self, node: Node, *, joint_names: Sequence[str]) -> None:
        self.tuner_node = node
        self.joint_names = tuple(joint_names)
        self._log = node.get_logger()
        self.node = Node(
            f"{node.get_name()}_transport",
            namespace=node.get_namespace(),
            context=node.context,
            use_global_arguments=False,
            start_parameter_services=False,
            enable_rosout=False,
        )
        self._cond = threading.Condition()
        # Between batches heartbeats pile up: the oldest beyond the cap are dropped, never the newest.
        self._heartbeats: collections.deque[PlannerHeard] = collections.deque(maxlen=_MAX_QUEUED_HEARTBEATS)
        self._answers: list[JobAnswer] = []
        self._publishers: dict[str, Any] = {}
        self._woken = False
        self._closed = False
        resolve = node.resolve_topic_name  # the node keeps its subscriptions; destroy_node ends them
        self.node.create_subscription(
            DiagnosticArray, resolve("planner_heartbeat"), self._on_heartbeat, RELIABLE_QOS
        )
        self.node.create_subscription(
            Float64MultiArray, resolve("plan_results"), self._on_result, RELIABLE_QOS, raw=True
        )
        self._executor = make_short_callback_executor(node.context)
        self._executor.add_node(self.node)
        self._spinner = threading.Thread(target=self._spin, name="plan_transport", daemon=True)
        self._spinner.start()
        # An EventsExecutor still spinning when the interpreter exits aborts the process (SIGABRT,
        # std::terminate): a transport its owner never closed (a node whose construction failed
        # after this point) is closed at exit.
        atexit.register(self.close)

    def _spin(self) -> None:
        context = self.node.context
        while not self._closed and context.ok():
            try:
                self._executor.spin_once(timeout_sec=STOP_POLL_PERIOD)
            except Exception as err:  # noqa: BLE001 - the context shut down under the wait, or a bug
                if self._closed or not context.ok():
                    return
                self._log.error(f"plan transport: {type(err).__name__}: {err}", throttle_duration_sec=5.0)
                time.sleep(STOP_POLL_PERIOD)  # an error that repeats must not turn into a busy loop

    def now(self) -> float:
        return time.monotonic()

    def _push(self, event: Any) -> None:
        with self._cond:
            if self._closed:
                return
            if isinstance(event, PlannerHeard):
                self._heartbeats.append(event)
            else:
                self._answers.append(event)
            self._cond.notify_all()

    # ------------------------------------------------------------------ callbacks (executor thread)
    def _on_heartbeat(self, msg: DiagnosticArray) -> None:
        now = self.now()
        for status in msg.status:
            pid = status.name
            if not isinstance(pid, str) or not _PLANNER_ID.match(pid):
                self._log.warning(
                    f"ignoring heartbeat of planner {pid!r}: not a topic-name token",
                    throttle_duration_sec=10.0,
                )
                continue
            try:
                reading = diagnostic_status(msg, pid)
            except AdapterError as err:
                self._log.warning(f"ignoring a planner heartbeat: {err}", throttle_duration_sec=10.0)
                continue
            publisher = self._publishers.get(pid)
            if publisher is None and not self._closed:
                publisher = self._publishers[pid] = self.node.create_publisher(
                    Float64MultiArray,
                    self.tuner_node.resolve_topic_name(f"plan_requests/{pid}"),
                    RELIABLE_QOS,
                )
            ready = publisher is not None and publisher.get_subscription_count() > 0
            self._push(PlannerHeard(pid, now, dict(reading.values), ready))

    def _on_result(self, msg: bytes) -> None:  # serialized (raw subscription): decoded by name
        now = self.now()
        try:
            decoded = decode_plan_results(msg, self.joint_names)
        except AdapterError as err:  # not even the records can be told apart: the jobs time out
            self._log.warning(f"ignoring a malformed plan result message: {err}", throttle_duration_sec=5.0)
            return
        answers = []
        for item in decoded:
            if isinstance(item, RecordError):
                self._log.warning(
                    f"plan result {item.key} from {item.planner_id or '?'} is malformed: {item.error}",
                    throttle_duration_sec=5.0,
                )
                if item.key is not None and item.planner_id:
                    answers.append(
                        JobAnswer(item.key, item.planner_id, now, "malformed", message=str(item.error))
                    )
            elif item.status in _HANDBACKS:
                answers.append(
                    JobAnswer(item.request_key, item.planner_id, now, item.status, message=item.message)
                )
            else:
                answers.append(JobAnswer(item.request_key, item.planner_id, now, "result", result=item))
        with self._cond:
            if not self._closed:
                self._answers.extend(answers)
                self._cond.notify_all()

    # ------------------------------------------------------------------ DispatchTransport
    def send(self, planner_id: str, requests: Sequence[tuple[str, PlanJob]]) -> None:
        publisher = self._publishers.get(planner_id)
        if publisher is None:
            return  # closed meanwhile: the dispatcher times the jobs out
        publisher.publish(serialize_plan_requests(requests, self.joint_names))  # no message objects

    def wait(self, timeout: float) -> list[Any]:
        with self._cond:
            if not self._heartbeats and not self._answers and not self._woken and timeout > 0:
                self._cond.wait(timeout=timeout)
            self._woken = False
            events: list[Any] = [*self._heartbeats, *self._answers]
            self._heartbeats.clear()
            self._answers = []
        return events

    def wake(self) -> None:
        with self._cond:
            self._woken = True
            self._cond.notify_all()

    def close(self) -> None:
        with self._cond:
            if self._closed:
                return
            self._closed = True
            self._cond.notify_all()
        atexit.unregister(self.close)
        self._executor.wake()
        self._spinner.join(timeout=5.0)
        if self._spinner.is_alive():  # a callback hangs: leave the node to the process's exit
            self._log.error("plan transport: its executor thread did not stop within 5 s")
            return
        self._executor.shutdown()
        self._publishers.clear()
        self.node.destroy_node()


class RemotePlannerEvaluator(Dispatcher):
    """A ``Dispatcher`` over a ``TopicTransport`` on ``node``: the tuner's remote evaluator.

    Args:
        node: the tuner's node (the transport's node is named after it, ``TopicTransport``).
        spec: this process's planner specification: planners must announce the same
            (``planner_announcement``), so that their plans equal the fallback's.
        joint_names: the n model joint names of the contexts and trajectories.
        fallback: in-process evaluator (``SerialEvaluator``) for jobs no planner can take.
        options: dispatch options.
        tuner_id: first part of the request keys; default ``<node name>_<pid>_<random hex>``.
    """

    def __init__(
        self,
        node: Node,
        *,
        spec: PlannerSpec,
        joint_names: Sequence[str],
        fallback: Evaluator,
        options: DispatchOptions | None = None,
        tuner_id: str | None = None,
    ) -> None:
        transport = TopicTransport(node, joint_names=joint_names)
        try:
            super().__init__(
                transport,
                horizon=spec.options.horizon,
                fallback=fallback,
                expected=planner_announcement(spec, joint_names),
                options=options,
                tuner_id=tuner_id or f"{node.get_name()}_{os.getpid()}_{secrets.token_hex(3)}",
                log=node.get_logger(),
            )
        except BaseException:
            transport.close()  # its executor thread must not outlive a dispatcher that never was
            raise
