"""`report`: one self-contained HTML page about a BOP dataset, for a CI artifact or a reviewer.

``DIR/index.html`` embeds everything (images as ``data:`` URIs, inline CSS, no script, no network): the
validation summary (one row per check), plots handed in by the caller (the stats histograms), a contact
sheet and the overlays of the first images (mask contours, 3D boxes, axes, ids), a table per scene and the
generator config when the dataset carries one (the registered project's manifest, :mod:`bop.extras`; any
JSON/YAML text can be given).
"""

from __future__ import annotations

import base64
import html
import io as _io
import json
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from . import io as bop_io
from .paths import check_dataset

CSS = """
body{font:14px/1.45 system-ui,-apple-system,'Segoe UI',Roboto,sans-serif;margin:0;color:#1d1f21;background:#fafafa}
header{background:#7b1d1d;color:#fff;padding:14px 24px}header h1{margin:0;font-size:20px}
header p{margin:4px 0 0;opacity:.9}main{padding:8px 24px 40px;max-width:1400px}
h2{font-size:17px;margin:26px 0 8px;border-bottom:1px solid #ddd;padding-bottom:4px}
table{border-collapse:collapse;background:#fff;font-size:13px}th,td{border:1px solid #ddd;padding:4px 8px;
text-align:left;vertical-align:top}th{background:#f0f0f0}td.num{text-align:right;font-variant-numeric:tabular-nums}
.pass{color:#116329;font-weight:600}.fail{color:#b3261e;font-weight:700}.skip{color:#777}
.verdict{display:inline-block;padding:3px 10px;border-radius:4px;font-weight:700;margin-left:6px}
.verdict.pass{background:#dff3e4}.verdict.fail{background:#fde2e1}
img{max-width:100%;height:auto;border:1px solid #ccc;background:#fff}
.grid{display:flex;flex-wrap:wrap;gap:8px}.grid figure{margin:0;width:640px}
figcaption{font-size:12px;color:#555}pre{background:#fff;border:1px solid #ddd;padding:8px;overflow:auto;
max-height:480px;font-size:12px}code{font-size:12px}details summary{cursor:pointer}
"""


def data_uri(img, fmt: str = "PNG", quality: int = 85) -> str:
    """A PIL image, an array or an image file as a ``data:`` URI."""
    from PIL import Image

    if isinstance(img, (str, Path)):
        p = Path(img)
        mime = "image/png" if p.suffix.lower() == ".png" else "image/jpeg"
        return f"data:{mime};base64," + base64.b64encode(p.read_bytes()).decode("ascii")
    if isinstance(img, np.ndarray):
        img = Image.fromarray(img)
    buf = _io.BytesIO()
    if fmt.upper() == "JPEG":
        img.convert("RGB").save(buf, "JPEG", quality=quality)
        mime = "image/jpeg"
    else:
        img.save(buf, "PNG")
        mime = "image/png"
    return f"data:{mime};base64," + base64.b64encode(buf.getvalue()).decode("ascii")


def _e(s) -> str:
    return html.escape(str(s), quote=True)


def scene_table(root: Path, split: str, validation=None) -> list[dict]:
    """One row per scene: images, instances, objects, visib_fract, and its validation outcome."""
    rows = []
    for sd in bop_io.scene_dirs(root, split):
        row: dict[str, Any] = {
            "scene": sd.name,
            "images": 0,
            "instances": 0,
            "objects": "",
            "visib_mean": None,
            "visib_min": None,
            "failed": [],
            "first": "",
        }
        try:
            sc = bop_io.read_scene(sd)
            gt, info = sc["gt"] or {}, sc["info"] or {}
            row["images"] = len(gt)
            row["instances"] = sum(len(v) for v in gt.values() if isinstance(v, list))
            objs = sorted(
                {
                    g["obj_id"]
                    for v in gt.values()
                    if isinstance(v, list)
                    for g in v
                    if isinstance(g, dict) and isinstance(g.get("obj_id"), int)
                }
            )
            row["objects"] = ", ".join(str(o) for o in objs)
            vf = [
                float(e["visib_fract"])
                for v in info.values()
                if isinstance(v, list)
                for e in v
                if isinstance(e, dict) and isinstance(e.get("visib_fract"), (int, float))
            ]
            if vf:
                row["visib_mean"], row["visib_min"] = float(np.mean(vf)), float(np.min(vf))
        except (bop_io.BopFormatError, OSError, TypeError, AttributeError) as e:
            row["first"] = f"unreadable: {e}"
        if validation is not None and sd.name in validation.parts:
            part = validation.parts[sd.name]
            row["failed"] = part.failed_checks()
            if row["failed"]:
                row["first"] = part[row["failed"][0]].examples[0]
        rows.append(row)
    return rows


def _checks_html(validation) -> str:
    from .validate.checks import CHECKS

    rep = validation.report
    out = [
        '<table id="checks"><thead><tr><th>check</th><th>what it checks</th><th>result</th>'
        "<th>ok / checked</th><th>min / median / max</th><th>first failure</th></tr></thead><tbody>"
    ]
    for name in CHECKS:
        r = rep[name]
        if r.checked == 0:
            status, cls = "not checked", "skip"
        else:
            status, cls = ("pass", "pass") if r.passed else ("FAIL", "fail")
        stats = ""
        if r.values:
            v = np.asarray(r.values)
            stats = f"{v.min():.3f} / {np.median(v):.3f} / {v.max():.3f}"
        first = r.examples[0] if r.examples else ""
        out.append(
            f'<tr data-check="{_e(name)}"><td><code>{_e(name)}</code></td><td>{_e(CHECKS[name])}</td>'
            f'<td class="{cls}">{status}</td><td class="num">{r.checked - r.failed} / {r.checked}</td>'
            f'<td class="num">{stats}</td><td>{_e(first)}</td></tr>'
        )
    out.append("</tbody></table>")
    out.extend(f'<p class="warn">warning: {_e(w)}</p>' for w in getattr(validation, "warnings", []))
    fails = [(n, rep[n]) for n in CHECKS if rep[n].failed]
    if fails:
        out.append("<details><summary>all recorded failures (the first 10 per check)</summary><ul>")
        for n, r in fails:
            out.append(
                f"<li><code>{_e(n)}</code> ({r.failed} of {r.checked})<ul>"
                + "".join(f"<li>{_e(x)}</li>" for x in r.examples)
                + "</ul></li>"
            )
        out.append("</ul></details>")
    return "\n".join(out)


def _scenes_html(rows: list[dict], validated: bool) -> str:
    out = [
        '<table id="scenes"><thead><tr><th>scene</th><th>images</th><th>instances</th><th>obj_ids</th>'
        "<th>visib_fract mean / min</th>"
        + ("<th>validation</th><th>first failure</th>" if validated else "")
        + "</tr></thead><tbody>"
    ]
    for r in rows:
        vf = "" if r["visib_mean"] is None else f"{r['visib_mean']:.3f} / {r['visib_min']:.3f}"
        cells = (
            f'<td><code>{_e(r["scene"])}</code></td><td class="num">{r["images"]}</td>'
            f'<td class="num">{r["instances"]}</td><td>{_e(r["objects"])}</td><td class="num">{vf}</td>'
        )
        if validated:
            ok = not r["failed"]
            cells += (
                f'<td class="{"pass" if ok else "fail"}">{"pass" if ok else "FAIL: " + _e(", ".join(r["failed"]))}'
                f"</td><td>{_e(r['first'])}</td>"
            )
        out.append(f"<tr>{cells}</tr>")
    out.append("</tbody></table>")
    return "\n".join(out)


@dataclass(frozen=True)
class ReportContent:
    """What the page shows beside the dataset's own tables: ``validation`` (a
    :class:`bop.validate.checks.Validation` or None), ``plots`` and ``texts`` as (caption, PNG path / text),
    the overlays of at most ``max_overlays`` images, ``config_text`` (the generator config) and a ``title``
    (default: the dataset's name)."""

    validation: Any = None
    plots: tuple[tuple[str, Path], ...] = ()
    max_overlays: int = 12
    config_text: str | None = None
    title: str | None = None
    texts: tuple[tuple[str, str], ...] = ()


def manifest_config(root: Path) -> str | None:
    """The ``config`` of the registered project's manifest at the dataset ``root`` (:mod:`bop.extras`) as
    indented JSON, a line saying why it is unreadable, or None when the dataset has no manifest."""
    from .extras import registered

    name = registered().manifest_file
    man = Path(root) / name if name else None
    if man is None or not man.is_file():
        return None
    try:
        return json.dumps(bop_io.read_json(man).get("config"), indent=2)
    except (bop_io.BopFormatError, AttributeError) as e:
        return f"{man}: unreadable ({e})"


def _header_html(root: Path, split: str, title: str, rows: list[dict]) -> str:
    n_img = sum(r["images"] for r in rows)
    n_inst = sum(r["instances"] for r in rows)
    return (
        f"<header><h1>{_e(title)}</h1><p>{_e(root)} &middot; split <code>{_e(split)}</code> &middot; "
        f"{len(rows)} scenes, {n_img} images, {n_inst} instances &middot; made "
        f"{_e(time.strftime('%Y-%m-%d %H:%M:%S %Z'))}</p></header><main>"
    )


def _validation_html(validation) -> list[str]:
    cls = "pass" if validation.passed else "fail"
    return [
        f'<h2>Validation<span id="verdict" class="verdict {cls}">'
        f"{'PASSED' if validation.passed else 'FAILED'}</span></h2>",
        f"<p>{_e(validation.summary_line())}</p>",
        _checks_html(validation),
    ]


def _overlays_html(root: Path, out: Path, split: str, max_overlays: int) -> list[str]:
    """The contact sheet and each overlay (drawn in a temporary folder under ``out``), or why not."""
    from PIL import Image

    from .visualize import visualize_dataset

    parts: list[str] = []
    with tempfile.TemporaryDirectory(prefix=".report.", dir=out) as tmp:
        try:
            n = visualize_dataset(root, Path(tmp), split=split, max_images=max_overlays)
        except (bop_io.BopFormatError, OSError, KeyError, ValueError, TypeError) as e:
            n = 0
            parts.append(f"<h2>Overlays</h2><p class='fail'>could not draw overlays: {_e(e)}</p>")
        if not n:
            return parts
        sheet = Path(tmp) / "contact_sheet.png"
        parts.append(
            "<h2>Overlays</h2><p>Masks (<code>mask_visib/</code>) with their contours, the 3D "
            "bounding boxes from <code>models_info.json</code> and the model axes (x red, y green, "
            "z blue) projected with <code>cam_K</code> at each pose; labels are "
            "<code>gt_idx:obj_id visib_fract</code>.</p>"
        )
        parts.append(
            f'<img id="contact-sheet" alt="contact sheet" src="{data_uri(Image.open(sheet), "JPEG")}">'
        )
        parts.append('<details><summary>each image full size</summary><div class="grid">')
        for p in sorted(Path(tmp).glob("*.png")):
            if p.name == "contact_sheet.png":
                continue
            im = Image.open(p)
            im.thumbnail((640, 640))
            parts.append(
                f'<figure><img class="overlay" alt="{_e(p.stem)}" src="{data_uri(im, "JPEG")}">'
                f"<figcaption>scene/image {_e(p.stem)}</figcaption></figure>"
            )
        parts.append("</div></details>")
    return parts


def _tail_html(root: Path, content: ReportContent) -> list[str]:
    """camera.json, the generator config and the validation report as JSON."""
    parts = []
    cam = root / "camera.json"
    if cam.is_file():
        parts.append(f"<h2>camera.json</h2><pre>{_e(cam.read_text(errors='replace'))}</pre>")
    if content.config_text:
        parts.append(f'<h2>Generator config</h2><pre id="config">{_e(content.config_text)}</pre>')
    if content.validation is not None:
        parts.append(
            "<details><summary>validation report (JSON)</summary><pre>"
            f"{_e(json.dumps(content.validation.to_dict(), indent=1))}</pre></details>"
        )
    return parts


def build_report(
    root: Path, out: Path, split: str = "train_pbr", content: ReportContent = ReportContent()
) -> Path:
    """Write ``out/index.html`` about ``root``'s ``split`` with ``content``; returns its path. Raises a
    BopFormatError when ``root`` is not a folder, UnsafePathError when a path leaves the dataset."""
    root, out = Path(root), Path(out)
    if not root.is_dir():
        raise bop_io.BopFormatError(f"{root}: dataset folder does not exist")
    check_dataset(root, split)  # nothing outside the dataset is read, so none of it is embedded
    out.mkdir(parents=True, exist_ok=True)
    title = content.title or f"BOP dataset report: {root.name}"
    validation = content.validation
    rows = scene_table(root, split, validation)
    parts = [_header_html(root, split, title, rows)]
    if validation is not None:
        parts += _validation_html(validation)
    for caption, p in content.plots:
        parts.append(
            f'<h2>{_e(caption)}</h2><img class="plot" alt="{_e(caption)}" src="{data_uri(Path(p))}">'
        )
    for caption, text in content.texts:
        parts.append(f"<h2>{_e(caption)}</h2><pre>{_e(text)}</pre>")
    parts += _overlays_html(root, out, split, content.max_overlays)
    parts.append("<h2>Scenes</h2>")
    parts.append(_scenes_html(rows, validation is not None))
    parts += _tail_html(root, content)
    parts.append("</main>")
    doc = (
        "<!DOCTYPE html>\n<html lang='en'><head><meta charset='utf-8'>"
        "<meta name='viewport' content='width=device-width, initial-scale=1'>"
        f"<title>{_e(title)}</title><style>{CSS}</style></head><body>\n"
        + "\n".join(parts)
        + "\n</body></html>\n"
    )
    index = out / "index.html"
    bop_io.atomic_write_bytes(index, doc.encode("utf-8", "backslashreplace"))  # a non-UTF-8 name: escaped
    return index
