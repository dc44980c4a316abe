"""Strawberry flowers, the distractors on a plant's empty truss slots."""

from __future__ import annotations

import numpy as np

from common import fixedmath as fm

from ..strawberry import closed_sheet, orient_outward
from .rotations import rot_z

FLOWER_PETAL, FLOWER_CENTRE = 0, 1


def build_flower(rng: np.random.Generator, diameter_mm: float = 25.0):
    """A strawberry flower: five white, cupped, obovate petals around a yellow receptacle, facing +Z, its
    base (where the pedicel joins) at the origin. Returns (vertices mm, faces, part: 0 petal, 1 centre)."""
    from ..strawberry import ellipsoid

    V, F, P = [], [], []
    n = 0
    cr = 0.16 * diameter_mm
    ev, ef = ellipsoid(12)
    ev = ev[:, [1, 2, 0]] * np.array([cr, cr, 0.7 * cr]) + np.array([0, 0, 0.6 * cr])
    V.append(ev)
    F.append(orient_outward(ev, ef))
    P.append(np.full(len(ef), FLOWER_CENTRE))
    n += len(ev)
    L = 0.5 * diameter_mm
    phase = rng.uniform(0, 2 * np.pi)
    for k in range(5):
        az = phase + 2 * np.pi * k / 5 + rng.normal(0, 0.06)
        s = np.linspace(0.0, 1.0, 8)
        w = np.linspace(-1.0, 1.0, 7)
        hw = 0.42 * L * np.sqrt(np.clip(s, 0, 1)) * (1.15 - 0.5 * s)  # obovate: widest near the tip
        x = (0.15 * L + s * L * 0.85)[:, None] * np.ones_like(w)[None]
        y = hw[:, None] * w[None]
        z = 0.25 * cr + 0.18 * L * s[:, None] ** 2 + 0.08 * L * w[None] ** 2  # cupped
        top = np.stack(np.broadcast_arrays(x, y, z), -1)
        bottom = top - np.array([0, 0, 0.25])
        R = rot_z(az)
        v, f = closed_sheet(fm.matmul(top, R.T), fm.matmul(bottom, R.T))
        f = orient_outward(v, f)
        V.append(v)
        F.append(f + n)
        P.append(np.full(len(f), FLOWER_PETAL))
        n += len(v)
    return np.concatenate(V), np.concatenate(F), np.concatenate(P)
