"""Dispatcher policy (``dlmioc_ros.learning.dispatch``) over a fake transport and a fake clock.

No ROS, no sleeps: ``FakeTransport.wait`` jumps the fake clock to the next scheduled event (a
simulated planner's heartbeat or answer) or to the end of the timeout, whichever is first.  A
simulated planner answers a job with a deterministic result (a trajectory filled with the job's
candidate index), so every result can be traced back to its job.
"""

from __future__ import annotations

import ast
import collections
import heapq
import inspect
import itertools
import math
from dataclasses import dataclass, field
from typing import Any, Callable, Mapping, Sequence

import numpy as np
import pytest

from dlmioc_ros.learning.dispatch import (
    ANSWER_STATUSES,
    DispatchOptions,
    Dispatcher,
    EvaluationCancelled,
    JobAnswer,
    PlannerHeard,
)
from dlmioc_ros.learning.errors import LearningError
from dlmioc_ros.learning.evaluators import PlanJob

HORIZON = 4
N_JOINTS = 3
EXPECTED = {"horizon": str(HORIZON), "planner_hash": "hash-ok"}
TICK = 1e-6  # fake time that passes on every wait() call, like a real clock does
TUNER = "T"


# ---------------------------------------------------------------------------- fakes
@dataclass(eq=False)
class FakeResult:
    """Anything with the ``PlanResultLike`` attributes; ``source`` is test bookkeeping."""

    trajectory: np.ndarray | None
    dt: float = 0.1
    success: bool = True
    status: str = "ok"
    message: str = ""
    max_violation: float = 0.0
    solve_time: float = 0.0
    warm_start: Any = None
    source: str = "remote"


def plan_of(
    job: PlanJob, *, source: str = "remote", value: float | None = None, rows: int = HORIZON + 1
) -> FakeResult:
    """The deterministic plan of a job: every entry equals its candidate index."""
    fill = float(job.candidate) if value is None else value
    return FakeResult(trajectory=np.full((rows, N_JOINTS), fill), source=source)


def make_jobs(n: int) -> list[PlanJob]:
    return [PlanJob(f"demo{i % 2}", i, None, np.array([float(i)]), None) for i in range(n)]  # type: ignore[arg-type]


def assert_results_match(jobs: Sequence[PlanJob], results: Sequence[Any]) -> None:
    assert len(results) == len(jobs)
    for job, result in zip(jobs, results):
        assert result.trajectory.shape == (HORIZON + 1, N_JOINTS)
        np.testing.assert_array_equal(result.trajectory, float(job.candidate))


Behaviour = Callable[[PlanJob, int], str]
"""``behaviour(job, n)`` -> answer mode for the n-th (1-based) receipt of ``job`` by a planner."""

MODES = ("result", "silent", "busy", "rejected", "malformed", "duplicate", "wrong_rows")


@dataclass
class SimPlanner:
    """A simulated planner on a ``FakeTransport``.

    Attributes:
        pid: planner id.
        solve_time: s from receipt to answer.
        period: heartbeat period (from ``start``); ignored when ``heartbeats`` is given.
        heartbeats: explicit heartbeat times (irregular or none at all).
        start: first heartbeat time.
        die_at: from then on no heartbeats and no answers (answers due later are lost).
        restart_at: from then on a new ``session``; answers to earlier requests are lost.
        values: heartbeat values over the transport's ``expected`` (a dict or ``f(t)``).
        ready: the ``ready`` flag of its heartbeats (a bool or ``f(t)``).
        behaviour: a mode of ``MODES`` or ``f(job, n_received)`` -> mode.
        duplicate_delay: s between the two answers of mode ``duplicate``.
    """

    pid: str
    solve_time: float = 1.0
    period: float = 1.0
    heartbeats: Sequence[float] | None = None
    start: float = 0.0
    die_at: float = math.inf
    restart_at: float = math.inf
    values: Mapping[str, str] | Callable[[float], Mapping[str, str]] | None = None
    ready: bool | Callable[[float], bool] = True
    behaviour: str | Behaviour = "result"
    duplicate_delay: float = 0.0
    received: collections.Counter = field(default_factory=collections.Counter)

    def session(self, t: float) -> str:
        return f"{self.pid}-s2" if t >= self.restart_at else f"{self.pid}-s1"

    def mode(self, job: PlanJob) -> str:
        self.received[job.candidate] += 1
        mode = (
            self.behaviour(job, self.received[job.candidate]) if callable(self.behaviour) else self.behaviour
        )
        assert mode in MODES, mode
        return mode


class FakeTransport:
    """A ``DispatchTransport`` on a fake clock, with simulated planners."""

    def __init__(self, expected: Mapping[str, str] = EXPECTED, *, max_waits: int = 200_000) -> None:
        self.t = 0.0
        self.expected = dict(expected)
        self.planners: dict[str, SimPlanner] = {}
        self.sends: list[tuple[float, str, str, PlanJob]] = []  # (time, planner, key, job)
        self.chunks: list[tuple[float, str, int]] = []  # one per send() (one message): (time, planner, jobs)
        self.outstanding: dict[str, set[str]] = collections.defaultdict(set)
        self.max_outstanding: collections.Counter[str] = collections.Counter()
        self.wakes = 0
        self.closed = 0
        self.waits = 0
        self.max_waits = max_waits
        self._woken = False
        self._heap: list[tuple[float, int, str, Any]] = []
        self._seq = itertools.count()

    # -------------------------------------------------------------- scenario
    def add(self, planner: SimPlanner) -> SimPlanner:
        self.planners[planner.pid] = planner
        times = planner.heartbeats if planner.heartbeats is not None else [planner.start]
        for t in times:
            self._schedule(t, "heartbeat", (planner, planner.heartbeats is None))
        return planner

    def inject(self, at: float, event: Any) -> None:
        """Deliver ``event`` (a ``JobAnswer`` or ``PlannerHeard``) at fake time ``at``."""
        self._schedule(at, "raw", event)

    def call_at(self, at: float, fn: Callable[[], None]) -> None:
        """Run ``fn`` at fake time ``at``, while the dispatcher waits (as another thread would)."""
        self._schedule(at, "call", fn)

    def advance(self, seconds: float) -> None:
        """Let time pass without the dispatcher looking (between batches): events pile up."""
        self.t += seconds

    def sends_to(self, pid: str) -> list[tuple[float, str, str, PlanJob]]:
        return [s for s in self.sends if s[1] == pid]

    def _schedule(self, at: float, kind: str, data: Any) -> None:
        heapq.heappush(self._heap, (at, next(self._seq), kind, data))

    # -------------------------------------------------------------- DispatchTransport
    def now(self) -> float:
        return self.t

    def send(self, planner_id: str, requests: Sequence[tuple[str, PlanJob]]) -> None:
        assert requests, "send() with no requests"
        self.chunks.append((self.t, planner_id, len(requests)))
        planner = self.planners.get(planner_id)
        for key, job in requests:
            self.sends.append((self.t, planner_id, key, job))
            self.outstanding[planner_id].add(key)
            if planner is None or self.t >= planner.die_at:
                continue
            at = self.t + planner.solve_time
            mode = planner.mode(job)
            if mode == "silent":
                continue
            if mode == "result":
                answers = [JobAnswer(key, planner_id, at, "result", plan_of(job))]
            elif mode == "wrong_rows":
                answers = [JobAnswer(key, planner_id, at, "result", plan_of(job, rows=HORIZON))]
            elif mode == "duplicate":
                answers = [
                    JobAnswer(key, planner_id, at, "result", plan_of(job)),
                    JobAnswer(
                        key,
                        planner_id,
                        at + planner.duplicate_delay,
                        "result",
                        plan_of(job, value=-1.0, source="duplicate"),
                    ),
                ]
            else:
                answers = [JobAnswer(key, planner_id, at, mode, message=f"{mode} by {planner_id}")]
            for answer in answers:
                self._schedule(answer.at, "answer", (planner, self.t, answer))
        self.max_outstanding[planner_id] = max(
            self.max_outstanding[planner_id], len(self.outstanding[planner_id])
        )

    def wait(self, timeout: float) -> list[Any]:
        self.waits += 1
        if self.waits > self.max_waits:
            raise AssertionError(
                f"the dispatcher is spinning: {self.waits} wait() calls at fake time {self.t}"
            )
        assert timeout >= 0, timeout
        if self._woken:
            self._woken = False
            target = self.t
        else:
            target = self.t + timeout
            if self._heap:
                target = min(target, self._heap[0][0])
        self.t = max(target, self.t + TICK)
        events: list[Any] = []
        while self._heap and self._heap[0][0] <= self.t:
            at, _, kind, data = heapq.heappop(self._heap)
            if kind == "raw":
                events.append(data)
            elif kind == "call":
                data()
            elif kind == "heartbeat":
                planner, periodic = data
                if at >= planner.die_at:
                    continue
                if periodic:
                    self._schedule(at + planner.period, "heartbeat", data)
                extra = planner.values(at) if callable(planner.values) else (planner.values or {})
                ready = planner.ready(at) if callable(planner.ready) else planner.ready
                values = {"session": planner.session(at), **self.expected, **extra}
                events.append(PlannerHeard(planner.pid, at, values, ready))
            else:
                planner, sent_at, answer = data
                if at >= planner.die_at or sent_at < planner.restart_at <= at:
                    continue  # died, or restarted with an empty queue
                self.outstanding[answer.planner_id].discard(answer.key)
                events.append(answer)
        return events

    def wake(self) -> None:
        self.wakes += 1
        self._woken = True

    def close(self) -> None:
        self.closed += 1


class FakeFallback:
    """The in-process evaluator: records its calls (fake time, candidates) and solves instantly."""

    def __init__(self, transport: FakeTransport, horizon: int = HORIZON) -> None:
        self.transport = transport
        self.horizon = horizon
        self.calls: list[tuple[float, list[int]]] = []
        self.closed = 0

    @property
    def candidates(self) -> list[int]:
        return [c for _, batch in self.calls for c in batch]

    def evaluate(self, jobs: Sequence[PlanJob], on_result: Any = None) -> list[FakeResult]:
        self.calls.append((self.transport.now(), [job.candidate for job in jobs]))
        results = [plan_of(job, source="fallback") for job in jobs]
        if on_result is not None:
            for i, result in enumerate(results):
                on_result(i, result)
        return results

    def close(self) -> None:
        self.closed += 1


class FakeLog:
    def __init__(self) -> None:
        self.messages: dict[str, list[str]] = collections.defaultdict(list)

    def info(self, message: str) -> None:
        self.messages["info"].append(message)

    def warning(self, message: str) -> None:
        self.messages["warning"].append(message)

    def error(self, message: str) -> None:
        self.messages["error"].append(message)

    def count(self, level: str, text: str) -> int:
        return sum(text in m for m in self.messages[level])


@dataclass
class Rig:
    transport: FakeTransport
    dispatcher: Dispatcher
    fallback: FakeFallback
    log: FakeLog

    def run(self, jobs: Sequence[PlanJob], on_result: Any = None) -> list[Any]:
        return self.dispatcher.evaluate(jobs, on_result)

    @property
    def stats(self) -> dict[str, Any]:
        return self.dispatcher.stats()

    @property
    def last(self) -> dict[str, Any]:
        return self.dispatcher.last_batch


def rig(*planners: SimPlanner, expected: Mapping[str, str] = EXPECTED, **options: Any) -> Rig:
    transport = FakeTransport()
    for planner in planners:
        transport.add(planner)
    fallback = FakeFallback(transport)
    log = FakeLog()
    opts = DispatchOptions(**{"job_timeout": 30.0, "max_in_flight": 4, "heartbeat_timeout": 5.0, **options})
    dispatcher = Dispatcher(
        transport,
        horizon=HORIZON,
        fallback=fallback,
        expected=expected,
        options=opts,
        tuner_id=TUNER,
        log=log,
    )
    return Rig(transport, dispatcher, fallback, log)


def first_result_bad(mode: str) -> Behaviour:
    """Answer ``mode`` to the first receipt of each job, a result afterwards."""
    return lambda job, n: mode if n == 1 else "result"


# ---------------------------------------------------------------------------- tests
def test_dispatch_module_imports_no_ros() -> None:
    # (rclpy may be in sys.modules from other test files of the run: check the module's own imports)
    import dlmioc_ros.learning.dispatch as dispatch

    tree = ast.parse(inspect.getsource(dispatch))
    imported = {alias.name for node in ast.walk(tree) if isinstance(node, ast.Import) for alias in node.names}
    imported |= {node.module for node in ast.walk(tree) if isinstance(node, ast.ImportFrom) and node.module}
    assert not {
        m for m in imported if m.split(".")[0] in ("rclpy", "rcl_interfaces", "std_msgs", "diagnostic_msgs")
    }
    assert not any(m.startswith("dlmioc_ros.nodes") for m in imported)


def test_results_in_job_order_and_on_result_once_per_job() -> None:
    r = rig(SimPlanner("slow", solve_time=1.0), SimPlanner("fast", solve_time=0.3), max_in_flight=2)
    jobs = make_jobs(7)
    calls: list[tuple[int, Any]] = []
    results = r.run(jobs, on_result=lambda i, res: calls.append((i, res)))
    assert_results_match(jobs, results)
    assert sorted(i for i, _ in calls) == list(range(7))  # exactly once per job
    order = [i for i, _ in calls]
    assert order != sorted(order)  # completion order differs from job order: the ordering is real
    for i, res in calls:
        assert res is results[i]
    assert all(res.source == "remote" for res in results)
    assert r.stats["remote"] == 7 and r.stats["fallback"] == 0
    assert r.fallback.calls == []


def test_load_is_balanced_and_in_flight_is_capped() -> None:
    r = rig(SimPlanner("a"), SimPlanner("b"), max_in_flight=3, max_chunks=64)  # only the job cap
    jobs = make_jobs(12)
    assert_results_match(jobs, r.run(jobs))
    assert r.last["per_planner"] == {"a": 6, "b": 6}
    assert dict(r.transport.max_outstanding) == {"a": 3, "b": 3}
    # 12 jobs on 2 × 3 slots of 1 s each: two rounds
    assert r.last["seconds"] == pytest.approx(2.0, abs=0.01)
    assert len(r.transport.sends) == 12  # nothing sent twice
    assert r.last["redispatched"] == 0


def test_chunks_are_capped_by_max_batch_and_shrink_as_the_queue_empties() -> None:
    r = rig(SimPlanner("p"), max_in_flight=16, max_batch=4, max_chunks=64)
    jobs = make_jobs(20)
    assert_results_match(jobs, r.run(jobs))
    # t = 0: 4 full chunks fill the 16 slots; t = 1: the last 4 jobs in chunks of ceil(queue / 2)
    assert [(round(t), n) for t, _, n in r.transport.chunks] == [(0, 4)] * 4 + [(1, 2), (1, 1), (1, 1)]
    assert r.transport.max_outstanding["p"] == 16
    assert len(r.transport.sends) == 20 and r.last["per_planner"] == {"p": 20}


def test_chunks_in_flight_per_planner_are_capped_by_max_chunks() -> None:
    r = rig(SimPlanner("p"), max_in_flight=16, max_batch=4, max_chunks=2)
    jobs = make_jobs(20)
    assert_results_match(jobs, r.run(jobs))
    # two chunks at a time, however many job slots are free: the queue stays with the dispatcher
    assert [(round(t), n) for t, _, n in r.transport.chunks] == [
        (0, 4),
        (0, 4),
        (1, 4),
        (1, 4),
        (2, 2),
        (2, 1),
        (3, 1),
    ]
    assert r.transport.max_outstanding["p"] == 8
    assert len(r.transport.sends) == 20 and r.last["redispatched"] == 0


def test_scoring_comes_after_the_next_sends_one_plan_at_a_time() -> None:
    r = rig(
        SimPlanner("a", solve_time=1.0),
        SimPlanner("b", solve_time=1.5),
        max_in_flight=4,
        max_batch=4,
        max_chunks=1,
    )
    jobs = make_jobs(12)
    seen: list[tuple[float, int]] = []

    def on_result(i: int, _result: Any) -> None:
        seen.append((r.transport.now(), len(r.transport.chunks)))
        r.transport.advance(0.3)  # scoring takes time; answers due meanwhile wait in the transport

    assert_results_match(jobs, r.run(jobs, on_result=on_result))
    # t = 0: a gets 3 jobs, b 3; a answers at 1 and gets its next chunk before any plan is scored
    assert seen[0] == (pytest.approx(1.0, abs=1e-3), 3)
    # b answers at 1.5, while a's 3 plans are scored (1.0-1.9): b's next chunk goes out after
    # the plan being scored then (1.6), not after all three
    b_sends = [t for t, pid, _ in r.transport.chunks if pid == "b"]
    assert b_sends[1] == pytest.approx(1.6, abs=1e-3)
    assert len(seen) == 12 and r.last["redispatched"] == 0


def test_chunks_spread_over_planners_and_end_with_single_jobs() -> None:
    r = rig(SimPlanner("a"), SimPlanner("b"), max_in_flight=8, max_batch=8)
    jobs = make_jobs(24)
    assert_results_match(jobs, r.run(jobs))
    sizes = [n for _, _, n in r.transport.chunks]
    assert max(sizes) <= 8 and sum(sizes) == 24
    assert sizes[0] == 6  # ceil(24 / (2 × 2)): not all 8 to the first planner
    assert sizes[-2:] == [1, 1]
    assert dict(r.transport.max_outstanding) == {"a": 8, "b": 8}
    assert r.last["per_planner"] == {"a": 12, "b": 12}


def test_faster_planner_takes_more_jobs() -> None:
    r = rig(SimPlanner("fast", solve_time=1.0), SimPlanner("slow", solve_time=3.0), max_in_flight=1)
    jobs = make_jobs(8)
    assert_results_match(jobs, r.run(jobs))
    # fast answers at 1, 2, 3, ...; slow at 3, 6: slow takes jobs at t = 0 and t = 3
    assert r.last["per_planner"] == {"fast": 6, "slow": 2}
    assert dict(r.transport.max_outstanding) == {"fast": 1, "slow": 1}


def test_dead_planner_jobs_redispatched_after_liveness_floor() -> None:
    r = rig(
        SimPlanner("a", die_at=1.5), SimPlanner("b"), max_in_flight=2, job_timeout=30.0, heartbeat_timeout=5.0
    )
    jobs = make_jobs(8)
    results = r.run(jobs)
    assert_results_match(jobs, results)
    # a got 2 jobs at t = 0 (answered at 1) and 2 at t = 1 (lost when it died at 1.5)
    lost = [key for t, pid, key, _ in r.transport.sends_to("a") if t > 0.5]
    assert len(lost) == 2
    resent = [(t, pid) for t, pid, key, _ in r.transport.sends if key in lost and pid == "b"]
    assert len(resent) == 2
    # last heard at t = 1 (heartbeat + answers): gone once silent for more than the 5 s floor
    for t, _ in resent:
        assert 6.0 < t <= 6.0 + 0.1 + 1e-3
    assert r.last["seconds"] == pytest.approx(7.0, abs=0.11)  # not ~31 (job_timeout)
    assert r.last["redispatched"] == 2 and r.last["timeouts"] == 0
    assert r.last["per_planner"] == {"a": 2, "b": 6}
    assert r.last["fallback"] == 0
    assert r.dispatcher.live_planners() == ["b"]


def test_answers_keep_a_planner_alive_without_heartbeats() -> None:
    r = rig(SimPlanner("p", heartbeats=[0.0], solve_time=1.0), max_in_flight=1, heartbeat_timeout=5.0)
    jobs = make_jobs(12)
    assert_results_match(jobs, r.run(jobs))
    assert r.last["seconds"] == pytest.approx(12.0, abs=0.01)  # well past the 5 s floor
    assert r.last["per_planner"] == {"p": 12}
    assert r.last["fallback"] == 0 and r.last["redispatched"] == 0
    assert r.fallback.calls == []


def test_liveness_stretches_to_silence_factor_times_longest_gap_still_alive_after_8s() -> None:
    # heartbeats every 3 s, then 8 s of silence (9 -> 17), then again; answers at 19
    p = SimPlanner("p", heartbeats=[0.0, 3.0, 6.0, 9.0, 17.0, 18.0], solve_time=10.0)
    r = rig(p, heartbeat_timeout=5.0, silence_factor=4.0, job_timeout=100.0)
    r.transport.advance(9.0)  # the dispatcher sees the 3 s gaps at the start of the batch
    jobs = make_jobs(1)
    assert_results_match(jobs, r.run(jobs))
    assert r.last["per_planner"] == {"p": 1}
    assert r.last["redispatched"] == 0 and r.last["fallback"] == 0
    assert r.transport.t == pytest.approx(19.0, abs=0.01)


def test_liveness_stretches_to_silence_factor_times_longest_gap_dead_after_12s() -> None:
    p = SimPlanner("p", heartbeats=[0.0, 3.0, 6.0, 9.0], behaviour="silent")
    r = rig(p, heartbeat_timeout=5.0, silence_factor=4.0, job_timeout=100.0)
    r.transport.advance(9.0)
    jobs = make_jobs(1)
    assert_results_match(jobs, r.run(jobs))
    # declared gone 4 × 3 s = 12 s after its last heartbeat (not after the 5 s floor)
    assert len(r.fallback.calls) == 1
    t_fallback, candidates = r.fallback.calls[0]
    assert candidates == [0]
    assert 9.0 + 12.0 < t_fallback <= 9.0 + 12.0 + 0.1 + 1e-3
    assert r.last["redispatched"] == 1 and r.last["timeouts"] == 0 and r.last["fallback"] == 1
    assert r.last["seconds"] == pytest.approx(12.0, abs=0.11)


def test_job_timeout_redispatches_and_suspect_planner_gets_no_new_jobs() -> None:
    silent = SimPlanner("s", behaviour="silent")  # heartbeats on time, never answers
    good = SimPlanner("g", solve_time=1.0)
    r = rig(silent, good, max_in_flight=1, job_timeout=2.5)
    jobs = make_jobs(6)
    results = r.run(jobs)
    assert_results_match(jobs, results)
    to_silent = r.transport.sends_to("s")
    assert len(to_silent) == 1  # suspect after its time-out: never used again in the batch
    key = to_silent[0][2]
    resent = [t for t, pid, k, _ in r.transport.sends if k == key and pid == "g"]
    assert len(resent) == 1 and resent[0] >= 2.5  # after job_timeout, not before
    assert r.last["timeouts"] == 1 and r.last["redispatched"] == 1
    assert r.last["per_planner"] == {"g": 6}
    assert r.last["seconds"] == pytest.approx(6.0, abs=0.01)  # g alone, 1 s per job


def test_suspect_planner_is_used_again_once_it_answers() -> None:
    late = SimPlanner("late", solve_time=4.0)  # answers, but after job_timeout
    good = SimPlanner("g", solve_time=1.0)
    r = rig(late, good, max_in_flight=1, job_timeout=2.5)
    jobs = make_jobs(10)
    assert_results_match(jobs, r.run(jobs))
    to_late = [t for t, *_ in r.transport.sends_to("late")]
    assert to_late[0] == pytest.approx(0.0, abs=1e-3)
    # suspect from its time-out (2.5) until its late answer (4.0): no job in between
    assert not any(2.5 < t < 4.0 for t in to_late)
    assert [round(t, 3) for t in to_late] == [0.0, 4.0, 8.0]  # trusted again right at each late answer
    # each of its 3 jobs times out (2.5 s < 4 s) and is re-sent to g; its answers of the first two beat g's
    assert r.last["timeouts"] == 3 and r.last["redispatched"] == 3
    assert r.last["per_planner"] == {"g": 8, "late": 2}
    assert r.stats["stale_results"] == 2  # g's answers to the two jobs late answered first


def test_late_result_for_a_requeued_job_is_taken_and_not_resent() -> None:
    late = SimPlanner("late", solve_time=4.0)
    busy = SimPlanner("g", solve_time=2.0)
    r = rig(late, busy, max_in_flight=1, job_timeout=2.5)
    jobs = make_jobs(4)
    assert_results_match(jobs, r.run(jobs))
    # j0 -> late at 0; j1 -> g at 0, j2 -> g at 2; j0 times out at 2.5 and waits in the queue (late is
    # suspect, g is full) until late's answer at 4 finishes it: it is never sent again
    j0 = f"{TUNER}/0/0"
    assert [(pid, round(t, 3)) for t, pid, key, _ in r.transport.sends if key == j0] == [("late", 0.0)]
    assert r.last["timeouts"] == 1 and r.last["redispatched"] == 1
    assert r.stats["stale_results"] == 0
    assert r.last["per_planner"] == {"g": 3, "late": 1}


def test_round_robin_spreads_single_job_batches() -> None:
    r = rig(SimPlanner("a"), SimPlanner("b"), SimPlanner("c"))
    for _ in range(6):
        assert_results_match(make_jobs(1), r.run(make_jobs(1)))
    assert r.stats["per_planner"] == {"a": 2, "b": 2, "c": 2}
    assert r.stats["batches"] == 6 and r.stats["jobs"] == 6


def test_planner_no_longer_ready_gets_no_new_jobs() -> None:
    r = rig(SimPlanner("a", ready=lambda t: t < 2.0), SimPlanner("b"), max_in_flight=1)
    jobs = make_jobs(8)
    assert_results_match(jobs, r.run(jobs))
    to_a = [t for t, *_ in r.transport.sends_to("a")]
    assert len(to_a) == 2 and max(to_a) < 2.0  # at 0 and 1; its heartbeat at 2 says not ready
    assert r.last["per_planner"] == {"a": 2, "b": 6}
    assert r.last["redispatched"] == 0  # its in-flight job was still answered


def test_busy_answer_is_redispatched_to_another_planner() -> None:
    r = rig(
        SimPlanner("busy", behaviour="busy", solve_time=0.2), SimPlanner("ok"), max_in_flight=4, max_chunks=64
    )
    jobs = make_jobs(4)
    results = r.run(jobs)
    assert_results_match(jobs, results)
    assert len(r.transport.sends_to("busy")) == 2  # its first 2 come back, then untried "ok" is preferred
    assert r.last["redispatched"] == 2
    assert r.last["per_planner"] == {"ok": 4}
    assert r.last["fallback"] == 0 and r.last["rejected"] == 0


def test_busy_first_then_result_from_the_same_planner() -> None:
    r = rig(SimPlanner("p", behaviour=first_result_bad("busy")))
    jobs = make_jobs(3)
    assert_results_match(jobs, r.run(jobs))
    assert len(r.transport.sends_to("p")) == 6
    assert r.last["redispatched"] == 3 and r.last["per_planner"] == {"p": 3}


def test_rejected_job_goes_to_fallback_and_is_not_resent() -> None:
    behaviour = lambda job, n: "rejected" if job.candidate == 1 else "result"  # noqa: E731
    r = rig(SimPlanner("p", behaviour=behaviour), SimPlanner("q", behaviour=behaviour))
    jobs = make_jobs(4)
    results = r.run(jobs)
    assert_results_match(jobs, results)
    assert r.fallback.candidates == [1]
    assert [res.source for res in results] == ["remote", "fallback", "remote", "remote"]
    assert sum(1 for _, _, key, _ in r.transport.sends if key == f"{TUNER}/0/1") == 1
    assert r.last["rejected"] == 1 and r.last["fallback"] == 1 and r.last["remote"] == 3
    assert r.last["redispatched"] == 0
    assert r.log.count("error", "rejected") == 1


def test_malformed_answer_counts_bad_result_and_redispatches() -> None:
    r = rig(SimPlanner("p", behaviour=first_result_bad("malformed")))
    jobs = make_jobs(2)
    assert_results_match(jobs, r.run(jobs))
    assert r.stats["bad_results"] == 2
    assert r.last["redispatched"] == 2 and r.last["per_planner"] == {"p": 2}
    assert len(r.transport.sends_to("p")) == 4


def test_trajectory_with_wrong_row_count_is_treated_as_malformed() -> None:
    r = rig(SimPlanner("p", behaviour=first_result_bad("wrong_rows")))
    jobs = make_jobs(3)
    results = r.run(jobs)
    assert_results_match(jobs, results)  # only (T + 1)-row results are accepted
    assert r.stats["bad_results"] == 3
    assert r.last["redispatched"] == 3 and r.last["remote"] == 3
    assert r.log.count("warning", "rows") == 3


def test_result_without_trajectory_is_accepted() -> None:
    r = rig()
    r.transport.add(SimPlanner("p", behaviour="silent", solve_time=1.0))
    failed = FakeResult(trajectory=None, success=False, status="exception")
    r.transport.inject(0.5, JobAnswer(f"{TUNER}/0/0", "p", 0.5, "result", failed))
    results = r.run(make_jobs(1))
    assert results[0] is failed
    assert r.stats["bad_results"] == 0 and r.last["remote"] == 1


def test_duplicate_and_unknown_answers_are_stale_and_first_result_wins() -> None:
    r = rig(SimPlanner("d", behaviour="duplicate", duplicate_delay=0.3), max_in_flight=1)
    foreign = plan_of(make_jobs(1)[0], value=123.0, source="foreign")
    r.transport.inject(0.5, JobAnswer("other_tuner/0/0", "d", 0.5, "result", foreign))
    r.transport.inject(0.6, JobAnswer(f"{TUNER}/7/0", "d", 0.6, "result", foreign))  # a batch not in flight
    jobs = make_jobs(4)
    results = r.run(jobs)
    assert_results_match(jobs, results)  # not the duplicates' -1 nor the foreign 123
    # duplicates of jobs 0..2 arrive within the batch, job 3's only after it
    assert r.stats["stale_results"] == 2 + 3
    jobs2 = make_jobs(1)
    assert_results_match(jobs2, r.run(jobs2))
    assert r.stats["stale_results"] == 2 + 4  # job 3's duplicate, in the next batch
    assert r.stats["per_planner"] == {"d": 5}


def test_duplicate_in_the_same_wait_is_stale() -> None:
    r = rig(SimPlanner("d", behaviour="duplicate", duplicate_delay=0.0))
    jobs = make_jobs(3)
    assert_results_match(jobs, r.run(jobs))
    assert r.stats["stale_results"] == 3 and r.stats["remote"] == 3


def test_max_attempts_exhausted_goes_to_fallback() -> None:
    r = rig(SimPlanner("p", behaviour="busy", solve_time=0.5), max_attempts=2)
    jobs = make_jobs(3)
    results = r.run(jobs)
    assert_results_match(jobs, results)
    assert all(res.source == "fallback" for res in results)
    per_key = collections.Counter(key for _, _, key, _ in r.transport.sends)
    assert per_key == {f"{TUNER}/0/{i}": 2 for i in range(3)}
    assert sorted(r.fallback.candidates) == [0, 1, 2]
    assert r.last["fallback"] == 3 and r.last["redispatched"] == 6 and r.last["remote"] == 0


def test_no_planner_uses_fallback_after_planner_wait() -> None:
    r = rig(planner_wait=3.0)
    jobs = make_jobs(3)
    results = r.run(jobs)
    assert_results_match(jobs, results)
    assert len(r.fallback.calls) == 1
    t, candidates = r.fallback.calls[0]
    assert candidates == [0, 1, 2]
    assert 3.0 <= t <= 3.0 + 1e-3
    assert r.last == {
        "jobs": 3,
        "remote": 0,
        "fallback": 3,
        "redispatched": 0,
        "timeouts": 0,
        "rejected": 0,
        "per_planner": {},
        "seconds": pytest.approx(3.0, abs=1e-3),
    }


def test_no_planner_and_no_wait_uses_fallback_at_once() -> None:
    r = rig(planner_wait=0.0)
    jobs = make_jobs(2)
    assert_results_match(jobs, r.run(jobs))
    assert r.fallback.calls[0][0] <= 1e-3
    assert r.transport.sends == []


def test_planner_appearing_during_planner_wait_is_used() -> None:
    r = rig(SimPlanner("late", start=1.5), planner_wait=10.0)
    jobs = make_jobs(2)
    assert_results_match(jobs, r.run(jobs))
    assert r.fallback.calls == []
    assert r.last["per_planner"] == {"late": 2}
    assert all(t == pytest.approx(1.5, abs=1e-3) for t, *_ in r.transport.sends)
    assert r.last["seconds"] == pytest.approx(2.5, abs=1e-3)


def test_fallback_never_raises_learning_error() -> None:
    r = rig(planner_wait=1.0, fallback="never")
    with pytest.raises(LearningError, match="fallback='never'") as info:
        r.run(make_jobs(2))
    assert not isinstance(info.value, EvaluationCancelled)
    assert r.fallback.calls == []
    assert r.transport.t == pytest.approx(1.0, abs=1e-3)


def test_fallback_never_raises_when_the_only_planner_dies() -> None:
    r = rig(SimPlanner("p", die_at=0.5, behaviour="silent"), fallback="never")
    with pytest.raises(LearningError, match="p \\(silent\\)"):
        r.run(make_jobs(1))
    assert r.fallback.calls == []
    assert r.transport.t == pytest.approx(5.0, abs=0.11)


def test_incompatible_planner_is_never_used_and_warned_once() -> None:
    bad = SimPlanner("bad", values={"planner_hash": "hash-other"})
    r = rig(bad, SimPlanner("good"), max_in_flight=2)
    jobs = make_jobs(8)
    assert_results_match(jobs, r.run(jobs))
    assert r.transport.sends_to("bad") == []
    assert r.last["per_planner"] == {"good": 8}
    assert r.log.count("warning", "incompatible") == 1
    assert r.log.count("warning", "planner_hash is 'hash-other', expected 'hash-ok'") == 1
    assert r.transport.t > 3.0  # several heartbeats of "bad" were seen, one warning
    assert r.dispatcher.live_planners() == ["good"]


def test_planner_missing_an_expected_value_is_incompatible() -> None:
    transport = FakeTransport(expected={})  # heartbeats announce only the session
    transport.add(SimPlanner("p"))
    fallback = FakeFallback(transport)
    d = Dispatcher(
        transport, horizon=HORIZON, fallback=fallback, expected=EXPECTED, tuner_id=TUNER, log=FakeLog()
    )
    jobs = make_jobs(2)
    assert_results_match(jobs, d.evaluate(jobs))
    assert transport.sends == [] and fallback.candidates == [0, 1]


def test_incompatible_planner_becomes_usable_when_compatible() -> None:
    p = SimPlanner("p", values=lambda t: {"horizon": "99"} if t < 3.0 else {})
    r = rig(p, planner_wait=10.0)
    jobs = make_jobs(2)
    assert_results_match(jobs, r.run(jobs))
    assert r.fallback.calls == []
    assert r.last["per_planner"] == {"p": 2}
    assert all(t == pytest.approx(3.0, abs=1e-3) for t, *_ in r.transport.sends)
    assert r.log.count("warning", "incompatible") == 1
    assert r.log.count("info", "compatible again") == 1


def test_planner_turning_incompatible_gets_its_jobs_redispatched() -> None:
    turn = SimPlanner(
        "turn", values=lambda t: {"planner_hash": "changed"} if t >= 2.0 else {}, behaviour="silent"
    )
    r = rig(turn, SimPlanner("ok"), max_in_flight=1)
    jobs = make_jobs(2)
    assert_results_match(jobs, r.run(jobs))
    assert r.last["per_planner"] == {"ok": 2}
    assert r.last["redispatched"] == 1 and r.last["timeouts"] == 0
    resend = [t for t, pid, *_ in r.transport.sends if pid == "ok"][-1]
    assert resend == pytest.approx(2.0, abs=1e-3)


def test_restarted_planner_in_flight_jobs_are_redispatched() -> None:
    r = rig(SimPlanner("a", restart_at=0.5, solve_time=2.0), SimPlanner("b", solve_time=2.0), max_in_flight=2)
    jobs = make_jobs(4)
    results = r.run(jobs)
    assert_results_match(jobs, results)
    # a's 2 jobs from t = 0 are lost in its restart at 0.5, noticed at its heartbeat at t = 1
    assert r.last["redispatched"] == 2 and r.last["timeouts"] == 0
    resent = [t for t, *_ in r.transport.sends[4:]]
    assert len(resent) == 2 and all(t == pytest.approx(1.0, abs=1e-3) for t in resent)
    assert r.last["seconds"] == pytest.approx(3.0, abs=0.01)  # not 5 s liveness floor, not 30 s job_timeout
    assert r.log.count("warning", "planner a restarted") == 1
    assert sum(r.last["per_planner"].values()) == 4 and r.last["fallback"] == 0


def test_planner_not_ready_is_not_used() -> None:
    r = rig(SimPlanner("unready", ready=False), SimPlanner("ready"))
    jobs = make_jobs(5)
    assert_results_match(jobs, r.run(jobs))
    assert r.transport.sends_to("unready") == []
    assert r.last["per_planner"] == {"ready": 5}
    assert r.dispatcher.live_planners() == ["ready"]


def test_only_planner_not_ready_means_fallback() -> None:
    r = rig(SimPlanner("unready", ready=False), planner_wait=2.0)
    jobs = make_jobs(2)
    assert_results_match(jobs, r.run(jobs))
    assert r.transport.sends == []
    assert r.fallback.candidates == [0, 1]
    assert r.fallback.calls[0][0] == pytest.approx(2.0, abs=1e-3)


def test_planner_becoming_ready_is_used() -> None:
    r = rig(SimPlanner("p", ready=lambda t: t >= 2.0), planner_wait=5.0)
    jobs = make_jobs(2)
    assert_results_match(jobs, r.run(jobs))
    assert r.fallback.calls == []
    assert all(t == pytest.approx(2.0, abs=1e-3) for t, *_ in r.transport.sends)


def test_cancel_before_evaluate_raises() -> None:
    r = rig(SimPlanner("p"))
    r.dispatcher.cancel()
    with pytest.raises(EvaluationCancelled):
        r.run(make_jobs(2))
    assert r.transport.sends == [] and r.transport.wakes == 1


def test_cancel_from_on_result_raises_and_later_evaluations_too() -> None:
    r = rig(SimPlanner("p"), max_in_flight=1)
    calls: list[int] = []

    def on_result(i: int, _result: Any) -> None:
        calls.append(i)
        r.dispatcher.cancel()

    with pytest.raises(EvaluationCancelled, match="cancelled with 3 of 4 jobs open"):
        r.run(make_jobs(4), on_result=on_result)
    assert calls == [0]
    assert r.transport.wakes == 1
    assert r.transport.t < 1.1  # promptly: no waiting for the next answer
    assert r.fallback.calls == []
    assert r.stats["batches"] == 1 and r.stats["remote"] == 1
    with pytest.raises(EvaluationCancelled):
        r.run(make_jobs(1))


def test_cancel_during_planner_wait_raises() -> None:
    r = rig(planner_wait=100.0)
    r.transport.call_at(1.05, r.dispatcher.cancel)  # "another thread" at shutdown
    with pytest.raises(EvaluationCancelled, match="1 of 1 jobs open"):
        r.run(make_jobs(1))
    assert r.transport.t == pytest.approx(1.05, abs=1e-3)  # not after planner_wait (100 s)
    assert r.fallback.calls == [] and r.transport.wakes == 1


def test_cancel_while_waiting_for_answers_raises_promptly() -> None:
    r = rig(SimPlanner("p", solve_time=10.0), job_timeout=100.0, poll_period=5.0)
    r.transport.call_at(2.0, r.dispatcher.cancel)
    with pytest.raises(EvaluationCancelled, match="3 of 3 jobs open"):
        r.run(make_jobs(3))
    assert r.transport.t == pytest.approx(
        2.0, abs=1e-3
    )  # woken: neither the poll (5 s) nor the answers (10 s)
    assert len(r.transport.sends) == 3 and r.fallback.calls == []
    assert r.last["jobs"] == 3 and r.last["remote"] == 0
    # answers of the cancelled batch are stale for the dispatcher (it raises before looking, though)
    with pytest.raises(EvaluationCancelled):
        r.run(make_jobs(1))


def test_close_closes_transport_and_fallback_once() -> None:
    r = rig(SimPlanner("p"))
    r.dispatcher.close()
    r.dispatcher.close()
    assert r.transport.closed == 1 and r.fallback.closed == 1
    with pytest.raises(EvaluationCancelled, match="closed"):
        r.run(make_jobs(1))


def test_context_manager_closes() -> None:
    r = rig(SimPlanner("p"))
    with r.dispatcher as d:
        assert_results_match(make_jobs(2), d.evaluate(make_jobs(2)))
    assert r.transport.closed == 1 and r.fallback.closed == 1


def test_stats_and_last_batch_numbers() -> None:
    busy_once = lambda job, n: "busy" if (job.candidate, n) == (0, 1) else "result"  # noqa: E731
    r = rig(SimPlanner("a", behaviour=busy_once), SimPlanner("b"), max_in_flight=2)
    assert r.stats == {
        "batches": 0,
        "jobs": 0,
        "remote": 0,
        "fallback": 0,
        "redispatched": 0,
        "timeouts": 0,
        "rejected": 0,
        "stale_results": 0,
        "bad_results": 0,
        "per_planner": {},
    }
    assert r.last == {}
    jobs = make_jobs(4)
    assert_results_match(jobs, r.run(jobs))
    first = dict(r.last)
    assert first["jobs"] == 4 and first["remote"] == 4 and first["redispatched"] == 1
    assert sum(first["per_planner"].values()) == 4
    jobs2 = make_jobs(6)
    assert_results_match(jobs2, r.run(jobs2))
    assert r.last["jobs"] == 6 and r.last["redispatched"] == 0 and r.last["remote"] == 6
    assert sum(r.last["per_planner"].values()) == 6
    stats = r.stats
    assert stats["batches"] == 2 and stats["jobs"] == 10 and stats["remote"] == 10
    assert stats["redispatched"] == 1 and stats["fallback"] == 0
    per = collections.Counter(first["per_planner"]) + collections.Counter(r.last["per_planner"])
    assert stats["per_planner"] == dict(per)
    assert r.last["seconds"] == pytest.approx(2.0, abs=0.01)  # 6 jobs on 2 × 2 slots: ceil(6/4) rounds of 1 s
    # keys carry the batch number: a second batch never reuses the first's keys
    assert {key.split("/")[1] for _, _, key, _ in r.transport.sends} == {"0", "1"}


def test_empty_job_list_returns_empty() -> None:
    r = rig(SimPlanner("p"))
    assert r.run([]) == []
    assert r.stats["batches"] == 0 and r.transport.sends == [] and r.transport.waits == 0
    assert r.fallback.calls == []


def test_fallback_with_other_horizon_is_rejected() -> None:
    transport = FakeTransport()
    with pytest.raises(LearningError, match="horizon"):
        Dispatcher(transport, horizon=HORIZON, fallback=FakeFallback(transport, horizon=HORIZON + 1))


@pytest.mark.parametrize(
    "kwargs",
    [
        {"job_timeout": 0.0},
        {"job_timeout": -1.0},
        {"job_timeout": math.nan},
        {"job_timeout": math.inf},
        {"job_timeout": "30"},
        {"heartbeat_timeout": 0},
        {"heartbeat_timeout": math.inf},
        {"poll_period": 0.0},
        {"silence_factor": 0.0},
        {"silence_factor": -2.0},
        {"planner_wait": -0.1},
        {"planner_wait": math.nan},
        {"planner_wait": math.inf},
        {"max_in_flight": 0},
        {"max_in_flight": 1.5},
        {"max_in_flight": True},
        {"max_attempts": 0},
        {"max_attempts": "3"},
        {"max_batch": 0},
        {"max_batch": 2.5},
        {"fallback": "always"},
        {"fallback": None},
    ],
)
def test_dispatch_options_validation(kwargs: dict[str, Any]) -> None:
    name = next(iter(kwargs))
    with pytest.raises(LearningError, match=f"DispatchOptions.{name}"):
        DispatchOptions(**kwargs)


def test_dispatch_options_valid_edges() -> None:
    opts = DispatchOptions(
        planner_wait=0, max_in_flight=1, max_attempts=1, max_batch=1, job_timeout=1, fallback="never"
    )
    assert (opts.planner_wait, opts.max_in_flight, opts.max_attempts, opts.max_batch, opts.fallback) == (
        0,
        1,
        1,
        1,
        "never",
    )


@pytest.mark.parametrize("status", ANSWER_STATUSES)
def test_job_answer_validation(status: str) -> None:
    result = plan_of(make_jobs(1)[0])
    if status == "result":
        JobAnswer("k", "p", 0.0, status, result)
        with pytest.raises(LearningError):
            JobAnswer("k", "p", 0.0, status)
    else:
        JobAnswer("k", "p", 0.0, status)
        with pytest.raises(LearningError):
            JobAnswer("k", "p", 0.0, status, result)


def test_job_answer_unknown_status() -> None:
    with pytest.raises(LearningError, match="status"):
        JobAnswer("k", "p", 0.0, "done")


def test_rejected_job_answered_meanwhile_is_not_solved_again_by_the_fallback() -> None:
    r = rig(SimPlanner("s", behaviour="silent"), SimPlanner("g", behaviour="silent"), job_timeout=2.5)
    jobs = make_jobs(1)
    key = f"{TUNER}/0/0"
    # j0 -> s at 0, times out at 2.5 -> g; at 3 g rejects it and s's late result arrives, in one wait()
    r.transport.inject(3.0, JobAnswer(key, "g", 3.0, "rejected", message="cannot decode"))
    r.transport.inject(3.0, JobAnswer(key, "s", 3.0, "result", plan_of(jobs[0])))
    results = r.run(jobs)
    assert_results_match(jobs, results)
    assert [pid for _, pid, *_ in r.transport.sends] == ["s", "g"]
    assert results[0].source == "remote"
    assert r.last["remote"] == 1 and r.last["rejected"] == 1
    assert r.fallback.calls == []  # actually [(3.0, [0])]
    assert r.last["remote"] + r.last["fallback"] == r.last["jobs"]  # actually 1 + 1 == 1


def test_restart_downtime_does_not_stretch_the_liveness_timeout() -> None:
    beats = [float(t) for t in range(0, 11)] + [float(t) for t in range(40, 46)]
    p = SimPlanner("p", heartbeats=beats, restart_at=40.0, die_at=45.5, behaviour="silent")
    r = rig(p, heartbeat_timeout=5.0, silence_factor=4.0, job_timeout=1000.0)
    r.transport.advance(42.0)  # gone 10 -> 40, back with a new session (restarted), seen by the next batch
    jobs = make_jobs(1)
    assert_results_match(jobs, r.run(jobs))
    assert r.log.count("warning", "restarted") == 1
    t_fallback = r.fallback.calls[0][0]
    # dies (again) at 45.5, last heard at 45: gone after the 5 s floor (regular 1 s heartbeats since the
    # restart)
    assert t_fallback == pytest.approx(50.0, abs=0.11)  # actually 45 + 4 × 30 = 165
