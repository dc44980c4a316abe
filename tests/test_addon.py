"""The Blender add-on: operators in the bpy module, same geometry as the generator, the built zip installs."""

import json
from pathlib import Path

import numpy as np
import pytest
import trimesh

bpy = pytest.importorskip("bpy")


import blender_addon  # noqa: E402
from blender_addon import core, panel, prefs  # noqa: E402
from blender_addon.preview_process import poll_preview_job, preview_job  # noqa: E402
from models.blender import object_vertices_mm  # noqa: E402
from models.strawberry import PART_LEAF, StrawberryParams, build_strawberry, model_origin  # noqa: E402


@pytest.fixture(scope="module", autouse=True)
def addon():
    bpy.ops.wm.read_homefile(use_empty=True)
    blender_addon.register()
    yield
    blender_addon.unregister()


@pytest.fixture
def scene(tmp_path, monkeypatch):
    bpy.ops.wm.read_homefile(use_empty=True)
    monkeypatch.setattr(prefs._Defaults, "output_dir", str(tmp_path / "out"))
    return bpy.context.scene


def add(**kw):
    assert bpy.ops.strawberry.add_strawberry(**kw) == {"FINISHED"}
    return bpy.context.active_object


def test_operators_registered_under_strawberry():
    for op in (
        "add_strawberry",
        "vary_shape",
        "randomize_sepals",
        "apply_material",
        "export_bop_model",
        "generate_preview",
    ):
        assert hasattr(bpy.ops.strawberry, op)
    assert panel.VIEW3D_PT_strawberry.bl_category == "Strawberry"
    assert panel.VIEW3D_PT_strawberry.bl_space_type == "VIEW_3D"


def test_add_strawberry_properties(scene):
    obj = add(variant="necked", size=1.2, achene_count=250, sepal_count=11, stem=False, ripeness=0.4)
    p = core.loads(obj[core.PARAMS_KEY])
    assert (p.shape, p.achene_count, p.sepal_count, p.stem) == ("necked", 250, 11, False)
    m = build_strawberry(p)
    assert len(obj.data.vertices) == len(m.vertices) and len(obj.data.polygons) == len(m.faces)
    dims = np.array(obj.dimensions) * 1000
    assert 25 * 1.2 * 0.8 < dims.max() < 45 * 1.2 * 1.3
    leaf = trimesh.Trimesh(m.vertices, m.faces[m.part == PART_LEAF], process=True)
    assert len(leaf.split(only_watertight=False)) == 11  # no stem: just the sepals
    assert [s.material.name.split("_")[-1] for s in obj.material_slots] == ["skin", "achene", "leaf"]
    g = panel.skin_group_node(obj)
    assert g.inputs["Ripeness"].default_value == pytest.approx(0.4)


def test_same_geometry_as_the_generator(scene, tmp_path):
    """An asset made in the add-on == the same parameters through the headless generator's model path."""
    from generator.spec.config import load_config
    from generator.spec.models import ModelCache
    from models.export import VARIANTS_FILE

    obj = add(variant="SEEDED", seed=77, size=0.9, achene_count=300)
    assert bpy.ops.strawberry.vary_shape(seed=3, strength_mm=2.5, radius_mm=9.0) == {"FINISHED"}
    assert bpy.ops.strawberry.export_bop_model(directory=str(tmp_path / "assets")) == {"FINISHED"}
    cfg = load_config(None, {"strawberries.assets": str(tmp_path / "assets" / "models" / VARIANTS_FILE)})
    headless = ModelCache(cfg).full(1).vertices * 1e-3  # metres, like Blender
    in_blender = object_vertices_mm(obj) * 1e-3
    assert headless.shape == in_blender.shape
    assert np.abs(headless - in_blender).max() < 1e-6


def world_mm(obj):
    """The object's vertices in world coordinates, mm (what the artist sees)."""
    v = object_vertices_mm(obj)
    M = np.array(obj.matrix_world)
    return (v * 1e-3) @ M[:3, :3].T * 1e3 + M[:3, 3] * 1e3


def test_vary_shape_moves_vertices_near_the_centre_only(scene):
    obj = add(variant="globose")
    before = world_mm(obj)
    local0 = object_vertices_mm(obj)
    p0 = core.loads(obj[core.PARAMS_KEY])
    assert bpy.ops.strawberry.vary_shape(seed=5, strength_mm=3.0, radius_mm=6.0) == {"FINISHED"}
    after = world_mm(obj)
    moved = np.linalg.norm(after - before, axis=1)
    assert moved.max() == pytest.approx(3.0, rel=1e-3)
    p = core.loads(obj[core.PARAMS_KEY])
    assert len(p.edits) == 1
    # edits are recorded in the construction frame; in the model frame the centre is c - model_origin
    c = np.array(p.edits[0][:3]) - model_origin(p0)
    far = np.linalg.norm(local0 - c, axis=1) > 6.0
    # the model frame's origin (bbox centre) moved with the shape, the object moved back by as much: far
    # from the edit nothing moves in the world
    assert moved[far].max() < 1e-3
    local1 = object_vertices_mm(obj)
    scene.cursor.location = obj.matrix_world @ __import__("mathutils").Vector(local1[0] * 1e-3)
    assert bpy.ops.strawberry.vary_shape(center="CURSOR", strength_mm=1.0, radius_mm=4.0) == {"FINISHED"}
    p2 = core.loads(obj[core.PARAMS_KEY])
    assert np.allclose(np.array(p2.edits[1][:3]) - model_origin(p), local1[0], atol=1e-3)


def test_randomize_sepals_changes_only_leaves(scene):
    obj = add(variant="conic")
    before = world_mm(obj)
    assert bpy.ops.strawberry.randomize_sepals(seed=9) == {"FINISHED"}
    after = world_mm(obj)
    m = build_strawberry(core.loads(obj[core.PARAMS_KEY]))
    changed = np.linalg.norm(after - before, axis=1) > 1e-4
    leaf_verts = np.zeros(len(m.vertices), bool)
    leaf_verts[np.unique(m.faces[m.part == PART_LEAF])] = True
    assert changed.any() and not changed[~leaf_verts].any()


def test_material_inputs_change_the_material(scene, tmp_path):
    obj = add(variant="wedge")
    assert bpy.ops.strawberry.apply_material(ripeness=0.1, subsurface="RANDOM_WALK") == {"FINISHED"}
    g = panel.skin_group_node(obj)
    assert g.inputs["Ripeness"].default_value == pytest.approx(0.1)
    assert g.node_tree.nodes["Skin BSDF"].subsurface_method == "RANDOM_WALK"
    g.inputs["Ripeness"].default_value = 0.95  # what the panel's slider does
    assert panel.skin_group_node(obj).inputs["Ripeness"].default_value == pytest.approx(0.95)


def test_export_bop_model_is_valid_bop(scene, tmp_path):
    from bop.validate.checks import Report, ValidateOptions
    from bop.validate.models import check_models

    a = add(variant="conic")
    b = add(variant="heart")
    a.select_set(True)
    b.select_set(True)
    assert bpy.ops.strawberry.export_bop_model(directory=str(tmp_path / "bop")) == {"FINISHED"}
    info = json.loads((tmp_path / "bop" / "models" / "models_info.json").read_text())
    assert set(info) == {"1", "2"}
    rep = Report()
    check_models(tmp_path / "bop", rep, ValidateOptions(), log=lambda *_: None)
    assert rep["models.info"].passed and rep["models.files"].passed and rep["models.info"].checked == 4
    m = trimesh.load(tmp_path / "bop" / "models" / "obj_000001.ply", process=False)
    assert np.allclose(np.asarray(m.vertices), object_vertices_mm(a), atol=1e-3)


def test_export_without_selection_reports_error(scene, tmp_path):
    with pytest.raises(RuntimeError, match="select one or more strawberries"):
        bpy.ops.strawberry.export_bop_model(directory=str(tmp_path))


@pytest.mark.slow
def test_generate_preview_background_process(scene, tmp_path):
    add(variant="conic")
    assert bpy.ops.strawberry.generate_preview(views=1, resolution="64x48", samples=1, wait=True) == {
        "FINISHED"
    }
    job = preview_job(bpy.context.window_manager["strawberry_last_preview"])
    assert job["returncode"] == 0, job.get("error")
    img = bpy.data.images[job["image"]]
    assert tuple(img.size) == (64, 48)
    # the non-blocking path: returns at once, a timer polls the process
    assert bpy.ops.strawberry.generate_preview(views=1, resolution="64x48", samples=1) == {"FINISHED"}
    job_id = bpy.context.window_manager["strawberry_last_preview"]
    assert preview_job(job_id)["done"] is False
    while poll_preview_job(job_id) is not None:
        preview_job(job_id)["proc"].wait(timeout=300)
    assert preview_job(job_id)["returncode"] == 0


def test_params_from_properties():
    p = core.params_for("conic", size=2.0)
    q = core.params_for("conic")
    assert p.length_mm == pytest.approx(2 * q.length_mm)
    with pytest.raises(ValueError, match="variant must be one of"):
        core.params_for("banana")
    assert isinstance(core.loads(core.dumps(p)), StrawberryParams)


def test_preview_failure_message_keeps_the_detail_lines():
    from blender_addon.preview_process import preview_failure_message

    log = (
        "render device: CPU\nstrawberry-synth generate: error: cfg.yaml: invalid config\n"
        "  render.samplez: unknown key (allowed: samples, denoise)\n"
    )
    msg = preview_failure_message(log, "/x/generator.log")
    assert msg == (
        "Generate Preview failed: strawberry-synth generate: error: cfg.yaml: invalid config; "
        "render.samplez: unknown key (allowed: samples, denoise) (log: /x/generator.log)"
    )
    tb = "Traceback (most recent call last):\n  File \"x.py\", line 1\nModuleNotFoundError: No module named 'yaml'\n"
    msg = preview_failure_message(tb, "l")
    assert msg.startswith("Generate Preview failed: ModuleNotFoundError: No module named 'yaml' - ")
    assert "build-addon --platform" in msg and msg.endswith("(log: l)")
    assert preview_failure_message("", "l") == "Generate Preview failed: no output (log: l)"


def test_preview_child_finds_the_project_where_this_process_did():
    import models
    from blender_addon.preview_process import preview_site_dirs

    dirs = preview_site_dirs()
    assert dirs[0] == str(Path(models.__file__).resolve().parent.parent)
