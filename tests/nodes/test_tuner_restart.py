"""Nothing lost across a tuner restart; a life-long tuner keeps its report current (issue 12, item 5).

The tuner runs as a process from its real entry point in the test's isolated domain (``ros_env``);
the test acts as the recorder: it publishes on ``demos/trajectory`` with the recorder's QoS
(``DEMO_QOS``, transient local: the publisher keeps its history for a tuner that comes later) and
watches ``tuner/status``.  Every wait is on state (status values, files, log lines), never a sleep.
"""

from __future__ import annotations

import csv
import json
import math
import os
import signal
import subprocess
import threading
from pathlib import Path
from typing import Any, Iterator

import numpy as np
import pytest
import yaml

rclpy = pytest.importorskip("rclpy")

from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from rclpy.context import Context  # noqa: E402
from rclpy.node import Node  # noqa: E402
from trajectory_msgs.msg import JointTrajectory  # noqa: E402

import msg_adapters as ma  # noqa: E402
from dlmioc_ros.nodes.common import DEMO_QOS, LATCHED_QOS, make_executor  # noqa: E402
from dlmioc_ros.processes import node_command, stop_node_process  # noqa: E402
from ros_isolation import wait_until  # noqa: E402
from scenarios import HORIZON, HZ, Teacher  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
TYPES = ma.rclpy_types()


class Harness:
    """Tuner processes (one at a time) and a helper node: a recorder-like demo publisher and a
    ``tuner/status`` listener."""

    def __init__(self, env: dict[str, str], tmp_path: Path) -> None:
        self.env = {
            **env,
            "PYTHONPATH": os.pathsep.join(filter(None, [str(ROOT), env.get("PYTHONPATH")])),
            "PYTHONUNBUFFERED": "1",
            "RCUTILS_COLORIZED_OUTPUT": "0",
        }
        self.tmp_path = tmp_path
        self.proc: subprocess.Popen | None = None
        self.log_path = tmp_path / "tuner.0.log"
        self.starts = 0
        self.lock = threading.Lock()
        self.status: list[dict[str, str]] = []
        self.context = Context()
        rclpy.init(context=self.context)
        self.node = Node("restart_test_helper", context=self.context)
        self.demos = self.node.create_publisher(JointTrajectory, "demos/trajectory", DEMO_QOS)
        self.node.create_subscription(DiagnosticArray, "tuner/status", self._on_status, LATCHED_QOS)
        self.executor = make_executor(self.context)
        self.executor.add_node(self.node)
        self.thread = threading.Thread(target=self.executor.spin, daemon=True)
        self.thread.start()

    def _on_status(self, msg: DiagnosticArray) -> None:
        values = ma.diagnostic_status(msg, "tuner").values
        with self.lock:
            self.status.append(values)

    def start(self, params: dict[str, Any]) -> subprocess.Popen:
        self.starts += 1
        self.log_path = self.tmp_path / f"tuner.{self.starts}.log"
        with self.lock:
            self.status.clear()  # what the previous process said is no longer news
        with open(self.log_path, "w") as log:
            self.proc = subprocess.Popen(
                node_command("tuner", params),
                env=self.env,
                cwd=self.tmp_path,
                stdout=log,
                stderr=subprocess.STDOUT,
            )
        return self.proc

    def log(self) -> str:
        return self.log_path.read_text()

    def wait_status(self, what: str, predicate: Any, timeout: float = 60.0) -> dict[str, str]:
        def seen() -> dict[str, str] | None:
            assert self.proc is not None and self.proc.poll() is None, self.log()[-3000:]
            with self.lock:
                return next((v for v in reversed(self.status) if predicate(v)), None)

        try:
            return wait_until(seen, timeout, what)
        except AssertionError as err:
            raise AssertionError(f"{err}\n--- tuner log tail ---\n{self.log()[-3000:]}") from None

    def generations(self) -> list[int]:
        return [
            int(line.split("]: generation ")[1].split(":")[0])
            for line in self.log().splitlines()
            if "]: generation " in line
        ]

    def close(self) -> int | None:
        code = None
        if self.proc is not None and self.proc.poll() is None:
            code = stop_node_process(self.proc, timeout=15.0)
        self.executor.shutdown(timeout_sec=5.0)
        self.thread.join(timeout=5.0)
        self.node.destroy_node()
        rclpy.shutdown(context=self.context)
        return code


@pytest.fixture
def harness(ros_env: dict[str, str], tmp_path: Path) -> Iterator[Harness]:
    h = Harness(ros_env, tmp_path)
    try:
        yield h
    finally:
        code = h.close()
        assert code in (None, 0), h.log()[-3000:]


@pytest.fixture(scope="module")
def teacher() -> Teacher:
    return Teacher.make()


def demo_messages(teacher: Teacher, count: int, seed: int = 7) -> list[JointTrajectory]:
    """``count`` demos of θ* as the recorder announces them (stamp = the demo key), 10 s apart."""
    rng = np.random.default_rng(seed)
    _, plans = teacher.contexts(rng, count, teacher.theta(), obstacle=False)
    messages = []
    for k, plan in enumerate(plans):
        motion = teacher.motion(plan, rng, noise=0.005)
        msg = ma.trajectory_to_joint_trajectory(motion, 1.0 / HZ, teacher.model.joint_names, TYPES)
        msg.header.stamp = TYPES.Time(sec=1_770_000_000 + 10 * k, nanosec=0)
        messages.append(msg)
    return messages


def key_of(msg: JointTrajectory) -> str:
    return f"topic/{msg.header.stamp.sec}.{msg.header.stamp.nanosec:09d}"


@pytest.mark.ros
def test_a_demo_announced_while_the_tuner_is_down_is_taken_in_once_after_a_kill(
    harness: Harness, teacher: Teacher, tmp_path: Path
) -> None:
    first, second, while_down = demo_messages(teacher, 3)
    bad = demo_messages(teacher, 1, seed=8)[0]
    bad.header.stamp = TYPES.Time(sec=1_770_000_005, nanosec=0)
    bad.points[3].positions[1] = math.nan
    output = tmp_path / "out"
    # No generation runs (min_demos is never reached): the test is about which demos the tuner has.
    params = {
        "horizon": HORIZON,
        "evaluator": "inprocess",
        "output_dir": str(output),
        "min_demos": 100,
        "status_period": 0.1,
    }
    for msg in (first, bad, second):  # before the tuner runs: it gets them from the history
        harness.demos.publish(msg)
    tuner = harness.start(params)
    before = harness.wait_status(
        "the first tuner to take two demos and drop the bad one",
        lambda v: v.get("demos") == "2" and v.get("dropped_trajectory") == "1",
    )
    assert before["repeated_demos"] == "0"
    sidecar = output / "checkpoint.session.json"

    def kept() -> bool:  # the drop counter and both keys are on disk (the demos are in the checkpoint)
        if not sidecar.is_file():
            return False
        memory = json.loads(sidecar.read_text())
        return memory["dropped"] == {"trajectory": 1} and {key_of(first), key_of(second)} <= set(
            memory["taken"]
        )

    wait_until(kept, 30.0, "the session memory to hold the drop and the demos")
    tuner.send_signal(signal.SIGKILL)
    assert tuner.wait(timeout=10.0) == -signal.SIGKILL
    first_log = harness.log()

    harness.demos.publish(while_down)  # the recorder announces a demo while no tuner runs
    harness.start(params)
    after = harness.wait_status(
        "the restarted tuner to take the new demo and recognize the history it had",
        lambda v: v.get("demos") == "3" and v.get("repeated_demos") == "3",
    )
    assert after["dropped_trajectory"] == "1" and after["queued_demos"] == "0"  # survived, not recounted
    log = harness.log()
    assert "resumed" in log and "with 2 demos" in log, log[-3000:]
    added = [line for line in log.splitlines() if "added permanent demo" in line]
    assert len(added) == 1 and key_of(while_down) in added[0], added
    assert "dropped trajectory" not in log and "already in use" not in log, log[-3000:]
    assert sum(f"added permanent demo {key_of(first)};" in line for line in first_log.splitlines()) == 1
    wait_until(
        lambda: key_of(while_down) in json.loads(sidecar.read_text())["taken"], 30.0, "the new key kept"
    )


@pytest.mark.ros
def test_a_life_long_tuner_stopped_by_sigint_leaves_current_results(
    harness: Harness, teacher: Teacher, tmp_path: Path
) -> None:
    rng = np.random.default_rng(1)
    contexts, plans = teacher.contexts(rng, 3, teacher.theta(), obstacle=False)
    teacher.write_bags(tmp_path / "bags", contexts, plans, rng, noise=0.005)
    output = tmp_path / "out"
    params = {
        "horizon": HORIZON,
        "population": 4,
        "evaluator": "inprocess",
        "bags": [str(tmp_path / "bags")],
        "test_fraction": 0.0,
        "output_dir": str(output),
        "report_every": 2,  # no max_generations: it would run for ever
        "status_period": 0.1,
    }
    tuner = harness.start(params)

    def periodic() -> bool:
        assert tuner.poll() is None, harness.log()[-3000:]
        result = output / "result.yaml"
        return result.is_file() and yaml.safe_load(result.read_text())["generations"] >= 2

    wait_until(periodic, 120.0, "the results of generation 2, written while it runs")
    wait_until(lambda: len(harness.generations()) >= 3, 120.0, "a generation after that report")
    tuner.send_signal(signal.SIGINT)
    assert tuner.wait(timeout=60.0) == 0, harness.log()[-3000:]  # the running generation finishes first
    done = harness.generations()
    assert done == list(range(len(done))) and len(done) >= 3
    result = yaml.safe_load((output / "result.yaml").read_text())
    assert result["generations"] == len(done) and "outliers" in result  # current: the last generation
    with open(output / "history.csv") as f:
        assert [int(r["generation"]) for r in csv.DictReader(f)] == done
    assert (output / "learning_curve.png").stat().st_size > 0
    assert f"results of {len(done)} generations in {output}" in harness.log()
    assert "Traceback" not in harness.log()
