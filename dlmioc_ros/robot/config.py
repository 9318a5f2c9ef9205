"""One robot configuration for every entry point (ROS-free).

A robot is described once, by the model parameters every node declares (``ROBOT_PARAMETERS``);
the same values come from ``-p name:=value``, a ROS params file (``--ros-args --params-file
robot.yaml``) or, for the command-line tools, ``--robot robot.yaml`` (``load_robot_file`` reads the
file's ``/**: ros__parameters:`` block).  ``RobotConfig.from_values`` validates them, naming the bad
parameter; ``RobotConfig.resolve`` turns them into the arm the planner moves (``ResolvedRobot``):
planned joints (``robot.joints``), held joints, key points and a default posture inside the limits.

Defaults that fit the robot:

* ``urdf_path`` and ``robot_description`` empty: the bundled KUKA LWR 4+.
* ``planned_joints`` empty: the movable joints from the root to ``end_effector``.
* ``key_point_radii`` empty: one default radius per key point — the bundled LWR's for its frames,
  ``DEFAULT_KEY_POINT_RADIUS`` otherwise.  The declared default (the LWR's six radii) counts as
  empty when ``key_points`` are not the LWR's six.
* ``default_posture`` empty: mid-range of every planned joint.  The declared default (the LWR's
  rest posture) applies to the LWR's joints only; another robot gets mid-range for it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np
import pinocchio as pin
import yaml

from dlmioc_ros.resources import ResourceError, resolve_uri
from dlmioc_ros.robot.joints import JointPlan, mimic_joints, plan_joints, reduced_model
from dlmioc_ros.robot.model import (
    LWR_DEFAULT_POSTURE,
    LWR_KEY_POINTS,
    ArmModel,
    KeyPoint,
    RobotModelError,
    bundled_urdf_path,
)

__all__ = [
    "DEFAULT_KEY_POINT_RADIUS",
    "FILE_PARAMETERS",
    "LWR_JOINTS",
    "ROBOT_PARAMETERS",
    "ResolvedRobot",
    "build_arm",
    "RobotConfig",
    "load_robot_file",
]

DEFAULT_KEY_POINT_RADIUS = 0.05
"""m: collision radius of a key point given without one (not a frame of the bundled LWR)."""

LWR_JOINTS: tuple[str, ...] = tuple(f"lwr_a{i}_joint" for i in range(1, 8))
_LWR_RADII = {kp.frame: kp.radius for kp in LWR_KEY_POINTS}
_DEFAULT_FRAMES = tuple(kp.frame for kp in LWR_KEY_POINTS)
_DEFAULT_RADII = tuple(kp.radius for kp in LWR_KEY_POINTS)

ROBOT_PARAMETERS: tuple[str, ...] = (
    "robot_description",
    "urdf_path",
    "end_effector",
    "key_points",
    "key_point_radii",
    "default_posture",
    "planned_joints",
    "held_joints",
    "held_positions",
    "exposed_parameters",
)
"""The parameters that describe a robot (declared by every node, read from a robot file)."""

FILE_PARAMETERS: tuple[str, ...] = ROBOT_PARAMETERS + ("horizon", "duration")
"""What a robot file may set (the robot, plus the planner settings every node shares)."""


def _strings(values: Mapping[str, Any], name: str) -> tuple[str, ...]:
    value = values.get(name)
    if value is None or value == "":
        return ()
    if isinstance(value, str) or not all(isinstance(v, str) and v for v in value):
        raise RobotModelError(f"parameter {name} must be a list of non-empty names, got {value!r}")
    return tuple(value)


def _floats(values: Mapping[str, Any], name: str) -> tuple[float, ...]:
    value = values.get(name)
    if value is None:
        return ()
    try:
        out = tuple(float(v) for v in value if not isinstance(v, (bool, str)))
        if len(out) != len(value):
            raise TypeError
    except TypeError as err:
        raise RobotModelError(f"parameter {name} must be a list of numbers, got {value!r}") from err
    bad = [v for v in out if not math.isfinite(v)]
    if bad:
        raise RobotModelError(f"parameter {name} must be finite, got {list(value)}")
    return out


@dataclass(frozen=True)
class ResolvedRobot:
    """A robot configuration applied to its description: what the planner builds.

    Attributes:
        urdf_xml: the description.
        joints: planned joints (model order) and held joints with their positions.
        key_points, end_effector: as configured, radii filled in.
        default_posture: (n,) q_default of the planned joints, inside their limits.
    """

    urdf_xml: str
    joints: JointPlan
    key_points: tuple[KeyPoint, ...]
    end_effector: str
    default_posture: tuple[float, ...]

    def build_model(self) -> ArmModel:
        return build_arm(
            self.urdf_xml,
            self.joints.held,
            key_points=self.key_points,
            end_effector=self.end_effector,
            default_posture=self.default_posture,
        )


def build_arm(
    xml: str,
    held: Sequence[tuple[str, float]],
    *,
    key_points: Sequence[KeyPoint],
    end_effector: str,
    default_posture: Sequence[float] | None,
) -> ArmModel:
    """The ``ArmModel`` of ``xml`` with the ``held`` joints fixed at their positions."""
    try:
        full = pin.buildModelFromXML(xml)
    except (RuntimeError, ValueError) as err:
        raise RobotModelError(f"cannot parse robot description: {err}") from err
    return ArmModel(
        reduced_model(full, held),
        key_points=key_points,
        end_effector=end_effector,
        default_posture=default_posture,
    )


@dataclass(frozen=True)
class RobotConfig:
    """A robot as the user describes it (parameter meanings in ``nodes.common`` / README "Your robot").

    Attributes:
        urdf_xml: the robot description XML.
        end_effector: end-effector frame (goals, sketches; its chain gives the planned joints).
        key_points: key-point frames with radii.
        default_posture: q_default of the planned joints in model order; ``()`` = mid-range;
            ``None`` = the bundled LWR's rest posture for its joints, mid-range for others.
        planned_joints: planned joint names; ``None`` = the chain root -> end effector.
        held_positions: ``(joint, position)`` for held joints (no joint state yet).
        exposed: θ entry names; ``None`` = the default set for the planned joints.
        source: where the values came from (for messages).
    """

    urdf_xml: str
    end_effector: str = "lwr_palm"
    key_points: tuple[KeyPoint, ...] = LWR_KEY_POINTS
    default_posture: tuple[float, ...] | None = None
    planned_joints: tuple[str, ...] | None = None
    held_positions: tuple[tuple[str, float], ...] = ()
    exposed: tuple[str, ...] | None = None
    source: str = field(default="parameters", compare=False)

    def __post_init__(self) -> None:
        if not self.urdf_xml.strip():
            raise RobotModelError("RobotConfig.urdf_xml (robot_description) is empty")
        if not self.end_effector:
            raise RobotModelError("parameter end_effector must name a frame")
        if not self.key_points:
            raise RobotModelError("parameter key_points must name at least one frame")
        names = [name for name, _ in self.held_positions]
        if len(set(names)) != len(names):
            raise RobotModelError(f"parameter held_joints repeats a joint: {names}")

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_values(cls, values: Mapping[str, Any], *, source: str = "parameters") -> "RobotConfig":
        """From parameter values by name (absent or empty = the default; see the module docstring)."""
        xml = str(values.get("robot_description") or "")
        path = str(values.get("urdf_path") or "")
        if not xml.strip():
            try:
                xml = resolve_uri(path).read_text() if path else bundled_urdf_path().read_text()
            except (OSError, ResourceError) as err:
                raise RobotModelError(f"parameter urdf_path: cannot read {path!r}: {err}") from err
        frames = _strings(values, "key_points") or _DEFAULT_FRAMES
        radii = _floats(values, "key_point_radii")
        if radii == _DEFAULT_RADII and frames != _DEFAULT_FRAMES:
            radii = ()  # the declared default belongs to the default key points: not given
        if not radii:
            radii = tuple(_LWR_RADII.get(f, DEFAULT_KEY_POINT_RADIUS) for f in frames)
        if len(radii) != len(frames):
            raise RobotModelError(
                f"parameter key_point_radii has {len(radii)} entries for {len(frames)} key_points "
                "(give one per key point, or none for the default radius)"
            )
        posture_value = values.get("default_posture", list(LWR_DEFAULT_POSTURE))
        posture: tuple[float, ...] | None = _floats({"default_posture": posture_value}, "default_posture")
        if posture == LWR_DEFAULT_POSTURE:
            posture = None  # the declared default: the LWR's rest posture where it applies
        held_names = _strings(values, "held_joints")
        held_values = _floats(values, "held_positions")
        if len(held_names) != len(held_values):
            raise RobotModelError(
                f"parameter held_positions has {len(held_values)} entries for {len(held_names)} held_joints"
            )
        try:
            key_points = tuple(KeyPoint(f, r) for f, r in zip(frames, radii))
        except RobotModelError as err:
            raise RobotModelError(f"parameter key_point_radii: {err}") from err
        return cls(
            urdf_xml=xml,
            end_effector=str(values.get("end_effector") or "lwr_palm"),
            key_points=key_points,
            default_posture=posture,
            planned_joints=_strings(values, "planned_joints") or None,
            held_positions=tuple(zip(held_names, held_values)),
            exposed=_strings(values, "exposed_parameters") or None,
            source=source,
        )

    @classmethod
    def from_file(cls, path: str | Path) -> "RobotConfig":
        return cls.from_values(load_robot_file(path), source=str(path))

    # ------------------------------------------------------------------ resolution
    def resolve(self, latest: Mapping[str, float] | None = None) -> ResolvedRobot:
        """Planned and held joints, filled-in posture, checked frames and limits.

        ``latest``: joint positions by name from a joint state (held joints take these first).
        Raises ``RobotModelError`` naming the parameter (and joint) that does not fit the robot.
        """
        try:
            full = pin.buildModelFromXML(self.urdf_xml)
        except (RuntimeError, ValueError) as err:
            raise RobotModelError(f"cannot parse robot description: {err}") from err
        try:
            plan = plan_joints(
                full,
                self.end_effector,
                planned=self.planned_joints,
                configured=dict(self.held_positions),
                latest=latest,
                mimics=mimic_joints(self.urdf_xml),
            )
        except RobotModelError as err:
            raise RobotModelError(f"{self.source}: {err}") from err
        model = reduced_model(full, plan.held)
        if model.nq != model.nv:
            raise RobotModelError(
                f"{self.source}: planned joints {list(plan.planned)} include a joint with nq != nv "
                "(continuous or floating); hold it or leave it out of planned_joints"
            )
        lower, upper = np.asarray(model.lowerPositionLimit), np.asarray(model.upperPositionLimit)
        names = tuple(model.names[1:])
        if not (np.all(np.isfinite(lower)) and np.all(np.isfinite(upper))):
            bad = [n for n, lo, hi in zip(names, lower, upper) if not (np.isfinite(lo) and np.isfinite(hi))]
            raise RobotModelError(f"{self.source}: planned joints {bad} have no finite position limits")
        posture = self._posture(names, lower, upper)
        for kp in self.key_points + (KeyPoint(self.end_effector),):
            if not model.existFrame(kp.frame):
                which = "end_effector" if kp.frame == self.end_effector else "key_points"
                raise RobotModelError(
                    f"{self.source}: parameter {which}: unknown frame {kp.frame!r} in robot {model.name!r}"
                )
        return ResolvedRobot(
            urdf_xml=self.urdf_xml,
            joints=plan,
            key_points=self.key_points,
            end_effector=self.end_effector,
            default_posture=posture,
        )

    def _posture(self, names: Sequence[str], lower: np.ndarray, upper: np.ndarray) -> tuple[float, ...]:
        mid = 0.5 * (lower + upper)
        if self.default_posture is None:
            rest = dict(zip(LWR_JOINTS, LWR_DEFAULT_POSTURE))
            return tuple(float(rest.get(n, m)) for n, m in zip(names, mid))
        if not self.default_posture:
            return tuple(float(m) for m in mid)
        if len(self.default_posture) != len(names):
            raise RobotModelError(
                f"{self.source}: parameter default_posture has {len(self.default_posture)} values for the "
                f"{len(names)} planned joints {list(names)} (model order; empty = mid-range)"
            )
        for name, value, lo, hi in zip(names, self.default_posture, lower, upper):
            if not lo <= value <= hi:
                raise RobotModelError(
                    f"{self.source}: parameter default_posture: joint {name!r} = {value:.6g} is outside "
                    f"its limits [{lo:.6g}, {hi:.6g}]"
                )
        return tuple(self.default_posture)


def load_robot_file(path: str | Path) -> dict[str, Any]:
    """The parameters of a ROS params file's ``/**: ros__parameters:`` block (or its only node's).

    Raises ``RobotModelError`` for a missing or malformed file and for parameters a robot file
    cannot set (``FILE_PARAMETERS``), so a typo is not silently ignored.
    """
    path = Path(path)
    try:
        doc = yaml.safe_load(path.read_text())
    except (OSError, yaml.YAMLError) as err:
        raise RobotModelError(f"robot file {path}: {err}") from err
    if not isinstance(doc, dict) or not doc:
        raise RobotModelError(
            f"robot file {path}: expected '/**: ros__parameters: ...', got {type(doc).__name__}"
        )
    blocks = {k: v for k, v in doc.items() if isinstance(v, dict) and "ros__parameters" in v}
    if "/**" in blocks:
        block = blocks["/**"]
    elif len(blocks) == 1:
        block = next(iter(blocks.values()))
    else:
        raise RobotModelError(
            f"robot file {path}: needs one '/**:' (or one node) block with 'ros__parameters:', "
            f"found {sorted(map(str, doc))}"
        )
    values = block["ros__parameters"]
    if not isinstance(values, dict):
        raise RobotModelError(f"robot file {path}: ros__parameters must be a mapping")
    unknown = sorted(set(values) - set(FILE_PARAMETERS))
    if unknown:
        raise RobotModelError(
            f"robot file {path}: unknown parameters {unknown}; a robot file sets {list(FILE_PARAMETERS)}"
        )
    return dict(values)
