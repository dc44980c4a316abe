"""output.depth_exr / output.normals / output.instance_id: shapes, units, agreement with the BOP files."""

import json

import imageio.v3 as iio
import numpy as np
import pytest
from cli_runner import ROOT, generate

pytestmark = pytest.mark.slow  # renders, installs or signals real processes: `make test` only


TINY = ROOT / "tests" / "data" / "tiny.yaml"


def gen(out, *extra):
    return generate(TINY, out, *extra) / "train_pbr" / "000000"


@pytest.fixture(scope="module")
def sd(tmp_path_factory):
    return gen(
        tmp_path_factory.mktemp("extra") / "ds",
        "--set",
        "output.depth_exr=true",
        "--set",
        "output.normals=true",
        "--set",
        "output.instance_id=true",
    )


def test_off_by_default(tmp_path):
    d = gen(tmp_path / "plain", "--views", "1")
    assert not any((d / s).exists() for s in ("depth_exr", "normals", "instance_id"))


def test_depth_exr_is_bop_depth_unquantised_mm(sd):
    from oracles import read_exr

    cams = json.loads((sd / "scene_camera.json").read_text())
    for im, cam in cams.items():
        z = read_exr(sd / "depth_exr" / f"{int(im):06d}.exr")["Z"]
        png = iio.imread(sd / "depth" / f"{int(im):06d}.png").astype(np.float64) * cam["depth_scale"]
        assert z.dtype == np.float32 and z.shape == png.shape == (72, 96)
        hit = png > 0
        assert hit.mean() > 0.9 and np.array_equal(hit, z > 0)
        err = np.abs(z[hit] - png[hit])
        assert err.max() <= cam["depth_scale"] / 2 + 1e-3  # within the PNG's quantisation
        assert 100 < np.median(z[hit]) < 400  # millimetres at the tiny config's 0.14-0.2 m camera radius


def test_normals_are_camera_space_unit_vectors(sd):
    from oracles import read_exr

    cams = json.loads((sd / "scene_camera.json").read_text())
    for im, cam in cams.items():
        n = read_exr(sd / "normals" / f"{int(im):06d}.exr")
        n = np.stack([n["X"], n["Y"], n["Z"]], -1).astype(np.float64)
        ids = iio.imread(sd / "instance_id" / f"{int(im):06d}.png")
        assert n.shape == (72, 96, 3)
        hit = np.linalg.norm(n, axis=-1) > 0.5
        np.testing.assert_allclose(np.linalg.norm(n[hit], axis=-1), 1.0, atol=1e-3)
        # visible surfaces face the camera: normal against the ray through the pixel
        K = np.array(cam["cam_K"]).reshape(3, 3)
        u, v = np.meshgrid(np.arange(96) + 0.5, np.arange(72) + 0.5)
        rays = np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones_like(u)], -1)
        facing = np.einsum("hwc,hwc->hw", n, rays)[hit]
        assert (facing < 0.05).mean() > 0.95
        # the floor (id 0, up = world +Z) has the normal R_w2c @ +Z
        R = np.array(cam["cam_R_w2c"]).reshape(3, 3)
        floor = hit & (ids == 0)
        if floor.sum() > 50:
            np.testing.assert_allclose(np.median(n[floor], axis=0), R[:, 2], atol=0.05)


def test_instance_id_map_matches_gt_indices(sd):
    gt = json.loads((sd / "scene_gt.json").read_text())
    for im, objs in gt.items():
        ids = iio.imread(sd / "instance_id" / f"{int(im):06d}.png")
        assert ids.dtype == np.uint16 and ids.shape == (72, 96)
        vals = set(np.unique(ids).tolist())
        assert vals <= {0} | set(range(1, len(objs) + 1)) | set(range(1000, 1100))
        for gi in range(len(objs)):
            mv = iio.imread(sd / "mask_visib" / f"{int(im):06d}_{gi:06d}.png") > 0
            mine = ids == gi + 1
            if mv.sum() < 20:
                continue
            iou = (mine & mv).sum() / (mine | mv).sum()
            assert iou > 0.8, (im, gi, iou)


def test_seen_fract_is_the_own_share_of_the_silhouette_in_the_index_pass(sd):
    """scene_gt_strawberry.json's seen_fract against the written files: the pixels of mask/ where instance_id/
    holds the instance's own id, over px_count_all (visib_fract's denominator: a berry cut by the image border
    is partly unseen). On a table top nothing lies within delta on a berry, so it follows BOP's visib_fract up
    to the index pass's jittered edge pixels."""
    extra = json.loads((sd / "scene_gt_strawberry.json").read_text())
    info = json.loads((sd / "scene_gt_info.json").read_text())
    n = 0
    for im, es in extra.items():
        ids = iio.imread(sd / "instance_id" / f"{int(im):06d}.png").astype(np.int64)
        for gi, e in enumerate(es):
            m = iio.imread(sd / "mask" / f"{int(im):06d}_{gi:06d}.png") > 0
            n_all = info[im][gi]["px_count_all"]
            want = round(int((m & (ids == gi + 1)).sum()) / n_all, 4) if n_all else 0.0
            assert e["seen_fract"] == pytest.approx(want, abs=1e-4), (im, gi)
            if m.sum() >= 100:  # edge pixels weigh less on larger silhouettes
                assert abs(e["seen_fract"] - info[im][gi]["visib_fract"]) < 0.15, (im, gi)
                n += 1
    assert n > 0


def test_validator_accepts_the_extra_folders(sd):
    from bop.validate.report import validate_dataset

    assert validate_dataset(sd.parent.parent, log=lambda *_: None)
