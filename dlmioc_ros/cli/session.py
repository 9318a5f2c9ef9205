"""dlmioc_session: the main job — planner nodes + a tuner replaying bags, then one live plan request.

    dlmioc_session [--bags DIR] [--robot robot.yaml] [--planners 2] [--generations 25] [--output DIR]
                   [--domain-id N] [--dry-run]

1. Starts ``--planners`` planner nodes and a tuner node (the real entry points, as processes) in an
   isolated ROS domain on this machine (``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``).
2. The tuner replays the demonstrations in ``--bags`` (default: the bundled ``bags/sample``), holds
   some out, runs the CMA-ES generations on the planners and prints progress per generation,
   then the learned θ, the held-out table and where the learning curve went; it publishes θ.
3. This process then asks a planner for one live plan (a ``joint_states`` start and a
   ``goal_pose``) and prints the answer, which the planner computed with the learned θ (and keeps
   it in ``live_plan.yaml``: joints, start, end, goal error, θ id).
Everything is stopped at the end; the exit code is 0 only if every step worked.  ``--dry-run``
resolves the bags and the robot file, prints them and starts nothing (an installed package's check).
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

from dlmioc_ros.cli.robot_file import robot_spec
from dlmioc_ros.errors import DlmiocError
from dlmioc_ros.processes import DISCOVERY_RANGES, isolated_environment, node_command, stop_node_processes
from dlmioc_ros.planning import theta_id
from dlmioc_ros.training import default_bag_path


def session_environment(
    domain_id: int, *, discovery_range: str = "LOCALHOST", static_peers: Sequence[str] = ()
) -> dict[str, str]:
    """Our own domain, this machine only by default: nothing else sees the session, and it sees
    nothing else (``discovery_range="SUBNET"`` / ``static_peers`` admit planners on other hosts)."""
    env = isolated_environment(domain_id, discovery_range=discovery_range, static_peers=static_peers)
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


class SessionClient:
    """This process's ROS node: watches ``tuner/status`` and asks for the live plan."""

    def __init__(self, env: dict[str, str]) -> None:
        os.environ.update(env)  # rclpy reads the domain from the environment at init
        for name in ("ROS_LOCALHOST_ONLY", "ROS_STATIC_PEERS"):
            if name not in env:
                os.environ.pop(name, None)
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray

        from dlmioc_ros.nodes.common import LATCHED_QOS

        self._rclpy = rclpy
        rclpy.init()
        self.node = rclpy.create_node("dlmioc_session_client")
        self.status: dict[str, str] = {}
        self.node.create_subscription(DiagnosticArray, "tuner/status", self._on_status, LATCHED_QOS)

    def _on_status(self, msg: object) -> None:
        from msg_adapters import AdapterError, diagnostic_status

        try:
            self.status = diagnostic_status(msg, "tuner").values
        except AdapterError:
            pass

    def wait_for_tuner(self, tuner: subprocess.Popen, *, timeout: float) -> str:
        """Spin until ``tuner/status`` says ``finished`` (or ``failed``); '' if the tuner exited
        first, 'timeout' if it took longer than ``timeout`` s."""
        deadline = time.monotonic() + timeout
        while self.status.get("state") not in ("finished", "failed"):
            if tuner.poll() is not None:
                return ""
            if time.monotonic() > deadline:
                return "timeout"
            self._rclpy.spin_once(self.node, timeout_sec=0.2)
        return self.status["state"]

    def live_plan_request(self, *, timeout: float, robot: Path | None = None) -> dict[str, object]:
        """Publish a start joint state and a goal pose; wait for the planner's trajectory and θ."""
        rclpy, node = self._rclpy, self.node
        from diagnostic_msgs.msg import DiagnosticArray
        from geometry_msgs.msg import PoseStamped
        from nav_msgs.msg import Path as PathMsg
        from sensor_msgs.msg import JointState
        from std_msgs.msg import Float64MultiArray
        from trajectory_msgs.msg import JointTrajectory

        from dlmioc_ros.cli.robot_file import robot_spec
        from dlmioc_ros.nodes.common import LATCHED_QOS, RELIABLE_QOS
        from msg_adapters import joint_trajectory_arrays, path_points, positions_to_joint_state, rclpy_types

        model = robot_spec(robot)[0].build_model()
        types = rclpy_types()
        got: dict[str, object] = {}
        node.create_subscription(
            JointTrajectory, "planned_trajectory", lambda m: got.setdefault("trajectory", m), RELIABLE_QOS
        )
        node.create_subscription(PathMsg, "planned_path", lambda m: got.setdefault("path", m), RELIABLE_QOS)
        node.create_subscription(
            Float64MultiArray, "theta", lambda m: got.__setitem__("theta", m), LATCHED_QOS
        )
        ids: dict[str, str] = {}  # planner → id of the θ it plans with (its heartbeat)

        def on_heartbeat(msg: DiagnosticArray) -> None:
            for status in msg.status:
                ids.update({status.name: kv.value for kv in status.values if kv.key == "theta_id"})

        node.create_subscription(DiagnosticArray, "planner_heartbeat", on_heartbeat, RELIABLE_QOS)
        joint_pub = node.create_publisher(JointState, "joint_states", RELIABLE_QOS)
        goal_pub = node.create_publisher(PoseStamped, "goal_pose", RELIABLE_QOS)
        q_start = np.array(model.default_posture)
        goal = np.array([0.45, 0.40, 0.40])
        deadline = time.monotonic() + timeout

        def theta_in_use() -> bool:  # every planner heard from plans with the latched θ
            # θ is the first dimension's values (a duration model may follow it)
            msg = got.get("theta")
            learned = theta_id(np.asarray(msg.data[: msg.layout.dim[0].size], dtype=float)) if msg else None
            return bool(ids) and all(v == learned for v in ids.values())

        while time.monotonic() < deadline and (
            goal_pub.get_subscription_count() == 0
            or joint_pub.get_subscription_count() == 0
            or not theta_in_use()
        ):
            rclpy.spin_once(node, timeout_sec=0.1)
        sent = False
        while time.monotonic() < deadline and "trajectory" not in got:
            joint_pub.publish(
                positions_to_joint_state(
                    q_start, model.joint_names, types, stamp=node.get_clock().now().nanoseconds * 1e-9
                )
            )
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
                "goal": goal.tolist(),
                "goal_error_mm": float(1e3 * np.linalg.norm(end - goal)),
                "path_points": int(len(path_points(got["path"]))) if "path" in got else 0,
                "theta_id": str(got["trajectory"].header.frame_id).removeprefix("theta/"),
                "joint_names": [str(n) for n in got["trajectory"].joint_names],
                "start": positions[0].tolist(),
                "end": positions[-1].tolist(),
            }
        return got

    def close(self) -> None:
        self.node.destroy_node()
        self._rclpy.try_shutdown()


def main(args: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="dlmioc_session", description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--bags", type=Path, default=None, help="bag directory or folder of bags (default: bundled sample)"
    )
    parser.add_argument(
        "--robot",
        type=Path,
        default=None,
        help="robot file every node reads (--params-file; README 'Your robot'); default: the bundled LWR",
    )
    parser.add_argument("--planners", type=int, default=2, help="planner node processes")
    parser.add_argument("--generations", type=int, default=25)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument(
        "--output", type=Path, default=None, help="results folder (default: results/session-<time>)"
    )
    parser.add_argument(
        "--domain-id", type=int, default=None, help="ROS_DOMAIN_ID (default: random in 120..219)"
    )
    parser.add_argument("--timeout", type=float, default=600.0, help="s the tuner may take")
    parser.add_argument("--quiet-planners", action="store_true", help="do not echo the planners' logs")
    parser.add_argument(
        "--discovery-range",
        default="LOCALHOST",
        choices=DISCOVERY_RANGES,
        help="ROS_AUTOMATIC_DISCOVERY_RANGE (SUBNET: planners on other machines may join)",
    )
    parser.add_argument(
        "--static-peers", nargs="*", default=(), help="ROS_STATIC_PEERS: hosts of remote planners"
    )
    parser.add_argument(
        "--dry-run", action="store_true", help="resolve and print the bags and the robot file; start nothing"
    )
    opts = parser.parse_args(args)
    try:
        bags = (opts.bags or default_bag_path()).resolve()
        robot = opts.robot.resolve() if opts.robot else None
        if robot is not None:
            robot_spec(robot)  # a bad robot file fails here, not in every node
    except DlmiocError as err:
        print(f"dlmioc_session: {err}", file=sys.stderr)
        return 2
    if not bags.exists():
        print(f"dlmioc_session: no bags at {bags}", file=sys.stderr)
        return 2
    output = opts.output or Path("results") / f"session-{datetime.now():%Y%m%d-%H%M%S}"
    output = output.resolve()
    if opts.dry_run:
        print(f"dlmioc_session: bags {bags}, robot {robot or 'bundled LWR'}, results {output}")
        return 0
    domain = (
        opts.domain_id if opts.domain_id is not None else 120 + int.from_bytes(os.urandom(2), "little") % 100
    )
    env = session_environment(domain, discovery_range=opts.discovery_range, static_peers=opts.static_peers)
    python = sys.executable
    where = (
        "localhost only"
        if opts.discovery_range == "LOCALHOST" and not opts.static_peers
        else f"discovery {opts.discovery_range}"
    )
    print(f"dlmioc_session: ROS_DOMAIN_ID={domain} ({where}), bags {bags}, results {output}", flush=True)
    started = time.monotonic()
    procs: list[tuple[str, subprocess.Popen]] = []
    logs: dict[str, list[str]] = {}
    client = SessionClient(env)
    try:
        for i in range(1, opts.planners + 1):
            name = f"planner_{i}"
            # one live answer, not one per planner
            cmd = node_command(
                "planner",
                {"planner_id": name, "live_requests": i == 1},
                node_name=name,
                python=python,
                params_file=robot,
            )
            proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
            procs.append((name, proc))
            logs[name] = []
            _pump(proc, name, logs[name], not opts.quiet_planners)
        tuner_cmd = node_command(
            "tuner",
            {
                "bags": [str(bags)],
                "output_dir": str(output),
                "max_generations": opts.generations,
                "seed": opts.seed,
                "exit_when_done": False,  # keep θ latched for the live request
                "planner_wait": 20.0,
            },
            python=python,
            params_file=robot,
        )
        tuner = subprocess.Popen(
            tuner_cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True
        )
        procs.append(("tuner", tuner))
        logs["tuner"] = []
        _pump(tuner, "tuner", logs["tuner"], True)
        state = client.wait_for_tuner(tuner, timeout=opts.timeout)
        if state != "finished":
            why = {
                "": f"exited with {tuner.returncode} before finishing",
                "timeout": f"did not finish within {opts.timeout} s",
                "failed": "reports state failed (see its log)",
            }[state]
            print(f"dlmioc_session: the tuner {why}", file=sys.stderr)
            return 1
        print("\n--- live plan request with the learned θ ---", flush=True)
        answer = client.live_plan_request(timeout=30.0, robot=robot)
        if "summary" not in answer:
            print("dlmioc_session: no planned_trajectory came back from the planners", file=sys.stderr)
            return 1
        summary = answer["summary"]
        theta_label = answer["theta"].layout.dim[0].label if "theta" in answer else "(none)"
        # θ is the first dimension's values; the learned duration model follows them
        theta_values = (
            list(answer["theta"].data)[: answer["theta"].layout.dim[0].size] if "theta" in answer else []
        )
        print(
            f"planned_trajectory: {summary['points']} points over {summary['duration_s']:.2f} s, "
            f"end-effector goal error {summary['goal_error_mm']:.2f} mm; "
            f"planned_path with {summary['path_points']} poses; joints {','.join(summary['joint_names'])}"
        )
        (output / "live_plan.yaml").write_text(yaml.safe_dump(summary, sort_keys=False))
        print(
            "θ in use by the planners: "
            + ", ".join(f"{n}={v:.3f}" for n, v in zip(theta_label.split(","), theta_values))
        )
        result = yaml.safe_load((output / "result.yaml").read_text()) or {}
        timing = result.get("timing") or {}
        if timing.get("model") == "learned":
            print(
                f"timed by the learned duration model: {timing['intercept']:.3f} s + "
                f"{timing['slope']:.3f} s/m × end-effector distance (from {timing['demos']} demos)"
            )
        learned = result.get("theta") or {}
        same = bool(learned) and all(
            abs(learned.get(n, math.inf) - v) < 1e-9 for n, v in zip(theta_label.split(","), theta_values)
        )
        same = same and summary["theta_id"] == theta_id(np.asarray(theta_values, dtype=float))
        print(
            f"that θ (id {summary['theta_id']}, stamped on the plan) is the learned one in result.yaml"
            if same
            else "WARNING: the planners' θ differs from result.yaml"
        )
        if not same:
            return 1
        for name in (
            "result.yaml",
            "live_plan.yaml",
            "cross_validation.md",
            "learning_curve.png",
            "cross_validation.png",
        ):
            if (output / name).exists():
                print(f"{name}: {output / name}")
        print(f"dlmioc_session: done in {time.monotonic() - started:.0f} s")
        return 0
    finally:
        client.close()
        stop_node_processes([proc for _, proc in reversed(procs)], sig=signal.SIGINT)


if __name__ == "__main__":
    sys.exit(main())
