"""`strawberry-bop export webdataset`: shards that bop_toolkit's own decoder reads, equal to the scenewise files.

The decoding oracle is bop_toolkit itself (``bop_toolkit_lib.dataset.bop_webdataset.decode_sample`` over the
``webdataset`` package's reader, as the BOP Challenge 2023 training sets are read); the test skips where
bop_toolkit is not importable (it is not on PyPI: ``pip install --no-deps --target DIR`` a checkout of
thodan/bop_toolkit with pypng and scikit-image, and put DIR on PYTHONPATH). What it decodes is compared with
the split's scenewise files read here with plain json and imageio. The input is the BlenderProc dataset of
tests/fixtures (a foreign dataset: JPEG rgb, 8 views, 5 instances each); hostile copies of it must be refused
with nothing written.
"""

from __future__ import annotations

import functools
import hashlib
import json
import shutil
import tarfile
from pathlib import Path

import imageio.v3 as iio
import numpy as np
import pytest
from cli_runner import ROOT, run_main

FOREIGN = ROOT / "tests" / "fixtures" / "blenderproc_occlusion"
SCENE = FOREIGN / "train_pbr" / "000000"


def export(out: Path, *flags, dataset: Path = FOREIGN):
    return run_main("bop", ["export", "webdataset", dataset, "--out", out, *flags])


def decode_all(shards: Path, rgb_suffix: str = ".jpg") -> list[dict]:
    """Every sample of the shard set, decoded by bop_toolkit's decode_sample (everything it can decode)."""
    wds = pytest.importorskip("webdataset")
    bw = pytest.importorskip("bop_toolkit_lib.dataset.bop_webdataset")
    dec = functools.partial(
        bw.decode_sample,
        decode_camera=True, decode_rgb=True, decode_gray=False, decode_depth=True, decode_gt=True,
        decode_gt_info=True, decode_mask=True, decode_mask_visib=True, rgb_suffix=rgb_suffix,
    )  # fmt: skip
    urls = sorted(str(p) for p in shards.glob("shard-*.tar"))
    return list(wds.WebDataset(urls, shardshuffle=False, empty_check=False).map(dec))


def scenewise_mismatches(s: dict, scene: Path, im: int) -> list[str]:
    """What of a decoded sample differs from image ``im`` of the scene folder, read independently."""
    k = str(im)
    cam = json.loads((scene / "scene_camera.json").read_text())[k]
    gts = json.loads((scene / "scene_gt.json").read_text())[k]
    infos = json.loads((scene / "scene_gt_info.json").read_text())[k]
    bad = []
    if s["camera"] != cam:
        bad.append("camera")
    rgb = iio.imread(next((scene / "rgb").glob(f"{im:06d}.*")))
    if not np.array_equal(s["im_rgb"], rgb):
        bad.append("rgb")
    depth = iio.imread(scene / "depth" / f"{im:06d}.png").astype(np.float32) * cam["depth_scale"]
    if not np.array_equal(s["im_depth"], depth):
        bad.append("depth")
    if len(s["gt"]) != len(gts) or len(s["gt_info"]) != len(infos):
        return bad + ["instance count"]
    for gi, (g, want, info) in enumerate(zip(s["gt"], gts, infos, strict=True)):
        if g["obj_id"] != want["obj_id"]:
            bad.append(f"obj_id {gi}")
        if not np.array_equal(g["cam_R_m2c"], np.reshape(want["cam_R_m2c"], (3, 3))):
            bad.append(f"cam_R_m2c {gi}")
        if not np.array_equal(g["cam_t_m2c"], np.reshape(want["cam_t_m2c"], (3, 1))):
            bad.append(f"cam_t_m2c {gi}")
        if s["gt_info"][gi] != info:
            bad.append(f"gt_info {gi}")
        for kind in ("mask", "mask_visib"):
            png = iio.imread(scene / kind / f"{im:06d}_{gi:06d}.png") > 0
            if not np.array_equal(s[kind][gi], png):
                bad.append(f"{kind} {gi}")
    return bad


def test_bop_toolkit_decodes_every_sample_equal_to_the_scenewise_files(tmp_path):
    out = tmp_path / "wds"
    r = export(out, "--maxcount", "3")
    assert r.returncode == 0, r.stderr
    assert "wrote 8 images in 3 shard(s)" in r.stdout
    samples = decode_all(out)
    keys = [s["__key__"] for s in samples]
    assert sorted(keys) == [f"000000_{i:06d}" for i in range(8)], "every image once"
    assert keys != sorted(keys), "the keys are shuffled before sharding (bop_toolkit's --shuffle)"
    key_to_shard = json.loads((out / "key_to_shard.json").read_text())
    for s in samples:
        assert s["__url__"].endswith(f"shard-{key_to_shard[s['__key__']]:06d}.tar")
        assert scenewise_mismatches(s, SCENE, int(s["__key__"].split("_")[1])) == [], s["__key__"]
    # the random access route (load_image_data on the shard that key_to_shard names) reads the same masks
    bw = pytest.importorskip("bop_toolkit_lib.dataset.bop_webdataset")
    one = bw.load_image_data(
        out / f"shard-{key_to_shard['000000_000005']:06d}.tar", "000000_000005", load_gt=True
    )
    assert np.array_equal(
        one["mask_visib"], next(s for s in samples if s["__key__"] == "000000_000005")["mask_visib"]
    )
    # negative control: the oracle sees another image's files as different in every part
    assert {"camera", "rgb", "depth", "cam_t_m2c 0", "mask_visib 0"} <= set(
        scenewise_mismatches(samples[0], SCENE, (int(keys[0][-1]) + 1) % 8)
    )


@pytest.mark.slow
def test_this_projects_output_decodes_equal_to_its_scene_files(tiny_ds, tmp_path):
    """A render of the generator (PNG rgb, its extra files beside BOP's): the same equality as a foreign split."""
    ds = tiny_ds
    assert export(tmp_path / "wds", dataset=ds).returncode == 0
    samples = decode_all(tmp_path / "wds", rgb_suffix=".png")
    assert sorted(s["__key__"] for s in samples) == ["000000_000000", "000000_000001"]
    for s in samples:
        assert scenewise_mismatches(s, ds / "train_pbr/000000", int(s["__key__"][-6:])) == [], s["__key__"]


def test_seen_masks_travel_as_a_member_of_the_same_form(tmp_path):
    """A split with mask_seen/ (BOP's masks beside it): mask_seen.json holds them, RLE as bop_toolkit's masks."""
    d = tmp_path / "ds"
    shutil.copytree(FOREIGN, d)
    seen = d / "train_pbr/000000/mask_seen"
    shutil.copytree(d / "train_pbr/000000/mask", seen)
    hole = iio.imread(seen / "000004_000001.png")
    hole[: hole.shape[0] // 2] = 0  # differs from mask/: the member is read from mask_seen/
    iio.imwrite(seen / "000004_000001.png", hole)
    assert export(tmp_path / "wds", "--no-shuffle", dataset=d).returncode == 0
    with tarfile.open(tmp_path / "wds" / "shard-000000.tar") as t:
        raw = t.extractfile("000000_000004.mask_seen.json").read()
    rle = json.loads(raw)["1"]
    flat = np.repeat(np.arange(len(rle["counts"])) % 2, rle["counts"]).astype(bool)  # COCO RLE, column-major
    assert np.array_equal(flat.reshape(rle["size"], order="F"), hole > 0)
    assert not np.array_equal(hole > 0, iio.imread(d / "train_pbr/000000/mask/000004_000001.png") > 0)


def _tree(p: Path) -> dict:
    return {str(f.relative_to(p)): hashlib.sha256(f.read_bytes()).hexdigest() for f in sorted(p.rglob("*"))}


def test_the_shards_are_a_function_of_the_split_and_the_seed(tmp_path):
    for name, flags in (("a", ()), ("b", ()), ("c", ("--seed", "1")), ("sorted", ("--no-shuffle",))):
        assert export(tmp_path / name, *flags).returncode == 0
    assert _tree(tmp_path / "a") == _tree(tmp_path / "b"), "byte-identical for the same seed"
    assert _tree(tmp_path / "a") != _tree(tmp_path / "c")
    with tarfile.open(tmp_path / "sorted" / "shard-000000.tar") as t:
        names = t.getnames()
        assert {m.mtime for m in t.getmembers()} == {0} and {m.uname for m in t.getmembers()} == {""}
    keys = list(dict.fromkeys(n.split(".")[0] for n in names))
    assert keys == [f"000000_{i:06d}" for i in range(8)], "--no-shuffle keeps the sorted order"
    assert names[:7] == [
        f"000000_000000.{m}"
        for m in (
            "rgb.jpg",
            "depth.png",
            "camera.json",
            "gt.json",
            "gt_info.json",
            "mask.json",
            "mask_visib.json",
        )
    ]


# hostile copies of the foreign dataset: each is refused (exit 2, the file named, no traceback), nothing written


def _link_out(d: Path, tmp: Path) -> str:
    secret = tmp / "secret.png"
    shutil.copy(d / "train_pbr/000000/mask_visib/000000_000000.png", secret)
    p = d / "train_pbr/000000/mask_visib/000000_000000.png"
    p.unlink()
    p.symlink_to(secret)
    return "outside the dataset"


def _json(rel: str, fn):
    def edit(d: Path, tmp: Path) -> str:
        p = d / rel
        p.write_text(fn(json.loads(p.read_text())))
        return rel.split("/")[-1]

    return edit


def _bad_scene_name(d: Path, tmp: Path) -> str:
    (d / "train_pbr/000000").rename(d / "train_pbr/0000")
    return "named like a scene"


def _dir_named_with_separator(d: Path, tmp: Path) -> str:
    (d / "train_pbr/000000").rename(d / "train_pbr/00\n0000")
    return "no annotated images"


def _mask_missing(d: Path, tmp: Path) -> str:
    (d / "train_pbr/000000/mask/000003_000002.png").unlink()
    return "000003_000002.png: missing"


def _depth_resized(d: Path, tmp: Path) -> str:
    iio.imwrite(d / "train_pbr/000000/depth/000001.png", np.zeros((10, 10), np.uint16))
    return "000001.png: size 10x10"


HOSTILE = {
    "symlink_out": _link_out,
    "image_key_with_separator": _json(
        "train_pbr/000000/scene_gt.json",
        lambda g: json.dumps({"../1" if k == "1" else k: v for k, v in g.items()}),
    ),
    "duplicate_key": lambda d, t: (
        (d / "train_pbr/000000/scene_camera.json").write_text('{"0": {}, "0": {}}'),
        "appears more than once",
    )[1],
    "misnamed_scene": _bad_scene_name,
    "scene_name_with_newline": _dir_named_with_separator,
    "mask_missing": _mask_missing,
    "depth_of_another_size": _depth_resized,
}


@pytest.mark.parametrize("case", sorted(HOSTILE))
def test_a_hostile_dataset_is_refused_with_nothing_written(case, tmp_path):
    d = tmp_path / "ds"
    shutil.copytree(FOREIGN, d, symlinks=True)
    needle = HOSTILE[case](d, tmp_path)
    out = tmp_path / "out"
    r = export(out, dataset=d)
    assert r.returncode == 2, r.stdout + r.stderr
    assert needle in r.stderr and "Traceback" not in r.stderr, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1, "one line: a name from the dataset cannot start another"
    assert (
        not out.exists()
        and sorted(p.name for p in tmp_path.iterdir())
        == ["ds", "secret.png"][: 2 if case == "symlink_out" else 1]
    ), "nothing written, no partial folder left"


def test_huge_json_is_refused_before_it_is_read(tmp_path, monkeypatch):
    import bop.io

    monkeypatch.setattr(bop.io, "MAX_JSON_BYTES", 1000)  # the fixture's scene_gt.json is ~11 kB
    r = export(tmp_path / "out")
    assert r.returncode == 2 and "scene_gt.json" in r.stderr and "bytes, more than the 1000" in r.stderr
    assert not (tmp_path / "out").exists()


def test_out_must_be_new_or_empty_and_outside_the_dataset(tmp_path):
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "keep.txt").write_text("mine")
    r = export(tmp_path / "full")
    assert r.returncode == 2 and "not empty" in r.stderr
    assert [p.name for p in (tmp_path / "full").iterdir()] == ["keep.txt"]
    d = tmp_path / "ds"
    shutil.copytree(FOREIGN, d)
    r = export(d / "shards", dataset=d)
    assert r.returncode == 2 and "inside the dataset" in r.stderr and not (d / "shards").exists()
    (tmp_path / "empty").mkdir()
    assert export(tmp_path / "empty").returncode == 0 and (tmp_path / "empty" / "key_to_shard.json").is_file()
    r = export(tmp_path / "x", "--maxcount", "0")
    assert r.returncode == 2 and "--maxcount" in r.stderr


def test_strings_of_the_dataset_are_json_escaped_in_the_members(tmp_path):
    d = tmp_path / "ds"
    shutil.copytree(FOREIGN, d)
    p = d / "train_pbr/000000/scene_camera.json"
    cams = json.loads(p.read_text())
    cams["0"]["note"] = 'a"b\n\x1b[31m</x>'
    p.write_text(json.dumps(cams))
    assert export(tmp_path / "out", "--no-shuffle", dataset=d).returncode == 0
    with tarfile.open(tmp_path / "out" / "shard-000000.tar") as t:
        raw = t.extractfile("000000_000000.camera.json").read()
    assert b"\n" not in raw and b"\x1b" not in raw and json.loads(raw)["note"] == 'a"b\n\x1b[31m</x>'
