"""Which sub-pixel sampling convention a dataset's masks follow (bpy-free).

bop_toolkit (and this project's output) samples pixel (x, y) of a mask at (x + 0.5, y + 0.5) of the image
plane, the principal point measured from the image's corner (see ``bop/raster.py``). Other tools write masks
sampled elsewhere inside the pixel: BlenderProc's BOP writer renders masks (and the scene_gt_info counts) with
pyrender into a 4x multisampled buffer, which samples pixel (x, y) at (x + 0.375, y + 0.875), and its depth
images come from Blender's camera with the lens shift taken about ((W - 1) / 2, (H - 1) / 2), i.e. sampled at
(x, y). Such masks are a fraction of a pixel off bop_toolkit's: their IoU with the model rendered at its pose
is 0.97-0.99, counts of partly hidden instances differ by a few per cent and the depth by up to 3 mm on steep
surfaces, so a validator that assumed bop_toolkit's convention would fail good data. A named convention is a
tool's pair of offsets: its masks' (which ``estimate`` recognises) and its depth images'.

``estimate`` renders a bounded, deterministic sample of the dataset's instances (``SAMPLE_INSTANCES``) at
bop_toolkit's offset and at each named one (``CONVENTIONS``), and counts the mask pixels that disagree with
``mask/``. A named convention is taken only when it clearly explains the masks better than bop_toolkit's:

- it needs at most half of bop_toolkit's mismatched pixels over the sample, and wins on at least 80 % of the
  sampled instances (consistently, not by a few outliers);
- it is the best offset among its neighbours 1/8 pixel away in x, y and both, so masks sampled at some
  other offset (this project's output shifted by half a pixel, say (x + 0.5, y + 1)) are not taken as the
  nearest named convention: only the named offsets themselves are recognised, never an arbitrary one;
- the masks match the model rendered at that offset with the validator's IoU threshold.

The same test recognises masks half a pixel off bop_toolkit's in any of the eight directions (integer pixel
centres, (x, y), among them), which is an error at any setting: this project's own output shifted by half a
pixel fails ``geometry.pixel_convention`` by name, whatever its IoU. When bop_toolkit's offset already fits
(at most ``PERFECT`` of the mask pixels differ) nothing else is rendered. Anything unrecognised is taken as
bop_toolkit's convention, and the usual checks judge the masks as before.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from common.pool_signals import check_interrupted

from .camera import camera_problem
from .io import BopFormatError, mask_path, pose_from_gt, read_image
from .raster import PIXEL_CENTRE, render_depth

BOP = "bop"
BOP_OFFSET = (PIXEL_CENTRE, PIXEL_CENTRE)
# the named conventions recognised besides bop_toolkit's: name -> (where pixel (x, y) of a mask is sampled,
# where the depth image's is, whose it is)
CONVENTIONS: dict[str, tuple[tuple[float, float], tuple[float, float], str]] = {
    "blenderproc-pyrender": (
        (0.375, 0.875),
        (0.0, 0.0),
        "BlenderProc's pyrender convention (masks from its 4x "
        "multisampled pyrender pass, depth from Blender's camera)",
    ),
}
SAMPLE_INSTANCES = 16  # instances rendered to decide (a few per scene, spread over at most 8 scenes)
MIN_INSTANCES = 3  # fewer usable instances: bop_toolkit's convention is assumed
MARGIN = 0.5  # a named convention needs at most this fraction of bop_toolkit's mismatched pixels ...
CONSISTENT = 0.8  # ... and to be better on at least this fraction of the sampled instances
STEP = 0.125  # the neighbours' distance (pixels) that a named offset must beat
PERFECT = 0.002  # bop_toolkit's offset misses at most this fraction of the masks' pixels: no other is tried
HALF_PIXEL = "half-pixel"  # the name of masks half a pixel off bop_toolkit's (a failure, by default too)


def offset_K(K: np.ndarray, offset: tuple[float, float]) -> np.ndarray:
    """The intrinsics with which ``bop/raster.py`` (bop_toolkit's convention) samples pixel (x, y) at
    (x + offset[0], y + offset[1]) of the image plane of ``K``."""
    K2 = np.array(K, dtype=np.float64)
    K2[0, 2] += PIXEL_CENTRE - offset[0]
    K2[1, 2] += PIXEL_CENTRE - offset[1]
    return K2


def describe(offset: tuple[float, float]) -> str:
    """ "(x+0.375, y+0.875)", "(x, y)": where pixel (x, y) is sampled."""
    return "(" + ", ".join(f"{c}+{o:g}" if o else c for c, o in zip("xy", offset, strict=True)) + ")"


@dataclass
class PixelConvention:
    """The outcome of ``estimate``: the convention the masks are compared under."""

    name: str = BOP
    offset: tuple[float, float] = BOP_OFFSET  # of the masks (and of scene_gt_info's counts and boxes)
    depth_offset: tuple[float, float] = BOP_OFFSET
    label: str = "bop_toolkit's convention"
    accepted: bool = True  # bop_toolkit's or a named tool's; False: half a pixel off (an error)
    instances: int = 0  # sampled instances it was judged on
    mismatch: dict[str, int] = field(default_factory=dict)  # mismatched mask pixels over them, per candidate

    @property
    def is_bop(self) -> bool:
        return self.name == BOP

    def message(self) -> str:
        key = self.name if self.accepted else f"{self.name} {describe(self.offset)}"
        fit = (
            f"on {self.instances} sampled instances the model rendered at that offset differs from mask/ in "
            f"{self.mismatch.get(key, 0)} pixels, at bop_toolkit's in {self.mismatch.get(BOP, 0)}"
        )
        if not self.accepted:
            what = f" ({self.label})" if self.label else ""
            return (
                f"masks sampled at {describe(self.offset)}{what}: half a pixel off bop_toolkit's convention, "
                f"which samples pixel (x, y) at {describe(BOP_OFFSET)} with the principal point measured from "
                f"the image's corner; {fit}. Re-make the masks in bop_toolkit's convention"
            )
        return (
            f"masks sampled at {describe(self.offset)}, depth at {describe(self.depth_offset)}: {self.label}, "
            f"not bop_toolkit's {describe(BOP_OFFSET)}; {fit}"
        )

    def to_dict(self) -> dict:
        return {
            "name": self.name,
            "mask_offset": list(self.offset),
            "depth_offset": list(self.depth_offset),
            "label": self.label,
            "accepted": self.accepted,
            "instances": self.instances,
            "mismatched_pixels": dict(self.mismatch),
        }


@dataclass
class _Instance:
    v: np.ndarray
    f: np.ndarray
    R: np.ndarray
    t: np.ndarray
    K: np.ndarray
    mask: np.ndarray

    def mismatch(self, offset, W, H) -> tuple[int, float]:
        """(mismatched pixels, IoU) of the model rendered with pixel (x, y) sampled at ``offset``."""
        r = render_depth(self.v, self.f, self.R, self.t, offset_K(self.K, offset), W, H) > 0
        x = int(np.count_nonzero(r ^ self.mask))
        u = int(np.count_nonzero(r | self.mask))
        return x, (1.0 - x / u) if u else 1.0


def _spread(items: list, k: int) -> list:
    """At most ``k`` of ``items``, evenly spread, in order (deterministic)."""
    if len(items) <= k:
        return list(items)
    return [items[i] for i in sorted({int(round(j)) for j in np.linspace(0, len(items) - 1, k)})]


def _sample(plans, models, W: int, H: int, min_px: int, limit: int) -> list[_Instance]:
    """Instances with a readable mask of the camera's size, a known model and a pose in front of the camera,
    covering at least ``min_px`` pixels: a few per scene over at most 8 scenes. Whatever is malformed is left
    out here (the checks report it)."""
    scenes = _spread(list(plans), 8)
    per_scene = max(2, -(-limit // max(len(scenes), 1)))
    out: list[_Instance] = []
    for sd, files, ids in scenes:
        gt_all, cam_all = files.get("scene_gt.json"), files.get("scene_camera.json")
        if not isinstance(gt_all, dict) or not isinstance(cam_all, dict):
            continue
        got = 0
        for im in _spread(list(ids), 4):
            gts, cam = gt_all.get(str(im)), cam_all.get(str(im))
            if not isinstance(gts, list) or not isinstance(cam, dict):
                continue
            if camera_problem(cam.get("cam_K"), (W, H)) is not None:  # the checks report it
                continue
            K = np.asarray(cam["cam_K"], dtype=np.float64).reshape(3, 3)
            for gi, gt in enumerate(gts):
                if got >= per_scene or len(out) >= limit:
                    break
                check_interrupted()  # a Ctrl-C swallowed by an import (trimesh's, at the first PLY) stops here
                inst = _instance(mask_path(sd, "mask", im, gi), gt, K, models, (W, H), min_px)
                if inst is not None:
                    out.append(inst)
                    got += 1
    return out


def _instance(p: Path, gt, K, models, size: tuple[int, int], min_px: int) -> _Instance | None:
    """The ground truth ``gt`` with its mask file ``p`` when both are usable (the mask of ``size`` (W, H),
    at least ``min_px`` pixels) and its model is known; None otherwise (the checks report why)."""
    W, H = size
    if not (isinstance(gt, dict) and isinstance(gt.get("obj_id"), int)):
        return None
    try:
        R, t = pose_from_gt(gt)
        if not (
            np.all(np.isfinite(R))
            and np.all(np.isfinite(t))
            and t[2] > 0
            and np.abs(R.T @ R - np.eye(3)).max() < 1e-4
        ):
            return None
        v, f = models.get(gt["obj_id"])
        if not p.is_file():
            return None
        m = read_image(p)
    except (BopFormatError, KeyError, TypeError, ValueError, OSError):
        return None
    if m.ndim != 2 or m.shape != (H, W):
        return None
    inst = _Instance(v, f, R, t, K, m > 127)
    if np.count_nonzero(inst.mask) < min_px:
        return None
    return inst


def _candidates() -> list[tuple[str, tuple, tuple, str, bool]]:
    """(name, mask offset, depth offset, label, accepted): the named conventions, then the eight offsets half a
    pixel off bop_toolkit's (recognised to be named as an error, never accepted)."""
    out = [(name, off, d_off, label, True) for name, (off, d_off, label) in CONVENTIONS.items()]
    for dx in (-0.5, 0.0, 0.5):
        for dy in (-0.5, 0.0, 0.5):
            if dx or dy:
                off = (BOP_OFFSET[0] + dx, BOP_OFFSET[1] + dy)
                out.append(
                    (HALF_PIXEL, off, BOP_OFFSET, "integer pixel centres" if off == (0.0, 0.0) else "", False)
                )
    return out


def estimate(
    plans, models, W: int | None, H: int | None, min_iou: float, min_px: int, limit: int = SAMPLE_INSTANCES
) -> PixelConvention:
    """The convention of the masks of ``plans`` ((scene folder, its parsed JSON files, image ids) each), judged
    on at most ``limit`` instances (``models.get(obj_id)`` gives (vertices, faces) in the dataset's units)."""
    if not W or not H:
        return PixelConvention()
    sample = _sample(plans, models, int(W), int(H), min_px, limit)
    if len(sample) < MIN_INSTANCES:
        return PixelConvention(instances=len(sample))
    bop = [s.mismatch(BOP_OFFSET, W, H)[0] for s in sample]
    mismatch = {BOP: int(sum(bop))}
    if mismatch[BOP] <= PERFECT * sum(int(np.count_nonzero(s.mask)) for s in sample):
        return PixelConvention(instances=len(sample), mismatch=mismatch)  # bop_toolkit's: nothing fits better
    fits = []
    for name, off, d_off, label, accepted in _candidates():
        check_interrupted()
        res = [s.mismatch(off, W, H) for s in sample]
        x = int(sum(r[0] for r in res))
        mismatch[name if accepted else f"{name} {describe(off)}"] = x
        wins = sum(r[0] < b for r, b in zip(res, bop, strict=True))
        if (
            x <= MARGIN * mismatch[BOP]
            and wins >= CONSISTENT * len(sample)
            and float(np.median([r[1] for r in res])) >= min_iou
        ):
            fits.append((x, name, off, d_off, label, accepted))
    for x, name, off, d_off, label, accepted in sorted(fits, key=lambda c: c[0]):
        # only this offset itself: one between it and another (or beyond it) fits one of its neighbours better
        nbrs = [(off[0] + dx, off[1] + dy) for dx in (-STEP, 0, STEP) for dy in (-STEP, 0, STEP) if dx or dy]
        check_interrupted()
        if all(sum(s.mismatch(nb, W, H)[0] for s in sample) >= x for nb in nbrs):
            return PixelConvention(
                name=name,
                offset=off,
                depth_offset=d_off,
                label=label,
                accepted=accepted,
                instances=len(sample),
                mismatch=mismatch,
            )
    return PixelConvention(instances=len(sample), mismatch=mismatch)
