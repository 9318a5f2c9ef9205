"""The tuner: Direct Loss Minimization IOC as policy search with CMA-ES (ask/tell over pycma).

Paper IV: search domain [0, 10] per dimension (configurable), x0 uniform in the domain, σ0 = a fifth
of the domain's range, identity initial covariance, otherwise Hansen's defaults; the cost is
evaluated on |θ| (``ParameterSpace.decode``).  Optional IPOP / BIPOP restarts.

One generation = (population + 1) × demos plans, handed as one batch to an ``Evaluator``: the
candidates, warm-started from cold-started plans of the previous CMA mean for the same demo, and
the current CMA mean, cold-started (see ``TunerOptions.warm_start``).  Demos can be added and
removed between generations (life-long learning); temporary loss terms and temporary demos decay
away (advice); the tuner keeps going.  After every ask and every tell, and after every change of the
demos or loss terms, the whole state is checkpointed atomically, so a killed tuner loses at most the
generation in flight and a resumed run continues bit-identically.

``Tuner.best_plans`` keeps, per demo, the plan (trajectory, dt) of ``Tuner.best`` from the generation
it was found in; it comes from the plan results themselves, so it is there with any evaluator.

Randomness: the tuner draws x0 and restart settings from the ``np.random.Generator`` it is given,
and CMA samples from a child Generator seeded from it and installed as pycma's ``randn`` option.
pycma's own ``seed`` option is left unused on purpose: it seeds the *global* ``np.random`` state,
which is neither ours to touch nor part of ``es.pickle_dumps()`` (so a resume would diverge).
"""

from __future__ import annotations

import math
import pickle
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Literal, Mapping, Sequence, cast

import cma
import numpy as np

from dlmioc_ros.learning.advice import (
    AdviceCandidate,
    AdviceEpisode,
    AdviceState,
    HalfLifeUnit,
    TemporaryDemo,
    advice_states,
    shares_at,
)
from dlmioc_ros.learning.checkpoint import load_checkpoint, save_checkpoint
from dlmioc_ros.learning.demos import (
    DEFAULT_LIMIT_TOLERANCE,
    DEMO_TYPES,
    DemoReference,
    Demonstration,
)
from dlmioc_ros.learning.errors import LearningError
from dlmioc_ros.learning.evaluators import Evaluator, PlanJob, PlanResultLike
from dlmioc_ros.learning.losses import (
    DEFAULT_DROP_FRACTION,
    DEFAULT_HALF_LIFE,
    CompositeLoss,
    LossReport,
    LossTerm,
    PlanFeatures,
    PlanLoss,
    plan_distance,
)
from dlmioc_ros.learning.timing import DurationModel, fit_demo_durations, timed_context
from dlmioc_ros.planning import ParameterSpace, WarmStart
from dlmioc_ros.robot import ArmModel

__all__ = [
    "BestPolicy",
    "GenerationRecord",
    "ReferenceCache",
    "Tuner",
    "TunerOptions",
    "TunerResult",
    "evaluate_policies",
]

# Options the tuner sets itself: seeding/sampling (see the module docstring) and silence.
_RESERVED_CMA_OPTIONS = frozenset(
    {"seed", "randn", "verbose", "verb_log", "verb_disp", "signals_filename", "popsize"}
)


class _GeneratorNormal:
    """pycma's ``randn(lam, N)`` drawn from our Generator; pickled with the CMA state."""

    def __init__(self, rng: np.random.Generator) -> None:
        self.rng = rng

    def __call__(self, *shape: int) -> np.ndarray:
        return self.rng.standard_normal(shape)


@dataclass(frozen=True, kw_only=True)
class TunerOptions:
    """CMA-ES setup of the tuner.

    Attributes:
        domain: (low, high) of every search dimension; x0 ~ U(domain), σ0 = (high − low) / 5.
        population_size: λ; ``None`` = Hansen's default 4 + ⌊3 ln d⌋.
        restarts: ``"none"``, ``"ipop"`` (double λ each restart) or ``"bipop"`` (Hansen 2009:
            alternate doubled-λ runs with small-λ, small-σ runs by spent budget).
        max_restarts: restarts allowed after the first run.
        warm_start: how plans are initialized.  ``"anchored"`` (default): from a *cold-started*
            plan of the previous generation's CMA mean — the centre the population is drawn
            around — for the same demo; the mean is planned cold in the same batch as the
            candidates (one extra plan per demo and generation), and the best θ is the mean with
            the lowest cold-start loss.  ``"chained"``: from the previous generation's best
            candidate's own plan; the best θ is the best candidate.  ``"none"``: every plan starts
            from q_start.  The planner is non-convex, so a warm-started plan can converge to another
            local optimum than a cold-started one: chained warm starts let that drift from
            generation to generation (the tuner then fits plans a cold-started planner never
            produces on a new context); anchored ones cannot drift.  Judging the mean rather than
            the luckiest candidate also keeps directions the demos do not determine at the centre of
            what CMA explored instead of at a random extreme.
        limit_tolerance: how far (rad) demos may exceed the joint limits before being rejected.
        cma_options: extra pycma options (e.g. ``tolfun``); seeding, verbosity and ``popsize`` are
            the tuner's and cannot be overridden here.
        advice_sigma: step size of the CMA run an advice episode starts at the published θ, as a
            multiple of σ0 (> 0; see ``dlmioc_ros.learning.advice``).
        advice_max_regression: while advice is active, the published θ's permanent loss stays
            within this factor of the episode's best permanent loss (>= 1).
        validation_share: share of the permanent demos kept out of the CMA objective to validate
            the published θ (every ⌈1/share⌉-th demo by arrival; 0 = no validation).
        validation_min_demos: validation starts once this many permanent demos are in (>= 2).
        validation_margin: a policy replaces the published one only if its validation loss is
            below ``(1 − margin) ×`` the published one's (in [0, 1)).
        prior_weight: weight of a weak prior toward the registry's default θ,
            ``prior_weight × mean_i ((|θ_i| − default_i) / (high − low))²``, added to the training
            loss CMA minimizes and the best θ is chosen by (>= 0; 0 = none).  It settles entries
            the demos do not determine (and the free overall scale) instead of leaving them wherever
            the training noise pulls them.
        timing: ``"learned"`` (default): plans take the duration a ``timing.DurationModel``
            fitted to the timed permanent demos predicts for their context (refitted when the
            permanent demos change; none timed: the planner's fixed duration); ``"fixed"``: the
            planner's own duration for every context.
    """

    domain: tuple[float, float] = (0.0, 10.0)
    population_size: int | None = None
    restarts: Literal["none", "ipop", "bipop"] = "none"
    max_restarts: int = 9
    warm_start: Literal["anchored", "chained", "none"] = "anchored"
    limit_tolerance: float = DEFAULT_LIMIT_TOLERANCE
    cma_options: Mapping[str, Any] = field(default_factory=dict)
    advice_sigma: float = 1.0
    advice_max_regression: float = 3.0
    validation_share: float = 0.25
    validation_min_demos: int = 16
    validation_margin: float = 0.01
    prior_weight: float = 0.0
    timing: Literal["learned", "fixed"] = "learned"

    def __post_init__(self) -> None:
        low, high = (float(v) for v in self.domain)
        if not (math.isfinite(low) and math.isfinite(high) and low < high):
            raise LearningError(
                f"TunerOptions.domain must be finite (low, high) with low < high, got {self.domain!r}"
            )
        object.__setattr__(self, "domain", (low, high))
        if self.population_size is not None and not (
            isinstance(self.population_size, int) and self.population_size >= 2
        ):
            raise LearningError(
                f"TunerOptions.population_size must be an int >= 2, got {self.population_size!r}"
            )
        if self.restarts not in ("none", "ipop", "bipop"):
            raise LearningError(
                f"TunerOptions.restarts must be 'none', 'ipop' or 'bipop', got {self.restarts!r}"
            )
        if not (isinstance(self.max_restarts, int) and self.max_restarts >= 0):
            raise LearningError(f"TunerOptions.max_restarts must be an int >= 0, got {self.max_restarts!r}")
        if self.warm_start not in ("anchored", "chained", "none"):
            raise LearningError(
                f"TunerOptions.warm_start must be 'anchored', 'chained' or 'none', got {self.warm_start!r}"
            )
        if not (math.isfinite(self.limit_tolerance) and self.limit_tolerance >= 0):
            raise LearningError(
                f"TunerOptions.limit_tolerance must be >= 0 rad, got {self.limit_tolerance!r}"
            )
        if not (math.isfinite(self.advice_sigma) and self.advice_sigma > 0):
            raise LearningError(
                f"TunerOptions.advice_sigma must be finite and > 0, got {self.advice_sigma!r}"
            )
        if not (math.isfinite(self.advice_max_regression) and self.advice_max_regression >= 1):
            raise LearningError(
                "TunerOptions.advice_max_regression must be finite and >= 1, "
                f"got {self.advice_max_regression!r}"
            )
        if not (0.0 <= self.validation_share <= 0.5):
            raise LearningError(
                f"TunerOptions.validation_share must be in [0, 0.5], got {self.validation_share!r}"
            )
        if not (isinstance(self.validation_min_demos, int) and self.validation_min_demos >= 2):
            raise LearningError(
                f"TunerOptions.validation_min_demos must be an int >= 2, got {self.validation_min_demos!r}"
            )
        if not (0.0 <= self.validation_margin < 1.0):
            raise LearningError(
                f"TunerOptions.validation_margin must be in [0, 1), got {self.validation_margin!r}"
            )
        if not (math.isfinite(self.prior_weight) and self.prior_weight >= 0):
            raise LearningError(
                f"TunerOptions.prior_weight must be finite and >= 0, got {self.prior_weight!r}"
            )
        if self.timing not in ("learned", "fixed"):
            raise LearningError(f"TunerOptions.timing must be 'learned' or 'fixed', got {self.timing!r}")
        reserved = sorted(_RESERVED_CMA_OPTIONS.intersection(self.cma_options))
        if reserved:
            raise LearningError(f"TunerOptions.cma_options must not set {reserved}; the tuner sets them")
        object.__setattr__(self, "cma_options", dict(self.cma_options))

    @property
    def sigma0(self) -> float:
        return (self.domain[1] - self.domain[0]) / 5.0


@dataclass(frozen=True)
class BestPolicy:
    """A policy planned cold on every permanent demo, with its losses (the published one: ``Tuner.best``).

    Published, without advice: the *validated* policy — the first of the objective's epoch (the
    previously published θ, re-scored), replaced only by a policy whose validation loss beats it
    by ``TunerOptions.validation_margin``; with too few demos for a validation set, the policy with
    the lowest training loss.  While advice is active: the episode's candidate with the lowest
    combined loss at the current advice weights whose permanent loss stays within
    ``TunerOptions.advice_max_regression`` of the episode's best (``dlmioc_ros.learning.advice``).

    Attributes:
        theta: (d,) |θ| (the cost uses |θ|).
        loss: its permanent loss: the mean over all permanent demos, training and validation.
        generation: generation it was planned in.
        terms: mean contribution of each term over the demos.
        per_demo: its permanent plan loss on each demo, by demo key.
        training: mean over the training demos (what CMA minimizes; = ``loss`` without validation).
        validation: mean over the validation demos (NaN without validation demos).
        reason: why it is the published policy.
    """

    theta: np.ndarray
    loss: float
    generation: int
    terms: Mapping[str, float]
    per_demo: Mapping[str, float] = field(default_factory=dict)
    training: float = math.nan
    validation: float = math.nan
    reason: str = ""


@dataclass(frozen=True)
class GenerationRecord:
    """One row of the tuner's history.

    Attributes:
        generation: 0-based generation counter over all restarts.
        restart: index of the CMA run (0 = first).
        population: candidates in this generation.
        demos: demonstrations the generation was evaluated on.
        epoch: objective epoch; it increments when demos or permanent loss terms change.
        best_loss: lowest loss handed to CMA (incl. temporary terms).
        median_loss: median of those losses.
        best_permanent: permanent loss of that best candidate.
        mean_loss: permanent loss of the CMA mean the generation was sampled around, planned cold
            in the same batch (``warm_start="anchored"``; NaN otherwise).
        best_so_far: permanent loss of ``Tuner.best`` after this generation.
        best_theta: (d,) |θ| of ``Tuner.best`` after this generation.
        advice: temporary terms and demos active in this generation.
        best_changed: the published policy (``Tuner.best``) changed in this generation.
        advice_losses: the published policy's own loss on each active advice demo, by key.
        advice_dropped: advice demos dropped after this generation (their weight had faded).
        advice_ended: the last advice faded after this generation; the parked CMA run resumed and
            the published policy is the validated one again.
        mean_validation: validation loss of the CMA mean (NaN without validation demos or anchor).
        best_validation: validation loss of the published policy after this generation.
        evaluations: plans computed so far (cumulative, anchor plans included).
        failed_plans: failed plans in this generation (anchor plans included).
        sigma: CMA step size after the update.
        wall_time: seconds this generation took.
        elapsed: tuner seconds so far (cumulative, across resumes).
        terms: mean contribution of each term for the generation's best candidate.
    """

    generation: int
    restart: int
    population: int
    demos: int
    epoch: int
    best_loss: float
    median_loss: float
    best_permanent: float
    mean_loss: float
    best_so_far: float
    best_theta: np.ndarray
    evaluations: int
    failed_plans: int
    sigma: float
    wall_time: float
    elapsed: float
    terms: Mapping[str, float]
    advice: int = 0
    best_changed: bool = False
    advice_losses: Mapping[str, float] = field(default_factory=dict)
    advice_dropped: tuple[str, ...] = ()
    advice_ended: bool = False
    mean_validation: float = math.nan
    best_validation: float = math.nan


@dataclass(frozen=True)
class TunerResult:
    """Outcome of ``Tuner.run``.

    Attributes:
        theta: (d,) best |θ|, ``names`` order; ``None`` before any generation.
        mean: (d,) |θ| of the current CMA mean (pycma's "favourite" solution).  In directions the
            demos do not determine, the best θ is a lucky draw while the mean sits where CMA
            explored most; in the recovery benchmark the mean generalized as well or better.
        names: parameter names of θ.
        raw_weights: raw weight of each exposed parameter (|θ| × factor).
        loss: permanent loss of the best θ on the demos of its epoch.
        generations: generations run in total.
        evaluations: plans computed in total.
        failed_plans: failed plans in total.
        elapsed: tuner wall time in seconds.
        stop: why ``run`` returned (reason → value).
        history: one record per generation.
        terms: the best θ's mean contribution of each loss term (they sum to ``loss`` when no
            advice is active).
        per_demo: the best θ's permanent plan loss on each demo, by demo key.
        training_loss, validation_loss: its mean loss on the training and the validation demos.
        validation_demos: the demo keys the validation gate judged on (empty: no gate).
        reason: why θ is the published one.
        durations: the duration model the plans were made with (``None``: the planner's fixed one).
    """

    theta: np.ndarray | None
    mean: np.ndarray
    names: tuple[str, ...]
    raw_weights: Mapping[str, float]
    loss: float
    generations: int
    evaluations: int
    failed_plans: int
    elapsed: float
    stop: Mapping[str, Any]
    history: tuple[GenerationRecord, ...]
    terms: Mapping[str, float] = field(default_factory=dict)
    per_demo: Mapping[str, float] = field(default_factory=dict)
    training_loss: float = math.nan
    validation_loss: float = math.nan
    validation_demos: tuple[str, ...] = ()
    reason: str = ""
    durations: DurationModel | None = None


class ReferenceCache:
    """``DemoReference``s by (demo key, rows), built once per demo and horizon."""

    def __init__(self, model: ArmModel) -> None:
        self.model = model
        self._cache: dict[tuple[str, int], tuple[Demonstration, DemoReference]] = {}

    def get(self, key: str, demo: Demonstration, rows: int) -> DemoReference:
        hit = self._cache.get((key, rows))
        if hit is None or hit[0] is not demo:
            hit = (demo, demo.reference(self.model, rows))
            self._cache[(key, rows)] = hit
        return hit[1]

    def drop(self, key: str) -> None:
        for cached in [k for k in self._cache if k[0] == key]:
            del self._cache[cached]


def evaluate_policies(
    thetas: Sequence[np.ndarray],
    demos: Mapping[str, Demonstration],
    *,
    space: ParameterSpace,
    loss: CompositeLoss,
    model: ArmModel,
    evaluator: Evaluator,
    warm_starts: Mapping[str, WarmStart] | None = None,
    cold: Sequence[bool] | None = None,
    demo_weights: Mapping[str, float] | None = None,
    generation: int = 0,
    references: ReferenceCache | None = None,
    subsets: Sequence[Sequence[str] | None] | None = None,
    durations: DurationModel | None = None,
) -> tuple[list[LossReport], list[list[PlanResultLike]]]:
    """Plan every θ on every demo's context in one batch and score the plans.

    Args:
        warm_starts: per demo key, the warm start of every θ's plan for that demo.
        cold: per θ, True to plan it without warm start.
        demo_weights: weights of temporary demos (``LossReport.combine``).
        subsets: per θ, the demo keys to plan it on (in ``demos`` order); ``None`` = all.
        durations: the duration model every context is planned with (``None``: the planner's).

    Returns one ``LossReport`` per θ and the plan results as ``results[i][j]`` for θ i and the
    j-th demo of its subset (of ``demos`` without subsets).
    """
    if not demos:
        raise LearningError("cannot evaluate policies without demonstrations")
    warm_starts = warm_starts or {}
    cold = list(cold) if cold is not None else [False] * len(thetas)
    if len(cold) != len(thetas):
        raise LearningError(f"cold has {len(cold)} entries for {len(thetas)} policies")
    chosen = list(subsets) if subsets is not None else [None] * len(thetas)
    if len(chosen) != len(thetas):
        raise LearningError(f"subsets has {len(chosen)} entries for {len(thetas)} policies")
    references = references or ReferenceCache(model)
    rows = int(evaluator.horizon) + 1
    keys_of = []
    for subset in chosen:
        wanted = set(demos) if subset is None else set(subset)
        keys = [k for k in demos if k in wanted]
        if not keys or (subset is not None and len(keys) != len(set(subset))):
            raise LearningError(f"a policy's demo subset {subset} is empty or not within {list(demos)}")
        keys_of.append(keys)
    contexts = {k: timed_context(d.context, model, durations) for k, d in demos.items()}
    jobs, job_keys = [], []
    for i, theta in enumerate(thetas):
        theta = np.asarray(theta, dtype=float)
        weights = space.decode(theta)
        for key in keys_of[i]:
            jobs.append(
                PlanJob(key, i, contexts[key], theta, weights, None if cold[i] else warm_starts.get(key))
            )
            job_keys.append(key)
    scores: list[PlanLoss | None] = [None] * len(jobs)

    def score(j: int, res: PlanResultLike) -> None:
        # Called as each plan arrives: scoring overlaps with the plans still being computed.
        key = job_keys[j]
        scores[j] = loss.evaluate(
            references.get(key, demos[key], rows),
            model=model,
            trajectory=res.trajectory,
            dt=res.dt,
            success=res.success,
            generation=generation,
        )

    results = evaluator.evaluate(jobs, on_result=score)
    if len(results) != len(jobs):
        raise LearningError(f"the evaluator returned {len(results)} results for {len(jobs)} jobs")
    for j, res in enumerate(results):
        if scores[j] is None:  # an evaluator that does not stream
            score(j, res)
    reports: list[LossReport] = []
    grid: list[list[PlanResultLike]] = []
    start = 0
    for i in range(len(thetas)):
        stop = start + len(keys_of[i])
        # Every job has been scored above: no entry of ``scores`` is None any more.
        per_demo = cast(dict[str, PlanLoss], dict(zip(keys_of[i], scores[start:stop])))
        weights_i = None if demo_weights is None else {k: w for k, w in demo_weights.items() if k in per_demo}
        reports.append(LossReport.combine(per_demo, weights_i))
        grid.append(list(results[start:stop]))
        start = stop
    return reports, grid


def _successful_plans(
    keys: Sequence[str], demos: Mapping[str, Demonstration], results: Sequence[PlanResultLike]
) -> dict[str, tuple[np.ndarray, float]]:
    """(trajectory, dt) for the demo ``keys`` of the successful ``results`` (in ``demos`` order),
    copied: a failed plan may violate constraints and is nothing to show or execute."""
    wanted = set(keys)
    plans = {}
    for key, res in zip(demos, results):
        if key in wanted and res.success and res.trajectory is not None:
            plans[key] = (np.array(res.trajectory, dtype=float), float(res.dt))
    return plans


class Tuner:
    """Ask/tell CMA-ES over θ with a demo set, a composite loss and a pluggable evaluator.

    Args:
        space: the θ being searched (names, factors, |θ| decoding).
        loss: composite loss; its terms must be picklable for checkpoints.
        evaluator: computes plan batches (serial, process pool, remote).
        model: the arm (demo validation, loss kinematics); the same the planner uses.
        rng: the only source of randomness (x0, restarts, CMA sampling).
        options: CMA setup.
        demos: initial demonstrations (a mapping key → demo, or a sequence: keys are generated).
        checkpoint: file the state is written to after every ask and tell and every demo or term
            change (``None``: no checkpoints).
        clock: seconds (wall clock) for advice half-lives counted in seconds.

    Attributes (read them, change them through the methods):
        demos, temporary_demos, warm_starts, loss, best, history, generation, epoch: the state.
        permanent_best: the policy with the lowest training loss (what CMA minimizes).
        validated: the policy the validation gate lets through (``best`` equals it except during
            an advice episode; without validation demos it is ``permanent_best``).
        advice_episode: the episode while advice is active, else ``None``.
        best_plans: per demo key, ``(trajectory (T + 1, n), dt)`` of the successful plan of
            ``best`` in the generation it was found in; a demo whose plan failed there, or added
            since, has none.  Empty while ``best`` is ``None``.
    """

    def __init__(
        self,
        space: ParameterSpace,
        loss: CompositeLoss,
        evaluator: Evaluator,
        *,
        model: ArmModel,
        rng: np.random.Generator,
        options: TunerOptions | None = None,
        demos: Mapping[str, Demonstration] | Sequence[Demonstration] = (),
        checkpoint: str | Path | None = None,
        clock: Callable[[], float] = time.time,
    ) -> None:
        if not isinstance(rng, np.random.Generator):
            raise LearningError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
        if not isinstance(loss, CompositeLoss):
            raise LearningError(f"loss must be a CompositeLoss, got {type(loss).__name__}")
        self._bind(model, evaluator, checkpoint, clock)
        self.space = space
        self.loss = loss
        self.rng = rng
        self.options = options or TunerOptions()
        self.demos: dict[str, Demonstration] = {}
        self.temporary_demos: dict[str, TemporaryDemo] = {}
        self.warm_starts: dict[str, WarmStart] = {}
        self.durations: DurationModel | None = None
        self.pending: list[np.ndarray] | None = None
        self.generation = 0
        self.evaluations = 0
        self.failed_plans = 0
        self.elapsed = 0.0
        self.epoch = 0
        self.best: BestPolicy | None = None
        self.best_plans: dict[str, tuple[np.ndarray, float]] = {}
        self.permanent_best: BestPolicy | None = None
        self.permanent_plans: dict[str, tuple[np.ndarray, float]] = {}
        self.validated: BestPolicy | None = None
        self.validated_plans: dict[str, tuple[np.ndarray, float]] = {}
        self.validated_since = 0  # generation the validated θ last changed in
        self._rescore: np.ndarray | None = None  # the published θ, to re-score after a demo change
        self._arrival: dict[str, int] = {}  # permanent demo key → arrival index (validation split)
        self._arrivals = 0
        self.advice_episode: AdviceEpisode | None = None
        self.published: AdviceCandidate | None = None  # the episode's published candidate
        self.history: list[GenerationRecord] = []
        self._next_id = 0
        self._restart = 0
        self._popsize0 = 0
        self._large_popsize = 0
        self._budget = {"large": 0, "small": 0}
        self._regime = "large"
        self._start_cma(self.options.population_size, self.options.sigma0)
        self._popsize0 = self._large_popsize = int(self.es.popsize)
        items = demos.items() if isinstance(demos, Mapping) else ((None, d) for d in demos)
        for key, demo in items:
            self._add_demo(demo, key)
        self.save_checkpoint()  # once for all initial demos

    def _bind(
        self,
        model: ArmModel,
        evaluator: Evaluator,
        checkpoint: str | Path | None,
        clock: Callable[[], float] = time.time,
    ) -> None:
        self.model = model
        self.clock = clock
        self.evaluator = evaluator
        self.checkpoint_path = Path(checkpoint) if checkpoint is not None else None
        self._references = ReferenceCache(model)

    # ------------------------------------------------------------------ CMA runs
    def _start_cma(self, popsize: int | None, sigma0: float, x0: np.ndarray | None = None) -> None:
        low, high = self.options.domain
        if x0 is None:
            x0 = self.rng.uniform(low, high, self.space.dim)
        seed = int(self.rng.integers(2**63 - 1))  # derived from our Generator, see module docstring
        opts: dict[str, Any] = {
            "randn": _GeneratorNormal(np.random.default_rng(seed)),
            "seed": np.nan,  # pycma: "do nothing" with the global np.random state
            "verbose": -9,
            "verb_log": 0,
            "verb_disp": 0,
            "signals_filename": "",  # never read cma_signals.in from the working directory
        }
        if popsize is not None:
            opts["popsize"] = int(popsize)
        opts.update(self.options.cma_options)
        self.es = cma.CMAEvolutionStrategy(x0, sigma0, opts)

    def can_restart(self) -> bool:
        return self.options.restarts != "none" and self._restart < self.options.max_restarts

    def _restart_cma(self) -> None:
        self._restart += 1
        sigma0 = self.options.sigma0
        if self.options.restarts == "ipop" or self._budget["small"] >= self._budget["large"]:
            self._large_popsize *= 2
            self._regime = "large"
            self._start_cma(self._large_popsize, sigma0)
            return
        u = float(self.rng.uniform())
        popsize = max(2, int(self._popsize0 * (0.5 * self._large_popsize / self._popsize0) ** (u * u)))
        self._regime = "small"
        self._start_cma(popsize, sigma0 * 10.0 ** (-2.0 * u))

    def restart(self) -> None:
        """Start a new CMA run now (e.g. after new demos changed the objective a lot)."""
        self.pending = None
        self._restart_cma()
        self.save_checkpoint()

    def stop(self) -> dict[str, Any]:
        """CMA's termination reasons of the current run (empty while it is running)."""
        return dict(self.es.stop())

    # ------------------------------------------------------------------ demos and terms
    # Every public change below is checkpointed at once: a demo that arrived while the tuner waits
    # for more (or between generations) must survive a kill.
    def add_demo(self, demo: Demonstration, *, key: str | None = None) -> str:
        """Validate a demo against the model, add it and return its key."""
        key = self._add_demo(demo, key)
        self.save_checkpoint()
        return key

    def _add_demo(self, demo: Demonstration, key: str | None) -> str:
        key = self._insert_demo(demo, key)
        self._arrival[key] = self._arrivals
        self._arrivals += 1
        self._objective_changed()
        return key

    @property
    def validation_keys(self) -> tuple[str, ...]:
        """The permanent demos the validation gate judges on (none below ``validation_min_demos``)."""
        share = self.options.validation_share
        permanent = [k for k in self.demos if k not in self.temporary_demos]
        if share <= 0.0 or len(permanent) < self.options.validation_min_demos:
            return ()
        period = max(2, round(1.0 / share))
        return tuple(k for k in permanent if self._arrival.get(k, 0) % period == period - 1)

    @property
    def training_keys(self) -> tuple[str, ...]:
        validation = set(self.validation_keys)
        return tuple(k for k in self.demos if k not in self.temporary_demos and k not in validation)

    def add_temporary_demo(
        self,
        demo: Demonstration,
        *,
        key: str | None = None,
        weight: float = 1.0,
        half_life: float = DEFAULT_HALF_LIFE,
        drop_fraction: float = DEFAULT_DROP_FRACTION,
        unit: HalfLifeUnit = "generations",
    ) -> str:
        """Advice by example: a demo weighing ``weight`` × the permanent demos' total now (1 = as
        much as all of them), halving every ``half_life`` generations or seconds (``unit``),
        removed once below ``drop_fraction × weight``.  It is not part of the permanent loss; it
        enters at the next generation, which starts an advice episode (``learning.advice``)."""
        temporary = TemporaryDemo(
            weight, half_life, self.generation, drop_fraction, unit=unit, start_time=float(self.clock())
        )
        key = self._insert_demo(demo, key)
        self.temporary_demos[key] = temporary
        self._begin_advice()
        self.save_checkpoint()
        return key

    def _insert_demo(self, demo: Demonstration, key: str | None) -> str:
        if not isinstance(demo, DEMO_TYPES):
            raise LearningError(f"not a demonstration: {type(demo).__name__}")
        conformed = demo.conform(self.model, limit_tolerance=self.options.limit_tolerance)
        if key is None:
            while f"demo{self._next_id:03d}" in self.demos:
                self._next_id += 1
            key = f"demo{self._next_id:03d}"
            self._next_id += 1
        if key in self.demos:
            raise LearningError(f"a demo with key {key!r} exists already")
        reference = self._references.get(key, conformed, int(self.evaluator.horizon) + 1)
        if not self.loss.applicable(reference):
            self._references.drop(key)
            raise LearningError(
                f"no permanent term of the loss {list(self.loss.names)} applies to a {type(demo).__name__}"
            )
        self.demos[key] = conformed
        return key

    def remove_demo(self, key: str) -> Demonstration:
        demo = self._remove_demo(key)
        self.save_checkpoint()
        return demo

    def _remove_demo(self, key: str) -> Demonstration:
        if key not in self.demos:
            raise LearningError(f"no demo with key {key!r}; demos are {list(self.demos)}")
        self._references.drop(key)
        self.warm_starts.pop(key, None)
        self.best_plans.pop(key, None)
        self._arrival.pop(key, None)
        demo = self.demos.pop(key)
        if self.temporary_demos.pop(key, None) is None:  # advice is not part of the permanent loss
            self._objective_changed()
        return demo

    def add_term(self, term: LossTerm, weight: float = 1.0, *, label: str | None = None) -> None:
        """Add a permanent loss term (changes the objective: starts a new epoch)."""
        self.loss = self.loss.with_term(term, weight, label=label)
        self._objective_changed()
        self.save_checkpoint()

    def add_temporary_term(
        self,
        term: LossTerm,
        weight: float,
        *,
        half_life: float = DEFAULT_HALF_LIFE,
        drop_fraction: float = DEFAULT_DROP_FRACTION,
        label: str | None = None,
    ) -> None:
        """Advice: a term whose weight halves every ``half_life`` generations and is then dropped."""
        self.loss = self.loss.with_term(
            term,
            weight,
            half_life=half_life,
            generation=self.generation,
            drop_fraction=drop_fraction,
            label=label,
        )
        self._begin_advice()
        self.save_checkpoint()

    def remove_term(self, name: str) -> None:
        temporary = next((t.temporary for t in self.loss.terms if t.name == name), False)
        self.loss = self.loss.without(name)
        if not temporary:
            self._objective_changed()
        self.save_checkpoint()

    def _objective_changed(self) -> None:
        # Losses of different objectives are not comparable: the best θ restarts with the epoch.
        # The robot keeps the published θ meanwhile: it is re-scored in the next generation and a
        # new θ must beat it there.
        # Under advice that is the pre-advice θ, the one the robot returns to after the fade.
        base = self.validated if self.advice_episode is not None and self.validated is not None else self.best
        if base is not None:
            self._rescore = base.theta
        self.epoch += 1
        self.durations = self._fit_durations()
        self.best = None
        self.validated = None
        self.validated_plans = {}
        self.best_plans = {}
        self.permanent_best = None
        self.permanent_plans = {}
        self.published = None
        if self.advice_episode is not None:
            self.advice_episode.forget_epochs_before(self.epoch)

    def _fit_durations(self) -> DurationModel | None:
        """The duration model of the timed permanent demos (``TunerOptions.timing``).  Advice
        does not take part: permanent losses must stay comparable while it comes and goes."""
        if getattr(self.options, "timing", "learned") != "learned":
            return None
        return fit_demo_durations(
            self.model, (d for k, d in self.demos.items() if k not in self.temporary_demos)
        )

    # ------------------------------------------------------------------ advice episodes
    @property
    def advice_active(self) -> bool:
        return bool(self.temporary_demos) or any(t.temporary for t in self.loss.terms)

    def advice_shares(self, generation: int | None = None) -> dict[str, float]:
        """Current share of each active advice demo (of the permanent demos' total)."""
        return shares_at(
            self.temporary_demos, self.generation if generation is None else generation, self.clock()
        )

    def advice_status(self) -> list[AdviceState]:
        """Per active advice demo: its share now, the published θ's loss and distance to it, time left."""
        return advice_states(
            self.temporary_demos, self.published, generation=self.generation, now=self.clock()
        )

    def _begin_advice(self) -> None:
        """Park the CMA run (first advice only) and search afresh from the published θ.

        The parked run resumes when the advice is gone; a new run started at the published θ
        with a re-inflated step lets the search move toward the advice at once instead of at
        the pace of a run that had already converged.  Further advice restarts it again.
        """
        if self.advice_episode is None:
            self.advice_episode = AdviceEpisode(
                start_generation=self.generation,
                parked_es=self.es.pickle_dumps(),
                parked_pending=self.pending,
                max_regression=self.options.advice_max_regression,
            )
            before = self.validated or self.permanent_best
            if before is not None:  # the pre-advice θ: the floor of the regression limit
                self.advice_episode.add(
                    AdviceCandidate(
                        before.theta,
                        before.generation,
                        self.epoch,
                        before.loss,
                        dict(before.per_demo),
                        dict(before.terms),
                        plans=dict(self.best_plans),
                    )
                )
        start = self.best.theta if self.best is not None else np.abs(np.asarray(self.es.mean, dtype=float))
        self.pending = None
        self._start_cma(int(self.es.popsize), self.options.advice_sigma * self.options.sigma0, start.copy())

    def _end_advice(self) -> None:
        """Resume the parked CMA run; publish the pre-advice θ (``_consider`` kept it)."""
        episode = self.advice_episode
        assert episode is not None  # the caller checks
        self.es = pickle.loads(episode.parked_es)
        self.pending = episode.parked_pending
        self.advice_episode = None
        self.published = None
        self.best = self.validated  # the gate applies again
        self.best_plans = dict(self.validated_plans)

    # ------------------------------------------------------------------ ask / tell
    def ask(self) -> list[np.ndarray]:
        """The current generation's candidates (the same ones again until they are told)."""
        if self.pending is None:
            if self.es.stop() and self.can_restart():
                self._restart_cma()
            self.pending = [np.array(x, dtype=float) for x in self.es.ask()]
            self.save_checkpoint()
        return [x.copy() for x in self.pending]

    def _check_told(self, candidates: Sequence[np.ndarray], losses: Sequence[float]) -> list[float]:
        if self.pending is None:
            raise LearningError("tell() without a pending ask()")
        if len(candidates) != len(self.pending) or not all(
            np.array_equal(np.asarray(c, dtype=float), p) for c, p in zip(candidates, self.pending)
        ):
            raise LearningError("tell() must get the candidates of the last ask(), in order")
        values = [float(v) for v in losses]
        if len(values) != len(self.pending) or not all(math.isfinite(v) for v in values):
            raise LearningError(f"tell() needs {len(self.pending)} finite losses, got {values}")
        return values

    def _tell(self, values: Sequence[float]) -> None:
        assert self.pending is not None  # the callers check for a pending ask()
        self.es.tell(self.pending, list(values))
        self._budget[self._regime] += len(self.pending)
        self.pending = None

    def tell(self, candidates: Sequence[np.ndarray], losses: Sequence[float]) -> None:
        """Report externally computed losses for the last ask() (no history row is written)."""
        self._tell(self._check_told(candidates, losses))
        self.generation += 1
        self._fade_advice()
        self.save_checkpoint()

    # ------------------------------------------------------------------ generations
    def evaluate(self, theta: np.ndarray, demos: Mapping[str, Demonstration] | None = None) -> LossReport:
        """Loss of one θ on the tuner's demos (or others), with the current warm starts."""
        demos = self.demos if demos is None else demos
        weights = self._demo_weights(self.generation)
        demos = {k: d for k, d in demos.items() if k not in self.temporary_demos or k in weights}
        own = all(self.demos.get(k) is d for k, d in demos.items())  # warm starts are by demo key
        reports, _ = evaluate_policies(
            [np.asarray(theta, dtype=float)],
            demos,
            space=self.space,
            loss=self.loss,
            model=self.model,
            evaluator=self.evaluator,
            warm_starts=self.warm_starts if own else None,
            demo_weights={k: w for k, w in weights.items() if k in demos},
            generation=self.generation,
            references=self._references if own else None,
            durations=self.durations,
        )
        return reports[0]

    def _demo_weights(self, generation: int) -> dict[str, float]:
        """Weights of the active advice demos in ``LossReport.combine``: share × permanent demos."""
        permanent = max(1, len(self.demos) - len(self.temporary_demos))
        return {k: share * permanent for k, share in self.advice_shares(generation).items()}

    def run_generation(self) -> GenerationRecord:
        """Ask, plan (population + anchor) × demos in one batch, score, tell, checkpoint."""
        if not self.demos:
            raise LearningError("the tuner has no demonstrations; add_demo() first")
        start = time.perf_counter()
        # Advice whose half-life counts in seconds may have faded while the tuner waited.
        faded, ended_before = self._fade_advice()
        candidates = self.ask()
        mode = self.options.warm_start
        generation = self.generation
        demo_weights = self._demo_weights(generation)
        advice = len(self.temporary_demos) + sum(t.temporary for t in self.loss.terms)
        # Candidates are planned on the training demos (and the advice) only; the policies that
        # can be published — the CMA mean, a re-scored θ — on every demo, validation included.
        validation = set(self.validation_keys)
        fitted = [k for k in self.demos if k not in validation]
        thetas = list(candidates)
        episode = self.advice_episode
        # Under advice every candidate is planned cold on every demo: each one is then a policy
        # that can be published as it was scored, so the few generations an advice lasts choose
        # among λ exact candidates each instead of one (the warm-started ranking's best, re-planned).
        exact = episode is not None
        cold = [exact] * len(candidates)
        subsets: list[Sequence[str] | None] = [fitted if validation and not exact else None] * len(candidates)
        rescore = self._rescore
        self._rescore = None
        if rescore is not None:
            thetas.append(rescore)
            cold.append(True)
            subsets.append(None)
        if mode == "anchored":
            # The centre the population was drawn around, planned cold in the same batch: its plans
            # seed the next generation and its loss is what a cold-started planner gets.
            thetas.append(np.abs(np.asarray(self.es.mean, dtype=float)))
            cold.append(True)
            subsets.append(None)
        reports, results = evaluate_policies(
            thetas,
            self.demos,
            space=self.space,
            loss=self.loss,
            model=self.model,
            evaluator=self.evaluator,
            warm_starts=None if mode == "none" else self.warm_starts,
            cold=cold,
            demo_weights=demo_weights,
            generation=generation,
            references=self._references,
            subsets=subsets,
            durations=self.durations,
        )
        n = len(candidates)
        fitted_reports = reports[:n]
        if exact and validation:  # planned on every demo to be publishable, fitted without the held-out ones
            fitted_reports = [
                LossReport.combine(
                    {k: v for k, v in r.per_demo.items() if k not in validation},
                    {k: w for k, w in demo_weights.items() if k not in validation},
                )
                for r in fitted_reports
            ]
        values = [r.total + self.prior(c) for r, c in zip(fitted_reports, candidates)]
        if episode is not None:
            values = episode.constrained(values, [r.permanent for r in reports[:n]])
        self._tell(values)
        self.evaluations += sum(len(row) for row in results)
        failed = sum(r.failures for r in reports)
        self.failed_plans += failed
        i_best = int(np.argmin(values))
        best_report = reports[i_best]
        mean_loss = mean_validation = math.nan
        policies: list[tuple[np.ndarray, LossReport, Sequence[PlanResultLike], str]] = []
        if rescore is not None:
            policies.append(
                (rescore, reports[n], results[n], "the published θ, re-scored after the demos changed")
            )
        if mode == "anchored":
            policies.append((thetas[-1], reports[-1], results[-1], "CMA mean"))
            mean_loss = reports[-1].permanent
            if validation:
                mean_validation = float(np.mean([reports[-1].per_demo[k].permanent for k in validation]))
            self._update_warm_starts(results[-1])
        if mode == "chained":
            self._update_warm_starts(results[i_best])
        if exact:
            policies.extend(
                (np.abs(candidates[i]), reports[i], results[i], "candidate") for i in np.argsort(values)
            )
        elif mode != "anchored":
            # Without an anchor the best candidate is the policy, planned cold on every demo: what
            # is published must be what a cold-started planner makes of it.
            best_theta = np.abs(candidates[i_best])
            if not validation:  # its own plans are on every demo: as they are
                extra_reports, extra_results = [best_report], [results[i_best]]
            else:
                extra_reports, extra_results = evaluate_policies(
                    [best_theta],
                    self.demos,
                    space=self.space,
                    loss=self.loss,
                    model=self.model,
                    evaluator=self.evaluator,
                    cold=[True],
                    demo_weights=demo_weights,
                    generation=generation,
                    references=self._references,
                    durations=self.durations,
                )
                self.evaluations += len(self.demos)
                failed += extra_reports[0].failures
                self.failed_plans += extra_reports[0].failures
            policies.append((best_theta, extra_reports[0], extra_results[0], "best candidate"))
        previous = self.best.theta if self.best is not None else rescore
        for policy, policy_report, policy_results, origin in policies:
            self._consider(policy, policy_report, policy_results, generation, origin, validation)
            if episode is not None:
                episode.add(self._advice_candidate(policy, policy_report, policy_results, generation))
        advice_losses: dict[str, float] = {}
        if episode is not None:
            self._publish_advice_choice(generation)
            if self.published is not None:
                advice_losses = dict(self.published.advice)
        else:
            self.best, self.best_plans = self.validated, dict(self.validated_plans)
        self.generation += 1
        dropped, ended = self._fade_advice()
        dropped, ended = faded + dropped, ended or ended_before
        assert self.best is not None  # set above from this generation's policy at the latest
        changed = previous is None or not np.array_equal(previous, self.best.theta)
        wall = time.perf_counter() - start
        self.elapsed += wall
        record = GenerationRecord(
            generation=generation,
            restart=self._restart,
            population=len(candidates),
            demos=len(self.demos) + len(dropped) - len(faded),
            epoch=self.epoch,
            best_loss=values[i_best],
            median_loss=float(np.median(values)),
            best_permanent=best_report.permanent,
            mean_loss=mean_loss,
            best_so_far=self.best.loss,
            best_theta=self.best.theta.copy(),
            evaluations=self.evaluations,
            failed_plans=failed,
            sigma=float(self.es.sigma),
            wall_time=wall,
            elapsed=self.elapsed,
            terms=dict(best_report.terms),
            advice=advice,
            best_changed=changed,
            advice_losses=advice_losses,
            advice_dropped=tuple(dropped),
            advice_ended=ended,
            mean_validation=mean_validation,
            best_validation=self.best.validation,
        )
        self.history.append(record)
        self.save_checkpoint()
        return record

    def _consider(
        self,
        theta: np.ndarray,
        report: LossReport,
        results: Sequence[PlanResultLike],
        generation: int,
        origin: str,
        validation: set[str],
    ) -> None:
        """Track a cold-planned policy: the lowest training loss, and the validation gate."""
        permanent_keys = [k for k in self.demos if k not in self.temporary_demos]
        per_demo = {k: report.per_demo[k].permanent for k in permanent_keys}
        training_keys = [k for k in permanent_keys if k not in validation]
        training = float(np.mean([per_demo[k] for k in training_keys]))
        held_out = float(np.mean([per_demo[k] for k in validation])) if validation else math.nan
        plans = _successful_plans(permanent_keys, self.demos, results)

        def policy(reason: str) -> BestPolicy:
            terms = dict(report.terms)
            return BestPolicy(
                theta, report.permanent, generation, terms, per_demo, training, held_out, reason
            )

        # Advice leaves no trace: a policy the episode planned never becomes the permanent θ, so
        # after the fade the robot gets back exactly the pre-advice θ and the parked search goes
        # on from where it was.  A policy the episode found better on the permanent demos was
        # still found by following the advice; the permanent search must find it on its own.
        # Only the published θ re-scored after the demos changed (a new epoch) counts meanwhile.
        if self.advice_episode is not None and self.permanent_best is not None:
            return
        prior = self.prior(theta)
        if self.permanent_best is None or training + prior < (
            self.permanent_best.training + self.prior(self.permanent_best.theta)
        ):
            self.permanent_best, self.permanent_plans = policy(f"{origin}: lowest training loss"), plans
        if not validation:
            if self.permanent_best.theta is theta:
                self.validated, self.validated_plans = self.permanent_best, plans
                self.validated_since = generation
            return
        current = self.validated
        if current is None:
            reason = f"{origin}: first policy of the demo set (validation {held_out:.5g})"
        elif held_out < (1.0 - self.options.validation_margin) * current.validation:
            reason = f"{origin}: validation {current.validation:.5g} → {held_out:.5g}"
        else:
            return
        self.validated, self.validated_plans = policy(reason), plans
        self.validated_since = generation

    def prior(self, theta: np.ndarray) -> float:
        """The weak prior toward the registry's default θ (``TunerOptions.prior_weight``)."""
        weight = getattr(self.options, "prior_weight", 0.0)  # options pickled before the prior: none
        if weight == 0.0:
            return 0.0
        low, high = self.options.domain
        offset = (np.abs(np.asarray(theta, dtype=float)) - self.space.default_theta()) / (high - low)
        return float(weight * np.mean(offset * offset))

    def _advice_candidate(
        self, theta: np.ndarray, report: LossReport, results: Sequence[PlanResultLike], generation: int
    ) -> AdviceCandidate:
        keys = list(self.demos)
        permanent_keys = [k for k in keys if k not in self.temporary_demos]
        rows = int(self.evaluator.horizon) + 1
        distance: dict[str, float] = {}
        for key, res in zip(keys, results):
            if key in self.temporary_demos and res.success and res.trajectory is not None:
                plan = PlanFeatures(self.model, np.asarray(res.trajectory, dtype=float), res.dt)
                distance[key] = plan_distance(self._references.get(key, self.demos[key], rows), plan)
        return AdviceCandidate(
            theta=np.asarray(theta, dtype=float).copy(),
            generation=generation,
            epoch=self.epoch,
            permanent=report.permanent,
            per_demo={k: report.per_demo[k].permanent for k in permanent_keys},
            terms=dict(report.terms),
            advice={k: report.per_demo[k].permanent for k in self.temporary_demos if k in report.per_demo},
            distance=distance,
            term_raw={
                t.name: report.terms.get(t.name, 0.0) / t.weight_at(generation)
                for t in self.loss.terms
                if t.temporary and t.weight_at(generation) > 0.0
            },
            plans=_successful_plans(keys, self.demos, results),
        )

    def _publish_advice_choice(self, generation: int) -> None:
        """Publish the episode's best candidate on the combined loss at the next generation's shares."""
        assert self.advice_episode is not None  # the caller checks
        terms = {t.name: t.weight_at(generation + 1) for t in self.loss.terms if t.temporary}
        chosen = self.advice_episode.select(
            self.advice_shares(generation + 1), {k: w for k, w in terms.items() if w > 0.0}
        )
        if chosen is None:
            if self.best is None:  # nothing scored on the advice yet: keep the validated θ
                self.best, self.best_plans = self.validated, dict(self.validated_plans)
            return
        self.published = chosen
        validation = set(self.validation_keys)
        training = [v for k, v in chosen.per_demo.items() if k not in validation]
        held_out = [v for k, v in chosen.per_demo.items() if k in validation]
        self.best = BestPolicy(
            chosen.theta,
            chosen.permanent,
            chosen.generation,
            chosen.terms,
            chosen.per_demo,
            float(np.mean(training)) if training else math.nan,
            float(np.mean(held_out)) if held_out else math.nan,
            f"advice: lowest combined loss within {self.options.advice_max_regression:g}× "
            "the pre-advice loss",
        )
        self.best_plans = {k: v for k, v in chosen.plans.items() if k not in self.temporary_demos}

    def _fade_advice(self) -> tuple[list[str], bool]:
        """Drop advice that has faded; end the episode when none is left.  Returns (dropped, ended)."""
        self.loss = self.loss.pruned(self.generation)
        dropped = [
            k for k, t in self.temporary_demos.items() if t.weight_at(self.generation, self.clock()) <= 0
        ]
        for key in dropped:
            self._remove_demo(key)  # the caller checkpoints
        ended = self.advice_episode is not None and not self.advice_active
        if ended:
            self._end_advice()
        return dropped, ended

    def _update_warm_starts(self, results: Sequence[PlanResultLike]) -> None:
        for key, res in zip(self.demos, results):
            if res.success and res.warm_start is not None:
                self.warm_starts[key] = res.warm_start

    def run(
        self,
        *,
        max_generations: int | None = None,
        max_evaluations: int | None = None,
        max_time: float | None = None,
        target_loss: float | None = None,
        validation_patience: int | None = None,
        callback: Callable[[GenerationRecord], bool | None] | None = None,
    ) -> TunerResult:
        """Run generations until a budget is spent, the target is met or CMA stops for good.

        Budgets count from the start of the tuner (``generation``, ``evaluations``, ``elapsed``),
        so a resumed tuner given the same budgets ends where an uninterrupted one would.
        ``validation_patience``: stop once the validated θ has not changed for this many
        generations (only with validation demos and no advice active).
        ``callback(record)`` returning True stops the run.
        """
        while True:
            stop: dict[str, Any] = {}
            if max_generations is not None and self.generation >= max_generations:
                stop["max_generations"] = max_generations
            if max_evaluations is not None and self.evaluations >= max_evaluations:
                stop["max_evaluations"] = max_evaluations
            if max_time is not None and self.elapsed >= max_time:
                stop["max_time"] = max_time
            if target_loss is not None and self.best is not None and self.best.loss <= target_loss:
                stop["target_loss"] = target_loss
            if (
                validation_patience is not None
                and self.validation_keys
                and self.advice_episode is None
                and self.validated is not None
                and self.generation - self.validated_since > validation_patience
            ):
                stop["validation_patience"] = validation_patience
            if self.pending is None and self.es.stop() and not self.can_restart():
                stop.update({f"cma_{k}": v for k, v in self.es.stop().items()})
            if stop:
                return self.result(stop)
            record = self.run_generation()
            if callback is not None and callback(record):
                return self.result({"callback": record.generation})

    def result(self, stop: Mapping[str, Any] | None = None) -> TunerResult:
        theta = None if self.best is None else self.best.theta.copy()
        raw = {} if theta is None else dict(zip(self.space.names, (theta * self.space.factors).tolist()))
        return TunerResult(
            theta=theta,
            mean=np.abs(np.asarray(self.es.mean, dtype=float)),
            names=self.space.names,
            raw_weights=raw,
            loss=math.inf if self.best is None else self.best.loss,
            generations=self.generation,
            evaluations=self.evaluations,
            failed_plans=self.failed_plans,
            elapsed=self.elapsed,
            stop=dict(stop or {}),
            history=tuple(self.history),
            terms={} if self.best is None else dict(self.best.terms),
            # checkpoints written before per_demo existed unpickle without it
            per_demo={} if self.best is None else dict(getattr(self.best, "per_demo", {})),
            training_loss=math.nan if self.best is None else getattr(self.best, "training", math.nan),
            validation_loss=math.nan if self.best is None else getattr(self.best, "validation", math.nan),
            validation_demos=self.validation_keys,
            reason="" if self.best is None else getattr(self.best, "reason", ""),
            durations=self.durations,
        )

    # ------------------------------------------------------------------ checkpoints
    def state(self) -> dict[str, Any]:
        """Everything needed to continue this run (see ``checkpoint``)."""
        return {
            "es": self.es.pickle_dumps(),
            "rng": self.rng,
            "pending": self.pending,
            "space": self.space,
            "loss": self.loss,
            "options": self.options,
            "demos": self.demos,
            "temporary_demos": self.temporary_demos,
            "next_id": self._next_id,
            "warm_starts": self.warm_starts,
            "best": self.best,
            "best_plans": self.best_plans,
            "permanent_best": self.permanent_best,
            "permanent_plans": self.permanent_plans,
            "validated": self.validated,
            "validated_plans": self.validated_plans,
            "validated_since": self.validated_since,
            "rescore": self._rescore,
            "arrival": self._arrival,
            "arrivals": self._arrivals,
            "advice_episode": self.advice_episode,
            "published": self.published,
            "history": self.history,
            "generation": self.generation,
            "evaluations": self.evaluations,
            "failed_plans": self.failed_plans,
            "elapsed": self.elapsed,
            "epoch": self.epoch,
            "restarts": {
                "restart": self._restart,
                "popsize0": self._popsize0,
                "large_popsize": self._large_popsize,
                "budget": dict(self._budget),
                "regime": self._regime,
            },
        }

    def save_checkpoint(self) -> None:
        if self.checkpoint_path is not None:
            save_checkpoint(self.checkpoint_path, self.state())

    @classmethod
    def resume(
        cls,
        path: str | Path,
        *,
        model: ArmModel,
        evaluator: Evaluator,
        checkpoint: str | Path | None = None,
        clock: Callable[[], float] = time.time,
    ) -> "Tuner":
        """Continue a run from its checkpoint; new checkpoints go to ``checkpoint`` (default: ``path``)."""
        state = load_checkpoint(path)
        tuner = cls.__new__(cls)
        tuner._bind(model, evaluator, path if checkpoint is None else checkpoint, clock)
        try:
            tuner.es = pickle.loads(state["es"])
            tuner.rng = state["rng"]
            tuner.pending = state["pending"]
            tuner.space = state["space"]
            tuner.loss = state["loss"]
            tuner.options = state["options"]
            tuner.demos = dict(state["demos"])
            tuner.temporary_demos = dict(state["temporary_demos"])
            tuner._next_id = int(state["next_id"])
            tuner.warm_starts = dict(state["warm_starts"])
            # a pure function of the demos and options: refitted, never stored
            tuner.durations = tuner._fit_durations()
            tuner.best = state["best"]
            # Checkpoints written before best plans were kept have none: shown after the next improvement.
            tuner.best_plans = dict(state.get("best_plans", {}))
            # Checkpoints from before advice episodes: the best θ was the permanent best.
            tuner.permanent_best = state.get("permanent_best", tuner.best)
            tuner.permanent_plans = dict(state.get("permanent_plans", tuner.best_plans))
            tuner.validated = state.get("validated", tuner.best)
            tuner.validated_plans = dict(state.get("validated_plans", tuner.best_plans))
            tuner.validated_since = int(state.get("validated_since", 0))
            tuner._rescore = state.get("rescore")
            # Older checkpoints: arrival = order of the demos (temporary ones have none).
            permanent = [k for k in tuner.demos if k not in tuner.temporary_demos]
            tuner._arrival = dict(state.get("arrival", {k: i for i, k in enumerate(permanent)}))
            tuner._arrivals = int(state.get("arrivals", len(permanent)))
            tuner.advice_episode = state.get("advice_episode")
            tuner.published = state.get("published")
            tuner.history = list(state["history"])
            tuner.generation = int(state["generation"])
            tuner.evaluations = int(state["evaluations"])
            tuner.failed_plans = int(state["failed_plans"])
            tuner.elapsed = float(state["elapsed"])
            tuner.epoch = int(state["epoch"])
            restarts = state["restarts"]
            tuner._restart = int(restarts["restart"])
            tuner._popsize0 = int(restarts["popsize0"])
            tuner._large_popsize = int(restarts["large_popsize"])
            tuner._budget = dict(restarts["budget"])
            tuner._regime = str(restarts["regime"])
        except KeyError as err:
            raise LearningError(f"checkpoint {path} lacks {err}") from err
        if tuple(tuner.space.joint_names) != tuple(model.joint_names):
            raise LearningError(
                f"checkpoint {path} was written for joints {list(tuner.space.joint_names)}, "
                f"the model has {list(model.joint_names)}"
            )
        return tuner
