"""Part labels (``output.parts``: part_label/ and part_label.json), checked against independent computations: the
written mask_seen/ and instance_id/, the berry models' stem stubs rasterised here with cam_K and the pose, and the
cut points' keypoint pixels of scene_gt_strawberry.json."""

import json
from pathlib import Path

import imageio.v3 as iio
import numpy as np
import pytest

from bop.raster import render_depth

pytestmark = pytest.mark.slow  # renders (the session's labels datasets)

DATA = Path(__file__).parent / "data"
LEGEND = [
    "background",
    "fruit_body",
    "calyx",
    "pedicel",
    "leaf",
    "petiole",
    "flower",
    "support",
    "ground",
    "distractor",
]
CONFIGS = {"labels_table_ds": DATA / "labels_table.yaml", "labels_field_ds": DATA / "labels_field.yaml"}


def _ids(ds: Path) -> dict[str, int]:
    """{class name: id} of the dataset's legend."""
    return {n: int(i) for i, n in json.loads((ds / "part_label.json").read_text()).items()}


def _views(ds: Path):
    """(scene dir, im, scene_gt entries, part map, instance map) of every view."""
    for sd in sorted(p for p in (ds / "train_pbr").iterdir() if p.is_dir()):
        gt = json.loads((sd / "scene_gt.json").read_text())
        for im, gts in gt.items():
            parts = iio.imread(sd / "part_label" / f"{int(im):06d}.png")
            ids = iio.imread(sd / "instance_id" / f"{int(im):06d}.png").astype(np.int64)
            yield sd, im, gts, parts, ids


def test_part_label_maps_and_legend_are_written(labels_table_ds, labels_field_ds):
    """part_label.json names the ten classes (0 the background); every view has a uint8 map of the image's size
    holding only those ids, and the field's maps hold the plant's classes, the table top's the table."""
    for ds, must in (
        (labels_table_ds, {"fruit_body", "calyx", "support"}),
        (labels_field_ds, set(LEGEND[1:9])),
    ):
        legend = json.loads((ds / "part_label.json").read_text())
        assert legend == {str(i): n for i, n in enumerate(LEGEND)}
        seen = set()
        for sd, im, _, parts, _ in _views(ds):
            rgb = iio.imread(sd / "rgb" / f"{int(im):06d}.png")
            assert parts.dtype == np.uint8 and parts.shape == rgb.shape[:2]
            assert parts.max() < len(LEGEND)
            seen |= {LEGEND[i] for i in np.unique(parts)}
        assert must <= seen, (ds, must - seen)


def _stem_stub_px(model, R, t, K, shape) -> np.ndarray:
    """The pixels where the model's stem stub (its last ``stem_faces`` faces) is the model's nearest surface,
    rasterised at the pose (bop/raster.py, bop_toolkit's pixel convention)."""
    H, W = shape
    if not model.stem_faces:
        return np.zeros(shape, bool)
    full = render_depth(model.vertices, model.faces, R, t, K, W, H)
    stem = render_depth(model.vertices, model.faces[-model.stem_faces :], R, t, K, W, H)
    ok = np.isfinite(stem) & (stem > 0)
    return ok & (stem <= full + 1e-3)


def _body_calyx_ious(ds: Path, cfg: Path, tamper=None) -> list[float]:
    """Per berry over 400 px of mask_seen: the IoU of its fruit-body and calyx pixels (its own id in the
    instance map) with its mask_seen less its stem stub's own pixels (the stub is the pedicel class)."""
    from generator.spec.config import load_config
    from generator.spec.models import ModelCache

    cache = ModelCache(load_config(cfg))
    c = _ids(ds)
    ious = []
    for sd, im, gts, parts, ids in _views(ds):
        if tamper:
            parts = tamper(parts, c)
        K = np.asarray(json.loads((sd / "scene_camera.json").read_text())[im]["cam_K"]).reshape(3, 3)
        for gi, g in enumerate(gts):
            seen = iio.imread(sd / "mask_seen" / f"{int(im):06d}_{gi:06d}.png") > 0
            if seen.sum() <= 400:
                continue
            R, t = np.asarray(g["cam_R_m2c"]).reshape(3, 3), np.asarray(g["cam_t_m2c"])
            want = seen & ~_stem_stub_px(cache.full(g["obj_id"]), R, t, K, seen.shape)
            got = (ids == gi + 1) & np.isin(parts, [c["fruit_body"], c["calyx"]])
            ious.append(float((got & want).sum() / (got | want).sum()))
    return ious


@pytest.mark.parametrize("which", ["labels_table_ds", "labels_field_ds"])
def test_a_berrys_fruit_body_and_calyx_pixels_are_its_seen_mask(which, request):
    """For every berry over 400 px: fruit body and calyx under its instance id agree with its mask_seen (less the
    stem stub's rasterised pixels) at IoU >= 0.98."""
    ious = _body_calyx_ious(request.getfixturevalue(which), CONFIGS[which])
    assert len(ious) >= 3
    assert min(ious) >= 0.98, sorted(ious)[:5]


def test_body_calyx_oracle_fails_on_a_calyx_labelled_leaf(labels_table_ds):
    """Negative control: sepals written as leaf (or the stem stub counted as body) are caught."""

    def calyx_as_leaf(parts, c):
        return np.where(parts == c["calyx"], c["leaf"], parts)

    def stub_as_body(parts, c):
        return np.where(parts == c["pedicel"], c["fruit_body"], parts)

    for tamper in (calyx_as_leaf, stub_as_body):
        ious = _body_calyx_ious(labels_table_ds, CONFIGS["labels_table_ds"], tamper)
        assert min(ious) < 0.98, tamper.__name__


def _cut_point_classes(ds: Path, tamper=None) -> list[int]:
    """The part class at the keypoint pixel of every seen (visibility 2) cut point."""
    names = json.loads((ds / "models" / "models_keypoints.json").read_text())["names"]
    j = names.index("cut_point")
    c = _ids(ds)
    out = []
    for sd, im, _, parts, _ in _views(ds):
        if tamper:
            parts = tamper(parts, c)
        extra = json.loads((sd / "scene_gt_strawberry.json").read_text())[im]
        for e in extra:
            u, v, vis = e["keypoints"][j]
            if vis == 2:
                out.append(int(parts[int(np.floor(v)), int(np.floor(u))]))
    return out


def test_the_pedicel_class_covers_every_seen_cut_point(labels_field_ds):
    """On field views the pixel of each seen cut point (scene_gt_strawberry.json keypoints) is pedicel."""
    cls = _cut_point_classes(labels_field_ds)
    assert len(cls) >= 3
    assert set(cls) == {_ids(labels_field_ds)["pedicel"]}, cls


def test_cut_point_oracle_fails_on_pedicels_labelled_petiole(labels_field_ds):
    """Negative control: pedicels written as petiole are caught."""

    def as_petiole(parts, c):
        return np.where(parts == c["pedicel"], c["petiole"], parts)

    cls = _cut_point_classes(labels_field_ds, as_petiole)
    assert _ids(labels_field_ds)["pedicel"] not in cls


# object index ranges of the instance map (generator/blender/field_build.py, scene_build.py) -> the classes an
# object of the range has: the table top's floor and the room are 0, like nothing at all
ALLOWED = [
    ((0, 1), {"background", "support"}),
    ((1, 1000), {"fruit_body", "calyx", "pedicel"}),
    ((1000, 2000), {"distractor"}),
    ((2000, 3000), {"leaf", "petiole", "pedicel"}),
    ((3000, 4000), {"pedicel"}),
    ((4000, 4001), {"support", "ground"}),
    ((5000, 6000), {"flower"}),
    ((6000, 7000), {"fruit_body", "calyx", "pedicel"}),
]


def _inconsistent_px(ds: Path, tamper=None) -> int:
    """Pixels whose part class is not one the object of their instance-map id can have."""
    c = _ids(ds)
    bad = 0
    for *_, parts, ids in _views(ds):
        if tamper:
            parts = tamper(parts)
        ok = np.zeros(parts.shape, bool)
        for (lo, hi), names in ALLOWED:
            ok |= (ids >= lo) & (ids < hi) & np.isin(parts, [c[n] for n in names])
        bad += int((~ok).sum())
    return bad


@pytest.mark.parametrize("which", ["labels_table_ds", "labels_field_ds"])
def test_every_pixels_class_belongs_to_the_object_the_instance_map_shows(which, request):
    """One class per pixel from the same camera sample as the instance map: no pixel of a berry's id is leaf,
    none of a leaf's is fruit; the same maps shifted by one pixel (the negative control) disagree."""
    ds = request.getfixturevalue(which)
    assert _inconsistent_px(ds) == 0
    assert _inconsistent_px(ds, lambda p: np.roll(p, 1, axis=1)) > 0
