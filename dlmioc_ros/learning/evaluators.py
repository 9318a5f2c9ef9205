"""Evaluators: where a generation's plans are computed.

A tuner generation is population × demos independent plans.  It is handed to an ``Evaluator`` as
one batch of ``PlanJob``s; the evaluator returns one result per job, in job order.  Three places:

* ``SerialEvaluator``: in this process, one ``MotionOptimizer``.
* ``ProcessPoolEvaluator``: a process pool over the machine's cores.  Workers build their own
  optimizer from a picklable ``PlannerSpec`` (URDF XML + key points + options): Pinocchio objects
  are never pickled.
* ``dispatch.Dispatcher``: remote planner nodes, over a transport (ROS topics in
  ``dlmioc_ros.nodes.remote_evaluator``).

A job carries its whole initialization (``warm_start`` or cold), so every evaluator returns the same
bits for the same jobs.

A result is anything with the ``PlanResultLike`` attributes; ``planning.PlanResult`` is one.  A
solver crash inside a job (a numerical exception) becomes a ``FailedPlan`` so that one bad θ costs
the failure penalty instead of ending the run; malformed input (``PlanningError``) still raises.
"""

from __future__ import annotations

import hashlib
import logging
import math
import multiprocessing
import os
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from typing import Callable, Optional, Protocol, Sequence, runtime_checkable

import numpy as np

from dlmioc_ros.learning.errors import LearningError
from dlmioc_ros.planning import (
    CostWeights,
    MotionOptimizer,
    PlannerOptions,
    PlanningContext,
    PlanningError,
    WarmStart,
)
from dlmioc_ros.robot import LWR_DEFAULT_POSTURE, LWR_KEY_POINTS, ArmModel, KeyPoint, bundled_urdf_path
from dlmioc_ros.robot.config import ResolvedRobot, RobotConfig, build_arm

__all__ = [
    "Evaluator",
    "FailedPlan",
    "PlanJob",
    "PlanResultLike",
    "PlannerSpec",
    "ProcessPoolEvaluator",
    "ResultCallback",
    "SerialEvaluator",
    "solve_job",
]

_log = logging.getLogger(__name__)


@dataclass(frozen=True)
class PlanJob:
    """One plan to compute.

    Attributes:
        demo_key: key of the demonstration whose context is planned (for logs).
        candidate: index of the candidate θ in its generation.
        context: planning context γ of that demo.
        theta: (d,) search vector of the candidate (as CMA proposed it; the cost uses |θ|).
        weights: raw cost weights ``ParameterSpace.decode(theta)``.
        warm_start: the initialization: a previous solution for the same context chosen by the
            tuner, or ``None`` = cold start.  Part of the job: the plan depends on it.
    """

    demo_key: str
    candidate: int
    context: PlanningContext
    theta: np.ndarray
    weights: CostWeights
    warm_start: WarmStart | None = None


@runtime_checkable
class PlanResultLike(Protocol):
    """What the tuner reads from a plan result (``planning.PlanResult`` satisfies it)."""

    # Read-only members: frozen dataclasses (PlanResult, FailedPlan) satisfy them, and each may
    # narrow a type (PlanResult.trajectory is never None, FailedPlan.trajectory always is).
    @property
    def trajectory(self) -> np.ndarray | None: ...
    @property
    def dt(self) -> float: ...
    @property
    def success(self) -> bool: ...
    @property
    def status(self) -> str: ...
    @property
    def message(self) -> str: ...
    @property
    def max_violation(self) -> float: ...
    @property
    def solve_time(self) -> float: ...
    @property
    def warm_start(self) -> WarmStart | None: ...


@dataclass(frozen=True)
class FailedPlan:
    """A job whose solve raised: no trajectory, counted as a failed plan.

    Attributes:
        status: ``"exception"``.
        message: the exception's type and text.
    """

    status: str
    message: str
    trajectory: None = None
    dt: float = math.nan
    success: bool = False
    max_violation: float = math.inf
    solve_time: float = 0.0
    warm_start: None = None


ResultCallback = Callable[[int, "PlanResultLike"], None]
"""``on_result(job index, result)``: called once per job, in the caller's thread, as soon as that
job's result is final (so the caller can score plans while later ones are still being planned)."""


class Evaluator(Protocol):
    """Computes a batch of plans; returns one result per job, in job order.

    ``on_result``, when given, is called once per job with its final result before ``evaluate``
    returns (in completion order; the same results as the returned list).

    Attributes:
        horizon: the planner's T; every trajectory has T + 1 rows.
    """

    horizon: int

    def evaluate(
        self, jobs: Sequence[PlanJob], on_result: Optional[ResultCallback] = None
    ) -> list[PlanResultLike]: ...

    def close(self) -> None: ...


def solve_job(optimizer: MotionOptimizer, job: PlanJob) -> PlanResultLike:
    """Solve one job; a numerical exception in the solver becomes a ``FailedPlan``."""
    try:
        return optimizer.solve(job.context, job.weights, warm_start=job.warm_start)
    except PlanningError:
        raise  # malformed input is a bug upstream, not a bad θ
    except (ArithmeticError, np.linalg.LinAlgError, RuntimeError) as err:
        message = f"{type(err).__name__}: {err}"
        _log.warning("plan for demo %s, candidate %d raised %s", job.demo_key, job.candidate, message)
        return FailedPlan(status="exception", message=message)


@dataclass(frozen=True)
class PlannerSpec:
    """Everything a worker process needs to build its own planner (plain, picklable values).

    Attributes:
        urdf_xml: the robot description XML.
        key_points: key points of the arm model.
        end_effector: end-effector frame name.
        default_posture: (n,) q_default in radians, model joint order, or ``None``.
        options: planner options (horizon, duration, ...).
        held_joints: ``(joint, position)`` of the joints held fixed (``robot.joints``); the
            model is reduced to the others.  Empty: every joint of the description is planned.
    """

    urdf_xml: str
    key_points: tuple[KeyPoint, ...]
    end_effector: str
    default_posture: tuple[float, ...] | None
    options: PlannerOptions
    held_joints: tuple[tuple[str, float], ...] = ()

    def __post_init__(self) -> None:
        if not self.urdf_xml.strip():
            raise LearningError("PlannerSpec.urdf_xml is empty")
        object.__setattr__(self, "key_points", tuple(self.key_points))
        if self.default_posture is not None:
            object.__setattr__(self, "default_posture", tuple(float(v) for v in self.default_posture))
        if not isinstance(self.options, PlannerOptions):
            raise LearningError(
                f"PlannerSpec.options must be PlannerOptions, got {type(self.options).__name__}"
            )
        object.__setattr__(self, "held_joints", tuple((str(n), float(v)) for n, v in self.held_joints))

    @classmethod
    def from_robot(cls, robot: RobotConfig | ResolvedRobot, options: PlannerOptions) -> "PlannerSpec":
        """The planner of a robot configuration (``robot.config``): planned joints only."""
        resolved = robot.resolve() if isinstance(robot, RobotConfig) else robot
        return cls(
            urdf_xml=resolved.urdf_xml,
            key_points=resolved.key_points,
            end_effector=resolved.end_effector,
            default_posture=resolved.default_posture,
            options=options,
            held_joints=resolved.joints.held,
        )

    @classmethod
    def bundled_lwr(cls, options: PlannerOptions) -> "PlannerSpec":
        """The bundled KUKA LWR with its default key points and posture (``default_lwr_model``)."""
        return cls(
            urdf_xml=bundled_urdf_path().read_text(),
            key_points=LWR_KEY_POINTS,
            end_effector="lwr_palm",
            default_posture=LWR_DEFAULT_POSTURE,
            options=options,
        )

    def fingerprint(self) -> str:
        """A short hash of everything besides the request that a plan depends on (URDF, key points,
        end effector, posture, options): planners with equal fingerprints give equal plans."""
        fields: tuple[object, ...] = (
            self.urdf_xml,
            self.key_points,
            self.end_effector,
            self.default_posture,
            self.options,
        )
        if self.held_joints:  # absent from the text without held joints: the hashes stay as they were
            fields += (self.held_joints,)
        text = repr(fields)
        return hashlib.sha256(text.encode()).hexdigest()[:16]

    def build_model(self) -> ArmModel:
        if self.held_joints:
            return build_arm(
                self.urdf_xml,
                self.held_joints,
                key_points=self.key_points,
                end_effector=self.end_effector,
                default_posture=self.default_posture,
            )
        return ArmModel.from_urdf_string(
            self.urdf_xml,
            key_points=self.key_points,
            end_effector=self.end_effector,
            default_posture=self.default_posture,
        )

    def build_optimizer(self) -> MotionOptimizer:
        return MotionOptimizer(self.build_model(), self.options)


class SerialEvaluator:
    """Plans every job in this process, one after the other."""

    def __init__(self, optimizer: MotionOptimizer) -> None:
        self.optimizer = optimizer
        self.horizon = int(optimizer.options.horizon)

    def evaluate(
        self, jobs: Sequence[PlanJob], on_result: Optional[ResultCallback] = None
    ) -> list[PlanResultLike]:
        results = []
        for i, job in enumerate(jobs):
            results.append(solve_job(self.optimizer, job))
            if on_result is not None:
                on_result(i, results[-1])
        return results

    def close(self) -> None:
        pass

    def __enter__(self) -> "SerialEvaluator":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


_WORKER_OPTIMIZER: MotionOptimizer | None = None


def _init_worker(spec: PlannerSpec) -> None:
    global _WORKER_OPTIMIZER
    _WORKER_OPTIMIZER = spec.build_optimizer()


def _solve_in_worker(job: PlanJob) -> PlanResultLike:
    if _WORKER_OPTIMIZER is None:
        raise LearningError("worker planner not initialized")
    return solve_job(_WORKER_OPTIMIZER, job)


class ProcessPoolEvaluator:
    """Plans jobs in a pool of worker processes, each with its own optimizer.

    Args:
        spec: how workers build their planner.
        workers: number of processes; ``None`` = the CPUs this process may use.
        start_method: multiprocessing start method; ``"spawn"`` by default so that workers never
            inherit a forked copy of threaded BLAS or Pinocchio state.
    """

    def __init__(self, spec: PlannerSpec, *, workers: int | None = None, start_method: str = "spawn") -> None:
        if workers is None:
            workers = (
                len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
            )
        if workers < 1:
            raise LearningError(f"ProcessPoolEvaluator.workers must be >= 1, got {workers}")
        self.spec = spec
        self.workers = workers
        self.horizon = int(spec.options.horizon)
        self._pool: ProcessPoolExecutor | None = ProcessPoolExecutor(
            max_workers=workers,
            mp_context=multiprocessing.get_context(start_method),
            initializer=_init_worker,
            initargs=(spec,),
        )

    def evaluate(
        self, jobs: Sequence[PlanJob], on_result: Optional[ResultCallback] = None
    ) -> list[PlanResultLike]:
        if self._pool is None:
            raise LearningError("ProcessPoolEvaluator is closed")
        if not jobs:
            return []
        # Small chunks balance uneven solve times (10-150 ms) at ~0.1 ms IPC cost per job.
        chunksize = max(1, len(jobs) // (8 * self.workers))
        results = []
        for i, result in enumerate(
            self._pool.map(_solve_in_worker, jobs, chunksize=chunksize)
        ):  # in order, as they come
            results.append(result)
            if on_result is not None:
                on_result(i, result)
        return results

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None

    def __enter__(self) -> "ProcessPoolEvaluator":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
