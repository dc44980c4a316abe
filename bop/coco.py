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
    extras = _variant_names(root)
    cats = [{"id": int(k), "name": extras.get(k, f"obj_{int(k):06d}"), "supercategory": "strawberry"}
            for k in sorted(info, key=int)]
    images, anns = [], []
    for sd in bop_io.scene_dirs(root, split):
        gt_all = read_json(sd / "scene_gt.json")
        inf_all = read_json(sd / "scene_gt_info.json")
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
                if e["px_count_visib"] < min_visib_px:
                    continue
                m = read_image(mask_path(sd, "mask_visib", im, gi)) > 0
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


def _variant_names(root: Path) -> dict:
    p = root / "models" / "strawberry_variants.json"
    if not p.is_file():
        return {}
    return {k: v.get("name", k) for k, v in json.loads(p.read_text()).items()}
