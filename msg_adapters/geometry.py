"""Paths, points, pose goals and obstacle markers ↔ numpy / dlmioc_ros scene types.

Positions are metres in the message's header frame, which must be the robot model's world frame
(pass ``expected_frame`` to have that checked).  Quaternions are ``(x, y, z, w)``, normalized on
reading; a zero (or NaN) quaternion raises where the orientation is used.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from dlmioc_ros.planning.scene import Cylinder, GraspObject, Obstacle, PlanningError, PositionGoal, Sphere
from msg_adapters.errors import (
    MAX_MARKERS,
    MAX_POINTS,
    AdapterError,
    _check_count,
    _check_finite,
    _float_array,
    _get,
    _scalar,
)
from msg_adapters.stamps import Stamp, _check_frame, _frame, make_header
from msg_adapters.types import MessageTypes

__all__ = [
    "ARROW",
    "CYLINDER",
    "DELETE",
    "DELETEALL",
    "GRASP_OBJECT_NS",
    "LINE_STRIP",
    "SPHERE",
    "ADD",
    "SPHERE_SCALE_TOLERANCE",
    "SceneContents",
    "grasp_object_marker",
    "marker_array_obstacles",
    "marker_array_scene",
    "matrix_to_quaternion",
    "obstacles_to_marker_array",
    "path_points",
    "point_stamped_array",
    "point_to_point_stamped",
    "points_to_path",
    "pose_goal",
    "position_goal_to_pose_stamped",
    "quaternion_to_matrix",
    "scene_to_marker_array",
]

# visualization_msgs/Marker constants (identical in every ROS 2 distro).
ARROW, SPHERE, CYLINDER, LINE_STRIP = 0, 2, 3, 4
ADD, DELETE, DELETEALL = 0, 2, 3  # MODIFY == ADD == 0
_TYPE_NAMES = {
    0: "ARROW",
    1: "CUBE",
    2: "SPHERE",
    3: "CYLINDER",
    4: "LINE_STRIP",
    5: "LINE_LIST",
    6: "CUBE_LIST",
    7: "SPHERE_LIST",
    8: "POINTS",
    9: "TEXT_VIEW_FACING",
    10: "MESH_RESOURCE",
    11: "TRIANGLE_LIST",
    12: "ARROW_STRIP",
}

SPHERE_SCALE_TOLERANCE = 1e-6
"""A SPHERE marker's scale.x, .y, .z must agree within this (m); ellipsoids are rejected."""

_QUAT_EPS = 1e-9

GRASP_OBJECT_NS = "grasp_object"
"""Marker namespace of the scene's grasp object (one LINE_STRIP, see :func:`marker_array_scene`)."""
_GRASP_TEXT_KEYS = ("height", "center_of_mass_height")


# -- small readers -----------------------------------------------------------------------------


def _xyz(msg: Any, where: str) -> np.ndarray:
    """(3,) float64 of a Point/Vector3-like message, finite."""
    out = np.array([_get(msg, axis, where) for axis in "xyz"], dtype=np.float64)
    _check_finite(out, where)
    return out


def _quaternion(msg: Any, where: str) -> np.ndarray:
    """(4,) unit quaternion (x, y, z, w); AdapterError for NaN/inf or a zero norm."""
    q = np.array([_get(msg, axis, where) for axis in "xyzw"], dtype=np.float64)
    _check_finite(q, where)
    norm = float(np.linalg.norm(q))
    if norm < _QUAT_EPS:
        raise AdapterError(
            f"{where} has zero norm (x, y, z, w) = {tuple(q.tolist())}; it cannot give an orientation"
        )
    return q / norm


def quaternion_to_matrix(quaternion: np.ndarray) -> np.ndarray:
    """(3, 3) rotation matrix of a (4,) quaternion (x, y, z, w), normalized first."""
    q = np.asarray(quaternion, dtype=np.float64)
    if q.shape != (4,) or not np.all(np.isfinite(q)):
        raise AdapterError(f"quaternion must be a finite (4,) array (x, y, z, w), got shape {q.shape}")
    norm = float(np.linalg.norm(q))
    if norm < _QUAT_EPS:
        raise AdapterError(f"quaternion has zero norm: {tuple(q.tolist())}")
    x, y, z, w = q / norm
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def matrix_to_quaternion(rotation: np.ndarray) -> np.ndarray:
    """(4,) unit quaternion (x, y, z, w), w ≥ 0, of a (3, 3) rotation matrix (Shepperd's method)."""
    r = np.asarray(rotation, dtype=np.float64)
    if r.shape != (3, 3) or not np.all(np.isfinite(r)):
        raise AdapterError(f"rotation must be a finite (3, 3) matrix, got shape {r.shape}")
    trace = np.trace(r)
    diag = np.diag(r)
    k = int(np.argmax(np.r_[trace, diag]))
    if k == 0:
        s = 2.0 * np.sqrt(1.0 + trace)
        q = np.array([r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1], 0.25 * s * s]) / s
    else:
        i = k - 1
        j, m = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * np.sqrt(1.0 + r[i, i] - r[j, j] - r[m, m])
        q = np.empty(4)
        q[i] = 0.25 * s
        q[j] = (r[j, i] + r[i, j]) / s
        q[m] = (r[m, i] + r[i, m]) / s
        q[3] = (r[m, j] - r[j, m]) / s
    q /= np.linalg.norm(q)
    return -q if q[3] < 0 else q


def _axis_quaternion(axis: np.ndarray) -> np.ndarray:
    """(4,) quaternion rotating the z axis onto unit ``axis`` (the shortest rotation)."""
    a = np.asarray(axis, dtype=np.float64)
    if a[2] < -1.0 + 1e-12:
        return np.array([1.0, 0.0, 0.0, 0.0])  # half turn about x
    q = np.array([-a[1], a[0], 0.0, 1.0 + a[2]])
    return q / np.linalg.norm(q)


def _point(types: MessageTypes, xyz: np.ndarray) -> Any:
    return types.Point(x=float(xyz[0]), y=float(xyz[1]), z=float(xyz[2]))


def _pose(types: MessageTypes, xyz: np.ndarray, quat: np.ndarray | None = None) -> Any:
    q = np.array([0.0, 0.0, 0.0, 1.0]) if quat is None else quat
    orientation = types.Quaternion(x=float(q[0]), y=float(q[1]), z=float(q[2]), w=float(q[3]))
    return types.Pose(position=_point(types, xyz), orientation=orientation)


def _points_array(points: np.ndarray, where: str) -> np.ndarray:
    arr = _float_array(points, where, 2)
    if arr.shape[1:] != (3,):
        raise AdapterError(f"{where} must have shape (N, 3), got {arr.shape}")
    _check_count(arr.shape[0], where, MAX_POINTS)
    _check_finite(arr, where)
    return arr


# -- nav_msgs/Path -----------------------------------------------------------------------------


def path_points(msg: Any, *, expected_frame: str | None = None) -> np.ndarray:
    """(N, 3) positions (m) of a ``nav_msgs/Path``'s poses; orientations are ignored.

    Every pose's own ``header.frame_id`` must be empty or equal to the path's; with
    ``expected_frame`` the path's frame must equal it.  1..MAX_POINTS poses.
    """
    frame = _check_frame(msg, "Path", expected_frame)
    poses = list(_get(msg, "poses", "Path"))
    _check_count(len(poses), "Path.poses", MAX_POINTS)
    out = np.empty((len(poses), 3), dtype=np.float64)
    for k, stamped in enumerate(poses):
        where = f"Path.poses[{k}]"
        own = _frame(stamped, where)
        if own not in ("", frame):
            raise AdapterError(f"{where}.header.frame_id is {own!r} but Path.header.frame_id is {frame!r}")
        pose = _get(stamped, "pose", where)
        out[k] = [
            _get(_get(pose, "position", f"{where}.pose"), axis, f"{where}.pose.position") for axis in "xyz"
        ]
    _check_finite(out, "Path.poses positions")
    return out


def points_to_path(points: np.ndarray, frame_id: str, types: MessageTypes, stamp: Stamp = None) -> Any:
    """A ``nav_msgs/Path`` through (N, 3) ``points`` (m, in ``frame_id``), identity orientations.

    Every pose carries the path's header (same frame and stamp).
    """
    arr = _points_array(points, "points")
    header = make_header(frame_id, types, stamp)
    poses = [
        types.PoseStamped(header=make_header(frame_id, types, header.stamp), pose=_pose(types, row))
        for row in arr
    ]
    return types.Path(header=header, poses=poses)


# -- geometry_msgs/PointStamped, PoseStamped ---------------------------------------------------


def point_stamped_array(msg: Any, *, expected_frame: str | None = None) -> np.ndarray:
    """(3,) position (m) of a ``geometry_msgs/PointStamped`` (e.g. a grasp point)."""
    _check_frame(msg, "PointStamped", expected_frame)
    return _xyz(_get(msg, "point", "PointStamped"), "PointStamped.point")


def point_to_point_stamped(point: np.ndarray, frame_id: str, types: MessageTypes, stamp: Stamp = None) -> Any:
    """A ``geometry_msgs/PointStamped`` of a (3,) point (m) in ``frame_id``."""
    arr = _points_array(np.reshape(np.asarray(point, dtype=np.float64), (1, -1)), "point")
    return types.PointStamped(header=make_header(frame_id, types, stamp), point=_point(types, arr[0]))


def pose_goal(
    msg: Any, *, use_orientation: bool, frame: str | None = None, expected_frame: str | None = None
) -> PositionGoal:
    """A :class:`PositionGoal` from a ``geometry_msgs/PoseStamped``.

    Args:
        msg: PoseStamped; position in m in the world frame.
        use_orientation: also ask for the orientation (rotation matrix of the normalized
            quaternion); the quaternion is then required to be finite and non-zero.  Without it
            the orientation is not read at all (a default all-zero quaternion is fine).
        frame: the robot frame that should reach the pose (``None``: the end effector).
        expected_frame: required ``header.frame_id``, if given.
    """
    _check_frame(msg, "PoseStamped", expected_frame)
    pose = _get(msg, "pose", "PoseStamped")
    position = _xyz(_get(pose, "position", "PoseStamped.pose"), "PoseStamped.pose.position")
    rotation = None
    if use_orientation:
        quat = _quaternion(_get(pose, "orientation", "PoseStamped.pose"), "PoseStamped.pose.orientation")
        rotation = quaternion_to_matrix(quat)
    try:
        return PositionGoal(position=position, frame=frame, orientation=rotation)
    except PlanningError as err:
        raise AdapterError(f"PoseStamped does not make a valid PositionGoal: {err}") from err


def position_goal_to_pose_stamped(
    goal: PositionGoal, frame_id: str, types: MessageTypes, stamp: Stamp = None
) -> Any:
    """A ``geometry_msgs/PoseStamped`` of a :class:`PositionGoal` (identity quaternion if no orientation)."""
    if not isinstance(goal, PositionGoal):
        raise AdapterError(f"goal must be a PositionGoal, got {type(goal).__name__}")
    quat = None if goal.orientation is None else matrix_to_quaternion(goal.orientation)
    return types.PoseStamped(
        header=make_header(frame_id, types, stamp), pose=_pose(types, goal.position, quat)
    )


# -- visualization_msgs/MarkerArray ------------------------------------------------------------


def _marker_int(marker: Any, name: str, where: str) -> int:
    value = _get(marker, name, where)
    try:
        out = int(value)
    except (TypeError, ValueError) as err:
        raise AdapterError(f"{where}.{name} must be an integer, got {value!r}") from err
    return out


def _marker_obstacle(marker: Any, where: str, label: str) -> Obstacle:
    kind = _marker_int(marker, "type", where)
    if kind not in (SPHERE, CYLINDER):
        raise AdapterError(
            f"{where} ({label}) has unsupported type {kind} ({_TYPE_NAMES.get(kind, 'unknown')}); "
            "only SPHERE (2) and CYLINDER (3) markers describe obstacles"
        )
    pose = _get(marker, "pose", where)
    center = _xyz(_get(pose, "position", f"{where}.pose"), f"{where}.pose.position")
    scale = _xyz(_get(marker, "scale", where), f"{where}.scale")
    if np.any(scale <= 0):
        raise AdapterError(
            f"{where} ({label}) scale must be > 0 on every axis, got (x, y, z) = {tuple(scale.tolist())}"
        )
    if kind == SPHERE:
        if np.ptp(scale) > SPHERE_SCALE_TOLERANCE:
            raise AdapterError(
                f"{where} ({label}) is an ellipsoid, scale (x, y, z) = {tuple(scale.tolist())}; "
                "a SPHERE obstacle needs "
                f"equal scales (within {SPHERE_SCALE_TOLERANCE} m); use its bounding sphere instead"
            )
        return Sphere(center=center, radius=float(scale.max()) / 2.0)
    quat = _quaternion(_get(pose, "orientation", f"{where}.pose"), f"{where}.pose.orientation")
    axis = quaternion_to_matrix(quat)[:, 2]
    return Cylinder(
        center=center,
        axis=axis,
        radius=float(max(scale[0], scale[1])) / 2.0,
        half_length=float(scale[2]) / 2.0,
    )


@dataclass(frozen=True)
class SceneContents:
    """What a ``scene`` MarkerArray describes.

    Attributes:
        obstacles: spheres and cylinders, in the order of their (last) ADD; metres, scene frame.
        grasp_object: the object to grasp (paper V-E), or None.
    """

    obstacles: tuple[Obstacle, ...]
    grasp_object: GraspObject | None = None


def _grasp_text(text: Any, where: str) -> dict[str, float]:
    if not isinstance(text, str):
        raise AdapterError(f"{where}.text must be a string, got {type(text).__name__}")
    values: dict[str, float] = {}
    for item in filter(None, (part.strip() for part in text.split(";"))):
        key, sep, value = item.partition("=")
        key = key.strip()
        if not sep or key not in _GRASP_TEXT_KEYS:
            raise AdapterError(
                f"{where}.text item {item!r} is not one of {', '.join(k + '=<m>' for k in _GRASP_TEXT_KEYS)}"
            )
        if key in values:
            raise AdapterError(f"{where}.text gives {key} twice")
        try:
            values[key] = float(value)
        except ValueError as err:
            raise AdapterError(
                f"{where}.text {key} must be a number in metres, got {value.strip()!r}"
            ) from err
        if not np.isfinite(values[key]):
            raise AdapterError(f"{where}.text {key} must be finite, got {value.strip()!r}")
    missing = [k for k in _GRASP_TEXT_KEYS if k not in values]
    if missing:
        raise AdapterError(
            f"{where}.text lacks {', '.join(missing)} (e.g. 'height=0.25;center_of_mass_height=0.1')"
        )
    return values


def _marker_grasp_object(marker: Any, where: str, label: str) -> GraspObject:
    kind = _marker_int(marker, "type", where)
    if kind != LINE_STRIP:
        raise AdapterError(
            f"{where} ({label}) has type {kind} ({_TYPE_NAMES.get(kind, 'unknown')}); a grasp object is a "
            "LINE_STRIP (4) of its profile"
        )
    pose = _get(marker, "pose", where)
    base = _xyz(_get(pose, "position", f"{where}.pose"), f"{where}.pose.position")
    quat = _quaternion(_get(pose, "orientation", f"{where}.pose"), f"{where}.pose.orientation")
    points = list(_get(marker, "points", where))
    _check_count(len(points), f"{where}.points", MAX_POINTS, minimum=4)
    profile = np.array([_xyz(p, f"{where}.points[{i}]") for i, p in enumerate(points)])
    text = _grasp_text(_get(marker, "text", where), where)
    try:
        return GraspObject(
            base=base,
            axis=quaternion_to_matrix(quat)[:, 2],
            height=text["height"],
            profile_heights=profile[:, 2],
            profile_radii=np.hypot(profile[:, 0], profile[:, 1]),
            center_of_mass_height=text["center_of_mass_height"],
        )
    except PlanningError as err:
        raise AdapterError(f"{where} ({label}) is not a valid grasp object: {err}") from err


def marker_array_scene(msg: Any, *, expected_frame: str | None = None) -> SceneContents:
    """Obstacles and the grasp object described by a ``visualization_msgs/MarkerArray``, in order like RViz.

    * ADD/MODIFY (0): a SPHERE (2) gives ``Sphere(center=pose.position, radius=scale.x/2)``
      (scale.x == scale.y == scale.z within :data:`SPHERE_SCALE_TOLERANCE`, else an error); a
      CYLINDER (3) gives ``Cylinder(center=pose.position, axis=R(q)·ẑ,
      radius=max(scale.x, scale.y)/2, half_length=scale.z/2)``.  A marker in namespace
      :data:`GRASP_OBJECT_NS` is the grasp object: a LINE_STRIP (4) whose ``pose`` puts the
      object's base centre at ``pose.position`` and its axis along R(q)·ẑ, whose ``points`` are
      the profile in that marker frame (height = z, radius = √(x² + y²); at least 4, heights
      increasing), and whose ``text`` is ``height=<m>;center_of_mass_height=<m>`` — in RViz it
      draws the profile curve.  A later ADD with the same (ns, id) replaces the earlier one;
      two live grasp objects raise.  Any other type raises.
    * DELETE (2) removes the earlier marker with the same (ns, id); DELETEALL (3) removes every
      earlier marker (of namespace ``ns`` when ``ns`` is non-empty, as rviz2 does).

    Every ADD marker must share one ``header.frame_id`` (``expected_frame`` if given); positions
    are in that frame, in metres.  ``lifetime``, ``frame_locked`` and colours are ignored.
    """
    markers = list(_get(msg, "markers", "MarkerArray"))
    _check_count(len(markers), "MarkerArray.markers", MAX_MARKERS, minimum=0)
    alive: dict[tuple[str, int], Obstacle | GraspObject] = {}
    frame: str | None = expected_frame
    frame_source = "expected_frame"
    for k, marker in enumerate(markers):
        where = f"MarkerArray.markers[{k}]"
        ns = _get(marker, "ns", where)
        ident = _marker_int(marker, "id", where)
        key = (str(ns), ident)
        label = f"ns {ns!r}, id {ident}"
        action = _marker_int(marker, "action", where)
        if action == DELETEALL:
            if key[0]:
                alive = {name: obs for name, obs in alive.items() if name[0] != key[0]}
            else:
                alive.clear()
            continue
        if action == DELETE:
            alive.pop(key, None)
            continue
        if action != ADD:
            raise AdapterError(
                f"{where} ({label}) has unknown action {action}; expected ADD 0, DELETE 2, DELETEALL 3"
            )
        own = _frame(marker, where)
        if frame is None:
            frame, frame_source = own, f"markers[{k}]"
        elif own != frame:
            raise AdapterError(
                f"{where} ({label}) header.frame_id is {own!r}, but {frame_source} is {frame!r}"
            )
        if key[0] == GRASP_OBJECT_NS:
            item: Obstacle | GraspObject = _marker_grasp_object(marker, where, label)
        else:
            try:
                item = _marker_obstacle(marker, where, label)
            except PlanningError as err:
                raise AdapterError(f"{where} ({label}) is not a valid obstacle: {err}") from err
        alive.pop(key, None)
        alive[key] = item
    grasp = [(key, item) for key, item in alive.items() if isinstance(item, GraspObject)]
    if len(grasp) > 1:
        raise AdapterError(
            f"the scene has {len(grasp)} grasp objects (ids {[key[1] for key, _ in grasp]}); one at most"
        )
    obstacles = tuple(item for item in alive.values() if not isinstance(item, GraspObject))
    return SceneContents(obstacles=obstacles, grasp_object=grasp[0][1] if grasp else None)


def marker_array_obstacles(msg: Any, *, expected_frame: str | None = None) -> tuple[Obstacle, ...]:
    """The obstacles of :func:`marker_array_scene` (a grasp object is checked, then left out)."""
    return marker_array_scene(msg, expected_frame=expected_frame).obstacles


def _color(types: MessageTypes, rgba: Sequence[float]) -> Any:
    values = [_scalar(v, "color") for v in rgba]
    if len(values) != 4 or not all(0.0 <= v <= 1.0 for v in values):
        raise AdapterError(f"color must be 4 values (r, g, b, a) in [0, 1], got {tuple(rgba)}")
    return types.ColorRGBA(r=values[0], g=values[1], b=values[2], a=values[3])


def _marker(
    types: MessageTypes,
    header: Any,
    namespace: str,
    ident: int,
    kind: int,
    action: int,
    pose: Any,
    scale: np.ndarray,
    color: Any,
    *,
    points: Sequence[Any] = (),
    text: str = "",
) -> Any:
    """A Marker with every field given (rosbags dataclasses have no defaults)."""
    empty_bytes = np.zeros(0, dtype=np.uint8)
    return types.Marker(
        header=header,
        ns=namespace,
        id=ident,
        type=kind,
        action=action,
        pose=pose,
        scale=types.Vector3(x=float(scale[0]), y=float(scale[1]), z=float(scale[2])),
        color=color,
        lifetime=types.Duration(sec=0, nanosec=0),  # forever
        frame_locked=False,
        points=list(points),
        colors=[],
        texture_resource="",
        texture=types.CompressedImage(
            header=types.Header(stamp=types.Time(sec=0, nanosec=0), frame_id=""),
            format="",
            data=empty_bytes.copy(),
        ),
        uv_coordinates=[],
        text=text,
        mesh_resource="",
        mesh_file=types.MeshFile(filename="", data=empty_bytes.copy()),
        mesh_use_embedded_materials=False,
    )


def _delete_all(
    namespace: str, frame_id: str, types: MessageTypes, stamp: Any, color: Sequence[float]
) -> Any:
    """The DELETEALL marker that clears ``namespace`` before its new markers (RViz)."""
    header = make_header(frame_id, types, stamp)
    return _marker(
        types,
        header,
        namespace,
        0,
        ARROW,
        DELETEALL,
        _pose(types, np.zeros(3)),
        np.ones(3),
        _color(types, color),
    )


def obstacles_to_marker_array(
    obstacles: Sequence[Obstacle],
    frame_id: str,
    types: MessageTypes,
    *,
    namespace: str = "obstacles",
    stamp: Stamp = None,
    color: Sequence[float] = (0.85, 0.3, 0.2, 0.6),
    clear_previous: bool = True,
) -> Any:
    """A ``visualization_msgs/MarkerArray`` showing ``obstacles`` in RViz (ids 0.., one namespace).

    With ``clear_previous`` the array starts with a DELETEALL for ``namespace``, so a smaller
    set replaces a larger one; :func:`marker_array_obstacles` reads the result back unchanged.
    """
    obstacles = tuple(obstacles)
    _check_count(len(obstacles), "obstacles", MAX_MARKERS - 1, minimum=0)
    if not isinstance(namespace, str):
        raise AdapterError(f"namespace must be a string, got {type(namespace).__name__}")
    header = make_header(frame_id, types, stamp)
    rgba = _color(types, color)
    markers = []
    if clear_previous:
        markers.append(_delete_all(namespace, frame_id, types, header.stamp, color))
    for i, obstacle in enumerate(obstacles):
        if isinstance(obstacle, Sphere):
            kind, quat = SPHERE, None
            scale = np.full(3, 2.0 * obstacle.radius)
        elif isinstance(obstacle, Cylinder):
            kind, quat = CYLINDER, _axis_quaternion(obstacle.axis)
            scale = np.array([2.0 * obstacle.radius, 2.0 * obstacle.radius, 2.0 * obstacle.half_length])
        else:
            raise AdapterError(f"obstacles[{i}] must be a Sphere or Cylinder, got {type(obstacle).__name__}")
        markers.append(
            _marker(
                types,
                make_header(frame_id, types, header.stamp),
                namespace,
                i,
                kind,
                ADD,
                _pose(types, obstacle.center, quat),
                scale,
                types.ColorRGBA(r=rgba.r, g=rgba.g, b=rgba.b, a=rgba.a),
            )
        )
    return types.MarkerArray(markers=markers)


def grasp_object_marker(
    grasp_object: GraspObject,
    frame_id: str,
    types: MessageTypes,
    *,
    ident: int = 0,
    stamp: Stamp = None,
    color: Sequence[float] = (0.2, 0.6, 0.9, 0.9),
    line_width: float = 0.005,
) -> Any:
    """The LINE_STRIP Marker (namespace :data:`GRASP_OBJECT_NS`) that :func:`marker_array_scene` reads
    back."""
    if not isinstance(grasp_object, GraspObject):
        raise AdapterError(f"grasp_object must be a GraspObject, got {type(grasp_object).__name__}")
    profile = [
        _point(types, np.array([r, 0.0, h]))
        for h, r in zip(grasp_object.profile_heights, grasp_object.profile_radii)
    ]
    text = f"height={grasp_object.height!r};center_of_mass_height={grasp_object.center_of_mass_height!r}"
    return _marker(
        types,
        make_header(frame_id, types, stamp),
        GRASP_OBJECT_NS,
        ident,
        LINE_STRIP,
        ADD,
        _pose(types, grasp_object.base, _axis_quaternion(grasp_object.axis)),
        np.array([line_width, 0.0, 0.0]),
        _color(types, color),
        points=profile,
        text=text,
    )


def scene_to_marker_array(
    obstacles: Sequence[Obstacle],
    frame_id: str,
    types: MessageTypes,
    *,
    grasp_object: GraspObject | None = None,
    stamp: Stamp = None,
) -> Any:
    """The whole scene as one MarkerArray: it replaces any earlier obstacles and grasp object.

    Obstacles as :func:`obstacles_to_marker_array` writes them (namespace ``obstacles``), then a
    DELETEALL of :data:`GRASP_OBJECT_NS` and the grasp object's marker if there is one.
    """
    array = obstacles_to_marker_array(obstacles, frame_id, types, stamp=stamp)
    header = make_header(frame_id, types, stamp)
    markers = list(array.markers)
    markers.append(_delete_all(GRASP_OBJECT_NS, frame_id, types, header.stamp, (1.0, 1.0, 1.0, 1.0)))
    if grasp_object is not None:
        markers.append(grasp_object_marker(grasp_object, frame_id, types, stamp=header.stamp))
    return types.MarkerArray(markers=markers)
