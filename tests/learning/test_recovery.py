"""A fast, small ground-truth recovery: the learned θ beats the random initial policy on held-out contexts."""

from __future__ import annotations

import numpy as np

from dlmioc_ros.learning import (
    PlanJob,
    SerialEvaluator,
    Tuner,
    TunerOptions,
    cross_validate,
    imitation_loss,
)
from dlmioc_ros.learning.synthetic import noisy_joint_demo, random_reach_contexts
from dlmioc_ros.planning import MotionOptimizer, ParameterSpace, PlannerOptions
from dlmioc_ros.robot import default_lwr_model


def test_small_recovery_run_beats_the_random_initial_policy_on_held_out_contexts():
    model = default_lwr_model()
    evaluator = SerialEvaluator(MotionOptimizer(model, PlannerOptions(horizon=10, duration=1.5)))
    space = ParameterSpace(model.joint_names)  # the default 12 parameters
    rng = np.random.default_rng(17)
    theta_star = rng.uniform(1.0, 9.0, space.dim)
    contexts = random_reach_contexts(model, rng, 8)
    plans = evaluator.evaluate([PlanJob("c", 0, c, theta_star, space.decode(theta_star)) for c in contexts])
    assert all(p.success for p in plans)
    demos = {
        f"d{i}": noisy_joint_demo(model, c, p.trajectory, rng, key_point_noise=0.02)
        for i, (c, p) in enumerate(zip(contexts, plans))
    }
    train = dict(list(demos.items())[:4])
    test = dict(list(demos.items())[4:])
    loss = imitation_loss()

    tuner = Tuner(
        space, loss, evaluator, model=model, rng=np.random.default_rng(3), options=TunerOptions(), demos=train
    )
    initial = np.abs(np.array(tuner.es.mean))  # the random initial policy θ0 ~ U(0, 10)^d
    result = tuner.run(max_generations=12)

    table = cross_validate(
        {"oracle": theta_star, "learned": result.theta, "random": initial},
        {"train": train, "test": test},
        space=space,
        loss=loss,
        model=model,
        evaluator=evaluator,
    )
    oracle, learned, random = (table.row(p, "test").total for p in ("oracle", "learned", "random"))
    assert table.row("learned", "test").failures == 0
    # The random policy is far off; the learned one is close to the noise floor of the oracle.
    assert random > 1.5 * oracle
    assert learned < 0.6 * random
    assert learned < 1.25 * oracle
    assert result.evaluations == 12 * (tuner.es.popsize + 1) * len(train)
