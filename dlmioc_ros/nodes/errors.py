"""The nodes' one error class."""

from __future__ import annotations

from dlmioc_ros.errors import DlmiocError

__all__ = ["NodeConfigError"]


class NodeConfigError(DlmiocError, ValueError):
    """A node parameter is out of range, of the wrong kind or inconsistent with another one."""
