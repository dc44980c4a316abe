"""A strawberry's parameters (``StrawberryParams``), the shape families, the mesh resolutions and the
canonical variants; ``sample_params`` draws a plausible berry."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

# Body shape families: profile exponents and modifiers (see ``_profile_radius``).
SHAPES = {
    #              tip exp, top exp, taper, neck, lobes, aspect range (length / diameter)
    "globose": dict(a=0.50, b=0.42, k=0.00, neck=0.00, lobe=0.00, flat=1.00, aspect=(1.00, 1.08)),
    "conic": dict(a=0.78, b=0.36, k=0.55, neck=0.00, lobe=0.00, flat=1.00, aspect=(1.12, 1.25)),
    "long_conic": dict(a=0.85, b=0.34, k=0.70, neck=0.00, lobe=0.00, flat=1.00, aspect=(1.30, 1.40)),
    "wedge": dict(a=0.95, b=0.28, k=1.00, neck=0.00, lobe=0.00, flat=0.84, aspect=(1.10, 1.22)),
    "necked": dict(a=0.72, b=0.40, k=0.45, neck=0.16, lobe=0.00, flat=1.00, aspect=(1.20, 1.35)),
    "heart": dict(a=0.70, b=0.33, k=0.85, neck=0.00, lobe=0.09, flat=0.92, aspect=(1.00, 1.12)),
}

# The six canonical variants: fixed name -> (shape, seed). Their geometry never changes between releases
# unless this table or the sampler changes, which the tests pin.
CANONICAL_VARIANTS = {
    "conic": ("conic", 101),
    "globose": ("globose", 202),
    "wedge": ("wedge", 303),
    "long_conic": ("long_conic", 404),
    "necked": ("necked", 505),
    "heart": ("heart", 606),
}


@dataclass(frozen=True)
class Resolution:
    """The mesh resolution of a strawberry: rings (tip to top) and segments (around the axis) of the body,
    the segments of each achene's ellipsoid, and the sepal and stem subdivisions. ``FULL_RES`` is the stored and rendered model's,
    ``EVAL_RES`` the lighter models_eval one's."""

    rings: int = 120  # body rings from tip to top
    segments: int = 144  # body segments around the axis
    seed_segments: int = 6
    sepal_along: int = 14
    sepal_across: int = 7
    stem_along: int = 24
    stem_around: int = 10


FULL_RES = Resolution()
EVAL_RES = Resolution(
    rings=40, segments=48, seed_segments=0, sepal_along=6, sepal_across=3, stem_along=8, stem_around=6
)


@dataclass(frozen=True)
class StrawberryParams:
    """Everything the geometry depends on. Sampled by ``sample_params``; editable by hand or the add-on."""

    shape: str = "conic"
    length_mm: float = 34.0
    diameter_mm: float = 28.0
    irregularity: float = 0.03  # relative amplitude of low-frequency bumps on the body
    achene_count: int = 300
    spirals: tuple[int, int] = (19, 20)  # parastichies each way
    pit_depth_mm: float = 0.30
    sepal_count: int = 10
    sepal_length_mm: float = 9.0
    sepal_width_mm: float = 3.2
    sepal_bend_mm: float = 2.5  # strength of the proportional edit on each sepal
    stem: bool = True
    stem_length_mm: float = 22.0
    stem_radius_mm: float = 1.2
    stem_curvature: float = 0.35
    seed: int = 0  # drives bumps, seeds' sizes and the stem's irregularities
    sepal_seed: int = -1  # drives the sepals' shapes and bends; -1: use ``seed``
    # proportional edits applied after building, in order: (cx, cy, cz, dx, dy, dz, radius, falloff), mm
    edits: tuple = ()

    def replace(self, **kw) -> StrawberryParams:
        """A copy with the fields in ``kw`` changed."""
        return dataclasses.replace(self, **kw)

    def to_dict(self) -> dict:
        """The parameters as a JSON-ready dict (``from_dict`` reads it back)."""
        d = dataclasses.asdict(self)
        d["spirals"] = list(self.spirals)
        d["edits"] = [list(e) for e in self.edits]
        return d

    @classmethod
    def from_dict(cls, d: dict) -> StrawberryParams:
        """The parameters of a dict from ``to_dict``; raises ValueError naming unknown keys."""
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = set(d) - known
        if unknown:
            raise ValueError(f"unknown strawberry parameter(s) {sorted(unknown)}; allowed: {sorted(known)}")
        d = dict(d)
        if "spirals" in d:
            d["spirals"] = tuple(int(s) for s in d["spirals"])
        if "edits" in d:
            d["edits"] = tuple(tuple(e) for e in d["edits"])
        return cls(**d)

    def validate(self) -> None:
        """Returns None when every field is in its bounds; raises ValueError naming the first that is not."""
        if self.shape not in SHAPES:
            raise ValueError(f"shape must be one of {sorted(SHAPES)}, got {self.shape!r}")
        for name, lo, hi in (
            ("length_mm", 5, 120),
            ("diameter_mm", 5, 120),
            ("achene_count", 0, 2000),
            ("sepal_count", 0, 24),
            ("irregularity", 0, 0.2),
        ):
            v = getattr(self, name)
            if not lo <= v <= hi:
                raise ValueError(f"{name} must be in [{lo}, {hi}], got {v}")


def sample_params(
    rng: np.random.Generator, shape: str | None = None, seed: int | None = None
) -> StrawberryParams:
    """Draw a random but plausible strawberry (sizes from the literature on cultivated strawberries)."""
    if shape is None:
        shape = str(rng.choice(sorted(SHAPES)))
    if shape not in SHAPES:
        raise ValueError(f"shape must be one of {sorted(SHAPES)}, got {shape!r}")
    lo, hi = SHAPES[shape]["aspect"]
    length = float(rng.uniform(27.0, 43.0))
    aspect = float(rng.uniform(lo, hi))
    m = int(rng.integers(18, 21))
    n = m + int(rng.integers(0, 3))
    return StrawberryParams(
        shape=shape,
        length_mm=round(length, 3),
        diameter_mm=round(length / aspect, 3),
        irregularity=round(float(rng.uniform(0.015, 0.045)), 4),
        achene_count=int(rng.integers(220, 380)),
        spirals=(m, n),
        pit_depth_mm=round(float(rng.uniform(0.22, 0.38)), 3),
        sepal_count=int(rng.integers(9, 13)),
        sepal_length_mm=round(float(rng.uniform(0.30, 0.42) * length), 3),
        # broad, lanceolate sepals: about half as wide as long at their widest (a calyx of overlapping
        # sepals, not a ring of grass blades)
        sepal_width_mm=round(float(rng.uniform(0.42, 0.58) * 0.36 * length), 3),
        sepal_bend_mm=round(float(rng.uniform(1.5, 3.5)), 3),
        stem=True,
        # the stub of pedicel a picked berry keeps (or, on a plant, its first centimetre), bent, not a rod
        stem_length_mm=round(float(rng.uniform(6.0, 12.0)), 3),
        stem_radius_mm=round(float(rng.uniform(0.9, 1.3)), 3),
        stem_curvature=round(float(rng.uniform(0.3, 0.8)), 3),
        seed=int(rng.integers(0, 2**31 - 1)) if seed is None else int(seed),
    )


def canonical_params(name: str) -> StrawberryParams:
    """The parameters of the canonical variant ``name`` (a key of ``CANONICAL_VARIANTS``: ``conic``,
    ``globose``, ``wedge``, ...), drawn with its fixed seed, so the same on every call. Raises ValueError for
    an unknown name."""
    if name not in CANONICAL_VARIANTS:
        raise ValueError(f"unknown variant {name!r}; canonical variants: {list(CANONICAL_VARIANTS)}")
    shape, seed = CANONICAL_VARIANTS[name]
    return sample_params(np.random.default_rng(seed), shape=shape, seed=seed)


def variant_params(index: int, base_seed: int = 0) -> tuple[str, StrawberryParams]:
    """Variant ``index``: the six canonical ones first, then seeded random ones."""
    names = list(CANONICAL_VARIANTS)
    if index < len(names):
        return names[index], canonical_params(names[index])
    seq = np.random.SeedSequence([base_seed, index])
    rng = np.random.default_rng(seq)
    p = sample_params(rng)
    return f"{p.shape}_{index:03d}", p
