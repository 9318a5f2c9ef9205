"""Arm model: URDF / robot_description -> Pinocchio, key points, whole-trajectory kinematics.

No rclpy here: the nodes hand this module a file path or an XML string.
"""

from __future__ import annotations

from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np
import pinocchio as pin

from dlmioc_ros.errors import DlmiocError

__all__ = [
    "ArmModel",
    "FrameJacobians",
    "KeyPoint",
    "RobotModelError",
    "TrajectoryKinematics",
    "bundled_urdf_path",
    "default_lwr_barrett_model",
    "default_lwr_model",
    "LWR_BARRETT_KEY_POINTS",
    "LWR_KEY_POINTS",
    "LWR_DEFAULT_POSTURE",
]


class RobotModelError(DlmiocError, ValueError):
    """The robot description cannot be loaded or a frame / joint does not exist.

    A ValueError, so callers that reject bad input catch it with the planner's errors.
    """


@dataclass(frozen=True)
class KeyPoint:
    """A point on the robot body used by costs, losses and obstacle constraints.

    Attributes:
        frame: name of a Pinocchio frame (URDF link or joint) whose origin is the point.
        radius: collision radius in metres of a sphere around the point; obstacle
            constraints keep ``distance - radius >= margin``.
    """

    frame: str
    radius: float = 0.0

    def __post_init__(self) -> None:
        if not self.frame:
            raise RobotModelError("KeyPoint.frame must be a non-empty frame name")
        if not (np.isfinite(self.radius) and self.radius >= 0.0):
            raise RobotModelError(f"KeyPoint.radius must be finite and >= 0, got {self.radius!r}")


# Key points of the bundled LWR: spheres that cover the links for obstacle avoidance.
LWR_KEY_POINTS: tuple[KeyPoint, ...] = (
    KeyPoint("lwr_upper_arm_mid", 0.07),
    KeyPoint("lwr_elbow", 0.07),
    KeyPoint("lwr_forearm_mid", 0.065),
    KeyPoint("lwr_wrist", 0.065),
    KeyPoint("lwr_palm", 0.05),
    KeyPoint("lwr_fingertip", 0.04),
)
# A relaxed, elbow-up posture well inside the joint limits (radians, joint order a1..a7).
LWR_DEFAULT_POSTURE: tuple[float, ...] = (0.0, -0.5, 0.0, 1.2, 0.0, -0.6, 0.0)


@dataclass(frozen=True)
class TrajectoryKinematics:
    """Key-point kinematics of T configurations, all in the model's world frame.

    Attributes:
        positions: (T, K, 3) key-point positions in metres.
        jacobians: (T, K, 3, n) translational Jacobians d position / d q (metres per radian),
            ``None`` when only positions were asked for.
    """

    positions: np.ndarray
    jacobians: np.ndarray | None


class FrameJacobians:
    """Frame Jacobians of N configurations in factored form: what the planner's hot path needs.

    Every frame Jacobian (LOCAL_WORLD_ALIGNED) of a chain of 1-DoF joints follows from one (6, n)
    spatial Jacobian per configuration — the joints' twists at the world origin, rows (v; ω) —
    and the frame's position p: linear part mask ⊙ (v + ω × p), angular part mask ⊙ ω, with mask
    the joints that move the frame.  Keeping this form (N × 6 × n numbers instead of N × F × 6 × n)
    makes the kinematics cheap, and ``project`` contracts row vectors with the linear parts without
    ever forming them (obstacle-distance gradients of many key points).

    Indexing ``jac[t, f]`` / ``jac[t, f, rows]`` (t, f: int, slice or index array, not both arrays)
    expands those Jacobians densely, like the (N, F, 6, n) array ``ArmModel.kinematics`` returns.

    Attributes:
        positions: (N, F, 3) frame positions.
        spatial: (N, 6, n) joint twists at the world origin (rows 0-2 v, 3-5 ω; world axes).
        mask: (F, n) 1 where joint j moves frame f, else 0.
    """

    def __init__(self, positions: np.ndarray, spatial: np.ndarray, mask: np.ndarray) -> None:
        self.positions, self.spatial, self.mask = positions, spatial, mask

    @property
    def shape(self) -> tuple[int, int, int, int]:
        n_t, n_f = self.positions.shape[:2]
        return n_t, n_f, 6, self.spatial.shape[-1]

    def configurations(self, selection: slice) -> "FrameJacobians":
        """The same frames at a slice of the configurations (views, no copies)."""
        return FrameJacobians(self.positions[selection], self.spatial[selection], self.mask)

    def __getitem__(self, key: tuple[Any, ...]) -> np.ndarray:
        t, f, *rest = key
        if np.ndim(t) and np.ndim(f):
            raise IndexError("FrameJacobians: index configurations or frames with an array, not both")
        spatial = self.spatial[t]
        if not isinstance(f, (int, np.integer)):  # a frame axis remains: broadcast the twists over it
            spatial = spatial[..., None, :, :]
        jac = _expand(self.positions[t, f], spatial, self.mask[f])
        if len(rest) > 2:
            raise IndexError("FrameJacobians: at most four indices (configuration, frame, row, column)")
        return jac[(Ellipsis, *rest, *[slice(None)] * (2 - len(rest)))] if rest else jac

    def dense(self) -> np.ndarray:
        """(N, F, 6, n) every frame Jacobian."""
        return _expand(self.positions, self.spatial[:, None], self.mask)

    def project(self, vectors: np.ndarray, frames: np.ndarray) -> np.ndarray:
        """(N, K, n) rows uᵀ J_lin of vectors u (N, K, 3) with the linear Jacobians of ``frames``.

        uᵀ (v + ω × p) = uᵀ v + (p × u)ᵀ ω: one (K, 6) × (6, n) product per configuration.
        """
        p = self.positions[:, frames]
        coefficients = np.empty(vectors.shape[:-1] + (6,))
        coefficients[..., :3] = vectors
        px, py, pz = p[..., 0], p[..., 1], p[..., 2]
        ux, uy, uz = vectors[..., 0], vectors[..., 1], vectors[..., 2]
        coefficients[..., 3] = py * uz - pz * uy
        coefficients[..., 4] = pz * ux - px * uz
        coefficients[..., 5] = px * uy - py * ux
        out: np.ndarray = coefficients @ self.spatial
        out *= self.mask[frames]
        return out


def _expand(pos: np.ndarray, spatial: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """Dense frame Jacobians (..., 6, n) from positions (..., 3), twists (..., 6, n), mask (..., n)."""
    v, w = spatial[..., :3, :], spatial[..., 3:, :]
    p = pos[..., :, None]
    shape = np.broadcast_shapes(p.shape[:-2], spatial.shape[:-2], mask.shape[:-1])
    jac = np.empty(shape + spatial.shape[-2:])
    jac[..., 0, :] = v[..., 0, :] + w[..., 1, :] * p[..., 2, :] - w[..., 2, :] * p[..., 1, :]
    jac[..., 1, :] = v[..., 1, :] + w[..., 2, :] * p[..., 0, :] - w[..., 0, :] * p[..., 2, :]
    jac[..., 2, :] = v[..., 2, :] + w[..., 0, :] * p[..., 1, :] - w[..., 1, :] * p[..., 0, :]
    jac[..., 3:, :] = w
    jac *= mask[..., None, :]
    return jac


class ArmModel:
    """A fixed-base serial arm loaded into Pinocchio with a chosen set of key points.

    The active joints and their order come from the model (``joint_names``); arrays of
    configurations are (n,) or (T, n) in that order, in radians.  Only single-DoF joints
    (revolute, prismatic) are supported; other joints can be locked with ``locked_joints``.
    """

    def __init__(
        self,
        model: pin.Model,
        *,
        key_points: Sequence[KeyPoint],
        end_effector: str,
        default_posture: Sequence[float] | None = None,
    ) -> None:
        if model.nq != model.nv:
            raise RobotModelError(
                f"only single-DoF joints are supported (nq={model.nq}, nv={model.nv}); "
                "lock continuous or floating joints with locked_joints"
            )
        if model.nq == 0:
            raise RobotModelError("the model has no active joints")
        self.model = model
        self.data = model.createData()  # created once; every call below reuses it
        self._mask_cache: dict[tuple[int, ...], np.ndarray] = {}
        self._batch = _BatchKinematics.build(model)  # None: a joint type it does not handle
        self.joint_names: tuple[str, ...] = tuple(model.names[1:])
        self.n_joints: int = model.nq
        lower = np.array(model.lowerPositionLimit, dtype=float)
        upper = np.array(model.upperPositionLimit, dtype=float)
        if not (np.all(np.isfinite(lower)) and np.all(np.isfinite(upper)) and np.all(lower < upper)):
            raise RobotModelError("every active joint needs finite position limits with lower < upper")
        self.lower = lower
        self.upper = upper
        self.velocity_limit = np.array(model.velocityLimit, dtype=float)
        if not key_points:
            raise RobotModelError("at least one key point is required")
        self.key_points: tuple[KeyPoint, ...] = tuple(key_points)
        self.key_point_names: tuple[str, ...] = tuple(kp.frame for kp in self.key_points)
        self.key_point_radii = np.array([kp.radius for kp in self.key_points], dtype=float)
        self._kp_ids = [self.frame_id(kp.frame) for kp in self.key_points]
        self.end_effector = end_effector
        self._ee_id = self.frame_id(end_effector)
        if default_posture is None:
            posture = 0.5 * (lower + upper)
        else:
            posture = np.asarray(default_posture, dtype=float)
            if posture.shape != (self.n_joints,):
                raise RobotModelError(
                    f"default_posture must have shape ({self.n_joints},), got {posture.shape}"
                )
        self.default_posture = posture

    # ----------------------------------------------------------------- construction
    @classmethod
    def from_urdf_file(
        cls,
        path: str | Path,
        *,
        key_points: Sequence[KeyPoint],
        end_effector: str,
        default_posture: Sequence[float] | None = None,
        locked_joints: Mapping[str, float] | None = None,
    ) -> "ArmModel":
        path = Path(path)
        if not path.is_file():
            raise RobotModelError(f"URDF file not found: {path}")
        return cls.from_urdf_string(
            path.read_text(),
            key_points=key_points,
            end_effector=end_effector,
            default_posture=default_posture,
            locked_joints=locked_joints,
        )

    @classmethod
    def from_urdf_string(
        cls,
        xml: str,
        *,
        key_points: Sequence[KeyPoint],
        end_effector: str,
        default_posture: Sequence[float] | None = None,
        locked_joints: Mapping[str, float] | None = None,
    ) -> "ArmModel":
        """Load from a ``robot_description`` XML string (robot_state_publisher's convention)."""
        if not xml or not xml.strip():
            raise RobotModelError("robot_description is empty")
        try:
            model = pin.buildModelFromXML(xml)
        except (RuntimeError, ValueError) as err:
            raise RobotModelError(f"cannot parse robot description: {err}") from err
        if locked_joints:
            model = _lock_joints(model, locked_joints)
        return cls(model, key_points=key_points, end_effector=end_effector, default_posture=default_posture)

    # ----------------------------------------------------------------- lookups
    def frame_id(self, name: str) -> int:
        """Pinocchio frame index of ``name``; raises RobotModelError for unknown frames."""
        if not self.model.existFrame(name):
            raise RobotModelError(f"unknown frame {name!r} in robot model {self.model.name!r}")
        return int(self.model.getFrameId(name))

    def joint_indices(self, names: Sequence[str]) -> np.ndarray:
        """Positions of ``names`` in ``joint_names``; raises RobotModelError for unknown joints."""
        index = {name: i for i, name in enumerate(self.joint_names)}
        missing = [name for name in names if name not in index]
        if missing:
            raise RobotModelError(f"unknown joints {missing}; the model has {list(self.joint_names)}")
        return np.array([index[name] for name in names], dtype=int)

    def within_limits(self, q: np.ndarray, *, tolerance: float = 0.0) -> bool:
        q = np.asarray(q, dtype=float)
        return bool(np.all(q >= self.lower - tolerance) and np.all(q <= self.upper + tolerance))

    def _as_trajectory(self, q: np.ndarray) -> np.ndarray:
        q = np.asarray(q, dtype=float)
        if q.ndim == 1:
            q = q[None, :]
        if q.ndim != 2 or q.shape[1] != self.n_joints:
            raise RobotModelError(f"configurations must have shape (T, {self.n_joints}), got {q.shape}")
        return q

    # ----------------------------------------------------------------- kinematics
    def key_point_kinematics(self, q: np.ndarray, *, jacobians: bool = True) -> TrajectoryKinematics:
        """Key-point positions (and translational Jacobians) for T configurations (T, n)."""
        pos, _, jac = self.kinematics(q, self._kp_ids, jacobians=jacobians)
        return TrajectoryKinematics(positions=pos, jacobians=None if jac is None else jac[:, :, :3])

    def key_point_positions(self, q: np.ndarray) -> np.ndarray:
        """(T, K, 3) key-point positions for configurations (T, n) (or (K, 3) for one (n,))."""
        q_arr = np.asarray(q, dtype=float)
        pos = self.key_point_kinematics(q_arr, jacobians=False).positions
        return pos[0] if q_arr.ndim == 1 else pos

    def frame_pose(
        self, q: np.ndarray, frame: str | int, *, jacobian: bool = False
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        """World pose of one frame over T configurations.

        Returns positions (T, 3), rotations (T, 3, 3) and, if asked, the (T, 6, n) Jacobian in
        LOCAL_WORLD_ALIGNED (rows 0-2 linear, 3-5 angular, world axes).
        """
        fid = self.frame_id(frame) if isinstance(frame, str) else int(frame)
        pos, rot, jac = self.kinematics(q, [fid], jacobians=jacobian, rotations=(0,))
        return pos[:, 0], rot[:, 0], None if jac is None else jac[:, 0]

    def end_effector_positions(self, q: np.ndarray) -> np.ndarray:
        """(T, 3) end-effector positions for configurations (T, n)."""
        return self.frame_pose(q, self._ee_id)[0]

    def kinematics(
        self, q: np.ndarray, frames: Sequence[int], *, jacobians: bool, rotations: Sequence[int] = ()
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        """Poses of several frames at once: the planner's hot path.

        Returns positions (T, F, 3), rotations (T, R, 3, 3) of the frames ``frames[i]`` for i in
        ``rotations``, and, if asked, Jacobians (T, F, 6, n) in LOCAL_WORLD_ALIGNED (rows 0-2
        linear, 3-5 angular, world axes).

        Chains of revolute / prismatic joints (every arm this package loads) go through a batch
        forward kinematics in numpy that composes each joint's transform for all T configurations
        at once: a Python loop over configurations and frames costs far more than the arithmetic
        once there are a few dozen key points.  Other joint types use ``kinematics_reference``
        (Pinocchio per configuration); tests hold the two to 1e-12.
        """
        traj = self._as_trajectory(q)
        if self._batch is None or traj.shape[0] < _BATCH_MIN_CONFIGURATIONS:
            return self.kinematics_reference(traj, frames, jacobians=jacobians, rotations=rotations)
        pos, rot, factored = self.frame_kinematics(traj, frames, jacobians=jacobians, rotations=rotations)
        return pos, rot, None if factored is None else factored.dense()

    def frame_kinematics(
        self, q: np.ndarray, frames: Sequence[int], *, jacobians: bool, rotations: Sequence[int] = ()
    ) -> tuple[np.ndarray, np.ndarray, FrameJacobians | None]:
        """``kinematics`` with the Jacobians in factored form (``FrameJacobians``): the same
        positions and rotations, and the same Jacobians when expanded."""
        traj = self._as_trajectory(q)
        if self._batch is None or traj.shape[0] < _BATCH_MIN_CONFIGURATIONS:
            pos, rot, spatial = self._reference_spatial(
                traj, frames, jacobians=jacobians, rotations=rotations
            )
        else:
            pos, rot, spatial = self._batch.kinematics(traj, frames, jacobians=jacobians, rotations=rotations)
        if spatial is None:
            return pos, rot, None
        return pos, rot, FrameJacobians(pos, spatial, self._support_mask(tuple(frames)))

    def _reference_spatial(
        self, traj: np.ndarray, frames: Sequence[int], *, jacobians: bool, rotations: Sequence[int]
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        """Positions, rotations and the (N, 6, n) WORLD joint Jacobians through Pinocchio."""
        model, data = self.model, self.data
        n_t = traj.shape[0]
        pos = np.empty((n_t, len(frames), 3))
        rot = np.empty((n_t, len(rotations), 3, 3))
        rotation_slot = {f: r for r, f in enumerate(rotations)}
        spatial = np.empty((n_t, 6, self.n_joints)) if jacobians else None
        for t in range(n_t):
            if spatial is not None:
                pin.computeJointJacobians(model, data, traj[t])  # also runs forward kinematics
                spatial[t] = data.J
            else:
                pin.forwardKinematics(model, data, traj[t])
            for f, fid in enumerate(frames):
                placement = pin.updateFramePlacement(model, data, fid)
                pos[t, f] = placement.translation
                if f in rotation_slot:
                    rot[t, rotation_slot[f]] = placement.rotation
        return pos, rot, spatial

    def kinematics_reference(
        self, q: np.ndarray, frames: Sequence[int], *, jacobians: bool, rotations: Sequence[int] = ()
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        """``kinematics`` through Pinocchio, one configuration at a time (the reference).

        Per configuration one Pinocchio pass computes the joint Jacobians in the WORLD frame;
        the frame Jacobians follow in numpy for all T at once (v_p = v_O + ω × p, masked by each
        frame's supporting joints).
        """
        traj = self._as_trajectory(q)
        n_t, n_f = traj.shape[0], len(frames)
        pos, rot, joint_jac = self._reference_spatial(traj, frames, jacobians=jacobians, rotations=rotations)
        if joint_jac is None:
            return pos, rot, None
        mask = self._support_mask(tuple(frames))  # (F, n)
        v = joint_jac[:, None, :3, :]  # (T, 1, 3, n) linear velocity at the world origin
        w = joint_jac[:, None, 3:, :]
        p = pos[:, :, :, None]  # (T, F, 3, 1)
        jac = np.empty((n_t, n_f, 6, self.n_joints))
        jac[:, :, 0] = v[:, :, 0] + w[:, :, 1] * p[:, :, 2] - w[:, :, 2] * p[:, :, 1]
        jac[:, :, 1] = v[:, :, 1] + w[:, :, 2] * p[:, :, 0] - w[:, :, 0] * p[:, :, 2]
        jac[:, :, 2] = v[:, :, 2] + w[:, :, 0] * p[:, :, 1] - w[:, :, 1] * p[:, :, 0]
        jac[:, :, 3:] = w
        jac *= mask[None, :, None, :]
        return pos, rot, jac

    def _support_mask(self, frames: tuple[int, ...]) -> np.ndarray:
        """(F, n) 1 where joint j moves frame f (j supports the frame's parent joint), else 0."""
        mask = self._mask_cache.get(frames)
        if mask is None:
            mask = np.zeros((len(frames), self.n_joints))
            for f, fid in enumerate(frames):
                for jid in self.model.supports[self.model.frames[fid].parentJoint]:
                    if jid > 0:
                        mask[f, self.model.joints[jid].idx_v] = 1.0
            self._mask_cache[frames] = mask
        return mask

    @property
    def key_point_frame_ids(self) -> tuple[int, ...]:
        return tuple(self._kp_ids)

    @property
    def end_effector_frame_id(self) -> int:
        return self._ee_id


# Pinocchio joint types the batch kinematics handles, with their fixed local axes (None: read it).
_REVOLUTE_AXES: dict[str, tuple[float, float, float] | None] = {
    "JointModelRX": (1.0, 0.0, 0.0),
    "JointModelRY": (0.0, 1.0, 0.0),
    "JointModelRZ": (0.0, 0.0, 1.0),
    "JointModelRevoluteUnaligned": None,
}
_PRISMATIC_AXES: dict[str, tuple[float, float, float] | None] = {
    "JointModelPX": (1.0, 0.0, 0.0),
    "JointModelPY": (0.0, 1.0, 0.0),
    "JointModelPZ": (0.0, 0.0, 1.0),
    "JointModelPrismaticUnaligned": None,
}


# Below this many configurations Pinocchio's per-configuration pass is faster than the batch (the
# batch pays a fixed numpy overhead per joint).
_BATCH_MIN_CONFIGURATIONS = 4


class _BatchKinematics:
    """Forward kinematics and frame Jacobians of a tree of 1-DoF joints for N configurations at once.

    Joint j's world pose is its parent's composed with its fixed placement and its motion
    (rotation about / translation along a local axis), for all N configurations in one numpy
    operation per joint.  Frame Jacobian columns: revolute ω_j × (p − o_j) and ω_j; prismatic a_j.
    """

    def __init__(
        self,
        parents: list[int],
        rotations: np.ndarray,
        translations: np.ndarray,
        axes: np.ndarray,
        revolute: np.ndarray,
        idx_v: np.ndarray,
        frame_joint: np.ndarray,
        frame_rotation: np.ndarray,
        frame_translation: np.ndarray,
        support: np.ndarray,
    ) -> None:
        self.parents = parents  # (J,) parent joint of joint j (joint 0 = universe)
        self.rotations, self.translations = rotations, translations  # joint placements in the parent
        self.axes, self.revolute, self.idx_v = axes, revolute, idx_v  # (J, 3), (J,), (J,)
        self.frame_joint = frame_joint  # (nframes,) parent joint of every frame
        self.frame_rotation, self.frame_translation = frame_rotation, frame_translation
        self.support = support  # (J, n) 1 where velocity index i moves joint j
        self._layouts: dict[tuple[int, ...], tuple[np.ndarray, np.ndarray, np.ndarray]] = {}  # by frames
        # Local transform of joint j as 4×4: A_j + x_j B_j + y_j C_j with (x, y) = (cos q, sin q)
        # for a revolute joint (a rotation by θ about a is aaᵀ + cos θ (I − aaᵀ) + sin θ [a]x) and
        # (q, 0) for a prismatic one; all placements folded in, so one product per joint remains.
        n_j = len(parents)
        self._A = np.zeros((n_j - 1, 4, 4))
        self._B = np.zeros((n_j - 1, 4, 4))
        self._C = np.zeros((n_j - 1, 4, 4))
        for j in range(1, n_j):
            place = np.eye(4)
            place[:3, :3], place[:3, 3] = rotations[j], translations[j]
            a = axes[j]
            outer = np.outer(a, a)
            A, B, C = np.eye(4), np.zeros((4, 4)), np.zeros((4, 4))
            if revolute[j]:
                A[:3, :3] = outer
                B[:3, :3] = np.eye(3) - outer
                C[:3, :3] = [[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]]
            else:
                B[:3, 3] = a
            self._A[j - 1], self._B[j - 1], self._C[j - 1] = place @ A, place @ B, place @ C
        self._q_of_joint = idx_v[1:]
        self._revolute_joints = revolute[1:]
        n_v = support.shape[1]
        self._order = np.zeros(n_v, dtype=int)  # joint of every velocity index
        self._order[idx_v[1:]] = np.arange(1, n_j)
        self._rev = revolute[self._order]  # (n,) bool
        self._axes_v = axes[self._order]  # (n, 3) local axes in velocity order
        frame_placements = np.zeros((len(frame_joint), 4, 4))
        frame_placements[:, :3, :3], frame_placements[:, :3, 3] = frame_rotation, frame_translation
        frame_placements[:, 3, 3] = 1.0
        self._frame_placements = frame_placements

    @classmethod
    def build(cls, model: pin.Model) -> "_BatchKinematics | None":
        n_j = model.njoints
        rotations = np.zeros((n_j, 3, 3))
        translations = np.zeros((n_j, 3))
        axes = np.zeros((n_j, 3))
        revolute = np.zeros(n_j, dtype=bool)
        idx_v = np.zeros(n_j, dtype=int)
        support = np.zeros((n_j, model.nv))
        rotations[0] = np.eye(3)
        for j in range(1, n_j):
            joint = model.joints[j]
            kind = joint.shortname()
            if kind in _REVOLUTE_AXES:
                axis = _REVOLUTE_AXES[kind]
                revolute[j] = True
            elif kind in _PRISMATIC_AXES:
                axis = _PRISMATIC_AXES[kind]
            else:
                return None
            axes[j] = np.asarray(joint.extract().axis if axis is None else axis, dtype=float)
            placement = model.jointPlacements[j]
            rotations[j] = placement.rotation
            translations[j] = placement.translation
            idx_v[j] = joint.idx_v
            for k in model.supports[j]:
                if k > 0:
                    support[j, model.joints[k].idx_v] = 1.0
        frames = model.frames
        return cls(
            parents=[int(p) for p in model.parents],
            rotations=rotations,
            translations=translations,
            axes=axes,
            revolute=revolute,
            idx_v=idx_v,
            frame_joint=np.array([f.parentJoint for f in frames], dtype=int),
            frame_rotation=np.array([f.placement.rotation for f in frames]),
            frame_translation=np.array([f.placement.translation for f in frames]),
            support=support,
        )

    def kinematics(
        self, q: np.ndarray, frames: Sequence[int], *, jacobians: bool, rotations: Sequence[int]
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        n_t, n_v = q.shape
        qj = q[:, self._q_of_joint]  # (N, J − 1) joint coordinate of every joint
        x = np.where(self._revolute_joints, np.cos(qj), qj)
        y = np.where(self._revolute_joints, np.sin(qj), 0.0)
        local = self._A + x[:, :, None, None] * self._B + y[:, :, None, None] * self._C  # (N, J−1, 4, 4)
        world = np.empty((len(self.parents), n_t, 4, 4))
        world[0] = np.eye(4)
        for j in range(1, len(self.parents)):
            np.matmul(world[self.parents[j]], local[:, j - 1], out=world[j])
        key = tuple(frames)
        layout = self._layouts.get(key)
        if layout is None:
            fids = np.asarray(frames, dtype=int)
            # Homogeneous frame origins in their parent joint's frame, one column per frame.
            layout = self._layouts[key] = (
                fids,
                self.frame_joint[fids],
                self._frame_placements[fids, :, 3].T.copy(),
            )
        fids, parent_joint, origins = layout
        # Every frame origin in every joint frame with one matrix product, then each frame's own
        # joint picked out: cheaper than a gather of F poses and F small products.
        n_j = len(self.parents)
        through = (world[:, :, :3].reshape(n_j * n_t * 3, 4) @ origins).reshape(n_j, n_t, 3, -1)
        pos = through[parent_joint, :, :, np.arange(len(fids))].transpose(1, 0, 2)  # (N, F, 3)
        rot = np.empty((n_t, len(rotations), 3, 3))
        for r, f in enumerate(rotations):
            rot[:, r] = world[parent_joint[f], :, :3, :3] @ self._frame_placements[fids[f], :3, :3]
        if not jacobians:
            return pos, rot, None
        # Joint twists at the world origin: revolute (o × ω, ω), prismatic (a, 0), world axes.
        joints = world[self._order]  # (n, N, 4, 4) in velocity order
        axis_w = (joints[:, :, :3, :3] @ self._axes_v[:, None, :, None])[..., 0]  # (n, N, 3)
        spatial = np.empty((n_t, 6, n_v))
        omega = spatial[:, 3:].transpose(2, 0, 1)  # (n, N, 3) view
        np.multiply(axis_w, self._rev[:, None, None], out=omega)
        o = joints[:, :, :3, 3]
        linear = spatial[:, :3].transpose(2, 0, 1)
        linear[..., 0] = o[..., 1] * omega[..., 2] - o[..., 2] * omega[..., 1]
        linear[..., 1] = o[..., 2] * omega[..., 0] - o[..., 0] * omega[..., 2]
        linear[..., 2] = o[..., 0] * omega[..., 1] - o[..., 1] * omega[..., 0]
        if not self._rev.all():
            linear += axis_w * ~self._rev[:, None, None]
        return pos, rot, spatial


def _lock_joints(model: pin.Model, locked: Mapping[str, float]) -> pin.Model:
    """Reduce ``model`` by fixing the named joints at the given positions (radians / metres)."""
    q_ref = pin.neutral(model)
    ids = []
    for name, value in locked.items():
        if not model.existJointName(name):
            raise RobotModelError(f"cannot lock unknown joint {name!r}")
        jid = model.getJointId(name)
        if model.joints[jid].nq != 1:
            raise RobotModelError(f"can only lock single-DoF joints, {name!r} has nq={model.joints[jid].nq}")
        q_ref[model.joints[jid].idx_q] = float(value)
        ids.append(jid)
    return pin.buildReducedModel(model, ids, q_ref)


def bundled_urdf_path(name: str = "kuka_lwr4.urdf") -> Path:
    """Path of a URDF shipped in ``dlmioc_ros/robots``."""
    path = Path(str(resources.files("dlmioc_ros") / "robots" / name))
    if not path.is_file():
        raise RobotModelError(f"no bundled URDF named {name!r}")
    return path


def default_lwr_model(*, key_points: Sequence[KeyPoint] = LWR_KEY_POINTS) -> ArmModel:
    """The bundled 7-DoF KUKA LWR 4+ arm with its default key points, end effector the palm."""
    return ArmModel.from_urdf_file(
        bundled_urdf_path(),
        key_points=key_points,
        end_effector="lwr_palm",
        default_posture=LWR_DEFAULT_POSTURE,
    )


# Key points of the Barrett-hand variant: the arm's, then the three finger tips.
LWR_BARRETT_KEY_POINTS: tuple[KeyPoint, ...] = LWR_KEY_POINTS[:5] + (
    KeyPoint("bh_f1_tip", 0.02),
    KeyPoint("bh_f2_tip", 0.02),
    KeyPoint("bh_f3_tip", 0.02),
)
# Hand rest posture by joint name: fingers half closed, finger 1 spread to a three-finger grip.
_BARRETT_REST = {
    "bh_spread_joint": 0.5,
    "bh_f1_flex_joint": 0.8,
    "bh_f2_flex_joint": 0.8,
    "bh_f3_flex_joint": 0.8,
}


def default_lwr_barrett_model(*, key_points: Sequence[KeyPoint] = LWR_BARRETT_KEY_POINTS) -> ArmModel:
    """The bundled LWR 4+ with a 4-DoF Barrett-style hand (11 joints, the paper's arm)."""
    xml = bundled_urdf_path("kuka_lwr4_barrett.urdf").read_text()
    probe = pin.buildModelFromXML(xml)
    rest = dict(zip((f"lwr_a{i}_joint" for i in range(1, 8)), LWR_DEFAULT_POSTURE)) | _BARRETT_REST
    posture = [rest[name] for name in probe.names[1:]]  # joint order comes from the model
    return ArmModel.from_urdf_string(
        xml, key_points=key_points, end_effector="lwr_palm", default_posture=posture
    )
