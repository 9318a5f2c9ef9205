"""The root of dlmioc_ros's error hierarchy.

Every error this package raises on purpose is a ``DlmiocError``, with one subclass per subpackage:
``robot.RobotModelError``, ``planning.PlanningError``, ``learning.LearningError``,
``recording.RecordingError``, ``msg_adapters.AdapterError`` and ``nodes.NodeConfigError``.  Those
that report bad input also derive from ``ValueError``, the standard meaning of "this value is not
acceptable"; ``learning.EvaluationCancelled`` (shutdown, not bad input) does not.  Callers catch
the narrowest class they can handle; only process boundaries (a node's start-up, a CLI's main)
catch ``DlmiocError`` as a whole.
"""

from __future__ import annotations

__all__ = ["DlmiocError"]


class DlmiocError(Exception):
    """Base class of every error dlmioc_ros raises on purpose."""
