"""The learning subpackage's one error class."""

from __future__ import annotations

from dlmioc_ros.errors import DlmiocError

__all__ = ["LearningError"]


class LearningError(DlmiocError, ValueError):
    """Invalid learning input: a bad demonstration, loss term, tuner option or checkpoint."""
