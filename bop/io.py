"""BOP file formats: reading and atomic writing (bpy-free).

Layout (BOP 2019+):
  DATASET/camera.json, models/models_info.json, models/obj_{id:06d}.ply, models_eval/...
  DATASET/{split}/{scene:06d}/rgb|depth|mask|mask_visib/, scene_gt.json, scene_gt_info.json, scene_camera.json
"""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path

import numpy as np

from .errors import UserError


class BopFormatError(UserError):
    """A dataset file that does not follow the BOP format; the message names the file and field."""


def atomic_write_bytes(path: Path, data: bytes) -> None:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def _fmt(o):
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, (np.floating,)):
        return float(o)
    if isinstance(o, (np.integer,)):
        return int(o)
    raise TypeError(f"not JSON serialisable: {type(o)}")


def dumps_bop(obj) -> str:
    """JSON with one line per top-level key (how BOP's own files look; diff-friendly)."""
    if isinstance(obj, dict):
        items = [f"  {json.dumps(str(k))}: {json.dumps(v, default=_fmt)}" for k, v in obj.items()]
        return "{\n" + ",\n".join(items) + "\n}\n"
    return json.dumps(obj, default=_fmt, indent=2) + "\n"


def write_json(path: Path, obj) -> None:
    atomic_write_bytes(Path(path), dumps_bop(obj).encode())


def read_json(path: Path):
    path = Path(path)
    if not path.is_file():
        raise BopFormatError(f"{path}: file is missing")
    try:
        return json.loads(path.read_text())
    except json.JSONDecodeError as e:
        raise BopFormatError(f"{path}: not valid JSON ({e})") from None


def write_png(path: Path, img: np.ndarray) -> None:
    import imageio.v3 as iio

    atomic_write_bytes(Path(path), iio.imwrite("<bytes>", img, extension=".png"))


def write_jpg(path: Path, img: np.ndarray, quality: int = 95) -> None:
    import imageio.v3 as iio

    atomic_write_bytes(Path(path), iio.imwrite("<bytes>", img, extension=".jpg", quality=quality))


def read_image(path: Path) -> np.ndarray:
    import imageio.v3 as iio

    return iio.imread(Path(path))


def depth_to_png(depth_mm: np.ndarray, depth_scale: float) -> np.ndarray:
    """Depth in mm -> uint16 PNG values (value * depth_scale = mm). Out-of-range depths become 0."""
    d = np.round(np.asarray(depth_mm, dtype=np.float64) / depth_scale)
    d[(d < 0) | (d > 65535) | ~np.isfinite(d)] = 0
    return d.astype(np.uint16)


def mask_path(scene_dir: Path, kind: str, im_id: int, gt_idx: int) -> Path:
    return Path(scene_dir) / kind / f"{im_id:06d}_{gt_idx:06d}.png"


def find_image(scene_dir: Path, sub: str, im_id: int) -> Path | None:
    for ext in (".png", ".jpg", ".jpeg", ".tif"):
        p = Path(scene_dir) / sub / f"{im_id:06d}{ext}"
        if p.exists():
            return p
    return None


def load_ply(path: Path):
    import trimesh

    path = Path(path)
    if not path.is_file():
        raise BopFormatError(f"{path}: model file is missing")
    try:
        m = trimesh.load(path, process=False, force="mesh")
    except Exception as e:  # trimesh raises many kinds
        raise BopFormatError(f"{path}: cannot read PLY ({e})") from None
    if len(m.vertices) == 0 or len(m.faces) == 0:
        raise BopFormatError(f"{path}: mesh has no vertices or faces")
    return m


def pose_from_gt(gt: dict) -> tuple[np.ndarray, np.ndarray]:
    R = np.asarray(gt["cam_R_m2c"], dtype=np.float64).reshape(3, 3)
    t = np.asarray(gt["cam_t_m2c"], dtype=np.float64).reshape(3)
    return R, t


def K_from_cam(cam: dict) -> np.ndarray:
    return np.asarray(cam["cam_K"], dtype=np.float64).reshape(3, 3)


def scene_dirs(dataset: Path, split: str) -> list[Path]:
    root = Path(dataset) / split
    if not root.is_dir():
        raise BopFormatError(f"{root}: split folder is missing")
    return sorted(p for p in root.iterdir() if p.is_dir() and p.name.isdigit())


def model_path(dataset: Path, obj_id: int, models_sub: str = "models") -> Path:
    return Path(dataset) / models_sub / f"obj_{obj_id:06d}.ply"


def calc_2d_bbox(xs: np.ndarray, ys: np.ndarray) -> list[int]:
    """BOP box [x, y, w, h] of pixel coordinates, as bop_toolkit's ``misc.calc_2d_bbox``: w = x_max - x_min.

    (So a one-pixel object has w = h = 0; boxes are not clipped to the image.)
    """
    if len(xs) == 0:
        return [-1, -1, -1, -1]
    x0, y0 = int(xs.min()), int(ys.min())
    return [x0, y0, int(xs.max()) - x0, int(ys.max()) - y0]


def read_scene(scene_dir: Path) -> dict:
    """A scene's annotation files: gt, camera (required), info and our per-instance extras (or {})."""
    import json as _json

    sd = Path(scene_dir)
    out = {"gt": read_json(sd / "scene_gt.json"), "camera": read_json(sd / "scene_camera.json"),
           "info": read_json(sd / "scene_gt_info.json") if (sd / "scene_gt_info.json").is_file() else {}}
    ex = sd / "scene_gt_strawberry.json"
    out["extra"] = _json.loads(ex.read_text()) if ex.is_file() else {}
    return out
