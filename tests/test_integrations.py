"""The drop-in CI integrations: the pre-commit hook (`pre-commit try-repo` on a fixture repository, which
installs the hook's environment from this checkout) and the GitHub Actions composite action (its steps'
shell commands run as a runner would run them). Both install the base package into a fresh environment
(about a minute each); STRAWBERRY_SKIP_INSTALL_TESTS=1 skips them in quick local runs."""

import json
import os
import re
import shutil
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest
import yaml
from bop_fixture import make_dataset
from cli_runner import ROOT

pytestmark = pytest.mark.slow  # renders, installs or signals real processes: `make test` only


skip_install = pytest.mark.skipif(
    os.environ.get("STRAWBERRY_SKIP_INSTALL_TESTS") == "1",
    reason="STRAWBERRY_SKIP_INSTALL_TESTS=1: fresh-environment install skipped",
)


def _env(**extra):
    e = {
        k: v
        for k, v in os.environ.items()
        if k not in ("PYTHONPATH", "VIRTUAL_ENV", "GITHUB_ACTIONS", "GITLAB_CI", "GITHUB_STEP_SUMMARY")
    }
    e.update(
        {
            "GIT_AUTHOR_NAME": "t",
            "GIT_AUTHOR_EMAIL": "t@example.com",
            "GIT_COMMITTER_NAME": "t",
            "GIT_COMMITTER_EMAIL": "t@example.com",
        }
    )
    e.update(extra)
    return e


def _git(cwd, *args):
    subprocess.run(["git", *args], cwd=cwd, check=True, capture_output=True, env=_env())


def _shift_pose(ds):
    p = ds / "train_pbr" / "000000" / "scene_gt.json"
    gt = json.loads(p.read_text())
    gt["0"][0]["cam_t_m2c"][0] += 25.0
    p.write_text(json.dumps(gt))


def test_hook_manifest_is_well_formed():
    hooks = yaml.safe_load((ROOT / ".pre-commit-hooks.yaml").read_text())
    (h,) = hooks
    assert h["id"] == "bop-validate" and h["language"] == "python"
    assert h["entry"].split()[:2] == ["strawberry-synth", "validate-files"]
    pat = re.compile(h["files"])
    for f in (
        "data/ds/train_pbr/000000/scene_gt.json",
        "camera.json",
        "ds/models/obj_000001.ply",
        "ds/test/000003/mask_visib/000000_000001.png",
        "ds/models/models_info.json",
    ):
        assert pat.search(f), f
    for f in ("README.md", "src/main.py", "docs/figure.png"):
        assert not pat.search(f), f


@skip_install
@pytest.mark.install
def test_pre_commit_try_repo(tmp_path):
    pytest.importorskip("pre_commit")
    repo = tmp_path / "project"
    repo.mkdir()
    good = make_dataset(repo / "data" / "good")
    bad = make_dataset(repo / "data" / "bad")
    _shift_pose(bad)
    (repo / "README.md").write_text("a project with BOP datasets\n")
    _git(repo, "init", "-q")
    _git(repo, "add", "-A")
    _git(repo, "commit", "-qm", "datasets")
    env = _env(PRE_COMMIT_HOME=str(tmp_path / "pre-commit-home"))
    cmd = [sys.executable, "-m", "pre_commit", "try-repo", str(ROOT), "bop-validate", "--verbose"]
    r = subprocess.run(
        [*cmd, "--all-files"],
        cwd=repo,
        capture_output=True,
        text=True,
        env=env,
        stdin=subprocess.DEVNULL,
        timeout=900,
    )
    out = r.stdout + r.stderr
    assert r.returncode == 1, out[-4000:]
    assert "validate BOP datasets (strawberry-synth)" in out and "Failed" in out
    assert "geometry.mask_iou" in out and str(bad) in out and str(good) in out
    # only the good dataset's files changed: the hook passes (the hook's environment is reused)
    files = [str(p.relative_to(repo)) for p in sorted(good.rglob("*")) if p.is_file()]
    r = subprocess.run(
        [*cmd, "--files", *files],
        cwd=repo,
        capture_output=True,
        text=True,
        env=env,
        stdin=subprocess.DEVNULL,
        timeout=900,
    )
    out = r.stdout + r.stderr
    assert r.returncode == 0, out[-4000:]
    assert "Passed" in out and "validate: PASSED" in out and str(bad) not in out


def _expand(s: str, ctx: dict) -> str:
    """GitHub's ${{ ... }} for the forms the action uses: inputs.NAME and github.action_path."""

    def sub(m):
        expr = m.group(1).strip()
        if expr.startswith("inputs."):
            return str(ctx["inputs"][expr[len("inputs.") :]])
        if expr == "github.action_path":
            return ctx["action_path"]
        raise AssertionError(f"unsupported expression in action.yml: {expr}")

    return re.sub(r"\$\{\{(.*?)\}\}", sub, s)


def run_action(action_path: Path, inputs: dict, workspace: Path, runner_temp: Path) -> tuple[list[int], dict]:
    """Run action.yml's composite steps like a runner: bash -e per step, `env:` expanded, a step without
    `if: always()` skipped once a step failed. Returns the exit codes and GITHUB_OUTPUT's values."""
    action = yaml.safe_load((action_path / "action.yml").read_text())
    assert action["runs"]["using"] == "composite"
    values = {k: v.get("default", "") for k, v in action["inputs"].items()}
    missing = [k for k, v in action["inputs"].items() if v.get("required") and k not in inputs]
    assert not missing
    values.update(inputs)
    ctx = {"inputs": values, "action_path": str(action_path)}
    out_file = runner_temp / "github_output"
    out_file.touch()
    env = _env(
        GITHUB_ACTIONS="true",
        GITHUB_WORKSPACE=str(workspace),
        RUNNER_TEMP=str(runner_temp),
        GITHUB_OUTPUT=str(out_file),
        GITHUB_STEP_SUMMARY=str(runner_temp / "summary.md"),
        GITHUB_ACTION_PATH=str(action_path),
    )
    codes, failed = [], False
    for step in action["runs"]["steps"]:
        assert step.get("shell") == "bash" and "run" in step
        cond = step.get("if", "success()")
        assert cond in ("success()", "always()"), cond
        if failed and cond != "always()":
            codes.append(None)
            continue
        e = dict(env, **{k: _expand(str(v), ctx) for k, v in (step.get("env") or {}).items()})
        r = subprocess.run(
            ["bash", "--noprofile", "--norc", "-eo", "pipefail", "-c", _expand(step["run"], ctx)],
            cwd=workspace,
            env=e,
            capture_output=True,
            text=True,
            stdin=subprocess.DEVNULL,
            timeout=900,
        )
        codes.append(r.returncode)
        step["_out"] = r.stdout + r.stderr
        failed = failed or r.returncode != 0
    outputs = dict(ln.split("=", 1) for ln in out_file.read_text().splitlines() if "=" in ln)
    return codes, outputs, action["runs"]["steps"]


@skip_install
@pytest.mark.install
def test_github_action_steps(tmp_path):
    src = tmp_path / "action_src"  # the action's checkout (a copy: pip builds inside it)
    src.mkdir()
    for f in ("pyproject.toml", "README.md", "action.yml"):
        shutil.copy(ROOT / f, src / f)
    for p in ("common", "bop", "generator", "models", "materials", "trainer", "blender_addon"):
        shutil.copytree(ROOT / p, src / p, ignore=shutil.ignore_patterns("__pycache__"))
    ws = tmp_path / "workspace"
    ds = make_dataset(ws / "data" / "ds")
    _shift_pose(ds)
    temp = tmp_path / "runner_temp"
    temp.mkdir()
    codes, outputs, steps = run_action(
        src, {"dataset": "data/ds", "report": "bop-report", "workers": "2"}, ws, temp
    )
    log = "\n".join(s.get("_out", "") for s in steps)
    # install ok, validate fails (exit 1: the shifted pose), the report is still made (if: always())
    assert codes[0] == 0, log[-3000:]
    assert codes[1] == 1, log[-3000:]
    assert codes[2] == 0, log[-3000:]
    assert "::error file=data/ds/train_pbr/000000/mask/000000_000000.png" in log
    junit = ws / outputs["junit"]
    assert ET.parse(junit).getroot().get("failures") != "0"
    assert (ws / outputs["report"] / "index.html").is_file()
    assert "geometry.mask_iou" in (temp / "summary.md").read_text()
    # a correct dataset passes through the same steps
    ds2 = make_dataset(ws / "data" / "ok")
    codes, outputs, steps = run_action(
        src, {"dataset": str(ds2.relative_to(ws)), "junit": "ok.xml"}, ws, temp
    )
    assert codes[:2] == [0, 0], "\n".join(s.get("_out", "") for s in steps)[-3000:]
    assert ET.parse(ws / "ok.xml").getroot().get("failures") == "0"
