"""Lens and motion as Cycles renders them (generator/blender/camera_effects.py), measured in tiny renders
against the optics they model, and a generated dataset with every effect on keeping the labels of the ideal
camera.

- Depth of field: a small emissive sphere at depth z, out of focus, spreads into a disc whose second moment
  gives its diameter; it matches the thin-lens circle of confusion c = A |z - z_f| / z * f / (z_f - f)
  (A = f / N; pixels of pitch v / f_px, v the focused lens's image distance) for the sampled f-number and focus.
- Motion blur: the same sphere seen by a camera moving across the view during the exposure streaks into a line
  of length f_px * v * t_exp / z.
- Rolling shutter: a thin upright bar seen by a camera moving sideways leans: each row is exposed later than
  the one above, over the readout time.
"""

from __future__ import annotations

import json
import subprocess
import sys

import imageio.v3 as iio
import numpy as np
import pytest

from generator.spec.camera_sampling import View
from generator.spec.config import load_config
from generator.spec.view_optics import sample_view_optics
from tests.cli_runner import ROOT, checkout_env, generate

pytestmark = pytest.mark.slow  # renders with Cycles

W = H = 64
FX = 300.0
TINY = ROOT / "tests" / "data" / "tiny.yaml"

# One Blender process: an emissive sphere (or an upright bar) on black, the camera at the origin looking down
# -Z with cam_K (FX, centred), each view's optics applied with the generator's own function, Cycles at
# 256 samples without denoising; prints each render's intensity moments and per-row centroids.
PROBE = f"""
import bpy, json, sys
import numpy as np
from mathutils import Matrix
from generator.blender.camera_effects import apply_view_optics
from generator.blender.render import CyclesSettings, configure_cycles, read_exr_passes, reset_scene, set_camera_intrinsics
from generator.blender.render import set_multilayer_exr
from generator.spec.view_optics import ViewOptics
job = json.loads(sys.argv[1])
W = H = {W}
K = np.array([[{FX}, 0, W / 2], [0, {FX}, H / 2], [0, 0, 1.0]])
scene = reset_scene()
configure_cycles(scene, W, H, 0, CyclesSettings(256, denoise=False, adaptive_threshold=0.0))
if job["shape"] == "point":
    bpy.ops.mesh.primitive_uv_sphere_add(radius=0.0004, location=(0.0, 0.0, -job["z"]))
else:
    bpy.ops.mesh.primitive_cube_add(size=1.0, location=(0.0, 0.0, -job["z"]), scale=(0.0008, 0.2, 0.0008))
mat = bpy.data.materials.new("glow")
mat.use_nodes = True
nt = mat.node_tree
nt.nodes.clear()
em = nt.nodes.new("ShaderNodeEmission")
em.inputs["Strength"].default_value = 50.0
nt.links.new(em.outputs[0], nt.nodes.new("ShaderNodeOutputMaterial").inputs[0])
bpy.context.object.data.materials.append(mat)
cam = bpy.data.objects.new("cam", bpy.data.cameras.new("cam"))
scene.collection.objects.link(cam)
scene.camera = cam
set_camera_intrinsics(cam, K, W, H)
set_multilayer_exr(scene)
ys, xs = np.mgrid[0:H, 0:W] + 0.5
res = {{}}
for name, opt in job["views"].items():
    cam.matrix_world = Matrix(np.eye(4).tolist())
    apply_view_optics(scene, cam, ViewOptics(**opt), K, W, H)
    scene.render.filepath = job["tmp"] + "/" + name + ".exr"
    bpy.ops.render.render(write_still=True)
    img = np.asarray(read_exr_passes(scene.render.filepath)["ViewLayer.Combined.R"], dtype=np.float64)
    w = img / img.sum()
    mx, my = (w * xs).sum(), (w * ys).sum()
    res[name] = {{
        "var": float((w * ((xs - mx) ** 2 + (ys - my) ** 2)).sum()),
        "rows": ((img * xs).sum(1) / np.maximum(img.sum(1), 1e-12)).tolist(),
    }}
print("RESULT", json.dumps(res))
"""

AXIS_VIEW = View(np.diag([1.0, -1.0, -1.0]), np.zeros(3), np.eye(4), [1.0], 1)  # Blender camera at the origin


def _probe(tmp_path, shape: str, z: float, views: dict) -> dict:
    job = {"shape": shape, "z": z, "tmp": str(tmp_path), "views": views}
    r = subprocess.run(
        [sys.executable, "-c", PROBE, json.dumps(job)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        env=checkout_env(),
        timeout=300,
    )
    assert r.returncode == 0, r.stderr[-3000:]
    return json.loads(r.stdout.split("RESULT", 1)[1])


def _optics(seed: int, **sections) -> dict:
    """One view's optics drawn by the generator's sampler for a config with these camera sections."""
    cfg = load_config(overrides={f"camera.{k}": v for k, v in sections.items()})
    o = sample_view_optics(np.random.default_rng(seed), cfg.camera, AXIS_VIEW, None)
    return o.model_dump(mode="json")


def thin_lens_coc_px(f_mm: float, n: float, z: float, z_f: float) -> float:
    """Circle-of-confusion diameter in pixels. On the sensor c = A |z - z_f| / z * f / (z_f - f), A = f / N; the
    sensor of a lens focused at z_f lies at v = f z_f / (z_f - f) behind it, so cam_K's f_px = v / pitch and the
    pitch is v / f_px (with the pitch f / f_px instead, a 25 mm lens focused at 0.15 m is 20 % off)."""
    f = f_mm * 1e-3
    c = (f / n) * abs(z - z_f) / z * f / (z_f - f)
    v = f * z_f / (z_f - f)
    return c / (v / FX)


def _disc_diameter(var_blur: float, var_sharp: float) -> float:
    """A uniform disc of radius R has a second moment (x and y together) of R^2 / 2 about its centre."""
    return 2.0 * np.sqrt(2.0 * (var_blur - var_sharp))


def test_depth_of_field_blur_matches_the_thin_lens_circle_of_confusion(tmp_path):
    z = 0.25
    cases = {
        "near_f14": dict(
            focal_length_mm=25.0, f_number=[1.4, 1.4], focus="range", focus_distance_m=[1.0, 1.0]
        ),
        "near_f28": dict(
            focal_length_mm=25.0, f_number=[2.8, 2.8], focus="range", focus_distance_m=[1.0, 1.0]
        ),
        "far_f2": dict(
            focal_length_mm=25.0, f_number=[2.0, 2.0], focus="range", focus_distance_m=[0.15, 0.15]
        ),
    }
    views = {"sharp": {}} | {k: _optics(0, lens=v) for k, v in cases.items()}
    res = _probe(tmp_path, "point", z, views)
    want = {
        k: thin_lens_coc_px(25.0, v["f_number"], z, v["focus_m"]) for k, v in views.items() if k != "sharp"
    }
    got = {k: _disc_diameter(res[k]["var"], res["sharp"]["var"]) for k in want}
    for k in want:
        assert got[k] == pytest.approx(want[k], rel=0.1), (k, got, want)
    assert want["near_f14"] > 10  # blurs of many pixels: the measurement is not lost in the point's own size
    # negative control: each f-number's disc is far from the other's prediction
    assert not got["near_f28"] == pytest.approx(want["near_f14"], rel=0.3)
    assert not got["near_f14"] == pytest.approx(want["near_f28"], rel=0.3)


def test_motion_blur_length_matches_speed_times_exposure_over_distance(tmp_path):
    z = 0.25
    views = {
        "sharp": {},
        "slow": _optics(1, motion={"speed_m_s": [0.5, 0.5], "exposure_s": [0.01, 0.01]}),
        "fast": _optics(2, motion={"speed_m_s": [0.9, 0.9], "exposure_s": [0.01, 0.01]}),
    }
    res = _probe(tmp_path, "point", z, views)
    want = {k: FX * views[k]["speed_m_s"] * views[k]["exposure_s"] / z for k in ("slow", "fast")}
    # a uniform streak of length L has a second moment of L^2 / 12 along it
    got = {k: np.sqrt(12.0 * (res[k]["var"] - res["sharp"]["var"])) for k in want}
    for k in want:
        assert got[k] == pytest.approx(want[k], rel=0.2), (k, got, want)
    assert not got["fast"] == pytest.approx(want["slow"], rel=0.2)  # negative control


def test_rolling_shutter_leans_an_upright_bar_by_the_readout_time(tmp_path):
    z, readout = 0.25, 0.02
    motion = {"speed_m_s": [0.5, 0.5], "exposure_s": [0.001, 0.001]}
    views = {
        "rolling": _optics(8, motion=motion | {"rolling_shutter_s": readout}),  # seed 8: moving sideways
        "global": _optics(8, motion=motion),
    }
    res = _probe(tmp_path, "bar", z, views)
    rows = np.arange(H) + 0.5
    o = views["rolling"]
    vx = (o["shutter_c2w"][2][0][3] - o["shutter_c2w"][0][0][3]) / (
        o["exposure_s"] + readout
    )  # camera x, m/s
    assert abs(vx) > 0.1
    # the image moves against the camera; the bottom row is read ``readout`` after the top one
    want = -FX * vx * readout / z / H
    slope = {k: np.polyfit(rows, res[k]["rows"], 1)[0] for k in views}
    assert slope["rolling"] == pytest.approx(want, rel=0.15), (slope, want)
    assert abs(slope["global"]) < 0.1 * abs(want)  # negative control: a global shutter does not lean it
    mid = np.polyval(np.polyfit(rows, res["rolling"]["rows"], 1), H / 2)
    assert mid == pytest.approx(W / 2, abs=0.3)  # the middle row is the mid-exposure (the labels') view


EFFECTS = [
    "camera.lens={focal_length_mm: 8.0, f_number: [1.4, 2.0]}",
    "camera.motion={speed_m_s: [0.3, 0.6], exposure_s: [0.01, 0.02], rolling_shutter_s: 0.01}",
    "camera.noise={gain: [2, 4]}",
    "camera.exposure={}",
]


def _generate(out, *sets):
    # in a subprocess: a fresh bpy each run (several in-process generations in one pytest worker crashed bpy)
    return generate(TINY, out, *[x for s in sets for x in ("--set", s)]) / "train_pbr" / "000000"


def test_every_effect_on_keeps_the_ideal_cameras_labels_and_passes_validate(tiny_ds, tmp_path):
    from bop.validate.report import validate_dataset

    ideal = tiny_ds / "train_pbr" / "000000"
    fx = _generate(tmp_path / "fx", *EFFECTS)
    for name in ("scene_gt.json", "scene_camera.json", "scene_gt_info.json"):
        assert (fx / name).read_bytes() == (ideal / name).read_bytes(), name
    for im in (0, 1):
        assert (fx / "mask" / f"{im:06d}_000000.png").read_bytes() == (
            ideal / "mask" / f"{im:06d}_000000.png"
        ).read_bytes()
        a = iio.imread(fx / "rgb" / f"{im:06d}.png").astype(float)
        b = iio.imread(ideal / "rgb" / f"{im:06d}.png").astype(float)
        assert np.abs(a - b).mean() > 2  # the effects changed the pixels
    spec = json.loads((fx / "scene_spec.json").read_text())
    o = spec["views"][0]["optics"]
    assert 1.4 <= o["f_number"] <= 2.0 and o["rolling_shutter_s"] == 0.01 and 2 <= o["gain"] <= 4
    assert "optics" not in json.loads((ideal / "scene_spec.json").read_text())["views"][0]
    assert validate_dataset(tmp_path / "fx", log=lambda *_: None)


def test_an_approach_sequence_is_a_plain_bop_scene_moving_in_on_its_target(tmp_path):
    from bop.validate.report import validate_dataset

    sd = _generate(
        tmp_path / "ap",
        "dataset.views_per_scene=4",
        "camera.trajectory=approach",
        "camera.approach={fps: 15, end_distance_m: [0.1, 0.12]}",
        "camera.min_distance_m=0.05",
    )
    spec = json.loads((sd / "scene_spec.json").read_text())
    k = spec["approach"]["target_gt_idx"]
    gt = json.loads((sd / "scene_gt.json").read_text())
    dist = [np.linalg.norm(gt[str(i)][k]["cam_t_m2c"]) for i in range(4)]
    assert all(b < a for a, b in zip(dist, dist[1:], strict=False)), dist  # closing in on the berry
    assert 100 <= dist[-1] <= 125  # mm: the approach's end distance (the berry's centre vs its model origin)
    speeds = [v["optics"]["speed_m_s"] for v in spec["views"]]
    assert speeds[0] < 0.05 and speeds[1] > 0.1  # from rest, the motion blur is the trajectory's own
    assert len({v["optics"]["exposure_s"] for v in spec["views"]}) == 1  # one exposure through the sequence
    assert validate_dataset(tmp_path / "ap", log=lambda *_: None)
