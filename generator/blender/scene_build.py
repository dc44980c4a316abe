"""Build a sampled scene in Blender and settle it with rigid-body physics (the bpy adapter).

One builder per scene kind (``BUILDERS``); each returns a ``BuiltScene`` whose objects (``SceneItem``) carry
their own spec, Blender object, local mesh and world pose: the pose settled by physics travels with the
object, so no index arithmetic ties strawberries and distractors to a shared list.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from common import fixedmath as fm
from common.errors import UserError
from materials.blender.nodes import use_node_tree

from ..spec.config import Config

MM = 0.001


@dataclass
class SceneItem:
    """One object of a built scene: what it is (spec), its Blender object and where it is."""

    spec: object  # StrawberrySpec / a Distractor of the scene spec
    obj: object  # the bpy object that is rendered
    vertices_mm: np.ndarray  # the (low-poly) local mesh for visibility checks, mm
    faces: np.ndarray
    radius_m: float  # bounding-sphere radius about the local origin
    drop: np.ndarray | None = None  # 4x4 world matrix before physics (metres)
    pose: np.ndarray | None = None  # 4x4 world matrix as rendered (settled, or placed on a plant)
    body: object = None  # the hidden rigid-body proxy while physics runs
    trimesh: object = None  # distractors: the local mesh (metres)


@dataclass
class BuiltScene:
    strawberries: list = field(default_factory=list)  # SceneItem, in spec order (gt index order)
    distractors: list = field(default_factory=list)  # SceneItem
    occluders: list = field(default_factory=list)  # (vertices mm world, faces) of static scene geometry
    camera: object = None
    timings: dict = field(default_factory=dict)
    harvest_extras: object = None  # field scenes: (view, rendered, masks, K) -> per-berry extras

    @property
    def items(self) -> list:
        return self.strawberries + self.distractors

    # the names the benchmarks read
    @property
    def berries(self) -> list:
        return [it.obj for it in self.strawberries]

    @property
    def distractor_meshes(self) -> list:
        return [it.trimesh for it in self.distractors]

    @property
    def drop_matrices(self) -> list:
        return [it.drop for it in self.items if it.drop is not None]

    @property
    def bodies(self) -> list:
        return [it.body for it in self.items if it.body is not None]


def _proxy_body(name, verts_mm, faces, M, collection):
    """A hidden, never-rendered object carrying the rigid body for a render object at matrix M."""
    import bpy
    from mathutils import Matrix

    from models.blender import mesh_data

    o = bpy.data.objects.new(name, mesh_data(name, verts_mm, faces, smooth=False))
    collection.objects.link(o)
    o.matrix_world = Matrix(M.tolist())
    o.hide_render = True
    o.display_type = "WIRE"
    return o


def _link_rigid(obj, kind: str, cfg: Config, shape: str = "CONVEX_HULL", mass: float = 0.02):
    import bpy

    with bpy.context.temp_override(object=obj, active_object=obj, selected_objects=[obj]):
        bpy.ops.rigidbody.object_add(type=kind)
    rb = obj.rigid_body
    rb.collision_shape = shape
    rb.friction = cfg.physics.friction
    rb.restitution = cfg.physics.restitution
    rb.use_margin = True
    rb.collision_margin = cfg.physics.collision_margin_m
    if kind == "ACTIVE":
        rb.mass = mass
        rb.linear_damping = 0.1
        rb.angular_damping = 0.2


def add_berry_object(col, model_cache, gi: int, b, subsurface_method: str, M: np.ndarray):
    """The render object of strawberry ``gi`` (pass index gi + 1): the model's shared mesh with per-instance
    materials (ripeness, seed; tagged with their part classes), placed at the 4x4 world matrix ``M``."""
    import bpy
    from mathutils import Matrix

    from materials.blender.strawberry import strawberry_materials

    from .part_labels import berry_materials

    me, zr = model_cache.blender_mesh(b.obj_id)
    mats = berry_materials(
        strawberry_materials(
            f"berry{gi}", b.ripeness, zr, seed=b.instance_seed, subsurface_method=subsurface_method
        ),
        getattr(model_cache, "parts", False),
    )
    o = bpy.data.objects.new(f"berry{gi}", me)
    col.objects.link(o)
    for k, m in enumerate(mats):  # per-instance materials on a shared mesh
        o.material_slots[k].link = "OBJECT"
        o.material_slots[k].material = m
    o.pass_index = gi + 1
    o.matrix_world = Matrix(M.tolist())
    return o


def _quat_matrix(loc, wxyz) -> np.ndarray:
    from common.quaternions import matrix_from_quat_wxyz

    M = np.eye(4)
    M[:3, :3] = matrix_from_quat_wxyz(wxyz)
    M[:3, 3] = loc
    return M


def _plane(name, size, loc, rot_euler, material, collection):
    import bpy

    from models.blender import mesh_data

    h = size / 2.0 / MM
    v = np.array([[-h, -h, 0], [h, -h, 0], [h, h, 0], [-h, h, 0]], float)
    me = mesh_data(
        name,
        v,
        np.array([[0, 1, 2], [0, 2, 3]]),
        uv=np.array([[0, 0], [1, 0], [1, 1], [0, 1.0]]),
        smooth=False,
    )
    me.materials.append(material)
    o = bpy.data.objects.new(name, me)
    collection.objects.link(o)
    o.location = loc
    o.rotation_euler = rot_euler
    return o


def new_render_scene(spec, cfg: Config):
    """An empty scene with Cycles, the render device and the passes the annotation reads, and the world."""
    from .devices import apply_render_device, resolve_device
    from .render import CyclesSettings, configure_cycles, reset_scene
    from .world import build_world

    scene = reset_scene()
    W, H = cfg.camera.width, cfg.camera.height
    r = cfg.render
    resolve_device(r.device)  # probe first, quietly: Cycles prints CUEW/HIPEW warnings on its first probe
    configure_cycles(scene, W, H, spec.cycles_seed, CyclesSettings.from_render_config(r))
    apply_render_device(scene, r.device)
    vl = scene.view_layers[0]
    vl.use_pass_z = True
    vl.use_pass_object_index = True
    if cfg.output.parts:
        from .part_labels import enable_pass

        enable_pass(scene)
    build_world(spec.world, scene, scene.collection)
    return scene


def add_camera(scene, built: BuiltScene) -> None:
    import bpy

    cam = bpy.data.objects.new("camera", bpy.data.cameras.new("camera"))
    scene.collection.objects.link(cam)
    scene.camera = cam
    built.camera = cam


def build_table_top(spec, cfg: Config, model_cache) -> BuiltScene:
    """Room, background, lights, strawberries and distractors at their drop poses (not yet settled)."""
    t0 = time.perf_counter()
    scene = new_render_scene(spec, cfg)
    col = scene.collection
    _add_room(spec, cfg, col)
    built = BuiltScene()
    for gi, b in enumerate(spec.strawberries):
        M = _quat_matrix(b.drop_location, b.rotation_wxyz)
        o = add_berry_object(col, model_cache, gi, b, cfg.render.subsurface_method, M)
        pv, pf = model_cache.proxy(b.obj_id)  # built once per model
        body = _proxy_body(f"berry{gi}_proxy", pv, pf, M, col)
        _link_rigid(body, "ACTIVE", cfg, mass=0.02)
        low = model_cache.low(b.obj_id)
        built.strawberries.append(
            SceneItem(b, o, low.vertices, low.faces, model_cache.radius_m(b.obj_id), drop=M, body=body)
        )
    for di, d in enumerate(spec.distractors):
        built.distractors.append(_add_distractor(di, d, cfg, col))
    add_camera(scene, built)
    built.timings["build"] = time.perf_counter() - t0
    return built


def _add_room(spec, cfg: Config, col) -> None:
    """The floor (the table top, part class ``support``), the walls (colliders; rendered in a room world, class
    ``background``), the emissive ceiling and the point light of a table-top scene."""
    import bpy

    from materials.blender.backgrounds import build_cc, build_procedural

    from ..spec.part_classes import BACKGROUND, SUPPORT
    from ..spec.scene_spec import CCBackground
    from .part_labels import own_copy, tag

    outdoor = spec.world["kind"] != "room"  # sky / HDR: floor only in view; walls stay as invisible colliders
    bg = spec.background
    if isinstance(bg, CCBackground):
        bg_mat = build_cc("background", Path(bg.folder), bg.scale)
    else:
        bg_mat = build_procedural("background", bg.model_dump())
    tag(bg_mat, SUPPORT)
    wall_mat = own_copy(bg_mat, BACKGROUND) if cfg.output.parts else bg_mat
    hs = cfg.background.room_half_size_m
    floor = _plane("floor", 2 * hs, (0, 0, 0), (0, 0, 0), bg_mat, col)
    _link_rigid(floor, "PASSIVE", cfg, shape="BOX")
    for i, (loc, rot) in enumerate(
        (
            ((0, hs, hs), (np.pi / 2, 0, 0)),
            ((0, -hs, hs), (-np.pi / 2, 0, 0)),
            ((hs, 0, hs), (0, -np.pi / 2, 0)),
            ((-hs, 0, hs), (0, np.pi / 2, 0)),
        )
    ):
        wall = _plane(f"wall{i}", 2 * hs, loc, rot, wall_mat, col)
        wall.hide_render = outdoor
        _link_rigid(wall, "PASSIVE", cfg, shape="BOX")

    L = spec.lights.model_dump()
    em = bpy.data.materials.new("ceiling")
    use_node_tree(em)
    nt = em.node_tree
    for n in list(nt.nodes):
        nt.nodes.remove(n)
    e = nt.nodes.new("ShaderNodeEmission")
    e.inputs["Color"].default_value = (*L["ceiling_color"], 1)
    e.inputs["Strength"].default_value = L["ceiling_strength"]
    out = nt.nodes.new("ShaderNodeOutputMaterial")
    nt.links.new(e.outputs["Emission"], out.inputs["Surface"])
    if not outdoor:
        _plane("ceiling", 2 * hs, (0, 0, cfg.lights.ceiling_height_m), (np.pi, 0, 0), em, col)
    ld = bpy.data.lights.new("point", "POINT")
    ld.energy = L["point_strength"]
    ld.color = L["point_color"]
    ld.shadow_soft_size = 0.05
    lo = bpy.data.objects.new("point", ld)
    col.objects.link(lo)
    lo.location = L["point_location"]


def _add_distractor(di: int, d, cfg: Config, col) -> SceneItem:
    """Distractor ``di`` (pass index 1000 + di, part class ``distractor``) at its drop pose, with its rigid-body
    proxy."""
    import bpy
    from mathutils import Matrix

    from materials.blender.backgrounds import build_distractor_material
    from models.blender import mesh_data

    from ..spec.distractors import load_mesh, make_distractor
    from ..spec.part_classes import DISTRACTOR
    from ..spec.proxies import convex_proxy
    from ..spec.scene_spec import MeshDistractor
    from .part_labels import tag

    rng = np.random.default_rng(d.seed)
    if isinstance(d, MeshDistractor):
        tm = load_mesh(Path(d.path), None if d.keep_size else d.size, bop_mm=d.bop_mm)
    else:
        tm = make_distractor(d.kind, d.size, rng)
    me = mesh_data(
        f"distractor{di}",
        np.asarray(tm.vertices) / MM,
        np.asarray(tm.faces),
        smooth=d.kind in ("can", "bottle", "sphere", "torus", "rock", "mesh"),
    )
    me.materials.append(
        tag(build_distractor_material(f"distractor{di}", d.material.model_dump()), DISTRACTOR)
    )
    o = bpy.data.objects.new(f"distractor{di}", me)
    col.objects.link(o)
    o.pass_index = 1000 + di
    M = _quat_matrix(d.drop_location, d.rotation_wxyz)
    o.matrix_world = Matrix(M.tolist())
    pv, pf = convex_proxy(np.asarray(tm.vertices) / MM)
    body = _proxy_body(f"distractor{di}_proxy", pv, pf, M, col)
    _link_rigid(
        body, "ACTIVE", cfg, mass=float(np.clip(tm.volume * 600, 0.005, 1.0)) if tm.is_volume else 0.05
    )
    return SceneItem(
        d,
        o,
        np.asarray(tm.vertices) * 1000.0,
        np.asarray(tm.faces),
        float(fm.norm(tm.vertices, axis=1).max()),
        drop=M,
        body=body,
        trimesh=tm,
    )


def settle(built: BuiltScene, cfg: Config) -> list[np.ndarray]:
    """Step the rigid-body world until everything rests (or the time cap); each item's ``pose`` becomes its
    settled 4x4 matrix (also returned, strawberries then distractors). A scene without rigid bodies (its
    objects placed, not dropped) is left as built."""
    import bpy
    from mathutils import Matrix

    t0 = time.perf_counter()
    scene = bpy.context.scene
    pc = cfg.physics
    items = built.items
    if not built.bodies:
        built.timings.setdefault("physics", 0.0)
        built.timings.setdefault("physics_frames", 0)
        return [it.pose for it in items]
    world = scene.rigidbody_world
    if world is None:
        raise UserError("physics: no rigid-body world was created")
    scene.render.fps = pc.fps
    world.substeps_per_frame = pc.substeps
    world.solver_iterations = pc.solver_iterations
    n_frames = int(pc.max_seconds * pc.fps)
    world.point_cache.frame_start = 1
    world.point_cache.frame_end = n_frames + 1
    objs = [it.obj for it in items]
    bodies = built.bodies  # the proxies carry the rigid bodies; their poses go to the render objects
    # Bake the whole range in one go (Bullet in C, ~2.4x faster than stepping frame_set from Python; the
    # same frames bit for bit), then look for the first checked frame at rest in the cache.
    from .render import quiet_stdout

    with quiet_stdout(True), bpy.context.temp_override(scene=scene, point_cache=world.point_cache):
        bpy.ops.ptcache.bake(bake=True)
    prev = None
    frames = 0
    check_every = max(1, pc.fps // 10)
    for f in list(range(check_every, n_frames + 1, check_every)) + [n_frames]:
        scene.frame_set(f)
        frames = f
        cur = np.array([np.array(o.matrix_world) for o in bodies])
        if prev is not None and f % check_every == 0:
            dt = check_every / pc.fps
            speed = np.abs(cur[:, :3, 3] - prev[:, :3, 3]).max() / dt if len(objs) else 0.0
            rot = np.abs(cur[:, :3, :3] - prev[:, :3, :3]).max() / dt if len(objs) else 0.0
            if f > pc.fps // 2 and speed < pc.rest_speed_m_s and rot < 20 * pc.rest_speed_m_s:
                break
        prev = cur
    settled = [np.array(o.matrix_world, dtype=np.float64) for o in bodies]
    # freeze: disable the simulation and keep the settled transforms as the objects' own
    with bpy.context.temp_override(scene=scene, point_cache=world.point_cache):
        bpy.ops.ptcache.free_bake()
    world.enabled = False
    for it, M in zip(items, settled, strict=True):
        bpy.data.objects.remove(it.body, do_unlink=True)
        it.body = None
        it.pose = M
    for o, M in zip(objs, settled, strict=True):
        o.matrix_world = Matrix(M.tolist())
    scene.frame_set(1)
    for o, M in zip(objs, settled, strict=True):
        o.matrix_world = Matrix(M.tolist())
    built.timings["physics"] = time.perf_counter() - t0
    built.timings["physics_frames"] = frames
    return settled
