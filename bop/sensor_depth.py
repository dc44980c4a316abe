"""Sensor depth beside BOP's exact depth: ``{scene}/depth_sensor/{im:06d}.png``, BOP's depth encoding (uint16
x the image's ``depth_scale`` = mm, 0 where the device reports nothing). The exact ``depth/`` stays the
ground truth; this module compares the two (fill rate, error by distance) and draws them side by side.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import io as bop_io

SENSOR_DEPTH_DIR = "depth_sensor"
BIN_MM = 100.0  # distance bins of the error table
EDGE_JUMP = 0.02  # a step of more than this share of the depth between neighbours is a depth discontinuity
EDGE_MARGIN_PX = 4  # pixels within this many of a discontinuity are not "on a surface"


@dataclass
class DepthPair:
    """One image's exact and sensor depth in mm (0: none)."""

    exact: np.ndarray
    sensor: np.ndarray


def away_from_edges(exact: np.ndarray, margin_px: int = EDGE_MARGIN_PX) -> np.ndarray:
    """Where ``exact`` (mm, 0: nothing) has depth and no depth discontinuity (a step over EDGE_JUMP of the
    depth between 4-neighbours, or the edge of nothing) within ``margin_px`` pixels (bool): the surface
    pixels a datasheet's RMS is measured on (it is measured on planes)."""
    z = exact.astype(np.float64)
    edge = z <= 0
    for axis in (0, 1):
        a, b = np.moveaxis(z, axis, 0)[:-1], np.moveaxis(z, axis, 0)[1:]
        jump = (np.abs(a - b) > EDGE_JUMP * np.maximum(a, b)) | (a <= 0) | (b <= 0)
        e = np.moveaxis(edge, axis, 0)
        e[:-1] |= jump
        e[1:] |= jump
    k = 2 * margin_px + 1
    p = margin_px
    c = np.pad(edge, p).astype(np.int64).cumsum(0).cumsum(1)
    c = np.pad(c, ((1, 0), (1, 0)))
    near = c[k:, k:] - c[:-k, k:] - c[k:, :-k] + c[:-k, :-k]
    return near == 0


def depth_scale_of(sd: Path, key: str, cam: dict) -> float:
    """The ``depth_scale`` of image ``key``'s scene_camera.json entry (BOP's default 1.0 when absent).
    Raises BopFormatError naming the file and field when it is not a positive finite number."""
    v = cam.get("depth_scale", 1.0) if isinstance(cam, dict) else None
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not np.isfinite(v) or v <= 0:
        raise bop_io.BopFormatError(
            f"{Path(sd) / 'scene_camera.json'} [{json.dumps(key)}].depth_scale: must be a positive "
            f"finite number, got {v!r:.40}"
        )
    return float(v)


def read_pair(sd: Path, key: str, cam: dict) -> DepthPair | None:
    """The exact and sensor depth of image ``key`` (its scene_camera.json entry ``cam``) of scene folder
    ``sd``; None when it has no sensor depth. Raises BopFormatError when a file is missing, undecodable,
    not single-channel or of another size, or the depth_scale is not a positive number."""
    im = int(key)
    sp = Path(sd) / SENSOR_DEPTH_DIR / f"{im:06d}.png"
    if not sp.is_file():
        return None
    depth_scale = depth_scale_of(sd, key, cam)
    ep = Path(sd) / "depth" / f"{im:06d}.png"
    exact = bop_io.read_image(ep)
    sensor = bop_io.read_image(sp, size=(exact.shape[1], exact.shape[0]), what=f"{ep.name} of depth/")
    for p, a in ((ep, exact), (sp, sensor)):
        if a.ndim != 2:
            raise bop_io.BopFormatError(f"{p}: depth must be a single-channel image, got shape {a.shape}")
    return DepthPair(exact.astype(np.float64) * depth_scale, sensor.astype(np.float64) * depth_scale)


@dataclass
class DepthErrorTable:
    """Per distance bin of the exact depth: pixels with exact depth, those the sensor filled, and the sums of
    squared and of signed errors and of the exact depth (mm) over the filled ones."""

    pixels: dict[int, int]
    filled: dict[int, int]
    sq_err: dict[int, float]
    err: dict[int, float]
    z_sum: dict[int, float]

    @classmethod
    def empty(cls) -> DepthErrorTable:
        """A table with no pixels counted."""
        return cls({}, {}, {}, {}, {})

    def add(self, pair: DepthPair) -> None:
        """Count one image's pixels into the bins."""
        hit = pair.exact > 0
        b = (pair.exact[hit] // BIN_MM).astype(np.int64)
        filled = pair.sensor[hit] > 0
        diff = (pair.sensor[hit] - pair.exact[hit])[filled]
        zf = pair.exact[hit][filled]
        for k in np.unique(b):
            sel = b == k
            fk = filled[sel]
            sel_f = b[filled] == k
            dk = diff[sel_f]
            i = int(k)
            self.pixels[i] = self.pixels.get(i, 0) + int(sel.sum())
            self.filled[i] = self.filled.get(i, 0) + int(fk.sum())
            self.sq_err[i] = self.sq_err.get(i, 0.0) + float((dk**2).sum())
            self.err[i] = self.err.get(i, 0.0) + float(dk.sum())
            self.z_sum[i] = self.z_sum.get(i, 0.0) + float(zf[sel_f].sum())

    def rows(self) -> list[dict]:
        """One dict per bin (near to far): range_mm, pixels, fill (share filled), and over the filled pixels
        rms_mm, bias_mm and mean_z_mm (None where none is filled)."""
        out = []
        for k in sorted(self.pixels):
            n, f = self.pixels[k], self.filled[k]
            out.append(
                {
                    "range_mm": [k * BIN_MM, (k + 1) * BIN_MM],
                    "pixels": n,
                    "fill": f / n,
                    "rms_mm": float(np.sqrt(self.sq_err[k] / f)) if f else None,
                    "bias_mm": self.err[k] / f if f else None,
                    "mean_z_mm": self.z_sum[k] / f if f else None,
                }
            )
        return out


def summary_lines(rows: list[dict]) -> list[str]:
    """The table as text: the overall fill rate, then one line per distance bin."""
    n = sum(r["pixels"] for r in rows)
    f = sum(r["fill"] * r["pixels"] for r in rows)
    lines = [
        f"sensor depth: fill rate {f / n:.1%} of {n} pixels with exact depth; error vs exact by distance:"
    ]
    for r in rows:
        lo, hi = r["range_mm"]
        rms = "n/a" if r["rms_mm"] is None else f"{r['rms_mm']:.2f} mm (bias {r['bias_mm']:+.2f})"
        lines.append(f"  {lo:.0f}-{hi:.0f} mm: fill {r['fill']:.1%}, RMS {rms}, {r['pixels']} px")
    return lines


def depth_grey(depth: np.ndarray, lo: float, hi: float) -> np.ndarray:
    """Depth (mm) as uint8 grey on an inverse-depth scale between ``lo`` and ``hi`` (near bright, so a near
    berry and a far wall both keep contrast); 0 (no depth) black."""
    inv = 1.0 / np.maximum(depth, 1e-6)
    t = np.clip((inv - 1.0 / hi) / max(1.0 / lo - 1.0 / hi, 1e-12), 0, 1)
    return np.where(depth > 0, 38 + 217 * t, 0).astype(np.uint8)


def side_by_side(pair: DepthPair, diff_range_mm: float | None = None):
    """A PIL image: exact depth | sensor depth (holes black) | sensor minus exact (blue nearer, red farther,
    saturated at ``diff_range_mm``, default 4x the median absolute error; black where either is missing)."""
    from PIL import Image

    valid = pair.exact > 0
    lo, hi = np.percentile(pair.exact[valid], [1, 99]) if valid.any() else (0.0, 1.0)
    both = valid & (pair.sensor > 0)
    d = pair.sensor - pair.exact
    r = diff_range_mm or (4.0 * float(np.median(np.abs(d[both]))) if both.any() else 1.0) or 1.0
    t = np.clip(d / r, -1, 1)
    diff = np.zeros((*d.shape, 3), np.uint8)
    diff[..., 0] = np.where(both, 255 * np.clip(t, 0, 1) + 128 * (1 - np.abs(t)), 0)
    diff[..., 2] = np.where(both, 255 * np.clip(-t, 0, 1) + 128 * (1 - np.abs(t)), 0)
    diff[..., 1] = np.where(both, 128 * (1 - np.abs(t)), 0)
    grey = [np.repeat(depth_grey(x, lo, hi)[..., None], 3, 2) for x in (pair.exact, pair.sensor)]
    return Image.fromarray(np.concatenate([*grey, diff], axis=1))
