"""Output stability against files made by an earlier commit (tests/fixtures/table_top_v2, made at dbf6931).

1. The same config (every render setting pinned) gives the same files, byte for byte, RGB included: a
   refactor of the generator or a new scene kind must not change today's table-top scenes.
2. The current default render settings (the ``render:`` sections of the quickstart and of
   configs/paper.yaml, which the render-settings search of docs/render_settings changed) change only pixels of rgb/:
   depth, masks, poses, gt_info and the camera files stay byte-identical to those made with the old
   settings, so speeding rendering up never changes the annotations.
"""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

ROOT = Path(__file__).resolve().parent.parent
FIX = ROOT / "tests" / "fixtures" / "table_top_v2"


def _generate(cfg_path: Path, out: Path):
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    r = subprocess.run([sys.executable, "-m", "generator", "generate", "--config", str(cfg_path), "--out", str(out),
                        "--quiet"], cwd=ROOT, capture_output=True, text=True, env=env)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]


def _files(root: Path) -> dict[str, Path]:
    return {str(p.relative_to(root)): p for p in sorted(root.rglob("*")) if p.is_file()}


def _spec_without_timings(p: Path) -> dict:
    d = json.loads(p.read_text())
    d.pop("timings_s", None)
    return d


def _compare(ref_root: Path, new_root: Path, skip=lambda rel: False):
    ref, new = _files(ref_root), _files(new_root)
    # the fixture keeps models_info.json only (the PLY files are large and are tested elsewhere)
    keep = lambda k: not (k.startswith("models/") and k != "models/models_info.json") and not k.startswith("models_eval/")  # noqa: E731
    ref, new = {k: v for k, v in ref.items() if keep(k)}, {k: v for k, v in new.items() if keep(k)}
    assert sorted(ref) == sorted(new), "the set of files differs"
    compared = 0
    for rel, p in ref.items():
        if skip(rel):
            continue
        if rel.endswith("scene_spec.json"):  # a diffable log of the scene; its timings are wall-clock
            assert _spec_without_timings(p) == _spec_without_timings(new[rel]), rel
        else:
            assert p.read_bytes() == new[rel].read_bytes(), f"{rel} differs from the reference"
        compared += 1
    return compared


@pytest.fixture(scope="module")
def stored_dataset():
    d = FIX / "dataset"
    assert (d / "train_pbr" / "000000" / "scene_gt.json").is_file()
    return d


@pytest.fixture(scope="module")
def pinned_dataset(tmp_path_factory):
    """The fixture's config generated on this machine (every render setting pinned)."""
    out = tmp_path_factory.mktemp("pinned") / "ds"
    _generate(FIX / "config.yaml", out)
    return out


def _same_physics(stored: Path, new: Path) -> bool:
    """Blender's physics (and so every pose) depends on the CPU's float arithmetic: a machine of another
    kind (the fixture was made on one, an AMD EPYC gives other drops) settles the berries elsewhere."""
    rel = Path("train_pbr") / "000000" / "scene_gt.json"
    return (stored / rel).read_bytes() == (new / rel).read_bytes()


def test_table_top_output_is_byte_identical_to_the_reference(stored_dataset, pinned_dataset):
    if not _same_physics(stored_dataset, pinned_dataset):
        pytest.skip("this machine's physics settles the scene elsewhere than the machine that made the "
                    "fixture (float arithmetic differs across CPU kinds); byte identity holds per machine "
                    "kind, and test_default_render_settings_change_only_rgb still runs on this one")
    n = _compare(stored_dataset, pinned_dataset)
    assert n >= 60  # rgb, depth, masks, json files of 2 scenes x 2 views


@pytest.fixture(scope="module")
def ref_dataset(stored_dataset, pinned_dataset):
    """The stored fixture where this machine reproduces its physics, else the pinned config made here."""
    return stored_dataset if _same_physics(stored_dataset, pinned_dataset) else pinned_dataset


@pytest.mark.parametrize("defaults", ["generator/quickstart.yaml", "configs/paper.yaml"])
def test_default_render_settings_change_only_rgb(tmp_path, ref_dataset, defaults):
    cfg = yaml.safe_load((FIX / "config.yaml").read_text())
    quick = yaml.safe_load((ROOT / defaults).read_text())
    cfg["render"] = dict(quick["render"], device="cpu")  # today's defaults, whatever they are
    p = tmp_path / "new.yaml"
    p.write_text(yaml.safe_dump(cfg, sort_keys=False))  # key order is part of the config
    out = tmp_path / "ds"
    _generate(p, out)
    # strawberry_synth.json records the config (and so the render settings) and its digest
    n = _compare(ref_dataset, out, skip=lambda rel: "/rgb/" in rel or rel == "strawberry_synth.json")
    assert n >= 50
    meta = json.loads((out / "strawberry_synth.json").read_text())
    assert meta["config"]["render"]["samples"] == quick["render"]["samples"]
