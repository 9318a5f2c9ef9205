"""RIEMO-style motion optimizer: augmented Lagrangian outer loop, banded Gauss-Newton inner loop.

    min_ξ Σ_t c_t(q_t, q̇_t, q̈_t; θ)   s.t.  g_t(q_t) ≤ 0 (joint limits, obstacles),  h(q_T) = 0 (goal)

The inner loop minimizes the augmented Lagrangian with Gauss-Newton steps on the block-banded
system (banded Cholesky) and an Armijo backtracking line search; the outer loop updates the
multipliers (PHR rule) and grows the penalty when the violation stalls.  Early outer iterations
solve the inner problem inexactly (two steps), and each step's inequality active set is refined on
the linearized PHR model, so that the full step is almost always accepted.  The inner loop ends on
a step below ``step_tolerance``, or on a full step after which the next one, predicted from the
contraction of the last two, would be.  A ``WarmStart`` — the previous trajectory, its multipliers
and penalty — lets a nearby problem (the tuner's next θ) start close to its solution; its first
outer iteration is then an exact one.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np
import pinocchio as pin

from dlmioc_ros.planning.banded import BandedIndex
from dlmioc_ros.planning.geometry import signed_distance
from dlmioc_ros.planning.objective import Evaluation, Problem
from dlmioc_ros.planning.options import PlannerOptions
from dlmioc_ros.planning.parameters import CostWeights
from dlmioc_ros.planning.scene import JointGoal, PlanningContext, PositionGoal
from dlmioc_ros.robot.model import ArmModel

__all__ = ["MotionOptimizer", "PlanResult", "WarmStart"]


@dataclass(frozen=True)
class WarmStart:
    """State to restart a solve from.

    Attributes:
        trajectory: (T+1, n) previous solution, row 0 = its q_0 (replaced by the new start).
        eq_multipliers: (m_e,) goal-constraint multipliers.
        ineq_multipliers: (T, m_i) inequality multipliers (≥ 0).
        penalty: augmented-Lagrangian penalty μ at the end of that solve.
    """

    trajectory: np.ndarray
    eq_multipliers: np.ndarray
    ineq_multipliers: np.ndarray
    penalty: float


@dataclass(frozen=True)
class PlanResult:
    """Outcome of one solve (shaped after scipy.optimize.OptimizeResult).

    Attributes:
        trajectory: (T+1, n) joint positions in radians, row 0 = q_start; model joint order.
        dt: time step in seconds.
        success: the plan meets the goal and every constraint within ``success_tolerance``.
        status: ``converged``, ``iteration_limit``, ``time_limit``, ``infeasible``,
            ``invalid_start``, ``start_in_collision``, ``unreachable_goal``, ``goal_in_collision``
            or ``numerical_failure``.
        message: human-readable explanation.
        cost: total objective (sum of ``term_costs``).
        term_costs: weighted cost of every term by name.
        goal_error: goal-constraint violation (max abs, m or rad; 0 without a goal).
        joint_limit_violation: largest excess of a joint beyond its limits over q_1..q_T
            (rad or m, ≥ 0; 0 when every limit holds).
        obstacle_violation: largest depth by which a key-point sphere enters the
            ``obstacle_margin`` around an obstacle over q_1..q_T (m, ≥ 0; 0 when clear).
        max_violation: worst constraint violation: max(goal_error, joint_limit_violation,
            obstacle_violation).
        min_clearance: smallest key-point clearance to an obstacle in metres (inf: no obstacles).
        iterations: Gauss-Newton steps in total.
        outer_iterations: multiplier updates.
        solve_time: wall-clock seconds.
        warm_start: state for a warm-started solve of a nearby problem (None after input errors).
    """

    trajectory: np.ndarray
    dt: float
    success: bool
    status: str
    message: str
    cost: float
    term_costs: dict[str, float]
    goal_error: float
    joint_limit_violation: float
    obstacle_violation: float
    max_violation: float
    min_clearance: float
    iterations: int
    outer_iterations: int
    solve_time: float
    warm_start: WarmStart | None = field(default=None, repr=False)

    @property
    def time_from_start(self) -> np.ndarray:
        """(T+1,) seconds of each row of ``trajectory``."""
        return np.arange(self.trajectory.shape[0]) * self.dt


class MotionOptimizer:
    """Plans trajectories for one arm model; reusable across contexts and weights."""

    def __init__(self, model: ArmModel, options: PlannerOptions | None = None) -> None:
        self.model = model
        self.options = options or PlannerOptions()
        self._index = BandedIndex(self.options.horizon, model.n_joints)

    # ------------------------------------------------------------------ public
    def solve(
        self, context: PlanningContext, weights: CostWeights, *, warm_start: WarmStart | None = None
    ) -> PlanResult:
        """Plan for context γ with raw weights (``ParameterSpace.decode(θ)``).

        Raises ``PlanningError`` (a ValueError) for malformed input; returns ``success=False``
        with a status for infeasible problems (start out of limits, unreachable goal, …).
        """
        start = time.perf_counter()
        problem = self.make_problem(context, weights)
        if self.options.normalize_weights:
            problem.cost_scale = 1.0 / weights.overall_scale()
        failure = self._precheck(problem)
        if failure is not None:
            status, message = failure
            return self._result(
                problem,
                np.tile(context.q_start, (problem.T + 1, 1)),
                None,
                status,
                message,
                0,
                0,
                start,
                None,
            )
        Q, lam_eq, lam_in, mu = self._initial_state(problem, warm_start)
        restarted = warm_start is not None and self._multipliers_fit(problem, warm_start)
        return self._augmented_lagrangian(problem, Q, lam_eq, lam_in, mu, start, restarted=restarted)

    def make_problem(self, context: PlanningContext, weights: CostWeights) -> Problem:
        """The objective and constraints ``solve`` minimizes; a subclass returning a ``Problem``
        subclass adds cost terms (e.g. the V-E experiment's upward potential)."""
        return Problem(self.model, self.options, context, weights)

    # ------------------------------------------------------------------ checks
    def _precheck(self, problem: Problem) -> tuple[str, str] | None:
        model, ctx = self.model, problem.context
        q0 = ctx.q_start
        if not model.within_limits(q0, tolerance=1e-6):
            bad = [
                model.joint_names[i]
                for i in np.flatnonzero((q0 < model.lower - 1e-6) | (q0 > model.upper + 1e-6))
            ]
            return "invalid_start", f"start configuration outside the joint limits of {bad}"
        start_clearance = problem.start_clearance()
        if start_clearance < 0.0:
            # Within the margin is fine (the plan moves out); penetration means a wrong world model.
            return (
                "start_in_collision",
                f"start configuration penetrates an obstacle by {-start_clearance:.3f} m",
            )
        goal = ctx.goal
        if isinstance(goal, JointGoal):
            if not model.within_limits(goal.positions, tolerance=1e-9):
                return "unreachable_goal", "joint goal outside the joint limits"
        elif isinstance(goal, PositionGoal):
            frame = goal.frame or model.end_effector
            origin, reach = _reach_bound(model, frame)
            distance = float(np.linalg.norm(goal.position - origin))
            if distance > reach:
                return (
                    "unreachable_goal",
                    f"goal is {distance:.3f} m from the arm base, beyond its reach of {reach:.3f} m",
                )
            names = model.key_point_names
            radius = model.key_point_radii[names.index(frame)] if frame in names else 0.0
            for i, obstacle in enumerate(ctx.obstacles):
                clearance = float(signed_distance(goal.position[None], obstacle)[0][0]) - radius
                if clearance < self.options.obstacle_margin:
                    return "goal_in_collision", (
                        f"goal lies {clearance:.3f} m from obstacle {i}, "
                        f"inside the margin of {self.options.obstacle_margin} m"
                    )
        return None

    def _initial_state(
        self, problem: Problem, warm: WarmStart | None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
        T, n = problem.T, problem.n
        q0 = problem.context.q_start
        lam_eq = np.zeros(problem.n_eq)
        lam_in = np.zeros((T, problem.n_ineq))
        mu = self.options.penalty_initial
        if warm is not None and warm.trajectory.shape == (T + 1, n) and np.all(np.isfinite(warm.trajectory)):
            Q = warm.trajectory.copy()
            # Shift the old path so that it leaves from the new start, fading the shift to zero at T.
            fade = np.linspace(1.0, 0.0, T + 1)[:, None]
            Q += fade * (q0 - Q[0])
            Q = np.clip(Q, self.model.lower, self.model.upper)
            Q[0] = q0
            if self._multipliers_fit(problem, warm):
                lam_eq = warm.eq_multipliers.copy()
                lam_in = warm.ineq_multipliers.copy()
                mu = float(warm.penalty)
            return Q, lam_eq, lam_in, mu
        goal = problem.context.goal
        if isinstance(goal, JointGoal):
            q_end = goal.positions
        elif isinstance(goal, PositionGoal) and self.options.initialization == "ik":
            q_end = self._inverse_kinematics(problem, goal)
        else:
            return np.tile(q0, (T + 1, 1)), lam_eq, lam_in, mu
        alpha = np.linspace(0.0, 1.0, T + 1)[:, None]
        return q0 + alpha * (q_end - q0), lam_eq, lam_in, mu

    @staticmethod
    def _multipliers_fit(problem: Problem, warm: WarmStart) -> bool:
        """The warm start's trajectory and multipliers have this problem's shapes (so they are used)."""
        return (
            warm.trajectory.shape == (problem.T + 1, problem.n)
            and bool(np.all(np.isfinite(warm.trajectory)))
            and warm.eq_multipliers.shape == (problem.n_eq,)
            and warm.ineq_multipliers.shape == (problem.T, problem.n_ineq)
        )

    def _inverse_kinematics(self, problem: Problem, goal: PositionGoal) -> np.ndarray:
        """A few damped least-squares steps from q_0 towards the goal position (initial guess only).

        Position only, joint limits by clipping, obstacles ignored: the optimizer does the rest.
        The posture term pulls the null space towards q_default so the guess stays natural.
        """
        model = self.model
        fid = model.frame_id(goal.frame or model.end_effector)
        q = problem.context.q_start.copy()
        for _ in range(15):
            pos, _, jac = model.kinematics(q, [fid], jacobians=True)
            assert jac is not None  # asked for with jacobians=True
            err = goal.position - pos[0, 0]
            if float(np.linalg.norm(err)) < 1e-3:
                break
            J = jac[0, 0, :3]
            step = J.T @ np.linalg.solve(J @ J.T + 1e-2 * np.eye(3), err)
            null = np.eye(model.n_joints) - np.linalg.pinv(J) @ J
            step += 0.1 * null @ (model.default_posture - q)
            q = np.clip(q + step, model.lower, model.upper)
        return q

    # ------------------------------------------------------------------ solver
    def _merit(self, ev: Evaluation, lam_eq: np.ndarray, lam_in: np.ndarray, mu: float) -> float:
        """Augmented Lagrangian value (PHR form for inequalities)."""
        h, g = ev.eq, ev.ineq
        value = ev.cost + float(lam_eq @ h) + 0.5 * mu * float(h @ h)
        shifted = np.maximum(g + lam_in / mu, 0.0)
        value += 0.5 * mu * float(np.sum(shifted**2) - np.sum((lam_in / mu) ** 2))
        return value

    def _newton_step(
        self,
        ev: Evaluation,
        damping: float,
        terms: tuple[np.ndarray, np.ndarray, np.ndarray | None],
    ) -> np.ndarray | None:
        """The damped Gauss-Newton step of the banded system plus the constraint terms (``None``
        when the damped system is not positive definite)."""
        assert ev.system is not None  # evaluated with derivatives
        grad, blocks, sub = terms
        return ev.system.solve(
            self._index, damping, extra_grad=grad, extra_diagonal_blocks=blocks, extra_subdiagonal_blocks=sub
        )

    def _constraint_terms(
        self,
        ev: Evaluation,
        lam_eq: np.ndarray,
        lam_in: np.ndarray,
        mu: float,
        active: np.ndarray | None = None,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        """Gradient (T+1, n), diagonal Hessian blocks (T+1, n, n) and, with interval constraints,
        sub-diagonal blocks (t, t−1) (T+1, n, n) of the AL constraint terms.

        ``active`` (T, m_i) overrides which inequality rows count as active (default: the PHR
        active set at ``ev``, where g + λ/μ > 0); the rows' shifted values g + λ/μ enter as given.
        """
        assert ev.ineq_jac is not None  # ev carries derivatives
        T, n = ev.ineq.shape[0], ev.ineq_jac.shape[-1]
        grad = np.zeros((T + 1, n))
        blocks = np.zeros((T + 1, n, n))
        sub = None
        if ev.eq.size:
            assert ev.eq_jac is not None  # ev carries derivatives
            grad[-1] += ev.eq_jac.T @ (lam_eq + mu * ev.eq)
            blocks[-1] += mu * ev.eq_jac.T @ ev.eq_jac
        shifted = ev.ineq + lam_in / mu  # (T, m_i)
        if active is None:
            active = shifted > 0.0
        # Only the columns active at some step enter the products (a column inactive at every step
        # contributes exact zeros): a few of the (key point, obstacle) rows, rarely a joint limit.
        columns = np.flatnonzero(active.any(axis=0))
        if columns.size:
            J = ev.ineq_jac[:, columns]  # (T, a, n)
            on = active[:, columns]
            w = np.where(on, shifted[:, columns], 0.0)
            grad[1:] += mu * (w[:, None, :] @ J)[:, 0]
            Jw = J * on[:, :, None]
            blocks[1:] += mu * (Jw.transpose(0, 2, 1) @ J)
            P = ev.ineq_jac_prev  # (T, m_c, n) of the last m_c columns: they also move q_{t−1}
            first = ev.ineq.shape[1] - (0 if P is None else P.shape[1])
            interval = columns >= first
            if P is not None and interval.any():
                Pc = P[:, columns[interval] - first]
                grad[:-1] += mu * (w[:, None, interval] @ Pc)[:, 0]
                Pw = Pc * on[:, interval, None]
                blocks[:-1] += mu * (Pw.transpose(0, 2, 1) @ Pc)
                sub = np.zeros((T + 1, n, n))
                sub[1:] = mu * (Jw[:, interval].transpose(0, 2, 1) @ Pc)
        return grad, blocks, sub

    def _predicted(self, ev: Evaluation, shifted: np.ndarray, step: np.ndarray) -> np.ndarray:
        """Linearized g + λ/μ after ``step`` (T, n) over q_1..q_T."""
        assert ev.ineq_jac is not None  # ev carries derivatives
        predicted: np.ndarray = shifted + (ev.ineq_jac @ step[:, :, None])[..., 0]
        P = ev.ineq_jac_prev
        if P is not None and P.shape[1]:
            previous = np.concatenate([np.zeros((1, step.shape[1])), step[:-1]])  # q_0 stays put
            predicted[:, -P.shape[1] :] += (P @ previous[:, :, None])[..., 0]
        return predicted

    def _predicted_violation(self, ev: Evaluation, step: np.ndarray) -> float:
        """Largest constraint violation after ``step`` on the constraints' linearization at ``ev``."""
        assert ev.eq_jac is not None  # ev carries derivatives
        goal = float(np.max(np.abs(ev.eq + ev.eq_jac @ step[-1]))) if ev.eq.size else 0.0
        ineq = float(np.max(self._predicted(ev, ev.ineq, step))) if ev.ineq.size else 0.0
        return max(goal, ineq, 0.0)

    def _model_step(
        self,
        ev: Evaluation,
        lam_eq: np.ndarray,
        lam_in: np.ndarray,
        mu: float,
        damping: float,
        step: np.ndarray,
        extra_grad: np.ndarray,
    ) -> np.ndarray:
        """Refine the Gauss-Newton step on the piecewise-quadratic PHR model of the inequalities.

        The plain step models only the rows active at ``ev``; rows it pushes across g + λ/μ = 0
        (an obstacle constraint entered at another time step) are invisible to it, so the line
        search has to cut it back — at large μ to tiny steps.  A few semismooth-Newton passes on
        the linearized model  ½ μ Σ max(g + λ/μ + J d, 0)²  (active set from the previous step,
        re-solved until it repeats) find the model's minimizer instead.  Falls back to the plain
        step if a pass fails or the result is no descent direction of the true merit function.
        """
        assert ev.system is not None  # ev carries derivatives
        shifted = ev.ineq + lam_in / mu
        active = shifted > 0.0
        refined = step
        for _ in range(_MODEL_PASSES):
            new_active = self._predicted(ev, shifted, refined) > 0.0
            if np.array_equal(new_active, active):
                break
            active = new_active
            grad, blocks, sub = self._constraint_terms(ev, lam_eq, lam_in, mu, active)
            candidate = self._newton_step(ev, damping, (grad, blocks, sub))
            if candidate is None:
                return step
            refined = candidate
        if refined is not step and float(np.sum((ev.system.grad[1:] + extra_grad[1:]) * refined)) >= 0.0:
            return step
        return refined

    def _augmented_lagrangian(
        self,
        problem: Problem,
        Q: np.ndarray,
        lam_eq: np.ndarray,
        lam_in: np.ndarray,
        mu: float,
        start: float,
        *,
        restarted: bool = False,
    ) -> PlanResult:
        opts = self.options
        total_steps = 0
        damping = 1e-6
        prev_violation = np.inf
        status, message = (
            "iteration_limit",
            f"no convergence within {opts.max_outer_iterations} outer iterations",
        )
        # ``ev`` always describes Q; it carries derivatives when the last accepted trial had them.
        ev = problem.evaluate(Q, derivatives=True)
        if restarted:
            # Multipliers and penalty of a nearby solve: they are not "far off", so the first outer
            # iteration need not be an inexact one (that forced a second outer iteration).
            prev_violation = max(_violations(ev, problem.n))
        outer = 0
        for outer in range(1, opts.max_outer_iterations + 1):
            inner_converged = False
            # Inexact inner solves while the multipliers are still far off: minimizing the AL
            # precisely for multipliers about to change is wasted work.
            inner_limit = opts.max_inner_iterations
            if prev_violation > _EARLY_VIOLATION * opts.constraint_tolerance:
                inner_limit = min(inner_limit, _EARLY_INNER_STEPS)
            previous_full = 0.0  # size of the last full (α = 1) step at these multipliers; 0: none
            for _ in range(inner_limit):
                if ev.system is None:
                    ev = problem.evaluate(Q, derivatives=True)
                assert ev.system is not None  # evaluated with derivatives
                merit = self._merit(ev, lam_eq, lam_in, mu)
                terms = self._constraint_terms(ev, lam_eq, lam_in, mu)
                extra_grad = terms[0]
                step = self._newton_step(ev, damping, terms)
                while step is None:
                    damping = max(damping * 10.0, 1e-6)
                    if damping > 1e6:
                        return self._result(
                            problem,
                            Q,
                            ev,
                            "numerical_failure",
                            "Gauss-Newton system is not positive definite",
                            total_steps,
                            outer,
                            start,
                            (lam_eq, lam_in, mu),
                        )
                    step = self._newton_step(ev, damping, terms)
                if ev.ineq.size:
                    step = self._model_step(ev, lam_eq, lam_in, mu, damping, step, extra_grad)
                slope = float(np.sum((ev.system.grad[1:] + extra_grad[1:]) * step))
                total_steps += 1
                # Backtracking (Armijo).  The full step is evaluated with derivatives (unless it is
                # ``final``, below): it is accepted almost always and then serves as the next
                # linearization point.
                alpha, trial_ev, trial = 1.0, None, None
                # Gauss-Newton on the AL converges linearly here: successive full steps shrink by a
                # rate r.  Once the step the next iteration would take, r × this one, is below the
                # tolerance, this full step ends the inner loop (the rule "stop after a step below
                # the tolerance" would spend one more evaluation and step to find that out).
                size = float(np.max(np.abs(step)))
                rate = size / previous_full if previous_full > 0.0 else np.inf
                contracted = rate <= _CONTRACTION_RATE and rate * size < opts.step_tolerance
                # A step that ends the inner loop if accepted in full and meets the constraints on
                # their linearization (so that the solve most likely ends too) needs no derivatives
                # at its trial (re-evaluated at the loop top if the solve goes on after all).
                final = (size < opts.step_tolerance or contracted) and self._predicted_violation(
                    ev, step
                ) <= opts.constraint_tolerance
                for attempt in range(12):
                    trial = Q.copy()
                    trial[1:] += alpha * step
                    trial_ev = problem.evaluate(trial, derivatives=attempt == 0 and not final)
                    trial_merit = self._merit(trial_ev, lam_eq, lam_in, mu)
                    if np.isfinite(trial_merit) and trial_merit <= merit + 1e-4 * alpha * slope:
                        break
                    alpha *= 0.5
                else:
                    # No descent along the GN direction: more damping bends it towards the gradient.
                    damping = min(damping * 100.0, 1e6)
                    if float(np.max(np.abs(step))) < opts.step_tolerance:
                        inner_converged = True
                        break
                    continue
                damping = max(damping / 3.0, 1e-9) if alpha == 1.0 else min(damping * 3.0, 1e6)
                Q, ev = trial, trial_ev
                small_step = alpha * size < opts.step_tolerance or (alpha == 1.0 and contracted)
                small_gain = merit - trial_merit < 1e-9 * (1.0 + abs(merit))
                previous_full = size if alpha == 1.0 else 0.0
                if small_step or small_gain:
                    inner_converged = True
                    break
            violation = max(_violations(ev, problem.n))
            if violation <= opts.constraint_tolerance and inner_converged:
                status, message = "converged", "constraints met and the augmented Lagrangian is stationary"
                break
            if time.perf_counter() - start > opts.max_solve_time:
                status, message = "time_limit", f"stopped after {opts.max_solve_time} s"
                break
            # PHR multiplier update; grow μ if the violation did not shrink by 4×.
            lam_eq = lam_eq + mu * ev.eq
            lam_in = np.maximum(lam_in + mu * ev.ineq, 0.0)
            if violation > 0.25 * prev_violation:
                mu = min(mu * opts.penalty_growth, opts.penalty_max)
            prev_violation = violation
        return self._result(problem, Q, ev, status, message, total_steps, outer, start, (lam_eq, lam_in, mu))

    def _result(
        self,
        problem: Problem,
        Q: np.ndarray,
        ev: Evaluation | None,
        status: str,
        message: str,
        steps: int,
        outer: int,
        start: float,
        multipliers: tuple[np.ndarray, np.ndarray, float] | None,
    ) -> PlanResult:
        if ev is None:
            ev = problem.evaluate(Q, derivatives=False)
        goal_error, limit_violation, obstacle_violation = _violations(ev, problem.n)
        violation = max(goal_error, limit_violation, obstacle_violation)
        success = status not in _INPUT_FAILURES and violation <= self.options.success_tolerance
        if status not in _INPUT_FAILURES and not success and status == "converged":
            status = "infeasible"
        if status in ("iteration_limit", "time_limit") and not success:
            message += f"; constraint violation {violation:.2e}"
        elif status in ("iteration_limit", "time_limit"):
            message += f"; the plan is feasible (violation {violation:.2e})"
        warm = None
        if multipliers is not None:
            lam_eq, lam_in, mu = multipliers
            warm = WarmStart(
                trajectory=Q.copy(), eq_multipliers=lam_eq.copy(), ineq_multipliers=lam_in.copy(), penalty=mu
            )
        return PlanResult(
            trajectory=Q,
            dt=problem.dt,
            success=bool(success),
            status=status,
            message=message,
            cost=ev.cost / problem.cost_scale,
            term_costs={name: value / problem.cost_scale for name, value in ev.terms.items()},
            goal_error=goal_error,
            joint_limit_violation=limit_violation,
            obstacle_violation=obstacle_violation,
            max_violation=violation,
            min_clearance=problem.obstacle_clearance(Q),
            iterations=steps,
            outer_iterations=outer,
            solve_time=time.perf_counter() - start,
            warm_start=warm,
        )


# Inner loop: at most this many Gauss-Newton steps per outer iteration while the violation at the
# last multiplier update exceeds _EARLY_VIOLATION × constraint_tolerance (inexact early AL solves).
_EARLY_INNER_STEPS = 2
_EARLY_VIOLATION = 10.0
# Inner loop: a full step ends it when it is at most this fraction of the previous full step and
# the next one, predicted at the same rate, falls below ``step_tolerance``.
_CONTRACTION_RATE = 0.5
# Semismooth-Newton passes that refine a step's inequality active set (MotionOptimizer._model_step).
_MODEL_PASSES = 5

_INPUT_FAILURES = (
    "invalid_start",
    "start_in_collision",
    "unreachable_goal",
    "goal_in_collision",
    "numerical_failure",
)


def _violations(ev: Evaluation, n: int) -> tuple[float, float, float]:
    """Goal, joint-limit and obstacle violations (each ≥ 0) of an evaluation for n joints.

    ``Problem`` lays out each step's inequalities as 2n joint-limit rows, then the obstacle rows.
    """
    goal = float(np.max(np.abs(ev.eq))) if ev.eq.size else 0.0
    limits, obstacles = ev.ineq[:, : 2 * n], ev.ineq[:, 2 * n :]
    # ≤ 0 means met; annotated so that mypy types the lambda.
    worst: Callable[[np.ndarray], float] = lambda g: max(float(np.max(g)), 0.0) if g.size else 0.0  # noqa: E731
    return goal, worst(limits), worst(obstacles)


def _reach_bound(model: ArmModel, frame: str) -> tuple[np.ndarray, float]:
    """A fixed point of the chain and an upper bound on the distance ``frame`` can get from it.

    The origin of the first moving joint on the frame's chain stays put (its parent is fixed);
    every later joint origin and the frame itself sit at constant distances along the chain, so
    their sum bounds the reach (plus the travel of prismatic joints).
    """
    pm = model.model
    fid = model.frame_id(frame)
    chain_joints = [j for j in pm.supports[pm.frames[fid].parentJoint] if j > 0]
    if not chain_joints:  # a frame on the fixed base reaches only where it already is
        pos = model.kinematics(pin.neutral(pm), [fid], jacobians=False)[0][0, 0]
        return pos, 1e-9
    origin = np.array(pm.jointPlacements[chain_joints[0]].translation)
    reach = float(np.linalg.norm(pm.frames[fid].placement.translation))
    for jid in chain_joints:
        if jid != chain_joints[0]:
            reach += float(np.linalg.norm(pm.jointPlacements[jid].translation))
        if pm.joints[jid].shortname().startswith("JointModelP"):  # prismatic: add its travel
            idx = pm.joints[jid].idx_q
            reach += float(max(abs(pm.lowerPositionLimit[idx]), abs(pm.upperPositionLimit[idx])))
    return origin, reach
