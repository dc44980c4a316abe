"""Hostile datasets and configs against the BOP tools and the generator CLI: refused with the file and key,
or their strings escaped in every sink (terminal, CI annotations, job summary, HTML report).

Table-driven and in-process (``generator.cli.main`` with capsys) on copies of the bpy-free dataset of
tests/bop_fixture.py. Each case builds one hostile input and asserts the exit code, that the message names
the file and the key, that no traceback is printed, that nothing is written outside the output folder, and
for the CI sinks that no line of the output is a workflow command the tool did not write, that the job
summary's Markdown table keeps the hostile string inside one cell and that no image or link comes from the
dataset. Two cases run in a subprocess under an address-space limit (bounded memory).
"""

from __future__ import annotations

import json
import os
import re
import shutil
import struct
import subprocess
import sys
import time
import xml.etree.ElementTree as ET
import zlib
from pathlib import Path

import numpy as np
import pytest
from cli_runner import ROOT, call_main, file_hashes, generate

from generator.cli import main

HOSTILE = "evil\n::error file=x.py,line=1::pwned\r\n::add-mask::y\x1b[31m ![img](https://evil.test/x.png) [a](b) | `c` <b>d</b>"
OWN_ANNOTATION = re.compile(r"^::(error|notice) (file=[^:,\n]*,)?title=[^:,\n]*::")


@pytest.fixture(scope="module")
def base(tmp_path_factory) -> Path:
    from bop_fixture import make_dataset

    return make_dataset(tmp_path_factory.mktemp("base") / "ds")


def _copy(base: Path, tmp: Path, name: str = "ds") -> Path:
    d = tmp / name
    shutil.copytree(base, d)
    return d


def _json_edit(rel: str, fn):
    def go(d: Path):
        p = d / rel
        p.write_text(json.dumps(fn(json.loads(p.read_text()))))

    return go


def _raw(rel: str, text: str | bytes):
    def go(d: Path):
        p = d / rel
        p.write_bytes(text.encode() if isinstance(text, str) else text)

    return go


def _assert_clean(out: str):
    assert "Traceback" not in out, out[-3000:]
    for line in out.splitlines():
        assert not line.lstrip().startswith("::") or OWN_ANNOTATION.match(line), (
            f"injected workflow command: {line!r}"
        )
    assert "\x1b" not in out and "\r" not in out, "raw control characters reached the log"


# ------------------------------------------------------------------------------------------------------------
# 3. CI log and summary injection: every string from the dataset is escaped for its sink

MODELS = "models/models_info.json"
SCENE = "train_pbr/000000"


def _hostile_model_key(d: Path):
    _json_edit(MODELS, lambda m: {**m, HOSTILE: m["1"]})(d)


def _hostile_scene_key(d: Path):
    for name in ("scene_gt.json", "scene_gt_info.json", "scene_camera.json"):
        _json_edit(f"{SCENE}/{name}", lambda g: {**g, HOSTILE: g["0"]})(d)


def _hostile_mask_name(d: Path):
    (d / SCENE / "mask" / f"{HOSTILE.replace('/', '_')}.png").write_bytes(b"x")


def _hostile_symmetry(d: Path):
    _json_edit(MODELS, lambda m: {**m, "1": {**m["1"], "symmetries_continuous": [HOSTILE]}})(d)


SINK_CASES = [
    ("models_info_key", _hostile_model_key),
    ("scene_gt_key", _hostile_scene_key),
    ("mask_file_name", _hostile_mask_name),
    ("symmetry_value", _hostile_symmetry),
]


def _unescaped_pipes(row: str) -> int:
    return len(re.findall(r"(?<!\\)(?:\\\\)*\|", row))


@pytest.mark.parametrize("case", SINK_CASES, ids=[c[0] for c in SINK_CASES])
def test_ci_sinks_escaped(case, tmp_path, base, capsys, monkeypatch):
    d = _copy(base, tmp_path)
    case[1](d)
    summary = tmp_path / "summary.md"
    monkeypatch.setenv("GITHUB_STEP_SUMMARY", str(summary))
    monkeypatch.setenv("GITHUB_WORKSPACE", str(tmp_path))
    junit = tmp_path / "out.xml"
    rc, out = call_main(main, ["validate", d, "--ci", "github", "--junit", junit], capsys)
    assert rc == 1, out
    _assert_clean(out)
    assert any(OWN_ANNOTATION.match(ln) for ln in out.splitlines()), "the tool's own annotation is missing"
    assert "evil" in out  # the string is reported, escaped
    md = summary.read_text()
    assert "![" not in md and "](" not in md.replace("\\](", "") and "<b>" not in md, md
    rows = [ln for ln in md.splitlines() if ln.startswith("|")]
    assert rows and all(_unescaped_pipes(r) == 5 for r in rows), md
    assert len(md.splitlines()) == len(rows) + 2, "a line break from the dataset split the table"
    tree = ET.parse(junit)  # well-formed XML with the message inside
    msgs = " ".join(f.get("message", "") + (f.text or "") for f in tree.iter("failure"))
    assert "evil" in msgs


SINK_FUNCTIONS = [
    # id, function name, input, expected output
    ("log_newline", "log_text", "a\n::error::b", "a\\n::error::b"),
    ("log_leading_command", "log_text", "::error file=x::y", "\\x3a:error file=x::y"),
    ("log_leading_space_command", "log_text", "\u00a0 ::add-mask::s", "\u00a0 \\x3a:add-mask::s"),
    ("log_legacy_command", "log_text", "##[error]x", "\\x23#[error]x"),
    ("log_ansi_cr", "log_text", "\x1b[2Jx\ry", "\\x1b[2Jx\\ry"),
    ("log_surrogate", "log_text", "ds\udcff", "ds\\udcff"),
    ("log_line_separator", "log_text", "a\u2028::b", "a\\u2028::b"),
    ("log_plain", "log_text", "validate: PASSED: 1 scenes", "validate: PASSED: 1 scenes"),
    ("gh_data", "gh_data", "50%\r\n::x", "50%25%0D%0A::x"),
    ("gh_prop", "gh_prop", "a:b,c\nd", "a%3Ab%2Cc%0Ad"),
    ("md_pipe_image", "md_cell", "![i](u) | x", "\\!\\[i\\]\\(u\\) \\| x"),
    ("md_html_code", "md_cell", "<b>`c`</b>", "\\<b\\>\\`c\\`\\</b\\>"),
    ("md_backslash_pipe", "md_cell", "\\|", "\\\\\\|"),
    ("md_newline", "md_cell", "a\nb\r\u2028c", "a b  c"),
    ("xml_control", "xml_text", "a\x00b\udcff", "a\ufffdb\ufffd"),
]


@pytest.mark.parametrize("case", SINK_FUNCTIONS, ids=[c[0] for c in SINK_FUNCTIONS])
def test_sink_functions(case):
    import common.sinks

    _, fn, text, want = case
    assert getattr(common.sinks, fn)(text) == want


def test_gitlab_log_escaped(tmp_path, base, capsys):
    d = _copy(base, tmp_path)
    _hostile_model_key(d)
    rc, out = call_main(main, ["validate", d, "--ci", "gitlab"], capsys)
    assert rc == 1 and "Traceback" not in out
    assert "::error file=x.py" not in out.replace("\\n::error", "")
    assert not [ln for ln in out.splitlines() if ln.startswith("::")]


def _stats_variant(d: Path):
    extra = {
        k: [{"variant": HOSTILE, "ripeness": 0.5} for _ in g]
        for k, g in json.loads((d / SCENE / "scene_gt.json").read_text()).items()
    }
    (d / SCENE / "scene_gt_strawberry.json").write_text(json.dumps(extra))


def _dataset_folder_name(tmp: Path, base: Path) -> Path:
    return _copy(base, tmp, "ds\n::error::pwned \x1b[2J")


LOG_CASES = [
    # id, build (tmp, base) -> dataset, argv (DS, OUT), exit code
    (
        "stats_variant_name",
        lambda t, b: (_stats_variant(d := _copy(b, t)), d)[1],
        ["stats", "{DS}", "--out", "{OUT}"],
        0,
    ),
    ("validate_folder_name", _dataset_folder_name, ["validate", "{DS}", "--max-images", "1"], 0),
    (
        "validate_files_folder_name",
        _dataset_folder_name,
        ["validate-files", "{DS}/camera.json", "--sample", "0.5"],
        0,
    ),
    ("report_folder_name", _dataset_folder_name, ["report", "{DS}", "--out", "{OUT}", "--max", "1"], 0),
    ("error_message_folder_name", _dataset_folder_name, ["validate", "{DS}", "--scenes", "7"], 2),
    ("visualize_folder_name", _dataset_folder_name, ["visualize", "{DS}", "--out", "{OUT}", "--max", "1"], 0),
    (
        "visualize_models_info_key",
        lambda t, b: (_json_edit(MODELS, lambda m: {**m, HOSTILE: {"diameter": None}})(d := _copy(b, t)), d)[
            1
        ],
        ["visualize", "{DS}", "--out", "{OUT}"],
        2,
    ),
    (
        "validate_files_hostile_path",
        lambda t, b: _copy(b, t, "x\n::warning::pwned"),
        ["validate-files", "{DS}/train_pbr/000000/scene_gt.json"],
        0,
    ),
]


@pytest.mark.parametrize("case", LOG_CASES, ids=[c[0] for c in LOG_CASES])
def test_log_lines_escaped(case, tmp_path, base, capsys, monkeypatch):
    _, build, argv, want = case
    monkeypatch.setenv("GITHUB_ACTIONS", "true")
    d = build(tmp_path, base)
    out_dir = tmp_path / "out"
    rc, out = call_main(
        main, [a.replace("{DS}", str(d)).replace("{OUT}", str(out_dir)) for a in argv], capsys
    )
    assert rc == want, out
    _assert_clean(out)
    if want or argv[0] in ("stats", "validate-files"):  # these name the dataset or the key: escaped
        assert "pwned" in out or "evil" in out, out


# ------------------------------------------------------------------------------------------------------------
# 4. Bad numbers and duplicated keys: validation fails by file and key (exit 1); the other tools refuse (exit 2)


def _model_field(field, value):
    return _json_edit(MODELS, lambda m: {**m, "1": {**m["1"], field: value}})


def _dup(rel: str, key: str):
    def go(d: Path):
        p = d / rel
        text = p.read_text()
        i = text.index(f'"{key}"')
        j = text.index(",", i) if rel == "camera.json" else None
        if j is None:  # a whole entry: repeat '"KEY": {...}' / '"KEY": [...]' at the end of the object
            obj = json.loads(text)
            body = json.dumps(obj[key])
            p.write_text(text.rstrip()[:-1] + f', "{key}": {body}' + "}")
        else:
            p.write_text(text[:j] + ", " + text[i:j] + text[j:])

    return go


BAD_DATA = [
    # id, edit, file named, key named
    ("diameter_nan", _model_field("diameter", float("nan")), MODELS, "diameter"),
    ("diameter_inf", _model_field("diameter", float("inf")), MODELS, "diameter"),
    ("diameter_negative", _model_field("diameter", -5.0), MODELS, "diameter"),
    ("diameter_zero", _model_field("diameter", 0), MODELS, "diameter"),
    ("diameter_string", _model_field("diameter", "60"), MODELS, "diameter"),
    ("diameter_bool", _model_field("diameter", True), MODELS, "diameter"),
    ("min_x_nan", _model_field("min_x", float("nan")), MODELS, "min_x"),
    ("size_y_negative", _model_field("size_y", -1.0), MODELS, "size_y"),
    (
        "symmetries_not_list",
        _model_field("symmetries_continuous", {"axis": [0, 0, 1]}),
        MODELS,
        "symmetries_continuous",
    ),
    (
        "symmetries_discrete_nan",
        _model_field("symmetries_discrete", [[float("nan")] * 16]),
        MODELS,
        "symmetries_discrete",
    ),
    ("models_info_list", _raw(MODELS, "[1, 2]"), MODELS, "must be an object"),
    ("models_info_entry_number", _json_edit(MODELS, lambda m: {**m, "1": 5}), MODELS, '["1"]'),
    ("models_info_key_superscript", _json_edit(MODELS, lambda m: {**m, "\u00b2": m["1"]}), MODELS, "\\u00b2"),
    ("dup_scene_gt", _dup(f"{SCENE}/scene_gt.json", "0"), f"{SCENE}/scene_gt.json", 'key "0"'),
    ("dup_scene_camera", _dup(f"{SCENE}/scene_camera.json", "1"), f"{SCENE}/scene_camera.json", 'key "1"'),
    ("dup_scene_gt_info", _dup(f"{SCENE}/scene_gt_info.json", "0"), f"{SCENE}/scene_gt_info.json", 'key "0"'),
    ("dup_models_info", _dup(MODELS, "2"), MODELS, 'key "2"'),
    ("dup_camera_fx", _dup("camera.json", "fx"), "camera.json", 'key "fx"'),
    (
        "dup_nested",
        _raw(f"{SCENE}/scene_camera.json", '{"0": {"cam_K": [1], "cam_K": [2]}, "1": {}}'),
        f"{SCENE}/scene_camera.json",
        'key "cam_K"',
    ),
    ("scene_gt_list", _raw(f"{SCENE}/scene_gt.json", "[[]]"), f"{SCENE}/scene_gt.json", "must be an object"),
    (
        "scene_gt_key_superscript",
        _json_edit(f"{SCENE}/scene_gt.json", lambda g: {**g, "\u00b2": g["0"]}),
        f"{SCENE}/scene_gt.json",
        "'\u00b2'",
    ),
    (
        "deep_json",
        _raw(f"{SCENE}/scene_gt.json", "[" * 100_000 + "]" * 100_000),
        f"{SCENE}/scene_gt.json",
        "nested too deeply",
    ),
    (
        "long_integer",
        _raw(f"{SCENE}/scene_camera.json", '{"0": ' + "7" * 5000 + "}"),
        f"{SCENE}/scene_camera.json",
        "digits",
    ),
    (
        "not_utf8",
        _raw(f"{SCENE}/scene_gt_info.json", b'{"0": "\xff\xfe"}'),
        f"{SCENE}/scene_gt_info.json",
        "UTF-8",
    ),
]


@pytest.mark.parametrize("case", BAD_DATA, ids=[c[0] for c in BAD_DATA])
def test_bad_data_fails_validation(case, tmp_path, base, capsys):
    _, edit, rel, key = case
    d = _copy(base, tmp_path)
    edit(d)
    before = file_hashes(d)
    rc, out = call_main(main, ["validate", d], capsys)
    assert rc == 1, out
    _assert_clean(out)
    lines = [ln for ln in out.splitlines() if str(d / rel) in ln and key in ln]
    assert lines, f"no line names {rel} and {key}:\n{out}"
    assert file_hashes(d) == before


OTHER_TOOLS = [
    # id, edit, argv, file named, key named
    (
        "stats_dup_scene_gt",
        _dup(f"{SCENE}/scene_gt.json", "1"),
        ["stats", "{DS}", "--out", "{OUT}"],
        f"{SCENE}/scene_gt.json",
        'key "1"',
    ),
    (
        "coco_dup_models_info",
        _dup(MODELS, "1"),
        ["export-coco", "{DS}", "--no-scene-files", "--out", "{OUT}.json"],
        MODELS,
        'key "1"',
    ),
    (
        "visualize_models_info_list",
        _raw(MODELS, "[]"),
        ["visualize", "{DS}", "--out", "{OUT}"],
        MODELS,
        "must be an object",
    ),
    (
        "visualize_nan_diameter",
        _model_field("diameter", float("nan")),
        ["visualize", "{DS}", "--out", "{OUT}"],
        MODELS,
        "diameter",
    ),
    (
        "coco_superscript_key",
        _json_edit(MODELS, lambda m: {**m, "\u00b2": m["1"]}),
        ["export-coco", "{DS}", "--no-scene-files", "--out", "{OUT}.json"],
        MODELS,
        "obj_id",
    ),
    (
        "stats_superscript_image",
        _json_edit(f"{SCENE}/scene_gt.json", lambda g: {**g, "\u00b2": g["0"]}),
        ["stats", "{DS}", "--out", "{OUT}"],
        f"{SCENE}/scene_gt.json",
        "image ids",
    ),
    (
        "stats_deep_json",
        _raw(f"{SCENE}/scene_gt_info.json", "{" + '"a":{' * 50_000 + "}" * 50_001),
        ["stats", "{DS}", "--out", "{OUT}"],
        f"{SCENE}/scene_gt_info.json",
        "nested too deeply",
    ),
    (
        "stats_variant_object",
        lambda d: (
            _stats_variant(d),
            _json_edit(
                f"{SCENE}/scene_gt_strawberry.json",
                lambda e: {k: [{"variant": {"a": 1}} for _ in v] for k, v in e.items()},
            )(d),
        ),
        ["stats", "{DS}", "--out", "{OUT}"],
        f"{SCENE}/scene_gt_strawberry.json",
        "variant",
    ),
]


@pytest.mark.parametrize("case", OTHER_TOOLS, ids=[c[0] for c in OTHER_TOOLS])
def test_bad_data_refused_by_tools(case, tmp_path, base, capsys):
    _, edit, argv, rel, key = case
    d = _copy(base, tmp_path)
    edit(d)
    before = file_hashes(d)
    out_dir = tmp_path / "out"
    rc, out = call_main(
        main, [a.replace("{DS}", str(d)).replace("{OUT}", str(out_dir)) for a in argv], capsys
    )
    assert rc == 2, out
    _assert_clean(out)
    assert str(d / rel) in out and key in out, out
    assert file_hashes(d) == before
    assert {p.name for p in tmp_path.iterdir()} <= {"ds", "out", "out.json"}


def test_stats_mixed_variant_types(tmp_path, base, capsys):
    d = _copy(base, tmp_path)
    _stats_variant(d)
    _json_edit(
        f"{SCENE}/scene_gt_strawberry.json",
        lambda e: {k: [{"variant": [1, "b"][i % 2]} for i, _ in enumerate(v)] for k, v in e.items()},
    )(d)
    rc, out = call_main(main, ["stats", d, "--out", tmp_path / "out"], capsys)
    assert rc == 0 and "Traceback" not in out, out
    assert "variants: 1 2, b 2" in out


# ------------------------------------------------------------------------------------------------------------
# 5. Resource exhaustion: sizes from headers before decoding, bounded camera sizes, JSON and YAML bounds


def _png_header(w: int, h: int, mode: int = 2) -> bytes:
    """A PNG whose header says w x h (colour type ``mode``) with one tiny, incomplete IDAT."""

    def chunk(t, data):
        return struct.pack(">I", len(data)) + t + data + struct.pack(">I", zlib.crc32(t + data) & 0xFFFFFFFF)

    return (
        b"\x89PNG\r\n\x1a\n"
        + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, mode, 0, 0, 0))
        + chunk(b"IDAT", zlib.compress(b"\0" * 100))
        + chunk(b"IEND", b"")
    )


def _png_bomb(w: int, h: int) -> bytes:
    """A real RGB PNG of w x h black pixels (a few hundred KB that decode to w * h * 3 bytes)."""

    def chunk(t, data):
        return struct.pack(">I", len(data)) + t + data + struct.pack(">I", zlib.crc32(t + data) & 0xFFFFFFFF)

    z = zlib.compressobj(9)
    row = b"\0" * (1 + 3 * w)
    idat = b"".join(z.compress(row) for _ in range(h)) + z.flush()
    return (
        b"\x89PNG\r\n\x1a\n"
        + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0))
        + chunk(b"IDAT", idat)
        + chunk(b"IEND", b"")
    )


def _camera(**kw):
    return _json_edit("camera.json", lambda c: {**c, **kw})


SIZE_CASES = [
    # id, edit, argv, exit code, file named, text
    (
        "rgb_header_12000",
        _raw(f"{SCENE}/rgb/000000.png", _png_header(12000, 12000)),
        ["validate", "{DS}"],
        1,
        f"{SCENE}/rgb/000000.png",
        "12000x12000",
    ),
    (
        "depth_header_other_size",
        _raw(f"{SCENE}/depth/000001.png", _png_header(64, 48, 0)),
        ["validate", "{DS}"],
        1,
        f"{SCENE}/depth/000001.png",
        "camera.json says 128x96",
    ),
    (
        "mask_header_huge",
        _raw(f"{SCENE}/mask/000000_000000.png", _png_header(50000, 50000, 0)),
        ["validate", "{DS}"],
        1,
        f"{SCENE}/mask/000000_000000.png",
        "50000x50000",
    ),
    (
        "camera_100000",
        _camera(width=100000, height=100000),
        ["validate", "{DS}"],
        1,
        "camera.json",
        "--max-pixels",
    ),
    (
        "camera_over_flag",
        _camera(width=640, height=480),
        ["validate", "{DS}", "--max-pixels", "100x100"],
        1,
        "camera.json",
        "640x480",
    ),
    (
        "visualize_rgb_huge",
        _raw(f"{SCENE}/rgb/000000.png", _png_header(30000, 30000)),
        ["visualize", "{DS}", "--out", "{OUT}"],
        2,
        f"{SCENE}/rgb/000000.png",
        "Mpx",
    ),
    (
        "coco_mask_huge",
        _raw(f"{SCENE}/mask_visib/000000_000000.png", _png_header(30000, 30000, 0)),
        ["export-coco", "{DS}", "--no-scene-files", "--out", "{OUT}.json"],
        2,
        f"{SCENE}/mask_visib/000000_000000.png",
        "Mpx",
    ),
    (
        "report_camera_huge",
        _camera(width=90000, height=90000),
        ["report", "{DS}", "--out", "{OUT}", "--max", "1"],
        0,
        "camera.json",
        "Mpx",
    ),
]


@pytest.mark.parametrize("case", SIZE_CASES, ids=[c[0] for c in SIZE_CASES])
def test_sizes_checked_before_decoding(case, tmp_path, base, capsys):
    _, edit, argv, want, rel, text = case
    d = _copy(base, tmp_path)
    edit(d)
    out_dir = tmp_path / "out"
    t0 = time.perf_counter()
    rc, out = call_main(
        main, [a.replace("{DS}", str(d)).replace("{OUT}", str(out_dir)) for a in argv], capsys
    )
    assert rc == want, out
    _assert_clean(out)
    if want or argv[0] != "report":
        assert str(d / rel) in out and text in out, out
    else:  # the report puts the validation into the page; stdout has the summary line
        assert "FAILED (schema.camera" in out
        assert text in (out_dir / "index.html").read_text()
    assert time.perf_counter() - t0 < 60


def test_max_pixels_flag_raises_the_bound(tmp_path, base, capsys):
    """The default bound refuses a 6000x5000 camera; --max-pixels 6000x5000 takes it (the images then fail on
    their size, read from their headers)."""
    d = _copy(base, tmp_path)
    _camera(width=6000, height=5000)(d)
    rc, out = call_main(main, ["validate", d, "--max-images", "1"], capsys)
    assert rc == 1 and "--max-pixels" in out
    rc, out = call_main(main, ["validate", d, "--max-images", "1", "--max-pixels", "6000x5000"], capsys)
    assert (
        rc == 1 and "camera.json says 6000x5000" in out and "schema.camera" not in out.split("FAILED")[-1]
    ), out
    rc, out = call_main(main, ["validate", d, "--max-pixels", "lots"], capsys)
    assert rc == 2 and "--max-pixels" in out


def _limited_as(limit_bytes):
    def pre():
        import resource

        resource.setrlimit(resource.RLIMIT_AS, (limit_bytes, limit_bytes))

    return pre


@pytest.mark.parametrize("cmd", ["validate", "visualize"])
@pytest.mark.slow
def test_png_bomb_bounded_memory(cmd, tmp_path, base):
    """A 12000 x 12000 PNG of 420 KB (432 MB decoded; imageio's decode alone runs out of a 1.5 GB address space)
    under a 1.5 GB address-space limit: refused from its header, quickly, with the file named."""
    d = _copy(base, tmp_path)
    (d / SCENE / "rgb" / "000000.png").write_bytes(_png_bomb(12000, 12000))
    argv = [cmd, str(d)] + (["--out", str(tmp_path / "out")] if cmd == "visualize" else [])
    env = {**os.environ, "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    t0 = time.perf_counter()
    r = subprocess.run(
        [sys.executable, "-m", "generator", *argv],
        cwd=ROOT,
        capture_output=True,
        text=True,
        preexec_fn=_limited_as(1536 << 20),
        env=env,
        timeout=300,
    )
    out = r.stdout + r.stderr
    assert r.returncode == (1 if cmd == "validate" else 2), out[-3000:]
    assert "Traceback" not in out and "MemoryError" not in out, out[-3000:]
    assert str(d / SCENE / "rgb" / "000000.png") in out and "12000x12000" in out, out[-3000:]
    assert (
        "camera.json says 128x96" if cmd == "validate" else "Mpx"
    ) in out and "not enough memory" not in out
    assert time.perf_counter() - t0 < 120


def _bomb_yaml(levels: int = 9) -> str:
    lines = ['a0: &a0 ["lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol"]']
    for i in range(1, levels):
        lines.append(f"a{i}: &a{i} [" + ", ".join([f"*a{i - 1}"] * 10) + "]")
    return "\n".join(lines) + "\n"


YAML_CASES = [
    # id, config text (None: the embedded one), --set values, file/flag named
    ("config_billion_laughs", _bomb_yaml(), [], "{CFG}"),
    (
        "config_bomb_in_section",
        "render:\n  samples: 4\n" + "\n".join("  " + ln for ln in _bomb_yaml().splitlines()),
        [],
        "{CFG}",
    ),
    ("config_recursive_alias", "render: &r\n  samples: 4\n  again: *r\n", [], "{CFG}"),
    ("config_deep_nesting", "a: " + "[" * 3000 + "]" * 3000 + "\n", [], "{CFG}"),
    (
        "set_billion_laughs",
        None,
        ["render.samples=" + "{" + _bomb_yaml().replace("\n", ", ").rstrip(", ") + "}"],
        "--set render.samples",
    ),
    ("set_recursive", None, ["render.samples=&a [*a]"], "--set render.samples"),
]


@pytest.mark.parametrize("case", YAML_CASES, ids=[c[0] for c in YAML_CASES])
def test_yaml_alias_bomb_fails_fast(case, tmp_path, capsys):
    _, text, sets, named = case
    argv = ["generate", "--out", tmp_path / "out", "--dry-run"]
    cfg = tmp_path / "bomb.yaml"
    if text is not None:
        cfg.write_text(text)
        argv += ["--config", cfg]
    for s in sets:
        argv += ["--set", s]
    t0 = time.perf_counter()
    rc, out = call_main(main, argv, capsys)
    assert time.perf_counter() - t0 < 20
    assert rc == 2, out[-2000:]
    _assert_clean(out)
    assert named.replace("{CFG}", str(cfg)) in out, out[-2000:]
    assert out.count("lol") < 30 and len(out) < 5000, "the expanded value was printed"
    assert not (tmp_path / "out").exists()


YAML_WHERE = [
    # id, command, config text, words: where the refused part starts
    (
        "generate_bomb_in_section",
        "generate",
        "render:\n  samples: 4\n" + "\n".join("  " + ln for ln in _bomb_yaml().splitlines()),
        ["render.a4", "starting at line 7"],  # a4 is the first anchor past MAX_NODES (11 * 10**4 values)
    ),
    ("generate_recursive", "generate", "seed: 1\nrender: &r\n  again: *r\n", ["render.again", "line 2"]),
    (
        "generate_duplicate",
        "generate",
        "camera:\n  width: 64\n  width: 96\n",
        ["'camera.width'", "lines 2 and 3"],
    ),
    (
        "train_bomb",
        "train",
        "epochs: 1\nx:\n" + "\n".join("  " + ln for ln in _bomb_yaml().splitlines()),
        ["x.a4", "line 7"],
    ),
    ("train_duplicate", "train", "epochs: 1\nseed: 1\nepochs: 2\n", ["'epochs'", "lines 1 and 3"]),
]


@pytest.mark.parametrize("case", YAML_WHERE, ids=[c[0] for c in YAML_WHERE])
def test_yaml_refusals_name_where_they_start(case, tmp_path, capsys):
    """An alias bomb, a recursive alias or a key given twice is refused naming the key path and its line(s),
    in the generator's config and the trainer's, before --out is made."""
    from cli_runner import run_main

    _, cmd, text, words = case
    cfg = tmp_path / "c.yaml"
    cfg.write_text(text)
    out = tmp_path / "out"
    if cmd == "generate":
        r = run_main("generator", ["generate", "--config", cfg, "--out", out, "--dry-run"])
    else:
        r = run_main("trainer", ["train", "--dataset", tmp_path, "--config", cfg, "--out", out])
    msg = r.stdout + r.stderr
    assert r.returncode == 2, msg[-2000:]
    _assert_clean(msg)
    assert str(cfg) in msg and all(w in msg for w in words), (words, msg[-2000:])
    assert out.exists() is False and len(msg) < 2000


def test_yaml_anchors_load(tmp_path):
    """Ordinary anchors and merge keys load as before."""
    from common.yamlsafe import safe_load

    assert safe_load("base: &b {x: 1}\nother:\n  <<: *b\n  y: 2\n", "t") == {
        "base": {"x": 1},
        "other": {"x": 1, "y": 2},
    }


# ------------------------------------------------------------------------------------------------------------
# 6. Tracebacks instead of messages: odd names, paths and failures of the environment


def _non_utf8_mask(tmp: Path, base: Path) -> Path:
    d = _copy(base, tmp)
    with open(os.fsencode(d / SCENE / "mask") + b"/\xff\xfe.png", "wb") as f:
        f.write(b"x")
    return d


def _non_utf8_root(tmp: Path, base: Path) -> Path:
    src = _copy(base, tmp, "src")
    d = Path(os.fsdecode(os.fsencode(tmp) + b"/ds\xff"))
    shutil.move(src, d)
    return d


def _superscript_scene(tmp: Path, base: Path) -> Path:
    d = _copy(base, tmp)
    shutil.copytree(d / SCENE, d / "train_pbr" / "\u00b2")
    return d


def _long_name(tmp: Path, base: Path) -> Path:
    return tmp / ("x" * 300)


def _loop(tmp: Path, base: Path) -> Path:
    d = _copy(base, tmp)
    (d / "loop").symlink_to(d / "loop")
    return d / "loop"


ODD_CASES = [
    # id, build, argv, exit code, text in the output
    (
        "non_utf8_mask_name",
        _non_utf8_mask,
        ["validate", "{DS}", "--ci", "github", "--junit", "{OUT}.xml"],
        1,
        "\\udcff",
    ),
    (
        "non_utf8_root_validate",
        _non_utf8_root,
        ["validate", "{DS}", "--junit", "{OUT}.xml", "--report", "{OUT}.json"],
        0,
        "PASSED",
    ),
    ("non_utf8_root_stats", _non_utf8_root, ["stats", "{DS}", "--out", "{OUT}"], 0, "ds\\udcff"),
    ("non_utf8_root_report", _non_utf8_root, ["report", "{DS}", "--out", "{OUT}", "--max", "1"], 0, "PASSED"),
    # a folder named like a scene id that is not one is refused by name, never skipped (bop/io.scene_dirs)
    ("superscript_scene_folder", _superscript_scene, ["validate", "{DS}"], 1, "named like a scene"),
    (
        "superscript_scene_folder_stats",
        _superscript_scene,
        ["stats", "{DS}", "--out", "{OUT}"],
        2,
        "named like a scene",
    ),
    ("long_name_validate", _long_name, ["validate", "{DS}"], 2, "x" * 300),
    ("long_name_stats", _long_name, ["stats", "{DS}", "--out", "{OUT}"], 2, "x" * 300),
    (
        "long_name_out",
        lambda t, b: _copy(b, t),
        ["visualize", "{DS}", "--out", "{OUT}/" + "y" * 300],
        2,
        "--out: a name of 300 bytes",  # the flag and the file system's limit (issue 44), not the whole name
    ),
    ("symlink_loop_validate_files", _loop, ["validate-files", "{DS}/camera.json"], 2, "loop"),
    ("symlink_loop_validate", _loop, ["validate", "{DS}"], 2, "loop"),
]


@pytest.mark.parametrize("case", ODD_CASES, ids=[c[0] for c in ODD_CASES])
def test_odd_names_and_paths(case, tmp_path, base, capsys):
    _, build, argv, want, text = case
    d = build(tmp_path, base)
    out_dir = tmp_path / "out"
    rc, out = call_main(
        main, [a.replace("{DS}", str(d)).replace("{OUT}", str(out_dir)) for a in argv], capsys
    )
    assert rc == want, out[-3000:]
    _assert_clean(out)
    assert text in out, out[-3000:]
    for f in tmp_path.glob("out.xml"):
        ET.parse(f)


def test_truncated_render_is_the_disk_full_message(tmp_path):
    """A Cycles render cut short by a full disk or a file-size limit is a message naming the EXR (it was a
    KeyError on the missing pass)."""
    pytest.importorskip("OpenEXR")
    import OpenEXR

    from common.errors import UserError
    from generator.blender.scene_stages import read_render

    exr = tmp_path / "view.exr"
    px = np.zeros((48, 64), np.float32)
    with OpenEXR.File(
        {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage},
        {f"ViewLayer.Combined.{c}": px for c in "RGB"} | {"ViewLayer.Depth.Z": px},
    ) as f:
        f.write(str(exr))
    assert set(read_render(exr)) >= {"ViewLayer.Depth.Z"}
    data = exr.read_bytes()
    for cut in (len(data) // 2, 40, 0):
        exr.write_bytes(data[:cut])
        with pytest.raises(UserError, match=re.escape(str(exr)) + ".*re-run the same command"):
            read_render(exr)
    exr.unlink()
    with pytest.raises(UserError, match="did not write"):
        read_render(exr)
    with OpenEXR.File({"type": OpenEXR.scanlineimage}, {"ViewLayer.Combined.R": px}) as f:
        f.write(str(exr))
    with pytest.raises(UserError, match="missing"):
        read_render(exr)


@pytest.mark.slow
def test_disk_full_inside_the_cycles_write(tmp_path):
    """A real render under a file-size limit (RLIMIT_FSIZE: writes fail with EFBIG, as on a full disk): the second
    scene's EXR is cut short inside Cycles; the message names it (no KeyError), the first scene is kept."""
    pytest.importorskip("bpy")
    out = tmp_path / "out"
    argv = [
        sys.executable,
        "-m",
        "generator",
        "generate",
        "--config",
        str(ROOT / "tests" / "data" / "tiny1.yaml"),
        "--out",
        str(out),
        "--quiet",
    ]
    generate(ROOT / "tests" / "data" / "tiny1.yaml", out)
    before = file_hashes(out / "train_pbr" / "000000")

    def limit():
        import resource

        resource.setrlimit(resource.RLIMIT_FSIZE, (40_000, 40_000))  # the models exist; the EXR is larger

    r = subprocess.run(
        argv + ["--scenes", "2"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        preexec_fn=limit,
        stdin=subprocess.DEVNULL,
    )
    err = r.stderr
    assert r.returncode == 2, err[-3000:]
    assert "Traceback" not in err and "KeyError" not in err, err[-3000:]
    assert ".exr" in err and str(out) in err and "re-run the same command" in err, err[-3000:]
    assert file_hashes(out / "train_pbr" / "000000") == before
    assert not (out / "train_pbr" / "000001").exists()


# ------------------------------------------------------------------------------------------------------------
# The command lines: no abbreviations, an unknown flag gets its subcommand's usage

CLI_CASES = [
    # id, module, argv, text in stderr
    (
        "generate_view_abbrev",
        "generator",
        ["generate", "--out", "{OUT}", "--view", "3", "--dry-run"],
        "usage: strawberry-synth generate",
    ),
    (
        "validate_unknown_flag",
        "generator",
        ["validate", "{OUT}", "--bogus"],
        "usage: strawberry-synth validate",
    ),
    (
        "validate_abbrev",
        "generator",
        ["validate", "{OUT}", "--max-im", "1"],
        "usage: strawberry-synth validate",
    ),
    (
        "stats_unknown_flag",
        "generator",
        ["stats", "{OUT}", "--out", "{OUT}", "--x"],
        "usage: strawberry-synth stats",
    ),
    (
        "train_abbrev",
        "trainer",
        ["train", "--dataset", "{OUT}", "--out", "{OUT}", "--epo", "1"],
        "usage: strawberry-pose train",
    ),
    (
        "evaluate_unknown_flag",
        "trainer",
        ["evaluate", "--dataset", "{OUT}", "--bogus"],
        "usage: strawberry-pose evaluate",
    ),
]


@pytest.mark.parametrize("case", CLI_CASES, ids=[c[0] for c in CLI_CASES])
def test_cli_flags_exact(case, tmp_path, capsys):
    _, mod, argv, text = case
    argv = [a.replace("{OUT}", str(tmp_path / "out")) for a in argv]
    if mod == "generator":
        fn = main
    else:
        fn = pytest.importorskip("trainer.cli").main
    with pytest.raises(SystemExit) as e:
        fn(argv)
    err = capsys.readouterr().err
    assert e.value.code == 2
    assert text in err and "unrecognized arguments" in err, err
    assert not (tmp_path / "out").exists()


def test_raster_no_all_nan_warning():
    """A model partly behind the camera (field scenes: leaves around the lens) rasterises without warnings."""
    import warnings

    import trimesh

    from bop.raster import render_depth

    m = trimesh.creation.icosphere(subdivisions=2, radius=50.0)
    K = np.array([[100.0, 0, 32], [0, 100.0, 24], [0, 0, 1]])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        d = render_depth(m.vertices, m.faces, np.eye(3), np.array([0.0, 0.0, 20.0]), K, 64, 48)
    assert d.shape == (48, 64) and np.isfinite(d).all()


# ------------------------------------------------------------------------------------------------------------
# 7. Hostile cameras and image modes, for every reader of a foreign dataset (bop/camera.py, bop/rgb.py)


def _cam_K(im: str, K):
    return _json_edit(f"{SCENE}/scene_camera.json", lambda c: {**c, im: {**c[im], "cam_K": K}})


ALPHA = 200


def _grey_alpha_rgb(d: Path):
    """rgb/000000.png as a two-channel PNG: grey (a gradient, 0-150) and a constant alpha of ALPHA."""
    import imageio.v3 as iio

    p = d / SCENE / "rgb" / "000000.png"
    h, w = iio.imread(p).shape[:2]
    yy, xx = np.mgrid[:h, :w]
    grey = ((xx + 2 * yy) % 151).astype(np.uint8)
    iio.imwrite(p, np.stack([grey, np.full((h, w), ALPHA, np.uint8)], -1))


def _pose_on_camera_plane(d: Path):
    """The first berry of image 0 at z = 1e-6 mm, 1 mm beside the axis: its axes project 1e8 px away."""

    def edit(g):
        g["0"][0] = {**g["0"][0], "cam_R_m2c": [1, 0, 0, 0, 1, 0, 0, 0, 1], "cam_t_m2c": [1.0, 0.0, 1e-6]}
        return g

    _json_edit(f"{SCENE}/scene_gt.json", edit)(d)


K_OK = [200.0, 0, 64.0, 0, 200.0, 48.0, 0, 0, 1]
CAMERA_CASES = [
    # id, edit, command (before the dataset), exit code, words of the message (file and key first)
    (
        "visualize_focal_1e300",
        _cam_K("0", [1e300, 0, 64, 0, 1e300, 48, 0, 0, 1]),
        ["visualize"],
        2,
        ["1e+300"],
    ),
    (
        "visualize_singular",
        _cam_K("0", [200, 0, 64, 0, 200, 48, 0, 0, 0]),
        ["visualize"],
        2,
        ["last row 0 0 1"],
    ),
    ("visualize_zero_focal", _cam_K("1", [0, 0, 64, 0, 0, 48, 0, 0, 1]), ["visualize"], 2, ["fx 0, fy 0"]),
    (
        "visualize_principal_point_off_image",
        _cam_K("0", [200, 0, 5000, 0, 200, 48, 0, 0, 1]),
        ["visualize"],
        2,
        ["(5000, 48)", "inside the 128x96 image"],
    ),
    ("visualize_cam_K_strings", _cam_K("0", ["200"] * 9), ["visualize"], 2, ["must be 9 numbers"]),
    ("stats_singular", _cam_K("0", [200, 0, 64, 0, 200, 48, 0, 0, 0]), ["stats"], 2, ["last row 0 0 1"]),
    ("coco_focal_1e300", _cam_K("0", [1e300, 0, 64, 0, 1, 48, 0, 0, 1]), ["export-coco"], 2, ["1e+300"]),
    ("validate_focal_1e300", _cam_K("0", [1e300, 0, 64, 0, 1e300, 48, 0, 0, 1]), ["validate"], 1, ["1e+300"]),
    (
        "validate_principal_point_off_image",
        _cam_K("1", [200, 0, 64, 0, 200, -3, 0, 0, 1]),
        ["validate"],
        1,
        ["(64, -3)", "inside the 128x96 image"],
    ),
]


@pytest.mark.parametrize("case", CAMERA_CASES, ids=[c[0] for c in CAMERA_CASES])
def test_hostile_camera_refused_by_every_reader(case, tmp_path, base, capsys):
    """A cam_K that is no pinhole camera is named by file and key; --out keeps exactly what it held."""
    _, edit, cmd, want, words = case
    d = _copy(base, tmp_path)
    edit(d)
    out = tmp_path / "out"
    out.mkdir()
    (out / "keep.txt").write_text("the user's\n")
    before = file_hashes(tmp_path)
    extra = {"visualize": ["--out", out], "stats": ["--out", out], "export-coco": ["--out", out / "c.json"]}
    rc, msg = call_main(main, [*cmd, d, *extra.get(cmd[0], [])], capsys)
    assert rc == want, msg[-3000:]
    _assert_clean(msg)
    assert str(d / SCENE / "scene_camera.json") in msg and "cam_K" in msg, msg[-3000:]
    for w in words:
        assert w in msg, (w, msg[-3000:])
    assert file_hashes(tmp_path) == before and sorted(p.name for p in out.iterdir()) == ["keep.txt"]


def test_the_same_dataset_with_a_valid_camera_is_drawn(tmp_path, base, capsys):
    """Negative control of the camera cases: an ordinary cam_K (written the same way) is drawn, exit 0."""
    d = _copy(base, tmp_path)
    _cam_K("0", K_OK)(d)
    rc, msg = call_main(main, ["visualize", d, "--out", tmp_path / "out"], capsys)
    assert rc == 0, msg
    assert (tmp_path / "out" / "000000_000000.png").is_file()


def test_visualize_draws_a_grey_alpha_image_as_grey(tmp_path, base, capsys):
    """A two-channel PNG (grey + alpha) is converted as predict converts it: the overlay's background pixels are
    the grey value in all three channels (where no mask, box or axis is drawn)."""
    import imageio.v3 as iio

    d = _copy(base, tmp_path)
    _grey_alpha_rgb(d)
    grey = iio.imread(d / SCENE / "rgb" / "000000.png")[..., 0]
    rc, msg = call_main(main, ["visualize", d, "--out", tmp_path / "out"], capsys)
    assert rc == 0, msg
    _assert_clean(msg)
    ov = iio.imread(tmp_path / "out" / "000000_000000.png")
    corner = (slice(0, 10), slice(0, 10))  # the fixture's objects are near the centre
    assert ov.shape == (*grey.shape, 3)
    for c in range(3):
        assert np.array_equal(ov[corner][..., c], grey[corner]), c
    # and the oracle can fail: alpha taken for a colour channel would differ from the grey everywhere
    assert not np.any(grey[corner] == ALPHA) and len(np.unique(grey[corner])) > 10


def test_visualize_leaves_out_what_projects_off_any_drawing(tmp_path, base, capsys):
    """A pose on the camera plane projects 1e8 px away: the valid part is drawn, the rest left out with a
    warning naming the file and image (Pillow ended in a SystemError traceback)."""
    d = _copy(base, tmp_path)
    _pose_on_camera_plane(d)
    rc, msg = call_main(main, ["visualize", d, "--out", tmp_path / "out"], capsys)
    assert rc == 0, msg
    _assert_clean(msg)
    assert f"{d / SCENE / 'scene_gt.json'} [0]" in msg and "were left out" in msg, msg
    assert (tmp_path / "out" / "contact_sheet.png").is_file()
