"""Which joints a plan moves, and where every other joint is held (ROS-free).

A robot description usually has more joints than the arm the planner moves: gripper fingers, a
second finger that mimics the first, a head, a torso.  The planned joints are by default the
movable joints on the chain from the model's root to the end-effector frame (``chain_joints``);
``planned`` overrides them.  Every other joint is held fixed — at its value in the latest joint
state where there is one, else at a configured value, else at mid-range of its limits — and the
model is reduced to the planned joints with Pinocchio's ``buildReducedModel`` (``reduced_model``).
A mimic joint (URDF ``<mimic joint=... multiplier=... offset=...>``) is held at
``multiplier × leader + offset`` of its leader's held value; it can be neither planned nor follow a
planned joint (a reduced model cannot couple them).
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from typing import Mapping, Sequence

import numpy as np
import pinocchio as pin

from dlmioc_ros.robot.model import RobotModelError

__all__ = [
    "JointPlan",
    "MimicJoint",
    "chain_joints",
    "mimic_joints",
    "movable_joints",
    "plan_joints",
    "reduced_model",
]


@dataclass(frozen=True)
class MimicJoint:
    """A URDF mimic joint: ``q[name] = multiplier × q[leader] + offset``."""

    name: str
    leader: str
    multiplier: float = 1.0
    offset: float = 0.0

    def __post_init__(self) -> None:
        if not self.name or not self.leader:
            raise RobotModelError("MimicJoint.name and MimicJoint.leader must be joint names")
        if not (math.isfinite(self.multiplier) and math.isfinite(self.offset)):
            raise RobotModelError(f"MimicJoint {self.name!r}: multiplier and offset must be finite")

    def value(self, leader_value: float) -> float:
        return self.multiplier * leader_value + self.offset


@dataclass(frozen=True)
class JointPlan:
    """The planned joints (model order) and the held ones with their positions.

    Attributes:
        planned: names of the joints a plan moves, in the model's order.
        held: ``(name, position)`` of every other movable joint, in the model's order.
    """

    planned: tuple[str, ...]
    held: tuple[tuple[str, float], ...]

    def __post_init__(self) -> None:
        if not self.planned:
            raise RobotModelError("JointPlan.planned must name at least one joint")
        overlap = sorted(set(self.planned) & {name for name, _ in self.held})
        if overlap:
            raise RobotModelError(f"JointPlan: joints {overlap} are both planned and held")
        bad = [name for name, value in self.held if not math.isfinite(value)]
        if bad:
            raise RobotModelError(f"JointPlan.held: positions of {bad} must be finite")


def mimic_joints(xml: str) -> dict[str, MimicJoint]:
    """The mimic joints of a URDF by name (Pinocchio parses them as independent joints)."""
    try:
        root = ET.fromstring(xml)
    except ET.ParseError as err:
        raise RobotModelError(f"cannot parse robot description: {err}") from err
    out: dict[str, MimicJoint] = {}
    for joint in root.iter("joint"):
        tag = joint.find("mimic")
        if tag is None:
            continue
        name = joint.get("name", "")
        try:
            multiplier = float(tag.get("multiplier", "1"))
            offset = float(tag.get("offset", "0"))
        except ValueError as err:
            raise RobotModelError(f"joint {name!r}: bad <mimic> multiplier or offset: {err}") from err
        out[name] = MimicJoint(name, tag.get("joint", ""), multiplier, offset)
    return out


def movable_joints(model: pin.Model) -> tuple[str, ...]:
    """Names of the model's joints with degrees of freedom, in model order."""
    return tuple(model.names[j] for j in range(1, model.njoints) if model.joints[j].nv > 0)


def chain_joints(model: pin.Model, frame: str) -> tuple[str, ...]:
    """The movable joints on the chain from the root to ``frame``, root first."""
    if not model.existFrame(frame):
        raise RobotModelError(f"unknown frame {frame!r} in robot model {model.name!r}")
    parent = model.frames[model.getFrameId(frame)].parentJoint
    return tuple(model.names[j] for j in model.supports[parent] if j > 0 and model.joints[j].nv > 0)


def _mid_range(model: pin.Model, jid: int) -> float:
    joint = model.joints[jid]
    if joint.nq != 1:
        return 0.0  # continuous joints (cos, sin) and the like: held at their neutral angle
    low, high = float(model.lowerPositionLimit[joint.idx_q]), float(model.upperPositionLimit[joint.idx_q])
    if not (math.isfinite(low) and math.isfinite(high)):
        return 0.0
    return 0.5 * (low + high)


def plan_joints(
    model: pin.Model,
    end_effector: str,
    *,
    planned: Sequence[str] | None = None,
    configured: Mapping[str, float] | None = None,
    latest: Mapping[str, float] | None = None,
    mimics: Mapping[str, MimicJoint] | None = None,
) -> JointPlan:
    """Split the model's movable joints into planned and held ones (see the module docstring).

    Args:
        model: the full model (every joint of the description).
        end_effector: frame whose chain gives the default planned joints.
        planned: planned joint names (any order) instead of the chain; ``None`` = the chain.
        configured: held positions by joint name (used where ``latest`` has none).
        latest: positions from the latest joint state by name (extra names are ignored).
        mimics: the description's mimic joints (``mimic_joints``).
    """
    configured, latest, mimics = dict(configured or {}), dict(latest or {}), dict(mimics or {})
    movable = movable_joints(model)
    names = tuple(planned) if planned is not None else chain_joints(model, end_effector)
    if planned is not None:
        unknown = [n for n in names if n not in movable]
        if unknown:
            raise RobotModelError(
                f"planned_joints {unknown} are not movable joints of {model.name!r}; it has {list(movable)}"
            )
        if len(set(names)) != len(names):
            raise RobotModelError(f"planned_joints repeat a joint: {list(names)}")
        chain_joints(model, end_effector)  # the end effector must exist in any case
    planned_set = set(names)
    for name in names:
        if name in mimics:
            raise RobotModelError(
                f"joint {name!r} mimics {mimics[name].leader!r} and cannot be planned on its own; "
                "plan its leader and leave the mimic joint out"
            )
    for coupled in mimics.values():
        if coupled.leader in planned_set and coupled.name in movable:
            raise RobotModelError(
                f"mimic joint {coupled.name!r} follows planned joint {coupled.leader!r}: a coupled "
                "joint cannot be planned; leave its leader out of planned_joints"
            )
    unknown_held = sorted(set(configured) - set(movable))
    if unknown_held:
        raise RobotModelError(f"held_joints {unknown_held} are not movable joints of {model.name!r}")
    planned_held = sorted(set(configured) & planned_set)
    if planned_held:
        raise RobotModelError(f"held_joints {planned_held} are planned joints; a joint is one or the other")

    def own_value(name: str) -> float:
        if name in latest:
            return float(latest[name])
        if name in configured:
            return float(configured[name])
        return _mid_range(model, model.getJointId(name))

    held: list[tuple[str, float]] = []
    for name in movable:
        if name in planned_set:
            continue
        mimic = mimics.get(name)
        if mimic is not None and mimic.leader in movable and name not in latest and name not in configured:
            value = mimic.value(own_value(mimic.leader))
        else:
            value = own_value(name)
        jid = model.getJointId(name)
        joint = model.joints[jid]
        if joint.nq == 1:
            low, high = model.lowerPositionLimit[joint.idx_q], model.upperPositionLimit[joint.idx_q]
            if np.isfinite(low) and np.isfinite(high) and not (low - 1e-9 <= value <= high + 1e-9):
                raise RobotModelError(
                    f"held joint {name!r} at {value:.6g} is outside its limits [{low:.6g}, {high:.6g}]"
                )
        held.append((name, value))
    order = {name: i for i, name in enumerate(movable)}
    return JointPlan(planned=tuple(sorted(names, key=order.__getitem__)), held=tuple(held))


def reduced_model(model: pin.Model, held: Sequence[tuple[str, float]]) -> pin.Model:
    """``model`` with the ``held`` joints fixed at their positions (``pin.buildReducedModel``)."""
    if not held:
        return model
    q_ref = pin.neutral(model)
    ids = []
    for name, value in held:
        if not model.existJointName(name):
            raise RobotModelError(f"cannot hold unknown joint {name!r}")
        jid = model.getJointId(name)
        joint = model.joints[jid]
        if joint.nq == 1:
            q_ref[joint.idx_q] = float(value)
        elif joint.nq == 2 and joint.nv == 1:  # continuous: (cos, sin)
            q_ref[joint.idx_q : joint.idx_q + 2] = (math.cos(value), math.sin(value))
        ids.append(jid)
    return pin.buildReducedModel(model, ids, q_ref)
