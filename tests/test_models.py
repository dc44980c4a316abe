"""Procedural strawberry geometry and BOP model export (bpy-free)."""

import hashlib
import json
import subprocess
import sys

import numpy as np
import pytest
import trimesh
from oracles import berry_body

from bop.model_info import diameter, rotational_asymmetry
from models.deform import falloff_weight, proportional_edit
from models.export import export_models
from models.strawberry import (
    CANONICAL_VARIANTS,
    PART_ACHENE,
    PART_LEAF,
    BodySurface,
    achene_lattice,
    build_strawberry,
    canonical_params,
    sample_params,
    variant_params,
)


@pytest.fixture(scope="module")
def canon():
    return {n: build_strawberry(canonical_params(n)) for n in CANONICAL_VARIANTS}


def test_six_canonical_variants_with_distinct_shapes(canon):
    assert len(canon) == 6
    shapes = {m.params.shape for m in canon.values()}
    assert len(shapes) == 6
    # shape descriptors: aspect ratio and where along the axis the berry is widest
    desc = []
    for m in canon.values():
        b = berry_body(m)
        v = b.vertices
        z = (v[:, 2] - v[:, 2].min()) / np.ptp(v[:, 2])
        r = np.linalg.norm(v[:, :2] + m.origin_mm[:2], axis=1)  # distance from the body's axis
        bins = np.clip((z * 10).astype(int), 0, 9)
        prof = np.array([r[bins == k].max() for k in range(10)]) / r.max()
        desc.append(prof)
    desc = np.array(desc)
    d = np.linalg.norm(desc[:, None] - desc[None], axis=2)
    assert d[np.triu_indices(6, 1)].min() > 0.08, d


@pytest.mark.parametrize("seed", range(12))
def test_sizes_in_range_and_body_closed(seed):
    name, p = variant_params(6 + seed, base_seed=3)
    m = build_strawberry(p)
    b = berry_body(m)
    assert b.is_watertight and b.is_winding_consistent
    assert b.volume > 0
    ext = b.extents
    length = ext[2] + BodySurface(p).dimple  # the calyx dimple sits inside the top
    assert 25.0 <= length <= 45.0
    width = max(ext[0], ext[1])
    assert 0.95 <= length / width <= 1.5


def test_canonical_sizes_and_closed(canon):
    for m in canon.values():
        p = m.params
        assert 25 <= p.length_mm <= 45 and 1.0 <= p.length_mm / p.diameter_mm <= 1.4
        assert berry_body(m).is_watertight


def test_achenes_are_geometry_in_pits(canon):
    m = canon["conic"]
    p = m.params
    n = len(m.achene_centers)
    assert 0.8 * p.achene_count <= n <= 1.2 * p.achene_count
    assert 200 <= n <= 400
    # each seed is its own closed little solid
    seeds = trimesh.Trimesh(m.vertices, m.faces[m.part == PART_ACHENE], process=True)
    comps = seeds.split(only_watertight=True)
    assert len(comps) == n
    # pits: body vertices right at an achene lie below the smooth surface
    # (the achenes are jittered off the ideal lattice, so the pits are found around the model's own centres:
    # the smooth surface point under each achene, which the pit moved inward)
    b = berry_body(m)
    centers = m.achene_centers
    _, idx = trimesh.proximity.ProximityQuery(b).vertex(centers)
    moved = np.linalg.norm(b.vertices[idx] - centers, axis=1)
    assert np.median(moved) > 0.5 * p.pit_depth_mm
    # and off the lattice: the jitter moved the centres (by about a fifth of the spacing at most)
    surf = BodySurface(p)
    t, th = achene_lattice(surf, p.achene_count, p.spirals)
    off = np.linalg.norm(surf.point(t, th) - (centers + m.origin_mm), axis=1)
    spacing = np.sqrt(np.pi * p.diameter_mm * p.length_mm / n)
    assert 0.02 * spacing < np.median(off) < 0.35 * spacing


def test_phyllotaxis_spiral_counts():
    p = canonical_params("conic").replace(spirals=(18, 21), achene_count=320)
    surf = BodySurface(p)
    t, th = achene_lattice(surf, p.achene_count, p.spirals)
    # In (theta, s) the lattice is spanned by e1 = (a, h), e2 = (a, -h m / n); moving along e1 n times
    # and e2 m times closes the circle, which is what "m and n spirals" means. Recover the two nearest
    # neighbour directions and count how many steps close a full turn.
    s = t  # monotone in s; the counting below only needs angles
    i = len(th) // 2
    d_th = np.angle(np.exp(1j * (th - th[i])))
    near = np.argsort(np.hypot(d_th, (s - s[i]) * 5))[1:7]
    steps = np.abs(d_th[near])
    steps = steps[steps > 1e-6]
    a = 2 * np.pi / (18 + 21)
    assert np.isclose(steps.min(), a, rtol=1e-6)


def test_sepals_and_stem(canon):
    for m in canon.values():
        leaf = trimesh.Trimesh(m.vertices, m.faces[m.part == PART_LEAF], process=True)
        parts = leaf.split(only_watertight=False)
        assert len(parts) == m.params.sepal_count + 1  # sepals plus the stem
        assert 9 <= m.params.sepal_count <= 12
        stem_top = m.vertices[:, 2].max()
        assert stem_top > berry_body(m).vertices[:, 2].max() + 0.5 * m.params.stem_length_mm


def test_no_stem_option():
    p = canonical_params("conic").replace(stem=False)
    m = build_strawberry(p)
    leaf = trimesh.Trimesh(m.vertices, m.faces[m.part == PART_LEAF], process=True)
    assert len(leaf.split(only_watertight=False)) == p.sepal_count


def test_sepals_differ_by_random_bends(canon):
    m = canon["globose"]
    p = m.params
    tips = m.sepal_tips
    z_top = berry_body(m).vertices[:, 2].max()
    # tips spread around (not all at one height): the proportional edits bend each one differently
    assert np.std(tips[:, 2] - z_top) > 0.3
    assert len(tips) == p.sepal_count


def _digest(name):
    m = build_strawberry(canonical_params(name))
    return hashlib.sha256(m.vertices.tobytes() + m.faces.tobytes()).hexdigest()


def test_deterministic_across_processes():
    code = (
        "import hashlib; from models.strawberry import *; "
        "ms=[build_strawberry(canonical_params(n)) for n in CANONICAL_VARIANTS]; "
        "print(' '.join(hashlib.sha256(m.vertices.tobytes()+m.faces.tobytes()).hexdigest() for m in ms))"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True
    ).stdout.split()
    assert out == [_digest(n) for n in CANONICAL_VARIANTS]


def test_seeded_variants_differ_and_repeat():
    a = build_strawberry(sample_params(np.random.default_rng(5)))
    b = build_strawberry(sample_params(np.random.default_rng(5)))
    c = build_strawberry(sample_params(np.random.default_rng(6)))
    assert np.array_equal(a.vertices, b.vertices)
    assert a.vertices.shape != c.vertices.shape or not np.allclose(a.vertices, c.vertices)


def test_bad_params_rejected():
    with pytest.raises(ValueError, match="shape must be one of"):
        build_strawberry(canonical_params("conic").replace(shape="banana"))
    with pytest.raises(ValueError, match="unknown variant"):
        canonical_params("banana")


def test_proportional_edit_falloff():
    v = np.array([[0.0, 0, 0], [0.5, 0, 0], [1.0, 0, 0], [2.0, 0, 0]])
    out = proportional_edit(v, [0, 0, 0], [0, 0, 1.0], radius=1.0)
    assert out[0, 2] == pytest.approx(1.0)
    assert out[1, 2] == pytest.approx(0.5)  # smoothstep at half radius
    assert out[2, 2] == 0 and out[3, 2] == 0
    assert falloff_weight(np.array([0.25]), 1.0, "linear")[0] == pytest.approx(0.75)
    with pytest.raises(ValueError):
        falloff_weight(np.array([0.0]), 0.0)


def test_diameter_is_largest_vertex_distance():
    rng = np.random.default_rng(0)
    v = rng.normal(size=(400, 3)) * [3, 1, 1]
    brute = max(np.linalg.norm(v[i] - v, axis=1).max() for i in range(len(v)))
    assert diameter(v) == pytest.approx(brute)


@pytest.mark.parametrize("cloud", ["berry", "cube_ties", "needle", "flat"])
def test_diameter_has_the_bits_of_measuring_every_pair_with_fixedmath(cloud):
    """scipy's C distances only pick the pairs to measure: the value is fixedmath's over all pairs, bit for bit
    (models_info.json's diameter must not depend on the CPU), with ties, a needle and a flat (hull-less) set."""
    from scipy.spatial import ConvexHull

    from common import fixedmath as fm
    from models.export import build_model

    def hull_of(m):  # the berry's hull vertices (all 25,000 vertices' pairs would take 20 s)
        v = np.asarray(m.vertices, dtype=np.float64)
        return v[ConvexHull(v).vertices]

    rng = np.random.default_rng(3)
    v = {
        "berry": lambda: hull_of(build_model(1, 0)[2]),
        "cube_ties": lambda: np.array([[x, y, z] for x in (0, 7) for y in (0, 7) for z in (0, 7)], float),
        "needle": lambda: rng.normal(size=(3000, 3)) * [40, 0.5, 0.5],
        "flat": lambda: np.c_[rng.normal(size=(500, 2)), np.zeros(500)],
    }[cloud]()
    every_pair = max(
        float(fm.norm(v[i : i + 256, None] - v[None], axis=2).max()) for i in range(0, len(v), 256)
    )
    assert diameter(v).hex() == every_pair.hex()


def test_symmetry_measure_distinguishes():
    cyl = trimesh.creation.cylinder(radius=10, height=30, sections=128)
    box = trimesh.creation.box((20, 10, 30))
    assert rotational_asymmetry(cyl.vertices, cyl.faces)["asymmetry"] < 0.005
    assert rotational_asymmetry(box.vertices, box.faces)["asymmetry"] > 0.05


@pytest.mark.slow
def test_export_models_bop_rules(tmp_path):
    info = export_models(tmp_path, n_variants=2, seed=0, log=lambda *_: None)
    assert set(info) == {"1", "2"}
    variants = json.loads((tmp_path / "models" / "strawberry_variants.json").read_text())
    for oid in ("1", "2"):
        ply = tmp_path / "models" / f"obj_{int(oid):06d}.ply"
        header = ply.read_bytes()[:600].decode("latin1")
        assert "property float nx" in header and "property uchar red" in header
        assert "element face" in header
        m = trimesh.load(ply, process=False)
        assert m.faces.shape[1] == 3
        assert m.visual.vertex_colors.shape[0] == len(m.vertices)
        v = np.asarray(m.vertices)
        e = info[oid]
        # mm: a strawberry with its stem is a few centimetres
        assert 30 < e["diameter"] < 90
        hull = np.asarray(trimesh.convex.convex_hull(v).vertices)  # brute force over hull points
        brute = max(np.linalg.norm(hull[i] - hull, axis=1).max() for i in range(len(hull)))
        assert e["diameter"] == pytest.approx(brute, rel=1e-9)
        assert [e["min_x"], e["min_y"], e["min_z"]] == pytest.approx(v.min(0).tolist())
        assert [e["size_x"], e["size_y"], e["size_z"]] == pytest.approx(np.ptp(v, 0).tolist())
        # symmetry declared exactly when the measured asymmetry is at most half of 1 % of the diameter
        assert ("symmetries_continuous" in e) == (variants[oid]["asymmetry"] <= 0.005)
        low = trimesh.load(tmp_path / "models_eval" / f"obj_{int(oid):06d}.ply", process=False)
        assert len(low.faces) < len(m.faces) / 4
        # BOP's model frame: the origin is the centre of the model's 3D bounding box (models_eval too)
        assert np.abs(0.5 * (v.min(0) + v.max(0))).max() < 0.01
        assert np.abs(0.5 * (low.vertices.min(0) + low.vertices.max(0))).max() < 0.6  # coarser, same frame
    forced = export_models(tmp_path / "f", n_variants=1, declare_symmetry="always", log=lambda *_: None)
    # the declared axis is the berry's: +Z through the body's centre line, which is off the bbox centre
    o = build_strawberry(variant_params(0)[1]).origin_mm
    sym = forced["1"]["symmetries_continuous"]
    assert sym[0]["axis"] == [0.0, 0.0, 1.0]
    assert sym[0]["offset"] == pytest.approx([-o[0], -o[1], 0.0], abs=1e-9)
    # the stem and sepals shift the box centre (the stem stub is 6-12 mm since the field work: > 1.5 mm)
    assert np.hypot(o[0], o[1]) > 0.01 and abs(o[2]) > 1.5


def test_export_cli_errors(tmp_path):
    r = subprocess.run(
        [sys.executable, "-m", "generator", "export-models", "--out", str(tmp_path), "--variants", "0"],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 2 and "--variants" in r.stderr and "Traceback" not in r.stderr
