"""Demonstration recording core (ROS-free): segmentation of joint samples and demo bags.

``segmenter``: :class:`DemoSegmenter` cuts timestamped joint samples into
:class:`RecordedDemo` objects, explicitly (start/stop) or rest-to-rest.  Demo bags
(messages on disk) live in the adapter layer, ``msg_adapters.bags``.  The
``demo_recorder`` node (``dlmioc_ros.nodes.demo_recorder``) is a thin shell around these.
"""

from dlmioc_ros.recording.errors import RecordingError
from dlmioc_ros.recording.segmenter import (
    COUNTERS,
    OPTION_RANGES,
    STATES,
    DemoSegmenter,
    RecordedDemo,
    SegmentEvent,
    SegmenterOptions,
    TriggerResult,
    resample_demo,
)

__all__ = [
    "COUNTERS",
    "OPTION_RANGES",
    "STATES",
    "DemoSegmenter",
    "RecordedDemo",
    "RecordingError",
    "SegmentEvent",
    "SegmenterOptions",
    "TriggerResult",
    "resample_demo",
]
