"""Procedural strawberry plant (models.plant): determinism, leaves, closed leaflets, teeth, berries."""

import hashlib
import subprocess
import sys

import numpy as np
import pytest
from cli_runner import ROOT
from oracles import face_submesh, min_leaf_clearance

from models.plant import (
    PART_LEAF,
    PlantParams,
    berry_stem_top,
    build_plant,
    place_berries,
    sample_plant_params,
)
from models.strawberry import EVAL_RES, build_strawberry, sample_params

HASH = """
import hashlib, numpy as np
from models.plant import build_plant, sample_plant_params
m = build_plant(sample_plant_params(np.random.default_rng(7)))
print(hashlib.sha256(np.ascontiguousarray(m.vertices).tobytes() + m.faces.tobytes()).hexdigest())
"""


def test_deterministic_across_processes():
    out = [
        subprocess.run(
            [sys.executable, "-c", HASH],
            capture_output=True,
            text=True,
            check=True,
            cwd=ROOT,
            env={"PYTHONPATH": str(ROOT), "PATH": ""},
        ).stdout.strip()
        for _ in range(2)
    ]
    assert len(out[0]) == 64 and out[0] == out[1]
    other = build_plant(sample_plant_params(np.random.default_rng(8)))
    assert (
        hashlib.sha256(np.ascontiguousarray(other.vertices).tobytes() + other.faces.tobytes()).hexdigest()
        != out[0]
    )


def _components_of_leaf(m):
    import trimesh

    leaf = face_submesh(m.vertices, m.faces, m.part == PART_LEAF)
    return trimesh.graph.split(leaf, only_watertight=False)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_leaf_count_in_range_and_each_leaflet_closed(seed):
    ranges = {"leaf_count": (3, 8)}
    p = sample_plant_params(np.random.default_rng(seed), ranges)
    assert 3 <= p.leaf_count <= 8
    m = build_plant(p)
    comps = _components_of_leaf(m)
    assert len(comps) == 3 * p.leaf_count  # trifoliate: three separate leaflets per leaf
    for c in comps:
        assert c.is_watertight
        assert c.volume > 0  # outward-facing closed solid
        # thin: volume is about area/2 * thickness
        assert c.volume == pytest.approx(c.area / 2 * p.leaf_thickness_mm, rel=0.25)


@pytest.mark.parametrize("teeth, depth", [(3, 0.3), (5, 0.05), (9, 0.1), (14, 0.08), (25, 0.12)])
def test_margin_has_the_configured_teeth(teeth, depth):
    m = build_plant(PlantParams(leaf_count=2, teeth=teeth, tooth_depth=depth, truss_count=0))
    for lf in m.leaflets:
        g = lf.grid
        mid = g.shape[1] // 2
        for col in (0, -1):
            # half-width along the blade, measured on the built geometry (margin vertex to midrib vertex)
            hw = np.linalg.norm(m.vertices[g[:, col]] - m.vertices[g[:, mid]], axis=1)
            inner = hw[1:-1]
            peaks = np.flatnonzero((inner > hw[:-2]) & (inner > hw[2:]))
            assert len(peaks) == teeth, (len(peaks), teeth)


def _swing_deg(plant, berries, pb):
    """How far a hung berry's stem (base -> top) is turned off pointing up its pedicel's end (0 for a berry
    hanging straight), measured from its pose; a berry lying on the floor counts as not swung."""
    slot = plant.slots[pb.slot]
    if slot.rests:
        return 0.0
    _, up = berry_stem_top(berries[pb.berry])
    d = slot.direction / np.linalg.norm(slot.direction)
    return float(np.degrees(np.arccos(np.clip(np.dot(pb.R @ up, -d), -1.0, 1.0))))


def _plant_with_berries(seed):
    rng = np.random.default_rng(seed)
    p = sample_plant_params(rng, {"truss_count": (2, 3), "berries_per_truss": (2, 3)})
    plant = build_plant(p)
    berries = [build_strawberry(sample_params(rng), EVAL_RES) for _ in plant.slots]
    return plant, berries, place_berries(plant, berries, rng)


def test_pedicel_meets_stem_top_and_berries_hang():
    plant, berries, placed = _plant_with_berries(3)
    assert len(placed) >= 4
    for pb in placed:
        top, up = berry_stem_top(berries[pb.berry])
        assert np.allclose(pb.R @ pb.R.T, np.eye(3), atol=1e-9) and np.linalg.det(pb.R) == pytest.approx(1.0)
        assert np.linalg.norm(pb.R @ top + pb.t - plant.slots[pb.slot].point_mm) < 1.0
        # hangs: the berry's axis (+Z, towards the stem) points up, its tip lies below the pedicel end
        axis = pb.R @ np.array([0, 0, 1.0])
        assert axis[2] > 0.5
        v = berries[pb.berry].vertices @ pb.R.T + pb.t
        assert v[:, 2].min() < plant.slots[pb.slot].point_mm[2] - 20
        # the pedicel ends on the berry's stem: nearest pedicel vertex within 1 mm of the stem top
        ped = plant.vertices[np.unique(plant.faces[plant.part == 3])]
        assert np.linalg.norm(ped - (pb.R @ top + pb.t), axis=1).min() < 1.0


# Of seeds 100-119 (the 20 plants this test once swept, with the 12-30 mm berry stems of then), 104 and 113 came
# closest to the leaves (-0.84 and 0.28 mm: a leaf touches the berry), 103 and 109 swung the most berries clear.
WORST_PLANT_SEEDS = (104, 113, 103, 109)


@pytest.mark.slow
def test_no_berry_leaf_penetration_on_the_worst_plants():
    worst = 10.0
    total = swung = 0
    for seed in WORST_PLANT_SEEDS:
        # low, drooping leaves so leaves and berries meet and the nudging has work to do
        rng = np.random.default_rng(seed)
        p = sample_plant_params(
            rng,
            {
                "petiole_length_mm": (30, 50),
                "leaf_lift_deg": (-30, -10),
                "truss_count": (2, 3),
                "berries_per_truss": (2, 3),
            },
        )
        plant = build_plant(p)
        berries = [build_strawberry(sample_params(rng), EVAL_RES) for _ in plant.slots]
        placed = place_berries(plant, berries, rng)
        total += len(placed)
        swung += sum(_swing_deg(plant, berries, pb) > 1.0 for pb in placed)
        c = min_leaf_clearance(plant, berries, placed)
        worst = min(worst, c)
        assert c >= -1.0, (seed, c)
    print(
        f"worst clearance over {len(WORST_PLANT_SEEDS)} plants: {worst:.3f} mm, {total} berries placed, "
        f"{swung} swung clear"
    )
    assert total >= 20  # 23 since the berries' stems are 6-12 mm (they hang closer to the leaves)
    assert swung >= 10  # these plants do put leaves in the berries' way: the nudging was exercised
    assert worst < 0.5  # and the worst case is a real contact, within the 1 mm tolerance


def test_penetration_is_detected():
    plant, berries, placed = _plant_with_berries(3)
    pb = placed[0]
    # move the berry into a leaflet: centre of the first leaflet's blade
    g = plant.leaflets[0].grid
    target = plant.vertices[g[g.shape[0] // 2, g.shape[1] // 2]]
    moved = type(pb)(
        pb.slot, pb.berry, pb.R, pb.t + (target - (pb.R @ berries[pb.berry].vertices.mean(0) + pb.t))
    )
    assert min_leaf_clearance(plant, berries, [moved]) < -5.0


@pytest.mark.parametrize(
    "kw, msg",
    [
        ({"leaf_count": 0}, "leaf_count must be in [1, 40]"),
        ({"teeth": 100}, "teeth must be in [3, 25]"),
        ({"leaflet_length_mm": float("nan")}, "leaflet_length_mm must be in"),
        ({"curl": "a"}, "curl must be a number"),
        ({"leaf_count": 2.5}, "leaf_count must be an integer"),
    ],
)
def test_params_validation(kw, msg):
    with pytest.raises(ValueError, match=msg.replace("[", r"\[").replace("]", r"\]")):
        build_plant(PlantParams(**kw))


def test_params_roundtrip_and_unknown_keys():
    p = sample_plant_params(np.random.default_rng(5))
    assert PlantParams.from_dict(p.to_dict()) == p
    with pytest.raises(ValueError, match="unknown plant parameter"):
        PlantParams.from_dict({"leaves": 3})
    with pytest.raises(ValueError, match="unknown plant range"):
        sample_plant_params(np.random.default_rng(0), {"leaves": (1, 2)})
    with pytest.raises(ValueError, match="lo <= hi"):
        sample_plant_params(np.random.default_rng(0), {"leaf_count": (5, 2)})


def test_winding_number_has_the_bits_of_the_vector_formula_and_tells_inside_from_outside():
    """The per-coordinate winding number equals Van Oosterom and Strackee's formula written with vectors
    (fixedmath's norm and row dots, numpy's cross product) bit for bit, so the berries hang where they did; and
    it is ~1 inside a berry's body, ~0 outside."""
    from common import fixedmath as fm
    from models.plant.clearance import body_world, winding_number

    rng = np.random.default_rng(5)
    body = body_world(build_strawberry(sample_params(rng), EVAL_RES), np.eye(3), np.zeros(3))
    tri = np.asarray(body.triangles)
    pts = rng.uniform(body.bounds[0] - 2, body.bounds[1] + 2, size=(600, 3))
    a, b, c = (tri[None, :, k, :] - pts[:, None, :] for k in range(3))
    la, lb, lc = (fm.norm(x, axis=2) for x in (a, b, c))
    det = fm.dot_rows(a, np.cross(b, c))
    den = la * lb * lc + fm.dot_rows(a, b) * lc + fm.dot_rows(b, c) * la + fm.dot_rows(c, a) * lb
    vector_form = np.abs(fm.arctan2(det, den).sum(1) / (2 * np.pi))
    w = winding_number(tri, pts, chunk=len(tri) * 64)  # several chunks
    assert w.tobytes() == vector_form.tobytes()
    inside = w > 0.5
    assert np.all(np.minimum(np.abs(w), np.abs(w - 1)) < 1e-6)  # a closed body: 0 or 1
    assert np.array_equal(inside, body.contains(pts))  # trimesh's ray test agrees
    assert 50 < inside.sum() < 550


def test_nearest_vertex_from_the_tree_is_the_dense_expressions_choice():
    """bodies_clear's nearest vertices (a k-d tree picks the candidates, the expansion |v|^2 + |b|^2 - 2 v.b
    decides) are the indices the dense expression's argmin gives, first among equals, for two overlapping
    berry bodies and for a copy with every vertex twice (ties)."""
    from scipy.spatial import cKDTree

    from common import fixedmath as fm
    from models.plant.clearance import body_world, nearest_by_expansion

    rng = np.random.default_rng(8)
    m = build_strawberry(sample_params(rng), EVAL_RES)
    a = body_world(m, np.eye(3), np.array([200.0, -150.0, 300.0]))
    b = body_world(m, np.eye(3), np.array([212.0, -147.0, 305.0]))
    v = np.asarray(a.vertices)
    for bv in (np.asarray(b.vertices), np.repeat(np.asarray(b.vertices), 2, axis=0)):
        dense = ((v * v).sum(1)[:, None] + (bv * bv).sum(1)[None] - fm.matmul(2.0 * v, bv.T)).argmin(1)
        assert np.array_equal(nearest_by_expansion(v, bv, cKDTree(bv)), dense)
