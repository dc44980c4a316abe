"""benchmarks/gpu_train_s.sh in its CPU dry mode (DRY=1: a few steps of the whole chain), so the GPU run does not
break unseen."""

import json
import subprocess
import sys

import pytest
from cli_runner import checkout_env

pytest.importorskip("torch")
pytest.importorskip("bpy")

from cli_runner import ROOT


@pytest.mark.slow
@pytest.mark.recipe
def test_gpu_script_runs_end_to_end_on_the_cpu_in_dry_mode(tmp_path):
    out = tmp_path / "gpu"
    env = checkout_env() | {"DRY": "1", "OUT": str(out), "PY": sys.executable}
    p = subprocess.run(
        ["bash", str(ROOT / "benchmarks" / "gpu_train_s.sh")],
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert p.returncode == 0, p.stdout[-3000:] + p.stderr[-3000:]
    fig = json.loads((out / "figures.json").read_text())
    assert fig["steps"] == 3 and fig["gpu"].startswith("dry run")
    assert fig["forward_ms"] > 0 and len(fig["adds_recall"]) == 5
    ck_cfg = json.loads((out / "run_s" / "train_summary.json").read_text())
    assert ck_cfg["device"] == "cpu" and (out / "run_s" / "best.pt").is_file()
