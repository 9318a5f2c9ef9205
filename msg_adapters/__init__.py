"""Pure conversions between ROS messages and dlmioc_ros core types; filled by the node-suite issue."""
