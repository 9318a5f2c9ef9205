"""Demonstrations: validation with clear errors, joint order by name, equidistant resampling."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from dlmioc_ros.learning import (
    FinalConfigurationDemo,
    GraspPointDemo,
    JointTrajectoryDemo,
    LearningError,
    SketchDemo,
    path_length,
    resample_path,
)
from dlmioc_ros.planning import GraspObject, PlanningContext, PositionGoal
from dlmioc_ros.robot import default_lwr_model


@pytest.fixture(scope="module")
def model():
    return default_lwr_model()


@pytest.fixture(scope="module")
def context(model):
    return PlanningContext(q_start=np.array(model.default_posture), goal=PositionGoal([0.5, 0.2, 0.5]))


def _joint_path(model, rows: int) -> np.ndarray:
    q0 = np.array(model.default_posture)
    q1 = q0 + np.array([0.6, 0.3, -0.4, -0.5, 0.2, 0.4, -0.3])
    s = np.linspace(0.0, 1.0, rows)[:, None]
    return q0 + s * (q1 - q0)


# ---------------------------------------------------------------------- resampling
def test_resample_path_is_equidistant_in_arc_length_and_keeps_ends(rng):
    # Uneven sampling of an L-shaped path: 3 points on the first leg, 40 on the second.
    leg1 = np.stack([np.linspace(0, 1, 3), np.zeros(3)], axis=1)
    leg2 = np.stack([np.ones(40), np.linspace(0, 2, 40)], axis=1)[1:]
    points = np.concatenate([leg1, leg2])
    out = resample_path(points, 7)
    steps = np.linalg.norm(np.diff(out, axis=0), axis=1)
    assert out.shape == (7, 2)
    np.testing.assert_allclose(out[0], points[0])
    np.testing.assert_allclose(out[-1], points[-1])
    np.testing.assert_allclose(steps, 0.5, atol=1e-12)  # length 3 in 6 steps (none cuts the corner)


def test_resample_path_ignores_pauses_and_handles_a_standstill():
    points = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 0.0], [1.0, 0.0], [2.0, 0.0]])
    np.testing.assert_allclose(resample_path(points, 5)[:, 0], [0.0, 0.5, 1.0, 1.5, 2.0])
    still = resample_path(np.ones((4, 3)), 6)
    np.testing.assert_array_equal(still, np.ones((6, 3)))


def test_path_length():
    assert path_length(np.array([[0.0, 0.0], [3.0, 4.0], [3.0, 5.0]])) == pytest.approx(6.0)


# ---------------------------------------------------------------------- joint order
def test_joint_demo_is_reordered_by_name_into_model_order(model, context, rng):
    q = _joint_path(model, 30)
    order = rng.permutation(model.n_joints)
    demo = JointTrajectoryDemo(context, q[:, order], joint_names=[model.joint_names[i] for i in order])
    conformed = demo.conform(model)
    assert conformed.joint_names == model.joint_names
    np.testing.assert_array_equal(conformed.positions, q)
    ref = demo.reference(model, 11)
    assert ref.joint_trajectory.shape == (11, 7) and ref.key_points.shape == (11, 6, 3)
    np.testing.assert_allclose(ref.joint_trajectory, resample_path(q, 11))


def test_final_configuration_demo_is_reordered_by_name(model, context):
    q = np.array(model.default_posture) + 0.1 * np.arange(7)
    names = list(reversed(model.joint_names))
    demo = FinalConfigurationDemo(context, q[::-1], joint_names=names)
    np.testing.assert_allclose(demo.conform(model).positions, q)
    np.testing.assert_allclose(demo.reference(model, 11).final_key_points, model.key_point_positions(q))


def test_demos_are_frozen_with_read_only_arrays(model, context):
    demo = JointTrajectoryDemo(context, _joint_path(model, 5))
    with pytest.raises(dataclasses.FrozenInstanceError):
        demo.positions = np.zeros((5, 7))  # type: ignore[misc]
    with pytest.raises(ValueError):
        demo.positions[0, 0] = 1.0


# ---------------------------------------------------------------------- bad demos
def test_bad_joint_demos_are_rejected_naming_the_problem(model, context):
    good = _joint_path(model, 10)
    nan = good.copy()
    nan[4, 2] = np.nan
    with pytest.raises(LearningError, match=r"NaN or inf in rows \[4\]"):
        JointTrajectoryDemo(context, nan)
    with pytest.raises(LearningError, match="at least 2 points, got 1"):
        JointTrajectoryDemo(context, good[:1])
    with pytest.raises(LearningError, match=r"shape \(M, n\), got \(10,\)"):
        JointTrajectoryDemo(context, good[:, 0])
    with pytest.raises(LearningError, match="3 names for 7 columns"):
        JointTrajectoryDemo(context, good, joint_names=("a", "b", "c"))
    with pytest.raises(LearningError, match="duplicates"):
        JointTrajectoryDemo(context, good, joint_names=model.joint_names[:6] + model.joint_names[:1])
    with pytest.raises(LearningError, match="6 joints but the model has 7"):
        JointTrajectoryDemo(context, good[:, :6]).conform(model)
    names = list(model.joint_names)
    names[3] = "elbow_typo"
    with pytest.raises(LearningError, match=r"unknown \['elbow_typo'\], missing \['lwr_a4_joint'\]"):
        JointTrajectoryDemo(context, good, joint_names=names).conform(model)
    with pytest.raises(LearningError, match="must be a PlanningContext"):
        JointTrajectoryDemo("kitchen", good)  # type: ignore[arg-type]


def test_joint_limits_are_checked_with_a_tolerance(model, context):
    q = _joint_path(model, 10)
    q[6, 1] = model.upper[1] + 0.03  # sensor overshoot within the default 0.05 rad
    JointTrajectoryDemo(context, q).conform(model)
    q[6, 1] = model.upper[1] + 0.2
    with pytest.raises(
        LearningError, match=r"outside the joint limits of lwr_a2_joint by 0\.2000 rad at sample 6"
    ):
        JointTrajectoryDemo(context, q).conform(model)
    with pytest.raises(LearningError, match="lwr_a2_joint"):
        JointTrajectoryDemo(context, q).reference(model, 11)
    q_deg = np.degrees(_joint_path(model, 10))  # a demo in degrees
    with pytest.raises(LearningError, match="outside the joint limits"):
        JointTrajectoryDemo(context, q_deg).conform(model, limit_tolerance=0.0)


def test_bad_sketch_final_and_grasp_demos_are_rejected(model, context):
    with pytest.raises(LearningError, match=r"shape \(M, 3\), got \(4, 2\)"):
        SketchDemo(context, np.zeros((4, 2)))
    with pytest.raises(LearningError, match="at least 2 points"):
        SketchDemo(context, np.zeros((1, 3)))
    with pytest.raises(LearningError, match="zero length"):
        SketchDemo(context, np.ones((5, 3)))
    with pytest.raises(LearningError, match="NaN"):
        SketchDemo(context, [[0, 0, 0], [np.inf, 0, 0]])
    with pytest.raises(LearningError, match="model has 7"):
        FinalConfigurationDemo(context, np.zeros(6)).conform(model)
    with pytest.raises(LearningError, match="outside the joint limits of lwr_a1_joint"):
        FinalConfigurationDemo(context, [4.0, 0, 0, 0, 0, 0, 0]).conform(model)
    with pytest.raises(LearningError, match=r"shape \(3,\), got \(2,\)"):
        GraspPointDemo(context, [0.1, 0.2])
    with pytest.raises(LearningError, match="NaN"):
        GraspPointDemo(context, [0.1, np.nan, 0.2])
    short = PlanningContext(q_start=np.zeros(6), goal=PositionGoal([0.5, 0.2, 0.5]))
    with pytest.raises(LearningError, match=r"q_start has shape \(6,\), the model has 7"):
        SketchDemo(short, np.eye(3)).conform(model)
    assert issubclass(LearningError, ValueError)


def test_a_grasp_point_must_lie_on_the_context_object(model):
    bottle = GraspObject(
        base=[0.6, 0.0, 0.2],
        axis=[0, 0, 1],
        height=0.3,
        profile_heights=[0.0, 0.1, 0.2, 0.3],
        profile_radii=[0.04, 0.05, 0.03, 0.02],
        center_of_mass_height=0.12,
    )
    context = PlanningContext(q_start=np.array(model.default_posture), goal=None, grasp_object=bottle)
    demo = GraspPointDemo(context, [0.6, 0.05, 0.35])
    np.testing.assert_array_equal(demo.reference(model, 11).grasp_point, [0.6, 0.05, 0.35])
    with pytest.raises(
        LearningError, match=r"not on the grasp object: height 0\.150 m .* 0\.300 m from the axis"
    ):
        GraspPointDemo(context, [0.6, 0.3, 0.35]).conform(model)
    with pytest.raises(LearningError, match="height 1.150 m"):
        GraspPointDemo(context, [0.6, 0.0, 1.35]).conform(model)  # centimetres taken for metres


def test_synthetic_demos_have_the_requested_key_point_noise(model, rng):
    from dlmioc_ros.learning.synthetic import (
        noisy_final_configuration_demo,
        noisy_joint_demo,
        random_reach_contexts,
    )

    (context,) = random_reach_contexts(model, rng, 1)
    plan = _joint_path(model, 21)
    demo = noisy_joint_demo(model, context, plan, rng, key_point_noise=0.02)
    assert demo.positions.shape == (63, 7) and set(demo.joint_names) == set(model.joint_names)
    q = demo.conform(model).positions
    shift = model.key_point_positions(q) - model.key_point_positions(resample_path(plan, 63))
    assert np.sqrt(np.mean(np.sum(shift**2, axis=2))) == pytest.approx(0.02, rel=0.05)
    final = noisy_final_configuration_demo(model, context, plan, rng, key_point_noise=0.02)
    moved = model.key_point_positions(final.positions) - model.key_point_positions(plan[-1])
    assert np.sqrt(np.mean(np.sum(moved**2, axis=1))) == pytest.approx(0.02, rel=0.05)
    obstacle = context.obstacles[0]
    start_points = model.key_point_positions(context.q_start)
    assert (
        np.min(
            np.linalg.norm(start_points - obstacle.center, axis=1) - obstacle.radius - model.key_point_radii
        )
        > 0.05
    )
