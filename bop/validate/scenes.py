"""Per-scene checks: camera.json, the scene files, image ids and mask names; the seeded sample of images."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from common.pool_signals import check_interrupted

from .. import io as bop_io
from ..io import BopFormatError, is_id, read_json
from .checks import Report, ValidateOptions, _num_list
from .images import DatasetInputs, _validate_image


def _images_of(scene_dir: Path, sub: str) -> set[str]:
    d = scene_dir / sub
    return {p.name for p in d.iterdir()} if d.is_dir() else set()


_MASK_RE = re.compile(r"^([0-9]{6})_([0-9]{6})\.png$")


def sample_ids(ids: list[int], fraction: float, seed: int, scene_id: int) -> list[int]:
    """A seeded sample of a scene's image ids: ceil(fraction * n), at least one, the same for any worker count
    (its generator is derived from (seed, scene id) alone)."""
    if fraction >= 1.0 or not ids:
        return list(ids)
    k = max(1, int(np.ceil(fraction * len(ids))))
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), int(scene_id)]))
    return sorted(int(i) for i in rng.choice(np.asarray(ids), size=k, replace=False))


def _check_camera(root: Path, rep: Report, max_pixels: int = bop_io.MAX_PIXELS) -> dict | None:
    cam_path = root / "camera.json"
    if not cam_path.is_file():
        rep["structure.files"].fail(f"{cam_path}: missing")
        return None
    try:
        cam_global = read_json(cam_path)
    except BopFormatError as e:
        rep["schema.camera"].fail(str(e))
        return None
    need = ("cx", "cy", "fx", "fy", "width", "height", "depth_scale")
    bad = [k for k in need if not _num_list([cam_global.get(k)], 1)] if isinstance(cam_global, dict) else need
    if bad:
        rep["schema.camera"].fail(f"{cam_path}: missing, non-numeric or not finite {list(bad)}")
        return None
    # image size: whole pixels, at least one; focal lengths and depth_scale: positive
    bad = [
        f"{k} = {cam_global[k]!r}"
        for k in ("width", "height")
        if float(cam_global[k]) != int(cam_global[k]) or int(cam_global[k]) < 1
    ]
    bad += [f"{k} = {cam_global[k]!r}" for k in ("fx", "fy", "depth_scale") if cam_global[k] <= 0]
    if bad:
        rep["schema.camera"].fail(
            f"{cam_path}: out of range: {', '.join(bad)} (width and height are whole pixels"
            " >= 1; fx, fy and depth_scale are positive)"
        )
        return None
    w, h = int(cam_global["width"]), int(cam_global["height"])
    if w * h > max_pixels:
        rep["schema.camera"].fail(
            f"{cam_path}: width x height = {w}x{h} ({w * h / 1e6:.1f} Mpx) is more than the "
            f"{max_pixels / 1e6:g} Mpx allowed (raise it with --max-pixels)"
        )
        return None
    rep["schema.camera"].ok()
    return cam_global


def _read_scene_files(sd: Path, rep: Report) -> dict:
    files = {}
    for fname in ("scene_gt.json", "scene_gt_info.json", "scene_camera.json"):
        p = sd / fname
        if not p.is_file():
            rep["structure.files"].fail(f"{p}: missing")
            continue
        try:
            d = read_json(p)
        except BopFormatError as e:
            rep["structure.files"].fail(str(e))
            continue
        if not isinstance(d, dict):
            rep["structure.files"].fail(f"{p}: must be an object keyed by image id, got {type(d).__name__}")
            continue
        files[fname] = d
        rep["structure.files"].ok()
    return files


def _scene_checks(sd: Path, rep: Report, opts: ValidateOptions, files: dict) -> list[int]:
    """Image ids and mask names of one scene; returns the ids of the images to check."""
    gt_all = files.get("scene_gt.json")
    cam_all = files.get("scene_camera.json")
    if gt_all is None or cam_all is None:
        return []
    for fname, d in files.items():  # first: keys that are no image id (ASCII digits), by file
        bad_keys = [k for k in d if not is_id(k)]
        if bad_keys:
            rep["schema.image_ids"].fail(
                f"{sd / fname}: keys must be image ids as strings of ASCII digits, got {bad_keys[:3]}"
            )
    keysets = {k: set(v) for k, v in files.items()}
    if len({frozenset(s) for s in keysets.values()}) > 1:
        rep["schema.image_ids"].fail(
            f"{sd}: image ids differ between " + ", ".join(f"{k} ({len(s)})" for k, s in keysets.items())
        )
    else:
        rep["schema.image_ids"].ok()
    ids = sorted(int(k) for k in gt_all if is_id(k))
    if opts.max_images:
        ids = ids[: opts.max_images]
    # mask names: expected vs present
    expected: dict[str, set[str]] = {"mask": set(), "mask_visib": set()}
    for k in gt_all:
        if is_id(k) and isinstance(gt_all[k], list):
            for i in range(len(gt_all[k])):
                for kind in expected:
                    expected[kind].add(f"{int(k):06d}_{i:06d}.png")
    for kind, exp in expected.items():
        if not (sd / kind).is_dir():
            if exp:
                rep["structure.files"].fail(f"{sd / kind}: folder missing")
            continue
        present = _images_of(sd, kind)
        stray = sorted(present - exp)
        missing = sorted(exp - present)
        badname = [s for s in stray if not _MASK_RE.match(s)]
        if stray:
            rep["structure.mask_names"].fail(
                f"{sd / kind}: {len(stray)} unexpected file(s), e.g. {stray[:3]}"
                + (f" (bad names {badname[:2]})" if badname else "")
            )
        if missing:
            rep["structure.mask_names"].fail(
                f"{sd / kind}: {len(missing)} missing mask(s), e.g. {missing[:3]}"
            )
        if not stray and not missing:
            rep["structure.mask_names"].ok(len(exp))
    return ids


def _validate_images(sd: Path, ids: list[int], files: dict, rep: Report, inputs: DatasetInputs) -> int:
    """Check the images ``ids`` of the scene folder ``sd`` (its scene files ``files``) into ``rep``; returns
    the number of instances checked (0 without scene_gt.json or scene_camera.json)."""
    if files.get("scene_gt.json") is None or files.get("scene_camera.json") is None:
        return 0
    n_inst = 0
    for im in ids:
        check_interrupted()  # a Ctrl-C that some import or finalizer swallowed stops the run here
        n_inst += _validate_image(sd, im, files, rep, inputs)
    return n_inst
