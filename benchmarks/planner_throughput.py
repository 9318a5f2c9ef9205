"""Planner throughput: plans per second for one tuner generation, in-process vs planner nodes.

    python benchmarks/planner_throughput.py [--contexts 8] [--candidates 6] [--repeats 5]
                                            [--horizon 20] [--domain-id N]
                                            [--max-in-flight 16] [--max-batch 8] [--json FILE]

A batch is ``candidates × contexts`` cold plans (θ scattered ±20 % around the default; reaches
around one sphere), solved by

1. ``SerialEvaluator`` in this process (the baseline),
2. ``RemotePlannerEvaluator`` with one planner node (``python -m dlmioc_ros.nodes.planner``),
3. the same with two planner nodes,

all measured in the same run; reported: median batch time over ``repeats`` (after one warm-up
batch), plans per second and the ratio to the in-process rate.  The jobs carry no warm start and
planners keep no state between requests, so every configuration solves the same cold problems
(results are checked to be identical, bit for bit).  The dispatcher uses the tuner node's
defaults (``DispatchOptions``: up to ``max_in_flight`` jobs per planner, sent in chunks of up to
``max_batch``).  ROS traffic stays in its own domain (default 101 + pid % 100, above
the test range 1..100) on localhost.  The evaluator's transport spins its own node in a thread
of this process, so with N planners there are N + 1 busy processes: on a 2-core machine two
planners cannot double the rate.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import platform
import shutil
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def make_jobs(model, space, contexts: int, candidates: int, seed: int) -> list:
    from dlmioc_ros.learning import PlanJob
    from dlmioc_ros.learning.synthetic import random_reach_contexts

    rng = np.random.default_rng(seed)
    found = random_reach_contexts(model, rng, contexts)  # one sphere beside each straight line
    thetas = [space.default_theta() * (1.0 + 0.2 * rng.standard_normal(space.dim)) for _ in range(candidates)]
    return [
        PlanJob(f"demo_{c}", k, ctx, th, space.decode(th))
        for k, th in enumerate(thetas)
        for c, ctx in enumerate(found)
    ]


def timed(evaluate, jobs, repeats: int) -> tuple[list[float], list]:
    evaluate(jobs)  # warm-up: first-touch allocations, discovery, JIT-free but cache-cold
    times, results = [], None
    for _ in range(repeats):
        start = time.perf_counter()
        results = evaluate(jobs)
        times.append(time.perf_counter() - start)
    return times, results


def start_planner(planner_id: str, horizon: int, env: dict[str, str], log_dir: Path) -> subprocess.Popen:
    from dlmioc_ros.processes import node_command

    log = open(log_dir / f"{planner_id}.log", "w")  # noqa: SIM115 - lives as long as the process
    cmd = node_command(
        "planner",
        {"planner_id": planner_id, "horizon": horizon, "live_requests": False, "heartbeat_period": 0.2},
        node_name=f"planner_{planner_id}",
    )
    return subprocess.Popen(cmd, env=env, stdout=log, stderr=subprocess.STDOUT, cwd=log_dir)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--contexts", type=int, default=8)
    parser.add_argument("--candidates", type=int, default=6)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--horizon", type=int, default=20)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--domain-id", type=int, default=101 + os.getpid() % 100)
    parser.add_argument(
        "--max-in-flight", type=int, default=16, help="jobs sent to one planner and not yet answered, at most"
    )
    parser.add_argument("--max-batch", type=int, default=8, help="jobs per request message, at most")
    parser.add_argument("--json", type=Path, help="also write the figures to this file")
    args = parser.parse_args(argv)

    # Isolate before rclpy is initialized: own domain, localhost discovery only.
    from dlmioc_ros.processes import DISCOVERY_WIDENING_VARIABLES, isolated_environment, stop_node_processes

    for name in DISCOVERY_WIDENING_VARIABLES:
        os.environ.pop(name, None)
    os.environ.update(isolated_environment(args.domain_id))
    env = {
        **os.environ,
        "PYTHONPATH": os.pathsep.join(filter(None, [str(ROOT), os.environ.get("PYTHONPATH")])),
    }

    import rclpy
    from rclpy.context import Context
    from rclpy.node import Node

    from dlmioc_ros.learning import LearningError, PlannerSpec, SerialEvaluator
    from dlmioc_ros.learning.dispatch import DispatchOptions
    from dlmioc_ros.nodes.remote_evaluator import RemotePlannerEvaluator
    from dlmioc_ros.planning import ParameterSpace, PlannerOptions

    # The planner nodes build the same spec from their parameters (bundled arm, horizon, defaults):
    # the evaluator uses them only if their heartbeats announce its fingerprint.
    spec = PlannerSpec.bundled_lwr(PlannerOptions(horizon=args.horizon))
    optimizer = spec.build_optimizer()
    model = optimizer.model
    space = ParameterSpace(model.joint_names)
    jobs = make_jobs(model, space, args.contexts, args.candidates, args.seed)
    serial = SerialEvaluator(optimizer)
    rows: list[dict] = []

    times, reference = timed(serial.evaluate, jobs, args.repeats)
    rows.append({"config": "in-process SerialEvaluator", "planners": 0, "times": times, "split": "-"})

    procs: list[subprocess.Popen] = []
    codes: list[int] = []
    # Everything acquired here is released in reverse order even if a step fails: the evaluator
    # (its transport's executor thread) first, then the node, rclpy and last the planner processes.
    with contextlib.ExitStack() as stack:
        stack.callback(lambda: codes.extend(stop_node_processes(procs)))
        context = Context()
        rclpy.init(context=context)
        stack.callback(rclpy.try_shutdown, context=context)
        node = Node("throughput_tuner", context=context)
        stack.callback(node.destroy_node)
        evaluator = RemotePlannerEvaluator(
            node,
            spec=spec,
            joint_names=model.joint_names,
            fallback=serial,
            options=DispatchOptions(
                max_in_flight=args.max_in_flight,
                max_batch=args.max_batch,
                heartbeat_timeout=2.0,
                planner_wait=10.0,
                fallback="never",
            ),
        )
        stack.callback(evaluator.close)
        log_dir = Path(os.environ.get("TMPDIR", "/tmp")) / f"planner_throughput_{os.getpid()}"
        log_dir.mkdir(parents=True, exist_ok=True)
        for count in (1, 2):
            ids = [f"bench_{k}" for k in range(count)]
            for pid in ids[len(procs) :]:
                procs.append(start_planner(pid, args.horizon, env, log_dir))
            # live_planners() reports the heartbeats the last batch took in: probe with one job
            # until the last batch saw every planner usable (started, compatible, matched).
            deadline = time.monotonic() + 60.0
            while True:
                try:
                    evaluator.evaluate(jobs[:1])
                except LearningError:  # no usable planner within planner_wait (fallback="never")
                    pass
                if evaluator.live_planners() == ids:
                    break
                if time.monotonic() > deadline:
                    raise RuntimeError(
                        f"planners {ids} did not come up (usable: {evaluator.live_planners()}); "
                        f"logs in {log_dir}"
                    )
                time.sleep(0.2)
            before = evaluator.stats()["per_planner"]
            times, results = timed(evaluator.evaluate, jobs, args.repeats)
            for got, want in zip(results, reference):
                if not np.array_equal(got.trajectory, want.trajectory):
                    raise RuntimeError("a remote plan differs from the in-process one")
            after = evaluator.stats()["per_planner"]
            split = "/".join(str(after.get(i, 0) - before.get(i, 0)) for i in ids)
            rows.append(
                {
                    "config": f"{count} planner node{'s' if count > 1 else ''}",
                    "planners": count,
                    "times": times,
                    "split": split,
                }
            )

    base = len(jobs) / statistics.median(rows[0]["times"])
    print(
        f"{len(jobs)} plans per batch ({args.candidates} candidates × {args.contexts} contexts), "
        f"T = {args.horizon}, median of {args.repeats} batches; {os.cpu_count()} CPUs; "
        f"planner exit codes {codes}"
    )
    print(
        f"{'configuration':<28} {'batch s':>8} {'plans/s':>8} {'× in-proc':>9}  jobs per planner "
        "(all repeats + warm-up)"
    )
    for row in rows:
        median = statistics.median(row["times"])
        row["median_s"] = median
        row["plans_per_s"] = len(jobs) / median
        row["ratio"] = row["plans_per_s"] / base
        print(
            f"{row['config']:<28} {median:8.3f} {row['plans_per_s']:8.1f} {row['ratio']:9.2f}  {row['split']}"
        )
    if all(code == 0 for code in codes):
        shutil.rmtree(log_dir, ignore_errors=True)  # planner logs are kept only when something failed
    else:
        print(f"planner logs: {log_dir}")
    if args.json:
        payload = {
            "jobs": len(jobs),
            "contexts": args.contexts,
            "candidates": args.candidates,
            "horizon": args.horizon,
            "repeats": args.repeats,
            "cpus": os.cpu_count(),
            "python": platform.python_version(),
            "rows": rows,
            "planner_exit_codes": codes,
        }
        args.json.write_text(json.dumps(payload, indent=2))
    return 0 if all(code == 0 for code in codes) else 1


if __name__ == "__main__":
    sys.exit(main())
