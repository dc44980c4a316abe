"""Ultralytics' own code reads `strawberry-bop export yolo`'s datasets: its dataset check and loader find every
image and label with none missing or corrupt, and `yolo train` runs one epoch on CPU from each task's model YAML.

Skipped where ``ultralytics`` is not installed (the CI step ``.ci/ultralytics`` installs it with a matched torch
and torchvision in a venv of its own, and fails on a skip). Ultralytics runs in a subprocess with the offline
settings of docs/exports.md: ``YOLO_OFFLINE=1`` (no online checks), ``YOLO_AUTOINSTALL=0`` (no pip), its settings
in a temporary ``YOLO_CONFIG_DIR``, a model from its YAML (no weights download) and ``plots=False`` (the plots
fetch a font).
"""

import importlib.util
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from cli_runner import checkout_env, run_main

pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(
        importlib.util.find_spec("ultralytics") is None, reason="ultralytics is not installed"
    ),
]

TASKS = ("detect", "segment", "pose")
MODELS = {"detect": "yolo11n.yaml", "segment": "yolo11n-seg.yaml", "pose": "yolo11n-pose.yaml"}

CHECK = r"""
import json, sys
from pathlib import Path
from ultralytics.data import YOLODataset
from ultralytics.data.utils import check_det_dataset, load_dataset_cache_file
out = {}
for task, yaml_path in json.loads(sys.argv[1]).items():
    data = check_det_dataset(yaml_path, autodownload=False)
    for subset in ("train", "val"):
        ds = YOLODataset(img_path=data[subset], data=data, task=task, imgsz=320, augment=False)
        nf, nm, ne, nc, n = load_dataset_cache_file(Path(ds.label_files[0]).parent.with_suffix(".cache"))["results"]
        out[f"{task}/{subset}"] = {
            "found": nf, "missing": nm, "empty": ne, "corrupt": nc, "images": len(ds.labels),
            "instances": sum(len(lb["cls"]) for lb in ds.labels), "nc": data["nc"],
            "kpt": list(ds.labels[0]["keypoints"].shape[1:]) if task == "pose" else None,
        }
print("RESULT " + json.dumps(out))
"""


def ultralytics_env(tmp: Path) -> dict:
    env = checkout_env()
    env.update(YOLO_OFFLINE="1", YOLO_AUTOINSTALL="0", YOLO_CONFIG_DIR=str(tmp / "yolo_config"))
    return env


@pytest.fixture(scope="module")
def exports(labels_field_ds, tmp_path_factory) -> dict[str, Path]:
    base = tmp_path_factory.mktemp("yolo")
    res = {}
    for task in TASKS:
        r = run_main("bop", ["export", "yolo", labels_field_ds, "--out", base / task, "--task", task])
        assert r.returncode == 0, r.stdout + r.stderr
        res[task] = base / task
    return res


def _lines(out: Path, subset: str) -> int:
    return sum(len(f.read_text().splitlines()) for f in (out / "labels" / subset).glob("*.txt"))


def test_ultralytics_dataset_check_and_loader_read_every_label(exports, tmp_path):
    arg = json.dumps({t: str(p / "data.yaml") for t, p in exports.items()})
    r = subprocess.run(
        [sys.executable, "-c", CHECK, arg],
        capture_output=True,
        text=True,
        env=ultralytics_env(tmp_path),
        timeout=600,
    )
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    res = json.loads(next(ln for ln in r.stdout.splitlines() if ln.startswith("RESULT "))[7:])
    for task, out in exports.items():
        for subset in ("train", "val"):
            got = res[f"{task}/{subset}"]
            n_img = len(list((out / "images" / subset).iterdir()))
            assert got["missing"] == 0 and got["corrupt"] == 0, (task, subset, got)
            assert got["found"] == got["images"] == n_img and got["instances"] == _lines(out, subset) > 0
            assert got["nc"] == 1
    assert res["pose/train"]["kpt"] == [5, 3]


def _torchvision_loads(env) -> bool:
    r = subprocess.run(
        [sys.executable, "-c", "import torchvision"], capture_output=True, env=env, timeout=300
    )
    return r.returncode == 0


@pytest.mark.parametrize("task", TASKS)
def test_yolo_train_runs_one_epoch_on_cpu_offline(task, exports, tmp_path):
    env = ultralytics_env(tmp_path)
    if not _torchvision_loads(env):
        pytest.skip(
            "torchvision does not load beside this torch (PyPI's torchvision is built for PyPI's CUDA torch; "
            ".ci/ultralytics installs a matched pair in a venv of its own, docs/exports.md)"
        )
    yolo = Path(sys.executable).with_name("yolo")
    args = [
        "train", f"model={MODELS[task]}", f"data={exports[task] / 'data.yaml'}", "epochs=1", "imgsz=320",
        "device=cpu", "workers=0", "batch=2", "plots=False", f"project={tmp_path / 'runs'}", "name=run",
        "exist_ok=True",
    ]  # fmt: skip
    r = subprocess.run([str(yolo), *args], capture_output=True, text=True, env=env, timeout=900, cwd=tmp_path)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    run = tmp_path / "runs" / "run"
    assert (run / "weights" / "last.pt").is_file()
    assert "results.csv" in os.listdir(run)
