"""Outlier demos: a demo whose loss under the published θ is far above the others'.

A demo that no θ can fit (a wrong recording, a different task, a teacher who changed their mind)
pulls θ away from every other demo.  The rule (ROS-free, used by ``tuning_session`` and
``training.write_report``) is the robust z-score of each demo's loss under the published θ
(``Tuner.best.per_demo``) against the median of all of them:

    z_k = (loss_k − median) / scale,   scale = max(1.4826 · MAD, SCALE_FLOOR · median, 1e-12)

(MAD: the median absolute deviation; 1.4826 · MAD estimates the standard deviation of normal
losses and ignores the outliers themselves; ``SCALE_FLOOR`` keeps demos that are all fitted almost
equally well from flagging a slightly worse one.)  A demo is an outlier when ``z_k > threshold``
(default ``DEFAULT_THRESHOLD`` = 3.5, Iglewicz & Hoaglin's cut-off for the modified z-score) and
there are at least ``MIN_DEMOS`` demos.  Only losses far *above* count: a demo fitted better than
the others is not suspicious.

What happens to an outlier is the ``outlier_policy``: ``keep`` (flag it in ``tuner/status`` and in
result.yaml, warn), ``drop`` (also remove it from the tuner's demos).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Mapping

import numpy as np

from dlmioc_ros.learning.errors import LearningError

__all__ = [
    "DEFAULT_THRESHOLD",
    "MIN_DEMOS",
    "OUTLIER_POLICIES",
    "SCALE_FLOOR",
    "OutlierReport",
    "find_outliers",
]

OUTLIER_POLICIES = ("keep", "drop")
"""``keep``: flag and warn; ``drop``: flag, warn and remove the demo from the tuner."""
DEFAULT_THRESHOLD = 3.5
"""Robust z-score above which a demo's loss is an outlier."""
MIN_DEMOS = 5
"""Fewer demos than this are never judged (a median of 3 says little)."""
SCALE_FLOOR = 0.1
"""The z-score's scale is at least this share of the median loss."""


@dataclass(frozen=True)
class OutlierReport:
    """The robust z-scores of per-demo losses and the demos above the threshold.

    Attributes:
        scores: robust z-score by demo key (empty with fewer than ``MIN_DEMOS`` demos).
        flagged: keys of the outliers, highest score first.
        median: median loss.
        scale: the z-score's scale (robust standard deviation, floored).
        threshold: the z-score above which a demo is flagged.
        losses: the per-demo losses judged.
    """

    scores: Mapping[str, float]
    flagged: tuple[str, ...]
    median: float
    scale: float
    threshold: float
    losses: Mapping[str, float] = field(default_factory=dict)

    def describe(self, key: str) -> str:
        """One line about an outlier: its loss, the median and its score."""
        return (
            f"demo {key} is an outlier: loss {self.losses[key]:.5g} under the published θ, median of "
            f"{len(self.losses)} demos {self.median:.5g}, robust z-score {self.scores[key]:.3g} > "
            f"{self.threshold:g}"
        )

    def to_dict(self) -> dict[str, object]:
        """Plain data for result.yaml."""
        return {
            "threshold": float(self.threshold),
            "median_loss": float(self.median),
            "scale": float(self.scale),
            "flagged": [
                {"demo": key, "loss": float(self.losses[key]), "z_score": float(self.scores[key])}
                for key in self.flagged
            ],
        }


def find_outliers(losses: Mapping[str, float], *, threshold: float = DEFAULT_THRESHOLD) -> OutlierReport:
    """Robust z-scores of ``losses`` (by demo key) and the keys above ``threshold``.

    A non-finite loss (a plan that could not be scored) is an outlier whenever there are enough
    demos.  Raises ``LearningError`` for a threshold that is not finite and > 0.
    """
    if not (math.isfinite(threshold) and threshold > 0):
        raise LearningError(f"outlier threshold must be finite and > 0, got {threshold!r}")
    values = {str(k): float(v) for k, v in losses.items()}
    if len(values) < MIN_DEMOS:
        return OutlierReport({}, (), math.nan, math.nan, threshold, values)
    finite = np.array([v for v in values.values() if math.isfinite(v)])
    if finite.size < MIN_DEMOS:  # too few scored demos to say which are unlike the others
        return OutlierReport({}, (), math.nan, math.nan, threshold, values)
    median = float(np.median(finite))
    mad = float(np.median(np.abs(finite - median)))
    scale = max(1.4826 * mad, SCALE_FLOOR * abs(median), 1e-12)
    scores = {k: (v - median) / scale if math.isfinite(v) else math.inf for k, v in values.items()}
    flagged = tuple(sorted((k for k, z in scores.items() if z > threshold), key=lambda k: -scores[k]))
    return OutlierReport(scores, flagged, median, scale, threshold, values)
