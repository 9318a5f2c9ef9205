"""Learned timing: motion spans, the duration model, time-aligned errors, and the tuner using them."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from dlmioc_ros.learning import LearningError, PlanJob, SerialEvaluator, Tuner, TunerOptions, imitation_loss
from dlmioc_ros.learning.report import cross_validate
from dlmioc_ros.learning.synthetic import random_reach_contexts, timed_joint_demo
from dlmioc_ros.learning.timing import (
    planner_span_fraction,
    SPAN_PROGRESS,
    DurationModel,
    context_distance,
    demo_duration,
    fit_duration_model,
    motion_span,
    time_aligned_error,
    timing_free_error,
)
from dlmioc_ros.planning import MotionOptimizer, ParameterSpace, PlannerOptions, PlanningError
from dlmioc_ros.robot import ArmModel, default_lwr_model


@pytest.fixture(scope="module")
def lwr() -> ArmModel:
    return default_lwr_model()


@pytest.fixture(scope="module")
def planner(lwr: ArmModel) -> MotionOptimizer:
    return MotionOptimizer(lwr, PlannerOptions(horizon=20))


def test_motion_span_ignores_rest_and_sensor_noise(lwr: ArmModel, rng: np.random.Generator) -> None:
    # A constant-speed line in joint space, 1.6 s long, with 0.7 s of noisy rest on each side.
    q0, q1 = lwr.default_posture, lwr.default_posture + 0.4
    line = np.linspace(q0, q1, 21)
    context = random_reach_contexts(lwr, rng, 1)[0]
    demo = timed_joint_demo(lwr, context, line, 1.6, rng, rest=0.7, sensor_noise=5e-4)
    onset, offset = motion_span(demo.times, demo.positions)
    assert onset == pytest.approx(0.7 + SPAN_PROGRESS * 1.6, abs=0.01)
    assert offset == pytest.approx(0.7 + (1 - SPAN_PROGRESS) * 1.6, abs=0.01)
    duration = demo_duration(demo)
    assert duration is not None
    assert duration * planner_span_fraction(duration) == pytest.approx(
        (1 - 2 * SPAN_PROGRESS) * 1.6, abs=0.01
    )


def test_motion_span_refuses_a_motion_that_goes_nowhere() -> None:
    with pytest.raises(LearningError, match="start and end coincide"):
        motion_span(np.arange(10) * 0.01, np.zeros((10, 3)))


@pytest.mark.parametrize("duration", [0.6, 1.2, 2.5, 5.0])
def test_planner_span_fraction_matches_the_planners_plans(
    lwr: ArmModel, planner: MotionOptimizer, duration: float
) -> None:
    """The constant converting a demo's span into a planner duration is the planner's own: if the
    optimizer's velocity profile changes, this fails and the constant must be measured again."""
    space = ParameterSpace(lwr.joint_names)
    fractions = []
    for context in random_reach_contexts(lwr, np.random.default_rng(5), 4):
        plan = planner.solve(
            dataclasses.replace(context, duration=duration), space.decode(space.default_theta())
        )
        assert plan.dt == pytest.approx(duration / 20, rel=1e-12)
        onset, offset = motion_span(plan.time_from_start, plan.trajectory)
        fractions.append((offset - onset) / duration)
    assert float(np.median(fractions)) == pytest.approx(planner_span_fraction(duration), abs=0.01)


def test_fit_is_robust_to_one_lingering_demo() -> None:
    distances = np.linspace(0.2, 0.9, 9)
    durations = 0.6 + 2.5 * distances
    durations[4] += 3.0  # the teacher paused mid-motion
    fit = fit_duration_model(distances, durations)
    assert fit is not None
    assert (fit.intercept, fit.slope) == pytest.approx((0.6, 2.5), rel=1e-9)
    assert fit.predict(0.5) == pytest.approx(1.85, rel=1e-9)
    assert fit.predict(100.0) == fit.high == pytest.approx(2 * durations.max())  # no wild extrapolation
    assert fit.demos == 9


def test_fit_falls_back_to_a_constant_and_to_nothing() -> None:
    assert fit_duration_model([], []) is None
    two = fit_duration_model([0.2, 0.8], [1.0, 3.0])
    assert two is not None and (two.slope, two.predict(0.5)) == (0.0, 2.0)
    falling = fit_duration_model([0.2, 0.5, 0.8], [3.0, 2.0, 1.0])  # slower for shorter: not a model
    assert falling is not None and (falling.slope, falling.intercept) == (0.0, 2.0)


def test_duration_model_names_its_bad_field() -> None:
    with pytest.raises(LearningError, match="DurationModel.slope must be >= 0"):
        DurationModel(intercept=1.0, slope=-1.0, low=0.5, high=2.0, demos=3)
    with pytest.raises(LearningError, match="DurationModel.intercept must be a finite number"):
        DurationModel(intercept=float("nan"), slope=1.0, low=0.5, high=2.0, demos=3)
    with pytest.raises(LearningError, match="low <= high"):
        DurationModel(intercept=1.0, slope=1.0, low=3.0, high=2.0, demos=3)
    model = DurationModel(intercept=1.0, slope=1.0, low=0.5, high=2.0, demos=3, spread=0.1)
    assert DurationModel.from_dict(model.to_dict()) == model


def test_context_duration_is_checked(lwr: ArmModel, rng: np.random.Generator) -> None:
    context = random_reach_contexts(lwr, rng, 1)[0]
    for bad in (0.0, -1.0, float("inf"), 121.0):
        with pytest.raises(PlanningError, match="PlanningContext.duration must be in"):
            dataclasses.replace(context, duration=bad)


def _teacher(
    lwr: ArmModel, planner: MotionOptimizer, theta: np.ndarray, count: int, seed: int
) -> dict[str, object]:
    """Demos of a teacher who takes 0.6 s + 2.5 s/m × distance: plans of θ at that duration,
    recorded at 100 Hz with rests, a 5 mm hand wobble and sensor noise."""
    space = ParameterSpace(lwr.joint_names)
    rng = np.random.default_rng(seed)
    demos: dict[str, object] = {}
    for i, context in enumerate(random_reach_contexts(lwr, rng, count)):
        duration = 0.6 + 2.5 * context_distance(lwr, context)
        plan = planner.solve(dataclasses.replace(context, duration=duration), space.decode(theta))
        if plan.success:
            demos[f"d{i:02d}"] = timed_joint_demo(lwr, context, plan.trajectory, duration, rng, wobble=0.005)
    return demos


def test_learned_timing_brings_the_time_aligned_error_to_the_path_error(
    lwr: ArmModel, planner: MotionOptimizer
) -> None:
    space = ParameterSpace(lwr.joint_names)
    theta_star = np.random.default_rng(3).uniform(1, 9, space.dim)
    demos = _teacher(lwr, planner, theta_star, 14, seed=3)
    keys = sorted(demos)
    train = {k: demos[k] for k in keys[:8]}
    test = {k: demos[k] for k in keys[8:]}
    evaluator = SerialEvaluator(planner)
    tuner = Tuner(
        space,
        imitation_loss(),
        evaluator,
        model=lwr,
        rng=np.random.default_rng(1),
        demos=train,  # type: ignore[arg-type]
    )
    assert tuner.durations is not None
    assert (tuner.durations.intercept, tuner.durations.slope) == pytest.approx((0.6, 2.5), rel=0.1)
    for _ in range(6):
        tuner.run_generation()
    assert tuner.best is not None
    policies = {"learned": tuner.best.theta}
    sets = {"test": test}
    kw = dict(space=space, loss=imitation_loss(), model=lwr, evaluator=evaluator)
    learned = cross_validate(policies, sets, durations=tuner.durations, **kw).row("learned", "test")  # type: ignore[arg-type]
    fixed = cross_validate(policies, sets, **kw).row("learned", "test")  # type: ignore[arg-type]
    assert learned.time_aligned_cm <= 1.5 * learned.timing_free_cm
    # the planner's fixed 2 s is what the learned timing fixes: the same θ, far off in time
    assert fixed.time_aligned_cm > 2.5 * fixed.timing_free_cm
    assert fixed.time_aligned_cm > 2.0 * learned.time_aligned_cm


def test_the_tuner_plans_every_demo_with_its_predicted_duration(
    lwr: ArmModel, planner: MotionOptimizer
) -> None:
    space = ParameterSpace(lwr.joint_names)
    demos = _teacher(lwr, planner, np.full(space.dim, 5.0), 5, seed=8)
    seen: list[PlanJob] = []

    class Spy(SerialEvaluator):
        def evaluate(self, jobs, on_result=None):  # type: ignore[no-untyped-def]
            seen.extend(jobs)
            return super().evaluate(jobs, on_result)

    for timing in ("learned", "fixed"):
        seen.clear()
        tuner = Tuner(
            space,
            imitation_loss(),
            Spy(planner),
            model=lwr,
            rng=np.random.default_rng(2),
            options=TunerOptions(timing=timing),  # type: ignore[arg-type]
            demos=demos,  # type: ignore[arg-type]
        )
        tuner.run_generation()
        assert seen
        for job in seen:
            if timing == "fixed":
                assert tuner.durations is None and job.context.duration is None
            else:
                assert tuner.durations is not None
                want = tuner.durations.duration(lwr, demos[job.demo_key].context)  # type: ignore[attr-defined]
                assert job.context.duration == want
                assert abs(want - (0.6 + 2.5 * context_distance(lwr, job.context))) < 0.1
        if timing == "learned":
            assert tuner.result().durations == tuner.durations


def test_errors_are_zero_for_the_demo_itself(lwr: ArmModel, planner: MotionOptimizer) -> None:
    space = ParameterSpace(lwr.joint_names)
    context = random_reach_contexts(lwr, np.random.default_rng(4), 1)[0]
    plan = planner.solve(dataclasses.replace(context, duration=1.7), space.decode(space.default_theta()))
    demo = timed_joint_demo(lwr, context, plan.trajectory, 1.7, np.random.default_rng(0), sensor_noise=0.0)
    assert time_aligned_error(lwr, demo, plan.trajectory, plan.dt) < 1e-3  # < 1 mm: interpolation only
    slow = planner.solve(dataclasses.replace(context, duration=2.5), space.decode(space.default_theta()))
    assert time_aligned_error(lwr, demo, slow.trajectory, slow.dt) > 0.01  # 0.8 s late is > 1 cm off
    assert timing_free_error(lwr, demo, plan.trajectory) < 0.005
