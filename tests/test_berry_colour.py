"""Strawberry skin colour per ripeness stage stays inside the CIELAB bounds of published colorimetry
(SKIN_LAB_BOUNDS below, sources in docs/field.md): thousands of sampled base colours, each
converted sRGB -> CIELAB here with the standard D65 formulas (IEC 61966-2-1 and CIE 15), not with the
project's own code."""

import numpy as np
import pytest
from oracles import skin_base_srgb

from generator.spec.scene_spec import STAGE_RANGES
from materials import palette

# Where the skin's base colour may lie per ripeness stage, in CIELAB (D65): lightness L*, chroma C*ab and
# hue angle h_ab (degrees). Our reading of published colorimetry of strawberry skin (docs/field.md, "Colour"):
# ripe fruit is dark and saturated red with h_ab about 15-45 deg (Wrolstad et al. 2008 report L*, chroma
# and hue of fresh berries of several genotypes; Janurianti et al. 2021 measured L* 18.5, a* 67.0, b* 20.9,
# i.e. h_ab 17 deg, on fully red fruit); white and green fruit lie near h_ab 90-125 deg with high L*; the
# turning stages run between the two. Outside these boxes are the colours no strawberry skin has: magenta or
# purple (h_ab below ~10 deg), orange (above ~50 deg on red fruit), or grey.
SKIN_LAB_BOUNDS = {
    "unripe": {"L": (50.0, 92.0), "C": (12.0, 60.0), "h": (80.0, 130.0)},
    "turning": {"L": (38.0, 90.0), "C": (15.0, 80.0), "h": (22.0, 100.0)},
    "ripe": {"L": (18.0, 52.0), "C": (35.0, 88.0), "h": (15.0, 45.0)},
}

# sRGB (D65) -> XYZ, IEC 61966-2-1
_M = np.array(
    [[0.4124564, 0.3575761, 0.1804375], [0.2126729, 0.7151522, 0.0721750], [0.0193339, 0.1191920, 0.9503041]]
)
_WHITE = np.array([0.95047, 1.0, 1.08883])


def srgb_to_lch(srgb):
    c = np.asarray(srgb, dtype=np.float64)
    lin = np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)
    xyz = lin @ _M.T / _WHITE
    d = 6 / 29
    f = np.where(xyz > d**3, np.cbrt(xyz), xyz / (3 * d * d) + 4 / 29)
    L = 116 * f[..., 1] - 16
    a = 500 * (f[..., 0] - f[..., 1])
    b = 200 * (f[..., 1] - f[..., 2])
    return L, np.hypot(a, b), np.degrees(np.arctan2(b, a)) % 360


def test_lab_conversion_on_known_colours():
    # reference values (CIE 15 / Bruce Lindbloom's calculator): white, sRGB red, a mid grey
    L, C, h = srgb_to_lch([1.0, 1.0, 1.0])
    assert L == pytest.approx(100.0, abs=0.05) and C < 0.05
    L, C, h = srgb_to_lch([1.0, 0.0, 0.0])
    assert (L, C, h) == pytest.approx((53.24, 104.55, 39.99), abs=0.05)
    L, C, h = srgb_to_lch([0.5, 0.5, 0.5])
    assert L == pytest.approx(53.39, abs=0.05) and C < 0.05


def _samples(stage, n, hue_jitter=palette.HUE_JITTER, value_jitter=palette.VALUE_JITTER, seed=0):
    rng = np.random.default_rng(seed)
    lo, hi = STAGE_RANGES[stage]
    r, u = rng.uniform(lo, hi, n), rng.uniform(0.0, 1.0, n)
    rgb = np.array([skin_base_srgb(a, b, hue_jitter, value_jitter) for a, b in zip(r, u, strict=True)])
    return np.stack(srgb_to_lch(rgb), 1)


def _outside(lch, stage):
    b = SKIN_LAB_BOUNDS[stage]
    ok = np.ones(len(lch), bool)
    for k, key in enumerate(("L", "C", "h")):
        ok &= (lch[:, k] >= b[key][0]) & (lch[:, k] <= b[key][1])
    return ~ok


@pytest.mark.parametrize("stage", sorted(STAGE_RANGES))
def test_every_sampled_base_colour_is_inside_its_stage_bounds(stage):
    lch = _samples(stage, 3000)
    bad = _outside(lch, stage)
    assert not bad.any(), lch[bad][:5]
    # the jitter is real: the stage spreads over the box, not one colour
    assert np.ptp(lch[:, 2]) > 5.0 and np.ptp(lch[:, 0]) > 5.0


def test_the_bounds_reject_the_colours_the_old_jitter_made():
    # negative control: the jitter of before (hue +-0.02 of a turn, value +-12 %: the magenta and orange
    # berries) leaves the ripe box for about a fifth of the berries, and a green colour is not a ripe one
    assert _outside(_samples("ripe", 2000, hue_jitter=0.02, value_jitter=0.12), "ripe").mean() > 0.1
    assert _outside(np.stack(srgb_to_lch(np.array([[0.5, 0.66, 0.3]])), 1), "ripe").all()
    magenta = np.stack(srgb_to_lch(np.array([[0.6, 0.05, 0.35]])), 1)
    assert _outside(magenta, "ripe").all() and _outside(magenta, "turning").all()


def test_the_shader_uses_the_bounded_jitter():
    from materials.blender.strawberry import SKIN_INPUTS

    d = {name: default for name, _, default, *_ in SKIN_INPUTS}
    assert d["Hue Jitter"] == palette.HUE_JITTER and d["Value Jitter"] == palette.VALUE_JITTER
