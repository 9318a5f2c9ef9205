"""Advice (ROS-free): temporary demos that steer the tuner for a while, and what it publishes meanwhile.

A temporary demo weighs a *share of the permanent demos' total*: share 1 counts as much as all
permanent demos together, however many there are, so advice does not weaken as demos accumulate.
Its share halves every half-life, counted in generations or in seconds, and the demo is dropped
once the share falls below ``drop_fraction`` of where it started.

While advice is active the tuner runs an *advice episode* (``Tuner``): the CMA run it had is put
aside and a fresh one starts at the published θ with a re-inflated step size, on the combined
(permanent + weighted advice) loss.  Every cold-planned policy of the episode becomes an
``AdviceCandidate``; the published θ is the candidate with the lowest combined loss at the
*current* weights (so it slides back as the advice fades) whose permanent loss stays within
``max_regression`` × the best permanent loss of the episode.  When the last advice is gone the
put-aside CMA run resumes and the published θ is the pre-advice θ again: no policy planned under
advice becomes the permanent θ, even one that happens to be better on the permanent demos, so
advice leaves no trace in the robot's motion or in the permanent search.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal, Mapping, Sequence

import numpy as np

from dlmioc_ros.learning.errors import LearningError
from dlmioc_ros.learning.losses import DEFAULT_DROP_FRACTION

__all__ = [
    "HALF_LIFE_UNITS",
    "AdviceCandidate",
    "AdviceEpisode",
    "AdviceState",
    "HalfLifeUnit",
    "TemporaryDemo",
    "combined_loss",
]

HalfLifeUnit = Literal["generations", "seconds"]
HALF_LIFE_UNITS: tuple[str, ...] = ("generations", "seconds")


@dataclass(frozen=True)
class TemporaryDemo:
    """Advice: a demo whose share of the loss decays; removed once below its drop threshold.

    Attributes:
        weight: share of the permanent demos' total at the start (> 0; 1 = as much as all of them).
        half_life: generations or seconds (``unit``) for the share to halve (> 0).
        start_generation: generation the demo was added at.
        drop_fraction: the demo is removed once its share falls below ``drop_fraction × weight``.
        unit: what ``half_life`` counts, ``"generations"`` or ``"seconds"``.
        start_time: the tuner clock (s) when the demo was added; used with ``unit="seconds"``.
    """

    weight: float
    half_life: float
    start_generation: int
    drop_fraction: float = DEFAULT_DROP_FRACTION
    unit: HalfLifeUnit = "generations"
    start_time: float = 0.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.weight) and self.weight > 0):
            raise LearningError(f"TemporaryDemo.weight must be finite and > 0, got {self.weight!r}")
        if not (math.isfinite(self.half_life) and self.half_life > 0):
            raise LearningError(f"TemporaryDemo.half_life must be finite and > 0, got {self.half_life!r}")
        if not (0.0 < self.drop_fraction < 1.0):
            raise LearningError(f"TemporaryDemo.drop_fraction must be in (0, 1), got {self.drop_fraction!r}")
        if self.unit not in HALF_LIFE_UNITS:
            raise LearningError(f"TemporaryDemo.unit must be one of {HALF_LIFE_UNITS}, got {self.unit!r}")
        if not math.isfinite(self.start_time):
            raise LearningError(f"TemporaryDemo.start_time must be finite, got {self.start_time!r}")

    def _age(self, generation: int, now: float) -> float:
        if self.unit == "seconds":
            return max(0.0, float(now) - self.start_time)
        return float(max(0, generation - self.start_generation))

    def weight_at(self, generation: int, now: float = 0.0) -> float:
        """The share at a generation (and clock time, for a half-life in seconds); 0 once dropped."""
        factor = 0.5 ** (self._age(generation, now) / self.half_life)
        return self.weight * factor if factor >= self.drop_fraction else 0.0

    def remaining(self, generation: int, now: float = 0.0) -> float:
        """Generations or seconds (``unit``) until the demo is dropped (0 once it is)."""
        lifetime = self.half_life * math.log2(1.0 / self.drop_fraction)
        return max(0.0, lifetime - self._age(generation, now))


@dataclass(frozen=True)
class AdviceCandidate:
    """A policy planned cold during an advice episode, with what selection needs to re-rank it.

    Attributes:
        theta: (d,) |θ|.
        generation: generation it was planned in.
        epoch: objective epoch it was scored in (permanent losses of other epochs do not compare).
        permanent: its permanent loss (mean over the permanent demos).
        per_demo: its permanent plan loss per permanent demo key.
        terms: mean contribution of each loss term (the generation's weights).
        advice: its own loss on each advice demo (the permanent terms on that demo), by key.
        distance: mean key-point (or path) distance in metres of its plan to each advice demo.
        term_raw: mean unweighted value of each temporary loss term (advice by term), by name.
        plans: per demo key, ``(trajectory (T + 1, n), dt)`` of its successful plans.
    """

    theta: np.ndarray
    generation: int
    epoch: int
    permanent: float
    per_demo: Mapping[str, float] = field(default_factory=dict)
    terms: Mapping[str, float] = field(default_factory=dict)
    advice: Mapping[str, float] = field(default_factory=dict)
    distance: Mapping[str, float] = field(default_factory=dict)
    term_raw: Mapping[str, float] = field(default_factory=dict)
    plans: Mapping[str, tuple[np.ndarray, float]] = field(default_factory=dict)


def combined_loss(
    candidate: AdviceCandidate, shares: Mapping[str, float], term_weights: Mapping[str, float] | None = None
) -> float:
    """(permanent + Σ_t w_t · term_t + Σ_a share_a · advice_a) / (1 + Σ_a share_a): what the tuner
    minimizes under advice, at the given advice shares and temporary-term weights.

    Raises ``KeyError`` for advice the candidate was not scored on."""
    terms = sum(w * candidate.term_raw[name] for name, w in (term_weights or {}).items())
    advice = sum(s * candidate.advice[k] for k, s in shares.items())
    return (candidate.permanent + terms + advice) / (1.0 + sum(shares.values()))


@dataclass
class AdviceEpisode:
    """The tuner's state while advice is active (checkpointed with it).

    Attributes:
        start_generation: generation the first advice entered.
        parked_es: ``pickle_dumps()`` of the CMA run that was put aside; resumed afterwards.
        parked_pending: that run's asked-but-not-told candidates, if any.
        pool: candidates of the episode, in the order they were planned.
        max_regression: a candidate is published only if its permanent loss is at most this
            factor × the episode's best permanent loss.
    """

    start_generation: int
    parked_es: bytes
    parked_pending: list[np.ndarray] | None
    max_regression: float
    pool: list[AdviceCandidate] = field(default_factory=list)

    def add(self, candidate: AdviceCandidate) -> None:
        self.pool.append(candidate)

    def forget_epochs_before(self, epoch: int) -> None:
        """Drop candidates whose permanent losses belong to an older objective."""
        self.pool = [c for c in self.pool if c.epoch >= epoch]

    @property
    def permanent_limit(self) -> float:
        """The highest permanent loss a published candidate may have (inf before any candidate)."""
        if not self.pool:
            return math.inf
        return self.max_regression * min(c.permanent for c in self.pool)

    def constrained(self, values: Sequence[float], permanents: Sequence[float]) -> list[float]:
        """Losses to tell CMA: a candidate over the permanent limit ranks after every one within it,
        by how far over it is (CMA only uses the ranking), so the search stays where it may publish."""
        limit = self.permanent_limit
        worst = max(values)
        return [v if p <= limit else worst + (p - limit) for v, p in zip(values, permanents)]

    def select(
        self, shares: Mapping[str, float], term_weights: Mapping[str, float] | None = None
    ) -> AdviceCandidate | None:
        """The candidate to publish at these advice shares and temporary-term weights (``None`` if
        none is scored on all the advice)."""
        terms = term_weights or {}
        limit = self.permanent_limit
        eligible = [
            c
            for c in self.pool
            if c.permanent <= limit
            and all(k in c.advice for k in shares)
            and all(t in c.term_raw for t in terms)
        ]
        if not eligible:
            return None
        return min(eligible, key=lambda c: (combined_loss(c, shares, terms), c.generation))


@dataclass(frozen=True)
class AdviceState:
    """What ``tuner/status`` shows of one active advice demo.

    Attributes:
        key: the demo key.
        weight: its current share (of the permanent demos' total).
        loss: the published θ's own loss on it (NaN before it was scored).
        distance: mean key-point distance (m) of the published θ's plan to it (NaN if unknown).
        remaining: generations or seconds (``unit``) until it is dropped.
        unit: ``"generations"`` or ``"seconds"``.
    """

    key: str
    weight: float
    loss: float
    distance: float
    remaining: float
    unit: str


def advice_states(
    temporary: Mapping[str, TemporaryDemo],
    published: AdviceCandidate | None,
    *,
    generation: int,
    now: float,
) -> list[AdviceState]:
    """One ``AdviceState`` per active advice demo, in the order they were added."""
    states = []
    for key, demo in temporary.items():
        scored = published is not None and key in published.advice
        states.append(
            AdviceState(
                key=key,
                weight=demo.weight_at(generation, now),
                loss=published.advice[key] if scored and published is not None else math.nan,
                distance=published.distance.get(key, math.nan) if published is not None else math.nan,
                remaining=demo.remaining(generation, now),
                unit=demo.unit,
            )
        )
    return states


def shares_at(temporary: Mapping[str, TemporaryDemo], generation: int, now: float) -> dict[str, float]:
    """Current share of every advice demo that is still active."""
    shares = {k: t.weight_at(generation, now) for k, t in temporary.items()}
    return {k: s for k, s in shares.items() if s > 0.0}
