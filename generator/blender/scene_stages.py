"""The stages of one scene: prepare (sample, build, settle, choose views) -> render view -> annotate view ->
write view, then publish. ``render_scene`` runs them into the scene's partial folder; benchmarks call the
stages one by one.
"""

from __future__ import annotations

import json
import os
import shutil
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from bop import io as bop_io
from bop.annotate import annotate_instance, mask_png
from common.errors import UserError

from ..run.dataset_layout import (
    SCENE_CAMERA,
    SCENE_EXTRA,
    SCENE_GT,
    SCENE_GT_INFO,
    SCENE_SPEC,
    SENSOR_DEPTH_DIR,
    VIEW_DIRS,
    SceneFiles,
    partial_dir,
    scene_dir,
)
from ..spec.approach import ApproachPlan
from ..spec.camera_sampling import NoViewError, SceneObject, View, sample_views, w2c_to_blender_cam
from ..spec.config import Config
from ..spec.models import Intrinsics, ModelCache
from ..spec.part_classes import PART_LABEL_DIR
from ..spec.scene_spec import SceneSpec
from ..spec.scenes import sample_spec
from ..spec.view_optics import ViewOptics
from .visibility import pose_m2c, visibility_fn

_VIEW_DELAY = float(os.environ.get("STRAWBERRY_SYNTH_VIEW_DELAY_S", "0") or 0)
_TRACE = os.environ.get("STRAWBERRY_SYNTH_TRACE_RENDER") == "1"

TIMING_KEYS = ("build", "physics", "cameras", "render", "annotate", "write")


@dataclass
class PreparedScene:
    spec: SceneSpec
    built: object  # scene_build.BuiltScene, settled
    views: list  # camera_sampling.View
    timings: dict = field(default_factory=dict)
    optics: list[ViewOptics] | None = None  # one per view; None: the ideal pinhole camera
    approach: ApproachPlan | None = None  # the plan of a camera.trajectory: approach scene
    ir_rig: object | None = None  # stereo_ir.IrRig for camera.depth_noise: stereo (set by setup_camera)


def choose_views(cfg: Config, spec: SceneSpec, built, intr: Intrinsics) -> list[View]:
    """Camera views of a built scene with the sampler of its kind (raises NoViewError)."""
    rng = np.random.default_rng(spec.camera_seed)
    return _kind_views(rng, cfg, spec, built, intr)


def _kind_views(rng, cfg: Config, spec: SceneSpec, built, intr: Intrinsics) -> list[View]:
    """``cfg.dataset.views_per_scene`` views from the sampler of the scene's kind."""
    if spec.kind == "field":  # a harvesting robot's views from the aisle
        from ..spec.field_spec import sample_field_views
        from .field_build import make_visibility

        return sample_field_views(rng, cfg, spec, built, make_visibility(built, intr, cfg.dataset.delta_mm))
    # table_top: the shell around the dropped objects
    vis_fn = visibility_fn(built, intr, cfg.dataset.delta_mm)
    objects = [SceneObject(it.pose[:3, 3], it.radius_m, True) for it in built.strawberries]
    objects += [SceneObject(it.pose[:3, 3], it.radius_m, False) for it in built.distractors]
    return sample_views(rng, cfg.camera, cfg.dataset.views_per_scene, objects, vis_fn)


def prepare_scene(cfg: Config, scene_id: int, cache: ModelCache) -> PreparedScene:
    """Sample, build and settle the scene and choose its views; a drop with no qualifying view is dropped
    again (``camera.scene_retries`` deterministic attempts)."""
    from .scene_build import settle
    from .scenes import build_scene

    intr = Intrinsics.from_cfg(cfg)
    tim = dict.fromkeys(TIMING_KEYS, 0.0)
    for attempt in range(cfg.camera.scene_retries + 1):
        spec = sample_spec(cfg, scene_id, attempt, cache)
        built = build_scene(spec, cfg, cache)
        settle(built, cfg)
        tim["build"] += built.timings["build"]
        tim["physics"] += built.timings["physics"]
        t0 = time.perf_counter()
        try:
            views, optics, plan = _choose(cfg, spec, built, intr)
        except NoViewError as e:
            tim["cameras"] += time.perf_counter() - t0
            if attempt == cfg.camera.scene_retries:
                raise UserError(
                    f"scene {scene_id}: {e} (also after {attempt} new drops of the scene, "
                    "camera.scene_retries)"
                ) from None
            print(
                f"scene {scene_id:06d}: no camera view qualifies ({str(e).split(';')[0]}); dropping the scene "
                f"again (attempt {attempt + 1} of {cfg.camera.scene_retries})",
                file=sys.stderr,
                flush=True,
            )
            continue
        tim["cameras"] += time.perf_counter() - t0
        return PreparedScene(spec, built, views, tim, optics, plan)
    raise AssertionError("unreachable")


def _choose(
    cfg: Config, spec: SceneSpec, built, intr: Intrinsics
) -> tuple[list[View], list[ViewOptics] | None, ApproachPlan | None]:
    """The views, and with lens, motion, sensor or trajectory effects on, their optics and approach plan."""
    from ..spec.view_optics import any_optics

    if not any_optics(cfg.camera):
        return choose_views(cfg, spec, built, intr), None, None
    from .optics_views import optics_views

    return optics_views(cfg, spec, built, intr, _kind_views)


def setup_camera(cfg: Config, prepared: PreparedScene) -> None:
    """The built camera's intrinsics and the render outputs (multilayer EXR with the passes)."""
    import bpy

    from .render import set_camera_intrinsics, set_multilayer_exr

    intr = Intrinsics.from_cfg(cfg)
    set_camera_intrinsics(prepared.built.camera, intr.K, intr.width, intr.height)
    scene = bpy.context.scene
    set_multilayer_exr(scene)
    scene.view_layers[0].use_pass_normal = cfg.output.normals
    if cfg.camera.depth_noise == "stereo":
        from ..spec.sensors import preset
        from .stereo_ir import build_rig

        prepared.ir_rig = build_rig(preset(cfg.camera.sensor), prepared.spec.camera_seed)


@dataclass
class RenderedView:
    passes: dict  # the EXR's passes, float arrays
    rgb: np.ndarray  # uint8 sRGB (H, W, 3)
    depth_png: np.ndarray  # uint16, x depth_scale = mm
    depth_q: np.ndarray  # the depth as written (mm, quantised): what the annotation compares against
    depth_mm: np.ndarray  # unquantised, 0 where nothing was hit
    depth_sensor_png: np.ndarray | None = None  # camera.depth_noise: the device's depth, BOP encoding


def add_sensor_depth(
    cfg: Config, prepared: PreparedScene, im: int, rendered: RenderedView, exr_dir: Path, quiet: bool = True
) -> None:
    """``camera.depth_noise``: the sensor preset's depth of view ``im`` into ``rendered.depth_sensor_png``
    (nothing for ``none``). ``stereo`` renders the IR pair from the camera's current pose (the view's, as
    render_view left it) and matches it; ``analytic`` models it from the exact depth and colour. Either
    draws its noise (the imagers' or the model's) from a generator that is a child of the scene's camera
    seed and the view index, so a resumed run writes the same file."""
    if cfg.camera.depth_noise == "none":
        return
    from ..spec.sensors import preset

    dev = preset(cfg.camera.sensor)
    assert dev is not None  # the config refuses depth_noise without a sensor preset
    K = Intrinsics.from_cfg(cfg).K
    rng = np.random.default_rng(np.random.SeedSequence([prepared.spec.camera_seed, im, 47]))
    if cfg.camera.depth_noise == "stereo":
        from ..spec.stereo_depth import stereo_depth
        from .stereo_ir import render_pair

        left, right = render_pair(prepared.ir_rig, prepared.built.camera, exr_dir, read_render, quiet)
        depth = stereo_depth(left, right, K, dev, rng)
    else:
        from ..spec.depth_noise import ViewInputs, analytic_depth

        rgb_lin = np.stack([rendered.passes[f"ViewLayer.Combined.{c}"] for c in "RGB"], -1)
        depth = analytic_depth(ViewInputs(rendered.depth_mm, rgb_lin, K), dev, rng)
    rendered.depth_sensor_png = bop_io.depth_to_png(depth, cfg.dataset.depth_scale)


def render_view(
    cfg: Config,
    prepared: PreparedScene,
    view: View,
    exr: Path,
    quiet: bool = True,
    label: str = "",
    optics: ViewOptics | None = None,
) -> RenderedView:
    """One Cycles render of a view into ``exr`` (read, then deleted). ``optics`` (a ViewOptics): the view's
    lens, shutter and sensor; its RGB is rendered through them, its labels' passes from the sharp pinhole."""
    import bpy
    from mathutils import Matrix

    from materials.palette import linear_to_srgb

    from .render import quiet_stdout

    scene = bpy.context.scene
    prepared.built.camera.matrix_world = Matrix(w2c_to_blender_cam(view.R_w2c, view.t_w2c).tolist())
    if optics is not None:
        from .camera_effects import apply_view_optics

        intr = Intrinsics.from_cfg(cfg)
        apply_view_optics(scene, prepared.built.camera, optics, intr.K, intr.width, intr.height)
    scene.render.filepath = str(exr)
    if _TRACE:  # for the interrupt tests: say when Cycles starts rendering
        print(f"render: {label} start", file=sys.stderr, flush=True)
    with quiet_stdout(quiet):
        bpy.ops.render.render(write_still=True)
    passes = read_render(exr)
    exr.unlink()
    ds = cfg.dataset
    rgb_lin = np.stack([passes[f"ViewLayer.Combined.{c}"] for c in "RGB"], -1)
    if optics is not None:
        from ..spec.sensor_noise import apply_sensor
        from .camera_effects import sharp_label_passes

        rgb_lin = apply_sensor(rgb_lin, optics)
        if optics.blurs:  # labels from the sharp pinhole at mid-exposure
            passes = sharp_label_passes(scene, prepared.built.camera, optics, exr, read_render)
    rgb = np.round(linear_to_srgb(rgb_lin) * 255).astype(np.uint8)
    depth_m = passes["ViewLayer.Depth.Z"]
    depth_mm = np.where(depth_m < 1e5, depth_m * 1000.0, 0)
    depth_png = bop_io.depth_to_png(depth_mm, ds.depth_scale)
    return RenderedView(passes, rgb, depth_png, depth_png.astype(np.float64) * ds.depth_scale, depth_mm)


RENDER_PASSES = tuple(f"ViewLayer.Combined.{c}" for c in "RGB") + ("ViewLayer.Depth.Z",)


def read_render(exr: Path) -> dict:
    """The passes of Cycles' EXR, or a UserError naming it when Cycles did not write it completely (a full disk
    or a file-size limit: Cycles reports a failed write only in its log, so a truncated file is what is seen)."""
    from .render import read_exr_passes

    why = None
    if not exr.is_file():
        why = "did not write its render"
    else:
        try:
            passes = read_exr_passes(exr)
        except Exception as e:  # OpenEXR raises several kinds on a truncated or damaged file
            why = f"wrote an incomplete render ({type(e).__name__}: {str(e).splitlines()[0][:120] if str(e) else ''})"
        else:
            missing = [n for n in RENDER_PASSES if n not in passes]
            if not missing:
                return passes
            why = f"wrote an incomplete render (passes {missing} missing)"
    free = shutil.disk_usage(exr.parent).free
    raise UserError(
        f"{exr}: Cycles {why}; no space left on the disk or a file-size limit? (free space in "
        f"{exr.parent.parent}: {free / 1e6:.0f} MB{'; the disk is full' if free < 50e6 else ''}); "
        "what was already written is complete and kept: free space and re-run the same command to "
        "continue"
    )


@dataclass
class AnnotatedView:
    gt: list
    gt_info: list
    camera: dict
    extra: list
    masks: list  # (mask, mask_visib) per gt
    seen: list  # mask_seen per gt
    coords: np.ndarray | None = None  # output.object_coords: (H, W, 3) model-frame XYZ, mm
    parts: np.ndarray | None = None  # output.parts: (H, W) uint8 part class (generator/spec/part_classes.py)


def seen_fraction(mask: np.ndarray, ids: np.ndarray, own: int, px_count_all: int) -> float:
    """The share of an instance's whole silhouette (``px_count_all``, as visib_fract's: the part outside the image
    counts) where it is itself the nearest surface in the object-index pass, inside its mask. BOP's visib_fract
    counts a pixel visible where the rendered depth is within delta (15 mm) of the model's, so a leaf lying on a
    berry leaves it "visible"; this counts only the berry's own pixels (0 for an empty silhouette). Cycles
    writes the index of one jittered sample per pixel, so silhouette-edge pixels can go either way: a berry in
    full view reads ~0.9-1.0, less the smaller it is."""
    if px_count_all <= 0:
        return 0.0
    return round(int((mask.astype(bool) & (ids == own)).sum()) / px_count_all, 4)


def seen_mask(mask_visib: np.ndarray, ids: np.ndarray, own: int) -> np.ndarray:
    """``mask_seen``: the pixels of BOP's ``mask_visib`` where no other object is the nearest surface in the
    object-index pass (ids other than 0, the empty room, and ``own``). BOP's delta test keeps a leaf lying
    within 15 mm on the berry; the index pass removes it. Cycles' index is one jittered sample per pixel, so a
    silhouette-edge pixel whose sample missed the berry but hit nothing nearer stays, as BOP's test keeps it."""
    return mask_visib.astype(bool) & ((ids == own) | (ids == 0))


def view_keypoints_of(cfg: Config, prepared: PreparedScene, rendered: RenderedView, cache, anns) -> list:
    """Per berry: [[u, v, visibility], ...] in models.keypoints.KEYPOINT_NAMES order, the model's keypoints at
    its pose and, on field scenes, the cut point (``cut_point_mm`` of the harvest extras, camera frame)."""
    from bop.keypoints import ViewDepth, view_keypoints
    from models.keypoints import INTERIOR, KEYPOINT_NAMES

    K = Intrinsics.from_cfg(cfg).K
    out = []
    for it, (R, t, ann, extra) in zip(prepared.built.strawberries, anns, strict=True):
        kp = cache.keypoints(it.spec.obj_id)
        pts = [None if n not in kp else R @ np.asarray(kp[n]) + t for n in KEYPOINT_NAMES[:-1]]
        cut = extra.get("cut_point_mm")
        pts.append(None if cut is None else np.asarray(cut, dtype=np.float64))
        view_d = ViewDepth(K, rendered.depth_mm, ann.depth)
        out.append(view_keypoints(pts, [n in INTERIOR for n in KEYPOINT_NAMES], view_d))
    return out


def annotate_view(
    cfg: Config, prepared: PreparedScene, view: View, rendered: RenderedView, cache: ModelCache
) -> AnnotatedView:
    """BOP ground truth of every strawberry: pose, masks and visibility against the rendered depth."""
    K = Intrinsics.from_cfg(cfg).K  # the image size is the rendered depth's
    ds = cfg.dataset
    gts, infos, extras, masks, seen, anns = [], [], [], [], [], []
    # Cycles' object-index pass: gt_idx + 1 where a strawberry is the nearest surface (scene_build, field_build)
    ids = np.round(rendered.passes["ViewLayer.Object Index.X"]).astype(np.int64)
    for gi, it in enumerate(prepared.built.strawberries):
        b = it.spec
        R, t = pose_m2c(view.R_w2c, view.t_w2c, it.pose)
        m = cache.full(b.obj_id)
        ann = annotate_instance(m.vertices, m.faces, R, t, K, rendered.depth_q, ds.delta_mm)
        gts.append({"cam_R_m2c": R.ravel().tolist(), "cam_t_m2c": t.tolist(), "obj_id": int(b.obj_id)})
        infos.append(ann.info)
        extras.append(
            {
                "variant": b.variant,
                "ripeness": b.ripeness,
                "ripeness_stage": b.ripeness_stage,
                "scale": b.scale,
                "instance_seed": b.instance_seed,
                "seen_fract": seen_fraction(ann.mask, ids, gi + 1, ann.info["px_count_all"]),
            }
        )
        masks.append((ann.mask, ann.mask_visib))
        seen.append(seen_mask(ann.mask_visib, ids, gi + 1))
        anns.append((R, t, ann))
    harvest = getattr(prepared.built, "harvest_extras", None)
    if harvest is not None:  # field scenes: cutting points, occluder types, pedicel visibility
        for e, h in zip(extras, harvest(view, rendered, masks, K), strict=True):
            e.update(h)
    kps = view_keypoints_of(
        cfg, prepared, rendered, cache, [(*a, e) for a, e in zip(anns, extras, strict=True)]
    )
    for e, kp in zip(extras, kps, strict=True):
        e["keypoints"] = kp
    cam_entry = {
        "cam_K": K.ravel().tolist(),
        "depth_scale": ds.depth_scale,
        "cam_R_w2c": view.R_w2c.ravel().tolist(),
        "cam_t_w2c": (view.t_w2c * 1000.0).tolist(),
    }
    coords = None
    if cfg.output.object_coords:
        from ..run.extra_outputs import object_coords

        coords = object_coords(ids, [(R, t, a.depth) for R, t, a in anns], K)
    parts = None
    if cfg.output.parts:  # the material-index pass: the same camera sample as the instance map
        from .part_labels import part_map

        parts = part_map(rendered.passes)
    return AnnotatedView(gts, infos, cam_entry, extras, masks, seen, coords, parts)


def write_view(
    cfg: Config,
    files: SceneFiles,
    im: int,
    view: View,
    rendered: RenderedView,
    ann: AnnotatedView,
    write_instance_ids: bool,
) -> None:
    """The view's images and masks, then its record (the record's presence marks the view done)."""
    ds, oc = cfg.dataset, cfg.output
    if ds.rgb_format == "jpg":
        bop_io.write_jpg(files.rgb(im, "jpg"), rendered.rgb, ds.jpg_quality)
    else:
        bop_io.write_png(files.rgb(im, "png"), rendered.rgb)
    bop_io.write_png(files.depth(im), rendered.depth_png)
    if rendered.depth_sensor_png is not None:
        bop_io.write_png(files.root / SENSOR_DEPTH_DIR / f"{im:06d}.png", rendered.depth_sensor_png)
    if write_instance_ids or oc.depth_exr or oc.normals:
        from ..run.extra_outputs import write_view_extras

        write_view_extras(
            files.root, im, rendered.passes, rendered.depth_mm, view.R_w2c, oc, write_instance_ids
        )
    for gi, (mk, mv) in enumerate(ann.masks):
        bop_io.write_png(files.mask("mask", im, gi), mask_png(mk))
        bop_io.write_png(files.mask("mask_visib", im, gi), mask_png(mv))
    if ann.coords is not None:
        from ..run.extra_outputs import write_object_coords

        write_object_coords(files.root, im, ann.coords)
    for gi, ms in enumerate(ann.seen):
        bop_io.write_png(files.mask("mask_seen", im, gi), mask_png(ms))
    if ann.parts is not None:
        bop_io.write_png(files.root / PART_LABEL_DIR / f"{im:06d}.png", ann.parts)
    bop_io.atomic_write_bytes(
        files.view_record(im),
        json.dumps({"gt": ann.gt, "gt_info": ann.gt_info, "camera": ann.camera, "extra": ann.extra}).encode(),
    )


def scene_log(prepared: PreparedScene, tim: dict) -> dict:
    """``scene_spec.json``: the spec's log, then the settled and dropped poses, the views and the timings."""
    built = prepared.built
    log = prepared.spec.log()
    log["settled_world"] = [np.asarray(it.pose).tolist() for it in built.items]
    log["drop_world"] = [np.asarray(M).tolist() for M in built.drop_matrices]
    log["views"] = [
        {"cam2world_blender": v.cam2world_blender.tolist(), "visib_fract_check": v.visib, "tries": v.tries}
        for v in prepared.views
    ]
    if prepared.optics:  # lens, shutter and sensor of each view (absent for the ideal camera)
        for entry, o in zip(log["views"], prepared.optics, strict=True):
            entry["optics"] = o.model_dump(mode="json", exclude_none=True)
    if prepared.approach is not None:
        log["approach"] = {"fps": prepared.approach.fps, "target_gt_idx": prepared.approach.target}
    log.update(getattr(built, "log_extra", {}))
    log["timings_s"] = tim
    return log


def publish(files: SceneFiles, final: Path, prepared: PreparedScene, tim: dict) -> None:
    """Gather the view records into the scene files, write the log and rename the partial folder."""
    gt, info, cam, extra = {}, {}, {}, {}
    for im in range(len(prepared.views)):
        v = bop_io.read_json(files.view_record(im))
        gt[str(im)], info[str(im)], cam[str(im)], extra[str(im)] = (
            v["gt"],
            v["gt_info"],
            v["camera"],
            v["extra"],
        )
    bop_io.write_json(files.file(SCENE_GT), gt)
    bop_io.write_json(files.file(SCENE_GT_INFO), info)
    bop_io.write_json(files.file(SCENE_CAMERA), cam)
    bop_io.write_json(files.file(SCENE_EXTRA), extra)
    bop_io.atomic_write_bytes(
        files.file(SCENE_SPEC), (json.dumps(scene_log(prepared, tim), indent=1) + "\n").encode()
    )
    shutil.rmtree(files.views)
    files.root.rename(final)


def render_scene(
    cfg: Config,
    out: Path,
    scene_id: int,
    cache: ModelCache,
    on_view=None,
    write_instance_ids: bool = False,
    quiet: bool = True,
    save_blend: Path | None = None,
) -> dict:
    """Render one scene into its partial folder, then publish it. Returns timings (seconds)."""
    final = scene_dir(out, cfg, scene_id)
    if final.is_dir():
        return {}
    files = SceneFiles(partial_dir(out, cfg, scene_id))
    files.views.mkdir(parents=True, exist_ok=True)
    from ..run.interrupts import install

    install()  # again after bpy's import, in case it replaced the handlers
    for tmp in files.root.rglob(".*.tmp"):  # temporary files of a killed run (never renamed into place)
        tmp.unlink()
    oc = cfg.output
    write_instance_ids = write_instance_ids or oc.instance_id or oc.object_coords  # the map beside xyz/
    extra_dirs = [
        d
        for d, on in (
            ("instance_id", write_instance_ids),
            ("depth_exr", oc.depth_exr),
            ("normals", oc.normals),
            (SENSOR_DEPTH_DIR, cfg.camera.depth_noise != "none"),
            ("xyz", oc.object_coords),
            (PART_LABEL_DIR, oc.parts),
        )
        if on
    ]
    for sub in (*VIEW_DIRS, *extra_dirs):
        (files.root / sub).mkdir(exist_ok=True)
    prepared = prepare_scene(cfg, scene_id, cache)
    tim = prepared.timings
    setup_camera(cfg, prepared)
    if save_blend is not None:  # --save-blend: the built, settled scene, camera at its first view
        from .render import save_blend_file

        save_blend_file(save_blend, prepared.built.camera, prepared.views[0] if prepared.views else None)
    for im, view in enumerate(prepared.views):
        if files.view_record(im).is_file():
            continue
        t0 = time.perf_counter()
        rendered = render_view(
            cfg,
            prepared,
            view,
            files.render_exr(im),
            quiet,
            f"scene {scene_id} view {im}",
            prepared.optics[im] if prepared.optics else None,
        )
        add_sensor_depth(cfg, prepared, im, rendered, files.root, quiet)
        tim["render"] += time.perf_counter() - t0
        t0 = time.perf_counter()
        ann = annotate_view(cfg, prepared, view, rendered, cache)
        tim["annotate"] += time.perf_counter() - t0
        t0 = time.perf_counter()
        write_view(cfg, files, im, view, rendered, ann, write_instance_ids)
        tim["write"] += time.perf_counter() - t0
        if on_view:
            on_view(scene_id, im)
        if _VIEW_DELAY:  # fault-injection hook for the resume tests: widens the window for a kill
            time.sleep(_VIEW_DELAY)
    t0 = time.perf_counter()
    publish(files, final, prepared, tim)
    tim["write"] += time.perf_counter() - t0
    return tim
