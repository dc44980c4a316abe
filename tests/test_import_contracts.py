"""The layout's import contracts (pyproject.toml, import-linter): the tree keeps them, and a deliberate
violation in a copy of the tree (bpy imported by a spec module; an import cycle made by an import inside a
function) breaks the contract that names it."""

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from cli_runner import ROOT

PACKAGES = ("common", "bop", "models", "materials", "generator", "trainer", "blender_addon")
LINT_IMPORTS = Path(sys.executable).parent / "lint-imports"
NO_BLENDER = "generator.spec and generator.run import no Blender, nor a module that holds it"
NO_CYCLES = "no import cycles between the modules (or subpackages) of any package"
LAYERS = "the generator's layers: the CLI over blender/ over run/ over spec/"
DATA_LAYERS = "the trainer's data: batches over samples over the readers of BOP files (records, objects)"
NO_TORCH = (
    "the trainer's BOP readers and the 6D augmentation import no torch (numpy only: scoring a CSV needs none)"
)

pytestmark = pytest.mark.skipif(
    not LINT_IMPORTS.is_file(), reason="import-linter (the dev extra) not installed"
)


def _copy_tree(dst: Path) -> Path:
    dst.mkdir()
    shutil.copy(ROOT / "pyproject.toml", dst / "pyproject.toml")
    for p in PACKAGES:
        shutil.copytree(ROOT / p, dst / p, ignore=shutil.ignore_patterns("__pycache__"))
    return dst


def _lint(tree: Path) -> subprocess.CompletedProcess:
    """lint-imports over ``tree`` alone: its folder first on the path, no other checkout on it, no cache."""
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME")}
    env["PYTHONPATH"] = str(tree)
    cmd = [str(LINT_IMPORTS), "--config", str(tree / "pyproject.toml"), "--no-cache"]
    return subprocess.run(cmd, cwd=tree, env=env, capture_output=True, text=True)


def _broken(out: str) -> set[str]:
    """The names of the contracts the report lists as BROKEN (a long name wraps onto the next line)."""
    text = " ".join(out.split())
    names = (NO_BLENDER, NO_CYCLES, LAYERS, DATA_LAYERS, NO_TORCH)
    return {n for n in names if f"{n} BROKEN" in text}


@pytest.fixture(scope="module")
def tree(tmp_path_factory) -> Path:
    return _copy_tree(tmp_path_factory.mktemp("contracts") / "src")


def test_the_tree_keeps_every_contract():
    r = _lint(ROOT)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-2000:]
    assert "0 broken" in r.stdout and "KEPT" in r.stdout


def test_the_copy_is_what_is_checked(tree):
    """The unchanged copy passes; the checks below then see the copy's edits, not this checkout."""
    r = _lint(tree)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-2000:]
    probe = subprocess.run(
        [sys.executable, "-c", "import generator.spec; print(generator.spec.__file__)"],
        cwd=tree,
        env={**os.environ, "PYTHONPATH": str(tree)},
        capture_output=True,
        text=True,
    )
    assert Path(probe.stdout.strip()).resolve().is_relative_to(tree.resolve()), probe.stdout + probe.stderr


def test_bpy_in_a_spec_module_breaks_the_no_blender_contract(tmp_path):
    t = _copy_tree(tmp_path / "src")
    f = t / "generator" / "spec" / "camera_sampling.py"
    f.write_text(f.read_text() + "\n\ndef _build():\n    import bpy  # noqa: F401\n")
    r = _lint(t)
    assert r.returncode != 0
    assert _broken(r.stdout) == {NO_BLENDER}, r.stdout[-3000:]
    assert "generator.spec.camera_sampling -> bpy" in r.stdout


def test_a_run_module_reaching_the_blender_layer_breaks_three_contracts(tmp_path):
    """An import of generator.blender from run/ (even inside a function) is a Blender import, an upward
    import across the generator's layers and a cycle between the subpackages (blender/ imports run/)."""
    t = _copy_tree(tmp_path / "src")
    f = t / "generator" / "run" / "plan.py"
    f.write_text(
        f.read_text()
        + "\n\ndef _render():\n    from ..blender.scene_stages import render_scene  # noqa: F401\n"
    )
    r = _lint(t)
    assert r.returncode != 0
    assert _broken(r.stdout) == {NO_BLENDER, LAYERS, NO_CYCLES}, r.stdout[-3000:]


def test_a_deferred_import_that_closes_a_cycle_breaks_the_acyclic_contract(tmp_path):
    """config is imported by scene_spec; config importing scene_spec back, inside a function, is a cycle."""
    t = _copy_tree(tmp_path / "src")
    f = t / "generator" / "spec" / "config.py"
    f.write_text(f.read_text() + "\n\ndef _kinds():\n    from .scene_spec import SceneSpec  # noqa: F401\n")
    r = _lint(t)
    assert r.returncode != 0
    assert _broken(r.stdout) == {NO_CYCLES}, r.stdout[-3000:]
    assert "generator.spec" in r.stdout.split("Broken contracts", 1)[1]


@pytest.mark.parametrize(
    "module, line, broken",
    [
        ("objects", "import torch  # noqa: F401", {NO_TORCH}),
        # the samples module holds torch (as_tensors), so a reader reaching it also reaches torch
        ("records", "from .samples import letterbox  # noqa: F401", {DATA_LAYERS, NO_TORCH}),
    ],
)
def test_torch_or_the_samples_in_a_trainer_reader_breaks_the_data_contracts(tmp_path, module, line, broken):
    """The BOP readers of trainer/data/ are numpy only and know nothing of samples or batches: an import of torch,
    or of the samples module (inside a function), breaks the contracts that say so."""
    t = _copy_tree(tmp_path / "src")
    f = t / "trainer" / "data" / f"{module}.py"
    f.write_text(f.read_text() + f"\n\ndef _probe():\n    {line}\n")
    r = _lint(t)
    assert r.returncode != 0
    assert _broken(r.stdout) == broken, r.stdout[-3000:]
