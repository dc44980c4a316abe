"""What the add-on's operators do, on plain data (bpy-free, unit-testable).

The add-on keeps each strawberry's ``StrawberryParams`` as JSON on the object; every tool edits those
parameters and rebuilds the mesh from them, so what an artist makes is exactly reproducible by the headless
generator (``strawberries.assets`` pointing at the exported ``strawberry_variants.json``).
"""

from __future__ import annotations

import json

import numpy as np

from models.strawberry import (
    CANONICAL_VARIANTS,
    StrawberryParams,
    canonical_params,
    sample_params,
)

PARAMS_KEY = "strawberry_params"
SEEDED = "SEEDED"


def params_for(
    variant: str,
    seed: int = 0,
    size: float = 1.0,
    achene_count: int = -1,
    sepal_count: int = -1,
    stem: bool = True,
) -> StrawberryParams:
    """Parameters from the add-strawberry operator's properties (-1: keep the variant's own count)."""
    if variant == SEEDED:
        p = sample_params(np.random.default_rng(seed), seed=seed)
    elif variant in CANONICAL_VARIANTS:
        p = canonical_params(variant)
    else:
        raise ValueError(f"variant must be one of {list(CANONICAL_VARIANTS) + [SEEDED]}, got {variant!r}")
    kw = {"stem": bool(stem)}
    if size != 1.0:
        kw.update(
            length_mm=p.length_mm * size,
            diameter_mm=p.diameter_mm * size,
            sepal_length_mm=p.sepal_length_mm * size,
            sepal_width_mm=p.sepal_width_mm * size,
            stem_length_mm=p.stem_length_mm * size,
            stem_radius_mm=p.stem_radius_mm * size,
        )
    if achene_count >= 0:
        kw["achene_count"] = int(achene_count)
    if sepal_count >= 0:
        kw["sepal_count"] = int(sepal_count)
    return p.replace(**kw)


def dumps(p: StrawberryParams) -> str:
    return json.dumps(p.to_dict(), sort_keys=True)


def loads(s: str) -> StrawberryParams:
    return StrawberryParams.from_dict(json.loads(s))


def add_edit(
    p: StrawberryParams,
    vertices_mm: np.ndarray,
    rng: np.random.Generator,
    strength_mm: float,
    radius_mm: float,
    falloff: str = "smooth",
    center_mm=None,
) -> StrawberryParams:
    """Record one proportional edit: centre a random vertex (or ``center_mm``), random direction.

    ``vertices_mm`` and ``center_mm`` are in the model frame (the mesh as built); edits are recorded in the
    construction frame, which is the model frame shifted by ``model_origin(p)``.
    """
    from models.strawberry import model_origin

    if center_mm is None:
        center_mm = vertices_mm[int(rng.integers(len(vertices_mm)))]
    center_mm = np.asarray(center_mm, dtype=np.float64) + model_origin(p)
    d = rng.normal(size=3)
    d = d / (np.linalg.norm(d) + 1e-12) * float(strength_mm)
    edit = (*[float(x) for x in center_mm], *[float(x) for x in d], float(radius_mm), str(falloff))
    return p.replace(edits=tuple(p.edits) + (edit,))


def new_sepal_seed(p: StrawberryParams, rng: np.random.Generator) -> StrawberryParams:
    return p.replace(sepal_seed=int(rng.integers(0, 2**31 - 1)))
