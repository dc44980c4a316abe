"""The BOP tools without Blender: a fresh virtual environment with only the base dependencies (from PyPI:
whatever numpy pip picks today, 2.x on a current Python) validates the BlenderProc fixture and gives the
same JSON report as the full environment; the other BOP tools run there; generation names the extra to
install. Set STRAWBERRY_SKIP_INSTALL_TESTS=1 to skip the install (about a minute) in quick local runs; CI
runs it."""

import json
import os
import shutil
import subprocess
import sys

import pytest
from cli_runner import ROOT

pytestmark = [pytest.mark.slow, pytest.mark.install]  # fresh venvs installed from PyPI: `make test-install`


FIXTURE = ROOT / "tests" / "fixtures" / "blenderproc_primitives"
PACKAGES = ("common", "bop", "generator", "models", "materials", "trainer", "blender_addon")
HEAVY = ("bpy", "OpenEXR", "torch", "yaml", "pydantic", "tqdm")

skip_install = pytest.mark.skipif(
    os.environ.get("STRAWBERRY_SKIP_INSTALL_TESTS") == "1",
    reason="STRAWBERRY_SKIP_INSTALL_TESTS=1: fresh-environment install skipped",
)


def _clean_env(**extra):
    e = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV", "PYTHONHOME")}
    e.update(extra)
    return e


@pytest.fixture(scope="module")
def base_env(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("base_env")
    src = tmp / "src"  # a copy, so that building the wheel leaves the checkout untouched
    src.mkdir()
    for f in ("pyproject.toml", "README.md"):
        shutil.copy(ROOT / f, src / f)
    for p in PACKAGES:
        shutil.copytree(ROOT / p, src / p, ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    venv = tmp / "venv"
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True, stdin=subprocess.DEVNULL)
    py = venv / "bin" / "python"
    r = subprocess.run(
        [
            str(py),
            "-m",
            "pip",
            "install",
            "--quiet",
            "--disable-pip-version-check",
            "--only-binary=numpy,scipy,matplotlib,pillow,pycocotools",
            str(src),
        ],
        capture_output=True,
        text=True,
        env=_clean_env(),
        cwd=tmp,
        stdin=subprocess.DEVNULL,
    )
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    return venv


def _run(venv_or_none, args, cwd, **env):
    if venv_or_none is None:  # the full environment this test suite runs in, on this checkout
        cmd = [sys.executable, "-m", "generator", *args]
        e = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    else:
        cmd = [str(venv_or_none / "bin" / "strawberry-synth"), *args]
        e = _clean_env()
    for k in ("GITHUB_ACTIONS", "GITLAB_CI"):
        e.pop(k, None)
    e.update(env)
    return subprocess.run(cmd, capture_output=True, text=True, cwd=cwd, env=e, stdin=subprocess.DEVNULL)


@skip_install
def test_base_env_has_no_blender_and_numpy_from_pypi(base_env, tmp_path):
    py = str(base_env / "bin" / "python")
    code = (
        "import importlib.util, json, numpy; print(json.dumps({'numpy': numpy.__version__, 'missing': "
        f"[m for m in {HEAVY!r} if importlib.util.find_spec(m) is None]}}))"
    )
    r = subprocess.run([py, "-c", code], capture_output=True, text=True, cwd=tmp_path, env=_clean_env())
    assert r.returncode == 0, r.stderr
    info = json.loads(r.stdout)
    assert info["missing"] == list(HEAVY), info  # none of the render/train dependencies came with the base
    print("base environment numpy", info["numpy"])
    assert subprocess.run([py, "-m", "pip", "check"], capture_output=True, env=_clean_env()).returncode == 0


@skip_install
def test_base_env_validates_the_fixture_like_the_full_env(base_env, tmp_path):
    reports = {}
    for label, venv in (("base", base_env), ("full", None)):
        rp = tmp_path / f"{label}.json"
        r = _run(
            venv,
            ["validate", str(FIXTURE), "--report", str(rp), "--junit", str(tmp_path / f"{label}.xml")],
            cwd=tmp_path,
        )
        assert r.returncode in (0, 1), (label, r.stderr)  # 0/1: checks ran (2 would be bad input)
        assert "Traceback" not in r.stderr
        rep = json.loads(rp.read_text())
        rep.pop("seconds")
        reports[label] = (r.returncode, rep)
    assert reports["base"] == reports["full"]


@skip_install
def test_base_env_runs_the_other_bop_tools(base_env, tmp_path):
    for args in (
        ["visualize", str(FIXTURE), "--out", str(tmp_path / "vis"), "--max", "2"],
        ["stats", str(FIXTURE), "--out", str(tmp_path / "stats")],
        ["export-coco", str(FIXTURE), "--out", str(tmp_path / "coco.json")],
        ["report", str(FIXTURE), "--out", str(tmp_path / "report"), "--max", "2"],
    ):
        r = _run(base_env, args, cwd=tmp_path)
        assert r.returncode == 0, (args[0], r.stderr[-2000:])
    assert (tmp_path / "vis" / "contact_sheet.png").is_file()
    assert (tmp_path / "stats" / "stats.png").is_file()
    assert json.loads((tmp_path / "coco.json").read_text())["annotations"]
    assert (tmp_path / "report" / "index.html").stat().st_size > 10_000


@skip_install
def test_generation_names_the_missing_extra(base_env, tmp_path):
    for args in (
        ["generate", "--out", str(tmp_path / "gen")],
        ["preview-assets", "--out", str(tmp_path / "p.png")],
        ["build-addon", "--out", str(tmp_path / "dist")],
    ):
        r = _run(base_env, args, cwd=tmp_path)
        assert r.returncode == 2, (args[0], r.stderr)
        assert "pip install 'strawberry-synth[render]'" in r.stderr and "Traceback" not in r.stderr
        assert r.stderr.startswith(f"strawberry-synth {args[0]}: error: {args[0]} needs Blender's bpy module")
    assert not (tmp_path / "gen").exists() and not (tmp_path / "dist").exists()


def test_bop_tools_import_no_blender_or_torch(tmp_path):
    """In the full environment (where bpy, OpenEXR and torch are installed) the BOP tools' import path and a
    whole validate/report run never import them (nor the generator's config stack)."""
    code = f"""
import sys
from generator.cli import main
import bop.validate.report, bop.junit, bop.report, bop.visualize, bop.coco, bop.io, bop.stats, generator.run.merge
rc1 = main(["validate", {str(FIXTURE)!r}, "--report", {str(tmp_path / "r.json")!r}, "--junit", {str(tmp_path / "j.xml")!r}])
rc2 = main(["report", {str(FIXTURE)!r}, "--out", {str(tmp_path / "html")!r}, "--max", "2"])
heavy = sorted(m for m in {HEAVY!r} if m in sys.modules)
print("RESULT", rc1, rc2, heavy)
"""
    e = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=e, cwd=tmp_path)
    line = [ln for ln in r.stdout.splitlines() if ln.startswith("RESULT")]
    assert line, r.stderr[-2000:]
    assert line[0].split(" ", 3)[3] == "[]", line[0]
    assert line[0].split()[1] in ("0", "1") and line[0].split()[2] == "0"
