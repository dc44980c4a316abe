"""Colours shared by the shaders and the exported vertex colours (bpy-free).

Stops are given in sRGB (what a person picks in a colour picker) and converted to the linear values
Blender's nodes use. Ripeness 0 is unripe (green-white), about 0.5 turning (pink), 1 ripe (deep red).
"""

from __future__ import annotations

import numpy as np

from common import fixedmath as fm

# position in [0, 1] of *local* ripeness -> sRGB colour
SKIN_STOPS_SRGB = [
    (0.00, (0.50, 0.66, 0.30)),  # unripe green (a leafy green, not mint)
    (0.14, (0.66, 0.76, 0.42)),  # green-white
    (0.28, (0.88, 0.87, 0.68)),  # white
    (0.52, (0.95, 0.58, 0.52)),  # turning pink
    (0.78, (0.75, 0.09, 0.08)),  # red
    (1.00, (0.58, 0.03, 0.04)),  # deep red
]
# achenes: yellow-green on green fruit (darker than its skin, so they show), yellow on white and turning
# fruit, yellow to red-brown on ripe fruit (the per-achene mix towards ACHENE_RIPE_DARK_SRGB, see
# materials/strawberry.py)
ACHENE_STOPS_SRGB = [
    (0.00, (0.72, 0.70, 0.22)),
    (0.30, (0.86, 0.74, 0.30)),
    (0.60, (0.90, 0.72, 0.30)),
    (1.00, (0.80, 0.58, 0.20)),
]
ACHENE_RIPE_DARK_SRGB = (0.45, 0.16, 0.07)  # red-brown achenes on ripe fruit
LEAF_DARK_SRGB = (0.16, 0.33, 0.08)
LEAF_LIGHT_SRGB = (0.36, 0.55, 0.17)
SKIN_YELLOW_SRGB = (0.55, 0.45, 0.05)  # the subtle yellow added near the calyx

RIPENESS_STAGES = {"unripe": 0.1, "turning": 0.5, "ripe": 0.95}
# How much the tip leads the shoulders when ripening (see ``local_ripeness``).
TIP_LEAD = 0.6


# Per-instance jitter of the skin colour (materials/strawberry.py "Hue Jitter" / "Value Jitter" defaults):
# the HSV hue moves by up to +-HUE_JITTER (of a full turn) and the value by a factor 1 +- VALUE_JITTER.
HUE_JITTER = 0.012
VALUE_JITTER = 0.10


def srgb_to_linear(c):
    """sRGB-encoded values in [0, 1] to linear light (the IEC 61966-2-1 curve), elementwise, as float64."""
    c = np.asarray(c, dtype=np.float64)
    return np.where(c <= 0.04045, c / 12.92, fm.power((c + 0.055) / 1.055, 2.4))


def linear_to_srgb(c):
    """Linear values to sRGB encoding (the inverse of :func:`srgb_to_linear`), elementwise, clipped to [0, 1]
    first."""
    c = np.clip(np.asarray(c, dtype=np.float64), 0.0, 1.0)
    return np.where(c <= 0.0031308, c * 12.92, 1.055 * fm.power(c, 1 / 2.4) - 0.055)


def linear_stops(stops):
    """A colour ramp's stops [(position, sRGB colour)] with the colours made linear (what Blender's ColorRamp
    takes), as tuples of floats."""
    return [(pos, tuple(float(x) for x in srgb_to_linear(col))) for pos, col in stops]


def local_ripeness(ripeness: float, height01):
    """Ripening runs from the tip (height 0) to the shoulders (height 1)."""
    return np.clip(ripeness * (1.0 + TIP_LEAD) - TIP_LEAD * np.asarray(height01, dtype=np.float64), 0.0, 1.0)


def ramp(stops, x):
    """Linear interpolation of a colour ramp given as [(pos, rgb), ...] (what ShaderNodeValToRGB does)."""
    pos = np.array([s[0] for s in stops])
    cols = np.array([s[1] for s in stops], dtype=np.float64)
    x = np.asarray(x, dtype=np.float64)
    return np.stack([np.interp(x, pos, cols[:, k]) for k in range(3)], axis=-1)


def ripeness_stage(r: float) -> str:
    """The ripeness stage of ``r`` (0 unripe to 1 ripe): ``unripe`` below 0.33, ``turning`` below 0.75, else
    ``ripe``."""
    if r < 0.33:
        return "unripe"
    if r < 0.75:
        return "turning"
    return "ripe"
