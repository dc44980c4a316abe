"""The suite's own rules: one definition of the checkout's root (tests/cli_runner.py), and the ``blender`` and
``torch`` markers read from each file's imports (tests/extras.py), so that ``make test-base`` runs on a base
install exactly the files that need no extra."""

from __future__ import annotations

import ast

from cli_runner import ROOT
from extras import markers_for

TESTS = ROOT / "tests"


def _defines_root(source: str) -> bool:
    tree = ast.parse(source)
    return any(
        isinstance(n, ast.Assign) and any(isinstance(t, ast.Name) and t.id == "ROOT" for t in n.targets)
        for n in tree.body
    )


def test_only_cli_runner_defines_the_checkout_root():
    own = sorted(
        p.name for p in TESTS.glob("*.py") if p.name != "cli_runner.py" and _defines_root(p.read_text())
    )
    assert own == []
    assert _defines_root(
        "from pathlib import Path\nROOT = Path(__file__).parent.parent\n"
    )  # the scan sees one


def test_markers_follow_what_a_file_imports_or_runs():
    assert markers_for("import numpy\nfrom bop.io import read_json\n") == set()
    assert markers_for("from generator.spec.config import load_config\n") == {"blender"}
    assert markers_for("import torch\n") == {"torch"}
    assert markers_for("def f():\n    from trainer.train import train\n") == {"torch"}
    assert markers_for('cmd = [sys.executable, "-m", "generator", "generate"]\n') == {"blender"}
    assert markers_for('pytest.importorskip("bpy")\n') == {"blender"}
    assert markers_for('SCRIPT = """\nimport bpy, numpy as np\n"""\n') == {"blender"}
    assert markers_for("from trainer_cases import CASES\n") == {"torch"}
    assert markers_for("def test_x(labels_table_ds):\n    pass\n") == {"blender"}  # a rendered fixture
    # the shared helpers that run `python -m generator generate`, and a script string's `from ... import`
    assert markers_for("from cli_runner import ROOT, generate\n") == {"blender"}
    assert markers_for("from cli_runner import ROOT, run_main\n") == set()
    assert markers_for('SCRIPT = """\nimport numpy\nfrom generator.blender.x import y\n"""\n') == {"blender"}
    assert markers_for('MSG = "the import of numpy failed"\n') == set()


def test_the_base_tier_keeps_the_bop_tools_and_the_geometry():
    """The files a base install runs: at least the BOP metrics, dataset tools, plants and fixed math."""
    base = {p.name for p in TESTS.glob("test_*.py") if not markers_for(p.read_text())}
    assert {"test_bop_metrics.py", "test_dataset_tools.py", "test_plant.py", "test_fixed_math.py"} <= base
    assert "test_trainer.py" not in base and "test_generator.py" not in base


def _dead_code():
    """.ci/dead_code.py as a module (it is a script, not a package)."""
    import importlib.util

    import pytest

    pytest.importorskip("vulture")
    spec = importlib.util.spec_from_file_location("dead_code", ROOT / ".ci" / "dead_code.py")
    assert spec is not None and spec.loader is not None
    dead_code = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(dead_code)
    return dead_code


def _tiny_tree(root, allowlist: str):
    """A checkout in ``root``: bop/m.py (a called, an uncalled, a Blender-called and a test-only function),
    tests/test_m.py calling the test-only one, and the allow-list ``allowlist``."""
    (root / ".ci").mkdir()
    (root / ".ci" / "dead_code_allowlist.txt").write_text(allowlist)
    (root / "bop").mkdir()
    (root / "bop" / "m.py").write_text(
        "def used(x):\n    return x\n\n\ndef unused():\n    return 2\n\n\nclass Op:\n"
        "    def execute(self, context):\n        return used(context)\n\n\ndef unregister():\n    return Op\n"
        "\n\ndef only_a_test_calls():\n    return 3\n"
    )
    (root / "tests").mkdir()
    (root / "tests" / "test_m.py").write_text(
        "from bop.m import only_a_test_calls\n\n\ndef test_it():\n    assert only_a_test_calls() == 3\n"
    )


def test_the_dead_code_check_finds_what_only_a_test_calls(tmp_path):
    """.ci/dead_code.py (make lint) on a tiny tree with the project's allow-list: the uncalled function and the
    one only a test calls are reported with file and line; the called one and Blender's ``execute`` are not."""
    dead_code = _dead_code()
    _tiny_tree(tmp_path, (ROOT / ".ci" / "dead_code_allowlist.txt").read_text())
    assert dead_code.findings(tmp_path) == [
        "bop/m.py:18: unused function 'only_a_test_calls'",
        "bop/m.py:5: unused function 'unused'",
    ]


def test_the_allow_list_names_only_what_blender_torch_pydantic_or_python_call():
    """Every entry of .ci/dead_code_allowlist.txt keeps a finding of the library away and says who calls it
    by name: none is stale, a test's name, or a library function only the tests call."""
    assert _dead_code().allowlist_problems(ROOT) == []


def test_the_allow_list_check_refuses_a_stale_entry_and_a_test_only_function(tmp_path):
    """Negative control: an entry naming a pytest fixture (nothing in the library) and one hiding a function
    only a test calls (its reason names a test, not an outside caller) are both reported."""
    dead_code = _dead_code()
    _tiny_tree(
        tmp_path,
        "execute  # Blender calls an operator's execute(self, context)\n"
        "unregister  # Blender calls an add-on's unregister()\n"
        "sigint_default  # pytest asks for the fixture by name\n"
        "only_a_test_calls  # tests/test_m.py calls it\n",
    )
    assert dead_code.allowlist_problems(tmp_path) == [
        ".ci/dead_code_allowlist.txt: 'sigint_default' keeps no finding away",
        ".ci/dead_code_allowlist.txt: 'only_a_test_calls' has no reason naming its caller "
        f"{dead_code.CALLERS}",
    ]
    assert dead_code.findings(tmp_path) == ["bop/m.py:5: unused function 'unused'"]
