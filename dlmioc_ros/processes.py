"""Start and stop dlmioc_ros node processes from Python: the session runner, benchmarks, tests.

ROS-free (no ``rclpy`` import): it builds ``python -m dlmioc_ros.nodes.<module> --ros-args …``
command lines, confines a child to one DDS domain on this host, and stops a child the way
``dlmioc_ros.nodes.common.run_node`` expects (a signal, then its stack dump, then SIGKILL).
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from collections.abc import Mapping, Sequence

__all__ = [
    "DISCOVERY_RANGES",
    "DISCOVERY_WIDENING_VARIABLES",
    "isolated_environment",
    "node_command",
    "ros_arg_value",
    "stop_node_process",
    "stop_node_processes",
]

# Variables that would widen discovery beyond this host or override the range set below.
DISCOVERY_WIDENING_VARIABLES = ("ROS_LOCALHOST_ONLY", "ROS_STATIC_PEERS", "ROS_DISCOVERY_SERVER")


def ros_arg_value(value: object) -> str:
    """``value`` as the right-hand side of ``-p name:=value`` (YAML as rcl parses it).

    Booleans become ``true``/``false``, floats keep a decimal point (``2.0``, not ``2``, so a
    double parameter is not read as an integer), lists become ``[a,b]`` with strings quoted.
    """
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, (list, tuple)):
        return "[" + ",".join(f"'{v}'" if isinstance(v, str) else ros_arg_value(v) for v in value) + "]"
    return str(value)


def node_command(
    module: str,
    params: Mapping[str, object] | None = None,
    *,
    node_name: str | None = None,
    python: str = sys.executable,
    params_file: str | os.PathLike[str] | None = None,
) -> list[str]:
    """The command line of node ``module`` (``planner``, ``tuner``, ``demo_recorder``) with parameters
    (``params_file``: a ROS params file such as a robot file, read first; ``params`` win over it)."""
    cmd = [python, "-m", f"dlmioc_ros.nodes.{module}", "--ros-args"]
    if node_name:
        cmd += ["-r", f"__node:={node_name}"]
    if params_file is not None:
        cmd += ["--params-file", os.fspath(params_file)]
    for name, value in (params or {}).items():
        cmd += ["-p", f"{name}:={ros_arg_value(value)}"]
    return cmd


DISCOVERY_RANGES = ("LOCALHOST", "SUBNET", "SYSTEM_DEFAULT", "OFF")


def isolated_environment(
    domain_id: int,
    base: Mapping[str, str] | None = None,
    *,
    discovery_range: str = "LOCALHOST",
    static_peers: Sequence[str] = (),
) -> dict[str, str]:
    """A copy of ``base`` (default ``os.environ``) that confines ROS to ``domain_id`` on this host.

    Sets ``ROS_DOMAIN_ID`` and ``ROS_AUTOMATIC_DISCOVERY_RANGE`` (``LOCALHOST`` by default;
    ``SUBNET`` reaches planners on other machines) and removes :data:`DISCOVERY_WIDENING_VARIABLES`
    (``ROS_LOCALHOST_ONLY`` is deprecated in Jazzy and conflicts with the range); ``static_peers``
    (hosts or addresses) become ``ROS_STATIC_PEERS``.  Raises ``ValueError`` for a domain id
    outside 0..232 or an unknown range.
    """
    if not 0 <= domain_id <= 232:
        raise ValueError(f"domain_id must be in 0..232, got {domain_id}")
    if discovery_range not in DISCOVERY_RANGES:
        raise ValueError(f"discovery_range must be one of {DISCOVERY_RANGES}, got {discovery_range!r}")
    env = dict(os.environ if base is None else base)
    for name in DISCOVERY_WIDENING_VARIABLES:
        env.pop(name, None)
    env["ROS_DOMAIN_ID"] = str(domain_id)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = discovery_range
    if static_peers:
        env["ROS_STATIC_PEERS"] = ";".join(static_peers)
    return env


def stop_node_processes(
    procs: Sequence[subprocess.Popen], *, sig: int = signal.SIGTERM, timeout: float = 10.0
) -> list[int]:
    """Stop node processes and return their exit codes (0 = clean stop; -9 = had to be killed).

    Sends ``sig`` to all first, so the stops overlap, and waits up to ``timeout`` s in all.  A
    node still alive then gets SIGUSR1 (``run_node`` prints every thread's stack to its stderr,
    so the log says where it hung) and SIGKILL a second later.  The signal is sent once: a
    second one would make ``run_node`` skip its clean teardown.
    """
    for proc in procs:
        if proc.poll() is None:
            proc.send_signal(sig)
    deadline = time.monotonic() + timeout
    codes = []
    for proc in procs:
        try:
            proc.wait(timeout=max(0.0, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            proc.send_signal(signal.SIGUSR1)
            time.sleep(1.0)
            proc.kill()
            proc.wait(timeout=10.0)
        codes.append(int(proc.returncode))
    return codes


def stop_node_process(proc: subprocess.Popen, *, sig: int = signal.SIGTERM, timeout: float = 10.0) -> int:
    """:func:`stop_node_processes` for one process."""
    return stop_node_processes([proc], sig=sig, timeout=timeout)[0]
