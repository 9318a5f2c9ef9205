"""Synthetic joint streams for the recording tests: rest periods and quintic rest-to-rest moves.

Pure helpers, importable from tests (``from streams import Stream, two_moves``; tests/ is on
pytest's pythonpath, pytest.ini).
"""

from __future__ import annotations

import numpy as np

NAMES = ("j1", "j2", "j3")
HZ = 100.0
T0 = 1_700_000_000.0


class Stream:
    """Builds (t, q) samples: ``rest`` and quintic ``move`` pieces at 100 Hz from T0."""

    def __init__(self, q0=(0.0, 0.0, 0.0)) -> None:
        self.t: list[float] = []
        self.q: list[np.ndarray] = []
        self.q_now = np.array(q0, dtype=float)
        self.t_next = T0
        self.marks: list[float] = []  # start and end time of every move

    def _emit(self, q: np.ndarray) -> None:
        self.t.append(self.t_next)
        self.q.append(np.array(q, dtype=float))
        self.t_next += 1.0 / HZ

    def rest(self, seconds: float) -> "Stream":
        for _ in range(int(round(seconds * HZ))):
            self._emit(self.q_now)
        return self

    def move(self, q1, seconds: float) -> "Stream":
        q0, q1 = self.q_now.copy(), np.asarray(q1, dtype=float)
        steps = int(round(seconds * HZ))
        self.marks.append(self.t_next)
        for k in range(1, steps + 1):
            s = k / steps
            self._emit(q0 + (q1 - q0) * (10 * s**3 - 15 * s**4 + 6 * s**5))
        self.marks.append(self.t[-1])
        self.q_now = q1
        return self

    def jump(self, q) -> "Stream":
        """The next sample is at ``q``: a discontinuity, as when the driver was paused meanwhile."""
        self.q_now = np.asarray(q, dtype=float)
        return self

    def gap(self, seconds: float) -> "Stream":
        self.t_next += seconds
        return self

    def samples(self, rng: np.random.Generator | None = None, noise: float = 0.0):
        for t, q in zip(self.t, self.q):
            yield t, (q + rng.normal(scale=noise, size=q.shape)) if noise else q


def two_moves() -> Stream:
    return Stream().rest(1.0).move((0.8, -0.4, 0.3), 1.5).rest(1.0).move((0.0, 0.2, -0.5), 1.0).rest(1.0)
