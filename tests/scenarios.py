"""A virtual teacher for the training and tuner-node tests (ROS-free; no rclpy import).

The approach of ``bags/make_sample_bags.py``, scaled down for tests: a hidden θ* (the sample
bags' teacher: shoulder free, forearm and wrist reluctant), reach contexts on the bundled LWR 4+,
oracle plans with the ``MotionOptimizer`` at θ*, a small smooth joint wobble faded in and out (so a
motion starts and ends at rest), 100 Hz samples, and the demos either written as bags at test time
(``DemoBagWriter``, mcap or sqlite3) or streamed as joint states to a demo_recorder.

Everything is deterministic given the seeds.  Held-out evaluation re-plans contexts the tuner never
saw with the learned θ and with the tuner's initial random policy and scores both with the loss the
tuner uses (``dlmioc_ros.training.build_loss``).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np
from scipy.interpolate import CubicSpline

from dlmioc_ros.learning import (
    Demonstration,
    JointTrajectoryDemo,
    PlanJob,
    PlannerSpec,
    SerialEvaluator,
    cross_validate,
    evaluate_policies,
    random_policy,
)
from dlmioc_ros.learning.synthetic import SAMPLE_BAGS_THETA, random_reach_contexts, smooth_wobble
from dlmioc_ros.learning.timing import fit_demo_durations
from dlmioc_ros.planning import ParameterSpace, PlannerOptions, PlanningContext, PositionGoal
from dlmioc_ros.recording import RecordedDemo
from msg_adapters.bags import DemoBagWriter
from dlmioc_ros.robot import ArmModel
from dlmioc_ros.training import TrainingConfig, build_loss, default_bag_path, split_for_session
from msg_adapters.bag_demos import load_bag_demos

HORIZON = 12
DURATION = 2.0
HZ = 100.0
EPOCH_NS = 1_700_000_000 * 10**9

THETA_A = SAMPLE_BAGS_THETA  # the sample bags' hidden policy (bags/make_sample_bags.py)
# A clearly different style: the shoulder reluctant, forearm and wrist free.
THETA_B: dict[str, float] = {
    **THETA_A,
    "joint_velocity/lwr_a1_joint": 9.5,
    "joint_velocity/lwr_a2_joint": 9.0,
    "joint_velocity/lwr_a3_joint": 0.5,
    "joint_velocity/lwr_a4_joint": 1.0,
    "joint_velocity/lwr_a5_joint": 0.5,
    "joint_velocity/lwr_a6_joint": 0.5,
    "joint_velocity/lwr_a7_joint": 0.5,
}


@dataclass
class Teacher:
    """The arm, the planner the nodes use (horizon ``HORIZON``, ``DURATION`` s) and θ* by name."""

    spec: PlannerSpec
    model: ArmModel
    space: ParameterSpace
    evaluator: SerialEvaluator

    @classmethod
    def make(cls, horizon: int = HORIZON, duration: float = DURATION) -> "Teacher":
        spec = PlannerSpec.bundled_lwr(PlannerOptions(horizon=horizon, duration=duration))
        model = spec.build_model()
        return cls(spec, model, ParameterSpace(model.joint_names), SerialEvaluator(spec.build_optimizer()))

    def theta(self, values: Mapping[str, float] = THETA_A) -> np.ndarray:
        theta = self.space.default_theta()
        for name, value in values.items():
            theta[self.space.names.index(name)] = value
        return theta

    def plan(self, contexts: Sequence[PlanningContext], theta: np.ndarray) -> list:
        jobs = [PlanJob(f"c{k}", 0, c, theta, self.space.decode(theta)) for k, c in enumerate(contexts)]
        return self.evaluator.evaluate(jobs)

    def contexts(
        self, rng: np.random.Generator, count: int, theta: np.ndarray, *, obstacle: bool = True
    ) -> tuple[list, list]:
        """``count`` reach contexts whose plan at ``theta`` succeeds, and those plans."""
        found, plans = [], []
        while len(found) < count:
            (context,) = random_reach_contexts(model=self.model, rng=rng, count=1, obstacle=obstacle)
            (plan,) = self.plan([context], theta)
            if plan.success:
                found.append(context)
                plans.append(plan)
        return found, plans

    def chained_contexts(self, rng: np.random.Generator, count: int, theta: np.ndarray) -> tuple[list, list]:
        """Obstacle-free reaches, each starting where the previous plan ended (a continuous
        joint-state stream needs no repositioning moves between demos)."""
        q = np.asarray(self.model.default_posture, dtype=float)
        q_default = q.copy()
        lower, upper = self.model.lower + 0.15, self.model.upper - 0.15
        found, plans = [], []
        while len(found) < count:
            qg = np.clip(q_default + rng.uniform(-0.7, 0.7, self.model.n_joints), lower, upper)
            ee0, eeg = self.model.end_effector_positions(np.stack([q, qg]))
            kpg = self.model.key_point_positions(qg[None])[0]
            if eeg[0] < 0.3 or eeg[2] < 0.15 or kpg[:, 2].min() < 0.05 or np.linalg.norm(eeg - ee0) < 0.25:
                continue
            context = PlanningContext(q_start=q.copy(), goal=PositionGoal(eeg), obstacles=())
            (plan,) = self.plan([context], theta)
            if not plan.success:
                continue
            found.append(context)
            plans.append(plan)
            q = np.asarray(plan.trajectory[-1], dtype=float)
        return found, plans

    # ---------------------------------------------------------------- demos
    def motion(self, plan, rng: np.random.Generator, *, noise: float) -> np.ndarray:
        """(M, n) 100 Hz samples of a plan (clamped cubic spline) plus a faded smooth wobble of
        ``noise`` m RMS key-point displacement; starts and ends exactly at the plan's ends."""
        times = plan.dt * np.arange(len(plan.trajectory))
        fine = np.arange(0.0, times[-1] + 1e-9, 1.0 / HZ)
        q = CubicSpline(times, np.asarray(plan.trajectory), bc_type="clamped")(fine)
        if noise > 0:
            q = np.clip(
                q + smooth_wobble(self.model, q, rng, noise, sample_rate=HZ),
                self.model.lower,
                self.model.upper,
            )
        return q

    def recorded(self, plan, rng: np.random.Generator, start_ns: int, *, noise: float) -> RecordedDemo:
        q = self.motion(plan, rng, noise=noise)
        times = np.arange(len(q)) / HZ
        return RecordedDemo(
            start_ns=start_ns,
            times=times,
            positions=q,
            joint_names=self.model.joint_names,
            raw_samples=len(q),
        )

    def demo(
        self, context: PlanningContext, plan, rng: np.random.Generator, *, noise: float, label: str = ""
    ) -> JointTrajectoryDemo:
        """The in-memory demo a consumer would read from a bag of this plan."""
        q = self.motion(plan, rng, noise=noise)
        return JointTrajectoryDemo(
            context=context, positions=q, joint_names=self.model.joint_names, label=label
        ).conform(self.model)

    def write_bags(
        self,
        out: Path,
        contexts: Sequence[PlanningContext],
        plans: Sequence,
        rng: np.random.Generator,
        *,
        storage: str = "mcap",
        noise: float = 0.005,
        first_ns: int = EPOCH_NS,
    ) -> list[Path]:
        """One bag per demo (``/scene`` + ``/demos/trajectory``) in ``out``; returns the bag dirs."""
        writer = DemoBagWriter(out, storage=storage)
        bags = []
        for k, (context, plan) in enumerate(zip(contexts, plans)):
            demo = self.recorded(plan, rng, first_ns + k * 10 * 10**9, noise=noise)
            bags.append(writer.write(demo, obstacles=context.obstacles, frame_id="world"))
        return bags

    # ---------------------------------------------------------------- evaluation
    def losses(
        self,
        thetas: Sequence[np.ndarray],
        demos: Mapping[str, Demonstration],
        config: TrainingConfig | None = None,
        *,
        timed_by: Mapping[str, Demonstration] | None = None,
    ) -> list[float]:
        """Mean loss of each θ on ``demos`` (cold-started plans), with the tuner's loss; planned
        with the duration model a tuner fits to ``timed_by`` (its permanent demos) when given."""
        config = config or TrainingConfig()
        reports, _ = evaluate_policies(
            [np.asarray(t, dtype=float) for t in thetas],
            demos,
            space=self.space,
            loss=build_loss(config, self.model),
            model=self.model,
            evaluator=self.evaluator,
            durations=None if timed_by is None else fit_demo_durations(self.model, timed_by.values()),
        )
        return [r.total for r in reports]

    def initial_policy(self, seed: int, domain: tuple[float, float] = (0.0, 10.0)) -> np.ndarray:
        """The tuner's x0 for ``seed`` (its first draw from ``default_rng(seed)``)."""
        return random_policy(self.space, np.random.default_rng(seed), domain)


def cold_initial_random_losses(seed: int = 1) -> dict[str, float]:
    """The bundled sample bags' initial-random policy (``TrainingConfig(seed=seed)``), scored with an
    in-process cold evaluation: the numbers a session's report must give for it, per demo set."""
    config = TrainingConfig(seed=seed)
    optimizer = PlannerSpec.bundled_lwr(PlannerOptions()).build_optimizer()
    model = optimizer.model
    demos, errors = load_bag_demos([default_bag_path()], model)
    assert not errors, errors
    train, test = split_for_session(config, demos)
    space = ParameterSpace(model.joint_names)
    initial = random_policy(space, np.random.default_rng(seed), config.domain)
    table = cross_validate(
        {"initial random": initial},
        {"train": train, "test": test},
        space=space,
        loss=build_loss(config, model),
        model=model,
        evaluator=SerialEvaluator(optimizer),
        durations=fit_demo_durations(model, train.values()),  # the tuner's timing: its permanent demos'
    )
    return {demo_set: table.row("initial random", demo_set).total for demo_set in ("train", "test")}
