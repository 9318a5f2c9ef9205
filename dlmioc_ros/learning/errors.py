"""The learning subpackage's one error class."""

from __future__ import annotations

__all__ = ["LearningError"]


class LearningError(ValueError):
    """Invalid learning input: a bad demonstration, loss term, tuner option or checkpoint."""
