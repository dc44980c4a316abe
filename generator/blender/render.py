"""bpy helpers shared by the preview and the generator: empty scene, Cycles settings, camera intrinsics."""

from __future__ import annotations

import contextlib
import os
import sys
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from .compat import exr_output

if TYPE_CHECKING:
    from ..spec.config import RenderCfg


def reset_scene():
    """An empty scene (the home file, without meshes, materials, images, lights or cameras); returns it."""
    import bpy

    bpy.ops.wm.read_homefile(use_empty=True)
    scene = bpy.context.scene
    for block in (bpy.data.meshes, bpy.data.materials, bpy.data.images, bpy.data.lights, bpy.data.cameras):
        for item in list(block):
            block.remove(item)
    return scene


@dataclass(frozen=True)
class CyclesSettings:
    """How Cycles renders: samples, Open Image Denoise (``denoiser_quality`` is its prefilter: NONE, FAST or
    ACCURATE), adaptive sampling's noise threshold (0: off), light-path bounces, CPU threads (0: automatic),
    the light tree and the pixel filter's width (px)."""

    samples: int
    denoise: bool = True
    denoiser_quality: str = "FAST"
    adaptive_threshold: float = 0.05
    max_bounces: int = 4
    threads: int = 0
    light_tree: bool = False
    filter_width: float = 1.5

    @classmethod
    def from_render_config(cls, r: RenderCfg) -> CyclesSettings:
        """The settings of a config's ``render:`` section."""
        return cls(
            samples=r.samples,
            denoise=r.denoise,
            denoiser_quality=r.denoiser_quality,
            adaptive_threshold=r.adaptive_threshold,
            max_bounces=r.max_bounces,
            threads=r.threads,
            light_tree=r.light_tree,
            filter_width=r.filter_width,
        )


def configure_cycles(scene, width: int, height: int, seed: int, settings: CyclesSettings) -> None:
    """Set ``scene`` up to render with Cycles on the CPU at ``width`` x ``height`` with noise seed ``seed``
    and ``settings``, Standard view transform; returns None."""
    from .devices import probe_quietly

    probe_quietly()  # no "CUEW/HIPEW initialization failed" lines on CPU-only machines
    scene.render.engine = "CYCLES"
    c = scene.cycles
    c.device = "CPU"
    c.seed = int(seed) % (2**31)
    _set_sampling(c, settings)
    _set_light_paths(c, settings)
    _set_output(scene, width, height, settings.threads)
    scene.view_settings.view_transform = "Standard"
    scene.view_settings.look = "None"
    scene.view_settings.exposure = 0.0
    scene.view_settings.gamma = 1.0


def _set_sampling(c, s: CyclesSettings) -> None:
    """Samples, adaptive sampling, denoising and the pixel filter of ``scene.cycles`` ``c``."""
    c.samples = int(s.samples)
    c.use_adaptive_sampling = s.adaptive_threshold > 0
    if s.adaptive_threshold > 0:
        c.adaptive_threshold = float(s.adaptive_threshold)
    c.use_denoising = bool(s.denoise)
    if s.denoise:
        c.denoiser = "OPENIMAGEDENOISE"
        c.denoising_prefilter = s.denoiser_quality
        c.denoising_input_passes = "RGB_ALBEDO_NORMAL" if s.denoiser_quality != "NONE" else "RGB"
    c.filter_width = float(s.filter_width)


def _set_light_paths(c, s: CyclesSettings) -> None:
    """Bounces, caustics, tiling and the light tree of ``scene.cycles`` ``c``."""
    c.max_bounces = int(s.max_bounces)
    c.diffuse_bounces = min(2, int(s.max_bounces))
    c.glossy_bounces = min(2, int(s.max_bounces))
    c.transmission_bounces = min(4, int(s.max_bounces))
    c.transparent_max_bounces = 4
    c.volume_bounces = 0
    c.caustics_reflective = False
    c.caustics_refractive = False
    c.use_auto_tile = False
    # two lights (a point and an emissive ceiling): the light tree only costs time here (measured ~27 %)
    c.use_light_tree = bool(s.light_tree)


def _set_output(scene, width: int, height: int, threads: int) -> None:
    """Resolution, an opaque film, persistent data between views and the render threads."""
    scene.render.resolution_x = int(width)
    scene.render.resolution_y = int(height)
    scene.render.resolution_percentage = 100
    scene.render.film_transparent = False
    # keep the synced scene (BVH, images) between the views of a scene: only the camera moves
    scene.render.use_persistent_data = True
    scene.render.threads_mode = "FIXED" if threads else "AUTO"
    if threads:
        scene.render.threads = int(threads)


def set_camera_intrinsics(cam_obj, K: np.ndarray, width: int, height: int):
    """Make a Blender camera reproduce the OpenCV intrinsics K exactly, in bop_toolkit's pixel convention.

    Sensor fit is set to the larger image side; the principal point (measured from the image's corner, so
    that pixel (x, y) samples (x + 0.5, y + 0.5)) becomes a lens shift relative to the image centre at
    (W / 2, H / 2), where Cycles puts the optical axis; a non-square pixel (fx != fy) becomes the pixel aspect.
    """
    import bpy  # noqa: F401

    fx, fy, cx, cy = float(K[0, 0]), float(K[1, 1]), float(K[0, 2]), float(K[1, 2])
    cam = cam_obj.data
    cam.type = "PERSP"
    cam.lens_unit = "MILLIMETERS"
    scene = bpy.context.scene
    # pixel aspect: Blender pixel_aspect_x / pixel_aspect_y = fy / fx
    if fx >= fy:
        scene.render.pixel_aspect_x, scene.render.pixel_aspect_y = 1.0, fx / fy
    else:
        scene.render.pixel_aspect_x, scene.render.pixel_aspect_y = fy / fx, 1.0
    ax, ay = scene.render.pixel_aspect_x, scene.render.pixel_aspect_y
    # width and height of the image in "view" units, aspect-corrected
    w_eff, h_eff = width * ax, height * ay
    sensor = 36.0
    if w_eff >= h_eff:
        cam.sensor_fit = "HORIZONTAL"
        cam.sensor_width = sensor
        cam.lens = fx * sensor / width
        max_res = w_eff
    else:
        cam.sensor_fit = "VERTICAL"
        cam.sensor_height = sensor
        cam.lens = fy * sensor / height
        max_res = h_eff
    cam.shift_x = -(cx - width / 2.0) * ax / max_res
    cam.shift_y = (cy - height / 2.0) * ay / max_res
    cam.clip_start = 0.01
    cam.clip_end = 20.0


@contextlib.contextmanager
def quiet_stdout(enabled: bool = True):
    """Silence Cycles' per-frame progress lines (printed by C code on fd 1) so progress bars stay readable."""
    if not enabled:
        yield
        return
    sys.stdout.flush()
    saved = os.dup(1)
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 1)
        yield
    finally:
        sys.stdout.flush()
        os.dup2(saved, 1)
        os.close(saved)
        os.close(devnull)


def set_multilayer_exr(scene, half: bool = False) -> None:
    """Write every enabled pass of ``scene`` into one multilayer EXR (``compat.exr_output``); returns None."""
    exr_output.set_multilayer_exr(scene.render.image_settings, half)


def read_exr_passes(path) -> dict:
    """Read a Blender multilayer EXR (multi-part from 5.0, one part before) into {channel name as 5.0 writes it
    (``ViewLayer.Object Index.X``): float32 array (H, W)}."""
    import OpenEXR

    out = {}
    with OpenEXR.File(str(path), separate_channels=True) as f:
        for part in f.parts:
            for name, ch in part.channels.items():
                out[exr_output.pass_name_as_in_5(name)] = np.asarray(ch.pixels)
    return out


def save_blend_file(path, cam_obj=None, view=None):
    """Write the current (built, settled) scene as a .blend for inspection, camera at ``view`` if given."""
    from pathlib import Path

    import bpy
    from mathutils import Matrix

    from ..spec.camera_sampling import w2c_to_blender_cam

    path = Path(path).resolve()
    if cam_obj is not None and view is not None:
        cam_obj.matrix_world = Matrix(w2c_to_blender_cam(view.R_w2c, view.t_w2c).tolist())
    with quiet_stdout(True):
        bpy.ops.wm.save_as_mainfile(filepath=str(path), copy=True, compress=True)
    print(f"wrote {path} (the first built scene: settled objects, camera at its first view)")
