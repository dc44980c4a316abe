"""The BOP tools take a dataset's extras through one extension point (bop/extras.py, entry point group
``bop.dataset_extras``), which this project fills from models/dataset_extras.py: bop/ names none of the
project's files, the tools read them when the project is registered and only BOP's files when none is."""

import json
import re
from importlib.metadata import EntryPoint
from pathlib import Path

import pytest
import tomllib
from bop_fixture import make_dataset
from cli_runner import ROOT, run_main

from bop import extras_registry
from bop.coco import export_coco
from bop.extras import GENERIC, GROUP, from_entry_points, registered
from bop.io import read_scene
from bop.report import manifest_config
from models import dataset_extras

PROJECT_FILES = (dataset_extras.SCENE_EXTRA, dataset_extras.MANIFEST, dataset_extras.VARIANTS_FILE)


def files_named(folder: Path, names=PROJECT_FILES) -> list[str]:
    """'path: name' for each Python file under ``folder`` whose text holds one of ``names``."""
    return [
        f"{p.relative_to(ROOT)}: {n}"
        for p in sorted(folder.rglob("*.py"))
        for n in names
        if re.search(re.escape(n), p.read_text())
    ]


def test_bop_holds_no_file_name_of_this_project():
    assert files_named(ROOT / "bop") == []
    # negative control: the scan finds the names where they are declared
    assert len(files_named(ROOT / "models", PROJECT_FILES)) >= len(PROJECT_FILES)


def test_the_project_registers_its_extras_under_the_entry_point_group():
    eps = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["entry-points"][GROUP]
    assert eps == {"strawberry": "models.dataset_extras:STRAWBERRY"}
    assert EntryPoint("strawberry", eps["strawberry"], GROUP).load() is dataset_extras.STRAWBERRY
    assert registered() is dataset_extras.STRAWBERRY  # installed: what strawberry-bop reads


def test_the_first_entry_point_by_name_wins_and_none_means_bop_files_only():
    a = EntryPoint("b_second", "bop.extras:GENERIC", GROUP)
    b = EntryPoint("a_first", "models.dataset_extras:STRAWBERRY", GROUP)
    assert from_entry_points([a, b]) is dataset_extras.STRAWBERRY
    assert from_entry_points([]) is GENERIC
    assert GENERIC.instance_file is GENERIC.manifest_file is GENERIC.model_names_file is None


def test_an_entry_point_to_something_else_is_refused_by_name():
    bad = EntryPoint("oops", "bop.extras:read_keypoint_spec", GROUP)  # a callable that needs arguments
    with pytest.raises(TypeError):
        from_entry_points([bad])
    bad = EntryPoint("oops", "bop.extras:MAX_KEYPOINTS", GROUP)
    with pytest.raises(
        TypeError, match=r"entry point oops = bop.extras:MAX_KEYPOINTS \(bop.dataset_extras\)"
    ):
        from_entry_points([bad])


@pytest.fixture
def ds_with_extras(tmp_path) -> Path:
    """An independent BOP dataset carrying this project's extras: per-instance ripeness, model names, a
    manifest."""
    ds = make_dataset(tmp_path / "ds")
    sd = ds / "train_pbr" / "000000"
    gt = json.loads((sd / "scene_gt.json").read_text())
    stages = ("unripe", "turning", "ripe")
    extra = {k: [{"ripeness_stage": stages[i % 3]} for i in range(len(v))] for k, v in gt.items()}
    (sd / dataset_extras.SCENE_EXTRA).write_text(json.dumps(extra))
    names = {
        k: {"name": f"berry_{k}", "params": {}}
        for k in json.loads((ds / "models/models_info.json").read_text())
    }
    (ds / "models" / dataset_extras.VARIANTS_FILE).write_text(json.dumps(names))
    (ds / dataset_extras.MANIFEST).write_text(json.dumps({"config": {"seed": 7}}))
    return ds


@pytest.fixture
def no_project(monkeypatch):
    """The tools as an install without this project's entry point sees them."""
    monkeypatch.setattr(extras_registry, "entry_points", lambda group: [])
    registered.cache_clear()
    yield
    registered.cache_clear()


def test_the_registered_project_extras_reach_read_scene_coco_and_report(ds_with_extras, tmp_path):
    sd = ds_with_extras / "train_pbr" / "000000"
    assert read_scene(sd)["extra"]["0"][0] == {"ripeness_stage": "unripe"}
    export_coco(ds_with_extras, tmp_path / "c.json", scene_files=False)
    cats = json.loads((tmp_path / "c.json").read_text())["categories"]
    assert [(c["name"], c["supercategory"]) for c in cats] == [
        (f"berry_{c['id']}", "strawberry") for c in cats
    ]
    export_coco(ds_with_extras, tmp_path / "r.json", scene_files=False, classes="ripeness")
    coco = json.loads((tmp_path / "r.json").read_text())
    assert [c["name"] for c in coco["categories"]] == ["unripe", "turning", "ripe"]
    assert [a["category_id"] for a in coco["annotations"] if a["image_id"] == 0][:2] == [1, 2]
    assert json.loads(manifest_config(ds_with_extras)) == {"seed": 7}


@pytest.mark.usefixtures("no_project")
def test_without_a_registered_project_only_bop_files_are_read(ds_with_extras, tmp_path):
    assert registered() is GENERIC
    sd = ds_with_extras / "train_pbr" / "000000"
    assert read_scene(sd)["extra"] == {}
    export_coco(ds_with_extras, tmp_path / "c.json", scene_files=False)
    cats = json.loads((tmp_path / "c.json").read_text())["categories"]
    assert [(c["name"], c["supercategory"]) for c in cats] == [(str(c["id"]), "object") for c in cats]
    assert manifest_config(ds_with_extras) is None
    r = run_main("bop", ["export-coco", ds_with_extras, "--classes", "ripeness", "--no-scene-files"])
    assert r.returncode == 2 and re.search(r"invalid choice: 'ripeness' \(choose from '?object'?\)", r.stderr)


def test_the_class_schemes_are_the_export_choices_and_default(ds_with_extras, tmp_path):
    r = run_main("bop", ["export", "yolo", ds_with_extras, "--out", tmp_path / "y", "--classes", "ripe"])
    assert r.returncode == 2
    assert re.search(r"invalid choice: 'ripe' \(choose from '?strawberry'?, '?ripeness'?\)", r.stderr)
    assert not (tmp_path / "y").exists()
    r = run_main("bop", ["export", "yolo", ds_with_extras, "--out", tmp_path / "y", "--classes", "ripeness"])
    assert r.returncode == 0, r.stderr
    assert (
        'names:\n  0: "unripe"\n  1: "turning"\n  2: "ripe"\n' in (tmp_path / "y" / "data.yaml").read_text()
    )
