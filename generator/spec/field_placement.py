"""Berries and flowers on a field scene's plants: each berry hung on its pedicel (``models.plant``), kept
clear of the support, the floor, the plants' leaves and the other berries, or lying on the surface it would
cut into; its ripeness from its truss's stage; flowers and fruitlets on the slots left empty."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from common import fixedmath as fm
from common.quaternions import quat_wxyz_from_matrix

from .config import Config, FieldCfg
from .field_spec import PlantDistractor, PlantSpec, plant_matrix
from .scene_spec import STAGE_RANGES, Quat, StrawberrySpec, Vec3

Stage = Literal["unripe", "turning", "ripe"]


def _quat(q) -> Quat:
    """A quaternion (4 numbers) as the spec's tuple of floats."""
    return (float(q[0]), float(q[1]), float(q[2]), float(q[3]))


def _vec3(v) -> Vec3:
    """A 3-vector as the spec's tuple of floats."""
    return (float(v[0]), float(v[1]), float(v[2]))


@dataclass(frozen=True)
class Planted:
    """The plants of a field scene, their built meshes (plant frame, mm) and the support boxes (world m)."""

    plants: list[PlantSpec]
    meshes: list
    boxes: list[tuple[np.ndarray, np.ndarray]]


@dataclass(frozen=True)
class BerryPool:
    """What the berries hung on the plants are drawn from: the model table, the cache of their meshes, and the
    ripeness stages with their weights and jitter."""

    models: list
    cache: Any  # a ModelCache
    stages: list[Stage]
    weights: np.ndarray
    jitter: float


@dataclass
class Placement:
    """What ``hang_berries`` collects: the berry specs and their bodies (world, mm), the berries left off by reason,
    the indices of those lying on the support, and the worst leaf clearance (mm)."""

    berries: list[StrawberrySpec] = field(default_factory=list)
    bodies: list = field(default_factory=list)
    dropped: dict[str, int] = field(
        default_factory=lambda: {"support": 0, "floor": 0, "leaves": 0, "berries": 0}
    )
    resting: list[int] = field(default_factory=list)
    worst: float = 10.0


def berry_pool(cfg: Config, cache) -> BerryPool:
    """The models and ripeness stages (normalised weights) the berries on the plants are drawn from."""
    sc = cfg.strawberries
    stages = list(sc.ripeness_mix)
    w = np.array([sc.ripeness_mix[s] for s in stages], dtype=np.float64)
    w /= w.sum()
    return BerryPool(list(cache.table.values()), cache, stages, w, float(sc.ripeness_jitter))


def hang_berries(rng, planted: Planted, pool: BerryPool) -> Placement:
    """Hang berries on every fruiting plant; keep those clear of the support, the floor, other plants' leaves
    and the other berries (1 mm). Returns the placement: berry specs, drops by reason, resting berries, worst
    leaf clearance (mm)."""
    from models.plant import place_berries

    acc = Placement()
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


def _clear_pose(planted: Planted, mats: list, hung: tuple, low, acc: Placement):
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
    planted: Planted, mats: list, pi: int, low, pose: tuple[np.ndarray, np.ndarray]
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


def _ripeness(rng, pool: BerryPool, truss_stage: dict[int, Stage], truss: int) -> tuple[Stage, float]:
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


def sample_flowers(
    rng, fc: FieldCfg, planted: Planted, berries: list[StrawberrySpec], cache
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
