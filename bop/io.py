"""BOP file formats: reading and atomic writing (bpy-free).

Layout (BOP 2019+):
  DATASET/camera.json, models/models_info.json, models/obj_{id:06d}.ply, models_eval/...
  DATASET/{split}/{scene:06d}/rgb|depth|mask|mask_visib/, scene_gt.json, scene_gt_info.json, scene_camera.json
"""

from __future__ import annotations

import json
import os
import re
import tempfile
from pathlib import Path
from typing import cast

import numpy as np

from common.errors import UserError

from .camera import camera_problem
from .extras_registry import registered
from .rgb import check_image_file


class BopFormatError(UserError):
    """A dataset file that does not follow the BOP format; the message names the file and field."""


class ImageSizeError(BopFormatError):
    """An image whose header gives another size than its camera's (found before decoding it)."""


def atomic_write_bytes(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically: into a temporary file in the same folder (parents made), then
    renamed over ``path`` with mode 0644, so a reader never sees half a file. On failure the temporary file is
    removed and the error re-raised; an OSError that names no file (a full disk) is raised again naming
    ``path``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException as e:
        if os.path.exists(tmp):
            os.unlink(tmp)
        if isinstance(e, OSError) and not e.filename:  # a failed write (disk full) names no file: name it
            raise OSError(e.errno, e.strerror, str(path)) from None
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
    """Write ``obj`` to ``path`` atomically as BOP-style JSON (:func:`dumps_bop`: one line per top-level key;
    numpy arrays and scalars become lists and numbers). Raises TypeError for a value JSON cannot hold."""
    atomic_write_bytes(Path(path), dumps_bop(obj).encode())


_ID_RE = re.compile(r"[0-9]+")


def is_id(s) -> bool:
    """A BOP id as text (an image, scene or object id): ASCII digits only. ``str.isdigit`` also accepts "²" and
    other digits that ``int`` refuses (or reads as another number), so every id check goes through here."""
    return isinstance(s, str) and _ID_RE.fullmatch(s) is not None and len(s) <= 18


def _no_duplicates(where: str):
    def hook(pairs):
        d = {}
        for k, v in pairs:
            if k in d:
                raise BopFormatError(
                    f"{where}: key {json.dumps(k)} appears more than once (duplicate keys are "
                    "ambiguous: which one counts depends on the reader)"
                )
            d[k] = v
        return d

    return hook


def loads_strict(text: str | bytes, where) -> object:
    """Parse JSON strictly, or a BopFormatError naming ``where``: UTF-8 only, no duplicated keys in any object,
    and bounded work (nesting too deep for the parser, or an integer too long to convert, is one message)."""
    try:
        if isinstance(text, bytes):
            text = text.decode("utf-8")
        return json.loads(text, object_pairs_hook=_no_duplicates(str(where)))
    except BopFormatError:
        raise
    except UnicodeDecodeError as e:
        raise BopFormatError(f"{where}: not UTF-8 text (byte {e.start}: {e.reason})") from None
    except json.JSONDecodeError as e:
        raise BopFormatError(f"{where}: not valid JSON ({e})") from None
    except RecursionError:
        raise BopFormatError(f"{where}: JSON nested too deeply to read") from None
    except ValueError as e:  # an integer of thousands of digits (Python's int conversion limit)
        raise BopFormatError(f"{where}: not valid JSON ({str(e).split(';')[0][:120]})") from None
    except MemoryError:
        raise BopFormatError(f"{where}: too large to read as JSON") from None


MAX_JSON_BYTES = (
    256 << 20
)  # a JSON file beyond 256 MiB is refused before reading it (BOP scene files: a few MB)


def read_json(path: Path):
    """A JSON file read with :func:`loads_strict`; a missing file is a BopFormatError naming it."""
    path = Path(path)
    if not path.is_file():
        raise BopFormatError(f"{path}: file is missing")
    if path.stat().st_size > MAX_JSON_BYTES:
        raise BopFormatError(
            f"{path}: {path.stat().st_size} bytes, more than the {MAX_JSON_BYTES} read as JSON"
        )
    return loads_strict(path.read_bytes(), path)


def write_png(path: Path, img: np.ndarray) -> None:
    """Encode ``img`` ((H, W) or (H, W, C), uint8 or uint16) as PNG and write it to ``path`` atomically."""
    import imageio.v3 as iio

    atomic_write_bytes(Path(path), iio.imwrite("<bytes>", img, extension=".png"))


def write_jpg(path: Path, img: np.ndarray, quality: int = 95) -> None:
    """Encode ``img`` (uint8, (H, W) or (H, W, 3)) as JPEG at ``quality`` (1-100) and write it to ``path``
    atomically."""
    import imageio.v3 as iio

    atomic_write_bytes(Path(path), iio.imwrite("<bytes>", img, extension=".jpg", quality=quality))


# Images larger than this many pixels are refused from their header, before decoding (a 400 KB PNG can
# decode to 12000 x 12000). 25 Mpx holds a 24 Mpx (6000 x 4000) camera, a 12 Mpx phone and 4K UHD (8.3 Mpx);
# `validate --max-pixels` raises it. About 1-2 GB of memory are needed per image at the bound.
MAX_PIXELS = 25_000_000


def image_size(path: Path) -> tuple[int, int]:
    """(width, height) from the image file's header, without decoding the pixels (PIL reads the header only)."""
    from PIL import Image

    # PIL's own bound (MAX_IMAGE_PIXELS) would warn or raise before telling the size: set aside for the header
    # alone; the caller checks the size against its own bound (max_pixels) before anything is decoded
    old, Image.MAX_IMAGE_PIXELS = Image.MAX_IMAGE_PIXELS, None
    try:
        with Image.open(path) as im:
            return im.size
    except Exception as e:  # PIL raises many kinds for non-images
        msg = str(e).splitlines()[0] if str(e) else type(e).__name__
        raise BopFormatError(f"{path}: not a decodable image ({msg[:200]})") from None
    finally:
        Image.MAX_IMAGE_PIXELS = old


def read_image(
    path: Path, size: tuple[int, int] | None = None, max_pixels: int | None = None, what: str = "camera.json"
) -> np.ndarray:
    """Decode an image file; a missing, empty or undecodable file is a BopFormatError naming it.

    The header is read first: an image larger than ``max_pixels`` (default :data:`MAX_PIXELS`), or not of
    ``size`` (width, height; ``what`` names where that size comes from), is refused before decoding."""
    import imageio.v3 as iio

    path = Path(path)
    check_image_file(path, BopFormatError, "empty (0-byte) image file")
    w, h = image_size(path)
    if size is not None and (w, h) != tuple(size):
        raise ImageSizeError(f"{path}: size {w}x{h}, {what} says {size[0]}x{size[1]} (not decoded)")
    limit = MAX_PIXELS if max_pixels is None else max_pixels
    if w * h > limit:
        raise BopFormatError(
            f"{path}: size {w}x{h} ({w * h / 1e6:.1f} Mpx) is more than the {limit / 1e6:g} Mpx "
            "allowed (--max-pixels); not decoded"
        )
    try:
        img = iio.imread(path)
    except MemoryError:
        raise BopFormatError(f"{path}: not enough memory to decode the {w}x{h} image") from None
    except Exception as e:  # imageio/PIL raise many kinds (and suggest installing plugins) for non-images
        msg = str(e).splitlines()[0] if str(e) else type(e).__name__
        raise BopFormatError(f"{path}: not a decodable image ({msg[:200]})") from None
    if img.ndim not in (2, 3) or min(img.shape[:2]) < 1:
        raise BopFormatError(f"{path}: not a 2-D image (array shape {img.shape})")
    return img


def _finite_list(x, n) -> bool:
    return (
        isinstance(x, list)
        and len(x) == n
        and all(isinstance(v, (int, float)) and not isinstance(v, bool) and np.isfinite(v) for v in x)
    )


def check_scene_files(sd: Path, gt, camera, info=None) -> None:
    """Structure of a scene's annotation files as BOP has it, or a BopFormatError naming file and key.

    scene_gt: {im_id: [{obj_id: int, cam_R_m2c: 9 numbers, cam_t_m2c: 3 numbers}, ...]};
    scene_camera: {im_id: {cam_K: 9 numbers, ...}}; scene_gt_info (optional): one dict per ground truth.
    """
    sd = Path(sd)
    for name, d in (("scene_gt.json", gt), ("scene_camera.json", camera)) + (
        (("scene_gt_info.json", info),) if info else ()
    ):
        if not isinstance(d, dict):
            raise BopFormatError(f"{sd / name}: must be an object keyed by image id, got {type(d).__name__}")
        bad = [k for k in d if not is_id(k)]
        if bad:
            raise BopFormatError(f'{sd / name}: keys must be image ids such as "0", got {bad[:3]}')
    for k, gts in gt.items():
        w = f"{sd / 'scene_gt.json'} [{k}]"
        if not isinstance(gts, list):
            raise BopFormatError(f"{w}: must be a list of ground truths, got {type(gts).__name__}")
        for gi, g in enumerate(gts):
            if not (
                isinstance(g, dict)
                and isinstance(g.get("obj_id"), int)
                and not isinstance(g["obj_id"], bool)
                and _finite_list(g.get("cam_R_m2c"), 9)
                and _finite_list(g.get("cam_t_m2c"), 3)
            ):
                raise BopFormatError(
                    f"{w}[{gi}]: needs obj_id (int), cam_R_m2c (9 finite numbers) and cam_t_m2c "
                    f"(3 finite numbers), got {str(g)[:120]}"
                )
        if k not in camera:
            raise BopFormatError(f"{sd / 'scene_camera.json'}: no entry for image {k} of scene_gt.json")
        c = camera[k]
        problem = camera_problem(c.get("cam_K") if isinstance(c, dict) else None)
        if problem is not None:  # the image's size is checked by the readers that know it
            raise BopFormatError(f"{sd / 'scene_camera.json'} [{k}].cam_K: {problem}")
        if info:
            e = info.get(k)
            if not (isinstance(e, list) and len(e) == len(gts) and all(isinstance(x, dict) for x in e)):
                raise BopFormatError(
                    f"{sd / 'scene_gt_info.json'} [{k}]: must list one object per ground truth ({len(gts)})"
                )
            for gi, x in enumerate(e):
                vf = x.get("visib_fract")
                if vf is not None and not (isinstance(vf, (int, float)) and np.isfinite(vf)):
                    raise BopFormatError(
                        f"{sd / 'scene_gt_info.json'} [{k}][{gi}].visib_fract: must be a finite "
                        f"number, got {vf!r}"
                    )


def depth_to_png(depth_mm: np.ndarray, depth_scale: float) -> np.ndarray:
    """Depth in mm -> uint16 PNG values (value * depth_scale = mm). Out-of-range depths become 0."""
    d = np.round(np.asarray(depth_mm, dtype=np.float64) / depth_scale)
    d[(d < 0) | (d > 65535) | ~np.isfinite(d)] = 0
    return d.astype(np.uint16)


def mask_path(scene_dir: Path, kind: str, im_id: int, gt_idx: int) -> Path:
    """The mask PNG of ground truth ``gt_idx`` in image ``im_id``:
    ``{scene_dir}/{kind}/{im_id:06d}_{gt_idx:06d}.png``, ``kind`` being ``mask`` or ``mask_visib``. Looks at
    nothing on disk."""
    return Path(scene_dir) / kind / f"{im_id:06d}_{gt_idx:06d}.png"


def find_image(scene_dir: Path, sub: str, im_id: int) -> Path | None:
    """The file of image ``im_id`` in the scene's sub-folder ``sub`` (``rgb``, ``depth``, ...):
    ``{im_id:06d}`` with the first of .png, .jpg, .jpeg, .tif that exists, or None when none does."""
    for ext in (".png", ".jpg", ".jpeg", ".tif"):
        p = Path(scene_dir) / sub / f"{im_id:06d}{ext}"
        if p.exists():
            return p
    return None


def load_ply(path: Path):
    """A model file read as one ``trimesh.Trimesh``, unprocessed (vertices and faces as stored, in the file's
    unit: mm for BOP). Raises BopFormatError naming the file when it is missing, cannot be read as a mesh, or
    has no vertices or faces."""
    import trimesh

    path = Path(path)
    if not path.is_file():
        raise BopFormatError(f"{path}: model file is missing")
    try:
        # force="mesh" returns one Trimesh (the scene's to_mesh()); trimesh types load() as any Geometry
        m = cast(trimesh.Trimesh, trimesh.load(path, process=False, force="mesh"))
    except Exception as e:  # trimesh raises many kinds
        raise BopFormatError(f"{path}: cannot read PLY ({e})") from None
    if len(m.vertices) == 0 or len(m.faces) == 0:
        raise BopFormatError(f"{path}: mesh has no vertices or faces")
    return m


def pose_from_gt(gt: dict) -> tuple[np.ndarray, np.ndarray]:
    """(R, t) of a scene_gt.json ground truth: ``cam_R_m2c`` as a float64 (3, 3) array and ``cam_t_m2c`` as
    (3,), mm (model to camera). The entry is expected checked (:func:`check_scene_files`): a missing key is a
    KeyError, a wrong count of numbers a ValueError."""
    R = np.asarray(gt["cam_R_m2c"], dtype=np.float64).reshape(3, 3)
    t = np.asarray(gt["cam_t_m2c"], dtype=np.float64).reshape(3)
    return R, t


def K_from_cam(cam: dict) -> np.ndarray:
    """The camera matrix of a scene_camera.json entry: ``cam_K`` as a float64 (3, 3) array (pixels). The entry
    is expected checked (:func:`check_scene_files`): a missing key is a KeyError, not 9 numbers a ValueError.
    """
    return np.asarray(cam["cam_K"], dtype=np.float64).reshape(3, 3)


def is_scene_name(name: str) -> bool:
    """A scene folder's name: its id as ``{scene_id:06d}`` (ASCII digits, no other spelling of the number)."""
    return name.isascii() and name.isdigit() and name == f"{int(name):06d}"


def list_scene_dirs(dataset: Path, split: str) -> tuple[list[Path], list[Path]]:
    """(the scene folders of a split, sorted; the entries named like a scene id that are not one: ``1``,
    ``0000001``, ``²``, or a file named ``000001``). Hidden entries (``.000001.partial``) are neither."""
    root = Path(dataset) / split
    if not root.is_dir():
        raise BopFormatError(f"{root}: split folder is missing")
    good, bad = [], []
    for p in sorted(root.iterdir()):
        if is_scene_name(p.name) and p.is_dir():
            good.append(p)
        elif p.name.isdigit() or p.name.isdecimal():
            bad.append(p)
    return good, bad


def misnamed_scene(p: Path) -> str:
    """The message that refuses ``p``, a file or folder named like a scene id that is not one (the second list
    of :func:`list_scene_dirs`): it names the path and says how scene folders are named."""
    what = "a file" if not p.is_dir() else "a folder"
    return (
        f"{p}: {what} named like a scene, but scene folders are named by their 6-digit id "
        "({scene_id:06d}, e.g. 000001); rename or remove it"
    )


def scene_dirs(dataset: Path, split: str) -> list[Path]:
    """The scene folders of a split; an entry named like a scene id that is not one is refused by name."""
    good, bad = list_scene_dirs(dataset, split)
    if bad:
        raise BopFormatError(
            misnamed_scene(bad[0]) + (f" ({len(bad) - 1} more such entries)" if len(bad) > 1 else "")
        )
    return good


def model_path(dataset: Path, obj_id: int, models_sub: str = "models") -> Path:
    """Where model ``obj_id`` lies in a dataset: ``{dataset}/{models_sub}/obj_{obj_id:06d}.ply``
    (``models_sub``: ``models`` or ``models_eval``). Looks at nothing on disk."""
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
    """A scene's annotation files: gt, camera (required), info and the per-instance extras of the registered
    project (:mod:`bop.extras`; {} where the scene has none). Raises a BopFormatError naming the file."""
    sd = Path(scene_dir)
    out = {
        "gt": read_json(sd / "scene_gt.json"),
        "camera": read_json(sd / "scene_camera.json"),
        "info": read_json(sd / "scene_gt_info.json") if (sd / "scene_gt_info.json").is_file() else {},
    }
    ex = registered().instance_path(sd)
    out["extra"] = read_json(ex) if ex.is_file() else {}
    check_scene_files(sd, out["gt"], out["camera"], out["info"])
    if out["extra"]:
        ok = isinstance(out["extra"], dict) and all(
            isinstance(out["extra"].get(k), list)
            and len(out["extra"][k]) == len(g)
            and all(isinstance(x, dict) for x in out["extra"][k])
            for k, g in out["gt"].items()
        )
        if not ok:
            raise BopFormatError(
                f"{ex}: must list one object per ground truth of every image in scene_gt.json"
            )
    return out
