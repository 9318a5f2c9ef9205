"""The README's node tables are the nodes' real interfaces (read off node objects, not copied)."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

pytestmark = pytest.mark.ros

README = Path(__file__).resolve().parents[2] / "README.md"
BEGIN, END = "<!-- node tables begin -->", "<!-- node tables end -->"


def test_readme_node_tables_match_the_nodes(ros_env):
    from dlmioc_ros.nodes.interfaces import all_node_tables

    text = README.read_text()
    assert BEGIN in text and END in text, "README lacks the node-table markers"
    documented = text.split(BEGIN, 1)[1].split(END, 1)[0].strip()
    actual = all_node_tables().strip()
    assert documented == actual, (
        "README node tables are out of date; regenerate with `python -m dlmioc_ros.nodes.interfaces`"
    )
    # Every node has topics and parameters documented.
    for node in ("planner", "tuner", "demo_recorder"):
        assert re.search(rf"#### `{node}`", documented)
