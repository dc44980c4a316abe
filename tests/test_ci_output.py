"""`validate` as a CI tool: JUnit XML against the schema CI systems read, GitHub/GitLab annotations, exit
codes, --workers (the same report for any number) and --sample (seeded, reported as a sample)."""

import json
import math
import os
import shutil
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest
from bop_fixture import make_dataset
from cli_runner import ROOT, run_main, validate_in_a_terminal

from bop.junit import publish
from bop.validate.checks import CHECKS, ValidateOptions
from bop.validate.pool import run_validation
from bop.validate.report import report_validation, validate_dataset
from bop.validate.scenes import sample_ids

XSD = ROOT / "tests" / "data" / "junit.xsd"
FIXTURE = ROOT / "tests" / "fixtures" / "blenderproc_primitives"


def _env(env):
    e = dict(os.environ)
    for k in ("GITHUB_ACTIONS", "GITLAB_CI", "GITHUB_STEP_SUMMARY"):
        e.pop(k, None)
    e["PYTHONPATH"] = str(ROOT) + os.pathsep + e.get("PYTHONPATH", "")
    e.update(env or {})
    return e


def cli(*args, env=None, cwd=None):
    """`strawberry-synth validate ...` in this process, with the CI variables of this machine removed."""
    return run_main("generator", ["validate", *args], env=_env(env), cwd=cwd or ROOT)


def cli_process(*args, env=None, cwd=None):
    """The same in its own interpreter: the exit codes a CI job sees."""
    return subprocess.run(
        [sys.executable, "-m", "generator", "validate", *map(str, args)],
        capture_output=True,
        text=True,
        env=_env(env),
        cwd=cwd or ROOT,
        stdin=subprocess.DEVNULL,
    )


@pytest.fixture(scope="module")
def clean(tmp_path_factory):
    return make_dataset(tmp_path_factory.mktemp("bop") / "ds")


@pytest.fixture(scope="module")
def multi(tmp_path_factory):
    """The BlenderProc fixture with its scene copied to three scenes (12 images), one shifted pose in scene 1."""
    root = tmp_path_factory.mktemp("multi") / "ds"
    shutil.copytree(FIXTURE, root)
    sd = root / "train_pbr" / "000000"
    for s in (1, 2):
        shutil.copytree(sd, root / "train_pbr" / f"{s:06d}")
    p = root / "train_pbr" / "000001" / "scene_gt.json"
    gt = json.loads(p.read_text())
    gt["2"][1]["cam_t_m2c"][0] += 25.0
    p.write_text(json.dumps(gt))
    return root


def _xsd():
    xmlschema = pytest.importorskip("xmlschema")
    return xmlschema.XMLSchema(XSD)


def _strip_time(d):
    d = json.loads(json.dumps(d))
    d.pop("seconds")
    return d


@pytest.mark.slow
def test_junit_is_valid_and_has_one_case_per_check_and_scene(multi, tmp_path):
    junit = tmp_path / "junit.xml"
    r = cli(multi, "--junit", junit, "--report", tmp_path / "r.json")
    assert r.returncode == 1, (
        r.stderr
    )  # the fixture fails three geometry checks today, scene 1 a shifted pose
    schema = _xsd()
    schema.validate(junit)  # raises with the reason when invalid
    rep = json.loads((tmp_path / "r.json").read_text())
    tree = ET.parse(junit).getroot()
    suites = tree.findall("testsuite")
    assert [s.get("name") for s in suites] == [
        "ds/dataset",
        "ds/train_pbr/000000",
        "ds/train_pbr/000001",
        "ds/train_pbr/000002",
    ]
    # every check that ran in a scene is one test case of that scene's suite, with the scene as its name
    for s in suites[1:]:
        scene = s.get("name").split("/")[-1]
        want = {n for n, c in rep["per_scene"][scene].items() if c["checked"]}
        cases = s.findall("testcase")
        assert {c.get("classname") for c in cases} == want
        assert len(cases) == len(want)
        assert all(c.get("name") == f"train_pbr/{scene}" for c in cases)
        assert int(s.get("tests")) == len(cases)
        assert int(s.get("failures")) == sum(not rep["per_scene"][scene][n]["passed"] for n in want)
    # the shifted pose fails geometry.mask_iou in scene 1: the failure message is its first offending instance
    s1 = suites[2]
    f = s1.find("testcase[@classname='geometry.mask_iou']/failure")
    assert f is not None and f.get("type") == "geometry.mask_iou"
    assert f.get("message") == rep["per_scene"]["000001"]["geometry.mask_iou"]["first"]
    assert "000001/000002_000001" in f.text
    # checks with nothing to check anywhere are skipped cases at dataset level
    ran = {n for p in rep["per_scene"].values() for n in p}
    skipped = {c.get("classname") for c in suites[0].findall("testcase") if c.find("skipped") is not None}
    assert skipped == set(CHECKS) - ran
    assert int(tree.get("tests")) == sum(int(s.get("tests")) for s in suites)
    assert int(tree.get("failures")) == sum(int(s.get("failures")) for s in suites)


def test_the_schema_rejects_broken_junit(tmp_path):
    schema = _xsd()
    bad = tmp_path / "bad.xml"
    bad.write_text(
        '<testsuites><testsuite name="x" tests="one" failures="0" errors="0">'
        "<testcase/></testsuite></testsuites>"
    )
    assert not schema.is_valid(bad)


@pytest.mark.slow
def test_exit_codes(clean, tmp_path):
    assert cli_process(clean).returncode == 0
    r = cli_process(tmp_path / "nothing_here")
    assert r.returncode == 2 and "does not exist" in r.stderr and "Traceback" not in r.stderr
    r = cli_process(clean, "--sample", "1.5")
    assert r.returncode == 2 and "--sample" in r.stderr and "Traceback" not in r.stderr
    r = cli_process(clean, "--workers", "0")
    assert r.returncode == 2 and "--workers" in r.stderr
    r = cli_process(clean, "--junit", tmp_path)
    assert r.returncode == 2 and "--junit" in r.stderr
    broken = tmp_path / "broken"
    shutil.copytree(clean, broken)
    (broken / "train_pbr" / "000000" / "scene_gt_info.json").unlink()
    assert cli_process(broken).returncode == 1


@pytest.mark.slow
def test_github_annotations(multi, tmp_path):
    ws = multi.parent
    summary = tmp_path / "summary.md"
    r = cli(
        multi,
        env={"GITHUB_ACTIONS": "true", "GITHUB_WORKSPACE": str(ws), "GITHUB_STEP_SUMMARY": str(summary)},
    )
    assert r.returncode == 1
    ann = [ln for ln in r.stdout.splitlines() if ln.startswith("::error ")]
    assert ann, r.stdout
    rep = run_validation(multi)
    n_fail = sum(1 for p in rep.parts.values() for c in p.results.values() if c.failed)
    assert len(ann) == n_fail
    for ln in ann:
        props, msg = ln[len("::error ") :].split("::", 1)
        kv = dict(x.split("=", 1) for x in props.split(","))
        assert not Path(kv["file"]).is_absolute()
        assert (ws / kv["file"]).is_file(), kv["file"]  # a file of the dataset, relative to the workspace
        assert "%3A" in kv["title"] and ":" not in kv["title"]  # property values escaped as GitHub wants
    shifted = [ln for ln in ann if "title=geometry.mask_iou (train_pbr/000001)" in ln]
    assert len(shifted) == 1 and "file=ds/train_pbr/000001/mask/" in shifted[0]
    assert "| `geometry.mask_iou`" in summary.read_text()
    # outside CI: no workflow commands
    assert "::error" not in cli(multi).stdout


@pytest.mark.slow
def test_gitlab_section(multi):
    r = cli(multi, env={"GITLAB_CI": "true"})
    assert r.returncode == 1
    assert "section_start:" in r.stdout and "section_end:" in r.stdout
    assert "geometry.mask_iou (train_pbr/000001" in r.stdout


@pytest.mark.slow
def test_workers_give_the_same_report(multi, tmp_path):
    opts = ValidateOptions()
    one = run_validation(multi, opts, workers=1)
    two = run_validation(multi, opts, workers=2)
    assert one.report.results["geometry.mask_iou"].failed > 0
    assert _strip_time(one.to_dict()) == _strip_time(two.to_dict())
    assert one.images == 12 and one.instances == 60


@pytest.mark.slow
def test_sample_is_seeded_and_reported(multi, tmp_path):
    ids = list(range(40))
    a, b = sample_ids(ids, 0.25, 3, 7), sample_ids(ids, 0.25, 3, 7)
    assert a == b and len(a) == 10 and len(set(a)) == 10 and set(a) <= set(ids)
    assert sample_ids(ids, 0.25, 4, 7) != a and sample_ids(ids, 0.25, 3, 8) != a
    assert sample_ids(ids, 1.0, 3, 7) == ids and len(sample_ids([5], 0.01, 0, 0)) == 1

    junit, rp = tmp_path / "j.xml", tmp_path / "r.json"
    r = cli(multi, "--sample", "0.5", "--seed", "11", "--junit", junit, "--report", rp, "--workers", "2")
    assert r.returncode in (0, 1), r.stderr
    rep = json.loads(rp.read_text())
    assert rep["sample"] == {"fraction": 0.5, "seed": 11, "images_checked": 6, "images_total": 12}
    assert rep["images"] == 6 and rep["options"]["sample"] == 0.5
    assert "6 of 12 images (a seeded sample: --sample 0.5 --seed 11)" in r.stdout
    root = ET.parse(junit).getroot()
    assert "sample 0.5" in root.get("name")
    props = {p.get("name"): p.get("value") for p in root.iter("property")}
    assert props["sample"] == "0.5" and props["images"] == "6" and props["images_total"] == "12"
    # the same sample again (one worker): the same report
    rp2 = tmp_path / "r2.json"
    cli(multi, "--sample", "0.5", "--seed", "11", "--report", rp2)
    assert _strip_time(json.loads(rp2.read_text())) == _strip_time(rep)
    # which images: ceil(0.5 * 4) per scene, chosen from (seed, scene id)
    gt_ids = sorted(int(k) for k in json.loads((multi / "train_pbr/000000/scene_gt.json").read_text()))
    assert math.ceil(0.5 * len(gt_ids)) == 2
    assert np.all([len(sample_ids(gt_ids, 0.5, 11, s)) == 2 for s in range(3)])


def test_validate_dataset_api_writes_junit(clean, tmp_path):
    """From Python: the validator's lines, then the CI output of its outcome (bop.junit.publish)."""
    junit = tmp_path / "j.xml"
    lines = []
    res = run_validation(clean)
    report_validation(res, log=lines.append)
    publish(res, junit=junit, log=lines.append)
    assert res.passed and validate_dataset(clean, log=lambda *_: None)
    _xsd().validate(junit)
    assert ET.parse(junit).getroot().get("failures") == "0"
    assert lines[-1].startswith("validate: PASSED")


def _shard(root: Path, scene: int) -> Path:
    """A shard as the generator leaves it: a BOP dataset, its manifest and the scenes it was asked for."""
    make_dataset(root)
    if scene:
        (root / "train_pbr" / "000000").rename(root / "train_pbr" / f"{scene:06d}")
    from generator.spec.dataset_format import FORMAT_VERSION

    (root / "strawberry_synth.json").write_text(
        json.dumps(
            {
                "config": {"dataset": {"split": "train_pbr"}},
                "config_digest": "d",
                "format_version": FORMAT_VERSION,
            }
        )
    )
    (root / "requested_scenes.json").write_text(json.dumps([scene]))
    return root


@pytest.mark.parametrize("mode", ["sample", "all"])
@pytest.mark.slow
def test_merge_validates_a_sample_by_default(tmp_path, mode):
    a, b = _shard(tmp_path / "a", 0), _shard(tmp_path / "b", 1)
    args = [sys.executable, "-m", "generator", "merge", str(tmp_path / "out"), str(a), str(b)]
    if mode == "all":
        args += ["--validate", "all"]
    e = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    r = subprocess.run(args, capture_output=True, text=True, env=e, stdin=subprocess.DEVNULL)
    assert r.returncode == 0, r.stderr
    last = r.stdout.strip().splitlines()[-1]
    assert last.startswith("validate: PASSED: 2 scenes")
    if mode == "sample":  # 10 % of 2 images per scene, rounded up: one per scene
        assert "2 of 4 images (a seeded sample: --sample 0.1 --seed 0)" in last
    else:
        assert " 4 images" in last and "sample" not in last


def _copies_of_the_fixture(root: Path, scenes: int) -> Path:
    """The BlenderProc fixture's scene ``scenes`` times over (hard links: 4 images per scene)."""
    shutil.copytree(FIXTURE, root)
    sd = root / "train_pbr" / "000000"
    for s in range(1, scenes):
        for f in sd.rglob("*"):
            if f.is_file():
                g = root / "train_pbr" / f"{s:06d}" / f.relative_to(sd)
                g.parent.mkdir(parents=True, exist_ok=True)
                os.link(f, g)
    return root


def _workers_started(p: subprocess.Popen) -> int:
    """How many of the pool's spawned processes exist (Linux /proc), from their exec on."""
    n = 0
    for d in Path("/proc").iterdir():
        try:
            if d.name.isdigit() and int((d / "stat").read_text().rsplit(")", 1)[1].split()[1]) == p.pid:
                n += b"spawn_main" in (d / "cmdline").read_bytes()
        except (OSError, ValueError, IndexError):
            continue
    return n


def _interrupt(p: subprocess.Popen, report: Path, sig, workers: int, delay: float, poll: float):
    """Wait until ``workers`` pool processes exist, then ``delay`` s; send ``sig`` to the process group and
    check the stop: within 15 s, exit 128 + signal, the one-line message, no traceback, no report."""
    import time

    t0 = time.perf_counter()
    while _workers_started(p) < workers and p.poll() is None and time.perf_counter() - t0 < 120:
        time.sleep(poll)
    time.sleep(delay)
    if p.poll() is not None:  # a fast machine validated everything before the signal: nothing to interrupt
        p.communicate()
        pytest.skip("validate finished before the signal could be sent")
    t = time.perf_counter()
    os.killpg(p.pid, sig)
    try:
        _, err = p.communicate(timeout=60)
    except subprocess.TimeoutExpired:
        os.killpg(p.pid, 9)
        p.communicate()
        raise
    assert time.perf_counter() - t < 15, err
    assert p.returncode == 128 + sig, err
    assert "Traceback" not in err and f"interrupted ({sig.name})" in err, err
    assert not report.exists()  # no report of a run that did not finish


@pytest.mark.skipif(not Path("/proc/self/stat").is_file(), reason="finds the worker processes in /proc")
@pytest.mark.slow
def test_ctrl_c_stops_a_parallel_run_within_seconds(tmp_path):
    import signal

    root = _copies_of_the_fixture(tmp_path / "ds", 120)  # 480 images: far longer than the time to the signal
    p = validate_in_a_terminal(root, tmp_path / "r.json")
    _interrupt(p, tmp_path / "r.json", signal.SIGINT, workers=2, delay=2, poll=0.2)  # workers in their chunks


@pytest.mark.skipif(not Path("/proc/self/stat").is_file(), reason="finds the worker processes in /proc")
@pytest.mark.parametrize("sig,workers", [("SIGINT", 1), ("SIGINT", 2), ("SIGTERM", 2)])
@pytest.mark.slow
def test_a_signal_while_the_workers_start_stops_the_run(tmp_path, sig, workers):
    """The signal as soon as the first (second) worker process exists: the parent is still starting the
    pool and the worker is importing (a worker that took the Ctrl-C there printed its traceback; one sent
    while the parent started the first worker was lost)."""
    import signal

    root = _copies_of_the_fixture(tmp_path / "ds", 40)
    p = validate_in_a_terminal(root, tmp_path / "r.json")
    _interrupt(p, tmp_path / "r.json", getattr(signal, sig), workers=workers, delay=0, poll=0.005)


def test_validate_files_finds_datasets_and_scenes(clean, tmp_path):
    from bop.cli import dataset_targets

    root = tmp_path / "repo" / "ds"
    shutil.copytree(clean, root)
    shutil.copytree(root / "train_pbr" / "000000", root / "train_pbr" / "000004")
    r = root.resolve()
    t = dataset_targets(
        [
            root / "train_pbr/000004/scene_gt.json",
            root / "train_pbr/000004/mask/000000_000000.png",
            root / "train_pbr/000000/depth/000001.png",
            tmp_path / "repo" / "README.md",
        ]
    )
    assert t == {(r, "train_pbr"): {0, 4}}
    assert dataset_targets(
        [root / "models" / "models_info.json", root / "train_pbr/000004/scene_gt.json"]
    ) == {(r, "train_pbr"): None}  # a model changed: every scene
    assert dataset_targets([tmp_path / "elsewhere.json"]) == {}
    e = dict(os.environ, PYTHONPATH=str(ROOT))
    r2 = subprocess.run(
        [
            sys.executable,
            "-m",
            "generator",
            "validate-files",
            str(root / "train_pbr/000004/rgb/x.png"),
            str(tmp_path / "nothing.txt"),
        ],
        capture_output=True,
        text=True,
        env=e,
    )
    assert r2.returncode == 0, r2.stdout + r2.stderr
    assert "scenes [4]" in r2.stdout and "validate: PASSED: 1 scenes" in r2.stdout


def test_stopping_the_pool_waits_for_its_teardown():
    """``_terminate`` returns once the pool's manager thread has joined the killed workers and closed its
    wake-up pipe. Left running, that thread could close the pipe while the executor's exit hook wrote to it
    (Python 3.11), printing "Exception ignored ... Bad file descriptor" under the interrupt message."""
    import multiprocessing
    import time
    from concurrent.futures import ProcessPoolExecutor

    from bop.validate.pool import _terminate

    ex = ProcessPoolExecutor(2, mp_context=multiprocessing.get_context("spawn"))
    futs = [ex.submit(time.sleep, 30) for _ in range(4)]
    t0 = time.perf_counter()
    while len(getattr(ex, "_processes", None) or {}) < 2 and time.perf_counter() - t0 < 30:
        time.sleep(0.01)
    manager = getattr(ex, "_executor_manager_thread", None)
    _terminate(ex)
    assert time.perf_counter() - t0 < 30  # no worker ran its 30 s task to the end
    if manager is not None:  # CPython's pool (3.9+): its teardown is over, the exit hook has nothing to race
        assert not manager.is_alive()
    assert all(f.done() for f in futs)  # cancelled, or failed with the broken pool: nobody waits on them
