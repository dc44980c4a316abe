"""A vectorised numpy z-buffer rasteriser for BOP models (bpy-free).

bop_toolkit's pixel convention: pixel (x, y) is the square [x, x + 1) x [y, y + 1) and is covered when its
centre (x + 0.5, y + 0.5) lies inside the projected triangle, with u = fx X / Z + cx, v = fy Y / Z + cy
(the principal point measured from the image's corner), as bop_toolkit's renderers and Cycles do. Depth is interpolated perspective-correctly and returned
as the camera-frame Z in the model's units (mm for BOP), 0 where nothing is hit.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from common import fixedmath as fm

PIXEL_CENTRE = 0.5  # bop_toolkit: pixel x samples the image plane at u = x + 0.5
_CHUNK = 3_000_000  # candidate pixels per batch: bounds memory on models with large triangles
NEAR = 1e-3  # a vertex nearer than this to the camera plane (model units) is not projected


def render_depth(
    vertices: np.ndarray,
    faces: np.ndarray,
    R: np.ndarray,
    t: np.ndarray,
    K: np.ndarray,
    width: int,
    height: int,
    offset: tuple[int, int] = (0, 0),
) -> np.ndarray:
    """Depth image (float32, H x W) of the mesh at pose (R, t).

    ``offset`` shifts the principal point by (ox, oy) pixels: with width 3W, height 3H and offset (W, H)
    this is BOP's enlarged canvas for px_count_all.
    """
    crop, x0, y0 = render_depth_window(vertices, faces, R, t, K, width, height, offset)
    out = np.zeros((height, width), np.float32)
    out[y0 : y0 + crop.shape[0], x0 : x0 + crop.shape[1]] = crop
    return out


def render_depth_window(vertices, faces, R, t, K, width, height, offset=(0, 0)):
    """Like ``render_depth`` but only over the object's projected bounding box: (crop, x0, y0).

    Pixel (x, y) of the full canvas is crop[y - y0, x - x0]; the crop is empty (0 x 0) when the object
    projects outside the canvas. Saves allocating and scanning a 3W x 3H canvas per object.
    """
    v = fm.matmul(np.asarray(vertices, dtype=np.float64), np.asarray(R, dtype=np.float64).T) + np.asarray(
        t
    ).reshape(1, 3)
    z = v[:, 2]
    zs = np.where(z > NEAR, z, np.nan)
    # in "pixel index" coordinates: the centre of pixel (x, y) is at (x + 0.5, y + 0.5) in the image plane
    u = K[0, 0] * v[:, 0] / zs + K[0, 1] * v[:, 1] / zs + K[0, 2] + offset[0] - PIXEL_CENTRE
    w = K[1, 1] * v[:, 1] / zs + K[1, 2] + offset[1] - PIXEL_CENTRE
    fin = np.isfinite(u) & np.isfinite(w)
    if not fin.any():
        return np.zeros((0, 0), np.float32), 0, 0
    x0 = int(max(0, np.floor(u[fin].min())))
    x1 = int(min(width - 1, np.ceil(u[fin].max())))
    y0 = int(max(0, np.floor(w[fin].min())))
    y1 = int(min(height - 1, np.ceil(w[fin].max())))
    if x1 < x0 or y1 < y0:
        return np.zeros((0, 0), np.float32), 0, 0
    crop = _raster(u - x0, w - y0, z, np.asarray(faces, dtype=np.int64), x1 - x0 + 1, y1 - y0 + 1)
    return crop, x0, y0


class Silhouette:
    """An object's depth on BOP's enlarged (3W x 3H) canvas, kept as a crop around the object."""

    def __init__(self, vertices, faces, R, t, K, width, height):
        self.W, self.H = width, height
        self.crop, self.x0, self.y0 = render_depth_window(
            vertices, faces, R, t, K, 3 * width, 3 * height, offset=(width, height)
        )
        ys, xs = np.nonzero(self.crop > 0)
        self.xs_all, self.ys_all = xs + self.x0 - width, ys + self.y0 - height  # image coordinates
        self.px_count_all = len(xs)

    def in_image(self) -> np.ndarray:
        """Depth (H x W) inside the image, 0 where the object is not."""
        out = np.zeros((self.H, self.W), np.float32)
        ch, cw = self.crop.shape
        # crop spans canvas [y0, y0+ch) x [x0, x0+cw); the image is canvas [H, 2H) x [W, 2W)
        ya, yb = max(self.y0, self.H), min(self.y0 + ch, 2 * self.H)
        xa, xb = max(self.x0, self.W), min(self.x0 + cw, 2 * self.W)
        if ya < yb and xa < xb:
            out[ya - self.H : yb - self.H, xa - self.W : xb - self.W] = self.crop[
                ya - self.y0 : yb - self.y0, xa - self.x0 : xb - self.x0
            ]
        return out


def _raster(u, v, z, faces, width, height):
    depth = np.full(width * height, np.inf)
    fu, fv, fz = u[faces], v[faces], z[faces]
    ok = np.all(np.isfinite(fu), 1) & np.all(np.isfinite(fv), 1)
    # only faces with three finite corners are drawn (a corner behind the camera is NaN): their bounds are
    # plain min/max; the others get 0 here and are dropped by ``ok`` (no nanmin over all-NaN rows)
    fu = np.where(ok[:, None], fu, 0.0)
    fv = np.where(ok[:, None], fv, 0.0)
    x0 = np.ceil(fu.min(1) - 1e-9)
    x1 = np.floor(fu.max(1) + 1e-9)
    y0 = np.ceil(fv.min(1) - 1e-9)
    y1 = np.floor(fv.max(1) + 1e-9)
    x0 = np.clip(x0, 0, width - 1)
    x1 = np.clip(x1, 0, width - 1)
    y0 = np.clip(y0, 0, height - 1)
    y1 = np.clip(y1, 0, height - 1)
    ok &= (x1 >= x0) & (y1 >= y0)
    ok &= (fu.max(1) >= 0) & (fu.min(1) <= width - 1)
    ok &= (fv.max(1) >= 0) & (fv.min(1) <= height - 1)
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
        _batch(idx[start:end], nx[start:end], cnt[start:end], _Faces(x0, y0, fu, fv, fz, area), depth, width)
        start = end
    depth[~np.isfinite(depth)] = 0.0
    return depth.reshape(height, width).astype(np.float32)


@dataclass(frozen=True)
class _Faces:
    """Per face: the first pixel column and row of its bounds, its corners' u, v (pixel index coordinates)
    and z, and its signed doubled area."""

    x0: np.ndarray
    y0: np.ndarray
    fu: np.ndarray
    fv: np.ndarray
    fz: np.ndarray
    area: np.ndarray


def _batch(idx, nx, cnt, faces: _Faces, depth, width) -> None:
    """Draw the faces ``idx`` (``nx`` columns and ``cnt`` pixels of bounds each) into the flat z-buffer
    ``depth`` of an image ``width`` wide, keeping the nearest depth per pixel."""
    x0, y0, fu, fv, fz, area = faces.x0, faces.y0, faces.fu, faces.fv, faces.fz, faces.area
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
    """Planar depth (Z) -> distance from the camera centre along each pixel's ray.

    As bop_toolkit's ``depth_im_to_dist_im_fast`` (used by its calc_gt_info and visibility test), the ray of
    pixel (x, y) is taken through (x - cx, y - cy): its definition, kept so that visib masks match.
    """
    h, w = depth.shape
    xs = (np.arange(w) - K[0, 2]) / K[0, 0]
    ys = (np.arange(h) - K[1, 2]) / K[1, 1]
    return depth * np.sqrt(xs[None, :] ** 2 + ys[:, None] ** 2 + 1.0)
