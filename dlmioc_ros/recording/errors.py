"""The recording subpackage's one error class."""

from __future__ import annotations

__all__ = ["RecordingError"]


class RecordingError(ValueError):
    """Invalid recording input or options: bad segmenter options, a malformed demo, an unusable bag directory."""
