"""`strawberry-synth`: a thin command line over the generator's functions (generate, export-models,
preview-assets, merge, build-addon), plus the BOP tools' commands of ``bop.cli`` (validate, validate-files,
visualize, stats, report, export-coco), which its parser adds from there."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from common.cli import need_dir, need_file, run_command_line, say, version
from common.errors import UserError

RENDER_MODULES = {
    "bpy": "bpy",
    "OpenEXR": "OpenEXR",
    "yaml": "pyyaml",
    "pydantic": "pydantic",
    "tqdm": "tqdm",
}


def require_render(cmd: str, modules=tuple(RENDER_MODULES)) -> None:
    """Generation needs the `render` extra; say so by name (before anything is written) when it is missing."""
    import importlib.util

    missing = [RENDER_MODULES[m] for m in modules if importlib.util.find_spec(m) is None]
    if missing:
        raise UserError(
            f"{cmd} needs Blender's bpy module and the render extra ({', '.join(missing)} not "
            "installed): pip install 'strawberry-synth[render]' (Python 3.11; the BOP tools "
            "validate, visualize, stats, report, export-coco and merge work without it)"
        )


def _cmd_export_models(a):
    from models.export import export_models

    from .run.preflight import check_export_target

    check_export_target(Path(a.out), a.overwrite)
    if not 0 <= a.symmetry_tolerance < 1:  # also false for NaN
        raise UserError(
            f"--symmetry-tolerance: a fraction of the diameter in [0, 1), got {a.symmetry_tolerance}"
        )
    try:
        export_models(
            Path(a.out),
            n_variants=a.variants,
            seed=a.seed,
            declare_symmetry=a.symmetry,
            tolerance=a.symmetry_tolerance,
        )
    except ValueError as e:
        raise UserError(str(e)) from None
    say(f"wrote {a.variants} models to {Path(a.out) / 'models'} and {Path(a.out) / 'models_eval'}")


def _cmd_preview(a):
    from .overrides import parse_resolution

    require_render("preview-assets")
    from .blender.preview import render_preview

    need_file(Path(a.out), "--out")
    if a.samples < 1:
        raise UserError(f"--samples: must be at least 1, got {a.samples}")
    w, h = parse_resolution(a.resolution)
    from .run.interrupts import install

    install()  # Ctrl-C inside the Cycles render ends the command at once
    out = render_preview(Path(a.out), w, h, a.samples, a.seed)
    say(f"wrote {out}")


def _cmd_generate(a):
    require_render("generate")
    return generate_from_args(a)


def generate_from_args(a) -> int:
    """`generate`: parse the flags into a config and a scene range, then hand them to a runner."""
    from .overrides import config_from_args
    from .run.preflight import check_run_flags
    from .run.runners import parse_scene_range

    check_run_flags(a)
    cfg = config_from_args(a)
    out = Path(a.out)
    ids = parse_scene_range(a.scenes, a.shard, cfg.dataset.scenes)
    if a.dry_run:  # the input checks of a real run (not the render device: no Blender), then the plan
        from .run.dataset_layout import check_resumable
        from .run.outlock import LOCK, LockedError, holder
        from .run.plan import plan, print_plan
        from .run.preflight import preflight
        from .spec.models import ModelCache

        preflight(cfg, ModelCache(cfg), out)
        run = holder(out / LOCK)
        if run is not None:
            raise LockedError(
                f"{out / LOCK}: --out {out} is in use by another run (pid {run['pid']} on "
                f"{run['host']}); a real run would be refused now"
            )
        check_resumable(out, cfg, ids)
        print_plan(plan(cfg, out, ids), cfg)
        return 0
    save_blend = Path(a.save_blend) if a.save_blend else None
    if save_blend and (save_blend.suffix != ".blend" or not save_blend.resolve().parent.is_dir()):
        raise UserError(f"--save-blend {save_blend}: must be a .blend file in an existing folder")
    bar, lines = progress_modes(a.quiet, sys.stdout.isatty(), sys.stderr.isatty())
    if a.executor == "dask":
        from .run.executors import generate_dask

        return generate_dask(cfg, out, ids, a.address, a.scenes_per_task, a.workers)
    if a.workers > 1 and len(ids) > 0:  # an empty shard: nothing to start, the sequential run prepares --out
        from .run.runners import generate_workers

        return generate_workers(cfg, out, ids, a.workers, progress=bar)
    from .blender.generate import generate

    generate(
        cfg,
        out,
        ids,
        progress=bar,
        write_instance_ids=a.debug_instance_ids,
        save_blend=save_blend,
        progress_lines=lines,
    )
    return 0


def progress_modes(quiet: bool, stdout_tty: bool, stderr_tty: bool) -> tuple[bool, bool]:
    """(tqdm bar, plain progress lines) for generate: the bar on a terminal's stderr, unless --quiet; one line a
    view on stdout for a log (--quiet, or stdout not a terminal). A log that takes both streams gets the lines
    only, not the bar's carriage-return frames beside them."""
    return (not quiet and stderr_tty), (quiet or not stdout_tty)


def _cmd_merge(a):
    from .run.merge import merge

    need_dir(Path(a.out), "out")
    ok = merge(
        Path(a.out),
        [Path(p) for p in a.inputs],
        link=not a.copy,
        validate=not a.no_validate and a.validate != "none",
        sample=1.0 if a.validate == "all" else a.sample,
    )
    return 0 if ok else 1


def _cmd_build_addon(a):
    require_render("build-addon", ("bpy",))
    from .build_addon import build_addon

    need_dir(Path(a.out), "--out")
    build_addon(Path(a.out), platforms=a.platform, wheel_cache=Path(a.wheel_cache) if a.wheel_cache else None)


def add_generate_args(p: argparse.ArgumentParser) -> None:
    from .overrides import add_short_flags

    p.add_argument("--config", help="YAML config (default: the embedded quickstart config)")
    p.add_argument("--out", required=True, help="output BOP dataset folder")
    p.add_argument("--scenes", help="number of scenes N (same as 0:N) or a range START:END")
    p.add_argument("--shard", help="I/N: the I-th of N equal parts of the scene range")
    add_short_flags(p)  # --views, --resolution, --samples, --seed, --threads, --assets
    p.add_argument("--workers", type=int, default=1, help="parallel processes, one bpy each; threads split")
    p.add_argument(
        "--executor",
        choices=("local", "dask"),
        default="local",
        help="dask: submit scene ranges to a Dask cluster, then merge into --out",
    )
    p.add_argument(
        "--address",
        default="local",
        help="with --executor dask: the scheduler address (local: a LocalCluster of --workers)",
    )
    p.add_argument("--scenes-per-task", type=int, default=1, help="with --executor dask")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument(
        "--debug-instance-ids",
        action="store_true",
        help="also write Cycles' object-index pass to instance_id/ (not part of BOP; for checks)",
    )
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY.PATH=VALUE",
        dest="set_",
        help="override one config key (YAML value), e.g. --set render.samples=64; repeatable",
    )
    p.add_argument(
        "--dry-run",
        action="store_true",
        help="print the scenes and views this command would render, what is done, the config "
        "digest; write nothing (needs no Blender)",
    )
    p.add_argument("--save-blend", metavar="FILE.blend", help="also write the first built scene as a .blend")


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="strawberry-synth",
        allow_abbrev=False,
        description="Synthetic BOP data for 6D strawberry pose estimation.",
    )

    ap.add_argument("--version", action="version", version=f"strawberry-synth {version()}")
    sub = ap.add_subparsers(dest="cmd", required=True)

    p = sub.add_parser(
        "generate", allow_abbrev=False, help="render a BOP dataset (physics drops, distractors, Cycles)"
    )
    add_generate_args(p)
    p.set_defaults(fn=_cmd_generate)

    p = sub.add_parser(
        "export-models", allow_abbrev=False, help="write procedural strawberries as BOP models"
    )
    p.add_argument("--out", required=True, help="dataset folder; models/ and models_eval/ are made in it")
    p.add_argument("--variants", type=int, default=6, help="number of variants (the first six are canonical)")
    p.add_argument("--seed", type=int, default=0, help="seed for variants beyond the six canonical ones")
    p.add_argument(
        "--symmetry",
        choices=("auto", "always", "never"),
        default="auto",
        help="declare symmetries_continuous about +Z: auto = where measured asymmetry is within "
        "the tolerance",
    )
    p.add_argument("--symmetry-tolerance", type=float, default=0.01, help="fraction of the diameter")
    p.add_argument(
        "--overwrite",
        action="store_true",
        help="replace models/ and models_eval/ in a folder that already has them",
    )
    p.set_defaults(fn=_cmd_export_models)

    p = sub.add_parser(
        "preview-assets",
        allow_abbrev=False,
        help="contact sheet: six variants x three ripeness stages (Cycles)",
    )
    p.add_argument("--out", required=True, help="PNG file to write")
    p.add_argument("--resolution", default="1500x820")
    p.add_argument("--samples", type=int, default=64)
    p.add_argument("--seed", type=int, default=0)
    p.set_defaults(fn=_cmd_preview)

    p = sub.add_parser(
        "merge", allow_abbrev=False, help="combine shard outputs into one BOP dataset (then validate it)"
    )
    p.add_argument("out", help="new dataset folder")
    p.add_argument("inputs", nargs="+", help="shard output folders")
    p.add_argument("--copy", action="store_true", help="copy files instead of hard-linking them")
    p.add_argument("--no-validate", action="store_true", help="skip validating the merged dataset")
    p.add_argument(
        "--validate",
        choices=("sample", "all", "none"),
        default="sample",
        help="validate a seeded sample of the merged images (default), all of them, or none",
    )
    p.add_argument("--sample", type=float, default=0.1, help="the sampled fraction with --validate sample")
    p.set_defaults(fn=_cmd_merge)

    p = sub.add_parser(
        "build-addon",
        allow_abbrev=False,
        help="build the installable Blender extension zip (project and the wheels "
        "it needs bundled, one zip per platform)",
    )
    p.add_argument("--out", required=True, help="folder for the zip")
    p.add_argument(
        "--platform",
        action="append",
        metavar="PLATFORM",
        help="a Blender platform to build for (repeatable: linux-x64, linux-arm64, macos-x64, "
        "macos-arm64, windows-x64, windows-arm64; default: this machine's)",
    )
    p.add_argument(
        "--wheel-cache",
        metavar="DIR",
        help="where downloaded wheels are kept between builds (default ~/.cache/strawberry-synth/"
        "addon-wheels); a filled cache builds offline",
    )
    p.set_defaults(fn=_cmd_build_addon)

    from bop.cli import add_commands

    add_commands(sub)  # validate, validate-files, visualize, stats, report, export-coco

    return ap


def main(argv: list[str] | None = None) -> int:
    return run_command_line("strawberry-synth", build_parser, argv)


if __name__ == "__main__":
    sys.exit(main())
