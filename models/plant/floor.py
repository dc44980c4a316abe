"""The surface a plant stands on: leaves and stalks that would go below it lie on it instead."""

from __future__ import annotations

import numpy as np

from .params import PlantParams


def floor_lift(points: np.ndarray, p: PlantParams, lift: float | np.ndarray = 0.0) -> np.ndarray:
    """How far each point must rise to lie ``lift`` mm above the plant's floor (0 past the edge, or none)."""
    if p.floor_mm <= -1000.0:
        return np.zeros(len(points))
    on = points[:, 0] < p.edge_mm
    return np.where(on, np.maximum(p.floor_mm + lift - points[:, 2], 0.0), 0.0)


def rest_on_floor(top: np.ndarray, bottom: np.ndarray, p: PlantParams):
    """Leaflet sheets (rows, cols, 3): the part below the floor lies on it (both sheets move up together)."""
    shape = top.shape
    low = np.where(
        (top[..., 2] < bottom[..., 2])[..., None], top, bottom
    )  # a hanging blade may be upside down
    dz = np.maximum(floor_lift(low.reshape(-1, 3), p, 0.5), floor_lift(top.reshape(-1, 3), p, 0.5))
    dz = dz.reshape(shape[:2])
    top, bottom = top.copy(), bottom.copy()
    top[..., 2] += dz
    bottom[..., 2] += dz
    return top, bottom


def stalk_on_floor(centre: np.ndarray, radius: float, p: PlantParams, end_rest: float = 0.0) -> np.ndarray:
    """A stalk's centreline kept ``radius`` (rising to ``end_rest`` at its end) above the floor."""
    lift = radius + 0.3 + (end_rest - radius) * np.clip(np.linspace(-1.0, 1.0, len(centre)), 0.0, 1.0) ** 2
    out = centre.copy()
    out[:, 2] += floor_lift(centre, p, lift if end_rest else radius + 0.3)
    return out
