"""``strawberry-bop stats`` counts the pixels of each part class and ``visualize`` draws the part labels (a colour
overlay with the legend), both only where the dataset has part_label/; a malformed part_label.json or map is
refused with one line naming the file and field, exit 2, nothing written."""

import json
import shutil

import imageio.v3 as iio
import numpy as np
import pytest
from cli_runner import run_main

pytestmark = pytest.mark.slow  # renders (the session's labels datasets)


def _maps(ds):
    return sorted((ds / "train_pbr").glob("*/part_label/*.png"))


def _copy(ds, tmp_path):
    """A copy of the dataset to spoil (the session's dataset is shared)."""
    out = tmp_path / "ds"
    shutil.copytree(ds, out)
    return out


def test_stats_counts_the_pixels_of_each_part_class(labels_field_ds, tmp_path):
    """stats.json's part_pixels equals a count of the maps made here; moving one pixel from a class to another in
    a map moves one count (the negative control: the figures come from the maps)."""
    r = run_main("bop", ["stats", labels_field_ds, "--out", tmp_path / "st"])
    assert r.returncode == 0, r.stdout + r.stderr
    got = json.loads((tmp_path / "st" / "stats.json").read_text())["part_pixels"]
    legend = json.loads((labels_field_ds / "part_label.json").read_text())
    want = sum(np.bincount(iio.imread(p).ravel(), minlength=256) for p in _maps(labels_field_ds))
    assert got == {legend[str(i)]: int(want[i]) for i in range(len(legend))}
    assert "part pixels: background" in r.stdout and got["pedicel"] > 0 and got["leaf"] > 0

    ds = _copy(labels_field_ds, tmp_path)
    p = _maps(ds)[0]
    m = iio.imread(p)
    y, x = np.argwhere(m == 1)[0]  # a fruit-body pixel, relabelled leaf
    m[y, x] = 4
    iio.imwrite(p, m)
    r = run_main("bop", ["stats", ds, "--out", tmp_path / "st2"])
    assert r.returncode == 0, r.stdout + r.stderr
    got2 = json.loads((tmp_path / "st2" / "stats.json").read_text())["part_pixels"]
    assert got2["fruit_body"] == got["fruit_body"] - 1 and got2["leaf"] == got["leaf"] + 1


def test_visualize_tints_each_part_class_with_its_legend_colour(labels_field_ds, tmp_path):
    """The parts overlay is the image with every labelled pixel blended 55 % with the colour of its swatch in the
    legend panel beside it, and background pixels left as they were."""
    r = run_main("bop", ["visualize", labels_field_ds, "--out", tmp_path / "v", "--max", "1"])
    assert r.returncode == 0, r.stdout + r.stderr
    ov = iio.imread(tmp_path / "v" / "000000_000000_parts.png")[..., :3].astype(np.float64)
    sd = labels_field_ds / "train_pbr" / "000000"
    rgb = iio.imread(sd / "rgb" / "000000.png")[..., :3].astype(np.float64)
    cls = iio.imread(sd / "part_label" / "000000.png")
    H, W = cls.shape
    assert ov.shape[1] > W
    present = [i for i in range(256) if (cls == i).any() and i > 0]  # the panel lists them in id order
    assert len(present) >= 4
    for row, i in enumerate(present):
        swatch = ov[4 + row * 12 + 5, W + 8]
        want = np.round(rgb[cls == i] * 0.45 + swatch * 0.55)
        assert np.abs(ov[:H, :W][cls == i] - want).max() <= 1, i
    assert np.array_equal(ov[:H, :W][cls == 0], rgb[cls == 0])


def test_without_part_label_folders_there_is_no_part_overlay_nor_count(labels_field_ds, tmp_path):
    """A dataset without part_label/ (and without its legend) gets neither, and no complaint."""
    ds = _copy(labels_field_ds, tmp_path)
    for d in (ds / "train_pbr").glob("*/part_label"):
        shutil.rmtree(d)
    (ds / "part_label.json").unlink()
    r = run_main("bop", ["visualize", ds, "--out", tmp_path / "v", "--max", "1"])
    assert r.returncode == 0, r.stdout + r.stderr
    assert not list((tmp_path / "v").glob("*_parts.png"))
    r = run_main("bop", ["stats", ds, "--out", tmp_path / "st"])
    assert r.returncode == 0 and "part_pixels" not in json.loads((tmp_path / "st" / "stats.json").read_text())


BAD_LEGENDS = [
    ("[1, 2]", "must be an object of class ids"),
    ('{"0": "background", "256": "x"}', "key '256' must be a class id 0-255"),
    ('{"0": "background", "01": "x"}', "key '01' must be a class id 0-255"),
    ('{"0": "background", "1": "fruit\\nbody"}', "[1]: the class name must be printable"),
    ('{"0": "background", "1": ""}', "[1]: the class name must be printable"),
    ('{"0": "background", "1": 7}', "[1]: the class name must be printable"),
    (None, "file is missing"),
    ('{"0": "background", "1": "fruit_body"}', "are not in part_label.json"),  # the maps hold ids 2..8
]


@pytest.mark.parametrize(("legend", "words"), BAD_LEGENDS)
@pytest.mark.parametrize("command", ["stats", "visualize"])
def test_a_bad_part_legend_is_refused_naming_the_file(labels_field_ds, tmp_path, legend, words, command):
    ds = _copy(labels_field_ds, tmp_path)
    p = ds / "part_label.json"
    if legend is None:
        p.unlink()
    else:
        p.write_text(legend)
    out = tmp_path / "out"
    r = run_main("bop", [command, ds, "--out", out])
    assert r.returncode == 2, r.stdout + r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in r.stderr, r.stderr
    assert "part_label" in lines[0] and words in lines[0], lines[0]
    assert not out.exists() or not any(out.iterdir())


def test_a_part_map_of_another_size_is_refused(labels_field_ds, tmp_path):
    ds = _copy(labels_field_ds, tmp_path)
    p = _maps(ds)[0]
    iio.imwrite(p, np.zeros((7, 9), np.uint8))
    r = run_main("bop", ["stats", ds, "--out", tmp_path / "st"])
    assert r.returncode == 2 and str(p) in r.stderr and "size 9x7" in r.stderr, r.stderr


def test_merge_keeps_the_part_legend_and_maps(labels_table_ds, tmp_path):
    """strawberry-synth merge of a dataset with output.parts carries part_label/ and writes part_label.json, so
    stats reads the merged dataset's part pixels as the input's."""
    out = tmp_path / "merged"
    r = run_main("generator", ["merge", out, labels_table_ds, "--no-validate"])
    assert r.returncode == 0, r.stdout + r.stderr
    assert (out / "part_label.json").read_bytes() == (labels_table_ds / "part_label.json").read_bytes()
    assert [p.relative_to(out) for p in _maps(out)] == [
        p.relative_to(labels_table_ds) for p in _maps(labels_table_ds)
    ]
    for ds, st in ((labels_table_ds, "a"), (out, "b")):
        assert run_main("bop", ["stats", ds, "--out", tmp_path / st]).returncode == 0
    a, b = (json.loads((tmp_path / s / "stats.json").read_text())["part_pixels"] for s in "ab")
    assert a == b and a["fruit_body"] > 0
