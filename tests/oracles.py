"""Independent computations the tests compare the library against, kept out of the library (nothing there
needs them): mesh parts as trimeshes, how far a mesh pokes out of its convex proxy, the sensor's noise law,
the stereo depth error law, an EXR read with OpenEXR, the skin shader's base colour and a plant's clearance.
Each takes plain inputs and imports what it needs inside, so a base install can import the module."""

from __future__ import annotations

import functools

import numpy as np


def face_submesh(vertices: np.ndarray, faces: np.ndarray, face_mask: np.ndarray):
    """The faces selected by ``face_mask`` (and only the vertices they use) as a ``trimesh.Trimesh``."""
    import trimesh

    f = np.asarray(faces)[face_mask]
    used = np.unique(f)
    remap = np.full(len(vertices), -1)
    remap[used] = np.arange(len(used))
    return trimesh.Trimesh(np.asarray(vertices)[used], remap[f], process=False)


def berry_body(mesh):
    """A StrawberryMesh's skin faces as their own (closed) trimesh, model frame, mm."""
    from models.strawberry import PART_SKIN

    return face_submesh(mesh.vertices, mesh.faces, mesh.part == PART_SKIN)


def proxy_gap(vertices, proxy_vertices) -> float:
    """How far a mesh reaches outside a convex proxy: the largest distance (mesh units) of one of its vertices
    beyond the proxy's hull planes, 0 when all lie inside."""
    from scipy.spatial import ConvexHull

    h = ConvexHull(np.asarray(proxy_vertices, dtype=np.float64))
    v = np.asarray(vertices, dtype=np.float64)
    return float(max(0.0, (v @ h.equations[:, :3].T + h.equations[:, 3]).max()))


def noise_variance(x, full_well_e: float, read_noise_e: float, gain: float) -> np.ndarray:
    """The variance of a linear value ``x`` under shot and read noise: x g / fw + (read g / fw)^2 (one
    electron is g / fw in linear units; shot noise has the electrons' count as variance)."""
    per_e = gain / full_well_e
    return np.asarray(x) * per_e + (read_noise_e * per_e) ** 2


def stereo_rms_mm(preset, z_mm):
    """The stereo depth error law RMS_z = z^2 * subpixel / (f_px * baseline) in mm, for depths in mm, from a
    sensor preset's datasheet figures (its depth imager's focal length at native resolution)."""
    f_px = preset.depth.focal_px(preset.depth.width, preset.depth.height)[0]
    return np.asarray(z_mm) ** 2 * preset.subpixel_px / (f_px * preset.baseline_m * 1000.0)


def read_exr(path) -> dict[str, np.ndarray]:
    """Every channel of a single-part EXR file, read with OpenEXR: {channel name: (H, W) array}."""
    import OpenEXR

    with OpenEXR.File(str(path), separate_channels=True) as f:
        return {k: np.asarray(c.pixels) for k, c in f.channels().items()}


def group_node(mat):
    """The node-group node of a Blender material (the first ``ShaderNodeGroup``); LookupError when none."""
    for n in mat.node_tree.nodes:
        if n.bl_idname == "ShaderNodeGroup":
            return n
    raise LookupError(f"material {mat.name!r} has no node group")


@functools.cache
def _linear_skin_stops():
    """The palette's skin ramp stops in linear light, converted once (the conversion is most of a colour)."""
    from materials import palette

    return palette.linear_stops(palette.SKIN_STOPS_SRGB)


def skin_base_srgb(ripeness: float, rnd: float, hue_jitter: float, value_jitter: float) -> np.ndarray:
    """The sRGB base colour the skin shader gives a berry instance: the palette's ripeness ramp at its
    ripeness, its hue moved by ``hue_jitter * (2 rnd - 1)`` and its value scaled by ``1 + value_jitter *
    (2 fract(7.31 rnd) - 1)`` (Blender's Hue/Saturation/Value node on the linear colour)."""
    import colorsys

    from materials import palette

    lin = palette.ramp(_linear_skin_stops(), ripeness)
    rnd2 = (rnd * 7.31) % 1.0
    h, s, v = colorsys.rgb_to_hsv(*(float(x) for x in lin))
    h = (h + hue_jitter * (2 * rnd - 1)) % 1.0
    out = np.array(colorsys.hsv_to_rgb(h, s, v * (1.0 + value_jitter * (2 * rnd2 - 1))))
    return palette.linear_to_srgb(out)


def min_leaf_clearance(plant, berry_meshes, placed) -> float:
    """The smallest signed clearance (mm) between any placed berry's body and the plant's leaves (negative:
    a penetration depth; capped at 10 mm), ``placed`` being what ``place_berries`` returned for
    ``berry_meshes``."""
    from models.plant import leaf_clearance

    return min([10.0] + [leaf_clearance(plant, berry_meshes[pb.berry], pb.R, pb.t) for pb in placed])
