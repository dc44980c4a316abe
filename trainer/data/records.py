"""Reading a BOP split for training and evaluation: its split folders, and one record per image with its
camera matrix and ground truths, every number checked (messages name the file and the key).

A record is a dict: scene_id, im_id, path (the image file, or None), K and ``instances``, one dict per ground
truth (gt_idx, obj_id, R, t in mm, the visible box, visib_fract, ripeness_stage and ``keep``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from bop import io as bop_io
from bop.camera import check_K
from bop.io import find_image
from bop.paths import check_dataset

MODEL_FOLDERS = ("models", "models_eval", "models_cad", "models_fine", "models_reconst")


def dataset_splits(root: Path) -> list[str]:
    """The split folders of a BOP dataset: its sub-folders (not the model folders) that hold a scene folder with
    a scene_gt.json."""
    root = Path(root)
    found = []
    try:
        subs = sorted(p for p in root.iterdir() if p.is_dir() and p.name not in MODEL_FOLDERS)
    except OSError:
        return []
    for d in subs:
        try:
            if any(s.is_dir() and (s / "scene_gt.json").is_file() for s in d.iterdir()):
                found.append(d.name)
        except OSError:
            continue
    return found


def pick_split(root: Path, split: str | None, say=None) -> str:
    """``split`` as given; None: the dataset's only split (told through ``say``), or a UserError naming the
    splits there are."""
    from common.errors import UserError

    if split:
        return split
    root = Path(root)
    if not root.is_dir():
        raise UserError(f"--dataset {root}: folder does not exist")
    have = dataset_splits(root)
    if len(have) == 1:
        if say is not None:
            say(f"split: {have[0]} (the only split of {root}; --split NAME to choose)")
        return have[0]
    if not have:
        raise UserError(f"--dataset {root}: no split folder (a folder of scenes with scene_gt.json) in it")
    raise UserError(f"--dataset {root} has the splits {', '.join(have)}: pass --split with one of them")


def list_images(
    root: Path, split: str, scenes=None, min_visib: float = 0.1, need_images: bool = True
) -> list[dict]:
    """One record per image with its ground truths (instances below ``min_visib`` are marked not kept).

    An image named by scene_gt.json but missing from ``rgb/`` (or ``gray/``) is an error naming the files
    (``need_images``); without it the record is kept with ``path`` None (scoring a CSV needs no images).
    """
    from common.errors import UserError

    root = Path(root)
    out = []
    missing = []
    if not root.is_dir():
        raise UserError(f"--dataset {root}: folder does not exist")
    if not (root / split).is_dir():
        have = dataset_splits(root)
        raise UserError(
            f"{root / split}: split folder does not exist (--split); "
            + (f"the dataset's splits: {', '.join(have)}" if have else "the dataset has no split folder")
        )
    check_dataset(root, split)  # nothing outside the dataset is read (bop/paths.py)
    for sd in bop_io.scene_dirs(root, split):
        scene_id = _image_id(sd.name, f"{sd}: scene folder")
        if scenes is not None and scene_id not in scenes:
            continue
        sc = bop_io.read_scene(sd)
        for k in sc["gt"]:
            _image_id(k, f"{sd / 'scene_gt.json'}: key")
        for k in sorted(sc["gt"], key=int):
            im = int(k)
            p = find_image(sd, "rgb", im) or find_image(sd, "gray", im)
            if p is None:
                missing.append(sd / "rgb" / f"{im:06d}.*")
                if need_images:
                    continue
            out.append(image_record(sd, k, sc, scene_id, p, min_visib, size=_header_size(p)))
    if missing and need_images:
        names = ", ".join(str(m) for m in missing[:5]) + (
            f" and {len(missing) - 5} more" if len(missing) > 5 else ""
        )
        raise UserError(
            f"{root / split}: {len(missing)} image(s) named in scene_gt.json are missing: {names}"
        )
    return out


def image_record(
    sd: Path,
    k: str,
    sc: dict,
    scene_id: int,
    path,
    min_visib: float = 0.1,
    size: tuple[int, int] | None = None,
) -> dict:
    """The record of image ``k`` of a scene's annotation files ``sc`` (``bop.io.read_scene``'s dict; ``sd`` names
    the files in messages): its K, and per ground truth its class, pose, visible box, visibility, ripeness and
    whether it is kept (at least ``min_visib`` visible). ``path``: its image file (None: no image); ``size``: its
    (width, height) where known, so the principal point is checked to lie on it. Raises a UserError naming the
    file and key for a camera matrix or a ground truth out of range."""
    gt_all, cam_all, info_all, ex_all = sc["gt"], sc["camera"], sc["info"], sc["extra"]
    K = check_K(cam_all[k]["cam_K"], f"{sd / 'scene_camera.json'} [{k}].cam_K", size)
    insts = []
    for gi, g in enumerate(gt_all[k]):
        inf = info_all.get(k, [{}] * (gi + 1))[gi] if info_all else {}
        vf = float(inf.get("visib_fract", 1.0))
        box = inf.get("bbox_visib", [-1, -1, -1, -1])
        ex = ex_all.get(k, [{}] * (gi + 1))[gi] if ex_all else {}
        keep = _check_instance(sd, k, gi, g, inf, vf, box, min_visib)
        insts.append(
            {
                "gt_idx": gi,
                "obj_id": int(g["obj_id"]),
                "R": np.array(g["cam_R_m2c"]).reshape(3, 3),
                "t": np.array(g["cam_t_m2c"], float),
                "bbox": np.array(box, float),
                "visib_fract": vf,
                "ripeness_stage": ex.get("ripeness_stage"),
                "keep": keep,
            }
        )
    return {
        "scene_id": scene_id,
        "im_id": int(k),
        "path": str(path) if path else None,
        "K": K,
        "instances": insts,
    }


COORD_MAX = (
    1e6  # mm for translations, pixels for K and boxes: beyond it a number is not a camera's or a pose's
)


def _header_size(p: Path | None) -> tuple[int, int] | None:
    """(width, height) from an image file's header (None without a file, or one whose header does not decode:
    reading its pixels names it later), for the principal point's check against the image."""
    if p is None:
        return None
    try:
        return bop_io.image_size(p)
    except bop_io.BopFormatError:
        return None


def _image_id(k, where: str) -> int:
    """A BOP id (an image key, a scene folder name): ASCII digits only (``str.isdigit`` also takes "²")."""
    from common.errors import UserError

    if not (isinstance(k, str) and k.isascii() and k.isdigit() and len(k) <= 9):
        raise UserError(f"{where} {k!r} is not an id (digits 0-9, at most 9 of them)")
    return int(k)


def _check_instance(sd: Path, k: str, gi: int, g: dict, inf: dict, vf: float, box, min_visib: float) -> bool:
    """One ground truth's numbers in range (scene_gt.json, scene_gt_info.json: finiteness and the structure are
    bop.io.check_scene_files'): a rotation, a translation within COORD_MAX mm (in front of the camera where it is
    trained on), an obj_id of 0-999999, visib_fract in [0, 1], a box of 4 numbers. Returns whether it is kept."""
    from bop.results import check_rotation
    from common.errors import UserError

    w = f"{sd / 'scene_gt.json'} [{k}][{gi}]"
    if not 0 <= g["obj_id"] <= 999_999:
        raise UserError(f"{w}.obj_id: must be 0-999999 (models/obj_NNNNNN.ply), got {g['obj_id']}")
    try:
        check_rotation(np.asarray(g["cam_R_m2c"], float).reshape(3, 3), tol=1e-2)
    except ValueError as e:
        raise UserError(f"{w}.cam_R_m2c: {e}") from None
    t = np.asarray(g["cam_t_m2c"], float)
    if np.abs(t).max() > COORD_MAX:
        raise UserError(f"{w}.cam_t_m2c: beyond {COORD_MAX:g} mm, got {t.tolist()}")
    wi = f"{sd / 'scene_gt_info.json'} [{k}][{gi}]"
    if not 0 <= vf <= 1:
        raise UserError(f"{wi}.visib_fract: must be in [0, 1], got {vf}")
    if not (
        isinstance(box, list)
        and len(box) == 4
        and all(
            isinstance(x, (int, float)) and not isinstance(x, bool) and np.isfinite(x) and abs(x) <= COORD_MAX
            for x in box
        )
    ):
        raise UserError(f"{wi}.bbox_visib: must be 4 finite numbers [x, y, w, h], got {str(box)[:60]}")
    keep = vf >= min_visib and box[2] > 0 and box[3] >= 0
    if keep and t[2] <= 0:
        raise UserError(
            f"{w}.cam_t_m2c: z {t[2]} mm is not in front of the camera, but the object is visible "
            f"(visib_fract {vf})"
        )
    return keep
