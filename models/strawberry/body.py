"""The berry's body: a smooth parametric surface (profile, bumps, cross-section) and its mesh."""

from __future__ import annotations

import numpy as np

from common import fixedmath as fm

from .params import SHAPES, Resolution, StrawberryParams
from .primitives import grid_faces


class BodySurface:
    """The body as a smooth parametric surface ``(t, theta) -> xyz``, t in [0, 1] from tip to top."""

    def __init__(self, p: StrawberryParams):
        self.p = p
        s = SHAPES[p.shape]
        self.s = s
        rng = np.random.default_rng(np.random.SeedSequence([p.seed, 1]))
        # Low-frequency bumps: a few Fourier terms in theta with amplitudes varying along t.
        self.bump_k = np.array([1, 2, 3, 4, 5])
        self.bump_amp = (
            rng.normal(size=(5, 3)) * p.irregularity / np.array([1.4, 1.0, 1.2, 1.6, 2.0])[:, None]
        )
        self.bump_phase = rng.uniform(0, 2 * np.pi, size=(5, 3))
        self.tilt = rng.normal(size=2) * 0.04  # slight bend of the axis
        tt = np.linspace(0.0, 1.0, 2001)
        raw = self._raw_profile(tt)
        self._norm = float(raw.max())
        self.dimple = 0.06 * p.length_mm

    def _raw_profile(self, t):
        s = self.s
        t = np.clip(t, 0.0, 1.0)
        r = fm.power(t, s["a"]) * fm.power(1.0 - t, s["b"]) * (1.0 + s["k"] * (t - 0.5))
        if s["neck"] > 0:
            r = r * (1.0 - s["neck"] * fm.exp(-(((t - 0.88) / 0.07) ** 2)))
        return r

    def radius(self, t, theta=None):
        """Radius (mm) of the smooth profile, with bumps and cross-section shape when theta is given."""
        r = self._raw_profile(t) / self._norm * (self.p.diameter_mm / 2.0)
        if theta is None:
            return r
        t = np.asarray(t, dtype=np.float64)
        theta = np.asarray(theta, dtype=np.float64)
        bump = np.zeros(np.broadcast(t, theta).shape)
        for i, k in enumerate(self.bump_k):
            # along-t envelope from three harmonics keeps the bumps smooth
            env = (
                self.bump_amp[i, 0]
                + self.bump_amp[i, 1] * np.cos(np.pi * t + self.bump_phase[i, 1])
                + self.bump_amp[i, 2] * np.cos(2 * np.pi * t + self.bump_phase[i, 2])
            )
            bump = bump + env * np.cos(k * theta + self.bump_phase[i, 0])
        flat, lobe = self.s["flat"], self.s["lobe"]
        cross = 1.0 / np.sqrt((np.cos(theta)) ** 2 + (np.sin(theta) / flat) ** 2) if flat != 1.0 else 1.0
        if lobe > 0:  # heart: a shallow groove on one side, weighted toward the shoulders
            cross = cross * (1.0 - lobe * fm.exp(-((_wrap_angle(theta) / 0.5) ** 2)) * t)
        return r * cross * (1.0 + bump)

    def z(self, t):
        """Height (mm) of the body at ``t`` along the axis, before the top's dimple."""
        t = np.asarray(t, dtype=np.float64)
        L = self.p.length_mm
        return (t - 0.5) * L

    def point(self, t, theta):
        """Points (..., 3) mm of the surface at (t, theta): bumps, the bent axis and the top's dimple included."""
        t = np.asarray(t, dtype=np.float64)
        theta = np.asarray(theta, dtype=np.float64)
        r = self.radius(t, theta)
        z = self.z(t) - self.dimple * np.clip((t - 0.93) / 0.07, 0, 1) ** 2
        off = (t - 0.5) ** 2 * self.p.length_mm
        x = r * np.cos(theta) + self.tilt[0] * off
        y = r * np.sin(theta) + self.tilt[1] * off
        return np.stack(np.broadcast_arrays(x, y, z), axis=-1)

    def normal(self, t, theta, eps=1e-4):
        """Unit outward normals (..., 3) of the surface at (t, theta), by central differences."""
        t = np.clip(np.asarray(t, dtype=np.float64), eps, 1 - eps)
        dt = self.point(t + eps, theta) - self.point(t - eps, theta)
        dth = self.point(t, theta + eps) - self.point(t, theta - eps)
        n = np.cross(dth, dt)
        return n / (fm.norm(n, axis=-1, keepdims=True) + 1e-12)


def _wrap_angle(theta: np.ndarray) -> np.ndarray:
    """theta wrapped to [-pi, pi] with basic arithmetic (the same bits on every CPU, unlike numpy's angle)."""
    return theta - (2 * np.pi) * np.rint(theta / (2 * np.pi))


def _t_grid(n: int) -> np.ndarray:
    u = np.linspace(0.0, 1.0, n + 1)
    return (1.0 - np.cos(np.pi * u)) / 2.0  # denser near the poles


def body_mesh(surf: BodySurface, res: Resolution):
    """The body's closed mesh at ``res``: (vertices, faces, uv, t and theta of each vertex)."""
    t = _t_grid(res.rings)[1:-1]
    theta = np.linspace(0, 2 * np.pi, res.segments, endpoint=False)
    T, TH = np.meshgrid(t, theta, indexing="ij")
    ring = surf.point(T, TH).reshape(-1, 3)
    tip = surf.point(0.0, 0.0)[None]
    top = surf.point(1.0, 0.0)[None]
    top[0, :2] = 0.5 * (surf.point(0.999, 0.0)[:2] + surf.point(0.999, np.pi)[:2])
    verts = np.concatenate([tip, ring, top])
    nr, ns = len(t), res.segments
    faces = [grid_faces(nr, ns, 1, wrap=True)]
    j = np.arange(ns)
    faces.append(np.stack([np.zeros(ns, int), 1 + (j + 1) % ns, 1 + j], 1))  # tip fan
    last = 1 + (nr - 1) * ns
    top_i = len(verts) - 1
    faces.append(np.stack([last + j, last + (j + 1) % ns, np.full(ns, top_i)], 1))  # top fan
    faces = np.concatenate(faces)
    uv = np.concatenate([[[0.5, 0.0]], np.stack([TH.ravel() / (2 * np.pi), T.ravel()], 1), [[0.5, 1.0]]])
    tparam = np.concatenate([[0.0], T.ravel(), [1.0]])
    thparam = np.concatenate([[0.0], TH.ravel(), [0.0]])
    return verts, faces, uv, tparam, thparam
