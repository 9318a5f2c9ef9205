"""Policy parameters θ: named cost weights, their normalization factors and the |θ| encoding.

The paper's encoding: every search dimension lives in a domain like [0, 10]; the planner uses the raw
weight ``|θ_i| * factor_i``.  The factors were set by hand so that θ_i = 5 (mid-domain) gives a smooth,
plausible reach in free space; the absolute value keeps every weight non-negative without bounds.

The registry lists every weight the optimizer knows.  A ``ParameterSpace`` exposes a chosen subset
(up to ~25) to the tuner; the others keep their default raw values.
"""

from __future__ import annotations

import zlib

from dataclasses import dataclass, field
from typing import Mapping, Sequence, cast

import numpy as np

from dlmioc_ros.planning.scene import PlanningError

__all__ = [
    "COST_WEIGHT_SCALARS",
    "TERM_NAMES",
    "CostWeights",
    "ParameterSpec",
    "ParameterSpace",
    "parameter_registry",
    "default_exposed",
    "DEFAULT_EXPOSED",
    "theta_id",
]


@dataclass(frozen=True)
class ParameterSpec:
    """One entry of θ.

    Attributes:
        name: unique name, e.g. ``joint_velocity/lwr_a1_joint``.
        meaning: one line for humans.
        factor: normalization factor; raw weight = |θ| × factor.
        default_raw: raw weight used when the entry is not exposed to the tuner.
    """

    name: str
    meaning: str
    factor: float
    default_raw: float

    def __post_init__(self) -> None:
        if not (np.isfinite(self.factor) and self.factor > 0):
            raise PlanningError(f"ParameterSpec.factor of {self.name!r} must be > 0, got {self.factor!r}")
        if not (np.isfinite(self.default_raw) and self.default_raw >= 0):
            raise PlanningError(
                f"ParameterSpec.default_raw of {self.name!r} must be >= 0, got {self.default_raw!r}"
            )


@dataclass(frozen=True)
class CostWeights:
    """Raw (decoded) weights of every cost term; all >= 0.

    Attributes:
        joint_velocity: (n,) per-joint weight of Σ_t q̇_j² dt  [1/(rad/s)² per s].
        joint_acceleration: (n,) per-joint weight of Σ_t q̈_j² dt.
        task_velocity: weight of the ambient Euclidean part of ½ Σ_t Σ_k ‖d/dt φ(x_k)‖² dt.
        cylinder_radial: weight of the radial velocity in each obstacle's cylindrical frame.
        cylinder_angular: weight of the angular (tangential) velocity in that frame.
        joint_limit: weight of the joint-limit proximity penalty (margin ε from the options).
        posture: weight of ½ Σ_t ‖q_t − q_default‖² dt.
        orientation: weight of ½ Σ_t ‖n − R(q_t) a‖² dt (body axis a towards world direction n).
        terminal_posture: weight of ½ ‖q_T − q_default‖² at t = T.
        grasp_axis: weight of the pull of the palm to the object's axis in the horizontal plane.
        grasp_center: weight of the quadratic pull to the object's centre-of-mass height.
        grasp_ends: weight of the barriers away from the object's top and bottom.
        grasp_surface: (3,) α of the surface-width feature cost exp(αᵀ f_w(z)) − 1.
        grasp_surface_scale: overall weight of that surface cost.
    """

    joint_velocity: np.ndarray
    joint_acceleration: np.ndarray
    task_velocity: float = 0.0
    cylinder_radial: float = 0.0
    cylinder_angular: float = 0.0
    joint_limit: float = 0.0
    posture: float = 0.0
    orientation: float = 0.0
    terminal_posture: float = 0.0
    grasp_axis: float = 0.0
    grasp_center: float = 0.0
    grasp_ends: float = 0.0
    grasp_surface: np.ndarray = field(default_factory=lambda: np.zeros(3))
    grasp_surface_scale: float = 0.0

    def __post_init__(self) -> None:
        for name in ("joint_velocity", "joint_acceleration", "grasp_surface"):
            arr = np.array(getattr(self, name), dtype=float)
            if arr.ndim != 1 or not np.all(np.isfinite(arr)):
                raise PlanningError(f"CostWeights.{name} must be a finite 1-D array, got shape {arr.shape}")
            if name != "grasp_surface" and np.any(arr < 0):
                raise PlanningError(f"CostWeights.{name} must be >= 0")
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)
        if self.joint_velocity.shape != self.joint_acceleration.shape:
            raise PlanningError(
                f"CostWeights.joint_velocity {self.joint_velocity.shape} and joint_acceleration "
                f"{self.joint_acceleration.shape} must have the same shape"
            )
        if self.grasp_surface.shape != (3,):
            raise PlanningError(
                f"CostWeights.grasp_surface must have shape (3,), got {self.grasp_surface.shape}"
            )
        for name in _SCALAR_FIELDS:
            value = float(getattr(self, name))
            if not (np.isfinite(value) and value >= 0):
                raise PlanningError(f"CostWeights.{name} must be finite and >= 0, got {value!r}")
            object.__setattr__(self, name, value)

    def to_vector(self) -> np.ndarray:
        """(2n + 14,) all weights: joint_velocity (n), joint_acceleration (n), the scalar weights in
        ``COST_WEIGHT_SCALARS`` order, grasp_surface (3); exact (``from_vector`` inverts it)."""
        scalars = np.array([getattr(self, name) for name in _SCALAR_FIELDS], dtype=float)
        return np.concatenate([self.joint_velocity, self.joint_acceleration, scalars, self.grasp_surface])

    def overall_scale(self) -> float:
        """A positive scale σ with σ(s·w) = s·σ(w) and σ = 1 at the hand-tuned weights (θ = 5).

        The mean of w_i / (5 factor_i) over the weights that scale the objective linearly (all but
        the α of ``grasp_surface``, which enters an exponential).  The optimizer divides the
        objective by σ, so its iterations do not depend on the overall scale of θ, which the
        plan does not depend on either.  1 when every weight is zero.
        """
        n = self.joint_velocity.shape[0]
        ratios = np.concatenate(
            [
                self.joint_velocity / _JOINT_FACTORS["joint_velocity"],
                self.joint_acceleration / _JOINT_FACTORS["joint_acceleration"],
                [getattr(self, name) / _SCALAR_FACTORS[name] for name in _SCALAR_FIELDS],
            ]
        )
        sigma = float(np.sum(ratios)) / (5.0 * (2 * n + len(_SCALAR_FIELDS)))
        return sigma if sigma > 0.0 else 1.0

    def scaled(self, factor: float) -> "CostWeights":
        """Every linear weight times ``factor`` (> 0); ``grasp_surface`` (α) unchanged."""
        return CostWeights(
            joint_velocity=self.joint_velocity * factor,
            joint_acceleration=self.joint_acceleration * factor,
            grasp_surface=self.grasp_surface.copy(),
            **{name: float(getattr(self, name)) * factor for name in _SCALAR_FIELDS},
        )

    @classmethod
    def from_vector(cls, values: np.ndarray) -> "CostWeights":
        """The inverse of ``to_vector``; PlanningError for a length that is not 2n + 14."""
        values = np.asarray(values, dtype=float)
        extra = len(_SCALAR_FIELDS) + 3
        n2 = values.shape[0] - extra if values.ndim == 1 else -1
        if n2 < 2 or n2 % 2:
            raise PlanningError(
                f"CostWeights vector must have 2n + {extra} entries (n >= 1), got shape {values.shape}"
            )
        n = n2 // 2
        scalars = values[2 * n : 2 * n + len(_SCALAR_FIELDS)]
        return cls(
            joint_velocity=values[:n].copy(),
            joint_acceleration=values[n : 2 * n].copy(),
            grasp_surface=values[-3:].copy(),
            **{name: float(v) for name, v in zip(_SCALAR_FIELDS, scalars)},
        )


# (name, meaning, factor, default raw).  Factors: θ = 5 gives the hand-tuned raw weight.
_SCALAR_SPECS: tuple[tuple[str, str, float, float], ...] = (
    ("task_velocity", "task-space (Euclidean) velocity of the key points", 0.4, 2.0),
    ("cylinder_radial", "radial velocity near obstacles (cylindrical metric)", 0.4, 2.0),
    ("cylinder_angular", "angular velocity near obstacles (cylindrical metric)", 0.4, 2.0),
    ("joint_limit", "joint-limit proximity penalty", 20.0, 100.0),
    ("posture", "running posture potential towards q_default", 0.02, 0.1),
    ("orientation", "orientation potential (body axis towards a world direction)", 0.1, 0.0),
    ("terminal_posture", "terminal posture potential at t = T", 0.1, 0.5),
    ("grasp_axis", "terminal pull of the palm to the object axis", 20.0, 100.0),
    ("grasp_center", "terminal pull to the object's centre-of-mass height", 2.0, 10.0),
    ("grasp_ends", "terminal barriers away from the object's top and bottom", 2.0, 10.0),
    ("grasp_surface_scale", "weight of the surface-width grasp cost", 2.0, 0.0),
)
_SCALAR_FIELDS = tuple(name for name, _, _, _ in _SCALAR_SPECS)
_SCALAR_FACTORS = {name: factor for name, _, factor, _ in _SCALAR_SPECS}
_JOINT_FACTORS = {"joint_velocity": 0.2, "joint_acceleration": 0.002}

COST_WEIGHT_SCALARS = _SCALAR_FIELDS
"""The scalar fields of ``CostWeights`` in ``CostWeights.to_vector`` order."""

TERM_NAMES: tuple[str, ...] = (
    "joint_velocity",
    "joint_acceleration",
    *(name for name in _SCALAR_FIELDS if not name.startswith("grasp_")),
    "grasp",
)
"""The cost terms ``Problem.evaluate`` reports: one per weight of the same name, except that the
``grasp_*`` weights together shape the one terminal ``grasp`` potential."""
_SURFACE_FEATURES = ("width", "width_slope", "width_curvature")


def parameter_registry(joint_names: Sequence[str]) -> tuple[ParameterSpec, ...]:
    """Every θ entry the optimizer understands, for an arm with these joints."""
    specs: list[ParameterSpec] = []
    for joint in joint_names:
        specs.append(
            ParameterSpec(
                f"joint_velocity/{joint}",
                f"velocity penalty of {joint}",
                _JOINT_FACTORS["joint_velocity"],
                1.0,
            )
        )
    for joint in joint_names:
        specs.append(
            ParameterSpec(
                f"joint_acceleration/{joint}",
                f"acceleration penalty of {joint}",
                _JOINT_FACTORS["joint_acceleration"],
                0.01,
            )
        )
    for name, meaning, factor, default in _SCALAR_SPECS:
        specs.append(ParameterSpec(name, meaning, factor, default))
    for feature in _SURFACE_FEATURES:
        # α enters non-linearly (inside an exponential); |θ| × factor keeps it >= 0.
        specs.append(
            ParameterSpec(f"grasp_surface/{feature}", f"α for the surface {feature} feature", 0.2, 0.0)
        )
    return tuple(specs)


# A reasonable default policy: what shapes a reach (joint-space vs task-space, obstacles, posture).
DEFAULT_EXPOSED: tuple[str, ...] = (
    "task_velocity",
    "cylinder_radial",
    "cylinder_angular",
    "posture",
    "terminal_posture",
)


def default_exposed(joint_names: Sequence[str]) -> tuple[str, ...]:
    """The default policy (d = n + 5): per-joint velocity weights plus ``DEFAULT_EXPOSED``."""
    return tuple(f"joint_velocity/{j}" for j in joint_names) + DEFAULT_EXPOSED


class ParameterSpace:
    """The θ the tuner searches: an ordered subset of the registry, the rest at default raw values.

    ``decode(theta)`` maps a search vector (any real numbers, typically in [0, 10]) to raw weights
    ``|θ| × factor``; ``encode(weights)`` is its inverse for non-negative θ.
    """

    def __init__(
        self,
        joint_names: Sequence[str],
        exposed: Sequence[str] | None = None,
        *,
        defaults: Mapping[str, float] | None = None,
    ) -> None:
        registry = parameter_registry(joint_names)
        self.joint_names = tuple(joint_names)
        self.registry: dict[str, ParameterSpec] = {spec.name: spec for spec in registry}
        if exposed is None:
            exposed = default_exposed(joint_names)
        unknown = [name for name in exposed if name not in self.registry]
        if unknown:
            raise PlanningError(f"unknown parameters {unknown}; known: {list(self.registry)}")
        if len(set(exposed)) != len(exposed):
            raise PlanningError(f"exposed parameters contain duplicates: {list(exposed)}")
        if not exposed:
            raise PlanningError("a ParameterSpace needs at least one exposed parameter")
        self.names: tuple[str, ...] = tuple(exposed)
        self.factors = np.array([self.registry[name].factor for name in self.names])
        self._raw_defaults = {spec.name: spec.default_raw for spec in registry}
        for name, value in (defaults or {}).items():
            if name not in self.registry:
                raise PlanningError(f"unknown parameter {name!r} in defaults")
            if not (np.isfinite(value) and value >= 0):
                raise PlanningError(f"default raw weight of {name!r} must be finite and >= 0, got {value!r}")
            self._raw_defaults[name] = float(value)

    @property
    def dim(self) -> int:
        return len(self.names)

    def raw_values(self, theta: np.ndarray) -> dict[str, float]:
        """All raw weights by name for a search vector θ (shape (dim,))."""
        theta = np.asarray(theta, dtype=float)
        if theta.shape != (self.dim,):
            raise PlanningError(
                f"theta must have shape ({self.dim},) for {list(self.names)}, got {theta.shape}"
            )
        if not np.all(np.isfinite(theta)):
            raise PlanningError(f"theta contains NaN or inf: {theta}")
        raw = dict(self._raw_defaults)
        raw.update(zip(self.names, np.abs(theta) * self.factors))
        return raw

    def decode(self, theta: np.ndarray) -> CostWeights:
        raw = self.raw_values(theta)
        return CostWeights(
            joint_velocity=np.array([raw[f"joint_velocity/{j}"] for j in self.joint_names]),
            joint_acceleration=np.array([raw[f"joint_acceleration/{j}"] for j in self.joint_names]),
            grasp_surface=np.array([raw[f"grasp_surface/{f}"] for f in _SURFACE_FEATURES]),
            **{name: raw[name] for name in _SCALAR_FIELDS},
        )

    def encode(self, raw: Mapping[str, float]) -> np.ndarray:
        """θ (non-negative) for raw weights of the exposed names (missing names: their defaults)."""
        values = [raw.get(name, self._raw_defaults[name]) for name in self.names]
        return cast(np.ndarray, np.asarray(values, dtype=float) / self.factors)

    def default_theta(self) -> np.ndarray:
        return self.encode({})

    def describe(self) -> list[dict[str, object]]:
        """Rows of (index, name, meaning, factor) for reports and READMEs."""
        return [
            {"index": i, "name": n, "meaning": self.registry[n].meaning, "factor": self.registry[n].factor}
            for i, n in enumerate(self.names)
        ]


def theta_id(theta: np.ndarray) -> str:
    """A short id of a θ (CRC-32 of its float64 bytes, 8 hex digits): the tuner logs it when it
    publishes θ and the planner stamps it on every live plan, so a robot log can tell which policy
    produced a motion."""
    return f"{zlib.crc32(np.ascontiguousarray(theta, dtype=np.float64).tobytes()):08x}"
