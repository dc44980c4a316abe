"""A flat target for measuring a sensor preset's stereo depth (``camera.depth_noise: stereo``): a large plane,
square to the camera at a known distance, matt, with a fine noise texture or plain grey, lit by a sun; the IR
pair of the preset's imagers rendered of it as the generator renders a view's (generator/blender/stereo_ir.py).
Used by tests/test_stereo_depth_render.py and benchmarks/sensor_depth.py; bpy only inside the function."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

# the texture's octaves and the amplitude ratio from one to the next: features from 2 cm down to 0.1 mm
# with contrast left at the finest (a passive D405 matches at 7 cm, where a pixel is 0.1 mm)
TEXTURE_OCTAVES = 8.0
TEXTURE_ROUGHNESS = 0.9


@dataclass(frozen=True)
class FlatTarget:
    """The target: image size, distance from the camera (metres) and whether it carries texture."""

    width: int
    height: int
    z_m: float
    textured: bool = True


def render_flat_target(
    target: FlatTarget, dev, tmp: Path, seed: int = 3
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Render ``target`` for sensor preset ``dev`` in a fresh scene; returns the IR pair's linear luminance
    (left, right) and the colour camera's K (the pair is rendered with it at the imagers' offsets)."""
    import bpy
    from mathutils import Matrix

    from .render import CyclesSettings, configure_cycles, set_camera_intrinsics, set_multilayer_exr
    from .scene_stages import read_render
    from .stereo_ir import build_rig, render_pair

    bpy.ops.wm.read_homefile(use_empty=True)
    scene = bpy.context.scene
    configure_cycles(scene, target.width, target.height, 1, CyclesSettings(samples=4, denoise=False))
    set_multilayer_exr(scene)
    scene.view_layers[0].use_pass_z = True  # read_render checks the passes the generator writes
    bpy.ops.mesh.primitive_plane_add(size=8.0, location=(0, 0, 0))
    mat = bpy.data.materials.new("target")
    nt = mat.node_tree
    bsdf = nt.nodes["Principled BSDF"]
    bsdf.inputs["Roughness"].default_value = 1.0
    if target.textured:  # fractal noise: texture at every matching window from 7 cm (0.1 mm a pixel) to 1 m
        tex = nt.nodes.new("ShaderNodeTexNoise")
        tex.inputs["Scale"].default_value = 400.0  # 2 cm features, halving over TEXTURE_OCTAVES
        tex.inputs["Detail"].default_value = TEXTURE_OCTAVES
        tex.inputs["Roughness"].default_value = TEXTURE_ROUGHNESS
        nt.links.new(tex.outputs["Fac"], bsdf.inputs["Base Color"])
    else:
        bsdf.inputs["Base Color"].default_value = (0.5, 0.5, 0.5, 1)
    bpy.context.object.data.materials.append(mat)
    sun = bpy.data.objects.new("sun", bpy.data.lights.new("sun", "SUN"))
    sun.data.energy = 2.0
    scene.collection.objects.link(sun)
    cam = bpy.data.objects.new("cam", bpy.data.cameras.new("cam"))
    scene.collection.objects.link(cam)
    scene.camera = cam
    fx, fy = dev.color.focal_px(target.width, target.height)
    K = np.array([[fx, 0, target.width / 2], [0, fy, target.height / 2], [0, 0, 1.0]])
    set_camera_intrinsics(cam, K, target.width, target.height)
    cam.matrix_world = Matrix.Translation((0, 0, target.z_m))  # looks down -Z at the plane
    left, right = render_pair(build_rig(dev, seed), cam, tmp, read_render, True)
    return left, right, K
