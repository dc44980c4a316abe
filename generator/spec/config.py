"""Generator configuration: a strict schema (pydantic), loaded from YAML, with clear errors.

Every numeric range the scene sampler draws from lives here. Unknown keys, wrong types and
out-of-range values are rejected with the file, the key path and what is allowed.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Annotated, Literal

from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    ValidationError,
    field_validator,
    model_serializer,
    model_validator,
)

from common.errors import UserError
from common.yamlsafe import read_yaml_mapping

from .optics_config import ApproachCfg, ExposureCfg, LensCfg, MotionCfg, NoiseCfg, device_sections
from .sensors import SENSOR_NAMES, preset

EMBEDDED_DEFAULT = (
    Path(__file__).resolve().parent.parent / "quickstart.yaml"
)  # configs/quickstart.yaml links here

PROCEDURAL_BACKGROUNDS = ("wood", "concrete", "soil", "fabric", "tiles", "metal")
DISTRACTOR_KINDS = ("box", "can", "bottle", "sphere", "torus", "leaf", "rock")


SEED_MAX = (
    2**32 - 1
)  # scene_rngs seeds numpy's SeedSequence with 32 bits: larger seeds would alias smaller ones


def _leaf_types(annotation) -> set:
    """The types an annotation is made of (``tuple[float, float] | None`` -> {float, NoneType})."""
    import typing

    args = typing.get_args(annotation)
    if typing.get_origin(annotation) is Annotated:
        return _leaf_types(args[0])
    if not args:
        return {annotation}
    return set().union(*(_leaf_types(a) for a in args if a is not Ellipsis))


def _has_bool(value) -> bool:
    if isinstance(value, bool):
        return True
    if isinstance(value, (list, tuple)):
        return any(_has_bool(v) for v in value)
    if isinstance(value, dict):
        return any(_has_bool(v) for v in value.values())
    return False


class Strict(BaseModel):
    """The base of every config section: unknown keys, NaN and infinity are refused, values are frozen, and
    true/false is refused where a number is expected."""

    model_config = ConfigDict(
        extra="forbid", frozen=True, allow_inf_nan=False
    )  # NaN/inf never make sense here

    @field_validator("*", mode="before")
    @classmethod
    def _no_bool_for_a_number(cls, v, info):
        """true/false is no number (pydantic would take true for 1): refused where no bool is allowed."""
        field = cls.model_fields.get(info.field_name or "")
        if field is None or not _has_bool(v):
            return v
        leaves = _leaf_types(field.annotation)
        if bool in leaves or any(isinstance(t, type) and issubclass(t, BaseModel) for t in leaves):
            return v  # a bool is allowed here, or a section that checks its own keys
        raise ValueError(f"true/false is not allowed here (a number or text is), got {v!r}")


def _range(lo_bound: float | None = None, hi_bound: float | None = None):
    """A [lo, hi] pair with lo <= hi inside optional bounds."""

    def check(v):
        if len(v) != 2:
            raise ValueError("must be a [low, high] pair")
        lo, hi = v
        if lo > hi:
            raise ValueError(f"low {lo} is greater than high {hi}")
        if lo_bound is not None and lo < lo_bound:
            raise ValueError(f"values must be >= {lo_bound}")
        if hi_bound is not None and hi > hi_bound:
            raise ValueError(f"values must be <= {hi_bound}")
        return (lo, hi)

    return check


FloatRange = tuple[float, float]
IntRange = tuple[int, int]


class DatasetCfg(Strict):
    """The ``dataset:`` section: the split name, scene count and views per scene, the RGB format and JPEG
    quality, the depth PNG scale (mm per unit) and the visibility tolerance ``delta_mm``. The keys are listed
    in docs/generating.md (Configs)."""

    split: str = "train_pbr"
    scenes: Annotated[int, Field(ge=1)] = 2
    views_per_scene: Annotated[int, Field(ge=1, le=1000)] = 4
    rgb_format: Literal["jpg", "png"] = "jpg"
    jpg_quality: Annotated[int, Field(ge=50, le=100)] = 95
    depth_scale: Annotated[float, Field(gt=0)] = 0.1
    delta_mm: Annotated[float, Field(gt=0)] = 15.0


class CameraCfg(Strict):
    """The ``camera:`` section: the image size and intrinsics (pixels), how views are sampled around the
    berries (radius in m, elevation and in-plane angle in deg, point-of-interest jitter, minimum distance and
    visibility, tries, scene retries), and the optional real-camera effects (lens, motion, noise, exposure,
    approach; docs/camera.md). The keys are listed in docs/generating.md (Configs)."""

    width: Annotated[int, Field(ge=8, le=8192)] = 640
    height: Annotated[int, Field(ge=8, le=8192)] = 480
    fx: Annotated[float | None, Field(gt=0)] = None  # None: scaled with the width (572.4 at 640, as YCB-V)
    fy: Annotated[float | None, Field(gt=0)] = None
    cx: float | None = None  # None: the image centre, width / 2 (bop_toolkit's pixel convention)
    cy: float | None = None
    radius_m: FloatRange = (0.25, 0.55)
    elevation_deg: FloatRange = (25.0, 85.0)
    inplane_deg: FloatRange = (-25.0, 25.0)
    poi_jitter_m: Annotated[float, Field(ge=0)] = 0.03
    min_distance_m: Annotated[float, Field(ge=0)] = 0.12
    min_visible_strawberries: Annotated[int, Field(ge=0)] = 1
    min_visib_fract: Annotated[float, Field(ge=0, le=1)] = 0.3
    max_tries: Annotated[int, Field(ge=1)] = 200
    # when no view of a scene's drop qualifies, drop the scene again (a new, deterministic attempt) this often
    scene_retries: Annotated[int, Field(ge=0, le=100)] = 4
    # lens, motion, sensor and trajectory (generator/spec/optics_config.py): absent = the ideal pinhole of before
    lens: LensCfg | None = None
    motion: MotionCfg | None = None
    noise: NoiseCfg | None = None
    exposure: ExposureCfg | None = None
    trajectory: Literal["views", "approach"] = "views"  # approach: the views are one approach to a berry
    approach: ApproachCfg = ApproachCfg()
    # an RGB-D device's datasheet camera (generator/spec/sensors.py); ideal: the pinhole with exact depth
    sensor: Literal[SENSOR_NAMES] = "ideal"  # type: ignore[valid-type]
    # depth_sensor/ beside the exact depth/: stereo (SGBM on a rendered IR pair), analytic (the stereo error
    # law, edge bands, dropout) or none
    depth_noise: Literal["none", "analytic", "stereo"] = "none"

    _r = field_validator("radius_m")(_range(0.01, 100))
    _e = field_validator("elevation_deg")(_range(-90, 90))
    _i = field_validator("inplane_deg")(_range(-180, 180))

    @model_validator(mode="before")
    @classmethod
    def _preset_switches_its_optics_on(cls, data):
        # a sensor preset switches its device's lens, shutter, sensor noise and exposure on: its values under
        # the keys the config gives (those win), an explicit null keeps that effect off
        name = data.get("sensor", "ideal") if isinstance(data, dict) else "ideal"
        dev = preset(name) if name in SENSOR_NAMES else None
        if dev is None:
            return data
        o = dev.optics
        out = dict(data)
        for k, v in device_sections(o.focal_length_mm, o.f_number, o.rolling_shutter_s).items():
            given = data.get(k, {})
            out[k] = {**v, **given} if isinstance(given, dict) else given
        return out

    @model_validator(mode="after")
    def _principal_point_on_the_image(self):
        # a cx, cy given for another resolution (configs/paper.yaml's at 640x480 under --resolution 128x96)
        # would write a cam_K no reader accepts: refused here, before anything is written
        _, _, cx, cy = self.intrinsics()
        if not (0 <= cx <= self.width and 0 <= cy <= self.height):
            raise ValueError(
                f"the principal point (cx, cy) = ({cx:g}, {cy:g}) must lie on the {self.width}x{self.height} "
                "image: give cx and cy for this resolution, or leave them out (the image centre)"
            )
        return self

    @model_validator(mode="after")
    def _noise_needs_sensor(self):
        if self.depth_noise != "none" and self.sensor == "ideal":
            raise ValueError(
                f"depth_noise {self.depth_noise!r} needs a camera.sensor preset "
                f"(one of {', '.join(SENSOR_NAMES[1:])}); ideal has exact depth only"
            )
        return self

    @model_serializer(mode="wrap")
    def _without_absent_optics(self, handler):
        # the ideal camera dumps (and hashes) exactly as before the optics sections and sensor presets existed
        d = handler(self)
        if isinstance(d, dict):
            for k in ("lens", "motion", "noise", "exposure"):
                if d.get(k, 0) is None and self.sensor == "ideal":  # under a preset, null is "off": kept
                    del d[k]
            if self.trajectory == "views" and self.approach == ApproachCfg():
                d.pop("trajectory", None)
                d.pop("approach", None)
            if d.get("sensor") == "ideal" and d.get("depth_noise") == "none":
                del d["sensor"], d["depth_noise"]
        return d

    def intrinsics(self) -> tuple[float, float, float, float]:
        """(fx, fy, cx, cy): the configured values, else the sensor preset's colour camera at this
        resolution (from its datasheet fields of view), else 572.4 px scaled with the width."""
        dev = preset(self.sensor)
        f = 572.4 * self.width / 640.0
        fxp, fyp = dev.color.focal_px(self.width, self.height) if dev else (f, f)
        return (
            self.fx or fxp,
            self.fy or self.fx or fyp,
            self.width / 2.0 if self.cx is None else self.cx,
            self.height / 2.0 if self.cy is None else self.cy,
        )


class StrawberriesCfg(Strict):
    """The ``strawberries:`` section: berries per scene, the variants (their count and seed, or an ``assets``
    file), the ripeness mix and jitter, scale jitter and steps, the drop height and spread (m) and how
    symmetry is declared. The keys are listed in docs/generating.md (Configs)."""

    count: IntRange = (3, 7)
    variants: Annotated[int, Field(ge=1, le=200)] = 6
    variant_seed: Annotated[int, Field(ge=0, le=SEED_MAX)] = 0
    assets: str | None = None  # a strawberry_variants.json (add-on or export-models) instead of the variants
    ripeness_mix: dict[Literal["unripe", "turning", "ripe"], Annotated[float, Field(ge=0)]] = {
        "unripe": 0.2,
        "turning": 0.2,
        "ripe": 0.6,
    }
    ripeness_jitter: Annotated[float, Field(ge=0, le=0.5)] = 0.08
    scale_jitter: FloatRange = (1.0, 1.0)
    scale_steps: Annotated[int, Field(ge=1, le=9)] = 1
    drop_height_m: FloatRange = (0.04, 0.20)
    drop_spread_m: Annotated[float, Field(gt=0)] = 0.10
    symmetry: Literal["auto", "always", "never"] = "auto"

    _c = field_validator("count")(_range(0, 200))
    _s = field_validator("scale_jitter")(_range(0.5, 2.0))
    _d = field_validator("drop_height_m")(_range(0.0, 5.0))

    @field_validator("ripeness_mix")
    @classmethod
    def _mix(cls, v):
        if sum(v.values()) <= 0:
            raise ValueError("weights must not all be zero")
        return v


class DistractorsCfg(Strict):
    """The ``distractors:`` section: how many, of which primitive kinds and sizes (m), the optional BOP models
    or mesh folder to draw from and how often, and their material ranges. The keys are listed in
    docs/generating.md (Configs)."""

    count: IntRange = (2, 6)
    kinds: tuple[Literal[DISTRACTOR_KINDS], ...] = DISTRACTOR_KINDS  # type: ignore[valid-type]
    size_m: FloatRange = (0.025, 0.09)
    bop_models: str | None = None  # a BOP models/ folder (e.g. YCB-V) to draw distractors from
    mesh_folder: str | None = None  # a folder of OBJ/PLY/GLB files
    mesh_fraction: Annotated[float, Field(ge=0, le=1)] = 0.5  # share of distractors taken from meshes
    saturation: FloatRange = (0.0, 0.9)
    value: FloatRange = (0.1, 0.95)
    roughness: FloatRange = (0.1, 0.9)
    metallic_fraction: Annotated[float, Field(ge=0, le=1)] = 0.2
    pattern_fraction: Annotated[float, Field(ge=0, le=1)] = 0.4

    _c = field_validator("count")(_range(0, 200))
    _s = field_validator("size_m")(_range(0.001, 2.0))
    _m = field_validator("saturation", "value", "roughness")(_range(0, 1))


class BackgroundCfg(Strict):
    """The ``background:`` section: the procedural floor and wall materials, an optional CC-Textures folder
    and how often it is used, the room's half size (m), and the texture scale, roughness and bump ranges. The
    keys are listed in docs/generating.md (Configs)."""

    procedural: tuple[Literal[PROCEDURAL_BACKGROUNDS], ...] = PROCEDURAL_BACKGROUNDS  # type: ignore[valid-type]
    cc_textures: str | None = None  # an ambientCG / CC-Textures folder (one sub-folder per material)
    cc_fraction: Annotated[float, Field(ge=0, le=1)] = 0.8
    room_half_size_m: Annotated[float, Field(gt=0.2)] = 1.0
    texture_scale: FloatRange = (1.0, 4.0)
    roughness: FloatRange = (0.35, 0.9)
    bump: FloatRange = (0.05, 0.35)

    _t = field_validator("texture_scale")(_range(0.01, 100))
    _r = field_validator("roughness", "bump")(_range(0, 1))


class LightsCfg(Strict):
    """The ``lights:`` section (the room world): the emissive ceiling's strength and height (m), and the point
    light's strength (W), distance (m), elevation (deg) and colour saturation. The keys are listed in
    docs/generating.md (Configs)."""

    ceiling_strength: FloatRange = (1.0, 3.5)
    ceiling_height_m: Annotated[float, Field(gt=0)] = 1.6
    point_strength_w: FloatRange = (5.0, 40.0)
    point_distance_m: FloatRange = (0.4, 1.2)
    point_elevation_deg: FloatRange = (20.0, 85.0)
    color_saturation: FloatRange = (0.0, 0.25)

    _a = field_validator("ceiling_strength")(_range(0, 1000))
    _b = field_validator("point_strength_w")(_range(0, 100000))
    _c = field_validator("point_distance_m")(_range(0.05, 100))
    _d = field_validator("color_saturation")(_range(0, 1))
    _e = field_validator("point_elevation_deg")(_range(-90, 90))


class PhysicsCfg(Strict):
    """The ``physics:`` section: the drop simulation's length (s), frame rate, substeps and solver iterations,
    the speed below which objects are at rest (m/s), friction, restitution and collision margin (m). The keys
    are listed in docs/generating.md (Configs)."""

    max_seconds: Annotated[float, Field(gt=0, le=60)] = 4.0
    fps: Annotated[int, Field(ge=10, le=1000)] = 60
    substeps: Annotated[int, Field(ge=1, le=100)] = (
        5  # 300 Hz at 60 fps; with the convex proxies, half the cost of 10 (benchmarks: physics)
    )
    solver_iterations: Annotated[int, Field(ge=1, le=200)] = 10  # as BlenderProc
    rest_speed_m_s: Annotated[float, Field(gt=0)] = 0.002
    friction: Annotated[float, Field(ge=0)] = 0.8
    restitution: Annotated[float, Field(ge=0, le=1)] = 0.05
    collision_margin_m: Annotated[float, Field(ge=0)] = 0.0004


class RenderCfg(Strict):
    """The ``render:`` section: Cycles samples, adaptive threshold, denoiser, bounces, subsurface method,
    light tree, pixel filter width (px), threads and device. The keys are listed in docs/generating.md
    (Configs)."""

    samples: Annotated[int, Field(ge=1, le=65536)] = 16
    adaptive_threshold: Annotated[float, Field(ge=0, le=1)] = 0.05
    denoise: bool = True
    denoiser_quality: Literal["NONE", "FAST", "ACCURATE"] = "FAST"
    max_bounces: Annotated[int, Field(ge=0, le=64)] = 4
    subsurface_method: Literal["BURLEY", "RANDOM_WALK", "RANDOM_WALK_SKIN"] = "BURLEY"
    light_tree: bool = False  # Cycles' light tree: pays off with many lights, not with our two
    # pixel filter width (px, Blackman-Harris); a tiny width makes every pass sample the pixel centre
    filter_width: Annotated[float, Field(ge=0.01, le=10.0)] = 1.5
    threads: Annotated[int, Field(ge=0)] = 0
    # auto: the best GPU backend Cycles reports (OptiX, CUDA, HIP, oneAPI, Metal), else the CPU
    device: Literal["auto", "cpu", "cuda", "optix", "hip", "oneapi", "metal"] = "auto"


class WorldCfg(Strict):
    """Per-scene world, chosen by weight: the closed room (walls, emissive ceiling, point light), Blender's
    procedural sky with a sun lamp, or an HDR environment from ``hdr_folder`` (both: floor and point light
    kept, walls invisible)."""

    weights: dict[Literal["room", "sky", "hdr"], Annotated[float, Field(ge=0)]] = {"room": 1.0}
    hdr_folder: str | None = None  # .hdr / .exr files (e.g. Poly Haven downloads), user-supplied, offline
    hdr_strength: FloatRange = (0.6, 1.4)
    sun_elevation_deg: FloatRange = (15.0, 75.0)
    altitude_m: FloatRange = (0.0, 1000.0)
    air_density: FloatRange = (0.5, 2.0)
    aerosol_density: FloatRange = (0.2, 3.0)
    ozone_density: FloatRange = (0.5, 2.0)
    sky_strength: FloatRange = (
        0.03,
        0.08,
    )  # with the sun lamp and the point light (benchmarks/world_luminance.py)
    sun_strength: FloatRange = (0.4, 1.4)  # sun lamp irradiance, W/m^2
    sun_angle_deg: Annotated[float, Field(ge=0, le=30)] = 1.0

    _e = field_validator("sun_elevation_deg")(_range(-10, 90))
    _a = field_validator("altitude_m")(_range(0, 60000))
    _d = field_validator("air_density", "aerosol_density", "ozone_density")(_range(0, 10))
    _s = field_validator("hdr_strength", "sky_strength", "sun_strength")(_range(0, 1000))

    @field_validator("weights")
    @classmethod
    def _w(cls, v):
        if sum(v.values()) <= 0:
            raise ValueError("weights must not all be zero")
        return v

    @model_validator(mode="after")
    def _hdr(self):
        if self.weights.get("hdr", 0) > 0 and not self.hdr_folder:
            raise ValueError("weights.hdr > 0 needs world.hdr_folder (a folder of .hdr / .exr files)")
        return self


class FieldCfg(Strict):
    """The ``field`` scene kind (generator/spec/field_spec.py): a row of strawberry plants on a table-top gutter
    or a raised bed, seen from the aisle as a harvesting robot's camera sees it. A config with a ``field:``
    section makes field scenes; without one, scenes are the table-top drops."""

    # gutter: table-top growing; bed: a raised bed, plants at its aisle edge, trusses over the side; ground:
    # ground-grown (a low plasticulture bed or a matted row), fruit lying on the mulch or straw under the leaves
    supports: dict[Literal["gutter", "bed", "ground"], Annotated[float, Field(ge=0)]] = {
        "gutter": 1.0,
        "bed": 1.0,
    }
    gutter_surfaces: tuple[Literal["substrate", "plastic"], ...] = ("substrate", "plastic")
    bed_surfaces: tuple[Literal["mulch", "straw", "soil"], ...] = ("mulch", "straw", "soil")
    ground_surfaces: tuple[Literal["mulch", "white_mulch", "straw"], ...] = ("mulch", "white_mulch", "straw")
    structure: dict[Literal["greenhouse", "open"], Annotated[float, Field(ge=0)]] = {
        "greenhouse": 1.0,
        "open": 1.0,
    }
    plants_per_row: IntRange = (4, 6)
    plant_spacing_m: FloatRange = (0.2, 0.3)
    gutter_height_m: FloatRange = (0.7, 1.0)  # top of the gutter above the aisle floor
    gutter_width_m: FloatRange = (0.18, 0.26)
    bed_height_m: FloatRange = (0.2, 0.35)
    bed_width_m: FloatRange = (0.6, 0.9)
    ground_height_m: FloatRange = (
        0.03,
        0.2,
    )  # ground-grown: the bed's top above the furrow (0.03: matted row)
    ground_width_m: FloatRange = (0.6, 0.9)
    ground_inset_m: FloatRange = (0.1, 0.2)  # ground-grown: plant row's distance from the bed's edge
    back_row: Annotated[float, Field(ge=0, le=1)] = (
        0.6  # chance of a second row (without fruit) behind the aisle
    )
    aisle_width_m: FloatRange = (0.8, 1.2)
    fruiting_fraction: Annotated[float, Field(ge=0, le=1)] = 0.8  # share of plants that carry fruit
    flower_fraction: Annotated[float, Field(ge=0, le=1)] = (
        0.5  # empty truss slots given a flower or small fruit
    )
    # more or fewer leaves per plant than the preset's leaf_count range (x this factor): the occlusion control
    leaf_density: Annotated[float, Field(ge=0.2, le=3.0)] = 1.0
    # the cutting point: arc length up the stalk from the calyx top (where the stem leaves the berry); the
    # default is the middle of the 1-2 cm a picking robot leaves above the calyx (docs/field.md)
    pedicel_cut_mm: Annotated[float, Field(gt=0, le=60)] = 15.0
    camera_distance_m: FloatRange = (0.2, 0.6)  # from the camera to the fruit it looks at
    camera_pitch_deg: FloatRange = (-30.0, 15.0)  # negative: looking down
    camera_yaw_deg: FloatRange = (-25.0, 25.0)  # from facing the row square-on
    camera_roll_deg: FloatRange = (-5.0, 5.0)
    flash: Annotated[float, Field(ge=0, le=1)] = 0.5  # chance of a ring flash at the camera
    flash_strength_w: FloatRange = (2.0, 8.0)
    plant: dict[str, FloatRange] = {}  # models.plant.DEFAULT_RANGES overrides, e.g. {truss_count: [2, 3]}

    _d = field_validator("camera_distance_m")(_range(0.05, 5))
    _p = field_validator("camera_pitch_deg", "camera_yaw_deg", "camera_roll_deg")(_range(-60, 60))
    _s = field_validator(
        "plant_spacing_m",
        "gutter_height_m",
        "gutter_width_m",
        "bed_height_m",
        "bed_width_m",
        "aisle_width_m",
        "ground_height_m",
        "ground_width_m",
        "ground_inset_m",
    )(_range(0.01, 10))
    _n = field_validator("plants_per_row")(_range(1, 30))

    @field_validator("supports", "structure")
    @classmethod
    def _w(cls, v):
        if sum(v.values()) <= 0:
            raise ValueError("weights must not all be zero")
        return v

    @field_validator("plant")
    @classmethod
    def _plant(cls, v):
        from models.plant import RANGE_KEYS

        for k, r in v.items():
            if k not in RANGE_KEYS:
                raise ValueError(f"unknown plant range {k!r}; allowed: {', '.join(RANGE_KEYS)}")
            if r[0] > r[1]:
                raise ValueError(f"plant.{k}: low {r[0]} is greater than high {r[1]}")
        return v


class OutputCfg(Strict):
    """Extra per-view files next to the BOP ones (see generator/run/extra_outputs.py); all off by default."""

    depth_exr: bool = False  # depth_exr/{im}.exr: float32 depth in mm, unquantised
    normals: bool = False  # normals/{im}.exr: camera-space (OpenCV axes) unit normals
    instance_id: bool = (
        False  # instance_id/{im}.png: uint16, gt_idx + 1 per strawberry, 1000 + k per distractor
    )
    # xyz/{im}.exr: model-frame X, Y, Z (mm) of the strawberry seen at each pixel (and instance_id/ beside it)
    object_coords: bool = False
    # part_label/{im}.png: uint8 part class per pixel (generator/spec/part_classes.py), legend part_label.json
    parts: bool = False

    @model_serializer(mode="wrap")
    def _without_later_outputs_off(self, handler):
        # a config without object coordinates or part labels dumps (and hashes) exactly as before they existed: datasets made
        # earlier keep their manifest and digest (resume, merge)
        d = handler(self)
        if isinstance(d, dict):
            for key in ("object_coords", "parts"):
                if d.get(key) is False:
                    del d[key]
        return d


class Config(Strict):
    """A generator config: the ``seed`` and the sections above, with the optional ``field:`` section for field
    scenes; :func:`load_config` reads and validates one. ``digest()`` hashes what changes the output. The
    sections and keys are listed in docs/generating.md (Configs)."""

    seed: Annotated[int, Field(ge=0, le=SEED_MAX)] = 0
    dataset: DatasetCfg = DatasetCfg()
    camera: CameraCfg = CameraCfg()
    strawberries: StrawberriesCfg = StrawberriesCfg()
    distractors: DistractorsCfg = DistractorsCfg()
    background: BackgroundCfg = BackgroundCfg()
    lights: LightsCfg = LightsCfg()
    physics: PhysicsCfg = PhysicsCfg()
    render: RenderCfg = RenderCfg()
    world: WorldCfg = WorldCfg()
    output: OutputCfg = OutputCfg()
    field: FieldCfg | None = None  # present: field scenes (see FieldCfg)

    @model_validator(mode="after")
    def _paths(self):
        return self

    @model_serializer(mode="wrap")
    def _without_absent_kinds(self, handler):
        # a config without a ``field:`` section dumps (and hashes) exactly as before scene kinds existed
        d = handler(self)
        if isinstance(d, dict) and d.get("field", 0) is None:
            del d["field"]
        return d

    def digest(self) -> str:
        """Hash of everything that changes the output (threads excluded: it changes only speed)."""
        d = self.model_dump(mode="json")
        d["render"].pop("threads", None)
        d["render"].pop("device", None)  # CPU and GPU renders of a scene give the same annotation files
        d["dataset"].pop("scenes", None)  # more scenes extend a dataset; they do not change it
        if self.strawberries.assets and Path(self.strawberries.assets).is_file():
            d["strawberries"]["assets_sha256"] = hashlib.sha256(
                Path(self.strawberries.assets).read_bytes()
            ).hexdigest()
        return hashlib.sha256(json.dumps(d, sort_keys=True).encode()).hexdigest()[:16]


def _format_error(path: str, e: ValidationError, flags: dict | None = None) -> str:
    flags = flags or {}
    errs = e.errors()
    from_flags = [err for err in errs if _flag_of(err["loc"], flags)]
    lines = [] if len(from_flags) == len(errs) else [f"{path}: invalid config"]
    for err in errs:
        loc = ".".join(str(x) for x in err["loc"]) or "(top level)"
        flag = _flag_of(err["loc"], flags)
        if flag:  # the value came from a command-line flag, not from the file: say so
            lines.append(f"{flag}: {err['msg']} (got {err.get('input')!r}; sets {loc})")
            continue
        msg = err["msg"]
        if err["type"] == "extra_forbidden":
            msg = "unknown key"
            parent = err["loc"][:-1]
            allowed = _allowed_keys(parent)
            if allowed:
                msg += f" (allowed: {', '.join(allowed)})"
        elif err["type"] == "literal_error" and "expected" in err.get("ctx", {}):
            msg = f"must be one of {err['ctx']['expected']}, got {err.get('input')!r}"
        lines.append(f"  {loc}: {msg}")
    return "\n".join(lines)


def _flag_of(loc, flags: dict) -> str | None:
    """The flag that set the value at ``loc`` (a key path), if any."""
    key = ".".join(str(x) for x in loc)
    for k, flag in flags.items():
        if key == k or key.startswith(k + "."):
            return flag
    return None


def _allowed_keys(loc) -> list[str]:
    model: type[BaseModel] = Config
    for part in loc:
        f = model.model_fields.get(str(part))
        if f is None or not (isinstance(f.annotation, type) and issubclass(f.annotation, BaseModel)):
            return []
        model = f.annotation
    return list(model.model_fields)


def load_config(
    path: str | Path | None = None, overrides: dict | None = None, flags: dict | None = None
) -> Config:
    """Load and validate a YAML config (default: the embedded quickstart), then apply overrides.

    ``overrides`` maps dotted key paths ("render.samples") to values; ``flags`` maps the same key paths to
    the command-line flags that set them, so an error in such a value names the flag, not the file.
    """
    p = Path(path) if path else EMBEDDED_DEFAULT
    data = read_yaml_mapping(p)
    for key, val in (overrides or {}).items():
        node = data
        parts = key.split(".")
        for i, part in enumerate(parts[:-1]):
            node = node.setdefault(part, {})
            if not isinstance(node, dict):
                where = ".".join(parts[: i + 1])
                raise UserError(
                    f"{p}: invalid config\n  {where}: must be a mapping of keys, got "
                    f"{type(node).__name__} {node!r}"
                )
        node[parts[-1]] = val
    try:
        return Config.model_validate(data)
    except ValidationError as e:
        raise UserError(_format_error(str(p), e, flags)) from None
