"""dlmioc_ros: tune a motion optimizer's cost weights from demonstrations (Direct Loss Minimization IOC).

Sub-packages ``robot``, ``planning`` and ``learning`` form the ROS-free core; ``nodes`` holds the thin
ROS 2 adapters.
"""

__version__ = "0.1.0"
