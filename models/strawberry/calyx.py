"""The calyx: sepals (thin closed blades bent over the shoulders) and the stem stub."""

from __future__ import annotations

import numpy as np

from common import fixedmath as fm

from ..deform import proportional_edit
from .body import BodySurface
from .params import Resolution, StrawberryParams
from .primitives import closed_sheet, grid_faces, orient_outward


def _push_out(points: np.ndarray, surf: BodySurface, margin: float) -> np.ndarray:
    """Move points that lie inside the (smooth) body radially outward to ``margin`` above it."""
    tt = np.linspace(0, 1, 801)
    zz = surf.z(tt)
    rr = surf.radius(tt) * 1.06 + margin  # 1.06 covers the bumps
    z = points[:, 2]
    r_body = np.interp(z, zz, rr, left=0.0, right=0.0)
    rxy = fm.norm(points[:, :2], axis=1)
    inside = rxy < r_body
    out = points.copy()
    scale = np.where(inside & (rxy > 1e-9), r_body / np.maximum(rxy, 1e-9), 1.0)
    out[:, :2] *= scale[:, None]
    return out


def sepals(surf: BodySurface, p: StrawberryParams, res: Resolution, rng: np.random.Generator):
    """The ``p.sepal_count`` sepals around the top, each bent by one proportional edit and kept outside the
    body: returns ([(vertices, faces, uv) per sepal], their tips (n, 3) mm)."""
    if p.sepal_count <= 0:
        return [], np.zeros((0, 3))
    z_top = surf.z(1.0) - surf.dimple
    base_r = 0.16 * p.diameter_mm
    parts, tips = [], []
    phase = rng.uniform(0, 2 * np.pi)
    nl, nw = res.sepal_along, res.sepal_across
    l = np.linspace(0.0, 1.0, nl)
    w = np.linspace(-1.0, 1.0, nw)
    for k in range(p.sepal_count):
        phi = phase + 2 * np.pi * k / p.sepal_count + rng.normal(0, 0.12)
        length = p.sepal_length_mm * rng.uniform(0.8, 1.15)
        width = p.sepal_width_mm * rng.uniform(0.8, 1.15)
        droop = rng.uniform(0.35, 0.95)  # how far the sepal follows the shoulder down
        lift = rng.uniform(-0.05, 0.35)  # raised tip
        radial = np.array([np.cos(phi), np.sin(phi), 0.0])
        base = radial * base_r + np.array([0, 0, z_top + 0.6])
        # centreline: starts outward, curves down over the shoulder, tip may lift up
        ang = (
            np.deg2rad(8.0)
            - droop * np.deg2rad(55.0) * fm.power(l, 1.2)
            + lift * fm.power(l, 3) * np.deg2rad(60.0)
        )
        step = length / (nl - 1)
        centre = [base]
        for i in range(1, nl):
            a_i = ang[i]
            centre.append(centre[-1] + step * (np.cos(a_i) * radial + np.array([0, 0, np.sin(a_i)])))
        centre = np.array(centre)
        side = np.array([-np.sin(phi), np.cos(phi), 0.0])
        # lanceolate blade: a broad base, widest at about a quarter, tapering to an acuminate tip
        lc = np.clip(l, 0, 1)
        blade_sin = np.maximum(np.sin(np.pi * fm.power(lc, 0.6)), 0.0)  # sin(pi) is 1.2e-16, not 0
        half = 0.5 * width * fm.power(blade_sin, 0.8) * (1.0 - 0.25 * lc) + 0.22 * width * (1 - lc) ** 2
        half = np.maximum(half, 0.03)
        blade = centre[:, None, :] + (half[:, None] * w[None, :])[..., None] * side[None, None, :]
        # cup the blade slightly (edges up)
        tangent = np.gradient(centre, axis=0)
        tangent /= fm.norm(tangent, axis=1, keepdims=True)
        normal = np.cross(tangent, side[None, :])
        normal *= np.sign(normal[:, 2:3] + 1e-9)
        blade = blade + (0.12 * width * w[None, :] ** 2)[..., None] * normal[:, None, :]
        flat = blade.reshape(-1, 3)
        # the proportional-editing edit: pull a point near the outer half in a random direction
        li = rng.integers(nl // 2, nl)
        center = centre[li]
        d = rng.normal(size=3)
        d /= fm.norm(d)
        flat = proportional_edit(
            flat, center, d * p.sepal_bend_mm * rng.uniform(0.6, 1.2), radius=length * rng.uniform(0.45, 0.8)
        )
        flat = _push_out(flat, surf, margin=0.35)
        top = flat.reshape(nl, nw, 3)
        thick = 0.28
        nrm = np.cross(np.gradient(top, axis=0), np.gradient(top, axis=1))
        nrm /= fm.norm(nrm, axis=2, keepdims=True) + 1e-12
        nrm *= np.sign((nrm[..., 2:3].mean()) + 1e-9)
        bottom = top - thick * nrm
        verts, faces = closed_sheet(top, bottom)
        uv = np.concatenate([np.stack(np.meshgrid(l, (w + 1) / 2, indexing="ij"), -1).reshape(-1, 2)] * 2)
        parts.append((verts, faces, uv * np.array([0.5, 0.5])))
        tips.append(top[-1, nw // 2])
    return parts, np.array(tips)


def stem(surf: BodySurface, p: StrawberryParams, res: Resolution, rng: np.random.Generator):
    """The stem stub, a bent, tapering closed tube from the calyx: returns (vertices, faces, uv, centreline)."""
    z0 = surf.z(1.0) - surf.dimple - 0.5
    tilt = rng.normal(size=2) * 0.25
    bend = rng.normal(size=2)
    bend = bend / (fm.norm(bend) + 1e-9) * p.stem_curvature
    L = p.stem_length_mm
    s = np.linspace(0, 1, res.stem_along)
    # centreline: a tilted line with a quadratic bend and a little wobble
    wob = rng.normal(size=(2, 3)) * 0.02
    x = L * (tilt[0] * s + bend[0] * s**2 + wob[0, 0] * np.sin(3 * np.pi * s + wob[0, 1] * 50))
    y = L * (tilt[1] * s + bend[1] * s**2 + wob[1, 0] * np.sin(3 * np.pi * s + wob[1, 1] * 50))
    z = z0 + L * s
    centre = np.stack([x, y, z], 1)
    tangent = np.gradient(centre, axis=0)
    tangent /= fm.norm(tangent, axis=1, keepdims=True)
    radius = p.stem_radius_mm * (1.0 + 0.9 * fm.exp(-s * L / 1.6))
    radius = radius * (1.0 + 0.06 * np.sin(7 * np.pi * s + rng.uniform(0, 6)) + rng.normal(0, 0.02, s.shape))
    n_a = res.stem_around
    ang = np.linspace(0, 2 * np.pi, n_a, endpoint=False)
    ref = np.array([1.0, 0, 0])
    rings = []
    uvs = []
    for i in range(len(s)):
        t = tangent[i]
        u = ref - t * fm.matmul(ref, t)
        u /= fm.norm(u)
        v = np.cross(t, u)
        ref = u  # carries the frame along (a discrete rotation-minimising frame)
        ring = centre[i] + radius[i] * (np.cos(ang)[:, None] * u + np.sin(ang)[:, None] * v)
        rings.append(ring)
        uvs.append(np.stack([0.5 + 0.5 * ang / (2 * np.pi), np.full(n_a, 0.5 + 0.5 * s[i])], 1))
    verts = np.concatenate(rings + [centre[:1], centre[-1:]])
    uv = np.concatenate(uvs + [[[0.75, 0.5]], [[0.75, 1.0]]])
    faces = [grid_faces(len(s), n_a, 0, wrap=True)]
    j = np.arange(n_a)
    b, t_ = len(verts) - 2, len(verts) - 1
    faces.append(np.stack([np.full(n_a, b), (j + 1) % n_a, j], 1))
    last = (len(s) - 1) * n_a
    faces.append(np.stack([last + j, last + (j + 1) % n_a, np.full(n_a, t_)], 1))
    faces = np.concatenate(faces)
    return verts, orient_outward(verts, faces), uv, centre
