"""Thin ROS 2 nodes over the core: parameters -> frozen configs, messages <-> core via msg_adapters."""
