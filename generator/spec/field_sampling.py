"""Sampling a ``field`` scene (``sample_field``): the support and its surfaces, the plant rows, the plants,
then the berries and flowers on them (``field_placement``), lights and world; the spec types are in
``field_spec``."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TypeVar

import numpy as np

from .config import Config, FieldCfg
from .field_placement import Planted, berry_pool, hang_berries, sample_flowers
from .field_spec import FieldSpec, PlantSpec, Surface
from .scene_spec import ProceduralBackground, scene_rngs, scene_seed_sequence

# sRGB tones (two per surface) and the procedural texture each surface is drawn with
SURFACES = {
    "substrate": ("soil", (0.24, 0.15, 0.08), (0.12, 0.07, 0.04)),  # coir / peat slab
    "plastic": ("concrete", (0.88, 0.88, 0.86), (0.70, 0.71, 0.70)),  # white-on-black gutter foil
    "mulch": ("concrete", (0.06, 0.06, 0.065), (0.03, 0.03, 0.035)),  # black plastic mulch
    "white_mulch": ("concrete", (0.80, 0.80, 0.78), (0.64, 0.64, 0.62)),  # white-on-black plastic mulch
    "straw": ("straw", (0.80, 0.68, 0.40), (0.42, 0.32, 0.15)),
    "soil": ("soil", (0.33, 0.23, 0.14), (0.18, 0.12, 0.07)),
    "concrete": ("concrete", (0.55, 0.55, 0.53), (0.42, 0.42, 0.40)),
    "groundcover": ("fabric", (0.85, 0.86, 0.84), (0.70, 0.71, 0.70)),  # white woven floor cover
    "steel": ("metal", (0.70, 0.70, 0.72), (0.55, 0.55, 0.58)),
    "gutter": ("concrete", (0.90, 0.90, 0.88), (0.78, 0.78, 0.76)),  # the gutter's sides (white)
    "bed_side": ("soil", (0.30, 0.21, 0.13), (0.12, 0.08, 0.05)),  # a raised bed's earth wall: clods, stones
}
# matte, embossed plastics: rough enough that the sun leaves no mirror hotspot on the mulch
_PLASTICS = ("plastic", "mulch", "white_mulch", "gutter")


def _surface(rng, name: str) -> Surface:
    from materials.backgrounds import _jitter_color

    kind, a, b = SURFACES[name]
    mat = {
        "kind": kind,
        "color_a": _jitter_color(rng, a, 0.02, 0.15, 0.15),
        "color_b": _jitter_color(rng, b, 0.02, 0.15, 0.15),
        "scale": float(rng.uniform(2.0, 5.0)),
        "roughness": float(rng.uniform(0.55, 0.8) if name in _PLASTICS else rng.uniform(0.7, 0.95)),
        "bump": float(
            rng.uniform(0.04, 0.12)
            if name in _PLASTICS or name == "steel"
            else rng.uniform(0.5, 0.9)
            if name == "bed_side"
            else rng.uniform(0.2, 0.5)
        ),
        "seed": float(rng.uniform(0, 1000)),
        "rotation": float(rng.uniform(0, np.pi)),
    }
    return Surface(name=name, material=ProceduralBackground(**mat))


_K = TypeVar("_K")


def _pick(rng, weights: dict[_K, float]) -> _K:
    keys = [k for k, w in weights.items() if w > 0]
    w = np.array([weights[k] for k in keys], dtype=np.float64)
    return keys[int(rng.choice(len(keys), p=w / w.sum()))]


def _support_box(spec_like) -> tuple[np.ndarray, np.ndarray]:
    h, w, L = spec_like["height"], spec_like["width"], spec_like["length"]
    return np.array([-L / 2, -w / 2, 0.0]), np.array([L / 2, w / 2, h])


@dataclass(frozen=True)
class _Site:
    """The support a field scene's plants stand on: its kind, size (m) and surfaces, and how far in from its
    aisle edge the plants stand (m, a range)."""

    support: str
    height: float
    width: float
    depth: float  # gutter: the channel's depth under its top; bed and ground: their height
    inset: tuple[float, float]
    top: Surface
    side: Surface
    ground: Surface


@dataclass(frozen=True)
class _Rows:
    """Where the plant rows run: (row, aisle-side y of the support it stands on) per row, the support boxes
    (lo, hi, world m) and the back row's own gutter (its aisle-side edge, or None), and the plants per row."""

    rows: list[tuple[int, float]]
    boxes: list[tuple[np.ndarray, np.ndarray]]
    back_y: float | None
    count: int
    spacing: float


def sample_field(cfg: Config, scene_id: int, attempt: int = 0, cache=None) -> FieldSpec:
    """Sample field scene ``scene_id`` (try ``attempt``) of a config with a ``field:`` section,
    deterministically from the config's seed, the scene id and the attempt: support, structure, plants, the
    berries placed on them, flowers, lights and world. ``cache`` (a ModelCache) keeps the built berry and
    plant meshes for the next scenes. Returns the ``FieldSpec``."""
    from .models import ModelCache
    from .worlds import sample_world

    fc = cfg.field
    assert fc is not None  # sample_spec samples a field scene only for a config with a field: section
    models_cache = cache if cache is not None else ModelCache(cfg)
    rng, cam_rng, cycles_seed = scene_rngs(cfg, scene_id, attempt)
    world_rng = np.random.default_rng(scene_seed_sequence(cfg, scene_id, attempt).spawn(4)[3])
    support = _pick(rng, fc.supports)
    structure = _pick(rng, fc.structure)
    site = _sample_site(rng, fc, support, structure)
    aisle = float(rng.uniform(*fc.aisle_width_m))
    n = int(rng.integers(fc.plants_per_row[0], fc.plants_per_row[1] + 1))
    spacing = float(rng.uniform(*fc.plant_spacing_m))
    length = n * spacing + 6.0  # the support runs on 3 m past the plants: its ends stay out of view
    rows = _sample_rows(rng, fc, site, length, (n, spacing))
    planted, plant_cache = _sample_plants(rng, fc, site, rows)
    placement = hang_berries(rng, planted, berry_pool(cfg, models_cache))
    flowers = sample_flowers(rng, fc, planted, placement.berries, models_cache)
    if cache is not None:
        cache.plants = plant_cache
    flash = float(rng.uniform(*fc.flash_strength_w)) if rng.random() < fc.flash else 0.0
    # whitewashed (shaded) greenhouse glass scatters most of the light it lets through
    roof_diffuse = float(rng.uniform(0.55, 0.9))
    return FieldSpec(
        scene_id=int(scene_id),
        seed=int(cfg.seed),
        attempt=int(attempt),
        strawberries=placement.berries,
        support=support,
        structure=structure,
        support_height_m=site.height,
        support_depth_m=site.depth,
        support_width_m=site.width,
        row_length_m=length,
        aisle_width_m=aisle,
        top=site.top,
        side=site.side,
        ground=site.ground,
        plants=planted.plants,
        flowers=flowers,
        pedicel_cut_mm=float(fc.pedicel_cut_mm),
        back_support_y_m=rows.back_y,
        roof_diffuse=roof_diffuse,
        flash_strength_w=flash,
        world=sample_world(world_rng, cfg.world),
        cycles_seed=cycles_seed,
        camera_seed=int(cam_rng.integers(0, 2**63 - 1)),
        placement={
            "dropped": placement.dropped,
            "worst_leaf_clearance_mm": round(float(placement.worst), 3),
            "resting": placement.resting,
        },
    )


def _sample_site(rng, fc: FieldCfg, support: str, structure: str) -> _Site:
    """The support's size and surfaces (a gutter on legs, a raised bed or a ground-grown row) and the ground's."""
    if support == "gutter":
        height = float(rng.uniform(*fc.gutter_height_m))
        width = float(rng.uniform(*fc.gutter_width_m))
        top = _surface(rng, str(fc.gutter_surfaces[int(rng.integers(len(fc.gutter_surfaces)))]))
        side = _surface(rng, "gutter")
        depth = float(rng.uniform(0.12, 0.18))
        inset = (0.02, 0.045)
    elif support == "bed":
        height = float(rng.uniform(*fc.bed_height_m))
        width = float(rng.uniform(*fc.bed_width_m))
        top = _surface(rng, str(fc.bed_surfaces[int(rng.integers(len(fc.bed_surfaces)))]))
        # plastic mulch drapes over the bed's sides; a soil or straw-covered bed shows its earth wall
        side = top if top.name == "mulch" else _surface(rng, "bed_side")
        depth = height
        inset = (0.03, 0.06)
    else:  # ground-grown: a low bed or a matted row; the plants stand back from its edge
        height = float(rng.uniform(*fc.ground_height_m))
        width = float(rng.uniform(*fc.ground_width_m))
        top = _surface(rng, str(fc.ground_surfaces[int(rng.integers(len(fc.ground_surfaces)))]))
        side = top if top.name != "straw" else _surface(rng, "bed_side")
        depth = height
        inset = (float(fc.ground_inset_m[0]), float(fc.ground_inset_m[1]))
    if support == "ground" and top.name == "straw":  # a matted row: straw in the furrow too
        ground = _surface(rng, "straw")
    else:
        ground = _surface(
            rng,
            ("groundcover" if rng.random() < 0.6 else "concrete") if structure == "greenhouse" else "soil",
        )
    return _Site(support, height, width, depth, inset, top, side, ground)


def _sample_rows(rng, fc: FieldCfg, site: _Site, length: float, per_row: tuple[int, float]) -> _Rows:
    """The worked row at the support's aisle edge and, with ``field.back_row``, the one behind it: on a gutter
    of its own 0.25-0.45 m behind (table tops come in pairs), or a second plant row 0.25-0.35 m further in on
    the same bed. ``per_row``: plants per row and their spacing (m)."""
    lo, hi = _support_box({"height": site.height, "width": site.width, "length": length})
    lo[2] = site.height - site.depth
    rows = [(0, -site.width / 2)]
    boxes = [(lo, hi)]
    back_y = None
    if rng.random() < fc.back_row:
        if site.support == "gutter":
            back_y = site.width / 2 + float(rng.uniform(0.25, 0.45))
            shift = np.array([0.0, back_y + site.width / 2, 0.0])
            rows.append((1, back_y))
            boxes.append((lo + shift, hi + shift))
        else:
            gap = float(rng.uniform(0.25, 0.35))
            if site.inset[1] + gap < site.width - 0.1:
                rows.append((1, -site.width / 2 + gap))
    return _Rows(rows, boxes, back_y, per_row[0], per_row[1])


def _plant_ranges(fc: FieldCfg) -> dict:
    """The plant parameter ranges of ``field.plant``, the leaf count scaled by ``field.leaf_density`` (the
    occlusion control: more, or fewer, leaves than the preset's plants)."""
    ranges = dict(fc.plant)
    if fc.leaf_density != 1.0:
        from models.plant import DEFAULT_RANGES

        lc_lo, lc_hi = ranges.get("leaf_count", DEFAULT_RANGES["leaf_count"])
        ranges["leaf_count"] = (
            int(np.clip(round(lc_lo * fc.leaf_density), 1, 40)),
            int(np.clip(round(lc_hi * fc.leaf_density), 1, 40)),
        )
    return ranges


def _sample_plants(rng, fc: FieldCfg, site: _Site, rows: _Rows) -> tuple[Planted, dict]:
    """Sample and build the plants of every row, standing near the aisle edge of their support with their
    trusses towards the aisle; returns them and {PlantParams: PlantMesh} (handed to the builder through the
    model cache: the same meshes, not built twice)."""
    from models.plant import build_plant, sample_plant_params

    ranges = _plant_ranges(fc)
    # the surface the plants stand in, in the plant frame (mm above the crown base, which sits 5 mm deep):
    # the gutter's rims stand 18 mm above its substrate
    floor_mm = 5.0 + (18.0 if site.support == "gutter" else 0.0)
    plants, meshes, plant_cache = [], [], {}
    n, spacing = rows.count, rows.spacing
    for row, edge in rows.rows:
        for k in range(n):
            params = sample_plant_params(rng, ranges)
            fruit = rng.random() < fc.fruiting_fraction  # the back row fruits too (seen past the first)
            if not fruit:
                params = params.replace(truss_count=0)
            x = (k - (n - 1) / 2) * spacing + float(rng.normal(0, 0.015))
            off = float(rng.uniform(*site.inset))
            # distance to the edge of the support the plant stands on, towards the aisle
            to_edge = off + (edge + site.width / 2 if row == 1 and rows.back_y is None else 0.0)
            # the plant's +x faces the aisle, give or take 12 deg: leaves on the support's side lie on it,
            # those past its edge hang over it, in front of the trusses (models.plant: floor_mm, edge_mm)
            params = params.replace(floor_mm=floor_mm, edge_mm=round(to_edge * 1000.0 - 3.0, 3))
            mesh = build_plant(params)
            yaw = -90.0 + float(rng.uniform(-12, 12))  # trusses towards the aisle (-y)
            plant_cache[params] = mesh
            location = (float(x), float(edge + off), float(site.height - 0.005))
            plants.append(
                PlantSpec(params=params.to_dict(), location=location, yaw_deg=yaw, row=row, fruit=fruit)
            )
            meshes.append(mesh)
    return Planted(plants, meshes, rows.boxes), plant_cache
