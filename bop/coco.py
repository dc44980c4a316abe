"""`strawberry-synth export-coco`: COCO instances (compressed RLE masks from mask_visib, boxes) from BOP."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from . import io as bop_io
from .io import find_image, mask_path, read_image, read_json


def export_coco(root: Path, out: Path, split: str = "train_pbr", min_visib_px: int = 1) -> int:
    """Write COCO JSON; returns the number of annotations. Images are referenced relative to ``root``."""
    import pycocotools.mask as cmask

    root = Path(root)
    info = read_json(root / "models" / "models_info.json")
    if not isinstance(info, dict) or not all(k.isdigit() for k in info):
        raise bop_io.BopFormatError(f"{root / 'models' / 'models_info.json'}: must be an object keyed by obj_id")
    extras = _variant_names(root)
    cats = [{"id": int(k), "name": extras.get(k, f"obj_{int(k):06d}"), "supercategory": "strawberry"}
            for k in sorted(info, key=int)]
    images, anns = [], []
    for sd in bop_io.scene_dirs(root, split):
        if not (sd / "scene_gt_info.json").is_file():
            raise bop_io.BopFormatError(f"{sd / 'scene_gt_info.json'}: file is missing (COCO boxes come from it)")
        sc = bop_io.read_scene(sd)
        gt_all, inf_all = sc["gt"], sc["info"]
        for k in sorted(gt_all, key=int):
            im = int(k)
            p = find_image(sd, "rgb", im)
            if p is None:
                raise bop_io.BopFormatError(f"{sd / 'rgb'}/{im:06d}.png: missing")
            h, w = read_image(p).shape[:2]
            image_id = int(sd.name) * 100000 + im
            images.append({"id": image_id, "file_name": str(p.relative_to(root)), "width": w, "height": h,
                           "scene_id": int(sd.name), "im_id": im})
            for gi, gt in enumerate(gt_all[k]):
                e = inf_all[k][gi]
                where = f"{sd / 'scene_gt_info.json'} [{k}][{gi}]"
                if not (isinstance(e.get("px_count_visib"), int) and bop_io._finite_list(e.get("bbox_visib"), 4)
                        and isinstance(e.get("visib_fract"), (int, float))):
                    raise bop_io.BopFormatError(f"{where}: needs px_count_visib (int), bbox_visib (4 numbers) and "
                                                "visib_fract (number)")
                if e["px_count_visib"] < min_visib_px:
                    continue
                m = _read_mask(mask_path(sd, "mask_visib", im, gi), w, h)
                rle = cmask.encode(np.asfortranarray(m.astype(np.uint8)))
                area = float(cmask.area(rle))
                rle["counts"] = rle["counts"].decode("ascii")
                anns.append({"id": len(anns) + 1, "image_id": image_id, "category_id": int(gt["obj_id"]),
                             "segmentation": rle, "area": area, "bbox": [float(x) for x in e["bbox_visib"]],
                             "iscrowd": 0, "visib_fract": float(e["visib_fract"]), "bop_gt_idx": gi})
    coco = {"info": {"description": f"COCO export of {root.name}/{split}"}, "images": images,
            "annotations": anns, "categories": cats}
    bop_io.atomic_write_bytes(Path(out), json.dumps(coco).encode())
    return len(anns)


def _read_mask(p: Path, w: int, h: int) -> np.ndarray:
    """A BOP mask: single channel, the image's size, values 0/255 only (a JPEG-damaged mask is refused)."""
    m = read_image(p)
    if m.ndim != 2:
        raise bop_io.BopFormatError(f"{p}: mask must be single-channel, got shape {m.shape}")
    if m.shape != (h, w):
        raise bop_io.BopFormatError(f"{p}: mask is {m.shape[1]}x{m.shape[0]}, its image is {w}x{h}")
    vals = np.unique(m)
    if not set(vals.tolist()) <= {0, 255}:
        raise bop_io.BopFormatError(f"{p}: mask values must be 0/255 only, found {vals[:6].tolist()} "
                                    "(lossy compression damage?)")
    return m > 0


def _variant_names(root: Path) -> dict:
    p = root / "models" / "strawberry_variants.json"
    if not p.is_file():
        return {}
    d = read_json(p)
    if not isinstance(d, dict) or not all(isinstance(v, dict) for v in d.values()):
        raise bop_io.BopFormatError(f"{p}: must be an object of {{obj_id: {{name, params}}}}")
    return {k: str(v.get("name", k)) for k, v in d.items()}
