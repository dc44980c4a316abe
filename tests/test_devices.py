"""render.device: the selection logic (pure, no GPU needed) and what this machine's Cycles reports."""

import subprocess
import sys

import pytest
from cli_runner import ROOT, generate_run

from common.errors import UserError
from generator.spec.render_device import choose_device

pytestmark = pytest.mark.slow  # renders, installs or signals real processes: `make test` only


TINY = ROOT / "tests" / "data" / "tiny.yaml"
NONE = {"CUDA": [], "OPTIX": [], "HIP": [], "METAL": [], "ONEAPI": []}


def test_auto_prefers_optix_then_cuda_then_others_else_cpu():
    assert choose_device("auto", NONE) == "CPU"
    assert choose_device("auto", {}) == "CPU"
    nv = dict(NONE, CUDA=["NVIDIA H100"], OPTIX=["NVIDIA H100"])
    assert choose_device("auto", nv) == "OPTIX"
    assert choose_device("auto", dict(NONE, CUDA=["GTX 1080"])) == "CUDA"
    assert choose_device("auto", dict(NONE, HIP=["RX 7900"], ONEAPI=["Arc A770"])) == "HIP"
    assert choose_device("auto", dict(NONE, ONEAPI=["Arc A770"])) == "ONEAPI"
    assert choose_device("auto", dict(NONE, METAL=["Apple M2"])) == "METAL"


def test_named_backends():
    nv = dict(NONE, CUDA=["NVIDIA H100"], OPTIX=["NVIDIA H100"])
    assert choose_device("cuda", nv) == "CUDA"
    assert choose_device("OPTIX", nv) == "OPTIX"
    assert choose_device("cpu", nv) == "CPU"
    with pytest.raises(
        UserError,
        match=r"render.device: hip was asked for, but Cycles finds no HIP device.*"
        r"found: cuda \(NVIDIA H100\), optix \(NVIDIA H100\)",
    ):
        choose_device("hip", nv)
    with pytest.raises(UserError, match=r"no OptiX device on this machine \(GPU backends found: none\)"):
        choose_device("optix", NONE)
    with pytest.raises(UserError, match="must be one of auto, cpu, cuda"):
        choose_device("vulkan", NONE)


def _cycles_reports_gpu() -> bool:
    code = (
        "from generator.blender.devices import cycles_devices; import sys; "
        "sys.exit(1 if any(cycles_devices().values()) else 0)"
    )
    return subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True).returncode == 1


def test_on_this_machine(tmp_path):
    """auto falls back to the CPU here; a named backend that is absent stops before anything is written."""
    if _cycles_reports_gpu():
        pytest.skip("this machine has a GPU backend")
    r = generate_run(TINY, tmp_path / "o", "--set", "render.device=cuda")
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert "render.device: cuda was asked for, but Cycles finds no CUDA device" in r.stderr, r.stderr
    assert not (tmp_path / "o").exists()
    code = (
        "import bpy; from generator.blender.devices import apply_render_device; "
        "s = bpy.context.scene; s.render.engine = 'CYCLES'; print('->', apply_render_device(s, 'auto'), "
        "s.cycles.device)"
    )
    r = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert "render device: CPU (auto: Cycles reports no GPU backend)" in r.stdout
    assert "-> CPU CPU" in r.stdout
    assert "initialization failed" not in r.stdout  # CUEW/HIPEW probe warnings are filtered


def test_no_gpu_probe_warnings_on_any_cycles_path(tmp_path):
    """preview-assets sets up Cycles without the generator's device choice: still no CUEW/HIPEW lines."""
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "generator",
            "preview-assets",
            "--out",
            str(tmp_path / "p.png"),
            "--resolution",
            "64x36",
            "--samples",
            "1",
        ],
        cwd=ROOT,
        capture_output=True,
        text=True,
    )
    assert r.returncode == 0, r.stderr[-2000:]
    assert "initialization failed" not in r.stdout + r.stderr
