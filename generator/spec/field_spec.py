"""The ``field`` scene kind, bpy-free: a row of strawberry plants (models.plant) on a table-top gutter or a
raised bed, in a greenhouse or in the open, seen from the aisle as a harvesting robot's camera sees it.

World frame (metres): the row runs along +x; the support (gutter or bed) is centred on y = 0 with its top at
z = height; the aisle, where the camera is, lies at y < -width / 2; the floor is z = 0. Plants stand on the
support near its aisle edge, turned so that their trusses hang over the edge into the aisle. Berries hang
from their pedicels (``models.plant.place_berries``); a berry that would cut into the support, the floor, a
neighbouring plant's leaves or another berry is left off its slot. The sampler places them: each berry's
world pose is part of the spec (``rotation_wxyz`` and ``location``), so the scene is built as logged.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal, TypeVar

import numpy as np
from scipy.spatial.transform import Rotation

from common import fixedmath as fm
from common.quaternions import matrix_from_quat_wxyz, quat_wxyz_from_matrix

from .config import Config, FieldCfg
from .scene_spec import (
    STAGE_RANGES,
    ProceduralBackground,
    Quat,
    SceneSpec,
    StrawberrySpec,
    Vec3,
    _Spec,
    scene_rngs,
    scene_seed_sequence,
)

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


class Surface(_Spec):
    """A named surface of a field scene (substrate, mulch, gutter side, ground, ...) and its procedural
    material."""

    name: str
    material: ProceduralBackground


class PlantSpec(_Spec):
    """One plant of a field scene: its parameters (``PlantParams.to_dict()``), its crown base (world, m), yaw
    about +z (deg), row (0: the worked row, 1: across the aisle) and whether it bears berries."""

    params: dict[str, Any]  # models.plant.PlantParams.to_dict()
    location: Vec3  # crown base, world metres
    yaw_deg: float  # rotation about +z of the plant's frame
    row: int  # 0: the row the robot works; 1: the row across the aisle
    fruit: bool


class PlantDistractor(_Spec):
    """A flower or a small green fruit on an empty truss slot: on the plant, not annotated."""

    kind: Literal["flower", "fruitlet"]
    plant: int
    slot: int
    rotation_wxyz: tuple[float, float, float, float]
    location: Vec3
    size: float  # flower: diameter (mm); fruitlet: scale of its strawberry model
    obj_id: int | None = None  # fruitlet: the strawberry model it is a small copy of
    seed: int


class FieldSpec(SceneSpec):
    """A field scene (from the config's ``field:`` section, docs/field.md): the support (gutter, bed or
    ground) and its size (m), greenhouse or open, the surfaces, the plants with their berries and flowers, the
    lights, world and seeds, and what placement dropped. ``log()`` is its JSON form."""

    kind: Literal["field"] = "field"
    support: Literal["gutter", "bed", "ground"]
    structure: Literal["greenhouse", "open"]
    support_height_m: float
    support_depth_m: float  # gutter: the channel's depth under its top (it hangs on legs); bed: its height
    support_width_m: float
    row_length_m: float
    aisle_width_m: float
    top: Surface  # the surface the plants stand in (substrate, plastic, mulch, straw, soil)
    side: Surface
    ground: Surface
    plants: list[PlantSpec]
    flowers: list[PlantDistractor] = []
    pedicel_cut_mm: float = 15.0  # the cutting point's arc length up the stalk from the calyx top
    back_support_y_m: float | None = None  # gutter: the back row's own gutter, its aisle-side edge (world y)
    roof_diffuse: float = 0.12  # greenhouse: the share of the roof glass that scatters (whitewash) light
    flash_strength_w: float = 0.0  # a point light at the camera (0: none)
    world: dict[str, Any] = {"kind": "sky"}
    cycles_seed: int
    camera_seed: int
    placement: dict[str, Any] = {}  # what placement dropped, and the worst clearances (mm)

    def log(self) -> dict:
        return self.model_dump(mode="json", exclude_none=True)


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
Stage = Literal["unripe", "turning", "ripe"]


def _quat(q) -> Quat:
    """A quaternion (4 numbers) as the spec's tuple of floats."""
    return (float(q[0]), float(q[1]), float(q[2]), float(q[3]))


def _vec3(v) -> Vec3:
    """A 3-vector as the spec's tuple of floats."""
    return (float(v[0]), float(v[1]), float(v[2]))


def _pick(rng, weights: dict[_K, float]) -> _K:
    keys = [k for k, w in weights.items() if w > 0]
    w = np.array([weights[k] for k in keys], dtype=np.float64)
    return keys[int(rng.choice(len(keys), p=w / w.sum()))]


def plant_matrix(p: PlantSpec) -> np.ndarray:
    """Plant frame (mm) -> world (metres), as a 4x4 acting on metres: world = M @ [x_mm / 1000, 1]."""
    M = np.eye(4)
    M[:3, :3] = Rotation.from_euler("z", p.yaw_deg, degrees=True).as_matrix()
    M[:3, 3] = p.location
    return M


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


@dataclass(frozen=True)
class _Planted:
    """The plants of a field scene, their built meshes (plant frame, mm) and the support boxes (world m)."""

    plants: list[PlantSpec]
    meshes: list
    boxes: list[tuple[np.ndarray, np.ndarray]]


@dataclass(frozen=True)
class _BerryPool:
    """What the berries hung on the plants are drawn from: the model table, the cache of their meshes, and the
    ripeness stages with their weights and jitter."""

    models: list
    cache: Any  # a ModelCache
    stages: list[Stage]
    weights: np.ndarray
    jitter: float


@dataclass
class _Placement:
    """What ``_place`` collects: the berry specs and their bodies (world, mm), the berries left off by reason,
    the indices of those lying on the support, and the worst leaf clearance (mm)."""

    berries: list[StrawberrySpec] = field(default_factory=list)
    bodies: list = field(default_factory=list)
    dropped: dict[str, int] = field(
        default_factory=lambda: {"support": 0, "floor": 0, "leaves": 0, "berries": 0}
    )
    resting: list[int] = field(default_factory=list)
    worst: float = 10.0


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
    placement = _place(rng, planted, _berry_pool(cfg, models_cache))
    flowers = _flowers(rng, fc, planted, placement.berries, models_cache)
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


def _sample_plants(rng, fc: FieldCfg, site: _Site, rows: _Rows) -> tuple[_Planted, dict]:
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
    return _Planted(plants, meshes, rows.boxes), plant_cache


def _berry_pool(cfg: Config, cache) -> _BerryPool:
    """The models and ripeness stages (normalised weights) the berries on the plants are drawn from."""
    sc = cfg.strawberries
    stages = list(sc.ripeness_mix)
    w = np.array([sc.ripeness_mix[s] for s in stages], dtype=np.float64)
    w /= w.sum()
    return _BerryPool(list(cache.table.values()), cache, stages, w, float(sc.ripeness_jitter))


def _place(rng, planted: _Planted, pool: _BerryPool) -> _Placement:
    """Hang berries on every fruiting plant; keep those clear of the support, the floor, other plants' leaves
    and the other berries (1 mm). Returns the placement: berry specs, drops by reason, resting berries, worst
    leaf clearance (mm)."""
    from models.plant import place_berries

    acc = _Placement()
    mats = [plant_matrix(p) for p in planted.plants]
    for pi, (p, mesh) in enumerate(zip(planted.plants, planted.meshes, strict=True)):
        if not p.fruit or not mesh.slots:
            continue
        picks = [pool.models[int(rng.integers(len(pool.models)))] for _ in mesh.slots]
        # one stage per truss, jittered per berry: a truss ripens from its first fruit outwards
        truss_stage: dict[int, Stage] = {}
        placed = place_berries(mesh, [pool.cache.low(m.obj_id) for m in picks], rng)
        for pb in placed:
            m = picks[pb.berry]
            pose = _clear_pose(planted, mats, (pi, pb), pool.cache.low(m.obj_id), acc)
            if pose is None:
                continue
            R_w, t_w, rests = pose
            if rests:
                acc.resting.append(len(acc.berries))
            slot = mesh.slots[pb.slot]
            stage, r = _ripeness(rng, pool, truss_stage, slot.truss)
            q = quat_wxyz_from_matrix(R_w)
            acc.berries.append(
                StrawberrySpec(
                    obj_id=m.obj_id,
                    variant=m.variant,
                    scale=m.scale,
                    ripeness=round(r, 4),
                    ripeness_stage=stage,
                    instance_seed=int(rng.integers(0, 2**31 - 1)),
                    rotation_wxyz=_quat(q),
                    location=_vec3(t_w),
                    plant=pi,
                    slot=int(pb.slot),
                )
            )
    return acc


def _clear_pose(planted: _Planted, mats: list, hung: tuple, low, acc: _Placement):
    """The world pose of berry ``hung`` (plant index, PlacedBerry; ``low`` its mesh) if it clears the support
    (else it lies on it), the floor, the leaves and the berries placed so far: (R_w, t_w m, rests), its body
    added to ``acc``; None when it is left off (counted in ``acc.dropped``)."""
    from models.plant import berries_clear, berry_body

    pi, pb = hung
    pose = _world_pose(mats[pi], planted.meshes[pi].slots[pb.slot], (pb.R, pb.t), low, planted.boxes)
    if isinstance(pose, str):
        acc.dropped[pose] += 1
        return None
    R_w, t_w, rests = pose
    body = berry_body(low, R_w * 1.0, t_w * 1000.0)  # world, mm
    clear = _leaf_clearance_world(planted, mats, pi, low, (R_w, t_w))
    if clear < -1.0:
        acc.dropped["leaves"] += 1
        return None
    if not berries_clear(body, acc.bodies, 1.0):
        acc.dropped["berries"] += 1
        return None
    acc.worst = min(acc.worst, clear)
    acc.bodies.append(body)
    return R_w, t_w, rests


def _world_pose(M: np.ndarray, slot, pose: tuple[np.ndarray, np.ndarray], low, boxes):
    """A berry hung on ``slot`` at ``pose`` (R, t mm; plant frame, plant matrix ``M``) in the world: (R_w, t_w
    m, rests). A berry that would cut into a support or the floor lies on the surface instead; where no swing
    lets it, the reason it is left off ("floor" or "support")."""
    R_w = fm.matmul(M[:3, :3], pose[0])
    t_w = fm.matmul(M[:3, :3], pose[1] * 1e-3) + M[:3, 3]
    v = fm.matmul(low.vertices * 1e-3, R_w.T) + t_w  # the whole berry: body, sepals and stem
    if not _hits(v, boxes):
        return R_w, t_w, bool(slot.rests)
    pivot = fm.matmul(M[:3, :3], slot.point_mm * 1e-3) + M[:3, 3]  # the stem top
    R_s = _settle(low.vertices * 1e-3, R_w, t_w, pivot, pivot - M[:3, 3], boxes)
    if R_s is None:
        return "floor" if np.any(v[:, 2] < 0.001) else "support"
    t_w = pivot + fm.matmul(R_s, fm.matmul(R_w.T, t_w - pivot))
    return R_s, t_w, True


def _leaf_clearance_world(
    planted: _Planted, mats: list, pi: int, low, pose: tuple[np.ndarray, np.ndarray]
) -> float:
    """The smallest leaf clearance (mm, capped at 10; negative: penetration) of a berry at world ``pose``
    (R, t m) hung on plant ``pi``, over the plants within 0.45 m of it."""
    from models.plant import leaf_clearance

    R_w, t_w = pose
    p = planted.plants[pi]
    clear = 10.0
    for qi, (q, qmesh) in enumerate(zip(planted.plants, planted.meshes, strict=True)):
        if abs(q.location[0] - p.location[0]) > 0.45 or abs(q.location[1] - p.location[1]) > 0.45:
            continue
        # the berry in plant q's frame (mm)
        Mq = mats[qi]
        Rq = fm.matmul(Mq[:3, :3].T, R_w)
        tq = fm.matmul(Mq[:3, :3].T, t_w - Mq[:3, 3]) * 1000.0
        clear = min(clear, leaf_clearance(qmesh, low, Rq, tq, clearance=False))
    return clear


def _ripeness(rng, pool: _BerryPool, truss_stage: dict[int, Stage], truss: int) -> tuple[Stage, float]:
    """A berry's ripeness stage and value: its truss's stage (drawn for the truss's first berry) 70 % of the
    time, else one of its own; the value jittered within the stage's range."""
    from materials.palette import RIPENESS_STAGES

    stages, w = pool.stages, pool.weights
    if truss not in truss_stage:
        truss_stage[truss] = stages[int(rng.choice(len(stages), p=w))]
    stage = truss_stage[truss] if rng.random() < 0.7 else stages[int(rng.choice(len(stages), p=w))]
    slo, shi = STAGE_RANGES[stage]
    r = float(np.clip(RIPENESS_STAGES[stage] + rng.uniform(-pool.jitter, pool.jitter), slo, shi))
    return stage, r


def _hits(v: np.ndarray, boxes) -> bool:
    """Any vertex (world metres) more than 1 mm inside a support box (lo, hi) or below the floor."""
    if np.any(v[:, 2] < 0.001):
        return True
    return any(np.all((v > lo + 0.001) & (v < hi - 0.001), axis=1).any() for lo, hi in boxes)


def _settle(v_model, R_w, t_w, pivot, outward, boxes, max_deg: float = 120.0):
    """Swing a berry about its stem top (``pivot``), outwards from its plant, just far enough that it lies on
    the support instead of cutting into it: the smallest swing (to ~0.1 deg) that clears, so the berry touches
    the surface. Returns the new rotation, or None when no swing up to ``max_deg`` clears."""
    from models.plant import smallest_swing
    from models.plant.rotations import axis_angle

    u = np.array([outward[0], outward[1], 0.0])
    if fm.norm(u) < 1e-9:
        u = np.array([1.0, 0.0, 0.0])
    axis = np.cross(u / fm.norm(u), [0.0, 0.0, 1.0])  # positive angles swing the berry outwards
    rel = fm.matmul(v_model, R_w.T) + (t_w - pivot)

    # lying on it: every vertex at least 0.5 mm above the surface
    tops = [(lo, hi + np.array([0.0, 0.0, 0.0015])) for lo, hi in boxes]

    def clear(deg):
        return not _hits(fm.matmul(rel, axis_angle(axis, np.deg2rad(deg)).T) + pivot, tops)

    deg = smallest_swing(clear, max_deg)
    return None if deg is None else fm.matmul(axis_angle(axis, np.deg2rad(deg)), R_w)


def _flowers(
    rng, fc: FieldCfg, planted: _Planted, berries: list[StrawberrySpec], cache
) -> list[PlantDistractor]:
    """Flowers and small green fruit on the slots no berry took (``field.flower_fraction`` of them), where
    they clear the support and the floor."""
    plants, meshes, boxes = planted.plants, planted.meshes, planted.boxes
    models = list(cache.table.values())
    from models.plant import berry_stem_top
    from models.plant.rotations import align

    taken = {(b.plant, b.slot) for b in berries}
    out = []
    for pi, (p, mesh) in enumerate(zip(plants, meshes, strict=True)):
        M = plant_matrix(p)
        for si, slot in enumerate(mesh.slots):
            if (pi, si) in taken or rng.random() >= fc.flower_fraction:
                continue
            d = fm.matmul(M[:3, :3], slot.direction)
            end = fm.matmul(M[:3, :3], slot.point_mm * 1e-3) + M[:3, 3]
            if rng.random() < 0.6:
                kind: Literal["flower", "fruitlet"] = "flower"
                size, obj_id = float(rng.uniform(20.0, 30.0)), None
                R = align(np.array([0.0, 0.0, 1.0]), d)
                t = end
                reach = 0.016
            else:
                m = models[int(rng.integers(len(models)))]
                kind = "fruitlet"
                size, obj_id = float(rng.uniform(0.3, 0.45)), m.obj_id
                top, up = berry_stem_top(cache.low(m.obj_id))
                R = align(up, -d)
                t = end - fm.matmul(R, top * 1e-3 * size)
                reach = 0.012
            c = end + d * reach  # the bulk of it, for the clearance checks
            if c[2] - reach < 0.001 or any(np.all((c > lo - reach) & (c < hi + reach)) for lo, hi in boxes):
                continue
            q = quat_wxyz_from_matrix(R)
            out.append(
                PlantDistractor(
                    kind=kind,
                    plant=pi,
                    slot=si,
                    rotation_wxyz=_quat(q),
                    location=_vec3(t),
                    size=size,
                    obj_id=obj_id,
                    seed=int(rng.integers(0, 2**31 - 1)),
                )
            )
    return out


def berry_matrix(b: StrawberrySpec) -> np.ndarray:
    """The 4 x 4 model-to-world matrix of a strawberry spec: its ``rotation_wxyz`` quaternion and its
    ``location`` (m)."""
    M = np.eye(4)
    M[:3, :3] = matrix_from_quat_wxyz(b.rotation_wxyz)
    M[:3, 3] = b.location
    return M


def cut_point_world(
    spec: FieldSpec, b: StrawberrySpec, plant_mesh, berry_mesh
) -> tuple[np.ndarray, np.ndarray, str]:
    """The cutting point (world, metres), the unit stalk direction there (towards the berry) and the part it
    lies on ("stem": the berry model's stem stub, "pedicel": the plant's pedicel): ``spec.pedicel_cut_mm`` of
    arc length from the calyx top (where the stem leaves the berry) up the stem and on up the pedicel."""
    assert b.plant is not None  # a field berry hangs from a plant (_place sets plant and slot)
    c = np.asarray(berry_mesh.stem_centreline, dtype=np.float64)
    seg = fm.norm(np.diff(c, axis=0), axis=1)
    arc = np.concatenate([[0.0], np.cumsum(seg)])
    d_mm = float(spec.pedicel_cut_mm)
    if d_mm <= arc[-1]:
        k = int(np.clip(np.searchsorted(arc, d_mm), 1, len(c) - 1))
        f = (d_mm - arc[k - 1]) / max(arc[k] - arc[k - 1], 1e-12)
        p_mm = c[k - 1] + f * (c[k] - c[k - 1])
        tang = c[k - 1] - c[k]
        Mb = berry_matrix(b)
        return (
            fm.matmul(Mb[:3, :3], p_mm * 1e-3) + Mb[:3, 3],
            fm.matmul(Mb[:3, :3], tang / fm.norm(tang)),
            "stem",
        )
    p_mm, d = plant_mesh.slots[b.slot].point_from_end(d_mm - arc[-1])
    M = plant_matrix(spec.plants[b.plant])
    return fm.matmul(M[:3, :3], p_mm * 1e-3) + M[:3, 3], fm.matmul(M[:3, :3], d), "pedicel"


# ----------------------------------------------------------------------------------------------------------
# Cameras


def sample_field_views(rng, cfg: Config, spec: FieldSpec, built, make_vis) -> list:
    """A harvesting robot's views: from the aisle, ``field.camera_distance_m`` from a berry it looks at,
    square to the row give or take ``camera_yaw_deg``, pitched ``camera_pitch_deg`` (negative: down)."""
    from scipy.spatial import cKDTree

    from .camera_sampling import NoViewError, View, blender_cam_to_w2c, look_at_blender

    fc, cc = cfg.field, cfg.camera
    assert fc is not None  # a field spec is sampled only from a config with a field: section
    if not built.strawberries:
        raise NoViewError(
            "camera: no berry could be hung on the plants of this scene (field.*: more plants, "
            "trusses or spacing)"
        )
    pts = np.concatenate([v[::7] for v, _ in built.occluders]) * 1e-3 if built.occluders else np.zeros((1, 3))
    tree = cKDTree(pts)
    w2 = spec.support_width_m / 2
    centres = np.array([it.pose[:3, 3] for it in built.strawberries])
    # the robot works the first row: it aims at those berries; the back row's are seen behind them
    targets = [it for it in built.strawberries if spec.plants[it.spec.plant].row == 0] or built.strawberries
    views = []
    for _ in range(cfg.dataset.views_per_scene):
        for tries in range(1, cc.max_tries + 1):
            it = targets[int(rng.integers(len(targets)))]
            target = it.pose[:3, 3] + rng.normal(0, 0.015, 3)
            d = rng.uniform(*fc.camera_distance_m)
            yaw = np.deg2rad(rng.uniform(*fc.camera_yaw_deg))
            pitch = np.deg2rad(rng.uniform(*fc.camera_pitch_deg))
            fwd = np.array([np.cos(pitch) * np.sin(yaw), np.cos(pitch) * np.cos(yaw), np.sin(pitch)])
            loc = target - d * fwd
            if spec.support == "ground":  # a ground robot: over the bed or the furrow, above the canopy
                if loc[2] < spec.support_height_m + 0.12:
                    continue
            elif loc[1] > -w2 - 0.03 or loc[2] < 0.05:  # in the aisle, above the floor
                continue
            if tree.query(loc)[0] < 0.06:  # not inside the foliage
                continue
            M = look_at_blender(loc, target, np.deg2rad(rng.uniform(*fc.camera_roll_deg)))
            R, t = blender_cam_to_w2c(M)
            if (fm.matmul(centres, R.T) + t)[
                :, 2
            ].min() < 0.05:  # every annotated berry in front of the camera
                continue
            vis = make_vis(target)(R, t)
            if sum(v >= cc.min_visib_fract for v in vis) >= cc.min_visible_strawberries:
                views.append(View(R, t, M, vis, tries))
                break
        else:
            raise NoViewError(
                f"camera: no view in {cc.max_tries} tries showed {cc.min_visible_strawberries} "
                f"strawberries with visib_fract >= {cc.min_visib_fract}; widen field.camera_distance_m "
                "or lower camera.min_visible_strawberries / min_visib_fract"
            )
    return views
