"""Validator benchmark: seconds per object instance at 640x480, and peak memory as the dataset grows.

    python benchmarks/validate_bench.py --images 40 --instances 5 --scenes 1 4 16

Builds a BOP dataset of full-resolution procedural strawberries (about 50k triangles each) with the
project's own annotation code (no Blender needed), then replicates its scene folder with hard links to
make larger datasets cheaply. Each validation runs in a fresh process; its wall time and peak RSS are
printed. Flat memory across sizes shows that the validator streams.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))


def build(root: Path, n_images: int, n_inst: int, W=640, H=480, seed=0):
    from scipy.spatial.transform import Rotation

    from bop import io as bop_io
    from bop.annotate import annotate_instance, mask_png
    from bop.raster import render_depth
    from models.export import build_model, export_models

    export_models(root, n_variants=6, log=lambda *_: None)
    meshes = {i + 1: build_model(i)[2] for i in range(6)}
    K = np.array([[572.4, 0, 325.3], [0, 573.6, 242.0], [0, 0, 1]])
    (root / "camera.json").write_text(
        json.dumps(
            {"cx": 325.3, "cy": 242.0, "fx": 572.4, "fy": 573.6, "width": W, "height": H, "depth_scale": 0.1}
        )
    )
    sd = root / "train_pbr" / "000000"
    rng = np.random.default_rng(seed)
    gt, info, cam = {}, {}, {}
    for im in range(n_images):
        poses = []
        for _ in range(n_inst):
            oid = int(rng.integers(1, 7))
            R = Rotation.random(random_state=rng).as_matrix()
            t = np.array([rng.uniform(-80, 80), rng.uniform(-60, 60), rng.uniform(300, 500)])
            poses.append((oid, R, t))
        floor = np.full((H, W), 700.0)
        depths = [render_depth(meshes[o].vertices, meshes[o].faces, R, t, K, W, H) for o, R, t in poses]
        scene = floor
        for d in depths:
            scene = np.where((d > 0) & (d < scene), d, scene)
        dpng = bop_io.depth_to_png(scene, 0.1)
        bop_io.write_png(sd / "depth" / f"{im:06d}.png", dpng)
        bop_io.write_jpg(sd / "rgb" / f"{im:06d}.jpg", np.full((H, W, 3), 120, np.uint8))
        gt[str(im)], info[str(im)] = [], []
        cam[str(im)] = {"cam_K": K.ravel().tolist(), "depth_scale": 0.1}
        for gi, (o, R, t) in enumerate(poses):
            a = annotate_instance(meshes[o].vertices, meshes[o].faces, R, t, K, dpng * 0.1)
            bop_io.write_png(bop_io.mask_path(sd, "mask", im, gi), mask_png(a.mask))
            bop_io.write_png(bop_io.mask_path(sd, "mask_visib", im, gi), mask_png(a.mask_visib))
            gt[str(im)].append({"cam_R_m2c": R.ravel().tolist(), "cam_t_m2c": t.tolist(), "obj_id": o})
            info[str(im)].append(a.info)
    bop_io.write_json(sd / "scene_gt.json", gt)
    bop_io.write_json(sd / "scene_gt_info.json", info)
    bop_io.write_json(sd / "scene_camera.json", cam)


def replicate(root: Path, n_scenes: int):
    src = root / "train_pbr" / "000000"
    for s in range(1, n_scenes):
        dst = root / "train_pbr" / f"{s:06d}"
        if dst.exists():
            continue
        for f in src.rglob("*"):
            if f.is_file():
                g = dst / f.relative_to(src)
                g.parent.mkdir(parents=True, exist_ok=True)
                os.link(f, g)


def run_once(root: Path, scenes: list[int]) -> dict:
    code = (
        f"import json, resource, sys, time; sys.path.insert(0, {str(ROOT)!r})\n"
        "from bop.validate.checks import ValidateOptions\n"
        "from bop.validate.report import validate_dataset\n"
        "t = time.perf_counter(); lines = []\n"
        f"ok = validate_dataset({str(root)!r}, ValidateOptions(scenes={scenes!r}), log=lines.append)\n"
        "print(json.dumps({'ok': ok, 's': time.perf_counter() - t, 'rss_mb': "
        "resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 'last': lines[-1]}))"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    return json.loads(r.stdout.strip().splitlines()[-1])


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--images", type=int, default=40, help="images in the base scene")
    ap.add_argument("--instances", type=int, default=5, help="strawberries per image")
    ap.add_argument("--scenes", type=int, nargs="+", default=[1, 4, 16], help="dataset sizes in scenes")
    a = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp) / "ds"
        t0 = time.perf_counter()
        build(root, a.images, a.instances)
        print(
            f"built a {a.images}-image scene with {a.instances} strawberries each at 640x480 in "
            f"{time.perf_counter() - t0:.1f} s"
        )
        print(
            f"{'scenes':>6s} {'images':>7s} {'instances':>9s} {'seconds':>8s} {'s/instance':>10s} {'peak RSS MB':>11s}"
        )
        for n in a.scenes:
            replicate(root, n)
            r = run_once(root, list(range(n)))
            inst = n * a.images * a.instances
            print(
                f"{n:6d} {n * a.images:7d} {inst:9d} {r['s']:8.1f} {r['s'] / inst:10.3f} {r['rss_mb']:11.0f}"
                + ("" if r["ok"] else "  (validation FAILED: " + r["last"] + ")")
            )
    print(f"(this process: peak RSS {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:.0f} MB)")


if __name__ == "__main__":
    main()
