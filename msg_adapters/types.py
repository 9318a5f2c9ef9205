"""Message-type namespaces: the classes the builders instantiate, from rclpy or from rosbags.

Readers in this package take any object with the right field names (duck typing), so a message
received by an rclpy subscription and one deserialized by ``rosbags`` read the same.  Builders
need concrete classes; they take a :class:`MessageTypes` made by :func:`rclpy_types` (the
generated ``*_msgs.msg`` classes) or :func:`rosbags_types` (a rosbags typestore's dataclasses).

The builders pass every field explicitly and use ``numpy.float64`` / ``numpy.uint8`` arrays for
numeric sequences, which both kinds accept (rosbags requires them; rclpy converts them to
``array.array``).  One difference cannot be papered over that way: a ``byte`` field
(``DiagnosticStatus.level``) is ``bytes`` of length 1 in rclpy but ``int`` in rosbags, and rclpy
serializes an ``int`` there to garbage without complaint (field checks are off by default in
Jazzy).  :meth:`MessageTypes.byte` produces the right one.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Any

from msg_adapters.errors import AdapterError

__all__ = ["MessageTypes", "rclpy_types", "rosbags_types"]

# attribute name -> ROS 2 type name, in the order of MessageTypes' fields.
_TYPE_NAMES: dict[str, str] = {
    "Time": "builtin_interfaces/msg/Time",
    "Duration": "builtin_interfaces/msg/Duration",
    "Header": "std_msgs/msg/Header",
    "ColorRGBA": "std_msgs/msg/ColorRGBA",
    "Float64MultiArray": "std_msgs/msg/Float64MultiArray",
    "MultiArrayLayout": "std_msgs/msg/MultiArrayLayout",
    "MultiArrayDimension": "std_msgs/msg/MultiArrayDimension",
    "Point": "geometry_msgs/msg/Point",
    "PointStamped": "geometry_msgs/msg/PointStamped",
    "Quaternion": "geometry_msgs/msg/Quaternion",
    "Pose": "geometry_msgs/msg/Pose",
    "PoseStamped": "geometry_msgs/msg/PoseStamped",
    "Vector3": "geometry_msgs/msg/Vector3",
    "Path": "nav_msgs/msg/Path",
    "JointState": "sensor_msgs/msg/JointState",
    "CompressedImage": "sensor_msgs/msg/CompressedImage",
    "JointTrajectory": "trajectory_msgs/msg/JointTrajectory",
    "JointTrajectoryPoint": "trajectory_msgs/msg/JointTrajectoryPoint",
    "Marker": "visualization_msgs/msg/Marker",
    "MarkerArray": "visualization_msgs/msg/MarkerArray",
    "MeshFile": "visualization_msgs/msg/MeshFile",
    "DiagnosticArray": "diagnostic_msgs/msg/DiagnosticArray",
    "DiagnosticStatus": "diagnostic_msgs/msg/DiagnosticStatus",
    "KeyValue": "diagnostic_msgs/msg/KeyValue",
}


@dataclass(frozen=True)
class MessageTypes:
    """The message classes the builders need (ROS 2 Jazzy definitions), plus their flavour.

    Attributes:
        flavor: ``'rclpy'`` or ``'rosbags'``; decides how ``byte`` fields are filled.
        Time … KeyValue: the message classes, named after the ROS type (``Marker`` is
            ``visualization_msgs/msg/Marker``).  ``CompressedImage`` and ``MeshFile`` are needed
            because a rosbags ``Marker`` must be given its ``texture`` and ``mesh_file`` fields.
    """

    flavor: str
    Time: Any
    Duration: Any
    Header: Any
    ColorRGBA: Any
    Float64MultiArray: Any
    MultiArrayLayout: Any
    MultiArrayDimension: Any
    Point: Any
    PointStamped: Any
    Quaternion: Any
    Pose: Any
    PoseStamped: Any
    Vector3: Any
    Path: Any
    JointState: Any
    CompressedImage: Any
    JointTrajectory: Any
    JointTrajectoryPoint: Any
    Marker: Any
    MarkerArray: Any
    MeshFile: Any
    DiagnosticArray: Any
    DiagnosticStatus: Any
    KeyValue: Any

    def __post_init__(self) -> None:
        if self.flavor not in ("rclpy", "rosbags"):
            raise AdapterError(f"MessageTypes.flavor must be 'rclpy' or 'rosbags', got {self.flavor!r}")
        missing = [f.name for f in fields(self) if f.name != "flavor" and getattr(self, f.name) is None]
        if missing:
            raise AdapterError(f"MessageTypes is missing classes {missing}")

    def byte(self, value: int) -> Any:
        """A value for a ROS ``byte`` field: ``bytes([value])`` for rclpy, ``int`` for rosbags."""
        value = int(value)
        if not 0 <= value <= 255:
            raise AdapterError(f"byte field value must be in [0, 255], got {value}")
        return bytes([value]) if self.flavor == "rclpy" else value


def rclpy_types() -> MessageTypes:
    """The generated rclpy message classes (imported here, so importing the package needs no ROS)."""
    from builtin_interfaces.msg import Duration, Time
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
    from geometry_msgs.msg import Point, PointStamped, Pose, PoseStamped, Quaternion, Vector3
    from nav_msgs.msg import Path
    from sensor_msgs.msg import CompressedImage, JointState
    from std_msgs.msg import ColorRGBA, Float64MultiArray, Header, MultiArrayDimension, MultiArrayLayout
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint
    from visualization_msgs.msg import Marker, MarkerArray, MeshFile

    return MessageTypes(
        flavor="rclpy",
        Time=Time,
        Duration=Duration,
        Header=Header,
        ColorRGBA=ColorRGBA,
        Float64MultiArray=Float64MultiArray,
        MultiArrayLayout=MultiArrayLayout,
        MultiArrayDimension=MultiArrayDimension,
        Point=Point,
        PointStamped=PointStamped,
        Quaternion=Quaternion,
        Pose=Pose,
        PoseStamped=PoseStamped,
        Vector3=Vector3,
        Path=Path,
        JointState=JointState,
        CompressedImage=CompressedImage,
        JointTrajectory=JointTrajectory,
        JointTrajectoryPoint=JointTrajectoryPoint,
        Marker=Marker,
        MarkerArray=MarkerArray,
        MeshFile=MeshFile,
        DiagnosticArray=DiagnosticArray,
        DiagnosticStatus=DiagnosticStatus,
        KeyValue=KeyValue,
    )


def rosbags_types(typestore: Any = None) -> MessageTypes:
    """The dataclasses of a rosbags typestore (default: ``get_typestore(Stores.ROS2_JAZZY)``).

    Raises:
        AdapterError: the typestore lacks one of the needed types.
    """
    if typestore is None:
        from rosbags.typesys import Stores, get_typestore

        typestore = get_typestore(Stores.ROS2_JAZZY)
    known = typestore.types
    missing = [ros for ros in _TYPE_NAMES.values() if ros not in known]
    if missing:
        raise AdapterError(f"typestore lacks message types {missing}")
    return MessageTypes(flavor="rosbags", **{name: known[ros] for name, ros in _TYPE_NAMES.items()})
