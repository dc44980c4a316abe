"""End-to-end generator runs at tiny resolution, checked independently of the writer.

Each run is its own process (bpy is imported once per process). Masks and depths are recomputed here with
trimesh ray casting through pixel centres, and compared with Cycles' own object-index pass.
"""

import json
import os
import shutil
import signal
import subprocess
import sys
import time

import imageio.v3 as iio
import numpy as np
import pytest
import trimesh
from bop_fixture import cast
from cli_runner import ROOT, generate_run, generate_start, run_main

TINY = ROOT / "tests" / "data" / "tiny.yaml"
ANNOTATION_FILES = ("scene_gt.json", "scene_gt_info.json", "scene_camera.json", "scene_gt_strawberry.json")


def gen(out, *extra, check=True, env=None, wait=True):
    """tests/data/tiny.yaml generated into ``out`` (cli_runner's helpers): the finished run (asserted to
    succeed when ``check``), or with ``wait=False`` the started process."""
    if not wait:
        return generate_start(TINY, out, *extra, env=env)
    r = generate_run(TINY, out, *extra, env=env)
    if check:
        assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    return r


@pytest.fixture(scope="module")
def ds(tmp_path_factory):
    out = tmp_path_factory.mktemp("gen") / "ds"
    gen(out, "--debug-instance-ids")
    return out


def scene(ds):
    return ds / "train_pbr" / "000000"


def load(ds):
    sd = scene(ds)
    return {f: json.loads((sd / f).read_text()) for f in ANNOTATION_FILES}


def model(ds, obj_id):
    return trimesh.load(ds / "models" / f"obj_{obj_id:06d}.ply", process=False)


@pytest.mark.slow
def test_bop_layout_and_naming(ds):
    sd = scene(ds)
    a = load(ds)
    assert (ds / "camera.json").is_file() and (ds / "models" / "models_info.json").is_file()
    cam = json.loads((ds / "camera.json").read_text())
    assert (cam["width"], cam["height"], cam["depth_scale"]) == (96, 72, 0.1)
    assert sorted(a["scene_gt.json"]) == ["0", "1"]
    expected = {
        f"{int(im):06d}_{gi:06d}.png" for im, gts in a["scene_gt.json"].items() for gi in range(len(gts))
    }
    for kind in ("mask", "mask_visib"):
        assert {p.name for p in (sd / kind).iterdir()} == expected
        m = iio.imread(sd / kind / sorted(expected)[0])
        assert m.ndim == 2 and m.dtype == np.uint8 and set(np.unique(m)) <= {0, 255}
    d = iio.imread(sd / "depth" / "000000.png")
    assert d.dtype == np.uint16 and d.shape == (72, 96)
    for e in a["scene_camera.json"].values():
        assert e["depth_scale"] == 0.1 and len(e["cam_K"]) == 9 and len(e["cam_R_w2c"]) == 9
    # extras live beside the BOP files, never inside them
    for g in a["scene_gt.json"]["0"]:
        assert set(g) == {"cam_R_m2c", "cam_t_m2c", "obj_id"}
    assert {"ripeness", "variant", "ripeness_stage"} <= set(a["scene_gt_strawberry.json"]["0"][0])
    assert not list(sd.parent.glob(".*partial"))


@pytest.mark.slow
def test_projection_matches_masks_and_depth(ds):
    sd = scene(ds)
    a = load(ds)
    checked = 0
    for im, gts in a["scene_gt.json"].items():
        K = np.array(a["scene_camera.json"][im]["cam_K"]).reshape(3, 3)
        depth = iio.imread(sd / "depth" / f"{int(im):06d}.png") * 0.1
        for gi, g in enumerate(gts):
            R = np.array(g["cam_R_m2c"]).reshape(3, 3)
            t = np.array(g["cam_t_m2c"])
            assert np.allclose(R.T @ R, np.eye(3), atol=1e-9) and np.linalg.det(R) == pytest.approx(1.0)
            d_model = cast(model(ds, g["obj_id"]), R, t, 96, 72, K=K)
            mask = iio.imread(sd / "mask" / f"{int(im):06d}_{gi:06d}.png") > 0
            proj = d_model > 0
            if proj.sum() < 60:
                continue
            iou = (proj & mask).sum() / (proj | mask).sum()
            assert iou >= 0.98, (im, gi, iou)
            vis = iio.imread(sd / "mask_visib" / f"{int(im):06d}_{gi:06d}.png") > 0
            sel = vis & proj
            from scipy.ndimage import binary_erosion

            inner = binary_erosion(sel, iterations=1)
            if inner.sum() >= 10:
                err = np.abs(depth[inner] - d_model[inner])
                assert np.median(err) < 1.0, (im, gi, np.median(err))
            checked += 1
    assert checked >= 3


@pytest.mark.slow
def test_masks_agree_with_cycles_object_index(ds):
    """Blender's camera reproduces cam_K: the rendered instance ids sit on the BOP visible masks."""
    sd = scene(ds)
    a = load(ds)
    checked = 0
    for im, gts in a["scene_gt.json"].items():
        ids = iio.imread(sd / "instance_id" / f"{int(im):06d}.png")
        for gi, _ in enumerate(gts):
            info = a["scene_gt_info.json"][im][gi]
            if info["px_count_visib"] < 60 or info["visib_fract"] < 0.95:
                continue
            vis = iio.imread(sd / "mask_visib" / f"{int(im):06d}_{gi:06d}.png") > 0
            rend = ids == gi + 1
            iou = (vis & rend).sum() / (vis | rend).sum()
            assert iou >= 0.9, (im, gi, iou)
            checked += 1
    assert checked >= 1


@pytest.mark.slow
def test_gt_info_matches_independent_recomputation(ds):
    sd = scene(ds)
    a = load(ds)
    for im, gts in a["scene_gt.json"].items():
        K = np.array(a["scene_camera.json"][im]["cam_K"]).reshape(3, 3)
        for gi, g in enumerate(gts):
            e = a["scene_gt_info.json"][im][gi]
            R, t = np.array(g["cam_R_m2c"]).reshape(3, 3), np.array(g["cam_t_m2c"])
            big = cast(model(ds, g["obj_id"]), R, t, 3 * 96, 3 * 72, offset=(96, 72), K=K)
            n_all = int((big > 0).sum())
            assert abs(e["px_count_all"] - n_all) <= max(3, 0.02 * n_all)
            vis = iio.imread(sd / "mask_visib" / f"{int(im):06d}_{gi:06d}.png") > 0
            assert e["px_count_visib"] == int(vis.sum())
            assert e["visib_fract"] == pytest.approx(e["px_count_visib"] / max(e["px_count_all"], 1))
            if vis.any():
                ys, xs = np.nonzero(vis)
                assert e["bbox_visib"] == [xs.min(), ys.min(), xs.max() - xs.min(), ys.max() - ys.min()]
                by, bx = np.nonzero(big > 0)
                want = [bx.min() - 96, by.min() - 72, bx.max() - bx.min(), by.max() - by.min()]
                assert np.abs(np.array(e["bbox_obj"]) - want).max() <= 1
            else:
                assert e["bbox_visib"] == [-1, -1, -1, -1] and e["bbox_obj"] == [-1, -1, -1, -1]


@pytest.mark.slow
def test_validator_passes_generated_data(ds):
    from bop.validate.report import validate_dataset

    assert validate_dataset(ds, log=lambda *_: None)


@pytest.mark.slow
def test_physics_settles_on_floor_or_objects(ds):
    spec = json.loads((scene(ds) / "scene_spec.json").read_text())
    nb = len(spec["strawberries"])
    pts = []
    for i, b in enumerate(spec["strawberries"]):
        v = np.asarray(model(ds, b["obj_id"]).vertices) * 1e-3
        M = np.array(spec["settled_world"][i])
        pts.append(v @ M[:3, :3].T + M[:3, 3])
    from generator.spec.distractors import load_mesh, make_distractor  # noqa: F401

    for j, d in enumerate(spec["distractors"]):
        tm = make_distractor(d["kind"], d["size"], np.random.default_rng(d["seed"]))
        M = np.array(spec["settled_world"][nb + j])
        pts.append(np.asarray(tm.vertices) @ M[:3, :3].T + M[:3, 3])
    from scipy.spatial import cKDTree

    for i, p in enumerate(pts):
        assert p[:, 2].min() > -0.0015, f"object {i} sunk {p[:, 2].min() * 1000:.1f} mm into the floor"
        on_floor = p[:, 2].min() < 0.002
        others = [q for k, q in enumerate(pts) if k != i]
        gap = min(cKDTree(q).query(p)[0].min() for q in others) if others else np.inf
        assert on_floor or gap < 0.006, (
            f"object {i} floats: {p[:, 2].min() * 1000:.1f} mm up, gap {gap * 1000:.1f} mm"
        )
    moved = [
        np.linalg.norm(np.array(s)[:3, 3] - np.array(d)[:3, 3])
        for s, d in zip(spec["settled_world"], spec["drop_world"], strict=True)
    ]
    assert min(moved) > 0.01


@pytest.mark.slow
def test_deterministic_across_processes(ds, tmp_path):
    other = tmp_path / "again"
    gen(other, "--debug-instance-ids")
    for f in ANNOTATION_FILES:
        assert (scene(ds) / f).read_bytes() == (scene(other) / f).read_bytes(), f


@pytest.mark.slow
def test_resume_after_kill(ds, tmp_path):
    out = tmp_path / "killed"
    env = {"STRAWBERRY_SYNTH_VIEW_DELAY_S": "30"}
    p = gen(out, "--debug-instance-ids", env=env, wait=False)
    views = out / "train_pbr" / ".000000.partial" / "views"
    t0 = time.time()
    while not (views / "000000.json").exists():
        assert p.poll() is None and time.time() - t0 < 120, "generator ended before writing a view"
        time.sleep(0.05)
    os.kill(p.pid, signal.SIGKILL)
    p.wait()
    assert not scene(out).exists()  # a half-written scene never looks complete
    gen(out, "--debug-instance-ids")
    for f in ANNOTATION_FILES:
        assert (scene(ds) / f).read_bytes() == (scene(out) / f).read_bytes(), f
    r = gen(out, "--debug-instance-ids")  # a finished run is a no-op
    assert "nothing to do" in r.stdout


@pytest.mark.slow
def test_refuses_other_config_without_touching_files(ds, tmp_path):
    out = tmp_path / "copy"
    shutil.copytree(ds, out)
    before = {p: p.stat().st_mtime_ns for p in out.rglob("*") if p.is_file()}
    r = gen(out, "--samples", "3", check=False)
    assert r.returncode == 2 and "different config" in r.stderr and "Traceback" not in r.stderr
    assert {p: p.stat().st_mtime_ns for p in out.rglob("*") if p.is_file()} == before
    (tmp_path / "junk").mkdir()
    (tmp_path / "junk" / "file.txt").write_text("x")
    r = gen(tmp_path / "junk", check=False)
    assert r.returncode == 2 and "not a strawberry-synth dataset" in r.stderr


@pytest.mark.parametrize(
    "text, needle",
    [
        ("camera: {widht: 64}", "camera.widht: unknown key (allowed: width"),
        ("render: {samples: many}", "render.samples"),
        ("camera: {radius_m: [0.5, 0.2]}", "camera.radius_m"),
        ("render: {denoiser_quality: BEST}", "must be one of"),
        ("strawberries: {count: [2]}", "strawberries.count"),
        ("- a\n- b", "top level must be a mapping"),
    ],
)
def test_config_errors_name_file_and_key(tmp_path, text, needle):
    cfg = tmp_path / "bad.yaml"
    cfg.write_text(text)
    r = run_main("generator", ["generate", "--config", cfg, "--out", tmp_path / "o"])
    assert r.returncode == 2
    assert str(cfg) in r.stderr and needle in r.stderr, r.stderr
    assert not (tmp_path / "o").exists()


def test_missing_texture_folder_is_a_clear_error(tmp_path):
    cfg = tmp_path / "cc.yaml"
    cfg.write_text(TINY.read_text() + f"background: {{cc_textures: {tmp_path / 'nope'}}}\n")
    r = run_main("generator", ["generate", "--config", cfg, "--out", tmp_path / "o", "--quiet"])
    assert r.returncode == 2 and "background.cc_textures" in r.stderr and "does not exist" in r.stderr


@pytest.mark.slow
def test_generate_py_as_blender_calls_it(tmp_path):
    """``blender -b -P generate.py -- ARGS``: Blender leaves its own flags in sys.argv before ``--``."""
    out = tmp_path / "b"
    code = (
        "import runpy, sys; sys.argv = ['blender', '-b', '-P', 'generate.py', '--', '--config', "
        f"{str(TINY)!r}, '--out', {str(out)!r}, '--quiet', '--views', '1', '--scenes', '2']; "
        "runpy.run_path('generate.py', run_name='__main__')"
    )
    r = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr[-2000:]
    for s in ("000000", "000001"):  # two scenes in one process: nothing leaks from one to the next
        gt = json.loads((out / "train_pbr" / s / "scene_gt.json").read_text())
        assert list(gt) == ["0"]


def test_scene_range_and_shards():
    from generator.run.runners import parse_scene_range

    assert parse_scene_range("4", None, 2) == range(0, 4)
    assert parse_scene_range("3:7", None, 2) == range(3, 7)
    assert parse_scene_range(None, None, 2) == range(0, 2)
    parts = [parse_scene_range("0:10", f"{i}/4", 2) for i in range(4)]
    assert sum((list(p) for p in parts), []) == list(range(10))
    from common.errors import UserError

    with pytest.raises(UserError):
        parse_scene_range("5:2", None, 2)
    with pytest.raises(UserError):
        parse_scene_range("0:4", "4/4", 2)
