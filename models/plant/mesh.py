"""A built plant as data: its mesh with a part id per face, its berry slots and leaflets, and the builder
that appends parts to it."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from common import fixedmath as fm

from .params import PlantParams

PART_CROWN, PART_PETIOLE, PART_LEAF, PART_PEDICEL = 0, 1, 2, 3


@dataclass
class BerrySlot:
    """Where a berry hangs on a plant: the pedicel's end (mm, plant frame) and its outward direction, the
    truss, the pedicel's faces and centreline, and whether the berry rests on the plant's floor."""

    point_mm: np.ndarray  # pedicel end (3,)
    direction: np.ndarray  # unit tangent of the pedicel at its end, pointing out of the pedicel
    truss: int = 0
    face_range: tuple[int, int] = (0, 0)  # the pedicel tube's faces [start, stop) in PlantMesh.faces
    centreline: np.ndarray | None = None  # (n, 3) the pedicel's centreline, from the peduncle to this end
    rests: bool = False  # the pedicel ends on the plant's floor: its berry lies on the surface

    def point_from_end(self, d_mm: float) -> tuple[np.ndarray, np.ndarray]:
        """The centreline point ``d_mm`` (arc length) back from the pedicel's end, and the unit tangent
        there (pointing towards the end): where a harvester cuts the pedicel, and along which axis."""
        c = self.centreline
        seg = fm.norm(np.diff(c, axis=0), axis=1)
        back = np.concatenate([[0.0], np.cumsum(seg[::-1])])  # arc length from the end, per reversed point
        k = int(np.searchsorted(back, d_mm))
        k = min(max(k, 1), len(c) - 1)
        a, b = c[::-1][k - 1], c[::-1][k]  # a nearer the end
        f = (d_mm - back[k - 1]) / max(back[k] - back[k - 1], 1e-12)
        f = float(np.clip(f, 0.0, 1.0))
        tang = a - b
        return a + f * (b - a), tang / fm.norm(tang)


@dataclass
class Leaflet:
    """One leaflet of a built plant: its faces ``[start, stop)`` in :class:`PlantMesh`, the vertex grid of its
    upper sheet and its number of marginal teeth."""

    face_range: tuple[int, int]  # [start, stop) into PlantMesh.faces
    grid: np.ndarray  # (rows, cols) vertex indices of the upper sheet; column 0 and -1 are the margins
    teeth: int = 0


@dataclass
class PlantMesh:
    """A built strawberry plant without its berries: vertices (mm), triangles with a part id per face (crown,
    petiole, leaf, pedicel), its parameters, the berry slots, the leaflets and the leaf count."""

    vertices: np.ndarray
    faces: np.ndarray
    part: np.ndarray
    params: PlantParams
    slots: list = field(default_factory=list)
    leaflets: list = field(default_factory=list)
    leaf_count: int = 0


class MeshBuilder:
    """Collects a plant's parts (vertices, faces, one part id per face) as they are built, in order."""

    def __init__(self):
        self.V, self.F, self.P = [], [], []
        self.n = 0
        self.nf = 0

    def add(self, v, f, part):
        """Append a part's vertices and faces (indices into ``v``); returns its faces' range [start, stop)."""
        self.V.append(v)
        self.F.append(f + self.n)
        self.P.append(np.full(len(f), part, np.uint8))
        start = self.nf
        self.n += len(v)
        self.nf += len(f)
        return start, self.nf
