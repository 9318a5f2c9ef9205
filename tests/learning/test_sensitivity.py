"""Sensitivity report: its numbers against direct finite differences, the free overall scale, the
classes and advice, the files, and what it says about bags/sample."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import yaml

from dlmioc_ros.learning import (
    LearningError,
    PlanJob,
    PlannerSpec,
    SerialEvaluator,
    evaluate_policies,
    imitation_loss,
    sensitivity_report,
    write_sensitivity,
)
from dlmioc_ros.learning.sensitivity import SCALE_NAME, entry_advice, finite_difference_steps
from dlmioc_ros.learning.synthetic import SAMPLE_BAGS_THETA, noisy_joint_demo, random_reach_contexts
from dlmioc_ros.planning import MotionOptimizer, ParameterSpace, PlannerOptions
from dlmioc_ros.robot import default_lwr_model
from dlmioc_ros.training import TrainingConfig, build_loss, default_bag_path, split_for_session
from msg_adapters.bag_demos import load_bag_demos

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
STEP = 0.5
EXPOSED = (  # the 5-D problem of test_tuner.py
    "joint_velocity/lwr_a1_joint",
    "joint_velocity/lwr_a2_joint",
    "task_velocity",
    "posture",
    "cylinder_radial",
)


class CountingEvaluator:
    """A serial evaluator that records the size of every batch."""

    def __init__(self, inner: SerialEvaluator) -> None:
        self.inner = inner
        self.horizon = inner.horizon
        self.batches: list[int] = []

    def evaluate(self, jobs, on_result=None):
        self.batches.append(len(jobs))
        return self.inner.evaluate(jobs, on_result)

    def close(self) -> None:
        self.inner.close()


@pytest.fixture(scope="module")
def problem():
    """Model, serial evaluator (horizon 10), 5-D space, 3 noisy demos of a hidden θ*, the loss."""
    model = default_lwr_model()
    evaluator = SerialEvaluator(MotionOptimizer(model, PlannerOptions(horizon=10, duration=1.5)))
    space = ParameterSpace(model.joint_names, exposed=EXPOSED)
    rng = np.random.default_rng(3)
    contexts = random_reach_contexts(model, rng, 3)
    theta_star = rng.uniform(1.0, 9.0, space.dim)
    results = evaluator.evaluate([PlanJob("c", 0, c, theta_star, space.decode(theta_star)) for c in contexts])
    assert all(r.success for r in results)
    demos = {
        f"d{i}": noisy_joint_demo(model, c, r.trajectory, rng, key_point_noise=0.01)
        for i, (c, r) in enumerate(zip(contexts, results))
    }
    return model, evaluator, space, demos, theta_star, imitation_loss()


@pytest.fixture(scope="module")
def report(problem):
    model, evaluator, space, demos, theta_star, loss = problem
    return sensitivity_report(
        theta_star, demos, space=space, loss=loss, model=model, evaluator=evaluator, step=STEP
    )


def cold_losses(problem, thetas):
    """Mean permanent loss of cold plans for each θ: the direct computation the tests compare to."""
    model, evaluator, space, demos, _, loss = problem
    reports, _ = evaluate_policies(
        thetas, demos, space=space, loss=loss, model=model, evaluator=evaluator, cold=[True] * len(thetas)
    )
    return [r.permanent for r in reports], reports


# ---------------------------------------------------------------------- numbers
def test_curvatures_and_loss_changes_match_direct_central_differences(problem, report):
    theta = problem[4]
    assert np.all(theta >= STEP)  # every entry takes the plain symmetric step
    for i, name in enumerate(problem[2].names):
        plus, minus = theta.copy(), theta.copy()
        plus[i] += STEP
        minus[i] -= STEP
        (l0, lp, lm), _ = cold_losses(problem, [theta, plus, minus])  # its own batch, 3 policies
        entry = report.entry(name)
        assert report.loss == pytest.approx(l0, rel=1e-9)
        assert entry.value == pytest.approx(theta[i])
        assert (entry.step_up, entry.step_down) == (STEP, STEP)
        assert entry.loss_up == pytest.approx(lp - l0, rel=1e-6, abs=1e-12)
        assert entry.loss_down == pytest.approx(lm - l0, rel=1e-6, abs=1e-12)
        assert entry.curvature == pytest.approx((lp - 2 * l0 + lm) / STEP**2, rel=1e-6, abs=1e-10)
        assert entry.slope == pytest.approx((lp - lm) / (2 * STEP), rel=1e-6, abs=1e-10)
        assert entry.one_unit == pytest.approx(0.5 * entry.curvature / l0)
    curvatures = [e.curvature for e in report.entries]
    for e in report.entries:
        assert e.relative_curvature == pytest.approx(e.curvature / max(curvatures))
    assert report.demos == 3 and report.failures == 0


def test_the_whole_report_is_one_evaluator_batch_of_2d_plus_3_policies(problem):
    model, evaluator, space, demos, theta, loss = problem
    counting = CountingEvaluator(evaluator)
    sensitivity_report(theta, demos, space=space, loss=loss, model=model, evaluator=counting)
    assert counting.batches == [(2 * space.dim + 3) * len(demos)]


def test_uncertainty_and_dominant_demo_follow_the_per_demo_differences(problem, report):
    theta = problem[4]
    i = problem[2].names.index("posture")
    plus, minus = theta.copy(), theta.copy()
    plus[i] += STEP
    minus[i] -= STEP
    _, reports = cold_losses(problem, [theta, plus, minus])
    keys = list(problem[3])
    per_demo = np.array([[r.per_demo[k].permanent for k in keys] for r in reports])
    slopes = (per_demo[1] - per_demo[2]) / (2 * STEP)
    curvatures = (per_demo[1] - 2 * per_demo[0] + per_demo[2]) / STEP**2
    entry = report.entry("posture")
    assert entry.curvature > 0
    assert entry.uncertainty == pytest.approx(
        np.std(slopes, ddof=1) / math.sqrt(3) / curvatures.mean(), rel=1e-5
    )
    positive = np.maximum(curvatures, 0.0)
    assert entry.dominant_demo == keys[int(np.argmax(positive))]
    assert entry.dominant_share == pytest.approx(positive.max() / positive.sum(), rel=1e-6)


def test_steps_near_zero_are_shortened_then_fold_through_zero_like_the_tuner(problem):
    model, evaluator, space, demos, theta_star, loss = problem
    theta = theta_star.copy()
    theta[0], theta[1] = 0.3, 0.05  # 0.3: low step shortened to 0.3; 0.05 < h/4: through 0
    up, down = finite_difference_steps(theta, STEP)
    np.testing.assert_array_equal(up, STEP)
    np.testing.assert_allclose(down, [0.3, STEP, STEP, STEP, STEP])
    rep = sensitivity_report(theta, demos, space=space, loss=loss, model=model, evaluator=evaluator)
    for i, low in ((0, 0.0), (1, 0.05 - STEP)):
        plus, minus = theta.copy(), theta.copy()
        plus[i] += STEP
        minus[i] = low
        (l0, lp, lm), _ = cold_losses(problem, [theta, plus, minus])
        # An independent formula: the parabola through the three points (uneven spacing).
        a, b, _ = np.polyfit([low, theta[i], theta[i] + STEP], [lm, l0, lp], 2)
        entry = rep.entry(space.names[i])
        assert entry.curvature == pytest.approx(2 * a, rel=1e-5, abs=1e-9)
        assert entry.slope == pytest.approx(2 * a * theta[i] + b, rel=1e-5, abs=1e-9)
        assert entry.loss_down == pytest.approx(lm - l0, rel=1e-6, abs=1e-12)
    # Below 0 the cost reads |θ|: the folded low point is the plan of |0.05 − h|.
    folded = theta.copy()
    folded[1] = abs(0.05 - STEP)
    (lf,), _ = cold_losses(problem, [folded])
    assert rep.entry(space.names[1]).loss_down == pytest.approx(lf - rep.loss, rel=1e-6, abs=1e-12)


def test_scale_direction_matches_a_direct_difference_and_is_not_free_when_weights_are_hidden(problem, report):
    theta = problem[4]
    norm = float(np.linalg.norm(theta))
    (l0, lp, lm), _ = cold_losses(problem, [theta, theta * (1 + STEP / norm), theta * (1 - STEP / norm)])
    scale = report.scale
    assert scale.name == SCALE_NAME and scale.value == pytest.approx(norm)
    assert scale.curvature == pytest.approx((lp - 2 * l0 + lm) / STEP**2, rel=1e-6, abs=1e-10)
    assert scale.loss_up == pytest.approx(lp - l0, rel=1e-6, abs=1e-12)
    # This space exposes 2 of 7 joint velocities: the other 5 keep raw weight 1, so scaling the
    # exposed entries changes the ratios that matter (measured: 11 % of the largest curvature).
    largest = max(e.curvature for e in report.entries)
    assert scale.curvature > 0.05 * largest and scale.classification != "free"
    statement = report.advice()[0]
    assert statement == report.scale_statement()
    assert "overall scale of θ is" in statement and "not exposed" in statement and "is free" not in statement


@pytest.fixture(scope="module")
def full_problem():
    """The default exposure (7 joint velocities + 5, d = 12), 3 noisy demos of a hidden θ*."""
    model = default_lwr_model()
    evaluator = SerialEvaluator(MotionOptimizer(model, PlannerOptions(horizon=10, duration=1.5)))
    space = ParameterSpace(model.joint_names)
    rng = np.random.default_rng(3)
    contexts = random_reach_contexts(model, rng, 3)
    theta_star = rng.uniform(1.0, 9.0, space.dim)
    results = evaluator.evaluate([PlanJob("c", 0, c, theta_star, space.decode(theta_star)) for c in contexts])
    demos = {
        f"d{i}": noisy_joint_demo(model, c, r.trajectory, rng, key_point_noise=0.01)
        for i, (c, r) in enumerate(zip(contexts, results))
    }
    return model, evaluator, space, demos, theta_star, imitation_loss()


def test_the_overall_scale_is_free_with_the_default_exposure_and_said_to_be(full_problem):
    model, evaluator, space, demos, theta, loss = full_problem
    rep = sensitivity_report(theta, demos, space=space, loss=loss, model=model, evaluator=evaluator)
    norm = float(np.linalg.norm(theta))
    (l0, lp, lm), _ = cold_losses(full_problem, [theta, theta * (1 + STEP / norm), theta * (1 - STEP / norm)])
    assert rep.scale.curvature == pytest.approx((lp - 2 * l0 + lm) / STEP**2, rel=1e-6, abs=1e-10)
    largest = max(e.curvature for e in rep.entries)
    # Not exactly 0: accelerations and the joint-limit penalty keep their raw weights (measured 0.2 %).
    assert abs(rep.scale.curvature) < 0.01 * largest
    assert abs(rep.scale.one_unit) < rep.free_threshold and rep.scale.classification == "free"
    assert rep.advice()[0].startswith("the overall scale of θ is free: the plans depend on the ratios")
    assert rep.to_dict()["overall_scale"]["class"] == "free"
    assert rep.entry("posture").classification == "free"  # measured: 0.039 % per unit


# ---------------------------------------------------------------------- classes and advice
def test_classes_follow_the_documented_thresholds(problem, report):
    for e in report.entries:
        if e.curvature <= 0 or e.one_unit < report.free_threshold:
            assert e.classification == "free"
        elif e.one_unit >= report.determined_threshold:
            assert e.classification == "determined"
        else:
            assert e.classification == "weak"
    assert set(report.determined) | set(report.weakly_determined) == set(report.names)
    assert report.determined  # the imitation loss of 3 noisy demos determines some entry
    # Thresholds move the classes: all determined at a tiny bar, none at a huge one.
    model, evaluator, space, demos, theta, loss = problem
    kwargs = dict(space=space, loss=loss, model=model, evaluator=evaluator)
    strict = sensitivity_report(theta, demos, free_threshold=1e3, determined_threshold=1e3, **kwargs)
    assert strict.determined == () and set(strict.named("free")) == set(report.names)
    with pytest.raises(LearningError, match="thresholds"):
        sensitivity_report(theta, demos, free_threshold=0.2, determined_threshold=0.1, **kwargs)
    with pytest.raises(LearningError, match="step"):
        sensitivity_report(theta, demos, step=0.0, **kwargs)
    with pytest.raises(LearningError, match="theta"):
        sensitivity_report(theta[:2], demos, **kwargs)


def test_advice_names_every_weak_entry_with_what_to_demonstrate(report):
    lines = report.advice()
    assert "overall scale" in lines[0] and "ratios" in lines[0]
    assert report.weakly_determined  # this θ leaves some entry weak or free
    for name in report.weakly_determined:
        line = next(line for line in lines if line.startswith(f"{name} is "))
        assert "determined by these demos" in line and line.endswith("add " + entry_advice(name))
    for name in report.determined:
        assert not any(line.startswith(f"{name} is not") for line in lines)


def test_entry_advice_maps_each_family_to_a_kind_of_demo():
    assert "start and goal posture" in entry_advice("posture")
    assert "goal posture" in entry_advice("terminal_posture")
    assert "move lwr_a3_joint by different amounts" in entry_advice("joint_velocity/lwr_a3_joint")
    assert "lwr_a3_joint starts and stops" in entry_advice("joint_acceleration/lwr_a3_joint")
    assert "obstacles" in entry_advice("cylinder_radial") and "obstacles" in entry_advice("cylinder_angular")
    assert "end-effector paths" in entry_advice("task_velocity")
    assert "grasp demos" in entry_advice("grasp_axis") and "grasp demos" in entry_advice(
        "grasp_surface/width"
    )
    assert "joint limits" in entry_advice("joint_limit")


# ---------------------------------------------------------------------- files
def test_write_sensitivity_writes_yaml_png_and_the_result_section(tmp_path, report):
    (tmp_path / "result.yaml").write_text(yaml.safe_dump({"loss": 0.5, "theta": {"posture": 3.0}}))
    paths = write_sensitivity(tmp_path, report)
    assert set(paths) == {"sensitivity", "sensitivity_plot", "result"}
    assert paths["sensitivity_plot"].read_bytes().startswith(PNG_MAGIC)
    document = yaml.safe_load(paths["sensitivity"].read_text())
    assert document == yaml.safe_load(yaml.safe_dump(report.to_dict(), allow_unicode=True))
    assert [e["name"] for e in document["entries"]] == list(report.names)
    assert document["weakly_determined"] + document["free"] == list(report.weakly_determined)
    assert document["entries"][0]["curvature"] == pytest.approx(report.entries[0].curvature)
    assert document["overall_scale"]["statement"] == report.scale_statement()
    result = yaml.safe_load((tmp_path / "result.yaml").read_text())
    assert result["loss"] == 0.5 and result["theta"] == {"posture": 3.0}  # the rest is kept
    assert result["sensitivity"] == document
    # JSON results get the section too; without a result file none is created.
    (tmp_path / "json").mkdir()
    (tmp_path / "json" / "result.json").write_text(json.dumps({"loss": 0.5}))
    write_sensitivity(tmp_path / "json", report, result_file="result.json", plot=False)
    assert json.loads((tmp_path / "json" / "result.json").read_text())["sensitivity"]["demos"] == 3
    assert not (tmp_path / "json" / "sensitivity.png").exists()
    paths = write_sensitivity(tmp_path / "bare", report)
    assert "result" not in paths and not (tmp_path / "bare" / "result.yaml").exists()


# ---------------------------------------------------------------------- bags/sample
def test_sample_bags_report_names_the_posture_entries_as_undetermined():
    """At the sample bags' hidden teacher θ, on the session's training split (8 demos, horizon 20):
    the velocity-shaping entries are determined, posture and terminal posture are not (moving
    either by one unit changes the loss by well under 1 %), nor is the overall scale."""
    spec = PlannerSpec.bundled_lwr(PlannerOptions(horizon=20, duration=2.0))
    model = spec.build_model()
    space = ParameterSpace(model.joint_names)
    demos, errors = load_bag_demos([default_bag_path()], model)
    assert not errors and len(demos) == 10
    config = TrainingConfig()
    train, _ = split_for_session(config, demos)
    theta = np.array([SAMPLE_BAGS_THETA[n] for n in space.names])
    evaluator = SerialEvaluator(spec.build_optimizer())
    loss = build_loss(config, model)
    rep = sensitivity_report(theta, train, space=space, loss=loss, model=model, evaluator=evaluator)
    assert rep.demos == 8 and rep.failures == 0
    assert rep.loss == pytest.approx(0.0119, rel=0.05)  # measured 0.01193: about the demos' 1 cm noise floor
    assert {"task_velocity", "joint_velocity/lwr_a2_joint", "cylinder_radial"} <= set(rep.determined)
    assert max(rep.entries, key=lambda e: e.curvature).name == "task_velocity"
    for name in ("posture", "terminal_posture"):
        assert name in rep.weakly_determined and rep.entry(name).classification == "free"
        assert 0 < rep.entry(name).one_unit < 0.005  # measured: 0.14 % and 0.23 %
    assert rep.entry("posture").uncertainty > 2.0  # measured ± 4.2 units: it drifts (issue 13)
    assert abs(rep.scale.curvature) < 1e-3 * rep.entry("task_velocity").curvature  # measured 1.7e-4
    lines = rep.advice()
    assert lines[0].startswith("the overall scale of θ is free")
    assert any(
        line.startswith("posture is not determined by these demos") and "start and goal posture" in line
        for line in lines
    )
    # One entry checked against a direct finite difference on the real demos.
    i = space.names.index("task_velocity")
    plus, minus = theta.copy(), theta.copy()
    plus[i] += STEP
    minus[i] -= STEP
    reports, _ = evaluate_policies(
        [theta, plus, minus], train, space=space, loss=loss, model=model, evaluator=evaluator, cold=[True] * 3
    )
    l0, lp, lm = (r.permanent for r in reports)
    assert rep.entry("task_velocity").curvature == pytest.approx((lp - 2 * l0 + lm) / STEP**2, rel=1e-6)
