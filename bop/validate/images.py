"""Per-image checks: the images' files and, per ground truth, the geometry (the model rendered at its pose
against mask/, the BOP visibility test against mask_visib/, depth, gt_info counts and boxes)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .. import io as bop_io
from ..annotate import visible_mask
from ..camera import camera_problem
from ..io import BopFormatError, K_from_cam, find_image, mask_path, pose_from_gt, read_image
from ..pixel_convention import BOP_OFFSET, offset_K
from ..raster import Silhouette, depth_to_dist
from .checks import Report, ValidateOptions, _num_list
from .models import _Models

Geometry = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]  # vertices, faces, R, t


@dataclass(frozen=True)
class DatasetInputs:
    """What every image of a dataset is checked against: the options, models_info.json's entries, the model
    cache, camera.json (None when unusable) and the offsets the masks' and the depth's pixels are sampled at
    (bop/pixel_convention.py)."""

    opts: ValidateOptions
    info: dict
    models: _Models
    cam_global: dict | None
    sampling: tuple[tuple[float, float], tuple[float, float]] = (BOP_OFFSET, BOP_OFFSET)


@dataclass(frozen=True)
class ImageView:
    """One image under check: its scene folder and id, camera matrix, size, the scene depth (mm) and its
    distances along the rays (None without a depth image), and where the outcomes go."""

    sd: Path
    im: int
    K: np.ndarray
    W: int
    H: int
    depth_mm: np.ndarray | None
    dist_scene: np.ndarray | None
    rep: Report
    opts: ValidateOptions


@dataclass(frozen=True)
class InstanceUnderCheck:
    """One ground truth of an image: its index, silhouette and depth as the masks sample the pixels, its
    depth and the front-most annotated surface as the depth image samples them, its gt_info entry (None when
    unusable) and its geometry (vertices, faces, R, t)."""

    gi: int
    sil: Silhouette
    depth: np.ndarray
    depth_ref: np.ndarray
    front_ref: Any  # np.ndarray (None only when the image has no instance)
    info: dict | None
    geo: Geometry


def _iou(a: np.ndarray, b: np.ndarray) -> float:
    u = np.count_nonzero(a | b)
    return 1.0 if u == 0 else np.count_nonzero(a & b) / u


def _check_K(K, where, rep, size=None) -> bool:
    """The camera check every reader shares (bop/camera.py), reported as schema.cam_K."""
    problem = camera_problem(K, size)
    if problem is not None:
        rep["schema.cam_K"].fail(f"{where}.cam_K: {problem}")
        return False
    rep["schema.cam_K"].ok()
    return True


def _image_camera(sd: Path, key: str, cam_all: Any, rep: Report, cam_global: dict | None):
    """(K, depth_scale or None) of one image's scene_camera.json entry, checked; None when unusable."""
    where_cam = f"{sd / 'scene_camera.json'} [{key}]"
    cam = cam_all.get(key)
    if not isinstance(cam, dict):
        rep["schema.image_ids"].fail(f"{where_cam}: entry missing")
        return None
    size = _camera_size(cam_global)
    if not _check_K(cam.get("cam_K"), where_cam, rep, size if size and all(size) else None):
        return None
    ds: Any = cam.get("depth_scale")  # a JSON value: a number once _num_list passes
    if not _num_list([ds], 1) or ds <= 0:
        rep["schema.depth_scale"].fail(f"{where_cam}.depth_scale: missing or not positive ({ds!r})")
        ds = None
    else:
        rep["schema.depth_scale"].ok()
    return K_from_cam(cam), ds


def _camera_size(cam_global: dict | None) -> tuple[int, int] | None:
    """(width, height) of camera.json (0 where it has none), None without camera.json."""
    if cam_global is None:
        return None
    return int(cam_global.get("width", 0)), int(cam_global.get("height", 0))


def _rgb_size(sd: Path, im: int, rep: Report, opts: ValidateOptions, size: tuple[int, int]):
    """The image size (W, H): ``size`` (camera.json's; (0, 0): unknown) or, without it, the RGB image's.
    The RGB (or gray) image is read and checked; None when the image cannot be checked further."""
    W, H = size
    rgb_p = find_image(sd, "rgb", im) or find_image(sd, "gray", im)
    if rgb_p is None:
        rep["structure.files"].fail(f"{sd / 'rgb'}/{im:06d}.(png|jpg): missing")
        return W, H
    try:  # the header's size is checked against camera.json before the pixels are decoded
        rgb = read_image(rgb_p, size=(W, H) if W else None, max_pixels=opts.max_pixels)
    except BopFormatError as err:
        rep["image.rgb"].fail(str(err))
        if not (W and isinstance(err, bop_io.ImageSizeError)):
            return None
    else:
        rep["image.rgb"].ok()
        if not W:
            H, W = rgb.shape[:2]
    return W, H


def _depth_mm(
    sd: Path, im: int, rep: Report, opts: ValidateOptions, size: tuple[int, int], ds, cam_known: bool
):
    """The depth image in mm (None when it is missing, unusable or has no depth_scale ``ds``), checked
    against the image size ``size`` ((0, 0): unknown)."""
    W, H = size
    dp = find_image(sd, "depth", im)
    if dp is None:
        if (sd / "depth").is_dir():
            rep["structure.files"].fail(f"{sd / 'depth'}/{im:06d}.png: missing")
        return None
    try:
        d = read_image(
            dp,
            size=(W, H) if W else None,
            max_pixels=opts.max_pixels,
            what="camera.json" if cam_known else "the RGB image",
        )
    except BopFormatError as err:
        rep["image.depth"].fail(str(err))
        return None
    if d.size == 0:
        return None
    if d.ndim != 2 or d.dtype != np.uint16:
        rep["image.depth"].fail(f"{dp}: must be single-channel uint16, got {d.dtype} with shape {d.shape}")
    elif W and d.shape != (H, W):
        rep["image.depth"].fail(f"{dp}: size {d.shape[1]}x{d.shape[0]}, expected {W}x{H}")
    else:
        rep["image.depth"].ok()
        if ds is not None:
            return d.astype(np.float64) * ds
    return None


def _ground_truths(sd: Path, key: str, files: dict, rep: Report):
    """(scene_gt entries, scene_gt_info entries or None) of one image; None when scene_gt has no list."""
    gt_all, info_all = files["scene_gt.json"], files.get("scene_gt_info.json")
    gts = gt_all.get(key)
    if not isinstance(gts, list):
        rep["schema.scene_gt"].fail(f"{sd / 'scene_gt.json'} [{key}]: must be a list of ground truths")
        return None
    infos = info_all.get(key) if isinstance(info_all, dict) else None
    if info_all is not None and (not isinstance(infos, list) or len(infos) != len(gts)):
        rep["schema.scene_gt_info"].fail(
            f"{sd / 'scene_gt_info.json'} [{key}]: must list one entry per ground truth ({len(gts)})"
        )
        infos = None
    return gts, infos


def _pose(w: str, gt, info: dict, rep: Report):
    """(R, t) of one scene_gt entry (``w`` names it) when its schema, rotation and units pass, else None."""
    if not (
        isinstance(gt, dict)
        and isinstance(gt.get("obj_id"), int)
        and _num_list(gt.get("cam_R_m2c"), 9)
        and _num_list(gt.get("cam_t_m2c"), 3)
    ):
        rep["schema.scene_gt"].fail(f"{w}: needs obj_id (int), cam_R_m2c (9 numbers), cam_t_m2c (3 numbers)")
        return None
    if info and str(gt["obj_id"]) not in info:
        rep["schema.scene_gt"].fail(f"{w}.obj_id: {gt['obj_id']} is not in models_info.json")
        return None
    rep["schema.scene_gt"].ok()
    R, t = pose_from_gt(gt)
    ortho = np.abs(R.T @ R - np.eye(3)).max()
    det = np.linalg.det(R)
    if ortho > 1e-4 or abs(det - 1) > 1e-4:
        rep["schema.rotation"].fail(
            f"{w}.cam_R_m2c: not a rotation (|R^T R - I| = {ortho:.2e}, det = {det:.4f})"
        )
        return None
    rep["schema.rotation"].ok()
    diam = info.get(str(gt["obj_id"]), {}).get("diameter", 0) if info else 0.0
    diam = float(diam) if _num_list([diam], 1) else 0.0  # a bad diameter is models.info's to report
    if t[2] <= 0:
        rep["schema.translation_units"].fail(f"{w}.cam_t_m2c: z = {t[2]:.4f} is behind the camera")
        return None
    if t[2] < 10.0 or (diam > 0 and t[2] < 0.5 * diam and np.linalg.norm(t) < 10.0):
        rep["schema.translation_units"].fail(f"{w}.cam_t_m2c: {t.tolist()} looks like metres; BOP uses mm")
        return None
    rep["schema.translation_units"].ok()
    return R, t


def _gt_info_entry(where: str, e, rep: Report) -> dict | None:
    """The scene_gt_info entry ``e`` when it has every field BOP defines (``where`` names it), else None."""
    need_box = ("bbox_obj", "bbox_visib")
    need_int = ("px_count_all", "px_count_valid", "px_count_visib")
    if (
        not isinstance(e, dict)
        or any(
            not (isinstance(e.get(k), list) and len(e[k]) == 4 and all(isinstance(x, int) for x in e[k]))
            for k in need_box
        )
        or any(not isinstance(e.get(k), int) for k in need_int)
        or not isinstance(e.get("visib_fract"), (int, float))
    ):
        rep["schema.scene_gt_info"].fail(
            f"{where}: needs bbox_obj, bbox_visib (4 ints), px_count_all/valid/visib (int), visib_fract (number)"
        )
        return None
    rep["schema.scene_gt_info"].ok()
    return e


def _instances(
    view: ImageView, key: str, gts: list, infos: list | None, inputs: DatasetInputs
) -> list[tuple[int, dict | None, Geometry]]:
    """(gt index, gt_info entry or None, (vertices, faces, R, t)) of the ground truths whose schema, pose
    and model pass."""
    rep, where_gt = view.rep, f"{view.sd / 'scene_gt.json'} [{key}]"
    out: list[tuple[int, dict | None, Geometry]] = []
    for gi, gt in enumerate(gts):
        pose = _pose(f"{where_gt}[{gi}]", gt, inputs.info, rep)
        if pose is None:
            continue
        gi_info = None
        if infos is not None:
            gi_info = _gt_info_entry(f"{view.sd / 'scene_gt_info.json'} [{key}][{gi}]", infos[gi], rep)
        try:
            v, f = inputs.models.get(gt["obj_id"])
        except BopFormatError as err:
            rep["models.files"].fail(str(err))
            continue
        out.append((gi, gi_info, (v, f, *pose)))
    return out


def _under_check(
    view: ImageView,
    found: list[tuple[int, dict | None, Geometry]],
    sampling: tuple[tuple[float, float], tuple[float, float]],
) -> list[InstanceUnderCheck]:
    """The instances rendered as the masks and as the depth image sample their pixels (bop_toolkit's: K
    itself), with the front-most ground-truth surface per pixel: the depth check compares only pixels where
    the object is in front of the other annotated ones (BOP's delta test lets a pixel count as visible up to
    delta behind another object, where the depth image shows that other object)."""
    K = view.K
    K_masks = K if sampling[0] == BOP_OFFSET else offset_K(K, sampling[0])
    K_depth = K if sampling[1] == BOP_OFFSET else offset_K(K, sampling[1])
    sils = [Silhouette(*geo, K_masks, view.W, view.H) for _, _, geo in found]
    depths = [sil.in_image() for sil in sils]
    # the depth image may follow another convention than the masks (a tool's renderers): its check renders by it
    same = K_depth is K_masks or np.array_equal(K_depth, K_masks)
    depths_d = (
        depths if same else [Silhouette(*geo, K_depth, view.W, view.H).in_image() for _, _, geo in found]
    )
    front_d = _front(depths) if same else _front(depths_d)
    return [
        InstanceUnderCheck(gi, sil, d, dd, front_d, gi_info, geo)
        for (gi, gi_info, geo), sil, d, dd in zip(found, sils, depths, depths_d, strict=True)
    ]


def _validate_image(sd: Path, im: int, files: dict, rep: Report, inputs: DatasetInputs) -> int:
    """Check image ``im`` of the scene folder ``sd`` (its scene files ``files``) into ``rep``: camera, RGB
    and depth files, then each ground truth. Returns the number of instances checked."""
    key, opts, cam_global = str(im), inputs.opts, inputs.cam_global
    camera = _image_camera(sd, key, files.get("scene_camera.json"), rep, cam_global)
    if camera is None:
        return 0
    K, ds = camera
    size = _rgb_size(sd, im, rep, opts, _camera_size(cam_global) or (0, 0))
    if size is None:
        return 0
    depth_mm = _depth_mm(sd, im, rep, opts, size, ds, cam_global is not None)
    if not size[0]:
        return 0
    if _camera_size(cam_global) is None and (problem := camera_problem(K, size)) is not None:
        rep["schema.cam_K"].fail(
            f"{sd / 'scene_camera.json'} [{key}].cam_K: {problem}"
        )  # the RGB image's size
        return 0
    found = _ground_truths(sd, key, files, rep)
    if found is None:
        return 0
    gts, infos = found
    dist_scene = depth_to_dist(depth_mm, K) if depth_mm is not None else None
    view = ImageView(sd, im, K, size[0], size[1], depth_mm, dist_scene, rep, opts)
    instances = _under_check(view, _instances(view, key, gts, infos, inputs), inputs.sampling)
    for inst in instances:
        _check_instance(view, inst)
    return len(instances)


def _front(depths: list[np.ndarray]) -> np.ndarray | None:
    """The front-most of the objects' depth images per pixel (inf where none is)."""
    return np.min(np.stack([np.where(d > 0, d, np.inf) for d in depths]), 0) if depths else None


def _conclude_pixel_convention(rep: Report) -> None:
    """Name the half-pixel error when most failing masks are explained by integer pixel centres."""
    iou, conv = rep["geometry.mask_iou"], rep["geometry.pixel_convention"]
    hits = rep.integer_centre_hits
    if iou.failed and len(hits) >= max(1, iou.failed // 2):
        conv.fail(
            f"{len(hits)} of the {iou.failed} masks that fail geometry.mask_iou match the model rendered "
            "with integer pixel centres (pixel (x, y) sampled at (x, y)), i.e. they are half a pixel off "
            "bop_toolkit's convention, which samples (x + 0.5, y + 0.5) with the principal point measured "
            f"from the image's corner; first: {hits[0]}. Re-make the masks with bop_toolkit's convention "
            "(or, if the images follow the integer convention too, add 0.5 to cx and cy in cam_K)"
        )
    elif iou.checked:
        conv.ok(iou.checked)


def _integer_centre_iou(v, f, R, t, K, W, H, mask_file) -> float:
    """IoU of ``mask_file`` with the model rendered as if pixel centres were at integer coordinates."""
    K2 = np.array(K, dtype=np.float64)
    K2[0, 2] += 0.5
    K2[1, 2] += 0.5
    return _iou(Silhouette(v, f, R, t, K2, W, H).in_image() > 0, mask_file)


def _read_mask(path: Path, W: int, H: int, rep: Report):
    if not path.is_file():
        return None
    try:
        m = read_image(path, size=(W, H), max_pixels=max(W * H, 1), what="the camera")
    except BopFormatError as e:
        rep["image.masks"].fail(str(e))
        return None
    if m.ndim != 2:
        rep["image.masks"].fail(f"{path}: must be single-channel, got shape {m.shape}")
        return None
    if m.shape != (H, W):
        rep["image.masks"].fail(f"{path}: size {m.shape[1]}x{m.shape[0]}, expected {W}x{H}")
        return None
    vals = np.unique(m)
    if not set(vals.tolist()) <= {0, 255}:
        rep["image.masks"].fail(f"{path}: values must be 0/255 only, found {vals[:6].tolist()}")
        return m > 127
    rep["image.masks"].ok()
    return m > 0


def _check_instance(view: ImageView, inst: InstanceUnderCheck) -> None:
    """Check one ground truth: its masks against the model at its pose and BOP's delta test, the depth at
    its visible pixels, its gt_info counts and boxes."""
    sd, im, gi, W, H, rep = view.sd, view.im, inst.gi, view.W, view.H, view.rep
    tag = f"{sd.name}/{im:06d}_{gi:06d}"
    m_file = _read_mask(mask_path(sd, "mask", im, gi), W, H, rep)
    mv_file = _read_mask(mask_path(sd, "mask_visib", im, gi), W, H, rep)
    if m_file is not None:
        _check_mask(view, inst, m_file, tag)
    if view.dist_scene is None:
        return
    vis = visible_mask(depth_to_dist(inst.depth, view.K), view.dist_scene, view.opts.delta)
    if mv_file is not None:
        _check_mask_visib(view, vis, mv_file, tag)
    _check_depth(view, inst, mv_file if mv_file is not None else vis, tag)
    if inst.info is not None:
        _check_gt_info(view, inst, vis, tag)
        _check_bbox(view, inst, vis, tag)


def _iou_failed(view: ImageView, check: str, ours: np.ndarray, theirs: np.ndarray, between: str, tag: str):
    """Record the IoU of the recomputed mask ``ours`` and the file's ``theirs`` under ``check`` (not below
    min_px pixels); returns the IoU when it is under --min-iou (reported as failing "between ..."), else None."""
    opts, rep = view.opts, view.rep
    if max(ours.sum(), theirs.sum()) < opts.min_px:
        return None
    iou = _iou(ours, theirs)
    rep[check].values.append(iou)
    if iou >= opts.min_iou:
        rep[check].ok()
        return None
    rep[check].fail(f"{tag}: IoU {iou:.3f} < {opts.min_iou} between {between}")
    return iou


def _check_mask(view: ImageView, inst: InstanceUnderCheck, m_file: np.ndarray, tag: str) -> None:
    """mask/ against the model rendered at its pose (and, when that fails, with integer pixel centres)."""
    iou = _iou_failed(
        view, "geometry.mask_iou", inst.depth > 0, m_file, "the model at its pose and mask/", tag
    )
    if iou is not None:
        alt = _integer_centre_iou(*inst.geo, view.K, view.W, view.H, m_file)
        if alt >= view.opts.min_iou and alt > iou + 0.01:
            view.rep.integer_centre_hits.append(
                f"{tag} (IoU {iou:.3f}, with integer pixel centres {alt:.3f})"
            )


def _check_mask_visib(view: ImageView, vis: np.ndarray, mv_file: np.ndarray, tag: str) -> None:
    """mask_visib/ against BOP's delta test ``vis``."""
    between = (
        f"mask_visib/ and BOP's delta test (delta {view.opts.delta} mm); a z-buffer segmentation or a wrong "
        "depth fails here"
    )
    _iou_failed(view, "geometry.mask_visib_iou", vis, mv_file, between, tag)


def _check_depth(view: ImageView, inst: InstanceUnderCheck, visible: np.ndarray, tag: str) -> None:
    """The depth image against the model at the pixels where it is ``visible`` and in front."""
    opts, rep, depth_mm, d_ref = view.opts, view.rep, view.depth_mm, inst.depth_ref
    assert depth_mm is not None  # dist_scene comes from it
    sel = visible & (d_ref > 0) & (depth_mm > 0) & (d_ref <= inst.front_ref)
    if sel.sum() < 20:
        return
    signed = depth_mm[sel] - d_ref[sel]  # < 0: the image shows something in front of the model
    err = float(np.median(np.abs(signed)))
    rep["geometry.depth_error"].values.append(err)
    # BOP's test counts a pixel as visible when the scene is up to delta in front of the object, so an
    # occluder that is not annotated (a leaf lying on a berry) can fill the visible pixels: nearer than
    # the model by at most delta there, never farther. That is a warning (run-level), not a failure;
    # the image farther than the model (the object is not where the pose puts it) fails.
    near = (signed <= opts.max_depth_err_mm) & (signed >= -opts.delta - opts.max_depth_err_mm)
    if err > opts.max_depth_err_mm and float(np.mean(near)) >= 0.9 and float(np.median(signed)) < 0:
        rep.near_occluded.append(f"{tag} (median {err:.2f} mm in front)")
        rep["geometry.depth_error"].ok()
    elif err > opts.max_depth_err_mm:
        rep["geometry.depth_error"].fail(
            f"{tag}: median depth error {err:.2f} mm > {opts.max_depth_err_mm} mm (wrong depth_scale or pose?)"
        )
    else:
        rep["geometry.depth_error"].ok()


def _check_gt_info(view: ImageView, inst: InstanceUnderCheck, vis: np.ndarray, tag: str) -> None:
    """scene_gt_info's pixel counts and visib_fract against the recomputation."""
    opts, e = view.opts, inst.info
    assert e is not None and view.depth_mm is not None
    px_all = inst.sil.px_count_all
    px_visib = int(vis.sum())
    px_valid = int(np.count_nonzero((inst.depth > 0) & (view.depth_mm > 0)))
    bad = []
    for k, want in (("px_count_all", px_all), ("px_count_valid", px_valid), ("px_count_visib", px_visib)):
        if abs(e[k] - want) > max(opts.px_tol_frac * want, opts.px_tol_abs):
            bad.append(f"{k} {e[k]} vs {want}")
    fr = px_visib / px_all if px_all else 0.0
    if abs(e["visib_fract"] - fr) > opts.fract_tol:
        bad.append(f"visib_fract {e['visib_fract']:.3f} vs {fr:.3f}")
    if bad:
        view.rep["geometry.gt_info"].fail(f"{tag}: " + "; ".join(bad))
    else:
        view.rep["geometry.gt_info"].ok()


def _check_bbox(view: ImageView, inst: InstanceUnderCheck, vis: np.ndarray, tag: str) -> None:
    """scene_gt_info's bbox_obj and bbox_visib against the recomputation."""
    opts, e, sil = view.opts, inst.info, inst.sil
    assert e is not None
    px_visib = int(vis.sum())
    bad = []
    if px_visib >= opts.min_px:
        want_obj = bop_io.calc_2d_bbox(sil.xs_all, sil.ys_all)
        vy, vx = np.nonzero(vis)
        want_vis = bop_io.calc_2d_bbox(vx, vy)
        for k, want in (("bbox_obj", want_obj), ("bbox_visib", want_vis)):
            if np.abs(np.asarray(e[k]) - np.asarray(want)).max() > opts.bbox_tol_px:
                bad.append(f"{k} {e[k]} vs recomputed [x, y, w, h] {want}")
    elif px_visib == 0 and (e["bbox_visib"] != [-1, -1, -1, -1]):
        bad.append(f"bbox_visib {e['bbox_visib']} but nothing is visible (BOP: [-1, -1, -1, -1])")
    if bad:
        view.rep["geometry.bbox"].fail(f"{tag}: " + "; ".join(bad))
    else:
        view.rep["geometry.bbox"].ok()
