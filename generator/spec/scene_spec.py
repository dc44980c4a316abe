"""Scene sampling as data (bpy-free): a scene is a pure function of (config, base seed, scene index).

A typed ``SceneSpec`` (pydantic) describes everything before physics: which strawberry models with which
ripeness, the distractors (a tagged union: primitives or mesh files), the background, the lights and world,
and the seeds for the camera sampler and Cycles. This module holds the shared spec types, the per-scene seeds
and the ``table_top`` kind (the paper's drop on a floor); ``scenes`` picks the sampler of the config's kind
(``sample_spec``). ``SceneSpec.log()`` is the plain JSON written to each scene's ``scene_spec.json``
(diffable, replayable: ``scenes.parse_spec`` reads it back); ``scenes.sample_scene`` returns that log.
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Discriminator, Tag

from common import fixedmath as fm
from common.quaternions import random_quat_wxyz
from materials.backgrounds import find_cc_materials, sample_distractor_material, sample_procedural
from materials.palette import RIPENESS_STAGES

from .config import BackgroundCfg, Config, DistractorsCfg, LightsCfg, StrawberriesCfg
from .distractors import list_bop_models, list_mesh_files
from .models import model_table

STAGE_RANGES = {"unripe": (0.0, 0.32), "turning": (0.33, 0.74), "ripe": (0.75, 1.0)}

Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]


class _Spec(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class StrawberrySpec(_Spec):
    """One strawberry instance: its BOP model, ripeness and where it starts (a drop, or a plant's slot)."""

    obj_id: int
    variant: str
    scale: float
    ripeness: float
    ripeness_stage: Literal["unripe", "turning", "ripe"]
    instance_seed: int
    rotation_wxyz: Quat | None = None  # table_top: the drop pose
    drop_location: Vec3 | None = None
    location: Vec3 | None = None  # field: placed, not dropped (world metres, with rotation_wxyz)
    plant: int | None = None  # field: the plant and its berry slot it hangs from
    slot: int | None = None


class DistractorMaterial(_Spec):
    """A distractor's sampled material (``materials.backgrounds.sample_distractor_material``): base colour,
    roughness, metallic, whether it has a pattern, the pattern's scale and second colour."""

    color: Vec3
    roughness: float
    metallic: float
    pattern: bool
    pattern_scale: float
    color_b: Vec3


class _DistractorBase(_Spec):
    size: float
    seed: int
    material: DistractorMaterial
    rotation_wxyz: Quat


class PrimitiveDistractor(_DistractorBase):
    """A distractor of a primitive shape (``kind``) with its size (m), seed and material, and
    ``drop_location`` (m), where it starts its drop."""

    kind: Literal["box", "can", "bottle", "sphere", "torus", "leaf", "rock"]
    drop_location: Vec3 | None = None


class MeshDistractor(_DistractorBase):
    """A distractor from the mesh file ``path``, with its size (m), seed and material: ``bop_mm`` for a BOP
    model in mm, ``keep_size`` to keep the mesh's own size rather than scale it to ``size``, and
    ``drop_location`` (m), where it starts its drop."""

    kind: Literal["mesh"]
    path: str
    bop_mm: bool  # a BOP model in mm (else metres, scaled to ``size``)
    keep_size: bool
    drop_location: Vec3 | None = None


Distractor = Annotated[
    Annotated[PrimitiveDistractor, Tag("primitive")] | Annotated[MeshDistractor, Tag("mesh")],
    Discriminator(
        lambda d: "mesh" if (d.get("kind") if isinstance(d, dict) else d.kind) == "mesh" else "primitive"
    ),
]


class ProceduralBackground(_Spec):
    """A procedural floor or wall material (``materials.backgrounds.sample_procedural``): kind, two tones,
    texture scale, roughness, bump, noise seed and rotation (radians)."""

    kind: Literal["wood", "concrete", "soil", "fabric", "tiles", "metal", "straw"]
    color_a: Vec3
    color_b: Vec3
    scale: float
    roughness: float
    bump: float
    seed: float
    rotation: float


class CCBackground(_Spec):
    """A floor or wall material from the CC-Textures folder ``folder``, at texture scale ``scale``."""

    kind: Literal["cc"]
    folder: str
    scale: float


Background = Annotated[
    Annotated[ProceduralBackground, Tag("procedural")] | Annotated[CCBackground, Tag("cc")],
    Discriminator(
        lambda d: "cc" if (d.get("kind") if isinstance(d, dict) else d.kind) == "cc" else "procedural"
    ),
]


class RoomLights(_Spec):
    """The room world's lights: the ceiling's emission strength and colour, and the point light's strength
    (W), colour and location (m)."""

    ceiling_strength: float
    ceiling_color: Vec3
    point_strength: float
    point_color: Vec3
    point_location: Vec3


class SceneSpec(_Spec):
    """Everything a scene is made of before it is built; ``log()`` is its JSON form. One subclass per kind;
    each has ``world``, ``cycles_seed`` and ``camera_seed`` (declared last, as in the logs)."""

    kind: str
    scene_id: int
    seed: int
    attempt: int
    strawberries: list[StrawberrySpec]

    def log(self) -> dict:
        """The spec as JSON-ready data (what scene_spec.json logs), unset fields left out."""
        return self.model_dump(mode="json", exclude_none=True)


class TableTopSpec(SceneSpec):
    """The paper's scenes: strawberries and distractors dropped on a floor in a room (or under a sky)."""

    kind: Literal["table_top"] = "table_top"
    distractors: list[Distractor]
    background: Background
    lights: RoomLights
    world: dict[str, Any] = {
        "kind": "room"
    }  # generator.spec.worlds.sample_world: {"kind": "room"/"sky"/"hdr", ...}
    cycles_seed: int
    camera_seed: int

    def log(self) -> dict:
        """The JSON-able log. The table-top kind leaves ``kind`` out: its logs stay as they were before
        scene kinds existed (a log without ``kind`` is a table-top scene)."""
        d = self.model_dump(mode="json", exclude_none=True)
        if d.get("kind") == "table_top":
            del d["kind"]
        return d


def scene_seed_sequence(cfg: Config, scene_id: int, attempt: int = 0) -> np.random.SeedSequence:
    """The root of a scene's randomness. ``attempt`` > 0: a fresh drop of the same scene index, used when no
    camera view of the first one shows enough strawberries (deterministic: the same attempts every run)."""
    key = [int(cfg.seed) & 0xFFFFFFFF, int(scene_id)] + ([int(attempt)] if attempt else [])
    return np.random.SeedSequence(key)


def scene_rngs(cfg: Config, scene_id: int, attempt: int = 0):
    """Independent generators for objects, cameras and render noise of one scene."""
    ss = scene_seed_sequence(cfg, scene_id, attempt)
    a, b, c = ss.spawn(3)
    return (
        np.random.default_rng(a),
        np.random.default_rng(b),
        int(np.random.default_rng(c).integers(0, 2**31 - 1)),
    )


def _quat(rng) -> list[float]:
    return [float(x) for x in random_quat_wxyz(rng)]


def _drop_positions(rng, n, spread, h_lo, h_hi, min_sep):
    """Drop points above the floor, kept apart so nothing starts interpenetrating."""
    pts = []
    for _ in range(n):
        for _try in range(200):
            p = np.array(
                [rng.uniform(-spread, spread), rng.uniform(-spread, spread), rng.uniform(h_lo, h_hi)]
            )
            if all(fm.norm(p - q) >= min_sep for q in pts):
                break
            h_hi += 0.01  # make room upward rather than fail
        pts.append(p)
    return pts


def sample_table_top(cfg: Config, scene_id: int, attempt: int = 0) -> TableTopSpec:
    """The paper's set-up: strawberries and distractors dropped on a textured floor in a lit room. Returns the
    ``TableTopSpec`` of scene ``scene_id`` (try ``attempt``), a pure function of the config, the scene id and
    the attempt."""
    from .worlds import sample_world

    rng, cam_rng, cycles_seed = scene_rngs(cfg, scene_id, attempt)
    sc, dc = cfg.strawberries, cfg.distractors
    n_b = int(rng.integers(sc.count[0], sc.count[1] + 1))
    n_d = int(rng.integers(dc.count[0], dc.count[1] + 1))
    berries = _sample_berries(rng, cfg, n_b)
    distractors = _sample_distractors(rng, dc, n_d)
    _assign_drop_locations(rng, sc, berries, distractors)
    bg = _sample_background(rng, cfg.background)
    lights = _sample_lights(rng, cfg.lights)
    # its own child of the scene's SeedSequence (index 3): the other draws stay as they were
    world_rng = np.random.default_rng(scene_seed_sequence(cfg, scene_id, attempt).spawn(4)[3])
    # model_validate: berries, distractors, background and lights are plain dicts, validated into their models
    return TableTopSpec.model_validate(
        dict(
            scene_id=int(scene_id),
            seed=int(cfg.seed),
            attempt=int(attempt),
            strawberries=berries,
            distractors=distractors,
            background=bg,
            lights=lights,
            world=sample_world(world_rng, cfg.world),
            cycles_seed=cycles_seed,
            camera_seed=int(cam_rng.integers(0, 2**63 - 1)),
        )
    )


def _sample_berries(rng, cfg: Config, n_b: int) -> list[dict[str, Any]]:
    """``n_b`` strawberries (plain dicts): a model of the table, a ripeness stage from ``ripeness_mix`` and a
    value jittered within it, an instance seed and an orientation."""
    sc = cfg.strawberries
    models = model_table(cfg)
    stages = list(sc.ripeness_mix)
    w = np.array([sc.ripeness_mix[s] for s in stages], dtype=np.float64)
    w /= w.sum()
    berries = []
    for _ in range(n_b):
        m = models[int(rng.integers(len(models)))]
        stage = stages[int(rng.choice(len(stages), p=w))]
        lo, hi = STAGE_RANGES[stage]
        r = float(
            np.clip(RIPENESS_STAGES[stage] + rng.uniform(-sc.ripeness_jitter, sc.ripeness_jitter), lo, hi)
        )
        berries.append(
            {
                "obj_id": m.obj_id,
                "variant": m.variant,
                "scale": m.scale,
                "ripeness": round(r, 4),
                "ripeness_stage": stage,
                "instance_seed": int(rng.integers(0, 2**31 - 1)),
                "rotation_wxyz": _quat(rng),
            }
        )
    return berries


def _sample_distractors(rng, dc: DistractorsCfg, n_d: int) -> list[dict[str, Any]]:
    """``n_d`` distractors (plain dicts): size, seed, material, orientation, and a primitive kind or, with
    ``mesh_fraction``, a mesh of ``bop_models`` or ``mesh_folder``."""
    mesh_pool = []
    if dc.bop_models:
        mesh_pool += [(str(p), True) for p in list_bop_models(dc.bop_models, "distractors.bop_models")]
    if dc.mesh_folder:
        mesh_pool += [(str(p), False) for p in list_mesh_files(dc.mesh_folder, "distractors.mesh_folder")]
    distractors: list[dict[str, Any]] = []
    for _ in range(n_d):
        d = {
            "size": float(rng.uniform(*dc.size_m)),
            "seed": int(rng.integers(0, 2**31 - 1)),
            "material": sample_distractor_material(
                rng, dc.saturation, dc.value, dc.roughness, dc.metallic_fraction, dc.pattern_fraction
            ),
            "rotation_wxyz": _quat(rng),
        }
        if mesh_pool and rng.random() < dc.mesh_fraction:
            path, is_bop = mesh_pool[int(rng.integers(len(mesh_pool)))]
            d.update({"kind": "mesh", "path": path, "bop_mm": is_bop, "keep_size": is_bop})
        else:
            d["kind"] = str(dc.kinds[int(rng.integers(len(dc.kinds)))])
        distractors.append(d)
    return distractors


def _assign_drop_locations(rng, sc: StrawberriesCfg, berries: list[dict], distractors: list[dict]) -> None:
    """Give every berry and distractor a ``drop_location``, kept apart, berries and distractors interleaved in
    height; returns None (the dicts gain the key)."""
    n_b, n_d = len(berries), len(distractors)
    sizes = [0.045] * n_b + [d["size"] for d in distractors]
    pos = _drop_positions(
        rng,
        n_b + n_d,
        sc.drop_spread_m,
        sc.drop_height_m[0],
        sc.drop_height_m[1],
        min_sep=0.9 * max(sizes) if sizes else 0.05,
    )
    order = rng.permutation(n_b + n_d)  # interleave berries and distractors in height
    pos = [pos[i] for i in order]
    for i, b in enumerate(berries):
        b["drop_location"] = [float(x) for x in pos[i]]
    for i, d in enumerate(distractors):
        d["drop_location"] = [float(x) for x in pos[n_b + i]]


def _sample_background(rng, bc: BackgroundCfg) -> dict[str, Any]:
    """The floor's material: a CC-Textures folder (``cc_fraction`` of the time, when given) or a procedural one."""
    if bc.cc_textures and rng.random() < bc.cc_fraction:
        folders = find_cc_materials(bc.cc_textures)
        return {
            "kind": "cc",
            "folder": str(folders[int(rng.integers(len(folders)))]),
            "scale": float(rng.uniform(*bc.texture_scale)),
        }
    kind = str(bc.procedural[int(rng.integers(len(bc.procedural)))])
    return sample_procedural(rng, kind, bc.texture_scale, bc.roughness, bc.bump)


def _sample_lights(rng, lc: LightsCfg) -> dict[str, Any]:
    """The room's lights: the emissive ceiling's and the point light's strengths and colours, and where the
    point light is."""
    return {
        "ceiling_strength": float(rng.uniform(*lc.ceiling_strength)),
        "ceiling_color": _light_color(rng, lc.color_saturation),
        "point_strength": float(rng.uniform(*lc.point_strength_w)),
        "point_color": _light_color(rng, lc.color_saturation),
        "point_location": _shell_point(rng, lc.point_distance_m, lc.point_elevation_deg),
    }


def _light_color(rng, sat_range):
    import colorsys

    return [float(x) for x in colorsys.hsv_to_rgb(rng.random(), rng.uniform(*sat_range), 1.0)]


def _shell_point(rng, r_range, el_range_deg):
    r = rng.uniform(*r_range)
    el = np.deg2rad(rng.uniform(*el_range_deg))
    az = rng.uniform(0, 2 * np.pi)
    return [float(r * np.cos(el) * np.cos(az)), float(r * np.cos(el) * np.sin(az)), float(r * np.sin(el))]
