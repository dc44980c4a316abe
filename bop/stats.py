"""`stats`: distributions over a BOP split (plots with matplotlib) and a text summary."""

from __future__ import annotations

import json
from collections import Counter
from pathlib import Path

import numpy as np

from common.sinks import log_text

from . import io as bop_io
from .extras import instance_keypoints, read_keypoint_spec, registered
from .io import pose_from_gt
from .parts import ClassPixels, read_legend, summary_line
from .paths import check_dataset
from .sensor_depth import DepthErrorTable, read_pair, summary_lines


def collect(root: Path, split: str) -> dict:
    """The per-instance figures of a split that :func:`dataset_stats` plots: instances per image, visib_fract,
    camera distance (mm), the angle between the berry's +Z axis and the direction to the camera (deg), from the
    per-instance extras the ripeness values and a count per variant, and with part_label/ the pixels per class. Raises UnsafePathError
    (:func:`bop.paths.check_dataset`) for a path that leaves the dataset, and BopFormatError for bad
    annotation files, a ripeness that is not a finite number or a variant that is neither text nor an integer.
    """
    check_dataset(Path(root), split)  # nothing outside the dataset is read (bop/paths.py)
    per_image, visib, dist, view, ripeness = [], [], [], [], []
    variants: Counter[str] = Counter()
    sensor = DepthErrorTable.empty()
    spec = read_keypoint_spec(Path(root))
    kp_vis = np.zeros((len(spec.names) if spec else 0, 3), np.int64)  # per keypoint: visibility 0, 1, 2
    legend = read_legend(Path(root), split)  # part_label/ class maps (bop/parts.py), where the split has them
    parts = ClassPixels(legend) if legend is not None else None
    for sd in bop_io.scene_dirs(root, split):
        sc = bop_io.read_scene(sd)
        gt_all, inf_all, ex_all = sc["gt"], sc["info"], sc["extra"]
        extra_file = registered().instance_path(sd)
        for k, gts in gt_all.items():
            pair = read_pair(sd, k, sc["camera"][k])
            if pair is not None:  # depth_sensor/: fill rate and error against the exact depth/
                sensor.add(pair)
            if parts is not None:
                parts.add(sd, k)
            per_image.append(len(gts))
            for gi, gt in enumerate(gts):
                R, t = pose_from_gt(gt)
                dist.append(float(np.linalg.norm(t)))
                # angle between the object's +Z (the berry's long axis) and the direction to the camera
                to_cam = -t / max(np.linalg.norm(t), 1e-9)
                view.append(float(np.degrees(np.arccos(np.clip(R[:, 2] @ to_cam, -1, 1)))))
                if inf_all and inf_all[k][gi].get("visib_fract") is not None:  # checked finite by read_scene
                    visib.append(float(inf_all[k][gi]["visib_fract"]))
                if ex_all:
                    e = ex_all[k][gi]
                    if spec is not None and "keypoints" in e:
                        kp = instance_keypoints(e, spec, f"{extra_file} [{k}][{gi}]")
                        kp_vis[np.arange(len(kp)), kp[:, 2].astype(int)] += 1
                    if "ripeness" in e:
                        r = e["ripeness"]
                        if not (isinstance(r, (int, float)) and not isinstance(r, bool) and np.isfinite(r)):
                            raise bop_io.BopFormatError(
                                f"{extra_file} [{k}][{gi}].ripeness: must be a finite number, got {r!r}"
                            )
                        ripeness.append(float(r))
                    if "variant" in e:
                        v = e["variant"]
                        if not (isinstance(v, str) or (isinstance(v, int) and not isinstance(v, bool))):
                            raise bop_io.BopFormatError(
                                f"{extra_file} [{k}][{gi}].variant: must be a name "
                                f"(string) or a number, got {type(v).__name__}"
                            )
                        variants[str(v)] += 1  # "1" and 1 are one variant: names are compared as text
    out = {
        "per_image": per_image,
        "visib_fract": visib,
        "distance_mm": dist,
        "view_angle_deg": view,
        "ripeness": ripeness,
        "variants": dict(variants),
        "keypoint_visibility": {n: kp_vis[j].tolist() for j, n in enumerate(spec.names)} if spec else {},
    }
    if sensor.pixels:
        out["sensor_depth"] = sensor.rows()
    if parts is not None:
        out["part_pixels"] = parts.rows()
    return out


def dataset_stats(root: Path, out: Path, split: str = "train_pbr") -> str:
    """Histograms and a text summary of a split: writes stats.png, stats.json (:func:`collect`'s figures) and,
    last, summary.txt into ``out`` (made if missing), and returns the summary's text. Raises BopFormatError
    when the split has no annotated image, and what :func:`collect` raises."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    root, out = Path(root), Path(out)
    out.mkdir(parents=True, exist_ok=True)
    s = collect(root, split)
    if not s["per_image"]:
        raise bop_io.BopFormatError(
            f"{root / split}: no annotated images (scene_gt.json entries) to summarise"
        )
    panels = [
        ("per_image", "instances per image", None),
        ("visib_fract", "visible fraction", (0, 1)),
        ("distance_mm", "camera distance (mm)", None),
        ("view_angle_deg", "angle camera vs. berry axis (deg)", (0, 180)),
    ]
    if s["ripeness"]:
        panels.append(("ripeness", "ripeness (0 unripe, 1 ripe)", (0, 1)))
    fig, axes = plt.subplots(1, len(panels), figsize=(4 * len(panels), 3.2))
    for ax, (key, title, rng) in zip(np.atleast_1d(axes), panels, strict=True):
        vals = s[key]
        if key == "per_image" and vals:
            bins = np.arange(min(vals), max(vals) + 2) - 0.5
        else:
            bins = 20
        ax.hist(
            vals, bins=bins, range=rng if key != "per_image" else None, color="#c0392b", edgecolor="white"
        )
        ax.set_title(title)
        ax.set_ylabel("count")
    fig.tight_layout()
    import io

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    bop_io.atomic_write_bytes(out / "stats.png", buf.getvalue())
    plt.close(fig)

    def desc(v):
        return (
            f"mean {np.mean(v):.3g}, median {np.median(v):.3g}, min {np.min(v):.3g}, max {np.max(v):.3g}"
            if v
            else "n/a"
        )

    lines = [
        f"dataset {root} split {split}",
        f"images: {len(s['per_image'])}, instances: {sum(s['per_image'])}",
        f"instances per image: {desc(s['per_image'])}",
        f"visib_fract: {desc(s['visib_fract'])}"
        + (f"; occluded (<0.9): {np.mean(np.array(s['visib_fract']) < 0.9):.1%}" if s["visib_fract"] else ""),
        f"distance mm: {desc(s['distance_mm'])}",
        f"view angle deg: {desc(s['view_angle_deg'])}",
    ]
    if s["ripeness"]:
        r = np.array(s["ripeness"])
        lines.append(
            f"ripeness: unripe {np.mean(r < 0.33):.1%}, turning {np.mean((r >= 0.33) & (r < 0.75)):.1%}, "
            f"ripe {np.mean(r >= 0.75):.1%}"
        )
    if any(sum(c) for c in s["keypoint_visibility"].values()):
        lines.append(
            "keypoints (not in image / hidden / seen): "
            + ", ".join(f"{log_text(n)} {c[0]}/{c[1]}/{c[2]}" for n, c in s["keypoint_visibility"].items())
        )
    if s["variants"]:
        lines.append("variants: " + ", ".join(f"{log_text(k)} {v}" for k, v in sorted(s["variants"].items())))
    if s.get("sensor_depth"):
        lines += summary_lines(s["sensor_depth"])
    if s.get("part_pixels"):
        lines.append(summary_line(s["part_pixels"]))
    text = "\n".join(lines)
    bop_io.atomic_write_bytes(out / "stats.json", (json.dumps(s) + "\n").encode())
    # last: its presence means complete (a non-UTF-8 folder name is written escaped)
    bop_io.atomic_write_bytes(out / "summary.txt", (text + "\n").encode("utf-8", "backslashreplace"))
    return text
