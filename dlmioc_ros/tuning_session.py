"""A live tuning session (ROS-free): the rules the tuner node follows, without the ROS wiring.

Demos arrive at any time (``submit``, thread-safe) and are admitted between generations
(``admit_queued``); generations run once ``min_demos`` are in and stop after ``max_generations``;
``finish`` writes the report; ``status_values`` / ``progress_values`` say what is going on.  The
node (``dlmioc_ros.nodes.tuner``) converts messages to demos, calls these and publishes the results.

Across restarts: the tuner checkpoint holds the demos, ``session_memory`` the drop counters and
the inputs already seen (``claim``: a demo topic's history met again is taken in once).  A life-long
session (no ``max_generations``) keeps its results current: every ``report_every`` generations and
at shutdown (``close``) it writes result.yaml, history.csv and the learning curve, which need no
planning (``training.write_current_results``); the full report (sensitivity, held-out table) is
written at ``max_generations`` (``finish``).
"""

from __future__ import annotations

import math
import queue
import threading
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Mapping, cast

from dlmioc_ros.errors import DlmiocError
from dlmioc_ros.learning import Demonstration, Evaluator, GenerationRecord, LearningError
from dlmioc_ros.learning.advice import HalfLifeUnit
from dlmioc_ros.learning.dispatch import DispatchOptions
from dlmioc_ros.learning.outliers import OutlierReport, find_outliers
from dlmioc_ros.learning.plausibility import DISCONTINUITY
from dlmioc_ros.options import OptionError, OptionSpec, check_all
from dlmioc_ros.planning import ParameterSpace, theta_id
from dlmioc_ros.robot import ArmModel
from dlmioc_ros.session_memory import SessionMemory, sidecar_path
from dlmioc_ros.training import (
    TrainingConfig,
    format_table,
    open_tuner,
    outlier_report,
    split_for_session,
    write_current_results,
    write_report,
)

__all__ = ["EVALUATORS", "TUNER_NODE_OPTIONS", "SessionConfig", "SessionConfigError", "TuningSession"]

EVALUATORS = ("remote", "inprocess")

TUNER_NODE_OPTIONS: tuple[OptionSpec, ...] = (
    OptionSpec("bags", [], "bag directories or folders of bags replayed as demos at start", items=str),
    OptionSpec("output_dir", "", "results folder (result.yaml, history.csv, PNGs); empty = no report"),
    OptionSpec(
        "checkpoint",
        "",
        "checkpoint file, resumed from if present; empty = <output_dir>/checkpoint.pkl or none",
    ),
    OptionSpec(
        "max_generations", 0, "stop after this many generations in total; 0 = run for ever", 0, 1_000_000
    ),
    OptionSpec("min_demos", 1, "start the generations once this many demos are in", 1, 100_000),
    OptionSpec(
        "evaluator",
        "remote",
        "remote (planner nodes, in-process fallback) or inprocess",
        choices=EVALUATORS,
        constraints="remote or inprocess",
    ),
    OptionSpec("workers", 1, "processes of the in-process evaluator", 1, 256),
    OptionSpec(
        "job_timeout", DispatchOptions.job_timeout, "s before a remote plan is re-dispatched", 0.1, 3600.0
    ),
    OptionSpec(
        "heartbeat_timeout",
        DispatchOptions.heartbeat_timeout,
        "s without heartbeat or result after which a planner is "
        "gone (the floor: a planner whose messages arrive late gets 4x its longest recent gap)",
        0.1,
        600.0,
    ),
    OptionSpec("planner_wait", 2.0, "s a generation waits for a first planner", 0.0, 600.0),
    OptionSpec("exit_when_done", False, "shut down after max_generations and the report"),
    OptionSpec(
        "world_frame",
        "world",
        "frame of sketches, grasp points, scene markers and best paths ('' is read as this frame)",
    ),
    OptionSpec("status_period", 1.0, "seconds between tuner/status messages", 0.05, 60.0),
    OptionSpec(
        "report_every",
        10,
        "write result.yaml, history.csv and learning_curve.png every this many generations and at "
        "shutdown (the full report at max_generations); 0 = only at the end",
        0,
        1_000_000,
    ),
)
"""The tuner node's own parameters (the session's learning settings are ``training.TRAINING_OPTIONS``)."""


class SessionConfigError(DlmiocError, ValueError):
    """A session setting is out of range or inconsistent."""


@dataclass(frozen=True)
class SessionConfig:
    """The tuner node's parameters, validated (meanings in ``TUNER_NODE_OPTIONS``).

    Attributes:
        training: loss weights, CMA setup, seed, held-out share, advice decay.
        bags: bag directories (or folders of bags) replayed as permanent demos at start.
        output_dir: results folder; None = no report.
        checkpoint: checkpoint file, resumed from when it exists; None = no checkpoints.
        max_generations, min_demos, evaluator, workers, job_timeout, heartbeat_timeout,
        planner_wait, exit_when_done, world_frame, status_period, report_every: as the options say.
    """

    training: TrainingConfig
    bags: tuple[str, ...]
    output_dir: Path | None
    checkpoint: Path | None
    max_generations: int
    min_demos: int
    evaluator: str
    workers: int
    job_timeout: float
    heartbeat_timeout: float
    planner_wait: float
    exit_when_done: bool
    world_frame: str = "world"
    status_period: float = 1.0
    report_every: int = 10

    def __post_init__(self) -> None:
        scalars = {
            s.name: getattr(self, s.name)
            for s in TUNER_NODE_OPTIONS
            if s.name not in ("output_dir", "checkpoint")
        }
        try:
            check_all(TUNER_NODE_OPTIONS, scalars)
        except OptionError as err:
            raise SessionConfigError(f"parameter {err}") from err
        if not self.world_frame.strip():
            raise SessionConfigError("parameter world_frame must not be empty")

    @classmethod
    def from_values(cls, values: Mapping[str, Any], training: TrainingConfig) -> "SessionConfig":
        """From option values by name (``TUNER_NODE_OPTIONS``); empty paths are ``None``; the
        checkpoint defaults to ``<output_dir>/checkpoint.pkl``."""
        output = Path(values["output_dir"]).expanduser() if values["output_dir"] else None
        if values["checkpoint"]:
            checkpoint: Path | None = Path(values["checkpoint"]).expanduser()
        else:
            checkpoint = output / "checkpoint.pkl" if output else None
        plain = {k: v for k, v in values.items() if k not in ("bags", "output_dir", "checkpoint")}
        return cls(
            training=training,
            bags=tuple(values["bags"] or ()),
            output_dir=output,
            checkpoint=checkpoint,
            **plain,
        )


class TuningSession:
    """The tuner, its demos and the rules of a live session.

    Args:
        config: the session settings.
        model, space: the arm and the θ layout.
        evaluator: plans the generations (remote planners or in-process).
        demos: the demos from bags (split into training and held-out ones here).
        log: where info lines go.
        warn: where warnings go (an outlier demo); default ``log``.
    """

    def __init__(
        self,
        config: SessionConfig,
        *,
        model: ArmModel,
        space: ParameterSpace,
        evaluator: Evaluator,
        demos: Mapping[str, Demonstration],
        log: Callable[[str], None],
        warn: Callable[[str], None] | None = None,
    ) -> None:
        self.config = config
        self.evaluator = evaluator
        self.log = log
        self.warn = warn or log
        self.outliers: OutlierReport = find_outliers({})  # under the published θ, after each generation
        self._warned_outliers: set[str] = set()
        resuming = config.checkpoint is not None and config.checkpoint.is_file()
        self.memory = SessionMemory.open(sidecar_path(config.checkpoint), resume=resuming)
        self.train, self.test = split_for_session(config.training, demos)
        taken = self.memory.taken  # a bag demo removed since (an outlier) stays out
        self.tuner = open_tuner(
            config.training,
            model=model,
            space=space,
            evaluator=evaluator,
            demos={k: d for k, d in self.train.items() if k not in taken},
            checkpoint=config.checkpoint,
            log=log,
        )
        self.memory.take(self.tuner.demos)
        self._reported_at: int | None = None  # the generation the results on disk are of
        self._inbox: queue.Queue[tuple[str, str, Demonstration, str]] = queue.Queue()
        self.done = threading.Event()
        self.failure = ""  # why the loop died, if it did

    # ------------------------------------------------------------------ inputs (any thread)
    def claim(self, key: str, digest: str, *, temporary: bool) -> bool:
        """Whether a live demo message (``digest``: of its bytes) is new; False for a permanent
        demo whose key was taken in before (also by an earlier run) or the same message refused
        before: the history of a transient-local topic after a restart, ignored (``repeated_demos``).
        Temporary demos (volatile topics, keys in use are refused at admission) are always new."""
        return temporary or self.memory.claim(key, digest)

    def submit(self, key: str, demo: Demonstration, *, temporary: bool, digest: str = "") -> None:
        """Queue a demo for the next generation (``digest``: remembered if the tuner refuses it)."""
        self._inbox.put(("temporary" if temporary else "permanent", key, demo, digest))

    def drop(self, reason: str, error: object = None, *, key: str = "", digest: str = "") -> bool:
        """Count an input that was dropped (the caller logs why); a demo rejected for a
        discontinuity (``learning.plausibility``, ``error`` says so) also counts as ``discontinuity``.
        With a ``digest`` the input is remembered (``claim``) and counted once across restarts:
        False when it was refused before (not counted again)."""
        if (key or digest) and not self.memory.refuse(key, digest):
            return False
        self.memory.count(reason)
        if error is not None and f"{DISCONTINUITY}:" in str(error):
            self.memory.count(DISCONTINUITY)
        return True

    @property
    def dropped(self) -> dict[str, int]:
        return self.memory.dropped

    def persist(self) -> None:
        """Write the session memory if it changed (the tuner checkpoints itself); a failure is
        warned about and retried at the next call, the tuning goes on."""
        try:
            self.memory.save()
        except OSError as err:
            self.warn(f"could not write the session memory {self.memory.path}: {err}")

    # ------------------------------------------------------------------ the loop (tuning thread)
    def admit_queued(
        self, *, advice_weight: float, advice_half_life: float, advice_unit: str | None = None
    ) -> list[tuple[str, str]]:
        """Add the queued demos to the tuner; returns ``(kind, problem or '')`` per demo, in order.

        Advice (temporary demos) weighs ``advice_weight`` × the permanent demos' total and halves
        every ``advice_half_life`` generations or seconds (``advice_unit``, default the config's).
        A demo whose key is in use, or that the tuner rejects (wrong joints, out of limits, no
        loss term for it), is dropped and counted under its kind; nothing already accepted is lost.
        """
        unit = advice_unit or self.config.training.temporary_half_life_unit
        outcomes: list[tuple[str, str]] = []
        while True:
            try:
                kind, key, demo, digest = self._inbox.get_nowait()
            except queue.Empty:
                self.persist()  # the keys taken in, after the tuner checkpointed their demos
                return outcomes
            try:
                if key in self.tuner.demos:
                    raise LearningError(f"demo {key} is already in use")
                if kind == "temporary":
                    self.tuner.add_temporary_demo(
                        demo,
                        key=key,
                        weight=advice_weight,
                        half_life=advice_half_life,
                        unit=cast(HalfLifeUnit, unit),
                    )
                else:
                    self.tuner.add_demo(demo, key=key)
                    self.memory.take([key])  # saved after the tuner's checkpoint holds the demo
                outcomes.append((kind, ""))
                self.log(f"added {kind} demo {key}; {len(self.tuner.demos)} demos in use")
                if kind == "temporary":
                    advice = self.tuner.temporary_demos[key]
                    self.log(
                        f"advice {key} enters generation {self.tuner.generation}: share {advice_weight:g} of "
                        f"the permanent demos, halving every {advice_half_life:g} {unit}, dropped after "
                        f"{advice.remaining(self.tuner.generation, self.tuner.clock()):.3g} {unit}"
                    )
            except DlmiocError as err:
                self.drop(kind, key=key, digest=digest)
                outcomes.append((kind, f"{key}: {err}"))

    @property
    def generations_done(self) -> bool:
        return bool(self.config.max_generations) and self.tuner.generation >= self.config.max_generations

    @property
    def enough_demos(self) -> bool:
        return len(self.tuner.demos) >= self.config.min_demos

    def run_generation(self) -> GenerationRecord:
        """One generation; logs the advice that faded and the return to the permanent θ."""
        record = self.tuner.run_generation()
        self.judge_outliers()
        for key in record.advice_dropped:
            self.log(f"advice {key} faded and was dropped after generation {record.generation}")
        if record.advice_ended:
            best = self.tuner.best
            loss = math.inf if best is None else best.loss
            self.log(
                f"advice over: θ returns to the pre-advice θ (loss {loss:.5g}, found in generation "
                f"{'-' if best is None else best.generation}); the parked search resumes"
            )
        every = self.config.report_every
        if every and self.tuner.generation % every == 0 and not self.generations_done:  # finish reports
            self.write_results()
        self.persist()
        return record

    def write_results(self) -> dict[str, Path]:
        """The current result.yaml, history.csv and learning curve (no planning); a failure to
        write them is warned about, the tuning goes on."""
        if self.config.output_dir is None or self.tuner.generation == 0:
            return {}
        try:
            paths = write_current_results(
                self.tuner, config=self.config.training, output_dir=self.config.output_dir
            )
        except Exception as err:  # noqa: BLE001 - a full disk must not end a life-long tuner
            self.warn(f"could not write the results of generation {self.tuner.generation}: {err}")
            return {}
        self._reported_at = self.tuner.generation
        self.log(f"results of {self.tuner.generation} generations in {self.config.output_dir}")
        return paths

    def close(self) -> None:
        """At shutdown, once no step runs: the current results (unless those on disk are of this
        generation, e.g. the final report) and the session memory."""
        if self._reported_at != self.tuner.generation:
            self.write_results()
        self.persist()

    def judge_outliers(self) -> OutlierReport:
        """Flag the permanent demos whose loss under the published θ is an outlier
        (``learning.outliers``); warn once per demo; ``outlier_policy`` drop removes them."""
        training = self.config.training
        report = self.outliers = outlier_report(self.tuner, training.outlier_threshold)
        for key in report.flagged:
            if key not in self._warned_outliers:
                self._warned_outliers.add(key)
                action = "removed from the demos" if training.outlier_policy == "drop" else "kept"
                self.warn(f"{report.describe(key)}; outlier_policy {training.outlier_policy}: {action}")
            if training.outlier_policy == "drop" and key in self.tuner.demos:
                self.tuner.remove_demo(key)
                self.drop("outlier")
        return report

    def best_changed_in(self, record: GenerationRecord) -> bool:
        """Whether the published θ changed in this generation (publish it again)."""
        return record.best_changed

    def advice_values(self) -> dict[str, object]:
        """Per active advice demo: share, the published θ's loss and distance (cm) to it, time left."""
        values: dict[str, object] = {}
        for state in self.tuner.advice_status():
            values[f"{state.key}/weight"] = state.weight
            values[f"{state.key}/loss"] = state.loss
            values[f"{state.key}/distance_cm"] = 100.0 * state.distance
            values[f"{state.key}/{state.unit}_left"] = state.remaining
        return values

    def finish(self) -> None:
        """Log the result and write the report (when ``output_dir`` is set)."""
        result = self.tuner.result()
        self.log(
            f"done: {result.generations} generations, {result.evaluations} plans, {result.failed_plans} "
            f"failed, best loss {result.loss:.5g}"
        )
        if result.theta is not None:
            for name, value in zip(result.names, result.theta):
                self.log(f"  θ {name:<32} {value:8.3f}  raw {result.raw_weights[name]:.4g}")
        if self.config.output_dir is not None:
            paths, table = write_report(
                self.tuner,
                config=self.config.training,
                test_demos=self.test,
                evaluator=self.evaluator,
                output_dir=self.config.output_dir,
            )
            if table is not None:
                for line in format_table(table).splitlines():
                    self.log(line)
            for label, path in paths.items():
                self.log(f"{label}: {path}")
            self._reported_at = self.tuner.generation
        self.persist()
        self.log("tuning finished")

    # ------------------------------------------------------------------ reports (any thread)
    def status_values(self) -> dict[str, object]:
        """The key/values of ``tuner/status``: state, generation, demo counts, best loss, drops."""
        demos = len(self.tuner.demos)
        queued = self._inbox.qsize()
        if self.done.is_set():
            state = "failed" if self.failure else "finished"
        elif demos + queued < self.config.min_demos:
            state = "waiting_for_demos"
        else:
            state = "tuning"
        best = self.tuner.best
        return {
            "state": state,
            "generation": self.tuner.generation,
            "demos": demos,
            "min_demos": self.config.min_demos,
            "queued_demos": queued,
            "temporary_demos": len(self.tuner.temporary_demos),
            "best_loss": math.inf if best is None else best.loss,
            "published": "advice" if self.tuner.advice_episode is not None else "validated",
            "published_reason": "" if best is None else best.reason,
            "published_training_loss": math.nan if best is None else best.training,
            "published_validation_loss": math.nan if best is None else best.validation,
            "validation_demos": len(self.tuner.validation_keys),
            "outlier_policy": self.config.training.outlier_policy,
            "outliers": ",".join(self.outliers.flagged),
            **self.timing_values(),
            "repeated_demos": self.memory.repeated,
            **{f"outlier/{k}/z_score": self.outliers.scores[k] for k in self.outliers.flagged},
            **{f"dropped_{k}": v for k, v in sorted(self.dropped.items())},
            **self.advice_values(),
        }

    def timing_values(self) -> dict[str, object]:
        """``timing`` (learned / fixed) and the duration model the plans are timed with."""
        fit = self.tuner.durations
        if fit is None:
            return {"timing": "fixed"}
        return {
            "timing": "learned",
            "duration_intercept_s": fit.intercept,
            "duration_slope_s_per_m": fit.slope,
            "duration_timed_demos": fit.demos,
        }

    def progress_values(self, record: GenerationRecord) -> dict[str, object]:
        """The key/values of ``tuner/progress`` after a generation (evaluator statistics included)."""
        stats = getattr(self.evaluator, "last_batch", {}) or {}
        return {
            "generation": record.generation,
            "best_loss": record.best_loss,
            "median_loss": record.median_loss,
            "best_so_far": record.best_so_far,
            "evaluations": record.evaluations,
            "demos": record.demos,
            "temporary_demos": record.advice,
            "failed_plans": record.failed_plans,
            "sigma": record.sigma,
            "wall_time": record.wall_time,
            **{f"dropped_{k}": v for k, v in self.dropped.items()},
            **{f"remote_{k}": v for k, v in stats.items() if isinstance(v, (int, float, str))},
            **self.advice_values(),
        }

    def progress_line(self, record: GenerationRecord) -> str:
        line = (
            f"generation {record.generation}: best {record.best_loss:.5g}, median {record.median_loss:.5g}, "
            f"best so far {record.best_so_far:.5g}, {record.evaluations} plans, {record.demos} demos "
            f"({record.advice} temporary), {record.failed_plans} failed, {record.wall_time:.2f} s"
        )
        best = self.tuner.best
        if record.best_changed and best is not None:
            line += f"; θ {theta_id(best.theta)} published: {best.reason}"
        for state in self.tuner.advice_status():
            line += (
                f"; advice {state.key}: share {state.weight:.3g}, loss {state.loss:.4g}, "
                f"{100.0 * state.distance:.2f} cm from the published plan, "
                f"{state.remaining:.3g} {state.unit} left"
            )
        return line
