"""The rotation matrices the plant's builders and the berry placement compose (numpy, fixedmath products)."""

from __future__ import annotations

import numpy as np

from common import fixedmath as fm


def rot_z(a):
    """The rotation by ``a`` radians about +Z, (3, 3)."""
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])


def rot_y(a):
    """The rotation by ``a`` radians about +Y, (3, 3)."""
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def align(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The smallest rotation (3, 3) taking unit vector a to unit vector b (a half turn when they are opposite)."""
    v = np.cross(a, b)
    c = float(fm.matmul(a, b))
    if c < -1 + 1e-9:
        axis = np.cross(a, [1.0, 0, 0])
        if fm.norm(axis) < 1e-6:
            axis = np.cross(a, [0, 1.0, 0])
        axis /= fm.norm(axis)
        return 2 * np.outer(axis, axis) - np.eye(3)
    vx = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    return np.eye(3) + vx + fm.matmul(vx, vx) / (1 + c)


def axis_angle(axis, ang):
    """The rotation by ``ang`` radians about ``axis`` (any length, not zero), (3, 3): Rodrigues' formula."""
    axis = np.asarray(axis, dtype=np.float64)
    axis = axis / fm.norm(axis)
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(ang) * k + fm.matmul((1 - np.cos(ang)) * k, k)
