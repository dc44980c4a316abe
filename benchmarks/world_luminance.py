"""Exposure check for world lighting: mean luminance per image, grouped by the scene's world kind.

    python -m generator generate --config configs/paper.yaml --out /tmp/lum --scenes 50 --views 1 \\
        --resolution 320x240 --set "world.weights={room: 1, sky: 1, hdr: 1}" --set world.hdr_folder=HDRS
    python benchmarks/world_luminance.py /tmp/lum [more datasets ...]

Luminance is Rec. 709 luma of the 8-bit sRGB image, 0-255; "dark" and "clipped" are the share of pixels
below 10 and above 250.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import imageio.v3 as iio
import numpy as np


def main(paths):
    rows = []
    for ds in paths:
        for sd in sorted((Path(ds) / "train_pbr").glob("[0-9]" * 6)):
            kind = json.loads((sd / "scene_spec.json").read_text()).get("world", {"kind": "room"})["kind"]
            for f in sorted((sd / "rgb").iterdir()):
                rgb = iio.imread(f).astype(np.float64)
                y = rgb[..., :3] @ np.array([0.2126, 0.7152, 0.0722])
                rows.append((kind, y.mean(), (y < 10).mean(), (y > 250).mean()))
    print(f"{len(rows)} images")
    print(
        f"{'world':6s} {'n':>3s} {'mean':>6s} {'std':>6s} {'min':>6s} {'p5':>6s} {'p95':>6s} {'max':>6s} "
        f"{'dark%':>6s} {'clip%':>6s}"
    )
    for kind in ("room", "sky", "hdr", "all"):
        sel = [r for r in rows if kind in ("all", r[0])]
        if not sel:
            continue
        m = np.array([r[1] for r in sel])
        print(
            f"{kind:6s} {len(sel):3d} {m.mean():6.1f} {m.std():6.1f} {m.min():6.1f} {np.percentile(m, 5):6.1f} "
            f"{np.percentile(m, 95):6.1f} {m.max():6.1f} {100 * np.mean([r[2] for r in sel]):6.2f} "
            f"{100 * np.mean([r[3] for r in sel]):6.2f}"
        )


if __name__ == "__main__":
    main(sys.argv[1:])
