"""Imports run one way: core ← msg_adapters ← nodes / cli (README, "Layout").

The ROS-free core (robot, planning, learning, recording, training, the nodes' rules in
planner_session and live_tuning) never imports the adapter layer,
the nodes, the command-line tools or rclpy; the adapters never import the nodes or the tools.  The
test reads every module's import statements (including function-level and TYPE_CHECKING ones) and
fails on a reverse edge, naming the file and line.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
CORE = [
    "dlmioc_ros/robot",
    "dlmioc_ros/planning",
    "dlmioc_ros/learning",
    "dlmioc_ros/recording",
    "dlmioc_ros/training.py",
    "dlmioc_ros/planner_session.py",
    "dlmioc_ros/live_tuning.py",
    "dlmioc_ros/tuning_session.py",
    "dlmioc_ros/session_memory.py",
    "dlmioc_ros/resources.py",
]
ADAPTERS = ["msg_adapters"]
LAYERS = {
    "core": (CORE, ("msg_adapters", "dlmioc_ros.nodes", "dlmioc_ros.cli", "rclpy")),
    "adapters": (ADAPTERS, ("dlmioc_ros.nodes", "dlmioc_ros.cli", "rclpy")),
}


def modules(paths: list[str]) -> list[Path]:
    found: list[Path] = []
    for entry in paths:
        path = ROOT / entry
        found.extend(sorted(path.rglob("*.py")) if path.is_dir() else [path])
    return found


def imported_names(path: Path) -> list[tuple[int, str]]:
    tree = ast.parse(path.read_text(), filename=str(path))
    names: list[tuple[int, str]] = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.extend((node.lineno, alias.name) for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.append((node.lineno, node.module))
    return names


def reverse_edges(layer: str) -> list[str]:
    paths, forbidden = LAYERS[layer]
    bad = []
    for path in modules(paths):
        for line, name in imported_names(path):
            if any(name == f or name.startswith(f + ".") for f in forbidden):
                bad.append(f"{path.relative_to(ROOT)}:{line} imports {name}")
    return bad


@pytest.mark.parametrize("layer", sorted(LAYERS))
def test_no_layer_imports_a_layer_above_it(layer: str) -> None:
    assert modules(LAYERS[layer][0]), f"no modules found for {layer}"
    assert reverse_edges(layer) == []


def test_the_check_sees_a_reverse_edge(tmp_path: Path) -> None:
    # The walker must see imports inside functions and TYPE_CHECKING blocks too.
    probe = tmp_path / "probe.py"
    probe.write_text(
        "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    import rclpy\n\n"
        "def f():\n    from msg_adapters import x\n"
    )
    assert imported_names(probe) == [(1, "typing"), (3, "rclpy"), (6, "msg_adapters")]
