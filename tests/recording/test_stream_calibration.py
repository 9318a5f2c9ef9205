"""Real demonstration streams: self-calibrating rest detection, discontinuities, stuck warnings.

A 7-DoF stream at 100 Hz with 0.5 mrad of sensor noise at rest (issue 12): the filtered joint
speed at rest has a median of 0.024 rad/s, so the fixed default thresholds (rest_speed 0.03 for
0.5 s) never see the arm rest.  The noise floor estimate (``recording.noise``) calibrates them.
"""

from __future__ import annotations

import numpy as np
import pytest

from dlmioc_ros.learning.plausibility import find_discontinuity
from dlmioc_ros.recording import DemoSegmenter, RecordedDemo, SegmenterOptions
from dlmioc_ros.recording.noise import NoiseFloor, thresholds
from dlmioc_ros.recording.segmenter import STUCK_WARNING
from streams import Stream

JOINTS = tuple(f"a{i}" for i in range(1, 8))
LIMITS = np.array([1.9635, 1.9635, 1.9635, 1.9635, 3.1416, 1.9635, 1.9635])  # the LWR's URDF limits
NOISE = 5e-4  # rad, per joint and sample


def reaches(rng: np.random.Generator, count: int, *, jumps: bool) -> tuple[Stream, list[np.ndarray], list]:
    """``count`` quintic reaches between rests; with ``jumps`` the stream jumps to each next start."""
    stream = Stream(q0=np.zeros(7)).rest(2.0)
    starts, goals = [], []
    for k in range(count):
        if jumps and k:
            stream.jump(rng.uniform(-0.8, 0.8, 7)).rest(1.5)
        starts.append(stream.q_now.copy())
        goals.append(rng.uniform(-1.0, 1.0, 7))
        stream.move(goals[-1], rng.uniform(1.0, 2.5)).rest(1.5)
    return stream, starts, goals


def segment(seg: DemoSegmenter, samples) -> list[RecordedDemo]:
    return [d for t, q in samples if (d := seg.feed(t, q)) is not None]


def test_rest_noise_beyond_the_fixed_thresholds_is_calibrated_away(rng: np.random.Generator) -> None:
    stream, starts, goals = reaches(rng, 12, jumps=False)
    samples = list(stream.samples(rng, noise=NOISE))

    fixed = DemoSegmenter(JOINTS, SegmenterOptions(noise_factor=0.0))  # the thresholds of before
    assert segment(fixed, samples) == [] and fixed.state == "waiting_for_rest"
    (warning,) = [e for e in fixed.pop_events() if e.key == "no_rest"]
    assert "max_rest_speed" in warning.text and "rest threshold is 0.03 rad/s" in warning.text
    assert fixed.warnings == ("no_rest",)

    seg = DemoSegmenter(JOINTS)  # default parameters
    demos = segment(seg, samples)
    assert len(demos) == 12
    for demo, start, goal in zip(demos, starts, goals):
        np.testing.assert_allclose(np.median(demo.positions[:10], axis=0), start, atol=1e-3)
        np.testing.assert_allclose(np.median(demo.positions[-10:], axis=0), goal, atol=1e-3)
    assert 0.020 < seg.noise_floor < 0.028  # the median rest speed the issue measured: 0.024
    rest, move = seg.thresholds
    assert rest == pytest.approx(3.0 * seg.noise_floor) and move == pytest.approx(rest * 0.1 / 0.03)
    assert sum(seg.counts.values()) == 0 and seg.warnings == ()


def test_jumps_between_demos_are_discontinuities_and_every_demo_starts_where_it_did(
    rng: np.random.Generator,
) -> None:
    stream, starts, goals = reaches(rng, 12, jumps=True)
    seg = DemoSegmenter(JOINTS, velocity_limit=LIMITS)
    demos = segment(seg, stream.samples(rng, noise=1e-4))
    assert len(demos) == 12
    assert seg.counts["discontinuities"] == 11
    for demo, start, goal in zip(demos, starts, goals):
        np.testing.assert_allclose(demo.positions[0], start, atol=1e-3)
        np.testing.assert_allclose(demo.positions[-1], goal, atol=1e-3)
        assert find_discontinuity(demo.times, demo.positions, LIMITS) is None
    texts = [e.text for e in seg.pop_events() if e.key == "discontinuities"]
    assert len(texts) == 11 and all("rad/s, above 1.5 x its velocity limit" in t for t in texts)

    # without the velocity limits, the 11 jumps are merged into the demos after them (issue 12)
    blind = segment(DemoSegmenter(JOINTS), stream.samples(rng, noise=1e-4))
    assert sum(find_discontinuity(d.times, d.positions, LIMITS) is not None for d in blind) == 11


def test_a_segment_that_came_to_rest_before_a_jump_is_still_a_demo() -> None:
    goal = np.full(7, 0.5)
    rested = Stream(q0=np.zeros(7)).rest(1.0).move(goal, 1.0).rest(0.3).jump(np.full(7, -0.5)).rest(1.0)
    seg = DemoSegmenter(JOINTS, velocity_limit=LIMITS)
    (demo,) = segment(seg, rested.samples())
    np.testing.assert_allclose(demo.positions[-1], goal, atol=1e-9)
    assert seg.counts["discontinuities"] == 1 and seg.state == "idle"

    moving = Stream(q0=np.zeros(7)).rest(1.0).move(goal, 1.0)
    moving.t, moving.q = moving.t[:-30], moving.q[:-30]  # the jump comes mid-motion
    moving.q_now, moving.t_next = moving.q[-1], moving.t[-1] + 0.01
    moving.jump(np.full(7, -0.5)).rest(1.0)
    seg = DemoSegmenter(JOINTS, velocity_limit=LIMITS)
    assert segment(seg, moving.samples()) == []
    assert seg.counts["discontinuities"] == 1
    assert any("aborted" in e.text and "discontinuity" in e.text for e in seg.pop_events())


def test_a_jump_during_a_manual_recording_aborts_it() -> None:
    seg = DemoSegmenter(JOINTS, velocity_limit=LIMITS)
    stream = Stream(q0=np.zeros(7)).rest(0.5).jump(np.full(7, 0.4)).rest(0.5)
    assert seg.start().success
    segment(seg, stream.samples())
    result = seg.stop()
    assert not result.success and "discontinuity" in result.message
    assert seg.counts["discontinuities"] == 1


def test_an_arm_moving_far_longer_than_a_demo_warns_once_naming_speeds_and_parameters() -> None:
    stream = Stream(q0=np.zeros(7)).rest(2.0).move(np.full(7, 0.2), 0.5)
    t0 = stream.t_next
    for k in range(int((STUCK_WARNING + 15.0) * 100)):  # a slow wobble that never rests
        stream.t.append(t0 + k / 100.0)
        stream.q.append(np.full(7, 0.2) + 0.05 * np.sin(2.0 * np.pi * 0.5 * k / 100.0))
    seg = DemoSegmenter(JOINTS)
    assert segment(seg, stream.samples()) == [] and seg.state == "moving"
    warnings = [e for e in seg.pop_events() if e.key == "long_motion"]
    assert len(warnings) == 1 and seg.warnings == ("long_motion",)
    text = warnings[0].text
    assert "far longer than a demo lasts" in text and "filtered joint speed was" in text
    assert "max_rest_speed" in text and "rest_speed" in text


def test_the_noise_floor_is_the_median_of_the_still_windows() -> None:
    floor = NoiseFloor(window=0.5, history=60.0)
    assert floor.floor is None
    t = 0.0
    for phase_speed, seconds in ((0.02, 3.0), (1.0, 2.0), (0.021, 3.0), (0.8, 2.0)):
        for _ in range(int(seconds * 100)):
            floor.add(t, phase_speed)
            t += 0.01
    assert floor.floor == pytest.approx(0.0205, abs=6e-4)  # the motion windows do not count
    summary = floor.summary(since=0.0)
    assert summary.windows == 19 and summary.lowest == pytest.approx(0.02)


@pytest.mark.parametrize(
    ("floor", "expected"),
    [(None, (0.03, 0.1)), (0.005, (0.03, 0.1)), (0.024, (0.072, 0.24)), (1.0, (0.3, 1.0))],
)
def test_thresholds_follow_the_floor_within_their_bounds(floor, expected) -> None:
    got = thresholds(floor, rest_speed=0.03, move_speed=0.1, max_rest_speed=0.3, noise_factor=3.0)
    assert got == pytest.approx(expected)
    fixed = thresholds(0.5, rest_speed=0.03, move_speed=0.1, max_rest_speed=0.3, noise_factor=0.0)
    assert fixed == (0.03, 0.1)
