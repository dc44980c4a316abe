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
import numpy as np
from generator.blender.flat_target import FlatTarget, render_flat_target
from generator.spec.sensors import PRESETS
from generator.spec.stereo_depth import stereo_depth

W, H, out = int(sys.argv[1]), int(sys.argv[2]), {}
for case in json.loads(sys.argv[3]):
    dev = PRESETS[case["preset"]]
    target = FlatTarget(W, H, case["z_m"], case["textured"])
    left, right, K = render_flat_target(target, dev, sys.argv[4])
    d = stereo_depth(left, right, K, dev, np.random.default_rng(5))
    fx, z = K[0, 0], case["z_m"] * 1000.0
    right_of_band = d[:, int(np.ceil(fx * dev.baseline_m / dev.min_z_m)) + 8 :]
    v = right_of_band > 0
    out[case["name"]] = {
        "fill": float(v.mean()),
        "median_err_mm": float(np.median(np.abs(right_of_band[v] - z))) if v.any() else None,
        "rms_mm": float(np.sqrt(np.mean((right_of_band[v] - z) ** 2))) if v.any() else None,
        "law_mm": float(z**2 * 0.1 / (fx * dev.baseline_m * 1000.0)),  # the law at this fx, subpixel 0.1
        "f_px": float(fx),
    }
print("RESULT " + json.dumps(out))
"""

CASES = [
    {"name": "d405_textured_near", "preset": "realsense_d405", "z_m": 0.15, "textured": True},
    {"name": "d405_textured_far", "preset": "realsense_d405", "z_m": 0.3, "textured": True},
    {"name": "d405_plain", "preset": "realsense_d405", "z_m": 0.3, "textured": False},
    {"name": "d435_plain", "preset": "realsense_d435", "z_m": 0.45, "textured": False},
    {"name": "d435_textured", "preset": "realsense_d435", "z_m": 0.45, "textured": True},
    {"name": "d435_near", "preset": "realsense_d435", "z_m": 0.2, "textured": True},  # min-Z 0.28 m
    {"name": "d405_near", "preset": "realsense_d405", "z_m": 0.05, "textured": True},  # min-Z 0.07 m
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
        # within half a pixel of disparity
        half_px_mm = z**2 * 0.5 / (m["f_px"] * 18.0)
        assert m["median_err_mm"] < half_px_mm, m
        assert half_px_mm < 0.1 * z  # control: the tolerance is well under the distance step of the cases
    # the error grows with distance and is the stereo law's at 0.3 m (subpixel 0.1 px: 2.95 mm measured against
    # 3.2 mm; SGBM's own pixel-locked estimate, without the NCC refinement, gave 10.4 mm)
    far, near = measured["d405_textured_far"], measured["d405_textured_near"]
    assert far["rms_mm"] > near["rms_mm"]
    assert 0.5 < far["rms_mm"] / far["law_mm"] < 2.0, far


def test_passive_stereo_has_holes_on_a_plain_plane_where_the_projector_fills_it(measured):
    assert measured["d405_plain"]["fill"] < 0.3, measured["d405_plain"]  # nothing to match without texture
    d435 = measured["d435_plain"]
    assert d435["fill"] > 0.6, d435  # the same plain plane with the dot projector on
    assert d435["median_err_mm"] < 450.0**2 * 0.5 / (d435["f_px"] * 50.0), d435  # half a pixel of disparity


def test_nothing_nearer_than_the_minimum_range(measured):
    for name in ("d435_near", "d405_near"):
        assert measured[name]["fill"] == 0.0, measured[name]
    assert measured["d435_textured"]["fill"] > 0.85  # control: the same target inside the range is filled
