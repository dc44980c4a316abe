"""The run's models as Blender meshes: one bpy mesh per obj_id, shared by all its instances in the current
.blend, on top of the bpy-free ``generator.spec.models.ModelCache``."""

from __future__ import annotations

from ..spec.config import Config
from ..spec.models import ModelCache


class BlenderModelCache(ModelCache):
    """``ModelCache`` plus the Blender meshes the scene builders link their objects to."""

    def __init__(self, cfg: Config):
        super().__init__(cfg)
        self._bpy: dict = {}
        self.parts = cfg.output.parts  # output.parts: the stem stub in a slot of its own

    def blender_mesh(self, obj_id):
        """A bpy mesh shared by all instances of obj_id in the current .blend, and the body's z range (m); its
        material slots are ``part_labels.berry_materials``'."""
        import bpy

        from models.blender import MM, mesh_data

        from .part_labels import berry_slot_index

        me = self._bpy.get(obj_id)
        try:
            alive = me is not None and me.name in bpy.data.meshes
        except ReferenceError:  # freed by the next scene's reset
            alive = False
        if not alive:
            m = self.full(obj_id)
            slots = berry_slot_index(m, self.parts)
            me = mesh_data(f"strawberry_{obj_id:06d}", m.vertices, m.faces, slots, m.uv)
            for _ in range(4 if self.parts else 3):
                me.materials.append(None)
            self._bpy[obj_id] = me
        zr = tuple(z * MM for z in self.full(obj_id).body_z_range_mm())
        return me, zr
