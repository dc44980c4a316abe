"""BOP annotations from models at their poses and a scene depth image (bpy-free).

Follows bop_toolkit's calc_gt_masks / calc_gt_info (visibility mode "bop19"): an object pixel is visible
where the object's distance minus the scene's distance is at most ``delta`` mm, or where the scene has
no depth. px_count_all and bbox_obj come from the silhouette on a canvas three times the image size.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .io import calc_2d_bbox
from .raster import Silhouette, depth_to_dist


@dataclass
class InstanceAnnotation:
    """What BOP stores for one ground truth of one image: the full silhouette ``mask`` (mask/), its visible
    part ``mask_visib`` (mask_visib/), the object's own depth (mm) and its scene_gt_info.json entry ``info``.
    """

    mask: np.ndarray  # bool (H, W): full silhouette inside the image (BOP mask/)
    mask_visib: np.ndarray  # bool (H, W)
    depth: np.ndarray  # float32 (H, W): model depth in mm, 0 outside
    info: dict  # scene_gt_info entry


def visible_mask(dist_obj: np.ndarray, dist_scene: np.ndarray, delta: float) -> np.ndarray:
    """The visible pixels of an object (bop_toolkit's BOP19 rule): inside its silhouette (``dist_obj`` > 0)
    and at most ``delta`` behind the scene's surface, or where the scene has no depth (0). Distances are along
    the camera rays, in the unit of ``delta`` (mm)."""
    obj = dist_obj > 0
    return obj & ((dist_obj - dist_scene <= delta) | (dist_scene == 0))


def annotate_instance(vertices, faces, R, t, K, scene_depth_mm, delta: float = 15.0) -> InstanceAnnotation:
    """Rasterise a model (``vertices``, ``faces``, mm) in pose ``R``, ``t`` with camera ``K`` into an image
    of the scene's rendered depth's size and compare it with that depth (``scene_depth_mm``, H x W, mm, 0: no
    surface). Returns its masks,
    depth and scene_gt_info entry (``bbox_obj``, ``bbox_visib``, ``px_count_all``, ``px_count_valid``,
    ``px_count_visib``, ``visib_fract``) as bop_toolkit's calc_gt_info computes them with tolerance ``delta``
    (mm); an object with no visible pixel gets boxes of -1."""
    height, width = np.shape(scene_depth_mm)
    sil = Silhouette(vertices, faces, R, t, K, width, height)
    depth = sil.in_image()
    mask = depth > 0
    dist_obj = depth_to_dist(depth, K)
    dist_scene = depth_to_dist(np.asarray(scene_depth_mm, dtype=np.float64), K)
    vis = visible_mask(dist_obj, dist_scene, delta)
    xs_all, ys_all = sil.xs_all, sil.ys_all
    px_all = int(sil.px_count_all)
    px_valid = int(np.count_nonzero(mask & (np.asarray(scene_depth_mm) > 0)))
    px_visib = int(np.count_nonzero(vis))
    if px_visib > 0:
        ys, xs = np.nonzero(vis)
        bbox_visib = calc_2d_bbox(xs, ys)
        bbox_obj = calc_2d_bbox(xs_all, ys_all)
    else:
        bbox_visib = [-1, -1, -1, -1]
        bbox_obj = [-1, -1, -1, -1]
    info = {
        "bbox_obj": bbox_obj,
        "bbox_visib": bbox_visib,
        "px_count_all": px_all,
        "px_count_valid": px_valid,
        "px_count_visib": px_visib,
        "visib_fract": float(px_visib / px_all) if px_all > 0 else 0.0,
    }
    return InstanceAnnotation(mask=mask, mask_visib=vis, depth=depth, info=info)


def mask_png(mask: np.ndarray) -> np.ndarray:
    """A boolean mask as the pixels of a BOP mask PNG: uint8, 255 inside and 0 outside."""
    return np.where(mask, 255, 0).astype(np.uint8)
