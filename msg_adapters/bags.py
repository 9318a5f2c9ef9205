"""Demonstration bags: one closed, fsynced rosbag2 directory per demo, and a tolerant reader.

Messages on disk: this module belongs to the adapter layer (it builds and reads messages), not to
the ROS-free recording core, which it imports (``RecordedDemo``, ``RecordingError``).

Layout (docs/ROS_INTERFACES.md, "Bags")::

    <output_dir>/demo_0001/            one rosbag2 directory per finished demo
        metadata.yaml
        demo_0001.mcap                 (or demo_0001.db3 with storage='sqlite3')
    <output_dir>/demo_0002/ ...

Each bag holds ``/scene`` (visualization_msgs/msg/MarkerArray, written first, if a scene is
known) and ``/demos/trajectory`` (trajectory_msgs/msg/JointTrajectory).  Messages are built from
``msg_adapters.rosbags_types`` and serialized with the rosbags typestore (never rclpy bytes).

Durability: rosbags writes ``metadata.yaml`` and commits an sqlite3 database only on ``close()``,
so a writer killed mid-bag leaves an unreadable bag.  :class:`DemoBagWriter` therefore writes
each bag completely inside a hidden staging directory ``<output_dir>/.partial-demo_NNNN-…/``,
closes it, fsyncs its files and its directory, moves it into place with one ``rename`` and
fsyncs ``output_dir``.  When :meth:`DemoBagWriter.write` returns, the bag is on disk and
complete; a crash before that leaves only the staging directory, which readers report and skip.
The writer also stores a SHA-256 of every serialized message in the bag's ``custom_data``
(``dlmioc_ros.sha256``) so that the reader detects corruption in either storage (sqlite3 has no
checksums of its own).

:func:`read_demo_bags` reads one bag directory or every bag below a directory (both storages,
any bag with these topics — ``ros2 bag record`` ones too), and never raises for bad data: a
corrupt, truncated, unclosed, empty or unreadable bag is a :class:`CorruptBagError` naming the bag
and the reason, a bad message inside a good bag a :class:`BagMessageError`; it catches them (per
bag, per message), skips what they name and returns them with the demos.  :func:`find_bags` and
:func:`read_bag` raise them instead.
"""

from __future__ import annotations

import hashlib
import os
import re
import shutil
import uuid
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable, Sequence

from rosbags.highlevel import AnyReader
from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

from dlmioc_ros.planning.scene import Obstacle
from dlmioc_ros.recording.errors import RecordingError
from dlmioc_ros.recording.segmenter import RecordedDemo
from msg_adapters.errors import AdapterError, BagError, BagMessageError, CorruptBagError
from msg_adapters.geometry import (
    marker_array_obstacles,
    obstacles_to_marker_array,
    path_points,
    point_stamped_array,
)
from msg_adapters.joints import joint_trajectory_arrays, trajectory_to_joint_trajectory
from msg_adapters.stamps import make_time
from msg_adapters.types import MessageTypes, rosbags_types

__all__ = [
    "BAG_PREFIX",
    "DEMO_TOPIC",
    "GRASP_TOPIC",
    "PARTIAL_PREFIX",
    "SCENE_TOPIC",
    "SKETCH_TOPIC",
    "STORAGES",
    "BagDemo",
    "DemoBagWriter",
    "demo_to_joint_trajectory",
    "find_bags",
    "read_bag",
    "read_demo_bags",
    "typestore",
]

DEMO_TOPIC = "/demos/trajectory"
SCENE_TOPIC = "/scene"
SKETCH_TOPIC = "/demos/sketch"
GRASP_TOPIC = "/demos/grasp"
JOINT_STATES_TOPIC = "/joint_states"
BAG_PREFIX = "demo_"
PARTIAL_PREFIX = ".partial-"
STORAGES = ("mcap", "sqlite3")

_TYPES = {
    DEMO_TOPIC: "trajectory_msgs/msg/JointTrajectory",
    SCENE_TOPIC: "visualization_msgs/msg/MarkerArray",
    SKETCH_TOPIC: "nav_msgs/msg/Path",
    GRASP_TOPIC: "geometry_msgs/msg/PointStamped",
    JOINT_STATES_TOPIC: "sensor_msgs/msg/JointState",
}
_KINDS = {DEMO_TOPIC: "trajectory", SKETCH_TOPIC: "sketch", GRASP_TOPIC: "grasp"}
_PLUGINS = {"mcap": StoragePlugin.MCAP, "sqlite3": StoragePlugin.SQLITE3}
_STORAGE_SUFFIXES = (".mcap", ".db3")
_HASH_KEY = "dlmioc_ros.sha256"
_NUMBERED = re.compile(rf"^(?:{re.escape(PARTIAL_PREFIX)})?{BAG_PREFIX}(\d+)(?:-.*)?$")
_NS = 1_000_000_000

_ZERO = QosTime(sec=0, nsec=0)  # rmw "default" (infinite) for deadline, lifespan and lease
_LATCHED = Qos(
    QosHistory.KEEP_LAST,
    1,
    QosReliability.RELIABLE,
    QosDurability.TRANSIENT_LOCAL,
    _ZERO,
    _ZERO,
    QosLiveliness.AUTOMATIC,
    _ZERO,
    False,
)
_RELIABLE = Qos(
    QosHistory.KEEP_LAST,
    200,
    QosReliability.RELIABLE,
    QosDurability.VOLATILE,
    _ZERO,
    _ZERO,
    QosLiveliness.AUTOMATIC,
    _ZERO,
    False,
)
# Offered QoS stored with each topic, as the recorder's publishers offer it (ros2 bag play uses it:
# a volatile /scene would not reach the tuner's transient-local subscription).
_OFFERED = {SCENE_TOPIC: _LATCHED}

_TYPESTORE: Any = None


def typestore() -> Any:
    """The ROS 2 Jazzy rosbags typestore (created once)."""
    global _TYPESTORE
    if _TYPESTORE is None:
        _TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
    return _TYPESTORE


def demo_to_joint_trajectory(demo: RecordedDemo, types: MessageTypes, *, frame_id: str = "") -> Any:
    """The ``JointTrajectory`` of a recorded demo: header.stamp = its first sample, times from 0.

    The same function builds the bagged message (``rosbags_types``) and the published one
    (``rclpy_types``), so both carry identical values.
    """
    stamp = types.Time(sec=demo.start_ns // _NS, nanosec=demo.start_ns % _NS)
    return trajectory_to_joint_trajectory(
        demo.positions, demo.times, demo.joint_names, types, stamp=make_time(stamp, types), frame_id=frame_id
    )


# ---------------------------------------------------------------------------------- writing


def _fsync_path(path: Path, *, directory: bool) -> None:
    flags = os.O_RDONLY | (getattr(os, "O_DIRECTORY", 0) if directory else 0)
    fd = os.open(path, flags)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _fsync_tree(path: Path) -> None:
    """fsync every file directly in ``path`` and then ``path`` itself."""
    for child in path.iterdir():
        if child.is_file():
            _fsync_path(child, directory=False)
    _fsync_path(path, directory=True)


class DemoBagWriter:
    """Writes one complete rosbag2 directory per demo into ``output_dir`` (see the module docstring).

    Numbering continues after the highest ``demo_NNNN`` (or staging directory) already present,
    so a restarted recorder never overwrites or reuses a number.  Not thread-safe; one writer per
    directory (two writers racing for the same number make one of them take the next).
    """

    def __init__(self, output_dir: str | os.PathLike[str], *, storage: str = "mcap") -> None:
        if storage not in STORAGES:
            raise RecordingError(f"storage must be one of {STORAGES}, got {storage!r}")
        self.output_dir = Path(output_dir).expanduser()
        try:
            self.output_dir.mkdir(parents=True, exist_ok=True)
        except OSError as err:
            raise RecordingError(f"cannot create the demo directory {self.output_dir}: {err}") from err
        if not os.access(self.output_dir, os.W_OK):
            raise RecordingError(f"the demo directory {self.output_dir} is not writable")
        self.storage = storage
        self._types = rosbags_types(typestore())

    @property
    def types(self) -> MessageTypes:
        """The rosbags message classes the writer builds messages from."""
        return self._types

    def next_index(self) -> int:
        """Number the next bag will get: one more than the highest present (1 in an empty directory)."""
        highest = 0
        for entry in os.scandir(self.output_dir):
            match = _NUMBERED.match(entry.name)
            if match and entry.is_dir():
                highest = max(highest, int(match.group(1)))
        return highest + 1

    def write(
        self,
        demo: RecordedDemo,
        *,
        obstacles: Sequence[Obstacle] | None = None,
        frame_id: str = "world",
    ) -> Path:
        """Write ``demo`` (and its scene, if ``obstacles`` is not None) as the next bag; returns its path.

        Args:
            demo: the finished demo.
            obstacles: the scene the demo was recorded in (``()`` = known to be empty; ``None`` =
                unknown, no ``/scene`` message).
            frame_id: frame of the obstacle markers (the robot model's world frame).

        Raises:
            RecordingError: the bag could not be written (disk full, permissions); nothing
                that looks like a complete bag is left behind.
        """
        trajectory = demo_to_joint_trajectory(demo, self._types)
        entries: list[tuple[str, Any, int]] = []
        if obstacles is not None:
            scene = obstacles_to_marker_array(
                tuple(obstacles), frame_id, self._types, stamp=trajectory.header.stamp
            )
            entries.append((SCENE_TOPIC, scene, demo.start_ns))
        end_ns = demo.start_ns + int(round(demo.duration * _NS))
        entries.append((DEMO_TOPIC, trajectory, max(end_ns, demo.start_ns + 1)))
        return self.write_messages(entries)

    def write_messages(self, entries: Iterable[tuple[str, Any, int]]) -> Path:
        """Write ``(topic, rosbags message, log time ns)`` entries, in order, as the next bag.

        Topics must be among ``/scene``, ``/demos/trajectory``, ``/demos/sketch``,
        ``/demos/grasp``, ``/joint_states``; messages must come from :attr:`types`.
        """
        entries = list(entries)
        if not entries:
            raise RecordingError("a demo bag needs at least one message")
        for topic, msg, stamp in entries:
            if topic not in _TYPES:
                raise RecordingError(f"unknown demo bag topic {topic!r}; known: {sorted(_TYPES)}")
            if getattr(msg, "__msgtype__", None) != _TYPES[topic]:
                raise RecordingError(
                    f"{topic} needs a rosbags {_TYPES[topic]} (msg_adapters.rosbags_types), "
                    f"got {type(msg).__name__}"
                )
            if isinstance(stamp, bool) or not isinstance(stamp, int) or stamp < 0:
                raise RecordingError(f"log time of {topic} must be an integer >= 0 ns, got {stamp!r}")
        store = typestore()
        payloads = [
            (topic, bytes(store.serialize_cdr(msg, _TYPES[topic])), stamp) for topic, msg, stamp in entries
        ]
        index = self.next_index()
        name = f"{BAG_PREFIX}{index:04d}"
        staging = self.output_dir / f"{PARTIAL_PREFIX}{name}-{os.getpid()}-{uuid.uuid4().hex[:8]}"
        try:
            staging.mkdir()
            bag = staging / name
            writer = Writer(bag, version=Writer.VERSION_LATEST, storage_plugin=_PLUGINS[self.storage])
            digests = "\n".join(f"{topic} {hashlib.sha256(raw).hexdigest()}" for topic, raw, _ in payloads)
            writer.set_custom_data(_HASH_KEY, digests)
            with writer:
                connections = {}
                for topic, _, _ in payloads:
                    if topic not in connections:
                        offered = [_OFFERED.get(topic, _RELIABLE)]
                        connections[topic] = writer.add_connection(
                            topic, _TYPES[topic], typestore=store, offered_qos_profiles=offered
                        )
                for topic, raw, stamp in payloads:
                    writer.write(connections[topic], stamp, raw)
            _fsync_tree(bag)
            target = self._claim(bag, index)
            _fsync_path(self.output_dir, directory=True)
            staging.rmdir()
            _fsync_path(self.output_dir, directory=True)
        except Exception as err:
            shutil.rmtree(staging, ignore_errors=True)
            if isinstance(err, RecordingError):
                raise
            text = f"could not write demo bag {name} in {self.output_dir}: {type(err).__name__}: {err}"
            raise RecordingError(text) from err
        return target

    def _claim(self, bag: Path, index: int) -> Path:
        """Move the closed bag to ``demo_<index>`` (or the next free number) with one rename."""
        for _ in range(1000):
            target = self.output_dir / f"{BAG_PREFIX}{index:04d}"
            if not target.exists():
                try:
                    os.rename(bag, target)  # atomic; fails if another writer took the name meanwhile
                    return target
                except OSError:
                    if not target.exists():
                        raise
            index = max(index + 1, self.next_index())
        raise RecordingError(f"no free bag number in {self.output_dir}")


# ---------------------------------------------------------------------------------- reading


@dataclass(frozen=True)
class BagDemo:
    """One demonstration message read from a bag, with the context messages stored before it.

    Attributes:
        key: ``"<bag name>/<sec>.<nanosec:09d>"`` of the message's header stamp (bag name = the
            bag directory relative to the path given to :func:`read_demo_bags`, or its name);
            a repeated key within a bag gets ``#2``, ``#3``, ….
        bag: the bag directory.
        topic: the topic it was read from.
        kind: ``'trajectory'`` (JointTrajectory), ``'sketch'`` (nav_msgs/Path) or ``'grasp'``
            (geometry_msgs/PointStamped).
        message: the deserialized message (rosbags dataclass; ``msg_adapters`` readers accept it).
        scene: the latest ``/scene`` MarkerArray before it in the bag, or None.
        joint_state: the latest ``/joint_states`` message before it, or None (a q_start for
            sketches and grasp points).
        log_time: bag timestamp in ns.
    """

    key: str
    bag: Path
    topic: str
    kind: str
    message: Any
    scene: Any | None
    joint_state: Any | None
    log_time: int


def _storage_files(path: Path) -> list[Path]:
    return [p for p in path.iterdir() if p.is_file() and p.suffix in _STORAGE_SUFFIXES]


def find_bags(path: str | os.PathLike[str]) -> list[tuple[Path, str]]:
    """Bag directories at or below ``path`` as ``(directory, bag name)``, bag names sorted.

    A directory with ``metadata.yaml`` is a bag (not searched further).  So are, for
    :func:`read_bag` to report them, the leftovers a writer did not finish: a staging directory of
    an interrupted writer, a directory with ``.mcap``/``.db3`` files but no ``metadata.yaml`` (a bag
    whose writer never closed it), and directories that cannot be listed.  Other directories are
    searched.

    Raises:
        BagError: ``path`` does not exist, is a file that is not a bag's, or holds no bag.
    """
    root = Path(path).expanduser()
    if not root.exists():
        raise BagError(str(root), "no such file or directory")
    if root.is_file():
        if root.suffix not in _STORAGE_SUFFIXES and root.name != "metadata.yaml":
            raise BagError(str(root), "not a rosbag2 directory or storage file")
        root = root.parent
    if (root / "metadata.yaml").exists():
        return [(root, root.name)]
    bags: list[tuple[Path, str]] = []

    def label(directory: Path) -> str:
        return directory.relative_to(root).as_posix() if directory != root else str(root)

    def unlisted(err: OSError) -> None:  # os.walk could not list it: read_bag reports it
        bags.append((Path(err.filename), label(Path(err.filename))))

    for current, dirs, _files in os.walk(root, onerror=unlisted):
        here = Path(current)
        keep = []
        for name in sorted(dirs):
            child = here / name
            if name.startswith(PARTIAL_PREFIX) or (child / "metadata.yaml").exists():
                bags.append((child, label(child)))
                continue
            try:
                unclosed = bool(_storage_files(child))
            except OSError:
                unclosed = True  # unreadable: read_bag reports it
            if unclosed:
                bags.append((child, label(child)))
            else:
                keep.append(name)
        dirs[:] = keep
    if not bags:
        raise BagError(str(root), "no rosbag2 directories found")
    return sorted(bags, key=lambda item: item[1])


def _stamp_key(msg: Any) -> str:
    stamp = msg.header.stamp
    sec, nanosec = int(stamp.sec), int(stamp.nanosec)
    if not 0 <= nanosec < _NS:
        raise AdapterError(f"header.stamp.nanosec must be in [0, 1e9), got {nanosec}")
    return f"{sec}.{nanosec:09d}"


def _topic_role(topic: str) -> str | None:
    """Which of our topics ``topic`` is (a namespaced recording ``/ns/demos/trajectory`` counts)."""
    for name in _TYPES:
        if topic == name or topic.endswith(name):
            return name
    return None


def _demo_key(role: str, msg: Any, name: str, where: str) -> str:
    """The key of a demo message after checking its contents, or BagMessageError."""
    try:
        key = f"{name}/{_stamp_key(msg)}"
        if role == DEMO_TOPIC:
            joint_trajectory_arrays(msg, list(msg.joint_names))
        elif role == SKETCH_TOPIC:
            path_points(msg)
        else:
            point_stamped_array(msg)
    except (AdapterError, AttributeError, TypeError) as err:  # a malformed message of the right type
        raise BagMessageError(name, f"{where}: invalid {_KINDS[role]} demo: {err}; skipped") from err
    return key


def _expected_hashes(reader: Any) -> Counter[tuple[str, str]] | None:
    """``(topic, sha256)`` of every message the writer stored, or None for a bag without them."""
    custom = {}
    for sub in reader.readers:
        storage = getattr(sub, "storage", sub)  # rosbags >= 0.11 wraps the directory reader
        custom.update(getattr(getattr(storage, "metadata", None), "custom", None) or {})
    if _HASH_KEY not in custom:
        return None
    pairs = [line.split(" ", 1) for line in str(custom[_HASH_KEY]).splitlines() if line.strip()]
    return Counter((p[0], p[1]) for p in pairs if len(p) == 2)


def _read_messages(bag: Path, name: str) -> tuple[list[BagDemo], list[BagMessageError]]:
    """Demos and skipped messages of one closed bag; CorruptBagError for bag-level problems."""
    demos: list[BagDemo] = []
    skipped: list[BagMessageError] = []
    keys: Counter[str] = Counter()
    scene: Any = None
    scene_error = ""
    joint_state: Any = None
    with AnyReader([bag], default_typestore=typestore()) as reader:
        expected_hashes = _expected_hashes(reader)
        expected_count = reader.message_count
        if expected_count == 0:
            raise CorruptBagError(name, "the bag is empty (0 messages); skipped")
        count = 0
        for connection, log_time, raw in reader.messages():
            count += 1
            where = f"{connection.topic} at {log_time} ns"
            if expected_hashes is not None:
                digest = (connection.topic, hashlib.sha256(bytes(raw)).hexdigest())
                if expected_hashes[digest] <= 0:
                    raise CorruptBagError(name, f"checksum mismatch on {where}: the data is corrupt; skipped")
                expected_hashes[digest] -= 1
            role = _topic_role(connection.topic)
            if role is None:
                continue
            if connection.msgtype != _TYPES[role]:
                reason = f"{where}: type {connection.msgtype}, expected {_TYPES[role]}; skipped"
                skipped.append(BagMessageError(name, reason))
                continue
            msg = reader.deserialize(raw, connection.msgtype)
            if role == JOINT_STATES_TOPIC:
                joint_state = msg
                continue
            if role == SCENE_TOPIC:
                try:
                    marker_array_obstacles(msg)
                    scene, scene_error = msg, ""
                except AdapterError as err:
                    scene, scene_error = None, str(err)
                    skipped.append(BagMessageError(name, f"{where}: invalid scene: {err}"))
                continue
            try:
                key = _demo_key(role, msg, name, where)
            except BagMessageError as err:
                skipped.append(err)
                continue
            if scene_error:
                reason = f"{where}: demo {key} skipped: the scene before it is invalid ({scene_error})"
                skipped.append(BagMessageError(name, reason))
                continue
            keys[key] += 1
            if keys[key] > 1:
                key = f"{key}#{keys[key]}"
            demos.append(
                BagDemo(key, bag, connection.topic, _KINDS[role], msg, scene, joint_state, int(log_time))
            )
        if count != expected_count:
            stored = f"metadata.yaml lists {expected_count} messages, the storage holds {count}"
            raise CorruptBagError(name, f"truncated: {stored}; skipped")
        if expected_hashes is not None and sum(expected_hashes.values()) > 0:
            raise CorruptBagError(name, "truncated: messages recorded in the checksums are missing; skipped")
    return demos, skipped


def read_bag(bag: Path, name: str) -> tuple[list[BagDemo], list[BagMessageError]]:
    """The demos of one bag directory (as :func:`find_bags` lists it), in log-time order, and the
    messages skipped in it (wrong type, malformed, after an invalid scene).

    Raises:
        CorruptBagError: the bag as a whole is unusable (left by an interrupted writer, never
            closed, unreadable, empty, truncated, a checksum mismatch): none of its demos count.
        BagError: a readable bag without a single demonstration message.
    """
    if bag.name.startswith(PARTIAL_PREFIX):
        raise CorruptBagError(name, "incomplete bag left by an interrupted writer (crash mid-write); skipped")
    if not (bag / "metadata.yaml").exists():
        try:
            unclosed = _storage_files(bag)
        except OSError as err:
            raise CorruptBagError(name, f"unreadable directory: {err}") from err
        storage = unclosed[0].name if unclosed else "its storage"
        raise CorruptBagError(
            name, f"no metadata.yaml next to {storage} (the writer never closed the bag); skipped"
        )
    try:
        demos, skipped = _read_messages(bag, name)
    except BagError:
        raise
    except Exception as err:  # noqa: BLE001 - rosbags, sqlite3, mcap and YAML fail in many ways on a damaged bag
        raise CorruptBagError(name, f"unreadable ({type(err).__name__}: {err}); skipped") from err
    if not demos and not skipped:
        raise BagError(name, f"no demonstration messages ({', '.join(_KINDS)} topics)")
    return demos, skipped


def read_demo_bags(path: str | os.PathLike[str]) -> tuple[list[BagDemo], list[BagError]]:
    """Every demo message in the bag at ``path`` or in all bags below it, plus what went wrong.

    Returns:
        ``(demos, errors)``: demos in bag order (bag names sorted), then log-time order within a
        bag; errors sorted by their text: the ``BagError`` of ``path`` itself (no demos at all),
        one ``CorruptBagError`` / ``BagError`` per bag that contributes no demos, one
        ``BagMessageError`` per message skipped inside an otherwise good bag.  Never raises for
        bad data: a damaged bag costs only its own demos.
    """
    try:
        bags = find_bags(path)
    except BagError as err:
        return [], [err]
    demos: list[BagDemo] = []
    errors: list[BagError] = []
    for bag, name in bags:
        try:
            found, skipped = read_bag(bag, name)
        except BagError as err:
            errors.append(err)
            continue
        demos.extend(found)
        errors.extend(skipped)
    return demos, sorted(errors, key=str)
