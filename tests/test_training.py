"""Training sessions without ROS: bag demos in, a learned θ out (``dlmioc_ros.training``,
``train_from_bags``).

Bags are written at test time (``DemoBagWriter``, both storages) from oracle plans of a hidden θ*
(``tests/scenarios.py``, the approach of ``bags/make_sample_bags.py``).  Learning is judged on
contexts the tuner never saw: the learned θ from ``result.yaml`` against the tuner's initial
random policy x0 (``random_policy(space, default_rng(seed), domain)``), both planned cold and
scored with the tuner's loss.
"""

from __future__ import annotations

import csv
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from scenarios import Teacher
from dlmioc_ros.cli import train as train_cli
from msg_adapters.bag_demos import load_bag_demos

SEED = 1
POPULATION = 8
GENERATIONS = 8
BAGS = 8


@pytest.fixture(scope="module")
def teacher() -> Teacher:
    return Teacher.make()


def _storage_file(bag: Path) -> Path:
    return next(p for p in bag.iterdir() if p.suffix in (".mcap", ".db3"))


# ----------------------------------------------------------------------------- load_bag_demos


def test_load_bag_demos_reads_both_storages_with_their_scenes(tmp_path: Path, teacher: Teacher) -> None:
    rng = np.random.default_rng(5)
    theta = teacher.theta()
    written = {}
    for storage, first_ns in (("mcap", 1_700_000_000 * 10**9), ("sqlite3", 1_800_000_000 * 10**9)):
        contexts, plans = teacher.contexts(rng, 2, theta, obstacle=True)
        free, free_plans = teacher.contexts(rng, 1, theta, obstacle=False)
        contexts, plans = contexts + free, plans + free_plans
        bags = teacher.write_bags(
            tmp_path / storage, contexts, plans, rng, storage=storage, first_ns=first_ns
        )
        suffix = ".mcap" if storage == "mcap" else ".db3"
        assert all(_storage_file(b).suffix == suffix for b in bags)
        for k, (bag, context, plan) in enumerate(zip(bags, contexts, plans)):
            sec = first_ns // 10**9 + 10 * k
            written[f"{bag.name}/{sec}.000000000"] = (context, plan)

    demos, errors = load_bag_demos([tmp_path / "mcap", tmp_path / "sqlite3"], teacher.model)
    assert errors == []
    assert sorted(demos) == sorted(written)
    for key, demo in demos.items():
        context, plan = written[key]
        ctx = demo.context
        np.testing.assert_allclose(ctx.q_start, plan.trajectory[0], atol=1e-12)
        end = teacher.model.end_effector_positions(np.asarray(plan.trajectory[-1:]))[0]
        np.testing.assert_allclose(ctx.goal.position, end, atol=1e-9)
        np.testing.assert_allclose(demo.positions[-1], plan.trajectory[-1], atol=1e-12)
        assert demo.label == key
        # the scene stored with each demo comes back as its obstacles
        assert len(ctx.obstacles) == len(context.obstacles)
        for got, want in zip(ctx.obstacles, context.obstacles):
            np.testing.assert_allclose(got.center, want.center, atol=1e-12)
            assert got.radius == pytest.approx(want.radius, abs=1e-12)
    assert sum(1 for d in demos.values() if d.context.obstacles) == 4


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_corrupt_and_truncated_bags_are_reported_and_the_rest_load(
    tmp_path: Path, teacher: Teacher, storage: str
) -> None:
    rng = np.random.default_rng(6)
    contexts, plans = teacher.contexts(rng, 4, teacher.theta(), obstacle=False)
    bags = teacher.write_bags(tmp_path, contexts, plans, rng, storage=storage)
    data = _storage_file(bags[1]).read_bytes()
    _storage_file(bags[1]).write_bytes(data[: len(data) // 2])  # truncated
    (bags[2] / "metadata.yaml").write_text("rosbag2_bagfile_information: [1, 2\n")  # corrupt metadata

    demos, errors = load_bag_demos([tmp_path], teacher.model)
    assert sorted(k.split("/")[0] for k in demos) == [bags[0].name, bags[3].name]
    assert len(errors) == 2, errors
    assert errors[0].startswith(f"{bags[1].name}: ") and errors[1].startswith(f"{bags[2].name}: ")
    # a path that does not exist is one more error, not an exception
    demos2, errors2 = load_bag_demos([tmp_path / "nope", bags[0]], teacher.model)
    assert list(demos2) == [k for k in demos if k.startswith(bags[0].name)]
    assert len(errors2) == 1 and "no such file" in errors2[0]


def test_same_bag_names_under_two_paths_lose_no_demo(tmp_path: Path, teacher: Teacher) -> None:
    rng = np.random.default_rng(7)
    contexts, plans = teacher.contexts(rng, 2, teacher.theta(), obstacle=False)
    teacher.write_bags(tmp_path / "monday", contexts[:1], plans[:1], rng)  # monday/demo_0001
    teacher.write_bags(tmp_path / "tuesday", contexts[1:], plans[1:], rng)  # tuesday/demo_0001, same stamp
    demos, errors = load_bag_demos([tmp_path / "monday", tmp_path / "tuesday"], teacher.model)
    assert len(demos) + len(errors) == 2, (list(demos), errors)


# ----------------------------------------------------------------------------- train_from_bags


@pytest.fixture(scope="module")
def bag_problem(tmp_path_factory: pytest.TempPathFactory, teacher: Teacher) -> dict:
    """BAGS obstacle-free demos of θ* (mcap) and 5 held-out noise-free demos of new contexts."""
    root = tmp_path_factory.mktemp("train")
    rng = np.random.default_rng(1)
    theta_star = teacher.theta()
    contexts, plans = teacher.contexts(rng, BAGS, theta_star, obstacle=False)
    teacher.write_bags(root / "bags", contexts, plans, rng, noise=0.005)
    held_rng = np.random.default_rng(101)
    held, held_plans = teacher.contexts(held_rng, 5, theta_star, obstacle=False)
    held_out = {
        f"held/{k}": teacher.demo(c, p, held_rng, noise=0.0) for k, (c, p) in enumerate(zip(held, held_plans))
    }
    return {"root": root, "bags": root / "bags", "held_out": held_out, "theta_star": theta_star}


def _train(bags: Path, output: Path, generations: int) -> int:
    return train_cli.main(
        [
            str(bags),
            "--output",
            str(output),
            "--generations",
            str(generations),
            "--workers",
            "1",
            "--seed",
            str(SEED),
            "--horizon",
            "12",
            "--population",
            str(POPULATION),
        ]
    )


def _result(output: Path) -> tuple[dict, list[dict[str, str]]]:
    result = yaml.safe_load((output / "result.yaml").read_text())
    with open(output / "history.csv") as f:
        history = list(csv.DictReader(f))
    return result, history


@pytest.fixture(scope="module")
def trained(bag_problem: dict) -> Path:
    output = bag_problem["root"] / "uninterrupted"
    assert _train(bag_problem["bags"], output, GENERATIONS) == 0
    return output


@pytest.mark.slow
def test_train_from_bags_lowers_the_held_out_loss(trained: Path, bag_problem: dict, teacher: Teacher) -> None:
    result, history = _result(trained)
    assert result["generations"] == GENERATIONS and len(history) == GENERATIONS
    theta = np.array([result["theta"][name] for name in teacher.space.names])
    x0 = teacher.initial_policy(SEED)
    oracle, learned, random = teacher.losses([bag_problem["theta_star"], theta, x0], bag_problem["held_out"])
    print(f"held-out loss: oracle {oracle:.5f}, learned {learned:.5f}, initial random {random:.5f}")
    assert learned < 0.5 * random
    assert float(history[-1]["best_so_far"]) < 0.5 * float(history[0]["best_so_far"])
    # the tool's own held-out table (2 of the 8 bags) says the same
    table = (trained / "cross_validation.md").read_text()
    rows = {
        (m.group(1), m.group(2)): float(m.group(3))
        for m in re.finditer(
            r"^\| (learned|initial random) \| (train|test) \| \d+ \| ([0-9.e+-]+) \|", table, re.M
        )
    }
    assert set(rows) == {(p, s) for p in ("learned", "initial random") for s in ("train", "test")}, table
    assert rows[("learned", "test")] < rows[("initial random", "test")]


@pytest.mark.slow
def test_rerun_with_the_same_output_resumes_bit_identically(
    trained: Path, bag_problem: dict, capsys: pytest.CaptureFixture[str]
) -> None:
    output = bag_problem["root"] / "interrupted"
    half = GENERATIONS // 2
    assert _train(bag_problem["bags"], output, half) == 0
    _, first = _result(output)
    assert [int(r["generation"]) for r in first] == list(range(half))
    capsys.readouterr()
    assert _train(bag_problem["bags"], output, GENERATIONS) == 0
    out = capsys.readouterr().out
    assert f"at generation {half} with" in out and "resumed" in out, out[:2000]
    resumed, history = _result(output)
    reference, ref_history = _result(trained)
    assert [int(r["generation"]) for r in history] == list(range(GENERATIONS))
    assert resumed["theta"] == reference["theta"]  # exact floats
    assert resumed["loss"] == reference["loss"]
    assert (resumed["generations"], resumed["evaluations"]) == (
        reference["generations"],
        reference["evaluations"],
    )
    timing = {"wall_time", "elapsed"}
    for got, want in zip(history, ref_history):
        assert {k: v for k, v in got.items() if k not in timing} == {
            k: v for k, v in want.items() if k not in timing
        }


@pytest.mark.slow
def test_sqlite3_bags_train_exactly_like_mcap_bags(
    trained: Path, bag_problem: dict, teacher: Teacher
) -> None:
    # The same demos as bag_problem's (same generator sequence), stored as sqlite3: the storage
    # must make no difference to what is learned.
    rng = np.random.default_rng(1)
    contexts, plans = teacher.contexts(rng, BAGS, bag_problem["theta_star"], obstacle=False)
    bags = teacher.write_bags(
        bag_problem["root"] / "sqlite_bags", contexts, plans, rng, noise=0.005, storage="sqlite3"
    )
    assert all(_storage_file(b).suffix == ".db3" for b in bags)
    output = bag_problem["root"] / "from_sqlite3"
    assert _train(bag_problem["root"] / "sqlite_bags", output, GENERATIONS) == 0
    got, _ = _result(output)
    want, _ = _result(trained)
    assert got["theta"] == want["theta"] and got["loss"] == want["loss"]


@pytest.mark.parametrize(
    "module", ["dlmioc_ros.learning", "dlmioc_ros.training", "dlmioc_ros.planning", "dlmioc_ros.robot"]
)
def test_the_core_imports_without_rclpy(module: str) -> None:
    # ROS-free core: a fresh interpreter imports it and rclpy stays out of sys.modules.
    code = f"import sys, {module}; print('rclpy' in sys.modules)"
    done = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=Path(__file__).resolve().parents[1],
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "False"


def test_bag_sketches_and_scenes_in_another_frame_are_reported_and_skipped(
    tmp_path: Path, teacher: Teacher
) -> None:
    import msg_adapters as ma
    from msg_adapters.bags import DemoBagWriter
    from dlmioc_ros.planning import Sphere

    writer = DemoBagWriter(tmp_path / "bags")
    rt = writer.types
    names = list(teacher.model.joint_names)
    q0 = np.asarray(teacher.model.default_posture, dtype=float)
    trace = teacher.model.end_effector_positions(np.stack([q0, q0 + 0.1, q0 + 0.2]))
    for k, (scene_frame, path_frame) in enumerate(
        (("world", "world"), ("camera", "world"), ("world", "camera"), ("", ""))
    ):
        stamp = (1_700_000_400 + k) * 10**9
        writer.write_messages(
            [
                (
                    "/scene",
                    ma.obstacles_to_marker_array(
                        [Sphere(center=[0.6, -0.4, 0.3], radius=0.05)], scene_frame, rt
                    ),
                    stamp,
                ),
                ("/joint_states", ma.positions_to_joint_state(q0, names, rt), stamp + 1),
                ("/demos/sketch", ma.points_to_path(trace, path_frame, rt, stamp=stamp / 1e9), stamp + 2),
            ]
        )
    demos, errors = load_bag_demos([tmp_path / "bags"], teacher.model)
    assert sorted(k.split("/")[0] for k in demos) == ["demo_0001", "demo_0004"], (list(demos), errors)
    assert [e.split(":")[0].split("/")[0] for e in errors] == ["demo_0002", "demo_0003"], errors
    assert all("frame_id is 'camera'" in e and "expected" in e and "'world'" in e for e in errors), errors
    demos, errors = load_bag_demos([tmp_path / "bags"], teacher.model, world_frame="camera")
    assert sorted(k.split("/")[0] for k in demos) == ["demo_0004"] and len(errors) == 3, errors
    demos, errors = load_bag_demos([tmp_path / "bags"], teacher.model, world_frame=None)  # no check
    assert len(demos) == 4 and errors == []
