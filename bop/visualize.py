"""`strawberry-synth visualize`: overlays (mask contours, projected axes and 3D boxes, ids) and a contact sheet."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

from common.cli import say

from . import io as bop_io
from .camera import check_K
from .extras import instance_keypoints, read_keypoint_spec, registered
from .io import find_image, mask_path, pose_from_gt, read_image, read_json
from .parts import class_overlay_tile, read_legend
from .paths import check_dataset
from .rgb import read_rgb
from .sensor_depth import read_pair, side_by_side

PALETTE = [
    (255, 80, 80),
    (80, 200, 255),
    (255, 210, 60),
    (140, 255, 120),
    (230, 120, 255),
    (255, 150, 60),
    (90, 255, 220),
    (255, 120, 180),
]


def project(points, R, t, K):
    """Image-plane coordinates u = fx X / Z + cx (bop_toolkit's convention: pixel x spans [x, x + 1))."""
    c = points @ R.T + t
    uv = c[:, :2] / c[:, 2:3]
    return uv * [K[0, 0], K[1, 1]] + [K[0, 2], K[1, 2]]


def to_pixel_index(uv):
    """Image-plane coordinates -> the index coordinates PIL draws in (pixel centres at integers)."""
    return np.asarray(uv) - 0.5


def box_corners(e: dict) -> np.ndarray:
    """The 8 corners (8, 3) of a model's axis-aligned box from its models_info.json entry (``min_x``, ...,
    ``size_x``, ...), mm: corner 4 i + 2 j + k is min + size * (i, j, k)."""
    lo = np.array([e["min_x"], e["min_y"], e["min_z"]])
    sz = np.array([e["size_x"], e["size_y"], e["size_z"]])
    return np.array([lo + sz * [i, j, k] for i in (0, 1) for j in (0, 1) for k in (0, 1)])


BOX_EDGES = [(0, 1), (0, 2), (1, 3), (2, 3), (4, 5), (4, 6), (5, 7), (6, 7), (0, 4), (1, 5), (2, 6), (3, 7)]


DRAW_LIMIT = 1e5  # pixels beyond the image a drawn point may lie (Pillow draws in 32-bit integers)


def _drawable(pts, shape, left_out: list[int]) -> bool:
    """Whether every point of ``pts`` (index coordinates) is finite and within DRAW_LIMIT pixels of an image of
    ``shape``; one that is not is counted in ``left_out``."""
    a = np.asarray(pts, np.float64)
    lim = DRAW_LIMIT + max(shape[:2])
    ok = bool(np.isfinite(a).all() and np.abs(a).max() <= lim)
    if not ok:
        left_out.append(1)
    return ok


def _draw_pose(d, it: dict, e: dict, K: np.ndarray, colour, shape, left_out: list[int]) -> None:
    """The model's 3D box, its axes (x red, y green, z blue) and the label of one ground truth."""
    c = to_pixel_index(project(box_corners(e), it["R"], it["t"], K))
    for a, b in BOX_EDGES:
        if _drawable([c[a], c[b]], shape, left_out):
            d.line([tuple(c[a]), tuple(c[b])], fill=colour, width=1)
    L = 0.35 * float(e["diameter"])
    ax = to_pixel_index(
        project(np.array([[0, 0, 0], [L, 0, 0], [0, L, 0], [0, 0, L]], float), it["R"], it["t"], K)
    )
    for k, ac in enumerate(((255, 0, 0), (0, 255, 0), (0, 90, 255))):
        if _drawable([ax[0], ax[k + 1]], shape, left_out):
            d.line([tuple(ax[0]), tuple(ax[k + 1])], fill=ac, width=2)
    if _drawable([ax[0]], shape, left_out):
        d.text((float(ax[0][0]) + 3, float(ax[0][1]) + 3), it["label"], fill=(255, 255, 255))


def _draw_cut(d, cut, K: np.ndarray, shape, left_out: list[int]) -> None:
    """Field scenes: the cutting point on the stalk (filled when visible) and the stalk's direction there."""
    p, dvec = np.asarray(cut[0], float), np.asarray(cut[1], float)
    tail = p - 15.0 * dvec  # 15 mm up the stalk, away from the berry: the direction the cut is made across
    head = p + 10.0 * dvec
    if tail[2] <= 0 or head[2] <= 0:
        return
    uv = to_pixel_index(project(np.array([tail, p, head]), np.eye(3), np.zeros(3), K))
    if not _drawable(uv, shape, left_out):
        return
    d.line([tuple(uv[0]), tuple(uv[2])], fill=(255, 255, 0), width=2)
    r = 3.0
    x, y = float(uv[1][0]), float(uv[1][1])
    d.ellipse(
        [x - r, y - r, x + r, y + r], outline=(0, 0, 0), fill=(255, 255, 0) if cut[2] else None, width=1
    )
    if not cut[2]:
        d.ellipse([x - r, y - r, x + r, y + r], outline=(255, 255, 0), width=1)


def overlay(rgb: np.ndarray, items: list[dict], K: np.ndarray, models_info: dict, left_out=None):
    """items: dicts with R, t, obj_id, mask (bool) and label. Returns a PIL image. A line or label that would
    lie beyond DRAW_LIMIT pixels of the image is not drawn; each one is counted in ``left_out`` (a list)."""
    from PIL import Image, ImageDraw
    from scipy.ndimage import binary_erosion

    left_out = [] if left_out is None else left_out
    img = (
        rgb[..., :3].astype(np.float32)
        if rgb.ndim == 3
        else np.repeat(rgb[..., None], 3, 2).astype(np.float32)
    )
    for i, it in enumerate(items):
        col = np.array(PALETTE[i % len(PALETTE)], np.float32)
        m = it["mask"]
        img[m] = 0.65 * img[m] + 0.35 * col
        edge = m & ~binary_erosion(m, iterations=1)
        img[edge] = col
    im = Image.fromarray(np.clip(img, 0, 255).astype(np.uint8))
    d = ImageDraw.Draw(im)
    with np.errstate(all="ignore"):  # a point on the camera plane projects to inf: left out, not drawn
        for i, it in enumerate(items):
            e = models_info.get(str(it["obj_id"]))
            if e is not None and it["t"][2] > 0:
                _draw_pose(d, it, e, K, PALETTE[i % len(PALETTE)], rgb.shape, left_out)
        for it in items:  # the dataset's keypoints (bop/extras.py), where it has them
            if it.get("keypoints") is not None:
                draw_keypoints(d, it["keypoints"], it["skeleton"])
        for it in items:  # field scenes: the cutting point on the stalk and the stalk's direction there
            cut = it.get("cut")
            if cut is not None and cut[0][2] > 0:
                _draw_cut(d, cut, K, rgb.shape, left_out)
    return im


KEYPOINT_COLOURS = [(255, 255, 255), (60, 255, 60), (255, 60, 255), (60, 220, 255), (255, 255, 0)]


def draw_keypoints(d, kps: np.ndarray, skeleton) -> None:
    """Keypoints (K, 3: u, v, COCO visibility) on a PIL ImageDraw: the skeleton between labelled ones, a filled
    dot where seen (2), a ring where hidden (1), nothing where not in the image (0)."""
    uv = to_pixel_index(kps[:, :2])
    for a, b in skeleton:  # 1-based, COCO
        if kps[a - 1, 2] > 0 and kps[b - 1, 2] > 0:
            d.line([tuple(uv[a - 1]), tuple(uv[b - 1])], fill=(255, 255, 255), width=1)
    for j, (x, y) in enumerate(uv):
        if kps[j, 2] == 0:
            continue
        col, r = KEYPOINT_COLOURS[j % len(KEYPOINT_COLOURS)], 2.5
        box = [float(x) - r, float(y) - r, float(x) + r, float(y) + r]
        d.ellipse(box, outline=(0, 0, 0), fill=col if kps[j, 2] == 2 else None, width=1)
        if kps[j, 2] == 1:
            d.ellipse(box, outline=col, width=1)


def _cuts(path: Path) -> dict:
    """The per-instance extras file ``path``'s cutting points: {im_id: [(cut point mm, unit direction, visible) or None per gt]}; a berry
    without both keys has no cutting point (table-top scenes), one with either must have both, finite."""
    if not path.is_file():
        return {}
    data = read_json(path)
    out = {}
    if not isinstance(data, dict):
        raise bop_io.BopFormatError(f"{path}: must be an object of per-image lists")
    for k, es in data.items():
        if not isinstance(es, list):
            raise bop_io.BopFormatError(f"{path} [{json.dumps(k)}]: must be a list of per-berry objects")
        row: list[tuple | None] = []
        for gi, e in enumerate(es):
            p, dvec = (e.get("cut_point_mm"), e.get("cut_direction")) if isinstance(e, dict) else (0, 0)
            if p is None and dvec is None:  # no cutting point (table-top berries have none)
                row.append(None)
                continue
            if not (bop_io._finite_list(p, 3) and bop_io._finite_list(dvec, 3)):
                raise bop_io.BopFormatError(
                    f"{path} [{json.dumps(k)}][{gi}]: cut_point_mm and cut_direction must be 3 finite numbers"
                )
            row.append((p, dvec, bool(e.get("cut_point_visible", False))))
        out[k] = row
    return out


def _png_bytes(im) -> bytes:
    """The PIL image ``im`` encoded as PNG, in memory (written later, atomically)."""
    import io

    buf = io.BytesIO()
    im.save(buf, format="PNG")
    return buf.getvalue()


def _models_info(root: Path) -> dict:
    """models_info.json with the numbers the boxes and axes are drawn from, or a BopFormatError naming them."""
    p = root / "models" / "models_info.json"
    info = read_json(p)
    if not isinstance(info, dict) or not all(isinstance(v, dict) for v in info.values()):
        raise bop_io.BopFormatError(f"{p}: must be an object of per-model objects")
    for k, e in info.items():
        if not all(
            bop_io._finite_list([e.get(f)], 1)
            for f in ("diameter", "min_x", "min_y", "min_z", "size_x", "size_y", "size_z")
        ):
            raise bop_io.BopFormatError(
                f"{p} [{json.dumps(k)}]: needs finite diameter, min_x/y/z and size_x/y/z"
            )
    return info


def _image_items(sd: Path, k: str, sc: dict, cuts: dict, shape, spec=None) -> list[dict]:
    """The ground truths of image ``k`` of scene ``sd`` as overlay items (pose, mask, label, cutting point and,
    with a keypoint ``spec`` (bop/extras.py), the keypoints)."""
    im = int(k)
    gt_all, inf_all, ex_all = sc["gt"], sc["info"], sc["extra"]
    items = []
    for gi, gt in enumerate(gt_all[k]):
        R, t = pose_from_gt(gt)
        mp = mask_path(sd, "mask_visib", im, gi)
        m = read_image(mp) > 0 if mp.is_file() else np.zeros(shape[:2], bool)
        if m.shape != shape[:2]:
            raise bop_io.BopFormatError(
                f"{mp}: mask is {m.shape[::-1]} (w, h) but its image is "
                f"{shape[1::-1]}; masks must be single-channel, the image's size"
            )
        vf = inf_all.get(k, [{}] * (gi + 1))[gi].get("visib_fract") if inf_all else None
        label = f"{gi}:{gt['obj_id']}" + (f" {vf:.2f}" if vf is not None else "")
        cut = cuts.get(k, [])
        e = ex_all[k][gi] if ex_all else {}
        kps = None
        if spec is not None and "keypoints" in e:
            kps = instance_keypoints(e, spec, f"{registered().instance_path(sd)} [{k}][{gi}]")
        items.append(
            {
                "R": R,
                "t": t,
                "obj_id": gt["obj_id"],
                "mask": m,
                "label": label,
                "cut": cut[gi] if gi < len(cut) else None,
                "keypoints": kps,
                "skeleton": spec.skeleton if spec is not None else (),
            }
        )
    return items


def _draw_image(sd: Path, k: str, sc: dict, cuts: dict, info: dict, spec=None):
    """The overlay of image ``k`` of scene ``sd`` (a PIL image); a bad image or camera is a UserError naming
    its file and key, and what falls outside the drawable range is left out with a warning."""
    im = int(k)
    p = find_image(sd, "rgb", im) or find_image(sd, "gray", im)
    if p is None:
        raise bop_io.BopFormatError(
            f"{sd / 'rgb'}/{im:06d}.(png|jpg): image of scene_gt.json [{k}] is missing"
        )
    rgb = read_rgb(p, max_pixels=bop_io.MAX_PIXELS)  # every colour mode, as predict reads it
    K = check_K(
        sc["camera"][k]["cam_K"], f"{sd / 'scene_camera.json'} [{k}].cam_K", (rgb.shape[1], rgb.shape[0])
    )
    left_out: list[int] = []
    ov = overlay(rgb, _image_items(sd, k, sc, cuts, rgb.shape, spec), K, info, left_out)
    if left_out:
        say(
            f"visualize: warning: {sd / 'scene_gt.json'} [{k}]: {len(left_out)} lines or labels project "
            f"beyond {DRAW_LIMIT:g} pixels of the image (a pose at or near the camera plane) and were left out",
            file=sys.stderr,
        )
    return ov


def visualize_dataset(
    root: Path, out: Path, split: str = "train_pbr", max_images: int = 16, sheet_cols: int = 4
) -> int:
    """Draw up to ``max_images`` overlays and a contact sheet of them into ``out``; the number drawn.

    Every image is read and drawn before anything is written, so a dataset refused (a BopFormatError or
    UserError naming the file and key) leaves ``out`` as it was."""
    from PIL import Image

    root, out = Path(root), Path(out)
    check_dataset(root, split)  # nothing outside the dataset is read (bop/paths.py)
    info = _models_info(root)
    tiles: list[tuple[str, Image.Image]] = []
    depth_tiles: list[tuple[str, Image.Image]] = []
    spec = read_keypoint_spec(root)
    legend = read_legend(root, split)  # part_label/ class maps (bop/parts.py), where the split has them
    for sd in bop_io.scene_dirs(root, split):
        sc = bop_io.read_scene(sd)
        cuts = _cuts(registered().instance_path(sd))
        for k in sorted(sc["gt"], key=int)[: max_images - len(tiles)]:
            tiles.append((f"{sd.name}_{int(k):06d}.png", _draw_image(sd, k, sc, cuts, info, spec)))
            pair = read_pair(sd, k, sc["camera"][k])
            if pair is not None:  # depth_sensor/: exact | sensor | difference, beside the overlay
                depth_tiles.append((f"{sd.name}_{int(k):06d}_depth.png", side_by_side(pair)))
            parts = class_overlay_tile(sd, k, legend) if legend is not None else None
            if parts is not None:  # part_label/: the class colours over the image, with the legend
                depth_tiles.append((f"{sd.name}_{int(k):06d}_parts.png", parts))
        if len(tiles) >= max_images:
            break
    if not tiles:
        raise bop_io.BopFormatError(f"{root / split}: no annotated images to draw; no contact sheet written")
    tw = 320
    th = int(round(tiles[0][1].size[1] * tw / tiles[0][1].size[0]))
    rows = (len(tiles) + sheet_cols - 1) // sheet_cols
    sheet = Image.new("RGB", (sheet_cols * tw, rows * th), (30, 30, 30))
    for i, (_, tile) in enumerate(tiles):
        sheet.paste(tile.resize((tw, th)), ((i % sheet_cols) * tw, (i // sheet_cols) * th))
    files = [(name, _png_bytes(tile)) for name, tile in tiles + depth_tiles]
    files.append(("contact_sheet.png", _png_bytes(sheet)))
    out.mkdir(parents=True, exist_ok=True)
    for name, data in files:  # atomically: a full disk never leaves a truncated PNG behind
        bop_io.atomic_write_bytes(out / name, data)
    return len(tiles)
