"""Advice bookkeeping (dlmioc_ros.learning.advice): shares, half-lives, the candidate a tuner publishes."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dlmioc_ros.learning import LearningError
from dlmioc_ros.learning.advice import (
    AdviceCandidate,
    AdviceEpisode,
    TemporaryDemo,
    advice_states,
    combined_loss,
    shares_at,
)


def candidate(permanent: float, advice: dict[str, float], generation: int = 0, epoch: int = 1):
    return AdviceCandidate(
        theta=np.full(3, float(generation)),
        generation=generation,
        epoch=epoch,
        permanent=permanent,
        advice=advice,
        distance={k: 0.01 * v for k, v in advice.items()},
    )


def test_a_share_halves_per_half_life_in_generations_or_seconds_and_then_drops() -> None:
    by_generation = TemporaryDemo(2.0, 3.0, start_generation=10, drop_fraction=0.1)
    assert [by_generation.weight_at(g) for g in (10, 13, 16)] == pytest.approx([2.0, 1.0, 0.5])
    assert by_generation.weight_at(19) == pytest.approx(0.25)
    assert by_generation.weight_at(20) == 0.0  # 2 × 2^(-10/3) = 0.198 < 0.1 × 2
    # log2(1 / 0.1) half-lives in all, counted from the start
    assert by_generation.remaining(10) == pytest.approx(3.0 * math.log2(10.0))
    assert by_generation.remaining(30) == 0.0
    by_seconds = TemporaryDemo(1.0, 30.0, start_generation=0, unit="seconds", start_time=1000.0)
    assert by_seconds.weight_at(50, now=1000.0) == 1.0  # generations do not count
    assert by_seconds.weight_at(0, now=1060.0) == pytest.approx(0.25)
    assert by_seconds.remaining(0, now=1060.0) == pytest.approx(30.0 * math.log2(100.0) - 60.0)
    with pytest.raises(LearningError, match="unit must be one of"):
        TemporaryDemo(1.0, 1.0, 0, unit="minutes")  # type: ignore[arg-type]
    with pytest.raises(LearningError, match="weight must be finite and > 0"):
        TemporaryDemo(math.nan, 1.0, 0)
    assert shares_at({"a": by_generation, "b": by_seconds}, 20, 1000.0) == {"b": 1.0}


def test_the_combined_loss_weighs_advice_as_a_share_of_the_permanent_total() -> None:
    c = candidate(0.1, {"a": 0.5, "b": 2.0})
    assert combined_loss(c, {}) == 0.1
    assert combined_loss(c, {"a": 1.0}) == pytest.approx((0.1 + 0.5) / 2.0)
    assert combined_loss(c, {"a": 1.0, "b": 0.5}) == pytest.approx((0.1 + 0.5 + 1.0) / 2.5)
    with pytest.raises(KeyError):
        combined_loss(candidate(0.1, {}), {"a": 1.0})


def test_the_published_candidate_is_the_best_combined_within_the_regression_limit() -> None:
    episode = AdviceEpisode(start_generation=5, parked_es=b"", parked_pending=None, max_regression=3.0)
    assert episode.select({"a": 1.0}) is None and episode.permanent_limit == math.inf
    before = candidate(0.02, {}, generation=4)  # the pre-advice θ: floor of the limit, not yet scored on a
    episode.add(before)
    assert episode.permanent_limit == pytest.approx(0.06)
    assert episode.select({"a": 1.0}) is None  # nothing scored on the advice yet
    start = candidate(0.02, {"a": 1.0}, generation=5)
    near = candidate(0.05, {"a": 0.4}, generation=6)
    far = candidate(0.08, {"a": 0.1}, generation=7)  # closest to the advice, but 4× worse on the demos
    for c in (start, near, far):
        episode.add(c)
    assert episode.select({"a": 1.0}) is near
    # As the advice fades the choice slides back: at share 0.04 the permanent loss dominates.
    assert episode.select({"a": 0.04}) is start
    # CMA is told a ranking that puts every candidate over the limit after every one within it.
    told = episode.constrained([0.3, 0.2, 0.1, 0.25], [0.05, 0.07, 0.09, 0.02])
    assert told[0] == 0.3 and told[3] == 0.25
    assert told[1] == pytest.approx(0.3 + 0.01) and told[2] == pytest.approx(0.3 + 0.03)
    assert sorted(range(4), key=told.__getitem__) == [3, 0, 1, 2]
    episode.forget_epochs_before(2)
    assert episode.pool == [] and episode.select({"a": 1.0}) is None


def test_advice_states_report_share_loss_distance_and_time_left() -> None:
    temporary = {
        "advice/x": TemporaryDemo(1.0, 2.0, start_generation=3),
        "advice/y": TemporaryDemo(0.5, 1.0, 3),
    }
    published = candidate(0.02, {"advice/x": 0.4}, generation=4)
    states = advice_states(temporary, published, generation=5, now=0.0)
    assert [s.key for s in states] == ["advice/x", "advice/y"]
    x, y = states
    assert (x.weight, x.loss, x.distance, x.unit) == (
        pytest.approx(0.5),
        0.4,
        pytest.approx(0.004),
        "generations",
    )
    assert x.remaining == pytest.approx(2.0 * math.log2(100.0) - 2.0)
    assert math.isnan(y.loss) and math.isnan(y.distance)  # not scored by the published θ yet
