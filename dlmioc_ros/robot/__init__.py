"""The arm model (``dlmioc_ros.robot.model``), re-exported: the package is that one module."""

from dlmioc_ros.robot import model as _model
from dlmioc_ros.robot.model import *  # noqa: F403 - model.__all__ is the package's public API

__all__ = list(_model.__all__)
