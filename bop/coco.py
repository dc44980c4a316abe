"""`strawberry-synth export-coco`: COCO instances from a BOP split, as bop_toolkit's ``calc_gt_coco.py``.

Per scene, ``scene_gt_coco.json`` (or ``scene_gt_coco_modal.json`` with modal boxes) in the format
bop_toolkit writes and reads: image ids are BOP im_ids, file names relative to the scene folder,
category ids are obj_ids, segmentations are uncompressed RLE of ``mask_visib/`` (of ``mask_seen/`` where the
scene has it: bop/extras.py), boxes are COCO boxes
(w = x_max - x_min + 1, unlike BOP's) of the full silhouette inside the image (``mask/``, "amodal") or of
the visible part ("modal"), and ``ignore`` is set below 10 % visibility. Instances with no visible pixel
are left out, as bop_toolkit does.

With the dataset's extras (bop/extras.py): categories of a class scheme (``--classes``) and COCO keypoints
(``categories[].keypoints`` and ``skeleton``, ``annotations[].keypoints`` and ``num_keypoints``).

Optionally also one combined file for the whole split (compressed RLE, image ids scene * 100000 + im_id).
"""

from __future__ import annotations

import json
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import io as bop_io
from .io import find_image, mask_path, read_image, read_json
from .paths import check_dataset

IGNORE_BELOW_VISIB = 0.1  # bop_toolkit: "ignore flag for objects smaller than 10% visible"


def coco_bbox(mask: np.ndarray) -> list[int]:
    """COCO box [x, y, w, h] of a binary mask: w and h count pixels (bop_toolkit's bbox_from_binary_mask)."""
    rows, cols = np.any(mask, axis=1), np.any(mask, axis=0)
    r = np.flatnonzero(rows)
    c = np.flatnonzero(cols)
    return [int(c[0]), int(r[0]), int(c[-1] - c[0] + 1), int(r[-1] - r[0] + 1)]


def rle_uncompressed(mask: np.ndarray) -> dict:
    """COCO's uncompressed RLE: run lengths in column-major order, starting with a run of zeros."""
    flat = np.asarray(mask, dtype=bool).ravel(order="F")
    counts: list[int] = []
    if flat.size and flat[0]:
        counts.append(0)
    if flat.size:
        edges = np.flatnonzero(np.concatenate(([True], flat[:-1] != flat[1:], [True])))
        counts.extend(np.diff(edges).tolist())
    return {"counts": counts, "size": [int(mask.shape[0]), int(mask.shape[1])]}


def read_mask(path: Path, shape) -> np.ndarray:
    """A BOP mask: single channel, the image's size, values 0/255 only (a JPEG-damaged mask is refused)."""
    if not path.is_file():
        raise bop_io.BopFormatError(f"{path}: missing")
    m = read_image(path)
    if m.ndim != 2 or m.shape != tuple(shape):
        raise bop_io.BopFormatError(
            f"{path}: a mask must be one channel of the image's size {tuple(shape)}, got shape {m.shape}"
        )
    vals = np.unique(m)
    if not set(vals.tolist()) <= {0, 255}:
        raise bop_io.BopFormatError(
            f"{path}: mask values must be 0/255 only, found {vals[:6].tolist()} (lossy compression damage?)"
        )
    return m > 0


@dataclass(frozen=True)
class CocoExtras:
    """What the dataset's extras add (bop/extras.py): a class scheme instead of one category per obj_id
    (``classes``, None: obj_ids) and keypoints (``keypoints``, None: none)."""

    classes: str | None = None
    keypoints: object = None  # bop.extras.KeypointSpec


def _warn(msg: str) -> None:
    print(msg, file=sys.stderr)


def _extra_fields(ann: dict, e: dict, opts: CocoExtras, where: str) -> None:
    """Set the category from the class scheme and the COCO keypoints of one annotation from its extras."""
    from .extras import instance_class, instance_keypoints, registered

    if opts.classes is not None:
        ann["category_id"] = instance_class(registered().class_schemes[opts.classes], e, where) + 1
    if opts.keypoints is not None:
        kp = instance_keypoints(e, opts.keypoints, where)  # type: ignore[arg-type]
        kp[kp[:, 2] == 0] = 0.0  # COCO: an unlabelled keypoint is 0, 0, 0
        ann["keypoints"] = [round(float(x), 3) if i % 3 < 2 else int(x) for i, x in enumerate(kp.ravel())]
        ann["num_keypoints"] = int((kp[:, 2] > 0).sum())


def scene_coco(
    sd: Path, categories: list[dict], bbox_type: str = "amodal", extras: CocoExtras = CocoExtras()
) -> dict:
    """The scene_gt_coco.json content of one BOP scene folder. Masks (segmentation, area, modal boxes) are
    the seen masks (``mask_seen/``) where the scene has them, else BOP's ``mask_visib/`` (with a warning)."""
    from .extras import mask_kind, registered

    if bbox_type not in ("amodal", "modal"):
        raise ValueError(f"bbox_type must be 'amodal' or 'modal', got {bbox_type!r}")
    if not (sd / "scene_gt_info.json").is_file():
        raise bop_io.BopFormatError(
            f"{sd / 'scene_gt_info.json'}: file is missing (the ignore flags come from it)"
        )
    sc = bop_io.read_scene(sd)  # structure checked, errors name the file and key
    gt_all, inf_all, ex_all = sc["gt"], sc["info"], sc["extra"]
    kind = mask_kind(sd, _warn)
    extra_file = registered().instance_path(sd)
    if (extras.classes is not None or extras.keypoints is not None) and not ex_all:
        raise bop_io.BopFormatError(f"{extra_file}: missing (the classes and keypoints come from it)")
    images: list[dict] = []
    anns: list[dict] = []
    for k in sorted(gt_all, key=int):
        im = int(k)
        p = find_image(sd, "rgb", im)
        if p is None:
            raise bop_io.BopFormatError(f"{sd / 'rgb'}/{im:06d}.png: missing")
        h, w = read_image(p).shape[:2]
        images.append({"id": im, "file_name": str(p.relative_to(sd)), "width": w, "height": h, "license": 1})
        for gi, gt in enumerate(gt_all[k]):
            e = inf_all[k][gi]
            if not isinstance(e.get("visib_fract"), (int, float)):
                raise bop_io.BopFormatError(
                    f"{sd / 'scene_gt_info.json'} [{k}][{gi}]: needs visib_fract (number)"
                )
            visib = read_mask(mask_path(sd, kind, im, gi), (h, w))
            if visib.sum() < 1:
                continue
            box_mask = read_mask(mask_path(sd, "mask", im, gi), (h, w)) if bbox_type == "amodal" else visib
            if box_mask.sum() < 1:
                continue
            anns.append(
                {
                    "id": len(anns) + 1,
                    "image_id": im,
                    "category_id": int(gt["obj_id"]),
                    "iscrowd": 0,
                    "area": int(visib.sum()),
                    "bbox": coco_bbox(box_mask),
                    "segmentation": rle_uncompressed(visib),
                    "width": w,
                    "height": h,
                    "ignore": bool(float(e["visib_fract"]) < IGNORE_BELOW_VISIB),
                }
            )
            if ex_all:
                _extra_fields(anns[-1], ex_all[k][gi], extras, f"{extra_file} [{k}][{gi}]")
    return {
        "info": {"description": f"{sd.parent.name}/{sd.name}", "version": "0.1.0"},
        "licenses": [],
        "categories": categories,
        "images": images,
        "annotations": anns,
    }


def export_coco(
    root: Path,
    out: Path | None = None,
    split: str = "train_pbr",
    bbox_type: str = "amodal",
    scene_files: bool = True,
    classes: str | None = None,
) -> int:
    """Write scene_gt_coco.json into every scene (``scene_files``) and/or one combined COCO file ``out``.
    Categories are the obj_ids (named by the registered model names file, :mod:`bop.extras`), or the
    classes of ``classes`` (a key of the registered ``DatasetExtras.class_schemes``); with
    ``models/models_keypoints.json`` each category and annotation carries COCO keypoints.

    Returns the number of annotations; raises a BopFormatError naming the file and field of bad input.
    """
    import pycocotools.mask as cmask

    from .extras import read_keypoint_spec, registered

    root = Path(root)
    check_dataset(root, split)  # no read or write through a symlink that leaves the dataset
    info = read_json(root / "models" / "models_info.json")
    if not isinstance(info, dict) or not all(bop_io.is_id(k) for k in info):
        raise bop_io.BopFormatError(
            f"{root / 'models' / 'models_info.json'}: must be an object keyed by obj_id"
        )
    reg = registered()
    extras = _model_names(root, reg.model_names_file)
    if classes is None:
        cats = [
            {"id": int(k), "name": extras.get(k, str(int(k))), "supercategory": reg.supercategory}
            for k in sorted(info, key=int)
        ]
    else:
        names = reg.class_schemes[classes].names
        cats = [{"id": i + 1, "name": n, "supercategory": reg.supercategory} for i, n in enumerate(names)]
    spec = read_keypoint_spec(root)
    if spec is not None:
        for c in cats:
            c["keypoints"], c["skeleton"] = list(spec.names), [list(e) for e in spec.skeleton]
    opts = CocoExtras(classes, spec)
    name = "scene_gt_coco.json" if bbox_type == "amodal" else "scene_gt_coco_modal.json"
    images: list[dict] = []
    anns: list[dict] = []
    for sd in bop_io.scene_dirs(root, split):
        sc = scene_coco(sd, cats, bbox_type, opts)
        if scene_files:
            bop_io.atomic_write_bytes(sd / name, json.dumps(sc).encode())
        base = int(sd.name) * 100000
        for img in sc["images"]:
            images.append(
                {
                    **img,
                    "id": base + img["id"],
                    "file_name": str((sd / img["file_name"]).relative_to(root)),
                    "scene_id": int(sd.name),
                    "im_id": img["id"],
                }
            )
        for a in sc["annotations"]:
            rle = cmask.frPyObjects(a["segmentation"], *a["segmentation"]["size"])
            rle["counts"] = rle["counts"].decode("ascii")
            anns.append({**a, "id": len(anns) + 1, "image_id": base + a["image_id"], "segmentation": rle})
    if out is not None:
        coco = {
            "info": {"description": f"COCO export of {root.name}/{split}"},
            "licenses": [],
            "images": images,
            "annotations": anns,
            "categories": cats,
        }
        bop_io.atomic_write_bytes(Path(out), json.dumps(coco).encode())
    return len(anns)


def _model_names(root: Path, file: str | None) -> dict:
    """{obj_id: name} from ``models/<file>`` (the registered model names file), {} without one. Raises a
    BopFormatError naming the file when it is not an object of objects."""
    p = root / "models" / file if file else None
    if p is None or not p.is_file():
        return {}
    d = read_json(p)
    if not isinstance(d, dict) or not all(isinstance(v, dict) for v in d.values()):
        raise bop_io.BopFormatError(f"{p}: must be an object of {{obj_id: {{name, params}}}}")
    return {k: str(v.get("name", k)) for k, v in d.items()}
