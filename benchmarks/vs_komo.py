"""This planner against KOMO (C++, the ``robotic`` package) on the same Franka Panda reach problems.

    python benchmarks/vs_komo.py [--horizons 20 50] [--contexts 6] [--rounds 3] [--seed 3]
                                 [--scales 0.01 0.1 1 10] [--no-komo] [--json FILE]

The problem, identical on both sides:
- robot: the Panda of ``robotic``'s ``panda/panda.g`` (7 joints, KOMO's joint limits, joint 6 in
  [0.5, 3.0]); this planner loads ``PANDA_URDF``, a URDF written from the same joint origins, and
  the run checks that both put the gripper and every collision capsule at the same place (1e-6 m);
- context: a start near KOMO's default posture, a goal point for the gripper (the end-effector
  position of another random configuration), one sphere obstacle near the straight path, clear of
  the start and goal postures (``plan_speed.make_contexts``); T steps over 1 s, rest at both ends;
- constraints: joint limits, gripper at the goal at t = T, ``MARGIN`` clearance to the obstacle;
- objective: squared joint accelerations only (KOMO's control cost of order 2, scale 1; here
  ``joint_acceleration`` = 1 per joint, every other weight 0).
Collision models: KOMO uses its own collision capsules (``panda_coll0..7``, ``palm``) with its
standard collision objective, ``FS.accumulatedCollisions`` = 0 at every waypoint, against the sphere
grown by ``MARGIN`` (that objective has no margin; it also keeps KOMO's self-collision pairs apart,
extra work on KOMO's side; per-pair ``FS.negDistance`` inequalities with the margin were measured
~2x slower).  This planner covers the 8 moving capsules with 28 key-point spheres (spaced along each
capsule axis, radius enlarged so that their union contains the capsule) and keeps them ``MARGIN``
from the sphere at the waypoints and, with ``interval_samples``, between them.

Per round and context, for each T, the solvers run alternately (the order flips every round): KOMO
cold (KOMO construction + NLP solve), this planner cold, this planner warm after a ~5 % change of
the weights.  Both solutions go through this file's own forward kinematics (numpy, from the joint
table): joint-limit excess, gripper goal error, and the capsule clearance at the waypoints and at
10 sub-steps per interval (joint-space interpolation).  Printed: every round's median ratio, the
medians over contexts and rounds, and (``--scales``) this planner's cold time at several overall
scales of the weights, with the largest change of the plan across scales.  Without ``robotic``
(or with ``--no-komo``) only this planner's side runs and the table says KOMO is unavailable.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import platform
import statistics
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from dlmioc_ros import planning
from dlmioc_ros.robot import ArmModel, KeyPoint

MARGIN = 0.02  # m, clearance both solvers keep from the obstacle
DURATION = 1.0  # s, KOMO's one phase
GOAL_TOLERANCE = 2e-3  # m, a solution counts as feasible within this goal error ...
LIMIT_TOLERANCE = 1e-3  # rad ... this joint-limit excess, and no penetration of the obstacle
SUBSTEPS = 10  # clearance checked at this many sub-steps per interval

# Joint origins (xyz, rpy) of the Panda, parent link -> link i, as in franka_description and
# robotic's panda.g; limits are KOMO's (panda.g narrows joint 6 to [0.5, 3.0]).
_JOINTS = (
    ((0.0, 0.0, 0.333), (0.0, 0.0, 0.0), (-2.8973, 2.8973)),
    ((0.0, 0.0, 0.0), (-np.pi / 2, 0.0, 0.0), (-1.7628, 1.7628)),
    ((0.0, -0.316, 0.0), (np.pi / 2, 0.0, 0.0), (-2.8973, 2.8973)),
    ((0.0825, 0.0, 0.0), (np.pi / 2, 0.0, 0.0), (-3.0718, -0.0698)),
    ((-0.0825, 0.384, 0.0), (-np.pi / 2, 0.0, 0.0), (-2.8973, 2.8973)),
    ((0.0, 0.0, 0.0), (np.pi / 2, 0.0, 0.0), (0.5, 3.0)),
    ((0.088, 0.0, 0.0), (np.pi / 2, 0.0, 0.0), (-2.8973, 2.8973)),
)
# Fixed frames on link 7: the hand (flange 0.107 m, turned −45°) and KOMO's ``gripper`` point.
_HAND = ((0.0, 0.0, 0.107), (0.0, 0.0, -np.pi / 4))
_GRIPPER = (0.0, 0.0, 0.2105)
# KOMO's moving collision capsules (panda.g): name, link (8 = hand), centre and axis in that link's
# frame, length, radius; and how many key-point spheres cover each here (28 in all).
CAPSULES = (
    ("panda_coll1", 1, (0.0, 0.0, -0.15), (0.0, 0.0, 1.0), 0.2, 0.08, 4),
    ("panda_coll2", 2, (0.0, 0.0, 0.0), (0.0, 0.0, 1.0), 0.12, 0.12, 3),
    ("panda_coll3", 3, (0.0, 0.0, -0.15), (0.0, 0.0, 1.0), 0.2, 0.08, 4),
    ("panda_coll4", 4, (0.0, 0.0, 0.0), (0.0, 0.0, 1.0), 0.12, 0.08, 3),
    ("panda_coll5", 5, (0.0, 0.02, -0.2), (0.0, 0.0, 1.0), 0.22, 0.09, 4),
    ("panda_coll6", 6, (0.0, 0.0, -0.04), (0.0, 0.0, 1.0), 0.1, 0.07, 3),
    ("panda_coll7", 7, (0.0, 0.0, 0.01), (0.0, 0.0, 1.0), 0.1, 0.07, 3),
    ("palm", 8, (0.0, 0.0, 0.0), (0.0, 1.0, 0.0), 0.14, 0.07, 4),
)
DEFAULT_POSTURE = (0.0, -0.5, 0.0, -2.0, 0.0, 2.0, -0.5)  # panda.g's q
END_EFFECTOR = "gripper"


def _link(i: int) -> str:
    return "panda_hand" if i == 8 else f"panda_link{i}"


def _key_points() -> list[tuple[str, int, np.ndarray, float]]:
    """(frame, link, position in the link, radius) of the spheres covering every capsule."""
    points = []
    for name, link, centre, axis, length, radius, count in CAPSULES:
        spacing = length / (count - 1)
        cover = float(np.hypot(radius, spacing / 2))  # union of the spheres contains the capsule
        for k in range(count):
            offset = np.asarray(centre) + (k * spacing - length / 2) * np.asarray(axis)
            points.append((f"kp_{name}_{k}", link, offset, cover))
    return points


def panda_urdf() -> str:
    """The URDF this planner loads: the Panda chain, the hand, the gripper and key-point frames."""
    fmt = lambda v: " ".join(f"{x:.12g}" for x in v)  # noqa: E731
    parts = ['<robot name="panda_komo">', '  <link name="panda_link0"/>']
    for i, (xyz, rpy, (lo, hi)) in enumerate(_JOINTS, start=1):
        parts += [
            f'  <link name="panda_link{i}"/>',
            f'  <joint name="panda_joint{i}" type="revolute">',
            f'    <parent link="panda_link{i - 1}"/><child link="panda_link{i}"/>',
            f'    <origin xyz="{fmt(xyz)}" rpy="{fmt(rpy)}"/><axis xyz="0 0 1"/>',
            f'    <limit lower="{lo}" upper="{hi}" effort="87" velocity="2.6"/>',
            "  </joint>",
        ]
    fixed = [
        ("panda_hand", "panda_link7", _HAND[0], _HAND[1]),
        (END_EFFECTOR, "panda_link7", _GRIPPER, (0, 0, 0)),
    ]
    fixed += [(frame, _link(link), tuple(pos), (0, 0, 0)) for frame, link, pos, _ in _key_points()]
    for child, parent, xyz, rpy in fixed:
        parts += [
            f'  <link name="{child}"/>',
            f'  <joint name="{child}_fixed" type="fixed"><parent link="{parent}"/><child link="{child}"/>'
            f'<origin xyz="{fmt(xyz)}" rpy="{fmt(rpy)}"/></joint>',
        ]
    return "\n".join(parts + ["</robot>"]) + "\n"


def panda_model() -> ArmModel:
    return ArmModel.from_urdf_string(
        panda_urdf(),
        key_points=[KeyPoint(frame, radius) for frame, _, _, radius in _key_points()],
        end_effector=END_EFFECTOR,
        default_posture=DEFAULT_POSTURE,
    )


# ------------------------------------------------------------------ the benchmark's own kinematics
def _rotation(rpy: tuple[float, float, float]) -> np.ndarray:
    r, p, y = rpy
    rx = np.array([[1, 0, 0], [0, np.cos(r), -np.sin(r)], [0, np.sin(r), np.cos(r)]])
    ry_ = np.array([[np.cos(p), 0, np.sin(p)], [0, 1, 0], [-np.sin(p), 0, np.cos(p)]])
    rz = np.array([[np.cos(y), -np.sin(y), 0], [np.sin(y), np.cos(y), 0], [0, 0, 1]])
    return rz @ ry_ @ rx


def _transform(xyz, rpy) -> np.ndarray:
    M = np.eye(4)
    M[:3, :3], M[:3, 3] = _rotation(rpy), xyz
    return M


def link_poses(Q: np.ndarray) -> np.ndarray:
    """(N, 9, 4, 4) world poses of links 0..7 and the hand for configurations (N, 7)."""
    Q = np.atleast_2d(Q)
    out = np.empty((Q.shape[0], 9, 4, 4))
    for n, q in enumerate(Q):
        M = np.eye(4)
        out[n, 0] = M
        for i, (xyz, rpy, _) in enumerate(_JOINTS):
            M = M @ _transform(xyz, rpy) @ _transform((0, 0, 0), (0, 0, q[i]))
            out[n, i + 1] = M
        out[n, 8] = M @ _transform(*_HAND)
    return out


def check(Q: np.ndarray, context: planning.PlanningContext) -> dict[str, float]:
    """Joint-limit excess, gripper goal error and capsule clearance (waypoints, sub-steps) of Q."""
    lower = np.array([lim[0] for _, _, lim in _JOINTS])
    upper = np.array([lim[1] for _, _, lim in _JOINTS])
    excess = float(max(np.max(Q - upper), np.max(lower - Q), 0.0))
    frac = np.arange(SUBSTEPS + 1)[:, None, None] / SUBSTEPS
    dense = ((1 - frac) * Q[None, :-1] + frac * Q[None, 1:]).transpose(1, 0, 2).reshape(-1, Q.shape[1])
    poses = link_poses(dense)
    tip = (poses[-1, 7] @ np.array([*_GRIPPER, 1.0]))[:3]
    assert isinstance(context.goal, planning.PositionGoal)
    goal_error = float(np.linalg.norm(tip - context.goal.position))
    obstacle = context.obstacles[0]
    assert isinstance(obstacle, planning.Sphere)
    clearance = np.full(dense.shape[0], np.inf)
    for _, link, centre, axis, length, radius, _ in CAPSULES:
        R, p = poses[:, link, :3, :3], poses[:, link, :3, 3]
        mid = p + R @ np.asarray(centre)
        half = (R @ np.asarray(axis)) * length / 2
        a, b = mid - half, mid + half
        ab = b - a
        s = np.clip(np.sum((obstacle.center - a) * ab, axis=1) / np.sum(ab * ab, axis=1), 0.0, 1.0)
        closest = a + s[:, None] * ab
        gap = np.linalg.norm(obstacle.center - closest, axis=1) - radius - obstacle.radius
        clearance = np.minimum(clearance, gap)
    at_waypoints = clearance.reshape(-1, SUBSTEPS + 1)[:, [0, -1]]  # both ends of every interval
    return {
        "limit_excess": excess,
        "goal_error_mm": 1e3 * goal_error,
        "clearance_waypoints_mm": 1e3 * float(np.min(at_waypoints)),
        "clearance_substeps_mm": 1e3 * float(np.min(clearance)),
        "feasible": bool(
            excess <= LIMIT_TOLERANCE and goal_error <= GOAL_TOLERANCE and np.min(clearance) >= 0.0
        ),
        "acceleration_cost": acceleration_cost(Q),
    }


def acceleration_cost(Q: np.ndarray) -> float:
    """Σ_t dt ‖q̈_t‖² with rest padding at both ends: the objective both solvers minimize."""
    dt = DURATION / (Q.shape[0] - 1)
    padded = np.vstack([Q[:1], Q, Q[-1:]])
    ddq = (padded[2:] - 2 * padded[1:-1] + padded[:-2]) / dt**2
    return float(dt * np.sum(ddq**2))


# ------------------------------------------------------------------------------------- solvers
def komo_available() -> bool:
    if importlib.util.find_spec("robotic") is None:
        return False
    try:
        import robotic  # noqa: F401  (needs liblapack3)
    except ImportError:
        return False
    return True


class Komo:
    """KOMO on panda.g with the context's obstacle: acceleration cost, limits, goal, clearance."""

    def __init__(self) -> None:
        import robotic as ry

        self.ry = ry
        self.config = ry.Config()
        self.config.addFile(ry.raiPath("panda/panda.g"))
        self.obstacle = self.config.addFrame("obstacle").setShape(ry.ST.sphere, [0.08]).setContact(1)

    def geometry_error(self, model: ArmModel, rng: np.random.Generator) -> float:
        """Largest distance (m) between KOMO's and this file's gripper and capsule centres."""
        C, worst = self.config, 0.0
        lower, upper = C.getJointLimits()
        if not (np.allclose(lower, model.lower) and np.allclose(upper, model.upper)):
            return float("inf")
        for _ in range(5):
            q = rng.uniform(model.lower, model.upper)
            C.setJointState(q)
            poses = link_poses(q[None])[0]
            ours = {END_EFFECTOR: (poses[7] @ np.array([*_GRIPPER, 1.0]))[:3]}
            for name, link, centre, *_ in CAPSULES:
                ours[name] = (poses[link] @ np.array([*centre, 1.0]))[:3]
            for name, position in ours.items():
                worst = max(worst, float(np.linalg.norm(C.getFrame(name).getPosition() - position)))
            worst = max(worst, float(np.max(np.abs(model.end_effector_positions(q) - ours[END_EFFECTOR]))))
        return worst

    def solve(self, context: planning.PlanningContext, horizon: int) -> tuple[np.ndarray, float]:
        ry = self.ry
        obstacle = context.obstacles[0]
        assert isinstance(obstacle, planning.Sphere) and isinstance(context.goal, planning.PositionGoal)
        started = time.perf_counter()
        self.config.setJointState(context.q_start)
        # KOMO's collision objective has no margin: the sphere grows by it instead.
        self.obstacle.setShape(ry.ST.sphere, [obstacle.radius + MARGIN]).setPosition(obstacle.center)
        komo = ry.KOMO(self.config, DURATION, horizon, 2, True)
        komo.addControlObjective([], 2, 1.0)
        komo.addObjective([], ry.FS.jointLimits, [], ry.OT.ineq, [1e1])
        komo.addObjective([1.0], ry.FS.position, [END_EFFECTOR], ry.OT.eq, [1e1], context.goal.position)
        komo.addObjective([1.0], ry.FS.qItself, [], ry.OT.eq, [1e1], [], 1)  # rest at the end
        komo.addObjective([], ry.FS.accumulatedCollisions, [], ry.OT.eq, [1e1])
        ry.NLP_Solver(komo.nlp(), verbose=0).solve()
        elapsed = time.perf_counter() - started
        return np.vstack([context.q_start, komo.getPath()]), elapsed


def planner_weights(model: ArmModel, scale: float = 1.0) -> planning.CostWeights:
    n = model.n_joints
    return planning.CostWeights(joint_velocity=np.zeros(n), joint_acceleration=np.full(n, scale))


# ----------------------------------------------------------------------------------------- main
def _median(values: list[float]) -> float | None:
    return statistics.median(values) if values else None


def run(args: argparse.Namespace) -> dict[str, Any]:
    import importlib.util as iu

    spec = iu.spec_from_file_location("plan_speed", Path(__file__).with_name("plan_speed.py"))
    assert spec is not None and spec.loader is not None
    plan_speed = iu.module_from_spec(spec)
    spec.loader.exec_module(plan_speed)

    model = panda_model()
    rng = np.random.default_rng(args.seed)
    contexts, drawn = plan_speed.make_contexts(
        model, args.contexts, rng, planning.PlannerOptions(duration=DURATION, obstacle_margin=MARGIN)
    )
    komo = Komo() if (not args.no_komo and komo_available()) else None
    geometry = komo.geometry_error(model, rng) if komo is not None else None
    if geometry is not None and geometry > 1e-6:
        raise SystemExit(f"vs_komo: KOMO's Panda and PANDA_URDF differ by {geometry:.2e} m")
    print(
        f"Panda, {len(model.key_points)} key-point spheres over {len(CAPSULES)} capsules, margin "
        f"{1e3 * MARGIN:.0f} mm; {len(contexts)} contexts x {args.rounds} rounds"
    )
    if komo is None:
        why = (
            "--no-komo"
            if args.no_komo
            else "the optional 'robotic' package (and Debian's liblapack3) is absent"
        )
        print(f"KOMO unavailable ({why}): only this planner's side runs; `pip install robotic` to compare")
    else:
        print(f"KOMO: robotic's panda/panda.g; geometry matches PANDA_URDF to {geometry:.1e} m")
    results: dict[str, Any] = {}
    for horizon in args.horizons:
        optimizer = planning.MotionOptimizer(
            model, planning.PlannerOptions(horizon=horizon, duration=DURATION, obstacle_margin=MARGIN)
        )
        weights = planner_weights(model)
        for context in contexts:  # first touch: caches, allocations
            optimizer.solve(context, weights)
            if komo is not None:
                komo.solve(context, horizon)
        rows: list[dict[str, Any]] = []
        for round_index in range(args.rounds):
            for c, context in enumerate(contexts):
                record: dict[str, Any] = {"round": round_index, "context": c}
                order = ("komo", "planner") if (round_index + c) % 2 == 0 else ("planner", "komo")
                for who in order:
                    if who == "komo" and komo is not None:
                        Q, elapsed = komo.solve(context, horizon)
                        record["komo"] = {"ms": 1e3 * elapsed, **check(Q, context)}
                    elif who == "planner":
                        cold = optimizer.solve(context, weights)
                        near = planning.CostWeights(
                            joint_velocity=np.zeros(model.n_joints),
                            joint_acceleration=1.0 + 0.05 * rng.standard_normal(model.n_joints),
                        )
                        warm = optimizer.solve(context, near, warm_start=cold.warm_start)
                        record["planner_cold"] = {
                            "ms": 1e3 * cold.solve_time,
                            "success": cold.success,
                            **check(cold.trajectory, context),
                        }
                        record["planner_warm"] = {
                            "ms": 1e3 * warm.solve_time,
                            "success": warm.success,
                            **check(warm.trajectory, context),
                        }
                rows.append(record)
        results[f"T{horizon}"] = summarize(rows, args.rounds, komo is not None)
        print_horizon(horizon, results[f"T{horizon}"])
    if args.scales:
        results["weight_scales"] = scale_sweep(model, contexts, args)
    return {"contexts": drawn, "komo": komo is not None, "geometry_error_m": geometry, "results": results}


def summarize(rows: list[dict[str, Any]], rounds: int, with_komo: bool) -> dict[str, Any]:
    out: dict[str, Any] = {"solves": rows}
    for key in ("komo", "planner_cold", "planner_warm"):
        entries = [r[key] for r in rows if key in r]
        out[key] = {
            "median_ms": _median([e["ms"] for e in entries]),
            "feasible": sum(e["feasible"] for e in entries),
            "count": len(entries),
            "min_clearance_waypoints_mm": min((e["clearance_waypoints_mm"] for e in entries), default=None),
            "min_clearance_substeps_mm": min((e["clearance_substeps_mm"] for e in entries), default=None),
            "max_goal_error_mm": max((e["goal_error_mm"] for e in entries), default=None),
            "median_acceleration_cost": _median([e["acceleration_cost"] for e in entries]),
        }
    if with_komo:
        cold = [r["planner_cold"]["ms"] / r["komo"]["ms"] for r in rows]
        warm = [r["planner_warm"]["ms"] / r["komo"]["ms"] for r in rows]
        out["per_round"] = [
            {
                "round": k,
                "cold_ratio": _median([x for r, x in zip(rows, cold) if r["round"] == k]),
                "warm_ratio": _median([x for r, x in zip(rows, warm) if r["round"] == k]),
            }
            for k in range(rounds)
        ]
        out["cold_ratio_median"] = _median(cold)
        out["warm_ratio_median"] = _median(warm)
        out["cost_ratio_median"] = _median(
            [r["planner_cold"]["acceleration_cost"] / r["komo"]["acceleration_cost"] for r in rows]
        )
    return out


def _f(value: Any, spec: str) -> str:
    return "-" if value is None else format(value, spec)


def print_horizon(horizon: int, figures: dict[str, Any]) -> None:
    print(f"\nT = {horizon}")
    print(
        f"  {'solver':<26} {'median ms':>9} {'feasible':>9} {'clear wp mm':>11} {'clear sub mm':>12} "
        f"{'goal err mm':>11} {'accel cost':>10}"
    )
    for key, label in (
        ("komo", "KOMO cold"),
        ("planner_cold", "this planner cold"),
        ("planner_warm", "this planner warm (5 %)"),
    ):
        f = figures[key]
        if not f["count"]:
            print(f"  {label:<26} {'unavailable':>9}")
            continue
        print(
            f"  {label:<26} {_f(f['median_ms'], '9.2f')} {f['feasible']:>4}/{f['count']:<4} "
            f"{_f(f['min_clearance_waypoints_mm'], '11.2f')} {_f(f['min_clearance_substeps_mm'], '12.2f')} "
            f"{_f(f['max_goal_error_mm'], '11.3f')} {_f(f['median_acceleration_cost'], '10.1f')}"
        )
    if "per_round" in figures:
        for r in figures["per_round"]:
            print(
                f"  round {r['round']}: cold / KOMO {r['cold_ratio']:.2f}x, "
                f"warm / KOMO cold {r['warm_ratio']:.2f}x"
            )
        print(
            f"  median over contexts and rounds: cold / KOMO {figures['cold_ratio_median']:.2f}x, "
            f"warm / KOMO cold {figures['warm_ratio_median']:.2f}x; "
            f"acceleration cost / KOMO's {figures['cost_ratio_median']:.3f}"
        )


def scale_sweep(model: ArmModel, contexts: list, args: argparse.Namespace) -> dict[str, Any]:
    """Cold solves at several overall weight scales, scales interleaved per context and round."""
    horizon = args.horizons[0]
    optimizer = planning.MotionOptimizer(
        model, planning.PlannerOptions(horizon=horizon, duration=DURATION, obstacle_margin=MARGIN)
    )
    times: dict[float, list[float]] = {s: [] for s in args.scales}
    steps: dict[float, list[int]] = {s: [] for s in args.scales}
    deviation = 0.0
    for round_index in range(args.rounds):
        for context in contexts:
            plans = {}
            scales = args.scales if round_index % 2 == 0 else args.scales[::-1]
            for scale in scales:
                result = optimizer.solve(context, planner_weights(model, scale))
                times[scale].append(1e3 * result.solve_time)
                steps[scale].append(result.iterations)
                plans[scale] = result.trajectory
            ref = plans[args.scales[0]]
            deviation = max(deviation, max(float(np.max(np.abs(p - ref))) for p in plans.values()))
    medians = {s: statistics.median(v) for s, v in times.items()}
    spread = max(medians.values()) / min(medians.values())
    print(f"\ncold solve at overall weight scales, T = {horizon} (same contexts, interleaved)")
    print("  " + "  ".join(f"x{s:g}: {m:.2f} ms" for s, m in medians.items()))
    same_steps = all(v == steps[args.scales[0]] for v in steps.values())
    print(
        f"  slowest / fastest median {spread:.2f}x; "
        f"largest plan difference across scales {deviation:.1e} rad; "
        f"GN steps {'identical' if same_steps else 'differ'} at every scale"
    )
    return {
        "horizon": horizon,
        "median_ms": {str(s): m for s, m in medians.items()},
        "spread": spread,
        "max_plan_difference_rad": deviation,
        "identical_gn_steps": same_steps,
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--horizons", type=int, nargs="+", default=[20, 50])
    parser.add_argument("--contexts", type=int, default=6)
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--seed", type=int, default=3)
    parser.add_argument("--scales", type=float, nargs="*", default=[0.01, 0.1, 1.0, 10.0])
    parser.add_argument("--no-komo", action="store_true", help="run this planner's side only")
    parser.add_argument("--json", type=Path, help="write the figures to this file")
    args = parser.parse_args(argv)
    if args.contexts < 1 or args.rounds < 1 or any(s <= 0 for s in args.scales):
        parser.error("--contexts and --rounds must be >= 1, --scales > 0")
    load_before = os.getloadavg()[0]
    payload = run(args)
    load = {"before": load_before, "after": os.getloadavg()[0], "cores": len(os.sched_getaffinity(0))}
    print(
        f"1-minute load average {load['before']:.2f} before, {load['after']:.2f} after, "
        f"on {load['cores']} cores"
    )
    if args.json:
        payload.update(
            benchmark="vs_komo",
            python=platform.python_version(),
            load_average_1min=load,
            settings={k: (str(v) if isinstance(v, Path) else v) for k, v in vars(args).items()},
        )
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(payload, indent=2, default=float) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
