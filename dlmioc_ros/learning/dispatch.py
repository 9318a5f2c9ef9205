"""Dispatcher: a generation's plan jobs spread over remote planners, ROS-free.

The evaluation contract (what makes distributed evaluation exact): a ``PlanJob`` carries
everything its plan depends on — the raw cost weights, the context and the initialization (cold,
or the explicit ``WarmStart`` the tuner chose) — and a planner keeps no per-job state, so a plan is
a pure function of its request and of the planner's configuration.  Planners announce that
configuration (horizon, joints, a hash of model + options) in their heartbeats; the dispatcher only
uses planners whose announcement equals ``expected``.  Hence any planner, a restarted one, a
re-dispatch and the in-process fallback all give the same bits, and the tuner's history does not
depend on how many planners there are or which of them answered.

The policy lives here and is unit-tested with a fake transport and a fake clock; the ROS side
(``dlmioc_ros.nodes.remote_evaluator``) only moves requests, answers and heartbeats.

* **Liveness.**  A planner is *heard* by its heartbeats and by its answers.  It is alive while it
  was heard within ``max(heartbeat_timeout, silence_factor × its longest recent gap)``: a planner
  whose messages arrive late on a loaded machine or a lossy link gets a proportionally longer
  grace, a killed one is given up after the floor.  A new ``session`` value in its heartbeat means
  it restarted under the same id; the jobs in flight to it are re-dispatched.  It is *usable* when
  alive, compatible (its heartbeat values equal ``expected``; else a warning, once, and it is never
  used) and ready (the transport can reach it).
* **Dispatch.**  Jobs go in chunks to the usable planner with the fewest jobs in flight,
  preferring planners the chunk's first job has not been sent to (ties: round robin), at most
  ``max_in_flight`` jobs and ``max_chunks`` chunks per planner (a planner answers a chunk as a
  whole: two keep it busy while the next is on its way).  A chunk holds up to ``max_batch`` jobs
  while many are queued and shrinks to one job as the queue empties (guided scheduling): fewer
  messages, and no planner ends the batch with a long private queue while another is idle.
* **Scoring** (``on_result``) runs after the new chunks are sent: planners do not wait for it.
* **Answers** are matched by request key ``"<tuner id>/<batch>/<job>"``; the first result wins,
  later ones and answers for keys not in flight are counted as stale.
* **Re-dispatch.**  A job whose planner is gone, that was not answered within ``job_timeout`` or
  came back ``busy`` or malformed is sent again; a planner that let a job time out gets no new jobs
  of the batch until it answers again (unless every usable planner is in that state).  After
  ``max_attempts`` dispatches the fallback solves the job.
* **Rejected** jobs (the planner cannot use the request) go to the fallback, which solves them or
  raises the same error an in-process evaluation would.
* **Fallback.**  When no planner is usable (after waiting up to ``planner_wait`` s for one at the
  start of a batch), open jobs are solved by the in-process ``fallback`` evaluator; with
  ``fallback="never"`` a ``LearningError`` is raised instead.
"""

from __future__ import annotations

import collections
import itertools
import logging
import math
import secrets
import threading
from dataclasses import dataclass, field
from typing import Any, Mapping, Protocol, Sequence, Union

from dlmioc_ros.errors import DlmiocError
from dlmioc_ros.learning.errors import LearningError
from dlmioc_ros.learning.evaluators import Evaluator, PlanJob, PlanResultLike, ResultCallback

__all__ = [
    "ANSWER_STATUSES",
    "FALLBACK_POLICIES",
    "DispatchOptions",
    "DispatchTransport",
    "Dispatcher",
    "EvaluationCancelled",
    "JobAnswer",
    "PlannerHeard",
]

FALLBACK_POLICIES = ("no_planner", "never")
ANSWER_STATUSES = ("result", "rejected", "busy", "malformed")
"""``JobAnswer.status``: a plan result, or why the planner handed the job back."""

_log = logging.getLogger(__name__)
_GAPS_KEPT = 32  # inter-arrival gaps remembered per planner for its liveness timeout


class EvaluationCancelled(DlmiocError):
    """``evaluate()`` was stopped by ``cancel()`` or ``close()`` (shutdown), not by bad input:
    deliberately not a ``LearningError`` (callers that drop bad input must not swallow it)."""


@dataclass(frozen=True, kw_only=True)
class DispatchOptions:
    """How the dispatcher spreads jobs and when it gives up on a planner.

    Attributes:
        job_timeout: s from sending a job until it is re-dispatched if no answer came.
        max_in_flight: jobs sent to one planner and not yet answered, at most.
        max_batch: jobs in one request message at most (``transport.send`` gets one chunk per
            message; a planner answers a chunk with one message once all its jobs are solved).
        max_chunks: chunks sent to one planner and not yet answered, at most.  Jobs sent are
            committed to that planner: more chunks in flight than it takes to hide the round
            trip only leave one planner working at the end of a batch while another idles.
        heartbeat_timeout: s of silence (no heartbeat, no answer) after which a planner counts as
            gone — the floor; see ``silence_factor``.
        silence_factor: a planner's timeout is at least this many times the longest gap between
            its recent messages (late heartbeats under load or loss stretch it, never shrink it).
        max_attempts: dispatches of one job before the fallback solves it.
        planner_wait: s a batch waits for a first usable planner before using the fallback.
        fallback: ``"no_planner"`` (fallback evaluator when no planner is usable) or ``"never"``.
        poll_period: s between checks for time-outs and silent planners while waiting.
    """

    job_timeout: float = 30.0
    max_in_flight: int = 16
    max_batch: int = 8
    max_chunks: int = 2
    heartbeat_timeout: float = 5.0
    silence_factor: float = 4.0
    max_attempts: int = 3
    planner_wait: float = 0.0
    fallback: str = "no_planner"
    poll_period: float = 0.1

    def __post_init__(self) -> None:
        for name in ("job_timeout", "heartbeat_timeout", "poll_period", "silence_factor"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise LearningError(f"DispatchOptions.{name} must be finite and > 0, got {value!r}")
        if not (
            isinstance(self.planner_wait, (int, float))
            and math.isfinite(self.planner_wait)
            and self.planner_wait >= 0
        ):
            raise LearningError(
                f"DispatchOptions.planner_wait must be finite and >= 0, got {self.planner_wait!r}"
            )
        for name in ("max_in_flight", "max_attempts", "max_batch", "max_chunks"):
            value = getattr(self, name)
            if not (isinstance(value, int) and not isinstance(value, bool) and value >= 1):
                raise LearningError(f"DispatchOptions.{name} must be an int >= 1, got {value!r}")
        if self.max_batch > 64:  # msg_adapters.requests.MAX_RECORDS: a message holds at most 64 jobs
            raise LearningError(f"DispatchOptions.max_batch must be <= 64, got {self.max_batch!r}")
        if self.fallback not in FALLBACK_POLICIES:
            raise LearningError(
                f"DispatchOptions.fallback must be one of {FALLBACK_POLICIES}, got {self.fallback!r}"
            )


@dataclass(frozen=True)
class PlannerHeard:
    """A planner's heartbeat as the transport received it.

    Attributes:
        planner_id: the planner's id.
        at: transport clock time of arrival (s).
        values: the heartbeat's key/values (``session``, ``horizon``, ``joint_names``, …).
        ready: the transport can send to this planner (e.g. its request topic is matched).
    """

    planner_id: str
    at: float
    values: Mapping[str, str]
    ready: bool = True


@dataclass(frozen=True)
class JobAnswer:
    """A planner's answer to one request.

    Attributes:
        key: the request key it answers.
        planner_id: who answered.
        at: transport clock time of arrival (s).
        status: one of ``ANSWER_STATUSES``; ``"result"`` carries ``result``.
        result: the plan result (``PlanResultLike``) when ``status == "result"``.
        message: the planner's explanation for a hand-back.
    """

    key: str
    planner_id: str
    at: float
    status: str = "result"
    result: PlanResultLike | None = None
    message: str = ""

    def __post_init__(self) -> None:
        if self.status not in ANSWER_STATUSES:
            raise LearningError(f"JobAnswer.status must be one of {ANSWER_STATUSES}, got {self.status!r}")
        if (self.status == "result") != (self.result is not None):
            raise LearningError("JobAnswer.result is required with status 'result' and only then")


Event = Union[PlannerHeard, JobAnswer]


class DispatchTransport(Protocol):
    """Moves requests to planners and their answers and heartbeats back (thread-safe)."""

    def now(self) -> float:
        """Monotonic clock in s (the same clock as the events' ``at``)."""
        ...

    def send(self, planner_id: str, requests: Sequence[tuple[str, PlanJob]]) -> None:
        """Send ``(request key, job)`` pairs to one planner, as one message (one chunk)."""
        ...

    def wait(self, timeout: float) -> list[Event]:
        """Events received since the last call; blocks up to ``timeout`` s while there are none."""
        ...

    def wake(self) -> None:
        """Make a blocked ``wait()`` return now (cancellation)."""
        ...

    def close(self) -> None: ...


@dataclass
class _Planner:
    planner_id: str
    last_heard: float
    session: str | None = None
    incarnation: int = 0  # bumped when the heartbeat's session changes (the planner restarted)
    compatible: bool = True
    reason: str = ""
    ready: bool = False
    gaps: collections.deque[float] = field(default_factory=lambda: collections.deque(maxlen=_GAPS_KEPT))

    def heard(self, at: float) -> None:
        if at > self.last_heard:
            self.gaps.append(at - self.last_heard)
            self.last_heard = at


class Dispatcher:
    """An ``Evaluator`` over remote planners (see the module docstring for the policy).

    Args:
        transport: moves requests and answers.
        horizon: T; every trajectory has T + 1 rows.
        fallback: in-process evaluator for jobs no planner can take (``SerialEvaluator``).
        expected: heartbeat values a planner must announce to be used (e.g. ``horizon``,
            ``joint_names``, ``planner_hash``).
        options: dispatch options.
        tuner_id: first part of the request keys (default random), so that a restarted tuner
            ignores answers meant for its previous run.
        log: where warnings go (anything with ``info``/``warning``/``error``).
    """

    def __init__(
        self,
        transport: DispatchTransport,
        *,
        horizon: int,
        fallback: Evaluator,
        expected: Mapping[str, str] | None = None,
        options: DispatchOptions | None = None,
        tuner_id: str | None = None,
        log: Any = None,
    ) -> None:
        self.transport = transport
        self.horizon = int(horizon)
        self.fallback = fallback
        if int(getattr(fallback, "horizon", self.horizon)) != self.horizon:
            raise LearningError(f"fallback evaluator has horizon {fallback.horizon}, expected {self.horizon}")
        self.expected = dict(expected or {})
        self.options = options or DispatchOptions()
        self.tuner_id = tuner_id or f"tuner_{secrets.token_hex(4)}"
        self._log = log or _log
        self._planners: dict[str, _Planner] = {}
        self._batches = itertools.count()
        self._rr = itertools.count()
        self._totals: collections.Counter[str] = collections.Counter()
        self._per_planner: collections.Counter[str] = collections.Counter()
        self._stats_lock = threading.Lock()  # stats() and last_batch are read from other threads
        self.last_batch: dict[str, Any] = {}
        self._cancelled = threading.Event()
        self._closed = False
        # the batch in flight (empty between batches): answers for other keys are stale
        self._open: dict[str, int] = {}
        self._batch_lock = threading.Lock()  # held by evaluate(): one thread drains the transport

    # ------------------------------------------------------------------ planners
    def _timeout(self, planner: _Planner) -> float:
        longest = max(planner.gaps, default=0.0)
        return max(self.options.heartbeat_timeout, self.options.silence_factor * longest)

    def _alive(self, planner: _Planner, now: float) -> bool:
        return now - planner.last_heard <= self._timeout(planner)

    def _usable(self, now: float) -> list[str]:
        return [pid for pid, p in self._planners.items() if p.compatible and p.ready and self._alive(p, now)]

    def live_planners(self) -> list[str]:
        """Ids of the usable planners, sorted; between batches it first takes in the heartbeats
        that arrived since (during a batch it reports the batch's view)."""
        if self._batch_lock.acquire(blocking=False):
            try:
                self._drain(0.0)
            finally:
                self._batch_lock.release()
        return sorted(self._usable(self.transport.now()))

    def _on_heard(self, event: PlannerHeard) -> None:
        planner = self._planners.get(event.planner_id)
        session = event.values.get("session")
        if planner is None:
            planner = self._planners[event.planner_id] = _Planner(event.planner_id, event.at, session=session)
            self._log.info(f"planner {event.planner_id} is alive")
        elif session != planner.session:
            planner.session = session
            planner.incarnation += 1  # its queue is gone: jobs in flight to it are lost
            # The downtime before a restart says nothing about the new process's message gaps.
            planner.gaps.clear()
            planner.last_heard = max(planner.last_heard, event.at)
            self._log.warning(f"planner {event.planner_id} restarted")
        else:
            planner.heard(event.at)
        planner.ready = bool(event.ready)
        wrong = {k: (event.values.get(k), v) for k, v in self.expected.items() if event.values.get(k) != v}
        if wrong and planner.compatible:
            planner.compatible = False
            planner.reason = "; ".join(
                f"{k} is {got!r}, expected {want!r}" for k, (got, want) in wrong.items()
            )
            self._log.warning(
                f"planner {event.planner_id} is incompatible and will not be used: {planner.reason}"
            )
        elif not wrong and not planner.compatible:
            planner.compatible, planner.reason = True, ""
            self._log.info(f"planner {event.planner_id} is compatible again")

    def _describe(self, now: float) -> str:
        if not self._planners:
            return "none"
        return ", ".join(
            f"{pid} ({'alive' if self._alive(p, now) else 'silent'}{'' if p.ready else ', not ready'}"
            f"{'' if p.compatible else ', incompatible: ' + p.reason})"
            for pid, p in sorted(self._planners.items())
        )

    # ------------------------------------------------------------------ statistics
    def stats(self) -> dict[str, Any]:
        """Totals since construction: batches, jobs, remote, fallback, redispatched, timeouts,
        rejected, stale_results, bad_results, and ``per_planner`` (jobs answered by each)."""
        with self._stats_lock:
            out: dict[str, Any] = {
                k: int(self._totals.get(k, 0))
                for k in (
                    "batches",
                    "jobs",
                    "remote",
                    "fallback",
                    "redispatched",
                    "timeouts",
                    "rejected",
                    "stale_results",
                    "bad_results",
                )
            }
            out["per_planner"] = dict(self._per_planner)
            return out

    # ------------------------------------------------------------------ evaluate
    def evaluate(
        self, jobs: Sequence[PlanJob], on_result: ResultCallback | None = None
    ) -> list[PlanResultLike]:
        """One result per job, in job order (blocks until every job has a result); ``on_result``
        is called as each result becomes final, in this thread."""
        if self._closed or self._cancelled.is_set():
            raise EvaluationCancelled("the dispatcher is closed")
        jobs = list(jobs)
        if not jobs:
            return []
        with self._batch_lock:
            return self._evaluate(jobs, on_result)

    def _evaluate(self, jobs: list[PlanJob], on_result: ResultCallback | None) -> list[PlanResultLike]:
        batch = _Batch(self, jobs, next(self._batches), on_result)
        try:
            return batch.run()
        finally:
            self._open = {}
            with self._stats_lock:
                self._totals.update(batch.stats)
                self._totals["batches"] += 1
                self._per_planner.update(batch.per_planner)
                self.last_batch = {
                    **{
                        k: int(batch.stats.get(k, 0))
                        for k in ("jobs", "remote", "fallback", "redispatched", "timeouts", "rejected")
                    },
                    "per_planner": dict(batch.per_planner),
                    "seconds": self.transport.now() - batch.started,
                }

    def _drain(self, timeout: float) -> list[JobAnswer]:
        """Process heartbeats; return the answers (waits up to ``timeout`` s for any event)."""
        answers = []
        for event in self.transport.wait(timeout):
            if isinstance(event, PlannerHeard):
                self._on_heard(event)
                continue
            planner = self._planners.get(event.planner_id)
            if planner is not None:
                planner.heard(event.at)  # an answer proves life as well as a heartbeat
            if event.key not in self._open:
                with self._stats_lock:
                    self._totals["stale_results"] += 1
                continue
            answers.append(event)
        return answers

    # ------------------------------------------------------------------ teardown
    def cancel(self) -> None:
        """Make a running and every later ``evaluate()`` raise ``EvaluationCancelled`` promptly
        (called from another thread at shutdown)."""
        self._cancelled.set()
        self.transport.wake()

    def close(self) -> None:
        """Cancel, close the transport and the fallback evaluator."""
        if self._closed:
            return
        self._closed = True
        self.cancel()
        self.transport.close()
        self.fallback.close()

    def __enter__(self) -> "Dispatcher":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class _Batch:
    """The state of one ``Dispatcher.evaluate`` call."""

    def __init__(
        self, owner: Dispatcher, jobs: list[PlanJob], number: int, on_result: ResultCallback | None
    ) -> None:
        self.owner = owner
        self.jobs = jobs
        self.number = number
        self.on_result = on_result
        self.keys = [f"{owner.tuner_id}/{number}/{i}" for i in range(len(jobs))]
        owner._open = {key: i for i, key in enumerate(self.keys)}
        self.results: list[PlanResultLike | None] = [None] * len(jobs)
        self.attempts = [0] * len(jobs)
        self.tried: list[set[str]] = [set() for _ in jobs]
        self.suspect: set[str] = set()  # planners that let a job of this batch time out
        self.in_flight: dict[int, tuple[str, float, int]] = {}  # job -> (planner, deadline, incarnation)
        self.load: collections.Counter[str] = collections.Counter()
        self.chunk_of: dict[int, int] = {}  # job in flight -> its chunk
        # per planner: chunk -> its jobs still in flight
        self.chunks: dict[str, collections.Counter[int]] = collections.defaultdict(collections.Counter)
        self._chunk_ids = itertools.count()
        self._done: collections.deque[tuple[int, PlanResultLike]] = collections.deque()  # to score
        # Cold jobs first: they take longest (no warm start), and a long job at the end of the
        # batch leaves the other planners idle (longest-processing-time-first scheduling).
        self.queue: collections.deque[int] = collections.deque(
            sorted(range(len(jobs)), key=lambda i: jobs[i].warm_start is not None)
        )
        self.stats: collections.Counter[str] = collections.Counter({"jobs": len(jobs)})
        self.per_planner: collections.Counter[str] = collections.Counter()
        self.open = len(jobs)
        self.started = owner.transport.now()
        self._fallback_now: list[int] = []  # rejected jobs, solved in-process at the next turn

    def _check_cancelled(self) -> None:
        if self.owner._cancelled.is_set():
            raise EvaluationCancelled(
                f"batch {self.number} cancelled with {self.open} of {len(self.jobs)} jobs open"
            )

    def run(self) -> list[PlanResultLike]:
        owner, opts = self.owner, self.owner.options
        answers = owner._drain(0.0)
        if opts.planner_wait > 0 and not owner._usable(owner.transport.now()):
            deadline = self.started + opts.planner_wait
            while not owner._usable(owner.transport.now()):
                self._check_cancelled()
                remaining = deadline - owner.transport.now()
                if remaining <= 0:
                    break
                answers += owner._drain(min(remaining, opts.poll_period))
        while self.open or self._done:
            self._check_cancelled()
            for answer in answers:
                self._take(answer)
            to_fallback = self._expire(owner.transport.now())
            to_fallback += self._dispatch(owner.transport.now())
            if to_fallback:
                self._solve_in_process(sorted(to_fallback))
                answers = owner._drain(0.0)
                continue
            if self._done:
                # Scoring comes after the sends, one plan at a time with the new answers taken in
                # between: a planner that finishes a chunk meanwhile gets its next one at once.
                i, result = self._done.popleft()
                if self.on_result is not None:
                    self.on_result(i, result)
                answers = owner._drain(0.0)
                continue
            next_deadline = min((d for _, d, _ in self.in_flight.values()), default=math.inf)
            timeout = max(0.0, min(opts.poll_period, next_deadline - owner.transport.now()))
            answers = owner._drain(timeout)
        return self.results  # type: ignore[return-value]  # every entry is filled by now

    def _requeue(self, i: int, reason: str) -> None:
        self.stats["redispatched"] += 1
        self.queue.appendleft(i)
        job = self.jobs[i]
        self.owner._log.warning(
            f"job {self.keys[i]} ({job.demo_key}, candidate {job.candidate}): {reason}; re-dispatching"
        )

    def _release(self, i: int) -> str:
        pid = self.in_flight.pop(i)[0]
        self.load[pid] -= 1
        chunks, chunk = self.chunks[pid], self.chunk_of.pop(i)
        chunks[chunk] -= 1
        if chunks[chunk] <= 0:
            del chunks[chunk]
        return pid

    def _finish(self, i: int, result: PlanResultLike, planner_id: str | None) -> None:
        self.results[i] = result
        self.open -= 1
        self.owner._open.pop(self.keys[i], None)  # later duplicates are stale
        if planner_id is not None:
            self.per_planner[planner_id] += 1
            self.stats["remote"] += 1
        self._done.append((i, result))

    def _take(self, answer: JobAnswer) -> None:
        i = self.owner._open.get(answer.key)
        if i is None or self.results[i] is not None:
            with self.owner._stats_lock:
                self.owner._totals["stale_results"] += 1
            return
        if answer.status == "result":
            trajectory = answer.result.trajectory  # type: ignore[union-attr]
            if trajectory is not None and trajectory.shape[0] != self.owner.horizon + 1:
                answer = JobAnswer(
                    answer.key,
                    answer.planner_id,
                    answer.at,
                    "malformed",
                    message=f"trajectory has {trajectory.shape[0]} rows, expected {self.owner.horizon + 1}",
                )
            else:
                if i in self.in_flight:  # first result wins, whoever sent it
                    self._release(i)
                if i in self.queue:
                    self.queue.remove(i)
                self.suspect.discard(answer.planner_id)
                self._finish(i, answer.result, answer.planner_id)  # type: ignore[arg-type]
                return
        if answer.status == "malformed":
            self.stats["bad_results"] += 1
        # Only the planner the job is now assigned to can hand it back.
        if i not in self.in_flight or self.in_flight[i][0] != answer.planner_id:
            return
        self._release(i)
        if answer.status == "rejected":
            self.stats["rejected"] += 1
            self.owner._log.error(
                f"planner {answer.planner_id} rejected {answer.key}: {answer.message}; solving it in-process"
            )
            self._fallback_now.append(i)
        else:
            self._requeue(i, f"{answer.planner_id} answered {answer.status}: {answer.message[:200]}")

    def _expire(self, now: float) -> list[int]:
        """Re-queue jobs of gone planners and timed-out jobs; returns the jobs rejected so far."""
        owner = self.owner
        # Called after every answer: judge each planner once, not once per job in flight.
        serving: dict[str, int | None] = {}  # planner -> its incarnation, None if it is gone
        for i, (pid, deadline, incarnation) in list(self.in_flight.items()):
            if pid not in serving:
                planner = owner._planners.get(pid)
                alive = planner is not None and planner.compatible and owner._alive(planner, now)
                serving[pid] = planner.incarnation if planner is not None and alive else None
            gone = serving[pid] != incarnation
            if gone or now > deadline:
                self._release(i)
                if not gone:
                    self.stats["timeouts"] += 1
                    self.suspect.add(pid)
                reason = "is gone" if gone else f"did not answer within {owner.options.job_timeout} s"
                self._requeue(i, f"planner {pid} {reason}")
        rejected, self._fallback_now = self._fallback_now, []
        return rejected

    def _dispatch(self, now: float) -> list[int]:
        """Send queued jobs to usable planners with a free slot; returns jobs for the fallback."""
        owner, opts = self.owner, self.owner.options
        usable = owner._usable(now)
        to_fallback: list[int] = []
        if self.queue and not usable:
            if opts.fallback == "never":
                raise LearningError(
                    f"no usable planner for {len(self.queue)} jobs of batch {self.number} "
                    f"(fallback='never'); known planners: {owner._describe(now)}"
                )
            to_fallback.extend(self.queue)
            self.queue.clear()
            return to_fallback
        trusted = [pid for pid in usable if pid not in self.suspect] or usable
        sends: list[tuple[str, list[tuple[str, PlanJob]]]] = []
        while self.queue and trusted:
            free = [
                pid
                for pid in trusted
                if self.load[pid] < opts.max_in_flight and len(self.chunks[pid]) < opts.max_chunks
            ]
            if not free:
                break
            turn = next(owner._rr)
            first = self.queue[0]
            pid = min(
                free,
                key=lambda p: (
                    p in self.tried[first],
                    self.load[p],
                    (trusted.index(p) - turn) % len(trusted),
                ),
            )
            # Guided chunks: several jobs per message while much is queued (fewer messages), single
            # jobs towards the end (no planner finishes the batch far behind the others).
            size = min(
                opts.max_batch, opts.max_in_flight - self.load[pid], -(-len(self.queue) // (2 * len(trusted)))
            )
            chunk: list[tuple[str, PlanJob]] = []
            chunk_id = next(self._chunk_ids)
            while self.queue and len(chunk) < max(1, size):
                i = self.queue.popleft()
                if self.attempts[i] >= opts.max_attempts:
                    to_fallback.append(i)
                    continue
                self.attempts[i] += 1
                self.tried[i].add(pid)
                self.in_flight[i] = (pid, now + opts.job_timeout, owner._planners[pid].incarnation)
                self.load[pid] += 1
                self.chunk_of[i] = chunk_id
                self.chunks[pid][chunk_id] += 1
                chunk.append((self.keys[i], self.jobs[i]))
            if chunk:
                sends.append((pid, chunk))
        for pid, chunk in sends:
            owner.transport.send(pid, chunk)
        return to_fallback

    def _solve_in_process(self, indices: list[int]) -> None:
        indices = [
            i for i in indices if self.results[i] is None
        ]  # a late remote answer may have come meanwhile
        if not indices:
            return
        self.owner._log.info(
            f"batch {self.number}: {len(indices)} jobs solved in-process by the fallback evaluator"
        )
        for i, result in zip(indices, self.owner.fallback.evaluate([self.jobs[i] for i in indices])):
            if self.results[i] is None:
                self._finish(i, result, None)
        self.stats["fallback"] += len(indices)
