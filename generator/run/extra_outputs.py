"""Extra per-view outputs next to the BOP files, off by default (``output.*``), from the same Cycles render.

- ``depth_exr/{im:06d}.exr``: float32 depth (channel ``Z``), millimetres, the Z coordinate as BOP's depth
  PNG (not the distance along the ray), unquantised; 0 where nothing was hit.
- ``normals/{im:06d}.exr``: camera-space unit normals (channels ``X``, ``Y``, ``Z``) in BOP's OpenCV camera
  axes (x right, y down, z forward); 0 where nothing was hit.
- ``xyz/{im:06d}.exr`` (``output.object_coords``): per pixel, the model-frame coordinates (channels ``X``, ``Y``,
  ``Z``, mm) of the strawberry seen there (``instance_id/`` says which), 0 elsewhere: the training target of
  dense-correspondence pose methods. From the BOP rasteriser's depth of the model at its pose (bop/raster.py),
  back-projected through cam_K and the inverse pose; Cycles' depth agrees within a fraction of a millimetre.
- ``instance_id/{im:06d}.png``: uint16 instance map from Cycles' object-index pass: ``gt_idx + 1`` for the
  strawberry at index gt_idx of ``scene_gt[im]``, ``1000 + k`` for distractor k, 0 for the room.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from common import fixedmath as fm


def write_exr(path: Path, channels: dict[str, np.ndarray]) -> None:
    """A single-part float32 EXR (ZIP), written to a temporary name and renamed."""
    import OpenEXR

    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp.exr")
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    with OpenEXR.File(
        header, {k: np.ascontiguousarray(v, dtype=np.float32) for k, v in channels.items()}
    ) as f:
        f.write(str(tmp))
    os.replace(tmp, path)


def camera_normals(passes: dict, R_w2c: np.ndarray) -> np.ndarray:
    """World-space normals of Cycles' Normal pass rotated into the OpenCV camera frame, (H, W, 3)."""
    n = np.stack([passes[f"ViewLayer.Normal.{c}"] for c in "XYZ"], -1).astype(np.float64)
    nc = fm.matmul(n, np.asarray(R_w2c, dtype=np.float64).T)
    norm = fm.norm(nc, axis=-1, keepdims=True)
    return np.where(norm > 1e-6, nc / np.maximum(norm, 1e-12), 0.0)


def object_coords(ids: np.ndarray, instances: list, K: np.ndarray) -> np.ndarray:
    """(H, W, 3) float32 model-frame XYZ (mm) of the strawberry seen at each pixel, 0 where none is. ``ids`` is the
    instance map (gt_idx + 1 per berry); ``instances`` lists (R, t mm, model depth raster mm) per gt_idx, the
    raster 0 off the silhouette. Pixel (x, y) is the ray through (x + 0.5, y + 0.5), bop_toolkit's convention."""
    H, W = ids.shape
    out = np.zeros((H, W, 3), np.float32)
    for gi, (R, t, depth) in enumerate(instances):
        ys, xs = np.nonzero((ids == gi + 1) & (depth > 0))
        z = depth[ys, xs].astype(np.float64)
        p_c = np.stack([(xs + 0.5 - K[0, 2]) / K[0, 0] * z, (ys + 0.5 - K[1, 2]) / K[1, 1] * z, z], 1)
        out[ys, xs] = fm.matmul(p_c - np.asarray(t), np.asarray(R))  # R^T (p - t), row-wise
    return out


def write_view_extras(part: Path, im: int, passes: dict, depth_mm: np.ndarray, R_w2c, opts, write_ids: bool):
    """The view's extra files that ``opts`` (OutputCfg) and ``write_ids`` ask for (object coordinates are
    written by :func:`write_object_coords`)."""
    from bop import io as bop_io

    if opts.depth_exr:
        write_exr(part / "depth_exr" / f"{im:06d}.exr", {"Z": depth_mm})
    if opts.normals:
        n = camera_normals(passes, R_w2c)
        write_exr(part / "normals" / f"{im:06d}.exr", {"X": n[..., 0], "Y": n[..., 1], "Z": n[..., 2]})
    if write_ids:
        bop_io.write_png(
            part / "instance_id" / f"{im:06d}.png",
            np.round(passes["ViewLayer.Object Index.X"]).astype(np.uint16),
        )


def write_object_coords(part: Path, im: int, xyz: np.ndarray) -> None:
    """``xyz/{im:06d}.exr`` of :func:`object_coords`."""
    write_exr(part / "xyz" / f"{im:06d}.exr", {"X": xyz[..., 0], "Y": xyz[..., 1], "Z": xyz[..., 2]})
