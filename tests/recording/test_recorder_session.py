"""The demo recorder's rules without ROS (dlmioc_ros.recording.recorder_session).

Streams come from ``tests/streams.py`` (three joints, 100 Hz, stamps from T0); the bag writer and
the announcement are recording fakes, and warnings are throttled on a fake clock.
"""

from __future__ import annotations

import datetime
import threading
from dataclasses import fields
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest

from dlmioc_ros.recording import OPTION_RANGES, RecordedDemo, RecordingError, SegmenterOptions
from dlmioc_ros.recording.recorder_session import (
    BAG_STORAGES,
    LIMIT_TOLERANCE,
    MESSAGE_DROPS,
    RECORDER_OPTIONS,
    SEGMENTER_OPTIONS,
    WARN_PERIOD,
    RecorderConfig,
    RecorderSession,
    joint_state_drop_reason,
)
from msg_adapters.bags import STORAGES
from streams import NAMES, Stream

DEFAULTS = {spec.name: spec.default for spec in RECORDER_OPTIONS}
LOWER, UPPER = np.full(3, -1.0), np.full(3, 1.0)
FAST = {"rest_duration": 0.3, "pre_roll": 0.1, "post_roll": 0.1, "max_gap": 1.0}


class Log:
    def __init__(self) -> None:
        self.lines: list[tuple[str, str]] = []

    def info(self, message: str) -> None:
        self.lines.append(("info", message))

    def warning(self, message: str) -> None:
        self.lines.append(("warning", message))

    def error(self, message: str) -> None:
        self.lines.append(("error", message))

    def of(self, level: str) -> list[str]:
        return [text for lvl, text in self.lines if lvl == level]


class Recorder:
    """A session with a fake bag writer (paths ``bag_<n>``) and announcer, on a fake clock."""

    def __init__(self, tmp_path: Path, **options: Any) -> None:
        self.now = 0.0
        self.log = Log()
        self.written: list[tuple[str, Any]] = []
        self.announced: list[str] = []
        self.fail_writes = False
        self.stamp_ns = 1_700_000_000 * 10**9
        self.config = RecorderConfig.from_values({**DEFAULTS, **FAST, "output_dir": str(tmp_path), **options})
        self.session = RecorderSession(
            NAMES,
            LOWER,
            UPPER,
            self.config,
            write=self.write,
            announce=self.announced_demo,
            log=self.log,
            clock=lambda: self.now,
        )

    def write(self, demo: RecordedDemo, obstacles: Any) -> Path:
        if self.fail_writes:
            raise RecordingError("disk full")
        self.written.append((demo.key, obstacles))
        return Path(f"bag_{len(self.written)}")

    def announced_demo(self, demo: RecordedDemo) -> None:
        self.announced.append(demo.key)

    def feed(self, stream: Stream) -> int:
        """Every sample, stamped on from the last one fed (10 ms apart); how many demos they finished."""
        finished = 0
        for _, q in stream.samples():
            self.stamp_ns += 10**7
            finished += self.session.feed(q, self.stamp_ns, 0)
        return finished


Q1 = (0.5, 0.3, -0.2)


def one_move(q0: tuple[float, ...] = (0.0, 0.0, 0.0), q1: tuple[float, ...] = Q1) -> Stream:
    """Rest, a 0.8 s move, rest: one automatic demo."""
    return Stream(q0).rest(0.6).move(q1, 0.8).rest(0.6)


# -- options and config --------------------------------------------------------------------------


def test_the_options_declare_every_setting_once() -> None:
    assert BAG_STORAGES == STORAGES  # the writer's storages
    by_name = {spec.name: spec for spec in SEGMENTER_OPTIONS}
    assert list(by_name) == [f.name for f in fields(SegmenterOptions)]
    defaults = SegmenterOptions()
    for name, spec in by_name.items():
        assert spec.default == getattr(defaults, name) and not spec.read_only
        assert (spec.low, spec.high) == OPTION_RANGES.get(name, (None, None))
    own = [spec for spec in RECORDER_OPTIONS if spec.name not in by_name]
    assert [spec.name for spec in own] == ["output_dir", "storage", "status_period", "world_frame"]
    assert all(spec.read_only for spec in own)


def test_the_config_reads_defaults_and_names_bad_values(tmp_path: Path) -> None:
    now = datetime.datetime(2025, 3, 4, 5, 6, 7)
    config = RecorderConfig.from_values(DEFAULTS, now=now)
    assert config.output_dir == Path("~/.dlmioc_ros/demos/20250304-050607").expanduser()
    assert (config.storage, config.status_period, config.world_frame) == ("mcap", 1.0, "world")
    assert config.segmenter == SegmenterOptions()
    with pytest.raises(RecordingError, match=r"parameter storage must be one of \['mcap', 'sqlite3'\]"):
        RecorderConfig.from_values({**DEFAULTS, "storage": "zip"})
    with pytest.raises(RecordingError, match="world_frame must not be empty"):
        RecorderConfig.from_values({**DEFAULTS, "world_frame": " "})
    with pytest.raises(RecordingError, match=r"rest_speed \(0.5\) must be below move_speed \(0.1\)"):
        RecorderConfig.from_values({**DEFAULTS, "rest_speed": 0.5, "move_speed": 0.1})
    with pytest.raises(RecordingError, match="status_period"):
        RecorderConfig.from_values({**DEFAULTS, "status_period": float("nan")})


# -- joint states ----------------------------------------------------------------------------------


def test_unreadable_joint_states_are_classified() -> None:
    def msg(names: list[str], position: list[float], velocity: list[float] = ()) -> SimpleNamespace:
        return SimpleNamespace(name=names, position=position, velocity=list(velocity), effort=[])

    names = list(NAMES)
    assert joint_state_drop_reason(msg(names[:2], [0.0, 0.0]), NAMES) == "missing_joints"
    assert joint_state_drop_reason(msg(names, [0.0, 0.0]), NAMES) == "wrong_length"
    assert joint_state_drop_reason(msg(names, [0.0] * 3, [0.0]), NAMES) == "wrong_length"
    assert joint_state_drop_reason(msg(names, [0.0, float("nan"), 0.0]), NAMES) == "non_finite"
    assert joint_state_drop_reason(SimpleNamespace(name=names), NAMES) == "malformed"
    assert set(MESSAGE_DROPS) >= {"missing_joints", "wrong_length", "non_finite", "malformed"}


def test_out_of_limit_samples_are_dropped_counted_and_warned_about_at_most_every_warn_period(
    tmp_path: Path,
) -> None:
    rec = Recorder(tmp_path)
    session = rec.session
    inside = np.array([0.0, UPPER[1] + 0.9 * LIMIT_TOLERANCE, 0.0])  # within the tolerance: kept
    outside = np.array([0.0, 0.0, LOWER[2] - 0.1])
    assert not session.feed(inside, 10**9, 0)
    assert session.segmenter.samples_accepted == 1
    assert not session.feed(outside, 2 * 10**9, 0)
    rec.now += WARN_PERIOD / 2
    assert not session.feed(outside, 3 * 10**9, 0)  # counted, not warned about again yet
    assert session.dropped["out_of_limits"] == 2 and session.segmenter.samples_accepted == 1
    warnings = rec.log.of("warning")
    assert len(warnings) == 1 and "dropped a JointState (out_of_limits, 1 so far)" in warnings[0]
    assert "j3 = -1.1000 rad is 0.1000 rad beyond [-1.0000, 1.0000]" in warnings[0]
    rec.now += WARN_PERIOD / 2
    session.reject("non_finite", "NaN in position")  # another kind: its own throttle
    assert not session.feed(outside, 4 * 10**9, 0)
    assert [w.split(":")[0] for w in rec.log.of("warning")[1:]] == [
        "dropped a JointState (non_finite, 1 so far)",
        "dropped a JointState (out_of_limits, 3 so far)",
    ]
    assert session.status_values()["dropped/out_of_limits"] == 3


def test_a_stamp_of_zero_takes_the_receive_time(tmp_path: Path) -> None:
    rec = Recorder(tmp_path, auto_segment=False)
    assert rec.session.start()[0]
    for k, (_, q) in enumerate(Stream().move((0.5, 0.0, 0.0), 0.5).samples()):
        assert not rec.session.feed(q, 0, 5 * 10**9 + k * 10**7)
    success, message = rec.session.stop()
    assert success and message.endswith("; saved to bag_1")
    assert [key for key, _ in rec.written] == rec.announced == ["5.000000000"]


# -- demos, bags and announcements -------------------------------------------------------------------


def test_finished_demos_are_written_then_announced_in_order_with_their_scene(tmp_path: Path) -> None:
    rec = Recorder(tmp_path)
    session = rec.session
    assert rec.feed(one_move()) == 1  # queued, not written yet: the node's bag writer does that
    assert rec.written == [] and session.status_values()["pending_writes"] == 1
    session.set_scene(["sphere"])
    assert rec.feed(one_move(Q1, (0.0, 0.0, 0.0))) == 1
    session.save_pending()
    keys = [key for key, _ in rec.written]
    assert len(keys) == 2 and rec.announced == keys and keys == sorted(keys)
    assert [obstacles for _, obstacles in rec.written] == [None, ("sphere",)]  # the scene of its moment
    values = session.status_values()
    assert (values["demos_saved"], values["pending_writes"], values["last_bag"]) == (2, 0, "bag_2")
    assert any(line.startswith("demo 2 saved to bag_2 (key ") for line in rec.log.of("info"))
    assert session.status_level() == (0, "idle")


def test_a_demo_whose_bag_fails_is_not_announced_and_the_status_says_so(tmp_path: Path) -> None:
    rec = Recorder(tmp_path)
    rec.fail_writes = True
    rec.feed(one_move())
    rec.session.save_pending()
    assert rec.written == rec.announced == []
    assert rec.session.status_values()["write_failures"] == 1
    assert rec.session.status_level() == (2, "1 demos could not be saved; idle")
    assert "NOT saved (and not published): disk full" in rec.log.of("error")[0]

    def broken(demo: RecordedDemo) -> None:
        raise RuntimeError("context shut down")

    rec.fail_writes, rec.session._announce = False, broken
    rec.feed(one_move(Q1, (0.0, 0.0, 0.0)))
    rec.session.save_pending()  # saved, so counted as saved; the failure to announce is a warning
    assert len(rec.written) == 1 and rec.session.demos_saved == 1
    assert "but not published: context shut down" in rec.log.of("warning")[-1]


def test_stop_recording_returns_once_its_demo_and_those_before_it_are_saved(tmp_path: Path) -> None:
    rec = Recorder(tmp_path)
    session = rec.session
    assert rec.feed(one_move()) == 1  # an automatic demo waits for the bag writer
    assert session.start() == (True, "recording started")
    again = session.start()
    assert not again[0] and "already recording" in again[1]
    rec.feed(Stream(Q1).move((0.1, 0.1, 0.1), 0.5))
    success, message = session.stop()
    assert success and message.endswith("; saved to bag_2")
    assert len(rec.written) == 2 and rec.announced == [key for key, _ in rec.written]
    assert session.stop() == (False, "not recording")
    rec.fail_writes = True
    session.start()
    rec.feed(Stream((0.1, 0.1, 0.1)).move((0.2, 0.2, 0.2), 0.5))
    success, message = session.stop()
    assert not success and message.endswith(", but the bag could not be written (see the log)")


def test_closing_saves_a_manual_recording_but_not_an_unfinished_motion(tmp_path: Path) -> None:
    rec = Recorder(tmp_path)
    rec.session.start()
    rec.feed(Stream().move((0.5, 0.0, 0.0), 0.5))
    rec.session.close()
    assert len(rec.written) == 1 and len(rec.announced) == 1
    assert any(
        "stopping during a manual recording" in line and "saving it" in line for line in rec.log.of("info")
    )

    moving = Recorder(tmp_path)
    moving.feed(Stream().rest(0.6).move((0.5, 0.0, 0.0), 2.0).rest(0.0))
    assert moving.session.segmenter.state == "moving"
    moving.session.close()
    assert moving.written == [] and "never came to rest and is not saved" in moving.log.of("warning")[-1]


def test_two_threads_draining_the_queue_write_each_demo_once_in_order(tmp_path: Path) -> None:
    rec = Recorder(tmp_path)
    entered, release = threading.Event(), threading.Event()
    plain = rec.write

    def slow_write(demo: RecordedDemo, obstacles: Any) -> Path:
        entered.set()
        assert release.wait(10.0)
        return plain(demo, obstacles)

    rec.session._write = slow_write
    rec.feed(one_move())
    writer = threading.Thread(target=rec.session.save_pending)
    writer.start()
    assert entered.wait(10.0)  # the first drain is inside the first write
    rec.feed(one_move(Q1, (0.0, 0.0, 0.0)))
    second = threading.Thread(target=rec.session.save_pending)  # waits for the first drain
    second.start()
    release.set()
    writer.join(10.0)
    second.join(10.0)
    keys = [key for key, _ in rec.written]
    assert len(keys) == 2 and keys == sorted(keys) and rec.announced == keys
    assert rec.session.status_values()["pending_writes"] == 0


# -- scenes and options --------------------------------------------------------------------------------


def test_scene_frames_and_invalid_scenes(tmp_path: Path) -> None:
    rec = Recorder(tmp_path, world_frame="base")
    session = rec.session
    assert session.scene_frame(["", ""]) == "" and session.scene_frame([]) == ""
    assert session.scene_frame(["", "base"]) == "base"  # mixed: every marker must name the world frame
    assert session.scene_frame(["camera"]) == "base"
    session.reject_scene("frame 'camera'")
    assert (
        "keeping no scene" in rec.log.of("error")[0] and session.status_values()["scene_obstacles"] == "none"
    )
    session.set_scene(["a", "b"])
    session.reject_scene("frame 'camera'")
    assert "keeping the previous scene (2 obstacles)" in rec.log.of("error")[1]
    assert session.status_values()["scene_obstacles"] == 2 and session.bad_scenes == 2


def test_options_change_at_runtime_and_bad_ones_are_refused(tmp_path: Path) -> None:
    rec = Recorder(tmp_path)
    values = {spec.name: spec.default for spec in SEGMENTER_OPTIONS}
    rec.session.set_options({**values, "move_speed": 0.2})
    assert rec.session.segmenter.options.move_speed == 0.2
    with pytest.raises(RecordingError, match="must be below move_speed"):
        rec.session.set_options({**values, "rest_speed": 0.5})
    assert rec.session.segmenter.options.move_speed == 0.2
