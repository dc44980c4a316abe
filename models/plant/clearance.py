"""How far a berry's body is from the plant's leaves and from other berries (mm): inside tests by winding
number, penetration depths and clearances."""

from __future__ import annotations

import numpy as np

from common import fixedmath as fm

from .mesh import PART_LEAF, PlantMesh


class LeafIndex:
    """The plant's leaf vertices (``points``, (n, 3) mm), for penetration checks; computed once per plant and kept
    on it."""

    def __init__(self, plant: PlantMesh):
        pts = getattr(plant, "_leaf_points", None)
        if pts is None:
            # every third leaf vertex: the blades' rows lie ~0.5 mm apart, so a blade that enters a berry
            # still leaves several of these inside it, at a third of the cost of the checks
            pts = plant.vertices[np.unique(plant.faces[plant.part == PART_LEAF])][::3]
            plant._leaf_points = pts
        self.points = pts


def body_world(mesh, R, t):
    """A strawberry mesh's closed skin (no sepals, no stem) at pose (R, t mm) as a trimesh."""
    import trimesh

    from ..strawberry import PART_SKIN

    f = mesh.faces[mesh.part == PART_SKIN]
    used = np.unique(f)
    remap = np.full(len(mesh.vertices), -1)
    remap[used] = np.arange(len(used))
    return trimesh.Trimesh(fm.matmul(mesh.vertices[used], R.T) + t, remap[f], process=False)


def inside_body(body, points: np.ndarray) -> np.ndarray:
    """``body.contains(points)``, ray-testing only the points inside the body's convex hull (which holds the
    body, so the points outside it are outside the body): the same answer at a fraction of the rays."""
    from scipy.spatial import cKDTree

    hull = body.convex_hull
    n = np.asarray(hull.face_normals)
    off = fm.dot_rows(n, np.asarray(hull.triangles[:, 0]))
    in_hull = np.flatnonzero(np.all(fm.matmul(points, n.T) <= off + 1e-6, axis=1))
    out = np.zeros(len(points), dtype=bool)
    if len(in_hull):
        # points more than 1 mm outside the surface along the nearest vertex's normal are outside (a berry's
        # body is near-convex at that scale): only the rest pay for the exact winding number
        v, vn = np.asarray(body.vertices), np.asarray(body.vertex_normals)
        _, j = cKDTree(v).query(points[in_hull])
        sd = fm.dot_rows(points[in_hull] - v[j], vn[j])
        maybe = in_hull[sd < 1.0]
        if len(maybe):
            out[maybe] = winding_number(np.asarray(body.triangles), points[maybe]) > 0.5
    return out


def winding_number(tri: np.ndarray, points: np.ndarray, chunk: int = 2_000_000) -> np.ndarray:
    """Generalised winding number of a closed triangle mesh (n, 3, 3) about each point: ~1 inside, ~0 outside.

    The sum of the triangles' signed solid angles (Van Oosterom and Strackee's formula) over 4 pi; exact for a
    closed, consistently oriented mesh and vectorised, where casting a ray per point is slow. Written out per
    coordinate (contiguous arrays, no ``np.cross``): the same operations in the same order as ``fm.norm``,
    ``fm.dot_rows`` and the cross product, so the same bits, in two thirds of the time.
    """
    w = np.zeros(len(points))
    step = max(1, chunk // max(len(tri), 1))
    corner = [np.ascontiguousarray(tri[None, :, k, d]) for k in range(3) for d in range(3)]
    for s in range(0, len(points), step):
        p = points[s : s + step]
        ax, ay, az, bx, by, bz, cx, cy, cz = (
            corner[3 * k + d] - p[:, None, d] for k in range(3) for d in range(3)
        )
        la = np.sqrt(ax * ax + ay * ay + az * az)
        lb = np.sqrt(bx * bx + by * by + bz * bz)
        lc = np.sqrt(cx * cx + cy * cy + cz * cz)
        det = ax * (by * cz - bz * cy) + ay * (bz * cx - bx * cz) + az * (bx * cy - by * cx)
        ab, bc, ca = ax * bx + ay * by + az * bz, bx * cx + by * cy + bz * cz, cx * ax + cy * ay + cz * az
        den = la * lb * lc + ab * lc + bc * la + ca * lb
        w[s : s + step] = fm.arctan2(det, den).sum(1) / (2 * np.pi)
    return np.abs(w)


def penetration(body, leaf_points, margin=10.0, clearance: bool = True) -> float:
    """Signed clearance (mm) between a berry body and the leaves: negative = penetration depth.

    Penetration: the deepest leaf vertex inside the (closed) body, measured to the body's surface. (A body
    vertex inside a leaflet lies at most half the leaf's thickness, <= 1 mm, from its surface; a blade cutting
    through a berry leaves some of its vertices inside the body, the rows being < 1 mm apart.) Clearance: the nearest leaf vertex to the body surface,
    capped at ``margin`` when no leaf vertex lies within ``margin`` of the body's bounding box. With
    ``clearance=False`` a body that no leaf vertex enters gives ``margin`` without measuring how far away the
    leaves are (closest-point queries are most of the cost of hanging berries; the placement only needs the
    penetration).
    """
    import trimesh

    pad = (
        margin if clearance else 0.5
    )  # penetration alone: only points inside the body's box can be inside it
    lo, hi = body.bounds[0] - pad, body.bounds[1] + pad
    near = leaf_points[np.all((leaf_points >= lo) & (leaf_points <= hi), axis=1)]
    if len(near) == 0:
        return float(margin)
    inside = inside_body(body, near)
    if inside.any():
        _, dist, _ = trimesh.proximity.closest_point(body, near[inside])
        return min(-float(dist.max()), float(margin))
    if not clearance:
        return float(margin)
    _, dist, _ = trimesh.proximity.closest_point(body, near)
    return min(float(dist.min()), float(margin))


def bodies_clear(body, others, tol: float) -> bool:
    """No vertex of ``body`` lies deeper than ``tol`` inside another berry's body, nor the other way round.

    Depth from the nearest vertex of the other body along its vertex normal (berry bodies are near-convex).
    """
    for o in others:
        lo, hi = np.maximum(body.bounds[0], o.bounds[0]), np.minimum(body.bounds[1], o.bounds[1])
        if np.any(lo > hi):
            continue
        for a, b in ((body, o), (o, body)):
            v = a.vertices[np.all((a.vertices >= lo) & (a.vertices <= hi), axis=1)]
            if not len(v):
                continue
            bv, bn = np.asarray(b.vertices), np.asarray(b.vertex_normals)
            j = nearest_by_expansion(v, bv, b.kdtree)
            depth = -fm.dot_rows(v - bv[j], bn[j])
            if depth.max() > tol:
                return False
    return True


def nearest_by_expansion(v: np.ndarray, bv: np.ndarray, tree) -> np.ndarray:
    """For each row of ``v``, the index of the nearest row of ``bv`` as the dense expression picks it:
    ``argmin_j(|v_i|^2 + |bv_j|^2 - 2 v_i . bv_j)``, the first index among equal values. Only the rows of ``bv``
    that ``tree`` (scipy's cKDTree of ``bv``) finds within a hair of each point's nearest one are measured, in
    the expression's own operations, so the answer is the dense one's at a fraction of the cost: the hair (a
    1e-7 fraction of the squared lengths) is far wider than the expression's rounding."""
    vv, bb = (v * v).sum(1), (bv * bv).sum(1)
    nearest, _ = tree.query(v)
    radius = np.sqrt(nearest * nearest + 1e-7 * (1.0 + vv + bb.max()))
    lists = tree.query_ball_point(v, radius)
    counts = np.fromiter(map(len, lists), dtype=np.int64, count=len(v))
    jj = np.concatenate([np.asarray(x, dtype=np.int64) for x in lists])
    ii = np.repeat(np.arange(len(v)), counts)
    v2 = 2.0 * v
    dot = v2[ii, 0] * bv[jj, 0]
    dot = dot + v2[ii, 1] * bv[jj, 1]
    dot = dot + v2[ii, 2] * bv[jj, 2]
    d2 = vv[ii] + bb[jj] - dot
    order = np.lexsort((jj, d2, ii))  # by point, then value, then index: each point's first is its choice
    first = np.r_[0, np.flatnonzero(np.diff(ii[order])) + 1]
    return jj[order][first]
