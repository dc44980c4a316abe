"""`make train-demo` end to end, smaller (one view a scene: 2 training images, the demo's 300 steps): the commands a newcomer runs first
must not break unseen (the GPU script's dry run is tests/test_gpu_script.py: a file of its own, so the two
slow runs go to different test workers)."""

import json
import re
import shutil
import subprocess
import sys

import pytest
from cli_runner import checkout_env

pytest.importorskip("torch")
pytest.importorskip("bpy")

from cli_runner import ROOT


@pytest.mark.slow
@pytest.mark.recipe
@pytest.mark.skipif(shutil.which("make") is None, reason="needs make")
def test_train_demo_detects_berries_and_writes_its_files(tmp_path):
    demo = tmp_path / "demo"
    args = ["make", "-C", str(ROOT), "train-demo", "DEMO_DEPS=", f"DEMO_PY={sys.executable}", f"DEMO={demo}"]
    p = subprocess.run(
        [*args, "DEMO_VIEWS=1", "DEMO_EPOCHS=300"],
        env=checkout_env(),
        capture_output=True,
        text=True,
        timeout=1200,
    )
    assert p.returncode == 0, p.stdout[-3000:] + p.stderr[-3000:]
    out = p.stdout + p.stderr
    run = demo / "run"
    for f in ("last.pt", "best.pt", "loss_curve.csv", "loss_curve.png", "results.csv", "train_summary.json"):
        assert (run / f).is_file(), f
    summary = json.loads((run / "train_summary.json").read_text())
    assert summary["steps"] == 300 and summary["last_loss"] < 0.6 * summary["first_loss"]
    ev = json.loads((run / "eval_train.json").read_text())
    assert ev["images"] == 2 and ev["estimates_considered"] > 0  # it detects berries on its training images
    assert ev["adds_recall"][4] > 0, ev["adds_recall"]  # and some of them within 0.5 d
    assert json.loads((run / "eval_test.json").read_text())["images"] == 1
    drawn = sorted((demo / "pred_train").glob("*_pred.png")) + sorted((demo / "pred_test").glob("*_pred.png"))
    assert len(drawn) == 2
    n = [int(m) for m in re.findall(r"wrote (\d+) detections for 1 images", out)]
    assert len(n) == 2 and n[0] > 0, out[-2000:]  # the training images' drawings have boxes on them
    assert "split: train_pbr (the only split" in out and "split: test (the only split" in out
    assert re.search(r"threads: \d+ torch CPU thread", out)
    assert re.search(r"epoch 300/300 step 300/300: loss [\d.]+ \(add", out), out[-2000:]
