"""Demonstrations from rosbag2 bags: bag messages (``msg_adapters.bags``) to learning demos.

Shared by the tuner node and the offline trainer.  Part of the adapter layer: it turns messages
(trajectories, sketches, grasp points, scenes, joint states) into core types.  It is the boundary
of the bag reader's errors: ``load_bag_demos`` catches every ``BagError`` and every demo that
cannot be converted, and returns them as one line each for its caller to log.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Sequence

from dlmioc_ros.errors import DlmiocError
from dlmioc_ros.learning import Demonstration, LearningError
from dlmioc_ros.robot import ArmModel
from msg_adapters.bags import BagDemo, read_demo_bags
from msg_adapters.demos import grasp_demo, joint_trajectory_demo, sketch_demo
from msg_adapters.geometry import SceneContents, marker_array_scene
from msg_adapters.joints import joint_state_positions

__all__ = ["load_bag_demos"]

_NAMES = {"sketch": "sketch", "grasp": "grasp point"}


def _expected(frame_owner: Any, world_frame: str | None) -> str | None:
    """The frame a bag message must be in: ``world_frame`` ('' also passes, as live on topics)."""
    if world_frame is None:
        return None
    header = getattr(frame_owner, "header", None)
    return "" if getattr(header, "frame_id", None) == "" else world_frame


def _scene(item: BagDemo, world_frame: str | None) -> SceneContents:
    """The scene a bag demo was recorded in (the latest ``/scene`` before it; none: empty)."""
    if item.scene is None:
        return SceneContents(obstacles=())
    markers = list(item.scene.markers)
    return marker_array_scene(
        item.scene, expected_frame=_expected(markers[0], world_frame) if markers else None
    )


def _demo(item: BagDemo, key: str, model: ArmModel, world_frame: str | None) -> Demonstration:
    """The learning demo of one bag message; a DlmiocError says why it cannot be one."""
    scene = _scene(item, world_frame)
    if item.kind == "trajectory":
        return joint_trajectory_demo(item.message, model, obstacles=scene.obstacles, label=key)
    # A sketch or grasp point starts at the latest joint state; a grasp point is on the scene's object.
    if item.joint_state is None:
        raise LearningError(f"a {_NAMES[item.kind]} needs a /joint_states message before it for its start")
    if item.kind == "grasp" and scene.grasp_object is None:
        raise LearningError("a grasp point needs a /scene with a grasp object before it")
    q0 = joint_state_positions(item.joint_state, model.joint_names)
    frame = _expected(item.message, world_frame)
    if item.kind == "sketch":
        return sketch_demo(
            item.message, q0, model, obstacles=scene.obstacles, label=key, expected_frame=frame
        )
    assert scene.grasp_object is not None  # checked above
    return grasp_demo(
        item.message,
        q0,
        model,
        grasp_object=scene.grasp_object,
        obstacles=scene.obstacles,
        label=key,
        expected_frame=frame,
    )


def load_bag_demos(
    paths: Sequence[str | Path], model: ArmModel, *, world_frame: str | None = "world"
) -> tuple[dict[str, Demonstration], list[str]]:
    """Every demo in the bags under ``paths`` (mcap or sqlite3), with its scene, and what was skipped.

    A sketch or grasp point starts at the latest ``/joint_states`` before it; a grasp point is on
    the grasp object of the latest ``/scene`` before it (``msg_adapters.marker_array_scene``).
    A demo that cannot be used (corrupt bag, wrong joints, out of limits, a sketch or grasp point
    without a joint state, a grasp point without a grasp object) is skipped and reported as one
    line ``"<bag or demo>: <reason>"`` in the returned list, for the caller to log: nothing else
    is lost.  Sketches, grasp points and scene markers must be in ``world_frame`` (or '');
    ``world_frame=None`` skips that check.
    """
    demos: dict[str, Demonstration] = {}
    errors: list[str] = []
    for index, path in enumerate(paths):
        found, bag_errors = read_demo_bags(path)
        errors.extend(str(err) for err in bag_errors)  # BagError: the bag (or message) is skipped
        for item in found:
            # Bags under two paths can share names and stamps: keys must stay unique, no demo lost.
            key = item.key if index == 0 or item.key not in demos else f"{Path(path).name}#{index}/{item.key}"
            try:
                if key in demos:
                    raise LearningError(f"duplicate demo key {key} (the same bag given twice?)")
                demos[key] = _demo(item, key, model, world_frame)
            except DlmiocError as err:  # AdapterError, LearningError, PlanningError, RobotModelError
                errors.append(f"{key}: {err}")
    return demos, errors
