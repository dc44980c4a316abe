"""A built strawberry as data (``StrawberryMesh``, its parts) and its skin as a closed trimesh."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .params import StrawberryParams

PART_SKIN, PART_ACHENE, PART_LEAF = 0, 1, 2


@dataclass
class StrawberryMesh:
    """A built strawberry (:func:`build_strawberry`): vertices (mm), counter-clockwise triangles, a part id
    per face (skin, achene, leaf), UVs, the parameters it was built from, the achene centres, sepal tips and
    stem centreline, and where the model frame's origin lies in the construction frame.
    ``body_z_range_mm`` gives the skin's z extent (mm)."""

    vertices: np.ndarray  # (N, 3) float64, mm
    faces: np.ndarray  # (M, 3) int64, counter-clockwise seen from outside
    part: np.ndarray  # (M,) uint8 part id per face
    uv: np.ndarray  # (N, 2) float64
    params: StrawberryParams
    achene_centers: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    sepal_tips: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    # the stem's centreline from where it leaves the calyx to its cut end (n, 3), mm; empty without a stem
    stem_centreline: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    # where the model frame's origin (3D bbox centre) lies in the construction frame, mm
    origin_mm: np.ndarray = field(default_factory=lambda: np.zeros(3))
    # the last ``stem_faces`` faces are the stem stub (part "leaf" like the sepals; the part labels tell them apart)
    stem_faces: int = 0

    def body_z_range_mm(self) -> tuple[float, float]:
        """The skin's lowest and highest z (mm)."""
        z = self.vertices[np.unique(self.faces[self.part == PART_SKIN]), 2]
        return float(z.min()), float(z.max())
