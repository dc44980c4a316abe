"""`strawberry-bop export yolo`: an Ultralytics YOLO dataset (detect, segment or pose) from a BOP split.

Layout (Ultralytics' "YOLO format"): ``images/{train,val}/{scene:06d}_{im:06d}.{ext}`` (symlinks to the BOP
images, or copies with ``copy``), ``labels/{train,val}/`` one ``.txt`` per image, and ``data.yaml`` (``path``,
``train``, ``val``, ``names``; for pose ``kpt_shape: [K, 3]`` and ``flip_idx``). One line per instance with a
seen pixel, coordinates normalised by the image's width and height, in continuous pixel coordinates
(bop_toolkit's: pixel (x, y) covers [x, x + 1) x [y, y + 1)):

- detect: ``cls cx cy w h``, the box of the instance's seen mask (bop/extras.py: ``mask_seen/``, or
  ``mask_visib/`` with a warning where a scene has none);
- segment: ``cls x1 y1 x2 y2 ...``, the seen mask's outline (bop/polygons.py);
- pose: the box, then ``x y v`` per keypoint (COCO visibility; 0 0 0 for a keypoint not in the image).

Train and val are split by scene (no view of a scene in both): the last ``val_fraction`` of the scenes, at
least one, are val; a split of one scene is both (with a warning). Everything is read and checked before the
output folder is made; it is written under a temporary name and renamed, and an existing non-empty folder is
refused, never overwritten.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from common.errors import UserError

from . import io as bop_io
from .coco import read_mask
from .extras import (
    KeypointSpec,
    instance_class,
    instance_keypoints,
    mask_kind,
    read_keypoint_spec,
    registered,
)
from .paths import check_dataset, inside, show
from .polygons import mask_box, mask_polygon

TASKS = ("detect", "segment", "pose")


@dataclass(frozen=True)
class YoloOptions:
    """What to export: ``task`` (detect, segment, pose), ``classes`` (a key of the registered
    ``DatasetExtras.class_schemes``, :mod:`bop.extras`; None: the first), the BOP ``split``, the share of
    scenes for val, and whether to copy the images instead of linking them."""

    task: str = "detect"
    classes: str | None = None
    split: str = "train_pbr"
    val_fraction: float = 0.2
    copy: bool = False


@dataclass
class ImageLabels:
    """One exported image: its BOP file, its name in the export, its subset and its label lines."""

    src: Path
    name: str
    subset: str
    lines: list[str] = field(default_factory=list)


def _fmt(x: float) -> str:
    return f"{min(max(x, 0.0), 1.0):.6f}"


def label_line(cls: int, task: str, mask: np.ndarray, kp: np.ndarray | None) -> str:
    """One YOLO label line of an instance with a non-empty ``mask`` (H, W) and, for pose, keypoints (K, 3)."""
    H, W = mask.shape
    if task == "segment":
        poly = mask_polygon(mask) / np.array([W, H])
        return " ".join([str(cls), *(_fmt(v) for v in poly.ravel())])
    x0, y0, x1, y1 = mask_box(mask)
    parts = [
        str(cls),
        _fmt((x0 + x1) / 2 / W),
        _fmt((y0 + y1) / 2 / H),
        _fmt((x1 - x0) / W),
        _fmt((y1 - y0) / H),
    ]
    if task == "pose":
        assert kp is not None  # pose needs keypoints: scene_labels reads them first
        for u, v, vis in kp:
            inside_img = vis > 0 and 0 <= u <= W and 0 <= v <= H
            parts += [_fmt(u / W), _fmt(v / H), str(int(vis))] if inside_img else ["0", "0", "0"]
    return " ".join(parts)


def scene_labels(
    sd: Path, opts: YoloOptions, spec: KeypointSpec | None, subset: str, warn
) -> list[ImageLabels]:
    """The exported images of one BOP scene folder, labels computed (nothing written). Raises a
    BopFormatError naming the file and field of anything malformed."""
    sc = bop_io.read_scene(sd)
    gt_all, extra = sc["gt"], sc["extra"]
    kind = mask_kind(sd, warn)
    classes = opts.classes or registered().default_classes()
    scheme = registered().class_schemes[classes]
    extra_file = registered().instance_path(sd)
    if (scheme.field is not None or opts.task == "pose") and not extra:
        raise bop_io.BopFormatError(
            f"{extra_file}: missing; --classes {classes} and --task pose read it (per-instance extras)"
        )
    out: list[ImageLabels] = []
    for k in sorted(gt_all, key=int):
        im = int(k)
        p = bop_io.find_image(sd, "rgb", im)
        if p is None:
            raise bop_io.BopFormatError(f"{sd / 'rgb'}/{im:06d}.png: missing")
        inside(sd.parent.parent, p, "rgb image")
        w, h = bop_io.image_size(p)
        item = ImageLabels(p, f"{int(sd.name):06d}_{im:06d}{p.suffix.lower()}", subset)
        for gi in range(len(gt_all[k])):
            where = f"{extra_file} [{k}][{gi}]"
            m = read_mask(bop_io.mask_path(sd, kind, im, gi), (h, w))
            if not m.any():
                continue
            e = extra[k][gi] if extra else {}  # read_scene checked: one entry per ground truth
            kp = instance_keypoints(e, spec, where) if opts.task == "pose" and spec is not None else None
            item.lines.append(label_line(instance_class(scheme, e, where), opts.task, m, kp))
        out.append(item)
    return out


def split_scenes(scenes: list[Path], val_fraction: float, warn) -> dict[Path, list[str]]:
    """{scene folder: subsets it goes to}: the last ``val_fraction`` of the scenes (at least one) to val, the
    rest to train; a single scene to both (with a warning)."""
    if len(scenes) == 1:
        warn(f"warning: {show(scenes[0])} is the only scene: it is both train and val")
        return {scenes[0]: ["train", "val"]}
    n_val = min(max(1, math.ceil(val_fraction * len(scenes))), len(scenes) - 1)
    return {sd: ["val" if i >= len(scenes) - n_val else "train"] for i, sd in enumerate(scenes)}


def data_yaml(out: Path, names: tuple[str, ...], spec: KeypointSpec | None) -> str:
    """data.yaml's text; every string JSON-quoted (a YAML double-quoted scalar), whatever it holds."""
    lines = [
        f"path: {json.dumps(str(out))}",
        'train: "images/train"',
        'val: "images/val"',
        "names:",
        *(f"  {i}: {json.dumps(n)}" for i, n in enumerate(names)),
    ]
    if spec is not None:
        lines += [
            f"kpt_shape: [{len(spec.names)}, 3]",
            f"flip_idx: {json.dumps(list(spec.flip_idx))}",
            "kpt_names:",
            *(f"  {i}: {json.dumps(list(spec.names))}" for i in range(len(names))),
        ]
    return "\n".join(lines) + "\n"


def _check_out(out: Path) -> None:
    if out.is_symlink() or (out.exists() and not out.is_dir()):
        raise UserError(f"--out {show(out)}: exists and is not a folder; give a new folder")
    if out.is_dir() and any(out.iterdir()):
        raise UserError(f"--out {show(out)}: exists and is not empty; give a new or empty folder")


def _write(out: Path, items: list[ImageLabels], yaml_text: str, copy: bool) -> None:
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".partial", dir=out.parent))
    try:
        for sub in ("images", "labels"):
            for subset in ("train", "val"):
                (tmp / sub / subset).mkdir(parents=True)
        for it in items:
            img = tmp / "images" / it.subset / it.name
            real = Path(os.path.realpath(it.src))
            if copy:
                shutil.copyfile(real, img)
            else:
                img.symlink_to(real)
            label = (tmp / "labels" / it.subset / it.name).with_suffix(".txt")
            label.write_text("".join(line + "\n" for line in it.lines))
        (tmp / "data.yaml").write_text(yaml_text)
        if out.is_dir():
            out.rmdir()  # checked empty: replaced by the finished export
        tmp.rename(out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def export_yolo(root: Path, out: Path, opts: YoloOptions, warn=print) -> tuple[int, int]:
    """Write the YOLO dataset of ``root``'s split ``opts.split`` into the new folder ``out``. Returns (images,
    labelled instances). Raises UserError (a BopFormatError or UnsafePathError naming the file) before
    writing anything when the dataset or ``out`` is unusable."""
    root, out = Path(root), Path(out).absolute()
    schemes = registered().class_schemes
    if opts.task not in TASKS or (opts.classes is not None and opts.classes not in schemes):
        raise UserError(f"task must be one of {TASKS}, classes one of {tuple(schemes)}")
    _check_out(out)
    check_dataset(root, opts.split)  # no read or write through a symlink that leaves the dataset
    spec = read_keypoint_spec(root)
    if opts.task == "pose" and spec is None:
        raise bop_io.BopFormatError(
            f"{root / 'models' / 'models_keypoints.json'}: missing; --task pose needs the keypoint names"
        )
    scenes = bop_io.scene_dirs(root, opts.split)
    if not scenes:
        raise UserError(f"{root / opts.split}: no scene folders to export")
    items: list[ImageLabels] = []
    for sd, subsets in split_scenes(scenes, opts.val_fraction, warn).items():
        for subset in subsets:
            items += scene_labels(sd, opts, spec, subset, warn)
    names = schemes[opts.classes or registered().default_classes()].names
    _write(out, items, data_yaml(out, names, spec if opts.task == "pose" else None), opts.copy)
    return len(items), sum(len(it.lines) for it in items)
