"""The evaluation contract end to end: any number of planner nodes gives the in-process history.

The tuner node runs as a process on bags/sample with one seed, three ways — in-process evaluator,
one planner node, two planner nodes — and once more with two planners of which one is killed
(SIGKILL) mid-generation.  Every run must produce the same per-generation best, median and
CMA-mean losses and the same published θ, bit for bit, and the report must score what the tuner
scored (result.yaml's loss = the learned/train row; the initial-random rows = an in-process cold
evaluation of that θ).
"""

from __future__ import annotations

import csv
import signal
import subprocess
import threading
from pathlib import Path

import pytest
import yaml

pytest.importorskip("rclpy")

from dlmioc_ros.processes import node_command, stop_node_processes  # noqa: E402
from dlmioc_ros.training import default_bag_path  # noqa: E402
from scenarios import cold_initial_random_losses  # noqa: E402

GENERATIONS = 5
SEED = 1
HISTORY = ("generation", "best_loss", "median_loss", "mean_loss", "best_so_far", "evaluations")


def run_tuner(
    env: dict[str, str], out: Path, *, planners: int, kill_after_generation: int | None = None
) -> dict:
    """Run the tuner node (and its planners) to the end; returns history, result and tuner log."""
    out.mkdir(parents=True)
    procs: list[subprocess.Popen] = []
    for k in range(planners):
        cmd = node_command(
            "planner",
            {"planner_id": f"p{k}", "live_requests": False, "heartbeat_period": 0.2},
            node_name=f"p{k}",
        )
        procs.append(subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT))
    params = {
        "bags": [str(default_bag_path())],
        "output_dir": str(out),
        "max_generations": GENERATIONS,
        "seed": SEED,
        "exit_when_done": True,
        "evaluator": "remote" if planners else "inprocess",
        "planner_wait": 60.0,
    }
    tuner = subprocess.Popen(
        node_command("tuner", params), env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True
    )
    lines: list[str] = []
    killed = threading.Event()

    def pump() -> None:
        assert tuner.stdout is not None
        for line in tuner.stdout:
            lines.append(line)
            if (
                kill_after_generation is not None
                and f"generation {kill_after_generation}:" in line
                and not killed.is_set()
            ):
                procs[-1].send_signal(signal.SIGKILL)  # the next generation is already being dispatched
                killed.set()

    reader = threading.Thread(target=pump, daemon=True)
    reader.start()
    try:
        tuner.wait(timeout=240)
    finally:
        codes = stop_node_processes([tuner, *reversed(procs)])
        reader.join(timeout=5)
    log = "".join(lines)
    assert codes[0] == 0, log[-3000:]
    with open(out / "history.csv", newline="") as handle:
        history = [tuple(row[k] for k in HISTORY) for row in csv.DictReader(handle)]
    with open(out / "cross_validation.csv", newline="") as handle:
        table = {(row["policy"], row["set"]): float(row["total"]) for row in csv.DictReader(handle)}
    return {
        "history": history,
        "result": yaml.safe_load((out / "result.yaml").read_text()),
        "table": table,
        "log": log,
        "killed": killed.is_set(),
    }


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, dict]:
    from ros_isolation import isolated_ros_env, next_domain_id

    # unbuffered: the kill variant reacts to the tuner's log line as it is written
    env = {
        **isolated_ros_env(next_domain_id()),
        "PYTHONUNBUFFERED": "1",
        "RCUTILS_LOGGING_BUFFERED_STREAM": "0",
    }
    base = tmp_path_factory.mktemp("distributed")
    return {
        "inprocess": run_tuner(env, base / "inprocess", planners=0),
        "planners_1": run_tuner(env, base / "planners_1", planners=1),
        "planners_2": run_tuner(env, base / "planners_2", planners=2),
        "planners_2_one_killed": run_tuner(env, base / "killed", planners=2, kill_after_generation=1),
    }


@pytest.mark.ros
@pytest.mark.slow
@pytest.mark.parametrize("config", ["planners_1", "planners_2", "planners_2_one_killed"])
def test_planner_nodes_give_the_in_process_history_bit_for_bit(runs: dict[str, dict], config: str) -> None:
    reference, got = runs["inprocess"], runs[config]
    assert len(reference["history"]) == GENERATIONS
    assert got["history"] == reference["history"]  # the CSV holds repr(float): equal text = equal bits
    assert got["result"]["theta"] == reference["result"]["theta"]
    assert got["result"]["loss"] == reference["result"]["loss"]
    assert got["table"] == reference["table"]
    assert (
        "jobs solved in-process by the fallback evaluator" not in got["log"]
        or config == "planners_2_one_killed"
    )
    if config == "planners_2_one_killed":
        assert got["killed"] and "is gone; re-dispatching" in got["log"], got["log"][-3000:]


@pytest.mark.ros
@pytest.mark.slow
def test_the_report_scores_what_the_tuner_scored(runs: dict[str, dict]) -> None:
    run = runs["planners_2"]
    table, result = run["table"], run["result"]
    learned_train = table[("learned", "train")]
    assert learned_train == pytest.approx(result["loss"], rel=1e-9)
    assert learned_train < table[("initial random", "train")]
    assert table[("learned", "test")] < table[("initial random", "test")]
    # The initial-random rows equal an in-process cold evaluation of that θ (no planner state).
    cold = cold_initial_random_losses(SEED)
    for demo_set in ("train", "test"):
        assert table[("initial random", demo_set)] == cold[demo_set]
