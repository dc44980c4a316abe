"""COCO export, overlays and stats on an independently built BOP dataset."""

import json

import imageio.v3 as iio
import numpy as np
import pycocotools.mask as cmask
import pytest
from bop_fixture import make_dataset

from bop.coco import export_coco
from bop.visualize import visualize_dataset
from generator.stats import dataset_stats


@pytest.fixture(scope="module")
def ds(tmp_path_factory):
    return make_dataset(tmp_path_factory.mktemp("bop") / "ds")


def test_coco_masks_and_boxes_round_trip(ds, tmp_path):
    n = export_coco(ds, tmp_path / "coco.json")
    coco = json.loads((tmp_path / "coco.json").read_text())
    assert n == len(coco["annotations"]) == 4
    assert {c["id"] for c in coco["categories"]} == {1, 2}
    info = json.loads((ds / "train_pbr/000000/scene_gt_info.json").read_text())
    for a in coco["annotations"]:
        img = next(i for i in coco["images"] if i["id"] == a["image_id"])
        assert (ds / img["file_name"]).is_file()
        m = cmask.decode(a["segmentation"]).astype(bool)
        want = iio.imread(ds / f"train_pbr/000000/mask_visib/{img['im_id']:06d}_{a['bop_gt_idx']:06d}.png") > 0
        assert np.array_equal(m, want)
        assert a["area"] == want.sum()
        ys, xs = np.nonzero(want)
        assert a["bbox"] == [xs.min(), ys.min(), xs.max() - xs.min() + 1, ys.max() - ys.min() + 1]
        assert a["bbox"] == info[str(img["im_id"])][a["bop_gt_idx"]]["bbox_visib"]


def test_overlays_and_contact_sheet(ds, tmp_path):
    n = visualize_dataset(ds, tmp_path, max_images=2)
    assert n == 2
    ov = iio.imread(tmp_path / "000000_000000.png")
    rgb = iio.imread(ds / "train_pbr/000000/rgb/000000.png")
    assert ov.shape == rgb.shape
    assert (np.abs(ov.astype(int) - rgb).sum(2) > 30).mean() > 0.05  # contours, boxes, axes drawn
    assert iio.imread(tmp_path / "contact_sheet.png").shape[1] == 4 * 320


def test_stats_summary(ds, tmp_path):
    text = dataset_stats(ds, tmp_path)
    assert "images: 2, instances: 4" in text
    s = json.loads((tmp_path / "stats.json").read_text())
    assert s["per_image"] == [2, 2]
    assert np.allclose(sorted(s["distance_mm"])[0], np.linalg.norm([12.0, 6.0, 392.0]))
    assert (tmp_path / "stats.png").stat().st_size > 10_000
