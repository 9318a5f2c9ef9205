"""dlmioc_ros.processes: node command lines, domain isolation, and the stop sequence (no ROS graph)."""

from __future__ import annotations

import signal
import subprocess
import sys
import time

import pytest

from dlmioc_ros.processes import (
    isolated_environment,
    node_command,
    ros_arg_value,
    stop_node_process,
    stop_node_processes,
)

# A stand-in for a node: prints "ready", then reacts to signals as the script says.
CHILD = """
import signal, sys, time
mode = sys.argv[1]
if mode == "clean":
    signal.signal(signal.SIGTERM, lambda *a: sys.exit(0))
elif mode == "stuck":
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    signal.signal(signal.SIGUSR1, lambda *a: print("stack dump requested", flush=True))
print("ready", flush=True)
while True:
    time.sleep(0.05)
"""


def child(mode: str) -> subprocess.Popen:
    proc = subprocess.Popen([sys.executable, "-c", CHILD, mode], stdout=subprocess.PIPE, text=True)
    assert proc.stdout is not None and proc.stdout.readline() == "ready\n"
    return proc


def test_ros_arg_values_are_what_rcl_parses() -> None:
    assert [ros_arg_value(v) for v in (True, False, 2.0, 1e-3, 3, "planner_1")] == [
        "true",
        "false",
        "2.0",
        "0.001",
        "3",
        "planner_1",
    ]
    assert ros_arg_value(["/bags/a b", "c"]) == "['/bags/a b','c']"
    assert ros_arg_value([0.0, 10.0]) == "[0.0,10.0]"
    assert ros_arg_value([]) == "[]"


def test_node_command_names_the_module_node_and_parameters() -> None:
    cmd = node_command("planner", {"planner_id": "p1", "live_requests": False}, node_name="p1", python="py")
    assert cmd == [
        "py",
        "-m",
        "dlmioc_ros.nodes.planner",
        "--ros-args",
        "-r",
        "__node:=p1",
        "-p",
        "planner_id:=p1",
        "-p",
        "live_requests:=false",
    ]
    assert node_command("tuner", python="py") == ["py", "-m", "dlmioc_ros.nodes.tuner", "--ros-args"]


def test_isolated_environment_confines_discovery_to_this_host() -> None:
    base = {
        "ROS_LOCALHOST_ONLY": "1",
        "ROS_STATIC_PEERS": "10.0.0.2",
        "ROS_DISCOVERY_SERVER": "x",
        "PATH": "/bin",
        "ROS_DOMAIN_ID": "0",
    }
    env = isolated_environment(42, base)
    assert env == {"PATH": "/bin", "ROS_DOMAIN_ID": "42", "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    assert base["ROS_LOCALHOST_ONLY"] == "1"  # a copy
    for bad in (-1, 233):
        with pytest.raises(ValueError, match="domain_id"):
            isolated_environment(bad, base)


def test_a_node_that_stops_on_the_signal_exits_cleanly() -> None:
    proc = child("clean")
    started = time.monotonic()
    assert stop_node_process(proc, timeout=5.0) == 0
    assert time.monotonic() - started < 2.0


def test_a_stuck_node_gets_the_stack_dump_signal_and_then_sigkill() -> None:
    stuck, clean = child("stuck"), child("clean")
    started = time.monotonic()
    assert stop_node_processes([stuck, clean], timeout=1.0) == [-signal.SIGKILL, 0]
    assert 1.0 <= time.monotonic() - started < 4.0  # one shared timeout, one second for the dump
    assert stuck.stdout is not None and stuck.stdout.read() == "stack dump requested\n"
    assert stop_node_process(stuck) == -signal.SIGKILL  # already gone: just its code
