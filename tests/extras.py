"""Which optional extras a test file needs, read from its source (no import): the ``blender`` and ``torch``
markers that ``conftest.py`` puts on its tests, so that ``pytest -m "not blender and not torch"`` (``make
test-base``) runs what a base install (``pip install .``: the BOP tools) can run.

- ``blender``: the file imports the generator, the add-on or bpy, or runs ``python -m generator`` (the
  ``render`` extra: bpy, pydantic, PyYAML, OpenEXR);
- ``torch``: the file imports the trainer or torch, or runs ``python -m trainer`` (the ``train`` extra).
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

# an ``import x`` / ``from x import`` line of a script a test runs from a string (``python -c SCRIPT``)
_SCRIPT_IMPORT = re.compile(r"^\s*(?:from|import)\s+([A-Za-z_]\w*)", re.M)

# top-level packages (or modules) -> the marker of the extra that brings them
NEEDS = {
    "bpy": "blender",
    "generator": "blender",
    "blender_addon": "blender",
    "materials": "blender",  # materials.blender; the pure parts are used through the generator's tests
    "yaml": "blender",
    "pydantic": "blender",
    "OpenEXR": "blender",
    "torch": "torch",
    "trainer": "torch",
    "onnx": "torch",
    "onnxruntime": "torch",
    "webdataset": "torch",
}
# conftest.py's fixtures that render a dataset with Blender: a test asking for one needs the render extra
BLENDER_FIXTURES = {"tiny_ds", "labels_table_ds", "labels_field_ds"}
# tests/cli_runner.py's helpers that run ``python -m generator generate``: a test importing one needs Blender
GENERATE_HELPERS = {"generate", "generate_command", "generate_run", "generate_start"}
# helper modules of the suite that themselves need an extra (a test importing them needs it too)
HELPERS = {
    "trainer_cases": {"torch"},
    "cli_runner": set(),
    "bop_fixture": set(),
    "geometry_digest": {"blender"},
    "oracles": set(),  # imports what each oracle needs inside it
}


def _imported(tree: ast.AST) -> set[str]:
    """Top-level names imported by the file, asked for with ``pytest.importorskip("x")``, or imported by a
    script it runs from a string (a line ``import bpy, ...`` or ``from generator.blender import ...``)."""
    names = set()
    for n in ast.walk(tree):
        if isinstance(n, ast.Import):
            names |= {a.name.split(".")[0] for a in n.names}
        elif isinstance(n, ast.ImportFrom) and n.module and not n.level:
            names.add(n.module.split(".")[0])
        elif isinstance(n, ast.Call) and ast.unparse(n.func) == "pytest.importorskip" and n.args:
            if isinstance(n.args[0], ast.Constant) and isinstance(n.args[0].value, str):
                names.add(n.args[0].value.split(".")[0])
        elif isinstance(n, ast.Constant) and isinstance(n.value, str) and "import " in n.value:
            names |= set(_SCRIPT_IMPORT.findall(n.value))
    return names


def _run_as_module(tree: ast.AST) -> set[str]:
    """Packages run as ``[..., "-m", "generator", ...]`` (a subprocess of the checkout)."""
    found = set()
    for n in ast.walk(tree):
        if isinstance(n, ast.List | ast.Tuple):
            vals = [e.value if isinstance(e, ast.Constant) else None for e in n.elts]
            for a, b in zip(vals, vals[1:], strict=False):
                if a == "-m" and isinstance(b, str):
                    found.add(b.split(".")[0])
    return found


def markers_for(source: str) -> set[str]:
    """The extras' markers a test file's source needs (empty: it runs on a base install)."""
    tree = ast.parse(source)
    names = _imported(tree) | _run_as_module(tree)
    out = {NEEDS[n] for n in names if n in NEEDS}
    args = {a.arg for n in ast.walk(tree) if isinstance(n, ast.FunctionDef) for a in n.args.args}
    if args & BLENDER_FIXTURES or any(
        isinstance(n, ast.Constant) and n.value in BLENDER_FIXTURES for n in ast.walk(tree)
    ):
        out.add("blender")
    for helper, needs in HELPERS.items():
        if helper in names:
            out |= needs
    if _from_cli_runner(tree) & GENERATE_HELPERS:
        out.add("blender")
    return out


def _from_cli_runner(tree: ast.AST) -> set[str]:
    """The names a file imports from tests/cli_runner.py."""
    return {
        a.name
        for n in ast.walk(tree)
        if isinstance(n, ast.ImportFrom) and n.module == "cli_runner"
        for a in n.names
    }


def markers_for_file(path: Path) -> set[str]:
    """``markers_for`` of the file at ``path``."""
    return markers_for(Path(path).read_text())
