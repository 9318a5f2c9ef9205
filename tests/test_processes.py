"""dlmioc_ros.processes: node command lines, domain isolation, and the stop sequence (no ROS graph)."""

from __future__ import annotations

import signal
import subprocess
import sys

import pytest

from dlmioc_ros import processes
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


class FakeClock:
    """``dlmioc_ros.processes``' view of ``time``: it moves only when the code waits."""

    def __init__(self) -> None:
        self.now = 0.0
        self.sleeps: list[float] = []

    def monotonic(self) -> float:
        return self.now

    def sleep(self, seconds: float) -> None:
        self.sleeps.append(seconds)
        self.now += seconds


class FakeProcess:
    """A child that exits on its first signal (``clean``) or only on SIGKILL (``stuck``)."""

    def __init__(self, name: str, mode: str, clock: FakeClock, events: list[tuple[str, str, object]]) -> None:
        self.name, self.mode, self.clock, self.events = name, mode, clock, events
        self.returncode: int | None = None

    def poll(self) -> int | None:
        return self.returncode

    def send_signal(self, sig: int) -> None:
        self.events.append((self.name, "signal", signal.Signals(sig).name))
        if self.mode == "clean" and sig in (signal.SIGTERM, signal.SIGINT):
            self.returncode = 0

    def kill(self) -> None:
        self.events.append((self.name, "signal", "SIGKILL"))
        self.returncode = -signal.SIGKILL

    def wait(self, timeout: float | None = None) -> int:
        self.events.append((self.name, "wait", timeout))
        if self.returncode is None:
            self.clock.now += timeout or 0.0  # waited it out
            raise subprocess.TimeoutExpired("fake", timeout or 0.0)
        return self.returncode


@pytest.fixture
def clock(monkeypatch: pytest.MonkeyPatch) -> FakeClock:
    fake = FakeClock()
    monkeypatch.setattr(processes, "time", fake)
    return fake


def test_the_stop_sequence_signals_all_then_shares_one_timeout(clock: FakeClock) -> None:
    events: list[tuple[str, str, object]] = []
    stuck, clean = FakeProcess("stuck", "stuck", clock, events), FakeProcess("clean", "clean", clock, events)
    assert stop_node_processes([stuck, clean], timeout=1.0) == [-signal.SIGKILL, 0]
    assert events == [
        ("stuck", "signal", "SIGTERM"),  # every process is signalled before any wait: the stops overlap
        ("clean", "signal", "SIGTERM"),
        ("stuck", "wait", 1.0),  # the whole timeout ...
        ("stuck", "signal", "SIGUSR1"),  # ... then the stack dump, a second for it, and SIGKILL
        ("stuck", "signal", "SIGKILL"),
        ("stuck", "wait", 10.0),
        ("clean", "wait", 0.0),  # one shared timeout: nothing left of it for the next process
    ]
    assert clock.sleeps == [1.0]


def test_a_clean_stop_sends_the_signal_once(clock: FakeClock) -> None:
    events: list[tuple[str, str, object]] = []
    proc = FakeProcess("node", "clean", clock, events)
    assert stop_node_process(proc, sig=signal.SIGINT, timeout=5.0) == 0
    # once: a second signal would make run_node skip its clean teardown
    assert events == [("node", "signal", "SIGINT"), ("node", "wait", 5.0)] and clock.sleeps == []


def test_a_node_that_stops_on_the_signal_exits_cleanly() -> None:
    proc = child("clean")
    assert stop_node_process(proc, timeout=5.0) == 0  # exited on SIGTERM: no stack dump, no SIGKILL
    assert proc.stdout is not None and proc.stdout.read() == ""


def test_a_stuck_node_gets_the_stack_dump_signal_and_then_sigkill() -> None:
    stuck, clean = child("stuck"), child("clean")
    assert stop_node_processes([stuck, clean], timeout=1.0) == [-signal.SIGKILL, 0]
    assert stuck.stdout is not None and stuck.stdout.read() == "stack dump requested\n"
    assert stop_node_process(stuck) == -signal.SIGKILL  # already gone: just its code
