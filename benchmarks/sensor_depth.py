"""Sensor depth per preset: the error against exact depth by distance, its growth exponent, the fill rate, and
the cost per image of each camera.depth_noise mode against the ideal camera.

    python benchmarks/sensor_depth.py                         # flat targets + table-top and field, 640x480
    python benchmarks/sensor_depth.py --only flat             # the analytic flat target alone (no Blender)
    python benchmarks/sensor_depth.py --only flat-stereo      # the stereo mode on a plane in Cycles
    python benchmarks/sensor_depth.py --resolution 320x240 --presets realsense_d435 --modes analytic

flat: a textured plane (random albedo per pixel) square to the camera at distances across each preset's
range, in the analytic model. flat-stereo: a textured plane in Cycles (generator/blender/flat_target.py) at
9 distances from 1.04x min-Z to 1 m and one at 0.8x min-Z, its IR pair matched as camera.depth_noise:
stereo does. All figures are taken on surface pixels in the device's stereo view (see measured()). scenes: one table-top scene (configs/paper.yaml) and one field scene
(configs/field.yaml) per preset, built and settled once; each view is rendered once as the ideal camera
does (RGB, exact depth), then each mode makes its sensor depth of that view. Per preset and mode it prints
the RMS of sensor minus exact depth per 100 mm bin, the exponent a of RMS ~ z^a fitted over the bins,
RMS / law at 0.3 m and 0.5 m (the stereo law with the datasheet baseline and f_px and subpixel 0.05 and
0.1: a ratio inside [0.5, 2] for either is within a factor of two), the fill rate inside the range, the
count of pixels nearer than the minimum range that have a depth (must be 0), and the seconds per image of
the ideal render and of each mode on top of it.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from bop.sensor_depth import DepthErrorTable, DepthPair, away_from_edges  # noqa: E402
from generator.spec.depth_noise import ViewInputs, analytic_depth  # noqa: E402
from generator.spec.sensors import PRESETS, SensorPreset  # noqa: E402
from generator.spec.stereo_depth import in_stereo_view  # noqa: E402

SUBPIXEL_BAND = (0.05, 0.1)


def law_mm(dev: SensorPreset, z_mm, subpixel: float):
    """The stereo law's RMS (mm) at depths ``z_mm`` with the datasheet f_px and baseline."""
    return np.asarray(z_mm, float) ** 2 * subpixel / (dev.depth_focal_px() * dev.baseline_m * 1000.0)


def measured(exact: np.ndarray, sensor: np.ndarray, fx: float, dev: SensorPreset) -> tuple[DepthPair, int]:
    """The pixels the figures are measured on: on a surface (no exact-depth discontinuity within a few
    pixels, as datasheet RMS is measured on planes) and in the device's stereo view (not the left band its
    disparity search cannot reach, not outside the left imager); and the count of those nearer than the
    minimum range that have a sensor depth."""
    keep = away_from_edges(exact) & in_stereo_view(exact, fx, dev)
    e = np.where(keep, exact, 0.0)
    return DepthPair(e, sensor), int((sensor[(e > 0) & (e < dev.min_z_m * 1000)] > 0).sum())


def figures(dev: SensorPreset, table: DepthErrorTable, near_filled: int) -> dict:
    """Exponent, law ratios at 0.3 and 0.5 m, fill rate in range, from a table of 100 mm bins."""
    rows = [r for r in table.rows() if r["rms_mm"] is not None and r["fill"] * r["pixels"] >= 200]
    in_range = [
        r
        for r in table.rows()
        if r["range_mm"][0] >= dev.min_z_m * 1000 and r["range_mm"][1] <= dev.max_z_m * 1000
    ]
    mid = np.array([r["mean_z_mm"] for r in rows])
    rms = np.array([r["rms_mm"] for r in rows])
    a = float(np.polyfit(np.log(mid), np.log(rms), 1)[0]) if len(rows) >= 3 else float("nan")
    ratio = {}
    for z in (300.0, 500.0):
        r = [x for x in rows if x["range_mm"][0] < z <= x["range_mm"][1]]  # the law at the bin's mean depth
        ratio[z] = (
            tuple(r[0]["rms_mm"] / float(law_mm(dev, r[0]["mean_z_mm"], s)) for s in SUBPIXEL_BAND)
            if r
            else None
        )
    n = sum(r["pixels"] for r in in_range)
    fill = sum(r["fill"] * r["pixels"] for r in in_range) / n if n else float("nan")
    return {"rows": rows, "a": a, "ratio": ratio, "fill": fill, "near_filled": near_filled}


def print_figures(label: str, dev: SensorPreset, f: dict, cost: str = "") -> None:
    """Two lines: the figures of ``figures`` (and the cost), then the RMS per bin."""

    def within(rt):
        if rt is None:
            return "n/a (no bin)"
        ok = any(0.5 <= x <= 2.0 for x in rt)
        return f"{rt[0]:.2f}-{rt[1]:.2f} x law ({'within 2x' if ok else 'NOT within 2x'})"

    print(
        f"{label:<34} a={f['a']:.2f}  0.3 m: {within(f['ratio'][300.0])}  0.5 m: {within(f['ratio'][500.0])}"
        f"  fill in range {f['fill']:.1%}  min-range px with depth {f['near_filled']}{cost}"
    )
    print(
        "    RMS mm by bin: "
        + ", ".join(
            f"{r['range_mm'][0] / 1000:.1f}-{r['range_mm'][1] / 1000:.1f} m {r['rms_mm']:.2f}"
            for r in f["rows"]
        )
    )


def flat(width: int, height: int, presets: list[str]) -> None:
    """The analytic model on a flat textured target at distances across each preset's range."""
    print(f"== flat textured target, analytic, {width}x{height}")
    rng = np.random.default_rng(0)
    tex = rng.uniform(0.05, 0.6, (height, width, 3))
    for name in presets:
        dev = PRESETS[name]
        fx, fy = dev.color.focal_px(width, height)
        K = np.array([[fx, 0, width / 2], [0, fy, height / 2], [0, 0, 1.0]])
        table, near = DepthErrorTable.empty(), 0
        hi = min(dev.max_z_m, 2.0)
        for z in np.arange(dev.min_z_m * 1000 - 50, hi * 1000, 25.0):
            exact = np.full((height, width), z)
            s = analytic_depth(ViewInputs(exact, tex, K), dev, rng)
            if z < dev.min_z_m * 1000:
                near += int((s > 0).sum())
            table.add(DepthPair(exact, s))
        print_figures(name, dev, figures(dev, table, near))


def flat_stereo(width: int, height: int, presets: list[str]) -> None:
    """The stereo mode on a textured plane in Cycles at distances across each preset's range (to 1 m), and
    at 0.8x its minimum depth (the near count)."""
    from generator.blender.flat_target import FlatTarget, render_flat_target
    from generator.spec.stereo_depth import stereo_depth

    print(f"== flat textured target, stereo (Cycles IR pair + SGBM), {width}x{height}")
    rng = np.random.default_rng(0)
    for name in presets:
        dev = PRESETS[name]
        table, near = DepthErrorTable.empty(), 0
        zs = [0.8 * dev.min_z_m, *np.geomspace(dev.min_z_m * 1.04, min(dev.max_z_m, 1.0), 9)]
        with tempfile.TemporaryDirectory() as tmp:
            for z in zs:
                left, right, K = render_flat_target(FlatTarget(width, height, float(z)), dev, Path(tmp))
                s = stereo_depth(left, right, K, dev, rng)
                pair, n_near = measured(np.full((height, width), z * 1000.0), s, float(K[0, 0]), dev)
                near += n_near
                table.add(pair)
        print_figures(name, dev, figures(dev, table, near))


def scenes(
    width: int, height: int, presets: list[str], modes: list[str], views: int, kinds: list[str]
) -> None:
    """Generated scenes: one render per view as the ideal camera, then each mode's sensor depth of it."""
    from generator.blender.meshes import BlenderModelCache
    from generator.blender.scene_stages import add_sensor_depth, prepare_scene, render_view, setup_camera
    from generator.spec.config import load_config

    configs = {"table-top": "configs/paper.yaml", "field": "configs/field.yaml"}
    for kind, config in ((k, configs[k]) for k in kinds):
        for name in presets:
            dev = PRESETS[name]
            sets = {
                "camera.width": width,
                "camera.height": height,
                "camera.sensor": name,
                "camera.depth_noise": "stereo" if "stereo" in modes else "analytic",
                "dataset.views_per_scene": views,
            }
            cfg = load_config(ROOT / config, overrides=sets)
            cfg_modes = {
                m: cfg.model_copy(update={"camera": cfg.camera.model_copy(update={"depth_noise": m})})
                for m in modes
            }
            cache = BlenderModelCache(cfg)
            prepared = prepare_scene(cfg, 0, cache)
            setup_camera(cfg, prepared)
            tables = {m: DepthErrorTable.empty() for m in modes}
            near = dict.fromkeys(modes, 0)
            cost = {"ideal": 0.0, **dict.fromkeys(modes, 0.0)}
            with tempfile.TemporaryDirectory() as tmp:
                for im, view in enumerate(prepared.views):
                    t0 = time.perf_counter()
                    rendered = render_view(cfg, prepared, view, Path(tmp) / f"v{im}.exr")
                    cost["ideal"] += time.perf_counter() - t0
                    for m in modes:
                        t0 = time.perf_counter()
                        add_sensor_depth(cfg_modes[m], prepared, im, rendered, Path(tmp))
                        cost[m] += time.perf_counter() - t0
                        s = rendered.depth_sensor_png.astype(np.float64) * cfg.dataset.depth_scale
                        pair, n_near = measured(rendered.depth_q, s, cfg.camera.intrinsics()[0], dev)
                        near[m] += n_near
                        tables[m].add(pair)
            n = len(prepared.views)
            print(
                f"== {kind} ({config}), {name}, {width}x{height}, {n} views: ideal {cost['ideal'] / n:.2f} s/image"
            )
            for m in modes:
                c = f"  cost {(cost['ideal'] + cost[m]) / n:.2f} s/image = {(cost['ideal'] + cost[m]) / cost['ideal']:.2f}x ideal"
                print_figures(f"  {m}", dev, figures(dev, tables[m], near[m]), c)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--resolution", default="640x480")
    ap.add_argument("--presets", default=",".join(PRESETS))
    ap.add_argument("--modes", default="analytic,stereo")
    ap.add_argument("--views", type=int, default=2)
    ap.add_argument("--only", choices=["flat", "flat-stereo", "scenes"])
    ap.add_argument("--kinds", default="table-top,field", help="scene kinds of the scenes part")
    a = ap.parse_args()
    w, h = (int(x) for x in a.resolution.split("x"))
    presets = a.presets.split(",")
    if a.only in (None, "flat"):
        flat(w, h, presets)
    if a.only in (None, "flat-stereo"):
        flat_stereo(w, h, presets)
    if a.only in (None, "scenes"):
        scenes(w, h, presets, a.modes.split(","), a.views, a.kinds.split(","))


if __name__ == "__main__":
    main()
