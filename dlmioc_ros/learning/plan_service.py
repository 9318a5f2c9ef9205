"""PlanService (ROS-free): one optimizer and one worker thread serving live goals and evaluation chunks.

The planner node (``dlmioc_ros.nodes.planner``) decodes messages, submits them here and publishes
what the callbacks hand back.  Rules:

* Live goals jump the queue (a robot waits for them); evaluation chunks are solved in arrival
  order, each job with exactly the initialization its request carries, and a chunk is answered
  as a whole (one ``on_chunk`` call, in request order).
* At most ``max_pending`` plans are queued or being solved (a chunk counts its jobs); a submission
  beyond that raises ``ServiceBusy`` and nothing of it is queued.
* A job whose solve raises answers ``rejected`` (malformed input, ``PlanningError``) or
  ``exception`` (anything else): one bad job never loses the other answers of its chunk.
* The optimizer is not thread-safe, so only the worker thread uses it; callbacks run there too.
"""

from __future__ import annotations

import collections
import threading
from dataclasses import dataclass
from typing import Callable, Protocol, Sequence

import numpy as np

from dlmioc_ros.learning.errors import LearningError
from dlmioc_ros.learning.evaluators import FailedPlan, PlanJob, PlanResultLike, solve_job
from dlmioc_ros.planning import CostWeights, MotionOptimizer, PlanningContext, PlanningError, WarmStart

__all__ = ["EvaluationRequest", "PlanService", "ServiceBusy"]


class ServiceBusy(LearningError):
    """``max_pending`` plans are pending: the submission was not queued."""


class EvaluationRequest(Protocol):
    """What a decoded evaluation request provides (``msg_adapters.PlanRequest`` is one)."""

    @property
    def key(self) -> str: ...
    @property
    def demo_key(self) -> str: ...
    @property
    def context(self) -> PlanningContext: ...
    @property
    def weights(self) -> CostWeights: ...
    @property
    def warm_start(self) -> WarmStart | None: ...


@dataclass(frozen=True)
class _Live:
    context: PlanningContext
    weights: CostWeights
    tag: str = ""  # which θ the weights come from: handed back with the result


class PlanService:
    """Serves plans with one ``MotionOptimizer`` in one worker thread (rules in the module docstring).

    Args:
        optimizer: the planner.
        max_pending: plans queued or being solved, at most.
        on_live: called with a live goal's result and its tag; returns True when the plan went out
            (counted in ``live_plans``).
        on_chunk: called with ``[(request key, result), ...]`` for each evaluation chunk.
        log_error: where crashes of a job or a callback are reported.
        name: the worker thread's name.
    """

    def __init__(
        self,
        optimizer: MotionOptimizer,
        *,
        max_pending: int,
        on_live: Callable[[PlanResultLike, str], bool],
        on_chunk: Callable[[list[tuple[str, PlanResultLike]]], None],
        log_error: Callable[[str], None],
        name: str = "plan-service",
    ) -> None:
        self.optimizer = optimizer
        self.max_pending = int(max_pending)
        self._on_live, self._on_chunk, self._log_error = on_live, on_chunk, log_error
        self._lock = threading.Lock()
        self._wake = threading.Condition(self._lock)
        self._queue: collections.deque[_Live | tuple[EvaluationRequest, ...]] = collections.deque()
        self._pending = 0
        self._counts = {"served": 0, "failed": 0, "live_plans": 0}
        self._stop = threading.Event()
        self._worker = threading.Thread(target=self._work, name=name, daemon=True)
        self._worker.start()

    # ------------------------------------------------------------------ submit (any thread)
    def submit_live(self, context: PlanningContext, weights: CostWeights, *, tag: str = "") -> None:
        """Queue a live goal ahead of every evaluation chunk; ``ServiceBusy`` when full.  The weights
        are fixed here: a θ that arrives while the goal waits or is solved is used by the next goal
        only, never switched in mid-solve.  ``tag`` (e.g. the θ id) is handed to ``on_live``."""
        self._submit(_Live(context, weights, tag), 1, front=True)

    def submit_chunk(self, requests: Sequence[EvaluationRequest]) -> None:
        """Queue an evaluation chunk (answered by one ``on_chunk`` call); ``ServiceBusy`` when full."""
        if requests:
            self._submit(tuple(requests), len(requests), front=False)

    def _submit(self, item: _Live | tuple[EvaluationRequest, ...], jobs: int, *, front: bool) -> None:
        with self._lock:
            if self._pending + jobs > self.max_pending:
                raise ServiceBusy(f"{self._pending} plans are pending (max_pending {self.max_pending})")
            if front:
                self._queue.appendleft(item)
            else:
                self._queue.append(item)
            self._pending += jobs
            self._wake.notify()

    def counts(self) -> dict[str, int]:
        """served, failed and live_plans so far, and pending now."""
        with self._lock:
            return {**self._counts, "pending": self._pending}

    # ------------------------------------------------------------------ worker
    def _work(self) -> None:
        while True:
            with self._lock:
                while not self._queue and not self._stop.is_set():
                    self._wake.wait(timeout=0.5)
                if self._stop.is_set():
                    return
                item = self._queue.popleft()
            try:
                if isinstance(item, _Live):
                    self._serve_live(item)
                else:
                    self._serve_chunk(item)
            except Exception as err:  # noqa: BLE001 - the worker must survive any callback failure
                if self._stop.is_set():
                    return
                # An evaluation chunk that could not be answered times out at the tuner and is re-sent.
                self._log_error(f"plan service: {type(err).__name__}: {err}")

    def _solve(
        self, key: str, context: PlanningContext, weights: CostWeights, warm: WarmStart | None
    ) -> PlanResultLike:
        try:
            result = solve_job(self.optimizer, PlanJob(key, -1, context, np.zeros(0), weights, warm))
        except PlanningError as err:
            result = FailedPlan(status="rejected", message=str(err))
        except Exception as err:  # noqa: BLE001 - one bad job must not lose the chunk's other answers
            self._log_error(f"plan {key or '(live)'} crashed: {type(err).__name__}: {err}")
            result = FailedPlan(status="exception", message=f"{type(err).__name__}: {err}")
        with self._lock:
            self._pending -= 1
            self._counts["served"] += 1
            self._counts["failed"] += 0 if result.success else 1
        return result

    def _serve_live(self, item: _Live) -> None:
        if self._on_live(self._solve("", item.context, item.weights, None), item.tag):
            with self._lock:
                self._counts["live_plans"] += 1

    def _serve_chunk(self, requests: tuple[EvaluationRequest, ...]) -> None:
        answers = [(r.key, self._solve(r.key, r.context, r.weights, r.warm_start)) for r in requests]
        self._on_chunk(answers)

    # ------------------------------------------------------------------ teardown
    def close(self, timeout: float = 2.0) -> None:
        """Stop the worker after the plan it is solving (queued plans are dropped)."""
        self._stop.set()
        with self._lock:
            self._wake.notify_all()
        if self._worker is not threading.current_thread():
            self._worker.join(timeout=timeout)
