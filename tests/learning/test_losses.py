"""Loss terms: zero for identical behaviour, growing with deviation; composite loss and penalties."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dlmioc_ros.learning import (
    CompositeLoss,
    ElbowHeight,
    FinalConfigurationDemo,
    FinalConfigurationImitation,
    GraspPointDemo,
    GraspPointImitation,
    JointSmoothness,
    JointTrajectoryDemo,
    KeyPointImitation,
    LearningError,
    LossReport,
    PathLength,
    PlanFeatures,
    SketchDemo,
    SketchImitation,
    WeightedTerm,
    imitation_loss,
    joint_path_rows,
    resample_path,
    symmetric_path_distance,
)
from dlmioc_ros.planning import PlanningContext, PositionGoal
from dlmioc_ros.robot import default_lwr_model

ROWS = 11
DT = 0.2


@pytest.fixture(scope="module")
def model():
    return default_lwr_model()


@pytest.fixture(scope="module")
def context(model):
    return PlanningContext(q_start=np.array(model.default_posture), goal=PositionGoal([0.5, 0.2, 0.5]))


@pytest.fixture(scope="module")
def plan(model):
    """A smooth, curved joint-space motion with ROWS rows (a stand-in for a planner result)."""
    q0 = np.array(model.default_posture)
    delta = np.array([0.8, 0.3, -0.4, -0.5, 0.2, 0.4, -0.3])
    bend = np.array([0.0, 0.3, 0.2, 0.0, -0.3, 0.0, 0.2])
    s = 0.5 - 0.5 * np.cos(np.pi * np.linspace(0.0, 1.0, ROWS))  # slow-in, slow-out timing
    return q0 + s[:, None] * delta + np.sin(np.pi * s)[:, None] * bend


def _bump(model, plan, size):
    """The plan deformed by up to ``size`` rad, growing from the start row (untouched) to the end."""
    s = np.linspace(0.0, 1.0, ROWS)
    bump = (np.sin(np.pi * s) + s)[:, None] * np.array([0, 1, 0, -1, 0, 1, 0])
    return plan + size * bump


def _demos(model, context, plan):
    ee = model.end_effector_positions(plan)
    return {
        "key_points": JointTrajectoryDemo(context, plan),
        "sketch": SketchDemo(context, ee),
        "final_configuration": FinalConfigurationDemo(context, plan[-1]),
        "grasp_point": GraspPointDemo(context, ee[-1]),
    }


TERMS = {
    "key_points": KeyPointImitation(),
    "sketch": SketchImitation(),
    "final_configuration": FinalConfigurationImitation(),
    "grasp_point": GraspPointImitation(),
}


@pytest.mark.parametrize("kind", list(TERMS))
def test_imitation_loss_is_zero_for_identical_behaviour_and_grows_with_deviation(model, context, plan, kind):
    term = TERMS[kind]
    reference = _demos(model, context, plan)[kind].reference(model, ROWS)
    assert term.applies_to(reference)
    values = [
        term.value(reference, PlanFeatures(model, _bump(model, plan, s), DT)) for s in (0.0, 0.05, 0.1, 0.2)
    ]
    assert values[0] == pytest.approx(0.0, abs=1e-12)
    assert values[1] > 1e-4 and values[1] < values[2] < values[3]


def test_imitation_terms_apply_only_to_their_demo_kind(model, context, plan):
    demos = _demos(model, context, plan)
    for kind, demo in demos.items():
        reference = demo.reference(model, ROWS)
        applies = {name for name, term in TERMS.items() if term.applies_to(reference)}
        assert applies == {kind}


def test_key_point_loss_ignores_timing_along_the_same_path_unless_asked(model, context, plan):
    # The same joint path with other timing (a pause, 5x denser sampling).
    dense = resample_path(plan, 5 * ROWS)
    paused = np.concatenate([dense[:10], np.repeat(dense[10:11], 20, axis=0), dense[10:]])
    reference = JointTrajectoryDemo(context, paused).reference(model, ROWS)
    features = PlanFeatures(model, plan, DT)
    timing_free = KeyPointImitation().value(reference, features)
    # Not exactly 0: a denser copy of a curved polyline cuts its corners differently.
    assert timing_free < 1e-5
    deviated = KeyPointImitation().value(reference, PlanFeatures(model, _bump(model, plan, 0.02), DT))
    assert deviated > 100 * timing_free
    # Compared row by row, the planner's slow-in/slow-out profile differs from equidistant rows.
    assert KeyPointImitation(timing="time").value(reference, features) > 1e-3


def test_key_point_loss_is_paper_eq8(model, context, plan):
    other = _bump(model, plan, 0.1)
    reference = JointTrajectoryDemo(context, plan).reference(model, ROWS)
    got = KeyPointImitation(timing="time").value(reference, PlanFeatures(model, other, DT))
    # Σ_{t=1..T} Σ_k ‖φ_k(q_demo,t) − φ_k(q_t)‖² with the demo resampled to equidistant rows.
    expected = np.sum(
        (model.key_point_positions(joint_path_rows(plan, ROWS))[1:] - model.key_point_positions(other)[1:])
        ** 2
    )
    assert got == pytest.approx(expected, rel=1e-12)


def _on_polyline(corners: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Points at arc-length fractions ``s`` along a polyline."""
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(corners, axis=0), axis=1))])
    return np.stack([np.interp(s * arc[-1], arc, corners[:, j]) for j in range(corners.shape[1])], axis=1)


def test_sketch_distance_is_invariant_to_sampling_density(rng):
    # One zig-zag geometry sampled with its 4 corners only, and with 400 irregularly spaced points
    # (corners included, so the geometry is the same).
    corners = np.array([[0.0, 0.0, 0.5], [0.3, 0.1, 0.5], [0.3, 0.4, 0.6], [0.6, 0.5, 0.6]])
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(corners, axis=0), axis=1))]) / 1.0
    corner_s = arc / arc[-1]
    s = np.sort(np.concatenate([corner_s, rng.uniform(0, 1, 396) ** 3]))  # bunched near the start
    dense = _on_polyline(corners, s)
    trace = np.array([[0.0, 0.05, 0.5], [0.25, 0.15, 0.55], [0.35, 0.35, 0.6], [0.6, 0.45, 0.6]])
    d_sparse = symmetric_path_distance(trace, corners)
    assert d_sparse > 0.01
    assert symmetric_path_distance(trace, dense) == pytest.approx(d_sparse, rel=1e-9)
    # The SketchDemo-based loss agrees, whatever the sketch's sampling.
    context = PlanningContext(q_start=np.zeros(7), goal=PositionGoal([0.6, 0.5, 0.6]))
    sparse_ref = SketchDemo(context, corners).reference(default_lwr_model(), ROWS)
    dense_ref = SketchDemo(context, dense).reference(default_lwr_model(), ROWS)
    np.testing.assert_allclose(
        symmetric_path_distance(trace, sparse_ref.sketch),
        symmetric_path_distance(trace, dense_ref.sketch),
        rtol=1e-9,
    )
    # A smooth curve sketched with 8 or 80 points: the same distance up to the chord error.
    t = np.linspace(0, 1, 80)
    curve = np.stack([0.5 * t, 0.2 * np.sin(np.pi * t), 0.5 + 0 * t], axis=1)
    coarse, fine = curve[::11], curve
    assert symmetric_path_distance(trace, coarse) == pytest.approx(
        symmetric_path_distance(trace, fine), rel=0.05
    )
    # Distances are to segments: a 2-point sketch of a straight line matches a densely sampled trace.
    line = np.array([[0.0, 0.0, 0.5], [0.5, 0.0, 0.5]])
    assert symmetric_path_distance(resample_path(line, 57), line) == pytest.approx(0.0, abs=1e-12)


def test_sketch_distance_is_symmetric_and_counts_uncovered_parts():
    full = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]])
    half = np.array([[0.0, 0.0, 0.0], [0.5, 0.0, 0.0]])
    # half lies on full (0 one way) but leaves 0.5 m of it uncovered (mean 0.125 m the other way).
    assert symmetric_path_distance(half, full) == pytest.approx(0.5 * (0.0 + 0.125), rel=2e-2)
    assert symmetric_path_distance(full, half) == pytest.approx(symmetric_path_distance(half, full), rel=1e-9)


def test_objective_terms_measure_what_they_say(model, plan):
    straight = PlanFeatures(model, plan, DT)
    bumped = PlanFeatures(model, _bump(model, plan, 0.3), DT)
    reference = JointTrajectoryDemo(
        PlanningContext(q_start=plan[0], goal=PositionGoal([0.5, 0.2, 0.5])), plan
    ).reference(model, ROWS)
    elbow = ElbowHeight()
    z = model.key_point_positions(plan)[:, model.key_point_names.index("lwr_elbow"), 2]
    assert elbow.value(reference, straight) == pytest.approx(float(np.mean(z)))
    assert ElbowHeight(reference_height=0.5).value(reference, straight) == pytest.approx(
        float(np.mean(z)) - 0.5
    )
    ee = model.end_effector_positions(plan)
    assert PathLength().value(reference, straight) == pytest.approx(
        float(np.sum(np.linalg.norm(np.diff(ee, axis=0), axis=1)))
    )
    assert PathLength().value(reference, bumped) > PathLength().value(reference, straight)
    assert PathLength("joints").value(reference, bumped) > PathLength("joints").value(reference, straight)
    # A constant-velocity motion has no acceleration or jerk; the slow-in/slow-out one has.
    linear = PlanFeatures(model, plan[0] + np.linspace(0, 1, ROWS)[:, None] * (plan[-1] - plan[0]), DT)
    for order in (2, 3):
        assert JointSmoothness(order).value(reference, linear) == pytest.approx(0.0, abs=1e-9)
        assert JointSmoothness(order).value(reference, straight) > 0.1
    v = np.diff(linear.trajectory, axis=0) / DT
    assert JointSmoothness(1).value(reference, linear) == pytest.approx(float(np.sum(v**2) * DT))
    with pytest.raises(LearningError, match="order"):
        JointSmoothness(4)
    with pytest.raises(LearningError, match="not a key point"):
        ElbowHeight("nose").value(reference, straight)


def _evaluate(loss, reference, model, trajectory, success=True, generation=0):
    return loss.evaluate(
        reference, model=model, trajectory=trajectory, dt=DT, success=success, generation=generation
    )


def test_failed_plans_cost_a_finite_penalty_and_are_flagged(model, context, plan):
    loss = imitation_loss(failure_penalty=100.0)
    reference = JointTrajectoryDemo(context, plan).reference(model, ROWS)
    other = _bump(model, plan, 0.1)
    ok = _evaluate(loss, reference, model, other)
    failed = _evaluate(loss, reference, model, other, success=False)
    assert not ok.failed and failed.failed
    assert failed.total == pytest.approx(100.0 + ok.total)  # the returned trajectory still ranks failures
    assert failed.terms["failure"] == 100.0
    nan = other.copy()
    nan[3, 2] = np.nan
    for bad in (None, nan):
        result = _evaluate(loss, reference, model, bad, success=True)
        assert result.failed and result.total == 200.0 and math.isfinite(result.total)
    with pytest.raises(LearningError, match=r"shape \(5, 7\), the demo reference expects 11 rows"):
        _evaluate(loss, reference, model, other[:5])
    report = LossReport.combine({"a": ok, "b": failed, "c": _evaluate(loss, reference, model, None)})
    assert report.failures == 2
    assert report.total == pytest.approx((ok.total + failed.total + 200.0) / 3)
    assert sum(report.terms.values()) == pytest.approx(report.total)


def test_composite_loss_weights_terms_and_reports_each(model, context, plan):
    loss = CompositeLoss((WeightedTerm(KeyPointImitation(), 2.0), WeightedTerm(ElbowHeight(), 0.5)))
    reference = JointTrajectoryDemo(context, plan).reference(model, ROWS)
    other = _bump(model, plan, 0.1)
    result = _evaluate(loss, reference, model, other)
    features = PlanFeatures(model, other, DT)
    assert result.raw["key_points"] == pytest.approx(KeyPointImitation().value(reference, features))
    assert result.terms["key_points"] == pytest.approx(2.0 * result.raw["key_points"])
    assert result.terms["elbow_height"] == pytest.approx(0.5 * ElbowHeight().value(reference, features))
    assert result.total == pytest.approx(sum(result.terms.values()))
    with pytest.raises(LearningError, match="unique"):
        CompositeLoss((WeightedTerm(KeyPointImitation()), WeightedTerm(KeyPointImitation(timing="time"))))
    with pytest.raises(LearningError, match="weight"):
        WeightedTerm(KeyPointImitation(), -1.0)
    with pytest.raises(LearningError, match="failure_penalty"):
        CompositeLoss((), failure_penalty=math.nan)


def test_temporary_terms_decay_with_their_half_life_and_are_dropped(model, context, plan):
    loss = imitation_loss().with_term(ElbowHeight(), 4.0, half_life=2.0, generation=10, drop_fraction=0.1)
    advice = loss.terms[-1]
    assert advice.temporary
    assert advice.weight_at(10) == 4.0
    assert advice.weight_at(12) == pytest.approx(2.0)
    assert advice.weight_at(14) == pytest.approx(1.0)
    assert advice.weight_at(16) == pytest.approx(0.5)
    assert advice.weight_at(17) == 0.0  # 4 × 2^-3.5 = 0.35 < 0.1 × 4
    reference = JointTrajectoryDemo(context, plan).reference(model, ROWS)
    other = _bump(model, plan, 0.1)
    at_12 = _evaluate(loss, reference, model, other, generation=12)
    at_20 = _evaluate(loss, reference, model, other, generation=20)
    assert at_12.terms["elbow_height"] == pytest.approx(2.0 * at_12.raw["elbow_height"])
    assert at_12.permanent == pytest.approx(at_12.terms["key_points"])  # advice is not part of it
    assert "elbow_height" not in at_20.terms
    assert loss.pruned(16).names == loss.names
    assert loss.pruned(17).names == imitation_loss().names
