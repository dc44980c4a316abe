"""Stalks as geometry: cubic Bezier centrelines and closed tubes around them."""

from __future__ import annotations

import numpy as np

from common import fixedmath as fm

from ..strawberry import grid_faces, orient_outward


def bezier(p0, p1, p2, p3, s):
    """Points (n, 3) of the cubic Bezier curve with control points p0..p3 at the parameters ``s`` (n,) in [0, 1]."""
    s = s[:, None]
    return (
        fm.power(1 - s, 3) * p0 + 3 * ((1 - s) ** 2) * s * p1 + 3 * (1 - s) * s**2 * p2 + fm.power(s, 3) * p3
    )


def tube(centre: np.ndarray, radius, n_around: int = 8):
    """A closed tube (capped) around a centreline (n, 3); radius scalar or (n,). Returns verts, faces."""
    n = len(centre)
    radius = np.broadcast_to(np.asarray(radius, dtype=np.float64), (n,))
    tangent = np.gradient(centre, axis=0)
    tangent /= fm.norm(tangent, axis=1, keepdims=True)
    ang = np.linspace(0, 2 * np.pi, n_around, endpoint=False)
    ref = np.array([1.0, 0.0, 0.0]) if abs(tangent[0, 0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    rings = []
    for i in range(n):
        t = tangent[i]
        u = ref - t * fm.matmul(ref, t)
        u /= fm.norm(u)
        v = np.cross(t, u)
        ref = u  # rotation-minimising frame, carried along
        rings.append(centre[i] + radius[i] * (np.cos(ang)[:, None] * u + np.sin(ang)[:, None] * v))
    verts = np.concatenate(rings + [centre[:1], centre[-1:]])
    faces = [grid_faces(n, n_around, 0, wrap=True)]
    j = np.arange(n_around)
    b, e = len(verts) - 2, len(verts) - 1
    faces.append(np.stack([np.full(n_around, b), (j + 1) % n_around, j], 1))
    last = (n - 1) * n_around
    faces.append(np.stack([last + j, last + (j + 1) % n_around, np.full(n_around, e)], 1))
    faces = np.concatenate(faces)
    return verts, orient_outward(verts, faces)
