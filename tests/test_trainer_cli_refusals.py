"""`strawberry-pose` refuses bad checkpoints, prediction files, loss keys, input sizes, K files and a
non-empty --out: table-driven.

Each case runs the CLI and asserts exit code 2, a message naming the offending file / flag, no traceback,
and (for refusals) that every pre-existing file is byte-identical (sha256) afterwards.
"""

import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from cli_runner import call_main, file_hashes

torch = pytest.importorskip("torch")

from trainer_cases import dataset_and_checkpoint  # noqa: E402

from trainer.cli import main  # noqa: E402


@pytest.fixture(scope="module")
def env(tmp_path_factory):
    return dataset_and_checkpoint(tmp_path_factory.mktemp("hostile"), (128, 96))


class Evil:
    """A pickle that, when loaded without weights_only, creates the file ``marker``."""

    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        return (exec, (f"open({self.marker!r}, 'w').close()",))


def _bad_checkpoints(root: Path, good: Path) -> dict:
    d = root / "bad_ck"
    d.mkdir(exist_ok=True)
    out = {}
    out["empty"] = d / "empty.pt"
    out["empty"].write_bytes(b"")
    out["truncated"] = d / "truncated.pt"
    out["truncated"].write_bytes(good.read_bytes()[: good.stat().st_size // 2])
    out["garbage"] = d / "garbage.pt"
    out["garbage"].write_bytes(np.random.default_rng(0).integers(0, 256, 5000, dtype=np.uint8).tobytes())
    out["not_ours"] = d / "not_ours.pt"
    torch.save({"weights": torch.zeros(3)}, out["not_ours"])
    out["missing"] = d / "missing.pt"
    out["evil"] = d / "evil.pt"
    torch.save(
        {"model": Evil(d / "PWNED"), "size": "nano", "num_classes": 1, "config": {}, "obj_ids": [1]},
        out["evil"],
    )
    return out


def test_crafted_pickle_would_run_code_but_is_refused(env, capsys):
    bad = _bad_checkpoints(env["root"], env["good"])
    marker = env["root"] / "bad_ck" / "PWNED"
    # the payload is real: an unsafe load executes it (this is what weights_only prevents)
    torch.load(bad["evil"], weights_only=False)
    assert marker.exists()
    marker.unlink()
    for argv in (
        ["export-onnx", "--weights", bad["evil"], "--out", env["root"] / "x.onnx"],
        [
            "predict",
            "--dataset",
            env["ds"],
            "--split",
            "train_pbr",
            "--weights",
            bad["evil"],
            "--out",
            env["root"] / "p.csv",
        ],
        ["evaluate", "--dataset", env["ds"], "--split", "train_pbr", "--weights", bad["evil"]],
    ):
        rc, msg = call_main(main, argv, capsys)
        assert rc == 2, msg
        assert str(bad["evil"]) in msg and "weights_only" in msg
        assert "Traceback" not in msg
        assert not marker.exists()
    assert not (env["root"] / "x.onnx").exists() and not (env["root"] / "p.csv").exists()


@pytest.mark.parametrize(
    "kind,words",
    [
        ("empty", "empty"),
        ("truncated", "not a readable"),
        ("garbage", "not a readable"),
        ("not_ours", "not a strawberry-pose"),
        ("missing", "does not exist"),
    ],
)
@pytest.mark.parametrize("cmd", ["export-onnx", "predict", "evaluate", "benchmark"])
def test_bad_checkpoints(env, capsys, kind, words, cmd):
    bad = _bad_checkpoints(env["root"], env["good"])
    p = bad[kind]
    out = env["root"] / f"out_{kind}_{cmd}"
    argv = {
        "export-onnx": ["export-onnx", "--weights", p, "--out", out],
        "predict": ["predict", "--dataset", env["ds"], "--split", "train_pbr", "--weights", p, "--out", out],
        "evaluate": ["evaluate", "--dataset", env["ds"], "--split", "train_pbr", "--weights", p],
        "benchmark": ["benchmark", "--weights", p, "--input-size", "128x96", "--runs", "1"],
    }[cmd]
    rc, msg = call_main(main, argv, capsys)
    assert rc == 2, msg
    assert str(p) in msg and words in msg, msg
    assert "Traceback" not in msg
    assert not out.exists()


def _bad_csv_rows(g):
    R = " ".join(f"{x:.8f}" for x in np.eye(3).ravel())
    return {
        "all-zero rotation": ("0,0,1,0.9,0 0 0 0 0 0 0 0 0,1 2 400,0.1", "orthonormal"),
        "reflection": ("0,0,1,0.9,1 0 0 0 1 0 0 0 -1,1 2 400,0.1", "det"),
        "not orthonormal": ("0,0,1,0.9,1 0 0 0 2 0 0 0 1,1 2 400,0.1", "orthonormal"),
        "nan translation": (f"0,0,1,0.9,{R},nan 2 400,0.1", "non-finite"),
        "inf score": (f"0,0,1,inf,{R},1 2 400,0.1", "finite"),
        "short row": (f"0,0,1,0.9,{R}", "7 comma-separated"),
        "eight numbers in R": ("0,0,1,0.9,1 0 0 0 1 0 0 0,1 2 400,0.1", "9 space-separated"),
        "non-integer obj_id": (f"0,0,one,0.9,{R},1 2 400,0.1", "obj_id must be an integer"),
    }


@pytest.mark.parametrize("case", list(_bad_csv_rows(None)))
def test_bad_predictions_csv_named_by_line(env, capsys, case, tmp_path):
    row, words = _bad_csv_rows(None)[case]
    R = " ".join(f"{x:.8f}" for x in np.eye(3).ravel())
    p = tmp_path / "preds.csv"
    p.write_text(f"scene_id,im_id,obj_id,score,R,t,time\n0,0,1,0.5,{R},0 0 400,0.1\n{row}\n")
    rc, msg = call_main(
        main, ["evaluate", "--dataset", env["ds"], "--split", "train_pbr", "--predictions", p], capsys
    )
    assert rc == 2, msg
    assert f"{p}: line 3" in msg and words in msg, msg
    assert "Traceback" not in msg


def _gt_row(ds: Path, scene: int, im: int, gi: int, obj_id=None) -> str:
    """A predictions row that is the ground truth itself (obj_id replaced when given)."""
    import json

    g = json.loads((ds / "train_pbr" / f"{scene:06d}" / "scene_gt.json").read_text())[str(im)][gi]
    R, t = " ".join(map(str, g["cam_R_m2c"])), " ".join(map(str, g["cam_t_m2c"]))
    return f"{scene},{im},{g['obj_id'] if obj_id is None else obj_id},0.9,{R},{t},0.1"


UNMATCHED = {
    # id: rows naming what the dataset lacks (the fixture: scene 0, images 0 and 1, objects 1 and 2), words
    "no such scene": (
        lambda ds: [_gt_row(ds, 0, 0, 0).replace("0,", "7,", 1)],
        "scene 7 image 0 obj 1 (no such image)",
    ),
    "no such image": (lambda ds: [_gt_row(ds, 0, 0, 0).replace("0,0,", "0,5,", 1)], "scene 0 image 5"),
    "no such object": (lambda ds: [_gt_row(ds, 0, 0, 0, obj_id=9)], "obj 9 (no such object)"),
    "seven of them": (
        lambda ds: [_gt_row(ds, 0, 0, 0).replace("0,0,", f"0,{i},", 1) for i in range(10, 17)],
        "7 of 7 prediction rows",
    ),
}


@pytest.mark.parametrize("case", list(UNMATCHED))
def test_evaluate_rows_that_match_nothing_are_counted(env, capsys, case, tmp_path):
    """Rows naming no image or object of the dataset: one warning line with the first keys and the count in
    the JSON; with --strict exit 2 and no --json written."""
    import json

    rows, words = UNMATCHED[case]
    p = tmp_path / "preds.csv"
    p.write_text("scene_id,im_id,obj_id,score,R,t,time\n" + "\n".join(rows(env["ds"])) + "\n")
    js = tmp_path / "res.json"
    argv = ["evaluate", "--dataset", env["ds"], "--predictions", p, "--json", js]
    rc, msg = call_main(main, argv, capsys)
    assert rc == 0 and "Traceback" not in msg, msg
    assert (
        "evaluate: warning:" in msg and "match no image or object of the dataset" in msg and words in msg
    ), msg
    assert json.loads(js.read_text())["unmatched_rows"]["n"] == len(rows(env["ds"]))
    js.unlink()
    rc, msg = call_main(main, [*argv, "--strict"], capsys)
    assert rc == 2 and "Traceback" not in msg, msg
    assert f"{p}:" in msg and words in msg and "--strict" in msg, msg
    assert not js.exists(), "a refused evaluation writes no --json"


def test_evaluate_rows_of_the_dataset_are_not_unmatched(env, capsys, tmp_path):
    """Negative control: the ground truths as predictions, and one more row (obj 2 in image 0 at the pose of obj
    1: a false positive, not a row that matches nothing), give no warning and pass --strict, every target hit."""
    import json

    p = tmp_path / "preds.csv"
    rows = [_gt_row(env["ds"], 0, im, gi) for im in (0, 1) for gi in (0, 1)] + [
        _gt_row(env["ds"], 0, 0, 0, obj_id=2)
    ]
    p.write_text("scene_id,im_id,obj_id,score,R,t,time\n" + "\n".join(rows) + "\n")
    js = tmp_path / "res.json"
    rc, msg = call_main(
        main, ["evaluate", "--dataset", env["ds"], "--predictions", p, "--json", js, "--strict"], capsys
    )
    assert rc == 0 and "warning" not in msg and "Traceback" not in msg, msg
    res = json.loads(js.read_text())
    assert res["unmatched_rows"] == {"n": 0, "examples": []} and res["matched"] == res["ground_truths"] > 0


def test_all_zero_rotation_is_never_a_hit():
    """Even bypassing the reader, an all-zero 'rotation' cannot be scored: the reader's check is the gate."""
    from bop.results import check_rotation

    with pytest.raises(ValueError, match="det|orthonormal"):
        check_rotation(np.zeros((3, 3)))


def test_train_refuses_non_empty_out(env, capsys):
    out = env["root"] / "run_existing"
    out.mkdir()
    shutil.copy(env["good"], out / "last.pt")
    (out / "notes.txt").write_text("mine")
    before = file_hashes(out)
    for argv, words in (
        (["train", "--dataset", env["ds"], "--out", out, "--max-steps", "1"], "not empty"),
        (["train", "--dataset", env["ds"], "--out", out / "notes.txt", "--max-steps", "1"], "is a file"),
        (["train", "--dataset", env["ds"], "--out", env["root"] / "fresh", "--resume"], "nothing to resume"),
        (
            ["train", "--dataset", env["ds"], "--out", env["root"] / "fresh2", "--input-size", "100x96"],
            "multiple of 32",
        ),
        (["train", "--dataset", env["ds"], "--out", env["root"] / "fresh3", "--device", "tpu"], "--device"),
    ):
        rc, msg = call_main(main, argv, capsys)
        assert rc == 2, msg
        assert words in msg and "Traceback" not in msg, msg
    assert file_hashes(out) == before
    assert not (env["root"] / "fresh2").exists() or not any((env["root"] / "fresh2").iterdir())


@pytest.mark.parametrize(
    "loss,words",
    [
        ("{iou: -1x}", "iou must be a finite number"),
        ("{variant: 1}", "loss.variant: this key was removed"),
        ("{rot: -2}", "rot must be a finite number >= 0"),
        ("{ard: .nan}", "ard must be a finite number"),
        ("{axis: true}", "axis must be a finite number"),
        ("{oks_sigma: 0}", "oks_sigma must be > 0"),
        ("{symmetric_rot: 3}", "symmetric_rot must be true or false"),
        ("{rott: 1}", "allowed keys"),
    ],
)
def test_bad_loss_keys_are_named_with_the_file(env, capsys, tmp_path, loss, words):
    """A loss weight that is not a number >= 0 was passed on into the loss and ended in a torch traceback."""
    cfg = tmp_path / "t.yaml"
    cfg.write_text(f"epochs: 1\nloss: {loss}\n")
    out = tmp_path / "run"
    rc, msg = call_main(
        main, ["train", "--dataset", env["ds"], "--out", out, "--config", cfg, "--max-steps", "1"], capsys
    )
    assert rc == 2, msg
    assert str(cfg) in msg and words in msg and "Traceback" not in msg, msg
    assert not out.exists() or not any(out.iterdir())


@pytest.mark.parametrize("size", ["641x480", "0x0", "-32x32", "abc", "32x99999"])
@pytest.mark.parametrize("cmd", ["export-onnx", "predict"])
def test_odd_input_sizes(env, capsys, size, cmd):
    out = env["root"] / f"odd_{cmd}"
    argv = {
        "export-onnx": ["export-onnx", "--weights", env["good"], "--out", out, "--input-size", size],
        "predict": [
            "predict",
            "--dataset",
            env["ds"],
            "--split",
            "train_pbr",
            "--weights",
            env["good"],
            "--out",
            out,
            "--input-size",
            size,
        ],
    }[cmd]
    rc, msg = call_main(main, argv, capsys)
    assert rc == 2, msg
    assert "--input-size" in msg and "Traceback" not in msg, msg
    assert not out.exists()


def test_predict_missing_images_is_an_error(env, capsys, tmp_path):
    ds = tmp_path / "ds"
    shutil.copytree(env["ds"], ds)
    gone = ds / "train_pbr/000000/rgb/000001.png"
    gone.unlink()
    out = tmp_path / "p.csv"
    rc, msg = call_main(
        main,
        ["predict", "--dataset", ds, "--split", "train_pbr", "--weights", env["good"], "--out", out],
        capsys,
    )
    assert rc == 2, msg
    assert "000001" in msg and "missing" in msg and "Traceback" not in msg
    assert not out.exists()
    # a damaged image is named too
    (ds / "train_pbr/000000/rgb/000001.png").write_bytes(b"not a png")
    rc, msg = call_main(
        main,
        ["predict", "--dataset", ds, "--split", "train_pbr", "--weights", env["good"], "--out", out],
        capsys,
    )
    assert rc == 2 and "000001.png" in msg and "cannot decode" in msg and "Traceback" not in msg, msg
    assert not out.exists()


@pytest.mark.parametrize(
    "K,words",
    [
        ("1,2,3", "9 row-major"),
        ("nope", "no such file"),
        ("0,100,10,10", "positive"),
        ("nan,100,10,10", "finite"),
    ],
)
def test_predict_source_bad_K(env, capsys, tmp_path, K, words):
    rc, msg = call_main(
        main,
        [
            "predict",
            "--source",
            env["ds"] / "train_pbr/000000/rgb",
            "--K",
            K,
            "--weights",
            env["good"],
            "--out",
            tmp_path / "o",
        ],
        capsys,
    )
    assert rc == 2 and "--K" in msg and words in msg and "Traceback" not in msg, msg
    assert not (tmp_path / "o").exists()


def test_real_cli_exit_code_and_no_traceback(env, tmp_path):
    p = tmp_path / "empty.pt"
    p.write_bytes(b"")
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "trainer",
            "export-onnx",
            "--weights",
            str(p),
            "--out",
            str(tmp_path / "m.onnx"),
        ],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=Path(__file__).parent.parent,
    )
    assert r.returncode == 2, r.stderr
    assert str(p) in r.stderr and "Traceback" not in r.stderr
