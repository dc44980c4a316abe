"""Dataset layout and run bookkeeping: every file name of an output folder, in one place.

Each scene is rendered into ``{split}/.{scene:06d}.partial/`` and renamed to ``{scene:06d}/`` only when
every view is written, so a folder with a plain scene name is always complete. Inside the partial folder
each finished view leaves ``views/{im:06d}.json``; a re-run rebuilds the (deterministic) scene and renders
only the views that are missing.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

from bop import io as bop_io
from bop.io import BopFormatError, loads_strict
from bop.sensor_depth import SENSOR_DEPTH_DIR  # noqa: F401  (camera.depth_noise: sensor data, not ground truth)
from common.errors import UserError
from models.dataset_extras import (
    MANIFEST,  # format version, config digest and config
    SCENE_EXTRA,  # noqa: F401  (per-berry extras; the BOP tools read them)
)

from ..spec.dataset_format import FORMAT_VERSION, check_format
from .outlock import entries

REQUESTED = "requested_scenes.json"  # every scene id ever asked of the folder (merge checks them)
CAMERA = "camera.json"
WORKER_CONFIG = ".generate_config.json"  # the resolved config handed to --workers children
MODEL_DIRS = ("models", "models_eval")
SCENE_GT, SCENE_GT_INFO, SCENE_CAMERA = "scene_gt.json", "scene_gt_info.json", "scene_camera.json"
SCENE_SPEC = "scene_spec.json"  # the scene's spec, settled poses, views and timings: a diffable log
VIEW_DIRS = ("rgb", "depth", "mask", "mask_visib", "mask_seen")  # mask_seen: not BOP (scene_stages.seen_mask)
WORKER_ENV = "STRAWBERRY_SYNTH_WORKER"  # set to "1" in --workers children


class SceneFiles:
    """File names inside one scene's folder (the partial one while it renders)."""

    def __init__(self, root: Path):
        self.root = Path(root)

    @property
    def views(self) -> Path:
        return self.root / "views"

    def view_record(self, im: int) -> Path:
        return self.views / f"{im:06d}.json"

    def render_exr(self, im: int) -> Path:
        return self.root / f".render_{im:06d}.exr"

    def rgb(self, im: int, ext: str) -> Path:
        return self.root / "rgb" / f"{im:06d}.{ext}"

    def depth(self, im: int) -> Path:
        return self.root / "depth" / f"{im:06d}.png"

    def mask(self, kind: str, im: int, gt_idx: int) -> Path:
        return bop_io.mask_path(self.root, kind, im, gt_idx)

    def file(self, name: str) -> Path:
        return self.root / name


def split_dir(out: Path, cfg) -> Path:
    return Path(out) / cfg.dataset.split


def scene_dir(out: Path, cfg, scene_id: int) -> Path:
    return split_dir(out, cfg) / f"{scene_id:06d}"


def partial_dir(out: Path, cfg, scene_id: int) -> Path:
    d = scene_dir(out, cfg, scene_id)
    return d.parent / f".{d.name}.partial"


def is_complete(out: Path, cfg, scene_id: int) -> bool:
    return scene_dir(out, cfg, scene_id).is_dir()


def count_done_views(out: Path, cfg, scene_ids) -> int:
    n = 0
    for sid in scene_ids:
        if is_complete(out, cfg, sid):
            n += cfg.dataset.views_per_scene
        else:
            n += len(list(SceneFiles(partial_dir(out, cfg, sid)).views.glob("*.json")))
    return n


def check_resumable(out: Path, cfg, scene_ids=()) -> str:
    """What a run (or its --dry-run) checks of an existing output folder before writing: it is ours, in this
    format, made with this config, and the view records of the scenes to resume are intact. Returns "new" or
    "resume (same config)"; raises a UserError naming the file otherwise. (Run after preflight's
    check_output_folder, which refuses a damaged manifest or requested_scenes.json.)"""
    from bop.paths import check_tree

    out = Path(out)
    man_p = out / MANIFEST
    if not entries(out):
        return "new"
    if not man_p.is_file():
        raise UserError(
            f"{out}: folder exists, is not empty and is not a strawberry-synth dataset "
            f"(no {MANIFEST}); choose another --out"
        )
    man = bop_io.read_json(man_p)
    if not isinstance(man, dict):
        raise UserError(
            f"{man_p}: corrupt strawberry-synth manifest (not a JSON object); choose another --out"
        )
    check_format(man, out)
    digest = cfg.digest()
    if man.get("config_digest") != digest:
        raise UserError(
            f"{out}: holds a dataset made with a different config (digest "
            f"{man.get('config_digest')} vs {digest}); nothing was changed. Use the same config "
            "and flags to resume, or choose another --out"
        )
    check_tree(out, (*MODEL_DIRS, cfg.dataset.split))  # a resumed folder writes nowhere outside itself
    for sid in scene_ids:
        if not is_complete(out, cfg, sid):
            check_view_records(SceneFiles(partial_dir(out, cfg, sid)), cfg.dataset.views_per_scene)
    return "resume (same config)"


_RECORD_KEYS = {"gt": list, "gt_info": list, "camera": dict, "extra": list}


def check_view_records(files: SceneFiles, n_views: int) -> list[int]:
    """The finished views of a partial scene (their records intact), or a UserError naming the damaged one."""
    done: list[int] = []
    if not files.views.is_dir():
        return done
    for p in sorted(files.views.iterdir()):
        if p.name.startswith("."):  # an atomic write's temporary file (cleared by the run)
            continue
        stem = p.name[:-5] if p.name.endswith(".json") else ""
        why = None
        if not (stem.isascii() and stem.isdigit() and stem == f"{int(stem):06d}" and int(stem) < n_views):
            why = f"not a view record name ({{im_id:06d}}.json with im_id < {n_views})"
        else:
            try:
                v = json.loads(p.read_bytes().decode("utf-8"))
            except (OSError, ValueError) as e:
                why = f"not valid JSON: {str(e)[:120]}"
            else:
                if not isinstance(v, dict):
                    why = f"a JSON {type(v).__name__}, not an object"
                else:
                    bad = [k for k, t in _RECORD_KEYS.items() if not isinstance(v.get(k), t)]
                    if bad:
                        why = f"no valid {', '.join(bad)}"
                    elif not (len(v["gt"]) == len(v["gt_info"]) == len(v["extra"])):
                        why = "gt, gt_info and extra differ in length"
        if why:
            raise UserError(
                f"{p}: damaged view record ({why}); delete it (the view is rendered again, the rest "
                "of the scene is kept) and re-run"
            )
        done.append(int(stem))
    return done


def read_bookkeeping(p: Path):
    """A bookkeeping JSON file of an output folder, or a UserError naming it."""
    try:
        return loads_strict(p.read_bytes(), p)  # duplicated keys, deep nesting: a message naming the file
    except BopFormatError as e:
        raise UserError(f"{p}: corrupt ({str(e).removeprefix(f'{p}: ')})") from None
    except (ValueError, OSError) as e:
        raise UserError(f"{p}: corrupt or unreadable ({e})") from None


def record_requested(out: Path, ids) -> None:
    """Remember which scenes were asked of this output folder (merge checks they all exist)."""
    p = Path(out) / REQUESTED
    have = set(read_bookkeeping(p)) if p.is_file() else set()
    have |= set(int(i) for i in ids)
    bop_io.atomic_write_bytes(p, (json.dumps(sorted(have)) + "\n").encode())


def prepare_output(out: Path, cfg, cache, log=print, scene_ids=()) -> None:
    """Check (or create) the output folder: manifest, requested scenes, models, camera.json and, with
    ``output.parts``, part_label.json."""
    out = Path(out)
    digest = cfg.digest()
    man_p = out / MANIFEST
    check_resumable(out, cfg, scene_ids)
    out.mkdir(parents=True, exist_ok=True)
    record_requested(out, scene_ids)  # before the manifest: a folder with a manifest always says what it owes
    if not man_p.is_file():
        bop_io.atomic_write_bytes(
            man_p,
            (
                json.dumps(
                    {
                        "format_version": FORMAT_VERSION,
                        "config_digest": digest,
                        "config": cfg.model_dump(mode="json"),
                    },
                    indent=2,
                )
                + "\n"
            ).encode(),
        )
    _ensure_models(out, cfg, cache, log)
    from ..spec.models import Intrinsics

    intr = Intrinsics.from_cfg(cfg)
    cam = {
        "cx": intr.K[0, 2],
        "cy": intr.K[1, 2],
        "fx": intr.K[0, 0],
        "fy": intr.K[1, 1],
        "width": intr.width,
        "height": intr.height,
        "depth_scale": cfg.dataset.depth_scale,
    }
    bop_io.atomic_write_bytes(out / CAMERA, (json.dumps(cam, indent=2) + "\n").encode())
    if cfg.output.parts:  # the legend of part_label/
        from ..spec.part_classes import PART_LEGEND_FILE, part_legend_bytes

        bop_io.atomic_write_bytes(out / PART_LEGEND_FILE, part_legend_bytes())


def _ensure_models(out: Path, cfg, cache, log) -> None:
    from models.export import ModelEntry, write_models
    from models.keypoints import KEYPOINTS_FILE

    table = list(cache.table.values())
    need = [out / d / f"obj_{m.obj_id:06d}.ply" for m in table for d in MODEL_DIRS]
    need += [out / d / "models_info.json" for d in MODEL_DIRS] + [out / "models" / KEYPOINTS_FILE]
    if all(p.is_file() for p in need):
        return
    entries = [
        ModelEntry(
            m.obj_id, m.variant, m.params, cache.full(m.obj_id), cache.low(m.obj_id), m.scale, m.variant_index
        )
        for m in table
    ]
    write_models(out, entries, declare_symmetry=cfg.strawberries.symmetry, log=log)


def clear_stale_tmp(out: Path) -> None:
    """Temporary files of a killed run (atomic writes never renamed) in the dataset's shared folders.

    Only where no other process of this run writes: the parent of --workers clears them before starting its
    workers, and the workers skip it (a sibling's atomic write in progress would otherwise be deleted)."""
    if (out / MANIFEST).is_file():  # ours
        for d in (out, *(out / m for m in MODEL_DIRS)):
            for tmp in d.glob(".*.tmp"):
                tmp.unlink(missing_ok=True)


def is_worker() -> bool:
    return os.environ.get(WORKER_ENV) == "1"
