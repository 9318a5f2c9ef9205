"""Vectorized obstacle geometry: signed distances, their gradients, and cylindrical coordinates.

All functions take points of shape (..., 3) in metres (world frame) and broadcast over the
leading axes.
"""

from __future__ import annotations

import numpy as np

from dlmioc_ros.planning.scene import Cylinder, Obstacle, Sphere

__all__ = ["signed_distance", "cylindrical_coordinates", "obstacle_axis_frame"]

_EPS = 1e-12


def signed_distance(points: np.ndarray, obstacle: Obstacle) -> tuple[np.ndarray, np.ndarray]:
    """Signed distance of points to an obstacle surface (negative inside) and its gradient.

    Returns distances (...,) in metres and unit-ish gradients (..., 3).
    """
    if isinstance(obstacle, Sphere):
        diff = points - obstacle.center
        norm = np.sqrt(np.sum(diff * diff, axis=-1))
        grad = diff / np.maximum(norm, _EPS)[..., None]
        return norm - obstacle.radius, grad
    if isinstance(obstacle, Cylinder):
        return _capped_cylinder_distance(points, obstacle)
    raise TypeError(f"unsupported obstacle type {type(obstacle).__name__}")


def _capped_cylinder_distance(points: np.ndarray, cyl: Cylinder) -> tuple[np.ndarray, np.ndarray]:
    axis = cyl.axis
    diff = points - cyl.center
    along = diff @ axis
    perp = diff - along[..., None] * axis
    rho = np.sqrt(np.sum(perp * perp, axis=-1))
    e_r = perp / np.maximum(rho, _EPS)[..., None]
    e_z = np.sign(along)[..., None] * axis
    d_rad = rho - cyl.radius  # > 0 outside the mantle
    d_ax = np.abs(along) - cyl.half_length  # > 0 beyond a cap
    outside_r = np.maximum(d_rad, 0.0)
    outside_a = np.maximum(d_ax, 0.0)
    out_norm = np.sqrt(outside_r**2 + outside_a**2)
    inside = np.minimum(np.maximum(d_rad, d_ax), 0.0)
    dist = out_norm + inside
    # Gradient: outside -> direction to the nearest surface point; inside -> the nearer face.
    safe = np.maximum(out_norm, _EPS)[..., None]
    grad_out = (outside_r[..., None] * e_r + outside_a[..., None] * e_z) / safe
    grad_in = np.where((d_rad >= d_ax)[..., None], e_r, e_z)
    grad = np.where((out_norm > 0.0)[..., None], grad_out, grad_in)
    return dist, grad


def obstacle_axis_frame(obstacle: Obstacle) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Centre, axis and two unit vectors b1, b2 completing a right-handed frame (axis = b1 × b2)."""
    axis = obstacle.axis
    helper = np.array([1.0, 0.0, 0.0]) if abs(axis[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    b1 = helper - (helper @ axis) * axis
    b1 /= np.linalg.norm(b1)
    b2 = np.cross(axis, b1)
    return obstacle.center, axis, b1, b2


def cylindrical_coordinates(
    points: np.ndarray, frame: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Radius ρ and angle ϑ of points around an obstacle axis, and their gradients.

    ``frame`` is ``obstacle_axis_frame(obstacle)`` (computed once per problem).
    Returns ρ (...,), ϑ (...,) in (−π, π], ∇ρ = e_r (..., 3) and ∇ϑ = e_ϑ / ρ (..., 3).
    """
    center, axis, b1, b2 = frame
    diff = points - center
    perp = diff - (diff @ axis)[..., None] * axis
    u, v = perp @ b1, perp @ b2
    rho = np.sqrt(u * u + v * v)
    safe_rho = np.maximum(rho, 1e-9)
    # In the (b1, b2) basis e_r = (u, v)/ρ and e_ϑ = axis × e_r = (−v, u)/ρ.
    e_r = perp / safe_rho[..., None]
    grad_theta = (u[..., None] * b2 - v[..., None] * b1) / (safe_rho**2)[..., None]
    return rho, np.arctan2(v, u), e_r, grad_theta
