"""The ``field`` scene kind, bpy-free: a row of strawberry plants (models.plant) on a table-top gutter or a
raised bed, in a greenhouse or in the open, seen from the aisle as a harvesting robot's camera sees it.

World frame (metres): the row runs along +x; the support (gutter or bed) is centred on y = 0 with its top at
z = height; the aisle, where the camera is, lies at y < -width / 2; the floor is z = 0. Plants stand on the
support near its aisle edge, turned so that their trusses hang over the edge into the aisle. Berries hang
from their pedicels (``models.plant.place_berries``); a berry that would cut into the support, the floor, a
neighbouring plant's leaves or another berry is left off its slot. The sampler places them: each berry's
world pose is part of the spec (``rotation_wxyz`` and ``location``), so the scene is built as logged.

This module holds the spec types, the frames (plant and berry matrices, the cutting point) and the camera
views; ``field_sampling`` samples a scene and ``field_placement`` hangs its berries and flowers.
"""

from __future__ import annotations

from typing import Any, Literal

import numpy as np
from scipy.spatial.transform import Rotation

from common import fixedmath as fm
from common.quaternions import matrix_from_quat_wxyz

from .config import Config
from .scene_spec import (
    ProceduralBackground,
    SceneSpec,
    StrawberrySpec,
    Vec3,
    _Spec,
)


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
        """The spec as JSON-ready data (what scene_spec.json logs), unset fields left out."""
        return self.model_dump(mode="json", exclude_none=True)


def plant_matrix(p: PlantSpec) -> np.ndarray:
    """Plant frame (mm) -> world (metres), as a 4x4 acting on metres: world = M @ [x_mm / 1000, 1]."""
    M = np.eye(4)
    M[:3, :3] = Rotation.from_euler("z", p.yaw_deg, degrees=True).as_matrix()
    M[:3, 3] = p.location
    return M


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
