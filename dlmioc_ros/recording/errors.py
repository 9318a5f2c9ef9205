"""The recording subpackage's one error class."""

from __future__ import annotations

from dlmioc_ros.errors import DlmiocError

__all__ = ["RecordingError"]


class RecordingError(DlmiocError, ValueError):
    """Invalid recording input or options: bad segmenter options, a malformed demo, an unusable bag
    directory."""
