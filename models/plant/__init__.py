"""Procedural strawberry plant geometry, bpy-free (numpy only at import time).

A plant is a pure function of ``PlantParams``: a crown at the origin (+Z up, ground at z = 0), petioles
(curved tubes) each carrying a trifoliate leaf (three ovate, serrated leaflets, each a thin closed solid
with a midrib fold and a gentle curl), and peduncles that branch into pedicels ending at *berry slots*:
the pedicel's end point and its end direction (mm, pointing along the pedicel, roughly downwards), where a
berry from ``models.strawberry`` hangs by its stem top.

Parts (per-face ``part`` ids): 0 crown, 1 petiole, 2 leaf, 3 peduncle/pedicel.

The package's modules, one job each: ``params`` (PlantParams, ranges, morphology, sampling), ``mesh`` (the
built plant as data), ``build`` (``build_plant``: crown, then ``leaves`` with their ``leaflets``, then
``trusses``; stalks are ``tubes``, the ``floor`` holds what would go below it), ``placement`` (berries hung on
a plant, with the clearances of ``clearance``), ``flowers`` and ``rotations``. The names below are the
package's public interface.
"""

from .build import build_plant
from .flowers import FLOWER_CENTRE, FLOWER_PETAL, build_flower
from .leaflets import TOOTH_SPAN, leaflet_halfwidth
from .leaves import leaf_sag_deg
from .mesh import PART_CROWN, PART_LEAF, PART_PEDICEL, PART_PETIOLE, BerrySlot, Leaflet, PlantMesh
from .params import (
    DEFAULT_RANGES,
    OPTIONAL_RANGES,
    RANGE_KEYS,
    REST_HEIGHT_MM,
    PlantParams,
    sample_plant_params,
)
from .placement import (
    PlacedBerry,
    berries_clear,
    berry_body,
    berry_stem_top,
    leaf_clearance,
    lie_on_floor,
    place_berries,
    smallest_swing,
)
from .tubes import tube

__all__ = [
    "DEFAULT_RANGES",
    "FLOWER_CENTRE",
    "FLOWER_PETAL",
    "OPTIONAL_RANGES",
    "PART_CROWN",
    "PART_LEAF",
    "PART_PEDICEL",
    "PART_PETIOLE",
    "RANGE_KEYS",
    "REST_HEIGHT_MM",
    "TOOTH_SPAN",
    "BerrySlot",
    "Leaflet",
    "PlacedBerry",
    "PlantMesh",
    "PlantParams",
    "berries_clear",
    "berry_body",
    "berry_stem_top",
    "build_flower",
    "build_plant",
    "leaf_clearance",
    "leaf_sag_deg",
    "leaflet_halfwidth",
    "lie_on_floor",
    "place_berries",
    "sample_plant_params",
    "smallest_swing",
    "tube",
]
