"""The generator's main loop: output folder, models, scenes, views, BOP files; resumable and deterministic.

Each scene is rendered into ``{split}/.{scene:06d}.partial/`` and renamed to ``{scene:06d}/`` only when
every view is written, so a folder with a plain scene name is always complete. Inside the partial folder
each finished view leaves ``views/{im:06d}.json``; a re-run rebuilds the (deterministic) scene and renders
only the views that are missing.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from bop import io as bop_io
from bop.annotate import annotate_instance, mask_png
from bop.errors import UserError
from bop.raster import Silhouette, depth_to_dist, render_depth

from .camera_sampling import NoViewError, SceneObject, sample_views, w2c_to_blender_cam
from .config import Config, load_config
from .dataset_format import FORMAT_VERSION, check_format
from .scene_spec import model_table, sample_scene
from .stats import EXTRA_FILE

MANIFEST = "strawberry_synth.json"
_VIEW_DELAY = float(os.environ.get("STRAWBERRY_SYNTH_VIEW_DELAY_S", "0") or 0)
_TRACE = os.environ.get("STRAWBERRY_SYNTH_TRACE_RENDER") == "1"


class ModelCache:
    """Meshes per obj_id: full (as in the PLYs, mm), low-poly (for camera checks) and Blender meshes."""

    def __init__(self, cfg: Config):
        self.cfg = cfg
        self.table = {m.obj_id: m for m in model_table(cfg)}
        self._full, self._eval, self._bpy, self._proxy = {}, {}, {}, {}

    def _entry(self, obj_id):
        if obj_id not in self.table:
            raise UserError(f"obj_id {obj_id} is not in the model table ({sorted(self.table)})")
        return self.table[obj_id]

    def _build(self, obj_id, res):
        from models.export import stored_mesh

        e = self._entry(obj_id)
        return stored_mesh(e.params, e.scale, res)

    def full(self, obj_id):
        from models.strawberry import FULL_RES

        if obj_id not in self._full:
            self._full[obj_id] = self._build(obj_id, FULL_RES)
        return self._full[obj_id]

    def low(self, obj_id):
        from models.strawberry import EVAL_RES

        if obj_id not in self._eval:
            self._eval[obj_id] = self._build(obj_id, EVAL_RES)
        return self._eval[obj_id]

    def proxy(self, obj_id):
        """The low-poly convex collision proxy (vertices mm, triangles) of the full mesh, built once."""
        from .proxies import convex_proxy

        if obj_id not in self._proxy:
            self._proxy[obj_id] = convex_proxy(self.full(obj_id).vertices)
        return self._proxy[obj_id]

    def blender_mesh(self, obj_id):
        """A bpy mesh shared by all instances of obj_id in the current .blend, and the body's z range (m)."""
        import bpy

        from models.blender import MM, mesh_data

        me = self._bpy.get(obj_id)
        try:
            alive = me is not None and me.name in bpy.data.meshes
        except ReferenceError:  # freed by the next scene's reset
            alive = False
        if not alive:
            m = self.full(obj_id)
            me = mesh_data(f"strawberry_{obj_id:06d}", m.vertices, m.faces, m.part, m.uv)
            for _ in range(3):
                me.materials.append(None)
            self._bpy[obj_id] = me
        zr = tuple(z * MM for z in self.full(obj_id).body_z_range_mm())
        return me, zr

    def radius_m(self, obj_id) -> float:
        v = self.low(obj_id).vertices
        return float(np.linalg.norm(v, axis=1).max()) * 1e-3


@dataclass
class Intrinsics:
    K: np.ndarray
    width: int
    height: int

    @classmethod
    def from_cfg(cls, cfg: Config):
        fx, fy, cx, cy = cfg.camera.intrinsics()
        return cls(np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1.0]]), cfg.camera.width, cfg.camera.height)


# ------------------------------------------------------------------------------------------------------------
# Output folder


def prepare_output(out: Path, cfg: Config, cache: ModelCache, log=print, scene_ids=()) -> None:
    out = Path(out)
    digest = cfg.digest()
    man_p = out / MANIFEST
    if out.exists() and any(out.iterdir()):
        if not man_p.is_file():
            raise UserError(f"{out}: folder exists, is not empty and is not a strawberry-synth dataset "
                            f"(no {MANIFEST}); choose another --out")
        man = json.loads(man_p.read_text())
        check_format(man, out)
        if man.get("config_digest") != digest:
            raise UserError(f"{out}: holds a dataset made with a different config (digest "
                            f"{man.get('config_digest')} vs {digest}); nothing was changed. Use the same config "
                            "and flags to resume, or choose another --out")
    out.mkdir(parents=True, exist_ok=True)
    from .merge import record_requested

    record_requested(out, scene_ids)  # before the manifest: a folder with a manifest always says what it owes
    if not man_p.is_file():
        bop_io.atomic_write_bytes(man_p, (json.dumps({
            "format_version": FORMAT_VERSION, "config_digest": digest,
            "config": cfg.model_dump(mode="json")}, indent=2) + "\n").encode())
    _ensure_models(out, cfg, cache, log)
    intr = Intrinsics.from_cfg(cfg)
    cam = {"cx": intr.K[0, 2], "cy": intr.K[1, 2], "fx": intr.K[0, 0], "fy": intr.K[1, 1], "width": intr.width,
           "height": intr.height, "depth_scale": cfg.dataset.depth_scale}
    bop_io.atomic_write_bytes(out / "camera.json", (json.dumps(cam, indent=2) + "\n").encode())


def _ensure_models(out: Path, cfg: Config, cache: ModelCache, log) -> None:
    from models.export import ModelEntry, write_models

    table = list(cache.table.values())
    need = [out / d / f"obj_{m.obj_id:06d}.ply" for m in table for d in ("models", "models_eval")]
    need += [out / "models" / "models_info.json", out / "models_eval" / "models_info.json"]
    if all(p.is_file() for p in need):
        return
    entries = [ModelEntry(m.obj_id, m.variant, m.params, cache.full(m.obj_id), cache.low(m.obj_id), m.scale,
                          m.variant_index) for m in table]
    write_models(out, entries, declare_symmetry=cfg.strawberries.symmetry, log=log)


def scene_dir(out: Path, cfg: Config, scene_id: int) -> Path:
    return Path(out) / cfg.dataset.split / f"{scene_id:06d}"


def is_complete(out: Path, cfg: Config, scene_id: int) -> bool:
    return scene_dir(out, cfg, scene_id).is_dir()


# ------------------------------------------------------------------------------------------------------------
# One scene


def _pose_m2c(R_w2c, t_w2c_m, M_world):
    R = R_w2c @ M_world[:3, :3]
    # re-orthonormalise (float32 matrices from Blender) so det(R) = +1 to full precision
    u, _, vt = np.linalg.svd(R)
    R = u @ vt
    t = (R_w2c @ M_world[:3, 3] + t_w2c_m) * 1000.0
    return R, t


def _visibility_fn(cache: ModelCache, spec: dict, settled: list, distractor_meshes: list, intr: Intrinsics,
                   delta: float, max_width: int = 160):
    """visib_fract of each strawberry for a camera, from a quick low-resolution rasterisation."""
    s = min(1.0, max_width / intr.width)
    w, h = max(8, int(round(intr.width * s))), max(8, int(round(intr.height * s)))
    K = intr.K.copy()
    K[0, 0] *= s
    K[1, 1] *= s
    K[0, 2] *= s  # the principal point is measured from the image's corner: it scales with the image
    K[1, 2] *= s
    nb = len(spec["strawberries"])
    geo = []
    for gi, b in enumerate(spec["strawberries"]):
        m = cache.low(b["obj_id"])
        geo.append((m.vertices, m.faces, settled[gi]))
    for di, tm in enumerate(distractor_meshes):
        geo.append((np.asarray(tm.vertices) * 1000.0, np.asarray(tm.faces), settled[nb + di]))

    def fn(R_w2c, t_w2c):
        depths, n_all = [], []
        for k, (v, f, M) in enumerate(geo):
            R, t = _pose_m2c(R_w2c, t_w2c, M)
            if k < nb:
                sil = Silhouette(v, f, R, t, K, w, h)
                n_all.append(sil.px_count_all)
                depths.append(sil.in_image())
            else:
                depths.append(render_depth(v, f, R, t, K, w, h))
        stack = np.stack([np.where(d > 0, d, np.inf) for d in depths])
        scene = stack.min(0)
        scene[~np.isfinite(scene)] = 0
        dscene = depth_to_dist(scene, K)
        out = []
        for k in range(nb):
            dobj = depth_to_dist(depths[k], K)
            vis = (dobj > 0) & ((dobj - dscene <= delta) | (dscene == 0))
            out.append(float(vis.sum() / n_all[k]) if n_all[k] else 0.0)
        return out

    return fn


def render_scene(cfg: Config, out: Path, scene_id: int, cache: ModelCache, on_view=None,
                 write_instance_ids: bool = False, quiet: bool = True, save_blend: Path | None = None) -> dict:
    """Render one scene into its partial folder, then publish it. Returns timings (seconds)."""
    import bpy
    from mathutils import Matrix

    from materials.palette import linear_to_srgb

    from .blender_render import quiet_stdout, read_exr_passes, set_camera_intrinsics, set_multilayer_exr
    from .scene_build import build_scene, settle

    final = scene_dir(out, cfg, scene_id)
    if final.is_dir():
        return {}
    part = final.parent / f".{final.name}.partial"
    (part / "views").mkdir(parents=True, exist_ok=True)
    from .interrupts import install

    install()  # again after bpy's import, in case it replaced the handlers
    for tmp in part.rglob(".*.tmp"):  # temporary files of a killed run (never renamed into place)
        tmp.unlink()
    oc = cfg.output
    write_instance_ids = write_instance_ids or oc.instance_id
    extra_dirs = [d for d, on in (("instance_id", write_instance_ids), ("depth_exr", oc.depth_exr),
                                  ("normals", oc.normals)) if on]
    for sub in ("rgb", "depth", "mask", "mask_visib", *extra_dirs):
        (part / sub).mkdir(exist_ok=True)
    intr = Intrinsics.from_cfg(cfg)
    W, H, K = intr.width, intr.height, intr.K
    ds = cfg.dataset
    tim = {"build": 0.0, "physics": 0.0, "cameras": 0.0, "render": 0.0, "annotate": 0.0, "write": 0.0}
    for attempt in range(cfg.camera.scene_retries + 1):
        spec = sample_scene(cfg, scene_id, attempt)
        built = build_scene(spec, cfg, cache)
        settled = settle(built, cfg)
        tim["build"] += built.timings["build"]
        tim["physics"] += built.timings["physics"]
        t0 = time.perf_counter()
        nb = len(spec["strawberries"])
        objects = [SceneObject(settled[i][:3, 3], cache.radius_m(b["obj_id"]), True)
                   for i, b in enumerate(spec["strawberries"])]
        objects += [SceneObject(settled[nb + i][:3, 3], float(np.linalg.norm(tm.vertices, axis=1).max()), False)
                    for i, tm in enumerate(built.distractor_meshes)]
        vis_fn = _visibility_fn(cache, spec, settled, built.distractor_meshes, intr, ds.delta_mm)
        try:
            views = sample_views(np.random.default_rng(spec["camera_seed"]), cfg.camera, ds.views_per_scene,
                                 objects, vis_fn)
        except NoViewError as e:
            tim["cameras"] += time.perf_counter() - t0
            if attempt == cfg.camera.scene_retries:
                raise UserError(f"scene {scene_id}: {e} (also after {attempt} new drops of the scene, "
                                "camera.scene_retries)") from None
            print(f"scene {scene_id:06d}: no camera view qualifies ({str(e).split(';')[0]}); dropping the scene "
                  f"again (attempt {attempt + 1} of {cfg.camera.scene_retries})", file=sys.stderr, flush=True)
            continue
        tim["cameras"] += time.perf_counter() - t0
        break

    scene = bpy.context.scene
    cam = built.camera
    set_camera_intrinsics(cam, K, W, H)
    set_multilayer_exr(scene)
    scene.view_layers[0].use_pass_normal = cfg.output.normals
    if save_blend is not None:  # --save-blend: the built, settled scene, camera at its first view
        from .blender_render import save_blend_file

        save_blend_file(save_blend, cam, views[0] if views else None)
    for im, view in enumerate(views):
        vpath = part / "views" / f"{im:06d}.json"
        if vpath.is_file():
            continue
        t0 = time.perf_counter()
        cam.matrix_world = Matrix(w2c_to_blender_cam(view.R_w2c, view.t_w2c).tolist())
        exr = part / f".render_{im:06d}.exr"
        scene.render.filepath = str(exr)
        if _TRACE:  # for the interrupt tests: say when Cycles starts rendering
            print(f"render: scene {scene_id} view {im} start", file=sys.stderr, flush=True)
        with quiet_stdout(quiet):
            bpy.ops.render.render(write_still=True)
        tim["render"] += time.perf_counter() - t0
        t0 = time.perf_counter()
        if not exr.is_file():
            free = shutil.disk_usage(part).free
            raise UserError(f"{exr}: Cycles did not write its render (free space in {part.parent}: "
                            f"{free / 1e6:.0f} MB{'; the disk is full' if free < 50e6 else ''}); "
                            "free space and re-run the same command to continue")
        passes = read_exr_passes(exr)
        rgb_lin = np.stack([passes[f"ViewLayer.Combined.{c}"] for c in "RGB"], -1)
        rgb = np.round(linear_to_srgb(rgb_lin) * 255).astype(np.uint8)
        depth_m = passes["ViewLayer.Depth.Z"]
        depth_png = bop_io.depth_to_png(np.where(depth_m < 1e5, depth_m * 1000.0, 0), ds.depth_scale)
        depth_q = depth_png.astype(np.float64) * ds.depth_scale
        ext = "jpg" if ds.rgb_format == "jpg" else "png"
        if ext == "jpg":
            bop_io.write_jpg(part / "rgb" / f"{im:06d}.jpg", rgb, ds.jpg_quality)
        else:
            bop_io.write_png(part / "rgb" / f"{im:06d}.png", rgb)
        bop_io.write_png(part / "depth" / f"{im:06d}.png", depth_png)
        if extra_dirs:
            from .extra_outputs import write_view_extras

            write_view_extras(part, im, passes, np.where(depth_m < 1e5, depth_m * 1000.0, 0), view.R_w2c, oc,
                              write_instance_ids)
        exr.unlink()
        tw = time.perf_counter() - t0
        t0 = time.perf_counter()
        gts, infos, extras, masks = [], [], [], []
        for gi, b in enumerate(spec["strawberries"]):
            R, t = _pose_m2c(view.R_w2c, view.t_w2c, settled[gi])
            m = cache.full(b["obj_id"])
            ann = annotate_instance(m.vertices, m.faces, R, t, K, W, H, depth_q, ds.delta_mm)
            gts.append({"cam_R_m2c": R.ravel().tolist(), "cam_t_m2c": t.tolist(), "obj_id": int(b["obj_id"])})
            infos.append(ann.info)
            extras.append({"variant": b["variant"], "ripeness": b["ripeness"], "ripeness_stage": b["ripeness_stage"],
                           "scale": b["scale"], "instance_seed": b["instance_seed"]})
            masks.append((ann.mask, ann.mask_visib))
        tim["annotate"] += time.perf_counter() - t0
        t0 = time.perf_counter()
        for gi, (mk, mv) in enumerate(masks):
            bop_io.write_png(bop_io.mask_path(part, "mask", im, gi), mask_png(mk))
            bop_io.write_png(bop_io.mask_path(part, "mask_visib", im, gi), mask_png(mv))
        cam_entry = {"cam_K": K.ravel().tolist(), "depth_scale": ds.depth_scale,
                     "cam_R_w2c": view.R_w2c.ravel().tolist(), "cam_t_w2c": (view.t_w2c * 1000.0).tolist()}
        bop_io.atomic_write_bytes(vpath, json.dumps({"gt": gts, "gt_info": infos, "camera": cam_entry,
                                                     "extra": extras}).encode())
        tim["write"] += tw + time.perf_counter() - t0
        if on_view:
            on_view(scene_id, im)
        if _VIEW_DELAY:  # fault-injection hook for the resume tests: widens the window for a kill
            time.sleep(_VIEW_DELAY)
    t0 = time.perf_counter()
    _publish(part, final, spec, settled, views, built.drop_matrices, tim)
    tim["write"] += time.perf_counter() - t0
    return tim


def _publish(part: Path, final: Path, spec, settled, views, drops, tim):
    gt, info, cam, extra = {}, {}, {}, {}
    for im in range(len(views)):
        v = json.loads((part / "views" / f"{im:06d}.json").read_text())
        gt[str(im)], info[str(im)], cam[str(im)], extra[str(im)] = v["gt"], v["gt_info"], v["camera"], v["extra"]
    bop_io.write_json(part / "scene_gt.json", gt)
    bop_io.write_json(part / "scene_gt_info.json", info)
    bop_io.write_json(part / "scene_camera.json", cam)
    bop_io.write_json(part / EXTRA_FILE, extra)
    log = dict(spec)
    log["settled_world"] = [np.asarray(M).tolist() for M in settled]
    log["drop_world"] = [np.asarray(M).tolist() for M in drops]
    log["views"] = [{"cam2world_blender": v.cam2world_blender.tolist(), "visib_fract_check": v.visib,
                     "tries": v.tries} for v in views]
    log["timings_s"] = tim
    bop_io.atomic_write_bytes(part / "scene_spec.json", (json.dumps(log, indent=1) + "\n").encode())
    shutil.rmtree(part / "views")
    part.rename(final)


# ------------------------------------------------------------------------------------------------------------
# Runs


def parse_scene_range(scenes: str | None, shard: str | None, default_n: int) -> range:
    try:
        if scenes is None:
            r = range(0, default_n)
        elif ":" in scenes:
            a, b = scenes.split(":")
            r = range(int(a), int(b))
        else:
            r = range(0, int(scenes))
    except ValueError:
        raise UserError(f"--scenes must be N or START:END, got {scenes!r}") from None
    if r.start < 0 or len(r) == 0:
        raise UserError(f"--scenes must give a non-empty range of scene ids >= 0, got {scenes!r}")
    if shard:
        try:
            i, n = (int(x) for x in shard.split("/"))
        except ValueError:
            raise UserError(f"--shard must be I/N, got {shard!r}") from None
        if not (n >= 1 and 0 <= i < n):
            raise UserError(f"--shard I/N needs 0 <= I < N, got {shard!r}")
        ids = list(r)
        lo, hi = len(ids) * i // n, len(ids) * (i + 1) // n
        r = range(r.start + lo, r.start + hi)
    return r


def generate(cfg: Config, out: Path, scene_ids: range, progress: bool = True, log=print,
             write_instance_ids: bool = False, progress_lines: bool | None = None,
             save_blend: Path | None = None) -> dict:
    out = Path(out)
    cache = ModelCache(cfg)
    from .interrupts import install

    install()
    with _untouched_on_failure(out, cfg, scene_ids):
        return _generate(cfg, out, scene_ids, cache, progress, log, write_instance_ids, progress_lines, save_blend)


@contextlib.contextmanager
def _untouched_on_failure(out: Path, cfg: Config, scene_ids):
    """Inputs are checked first; if the run still fails before any view is rendered, a folder that was empty
    (or absent) before is put back that way, so the corrected command can use it (nothing is locked)."""
    from .preflight import check_output_folder

    check_output_folder(out)
    fresh = not out.exists() or not any(out.iterdir())
    existed = out.exists()
    try:
        yield
    except Exception:
        split = out / cfg.dataset.split
        rendered = split.is_dir() and (any(p.name.isdigit() for p in split.iterdir())
                                       or any(split.glob(".*.partial/views/*.json")))
        if fresh and out.is_dir() and not rendered:
            from .merge import REQUESTED

            # only what a run creates before its first view (another process may share the folder)
            for name in (MANIFEST, REQUESTED, "camera.json", ".generate_config.json", "models", "models_eval",
                         cfg.dataset.split):
                p = out / name
                if p.is_dir() and not p.is_symlink():
                    shutil.rmtree(p)
                elif p.exists() or p.is_symlink():
                    p.unlink()
            if not existed and not any(out.iterdir()):
                out.rmdir()
        raise


def _generate(cfg: Config, out: Path, scene_ids: range, cache: ModelCache, progress: bool, log,
              write_instance_ids: bool, progress_lines: bool | None, save_blend: Path | None) -> dict:
    from .devices import resolve_device
    from .preflight import preflight

    resolve_device(cfg.render.device, log)  # a named GPU backend that is absent stops here, before any write
    preflight(cfg, cache, out)
    if os.environ.get(_WORKER_ENV) != "1":  # a --workers child: its siblings may be writing there right now
        _clear_stale_tmp(out)
    prepare_output(out, cfg, cache, log, scene_ids)
    split = out / cfg.dataset.split
    split.mkdir(exist_ok=True)
    todo = [s for s in scene_ids if not is_complete(out, cfg, s)]
    n_views = len(todo) * cfg.dataset.views_per_scene - count_done_views(out, cfg, todo)  # partials count
    if save_blend is not None and not todo:
        log(f"--save-blend {save_blend}: not written, every scene is complete (nothing is built)")
    log(f"generate: {len(scene_ids)} scenes ({len(scene_ids) - len(todo)} already complete), "
        f"{n_views} views to render at {cfg.camera.width}x{cfg.camera.height}, {cfg.render.samples} samples -> {out}")
    totals = {}
    t_start = time.perf_counter()
    bar = None
    if progress and n_views:
        from tqdm import tqdm

        bar = tqdm(total=n_views, unit="img", file=sys.stderr, dynamic_ncols=True, smoothing=0.1)
    done = [0]
    from .operators_view import ProgressLines

    # one line per finished view for farm logs; the CLI turns it on (--quiet, or stdout not a terminal)
    progress_lines = bool(progress_lines)
    lines = ProgressLines(n_views, enabled=progress_lines)

    def on_view(scene_id, im):
        done[0] += 1
        lines.view_done(scene_id, im)
        if bar is not None:
            el = time.perf_counter() - t_start
            bar.set_postfix_str(f"{60 * done[0] / max(el, 1e-9):.1f} img/min")
            bar.update(1)

    try:
        for s in todo:
            tim = render_scene(cfg, out, s, cache, on_view=on_view, write_instance_ids=write_instance_ids,
                               save_blend=save_blend)
            save_blend = None  # only the first scene built in this run
            for k, v in tim.items():
                totals[k] = totals.get(k, 0.0) + v
            if bar is not None:
                bar.update(0)
    finally:
        if bar is not None:
            bar.close()
    el = time.perf_counter() - t_start
    from bop.targets import is_test_split, write_test_targets

    if is_test_split(cfg.dataset.split):
        n19, _ = write_test_targets(out, cfg.dataset.split)
        log(f"generate: test targets for the scenes in {out} ({n19} BOP19 targets)")
    if done[0]:
        log(f"generate: {done[0]} images in {el:.1f} s ({60 * done[0] / el:.1f} images/min); "
            + ", ".join(f"{k} {v:.1f} s" for k, v in totals.items() if k != "physics_frames"))
    else:
        log("generate: nothing to do, every scene is complete")
    return {"images": done[0], "seconds": el, "timings": totals}


def count_done_views(out: Path, cfg: Config, scene_ids) -> int:
    n = 0
    for sid in scene_ids:
        d = scene_dir(out, cfg, sid)
        if d.is_dir():
            n += cfg.dataset.views_per_scene
        else:
            n += len(list((d.parent / f".{d.name}.partial" / "views").glob("*.json")))
    return n


_WORKER_ENV = "STRAWBERRY_SYNTH_WORKER"


def _clear_stale_tmp(out: Path) -> None:
    """Temporary files of a killed run (atomic writes never renamed) in the dataset's shared folders.

    Only where no other process of this run writes: the parent of --workers clears them before starting its
    workers, and the workers skip it (a sibling's atomic write in progress would otherwise be deleted)."""
    if (out / MANIFEST).is_file():  # ours
        for d in (out, out / "models", out / "models_eval"):
            for tmp in d.glob(".*.tmp"):
                tmp.unlink(missing_ok=True)


def generate_workers(cfg: Config, out: Path, scene_ids: range, workers: int, progress: bool = True,
                     log=print) -> int:
    """N processes (one bpy each), contiguous scene ranges, render threads split between them."""
    import subprocess

    out = Path(out)
    if len(scene_ids) == 0:  # an empty shard: nothing to render, nothing to start
        generate(cfg, out, scene_ids, progress=False, log=log)
        return 0
    from .preflight import preflight

    cache = ModelCache(cfg)
    preflight(cfg, cache, out)
    _clear_stale_tmp(out)  # before any worker starts (the workers leave the shared folders alone)
    prepare_output(out, cfg, cache, log, scene_ids)
    n = min(workers, len(scene_ids))
    threads = max(1, (os.cpu_count() or 2) // n) if not cfg.render.threads else max(1, cfg.render.threads // n)
    cfg_path = out / ".generate_config.json"
    bop_io.atomic_write_bytes(cfg_path, json.dumps(cfg.model_dump(mode="json")).encode())
    ids = list(scene_ids)
    procs = []
    for i in range(n):
        lo, hi = len(ids) * i // n, len(ids) * (i + 1) // n
        if lo == hi:
            continue
        cmd = [sys.executable, "-m", "generator", "generate", "--config", str(cfg_path), "--out", str(out),
               "--scenes", f"{ids[lo]}:{ids[hi - 1] + 1}", "--threads", str(threads), "--quiet"]
        procs.append(subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                                      env={**os.environ, _WORKER_ENV: "1"}))
    total = len(ids) * cfg.dataset.views_per_scene
    log(f"generate: {len(procs)} workers x {threads} render threads over scenes {ids[0]}..{ids[-1]}")
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=total, unit="img", file=sys.stderr, dynamic_ncols=True,
                   initial=count_done_views(out, cfg, ids))
    t0 = time.perf_counter()
    try:
        while any(p.poll() is None for p in procs):
            time.sleep(1.0)
            if bar is not None:
                bar.n = count_done_views(out, cfg, ids)
                bar.refresh()
    finally:
        for p in procs:  # interrupted: stop the workers too (each resumes on the next run)
            if p.poll() is None:
                p.terminate()
        for p in procs:
            p.wait()
        if bar is not None:
            bar.n = count_done_views(out, cfg, ids)
            bar.close()
    bad = [(p.returncode, p.stderr.read()[-1500:]) for p in procs if p.returncode != 0]
    if bad:
        raise UserError("a worker failed (re-run the same command to resume):\n" + bad[0][1])
    el = time.perf_counter() - t0
    log(f"generate: {total} images with {len(procs)} workers in {el:.1f} s ({60 * total / max(el, 1e-9):.1f} images/min)")
    return 0


def generate_from_args(a) -> int:
    from .cli import _parse_resolution

    ov = {}
    if a.views is not None:
        ov["dataset.views_per_scene"] = a.views
    if a.resolution:
        w, h = _parse_resolution(a.resolution)
        ov["camera.width"], ov["camera.height"] = w, h
    if a.samples is not None:
        ov["render.samples"] = a.samples
    if a.seed is not None:
        ov["seed"] = a.seed
    if getattr(a, "assets", None):
        ov["strawberries.assets"] = str(Path(a.assets).resolve())
    if getattr(a, "threads", 0):
        ov["render.threads"] = a.threads
    flags = {"dataset.views_per_scene": "--views", "camera.width": "--resolution", "camera.height": "--resolution",
             "render.samples": "--samples", "seed": "--seed", "strawberries.assets": "--assets",
             "render.threads": "--threads"}
    from .preflight import check_run_flags

    check_run_flags(a)
    cfg = load_config(a.config, ov, flags={k: v for k, v in flags.items() if k in ov})
    from .operators_view import apply_set_overrides, parse_set_args, plan, print_plan

    cfg = apply_set_overrides(cfg, parse_set_args(getattr(a, "set_", None)))
    ids = parse_scene_range(a.scenes, getattr(a, "shard", None), cfg.dataset.scenes)
    if getattr(a, "dry_run", False):
        print_plan(plan(cfg, Path(a.out), ids), cfg)
        return 0
    save_blend = getattr(a, "save_blend", None)
    if save_blend:
        save_blend = Path(save_blend)
        if save_blend.suffix != ".blend" or not save_blend.resolve().parent.is_dir():
            raise UserError(f"--save-blend {save_blend}: must be a .blend file in an existing folder")
    if getattr(a, "executor", "local") == "dask":
        from .executors import run_dask
        from .preflight import preflight

        preflight(cfg, ModelCache(cfg), Path(a.out))

        ok = run_dask(cfg, Path(a.out), ids, a.address, a.scenes_per_task, max(a.workers, 1))
        return 0 if ok else 1
    if getattr(a, "workers", 1) > 1:
        return generate_workers(cfg, Path(a.out), ids, a.workers, progress=not a.quiet)
    generate(cfg, Path(a.out), ids, progress=not a.quiet,
             write_instance_ids=getattr(a, "debug_instance_ids", False), save_blend=save_blend,
             progress_lines=a.quiet or not sys.stdout.isatty())
    return 0
