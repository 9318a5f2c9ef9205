"""Tuner: paper setup, reproducibility, checkpoints (incl. kill -9), life-long demos, failures."""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from dlmioc_ros.learning import (
    DEFAULT_FAILURE_PENALTY,
    ElbowHeight,
    FailedPlan,
    JointTrajectoryDemo,
    LearningError,
    PlanJob,
    PlannerSpec,
    ProcessPoolEvaluator,
    SerialEvaluator,
    SketchDemo,
    Tuner,
    TunerOptions,
    evaluate_policies,
    imitation_loss,
    load_checkpoint,
)
from dlmioc_ros.learning.evaluators import solve_job
from dlmioc_ros.learning.losses import CompositeLoss, KeyPointImitation, WeightedTerm
from dlmioc_ros.learning.synthetic import noisy_joint_demo, random_reach_contexts
from dlmioc_ros.planning import (
    MotionOptimizer,
    ParameterSpace,
    PlannerOptions,
    PlanningContext,
    PlanningError,
    PositionGoal,
)
from dlmioc_ros.robot import default_lwr_model

HORIZON = 10
OPTIONS = PlannerOptions(horizon=HORIZON, duration=1.5)
EXPOSED = (
    "joint_velocity/lwr_a1_joint",
    "joint_velocity/lwr_a2_joint",
    "task_velocity",
    "posture",
    "cylinder_radial",
)


def build_problem(seed: int = 3, demos: int = 3):
    """A small recovery problem: model, serial evaluator, 5-D space, noisy demos of a hidden θ*."""
    model = default_lwr_model()
    evaluator = SerialEvaluator(MotionOptimizer(model, OPTIONS))
    space = ParameterSpace(model.joint_names, exposed=EXPOSED)
    rng = np.random.default_rng(seed)
    contexts = random_reach_contexts(model, rng, demos)
    theta_star = rng.uniform(1.0, 9.0, space.dim)
    results = evaluator.evaluate([PlanJob("c", 0, c, theta_star, space.decode(theta_star)) for c in contexts])
    assert all(r.success for r in results)
    demo_list = [
        noisy_joint_demo(model, c, r.trajectory, rng, key_point_noise=0.01) for c, r in zip(contexts, results)
    ]
    return model, evaluator, space, demo_list, theta_star


@pytest.fixture(scope="module")
def problem():
    return build_problem()


def make_tuner(problem, seed: int, **kwargs) -> Tuner:
    model, evaluator, space, demos, _ = problem
    options = kwargs.pop("options", TunerOptions(population_size=6))
    return Tuner(
        space,
        imitation_loss(),
        evaluator,
        model=model,
        rng=np.random.default_rng(seed),
        options=options,
        demos=kwargs.pop("demos", demos),
        **kwargs,
    )


def losses_of(history):
    return [
        (r.best_loss, r.median_loss, r.best_so_far, r.evaluations, r.failed_plans, r.sigma) for r in history
    ]


# ---------------------------------------------------------------------- paper setup
def test_initial_distribution_follows_the_paper(problem):
    space = problem[2]
    tuner = make_tuner(problem, 11, options=TunerOptions(domain=(0.0, 5.0)))
    x0 = np.random.default_rng(11).uniform(0.0, 5.0, space.dim)  # first draw of the tuner's Generator
    np.testing.assert_array_equal(tuner.es.mean, x0)
    assert tuner.es.sigma0 == pytest.approx(1.0)  # range / 5
    # Identity up to pycma's 1e-4 eigenvalue spread that keeps np.linalg.eigh away from ties.
    np.testing.assert_allclose(tuner.es.sm.C, np.eye(space.dim), rtol=2e-4, atol=0)
    assert tuner.es.popsize == 4 + int(3 * math.log(space.dim))  # Hansen's default λ


def test_options_are_validated():
    with pytest.raises(LearningError, match="domain"):
        TunerOptions(domain=(1.0, 1.0))
    with pytest.raises(LearningError, match=r"must not set \['seed'\]"):
        TunerOptions(cma_options={"seed": 3})
    with pytest.raises(LearningError, match="restarts"):
        TunerOptions(restarts="sometimes")  # type: ignore[arg-type]
    with pytest.raises(LearningError, match="population_size"):
        TunerOptions(population_size=1)


# ---------------------------------------------------------------------- reproducibility
def test_seeded_runs_are_reproducible_and_ignore_global_numpy_state(problem, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    a = make_tuner(problem, 5)
    b = make_tuner(problem, 5)
    c = make_tuner(problem, 6)
    for _ in range(3):
        a.run_generation()
        np.random.seed(0)  # someone else's global seeding must not change our run
        np.random.standard_normal(100)
        b.run_generation()
        c.run_generation()
    assert losses_of(a.history) == losses_of(b.history)
    np.testing.assert_array_equal(a.best.theta, b.best.theta)
    np.testing.assert_array_equal(a.es.mean, b.es.mean)
    assert losses_of(a.history) != losses_of(c.history)
    assert os.listdir(tmp_path) == []  # pycma wrote no outcmaes/ logs and read no signals file


def test_checkpoint_resume_continues_to_the_same_result(problem, tmp_path):
    model, evaluator = problem[0], problem[1]
    reference = make_tuner(problem, 8).run(max_generations=5)

    path = tmp_path / "tuner.ckpt"
    first = make_tuner(problem, 8, checkpoint=path)
    first.run(max_generations=2)
    del first
    second = Tuner.resume(path, model=model, evaluator=evaluator)
    assert second.generation == 2 and len(second.history) == 2
    asked = second.ask()  # killed after ask, before tell: the candidates are in the checkpoint
    del second
    third = Tuner.resume(path, model=model, evaluator=evaluator)
    assert third.pending is not None
    np.testing.assert_array_equal(np.array(third.ask()), np.array(asked))
    resumed = third.run(max_generations=5)

    assert losses_of(resumed.history) == losses_of(reference.history)
    np.testing.assert_array_equal(resumed.theta, reference.theta)
    assert resumed.evaluations == reference.evaluations == 5 * (6 + 1) * 3  # + the anchor plans of the mean
    assert [p.name for p in tmp_path.iterdir()] == ["tuner.ckpt"]  # no temp files left behind


_KILL_SCRIPT = """
import {module} as t
tuner = t.make_tuner(t.build_problem(), 21, checkpoint={path!r})
print("ready", flush=True)
tuner.run(max_generations=1000)
"""


def test_a_killed_tuner_loses_at_most_the_generation_in_flight(problem, tmp_path):
    path = tmp_path / "killed.ckpt"
    script = _KILL_SCRIPT.format(module=Path(__file__).stem, path=str(path))
    here = Path(__file__).resolve().parent  # tests/learning: the child imports this module ...
    tests, root = here.parent, here.parents[1]  # ... the tests' helpers and the repository's packages
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(here), str(tests), str(root)]))
    proc = subprocess.Popen(
        [sys.executable, "-c", script], env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE
    )
    try:
        deadline = time.monotonic() + 60
        generation = 0
        while time.monotonic() < deadline and generation < 3:
            time.sleep(0.05)
            if path.exists():
                generation = load_checkpoint(path)["generation"]
            assert proc.poll() is None, proc.stderr.read().decode()
        assert generation >= 3, "the tuner subprocess made no progress"
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == -signal.SIGKILL
    model, evaluator = problem[0], problem[1]
    resumed = Tuner.resume(path, model=model, evaluator=evaluator)
    done = resumed.generation
    assert done >= 3 and len(resumed.history) == done
    target = done + 2
    result = resumed.run(max_generations=target)
    reference = make_tuner(problem, 21).run(max_generations=target)
    assert losses_of(result.history) == losses_of(reference.history)
    np.testing.assert_array_equal(result.theta, reference.theta)


# ---------------------------------------------------------------------- life-long learning
def test_demos_can_be_added_and_removed_between_generations(problem):
    model, _, _, demos, _ = problem
    tuner = make_tuner(problem, 4, demos=demos[:2])
    assert list(tuner.demos) == ["demo000", "demo001"]
    first = tuner.run_generation()
    assert first.demos == 2 and set(tuner.warm_starts) == {"demo000", "demo001"}
    key = tuner.add_demo(demos[2])
    assert tuner.best is None  # a new objective: the old best is not comparable
    second = tuner.run_generation()
    assert second.demos == 3 and second.epoch == first.epoch + 1
    removed = tuner.remove_demo("demo000")
    assert removed.positions.shape[1] == 7 and "demo000" not in tuner.warm_starts
    third = tuner.run_generation()
    assert third.demos == 2 and third.generation == 2
    # + the published θ re-scored on the changed demo set: a new θ must beat it there
    assert third.evaluations == (6 + 1) * (2 + 3 + 2) + 3 + 2
    assert key == "demo002" and set(tuner.demos) == {"demo001", "demo002"}
    with pytest.raises(LearningError, match="exists already"):
        tuner.add_demo(demos[0], key="demo001")


def test_the_tuner_rejects_bad_demos(problem):
    model, _, _, demos, _ = problem
    tuner = make_tuner(problem, 4, demos=demos[:1])
    bad = JointTrajectoryDemo(
        demos[0].context, demos[0].positions, joint_names=tuple(f"j{i}" for i in range(7))
    )
    with pytest.raises(LearningError, match="unknown"):
        tuner.add_demo(bad)
    only_keypoints = CompositeLoss((WeightedTerm(KeyPointImitation()),))
    strict = Tuner(
        problem[2], only_keypoints, problem[1], model=model, rng=np.random.default_rng(0), demos=demos[:1]
    )
    sketch = SketchDemo(demos[0].context, np.array([[0.5, 0.0, 0.5], [0.5, 0.2, 0.5]]))
    with pytest.raises(LearningError, match="no permanent term .* applies to a SketchDemo"):
        strict.add_demo(sketch)
    assert len(strict.demos) == 1


def test_temporary_advice_decays_and_is_dropped(problem):
    tuner = make_tuner(problem, 4)
    tuner.add_temporary_term(ElbowHeight(), 0.5, half_life=1.0, drop_fraction=0.3)
    records = [tuner.run_generation() for _ in range(3)]
    elbow = [r.terms.get("elbow_height") for r in records]
    assert elbow[0] is not None and elbow[1] is not None and elbow[2] is None  # 0.25 < 0.3 at generation 2
    assert records[0].best_permanent < records[0].best_loss  # advice is not part of the permanent loss
    assert "elbow_height" not in tuner.loss.names


# ---------------------------------------------------------------------- failures
def test_a_failed_plan_costs_the_finite_penalty_and_is_counted(problem):
    model, _, _, demos, _ = problem
    unreachable = PlanningContext(q_start=demos[0].context.q_start, goal=PositionGoal([2.5, 0.0, 0.5]))
    bad = JointTrajectoryDemo(unreachable, demos[0].positions, joint_names=demos[0].joint_names)
    tuner = make_tuner(problem, 4, demos=[demos[0], bad])
    record = tuner.run_generation()
    assert record.failed_plans == 6 + 1 and tuner.failed_plans == 7  # candidates + the mean's anchor plan
    assert math.isfinite(record.best_loss) and math.isfinite(record.median_loss)
    assert record.best_loss >= DEFAULT_FAILURE_PENALTY / 2  # mean over 2 demos, one always failing
    assert record.terms["failure"] == pytest.approx(DEFAULT_FAILURE_PENALTY / 2)
    assert "demo001" not in tuner.warm_starts  # failed plans are not used as warm starts


class _ExplodingOptimizer:
    def __init__(self, error: Exception) -> None:
        self.error = error

    def solve(self, context, weights, *, warm_start=None):
        raise self.error


def test_a_crashing_solve_becomes_a_failed_plan_but_bad_input_raises(problem):
    model, _, space, demos, _ = problem
    theta = np.full(space.dim, 5.0)
    job = PlanJob("d", 0, demos[0].context, theta, space.decode(theta))
    failed = solve_job(_ExplodingOptimizer(FloatingPointError("overflow in exp")), job)
    assert isinstance(failed, FailedPlan) and not failed.success
    assert failed.message == "FloatingPointError: overflow in exp"
    with pytest.raises(PlanningError):
        solve_job(_ExplodingOptimizer(PlanningError("theta has NaN")), job)


# ---------------------------------------------------------------------- restarts and evaluators
def test_ipop_restarts_double_the_population(problem):
    options = TunerOptions(population_size=6, restarts="ipop", max_restarts=1, cma_options={"maxiter": 2})
    tuner = make_tuner(problem, 4, options=options)
    result = tuner.run(max_generations=10)
    assert [(r.restart, r.population) for r in result.history] == [(0, 6), (0, 6), (1, 12), (1, 12)]
    assert "cma_maxiter" in result.stop


def test_process_pool_plans_match_serial_plans(problem):
    model, evaluator, space, demos, _ = problem
    rng = np.random.default_rng(2)
    jobs = []
    for i in range(4):
        theta = rng.uniform(0, 10, space.dim)
        jobs += [PlanJob(f"d{j}", i, d.context, theta, space.decode(theta)) for j, d in enumerate(demos)]
    serial = evaluator.evaluate(jobs)
    with ProcessPoolEvaluator(PlannerSpec.bundled_lwr(OPTIONS), workers=2) as pool:
        assert pool.horizon == HORIZON
        parallel = pool.evaluate(jobs)
    assert len(parallel) == len(jobs)
    for a, b in zip(serial, parallel):
        assert a.success == b.success
        np.testing.assert_array_equal(a.trajectory, b.trajectory)


def test_bipop_restarts_alternate_large_and_small_populations_by_budget(problem):
    options = TunerOptions(population_size=6, restarts="bipop", max_restarts=4, cma_options={"maxiter": 2})
    result = make_tuner(problem, 9, options=options).run(max_generations=40)
    runs: dict[int, int] = {}
    for r in result.history:
        runs.setdefault(r.restart, r.population)
    assert list(runs) == [0, 1, 2, 3, 4] and runs[0] == 6
    large = [p for k, p in runs.items() if k and p > 6]
    small = [p for k, p in runs.items() if k and p <= 6]
    assert large and small  # both regimes were used
    assert large == [6 * 2 ** (i + 1) for i in range(len(large))]  # each large run doubles λ
    budget = {"large": 0, "small": 0}
    for k, p in runs.items():  # small runs never get ahead of large runs in spent evaluations
        budget["large" if k == 0 or p > 6 else "small"] += 2 * p
    assert budget["small"] <= budget["large"] + 2 * 6


class _CountingEvaluator:
    def __init__(self, inner) -> None:
        self.inner, self.horizon, self.batches = inner, inner.horizon, []

    def evaluate(self, jobs, on_result=None):
        self.batches.append(list(jobs))
        return self.inner.evaluate(jobs, on_result=on_result)

    def close(self) -> None:
        pass


def test_anchored_warm_starts_come_from_cold_plans_of_the_cma_mean_in_one_batch(problem):
    model, evaluator, space, demos, _ = problem
    counting = _CountingEvaluator(evaluator)
    tuner = Tuner(
        space,
        imitation_loss(),
        counting,
        model=model,
        rng=np.random.default_rng(12),
        options=TunerOptions(population_size=6),
        demos=demos,
    )
    records, centres = [], []
    for _ in range(3):
        centres.append(np.abs(np.asarray(tuner.es.mean)))
        records.append(tuner.run_generation())
    assert [len(b) for b in counting.batches] == [(6 + 1) * 3] * 3  # one batch per generation
    last = counting.batches[-1]
    assert all(j.warm_start is None for j in last if j.candidate == 6)  # the mean: cold
    assert all(j.warm_start is not None for j in last if j.candidate < 6)
    np.testing.assert_array_equal(last[-1].theta, centres[-1])
    for key, demo in tuner.demos.items():
        cold = evaluator.evaluate([PlanJob(key, 0, demo.context, centres[-1], space.decode(centres[-1]))])[0]
        np.testing.assert_array_equal(tuner.warm_starts[key].trajectory, cold.trajectory)
    # The best θ is the CMA mean with the lowest cold-start loss so far.
    assert [r.best_so_far for r in records] == list(np.minimum.accumulate([r.mean_loss for r in records]))
    best_gen = int(np.argmin([r.mean_loss for r in records]))
    np.testing.assert_array_equal(tuner.best.theta, centres[best_gen])
    np.testing.assert_array_equal(records[-1].best_theta, centres[best_gen])
    chained = make_tuner(problem, 12, options=TunerOptions(population_size=6, warm_start="chained"))
    record = chained.run_generation()
    assert math.isnan(record.mean_loss) and record.best_so_far == record.best_permanent
    assert record.evaluations == 6 * 3  # no anchor plans


def test_a_temporary_demo_runs_an_advice_episode_that_moves_toward_it_and_returns(problem, tmp_path):
    model, evaluator, space, demos, _ = problem
    tuner = make_tuner(problem, 5, checkpoint=tmp_path / "t.ckpt")
    tuner.run(max_generations=4)
    # Advice: the published plan of the first context with the elbow raised in mid-motion.
    published = evaluator.evaluate(
        [PlanJob("p", 0, demos[0].context, tuner.best.theta, space.decode(tuner.best.theta))]
    )[0]
    bump = np.sin(np.linspace(0.0, np.pi, HORIZON + 1))[:, None] * np.array([0, -0.15, 0, 0.25, 0, 0, 0])
    advice = JointTrajectoryDemo(demos[0].context, published.trajectory + bump)
    before, parked_mean, epoch = tuner.best, tuner.es.mean.copy(), tuner.epoch
    key = tuner.add_temporary_demo(advice, key="advice", weight=3.0, half_life=2.0, drop_fraction=0.2)
    assert tuner.best is before and tuner.advice_episode is not None  # the permanent objective is unchanged
    # A fresh search from the published θ with a re-inflated step; the converged run is parked.
    np.testing.assert_array_equal(tuner.es.mean, before.theta)
    assert tuner.es.sigma == pytest.approx(tuner.options.advice_sigma * tuner.options.sigma0)
    tuner = Tuner.resume(tmp_path / "t.ckpt", model=model, evaluator=evaluator)
    assert tuner.temporary_demos[key].weight == 3.0 and tuner.advice_episode is not None
    own = tuner.evaluate(before.theta, {"advice": advice}).total  # the pre-advice θ on the advice

    records = [tuner.run_generation()]
    assert records[0].advice == 1 and records[0].demos == 4
    # Advice weighs a share of the permanent total: 3 × 2^-0.5 at generation 5, i.e. that × 3 demos.
    report = tuner.evaluate(tuner.best.theta)
    share = 3.0 * 2**-0.5
    assert tuner.advice_shares() == {key: pytest.approx(share)}
    permanent = [report.per_demo[k].total for k in report.per_demo if k != key]
    weighted = (sum(permanent) + 3 * share * report.per_demo[key].total) / (3 + 3 * share)
    assert report.total == pytest.approx(weighted)
    assert report.permanent == pytest.approx(
        np.mean([report.per_demo[k].permanent for k in report.per_demo if k != key])
    )
    while not records[-1].advice_ended:
        records.append(tuner.run_generation())
        assert len(records) < 10, "the advice never faded"
    during = records[:-1]
    assert [r.advice for r in records] == [1] * len(records)  # active in every generation up to the fade
    assert records[-1].advice_dropped == ("advice",) and key not in tuner.demos
    # While active the published θ is closer to the advice than the pre-advice θ was, and never
    # worse on the permanent demos than advice_max_regression (3) × the pre-advice loss.
    published_losses = [r.advice_losses[key] for r in during]
    print(
        f"advice loss: before {own:.5f}, published {published_losses}; permanent {before.loss:.5f} →",
        [r.best_so_far for r in during],
    )
    assert min(published_losses) < 0.9 * own  # as far as the regression limit lets it go here
    assert max(r.best_so_far for r in during) <= 3.0 * before.loss
    # Afterwards: exactly the pre-advice θ (advice leaves no trace, even where the episode planned
    # a θ better on the permanent demos), the parked CMA run resumed, the same objective.
    assert tuner.advice_episode is None and tuner.best is tuner.permanent_best  # (resumed: a copy)
    np.testing.assert_array_equal(tuner.best.theta, before.theta)
    assert tuner.best.loss == records[-1].best_so_far == before.loss
    np.testing.assert_array_equal(tuner.es.mean, parked_mean)
    assert tuner.epoch == epoch


def test_advice_with_a_half_life_in_seconds_fades_by_the_clock(problem):
    model, evaluator, space, demos, _ = problem
    now = [100.0]
    tuner = Tuner(
        space,
        imitation_loss(),
        evaluator,
        model=model,
        rng=np.random.default_rng(1),
        options=TunerOptions(population_size=4),
        demos=demos[1:],
        clock=lambda: now[0],
    )
    tuner.run_generation()
    key = tuner.add_temporary_demo(demos[0], weight=1.0, half_life=10.0, unit="seconds", drop_fraction=0.25)
    for _ in range(3):  # generations alone do not fade it
        assert tuner.run_generation().advice == 1
    assert tuner.advice_status()[0].remaining == pytest.approx(20.0)
    now[0] += 15.0
    assert tuner.advice_shares() == {key: pytest.approx(2**-1.5)}
    now[0] += 10.0  # 25 s: below a quarter; it fades before the next generation is planned
    record = tuner.run_generation()
    assert record.advice == 0 and record.advice_dropped == (key,) and record.advice_ended
    assert key not in tuner.demos and tuner.advice_episode is None


# ---------------------------------------------------------------------- best plans, checkpointed edits
def test_the_best_plans_are_the_plans_of_the_best_policy_and_survive_a_resume(problem, tmp_path):
    model, evaluator, space, demos, _ = problem
    counting = _CountingEvaluator(evaluator)
    path = tmp_path / "t.ckpt"
    tuner = Tuner(
        space,
        imitation_loss(),
        counting,
        model=model,
        rng=np.random.default_rng(12),
        options=TunerOptions(population_size=6),
        demos=demos,
        checkpoint=path,
    )
    assert tuner.best_plans == {}
    for _ in range(3):
        tuner.run_generation()
        batch = counting.batches[-1]
        plans = {
            job.demo_key: res for job, res in zip(batch, evaluator.evaluate(batch)) if job.candidate == 6
        }
        if tuner.best.generation == tuner.generation - 1:  # improved: the anchored mean's cold plans
            expected = {key: (res.trajectory, res.dt) for key, res in plans.items()}
    assert set(tuner.best_plans) == set(tuner.demos) == {"demo000", "demo001", "demo002"}
    for key, (trajectory, dt) in tuner.best_plans.items():
        np.testing.assert_array_equal(trajectory, expected[key][0])
        assert trajectory.shape == (HORIZON + 1, 7) and dt == expected[key][1] == pytest.approx(1.5 / HORIZON)
        np.testing.assert_array_equal(
            trajectory[0], tuner.demos[key].context.q_start
        )  # a plan starts at q_start
    resumed = Tuner.resume(path, model=model, evaluator=evaluator)
    assert set(resumed.best_plans) == set(tuner.best_plans)
    for key, (trajectory, dt) in resumed.best_plans.items():
        np.testing.assert_array_equal(trajectory, tuner.best_plans[key][0])
        assert dt == tuner.best_plans[key][1]
    resumed.remove_demo("demo000")  # a permanent demo: a new objective, no best and no best plans yet
    assert resumed.best is None and resumed.best_plans == {}


def test_a_failed_plan_of_the_best_policy_is_no_best_plan(problem):
    model, _, _, demos, _ = problem
    unreachable = PlanningContext(q_start=demos[0].context.q_start, goal=PositionGoal([2.5, 0.0, 0.5]))
    bad = JointTrajectoryDemo(unreachable, demos[0].positions, joint_names=demos[0].joint_names)
    tuner = make_tuner(problem, 4, demos=[demos[0], bad])
    tuner.run_generation()
    assert tuner.best is not None and list(tuner.best_plans) == ["demo000"]


def test_demo_and_term_changes_are_checkpointed_at_once(problem, tmp_path):
    model, evaluator, _, demos, _ = problem
    path = tmp_path / "t.ckpt"
    tuner = make_tuner(problem, 4, demos=demos[:1], checkpoint=path)

    def reopened() -> Tuner:  # what a tuner killed right now would resume with
        return Tuner.resume(path, model=model, evaluator=evaluator)

    key = tuner.add_demo(demos[1])
    assert key == "demo001" and list(reopened().demos) == ["demo000", "demo001"]
    np.testing.assert_array_equal(reopened().demos[key].positions, tuner.demos[key].positions)
    assert reopened().epoch == tuner.epoch == 2
    advice = tuner.add_temporary_demo(demos[2], key="advice", weight=2.0, half_life=4.0)
    assert (
        reopened().temporary_demos == {advice: tuner.temporary_demos[advice]} and advice in reopened().demos
    )
    tuner.remove_demo("demo000")
    assert list(reopened().demos) == ["demo001", "advice"]
    tuner.add_term(ElbowHeight(), 0.5)
    assert "elbow_height" in reopened().loss.names and reopened().epoch == 4
    tuner.remove_term("elbow_height")
    assert "elbow_height" not in reopened().loss.names and reopened().epoch == 5
    tuner.add_temporary_term(ElbowHeight(), 0.5, half_life=1.0)
    assert [t.temporary for t in reopened().loss.terms if t.name == "elbow_height"] == [True]


def test_the_result_breaks_the_best_loss_down_by_term_and_demo(problem, tmp_path):
    import yaml

    from dlmioc_ros.learning import write_results

    tuner = make_tuner(problem, 5)
    for _ in range(2):
        tuner.run_generation()
    result = tuner.result()
    demos = problem[3]
    assert sorted(result.per_demo) == sorted(tuner.demos) and len(result.per_demo) == len(demos)
    # the loss is the mean over the demos and the sum over the terms (no advice here)
    assert np.mean(list(result.per_demo.values())) == pytest.approx(result.loss, rel=1e-12)
    assert sum(result.terms.values()) == pytest.approx(result.loss, rel=1e-12)
    assert result.terms["key_points"] > 0
    document = yaml.safe_load(write_results(tmp_path, result, problem[2], plot=False)["result"].read_text())
    assert document["per_demo_loss"] == pytest.approx(dict(result.per_demo))
    assert document["loss_terms"] == pytest.approx(dict(result.terms))


# ---------------------------------------------------------------------- the validation gate
@pytest.fixture(scope="module")
def noisy_problem():
    """8 demos of θ*: the 2 validation demos (arrivals 3 and 7) clean, the 6 training demos very
    noisy, so that fitting the training noise can make the validation loss rise."""
    model = default_lwr_model()
    evaluator = SerialEvaluator(MotionOptimizer(model, OPTIONS))
    space = ParameterSpace(model.joint_names, exposed=EXPOSED)
    rng = np.random.default_rng(8)
    contexts = random_reach_contexts(model, rng, 8)
    theta_star = rng.uniform(1.0, 9.0, space.dim)
    results = evaluator.evaluate([PlanJob("c", 0, c, theta_star, space.decode(theta_star)) for c in contexts])
    demos = [
        noisy_joint_demo(model, c, r.trajectory, rng, key_point_noise=0.001 if i % 4 == 3 else 0.06)
        for i, (c, r) in enumerate(zip(contexts, results))
    ]
    return model, evaluator, space, demos, theta_star


def test_the_validation_gate_never_publishes_a_worse_validation_loss_except_for_advice(noisy_problem):
    model, evaluator, space, demos, _ = noisy_problem
    tuner = Tuner(
        space,
        imitation_loss(),
        evaluator,
        model=model,
        rng=np.random.default_rng(2),
        options=TunerOptions(population_size=6, validation_min_demos=8),
        demos=demos,
    )
    assert tuner.validation_keys == ("demo003", "demo007")
    assert tuner.training_keys == ("demo000", "demo001", "demo002", "demo004", "demo005", "demo006")
    records = [tuner.run_generation() for _ in range(8)]
    # Candidates are planned on the 6 training demos, the CMA mean on all 8.
    assert records[0].evaluations == 6 * 6 + 8
    published = [r.best_validation for r in records]
    assert all(b <= a for a, b in zip(published, published[1:])), published
    # The gate had something to block: a mean whose validation loss was worse than the published one's.
    blocked = [r for r, p in zip(records[1:], published) if r.mean_validation >= p]
    assert blocked, [(r.mean_validation, p) for r, p in zip(records[1:], published)]
    best = tuner.best
    assert best is tuner.validated and best.validation == published[-1]
    assert best.training == pytest.approx(np.mean([best.per_demo[k] for k in tuner.training_keys]))
    assert best.loss == pytest.approx(np.mean(list(best.per_demo.values())))  # all 8 permanent demos
    result = tuner.result()
    assert result.validation_demos == ("demo003", "demo007") and result.validation_loss == best.validation
    assert "validation" in result.reason or "first policy" in result.reason

    # Advice bypasses the gate while active ...
    plan = evaluator.evaluate([PlanJob("p", 0, demos[0].context, best.theta, space.decode(best.theta))])[0]
    bump = np.sin(np.linspace(0.0, np.pi, HORIZON + 1))[:, None] * np.array([0, -0.15, 0, 0.25, 0, 0, 0])
    before = tuner.validated
    key = tuner.add_temporary_demo(
        JointTrajectoryDemo(demos[0].context, plan.trajectory + bump), weight=1.0, half_life=1.0
    )
    assert tuner.validation_keys == ("demo003", "demo007")  # advice is never a validation demo
    # Under advice every candidate is planned cold on all 9 demos (so it can be published as
    # scored), but CMA is told its loss on the training demos and the advice only.
    told: list[list[float]] = []
    tell = tuner._tell
    tuner._tell = lambda values: (told.append(list(values)), tell(values))[1]  # type: ignore[method-assign]
    asked = [np.abs(c) for c in tuner.ask()]
    first = tuner.run_generation()
    fitted = {k: d for k, d in tuner.demos.items() if k not in tuner.validation_keys}
    expected, _ = evaluate_policies(
        asked,
        fitted,
        space=space,
        loss=imitation_loss(),
        model=model,
        evaluator=evaluator,
        cold=[True] * len(asked),
        demo_weights=tuner._demo_weights(first.generation),
    )
    values = [r.total for r in expected]
    matched = [v == pytest.approx(e, rel=1e-12) for v, e in zip(told[0], values)]
    # a candidate over the regression limit is ranked after all others instead
    assert all(m or v >= max(values) for m, v in zip(matched, told[0])) and any(matched), (told, values)
    assert first.evaluations - records[-1].evaluations >= len(asked) * 9
    tuner._tell = tell  # type: ignore[method-assign]
    during = [first]
    while True:
        record = tuner.run_generation()
        if record.advice_ended:
            break
        during.append(record)
        assert len(during) < 12
    assert any(r.advice_losses and not np.array_equal(r.best_theta, before.theta) for r in during)
    # ... and holds again once it has faded: the published θ validates at least as well as before.
    assert tuner.best is tuner.validated and key not in tuner.demos
    assert tuner.best.validation <= before.validation
    at_fade = tuner.best.validation
    after = [at_fade] + [tuner.run_generation().best_validation for _ in range(3)]
    assert all(b <= a for a, b in zip(after, after[1:])), after


def test_a_weak_prior_pulls_theta_toward_the_registry_defaults(problem):
    model, evaluator, space, demos, _ = problem

    def run(prior_weight: float) -> Tuner:
        tuner = Tuner(
            space,
            imitation_loss(),
            evaluator,
            model=model,
            rng=np.random.default_rng(3),
            options=TunerOptions(population_size=6, prior_weight=prior_weight),
            demos=demos,
        )
        tuner.run(max_generations=6)
        return tuner

    plain, pulled = run(0.0), run(10.0)
    default = space.default_theta()
    assert plain.prior(plain.best.theta) == 0.0
    offset = (np.abs(pulled.best.theta) - default) / 10.0
    assert pulled.prior(pulled.best.theta) == pytest.approx(10.0 * np.mean(offset**2))
    # the prior is part of what CMA minimizes: the search ends nearer the defaults ...
    assert np.linalg.norm(pulled.best.theta - default) < 0.5 * np.linalg.norm(plain.best.theta - default)
    # ... and the loss it reports stays the plain imitation loss of that θ
    assert pulled.best.training == pytest.approx(np.mean(list(pulled.best.per_demo.values())))
    assert pulled.best.loss == pulled.best.training  # 3 demos: no validation set
