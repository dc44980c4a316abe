"""BOP model information: diameter, extents, surface samples and symmetry measures (numpy; scipy lazily)."""

from __future__ import annotations

import numpy as np

from common import fixedmath as fm


def diameter(vertices: np.ndarray) -> float:
    """Largest vertex-to-vertex distance (exact: the maximum is attained between convex-hull vertices).

    Every distance is :func:`common.fixedmath.norm` of the difference, so the value has the same bits on every
    CPU; scipy's C distances (whose last bits may differ by CPU) only pick the pairs worth measuring."""
    v = np.asarray(vertices, dtype=np.float64)
    try:
        from scipy.spatial import ConvexHull
        from scipy.spatial.distance import cdist

        hv = v[ConvexHull(v).vertices]
    except Exception:  # no scipy (Blender's bundled Python), or a flat / degenerate point set
        return _largest_pair_distance(v)
    return _largest_pair_distance(hv, cdist)


# the relative margin by which a pair may fall short of the largest C distance and still be measured: far
# wider than the few units in the last place by which a C distance can differ from fixedmath's
_CANDIDATE_MARGIN = 1e-9


def _largest_pair_distance(p: np.ndarray, cdist=None) -> float:
    """max over i, j of ``fm.norm(p[i] - p[j])``. With ``cdist`` (scipy's), only the pairs within
    ``_CANDIDATE_MARGIN`` of its largest distance are measured with fixedmath: the same value, in a fraction of
    the time."""
    best = 0.0
    for i in range(0, len(p), 512):
        block = p[i : i + 512]
        if cdist is None:
            best = max(best, float(fm.norm(block[:, None, :] - p[None, :, :], axis=2).max()))
            continue
        d = cdist(block, p)
        top = float(d.max())
        if top < best * (1 - _CANDIDATE_MARGIN):
            continue
        ii, jj = np.nonzero(d >= top * (1 - _CANDIDATE_MARGIN))
        best = max(best, float(fm.norm(block[ii] - p[jj], axis=1).max()))
    return best


def models_info_entry(vertices: np.ndarray) -> dict:
    """The models_info.json entry of a model from its vertices (mm): ``diameter`` (:func:`diameter`) and the
    axis-aligned box as ``min_x``, ``min_y``, ``min_z``, ``size_x``, ``size_y``, ``size_z``, all floats. No
    symmetry keys: the caller adds those."""
    v = np.asarray(vertices, dtype=np.float64)
    lo, hi = v.min(0), v.max(0)
    size = hi - lo
    return {
        "diameter": diameter(v),
        "min_x": float(lo[0]),
        "min_y": float(lo[1]),
        "min_z": float(lo[2]),
        "size_x": float(size[0]),
        "size_y": float(size[1]),
        "size_z": float(size[2]),
    }


def rotation_about(axis, angle) -> np.ndarray:
    """The (3, 3) rotation by ``angle`` (radians, right-handed) about ``axis`` (any non-zero length; it is
    normalised), by Rodrigues' formula."""
    a = np.asarray(axis, dtype=np.float64)
    a = a / fm.norm(a)
    K = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + np.sin(angle) * K + fm.matmul((1 - np.cos(angle)) * K, K)


def surface_samples(vertices, faces, n: int, seed: int) -> np.ndarray:
    """Area-weighted uniform samples on the surface (deterministic for a seed)."""
    rng = np.random.default_rng(seed)
    v = np.asarray(vertices, dtype=np.float64)
    tri = v[np.asarray(faces)]
    area = 0.5 * fm.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    f = rng.choice(len(tri), size=n, p=area / area.sum())
    r1, r2 = rng.random(n), rng.random(n)
    s = np.sqrt(r1)
    return (1 - s)[:, None] * tri[f, 0] + (s * (1 - r2))[:, None] * tri[f, 1] + (s * r2)[:, None] * tri[f, 2]


def rotational_asymmetry(
    vertices,
    faces,
    axis=(0, 0, 1),
    offset=(0, 0, 0),
    n_angles: int = 8,
    n_ref: int = 200_000,
    n_query: int = 5_000,
    seed: int = 0,
) -> dict:
    """How far a model is from symmetric about an axis, as a fraction of its diameter.

    Surface points are rotated about the axis by k * 360 / n_angles degrees; for each angle the mean
    distance to the nearest point of a dense reference sample of the unrotated surface is measured.
    ``floor`` is the same measure at angle 0 with an independent sample: the sampling noise.
    """
    from scipy.spatial import cKDTree

    ref = surface_samples(vertices, faces, n_ref, seed)
    # a sliding-midpoint tree builds in half the time of a balanced one; the nearest distances are the same
    # bits (the same point pairs, measured by the same code), so the figures do not change
    tree = cKDTree(ref, balanced_tree=False, compact_nodes=False)
    q = surface_samples(vertices, faces, n_query, seed + 1)
    o = np.asarray(offset, dtype=np.float64)
    d = diameter(vertices)
    per_angle = []
    for k in range(1, n_angles):
        Rk = rotation_about(axis, 2 * np.pi * k / n_angles)
        per_angle.append(float(tree.query(fm.matmul(q - o, Rk.T) + o)[0].mean()))
    floor = float(tree.query(q)[0].mean())
    worst = max(per_angle)
    return {
        "asymmetry": (worst - floor) / d,
        "asymmetry_mm": worst - floor,
        "floor_mm": floor,
        "per_angle_mm": per_angle,
        "diameter": d,
    }
