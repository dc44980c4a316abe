"""The output follows bop_toolkit's conventions: pixel convention, boxes, gt_info, model frame, test
targets, refusing old data.

The independent oracles here are trimesh ray casting through pixel centres at (x + 0.5, y + 0.5) and
Cycles' own object-index pass; the hand-computed cases follow bop_toolkit's definitions
(misc.calc_2d_bbox, calc_gt_info.py, enumerate_test_targets.py).
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys

import imageio.v3 as iio
import numpy as np
import pytest
import trimesh
from bop_fixture import cast
from cli_runner import ROOT

from bop.annotate import annotate_instance
from bop.io import calc_2d_bbox
from bop.raster import render_depth
from bop.targets import enumerate_test_targets

FIXTURE = ROOT / "tests" / "fixtures" / "blenderproc_primitives"

# 160x120 with the field of view of 640x480 at fx = 600: a berry covers a few hundred pixels, so a quarter-pixel
# shift moves its IoU with the oracle well below the bound (the negative control below shows it), at 1/16 of the
# cost of the rays and rasters at full size.
W, H = 160, 120
CONFIG_EXACT = """
seed: 11
dataset: {scenes: 1, views_per_scene: 2, rgb_format: png, split: test}
camera: {width: 160, height: 120, fx: 150.0, fy: 150.0, radius_m: [0.22, 0.3], elevation_deg: [50, 80],
         min_distance_m: 0.1, min_visible_strawberries: 2, min_visib_fract: 0.3}
strawberries: {count: [4, 5], variants: 3, drop_height_m: [0.03, 0.08], drop_spread_m: 0.06}
distractors: {count: [1, 2]}
physics: {max_seconds: 2.5}
render: {samples: 1, denoise: false, max_bounces: 1, adaptive_threshold: 0, filter_width: 0.01}
"""


def _cli(*args):
    return subprocess.run(
        [sys.executable, "-m", "generator", *args], cwd=ROOT, capture_output=True, text=True
    )


# ---------------------------------------------------------------------------------------------------------------
# hand-computed cases


def test_calc_2d_bbox_is_bop_toolkits():
    # bop_toolkit misc.calc_2d_bbox: [x_min, y_min, x_max - x_min, y_max - y_min]
    assert calc_2d_bbox(np.array([7]), np.array([3])) == [7, 3, 0, 0]
    assert calc_2d_bbox(np.array([2, 5, 3]), np.array([10, 4, 8])) == [2, 4, 3, 6]
    assert calc_2d_bbox(np.array([-4, 2]), np.array([1, 1])) == [-4, 1, 6, 0]  # unclipped
    assert calc_2d_bbox(np.array([], int), np.array([], int)) == [-1, -1, -1, -1]


def _square(x0, x1, y0, y1, z):
    """A square facing the camera at depth z spanning image u in [x0, x1], v in [y0, y1] with K below."""
    f = 100.0
    X = lambda u: (u - 50.0) * z / f  # noqa: E731
    Y = lambda v: (v - 40.0) * z / f  # noqa: E731
    v = np.array([[X(x0), Y(y0), 0], [X(x1), Y(y0), 0], [X(x1), Y(y1), 0], [X(x0), Y(y1), 0]])
    return v, np.array([[0, 1, 2], [0, 2, 3]])


K_SQ = np.array([[100.0, 0, 50.0], [0, 100.0, 40.0], [0, 0, 1]])


def test_pixels_are_covered_at_their_centres():
    # u in [10.2, 20.7]: pixel x is covered when x + 0.5 is inside, so x = 10 .. 20 (11 pixels); likewise
    # v in [5.6, 9.4]: y + 0.5 in range for y = 6 .. 8 (3 rows). Integer centres would give x = 11 .. 20
    # and y = 6 .. 9.
    v, f = _square(10.2, 20.7, 5.6, 9.4, 500.0)
    d = render_depth(v, f, np.eye(3), np.array([0, 0, 500.0]), K_SQ, 100, 80)
    ys, xs = np.nonzero(d > 0)
    assert (xs.min(), xs.max(), ys.min(), ys.max()) == (10, 20, 6, 8)
    assert (d > 0).sum() == 11 * 3
    assert np.allclose(d[d > 0], 500.0)


def test_gt_info_as_calc_gt_info_on_a_truncated_occluded_square():
    # the square spans u in [-5.3, 9.7] (pixels -5 .. 9 on the 3x canvas: 15 columns, 10 in the image) and
    # v in [20.0, 29.9] (rows 20 .. 29 since 29 + 0.5 <= 29.9: 10 rows): px_count_all = 150
    v, f = _square(-5.3, 9.7, 20.0, 29.9, 400.0)
    scene = np.full((80, 100), 400.0)
    scene[20:25, 0:10] = 300.0  # an occluder 100 mm in front over rows 20 .. 24 of the visible part
    scene[29, 5] = 0.0  # no depth: counts as visible (bop19 mode), not as valid
    a = annotate_instance(v, f, np.eye(3), np.array([0, 0, 400.0]), K_SQ, scene, delta=15.0)
    assert a.info["px_count_all"] == 150
    assert a.info["px_count_valid"] == 10 * 10 - 1
    assert a.info["px_count_visib"] == 10 * 5  # rows 25 .. 29, columns 0 .. 9
    assert a.info["visib_fract"] == pytest.approx(50 / 150)
    assert a.info["bbox_obj"] == [-5, 20, 14, 9]  # unclipped, w = x_max - x_min
    assert a.info["bbox_visib"] == [0, 25, 9, 4]
    hidden = annotate_instance(
        v, f, np.eye(3), np.array([0, 0, 400.0]), K_SQ, np.full((80, 100), 100.0), delta=15.0
    )
    assert hidden.info["px_count_visib"] == 0
    assert hidden.info["bbox_obj"] == hidden.info["bbox_visib"] == [-1, -1, -1, -1]


def test_test_targets_as_bop_toolkit_enumerates_them(tmp_path):
    sd = tmp_path / "test" / "000003"
    sd.mkdir(parents=True)
    gt = {"0": [{"obj_id": 2}, {"obj_id": 1}, {"obj_id": 2}], "1": [{"obj_id": 1}]}
    info = {
        "0": [{"visib_fract": 0.5}, {"visib_fract": 0.05}, {"visib_fract": 0.1}],
        "1": [{"visib_fract": 0.0}],
    }
    (sd / "scene_gt.json").write_text(json.dumps(gt))
    (sd / "scene_gt_info.json").write_text(json.dumps(info))
    bop19, bop24 = enumerate_test_targets(tmp_path, "test")
    assert bop19 == [{"scene_id": 3, "im_id": 0, "obj_id": 2, "inst_count": 2}]
    assert bop24 == [{"scene_id": 3, "im_id": 0}, {"scene_id": 3, "im_id": 1}]


# ---------------------------------------------------------------------------------------------------------------
# the BlenderProc fixture (masks by bop_toolkit) and the same with masks half a pixel off


def test_blenderproc_fixture_passes_validate(tmp_path):
    r = _cli("validate", str(FIXTURE), "--report", str(tmp_path / "r.json"))
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-2000:]
    rep = json.loads((tmp_path / "r.json").read_text())
    assert rep["checks"]["geometry.mask_iou"]["checked"] == 20
    assert rep["checks"]["geometry.pixel_convention"]["passed"]


def test_masks_half_a_pixel_off_are_named(tmp_path):
    """Re-make the fixture's masks with integer pixel centres: validate fails and says so by name."""
    from bop import io as bop_io

    ds = tmp_path / "fx"
    shutil.copytree(FIXTURE, ds)
    sd = ds / "train_pbr" / "000000"
    gt = json.loads((sd / "scene_gt.json").read_text())
    cams = json.loads((sd / "scene_camera.json").read_text())
    for k, gts in gt.items():
        K = np.array(cams[k]["cam_K"], float).reshape(3, 3)
        K[0, 2] += 0.5  # the integer-centre convention: pixel x sampled at u = x
        K[1, 2] += 0.5
        for gi, g in enumerate(gts):
            m = bop_io.load_ply(ds / "models" / f"obj_{g['obj_id']:06d}.ply")
            d = render_depth(
                np.asarray(m.vertices),
                np.asarray(m.faces),
                np.array(g["cam_R_m2c"]).reshape(3, 3),
                np.array(g["cam_t_m2c"]),
                K,
                640,
                480,
            )
            iio.imwrite(sd / "mask" / f"{int(k):06d}_{gi:06d}.png", np.where(d > 0, 255, 0).astype(np.uint8))
    r = _cli("validate", str(ds), "--min-iou", "0.97")
    assert r.returncode == 1
    line = next(x for x in r.stdout.splitlines() if "geometry.pixel_convention" in x)
    assert line.startswith("FAIL") and "half a pixel" in line and "integer pixel centres" in line


# ---------------------------------------------------------------------------------------------------------------
# a generated test split against independent oracles


@pytest.fixture(scope="module")
def ds_exact(tmp_path_factory):
    d = tmp_path_factory.mktemp("exact")
    cfg = d / "c.yaml"
    cfg.write_text(CONFIG_EXACT)
    out = d / "ds"
    r = _cli("generate", "--config", str(cfg), "--out", str(out), "--quiet", "--debug-instance-ids")
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    return out


def _scene(ds):
    sd = ds / "test" / "000000"
    return sd, {
        f: json.loads((sd / f).read_text())
        for f in ("scene_gt.json", "scene_gt_info.json", "scene_camera.json")
    }


def _oracle_ious(ds, offset=(0.0, 0.0)):
    """IoU of every instance's mask with trimesh rays through (x + 0.5, y + 0.5) (shifted by ``offset``)."""
    sd, a = _scene(ds)
    ious = []
    for im, gts in a["scene_gt.json"].items():
        K = np.array(a["scene_camera.json"][im]["cam_K"]).reshape(3, 3)
        assert K[0, 2] == W / 2 and K[1, 2] == H / 2  # the default principal point is the image centre
        for gi, g in enumerate(gts):
            mesh = trimesh.load(ds / "models" / f"obj_{g['obj_id']:06d}.ply", process=False)
            oracle = (
                cast(
                    mesh,
                    np.array(g["cam_R_m2c"]).reshape(3, 3),
                    np.array(g["cam_t_m2c"]),
                    W,
                    H,
                    K=K,
                    offset=offset,
                )
                > 0
            )
            mask = iio.imread(sd / "mask" / f"{int(im):06d}_{gi:06d}.png") > 0
            if oracle.sum() <= 120:
                continue
            ious.append(((im, gi), (oracle & mask).sum() / (oracle | mask).sum()))
    return ious


@pytest.mark.slow
def test_masks_equal_ray_casting_through_pixel_centres(ds_exact):
    ious = _oracle_ious(ds_exact)
    assert len(ious) >= 4
    assert all(iou >= 0.995 for _, iou in ious), ious


@pytest.mark.slow
def test_ray_casting_oracle_catches_a_quarter_pixel_shift(ds_exact):
    """Negative control: the same oracle sampling a quarter pixel off refuses the generator's masks."""
    ious = _oracle_ious(ds_exact, offset=(0.25, 0.25))
    assert len(ious) >= 4
    assert all(iou < 0.995 for _, iou in ious), ious
    assert np.mean([iou for _, iou in ious]) < 0.98


@pytest.mark.slow
def test_cycles_object_index_pass_lines_up_with_mask_visib(ds_exact):
    """RGB, depth and masks line up with K and the poses: Cycles sampling pixel centres agrees with mask_visib."""
    sd, a = _scene(ds_exact)
    checked = 0
    for im, gts in a["scene_gt.json"].items():
        ids = iio.imread(sd / "instance_id" / f"{int(im):06d}.png")
        for gi, _ in enumerate(gts):
            if a["scene_gt_info.json"][im][gi]["px_count_visib"] <= 120:
                continue
            vis = iio.imread(sd / "mask_visib" / f"{int(im):06d}_{gi:06d}.png") > 0
            rend = ids == gi + 1
            iou = (vis & rend).sum() / (vis | rend).sum()
            assert iou >= 0.98, (im, gi, iou)
            checked += 1
    assert checked >= 3


@pytest.mark.slow
def test_generated_models_are_in_bops_frame(ds_exact):
    info = json.loads((ds_exact / "models" / "models_info.json").read_text())
    for k, e in info.items():
        centre = [e["min_x"] + e["size_x"] / 2, e["min_y"] + e["size_y"] / 2, e["min_z"] + e["size_z"] / 2]
        assert np.abs(centre).max() < 0.01, (k, centre)
        v = trimesh.load(ds_exact / "models" / f"obj_{int(k):06d}.ply", process=False).vertices
        assert np.abs(0.5 * (v.min(0) + v.max(0))).max() < 0.01
        # +Z points to the stem: the widest part (the sepals spread round the calyx, the shoulders) lies in the
        # upper half, the tip in the lower one, and the thin stem is what reaches the top
        r = np.hypot(v[:, 0], v[:, 1])
        assert v[int(r.argmax()), 2] > 0.2 * v[:, 2].max(), (k, v[int(r.argmax()), 2])
        top = v[v[:, 2] > v[:, 2].max() - 2.0]
        assert np.ptp(top[:, 0]) < 8 and np.ptp(top[:, 1]) < 8


@pytest.mark.slow
def test_test_split_has_targets_and_passes_validate(ds_exact):
    t19 = json.loads((ds_exact / "test_targets_bop19.json").read_text())
    t24 = json.loads((ds_exact / "test_targets_bop24.json").read_text())
    _, a = _scene(ds_exact)
    assert {(t["scene_id"], t["im_id"]) for t in t24} == {(0, int(k)) for k in a["scene_gt.json"]}
    want = sum(1 for k, inf in a["scene_gt_info.json"].items() for e in inf if e["visib_fract"] >= 0.1)
    assert sum(t["inst_count"] for t in t19) == want
    r = _cli("validate", str(ds_exact), "--split", "test")
    assert r.returncode == 0, r.stdout[-3000:]


@pytest.mark.slow
def test_datasets_of_the_old_format_are_refused(ds_exact, tmp_path):
    old = tmp_path / "old"
    shutil.copytree(ds_exact, old)
    man_p = old / "strawberry_synth.json"
    man = json.loads(man_p.read_text())
    man["format_version"] = 1
    man_p.write_text(json.dumps(man))
    before = {p: p.read_bytes() for p in old.rglob("*") if p.is_file()}
    cfg = ds_exact.parent / "c.yaml"
    r = _cli("generate", "--config", str(cfg), "--out", str(old), "--quiet")
    assert r.returncode == 2 and "format version 1" in r.stderr and "half a pixel" in r.stderr, r.stderr
    assert "Traceback" not in r.stderr
    r = _cli("merge", str(tmp_path / "merged"), str(old))
    assert r.returncode == 2 and "format version 1" in r.stderr, r.stderr
    assert {p: p.read_bytes() for p in old.rglob("*") if p.is_file()} == before
    assert not (tmp_path / "merged").exists()
