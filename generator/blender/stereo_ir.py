"""The infrared pair of a stereo depth device in Cycles (``camera.depth_noise: stereo``).

For each view, after its RGB render, the camera moves to the left and right imagers of the sensor preset
(offsets along the colour camera's x axis) and renders twice more, with a few samples and no denoising: the
Monte Carlo noise stands in for the imagers' sensor noise. Where the device has an IR dot projector it is a
spot light between the imagers whose emission is a random dot pattern (Voronoi cells of the light's ray
directions, thresholded), seeded by the scene; it is hidden during the RGB render, so the RGB and the exact
depth stay those of the ideal camera. Passive devices (the D405, the ZED Mini) see only the scene's light.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

IR_SAMPLES = 4  # per IR image: cheap (the RGB view keeps its own samples)
IR_DENOISE = False  # Open Image Denoise would take the render noise out, but it erases dots of a pixel or less (a 160 x 120 D435 target lost 95 % of its fill)
DOT_SCALE = 90.0  # Voronoi cells per unit of tan(angle): ~170 x 110 dots over a D435-sized field of view
DOT_RADIUS = 0.22  # of a cell: the lit share of the pattern
# the rim of a dot ramps over +-DOT_SOFTNESS of its radius (the projector's optics and the imager's lens blur a
# dot; a hard-edged one is aliased at a few samples a pixel, noise that SGBM and the sub-pixel refinement see)
DOT_SOFTNESS = 0.5
PROJECTOR_W = 60.0  # spot energy: dots clearly above the room light at 0.2-1 m


@dataclass
class IrRig:
    """The projector light (None for a passive device) and the imagers' x offsets (metres)."""

    projector: object | None
    offsets_m: tuple[float, float]


def _dot_pattern(light_data, seed: int) -> None:
    """Emission of ``light_data`` = a random dot pattern over the directions it shines in."""
    light_data.use_nodes = True
    nt = light_data.node_tree
    nodes, links = nt.nodes, nt.links
    emission = next(n for n in nodes if n.type == "EMISSION")
    tc = nodes.new("ShaderNodeTexCoord")
    sep = nodes.new("ShaderNodeSeparateXYZ")
    links.new(tc.outputs["Normal"], sep.inputs["Vector"])
    comb = nodes.new("ShaderNodeCombineXYZ")
    for axis in ("X", "Y"):
        div = nodes.new("ShaderNodeMath")
        div.operation = "DIVIDE"
        links.new(sep.outputs[axis], div.inputs[0])
        links.new(sep.outputs["Z"], div.inputs[1])
        links.new(div.outputs[0], comb.inputs[axis])
    shift = nodes.new("ShaderNodeVectorMath")  # the seed moves the pattern: another random dot layout
    shift.operation = "ADD"
    rng = np.random.default_rng(seed)
    shift.inputs[1].default_value = (*rng.uniform(0, 1000, 2).tolist(), 0.0)
    links.new(comb.outputs["Vector"], shift.inputs[0])
    vor = nodes.new("ShaderNodeTexVoronoi")
    vor.voronoi_dimensions = "2D"
    vor.feature = "F1"
    vor.inputs["Scale"].default_value = DOT_SCALE
    links.new(shift.outputs["Vector"], vor.inputs["Vector"])
    edge = nodes.new("ShaderNodeMapRange")  # 1 inside the dot, 0 outside, a smooth ramp across its rim
    edge.interpolation_type = "SMOOTHSTEP"
    links.new(vor.outputs["Distance"], edge.inputs["Value"])
    edge.inputs["From Min"].default_value = DOT_RADIUS * (1.0 - DOT_SOFTNESS)
    edge.inputs["From Max"].default_value = DOT_RADIUS * (1.0 + DOT_SOFTNESS)
    edge.inputs["To Min"].default_value = 1.0
    edge.inputs["To Max"].default_value = 0.0
    links.new(edge.outputs["Result"], emission.inputs["Strength"])


def build_rig(dev, seed: int) -> IrRig:
    """The IR rig of sensor preset ``dev`` in the current scene (the projector hidden until an IR render)."""
    import bpy

    projector = None
    if dev.projector:
        ld = bpy.data.lights.new("ir_projector", "SPOT")
        ld.energy = PROJECTOR_W
        ld.spot_size = float(np.radians(120.0))
        ld.spot_blend = 0.0
        ld.shadow_soft_size = 0.0  # a point source: dots stay sharp and cast hard shadows
        _dot_pattern(ld, seed)
        projector = bpy.data.objects.new("ir_projector", ld)
        bpy.context.scene.collection.objects.link(projector)
        projector.hide_render = True
    return IrRig(projector, dev.imager_offsets_m())


def _shifted(cam2world, x_m: float):
    """The Blender camera matrix moved ``x_m`` along its own x axis (OpenCV x, right in the image)."""
    from mathutils import Matrix

    return cam2world @ Matrix.Translation((x_m, 0.0, 0.0))


def render_pair(rig: IrRig, camera, exr_dir: Path, read_passes, quiet: bool) -> tuple[np.ndarray, np.ndarray]:
    """Render the left and right IR images from the camera's current (colour) pose; returns their linear
    luminance (H, W) each, without the colour lens's depth of field. Restores the camera pose, samples,
    denoising, seed and depth of field afterwards."""
    import bpy

    from .render import quiet_stdout

    scene = bpy.context.scene
    c = scene.cycles
    saved = (camera.matrix_world.copy(), c.samples, c.use_denoising, c.seed, scene.render.filepath)
    dof = camera.data.dof.use_dof
    camera.data.dof.use_dof = False  # the imagers' own fixed-focus lenses: sharp over the range
    out = []
    try:
        if rig.projector is not None:
            rig.projector.hide_render = False
            rig.projector.matrix_world = _shifted(saved[0], float(np.mean(rig.offsets_m)))
        c.samples, c.use_denoising = IR_SAMPLES, IR_DENOISE
        for i, x in enumerate(rig.offsets_m):
            camera.matrix_world = _shifted(saved[0], x)
            c.seed = (saved[3] + 1 + i) % (2**31)
            exr = Path(exr_dir) / f".ir_{i}.exr"
            scene.render.filepath = str(exr)
            with quiet_stdout(quiet):
                bpy.ops.render.render(write_still=True)
            passes = read_passes(exr)
            exr.unlink()
            rgb = np.stack([passes[f"ViewLayer.Combined.{ch}"] for ch in "RGB"], -1)
            out.append(rgb @ np.array([0.2126, 0.7152, 0.0722]))
    finally:
        camera.matrix_world, c.samples, c.use_denoising, c.seed, scene.render.filepath = saved
        camera.data.dof.use_dof = dof
        if rig.projector is not None:
            rig.projector.hide_render = True
    return out[0], out[1]
