"""MotionOptimizer on the bundled LWR: goals, limits, obstacles, weights, warm starts, bad input;
ParameterSpace and PlannerOptions validation."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from dlmioc_ros.planning import (
    CostWeights,
    Cylinder,
    JointGoal,
    MotionOptimizer,
    ParameterSpace,
    PlannerOptions,
    PlanningContext,
    PlanningError,
    PositionGoal,
    Sphere,
    parameter_registry,
)
from dlmioc_ros.planning.geometry import signed_distance
from dlmioc_ros.robot import (
    LWR_DEFAULT_POSTURE,
    RobotModelError,
    default_lwr_barrett_model,
    default_lwr_model,
)

T = 20
Q_START = np.array(LWR_DEFAULT_POSTURE)
GOAL = np.array([0.45, 0.45, 0.35])
# In the way of the obstacle-free plan (which passes 9 cm inside it, see test below).
SPHERE = Sphere(center=[0.6, 0.25, 0.45], radius=0.08)
# A pole from the floor to 0.6 m in the path of the fingertip (the plan passes its mantle) and a
# bar tilted 55° from vertical whose lower cap rim the palm has to clear.
POLE = Cylinder(center=[0.64, 0.24, 0.3], axis=[0.0, 0.0, 1.0], radius=0.04, half_length=0.3)
TILTED = Cylinder(center=[0.6, 0.25, 0.45], axis=[1.0, -1.0, 1.0], radius=0.04, half_length=0.12)
FAILURE_TIME = 1.0  # input failures answer at once: this only guards against a hang


@pytest.fixture(scope="module")
def arm():
    return default_lwr_model()


@pytest.fixture(scope="module")
def options():
    return PlannerOptions(horizon=T)


@pytest.fixture(scope="module")
def optimizer(arm, options):
    return MotionOptimizer(arm, options)


@pytest.fixture(scope="module")
def space(arm):
    return ParameterSpace(arm.joint_names)


@pytest.fixture(scope="module")
def weights(space):
    return space.decode(np.full(space.dim, 5.0))


def palm_pose(arm, q):
    p, R, _ = arm.frame_pose(q, "lwr_palm")
    return p[0], R[0]


def key_point_clearance(arm, trajectory, obstacle) -> float:
    return float(np.min(key_point_clearances(arm, trajectory, obstacle)))


def constrained_configurations(trajectory, samples: int = 1) -> np.ndarray:
    """q_1..q_T and the interval samples between them: where the obstacle constraints hold."""
    Q = np.asarray(trajectory)
    between = [(1 - s) * Q[:-1] + s * Q[1:] for s in np.arange(1, samples + 1) / (samples + 1)]
    return np.concatenate([Q[1:], *between])


def key_point_clearances(arm, trajectory, obstacle) -> np.ndarray:
    """(K,) smallest clearance of each key-point sphere to ``obstacle`` over the trajectory."""
    X = arm.key_point_positions(trajectory)
    return np.min(signed_distance(X, obstacle)[0] - arm.key_point_radii, axis=0)


def limit_excess(arm, trajectory) -> float:
    """Largest joint-limit excess over the trajectory (0 inside the limits)."""
    return max(float(np.max(trajectory - arm.upper)), float(np.max(arm.lower - trajectory)), 0.0)


def assert_within_limits(arm, trajectory, tol=1e-6):
    assert np.all(trajectory >= arm.lower - tol), np.min(trajectory - arm.lower, axis=0)
    assert np.all(trajectory <= arm.upper + tol), np.min(arm.upper - trajectory, axis=0)


# ---------------------------------------------------------------------------- goals
@pytest.mark.parametrize(
    "obstacle", [SPHERE, POLE, TILTED], ids=["sphere", "vertical_pole", "tilted_cylinder"]
)
def test_position_goal_around_an_obstacle(arm, optimizer, options, weights, obstacle):
    free = optimizer.solve(PlanningContext(q_start=Q_START, goal=PositionGoal(position=GOAL)), weights)
    assert free.success
    assert key_point_clearance(arm, free.trajectory, obstacle) < -0.02  # the obstacle is in the way
    assert free.obstacle_violation == 0.0 and free.joint_limit_violation == 0.0
    assert key_point_clearance(arm, Q_START[None], obstacle) > 0.1  # the start is well clear

    res = optimizer.solve(
        PlanningContext(q_start=Q_START, goal=PositionGoal(position=GOAL), obstacles=(obstacle,)), weights
    )
    assert res.success and res.status == "converged", res.message
    assert res.trajectory.shape == (T + 1, 7)
    np.testing.assert_array_equal(res.trajectory[0], Q_START)
    assert np.linalg.norm(palm_pose(arm, res.trajectory[-1])[0] - GOAL) < 1e-3
    assert res.goal_error < 1e-3
    assert_within_limits(arm, res.trajectory)
    assert res.min_clearance >= options.obstacle_margin - 1e-3
    per_key_point = key_point_clearances(arm, res.trajectory, obstacle)
    assert per_key_point.shape == (len(arm.key_point_names),)
    assert np.all(per_key_point >= options.obstacle_margin - 1e-3), dict(
        zip(arm.key_point_names, per_key_point)
    )
    assert abs(per_key_point.min() - res.min_clearance) < 1e-12
    # The avoidance is tight: some key point rides on the margin (the constraint is active).
    assert res.min_clearance < options.obstacle_margin + 1e-3
    # Separate violations: none for the limits, at most the tolerance for the obstacle (how far a
    # key point dips into the margin on q_1..q_T and between them; q_0 is well clear), max_violation
    # the worst.
    assert res.joint_limit_violation == 0.0
    sampled = constrained_configurations(res.trajectory, options.interval_samples)
    dip = options.obstacle_margin - key_point_clearance(arm, sampled, obstacle)
    assert res.obstacle_violation == pytest.approx(max(dip, 0.0), abs=1e-12)
    assert 0.0 <= res.obstacle_violation <= options.success_tolerance
    assert res.max_violation == max(res.goal_error, res.joint_limit_violation, res.obstacle_violation)
    assert res.max_violation <= options.success_tolerance
    np.testing.assert_allclose(res.time_from_start, np.arange(T + 1) * options.duration / T)
    assert res.cost == pytest.approx(sum(res.term_costs.values()))
    assert np.all(np.isfinite(res.trajectory))


def test_pose_goal_with_orientation(arm, optimizer, weights):
    q_target = np.array([0.3, 0.4, -0.2, 1.3, 0.2, -0.4, 0.3])
    position, rotation = palm_pose(arm, q_target)
    goal = PositionGoal(position=position, orientation=rotation)
    res = optimizer.solve(PlanningContext(q_start=Q_START, goal=goal, obstacles=(SPHERE,)), weights)
    assert res.success, res.message
    p, R = palm_pose(arm, res.trajectory[-1])
    assert np.linalg.norm(p - position) < 1e-3
    assert np.linalg.norm(pin.log3(rotation.T @ R)) < 1e-3
    # The start pose is far from the goal pose: the orientation was actually achieved by the plan.
    assert np.linalg.norm(pin.log3(rotation.T @ palm_pose(arm, Q_START)[1])) > 0.3
    assert_within_limits(arm, res.trajectory)


def test_joint_goal(arm, optimizer, weights):
    q_goal = np.array([0.8, 0.2, -0.3, 1.0, 0.4, -0.8, 0.5])
    res = optimizer.solve(PlanningContext(q_start=Q_START, goal=JointGoal(positions=q_goal)), weights)
    assert res.success, res.message
    assert np.max(np.abs(res.trajectory[-1] - q_goal)) < 1e-3
    np.testing.assert_array_equal(res.trajectory[0], Q_START)
    assert_within_limits(arm, res.trajectory)


def test_reach_with_the_barrett_hand_model(options):
    hand = default_lwr_barrett_model()
    space = ParameterSpace(hand.joint_names)
    assert hand.n_joints == 11 and space.dim == 16  # 11 joint velocities + 5 shared weights
    fingers = hand.joint_indices(
        ["bh_spread_joint", "bh_f1_flex_joint", "bh_f2_flex_joint", "bh_f3_flex_joint"]
    )
    q0 = hand.default_posture
    res = MotionOptimizer(hand, options).solve(
        PlanningContext(q_start=q0, goal=PositionGoal(position=GOAL), obstacles=(SPHERE,)),
        space.decode(np.full(space.dim, 5.0)),
    )
    assert res.success and res.status == "converged", res.message
    assert res.trajectory.shape == (T + 1, 11)
    np.testing.assert_array_equal(res.trajectory[0], q0)
    assert np.linalg.norm(hand.frame_pose(res.trajectory[-1], "lwr_palm")[0][0] - GOAL) < 1e-3
    assert res.goal_error < 1e-3
    assert_within_limits(hand, res.trajectory)
    # The finger-tip spheres are kept off the sphere too.
    assert np.all(key_point_clearances(hand, res.trajectory, SPHERE) >= options.obstacle_margin - 1e-3)
    # The arm does the reaching (a1 turns ~0.48 rad); the goal does not involve the fingers, so
    # the posture terms keep them near their rest.
    assert abs(res.trajectory[-1, 0] - q0[0]) > 0.3
    assert np.max(np.abs(res.trajectory[:, fingers] - q0[fingers])) < 0.1


def test_raising_one_joint_velocity_weight_reduces_its_share(arm, optimizer, space):
    context = PlanningContext(q_start=Q_START, goal=PositionGoal(position=GOAL))
    theta = np.full(space.dim, 5.0)
    a1 = space.names.index("joint_velocity/lwr_a1_joint")
    heavy = theta.copy()
    heavy[a1] *= 20.0

    def share(res):
        motion = np.sum(np.abs(np.diff(res.trajectory, axis=0)), axis=0)
        return motion / motion.sum()

    base = optimizer.solve(context, space.decode(theta))
    stiff = optimizer.solve(context, space.decode(heavy))
    assert base.success and stiff.success
    s_base, s_stiff = share(base)[0], share(stiff)[0]
    # Reaching 45° around the base needs a1; with the default weights it carries ~1/3 of the motion.
    assert s_base > 0.2
    assert s_stiff < 0.5 * s_base, (s_base, s_stiff)
    assert np.linalg.norm(palm_pose(arm, stiff.trajectory[-1])[0] - GOAL) < 1e-3


@pytest.mark.parametrize("with_obstacle", [False, True])
def test_warm_start_converges_in_fewer_iterations(optimizer, space, with_obstacle):
    obstacles = (SPHERE,) if with_obstacle else ()
    context = PlanningContext(q_start=Q_START, goal=PositionGoal(position=GOAL), obstacles=obstacles)
    theta = np.full(space.dim, 5.0)
    previous = optimizer.solve(context, space.decode(theta))
    assert previous.warm_start is not None
    rng = np.random.default_rng(99)
    for _ in range(3):
        near = theta * (1.0 + 0.05 * rng.standard_normal(space.dim))
        cold = optimizer.solve(context, space.decode(near))
        warm = optimizer.solve(context, space.decode(near), warm_start=previous.warm_start)
        assert cold.success and warm.success
        assert warm.iterations < cold.iterations, (warm.iterations, cold.iterations)
        # Same problem, same answer (up to the solver tolerance).
        assert np.max(np.abs(warm.trajectory - cold.trajectory)) < 1e-2


def test_warm_start_of_the_same_problem_is_a_single_exact_outer_iteration(optimizer, weights):
    # Its multipliers are not "far off": no inexact first outer iteration forcing a second one,
    # and at the old solution the first step is already below the tolerance.
    context = PlanningContext(q_start=Q_START, goal=PositionGoal(position=GOAL), obstacles=(SPHERE,))
    cold = optimizer.solve(context, weights)
    again = optimizer.solve(context, weights, warm_start=cold.warm_start)
    assert again.success and again.status == "converged"
    assert (again.outer_iterations, again.iterations) == (1, 1)
    assert np.max(np.abs(again.trajectory - cold.trajectory)) < optimizer.options.step_tolerance


def test_same_input_gives_bitwise_identical_output(arm, options, weights):
    context = PlanningContext(q_start=Q_START, goal=PositionGoal(position=GOAL), obstacles=(SPHERE,))
    first = MotionOptimizer(arm, options).solve(context, weights)
    again = MotionOptimizer(arm, options).solve(context, weights)
    reused = MotionOptimizer(arm, options)
    reused.solve(
        PlanningContext(q_start=Q_START, goal=JointGoal(positions=np.zeros(7))), weights
    )  # other state
    third = reused.solve(context, weights)
    for res in (again, third):
        assert np.array_equal(res.trajectory, first.trajectory)
        assert res.iterations == first.iterations and res.cost == first.cost


# ---------------------------------------------------------------------------- bad input
def test_nan_start_is_a_planning_error():
    q = Q_START.copy()
    q[2] = np.nan
    with pytest.raises(PlanningError):
        PlanningContext(q_start=q, goal=PositionGoal(position=GOAL))
    with pytest.raises(ValueError):  # PlanningError is a ValueError
        PlanningContext(q_start=Q_START, goal=PositionGoal(position=[0.4, np.inf, 0.3]))


def test_wrong_start_length_is_a_planning_error(optimizer, weights):
    with pytest.raises(PlanningError):
        optimizer.solve(PlanningContext(q_start=np.zeros(6), goal=PositionGoal(position=GOAL)), weights)


def assert_quick_failure(res, status):
    assert res.success is False
    assert res.status == status, res.message
    assert res.solve_time < FAILURE_TIME
    assert res.message
    assert res.warm_start is None


def test_out_of_limit_start(arm, optimizer, weights):
    q = Q_START.copy()
    q[1] = arm.upper[1] + 0.05
    res = optimizer.solve(PlanningContext(q_start=q, goal=PositionGoal(position=GOAL)), weights)
    assert_quick_failure(res, "invalid_start")
    assert "lwr_a2_joint" in res.message
    np.testing.assert_array_equal(res.trajectory, np.tile(q, (T + 1, 1)))


def test_unknown_goal_frame(optimizer, weights):
    with pytest.raises((RobotModelError, ValueError)):
        optimizer.solve(
            PlanningContext(q_start=Q_START, goal=PositionGoal(position=GOAL, frame="lwr_gripper")), weights
        )


def test_unreachable_goal(optimizer, weights):
    res = optimizer.solve(
        PlanningContext(q_start=Q_START, goal=PositionGoal(position=[3.0, 0.0, 0.3])), weights
    )
    assert_quick_failure(res, "unreachable_goal")
    res = optimizer.solve(
        PlanningContext(q_start=Q_START, goal=JointGoal(positions=np.full(7, 3.1))), weights
    )
    assert_quick_failure(res, "unreachable_goal")


def test_goal_in_collision(optimizer, weights):
    goal = PositionGoal(position=SPHERE.center + [0.0, 0.0, 0.03])
    res = optimizer.solve(PlanningContext(q_start=Q_START, goal=goal, obstacles=(SPHERE,)), weights)
    assert_quick_failure(res, "goal_in_collision")
    # Outside the sphere but closer than palm radius (0.05) + margin (0.02) to its surface.
    goal = PositionGoal(position=SPHERE.center + [0.0, 0.0, SPHERE.radius + 0.06])
    res = optimizer.solve(PlanningContext(q_start=Q_START, goal=goal, obstacles=(SPHERE,)), weights)
    assert_quick_failure(res, "goal_in_collision")


def test_wrong_theta_length(space):
    with pytest.raises(PlanningError):
        space.decode(np.ones(space.dim + 1))
    with pytest.raises(PlanningError):
        space.decode(np.ones((space.dim, 1)))
    theta = np.ones(space.dim)
    theta[0] = np.nan
    with pytest.raises(PlanningError):
        space.decode(theta)


@pytest.mark.parametrize("goal", [[0.0, 0.0, 0.31], [0.02, 0.0, 0.45]], ids=["at_shoulder", "inside_column"])
def test_goal_inside_reach_but_infeasible_fails_in_time(arm, optimizer, options, weights, goal):
    # Within the reach bound, but the palm cannot get to the shoulder / into the arm's own column
    # without bending a2 / a4 / a6 past their ±120° limits.
    res = optimizer.solve(PlanningContext(q_start=Q_START, goal=PositionGoal(position=goal)), weights)
    assert res.success is False
    assert res.status not in ("unreachable_goal", "invalid_start", "goal_in_collision")
    assert res.solve_time < options.max_solve_time + 0.5
    assert res.goal_error > 0.05
    # A failed plan may trade goal error against limits; the report must cover both.
    assert res.joint_limit_violation == pytest.approx(limit_excess(arm, res.trajectory), abs=1e-12)
    assert res.obstacle_violation == 0.0  # no obstacles
    assert res.max_violation == max(res.goal_error, res.joint_limit_violation)
    p = arm.frame_pose(res.trajectory[-1], "lwr_palm")[0][0]
    assert res.goal_error == pytest.approx(float(np.max(np.abs(p - goal))), abs=1e-12)


def test_stopped_plan_reports_each_violation_separately(arm, weights):
    # One Gauss-Newton step from the IK-interpolated start: the plan still runs through the
    # sphere, and (the shoulder goal) pushes a joint past its limit — deterministic, unlike a timeout.
    opts = PlannerOptions(horizon=T, max_outer_iterations=1, max_inner_iterations=1)
    stopped = MotionOptimizer(arm, opts)
    res = stopped.solve(
        PlanningContext(q_start=Q_START, goal=PositionGoal(position=GOAL), obstacles=(SPHERE,)), weights
    )
    assert res.status == "iteration_limit" and not res.success
    dip = opts.obstacle_margin - key_point_clearance(
        arm, constrained_configurations(res.trajectory, opts.interval_samples), SPHERE
    )
    assert dip > 0.02
    assert res.obstacle_violation == pytest.approx(dip, abs=1e-12)
    assert res.joint_limit_violation == 0.0 and limit_excess(arm, res.trajectory) == 0.0
    assert res.goal_error < res.obstacle_violation  # the obstacle, not the goal, is the worst
    assert res.max_violation == res.obstacle_violation

    res = stopped.solve(
        PlanningContext(q_start=Q_START, goal=PositionGoal(position=[0.0, 0.0, 0.31])), weights
    )
    assert not res.success
    assert limit_excess(arm, res.trajectory) > 0.03
    assert res.joint_limit_violation == pytest.approx(limit_excess(arm, res.trajectory), abs=1e-12)
    assert res.obstacle_violation == 0.0
    assert res.max_violation == max(res.goal_error, res.joint_limit_violation)


def test_time_budget_is_respected(arm, weights):
    opts = PlannerOptions(horizon=T, max_solve_time=0.02)
    res = MotionOptimizer(arm, opts).solve(
        PlanningContext(q_start=Q_START, goal=PositionGoal(position=[0.0, 0.0, 0.31])), weights
    )
    assert res.success is False and res.status == "time_limit", res.status
    assert res.solve_time < 0.5


# ---------------------------------------------------------------------------- ParameterSpace
def test_decode_uses_absolute_theta_times_factor(arm, space, rng):
    theta = rng.uniform(-10.0, 10.0, space.dim)
    raw = space.raw_values(theta)
    for name, value, factor in zip(space.names, theta, space.factors):
        assert raw[name] == pytest.approx(abs(value) * factor, rel=1e-15)
        assert factor == space.registry[name].factor
    w = space.decode(theta)
    assert isinstance(w, CostWeights)
    for j, joint in enumerate(arm.joint_names):
        assert w.joint_velocity[j] == pytest.approx(
            abs(theta[space.names.index(f"joint_velocity/{joint}")]) * 0.2
        )
    assert w.task_velocity == pytest.approx(abs(theta[space.names.index("task_velocity")]) * 0.4)
    # Non-exposed entries keep their default raw weights.
    assert w.joint_limit == 100.0 and w.grasp_axis == 100.0
    np.testing.assert_allclose(w.joint_acceleration, 0.01)
    # The sign of θ does not matter.
    w_neg = space.decode(-theta)
    np.testing.assert_array_equal(w_neg.joint_velocity, w.joint_velocity)
    assert w_neg.posture == w.posture


def test_encode_decode_round_trip(arm, rng):
    names = (
        "joint_velocity/lwr_a3_joint",
        "posture",
        "grasp_surface/width",
        "joint_limit",
        "joint_acceleration/lwr_a1_joint",
    )
    space = ParameterSpace(arm.joint_names, names)
    theta = rng.uniform(0.0, 10.0, space.dim)
    raw = space.raw_values(theta)
    np.testing.assert_allclose(space.encode(raw), theta, rtol=1e-14)
    w = space.decode(theta)
    assert w.posture == pytest.approx(raw["posture"])
    assert w.grasp_surface[0] == pytest.approx(raw["grasp_surface/width"])
    # θ = 5 gives the hand-tuned raw defaults for entries with a default > 0.
    full = ParameterSpace(arm.joint_names, [s.name for s in parameter_registry(arm.joint_names)])
    default = full.default_theta()
    for name, value in zip(full.names, default):
        if full.registry[name].default_raw > 0:
            assert value == pytest.approx(5.0), name
    np.testing.assert_allclose(full.encode(full.raw_values(default)), default)


def test_parameter_space_rejects_bad_names(arm):
    with pytest.raises(PlanningError):
        ParameterSpace(arm.joint_names, ["posture", "no_such_weight"])
    with pytest.raises(PlanningError):
        ParameterSpace(arm.joint_names, ["joint_velocity/lwr_a9_joint"])
    with pytest.raises(PlanningError):
        ParameterSpace(arm.joint_names, ["posture", "posture"])
    with pytest.raises(PlanningError):
        ParameterSpace(arm.joint_names, [])
    with pytest.raises(PlanningError):
        ParameterSpace(arm.joint_names, defaults={"nope": 1.0})
    with pytest.raises(PlanningError):
        ParameterSpace(arm.joint_names, defaults={"posture": -1.0})
    with pytest.raises(PlanningError):
        ParameterSpace(arm.joint_names, defaults={"posture": float("nan")})


def test_cost_weights_reject_bad_values():
    good = dict(joint_velocity=np.ones(7), joint_acceleration=np.ones(7))
    CostWeights(**good)
    for bad in (
        dict(joint_velocity=-np.ones(7)),
        dict(joint_acceleration=np.full(7, np.nan)),
        dict(joint_acceleration=np.ones(6)),
        dict(posture=-0.1),
        dict(orientation=float("inf")),
        dict(grasp_surface=np.ones(2)),
    ):
        with pytest.raises(PlanningError):
            CostWeights(**{**good, **bad})


# ---------------------------------------------------------------------------- PlannerOptions
@pytest.mark.parametrize(
    "kwargs",
    [
        dict(horizon=0),
        dict(horizon=2),
        dict(horizon=1001),
        dict(horizon=20.0),
        dict(duration=-1.0),
        dict(duration=0.0),
        dict(duration=float("nan")),
        dict(duration=float("inf")),
        dict(joint_limit_margin=float("nan")),
        dict(joint_limit_margin=-0.1),
        dict(obstacle_margin=-0.01),
        dict(obstacle_influence=0.0),
        dict(max_solve_time=float("nan")),
        dict(penalty_growth=1.0),
        dict(penalty_growth=float("nan")),
        dict(max_outer_iterations=0),
        dict(max_inner_iterations=2.5),
        dict(orientation_axis=(0.0, 0.0, 0.0)),
        dict(orientation_direction=(1.0, 0.0)),
        dict(orientation_direction=(float("nan"), 0.0, 1.0)),
    ],
)
def test_planner_options_reject_bad_values(kwargs):
    with pytest.raises(PlanningError):
        PlannerOptions(**kwargs)


def test_planner_options_normalize_and_derive():
    opts = PlannerOptions(
        horizon=40, duration=3.0, orientation_axis=(0.0, 0.0, 2.0), task_key_points=["lwr_palm"]
    )
    assert opts.dt == pytest.approx(0.075)
    assert opts.orientation_axis == (0.0, 0.0, 1.0)
    assert opts.task_key_points == ("lwr_palm",)


# ---------------------------------------------------------------------------- edge cases
@pytest.mark.parametrize("selection", ["collision_key_points", "task_key_points"])
def test_empty_key_point_selection_is_handled(arm, weights, selection):
    opts = PlannerOptions(horizon=T, **{selection: ()})
    context = PlanningContext(q_start=Q_START, goal=PositionGoal(position=GOAL), obstacles=(SPHERE,))
    res = MotionOptimizer(arm, opts).solve(context, weights)
    assert res.success


def test_start_in_collision_is_not_a_success(arm, optimizer, options, weights):
    blocking = Sphere(center=[0.7, 0.0, 0.5], radius=0.08)  # around the forearm/wrist at q_start
    assert key_point_clearance(arm, Q_START[None], blocking) < 0
    res = optimizer.solve(
        PlanningContext(q_start=Q_START, goal=PositionGoal(position=GOAL), obstacles=(blocking,)), weights
    )
    assert not (res.success and res.min_clearance < options.obstacle_margin - 1e-3), (
        res.status,
        res.min_clearance,
    )
    assert res.status == "start_in_collision" and res.solve_time < 1.0


def test_goal_for_a_frame_on_the_fixed_base_is_unreachable(arm, optimizer, weights):
    context = PlanningContext(
        q_start=Q_START, goal=PositionGoal(position=[0.2, 0.2, 0.6], frame="lwr_base_link")
    )
    res = optimizer.solve(context, weights)
    assert res.status == "unreachable_goal" and not res.success and res.solve_time < 1.0


@pytest.mark.parametrize("mu", [300.0, 3e4])
def test_model_step_sees_obstacle_rows_the_plain_step_would_activate(arm, weights, mu):
    # From the IK-interpolated start the straight path runs through the sphere; the plain GN step
    # only models the rows active there and pushes other time steps into the obstacle margin —
    # at a large penalty so far that the full step raises the merit.  The active-set refined
    # step stays a descent direction and the full step lowers the merit.
    from dlmioc_ros.planning.objective import Problem

    optimizer = MotionOptimizer(arm, PlannerOptions(horizon=T))
    problem = Problem(
        arm,
        optimizer.options,
        PlanningContext(q_start=Q_START, goal=PositionGoal(position=GOAL), obstacles=(SPHERE,)),
        weights,
    )
    Q, lam_eq, lam_in, _ = optimizer._initial_state(problem, None)
    ev = problem.evaluate(Q, derivatives=True)
    grad, blocks, sub = optimizer._constraint_terms(ev, lam_eq, lam_in, mu)
    plain = ev.system.solve(
        optimizer._index, 1e-6, extra_grad=grad, extra_diagonal_blocks=blocks, extra_subdiagonal_blocks=sub
    )
    refined = optimizer._model_step(ev, lam_eq, lam_in, mu, 1e-6, plain, grad)
    assert refined is not plain

    def merit_after(step):
        trial = Q.copy()
        trial[1:] += step
        return optimizer._merit(problem.evaluate(trial, derivatives=False), lam_eq, lam_in, mu)

    merit = optimizer._merit(ev, lam_eq, lam_in, mu)
    assert float(np.sum((ev.system.grad[1:] + grad[1:]) * refined)) < 0.0
    assert merit_after(refined) < min(merit, merit_after(plain))
    if mu > 1e4:
        assert merit_after(plain) > merit  # the plain full step would be rejected


# ---------------------------------------------------------------------------- weight scale, clearance
def test_plan_and_iterations_do_not_depend_on_the_overall_weight_scale(arm, optimizer, weights):
    context = PlanningContext(q_start=Q_START, goal=PositionGoal(position=GOAL), obstacles=(SPHERE,))
    reference = optimizer.solve(context, weights)
    assert reference.success
    for scale in (0.01, 0.1, 10.0):
        res = optimizer.solve(context, weights.scaled(scale))
        assert res.success and res.status == reference.status
        # The solver sees the same normalized problem: same steps, same plan (to rounding).
        assert res.iterations == reference.iterations
        assert res.outer_iterations == reference.outer_iterations
        np.testing.assert_allclose(res.trajectory, reference.trajectory, rtol=0, atol=1e-9)
        # Costs are reported in the caller's units.
        assert res.cost == pytest.approx(scale * reference.cost, rel=1e-9)
        warm = optimizer.solve(context, weights.scaled(scale), warm_start=res.warm_start)
        assert warm.success


def test_overall_scale_is_homogeneous_and_one_at_theta_five(arm, weights):
    linear = [s.name for s in parameter_registry(arm.joint_names) if not s.name.startswith("grasp_surface/")]
    all_five = ParameterSpace(arm.joint_names, exposed=linear).decode(np.full(len(linear), 5.0))
    assert all_five.overall_scale() == pytest.approx(1.0, rel=1e-12)
    assert weights.scaled(7.0).overall_scale() == pytest.approx(7.0 * weights.overall_scale(), rel=1e-12)
    zero = CostWeights(joint_velocity=np.zeros(7), joint_acceleration=np.zeros(7))
    assert zero.overall_scale() == 1.0
    np.testing.assert_array_equal(weights.scaled(3.0).grasp_surface, weights.grasp_surface)  # α: a shape


def test_without_normalization_the_plan_is_the_same_but_iterations_may_differ(arm, weights):
    plain = MotionOptimizer(arm, PlannerOptions(horizon=T, normalize_weights=False))
    context = PlanningContext(q_start=Q_START, goal=PositionGoal(position=GOAL), obstacles=(SPHERE,))
    a, b = plain.solve(context, weights), plain.solve(context, weights.scaled(10.0))
    assert a.success and b.success
    np.testing.assert_allclose(a.trajectory, b.trajectory, atol=5e-3)  # the same optimum, by another path


def _plan_speed():
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[2] / "benchmarks" / "plan_speed.py"
    spec = importlib.util.spec_from_file_location("benchmark_plan_speed_clearance", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.slow
@pytest.mark.parametrize("horizon", [20, 50])
def test_clearance_holds_between_waypoints_in_plan_speeds_contexts(arm, horizon):
    plan_speed = _plan_speed()
    contexts, _ = plan_speed.make_contexts(arm, 12, np.random.default_rng(7))  # plan_speed's defaults
    options = PlannerOptions(horizon=horizon)
    optimizer = MotionOptimizer(arm, options)
    _, _, weights = plan_speed.benchmark_weights(arm)
    for context in contexts:
        res = optimizer.solve(context, weights)
        assert res.success, res.message
        dense = optimizer.make_problem(context, weights).interval_clearance(res.trajectory, substeps=10)
        assert dense >= options.obstacle_margin - 5e-4


def test_interval_samples_keep_the_margin_where_waypoints_alone_do_not(arm, weights):
    # The first of plan_speed's contexts where waypoint-only constraints cut a corner.
    plan_speed = _plan_speed()
    contexts, _ = plan_speed.make_contexts(arm, 12, np.random.default_rng(7))
    dips = {}
    for samples in (0, 1):
        options = PlannerOptions(horizon=T, interval_samples=samples)
        optimizer = MotionOptimizer(arm, options)
        worst = np.inf
        for context in contexts:
            res = optimizer.solve(context, weights)
            assert res.success
            worst = min(worst, optimizer.make_problem(context, weights).interval_clearance(res.trajectory))
        dips[samples] = options.obstacle_margin - worst
    assert dips[0] > 5e-4  # at the waypoints only, some key point cuts into the margin between them
    assert dips[1] <= 5e-4


def test_new_options_are_validated_and_part_of_the_fingerprint():
    from dlmioc_ros.learning.evaluators import PlannerSpec
    from dlmioc_ros.robot import bundled_urdf_path, LWR_KEY_POINTS

    for bad in ({"interval_samples": -1}, {"interval_samples": 1.5}, {"normalize_weights": 1}):
        with pytest.raises(PlanningError):
            PlannerOptions(**bad)
    fingerprints = set()
    for options in (
        PlannerOptions(),
        PlannerOptions(interval_samples=0),
        PlannerOptions(normalize_weights=False),
    ):
        spec = PlannerSpec(
            urdf_xml=bundled_urdf_path().read_text(),
            key_points=LWR_KEY_POINTS,
            end_effector="lwr_palm",
            default_posture=LWR_DEFAULT_POSTURE,
            options=options,
        )
        fingerprints.add(spec.fingerprint())
    assert len(fingerprints) == 3
