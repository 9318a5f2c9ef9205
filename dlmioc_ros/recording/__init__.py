"""Demonstration recording core (ROS-free): segmentation of joint samples and demo bags.

``segmenter``: :class:`DemoSegmenter` cuts timestamped joint samples into
:class:`RecordedDemo` objects, explicitly (start/stop) or rest-to-rest.  ``bags``:
:class:`DemoBagWriter` writes one closed, fsynced rosbag2 directory per demo;
:func:`read_demo_bags` reads them back (and any bag with the demo topics), reporting and skipping
broken ones.  The ``demo_recorder`` node (``dlmioc_ros.nodes.demo_recorder``) is a thin shell
around these.
"""

from dlmioc_ros.recording.bags import (
    BAG_PREFIX,
    DEMO_TOPIC,
    GRASP_TOPIC,
    PARTIAL_PREFIX,
    SCENE_TOPIC,
    SKETCH_TOPIC,
    STORAGES,
    BagDemo,
    DemoBagWriter,
    demo_to_joint_trajectory,
    find_bags,
    read_demo_bags,
    typestore,
)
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
    "BAG_PREFIX",
    "COUNTERS",
    "DEMO_TOPIC",
    "GRASP_TOPIC",
    "OPTION_RANGES",
    "PARTIAL_PREFIX",
    "SCENE_TOPIC",
    "SKETCH_TOPIC",
    "STATES",
    "STORAGES",
    "BagDemo",
    "DemoBagWriter",
    "DemoSegmenter",
    "RecordedDemo",
    "RecordingError",
    "SegmentEvent",
    "SegmenterOptions",
    "TriggerResult",
    "demo_to_joint_trajectory",
    "find_bags",
    "read_demo_bags",
    "resample_demo",
    "typestore",
]
