"""`strawberry-synth merge OUT IN1 IN2 ...`: shard outputs into one BOP dataset, nothing lost or duplicated.

Scene ids are global (a scene is a pure function of config, seed and scene index), so shards keep their
numbering and the merge of any partition equals one unsharded run. Inputs are refused when they are not
datasets of this generator, disagree on the config, camera.json or models, are incomplete (a scene still
``.partial``, or a requested scene missing), or overlap. The result is written next to OUT and renamed
into place when complete, then validated (a seeded sample of the images by default, or all of them).
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
from pathlib import Path

from bop.io import list_scene_dirs, misnamed_scene
from bop.paths import check_tree, plain_name, safe_join, walk_files
from common.errors import UserError

from ..spec.dataset_format import check_format
from .dataset_layout import MANIFEST, REQUESTED, read_bookkeeping


def _hash_tree(d: Path, root: Path) -> dict:
    return {str(rel): hashlib.sha256(p.read_bytes()).hexdigest() for p, rel in walk_files(d, root)}


def inspect(inp: Path) -> dict:
    """An input's manifest, split, scenes and camera.json, refused unless every path of it stays inside it."""
    from .outlock import LOCK, holder

    inp = Path(inp)
    check_tree(
        inp, ("models", "models_eval")
    )  # the manifest, camera.json, models: no symlink out of the input
    man_p = inp / MANIFEST
    run = holder(inp / LOCK)
    if run is not None:
        raise UserError(
            f"{inp}: a generate run is writing it (pid {run['pid']} on {run['host']}, lock file "
            f"{inp / LOCK}); merge it when that run has ended"
        )
    if not man_p.is_file():
        raise UserError(f"{inp}: not a strawberry-synth dataset (no {MANIFEST})")
    man = read_bookkeeping(man_p)
    try:
        split = man["config"]["dataset"]["split"]
        assert isinstance(split, str) and isinstance(man["config_digest"], str)
    except (KeyError, TypeError, AssertionError):
        raise UserError(f"{man_p}: corrupt manifest (no config.dataset.split / config_digest)") from None
    check_format(man, inp)
    where = f"{man_p} config.dataset.split"
    sdir = safe_join(
        inp, plain_name(split, where), where
    )  # read from the input: ../elsewhere or /abs refused
    check_tree(inp, (split,))
    partial = sorted(p.name for p in sdir.glob(".*.partial")) if sdir.is_dir() else []
    scenes = []
    if sdir.is_dir():
        good, bad = list_scene_dirs(inp, split)
        if bad:  # as every command does: by name, never silently left out
            raise UserError(misnamed_scene(bad[0]))
        scenes = [int(p.name) for p in good]
    req_p = inp / REQUESTED
    if not req_p.is_file():
        raise UserError(f"{inp}: incomplete: no {REQUESTED} (the run that made it did not get far)")
    requested = read_bookkeeping(req_p)
    if not (
        isinstance(requested, list) and all(isinstance(i, int) and not isinstance(i, bool) for i in requested)
    ):
        raise UserError(f"{req_p}: corrupt: must be a list of scene ids")
    if not (inp / "camera.json").is_file():
        raise UserError(f"{inp}: incomplete: camera.json missing (killed while writing models?)")
    return {
        "path": inp,
        "manifest": man,
        "split": split,
        "scenes": scenes,
        "partial": partial,
        "requested": requested,
        "camera": (inp / "camera.json").read_bytes() if (inp / "camera.json").is_file() else None,
    }


def _inside(a: Path, b: Path) -> bool:
    """a is b or inside b (paths resolved, symlinks followed)."""
    a, b = a.resolve(), b.resolve()
    return a == b or b in a.parents


def _place(src: Path, dst: Path, link: bool) -> None:
    """A hard link to (or a copy of) ``src``'s file; a symlink (inside the input) gives its target's file."""
    dst.parent.mkdir(parents=True, exist_ok=True)
    src = Path(os.path.realpath(src))  # link(2) would hard-link the symlink itself
    if link:
        try:
            os.link(src, dst)
            return
        except OSError:
            pass
    shutil.copy2(src, dst)


def merge(
    out: Path, inputs: list[Path], link: bool = True, validate: bool = True, log=print, sample: float = 0.1
) -> bool:
    out = Path(out)
    if len(inputs) < 1:
        raise UserError("merge needs at least one input folder")
    if out.exists() and not out.is_dir():
        raise UserError(f"{out}: is a file; merge writes a new dataset folder")
    if out.exists() and any(out.iterdir()):
        raise UserError(f"{out}: output folder exists and is not empty; merge writes a new dataset")
    for i in inputs:
        if not Path(i).is_dir():
            raise UserError(f"{i}: not a strawberry-synth dataset (no such folder)")
        if _inside(out, Path(i)):
            raise UserError(f"{out}: is inside the input {i} (or is it); merge never writes into its inputs")
        if _inside(Path(i), out):
            raise UserError(f"{i}: input is inside the output folder {out}")
    seen: dict[Path, Path] = {}
    for i in inputs:
        r = Path(i).resolve()
        if r in seen:
            raise UserError(f"{i}: given twice (also as {seen[r]})")
        seen[r] = i
    infos = [inspect(Path(i)) for i in inputs]
    base = infos[0]
    for x in infos[1:]:
        if x["manifest"]["config_digest"] != base["manifest"]["config_digest"]:
            raise UserError(
                f"{x['path']}: made with a different config (digest {x['manifest']['config_digest']}) "
                f"than {base['path']} ({base['manifest']['config_digest']})"
            )
        if x["camera"] != base["camera"]:
            raise UserError(f"{x['path']}/camera.json differs from {base['path']}/camera.json")
    models = {}
    for x in infos:
        h = (_hash_tree(x["path"] / "models", x["path"]), _hash_tree(x["path"] / "models_eval", x["path"]))
        if not h[0]:
            raise UserError(f"{x['path']}/models: missing")
        models[str(x["path"])] = h
    ref = models[str(base["path"])]
    for k, h in models.items():
        if h != ref:
            from .model_diff import first_model_difference

            where = first_model_difference(base["path"], Path(k))
            raise UserError(
                f"{k}/models differs from {base['path']}/models (first: {where}); shards merge only with "
                "the same models: make them once and share them (docs/reproducibility.md)"
            )
    owner: dict[int, Path] = {}
    for x in infos:
        if x["partial"]:
            raise UserError(
                f"{x['path']}: incomplete: {', '.join(x['partial'][:3])} not finished; re-run its "
                "generate command to complete it"
            )
        missing = sorted(set(x["requested"]) - set(x["scenes"]))
        if missing:
            raise UserError(f"{x['path']}: incomplete: requested scenes {missing[:5]} are missing")
        for s in x["scenes"]:
            if s in owner:
                raise UserError(
                    f"scene {s:06d} is in both {owner[s]} and {x['path']}; inputs must not overlap"
                )
            owner[s] = x["path"]
    import tempfile

    from .outlock import acquire, release

    out.parent.mkdir(parents=True, exist_ok=True)
    lock = acquire(out.parent / f".{out.name}.merge.lock", f"merge into {out}", log)  # beside OUT: OUT is new
    try:
        if out.exists() and any(out.iterdir()):  # again, under the lock: another merge may have just finished
            raise UserError(f"{out}: output folder exists and is not empty; merge writes a new dataset")
        # a fresh folder of our own beside OUT (never an existing one, never inside an input): removed on failure
        tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.merging-", dir=out.parent))
        try:
            n_files = _fill(tmp, base, infos, owner, link)
            if out.exists():
                out.rmdir()
            tmp.rename(out)
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise
    finally:
        release(lock)
    log(f"merge: {len(owner)} scenes from {len(infos)} inputs ({n_files} files) -> {out}")
    if not validate:
        return True
    from bop.validate.checks import ValidateOptions
    from bop.validate.report import validate_dataset

    # a seeded sample of each scene's images by default (sample=1.0: all of them)
    return validate_dataset(out, ValidateOptions(split=base["split"], sample=sample), log=log)


def _fill(tmp: Path, base: dict, infos: list, owner: dict, link: bool) -> int:
    split = base["split"]
    for name in ("models", "models_eval"):  # the inputs' symlinks inside them: their targets' content
        for p, rel in walk_files(base["path"] / name, base["path"]):
            _place(p, tmp / name / rel, link)
    (tmp / "camera.json").write_bytes(base["camera"])
    if base["manifest"].get("config", {}).get("output", {}).get("parts"):  # output.parts: the legend
        from ..spec.part_classes import PART_LEGEND_FILE, part_legend_bytes

        (tmp / PART_LEGEND_FILE).write_bytes(part_legend_bytes())
    man = dict(base["manifest"])
    man["merged_from"] = [str(x["path"]) for x in infos]
    (tmp / MANIFEST).write_text(json.dumps(man, indent=2) + "\n")
    (tmp / REQUESTED).write_text(json.dumps(sorted(owner)) + "\n")
    n_files = 0
    for s, src_root in sorted(owner.items()):
        src = src_root / split / f"{s:06d}"
        for p, rel in walk_files(src, src_root):
            _place(p, tmp / split / src.name / rel, link)
            n_files += 1
    from bop.targets import is_test_split, write_test_targets

    if is_test_split(split):  # the shards' targets files cover their own scenes only: enumerate them anew
        write_test_targets(tmp, split)
    return n_files
