"""Low-poly convex collision proxies (bpy-free): what the rigid-body world simulates instead of render meshes.

Bullet's convex-hull shape walks every point of the hull in its support function, so a berry's ~25k-vertex
render mesh made physics the slowest stage of a scene. A proxy is a subset of the mesh's hull vertices:
the support points of well-spread directions, then greedily the vertex that sticks out farthest, so the
largest gap between the proxy and the true hull (how far a contact can sink) is small.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import ConvexHull

from common import fixedmath as fm

MAX_PROXY_VERTICES = 96


def fibonacci_directions(n: int) -> np.ndarray:
    """``n`` unit vectors spread evenly over the sphere (deterministic)."""
    i = np.arange(n, dtype=np.float64) + 0.5
    z = 1.0 - 2.0 * i / n
    r = np.sqrt(np.maximum(0.0, 1.0 - z * z))
    phi = i * np.pi * (3.0 - np.sqrt(5.0))
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], 1)


def convex_proxy(
    vertices, max_vertices: int = MAX_PROXY_VERTICES, tol: float = 0.0
) -> tuple[np.ndarray, np.ndarray]:
    """(vertices, triangles) of a convex proxy with at most ``max_vertices`` vertices, outward-facing.

    Seeded with the support points of 32 spread directions, then refined greedily: the hull vertex that
    sticks out farthest beyond the current proxy is added until ``max_vertices`` or a gap of ``tol``.
    """
    v = np.asarray(vertices, dtype=np.float64)
    hv = v[ConvexHull(v).vertices]
    if len(hv) > max_vertices:
        pick = list(
            dict.fromkeys(int(k) for k in np.argmax(fm.matmul(hv, fibonacci_directions(32).T), axis=0))
        )
        pick = pick[:max_vertices]
        while len(pick) < max_vertices:
            eq = ConvexHull(hv[pick]).equations
            out = (fm.matmul(hv, eq[:, :3].T) + eq[:, 3]).max(1)
            k = int(np.argmax(out))
            if out[k] <= tol:
                break
            pick.append(k)
        hv = hv[sorted(pick)]
    h2 = ConvexHull(hv)
    used = np.unique(h2.simplices)
    remap = -np.ones(len(hv), dtype=np.int64)
    remap[used] = np.arange(len(used))
    pv, faces = hv[used], remap[h2.simplices]
    # orient every triangle outward (qhull's simplices are unordered)
    c = pv.mean(0)
    n = np.cross(pv[faces[:, 1]] - pv[faces[:, 0]], pv[faces[:, 2]] - pv[faces[:, 0]])
    flip = fm.dot_rows(n, pv[faces[:, 0]] - c) < 0
    faces[flip] = faces[flip][:, ::-1]
    return pv, faces
