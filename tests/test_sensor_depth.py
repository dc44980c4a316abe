"""Sensor presets and the analytic stereo depth (camera.sensor, camera.depth_noise: analytic), without Blender:
cam_K against the datasheet fields of view, the depth error against the stereo law on a flat textured target,
occlusion bands against the disparity step, dropout, range; and what stats and visualize report of it."""

from __future__ import annotations

import dataclasses
import json
import math
import shutil

import imageio.v3 as iio
import numpy as np
import pytest
from bop_fixture import make_dataset
from cli_runner import run_main

from generator.spec.config import load_config
from generator.spec.depth_noise import ViewInputs, analytic_depth
from generator.spec.sensors import PRESETS, preset

W, H = 320, 240


def K_of(dev, w=W, h=H):
    fx, fy = dev.color.focal_px(w, h)
    return np.array([[fx, 0, w / 2], [0, fy, h / 2], [0, 0, 1.0]])


def textured(rng, shape=(H, W)):
    return rng.uniform(0.05, 0.6, (*shape, 3))


def plane(z_mm):
    return np.full((H, W), float(z_mm))


@pytest.mark.parametrize("name", list(PRESETS))
def test_cam_k_puts_the_datasheet_fov_edge_on_the_image_border(name):
    dev = PRESETS[name]
    c = dev.color
    K = K_of(dev, c.width, c.height)  # native resolution: both fields of view are the datasheet's
    assert K[0, 0] * math.tan(math.radians(c.hfov_deg / 2)) + K[0, 2] == pytest.approx(c.width)
    assert K[1, 1] * math.tan(math.radians(c.vfov_deg / 2)) + K[1, 2] == pytest.approx(c.height)
    # a 640x480 mode crops the native image to 4:3 about its centre: the narrower extent keeps its FOV
    K = K_of(dev, 640, 480)
    hx = K[0, 0] * math.tan(math.radians(c.hfov_deg / 2))
    hy = K[1, 1] * math.tan(math.radians(c.vfov_deg / 2))
    assert min(hx / 320, hy / 240) == pytest.approx(1.0)
    assert max(hx / 320, hy / 240) >= 1.0


def test_config_sensor_sets_cam_k_and_ideal_dumps_as_before():
    ideal = load_config()
    assert "sensor" not in ideal.model_dump()["camera"]  # the digest of every existing config is unchanged
    d435 = load_config(overrides={"camera.sensor": "realsense_d435"})
    fx, fy, cx, cy = d435.camera.intrinsics()
    w, h = d435.camera.width, d435.camera.height
    assert (fx, fy) == pytest.approx(PRESETS["realsense_d435"].color.focal_px(w, h))
    assert (cx, cy) == (w / 2, h / 2)
    assert d435.digest() != ideal.digest()
    assert fx != ideal.camera.intrinsics()[0]


def test_depth_noise_without_a_sensor_is_refused_naming_the_field(tmp_path):
    r = run_main(
        "generator",
        ["generate", "--out", tmp_path / "o", "--set", "camera.depth_noise=analytic", "--scenes", "1"],
    )
    assert r.returncode == 2, r.stderr
    assert "camera" in r.stderr and "depth_noise 'analytic' needs a camera.sensor preset" in r.stderr
    assert "Traceback" not in r.stderr and not (tmp_path / "o").exists()
    r = run_main("generator", ["generate", "--out", tmp_path / "o", "--set", "camera.sensor=kinect"])
    assert r.returncode == 2 and "camera.sensor: must be one of" in r.stderr and "realsense_d405" in r.stderr


def rms_by_distance(dev, zs, rng):
    tex = textured(rng)
    out = []
    for z in zs:
        s = analytic_depth(ViewInputs(plane(z), tex, K_of(dev)), dev, rng)
        v = s > 0
        out.append((float(np.sqrt(np.mean((s[v] - z) ** 2))), float(v.mean())))
    return out


@pytest.mark.parametrize("name", list(PRESETS))
def test_flat_target_error_follows_the_stereo_law(name):
    dev = PRESETS[name]
    rng = np.random.default_rng(3)
    zs = np.linspace(dev.min_z_m * 1.1, min(dev.max_z_m, 2.0) * 0.9, 5) * 1000
    rows = rms_by_distance(dev, zs, rng)
    rms = np.array([r[0] for r in rows])
    # the law computed here from the datasheet figures, not with the module's helper
    f = dev.depth.width / 2 / math.tan(math.radians(dev.depth.hfov_deg / 2))
    law = zs**2 * dev.subpixel_px / (f * dev.baseline_m * 1000)
    np.testing.assert_allclose(rms, law, rtol=0.1)
    a = np.polyfit(np.log(zs), np.log(rms), 1)[0]
    assert 1.9 < a < 2.1
    assert all(0.9 <= r[1] <= 0.995 for r in rows)  # textured, in range: a few blob-shaped dropouts only
    # negative control: a device with twice the baseline misses the law of the datasheet's by 2x
    wide = dataclasses.replace(dev, baseline_m=2 * dev.baseline_m)
    rms_w = np.array([r[0] for r in rms_by_distance(wide, zs, rng)])
    assert np.all(rms_w < 0.6 * law)


@pytest.mark.parametrize("name", list(PRESETS))
def test_nothing_nearer_than_min_z_or_farther_than_max_z(name):
    dev = PRESETS[name]
    rng = np.random.default_rng(0)
    tex = textured(rng)
    near = analytic_depth(ViewInputs(plane(dev.min_z_m * 900), tex, K_of(dev)), dev, rng)
    far = analytic_depth(ViewInputs(plane(dev.max_z_m * 1100), tex, K_of(dev)), dev, rng)
    assert not near.any() and not far.any()
    ok = analytic_depth(ViewInputs(plane(dev.min_z_m * 1200), tex, K_of(dev)), dev, rng)
    assert (ok > 0).mean() > 0.9  # control: just inside the range it reports depth


def step_scene(z_fg, z_bg, x0=140, x1=180):
    d = plane(z_bg)
    d[:, x0:x1] = z_fg
    return d


@pytest.mark.parametrize(("name", "sides"), [("realsense_d405", "left"), ("oak_d_pro", "both")])
def test_occlusion_band_on_the_side_and_of_the_width_the_imagers_offsets_give(name, sides):
    dev = dataclasses.replace(PRESETS[name], subpixel_px=1e-6)  # no noise: only the geometry
    z_fg, z_bg = dev.min_z_m * 1000 * 1.5, dev.min_z_m * 1000 * 3
    K = K_of(dev)
    flat = np.full((H, W, 3), 0.3)
    flat += np.random.default_rng(1).uniform(0, 0.2, flat.shape)  # textured for the passive D405
    rng = np.random.default_rng(5)
    out = analytic_depth(ViewInputs(step_scene(z_fg, z_bg), flat, K), dev, rng)
    xl, xr = dev.imager_offsets_m()
    # a background pixel left of the edge is hidden from the right imager when the edge covers it there
    w_left = K[0, 0] * xr * (1 / (z_fg / 1000) - 1 / (z_bg / 1000))
    w_right = K[0, 0] * -xl * (1 / (z_fg / 1000) - 1 / (z_bg / 1000))
    rows = slice(20, H - 20)
    holes_left = (out[rows, 100:140] == 0).mean(0)  # share of rows without depth, per column
    holes_right = (out[rows, 180:220] == 0).mean(0)
    n_left = int((holes_left > 0.8).sum())
    n_right = int((holes_right > 0.8).sum())
    assert abs(n_left - w_left) <= 1.5, (n_left, w_left)
    assert holes_left[: 40 - int(w_left) - 2].mean() < 0.1  # beyond the band: the background is there
    if sides == "left":
        assert n_right == 0
    else:
        assert abs(n_right - w_right) <= 1.5, (n_right, w_right)
    # negative control: the same depth step with the foreground farther away casts a narrower band
    out2 = analytic_depth(ViewInputs(step_scene(z_fg * 1.5, z_bg), flat, K), dev, rng)
    assert int(((out2[rows, 100:140] == 0).mean(0) > 0.8).sum()) < n_left


def test_dark_and_untextured_surfaces_drop_out_where_the_device_has_no_projector():
    rng = np.random.default_rng(2)
    grey = np.full((H, W, 3), 0.3)  # no texture at all
    dark = textured(rng) * 0.02  # lit well below the matcher's threshold
    d405, d435 = PRESETS["realsense_d405"], PRESETS["realsense_d435"]
    z405, z435 = plane(300), plane(500)
    fill = {}
    for label, dev, z, rgb in (
        ("passive grey", d405, z405, grey),
        ("active grey", d435, z435, grey),
        ("passive dark", d405, z405, dark),
        ("active dark", d435, z435, dark),
        ("passive textured", d405, z405, textured(rng)),
    ):
        fill[label] = (analytic_depth(ViewInputs(z, rgb, K_of(dev)), dev, rng) > 0).mean()
    assert fill["passive grey"] < 0.1 and fill["active grey"] > 0.9  # the projector's dots add texture
    assert fill["passive dark"] < 0.6 and fill["active dark"] < 0.6
    assert fill["passive textured"] > 0.9  # control: the same passive device on texture


def test_same_generator_seed_gives_the_same_sensor_depth():
    dev = preset("realsense_d435")
    rgb = textured(np.random.default_rng(0))
    a, b, c = (
        analytic_depth(ViewInputs(plane(600), rgb, K_of(dev)), dev, np.random.default_rng(s))
        for s in (9, 9, 10)
    )
    assert np.array_equal(a, b) and not np.array_equal(a, c)


@pytest.fixture
def sensor_dataset(tmp_path):
    """The independent BOP fixture with a depth_sensor/ made from its exact depth: +3 mm on the left half,
    -1 mm on the right, and the top quarter of each image a hole."""
    root = make_dataset(tmp_path / "ds")
    sd = root / "train_pbr" / "000000"
    (sd / "depth_sensor").mkdir()
    for p in sorted((sd / "depth").glob("*.png")):
        d = iio.imread(p).astype(np.int64)
        s = d.copy()
        s[:, : d.shape[1] // 2] += 30  # depth_scale 0.1: +3 mm
        s[:, d.shape[1] // 2 :] -= 10
        s[d == 0] = 0
        s[: d.shape[0] // 4] = 0
        iio.imwrite(sd / "depth_sensor" / p.name, s.astype(np.uint16))
    return root


def test_stats_reports_fill_rate_and_error_by_distance(sensor_dataset, tmp_path):
    r = run_main("bop", ["stats", sensor_dataset, "--out", tmp_path / "st"])
    assert r.returncode == 0, r.stderr
    rows = json.loads((tmp_path / "st" / "stats.json").read_text())["sensor_depth"]
    sd = sensor_dataset / "train_pbr" / "000000"
    exact = np.stack([iio.imread(p) * 0.1 for p in sorted((sd / "depth").glob("*.png"))])
    h, w = exact.shape[1:]
    hit = exact > 0
    filled = hit.copy()
    filled[:, : h // 4] = False
    err = np.where(np.arange(w) < w // 2, 3.0, -1.0)[None, None, :] * np.ones_like(exact)
    for row in rows:
        lo, hi = row["range_mm"]
        sel = hit & (exact >= lo) & (exact < hi)
        f = filled & sel
        assert row["pixels"] == sel.sum()
        assert row["fill"] == pytest.approx(f.sum() / sel.sum())
        assert row["rms_mm"] == pytest.approx(np.sqrt(np.mean(err[f] ** 2)), abs=0.01)
    assert "sensor depth: fill rate" in r.stdout and "mm: fill" in r.stdout
    # negative control: without depth_sensor/ the summary has no such section
    shutil.rmtree(sd / "depth_sensor")
    r = run_main("bop", ["stats", sensor_dataset, "--out", tmp_path / "st2"])
    assert r.returncode == 0 and "sensor depth" not in r.stdout
    assert "sensor_depth" not in json.loads((tmp_path / "st2" / "stats.json").read_text())


def test_visualize_draws_exact_sensor_and_difference_side_by_side(sensor_dataset, tmp_path):
    r = run_main("bop", ["visualize", sensor_dataset, "--out", tmp_path / "v"])
    assert r.returncode == 0, r.stderr
    img = iio.imread(tmp_path / "v" / "000000_000000_depth.png")
    exact = iio.imread(sensor_dataset / "train_pbr" / "000000" / "depth" / "000000.png")
    h, w = exact.shape
    assert img.shape == (h, 3 * w, 3)
    sensor_panel, diff_panel = img[:, w : 2 * w], img[:, 2 * w :]
    assert not sensor_panel[: h // 4].any()  # the hole is black
    hit = exact[h // 4 :] > 0
    left, right = diff_panel[h // 4 :, : w // 2], diff_panel[h // 4 :, w // 2 :]
    # +3 mm reads red (sensor farther), -1 mm blue-ish (nearer)
    assert (left[..., 0].astype(int) > left[..., 2])[hit[:, : w // 2]].all()
    assert (right[..., 2].astype(int) > right[..., 0])[hit[:, w // 2 :]].all()


def test_stats_refuses_a_bad_depth_scale_naming_file_and_field(sensor_dataset, tmp_path):
    p = sensor_dataset / "train_pbr" / "000000" / "scene_camera.json"
    cam = json.loads(p.read_text())
    cam["0"]["depth_scale"] = "0.1"
    p.write_text(json.dumps(cam))
    r = run_main("bop", ["stats", sensor_dataset, "--out", tmp_path / "st"])
    assert r.returncode == 2, r.stderr
    assert 'scene_camera.json ["0"].depth_scale: must be a positive finite number' in r.stderr
    assert "Traceback" not in r.stderr and not (tmp_path / "st" / "summary.txt").exists()


def test_stats_refuses_a_sensor_depth_of_another_size_naming_it(sensor_dataset, tmp_path):
    p = sensor_dataset / "train_pbr" / "000000" / "depth_sensor" / "000001.png"
    iio.imwrite(p, np.zeros((10, 12), np.uint16))
    r = run_main("bop", ["stats", sensor_dataset, "--out", tmp_path / "st"])
    assert r.returncode == 2, r.stderr
    assert "depth_sensor/000001.png: size 12x10" in r.stderr and "Traceback" not in r.stderr
    assert not (tmp_path / "st" / "summary.txt").exists()


@pytest.mark.parametrize("name", list(PRESETS))
def test_a_preset_switches_its_lens_shutter_noise_and_exposure_on(name):
    dev = PRESETS[name]
    cam = load_config(overrides={"camera.sensor": name}).camera
    assert cam.lens is not None and cam.lens.f_number == (dev.optics.f_number,) * 2
    assert cam.lens.focal_length_mm == dev.optics.focal_length_mm and cam.lens.focus == "target"
    # a rolling shutter exactly where the datasheet's colour camera has one
    assert (cam.motion.rolling_shutter_s > 0) == (dev.color.shutter == "rolling")
    assert cam.noise is not None and cam.exposure is not None
    ideal = load_config().camera
    assert (ideal.lens, ideal.motion, ideal.noise, ideal.exposure) == (None,) * 4  # control


def test_explicit_camera_sections_win_over_the_preset_and_null_stays_off():
    from generator.overrides import apply_set_overrides
    from generator.spec.config import Config

    cfg = load_config(
        overrides={
            "camera.sensor": "realsense_d435",
            "camera.lens": None,
            "camera.motion.speed_m_s": [0.1, 0.2],
        }
    )
    assert cfg.camera.lens is None
    assert cfg.camera.motion.speed_m_s == (0.1, 0.2)  # the user's key ...
    assert cfg.camera.motion.rolling_shutter_s == pytest.approx(1 / 60)  # ... beside the preset's
    again = Config.model_validate(cfg.model_dump(mode="json"))  # the dataset's config.json read back
    assert again.camera.lens is None and again.digest() == cfg.digest()
    assert apply_set_overrides(cfg, {"camera.width": 320}).camera.lens is None  # and after a --set


def test_surface_pixels_leave_out_a_margin_around_depth_steps_only():
    from bop.sensor_depth import EDGE_MARGIN_PX, away_from_edges

    z = np.tile(np.linspace(300.0, 600.0, W), (H, 1))  # a steep slope, 1.25 mm a pixel: no discontinuity
    assert away_from_edges(z).all()
    z[:, 150:] += 100.0  # a 100 mm step between columns 149 and 150
    keep = away_from_edges(z)
    lo, hi = 149 - EDGE_MARGIN_PX, 150 + EDGE_MARGIN_PX  # both sides of the step, and the margin about them
    assert not keep[:, lo : hi + 1].any()
    assert keep[:, :lo].all() and keep[:, hi + 1 :].all()
    z[100, 50] = 0.0  # a pixel without exact depth is an edge too
    assert not away_from_edges(z)[100 - EDGE_MARGIN_PX : 101 + EDGE_MARGIN_PX, 50].any()


@pytest.mark.parametrize("name", ["realsense_d405", "realsense_d435"])
def test_stereo_view_is_right_of_the_band_the_disparity_search_cannot_reach(name):
    from generator.spec.stereo_depth import in_stereo_view, max_disparity_px

    dev = PRESETS[name]
    fx = K_of(dev)[0, 0]
    view = in_stereo_view(plane(400.0), fx, dev)
    # the left imager sits -offset in the colour camera: its column u_left = u + fx * offset / z
    shift = fx * dev.color_offset_m / 0.4
    first = int(np.ceil(np.ceil(max_disparity_px(fx, dev)) - shift))
    assert not view[:, : first - 1].any() and view[:, first + 1 : W - int(np.ceil(shift)) - 1].all()
    if dev.color_offset_m > 0:  # the colour camera sees past the left imager's right border
        assert not view[:, -1].any()
