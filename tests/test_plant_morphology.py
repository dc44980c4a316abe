"""Plants sampled from the field presets stay inside the published morphology (MORPHOLOGY below, sources
in docs/field.md); leaves droop with petiole length and load; a floor holds leaves and fruit on it."""

import numpy as np
import pytest
from cli_runner import ROOT

from generator.spec.config import load_config
from models.plant import (
    PART_LEAF,
    PART_PEDICEL,
    REST_HEIGHT_MM,
    PlantParams,
    build_plant,
    leaf_sag_deg,
    lie_on_floor,
    sample_plant_params,
)

# Published morphology of cultivated strawberry (Fragaria x ananassa) plants, the bounds every preset's
# ranges (configs/field*.yaml, ``field.plant``) stay inside. Sources and how each range was read from them:
# docs/field.md, "Plant morphology".
MORPHOLOGY = {
    "leaf_count": (6, 30),  # leaves per plant, a multi-crowned productive plant in fruit
    "petiole_length_mm": (60.0, 250.0),
    "leaflet_length_mm": (40.0, 100.0),  # terminal leaflet
    "leaflet_aspect": (0.6, 0.95),  # terminal leaflet width / length
    "truss_count": (1, 6),  # inflorescences per plant carrying fruit at one time
    "berries_per_truss": (1, 7),  # fruits set on one inflorescence at one time (primary to tertiary)
    "peduncle_length_mm": (60.0, 250.0),
    "pedicel_length_mm": (20.0, 70.0),
}
PRESETS = ["field.yaml", "field_gutter.yaml", "field_bed.yaml", "field_ground.yaml"]


@pytest.mark.parametrize("preset", PRESETS)
def test_preset_plants_stay_inside_the_published_ranges(preset):
    cfg = load_config(ROOT / "configs" / preset)
    rng = np.random.default_rng(0)
    seen = {k: [] for k in MORPHOLOGY}
    for _ in range(2000):
        p = sample_plant_params(rng, dict(cfg.field.plant))
        for k, (lo, hi) in MORPHOLOGY.items():
            v = getattr(p, k)
            assert lo <= v <= hi, (preset, k, v, (lo, hi))
            seen[k].append(v)
    for k, vals in seen.items():  # and the presets use their ranges: not one value per trait
        assert np.ptp(vals) > 0, k


def test_the_occlusion_control_scales_leaves_and_the_morphology_check_can_fail():
    from generator.spec.field_sampling import sample_field  # noqa: F401 (the key is a field one)

    cfg = load_config(ROOT / "configs" / "field_bed.yaml")
    assert cfg.field.leaf_density == 1.0
    dense = load_config(ROOT / "configs" / "field_bed.yaml", {"field.leaf_density": 2.5})
    assert dense.field.leaf_density == 2.5
    # negative control: the default table-top plant ranges (models.plant.DEFAULT_RANGES, 4-9 leaves) fall
    # outside the published leaves per plant of a productive plant
    rng = np.random.default_rng(1)
    counts = [sample_plant_params(rng).leaf_count for _ in range(200)]
    assert min(counts) < MORPHOLOGY["leaf_count"][0]


def test_leaves_droop_more_with_longer_petioles_and_bigger_blades():
    p = PlantParams(petiole_droop=1.0)
    assert leaf_sag_deg(p, 200, 55) > leaf_sag_deg(p, 120, 55) > 0
    assert leaf_sag_deg(p, 150, 80) > leaf_sag_deg(p, 150, 50)
    assert leaf_sag_deg(PlantParams(), 200, 80) == 0.0  # upright without petiole_droop
    # on the built plant: drooping leaves end lower than upright ones (same seed, same organs)
    kw = dict(leaf_count=8, truss_count=0, petiole_length_mm=180.0, leaflet_length_mm=70.0, seed=3)
    up, down = build_plant(PlantParams(**kw)), build_plant(PlantParams(**kw, petiole_droop=1.2))
    z_up = up.vertices[np.unique(up.faces[up.part == PART_LEAF]), 2]
    z_down = down.vertices[np.unique(down.faces[down.part == PART_LEAF]), 2]
    assert np.median(z_down) < np.median(z_up) - 40.0


def test_a_floor_holds_leaves_and_trusses_on_its_side_of_the_edge():
    kw = dict(
        leaf_count=14,
        truss_count=3,
        berries_per_truss=3,
        petiole_length_mm=200.0,
        petiole_droop=1.3,
        truss_droop=1.2,
        peduncle_length_mm=140.0,
        seed=5,
    )
    free = build_plant(PlantParams(**kw))
    held = build_plant(PlantParams(**kw, floor_mm=5.0, edge_mm=60.0))
    leaf = np.unique(held.faces[held.part == PART_LEAF])
    v = held.vertices[leaf]
    near = v[:, 0] < 60.0
    assert v[near, 2].min() >= 5.0 + 0.5 - 1e-6  # nothing under the floor on the support's side
    assert (v[~near, 2] < 5.0).any()  # past the edge, leaves hang below it
    fv = free.vertices[np.unique(free.faces[free.part == PART_LEAF])]
    assert (fv[fv[:, 0] < 60.0, 2] < 5.0).any()  # (negative control: without the floor they go below)
    # trusses fan out over the edge (+x); pedicels ending on the floor end REST_HEIGHT_MM above it
    assert np.mean([s.point_mm[0] for s in held.slots]) > 0
    for s in held.slots:
        if s.rests:
            assert s.point_mm[2] >= 5.0 + REST_HEIGHT_MM - 1e-6 and s.point_mm[0] < 60.0
    ped = held.vertices[np.unique(held.faces[held.part == PART_PEDICEL])]
    assert ped[ped[:, 0] < 60.0 - 5.0, 2].min() > 5.0  # stalks on the floor lie on it, not in it


def test_a_berry_lies_on_the_floor_touching_it():
    from models.plant import berry_stem_top
    from models.strawberry import EVAL_RES, build_strawberry, sample_params

    rng = np.random.default_rng(2)
    for _ in range(5):
        m = build_strawberry(sample_params(rng), EVAL_RES)
        top, up = berry_stem_top(m)
        pivot = np.array([40.0, 0.0, 5.0 + REST_HEIGHT_MM])
        from models.plant.rotations import align

        d = np.array([0.94, 0.0, -0.34])
        R0 = align(up, -d / np.linalg.norm(d))
        R = lie_on_floor(m.vertices, R0, top, pivot, 5.0)
        assert R is not None
        v = (m.vertices - top) @ R.T + pivot
        assert v[:, 2].min() >= 5.5 - 1e-9  # no penetration
        assert v[:, 2].min() < 5.5 + 0.5  # and resting: the lowest point within 0.5 mm of the gap
        assert np.allclose(R @ R.T, np.eye(3), atol=1e-9)
