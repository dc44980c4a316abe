"""What a farm operator sees: --dry-run, --set, --version, progress lines (incl. OpenJD), --save-blend."""

import json
import os
import re
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from cli_runner import ROOT, generate_start

TINY = ROOT / "tests" / "data" / "tiny.yaml"
PY = sys.executable


def cli(*args, env=None):
    return subprocess.run([PY, "-m", "generator", *args], cwd=ROOT, capture_output=True, text=True, env=env)


def test_version():
    r = cli("--version")
    assert r.returncode == 0 and re.fullmatch(r"strawberry-synth \d+\.\d+\.\d+\S*\n", r.stdout), r.stdout


@pytest.mark.parametrize(
    "sets, needles",
    [
        (["render.samples=many"], ["render.samples", "--set", "valid integer"]),
        (["camera.widht=64"], ["camera.widht: unknown key (allowed: width", "--set"]),
        (["render.device=tpu"], ["render.device", "--set", "must be one of"]),
        (["camera.radius_m=[0.5, 0.2]"], ["camera.radius_m", "--set", "greater than high"]),
        (["seed.x=1"], ["--set seed.x", "not a section"]),
        (["render.samples"], ["--set", "KEY.PATH=VALUE"]),
    ],
)
def test_set_errors_name_the_key_and_say_set(tmp_path, sets, needles):
    args = [x for s in sets for x in ("--set", s)]
    r = cli("generate", "--config", str(TINY), "--out", str(tmp_path / "o"), "--dry-run", *args)
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
    for n in needles:
        assert n in r.stderr, r.stderr
    assert not (tmp_path / "o").exists()


def test_set_applies_values_and_device_is_outside_the_digest():
    from generator.overrides import apply_set_overrides, parse_set_args
    from generator.spec.config import load_config

    base = load_config(TINY)
    cfg = apply_set_overrides(
        base, parse_set_args(["render.samples=9", "camera.radius_m=[0.1, 0.3]", "render.device=cpu"])
    )
    assert cfg.render.samples == 9 and cfg.camera.radius_m == (0.1, 0.3) and cfg.render.device == "cpu"
    assert cfg.camera.width == base.camera.width  # the rest of the file is kept
    gpu = apply_set_overrides(cfg, parse_set_args(["render.device=optix"]))
    assert gpu.digest() == cfg.digest()  # device changes speed and RGB noise only
    assert apply_set_overrides(cfg, {"render.samples": 10}).digest() != cfg.digest()


def _dry_run_no_bpy(out, *extra):
    """Run --dry-run in a fresh interpreter and check bpy was never imported."""
    code = (
        "import sys; from generator.cli import main; rc = main(sys.argv[1:]); "
        "assert 'bpy' not in sys.modules, 'dry-run imported bpy'; sys.exit(rc)"
    )
    r = subprocess.run(
        [PY, "-c", code, "generate", "--config", str(TINY), "--out", str(out), "--dry-run", *extra],
        cwd=ROOT,
        capture_output=True,
        text=True,
    )
    assert r.returncode == 0, r.stderr
    todo = {}
    for m in re.finditer(
        r"^scene (\d{6}): (?:complete \(\d+ views\)|\d+ of \d+ views done; to render: ([\d ]+))$",
        r.stdout,
        re.M,
    ):
        todo[int(m.group(1))] = [int(x) for x in (m.group(2) or "").split()]
    return r.stdout, todo


@pytest.mark.slow
def test_dry_run_on_a_half_finished_folder_lists_exactly_the_missing_views(tmp_path):
    out = tmp_path / "ds"
    text, todo = _dry_run_no_bpy(out, "--scenes", "3")
    assert todo == {0: [0, 1], 1: [0, 1], 2: [0, 1]} and "new" in text and not out.exists()
    # a real run killed after the first view of scene 1
    p = generate_start(TINY, out, "--scenes", "3", env={"STRAWBERRY_SYNTH_VIEW_DELAY_S": "3"})
    first = out / "train_pbr" / ".000001.partial" / "views" / "000000.json"
    t0 = time.time()
    while not first.exists():
        assert p.poll() is None and time.time() - t0 < 180, "generator ended before scene 1's first view"
        time.sleep(0.05)
    os.kill(p.pid, signal.SIGKILL)
    p.wait()
    before = sorted(str(q) for q in out.rglob("*"))
    text, todo = _dry_run_no_bpy(out, "--scenes", "3")
    assert todo == {0: [], 1: [1], 2: [0, 1]}, text
    assert "resume (same config)" in text and re.search(r"config digest [0-9a-f]{16}", text)
    assert "3 views to render in 2 scenes" in text
    assert sorted(str(q) for q in out.rglob("*")) == before  # a dry run writes nothing
    # another config: the dry run refuses as the real run does (exit 2, the message of the real run)
    r = cli(
        "generate",
        "--config",
        str(TINY),
        "--out",
        str(out),
        "--dry-run",
        "--scenes",
        "3",
        "--set",
        "render.samples=3",
    )
    assert r.returncode == 2 and "different config" in r.stderr and "Traceback" not in r.stderr, r.stderr
    assert sorted(str(q) for q in out.rglob("*")) == before

    # resume with --quiet inside an "OpenJD job": one progress line per rendered view, exactly the missing ones
    blend = tmp_path / "first.blend"
    env = dict(os.environ, OPENJD_SESSION_WORKING_DIR=str(tmp_path))
    r = cli(
        "generate",
        "--config",
        str(TINY),
        "--out",
        str(out),
        "--quiet",
        "--scenes",
        "3",
        "--save-blend",
        str(blend),
        env=env,
    )
    assert r.returncode == 0, r.stderr[-2000:]
    lines = re.findall(
        r"^progress: scene (\d{6}) view (\d{6}) \| (\d+)/(\d+) images \(([\d.]+)%\) \| "
        r"([\d.]+) images/min \| eta \d+ s$",
        r.stdout,
        re.M,
    )
    assert [(int(s), int(v)) for s, v, *_ in lines] == [(1, 1), (2, 0), (2, 1)], r.stdout
    assert [int(x[2]) for x in lines] == [1, 2, 3] and all(int(x[3]) == 3 for x in lines)
    assert all(float(x[5]) > 0 for x in lines)
    prog = [float(x) for x in re.findall(r"^openjd_progress: ([\d.]+)$", r.stdout, re.M)]
    assert prog == pytest.approx([100 / 3, 200 / 3, 100.0], abs=0.06)
    assert "render device: CPU" in r.stdout or "render device:" in r.stdout
    assert "initialization failed" not in r.stdout + r.stderr  # Cycles' CUEW/HIPEW probe noise is silenced
    _, todo = _dry_run_no_bpy(out, "--scenes", "3")
    assert todo == {0: [], 1: [], 2: []}

    # --save-blend: the first scene built in that run (scene 1), settled, opens in Blender
    spec = json.loads((out / "train_pbr" / "000001" / "scene_spec.json").read_text())
    code = (
        f"import bpy, json, sys; bpy.ops.wm.open_mainfile(filepath={str(blend)!r}); "
        "print(json.dumps({o.name: [list(r) for r in o.matrix_world] for o in bpy.data.objects}))"
    )
    r = subprocess.run([PY, "-c", code], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr[-2000:]
    objs = json.loads(r.stdout.strip().splitlines()[-1])
    assert "camera" in objs and "floor" in objs
    for i in range(len(spec["strawberries"])):
        np.testing.assert_allclose(objs[f"berry{i}"], spec["settled_world"][i], atol=1e-5)
    np.testing.assert_allclose(objs["camera"], spec["views"][0]["cam2world_blender"], atol=1e-5)


def test_progress_lines_without_openjd_env():
    import io

    from generator.run.progress import ProgressLines

    s = io.StringIO()
    p = ProgressLines(2, enabled=True, stream=s, env={})
    p.view_done(4, 0)
    p.view_done(4, 1)
    out = s.getvalue().splitlines()
    assert len(out) == 2 and out[1].startswith("progress: scene 000004 view 000001 | 2/2 images (100.0%)")
    s = io.StringIO()
    ProgressLines(4, enabled=False, stream=s, env={"OPENJD_SESSION_WORKING_DIR": "/x"}).view_done(0, 0)
    assert s.getvalue() == "openjd_progress: 25.0\n"


@pytest.mark.parametrize(
    "quiet, stdout_tty, stderr_tty, want",
    [
        (False, True, True, (True, False)),  # a terminal: the bar only
        (False, False, False, (False, True)),  # both streams to a log (> log 2>&1): lines, no bar frames
        (False, False, True, (True, True)),  # stdout piped (| tee), the bar on the terminal
        (True, True, True, (False, True)),  # --quiet: lines for the farm log, never the bar
    ],
)
def test_generate_shows_a_bar_on_a_terminal_and_lines_in_a_log(quiet, stdout_tty, stderr_tty, want):
    from generator.cli import progress_modes

    assert progress_modes(quiet, stdout_tty, stderr_tty) == want


SUGAR = {  # each short flag with a value, and the --set items it stands for
    "--views": ("3", ["dataset.views_per_scene=3"]),
    "--resolution": ("96x64", ["camera.width=96", "camera.height=64"]),
    "--samples": ("5", ["render.samples=5"]),
    "--seed": ("8", ["seed=8"]),
    "--threads": ("2", ["render.threads=2"]),
    "--assets": ("tests/data/tiny.yaml", [f"strawberries.assets={ROOT / 'tests' / 'data' / 'tiny.yaml'}"]),
}


@pytest.mark.parametrize("flag", sorted(SUGAR))
def test_short_flags_are_sugar_for_set(flag, monkeypatch):
    """`--samples 5` and `--set render.samples=5` make the same config, for every flag of the one table."""
    from generator.cli import build_parser
    from generator.overrides import SHORT_FLAGS, config_from_args

    assert set(SHORT_FLAGS) == set(SUGAR)  # every short flag is covered here
    monkeypatch.chdir(ROOT)
    value, sets = SUGAR[flag]
    base = ["generate", "--config", str(TINY), "--out", "x"]
    parse = build_parser().parse_args
    by_flag = config_from_args(parse([*base, flag, value])).model_dump(mode="json")
    by_set = config_from_args(parse([*base, *(f"--set={s}" for s in sets)])).model_dump(mode="json")
    plain = config_from_args(parse(base)).model_dump(mode="json")
    assert by_flag == by_set and by_flag != plain  # the flag changed the config, exactly as --set does
    other = config_from_args(parse([*base, flag, value, "--set", sets[0].split("=")[0] + "='11'"]))
    assert (
        other.model_dump(mode="json") != by_flag
    )  # --set comes after the flag (and a different value shows)
