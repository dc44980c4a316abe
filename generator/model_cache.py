"""The models of a run, built once per process: full meshes (as in the PLYs, mm), low-poly ones (camera
checks, visibility), collision proxies and Blender meshes; and the camera intrinsics from the config."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bop.errors import UserError

from .config import Config
from .scene_spec import model_table


class ModelCache:
    """Meshes per obj_id: full (as in the PLYs, mm), low-poly (for camera checks) and Blender meshes."""

    def __init__(self, cfg: Config):
        self.cfg = cfg
        self.table = {m.obj_id: m for m in model_table(cfg)}
        self._full, self._eval, self._bpy, self._proxy = {}, {}, {}, {}

    def _entry(self, obj_id):
        if obj_id not in self.table:
            raise UserError(f"obj_id {obj_id} is not in the model table ({sorted(self.table)})")
        return self.table[obj_id]

    def _build(self, obj_id, res):
        from models.export import stored_mesh

        e = self._entry(obj_id)
        return stored_mesh(e.params, e.scale, res)

    def full(self, obj_id):
        from models.strawberry import FULL_RES

        if obj_id not in self._full:
            self._full[obj_id] = self._build(obj_id, FULL_RES)
        return self._full[obj_id]

    def low(self, obj_id):
        from models.strawberry import EVAL_RES

        if obj_id not in self._eval:
            self._eval[obj_id] = self._build(obj_id, EVAL_RES)
        return self._eval[obj_id]

    def proxy(self, obj_id):
        """The low-poly convex collision proxy (vertices mm, triangles) of the full mesh, built once."""
        from .proxies import convex_proxy

        if obj_id not in self._proxy:
            self._proxy[obj_id] = convex_proxy(self.full(obj_id).vertices)
        return self._proxy[obj_id]

    def blender_mesh(self, obj_id):
        """A bpy mesh shared by all instances of obj_id in the current .blend, and the body's z range (m)."""
        import bpy

        from models.blender import MM, mesh_data

        me = self._bpy.get(obj_id)
        try:
            alive = me is not None and me.name in bpy.data.meshes
        except ReferenceError:  # freed by the next scene's reset
            alive = False
        if not alive:
            m = self.full(obj_id)
            me = mesh_data(f"strawberry_{obj_id:06d}", m.vertices, m.faces, m.part, m.uv)
            for _ in range(3):
                me.materials.append(None)
            self._bpy[obj_id] = me
        zr = tuple(z * MM for z in self.full(obj_id).body_z_range_mm())
        return me, zr

    def radius_m(self, obj_id) -> float:
        v = self.low(obj_id).vertices
        return float(np.linalg.norm(v, axis=1).max()) * 1e-3


@dataclass
class Intrinsics:
    K: np.ndarray
    width: int
    height: int

    @classmethod
    def from_cfg(cls, cfg: Config):
        fx, fy, cx, cy = cfg.camera.intrinsics()
        return cls(np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1.0]]), cfg.camera.width, cfg.camera.height)
