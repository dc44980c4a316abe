"""A plant's parameters (``PlantParams``), their bounds, the sampling ranges and the published morphology
the presets stay inside; ``sample_plant_params`` draws one plant."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np


def _range(name: str, lo: float, hi: float):
    return name, lo, hi


# (field, lower bound, upper bound) for every numeric field; ranges (lo, hi) fields are checked per end.
_SCALARS = (
    _range("leaf_count", 1, 40),
    _range("petiole_length_mm", 20.0, 400.0),
    _range("petiole_radius_mm", 0.3, 5.0),
    _range("leaflet_length_mm", 10.0, 150.0),
    _range("leaflet_aspect", 0.3, 1.2),
    _range("teeth", 3, 25),
    _range("tooth_depth", 0.05, 0.3),
    _range("fold_deg", 0.0, 60.0),
    _range("curl", 0.0, 0.6),
    _range("leaf_thickness_mm", 0.05, 2.0),
    _range("truss_count", 0, 8),
    _range("berries_per_truss", 1, 6),
    _range("peduncle_length_mm", 20.0, 300.0),
    _range("pedicel_length_mm", 5.0, 120.0),
    _range("stalk_radius_mm", 0.3, 4.0),
    _range("crown_radius_mm", 2.0, 40.0),
    _range("leaf_lift_deg", -30.0, 80.0),
    _range("truss_droop", 0.0, 1.5),
    _range("truss_fan_deg", 0.0, 360.0),
    _range("petiole_spread_deg", 0.0, 40.0),
    _range("petiole_droop", 0.0, 1.5),
    _range("floor_mm", -1000.0, 1000.0),
    _range("edge_mm", -1000.0, 1000.0),
)


@dataclass(frozen=True)
class PlantParams:
    """Everything the plant's geometry depends on. Sampled by ``sample_plant_params``."""

    leaf_count: int = 6
    petiole_length_mm: float = 150.0
    petiole_radius_mm: float = 1.4
    leaflet_length_mm: float = 55.0
    leaflet_aspect: float = 0.68  # width / length of the central leaflet
    teeth: int = 12  # teeth on each side of a leaflet's margin
    tooth_depth: float = 0.08  # tooth depth relative to the local half-width
    fold_deg: float = 18.0  # midrib fold: each half rises by this angle (V shape)
    curl: float = 0.18  # downward curl of the tip, relative to the leaflet length
    leaf_thickness_mm: float = 0.3
    truss_count: int = 2
    berries_per_truss: int = 2
    peduncle_length_mm: float = 90.0
    pedicel_length_mm: float = 30.0
    stalk_radius_mm: float = 1.1
    crown_radius_mm: float = 9.0
    leaf_lift_deg: float = 25.0  # leaf blade's pitch above horizontal at the petiole tip
    truss_droop: float = 0.0  # 0: peduncles rise from the crown; 1: they arch over and hang ~0.8 length down
    truss_fan_deg: float = 360.0  # trusses spread evenly around the crown (360) or fan out to one side
    petiole_spread_deg: float = (
        0.0  # added to each petiole's lean from vertical (25-50 deg): a wider, lower rosette
    )
    # how far petioles bend under their blades: each leaf sags by 45 deg x petiole_droop x (petiole length /
    # 150 mm)^1.5 x (leaflet length / 55 mm)^2, so long petioles with big blades droop most (0: upright)
    petiole_droop: float = 0.0
    # the surface the plant stands on (z, mm; -1000: none) and its edge along +x (mm from the crown): leaves
    # and stalks that would go below the surface on the near side of the edge lie on it instead, trusses
    # there end ``REST_HEIGHT_MM`` above it (where a berry lying on the surface has its calyx); past the edge
    # (the aisle side) they hang free, and trusses fan out towards +x
    floor_mm: float = -1000.0
    edge_mm: float = 1000.0
    seed: int = 0  # drives per-organ variation (azimuths, lengths, bends)

    def replace(self, **kw) -> PlantParams:
        """A copy with the fields in ``kw`` changed."""
        return dataclasses.replace(self, **kw)

    def to_dict(self) -> dict:
        """The parameters as a JSON-ready dict (``from_dict`` reads it back)."""
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> PlantParams:
        """The parameters of a dict from ``to_dict``; raises ValueError naming unknown keys."""
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = set(d) - known
        if unknown:
            raise ValueError(f"unknown plant parameter(s) {sorted(unknown)}; allowed: {sorted(known)}")
        return cls(**d)

    def validate(self) -> None:
        """Returns None when every field is in its bounds; raises ValueError naming the first that is not."""
        for name, lo, hi in _SCALARS:
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)):
                raise ValueError(f"plant parameter {name} must be a number in [{lo}, {hi}], got {v!r}")
            if not np.isfinite(v) or not lo <= v <= hi:
                raise ValueError(f"plant parameter {name} must be in [{lo}, {hi}], got {v}")
        for name in ("leaf_count", "teeth", "truss_count", "berries_per_truss", "seed"):
            if int(getattr(self, name)) != getattr(self, name):
                raise ValueError(f"plant parameter {name} must be an integer, got {getattr(self, name)!r}")


# Ranges of ``sample_plant_params`` (a day-neutral cultivar in a table-top gutter, literature-sized).
DEFAULT_RANGES = {
    "leaf_count": (4, 9),
    "petiole_length_mm": (100.0, 190.0),
    "leaflet_length_mm": (40.0, 65.0),
    "leaflet_aspect": (0.6, 0.78),
    "teeth": (9, 15),
    "tooth_depth": (0.06, 0.12),
    "fold_deg": (10.0, 28.0),
    "curl": (0.08, 0.25),
    "truss_count": (1, 3),
    "berries_per_truss": (1, 3),
    "peduncle_length_mm": (70.0, 120.0),
    "pedicel_length_mm": (20.0, 40.0),
    "leaf_lift_deg": (10.0, 40.0),
}


# Ranges drawn only when given (so the default draws, and the plants they make, stay as they were).
OPTIONAL_RANGES = {
    "truss_droop": (0.0, 0.0),
    "truss_fan_deg": (360.0, 360.0),
    "petiole_spread_deg": (0.0, 0.0),
    "petiole_droop": (0.0, 0.0),
}
REST_HEIGHT_MM = 13.0  # a lying berry's calyx above the surface it lies on (about half its diameter)
RANGE_KEYS = tuple(sorted(set(DEFAULT_RANGES) | set(OPTIONAL_RANGES)))


def sample_plant_params(
    rng: np.random.Generator, ranges: dict | None = None, seed: int | None = None
) -> PlantParams:
    """Draw a plant; ``ranges`` overrides entries of ``DEFAULT_RANGES`` or adds ``OPTIONAL_RANGES`` ones
    (integers: inclusive ranges)."""
    r = dict(DEFAULT_RANGES)
    for k, v in (ranges or {}).items():
        if k not in RANGE_KEYS:
            raise ValueError(f"unknown plant range {k!r}; allowed: {list(RANGE_KEYS)}")
        if len(v) != 2 or not v[0] <= v[1]:
            raise ValueError(f"plant range {k} must be [lo, hi] with lo <= hi, got {v!r}")
        r[k] = tuple(v)
    ints = {"leaf_count", "teeth", "truss_count", "berries_per_truss"}
    kw = {}
    for k in sorted(r):
        lo, hi = r[k]
        kw[k] = int(rng.integers(int(lo), int(hi) + 1)) if k in ints else round(float(rng.uniform(lo, hi)), 3)
    kw["seed"] = int(rng.integers(0, 2**31 - 1)) if seed is None else int(seed)
    p = PlantParams(**kw)
    p.validate()
    return p
