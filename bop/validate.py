"""`strawberry-synth validate`: check any BOP dataset's files and annotations (bpy-free, streaming).

Every check has a stable name (``structure.files``, ``geometry.mask_iou``, ...) so CI logs and tests can
refer to it. The dataset is read one image at a time; only the models are cached.
"""

from __future__ import annotations

import json
import os
import re
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from . import io as bop_io
from .annotate import visible_mask
from .errors import UserError
from .io import BopFormatError, K_from_cam, find_image, is_id, mask_path, pose_from_gt, read_image, read_json
from .paths import check_dataset
from .pixel_convention import BOP_OFFSET, PixelConvention, offset_K
from .pool_signals import check_interrupted
from .raster import Silhouette, depth_to_dist
from .sinks import log_text

CHECKS = {
    "structure.files": "BOP files and folders present",
    "structure.mask_names": "masks named {im_id:06d}_{gt_idx:06d}.png, none missing or stray",
    "schema.camera": "camera.json fields",
    "schema.cam_K": "cam_K is 9 numbers forming [[fx,s,cx],[0,fy,cy],[0,0,1]]",
    "schema.depth_scale": "depth_scale present and positive in every scene_camera entry",
    "schema.scene_gt": "scene_gt entries: obj_id known, cam_R_m2c 9 numbers, cam_t_m2c 3 numbers",
    "schema.rotation": "cam_R_m2c orthonormal with det +1",
    "schema.translation_units": "cam_t_m2c plausibly in mm (in front of the camera, not metres)",
    "schema.scene_gt_info": "scene_gt_info entries: keys, types, one per ground truth",
    "schema.image_ids": "scene_gt, scene_gt_info and scene_camera cover the same image ids",
    "image.rgb": "RGB image present with the camera's size",
    "image.depth": "depth is single-channel uint16 with the camera's size",
    "image.masks": "masks single-channel with values 0/255 only, the camera's size",
    "geometry.mask_iou": "model rendered at its pose matches mask/ (IoU)",
    "geometry.pixel_convention": "masks in bop_toolkit's pixel convention (pixel (x, y) sampled at (x + 0.5, "
    "y + 0.5)) or, with a warning, a named tool's (BlenderProc's pyrender pass: "
    "(x + 0.375, y + 0.875)); not half a pixel off with integer pixel centres",
    "geometry.mask_visib_iou": "BOP delta visibility test recomputed matches mask_visib/ (IoU)",
    "geometry.depth_error": "median |depth image - model depth| over visible pixels (mm)",
    "geometry.gt_info": "scene_gt_info px counts and visib_fract recomputed",
    "geometry.bbox": "bbox_obj (unclipped) and bbox_visib recomputed",
    "models.files": "models_info.json and one PLY per object",
    "models.info": "diameter (largest vertex distance) and min/size recomputed from the PLY",
    "models.symmetry": "symmetries well formed and mapping the model onto itself",
}


@dataclass
class ValidateOptions:
    split: str = "train_pbr"
    scenes: list[int] | None = None
    delta: float = 15.0
    min_iou: float = 0.95
    min_px: int = 100  # IoU checks only where the object covers at least this many pixels
    max_depth_err_mm: float = 2.0
    px_tol_frac: float = 0.03
    px_tol_abs: int = 8
    bbox_tol_px: int = 2
    fract_tol: float = 0.03
    diameter_tol_frac: float = 0.005
    symmetry_tol_frac: float = 0.01
    models_sub: str = "models"
    max_images: int = 0
    max_pixels: int = bop_io.MAX_PIXELS  # camera width * height (and any image) above this is refused
    sample: float = 1.0  # check a seeded fraction of each scene's images (at least one per scene)
    seed: int = 0  # seed of that sample
    strict_pixels: bool = False  # a dataset whose masks follow a named non-BOP sampling convention fails


@dataclass
class CheckResult:
    name: str
    checked: int = 0
    failed: int = 0
    examples: list[str] = field(default_factory=list)
    values: list[float] = field(default_factory=list)

    def ok(self, n: int = 1):
        self.checked += n

    def fail(self, msg: str):
        self.checked += 1
        self.failed += 1
        if len(self.examples) < 10:
            self.examples.append(msg)

    @property
    def passed(self) -> bool:
        return self.failed == 0

    def merge(self, other: CheckResult) -> None:
        """Append another part's results (in order: the same as if they had been found here)."""
        self.checked += other.checked
        self.failed += other.failed
        self.examples.extend(other.examples[: max(0, 10 - len(self.examples))])
        self.values.extend(other.values)


class Report:
    def __init__(self):
        self.results = {name: CheckResult(name) for name in CHECKS}
        # masks failing mask IoU that match the model rendered with integer pixel centres instead
        self.integer_centre_hits: list[str] = []

    def __getitem__(self, name) -> CheckResult:
        return self.results[name]

    @property
    def passed(self) -> bool:
        return all(r.passed for r in self.results.values())

    def failed_checks(self) -> list[str]:
        return [n for n, r in self.results.items() if not r.passed]

    def merge(self, other: Report) -> None:
        for n, r in self.results.items():
            r.merge(other.results[n])
        self.integer_centre_hits.extend(other.integer_centre_hits)

    def to_dict(self, extra: dict | None = None) -> dict:
        d: dict[str, Any] = {"passed": self.passed, "checks": {}}
        for n, r in self.results.items():
            entry = {
                "description": CHECKS[n],
                "passed": r.passed,
                "checked": r.checked,
                "failed": r.failed,
                "examples": r.examples,
            }
            if r.values:
                v = np.asarray(r.values)
                entry["stats"] = {"min": float(v.min()), "median": float(np.median(v)), "max": float(v.max())}
            d["checks"][n] = entry
        d.update(extra or {})
        return d


def _num_list(x, n) -> bool:
    return (
        isinstance(x, list)
        and len(x) == n
        and all(isinstance(v, (int, float)) and not isinstance(v, bool) and np.isfinite(v) for v in x)
    )


def _iou(a: np.ndarray, b: np.ndarray) -> float:
    u = np.count_nonzero(a | b)
    return 1.0 if u == 0 else np.count_nonzero(a & b) / u


class _Models:
    """Lazy cache of (vertices, faces) per object id."""

    def __init__(self, root: Path, sub: str):
        self.root, self.sub = root, sub
        self.cache: dict[int, tuple[np.ndarray, np.ndarray]] = {}

    def get(self, obj_id: int):
        if obj_id not in self.cache:
            m = bop_io.load_ply(bop_io.model_path(self.root, obj_id, self.sub))
            self.cache[obj_id] = (np.asarray(m.vertices, np.float64), np.asarray(m.faces, np.int64))
        return self.cache[obj_id]


def check_models(root: Path, rep: Report, opts: ValidateOptions, log=print) -> dict:
    from .model_info import diameter, rotational_asymmetry

    mdir = root / opts.models_sub
    info_path = mdir / "models_info.json"
    if not info_path.is_file():
        rep["models.files"].fail(f"{info_path}: missing")
        return {}
    try:
        info = read_json(info_path)
    except BopFormatError as e:
        rep["models.files"].fail(str(e))
        return {}
    if not isinstance(info, dict):
        rep["models.files"].fail(
            f"{info_path}: must be an object keyed by object id, got {type(info).__name__}"
        )
        return {}
    rep["models.files"].ok()
    for key, entry in info.items():
        check_interrupted()  # a Ctrl-C that an import swallowed (trimesh, scipy) stops the run here
        where = f"{info_path} [{json.dumps(key)}]"
        if not is_id(key):
            rep["models.files"].fail(f'{where}: key is not an object id (ASCII digits such as "1")')
            continue
        if not isinstance(entry, dict):
            rep["models.info"].fail(
                f"{where}: must be an object with diameter, min_x.. and size_x.., got {type(entry).__name__}"
            )
            continue
        need = ("diameter", "min_x", "min_y", "min_z", "size_x", "size_y", "size_z")
        bad = _bad_model_fields(entry, need)
        if bad:
            rep["models.info"].fail(f"{where}: {'; '.join(bad)}")
            continue
        ply = bop_io.model_path(root, int(key), opts.models_sub)
        try:
            m = bop_io.load_ply(ply)
        except BopFormatError as e:
            rep["models.files"].fail(str(e))
            continue
        rep["models.files"].ok()
        v, f = np.asarray(m.vertices, np.float64), np.asarray(m.faces, np.int64)
        d = diameter(v)
        if abs(entry["diameter"] - d) > max(opts.diameter_tol_frac * d, 0.01):
            rep["models.info"].fail(
                f"{where}.diameter: {entry['diameter']:.3f} but the largest vertex "
                f"distance of {ply.name} is {d:.3f}"
            )
        else:
            rep["models.info"].ok()
        lo, size = v.min(0), v.max(0) - v.min(0)
        got = np.array([entry[k] for k in need[1:]])
        want = np.concatenate([lo, size])
        if np.abs(got - want).max() > max(1e-3 * d, 0.01):
            rep["models.info"].fail(
                f"{where}: min/size {np.round(got, 3).tolist()} but the PLY gives "
                f"{np.round(want, 3).tolist()}"
            )
        else:
            rep["models.info"].ok()
        for s in entry.get("symmetries_continuous") or []:
            if not (
                isinstance(s, dict)
                and _num_list(s.get("axis"), 3)
                and _num_list(s.get("offset"), 3)
                and np.linalg.norm(s["axis"]) > 1e-9
            ):
                rep["models.symmetry"].fail(
                    f"{where}.symmetries_continuous: {s!r} is not {{'axis': [x,y,z], 'offset': [x,y,z]}}"
                )
                continue
            a = rotational_asymmetry(
                v,
                f,
                axis=s["axis"],
                offset=s["offset"],
                n_angles=6,
                n_ref=60_000,
                n_query=2_000,
                seed=int(key),
            )
            if a["asymmetry"] > opts.symmetry_tol_frac:
                rep["models.symmetry"].fail(
                    f"{where}: continuous symmetry about {s['axis']} moves the surface "
                    f"by {100 * a['asymmetry']:.2f}% of the diameter (tolerance "
                    f"{100 * opts.symmetry_tol_frac:.1f}%)"
                )
            else:
                rep["models.symmetry"].ok()
        for s in entry.get("symmetries_discrete") or []:
            if not _num_list(s, 16):
                rep["models.symmetry"].fail(f"{where}.symmetries_discrete: {s!r} is not 16 numbers")
                continue
            T = np.asarray(s, np.float64).reshape(4, 4)
            R, t = T[:3, :3], T[:3, 3]
            if abs(np.linalg.det(R) - 1) > 1e-3 or np.abs(R.T @ R - np.eye(3)).max() > 1e-3:
                rep["models.symmetry"].fail(f"{where}.symmetries_discrete: rotation part is not a rotation")
                continue
            err = _transform_error(v, f, R, t, int(key)) / max(d, 1e-9)
            if err > opts.symmetry_tol_frac:
                rep["models.symmetry"].fail(
                    f"{where}: discrete symmetry moves the surface by {100 * err:.2f}% of the diameter"
                )
            else:
                rep["models.symmetry"].ok()
    return info


def _bad_model_fields(entry: dict, need) -> list[str]:
    """What is wrong with a models_info entry's numbers: each field named with what is allowed."""
    bad = []
    for k in need:
        x = entry.get(k)
        if not (isinstance(x, (int, float)) and not isinstance(x, bool)):
            bad.append(f"{k}: missing or not a number ({x!r:.40})")
        elif not np.isfinite(x):
            bad.append(f"{k}: must be finite, got {x!r}")
        elif k == "diameter" and x <= 0:
            bad.append(f"diameter: must be positive (mm), got {x!r}")
        elif k.startswith("size_") and x < 0:
            bad.append(f"{k}: must not be negative, got {x!r}")
    for k in ("symmetries_continuous", "symmetries_discrete"):
        if entry.get(k) is not None and not isinstance(entry[k], list):
            bad.append(f"{k}: must be a list, got {type(entry[k]).__name__}")
    return bad


def _transform_error(v, f, R, t, seed):
    from scipy.spatial import cKDTree

    from .model_info import surface_samples

    ref = cKDTree(surface_samples(v, f, 60_000, seed))
    q = surface_samples(v, f, 2_000, seed + 1)
    floor = ref.query(q)[0].mean()
    return max(0.0, ref.query(q @ R.T + t)[0].mean() - floor)


def _check_K(K, where, rep) -> bool:
    if not _num_list(K, 9):
        rep["schema.cam_K"].fail(f"{where}.cam_K: must be 9 numbers (row-major 3x3), got {K!r}")
        return False
    M = np.asarray(K, np.float64).reshape(3, 3)
    if not (M[0, 0] > 0 and M[1, 1] > 0 and M[1, 0] == 0 and np.allclose(M[2], [0, 0, 1])):
        rep["schema.cam_K"].fail(f"{where}.cam_K: not [[fx,s,cx],[0,fy,cy],[0,0,1]] with fx, fy > 0: {K}")
        return False
    rep["schema.cam_K"].ok()
    return True


def _images_of(scene_dir: Path, sub: str) -> set[str]:
    d = scene_dir / sub
    return {p.name for p in d.iterdir()} if d.is_dir() else set()


_MASK_RE = re.compile(r"^([0-9]{6})_([0-9]{6})\.png$")


@dataclass
class Validation:
    """The outcome of one run: the whole dataset's report and one report per scene (plus the dataset-level
    checks: camera.json, models, the split listing under the key ``DATASET``)."""

    root: Path
    opts: ValidateOptions
    report: Report
    parts: dict[str, Report]
    scenes: int
    images: int
    images_total: int
    instances: int
    seconds: float
    # the masks' sub-pixel sampling convention (bop/pixel_convention.py) and what the run warns about
    pixel_convention: PixelConvention = field(default_factory=PixelConvention)
    warnings: list[str] = field(default_factory=list)

    @property
    def passed(self) -> bool:
        return self.report.passed

    @property
    def sampled(self) -> bool:
        return self.opts.sample < 1.0

    def summary_line(self) -> str:
        verdict = "PASSED" if self.passed else f"FAILED ({', '.join(self.report.failed_checks())})"
        imgs = f"{self.images} images"
        if self.sampled:
            imgs = (
                f"{self.images} of {self.images_total} images (a seeded sample: --sample {self.opts.sample:g} "
                f"--seed {self.opts.seed})"
            )
        return (
            f"validate: {verdict}: {self.scenes} scenes, {imgs}, {self.instances} instances in "
            f"{self.seconds:.1f} s ({self.seconds / max(self.instances, 1):.3f} s per instance)"
        )

    def to_dict(self) -> dict:
        extra = {
            "dataset": str(self.root),
            "split": self.opts.split,
            "scenes": self.scenes,
            "images": self.images,
            "instances": self.instances,
            "seconds": self.seconds,
            "options": dict(self.opts.__dict__),
        }
        if self.sampled:
            extra["sample"] = {
                "fraction": self.opts.sample,
                "seed": self.opts.seed,
                "images_checked": self.images,
                "images_total": self.images_total,
            }
        extra["pixel_convention"] = self.pixel_convention.to_dict()
        extra["warnings"] = list(self.warnings)
        extra["per_scene"] = {
            part: {
                n: {
                    "passed": r.passed,
                    "checked": r.checked,
                    "failed": r.failed,
                    **({"first": r.examples[0]} if r.examples else {}),
                }
                for n, r in rep.results.items()
                if r.checked
            }
            for part, rep in self.parts.items()
        }
        return self.report.to_dict(extra)


DATASET_PART = "DATASET"


def sample_ids(ids: list[int], fraction: float, seed: int, scene_id: int) -> list[int]:
    """A seeded sample of a scene's image ids: ceil(fraction * n), at least one, the same for any worker count
    (its generator is derived from (seed, scene id) alone)."""
    if fraction >= 1.0 or not ids:
        return list(ids)
    k = max(1, int(np.ceil(fraction * len(ids))))
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), int(scene_id)]))
    return sorted(int(i) for i in rng.choice(np.asarray(ids), size=k, replace=False))


def validate_dataset(
    root: Path,
    opts: ValidateOptions | None = None,
    report: Path | None = None,
    log=print,
    workers: int = 1,
    junit: Path | None = None,
    ci: str | None = None,
) -> bool:
    """Validate, print one line per check and a summary; write the JSON report (``report``) and a JUnit XML
    file (``junit``); with ``ci`` ("github" or "gitlab") also print that CI system's annotations."""
    res = run_validation(root, opts, workers=workers)
    for line in summary_lines(res):
        log(log_text(line))  # strings from the dataset cannot start a line or a workflow command
    if ci:
        from .junit import ci_annotations

        for line in ci_annotations(res, ci):
            log(line)  # the tool's own workflow commands, their data escaped by bop.sinks.gh_data/gh_prop
        summary = os.environ.get("GITHUB_STEP_SUMMARY") if ci == "github" else None
        if summary:
            from .junit import github_step_summary

            with open(summary, "a", encoding="utf-8") as f:
                f.write(github_step_summary(res))
    if report:
        bop_io.atomic_write_bytes(Path(report), (json.dumps(res.to_dict(), indent=2) + "\n").encode())
    if junit:
        from .junit import write_junit

        write_junit(res, Path(junit))
    return res.passed


def summary_lines(res: Validation) -> list[str]:
    out = []
    for name, r in res.report.results.items():
        if r.checked == 0:
            continue
        status = "PASS" if r.passed else "FAIL"
        extra = ""
        if r.values:
            v = np.asarray(r.values)
            extra = f"  [min {v.min():.3f}, median {np.median(v):.3f}, max {v.max():.3f}]"
        line = f"{status} {name:26s} {r.checked - r.failed}/{r.checked} ok{extra}"
        if not r.passed:
            line += f"; first: {log_text(r.examples[0])}"
        out.append(line)
    out.extend(f"WARN {w}" for w in res.warnings)
    out.append(res.summary_line())
    return out


def _check_camera(root: Path, rep: Report, max_pixels: int = bop_io.MAX_PIXELS) -> dict | None:
    cam_path = root / "camera.json"
    if not cam_path.is_file():
        rep["structure.files"].fail(f"{cam_path}: missing")
        return None
    try:
        cam_global = read_json(cam_path)
    except BopFormatError as e:
        rep["schema.camera"].fail(str(e))
        return None
    need = ("cx", "cy", "fx", "fy", "width", "height", "depth_scale")
    bad = [k for k in need if not _num_list([cam_global.get(k)], 1)] if isinstance(cam_global, dict) else need
    if bad:
        rep["schema.camera"].fail(f"{cam_path}: missing, non-numeric or not finite {list(bad)}")
        return None
    # image size: whole pixels, at least one; focal lengths and depth_scale: positive
    bad = [
        f"{k} = {cam_global[k]!r}"
        for k in ("width", "height")
        if float(cam_global[k]) != int(cam_global[k]) or int(cam_global[k]) < 1
    ]
    bad += [f"{k} = {cam_global[k]!r}" for k in ("fx", "fy", "depth_scale") if cam_global[k] <= 0]
    if bad:
        rep["schema.camera"].fail(
            f"{cam_path}: out of range: {', '.join(bad)} (width and height are whole pixels"
            " >= 1; fx, fy and depth_scale are positive)"
        )
        return None
    w, h = int(cam_global["width"]), int(cam_global["height"])
    if w * h > max_pixels:
        rep["schema.camera"].fail(
            f"{cam_path}: width x height = {w}x{h} ({w * h / 1e6:.1f} Mpx) is more than the "
            f"{max_pixels / 1e6:g} Mpx allowed (raise it with --max-pixels)"
        )
        return None
    rep["schema.camera"].ok()
    return cam_global


def _models_info(root: Path, opts: ValidateOptions) -> dict:
    """models_info.json as check_models reads it ({} when missing or unreadable; check_models reports why)."""
    p = root / opts.models_sub / "models_info.json"
    try:
        info = read_json(p) if p.is_file() else {}
    except BopFormatError:
        return {}
    return (
        {k: v for k, v in info.items() if is_id(k) and isinstance(v, dict)} if isinstance(info, dict) else {}
    )


def _models_task(root: Path, opts: ValidateOptions) -> Report:
    rep = Report()
    check_models(root, rep, opts)
    return rep


# One context per worker process (set by the pool's initializer): the options and the model cache, so each
# process loads each PLY once. Only worker processes write it.
_WORKER: dict = {}


def _worker_init(
    root: str, opts: ValidateOptions, info: dict, cam_global: dict | None, sampling: tuple
) -> None:
    from .pool_signals import worker_ignores_sigint

    worker_ignores_sigint()  # Ctrl-C is the parent's: it stops the workers and returns (see bop/pool_signals.py)
    _WORKER.update(
        opts=opts, info=info, cam=cam_global, models=_Models(Path(root), opts.models_sub), sampling=sampling
    )


def _images_task(sd: str, ids: list[int]) -> tuple[Report, int]:
    w = _WORKER
    rep = Report()
    files = _read_scene_files(Path(sd), Report())  # read (and reported) once by the parent already
    return rep, _validate_images(
        Path(sd), ids, files, rep, w["opts"], w["info"], w["models"], w["cam"], w["sampling"]
    )


def _results_or_signal(futs: list, sigs, poll: float = 0.1) -> list | None:
    """The futures' results in order, or None as soon as ``sigs`` recorded a signal (seen within ``poll``
    seconds: the handler only sets a flag, so the wait is not interrupted by it). A worker's error is raised."""
    from concurrent.futures import wait

    out = []
    for f in futs:
        while not wait([f], timeout=poll).done:
            if sigs.caught is not None:
                return None
        if sigs.caught is not None:
            return None
        out.append(f.result())
    return out


def _terminate(ex) -> None:
    """Stop a ProcessPoolExecutor's workers at once (their running chunks are dropped)."""
    if hasattr(ex, "terminate_workers"):  # Python 3.14+
        ex.terminate_workers()
        return
    procs = list((getattr(ex, "_processes", None) or {}).values())  # before shutdown() forgets them
    manager = getattr(ex, "_executor_manager_thread", None)  # the same
    for proc in procs:
        proc.terminate()
    ex.shutdown(wait=False, cancel_futures=True)
    # Let the pool's manager thread finish its teardown (it joins the dead workers and closes its wake-up
    # pipe). Left running, it can close that pipe while the executor's exit hook (``_python_exit``, run
    # as the interpreter exits) writes to it: Python 3.11 checks "closed" and writes without a lock, and
    # prints "Exception ignored ... OSError: [Errno 9] Bad file descriptor" under the interrupt message.
    if manager is not None and manager.is_alive():
        manager.join(timeout=5.0)


def run_validation(root: Path, opts: ValidateOptions | None = None, workers: int = 1) -> Validation:
    """Check the dataset; ``workers`` > 1 spreads the models check and chunks of images over that many
    processes. Parts are merged in dataset order, so the report is the same for any number of workers."""
    opts = opts or ValidateOptions()
    root = Path(root)
    if not root.is_dir():
        raise BopFormatError(f"{root}: dataset folder does not exist")
    if not (0.0 < opts.sample <= 1.0):
        raise UserError(f"--sample must be a fraction in (0, 1], got {opts.sample}")
    if workers < 1:
        raise UserError(f"--workers must be at least 1, got {workers}")
    check_dataset(root, opts.split, opts.models_sub)  # nothing outside the dataset is read (bop/paths.py)
    t0 = time.perf_counter()
    ds_rep = Report()
    cam_global = _check_camera(root, ds_rep, opts.max_pixels)
    info = _models_info(root, opts)
    scenes_err: str | None
    try:
        scenes, misnamed = bop_io.list_scene_dirs(root, opts.split)
    except BopFormatError as e:
        scenes_err, scenes, misnamed = str(e), [], []
    else:
        scenes_err = None
    if opts.scenes:
        want = set(opts.scenes)
        missing = sorted(want - {int(s.name) for s in scenes})
        if missing:  # checking nothing must not pass
            raise BopFormatError(f"--scenes: scene(s) {missing[:10]} not found in {root / opts.split}")
        scenes = [s for s in scenes if int(s.name) in want]
    # scene-level checks here (cheap: JSON and folder listings), images in chunks
    plans = []
    n_total = 0
    for sd in scenes:
        check_interrupted()
        srep = Report()
        files = _read_scene_files(sd, srep)
        ids = _scene_checks(sd, srep, opts, files)
        n_total += len(ids)
        ids = sample_ids(ids, opts.sample, opts.seed, int(sd.name))
        plans.append((sd, srep, files, ids))
    models = _Models(root, opts.models_sub)
    conv, sampling, warnings = _pixel_convention(plans, models, cam_global, opts, ds_rep)
    if workers == 1:
        models_rep = _models_task(root, opts)
        image_parts = []
        for sd, _, files, ids in plans:
            r = Report()
            image_parts.append(
                [(r, _validate_images(sd, ids, files, r, opts, info, models, cam_global, sampling))]
            )
    else:
        import multiprocessing
        from concurrent.futures import Future, ProcessPoolExecutor

        from .pool_signals import DeferredSignals, sigint_blocked

        check_interrupted()  # one that came (and was swallowed) before: not into the pool's record
        chunk = 8
        ctx = multiprocessing.get_context("spawn")  # no fork of a threaded parent; the same on every OS
        ex = None
        stopped = False
        sigs = (
            DeferredSignals()
        )  # until the pool is stopped, Ctrl-C and SIGTERM are only recorded (see there)
        with sigs:
            try:
                with (
                    sigint_blocked()
                ):  # every worker (submit starts them on demand) starts with SIGINT blocked
                    ex = ProcessPoolExecutor(
                        workers,
                        mp_context=ctx,
                        initializer=_worker_init,
                        initargs=(str(root), opts, info, cam_global, sampling),
                    )
                    futs: list[Future] = [ex.submit(_models_task, root, opts)]
                    n_chunks = [0] * len(plans)
                    for k, (sd, _, _, ids) in enumerate(plans):
                        for i in range(0, len(ids), chunk):
                            futs.append(ex.submit(_images_task, str(sd), ids[i : i + chunk]))
                            n_chunks[k] += 1
                results = _results_or_signal(futs, sigs)
            except BaseException:  # a worker's error or a killed worker: stop the workers now
                if ex is not None:
                    _terminate(ex)
                    stopped = True
                if sigs.caught is None:
                    raise
                # else: the workers died of the same signal (a SIGTERM to the group); the signal is raised below
            if sigs.caught is not None and ex is not None and not stopped:
                _terminate(ex)  # the one place where a signal stops the run: the workers first, ...
                stopped = True
        if sigs.caught is not None:  # ... then, with the handlers restored, the signal itself
            if ex is not None and not stopped:  # (it came as the handlers were restored)
                _terminate(ex)
            sigs.raise_caught()  # KeyboardInterrupt (the CLI exits 130), the CLI's SIGTERM exception (143)
        assert ex is not None and results is not None  # else an error or a signal was raised above
        ex.shutdown()
        models_rep, rest = results[0], iter(results[1:])
        image_parts = [[next(rest) for _ in range(n)] for n in n_chunks]
    # dataset order: camera, models, the split listing, then each scene (its files, then its images)
    ds_rep.merge(models_rep)
    for p in misnamed:  # as every other command refuses them: by name (and not silently skipped)
        ds_rep["structure.files"].fail(bop_io.misnamed_scene(p))
    if scenes_err:
        ds_rep["structure.files"].fail(scenes_err)
    elif not scenes:
        ds_rep["structure.files"].fail(f"{root / opts.split}: no scene folders ({{scene_id:06d}}/) to check")
    parts = {DATASET_PART: ds_rep}
    total = Report()
    total.merge(ds_rep)
    n_img = n_inst = 0
    for (sd, srep, _, ids), chunks in zip(plans, image_parts, strict=True):
        for r, n in chunks:
            srep.merge(r)
            n_inst += n
        n_img += len(ids)
        _conclude_pixel_convention(srep)  # per scene: "consistently half a pixel off" is judged per scene
        parts[sd.name] = srep
        total.merge(srep)
    return Validation(
        root=root,
        opts=opts,
        report=total,
        parts=parts,
        scenes=len(scenes),
        images=n_img,
        images_total=n_total,
        instances=n_inst,
        seconds=time.perf_counter() - t0,
        pixel_convention=conv,
        warnings=warnings,
    )


def _pixel_convention(plans, models: _Models, cam_global: dict | None, opts: ValidateOptions, ds_rep: Report):
    """The dataset's mask sampling convention (bop/pixel_convention.py): (it, the offsets the checks sample
    the masks' and the depth's pixels at, warnings). A named tool's convention is a warning, and the checks
    use it; with ``--strict-pixels`` it fails geometry.pixel_convention and the checks keep bop_toolkit's.
    Masks half a pixel off fail geometry.pixel_convention at any setting."""
    from .pixel_convention import estimate

    W = H = None
    if cam_global is not None:
        W, H = int(cam_global["width"]), int(cam_global["height"])
    conv = estimate(
        [(sd, files, ids) for sd, _, files, ids in plans], models, W, H, opts.min_iou, opts.min_px
    )
    if conv.is_bop:
        return conv, (BOP_OFFSET, BOP_OFFSET), []
    if not conv.accepted:  # half a pixel off: an error at any setting
        ds_rep["geometry.pixel_convention"].fail(conv.message())
        return conv, (BOP_OFFSET, BOP_OFFSET), []
    if opts.strict_pixels:
        ds_rep["geometry.pixel_convention"].fail(
            f"{conv.message()}; --strict-pixels accepts bop_toolkit's "
            "convention only (the masks are checked under it)"
        )
        return conv, (BOP_OFFSET, BOP_OFFSET), []
    return (
        conv,
        (conv.offset, conv.depth_offset),
        [
            f"geometry.pixel_convention: {conv.message()}; masks, pixel counts, boxes and depth are checked under it "
            "(--strict-pixels fails on it)"
        ],
    )


def _read_scene_files(sd: Path, rep: Report) -> dict:
    files = {}
    for fname in ("scene_gt.json", "scene_gt_info.json", "scene_camera.json"):
        p = sd / fname
        if not p.is_file():
            rep["structure.files"].fail(f"{p}: missing")
            continue
        try:
            d = read_json(p)
        except BopFormatError as e:
            rep["structure.files"].fail(str(e))
            continue
        if not isinstance(d, dict):
            rep["structure.files"].fail(f"{p}: must be an object keyed by image id, got {type(d).__name__}")
            continue
        files[fname] = d
        rep["structure.files"].ok()
    return files


def _scene_checks(sd: Path, rep: Report, opts: ValidateOptions, files: dict) -> list[int]:
    """Image ids and mask names of one scene; returns the ids of the images to check."""
    gt_all = files.get("scene_gt.json")
    cam_all = files.get("scene_camera.json")
    if gt_all is None or cam_all is None:
        return []
    for fname, d in files.items():  # first: keys that are no image id (ASCII digits), by file
        bad_keys = [k for k in d if not is_id(k)]
        if bad_keys:
            rep["schema.image_ids"].fail(
                f"{sd / fname}: keys must be image ids as strings of ASCII digits, got {bad_keys[:3]}"
            )
    keysets = {k: set(v) for k, v in files.items()}
    if len({frozenset(s) for s in keysets.values()}) > 1:
        rep["schema.image_ids"].fail(
            f"{sd}: image ids differ between " + ", ".join(f"{k} ({len(s)})" for k, s in keysets.items())
        )
    else:
        rep["schema.image_ids"].ok()
    ids = sorted(int(k) for k in gt_all if is_id(k))
    if opts.max_images:
        ids = ids[: opts.max_images]
    # mask names: expected vs present
    expected: dict[str, set[str]] = {"mask": set(), "mask_visib": set()}
    for k in gt_all:
        if is_id(k) and isinstance(gt_all[k], list):
            for i in range(len(gt_all[k])):
                for kind in expected:
                    expected[kind].add(f"{int(k):06d}_{i:06d}.png")
    for kind, exp in expected.items():
        if not (sd / kind).is_dir():
            if exp:
                rep["structure.files"].fail(f"{sd / kind}: folder missing")
            continue
        present = _images_of(sd, kind)
        stray = sorted(present - exp)
        missing = sorted(exp - present)
        badname = [s for s in stray if not _MASK_RE.match(s)]
        if stray:
            rep["structure.mask_names"].fail(
                f"{sd / kind}: {len(stray)} unexpected file(s), e.g. {stray[:3]}"
                + (f" (bad names {badname[:2]})" if badname else "")
            )
        if missing:
            rep["structure.mask_names"].fail(
                f"{sd / kind}: {len(missing)} missing mask(s), e.g. {missing[:3]}"
            )
        if not stray and not missing:
            rep["structure.mask_names"].ok(len(exp))
    return ids


def _validate_images(
    sd: Path,
    ids: list[int],
    files: dict,
    rep: Report,
    opts: ValidateOptions,
    info: dict,
    models: _Models,
    cam_global: dict | None,
    sampling: tuple = (BOP_OFFSET, BOP_OFFSET),
) -> int:
    gt_all, info_all, cam_all = (
        files.get(k) for k in ("scene_gt.json", "scene_gt_info.json", "scene_camera.json")
    )
    if gt_all is None or cam_all is None:
        return 0
    n_inst = 0
    for im in ids:
        check_interrupted()  # a Ctrl-C that some import or finalizer swallowed stops the run here
        n_inst += _validate_image(
            sd, im, gt_all, info_all, cam_all, rep, opts, info, models, cam_global, sampling
        )
    return n_inst


def _validate_scene(
    sd: Path, rep: Report, opts: ValidateOptions, info: dict, models: _Models, cam_global: dict | None
) -> tuple[int, int]:
    """One scene in this process (scene-level checks, then its images)."""
    files = _read_scene_files(sd, rep)
    ids = _scene_checks(sd, rep, opts, files)
    return len(ids), _validate_images(sd, ids, files, rep, opts, info, models, cam_global)


def _validate_image(
    sd, im, gt_all, info_all, cam_all, rep, opts, info, models, cam_global, sampling=(BOP_OFFSET, BOP_OFFSET)
) -> int:
    key = str(im)
    where_cam = f"{sd / 'scene_camera.json'} [{key}]"
    cam = cam_all.get(key)
    if not isinstance(cam, dict):
        rep["schema.image_ids"].fail(f"{where_cam}: entry missing")
        return 0
    if not _check_K(cam.get("cam_K"), where_cam, rep):
        return 0
    ds: Any = cam.get("depth_scale")  # a JSON value: a number once _num_list passes
    if not _num_list([ds], 1) or ds <= 0:
        rep["schema.depth_scale"].fail(f"{where_cam}.depth_scale: missing or not positive ({ds!r})")
        ds = None
    else:
        rep["schema.depth_scale"].ok()
    K = K_from_cam(cam)
    # the model rendered as the masks and the depth image sample their pixels (bop_toolkit's: K itself)
    K_masks = K if sampling[0] == BOP_OFFSET else offset_K(K, sampling[0])
    K_depth = K if sampling[1] == BOP_OFFSET else offset_K(K, sampling[1])
    W = H = 0  # 0: not known yet (both are set together: from camera.json, else from the RGB image)
    if cam_global is not None:
        W, H = int(cam_global.get("width", 0)), int(cam_global.get("height", 0))

    rgb_p = find_image(sd, "rgb", im) or find_image(sd, "gray", im)
    if rgb_p is None:
        rep["structure.files"].fail(f"{sd / 'rgb'}/{im:06d}.(png|jpg): missing")
    else:
        try:  # the header's size is checked against camera.json before the pixels are decoded
            rgb = read_image(rgb_p, size=(W, H) if W else None, max_pixels=opts.max_pixels)
        except BopFormatError as err:
            rep["image.rgb"].fail(str(err))
            if not (W and isinstance(err, bop_io.ImageSizeError)):
                return 0
        else:
            rep["image.rgb"].ok()
            if not W:
                H, W = rgb.shape[:2]
    depth_mm = None
    dp = find_image(sd, "depth", im)
    if dp is None:
        if (sd / "depth").is_dir():
            rep["structure.files"].fail(f"{sd / 'depth'}/{im:06d}.png: missing")
    else:
        try:
            d = read_image(
                dp,
                size=(W, H) if W else None,
                max_pixels=opts.max_pixels,
                what="camera.json" if cam_global is not None else "the RGB image",
            )
        except BopFormatError as err:
            rep["image.depth"].fail(str(err))
            d = np.zeros((0, 0), np.uint8)
        if d.size == 0:
            pass
        elif d.ndim != 2 or d.dtype != np.uint16:
            rep["image.depth"].fail(
                f"{dp}: must be single-channel uint16, got {d.dtype} with shape {d.shape}"
            )
        elif W and d.shape != (H, W):
            rep["image.depth"].fail(f"{dp}: size {d.shape[1]}x{d.shape[0]}, expected {W}x{H}")
        else:
            rep["image.depth"].ok()
            if ds is not None:
                depth_mm = d.astype(np.float64) * ds
    if not W:
        return 0

    gts = gt_all.get(key)
    where_gt = f"{sd / 'scene_gt.json'} [{key}]"
    if not isinstance(gts, list):
        rep["schema.scene_gt"].fail(f"{where_gt}: must be a list of ground truths")
        return 0
    infos = info_all.get(key) if isinstance(info_all, dict) else None
    where_info = f"{sd / 'scene_gt_info.json'} [{key}]"
    if info_all is not None:
        if not isinstance(infos, list) or len(infos) != len(gts):
            rep["schema.scene_gt_info"].fail(
                f"{where_info}: must list one entry per ground truth ({len(gts)})"
            )
            infos = None
    dist_scene = depth_to_dist(depth_mm, K) if depth_mm is not None else None
    n = 0
    pending = []
    for gi, gt in enumerate(gts):
        w = f"{where_gt}[{gi}]"
        if not (
            isinstance(gt, dict)
            and isinstance(gt.get("obj_id"), int)
            and _num_list(gt.get("cam_R_m2c"), 9)
            and _num_list(gt.get("cam_t_m2c"), 3)
        ):
            rep["schema.scene_gt"].fail(
                f"{w}: needs obj_id (int), cam_R_m2c (9 numbers), cam_t_m2c (3 numbers)"
            )
            continue
        if info and str(gt["obj_id"]) not in info:
            rep["schema.scene_gt"].fail(f"{w}.obj_id: {gt['obj_id']} is not in models_info.json")
            continue
        rep["schema.scene_gt"].ok()
        R, t = pose_from_gt(gt)
        ortho = np.abs(R.T @ R - np.eye(3)).max()
        det = np.linalg.det(R)
        if ortho > 1e-4 or abs(det - 1) > 1e-4:
            rep["schema.rotation"].fail(
                f"{w}.cam_R_m2c: not a rotation (|R^T R - I| = {ortho:.2e}, det = {det:.4f})"
            )
            continue
        rep["schema.rotation"].ok()
        diam = info.get(str(gt["obj_id"]), {}).get("diameter", 0) if info else 0.0
        diam = float(diam) if _num_list([diam], 1) else 0.0  # a bad diameter is models.info's to report
        if t[2] <= 0:
            rep["schema.translation_units"].fail(f"{w}.cam_t_m2c: z = {t[2]:.4f} is behind the camera")
            continue
        if t[2] < 10.0 or (diam > 0 and t[2] < 0.5 * diam and np.linalg.norm(t) < 10.0):
            rep["schema.translation_units"].fail(
                f"{w}.cam_t_m2c: {t.tolist()} looks like metres; BOP uses mm"
            )
            continue
        rep["schema.translation_units"].ok()
        gi_info = None
        if infos is not None:
            e = infos[gi]
            need_box = ("bbox_obj", "bbox_visib")
            need_int = ("px_count_all", "px_count_valid", "px_count_visib")
            if (
                not isinstance(e, dict)
                or any(
                    not (
                        isinstance(e.get(k), list)
                        and len(e[k]) == 4
                        and all(isinstance(x, int) for x in e[k])
                    )
                    for k in need_box
                )
                or any(not isinstance(e.get(k), int) for k in need_int)
                or not isinstance(e.get("visib_fract"), (int, float))
            ):
                rep["schema.scene_gt_info"].fail(
                    f"{where_info}[{gi}]: needs bbox_obj, bbox_visib (4 ints), "
                    "px_count_all/valid/visib (int), visib_fract (number)"
                )
            else:
                rep["schema.scene_gt_info"].ok()
                gi_info = e
        try:
            v, f = models.get(gt["obj_id"])
        except BopFormatError as err:
            rep["models.files"].fail(str(err))
            continue
        n += 1
        pending.append((gi, Silhouette(v, f, R, t, K_masks, W, H), gi_info, (v, f, R, t)))
    # the front-most ground-truth surface per pixel: the depth check compares only pixels where this object
    # is in front of the other annotated ones (BOP's delta test lets a pixel count as visible up to delta
    # behind another object, where the depth image shows that other object)
    depths = [sil.in_image() for _, sil, _, _ in pending]
    front = _front(depths)
    # the depth image may follow another convention than the masks (a tool's renderers): its check renders by it
    same = K_depth is K_masks or np.array_equal(K_depth, K_masks)
    depths_d = depths if same else [Silhouette(*geo, K_depth, W, H).in_image() for _, _, _, geo in pending]
    front_d = front if same else _front(depths_d)
    for (gi, sil, gi_info, geo), d, dd in zip(pending, depths, depths_d, strict=True):
        _check_instance(
            sd, im, gi, sil, d, front, K, W, H, depth_mm, dist_scene, gi_info, rep, opts, geo, (dd, front_d)
        )
    return n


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


def _check_instance(
    sd, im, gi, sil, depth_obj, front, K, W, H, depth_mm, dist_scene, e, rep, opts, geo, depth_ref
):
    tag = f"{sd.name}/{im:06d}_{gi:06d}"
    mask_r = depth_obj > 0
    m_file = _read_mask(mask_path(sd, "mask", im, gi), W, H, rep)
    mv_file = _read_mask(mask_path(sd, "mask_visib", im, gi), W, H, rep)
    if m_file is not None and max(mask_r.sum(), m_file.sum()) >= opts.min_px:
        iou = _iou(mask_r, m_file)
        rep["geometry.mask_iou"].values.append(iou)
        if iou < opts.min_iou:
            rep["geometry.mask_iou"].fail(
                f"{tag}: IoU {iou:.3f} < {opts.min_iou} between the model at its pose and mask/"
            )
            alt = _integer_centre_iou(*geo, K, W, H, m_file)
            if alt >= opts.min_iou and alt > iou + 0.01:
                rep.integer_centre_hits.append(f"{tag} (IoU {iou:.3f}, with integer pixel centres {alt:.3f})")
        else:
            rep["geometry.mask_iou"].ok()
    vis = None
    if dist_scene is not None:
        dist_obj = depth_to_dist(depth_obj, K)
        vis = visible_mask(dist_obj, dist_scene, opts.delta)
        if mv_file is not None and max(vis.sum(), mv_file.sum()) >= opts.min_px:
            iou = _iou(vis, mv_file)
            rep["geometry.mask_visib_iou"].values.append(iou)
            if iou < opts.min_iou:
                rep["geometry.mask_visib_iou"].fail(
                    f"{tag}: IoU {iou:.3f} < {opts.min_iou} between mask_visib/ and BOP's delta test "
                    f"(delta {opts.delta} mm); a z-buffer segmentation or a wrong depth fails here"
                )
            else:
                rep["geometry.mask_visib_iou"].ok()
        # depth at the mask: where the file says the object is visible (fall back to the recomputation)
        d_ref, front_ref = depth_ref
        sel = (mv_file if mv_file is not None else vis) & (d_ref > 0) & (depth_mm > 0) & (d_ref <= front_ref)
        if sel.sum() >= 20:
            err = float(np.median(np.abs(depth_mm[sel] - d_ref[sel])))
            rep["geometry.depth_error"].values.append(err)
            if err > opts.max_depth_err_mm:
                rep["geometry.depth_error"].fail(
                    f"{tag}: median depth error {err:.2f} mm > "
                    f"{opts.max_depth_err_mm} mm (wrong depth_scale or pose?)"
                )
            else:
                rep["geometry.depth_error"].ok()
    if e is not None and vis is not None:
        px_all = sil.px_count_all
        px_visib = int(vis.sum())
        px_valid = int(np.count_nonzero(mask_r & (depth_mm > 0)))
        bad = []
        for k, want in (("px_count_all", px_all), ("px_count_valid", px_valid), ("px_count_visib", px_visib)):
            if abs(e[k] - want) > max(opts.px_tol_frac * want, opts.px_tol_abs):
                bad.append(f"{k} {e[k]} vs {want}")
        fr = px_visib / px_all if px_all else 0.0
        if abs(e["visib_fract"] - fr) > opts.fract_tol:
            bad.append(f"visib_fract {e['visib_fract']:.3f} vs {fr:.3f}")
        if bad:
            rep["geometry.gt_info"].fail(f"{tag}: " + "; ".join(bad))
        else:
            rep["geometry.gt_info"].ok()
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
            rep["geometry.bbox"].fail(f"{tag}: " + "; ".join(bad))
        else:
            rep["geometry.bbox"].ok()
