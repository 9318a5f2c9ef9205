"""The ``planners`` mode of benchmarks/advice.py: a remote evaluator over planner node processes.

Kept apart so that the in-process mode needs no ROS.  The planners run as ``python -m
dlmioc_ros.nodes.planner`` processes with their default parameters (which must describe the same
planner as ``spec``: the evaluator ignores planners whose announcement differs), in a ROS domain of
their own on localhost; the evaluator's transport spins a node of its own in this process.
"""

from __future__ import annotations

import os
import subprocess
import time
from contextlib import contextmanager
from typing import Iterator

from dlmioc_ros.learning import PlannerSpec, SerialEvaluator
from dlmioc_ros.learning.dispatch import DispatchOptions
from dlmioc_ros.processes import isolated_environment, node_command, stop_node_processes
from dlmioc_ros.robot import ArmModel

DOMAIN_ID = 97


@contextmanager
def remote_evaluator(spec: PlannerSpec, model: ArmModel, *, planners: int) -> Iterator[object]:
    """A ``RemotePlannerEvaluator`` with ``planners`` planner nodes up and announced."""
    os.environ.update(isolated_environment(DOMAIN_ID))  # before rclpy.init: this process joins the domain
    import rclpy

    from dlmioc_ros.nodes.remote_evaluator import RemotePlannerEvaluator

    env = dict(os.environ)
    procs = [
        subprocess.Popen(
            node_command("planner", {"planner_id": f"advice_bench_{k}", "live_requests": False}),
            env=env,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.STDOUT,
        )
        for k in range(planners)
    ]
    rclpy.init()
    node = rclpy.create_node("advice_bench_tuner")  # the evaluator's transport spins a node of its own
    evaluator = RemotePlannerEvaluator(
        node,
        spec=spec,
        joint_names=model.joint_names,
        fallback=SerialEvaluator(spec.build_optimizer()),
        options=DispatchOptions(planner_wait=60.0),
    )
    try:
        deadline = time.monotonic() + 120.0
        while len(evaluator.live_planners()) < planners:
            if time.monotonic() > deadline:
                raise RuntimeError(f"only {len(evaluator.live_planners())} of {planners} planners announced")
            time.sleep(0.2)
        yield evaluator
    finally:
        evaluator.close()
        node.destroy_node()
        rclpy.try_shutdown()
        stop_node_processes(procs)
