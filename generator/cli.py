"""`strawberry-synth`: a thin command line over the project's functions."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from bop.errors import UserError


def _cmd_export_models(a):
    from models.export import export_models

    try:
        export_models(Path(a.out), n_variants=a.variants, seed=a.seed, declare_symmetry=a.symmetry,
                      tolerance=a.symmetry_tolerance)
    except ValueError as e:
        raise UserError(str(e)) from None
    print(f"wrote {a.variants} models to {Path(a.out) / 'models'} and {Path(a.out) / 'models_eval'}")


def _cmd_preview(a):
    from .preview import render_preview

    w, h = _parse_resolution(a.resolution)
    out = render_preview(Path(a.out), w, h, a.samples, a.seed)
    print(f"wrote {out}")


def _cmd_validate(a):
    from bop.validate import ValidateOptions, validate_dataset

    opts = ValidateOptions(split=a.split, scenes=a.scenes, delta=a.delta, min_iou=a.min_iou,
                           max_depth_err_mm=a.max_depth_error, models_sub=a.models, max_images=a.max_images)
    ok = validate_dataset(Path(a.dataset), opts, report=Path(a.report) if a.report else None)
    return 0 if ok else 1


def _cmd_visualize(a):
    from bop.visualize import visualize_dataset

    n = visualize_dataset(Path(a.dataset), Path(a.out), split=a.split, max_images=a.max)
    print(f"wrote {n} overlays and a contact sheet to {a.out}")


def _cmd_stats(a):
    from .stats import dataset_stats

    summary = dataset_stats(Path(a.dataset), Path(a.out), split=a.split)
    print(summary)


def _cmd_export_coco(a):
    from bop.coco import export_coco

    n = export_coco(Path(a.dataset), Path(a.out), split=a.split)
    print(f"wrote {n} annotations to {a.out}")


def _cmd_generate(a):
    from .pipeline import generate_from_args

    return generate_from_args(a)


def _cmd_merge(a):
    from .merge import merge

    ok = merge(Path(a.out), [Path(p) for p in a.inputs], link=not a.copy, validate=not a.no_validate)
    return 0 if ok else 1


def _cmd_build_addon(a):
    from .build_addon import build_addon

    build_addon(Path(a.out))


def _parse_resolution(s: str) -> tuple[int, int]:
    try:
        w, h = (int(x) for x in s.lower().split("x"))
    except ValueError:
        raise UserError(f"--resolution must look like 640x480, got {s!r}") from None
    if w < 8 or h < 8:
        raise UserError(f"--resolution must be at least 8x8, got {s!r}")
    return w, h


def add_generate_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", help="YAML config (default: the embedded quickstart config)")
    p.add_argument("--out", required=True, help="output BOP dataset folder")
    p.add_argument("--scenes", help="number of scenes N (same as 0:N) or a range START:END")
    p.add_argument("--shard", help="I/N: the I-th of N equal parts of the scene range")
    p.add_argument("--views", type=int, help="views per scene (overrides the config)")
    p.add_argument("--resolution", help="WxH (overrides the config)")
    p.add_argument("--samples", type=int, help="Cycles samples (overrides the config)")
    p.add_argument("--seed", type=int, help="base seed (overrides the config)")
    p.add_argument("--threads", type=int, default=0, help="render threads (0: all cores)")
    p.add_argument("--workers", type=int, default=1, help="parallel processes, one bpy each; threads split")
    p.add_argument("--executor", choices=("local", "dask"), default="local",
                   help="dask: submit scene ranges to a Dask cluster, then merge into --out")
    p.add_argument("--address", default="local",
                   help="with --executor dask: the scheduler address (local: a LocalCluster of --workers)")
    p.add_argument("--scenes-per-task", type=int, default=1, help="with --executor dask")
    p.add_argument("--assets", help="strawberry_variants.json to use as the strawberry models "
                                    "(from export-models or the add-on); overrides strawberries.assets")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--debug-instance-ids", action="store_true",
                   help="also write Cycles' object-index pass to instance_id/ (not part of BOP; for checks)")
    p.add_argument("--set", action="append", default=[], metavar="KEY.PATH=VALUE", dest="set_",
                   help="override one config key (YAML value), e.g. --set render.samples=64; repeatable")
    p.add_argument("--dry-run", action="store_true",
                   help="print the scenes and views this command would render, what is done, the config "
                        "digest; write nothing (needs no Blender)")
    p.add_argument("--save-blend", metavar="FILE.blend", help="also write the first built scene as a .blend")


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="strawberry-synth",
                                 description="Synthetic BOP data for 6D strawberry pose estimation.")
    from .operators_view import version

    ap.add_argument("--version", action="version", version=f"strawberry-synth {version()}")
    sub = ap.add_subparsers(dest="cmd", required=True)

    p = sub.add_parser("generate", help="render a BOP dataset (physics drops, distractors, Cycles)")
    add_generate_args(p)
    p.set_defaults(fn=_cmd_generate)

    p = sub.add_parser("export-models", help="write procedural strawberries as BOP models")
    p.add_argument("--out", required=True, help="dataset folder; models/ and models_eval/ are made in it")
    p.add_argument("--variants", type=int, default=6, help="number of variants (the first six are canonical)")
    p.add_argument("--seed", type=int, default=0, help="seed for variants beyond the six canonical ones")
    p.add_argument("--symmetry", choices=("auto", "always", "never"), default="auto",
                   help="declare symmetries_continuous about +Z: auto = where measured asymmetry is within "
                        "the tolerance")
    p.add_argument("--symmetry-tolerance", type=float, default=0.01, help="fraction of the diameter")
    p.set_defaults(fn=_cmd_export_models)

    p = sub.add_parser("preview-assets", help="contact sheet: six variants x three ripeness stages (Cycles)")
    p.add_argument("--out", required=True, help="PNG file to write")
    p.add_argument("--resolution", default="1500x820")
    p.add_argument("--samples", type=int, default=64)
    p.add_argument("--seed", type=int, default=0)
    p.set_defaults(fn=_cmd_preview)

    p = sub.add_parser("merge", help="combine shard outputs into one BOP dataset (then validate it)")
    p.add_argument("out", help="new dataset folder")
    p.add_argument("inputs", nargs="+", help="shard output folders")
    p.add_argument("--copy", action="store_true", help="copy files instead of hard-linking them")
    p.add_argument("--no-validate", action="store_true", help="skip validating the merged dataset")
    p.set_defaults(fn=_cmd_merge)

    p = sub.add_parser("build-addon", help="build the installable Blender extension zip (project bundled)")
    p.add_argument("--out", required=True, help="folder for the zip")
    p.set_defaults(fn=_cmd_build_addon)

    p = sub.add_parser("validate", help="check a BOP dataset's files and annotations (any BOP dataset)")
    p.add_argument("dataset")
    p.add_argument("--split", default="train_pbr")
    p.add_argument("--scenes", nargs="*", type=int, help="scene ids to check (default: all)")
    p.add_argument("--delta", type=float, default=15.0, help="visibility tolerance in mm (BOP: 15)")
    p.add_argument("--min-iou", type=float, default=0.95, help="mask IoU threshold")
    p.add_argument("--max-depth-error", type=float, default=2.0, help="median depth error threshold, mm")
    p.add_argument("--models", default="models", help="models folder inside the dataset")
    p.add_argument("--max-images", type=int, default=0, help="check at most this many images per scene")
    p.add_argument("--report", help="write a JSON report here")
    p.set_defaults(fn=_cmd_validate)

    p = sub.add_parser("visualize", help="overlays of masks, axes and ids, and a contact sheet")
    p.add_argument("dataset")
    p.add_argument("--out", required=True)
    p.add_argument("--split", default="train_pbr")
    p.add_argument("--max", type=int, default=16, help="at most this many images")
    p.set_defaults(fn=_cmd_visualize)

    p = sub.add_parser("stats", help="plots and a text summary of a BOP dataset")
    p.add_argument("dataset")
    p.add_argument("--out", required=True)
    p.add_argument("--split", default="train_pbr")
    p.set_defaults(fn=_cmd_stats)

    p = sub.add_parser("export-coco", help="COCO instances (RLE masks) from a BOP split")
    p.add_argument("dataset")
    p.add_argument("--out", required=True, help="JSON file to write")
    p.add_argument("--split", default="train_pbr")
    p.set_defaults(fn=_cmd_export_coco)
    return ap


def main(argv: list[str] | None = None) -> int:
    ap = build_parser()
    a = ap.parse_args(argv)
    try:
        rc = a.fn(a)
    except UserError as e:
        print(f"strawberry-synth {a.cmd}: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted; re-run the same command to continue", file=sys.stderr)
        return 130
    return int(rc or 0)


if __name__ == "__main__":
    sys.exit(main())
