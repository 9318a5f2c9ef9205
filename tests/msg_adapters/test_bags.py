"""Demo bags (mcap + sqlite3), crash leftovers, demo adapters and the sample bags (no ROS graph).

``msg_adapters.bags``, ``msg_adapters.bag_demos`` and ``msg_adapters.demos``.  Demos are segmented
from synthetic streams (``tests/streams.py``) with sensor noise from the seeded ``rng`` fixture.
Bags are written into ``tmp_path``.
"""

from __future__ import annotations

import os
import pickle
import shutil
import sqlite3
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from dlmioc_ros.learning import GraspPointDemo, JointTrajectoryDemo, LearningError, SketchDemo
from dlmioc_ros.planning.scene import GraspObject, PositionGoal, Sphere
from dlmioc_ros.recording import DemoSegmenter, RecordedDemo, RecordingError
from msg_adapters.bags import (
    DEMO_TOPIC,
    JOINT_STATES_TOPIC,
    DemoBagWriter,
    demo_to_joint_trajectory,
    find_bags,
    read_bag,
    read_demo_bags,
    typestore,
)
from dlmioc_ros.robot import default_lwr_model
from msg_adapters import (
    AdapterError,
    BagError,
    BagMessageError,
    CorruptBagError,
    demo_key,
    grasp_demo,
    joint_trajectory_arrays,
    joint_trajectory_demo,
    marker_array_obstacles,
    point_to_point_stamped,
    points_to_path,
    positions_to_joint_state,
    rclpy_types,
    rosbags_types,
    sketch_demo,
    trajectory_to_joint_trajectory,
)
from streams import NAMES, two_moves

ROOT = Path(__file__).resolve().parents[2]
TYPES = rosbags_types(typestore())


@pytest.fixture(scope="module")
def model():
    return default_lwr_model()


# -- bags ---------------------------------------------------------------------------------------


def recorded(rng: np.random.Generator) -> list[RecordedDemo]:
    seg = DemoSegmenter(NAMES)
    return [
        d
        for k, (t, q) in enumerate(two_moves().samples(rng, noise=1e-4))
        if (d := seg.feed(t, q, stamp_ns=1_700_000_000 * 10**9 + k * 10_000_000)) is not None
    ]


SPHERE = Sphere(np.array([0.5, 0.1, 0.4]), 0.07)


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_bag_round_trip(tmp_path: Path, rng: np.random.Generator, storage: str) -> None:
    demos = recorded(rng)
    writer = DemoBagWriter(tmp_path / "session", storage=storage)
    assert writer.next_index() == 1
    paths = [writer.write(demos[0], obstacles=(SPHERE,)), writer.write(demos[1])]
    assert [p.name for p in paths] == ["demo_0001", "demo_0002"]
    assert (paths[0] / f"demo_0001.{'mcap' if storage == 'mcap' else 'db3'}").is_file()
    assert not [p for p in (tmp_path / "session").iterdir() if p.name.startswith(".")]

    read, errors = read_demo_bags(tmp_path)
    assert errors == []
    assert [r.key for r in read] == [f"session/demo_0001/{demos[0].key}", f"session/demo_0002/{demos[1].key}"]
    for bag_demo, demo in zip(read, demos):
        assert bag_demo.kind == "trajectory" and bag_demo.topic == DEMO_TOPIC
        times, positions = joint_trajectory_arrays(bag_demo.message, NAMES)
        np.testing.assert_array_equal(positions, demo.positions)
        np.testing.assert_allclose(times, demo.times, atol=1e-9)
        assert demo_key(bag_demo.message) == demo.key
    (sphere,) = marker_array_obstacles(read[0].scene)
    np.testing.assert_allclose(sphere.center, SPHERE.center) and sphere.radius == pytest.approx(SPHERE.radius)
    assert read[1].scene is None  # unknown scene: no /scene message

    # one bag directory, or its storage file, works as well
    single, errors = read_demo_bags(paths[1])
    assert errors == [] and [r.key for r in single] == [f"demo_0002/{demos[1].key}"]
    storage_file = next(p for p in paths[1].iterdir() if p.suffix in (".mcap", ".db3"))
    assert [r.key for r in read_demo_bags(storage_file)[0]] == [f"demo_0002/{demos[1].key}"]


def test_published_and_bagged_messages_agree(rng: np.random.Generator) -> None:
    demo = recorded(rng)[0]
    ours = demo_to_joint_trajectory(demo, TYPES)
    theirs = demo_to_joint_trajectory(demo, rclpy_types())
    assert (theirs.header.stamp.sec, theirs.header.stamp.nanosec) == (
        ours.header.stamp.sec,
        ours.header.stamp.nanosec,
    )
    for a, b in zip(ours.points, theirs.points):
        np.testing.assert_array_equal(a.positions, np.asarray(b.positions))
        assert (a.time_from_start.sec, a.time_from_start.nanosec) == (
            b.time_from_start.sec,
            b.time_from_start.nanosec,
        )


def test_numbering_resumes_after_existing_and_partial_bags(tmp_path: Path, rng: np.random.Generator) -> None:
    demos = recorded(rng)
    DemoBagWriter(tmp_path).write(demos[0])
    (tmp_path / ".partial-demo_0002-123-abcdef01").mkdir()
    (tmp_path / "demo_0007_notes").mkdir()  # not ours: ignored... but also not a number clash
    writer = DemoBagWriter(tmp_path)
    assert writer.next_index() == 3
    assert writer.write(demos[1]).name == "demo_0003"


def test_writer_rejects_bad_arguments(tmp_path: Path, rng: np.random.Generator) -> None:
    with pytest.raises(RecordingError, match="storage must be one of"):
        DemoBagWriter(tmp_path, storage="bag")
    (tmp_path / "file").write_text("x")
    with pytest.raises(RecordingError, match="cannot create"):
        DemoBagWriter(tmp_path / "file" / "sub")
    writer = DemoBagWriter(tmp_path / "ok")
    with pytest.raises(RecordingError, match="unknown demo bag topic"):
        writer.write_messages([("/other", None, 0)])
    rclpy_msg = demo_to_joint_trajectory(recorded(rng)[0], rclpy_types())
    with pytest.raises(RecordingError, match="needs a rosbags"):
        writer.write_messages([(DEMO_TOPIC, rclpy_msg, 0)])
    assert list((tmp_path / "ok").iterdir()) == []


def _storage_file(bag: Path) -> Path:
    return next(p for p in bag.iterdir() if p.suffix in (".mcap", ".db3"))


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_damaged_bags_are_reported_and_skipped(
    tmp_path: Path, rng: np.random.Generator, storage: str
) -> None:
    demos = recorded(rng)
    writer = DemoBagWriter(tmp_path, storage=storage)
    bags = [writer.write(demos[k % 2], obstacles=(SPHERE,)) for k in range(6)]
    # 1: truncated storage file
    data = _storage_file(bags[1]).read_bytes()
    _storage_file(bags[1]).write_bytes(data[: len(data) // 2])
    # 2: payload changed behind the checksum (bytes flipped in the middle of the file / in the table)
    if storage == "mcap":
        raw = bytearray(_storage_file(bags[2]).read_bytes())
        for k in range(len(raw) // 2, len(raw) // 2 + 8):
            raw[k] ^= 0x55
        _storage_file(bags[2]).write_bytes(bytes(raw))
    else:
        with sqlite3.connect(_storage_file(bags[2])) as db:
            row_id, payload = db.execute(
                "SELECT id, data FROM messages ORDER BY timestamp DESC LIMIT 1"
            ).fetchone()
            payload = bytearray(payload)
            payload[-20] ^= 0x01
            db.execute("UPDATE messages SET data = ? WHERE id = ?", (bytes(payload), row_id))
    # 3: metadata.yaml missing (a bag whose writer never closed it)
    (bags[3] / "metadata.yaml").unlink()
    # 4: garbage metadata
    (bags[4] / "metadata.yaml").write_text("rosbag2_bagfile_information: [1, 2\n")
    # 5: storage file gone
    _storage_file(bags[5]).unlink()

    read, errors = read_demo_bags(tmp_path)
    assert [r.bag.name for r in read] == ["demo_0001"]
    assert len(errors) == 5, errors
    for bag, error in zip(bags[1:], errors):
        assert isinstance(error, CorruptBagError) and error.bag == bag.name, error
        assert str(error) == f"{bag.name}: {error.reason}" and "\n" not in str(error)
        assert error.reason.endswith("; skipped")
        # the one-bag reader raises what the tolerant one reports
        with pytest.raises(CorruptBagError) as raised:
            read_bag(bag, bag.name)
        assert str(raised.value) == str(error)
    assert "checksum mismatch" in errors[1].reason or storage == "mcap"  # mcap may also fail its own CRC
    assert (
        "no metadata.yaml" in errors[2].reason
        and "YAML" in errors[3].reason
        and "missing" in errors[4].reason
    )


def test_empty_missing_and_bagless_paths(tmp_path: Path) -> None:
    from rosbags.rosbag2 import Writer

    with Writer(tmp_path / "bags" / "empty", version=9) as writer:
        writer.add_connection(DEMO_TOPIC, "trajectory_msgs/msg/JointTrajectory", typestore=typestore())
    read, errors = read_demo_bags(tmp_path / "bags")
    assert read == [] and len(errors) == 1 and isinstance(errors[0], CorruptBagError)
    assert errors[0].bag == "empty" and "empty (0 messages)" in errors[0].reason
    read, (error,) = read_demo_bags(tmp_path / "nope")
    assert read == [] and type(error) is BagError
    assert str(error) == f"{tmp_path / 'nope'}: no such file or directory"
    with pytest.raises(BagError, match="no such file or directory"):
        find_bags(tmp_path / "nope")
    (tmp_path / "plain").mkdir()
    (error,) = read_demo_bags(tmp_path / "plain")[1]
    assert type(error) is BagError and str(error) == f"{tmp_path / 'plain'}: no rosbag2 directories found"
    (tmp_path / "notes.txt").write_text("x")
    (error,) = read_demo_bags(tmp_path / "notes.txt")[1]
    assert type(error) is BagError and "not a rosbag2 directory" in error.reason
    # every bag error is an AdapterError (so a DlmiocError and a ValueError) and survives pickling
    assert isinstance(error, AdapterError) and isinstance(error, ValueError)
    assert str(pickle.loads(pickle.dumps(error))) == str(error)


def test_bad_messages_inside_a_good_bag_are_skipped_alone(tmp_path: Path, rng: np.random.Generator) -> None:
    demo = recorded(rng)[0]
    good = demo_to_joint_trajectory(demo, TYPES)
    bad = demo_to_joint_trajectory(demo, TYPES)
    bad.points[3].positions = np.array([np.nan, 0.0, 0.0])
    bad.header.stamp = TYPES.Time(sec=5, nanosec=7)
    writer = DemoBagWriter(tmp_path)
    writer.write_messages([(DEMO_TOPIC, bad, 1), (DEMO_TOPIC, good, 2)])
    read, errors = read_demo_bags(tmp_path)
    assert [r.key for r in read] == [f"demo_0001/{demo.key}"]
    (error,) = errors
    assert isinstance(error, BagMessageError) and error.bag == "demo_0001"
    assert str(error).startswith("demo_0001: /demos/trajectory at 1 ns: invalid trajectory demo")
    assert "NaN" in error.reason and error.reason.endswith("; skipped")
    found, skipped = read_bag(tmp_path / "demo_0001", "demo_0001")
    assert [r.key for r in found] == [r.key for r in read] and [str(e) for e in skipped] == [str(error)]
    # a readable bag without a single demo message is reported too, but it is not corrupt
    joint_state = positions_to_joint_state(np.zeros(3), NAMES, TYPES, stamp=1.0)
    writer.write_messages([(JOINT_STATES_TOPIC, joint_state, 1)])
    read, (error,) = read_demo_bags(tmp_path / "demo_0002")
    assert read == [] and type(error) is BagError and "no demonstration messages" in str(error)


def test_recorded_with_ros2_bag_style_topics(tmp_path: Path, model) -> None:
    """A namespaced bag with sketches, grasp points and joint states (no checksums) reads too."""
    from rosbags.rosbag2 import StoragePlugin, Writer

    store = typestore()
    q0 = np.array(model.default_posture)
    joint_state = positions_to_joint_state(q0, model.joint_names, TYPES, stamp=1.0)
    sketch = points_to_path(
        np.array([[0.6, 0.0, 0.5], [0.6, 0.2, 0.5], [0.5, 0.3, 0.4]]), "world", TYPES, stamp=2.0
    )
    grasp = point_to_point_stamped(np.array([0.5, 0.3, 0.4]), "world", TYPES, stamp=3.0)
    duplicate = point_to_point_stamped(np.array([0.5, 0.3, 0.45]), "world", TYPES, stamp=3.0)
    entries = [
        ("/robot/joint_states", joint_state, "sensor_msgs/msg/JointState"),
        ("/robot/demos/sketch", sketch, "nav_msgs/msg/Path"),
        ("/robot/demos/grasp", grasp, "geometry_msgs/msg/PointStamped"),
        ("/robot/demos/grasp", duplicate, "geometry_msgs/msg/PointStamped"),
    ]
    with Writer(tmp_path / "rec", version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        conns = {}
        for k, (topic, msg, typename) in enumerate(entries):
            if topic not in conns:
                conns[topic] = writer.add_connection(topic, typename, typestore=store)
            writer.write(conns[topic], 10 + k, bytes(store.serialize_cdr(msg, typename)))
    read, errors = read_demo_bags(tmp_path / "rec")
    assert errors == []
    assert [(r.kind, r.key) for r in read] == [
        ("sketch", "rec/2.000000000"),
        ("grasp", "rec/3.000000000"),
        ("grasp", "rec/3.000000000#2"),
    ]
    assert all(r.joint_state is not None and r.scene is None for r in read)
    demo = sketch_demo(read[0].message, np.asarray(read[0].joint_state.position), model, label=read[0].key)
    assert isinstance(demo, SketchDemo) and demo.label == "rec/2.000000000"


# -- crash mid-write ---------------------------------------------------------------------------

_CRASH = textwrap.dedent("""
    import os, signal, sys
    import numpy as np
    from rosbags.rosbag2 import Writer
    from dlmioc_ros.recording import RecordedDemo
    from msg_adapters.bags import DemoBagWriter
    import msg_adapters.bags as bags

    where = sys.argv[2]
    demo = RecordedDemo(start_ns=42 * 10**9, times=np.linspace(0, 1, 20), positions=np.ones((20, 3)),
                        joint_names=("j1", "j2", "j3"), raw_samples=20)
    kill = lambda *a, **k: os.kill(os.getpid(), signal.SIGKILL)
    if where == "mid_bag":  # killed while the storage is open: no metadata.yaml, no index
        original = Writer.write
        def write(self, *args):
            original(self, *args)
            kill()
        Writer.write = write
    else:  # killed after the bag was closed but before it was moved into place
        bags.DemoBagWriter._claim = kill
    DemoBagWriter(sys.argv[1], storage=sys.argv[3]).write(demo, obstacles=())
""")


@pytest.mark.slow
@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_crash_mid_write_loses_only_the_unfinished_demo(
    tmp_path: Path, rng: np.random.Generator, storage: str
) -> None:
    demos = recorded(rng)
    writer = DemoBagWriter(tmp_path, storage=storage)
    done = [writer.write(demos[k % 2]) for k in range(3)]
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    for where in ("mid_bag", "before_rename"):
        proc = subprocess.run(
            [sys.executable, "-c", _CRASH, str(tmp_path), where, storage],
            env=env,
            capture_output=True,
            text=True,
            timeout=60,
        )
        assert proc.returncode == -9, proc.stderr
    partial = sorted(p.name for p in tmp_path.iterdir() if p.name.startswith(".partial-"))
    assert [p.split("-")[1] for p in partial] == ["demo_0004", "demo_0005"]

    read, errors = read_demo_bags(tmp_path)
    assert [r.bag for r in read] == done
    for r, k in zip(read, range(3)):
        np.testing.assert_array_equal(joint_trajectory_arrays(r.message, NAMES)[1], demos[k % 2].positions)
    assert len(errors) == 2
    assert all(isinstance(e, CorruptBagError) and "interrupted writer" in e.reason for e in errors)
    assert sorted(e.bag for e in errors) == partial
    # a restarted writer does not reuse the numbers of the partial bags
    assert writer.write(demos[0]).name == "demo_0006"
    shutil.rmtree(tmp_path / partial[0])
    assert len(read_demo_bags(tmp_path)[0]) == 4


def test_find_bags_does_not_descend_into_bags(tmp_path: Path, rng: np.random.Generator) -> None:
    writer = DemoBagWriter(tmp_path / "a" / "b")
    writer.write(recorded(rng)[0])
    assert [(p.name, name) for p, name in find_bags(tmp_path)] == [("demo_0001", "a/b/demo_0001")]


# -- demo adapters -----------------------------------------------------------------------------


def _trajectory(model, rng: np.random.Generator, types, *, names=None, stamp=(1_700_000_000, 5)):
    q = np.linspace(model.default_posture, np.asarray(model.default_posture) + 0.3, 12)
    names = list(names or model.joint_names)
    order = [model.joint_names.index(n) if n in model.joint_names else None for n in names]
    columns = np.stack([q[:, i] if i is not None else rng.normal(size=12) for i in order], axis=1)
    return q, trajectory_to_joint_trajectory(
        columns, 0.1, names, types, stamp=types.Time(sec=stamp[0], nanosec=stamp[1])
    )


@pytest.mark.parametrize("flavor", ["rclpy", "rosbags"])
def test_joint_trajectory_demo(model, rng: np.random.Generator, flavor: str) -> None:
    types = rclpy_types() if flavor == "rclpy" else TYPES
    names = list(reversed(model.joint_names)) + ["gripper_joint"]
    q, msg = _trajectory(model, rng, types, names=names)
    demo = joint_trajectory_demo(msg, model, obstacles=(SPHERE,))
    assert isinstance(demo, JointTrajectoryDemo) and demo.joint_names == model.joint_names
    np.testing.assert_allclose(demo.positions, q)
    np.testing.assert_allclose(demo.context.q_start, q[0])
    assert isinstance(demo.context.goal, PositionGoal)
    np.testing.assert_allclose(demo.context.goal.position, model.end_effector_positions(q[-1])[0])
    assert demo.context.obstacles == (SPHERE,)
    assert demo.label == "1700000000.000000005" == demo_key(msg)
    assert demo_key(msg, bag="session/demo_0001") == "session/demo_0001/1700000000.000000005"
    assert joint_trajectory_demo(msg, model, label="mine").label == "mine"


def test_joint_trajectory_demo_rejects_bad_input(model, rng: np.random.Generator) -> None:
    _, msg = _trajectory(model, rng, TYPES, names=model.joint_names[:-1])
    with pytest.raises(AdapterError, match=r"lacks joints \['lwr_a7_joint'\]"):
        joint_trajectory_demo(msg, model)
    q = np.tile(np.asarray(model.default_posture), (3, 1))
    q[1, 0] = 3.5  # beyond the a1 limit of 2.97 rad
    far = trajectory_to_joint_trajectory(q, 0.1, model.joint_names, TYPES)
    with pytest.raises(LearningError, match="outside the joint limits of lwr_a1_joint"):
        joint_trajectory_demo(far, model)
    one = trajectory_to_joint_trajectory(q[:1], 0.1, model.joint_names, TYPES)
    with pytest.raises(LearningError, match="at least 2 points"):
        joint_trajectory_demo(one, model)


def test_sketch_and_grasp_demos(model) -> None:
    q0 = np.asarray(model.default_posture)
    points = np.array([[0.7, 0.0, 0.5], [0.65, 0.1, 0.45], [0.6, 0.2, 0.4]])
    path = points_to_path(points, "world", TYPES, stamp=12.5)
    demo = sketch_demo(path, q0, model, obstacles=(SPHERE,), expected_frame="world")
    assert isinstance(demo, SketchDemo) and demo.label == "12.500000000"
    np.testing.assert_allclose(demo.context.goal.position, points[-1])
    with pytest.raises(AdapterError, match="q_start has shape"):
        sketch_demo(path, q0[:3], model)
    with pytest.raises(AdapterError, match="frame_id is 'world', expected 'map'"):
        sketch_demo(path, q0, model, expected_frame="map")
    with pytest.raises(
        AdapterError, match=r"joint limits \(tolerance 0.05 rad\) for joints \['lwr_a2_joint'\]"
    ):
        sketch_demo(path, q0 + np.array([0, 3, 0, 0, 0, 0, 0]), model)

    bottle = GraspObject(
        base=[0.6, 0.2, 0.0],
        axis=[0, 0, 1],
        height=0.25,
        profile_heights=[0, 0.1, 0.2, 0.25],
        profile_radii=[0.04, 0.04, 0.02, 0.015],
        center_of_mass_height=0.1,
    )
    point = point_to_point_stamped(np.array([0.6, 0.2, 0.12]), "world", TYPES, stamp=3.0)
    grasp = grasp_demo(point, q0, model, grasp_object=bottle)
    assert (
        isinstance(grasp, GraspPointDemo)
        and grasp.context.goal is None
        and grasp.context.grasp_object is bottle
    )
    with pytest.raises(AdapterError, match="grasp_object must be a GraspObject"):
        grasp_demo(point, q0, model, grasp_object="bottle")  # type: ignore[arg-type]


def test_demo_key_rejects_bad_stamps() -> None:
    msg = trajectory_to_joint_trajectory(np.zeros((2, 1)), 0.1, ["a"], TYPES)
    msg.header.stamp = TYPES.Time(sec=1, nanosec=2_000_000_000)
    with pytest.raises(AdapterError, match="nanosec must be in"):
        demo_key(msg)


# -- the sample bags ---------------------------------------------------------------------------


def test_sample_bags_read_back_as_demos(model) -> None:
    read, errors = read_demo_bags(ROOT / "bags" / "sample")
    assert errors == [] and len(read) == 10
    for bag_demo in read:
        obstacles = marker_array_obstacles(bag_demo.scene)
        demo = joint_trajectory_demo(bag_demo.message, model, obstacles=obstacles, label=bag_demo.key)
        assert demo.positions.shape[0] >= 100 and demo.label.startswith("demo_")
    assert sum(bool(marker_array_obstacles(b.scene)) for b in read) == 5
    teacher = (ROOT / "bags" / "sample" / "TEACHER.md").read_text()
    assert "`joint_velocity/lwr_a1_joint` | 0.8 |" in teacher and "seed 7" in teacher
    size = sum(f.stat().st_size for f in (ROOT / "bags" / "sample").rglob("*") if f.is_file())
    assert size < 2_000_000


@pytest.mark.slow
def test_sample_bag_script_runs(tmp_path: Path) -> None:
    script = ROOT / "bags" / "make_sample_bags.py"
    done = subprocess.run(
        [sys.executable, str(script), "--out", str(tmp_path), "--contexts", "2", "--seed", "3"],
        env=dict(os.environ, PYTHONPATH=str(ROOT)),
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 0, done.stderr
    read, errors = read_demo_bags(tmp_path)
    assert errors == [] and len(read) == 2
    assert "--contexts 2 --seed 3" in (tmp_path / "TEACHER.md").read_text()
