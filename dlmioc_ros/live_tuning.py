"""The tuner node's loop and input rules around a ``TuningSession`` (ROS-free).

``tuning_session.TuningSession`` decides which demos are admitted, when generations run and what
the status says; this module holds what the node adds around it:

* :class:`LiveInputs`: the latest joint state and scene.  A sketch or a grasp point starts at the
  latest joint state (none yet: refused), a grasp point needs the scene's grasp object; sketches,
  grasp points and scene markers must be in the world frame, and '' is read as it
  (:func:`expected_frame`, the planner's rule).  A live demo's key is ``topic/<stamp>`` or, for
  advice, ``advice/<stamp>``; drops are counted as ``<kind>`` or ``temporary_<kind>``.
* :class:`TuningLoop`: one step per call — admit the queued demos, then finish (after
  ``max_generations``), wait (too few demos) or run one generation; a shutdown during a
  generation drops it (``EvaluationCancelled``), anything else marks the session failed.
* :class:`ThetaLatch`: θ is published when ``Tuner.best`` changed, not every generation.
* :func:`best_plan_stamps`: after a generation that changed ``Tuner.best``, its plan per demo (in
  demo order; a demo whose plan failed has none) and that plan's end-effector path share a stamp
  unique per demo — the publication time plus the demo's index in ns — which pairs a path with
  its plan, whose ``frame_id`` is the demo key.
"""

from __future__ import annotations

import threading
import traceback
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from dlmioc_ros.errors import DlmiocError
from dlmioc_ros.learning import GenerationRecord
from dlmioc_ros.learning.dispatch import EvaluationCancelled
from dlmioc_ros.learning.timing import DurationModel
from dlmioc_ros.tuning_session import TuningSession

__all__ = [
    "LiveInputError",
    "LiveInputs",
    "Step",
    "ThetaLatch",
    "TuningLoop",
    "best_plan_stamps",
    "drop_reason",
    "expected_frame",
    "live_key",
]


class LiveInputError(DlmiocError, ValueError):
    """A live demo that cannot be built now (no joint state yet, no grasp object)."""


def expected_frame(frame: str, world_frame: str) -> str:
    """The frame a message in ``frame`` must be in: '' is read as the world frame."""
    return "" if frame == "" else world_frame


def live_key(stamp_key: str, *, temporary: bool) -> str:
    """The demo key of a live demo message whose header stamp gives ``stamp_key``."""
    return ("advice/" if temporary else "topic/") + stamp_key


def drop_reason(kind: str, *, temporary: bool) -> str:
    """The counter a refused live demo of ``kind`` (trajectory, sketch, grasp) goes to."""
    return f"temporary_{kind}" if temporary else kind


@dataclass
class LiveInputs:
    """The latest joint state (model order) and scene of a tuner (one writer: its input group)."""

    q_current: np.ndarray | None = None
    obstacles: tuple[Any, ...] = ()
    grasp_object: Any = None  # the latest scene's grasp object, if it has one

    def start(self, what: str = "sketch") -> np.ndarray:
        """The configuration a sketch (or ``what``) starts at; ``LiveInputError`` before any."""
        if self.q_current is None:
            raise LiveInputError(
                f"no joint_states received yet: a {what} starts at the current configuration"
            )
        return self.q_current

    def grasp(self, object_marker: str) -> tuple[np.ndarray, Any]:
        """Start and grasp object of a grasp demo (the object is the scene's ``object_marker``)."""
        q = self.start("grasp demo")
        if self.grasp_object is None:
            raise LiveInputError(
                f"the scene has no grasp object (a '{object_marker}' marker): "
                "a grasp point needs the object it is on"
            )
        return q, self.grasp_object


class ThetaLatch:
    """Which θ to publish: the best one, once per change."""

    def __init__(self) -> None:
        self.published: np.ndarray | None = None
        self.timing: DurationModel | None = None

    def take(self, best: Any, timing: DurationModel | None = None) -> np.ndarray | None:
        """``best.theta`` if it or the duration model ``timing`` differs from the last taken
        (then it counts as published): the planners must get a refitted timing too."""
        if best is None:
            return None
        unchanged = self.published is not None and np.array_equal(self.published, best.theta)
        if unchanged and timing == self.timing:
            return None
        self.published, self.timing = np.array(best.theta, dtype=float), timing
        return self.published


def best_plan_stamps(now_ns: int, count: int) -> list[tuple[int, int]]:
    """(sec, nanosec) of ``count`` plans published at ``now_ns``: one ns apart, so unique per demo."""
    return [((now_ns + k) // 10**9, (now_ns + k) % 10**9) for k in range(count)]


@dataclass(frozen=True)
class Step:
    """What one :meth:`TuningLoop.step` did.

    Attributes:
        problems: ``(kind, problem)`` of each queued demo that was refused.
        record: the generation it ran, or ``None``.
        best_changed: ``Tuner.best`` changed in that generation.
        ended: the loop has ended (finished, failed or cancelled): publish the final status.
    """

    problems: list[tuple[str, str]] = field(default_factory=list)
    record: GenerationRecord | None = None
    best_changed: bool = False
    ended: bool = False


class TuningLoop:
    """Drives a ``TuningSession`` one step at a time (from a timer of the node's tuning group).

    Args:
        session: the session.
        log, fatal: where info lines and the reason of a failure go.
    """

    def __init__(
        self, session: TuningSession, *, log: Callable[[str], Any], fatal: Callable[[str], Any]
    ) -> None:
        self.session = session
        self._log, self._fatal = log, fatal
        self._busy = threading.Lock()  # held during a step: ``stop`` waits for it
        self.stopping = threading.Event()
        self.generation_running = False

    def step(
        self,
        *,
        advice_weight: float,
        advice_half_life: float,
        report: Callable[[Step], Any],
        advice_unit: str | None = None,
    ) -> Step:
        """Admit, then finish, wait or run one generation (see the module docstring); ``report``
        publishes what the step did before ``stop`` can return."""
        session = self.session
        with self._busy:
            if session.done.is_set() or self.stopping.is_set():
                return Step()
            try:
                admitted = session.admit_queued(
                    advice_weight=advice_weight, advice_half_life=advice_half_life, advice_unit=advice_unit
                )
                problems = [(kind, problem) for kind, problem in admitted if problem]
                if session.generations_done:
                    session.finish()  # θ stays latched while the node lives
                    done = self._end(problems)
                elif not session.enough_demos:
                    done = Step(problems)
                else:
                    self.generation_running = True
                    try:
                        record = session.run_generation()
                    finally:
                        self.generation_running = False
                    done = Step(problems, record, session.best_changed_in(record))
                report(done)
                return done
            except EvaluationCancelled as err:
                # Shutdown during a generation: the half-scored generation is dropped, everything
                # told to CMA-ES before it (and the published θ) stands.
                self._log(f"tuning stopped during generation {session.tuner.generation}: {err}")
                done = self._end([])
            except Exception as err:  # noqa: BLE001 - the loop must never die silently
                session.failure = f"{type(err).__name__}: {err}"
                self._fatal(f"tuning loop stopped: {session.failure}\n{traceback.format_exc()}")
                done = self._end([])
            report(done)
            return done

    def _end(self, problems: list[tuple[str, str]]) -> Step:
        self.session.done.set()
        return Step(problems, ended=not self.stopping.is_set())

    def stop(self, timeout: float) -> bool:
        """No further step (``stopping``); wait up to ``timeout`` s for the running one to end.
        False if it still runs."""
        self.stopping.set()
        if not self._busy.acquire(timeout=timeout):
            return False
        self._busy.release()
        self.session.done.set()
        return True
