"""Finite-difference checks of every cost term, the Gauss-Newton blocks, the constraint Jacobians,
the banded solver and the obstacle geometry of the motion optimizer (paper §IV)."""

from __future__ import annotations

import inspect

import numpy as np
import pinocchio as pin
import pytest
from scipy.linalg import solveh_banded

from dlmioc_ros.planning import (
    CostWeights,
    Cylinder,
    GraspObject,
    JointGoal,
    PlannerOptions,
    PlanningContext,
    PositionGoal,
    Sphere,
    TERM_NAMES,
)
from dlmioc_ros.planning import geometry
from dlmioc_ros.planning.banded import BandedIndex, BlockSystem
from dlmioc_ros.planning.geometry import obstacle_axis_frame, signed_distance
from dlmioc_ros.planning.objective import Problem
from dlmioc_ros.robot import LWR_DEFAULT_POSTURE, default_lwr_model

T = 12
N = 7
H_FD = 1e-6
RTOL = 1e-4

SPHERE = Sphere(center=[0.47, 0.2, 0.76], radius=0.08)
CYLINDER = Cylinder(center=[0.15, 0.05, 0.55], axis=[0.2, -0.1, 1.0], radius=0.05, half_length=0.08)
# A 0.6 m bottle: wide body, shoulder, narrow neck; the palm ends near its middle.
BOTTLE = GraspObject(
    base=[0.35, 0.48, 0.62],
    axis=[0.05, 0.02, 1.0],
    height=0.6,
    profile_heights=[0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6],
    profile_radii=[0.045, 0.05, 0.048, 0.04, 0.03, 0.018, 0.015],
    center_of_mass_height=0.25,
)
OPTIONS = PlannerOptions(
    horizon=T,
    duration=1.2,
    joint_limit_margin=0.3,
    obstacle_influence=0.15,
    grasp_end_length=0.1,
    grasp_surface_length=0.1,
)


def cylindrical_coordinates(points, obstacle):
    """The geometry function takes the obstacle or (newer) its precomputed axis frame."""
    params = list(inspect.signature(geometry.cylindrical_coordinates).parameters)
    arg = obstacle if params[1] == "obstacle" else obstacle_axis_frame(obstacle)
    return geometry.cylindrical_coordinates(points, arg)


# ---------------------------------------------------------------------------- scene
@pytest.fixture(scope="module")
def arm():
    return default_lwr_model()


@pytest.fixture(scope="module")
def trajectory(arm) -> np.ndarray:
    """A smooth reach with seeded wiggles; joint a7 (which moves no key point) swings into both
    joint-limit margins so that the limit penalty is active on both sides."""
    rng = np.random.default_rng(12345)
    q0 = np.array(LWR_DEFAULT_POSTURE)
    q1 = q0 + np.array([0.8, 0.3, 0.2, -0.3, 0.3, 0.4, 0.5])
    s = np.linspace(0.0, 1.0, T + 1)[:, None]
    Q = q0 + (3 * s**2 - 2 * s**3) * (q1 - q0)
    freq, amp, phase = rng.uniform(0.5, 2.0, N), rng.uniform(0.02, 0.08, N), rng.uniform(0, 2 * np.pi, N)
    Q += amp * np.sin(np.pi * freq * s + phase)
    Q[:, 6] = 2.8 * np.sin(2 * np.pi * s[:, 0] + 0.3)
    Q[0] = q0
    return Q


def goal_pose(arm, Q):
    """A pose goal 3 cm and ~0.2 rad away from where the trajectory ends."""
    p, R, _ = arm.frame_pose(Q[-1], "lwr_palm")
    return PositionGoal(
        position=p[0] + [0.03, -0.02, 0.01], orientation=R[0] @ pin.exp3(np.array([0.1, -0.15, 0.05]))
    )


def all_weights(rng_seed: int = 7) -> dict:
    rng = np.random.default_rng(rng_seed)
    return dict(
        joint_velocity=rng.uniform(0.5, 2.0, N),
        joint_acceleration=rng.uniform(0.005, 0.02, N),
        task_velocity=2.0,
        cylinder_radial=3.0,
        cylinder_angular=2.5,
        joint_limit=100.0,
        posture=0.3,
        orientation=0.8,
        terminal_posture=0.5,
        grasp_axis=100.0,
        grasp_center=10.0,
        grasp_ends=10.0,
        grasp_surface=np.array([1.5, -2.0, 0.5]),
        grasp_surface_scale=2.0,
    )


# case -> (fields kept from all_weights, term in Evaluation.terms)
CASES = {
    "joint_velocity": (("joint_velocity",), "joint_velocity"),
    "joint_acceleration": (("joint_acceleration",), "joint_acceleration"),
    "task_velocity": (("task_velocity",), "task_velocity"),
    "cylinder_radial": (("cylinder_radial",), "cylinder_radial"),
    "cylinder_angular": (("cylinder_angular",), "cylinder_angular"),
    "joint_limit": (("joint_limit",), "joint_limit"),
    "posture": (("posture",), "posture"),
    "orientation": (("orientation",), "orientation"),
    "terminal_posture": (("terminal_posture",), "terminal_posture"),
    "grasp_axis": (("grasp_axis",), "grasp"),
    "grasp_center": (("grasp_center",), "grasp"),
    "grasp_ends": (("grasp_ends",), "grasp"),
    "grasp_surface": (("grasp_surface", "grasp_surface_scale"), "grasp"),
}
LINEAR = ("joint_velocity", "joint_acceleration", "posture", "terminal_posture")
LEAST_SQUARES = LINEAR + (
    "task_velocity",
    "cylinder_radial",
    "cylinder_angular",
    "orientation",
    "joint_limit",
    "grasp_axis",
)


def isolated_weights(case: str) -> CostWeights:
    full = all_weights()
    keep, _ = CASES[case]
    kwargs = {"joint_velocity": np.zeros(N), "joint_acceleration": np.zeros(N)}
    for name in keep:
        kwargs[name] = full[name]
    return CostWeights(**kwargs)


def make_problem(arm, Q, weights: CostWeights, goal=None) -> Problem:
    context = PlanningContext(
        q_start=Q[0], goal=goal or goal_pose(arm, Q), obstacles=(SPHERE, CYLINDER), grasp_object=BOTTLE
    )
    return Problem(arm, OPTIONS, context, weights)


def fd_gradient(fun, Q: np.ndarray, h: float = H_FD) -> np.ndarray:
    """Central differences of a scalar function of Q w.r.t. Q[1:]."""
    grad = np.zeros_like(Q[1:])
    for t in range(1, Q.shape[0]):
        for i in range(Q.shape[1]):
            plus, minus = Q.copy(), Q.copy()
            plus[t, i] += h
            minus[t, i] -= h
            grad[t - 1, i] = (fun(plus) - fun(minus)) / (2 * h)
    return grad


def dense_hessian(system: BlockSystem) -> np.ndarray:
    """(T+1)n × (T+1)n symmetric matrix from the lower blocks (test-only reconstruction)."""
    steps, _, n, _ = system.blocks.shape
    H = np.zeros((steps * n, steps * n))
    for t in range(steps):
        for k in range(3):
            if t - k < 0:
                continue
            block = system.blocks[t, k]
            H[t * n : (t + 1) * n, (t - k) * n : (t - k + 1) * n] = block
            if k > 0:
                H[(t - k) * n : (t - k + 1) * n, t * n : (t + 1) * n] = block.T
    return H


def assert_gradient_close(analytic: np.ndarray, numeric: np.ndarray, rtol: float = RTOL) -> None:
    scale = float(np.max(np.abs(numeric)))
    assert scale > 1e-6, "finite-difference gradient is (almost) zero: the check would be vacuous"
    err = float(np.linalg.norm(analytic - numeric))
    assert err <= rtol * float(np.linalg.norm(numeric)), (
        f"relative gradient error {err / np.linalg.norm(numeric):.2e}"
    )
    np.testing.assert_allclose(analytic, numeric, rtol=rtol, atol=rtol * scale)


# ---------------------------------------------------------------------------- preconditions
def test_scene_is_away_from_kinks_and_exercises_every_term(arm, trajectory):
    """The FD points must not straddle clip points; every term must be active somewhere."""
    Q = trajectory
    X = arm.key_point_positions(Q)
    for obstacle in (SPHERE, CYLINDER):
        s, _ = signed_distance(X, obstacle)
        assert np.min(np.abs(s)) > 5e-3  # away from the s = 0 clip of the proximity weight
        assert np.sum(s < OPTIONS.obstacle_influence) >= 4  # close enough for the metric to matter
        rho, _, _, _ = cylindrical_coordinates(X, obstacle)
        assert np.min(rho) > 0.01  # away from the axis singularity of ϑ
    sphere_s = signed_distance(X[1:], SPHERE)[0]
    assert np.any(sphere_s < 0) and np.any((sphere_s > 0) & (sphere_s < 0.05))  # inside and near
    d = X - CYLINDER.center
    along = d @ CYLINDER.axis
    rho = np.linalg.norm(d - along[..., None] * CYLINDER.axis, axis=-1)
    near = signed_distance(X, CYLINDER)[0] < 0.08
    beyond_cap = np.abs(along) > CYLINDER.half_length
    assert np.any(near & beyond_cap & (rho < CYLINDER.radius))  # nearest point on a cap disk
    assert np.any(near & beyond_cap & (rho > CYLINDER.radius))  # nearest point on a rim
    assert np.any(near & ~beyond_cap)  # nearest point on the mantle
    # Joint-limit margin boundaries q = q_max − ε and q_min + ε are not within FD reach.
    eps = OPTIONS.joint_limit_margin
    for bound in (arm.upper - eps, arm.lower + eps):
        assert np.min(np.abs(Q[1:] - bound)) > 1e-3
    assert np.any(Q[1:] > arm.upper - eps) and np.any(Q[1:] < arm.lower + eps)
    # Palm height on the bottle: away from the spline knots (curvature feature is only C0).
    palm = arm.frame_pose(Q[-1], "lwr_palm")[0][0]
    z = (palm - BOTTLE.base) @ BOTTLE.axis
    assert 0.1 < z < 0.5 and np.min(np.abs(z - BOTTLE.profile_heights)) > 1e-3


@pytest.mark.parametrize("case", list(CASES))
def test_term_is_isolated_and_nonzero(arm, trajectory, case):
    _, term = CASES[case]
    problem = make_problem(arm, trajectory, isolated_weights(case))
    ev = problem.evaluate(trajectory, derivatives=True)
    assert set(ev.terms) == set(TERM_NAMES)
    assert ev.terms[term] > 1e-4
    others = {k: v for k, v in ev.terms.items() if k != term}
    assert all(v == 0.0 for v in others.values()), others
    # With and without derivatives the costs agree exactly.
    ev0 = problem.evaluate(trajectory, derivatives=False)
    assert ev0.terms == ev.terms and ev0.system is None


@pytest.mark.parametrize("case", list(CASES))
def test_term_gradient_matches_finite_differences(arm, trajectory, case):
    _, term = CASES[case]
    problem = make_problem(arm, trajectory, isolated_weights(case))
    ev = problem.evaluate(trajectory, derivatives=True)
    numeric = fd_gradient(lambda Q: problem.evaluate(Q, derivatives=False).terms[term], trajectory)
    assert_gradient_close(ev.system.grad[1:], numeric)


def test_all_terms_gradient_matches_finite_differences(arm, trajectory):
    problem = make_problem(arm, trajectory, CostWeights(**all_weights()))
    ev = problem.evaluate(trajectory, derivatives=True)
    assert all(ev.terms[name] > 1e-4 for name in TERM_NAMES), ev.terms
    numeric = fd_gradient(lambda Q: problem.evaluate(Q, derivatives=False).cost, trajectory)
    assert_gradient_close(ev.system.grad[1:], numeric)
    # The total is the sum of the per-term gradients.
    total = np.zeros_like(ev.system.grad)
    for case in CASES:
        total += (
            make_problem(arm, trajectory, isolated_weights(case))
            .evaluate(trajectory, derivatives=True)
            .system.grad
        )
    np.testing.assert_allclose(ev.system.grad[1:], total[1:], rtol=1e-10, atol=1e-10 * np.abs(total).max())


# ---------------------------------------------------------------------------- Gauss-Newton blocks
@pytest.mark.parametrize("case", LEAST_SQUARES)
def test_gauss_newton_hessian_is_symmetric_psd(arm, trajectory, case):
    problem = make_problem(arm, trajectory, isolated_weights(case))
    system = problem.evaluate(trajectory, derivatives=True).system
    # Diagonal blocks are stored in full (the banded copy reads their lower triangle only).
    np.testing.assert_allclose(
        system.blocks[:, 0], np.swapaxes(system.blocks[:, 0], 1, 2), atol=1e-9 * np.abs(system.blocks).max()
    )
    H = dense_hessian(system)
    scale = float(np.abs(H).max())
    assert scale > 0
    eig = np.linalg.eigvalsh(H)
    assert eig.min() >= -1e-9 * scale, f"GN Hessian has eigenvalue {eig.min():.3e} (scale {scale:.3e})"
    eig_free = np.linalg.eigvalsh(H[N:, N:])
    assert eig_free.min() >= -1e-9 * scale


@pytest.mark.parametrize("case", LINEAR)
def test_linear_term_hessian_is_exact(arm, trajectory, case):
    problem = make_problem(arm, trajectory, isolated_weights(case))
    system = problem.evaluate(trajectory, derivatives=True).system
    H = dense_hessian(system)[N:, N:]
    h = 1e-3  # the gradient is affine in Q: any step is exact up to rounding
    fd = np.zeros_like(H)
    for col in range(T * N):
        t, i = divmod(col, N)
        plus, minus = trajectory.copy(), trajectory.copy()
        plus[t + 1, i] += h
        minus[t + 1, i] -= h
        g_plus = problem.evaluate(plus, derivatives=True).system.grad[1:].reshape(-1)
        g_minus = problem.evaluate(minus, derivatives=True).system.grad[1:].reshape(-1)
        fd[:, col] = (g_plus - g_minus) / (2 * h)
    np.testing.assert_allclose(H, fd, atol=1e-8 * np.abs(fd).max())
    assert np.abs(fd).max() > 0
    # And the FD Hessian of the cost itself confirms the gradient's second-order consistency.
    cost = lambda Q: problem.evaluate(Q, derivatives=False).terms[case]  # noqa: E731
    e = np.zeros_like(trajectory)
    e[1:] = np.random.default_rng(3).standard_normal((T, N))
    quad = cost(trajectory + e) - 2 * cost(trajectory) + cost(trajectory - e)
    np.testing.assert_allclose(quad, e[1:].reshape(-1) @ H @ e[1:].reshape(-1), rtol=1e-9)


def _fd_hessian_of_gradient(problem, Q, h):
    cols = []
    for col in range(T * N):
        t, i = divmod(col, N)
        plus, minus = Q.copy(), Q.copy()
        plus[t + 1, i] += h
        minus[t + 1, i] -= h
        g_plus = problem.evaluate(plus, derivatives=True).system.grad[1:].reshape(-1)
        g_minus = problem.evaluate(minus, derivatives=True).system.grad[1:].reshape(-1)
        cols.append((g_plus - g_minus) / (2 * h))
    return np.stack(cols, axis=1)


@pytest.mark.parametrize("case", ["task_velocity", "cylinder_radial", "cylinder_angular"])
def test_gauss_newton_hessian_is_exact_at_zero_residual(arm, trajectory, case):
    """At rest (Q constant) the velocity residuals vanish, so GN = exact Hessian (FD of the gradient)."""
    Q = np.tile(trajectory[6], (T + 1, 1))
    problem = make_problem(arm, Q, isolated_weights(case))
    ev = problem.evaluate(Q, derivatives=True)
    assert ev.terms[CASES[case][1]] == 0.0
    H = dense_hessian(ev.system)[N:, N:]
    fd = _fd_hessian_of_gradient(problem, Q, 1e-6)
    scale = np.abs(fd).max()
    assert scale > 1e-3
    np.testing.assert_allclose(H, fd, atol=1e-5 * scale)


def test_joint_limit_hessian_is_exact(arm, trajectory):
    """The limit penalty is piecewise quadratic: away from the margin boundary GN is exact."""
    problem = make_problem(arm, trajectory, isolated_weights("joint_limit"))
    H = dense_hessian(problem.evaluate(trajectory, derivatives=True).system)[N:, N:]
    fd = _fd_hessian_of_gradient(problem, trajectory, 1e-6)
    assert np.count_nonzero(np.abs(np.diag(fd)) > 1.0) >= 4  # active at several steps
    np.testing.assert_allclose(H, fd, atol=1e-6 * np.abs(fd).max())


def test_block_system_solve_matches_dense_solve(arm, trajectory):
    """The GN step over q_1..q_T (row 0 dropped) equals a dense solve of the same system."""
    problem = make_problem(arm, trajectory, CostWeights(**all_weights()))
    system = problem.evaluate(trajectory, derivatives=True).system
    damping = 1e-3
    step = system.solve(BandedIndex(T, N), damping)
    assert step is not None and step.shape == (T, N)
    H = dense_hessian(system)[N:, N:] + damping * np.eye(T * N)
    dense = np.linalg.solve(H, -system.grad[1:].reshape(-1))
    np.testing.assert_allclose(step.reshape(-1), dense, rtol=1e-8, atol=1e-10 * np.abs(dense).max())


# ---------------------------------------------------------------------------- constraints
@pytest.mark.parametrize("goal_kind", ["pose", "position", "joint"])
def test_goal_constraint_jacobian_matches_finite_differences(arm, trajectory, goal_kind):
    Q = trajectory
    if goal_kind == "joint":
        goal = JointGoal(positions=Q[-1] + np.linspace(-0.2, 0.2, N))
    elif goal_kind == "position":
        goal = PositionGoal(position=goal_pose(arm, Q).position)
    else:
        goal = goal_pose(arm, Q)
    problem = make_problem(arm, Q, CostWeights(**all_weights()), goal=goal)
    ev = problem.evaluate(Q, derivatives=True)
    m = {"joint": N, "position": 3, "pose": 6}[goal_kind]
    assert ev.eq.shape == (m,) and ev.eq_jac.shape == (m, N)
    assert np.linalg.norm(ev.eq) > 0.01  # not at the goal: the Jacobian of log3 is non-trivial
    fd = np.zeros((m, N))
    for i in range(N):
        plus, minus = Q.copy(), Q.copy()
        plus[-1, i] += H_FD
        minus[-1, i] -= H_FD
        fd[:, i] = (
            problem.evaluate(plus, derivatives=False).eq - problem.evaluate(minus, derivatives=False).eq
        ) / (2 * H_FD)
    np.testing.assert_allclose(ev.eq_jac, fd, rtol=RTOL, atol=RTOL * np.abs(fd).max())
    if goal_kind == "joint":
        np.testing.assert_allclose(ev.eq, Q[-1] - goal.positions, atol=1e-14)
    if goal_kind == "pose":
        np.testing.assert_allclose(np.linalg.norm(ev.eq[3:]), np.linalg.norm([0.1, -0.15, 0.05]), rtol=1e-9)
    # The goal depends on q_T only.
    moved = Q.copy()
    moved[1:-1] += 0.05
    np.testing.assert_array_equal(problem.evaluate(moved, derivatives=False).eq, ev.eq)


def test_inequality_jacobians_match_finite_differences(arm, trajectory):
    Q = trajectory
    problem = make_problem(arm, Q, CostWeights(**all_weights()))
    ev = problem.evaluate(Q, derivatives=True)
    pairs = len(arm.key_point_names) * 2
    m_c = OPTIONS.interval_samples * pairs  # rows between q_{t-1} and q_t
    assert m_c > 0 and problem.n_interval == m_c
    m_i = 2 * N + pairs + m_c
    assert ev.ineq.shape == (T, m_i) and ev.ineq_jac.shape == (T, m_i, N)
    assert ev.ineq_jac_prev.shape == (T, m_c, N)
    assert np.any(ev.ineq[:, 2 * N : 2 * N + pairs] > 0)  # key points inside the margin: violated
    # Perturbing every other step at once is a valid FD: row t then sees the move of q_t (through
    # ineq_jac) or of q_{t-1} (through ineq_jac_prev, interval rows only), never both.
    for parity in (0, 1):
        steps = np.arange(1 + parity, T + 1, 2)  # perturbed q_t
        fd = np.zeros_like(ev.ineq_jac)
        for i in range(N):
            plus, minus = Q.copy(), Q.copy()
            plus[steps, i] += H_FD
            minus[steps, i] -= H_FD
            fd[:, :, i] = (
                problem.evaluate(plus, derivatives=False).ineq
                - problem.evaluate(minus, derivatives=False).ineq
            ) / (2 * H_FD)
        analytic = np.zeros_like(ev.ineq_jac)
        analytic[steps - 1] = ev.ineq_jac[steps - 1]
        after = steps[steps < T]  # row of step t + 1 sees q_t as its q_{t-1}
        analytic[after, -m_c:] += ev.ineq_jac_prev[after]
        np.testing.assert_allclose(analytic, fd, rtol=RTOL, atol=RTOL * np.abs(fd).max())
    np.testing.assert_allclose(ev.ineq[:, :N], Q[1:] - arm.upper, atol=1e-14)
    np.testing.assert_allclose(ev.ineq[:, N : 2 * N], arm.lower - Q[1:], atol=1e-14)
    # Locality: moving q_5 changes row 4 and, through its interval rows, row 5.
    moved = Q.copy()
    moved[5] += 0.05
    changed = problem.evaluate(moved, derivatives=False).ineq != ev.ineq
    np.testing.assert_array_equal(np.flatnonzero(np.any(changed, axis=1)), [4, 5])
    np.testing.assert_array_equal(np.flatnonzero(np.any(changed[:, : m_i - m_c], axis=1)), [4])


def test_interval_rows_are_the_clearance_at_the_interpolated_configurations(arm, trajectory):
    from dlmioc_ros.planning.geometry import signed_distance

    Q = trajectory
    problem = make_problem(arm, Q, CostWeights(**all_weights()))
    ev = problem.evaluate(Q, derivatives=False)
    S, K = OPTIONS.interval_samples, len(arm.key_point_names)
    between = [(1 - s) * Q[:-1] + s * Q[1:] for s in np.arange(1, S + 1) / (S + 1)]
    X = arm.key_point_positions(np.concatenate(between)).reshape(S, T, K, 3)
    expected = [
        (OPTIONS.obstacle_margin + arm.key_point_radii - signed_distance(X, o)[0]).transpose(1, 0, 2)
        for o in (SPHERE, CYLINDER)
    ]
    np.testing.assert_allclose(
        ev.ineq[:, -S * K * 2 :], np.concatenate(expected, axis=1).reshape(T, -1), atol=1e-14
    )
    dense = problem.interval_clearance(Q, substeps=10)
    assert dense <= problem.obstacle_clearance(Q)
    assert dense <= float(np.min(-ev.ineq[:, 2 * N :]) + OPTIONS.obstacle_margin) + 1e-12


# ---------------------------------------------------------------------------- banded solver
@pytest.mark.parametrize("n_steps,n_joints", [(1, 3), (2, 2), (6, 3), (15, 7)])
def test_banded_index_and_solveh_banded_match_dense(rng, n_steps, n_joints):
    n = n_joints
    blocks = rng.standard_normal((n_steps, 3, n, n))
    blocks[:, 0] = 0.5 * (blocks[:, 0] + np.swapaxes(blocks[:, 0], 1, 2))
    dim = n_steps * n
    A = np.zeros((dim, dim))
    for t in range(n_steps):
        for k in range(3):
            if t - k >= 0:
                A[t * n : (t + 1) * n, (t - k) * n : (t - k + 1) * n] = blocks[t, k]
                A[(t - k) * n : (t - k + 1) * n, t * n : (t + 1) * n] = blocks[t, k].T
    shift = 1.0 - min(0.0, np.linalg.eigvalsh(A).min())  # make it SPD, condition ~ O(10)
    idx = np.arange(n)
    blocks[:, 0, idx, idx] += shift
    A += shift * np.eye(dim)
    index = BandedIndex(n_steps, n)
    banded = index.to_banded(blocks)
    assert banded.shape == (3 * n, dim)
    # Every stored entry is A[col + d, col].
    for d in range(3 * n):
        for col in range(dim - d):
            assert banded[d, col] == A[col + d, col]
    b = rng.standard_normal(dim)
    np.testing.assert_allclose(
        solveh_banded(banded, b, lower=True), np.linalg.solve(A, b), rtol=1e-9, atol=1e-12
    )


# ---------------------------------------------------------------------------- geometry
def _sphere_surface(sphere: Sphere, count: int = 200_000) -> np.ndarray:
    i = np.arange(count) + 0.5
    phi = np.arccos(1 - 2 * i / count)
    theta = np.pi * (1 + 5**0.5) * i
    unit = np.stack([np.cos(theta) * np.sin(phi), np.sin(theta) * np.sin(phi), np.cos(phi)], axis=-1)
    return sphere.center + sphere.radius * unit


def _cylinder_surface(cyl: Cylinder) -> tuple[np.ndarray, float]:
    """Dense samples of mantle and caps, and the sampling resolution (max gap to a surface point)."""
    _, axis, b1, b2 = obstacle_axis_frame(cyl)
    n_phi, n_z, n_r = 720, 240, 80
    phi = np.linspace(0, 2 * np.pi, n_phi, endpoint=False)
    ring = np.cos(phi)[:, None] * b1 + np.sin(phi)[:, None] * b2  # (n_phi, 3)
    z = np.linspace(-cyl.half_length, cyl.half_length, n_z)
    mantle = cyl.center + cyl.radius * ring[:, None, :] + z[None, :, None] * axis
    r = np.linspace(0, cyl.radius, n_r)
    caps = [
        cyl.center + r[None, :, None] * ring[:, None, :] + sgn * cyl.half_length * axis for sgn in (-1, 1)
    ]
    pts = np.concatenate([mantle.reshape(-1, 3)] + [c.reshape(-1, 3) for c in caps])
    gap = 0.5 * np.hypot(
        2 * np.pi * cyl.radius / n_phi, max(2 * cyl.half_length / (n_z - 1), cyl.radius / (n_r - 1))
    )
    return pts, gap


def _brute_force_distance(points: np.ndarray, surface: np.ndarray, inside: np.ndarray) -> np.ndarray:
    dist = np.array([np.min(np.linalg.norm(surface - p, axis=1)) for p in points])
    return np.where(inside, -dist, dist)


def _cylinder_test_points(rng, cyl: Cylinder) -> np.ndarray:
    """Points in the cylinder frame: inside, near the mantle, beyond both caps (on and off axis)."""
    _, axis, b1, b2 = obstacle_axis_frame(cyl)
    r, L = cyl.radius, cyl.half_length
    rho = np.concatenate(
        [
            rng.uniform(0.05, 0.9, 10) * r,
            rng.uniform(1.1, 3.0, 10) * r,
            rng.uniform(0.0, 0.9, 10) * r,
            rng.uniform(1.2, 3.0, 10) * r,
        ]
    )
    z = np.concatenate(
        [
            rng.uniform(-0.9, 0.9, 10) * L,
            rng.uniform(-0.9, 0.9, 10) * L,
            rng.choice([-1, 1], 10) * rng.uniform(1.1, 2.0, 10) * L,
            rng.choice([-1, 1], 10) * rng.uniform(1.1, 2.0, 10) * L,
        ]
    )
    phi = rng.uniform(0, 2 * np.pi, rho.size)
    return (
        cyl.center + (rho * np.cos(phi))[:, None] * b1 + (rho * np.sin(phi))[:, None] * b2 + z[:, None] * axis
    )


def test_sphere_signed_distance_matches_brute_force_and_fd(rng):
    sphere = Sphere(center=[0.3, -0.2, 0.5], radius=0.12)
    direction = rng.standard_normal((40, 3))
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    radius = sphere.radius * np.concatenate([rng.uniform(0.1, 0.95, 10), rng.uniform(1.05, 3.0, 30)])
    pts = sphere.center + radius[:, None] * direction
    inside = np.linalg.norm(pts - sphere.center, axis=1) < sphere.radius
    assert inside.sum() >= 2 and (~inside).sum() >= 10
    dist, grad = signed_distance(pts, sphere)
    np.testing.assert_allclose(dist, _brute_force_distance(pts, _sphere_surface(sphere), inside), atol=1e-3)
    np.testing.assert_allclose(dist, np.linalg.norm(pts - sphere.center, axis=1) - sphere.radius, atol=1e-14)
    _check_gradient(pts, sphere, grad)
    # Broadcasting over leading axes.
    d2, g2 = signed_distance(pts.reshape(4, 10, 3), sphere)
    np.testing.assert_array_equal(d2.reshape(-1), dist)
    np.testing.assert_array_equal(g2.reshape(-1, 3), grad)


def test_cylinder_signed_distance_matches_brute_force_and_fd(rng):
    cyl = Cylinder(center=[0.2, 0.1, 0.4], axis=[0.3, -0.2, 1.0], radius=0.06, half_length=0.1)
    pts = _cylinder_test_points(rng, cyl)
    _, axis, _, _ = obstacle_axis_frame(cyl)
    along = (pts - cyl.center) @ axis
    rho = np.linalg.norm((pts - cyl.center) - along[:, None] * axis, axis=1)
    inside = (rho < cyl.radius) & (np.abs(along) < cyl.half_length)
    dist, grad = signed_distance(pts, cyl)
    surface, gap = _cylinder_surface(cyl)
    brute = _brute_force_distance(pts, surface, inside)
    np.testing.assert_allclose(dist, brute, atol=1.2 * gap + 1e-9)
    beyond = np.abs(along) > cyl.half_length
    # Beyond a cap on the axis side: distance is the axial gap; off the rim: the Euclidean rim distance.
    on_disk = beyond & (rho < cyl.radius)
    np.testing.assert_allclose(dist[on_disk], np.abs(along[on_disk]) - cyl.half_length, atol=1e-12)
    off_rim = beyond & (rho > cyl.radius)
    np.testing.assert_allclose(
        dist[off_rim],
        np.hypot(rho[off_rim] - cyl.radius, np.abs(along[off_rim]) - cyl.half_length),
        atol=1e-12,
    )
    assert on_disk.sum() >= 5 and off_rim.sum() >= 5 and inside.sum() >= 5
    # Points away from the inner medial surfaces (where the nearest face switches).
    d_rad, d_ax = rho - cyl.radius, np.abs(along) - cyl.half_length
    smooth = ~inside | (np.abs(d_rad - d_ax) > 1e-3)
    _check_gradient(pts[smooth], cyl, grad[smooth])
    np.testing.assert_allclose(np.linalg.norm(grad[~inside], axis=1), 1.0, atol=1e-12)


def _check_gradient(pts, obstacle, grad):
    h = 1e-6
    fd = np.zeros_like(pts)
    for c in range(3):
        e = np.zeros(3)
        e[c] = h
        fd[:, c] = (signed_distance(pts + e, obstacle)[0] - signed_distance(pts - e, obstacle)[0]) / (2 * h)
    np.testing.assert_allclose(grad, fd, atol=1e-6)


@pytest.mark.parametrize(
    "obstacle",
    [
        Sphere(center=[0.3, -0.2, 0.5], radius=0.1),
        Cylinder(center=[0.1, 0.2, 0.3], axis=[0.9, 0.1, 0.2], radius=0.05, half_length=0.1),
    ],
    ids=["sphere", "cylinder"],
)
def test_cylindrical_coordinates_and_gradients(rng, obstacle):
    pts = obstacle.center + rng.uniform(-0.4, 0.4, (50, 3))
    center, axis, b1, b2 = obstacle_axis_frame(obstacle)
    np.testing.assert_allclose(np.cross(b1, b2), axis, atol=1e-12)  # right-handed frame
    rho, theta, g_rho, g_theta = cylindrical_coordinates(pts, obstacle)
    keep = rho > 0.02
    # Reconstruct the points from (ρ, ϑ, along).
    along = (pts - center) @ axis
    recon = (
        center
        + along[:, None] * axis
        + (rho * np.cos(theta))[:, None] * b1
        + (rho * np.sin(theta))[:, None] * b2
    )
    np.testing.assert_allclose(recon, pts, atol=1e-12)
    assert np.all(theta > -np.pi) and np.all(theta <= np.pi)
    h = 1e-6
    fd_rho = np.zeros_like(pts)
    fd_theta = np.zeros_like(pts)
    for c in range(3):
        e = np.zeros(3)
        e[c] = h
        r_p, t_p, _, _ = cylindrical_coordinates(pts + e, obstacle)
        r_m, t_m, _, _ = cylindrical_coordinates(pts - e, obstacle)
        fd_rho[:, c] = (r_p - r_m) / (2 * h)
        fd_theta[:, c] = np.angle(np.exp(1j * (t_p - t_m))) / (2 * h)  # across the ±π cut too
    np.testing.assert_allclose(g_rho[keep], fd_rho[keep], atol=1e-6)
    np.testing.assert_allclose(g_theta[keep], fd_theta[keep], atol=1e-5 * np.abs(fd_theta[keep]).max())
    np.testing.assert_allclose(g_rho @ axis, 0.0, atol=1e-12)
    np.testing.assert_allclose(np.einsum("ij,ij->i", g_theta, g_rho), 0.0, atol=1e-9)


def test_block_system_resolves_with_other_constraint_blocks_at_the_same_damping(arm, trajectory, rng):
    """solve() reuses the damped objective part between calls: extra blocks must not leak into it."""
    problem = make_problem(arm, trajectory, CostWeights(**all_weights()))
    system = problem.evaluate(trajectory, derivatives=True).system
    index, damping = BandedIndex(T, N), 1e-3
    H0 = dense_hessian(system)[N:, N:] + damping * np.eye(T * N)
    for _ in range(3):
        A = rng.standard_normal((T + 1, N, N))
        extra_blocks = A @ np.swapaxes(A, 1, 2)  # symmetric PSD diagonal blocks
        extra_grad = rng.standard_normal((T + 1, N))
        step = system.solve(index, damping, extra_grad=extra_grad, extra_diagonal_blocks=extra_blocks)
        H = H0.copy()
        for t in range(T):
            H[t * N : (t + 1) * N, t * N : (t + 1) * N] += extra_blocks[t + 1]
        dense = np.linalg.solve(H, -(system.grad[1:] + extra_grad[1:]).reshape(-1))
        np.testing.assert_allclose(step.reshape(-1), dense, rtol=1e-8, atol=1e-10 * np.abs(dense).max())
    plain = system.solve(index, damping)
    dense = np.linalg.solve(H0, -system.grad[1:].reshape(-1))
    np.testing.assert_allclose(plain.reshape(-1), dense, rtol=1e-8, atol=1e-10 * np.abs(dense).max())
