"""Cost terms and constraints of one motion-optimization problem (paper §IV), with derivatives.

A ``Problem`` binds a model, options, context γ and raw weights.  ``evaluate(Q)`` returns every term's
cost, the constraint values and — when asked — the gradient, Gauss-Newton Hessian blocks and
per-step constraint Jacobians.  Trajectories ``Q`` are (T+1, n) with row 0 = q_0 (fixed).

Running costs are time integrals (Σ_t … dt) so that weights mean the same at any horizon.
Velocities are backward differences (q_t − q_{t−1}) / dt, t = 1..T; accelerations central
differences at t = 0..T with rest padding q_{−1} = q_0 and q_{T+1} = q_T (rest-to-rest motion).
"""

from __future__ import annotations

from dataclasses import dataclass

from functools import lru_cache
from typing import cast

import numpy as np
import pinocchio as pin
from scipy.interpolate import CubicSpline

from dlmioc_ros.planning.banded import BlockSystem
from dlmioc_ros.planning.geometry import cylindrical_coordinates, obstacle_axis_frame, signed_distance
from dlmioc_ros.planning.options import PlannerOptions
from dlmioc_ros.planning.parameters import TERM_NAMES, CostWeights
from dlmioc_ros.planning.scene import GraspObject, JointGoal, PlanningContext, PlanningError, PositionGoal
from dlmioc_ros.robot.model import ArmModel, FrameJacobians

__all__ = ["Problem", "Evaluation", "TERM_NAMES", "GraspProfile"]


@dataclass
class Evaluation:
    """Objective and constraints at one trajectory.

    Attributes:
        terms: cost of every term (weighted), by name.
        eq: (m_e,) equality constraint values at t = T (goal); zero when met.
        ineq: (T, m_i) inequality values per step t = 1..T; ≤ 0 when met.
        system: gradient / GN Hessian of the objective (None without derivatives).
        eq_jac: (m_e, n) ∂eq/∂q_T.
        ineq_jac: (T, m_i, n) ∂ineq_t/∂q_t.
        ineq_jac_prev: (T, m_c, n) ∂ineq_t/∂q_{t−1} of the last m_c columns of ``ineq`` (the
            constraints between q_{t−1} and q_t; ``Problem.n_interval``); None without derivatives.
    """

    terms: dict[str, float]
    eq: np.ndarray
    ineq: np.ndarray
    system: BlockSystem | None = None
    eq_jac: np.ndarray | None = None
    ineq_jac: np.ndarray | None = None
    ineq_jac_prev: np.ndarray | None = None

    @property
    def cost(self) -> float:
        return float(sum(self.terms.values()))


class GraspProfile:
    """Surface-width features f_w(z) = (r/r_ref, r', r'' r_ref) of a rotationally symmetric object.

    A cubic spline through the sampled profile gives the features and their z-derivatives.
    """

    def __init__(self, obj: GraspObject) -> None:
        self.obj = obj
        self.r_ref = float(np.max(obj.profile_radii))
        self.spline = CubicSpline(obj.profile_heights, obj.profile_radii, bc_type="natural")

    def features(self, z: float) -> tuple[np.ndarray, np.ndarray]:
        """Features (3,) and d features / dz (3,) at height z (clamped to the sampled range)."""
        lo, hi = self.obj.profile_heights[0], self.obj.profile_heights[-1]
        zc = min(max(z, lo), hi)
        inside = 1.0 if lo < z < hi else 0.0
        d = [float(self.spline(zc, nu)) for nu in range(4)]
        f = np.array([d[0] / self.r_ref, d[1], d[2] * self.r_ref])
        df = inside * np.array([d[1] / self.r_ref, d[2], d[3] * self.r_ref])
        return f, df


class Problem:
    """One motion-optimization problem: model + options + context γ + raw weights."""

    def __init__(
        self, model: ArmModel, options: PlannerOptions, context: PlanningContext, weights: CostWeights
    ) -> None:
        n = model.n_joints
        if context.q_start.shape != (n,):
            raise PlanningError(
                f"q_start must have shape ({n},) for joints {list(model.joint_names)}, "
                f"got {context.q_start.shape}"
            )
        if weights.joint_velocity.shape != (n,):
            raise PlanningError(
                f"weights are for {weights.joint_velocity.shape[0]} joints, the model has {n}"
            )
        if isinstance(context.goal, JointGoal) and context.goal.positions.shape != (n,):
            raise PlanningError(
                f"JointGoal.positions must have shape ({n},), got {context.goal.positions.shape}"
            )
        self.model = model
        self.options = options
        self.context = context
        self.weights = weights
        self.n = n
        self.T = options.horizon
        # The context's own duration (a learned timing) wins over the planner's fixed one.
        self.dt = (context.duration or options.duration) / options.horizon
        self.q_default = model.default_posture

        # Frames evaluated in one kinematics pass: key points, then goal / orientation / grasp frames.
        frames: list[int] = list(model.key_point_frame_ids)

        def slot(fid: int) -> int:
            if fid not in frames:
                frames.append(fid)
            return frames.index(fid)

        names = model.key_point_names
        self.task_slots = np.array(
            [names.index(k) for k in self._resolve(options.task_key_points, names)], dtype=int
        )
        self.collision_slots = np.array(
            [names.index(k) for k in self._resolve(options.collision_key_points, names)], dtype=int
        )
        self.collision_radii = model.key_point_radii[self.collision_slots]
        self.goal_slot = None
        if isinstance(context.goal, PositionGoal):
            frame = context.goal.frame or model.end_effector
            self.goal_slot = slot(model.frame_id(frame))
        self.orientation_slot = slot(model.frame_id(options.orientation_frame or model.end_effector))
        self.ee_slot = slot(model.end_effector_frame_id)
        self.frames = frames
        # Rotations cost a binding call per step and frame: read them only where a term needs them.
        rotation_slots: list[int] = []
        if weights.orientation > 0:
            rotation_slots.append(self.orientation_slot)
        if (
            isinstance(context.goal, PositionGoal)
            and context.goal.orientation is not None
            and self.goal_slot not in rotation_slots
        ):
            assert self.goal_slot is not None  # set above for a PositionGoal
            rotation_slots.append(self.goal_slot)
        self.rotation_slots = tuple(rotation_slots)
        self.orientation_axis = np.asarray(options.orientation_axis, dtype=float)
        self.orientation_direction = np.asarray(options.orientation_direction, dtype=float)
        self.obstacles = context.obstacles
        self.grasp = GraspProfile(context.grasp_object) if context.grasp_object is not None else None
        unit_vel, unit_acc = _unit_smoothness_bands(self.T)
        c_vel2 = weights.joint_velocity / self.dt
        c_acc2 = weights.joint_acceleration / self.dt**3
        self._smooth_diag = unit_vel[:, :, None] * c_vel2 + unit_acc[:, :, None] * c_acc2
        self._smooth_blocks = np.zeros((self.T + 1, 3, n, n))
        idx = np.arange(n)
        self._smooth_blocks[:, :, idx, idx] = self._smooth_diag
        self._obstacle_frames = [obstacle_axis_frame(o) for o in context.obstacles]
        eye = np.eye(n)
        self._limit_jacobian = np.broadcast_to(np.concatenate([eye, -eye]), (self.T, 2 * n, n))
        self.n_eq = (
            0
            if context.goal is None
            else (
                n
                if isinstance(context.goal, JointGoal)
                else 3 + (3 if context.goal.orientation is not None else 0)
            )
        )
        n_pairs = len(self.collision_slots) * len(self.obstacles)
        # Interval constraints: the obstacle rows again at configurations between q_{t−1} and q_t
        # (joint-space interpolation at s = j / (S + 1)), so the margin holds along the motion.
        samples = options.interval_samples if n_pairs else 0
        self.interval_fractions = np.arange(1, samples + 1) / (samples + 1)
        self.n_interval = samples * n_pairs
        self.n_ineq = 2 * n + n_pairs + self.n_interval
        self.cost_scale = 1.0
        """``evaluate`` multiplies every cost term and its derivatives by this (the optimizer sets
        1 / ``CostWeights.overall_scale()``: its iterations then do not depend on the overall scale of
        the weights); constraints are not scaled."""

    def start_clearance(self) -> float:
        """Smallest key-point clearance (m) at q_0; negative means the start penetrates an obstacle."""
        return self.obstacle_clearance(self.context.q_start[None, :])

    @staticmethod
    def _resolve(selection: tuple[str, ...] | None, names: tuple[str, ...]) -> tuple[str, ...]:
        if selection is None:
            return names
        unknown = [k for k in selection if k not in names]
        if unknown:
            raise PlanningError(f"key points {unknown} are not among the model's key points {list(names)}")
        return selection

    # ------------------------------------------------------------------ evaluation
    def evaluate(self, Q: np.ndarray, *, derivatives: bool) -> Evaluation:
        T, n, dt, w = self.T, self.n, self.dt, self.weights
        configurations = Q
        if self.n_interval:
            frac = self.interval_fractions[:, None, None]
            between = (1.0 - frac) * Q[None, :-1] + frac * Q[None, 1:]  # (S, T, n)
            configurations = np.concatenate([Q, between.reshape(-1, n)])
        # Jacobians stay factored (FrameJacobians): the terms expand the few they need densely,
        # the obstacle rows contract theirs directly (``FrameJacobians.project``).
        all_pos, rot, all_jac = self.model.frame_kinematics(
            configurations, self.frames, jacobians=derivatives, rotations=self.rotation_slots
        )
        pos, rot = all_pos[: T + 1], rot[: T + 1]
        jac = None if all_jac is None else all_jac.configurations(slice(0, T + 1))
        system = BlockSystem(T, n, blocks=self._smooth_blocks.copy()) if derivatives else None
        terms: dict[str, float] = {}
        rows = np.arange(1, T + 1)

        # Terms whose weights are all zero are skipped (exactly 0, no derivatives): the tuner and
        # vs_komo often zero most of them, and each costs a dozen small numpy calls.
        # Joint velocity: Σ_t w_j dt ((q_t − q_{t−1})/dt)²  -> residual sqrt(w_j/dt) Δq.
        terms["joint_velocity"] = 0.0
        if np.any(w.joint_velocity):
            c_vel = np.sqrt(w.joint_velocity / dt)
            terms["joint_velocity"] = float(np.sum((c_vel * np.diff(Q, axis=0)) ** 2))
        # Joint acceleration with rest padding: Σ_{t=0..T} w_j dt (Δ²q_t / dt²)².
        padded = np.vstack([Q[:1], Q, Q[-1:]])
        ddq = padded[2:] - 2.0 * padded[1:-1] + padded[:-2]
        c_acc = np.sqrt(w.joint_acceleration / dt**3)
        terms["joint_acceleration"] = float(np.sum((c_acc * ddq) ** 2))
        if system is not None:
            system.grad += self._smoothness_gradient(Q)

        # Joint-limit proximity: Σ_t w dt max(0, q − (q_max − ε), (q_min + ε) − q)².
        c_jl = w.joint_limit * dt
        terms["joint_limit"] = 0.0
        if c_jl > 0:
            eps = self.options.joint_limit_margin
            over = Q[1:] - (self.model.upper - eps)
            under = (self.model.lower + eps) - Q[1:]
            viol = np.maximum(np.maximum(over, under), 0.0)
            terms["joint_limit"] = float(c_jl * np.sum(viol**2))
            if system is not None:
                sign = np.where(over > under, 1.0, -1.0) * (viol > 0)
                grad = np.zeros_like(Q)
                hdiag = np.zeros_like(Q)
                grad[1:] = 2.0 * c_jl * viol * sign
                hdiag[1:] = 2.0 * c_jl * (viol > 0)
                system.add_diagonal(grad, hdiag)

        # Running and terminal posture potentials.
        c_post = 0.5 * w.posture * dt
        terms["posture"] = terms["terminal_posture"] = 0.0
        if c_post > 0 or w.terminal_posture > 0:
            dev = Q[1:] - self.q_default
            terms["posture"] = float(c_post * np.sum(dev**2))
            dev_t = Q[-1] - self.q_default
            terms["terminal_posture"] = float(0.5 * w.terminal_posture * np.sum(dev_t**2))
            if system is not None:
                grad = np.zeros_like(Q)
                hdiag = np.zeros_like(Q)
                grad[1:] = 2.0 * c_post * dev
                hdiag[1:] = 2.0 * c_post
                grad[-1] += w.terminal_posture * dev_t
                hdiag[-1] += w.terminal_posture
                system.add_diagonal(grad, hdiag)

        self._task_velocity(pos, jac, system, terms, rows)
        self._orientation(rot, jac, system, terms, rows)
        self._grasp(pos, jac, system, terms)

        if self.cost_scale != 1.0:
            terms = {name: value * self.cost_scale for name, value in terms.items()}
            if system is not None:
                system.grad *= self.cost_scale
                system.blocks *= self.cost_scale
        eq, eq_jac = self._goal(Q, pos, rot, jac)
        ineq, ineq_jac, ineq_jac_prev = self._inequalities(Q, all_pos, all_jac)
        return Evaluation(
            terms=terms,
            eq=eq,
            ineq=ineq,
            system=system,
            eq_jac=eq_jac,
            ineq_jac=ineq_jac,
            ineq_jac_prev=ineq_jac_prev,
        )

    def _smoothness_gradient(self, Q: np.ndarray) -> np.ndarray:
        """Gradient H Q of the quadratic joint smoothness terms (their Hessian H is constant)."""
        D = self._smooth_diag  # (T+1, 3, n): D[t, k] = diagonal of block (t, t−k)
        g: np.ndarray = D[:, 0] * Q
        g[1:] += D[1:, 1] * Q[:-1]
        g[:-1] += D[1:, 1] * Q[1:]
        g[2:] += D[2:, 2] * Q[:-2]
        g[:-2] += D[2:, 2] * Q[2:]
        return g

    def _task_velocity(
        self,
        pos: np.ndarray,
        jac: FrameJacobians | None,
        system: BlockSystem | None,
        terms: dict[str, float],
        rows: np.ndarray,
    ) -> None:
        """½ Σ_t Σ_k ‖d/dt φ(x_k)‖² dt with φ = ambient coordinates ⊕ weighted cylindrical ones."""
        w, dt = self.weights, self.dt
        c_amb = np.sqrt(w.task_velocity / (2.0 * dt))
        c_rad = np.sqrt(w.cylinder_radial / (2.0 * dt))
        c_ang = np.sqrt(w.cylinder_angular / (2.0 * dt))
        cylinder = bool(self.obstacles) and (c_rad > 0 or c_ang > 0)
        if c_amb == 0 and not cylinder:  # no part has weight: skip (and the dense Jacobians)
            terms["task_velocity"] = terms["cylinder_radial"] = terms["cylinder_angular"] = 0.0
            return
        X = pos[:, self.task_slots]  # (T+1, K, 3)
        JX = jac[:, self.task_slots, :3] if jac is not None else None  # (T+1, K, 3, n), dense
        dX = X[1:] - X[:-1]
        terms["task_velocity"] = float(np.sum((c_amb * dX) ** 2))
        # Residuals of all parts are stacked and added to the system in one call (fewer, larger
        # matrix products): per segment t, rows depend on q_t (offset 0) and q_{t−1} (offset −1).
        S, K = dX.shape[0], dX.shape[1]
        res_parts: list[np.ndarray] = []
        jt_parts: list[np.ndarray] = []
        jp_parts: list[np.ndarray] = []
        if K == 0:
            terms["cylinder_radial"] = terms["cylinder_angular"] = 0.0
            return
        if system is not None and c_amb > 0:
            assert JX is not None  # derivatives were asked for: jac is set
            res_parts.append((c_amb * dX).reshape(S, K * 3))
            jt_parts.append((c_amb * JX[1:]).reshape(S, K * 3, -1))
            jp_parts.append((-c_amb * JX[:-1]).reshape(S, K * 3, -1))
        terms["cylinder_radial"] = 0.0
        terms["cylinder_angular"] = 0.0
        if cylinder:
            ell2 = self.options.obstacle_influence**2
            JX2 = np.concatenate([JX, JX], axis=1) if JX is not None else None  # radial and angular rows
            for obstacle, frame in zip(self.obstacles, self._obstacle_frames):
                rho, theta, g_rho, g_theta = cylindrical_coordinates(X, frame)
                s, g_s = signed_distance(X, obstacle)
                s_pos = np.maximum(s, 0.0)
                # Proximity weight m = exp(−s₊² / 4ℓ²) (its square is the metric weight exp(−s₊²/2ℓ²)).
                m = np.exp(-(s_pos**2) / (4.0 * ell2))
                g_m = (-m * s_pos / (2.0 * ell2))[..., None] * g_s
                m_bar = 0.5 * (m[1:] + m[:-1])
                d_rho = rho[1:] - rho[:-1]
                rho_bar = 0.5 * (rho[1:] + rho[:-1])
                d_theta = np.angle(np.exp(1j * (theta[1:] - theta[:-1])))  # wrapped to (−π, π]
                r_rad = c_rad * m_bar * d_rho
                r_ang = c_ang * m_bar * rho_bar * d_theta
                terms["cylinder_radial"] += float(np.sum(r_rad**2))
                terms["cylinder_angular"] += float(np.sum(r_ang**2))
                if system is None:
                    continue
                assert JX2 is not None  # derivatives were asked for: jac is set
                hm_t, hm_p = 0.5 * g_m[1:], 0.5 * g_m[:-1]
                dr_t = c_rad * (hm_t * d_rho[..., None] + m_bar[..., None] * g_rho[1:])
                dr_p = c_rad * (hm_p * d_rho[..., None] - m_bar[..., None] * g_rho[:-1])
                da_t = c_ang * (
                    (hm_t * rho_bar[..., None] + 0.5 * m_bar[..., None] * g_rho[1:]) * d_theta[..., None]
                    + (m_bar * rho_bar)[..., None] * g_theta[1:]
                )
                da_p = c_ang * (
                    (hm_p * rho_bar[..., None] + 0.5 * m_bar[..., None] * g_rho[:-1]) * d_theta[..., None]
                    - (m_bar * rho_bar)[..., None] * g_theta[:-1]
                )
                res_parts.append(np.concatenate([r_rad, r_ang], axis=1))  # (T, 2K)
                # Chain rule through the key-point Jacobians: (S, 2K, 3) @ (S, 2K, 3, n) row by row.
                jt_parts.append(_rows_times(np.concatenate([dr_t, da_t], axis=1), JX2[1:]))
                jp_parts.append(_rows_times(np.concatenate([dr_p, da_p], axis=1), JX2[:-1]))
        if res_parts:
            assert system is not None  # residuals are only collected with a system
            system.add_residuals(
                rows,
                np.concatenate(res_parts, axis=1),
                [(0, np.concatenate(jt_parts, axis=1)), (-1, np.concatenate(jp_parts, axis=1))],
            )

    def _orientation(
        self,
        rot: np.ndarray,
        jac: FrameJacobians | None,
        system: BlockSystem | None,
        terms: dict[str, float],
        rows: np.ndarray,
    ) -> None:
        """½ Σ_t w dt ‖n − R_t a‖²: pull a body axis a towards a world direction n."""
        w = self.weights.orientation
        if w == 0.0:
            terms["orientation"] = 0.0
            return
        c = np.sqrt(0.5 * w * self.dt)
        axis_world = (
            rot[1:, self.rotation_slots.index(self.orientation_slot)] @ self.orientation_axis
        )  # (T, 3)
        residual = c * (self.orientation_direction - axis_world)
        terms["orientation"] = float(np.sum(residual**2))
        if system is not None:
            assert jac is not None  # derivatives were asked for: jac is set
            # d(R a) = ω × (R a) = −[R a]× J_ω dq, so ∂r/∂q = c [R a]× J_ω.
            j_omega = jac[1:, self.orientation_slot, 3:]
            j = c * np.cross(axis_world[:, :, None], j_omega, axisa=1, axisb=1, axisc=1)
            system.add_residuals(rows, residual, [(0, j)])

    def _grasp(
        self, pos: np.ndarray, jac: FrameJacobians | None, system: BlockSystem | None, terms: dict[str, float]
    ) -> None:
        """Terminal grasp potential of the palm against the object (paper V-E)."""
        if self.grasp is None:
            terms["grasp"] = 0.0
            return
        w = self.weights
        obj = self.grasp.obj
        p = pos[-1, self.ee_slot]
        rel = p - obj.base
        z = float(rel @ obj.axis)
        horizontal = rel - z * obj.axis
        cost = 0.5 * w.grasp_axis * float(horizontal @ horizontal)
        # Height cost g(z): centre-of-mass pull, soft barriers at the ends, surface-width cost.
        ell = self.options.grasp_end_length
        beta = 1.0 / self.options.grasp_surface_length**2
        dz_c = z - obj.center_of_mass_height
        g = 0.5 * w.grasp_center * dz_c**2
        g1 = w.grasp_center * dz_c
        g2 = w.grasp_center
        for sgn, dist in ((1.0, z), (-1.0, obj.height - z)):
            e = np.exp(-dist / ell)
            g += w.grasp_ends * e
            g1 += -sgn * w.grasp_ends * e / ell
            g2 += w.grasp_ends * e / ell**2
        if w.grasp_surface_scale > 0:
            f, df = self.grasp.features(z)
            expo = float(np.clip(w.grasp_surface @ f, -50.0, 50.0))
            bump = np.exp(-0.5 * beta * dz_c**2)
            a = np.exp(expo) - 1.0
            da = np.exp(expo) * float(w.grasp_surface @ df)
            g += w.grasp_surface_scale * a * bump
            g1 += w.grasp_surface_scale * (da - a * beta * dz_c) * bump
            # Second derivative is only used for the Newton model; drop the curvature of f_w.
            g2 += w.grasp_surface_scale * abs(a) * beta * bump
        terms["grasp"] = cost + g
        if system is None:
            return
        assert jac is not None  # derivatives were asked for: jac is set
        J = jac[-1, self.ee_slot, :3]  # (3, n)
        P = np.eye(3) - np.outer(obj.axis, obj.axis)
        jh = P @ J
        jz = obj.axis @ J
        system.grad[-1] += w.grasp_axis * jh.T @ horizontal + g1 * jz
        system.blocks[-1, 0] += w.grasp_axis * jh.T @ jh + max(g2, 0.0) * np.outer(jz, jz)

    def _goal(
        self, Q: np.ndarray, pos: np.ndarray, rot: np.ndarray, jac: FrameJacobians | None
    ) -> tuple[np.ndarray, np.ndarray | None]:
        goal = self.context.goal
        if goal is None:
            return np.zeros(0), (np.zeros((0, self.n)) if jac is not None else None)
        if isinstance(goal, JointGoal):
            return Q[-1] - goal.positions, (np.eye(self.n) if jac is not None else None)
        h = [pos[-1, self.goal_slot] - goal.position]
        j = [jac[-1, self.goal_slot, :3]] if jac is not None else []
        if goal.orientation is not None:
            R = rot[-1, self.rotation_slots.index(self.goal_slot)]
            R_err = goal.orientation.T @ R
            h.append(pin.log3(R_err))
            if jac is not None:
                # log3 derivative times the body angular velocity Jacobian Rᵀ J_ω.
                j.append(pin.Jlog3(R_err) @ R.T @ jac[-1, self.goal_slot, 3:])
        return np.concatenate(h), (np.vstack(j) if jac is not None else None)

    def _inequalities(
        self, Q: np.ndarray, pos: np.ndarray, jac: FrameJacobians | None
    ) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None]:
        """Per step t = 1..T: joint limits (2n), obstacle clearance per (key point, obstacle) at q_t,
        then (``n_interval`` columns) the same per interval sample between q_{t−1} and q_t.

        ``pos`` / ``jac`` cover the waypoints q_0..q_T followed by the (S, T) interval samples.
        Returns the values, ∂/∂q_t of every column and ∂/∂q_{t−1} of the interval columns.
        """
        q = Q[1:]
        T = self.T
        parts = [q - self.model.upper, self.model.lower - q]
        jparts: list[np.ndarray] = []
        prev_parts: list[np.ndarray] = []
        if jac is not None:
            jparts = [self._limit_jacobian]
        if self.obstacles and self.collision_slots.size:
            S, K = self.interval_fractions.size, self.collision_slots.size
            # Waypoints t = 1..T and interval samples (S, T) in one array per obstacle: rows 1.. of
            # the evaluated configurations.
            X = pos[1:, self.collision_slots]
            sampled = None if jac is None else jac.configurations(slice(1, None))
            margin = self.options.obstacle_margin + self.collision_radii
            interval_values, interval_jac = [], []
            for obstacle in self.obstacles:
                dist, g_s = signed_distance(X, obstacle)  # ((1 + S) T, K)
                values = margin - dist
                parts.append(values[:T])
                if S:
                    interval_values.append(values[T:].reshape(S, T, K).transpose(1, 0, 2).reshape(T, S * K))
                if sampled is not None:
                    # ((1 + S) T, K, n) ∂/∂ of the sampled configuration, without the dense Jacobians.
                    dg = -sampled.project(g_s, self.collision_slots)
                    jparts.append(dg[:T])
                    if S:
                        interval_jac.append(dg[T:].reshape(S, T, K, -1).transpose(1, 0, 2, 3))
            if S:
                parts.extend(interval_values)
                if jac is not None:
                    # q(s) = (1 − s) q_{t−1} + s q_t: the chain rule splits each row's Jacobian.
                    frac = self.interval_fractions[None, :, None, None]
                    for dg_sub in interval_jac:  # (T, S, K, n)
                        jparts.append((frac * dg_sub).reshape(T, S * K, -1))
                        prev_parts.append(((1.0 - frac) * dg_sub).reshape(T, S * K, -1))
        ineq = np.concatenate(parts, axis=1)
        if jac is None:
            return ineq, None, None
        prev = np.concatenate(prev_parts, axis=1) if prev_parts else None
        return ineq, np.concatenate(jparts, axis=1), prev

    def interval_clearance(self, Q: np.ndarray, substeps: int = 10) -> float:
        """Smallest clearance (m) along the joint-space interpolation of Q, ``substeps`` per interval."""
        frac = np.arange(substeps + 1)[:, None, None] / substeps
        dense = ((1.0 - frac) * Q[None, :-1] + frac * Q[None, 1:]).reshape(-1, self.n)
        return self.obstacle_clearance(dense)

    def obstacle_clearance(self, Q: np.ndarray) -> float:
        """Smallest (surface distance − key-point radius) over all steps, key points and obstacles."""
        if not self.obstacles or self.collision_slots.size == 0:
            return float("inf")
        pos = self.model.kinematics(Q, self.frames, jacobians=False)[0][:, self.collision_slots]
        return float(min(np.min(signed_distance(pos, o)[0] - self.collision_radii) for o in self.obstacles))


@lru_cache(maxsize=32)
def _unit_smoothness_bands(T: int) -> tuple[np.ndarray, np.ndarray]:
    """Band diagonals (T+1, 3) of 2AᵀA for unit-weight velocity and acceleration residuals.

    Velocity rows: q_t − q_{t−1}, t = 1..T.  Acceleration rows: q_{t+1} − 2q_t + q_{t−1},
    t = 0..T, on the rest-padded sequence (q_{−1} = q_0, q_{T+1} = q_T).  Entry [t, k] is
    H[t, t−k].  Built densely once per horizon: clear and exact.
    """
    A_v = np.zeros((T, T + 1))
    A_v[np.arange(T), np.arange(1, T + 1)] = 1.0
    A_v[np.arange(T), np.arange(T)] = -1.0
    A_a = np.zeros((T + 1, T + 1))
    for t in range(T + 1):
        for offset, coeff in ((-1, 1.0), (0, -2.0), (1, 1.0)):
            A_a[t, min(max(t + offset, 0), T)] += coeff
    bands = []
    for A in (A_v, A_a):
        H = 2.0 * A.T @ A
        band = np.zeros((T + 1, 3))
        for k in range(3):
            band[k:, k] = np.diagonal(H, -k)
        band.setflags(write=False)
        bands.append(band)
    return bands[0], bands[1]


def _rows_times(vectors: np.ndarray, jacobians: np.ndarray) -> np.ndarray:
    """(..., 3) row vectors times (..., 3, n) Jacobians -> (..., n); matmul beats einsum here."""
    return cast(np.ndarray, (vectors[..., None, :] @ jacobians)[..., 0, :])
