"""Make docs/plant_preview.png: one procedural strawberry plant (models.plant) with three hanging berries.

    python docs/make_plant_preview.py [--samples 16] [--out docs/plant_preview.png]

Cycles CPU through the bpy module, 640x480, the project's strawberry materials for the berries and its leaf
material for the plant (stalks with a lighter, drier variant). The plant stands on a substrate slab at the
edge of a table-top gutter, so the trusses hang over the edge as in a greenhouse.
"""

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=16)
    ap.add_argument("--seed", type=int, default=3)
    ap.add_argument("--out", type=Path, default=ROOT / "docs" / "plant_preview.png")
    a = ap.parse_args(argv)

    import bpy
    from mathutils import Matrix

    from generator.blender.render import CyclesSettings, configure_cycles, reset_scene
    from generator.spec.camera_sampling import look_at_blender
    from materials.blender.nodes import material_with_group, use_node_tree
    from materials.blender.strawberry import ensure_groups, strawberry_materials
    from models.blender import MM, mesh_data, strawberry_object
    from models.plant import PART_LEAF, build_plant, place_berries, sample_plant_params
    from models.strawberry import EVAL_RES, build_strawberry, sample_params

    rng = np.random.default_rng(a.seed)
    plant = build_plant(
        sample_plant_params(rng, {"truss_count": (1, 1), "berries_per_truss": (3, 3), "leaf_count": (7, 7)})
    )
    params = [sample_params(rng) for _ in plant.slots]
    # poses from the light evaluation meshes (same model frame, same stem top), rendered at full resolution
    placed = place_berries(plant, [build_strawberry(q, EVAL_RES) for q in params], rng)
    berries = [build_strawberry(q) for q in params]

    scene = reset_scene()
    configure_cycles(
        scene, 640, 480, a.seed, CyclesSettings(a.samples, adaptive_threshold=0.02, max_bounces=6)
    )
    world = bpy.data.worlds.new("sky")
    use_node_tree(world)
    world.node_tree.nodes["Background"].inputs["Color"].default_value = (0.62, 0.70, 0.80, 1)
    world.node_tree.nodes["Background"].inputs["Strength"].default_value = 0.6
    scene.world = world

    _, _, leaf_g = ensure_groups()
    leaf = material_with_group("plant_leaf", leaf_g, {"Instance Seed": 7.0, "Noise Scale": 40.0})
    stalk = material_with_group(
        "plant_stalk", leaf_g, {"Instance Seed": 3.0, "Dryness": 0.25, "Noise Scale": 8.0}
    )
    slot = np.where(plant.part == PART_LEAF, 0, 1)
    uv = plant.vertices[:, :2] / 120.0
    me = mesh_data("plant", plant.vertices, plant.faces, slot, uv)
    me.materials.append(leaf)
    me.materials.append(stalk)
    obj = bpy.data.objects.new("plant", me)
    scene.collection.objects.link(obj)

    ripeness = (0.95, 0.75, 0.35, 0.1)
    for i, pb in enumerate(placed):
        m = berries[pb.berry]
        zr = tuple(z * MM for z in m.body_z_range_mm())
        mats = strawberry_materials(f"berry{i}", ripeness[i % len(ripeness)], zr, seed=i)
        bo = strawberry_object(m, f"berry{i}", mats)
        M = np.eye(4)
        M[:3, :3] = pb.R
        M[:3, 3] = pb.t * MM
        bo.matrix_world = Matrix(M.tolist())

    # substrate slab under the crown, ending just past it so the truss hangs over the edge
    s = np.mean([sl.point_mm for sl in plant.slots], axis=0) * MM
    side = s[:2] / (np.linalg.norm(s[:2]) + 1e-9)
    bpy.ops.mesh.primitive_cube_add(size=1.0, location=(0, 0, -0.05))
    slab = bpy.context.active_object
    slab.scale = (0.6, 0.6, 0.1)
    slab.location = (*(-side * 0.31), -0.05)  # its edge just past the crown, on the truss side
    sm = bpy.data.materials.new("substrate")
    use_node_tree(sm)
    bsdf = sm.node_tree.nodes["Principled BSDF"]
    bsdf.inputs["Base Color"].default_value = (0.05, 0.05, 0.05, 1)
    bsdf.inputs["Roughness"].default_value = 0.6
    slab.data.materials.append(sm)

    ld = bpy.data.lights.new("sun", "SUN")
    ld.energy = 3.5
    ld.angle = np.deg2rad(8)
    lo = bpy.data.objects.new("sun", ld)
    scene.collection.objects.link(lo)
    lo.matrix_world = Matrix(look_at_blender((0.3, -0.5, 1.0), (0, 0, 0)).tolist())

    # look at the plant from the side where its truss hangs
    target = np.array([s[0] * 0.6, s[1] * 0.6, 0.05])
    loc = target + np.array([side[0], side[1], 0.0]) * 0.30 + np.array([-side[1], side[0], 0.0]) * 0.08
    loc[2] = 0.12
    cd = bpy.data.cameras.new("cam")
    cd.sensor_fit = "HORIZONTAL"
    cd.sensor_width = 36
    cd.lens = 28
    cam = bpy.data.objects.new("cam", cd)
    scene.collection.objects.link(cam)
    cam.matrix_world = Matrix(look_at_blender(loc, target).tolist())
    scene.camera = cam

    out = Path(a.out)
    tmp = out.with_name(out.stem + ".tmp.png")
    scene.render.image_settings.file_format = "PNG"
    scene.render.image_settings.compression = 100
    scene.render.filepath = str(tmp)
    bpy.ops.render.render(write_still=True)
    tmp.replace(out)
    print(f"wrote {out}: {len(plant.leaflets)} leaflets, {len(placed)} berries")


if __name__ == "__main__":
    main()
