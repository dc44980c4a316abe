"""`strawberry-synth preview-assets`: the six canonical variants at three ripeness stages, one Cycles render."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from materials.blender.nodes import use_node_tree
from materials.palette import RIPENESS_STAGES
from models.strawberry import CANONICAL_VARIANTS, build_strawberry, canonical_params


def render_preview(
    out: Path, width: int = 1500, height: int = 820, samples: int = 64, seed: int = 0, label: bool = True
) -> Path:
    import bpy
    from mathutils import Matrix

    from materials.blender.strawberry import strawberry_materials
    from models.blender import MM, strawberry_object

    from ..spec.camera_sampling import look_at_blender as look_at_matrix
    from .render import CyclesSettings, configure_cycles, reset_scene

    scene = reset_scene()
    quality = CyclesSettings(samples, denoiser_quality="ACCURATE", adaptive_threshold=0.02, max_bounces=6)
    configure_cycles(scene, width, height, seed, quality)
    world = bpy.data.worlds.new("preview_world")
    use_node_tree(world)
    world.node_tree.nodes["Background"].inputs["Color"].default_value = (0.55, 0.58, 0.62, 1)
    world.node_tree.nodes["Background"].inputs["Strength"].default_value = 0.25
    scene.world = world

    names = list(CANONICAL_VARIANTS)
    stages = list(RIPENESS_STAGES.items())
    dx, dy = 0.056, 0.062
    for i, name in enumerate(names):
        mesh = build_strawberry(canonical_params(name))
        zmin = float(mesh.vertices[:, 2].min()) * MM
        zr = tuple(z * MM for z in mesh.body_z_range_mm())
        for j, (stage, ripeness) in enumerate(stages):
            mats = strawberry_materials(f"{name}_{stage}", ripeness, zr, seed=i * 3 + j)
            obj = strawberry_object(mesh, f"{name}_{stage}", mats)
            # lie the berry on its side, calyx toward the back, rotated a little for variety
            rot = Matrix.Rotation(np.deg2rad(-100), 4, "X") @ Matrix.Rotation(np.deg2rad(25 * i), 4, "Z")
            obj.matrix_world = Matrix.Translation(((i - 2.5) * dx, (1 - j) * dy, -zmin * 0.0 + 0.018)) @ rot

    bpy.ops.mesh.primitive_plane_add(size=2.0, location=(0, 0, 0))
    floor = bpy.context.active_object
    fm = bpy.data.materials.new("floor")
    use_node_tree(fm)
    p = fm.node_tree.nodes["Principled BSDF"]
    p.inputs["Base Color"].default_value = (0.75, 0.74, 0.72, 1)
    p.inputs["Roughness"].default_value = 0.8
    floor.data.materials.append(fm)

    for loc, energy, size in (((-0.25, -0.35, 0.55), 9.0, 0.5), ((0.35, 0.2, 0.4), 3.0, 0.6)):
        ld = bpy.data.lights.new("key", "AREA")
        ld.energy = energy
        ld.size = size
        lo = bpy.data.objects.new("key", ld)
        scene.collection.objects.link(lo)
        lo.matrix_world = Matrix(look_at_matrix(loc, (0, 0, 0)).tolist())

    cd = bpy.data.cameras.new("cam")
    cd.lens = 50
    cam = bpy.data.objects.new("cam", cd)
    scene.collection.objects.link(cam)
    cam.matrix_world = Matrix(look_at_matrix((0, -0.30, 0.26), (0, 0.0, 0.012)).tolist())
    cd.sensor_fit = "HORIZONTAL"
    cd.sensor_width = 36
    cd.lens = 33.0
    scene.camera = cam

    out = Path(out).absolute()  # Blender cannot save to a bare relative file name ("preview.png")
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(out.stem + ".tmp.png")
    scene.render.image_settings.file_format = "PNG"
    scene.render.filepath = str(tmp)
    bpy.ops.render.render(write_still=True)
    if label:
        from bpy_extras.object_utils import world_to_camera_view

        marks = []
        for i, name in enumerate(names):
            for j, (stage, _) in enumerate(stages):
                o = bpy.data.objects[f"{name}_{stage}"]
                co = world_to_camera_view(scene, cam, o.matrix_world.translation)
                marks.append(
                    (
                        name if j == len(stages) - 1 else "",
                        stage if i == 0 else "",
                        co.x * width,
                        (1 - co.y) * height,
                    )
                )
        _label(tmp, marks)
    tmp.replace(out)
    return out


def _label(path: Path, marks):
    """Write variant names under the front row and stage names left of the first column."""
    from PIL import Image, ImageDraw, ImageFont

    im = Image.open(path).convert("RGB")
    d = ImageDraw.Draw(im)
    size = max(12, im.size[0] // 70)
    try:
        font = ImageFont.load_default(size=size)
    except TypeError:  # older Pillow
        font = ImageFont.load_default()
    for col, row, x, y in marks:
        if col:
            d.text((x, y + 0.09 * im.size[1]), col, fill=(25, 25, 25), font=font, anchor="mt")
        if row:
            d.text((x - 0.07 * im.size[0], y), row, fill=(25, 25, 25), font=font, anchor="rm")
    im.save(path)
