"""Shader node graphs (bpy) and the bpy mesh adapter."""

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from oracles import group_node  # noqa: E402

from materials.blender import strawberry as sm  # noqa: E402
from materials.blender.nodes import use_node_tree  # noqa: E402
from models.blender import object_vertices_mm, strawberry_object  # noqa: E402
from models.strawberry import PART_SKIN, build_strawberry, canonical_params  # noqa: E402


@pytest.fixture
def fresh():
    bpy.ops.wm.read_homefile(use_empty=True)
    yield
    bpy.ops.wm.read_homefile(use_empty=True)


def _links(tree):
    return {
        (l.from_node.name, l.from_socket.identifier, l.to_node.name, l.to_socket.identifier)
        for l in tree.links
    }


def test_skin_group_is_the_papers_graph(fresh):
    g = sm.build_skin_group()
    n = g.nodes
    assert n["Gradient"].bl_idname == "ShaderNodeTexGradient"
    assert n["Perlin Noise"].bl_idname == "ShaderNodeTexNoise"
    sub, add = n["Gradient minus Noise"], n["Yellow Add"]
    assert sub.bl_idname == add.bl_idname == "ShaderNodeMix"
    assert sub.data_type == add.data_type == "RGBA"
    assert sub.blend_type == "SUBTRACT" and add.blend_type == "ADD"
    links = _links(g)
    # gradient (through the bias) is A of the subtraction, the noise is B
    assert ("Gradient", "Color", "Gradient Bias", "A_Color") in links
    assert ("Gradient Bias", "Result_Color", "Gradient minus Noise", "A_Color") in links
    assert ("Perlin Noise", "Color", "Gradient minus Noise", "B_Color") in links
    # the subtraction drives the factor of the yellow ADD blend (scaled by Yellow Amount)
    fac_src = [l.from_node for l in g.links if l.to_node == add and l.to_socket.identifier == "Factor_Float"]
    assert fac_src and any(l.from_node == sub for l in g.links if l.to_node == fac_src[0])
    assert ("Yellow Add", "Result_Color", "Skin BSDF", "Base Color") in links
    bsdf = n["Skin BSDF"]
    assert bsdf.bl_idname == "ShaderNodeBsdfPrincipled"
    sss = [l for l in g.links if l.to_node == bsdf and l.to_socket.name == "Subsurface Weight"]
    assert sss and sss[0].from_node.bl_idname == "NodeGroupInput"
    weight = g.interface.items_tree["Subsurface Weight"]
    assert 0.1 <= weight.default_value <= 1.0
    # the gradient runs along the berry: object Z mapped over the body
    assert ("Coordinates", "Object", "Perlin Noise", "Vector") in links
    names = {i.name for i in g.interface.items_tree if getattr(i, "in_out", None) == "INPUT"}
    assert {"Ripeness", "Noise Scale", "Yellow Tint", "Subsurface Weight", "Instance Seed"} <= names


def test_leaf_and_stem_share_one_material(fresh):
    m = build_strawberry(canonical_params("conic"))
    mats = sm.strawberry_materials("b", 0.9, (-0.02, 0.02), seed=3)
    obj = strawberry_object(m, "b", mats)
    assert [s.material.name for s in obj.material_slots] == ["b_skin", "b_achene", "b_leaf"]
    idx = np.empty(len(obj.data.polygons), np.int32)
    obj.data.polygons.foreach_get("material_index", idx)
    assert np.array_equal(idx, m.part)
    assert obj.data.uv_layers.get("UVMap") is not None
    assert np.allclose(object_vertices_mm(obj), m.vertices, atol=1e-3)
    assert group_node(mats[0]).inputs["Ripeness"].default_value == pytest.approx(0.9)
    assert (m.part == PART_SKIN).sum() > 0


def test_subsurface_method_switch(fresh):
    g = sm.build_skin_group()
    sm.set_subsurface_method(g, "RANDOM_WALK")
    assert g.nodes["Skin BSDF"].subsurface_method == "RANDOM_WALK"
    with pytest.raises(ValueError, match="subsurface method"):
        sm.set_subsurface_method(g, "FAST")


def _render_mean(tmp_path, ripeness):
    from mathutils import Matrix

    from generator.blender.render import (
        CyclesSettings,
        configure_cycles,
        read_exr_passes,
        reset_scene,
        set_multilayer_exr,
    )
    from generator.spec.camera_sampling import look_at_blender as look_at_matrix

    scene = reset_scene()
    configure_cycles(scene, 32, 32, 0, CyclesSettings(4, denoise=False))
    m = build_strawberry(canonical_params("globose"))
    zr = tuple(z * 1e-3 for z in m.body_z_range_mm())
    strawberry_object(m, "b", sm.strawberry_materials("b", ripeness, zr))
    w = bpy.data.worlds.new("w")
    use_node_tree(w)
    w.node_tree.nodes["Background"].inputs["Strength"].default_value = 1.0
    w.node_tree.nodes["Background"].inputs["Color"].default_value = (1, 1, 1, 1)
    scene.world = w
    cam = bpy.data.objects.new("c", bpy.data.cameras.new("c"))
    cam.data.clip_start = 0.001
    scene.collection.objects.link(cam)
    zc = 0.5 * (
        zr[0] + zr[1]
    )  # the body's middle (the model frame's origin is the bbox centre, stem included)
    cam.matrix_world = Matrix(look_at_matrix((0, -0.09, zc + 0.005), (0, 0, zc)).tolist())
    scene.camera = cam
    set_multilayer_exr(scene)
    scene.render.filepath = str(tmp_path / f"r{ripeness}.exr")
    bpy.ops.render.render(write_still=True)
    p = read_exr_passes(tmp_path / f"r{ripeness}.exr")
    rgb = np.stack([p[k] for k in sorted(p) if k.startswith("ViewLayer.Combined.") and k[-1] in "RGB"], -1)
    centre = rgb[10:22, 10:22].reshape(-1, 3)  # sorted keys: B, G, R
    return centre[:, ::-1].mean(0)


def test_ripeness_changes_the_colour(fresh, tmp_path):
    unripe = _render_mean(tmp_path, 0.05)
    ripe = _render_mean(tmp_path, 0.98)
    assert unripe[1] > unripe[0]  # green-white: green stronger than red
    assert ripe[0] > 2 * ripe[1]  # red (a white sky adds a white specular sheen)
    assert ripe[0] / ripe[1] > 2.5 * unripe[0] / unripe[1]
