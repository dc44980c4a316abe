"""Thin bpy adapter: a ``StrawberryMesh`` (mm) becomes a Blender object (m) with material slots and UVs."""

from __future__ import annotations

import json

import numpy as np

MM = 0.001


def mesh_data(
    name: str, vertices_mm: np.ndarray, faces: np.ndarray, material_index=None, uv=None, smooth: bool = True
):
    """Create a bpy mesh datablock from arrays (fast path with foreach_set)."""
    import bpy

    me = bpy.data.meshes.new(name)
    v = np.asarray(vertices_mm, dtype=np.float64) * MM
    f = np.asarray(faces, dtype=np.int64)
    me.vertices.add(len(v))
    me.vertices.foreach_set("co", v.astype(np.float32).ravel())
    me.loops.add(f.size)
    me.loops.foreach_set("vertex_index", f.astype(np.int32).ravel())
    me.polygons.add(len(f))
    me.polygons.foreach_set("loop_start", (np.arange(len(f)) * 3).astype(np.int32))
    me.polygons.foreach_set("loop_total", np.full(len(f), 3, np.int32))
    if material_index is not None:
        me.polygons.foreach_set("material_index", np.asarray(material_index, np.int32))
    if smooth:
        me.polygons.foreach_set("use_smooth", np.ones(len(f), dtype=bool))
    if uv is not None:
        layer = me.uv_layers.new(name="UVMap")
        layer.data.foreach_set("uv", np.asarray(uv, np.float32)[f.ravel()].ravel())
    me.update(calc_edges=True)
    me.validate(verbose=False)
    return me


def strawberry_object(mesh, name: str, materials=(), collection=None):
    """Link a Blender object for ``mesh`` (a models.strawberry.StrawberryMesh); materials in part order."""
    import bpy

    me = mesh_data(name, mesh.vertices, mesh.faces, mesh.part, mesh.uv)
    for m in materials:
        me.materials.append(m)
    obj = bpy.data.objects.new(name, me)
    (collection or bpy.context.scene.collection).objects.link(obj)
    obj["strawberry_params"] = json.dumps(mesh.params.to_dict(), sort_keys=True)
    return obj


def object_vertices_mm(obj) -> np.ndarray:
    """Vertex positions of a mesh object in its local frame, in mm (float64 from the float32 mesh)."""
    me = obj.data
    co = np.empty(len(me.vertices) * 3, dtype=np.float32)
    me.vertices.foreach_get("co", co)
    return co.reshape(-1, 3).astype(np.float64) / MM


def set_object_vertices_mm(obj, vertices_mm: np.ndarray):
    me = obj.data
    me.vertices.foreach_set("co", (np.asarray(vertices_mm) * MM).astype(np.float32).ravel())
    me.update()
