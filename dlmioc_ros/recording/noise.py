"""The noise floor of a joint-speed stream: a robust running estimate over its still phases.

A joint sensor's noise gives the filtered joint speed of an arm at rest a floor that depends on the
sensor, the driver's rate and the number of joints (0.5 mrad of noise at 100 Hz on 7 joints puts
the median at 0.024 rad/s), so a fixed rest threshold is either too tight for one robot or too
loose for another.  :class:`NoiseFloor` estimates the floor from the stream itself:

* the speeds are cut into windows of ``WINDOW`` seconds; each window contributes its median;
* of the window medians of the last ``HISTORY`` seconds, the *still* ones are those within
  ``STILL_RATIO`` × the smallest (the arm rests in them; a window during a motion is far above);
* the floor is the median of the still windows' medians.

Motions, a few seconds long between rests, never shift it; a change of sensor noise is followed
within ``HISTORY``.  :func:`thresholds` places the segmenter's rest and move thresholds relative
to it, within the configured bounds.
"""

from __future__ import annotations

import math
from collections import deque
from typing import NamedTuple

import numpy as np

__all__ = ["HISTORY", "STILL_RATIO", "WINDOW", "NoiseFloor", "SpeedSummary", "Thresholds", "thresholds"]

WINDOW = 0.5
"""s of speed samples per window median."""
HISTORY = 60.0
"""s of window medians the floor is estimated from."""
STILL_RATIO = 2.0
"""A window is still when its median is within this × the smallest median of the history."""


class Thresholds(NamedTuple):
    """The speeds (rad/s) in use: below ``rest`` the arm rests, above ``move`` a motion starts."""

    rest: float
    move: float


class SpeedSummary(NamedTuple):
    """Window medians of the filtered speed over a span (rad/s): their median and the lowest."""

    median: float
    lowest: float
    windows: int


def thresholds(
    floor: float | None, *, rest_speed: float, move_speed: float, max_rest_speed: float, noise_factor: float
) -> Thresholds:
    """Rest threshold ``clip(noise_factor × floor, rest_speed, max_rest_speed)``; the move threshold
    keeps the configured ratio ``move_speed / rest_speed`` to it.  No floor yet, or
    ``noise_factor`` 0: the configured ``rest_speed`` and ``move_speed``."""
    if floor is None or noise_factor <= 0.0 or not math.isfinite(floor):
        return Thresholds(rest_speed, move_speed)
    rest = min(max(noise_factor * floor, rest_speed), max(max_rest_speed, rest_speed))
    return Thresholds(rest, move_speed * rest / rest_speed)


class NoiseFloor:
    """Running noise-floor estimate of a filtered speed stream (see the module docstring)."""

    def __init__(self, *, window: float = WINDOW, history: float = HISTORY) -> None:
        self.window, self.history = float(window), float(history)
        self._medians: deque[tuple[float, float]] = deque()  # (window end time, median)
        self._current: list[float] = []
        self._window_start: float | None = None
        self._floor: float | None = None

    @property
    def floor(self) -> float | None:
        """The estimated floor in rad/s; None before the first window is complete."""
        return self._floor

    def add(self, t: float, speed: float) -> None:
        """One filtered speed sample at time ``t`` (s, increasing)."""
        if self._window_start is None:
            self._window_start = t
        self._current.append(float(speed))
        if t - self._window_start < self.window:
            return
        self._medians.append((t, float(np.median(self._current))))
        self._current, self._window_start = [], None
        while self._medians and self._medians[0][0] < t - self.history:
            self._medians.popleft()
        medians = np.array([m for _, m in self._medians])
        still = medians[medians <= STILL_RATIO * medians.min()]
        self._floor = float(np.median(still))

    def restart_window(self) -> None:
        """Drop the window being filled (the speed filter restarted: a gap or a discontinuity)."""
        self._current, self._window_start = [], None

    def summary(self, since: float) -> SpeedSummary:
        """The window medians that ended at or after ``since``."""
        medians = [m for end, m in self._medians if end >= since]
        if not medians:
            return SpeedSummary(math.nan, math.nan, 0)
        return SpeedSummary(float(np.median(medians)), float(min(medians)), len(medians))
