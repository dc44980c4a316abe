"""Operators under ``strawberry.``: add, vary shape, randomise sepals, material, BOP export, preview (its child
process is ``preview_process``'s job)."""

from __future__ import annotations

from pathlib import Path

import bpy
import numpy as np
from bpy.props import BoolProperty, EnumProperty, FloatProperty, IntProperty, StringProperty

from . import core, preview_process
from .prefs import get_prefs

VARIANT_ITEMS = [
    (n, n.replace("_", " ").title(), f"canonical variant '{n}'") for n in core.CANONICAL_VARIANTS
] + [(core.SEEDED, "Seeded", "a random variant drawn from the seed")]
FALLOFF_ITEMS = [
    (f.upper(), f.title(), "") for f in ("smooth", "sphere", "root", "sharp", "linear", "constant")
]


def _strawberry(obj):
    return obj is not None and obj.type == "MESH" and core.PARAMS_KEY in obj


def _rebuild(obj, params):
    """Rebuild the object's mesh from ``params`` (same topology: vertex positions only)."""
    from models.blender import set_object_vertices_mm
    from models.strawberry import build_strawberry

    m = build_strawberry(params)
    if len(m.vertices) != len(obj.data.vertices):
        raise RuntimeError("the mesh's topology changed since it was made; add a new strawberry instead")
    # the model frame's origin (bbox centre) moves with the shape: move the object by as much so the
    # berry stays where the artist sees it
    old = (
        np.asarray(build_strawberry(core.loads(obj[core.PARAMS_KEY])).origin_mm)
        if core.PARAMS_KEY in obj
        else None
    )
    set_object_vertices_mm(obj, m.vertices)
    if old is not None:
        from mathutils import Vector

        from models.blender import MM

        delta = obj.matrix_world.to_3x3() @ Vector([float(x) * MM for x in (m.origin_mm - old)])
        obj.location = obj.location + delta
    obj[core.PARAMS_KEY] = core.dumps(params)
    return m


def _skin_range_m(m):
    from models.blender import MM

    return tuple(z * MM for z in m.body_z_range_mm())


class STRAWBERRY_OT_add_strawberry(bpy.types.Operator):
    """Add a procedural strawberry (canonical variant or seeded) at the 3D cursor"""

    bl_idname = "strawberry.add_strawberry"
    bl_label = "Add Strawberry"
    bl_options = {"REGISTER", "UNDO"}

    variant: EnumProperty(name="Variant", items=VARIANT_ITEMS, default="conic")
    seed: IntProperty(name="Seed", default=0, min=0, description="for the Seeded variant")
    size: FloatProperty(name="Size", default=1.0, min=0.3, max=3.0, description="scale of length and width")
    achene_count: IntProperty(
        name="Achenes", default=-1, min=-1, max=2000, description="-1: the variant's own"
    )
    sepal_count: IntProperty(name="Sepals", default=-1, min=-1, max=24, description="-1: the variant's own")
    stem: BoolProperty(name="Stem", default=True)
    ripeness: FloatProperty(
        name="Ripeness",
        default=0.95,
        min=0.0,
        max=1.0,
        description="0 unripe (green-white), 0.5 turning (pink), 1 ripe (deep red)",
    )

    def execute(self, context):
        from materials.blender.strawberry import strawberry_materials
        from models.blender import strawberry_object
        from models.strawberry import build_strawberry

        try:
            p = core.params_for(
                self.variant, self.seed, self.size, self.achene_count, self.sepal_count, self.stem
            )
            m = build_strawberry(p)
        except ValueError as e:
            self.report({"ERROR"}, str(e))
            return {"CANCELLED"}
        name = f"Strawberry_{self.variant.lower()}"
        mats = strawberry_materials(name, self.ripeness, _skin_range_m(m), seed=self.seed)
        obj = strawberry_object(m, name, mats, collection=context.collection)
        obj[core.PARAMS_KEY] = core.dumps(p)
        obj.location = context.scene.cursor.location
        for o in context.selected_objects:
            o.select_set(False)
        obj.select_set(True)
        context.view_layer.objects.active = obj
        return {"FINISHED"}


class STRAWBERRY_OT_vary_shape(bpy.types.Operator):
    """Proportional-editing-style deformation of the active strawberry (smooth falloff around a point)"""

    bl_idname = "strawberry.vary_shape"
    bl_label = "Vary Shape"
    bl_options = {"REGISTER", "UNDO"}

    radius_mm: FloatProperty(name="Falloff Radius (mm)", default=8.0, min=0.1, max=200.0)
    strength_mm: FloatProperty(name="Strength (mm)", default=2.0, min=0.0, max=50.0)
    center: EnumProperty(name="Centre", items=[("RANDOM", "Random Vertex", ""), ("CURSOR", "3D Cursor", "")])
    falloff: EnumProperty(name="Falloff", items=FALLOFF_ITEMS, default="SMOOTH")
    seed: IntProperty(name="Seed", default=0, min=0)

    @classmethod
    def poll(cls, context):
        return _strawberry(context.active_object)

    def execute(self, context):
        from models.blender import MM, object_vertices_mm

        obj = context.active_object
        p = core.loads(obj[core.PARAMS_KEY])
        rng = np.random.default_rng(self.seed)
        c = None
        if self.center == "CURSOR":
            c = np.array(obj.matrix_world.inverted() @ context.scene.cursor.location) / MM
        p2 = core.add_edit(
            p, object_vertices_mm(obj), rng, self.strength_mm, self.radius_mm, self.falloff.lower(), c
        )
        try:
            _rebuild(obj, p2)
        except RuntimeError as e:
            self.report({"ERROR"}, str(e))
            return {"CANCELLED"}
        return {"FINISHED"}


class STRAWBERRY_OT_randomize_sepals(bpy.types.Operator):
    """New random shapes and bends for the active strawberry's sepals"""

    bl_idname = "strawberry.randomize_sepals"
    bl_label = "Randomize Sepals"
    bl_options = {"REGISTER", "UNDO"}

    seed: IntProperty(name="Seed", default=1, min=0)

    @classmethod
    def poll(cls, context):
        return _strawberry(context.active_object)

    def execute(self, context):
        obj = context.active_object
        p = core.new_sepal_seed(core.loads(obj[core.PARAMS_KEY]), np.random.default_rng(self.seed))
        try:
            _rebuild(obj, p)
        except RuntimeError as e:
            self.report({"ERROR"}, str(e))
            return {"CANCELLED"}
        return {"FINISHED"}


class STRAWBERRY_OT_apply_material(bpy.types.Operator):
    """(Re)apply the strawberry skin, achene and leaf materials to the selected strawberries"""

    bl_idname = "strawberry.apply_material"
    bl_label = "Apply Strawberry Material"
    bl_options = {"REGISTER", "UNDO"}

    ripeness: FloatProperty(name="Ripeness", default=0.95, min=0.0, max=1.0)
    seed: IntProperty(name="Instance Seed", default=0, min=0, description="per-instance hue/value jitter")
    subsurface: EnumProperty(
        name="Subsurface", items=[("BURLEY", "Christensen-Burley", ""), ("RANDOM_WALK", "Random Walk", "")]
    )

    def execute(self, context):
        from materials.blender.strawberry import strawberry_materials
        from models.strawberry import build_strawberry

        objs = [o for o in context.selected_objects if _strawberry(o)] or (
            [context.active_object] if _strawberry(context.active_object) else []
        )
        if not objs:
            self.report({"ERROR"}, "select a strawberry made with Add Strawberry")
            return {"CANCELLED"}
        for o in objs:
            m = build_strawberry(core.loads(o[core.PARAMS_KEY]))
            mats = strawberry_materials(
                o.name, self.ripeness, _skin_range_m(m), seed=self.seed, subsurface_method=self.subsurface
            )
            o.data.materials.clear()
            for mat in mats:
                o.data.materials.append(mat)
        return {"FINISHED"}


def export_objects(objs, directory: Path, symmetry: str = "auto") -> Path:
    """Write the objects as BOP models; returns the strawberry_variants.json path."""
    from models.blender import object_vertices_mm
    from models.export import VARIANTS_FILE, ModelEntry, write_models
    from models.strawberry import EVAL_RES, build_strawberry

    entries = []
    for i, o in enumerate(objs):
        p = core.loads(o[core.PARAMS_KEY])
        full = build_strawberry(p)
        v = object_vertices_mm(o)
        if len(v) != len(full.vertices):
            raise RuntimeError(
                f"{o.name}: mesh topology changed since it was made; cannot export it as a strawberry"
            )
        scale = np.array(o.scale)
        full.vertices = v * scale  # the object's current shape, object scale baked in
        full.origin_mm = full.origin_mm * scale
        low = build_strawberry(p, EVAL_RES)
        low.vertices = low.vertices * scale
        entries.append(ModelEntry(i + 1, o.name, p, full, low, 1.0, -1))
    write_models(Path(directory), entries, declare_symmetry=symmetry, log=lambda *_: None)
    return Path(directory) / "models" / VARIANTS_FILE


class STRAWBERRY_OT_export_bop_model(bpy.types.Operator):
    """Write the selected strawberries as BOP models (PLY in mm and models_info.json) for the generator"""

    bl_idname = "strawberry.export_bop_model"
    bl_label = "Export BOP Models"

    directory: StringProperty(name="Folder", subtype="DIR_PATH", default="")
    symmetry: EnumProperty(
        name="Symmetry",
        items=[
            ("auto", "Measured", "declare where asymmetry <= 1 %"),
            ("never", "Never", ""),
            ("always", "Always", ""),
        ],
    )

    def invoke(self, context, event):
        if not self.directory:
            self.directory = str(Path(get_prefs(context).output_dir) / "assets")
        context.window_manager.fileselect_add(self)
        return {"RUNNING_MODAL"}

    def execute(self, context):
        objs = [o for o in context.selected_objects if _strawberry(o)]
        if not objs:
            self.report({"ERROR"}, "select one or more strawberries made with Add Strawberry")
            return {"CANCELLED"}
        d = Path(bpy.path.abspath(self.directory or str(Path(get_prefs(context).output_dir) / "assets")))
        try:
            path = export_objects(objs, d, self.symmetry)
        except (RuntimeError, OSError, ValueError) as e:
            self.report({"ERROR"}, str(e))
            return {"CANCELLED"}
        self.report({"INFO"}, f"wrote {len(objs)} BOP model(s) to {d / 'models'}; assets file {path}")
        return {"FINISHED"}


class STRAWBERRY_OT_generate_preview(bpy.types.Operator):
    """Render a few generator views of the selected strawberries in a background process"""

    bl_idname = "strawberry.generate_preview"
    bl_label = "Generate Preview"

    views: IntProperty(name="Views", default=2, min=1, max=25)
    resolution: StringProperty(name="Resolution", default="320x240")
    samples: IntProperty(name="Samples", default=8, min=1, max=4096)
    wait: BoolProperty(
        name="Wait",
        default=False,
        options={"HIDDEN", "SKIP_SAVE"},
        description="block until done (for scripts and tests)",
    )

    def execute(self, context):
        objs = [o for o in context.selected_objects if _strawberry(o)] or [
            o for o in context.scene.objects if _strawberry(o)
        ]
        if not objs:
            self.report({"ERROR"}, "no strawberries in the scene; add one first")
            return {"CANCELLED"}
        prefs = get_prefs(context)
        root = Path(bpy.path.abspath(prefs.output_dir))
        job_id = preview_process.new_job_id()
        out = root / f"preview_{job_id}" / "dataset"
        try:
            assets = export_objects(objs, root / f"preview_{job_id}" / "assets")
        except (RuntimeError, OSError, ValueError) as e:
            self.report({"ERROR"}, str(e))
            return {"CANCELLED"}
        config = bpy.path.abspath(prefs.config_path) if prefs.config_path else ""
        request = preview_process.PreviewRequest(config, self.views, self.resolution, self.samples)
        preview_process.start_preview_job(job_id, assets, out, request)
        context.window_manager["strawberry_last_preview"] = job_id
        if not self.wait:
            preview_process.poll_in_background(job_id)
            self.report({"INFO"}, f"generator running in the background; output in {out}")
            return {"FINISHED"}
        job = preview_process.wait_for_job(job_id)
        if job.get("error"):
            self.report({"ERROR"}, job["message"])
            return {"CANCELLED"}
        self.report({"INFO"}, f"preview image loaded as '{job['image']}' ({out})")
        return {"FINISHED"}


CLASSES = (
    STRAWBERRY_OT_add_strawberry,
    STRAWBERRY_OT_vary_shape,
    STRAWBERRY_OT_randomize_sepals,
    STRAWBERRY_OT_apply_material,
    STRAWBERRY_OT_export_bop_model,
    STRAWBERRY_OT_generate_preview,
)

__all__ = ["CLASSES", "export_objects"]
