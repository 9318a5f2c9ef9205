"""Make the sample demonstration bags: a scripted "virtual teacher" with a hidden θ*.

    PYTHONPATH=. python bags/make_sample_bags.py                 # bags/sample/, seed 7
    PYTHONPATH=. python bags/make_sample_bags.py --seed 3 --out /tmp/demos --contexts 20

What it does (deterministic given --seed; a numpy Generator drives every random draw):

1. θ* over the planner's default exposed parameters (7 joint velocities, task velocity, the two
   cylindrical-metric velocities, posture, terminal posture): this teacher moves the shoulder
   (a1, a2) freely and the forearm and wrist reluctantly, with a moderate task-space term.
2. Reach contexts on the bundled KUKA LWR 4+: starts within ±0.15 rad of the default posture,
   goals in front of the robot (end-effector positions of random postures with x > 0.35 m),
   a sphere beside the straight start→goal line in every other context.
3. Each context is planned with the MotionOptimizer at θ* (horizon 20, 2 s: the nodes' defaults).
4. Teacher noise: a smooth joint-space wobble (Gaussian-filtered white noise, σ = 0.15 s, faded
   in and out so the motion starts and ends at rest), scaled to --noise metres RMS key-point
   displacement; plus white sensor noise of --sensor-noise rad on every sample.
5. The motions are streamed as 100 Hz joint samples — rest, motion, rest, then a slow
   repositioning move to the next start (peak speed below the recorder's move_speed, so it is
   not a demo) — THROUGH the recorder's own core: ``DemoSegmenter`` (automatic rest-to-rest
   segmentation, default options) and ``DemoBagWriter`` (mcap), exactly as the demo_recorder
   node would record them.
6. The bags are read back with ``read_demo_bags``; each demo's context (q_start = first point,
   goal = end effector of the last point, the bagged scene) is re-planned at θ* to report the
   noise floor a tuner can reach.  Everything goes into ``<out>/TEACHER.md``.
"""

from __future__ import annotations

import argparse
import shlex
import shutil
import sys
from pathlib import Path

import numpy as np
from scipy.interpolate import CubicSpline

from dlmioc_ros.learning import PlannerSpec  # noqa: E402
from dlmioc_ros.learning.synthetic import SAMPLE_BAGS_THETA, smooth_wobble  # noqa: E402
from dlmioc_ros.planning import ParameterSpace, PlannerOptions, PlanningContext, PositionGoal, Sphere  # noqa: E402
from dlmioc_ros.recording import DemoSegmenter, SegmenterOptions
from msg_adapters.bags import PARTIAL_PREFIX, DemoBagWriter, read_demo_bags
from dlmioc_ros.robot import ArmModel  # noqa: E402
from msg_adapters import joint_trajectory_demo, marker_array_obstacles  # noqa: E402

HZ = 100.0
EPOCH_NS = 1_700_000_000 * 10**9  # stamp of the first streamed sample
REST = 1.5  # s of rest before and after every motion
TRANSIT_SPEED = 0.05  # rad/s peak joint speed of the repositioning moves (< move_speed 0.1)

THETA_STAR = SAMPLE_BAGS_THETA  # the hidden policy, by θ name


def draw_context(model: ArmModel, rng: np.random.Generator, *, obstacle: bool) -> PlanningContext:
    """A start near q_default, a goal in front, optionally a sphere beside the start→goal line."""
    q_default = np.asarray(model.default_posture, dtype=float)
    lower, upper = model.lower + 0.15, model.upper - 0.15
    radii = model.key_point_radii
    while True:
        q0 = np.clip(q_default + rng.uniform(-0.15, 0.15, model.n_joints), lower, upper)
        qg = np.clip(q_default + rng.uniform(-0.7, 0.7, model.n_joints), lower, upper)
        ee0, eeg = model.end_effector_positions(np.stack([q0, qg]))
        kp0, kpg = model.key_point_positions(np.stack([q0, qg]))
        if eeg[0] < 0.35 or eeg[2] < 0.15 or kpg[:, 2].min() < 0.05 or np.linalg.norm(eeg - ee0) < 0.25:
            continue
        obstacles: tuple[Sphere, ...] = ()
        if obstacle:
            radius = rng.uniform(0.05, 0.08)
            side = np.cross(eeg - ee0, rng.normal(size=3))
            side /= np.linalg.norm(side)
            centre = 0.5 * (ee0 + eeg) + side * (radius + rng.uniform(0.03, 0.10))
            gaps = (
                np.linalg.norm(np.concatenate([kp0, kpg]) - centre, axis=1)
                - radius
                - np.concatenate([radii, radii])
            )
            if gaps.min() < 0.06:
                continue
            obstacles = (Sphere(centre, radius),)
        return PlanningContext(q_start=q0, goal=PositionGoal(eeg), obstacles=obstacles)


def quintic(q0: np.ndarray, q1: np.ndarray, seconds: float) -> np.ndarray:
    steps = max(1, int(round(seconds * HZ)))
    s = np.arange(1, steps + 1) / steps
    return q0 + np.outer(10 * s**3 - 15 * s**4 + 6 * s**5, q1 - q0)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument(
        "--out", type=Path, default=Path(__file__).resolve().parent / "sample", help="output directory"
    )
    parser.add_argument("--seed", type=int, default=7)
    parser.add_argument("--contexts", type=int, default=10)
    parser.add_argument("--noise", type=float, default=0.01, help="teacher wobble, RMS key-point metres")
    parser.add_argument("--sensor-noise", type=float, default=5e-5, help="white joint sensor noise, rad")
    parser.add_argument("--storage", choices=("mcap", "sqlite3"), default="mcap")
    args = parser.parse_args(argv)
    if args.contexts < 1 or args.noise < 0 or args.sensor_noise < 0:
        parser.error("--contexts must be >= 1 and the noise levels >= 0")

    rng = np.random.default_rng(args.seed)
    options = PlannerOptions(horizon=20, duration=2.0)
    spec = PlannerSpec.bundled_lwr(options)
    model = spec.build_model()
    optimizer = spec.build_optimizer()
    space = ParameterSpace(model.joint_names)  # the nodes' default exposed_parameters
    theta_star = space.encode({})
    for name, value in THETA_STAR.items():
        theta_star[space.names.index(name)] = value
    weights = space.decode(theta_star)

    # 1-3: contexts and oracle plans (a context whose plan fails is redrawn)
    contexts, plans = [], []
    while len(contexts) < args.contexts:
        context = draw_context(model, rng, obstacle=len(contexts) % 2 == 1)
        result = optimizer.solve(context, weights)
        if result.success:
            contexts.append(context)
            plans.append(result)

    # 4-5: stream through the recorder's core
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    for old in out.iterdir():
        if old.is_dir() and (old.name.startswith("demo_") or old.name.startswith(PARTIAL_PREFIX)):
            shutil.rmtree(old)
    segmenter = DemoSegmenter(model.joint_names, SegmenterOptions())
    writer = DemoBagWriter(out, storage=args.storage)
    sample = 0
    saved: list[tuple[Path, PlanningContext]] = []

    def stream(rows: np.ndarray, context: PlanningContext | None) -> None:
        nonlocal sample
        noisy = rows + rng.normal(scale=args.sensor_noise, size=rows.shape) if args.sensor_noise else rows
        for q in noisy:
            stamp = EPOCH_NS + sample * int(1e9 / HZ)
            sample += 1
            demo = segmenter.feed(stamp * 1e-9, q, stamp_ns=stamp)
            if demo is not None:
                if context is None:
                    raise RuntimeError("a repositioning move was cut as a demo; lower TRANSIT_SPEED")
                saved.append((writer.write(demo, obstacles=context.obstacles, frame_id="world"), context))

    q_now = contexts[0].q_start
    stream(np.repeat(q_now[None], int(REST * HZ), axis=0), None)
    for k, (context, plan) in enumerate(zip(contexts, plans)):
        if k:  # slow repositioning to the next start
            distance = float(np.linalg.norm(context.q_start - q_now))
            stream(quintic(q_now, context.q_start, 1.875 * distance / TRANSIT_SPEED), None)
            stream(np.repeat(context.q_start[None], int(REST * HZ), axis=0), None)
        times = plan.time_from_start
        fine = np.arange(0.0, times[-1] + 1e-9, 1.0 / HZ)
        motion = CubicSpline(times, plan.trajectory, bc_type="clamped")(fine)
        motion = np.clip(
            motion + smooth_wobble(model, motion, rng, args.noise, sample_rate=HZ), model.lower, model.upper
        )
        stream(motion[1:], context)
        q_now = motion[-1]
        stream(np.repeat(q_now[None], int(REST * HZ), axis=0), context)
    if len(saved) != len(contexts) or any(segmenter.counts.values()):
        raise RuntimeError(
            f"expected {len(contexts)} demos, got {len(saved)}; segmenter counts {dict(segmenter.counts)}"
        )

    # 6: read back, re-plan each bagged context at θ*, report
    demos, errors = read_demo_bags(out)
    if errors or len(demos) != len(contexts):
        raise RuntimeError(f"read back {len(demos)} demos with errors {errors}")
    rows = []
    default_weights = space.decode(space.default_theta())
    for bag_demo, (path, context), plan in zip(demos, saved, plans):
        obstacles = marker_array_obstacles(bag_demo.scene) if bag_demo.scene is not None else ()
        demo = joint_trajectory_demo(bag_demo.message, model, obstacles=obstacles, label=bag_demo.key)
        reference = demo.reference(model, options.horizon + 1)

        def distance(trajectory: np.ndarray) -> float:
            shift = model.key_point_positions(trajectory) - reference.key_points
            return float(np.sqrt(np.mean(np.sum(shift**2, axis=2))))

        replan = optimizer.solve(demo.context, weights)
        baseline = optimizer.solve(demo.context, default_weights)
        rows.append(
            (bag_demo, demo, replan.success, distance(replan.trajectory), distance(baseline.trajectory))
        )
    write_teacher(out, args, space, theta_star, rows, argv)
    total = sum(f.stat().st_size for f in out.rglob("*") if f.is_file())
    print(
        f"{len(demos)} demos in {out} ({total / 1e6:.2f} MB); θ* noise floor "
        f"{np.mean([r[3] for r in rows]) * 100:.2f} cm, default θ {np.mean([r[4] for r in rows]) * 100:.2f} "
        "cm RMS key-point distance"
    )
    return 0


def write_teacher(
    out: Path,
    args: argparse.Namespace,
    space: ParameterSpace,
    theta_star: np.ndarray,
    rows: list,
    argv: list[str] | None,
) -> None:
    command = "PYTHONPATH=. python bags/make_sample_bags.py" + (" " + shlex.join(argv) if argv else "")
    if argv is None and len(sys.argv) > 1:
        command = "PYTHONPATH=. python bags/make_sample_bags.py " + shlex.join(sys.argv[1:])
    raw = space.raw_values(theta_star)
    lines = [
        "# Sample demonstrations: the virtual teacher",
        "",
        f"Made by `{command}` (seed {args.seed}; deterministic). See the script's docstring for "
        "the procedure.",
        f"{len(rows)} bags `demo_0001` … `demo_{len(rows):04d}` ({args.storage}), one demo each: `/scene` "
        "(MarkerArray: one sphere or an empty DELETEALL scene) and `/demos/trajectory` (JointTrajectory), "
        "recorded through `DemoSegmenter` (default options: automatic rest-to-rest) and `DemoBagWriter`.",
        "",
        "## Hidden θ*",
        "",
        "Over the nodes' default `exposed_parameters`, in that order "
        "(raw weight = |θ| × factor; θ = 5 is the",
        "hand-tuned default). "
        "The teacher moves the shoulder (a1, a2) freely and the forearm/wrist reluctantly.",
        "Planner: bundled LWR 4+ (`urdf_path` empty), default key points and posture, "
        "horizon 20, duration 2 s.",
        "",
        "| # | θ name | θ* | raw weight |",
        "|---|---|---|---|",
    ]
    lines += [
        f"| {i} | `{name}` | {theta_star[i]:g} | {raw[name]:.4g} |" for i, name in enumerate(space.names)
    ]
    lines += [
        "",
        "θ vector: `[" + ", ".join(f"{v:g}" for v in theta_star) + "]`",
        "",
        "Only the direction of θ is identifiable for reaches with hard goal/obstacle constraints "
        "(scaling all",
        "weights together barely changes a plan): compare a learned θ̂ after scaling it by ⟨θ̂, θ*⟩ / ⟨θ̂, θ̂⟩.",
        "Not exactly: the non-exposed weights (accelerations, joint-limit penalty) stay fixed, "
        "so a uniformly",
        "scaled θ* can fit these noisy demos marginally better than θ* itself (2 θ*: about 1 mm lower loss).",
        "",
        "## Noise",
        "",
        "* teacher: smooth joint-space wobble (Gaussian-filtered white noise, σ = 0.15 s, faded in and out "
        f"with sin²), scaled to {args.noise * 100:g} cm RMS key-point displacement per motion;",
        f"* sensor: white joint noise, σ = {args.sensor_noise:g} rad, on every 100 Hz sample "
        "(rests included);",
        "* timing: each plan (21 points, 0.1 s) is interpolated with a clamped cubic spline to 100 Hz; "
        f"rests of {REST:g} s before and after every motion; "
        "between demos a slow repositioning move to the next start "
        f"(peak {TRANSIT_SPEED:g} rad/s, below `move_speed`, so it is not recorded).",
        "",
        "## Demos",
        "",
        "Context as a consumer reads it from the bag: q_start = first point, "
        "goal = end effector of the last point,",
        "obstacles = the bagged `/scene`. *Noise floor*: RMS key-point distance (m) between the "
        "demo (resampled to",
        "21 rows along its path) and the plan at θ* of that bagged context: "
        "the loss level a perfect θ reaches.",
        "",
        "*Default θ*: the same for the planner's default θ (every exposed θ = 5), a reference for learning.",
        "",
        "| demo key | points | goal (m) | obstacle (centre, radius m) "
        "| θ* replan | noise floor (m) | default θ (m) |",
        "|---|---|---|---|---|---|---|",
    ]
    for bag_demo, demo, success, floor, baseline in rows:
        goal = ", ".join(f"{v:.3f}" for v in demo.context.goal.position)
        if demo.context.obstacles:
            sphere = demo.context.obstacles[0]
            obstacle = "(" + ", ".join(f"{v:.3f}" for v in sphere.center) + f"), {sphere.radius:.3f}"
        else:
            obstacle = "—"
        lines.append(
            f"| `{bag_demo.key}` | {demo.positions.shape[0]} | ({goal}) | {obstacle} | "
            f"{'ok' if success else 'FAILED'} | {floor:.4f} | {baseline:.4f} |"
        )
    floors, baselines = [r[3] for r in rows], [r[4] for r in rows]
    lines += [
        "",
        f"Mean noise floor {np.mean(floors):.4f} m (max {np.max(floors):.4f} m); "
        f"default θ {np.mean(baselines):.4f} m.",
        "",
        "Read them with `dlmioc_ros.recording.read_demo_bags('bags/sample')` and",
        "`msg_adapters.joint_trajectory_demo(bag_demo.message, model, "
        "obstacles=marker_array_obstacles(bag_demo.scene))`.",
        "",
    ]
    (out / "TEACHER.md").write_text("\n".join(lines))


if __name__ == "__main__":
    sys.exit(main())
