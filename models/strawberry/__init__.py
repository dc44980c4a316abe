"""Procedural strawberry geometry, bpy-free.

A strawberry is built from a plain parameter record (``StrawberryParams``) and is a pure function of it:
the same parameters give bit-identical vertices in any process. All lengths are millimetres; the model's
long axis is +Z (tip at -Z, calyx and stem at +Z).

Two frames: the *construction frame* has the body's axis on Z and its centre at the origin (parameters and
recorded edits live there); the *model frame*, BOP's, which every built mesh is returned in, is the
construction frame shifted so that the centre of the full-resolution model's 3D bounding box is the origin.
``model_origin(p)`` is that centre in construction coordinates, the same for every resolution of one
strawberry, so ``models/`` and ``models_eval/`` share a frame.

Parts (per-face ``part`` ids, also the Blender material slots):
  0 skin (body), 1 achenes (seeds), 2 leaves (sepals and stem share one material).

The package's modules, one job each: ``params`` (StrawberryParams, shapes, resolutions, canonical variants,
sampling), ``mesh`` (the built berry as data), ``body`` (the parametric body surface and its mesh),
``achenes`` (lattice, pits, achene meshes), ``calyx`` (sepals and stem), ``primitives`` (mesh helpers shared
with the plant and the distractors) and ``build`` (``build_strawberry``, the model frame). The names below
are the package's public interface.
"""

from .achenes import achene_lattice
from .body import BodySurface
from .build import build_strawberry, model_origin, vary_shape
from .mesh import PART_ACHENE, PART_LEAF, PART_SKIN, StrawberryMesh
from .params import (
    CANONICAL_VARIANTS,
    EVAL_RES,
    FULL_RES,
    SHAPES,
    Resolution,
    StrawberryParams,
    canonical_params,
    sample_params,
    variant_params,
)
from .primitives import closed_sheet, ellipsoid, grid_faces, nearest_distance, orient_outward

__all__ = [
    "CANONICAL_VARIANTS",
    "EVAL_RES",
    "FULL_RES",
    "PART_ACHENE",
    "PART_LEAF",
    "PART_SKIN",
    "SHAPES",
    "BodySurface",
    "Resolution",
    "StrawberryMesh",
    "StrawberryParams",
    "achene_lattice",
    "build_strawberry",
    "canonical_params",
    "closed_sheet",
    "ellipsoid",
    "grid_faces",
    "model_origin",
    "nearest_distance",
    "orient_outward",
    "sample_params",
    "variant_params",
    "vary_shape",
]
