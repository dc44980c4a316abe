"""``build_strawberry``: a strawberry's mesh from its parameters, in the model frame (BOP's: the centre of
the full-resolution model's bounding box at the origin)."""

from __future__ import annotations

import numpy as np

from ..deform import proportional_edit
from .achenes import achene_meshes, pitted, place_achenes
from .body import BodySurface, body_mesh
from .calyx import sepals, stem
from .mesh import PART_ACHENE, PART_LEAF, PART_SKIN, StrawberryMesh
from .params import FULL_RES, Resolution, StrawberryParams
from .primitives import orient_outward


def build_strawberry(p: StrawberryParams, res: Resolution = FULL_RES) -> StrawberryMesh:
    """Build the mesh of a strawberry from its parameters (pure function of ``p`` and ``res``).

    The mesh is in the model frame: origin at the centre of the full-resolution model's 3D bounding box.
    """
    m = _build_construction(p, res)
    if res == FULL_RES:
        origin = _bbox_centre(m.vertices)
        _remember_origin(p, origin)
    else:
        origin = model_origin(p)
    m.vertices = m.vertices - origin
    m.achene_centers = m.achene_centers - origin
    m.sepal_tips = m.sepal_tips - origin
    m.stem_centreline = m.stem_centreline - origin
    m.origin_mm = origin
    return m


def _bbox_centre(v: np.ndarray) -> np.ndarray:
    """The centre of the vertices' axis-aligned bounding box."""
    return 0.5 * (v.min(0) + v.max(0))


# model frame origins by parameters, most recent last: a full build records its own, so that building the
# lighter meshes after it needs no second full build
_ORIGINS: dict[StrawberryParams, tuple] = {}
_ORIGINS_KEPT = 256


def _remember_origin(p: StrawberryParams, origin: np.ndarray) -> tuple:
    o = tuple(float(x) for x in origin)
    _ORIGINS.pop(p, None)
    _ORIGINS[p] = o
    while len(_ORIGINS) > _ORIGINS_KEPT:
        del _ORIGINS[next(iter(_ORIGINS))]
    return o


def _model_origin(p: StrawberryParams) -> tuple:
    """``model_origin`` as a tuple: a recorded one, or the full-resolution model built for it."""
    o = _ORIGINS.get(p)
    if o is None:
        o = _remember_origin(p, _bbox_centre(_build_construction(p, FULL_RES).vertices))
    return o


def model_origin(p: StrawberryParams) -> np.ndarray:
    """The model frame's origin (centre of the full-resolution 3D bounding box) in construction coordinates."""
    return np.array(_model_origin(p))


class _Parts:
    """The parts of a strawberry mesh as they are added: vertices, faces (offset as they are appended), a part
    id per face and UVs."""

    def __init__(self):
        self.V, self.F, self.P, self.UV = [], [], [], []
        self.n = 0

    def add(self, v: np.ndarray, f: np.ndarray, part: int, uv: np.ndarray) -> None:
        """Append a part: its vertices, faces indexing them from 0, its part id and UVs; returns None."""
        self.V.append(v)
        self.F.append(f + self.n)
        self.P.append(np.full(len(f), part, np.uint8))
        self.UV.append(uv)
        self.n += len(v)


def _build_construction(p: StrawberryParams, res: Resolution) -> StrawberryMesh:
    """The strawberry of ``p`` at ``res`` in the construction frame: the pitted body, the achenes, the sepals,
    the stem, then the recorded proportional edits. Raises ValueError for bad parameters or edits."""
    p.validate()
    surf = BodySurface(p)
    sepal_rng = np.random.default_rng(
        np.random.SeedSequence([p.seed if p.sepal_seed < 0 else p.sepal_seed, 2])
    )
    stem_rng = np.random.default_rng(np.random.SeedSequence([p.seed, 4]))

    verts, faces, uv, tpar, thpar = body_mesh(surf, res)
    faces = orient_outward(verts, faces)
    achenes = place_achenes(surf, p)
    if len(achenes.centers) and p.pit_depth_mm > 0:
        verts = pitted(verts, surf, p, achenes, tpar, thpar)
    parts = _Parts()
    parts.add(verts, faces, PART_SKIN, uv * np.array([1.0, 1.0]))
    if len(achenes.centers) and res.seed_segments > 0:
        av, af, auv = achene_meshes(surf, p, res, achenes)
        parts.add(av, af, PART_ACHENE, auv)
    sep_parts, tips = sepals(surf, p, res, sepal_rng)
    for sv, sf, suv in sep_parts:
        parts.add(sv, orient_outward(sv, sf), PART_LEAF, suv)
    stem_centre, stem_faces = np.zeros((0, 3)), 0
    if p.stem:
        sv, sf, suv, stem_centre = stem(surf, p, res, stem_rng)
        parts.add(sv, sf, PART_LEAF, suv)
        stem_faces = len(sf)
    return StrawberryMesh(
        vertices=_edited(np.concatenate(parts.V).astype(np.float64), p.edits),
        faces=np.concatenate(parts.F).astype(np.int64),
        part=np.concatenate(parts.P),
        uv=np.concatenate(parts.UV).astype(np.float64),
        params=p,
        achene_centers=achenes.centers,
        sepal_tips=tips,
        stem_centreline=stem_centre,
        stem_faces=stem_faces,
    )


def _edited(vertices: np.ndarray, edits: tuple) -> np.ndarray:
    """``vertices`` after the recorded proportional edits, in order; raises ValueError for a malformed edit."""
    for e in edits:
        if len(e) != 8:
            raise ValueError(f"an edit is (cx, cy, cz, dx, dy, dz, radius, falloff), got {e!r}")
        vertices = proportional_edit(vertices, e[0:3], e[3:6], float(e[6]), str(e[7]))
    return vertices


def vary_shape(
    vertices: np.ndarray,
    rng: np.random.Generator,
    strength: float,
    radius: float,
    center=None,
    falloff: str = "smooth",
):
    """Public shape-variation tool on any vertex array (the body included): one proportional edit."""
    from ..deform import random_edit

    return random_edit(vertices, rng, strength, radius, center=center, falloff=falloff)
