"""camera.depth_noise: stereo's matcher without Blender, on synthetic IR pairs (a random-dot image and its copy
shifted by a known disparity): it finds the disparity, reports it in the device's disparity steps, reports
nothing for a surface nearer than the preset's minimum depth (beyond the end of its disparity search) or
without texture, and adds the imagers' shot noise with a given generator."""

from __future__ import annotations

import numpy as np
import pytest

from generator.spec import stereo_depth as sd
from generator.spec.sensors import PRESETS

pytest.importorskip("cv2")

W, H = 320, 240
FX = 300.0


def pair(disp_px: int, seed: int = 0, texture: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """A left image (random dots blurred over ~2 px, linear luminance) and the right image of a fronto-parallel
    plane at disparity ``disp_px``: right(x) = left(x + d)."""
    rng = np.random.default_rng(seed)
    base = np.full((H, W + disp_px), 0.2)
    if texture:
        base += 0.6 * (rng.uniform(size=base.shape) < 0.2)
        base = (base + np.roll(base, 1, 0) + np.roll(base, 1, 1)) / 3
    return base[:, :W].copy(), base[:, disp_px : disp_px + W].copy()


def right_of_band(d: np.ndarray, dev) -> np.ndarray:
    return d[:, int(np.ceil(sd.max_disparity_px(FX, dev))) + 8 :]


@pytest.mark.parametrize("name", ["realsense_d435", "oak_d_pro"])
def test_matcher_finds_the_disparity_in_the_device_steps(name):
    dev = PRESETS[name]
    true = 20  # inside the search: FX * baseline / min_z is 53.6 px (D435) and 64.3 px (OAK-D Pro)
    assert true < sd.max_disparity_px(FX, dev)
    left, right = pair(true)
    d = right_of_band(sd.disparity(left, right, FX, dev), dev)
    valid = d > 0
    assert valid.mean() > 0.9
    assert np.median(np.abs(d[valid] - true)) < 0.1
    step = dev.disparity_step_px * FX / dev.depth_focal_px()
    k = d[valid] / step
    assert np.allclose(k, np.round(k), atol=1e-6)  # every value a whole number of the device's steps
    # control: the device's step at this fx is no divisor of OpenCV's 1/16 px, so SGBM's raw values fail it
    assert not np.allclose(d[valid] * 16, np.round(d[valid] * 16), atol=1e-6)


@pytest.mark.parametrize("name", ["realsense_d435", "realsense_d405"])
def test_a_surface_nearer_than_min_z_has_no_depth(name):
    dev = PRESETS[name]
    max_d = sd.max_disparity_px(FX, dev)
    inside, beyond = int(max_d * 0.8), int(max_d * 1.25) + 1  # depths just farther and nearer than min-Z
    near = right_of_band(sd.disparity(*pair(beyond), FX, dev), dev)
    assert (near > 0).sum() == 0
    far = right_of_band(sd.disparity(*pair(inside), FX, dev), dev)
    assert (far > 0).mean() > 0.9  # control: the same texture a little farther is matched


def test_a_surface_without_texture_has_no_depth():
    dev = PRESETS["realsense_d405"]
    plain = right_of_band(sd.disparity(*pair(10, texture=False), FX, dev), dev)
    assert (plain > 0).sum() == 0
    assert not sd.textured(sd.to_8bit(pair(10, texture=False)[0])).any()
    assert sd.textured(sd.to_8bit(pair(10)[0])).mean() > 0.9  # control


def test_imager_noise_is_shot_noise_from_the_given_generator():
    luma = np.full((200, 200), 0.25)
    luma[0, 0] = 1.0  # the 99.5th percentile (auto-exposure top) stays 0.25: the plate fills the full well
    a = sd.with_sensor_noise(luma, np.random.default_rng(1))
    b = sd.with_sensor_noise(luma, np.random.default_rng(1))
    assert np.array_equal(a, b)
    assert not np.array_equal(a, sd.with_sensor_noise(luma, np.random.default_rng(2)))
    e = sd.FULL_WELL_E
    want = 0.25 * np.sqrt(e + sd.READ_NOISE_E**2) / e  # sqrt(electrons + read^2), back in luma units
    assert np.std(a[1:]) == pytest.approx(want, rel=0.05)
    assert np.mean(a[1:]) == pytest.approx(0.25, rel=0.01)


def fractional_pair(disp_px: float, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """As ``pair`` at a disparity with a fraction: dots drawn at 4x the resolution, each image the 4 x 4
    average of its pixels' area (as an imager integrates), the right one shifted by round(4 * d) fine pixels."""
    s = 4
    shift = round(s * disp_px)
    rng = np.random.default_rng(seed)
    fine = 0.2 + 0.6 * (rng.uniform(size=(H, (W + 40) * s // 2)) < 0.2)
    fine = np.repeat(np.repeat(fine, 2, 1), s, 0)[: H * s]  # dots 2 px wide, s rows tall
    fine = (fine + np.roll(fine, 2, 0) + np.roll(fine, 2, 1)) / 3

    def area(x):
        return x[:, : W * s].reshape(H, s, W, s).mean(axis=(1, 3))

    return area(fine), area(fine[:, shift:])


def test_refined_disparity_has_no_pixel_locking(monkeypatch):
    dev = PRESETS["realsense_d435"]
    true = 20.5  # half a pixel: where SGBM's parabola locks worst
    left, right = fractional_pair(true)
    d = right_of_band(sd.disparity(left, right, FX, dev), dev)[10:-10, :-10]
    err = d[d > 0] - true
    assert (d > 0).mean() > 0.9
    assert np.sqrt(np.mean(err**2)) < 0.08  # 0.055 measured
    monkeypatch.setattr(sd, "REFINE_MIN_NCC", 2.0)  # control: no window refined, SGBM's own estimate
    d0 = right_of_band(sd.disparity(left, right, FX, dev), dev)[10:-10, :-10]
    err0 = d0[d0 > 0] - true
    assert np.sqrt(np.mean(err0**2)) > 0.15  # 0.25 measured
