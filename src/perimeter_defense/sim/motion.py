"""How the agents move in one step: defenders along great circles of the dome, intruders
straight toward their breaching points on the ground (rules section 3)."""

from __future__ import annotations

import numpy as np

from perimeter_defense.sim.geometry import dome_to_cartesian


def move_on_dome(defenders: np.ndarray, target_azimuth: np.ndarray, angle: float) -> np.ndarray:
    """Rotate each defender by ``angle`` (radians of arc) toward the base point ``target_azimuth``.

    Great-circle motion; a defender on the base circle stays on it because the great circle
    through two base points is the base circle itself.

    Shapes:
        defenders ``(..., 2)``, target_azimuth ``(...)`` -> ``(..., 2)``.
    """
    d = dome_to_cartesian(defenders, 1.0)
    t = np.nan_to_num(target_azimuth)
    goal = np.stack([np.cos(t), np.sin(t), np.zeros_like(t)], axis=-1)
    cos_omega = np.clip(np.sum(d * goal, axis=-1), -1.0, 1.0)
    omega = np.arccos(cos_omega)
    # tangent direction toward the goal; for an antipodal goal, go over the top of the dome
    tangent = goal - cos_omega[..., None] * d
    norm = np.linalg.norm(tangent, axis=-1, keepdims=True)
    up = np.zeros_like(d)
    up[..., 2] = 1.0
    tangent = np.where(norm > 1e-12, tangent / np.maximum(norm, 1e-300), up)
    step = np.minimum(angle, omega)[..., None]
    new = np.cos(step) * d + np.sin(step) * tangent
    new = np.where((omega <= angle)[..., None], goal, new)
    new /= np.linalg.norm(new, axis=-1, keepdims=True)
    psi = np.arctan2(new[..., 1], new[..., 0])
    phi = np.arcsin(np.clip(new[..., 2], 0.0, 1.0))
    return np.stack([psi, phi], axis=-1)


def move_on_ground(
    intruders: np.ndarray, target_azimuth: np.ndarray, radius: float, distance: float
) -> tuple[np.ndarray, np.ndarray]:
    """Move each intruder ``distance`` straight toward its breaching point.

    Returns the new positions ``(..., 2)`` and ``(...)`` bool, breaching point reached.
    """
    goal = radius * np.stack([np.cos(target_azimuth), np.sin(target_azimuth)], axis=-1)
    offset = goal - intruders
    gap = np.linalg.norm(offset, axis=-1)
    reached = gap <= distance
    direction = offset / np.maximum(gap, 1e-300)[..., None]
    new = np.where(reached[..., None], goal, intruders + distance * direction)
    return new, reached
