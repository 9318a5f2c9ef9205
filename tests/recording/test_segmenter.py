"""Recording core (no ROS graph): segmentation, segmenter options, recorded demos, no rclpy.

Streams are synthetic (``tests/streams.py``): rest periods and quintic rest-to-rest moves sampled
at 100 Hz, optionally with sensor noise from the seeded ``rng`` fixture.  Demo bags and the demo
adapters are tested in ``tests/msg_adapters/test_bags.py``.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from dlmioc_ros.recording import (
    COUNTERS,
    DemoSegmenter,
    RecordedDemo,
    RecordingError,
    SegmenterOptions,
    resample_demo,
)
from streams import NAMES, T0, Stream, two_moves

ROOT = Path(__file__).resolve().parents[2]


def feed_all(seg: DemoSegmenter, samples) -> list[RecordedDemo]:
    return [d for t, q in samples if (d := seg.feed(t, q)) is not None]


# -- segmenter: automatic ----------------------------------------------------------------------


def test_auto_segmentation_cuts_rest_to_rest(rng: np.random.Generator) -> None:
    stream = two_moves()
    seg = DemoSegmenter(NAMES)
    demos = feed_all(seg, stream.samples(rng, noise=1e-4))
    assert len(demos) == 2
    opts = seg.options
    for demo, (start, end), target in zip(
        demos, zip(stream.marks[::2], stream.marks[1::2]), [(0.8, -0.4, 0.3), (0.0, 0.2, -0.5)]
    ):
        assert demo.trigger == "auto" and demo.joint_names == NAMES
        assert demo.times[0] == 0.0 and np.all(np.diff(demo.times) > 0)
        # starts pre_roll before the speed left rest_speed (a quintic needs ~0.1 s for that, plus
        # filter lag), ends post_roll after coming to rest
        assert start - opts.pre_roll <= demo.start_stamp <= start - opts.pre_roll + 0.15
        assert end - 0.1 <= demo.end_stamp - opts.post_roll <= end + 0.3
        np.testing.assert_allclose(demo.positions[-1], target, atol=2e-3)
        assert demo.raw_samples == demo.positions.shape[0] <= opts.max_points
        assert demo.key == f"{demo.start_ns // 10**9}.{demo.start_ns % 10**9:09d}"
    np.testing.assert_allclose(demos[0].positions[0], 0.0, atol=1e-3)
    np.testing.assert_allclose(demos[1].positions[0], (0.8, -0.4, 0.3), atol=2e-3)
    assert sum(seg.counts.values()) == 0 and seg.state == "idle"
    assert set(seg.counts) == set(COUNTERS)


def test_resampled_to_max_points_equidistant_along_the_path() -> None:
    seg = DemoSegmenter(NAMES, SegmenterOptions(max_points=40))
    (demo,) = feed_all(seg, Stream().rest(1.0).move((1.0, 0.5, -0.5), 2.0).rest(1.0).samples())
    assert demo.positions.shape == (40, 3) and demo.raw_samples > 200
    steps = np.linalg.norm(np.diff(demo.positions, axis=0), axis=1)
    np.testing.assert_allclose(steps, steps.mean(), rtol=0.02)
    assert np.all(np.diff(demo.times) > 0)
    np.testing.assert_allclose(demo.positions[-1], (1.0, 0.5, -0.5), atol=1e-9)


def test_resample_demo_keeps_short_and_handles_zero_length() -> None:
    t, q = np.arange(5.0), np.zeros((5, 2))
    t2, q2 = resample_demo(t, q, 10)
    np.testing.assert_array_equal(t2, t)
    t3, q3 = resample_demo(np.arange(20.0), np.zeros((20, 2)), 4)
    np.testing.assert_array_equal(t3, [0.0, 6.0, 13.0, 19.0])


@pytest.mark.parametrize(
    ("options", "counter"),
    [
        (dict(min_duration=2.0), "too_short"),
        (dict(min_path=5.0), "too_little_motion"),
    ],
)
def test_short_or_small_segments_are_rejected(options: dict, counter: str) -> None:
    seg = DemoSegmenter(NAMES, SegmenterOptions(**options))
    assert feed_all(seg, two_moves().samples()) == []
    assert seg.counts[counter] == 2
    events = seg.pop_events()
    assert [e.key for e in events] == [counter, counter] and "rejected" in events[0].text
    assert seg.pop_events() == []


def test_motion_slower_than_move_speed_is_not_a_demo() -> None:
    # peak speed of a quintic: 1.875 · distance / duration = 1.875 · 0.1 / 4 ≈ 0.047 rad/s < 0.1
    seg = DemoSegmenter(NAMES)
    assert feed_all(seg, Stream().rest(1.0).move((0.1, 0.0, 0.0), 4.0).rest(1.0).samples()) == []
    assert sum(seg.counts.values()) == 0
    seg2 = DemoSegmenter(NAMES, SegmenterOptions(move_speed=0.04, rest_speed=0.01, min_path=0.01))
    assert len(feed_all(seg2, Stream().rest(1.0).move((0.1, 0.0, 0.0), 4.0).rest(1.0).samples())) == 1


@pytest.mark.parametrize(("pause", "count"), [(0.3, 1), (0.8, 2)])
def test_a_pause_shorter_than_rest_duration_does_not_split(pause: float, count: int) -> None:
    stream = Stream().rest(1.0).move((0.5, 0.0, 0.0), 1.0).rest(pause).move((1.0, 0.3, 0.0), 1.0).rest(1.0)
    demos = feed_all(DemoSegmenter(NAMES, SegmenterOptions(rest_duration=0.5)), stream.samples())
    assert len(demos) == count
    np.testing.assert_allclose(demos[-1].positions[-1], (1.0, 0.3, 0.0), atol=1e-6)


def test_motion_under_way_at_start_up_is_not_cut_in_half() -> None:
    stream = Stream().move((0.5, 0.5, 0.0), 1.0).rest(1.0).move((0.0, 0.0, 0.0), 1.0).rest(1.0)
    stream.t, stream.q = stream.t[50:], stream.q[50:]  # start listening mid-motion
    seg = DemoSegmenter(NAMES)
    demos = feed_all(seg, stream.samples())
    assert len(demos) == 1
    np.testing.assert_allclose(demos[0].positions[0], (0.5, 0.5, 0.0), atol=1e-6)


def test_gap_aborts_the_segment_and_recording_resumes() -> None:
    stream = Stream().rest(1.0).move((0.5, 0.5, 0.0), 0.5)
    stream.gap(1.0).move((1.0, 0.5, 0.0), 0.5).rest(1.0).move((0.0, 0.0, 0.0), 1.0).rest(1.0)
    seg = DemoSegmenter(NAMES)
    demos = feed_all(seg, stream.samples())
    assert seg.counts["gap"] == 1
    assert len(demos) == 1  # only the motion after a full rest
    np.testing.assert_allclose(demos[0].positions[0], (1.0, 0.5, 0.0), atol=1e-6)
    assert any("aborted" in e.text and "gap" in e.text for e in seg.pop_events())


def test_nan_samples_are_dropped_and_counted() -> None:
    stream = two_moves()
    samples = list(stream.samples())
    for k in (50, 150, 160, 400):
        samples[k] = (samples[k][0], np.array([np.nan, 0.0, 0.0]))
    samples[200] = (float("nan"), samples[200][1])
    seg = DemoSegmenter(NAMES)
    demos = feed_all(seg, samples)
    assert len(demos) == 2 and seg.counts["non_finite"] == 5
    assert all(np.all(np.isfinite(d.positions)) for d in demos)


def test_time_going_backwards_or_repeating_is_dropped() -> None:
    samples = list(two_moves().samples())
    samples.insert(160, samples[159])  # duplicate stamp
    samples.insert(170, (samples[169][0] - 0.05, samples[169][1]))  # 50 ms back
    seg = DemoSegmenter(NAMES)
    demos = feed_all(seg, samples)
    assert len(demos) == 2 and seg.counts["time_not_increasing"] == 2
    assert all(np.all(np.diff(d.times) > 0) for d in demos)


def test_clock_reset_is_handled_like_a_gap() -> None:
    first = list(Stream().rest(1.0).move((0.5, 0.0, 0.0), 1.0).samples())[:-20]  # still moving
    second = [
        (t - 100.0, q)
        for t, q in Stream((0.5, 0.0, 0.0)).rest(1.0).move((0.0, 0.0, 0.0), 1.0).rest(1.0).samples()
    ]
    seg = DemoSegmenter(NAMES)
    demos = feed_all(seg, first + second)
    assert seg.counts["clock_reset"] == 1 and len(demos) == 1
    assert demos[0].start_stamp < T0


def test_segment_cap_aborts() -> None:
    seg = DemoSegmenter(NAMES, SegmenterOptions(max_samples=50))
    assert feed_all(seg, two_moves().samples()) == []
    assert seg.counts["too_many_samples"] == 2


def test_exact_stamps_are_kept() -> None:
    seg = DemoSegmenter(NAMES)
    demos = [
        d
        for k, (t, q) in enumerate(two_moves().samples())
        if (d := seg.feed(t, q, stamp_ns=1_700_000_000 * 10**9 + k * 10_000_000)) is not None
    ]
    assert all(d.start_ns % 10_000_000 == 0 for d in demos)
    assert demos[0].key.endswith("0000000") and len(demos[0].key.split(".")[1]) == 9


def test_wrong_sample_shape_is_a_programming_error() -> None:
    with pytest.raises(RecordingError, match=r"shape \(2,\), expected \(3,\)"):
        DemoSegmenter(NAMES).feed(0.0, np.zeros(2))


# -- segmenter: manual ----------------------------------------------------------------------


def test_manual_start_stop() -> None:
    seg = DemoSegmenter(NAMES, SegmenterOptions(auto_segment=False))
    samples = list(two_moves().samples())
    assert seg.stop() == (False, "not recording", None)
    assert feed_all(seg, samples[:50]) == []
    ok, message, _ = seg.start()
    assert ok and message == "recording started" and seg.state == "manual" and seg.recording
    assert seg.start().success is False
    assert feed_all(seg, samples[50:300]) == []
    assert seg.segment_samples == 250
    result = seg.stop()
    assert result.success and "250 samples" in result.message
    demo = result.demo
    assert demo.trigger == "manual" and demo.raw_samples == 250
    assert demo.start_stamp == pytest.approx(samples[50][0])
    assert feed_all(seg, samples[300:]) == []  # auto_segment off: the second move is not cut


def test_manual_rejections_and_aborts() -> None:
    seg = DemoSegmenter(NAMES)
    samples = list(two_moves().samples())
    seg.start()
    seg.feed(*samples[0])
    result = seg.stop()
    assert (
        not result.success and "1 samples recorded" in result.message and seg.counts["too_few_samples"] == 1
    )
    seg.start()
    feed_all(seg, samples[1:40])  # at rest: no motion
    result = seg.stop()
    assert not result.success and "min_path" in result.message
    seg.start()
    feed_all(seg, samples[100:150])
    seg.feed(samples[150][0] + 5.0, samples[150][1])  # gap
    result = seg.stop()
    assert not result.success and "aborted" in result.message and "gap" in result.message


def test_manual_start_during_an_automatic_segment_drops_it() -> None:
    seg = DemoSegmenter(NAMES)
    samples = list(two_moves().samples())
    feed_all(seg, samples[:150])
    assert seg.state == "moving"
    result = seg.start()
    assert result.success and "dropped" in result.message
    assert [e.key for e in seg.pop_events()] == ["discarded"]
    feed_all(seg, samples[150:250])
    assert seg.stop().demo.raw_samples == 100


def test_switching_auto_segment_off_drops_the_segment() -> None:
    seg = DemoSegmenter(NAMES)
    samples = list(two_moves().samples())
    feed_all(seg, samples[:150])
    seg.set_options(SegmenterOptions(auto_segment=False))
    assert seg.state == "waiting_for_rest"
    assert feed_all(seg, samples[150:]) == []
    seg.set_options(SegmenterOptions())
    assert (
        len(feed_all(seg, two_moves().samples())) == 2
    )  # the replayed stream starts 5 s back: a clock reset
    assert seg.counts["clock_reset"] == 1


# -- options ----------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        (dict(rest_speed=0.2, move_speed=0.1), "rest_speed .* must be below move_speed"),
        (dict(move_speed=float("nan")), "move_speed must be finite"),
        (dict(rest_duration=-1.0), r"rest_duration must lie in"),
        (dict(post_roll=1.0, rest_duration=0.5), "post_roll .* must not exceed rest_duration"),
        (dict(max_points=1), "max_points must lie in"),
        (dict(max_points=2.5), "max_points must be an integer"),
        (dict(max_samples=True), "max_samples must be an integer"),
        (dict(auto_segment="yes"), "auto_segment must be a bool"),
        (dict(min_path="far"), "min_path must be a number"),
    ],
)
def test_bad_options_are_rejected(kwargs: dict, match: str) -> None:
    with pytest.raises(RecordingError, match=match):
        SegmenterOptions(**kwargs)


def test_options_are_keyword_only_and_frozen() -> None:
    with pytest.raises(TypeError):
        SegmenterOptions(True, 0.1)  # type: ignore[misc]
    opts = SegmenterOptions(max_points=np.int64(10))
    assert type(opts.max_points) is int
    with pytest.raises(AttributeError):
        opts.move_speed = 1.0  # type: ignore[misc]


def test_recorded_demo_validation() -> None:
    ok = dict(start_ns=1, times=[0.0, 0.1], positions=np.zeros((2, 3)), joint_names=NAMES, raw_samples=2)
    RecordedDemo(**ok)
    for change, match in [
        (dict(times=[0.0, 0.0]), "increase strictly"),
        (dict(times=[0.1, 0.2]), "start at 0"),
        (dict(positions=np.zeros((2, 2))), "expected"),
        (dict(start_ns=-1), "start_ns"),
        (dict(joint_names=("a", "a", "b")), "unique"),
        (dict(trigger="other"), "trigger"),
    ]:
        with pytest.raises(RecordingError, match=match):
            RecordedDemo(**(ok | change))


def test_recording_imports_no_rclpy() -> None:
    code = "import sys, dlmioc_ros.recording; assert 'rclpy' not in sys.modules, 'rclpy imported'"
    subprocess.run(
        [sys.executable, "-c", code], cwd=ROOT, check=True, env=dict(os.environ, PYTHONPATH=str(ROOT))
    )
