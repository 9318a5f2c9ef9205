"""The planner node's rules (ROS-free): its parameters, which inputs it admits, the heartbeat.

The node (``dlmioc_ros.nodes.planner``) converts messages with ``msg_adapters`` and hands the
results to a :class:`PlannerSession`, which keeps the latest inputs and submits what it admits to
its ``learning.plan_service.PlanService``.

* θ: the latest valid ``theta`` (its labels name exactly the exposed entries); the default θ
  until one arrives.  The θ message may carry the tuner's learned duration model: live goals are
  then planned with the duration it predicts for their context (the one their θ was scored
  with), else with the planner's fixed ``duration``.
* Live goals are planned cold from the latest valid joint state with the obstacles of the latest
  valid scene (none until one arrives).  No joint state yet, an invalid last scene (planning
  around a stale world is unsafe), a frame other than the world frame ('' is read as it) or an
  unknown end-effector frame: the goal is refused.
* Joint states up to ``JOINT_LIMIT_TOLERANCE`` outside the limits are clipped into them (encoder
  noise at a stop); further out they are refused.  A joint goal must be within the limits.
* A live plan that failed is never published: a robot must not get a trajectory that violates
  constraints.
* An evaluation request that cannot be used is answered ``rejected``, one beyond ``max_pending``
  ``busy`` (a :class:`Refusal`), so the tuner re-dispatches at once instead of waiting.
* Every refused input is counted under its kind (``INPUTS``) and reported in the heartbeat
  (``heartbeat_values``: served, failed, dropped and one ``dropped_<kind>`` per kind, pending,
  live_plans, horizon, theta_names, theta_hash, joint_names, planner_hash — the fingerprint of model
  + planner options: a tuner uses only planners whose plans equal its own —, theta_source, and
  session, random per start, so a tuner notices a restart under the same id).
"""

from __future__ import annotations

import re
import secrets
import threading
import zlib
from dataclasses import dataclass
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from dlmioc_ros.errors import DlmiocError
from dlmioc_ros.learning.evaluators import PlanResultLike
from dlmioc_ros.learning.plan_service import PlanService, ServiceBusy
from dlmioc_ros.learning.timing import DurationModel, timed_context
from dlmioc_ros.options import OptionError, OptionSpec, check_all
from dlmioc_ros.planning import JointGoal, MotionOptimizer, ParameterSpace, PlanningContext, theta_id
from dlmioc_ros.robot import ArmModel

__all__ = [
    "INPUTS",
    "JOINT_LIMIT_TOLERANCE",
    "PLANNER_NODE_OPTIONS",
    "PlannerConfig",
    "PlannerConfigError",
    "PlannerInputError",
    "PlannerSession",
    "Refusal",
    "live_plan_refusal",
]

JOINT_LIMIT_TOLERANCE = 1e-3
"""rad: joint states this far outside a limit are clipped into it, further out they are refused."""

INPUTS = ("joint_states", "goal", "theta", "scene", "request")
"""The kinds of input the heartbeat counts drops of (``dropped_<kind>``)."""

PLANNER_NODE_OPTIONS: tuple[OptionSpec, ...] = (
    OptionSpec(
        "planner_id",
        "",
        "id of this planner: topic plan_requests/<id>, heartbeat status name; empty = <node name>_<pid>",
    ),
    OptionSpec("world_frame", "world", "frame of goals, scene markers and paths ('' is read as this frame)"),
    OptionSpec(
        "use_goal_orientation",
        False,
        "live goal_pose also constrains the end-effector orientation",
        read_only=False,
    ),
    OptionSpec("live_requests", True, "answer goal_pose / goal_joints (false: serve only tuner requests)"),
    OptionSpec(
        "heartbeat_period", 0.5, "seconds between planner_heartbeat messages", 0.05, 60.0, read_only=False
    ),
    OptionSpec("max_pending", 1000, "queued plans at most; further requests are answered 'busy'", 1, 100_000),
)
"""The planner node's own parameters (the model ones are shared by every node)."""

_PLANNER_ID = re.compile(r"^[A-Za-z][A-Za-z0-9_]{0,63}$")


class PlannerConfigError(DlmiocError, ValueError):
    """A planner parameter is out of range or malformed."""


class PlannerInputError(DlmiocError, ValueError):
    """An input the planner cannot use now (it is counted and dropped)."""


@dataclass(frozen=True)
class PlannerConfig:
    """The planner node's own parameters, validated (meanings in ``PLANNER_NODE_OPTIONS``)."""

    planner_id: str
    world_frame: str
    use_goal_orientation: bool
    live_requests: bool
    heartbeat_period: float
    max_pending: int

    def __post_init__(self) -> None:
        try:
            check_all(PLANNER_NODE_OPTIONS, {name: getattr(self, name) for name in _FIELDS})
        except OptionError as err:
            raise PlannerConfigError(f"parameter {err}") from err
        if not isinstance(self.planner_id, str) or not _PLANNER_ID.match(self.planner_id):
            raise PlannerConfigError(
                "parameter planner_id must be a topic-name token (a letter, then ≤ 63 letters, "
                f"digits or '_'), got {self.planner_id!r}"
            )
        if not self.world_frame.strip():
            raise PlannerConfigError("parameter world_frame must not be empty")

    @classmethod
    def from_values(cls, values: Mapping[str, Any], *, default_id: str) -> "PlannerConfig":
        """From parameter values by name; an empty ``planner_id`` becomes ``default_id``."""
        return cls(
            planner_id=str(values["planner_id"] or default_id),
            world_frame=str(values["world_frame"]),
            use_goal_orientation=bool(values["use_goal_orientation"]),
            live_requests=bool(values["live_requests"]),
            heartbeat_period=float(values["heartbeat_period"]),
            max_pending=int(values["max_pending"]),
        )


_FIELDS = tuple(spec.name for spec in PLANNER_NODE_OPTIONS)


def live_plan_refusal(result: Any) -> str | None:
    """Why a live plan result must not go to the robot, or ``None`` when it may be published."""
    if result.success and result.trajectory is not None:
        return None
    return (
        f"live plan failed ({result.status}): {result.message}; "
        f"violation {result.max_violation:.3g}; nothing published"
    )


@dataclass(frozen=True)
class Refusal:
    """An evaluation request answered without a plan: status ``rejected`` or ``busy``."""

    key: str | None
    status: str
    message: str


class PlannerSession:
    """A planner's latest joint state, scene and θ, its drop counters and its ``PlanService``.

    One thread (the node's input callback group) feeds the inputs; ``counts`` and
    ``heartbeat_values`` may be read from any thread.

    Args:
        optimizer: the planner (its model gives joint names, limits and frames).
        space: the θ layout.
        config: the node's parameters (world frame, ``max_pending``, id).
        fingerprint: ``PlannerSpec.fingerprint()``, announced in the heartbeat (a tuner uses only
            planners whose plans equal its own).
        on_live, on_chunk, log_error: the ``PlanService`` callbacks (they run in its worker).
    """

    def __init__(
        self,
        optimizer: MotionOptimizer,
        space: ParameterSpace,
        config: PlannerConfig,
        *,
        fingerprint: str,
        on_live: Callable[[PlanResultLike, str], bool],
        on_chunk: Callable[[list[tuple[str, PlanResultLike]]], None],
        log_error: Callable[[str], None],
    ) -> None:
        self.model: ArmModel = optimizer.model
        model = self.model
        self.space = space
        self.config = config
        self.world_frame = config.world_frame
        self._lock = threading.Lock()  # the drop counters
        self._dropped = {name: 0 for name in INPUTS}
        self.q_latest: np.ndarray | None = None
        self.obstacles: tuple[Any, ...] = ()
        self.scene_ok = True
        self.theta = space.default_theta()
        self.theta_source = "default"
        self.durations: DurationModel | None = None
        label = ",".join(space.names)
        self.static_values: dict[str, object] = {
            "horizon": optimizer.options.horizon,
            "theta_names": label,
            "theta_hash": f"{zlib.crc32(label.encode()):08x}",
            "joint_names": ",".join(model.joint_names),
            "planner_hash": fingerprint,
            "session": secrets.token_hex(4),  # new at every start: a restart under the same id is visible
        }
        self.service = PlanService(
            optimizer,
            max_pending=config.max_pending,
            on_live=on_live,
            on_chunk=on_chunk,
            log_error=log_error,
            name=f"{config.planner_id}-solver",
        )

    # ------------------------------------------------------------------ drops
    def drop(self, what: str, count: int = 1) -> None:
        """Count ``count`` refused inputs of kind ``what`` (one of ``INPUTS``)."""
        with self._lock:
            self._dropped[what] += count

    def check_frame(self, frame: str, where: str) -> None:
        """``PlannerInputError`` unless ``frame`` is the world frame or ''."""
        if frame not in ("", self.world_frame):
            raise PlannerInputError(
                f"{where}.header.frame_id {frame!r} is not the world frame {self.world_frame!r}"
            )

    def check_marker_frames(self, frames: Sequence[str | None]) -> None:
        """``check_frame`` for each marker of a scene (``None``: a marker that adds nothing)."""
        for k, frame in enumerate(frames):
            if frame is not None:
                self.check_frame(frame, f"MarkerArray.markers[{k}]")

    # ------------------------------------------------------------------ inputs
    def set_joint_state(self, q: np.ndarray) -> None:
        """Take ``q`` (model order) as the start of live plans, clipped into the limits."""
        self._check_limits(q, JOINT_LIMIT_TOLERANCE, "JointState.position")
        self.q_latest = np.clip(q, self.model.lower, self.model.upper)

    def set_scene(self, obstacles: Sequence[Any]) -> None:
        self.obstacles, self.scene_ok = tuple(obstacles), True

    def scene_failed(self, error: Exception) -> PlannerInputError:
        """An invalid scene turns live planning off until a valid one arrives; the error to report."""
        self.scene_ok = False
        return PlannerInputError(f"{error}; live planning is off until a valid scene arrives")

    def set_theta(self, theta: np.ndarray, durations: DurationModel | None = None) -> None:
        """A new θ and the duration model it came with (``None``: the planner's fixed duration)."""
        self.space.decode(theta)  # raises on a θ the space refuses
        self.theta, self.theta_source = np.array(theta, dtype=float), "topic"
        self.durations = durations

    @property
    def theta_id(self) -> str:
        """Short id of the θ live goals are planned with (the tuner logs the same id)."""
        return theta_id(self.theta)

    def joint_goal(self, positions: np.ndarray) -> JointGoal:
        self._check_limits(positions, 0.0, "goal_joints position")
        return JointGoal(positions=positions)

    def check_goal_frame(self, goal: Any) -> None:
        """``RobotModelError`` when a goal (live or requested) names a frame the arm does not have."""
        if getattr(goal, "frame", None) is not None:
            self.model.frame_id(goal.frame)

    def live_context(self, goal: Any) -> PlanningContext:
        """The context a live goal is planned in, or ``PlannerInputError`` (see the module docstring)."""
        if self.q_latest is None:
            raise PlannerInputError(
                "no valid joint state has been received on joint_states yet; "
                "cannot plan from an unknown start"
            )
        if not self.scene_ok:
            raise PlannerInputError(
                "the last scene message was invalid; live planning is off until a valid scene arrives"
            )
        self.check_goal_frame(goal)
        context = PlanningContext(q_start=self.q_latest, goal=goal, obstacles=self.obstacles)
        return timed_context(context, self.model, self.durations)

    def submit_live(self, goal: Any) -> None:
        """Queue a live goal with the current θ ahead of every request; ``PlannerInputError`` if refused."""
        context = self.live_context(goal)
        try:
            self.service.submit_live(context, self.space.decode(self.theta), tag=self.theta_id)
        except ServiceBusy as err:
            raise PlannerInputError(f"{err}; goal dropped") from err

    def refuse(self, key: str | None, error: Exception) -> Refusal:
        """Count a request that cannot be used; its ``rejected`` answer."""
        self.drop("request")
        return Refusal(key, "rejected", str(error))

    def submit_requests(self, items: Sequence[Any]) -> list[Refusal]:
        """Queue the usable requests of one message as one chunk; the answers owed to the others.

        ``items`` are decoded requests or records that could not be decoded (with an ``error``).
        A request naming a frame the arm does not have is rejected; when the chunk does not fit
        (``max_pending``) each of its requests is answered ``busy``.
        """
        refusals, accepted = [], []
        for item in items:
            try:
                error = getattr(item, "error", None)
                if isinstance(error, Exception):
                    raise error
                self.check_goal_frame(item.context.goal)
                accepted.append(item)
            except DlmiocError as err:
                refusals.append(self.refuse(getattr(item, "key", None), err))
        try:
            self.service.submit_chunk(accepted)
        except ServiceBusy:
            self.drop("request", len(accepted))
            busy = f"planner {self.config.planner_id} has {self.config.max_pending} plans pending"
            refusals += [Refusal(item.key, "busy", busy) for item in accepted]
        return refusals

    def _check_limits(self, q: np.ndarray, tolerance: float, where: str) -> None:
        q = np.asarray(q, dtype=float)
        bad = (q < self.model.lower - tolerance) | (q > self.model.upper + tolerance)
        if np.any(bad):
            names = [self.model.joint_names[i] for i in np.flatnonzero(bad)]
            raise PlannerInputError(
                f"{where} leave the joint limits (tolerance {tolerance}) for joints {names}"
            )

    # ------------------------------------------------------------------ reports (any thread)
    def counts(self) -> dict[str, int]:
        """The heartbeat counters: served, failed, live_plans, pending (the service's) and the drops."""
        out = self.service.counts()
        with self._lock:
            out.update({f"dropped_{name}": count for name, count in self._dropped.items()})
            out["dropped"] = sum(self._dropped.values())
        return out

    def heartbeat_values(self) -> dict[str, object]:
        return {
            **self.counts(),
            **self.static_values,
            "theta_source": self.theta_source,
            "theta_id": self.theta_id,
            "timing": self.timing_text,
        }

    @property
    def timing_text(self) -> str:
        """How live goals are timed, for the heartbeat."""
        d = self.durations
        if d is None:
            return "fixed duration parameter"
        bounds = f"in [{d.low:.3g}, {d.high:.3g}] s"
        return f"learned: {d.intercept:.3g} s + {d.slope:.3g} s/m × distance, {bounds}"

    def heartbeat_level(self) -> tuple[int, str]:
        """Diagnostic level and message: a warning while live planning is off."""
        return (0, "ok") if self.scene_ok else (1, "invalid scene: live planning off")

    def close(self) -> None:
        """Stop the service after the plan it is solving."""
        self.service.close()
