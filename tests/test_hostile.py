"""Hostile input and faults, table-driven, through the CLI as a user runs it (`python -m generator ...`).

Every case asserts the exit code, that the message names the offending file / key / flag, that no
traceback is printed and, where something could be lost, that the sha256 of every file already on disk is
unchanged. Most cases fail before Blender is imported; one tiny dataset is generated for the whole module.
The interrupt cases send SIGINT / SIGTERM while Cycles is rendering and check that a resumed run gives the
same annotation files as an uninterrupted one.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import imageio.v3 as iio
import numpy as np
import pytest
from cli_runner import ROOT, file_hashes, generate, generate_start, run_main

TINY = ROOT / "tests" / "data" / "tiny1.yaml"
INTERRUPT = ROOT / "tests" / "data" / "interrupt.yaml"
ANNOTATION_FILES = ("scene_gt.json", "scene_gt_info.json", "scene_camera.json", "scene_gt_strawberry.json")


def cli_process(*args, env=None, timeout=600):
    """The command in its own interpreter: renders, signals, resource limits and a few exit codes per family."""
    return subprocess.run(
        [sys.executable, "-m", "generator", *map(str, args)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        env=env,
        timeout=timeout,
        stdin=subprocess.DEVNULL,
    )


def cli(*args, env=None):
    """The command in this process (a refusal needs no interpreter of its own): same result object."""
    return run_main("generator", args, env=env)


def sha_tree(p: Path) -> dict:
    p = Path(p)
    if p.is_file():
        return {".": hashlib.sha256(p.read_bytes()).hexdigest()}
    if not p.exists():
        return {}
    return file_hashes(p) | {str(d.relative_to(p)) + "/": "dir" for d in p.rglob("*") if d.is_dir()}


def assert_refused(r, needles, rc=2):
    out = r.stdout + r.stderr
    assert r.returncode == rc, f"exit {r.returncode}, wanted {rc}:\n{out[-3000:]}"
    assert "Traceback" not in out, out[-3000:]
    for n in needles:
        assert str(n) in out, f"{n!r} not in the message:\n{out[-3000:]}"


@pytest.fixture(scope="module")
def ds(tmp_path_factory):
    """One tiny generated dataset (1 scene, 1 view); the folder first survives a run that failed on its input."""
    base = tmp_path_factory.mktemp("hostile")
    out = base / "ds"
    out.mkdir()
    bad = base / "bad_variants.json"
    bad.write_text("{not json")
    r = cli("generate", "--config", TINY, "--out", out, "--assets", bad, "--quiet")
    assert_refused(r, [str(bad)])
    assert list(out.iterdir()) == [], "a run that failed on its input must leave the folder as it found it"
    return generate(TINY, out)  # the same folder takes the good run


def copy_ds(ds: Path, tmp: Path) -> Path:
    d = tmp / "copy"
    shutil.copytree(ds, d)
    return d


SCENE = Path("train_pbr") / "000000"

# ------------------------------------------------------------------------------------------------------------
# 1. Bad configs: refused before anything is written (the --out folder is never created)


def _write_cc(tmp: Path, data: bytes) -> Path:
    d = tmp / "cc" / "Wood001"
    d.mkdir(parents=True)
    (d / "Wood001_1K-JPG_Color.jpg").write_bytes(data)
    return tmp / "cc"


def _bad_assets(tmp: Path, ds: Path) -> Path:
    v = json.loads((ds / "models" / "strawberry_variants.json").read_text())
    k = sorted(v)[0]
    v[k]["params"]["length_mm"] = 5000.0
    p = tmp / "variants.json"
    p.write_text(json.dumps(v))
    return p


def _mesh_folder(tmp: Path, name: str, data: bytes) -> Path:
    d = tmp / "meshes"
    d.mkdir()
    (d / name).write_bytes(data)
    return d


BAD_CONFIGS = [
    # id, config text (str or bytes; {X} is filled from the setup), setup, extra flags, needles
    ("nan_depth_scale", "dataset: {depth_scale: .nan}", None, [], ["dataset.depth_scale", "finite"]),
    ("inf_depth_scale", "dataset: {depth_scale: .inf}", None, [], ["dataset.depth_scale", "finite"]),
    ("nan_in_range", "camera: {radius_m: [0.2, .nan]}", None, [], ["camera.radius_m", "finite"]),
    ("nan_principal_point", "camera: {cx: .nan}", None, [], ["camera.cx", "finite"]),
    ("seed_2_32", "seed: 4294967296", None, [], ["seed", "4294967295"]),
    ("negative_seed", "seed: -1", None, [], ["seed", "greater than or equal to 0"]),
    ("negative_variant_seed", "strawberries: {variant_seed: -3}", None, [], ["strawberries.variant_seed"]),
    ("not_utf8", b"seed: 1\n# caf\xe9 \xff\n", None, [], ["not UTF-8", "cfg.yaml"]),
    (
        "section_not_mapping_with_flag",
        "render: 5",
        None,
        ["--samples", "3"],
        ["render", "mapping", "cfg.yaml"],
    ),
    ("section_not_mapping", "camera: [1, 2]", None, [], ["camera", "cfg.yaml"]),
    ("split_escapes", "dataset: {split: ../escape}", None, [], ["dataset.split"]),
    ("unknown_key", "render: {sampels: 4}", None, [], ["render.sampels", "unknown key"]),
    (
        "too_many_objects",
        "strawberries: {count: [200, 200]}",
        None,
        [],
        ["strawberries.count", "drop volume"],
    ),
    (
        "cc_texture_corrupt",
        "background: {cc_textures: '{X}'}",
        lambda t, d: _write_cc(t, b"\xff\xd8garbage" * 50),
        [],
        ["background.cc_textures", "Wood001_1K-JPG_Color.jpg", "not a readable image"],
    ),
    (
        "cc_texture_empty",
        "background: {cc_textures: '{X}'}",
        lambda t, d: _write_cc(t, b""),
        [],
        ["Wood001_1K-JPG_Color.jpg", "0-byte"],
    ),
    (
        "mesh_corrupt",
        "distractors: {mesh_folder: '{X}'}",
        lambda t, d: _mesh_folder(
            t, "junk.ply", b"ply\nformat binary_little_endian 1.0\nelement vertex 9\nend_header\n"
        ),
        [],
        ["distractors.mesh_folder", "junk.ply"],
    ),
    (
        "bop_model_empty",
        "distractors: {bop_models: '{X}'}",
        lambda t, d: _mesh_folder(t, "obj_000001.ply", b""),
        [],
        ["distractors.bop_models", "obj_000001.ply"],
    ),
    ("no_distractor_kinds", "distractors: {kinds: []}", None, [], ["distractors.kinds", "empty"]),
    ("no_backgrounds", "background: {procedural: []}", None, [], ["background.procedural", "empty"]),
    (
        "camera_wants_more_than_exist",
        "camera: {min_visible_strawberries: 9}\nstrawberries: {count: [3, 12]}",
        None,
        [],
        ["camera.min_visible_strawberries", "never"],
    ),
    ("assets_is_a_folder", "seed: 1", None, ["--assets", "{D}"], ["strawberries.assets", "is a folder"]),
    ("assets_out_of_range", "seed: 1", None, ["--assets", "{A}"], ["variants.json", "length_mm"]),
    ("assets_not_json", "seed: 1", None, ["--assets", "{J}"], ["notjson.json"]),
    # names and paths longer than the file system allows: refused by key in the preflight, before writing
    ("split_name_too_long", "dataset: {split: " + "s" * 300 + "}", None, [], ["dataset.split", "255 bytes"]),
    (
        "mesh_folder_name_too_long",
        "distractors: {mesh_folder: /tmp/" + "m" * 300 + "}",
        None,
        [],
        ["distractors.mesh_folder", "300 bytes", "255 bytes"],
    ),
    (
        "cc_textures_path_too_long",
        "background: {cc_textures: /tmp" + "/cccccccccc" * 400 + "}",
        None,
        [],
        ["background.cc_textures", "4404 bytes long", "for a path"],
    ),
    # strict configuration: a key twice, a bool for a number
    (
        "duplicate_key",
        "render:\n  samples: 4\n  denoise: false\n  samples: 8\n",
        None,
        [],
        ["cfg.yaml", "'render.samples'", "lines 2 and 4"],
    ),
    (
        "duplicate_top_key",
        "seed: 1\ncamera: {}\nseed: 2\n",
        None,
        [],
        ["cfg.yaml", "'seed'", "lines 1 and 3"],
    ),
    ("bool_for_an_int", "render: {samples: true}", None, [], ["cfg.yaml", "render.samples", "true/false"]),
    ("bool_in_a_range", "camera: {radius_m: [0.2, true]}", None, [], ["camera.radius_m", "true/false"]),
]


@pytest.mark.parametrize("case", BAD_CONFIGS, ids=[c[0] for c in BAD_CONFIGS])
def test_bad_config_refused_before_writing(case, tmp_path, ds):
    _, text, setup, flags, needles = case
    x = setup(tmp_path, ds) if setup else None
    cfg = tmp_path / "cfg.yaml"
    if isinstance(text, bytes):
        cfg.write_bytes(text)
    else:
        cfg.write_text(text.replace("{X}", str(x)))
    (tmp_path / "notjson.json").write_text("{")
    subst = {
        "{A}": lambda: str(_bad_assets(tmp_path, ds)),
        "{J}": lambda: str(tmp_path / "notjson.json"),
        "{D}": lambda: str(tmp_path),
    }
    flags = [subst[f]() if f in subst else f for f in flags]
    out = tmp_path / "out"
    r = cli("generate", "--config", cfg, "--out", out, "--quiet", *flags)
    assert_refused(r, needles)
    assert not out.exists(), "nothing may be written for a refused config"


# ------------------------------------------------------------------------------------------------------------
# 2. Bad flags: named as flags (never blamed on the config file)

BAD_FLAGS = [
    ("samples_0", ["generate", "--out", "{out}", "--samples", "0"], ["--samples"]),
    ("views_0", ["generate", "--out", "{out}", "--views", "0"], ["--views"]),
    ("seed_negative", ["generate", "--out", "{out}", "--seed", "-5"], ["--seed"]),
    ("seed_too_big", ["generate", "--out", "{out}", "--seed", str(2**32)], ["--seed", "4294967295"]),
    ("resolution_tiny", ["generate", "--out", "{out}", "--resolution", "4x4"], ["--resolution"]),
    ("workers_0", ["generate", "--out", "{out}", "--workers", "0"], ["--workers"]),
    (
        "scenes_per_task_0",
        ["generate", "--out", "{out}", "--executor", "dask", "--scenes-per-task", "0"],
        ["--scenes-per-task"],
    ),
    ("scenes_reversed", ["generate", "--out", "{out}", "--scenes", "5:2"], ["--scenes"]),
    ("shard_out_of_range", ["generate", "--out", "{out}", "--shard", "4/3"], ["--shard"]),
    (
        "dask_unreachable",
        [
            "generate",
            "--out",
            "{out}",
            "--config",
            str(TINY),
            "--executor",
            "dask",
            "--address",
            "tcp://127.0.0.1:9",
        ],
        ["--address", "tcp://127.0.0.1:9", "nothing was written"],
    ),
    ("validate_max_images_negative", ["validate", "{ds}", "--max-images", "-1"], ["--max-images"]),
    ("validate_scene_missing", ["validate", "{ds}", "--scenes", "999"], ["--scenes", "999"]),
    ("validate_min_iou", ["validate", "{ds}", "--min-iou", "1.5"], ["--min-iou"]),
    ("validate_delta_nan", ["validate", "{ds}", "--delta", "nan"], ["--delta"]),
    ("visualize_max_0", ["visualize", "{ds}", "--out", "{out}", "--max", "0"], ["--max"]),
    (
        "assets_name_too_long",
        ["generate", "--out", "{out}", "--assets", "/tmp/" + "a" * 300, "--dry-run"],
        ["strawberries.assets", "255 bytes"],
    ),
    (
        "set_bool_for_an_int",
        ["generate", "--out", "{out}", "--set", "render.samples=true"],
        ["--set", "render.samples", "true/false"],
    ),
    (
        "set_bool_for_a_float",
        ["generate", "--out", "{out}", "--set", "camera.radius_m=[false, 0.4]"],
        ["--set", "camera.radius_m", "true/false"],
    ),
    (
        "set_key_twice",
        ["generate", "--out", "{out}", "--set", "render.samples=4", "--set", "render.samples=8"],
        ["--set render.samples", "given twice", "'4' and '8'"],
    ),
    (
        "set_duplicate_key",
        ["generate", "--out", "{out}", "--set", "world.weights={sky: 1, sky: 2}"],
        ["--set world.weights", "'sky'", "lines 1 and 1"],
    ),
    ("preview_samples_0", ["preview-assets", "--out", "{out}.png", "--samples", "0"], ["--samples"]),
    (
        "export_models_tolerance_nan",
        ["export-models", "--out", "{out}", "--symmetry-tolerance", "nan"],
        ["--symmetry-tolerance"],
    ),
]


@pytest.mark.parametrize("case", BAD_FLAGS, ids=[c[0] for c in BAD_FLAGS])
def test_bad_flag_named(case, tmp_path, ds):
    _, argv, needles = case
    out = tmp_path / "out"
    before = sha_tree(ds)
    argv = [a.replace("{out}", str(out)).replace("{ds}", str(ds)) for a in argv]
    r = cli(*argv, env=dict(os.environ, STRAWBERRY_SYNTH_DASK_TIMEOUT="3s"))
    assert_refused(r, needles)
    assert "quickstart.yaml" not in r.stderr, "a flag's value must not be blamed on the config file"
    assert not out.exists() and not Path(f"{out}.png").exists()
    assert sha_tree(ds) == before


# ------------------------------------------------------------------------------------------------------------
# 3. Bad paths: a file where a folder is needed and the other way round; missing inputs

BAD_PATHS = [
    ("generate_out_is_file", ["generate", "--out", "{file}"], ["--out", "{file}", "is a file"]),
    ("generate_out_under_file", ["generate", "--out", "{file}/sub"], ["{file}", "is a file"]),
    (
        "generate_config_is_dir",
        ["generate", "--config", "{dir}", "--out", "{new}"],
        ["{dir}", "is a directory"],
    ),
    (
        "generate_config_missing",
        ["generate", "--config", "{dir}/nope.yaml", "--out", "{new}"],
        ["nope.yaml", "does not exist"],
    ),
    ("merge_out_is_file", ["merge", "{file}", "{ds}"], ["{file}", "is a file"]),
    ("merge_input_missing", ["merge", "{new}", "{dir}/nope"], ["nope", "no such folder"]),
    ("visualize_out_is_file", ["visualize", "{ds}", "--out", "{file}"], ["--out", "{file}"]),
    ("stats_out_is_file", ["stats", "{ds}", "--out", "{file}"], ["--out", "{file}"]),
    ("export_coco_out_is_dir", ["export-coco", "{ds}", "--out", "{dir}"], ["--out", "{dir}", "is a folder"]),
    ("validate_report_is_dir", ["validate", "{ds}", "--report", "{dir}"], ["--report", "is a folder"]),
    ("validate_dataset_missing", ["validate", "{dir}/nope"], ["nope", "does not exist"]),
    ("stats_dataset_is_file", ["stats", "{file}", "--out", "{new}"], ["{file}", "is a file"]),
    ("preview_out_is_dir", ["preview-assets", "--out", "{dir}"], ["--out", "is a folder"]),
    ("build_addon_out_is_file", ["build-addon", "--out", "{file}"], ["--out", "is a file"]),
    ("export_models_out_is_file", ["export-models", "--out", "{file}"], ["--out", "is a file"]),
    (
        "generate_config_name_too_long",
        ["generate", "--config", "{dir}/" + "c" * 300 + ".yaml", "--out", "{new}"],
        ["--config", "305 bytes", "255 bytes"],
    ),
    (
        "coco_out_name_too_long",
        ["export-coco", "{ds}", "--out", "{new}/" + "j" * 300 + ".json"],
        ["--out", "305 bytes"],
    ),
    (
        "validate_report_name_too_long",
        ["validate", "{ds}", "--report", "{dir}/" + "r" * 300],
        ["--report", "300 bytes"],
    ),
    ("generate_out_name_too_long", ["generate", "--out", "{new}/" + "o" * 300], ["--out", "255 bytes"]),
    (
        "generate_out_path_too_long",
        ["generate", "--out", "{new}" + "/oooooooooo" * 400, "--dry-run"],
        ["--out", "for a path"],
    ),
    (
        "visualize_out_name_too_long",
        ["visualize", "{ds}", "--out", "{new}/" + "v" * 300],
        ["--out", "255 bytes"],
    ),
    (
        "stats_out_path_too_long",
        ["stats", "{ds}", "--out", "{new}" + "/ssssssssss" * 400],
        ["--out", "for a path"],
    ),
]


@pytest.mark.parametrize("case", BAD_PATHS, ids=[c[0] for c in BAD_PATHS])
def test_bad_path_named(case, tmp_path, ds):
    _, argv, needles = case
    f = tmp_path / "a_file.txt"
    f.write_text("keep me\n")
    d = tmp_path / "a_dir"
    d.mkdir()
    (d / "keep.txt").write_text("keep me too\n")
    new = tmp_path / "new"
    sub = {"{file}": str(f), "{dir}": str(d), "{new}": str(new), "{ds}": str(ds)}

    def fill(s):
        for k, v in sub.items():
            s = s.replace(k, v)
        return s

    before = sha_tree(tmp_path), sha_tree(ds)
    r = cli(*[fill(a) for a in argv])
    assert_refused(r, [fill(n) for n in needles])
    assert (sha_tree(tmp_path), sha_tree(ds)) == before, "a refused command must not change anything"


# ------------------------------------------------------------------------------------------------------------
# 4. Bad files in each BOP folder: the file is named, no traceback, nothing half-written


def _json_edit(rel, fn):
    def go(d: Path):
        p = d / rel
        p.write_text(json.dumps(fn(json.loads(p.read_text()))))

    return go


def _first_gt(gt):
    k = sorted(gt, key=int)[0]
    del gt[k][0]["cam_R_m2c"]
    return gt


def _nan_fract(info):
    info["0"][0]["visib_fract"] = float("nan")
    return info


def _bad_ripeness(ex):
    ex["0"][0]["ripeness"] = "ripe-ish"
    return ex


def _nan_K(cam):
    cam["0"]["cam_K"][2] = float("nan")
    return cam


def _write(rel, data: bytes):
    def go(d: Path):
        (d / rel).write_bytes(data)

    return go


def _jpeg_damaged_mask(d: Path):
    info = json.loads((d / SCENE / "scene_gt_info.json").read_text())["0"]
    gi = int(np.argmax([e["px_count_visib"] for e in info]))  # a visible one: export-coco reads its mask
    p = d / SCENE / "mask_seen" / f"000000_{gi:06d}.png"  # the mask export-coco reads (bop/extras.py)
    m = iio.imread(p)
    damaged = iio.imread(iio.imwrite("<bytes>", np.stack([m] * 3, -1), extension=".jpg", quality=30))[..., 0]
    iio.imwrite(p, damaged)


def _empty_split(d: Path):
    shutil.rmtree(d / SCENE)


def _inf_camera(d: Path):
    p = d / "camera.json"
    c = json.loads(p.read_text())
    c["depth_scale"] = float("inf")
    p.write_text(json.dumps(c))  # json writes Infinity, as the old generator did


def _camera_edit(**kw):
    def f(d: Path):
        p = d / "camera.json"
        p.write_text(json.dumps(json.loads(p.read_text()) | kw))

    return f


BAD_FILES = [
    # id, command (DS / OUT placeholders), corruption, needles, exit code
    (
        "gt_is_list",
        "visualize",
        _write(SCENE / "scene_gt.json", b"[]"),
        ["scene_gt.json", "keyed by image id"],
        2,
    ),
    (
        "gt_missing_rotation",
        "stats",
        _json_edit(SCENE / "scene_gt.json", _first_gt),
        ["scene_gt.json", "cam_R_m2c"],
        2,
    ),
    ("gt_not_utf8", "export-coco", _write(SCENE / "scene_gt.json", b'{"0": "\xff"}'), ["scene_gt.json"], 2),
    (
        "camera_K_nan",
        "visualize",
        _json_edit(SCENE / "scene_camera.json", _nan_K),
        ["scene_camera.json", "cam_K"],
        2,
    ),
    (
        "info_fract_nan",
        "stats",
        _json_edit(SCENE / "scene_gt_info.json", _nan_fract),
        ["scene_gt_info.json", "visib_fract"],
        2,
    ),
    (
        "extra_ripeness_text",
        "stats",
        _json_edit(SCENE / "scene_gt_strawberry.json", _bad_ripeness),
        ["scene_gt_strawberry.json", "ripeness"],
        2,
    ),
    (
        "models_info_truncated",
        "visualize",
        _write(Path("models") / "models_info.json", b'{"1": {"diam'),
        ["models_info.json", "not valid JSON"],
        2,
    ),
    ("rgb_empty", "visualize", _write(SCENE / "rgb" / "000000.png", b""), ["000000.png", "0-byte"], 2),
    (
        "rgb_not_image",
        "export-coco",
        _write(SCENE / "rgb" / "000000.png", b"hello, I am text\n" * 20),
        ["rgb/000000.png", "not a decodable image"],
        2,
    ),
    ("mask_jpeg_damaged", "export-coco", _jpeg_damaged_mask, ["mask_seen/000000_0000", "0/255"], 2),
    (
        "mask_empty",
        "validate",
        _write(SCENE / "mask_visib" / "000000_000000.png", b""),
        ["FAIL image.masks", "000000_000000.png", "0-byte"],
        1,
    ),
    (
        "depth_not_image",
        "validate",
        _write(SCENE / "depth" / "000000.png", b"\x00" * 100),
        ["FAIL image.depth", "depth/000000.png"],
        1,
    ),
    (
        "camera_depth_scale_inf",
        "validate",
        _inf_camera,
        ["FAIL schema.camera", "camera.json", "depth_scale"],
        1,
    ),
    (
        "camera_width_zero",
        "validate",
        _camera_edit(width=0),
        ["FAIL schema.camera", "camera.json", "width = 0"],
        1,
    ),
    (
        "camera_height_fraction",
        "validate",
        _camera_edit(height=240.5),
        ["FAIL schema.camera", "camera.json", "height = 240.5"],
        1,
    ),
    (
        "camera_fx_negative",
        "validate",
        _camera_edit(fx=-500.0),
        ["FAIL schema.camera", "camera.json", "fx = -500.0"],
        1,
    ),
    ("rgb_missing", "visualize", lambda d: (d / SCENE / "rgb" / "000000.png").unlink(), ["rgb/000000"], 2),
    ("empty_split", "visualize", _empty_split, ["train_pbr", "no annotated images"], 2),
    ("empty_split_stats", "stats", _empty_split, ["train_pbr", "no annotated images"], 2),
]

COMMANDS = {
    "visualize": ["visualize", "{DS}", "--out", "{OUT}"],
    "stats": ["stats", "{DS}", "--out", "{OUT}"],
    "export-coco": ["export-coco", "{DS}", "--no-scene-files", "--out", "{OUT}/coco.json"],
    "validate": ["validate", "{DS}"],
}


@pytest.mark.parametrize("case", BAD_FILES, ids=[c[0] for c in BAD_FILES])
def test_bad_bop_file_named(case, tmp_path, ds):
    _, cmd, corrupt, needles, rc = case
    d = copy_ds(ds, tmp_path)
    corrupt(d)
    before = sha_tree(d)
    out = tmp_path / "out"
    r = cli(*[a.replace("{DS}", str(d)).replace("{OUT}", str(out)) for a in COMMANDS[cmd]])
    assert_refused(r, needles, rc)
    assert "pip install" not in r.stderr, "no misleading plug-in hints for a broken file"
    assert "contact sheet" not in r.stdout
    assert not (out / "contact_sheet.png").exists() and not (out / "coco.json").exists()
    if cmd == "stats":
        assert not (out / "summary.txt").exists()
    assert sha_tree(d) == before, "reading a dataset must not change it"


# ------------------------------------------------------------------------------------------------------------
# 5. Overwrite and loss: refused (or done safely), every pre-existing file byte-identical afterwards


def _ov_merge_out_inside_input(t, ds):
    d = copy_ds(ds, t)
    return ["merge", d / "merged", d], [d], ["merged", "inside the input"], 2


def _ov_merge_out_is_input(t, ds):
    d = copy_ds(ds, t)
    return ["merge", d, d], [d], ["not empty"], 2


def _ov_merge_input_named_like_temp(t, ds):
    d = t / ".m.merging"  # the old merge cleared `.<out>.merging` even when it was an input
    shutil.copytree(ds, d)
    return ["merge", t / "m", d, "--no-validate"], [d], ["merge: 1 scenes"], 0


def _ov_merge_into_nonempty(t, ds):
    o = t / "o"
    o.mkdir()
    (o / "notes.txt").write_text("mine\n")
    return ["merge", o, ds], [o, ds], ["not empty"], 2


def _ov_merge_corrupt_manifest(t, ds):
    d = copy_ds(ds, t)
    (d / "strawberry_synth.json").write_text("{")
    return ["merge", t / "m", d], [d], ["strawberry_synth.json", "corrupt"], 2


def _ov_export_models_into_dataset(t, ds):
    d = copy_ds(ds, t)
    return ["export-models", "--out", d, "--variants", "1"], [d], ["--out", "dataset made by `generate`"], 2


def _ov_export_models_existing(t, ds):
    o = t / "o"
    (o / "models").mkdir(parents=True)
    (o / "models" / "models_info.json").write_text("{}\n")
    return ["export-models", "--out", o, "--variants", "1"], [o], ["models", "--overwrite"], 2


def _ov_generate_foreign(t, ds):
    o = t / "o"
    o.mkdir()
    (o / "holiday.jpg").write_bytes(b"\xff\xd8 not yours")
    return ["generate", "--config", TINY, "--out", o, "--quiet"], [o], ["not a strawberry-synth dataset"], 2


def _ov_generate_other_config(t, ds):
    d = copy_ds(ds, t)
    return ["generate", "--config", TINY, "--out", d, "--seed", "8", "--quiet"], [d], ["different config"], 2


def _ov_generate_corrupt_manifest(t, ds):
    d = copy_ds(ds, t)
    (d / "strawberry_synth.json").write_bytes(b"\x00\x01")
    return ["generate", "--config", TINY, "--out", d, "--quiet"], [d], ["strawberry_synth.json", "corrupt"], 2


def _ov_generate_corrupt_requested(t, ds):
    d = copy_ds(ds, t)
    (d / "requested_scenes.json").write_text('["zero"]')
    return ["generate", "--config", TINY, "--out", d, "--quiet"], [d], ["requested_scenes.json", "corrupt"], 2


def _ov_generate_bad_input_empty_folder(t, ds):
    o = t / "o"
    o.mkdir()
    cfg = t / "c.yaml"
    cfg.write_text(f"background: {{cc_textures: '{_write_cc(t, b'')}'}}\n")
    return ["generate", "--config", cfg, "--out", o, "--quiet"], [o], ["0-byte"], 2


OVERWRITES = [
    (f.__name__[4:], f)
    for f in (
        _ov_merge_out_inside_input,
        _ov_merge_out_is_input,
        _ov_merge_input_named_like_temp,
        _ov_merge_into_nonempty,
        _ov_merge_corrupt_manifest,
        _ov_export_models_into_dataset,
        _ov_export_models_existing,
        _ov_generate_foreign,
        _ov_generate_other_config,
        _ov_generate_corrupt_manifest,
        _ov_generate_corrupt_requested,
        _ov_generate_bad_input_empty_folder,
    )
]


@pytest.mark.parametrize("case", OVERWRITES, ids=[c[0] for c in OVERWRITES])
def test_nothing_lost_or_overwritten(case, tmp_path, ds):
    argv, keep, needles, rc = case[1](tmp_path, ds)
    before = [sha_tree(k) for k in keep]
    r = cli(*argv)
    assert_refused(r, needles, rc)
    assert [sha_tree(k) for k in keep] == before, "a pre-existing file was changed or removed"
    assert (
        not list(tmp_path.glob(".*.merging*")) or rc == 0 and len(list(tmp_path.glob(".*.merging*"))) == 1
    ), "merge left its temporary folder behind"


# ------------------------------------------------------------------------------------------------------------
# 6. Interrupts: Ctrl-C / SIGTERM inside a Cycles render stop within seconds; the next run resumes exactly


def _start(out, env_extra=None, extra=()):
    return generate_start(
        INTERRUPT,
        out,
        *extra,
        env={"STRAWBERRY_SYNTH_TRACE_RENDER": "1", **(env_extra or {})},
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )


def _wait_line(p, text, timeout=300):
    t0 = time.time()
    seen = []
    for line in p.stderr:
        seen.append(line)
        if text in line:
            return seen
        assert time.time() - t0 < timeout, "".join(seen)
    raise AssertionError(f"{text!r} never printed:\n{''.join(seen)}")


def _stop(p, sig, group=False):
    t0 = time.time()
    (os.killpg(p.pid, sig) if group else p.send_signal(sig))
    rest = p.stderr.read()
    rc = p.wait(timeout=60)
    return rc, rest, time.time() - t0


def _annotations(out):
    return {f: (out / SCENE / f).read_bytes() for f in ANNOTATION_FILES}


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    return _annotations(generate(INTERRUPT, tmp_path_factory.mktemp("ref") / "ref"))


def _resume_matches(out, reference):
    generate(INTERRUPT, out)
    assert _annotations(out) == reference, "the resumed run differs from an uninterrupted one"
    assert not list((out / "train_pbr").glob(".*")), "a partial or temporary file was left behind"


def _in_render(view):
    def go(p, out):
        _wait_line(p, f"render: scene 0 view {view} start")
        time.sleep(0.3)  # well inside the render (about 100 samples of path tracing)
        part = out / "train_pbr" / ".000000.partial"
        assert not (part / "views" / f"{view:06d}.json").exists(), "the render ended before the signal"

    return go


def _between_views(p, out):
    _wait_line(p, "render: scene 0 view 0 start")
    v = out / "train_pbr" / ".000000.partial" / "views" / "000000.json"
    t0 = time.time()
    while not v.exists():
        assert time.time() - t0 < 300
        time.sleep(0.05)


INTERRUPTS = [
    # id, signal, when, env, send to the whole process group, exit code, resume and compare
    ("sigint_in_first_render", signal.SIGINT, _in_render(0), {}, False, 130, True),
    ("sigterm_in_first_render", signal.SIGTERM, _in_render(0), {}, False, 143, False),
    ("sigint_in_second_render", signal.SIGINT, _in_render(1), {}, False, 130, True),
    (
        "sigint_between_views",
        signal.SIGINT,
        _between_views,
        {"STRAWBERRY_SYNTH_VIEW_DELAY_S": "30"},
        False,
        130,
        False,
    ),
    ("ctrl_c_to_group_in_render", signal.SIGINT, _in_render(0), {}, True, 130, False),
]


@pytest.mark.parametrize("case", INTERRUPTS, ids=[c[0] for c in INTERRUPTS])
@pytest.mark.slow
def test_interrupt_stops_fast_and_resumes(case, tmp_path, reference):
    _, sig, when, env, group, rc_want, resume = case
    out = tmp_path / "out"
    p = _start(out, env)
    try:
        when(p, out)
        rc, rest, dt = _stop(p, sig, group)
    finally:
        if p.poll() is None:
            p.kill()
    assert rc == rc_want, rest
    assert dt < 10, f"took {dt:.1f} s to stop"
    assert "re-run the same command to continue" in rest and "Traceback" not in rest, rest
    assert not (out / SCENE).exists(), "an interrupted scene must never look complete"
    if resume:
        _resume_matches(out, reference)


@pytest.mark.slow
def test_workers_sigterm_stops_children(tmp_path):
    """SIGTERM to a --workers parent ends its render processes too (no orphan keeps writing)."""
    import psutil

    out = tmp_path / "out"
    p = _start(out, extra=("--scenes", "0:2", "--workers", "2"))
    try:
        t0 = time.time()
        kids = []
        while time.time() - t0 < 120 and len(kids) < 2:
            kids = psutil.Process(p.pid).children()
            time.sleep(0.2)
        assert len(kids) == 2
        time.sleep(2.0)
        rc, rest, dt = _stop(p, signal.SIGTERM)
    finally:
        if p.poll() is None:
            p.kill()
    assert rc == 143 and "re-run the same command to continue" in rest and "Traceback" not in rest, rest
    time.sleep(1.0)
    assert not any(k.is_running() and k.status() != psutil.STATUS_ZOMBIE for k in kids), (
        "a worker was left running"
    )


# ------------------------------------------------------------------------------------------------------------
# 7. Disk full: a file-size limit (RLIMIT_FSIZE; writes then fail with EFBIG, as on a full disk with ENOSPC)
# gives a message naming what was being written, no traceback, and nothing pre-existing changes


def _limited(limit_bytes):
    def pre():
        import resource

        resource.setrlimit(resource.RLIMIT_FSIZE, (limit_bytes, limit_bytes))

    return pre


DISK_FULL = [
    # id, argv (DS / OUT placeholders), byte limit, what must not exist afterwards
    ("export_coco", ["export-coco", "{DS}", "--no-scene-files", "--out", "{OUT}.json"], 1000, "{OUT}.json"),
    ("validate_report", ["validate", "{DS}", "--report", "{OUT}.json"], 1000, "{OUT}.json"),
    ("visualize", ["visualize", "{DS}", "--out", "{OUT}"], 2000, "{OUT}/contact_sheet.png"),
    ("stats", ["stats", "{DS}", "--out", "{OUT}"], 2000, "{OUT}/summary.txt"),
    ("merge_copy", ["merge", "{OUT}", "{DS}", "--copy", "--no-validate"], 100_000, "{OUT}"),
    ("generate_models", ["generate", "--config", str(TINY), "--out", "{OUT}", "--quiet"], 100_000, "{OUT}"),
]


@pytest.mark.parametrize("case", DISK_FULL, ids=[c[0] for c in DISK_FULL])
@pytest.mark.slow
def test_disk_full_message(case, tmp_path, ds):
    _, argv, limit, absent = case
    out = tmp_path / "out"
    fill = lambda s: s.replace("{DS}", str(ds)).replace("{OUT}", str(out))  # noqa: E731
    before = sha_tree(ds)
    r = subprocess.run(
        [sys.executable, "-m", "generator", *[fill(a) for a in argv]],
        cwd=ROOT,
        capture_output=True,
        text=True,
        preexec_fn=_limited(limit),
        stdin=subprocess.DEVNULL,
    )
    assert_refused(r, ["no space left", "while writing", str(tmp_path), "re-run the same command"])
    assert not Path(fill(absent)).exists(), "a half-written result was left looking complete"
    assert not list(tmp_path.glob(".*merging*")), "merge left its temporary folder behind"
    assert sha_tree(ds) == before


@pytest.mark.slow
def test_empty_shard_with_workers_is_a_noop(tmp_path):
    """--shard 3/10 of 4 scenes is empty: with --workers it does nothing, says so, and exits 0 (no traceback)."""
    out = tmp_path / "out"
    r = cli_process(
        "generate",
        "--config",
        TINY,
        "--out",
        out,
        "--scenes",
        "4",
        "--shard",
        "3/10",
        "--workers",
        "2",
        "--quiet",
    )
    assert r.returncode == 0 and "Traceback" not in r.stderr, r.stderr[-3000:]
    assert "nothing to do" in r.stdout
    assert json.loads((out / "requested_scenes.json").read_text()) == []


@pytest.mark.slow
def test_rerun_clears_temporary_files_of_a_killed_run(tmp_path, ds):
    """A kill during an atomic write leaves `.NAME.xxxx.tmp`; the re-run removes those (only those) so that
    models/ compares equal across shards again."""
    d = copy_ds(ds, tmp_path)
    before = sha_tree(d)
    stray = [d / "models" / ".obj_000001.ply.k1ll3d.tmp", d / ".camera.json.k1ll3d.tmp"]
    for p in stray:
        p.write_bytes(b"half")
    r = cli_process("generate", "--config", TINY, "--out", d, "--quiet")
    assert r.returncode == 0 and "nothing to do" in r.stdout, r.stderr[-3000:]
    assert not any(p.exists() for p in stray)
    assert sha_tree(d) == before
