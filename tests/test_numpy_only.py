"""The modules that Blender's bundled Python loads (the add-on) import only numpy at import time.

Run in a subprocess where scipy, trimesh, imageio, PIL, yaml, pydantic and torch cannot be imported, as in a
stock Blender; the geometry and model writing that the add-on uses must work there.
"""

import subprocess
import sys

import pytest
from cli_runner import ROOT

pytestmark = pytest.mark.blender  # blender_addon.core is among the modules: the add-on's package imports bpy

BLOCKED = ("scipy", "trimesh", "imageio", "PIL", "yaml", "pydantic", "torch", "pycocotools", "matplotlib")
MODULES = (
    "common",
    "common.errors",
    "bop",
    "bop.io",
    "bop.ply",
    "bop.model_info",
    "bop.raster",
    "bop.annotate",
    "bop.targets",
    "models",
    "models.strawberry",
    "models.deform",
    "models.export",
    "models.plant",
    "materials.palette",
    "materials.backgrounds",
    "blender_addon.core",
)

SCRIPT = f"""
import importlib.abc, sys
BLOCKED = {BLOCKED!r}
class Block(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in BLOCKED:
            raise ImportError(f"blocked for this test: {{name}}")
sys.meta_path.insert(0, Block())
for m in {MODULES!r}:
    importlib.import_module(m)
leaked = sorted(n for n in sys.modules if n.split(".")[0] in BLOCKED)
assert not leaked, leaked
import numpy as np, tempfile, pathlib
from models.strawberry import EVAL_RES, build_strawberry, canonical_params
from models.export import models_info_entry, write_ply
from bop.raster import render_depth
m = build_strawberry(canonical_params("conic"), EVAL_RES)
e = models_info_entry(m.vertices)
assert 30 < e["diameter"] < 70, e
d = render_depth(m.vertices, m.faces, np.eye(3), np.array([0, 0, 300.0]),
                 np.array([[500.0, 0, 32], [0, 500.0, 24], [0, 0, 1]]), 64, 48)
assert (d > 0).sum() > 100
with tempfile.TemporaryDirectory() as t:
    write_ply(pathlib.Path(t) / "obj_000001.ply", m)
    assert (pathlib.Path(t) / "obj_000001.ply").stat().st_size > 1000
print("ok")
"""


def test_blender_side_modules_import_with_numpy_only():
    r = subprocess.run([sys.executable, "-c", SCRIPT], cwd=ROOT, capture_output=True, text=True)
    assert r.returncode == 0 and r.stdout.strip().endswith("ok"), r.stdout[-2000:] + r.stderr[-3000:]


# The bpy-free packages, every module of them (found by walking the packages, so a new module is covered),
# and the pure modules of models/ and materials/: they import with Blender's modules unimportable.
NO_BLENDER_PACKAGES = (
    "common",
    "bop",
    "generator.spec",
    "generator.run",
    "models.strawberry",
    "models.plant",
)
NO_BLENDER_MODULES = (
    "generator.overrides",
    "models.deform",
    "models.export",
    "materials.palette",
    "materials.backgrounds",
)

NO_BLENDER_SCRIPT = f"""
import importlib, importlib.abc, pkgutil, sys
class Block(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in ("bpy", "mathutils", "bmesh"):
            raise ImportError(f"blocked for this test: {{name}}")
sys.meta_path.insert(0, Block())
names = list({NO_BLENDER_MODULES!r})
for pkg in {NO_BLENDER_PACKAGES!r}:
    p = importlib.import_module(pkg)
    names += [pkg] + [m.name for m in pkgutil.walk_packages(p.__path__, pkg + ".")]
for n in names:
    importlib.import_module(n)
print(len(names), "ok")
"""


def test_bpy_free_packages_import_without_blender():
    """The runtime side of the import contracts (pyproject.toml): spec/, run/, bop/, common/ and the pure
    parts of models/ and materials/ import every module with bpy, mathutils and bmesh unimportable."""
    r = subprocess.run([sys.executable, "-c", NO_BLENDER_SCRIPT], cwd=ROOT, capture_output=True, text=True)
    assert r.returncode == 0 and r.stdout.strip().endswith("ok"), r.stdout[-2000:] + r.stderr[-3000:]
    assert int(r.stdout.split()[-2]) > 40  # the walk found the packages' modules
