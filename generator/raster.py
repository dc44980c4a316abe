"""A vectorised numpy z-buffer rasteriser for BOP models (bpy-free).

Pixel centres are at integer coordinates (OpenCV / BOP convention): pixel (x, y) is covered when the
point (x, y) lies inside the projected triangle. Depth is interpolated perspective-correctly and returned
as the camera-frame Z in the model's units (mm for BOP), 0 where nothing is hit.
"""

from __future__ import annotations

import numpy as np

_CHUNK = 3_000_000  # candidate pixels per batch: bounds memory on models with large triangles


def render_depth(vertices: np.ndarray, faces: np.ndarray, R: np.ndarray, t: np.ndarray, K: np.ndarray,
                 width: int, height: int, offset: tuple[int, int] = (0, 0), near: float = 1e-3) -> np.ndarray:
    """Depth image (float32, H x W) of the mesh at pose (R, t).

    ``offset`` shifts the principal point by (ox, oy) pixels: with width 3W, height 3H and offset (W, H)
    this is BOP's enlarged canvas for px_count_all.
    """
    v = np.asarray(vertices, dtype=np.float64) @ np.asarray(R, dtype=np.float64).T + np.asarray(t).reshape(1, 3)
    z = v[:, 2]
    zs = np.where(z > near, z, np.nan)
    u = K[0, 0] * v[:, 0] / zs + K[0, 1] * v[:, 1] / zs + K[0, 2] + offset[0]
    w = K[1, 1] * v[:, 1] / zs + K[1, 2] + offset[1]
    return _raster(u, w, z, np.asarray(faces, dtype=np.int64), width, height)


def _raster(u, v, z, faces, width, height):
    depth = np.full(width * height, np.inf)
    fu, fv, fz = u[faces], v[faces], z[faces]
    ok = np.all(np.isfinite(fu), 1) & np.all(np.isfinite(fv), 1)
    x0 = np.ceil(np.nanmin(fu, 1) - 1e-9)
    x1 = np.floor(np.nanmax(fu, 1) + 1e-9)
    y0 = np.ceil(np.nanmin(fv, 1) - 1e-9)
    y1 = np.floor(np.nanmax(fv, 1) + 1e-9)
    x0 = np.clip(x0, 0, width - 1)
    x1 = np.clip(x1, 0, width - 1)
    y0 = np.clip(y0, 0, height - 1)
    y1 = np.clip(y1, 0, height - 1)
    ok &= (x1 >= x0) & (y1 >= y0)
    ok &= (np.nanmax(fu, 1) >= 0) & (np.nanmin(fu, 1) <= width - 1)
    ok &= (np.nanmax(fv, 1) >= 0) & (np.nanmin(fv, 1) <= height - 1)
    # signed doubled area; skip degenerate triangles
    area = (fu[:, 1] - fu[:, 0]) * (fv[:, 2] - fv[:, 0]) - (fu[:, 2] - fu[:, 0]) * (fv[:, 1] - fv[:, 0])
    ok &= np.abs(area) > 1e-12
    idx = np.flatnonzero(ok)
    if len(idx) == 0:
        return np.zeros((height, width), np.float32)
    nx = (x1[idx] - x0[idx] + 1).astype(np.int64)
    ny = (y1[idx] - y0[idx] + 1).astype(np.int64)
    cnt = nx * ny
    order = np.argsort(cnt, kind="stable")
    idx, nx, ny, cnt = idx[order], nx[order], ny[order], cnt[order]
    csum = np.cumsum(cnt)
    start = 0
    while start < len(idx):
        base = csum[start - 1] if start else 0
        end = int(np.searchsorted(csum, base + _CHUNK, side="right"))
        end = max(end, start + 1)
        _batch(idx[start:end], nx[start:end], cnt[start:end], x0, y0, fu, fv, fz, area, depth, width)
        start = end
    depth[~np.isfinite(depth)] = 0.0
    return depth.reshape(height, width).astype(np.float32)


def _batch(idx, nx, cnt, x0, y0, fu, fv, fz, area, depth, width):
    tri = np.repeat(idx, cnt)
    first = np.repeat(np.cumsum(cnt) - cnt, cnt)
    local = np.arange(len(tri)) - first
    nxr = np.repeat(nx, cnt)
    px = x0[tri] + local % nxr
    py = y0[tri] + local // nxr
    a = area[tri]
    u0, u1, u2 = fu[tri, 0], fu[tri, 1], fu[tri, 2]
    v0, v1, v2 = fv[tri, 0], fv[tri, 1], fv[tri, 2]
    w0 = ((u1 - px) * (v2 - py) - (u2 - px) * (v1 - py)) / a
    w1 = ((u2 - px) * (v0 - py) - (u0 - px) * (v2 - py)) / a
    w2 = 1.0 - w0 - w1
    eps = -1e-9
    inside = (w0 >= eps) & (w1 >= eps) & (w2 >= eps)
    if not inside.any():
        return
    tri, px, py = tri[inside], px[inside], py[inside]
    w0, w1, w2 = w0[inside], w1[inside], w2[inside]
    inv = w0 / fz[tri, 0] + w1 / fz[tri, 1] + w2 / fz[tri, 2]
    d = 1.0 / inv
    pix = (py * width + px).astype(np.int64)
    np.minimum.at(depth, pix, d)


def depth_to_dist(depth: np.ndarray, K: np.ndarray) -> np.ndarray:
    """Planar depth (Z) -> distance from the camera centre along each pixel's ray."""
    h, w = depth.shape
    xs = (np.arange(w) - K[0, 2]) / K[0, 0]
    ys = (np.arange(h) - K[1, 2]) / K[1, 1]
    return depth * np.sqrt(xs[None, :] ** 2 + ys[:, None] ** 2 + 1.0)
