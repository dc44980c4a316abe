"""Build a ``field`` scene in Blender (the bpy adapter of generator/spec/field_spec.py), and the harvest extras
of each berry from the rendered passes.

Object-index pass (``pass_index``; ``instance_id/`` with --debug-instance-ids): ``gt_idx + 1`` per berry,
``2000 + plant`` for a plant's crown, petioles, leaves and peduncles, ``3000 + gt_idx`` for the pedicel
carrying berry gt_idx, ``4000`` for the support, the floor and the greenhouse structure, ``5000 + k`` for
flower k and ``6000 + k`` for small green fruit k (on the plants, not annotated).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from common import fixedmath as fm
from materials.blender.nodes import use_node_tree

from ..spec.config import Config
from ..spec.field_spec import FieldSpec, berry_matrix, cut_point_world, plant_matrix

PLANT_ID, PEDICEL_ID, STRUCTURE_ID, FLOWER_ID, FRUITLET_ID = 2000, 3000, 4000, 5000, 6000
MM = 0.001


def _box(lo, hi):
    """Vertices (mm) and triangles of an axis-aligned box, and a per-face flag: 1 on the top face."""
    (x0, y0, z0), (x1, y1, z1) = np.asarray(lo) / MM, np.asarray(hi) / MM
    v = np.array(
        [
            [x0, y0, z0],
            [x1, y0, z0],
            [x1, y1, z0],
            [x0, y1, z0],
            [x0, y0, z1],
            [x1, y0, z1],
            [x1, y1, z1],
            [x0, y1, z1],
        ],
        float,
    )
    f = np.array(
        [
            [0, 2, 1],
            [0, 3, 2],
            [4, 5, 6],
            [4, 6, 7],
            [0, 1, 5],
            [0, 5, 4],
            [1, 2, 6],
            [1, 6, 5],
            [2, 3, 7],
            [2, 7, 6],
            [3, 0, 4],
            [3, 4, 7],
        ]
    )
    top = np.zeros(len(f), int)
    top[2:4] = 1
    return v, f, top


@dataclass
class _Mesh:
    """A mesh to build an object from: vertices (mm), triangles, a material slot per face, UVs, smooth shading."""

    v_mm: np.ndarray
    f: np.ndarray
    slots: np.ndarray
    uv: np.ndarray | None = None
    smooth: bool = False


def _object(name, mesh: _Mesh, mats, col, pass_index):
    """A bpy object ``name`` of ``mesh`` with materials ``mats`` in collection ``col``, at object index
    ``pass_index``; returns it."""
    import bpy

    from models.blender import mesh_data

    if mesh.uv is not None:
        me = mesh_data(name, mesh.v_mm, mesh.f, mesh.slots, mesh.uv, smooth=mesh.smooth)
    else:
        me = mesh_data(name, mesh.v_mm, mesh.f, mesh.slots, smooth=mesh.smooth)
    for m in mats:
        me.materials.append(m)
    o = bpy.data.objects.new(name, me)
    col.objects.link(o)
    o.pass_index = pass_index
    return o


def _submesh(v, f, keep):
    f = f[keep]
    used = np.unique(f)
    remap = np.full(len(v), -1)
    remap[used] = np.arange(len(used))
    return v[used], remap[f], used


def build_field(spec: FieldSpec, cfg: Config, model_cache):
    """The field scene of ``spec`` in a new Blender scene: support, ground and greenhouse, plants with their
    pedicels, the strawberries on them, flowers and small green fruit, the camera and the flash; returns the
    ``BuiltScene`` (its ``occluders`` the static geometry, its ``harvest_extras`` the per-view extras)."""
    import bpy

    from .scene_build import BuiltScene, SceneItem, add_berry_object, add_camera, new_render_scene

    t0 = time.perf_counter()
    scene = new_render_scene(spec, cfg)
    col = scene.collection
    built = BuiltScene()
    structure = _build_structure(
        spec, col
    )  # (vertices mm, faces) of everything static, for the camera checks
    meshes = _build_plants(spec, cfg, model_cache, col, structure)
    for gi, b in enumerate(spec.strawberries):
        M = berry_matrix(b)
        o = add_berry_object(col, model_cache, gi, b, cfg.render.subsurface_method, M)
        low = model_cache.low(b.obj_id)
        built.strawberries.append(
            SceneItem(b, o, low.vertices, low.faces, model_cache.radius_m(b.obj_id), pose=M)
        )
    _build_flowers(spec, cfg, model_cache, col, structure)
    built.occluders = structure
    add_camera(scene, built)
    if spec.flash_strength_w > 0:  # a ring flash beside the lens, moving with the camera
        ld = bpy.data.lights.new("flash", "POINT")
        ld.energy = spec.flash_strength_w
        ld.shadow_soft_size = 0.02
        lo = bpy.data.objects.new("flash", ld)
        col.objects.link(lo)
        lo.parent = built.camera
        lo.location = (0.0, 0.04, 0.0)
    built.harvest_extras = _harvest_fn(spec, meshes, [model_cache.low(b.obj_id) for b in spec.strawberries])
    built.timings["build"] = time.perf_counter() - t0
    return built


def _build_structure(spec: FieldSpec, col) -> list:
    """The ground (part class ``ground``), the supports and, in a greenhouse, its pipes, posts and roof (class
    ``support``), all at object index STRUCTURE_ID; returns their (vertices mm, faces) for the camera checks."""
    from materials.blender.backgrounds import build_procedural

    from ..spec.part_classes import GROUND, SUPPORT
    from .part_labels import tag
    from .scene_build import _plane

    top = tag(build_procedural("support_top", spec.top.material.model_dump()), SUPPORT)
    side = (
        top
        if spec.side.name == spec.top.name
        else tag(build_procedural("support_side", spec.side.material.model_dump()), SUPPORT)
    )
    ground = tag(build_procedural("ground", spec.ground.material.model_dump()), GROUND)
    steel = tag(build_procedural("steel", _STEEL), SUPPORT)
    L, w, h, dep = spec.row_length_m, spec.support_width_m, spec.support_height_m, spec.support_depth_m
    structure: list = []

    def add_box(name, lo, hi, mats, flags=True):
        v, f, t = _box(lo, hi)
        _object(name, _Mesh(v, f, t if flags else np.zeros(len(f), int)), mats, col, STRUCTURE_ID)
        structure.append((v, f))

    g = _plane("ground", 200.0, (0, 0, 0), (0, 0, 0), ground, col)  # to the horizon
    g.pass_index = STRUCTURE_ID
    for r in sorted({p.row for p in spec.plants}):
        if r == 1 and spec.back_support_y_m is None:
            continue  # the back row stands on the first row's bed
        y0 = -w / 2 if r == 0 else spec.back_support_y_m  # a back gutter of its own, behind the first
        add_box(f"support{r}", (-L / 2, y0, h - dep), (L / 2, y0 + w, h), [side, top])
        if spec.support == "gutter":  # the gutter's rims stand a little above the substrate; it hangs on legs
            for k, yy in enumerate((y0, y0 + w - 0.012)):
                add_box(
                    f"rim{r}_{k}", (-L / 2, yy, h - 0.03), (L / 2, yy + 0.012, h + 0.018), [side], flags=False
                )
            for k, xx in enumerate(np.arange(-L / 2 + 0.3, L / 2, 1.2)):
                add_box(
                    f"leg{r}_{k}",
                    (xx - 0.015, y0 + w / 2 - 0.015, 0.0),
                    (xx + 0.015, y0 + w / 2 + 0.015, h - dep),
                    [steel],
                    flags=False,
                )
    if spec.structure == "greenhouse":
        _build_greenhouse(spec, col, steel, add_box)
    return structure


_STEEL = {
    "kind": "metal",
    "color_a": (0.7, 0.7, 0.72),
    "color_b": (0.55, 0.55, 0.58),
    "scale": 2.0,
    "roughness": 0.5,
    "bump": 0.02,
    "seed": 1.0,
    "rotation": 0.0,
}


def _build_greenhouse(spec: FieldSpec, col, steel, add_box) -> None:
    """Heating pipes on the aisle floor (the pipe rail), steel posts and trusses, and the roof and walls:
    whitewashed glass on purlins. The whitewash scatters light (a translucent share, ``roof_diffuse``): the crop
    sees a bright, diffuse sky with soft shadows, and a camera looking up sees a milky roof, not a clear blue sky.
    ``add_box(name, lo, hi, mats, flags)`` adds a box to the structure."""
    import bpy

    from ..spec.part_classes import SUPPORT
    from .part_labels import tag
    from .scene_build import _plane

    L, w = spec.row_length_m, spec.support_width_m
    ya = -w / 2 - spec.aisle_width_m / 2
    for k, yy in enumerate((ya - 0.22, ya + 0.22)):
        add_box(f"pipe{k}", (-L, yy - 0.025, 0.06), (L, yy + 0.025, 0.11), [steel], flags=False)
    for k, xx in enumerate(np.arange(-1.6, 1.7, 3.2)):
        add_box(
            f"post{k}",
            (xx - 0.03, -w / 2 - spec.aisle_width_m - w - 0.2, 0.0),
            (xx + 0.03, -w / 2 - spec.aisle_width_m - w - 0.14, 3.0),
            [steel],
            flags=False,
        )
        add_box(f"truss{k}", (xx - 0.03, -3.0, 2.9), (xx + 0.03, 3.0, 2.96), [steel], flags=False)
    glass = tag(bpy.data.materials.new("glass"), SUPPORT)
    use_node_tree(glass)
    nt = glass.node_tree
    for nd in list(nt.nodes):
        nt.nodes.remove(nd)
    tr, df = nt.nodes.new("ShaderNodeBsdfTransparent"), nt.nodes.new("ShaderNodeBsdfTranslucent")
    df.inputs["Color"].default_value = (0.92, 0.92, 0.9, 1.0)
    mix, mo = nt.nodes.new("ShaderNodeMixShader"), nt.nodes.new("ShaderNodeOutputMaterial")
    mix.inputs["Fac"].default_value = float(spec.roof_diffuse)
    nt.links.new(tr.outputs["BSDF"], mix.inputs[1])
    nt.links.new(df.outputs["BSDF"], mix.inputs[2])
    nt.links.new(mix.outputs["Shader"], mo.inputs["Surface"])
    roof = _plane("roof", 40.0, (0, 0, 3.6), (np.pi, 0, 0), glass, col)
    roof.pass_index = STRUCTURE_ID
    for k, yy in enumerate((-8.0, 6.0)):  # side walls: no open horizon under the roof's edge
        wall = _plane(f"wall{k}", 40.0, (0, yy, 0.0), (np.pi / 2, 0, 0), glass, col)
        wall.scale = (1.0, 0.18, 1.0)  # 40 m long, 7.2 m tall (centred on the floor: half below it)
        wall.pass_index = STRUCTURE_ID
    for k, xx in enumerate(np.arange(-8.0, 8.01, 0.8)):
        add_box(f"purlin{k}", (xx - 0.02, -8.0, 3.5), (xx + 0.02, 6.0, 3.56), [steel], flags=False)


def _build_plants(spec: FieldSpec, cfg: Config, model_cache, col, structure: list) -> list:
    """The plants (object index PLANT_ID + plant; leaves class ``leaf``, crown and petioles ``petiole``, with
    ``output.parts`` the peduncles ``pedicel`` by a material copy of their own) and the pedicels of their
    berries (PEDICEL_ID + gi, class ``pedicel``); slots without berry, flower or fruitlet lose their pedicel.
    Appends their world geometry to ``structure``; returns the plants' meshes."""
    from mathutils import Matrix

    from materials.blender.nodes import material_with_group
    from materials.blender.strawberry import ensure_groups
    from models.plant import PART_LEAF, PART_PEDICEL, PlantParams, build_plant

    from ..spec.part_classes import LEAF, PEDICEL, PETIOLE
    from .part_labels import own_copy, tag

    parts = cfg.output.parts
    _, _, leaf_g = ensure_groups()
    berry_of_slot = {(b.plant, b.slot): gi for gi, b in enumerate(spec.strawberries)}
    dressed = {(f.plant, f.slot) for f in spec.flowers}  # slots with a flower or fruitlet keep their pedicel
    plant_meshes = getattr(model_cache, "plants", {})
    meshes = []
    for pi, p in enumerate(spec.plants):
        params = PlantParams.from_dict(p.params)
        mesh = plant_meshes.get(params) or build_plant(params)
        meshes.append(mesh)
        seed = float(params.seed % 1000)
        dryness = float(np.random.default_rng(params.seed).uniform(0.0, 0.12))
        leaf = material_with_group(
            f"plant{pi}_leaf", leaf_g, {"Instance Seed": seed, "Noise Scale": 40.0, "Dryness": dryness}
        )
        stalk = material_with_group(
            f"plant{pi}_stalk", leaf_g, {"Instance Seed": seed + 1, "Dryness": 0.25, "Noise Scale": 8.0}
        )
        tag(leaf, LEAF)
        tag(stalk, PETIOLE)
        mats = [leaf, stalk, own_copy(stalk, PEDICEL)] if parts else [leaf, stalk]
        M = plant_matrix(p)
        keep = np.ones(len(mesh.faces), bool)
        for si, s in enumerate(mesh.slots):  # pedicels: their own objects (with a berry) or gone (without)
            a, b = s.face_range
            keep[a:b] = (pi, si) in dressed
            gi = berry_of_slot.get((pi, si))
            if gi is None:
                continue
            sel = np.zeros(len(mesh.faces), bool)
            sel[a:b] = True
            v, f, _ = _submesh(mesh.vertices, mesh.faces, sel)
            ped = np.full(len(f), 2 if parts else 1, int)  # the pedicel-class copy with output.parts
            o = _object(f"pedicel{gi}", _Mesh(v, f, ped), mats, col, PEDICEL_ID + gi)
            o.matrix_world = Matrix(M.tolist())
            structure.append((fm.matmul(v * MM, M[:3, :3].T) / MM + M[:3, 3] / MM, f))
        v, f, used = _submesh(mesh.vertices, mesh.faces, keep)
        slots = (mesh.part[keep] != PART_LEAF).astype(int)
        if parts:
            slots[mesh.part[keep] == PART_PEDICEL] = 2
        o = _object(f"plant{pi}", _Mesh(v, f, slots, v[:, :2] / 120.0, True), mats, col, PLANT_ID + pi)
        o.matrix_world = Matrix(M.tolist())
        structure.append((fm.matmul(v * MM, M[:3, :3].T) / MM + M[:3, 3] / MM, f))
    return meshes


def _build_flowers(spec: FieldSpec, cfg: Config, model_cache, col, structure: list) -> None:
    """Flowers (object index FLOWER_ID + k, class ``flower``) and small green fruit (FRUITLET_ID + k, the
    classes of a berry's parts); appends their world geometry to ``structure``."""
    import bpy
    from mathutils import Matrix

    from common.quaternions import matrix_from_quat_wxyz
    from materials.blender.strawberry import strawberry_materials
    from models.plant import build_flower

    from ..spec.part_classes import FLOWER
    from .part_labels import berry_materials, tag

    petal = tag(bpy.data.materials.new("petal"), FLOWER)
    use_node_tree(petal)
    pb = petal.node_tree.nodes["Principled BSDF"]
    pb.inputs["Base Color"].default_value = (0.85, 0.85, 0.8, 1.0)
    pb.inputs["Subsurface Weight"].default_value = 0.3
    pb.inputs["Roughness"].default_value = 0.5
    centre = tag(bpy.data.materials.new("flower_centre"), FLOWER)
    use_node_tree(centre)
    centre.node_tree.nodes["Principled BSDF"].inputs["Base Color"].default_value = (0.75, 0.55, 0.02, 1.0)
    for k, fl in enumerate(spec.flowers):
        M = np.eye(4)
        M[:3, :3] = matrix_from_quat_wxyz(fl.rotation_wxyz)
        M[:3, 3] = fl.location
        if fl.kind == "flower":
            v, f, part = build_flower(np.random.default_rng(fl.seed), fl.size)
            o = _object(f"flower{k}", _Mesh(v, f, part, smooth=True), [petal, centre], col, FLOWER_ID + k)
        else:
            me, zr = model_cache.blender_mesh(fl.obj_id)
            mats = berry_materials(
                strawberry_materials(
                    f"fruitlet{k}", 0.0, zr, seed=fl.seed, subsurface_method=cfg.render.subsurface_method
                ),
                cfg.output.parts,
            )
            o = bpy.data.objects.new(f"fruitlet{k}", me)
            col.objects.link(o)
            for j, m in enumerate(mats):
                o.material_slots[j].link = "OBJECT"
                o.material_slots[j].material = m
            o.pass_index = FRUITLET_ID + k
            M[:3, :3] = M[:3, :3] * fl.size
            v, f = model_cache.low(fl.obj_id).vertices, model_cache.low(fl.obj_id).faces
        o.matrix_world = Matrix(M.tolist())
        structure.append((fm.matmul(v, M[:3, :3].T) + M[:3, 3] / MM, f))


def _harvest_fn(spec: FieldSpec, plant_meshes, berry_meshes):
    """Per berry and view: the cutting point (``pedicel_cut_mm`` up the stalk from the calyx) and direction in
    the camera frame (mm), whether it is seen (on its stalk in the object-index pass: the pedicel's id, or the
    berry's own where the cut falls on its stem stub), and what hides the berry (leaves and stalks, other
    fruit, anything else)."""
    cuts = [
        cut_point_world(spec, b, plant_meshes[b.plant], berry_meshes[gi])
        for gi, b in enumerate(spec.strawberries)
    ]
    n = len(spec.strawberries)
    resting = set(spec.placement.get("resting", []))

    def fn(view, rendered, masks, K):
        ids = np.round(rendered.passes["ViewLayer.Object Index.X"]).astype(np.int64)
        H, W = ids.shape
        out = []
        for gi in range(n):
            p_w, d_w, on = cuts[gi]
            p_c = fm.matmul(view.R_w2c, p_w) + view.t_w2c
            d_c = fm.matmul(view.R_w2c, d_w)
            ped = ids == PEDICEL_ID + gi
            stalk = ped if on == "pedicel" else ids == gi + 1
            seen = False
            if p_c[2] > 0:
                u, v = K[0, 0] * p_c[0] / p_c[2] + K[0, 2], K[1, 1] * p_c[1] / p_c[2] + K[1, 2]
                x, y = int(np.floor(u)), int(np.floor(v))  # pixel (x, y) covers [x, x + 1) x [y, y + 1)
                if 0 <= x < W and 0 <= y < H:
                    seen = bool(stalk[max(0, y - 1) : y + 2, max(0, x - 1) : x + 2].any())
            mask, vis = masks[gi]
            hidden = mask.astype(bool) & ~vis.astype(bool)
            n_px = max(int(mask.astype(bool).sum()), 1)
            hid = ids[hidden]
            fruit = int(
                (((hid >= 1) & (hid < 1000) & (hid != gi + 1)) | ((hid >= FRUITLET_ID) & (hid < 7000))).sum()
            )
            leaves = int(((hid >= PLANT_ID) & (hid < STRUCTURE_ID)).sum())
            other = int(hidden.sum()) - fruit - leaves
            out.append(
                {
                    "plant": int(spec.strawberries[gi].plant),
                    "cut_point_mm": [round(float(x), 3) for x in p_c * 1000.0],
                    "cut_direction": [round(float(x), 6) for x in d_c],
                    "cut_point_visible": seen,
                    "cut_on": on,
                    "resting": gi in resting,
                    "pedicel_visible": bool(ped.any()),
                    "pedicel_px": int(ped.sum()),
                    "pedicel_instance_id": PEDICEL_ID + gi,
                    "occlusion": {
                        "leaves": round(leaves / n_px, 4),
                        "fruit": round(fruit / n_px, 4),
                        "other": round(max(other, 0) / n_px, 4),
                    },
                }
            )
        return out

    return fn


def make_visibility(built, intr, delta):
    """visibility functions restricted to the geometry near a target (the plants' meshes are large)."""
    from .visibility import visibility_fn

    def make(target):
        near = [(v, f) for v, f in built.occluders if np.abs(v[:, 0] * MM - target[0]).min() < 0.5]
        sub = type(built)(strawberries=built.strawberries, distractors=built.distractors, occluders=near)
        return visibility_fn(sub, intr, delta)

    return make
