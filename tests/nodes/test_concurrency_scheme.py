"""One concurrency scheme (README "Threads"): the nodes run in run_node's executor.

The three node modules start no threads, queues or pools (their long work has callback groups of
its own, ``dlmioc_ros.nodes.common``; the two workers outside the executor live in
``learning.plan_service`` and ``nodes.remote_evaluator``), and nothing in the package imports a
private rclpy module.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
NODES = ["planner.py", "tuner.py", "demo_recorder.py"]
OWN_CONCURRENCY = ("threading", "queue", "concurrent", "multiprocessing", "_thread", "asyncio")


def imports(path: Path) -> list[tuple[int, str]]:
    tree = ast.parse(path.read_text(), filename=str(path))
    found: list[tuple[int, str]] = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found.extend((node.lineno, alias.name) for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            found.append((node.lineno, node.module))
            found.extend((node.lineno, f"{node.module}.{alias.name}") for alias in node.names)
    return found


@pytest.mark.parametrize("name", NODES)
def test_a_node_module_brings_no_threads_queues_or_pools(name: str) -> None:
    path = ROOT / "dlmioc_ros" / "nodes" / name
    bad = [
        f"{name}:{line} imports {mod}" for line, mod in imports(path) if mod.split(".")[0] in OWN_CONCURRENCY
    ]
    assert bad == []
    assert "callback_group=" in path.read_text()  # its timers or long work have a group of their own


def test_no_private_rclpy_import() -> None:
    bad = [
        f"{path.relative_to(ROOT)}:{line} imports {mod}"
        for path in sorted((ROOT / "dlmioc_ros").rglob("*.py"))
        for line, mod in imports(path)
        if mod.startswith("rclpy") and any(part.startswith("_") for part in mod.split(".")[1:])
    ]
    assert bad == []
