"""Motion-optimizer speed: cold and warm-started solves of a reach around an obstacle.

    python benchmarks/plan_speed.py [--horizons 20 50] [--contexts 12] [--repeats 3] [--json FILE]
                                    [--urdf PATH --end-effector FRAME --key-points F1,F2,...
                                     --default-posture Q1 Q2 ...] [--profile]

Each context: a start near the model's default posture, a position goal that is the end-effector
position of another random in-limit configuration near the default posture (reachable by
construction, for any arm), one sphere obstacle near the straight line between the two end-effector
positions and clear of the key points of both configurations, joint limits.  Candidates whose
start or goal fails the optimizer's own prechecks (start in collision, unreachable goal, goal in
collision, …) are dropped and counted.  Distances are in metres and suit an arm of about a metre's
reach (as do the 5 cm key-point radii of ``--key-points``).

Cold = solve from scratch; warm = re-plan after a ~5 % change of θ from the cold solution (what the
tuner does every generation).  Reported per horizon: median and p90 solve time and median
Gauss-Newton steps over the *successful* solves, success rate and status counts over all solves,
worst final constraint violation and goal error of the successful solves; the warm/cold ratio is
measured in the same process.

``--profile`` also runs the cold T = 20 solves of the same contexts three more times in the same
process: plain (the baseline), instrumented (evaluations per Gauss-Newton step, steps per solve,
inclusive time of the main blocks, an estimate of the time inside Pinocchio) and under cProfile
(top functions by cumulative and by own time, with their share of the profiled total).
"""

from __future__ import annotations

import argparse
import cProfile
import functools
import json
import os
import platform
import pstats
import statistics
import sys
import time
from collections import Counter
from dataclasses import replace
from pathlib import Path

import numpy as np
import pinocchio as pin

from dlmioc_ros import planning
from dlmioc_ros.cli.plan_demo import arm_model, cold_and_warm
from dlmioc_ros.planning.banded import BlockSystem
from dlmioc_ros.planning.objective import Problem
from dlmioc_ros.robot import ArmModel, RobotModelError

# Statuses of MotionOptimizer's input prechecks: a context that fails one is not a benchmark problem.
PRECHECK_FAILURES = ("invalid_start", "start_in_collision", "unreachable_goal", "goal_in_collision")
PROFILE_HORIZON = 20
TOP = 12


# ---------------------------------------------------------------------------------------- contexts
def make_contexts(
    model: ArmModel,
    count: int,
    rng: np.random.Generator,
    options: planning.PlannerOptions | None = None,
    *,
    start_spread: float = 0.15,
    goal_spread: float = 0.6,
    min_distance: float = 0.3,
    clearance: float = 0.06,
    max_attempts: int | None = None,
) -> tuple[list[planning.PlanningContext], dict]:
    """``count`` reach problems with one relevant obstacle each, and how many candidates were dropped.

    start: default posture + N(0, start_spread²) per joint; goal: end-effector position of the default
    posture + U(±goal_spread) per joint; both clipped to the limits minus a margin.  The sphere
    (radius 5–9 cm) sits within 5 cm of the midpoint of the straight start → goal line, so the arm
    has to go around it; every key-point sphere of the start and goal configurations keeps
    ``clearance`` from it.  Each candidate then passes the optimizer's prechecks (a one-step probe
    solve with ``options``) or is dropped.
    """
    options = options or planning.PlannerOptions()
    n = model.n_joints
    margin = np.minimum(0.15, 0.25 * (model.upper - model.lower))  # keep samples off the limits
    lower, upper = model.lower + margin, model.upper - margin
    q_default = np.clip(np.asarray(model.default_posture, dtype=float), lower, upper)
    radii = model.key_point_radii
    probe = planning.MotionOptimizer(
        model, replace(options, horizon=3, max_outer_iterations=1, max_inner_iterations=1)
    )
    _, _, probe_weights = benchmark_weights(model)  # the prechecks do not depend on the weights
    rejected: Counter = Counter()
    contexts: list[planning.PlanningContext] = []
    attempts = 0
    max_attempts = max_attempts if max_attempts is not None else 500 * count
    while len(contexts) < count:
        if attempts >= max_attempts:
            raise RuntimeError(
                f"drew only {len(contexts)} of {count} contexts in {attempts} attempts "
                f"(rejected: {dict(rejected)}); "
                "is the default posture sensible and the arm about a metre long?"
            )
        attempts += 1
        q0 = np.clip(q_default + rng.normal(0.0, start_spread, n), lower, upper)
        qg = np.clip(q_default + rng.uniform(-goal_spread, goal_spread, n), lower, upper)
        start, goal = model.end_effector_positions(np.stack([q0, qg]))
        if np.linalg.norm(goal - start) < min_distance:
            rejected["goal_too_close"] += 1
            continue
        mid = 0.5 * (start + goal)
        lateral = np.cross(goal - start, [0.0, 0.0, 1.0])
        lateral /= max(np.linalg.norm(lateral), 1e-9)
        center = mid + rng.uniform(-0.05, 0.05) * lateral + [0.0, 0.0, rng.uniform(-0.05, 0.05)]
        sphere = planning.Sphere(center=center, radius=float(rng.uniform(0.05, 0.09)))
        key_points = model.key_point_positions(np.stack([q0, qg]))  # (2, K, 3)
        gaps = np.linalg.norm(key_points - center, axis=2) - sphere.radius - radii
        if gaps[0].min() < clearance:
            rejected["obstacle_near_start"] += 1
            continue
        if gaps[1].min() < clearance:
            rejected["obstacle_near_goal_posture"] += 1
            continue
        context = planning.PlanningContext(
            q_start=q0, goal=planning.PositionGoal(position=goal), obstacles=(sphere,)
        )
        status = probe.solve(context, probe_weights).status
        if status in PRECHECK_FAILURES:
            rejected[status] += 1
            continue
        contexts.append(context)
    return contexts, {
        "requested": count,
        "kept": len(contexts),
        "attempts": attempts,
        "rejected": dict(rejected),
    }


# ------------------------------------------------------------------------------------- benchmark
def _summary(results: list) -> dict:
    """Figures of one (horizon, start) cell: timing medians over the successful solves only."""
    ok = [r for r in results if r.success]
    times = [r.solve_time for r in ok]
    return {
        "solves": len(results),
        "successful_solves": len(ok),
        "success_rate": len(ok) / len(results) if results else 0.0,
        "status_counts": dict(Counter(r.status for r in results)),
        "median_ms": 1e3 * statistics.median(times) if ok else None,
        "p90_ms": 1e3 * float(np.percentile(times, 90)) if ok else None,
        "median_gn_steps": statistics.median(r.iterations for r in ok) if ok else None,
        "max_violation": max(r.max_violation for r in ok) if ok else None,
        "max_goal_error_mm": 1e3 * max(r.goal_error for r in ok) if ok else None,
        "min_clearance_m": min(r.min_clearance for r in ok) if ok else None,
        "median_ms_all_solves": 1e3 * statistics.median(r.solve_time for r in results) if results else None,
    }


def benchmark_weights(model: ArmModel) -> tuple[planning.ParameterSpace, np.ndarray, planning.CostWeights]:
    space = planning.ParameterSpace(model.joint_names)
    theta = np.full(space.dim, 5.0)
    return space, theta, space.decode(theta)


def run(
    model: ArmModel,
    horizon: int,
    contexts: list[planning.PlanningContext],
    repeats: int,
    rng: np.random.Generator,
) -> dict:
    optimizer = planning.MotionOptimizer(model, planning.PlannerOptions(horizon=horizon))
    space, theta, weights = benchmark_weights(model)
    rows = {"cold": [], "warm": []}
    for context in contexts:
        optimizer.solve(context, weights)  # first touch: caches, allocations
        for _ in range(repeats):
            cold, warm = cold_and_warm(optimizer, context, space, theta, rng)
            rows["cold"].append(cold)
            rows["warm"].append(warm)
    figures: dict = {label: _summary(results) for label, results in rows.items()}
    # Clearance along the motion (10 sub-steps per interval, joint-space interpolation), untimed.
    for label, results in rows.items():
        between = [
            optimizer.make_problem(contexts[i], weights).interval_clearance(r.trajectory, substeps=10)
            for i, r in zip(np.repeat(np.arange(len(contexts)), repeats), results)
            if r.success
        ]
        figures[label]["min_clearance_between_m"] = min(between) if between else None
    cold_ms, warm_ms = figures["cold"]["median_ms"], figures["warm"]["median_ms"]
    figures["warm_speedup"] = cold_ms / warm_ms if cold_ms and warm_ms else None
    return figures


# --------------------------------------------------------------------------------------- profile
class _Instrument:
    """Counts and inclusive wall time of the solver's main blocks (patched on the classes while active)."""

    def __init__(self) -> None:  # re-entrant: counts accumulate over every ``with`` block
        self.calls: Counter = Counter()
        self.seconds: Counter = Counter()
        self.kinematics_rows: Counter = Counter()  # configurations through Pinocchio, by jacobians flag
        self.kinematics_frame_updates = 0
        self._inside: list[str] = []
        self._saved: list[tuple[type, str, object]] = []

    def _wrap(self, cls: type, name: str, label) -> None:
        original = getattr(cls, name)
        self._saved.append((cls, name, original))
        instrument = self

        @functools.wraps(original)
        def wrapper(*args, **kwargs):
            key = label(args, kwargs)
            if key == "kinematics" and instrument._inside and instrument._inside[-1].startswith("kinematics"):
                return original(*args, **kwargs)  # kinematics -> frame_kinematics: counted once
            if key == "pinocchio":  # the per-configuration path (few configurations, other joints)
                q = np.asarray(args[1])
                rows = 1 if q.ndim == 1 else q.shape[0]
                instrument.kinematics_rows[bool(kwargs.get("jacobians"))] += rows
                instrument.kinematics_frame_updates += rows * len(args[2])
            if key.startswith("kinematics"):
                if any(k.startswith("evaluate") for k in instrument._inside):
                    key += " (in evaluate)"
            instrument._inside.append(key)
            started = time.perf_counter()
            try:
                return original(*args, **kwargs)
            finally:
                instrument.seconds[key] += time.perf_counter() - started
                instrument.calls[key] += 1
                instrument._inside.pop()

        setattr(cls, name, wrapper)

    def __enter__(self) -> "_Instrument":
        self._wrap(
            Problem,
            "evaluate",
            lambda a, k: "evaluate with derivatives" if k.get("derivatives") else "evaluate, values only",
        )
        self._wrap(ArmModel, "kinematics", lambda a, k: "kinematics")
        self._wrap(ArmModel, "frame_kinematics", lambda a, k: "kinematics")  # the planner's path
        self._wrap(ArmModel, "_reference_spatial", lambda a, k: "pinocchio")  # per-configuration passes
        self._wrap(BlockSystem, "solve", lambda a, k: "banded GN solve")
        self._wrap(planning.MotionOptimizer, "_inverse_kinematics", lambda a, k: "IK initial guess")
        self._wrap(planning.MotionOptimizer, "_precheck", lambda a, k: "prechecks")
        return self

    def __exit__(self, *exc) -> None:
        for cls, name, original in reversed(self._saved):
            setattr(cls, name, original)
        self._saved.clear()


def _pinocchio_call_cost(model: ArmModel, calls: int = 1000, batches: int = 7) -> dict:
    """Seconds per binding call, measured alone on the default posture (best batch, call overhead of
    the timing loop's lambda subtracted)."""
    pm, data = model.model, model.model.createData()
    q = np.asarray(model.default_posture, dtype=float)
    fid = model.end_effector_frame_id

    def per_call(call) -> float:
        call()
        best = float("inf")
        for _ in range(batches):
            started = time.perf_counter()
            for _ in range(calls):
                call()
            best = min(best, (time.perf_counter() - started) / calls)
        return best

    empty = per_call(lambda: None)
    return {
        name: max(per_call(call) - empty, 0.0)
        for name, call in (
            (
                "computeJointJacobians",
                lambda: (pin.computeJointJacobians(pm, data, q), data.J),
            ),  # kinematics reads data.J
            ("forwardKinematics", lambda: pin.forwardKinematics(pm, data, q)),
            ("updateFramePlacement", lambda: pin.updateFramePlacement(pm, data, fid).translation),
        )
    }


def _label(key: tuple) -> str:
    file, line, name = key
    if file == "~":
        return name  # a C function: "<built-in method …>" / "<method … objects>"
    parts = Path(file).parts
    for root in ("dlmioc_ros", "site-packages"):
        if root in parts:
            last = len(parts) - 1 - parts[::-1].index(root)
            rel = "/".join(parts[last + (1 if root == "site-packages" else 0) :])
            break
    else:
        rel = Path(file).name
    return f"{rel}:{line}({name})"


def profile_cold(model: ArmModel, contexts: list[planning.PlanningContext], repeats: int) -> dict:
    """Plain, instrumented and cProfile'd passes over the same cold T = 20 solves."""
    optimizer = planning.MotionOptimizer(model, planning.PlannerOptions(horizon=PROFILE_HORIZON))
    _, _, weights = benchmark_weights(model)

    def solves() -> list:
        return [optimizer.solve(context, weights) for context in contexts for _ in range(repeats)]

    # Interleaved per solve (plain, instrumented, profiled), so that load changes on the machine hit
    # all three passes alike; the plain pass is the baseline.
    plain, instrumented, profiled = [], [], []
    inst = _Instrument()
    profiler = cProfile.Profile()
    for context in contexts:
        optimizer.solve(context, weights)  # first touch
        for _ in range(repeats):
            plain.append(optimizer.solve(context, weights))
            with inst:
                instrumented.append(optimizer.solve(context, weights))
            profiler.enable()
            result = optimizer.solve(context, weights)
            profiler.disable()
            profiled.append(result)
    stats = pstats.Stats(profiler)
    # Denominator of the shares: the profiled solves' total, MotionOptimizer.solve's cumulative time
    # (only solve() runs while the profiler is on; total_tt can be a hair smaller than it).
    profiled_s = max(ct for (_cc, _nc, _tt, ct, _callers) in stats.stats.values())
    plain_s = sum(r.solve_time for r in plain)
    instrumented_s = sum(r.solve_time for r in instrumented)

    count = len(plain)
    steps = [r.iterations for r in instrumented]
    total_steps = max(sum(steps), 1)
    ev_d, ev_v = inst.calls["evaluate with derivatives"], inst.calls["evaluate, values only"]
    per_solve_ms = {key: 1e3 * seconds / count for key, seconds in inst.seconds.items()}
    kin_all = per_solve_ms.get("kinematics", 0.0) + per_solve_ms.get("kinematics (in evaluate)", 0.0)
    costs = _pinocchio_call_cost(model)
    pin_s = (
        inst.kinematics_rows[True] * costs["computeJointJacobians"]
        + inst.kinematics_rows[False] * costs["forwardKinematics"]
        + inst.kinematics_frame_updates * costs["updateFramePlacement"]
    )
    solve_ms = 1e3 * instrumented_s / count
    evaluate_ms = per_solve_ms.get("evaluate with derivatives", 0.0) + per_solve_ms.get(
        "evaluate, values only", 0.0
    )
    known = evaluate_ms + sum(
        per_solve_ms.get(k, 0.0) for k in ("banded GN solve", "IK initial guess", "prechecks")
    )
    blocks = []
    for name, ms, calls in (
        ("solve (total)", solve_ms, count),
        ("evaluate with derivatives", per_solve_ms.get("evaluate with derivatives", 0.0), ev_d),
        ("evaluate, values only", per_solve_ms.get("evaluate, values only", 0.0), ev_v),
        (
            "  kinematics inside evaluate",
            per_solve_ms.get("kinematics (in evaluate)", 0.0),
            inst.calls["kinematics (in evaluate)"],
        ),
        ("banded GN solve", per_solve_ms.get("banded GN solve", 0.0), inst.calls["banded GN solve"]),
        ("IK initial guess", per_solve_ms.get("IK initial guess", 0.0), inst.calls["IK initial guess"]),
        ("prechecks", per_solve_ms.get("prechecks", 0.0), inst.calls["prechecks"]),
        ("rest: AL loop, merit, line search, result", max(solve_ms - known, 0.0), count),
        (
            "kinematics, all callers",
            kin_all,
            inst.calls["kinematics"] + inst.calls["kinematics (in evaluate)"],
        ),
        ("  Pinocchio binding calls (estimate)", 1e3 * pin_s / count, None),
    ):
        blocks.append(
            {
                "block": name,
                "calls_per_solve": None if calls is None else calls / count,
                "ms_per_solve": ms,
                "share": ms / solve_ms if solve_ms else 0.0,
            }
        )

    def top(sort_key: int) -> list[dict]:
        entries = [
            (key, value)
            for key, value in stats.stats.items()
            if "_lsprof.Profiler" not in key[2] and key[0] != __file__
        ]  # not the harness
        entries.sort(key=lambda item: item[1][sort_key], reverse=True)
        return [
            {
                "function": _label(key),
                "calls_per_solve": nc / count,
                "own_ms_per_solve": 1e3 * tt / count,
                "cumulative_ms_per_solve": 1e3 * ct / count,
                "own_share": tt / profiled_s,
                "cumulative_share": ct / profiled_s,
            }
            for key, (cc, nc, tt, ct, _callers) in entries[:TOP]
        ]

    return {
        "horizon": PROFILE_HORIZON,
        "solves": count,
        "successful_solves": sum(r.success for r in plain),
        "plain_ms_per_solve": 1e3 * plain_s / count,
        "plain_median_ms": 1e3 * statistics.median(r.solve_time for r in plain),
        "profiled_median_ms": 1e3 * statistics.median(r.solve_time for r in profiled),
        "instrumented_ms_per_solve": solve_ms,
        "profiled_ms_per_solve": 1e3 * profiled_s / count,
        "profiler_inflation": sum(r.solve_time for r in profiled) / plain_s,
        "gn_steps_per_solve": {
            "median": statistics.median(steps),
            "mean": statistics.fmean(steps),
            "min": min(steps),
            "max": max(steps),
        },
        "outer_iterations_per_solve_median": statistics.median(r.outer_iterations for r in instrumented),
        "evaluations_per_solve": (ev_d + ev_v) / count,
        "evaluations_per_gn_step": {
            "total": (ev_d + ev_v) / total_steps,
            "with_derivatives": ev_d / total_steps,
            "values_only": ev_v / total_steps,
        },
        "ms_per_gn_step": 1e3 * instrumented_s / total_steps,
        "kinematics_configurations_per_solve": {
            "with_jacobians": inst.kinematics_rows[True] / count,
            "positions_only": inst.kinematics_rows[False] / count,
        },
        "pinocchio_call_seconds": costs,
        "blocks": blocks,
        "top_cumulative": top(3),
        "top_own": top(2),
    }


def print_profile(p: dict) -> None:
    print(
        f"\nprofile: {p['solves']} cold T = {p['horizon']} solves ({p['successful_solves']} successful), "
        "same contexts, same process"
    )
    print(
        f"  ms per solve, interleaved: plain mean {p['plain_ms_per_solve']:.2f} "
        f"(median {p['plain_median_ms']:.2f}), instrumented mean {p['instrumented_ms_per_solve']:.2f}, "
        f"under cProfile mean {p['profiled_ms_per_solve']:.2f} "
        f"(median {p['profiled_median_ms']:.2f}; {p['profiler_inflation']:.2f}x plain)"
    )
    g, e = p["gn_steps_per_solve"], p["evaluations_per_gn_step"]
    print(
        f"  GN steps per solve: median {g['median']:g}, mean {g['mean']:.1f} "
        f"(min {g['min']}, max {g['max']}); "
        f"outer iterations median {p['outer_iterations_per_solve_median']:g}"
    )
    print(
        f"  evaluations per GN step: {e['total']:.2f} ({e['with_derivatives']:.2f} with derivatives, "
        f"{e['values_only']:.2f} values only); "
        f"{p['evaluations_per_solve']:.1f} per solve; {p['ms_per_gn_step']:.2f} ms per GN step"
    )
    k = p["kinematics_configurations_per_solve"]
    c = p["pinocchio_call_seconds"]
    print(
        f"  kinematics per solve: {k['with_jacobians']:.0f} configurations with Jacobians, "
        f"{k['positions_only']:.0f} positions only; "
        f"binding call µs: computeJointJacobians {1e6 * c['computeJointJacobians']:.2f}, "
        f"forwardKinematics {1e6 * c['forwardKinematics']:.2f}, "
        f"updateFramePlacement {1e6 * c['updateFramePlacement']:.2f}"
    )
    print(
        f"\n  {'block (instrumented pass, inclusive wall time)':<48} {'calls/solve':>11} "
        f"{'ms/solve':>9} {'share':>7}"
    )
    for b in p["blocks"]:
        calls = "-" if b["calls_per_solve"] is None else f"{b['calls_per_solve']:.1f}"
        print(f"  {b['block']:<48} {calls:>11} {b['ms_per_solve']:>9.2f} {b['share']:>7.1%}")
    print("  (Pinocchio estimate = binding calls counted in the solves × their cost measured alone)")
    for title, key, share in (
        ("cumulative", "top_cumulative", "cumulative_share"),
        ("own", "top_own", "own_share"),
    ):
        print(
            f"\n  top {len(p[key])} by {title} time under cProfile "
            "(shares of the profiled total; ms per solve)"
        )
        print(f"  {'function':<66} {'calls':>7} {'own ms':>7} {'cum ms':>7} {'share':>7}")
        for row in p[key]:
            print(
                f"  {row['function'][:66]:<66} {row['calls_per_solve']:>7.1f} "
                f"{row['own_ms_per_solve']:>7.2f} {row['cumulative_ms_per_solve']:>7.2f} {row[share]:>7.1%}"
            )
    print("  cProfile does not see Pinocchio's Boost.Python calls, numpy ufuncs or array operators:")
    print("  their time is the own time of the Python function that calls them (e.g. kinematics).")


# ------------------------------------------------------------------------------------------ main
def _fmt(value, spec: str) -> str:
    return "-" if value is None else format(value, spec)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--horizons", type=int, nargs="+", default=[20, 50])
    parser.add_argument("--contexts", type=int, default=12)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--seed", type=int, default=7)
    parser.add_argument("--robot", type=Path, help="robot file (README 'Your robot'), instead of --urdf")
    parser.add_argument("--urdf", help="any URDF (default: bundled KUKA LWR 4+)")
    parser.add_argument("--end-effector", help="end-effector frame of --urdf")
    parser.add_argument("--key-points", help="comma-separated key-point frames of --urdf (radius 0.05 m)")
    parser.add_argument(
        "--default-posture",
        type=float,
        nargs="+",
        metavar="RAD",
        help="default posture of --urdf, one value per joint in model order (default: mid-range)",
    )
    parser.add_argument(
        "--profile",
        action="store_true",
        help=f"also profile the cold T = {PROFILE_HORIZON} solves (cProfile and instrumented counts)",
    )
    parser.add_argument("--json", type=Path, help="write the figures to this file")
    args = parser.parse_args(argv)
    if args.contexts < 1 or args.repeats < 1:
        parser.error("--contexts and --repeats must be >= 1")
    if not args.urdf and (args.default_posture or args.key_points or args.end_effector):
        parser.error("--default-posture, --key-points and --end-effector need --urdf")
    try:
        model = arm_model(
            args.urdf or None, args.end_effector, args.key_points, args.default_posture, robot=args.robot
        )
    except (RobotModelError, ValueError) as err:
        parser.error(str(err))
    if args.robot:
        posture_source = f"of {args.robot}"
    elif not args.urdf:
        posture_source = "bundled"
    else:
        posture_source = "--default-posture" if args.default_posture else "mid-range of the limits"
    rng = np.random.default_rng(args.seed)
    contexts, drawn = make_contexts(model, args.contexts, rng)
    print(
        f"robot {model.model.name}: {model.n_joints} joints, {len(model.key_points)} key points, default "
        f"posture {posture_source} {np.round(model.default_posture, 2).tolist()}"
    )
    rejected = ", ".join(f"{k} {v}" for k, v in sorted(drawn["rejected"].items())) or "none"
    load_before = os.getloadavg()[0]
    print(
        f"{drawn['kept']} contexts from {drawn['attempts']} candidates "
        f"(dropped: {rejected}) x {args.repeats} repeats"
    )
    print("time, GN steps, violation, goal error and clearance: successful solves only; success: all solves")
    print("min clear: at the waypoints; between: along the motion, 10 sub-steps per interval")
    header = (
        f"{'T':>4} {'start':<5} {'median ms':>10} {'p90 ms':>8} {'GN steps':>9} {'success':>8} "
        f"{'max viol':>9} {'goal err mm':>11} {'min clear m':>11} {'between m':>9}"
    )
    print(header)
    results = {}
    for horizon in args.horizons:
        started = time.perf_counter()
        figures = run(model, horizon, contexts, args.repeats, rng)
        figures["wall_s"] = time.perf_counter() - started
        results[f"T{horizon}"] = figures
        for label in ("cold", "warm"):
            f = figures[label]
            print(
                f"{horizon:>4} {label:<5} {_fmt(f['median_ms'], '>10.2f')} {_fmt(f['p90_ms'], '>8.2f')} "
                f"{_fmt(f['median_gn_steps'], '>9.1f')} {f['success_rate']:>8.0%} "
                f"{_fmt(f['max_violation'], '>9.1e')} "
                f"{_fmt(f['max_goal_error_mm'], '>11.3f')} {_fmt(f['min_clearance_m'], '>11.4f')} "
                f"{_fmt(f['min_clearance_between_m'], '>9.4f')}"
            )
        statuses = "; ".join(
            f"{label} " + ", ".join(f"{k} {v}" for k, v in sorted(figures[label]["status_counts"].items()))
            for label in ("cold", "warm")
        )
        print(f"{horizon:>4} status: {statuses}")
        print(f"{horizon:>4} warm speed-up (cold / warm median): {_fmt(figures['warm_speedup'], '.2f')}x")
    profile = None
    if args.profile:
        profile = profile_cold(model, contexts, args.repeats)
        print_profile(profile)
    load = {"before": load_before, "after": os.getloadavg()[0], "cores": len(os.sched_getaffinity(0))}
    print(
        f"1-minute load average {load['before']:.2f} before, {load['after']:.2f} after, "
        f"on {load['cores']} cores"
    )
    if args.json:
        payload = {
            "benchmark": "plan_speed",
            "robot": model.model.name,
            "python": platform.python_version(),
            "load_average_1min": load,
            "settings": {
                "horizons": args.horizons,
                "contexts": args.contexts,
                "repeats": args.repeats,
                "seed": args.seed,
                "urdf": args.urdf,
                "robot": str(args.robot) if args.robot else None,
                "default_posture": model.default_posture.tolist(),
                "medians_over": "successful solves",
            },
            "contexts": drawn,
            "results": results,
        }
        if profile is not None:
            payload["profile"] = profile
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(payload, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
