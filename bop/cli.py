"""`strawberry-bop`: the BOP tools' command line (validate, validate-files, visualize, stats, report,
export-coco, export yolo), for any BOP dataset; bpy-free. ``strawberry-synth`` offers the same commands (its parser adds
them from here), so ``strawberry-synth validate`` and ``strawberry-bop validate`` are one command."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from common.cli import need_dir, need_file, run_command_line, say, version
from common.errors import UserError, failure_message

from .extras_registry import registered


def need_dataset(p: Path) -> None:
    p = Path(p)
    if not p.exists():
        raise UserError(f"DATASET {p}: does not exist")
    if not p.is_dir():
        raise UserError(f"DATASET {p}: is a file; a BOP dataset folder is needed")


def check_validate_flags(a) -> None:
    import math

    need_dataset(Path(a.dataset))
    if a.max_images < 0:
        raise UserError(f"--max-images: must be 0 (all images) or a positive count, got {a.max_images}")
    for flag, v, lo, hi in (
        ("--delta", a.delta, 0.0, math.inf),
        ("--min-iou", a.min_iou, 0.0, 1.0),
        ("--max-depth-error", a.max_depth_error, 0.0, math.inf),
    ):
        if not (math.isfinite(v) and lo <= v <= hi):
            raise UserError(f"{flag}: must be a finite number in [{lo}, {hi}], got {v}")
    if a.scenes is not None:
        if not a.scenes:
            raise UserError("--scenes: give at least one scene id (or leave the flag out to check all)")
        bad = [s for s in a.scenes if s < 0]
        if bad:
            raise UserError(f"--scenes: scene ids are >= 0, got {bad}")
    if a.report:
        need_file(Path(a.report), "--report")


def _cmd_validate(a):
    from .junit import detect_ci, publish
    from .validate.checks import ValidateOptions
    from .validate.pool import run_validation
    from .validate.report import report_validation

    check_validate_flags(a)
    opts = ValidateOptions(
        split=a.split,
        scenes=a.scenes,
        delta=a.delta,
        min_iou=a.min_iou,
        max_depth_err_mm=a.max_depth_error,
        models_sub=a.models,
        max_images=a.max_images,
        sample=a.sample,
        seed=a.seed,
        max_pixels=a.max_pixels,
        strict_pixels=a.strict_pixels,
    )
    for flag, val in (("--junit", a.junit), ("--report", a.report)):
        if val and Path(val).is_dir():
            raise UserError(f"{flag} {val}: is a folder; give the file to write")
    ci = detect_ci() if a.ci == "auto" else (None if a.ci == "none" else a.ci)
    res = run_validation(Path(a.dataset), opts, workers=a.workers)
    report_validation(res, report=Path(a.report) if a.report else None)
    publish(res, junit=Path(a.junit) if a.junit else None, ci=ci)
    return 0 if res.passed else 1


def dataset_targets(files) -> dict:
    """{(dataset root, split): changed scene ids, or None for all} for files inside BOP datasets (the nearest
    folder above a file that holds camera.json is its dataset); files elsewhere are ignored."""
    from .io import is_id, is_scene_name

    targets: dict = {}
    for f in files:
        try:
            p = Path(f).resolve()
        except (OSError, RuntimeError) as e:  # a symlink loop (RuntimeError before Python 3.13), ELOOP
            raise UserError(f"{f}: cannot be resolved ({failure_message(e) or e})") from None
        root = next((d for d in p.parents if (d / "camera.json").is_file()), None)
        if root is None:
            continue
        rel = p.relative_to(root).parts
        if len(rel) >= 3 and is_scene_name(rel[1]):  # SPLIT/SCENE/... (a misnamed one: the whole split)
            key = (root, rel[0])
            if targets.get(key, set()) is not None:
                targets.setdefault(key, set()).add(int(rel[1]))
            continue
        # camera.json, models/...: every split of the dataset, every scene
        splits = sorted(
            d.name
            for d in root.iterdir()
            if d.is_dir()
            and any((s / "scene_gt.json").is_file() for s in d.iterdir() if s.is_dir() and is_id(s.name))
        )
        for sp in splits or ["train_pbr"]:
            targets[(root, sp)] = None
    return targets


def _cmd_validate_files(a):
    from .junit import detect_ci, publish
    from .validate.checks import ValidateOptions
    from .validate.pool import run_validation
    from .validate.report import report_validation

    targets = dataset_targets(a.files)
    rc = 0
    for (root, split), scenes in sorted(targets.items(), key=lambda kv: (str(kv[0][0]), kv[0][1])):
        say(f"== {root} ({split}" + (f", scenes {sorted(scenes)}" if scenes else ", all scenes") + ")")
        opts = ValidateOptions(
            split=split,
            scenes=sorted(scenes) if scenes else None,
            sample=a.sample,
            seed=a.seed,
            max_pixels=a.max_pixels,
        )
        res = run_validation(root, opts, workers=a.workers)
        report_validation(res)
        publish(res, ci=detect_ci())
        rc = max(rc, 0 if res.passed else 1)
    if not targets:
        say(
            "validate-files: none of the files is inside a BOP dataset (a folder with camera.json); nothing to do"
        )
    return rc


def _cmd_visualize(a):
    from .visualize import visualize_dataset

    need_dataset(Path(a.dataset))
    need_dir(Path(a.out), "--out")
    if a.max < 1:
        raise UserError(f"--max: must be at least 1, got {a.max}")
    n = visualize_dataset(Path(a.dataset), Path(a.out), split=a.split, max_images=a.max)
    say(f"wrote {n} overlays and a contact sheet to {a.out}")


def _cmd_stats(a):
    from .stats import dataset_stats

    need_dataset(Path(a.dataset))
    need_dir(Path(a.out), "--out")
    summary = dataset_stats(Path(a.dataset), Path(a.out), split=a.split)
    say(summary)


def _cmd_report(a):
    import tempfile

    from .paths import check_dataset
    from .report import ReportContent, build_report, manifest_config
    from .stats import dataset_stats
    from .validate.checks import ValidateOptions
    from .validate.pool import run_validation

    root = Path(a.dataset)
    if not root.is_dir():
        raise UserError(f"{root}: dataset folder does not exist")
    check_dataset(root, a.split)  # before the manifest is read: nothing outside the dataset gets in the page
    val = None
    if not a.no_validate:
        val = run_validation(
            root,
            ValidateOptions(split=a.split, sample=a.sample, seed=a.seed, max_pixels=a.max_pixels),
            workers=a.workers,
        )
    config_text = manifest_config(root)
    with tempfile.TemporaryDirectory() as tmp:
        summary = dataset_stats(root, Path(tmp), split=a.split)
        content = ReportContent(
            validation=val,
            max_overlays=a.max,
            plots=(("Statistics", Path(tmp) / "stats.png"),),
            texts=(("Summary", summary),),
            config_text=config_text,
        )
        index = build_report(root, Path(a.out), split=a.split, content=content)
    if val is not None:
        say(val.summary_line())
    say(f"wrote {index}")


def _cmd_export_coco(a):
    from .coco import export_coco

    need_dataset(Path(a.dataset))
    if a.no_scene_files and not a.out:
        raise UserError(
            "export-coco: --no-scene-files needs --out FILE.json (otherwise nothing would be written)"
        )
    if a.out:
        need_file(Path(a.out), "--out")
    n = export_coco(
        Path(a.dataset),
        Path(a.out) if a.out else None,
        split=a.split,
        bbox_type=a.bbox_type,
        scene_files=not a.no_scene_files,
        classes=a.classes,
    )
    where = [f"scene_gt_coco{'' if a.bbox_type == 'amodal' else '_modal'}.json in each scene"] * (
        not a.no_scene_files
    )
    say(f"wrote {n} annotations to {' and '.join(where + ([a.out] if a.out else []))}")


def _cmd_export_webdataset(a):
    from .export_webdataset import WebdatasetOptions, export_webdataset

    need_dataset(Path(a.dataset))
    opts = WebdatasetOptions(split=a.split, maxcount=a.maxcount, shuffle=not a.no_shuffle, seed=a.seed)
    n, shards = export_webdataset(Path(a.dataset), Path(a.out), opts)
    say(f"wrote {n} images in {shards} shard(s) and key_to_shard.json to {a.out}")


def _cmd_export_yolo(a):
    from .export_yolo import YoloOptions, export_yolo

    need_dataset(Path(a.dataset))
    if not (0.0 <= a.val_fraction < 1.0):
        raise UserError(f"--val-fraction: must be in [0, 1), got {a.val_fraction}")
    opts = YoloOptions(a.task, a.classes, a.split, a.val_fraction, a.copy)
    n_img, n_lab = export_yolo(Path(a.dataset), Path(a.out), opts, warn=lambda m: say(m, file=sys.stderr))
    say(f"wrote {n_img} images and {n_lab} {a.task} labels to {Path(a.out) / 'data.yaml'}")


MAX_PIXELS_DEFAULT = 25_000_000  # bop.io.MAX_PIXELS (not imported here: the parser is built before numpy)


def _pixels(s: str) -> int:
    """--max-pixels: a count (25000000, 25e6) or a size (8192x8192)."""
    try:
        if "x" in s.lower():
            w, h = (int(x) for x in s.lower().split("x"))
            n = w * h
        else:
            n = int(float(s)) if float(s) < 1e15 else -1
    except (ValueError, OverflowError):
        raise argparse.ArgumentTypeError(
            f"a number of pixels (25000000) or WxH (8192x8192), got {s!r}"
        ) from None
    if n < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1 pixel, got {s!r}")
    return n


@dataclass(frozen=True)
class Opt:
    """One ``add_argument`` call: its names (``flags``) and keywords (``kw``)."""

    flags: tuple[str, ...]
    kw: dict[str, Any]


def opt(*flags: str, **kw: Any) -> Opt:
    """An :class:`Opt` from ``add_argument``'s own arguments."""
    return Opt(flags, kw)


@dataclass(frozen=True)
class Command:
    """A subcommand: ``name``, ``help``, its options in order, the function it runs and an epilog."""

    name: str
    help: str
    options: tuple[Opt, ...]
    fn: Callable[[argparse.Namespace], int | None]
    epilog: str | None = None


DATASET = opt("dataset")
SPLIT = opt("--split", default="train_pbr")
MAX_PIXELS = opt(
    "--max-pixels",
    type=_pixels,
    default=MAX_PIXELS_DEFAULT,
    metavar="N",
    help="refuse a camera (width x height) or image larger than this many pixels, read from the "
    "header before decoding (default 25000000: 6000x4000; also 25e6 or 8192x8192)",
)


def sampling(
    workers: str | None = None, sample: str | None = None, seed: str | None = None
) -> tuple[Opt, ...]:
    """--workers, --sample, --seed and --max-pixels, as validate, validate-files and report take them (each
    with its own help)."""
    return (
        opt("--workers", type=int, default=1, help=workers),
        opt("--sample", type=float, default=1.0, help=sample),
        opt("--seed", type=int, default=0, help=seed),
        MAX_PIXELS,
    )


def classes_help() -> str:
    """The registered class schemes in words: "one class, or unripe / turning / ripe"."""
    schemes = registered().class_schemes.values()
    return ", or ".join("one class" if len(c.names) == 1 else " / ".join(c.names) for c in schemes)


def classes_fields() -> str:
    """The per-instance fields the registered class schemes read, comma-separated."""
    return ", ".join(c.field for c in registered().class_schemes.values() if c.field)


EXIT_VALIDATE = "exit codes: 0 all checks passed, 1 some check failed, 2 bad input"
EXIT_EXPORT = "exit codes: 0 written, 2 bad input (nothing written)"


def _validate_options() -> tuple[Opt, ...]:
    return (
        DATASET,
        SPLIT,
        opt("--scenes", nargs="*", type=int, help="scene ids to check (default: all)"),
        opt("--delta", type=float, default=15.0, help="visibility tolerance in mm (BOP: 15)"),
        opt("--min-iou", type=float, default=0.95, help="mask IoU threshold"),
        opt("--max-depth-error", type=float, default=2.0, help="median depth error threshold, mm"),
        opt("--models", default="models", help="models folder inside the dataset"),
        opt("--max-images", type=int, default=0, help="check at most this many images per scene"),
        opt("--report", help="write a JSON report here"),
        opt("--junit", help="write a JUnit XML report here (one test case per check and scene)"),
        *sampling(
            workers="processes (the report is the same for any number)",
            sample="check a seeded fraction (0, 1] of each scene's images (reported as a sample)",
            seed="seed of --sample",
        ),
        opt(
            "--strict-pixels",
            action="store_true",
            help="fail masks that follow another tool's sub-pixel sampling convention (BlenderProc's "
            "pyrender pass samples pixel (x, y) at (x + 0.375, y + 0.875)) instead of bop_toolkit's "
            "(x + 0.5, y + 0.5); without it they pass with a warning, checked under theirs",
        ),
        opt(
            "--ci",
            choices=("auto", "github", "gitlab", "none"),
            default="auto",
            help="annotations for that CI system (auto: GITHUB_ACTIONS / GITLAB_CI from the environment)",
        ),
    )


def _report_options() -> tuple[Opt, ...]:
    return (
        DATASET,
        opt("--out", required=True, help="folder for index.html"),
        SPLIT,
        opt("--max", type=int, default=12, help="overlays of at most this many images"),
        opt("--no-validate", action="store_true", help="leave the validation summary out"),
        *sampling(
            workers="validation processes",
            sample="validate a seeded fraction of the images",
            seed="seed of --sample",
        ),
    )


def _coco_options() -> tuple[Opt, ...]:
    return (
        DATASET,
        opt("--out", help="also write one combined COCO JSON file for the whole split"),
        SPLIT,
        opt(
            "--bbox-type",
            choices=("amodal", "modal"),
            default="amodal",
            help="boxes of the full silhouette in the image (amodal, bop_toolkit's default) or of the "
            "visible part (modal: scene_gt_coco_modal.json)",
        ),
        opt(
            "--no-scene-files",
            action="store_true",
            help="do not write scene_gt_coco.json into the scene folders (needs --out)",
        ),
        opt(
            "--classes",
            choices=tuple(registered().class_schemes),
            default=None,
            help=f"categories: {classes_help()} (default: one per obj_id, as bop_toolkit)",
        ),
    )


def commands() -> tuple[Command, ...]:
    """The BOP tools' subcommands (``export`` apart), in the order ``--help`` lists them."""
    out_opt = opt("--out", required=True)
    return (
        Command(
            "validate",
            "check a BOP dataset's files and annotations (any BOP dataset)",
            _validate_options(),
            _cmd_validate,
            EXIT_VALIDATE + " (no dataset, bad flag)",
        ),
        Command(
            "validate-files",
            "validate the BOP datasets and scenes that files belong to (the pre-commit hook)",
            (
                opt(
                    "files",
                    nargs="*",
                    help="changed files; each one's dataset is the nearest folder above it with camera.json",
                ),
                *sampling(),
            ),
            _cmd_validate_files,
            EXIT_VALIDATE,
        ),
        Command(
            "visualize",
            "overlays of masks, axes and ids, and a contact sheet",
            (DATASET, out_opt, SPLIT, opt("--max", type=int, default=16, help="at most this many images")),
            _cmd_visualize,
        ),
        Command("stats", "plots and a text summary of a BOP dataset", (DATASET, out_opt, SPLIT), _cmd_stats),
        Command(
            "report",
            "one self-contained HTML page: validation, stats, overlays, scenes, config",
            _report_options(),
            _cmd_report,
        ),
        Command(
            "export-coco", "COCO instances (RLE masks) from a BOP split", _coco_options(), _cmd_export_coco
        ),
    )


def export_formats() -> tuple[Command, ...]:
    """``export FORMAT``'s subcommands: one per training format."""
    fields = classes_fields()
    yolo_classes = classes_help() + (f" ({fields} of the per-instance extras)" if fields else "")
    return (
        Command(
            "yolo",
            "an Ultralytics YOLO dataset (detect, segment, pose)",
            (
                DATASET,
                opt("--out", required=True, help="a new (or empty) folder for images/, labels/, data.yaml"),
                opt("--task", choices=("detect", "segment", "pose"), default="detect"),
                opt(
                    "--classes",
                    choices=tuple(registered().class_schemes),
                    default=registered().default_classes(),
                    help=yolo_classes,
                ),
                SPLIT,
                opt(
                    "--val-fraction", type=float, default=0.2, help="share of the scenes (last ones) for val"
                ),
                opt(
                    "--copy", action="store_true", help="copy the images (default: symlinks to the BOP files)"
                ),
            ),
            _cmd_export_yolo,
            EXIT_EXPORT,
        ),
        Command(
            "webdataset",
            "BOP-webdataset tar shards and key_to_shard.json, as bop_toolkit's bop_webdataset reads them",
            (
                DATASET,
                opt("--out", required=True, help="new (or empty) folder for the shards"),
                SPLIT,
                opt("--maxcount", type=int, default=1000, help="images per shard (BOP's: 1000)"),
                opt("--no-shuffle", action="store_true", help="keep the images sorted by scene and image id"),
                opt("--seed", type=int, default=0, help="seed of the key shuffle"),
            ),
            _cmd_export_webdataset,
            EXIT_EXPORT,
        ),
    )


def _add(sub, cmd: Command) -> argparse.ArgumentParser:
    """Add ``cmd`` to ``sub`` (an ``add_subparsers`` result); returns its parser."""
    p = sub.add_parser(cmd.name, allow_abbrev=False, help=cmd.help)
    for o in cmd.options:
        p.add_argument(*o.flags, **o.kw)
    if cmd.epilog:
        p.epilog = cmd.epilog
    p.set_defaults(fn=cmd.fn)
    return p


def add_commands(sub) -> None:
    """The BOP tools' subcommands, on ``sub`` (an ``add_subparsers`` result): :func:`commands`, then
    ``export FORMAT`` with :func:`export_formats`."""
    for cmd in commands():
        _add(sub, cmd)
    p = sub.add_parser(
        "export", allow_abbrev=False, help="a BOP split in another training format (yolo, webdataset)"
    )
    ex = p.add_subparsers(dest="format", required=True, metavar="FORMAT")
    for cmd in export_formats():
        _add(ex, cmd)


def build_parser(prog: str = "strawberry-bop") -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog=prog,
        allow_abbrev=False,
        description="Check, inspect and convert BOP datasets (any BOP dataset).",
    )
    ap.add_argument("--version", action="version", version=f"{prog} {version()}")
    add_commands(ap.add_subparsers(dest="cmd", required=True))
    return ap


def main(argv: list[str] | None = None) -> int:
    return run_command_line("strawberry-bop", build_parser, argv)


if __name__ == "__main__":
    sys.exit(main())
