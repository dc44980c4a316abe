"""A small BOP dataset built independently of the project's writer and rasteriser.

Masks, depth and scene_gt_info come from trimesh ray casting through pixel centres (pixel (x, y) at
(x + 0.5, y + 0.5), bop_toolkit's convention), written with plain json/imageio; the distance images and
boxes follow bop_toolkit's misc.depth_im_to_dist_im_fast and misc.calc_2d_bbox definitions. Used to test the validator, COCO export, etc.
"""

from __future__ import annotations

import json
from pathlib import Path

import imageio.v3 as iio
import numpy as np
import trimesh

try:  # Intel Embree (the dev extra's embreex): the same hits as trimesh's own intersector, about 15x faster
    from trimesh.ray.ray_pyembree import RayMeshIntersector
except ImportError:
    from trimesh.ray.ray_triangle import RayMeshIntersector

W, H = 128, 96
K = np.array([[200.0, 0, 64.0], [0, 200.0, 48.0], [0, 0, 1]])
DEPTH_SCALE = 0.1
BACKGROUND_Z = 700.0


def rot(axis, deg):
    a = np.asarray(axis, float) / np.linalg.norm(axis)
    return trimesh.transformations.rotation_matrix(np.deg2rad(deg), a)[:3, :3]


def models():
    sphere = trimesh.creation.icosphere(subdivisions=3, radius=30.0)
    box = trimesh.creation.box(extents=(50.0, 36.0, 24.0))
    box = box.subdivide().subdivide()
    return {1: sphere, 2: box}


# image id -> list of (obj_id, R, t)
POSES = {
    0: [
        (1, rot([1, 1, 0], 30), np.array([-25.0, 0.0, 420.0])),
        # the box in front and overlapping the sphere; its back face within 15 mm of the sphere's front
        (2, rot([0, 1, 0.3], 20), np.array([12.0, 6.0, 392.0])),
    ],
    1: [
        (2, rot([1, 0, 0], 60), np.array([-150.0, -10.0, 450.0])),  # truncated at the left border
        (1, rot([0, 0, 1], 10), np.array([40.0, 10.0, 500.0])),
    ],
}


def cast(mesh: trimesh.Trimesh, R, t, width, height, offset=(0, 0), K=K):
    """Z depth of ``mesh`` at pose through pixel centres of a (width x height) canvas."""
    m = mesh.copy()
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, t
    m.apply_transform(T)
    uv = (m.vertices[:, :2] / m.vertices[:, 2:3]) * [K[0, 0], K[1, 1]] + [
        K[0, 2] + offset[0],
        K[1, 2] + offset[1],
    ]
    x0, y0 = np.maximum(np.floor(uv.min(0)).astype(int) - 1, 0)
    x1, y1 = np.minimum(np.ceil(uv.max(0)).astype(int) + 1, [width - 1, height - 1])
    depth = np.zeros((height, width))
    if x1 < x0 or y1 < y0:
        return depth
    ys, xs = np.mgrid[y0 : y1 + 1, x0 : x1 + 1]
    d = np.stack(
        [
            (xs.ravel() + 0.5 - K[0, 2] - offset[0]) / K[0, 0],
            (ys.ravel() + 0.5 - K[1, 2] - offset[1]) / K[1, 1],
            np.ones(xs.size),
        ],
        1,
    )
    loc, ir, _ = RayMeshIntersector(m).intersects_location(np.zeros_like(d), d, multiple_hits=False)
    depth[ys.ravel()[ir], xs.ravel()[ir]] = loc[:, 2]
    return depth


def dist(depth):
    xs = (np.arange(depth.shape[1]) - K[0, 2]) / K[0, 0]
    ys = (np.arange(depth.shape[0]) - K[1, 2]) / K[1, 1]
    return depth * np.sqrt(xs[None] ** 2 + ys[:, None] ** 2 + 1)


def bbox(xs, ys):
    if len(xs) == 0:
        return [-1, -1, -1, -1]
    return [int(xs.min()), int(ys.min()), int(xs.max() - xs.min()), int(ys.max() - ys.min())]


def write_ply(path: Path, mesh: trimesh.Trimesh):
    path.parent.mkdir(parents=True, exist_ok=True)
    m = trimesh.Trimesh(
        mesh.vertices,
        mesh.faces,
        vertex_colors=np.tile([200, 30, 30, 255], (len(mesh.vertices), 1)),
        process=False,
    )
    path.write_bytes(trimesh.exchange.ply.export_ply(m, encoding="binary", vertex_normal=True))


def make_dataset(root: Path, zbuffer_visib: bool = False) -> Path:
    """Write a correct two-image BOP dataset (or, with ``zbuffer_visib``, z-buffer visible masks)."""
    root = Path(root)
    ms = models()
    info = {}
    for oid, m in ms.items():
        write_ply(root / "models" / f"obj_{oid:06d}.ply", m)
        v = m.vertices
        d = max(np.linalg.norm(v[i] - v, axis=1).max() for i in range(len(v)))
        e = {
            "diameter": float(d),
            "min_x": float(v[:, 0].min()),
            "min_y": float(v[:, 1].min()),
            "min_z": float(v[:, 2].min()),
        }
        e.update({f"size_{a}": float(v[:, i].max() - v[:, i].min()) for i, a in enumerate("xyz")})
        if oid == 1:
            e["symmetries_continuous"] = [{"axis": [0, 0, 1], "offset": [0, 0, 0]}]
        info[str(oid)] = e
    (root / "models" / "models_info.json").write_text(json.dumps(info))
    (root / "camera.json").write_text(
        json.dumps(
            {
                "cx": K[0, 2],
                "cy": K[1, 2],
                "fx": K[0, 0],
                "fy": K[1, 1],
                "width": W,
                "height": H,
                "depth_scale": DEPTH_SCALE,
            }
        )
    )
    sd = root / "train_pbr" / "000000"
    for sub in ("rgb", "depth", "mask", "mask_visib"):
        (sd / sub).mkdir(parents=True, exist_ok=True)
    scene_gt, scene_info, scene_cam = {}, {}, {}
    for im, inst in POSES.items():
        depths = [cast(ms[o], R, t, W, H) for o, R, t in inst]
        scene = np.full((H, W), BACKGROUND_Z)
        for d in depths:
            scene = np.where((d > 0) & (d < scene), d, scene)
        depth_png = np.round(scene / DEPTH_SCALE).astype(np.uint16)
        scene_q = depth_png.astype(float) * DEPTH_SCALE
        rgb = np.full((H, W, 3), 90, np.uint8)
        for k, d in enumerate(depths):
            rgb[d > 0] = (60 + 80 * k, 40, 200 - 80 * k)
        iio.imwrite(sd / "rgb" / f"{im:06d}.png", rgb)
        iio.imwrite(sd / "depth" / f"{im:06d}.png", depth_png)
        scene_gt[str(im)], scene_info[str(im)] = [], []
        scene_cam[str(im)] = {"cam_K": K.ravel().tolist(), "depth_scale": DEPTH_SCALE}
        zbuf_owner = np.argmin(np.stack([np.where(d > 0, d, np.inf) for d in depths]), 0)
        for gi, ((o, R, t), d) in enumerate(zip(inst, depths, strict=True)):
            big = cast(ms[o], R, t, 3 * W, 3 * H, offset=(W, H))
            mask = d > 0
            if zbuffer_visib:
                vis = mask & (zbuf_owner == gi)
            else:
                vis = mask & ((dist(d) - dist(scene_q) <= 15.0) | (scene_q == 0))
            iio.imwrite(sd / "mask" / f"{im:06d}_{gi:06d}.png", (mask * 255).astype(np.uint8))
            iio.imwrite(sd / "mask_visib" / f"{im:06d}_{gi:06d}.png", (vis * 255).astype(np.uint8))
            ys, xs = np.nonzero(big > 0)
            vy, vx = np.nonzero(vis)
            scene_gt[str(im)].append({"cam_R_m2c": R.ravel().tolist(), "cam_t_m2c": t.tolist(), "obj_id": o})
            scene_info[str(im)].append(
                {
                    "bbox_obj": bbox(xs - W, ys - H),
                    "bbox_visib": bbox(vx, vy),
                    "px_count_all": int(len(xs)),
                    "px_count_valid": int((mask & (scene_q > 0)).sum()),
                    "px_count_visib": int(vis.sum()),
                    "visib_fract": float(vis.sum() / max(len(xs), 1)),
                }
            )
    (sd / "scene_gt.json").write_text(json.dumps(scene_gt))
    (sd / "scene_gt_info.json").write_text(json.dumps(scene_info))
    (sd / "scene_camera.json").write_text(json.dumps(scene_cam))
    return root
