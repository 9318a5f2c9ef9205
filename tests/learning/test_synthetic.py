"""learning.synthetic.random_reach_contexts: the one reach-context generator and its settings."""

from __future__ import annotations

import numpy as np
import pytest

from dlmioc_ros.learning import LearningError
from dlmioc_ros.learning.synthetic import random_reach_contexts
from dlmioc_ros.planning import Sphere
from dlmioc_ros.robot import default_lwr_model


@pytest.fixture(scope="module")
def model():
    return default_lwr_model()


def test_default_reaches_go_around_one_sphere(model, rng: np.random.Generator) -> None:
    contexts = random_reach_contexts(model, rng, 6)
    assert len(contexts) == 6
    for context in contexts:
        ee0 = model.end_effector_positions(context.q_start[None])[0]
        goal = context.goal.position
        assert np.linalg.norm(goal - ee0) >= 0.25 and goal[2] >= 0.15
        (sphere,) = context.obstacles
        assert isinstance(sphere, Sphere) and 0.05 <= sphere.radius <= 0.08
    # the same generator state gives the same contexts
    again = random_reach_contexts(model, np.random.default_rng(12345), 6)
    np.testing.assert_array_equal(again[3].q_start, contexts[3].q_start)


def test_start_posture_projection_and_goal_limits(model, rng: np.random.Generator) -> None:
    base = np.asarray(model.default_posture) + 0.1
    projected = []

    def project(q: np.ndarray) -> np.ndarray:
        projected.append(q)
        return np.clip(q, base - 0.05, base + 0.05)

    contexts = random_reach_contexts(
        model,
        rng,
        4,
        start_posture=base,
        start_spread=0.15,
        project_start=project,
        min_goal_x=0.35,
        check_start_key_points=True,
        obstacle=False,
    )
    assert len(projected) >= 4  # every drawn start went through the projection
    for context in contexts:
        assert np.all(np.abs(context.q_start - base) <= 0.05 + 1e-12) and context.obstacles == ()
        assert context.goal.position[0] >= 0.35
        assert model.key_point_positions(context.q_start)[:, 2].min() >= 0.05


def test_impossible_settings_say_so(model, rng: np.random.Generator) -> None:
    with pytest.raises(LearningError, match="count must be >= 1"):
        random_reach_contexts(model, rng, 0)
    with pytest.raises(LearningError, match="could only draw 0 of 1 contexts"):
        random_reach_contexts(model, rng, 1, min_goal_x=5.0, obstacle=False)
