"""RemotePlannerEvaluator: the learning ``Evaluator`` protocol over ROS topics, served by planner nodes.

The tuner node hands a generation (a batch of ``PlanJob``\\ s) to :meth:`RemotePlannerEvaluator.evaluate`,
which spreads it over the planner nodes that are alive and returns one result per job, in job
order.  Nothing a planner does (dying, hanging, answering garbage or twice) can stall the tuner.

Threads: ``evaluate()`` runs in the tuner's worker thread and blocks on a condition variable;
the subscription callbacks (heartbeats, results) run in the executor that spins the tuner node in
another thread and only fill thread-safe state.  The node must therefore be spun by an executor
in a different thread than the one calling ``evaluate()`` (e.g. ``MultiThreadedExecutor`` or a
``SingleThreadedExecutor`` spinning in the main thread while the tuner loop runs in a worker).
Called from inside a callback of a single-threaded executor spinning the same node, no heartbeat
is ever heard, so everything goes to the fallback (slow, but no dead-lock).

Policy:

* **Liveness.** A planner is *alive* while its last ``planner_heartbeat`` (status name = planner
  id) is younger than ``heartbeat_timeout``; a new ``session`` value in its heartbeat means it
  restarted under the same id, and the jobs in flight to it are re-dispatched.  It is *usable* when it is alive, *compatible* (its
  heartbeat's ``horizon``, ``theta_names`` and ``joint_names`` equal ours; otherwise a warning is
  logged once and it is never used) and its ``plan_requests/<id>`` publisher (created at its first
  heartbeat) has matched its subscription.
* **Dispatch.** Each job goes to the usable planner with the fewest jobs in flight (ties: round
  robin), at most ``max_in_flight`` per planner.  The request key is
  ``"<tuner id>/<batch counter>/<job index>"``; it stays the same when the job is re-sent.
* **Results** on ``plan_results`` are matched by key; results for keys not in flight (an earlier
  batch, a previous tuner run, a duplicate after a re-dispatch: the first answer wins) are
  ignored and counted as stale.  A result with a trajectory of the wrong shape counts as bad.
* **Re-dispatch.** A job whose planner stopped being alive, that exceeded ``job_timeout`` since
  it was sent, or that came back ``busy`` or malformed, is sent again, preferably to a planner it
  has not been sent to.  A planner that let a job time out gets no new jobs of the batch until it
  answers again (unless all usable planners are in that state).  After ``max_attempts``
  dispatches a job is solved by the fallback.
* **Rejected jobs** (the planner could not use the request: an unknown goal frame, a context the
  planner refuses) go straight to the fallback, which solves them or raises the same error an
  in-process evaluation would; the planner stays in use.
* **Fallback.** When no usable planner remains (or none was alive when the batch started, after
  waiting up to ``planner_wait`` s for one), the not-yet-dispatched jobs are solved by the
  in-process ``fallback`` evaluator, in one call; jobs in flight to live planners keep waiting
  for them.  With ``fallback="never"`` a ``LearningError`` is raised instead.

Statistics (:meth:`stats`, :attr:`last_batch`): jobs per planner, remote and fallback jobs,
re-dispatches, time-outs, rejections, stale and bad results: for the tuner's progress message.
"""

from __future__ import annotations

import collections
import itertools
import math
import os
import re
import secrets
import threading
import time
from dataclasses import dataclass, field
from typing import Any, Sequence

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.callback_groups import CallbackGroup, MutuallyExclusiveCallbackGroup
from rclpy.node import Node
from std_msgs.msg import Float64MultiArray
from trajectory_msgs.msg import JointTrajectory

from dlmioc_ros.learning.errors import LearningError
from dlmioc_ros.learning.evaluators import Evaluator, PlanJob, PlanResultLike
from dlmioc_ros.nodes.common import RELIABLE_QOS
from msg_adapters import (
    AdapterError,
    RemotePlanResult,
    decode_plan_result,
    diagnostic_status,
    encode_plan_request,
    parse_result_tag,
    rclpy_types,
)

__all__ = ["FALLBACK_POLICIES", "EvaluationCancelled", "RemoteEvaluatorOptions", "RemotePlannerEvaluator"]

FALLBACK_POLICIES = ("no_planner", "never")
_PLANNER_ID = re.compile(r"^[A-Za-z][A-Za-z0-9_]{0,63}$")
_RETRY_STATUSES = ("rejected", "busy")


class EvaluationCancelled(LearningError):
    """``evaluate()`` was stopped by ``cancel()`` or ``close()`` (shutdown), not by bad input."""


@dataclass(frozen=True, kw_only=True)
class RemoteEvaluatorOptions:
    """How the remote evaluator dispatches and when it gives up on a planner.

    Attributes:
        job_timeout: s from sending a job until it is re-dispatched if no result came (a planner
            solves up to ``PlannerOptions.max_solve_time`` per plan, queued behind at most
            ``max_in_flight - 1`` others).
        max_in_flight: jobs sent to one planner and not yet answered, at most.
        heartbeat_timeout: s without a heartbeat after which a planner counts as dead.
        max_attempts: dispatches of one job before the fallback solves it.
        planner_wait: s ``evaluate()`` waits for a first live planner before using the fallback.
        fallback: ``"no_planner"`` (use the fallback evaluator when no planner is usable) or
            ``"never"`` (raise ``LearningError`` instead).
        poll_period: s between checks for time-outs and dead planners while waiting.
    """

    job_timeout: float = 30.0
    max_in_flight: int = 4
    heartbeat_timeout: float = 2.0
    max_attempts: int = 3
    planner_wait: float = 0.0
    fallback: str = "no_planner"
    poll_period: float = 0.05

    def __post_init__(self) -> None:
        for name in ("job_timeout", "heartbeat_timeout", "poll_period"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise LearningError(f"RemoteEvaluatorOptions.{name} must be finite and > 0, got {value!r}")
        if not (isinstance(self.planner_wait, (int, float)) and math.isfinite(self.planner_wait) and self.planner_wait >= 0):
            raise LearningError(f"RemoteEvaluatorOptions.planner_wait must be finite and >= 0, got {self.planner_wait!r}")
        for name in ("max_in_flight", "max_attempts"):
            value = getattr(self, name)
            if not (isinstance(value, int) and not isinstance(value, bool) and value >= 1):
                raise LearningError(f"RemoteEvaluatorOptions.{name} must be an int >= 1, got {value!r}")
        if self.fallback not in FALLBACK_POLICIES:
            raise LearningError(f"RemoteEvaluatorOptions.fallback must be one of {FALLBACK_POLICIES}, got {self.fallback!r}")


@dataclass
class _Planner:
    """What the evaluator knows about one planner (guarded by the evaluator's lock)."""

    planner_id: str
    last_seen: float
    publisher: Any = None
    compatible: bool = True
    reason: str = ""
    values: dict[str, str] = field(default_factory=dict)
    incarnation: int = 0  # bumped when the heartbeat's session changes (the planner restarted)


@dataclass(frozen=True)
class _Retry:
    """An answer that asks for a re-dispatch: ``rejected`` / ``busy`` status, or a malformed result."""

    planner_id: str
    status: str
    message: str


class RemotePlannerEvaluator:
    """Evaluates plan jobs on planner nodes (see the module docstring for the policy).

    Args:
        node: the tuner's node; spun by an executor in another thread than ``evaluate()``'s.
        theta_names: the d θ names of ``PlanJob.theta`` (= the planners' ``exposed_parameters``).
        joint_names: the n model joint names of the contexts and trajectories.
        horizon: T; every trajectory has T + 1 rows (planners with another T are not used).
        fallback: in-process evaluator (``SerialEvaluator``) for jobs no planner can take.
        options: dispatch options.
        tuner_id: first part of the request keys; default ``<node name>_<pid>_<random hex>`` so
            that a restarted tuner ignores answers meant for its previous run.
        callback_group: for the two subscriptions; default a new mutually exclusive group (so a
            ``MultiThreadedExecutor`` runs them beside the tuner's own callbacks).
    """

    def __init__(
        self,
        node: Node,
        *,
        theta_names: Sequence[str],
        joint_names: Sequence[str],
        horizon: int,
        fallback: Evaluator,
        options: RemoteEvaluatorOptions | None = None,
        tuner_id: str | None = None,
        callback_group: CallbackGroup | None = None,
    ) -> None:
        self.node = node
        self.theta_names = tuple(theta_names)
        self.joint_names = tuple(joint_names)
        self.horizon = int(horizon)
        self.fallback = fallback
        self.options = options or RemoteEvaluatorOptions()
        if int(getattr(fallback, "horizon", self.horizon)) != self.horizon:
            raise LearningError(f"fallback evaluator has horizon {fallback.horizon}, expected {self.horizon}")
        self.tuner_id = tuner_id or f"{node.get_name()}_{os.getpid()}_{secrets.token_hex(3)}"
        self._types = rclpy_types()
        self._log = node.get_logger()
        self._expected = {
            "horizon": str(self.horizon),
            "theta_names": ",".join(self.theta_names),
            "joint_names": ",".join(self.joint_names),
        }
        self._cond = threading.Condition()
        self._planners: dict[str, _Planner] = {}
        self._wanted: set[str] = set()
        self._arrived: dict[str, RemotePlanResult | _Retry] = {}
        self._batches = itertools.count()
        self._rr = itertools.count()
        self._totals: collections.Counter[str] = collections.Counter()
        self._per_planner: collections.Counter[str] = collections.Counter()
        self.last_batch: dict[str, Any] = {}
        self._closed = False
        self._cancelled = False
        group = callback_group or MutuallyExclusiveCallbackGroup()
        self._subscriptions = [
            node.create_subscription(DiagnosticArray, "planner_heartbeat", self._on_heartbeat, RELIABLE_QOS, callback_group=group),
            node.create_subscription(JointTrajectory, "plan_results", self._on_result, RELIABLE_QOS, callback_group=group),
        ]

    # ------------------------------------------------------------------ callbacks (executor thread)
    def _on_heartbeat(self, msg: DiagnosticArray) -> None:
        now = time.monotonic()
        for status in msg.status:
            pid = status.name
            try:
                reading = diagnostic_status(msg, pid)
            except AdapterError as err:
                self._log.warn(f"ignoring a planner heartbeat: {err}", throttle_duration_sec=10.0)
                continue
            if not _PLANNER_ID.match(pid):
                self._log.warn(f"ignoring heartbeat of planner {pid!r}: not a topic-name token", throttle_duration_sec=10.0)
                continue
            with self._cond:
                if self._closed:
                    return
                planner = self._planners.get(pid)
                new = planner is None
                if new:
                    planner = self._planners[pid] = _Planner(pid, now)
                if not new and reading.values.get("session") != planner.values.get("session"):
                    planner.incarnation += 1  # its queue is gone: jobs in flight to it are lost
                    self._log.warn(f"planner {pid} restarted")
                planner.last_seen, planner.values = now, reading.values
                wrong = {k: (reading.values.get(k), v) for k, v in self._expected.items() if reading.values.get(k) != v}
                if wrong and planner.compatible:
                    planner.compatible = False
                    planner.reason = "; ".join(f"{k} is {got!r}, expected {want!r}" for k, (got, want) in wrong.items())
                    self._log.warn(f"planner {pid} is incompatible and will not be used: {planner.reason}")
                if new:
                    planner.publisher = self.node.create_publisher(Float64MultiArray, f"plan_requests/{pid}", RELIABLE_QOS)
                    self._log.info(f"planner {pid} is alive")
                self._cond.notify_all()

    def _on_result(self, msg: JointTrajectory) -> None:
        try:
            tag = parse_result_tag(msg.header.frame_id)
        except AdapterError as err:
            self._count("bad_results")
            self._log.warn(f"ignoring a plan result with a bad tag: {err}", throttle_duration_sec=5.0)
            return
        key = tag["key"]
        with self._cond:
            if key not in self._wanted or isinstance(self._arrived.get(key), RemotePlanResult):
                self._totals["stale_results"] += 1
                return
        answer: RemotePlanResult | _Retry
        if tag["status"] in _RETRY_STATUSES:
            answer = _Retry(tag["planner"], tag["status"], tag["message"])
        else:
            try:
                answer = decode_plan_result(msg, self.joint_names)
                if answer.trajectory is not None and answer.trajectory.shape != (self.horizon + 1, len(self.joint_names)):
                    raise AdapterError(f"trajectory has shape {answer.trajectory.shape}, expected ({self.horizon + 1}, {len(self.joint_names)})")
            except AdapterError as err:
                self._count("bad_results")
                self._log.warn(f"plan result {key} from {tag['planner']} is malformed: {err}")
                answer = _Retry(tag["planner"], "malformed", str(err))
        with self._cond:
            # A result replaces a retry request that is still unread; nothing replaces a result.
            if key in self._wanted and (key not in self._arrived or isinstance(answer, RemotePlanResult) and isinstance(self._arrived[key], _Retry)):
                self._arrived[key] = answer
                self._cond.notify_all()

    def _count(self, name: str, amount: int = 1) -> None:
        with self._cond:
            self._totals[name] += amount

    # ------------------------------------------------------------------ queries
    def live_planners(self) -> list[str]:
        """Ids of the planners that are alive, compatible and matched (usable), sorted."""
        with self._cond:
            return sorted(self._usable(time.monotonic()))

    def _alive(self, planner: _Planner, now: float) -> bool:
        return now - planner.last_seen <= self.options.heartbeat_timeout

    def _usable(self, now: float) -> list[str]:
        """Usable planner ids (call with the lock held)."""
        return [
            pid for pid, p in self._planners.items()
            if p.compatible and self._alive(p, now) and p.publisher is not None and p.publisher.get_subscription_count() > 0
        ]

    def stats(self) -> dict[str, Any]:
        """Totals since construction: batches, jobs, remote, fallback, redispatched, timeouts,
        rejected, stale_results, bad_results, and ``per_planner`` (jobs answered by each)."""
        with self._cond:
            out: dict[str, Any] = {k: int(self._totals.get(k, 0)) for k in (
                "batches", "jobs", "remote", "fallback", "redispatched", "timeouts", "rejected", "stale_results", "bad_results")}
            out["per_planner"] = dict(self._per_planner)
            return out

    # ------------------------------------------------------------------ evaluate (tuner thread)
    def evaluate(self, jobs: Sequence[PlanJob]) -> list[PlanResultLike]:
        """One result per job, in job order (blocks until every job has a result)."""
        if self._closed or self._cancelled:
            raise EvaluationCancelled("RemotePlannerEvaluator is closed")
        jobs = list(jobs)
        if not jobs:
            return []
        opts = self.options
        batch = next(self._batches)
        keys = [f"{self.tuner_id}/{batch}/{i}" for i in range(len(jobs))]
        index = {key: i for i, key in enumerate(keys)}
        results: list[PlanResultLike | None] = [None] * len(jobs)
        attempts = [0] * len(jobs)
        tried: list[set[str]] = [set() for _ in jobs]
        suspect: set[str] = set()  # planners that let a job of this batch time out
        messages: dict[int, Any] = {}
        in_flight: dict[int, tuple[str, float, int]] = {}  # job -> (planner id, deadline, incarnation)
        load: collections.Counter[str] = collections.Counter()
        queue: collections.deque[int] = collections.deque(range(len(jobs)))
        stats: collections.Counter[str] = collections.Counter()
        per_planner: collections.Counter[str] = collections.Counter()
        started = time.monotonic()

        def requeue(i: int, reason: str) -> None:
            stats["redispatched"] += 1
            queue.appendleft(i)
            self._log.warn(f"job {keys[i]} ({jobs[i].demo_key}, candidate {jobs[i].candidate}): {reason}; re-dispatching")

        with self._cond:
            self._wanted.update(keys)
            if opts.planner_wait > 0 and not self._usable(started):
                self._cond.wait_for(lambda: self._cancelled or bool(self._usable(time.monotonic())), timeout=opts.planner_wait)
        try:
            while any(r is None for r in results):
                sends: list[tuple[int, str, Any]] = []
                to_fallback: list[int] = []
                with self._cond:
                    if self._cancelled:
                        raise EvaluationCancelled(f"batch {batch} cancelled with {sum(r is None for r in results)} of {len(jobs)} jobs open")
                    now = time.monotonic()
                    # 1. answers
                    for key in [k for k in self._arrived if k in index]:
                        answer = self._arrived.pop(key)
                        i = index[key]
                        if results[i] is not None:
                            continue
                        if isinstance(answer, _Retry):
                            # Only the planner the job is now assigned to can hand it back.
                            if i not in in_flight or in_flight[i][0] != answer.planner_id:
                                continue
                            load[in_flight.pop(i)[0]] -= 1
                            if answer.status == "rejected":
                                # The job itself is bad (compatibility is checked on heartbeats):
                                # the fallback solves it or raises, exactly as in-process.
                                stats["rejected"] += 1
                                self._log.error(f"planner {answer.planner_id} rejected {key}: {answer.message}; solving it in-process")
                                to_fallback.append(i)
                            else:
                                requeue(i, f"{answer.planner_id} answered {answer.status}: {answer.message[:200]}")
                            continue
                        if i in in_flight:  # first answer wins, whoever sent it
                            load[in_flight.pop(i)[0]] -= 1
                        results[i] = answer
                        suspect.discard(answer.planner_id)
                        if i in queue:
                            queue.remove(i)
                        per_planner[answer.planner_id] += 1
                        # The answer is final: later duplicates of this key are stale.
                        self._wanted.discard(key)
                    # 2. dead planners and time-outs
                    for i, (pid, deadline, incarnation) in list(in_flight.items()):
                        planner = self._planners.get(pid)
                        dead = (planner is None or not self._alive(planner, now) or not planner.compatible
                                or planner.incarnation != incarnation)
                        if dead or now > deadline:
                            del in_flight[i]
                            load[pid] -= 1
                            if not dead:
                                stats["timeouts"] += 1
                                suspect.add(pid)
                            requeue(i, f"planner {pid} {'is gone' if dead else f'did not answer within {opts.job_timeout} s'}")
                    # 3. dispatch to usable planners with a free slot
                    usable = self._usable(now)
                    if queue and not usable:
                        if opts.fallback == "never":
                            raise LearningError(
                                f"no usable planner for {len(queue)} jobs of batch {batch} (fallback='never'); "
                                f"known planners: {self._describe(now)}"
                            )
                        to_fallback.extend(queue)
                        queue.clear()
                    # A planner that let a job time out gets nothing new until it answers again
                    # (unless every usable planner is in that state).
                    trusted = [pid for pid in usable if pid not in suspect] or usable
                    while queue and trusted:
                        free = [pid for pid in trusted if load[pid] < opts.max_in_flight]
                        if not free:
                            break
                        i = queue.popleft()
                        if attempts[i] >= opts.max_attempts:
                            to_fallback.append(i)
                            continue
                        turn = next(self._rr)
                        # Least loaded, preferring planners this job has not been sent to; ties round robin.
                        pid = min(free, key=lambda p: (p in tried[i], load[p], (trusted.index(p) - turn) % len(trusted)))
                        attempts[i] += 1
                        tried[i].add(pid)
                        if i not in messages:
                            messages[i] = encode_plan_request(jobs[i], keys[i], self.theta_names, self.joint_names, self._types)
                        in_flight[i] = (pid, now + opts.job_timeout, self._planners[pid].incarnation)
                        load[pid] += 1
                        sends.append((i, pid, self._planners[pid].publisher))
                for i, pid, publisher in sends:
                    publisher.publish(messages[i])
                # 4. fallback, outside the lock (planner answers keep arriving meanwhile)
                if to_fallback:
                    to_fallback.sort()
                    self._log.info(f"batch {batch}: {len(to_fallback)} jobs solved in-process by the fallback evaluator")
                    for i, result in zip(to_fallback, self.fallback.evaluate([jobs[i] for i in to_fallback])):
                        results[i] = result
                        with self._cond:
                            self._wanted.discard(keys[i])
                    stats["fallback"] += len(to_fallback)
                    continue
                if sends:
                    continue
                # 5. wait for an answer, a heartbeat, or the next deadline
                with self._cond:
                    if not any(k in index for k in self._arrived):
                        next_deadline = min((d for _, d, _ in in_flight.values()), default=math.inf)
                        timeout = max(0.0, min(opts.poll_period, next_deadline - time.monotonic()))
                        self._cond.wait(timeout=timeout)
        finally:
            with self._cond:
                self._wanted.difference_update(keys)
                for key in keys:
                    self._arrived.pop(key, None)
                stats["jobs"] = len(jobs)
                stats["remote"] = sum(per_planner.values())
                self._totals.update(stats)
                self._totals["batches"] += 1
                self._per_planner.update(per_planner)
                self.last_batch = {
                    **{k: int(stats.get(k, 0)) for k in ("jobs", "remote", "fallback", "redispatched", "timeouts", "rejected")},
                    "per_planner": dict(per_planner),
                    "seconds": time.monotonic() - started,
                }
        return results  # type: ignore[return-value]  # every entry is filled by now

    def _describe(self, now: float) -> str:
        if not self._planners:
            return "none"
        return ", ".join(
            f"{pid} ({'alive' if self._alive(p, now) else 'silent'}"
            f"{'' if p.compatible else ', incompatible: ' + p.reason})" for pid, p in sorted(self._planners.items())
        )

    # ------------------------------------------------------------------ teardown
    def cancel(self) -> None:
        """Make a running and every later ``evaluate()`` raise ``EvaluationCancelled`` promptly.

        Called from another thread at shutdown: once the executor stops spinning no answer can
        arrive, and the tuner thread must not sit out job timeouts and in-process fallbacks.
        """
        with self._cond:
            self._cancelled = True
            self._cond.notify_all()

    def close(self) -> None:
        """Destroy the subscriptions and publishers and close the fallback evaluator."""
        with self._cond:
            if self._closed:
                return
            self._closed = True
            self._cancelled = True  # an evaluate() still running must not wait for answers
            self._cond.notify_all()
            publishers = [p.publisher for p in self._planners.values() if p.publisher is not None]
            self._planners.clear()
        for sub in self._subscriptions:
            self.node.destroy_subscription(sub)
        for pub in publishers:
            self.node.destroy_publisher(pub)
        self.fallback.close()

    def __enter__(self) -> "RemotePlannerEvaluator":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
