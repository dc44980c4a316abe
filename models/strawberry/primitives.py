"""Mesh primitives the strawberry, plant and distractor builders share: grid triangulation, closed sheets,
ellipsoids, outward orientation and nearest distances."""

from __future__ import annotations

import numpy as np

from common import fixedmath as fm


def grid_faces(n_rows: int, n_cols: int, offset: int, wrap: bool) -> np.ndarray:
    """Triangles of a (rows x cols) vertex grid, rows along one direction; optional wrap of columns."""
    cols = n_cols if wrap else n_cols - 1
    i, j = np.meshgrid(np.arange(n_rows - 1), np.arange(cols), indexing="ij")
    i, j = i.ravel(), j.ravel()
    j1 = (j + 1) % n_cols
    a = offset + i * n_cols + j
    b = offset + i * n_cols + j1
    c = offset + (i + 1) * n_cols + j1
    d = offset + (i + 1) * n_cols + j
    return np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])


def ellipsoid(n_seg: int):
    """A unit sphere mesh with ``n_seg`` segments around its X axis (poles on +-X), faces outward; returns
    (vertices, faces)."""
    n_ring = max(3, n_seg // 2 + 1)
    phi = np.linspace(0, np.pi, n_ring + 1)[1:-1]
    th = np.linspace(0, 2 * np.pi, n_seg, endpoint=False)
    P, TH = np.meshgrid(phi, th, indexing="ij")
    ring = np.stack([np.cos(P), np.sin(P) * np.cos(TH), np.sin(P) * np.sin(TH)], -1).reshape(-1, 3)
    verts = np.concatenate([[[1.0, 0, 0]], ring, [[-1.0, 0, 0]]])
    nr = len(phi)
    faces = [grid_faces(nr, n_seg, 1, wrap=True)]
    j = np.arange(n_seg)
    faces.append(np.stack([np.zeros(n_seg, int), 1 + j, 1 + (j + 1) % n_seg], 1))
    last = 1 + (nr - 1) * n_seg
    faces.append(np.stack([last + j, np.full(n_seg, len(verts) - 1), last + (j + 1) % n_seg], 1))
    faces = np.concatenate(faces)
    # make outward-facing: check the first face's normal against its centroid
    v = verts[faces[:, 1]] - verts[faces[:, 0]]
    w = verts[faces[:, 2]] - verts[faces[:, 0]]
    if fm.dot_rows(np.cross(v, w), verts[faces].mean(1)).mean() < 0:
        faces = faces[:, [0, 2, 1]]
    return verts, faces


def closed_sheet(top: np.ndarray, bottom: np.ndarray):
    """Close two (rows, cols) vertex grids into one solid: top, bottom (flipped) and the rim."""
    r, c = top.shape[:2]
    verts = np.concatenate([top.reshape(-1, 3), bottom.reshape(-1, 3)])
    f_top = grid_faces(r, c, 0, wrap=False)
    f_bot = grid_faces(r, c, r * c, wrap=False)[:, [0, 2, 1]]
    # boundary loop of the grid, in order
    loop = (
        [(0, j) for j in range(c)]
        + [(i, c - 1) for i in range(1, r)]
        + [(r - 1, j) for j in range(c - 2, -1, -1)]
        + [(i, 0) for i in range(r - 2, 0, -1)]
    )
    idx = np.array([i * c + j for i, j in loop])
    k = len(idx)
    a, b = idx, np.roll(idx, -1)
    rim = np.concatenate([np.stack([a, b + r * c, b], 1), np.stack([a, a + r * c, b + r * c], 1)])
    faces = np.concatenate([f_top, f_bot, rim])
    assert k > 0
    return verts, faces


def orient_outward(verts, faces):
    """Flip a closed component's faces if its signed volume is negative."""
    a, b, c = verts[faces[:, 0]], verts[faces[:, 1]], verts[faces[:, 2]]
    vol = fm.dot_rows(a, np.cross(b, c)).sum() / 6.0
    return faces if vol >= 0 else faces[:, [0, 2, 1]]


def nearest_distance(points: np.ndarray, targets: np.ndarray, chunk: int = 4096) -> np.ndarray:
    """Distance from each point to its nearest target (brute force in chunks; numpy only, exact)."""
    t = np.asarray(targets, dtype=np.float64)
    t2 = (t * t).sum(1)
    out = np.empty(len(points))
    for i in range(0, len(points), chunk):
        p = np.asarray(points[i : i + chunk], dtype=np.float64)
        d2 = (p * p).sum(1)[:, None] + t2[None, :] - fm.matmul(2.0 * p, t.T)
        out[i : i + chunk] = np.sqrt(np.maximum(d2.min(1), 0.0))
    return out
