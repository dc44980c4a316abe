"""camera.depth_noise: stereo on a flat target in Cycles: the IR pair of a preset rendered square to a plane at a
known distance and matched with OpenCV's SGBM gives that distance; a passive device sees nothing on an
untextured plane, the D435's dot projector makes the same plane measurable."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest
from cli_runner import checkout_env

pytest.importorskip("cv2")
pytestmark = pytest.mark.slow  # renders with Cycles

W, H = 160, 120

SCRIPT = r"""
import json, sys
import bpy, numpy as np
from mathutils import Matrix
from generator.blender.render import configure_cycles, set_camera_intrinsics, set_multilayer_exr
from generator.blender.scene_stages import read_render
from generator.blender.stereo_ir import build_rig, render_pair
from generator.spec.sensors import PRESETS
from generator.spec.stereo_depth import stereo_depth

W, H, out = int(sys.argv[1]), int(sys.argv[2]), {}
for case in json.loads(sys.argv[3]):
    bpy.ops.wm.read_homefile(use_empty=True)
    scene = bpy.context.scene
    configure_cycles(scene, W, H, samples=4, seed=1, denoise=False)
    set_multilayer_exr(scene)
    scene.view_layers[0].use_pass_z = True  # read_render checks the passes the generator writes
    dev = PRESETS[case["preset"]]
    bpy.ops.mesh.primitive_plane_add(size=8.0, location=(0, 0, 0))
    mat = bpy.data.materials.new("m")
    nt = mat.node_tree
    bsdf = nt.nodes["Principled BSDF"]
    bsdf.inputs["Roughness"].default_value = 1.0
    if case["textured"]:  # fine noise: texture at every matching window
        tex = nt.nodes.new("ShaderNodeTexNoise")
        tex.inputs["Scale"].default_value = 400.0
        tex.inputs["Detail"].default_value = 4.0
        nt.links.new(tex.outputs["Fac"], bsdf.inputs["Base Color"])
    else:
        bsdf.inputs["Base Color"].default_value = (0.5, 0.5, 0.5, 1)
    bpy.context.object.data.materials.append(mat)
    sun = bpy.data.objects.new("sun", bpy.data.lights.new("sun", "SUN"))
    sun.data.energy = 2.0
    scene.collection.objects.link(sun)
    cam = bpy.data.objects.new("cam", bpy.data.cameras.new("cam"))
    scene.collection.objects.link(cam)
    scene.camera = cam
    fx, fy = dev.color.focal_px(W, H)
    K = np.array([[fx, 0, W / 2], [0, fy, H / 2], [0, 0, 1.0]])
    set_camera_intrinsics(cam, K, W, H)
    cam.matrix_world = Matrix.Translation((0, 0, case["z_m"]))  # looks down -Z at the plane
    rig = build_rig(dev, seed=3)
    left, right = render_pair(rig, cam, sys.argv[4], read_render, True)
    d = stereo_depth(left, right, K, dev, np.random.default_rng(5))
    z = case["z_m"] * 1000.0
    right_of_band = d[:, int(np.ceil(fx * dev.baseline_m / dev.min_z_m)) + 8 :]
    v = right_of_band > 0
    err = np.abs(right_of_band[v] - z)
    out[case["name"]] = {
        "fill": float(v.mean()),
        "median_err_mm": float(np.median(err)) if v.any() else None,
        "rms_mm": float(np.sqrt(np.mean((right_of_band[v] - z) ** 2))) if v.any() else None,
        "f_px": float(fx),
    }
print("RESULT " + json.dumps(out))
"""

CASES = [
    {"name": "d405_textured_near", "preset": "realsense_d405", "z_m": 0.15, "textured": True},
    {"name": "d405_textured_far", "preset": "realsense_d405", "z_m": 0.3, "textured": True},
    {"name": "d405_plain", "preset": "realsense_d405", "z_m": 0.3, "textured": False},
    {"name": "d435_plain", "preset": "realsense_d435", "z_m": 0.45, "textured": False},
]


@pytest.fixture(scope="module")
def measured(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("stereo")
    r = subprocess.run(
        [sys.executable, "-c", SCRIPT, str(W), str(H), json.dumps(CASES), str(tmp)],
        cwd=tmp,
        env=checkout_env(),
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert r.returncode == 0, r.stderr[-3000:]
    line = next(x for x in r.stdout.splitlines() if x.startswith("RESULT "))
    return json.loads(line[len("RESULT ") :])


def test_stereo_depth_of_a_textured_plane_is_its_distance(measured):
    for name in ("d405_textured_near", "d405_textured_far"):
        m = measured[name]
        assert m["fill"] > 0.8, m
        z = 150.0 if name.endswith("near") else 300.0
        # within half a pixel of disparity (SGBM's subpixel estimate locks towards whole pixels at this size)
        half_px_mm = z**2 * 0.5 / (m["f_px"] * 18.0)
        assert m["median_err_mm"] < half_px_mm, m
        assert half_px_mm < 0.1 * z  # control: the tolerance is well under the distance step of the cases
    # the error grows with distance (the stereo law's z^2)
    assert measured["d405_textured_far"]["rms_mm"] > 2 * measured["d405_textured_near"]["rms_mm"]


def test_passive_stereo_has_holes_on_a_plain_plane_where_the_projector_fills_it(measured):
    assert measured["d405_plain"]["fill"] < 0.3, measured["d405_plain"]  # nothing to match without texture
    d435 = measured["d435_plain"]
    assert d435["fill"] > 0.6, d435  # the same plain plane with the dot projector on
    assert d435["median_err_mm"] < 450.0**2 * 0.5 / (d435["f_px"] * 50.0), d435  # half a pixel of disparity
