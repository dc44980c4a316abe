"""Collision proxies (bpy-free): small, convex, outward-facing, hugging the render mesh, deterministic."""

import numpy as np
from oracles import proxy_gap
from scipy.spatial import ConvexHull

from generator.spec.proxies import MAX_PROXY_VERTICES, convex_proxy


def test_berry_proxies_are_small_and_tight():
    from models.strawberry import FULL_RES, build_strawberry, variant_params

    for v in range(6):
        _, params = variant_params(v, 0)
        m = build_strawberry(params, FULL_RES)
        pv, pf = convex_proxy(m.vertices)
        assert len(pv) <= MAX_PROXY_VERTICES < len(m.vertices) / 100
        # every proxy vertex is a mesh vertex: the proxy never sticks out of the berry
        assert np.isin(
            pv.view([("", pv.dtype)] * 3), m.vertices.astype(np.float64).view([("", pv.dtype)] * 3)
        ).all()
        # and the berry reaches at most half a millimetre beyond it (how far a contact can sink)
        assert proxy_gap(m.vertices, pv) < 0.5
        # a closed, outward-facing triangle mesh: positive volume from the signed tetrahedra
        vol = np.einsum("ij,ij->i", pv[pf[:, 0]], np.cross(pv[pf[:, 1]], pv[pf[:, 2]])).sum() / 6
        assert abs(vol - ConvexHull(pv).volume) < 1e-6 * abs(vol)
        p2, f2 = convex_proxy(m.vertices)
        assert np.array_equal(pv, p2) and np.array_equal(pf, f2)


def test_small_meshes_keep_their_hull():
    rng = np.random.default_rng(0)
    v = rng.normal(size=(40, 3))
    pv, _ = convex_proxy(v)
    assert len(pv) == len(ConvexHull(v).vertices) and proxy_gap(v, pv) < 1e-9
