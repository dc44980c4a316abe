"""Scale-out: shards through the OpenJD template, merge, --workers, refusals, and kill -9 at random moments."""

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from cli_runner import ROOT, generate_run, generate_start

pytestmark = pytest.mark.slow  # renders, installs or signals real processes: `make test` only


TINY = ROOT / "tests" / "data" / "tiny1.yaml"
FILES = ("scene_gt.json", "scene_gt_info.json", "scene_camera.json", "scene_gt_strawberry.json")
OPENJD = Path(sys.executable).parent / "openjd"


def gen(out, *extra, env=None, wait=True):
    """tests/data/tiny.yaml generated into ``out`` (cli_runner's helpers), asserted to succeed, or with
    ``wait=False`` the started process."""
    if not wait:
        return generate_start(TINY, out, *extra, env=env)
    r = generate_run(TINY, out, *extra, env=env)
    assert r.returncode == 0, r.stderr[-3000:]
    return r


def merge(out, *inputs):
    return subprocess.run(
        [sys.executable, "-m", "generator", "merge", str(out), *map(str, inputs)],
        cwd=ROOT,
        capture_output=True,
        text=True,
    )


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    base = tmp_path_factory.mktemp("scale")
    whole = base / "whole"
    gen(whole, "--scenes", "4", "--workers", "2")  # one run of all scenes, itself split over two processes
    if not OPENJD.exists():
        pytest.skip("openjd-cli is not installed")
    r = subprocess.run(
        [
            str(OPENJD),
            "run",
            str(ROOT / "farm/openjd/strawberry_synth.yaml"),
            "--step",
            "Merge",
            "--run-dependencies",
            "-p",
            f"ConfigFile={TINY}",
            "-p",
            f"OutputDir={base / 'farm'}",
            "-p",
            "SceneCount=4",
            "-p",
            "Shards=4",
            "-p",
            "ShardIndices=0-3",
            "-p",
            f"Python={sys.executable}",
        ],
        cwd=ROOT,
        capture_output=True,
        text=True,
        env=dict(os.environ, PYTHONPATH=str(ROOT)),
    )
    assert r.returncode == 0, r.stdout[-4000:] + r.stderr[-2000:]
    return base, whole


def test_openjd_shards_plus_merge_equal_one_run(runs):
    base, whole = runs
    merged = base / "farm" / "dataset"
    shards = sorted((base / "farm" / "shards").iterdir())
    assert len(shards) == 4
    for s in range(4):
        for f in FILES:
            a = (whole / "train_pbr" / f"{s:06d}" / f).read_bytes()
            b = (merged / "train_pbr" / f"{s:06d}" / f).read_bytes()
            assert a == b, (s, f)
    from bop.validate.report import validate_dataset

    assert validate_dataset(merged, log=lambda *_: None)


def test_merge_refuses_overlap_config_and_incomplete(runs, tmp_path):
    base, whole = runs
    shards = sorted((base / "farm" / "shards").iterdir())
    r = merge(tmp_path / "o1", shards[0], whole)
    assert r.returncode == 2 and "inputs must not overlap" in r.stderr
    other = tmp_path / "other"
    shutil.copytree(shards[1], other)
    man = json.loads((other / "strawberry_synth.json").read_text())
    man["config_digest"] = "0" * 16
    (other / "strawberry_synth.json").write_text(json.dumps(man))
    r = merge(tmp_path / "o2", shards[0], other)
    assert r.returncode == 2 and "different config" in r.stderr
    part = tmp_path / "part"
    shutil.copytree(shards[2], part)
    d = next((part / "train_pbr").iterdir())
    d.rename(d.parent / f".{d.name}.partial")
    r = merge(tmp_path / "o3", shards[0], part)
    assert r.returncode == 2 and "incomplete" in r.stderr
    assert not (tmp_path / "o3").exists()
    r = merge(tmp_path / "o4", shards[0], tmp_path / "nothing")
    assert r.returncode == 2 and "not a strawberry-synth dataset" in r.stderr
    # models made elsewhere (another CPU once gave other last bits): the refusal names the file and the value
    moved = tmp_path / "moved"
    shutil.copytree(shards[3], moved)
    info_p = moved / "models" / "models_info.json"
    info = json.loads(info_p.read_text())
    was = info["2"]["min_y"]
    info["2"]["min_y"] = was - 0.036
    info_p.write_text(json.dumps(info))
    r = merge(tmp_path / "o5", shards[0], moved)
    assert r.returncode == 2 and "models differs" in r.stderr, r.stderr
    assert f"models/models_info.json: 2.min_y: {was!r} vs {was - 0.036!r}" in r.stderr, r.stderr
    assert not (tmp_path / "o5").exists()


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_kill9_at_a_random_moment_never_leaves_a_mergeable_shard(runs, tmp_path, seed):
    base, whole = runs
    shards = sorted((base / "farm" / "shards").iterdir())
    delay = np.random.default_rng(seed).uniform(0.2, 9.0)
    out = tmp_path / "victim"
    env = {"STRAWBERRY_SYNTH_VIEW_DELAY_S": "3"}
    p = gen(out, "--scenes", "1:3", env=env, wait=False)
    time.sleep(delay)
    p.send_signal(signal.SIGKILL)
    p.wait()
    r = merge(tmp_path / "m", shards[0], out)
    assert r.returncode != 0, f"merge accepted a shard killed after {delay:.1f} s"
    assert not (tmp_path / "m").exists()
    gen(out, "--scenes", "1:3")  # resume
    r = merge(tmp_path / "m", shards[0], out, shards[3])
    assert r.returncode == 0, r.stderr[-2000:]
    for s in range(4):
        assert (tmp_path / "m" / "train_pbr" / f"{s:06d}" / "scene_gt.json").read_bytes() == (
            whole / "train_pbr" / f"{s:06d}" / "scene_gt.json"
        ).read_bytes()


def test_dask_executor_survives_a_killed_worker(runs, tmp_path, monkeypatch):
    """A LocalCluster; one worker is killed (SIGKILL) mid-task; the task is retried, output complete once."""
    distributed = pytest.importorskip("distributed")
    import threading

    from generator.run.executors import run_dask
    from generator.spec.config import load_config

    base, whole = runs
    monkeypatch.setenv("STRAWBERRY_SYNTH_VIEW_DELAY_S", "4")
    monkeypatch.setenv("PYTHONPATH", str(ROOT))
    cfg = load_config(TINY)
    out = tmp_path / "dask"
    killed = {}
    real_client = distributed.Client

    class SpyClient(real_client):  # record the cluster's worker pids, then kill one mid-task
        def __init__(self, *a, **kw):
            super().__init__(*a, **kw)
            pids = self.run(os.getpid)

            def killer():
                shards = tmp_path / "dask.shards"
                t0 = time.time()
                while time.time() - t0 < 120:
                    if list(shards.glob("*/train_pbr/.*.partial/views/*.json")):
                        victim = sorted(pids.values())[0]
                        os.kill(victim, signal.SIGKILL)
                        killed["pid"] = victim
                        return
                    time.sleep(0.1)

            threading.Thread(target=killer, daemon=True).start()

    monkeypatch.setattr(distributed, "Client", SpyClient)
    ok = run_dask(cfg, out, range(0, 4), "local", scenes_per_task=1, local_workers=2, log=lambda *_: None)
    assert killed, "no worker was killed"
    assert ok
    scenes = sorted(p.name for p in (out / "train_pbr").iterdir())
    assert scenes == [f"{s:06d}" for s in range(4)]
    for s in range(4):
        for f in FILES:
            assert (out / "train_pbr" / f"{s:06d}" / f).read_bytes() == (
                whole / "train_pbr" / f"{s:06d}" / f
            ).read_bytes(), (s, f)
