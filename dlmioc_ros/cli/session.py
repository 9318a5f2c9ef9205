"""dlmioc_session: the main job — planner nodes + a tuner replaying bags, then one live plan request.

    dlmioc_session [--bags DIR] [--planners 2] [--generations 25] [--output DIR] [--domain-id N]

1. Starts ``--planners`` planner nodes and a tuner node (the real entry points, as processes) in an
   isolated ROS domain on this machine (``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``).
2. The tuner replays the demonstrations in ``--bags`` (default: the bundled ``bags/sample``), holds
   some out, runs the CMA-ES generations on the planners and prints progress per generation,
   then the learned θ, the held-out table and where the learning curve went; it publishes θ.
3. This process then asks a planner for one live plan (a ``joint_states`` start and a
   ``goal_pose``) and prints the answer, which the planner computed with the learned θ.
Everything is stopped at the end; the exit code is 0 only if every step worked.
"""

from __future__ import annotations

import argparse
import math
import os
import signal
import subprocess
import sys
import threading
import time
from datetime import datetime
from pathlib import Path
from typing import Sequence

import numpy as np
import yaml

from dlmioc_ros.processes import isolated_environment, node_command, stop_node_processes
from dlmioc_ros.training import default_bag_path


def session_environment(domain_id: int) -> dict[str, str]:
    """This machine only, our own domain: nothing else sees the session, and it sees nothing else."""
    env = isolated_environment(domain_id)
    env.setdefault("RCUTILS_COLORIZED_OUTPUT", "0")
    env["PYTHONUNBUFFERED"] = "1"
    return env


def _pump(proc: subprocess.Popen, prefix: str, lines: list[str], show: bool) -> threading.Thread:
    """Copy a child's output to ours, prefixed, and keep it for the summary."""

    def run() -> None:
        assert proc.stdout is not None
        for raw in proc.stdout:
            line = raw.rstrip("\n")
            lines.append(line)
            if show:
                print(f"[{prefix}] {line}", flush=True)

    thread = threading.Thread(target=run, daemon=True)
    thread.start()
    return thread


def live_plan_request(env: dict[str, str], *, timeout: float) -> dict[str, object]:
    """Publish a start joint state and a goal pose; wait for the planner's trajectory and θ."""
    os.environ.update(env)  # rclpy reads the domain from the environment at init
    os.environ.pop("ROS_LOCALHOST_ONLY", None)
    import rclpy
    from geometry_msgs.msg import PoseStamped
    from nav_msgs.msg import Path as PathMsg
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray
    from trajectory_msgs.msg import JointTrajectory

    from dlmioc_ros.nodes.common import LATCHED_QOS, RELIABLE_QOS
    from dlmioc_ros.robot import default_lwr_model
    from msg_adapters import joint_trajectory_arrays, path_points, positions_to_joint_state, rclpy_types

    model = default_lwr_model()
    types = rclpy_types()
    rclpy.init()
    node = rclpy.create_node("dlmioc_session_client")
    got: dict[str, object] = {}
    try:
        node.create_subscription(JointTrajectory, "planned_trajectory", lambda m: got.setdefault("trajectory", m), RELIABLE_QOS)
        node.create_subscription(PathMsg, "planned_path", lambda m: got.setdefault("path", m), RELIABLE_QOS)
        node.create_subscription(Float64MultiArray, "theta", lambda m: got.__setitem__("theta", m), LATCHED_QOS)
        joint_pub = node.create_publisher(JointState, "joint_states", RELIABLE_QOS)
        goal_pub = node.create_publisher(PoseStamped, "goal_pose", RELIABLE_QOS)
        q_start = np.array(model.default_posture)
        goal = np.array([0.45, 0.40, 0.40])
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline and (goal_pub.get_subscription_count() == 0 or joint_pub.get_subscription_count() == 0):
            rclpy.spin_once(node, timeout_sec=0.1)
        sent = False
        while time.monotonic() < deadline and "trajectory" not in got:
            joint_pub.publish(positions_to_joint_state(q_start, model.joint_names, types, stamp=node.get_clock().now().nanoseconds * 1e-9))
            rclpy.spin_once(node, timeout_sec=0.1)
            if not sent:
                time.sleep(0.3)  # let the joint state arrive before the goal that uses it
                msg = PoseStamped()
                msg.header.frame_id = "world"
                msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = (float(v) for v in goal)
                msg.pose.orientation.w = 1.0
                goal_pub.publish(msg)
                sent = True
            for _ in range(5):
                rclpy.spin_once(node, timeout_sec=0.1)
        if "trajectory" in got:
            times, positions = joint_trajectory_arrays(got["trajectory"], model.joint_names)
            end = model.end_effector_positions(positions[-1:])[0]
            got["summary"] = {
                "points": len(times),
                "duration_s": float(times[-1]),
                "goal_error_mm": float(1e3 * np.linalg.norm(end - goal)),
                "path_points": int(len(path_points(got["path"]))) if "path" in got else 0,
            }
        return got
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


def main(args: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="dlmioc_session", description=__doc__.split("\n\n")[0])
    parser.add_argument("--bags", type=Path, default=None, help="bag directory or folder of bags (default: bundled sample)")
    parser.add_argument("--planners", type=int, default=2, help="planner node processes")
    parser.add_argument("--generations", type=int, default=25)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--output", type=Path, default=None, help="results folder (default: results/session-<time>)")
    parser.add_argument("--domain-id", type=int, default=None, help="ROS_DOMAIN_ID (default: random in 120..219)")
    parser.add_argument("--timeout", type=float, default=600.0, help="s the tuner may take")
    parser.add_argument("--quiet-planners", action="store_true", help="do not echo the planners' logs")
    opts = parser.parse_args(args)
    bags = opts.bags or default_bag_path()
    output = opts.output or Path("results") / f"session-{datetime.now():%Y%m%d-%H%M%S}"
    output = output.resolve()
    domain = opts.domain_id if opts.domain_id is not None else 120 + int.from_bytes(os.urandom(2), "little") % 100
    env = session_environment(domain)
    python = sys.executable
    print(f"dlmioc_session: ROS_DOMAIN_ID={domain} (localhost only), bags {bags}, results {output}", flush=True)
    started = time.monotonic()
    procs: list[tuple[str, subprocess.Popen]] = []
    logs: dict[str, list[str]] = {}
    try:
        for i in range(1, opts.planners + 1):
            name = f"planner_{i}"
            # one live answer, not one per planner
            cmd = node_command("planner", {"planner_id": name, "live_requests": i == 1}, node_name=name, python=python)
            proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
            procs.append((name, proc))
            logs[name] = []
            _pump(proc, name, logs[name], not opts.quiet_planners)
        tuner_cmd = node_command("tuner", {
            "bags": [str(Path(bags).resolve())],
            "output_dir": str(output),
            "max_generations": opts.generations,
            "seed": opts.seed,
            "exit_when_done": False,  # keep θ latched for the live request
            "planner_wait": 20.0,
        }, python=python)
        tuner = subprocess.Popen(tuner_cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        procs.append(("tuner", tuner))
        logs["tuner"] = []
        _pump(tuner, "tuner", logs["tuner"], True)
        deadline = time.monotonic() + opts.timeout
        while not any(line.endswith("tuning finished") for line in logs["tuner"][-5:]):
            if tuner.poll() is not None:
                print(f"dlmioc_session: the tuner exited with {tuner.returncode} before finishing", file=sys.stderr)
                return 1
            if time.monotonic() > deadline:
                print(f"dlmioc_session: the tuner did not finish within {opts.timeout} s", file=sys.stderr)
                return 1
            time.sleep(0.2)
        print("\n--- live plan request with the learned θ ---", flush=True)
        answer = live_plan_request(env, timeout=30.0)
        if "summary" not in answer:
            print("dlmioc_session: no planned_trajectory came back from the planners", file=sys.stderr)
            return 1
        summary = answer["summary"]
        theta_label = answer["theta"].layout.dim[0].label if "theta" in answer else "(none)"
        theta_values = list(answer["theta"].data) if "theta" in answer else []
        print(f"planned_trajectory: {summary['points']} points over {summary['duration_s']:.2f} s, "
              f"end-effector goal error {summary['goal_error_mm']:.2f} mm; planned_path with {summary['path_points']} poses")
        print("θ in use by the planners: " + ", ".join(f"{n}={v:.3f}" for n, v in zip(theta_label.split(","), theta_values)))
        learned = yaml.safe_load((output / "result.yaml").read_text()).get("theta") or {}
        same = bool(learned) and all(abs(learned.get(n, math.inf) - v) < 1e-9 for n, v in zip(theta_label.split(","), theta_values))
        print("that θ is the learned one in result.yaml" if same else "WARNING: the planners' θ differs from result.yaml")
        if not same:
            return 1
        for name in ("result.yaml", "cross_validation.md", "learning_curve.png", "cross_validation.png"):
            if (output / name).exists():
                print(f"{name}: {output / name}")
        print(f"dlmioc_session: done in {time.monotonic() - started:.0f} s")
        return 0
    finally:
        stop_node_processes([proc for _, proc in reversed(procs)], sig=signal.SIGINT)


if __name__ == "__main__":
    sys.exit(main())
