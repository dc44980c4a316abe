"""`strawberry-synth build-addon`: the installable Blender extension zip, with the project bundled as a wheel.

Steps: copy ``blender_addon/`` to a staging folder, build the project's wheel into ``wheels/`` (no
dependencies: inside Blender the add-on needs only numpy, which Blender bundles), list it in the manifest,
then let Blender's own extension tool (``blender_ext.py``, shipped in the bpy wheel) build and validate.
"""

from __future__ import annotations

import importlib.util
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

from bop.errors import UserError

ROOT = Path(__file__).resolve().parent.parent


def blender_ext_tool() -> Path:
    spec = importlib.util.find_spec("bpy")
    if spec is None or not spec.submodule_search_locations:
        raise UserError("build-addon needs the bpy module (pip install bpy==5.0.1) for Blender's extension tool")
    base = Path(list(spec.submodule_search_locations)[0])
    hits = sorted(base.glob("*/scripts/addons_core/bl_pkg/cli/blender_ext.py"))
    if not hits:
        raise UserError(f"Blender's extension tool (blender_ext.py) was not found under {base}")
    return hits[-1]


def _run(cmd, what):
    r = subprocess.run(cmd, capture_output=True, text=True)
    if r.returncode != 0:
        raise UserError(f"{what} failed:\n{r.stdout[-2000:]}{r.stderr[-2000:]}")
    return r.stdout


def build_addon(out_dir: Path, log=print) -> Path:
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    tool = blender_ext_tool()
    with tempfile.TemporaryDirectory() as tmp:
        stage = Path(tmp) / "strawberry_synth"
        shutil.copytree(ROOT / "blender_addon", stage, ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
        wheels = stage / "wheels"
        _run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q", "-w", str(wheels),
              str(ROOT)], "building the project wheel")
        names = sorted(p.name for p in wheels.glob("*.whl"))
        if not names:
            raise UserError("building the project wheel produced no .whl file")
        man = stage / "blender_manifest.toml"
        text = re.sub(r"^wheels = \[.*?\]", "wheels = [" + ", ".join(f'"./wheels/{n}"' for n in names) + "]",
                      man.read_text(), flags=re.S | re.M)
        man.write_text(text)
        _run([sys.executable, str(tool), "validate", str(stage)], "validating the manifest")
        _run([sys.executable, str(tool), "build", "--source-dir", str(stage), "--output-dir", str(out_dir)],
             "building the extension")
    zips = sorted(out_dir.glob("strawberry_synth-*.zip"), key=lambda p: p.stat().st_mtime)
    if not zips:
        raise UserError(f"no extension zip was written to {out_dir}")
    _run([sys.executable, str(tool), "validate", str(zips[-1])], "validating the built zip")
    log(f"wrote {zips[-1]} (validated with {tool.name})")
    return zips[-1]
