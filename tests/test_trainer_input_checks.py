"""`strawberry-pose` checks the numbers, images, disks and checkpoints it is given: table-driven.

Families: training config numbers (file keys and flags) checked for type, finiteness and range; a run that
goes non-finite stops without saving NaN weights; images of every colour mode converted to RGB and bombs
refused before decoding; BOP numbers in range or a message naming the file and key; read-only / full disks,
odd checkpoints on --resume, and the one-line catch-all of main(). Each case asserts the exit code, a message
naming the file / key / flag, no traceback, and that nothing was written where it must not be.
"""

import errno
import json
import os
import shutil
import struct
import subprocess
import sys
import zlib
from pathlib import Path

import numpy as np
import pytest
from cli_runner import ROOT, call_main, file_hashes

torch = pytest.importorskip("torch")

from PIL import Image  # noqa: E402
from trainer_cases import dataset_and_checkpoint  # noqa: E402

from trainer.cli import main  # noqa: E402

TINY = ["--input-size", "64x64", "--batch-size", "2", "--workers", "0", "--threads", "1", "--max-steps", "1"]


@pytest.fixture(autouse=True)
def _one_thread():
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


@pytest.fixture(scope="module")
def env(tmp_path_factory):
    out = dataset_and_checkpoint(tmp_path_factory.mktemp("hostile_inputs"), (64, 64))
    out["cfg"] = out["root"] / "tiny.yaml"
    out["cfg"].write_text("points: 16\naugment: {enabled: false}\n")
    return out


def _refused(rc, msg, *words):
    assert rc == 2, msg
    assert "Traceback" not in msg, msg
    for w in words:
        assert str(w) in msg, (w, msg)


def _untouched(out: Path):
    assert not out.exists() or not any(out.iterdir()), sorted(out.iterdir())


# --- family 4: config numbers -------------------------------------------------------------------------------

BAD_CONFIG = [
    # (YAML, the key named, a word of what is allowed)
    ("base_lr: .inf", "base_lr", "finite"),
    ("base_lr: 1.0e+400", "base_lr", "finite"),  # YAML overflows to inf
    ("base_lr: 0", "base_lr", "greater than 0"),
    ("base_lr: 1000", "base_lr", "less than or equal to 10"),
    ("momentum: .nan", "momentum", "finite"),
    ("momentum: 1.0", "momentum", "less than 1"),
    ("momentum: -0.5", "momentum", "greater than or equal to 0"),
    ("weight_decay: -0.0005", "weight_decay", "greater than or equal to 0"),
    ("ema_decay: 1.5", "ema_decay", "less than 1"),
    ("ema_decay: -0.1", "ema_decay", "greater than or equal to 0"),
    ("ema_tau: 0", "ema_tau", "this key was removed"),  # a removed key: refused by name, not as "extra"
    ("min_lr_ratio: 2", "min_lr_ratio", "less than or equal to 1"),
    ("warmup_epochs: .inf", "warmup_epochs", "finite"),
    ("grad_clip: -1", "grad_clip", "greater than or equal to 0"),
    ("bn_eps: 0", "bn_eps", "greater than 0"),
    ("bn_momentum: .nan", "bn_momentum", "finite"),
    ("epochs: 0", "epochs", "greater than or equal to 1"),
    ("epochs: true", "epochs", "valid integer"),
    ("epochs: 99999999999999999999", "epochs", "less than or equal to"),
    ("batch_size: 2.5", "batch_size", "valid integer"),
    ("batch_size: 0", "batch_size", "greater than or equal to 1"),
    ("max_steps: -1", "max_steps", "greater than or equal to 0"),
    ("num_workers: -1", "num_workers", "greater than or equal to 0"),
    ("points: 8", "points", "greater than or equal to 16"),
    ("seed: -1", "seed", "greater than or equal to 0"),
    ("seed: 4294967296", "seed", "less than"),
    ("val_every: -2", "val_every", "greater than or equal to 0"),
    ("input_size: [100, 96]", "input_size", "multiple of 32"),
    ("input_size: [32, 99999]", "input_size", "between 32 and 4096"),
    ("input_size: [.nan, 64]", "input_size", "valid integer"),
    ("early_input_size: [48, 32]\nearly_epochs: 1\nepochs: 2", "early_input_size", "multiple of 32"),
    ("augment: {rotation_deg: .nan}", "augment.rotation_deg", "finite"),
    ("augment: {scale: [1.2, 0.8]}", "augment.scale", "low <= high"),
    ("augment: {scale: [0, 1]}", "augment.scale", "greater than or equal to 0.1"),
    ("augment: {hsv: [0.9, 0.5, 0.5]}", "augment.hsv", "less than or equal to 0.5"),
    ("augment: {flip: 2}", "augment.flip", "this key was removed"),
    ("loss: {iou: .inf}", "iou", "finite"),
    ("ema: 1", "ema", "valid boolean"),
    ("epochs: " + "9" * 5000, "", "YAML"),  # Python's int() refuses more than 4300 digits
    ("epochs: 2\nepochs: 3", "'epochs'", "lines 2 and 3"),  # PyYAML alone keeps the last one silently
    ("augment:\n  enabled: false\n  enabled: true", "'augment.enabled'", "lines 3 and 4"),
]


@pytest.mark.parametrize("yml,key,words", BAD_CONFIG, ids=[c[0][:40] for c in BAD_CONFIG])
def test_bad_config_numbers_are_named_by_file_and_key(env, capsys, tmp_path, yml, key, words):
    cfg = tmp_path / "t.yaml"
    cfg.write_text(("" if yml.startswith("points:") else "points: 16\n") + yml + "\n")  # one key once
    out = tmp_path / "run"
    # no flags: a flag would override the key under test (every case is refused before a step)
    rc, msg = call_main(main, ["train", "--dataset", env["ds"], "--out", out, "--config", cfg], capsys)
    _refused(rc, msg, cfg, key, words)
    assert len(msg) < 600, msg  # a 5000-digit value is not echoed
    _untouched(out)


BAD_FLAGS = [
    (["--epochs", "0"], "--epochs"),
    (["--batch-size", "-1"], "--batch-size"),
    (["--max-steps", "-5"], "--max-steps"),
    (["--workers", "-1"], "--workers"),
    (["--val-every", "-1"], "--val-every"),
    (["--threads", "-2"], "--threads"),
    (["--input-size", "64x48"], "--input-size"),
    (["--input-size", "nanxnan"], "--input-size"),
]


@pytest.mark.parametrize("flags,flag", BAD_FLAGS, ids=[" ".join(c[0]) for c in BAD_FLAGS])
def test_bad_flag_numbers_name_the_flag(env, capsys, tmp_path, flags, flag):
    out = tmp_path / "run"
    rc, msg = call_main(
        main, ["train", "--dataset", env["ds"], "--out", out, "--config", env["cfg"], *TINY, *flags], capsys
    )
    _refused(rc, msg, flag)
    assert str(env["cfg"]) not in msg, "a flag's value is not the file's"
    _untouched(out)


def test_the_shipped_configs_load():
    from trainer.config import load_train_config

    for p in sorted((ROOT / "configs").glob("trainer_*.yaml")):
        load_train_config(p)


# --- family 4: a run that goes non-finite stops, keeping the last good checkpoint ---------------------------


def _nan_loss_from(step0):
    import trainer.train as tt

    real = tt.compute_loss
    calls = []

    def fake(*a, **kw):
        loss, parts = real(*a, **kw)
        calls.append(1)
        return (loss * float("nan"), parts) if len(calls) > step0 else (loss, parts)

    return fake


def _nan_ema(*_):
    def update(self, model):
        with torch.no_grad():
            next(self.model.parameters()).fill_(float("nan"))

    return update


DIVERGE = [
    # (what is patched, its replacement, steps before it goes bad, words, epoch of the checkpoint kept or None)
    ("compute_loss", _nan_loss_from, 1, "the loss is not finite", 0),
    ("compute_loss", _nan_loss_from, 0, "the loss is not finite", None),
    ("EMA.update", _nan_ema, 0, "EMA weights are not finite", None),
]


@pytest.mark.parametrize("target,make,after,words,kept", DIVERGE, ids=["loss-step1", "loss-step0", "ema-nan"])
def test_non_finite_run_stops_without_writing_nan_weights(
    env, capsys, tmp_path, monkeypatch, target, make, after, words, kept
):
    import trainer.train as tt

    if target == "EMA.update":
        monkeypatch.setattr(tt.EMA, "update", make(after))
    else:
        monkeypatch.setattr(tt, target, make(after))
    out = tmp_path / "run"
    rc, msg = call_main(
        main,
        ["train", "--dataset", env["ds"], "--out", out, "--config", env["cfg"], "--epochs", "3", *TINY[:-2]],
        capsys,
    )
    _refused(rc, msg, words, "training stopped")
    assert not (out / "train_summary.json").exists()
    if kept is None:
        assert "no checkpoint was written" in msg and not (out / "last.pt").exists()
    else:
        assert str(out / "last.pt") in msg and f"epoch {kept}" in msg
        ck = torch.load(out / "last.pt", weights_only=True)
        assert ck["epoch"] == kept
        assert all(torch.isfinite(v).all() for v in ck["model"].values() if v.dtype.is_floating_point)


def test_a_nan_checkpoint_is_refused_by_every_command(env, capsys, tmp_path):
    from trainer.checkpoint import save_checkpoint
    from trainer.config import TrainCfg
    from trainer.model import PoseNet

    m = PoseNet("nano", 2)
    with torch.no_grad():
        next(m.parameters()).fill_(float("nan"))
    p = tmp_path / "nan.pt"
    save_checkpoint(p, m, TrainCfg(model="nano", input_size=(64, 64)), [1, 2], 0, 0)
    for argv in (
        ["export-onnx", "--weights", p, "--out", tmp_path / "m.onnx"],
        [
            "predict",
            "--dataset",
            env["ds"],
            "--split",
            "train_pbr",
            "--weights",
            p,
            "--out",
            tmp_path / "p.csv",
        ],
        ["benchmark", "--weights", p, "--input-size", "64x64", "--runs", "1"],
    ):
        rc, msg = call_main(main, argv, capsys)
        _refused(rc, msg, p, "not finite")
    assert not (tmp_path / "m.onnx").exists() and not (tmp_path / "p.csv").exists()


# --- family 4: images of every mode, bombs and undecodable files ----------------------------------------------


def _png(path, w, h, depth, colour, rows: bytes | None = None):
    """A PNG written by hand: any header (a 12000x12000 one over a few bytes of data) or 16-bit samples."""

    def chunk(t, d):
        return struct.pack(">I", len(d)) + t + d + struct.pack(">I", zlib.crc32(t + d) & 0xFFFFFFFF)

    data = zlib.compress(rows if rows is not None else b"\0" * 16)
    path.write_bytes(
        b"\x89PNG\r\n\x1a\n"
        + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, depth, colour, 0, 0, 0))
        + chunk(b"IDAT", data)
        + chunk(b"IEND", b"")
    )


def _png16(path, a):
    h, w = a.shape[:2]
    rows = b"".join(b"\0" + a[y].astype(">u2").tobytes() for y in range(h))
    _png(path, w, h, 16, 2 if a.ndim == 3 else 0, rows)


RGB = np.array([200, 30, 40], np.uint8)
GREY = 150


def _img_cmyk(p):
    Image.fromarray(np.broadcast_to(RGB, (48, 64, 3)).copy()).convert("CMYK").save(
        p.with_suffix(".jpg"), quality=95
    )
    return p.with_suffix(".jpg"), np.broadcast_to(RGB, (48, 64, 3)), 8


def _img_mode(mode, alpha=False):
    def make(p):
        im = Image.fromarray(np.broadcast_to(RGB, (48, 64, 3)).copy())
        if mode == "L":
            im = Image.fromarray(np.full((48, 64), GREY, np.uint8))
        elif mode == "LA":
            im = Image.fromarray(np.full((48, 64), GREY, np.uint8)).convert("LA")
        elif mode == "RGBA":
            im = im.convert("RGBA")
            im.putalpha(0)  # fully transparent: the colour is kept, the alpha dropped
        elif mode == "P":
            im = im.convert("P", palette=Image.Palette.ADAPTIVE, colors=4)
            if alpha:
                im.info["transparency"] = 0
        im.save(p.with_suffix(".png"))
        exp = (
            np.full((48, 64, 3), GREY, np.uint8) if mode in ("L", "LA") else np.broadcast_to(RGB, (48, 64, 3))
        )
        return p.with_suffix(".png"), exp, 0

    return make


def _img_grey16(p):
    a = np.full((48, 64), GREY * 257, np.uint16)
    _png16(p.with_suffix(".png"), a)
    return p.with_suffix(".png"), np.full((48, 64, 3), GREY, np.uint8), 0


def _img_rgb16(p):
    _png16(p.with_suffix(".png"), np.broadcast_to(RGB.astype(np.uint16) * 257, (48, 64, 3)))
    return p.with_suffix(".png"), np.broadcast_to(RGB, (48, 64, 3)), 0


def _img_int32_tiff(p):
    Image.fromarray(np.full((48, 64), GREY * 257, np.int32)).save(p.with_suffix(".tif"))  # mode I
    return p.with_suffix(".tif"), np.full((48, 64, 3), GREY, np.uint8), 0


def _img_exif_rotated(p):
    a = np.zeros((48, 64, 3), np.uint8)
    a[:, :32] = RGB  # left half coloured
    im = Image.fromarray(a)
    ex = Image.Exif()
    ex[0x0112] = 6  # orientation: the viewer turns it 90 degrees clockwise, so the result is 64 tall, 48 wide
    im.save(p.with_suffix(".jpg"), exif=ex, quality=95)
    exp = np.asarray(Image.fromarray(a).transpose(Image.Transpose.ROTATE_270))
    return p.with_suffix(".jpg"), exp, 8


def _img_strip(p):
    a = np.broadcast_to(RGB, (2000, 1, 3)).copy()  # letterboxed to a single column of the input
    Image.fromarray(a).save(p.with_suffix(".png"))
    return p.with_suffix(".png"), a, 0


def _img_non_utf8_name(p):
    q = p.parent / os.fsdecode(b"\xff\xfe.png")
    Image.fromarray(np.broadcast_to(RGB, (48, 64, 3)).copy()).save(q)
    return q, np.broadcast_to(RGB, (48, 64, 3)), 0


GOOD_IMAGES = {
    "1x2000 strip": _img_strip,
    "non-UTF-8 name": _img_non_utf8_name,
    "cmyk_jpeg": _img_cmyk,
    "L": _img_mode("L"),
    "LA": _img_mode("LA"),
    "P": _img_mode("P"),
    "P_transparency": _img_mode("P", alpha=True),
    "RGBA": _img_mode("RGBA"),
    "I;16 png": _img_grey16,
    "16-bit RGB png": _img_rgb16,
    "I tiff": _img_int32_tiff,
    "exif_orientation": _img_exif_rotated,
}


@pytest.mark.parametrize("case", list(GOOD_IMAGES))
def test_predict_source_converts_every_mode_to_rgb(env, capsys, tmp_path, case):
    src = tmp_path / "src"
    src.mkdir()
    p, expected, tol = GOOD_IMAGES[case](src / "img")
    out = tmp_path / "pred"
    rc, msg = call_main(
        main,
        [
            "predict",
            "--source",
            p,
            "--K",
            "200,200,32,24",
            "--weights",
            env["good"],
            "--out",
            out,
            "--conf",
            "1",
            "--input-size",
            "64x64",
        ],
        capsys,
    )
    assert rc == 0, msg
    assert (out / "predictions.csv").is_file()
    drawn = np.asarray(Image.open(out / f"{p.stem}_pred.png"))  # no detection at conf 1: the image as read
    assert drawn.shape == expected.shape, (drawn.shape, expected.shape)
    d = np.abs(drawn.astype(int) - expected)
    # lossless files exactly; a JPEG within its error (on average: its chroma bleeds across a sharp edge)
    assert (d.max() if tol == 0 else d.mean()) <= tol, (drawn[0, 0], expected[0, 0], d.max(), d.mean())


def _bad_bomb(p):
    _png(p, 12000, 12000, 8, 0)  # a few bytes that would decode to 144 MB
    return "refused before decoding"


def _bad_bomb_huge(p):
    _png(p, 30000, 30000, 8, 0)  # beyond twice Pillow's own limit, where Image.open itself refuses
    return "refused before decoding"


def _bad_text(p):
    p.write_text("not an image\n")
    return "cannot decode"


def _bad_truncated(p):
    Image.fromarray(np.broadcast_to(RGB, (48, 64, 3)).copy()).save(p)
    p.write_bytes(p.read_bytes()[:60])
    return "cannot decode"


def _bad_empty(p):
    p.write_bytes(b"")
    return "empty"


def _bad_float(p):
    Image.fromarray(np.zeros((8, 8), np.float32)).save(p)  # mode F
    return "float"


BAD_IMAGES = {
    "bomb": _bad_bomb,
    "bomb_huge": _bad_bomb_huge,
    "text": _bad_text,
    "truncated": _bad_truncated,
    "empty": _bad_empty,
    "float32": _bad_float,
}


@pytest.mark.parametrize("case", list(BAD_IMAGES))
def test_predict_source_bad_images_are_named(env, capsys, tmp_path, case):
    p = tmp_path / ("img.tif" if case == "float32" else "img.png")
    words = BAD_IMAGES[case](p)
    out = tmp_path / "pred"
    rc, msg = call_main(
        main,
        [
            "predict",
            "--source",
            p,
            "--K",
            "200,200,32,24",
            "--weights",
            env["good"],
            "--out",
            out,
            "--input-size",
            "64x64",
        ],
        capsys,
    )
    _refused(rc, msg, p, words)
    assert not out.exists()


def test_read_rgb_pixel_limit_is_a_parameter(tmp_path):
    from common.errors import UserError
    from trainer.data import read_rgb

    p = tmp_path / "a.png"
    Image.fromarray(np.zeros((40, 50, 3), np.uint8)).save(p)
    assert read_rgb(p).shape == (40, 50, 3)
    with pytest.raises(UserError, match="50x40 pixels, refused before decoding"):
        read_rgb(p, max_pixels=1999)


# --- family 4: BOP numbers the trainer reads ------------------------------------------------------------------


def _edit_json(ds, rel, fn):
    p = ds / rel
    d = json.loads(p.read_text())
    d = fn(d) or d
    p.write_text(json.dumps(d))


def _set(rel, path, value):
    def edit(ds):
        def fn(d):
            node = d
            for k in path[:-1]:
                node = node[k]
            node[path[-1]] = value

        _edit_json(ds, rel, fn)

    return edit


GT, CAM, INFO, MI = (
    "train_pbr/000000/scene_gt.json",
    "train_pbr/000000/scene_camera.json",
    "train_pbr/000000/scene_gt_info.json",
    "models/models_info.json",
)


def _superscript_key(ds):
    for rel in (GT, CAM, INFO):
        _edit_json(ds, rel, lambda d: {("²" if k == "1" else k): v for k, v in d.items()})


def _nan_vertex(ds):
    import trimesh

    p = ds / "models/obj_000001.ply"
    m = trimesh.load(p, process=False, force="mesh")
    v = np.array(m.vertices)
    v[0] = np.nan
    m.vertices = v
    p.write_bytes(trimesh.exchange.ply.export_ply(m, encoding="binary"))


BAD_DATA = [
    # id, edit, file named, key / words named
    ("nan cam_t", _set(GT, ["0", 0, "cam_t_m2c", 0], float("nan")), "scene_gt.json", "cam_t_m2c"),
    ("reflection R", _set(GT, ["0", 0, "cam_R_m2c"], [1, 0, 0, 0, 1, 0, 0, 0, -1]), "scene_gt.json", "det"),
    (
        "sheared R",
        _set(GT, ["0", 0, "cam_R_m2c"], [1, 0.5, 0, 0, 1, 0, 0, 0, 1]),
        "scene_gt.json",
        "orthonormal",
    ),
    (
        "t behind camera",
        _set(GT, ["0", 0, "cam_t_m2c"], [0, 0, -400]),
        "scene_gt.json",
        "in front of the camera",
    ),
    ("t 1e9", _set(GT, ["0", 0, "cam_t_m2c"], [0, 0, 1e9]), "scene_gt.json", "beyond"),
    ("obj_id -3", _set(GT, ["0", 0, "obj_id"], -3), "scene_gt.json", "obj_id"),
    ("fx 0", _set(CAM, ["0", "cam_K"], [0, 0, 64, 0, 200, 48, 0, 0, 1]), "scene_camera.json", "cam_K"),
    (
        "fx 1e300",
        _set(CAM, ["0", "cam_K"], [1e300, 0, 64, 0, 1e300, 48, 0, 0, 1]),
        "scene_camera.json",
        "1e+300",
    ),
    (
        "K singular",
        _set(CAM, ["1", "cam_K"], [200, 0, 64, 0, 200, 48, 0, 0, 0]),
        "scene_camera.json",
        "last row",
    ),
    (  # found where the image is read (train: the data loader; evaluate --weights: predict)
        "principal point off the image",
        _set(CAM, ["0", "cam_K"], [200, 0, 640, 0, 200, 48, 0, 0, 1]),
        "scene_camera.json",
        "inside the 128x96 image",
    ),
    (
        "K last row",
        _set(CAM, ["0", "cam_K"], [200, 0, 64, 0, 200, 48, 0, 1, 1]),
        "scene_camera.json",
        "cam_K",
    ),
    (
        "nan bbox",
        _set(INFO, ["0", 0, "bbox_visib"], [float("nan"), 0, 10, 10]),
        "scene_gt_info.json",
        "bbox_visib",
    ),
    ("short bbox", _set(INFO, ["0", 0, "bbox_visib"], [1, 2, 3]), "scene_gt_info.json", "bbox_visib"),
    ("visib 1.5", _set(INFO, ["0", 0, "visib_fract"], 1.5), "scene_gt_info.json", "visib_fract"),
    ("superscript key", _superscript_key, "scene_gt.json", "²"),
    ("nan diameter", _set(MI, ["1", "diameter"], float("nan")), "models_info.json", "diameter"),
    ("negative diameter", _set(MI, ["1", "diameter"], -5), "models_info.json", "diameter"),
    ("string diameter", _set(MI, ["2", "diameter"], "big"), "models_info.json", "diameter"),
    (
        "missing object",
        lambda ds: _edit_json(ds, MI, lambda d: {k: v for k, v in d.items() if k != "2"}),
        "models_info.json",
        "obj_id 2",
    ),
    (
        "models_info list",
        lambda ds: _edit_json(ds, MI, lambda d: [d]),
        "models_info.json",
        "must be an object",
    ),
    (
        "zero sym axis",
        _set(MI, ["1", "symmetries_continuous"], [{"axis": [0, 0, 0], "offset": [0, 0, 0]}]),
        "models_info.json",
        "symmetries_continuous",
    ),
    ("nan vertex", _nan_vertex, "obj_000001.ply", "not finite"),
]


@pytest.fixture(scope="module")
def bad_datasets(env):
    out = {}
    for case, edit, _, _ in BAD_DATA:
        d = env["root"] / "bad_ds" / case.replace(" ", "_")
        shutil.copytree(env["ds"], d)
        edit(d)
        out[case] = d
    return out


@pytest.mark.parametrize("cmd", ["train", "evaluate"])
@pytest.mark.parametrize("case,edit,fname,words", BAD_DATA, ids=[c[0] for c in BAD_DATA])
def test_bad_bop_numbers_are_named(env, bad_datasets, capsys, tmp_path, case, edit, fname, words, cmd):
    ds = bad_datasets[case]
    before = file_hashes(ds)
    out = tmp_path / "run"
    argv = {
        "train": ["train", "--dataset", ds, "--out", out, "--config", env["cfg"], *TINY],
        "evaluate": [
            "evaluate",
            "--dataset",
            ds,
            "--split",
            "train_pbr",
            "--weights",
            env["good"],
            "--input-size",
            "64x64",
            "--json",
            out / "e.json",
        ],
    }[cmd]
    if cmd == "evaluate":
        out.mkdir()
    rc, msg = call_main(main, argv, capsys)
    _refused(rc, msg, fname, words)
    _untouched(out)
    assert file_hashes(ds) == before


# --- family 6: disks, benchmark sizes, resume, the catch-all ------------------------------------------------------


LONG_OUT = [
    # id, argv ({D} the dataset, {W} the weights, {C} the config, {O} the over-long path, {R} a run folder), flag
    ("train name", ["train", "--dataset", "{D}", "--config", "{C}", "--out", "{O}"], "--out"),
    ("predict csv", ["predict", "--dataset", "{D}", "--weights", "{W}", "--out", "{O}"], "--out"),
    ("evaluate json", ["evaluate", "--dataset", "{D}", "--weights", "{W}", "--json", "{O}"], "--json"),
    ("export-onnx", ["export-onnx", "--weights", "{W}", "--out", "{O}"], "--out"),
    ("train config", ["train", "--dataset", "{D}", "--config", "{O}", "--out", "{R}"], "--config"),
]


@pytest.mark.parametrize("name_too_long", [True, False], ids=["name", "path"])
@pytest.mark.parametrize("case,argv,flag", LONG_OUT, ids=[c[0] for c in LONG_OUT])
def test_an_over_long_path_names_its_flag(env, capsys, tmp_path, case, argv, flag, name_too_long):
    """A file name or path longer than the file system allows (an output, the config) is refused naming the
    flag; nothing is created."""
    long = tmp_path / ("o" * 300) if name_too_long else tmp_path.joinpath(*["oooooooooo"] * 400)
    sub = {"{D}": env["ds"], "{W}": env["good"], "{C}": env["cfg"], "{O}": long, "{R}": tmp_path / "run"}
    before = sorted(tmp_path.iterdir())
    rc, msg = call_main(main, [sub.get(a, a) for a in argv], capsys)
    _refused(rc, msg, flag, "255 bytes" if name_too_long else "for a path")
    assert sorted(tmp_path.iterdir()) == before


def _blocked(root: Path) -> Path:
    """A folder path under a regular file: every write there fails, also as root (chmod does not stop root)."""
    f = root / "a_file"
    f.write_text("x")
    return f / "sub"


def test_writes_under_a_file_are_refused_naming_the_path(env, capsys, tmp_path):
    bad = _blocked(tmp_path)
    cases = [
        ["train", "--dataset", env["ds"], "--out", bad, "--config", env["cfg"], *TINY],
        [
            "predict",
            "--dataset",
            env["ds"],
            "--split",
            "train_pbr",
            "--weights",
            env["good"],
            "--out",
            bad / "p.csv",
        ],
        [
            "predict",
            "--source",
            env["ds"] / "train_pbr/000000/rgb",
            "--K",
            "200,200,64,48",
            "--weights",
            env["good"],
            "--out",
            bad,
        ],
        [
            "evaluate",
            "--dataset",
            env["ds"],
            "--split",
            "train_pbr",
            "--weights",
            env["good"],
            "--json",
            bad / "e.json",
        ],
        ["export-onnx", "--weights", env["good"], "--out", bad / "m.onnx"],
        ["benchmark", "--model", "nano", "--input-size", "64x64", "--runs", "1", "--json", bad / "b.json"],
    ]
    for argv in cases:
        rc, msg = call_main(main, argv, capsys)
        _refused(rc, msg, bad)
        assert msg.count("error:") == 1, msg


def _limited(limit_bytes):
    def pre():
        import resource

        resource.setrlimit(resource.RLIMIT_FSIZE, (limit_bytes, limit_bytes))

    return pre


FULL_DISK = [
    # id, argv ({DS}, {OUT}, {W}, {CFG}), the largest file (RLIMIT_FSIZE: 0 fails the first write, 50 kB lets
    # the YAML and CSV files through and fails the checkpoint), words of the message
    (
        "train_first_write",
        ["train", "--dataset", "{DS}", "--out", "{OUT}", "--config", "{CFG}", *TINY],
        0,
        ["while writing the run files"],
    ),  # (the first write may be a temporary file of a library)
    (
        "train_checkpoint",
        ["train", "--dataset", "{DS}", "--out", "{OUT}", "--config", "{CFG}", *TINY],
        50_000,
        ["last.pt: cannot write the checkpoint", "nothing was written"],
    ),
    # (predict's CSV: in-process below)
]


@pytest.mark.parametrize("case", FULL_DISK, ids=[c[0] for c in FULL_DISK])
def test_full_disk_is_one_line_naming_the_path(env, tmp_path, case):
    _, argv, limit, words = case
    out = tmp_path / "out"
    fill = {"{DS}": env["ds"], "{OUT}": out, "{W}": env["good"], "{CFG}": env["cfg"]}

    def sub(a):
        for k, v in fill.items():
            a = a.replace(k, str(v))
        return a

    r = subprocess.run(
        [sys.executable, "-m", "trainer", *[sub(a) for a in argv]],
        cwd=ROOT,
        capture_output=True,
        text=True,
        preexec_fn=_limited(limit),
        stdin=subprocess.DEVNULL,
        timeout=300,
    )
    err = r.stderr
    assert r.returncode == 2, err[-3000:]
    assert "Traceback" not in err and str(out) in err and all(w in err for w in words), err[-3000:]
    assert len([ln for ln in err.splitlines() if "error:" in ln]) == 1
    assert not Path(f"{out}.csv").exists() and not (out / "last.pt").exists()
    assert not list(out.glob("*.tmp")) if out.is_dir() else True


@pytest.mark.parametrize("size", ["64x64", "32x32", "96x64"])
def test_benchmark_small_input_sizes_work(capsys, tmp_path, size):
    js = tmp_path / "b.json"
    rc, msg = call_main(
        main, ["benchmark", "--model", "nano", "--input-size", size, "--runs", "1", "--json", js], capsys
    )
    assert rc == 0, msg
    res = json.loads(js.read_text())
    assert res["input"] == [int(x) for x in size.split("x")] and 0 < res["postprocess_candidates"] <= 100


@pytest.mark.parametrize(
    "argv,words",
    [
        (["--runs", "0"], "--runs"),
        (["--threads", "-1"], "--threads"),
        (["--input-size", "64x50"], "--input-size"),
    ],
)
def test_benchmark_bad_numbers(capsys, argv, words):
    rc, msg = call_main(
        main, ["benchmark", "--model", "nano", "--input-size", "64x64", "--runs", "1", *argv], capsys
    )
    _refused(rc, msg, words)


@pytest.fixture(scope="module")
def run1(env, tmp_path_factory):
    """A real one-step run (last.pt with the training state)."""
    out = tmp_path_factory.mktemp("run1") / "run"
    assert (
        main([str(a) for a in ["train", "--dataset", env["ds"], "--out", out, "--config", env["cfg"], *TINY]])
        == 0
    )
    return out


def _weights_only(run, dst):
    ck = torch.load(run / "last.pt", weights_only=True)
    for k in ("train_model", "optimizer", "ema_updates", "scaler"):
        ck.pop(k, None)
    torch.save(ck, dst / "last.pt")


def _truncated(run, dst):
    b = (run / "last.pt").read_bytes()
    (dst / "last.pt").write_bytes(b[: len(b) // 3])


def _garbage(run, dst):
    (dst / "last.pt").write_bytes(b"PK\x03\x04" + bytes(range(256)) * 20)


def _bad_optimizer(run, dst):
    ck = torch.load(run / "last.pt", weights_only=True)
    ck["optimizer"] = {"state": {}, "param_groups": []}
    torch.save(ck, dst / "last.pt")


def _nan_train_model(run, dst):
    ck = torch.load(run / "last.pt", weights_only=True)
    k = next(k for k, v in ck["train_model"].items() if v.dtype.is_floating_point)
    ck["train_model"][k] = torch.full_like(ck["train_model"][k], float("nan"))
    torch.save(ck, dst / "last.pt")


def _step_string(run, dst):
    ck = torch.load(run / "last.pt", weights_only=True)
    ck["step"] = "many"
    torch.save(ck, dst / "last.pt")


RESUME = [
    ("weights only", _weights_only, "no training state (missing train_model, optimizer"),
    ("truncated", _truncated, "not a readable"),
    ("garbage", _garbage, "not a readable"),
    ("bad optimizer", _bad_optimizer, "damaged training state"),
    ("nan weights", _nan_train_model, "not finite"),
    ("step string", _step_string, "damaged training state"),
]


@pytest.mark.parametrize("case,make,words", RESUME, ids=[c[0] for c in RESUME])
def test_resume_from_a_damaged_or_weights_only_checkpoint(env, run1, capsys, tmp_path, case, make, words):
    run = tmp_path / "run"
    shutil.copytree(run1, run)
    make(run1, run)
    before = file_hashes(run)
    rc, msg = call_main(
        main,
        ["train", "--dataset", env["ds"], "--out", run, "--config", env["cfg"], *TINY, "--resume"],
        capsys,
    )
    _refused(rc, msg, run / "last.pt", words)
    assert file_hashes(run) == before, "a refused resume changed the run folder"


def test_resume_of_a_good_run_works(env, run1, capsys, tmp_path):
    run = tmp_path / "run"
    shutil.copytree(run1, run)
    rc, msg = call_main(
        main,
        ["train", "--dataset", env["ds"], "--out", run, "--config", env["cfg"], *TINY, "--resume"],
        capsys,
    )
    assert rc == 0 and "resume:" in msg, (
        msg
    )  # the whole training state loaded (the run was already at its end)
    assert torch.load(run / "last.pt", weights_only=True)["step"] == 1


def _ck_edit(env, tmp_path, fn):
    ck = torch.load(env["good"], weights_only=True)
    fn(ck)
    p = tmp_path / "odd.pt"
    torch.save(ck, p)
    return p


@pytest.mark.parametrize(
    "edit,words",
    [
        (lambda ck: ck["config"].pop("input_size"), "config.input_size"),
        (lambda ck: ck["config"].update(input_size=[0, 0]), "config.input_size"),
        (lambda ck: ck.update(obj_ids="12"), "damaged"),
        (lambda ck: ck.update(num_classes=0), "damaged"),
        (lambda ck: ck.update(config=[1, 2]), "damaged"),
    ],
    ids=["no input_size", "zero input_size", "obj_ids string", "no classes", "config list"],
)
def test_odd_checkpoints_for_predict(env, capsys, tmp_path, edit, words):
    p = _ck_edit(env, tmp_path, edit)
    out = tmp_path / "p.csv"
    rc, msg = call_main(
        main,
        ["predict", "--dataset", env["ds"], "--split", "train_pbr", "--weights", p, "--out", out],
        capsys,
    )
    _refused(rc, msg, p, words)
    assert not out.exists()


CATCH_ALL = [
    (
        OSError(errno.ENOSPC, "No space left on device", "/some/where/x.json"),
        ["/some/where/x.json", "No space left"],
    ),
    (
        OSError(errno.EROFS, "Read-only file system", "/ro/a\nb.json"),
        ["Read-only file system", "/ro/a\\nb.json"],
    ),
    (
        UnicodeEncodeError("utf-8", "\udcff", 0, 1, "surrogates not allowed"),
        ["utf-8", "surrogates not allowed"],
    ),
    (RecursionError("maximum recursion depth exceeded"), ["nested too deeply"]),
    (MemoryError(), ["out of memory"]),
]


@pytest.mark.parametrize(
    "exc,words", CATCH_ALL, ids=["ENOSPC", "EROFS-newline", "unicode", "recursion", "memory"]
)
@pytest.mark.parametrize("cmd", ["benchmark", "export-onnx"])
def test_catch_all_is_one_line_naming_the_command(env, capsys, tmp_path, monkeypatch, exc, words, cmd):
    import trainer.infer as ti

    def boom(*a, **kw):
        raise exc

    monkeypatch.setattr(ti, "benchmark" if cmd == "benchmark" else "export_onnx", boom)
    argv = {
        "benchmark": ["benchmark", "--model", "nano", "--input-size", "64x64", "--runs", "1"],
        "export-onnx": ["export-onnx", "--weights", env["good"], "--out", tmp_path / "m.onnx"],
    }[cmd]
    rc, msg = call_main(main, argv, capsys)
    _refused(rc, msg, f"strawberry-pose {cmd}: error:", *words)
    assert len(msg.strip().splitlines()) == 1, msg


def test_a_failed_write_names_its_file_and_leaves_no_half_file(env, capsys, tmp_path, monkeypatch):
    """A write() that fails (a full disk: EFBIG / ENOSPC name no file) is reported with the output's path, and the
    half-written file is removed (in-process: the same path as the subprocess cases, without their start-up)."""
    import trainer.evaluate as te

    def half(path, rows):
        Path(path).write_text("scene_id,im_id")
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(te, "write_predictions_csv", half)
    out = tmp_path / "p.csv"
    rc, msg = call_main(
        main,
        [
            "predict",
            "--dataset",
            env["ds"],
            "--split",
            "train_pbr",
            "--weights",
            env["good"],
            "--input-size",
            "64x64",
            "--out",
            out,
        ],
        capsys,
    )
    _refused(rc, msg, f"{out}: cannot write", "No space left on device")
    assert not out.exists()


THRESHOLDS = [
    (cmd, f, v)
    for cmd in ("predict", "evaluate")
    for f, v in (
        ("--conf", "nan"),
        ("--conf", "-0.1"),
        ("--iou", "inf"),
        ("--iou", "1.5"),
        ("--min-visib", "nan"),
        ("--threads", "100000"),
    )
    if cmd == "evaluate" or f != "--min-visib"
]


@pytest.mark.parametrize("cmd,flag,value", THRESHOLDS, ids=[" ".join(c) for c in THRESHOLDS])
def test_threshold_flags_are_fractions(env, capsys, tmp_path, cmd, flag, value):
    out = tmp_path / "p.csv"
    argv = ["predict", "--out", out] if cmd == "predict" else ["evaluate", "--json", out]
    rc, msg = call_main(
        main,
        [*argv, "--dataset", env["ds"], "--split", "train_pbr", "--weights", env["good"], flag, value],
        capsys,
    )
    _refused(rc, msg, flag)
    assert not out.exists()


def test_a_bad_image_found_by_a_loader_worker_is_one_line(env, capsys, tmp_path):
    """With --workers the image is decoded in a worker process, whose error torch re-raises with the worker's
    traceback as its text: the message is the original one line, naming the image."""
    ds = tmp_path / "ds"
    shutil.copytree(env["ds"], ds)
    bad = ds / "train_pbr/000000/rgb/000001.png"
    bad.write_bytes(b"\x89PNG\r\n\x1a\n garbage")
    out = tmp_path / "run"
    rc, msg = call_main(
        main,
        ["train", "--dataset", ds, "--out", out, "--config", env["cfg"], *TINY, "--workers", "1"],
        capsys,
    )
    _refused(rc, msg, bad, "cannot decode", "data loader worker")
    assert len([ln for ln in msg.splitlines() if "error" in ln]) == 1, msg
