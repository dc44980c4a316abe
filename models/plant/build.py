"""``build_plant``: a plant's mesh from its parameters: the crown, then the leaves (``leaves``), then the
trusses with their berry slots (``trusses``), in that order (the order fixes the random draws and the faces)."""

from __future__ import annotations

import numpy as np

from ..strawberry import ellipsoid, orient_outward
from .leaves import Crown, add_leaves
from .mesh import PART_CROWN, MeshBuilder, PlantMesh
from .params import PlantParams
from .trusses import add_trusses


def build_plant(p: PlantParams) -> PlantMesh:
    """Build a plant's mesh from its parameters (pure function of ``p``); mm, crown base at the origin.

    Returns the ``PlantMesh``; raises ValueError when ``p`` is out of its bounds (``PlantParams.validate``).
    """
    p.validate()
    rng = np.random.default_rng(np.random.SeedSequence([int(p.seed), 11]))
    b = MeshBuilder()
    crown = _add_crown(b, p)
    leaflets = add_leaves(b, p, rng, crown)
    slots = add_trusses(b, p, rng, crown)
    return PlantMesh(
        vertices=np.concatenate(b.V).astype(np.float64),
        faces=np.concatenate(b.F).astype(np.int64),
        part=np.concatenate(b.P),
        params=p,
        slots=slots,
        leaflets=leaflets,
        leaf_count=int(p.leaf_count),
    )


def _add_crown(b: MeshBuilder, p: PlantParams) -> Crown:
    """Append the crown, a squat ellipsoid at the base, to ``b``; returns where the organs leave it."""
    ev, ef = ellipsoid(16)
    cr = p.crown_radius_mm
    ev = ev[:, [1, 2, 0]] * np.array([cr, cr, 0.9 * cr]) + np.array([0, 0, 0.9 * cr])
    b.add(ev, orient_outward(ev, ef), PART_CROWN)
    return Crown(cr, 1.6 * cr)
