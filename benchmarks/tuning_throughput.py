"""Tuning throughput: seconds per tuner generation, in-process vs planner nodes, on the real tuner loop.

    python benchmarks/tuning_throughput.py [--bags DIR] [--generations 10] [--rounds 1]
                                           [--configs inprocess_1 inprocess_2 planners_1 planners_2]
                                           [--domain-id N] [--json FILE]

Every configuration runs the ``tuner`` node as a process (``python -m dlmioc_ros.nodes.tuner``) on
the same bags (default: the bundled ``bags/sample``) with the same seed for ``--generations``
generations and ``exit_when_done``; its ``history.csv`` gives each generation's wall time:

* ``inprocess_1``: ``evaluator:=inprocess workers:=1`` (the baseline: one process plans and scores),
* ``inprocess_2``: ``evaluator:=inprocess workers:=2`` (a process pool),
* ``planners_1`` / ``planners_2``: ``evaluator:=remote`` with 1 or 2 planner node processes.

All configurations run in one invocation, alternating round by round; the table gives the median
per-generation wall time over all rounds, the ratio of each configuration's rate to the baselines'
(> 1 = faster), and whether every configuration produced the same history (best, median and CMA-mean
loss per generation, bit for bit: the evaluation contract).  The last column is the median CPU
time of a run's processes (start-up and report included): other jobs on a shared machine stretch
the wall times, hardly the CPU time, so it shows what a configuration costs.  ROS traffic stays in
its own domain on localhost.  Targets (issue 8, 2-core machine): planners_1 ≥ 0.9 × inprocess_1;
planners_2 ≥ 1.6 × inprocess_1 and ≥ 0.9 × inprocess_2.  Each target line also gives the ratio
within every round (the two runs of a round are minutes apart; this VM's speed drifts by tens of
per cent within an hour) and the median of those paired ratios.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import platform
import resource
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from dlmioc_ros.processes import isolated_environment, node_command, stop_node_processes
from dlmioc_ros.training import default_bag_path

CONFIGS = {
    "inprocess_1": {"planners": 0, "workers": 1},
    "inprocess_2": {"planners": 0, "workers": 2},
    "planners_1": {"planners": 1, "workers": 1},
    "planners_2": {"planners": 2, "workers": 1},
}
TARGETS = (
    ("planners_1", "inprocess_1", 0.9),
    ("planners_2", "inprocess_1", 1.6),
    ("planners_2", "inprocess_2", 0.9),
)
_HISTORY_KEYS = ("generation", "best_loss", "median_loss", "mean_loss", "best_so_far")


def run_config(
    name: str, *, bags: Path, generations: int, seed: int, env: dict[str, str], workdir: Path, timeout: float
) -> dict:
    """One tuner run (plus its planners); returns the history rows, exit codes and CPU seconds."""
    cfg = CONFIGS[name]
    out = workdir / name
    out.mkdir(parents=True, exist_ok=True)
    for stale in out.glob("*"):
        stale.unlink()
    procs: list[subprocess.Popen] = []
    logs = []
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    try:
        for k in range(cfg["planners"]):
            log = open(out / f"planner_{k}.log", "w")  # noqa: SIM115 - closed below
            logs.append(log)
            cmd = node_command(
                "planner",
                {"planner_id": f"bench_{k}", "live_requests": False},
                node_name=f"bench_planner_{k}",
            )
            procs.append(subprocess.Popen(cmd, env=env, stdout=log, stderr=subprocess.STDOUT))
        log = open(out / "tuner.log", "w")  # noqa: SIM115 - closed below
        logs.append(log)
        params = {
            "bags": [str(bags)],
            "output_dir": str(out),
            "checkpoint": str(out / "checkpoint.pkl"),
            "max_generations": generations,
            "seed": seed,
            "exit_when_done": True,
            "evaluator": "remote" if cfg["planners"] else "inprocess",
            "workers": cfg["workers"],
            "planner_wait": 30.0,
        }
        tuner = subprocess.Popen(node_command("tuner", params), env=env, stdout=log, stderr=subprocess.STDOUT)
        procs.append(tuner)
        started = time.monotonic()
        tuner.wait(timeout=timeout)
        total = time.monotonic() - started
    finally:
        codes = stop_node_processes(list(reversed(procs)), sig=signal.SIGINT)
        for log in logs:
            log.close()
    after = resource.getrusage(resource.RUSAGE_CHILDREN)  # of the processes waited for above
    cpu = after.ru_utime + after.ru_stime - before.ru_utime - before.ru_stime
    with open(out / "history.csv", newline="") as handle:
        rows = list(csv.DictReader(handle))
    if len(rows) != generations:
        raise RuntimeError(
            f"{name}: {len(rows)} generations in {out / 'history.csv'}, expected {generations}"
        )
    return {"rows": rows, "exit_codes": codes, "process_s": total, "cpu_s": cpu}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--bags", type=Path, default=None, help="bag directory (default: bundled sample)")
    parser.add_argument("--generations", type=int, default=10)
    parser.add_argument("--rounds", type=int, default=1, help="runs of every configuration, alternating")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--configs", nargs="+", choices=list(CONFIGS), default=list(CONFIGS))
    parser.add_argument("--domain-id", type=int, default=101 + os.getpid() % 100)
    parser.add_argument("--timeout", type=float, default=600.0, help="s one tuner run may take")
    parser.add_argument("--json", type=Path, help="also write the figures to this file")
    args = parser.parse_args(argv)
    if args.generations < 1 or args.rounds < 1:
        parser.error("--generations and --rounds must be >= 1")
    bags = (args.bags or default_bag_path()).resolve()
    env = {**isolated_environment(args.domain_id), "PYTHONUNBUFFERED": "1", "RCUTILS_COLORIZED_OUTPUT": "0"}
    walls: dict[str, list[float]] = {name: [] for name in args.configs}
    histories: dict[str, list[tuple]] = {}
    codes: dict[str, list[int]] = {name: [] for name in args.configs}
    # CPU seconds of all processes of a run (start-up, generations, report): unlike wall time
    # hardly affected by other jobs on the machine, so it tells overhead from load
    cpus: dict[str, list[float]] = {name: [] for name in args.configs}
    round_medians: dict[str, list[float]] = {name: [] for name in args.configs}
    with tempfile.TemporaryDirectory(prefix="tuning_throughput_") as tmp:
        for round_ in range(args.rounds):
            order = args.configs if round_ % 2 == 0 else list(reversed(args.configs))
            for name in order:
                run = run_config(
                    name,
                    bags=bags,
                    generations=args.generations,
                    seed=args.seed,
                    env=env,
                    workdir=Path(tmp),
                    timeout=args.timeout,
                )
                walls[name].extend(float(row["wall_time"]) for row in run["rows"])
                round_medians[name].append(statistics.median(float(row["wall_time"]) for row in run["rows"]))
                history = [tuple(row[k] for k in _HISTORY_KEYS) for row in run["rows"]]
                histories.setdefault(name, history)
                if histories[name] != history:
                    histories[name] = []  # not reproducible within one configuration: flagged below
                codes[name].extend(run["exit_codes"])
                cpus[name].append(run["cpu_s"])
                print(
                    f"round {round_ + 1}: {name:<12} median "
                    f"{statistics.median(walls[name][-args.generations :]):.3f} s/generation, "
                    f"{run['cpu_s']:.1f} CPU-s, load {os.getloadavg()[0]:.2f}",
                    flush=True,
                )
    reference = histories[args.configs[0]]
    identical = all(h == reference and h for h in histories.values())
    medians = {name: statistics.median(values) for name, values in walls.items()}
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(
        f"\n{bags}: {args.generations} generations × {args.rounds} round(s), seed {args.seed}; "
        f"{os.cpu_count()} CPUs, load {load:.2f}"
    )
    base = [b for b in ("inprocess_1", "inprocess_2") if b in medians]
    header = f"{'configuration':<14} {'s / generation':>15} " + " ".join(f"{'× ' + b:>15}" for b in base)
    print(header + f" {'CPU-s / run':>12}")
    for name in args.configs:
        ratios = " ".join(f"{medians[b] / medians[name]:15.2f}" for b in base)
        print(f"{name:<14} {medians[name]:15.3f} {ratios} {statistics.median(cpus[name]):12.1f}")
    print(f"identical histories in every configuration: {'yes' if identical else 'NO'}")
    targets = []
    for config, baseline, want in TARGETS:
        if config in medians and baseline in medians:
            got = medians[baseline] / medians[config]
            paired = [b / c for b, c in zip(round_medians[baseline], round_medians[config])]
            targets.append(
                {
                    "config": config,
                    "baseline": baseline,
                    "ratio": got,
                    "target": want,
                    "met": got >= want,
                    "per_round": paired,
                    "median_per_round": statistics.median(paired),
                }
            )
            print(
                f"target {config} ≥ {want} × {baseline}: {got:.2f} {'met' if got >= want else 'NOT met'}; "
                f"per round {' '.join(f'{r:.2f}' for r in paired)} (median {statistics.median(paired):.2f})"
            )
    if args.json:
        payload = {
            "benchmark": "tuning_throughput",
            "bags": str(bags),
            "generations": args.generations,
            "rounds": args.rounds,
            "seed": args.seed,
            "cpus": os.cpu_count(),
            "load_average_1min": load,
            "python": platform.python_version(),
            "median_s_per_generation": medians,
            "wall_times": walls,
            "cpu_s_per_run": cpus,
            "round_medians": round_medians,
            "identical_histories": identical,
            "targets": targets,
            "exit_codes": codes,
        }
        args.json.write_text(json.dumps(payload, indent=2))
    clean = all(code == 0 for values in codes.values() for code in values)
    return 0 if identical and clean else 1


if __name__ == "__main__":
    sys.exit(main())
