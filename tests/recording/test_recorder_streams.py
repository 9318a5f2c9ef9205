"""The recorder session on real streams: calibrated thresholds and discontinuities in its status."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from dlmioc_ros.recording import RecordedDemo
from dlmioc_ros.recording.recorder_session import RECORDER_OPTIONS, RecorderConfig, RecorderSession
from streams import NAMES, Stream

DEFAULTS = {spec.name: spec.default for spec in RECORDER_OPTIONS}


class Log:
    def __init__(self) -> None:
        self.warnings: list[str] = []

    def info(self, message: str) -> None:
        pass

    def warning(self, message: str) -> None:
        self.warnings.append(message)

    def error(self, message: str) -> None:
        self.warnings.append(message)


def recorder(tmp_path: Path, log: Log, announced: list[str]) -> RecorderSession:
    def write(demo: RecordedDemo, obstacles: Any) -> Path:
        return tmp_path / demo.key

    return RecorderSession(
        NAMES,
        np.full(3, -2.0),
        np.full(3, 2.0),
        RecorderConfig.from_values({**DEFAULTS, "output_dir": str(tmp_path)}),
        write=write,
        announce=lambda demo: announced.append(demo.key),
        log=log,
        velocity_limit=np.array([1.0, 1.0, 2.0]),
    )


def feed(session: RecorderSession, stream: Stream, rng: np.random.Generator, noise: float) -> None:
    for t, q in stream.samples(rng, noise=noise):
        if session.feed(q, int(round(t * 1e9)), 0):
            session.save_pending()


def test_status_reports_the_noise_floor_thresholds_and_discontinuities(
    tmp_path: Path, rng: np.random.Generator
) -> None:
    log, announced = Log(), []
    session = recorder(tmp_path, log, announced)
    before = session.status_values()
    assert math.isnan(before["noise_floor"])  # type: ignore[arg-type]
    assert (before["rest_threshold"], before["move_threshold"], before["warnings"]) == (0.03, 0.1, "")
    stream = Stream().rest(2.0).move((0.8, -0.4, 0.3), 1.5).rest(1.5).jump((-0.5, 0.5, 0.5)).rest(1.5)
    stream.move((0.0, 0.2, -0.5), 1.0).rest(1.5)
    feed(session, stream, rng, noise=1e-3)  # 3 joints: a median rest speed of ~0.03 rad/s = rest_speed
    values = session.status_values()
    assert len(announced) == 2 and values["demos_saved"] == 2
    floor = float(values["noise_floor"])  # type: ignore[arg-type]
    assert 0.025 < floor < 0.035
    assert values["rest_threshold"] == 3.0 * floor
    assert values["move_threshold"] == 3.0 * floor * 0.1 / 0.03
    assert values["dropped/discontinuities"] == 1 and "segmenter/discontinuities" not in values
    assert any("discontinuity: j1 steps 1.3" in line for line in log.warnings)
