"""Stereo depth from a rendered infrared pair (``camera.depth_noise: stereo``): the imagers' shot and read
noise on the pair, OpenCV's semi-global matcher with the validity checks a device's matcher applies, disparity
to depth in the device's disparity steps, and the depth moved from the left imager into the colour camera's
frame (BOP's depth is the RGB camera's). No bpy; OpenCV comes with the ``sensors`` extra.

The checks, as the RealSense D4xx and the OAK-D expose them: left-right consistency (a match must be found
back from the right image within a pixel), uniqueness (the best cost clearly below the second best), a
texture threshold (no match where the left block has too little contrast), a speckle filter (small islands of
another disparity go), and the disparity search of the device: nothing beyond the disparity of its minimum
depth (nearer surfaces are invalid, 0). Holes, fattened edges and flying pixels come from the matcher:
occluded bands, untextured or dark surfaces where no projector adds dots, the left border the disparity
search cannot reach. SGBM's own sub-pixel estimate locks towards whole pixels; a zero-mean NCC sweep on the pair
refines it (refine_subpixel).
"""

from __future__ import annotations

import math

import numpy as np

from common import fixedmath as fm
from common.errors import UserError

from .sensors import SensorPreset

BLOCK = 5  # SGBM matching window (pixels)
UNIQUENESS = 15  # percent the best cost must beat the second best by (a D4xx "second peak threshold")
LR_MAX_DIFF = 1  # pixels a left-right round trip may miss by
SPECKLE_WINDOW = 60  # islands of fewer pixels than this with another disparity are dropped
SPECKLE_RANGE = 2  # pixels of disparity within which neighbours count as one island
TEXTURE_MIN = 1.5  # 8-bit grey levels: std of the left block below which no match is reported
# sub-pixel refinement: SGBM's own estimate (a parabola through its aggregated cost) locks towards whole pixels;
# a zero-mean NCC over a REFINE_WIN window, swept over +-REFINE_RANGE_PX in REFINE_STEP_PX steps of the right
# image shifted by cubic interpolation (each pixel by the window's mean SGBM disparity there, so a slanted surface
# stays matched), has no such locking. Windows holding a hole or an SGBM disparity more than REFINE_SPREAD_PX
# off their mean (a depth edge) keep SGBM's estimate.
REFINE_WIN = 21
REFINE_RANGE_PX = 1.0
REFINE_STEP_PX = 0.125
REFINE_SPREAD_PX = 1.0
# and where the NCC peak is under REFINE_MIN_NCC or flatter than REFINE_MIN_CURV (per px^2): smooth,
# low-frequency texture under the imagers' noise, where SGBM's smoothness over the image estimates better
REFINE_MIN_NCC = 0.8
REFINE_MIN_CURV = 0.1
# OpenCV's SGBM matches a surface beyond the search range to some wrong disparity inside it, where a device's
# matcher finds no match there (its cost has no minimum): the search runs this much further and everything
# beyond the minimum depth's disparity is reported invalid
SEARCH_MARGIN = 1.5
# the IR imagers (OV9282/OV2740-class, ~3 um pixels): electrons at the auto-exposure's top and read noise
FULL_WELL_E = 6000.0
READ_NOISE_E = 4.0


def to_8bit(luma: np.ndarray) -> np.ndarray:
    """Linear IR luminance -> the uint8 image an imager with auto-exposure gives (99.5th percentile at 255,
    gamma 1/2.2)."""
    top = float(np.percentile(luma, 99.5)) or 1.0
    return np.round(255.0 * fm.power(np.clip(luma / top, 0.0, 1.0), 1 / 2.2)).astype(np.uint8)


def with_sensor_noise(luma: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """``luma`` with an imager's shot noise (Gaussian of variance = electrons) and read noise, in the units of
    ``luma``: its 99.5th percentile (the auto-exposure's top) fills FULL_WELL_E electrons."""
    top = float(np.percentile(luma, 99.5)) or 1.0
    e = np.clip(luma, 0.0, None) * (FULL_WELL_E / top)
    noisy = e + np.sqrt(e) * rng.standard_normal(e.shape) + READ_NOISE_E * rng.standard_normal(e.shape)
    return np.clip(noisy, 0.0, None) * (top / FULL_WELL_E)


def _cv2():
    try:
        import cv2
    except ImportError:
        raise UserError(
            "camera.depth_noise: stereo needs OpenCV: pip install 'strawberry-synth[sensors]' "
            "(opencv-python-headless)"
        ) from None
    return cv2


def max_disparity_px(fx: float, dev: SensorPreset) -> float:
    """The disparity (pixels at focal length ``fx``) of the preset's minimum depth: the end of its search."""
    return fx * dev.baseline_m / dev.min_z_m


def in_stereo_view(exact_mm: np.ndarray, fx: float, dev: SensorPreset) -> np.ndarray:
    """Where a colour-camera pixel of exact depth ``exact_mm`` (0: nothing) falls, in the left imager, right of
    the band the disparity search cannot reach (its first max_disparity_px columns) and inside the image
    (bool): the pixels the device can report depth for at all."""
    h, w = exact_mm.shape
    u_left = np.arange(w)[None, :] - fx * dev.imager_offsets_m()[0] * 1000.0 / np.maximum(exact_mm, 1e-6)
    return (exact_mm > 0) & (u_left >= math.ceil(max_disparity_px(fx, dev))) & (u_left <= w - 1)


def textured(left8: np.ndarray) -> np.ndarray:
    """Where the left image's BLOCK x BLOCK block has a grey-level std of at least TEXTURE_MIN (bool)."""
    cv2 = _cv2()
    a = left8.astype(np.float32)
    mean = cv2.boxFilter(a, -1, (BLOCK, BLOCK))
    var = cv2.boxFilter(a * a, -1, (BLOCK, BLOCK)) - mean * mean
    return var >= TEXTURE_MIN**2


def _box(a: np.ndarray) -> np.ndarray:
    """Mean of ``a`` over each REFINE_WIN x REFINE_WIN window (float32, edges reflected)."""
    cv2 = _cv2()
    return cv2.boxFilter(a, -1, (REFINE_WIN, REFINE_WIN), borderType=cv2.BORDER_REFLECT)


def _zncc_sweep(left: np.ndarray, right: np.ndarray, base: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    """Zero-mean NCC (offsets x H x W, float32) of each left window with the right image at disparity
    ``base`` + each offset (the right image resampled by cubic interpolation)."""
    cv2 = _cv2()
    h, w = left.shape
    xs, ys = np.meshgrid(np.arange(w, dtype=np.float32), np.arange(h, dtype=np.float32))
    mu_l = _box(left)
    var_l = np.maximum(_box(left * left) - mu_l * mu_l, 1e-6)
    scores = np.empty((len(offsets), h, w), np.float32)
    for i, o in enumerate(offsets):
        rs = cv2.remap(right, xs - base - o, ys, cv2.INTER_CUBIC, borderMode=cv2.BORDER_REPLICATE)
        mu_r = _box(rs)
        var_r = np.maximum(_box(rs * rs) - mu_r * mu_r, 1e-6)
        scores[i] = (_box(left * rs) - mu_l * mu_r) / np.sqrt(var_l * var_r)
    return scores


def refine_subpixel(left8: np.ndarray, right8: np.ndarray, d: np.ndarray) -> np.ndarray:
    """SGBM disparity ``d`` (pixels, 0: none) refined to sub-pixel precision without pixel locking: the peak
    of a zero-mean NCC sweep about the window's mean SGBM disparity, a parabola through the peak's
    neighbours. Returns the refined disparity (float64, 0 where ``d`` is 0); windows at a depth edge or a hole
    (see REFINE_SPREAD_PX) or a weak or flat NCC peak keep ``d``."""
    cv2 = _cv2()
    valid = (d > 0).astype(np.float32)
    d32 = d.astype(np.float32)
    n_valid = _box(valid)
    base = _box(d32 * valid) / np.maximum(n_valid, 1e-6)
    kernel = np.ones((REFINE_WIN, REFINE_WIN), np.uint8)
    spread = cv2.dilate(np.where(d > 0, np.abs(d32 - base), np.float32(0)), kernel)  # off the window's mean
    smooth = (n_valid > 1 - 1e-4) & (spread <= REFINE_SPREAD_PX)
    offsets = np.arange(-REFINE_RANGE_PX, REFINE_RANGE_PX + 1e-9, REFINE_STEP_PX, dtype=np.float32)
    scores = _zncc_sweep(left8.astype(np.float32), right8.astype(np.float32), base, offsets)
    k = np.clip(scores.argmax(0), 1, len(offsets) - 2)
    a, b, c = (np.take_along_axis(scores, (k + j)[None], 0)[0] for j in (-1, 0, 1))
    curv = a - 2 * b + c  # < 0 at a maximum
    frac = np.where(curv < 0, 0.5 * (a - c) / np.where(curv < 0, curv, -1.0), 0.0)
    refined = base + offsets[k] + REFINE_STEP_PX * frac
    sharp = (b >= REFINE_MIN_NCC) & (-curv >= REFINE_MIN_CURV * REFINE_STEP_PX**2)
    return np.where(smooth & sharp & (d > 0), refined, d).astype(np.float64)


def disparity(left: np.ndarray, right: np.ndarray, fx: float, dev: SensorPreset) -> np.ndarray:
    """SGBM disparity (pixels at focal length ``fx``, float64; 0 where the checks found no valid match) of the
    left image against the right, in the preset's disparity steps, none beyond its minimum depth's."""
    cv2 = _cv2()
    max_d = max_disparity_px(fx, dev)
    n = 16 * math.ceil((SEARCH_MARGIN * max_d + 2) / 16)
    m = cv2.StereoSGBM_create(
        minDisparity=0,
        numDisparities=n,
        blockSize=BLOCK,
        P1=8 * BLOCK * BLOCK,
        P2=32 * BLOCK * BLOCK,
        disp12MaxDiff=LR_MAX_DIFF,
        uniquenessRatio=UNIQUENESS,
        speckleWindowSize=SPECKLE_WINDOW,
        speckleRange=SPECKLE_RANGE,
        mode=cv2.STEREO_SGBM_MODE_SGBM,
    )
    l8, r8 = to_8bit(left), to_8bit(right)
    pad = n - math.ceil(max_d)  # OpenCV leaves the first n columns unmatched, a device only the first max_d
    d = m.compute(*(cv2.copyMakeBorder(x, 0, 0, pad, 0, cv2.BORDER_CONSTANT, 0) for x in (l8, r8)))
    d = refine_subpixel(l8, r8, d[:, pad:].astype(np.float64) / 16.0)
    step = dev.disparity_step_px * fx / dev.depth_focal_px()  # the device's step in these pixels
    d = np.round(d / step) * step
    ok = (d > 0) & (d <= max_d) & textured(l8)
    return np.where(ok, d, 0.0)


def to_colour_frame(depth_mm: np.ndarray, fx: float, x_left_m: float) -> np.ndarray:
    """Depth seen by the left imager (at x = ``x_left_m`` in the colour camera's frame, same K) re-projected
    into the colour camera: each pixel moves by fx * x / z columns, the nearest surface wins, pixels nothing
    lands on are 0 (as the devices' depth-to-colour alignment)."""
    if abs(x_left_m) < 1e-9:
        return depth_mm.copy()
    h, w = depth_mm.shape
    v, u = np.nonzero(depth_mm > 0)
    z = depth_mm[v, u]
    uc = np.round(u + fx * x_left_m * 1000.0 / z).astype(np.int64)
    keep = (uc >= 0) & (uc < w)
    v, uc, z = v[keep], uc[keep], z[keep]
    order = np.argsort(-z)  # far first: the nearest is written last
    out = np.zeros_like(depth_mm)
    out[v[order], uc[order]] = z[order]
    return out


def stereo_depth(
    left: np.ndarray, right: np.ndarray, K: np.ndarray, dev: SensorPreset, rng: np.random.Generator
) -> np.ndarray:
    """The device's depth (mm, float64, colour camera frame, 0 where none) from the IR pair's linear
    luminance, both rendered with the colour camera's K at the imagers' offsets; ``rng`` draws the imagers'
    noise."""
    fx = float(K[0, 0])
    d = disparity(with_sensor_noise(left, rng), with_sensor_noise(right, rng), fx, dev)
    z = np.where(d > 0, fx * dev.baseline_m * 1000.0 / np.maximum(d, 1e-6), 0.0)
    z = to_colour_frame(z, fx, dev.imager_offsets_m()[0])
    in_range = (z >= dev.min_z_m * 1000.0) & (z <= dev.max_z_m * 1000.0)
    return np.where(in_range, z, 0.0)
