"""Hostile paths are confined: nothing written outside OUT, nothing read from outside the dataset, one run
at a time per --out, and a --dry-run that refuses what a real run refuses.

Table-driven and in-process (``generator.cli.main``); each case builds its hostile input from a copy of
the independently built BOP dataset of ``bop_fixture`` (a generator "shard" is that plus a hand-written
``strawberry_synth.json``). Every case checks the exit code, that the message names the offending path,
that no traceback is printed, that nothing beside OUT changed (a sentinel folder and the case's files
outside the dataset are snapshotted before and after) and that the outside secret appears in no file the
command wrote. A few cases run a true second process (the lock holder, a SIGINT).
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
from pathlib import Path

import pytest
from bop_fixture import make_dataset
from cli_runner import ROOT, generate_run

from generator.cli import main

TINY = ROOT / "tests" / "data" / "tiny.yaml"
SECRET = "SECRET-7f3a-do-not-publish"
SCENE = Path("train_pbr") / "000000"


@pytest.fixture(scope="module")
def base(tmp_path_factory):
    return make_dataset(tmp_path_factory.mktemp("paths") / "base")


def tree(p: Path) -> dict:
    """Every entry under ``p`` (not following symlinks): file hashes, link targets, folders."""
    out = {}
    for dp, dns, fns in os.walk(p):
        for n in dns + fns:
            q = Path(dp) / n
            k = str(q.relative_to(p))
            if q.is_symlink():
                out[k] = "-> " + os.readlink(q)
            elif q.is_dir():
                out[k] = "dir"
            elif q.is_file():
                out[k] = hashlib.sha256(q.read_bytes()).hexdigest()
            else:
                out[k] = "special"
    return out


class Case:
    """What a case builds: the command line, the paths that must stay untouched, the expected outcome."""

    def __init__(self, t: Path, base: Path):
        self.t = t
        self.out = t / "OUT"
        self.outside = t / "outside"  # files an attacker points at: a sentinel beside OUT
        self.outside.mkdir()
        (self.outside / "secret.txt").write_text(SECRET + "\n")
        (self.outside / "secret.json").write_text(json.dumps({"fx": SECRET}))
        shutil.copytree(base / SCENE, self.outside / "scene")
        (self.outside / "scene" / "scene_gt.json").write_text(
            (base / SCENE / "scene_gt.json").read_text().replace("}", f', "note": "{SECRET}"}}', 1)
        )
        self.base = base

    def dataset(self, name="ds") -> Path:
        d = self.t / name
        shutil.copytree(self.base, d, symlinks=True)
        return d

    def shard(self, name="shard", scene=0, split="train_pbr") -> Path:
        """A generator output folder (as merge reads it) with one scene ``scene``."""
        d = self.dataset(name)
        if scene != 0:
            (d / "train_pbr" / "000000").rename(d / "train_pbr" / f"{scene:06d}")
        (d / "strawberry_synth.json").write_text(
            json.dumps(
                {
                    "format_version": 2,
                    "config_digest": "0123456789abcdef",
                    "config": {"dataset": {"split": split}},
                }
            )
        )
        (d / "requested_scenes.json").write_text(json.dumps([scene]))
        return d


def _link(path: Path, target: Path) -> None:
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path)
    elif path.exists() or path.is_symlink():
        path.unlink()
    path.symlink_to(target)


# ------------------------------------------------------------------------------------------------------------
# Families 1 and 2: each case returns (argv, needles, exit code); the secret must never appear in what is written


def merge_split_dotdot(c: Case):
    s = c.shard(split="../elsewhere")
    shutil.copytree(s / "train_pbr", c.t / "elsewhere")  # what the old merge read from and linked out
    return (
        ["merge", c.out, s, "--no-validate"],
        ["strawberry_synth.json", "config.dataset.split", "../elsewhere"],
        2,
    )


def merge_split_absolute(c: Case):
    s = c.shard(split=str(c.outside))
    return ["merge", c.out, s, "--no-validate"], ["config.dataset.split", str(c.outside)], 2


def merge_scene_symlink_out(c: Case):
    s = c.shard()
    (s / "train_pbr" / "000001").symlink_to(c.outside / "scene")
    (s / "requested_scenes.json").write_text("[0, 1]")
    return ["merge", c.out, s, "--no-validate"], ["train_pbr/000001", "symlink", "outside the dataset"], 2


def merge_file_symlink_out(c: Case):
    s = c.shard()
    _link(s / SCENE / "rgb" / "000000.png", c.outside / "secret.txt")
    return ["merge", c.out, s, "--no-validate"], ["rgb/000000.png", "outside the dataset"], 2


def merge_models_symlink_out(c: Case):
    s = c.shard()
    shutil.copytree(s / "models", c.outside / "models")
    _link(s / "models", c.outside / "models")
    return ["merge", c.out, s, "--no-validate"], [f"{s / 'models'}", "outside the dataset"], 2


def merge_manifest_symlink_out(c: Case):
    s = c.shard()
    (c.outside / "man.json").write_text(
        (s / "strawberry_synth.json").read_text().replace("}}}", f'}}}}, "x": "{SECRET}"}}')
    )
    _link(s / "strawberry_synth.json", c.outside / "man.json")
    return ["merge", c.out, s, "--no-validate"], ["strawberry_synth.json", "outside the dataset"], 2


def merge_link_named_like_a_workflow_command(c: Case):
    s = c.shard()
    (s / SCENE / "x\n::error file=a::pwned").symlink_to(str(c.outside) + "/\n::warning::also")
    return ["merge", c.out, s, "--no-validate"], ["outside the dataset", "\\n::error"], 2


def merge_short_scene_name(c: Case):
    s = c.shard()
    (s / SCENE).rename(s / "train_pbr" / "1")
    (s / "requested_scenes.json").write_text("[1]")
    return ["merge", c.out, s, "--no-validate"], ["train_pbr/1", "6-digit"], 2


def merge_symlink_loop(c: Case):
    s = c.shard()
    (s / SCENE / "a").symlink_to(s / SCENE / "b")
    (s / SCENE / "b").symlink_to(s / SCENE / "a")
    return ["merge", c.out, s, "--no-validate"], ["symlink loop"], 2


def merge_inside_symlinks_are_their_targets(c: Case):
    """Allowed: a symlink inside the input is read as its target; OUT holds files, never links."""
    s = c.shard()
    (s / SCENE / "rgb").rename(s / "rgb_store")
    (s / SCENE / "rgb").symlink_to(Path("..") / ".." / "rgb_store")
    _link(s / SCENE / "scene_camera.json", Path("scene_camera_real.json"))
    shutil.copy(c.base / SCENE / "scene_camera.json", s / SCENE / "scene_camera_real.json")
    return ["merge", c.out, s], ["merge: 1 scenes", "PASSED"], 0


def coco_scene_symlink_out(c: Case):
    d = c.dataset()
    (d / "train_pbr" / "000001").symlink_to(c.outside / "scene")
    return ["export-coco", d], ["train_pbr/000001", "outside the dataset"], 2


def coco_mask_symlink_out(c: Case):
    d = c.dataset()
    _link(d / SCENE / "mask_visib" / "000000_000000.png", c.outside / "secret.txt")
    return ["export-coco", d, "--out", c.out / "coco.json"], ["mask_visib/000000_000000.png", "symlink"], 2


def coco_short_scene_name(c: Case):
    d = c.dataset()
    shutil.copytree(d / SCENE, d / "train_pbr" / "1")
    return ["export-coco", d, "--out", c.out / "coco.json"], ["train_pbr/1", "6-digit"], 2


def report_camera_symlink_out(c: Case):
    d = c.dataset()
    _link(d / "camera.json", c.outside / "secret.json")
    return ["report", d, "--out", c.out], ["camera.json", "outside the dataset"], 2


def report_rgb_symlink_out(c: Case):
    d = c.dataset()
    shutil.copy(c.base / SCENE / "rgb" / "000000.png", c.outside / "photo.png")
    with open(c.outside / "photo.png", "ab") as f:
        f.write(SECRET.encode())  # trailing bytes after IEND: still a decodable PNG
    _link(d / SCENE / "rgb" / "000000.png", c.outside / "photo.png")
    return ["report", d, "--out", c.out, "--no-validate"], ["rgb/000000.png", "outside the dataset"], 2


def report_manifest_symlink_out(c: Case):
    d = c.dataset()
    (c.outside / "m.json").write_text(json.dumps({"config": {"x": SECRET}}))
    (d / "strawberry_synth.json").symlink_to(c.outside / "m.json")
    return ["report", d, "--out", c.out, "--no-validate"], ["strawberry_synth.json", "outside the dataset"], 2


def report_scene_dir_symlink_out(c: Case):
    d = c.dataset()
    _link(d / SCENE, c.outside / "scene")
    return ["report", d, "--out", c.out], ["train_pbr/000000", "outside the dataset"], 2


def report_root_symlink_is_fine(c: Case):
    """The dataset folder itself may be a symlink (the user named it): resolved first, then checked."""
    d = c.dataset()
    (c.t / "via").symlink_to(d)
    return ["report", c.t / "via", "--out", c.out], ["wrote", "index.html"], 0


def validate_gt_symlink_out(c: Case):
    d = c.dataset()
    _link(d / SCENE / "scene_gt.json", c.outside / "scene" / "scene_gt.json")
    return ["validate", d], ["scene_gt.json", "outside the dataset"], 2


def validate_short_scene_name(c: Case):
    d = c.dataset()
    shutil.copytree(d / SCENE, d / "train_pbr" / "1")
    return ["validate", d, "--ci", "none"], ["train_pbr/1", "6-digit", "structure.files"], 1


def validate_fifo(c: Case):
    d = c.dataset()
    p = d / SCENE / "rgb" / "000000.png"
    p.unlink()
    os.mkfifo(p)  # reading it would block forever
    return ["validate", d], ["rgb/000000.png", "FIFO"], 2


def validate_files_short_scene_name(c: Case):
    d = c.dataset()
    shutil.copytree(d / SCENE, d / "train_pbr" / "1")
    return ["validate-files", d / "train_pbr" / "1" / "scene_gt.json"], ["train_pbr/1", "6-digit"], 1


def validate_files_symlink_loop(c: Case):
    (c.t / "loop").symlink_to(c.t / "loop")
    return ["validate-files", c.t / "loop"], ["loop", "cannot be resolved"], 2


def visualize_rgb_symlink_out(c: Case):
    d = c.dataset()
    _link(d / SCENE / "rgb", c.outside / "scene" / "rgb")
    return ["visualize", d, "--out", c.out], ["rgb", "outside the dataset"], 2


def stats_info_symlink_out(c: Case):
    d = c.dataset()
    _link(d / SCENE / "scene_gt_info.json", c.outside / "scene" / "scene_gt_info.json")
    return ["stats", d, "--out", c.out], ["scene_gt_info.json", "outside the dataset"], 2


def stats_models_info_dotdot_link(c: Case):
    d = c.dataset()
    _link(d / "models" / "models_info.json", Path("..") / ".." / "outside" / "secret.json")
    return ["stats", d, "--out", c.out], ["models_info.json", "outside the dataset"], 2


PATH_CASES = [
    (f.__name__, f)
    for f in (
        merge_split_dotdot,
        merge_split_absolute,
        merge_scene_symlink_out,
        merge_file_symlink_out,
        merge_models_symlink_out,
        merge_manifest_symlink_out,
        merge_link_named_like_a_workflow_command,
        merge_short_scene_name,
        merge_symlink_loop,
        merge_inside_symlinks_are_their_targets,
        coco_scene_symlink_out,
        coco_mask_symlink_out,
        coco_short_scene_name,
        report_camera_symlink_out,
        report_rgb_symlink_out,
        report_manifest_symlink_out,
        report_scene_dir_symlink_out,
        report_root_symlink_is_fine,
        validate_gt_symlink_out,
        validate_short_scene_name,
        validate_fifo,
        validate_files_short_scene_name,
        validate_files_symlink_loop,
        visualize_rgb_symlink_out,
        stats_info_symlink_out,
        stats_models_info_dotdot_link,
    )
]


def _written(root: Path, before: dict) -> list[Path]:
    """The files under ``root`` that the command created or changed."""
    return [
        root / k
        for k, v in tree(root).items()
        if before.get(k) != v and (root / k).is_file() and not (root / k).is_symlink()
    ]


@pytest.mark.parametrize("case", PATH_CASES, ids=[c[0] for c in PATH_CASES])
def test_paths_stay_inside(case, tmp_path, base, capsys):
    c = Case(tmp_path, base)
    argv, needles, want = case[1](c)
    beside = {p.name for p in tmp_path.iterdir()} - {"OUT"}
    outside = tree(c.outside)
    everything = tree(tmp_path)
    rc = main([str(a) for a in argv])
    cap = capsys.readouterr()
    text = cap.out + cap.err
    assert rc == want, f"exit {rc}, wanted {want}:\n{text[-3000:]}"
    assert "Traceback" not in text
    for n in needles:
        assert n in text, f"{n!r} not in the message:\n{text[-3000:]}"
    if want == 2:
        assert len(cap.err.strip().splitlines()) == 1, cap.err
        assert not [ln for ln in text.splitlines() if ln.startswith("::")], "a line a CI runner would obey"
    assert tree(c.outside) == outside, "a file outside the dataset and OUT was written"
    assert {p.name for p in tmp_path.iterdir()} - {"OUT"} == beside, "something was left beside OUT"
    for p in _written(
        tmp_path, everything
    ):  # no outside content in anything the command wrote (the report above all)
        assert SECRET.encode() not in p.read_bytes(), f"{p} holds content from outside the dataset"
    if c.out.is_dir():
        assert not [p for p in c.out.rglob("*") if p.is_symlink()], "OUT holds a symlink"
    if case[0] == "merge_inside_symlinks_are_their_targets":
        got = c.out / SCENE / "rgb" / "000000.png"
        assert got.is_file() and got.read_bytes() == (base / SCENE / "rgb" / "000000.png").read_bytes()


def test_symlink_inside_a_dataset_is_read_as_its_target(tmp_path, base, capsys):
    """validate, stats and export-coco accept links that stay inside; export-coco writes into the link's target."""
    d = tmp_path / "ds"
    shutil.copytree(base, d)
    (d / SCENE / "mask_visib").rename(d / "masks_store")
    (d / SCENE / "mask_visib").symlink_to(Path("..") / ".." / "masks_store")
    assert main(["validate", str(d), "--ci", "none"]) == 0, capsys.readouterr().out
    assert main(["export-coco", str(d)]) == 0
    assert (d / SCENE / "scene_gt_coco.json").is_file()
    assert main(["stats", str(d), "--out", str(tmp_path / "st")]) == 0


def test_trainer_dataset_refuses_a_symlink_out(tmp_path, base):
    from bop.paths import UnsafePathError
    from trainer.data import list_images

    d = tmp_path / "ds"
    shutil.copytree(base, d)
    _link(d / SCENE / "rgb" / "000001.png", base / SCENE / "rgb" / "000001.png")
    with pytest.raises(UnsafePathError, match="rgb/000001.png.*outside the dataset"):
        list_images(d, "train_pbr")


@pytest.mark.parametrize(
    "rel, ok",
    [
        ("train_pbr", True),
        ("a/b", True),
        ("../x", False),
        ("/etc", False),
        ("a/../../x", False),
        ("", False),
        ("a\0b", False),
        ("..", False),
    ],
)
def test_safe_join(tmp_path, rel, ok):
    from bop.paths import UnsafePathError, safe_join

    if ok:
        assert safe_join(tmp_path, rel, "f.json key") == tmp_path / rel
    else:
        with pytest.raises(UnsafePathError, match="f.json key"):
            safe_join(tmp_path, rel, "f.json key")


# ------------------------------------------------------------------------------------------------------------
# Family 7: one run at a time per --out


HOLD = (
    "import sys, time; from pathlib import Path; from generator.run.outlock import acquire; "
    "acquire(Path(sys.argv[1])); print('held', flush=True); time.sleep(120)"
)


@pytest.fixture
def holder(tmp_path):
    """Another process holding a lock file (given by the test), via the same function generate uses."""
    procs = []

    def start(lock: Path):
        lock.parent.mkdir(parents=True, exist_ok=True)
        p = subprocess.Popen(
            [sys.executable, "-c", HOLD, str(lock)], cwd=ROOT, stdout=subprocess.PIPE, text=True
        )
        procs.append(p)
        assert p.stdout.readline().strip() == "held"
        return p

    yield start
    for p in procs:
        p.kill()
        p.wait()


def _lock_generate(c: Case, start):
    from generator.run.outlock import LOCK

    c.out.mkdir()
    p = start(c.out / LOCK)
    return ["generate", "--config", TINY, "--out", c.out, "--quiet"], [str(c.out / LOCK), f"pid {p.pid}"]


def _lock_generate_dry_run(c: Case, start):
    argv, needles = _lock_generate(c, start)
    return argv + ["--dry-run"], needles


def _lock_generate_workers(c: Case, start):
    argv, needles = _lock_generate(c, start)
    return argv + ["--workers", "2"], needles


def _lock_merge(c: Case, start):
    s = c.shard()
    p = start(c.t / ".OUT.merge.lock")
    return ["merge", c.out, s, "--no-validate"], [".OUT.merge.lock", f"pid {p.pid}"]


def _lock_merge_input_being_written(c: Case, start):
    from generator.run.outlock import LOCK

    s = c.shard()
    p = start(s / LOCK)
    return ["merge", c.out, s, "--no-validate"], [str(s), "a generate run is writing it", f"pid {p.pid}"]


LOCK_CASES = [
    (f.__name__[1:], f)
    for f in (
        _lock_generate,
        _lock_generate_dry_run,
        _lock_generate_workers,
        _lock_merge,
        _lock_merge_input_being_written,
    )
]


@pytest.mark.parametrize("case", LOCK_CASES, ids=[c[0] for c in LOCK_CASES])
def test_second_run_refused_while_the_first_holds_the_lock(case, tmp_path, base, holder, capsys):
    c = Case(tmp_path, base)
    argv, needles = case[1](c, holder)
    before = tree(tmp_path)
    rc = main([str(a) for a in argv])
    err = capsys.readouterr().err
    assert rc == 2 and "Traceback" not in err, err
    assert len(err.strip().splitlines()) == 1, err
    for n in needles:
        assert n in err, err
    assert tree(tmp_path) == before, "the refused run wrote something"


def test_stale_lock_is_taken_over_with_a_message(tmp_path):
    from generator.run.outlock import LOCK, acquire, release

    dead = subprocess.Popen(["true"])
    dead.wait()
    lock = tmp_path / LOCK
    lock.write_text(json.dumps({"pid": dead.pid, "host": socket.gethostname(), "started": "earlier"}))
    said = []
    acquire(lock, log=said.append)
    assert json.loads(lock.read_text())["pid"] == os.getpid()
    assert len(said) == 1 and "stale lock" in said[0] and str(dead.pid) in said[0] and str(lock) in said[0]
    release(lock)
    assert not lock.exists()


def test_lock_of_a_reused_pid_or_another_host(tmp_path):
    from generator.run.outlock import LOCK, LockedError, acquire

    lock = tmp_path / LOCK
    lock.write_text(json.dumps({"pid": os.getpid(), "host": "farm-node-7", "started": "x"}))
    with pytest.raises(LockedError, match="on host farm-node-7.*delete the lock file"):
        acquire(lock)
    # our own pid, but a start time that is not ours: a dead run whose pid was reused
    lock.write_text(json.dumps({"pid": os.getpid(), "host": socket.gethostname(), "start": "1"}))
    said = []
    acquire(lock, log=said.append)
    assert said and "stale" in said[0]


@pytest.mark.parametrize("exc", [RuntimeError, KeyboardInterrupt])
def test_lock_released_on_errors_and_ctrl_c(tmp_path, exc):
    from generator.run.outlock import LOCK, locked

    out = tmp_path / "new" / "o"
    with pytest.raises(exc), locked(out):
        assert (out / LOCK).is_file()
        raise exc()
    assert not (tmp_path / "new").exists(), "a run that wrote nothing leaves no folder behind"
    (tmp_path / "kept").mkdir()
    with locked(tmp_path / "kept"):
        (tmp_path / "kept" / "f").write_text("x")
    assert [p.name for p in (tmp_path / "kept").iterdir()] == ["f"]


def test_lock_released_when_sigint_ends_the_process(tmp_path):
    """The interrupt watcher ends a rendering process at once (os._exit): it removes the lock first."""
    from generator.run.outlock import LOCK

    code = (
        "import sys, time; from pathlib import Path; from generator.run.outlock import locked; "
        "from generator.run.interrupts import install\nwith locked(Path(sys.argv[1])):\n    install(); "
        "print('held', flush=True); time.sleep(60)"
    )
    out = tmp_path / "o"
    p = subprocess.Popen(
        [sys.executable, "-c", code, str(out)],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    assert p.stdout.readline().strip() == "held"
    assert (out / LOCK).is_file()
    p.send_signal(signal.SIGINT)
    assert p.wait(timeout=20) == 130
    assert "interrupted (SIGINT)" in p.stderr.read()
    assert not (out / LOCK).exists()


# ------------------------------------------------------------------------------------------------------------
# --dry-run and resume: the same input checks as a real run; a damaged manifest or view record named


def _folder_for(cfg_path: Path, out: Path, **edit) -> Path:
    """An output folder as a run killed in scene 0 leaves it (manifest, requested scenes, one view record)."""
    from generator.spec.config import load_config

    cfg = load_config(cfg_path)
    out.mkdir(parents=True)
    (out / "strawberry_synth.json").write_text(
        json.dumps(
            {"format_version": 2, "config_digest": cfg.digest(), "config": cfg.model_dump(mode="json")}
        )
    )
    (out / "requested_scenes.json").write_text("[0]")
    views = out / "train_pbr" / ".000000.partial" / "views"
    views.mkdir(parents=True)
    (views / "000000.json").write_text(json.dumps({"gt": [], "gt_info": [], "camera": {}, "extra": []}))
    return out


def _dry_foreign(t: Path):
    (t / "o").mkdir()
    (t / "o" / "holiday.jpg").write_bytes(b"\xff\xd8")
    return [], ["not a strawberry-synth dataset"], 2


def _dry_other_config(t: Path):
    _folder_for(TINY, t / "o")
    return ["--seed", "99"], ["different config"], 2


def _dry_damaged_manifest(t: Path):
    _folder_for(TINY, t / "o")
    (t / "o" / "strawberry_synth.json").write_bytes(b"\x00{")
    return [], ["strawberry_synth.json", "corrupt"], 2


def _dry_damaged_view_record(t: Path):
    _folder_for(TINY, t / "o")
    (t / "o" / "train_pbr" / ".000000.partial" / "views" / "000001.json").write_text('{"gt": [')
    return [], [".000000.partial/views/000001.json", "damaged view record"], 2


def _dry_view_record_not_an_object(t: Path):
    _folder_for(TINY, t / "o")
    (t / "o" / "train_pbr" / ".000000.partial" / "views" / "000001.json").write_text("[1, 2]")
    return [], ["views/000001.json", "not an object"], 2


def _dry_view_record_bad_name(t: Path):
    _folder_for(TINY, t / "o")
    (t / "o" / "train_pbr" / ".000000.partial" / "views" / "x.json").write_text("{}")
    return [], ["views/x.json", "not a view record name"], 2


def _dry_bad_assets(t: Path):
    bad = t / "bad_variants.json"
    bad.write_text("{not json")
    return ["--assets", bad], [str(bad)], 2


def _dry_partial_scene_symlink_out(t: Path):
    _folder_for(TINY, t / "o")
    (t / "elsewhere").mkdir()
    (t / "o" / "train_pbr" / ".000000.partial").rename(t / "elsewhere" / "p")
    (t / "o" / "train_pbr" / ".000000.partial").symlink_to(t / "elsewhere" / "p")
    return [], [".000000.partial", "outside the dataset"], 2


def _dry_resume_ok(t: Path):
    _folder_for(TINY, t / "o")
    return [], ["resume (same config)", "scene 000000: 1 of 2 views done; to render: 1"], 0


DRY_CASES = [
    (f.__name__[5:], f)
    for f in (
        _dry_foreign,
        _dry_other_config,
        _dry_damaged_manifest,
        _dry_damaged_view_record,
        _dry_view_record_not_an_object,
        _dry_view_record_bad_name,
        _dry_bad_assets,
        _dry_partial_scene_symlink_out,
        _dry_resume_ok,
    )
]


@pytest.mark.parametrize("case", DRY_CASES, ids=[c[0] for c in DRY_CASES])
def test_dry_run_checks_what_a_real_run_checks(case, tmp_path, capsys):
    extra, needles, want = case[1](tmp_path)
    before = tree(tmp_path)
    rc = main(
        ["generate", "--config", str(TINY), "--out", str(tmp_path / "o"), "--dry-run", *map(str, extra)]
    )
    cap = capsys.readouterr()
    text = cap.out + cap.err
    assert rc == want, text[-3000:]
    assert "Traceback" not in text
    for n in needles:
        assert n in text, text[-3000:]
    if want:
        assert "refused" not in cap.out and len(cap.err.strip().splitlines()) == 1, text
    assert tree(tmp_path) == before, "a dry run wrote something"


@pytest.mark.slow
def test_real_run_names_a_damaged_view_record_before_rendering(tmp_path):
    """The real run refuses the same folder as its dry run, before any render and without touching it."""
    out = _folder_for(TINY, tmp_path / "o")
    rec = out / "train_pbr" / ".000000.partial" / "views" / "000001.json"
    rec.write_bytes(b"\xff\xfe")
    before = tree(tmp_path)
    r = generate_run(TINY, out)
    assert r.returncode == 2, r.stderr[-3000:]
    assert "Traceback" not in r.stderr and str(rec) in r.stderr and "damaged view record" in r.stderr, (
        r.stderr
    )
    assert tree(tmp_path) == before
