"""Achenes: their phyllotactic lattice on the body, the pits they sit in and their small ellipsoids."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from common import fixedmath as fm

from .body import BodySurface
from .params import Resolution, StrawberryParams
from .primitives import ellipsoid, nearest_distance


def achene_lattice(surf: BodySurface, count: int, spirals: tuple[int, int]):
    """(t, theta) of achenes on a phyllotactic lattice with ``spirals`` parastichies each way.

    The lattice lives in (theta, s) with s the normalised arc length along a meridian: the vectors
    e1 = (a, h) and e2 = (a, -h m / n) with a = 2 pi / (m + n) satisfy n e1 + m e2 = (2 pi, 0), so
    walking around the berry closes the lattice and there are m spirals one way and n the other.
    Rows are spaced so that about ``count`` achenes fall between the tip and the shoulders.
    """
    if count <= 0:
        return np.zeros(0), np.zeros(0)
    m, n = spirals
    tt = np.linspace(0, 1, 4001)
    pts = surf.point(tt, np.zeros_like(tt))
    seg = fm.norm(np.diff(pts[:, [0, 2]], axis=0), axis=1)
    s_of_t = np.concatenate([[0.0], np.cumsum(seg)])
    s_of_t /= s_of_t[-1]
    s_lo = float(np.interp(0.07, tt, s_of_t))
    t_hi = 0.93 - (0.12 if surf.s["neck"] > 0 else 0.0)
    s_hi = float(np.interp(t_hi, tt, s_of_t))
    # Points per unit s: lattice cell area is 2 pi h / n (see docstring) -> count = n (s_hi - s_lo) / h
    a = 2 * np.pi / (m + n)
    h = n * (s_hi - s_lo) / count
    e1 = np.array([a, h])
    e2 = np.array([a, -h * n / m])
    span = int(np.ceil((s_hi - s_lo) / h)) + m + n + 2
    i, j = np.meshgrid(np.arange(-span, span + 1), np.arange(-span, span + 1), indexing="ij")
    P = i.ravel()[:, None] * e1 + j.ravel()[:, None] * e2
    th = np.mod(P[:, 0], 2 * np.pi)
    s = P[:, 1] + s_lo
    keep = (s >= s_lo) & (s <= s_hi)
    th, s = th[keep], s[keep]
    # dedupe points that coincide after wrapping
    key = np.round(th * 1e6).astype(np.int64) * 10**9 + np.round(s * 1e8).astype(np.int64)
    _, first = np.unique(key, return_index=True)
    th, s = th[np.sort(first)], s[np.sort(first)]
    order = np.lexsort((th, s))
    th, s = th[order], s[order]
    t = np.interp(s, s_of_t, tt)
    return t, th


@dataclass(frozen=True)
class Achenes:
    """Where a berry's achenes sit: their lattice coordinates (t, theta), centres (mm) and surface normals."""

    t: np.ndarray
    theta: np.ndarray
    centers: np.ndarray
    normals: np.ndarray


def place_achenes(surf: BodySurface, p: StrawberryParams) -> Achenes:
    """The achenes of ``p`` on the body: the lattice, each jittered by up to ~1/5 of the spacing (real achenes
    sit off the ideal lattice); returns where they are."""
    t_a, th_a = achene_lattice(surf, p.achene_count, p.spirals)
    if len(t_a):
        jit_rng = np.random.default_rng(np.random.SeedSequence([p.seed, 5]))
        m_n = 0.5 * sum(p.spirals)
        th_a = th_a + jit_rng.uniform(-0.2, 0.2, len(th_a)) * 2 * np.pi / m_n
        t_a = np.clip(t_a + jit_rng.uniform(-0.2, 0.2, len(t_a)) * 1.6 / m_n, 0.02, 0.97)
    centers = surf.point(t_a, th_a) if len(t_a) else np.zeros((0, 3))
    normals = surf.normal(t_a, th_a) if len(t_a) else np.zeros((0, 3))
    return Achenes(t_a, th_a, centers, normals)


def pitted(verts: np.ndarray, surf: BodySurface, p: StrawberryParams, a: Achenes, tpar, thpar) -> np.ndarray:
    """The body's vertices (surface coordinates ``tpar``, ``thpar``) moved inward in shallow Gaussian pits
    around each achene, ``p.pit_depth_mm`` deep, fading out at the tip and the top."""
    spacing = np.sqrt(np.pi * p.diameter_mm * p.length_mm / max(len(a.centers), 1))
    pit_r = 0.32 * spacing
    d = nearest_distance(verts, a.centers)
    depth = p.pit_depth_mm * fm.exp(-((d / pit_r) ** 2))
    depth *= np.clip(tpar / 0.06, 0, 1) * np.clip((1.0 - tpar) / 0.06, 0, 1)
    vn = surf.normal(np.clip(tpar, 1e-3, 1 - 1e-3), thpar)
    return verts - depth[:, None] * vn


def achene_meshes(surf: BodySurface, p: StrawberryParams, res: Resolution, a: Achenes):
    """One small ellipsoid per achene, long axis along the meridian, sitting in its pit, sizes varying on one
    fruit; returns (vertices (k * m, 3), faces (indices from 0), UVs) of all of them."""
    ev, ef = ellipsoid(res.seed_segments)
    centers, normals = a.centers, a.normals
    spacing = np.sqrt(np.pi * p.diameter_mm * p.length_mm / len(centers))
    # local spacing: the lattice has about (m + n) / 2 achenes around any ring
    local = 2 * np.pi * surf.radius(a.t) / (0.5 * sum(p.spirals))
    size = np.clip(0.30 * np.minimum(local, spacing), 0.22, 0.7)
    seed_rng = np.random.default_rng(np.random.SeedSequence([p.seed, 3]))
    tang = surf.point(np.clip(a.t + 1e-3, 0, 1), a.theta) - surf.point(np.clip(a.t - 1e-3, 0, 1), a.theta)
    tang /= fm.norm(tang, axis=1, keepdims=True) + 1e-12
    side = np.cross(normals, tang)
    scale = size * seed_rng.uniform(0.7, 1.3, len(centers))  # achenes differ in size on one fruit
    # seed sits in its pit: its centre a little below the original surface
    c = centers - normals * (p.pit_depth_mm * 0.55)
    local = ev * np.array([1.0, 0.62, 0.55])  # long axis along the meridian
    all_v = c[:, None, :] + scale[:, None, None] * (
        local[None, :, 0:1] * tang[:, None, :]
        + local[None, :, 1:2] * side[:, None, :]
        + local[None, :, 2:3] * normals[:, None, :]
    )
    # keep outward orientation (frame may be left-handed)
    hand = fm.dot_rows(np.cross(tang, side), normals)
    k = len(centers)
    offs = np.arange(k)[:, None, None] * len(ev)
    fl = np.where(hand[:, None, None] > 0, ef[None], ef[None][..., [0, 2, 1]]) + offs
    return all_v.reshape(-1, 3), fl.reshape(-1, 3), np.tile(np.array([[0.5, 0.5]]), (k * len(ev), 1))
