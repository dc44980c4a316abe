"""World lighting: procedural sky with a matching sun lamp, HDR environments, sampling per scene by weight."""

import json
import subprocess
import sys
from pathlib import Path

import imageio.v3 as iio
import numpy as np
import pytest
from cli_runner import ROOT, generate

TINY = ROOT / "tests" / "data" / "tiny.yaml"


def write_hdr_fixture(path: Path, w=128, h=64):
    """An equirectangular EXR: blue sky over a brown ground with a bright sun blob (float, linear)."""
    import OpenEXR

    v = np.linspace(0, 1, h)[:, None] * np.ones((1, w))
    u = np.linspace(0, 1, w)[None, :] * np.ones((h, 1))
    img = np.where((v < 0.5)[..., None], np.array([0.4, 0.6, 1.2]), np.array([0.3, 0.22, 0.15]))
    img = img + (50.0 * np.exp(-((u - 0.3) ** 2 + (v - 0.25) ** 2) / 0.0004))[..., None]
    with OpenEXR.File(
        {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage},
        {"RGB": img.astype(np.float32)},
    ) as f:
        f.write(str(path))
    return path


def write_radiance_hdr(path: Path, w=64, h=32):
    """A Radiance .hdr (RGBE, flat scanlines) written by hand from its format: header, then 4 bytes a pixel."""
    rgb = np.ones((h, w, 3)) * np.array([0.5, 0.7, 1.5])
    m = rgb.max(-1)
    e = np.ceil(np.log2(m)).astype(int)
    mant = rgb / (2.0**e)[..., None] * 256
    px = np.concatenate([np.clip(mant, 0, 255).astype(np.uint8), (e + 128).astype(np.uint8)[..., None]], -1)
    path.write_bytes(f"#?RADIANCE\nFORMAT=32-bit_rle_rgbe\n\n-Y {h} +X {w}\n".encode() + px.tobytes())
    return path


def test_sampling_by_weight_and_errors():
    from common.errors import UserError
    from generator.overrides import apply_set_overrides
    from generator.spec.config import load_config
    from generator.spec.scenes import sample_scene

    cfg = load_config(TINY)
    assert all(sample_scene(cfg, s)["world"] == {"kind": "room"} for s in range(5))  # default: the room only
    sky = apply_set_overrides(cfg, {"world.weights": {"room": 1, "sky": 1}})
    kinds = [sample_scene(sky, s)["world"]["kind"] for s in range(60)]
    assert 15 < kinds.count("sky") < 45 and set(kinds) == {"room", "sky"}
    w = next(sample_scene(sky, s)["world"] for s in range(60) if kinds[s] == "sky")
    assert sky.world.sun_elevation_deg[0] <= w["sun_elevation_deg"] <= sky.world.sun_elevation_deg[1]
    # the other draws of a scene do not move when the world is sampled
    a, b = sample_scene(cfg, 3), sample_scene(sky, 3)
    assert a["strawberries"] == b["strawberries"] and a["camera_seed"] == b["camera_seed"]
    with pytest.raises(UserError, match="world.hdr_folder"):
        apply_set_overrides(cfg, {"world.weights": {"hdr": 1}})


def test_sun_lamp_points_where_the_sky_draws_its_sun(tmp_path):
    """Render the sky (with its sun disc) through a narrow camera along the lamp's +Z and the opposite way."""
    fixture = write_hdr_fixture(tmp_path / "env.exr")
    radiance = write_radiance_hdr(tmp_path / "env.hdr")
    code = f"""
import bpy, numpy as np, json
from mathutils import Vector
from generator.blender.render import CyclesSettings, configure_cycles, read_exr_passes, reset_scene, set_multilayer_exr
from generator.blender.world import build_world
scene = reset_scene()
configure_cycles(scene, 16, 16, 0, CyclesSettings(1, denoise=False))
scene.view_layers[0].use_pass_z = True
spec = {{"kind": "sky", "sky_type": "MULTIPLE_SCATTERING", "sun_elevation_deg": 30.0, "sun_rotation_deg": 70.0,
        "altitude_m": 100.0, "air_density": 1.0, "aerosol_density": 1.0, "ozone_density": 1.0,
        "sky_strength": 1.0, "sun_strength": 3.0, "sun_angle_deg": 1.0}}
sun = build_world(spec, scene, scene.collection)
sky = [n for n in scene.world.node_tree.nodes if n.bl_idname == "ShaderNodeTexSky"][0]
sky.sun_disc = True
sky.sun_size = np.deg2rad(3.0)
sun.hide_render = True
d = np.array(sun.rotation_quaternion.to_matrix().col[2])
cam = bpy.data.objects.new("cam", bpy.data.cameras.new("cam")); scene.collection.objects.link(cam)
scene.camera = cam; cam.data.lens = 600.0
set_multilayer_exr(scene)
out = {{}}
for name, v in (("towards", d), ("away", d * np.array([-1, -1, 1]))):
    cam.rotation_mode = "QUATERNION"
    cam.rotation_quaternion = Vector((-v).tolist()).to_track_quat("Z", "Y")
    scene.render.filepath = {str(tmp_path)!r} + f"/{{name}}.exr"
    bpy.ops.render.render(write_still=True)
    p = read_exr_passes(scene.render.filepath)
    out[name] = float(np.mean(p["ViewLayer.Combined.R"]))
img = bpy.data.images.load({str(fixture)!r})
out["hdr_size"] = list(img.size)
img2 = bpy.data.images.load({str(radiance)!r})
out["rgbe_size"] = list(img2.size)
px = np.array(img2.pixels[:]).reshape(-1, 4)
out["rgbe_px"] = px[0, :3].tolist()
print("RESULT", json.dumps(out))
"""
    r = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr[-3000:]
    res = json.loads(r.stdout.split("RESULT", 1)[1])
    assert res["towards"] > 20 * res["away"], res
    assert res["hdr_size"] == [128, 64]  # the generated EXR fixture loads in Blender
    assert res["rgbe_size"] == [64, 32]  # and so does the .hdr, with its float values
    np.testing.assert_allclose(res["rgbe_px"], [0.5, 0.7, 1.5], rtol=0.02)


def _gen(out, *sets):
    args = [x for s in sets for x in ("--set", s)]
    sd = generate(TINY, out, "--views", "1", *args) / "train_pbr" / "000000"
    return iio.imread(sd / "rgb" / "000000.png").astype(np.float64), sd


@pytest.mark.slow
def test_sky_and_hdr_worlds_render_and_differ_from_the_room(tmp_path):
    hdr_dir = tmp_path / "hdr"
    hdr_dir.mkdir()
    write_hdr_fixture(hdr_dir / "studio.exr")
    room, sd_room = _gen(tmp_path / "room")
    sky, sd_sky = _gen(tmp_path / "sky", "world.weights={sky: 1}")
    hdr, sd_hdr = _gen(tmp_path / "hdr_run", "world.weights={hdr: 1}", f"world.hdr_folder={hdr_dir}")
    for img in (room, sky, hdr):
        assert 15 < img.mean() < 240  # neither black nor blown out
    assert np.abs(sky - room).mean() > 5 and np.abs(hdr - room).mean() > 5 and np.abs(sky - hdr).mean() > 3
    spec = json.loads((sd_hdr / "scene_spec.json").read_text())
    assert spec["world"]["kind"] == "hdr" and spec["world"]["path"].endswith("studio.exr")
    assert json.loads((sd_sky / "scene_spec.json").read_text())["world"]["kind"] == "sky"
    # the world changes the light, not the geometry: same poses and cameras
    for f in ("scene_gt.json", "scene_camera.json"):
        assert (sd_room / f).read_bytes() == (sd_sky / f).read_bytes() == (sd_hdr / f).read_bytes()
