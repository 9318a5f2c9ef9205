"""Markdown tables of every node's parameters, topics and services, read off live node objects.

    python -m dlmioc_ros.nodes.interfaces > /tmp/tables.md   # what the README's tables must say

``tests/nodes/test_readme_tables.py`` builds the nodes in a private context and checks that the README
holds exactly these tables, so they cannot drift from the code.
"""

from __future__ import annotations

import sys
from typing import Callable

import rclpy
import rclpy.parameter
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, ReliabilityPolicy

from dlmioc_ros.nodes.common import EMPTY_DOUBLE_LISTS

__all__ = ["node_tables", "all_node_tables", "NODE_FACTORIES"]


def _node_factories() -> dict[str, Callable[..., Node]]:
    from dlmioc_ros.nodes.demo_recorder import DemoRecorderNode
    from dlmioc_ros.nodes.planner import PlannerNode
    from dlmioc_ros.nodes.tuner import TunerNode

    return {"planner": PlannerNode, "tuner": TunerNode, "demo_recorder": DemoRecorderNode}


NODE_FACTORIES = _node_factories


def _qos(profile: object) -> str:
    reliability = "reliable" if profile.reliability == ReliabilityPolicy.RELIABLE else "best effort"
    durability = "transient local" if profile.durability == DurabilityPolicy.TRANSIENT_LOCAL else "volatile"
    return f"{reliability}, {durability}, depth {profile.depth}"


def _type_name(msg_type: type) -> str:
    module = msg_type.__module__.split(".")[0]
    return f"{module}/{msg_type.__name__}"


def _value(value: object) -> str:
    if isinstance(value, str):
        return f"`'{value}'`" if value else "`''`"
    if isinstance(value, (list, tuple)):
        text = ", ".join(f"{v:g}" if isinstance(v, float) else str(v) for v in value)
        return f"`[{text}]`"
    return f"`{value}`"


def _helper_nodes(node: Node) -> list[Node]:
    """Nodes a node runs part of its interface on: the tuner's remote-evaluator transport
    (``remote_evaluator.TopicTransport.node``, ``<tuner name>_transport``)."""
    transport = getattr(getattr(node, "evaluator", None), "transport", None)
    helper = getattr(transport, "node", None)
    return [helper] if isinstance(helper, Node) else []


def node_tables(name: str, node: Node) -> str:
    """The README block of one node (its helper nodes' topics included): topics, services, parameters."""
    lines = [f"#### `{name}`", "", "| topic | type | QoS | direction |", "|---|---|---|---|"]
    rows = []
    for each in (node, *_helper_nodes(node)):
        for pub in each.publishers:
            if pub.topic_name.endswith(("/rosout", "/parameter_events")):
                continue
            rows.append((pub.topic_name, _type_name(pub.msg_type), _qos(pub.qos_profile), "publishes"))
        for sub in each.subscriptions:
            if sub.topic_name.endswith("/parameter_events"):
                continue
            rows.append((sub.topic_name, _type_name(sub.msg_type), _qos(sub.qos_profile), "subscribes"))
    for topic, kind, qos, direction in sorted(set(rows)):
        lines.append(f"| `{topic}` | {kind} | {qos} | {direction} |")
    services = sorted(
        (srv.srv_name, _type_name(srv.srv_type))
        for srv in node.services
        if not srv.srv_name.split("/")[-1].startswith(("describe_", "get_", "list_", "set_"))
    )
    if services:
        lines += ["", "| service | type |", "|---|---|"]
        lines += [f"| `{srv}` | {kind} |" for srv, kind in services]
    lines += ["", "| parameter | type | default | range | read-only | meaning |", "|---|---|---|---|---|---|"]
    for pname in sorted(node._parameters):
        if pname in ("use_sim_time", "start_type_description_service"):  # rclpy's own
            continue
        param = node._parameters[pname]
        desc = node.describe_parameter(pname)
        if desc.floating_point_range:
            r = desc.floating_point_range[0]
            span = f"[{r.from_value:g}, {r.to_value:g}]"
        elif desc.integer_range:
            r = desc.integer_range[0]
            span = f"[{r.from_value}, {r.to_value}]"
        else:
            span = desc.additional_constraints.replace("|", "\\|")
        kind = param.type_.name.lower().replace("_array", "[]")
        if desc.dynamic_typing and param.value in ([], ()):
            # declared empty: rclpy cannot type an empty list
            kind = "double[]" if pname in EMPTY_DOUBLE_LISTS else "string[]"
        lines.append(
            f"| `{pname}` | {kind} | {_value(param.value)} | {span} | {'yes' if desc.read_only else 'no'} | "
            f"{desc.description} |"
        )
    return "\n".join(lines)


def all_node_tables() -> str:
    """Every node's block, each node built in its own private context with default parameters."""
    blocks = []
    for name, factory in _node_factories().items():
        context = rclpy.context.Context()
        rclpy.init(context=context)
        node = None
        try:
            # The planner's request topic embeds its id: build it with a placeholder id.
            overrides = (
                [rclpy.parameter.Parameter("planner_id", value="planner_id")] if name == "planner" else []
            )
            node = factory(context=context, parameter_overrides=overrides)
            block = node_tables(name, node).replace(
                "/plan_requests/planner_id", "/plan_requests/<planner_id>"
            )
            blocks.append(
                block.replace(
                    "| `planner_id` | string | `'planner_id'` |", "| `planner_id` | string | `''` |"
                )
            )
        finally:
            if node is not None:
                node.destroy_node()
            rclpy.shutdown(context=context)
    return "\n\n".join(blocks) + "\n"


if __name__ == "__main__":
    sys.stdout.write(all_node_tables())
