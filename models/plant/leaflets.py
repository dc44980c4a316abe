"""One leaflet's blade: the serrated ovate outline and the folded, curled, closed sheet in its own frame."""

from __future__ import annotations

import numpy as np

from common import fixedmath as fm

from ..deform import proportional_edit
from .params import PlantParams

TOOTH_SPAN = (0.28, 0.93)  # the serrated part of the margin, as a fraction of the leaflet's length


def leaflet_halfwidth(s: np.ndarray, width: float, teeth: int, tooth_depth: float) -> np.ndarray:
    """Half-width of an ovate leaflet along s in [0, 1] (base to tip), with ``teeth`` teeth on the margin.

    The blade is cuneate at the base, widest a little above the middle, rounded to an acute tip; the teeth
    bulge out from each notch and fall back into the next over the outer ~65 % of the margin (``TOOTH_SPAN``).
    """
    s = np.asarray(s, dtype=np.float64)
    base = fm.power(s, 0.8) * fm.power(1.0 - s, 0.45)
    smax = 0.8 / 1.25
    base = base / (fm.power(smax, 0.8) * fm.power(1 - smax, 0.45))
    hw = 0.5 * width * base
    s0, s1 = TOOTH_SPAN
    u = np.clip((s - s0) / (s1 - s0), 0.0, 1.0) * teeth  # tooth coordinate
    frac = u - np.floor(u)
    # each tooth bulges out quickly from its notch and falls back into the next (crenate-serrate); the tooth
    # height is a fraction of the blade's half-width, so teeth stay visible towards the narrowing tip
    saw = np.where((s > s0) & (s < s1), np.sqrt(frac), 0.0)
    amp = tooth_depth * 0.5 * width * np.sqrt(np.clip(base, 0.0, None))
    hw = hw * (1.0 - tooth_depth) + 2.0 * amp * saw
    return np.maximum(hw, 0.05)


def leaflet_sheets(length, width, p: PlantParams, rng):
    """Upper and lower sheets (rows, cols, 3) of one leaflet in its local frame (x along, y across, z up)."""
    teeth = int(p.teeth)
    rows = 8 * teeth + 24
    cols = 11
    # rows: uniform in s, plus the exact tooth tips and notches so each tooth is resolved
    s = np.linspace(0.0, 1.0, rows)
    s0, s1 = TOOTH_SPAN
    tips = s0 + (s1 - s0) * (np.arange(1, teeth + 1) - 1e-3) / teeth
    notch = s0 + (s1 - s0) * (np.arange(1, teeth + 1)) / teeth
    s = np.unique(np.concatenate([s, tips, notch + 1e-3]))
    s = s[(s >= 0) & (s <= 1)]
    hw = leaflet_halfwidth(s, width, teeth, p.tooth_depth)
    w = np.linspace(-1.0, 1.0, cols)
    x = (s * length)[:, None] * np.ones_like(w)[None]
    y = hw[:, None] * w[None]
    fold = fm.tan(np.deg2rad(p.fold_deg))
    # midrib fold (V, edges up), secondary-vein ripples near the margin, tip curling down
    z = fold * np.abs(y) - p.curl * length * s[:, None] ** 2
    z = z + 0.012 * length * np.sin(np.pi * s * (teeth + 1))[:, None] * np.abs(w[None]) ** 2
    top = np.stack(np.broadcast_arrays(x, y, z), -1)
    # one proportional edit for individuality, as on the sepals
    flat = top.reshape(-1, 3)
    c = top[int(rng.integers(len(s) // 3, len(s))), int(rng.integers(0, cols))]
    d = rng.normal(size=3) * np.array([0.2, 0.2, 1.0])
    d = d / (fm.norm(d) + 1e-12) * 0.05 * length
    flat = proportional_edit(flat, c, d, radius=0.5 * length)
    top = flat.reshape(len(s), cols, 3)
    nrm = np.cross(np.gradient(top, axis=0), np.gradient(top, axis=1))
    nrm /= fm.norm(nrm, axis=2, keepdims=True) + 1e-12
    nrm *= np.sign(nrm[..., 2:3].mean() + 1e-12)
    bottom = top - p.leaf_thickness_mm * nrm
    return top, bottom
