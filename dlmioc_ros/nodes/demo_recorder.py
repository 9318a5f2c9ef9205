"""demo_recorder: joint states → demonstrations, each saved to its own closed bag, then announced.

    ros2 run dlmioc_ros demo_recorder --ros-args -p output_dir:=/data/demos/session1

Subscribes ``joint_states`` (joints matched by name, extra joints ignored) and ``scene``; cuts
demos rest-to-rest (``auto_segment``) or between the ``~/start_recording`` and
``~/stop_recording`` Trigger services (``recording.DemoSegmenter``).  Every finished demo is first
written to its own rosbag2 directory ``<output_dir>/demo_NNNN/`` (``/scene`` +
``/demos/trajectory``, closed and fsynced: it survives a SIGKILL from then on), then published on
``demos/trajectory`` (``header.stamp`` = its first sample's stamp, the demo key; transient local,
the last ``DEMO_HISTORY`` demos, for a tuner that joins later), then logged.
``demo_recorder/status`` reports the state, demos saved, every dropped sample by reason and the
matched ``joint_states`` publishers and ``demos/trajectory`` subscribers, every ``status_period``
seconds and after each trigger.  Parameters: README "Node interfaces"; the rules (which samples
and scenes are taken, the bag queue, the status) are ROS-free in
``dlmioc_ros.recording.recorder_session``.

Threads (``nodes.common``): inputs, services and parameter callbacks share the default callback
group; bags are written by a guard condition's callback in a group of its own (so a slow disk never
stalls segmentation), and by ``stop_recording`` and the teardown, which wait for their demo.
"""

from __future__ import annotations

import sys
from typing import Any, Sequence

from diagnostic_msgs.msg import DiagnosticArray
from rcl_interfaces.msg import SetParametersResult
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory
from visualization_msgs.msg import MarkerArray

from dlmioc_ros.errors import DlmiocError
from dlmioc_ros.nodes.common import (
    DEMO_QOS,
    LATCHED_QOS,
    RELIABLE_QOS,
    SENSOR_QOS,
    declare_model_parameters,
    declare_options,
    read_model_config,
    reject_non_finite,
    run_node,
)
from dlmioc_ros.recording.recorder_session import (
    RECORDER_OPTIONS,
    SEGMENTER_OPTIONS,
    RecorderConfig,
    RecorderSession,
    joint_state_drop_reason,
    segmenter_options,
)
from msg_adapters import diagnostics, joint_state_positions, marker_array_obstacles, rclpy_types
from msg_adapters.bags import DemoBagWriter, demo_to_joint_trajectory
from msg_adapters.geometry import ADD

__all__ = ["DemoRecorderNode", "main"]

STATUS_NAME = "demo_recorder"
# SENSOR_QOS (best effort, volatile: matches any joint-state publisher) with a deep queue: 1 s of a
# 1 kHz driver, 10 s at 100 Hz, so that a scheduling hiccup of the recorder on a loaded machine
# does not drop samples (a run of lost samples longer than max_gap aborts the demo).
JOINT_STATE_QOS = QoSProfile(
    history=SENSOR_QOS.history,
    depth=1000,
    reliability=SENSOR_QOS.reliability,
    durability=SENSOR_QOS.durability,
)
_SEGMENTER_NAMES = tuple(spec.name for spec in SEGMENTER_OPTIONS)


class DemoRecorderNode(Node):
    """Thin shell: parameters → :class:`RecorderConfig`; JointState → session → bag → topic."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__("demo_recorder", **kwargs)
        declare_model_parameters(self)
        self.config = RecorderConfig.from_values(declare_options(self, RECORDER_OPTIONS))
        model = read_model_config(self).spec.build_model()
        self.joint_names: tuple[str, ...] = model.joint_names
        self.writer = DemoBagWriter(self.config.output_dir, storage=self.config.storage)
        self._types = rclpy_types()
        # transient local: a tuner that was down when a demo went out still gets it (README)
        self.demo_pub = self.create_publisher(JointTrajectory, "demos/trajectory", DEMO_QOS)
        self.status_pub = self.create_publisher(DiagnosticArray, "demo_recorder/status", RELIABLE_QOS)
        self.session = RecorderSession(
            self.joint_names,
            model.lower,
            model.upper,
            self.config,
            write=lambda demo, obstacles: self.writer.write(
                demo, obstacles=obstacles, frame_id=self.config.world_frame
            ),
            announce=lambda demo: self.demo_pub.publish(demo_to_joint_trajectory(demo, self._types)),
            log=self.get_logger(),
            velocity_limit=model.velocity_limit,
        )
        self._bag_writer = self.create_guard_condition(
            self.session.save_pending, callback_group=MutuallyExclusiveCallbackGroup()
        )
        self.add_on_set_parameters_callback(self._validate_parameters)
        self.add_post_set_parameters_callback(self._apply_parameters)
        self._joint_sub = self.create_subscription(
            JointState, "joint_states", self._on_joint_state, JOINT_STATE_QOS
        )
        self.create_subscription(MarkerArray, "scene", self._on_scene, LATCHED_QOS)
        self.create_service(Trigger, "~/start_recording", self._on_start)
        self.create_service(Trigger, "~/stop_recording", self._on_stop)
        self.create_timer(
            self.config.status_period, self.publish_status, callback_group=MutuallyExclusiveCallbackGroup()
        )
        self.get_logger().info(
            f"recording {len(self.joint_names)} joints {list(self.joint_names)} into "
            f"{self.config.output_dir} ({self.config.storage}, next bag demo_{self.writer.next_index():04d}, "
            f"auto_segment={self.config.segmenter.auto_segment}, scene frame {self.config.world_frame!r})"
        )

    # ------------------------------------------------------------------ parameters
    def _segmenter_values(self, params: Sequence[Parameter] = ()) -> dict[str, Any]:
        values = {name: self.get_parameter(name).value for name in _SEGMENTER_NAMES}
        return {**values, **{p.name: p.value for p in params if p.name in values}}

    def _validate_parameters(self, params: Sequence[Parameter]) -> SetParametersResult:
        result = reject_non_finite(params)
        if result.successful:
            try:
                segmenter_options(self._segmenter_values(params))
            except DlmiocError as err:
                return SetParametersResult(successful=False, reason=str(err))
        return result

    def _apply_parameters(self, params: Sequence[Parameter]) -> None:
        changed = ", ".join(f"{p.name}={p.value}" for p in params if p.name in _SEGMENTER_NAMES)
        if changed:
            self.session.set_options(self._segmenter_values())
            self.get_logger().info(f"segmentation options changed: {changed}")

    # ------------------------------------------------------------------ inputs (default group)
    def _on_joint_state(self, msg: JointState) -> None:
        try:
            q = joint_state_positions(msg, self.joint_names, allow_extra=True)
        except DlmiocError as err:
            self.session.reject(joint_state_drop_reason(msg, self.joint_names), err)
            return
        stamp_ns = int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)
        if self.session.feed(q, stamp_ns, self.get_clock().now().nanoseconds):
            self._bag_writer.trigger()

    def _on_scene(self, msg: MarkerArray) -> None:
        frames = [m.header.frame_id for m in msg.markers if m.action == ADD]
        try:
            obstacles = marker_array_obstacles(msg, expected_frame=self.session.scene_frame(frames))
        except DlmiocError as err:
            self.session.reject_scene(err)
            return
        self.session.set_scene(obstacles)

    def _on_start(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        response.success, response.message = self.session.start()
        self.publish_status()
        return response

    def _on_stop(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        response.success, response.message = self.session.stop()  # saved and announced on return
        self.publish_status()
        return response

    # ------------------------------------------------------------------ output
    def destroy_node(self) -> None:
        """Save what the operator meant to keep, then destroy (runs on SIGTERM / Ctrl-C): the demos
        already cut, and a manual recording still running (ending the node implies
        ``stop_recording``); an automatic segment still in motion is not a demo."""
        if hasattr(self, "session"):
            self.session.close()
        super().destroy_node()

    def status_values(self) -> dict[str, object]:
        """The key/values of the status message: the session's and the graph's matching counts."""
        return {
            **self.session.status_values(),
            "joint_state_publishers": self._joint_sub.get_publisher_count(),
            "demo_subscribers": self.demo_pub.get_subscription_count(),
        }

    def publish_status(self) -> None:
        level, message = self.session.status_level()
        stamp = self.get_clock().now().nanoseconds * 1e-9
        msg = diagnostics(
            STATUS_NAME, self.status_values(), self._types, level=level, message=message, stamp=stamp
        )
        self.status_pub.publish(msg)


def main(args: Sequence[str] | None = None) -> int:
    """Entry point of ``ros2 run dlmioc_ros demo_recorder``."""
    return run_node(DemoRecorderNode, args)


if __name__ == "__main__":
    sys.exit(main())
